//! Linear layers and layer norms holding borrowed weights.

use kernels::gemm::linear;
use kernels::norm::layer_norm;

use crate::error::Result;
use crate::weights::{Tensor, WeightPath};

/// `nn.Linear`: y = x W^T + b, W stored `[out][in]`.
pub struct Linear {
    weight: Tensor,
    bias: Option<Tensor>,
    pub in_features: usize,
    pub out_features: usize,
}

impl Linear {
    /// Loads `{path}.weight` (`[out][in]`) and `{path}.bias` (`[out]`).
    pub fn load(path: &WeightPath, in_features: usize, out_features: usize) -> Result<Self> {
        Ok(Self {
            weight: path.get("weight", &[out_features, in_features])?,
            bias: Some(path.get("bias", &[out_features])?),
            in_features,
            out_features,
        })
    }

    /// Applies the layer to `rows` rows of `x` (`[rows][in]`), into `out`
    /// (resized to `[rows][out]`).
    pub fn forward(&self, x: &[f32], rows: usize, out: &mut Vec<f32>) {
        out.resize(rows * self.out_features, 0.0);
        linear(
            x,
            self.weight.data(),
            self.bias.as_ref().map(Tensor::data),
            out,
            rows,
            self.in_features,
            self.out_features,
        );
    }
}

/// `nn.LayerNorm` with a learned gain and bias.
pub struct LayerNormAffine {
    weight: Tensor,
    bias: Tensor,
    eps: f32,
}

impl LayerNormAffine {
    /// Loads `{path}.weight` and `{path}.bias` of width `dim`.
    pub fn load(path: &WeightPath, dim: usize, eps: f32) -> Result<Self> {
        Ok(Self {
            weight: path.get("weight", &[dim])?,
            bias: path.get("bias", &[dim])?,
            eps,
        })
    }

    /// Normalises each row of `x` into `out`.
    pub fn forward(&self, x: &[f32], out: &mut [f32]) {
        layer_norm(
            x,
            out,
            self.weight.shape()[0],
            self.eps,
            Some((self.weight.data(), self.bias.data())),
        );
    }
}

/// Layer norm without affine parameters.
pub fn layer_norm_plain(x: &[f32], out: &mut Vec<f32>, cols: usize, eps: f32) {
    out.resize(x.len(), 0.0);
    layer_norm(x, out, cols, eps, None);
}
