//! Unit tests of the rigid neighbour motion behind the propagation.

use glam::DVec3;

use super::motion_of;

#[test]
fn rigid_fit_recovers_rotation() {
    let rot = glam::DQuat::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 0.7);
    let off = DVec3::new(0.5, -1.0, 2.0);
    let src = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.0, 0.2, 0.0),
        DVec3::new(0.1, 1.0, 0.3),
        DVec3::new(-0.4, 0.3, 1.0),
    ];
    let pairs: Vec<(DVec3, DVec3)> = src.iter().map(|&a| (a, rot * a + off)).collect();
    let x = DVec3::new(0.7, -0.2, 0.4);
    let y = motion_of(&pairs, x).unwrap();
    assert!(
        (y - (rot * x + off)).length() < 1e-9,
        "{y} vs {}",
        rot * x + off
    );
    // Collinear neighbours fix no rotation: the median translation is used.
    let line: Vec<(DVec3, DVec3)> = (0..4)
        .map(|k| (DVec3::X * k as f64, DVec3::X * k as f64 + off))
        .collect();
    let y = motion_of(&line, x).unwrap();
    assert!((y - (x + off)).length() < 1e-9);
    // With fewer than 3 neighbours the median translation is used.
    let pairs = [(DVec3::ZERO, DVec3::X), (DVec3::Y, DVec3::Y + DVec3::X)];
    let y = motion_of(&pairs, DVec3::Z).unwrap();
    assert!((y - DVec3::new(1.0, 0.0, 1.0)).length() < 1e-12);
    assert!(motion_of(&[], DVec3::Z).is_none());
}
