//! Fitting the occlusion model: L2-regularised logistic regression by
//! Newton's method (iteratively reweighted least squares), in f64.

/// Logistic function.
pub fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// `ln(p / (1 - p))`, with p clamped to [1e-6, 1 - 1e-6].
pub fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

/// Weights `w` (length d) minimising the mean log-loss of
/// `sigmoid(w . x)` against the labels plus `l2 / 2 |w[1..]|^2` (the bias,
/// feature 0, is not penalised). `rows` are feature vectors of length d.
pub fn logistic<R: AsRef<[f64]>>(rows: &[R], labels: &[bool], l2: f64) -> Vec<f64> {
    let d = rows.first().map_or(0, |r| r.as_ref().len());
    let m = rows.len().max(1) as f64;
    let mut w = vec![0.0; d];
    for _ in 0..30 {
        let mut grad = vec![0.0; d];
        let mut hess = vec![0.0; d * d];
        for (x, &y) in rows.iter().zip(labels) {
            let x = x.as_ref();
            let z: f64 = x.iter().zip(&w).map(|(a, b)| a * b).sum();
            let p = sigmoid(z);
            let r = p - y as u8 as f64;
            let s = (p * (1.0 - p)).max(1e-9);
            for a in 0..d {
                grad[a] += r * x[a];
                if x[a] != 0.0 {
                    for b in a..d {
                        hess[a * d + b] += s * x[a] * x[b];
                    }
                }
            }
        }
        for a in 0..d {
            grad[a] /= m;
            for b in a..d {
                hess[a * d + b] /= m;
                hess[b * d + a] = hess[a * d + b];
            }
            if a > 0 {
                grad[a] += l2 * w[a];
                hess[a * d + a] += l2;
            }
            hess[a * d + a] += 1e-9;
        }
        let Some(step) = solve(&mut hess, &mut grad, d) else {
            break;
        };
        let mut biggest = 0.0f64;
        for (wa, sa) in w.iter_mut().zip(&step) {
            *wa -= sa;
            biggest = biggest.max(sa.abs());
        }
        if biggest < 1e-7 {
            break;
        }
    }
    w
}

/// Solves `a x = b` (a: d x d row-major, overwritten) by Gaussian
/// elimination with partial pivoting; `None` when singular.
fn solve(a: &mut [f64], b: &mut [f64], d: usize) -> Option<Vec<f64>> {
    for c in 0..d {
        let piv = (c..d).max_by(|&i, &j| a[i * d + c].abs().total_cmp(&a[j * d + c].abs()))?;
        if a[piv * d + c].abs() < 1e-15 {
            return None;
        }
        if piv != c {
            for k in 0..d {
                a.swap(c * d + k, piv * d + k);
            }
            b.swap(c, piv);
        }
        for r in c + 1..d {
            let f = a[r * d + c] / a[c * d + c];
            if f != 0.0 {
                for k in c..d {
                    a[r * d + k] -= f * a[c * d + k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    let mut x = vec![0.0; d];
    for r in (0..d).rev() {
        let s: f64 = (r + 1..d).map(|k| a[r * d + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * d + r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_logistic_model() {
        // Deterministic samples on a grid, labels drawn by thresholding a
        // hash against the true probability.
        let truth = [-0.5, 2.0, -1.5];
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        let mut state = 12345u64;
        for i in 0..4000 {
            let x1 = (i % 40) as f64 / 10.0 - 2.0;
            let x2 = (i / 40) as f64 / 50.0 - 1.0;
            let p = sigmoid(truth[0] + truth[1] * x1 + truth[2] * x2);
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            rows.push(vec![1.0, x1, x2]);
            labels.push(u < p);
        }
        let w = logistic(&rows, &labels, 0.0);
        for (a, b) in w.iter().zip(truth) {
            assert!((a - b).abs() < 0.3, "fitted {w:?}, true {truth:?}");
        }
    }
}
