//! Query files (CSV, JSON) and grids; CoTracker's predictor options around
//! a tracker: the support grid (helpers tracked, then dropped) and the
//! backward pass (frames before a query frame tracked on the reversed
//! video).

mod common;

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use common::fixture_dir;
use mvtap::io::grid::grid_points;
use mvtap::io::queries::{read_queries, QueryRequest};
use mvtap::synth::{generate, QueryMode, SynthParams, SynthScene};
use mvtap::tracker::{time_reversed, Backward, Klt, NoObserver, Observer, SupportGrid};
use mvtap::{OwnedScene, PointTracker, Resolution, Scene, TrackOptions, Tracker, Tracks};

fn synth(mode: QueryMode) -> SynthScene {
    generate(&SynthParams {
        seed: 11,
        views: 2,
        frames: 12,
        height: 64,
        width: 64,
        points: 10,
        supersample: 1,
        query_mode: mode,
        ..SynthParams::default()
    })
    .unwrap()
}

fn write(name: &str, text: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("mvtap-queries-{}-{name}", std::process::id()));
    std::fs::write(&p, text).unwrap();
    p
}

fn names() -> Vec<String> {
    vec!["left".into(), "right".into()]
}

fn read(path: &Path) -> Result<mvtap::io::queries::Queries, String> {
    let views = names();
    read_queries(
        path,
        &QueryRequest {
            views: &views,
            frames: 12,
            width: 64,
            height: 48,
        },
    )
    .map_err(|e| e.to_string())
}

#[test]
fn csv_and_json_queries_group_into_views() {
    // Without `point`: the n-th query of each view is point n; view by
    // name or index; a view with fewer queries is "not queried" (t = T).
    let csv = write(
        "a.csv",
        "# clicked points\nview,t,x,y\nleft,0,10.5,20\n1,3,5,6\n\nleft,2,-0.5,47.5\n",
    );
    let q = read(&csv).unwrap();
    assert_eq!(q.points, 2);
    assert_eq!(
        q.queries,
        vec![0.0, 10.5, 20.0, 2.0, -0.5, 47.5, 3.0, 5.0, 6.0, 12.0, 0.0, 0.0]
    );
    // With `point` (columns in any order): one point across views.
    let csv = write(
        "b.csv",
        "x,y,t,view,point\n1,2,0,right,p\n3,4,5,left,q\n7,8,1,left,p\n",
    );
    let q = read(&csv).unwrap();
    assert_eq!(q.points, 2);
    assert_eq!(
        q.queries,
        vec![1.0, 7.0, 8.0, 5.0, 3.0, 4.0, 0.0, 1.0, 2.0, 12.0, 0.0, 0.0]
    );
    let json = write(
        "c.json",
        r#"{"queries": [{"view": "right", "t": 0, "x": 1, "y": 2, "point": "p"},
                        {"view": 0, "t": 5, "x": 3, "y": 4, "point": "q"},
                        {"view": "left", "t": 1, "x": 7, "y": 8, "point": "p"}]}"#,
    );
    assert_eq!(read(&json).unwrap(), q);
    let list = write("d.json", r#"[{"view": 1, "t": 3, "x": 5, "y": 6}]"#);
    let q = read(&list).unwrap();
    assert_eq!(q.queries, vec![12.0, 0.0, 0.0, 3.0, 5.0, 6.0]);
}

#[test]
fn bad_query_rows_name_file_and_line() {
    let cases: [(&str, &str, &[&str]); 8] = [
        (
            "e1.csv",
            "view,t,x,y\nleft,0,1,1\nleft,0,64,1\n",
            &["e1.csv:3:", "outside the 64x48 frame"],
        ),
        (
            "e2.csv",
            "view,t,x,y\nleft,12,1,1\n",
            &["e2.csv:2:", "frame t = 12"],
        ),
        (
            "e3.csv",
            "view,t,x,y\ncentre,0,1,1\n",
            &["e3.csv:2:", "view `centre`", "left, right"],
        ),
        (
            "e4.csv",
            "v,t,x,y\nleft,0,1,1\n",
            &["e4.csv:1:", "must name the columns view, t, x, y"],
        ),
        (
            "e5.csv",
            "view,t,x,y\nleft,0,1\n",
            &["e5.csv:2:", "3 fields"],
        ),
        (
            "e6.csv",
            "view,t,x,y\nleft,0,nan,1\n",
            &["e6.csv:2:", "finite"],
        ),
        (
            "e7.json",
            r#"[{"view": 0, "t": 0, "x": 1, "y": 1}, {"view": 0, "t": 0, "x": 1}]"#,
            &["e7.json", "query 1", "`y` is missing"],
        ),
        (
            "e8.csv",
            "view,t,x,y,point\nleft,0,1,1,a\nleft,1,2,2,a\n",
            &["e8.csv:3:", "point a is queried twice in view left"],
        ),
    ];
    for (name, text, parts) in cases {
        let m = read(&write(name, text)).expect_err(name);
        for p in parts {
            assert!(m.contains(p), "`{m}` should mention `{p}`");
        }
    }
}

/// A tracker that records the scenes it is given and answers with KLT.
struct Recording {
    seen: RefCell<Vec<OwnedScene>>,
}

impl PointTracker for Recording {
    fn name(&self) -> &str {
        "recording"
    }
    fn track(
        &self,
        scene: &Scene<'_>,
        options: &TrackOptions,
        observer: &mut dyn Observer,
    ) -> mvtap::Result<Tracks> {
        self.seen.borrow_mut().push(scene.borrowed().into_owned());
        Klt::default().track(scene, options, observer)
    }
}

fn run(t: &dyn PointTracker, scene: &Scene<'_>) -> Tracks {
    t.track(scene, &TrackOptions::default(), &mut NoObserver)
        .unwrap()
}

#[test]
fn support_grid_adds_helpers_per_view_and_drops_them() {
    let s = synth(QueryMode::First);
    let scene = s.scene();
    let rec = SupportGrid {
        inner: Recording {
            seen: RefCell::new(Vec::new()),
        },
        size: 3,
    };
    let with = run(&rec, &scene);
    let plain = run(&Klt::default(), &scene);
    // The output has the queries only; KLT tracks each point on its own,
    // so the queries' tracks are exactly those without helpers.
    assert_eq!((with.views, with.frames, with.points), (2, 12, 10));
    assert_eq!(with.tracks, plain.tracks);
    assert_eq!(with.visibility, plain.visibility);
    // The inner tracker saw 10 queries + 2 views x 9 helpers per view, each
    // view's helpers on its frame 0 and not queried in the other view.
    let seen = rec.inner.seen.borrow();
    let inner = &seen[0];
    assert_eq!(inner.points, 10 + 18);
    let grid = grid_points(3, 64, 64);
    for v in 0..2 {
        let row = &inner.queries[v * 28 * 3..(v + 1) * 28 * 3];
        assert_eq!(&row[..30], &scene.queries[v * 30..(v + 1) * 30]);
        for h in 0..18 {
            let q = &row[(10 + h) * 3..(10 + h) * 3 + 3];
            if h / 9 == v {
                assert_eq!(q, &[0.0, grid[h % 9][0], grid[h % 9][1]]);
            } else {
                assert_eq!(q[0], 12.0, "helper {h} is not queried in view {v}");
            }
        }
    }
    // The learned model: the helpers share its attention; the output keeps
    // the queries' shape.
    let tracker =
        Tracker::from_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap();
    let options = TrackOptions {
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    let alone = tracker.track(&scene, &options).unwrap();
    let grid = SupportGrid {
        inner: tracker,
        size: 2,
    }
    .track(&scene, &options, &mut NoObserver)
    .unwrap();
    assert_eq!(grid.tracks.len(), alone.tracks.len());
    assert_eq!(grid.points, alone.points);
    assert!(grid.tracks.iter().all(|x| x.is_finite()));
    assert_ne!(
        grid.tracks, alone.tracks,
        "the helpers take part in attention"
    );
}

/// Checks that `both` takes `back` (the reversed run, flipped) before
/// each query frame and `fwd` from it on; returns how many entries lie
/// before a query frame.
fn check_merge(scene: &Scene<'_>, fwd: &Tracks, back: &Tracks, both: &Tracks) -> usize {
    let (v, t, n) = (scene.views, scene.frames, scene.points);
    let mut before = 0;
    for view in 0..v {
        for p in 0..n {
            let frame = |w: usize| scene.queries[(w * n + p) * 3] as usize;
            let earliest = (0..v).map(frame).min().unwrap();
            let start = if frame(view) < t {
                frame(view)
            } else {
                earliest
            };
            for f in 0..t {
                let i = (view * t + f) * n + p;
                let j = (view * t + (t - 1 - f)) * n + p;
                let (src, k) = if f < start {
                    before += 1;
                    (back, j)
                } else {
                    (fwd, i)
                };
                let at = format!("view {view} point {p} frame {f}");
                assert_eq!(
                    both.tracks[i * 2..i * 2 + 2],
                    src.tracks[k * 2..k * 2 + 2],
                    "{at}"
                );
                assert_eq!(both.visibility[i], src.visibility[k], "{at}");
                assert_eq!(both.confidence[i], src.confidence[k], "{at}");
            }
        }
    }
    before
}

#[test]
fn backward_fills_frames_before_the_query_frame() {
    let s = synth(QueryMode::Random);
    let scene = s.scene();
    let reversed = time_reversed(&scene);
    assert_eq!(time_reversed(&reversed).video.bytes(), scene.video.bytes());
    assert_eq!(time_reversed(&reversed).extrinsics, scene.extrinsics);
    // KLT (already tracking both ways from the query frame on its own).
    let fwd = run(&Klt::default(), &scene);
    let both = run(
        &Backward {
            inner: Klt::default(),
        },
        &scene,
    );
    let back = run(&Klt::default(), &reversed);
    assert!(
        check_merge(&scene, &fwd, &back, &both) > 0,
        "the scene has frames before query frames"
    );
    // The learned model guesses before a query frame; with --backward those
    // frames come from tracking the reversed video from the query frame.
    let tracker =
        Tracker::from_file(&fixture_dir("mvtap_tiny").join("weights.safetensors")).unwrap();
    let options = TrackOptions {
        resolution: Resolution::Native,
        ..TrackOptions::default()
    };
    let fwd = tracker.track(&scene, &options).unwrap();
    let back = tracker.track(&reversed, &options).unwrap();
    let both = Backward { inner: tracker }
        .track(&scene, &options, &mut NoObserver)
        .unwrap();
    assert!(check_merge(&scene, &fwd, &back, &both) > 0);
    assert_ne!(
        both.tracks, fwd.tracks,
        "frames before the query frames were replaced"
    );
    // Queried at frame 0 everywhere: nothing lies before, the run is forward only.
    let mut at0 = scene.borrowed();
    for q in at0.queries.chunks_exact_mut(3) {
        if (q[0] as usize) < 12 {
            q[0] = 0.0;
        }
    }
    let rec = Backward {
        inner: Recording {
            seen: RefCell::new(Vec::new()),
        },
    };
    run(&rec, &at0);
    assert_eq!(rec.inner.seen.borrow().len(), 1);
}
