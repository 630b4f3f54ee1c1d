//! Command-line interface (clap). Subcommands only: each parses its arguments into the request
//! of one library function, calls it and prints its result. Errors are printed once, with their
//! cause chain, here at the top; progress bars are drawn here from the library's reports.

use std::process::ExitCode;
use std::sync::{Mutex, PoisonError};

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use crate::tools::Progress;

mod bench;
pub mod calibrate;
pub mod eval_prediction;
pub mod explain;
pub mod record;
mod replay;
mod signals;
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
    /// Derive the shipped summary of NGSIM's macro field from the shared folder (--check: compare).
    NgsimSummary(calibrate::NgsimSummaryArgs),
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
    // Before any thread: it sets a process environment variable.
    crate::tools::turn_onnxruntime_telemetry_off();
    signals::install();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(args) => calibrate::run(args),
        Command::NgsimSummary(args) => calibrate::run_ngsim_summary(args),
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
            eprintln!("error: {}", describe(&e));
            ExitCode::FAILURE
        }
    }
}

/// Draws a pipeline's [`Progress`] reports: a bar in `template` per stage, left on screen when
/// the stage is done, or cleared with `clear`.
fn progress_bars(template: &'static str, clear: bool) -> impl Fn(Progress) + Sync {
    let bar: Mutex<Option<ProgressBar>> = Mutex::new(None);
    move |p| {
        let mut bar = bar.lock().unwrap_or_else(PoisonError::into_inner);
        match p {
            Progress::Start { steps } => {
                let b = ProgressBar::new(steps);
                b.set_style(ProgressStyle::with_template(template).expect("template"));
                *bar = Some(b);
            }
            Progress::Step => {
                if let Some(b) = bar.as_ref() {
                    b.inc(1);
                }
            }
            Progress::Done => match bar.take() {
                Some(b) if clear => b.finish_and_clear(),
                Some(b) => b.finish(),
                None => {}
            },
        }
    }
}

/// The error and its causes on one line, each cause once ([`crate::tools::error_chain`]).
pub fn describe(e: &anyhow::Error) -> String {
    crate::tools::error_chain(e.as_ref())
}

#[cfg(test)]
mod tests {
    /// Issue 15, item 5: a missing network file printed its cause three times.
    #[test]
    fn a_missing_network_file_prints_its_cause_once() {
        let d = tempfile::tempdir().unwrap();
        let corridor = std::fs::read_to_string(crate::road::us101_corridor_file()).unwrap();
        let net_line = corridor.lines().find(|l| l.starts_with("net = ")).unwrap().to_string();
        std::fs::write(d.path().join("corridor.toml"), corridor.replace(&net_line, "net = \"missing.net.xml\"")).unwrap();
        let scen = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        let world = std::fs::read_to_string(scen.join("us101_world.toml"))
            .unwrap()
            .replace("corridor = \"../sumo_networks/us101/corridor.toml\"", &format!("corridor = \"{}\"", d.path().join("corridor.toml").display()))
            .replace("calibration_targets = \"", &format!("calibration_targets = \"{}/", scen.display()))
            .replace("calibrated = \"", &format!("calibrated = \"{}/", scen.display()));
        std::fs::write(d.path().join("world.toml"), world).unwrap();
        let e = anyhow::Error::from(crate::traffic::World::load(&d.path().join("world.toml")).unwrap_err());
        assert!(format!("{e:#}").matches("No such file or directory").count() > 1, "the old printing repeated it");
        let text = super::describe(&e);
        assert_eq!(text.matches("No such file or directory").count(), 1, "{text}");
        assert!(text.contains("missing.net.xml"), "{text}");
    }
}
