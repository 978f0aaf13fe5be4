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
    // Each subcommand's arguments live beside its implementation in src/cli/.
    /// Score predictions (TAP-Vid metrics, MV-TAP protocol) or a whole benchmark.
    Eval(cli::eval::EvalArgs),
}

fn main() {
    let args = Args::parse();
    let result: Result<(), String> = match args.command {
        Command::Eval(a) => cli::eval::run(a),
    };
    if let Err(message) = result {
        eprintln!("mvtap: error: {message}");
        std::process::exit(1);
    }
}
