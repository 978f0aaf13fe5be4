//! 2-D convolution of one HWC image as an implicit GEMM: output pixels are
//! the GEMM's rows, `(ky, kx, ci)` its depth, output channels its columns.
//! Patches are gathered straight into the GEMM's packed row tiles (no im2col
//! buffer); filters are packed once ([`PackedConv::new`]), bias fused.
//! 3x3 stride-1 padding-1 convolutions run as [`Winograd3x3`] (2.25x fewer
//! multiply-adds; in the exact mode the same f32 accuracy or better, in the
//! fast mode with bf16 products).

use crate::activation::Activation;
use crate::gemm::bf16::{copy_short, to_bf16_slice, BF16_DEPTH};
use crate::gemm::{fast_unit_kind, gemm, ASource, Epilogue, LayoutError, PackedB, Precision};
use crate::winograd::Winograd3x3;

/// Shape of a convolution: input channels, kernel, stride and zero padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conv2d {
    pub in_channels: usize,
    pub out_channels: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

impl Conv2d {
    /// Output (height, width) for an input of (h, w).
    pub fn output_size(&self, h: usize, w: usize) -> (usize, usize) {
        // No output where the padded input is narrower than the kernel
        // (an empty image included).
        let f = |n: usize| match (n + 2 * self.padding).checked_sub(self.kernel) {
            Some(span) if n > 0 => span / self.stride + 1,
            _ => 0,
        };
        (f(h), f(w))
    }

    /// Multiply-adds x 2 on an (h, w) input.
    pub fn flops(&self, h: usize, w: usize) -> f64 {
        let (ho, wo) = self.output_size(h, w);
        2.0 * (self.out_channels * self.in_channels * self.kernel * self.kernel * ho * wo) as f64
    }
}

/// A convolution with its filters packed for the GEMM, or, for 3x3
/// stride-1 padding-1 shapes, transformed for [`Winograd3x3`] (2.25x fewer
/// multiply-adds), which both modes run.
pub struct PackedConv {
    pub shape: Conv2d,
    direct: Option<PackedB>,
    winograd: Option<Winograd3x3>,
}

impl PackedConv {
    /// Packs `weight` (PyTorch's `[out][in][k][k]`).
    pub fn new(shape: Conv2d, weight: &[f32]) -> Self {
        Self::new_with(shape, weight, true)
    }

    /// Whether `shape` runs as [`Winograd3x3`] in the exact mode.
    pub fn has_winograd(shape: &Conv2d) -> bool {
        shape.kernel == 3 && shape.stride == 1 && shape.padding == 1
    }

    fn new_with(shape: Conv2d, weight: &[f32], allow_winograd: bool) -> Self {
        let (ci, co, k) = (shape.in_channels, shape.out_channels, shape.kernel);
        assert_eq!(weight.len(), co * ci * k * k, "conv: weight shape");
        let winograd = (allow_winograd && Self::has_winograd(&shape))
            .then(|| Winograd3x3::new(ci, co, weight));
        let direct = winograd.is_none().then(|| {
            PackedB::from_fn(k * k * ci, co, |d, o| {
                let (tap, c) = (d / ci, d % ci);
                let (ky, kx) = (tap / k, tap % k);
                weight[((o * ci + c) * k + ky) * k + kx]
            })
        });
        Self {
            shape,
            direct,
            winograd,
        }
    }

    /// Packs `weight` for the direct implicit GEMM only, whatever the shape
    /// (benchmarks and tests compare it with the Winograd path).
    pub fn new_direct(shape: Conv2d, weight: &[f32]) -> Self {
        Self::new_with(shape, weight, false)
    }

    /// From packings made earlier (a prepacked weight file): `direct` is the
    /// implicit GEMM's `[(ky, kx, ci)][out]` operand, `winograd` the
    /// transformed filters, which a [`Self::has_winograd`] shape needs (both
    /// modes run them; a direct packing given with them is dropped) and
    /// others must not have.
    pub fn from_packings(
        shape: Conv2d,
        direct: Option<PackedB>,
        winograd: Option<Winograd3x3>,
    ) -> Result<Self, LayoutError> {
        let (ci, co, k) = (shape.in_channels, shape.out_channels, shape.kernel);
        if let Some(d) = &direct {
            if d.k() != k * k * ci || d.n() != co {
                return Err(LayoutError(format!(
                    "conv: direct packing is {}x{}, expected {}x{co}",
                    d.k(),
                    d.n(),
                    k * k * ci
                )));
            }
        }
        if let Some(wg) = &winograd {
            if wg.channels() != (ci, co) {
                return Err(LayoutError(format!(
                    "conv: Winograd filters for {:?} channels, expected ({ci}, {co})",
                    wg.channels()
                )));
            }
        }
        match (&winograd, Self::has_winograd(&shape), &direct) {
            (None, true, _) => Err(LayoutError(
                "conv: a 3x3 stride-1 convolution needs its Winograd filters".into(),
            )),
            (Some(_), false, _) => Err(LayoutError(format!(
                "conv: Winograd filters for a {k}x{k} stride-{} convolution",
                shape.stride
            ))),
            (None, false, None) => Err(LayoutError("conv: no direct packing".into())),
            _ => Ok(Self {
                shape,
                direct: if winograd.is_some() { None } else { direct },
                winograd,
            }),
        }
    }

    /// The direct implicit-GEMM packing, where kept.
    pub fn direct(&self) -> Option<&PackedB> {
        self.direct.as_ref()
    }

    /// The Winograd filters, where the shape has them.
    pub fn winograd(&self) -> Option<&Winograd3x3> {
        self.winograd.as_ref()
    }

    /// Bytes of the packed filters (both forms where there are two).
    pub fn packed_bytes(&self) -> usize {
        self.direct.as_ref().map_or(0, PackedB::bytes)
            + self.winograd.as_ref().map_or(0, Winograd3x3::packed_bytes)
    }

    /// Convolves `input` (`[h][w][in]`) into `out` (`[ho][wo][out]`, bias
    /// added), at `precision`.
    pub fn forward(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        precision: Precision,
    ) {
        let s = self.shape;
        let (ho, wo) = s.output_size(h, w);
        assert_eq!(
            input.len(),
            h * w * s.in_channels,
            "conv: input is not {h}x{w}x{}",
            s.in_channels
        );
        assert_eq!(
            out.len(),
            ho * wo * s.out_channels,
            "conv: output is not {ho}x{wo}x{}",
            s.out_channels
        );
        let fast = precision == Precision::Fast && fast_unit_kind().is_some();
        let direct = match (&self.direct, &self.winograd) {
            (_, Some(wg)) => return wg.forward(input, h, w, bias, out, precision),
            (Some(direct), None) => direct,
            (None, None) => unreachable!("PackedConv::new keeps at least one packing"),
        };
        // The fast mode rounds the input once (each value feeds k^2 taps)
        // and gathers bf16 patches straight into the GEMM's tiles.
        // The rounded copy's buffer is kept from call to call on this
        // thread (to_bf16_slice writes all of it): a fresh one per
        // convolution was megabytes allocated and zeroed each time.
        let mut rounded = ROUNDED_INPUT.take();
        if fast {
            if rounded.len() < input.len() {
                rounded.resize(input.len(), 0);
            }
            to_bf16_slice(input, &mut rounded[..input.len()]);
        }
        let src = Patches {
            x: input,
            x_bf16: fast.then(|| &rounded[..input.len()]),
            h,
            w,
            ho,
            wo,
            shape: s,
        };
        let epi = Epilogue {
            bias,
            act: Activation::None,
            accumulate: false,
        };
        gemm(&src, direct, out, s.out_channels, epi, precision);
        ROUNDED_INPUT.set(rounded);
    }
}

thread_local! {
    /// [`PackedConv::forward`]'s bf16 copy of its input (the fast mode).
    static ROUNDED_INPUT: std::cell::Cell<Vec<u16>> = const { std::cell::Cell::new(Vec::new()) };
}

/// The implicit im2col matrix: row = output pixel, column = (ky, kx, ci).
struct Patches<'a> {
    x: &'a [f32],
    /// `x` rounded to bf16, for the fast mode's GEMM.
    x_bf16: Option<&'a [u16]>,
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
    shape: Conv2d,
}

impl Patches<'_> {
    /// Walks row `row`'s depth range `k0..k0 + kc` one contiguous run at a
    /// time: `f(offset from k0, Some(input index) or None for zero padding,
    /// length)`. The taps (ky, kx..) of one kernel row read consecutive
    /// input pixels, so a run spans every in-image tap left in that row.
    #[inline]
    fn runs(
        &self,
        row: usize,
        k0: usize,
        kc: usize,
        mut f: impl FnMut(usize, Option<usize>, usize),
    ) {
        let Conv2d {
            in_channels: ci,
            kernel: k,
            stride,
            padding,
            ..
        } = self.shape;
        let (oy, ox) = (row / self.wo, row % self.wo);
        let mut d = k0;
        while d < k0 + kc {
            let (tap, c0) = (d / ci, d % ci);
            let kx = tap % k;
            let iy = (oy * stride + tap / k) as isize - padding as isize;
            let ix = (ox * stride + kx) as isize - padding as isize;
            let out_of_image = iy < 0 || ix < 0 || iy as usize >= self.h || ix as usize >= self.w;
            if out_of_image {
                let run = (ci - c0).min(k0 + kc - d);
                f(d - k0, None, run);
                d += run;
                continue;
            }
            let taps = (k - kx).min(self.w - ix as usize);
            let run = (taps * ci - c0).min(k0 + kc - d);
            f(
                d - k0,
                Some((iy as usize * self.w + ix as usize) * ci + c0),
                run,
            );
            d += run;
        }
    }
}

impl ASource for Patches<'_> {
    fn rows(&self) -> usize {
        self.ho * self.wo
    }
    fn depth(&self) -> usize {
        self.shape.kernel * self.shape.kernel * self.shape.in_channels
    }
    fn pack(&self, r0: usize, rows: usize, k0: usize, kc: usize, dst: &mut [f32]) {
        for (r, dst) in dst[..kc * rows].chunks_exact_mut(kc).enumerate() {
            if r0 + r >= self.rows() {
                dst.fill(0.0);
                continue;
            }
            self.runs(r0 + r, k0, kc, |at, src, len| match src {
                Some(i) => dst[at..at + len].copy_from_slice(&self.x[i..i + len]),
                None => dst[at..at + len].fill(0.0),
            });
        }
    }
    #[inline]
    fn pack_bf16(&self, r0: usize, dst: &mut [u16]) -> bool {
        let Some(xb) = self.x_bf16 else {
            return false;
        };
        let depth = self.depth();
        let blocks = depth.div_ceil(BF16_DEPTH);
        dst[..blocks * 32 * BF16_DEPTH].fill(0);
        for r in 0..32.min(self.rows().saturating_sub(r0)) {
            self.runs(r0 + r, 0, depth, |at, src, len| {
                let Some(i) = src else {
                    return; // zero padding: already zero
                };
                // Split the run at the 32-deep block boundaries.
                let mut done = 0;
                while done < len {
                    let k = at + done;
                    let seg = (BF16_DEPTH - k % BF16_DEPTH).min(len - done);
                    let o = (k / BF16_DEPTH) * 32 * BF16_DEPTH + r * BF16_DEPTH + k % BF16_DEPTH;
                    copy_short(&mut dst[o..o + seg], &xb[i + done..i + done + seg]);
                    done += seg;
                }
            });
        }
        true
    }
}

/// Naive reference convolution on HWC images (f64 accumulation) for tests;
/// `weight` is `[out][in][k][k]`.
pub fn conv2d_hwc_scalar(
    cfg: &Conv2d,
    input: &[f32],
    h: usize,
    w: usize,
    weight: &[f32],
    bias: Option<&[f32]>,
    out: &mut [f32],
) {
    let (ho, wo) = cfg.output_size(h, w);
    let (ci, co, k, s, p) = (
        cfg.in_channels,
        cfg.out_channels,
        cfg.kernel,
        cfg.stride,
        cfg.padding as isize,
    );
    for y in 0..ho {
        for x in 0..wo {
            for o in 0..co {
                let mut acc = bias.map_or(0.0, |b| b[o] as f64);
                for ky in 0..k {
                    for kx in 0..k {
                        let iy = (y * s + ky) as isize - p;
                        let ix = (x * s + kx) as isize - p;
                        if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                            continue;
                        }
                        for c in 0..ci {
                            acc += input[(iy as usize * w + ix as usize) * ci + c] as f64
                                * weight[((o * ci + c) * k + ky) * k + kx] as f64;
                        }
                    }
                }
                out[(y * wo + x) * co + o] = acc as f32;
            }
        }
    }
}
