//! Development diagnostic of where the weight-free tracker puts hidden
//! points: for the ground-truth occluded, in-frame, evaluated entries, the
//! share and accuracy (mean PCK at 1-16 px on the 256 grid) by how the final
//! position was produced, and the full metrics of the default pipeline.
//!
//! ```sh
//! cargo run --release --example occ_diagnosis -- fit 9001 9012
//! cargo run --release --example occ_diagnosis -- heldout 7101 7112
//! ```
//!
//! Use it on development seeds only (fitting seeds 9001-9012, or fresh
//! seeds of the held-out preset such as 7101-7112), never on the
//! evaluation (101-808) or held-out (7001-7008) seeds.

use mvtap::eval::quality::{eval_params, heldout_params, score};
use mvtap::eval::Metrics;
use mvtap::geometry::refine::{Placed, RefineParams};
use mvtap::geometry::trajectory::{
    fitted_trajectories, place_hidden, HiddenParams, TrajectoryParams,
};
use mvtap::klt::KltParams;
use mvtap::occlusion::{retriangulate, OcclusionModel, Prepared};
use mvtap::synth::generate;

/// Per category: entries and summed PCK (mean over the 5 thresholds).
#[derive(Default, Clone, Copy)]
struct Cat {
    n: usize,
    pck: f64,
}

impl Cat {
    fn add(&mut self, d256: f64) {
        self.n += 1;
        self.pck += [1.0, 2.0, 4.0, 8.0, 16.0]
            .iter()
            .filter(|&&t| d256 < t)
            .count() as f64
            / 5.0;
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [preset, a, b] = args.as_slice() else {
        return Err("usage: occ_diagnosis (fit|heldout) FIRST_SEED LAST_SEED".into());
    };
    let (a, b): (u64, u64) = (a.parse()?, b.parse()?);
    for s in a..=b {
        if (101..=808).contains(&s) || (7001..=7008).contains(&s) {
            return Err(format!("seed {s} belongs to the evaluation or held-out set").into());
        }
    }
    let klt = KltParams::default();
    let refine = RefineParams::default();
    // OCC_MODEL=model.json: another fit (as `mvtap quality --fit --fit-out` writes).
    let model = match std::env::var("OCC_MODEL") {
        Ok(path) => serde_json::from_str(&std::fs::read_to_string(path)?)?,
        Err(_) => OcclusionModel::fitted(),
    };
    let names = [
        "triangulated",
        "propagated",
        "no 3D, own moved",
        "no 3D, lk own",
    ];
    let mut cats = [Cat::default(); 4];
    // Oracles: 2D hold of the truth from the nearest ground-truth visible
    // frame of the view; 3D hold and 3D interpolation of the true point
    // between frames where some view sees it; our 3D (placed) interpolated.
    let mut oracle = [Cat::default(); 4];
    let mut gap_hist = [0usize; 5];
    // Triangulated frames: hidden-view PCK by inlier count (2, 3, 4+);
    // confident entries that are truly visible; truly occluded but confident.
    let mut by_inliers = [Cat::default(); 3];
    let mut conf_vis = Cat::default();
    let mut conf_occ = 0usize;
    // After the shipped placement: hidden (not confident) truly occluded
    // entries with / without a trajectory at that frame, and the confident
    // truly occluded ones.
    let mut shipped_cats = [Cat::default(); 3];
    // Confident entries by the distance (256 grid) of their position from
    // the fitted trajectory's reprojection (<4, 4-8, 8-16, >=16): truly
    // visible / truly occluded, PCK of the own position and of the
    // reprojection.
    let mut conf_by_gap = [[(Cat::default(), Cat::default()); 2]; 4];

    let mut gt_views = [Cat::default(); 3];
    let mut oracle_traj = Cat::default();
    let mut conf_vis_hist = [0usize; 5];
    let mut gross = [[0usize; 2]; 2];
    let mut conf_vis_hist_lk = [0usize; 5];
    let mut metrics: Vec<Metrics> = Vec::new();
    let mut lk_raw = Cat::default();
    let variants = variants(&refine);
    let mut per_variant: Vec<Vec<Metrics>> = vec![Vec::new(); variants.len()];
    let mut union = Vec::new();
    let mut always_oa: Vec<f64> = Vec::new();
    let mut extra: Vec<Vec<Metrics>> = vec![Vec::new(); 8];
    let mut strict_metrics: Vec<Vec<Metrics>> = vec![Vec::new(); SAMPLE_CONFIDENT.len()];

    for seed in a..=b {
        let params = match preset.as_str() {
            "heldout" => heldout_params(seed),
            // A rig whose cameras stand far apart (as around a capture
            // volume): the evaluation configuration otherwise.
            "wide" => mvtap::synth::SynthParams {
                view_spacing_deg: [50.0, 110.0],
                ..eval_params(seed)
            },
            _ => eval_params(seed),
        };
        // OCC_NOISE=N: sensor noise of N grey levels (SynthParams::noise).
        let params = match std::env::var("OCC_NOISE").ok().and_then(|v| v.parse().ok()) {
            Some(noise) => mvtap::synth::SynthParams { noise, ..params },
            None => params,
        };
        let syn = generate(&params)?;
        always_oa.push(mvtap::eval::quality::always_visible_oa(&syn)?);
        let scene = syn.scene();
        let prep = Prepared::run(&scene, &klt, &refine)?;
        let mut out = prep.refined.clone();
        model.apply(&prep.inputs(&scene, &klt, &refine), &mut out)?;
        let (w, h) = (scene.width, scene.height);
        let placed = retriangulate(&mut out, &prep.cameras, w, h, &refine)?;
        metrics.push(score(&syn, &out)?);
        // The shipped placement on `tracks` (visibility and confidence:
        // `out`'s), with the entries of `also_move` moved too.
        let place = |tracks: &[f32], also_move: &dyn Fn(usize) -> bool, samples: &[Placed]| {
            let mut alt = out.clone();
            alt.tracks.copy_from_slice(tracks);
            for (i, c) in alt.confidence.iter_mut().enumerate() {
                if also_move(i) {
                    *c = 0.0;
                }
            }
            place_hidden(&mut alt, &prep.cameras, samples, &HiddenParams::default());
            alt.confidence.clone_from(&out.confidence);
            score(&syn, &alt)
        };
        let none = |_: usize| false;
        {
            // Union of the two triangulations' samples.
            let merged: Vec<Placed> = placed
                .iter()
                .zip(&prep.placed)
                .map(|(a, b)| match (a, b) {
                    (Placed::Triangulated(..), _) => *a,
                    (_, Placed::Triangulated(..)) => *b,
                    _ => *a,
                })
                .collect();
            union.push(place(&out.tracks, &none, &merged)?);
        }
        {
            // Entries Lucas-Kanade found occluded, and those of them still
            // at its coasting guess after the first triangulation, in the
            // first triangulation's tracks (`refined`) or in `out`.
            let lk_occluded = |i: usize| prep.lk.visibility[i] < 0.5;
            let unmoved = |tr: &[f32], i: usize| {
                tr[2 * i] == prep.lk.tracks[2 * i] && tr[2 * i + 1] == prep.lk.tracks[2 * i + 1]
            };
            let coasting = |i: usize| lk_occluded(i) && unmoved(&prep.refined.tracks, i);
            let coasting_in_out = |i: usize| lk_occluded(i) && unmoved(&out.tracks, i);
            // The second triangulation without the coasting entries.
            let mut masked = out.clone();
            masked.tracks.clone_from(&prep.refined.tracks);
            for (i, c) in masked.confidence.iter_mut().enumerate() {
                if coasting(i) {
                    *c = 0.0;
                }
            }
            let placed7 = retriangulate(&mut masked, &prep.cameras, w, h, &refine)?;
            extra[0].push(place(&out.tracks, &none, &prep.placed)?);
            extra[1].push(place(&out.tracks, &lk_occluded, &prep.placed)?);
            extra[2].push(place(&out.tracks, &lk_occluded, &placed)?);
            extra[3].push(place(&prep.refined.tracks, &lk_occluded, &prep.placed)?);
            extra[4].push(place(&out.tracks, &coasting_in_out, &placed)?);
            extra[5].push(place(&out.tracks, &coasting_in_out, &prep.placed)?);
            extra[6].push(place(&masked.tracks, &coasting, &placed7)?);
            extra[7].push(place(&masked.tracks, &none, &placed7)?);
        }
        for (k, &c) in SAMPLE_CONFIDENT.iter().enumerate() {
            let mut third = out.clone();
            let strict = RefineParams {
                confident: c,
                ..refine
            };
            let placed_c = retriangulate(&mut third, &prep.cameras, w, h, &strict)?;
            strict_metrics[k].push(place(&out.tracks, &none, &placed_c)?);
        }
        for (k, (_, hp)) in variants.iter().enumerate() {
            let mut alt = out.clone();
            place_hidden(&mut alt, &prep.cameras, &placed, hp);
            per_variant[k].push(score(&syn, &alt)?);
        }
        let (v, t, n) = (scene.views, scene.frames, scene.points);
        let fitted = fitted_trajectories(&placed, t, n, &HiddenParams::default());
        // Oracle: the same fit on the true 3D points at the frames our
        // second triangulation placed the point.
        let true_placed: Vec<Placed> = placed
            .iter()
            .enumerate()
            .map(|(i, pl)| match *pl {
                Placed::Triangulated(_, k) => Placed::Triangulated(
                    glam::DVec3::new(
                        syn.gt_points3d[3 * i] as f64,
                        syn.gt_points3d[3 * i + 1] as f64,
                        syn.gt_points3d[3 * i + 2] as f64,
                    ),
                    k,
                ),
                other => other,
            })
            .collect();
        let fitted_true = fitted_trajectories(&true_placed, t, n, &HiddenParams::default());
        let (sx, sy) = (256.0 / scene.width as f64, 256.0 / scene.height as f64);
        let dist = |tr: &[f32], i: usize| {
            let dx = (tr[2 * i] - syn.gt_tracks[2 * i]) as f64 * sx;
            let dy = (tr[2 * i + 1] - syn.gt_tracks[2 * i + 1]) as f64 * sy;
            (dx * dx + dy * dy).sqrt()
        };
        for vi in 0..v {
            for p in 0..n {
                let q = syn.queries[(vi * n + p) * 3].round_ties_even();
                if q >= t as f32 {
                    continue;
                }
                for f in (q.max(0.0) as usize + 1)..t {
                    let i = (vi * t + f) * n + p;
                    let (gx, gy) = (syn.gt_tracks[2 * i] as f64, syn.gt_tracks[2 * i + 1] as f64);
                    let inside = gx >= 0.0
                        && gy >= 0.0
                        && gx <= scene.width as f64 - 1.0
                        && gy <= scene.height as f64 - 1.0;
                    let is_conf = out.visibility[i] * out.confidence[i] > 0.6;
                    if syn.gt_visibility[i] && is_conf {
                        conf_vis.add(dist(&out.tracks, i));
                        let dd = dist(&out.tracks, i);
                        for (h, th) in conf_vis_hist.iter_mut().zip([1.0, 2.0, 4.0, 8.0, 16.0]) {
                            *h += (dd < th) as usize;
                        }
                        let dl = dist(&prep.lk.tracks, i);
                        let lkv = prep.lk.visibility[i] > 0.5;
                        let b = (dd >= 16.0) as usize;
                        gross[lkv as usize][b] += 1;
                        for (h, th) in conf_vis_hist_lk.iter_mut().zip([1.0, 2.0, 4.0, 8.0, 16.0]) {
                            *h += (dl < th) as usize;
                        }
                    }
                    if !syn.gt_visibility[i] && is_conf {
                        conf_occ += 1;
                    }
                    if is_conf && inside {
                        if let Some((uv, _)) =
                            fitted[f * n + p].and_then(|x| prep.cameras.at(vi, f).project(x))
                        {
                            let gdx = (uv.x - out.tracks[2 * i] as f64) * sx;
                            let gdy = (uv.y - out.tracks[2 * i + 1] as f64) * sy;
                            let g = (gdx * gdx + gdy * gdy).sqrt();
                            let b = if g < 4.0 {
                                0
                            } else if g < 8.0 {
                                1
                            } else if g < 16.0 {
                                2
                            } else {
                                3
                            };
                            let rx = (uv.x - syn.gt_tracks[2 * i] as f64) * sx;
                            let ry = (uv.y - syn.gt_tracks[2 * i + 1] as f64) * sy;
                            let e = &mut conf_by_gap[b][(!syn.gt_visibility[i]) as usize];
                            e.0.add(dist(&out.tracks, i));
                            e.1.add((rx * rx + ry * ry).sqrt());
                        }
                    }
                    if syn.gt_visibility[i] || !inside {
                        continue;
                    }
                    {
                        let mut d_ship = dist(&out.tracks, i);
                        let c = if is_conf {
                            2
                        } else if let Some((uv, _)) =
                            fitted[f * n + p].and_then(|x| prep.cameras.at(vi, f).project(x))
                        {
                            let rx = (uv.x - syn.gt_tracks[2 * i] as f64) * sx;
                            let ry = (uv.y - syn.gt_tracks[2 * i + 1] as f64) * sy;
                            d_ship = (rx * rx + ry * ry).sqrt();
                            if let Some((uv, _)) = fitted_true[f * n + p]
                                .and_then(|x| prep.cameras.at(vi, f).project(x))
                            {
                                let rx = (uv.x - syn.gt_tracks[2 * i] as f64) * sx;
                                let ry = (uv.y - syn.gt_tracks[2 * i + 1] as f64) * sy;
                                oracle_traj.add((rx * rx + ry * ry).sqrt());
                            }
                            0
                        } else {
                            1
                        };
                        shipped_cats[c].add(d_ship);
                    }
                    if let Placed::Triangulated(_, k) = placed[f * n + p] {
                        by_inliers[k.clamp(2, 4) - 2].add(dist(&out.tracks, i));
                    }
                    let d = dist(&out.tracks, i);
                    let moved = (out.tracks[2 * i] - prep.lk.tracks[2 * i]).abs() > 1e-3
                        || (out.tracks[2 * i + 1] - prep.lk.tracks[2 * i + 1]).abs() > 1e-3;
                    let c = match placed[f * n + p] {
                        Placed::Triangulated(..) => 0,
                        Placed::Propagated(_) => 1,
                        Placed::None if moved => 2,
                        Placed::None => 3,
                    };
                    cats[c].add(d);
                    {
                        let px = |x: [f32; 2]| {
                            let dx = (x[0] - syn.gt_tracks[2 * i]) as f64 * sx;
                            let dy = (x[1] - syn.gt_tracks[2 * i + 1]) as f64 * sy;
                            (dx * dx + dy * dy).sqrt()
                        };
                        let vis_v = |g: usize| syn.gt_visibility[(vi * t + g) * n + p];
                        let near2d = (0..t).filter(|&g| vis_v(g)).min_by_key(|&g| g.abs_diff(f));
                        oracle[0].add(near2d.map_or(d, |g| {
                            let j = (vi * t + g) * n + p;
                            px([syn.gt_tracks[2 * j], syn.gt_tracks[2 * j + 1]])
                        }));
                        let any = |g: usize| (0..v).any(|w| syn.gt_visibility[(w * t + g) * n + p]);
                        let x3 = |g: usize| {
                            let k = (g * n + p) * 3;
                            glam::DVec3::new(
                                syn.gt_points3d[k] as f64,
                                syn.gt_points3d[k + 1] as f64,
                                syn.gt_points3d[k + 2] as f64,
                            )
                        };
                        let proj = |x: glam::DVec3| {
                            prep.cameras
                                .at(vi, f)
                                .project(x)
                                .map_or(d, |(u, _)| px([u.x as f32, u.y as f32]))
                        };
                        let before = (0..f).rev().find(|&g| any(g));
                        let after = (f + 1..t).find(|&g| any(g));
                        let gap = match (before, after) {
                            (Some(a), Some(b)) => (f - a).min(b - f),
                            (Some(a), None) => f - a,
                            (None, Some(b)) => b - f,
                            _ => 99,
                        };
                        gap_hist[match gap {
                            1 => 0,
                            2 => 1,
                            3..=4 => 2,
                            5..=8 => 3,
                            _ => 4,
                        }] += 1;
                        let nearest = match (before, after) {
                            (Some(a), Some(b)) => Some(if f - a <= b - f { a } else { b }),
                            (a, b) => a.or(b),
                        };
                        oracle[1].add(nearest.map_or(d, |g| proj(x3(g))));
                        let interp =
                            |a: Option<usize>,
                             b: Option<usize>,
                             x: &dyn Fn(usize) -> Option<glam::DVec3>| {
                                match (a, b) {
                                    (Some(a), Some(b)) => match (x(a), x(b)) {
                                        (Some(xa), Some(xb)) => {
                                            Some(xa + (xb - xa) * ((f - a) as f64 / (b - a) as f64))
                                        }
                                        (xa, xb) => xa.or(xb),
                                    },
                                    (a, b) => a.or(b).and_then(x),
                                }
                            };
                        oracle[2].add(interp(before, after, &|g| Some(x3(g))).map_or(d, proj));
                        let pb = (0..f).rev().find(|&g| placed[g * n + p].point().is_some());
                        let pa = (f + 1..t).find(|&g| placed[g * n + p].point().is_some());
                        oracle[3].add(match placed[f * n + p].point() {
                            Some(_) => d,
                            None => interp(pb, pa, &|g| placed[g * n + p].point()).map_or(d, proj),
                        });
                    }
                    lk_raw.add(dist(&prep.lk.tracks, i));
                    let seen = (0..v)
                        .filter(|&w| syn.gt_visibility[(w * t + f) * n + p])
                        .count();
                    gt_views[seen.min(2)].add(d);
                }
            }
        }
        eprintln!("seed {seed} done");
    }
    let m = Metrics::mean(&metrics).ok_or("no scenes")?;
    println!(
        "always visible OA {:.1}",
        100.0 * always_oa.iter().sum::<f64>() / always_oa.len().max(1) as f64
    );
    println!(
        "before (second triangulation only): AJ {:.1} delta_avg {:.1} OA {:.1} delta_occ {:.1}",
        100.0 * m.average_jaccard,
        100.0 * m.average_pts_within_thresh,
        100.0 * m.occlusion_accuracy,
        100.0 * m.occluded_pts_within_thresh
    );
    for ((name, _), ms) in variants
        .iter()
        .chain(std::iter::once(&(
            "shipped, both triangulations' samples".to_string(),
            HiddenParams::default(),
        )))
        .zip(per_variant.iter().chain(std::iter::once(&union)))
    {
        let m = Metrics::mean(ms).ok_or("no scenes")?;
        println!(
            "variant {name:<24}: AJ {:.1} delta_avg {:.1} OA {:.1} delta_occ {:.1}",
            100.0 * m.average_jaccard,
            100.0 * m.average_pts_within_thresh,
            100.0 * m.occlusion_accuracy,
            100.0 * m.occluded_pts_within_thresh
        );
    }
    for (name, ms) in [
        "V1 first-triangulation samples",
        "V2 V1 + move LK-occluded",
        "V3 second samples + move LK-occluded",
        "V4 V2 on first-triangulation tracks",
        "V5 second samples, move coasting",
        "V6 first samples, move coasting",
        "V7 second tri w/o coasting, move coasting",
        "V8 second tri w/o coasting",
    ]
    .iter()
    .zip(&extra)
    {
        let m = Metrics::mean(ms).ok_or("no scenes")?;
        println!(
            "variant {name}: AJ {:.1} delta_avg {:.1} OA {:.1} delta_occ {:.1}",
            100.0 * m.average_jaccard,
            100.0 * m.average_pts_within_thresh,
            100.0 * m.occlusion_accuracy,
            100.0 * m.occluded_pts_within_thresh
        );
    }
    for (c, ms) in SAMPLE_CONFIDENT.iter().zip(&strict_metrics) {
        let m = Metrics::mean(ms).ok_or("no scenes")?;
        println!(
            "variant samples from views above {c}: AJ {:.1} delta_avg {:.1} OA {:.1} delta_occ {:.1}",
            100.0 * m.average_jaccard,
            100.0 * m.average_pts_within_thresh,
            100.0 * m.occlusion_accuracy,
            100.0 * m.occluded_pts_within_thresh
        );
    }
    let total: usize = cats.iter().map(|c| c.n).sum();
    println!("GT-occluded in-frame evaluated entries: {total} (pooled PCK, not per-scene mean)");
    let row = |name: &str, c: &Cat| {
        println!(
            "  {name:<28} {:>6} ({:>4.1}%)  PCK {:>5.1}",
            c.n,
            100.0 * c.n as f64 / total.max(1) as f64,
            100.0 * c.pck / c.n.max(1) as f64
        )
    };
    println!("by the final position's source (second triangulation):");
    for (name, c) in names.iter().zip(&cats) {
        row(name, c);
    }
    println!("by ground-truth views seeing the point at that frame:");
    for (name, c) in ["0 views", "1 view", ">= 2 views"].iter().zip(&gt_views) {
        row(name, c);
    }
    row("LK's raw estimate (all)", &lk_raw);
    for (name, c) in [
        "oracle: 2D hold of truth",
        "oracle: 3D hold of truth",
        "oracle: 3D interp of truth",
        "our 3D interpolated (no-3D only)",
    ]
    .iter()
    .zip(&oracle)
    {
        row(name, c);
    }
    for (name, c) in [
        "triangulated from 2",
        "triangulated from 3",
        "triangulated from 4",
    ]
    .iter()
    .zip(&by_inliers)
    {
        row(name, c);
    }
    row("confident and truly visible", &conf_vis);
    println!(
        "  within 1/2/4/8/16 px: {:?} (final) {:?} (LK) of {}",
        conf_vis_hist, conf_vis_hist_lk, conf_vis.n
    );
    println!("  [LK occluded, LK visible] x [<16 px, >=16 px]: {gross:?}");
    println!("confident but truly occluded: {conf_occ}");
    println!("after the shipped placement:");
    for (name, c) in [
        "hidden, on the trajectory",
        "hidden, no trajectory",
        "confident (own position)",
    ]
    .iter()
    .zip(&shipped_cats)
    {
        row(name, c);
    }
    row("  oracle: same fit, true 3D samples", &oracle_traj);
    for (b, name) in ["<4", "4-8", "8-16", ">=16"].iter().enumerate() {
        for (g, gname) in ["visible", "occluded"].iter().enumerate() {
            let (own, rep) = &conf_by_gap[b][g];
            println!(
                "  confident, {gname:<8} own-vs-trajectory {name:>4} px: {:>6}  PCK own {:>5.1} trajectory {:>5.1}",
                own.n,
                100.0 * own.pck / own.n.max(1) as f64,
                100.0 * rep.pck / rep.n.max(1) as f64
            );
        }
    }
    println!("frames to the nearest frame some view sees it (1, 2, 3-4, 5-8, more): {gap_hist:?}");
    Ok(())
}

/// Hidden-entry placements compared against the default.
/// Confident thresholds of the trajectory's samples' triangulation.
const SAMPLE_CONFIDENT: [f32; 3] = [0.7, 0.8, 0.9];

fn variants(_base: &RefineParams) -> Vec<(String, HiddenParams)> {
    let mut v = vec![(
        "shipped (HiddenParams::default())".to_string(),
        HiddenParams::default(),
    )];
    for pow in [2.0, 4.0] {
        v.push((
            format!("shipped, inlier power {pow}"),
            HiddenParams {
                inlier_power: pow,
                ..HiddenParams::default()
            },
        ));
    }
    for c in [0.4f32, 0.5, 0.7] {
        v.push((
            format!("shipped, move below {c}"),
            HiddenParams {
                confident: c,
                ..HiddenParams::default()
            },
        ));
    }
    v.push((
        "shipped, half window 12".into(),
        HiddenParams {
            trajectory: TrajectoryParams {
                half_window: 12,
                ..TrajectoryParams::default()
            },
            ..HiddenParams::default()
        },
    ));
    v
}
