//! Command-line interface (clap). Subcommands only; each calls into the library.
//! (World branch: only `calibrate` is wired here; the lead owns the final wiring.)
use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod calibrate;

#[derive(Debug, Parser)]
#[command(name = "mpcformer", version, about = "MPCFormer as a SUMO co-simulation controller")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Calibrate the US-101 world against NGSIM (Table 7), optionally searching parameters.
    Calibrate(calibrate::CalibrateArgs),
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(args) => calibrate::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
