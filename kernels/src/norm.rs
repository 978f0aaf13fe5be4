//! Normalisations: instance norm (CHW planes), layer norm and L2 norm (rows).
//! Means and variances accumulate in f64 so long planes stay exact.

/// Instance norm of each `hw`-long channel plane of `x` (CHW), in place:
/// (x - mean) / sqrt(biased var + eps), no affine; then ReLU if `relu`.
pub fn instance_norm(x: &mut [f32], hw: usize, eps: f32, relu: bool) {
    if hw == 0 {
        return;
    }
    crate::par::for_each_chunk(x, hw, |_, plane| {
        let n = plane.len() as f64;
        let mean = plane.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = plane
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        let inv = 1.0 / (var + eps as f64).sqrt();
        for v in plane.iter_mut() {
            let y = ((*v as f64 - mean) * inv) as f32;
            *v = if relu { y.max(0.0) } else { y };
        }
    });
}

/// Layer norm of each `cols`-wide row of `x` into `out`: (x - mean) /
/// sqrt(var + eps) * gamma + beta (affine when both are given).
pub fn layer_norm(
    x: &[f32],
    out: &mut [f32],
    cols: usize,
    eps: f32,
    affine: Option<(&[f32], &[f32])>,
) {
    assert_eq!(x.len(), out.len(), "layer_norm: length mismatch");
    if cols == 0 {
        return;
    }
    for (row, o) in x.chunks_exact(cols).zip(out.chunks_exact_mut(cols)) {
        let n = cols as f64;
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        let inv = 1.0 / (var + eps as f64).sqrt();
        match affine {
            Some((g, b)) => {
                for j in 0..cols {
                    o[j] = ((row[j] as f64 - mean) * inv) as f32 * g[j] + b[j];
                }
            }
            None => {
                for j in 0..cols {
                    o[j] = ((row[j] as f64 - mean) * inv) as f32;
                }
            }
        }
    }
}

/// How an L2 normalisation guards against zero vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum L2Guard {
    /// x / max(|x|, eps) (PyTorch `F.normalize`).
    MaxNorm(f32),
    /// x / sqrt(max(|x|^2, eps)).
    MaxSquared(f32),
}

/// L2-normalises each `cols`-wide row of `x` in place.
pub fn l2_normalize_rows(x: &mut [f32], cols: usize, guard: L2Guard) {
    if cols == 0 {
        return;
    }
    for row in x.chunks_exact_mut(cols) {
        let sq: f64 = row.iter().map(|&v| (v as f64) * (v as f64)).sum();
        let denom = match guard {
            L2Guard::MaxNorm(eps) => sq.sqrt().max(eps as f64),
            L2Guard::MaxSquared(eps) => sq.max(eps as f64).sqrt(),
        };
        let inv = 1.0 / denom;
        for v in row.iter_mut() {
            *v = (*v as f64 * inv) as f32;
        }
    }
}
