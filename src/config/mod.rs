//! Model configuration: the fields of a fixture's `case.json` `config`, the
//! JSON stored under the safetensors metadata key `config`.

pub(crate) mod params;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which network the weights describe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// MV-TAP: sliding windows, optional view attention and camera embedding.
    Mvtap,
    /// CoTracker3 offline: each view on its own, the whole video one window.
    #[serde(rename = "cotracker3_offline")]
    Cotracker3Offline,
}

/// How `grid_sample` treats samples outside the feature map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PaddingMode {
    /// Clamp to the edge (the released models).
    Border,
    /// Zero outside the map.
    Zeros,
}

/// Every hyper-parameter the forward pass depends on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Which network: MV-TAP (multi-view, camera-aware) or CoTracker3 offline.
    pub family: Family,
    /// Channels C of the encoder output (feature maps).
    pub latent_dim: usize,
    /// Width Hd of the refiner's tokens; must be 48 * `num_heads`.
    pub hidden_size: usize,
    /// Attention heads of every attention layer (each [`HEAD_DIM`] wide).
    pub num_heads: usize,
    /// Hidden width of each MLP as a multiple of `hidden_size`.
    pub mlp_ratio: f64,
    /// Learned virtual tracks the point tokens attend through.
    pub num_virtual_tracks: usize,
    /// Number of time (per-track, along frames) attention blocks.
    pub time_depth: usize,
    /// Number of space (virtual-track) attention blocks.
    pub space_depth: usize,
    /// Number of view blocks (used only when `view_attention`).
    pub view_depth: usize,
    /// Whether the refiner attends across views (MV-TAP).
    pub view_attention: bool,
    /// Whether per-pixel camera rays (Plücker coordinates) are embedded
    /// (MV-TAP; needs cameras in the scene).
    pub camera_embedding: bool,
    /// Frames per window S (MV-TAP) or rows of the stored time embedding.
    pub window_len: usize,
    /// Pixels per feature-map cell.
    pub stride: usize,
    /// Levels of the feature pyramid the correlation samples (each half the
    /// previous resolution).
    pub corr_levels: usize,
    /// Correlation radius r in feature cells: a (2r + 1) x (2r + 1) window.
    pub corr_radius: usize,
    /// (H, W) in pixels the weights were trained at.
    pub model_resolution: [usize; 2],
    /// How feature sampling treats positions outside the map.
    pub padding_mode: PaddingMode,
}

/// Channels of each head in every attention layer (fixed by the architecture).
pub const HEAD_DIM: usize = 48;
/// Output width of `corr_mlp` per pyramid level.
pub const CORR_EMB: usize = 256;
/// Hidden width of `corr_mlp`.
pub const CORR_HIDDEN: usize = 384;
/// Motion features: 4 displacements plus sin and cos at 10 octaves each.
pub const MOTION_DIM: usize = 84;

impl ModelConfig {
    /// The released MV-TAP configuration (30.7 M parameters).
    pub fn mvtap_released() -> Self {
        Self {
            family: Family::Mvtap,
            latent_dim: 128,
            hidden_size: 384,
            num_heads: 8,
            mlp_ratio: 4.0,
            num_virtual_tracks: 64,
            time_depth: 3,
            space_depth: 3,
            view_depth: 3,
            view_attention: true,
            camera_embedding: true,
            window_len: 16,
            stride: 4,
            corr_levels: 4,
            corr_radius: 3,
            model_resolution: [384, 512],
            padding_mode: PaddingMode::Border,
        }
    }

    /// The released CoTracker3 offline configuration (`scaled_offline.pth`).
    pub fn cotracker3_offline_released() -> Self {
        Self {
            family: Family::Cotracker3Offline,
            view_depth: 0,
            view_attention: false,
            camera_embedding: false,
            window_len: 60,
            ..Self::mvtap_released()
        }
    }

    /// Side of the square support grid, 2r + 1.
    pub fn support(&self) -> usize {
        2 * self.corr_radius + 1
    }

    /// Width D of the refiner's input: vis, conf, correlations, motion.
    pub fn input_dim(&self) -> usize {
        2 + self.corr_levels * CORR_EMB + MOTION_DIM
    }

    /// Hidden width of every transformer MLP.
    pub fn mlp_hidden(&self) -> usize {
        (self.hidden_size as f64 * self.mlp_ratio) as usize
    }

    /// Whether view blocks run (MV-TAP with view attention on).
    pub fn uses_view_blocks(&self) -> bool {
        self.family == Family::Mvtap && self.view_attention && self.view_depth > 0
    }

    /// Whether the Plücker camera embedding is added.
    pub fn uses_camera(&self) -> bool {
        self.family == Family::Mvtap && self.camera_embedding
    }

    /// Checks that the numbers describe a network that can be built.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if self.num_heads == 0 || self.hidden_size != HEAD_DIM * self.num_heads {
            return bad(format!(
                "hidden_size {} must be {} x num_heads ({})",
                self.hidden_size, HEAD_DIM, self.num_heads
            ));
        }
        if self.latent_dim < 4 || !self.latent_dim.is_multiple_of(4) {
            return bad(format!(
                "latent_dim {} must be a positive multiple of 4",
                self.latent_dim
            ));
        }
        if self.stride != 4 {
            return bad(format!(
                "stride {} is not supported (the encoder downsamples by 4)",
                self.stride
            ));
        }
        if self.corr_levels == 0 || self.corr_radius == 0 {
            return bad("corr_levels and corr_radius must be positive".into());
        }
        if self.window_len < 2 {
            return bad(format!("window_len {} must be at least 2", self.window_len));
        }
        if self.time_depth == 0 || self.space_depth == 0 || self.time_depth != self.space_depth {
            return bad(format!(
                "time_depth {} and space_depth {} must be equal and positive",
                self.time_depth, self.space_depth
            ));
        }
        if self.uses_view_blocks() && self.view_depth != self.time_depth {
            return bad(format!(
                "view_depth {} must equal time_depth {} when view attention is on",
                self.view_depth, self.time_depth
            ));
        }
        if !(self.mlp_ratio > 0.0 && self.mlp_ratio.is_finite()) || self.mlp_hidden() == 0 {
            return bad(format!("mlp_ratio {} must be positive", self.mlp_ratio));
        }
        if self.num_virtual_tracks == 0 {
            return bad("num_virtual_tracks must be positive".into());
        }
        let [h, w] = self.model_resolution;
        if h == 0 || w == 0 || h % self.stride != 0 || w % self.stride != 0 {
            return bad(format!(
                "model_resolution {h}x{w} must be positive and divisible by stride {}",
                self.stride
            ));
        }
        Ok(())
    }

    /// Infers the configuration from tensor names and shapes (a state dict
    /// without `config` metadata). Sizes come from the shapes; what shapes
    /// cannot tell (stride, model resolution, padding) takes the released
    /// defaults. The family is `mvtap` when view blocks or `cam_proj` are
    /// present, CoTracker3 offline otherwise; `family` overrides that.
    pub fn infer(tensors: &[(&str, &[usize])], family: Option<Family>) -> Result<Self> {
        let shape = |name: &str| -> Result<&[usize]> {
            tensors
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, s)| *s)
                .ok_or_else(|| Error::MissingTensor {
                    name: name.to_string(),
                })
        };
        let dim = |name: &str, axis: usize| -> Result<usize> {
            let s = shape(name)?;
            s.get(axis).copied().ok_or_else(|| {
                Error::WeightFormat(format!(
                    "tensor `{name}` has shape {s:?}, needs axis {axis}"
                ))
            })
        };
        let count = |prefix: &str| -> usize {
            let mut n = 0;
            while tensors
                .iter()
                .any(|(name, _)| name.starts_with(&format!("{prefix}.{n}.")))
            {
                n += 1;
            }
            n
        };
        let view_depth = count("updateformer.view_blocks");
        let camera = tensors.iter().any(|(n, _)| *n == "cam_proj.weight");
        let family = family.unwrap_or(if view_depth > 0 || camera {
            Family::Mvtap
        } else {
            Family::Cotracker3Offline
        });
        let hidden_size = dim("updateformer.input_transform.weight", 0)?;
        let input_dim = dim("updateformer.input_transform.weight", 1)?;
        let corr_in = dim("corr_mlp.fc1.weight", 1)?;
        let support = (1..16).find(|s| s * s * s * s == corr_in).ok_or_else(|| {
            Error::WeightFormat(format!(
                "corr_mlp.fc1.weight has {corr_in} inputs, not (2r+1)^4"
            ))
        })?;
        if input_dim < 2 + MOTION_DIM || !(input_dim - 2 - MOTION_DIM).is_multiple_of(CORR_EMB) {
            return Err(Error::WeightFormat(format!(
                "updateformer.input_transform.weight has {input_dim} inputs, not 86 + 256 x levels"
            )));
        }
        let defaults = Self::mvtap_released();
        let cfg = Self {
            family,
            latent_dim: dim("fnet.conv3.weight", 0)?,
            hidden_size,
            num_heads: hidden_size / HEAD_DIM,
            mlp_ratio: dim("updateformer.time_blocks.0.mlp.fc1.weight", 0)? as f64
                / hidden_size as f64,
            num_virtual_tracks: dim("updateformer.virual_tracks", 1)?,
            time_depth: count("updateformer.time_blocks"),
            space_depth: count("updateformer.space_virtual_blocks"),
            view_depth,
            view_attention: view_depth > 0,
            camera_embedding: camera,
            window_len: dim("time_emb", 1)?,
            stride: defaults.stride,
            corr_levels: (input_dim - 2 - MOTION_DIM) / CORR_EMB,
            corr_radius: (support - 1) / 2,
            model_resolution: defaults.model_resolution,
            padding_mode: defaults.padding_mode,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_fixture_config_json() {
        let text = r#"{"camera_embedding": true, "corr_levels": 4, "corr_radius": 3, "family": "mvtap", "hidden_size": 96, "latent_dim": 32, "mlp_ratio": 4.0, "model_resolution": [96, 128], "num_heads": 2, "num_virtual_tracks": 8, "padding_mode": "border", "space_depth": 1, "stride": 4, "time_depth": 1, "view_attention": true, "view_depth": 1, "window_len": 8}"#;
        let cfg: ModelConfig = serde_json::from_str(text).unwrap();
        assert_eq!(cfg.hidden_size, 96);
        assert_eq!(cfg.model_resolution, [96, 128]);
        assert_eq!(cfg.input_dim(), 1110);
        cfg.validate().unwrap();
    }

    #[test]
    fn rejects_bad_heads() {
        let cfg = ModelConfig {
            num_heads: 7,
            ..ModelConfig::mvtap_released()
        };
        assert!(matches!(cfg.validate(), Err(Error::Config(_))));
    }
}
