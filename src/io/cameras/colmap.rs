//! COLMAP text models: `cameras.txt` (intrinsics) and `images.txt` (poses).
//!
//! * `cameras.txt`: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...` with the models
//!   SIMPLE_PINHOLE (f cx cy), PINHOLE (fx fy cx cy), SIMPLE_RADIAL (f cx cy
//!   k), RADIAL (f cx cy k1 k2) and OPENCV (fx fy cx cy k1 k2 p1 p2); the
//!   radial terms go to OpenCV's (k1, k2, p1, p2, k3) vector. COLMAP puts
//!   the image's top-left corner at (0, 0), so its pixel centres sit at
//!   +0.5: mvtap's principal point is COLMAP's minus 0.5.
//! * `images.txt`: `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`, each
//!   followed by a line of 2D points (possibly empty; a hand-written file
//!   may leave it out: a line whose token count is not a multiple of 3 is
//!   read as the next image). (q, t) map world to camera.
//!
//! Images are matched to the scene by NAME = `<view>/<frame file>`, in any
//! order. A view with one image is static; a view with an image for every
//! frame is per frame; anything else is an error that names what is
//! missing. Images of views the scene does not use are ignored.

use std::collections::HashMap;
use std::path::Path;

use super::rotation::quaternion_to_matrix;
use super::{list_some, Camera, CameraRequest, InputFileError, ViewCameras};
use crate::io::input_file::read_text;

/// Intrinsics of one COLMAP camera, in mvtap's conventions.
#[derive(Debug, Clone, Copy)]
struct Intrinsics {
    k: [f64; 9],
    distortion: [f64; 5],
    size: (usize, usize),
}

/// Reads `cameras.txt` and `images.txt` in `folder` for `request`'s views
/// (in its order).
pub fn read(
    folder: &Path,
    request: &CameraRequest<'_>,
) -> Result<Vec<ViewCameras>, InputFileError> {
    let cam_path = folder.join("cameras.txt");
    let img_path = folder.join("images.txt");
    parse(
        folder,
        &read_text(&cam_path)?,
        &read_text(&img_path)?,
        request,
    )
}

/// [`read`] on the texts of `cameras.txt` and `images.txt` (`folder` names
/// them in messages).
pub fn parse(
    folder: &Path,
    cameras_txt: &str,
    images_txt: &str,
    request: &CameraRequest<'_>,
) -> Result<Vec<ViewCameras>, InputFileError> {
    let cam_path = folder.join("cameras.txt");
    let img_path = folder.join("images.txt");
    let intrinsics = parse_cameras(&cam_path, cameras_txt)?;
    let images = parse_images(&img_path, images_txt)?;
    let t = request.frames;
    // Per view: the frame slots and the images that name the view but no
    // known frame.
    let mut slots: Vec<Vec<Option<Camera>>> = vec![vec![None; t]; request.views.len()];
    let mut loose: Vec<Vec<(Camera, usize)>> = vec![Vec::new(); request.views.len()];
    let mut by_name: HashMap<String, (usize, usize)> = HashMap::new();
    for (v, files) in request.frame_files.iter().enumerate() {
        for (f, file) in files.iter().enumerate() {
            by_name.insert(format!("{}/{file}", request.views[v]), (v, f));
        }
    }
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for im in &images {
        if let Some(first) = seen.insert(&im.name, im.line) {
            return Err(InputFileError::at(
                &img_path,
                im.line,
                format!("image {} is listed twice (also line {first})", im.name),
            ));
        }
        let Some(intr) = intrinsics.get(&im.camera_id) else {
            return Err(InputFileError::at(
                &img_path,
                im.line,
                format!(
                    "image {} uses camera {}, which cameras.txt does not define",
                    im.name, im.camera_id
                ),
            ));
        };
        let view = match by_name.get(&im.name) {
            Some(&(v, f)) => Some((v, Some(f))),
            None => {
                let dir = im.name.rsplit_once('/').map(|(d, _)| d);
                request
                    .views
                    .iter()
                    .position(|v| Some(v.as_str()) == dir)
                    .map(|v| (v, None))
            }
        };
        let Some((v, frame)) = view else { continue };
        if let (Some((w, h)), true) = (request.image_size, intr.size != (0, 0)) {
            if intr.size != (w, h) {
                return Err(InputFileError::at(
                    &img_path,
                    im.line,
                    format!(
                        "image {} was calibrated at {}x{} (camera {} in cameras.txt), the frames are {w}x{h}",
                        im.name, intr.size.0, intr.size.1, im.camera_id
                    ),
                ));
            }
        }
        let cam = Camera::from_k_r_t(intr.k, im.r, im.t, intr.distortion);
        cam.check().map_err(|m| {
            InputFileError::at(&img_path, im.line, format!("image {}: {m}", im.name))
        })?;
        match frame {
            Some(f) => slots[v][f] = Some(cam),
            None => loose[v].push((cam, im.line)),
        }
    }
    let mut out = Vec::with_capacity(request.views.len());
    for (v, name) in request.views.iter().enumerate() {
        let given: Vec<usize> = (0..t).filter(|&f| slots[v][f].is_some()).collect();
        let count = given.len() + loose[v].len();
        if count == 0 {
            return Err(InputFileError::new(
                &img_path,
                format!(
                    "no image for view {name} (images are matched by NAME = {name}/<frame file>; names here: {})",
                    list_some(&images.iter().map(|i| i.name.clone()).collect::<Vec<_>>())
                ),
            ));
        }
        // With frame file names known, an image must name one of them: one
        // that names none is a mistake, not the view's static camera.
        let named = request.frame_files.get(v).is_some_and(|fs| !fs.is_empty());
        if let (true, Some((_, line))) = (named, loose[v].first()) {
            let frames = request.frame_files[v]
                .iter()
                .map(|f| format!("{name}/{f}"))
                .collect::<Vec<_>>();
            return Err(InputFileError::at(
                &img_path,
                *line,
                format!(
                    "this image names view {name} but none of its frames ({})",
                    list_some(&frames)
                ),
            ));
        }
        if count == 1 {
            let cam = match given.first() {
                Some(&f) => slots[v][f].expect("given"),
                None => loose[v][0].0,
            };
            out.push(ViewCameras::Static(Box::new(cam)));
            continue;
        }
        if given.len() == t && t > 0 {
            out.push(ViewCameras::PerFrame(
                slots[v].iter().map(|c| c.expect("every frame")).collect(),
            ));
            continue;
        }
        let missing: Vec<String> = (0..t)
            .filter(|&f| slots[v][f].is_none())
            .map(
                |f| match request.frame_files.get(v).and_then(|fs| fs.get(f)) {
                    Some(file) => format!("{name}/{file}"),
                    None => format!("frame {f}"),
                },
            )
            .collect();
        let mut msg = format!(
            "view {name} has {count} images: give one (a static camera) or one per frame ({t}); missing: {}",
            list_some(&missing)
        );
        if request.frame_files.is_empty() {
            msg += " (this scene's frames have no file names: only one static image per view can be matched)";
        } else if let Some((_, line)) = loose[v].first() {
            msg += &format!(" (line {line} names an image of {name} that is none of its frames)");
        }
        return Err(InputFileError::new(&img_path, msg));
    }
    Ok(out)
}

/// The data lines of a COLMAP text file: (1-based line number, text);
/// comments dropped, blank lines kept (an image's point line may be empty).
fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.starts_with('#'))
}

fn number(path: &Path, line: usize, s: &str, what: &str) -> Result<f64, InputFileError> {
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| {
            InputFileError::at(path, line, format!("{what} `{s}` is not a finite number"))
        })
}

fn parse_cameras(path: &Path, text: &str) -> Result<HashMap<u64, Intrinsics>, InputFileError> {
    let mut out = HashMap::new();
    for (line, l) in lines(text).filter(|(_, l)| !l.is_empty()) {
        let tok: Vec<&str> = l.split_whitespace().collect();
        let at = |m: String| InputFileError::at(path, line, m);
        if tok.len() < 4 {
            return Err(at("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS...".into()));
        }
        let id: u64 = tok[0]
            .parse()
            .map_err(|_| at(format!("camera id `{}` is not an integer", tok[0])))?;
        let dim = |s: &str| {
            s.parse::<usize>()
                .map_err(|_| at(format!("image size `{s}` is not an integer")))
        };
        let size = (dim(tok[2])?, dim(tok[3])?);
        let p: Vec<f64> = tok[4..]
            .iter()
            .map(|s| number(path, line, s, "parameter"))
            .collect::<Result<_, _>>()?;
        let need = |n: usize| {
            if p.len() == n {
                Ok(())
            } else {
                Err(at(format!(
                    "camera model {} has {n} parameters, found {}",
                    tok[1],
                    p.len()
                )))
            }
        };
        // (fx, fy, cx, cy) in COLMAP's pixels, and the distortion vector.
        let (fx, fy, cx, cy, d) = match tok[1] {
            "SIMPLE_PINHOLE" => {
                need(3)?;
                (p[0], p[0], p[1], p[2], [0.0; 5])
            }
            "PINHOLE" => {
                need(4)?;
                (p[0], p[1], p[2], p[3], [0.0; 5])
            }
            "SIMPLE_RADIAL" => {
                need(4)?;
                (p[0], p[0], p[1], p[2], [p[3], 0.0, 0.0, 0.0, 0.0])
            }
            "RADIAL" => {
                need(5)?;
                (p[0], p[0], p[1], p[2], [p[3], p[4], 0.0, 0.0, 0.0])
            }
            "OPENCV" => {
                need(8)?;
                (p[0], p[1], p[2], p[3], [p[4], p[5], p[6], p[7], 0.0])
            }
            other => {
                return Err(at(format!(
                    "camera model {other} is not supported (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV are)"
                )))
            }
        };
        if !(fx > 0.0 && fy > 0.0) {
            return Err(at(format!(
                "camera {id}: focal lengths must be positive, got fx = {fx}, fy = {fy}"
            )));
        }
        let k = [fx, 0.0, cx - 0.5, 0.0, fy, cy - 0.5, 0.0, 0.0, 1.0];
        if out
            .insert(
                id,
                Intrinsics {
                    k,
                    distortion: d,
                    size,
                },
            )
            .is_some()
        {
            return Err(at(format!("camera {id} is defined twice")));
        }
    }
    Ok(out)
}

/// One line of `images.txt`.
struct Image {
    line: usize,
    r: [f64; 9],
    t: [f64; 3],
    camera_id: u64,
    name: String,
}

fn parse_images(path: &Path, text: &str) -> Result<Vec<Image>, InputFileError> {
    let mut out = Vec::new();
    let mut expect_points = false;
    for (line, l) in lines(text) {
        let tok: Vec<&str> = l.split_whitespace().collect();
        if expect_points {
            expect_points = false;
            // The 2D points: (X, Y, POINT3D_ID) triples, possibly none.
            if tok.len().is_multiple_of(3) {
                continue;
            }
        }
        if tok.is_empty() {
            continue;
        }
        let at = |m: String| InputFileError::at(path, line, m);
        if tok.len() < 10 {
            return Err(at(format!(
                "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, found {} fields",
                tok.len()
            )));
        }
        let v: Vec<f64> = tok[1..8]
            .iter()
            .map(|s| number(path, line, s, "pose value"))
            .collect::<Result<_, _>>()?;
        let r = quaternion_to_matrix([v[0], v[1], v[2], v[3]]).ok_or_else(|| {
            at(format!(
                "R is not a rotation: quaternion (qw qx qy qz) = ({}, {}, {}, {}) is not of unit length",
                v[0], v[1], v[2], v[3]
            ))
        })?;
        let camera_id = tok[8]
            .parse()
            .map_err(|_| at(format!("camera id `{}` is not an integer", tok[8])))?;
        out.push(Image {
            line,
            r,
            t: [v[4], v[5], v[6]],
            camera_id,
            // Names may contain spaces; COLMAP writes the rest of the line.
            name: tok[9..].join(" "),
        });
        expect_points = true;
    }
    Ok(out)
}
