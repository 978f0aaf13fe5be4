//! Motion and time embeddings of the refiner input.

use crate::config::MOTION_DIM;

/// Octaves of the sinusoidal motion encoding.
const OCTAVES: usize = 10;

/// Motion features of one track in one frame from the 4-vector
/// (fwd_x, fwd_y, bwd_x, bwd_y) of displacements already divided by the
/// feature-map size: [x, sin(x 2^k), sin(x 2^k + pi/2)], groups k-major then
/// component (index k*4 + c). Computed in f64 (the angles reach 2^9 |x|).
pub fn motion_encoding(x: [f64; 4], out: &mut [f32]) {
    debug_assert_eq!(out.len(), MOTION_DIM);
    for c in 0..4 {
        out[c] = x[c] as f32;
    }
    for k in 0..OCTAVES {
        let scale = (1u32 << k) as f64;
        for c in 0..4 {
            let a = x[c] * scale;
            out[4 + k * 4 + c] = a.sin() as f32;
            out[4 + OCTAVES * 4 + k * 4 + c] = (a + 0.5 * std::f64::consts::PI).sin() as f32;
        }
    }
}

/// Resamples the `[rows][dim]` time-embedding table to `frames` rows by
/// linear interpolation with `align_corners=False` (identity when equal).
pub fn resample_time_embedding(table: &[f32], rows: usize, dim: usize, frames: usize) -> Vec<f32> {
    if frames == rows {
        return table.to_vec();
    }
    let scale = rows as f64 / frames as f64;
    let mut out = vec![0f32; frames * dim];
    for i in 0..frames {
        let src = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
        let i0 = (src.floor() as usize).min(rows - 1);
        let i1 = (i0 + 1).min(rows - 1);
        let l1 = (src - i0 as f64) as f32;
        let l0 = 1.0 - l1;
        for d in 0..dim {
            out[i * dim + d] = l0 * table[i0 * dim + d] + l1 * table[i1 * dim + d];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_encoding_layout_is_value_then_sines_then_cosines() {
        let x = [0.0, 0.25, -0.5, 1.0];
        let mut out = vec![f32::NAN; MOTION_DIM];
        motion_encoding(x, &mut out);
        assert_eq!(&out[..4], &[0.0, 0.25, -0.5, 1.0]);
        for k in 0..OCTAVES {
            for c in 0..4 {
                let a = x[c] * (1u32 << k) as f64;
                let (s, co) = (out[4 + k * 4 + c], out[4 + OCTAVES * 4 + k * 4 + c]);
                assert_eq!(s, a.sin() as f32, "sin k={k} c={c}");
                assert!((co as f64 - a.cos()).abs() < 1e-6, "cos k={k} c={c}");
            }
        }
        // A zero displacement: every sine 0, every cosine 1.
        assert_eq!(out[4], 0.0);
        assert_eq!(out[4 + OCTAVES * 4], 1.0);
    }

    #[test]
    fn time_embedding_resamples_with_half_pixel_centres() {
        // Two rows to four frames (align_corners=False): the ends copy the
        // end rows, the middle frames blend 3:1 and 1:3.
        let table = [0.0, 10.0, 4.0, 30.0];
        let out = resample_time_embedding(&table, 2, 2, 4);
        assert_eq!(out, vec![0.0, 10.0, 1.0, 15.0, 3.0, 25.0, 4.0, 30.0]);
        // Equal lengths: the table itself; one frame: the middle.
        assert_eq!(resample_time_embedding(&table, 2, 2, 2), table.to_vec());
        assert_eq!(resample_time_embedding(&table, 2, 2, 1), vec![2.0, 20.0]);
    }
}
