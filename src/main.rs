//! The `mvtap` command line: one subcommand per job, each in `src/cli/`.

use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(name = "mvtap", version, about = "Track points through multi-view video")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    // Each subcommand's arguments live beside its implementation in src/cli/.
    /// Convert a PyTorch checkpoint (.pth, .pt, .ckpt) to safetensors.
    Convert(cli::checkpoint::ConvertArgs),
    /// List the tensors and the inferred configuration of a weight file.
    Inspect(cli::checkpoint::InspectArgs),
}

fn main() {
    let args = Args::parse();
    let result: Result<(), String> = match args.command {
        Command::Convert(a) => cli::checkpoint::convert(a),
        Command::Inspect(a) => cli::checkpoint::inspect(a),
    };
    if let Err(message) = result {
        eprintln!("mvtap: error: {message}");
        std::process::exit(1);
    }
}
