//! Rotation parametrisations of the camera formats, to row-major 3x3.

/// A unit quaternion (w, x, y, z) as a row-major rotation matrix (the
/// Hamilton convention COLMAP uses). `None` unless |q| is within 1e-3 of 1
/// (COLMAP writes unit quaternions; anything else is a wrong column
/// order or a broken file); the quaternion is normalised first.
pub fn quaternion_to_matrix(q: [f64; 4]) -> Option<[f64; 9]> {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return None;
    }
    let [w, x, y, z] = q.map(|v| v / n);
    Some([
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ])
}

/// A Rodrigues (axis times angle in radians) vector as a row-major
/// rotation matrix, as `cv::Rodrigues` computes it.
pub fn rodrigues_to_matrix(r: [f64; 3]) -> [f64; 9] {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if theta < 1e-15 {
        return [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    }
    let [x, y, z] = r.map(|v| v / theta);
    let (s, c) = theta.sin_cos();
    let c1 = 1.0 - c;
    [
        c + c1 * x * x,
        c1 * x * y - s * z,
        c1 * x * z + s * y,
        c1 * x * y + s * z,
        c + c1 * y * y,
        c1 * y * z - s * x,
        c1 * x * z - s * y,
        c1 * y * z + s * x,
        c + c1 * z * z,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_and_rodrigues_agree() {
        // 0.7 rad about the unit axis (1, 2, 2) / 3.
        let (axis, angle) = ([1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0], 0.7f64);
        let (s, c) = (angle / 2.0).sin_cos();
        let q = [c, axis[0] * s, axis[1] * s, axis[2] * s];
        let a = quaternion_to_matrix(q).unwrap();
        let b = rodrigues_to_matrix(axis.map(|v| v * angle));
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-12, "{a:?} vs {b:?}");
        }
        // A quarter turn about z maps x to y: R e_x = e_y.
        let r = rodrigues_to_matrix([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        assert!((r[3] - 1.0).abs() < 1e-12 && r[0].abs() < 1e-12);
        assert!(quaternion_to_matrix([2.0, 0.0, 0.0, 0.0]).is_none());
    }
}
