//! Command-line interface (clap). Subcommands only; each calls into the library. Errors are
//! printed once, with their cause chain, here at the top.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
pub mod calibrate;
pub mod eval_prediction;
pub mod explain;
pub mod record;
mod replay;
mod sweep;

/// MPCFormer socially-aware planning as a SUMO co-simulation controller.
#[derive(Debug, Parser)]
#[command(name = "mpcformer", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Calibrate the US-101 world against NGSIM (Table 7), optionally searching parameters.
    Calibrate(calibrate::CalibrateArgs),
    /// Run closed-loop episodes: cases x planners x episodes, in parallel, resumable.
    Sweep(sweep::SweepArgs),
    /// Join the episodes.jsonl of several shards.
    Merge(sweep::MergeArgs),
    /// Tables and plots from a sweep directory.
    Report(sweep::ReportArgs),
    /// Re-run one episode of a sweep from its seed (optionally in sumo-gui, with a trace).
    Replay(replay::ReplayArgs),
    /// Benchmarks that print a ratio against a peer measured in the same run.
    Bench(bench::BenchArgs),
    /// Record a dataset (SUMO FCD of the world's cases, or an NGSIM file).
    Record(record::RecordArgs),
    /// Open-loop prediction errors (paper Table 4) of a model on a dataset's test split.
    EvalPrediction(eval_prediction::EvalPredictionArgs),
    /// Social interaction norms and the counterfactual (paper Tables 5-6).
    Explain(explain::ExplainArgs),
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(args) => calibrate::run(args),
        Command::Sweep(args) => sweep::run_sweep(args),
        Command::Merge(args) => sweep::run_merge(args),
        Command::Report(args) => sweep::run_report(args),
        Command::Replay(args) => replay::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Record(args) => record::run(args),
        Command::EvalPrediction(args) => eval_prediction::run(args),
        Command::Explain(args) => explain::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
