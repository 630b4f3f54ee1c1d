//! Command-line interface (clap). Subcommands only; each calls into the library.
use std::process::ExitCode;

use clap::Parser;

pub mod bench;

/// The `mpcformer` command line.
#[derive(Debug, clap::Parser)]
#[command(name = "mpcformer", version, about = "MPCFormer socially-aware planner on SUMO")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Benchmarks.
    Bench(bench::BenchArgs),
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bench(a) => bench::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
