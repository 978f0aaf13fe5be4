//! Occlusion as a state that persists: a two-state hidden Markov model per
//! (view, point) over the frames, smoothed by forward-backward offline
//! ([`smooth`]) or filtered by its forward pass alone online
//! ([`ForwardFilter`]: each frame's posterior from that frame and the ones
//! before it, the same recursion and parameters).

/// The model's emission likelihoods `[visible, hidden]` for a per-frame
/// probability `p` under `prior` (`[1, 0]` for a pinned frame).
fn emission(p: f64, pinned: bool, prior: f64) -> [f64; 2] {
    if pinned {
        [1.0, 0.0]
    } else {
        let q = p.clamp(1e-6, 1.0 - 1e-6);
        [q / prior, (1.0 - q) / (1.0 - prior)]
    }
}

/// One transition of the chain that keeps its state with probability `stay`.
fn transition(a: [f64; 2], stay: f64) -> [f64; 2] {
    [
        stay * a[0] + (1.0 - stay) * a[1],
        (1.0 - stay) * a[0] + stay * a[1],
    ]
}

/// `a` scaled to sum 1 (even odds when it cannot be).
fn normalised(a: [f64; 2]) -> [f64; 2] {
    let s = a[0] + a[1];
    if s > 0.0 && s.is_finite() {
        [a[0] / s, a[1] / s]
    } else {
        [0.5, 0.5]
    }
}

/// The forward pass of [`smooth`] one frame at a time: the causal filter
/// of the online tracker. State: the last posterior (two numbers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardFilter {
    prior: f64,
    stay: f64,
    /// `P(state_t | obs_0..t)` after the last update, `None` before the first.
    last: Option<[f64; 2]>,
}

impl ForwardFilter {
    /// A filter before its first frame (the chain starts at `prior`).
    pub fn new(prior: f64, stay: f64) -> Self {
        Self {
            prior,
            stay,
            last: None,
        }
    }

    /// Takes frame t's per-frame probability `p` (or `pinned`: known
    /// visible) and returns `P(visible at t | frames 0..=t)`, exactly the
    /// forward variable [`smooth`] computes at t.
    pub fn update(&mut self, p: f64, pinned: bool) -> f64 {
        self.step(p, pinned)[0]
    }

    fn step(&mut self, p: f64, pinned: bool) -> [f64; 2] {
        let pred = match self.last {
            None => [self.prior, 1.0 - self.prior],
            Some(prev) => transition(prev, self.stay),
        };
        let e = emission(p, pinned, self.prior);
        let a = normalised([pred[0] * e[0], pred[1] * e[1]]);
        self.last = Some(a);
        a
    }
}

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
    // Forward: alpha[t] = P(state_t | obs_0..t), normalised.
    let mut filter = ForwardFilter::new(prior, stay);
    let alpha: Vec<[f64; 2]> = (0..t_n).map(|t| filter.step(p[t], pinned[t])).collect();
    // Backward: beta[t] proportional to P(obs_t+1.. | state_t).
    let mut out = vec![0.0; t_n];
    let mut beta = [1.0, 1.0];
    for t in (0..t_n).rev() {
        let g = normalised([alpha[t][0] * beta[0], alpha[t][1] * beta[1]]);
        out[t] = g[0];
        let e = emission(p[t], pinned[t], prior);
        let b = [e[0] * beta[0], e[1] * beta[1]];
        // The transition matrix is symmetric, so transition() applies it.
        beta = normalised(transition(b, stay));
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

    #[test]
    fn the_forward_filter_matches_a_hand_computed_chain() {
        // prior 0.5, stay 0.8; frames: pinned, p = 0.2, p = 0.2.
        // t0: pinned -> [1, 0].
        // t1: predicted [0.8, 0.2]; emissions [0.4, 1.6]; [0.32, 0.32] -> 0.5.
        // t2: predicted [0.5, 0.5]; emissions [0.4, 1.6]; [0.2, 0.8] -> 0.2.
        let mut f = ForwardFilter::new(0.5, 0.8);
        assert_eq!(f.update(0.9, true), 1.0);
        assert!((f.update(0.2, false) - 0.5).abs() < 1e-12);
        assert!((f.update(0.2, false) - 0.2).abs() < 1e-12);
        // The first frame starts from the prior: prior 0.25, p 0.5 gives
        // emissions [2, 2/3] and [0.5, 0.5] -> 0.5.
        let mut g = ForwardFilter::new(0.25, 0.9);
        assert!((g.update(0.5, false) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_filter_is_the_smoothers_last_frame() {
        // At the last frame nothing lies ahead, so smoothing and filtering
        // agree there; and the filter never reads a later frame.
        let p = [0.9, 0.7, 0.2, 0.1, 0.6, 0.8, 0.3];
        let pinned = [true, false, false, false, false, false, false];
        let mut f = ForwardFilter::new(0.65, 0.8);
        for t in 0..p.len() {
            let online = f.update(p[t], pinned[t]);
            let offline = smooth(&p[..=t], &pinned[..=t], 0.65, 0.8);
            assert!((online - offline[t]).abs() < 1e-12, "frame {t}");
        }
    }
}
