//! Occlusion as a state that persists: a two-state hidden Markov model per
//! (view, point) over the frames, smoothed by forward-backward.

/// Posterior probabilities of "visible" for one track.
///
/// `p[t]` is the per-frame model's probability of visible at frame t (a
/// posterior under the prior `prior`), `pinned[t]` marks frames known to
/// be visible (the query frame). The chain stays in its state from one
/// frame to the next with probability `stay`. Emissions are the
/// likelihood ratios `p / prior` and `(1 - p) / (1 - prior)`. Returns the
/// smoothed posterior per frame.
pub fn smooth(p: &[f64], pinned: &[bool], prior: f64, stay: f64) -> Vec<f64> {
    let t_n = p.len();
    let emit = |t: usize| -> [f64; 2] {
        if pinned[t] {
            [1.0, 0.0]
        } else {
            let q = p[t].clamp(1e-6, 1.0 - 1e-6);
            [q / prior, (1.0 - q) / (1.0 - prior)]
        }
    };
    let step = |a: [f64; 2]| -> [f64; 2] {
        [
            stay * a[0] + (1.0 - stay) * a[1],
            (1.0 - stay) * a[0] + stay * a[1],
        ]
    };
    let norm = |a: [f64; 2]| {
        let s = a[0] + a[1];
        if s > 0.0 && s.is_finite() {
            [a[0] / s, a[1] / s]
        } else {
            [0.5, 0.5]
        }
    };
    // Forward: alpha[t] = P(state_t | obs_0..t), normalised.
    let mut alpha = vec![[0.0; 2]; t_n];
    let mut prev = [prior, 1.0 - prior];
    for (t, a) in alpha.iter_mut().enumerate() {
        let pred = if t == 0 { prev } else { step(prev) };
        let e = emit(t);
        *a = norm([pred[0] * e[0], pred[1] * e[1]]);
        prev = *a;
    }
    // Backward: beta[t] proportional to P(obs_t+1.. | state_t).
    let mut out = vec![0.0; t_n];
    let mut beta = [1.0, 1.0];
    for t in (0..t_n).rev() {
        let g = norm([alpha[t][0] * beta[0], alpha[t][1] * beta[1]]);
        out[t] = g[0];
        let e = emit(t);
        let b = [e[0] * beta[0], e[1] * beta[1]];
        // The transition matrix is symmetric, so step() applies it.
        beta = norm(step(b));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lone_dissenting_frame_is_overruled_and_runs_are_kept() {
        let mut p = vec![0.9; 12];
        p[4] = 0.3;
        for x in &mut p[8..] {
            *x = 0.1;
        }
        let pinned: Vec<bool> = (0..12).map(|t| t == 0).collect();
        let s = smooth(&p, &pinned, 0.5, 0.9);
        assert!(
            s[4] > 0.5,
            "one frame of weak evidence does not flip: {}",
            s[4]
        );
        assert!(s[10] < 0.2, "a run of occlusion is kept: {}", s[10]);
        assert_eq!(s[0], 1.0);
        // With stay = 0.5 the frames are independent: nothing changes.
        let flat = smooth(&p, &[false; 12], 0.5, 0.5);
        for (a, b) in flat.iter().zip(&p) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}
