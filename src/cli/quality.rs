//! `mvtap quality`: the no-weights tracker on the fixed evaluation set.

use mvtap::eval::quality::{benchmark, lift_accuracy, markdown_table, Method, EVAL_SEEDS};
use mvtap::geometry::refine::RefineParams;
use mvtap::klt::KltParams;

/// Arguments of `mvtap quality`.
#[derive(clap::Args, Debug)]
pub struct QualityArgs {
    /// Use the first N evaluation scenes (all 8 by default).
    #[arg(long, default_value_t = EVAL_SEEDS.len())]
    pub scenes: usize,
    /// Window length of the per-window triangulation row.
    #[arg(long, default_value_t = 8)]
    pub window: usize,
    /// Neighbours of the temporal 3D propagation (0: off).
    #[arg(long, default_value_t = RefineParams::default().neighbours)]
    pub neighbours: usize,
    /// Search radius of the propagation's neighbours (world units).
    #[arg(long, default_value_t = RefineParams::default().neighbour_radius)]
    pub neighbour_radius: f64,
}

pub fn run(args: QualityArgs) -> Result<(), String> {
    if args.scenes == 0 || args.scenes > EVAL_SEEDS.len() {
        return Err(format!("--scenes must be 1-{}", EVAL_SEEDS.len()));
    }
    if args.window == 0 {
        return Err("--window must be at least 1".into());
    }
    let seeds = &EVAL_SEEDS[..args.scenes];
    eprintln!("scenes: seeds {seeds:?}, 4 views, 24 frames, 256x256, 256 points");
    let methods = [
        Method::PerView,
        Method::TriangulateFinal,
        Method::TriangulateWindow(args.window),
    ];
    let rows = benchmark(
        seeds,
        &methods,
        &KltParams::default(),
        &RefineParams {
            neighbours: args.neighbours,
            neighbour_radius: args.neighbour_radius,
            ..RefineParams::default()
        },
    )
    .map_err(|e| e.to_string())?;
    print!("{}", markdown_table(&rows));
    let lift = lift_accuracy(seeds).map_err(|e| e.to_string())?;
    println!(
        "\nlift (epipolar search, view 0 to the others): {} of {} visible targets lifted; {:.1}% within 2 px, {:.1}% within 8 px",
        lift.lifted,
        lift.targets,
        100.0 * lift.within2,
        100.0 * lift.within8
    );
    Ok(())
}
