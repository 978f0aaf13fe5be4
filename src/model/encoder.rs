//! The CNN encoder (`fnet`, CoTracker's BasicEncoder): one frame in, a
//! `latent_dim`-channel map at 1/4 resolution out. Activations are HWC
//! (`[h][w][c]`) throughout: each convolution is one implicit GEMM over the
//! output pixels (the exact mode's 3x3 stride-1 convolutions, most of the
//! work, are Winograd F(2x2, 3x3): `kernels::winograd`), and the output is
//! already in the layout sampling wants.

use kernels::conv::{Conv2d, PackedConv};
use kernels::gemm::Precision;
use kernels::norm::instance_norm_hwc;
use kernels::resize::resize_bilinear_hwc;

use crate::error::Result;
use crate::weights::{Tensor, WeightPath};

const IN_EPS: f32 = 1e-5;

/// A convolution: filters packed once for the GEMM, bias borrowed.
struct Conv {
    packed: PackedConv,
    bias: Tensor,
}

impl Conv {
    fn load(
        path: &WeightPath,
        cin: usize,
        cout: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        let shape = Conv2d {
            in_channels: cin,
            out_channels: cout,
            kernel,
            stride,
            padding,
        };
        Ok(Self {
            packed: path.packed_conv("weight", shape)?,
            bias: path.get("bias", &[cout])?,
        })
    }

    /// Writes the output `[ho][wo][out]` into `out` (resized; every value
    /// is overwritten, so a reused buffer needs no clearing) and returns
    /// (ho, wo).
    fn forward_into(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        p: Precision,
        out: &mut Vec<f32>,
    ) -> (usize, usize) {
        let (ho, wo) = self.shape().output_size(h, w);
        out.resize(self.shape().out_channels * ho * wo, 0.0);
        self.packed.forward(x, h, w, Some(self.bias.data()), out, p);
        (ho, wo)
    }

    fn shape(&self) -> &Conv2d {
        &self.packed.shape
    }

    fn packed_bytes(&self) -> usize {
        self.packed.packed_bytes()
    }
}

/// conv3x3(stride) -> IN -> ReLU -> conv3x3 -> IN -> ReLU, plus a shortcut
/// (conv1x1(stride) -> IN when strided), then ReLU of the sum.
struct ResidualBlock {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

impl ResidualBlock {
    fn load(path: &WeightPath, cin: usize, cout: usize, stride: usize) -> Result<Self> {
        Ok(Self {
            conv1: Conv::load(&path.pp("conv1"), cin, cout, 3, stride, 1)?,
            conv2: Conv::load(&path.pp("conv2"), cout, cout, 3, 1, 1)?,
            downsample: if stride == 1 {
                None
            } else {
                Some(Conv::load(
                    &path.pp("downsample").pp(0),
                    cin,
                    cout,
                    1,
                    stride,
                    0,
                )?)
            },
        })
    }

    /// The block on `x` (`[h][w][cin]`) into `y`, with `t` and `s` as
    /// scratch; returns (ho, wo).
    #[allow(clippy::too_many_arguments)]
    fn forward_into(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        p: Precision,
        y: &mut Vec<f32>,
        t: &mut Vec<f32>,
        s: &mut Vec<f32>,
    ) -> (usize, usize) {
        let c = self.conv1.shape().out_channels;
        let (ho, wo) = self.conv1.forward_into(x, h, w, p, t);
        instance_norm_hwc(t, ho * wo, c, IN_EPS, true);
        self.conv2.forward_into(t, ho, wo, p, y);
        instance_norm_hwc(y, ho * wo, c, IN_EPS, true);
        match &self.downsample {
            Some(d) => {
                d.forward_into(x, h, w, p, s);
                instance_norm_hwc(s, ho * wo, c, IN_EPS, false);
                for (a, b) in y.iter_mut().zip(s.iter()) {
                    *a = (*a + b).max(0.0);
                }
            }
            None => {
                for (a, b) in y.iter_mut().zip(x) {
                    *a = (*a + b).max(0.0);
                }
            }
        }
        (ho, wo)
    }
}

/// Activation buffers the encoder reuses from frame to frame: allocating
/// (and zeroing) every convolution's output anew cost page faults and
/// memsets, and the freed buffers fragmented the heap between the
/// long-lived feature maps (W2's peak RSS was ~40 MB higher than its heap).
#[derive(Default)]
pub struct EncoderScratch {
    x: Vec<f32>,
    y: Vec<f32>,
    t: Vec<f32>,
    s: Vec<f32>,
    cat: Vec<f32>,
}

/// The encoder. Input: one frame `[H][W][3]` scaled to [-1, 1]; output
/// `[H/4][W/4][latent_dim]` (before L2 normalisation).
pub struct Encoder {
    conv1: Conv,
    layers: Vec<Vec<ResidualBlock>>,
    layer_channels: [usize; 4],
    conv2: Conv,
    conv3: Conv,
    stride: usize,
}

impl Encoder {
    /// Loads `fnet.*` for `latent_dim` output channels.
    pub fn load(path: &WeightPath, latent_dim: usize, stride: usize) -> Result<Self> {
        let c = latent_dim;
        let chans = [c / 2, c / 4 * 3, c, c];
        let strides = [1, 2, 2, 2];
        let mut layers = Vec::new();
        let mut cin = c / 2;
        for (i, (&co, &st)) in chans.iter().zip(&strides).enumerate() {
            let p = path.pp(format!("layer{}", i + 1));
            layers.push(vec![
                ResidualBlock::load(&p.pp(0), cin, co, st)?,
                ResidualBlock::load(&p.pp(1), co, co, 1)?,
            ]);
            cin = co;
        }
        let cat: usize = chans.iter().sum();
        Ok(Self {
            conv1: Conv::load(&path.pp("conv1"), 3, c / 2, 7, 2, 3)?,
            layers,
            layer_channels: chans,
            conv2: Conv::load(&path.pp("conv2"), cat, 2 * c, 3, 1, 1)?,
            conv3: Conv::load(&path.pp("conv3"), 2 * c, c, 1, 1, 0)?,
            stride,
        })
    }

    /// Bytes of packed filters held.
    pub fn packed_bytes(&self) -> usize {
        let blocks: usize = self
            .layers
            .iter()
            .flatten()
            .map(|b| {
                b.conv1.packed_bytes()
                    + b.conv2.packed_bytes()
                    + b.downsample.as_ref().map_or(0, Conv::packed_bytes)
            })
            .sum();
        blocks + self.conv1.packed_bytes() + self.conv2.packed_bytes() + self.conv3.packed_bytes()
    }

    /// Multiply-adds x 2 of all convolutions on one `h` x `w` frame.
    pub fn flops(&self, h: usize, w: usize) -> f64 {
        let conv = |c: &Conv, h: usize, w: usize| -> (f64, usize, usize) {
            let (ho, wo) = c.shape().output_size(h, w);
            (c.shape().flops(h, w), ho, wo)
        };
        let (mut total, mut hh, mut ww) = conv(&self.conv1, h, w);
        for layer in &self.layers {
            for b in layer {
                let (f1, ho, wo) = conv(&b.conv1, hh, ww);
                let (f2, _, _) = conv(&b.conv2, ho, wo);
                total += f1 + f2;
                if let Some(d) = &b.downsample {
                    total += conv(d, hh, ww).0;
                }
                hh = ho;
                ww = wo;
            }
        }
        let (h4, w4) = (h / self.stride, w / self.stride);
        total + conv(&self.conv2, h4, w4).0 + conv(&self.conv3, h4, w4).0
    }

    /// Encodes one frame (`[h][w][3]`, values in [-1, 1]) into
    /// `[h/4][w/4][latent_dim]`, the convolutions at `p`, with `scratch`'s
    /// buffers for the activations.
    pub fn forward(
        &self,
        frame: &[f32],
        h: usize,
        w: usize,
        p: Precision,
        scratch: &mut EncoderScratch,
    ) -> Vec<f32> {
        let EncoderScratch { x, y, t, s, cat } = scratch;
        let (h4, w4) = (h / self.stride, w / self.stride);
        let (mut hh, mut ww) = self.conv1.forward_into(frame, h, w, p, x);
        instance_norm_hwc(x, hh * ww, self.conv1.shape().out_channels, IN_EPS, true);
        let cat_c: usize = self.layer_channels.iter().sum();
        // Every value of `cat` is written by the resizes below.
        cat.resize(cat_c * h4 * w4, 0.0);
        let mut c0 = 0;
        for (layer, &ch) in self.layers.iter().zip(&self.layer_channels) {
            for block in layer {
                let (ho, wo) = block.forward_into(x, hh, ww, p, y, t, s);
                std::mem::swap(x, y);
                hh = ho;
                ww = wo;
            }
            resize_bilinear_hwc(x, hh, ww, ch, h4, w4, cat, cat_c, c0);
            c0 += ch;
        }
        let c2 = self.conv2.shape().out_channels;
        self.conv2.forward_into(cat, h4, w4, p, y);
        instance_norm_hwc(y, h4 * w4, c2, IN_EPS, true);
        // The output becomes a long-lived feature map: a fresh buffer.
        let mut out = Vec::new();
        self.conv3.forward_into(y, h4, w4, p, &mut out);
        out
    }
}
