//! Benchmark readers on tiny files written in each layout by the tests.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use mvtap::eval::datasets::{list_sequences, load_sequence, DatasetKind, LoadOptions};
use mvtap::eval::view_sampling::Sampling;
use mvtap::io::npz::NpzWriter;
use mvtap::io::pickle::numpy::{read_npy_dict, Value};

fn temp_dir(tag: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "mvtap-eval-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const H: u32 = 6;
const W: u32 = 8;

fn write_frame(path: &Path, seed: u8) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let img = image::RgbImage::from_fn(W, H, |x, y| {
        image::Rgb([seed.wrapping_mul(20), (x * 30) as u8, (y * 40) as u8])
    });
    img.save(path).unwrap();
}

/// Camera at `c` with identity rotation, as a world-to-camera 4x4.
fn extrinsic(c: [f64; 3]) -> Vec<f64> {
    vec![
        1.0, 0.0, 0.0, -c[0], 0.0, 1.0, 0.0, -c[1], 0.0, 0.0, 1.0, -c[2], 0.0, 0.0, 0.0, 1.0,
    ]
}

fn intrinsic(f: f64) -> Vec<f64> {
    vec![f, 0.0, 4.0, 0.0, f, 3.0, 0.0, 0.0, 1.0]
}

const V: usize = 3;
const T: usize = 4;
const N: usize = 3;
const CENTRES: [[f64; 3]; V] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [10.0, 0.0, 0.0]];

/// (V, T, N, 2) tracks: x = 1 + view + t, y = 2 + point; point 2 of view 0
/// is NaN at t = 3.
fn tracks() -> Vec<f64> {
    let mut out = Vec::new();
    for v in 0..V {
        for t in 0..T {
            for n in 0..N {
                if (v, t, n) == (0, 3, 2) {
                    out.extend_from_slice(&[f64::NAN, f64::NAN]);
                } else {
                    out.extend_from_slice(&[(1 + v + t) as f64, (2 + n) as f64]);
                }
            }
        }
    }
    out
}

/// (V, T, N): point 0 always visible; point 1 visible at t = 1 and 3 only
/// (upstream's rule then queries t = 2); point 2 never visible in view 2.
fn visibility() -> Vec<bool> {
    let mut out = Vec::new();
    for v in 0..V {
        for t in 0..T {
            for n in 0..N {
                out.push(match n {
                    0 => true,
                    1 => t == 1 || t == 3,
                    _ => v != 2 && t >= 1,
                });
            }
        }
    }
    out
}

fn f32s(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

fn options(views: Option<usize>) -> LoadOptions {
    LoadOptions {
        resize: Some((12, 24)),
        num_points: None,
        views,
        sampling: Sampling::Fps,
        seed: 0,
    }
}

/// Checks a prepared scene built from `tracks()` / `visibility()` with the
/// views `kept` and resize to 12x24 (sx = 3, sy = 2).
fn check_scene(s: &mvtap::eval::scene::BenchmarkScene, kept: &[usize]) {
    let g = &s.gt;
    let v = kept.len();
    assert_eq!(
        (g.views, g.frames, g.points, g.height, g.width),
        (v, T, N, 12, 24)
    );
    assert_eq!(s.video.len(), v * T * 12 * 24 * 3);
    assert_eq!(s.intrinsics.len(), v * T * 9);
    assert_eq!(s.extrinsics.len(), v * T * 16);
    for (i, &src) in kept.iter().enumerate() {
        // Tracks scaled by (3, 2).
        let at = |t: usize, n: usize| ((i * T + t) * N + n) * 2;
        assert_eq!(g.tracks[at(1, 0)], 3.0 * (2 + src) as f32);
        assert_eq!(g.tracks[at(1, 0) + 1], 4.0);
        // Intrinsics: first two rows scaled.
        assert_eq!(s.intrinsics[i * T * 9], 3.0 * 5.0);
        assert_eq!(s.intrinsics[i * T * 9 + 2], 12.0);
        assert_eq!(s.intrinsics[i * T * 9 + 5], 6.0);
        assert_eq!(s.intrinsics[i * T * 9 + 8], 1.0);
        // Extrinsics: camera centre in the translation column.
        assert_eq!(s.extrinsics[i * T * 16 + 3], -CENTRES[src][0] as f32);
        let q = |n: usize| &g.queries[(i * N + n) * 3..(i * N + n) * 3 + 3];
        assert_eq!(q(0), &[0.0, 3.0 * (1 + src) as f32, 4.0]);
        assert_eq!(q(1)[0], 2.0, "upstream's query rule");
        if src == 2 {
            assert_eq!(q(2)[0], T as f32, "never visible marks T");
        } else {
            assert_eq!(q(2)[0], 1.0);
        }
        if src == 0 {
            assert_eq!(
                &g.tracks[at(3, 2)..at(3, 2) + 2],
                &[-50.0, -50.0],
                "NaN becomes -50"
            );
        }
    }
}

fn write_dexycb(root: &Path, name: &str) {
    let seq = root.join(name);
    for v in 0..V {
        // Numbered views sort numerically: view_2 < view_10.
        let dir = seq.join(format!("view_{}", [0, 2, 10][v]));
        for t in 0..T {
            write_frame(
                &dir.join("rgb").join(format!("{}.png", [0, 1, 2, 10][t])),
                (v * T + t) as u8,
            );
        }
        let mut cam = NpzWriter::create(dir.join("intrinsics_extrinsics.npz")).unwrap();
        cam.add_f64("intrinsics", &[3, 3], &intrinsic(5.0)).unwrap();
        cam.add_f64("extrinsics", &[4, 4], &extrinsic(CENTRES[v]))
            .unwrap();
        cam.finish().unwrap();
    }
    let mut ann = NpzWriter::create(seq.join("tracks_3d.npz")).unwrap();
    ann.add_f32("tracks_2d", &[V, T, N, 2], &f32s(&tracks()))
        .unwrap();
    ann.add_bool("tracks_2d_visibilities", &[V, T, N], &visibility())
        .unwrap();
    ann.finish().unwrap();
}

#[test]
fn dexycb_layout() {
    let root = temp_dir("dexycb");
    write_dexycb(&root, "seq_b");
    write_dexycb(&root, "seq_a");
    std::fs::create_dir_all(root.join("_cache")).unwrap();
    let seqs = list_sequences(DatasetKind::DexYcb, &root).unwrap();
    let names: Vec<_> = seqs
        .iter()
        .map(|p| p.file_name().unwrap().to_str().unwrap())
        .collect();
    assert_eq!(names, ["seq_a", "seq_b"]);
    let s = load_sequence(DatasetKind::DexYcb, &seqs[0], &options(None)).unwrap();
    assert_eq!(s.name, "seq_a");
    check_scene(&s, &[0, 1, 2]);
    // Frame order is numeric (10 after 2): frame 3's red channel is seed 3 * 20.
    let frame = 12 * 24 * 3;
    assert!((s.video[3 * frame] as i32 - 60).abs() <= 1);
    // fps with 2 views: the camera farthest from the centroid (x = 10), then x = 0.
    let s = load_sequence(DatasetKind::DexYcb, &seqs[0], &options(Some(2))).unwrap();
    check_scene(&s, &[0, 2]);
    let mut o = options(Some(2));
    o.sampling = Sampling::Nearest;
    check_scene(
        &load_sequence(DatasetKind::DexYcb, &seqs[0], &o).unwrap(),
        &[0, 1],
    );
    // Point sampling keeps 2 of 3, seeded.
    let mut o = options(None);
    o.num_points = Some(2);
    let a = load_sequence(DatasetKind::DexYcb, &seqs[0], &o).unwrap();
    let b = load_sequence(DatasetKind::DexYcb, &seqs[0], &o).unwrap();
    assert_eq!(a.gt.points, 2);
    assert_eq!(a, b);
    // A missing annotation file is a typed error naming the file.
    std::fs::remove_file(seqs[1].join("tracks_3d.npz")).unwrap();
    let err = load_sequence(DatasetKind::DexYcb, &seqs[1], &options(None)).unwrap_err();
    assert!(err.to_string().contains("tracks_3d.npz"), "{err}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn panoptic_layout() {
    let root = temp_dir("panoptic");
    let seq = root.join("seq");
    for v in 0..V {
        for t in 0..T {
            write_frame(
                &seq.join("ims")
                    .join(format!("{}", [1, 3, 12][v]))
                    .join(format!("{t:05}.jpg")),
                t as u8,
            );
        }
    }
    let mut ann = NpzWriter::create(seq.join("tapvid3d_annotations.npz")).unwrap();
    ann.add_f64("trajectories_pixelspace", &[V, T, N, 2], &tracks())
        .unwrap();
    ann.add_bool("per_view_visibilities", &[V, T, N], &visibility())
        .unwrap();
    let k: Vec<f64> = (0..V).flat_map(|_| intrinsic(5.0)).collect();
    let e: Vec<f64> = CENTRES.iter().flat_map(|&c| extrinsic(c)).collect();
    ann.add_f64("intrinsics", &[V, 3, 3], &k).unwrap();
    ann.add_f64("extrinsics", &[V, 4, 4], &e).unwrap();
    ann.finish().unwrap();
    let seqs = list_sequences(DatasetKind::Panoptic, &root).unwrap();
    assert_eq!(seqs.len(), 1);
    check_scene(
        &load_sequence(DatasetKind::Panoptic, &seqs[0], &options(None)).unwrap(),
        &[0, 1, 2],
    );
    check_scene(
        &load_sequence(DatasetKind::Panoptic, &seqs[0], &options(Some(2))).unwrap(),
        &[0, 2],
    );
    std::fs::remove_dir_all(&root).unwrap();
}

/// A minimal pickle writer producing what `np.save(path, dict)` writes:
/// a 0-d object array holding a dict of arrays (protocol 2 opcodes).
struct Pickler(Vec<u8>);

impl Pickler {
    fn global(&mut self, module: &str, name: &str) {
        self.0.push(b'c');
        self.0
            .extend_from_slice(format!("{module}\n{name}\n").as_bytes());
    }
    fn string(&mut self, s: &str) {
        self.0.push(b'X');
        self.0.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.0.extend_from_slice(s.as_bytes());
    }
    fn int(&mut self, i: i32) {
        self.0.push(b'J');
        self.0.extend_from_slice(&i.to_le_bytes());
    }
    fn bytes(&mut self, b: &[u8]) {
        self.0.push(b'B');
        self.0.extend_from_slice(&(b.len() as u32).to_le_bytes());
        self.0.extend_from_slice(b);
    }
    fn dtype(&mut self, code: &str, order: &str) {
        self.global("numpy", "dtype");
        self.string(code);
        self.0.extend_from_slice(&[0x89, 0x88, 0x87, b'R']);
        self.0.push(b'(');
        self.int(3);
        self.string(order);
        self.0.extend_from_slice(b"NNN");
        self.int(-1);
        self.int(-1);
        self.int(0);
        self.0.extend_from_slice(b"tb");
    }
    /// Pushes `_reconstruct(ndarray, (0,), b'b')` then `BUILD` with the
    /// state whose data is written by `data`.
    fn array(&mut self, shape: &[usize], code: &str, order: &str, data: impl FnOnce(&mut Self)) {
        self.global("numpy.core.multiarray", "_reconstruct");
        self.global("numpy", "ndarray");
        self.int(0);
        self.0.push(0x85);
        self.0.extend_from_slice(&[b'C', 1, b'b']);
        self.0.extend_from_slice(&[0x87, b'R']);
        self.0.push(b'(');
        self.int(1);
        self.0.push(b'(');
        for &d in shape {
            self.int(d as i32);
        }
        self.0.push(b't');
        self.dtype(code, order);
        self.0.push(0x89);
        data(self);
        self.0.extend_from_slice(b"tb");
    }
    fn f64_array(&mut self, shape: &[usize], values: &[f64]) {
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.array(shape, "f8", "<", |p| p.bytes(&raw));
    }
    fn bool_array(&mut self, shape: &[usize], values: &[bool]) {
        let raw: Vec<u8> = values.iter().map(|&b| b as u8).collect();
        self.array(shape, "b1", "|", |p| p.bytes(&raw));
    }
}

enum Entry<'a> {
    F(&'a [usize], Vec<f64>),
    B(&'a [usize], Vec<bool>),
}

fn write_npy_dict(path: &Path, entries: &[(&str, Entry<'_>)]) {
    let mut p = Pickler(vec![0x80, 2]);
    p.array(&[], "O8", "|", |p| {
        p.0.push(b']');
        p.0.push(b'}');
        p.0.push(b'(');
        for (k, e) in entries {
            p.string(k);
            match e {
                Entry::F(s, v) => p.f64_array(s, v),
                Entry::B(s, v) => p.bool_array(s, v),
            }
        }
        p.0.push(b'u');
        p.0.push(b'a');
    });
    p.0.push(b'.');
    let header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }";
    let mut h = header.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(&p.0);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, out).unwrap();
}

#[test]
fn harmony4d_layout() {
    let root = temp_dir("harmony");
    let seq = root.join("cat_a").join("scene_1");
    for v in 0..V {
        for t in 0..T {
            write_frame(
                &seq.join(format!("cam{:02}", v + 1))
                    .join(format!("{t:05}.jpg")),
                t as u8,
            );
        }
    }
    let k: Vec<f64> = (0..V).flat_map(|_| intrinsic(5.0)).collect();
    let e: Vec<f64> = CENTRES.iter().flat_map(|&c| extrinsic(c)).collect();
    let vis: Vec<f64> = visibility().iter().map(|&b| b as u8 as f64).collect();
    write_npy_dict(
        &seq.join("annotations.npy"),
        &[
            ("trajectory", Entry::F(&[V, T, N, 2], tracks())),
            ("visibility", Entry::F(&[V, T, N], vis)),
            ("flow_filter_masks", Entry::B(&[V, N], vec![true; V * N])),
            ("intrinsics", Entry::F(&[V, 3, 3], k)),
            ("extrinsics", Entry::F(&[V, 4, 4], e)),
        ],
    );
    let seqs = list_sequences(DatasetKind::Harmony4d, &root).unwrap();
    assert_eq!(seqs, vec![seq.clone()]);
    check_scene(
        &load_sequence(DatasetKind::Harmony4d, &seq, &options(None)).unwrap(),
        &[0, 1, 2],
    );
    check_scene(
        &load_sequence(DatasetKind::Harmony4d, &seq, &options(Some(2))).unwrap(),
        &[0, 2],
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn kubric_layout() {
    let root = temp_dir("kubric");
    let (v, n, t) = (2usize, 3usize, 3usize);
    for vi in 0..v {
        for ti in 0..t {
            write_frame(
                &root
                    .join("frames/seq0")
                    .join(format!("view{vi}"))
                    .join(format!("rgba_{ti:05}.png")),
                ti as u8,
            );
        }
    }
    // coords (V, N, T, 2); point 1 is background; point 2 leaves the image
    // at t = 2 (x = 8 > W - 1 = 7).
    let mut coords = Vec::new();
    let mut occ = Vec::new();
    for _ in 0..v {
        for ni in 0..n {
            for ti in 0..t {
                let x = if ni == 2 && ti == 2 {
                    8.0
                } else {
                    1.0 + ti as f64
                };
                coords.extend_from_slice(&[x, 2.0]);
                occ.push(ni == 0 && ti == 0);
            }
        }
    }
    let rot: Vec<f64> = (0..v * t)
        .flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
        .collect();
    let trans: Vec<f64> = (0..v * t).flat_map(|i| [i as f64, 1.0, 2.0]).collect();
    let k: Vec<f64> = (0..v * t).flat_map(|_| intrinsic(5.0)).collect();
    let occ_f: Vec<f64> = occ.iter().map(|&b| b as u8 as f64).collect();
    write_npy_dict(
        &root.join("stacked_tracks/seq0/tracks.npy"),
        &[
            ("coords", Entry::F(&[v, n, t, 2], coords)),
            ("occluded", Entry::F(&[v, n, t], occ_f)),
            ("is_bkgd", Entry::B(&[1, n, 1], vec![false, true, false])),
            ("cam_rot", Entry::F(&[v, t, 3, 3], rot)),
            ("cam_trans", Entry::F(&[v, t, 3], trans)),
            ("intrinsics", Entry::F(&[v, t, 3, 3], k)),
        ],
    );
    let seqs = list_sequences(DatasetKind::Kubric, &root).unwrap();
    assert_eq!(seqs.len(), 1);
    let mut o = options(None);
    o.resize = Some((6, 8));
    let s = load_sequence(DatasetKind::Kubric, &seqs[0], &o).unwrap();
    let g = &s.gt;
    assert_eq!(
        (g.views, g.frames, g.points),
        (2, 3, 2),
        "background dropped"
    );
    // COLMAP flip: rows 1 and 2 negated (translation (0, 1, 2) -> (0, -1, -2)).
    assert_eq!(
        &s.extrinsics[..12],
        &[1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, -1.0, 0.0, 0.0, -1.0, -2.0]
    );
    assert_eq!(s.extrinsics[16 + 3], 1.0, "per-frame extrinsics kept");
    // Points are drawn in random order: find the one that leaves the image.
    let leaving = (0..2)
        .find(|&p| g.tracks[((2 * g.points) + p) * 2] == 8.0)
        .unwrap();
    let other = 1 - leaving;
    assert!(
        !g.visible[2 * g.points + leaving],
        "outside the image is occluded"
    );
    assert!(g.visible[g.points + leaving]);
    // Point 0 is occluded at t = 0, so its query is t = 1 at x = 2.
    assert_eq!(&g.queries[other * 3..other * 3 + 3], &[1.0, 2.0, 2.0]);
    // Visible at t = 0 and 1: the running count is 1 only at t = 0.
    assert_eq!(&g.queries[leaving * 3..leaving * 3 + 3], &[0.0, 1.0, 2.0]);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn reads_a_dict_saved_by_numpy() {
    // tests/data/pickled_dict.npy was written by NumPy 2.4 (protocol 4):
    // np.save(path, {'trajectory': arange(48, f4).reshape(2,3,4,2) * 0.5,
    //   'visibility': arange(24).reshape(2,3,4) % 3 != 0,
    //   'flow_filter_masks': bool (2,4), 'intrinsics': 2 * eye(3) x2 (f8),
    //   'extrinsics': Fortran-ordered eye(4) x2, 'count': int64(7),
    //   'scale': 1.5, 'name': 'seq'}).
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/pickled_dict.npy");
    let d = read_npy_dict(&path).unwrap();
    let Some(Value::Array(traj)) = d.get("trajectory") else {
        panic!("no trajectory")
    };
    assert_eq!(traj.shape, vec![2, 3, 4, 2]);
    let data = traj.to_f64().unwrap();
    assert_eq!(data.len(), 48);
    assert!(data.iter().enumerate().all(|(i, &x)| x == i as f64 * 0.5));
    let Some(Value::Array(vis)) = d.get("visibility") else {
        panic!("no visibility")
    };
    let vis = vis.to_f64().unwrap();
    assert!(vis
        .iter()
        .enumerate()
        .all(|(i, &x)| (x != 0.0) == (i % 3 != 0)));
    let Some(Value::Array(e)) = d.get("extrinsics") else {
        panic!("no extrinsics")
    };
    let e = e.to_f64().unwrap();
    assert_eq!(&e[..5], &[1.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(e[5], 1.0);
    assert_eq!(d.get("count"), Some(&Value::Int(7)));
    assert_eq!(d.get("scale"), Some(&Value::Float(1.5)));
    assert_eq!(d.get("name"), Some(&Value::Str("seq".into())));
}

#[test]
fn refuses_other_globals() {
    let dir = temp_dir("pickle");
    let path = dir.join("evil.npy");
    let mut p = Pickler(vec![0x80, 2]);
    p.global("os", "system");
    p.string("true");
    p.0.extend_from_slice(&[0x85, b'R', b'.']);
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    let h = format!(
        "{:<117}\n",
        "{'descr': '|O', 'fortran_order': False, 'shape': (), }"
    );
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(&p.0);
    std::fs::write(&path, out).unwrap();
    let err = read_npy_dict(&path).unwrap_err().to_string();
    assert!(err.contains("os.system"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
