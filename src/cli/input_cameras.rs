//! The camera and query flags of `mvtap track` (flattened into its
//! arguments): cameras and queries from files, a query grid, lifting, and
//! CoTracker's predictor options. Each replaces what the input scene has.

use std::path::PathBuf;

use clap::Args;
use mvtap::io::cameras::{read_cameras, CameraRequest};
use mvtap::io::grid::grid_queries;
use mvtap::io::queries::{read_queries, QueryRequest};
use mvtap::lift::{lift_queries, LiftParams};
use mvtap::tracker::{Backward, SupportGrid};
use mvtap::{OwnedScene, PointTracker};

/// Cameras, queries and predictor options.
#[derive(Args, Debug, Clone, Default)]
pub struct CameraQueryArgs {
    /// Cameras replacing the scene's: a COLMAP text model folder
    /// (cameras.txt + images.txt), an OpenCV YAML folder (intri.yml +
    /// extri.yml) or an mvtap JSON file, detected by content.
    #[arg(long)]
    pub cameras: Option<PathBuf>,
    /// Queries replacing the scene's: CSV with a header `view,t,x,y[,point]`
    /// or JSON (see README).
    #[arg(long, conflicts_with = "grid")]
    pub queries: Option<PathBuf>,
    /// Query an NxN grid on each view's first frame (CoTracker's grid_size;
    /// each view's grid is queried in that view only).
    #[arg(long)]
    pub grid: Option<usize>,
    /// Lift the queries (all given in one view) to the other views first
    /// (epipolar search + triangulation check; needs cameras).
    #[arg(long)]
    pub lift: bool,
    /// Add an NxN grid of helper points on frame 0 of each view, tracked
    /// with the queries and dropped from the output (CoTracker's predictor
    /// uses 6; 0: none).
    #[arg(long, default_value_t = 0)]
    pub support_grid: usize,
    /// Also track from each query frame back to frame 0 on the reversed
    /// video, so frames before a query frame get real tracks (doubles the
    /// run time).
    #[arg(long)]
    pub backward: bool,
}

/// Names of a scene's views and frames, for matching camera and query files.
pub struct SceneNames {
    /// View names in order.
    pub views: Vec<String>,
    /// Per view, frame file names in order (empty when unknown).
    pub frame_files: Vec<Vec<String>>,
}

impl SceneNames {
    /// An npz scene's names: views "0", "1", ...; frames unnamed.
    pub fn numbered(views: usize) -> Self {
        Self {
            views: (0..views).map(|v| v.to_string()).collect(),
            frame_files: Vec::new(),
        }
    }
}

impl CameraQueryArgs {
    /// Replaces the scene's cameras and queries as the flags say, then lifts.
    pub fn apply(&self, scene: &mut OwnedScene, names: &SceneNames) -> Result<(), String> {
        if let Some(path) = &self.cameras {
            let request = CameraRequest {
                views: &names.views,
                frame_files: &names.frame_files,
                frames: scene.frames,
                image_size: Some((scene.width, scene.height)),
            };
            let cams = read_cameras(path, &request).map_err(|e| e.to_string())?;
            scene.intrinsics = Some(cams.intrinsics);
            scene.extrinsics = Some(cams.extrinsics);
            scene.distortion = cams.distortion;
        }
        if let Some(path) = &self.queries {
            let request = QueryRequest {
                views: &names.views,
                frames: scene.frames,
                width: scene.width,
                height: scene.height,
            };
            let q = read_queries(path, &request).map_err(|e| e.to_string())?;
            scene.queries = q.queries;
            scene.points = q.points;
        }
        if let Some(n) = self.grid {
            scene.queries =
                grid_queries(n, scene.views, scene.frames, 0, scene.height, scene.width)
                    .map_err(|m| format!("--grid {n}: {m}"))?;
            scene.points = scene.views * n * n;
        }
        scene
            .validate()
            .map_err(|e| format!("the scene with the given cameras and queries: {e}"))?;
        if self.lift {
            self.lift_in_place(scene, names)?;
        }
        Ok(())
    }

    fn lift_in_place(&self, scene: &mut OwnedScene, names: &SceneNames) -> Result<(), String> {
        let (t, n) = (scene.frames, scene.points);
        let queried: Vec<usize> = (0..scene.views)
            .filter(|&v| (0..n).any(|p| (scene.queries[(v * n + p) * 3] as usize) < t))
            .collect();
        let [source] = queried[..] else {
            return Err(format!(
                "--lift lifts queries given in one view; these views have queries: {}",
                queried
                    .iter()
                    .map(|&v| names.views[v].as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        };
        let (lifted, stats) = lift_queries(scene, source, None, &LiftParams::default())
            .map_err(|e| format!("--lift: {e}"))?;
        eprintln!(
            "lifted {} of {} (point, view) pairs from view {}",
            stats.lifted,
            stats.sources * (scene.views - 1),
            names.views[source]
        );
        scene.queries = lifted.queries;
        Ok(())
    }

    /// The tracker with the predictor options around it (the support grid
    /// outside the backward pass, as CoTracker's predictor does).
    pub fn wrap(&self, tracker: Box<dyn PointTracker>) -> Box<dyn PointTracker> {
        let tracker: Box<dyn PointTracker> = if self.backward {
            Box::new(Backward { inner: tracker })
        } else {
            tracker
        };
        if self.support_grid > 0 {
            Box::new(SupportGrid {
                inner: tracker,
                size: self.support_grid,
            })
        } else {
            tracker
        }
    }

    /// How many times the video is tracked (for the progress bar).
    pub fn passes(&self) -> u64 {
        1 + self.backward as u64
    }
}

/// `e` reading `path`, the path said once: library errors about a file
/// already begin with it ("reading x.npz: x.npz: ..." read twice).
pub fn reading(path: &std::path::Path, e: impl std::fmt::Display) -> String {
    let m = e.to_string();
    if m.contains(&*path.to_string_lossy()) {
        m
    } else {
        format!("reading {}: {m}", path.display())
    }
}
