//! Regular grids of query points, placed as CoTracker's `grid_size` and
//! support grid place them.

/// An `size` x `size` grid of (x, y) pixel positions on a `height` x
/// `width` frame, row-major (y outer, x inner), as CoTracker's
/// `get_points_on_a_grid` places it: a margin of width / 64 from every
/// border (the same margin on both axes), `size` evenly spaced values in
/// [margin, W - margin] and [margin, H - margin]; one point at (W/2, H/2)
/// for `size` = 1. CoTracker computes the grid at the model's resolution
/// and scales it back; mvtap computes it on the frame as given (the same
/// points when the frame is at the model's resolution). Positions are
/// clamped to [0, W-1] x [0, H-1] so that tiny frames keep them inside.
pub fn grid_points(size: usize, height: usize, width: usize) -> Vec<[f32; 2]> {
    let (h, w) = (height as f64, width as f64);
    let clamp = |v: f64, side: f64| v.clamp(0.0, (side - 1.0).max(0.0)) as f32;
    if size == 1 {
        return vec![[clamp(w / 2.0, w), clamp(h / 2.0, h)]];
    }
    let margin = w / 64.0;
    // torch.linspace(a, b, n): a + (b - a) * i / (n - 1).
    let lin = |a: f64, b: f64, i: usize| a + (b - a) * i as f64 / (size - 1) as f64;
    let mut out = Vec::with_capacity(size * size);
    for i in 0..size {
        for j in 0..size {
            out.push([
                clamp(lin(margin, w - margin, j), w),
                clamp(lin(margin, h - margin, i), h),
            ]);
        }
    }
    out
}

/// Queries `[V][V*size*size][3]` (t, x, y): a [`grid_points`] grid on
/// frame `frame` of each view, each view's points queried in that view
/// only (the other views get the "not queried" frame `frames`): the same
/// pixel in two views is not the same scene point.
///
/// `size` must be at least 1 and at most the frame's shorter side (more
/// points than pixels along a side track nothing new); the array is
/// allocated fallibly, so an impossible size is an error, not an abort.
pub fn grid_queries(
    size: usize,
    views: usize,
    frames: usize,
    frame: usize,
    height: usize,
    width: usize,
) -> Result<Vec<f32>, String> {
    let side = height.min(width);
    if size == 0 || size > side {
        return Err(format!(
            "a {size}x{size} grid does not fit the {width}x{height} frames: the grid side must be in 1..={side}"
        ));
    }
    let len = size
        .checked_mul(size)
        .and_then(|g| g.checked_mul(views))
        .and_then(|n| n.checked_mul(views))
        .and_then(|n| n.checked_mul(3))
        .ok_or_else(|| format!("a {size}x{size} grid on {views} views overflows"))?;
    let mut q = Vec::new();
    q.try_reserve_exact(len).map_err(|_| {
        format!(
            "a {size}x{size} grid on {views} views needs {} MiB of queries, more than can be allocated",
            (len * 4) >> 20
        )
    })?;
    let grid = grid_points(size, height, width);
    for v in 0..views {
        for owner in 0..views {
            for p in &grid {
                if owner == v {
                    q.extend([frame as f32, p[0], p[1]]);
                } else {
                    q.extend([frames as f32, 0.0, 0.0]);
                }
            }
        }
    }
    Ok(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_cotracker_placement() {
        // 384x512, size 3: margin 8, x in {8, 256, 504}, y in {8, 192, 376}.
        let g = grid_points(3, 384, 512);
        assert_eq!(g.len(), 9);
        assert_eq!(g[0], [8.0, 8.0]);
        assert_eq!(g[1], [256.0, 8.0]);
        assert_eq!(g[5], [504.0, 192.0]);
        assert_eq!(g[8], [504.0, 376.0]);
        assert_eq!(grid_points(1, 384, 512), vec![[256.0, 192.0]]);
    }

    #[test]
    fn grid_queries_own_one_view_each() {
        let q = grid_queries(2, 2, 10, 0, 64, 64).unwrap();
        // V=2, N=8: view 0 queries points 0..4, view 1 points 4..8.
        assert_eq!(q.len(), 2 * 8 * 3);
        assert_eq!(q[0], 0.0);
        assert_eq!(q[4 * 3], 10.0);
        assert_eq!(q[(8 + 4) * 3], 0.0);
        assert_eq!(q[8 * 3], 10.0);
    }

    #[test]
    fn impossible_grids_are_errors_before_allocating() {
        assert!(grid_queries(0, 2, 10, 0, 64, 64).is_err());
        assert!(grid_queries(65, 2, 10, 0, 64, 64).is_err());
        assert!(grid_queries(64, 2, 10, 0, 64, 64).is_ok());
        let e = grid_queries(100_000, 4, 10, 0, usize::MAX, usize::MAX).unwrap_err();
        assert!(e.contains("MiB") || e.contains("overflows"), "{e}");
    }
}
