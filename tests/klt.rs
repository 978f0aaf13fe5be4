//! Per-view Lucas-Kanade on scenes with known motion.

mod klt_common;

use glam::DVec3;
use klt_common::{errors, plane_scene, Occluder};
use mvtap::klt::{track_klt, KltParams};

#[test]
fn tracks_translating_plane_sub_pixel() {
    // ~1.5 px per frame of motion, 64x64, 8 frames.
    let ps = plane_scene(2, 8, 64, 20.0, DVec3::new(0.03, 0.02, 0.0), &[]);
    let tr = track_klt(&ps.scene, &KltParams::default()).unwrap();
    let vis = |v, t, p| ps.visible[(v * 8 + t) * ps.scene.points + p];
    let (mean, max, count) = errors(&ps, &tr.tracks, |v, t, p| {
        vis(v, t, p) && tr.visibility[(v * 8 + t) * ps.scene.points + p] > 0.5
    });
    eprintln!("mean {mean} max {max} count {count}");
    assert!(
        count > 150,
        "most visible points tracked as visible: {count}"
    );
    assert!(
        mean < 0.15 && max < 0.6,
        "sub-pixel accuracy: mean {mean:.3} max {max:.3}"
    );
    // Visible ground truth is predicted visible.
    let total = (0..2 * 8 * ps.scene.points)
        .filter(|&i| ps.visible[i])
        .count();
    assert!(
        count as f64 > 0.9 * total as f64,
        "{count} of {total} visible"
    );
}

#[test]
fn queries_mid_video_track_both_ways() {
    let mut ps = plane_scene(1, 9, 64, 20.0, DVec3::new(-0.025, 0.015, 0.0), &[]);
    let n = ps.scene.points;
    for p in 0..n {
        let i = 4 * n + p;
        ps.scene.queries[p * 3..p * 3 + 3].copy_from_slice(&[4.0, ps.gt[2 * i], ps.gt[2 * i + 1]]);
    }
    let tr = track_klt(&ps.scene, &KltParams::default()).unwrap();
    for t in [0usize, 8] {
        let (mean, _, count) = errors(&ps, &tr.tracks, |_, tt, p| {
            tt == t && ps.visible[tt * n + p]
        });
        assert!(count > 0 && mean < 0.3, "frame {t}: mean error {mean}");
    }
    // The query frame returns the query.
    assert_eq!(tr.tracks[2 * (4 * n)], ps.scene.queries[1]);
    assert_eq!(tr.visibility[4 * n], 1.0);
}

#[test]
fn occlusion_detected_and_point_reacquired() {
    let occ = Occluder {
        view: 0,
        frames: 3..5,
        point: 5,
        side: 22.0,
    };
    let ps = plane_scene(1, 9, 64, 20.0, DVec3::new(0.02, 0.0, 0.0), &[occ]);
    let n = ps.scene.points;
    let tr = track_klt(&ps.scene, &KltParams::default()).unwrap();
    for t in 3..5 {
        assert_eq!(tr.visibility[t * n + 5], 0.0, "occluded at frame {t}");
        assert!(tr.confidence[t * n + 5] * tr.visibility[t * n + 5] < 0.6);
    }
    // After the occluder leaves, the point is visible and on track again.
    for t in 6..9 {
        let i = t * n + 5;
        assert_eq!(tr.visibility[i], 1.0, "re-acquired at frame {t}");
        let e = ((tr.tracks[2 * i] - ps.gt[2 * i]).powi(2)
            + (tr.tracks[2 * i + 1] - ps.gt[2 * i + 1]).powi(2))
        .sqrt();
        assert!(e < 0.5, "frame {t}: error {e}");
    }
    // Occlusion accuracy over all points and frames.
    let agree = (0..9 * n)
        .filter(|&i| (tr.visibility[i] > 0.5) == ps.visible[i])
        .count();
    assert!(
        agree as f64 >= 0.9 * (9 * n) as f64,
        "occlusion accuracy {agree}/{}",
        9 * n
    );
}

#[test]
fn unqueried_views_are_occluded_and_bad_params_rejected() {
    let mut ps = plane_scene(2, 4, 48, 20.0, DVec3::ZERO, &[]);
    let n = ps.scene.points;
    ps.scene.queries[(n + 3) * 3] = 4.0; // point 3 not queried in view 1
    let tr = track_klt(&ps.scene, &KltParams::default()).unwrap();
    for t in 0..4 {
        assert_eq!(tr.visibility[(4 + t) * n + 3], 0.0);
        assert_eq!(tr.confidence[(4 + t) * n + 3], 0.0);
    }
    for bad in [
        KltParams {
            window: 4,
            ..Default::default()
        },
        KltParams {
            window: 1,
            ..Default::default()
        },
        KltParams {
            levels: 0,
            ..Default::default()
        },
        KltParams {
            fb_threshold: f32::NAN,
            ..Default::default()
        },
        KltParams {
            ncc_threshold: 2.0,
            ..Default::default()
        },
        KltParams {
            retry_ncc_threshold: f32::NAN,
            ..Default::default()
        },
    ] {
        assert!(track_klt(&ps.scene, &bad).is_err(), "{bad:?}");
    }
    let mut broken = ps.scene.clone();
    broken.video.bytes_mut().unwrap().pop();
    assert!(track_klt(&broken, &KltParams::default()).is_err());
}

#[test]
fn flat_image_gives_no_visible_tracks() {
    let mut ps = plane_scene(1, 3, 40, 20.0, DVec3::ZERO, &[]);
    ps.scene.video.bytes_mut().unwrap().fill(128);
    let tr = track_klt(&ps.scene, &KltParams::default()).unwrap();
    let n = ps.scene.points;
    for i in n..3 * n {
        assert_eq!(tr.visibility[i], 0.0, "a flat patch cannot be tracked");
    }
}

#[test]
fn gain_compensation_tracks_through_flicker() {
    // The plane of the sub-pixel test, with every frame's exposure changed
    // (a gain of up to +-20%, as auto-exposure or flicker would).
    let (v, t, s) = (2, 8, 64);
    let mut ps = plane_scene(v, t, s, 20.0, DVec3::new(0.03, 0.02, 0.0), &[]);
    let gains = [1.0, 0.8, 1.2, 0.85, 1.15, 0.8, 1.1, 0.9];
    let frame = s * s * 3;
    let bytes = ps.scene.video.bytes_mut().unwrap();
    for (k, px) in bytes.chunks_mut(frame).enumerate() {
        let g = gains[k % t];
        for b in px {
            *b = (*b as f32 * g).round().clamp(0.0, 255.0) as u8;
        }
    }
    let mean_error = |gain_compensation| {
        let params = KltParams {
            gain_compensation,
            ..Default::default()
        };
        let tr = track_klt(&ps.scene, &params).unwrap();
        let n = ps.scene.points;
        let (mean, _, count) = errors(&ps, &tr.tracks, |vi, f, p| ps.visible[(vi * t + f) * n + p]);
        assert!(count > 150, "{count}");
        mean
    };
    let (with, without) = (mean_error(true), mean_error(false));
    eprintln!("mean error with gain compensation {with:.3} px, without {without:.3} px");
    assert!(with < 0.2, "with gain compensation: {with:.3} px");
    assert!(with < 0.7 * without, "{with:.3} vs {without:.3} px");
}

#[test]
fn noise_aware_appearance_checks_keep_noisy_points_visible() {
    // The plane of the sub-pixel test at a fifth of its contrast, seen by
    // a noisy camera: Gaussian noise of 8 grey levels (Box-Muller on a
    // fixed xorshift sequence).
    let (v, t, s) = (2, 8, 64);
    let mut ps = plane_scene(v, t, s, 20.0, DVec3::new(0.03, 0.02, 0.0), &[]);
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    for b in ps.scene.video.bytes_mut().unwrap() {
        let g = (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos();
        let dim = 128.0 + 0.2 * (*b as f64 - 128.0);
        *b = (dim + 8.0 * g).round().clamp(0.0, 255.0) as u8;
    }
    let visible_count = |noise_aware_ncc| {
        let params = KltParams {
            noise_aware_ncc,
            ..Default::default()
        };
        let tr = track_klt(&ps.scene, &params).unwrap();
        let n = ps.scene.points;
        let (mean, _, count) = errors(&ps, &tr.tracks, |vi, f, p| {
            let i = (vi * t + f) * n + p;
            ps.visible[i] && tr.visibility[i] > 0.5
        });
        (count, mean)
    };
    let ((with, err_with), (without, err_without)) = (visible_count(true), visible_count(false));
    eprintln!(
        "visible and called visible: {with} (mean error {err_with:.3} px) with the noise-aware checks, {without} ({err_without:.3} px) without"
    );
    assert!(with > without, "{with} vs {without}");
    assert!(err_with < 1.0, "{err_with}");
}

#[test]
fn robust_solve_tracks_through_a_static_shadow() {
    // The sub-pixel test's plane under a fixed shadow band (columns 26-33
    // at 45% of the light in every frame, as a pole's shadow on moving
    // ground): the band's edges do not move with the texture, so a
    // least-squares solve whose window straddles one is held back by it.
    let (v, t, s) = (2, 8, 64);
    let mut ps = plane_scene(v, t, s, 20.0, DVec3::new(0.03, 0.02, 0.0), &[]);
    let bytes = ps.scene.video.bytes_mut().unwrap();
    for (i, px) in bytes.chunks_mut(3).enumerate() {
        if (26..34).contains(&(i % s)) {
            for b in px {
                *b = (*b as f32 * 0.45).round() as u8;
            }
        }
    }
    let n = ps.scene.points;
    let mean_error = |robust| {
        let params = KltParams {
            robust,
            ..Default::default()
        };
        let tr = track_klt(&ps.scene, &params).unwrap();
        // Entries whose true position puts the band inside the window.
        let near_band = |vi: usize, f: usize, p: usize| {
            let x = ps.gt[((vi * t + f) * n + p) * 2];
            ps.visible[(vi * t + f) * n + p] && (19.0..41.0).contains(&x)
        };
        let (mean, _, count) = errors(&ps, &tr.tracks, near_band);
        assert!(count > 30, "{count}");
        mean
    };
    let (with, without) = (mean_error(true), mean_error(false));
    eprintln!("mean error near the shadow: robust {with:.3} px, least squares {without:.3} px");
    assert!(with < 0.4, "robust: {with:.3} px");
    assert!(with < 0.7 * without, "{with:.3} vs {without:.3} px");
}

/// The strip's texture: smooth at pixel scale (no aliasing when it moves
/// by fractions of a pixel).
fn strip_texture(x: f64, y: f64) -> f64 {
    0.5 + 0.2 * (0.9 * x + 0.3).sin() * (0.7 * y).cos() + 0.15 * (0.45 * y - 0.6 * x + 1.0).sin()
}

/// A thin textured strip (`width` px) moving right by `speed` px per
/// frame over a static textured background, 64x64, 8 frames, with queries
/// on its centre line at frame 0; returns the scene and the true x of the
/// strip's centre per frame.
fn strip_scene(width: usize, speed: f32) -> (mvtap::Scene<'static>, Vec<f32>) {
    let (t_n, s) = (8, 64);
    let centre: Vec<f32> = (0..t_n).map(|t| 20.0 + speed * t as f32).collect();
    let mut video = vec![0u8; t_n * s * s * 3];
    for (t, &c) in centre.iter().enumerate() {
        for y in 0..s {
            for x in 0..s {
                let dx = x as f32 - c;
                let value = if dx.abs() <= (width / 2) as f32 + 0.5 {
                    // The strip's own texture, moving with it.
                    strip_texture(dx as f64, y as f64)
                } else {
                    klt_common::texture(x as f64 / 9.0, y as f64 / 9.0)
                };
                let b = (value.clamp(0.0, 1.0) * 255.0).round() as u8;
                video[((t * s + y) * s + x) * 3..][..3].copy_from_slice(&[b, b, b]);
            }
        }
    }
    let ys: Vec<f32> = (12..52).step_by(4).map(|y| y as f32).collect();
    let queries = ys.iter().flat_map(|&y| [0.0, centre[0], y]).collect();
    let scene = mvtap::Scene {
        video: video.into(),
        queries,
        intrinsics: None,
        extrinsics: None,
        distortion: None,
        views: 1,
        frames: t_n,
        height: s,
        width: s,
        points: ys.len(),
    };
    (scene, centre)
}

#[test]
fn small_window_retry_tracks_a_thin_object_over_a_static_background() {
    // A 7-px strip: in the 15-px window the static background is the
    // majority and holds the solve back; the 7-px retry sees the strip.
    let (scene, centre) = strip_scene(7, 1.5);
    let n = scene.points;
    let last = centre.len() - 1;
    let run = |retry_radius| {
        let params = KltParams {
            retry_radius,
            ..Default::default()
        };
        let tr = track_klt(&scene, &params).unwrap();
        // Mean distance from the truth at the last frame.
        let i = |p: usize| last * n + p;
        (0..n)
            .map(|p| {
                let (x, y) = (tr.tracks[2 * i(p)], tr.tracks[2 * i(p) + 1]);
                ((x - centre[last]).powi(2) + (y - scene.queries[p * 3 + 2]).powi(2)).sqrt()
            })
            .sum::<f32>()
            / n as f32
    };
    let (with, without) = (run(3), run(0));
    eprintln!("mean error at the last frame: retry {with:.2} px, full window only {without:.2} px");
    assert!(with < 2.0, "with the retry: {with:.2} px");
    assert!(without > 4.0, "without the retry: {without:.2} px");
}
