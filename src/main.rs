//! The `mvtap` command line: one subcommand per job, each in `src/cli/`.

use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(
    name = "mvtap",
    version,
    about = "Track points through multi-view video"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Track the queries of a scene npz and write tracks, visibility, confidence.
    Track(cli::track::TrackArgs),
    /// Time each stage of the released MV-TAP configuration (formula weights).
    Bench(cli::bench::BenchArgs),
    /// Generate a synthetic multi-view scene with exact ground truth.
    Synth(cli::synth::SynthArgs),
    /// Score predictions (TAP-Vid metrics, MV-TAP protocol) or a whole benchmark.
    Eval(cli::eval::EvalArgs),
    /// Find the queries of one view in every other view (depth or epipolar search).
    Lift(cli::lift::LiftArgs),
    /// Generate a scene, track it with no weights, score it and draw the tracks.
    Demo(cli::demo::DemoArgs),
    /// The no-weights tracker's quality table on the fixed evaluation scenes.
    Quality(cli::quality::QualityArgs),
    /// Convert a PyTorch checkpoint (.pth, .pt, .ckpt) to safetensors.
    Convert(cli::checkpoint::ConvertArgs),
    /// List the tensors and the inferred configuration of a weight file.
    Inspect(cli::checkpoint::InspectArgs),
}

fn main() {
    let args = Args::parse();
    cli::interrupt::install();
    let result = match args.command {
        Command::Track(a) => cli::track::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Lift(a) => cli::lift::run(a),
        Command::Demo(a) => cli::demo::run(a),
        Command::Quality(a) => cli::quality::run(a),
        Command::Convert(a) => cli::checkpoint::convert(a),
        Command::Inspect(a) => cli::checkpoint::inspect(a),
    };
    if let Err(message) = result {
        eprintln!("mvtap: error: {message}");
        std::process::exit(1);
    }
}
