//! Bilinear sampling of HWC feature maps, as `grid_sample` with
//! `align_corners=True`: coordinate 0 is the centre of the first pixel.
//!
//! An axis of size 1 reads its only pixel at every coordinate, whatever the
//! padding: the reference normalises by `2 / max(size - 1, 1)` and
//! `grid_sample` scales back by `size - 1 = 0`, so such an axis is never
//! out of range and zeros padding never applies along it.

use crate::pool::pool_pixel;
use crate::simd::{dispatch, Isa, SimdOp};
use crate::vec::blend4_scalar;

/// What a sample outside the map reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Coordinates are clamped to the edge first.
    Border,
    /// Outside pixels read as zero.
    Zeros,
}

/// The four pixels a bilinear sample reads (indices into the `h x w` grid,
/// nw, ne, sw, se) and their weights. A corner outside the map has weight 0
/// and reads pixel 0 (its value still enters the sum, times zero).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Taps {
    pixels: [usize; 4],
    weights: [f32; 4],
}

/// The [`Taps`] of a sample at (x, y) of an `h x w` map (both at least 1).
#[inline]
fn taps(h: usize, w: usize, x: f32, y: f32, padding: Padding) -> Taps {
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
    let mut weights = [
        (x1 - x) * (y1 - y),
        (x - x0) * (y1 - y),
        (x1 - x) * (y - y0),
        (x - x0) * (y - y0),
    ];
    let xs = [x0, x1, x0, x1];
    let ys = [y0, y0, y1, y1];
    let mut pixels = [0usize; 4];
    for i in 0..4 {
        let inside =
            xs[i] >= 0.0 && xs[i] <= (w - 1) as f32 && ys[i] >= 0.0 && ys[i] <= (h - 1) as f32;
        if inside {
            pixels[i] = ys[i] as usize * w + xs[i] as usize;
        } else {
            weights[i] = 0.0;
        }
    }
    Taps { pixels, weights }
}

/// Samples the `c`-vector at (x, y) (feature-map pixels) of `map`
/// (`[h][w][c]`) into `out`.
#[allow(clippy::too_many_arguments)]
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
    bilinear_hwc_grid(map, h, w, c, &[[x, y]], padding, out);
}

/// Samples `points` ((x, y) in feature-map pixels) of `map` (`[h][w][c]`)
/// into `out[i * c..(i + 1) * c]`: [`bilinear_hwc`] at each, in one
/// dispatch.
pub fn bilinear_hwc_grid(
    map: &[f32],
    h: usize,
    w: usize,
    c: usize,
    points: &[[f32; 2]],
    padding: Padding,
    out: &mut [f32],
) {
    assert_eq!(map.len(), h * w * c, "bilinear_hwc: map is not {h}x{w}x{c}");
    assert_eq!(
        out.len(),
        points.len() * c,
        "bilinear_hwc: out is not {}x{c}",
        points.len()
    );
    if c == 0 {
        return;
    }
    dispatch(Grid {
        map,
        h,
        w,
        c,
        points,
        padding,
        out,
    });
}

struct Grid<'a> {
    map: &'a [f32],
    h: usize,
    w: usize,
    c: usize,
    points: &'a [[f32; 2]],
    padding: Padding,
    out: &'a mut [f32],
}

impl SimdOp for Grid<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let Grid {
            map,
            h,
            w,
            c,
            points,
            padding,
            out,
        } = self;
        let pixel = |p: usize| &map[p * c..(p + 1) * c];
        blend_points(s, (h, w), c, points, padding, pixel, out);
    }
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
    let Taps {
        pixels: i,
        weights: wt,
    } = taps(h, w, x, y, padding);
    let px = |k: usize| &map[i[k] * c..(i[k] + 1) * c];
    blend4_scalar(out, px(0), wt[0], px(1), wt[1], px(2), wt[2], px(3), wt[3]);
}

/// Samples each of `points` of an `h x w` map into its `c` values of
/// `out`, `pixel(p)` being pixel `p`'s values.
#[inline(always)]
fn blend_points<'a, S: Isa>(
    s: S,
    (h, w): (usize, usize),
    c: usize,
    points: &[[f32; 2]],
    padding: Padding,
    pixel: impl Fn(usize) -> &'a [f32] + Copy,
    out: &mut [f32],
) {
    for (&[x, y], o) in points.iter().zip(out.chunks_exact_mut(c)) {
        blend_taps(s, &taps(h, w, x, y, padding), pixel, o);
    }
}

/// `out` = the weighted sum of the taps' pixels, `pixel(p)` being pixel
/// `p`'s `c` values: `a wa + b wb + c wc + d wd` summed left to right, as
/// [`blend4_scalar`] (products and sums, no fused multiply-adds).
#[inline(always)]
fn blend_taps<'a, S: Isa>(s: S, t: &Taps, pixel: impl Fn(usize) -> &'a [f32], out: &mut [f32]) {
    let px = t.pixels.map(pixel);
    let wv = t.weights.map(|w| s.splat(w));
    let c = out.len();
    let mut i = 0;
    while i < c {
        let lanes = S::LANES.min(c - i);
        let ld = |p: &[f32]| s.load_n(&p[i..], lanes);
        let v = s.add(
            s.add(
                s.add(s.mul(ld(px[0]), wv[0]), s.mul(ld(px[1]), wv[1])),
                s.mul(ld(px[2]), wv[2]),
            ),
            s.mul(ld(px[3]), wv[3]),
        );
        s.store_n(&mut out[i..], lanes, v);
        i += lanes;
    }
}

/// Samples `points` ((x, y) in pixels of the pooled map) of the 2x2 average
/// pooling of `map` (`[h][w][c]`, as [`crate::pool::avg_pool2x2_hwc`]) into
/// `out[i * c..(i + 1) * c]`, without building the pooled map: the pooled
/// pixels the samples read are made once into `patch` (a bounding box of
/// them; a support grid's is at most 8x8). Bit for bit what pooling the
/// whole map and then [`bilinear_hwc`] at each point give, at a quarter of
/// the map's memory.
#[allow(clippy::too_many_arguments)]
pub fn bilinear_hwc_pooled(
    map: &[f32],
    h: usize,
    w: usize,
    c: usize,
    points: &[[f32; 2]],
    padding: Padding,
    patch: &mut Vec<f32>,
    out: &mut [f32],
) {
    assert_eq!(
        map.len(),
        h * w * c,
        "bilinear_hwc_pooled: map is not {h}x{w}x{c}"
    );
    assert_eq!(
        out.len(),
        points.len() * c,
        "bilinear_hwc_pooled: out is not {}x{c}",
        points.len()
    );
    let (ph, pw) = (h / 2, w / 2);
    assert!(
        ph > 0 && pw > 0,
        "bilinear_hwc_pooled: a {h}x{w} map pools to nothing"
    );
    if points.is_empty() || c == 0 {
        return;
    }
    dispatch(Pooled {
        map,
        w,
        c,
        ph,
        pw,
        points,
        padding,
        patch,
        out,
    });
}

struct Pooled<'a> {
    map: &'a [f32],
    w: usize,
    c: usize,
    ph: usize,
    pw: usize,
    points: &'a [[f32; 2]],
    padding: Padding,
    patch: &'a mut Vec<f32>,
    out: &'a mut [f32],
}

impl SimdOp for Pooled<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let Pooled {
            map,
            w,
            c,
            ph,
            pw,
            points,
            padding,
            patch,
            out,
        } = self;
        // Pixel 0 is what an outside corner reads (times zero); it gets a
        // slot of its own so that far-off corners do not widen the box.
        let (mut y0, mut x0, mut y1, mut x1) = (usize::MAX, usize::MAX, 0, 0);
        for &[x, y] in points {
            for p in taps(ph, pw, x, y, padding).pixels {
                if p != 0 {
                    let (py, px) = (p / pw, p % pw);
                    (y0, x0, y1, x1) = (y0.min(py), x0.min(px), y1.max(py), x1.max(px));
                }
            }
        }
        let (bh, bw) = if y0 == usize::MAX {
            (0, 0)
        } else {
            (y1 - y0 + 1, x1 - x0 + 1)
        };
        patch.clear();
        patch.resize((bh * bw + 1) * c, 0.0);
        let (boxed, zero) = patch.split_at_mut(bh * bw * c);
        pool_pixel(s, map, w, c, 0, 0, zero);
        for (i, o) in boxed.chunks_exact_mut(c).enumerate() {
            pool_pixel(s, map, w, c, y0 + i / bw, x0 + i % bw, o);
        }
        let (boxed, zero) = (&*boxed, &*zero);
        let pixel = |p: usize| {
            if p == 0 {
                zero
            } else {
                let (py, px) = (p / pw - y0, p % pw - x0);
                &boxed[(py * bw + px) * c..][..c]
            }
        };
        blend_points(s, (ph, pw), c, points, padding, pixel, out);
    }
}
