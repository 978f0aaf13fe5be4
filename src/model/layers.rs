//! Linear layers (weights packed once at load for the GEMM) and layer norms
//! (weights borrowed from the store).

use std::ops::Range;

use kernels::activation::Activation;
use kernels::gemm::{gemm, Epilogue, PackedB, Precision, RowMajor};
use kernels::norm::layer_norm;

use crate::error::Result;
use crate::weights::{Tensor, WeightPath};

/// `nn.Linear`: y = x W^T + b. W (`[out][in]` in the checkpoint) is packed
/// once into GEMM panels, an owned copy the model counts in
/// [`Linear::packed_bytes`] (none when a prepacked file's panels are read in
/// place); the bias stays a view into the store.
pub struct Linear {
    packed: PackedB,
    bias: Option<Tensor>,
    pub in_features: usize,
    pub out_features: usize,
}

impl Linear {
    /// Loads `{path}.weight` (`[out][in]`) and `{path}.bias` (`[out]`).
    pub fn load(path: &WeightPath, in_features: usize, out_features: usize) -> Result<Self> {
        Ok(Self {
            packed: path.packed_linear("weight", out_features, in_features)?,
            bias: Some(path.get("bias", &[out_features])?),
            in_features,
            out_features,
        })
    }

    /// Applies the layer to `rows` rows of `x` (`[rows][in]`), into `out`
    /// (resized to `[rows][out]`), at `precision`.
    pub fn forward(&self, x: &[f32], rows: usize, out: &mut Vec<f32>, precision: Precision) {
        out.resize(rows * self.out_features, 0.0);
        self.forward_into(
            x,
            self.in_features,
            rows,
            out,
            self.out_features,
            Activation::None,
            false,
            precision,
        );
    }

    /// `rows` rows of `x` (row stride `x_ld`) into `out` (row stride
    /// `out_ld`): `act(x W^T + b)`, added to `out` when `accumulate`, at
    /// `precision`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_into(
        &self,
        x: &[f32],
        x_ld: usize,
        rows: usize,
        out: &mut [f32],
        out_ld: usize,
        act: Activation,
        accumulate: bool,
        precision: Precision,
    ) {
        let epi = Epilogue {
            bias: self.bias.as_ref().map(Tensor::data),
            act,
            accumulate,
        };
        gemm(
            &RowMajor::new(x, rows, self.in_features, x_ld),
            &self.packed,
            out,
            out_ld,
            epi,
            precision,
        );
    }

    /// The same rows of `x` (`[rows][in]`) and `out` (`[rows][out]`), one
    /// GEMM per range: `act(x W^T + b)`, added to `out` when `accumulate`,
    /// at `precision`.
    pub fn forward_rows(
        &self,
        x: &[f32],
        rows: &[Range<usize>],
        out: &mut [f32],
        act: Activation,
        accumulate: bool,
        precision: Precision,
    ) {
        let (i, o) = (self.in_features, self.out_features);
        for r in rows {
            self.forward_into(
                &x[r.start * i..],
                i,
                r.len(),
                &mut out[r.start * o..],
                o,
                act,
                accumulate,
                precision,
            );
        }
    }

    /// Bytes of the packed weight copy.
    pub fn packed_bytes(&self) -> usize {
        self.packed.bytes()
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
