//! The options a binding passes for one run, checked in one place.

use crate::error::{Error, Result};
use crate::tracker::{Precision, Resolution, TrackOptions};

/// `resolution` code: the weights' training resolution.
pub const RESOLUTION_MODEL: u32 = 0;
/// `resolution` code: the frames as given.
pub const RESOLUTION_NATIVE: u32 = 1;
/// `resolution` code: a chosen height x width.
pub const RESOLUTION_FIXED: u32 = 2;
/// `precision` code: f32 throughout, bit-identical for any thread count.
pub const PRECISION_EXACT: u32 = 0;
/// `precision` code: bf16 products where the CPU has a bf16 unit.
pub const PRECISION_FAST: u32 = 1;

/// One run's options as every binding exposes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    /// Refinement iterations per window (at least 1; the released models use 4).
    pub iters: usize,
    /// The resolution the model runs at.
    pub resolution: Resolution,
    /// Exact (f32) or fast (bf16 products) arithmetic.
    pub precision: Precision,
    /// Side of CoTracker's support grid of helper points (0: none; see
    /// [`crate::tracker::SupportGrid`]).
    pub support_grid: usize,
    /// Also track the time-reversed video for the frames before each
    /// query ([`crate::tracker::Backward`]).
    pub backward: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        let o = TrackOptions::default();
        Self {
            iters: o.iters,
            resolution: o.resolution,
            precision: o.precision,
            support_grid: 0,
            backward: false,
        }
    }
}

/// The largest support grid side (its points are tracked with the queries).
const MAX_SUPPORT_GRID: usize = 64;

impl RunOptions {
    /// Options from the numeric codes of the C and wasm interfaces
    /// (`RESOLUTION_*`, `PRECISION_*`; `height`, `width` for a fixed size).
    pub fn from_codes(
        iters: u32,
        resolution: u32,
        height: u32,
        width: u32,
        precision: u32,
    ) -> Result<Self> {
        let resolution = match resolution {
            RESOLUTION_MODEL => Resolution::Model,
            RESOLUTION_NATIVE => Resolution::Native,
            RESOLUTION_FIXED => Resolution::Fixed {
                height: height as usize,
                width: width as usize,
            },
            r => {
                return Err(invalid(
                    "options.resolution",
                    format!("code {r} is unknown (0: model, 1: native, 2: fixed)"),
                ))
            }
        };
        let precision = match precision {
            PRECISION_EXACT => Precision::Exact,
            PRECISION_FAST => Precision::Fast,
            p => {
                return Err(invalid(
                    "options.precision",
                    format!("code {p} is unknown (0: exact, 1: fast)"),
                ))
            }
        };
        let options = Self {
            iters: iters as usize,
            resolution,
            precision,
            ..Self::default()
        };
        options.check()?;
        Ok(options)
    }

    /// Options from the words of the command line and Python
    /// (`"model"`, `"native"`, `"HxW"`; `"exact"`, `"fast"`).
    pub fn from_words(iters: usize, resolution: &str, precision: &str) -> Result<Self> {
        let resolution = resolution
            .parse::<Resolution>()
            .map_err(|reason| invalid("resolution", reason))?;
        let precision = precision
            .parse::<Precision>()
            .map_err(|reason| invalid("precision", reason))?;
        let options = Self {
            iters,
            resolution,
            precision,
            ..Self::default()
        };
        options.check()?;
        Ok(options)
    }

    /// Checks the values: iterations at least 1, a fixed size with no zero
    /// side, a support grid of at most 64x64.
    pub fn check(&self) -> Result<()> {
        if self.iters == 0 {
            return Err(invalid("options.iters", "must be at least 1, got 0".into()));
        }
        if let Resolution::Fixed { height, width } = self.resolution {
            if height == 0 || width == 0 {
                return Err(invalid(
                    "options.resolution",
                    format!("{height}x{width} has a zero side"),
                ));
            }
        }
        if self.support_grid > MAX_SUPPORT_GRID {
            return Err(invalid(
                "options.support_grid",
                format!(
                    "must be at most {MAX_SUPPORT_GRID}, got {}",
                    self.support_grid
                ),
            ));
        }
        Ok(())
    }

    /// The tracker's options.
    pub fn track_options(&self) -> TrackOptions {
        TrackOptions {
            iters: self.iters,
            resolution: self.resolution,
            precision: self.precision,
        }
    }
}

fn invalid(option: &str, reason: String) -> Error {
    Error::InvalidOption {
        option: option.to_string(),
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_words_are_checked() {
        let o = RunOptions::from_codes(2, RESOLUTION_FIXED, 8, 12, PRECISION_FAST).unwrap();
        assert_eq!(
            o.resolution,
            Resolution::Fixed {
                height: 8,
                width: 12
            }
        );
        assert_eq!(o.precision, Precision::Fast);
        for (iters, res, h, w, p, says) in [
            (
                0,
                RESOLUTION_MODEL,
                0,
                0,
                PRECISION_EXACT,
                "options.iters must be at least 1",
            ),
            (
                4,
                7,
                0,
                0,
                PRECISION_EXACT,
                "options.resolution code 7 is unknown",
            ),
            (
                4,
                RESOLUTION_FIXED,
                0,
                8,
                PRECISION_EXACT,
                "0x8 has a zero side",
            ),
            (
                4,
                RESOLUTION_MODEL,
                0,
                0,
                2,
                "options.precision code 2 is unknown",
            ),
        ] {
            let e = RunOptions::from_codes(iters, res, h, w, p).unwrap_err();
            assert!(matches!(e, Error::InvalidOption { .. }), "{e:?}");
            assert!(e.to_string().contains(says), "{e}");
        }
        let o = RunOptions::from_words(4, "96x128", "exact").unwrap();
        assert_eq!(
            o.resolution,
            Resolution::Fixed {
                height: 96,
                width: 128
            }
        );
        assert!(RunOptions::from_words(4, "huge", "exact").is_err());
        assert!(RunOptions::from_words(4, "model", "half").is_err());
        let big = RunOptions {
            support_grid: 65,
            ..RunOptions::default()
        };
        assert!(big.check().unwrap_err().to_string().contains("at most 64"));
    }
}
