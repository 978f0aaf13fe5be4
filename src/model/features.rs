//! Feature pyramids: the encoder output L2-normalised per pixel, stored HWC,
//! with `corr_levels` levels of 2x2 average pooling.

use kernels::norm::{l2_normalize_rows, L2Guard};
use kernels::pool::avg_pool2x2_hwc;
use kernels::sample::{bilinear_hwc, Padding};

/// One level: `[h][w][c]` feature vectors.
pub struct FeatureMap {
    pub data: Vec<f32>,
    pub h: usize,
    pub w: usize,
    pub c: usize,
}

impl FeatureMap {
    /// Bilinear sample at (x, y) in this level's pixels into `out` (`c` values).
    #[inline]
    pub fn sample(&self, x: f32, y: f32, padding: Padding, out: &mut [f32]) {
        bilinear_hwc(&self.data, self.h, self.w, self.c, x, y, padding, out);
    }
}

/// The pyramid of one frame of one view; level i is 2^i times coarser.
pub struct FramePyramid {
    pub levels: Vec<FeatureMap>,
}

impl FramePyramid {
    /// Builds the pyramid from an encoder output `[h][w][c]` (consumed).
    pub fn from_hwc(
        mut hwc: Vec<f32>,
        c: usize,
        h: usize,
        w: usize,
        levels: usize,
        guard: L2Guard,
    ) -> Self {
        l2_normalize_rows(&mut hwc, c, guard);
        let mut maps = vec![FeatureMap { data: hwc, h, w, c }];
        for _ in 1..levels {
            let prev = maps.last().expect("level 0 exists");
            let mut out = Vec::new();
            let (ho, wo) = avg_pool2x2_hwc(&prev.data, prev.h, prev.w, c, &mut out);
            maps.push(FeatureMap {
                data: out,
                h: ho,
                w: wo,
                c,
            });
        }
        Self { levels: maps }
    }
}
