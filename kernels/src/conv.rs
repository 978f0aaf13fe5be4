//! 2-D convolution of one CHW image: im2col in bands of output rows, then a
//! GEMM with the weights borrowed as `[out][in * kh * kw]`.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef};

use crate::par::gemm_par;

/// Shape of a convolution: input planes, kernel, stride and zero padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conv2d {
    pub in_channels: usize,
    pub out_channels: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

/// Floats of im2col scratch per band (bounds memory on large frames).
const BAND_FLOATS: usize = 1 << 21;

impl Conv2d {
    /// Output (height, width) for an input of (h, w).
    pub fn output_size(&self, h: usize, w: usize) -> (usize, usize) {
        let f = |n: usize| (n + 2 * self.padding).saturating_sub(self.kernel) / self.stride + 1;
        (f(h), f(w))
    }

    /// Convolves `input` (`[in_channels][h][w]`) with `weight`
    /// (`[out][in][k][k]`) and `bias` into `out` (`[out][ho][wo]`).
    pub fn forward(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        weight: &[f32],
        bias: Option<&[f32]>,
        out: &mut [f32],
    ) {
        self.forward_banded(input, h, w, weight, bias, out, BAND_FLOATS);
    }

    #[allow(clippy::too_many_arguments)]
    fn forward_banded(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        weight: &[f32],
        bias: Option<&[f32]>,
        out: &mut [f32],
        band_floats: usize,
    ) {
        let (ho, wo) = self.output_size(h, w);
        let (ci, co, k) = (self.in_channels, self.out_channels, self.kernel);
        assert_eq!(input.len(), ci * h * w, "conv: input is not {ci}x{h}x{w}");
        assert_eq!(weight.len(), co * ci * k * k, "conv: weight shape");
        assert_eq!(
            out.len(),
            co * ho * wo,
            "conv: output is not {co}x{ho}x{wo}"
        );
        let plane = ho * wo;
        for (c, o) in out.chunks_exact_mut(plane.max(1)).enumerate() {
            o.fill(bias.map_or(0.0, |b| b[c]));
        }
        if plane == 0 {
            return;
        }
        let kk = ci * k * k;
        let wmat = MatRef::from_row_major_slice(weight, co, kk);
        if k == 1 && self.stride == 1 && self.padding == 0 {
            let rhs = MatRef::from_row_major_slice(input, ci, plane);
            let dst = MatMut::from_row_major_slice_mut(out, co, plane);
            matmul(dst, Accum::Add, wmat, rhs, 1.0f32, gemm_par());
            return;
        }
        let band_rows = (band_floats / (kk * wo).max(1)).clamp(1, ho);
        let mut cols = vec![0f32; kk * band_rows * wo];
        let mut r0 = 0;
        while r0 < ho {
            let rows = band_rows.min(ho - r0);
            let n = rows * wo;
            let cols = &mut cols[..kk * n];
            self.im2col(input, h, w, r0, rows, wo, cols);
            let rhs = MatRef::from_row_major_slice(cols, kk, n);
            // Rows of this band are `plane` apart. (faer 0.24's
            // `from_row_major_slice_with_stride_mut` swaps its strides, so
            // build the transpose of a column-major view instead.)
            let dst =
                MatMut::from_column_major_slice_with_stride_mut(&mut out[r0 * wo..], n, co, plane)
                    .transpose_mut();
            matmul(dst, Accum::Add, wmat, rhs, 1.0f32, gemm_par());
            r0 += rows;
        }
    }

    /// Fills `cols` (`[in*k*k][rows*wo]`) for output rows `r0..r0+rows`.
    #[allow(clippy::too_many_arguments)]
    fn im2col(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        r0: usize,
        rows: usize,
        wo: usize,
        cols: &mut [f32],
    ) {
        let (k, s, p) = (self.kernel, self.stride, self.padding as isize);
        let n = rows * wo;
        crate::par::for_each_chunk(cols, n, |row, dst| {
            let c = row / (k * k);
            let ky = (row / k) % k;
            let kx = row % k;
            let src = &input[c * h * w..(c + 1) * h * w];
            for r in 0..rows {
                let iy = ((r0 + r) * s + ky) as isize - p;
                let d = &mut dst[r * wo..(r + 1) * wo];
                if iy < 0 || iy >= h as isize {
                    d.fill(0.0);
                    continue;
                }
                let line = &src[iy as usize * w..(iy as usize + 1) * w];
                for (ox, v) in d.iter_mut().enumerate() {
                    let ix = (ox * s + kx) as isize - p;
                    *v = if ix >= 0 && ix < w as isize {
                        line[ix as usize]
                    } else {
                        0.0
                    };
                }
            }
        });
    }
}

/// Naive reference convolution (f64 accumulation) for tests.
pub fn conv2d_scalar(
    cfg: &Conv2d,
    input: &[f32],
    h: usize,
    w: usize,
    weight: &[f32],
    bias: Option<&[f32]>,
    out: &mut [f32],
) {
    let (ho, wo) = cfg.output_size(h, w);
    let (ci, k, s, p) = (
        cfg.in_channels,
        cfg.kernel,
        cfg.stride,
        cfg.padding as isize,
    );
    for o in 0..cfg.out_channels {
        for y in 0..ho {
            for x in 0..wo {
                let mut acc = bias.map_or(0.0, |b| b[o] as f64);
                for c in 0..ci {
                    for ky in 0..k {
                        for kx in 0..k {
                            let iy = (y * s + ky) as isize - p;
                            let ix = (x * s + kx) as isize - p;
                            if iy >= 0 && iy < h as isize && ix >= 0 && ix < w as isize {
                                acc += input[(c * h + iy as usize) * w + ix as usize] as f64
                                    * weight[((o * ci + c) * k + ky) * k + kx] as f64;
                            }
                        }
                    }
                }
                out[(o * ho + y) * wo + x] = acc as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_of_any_height_give_the_same_result() {
        let cfg = Conv2d {
            in_channels: 3,
            out_channels: 5,
            kernel: 3,
            stride: 2,
            padding: 1,
        };
        let (h, w) = (13, 11);
        let (ho, wo) = cfg.output_size(h, w);
        let x: Vec<f32> = (0..3 * h * w)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
            .collect();
        let wt: Vec<f32> = (0..5 * 27)
            .map(|i| ((i * 13 % 29) as f32 - 14.0) / 14.0)
            .collect();
        let mut want = vec![0.0; 5 * ho * wo];
        conv2d_scalar(&cfg, &x, h, w, &wt, None, &mut want);
        for band in [1, 27 * wo, 27 * wo * 2 + 5, 1 << 20] {
            let mut got = vec![0.0; 5 * ho * wo];
            cfg.forward_banded(&x, h, w, &wt, None, &mut got, band);
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() < 1e-4, "band {band}: {a} vs {b}");
            }
        }
    }
}
