//! Inputs as a hostile or careless user gives them: every one is a clear
//! error naming the file or flag (or, where the input is fine, the right
//! answer), never a panic, an abort, a silent wrong answer or a lost file.

use std::path::{Path, PathBuf};
use std::process::Command;

use mvtap::io::cameras::{colmap, json as camera_json, CameraRequest};
use mvtap::io::frames;
use mvtap::io::queries::{parse_queries, read_queries, write_queries_csv, QueryRequest};
use mvtap::Tracks;

fn mvtap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mvtap"))
}

/// A 32x32 PNG of a gradient shifted by `shift`.
fn png(path: &Path, shift: u8) {
    let img = image::RgbImage::from_fn(32, 32, |x, y| {
        image::Rgb([(x * 7) as u8 ^ shift, (y * 5) as u8, shift.wrapping_mul(3)])
    });
    img.save(path).unwrap();
}

/// `root/<view>/<frame>.png` for each view, 3 frames each.
fn rig(root: &Path, views: &[&str]) {
    for (i, v) in views.iter().enumerate() {
        let d = root.join(v);
        std::fs::create_dir_all(&d).unwrap();
        for f in 0..3u8 {
            png(&d.join(format!("{f}.png")), f * 10 + i as u8);
        }
    }
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A tiny PNG whose header claims `w` x `h`.
fn bomb_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    out.extend(13u32.to_be_bytes());
    out.extend(&ihdr);
    out.extend(crc32(&ihdr).to_be_bytes());
    // One IDAT chunk of a few deflate bytes: all the data there is.
    let idat = [
        b'I', b'D', b'A', b'T', 0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01,
    ];
    out.extend(((idat.len() - 4) as u32).to_be_bytes());
    out.extend(idat);
    out.extend(crc32(&idat).to_be_bytes());
    out.extend(0u32.to_be_bytes());
    out.extend(b"IEND");
    out.extend(crc32(b"IEND").to_be_bytes());
    out
}

fn err_of(out: std::process::Output) -> String {
    assert!(!out.status.success(), "expected a failure");
    let e = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!e.contains("panicked"), "{e}");
    e
}

#[test]
fn a_frame_claiming_100000x100000_is_refused_from_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("cam0");
    std::fs::create_dir_all(&v).unwrap();
    std::fs::write(v.join("0.png"), bomb_png(100_000, 100_000)).unwrap();
    let e = frames::open(std::slice::from_ref(&v), None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("100000x100000") && e.contains("0.png"), "{e}");
    let bytes = bomb_png(100_000, 100_000);
    let e = frames::folder::decode_frame(Path::new("x.png"), &bytes, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("refused before decoding"), "{e}");
}

#[test]
fn rig_layouts_that_would_be_read_wrong_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rig");
    rig(&root, &["cam0", "cam1"]);
    // A stray image at the rig root.
    png(&root.join("stray.png"), 1);
    let e = frames::open(std::slice::from_ref(&root), None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("stray.png") && e.contains("cam0"), "{e}");
    std::fs::remove_file(root.join("stray.png")).unwrap();
    assert_eq!(
        frames::open(std::slice::from_ref(&root), None)
            .unwrap()
            .names(),
        ["cam0", "cam1"]
    );
    // A JPEG copy of a PNG frame.
    image::open(root.join("cam1/2.png"))
        .unwrap()
        .save(root.join("cam1/2.jpg"))
        .unwrap();
    let e = frames::open(std::slice::from_ref(&root), None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("2.png") && e.contains("2.jpg"), "{e}");
    std::fs::remove_file(root.join("cam1/2.jpg")).unwrap();
    // `cam0/..` is the rig folder itself.
    let up = root.join("cam0").join("..");
    assert_eq!(frames::open(&[up], None).unwrap().names(), ["cam0", "cam1"]);
    // Given as one view, `cam0/sub/..` is the view `cam0`, never the path.
    std::fs::create_dir_all(root.join("cam0/sub")).unwrap();
    let one = frames::open(&[root.join("cam0/sub/..")], None).unwrap();
    assert_eq!(one.names(), ["cam0"]);
}

#[test]
fn view_names_with_commas_are_selected_and_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rig");
    rig(&root, &["left,top", "right"]);
    let all = frames::open(std::slice::from_ref(&root), None).unwrap();
    assert_eq!(all.names(), ["left,top", "right"]);
    let one = frames::open(std::slice::from_ref(&root), Some(&["left,top".to_string()])).unwrap();
    assert_eq!(one.names(), ["left,top"]);
    let two = frames::open(
        std::slice::from_ref(&root),
        Some(&["right,left,top".to_string()]),
    );
    assert!(two.is_err(), "`left` alone is no view");
    let list = frames::open(
        &[root],
        Some(&["right".to_string(), "left,top".to_string()]),
    )
    .unwrap();
    assert_eq!(list.names(), ["right", "left,top"]);
    // The query CSV `mvtap lift` writes reads back with the names intact.
    let names = vec!["left,top".to_string(), "say \"hi\"".to_string()];
    let q = vec![0.0, 3.25, 4.5, 1.0, 5.0, 6.0, 3.0, 0.0, 0.0, 2.0, 1.0, 2.0];
    let path = dir.path().join("q.csv");
    write_queries_csv(&path, &q, &names, 3).unwrap();
    let request = QueryRequest {
        views: &names,
        frames: 3,
        width: 32,
        height: 32,
    };
    let back = read_queries(&path, &request).unwrap();
    assert_eq!(back.points, 2);
    assert_eq!(back.queries, q);
}

fn request(names: &[String]) -> QueryRequest<'_> {
    QueryRequest {
        views: names,
        frames: 4,
        width: 64,
        height: 48,
    }
}

#[test]
fn query_ids_numbers_and_sizes_mean_what_the_user_means() {
    let names = vec!["a".to_string(), "b".to_string()];
    let p = Path::new("q.csv");
    // `1` and `1.0` are one point.
    let q = parse_queries(
        p,
        "point,view,t,x,y\n1,a,0,1,1\n1.0,b,0,2,2\n",
        &request(&names),
    )
    .unwrap();
    assert_eq!(q.points, 1);
    let j = r#"[{"point": 1, "view": "a", "t": 0, "x": 1, "y": 1},
               {"point": "1.0", "view": "b", "t": 0, "x": 2, "y": 2}]"#;
    assert_eq!(parse_queries(p, j, &request(&names)).unwrap().points, 1);
    // An empty id cell is an error at its line.
    let e = parse_queries(
        p,
        "point,view,t,x,y\n1,a,0,1,1\n,b,0,2,2\n",
        &request(&names),
    )
    .unwrap_err();
    assert_eq!(e.line, Some(3), "{e}");
    assert!(e.message.contains("empty"), "{e}");
    // A value beyond f32 names its line.
    let e = parse_queries(p, "view,t,x,y\na,0,1e39,1\n", &request(&names)).unwrap_err();
    assert_eq!(e.line, Some(2), "{e}");
    // Duplicated JSON keys.
    let e = parse_queries(
        p,
        r#"[{"view": "a", "view": "b", "t": 0, "x": 1, "y": 1}]"#,
        &request(&names),
    )
    .unwrap_err();
    assert!(e.message.contains("appears twice"), "{e}");
    #[cfg(unix)]
    {
        let e = read_queries(Path::new("/dev/zero"), &request(&names)).unwrap_err();
        assert!(e.message.contains("larger than"), "{e}");
    }
}

#[test]
fn a_bom_before_the_header_is_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let names = vec!["a".to_string()];
    let path = dir.path().join("q.csv");
    std::fs::write(&path, "\u{feff}view,t,x,y\na,0,1,1\n").unwrap();
    assert_eq!(read_queries(&path, &request(&names)).unwrap().points, 1);
}

fn cam_request<'a>(views: &'a [String], files: &'a [Vec<String>]) -> CameraRequest<'a> {
    CameraRequest {
        views,
        frame_files: files,
        frames: files.first().map_or(1, Vec::len),
        image_size: None,
    }
}

#[test]
fn cameras_that_would_be_read_wrong_are_errors() {
    let views = vec!["cam0".to_string()];
    let p = Path::new("cams.json");
    let json = |k: &str| {
        format!(
            r#"{{"convention": "world_to_camera", "views": {{"cam0": {{"K": {k}, "R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0,0,0]}}}}}}"#
        )
    };
    let ok = camera_json::parse(
        p,
        &json("[[100,0,16],[0,100,16],[0,0,1]]"),
        &cam_request(&views, &[]),
    );
    assert!(ok.is_ok(), "{:?}", ok.err());
    let e = camera_json::parse(
        p,
        &json("[[100,2,16],[0,100,16],[0,0,1]]"),
        &cam_request(&views, &[]),
    )
    .unwrap_err();
    assert!(e.message.contains("skew"), "{e}");
    let e = camera_json::parse(
        p,
        &json("[[100,0,16],[0,100,16],[0,0,2]]"),
        &cam_request(&views, &[]),
    )
    .unwrap_err();
    assert!(e.message.contains("third row"), "{e}");
    let e = camera_json::parse(
        p,
        &json("[[1e39,0,16],[0,100,16],[0,0,1]]"),
        &cam_request(&views, &[]),
    )
    .unwrap_err();
    assert!(e.message.contains("f32"), "{e}");
    // A view given twice.
    let twice = r#"{"convention": "world_to_camera", "views": {
        "cam0": {"K": [[100,0,16],[0,100,16],[0,0,1]], "R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0,0,0]},
        "cam0": {"K": [[200,0,16],[0,200,16],[0,0,1]], "R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0,0,0]}}}"#;
    let e = camera_json::parse(p, twice, &cam_request(&views, &[])).unwrap_err();
    assert!(
        e.message.contains("appears twice") && e.line == Some(3),
        "{e}"
    );
    // A COLMAP image that names the view but none of its frames.
    let files = vec![vec!["0.png".to_string(), "1.png".to_string()]];
    let cameras = "1 PINHOLE 32 32 100 100 16 16\n";
    let images = "1 1 0 0 0 0 0 0 1 cam0/frame_7.png\n\n";
    let e = colmap::parse(
        Path::new("model"),
        cameras,
        images,
        &cam_request(&views, &files),
    )
    .unwrap_err();
    assert!(
        e.message.contains("none of its frames") && e.line == Some(1),
        "{e}"
    );
    let images = "1 1 0 0 0 0 0 0 1 cam0/0.png\n\n";
    assert!(colmap::parse(
        Path::new("model"),
        cameras,
        images,
        &cam_request(&views, &files)
    )
    .is_ok());
}

#[test]
fn a_long_opencv_matrix_parses_in_linear_time() {
    // 200000 values over 200000 lines: the old parser rescanned the
    // gathered text on every line (minutes); this takes milliseconds.
    let n = 200_000;
    let mut text = format!(
        "%YAML:1.0\nM: !!opencv-matrix\n   rows: 1\n   cols: {n}\n   dt: d\n   data: [ 0.5"
    );
    for _ in 1..n {
        text.push_str(",\n       1.5");
    }
    text.push_str(" ]\n");
    let f = mvtap::io::cameras::opencv_yaml::parse(Path::new("intri.yml"), &text).unwrap();
    let (m, _) = f.matrix("M", &[(1, n)]).unwrap().unwrap();
    assert_eq!(m.len(), n);
    let bad = "%YAML:1.0\nM: !!opencv-matrix\n   rows: 4294967296\n   cols: 4294967296\n   dt: d\n   data: [ 1 ]\n";
    assert!(mvtap::io::cameras::opencv_yaml::parse(Path::new("x.yml"), bad).is_err());
}

#[test]
fn track_csv_errors_are_exact() {
    let p = Path::new("t.csv");
    let header = "view,frame,point,x,y,visible,visibility,confidence\n";
    let e = Tracks::parse_csv(p, &format!("{header}0,12297829382473034410,0,1,1,1,1,1\n"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("t.csv:2") && e.contains("frame index"), "{e}");
    let e = Tracks::parse_csv(p, &format!("{header}0,0,0,1e39,1,1,1,1\n"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("t.csv:2") && e.contains("f32"), "{e}");
    let t = Tracks::parse_csv(p, &format!("{header}0,0,0,1,2,1,0.5,0.5\n")).unwrap();
    assert_eq!((t.views, t.frames, t.points), (1, 1, 1));
}

#[test]
fn an_npz_member_is_never_inflated_past_its_declared_shape() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bomb.npz");
    // A (2,) float32 array followed by 64 MiB of zeros in the same member.
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    let mut dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }".to_string();
    while !(10 + dict.len() + 1).is_multiple_of(64) {
        dict.push(' ');
    }
    dict.push('\n');
    npy.extend((dict.len() as u16).to_le_bytes());
    npy.extend(dict.as_bytes());
    npy.extend(1.5f32.to_le_bytes());
    npy.extend(2.5f32.to_le_bytes());
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("a.npy", opts).unwrap();
    zip.write_all(&npy).unwrap();
    let zeros = vec![0u8; 1 << 20];
    for _ in 0..64 {
        zip.write_all(&zeros).unwrap();
    }
    zip.finish().unwrap();
    let mut r = mvtap::io::npz::NpzReader::open(&path).unwrap();
    assert_eq!(r.read_f32("a").unwrap().data, vec![1.5, 2.5]);
    // A shape beyond the limit is refused from the header.
    let mut r = mvtap::io::npz::NpzReader::open(&path)
        .unwrap()
        .with_limit(4);
    let e = r.read_f32("a").unwrap_err().to_string();
    assert!(e.contains("MiB"), "{e}");
}

#[test]
fn npz_write_errors_are_one_clean_line_and_keep_the_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no/such/dir/out.npz");
    let t = Tracks::zeros(1, 2, 3);
    let e = t.write_file(&missing, 0.5, &[]).unwrap_err().to_string();
    assert!(e.contains("out.npz") && !e.contains("ZipWriter"), "{e}");
    let out = dir.path().join("out.npz");
    std::fs::write(&out, "old").unwrap();
    t.write_file(&out, 0.5, &[]).unwrap();
    assert_eq!(
        mvtap::io::npz::NpzReader::open(&out)
            .unwrap()
            .read_f32("tracks")
            .unwrap()
            .shape,
        [1, 2, 3, 2]
    );
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no temporary left"
    );
}

/// `mvtap track` on a small rig with a grid, returning its output.
fn track(args: &[&std::ffi::OsStr]) -> std::process::Output {
    mvtap()
        .arg("track")
        .arg("--quiet")
        .args(args)
        .output()
        .unwrap()
}

fn os(p: &Path) -> &std::ffi::OsStr {
    p.as_os_str()
}

/// `mvtap track --video VIDEO --grid 2 --output OUTPUT [--overlay DIR]`.
fn track_grid(video: &Path, output: &Path, overlay: Option<&Path>) -> std::process::Output {
    let mut args = vec![
        os(Path::new("--video")),
        os(video),
        os(Path::new("--grid")),
        os(Path::new("2")),
        os(Path::new("--output")),
        os(output),
    ];
    if let Some(dir) = overlay {
        args.extend([os(Path::new("--overlay")), os(dir)]);
    }
    track(&args)
}

#[test]
fn the_cli_refuses_outputs_over_inputs_and_impossible_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rig");
    rig(&root, &["cam0", "cam1"]);
    let frame = root.join("cam0/0.png");
    let before = std::fs::read(&frame).unwrap();
    // --output equal to an input frame (through `..`).
    let out = root.join("cam1/../cam0/0.png");
    let e = err_of(track_grid(&root, &out, None));
    assert!(e.contains("extension"), "{e}");
    let qjson = dir.path().join("q.json");
    std::fs::write(&qjson, r#"[{"view": "cam0", "t": 0, "x": 5, "y": 5}]"#).unwrap();
    let e = err_of(track(&[
        os(Path::new("--video")),
        os(&root),
        os(Path::new("--queries")),
        os(&qjson),
        os(Path::new("--output")),
        os(&qjson),
    ]));
    assert!(e.contains("is the input --queries"), "{e}");
    assert!(std::fs::read_to_string(&qjson).unwrap().contains("cam0"));
    // --overlay on the rig folder could replace the view folders.
    let good = dir.path().join("t.csv");
    let e = err_of(track_grid(&root, &good, Some(&root)));
    assert!(e.contains("--overlay"), "{e}");
    // Impossible sizes are refused at once.
    for (flag, value) in [
        ("--grid", "100000"),
        ("--support-grid", "100000"),
        ("--klt-window", "101"),
        ("--min-views", "100"),
    ] {
        let mut args = vec![
            os(Path::new("--video")),
            os(&root),
            os(Path::new("--output")),
            os(&good),
        ];
        if flag != "--grid" {
            args.extend([os(Path::new("--grid")), os(Path::new("2"))]);
        }
        args.extend([os(Path::new(flag)), os(Path::new(value))]);
        let e = err_of(track(&args));
        assert!(e.len() < 600 && e.lines().count() == 1, "{flag}: {e}");
    }
    assert!(!good.exists(), "no output from a refused run");
    assert_eq!(
        std::fs::read(&frame).unwrap(),
        before,
        "the input frame is untouched"
    );
    // And a good run, with an overlay, writes both.
    let ov = dir.path().join("overlay");
    let ok = track_grid(&root, &good, Some(&ov));
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(good.exists());
    let entries: Vec<PathBuf> = std::fs::read_dir(&ov)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(entries.len(), 2, "{entries:?}");
    assert!(entries
        .iter()
        .all(|e| !e.file_name().unwrap().to_string_lossy().starts_with('.')));
}

#[test]
fn a_video_path_ending_in_dotdot_never_writes_outside_the_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rig");
    rig(&root, &["cam0"]);
    let frames_before: Vec<Vec<u8>> = (0..3)
        .map(|f| std::fs::read(root.join(format!("cam0/{f}.png"))).unwrap())
        .collect();
    let ov = dir.path().join("overlay");
    let out = dir.path().join("t.csv");
    let video = root.join("cam0").join("sub").join("..");
    std::fs::create_dir_all(root.join("cam0/sub")).unwrap();
    let r = track_grid(&video, &out, Some(&ov));
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!e.contains("panicked"), "{e}");
    for (f, before) in frames_before.iter().enumerate() {
        assert_eq!(
            &std::fs::read(root.join(format!("cam0/{f}.png"))).unwrap(),
            before
        );
    }
    if r.status.success() {
        for e in std::fs::read_dir(&ov).unwrap() {
            assert!(e.unwrap().path().starts_with(&ov));
        }
        assert!(ov.join("cam0").exists() || ov.join("cam0.mp4").exists());
    }
}
