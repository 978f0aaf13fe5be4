//! `mvtap lift`: find the queries of one view in all the others.

use std::path::PathBuf;

use mvtap::io::npz::NpzReader;
use mvtap::lift::{lift_queries, DepthMaps, LiftParams};
use mvtap::Scene;

/// Arguments of `mvtap lift`.
#[derive(clap::Args, Debug)]
pub struct LiftArgs {
    /// Scene npz with cameras (intrinsics, extrinsics).
    #[arg(long)]
    pub input: PathBuf,
    /// The view whose queries are lifted; the other views' queries are replaced.
    #[arg(long)]
    pub view: usize,
    /// Where to write the scene with the lifted queries.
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
    let scene = Scene::from_npz(&args.input)
        .map_err(|e| format!("reading {}: {e}", args.input.display()))?;
    let depth = match &args.depth {
        Some(p) => {
            let mut z = NpzReader::open(p).map_err(|e| format!("reading {}: {e}", p.display()))?;
            Some(
                z.read_f32("depth")
                    .map_err(|e| format!("reading {}: {e}", p.display()))?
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
    lifted
        .write_npz(&args.output)
        .map_err(|e| format!("writing {}: {e}", args.output.display()))?;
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
