//! Feature pyramids: the encoder output L2-normalised per pixel, stored HWC,
//! with `corr_levels` levels of 2x2 average pooling.
//!
//! The odd levels are not kept: each is pooled from the stored level below
//! where it is sampled. Level 1 is the largest level after 0 (a quarter of
//! its size: 100 MB of W2's sixteen 4-view frames in a window), and pooling
//! the 8x8 pixels a support grid reads costs about as much again as
//! sampling them. Pooling two levels at once would read 32x32 pixels of the
//! level below per grid, so the even levels stay stored. Either way the
//! samples are the same bits (`kernels::sample::bilinear_hwc_pooled`).

use kernels::norm::{l2_normalize_rows, L2Guard};
use kernels::pool::avg_pool2x2_hwc;
use kernels::sample::{bilinear_hwc_grid, bilinear_hwc_pooled, Padding};

/// Whether `level` is pooled from the (stored) level below when sampled
/// instead of stored.
fn pooled_when_sampled(level: usize) -> bool {
    level % 2 == 1
}

/// One stored level: `[h][w][c]` feature vectors.
struct FeatureMap {
    data: Vec<f32>,
    h: usize,
    w: usize,
}

/// The pyramid of one frame of one view; level i is 2^i times coarser.
pub struct FramePyramid {
    /// Level i is `stored[i]`, `None` where [`pooled_when_sampled`].
    stored: Vec<Option<FeatureMap>>,
    c: usize,
}

/// Buffers [`FramePyramid::sample_grid`] reuses from call to call.
#[derive(Default)]
pub struct SampleScratch {
    points: Vec<[f32; 2]>,
    patch: Vec<f32>,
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
        let mut stored = vec![Some(FeatureMap { data: hwc, h, w })];
        // The level below the next one, whether it is kept or not.
        let mut below: Option<FeatureMap> = None;
        for l in 1..levels {
            let prev = below
                .as_ref()
                .or(stored[l - 1].as_ref())
                .expect("the level below is stored or just pooled");
            let mut data = Vec::new();
            let (ho, wo) = avg_pool2x2_hwc(&prev.data, prev.h, prev.w, c, &mut data);
            let map = FeatureMap { data, h: ho, w: wo };
            if pooled_when_sampled(l) {
                below = Some(map);
                stored.push(None);
            } else {
                below = None;
                stored.push(Some(map));
            }
        }
        Self { stored, c }
    }

    /// Bytes of the stored levels.
    #[cfg(test)]
    fn stored_bytes(&self) -> usize {
        self.stored.iter().flatten().map(|m| m.data.len() * 4).sum()
    }

    /// Samples the square grid of side `2r + 1` and unit spacing centred on
    /// (x, y) (pixels of `level`) into `out` (`[(2r+1)^2][c]`): grid index
    /// `a * (2r+1) + b` is offset (a - r, b - r).
    #[allow(clippy::too_many_arguments)]
    pub fn sample_grid(
        &self,
        level: usize,
        x: f32,
        y: f32,
        r: usize,
        padding: Padding,
        scratch: &mut SampleScratch,
        out: &mut [f32],
    ) {
        let side = 2 * r + 1;
        let points = &mut scratch.points;
        points.clear();
        for a in 0..side {
            for b in 0..side {
                // The offset first: (x + a) - r rounds differently.
                let (dx, dy) = (a as f32 - r as f32, b as f32 - r as f32);
                points.push([x + dx, y + dy]);
            }
        }
        let c = self.c;
        match &self.stored[level] {
            Some(m) => bilinear_hwc_grid(&m.data, m.h, m.w, c, points, padding, out),
            None => {
                let m = self.stored[level - 1]
                    .as_ref()
                    .expect("a pooled level's lower level is stored");
                bilinear_hwc_pooled(
                    &m.data,
                    m.h,
                    m.w,
                    c,
                    points,
                    padding,
                    &mut scratch.patch,
                    out,
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kernels::sample::bilinear_hwc;

    fn grid(pyr: &FramePyramid, level: usize, x: f32, y: f32, pad: Padding) -> Vec<u32> {
        let mut out = vec![0f32; 49 * pyr.c];
        pyr.sample_grid(level, x, y, 3, pad, &mut SampleScratch::default(), &mut out);
        out.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn every_level_samples_as_the_fully_stored_pyramid_and_odd_levels_are_not_kept() {
        let (h, w, c, levels) = (40, 56, 9, 5);
        let hwc: Vec<f32> = (0..h * w * c)
            .map(|i| ((i * 7919) % 1013) as f32 / 97.0 - 5.0)
            .collect();
        let pyr = FramePyramid::from_hwc(hwc.clone(), c, h, w, levels, L2Guard::MaxNorm(1e-12));
        // The reference: every level pooled and stored.
        let mut maps = vec![(hwc, h, w)];
        l2_normalize_rows(&mut maps[0].0, c, L2Guard::MaxNorm(1e-12));
        for _ in 1..levels {
            let (prev, ph, pw) = maps.last().unwrap();
            let mut out = Vec::new();
            let (ho, wo) = avg_pool2x2_hwc(prev, *ph, *pw, c, &mut out);
            maps.push((out, ho, wo));
        }
        let full: usize = maps.iter().map(|m| m.0.len() * 4).sum();
        let odd = maps[1].0.len() + maps[3].0.len();
        assert_eq!(pyr.stored_bytes(), full - odd * 4);
        for (l, (map, mh, mw)) in maps.iter().enumerate() {
            for &(x, y) in &[(0.0, 0.0), (2.4, 1.6), (*mw as f32, -1.5), (-9.0, 40.0)] {
                for pad in [Padding::Border, Padding::Zeros] {
                    let mut want = vec![0f32; 49 * c];
                    for (i, o) in want.chunks_exact_mut(c).enumerate() {
                        let (dx, dy) = ((i / 7) as f32 - 3.0, (i % 7) as f32 - 3.0);
                        let (px, py) = (x + dx, y + dy);
                        bilinear_hwc(map, *mh, *mw, c, px, py, pad, o);
                    }
                    let want: Vec<u32> = want.iter().map(|v| v.to_bits()).collect();
                    assert_eq!(
                        grid(&pyr, l, x, y, pad),
                        want,
                        "level {l} at ({x}, {y}) {pad:?}"
                    );
                }
            }
        }
    }
}
