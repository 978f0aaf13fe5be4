//! `mvtap lift`: find the queries of one view in all the others.

use std::path::PathBuf;

use mvtap::io::npz::NpzReader;
use mvtap::io::queries::write_queries_csv;
use mvtap::lift::{lift_queries, DepthMaps, LiftParams};
use mvtap::Scene;

use super::input_cameras::{CameraQueryArgs, SceneNames};
use super::input_video::VideoArgs;

/// Arguments of `mvtap lift`.
#[derive(clap::Args, Debug)]
pub struct LiftArgs {
    /// Scene npz with cameras (intrinsics, extrinsics); or give --video.
    #[arg(long, required_unless_present = "video", conflicts_with = "video")]
    pub input: Option<PathBuf>,
    /// Frames from folders or video files (see `mvtap track --video`).
    #[command(flatten)]
    pub frames: VideoArgs,
    /// Cameras replacing the scene's (COLMAP text folder, OpenCV YAML
    /// folder or mvtap JSON; see `mvtap track --cameras`).
    #[arg(long)]
    pub cameras: Option<PathBuf>,
    /// Queries replacing the scene's (CSV or JSON; see `mvtap track
    /// --queries`).
    #[arg(long)]
    pub queries: Option<PathBuf>,
    /// The view whose queries are lifted; the other views' queries are replaced.
    #[arg(long)]
    pub view: usize,
    /// Where to write the lifted queries: `.csv` (the query file `--queries`
    /// reads, header `point,view,t,x,y`) or `.npz` (the whole scene with the
    /// lifted queries).
    #[arg(long)]
    pub output: PathBuf,
    /// npz with `depth` (V,T,H,W) camera z per pixel: lift by depth instead
    /// of searching epipolar lines.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Least NCC of an epipolar match.
    #[arg(long, default_value_t = LiftParams::default().min_ncc)]
    pub min_ncc: f32,
    /// Verification threshold: reprojection error in pixels.
    #[arg(long, default_value_t = LiftParams::default().threshold_px)]
    pub reproj_threshold: f64,
}

pub fn run(args: LiftArgs) -> Result<(), String> {
    let csv = match args.output.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("csv") => true,
        Some(e) if e.eq_ignore_ascii_case("npz") => false,
        _ => {
            return Err(format!(
                "--output {}: use .csv (queries) or .npz (scene)",
                args.output.display()
            ))
        }
    };
    let (mut scene, names) = match &args.input {
        Some(input) => {
            let scene =
                Scene::from_npz(input).map_err(|e| super::input_cameras::reading(input, e))?;
            let names = SceneNames::numbered(scene.views);
            (scene, names)
        }
        None => {
            if args.queries.is_none() || args.cameras.is_none() {
                return Err("--video gives frames only: add --queries and --cameras".into());
            }
            args.frames.scene()?
        }
    };
    let files = CameraQueryArgs {
        cameras: args.cameras.clone(),
        queries: args.queries.clone(),
        ..CameraQueryArgs::default()
    };
    files.apply(&mut scene, &names)?;
    let depth = match &args.depth {
        Some(p) => {
            let mut z = NpzReader::open(p).map_err(|e| super::input_cameras::reading(p, e))?;
            Some(
                z.read_f32("depth")
                    .map_err(|e| super::input_cameras::reading(p, e))?
                    .data,
            )
        }
        None => None,
    };
    let maps = depth.as_deref().map(|d| DepthMaps { depth: d });
    let params = LiftParams {
        min_ncc: args.min_ncc,
        threshold_px: args.reproj_threshold,
        ..LiftParams::default()
    };
    let (lifted, stats) = lift_queries(&scene, args.view, maps.as_ref(), &params)
        .map_err(|e| format!("lifting: {e}"))?;
    super::interrupt::writing(|| {
        if csv {
            write_queries_csv(&args.output, &lifted.queries, &names.views, lifted.frames)
                .map_err(|e| format!("writing {e}"))
        } else {
            lifted
                .write_npz(&args.output)
                .map_err(|e| format!("writing {}: {e}", args.output.display()))
        }
    })?;
    eprintln!(
        "lifted {} of {} (point, view) pairs from {} queries of view {} ({} without a match, {} failed triangulation)",
        stats.lifted,
        stats.sources * (scene.views - 1),
        stats.sources,
        args.view,
        stats.rejected,
        stats.unverified
    );
    Ok(())
}
