//! Lens distortion, OpenCV's model with coefficients (k1, k2, p1, p2, k3).
//!
//! Distortion maps *normalised* image coordinates (x, y) = ((u - cx) / fx,
//! (v - cy) / fy) of an ideal pinhole camera to the normalised coordinates
//! the lens actually images them at:
//!
//! ```text
//! r2 = x^2 + y^2,  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
//! x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
//! y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
//! ```
//!
//! Tracking runs on the images as recorded (distorted pixels); geometry
//! (triangulation, lifting, the camera embedding) undistorts pixels with
//! [`Distortion::undistort`] before treating them as pinhole rays, and
//! distorts reprojections with [`Distortion::distort`].

use glam::DVec2;

/// OpenCV distortion coefficients in OpenCV's order; k3 is 0 when a
/// calibration gives four values.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial r^2 coefficient.
    pub k1: f64,
    /// Radial r^4 coefficient.
    pub k2: f64,
    /// Tangential coefficient p1.
    pub p1: f64,
    /// Tangential coefficient p2.
    pub p2: f64,
    /// Radial r^6 coefficient.
    pub k3: f64,
}

/// Undistortion stops when the distorted point is matched this closely
/// (normalised units: ~1e-9 px for a 1000 px focal length).
const UNDISTORT_TOL: f64 = 1e-12;
/// Newton iterations of [`Distortion::undistort`] at most.
const UNDISTORT_ITERS: usize = 50;

impl Distortion {
    /// From `[k1, k2, p1, p2, k3]` (OpenCV's order).
    pub fn from_coefficients(c: [f64; 5]) -> Self {
        Self {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
            k3: c[4],
        }
    }

    /// `[k1, k2, p1, p2, k3]`.
    pub fn coefficients(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Whether every coefficient is zero (a pinhole camera).
    pub fn is_zero(&self) -> bool {
        self.coefficients().iter().all(|&c| c == 0.0)
    }

    /// Ideal normalised coordinates to distorted normalised coordinates.
    pub fn distort(&self, p: DVec2) -> DVec2 {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        DVec2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The Jacobian of [`Distortion::distort`] at `p`, rows (dx_d, dy_d).
    fn jacobian(&self, p: DVec2) -> [[f64; 2]; 2] {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r2
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let dxdx = radial + 2.0 * x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
        let dxdy = 2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        let dydx = 2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        let dydy = radial + 2.0 * y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
        [[dxdx, dxdy], [dydx, dydy]]
    }

    /// Distorted normalised coordinates back to ideal ones: Newton's method
    /// on `distort(p) = d` from `p = d` (OpenCV's fixed-point iteration
    /// converges more slowly and fails for strong barrel distortion). Where
    /// the model is not invertible (far outside the calibrated field, a
    /// singular Jacobian) it returns the best iterate found.
    pub fn undistort(&self, d: DVec2) -> DVec2 {
        if self.is_zero() {
            return d;
        }
        let mut p = d;
        let mut best = (f64::INFINITY, p);
        for _ in 0..UNDISTORT_ITERS {
            let r = self.distort(p) - d;
            let err = r.length();
            if !err.is_finite() {
                break;
            }
            if err < best.0 {
                best = (err, p);
            }
            if err <= UNDISTORT_TOL {
                break;
            }
            let [[a, b], [c, e]] = self.jacobian(p);
            let det = a * e - b * c;
            if det.abs() < 1e-15 || !det.is_finite() {
                break;
            }
            let step = DVec2::new((e * r.x - b * r.y) / det, (a * r.y - c * r.x) / det);
            p -= step;
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_is_identity() {
        let d = Distortion::default();
        let p = DVec2::new(0.3, -0.2);
        assert_eq!(d.distort(p), p);
        assert_eq!(d.undistort(p), p);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let d = Distortion::from_coefficients([-0.3, 0.1, 0.002, -0.003, 0.02]);
        let p = DVec2::new(0.4, -0.25);
        let j = d.jacobian(p);
        let h = 1e-6;
        for (k, dp) in [DVec2::new(h, 0.0), DVec2::new(0.0, h)].iter().enumerate() {
            let fd = (d.distort(p + *dp) - d.distort(p - *dp)) / (2.0 * h);
            assert!((fd.x - j[0][k]).abs() < 1e-6, "{fd:?} vs {j:?}");
            assert!((fd.y - j[1][k]).abs() < 1e-6, "{fd:?} vs {j:?}");
        }
    }
}
