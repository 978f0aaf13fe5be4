//! Bilinear sampling of HWC feature maps, as `grid_sample` with
//! `align_corners=True`: coordinate 0 is the centre of the first pixel.
//!
//! An axis of size 1 reads its only pixel at every coordinate, whatever the
//! padding: the reference normalises by `2 / max(size - 1, 1)` and
//! `grid_sample` scales back by `size - 1 = 0`, so such an axis is never
//! out of range and zeros padding never applies along it.

use crate::vec::{blend4, blend4_scalar};

/// What a sample outside the map reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Coordinates are clamped to the edge first.
    Border,
    /// Outside pixels read as zero.
    Zeros,
}

/// Corner indices (into the pixel grid) and weights nw, ne, sw, se.
#[inline]
fn corners(h: usize, w: usize, x: f32, y: f32, padding: Padding) -> ([usize; 4], [f32; 4]) {
    // A size-1 axis maps every coordinate to index 0 (see the module docs).
    let x = if w == 1 { 0.0 } else { x };
    let y = if h == 1 { 0.0 } else { y };
    let (x, y) = match padding {
        Padding::Border => (x.clamp(0.0, (w - 1) as f32), y.clamp(0.0, (h - 1) as f32)),
        Padding::Zeros => (x, y),
    };
    let x0 = x.floor();
    let y0 = y.floor();
    let (x1, y1) = (x0 + 1.0, y0 + 1.0);
    let mut wts = [
        (x1 - x) * (y1 - y),
        (x - x0) * (y1 - y),
        (x1 - x) * (y - y0),
        (x - x0) * (y - y0),
    ];
    let xs = [x0, x1, x0, x1];
    let ys = [y0, y0, y1, y1];
    let mut idx = [0usize; 4];
    for i in 0..4 {
        let inside =
            xs[i] >= 0.0 && xs[i] <= (w - 1) as f32 && ys[i] >= 0.0 && ys[i] <= (h - 1) as f32;
        if inside {
            idx[i] = ys[i] as usize * w + xs[i] as usize;
        } else {
            wts[i] = 0.0;
        }
    }
    (idx, wts)
}

/// Samples the `c`-vector at (x, y) (feature-map pixels) of `map`
/// (`[h][w][c]`) into `out`.
pub fn bilinear_hwc(
    map: &[f32],
    h: usize,
    w: usize,
    c: usize,
    x: f32,
    y: f32,
    padding: Padding,
    out: &mut [f32],
) {
    debug_assert_eq!(map.len(), h * w * c);
    let (i, wt) = corners(h, w, x, y, padding);
    let px = |k: usize| &map[i[k] * c..(i[k] + 1) * c];
    blend4(out, px(0), wt[0], px(1), wt[1], px(2), wt[2], px(3), wt[3]);
}

/// Scalar reference for [`bilinear_hwc`].
pub fn bilinear_hwc_scalar(
    map: &[f32],
    h: usize,
    w: usize,
    c: usize,
    x: f32,
    y: f32,
    padding: Padding,
    out: &mut [f32],
) {
    let (i, wt) = corners(h, w, x, y, padding);
    let px = |k: usize| &map[i[k] * c..(i[k] + 1) * c];
    blend4_scalar(out, px(0), wt[0], px(1), wt[1], px(2), wt[2], px(3), wt[3]);
}
