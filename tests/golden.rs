//! The golden fixtures, stage by stage and end to end, through the model at
//! native resolution (the fixtures' inputs are used as given).

mod common;

use common::*;
use mvtap::io::npz::NpzReader;
use mvtap::model::camera::Camera;
use mvtap::model::{FrameSource, Model, ModelInput};

struct Video {
    data: Vec<u8>,
    t: usize,
    h: usize,
    w: usize,
}

impl FrameSource for Video {
    fn frame(&self, view: usize, t: usize, out: &mut [f32]) {
        let n = self.h * self.w * 3;
        let start = (view * self.t + t) * n;
        for (o, &b) in out.iter_mut().zip(&self.data[start..start + n]) {
            *o = b as f32;
        }
    }
}

fn cameras(input: &mut NpzReader) -> Vec<Camera> {
    let k = input.read_f64("intrinsics").unwrap();
    let e = input.read_f64("extrinsics").unwrap();
    let n = k.data.len() / 9;
    (0..n)
        .map(|i| {
            let kk = &k.data[i * 9..i * 9 + 9];
            let m: [f64; 16] = e.data[i * 16..i * 16 + 16].try_into().unwrap();
            Camera {
                fx: kk[0],
                fy: kk[4],
                cx: kk[2],
                cy: kk[5],
                world_to_camera: glam::DMat4::from_cols_array(&m).transpose(),
            }
        })
        .collect()
}

fn run_case(name: &str) {
    let mut case = load_case(name);
    let mut input = NpzReader::open(fixture_dir(name).join("input.npz")).unwrap();
    let video = input.read_u8("video").unwrap();
    let queries = input.read_f32("queries").unwrap();
    let cams = cameras(&mut input);
    let [v, t, h, w, _]: [usize; 5] = video.shape.clone().try_into().unwrap();
    let n = queries.shape[1];
    let model = Model::load(&case.weights, &case.config).unwrap();
    let frames = Video {
        data: video.data,
        t,
        h,
        w,
    };
    let mi = ModelInput {
        frames: &frames,
        views: v,
        num_frames: t,
        height: h,
        width: w,
        queries: &queries.data,
        num_points: n,
        cameras: Some(&cams),
        iters: case.iters,
    };
    let mut obs = Collector::default();
    let out = model.forward(&mi, &mut obs).unwrap();
    let exp = &mut case.expected;

    // Encoder.
    if exp.contains("fnet_out") {
        let e = exp.read_f32("fnet_out").unwrap();
        let (tp, plane) = (e.shape[1], e.shape[2] * e.shape[3] * e.shape[4]);
        for vi in 0..v {
            for f in 0..tp {
                let got = &obs.encoder[&(vi, f.min(t - 1))];
                let want = &e.data[(vi * tp + f) * plane..(vi * tp + f + 1) * plane];
                assert_close_rel_max(
                    &format!("{name} fnet_out v{vi} f{f}"),
                    &got.data,
                    want,
                    STAGE_REL,
                );
            }
        }
    } else {
        let e = exp.read_f32("fnet_out_first").unwrap();
        assert_close_rel_max(
            &format!("{name} fnet_out_first"),
            &obs.encoder[&(0, 0)].data,
            &e.data,
            STAGE_REL,
        );
    }
    // Stages recorded per iteration or per window.
    for key in exp.names() {
        let e = exp.read_f32(&key).unwrap();
        if key.starts_with("plucker") || key.starts_with("refiner_") || key.ends_with("coords_in") {
            let got = obs
                .stages
                .get(&key)
                .unwrap_or_else(|| panic!("{name}: no stage {key}"));
            assert_eq!(got.shape, e.shape, "{name} {key} shape");
            assert_close_rel_max(&format!("{name} {key}"), &got.data, &e.data, STAGE_REL);
        } else if key.starts_with("window") {
            // (iters, ...) stacked per iteration.
            let per = e.data.len() / case.iters;
            for it in 0..case.iters {
                let k = format!("{key}_i{it}");
                let got = obs
                    .stages
                    .get(&k)
                    .unwrap_or_else(|| panic!("{name}: no stage {k}"));
                assert_close_rel_max(
                    &format!("{name} {k}"),
                    &got.data,
                    &e.data[it * per..(it + 1) * per],
                    STAGE_REL,
                );
            }
        }
    }
    // End to end.
    let sig = |x: &f32| 1.0 / (1.0 + (-x).exp());
    let vis: Vec<f32> = out.vis_logits.iter().map(sig).collect();
    let conf: Vec<f32> = out.conf_logits.iter().map(sig).collect();
    let tracks = exp.read_f32("tracks").unwrap();
    let want_vis = exp.read_f32("visibility").unwrap();
    let want_conf = exp.read_f32("confidence").unwrap();
    eprintln!(
        "{name}: max |diff| tracks {:.3e} px, visibility {:.3e}, confidence {:.3e}",
        max_abs_diff("tracks", &out.tracks, &tracks.data),
        max_abs_diff("visibility", &vis, &want_vis.data),
        max_abs_diff("confidence", &conf, &want_conf.data),
    );
    assert_close_abs(
        &format!("{name} tracks"),
        &out.tracks,
        &tracks.data,
        TRACK_TOL,
    );
    assert_close_abs(
        &format!("{name} visibility"),
        &vis,
        &want_vis.data,
        PROB_TOL,
    );
    assert_close_abs(
        &format!("{name} confidence"),
        &conf,
        &want_conf.data,
        PROB_TOL,
    );
}

#[test]
fn mvtap_tiny() {
    run_case("mvtap_tiny");
}

#[test]
fn mvtap_tiny_noview() {
    run_case("mvtap_tiny_noview");
}

#[test]
fn mvtap_full() {
    run_case("mvtap_full");
}

#[test]
fn cotracker3_full() {
    run_case("cotracker3_full");
}

#[test]
fn formula_parameter_names_match_the_stored_checkpoint() {
    let case = load_case("mvtap_tiny");
    let formula = mvtap::weights::formula::formula_store(&case.config).unwrap();
    let a: Vec<&str> = formula.names().collect();
    let b: Vec<&str> = case.weights.names().collect();
    assert_eq!(a, b);
    for name in a {
        assert_eq!(
            formula.get(name).unwrap().shape(),
            case.weights.get(name).unwrap().shape(),
            "{name}"
        );
    }
}
