//! Camera calibrations as rigs store them: COLMAP text models, OpenCV
//! FileStorage YAML (EasyMocap's `intri.yml` / `extri.yml`) and mvtap's
//! own JSON, detected by content ([`detect_format`]) and read into the
//! scene's arrays ([`read_cameras`]).
//!
//! Every format is converted to mvtap's conventions explicitly:
//! * intrinsics: pinhole K in pixels with pixel centres at integer
//!   coordinates (COLMAP's principal point, whose pixel centres sit at
//!   +0.5, is shifted by -0.5);
//! * extrinsics: 4x4 world-to-camera `[R | t; 0 0 0 1]`, OpenCV axes (x
//!   right, y down, z forward);
//! * distortion: OpenCV's (k1, k2, p1, p2, k3), zero for pinhole models.
//!
//! Views are matched by name (the caller's view names: frame folder names,
//! or "0", "1", ... for an npz scene); COLMAP images also by frame file
//! name. A view's camera is static (one for every frame) or given per
//! frame. Each camera is checked (finite, positive focal lengths, R a
//! rotation); errors name the file and the line or view.

pub mod colmap;
pub mod json;
pub mod opencv_yaml;
mod rotation;

use std::path::Path;

use super::input_file::finite_f32;
pub use super::input_file::InputFileError;

/// Tolerance on R^T R = I (the scene's own check uses the same).
const ROTATION_TOL: f64 = 1e-3;

/// What the scene needs cameras for: its views (by name) and frames.
#[derive(Debug, Clone, Copy)]
pub struct CameraRequest<'a> {
    /// View names, in the scene's view order.
    pub views: &'a [String],
    /// Per view, the frame file names in frame order (what COLMAP's image
    /// names `<view>/<frame file>` are matched with); empty when the frames
    /// have no names (an npz scene: then each view needs one static image).
    pub frame_files: &'a [Vec<String>],
    /// Frames T per view.
    pub frames: usize,
    /// (width, height) of the frames in pixels, when known: checked against
    /// the image size COLMAP records for each camera.
    pub image_size: Option<(usize, usize)>,
}

/// One camera in mvtap's conventions (f64, as read).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Row-major 3x3 pinhole K in pixels, pixel centres at integers.
    pub k: [f64; 9],
    /// Row-major 4x4 world-to-camera `[R | t; 0 0 0 1]`.
    pub world_to_camera: [f64; 16],
    /// OpenCV distortion (k1, k2, p1, p2, k3); zero for none.
    pub distortion: [f64; 5],
}

impl Camera {
    /// From K, R (row-major 3x3, world-to-camera) and t.
    pub fn from_k_r_t(k: [f64; 9], r: [f64; 9], t: [f64; 3], distortion: [f64; 5]) -> Self {
        let mut m = [0.0; 16];
        for row in 0..3 {
            m[row * 4..row * 4 + 3].copy_from_slice(&r[row * 3..row * 3 + 3]);
            m[row * 4 + 3] = t[row];
        }
        m[15] = 1.0;
        Self {
            k,
            world_to_camera: m,
            distortion,
        }
    }

    /// Checks the camera: finite, positive focal lengths, R a rotation
    /// (orthonormal, det +1), last row (0 0 0 1). The message says what is
    /// wrong; the caller adds where.
    pub fn check(&self) -> Result<(), String> {
        let k = &self.k;
        if !k.iter().all(|x| x.is_finite()) {
            return Err(format!("K is not finite: {k:?}"));
        }
        if !(k[0] > 0.0 && k[4] > 0.0) {
            return Err(format!(
                "focal lengths must be positive, got fx = {}, fy = {}",
                k[0], k[4]
            ));
        }
        // mvtap's cameras are pinholes [fx 0 cx; 0 fy cy; 0 0 1]: a skew
        // or another third row would be dropped without a word.
        if k[1] != 0.0 || k[3] != 0.0 {
            return Err(format!(
                "K has skew or a shear ({} at row 1 column 2, {} at row 2 column 1): mvtap's cameras are [fx 0 cx; 0 fy cy; 0 0 1]",
                k[1], k[3]
            ));
        }
        if k[6..9] != [0.0, 0.0, 1.0] {
            return Err(format!(
                "K's third row is {:?}, expected [0, 0, 1]",
                &k[6..9]
            ));
        }
        let all = k
            .iter()
            .chain(&self.world_to_camera)
            .chain(&self.distortion);
        if let Some(x) = all.copied().find(|&x| x != 0.0 && finite_f32(x).is_err()) {
            return Err(format!(
                "the value {x} is outside f32's range (magnitude {:e} to {:e})",
                f32::MIN_POSITIVE,
                f32::MAX
            ));
        }
        if !self.distortion.iter().all(|x| x.is_finite()) {
            return Err(format!("distortion is not finite: {:?}", self.distortion));
        }
        let m = &self.world_to_camera;
        if !m.iter().all(|x| x.is_finite()) {
            return Err("the extrinsics are not finite".into());
        }
        if m[12..16] != [0.0, 0.0, 0.0, 1.0] {
            return Err(format!(
                "the extrinsic matrix's last row is {:?}, expected [0, 0, 0, 1]",
                &m[12..16]
            ));
        }
        let r = |i: usize, j: usize| m[i * 4 + j];
        let mut err: f64 = 0.0;
        for a in 0..3 {
            for b in 0..3 {
                let d: f64 = (0..3).map(|i| r(i, a) * r(i, b)).sum();
                err = err.max((d - if a == b { 1.0 } else { 0.0 }).abs());
            }
        }
        let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1))
            - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
            + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
        if err > ROTATION_TOL || det <= 0.0 {
            return Err(format!(
                "R is not a rotation (|R^T R - I| = {err:.2e}, det R = {det:.4})"
            ));
        }
        Ok(())
    }
}

/// One view's cameras: one for every frame, or one per frame.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewCameras {
    /// A static camera.
    Static(Box<Camera>),
    /// A camera per frame, in frame order.
    PerFrame(Vec<Camera>),
}

/// The scene's camera arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraArrays {
    /// Views V.
    pub views: usize,
    /// Frames T.
    pub frames: usize,
    /// `[V][T][3][3]` K in pixels (pixel centres at integers).
    pub intrinsics: Vec<f32>,
    /// `[V][T][4][4]` world-to-camera, row-major.
    pub extrinsics: Vec<f32>,
    /// `[V][T][5]` OpenCV (k1, k2, p1, p2, k3); `None` when every camera is
    /// a pinhole.
    pub distortion: Option<Vec<f32>>,
}

/// The camera file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraFormat {
    /// COLMAP text model: a folder with `cameras.txt` and `images.txt`.
    Colmap,
    /// OpenCV FileStorage YAML: a folder with `intri.yml` and `extri.yml`.
    OpencvYaml,
    /// mvtap's JSON (a `.json` file, or a folder with `cameras.json`).
    Json,
}

/// The format of `path`, by what it holds: a folder with COLMAP's
/// `cameras.txt` + `images.txt`, with `intri.yml` + `extri.yml` (each
/// starting `%YAML`), or with `cameras.json`; a file whose text starts with
/// `{` (JSON) or `%YAML` (then `intri.yml` and `extri.yml` beside it), or
/// COLMAP's `cameras.txt` / `images.txt`.
pub fn detect_format(path: &Path) -> Result<CameraFormat, InputFileError> {
    let err = |m: &str| Err(InputFileError::new(path, m));
    if path.is_dir() {
        if path.join("cameras.txt").is_file() && path.join("images.txt").is_file() {
            return Ok(CameraFormat::Colmap);
        }
        if path.join("intri.yml").is_file() && path.join("extri.yml").is_file() {
            for f in ["intri.yml", "extri.yml"] {
                if !starts_like_yaml(&path.join(f))? {
                    return Err(InputFileError::at(
                        &path.join(f),
                        1,
                        "expected an OpenCV FileStorage YAML file (starting `%YAML`)",
                    ));
                }
            }
            return Ok(CameraFormat::OpencvYaml);
        }
        if path.join("cameras.json").is_file() {
            return Ok(CameraFormat::Json);
        }
        return err(
            "no camera files found: expected COLMAP's cameras.txt + images.txt, OpenCV's intri.yml + extri.yml, or cameras.json",
        );
    }
    if !path.exists() {
        return err("no such file or folder");
    }
    let text = super::input_file::read_text(path)?;
    let head = text.trim_start();
    if head.starts_with('{') {
        return Ok(CameraFormat::Json);
    }
    if head.starts_with("%YAML") {
        return Ok(CameraFormat::OpencvYaml);
    }
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name == "cameras.txt" || name == "images.txt" {
        return Ok(CameraFormat::Colmap);
    }
    err("not a camera file mvtap knows (COLMAP text model folder, OpenCV YAML, or mvtap JSON starting `{`)")
}

fn starts_like_yaml(path: &Path) -> Result<bool, InputFileError> {
    Ok(super::input_file::read_text(path)?
        .trim_start()
        .starts_with("%YAML"))
}

/// Reads the cameras at `path` (any format [`detect_format`] knows) for
/// the views and frames `request` names.
pub fn read_cameras(
    path: &Path,
    request: &CameraRequest<'_>,
) -> Result<CameraArrays, InputFileError> {
    let folder = |p: &Path| -> std::path::PathBuf {
        if p.is_dir() {
            p.to_path_buf()
        } else {
            p.parent().unwrap_or(Path::new(".")).to_path_buf()
        }
    };
    let views = match detect_format(path)? {
        CameraFormat::Colmap => colmap::read(&folder(path), request)?,
        CameraFormat::OpencvYaml => opencv_yaml::read(&folder(path), request)?,
        CameraFormat::Json => {
            let file = if path.is_dir() {
                path.join("cameras.json")
            } else {
                path.to_path_buf()
            };
            json::read(&file, request)?
        }
    };
    assemble(path, &views, request)
}

/// The arrays of per-view cameras (`views` in the request's view order),
/// checking per-frame counts.
pub fn assemble(
    path: &Path,
    views: &[ViewCameras],
    request: &CameraRequest<'_>,
) -> Result<CameraArrays, InputFileError> {
    let t = request.frames;
    if views.len() != request.views.len() {
        return Err(InputFileError::new(
            path,
            format!(
                "cameras for {} views, the scene has {}",
                views.len(),
                request.views.len()
            ),
        ));
    }
    let mut out = CameraArrays {
        views: views.len(),
        frames: t,
        intrinsics: Vec::with_capacity(views.len() * t * 9),
        extrinsics: Vec::with_capacity(views.len() * t * 16),
        distortion: None,
    };
    let mut dist = Vec::with_capacity(views.len() * t * 5);
    for (name, view) in request.views.iter().zip(views) {
        let per_frame: Vec<&Camera> = match view {
            ViewCameras::Static(c) => vec![&**c; t],
            ViewCameras::PerFrame(cs) => {
                if cs.len() != t {
                    return Err(InputFileError::new(
                        path,
                        format!(
                            "view {name}: {} per-frame cameras, the scene has {t} frames",
                            cs.len()
                        ),
                    ));
                }
                cs.iter().collect()
            }
        };
        for c in per_frame {
            out.intrinsics.extend(c.k.iter().map(|&x| x as f32));
            out.extrinsics
                .extend(c.world_to_camera.iter().map(|&x| x as f32));
            dist.extend(c.distortion.iter().map(|&x| x as f32));
        }
    }
    if dist.iter().any(|&d| d != 0.0) {
        out.distortion = Some(dist);
    }
    Ok(out)
}

/// The index of each requested view in `names` (a format's camera names),
/// or an error naming the view that has no camera and the names there are.
pub(crate) fn match_views(
    path: &Path,
    request: &CameraRequest<'_>,
    names: &[String],
) -> Result<Vec<usize>, InputFileError> {
    request
        .views
        .iter()
        .map(|v| {
            names.iter().position(|n| n == v).ok_or_else(|| {
                InputFileError::new(
                    path,
                    format!(
                        "no camera for view {v} (cameras here: {})",
                        list_some(names)
                    ),
                )
            })
        })
        .collect()
}

/// Up to eight names, comma-separated, then how many more.
pub(crate) fn list_some(names: &[String]) -> String {
    let mut s = names
        .iter()
        .take(8)
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > 8 {
        s += &format!(", ... ({} in all)", names.len());
    }
    if names.is_empty() {
        s = "none".into();
    }
    s
}
