//! How far two runs of a tracker on the same scene land from each other
//! (the fast mode against the exact one): distances between their tracks and
//! how often they make the same visible decision.

use super::metrics::VISIBLE_THRESHOLD;
use crate::tracker::Tracks;

/// Agreement of two [`Tracks`] of one scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Entries (view, frame, point) compared.
    pub entries: usize,
    /// Median Euclidean distance between the two tracks, pixels.
    pub median_px: f64,
    /// 95th percentile of the distance, pixels.
    pub p95_px: f64,
    /// Largest distance, pixels.
    pub max_px: f64,
    /// Fraction of entries where both say the same about
    /// visibility x confidence > [`VISIBLE_THRESHOLD`].
    pub same_visible: f64,
}

impl Agreement {
    /// Compares `a` with `b`; `None` when their shapes differ or they are
    /// empty. A non-finite coordinate counts as an infinite distance.
    pub fn between(a: &Tracks, b: &Tracks) -> Option<Self> {
        let shape = |t: &Tracks| (t.views, t.frames, t.points);
        let entries = a.visibility.len();
        if shape(a) != shape(b) || entries == 0 || a.tracks.len() != 2 * entries {
            return None;
        }
        let mut dist: Vec<f64> = a
            .tracks
            .chunks_exact(2)
            .zip(b.tracks.chunks_exact(2))
            .map(|(p, q)| {
                let d = (p[0] as f64 - q[0] as f64).hypot(p[1] as f64 - q[1] as f64);
                if d.is_finite() {
                    d
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        dist.sort_by(f64::total_cmp);
        let quantile = |q: f64| dist[((entries - 1) as f64 * q).round() as usize];
        let visible = |t: &Tracks, i: usize| t.visibility[i] * t.confidence[i] > VISIBLE_THRESHOLD;
        let same = (0..entries)
            .filter(|&i| visible(a, i) == visible(b, i))
            .count();
        Some(Self {
            entries,
            median_px: quantile(0.5),
            p95_px: quantile(0.95),
            max_px: dist[entries - 1],
            same_visible: same as f64 / entries as f64,
        })
    }
}

impl std::fmt::Display for Agreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "median {:.4} px, p95 {:.4} px, max {:.3} px, same visible decision {:.2}% ({} entries)",
            self.median_px,
            self.p95_px,
            self.max_px,
            100.0 * self.same_visible,
            self.entries
        )
    }
}
