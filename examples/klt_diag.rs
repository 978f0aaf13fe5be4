//! Diagnostics of the no-weights tracker on one evaluation scene (development helper).
use mvtap::geometry::refine::{refine_in_place, RefineParams};
use mvtap::geometry::SceneCameras;
use mvtap::klt::quality::{eval_params, scene_of, score};
use mvtap::klt::{track_klt, KltParams};
use mvtap::synth::generate;

fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(101);
    let s = generate(&eval_params(seed)).unwrap();
    let scene = scene_of(&s);
    let mut klt = KltParams::default();
    if let Some(x) = std::env::args().nth(2).and_then(|s| s.parse().ok()) {
        klt.ncc_threshold = x;
    }
    if let Some(x) = std::env::args().nth(3).and_then(|s| s.parse().ok()) {
        klt.query_ncc_threshold = x;
    }
    if let Some(x) = std::env::args().nth(4).and_then(|s| s.parse().ok()) {
        klt.fb_threshold = x;
    }
    let tr = track_klt(&scene, &klt).unwrap();
    let (v, t, n) = (4, 24, 256);
    let mut c = [[0usize; 2]; 2]; // [gt vis][pred vis]
    let mut err_vis = vec![];
    for view in 0..v {
        for f in 0..t {
            for p in 0..n {
                let i = (view * t + f) * n + p;
                let qt = s.queries[(view * n + p) * 3] as usize;
                if qt >= t {
                    continue;
                }
                let g = s.gt_visibility[i] as usize;
                let pv = (tr.visibility[i] * tr.confidence[i] > 0.6) as usize;
                c[g][pv] += 1;
                if g == 1 && pv == 1 {
                    let e = ((tr.tracks[2 * i] - s.gt_tracks[2 * i]).powi(2)
                        + (tr.tracks[2 * i + 1] - s.gt_tracks[2 * i + 1]).powi(2))
                    .sqrt();
                    err_vis.push(e);
                }
            }
        }
    }
    err_vis.sort_by(|a, b| a.total_cmp(b));
    println!(
        "gt occ: pred occ {} pred vis {} | gt vis: pred occ {} pred vis {}",
        c[0][0], c[0][1], c[1][0], c[1][1]
    );
    let q = |x: f64| err_vis[((err_vis.len() as f64 - 1.0) * x) as usize];
    println!(
        "err on tp: median {:.2} p90 {:.2} p99 {:.2} frac>8 {:.3}",
        q(0.5),
        q(0.9),
        q(0.99),
        err_vis.iter().filter(|&&e| e > 8.0).count() as f64 / err_vis.len() as f64
    );
    // entries with >=2 gt-visible views
    let mut two = 0;
    let mut twop = 0;
    let mut occ_in = 0;
    let mut unq = 0;
    for f in 0..t {
        for p in 0..n {
            let nv = (0..v)
                .filter(|&vi| s.gt_visibility[(vi * t + f) * n + p])
                .count();
            let np = (0..v)
                .filter(|&vi| {
                    let i = (vi * t + f) * n + p;
                    tr.visibility[i] * tr.confidence[i] > 0.6
                })
                .count();
            for vi in 0..v {
                let i = (vi * t + f) * n + p;
                let g = &s.gt_tracks[2 * i..2 * i + 2];
                let qt = s.queries[(vi * n + p) * 3] as usize;
                if qt >= t {
                    unq += 1;
                    continue;
                }
                if !s.gt_visibility[i]
                    && g[0] >= 0.0
                    && g[1] >= 0.0
                    && g[0] <= 255.0
                    && g[1] <= 255.0
                {
                    occ_in += 1;
                    if nv >= 2 {
                        two += 1;
                    }
                    if np >= 2 {
                        twop += 1;
                    }
                }
            }
        }
    }
    println!("occluded in-frame entries {occ_in}: with >=2 gt-visible views {two}, >=2 pred-visible {twop}; unqueried entries {unq}");
    println!(
        "per-view: {:?}",
        score(&s, &tr)
            .unwrap()
            .entries()
            .iter()
            .filter(|(k, _)| [
                "average_jaccard",
                "average_pts_within_thresh",
                "occlusion_accuracy",
                "occluded_pts_within_thresh"
            ]
            .contains(&k.as_str()))
            .collect::<Vec<_>>()
    );
    let cams = SceneCameras::from_scene(&scene).unwrap();
    let mut r = tr.clone();
    let mut rp = RefineParams::default();
    if let Ok(g) = std::env::var("GAP") {
        rp.max_gap = g.parse().unwrap();
    }
    if let Ok(g) = std::env::var("KEEP") {
        rp.keep_within = g.parse().unwrap();
    }
    if let Ok(g) = std::env::var("THR") {
        rp.threshold_px = g.parse().unwrap();
    }
    let st = refine_in_place(&mut r, &cams, 256, 256, 0..t, &rp).unwrap();
    // Error of entries changed by the refinement on gt-occluded in-frame entries.
    let mut before = vec![];
    let mut after = vec![];
    for i in 0..v * t * n {
        let g = &s.gt_tracks[2 * i..2 * i + 2];
        if s.gt_visibility[i] || g[0] < 0.0 || g[1] < 0.0 || g[0] > 255.0 || g[1] > 255.0 {
            continue;
        }
        if r.tracks[2 * i] != tr.tracks[2 * i] {
            let e = |a: &[f32]| ((a[2 * i] - g[0]).powi(2) + (a[2 * i + 1] - g[1]).powi(2)).sqrt();
            before.push(e(&tr.tracks));
            after.push(e(&r.tracks));
        }
    }
    let w8 = |x: &Vec<f32>| x.iter().filter(|&&e| e < 8.0).count();
    println!(
        "changed occluded entries {}: within 8px before {} after {}",
        before.len(),
        w8(&before),
        w8(&after)
    );
    println!("refine {st:?}");
    println!(
        "tri: {:?}",
        score(&s, &r)
            .unwrap()
            .entries()
            .iter()
            .filter(|(k, _)| [
                "average_jaccard",
                "average_pts_within_thresh",
                "occlusion_accuracy",
                "occluded_pts_within_thresh"
            ]
            .contains(&k.as_str()))
            .collect::<Vec<_>>()
    );
}
