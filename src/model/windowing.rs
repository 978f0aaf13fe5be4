//! Sliding windows over time (MV-TAP): S frames per window, advancing by
//! step = S / 2.

/// Start frames of the windows that cover `frames` frames.
///
/// The reference computes `(T - S + step - 1) // step + 1` windows, which is
/// zero (and returns all-zero tracks) when T <= step. mvtap runs one window
/// in that case instead, so short videos get real tracks.
pub fn window_starts(frames: usize, window: usize) -> Vec<usize> {
    let step = (window / 2).max(1);
    let t = frames as i64;
    let (s, st) = (window as i64, step as i64);
    let count = ((t - s + st - 1).div_euclid(st) + 1).max(1) as usize;
    (0..count).map(|w| w * step).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_the_reference_formula() {
        assert_eq!(window_starts(20, 16), vec![0, 8]);
        assert_eq!(window_starts(12, 8), vec![0, 4]);
        assert_eq!(window_starts(9, 8), vec![0, 4]);
        assert_eq!(window_starts(16, 16), vec![0]);
        assert_eq!(window_starts(9, 16), vec![0]);
        // T <= step: the reference runs none; mvtap runs one.
        assert_eq!(window_starts(8, 16), vec![0]);
        assert_eq!(window_starts(1, 16), vec![0]);
        assert_eq!(window_starts(33, 16), vec![0, 8, 16, 24]);
    }
}
