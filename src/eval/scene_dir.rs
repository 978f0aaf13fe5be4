//! The quality table on a folder of scene files instead of a generated
//! set: every `*.npz` of the folder (in name order) holds a scene with
//! ground truth in the `mvtap synth` layout (docs/synth.md "Output":
//! `video`, `queries`, `intrinsics`, `extrinsics`, `gt_tracks`,
//! `gt_visibility`), written by `mvtap synth`, `tools/render_scenes.py` or
//! any other program.

use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::geometry::refine::RefineParams;
use crate::klt::KltParams;
use crate::occlusion::OcclusionModel;
use crate::scene::{OwnedScene, Scene};

use super::quality::{External, LabelledScene, Method, QualityRow, QualityTally};
use super::scene::{load_ground_truth, GroundTruth, SceneError};

/// Errors reading a folder of scene files or scoring one of them; each
/// names the file or folder.
#[derive(Debug, thiserror::Error)]
pub enum SceneDirError {
    /// The folder could not be listed.
    #[error("{path}: {source}")]
    Dir {
        /// The folder.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The folder holds no `*.npz` file.
    #[error("{path}: no scene files (*.npz)")]
    Empty {
        /// The folder.
        path: PathBuf,
    },
    /// A file's scene could not be read, tracked or scored.
    #[error("{path}: {source}")]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: Error,
    },
    /// A file's ground truth could not be read.
    #[error(transparent)]
    GroundTruth(#[from] SceneError),
    /// A file's ground truth does not match its scene.
    #[error("{path}: ground truth and scene disagree: {what}")]
    Mismatch {
        /// The scene file.
        path: PathBuf,
        /// Which sizes or arrays differ.
        what: String,
    },
    /// The tally refused (no scene at all).
    #[error(transparent)]
    Tally(Error),
}

/// The `*.npz` files of `dir`, sorted by name; an error when there are none.
pub fn scene_files(dir: &Path) -> Result<Vec<PathBuf>, SceneDirError> {
    let entries = std::fs::read_dir(dir).map_err(|source| SceneDirError::Dir {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files = Vec::new();
    for e in entries {
        let e = e.map_err(|source| SceneDirError::Dir {
            path: dir.to_path_buf(),
            source,
        })?;
        let p = e.path();
        if p.is_file() && p.extension().is_some_and(|x| x == "npz") {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(SceneDirError::Empty {
            path: dir.to_path_buf(),
        });
    }
    Ok(files)
}

/// Reads the scene (frames, queries, cameras) and ground truth of `path`,
/// checking that they agree: the same (V, T, N), frame size and queries.
pub fn load_scene_file(path: &Path) -> Result<(OwnedScene, GroundTruth), SceneDirError> {
    let scene = Scene::from_npz(path).map_err(|source| SceneDirError::Scene {
        path: path.to_path_buf(),
        source,
    })?;
    let gt = load_ground_truth(path)?;
    let mismatch = |what: String| SceneDirError::Mismatch {
        path: path.to_path_buf(),
        what,
    };
    let sizes = [
        scene.views,
        scene.frames,
        scene.points,
        scene.height,
        scene.width,
    ];
    let gt_sizes = [gt.views, gt.frames, gt.points, gt.height, gt.width];
    if sizes != gt_sizes {
        return Err(mismatch(format!(
            "scene (V, T, N, H, W) = {sizes:?}, ground truth {gt_sizes:?}"
        )));
    }
    if !scene.has_cameras() {
        return Err(mismatch(
            "the scene has no cameras (intrinsics, extrinsics)".into(),
        ));
    }
    if scene.queries != gt.queries {
        return Err(mismatch("queries differ".into()));
    }
    Ok((scene, gt))
}

/// Scores every method (and `external`, row `external_label`, when it
/// answers for every scene) on each scene file of `files`, in order; also
/// returns the mean OA of "always visible". The rows are those of
/// [`super::quality::benchmark`] on a generated set.
pub fn benchmark_files<'e>(
    files: &[PathBuf],
    methods: &[Method],
    klt: &KltParams,
    refine: &RefineParams,
    occlusion: &OcclusionModel,
    external: Option<(&str, &'e mut External<'e>)>,
    mut progress: impl FnMut(&Path),
) -> Result<(Vec<QualityRow>, f64), SceneDirError> {
    let mut tally = QualityTally::new(methods, klt, refine, occlusion, external);
    for path in files {
        progress(path);
        let (scene, gt) = load_scene_file(path)?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scene".into());
        let labelled = LabelledScene {
            name,
            scene: scene.borrowed(),
            gt_tracks: &gt.tracks,
            gt_visible: &gt.visible,
        };
        tally
            .add(&labelled)
            .map_err(|source| SceneDirError::Scene {
                path: path.clone(),
                source,
            })?;
    }
    tally.finish().map_err(SceneDirError::Tally)
}
