//! Image pyramids for Lucas-Kanade: grey levels with their gradients.
//!
//! Level 0 is the frame itself (grey, intensities in [0, 1]); level l+1 is
//! level l blurred by the binomial `[1 2 1] / 4` kernel and decimated by
//! two, so a pixel centre x at level l+1 sits at `2 x + 0.5` at level l
//! ([`to_level`], [`from_level`] convert level-0 pixels).

use kernels::lk::gradients;

/// One pyramid level: `[h][w]` grey values and their Scharr gradients.
#[derive(Debug, Clone)]
pub struct Level {
    /// `[h][w]` intensities in [0, 1].
    pub img: Vec<f32>,
    /// `[h][w]` d/dx (intensity per pixel of this level).
    pub gx: Vec<f32>,
    /// `[h][w]` d/dy.
    pub gy: Vec<f32>,
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
}

/// A grey image pyramid, finest level first.
#[derive(Debug, Clone)]
pub struct Pyramid {
    /// Levels, `levels[0]` the full-resolution frame.
    pub levels: Vec<Level>,
    /// The frame's noise, standard deviation in level-0 intensity units
    /// ([`super::appearance::noise_sigma`]); 0 when not estimated.
    pub noise: f32,
}

/// The grey image (`[h][w]`, [`luma`] in [0, 1]) of an RGB frame
/// (`[h][w][3]` bytes).
pub fn grey(rgb: &[u8]) -> Vec<f32> {
    rgb.chunks_exact(3).map(luma).collect()
}

/// Grey value of an RGB byte triple in [0, 1] (Rec. 601 luma).
#[inline]
pub fn luma(rgb: &[u8]) -> f32 {
    (0.299 * rgb[0] as f32 + 0.587 * rgb[1] as f32 + 0.114 * rgb[2] as f32) / 255.0
}

/// Level-0 pixel coordinate to level `l` (pixel centres at integers).
#[inline]
pub fn to_level(x: f32, l: usize) -> f32 {
    (x + 0.5) / (1u32 << l) as f32 - 0.5
}

/// Level-`l` pixel coordinate to level 0.
#[inline]
pub fn from_level(x: f32, l: usize) -> f32 {
    (x + 0.5) * (1u32 << l) as f32 - 0.5
}

impl Level {
    fn new(img: Vec<f32>, h: usize, w: usize) -> Self {
        let mut gx = vec![0.0; h * w];
        let mut gy = vec![0.0; h * w];
        gradients(&img, h, w, &mut gx, &mut gy);
        Self { img, gx, gy, h, w }
    }
}

impl Pyramid {
    /// Builds up to `levels` levels (at least 1) from an RGB frame
    /// (`[h][w][3]` bytes); coarser levels stop once a side would fall
    /// below `min_side` pixels.
    pub fn from_rgb(rgb: &[u8], h: usize, w: usize, levels: usize, min_side: usize) -> Self {
        Self::from_grey(grey(rgb), h, w, levels, min_side)
    }

    /// Builds the pyramid of a grey `[h][w]` image.
    pub fn from_grey(grey: Vec<f32>, h: usize, w: usize, levels: usize, min_side: usize) -> Self {
        let mut out = vec![Level::new(grey, h, w)];
        while out.len() < levels.max(1) {
            let prev = out.last().expect("one level");
            let (nh, nw) = (prev.h / 2, prev.w / 2);
            if nh < min_side.max(2) || nw < min_side.max(2) {
                break;
            }
            let img = downsample(&prev.img, prev.h, prev.w);
            out.push(Level::new(img, nh, nw));
        }
        Self {
            levels: out,
            noise: 0.0,
        }
    }
}

/// Blur by `[1 2 1] / 4` (separable, borders replicated) and keep the mean
/// of each 2x2 block: output (i, j) = blurred mean over rows 2i..2i+1,
/// columns 2j..2j+1.
fn downsample(img: &[f32], h: usize, w: usize) -> Vec<f32> {
    let mut tmp = vec![0.0f32; h * w];
    for y in 0..h {
        let row = &img[y * w..(y + 1) * w];
        for x in 0..w {
            let l = row[x.saturating_sub(1)];
            let r = row[(x + 1).min(w - 1)];
            tmp[y * w + x] = 0.25 * l + 0.5 * row[x] + 0.25 * r;
        }
    }
    let mut blur = vec![0.0f32; h * w];
    for y in 0..h {
        let (u, d) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            blur[y * w + x] = 0.25 * tmp[u * w + x] + 0.5 * tmp[y * w + x] + 0.25 * tmp[d * w + x];
        }
    }
    let (nh, nw) = (h / 2, w / 2);
    let mut out = vec![0.0f32; nh * nw];
    for i in 0..nh {
        for j in 0..nw {
            let p = |y: usize, x: usize| blur[y * w + x];
            out[i * nw + j] = 0.25
                * (p(2 * i, 2 * j)
                    + p(2 * i, 2 * j + 1)
                    + p(2 * i + 1, 2 * j)
                    + p(2 * i + 1, 2 * j + 1));
        }
    }
    out
}
