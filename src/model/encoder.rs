//! The CNN encoder (`fnet`, CoTracker's BasicEncoder): one frame in, a
//! `latent_dim`-channel map at 1/4 resolution out.

use kernels::conv::Conv2d;
use kernels::norm::instance_norm;
use kernels::resize::resize_bilinear_chw;

use crate::error::Result;
use crate::weights::{Tensor, WeightPath};

const IN_EPS: f32 = 1e-5;

/// A convolution with its weights.
struct Conv {
    shape: Conv2d,
    weight: Tensor,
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
        Ok(Self {
            shape: Conv2d {
                in_channels: cin,
                out_channels: cout,
                kernel,
                stride,
                padding,
            },
            weight: path.get("weight", &[cout, cin, kernel, kernel])?,
            bias: path.get("bias", &[cout])?,
        })
    }

    /// Returns the output planes and their (h, w).
    fn forward(&self, x: &[f32], h: usize, w: usize) -> (Vec<f32>, usize, usize) {
        let (ho, wo) = self.shape.output_size(h, w);
        let mut out = vec![0f32; self.shape.out_channels * ho * wo];
        self.shape.forward(
            x,
            h,
            w,
            self.weight.data(),
            Some(self.bias.data()),
            &mut out,
        );
        (out, ho, wo)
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

    fn forward(&self, x: &[f32], h: usize, w: usize) -> (Vec<f32>, usize, usize) {
        let (mut y, ho, wo) = self.conv1.forward(x, h, w);
        instance_norm(&mut y, ho * wo, IN_EPS, true);
        let (mut y, _, _) = self.conv2.forward(&y, ho, wo);
        instance_norm(&mut y, ho * wo, IN_EPS, true);
        match &self.downsample {
            Some(d) => {
                let (mut s, _, _) = d.forward(x, h, w);
                instance_norm(&mut s, ho * wo, IN_EPS, false);
                for (a, b) in y.iter_mut().zip(&s) {
                    *a = (*a + b).max(0.0);
                }
            }
            None => {
                for (a, b) in y.iter_mut().zip(x) {
                    *a = (*a + b).max(0.0);
                }
            }
        }
        (y, ho, wo)
    }
}

/// The encoder. Input: one frame `[3][H][W]` scaled to [-1, 1]; output
/// `[latent_dim][H/4][W/4]` (before L2 normalisation).
pub struct Encoder {
    conv1: Conv,
    layers: Vec<Vec<ResidualBlock>>,
    layer_channels: [usize; 4],
    conv2: Conv,
    conv3: Conv,
    pub latent_dim: usize,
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
            latent_dim: c,
            stride,
        })
    }

    /// Multiply-adds x 2 of all convolutions on one `h` x `w` frame.
    pub fn flops(&self, h: usize, w: usize) -> f64 {
        let conv = |c: &Conv, h: usize, w: usize| -> (f64, usize, usize) {
            let (ho, wo) = c.shape.output_size(h, w);
            let k = c.shape.kernel;
            (
                2.0 * (c.shape.out_channels * c.shape.in_channels * k * k * ho * wo) as f64,
                ho,
                wo,
            )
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

    /// Encodes one frame (`[3][h][w]`, values in [-1, 1]) into
    /// `[latent_dim][h/4][w/4]`.
    pub fn forward(&self, frame: &[f32], h: usize, w: usize) -> Vec<f32> {
        let (h4, w4) = (h / self.stride, w / self.stride);
        let (mut x, mut hh, mut ww) = self.conv1.forward(frame, h, w);
        instance_norm(&mut x, hh * ww, IN_EPS, true);
        let cat_c: usize = self.layer_channels.iter().sum();
        let mut cat = vec![0f32; cat_c * h4 * w4];
        let mut c0 = 0;
        for (layer, &ch) in self.layers.iter().zip(&self.layer_channels) {
            for block in layer {
                let (y, ho, wo) = block.forward(&x, hh, ww);
                x = y;
                hh = ho;
                ww = wo;
            }
            let dst = &mut cat[c0 * h4 * w4..(c0 + ch) * h4 * w4];
            resize_bilinear_chw(&x, ch, hh, ww, h4, w4, dst);
            c0 += ch;
        }
        let (mut y, _, _) = self.conv2.forward(&cat, h4, w4);
        instance_norm(&mut y, h4 * w4, IN_EPS, true);
        let (out, _, _) = self.conv3.forward(&y, h4, w4);
        out
    }
}
