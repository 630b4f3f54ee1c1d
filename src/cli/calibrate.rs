//! `mpcformer calibrate`: runs the world's calibration case (or `--case`) for K seeds in parallel
//! and compares with NGSIM (its measured field and Table 7, the macro speed field, per-lane
//! densities, net gaps); `--all-cases` runs every case of the world into OUT/<case>/ and writes
//! OUT/cases.csv, cases.md and speed_sixths.png (resumable); `--search` tunes the world's
//! `[search]` parameters with Nelder-Mead and writes the best to the calibrated file
//! ([`crate::traffic::calibration_report`]).

use std::path::PathBuf;
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};

use crate::traffic::calibration_report::{
    all_cases_report, calibration_report, calibration_search, ngsim_reference_note, ngsim_summary, CalibrateRequest,
};
use crate::traffic::search::Evaluation;

/// Arguments of `mpcformer calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// World scenario file.
    #[arg(long, default_value = "scenarios/us101_world.toml", value_parser = crate::tools::shipped_path)]
    pub world: PathBuf,
    /// Output folder (calibration.csv, calibration.md, speed_field.csv, speed_by_time.csv,
    /// lane_density.csv, case.csv, field.png, speed_sixths.png; search/ for --search; one folder
    /// per case and cases.csv, cases.md, speed_sixths.png for --all-cases).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of seeds (K), run in parallel.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// First seed; seeds are first..first+K.
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Measured duration per run after the warm-up (s); NGSIM's 45 minutes by default.
    #[arg(long, default_value_t = 2700.0)]
    pub duration_s: f64,
    /// Case to run (default: the world's calibration_case).
    #[arg(long)]
    pub case: Option<String>,
    /// Parallel SUMO processes (default: the number of CPUs).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Keep each run's SUMO files under OUT/runs.
    #[arg(long)]
    pub keep_runs: bool,
    /// Tune the [search] parameters (Nelder-Mead), resumable from OUT/search/evaluations.jsonl.
    #[arg(long, conflicts_with = "all_cases")]
    pub search: bool,
    /// Run every case of the world into OUT/<case>/ (a case whose outputs exist is skipped) and
    /// write OUT/cases.csv, cases.md and speed_sixths.png.
    #[arg(long, conflicts_with = "case")]
    pub all_cases: bool,
    /// Nelder-Mead iterations for --search.
    #[arg(long, default_value_t = 30)]
    pub max_iters: u64,
}

/// Arguments of `mpcformer ngsim-summary`.
#[derive(Debug, clap::Args)]
pub struct NgsimSummaryArgs {
    /// World scenario file (its targets file names the fields and the summary file).
    #[arg(long, default_value = "scenarios/us101_world.toml", value_parser = crate::tools::shipped_path)]
    pub world: PathBuf,
    /// The shared NGSIM folder (default: $MPCFORMER_SHARED/ngsim, else ../shared/ngsim).
    #[arg(long)]
    pub ngsim: Option<PathBuf>,
    /// Compare with the shipped summary and exit 1 if it differs; write nothing.
    #[arg(long)]
    pub check: bool,
}

/// Runs `mpcformer ngsim-summary`: derives the shipped summary of NGSIM's macro field from the
/// shared folder and prints the figures it is made from.
pub fn run_ngsim_summary(args: NgsimSummaryArgs) -> anyhow::Result<ExitCode> {
    let dir = args.ngsim.unwrap_or_else(crate::tools::shared_ngsim_dir);
    let outcome = ngsim_summary(&args.world, &dir, args.check)?;
    for l in &outcome.lines {
        println!("{l}");
    }
    let state = match (args.check, outcome.up_to_date) {
        (_, true) => "up to date",
        (true, false) => "DIFFERS from what the shared files give",
        (false, false) => "written",
    };
    println!("{}: {state}", outcome.file.display());
    Ok(if args.check && !outcome.up_to_date { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

/// Runs the subcommand.
pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    eprintln!("{}", ngsim_reference_note(&args.world)?);
    let req = CalibrateRequest {
        world: args.world,
        out: args.out,
        seeds: args.seeds,
        first_seed: args.first_seed,
        duration_s: args.duration_s,
        case: args.case,
        jobs: args.jobs,
        keep_runs: args.keep_runs,
    };
    if args.search {
        let bar = ProgressBar::new_spinner();
        bar.set_style(ProgressStyle::with_template("{spinner} {elapsed_precise} {msg}").expect("template"));
        let progress = |e: &Evaluation, replayed: bool| {
            bar.set_message(format!("{} theta {:?} objective {:.3}", if replayed { "replayed" } else { "evaluated" }, e.theta, e.objective));
            bar.tick();
            if !replayed {
                bar.println(format!("theta {:?} -> objective {:.3} ({:?})", e.theta, e.objective, e.error_pct));
            }
        };
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        let outcome = calibration_search(&req, args.max_iters, command, &progress)?;
        bar.finish_and_clear();
        println!(
            "best theta {:?}, objective {:.3} %^2 ({} new evaluations, {} replayed from the log); written to {}",
            outcome.best_theta,
            outcome.best_objective,
            outcome.evaluations,
            outcome.replayed,
            outcome.written.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    if args.all_cases {
        let bars = super::progress_bars("{bar:30} {pos}/{len} SUMO runs {elapsed_precise} (eta {eta})", true);
        let md = all_cases_report(&req, &bars, &|line| eprintln!("{line}"))?;
        print!("{md}");
        return Ok(ExitCode::SUCCESS);
    }
    let report = calibration_report(&req, &super::progress_bars("{bar:30} {pos}/{len} SUMO runs {elapsed_precise} (eta {eta})", true))?;
    print!("{}", report.markdown);
    Ok(ExitCode::SUCCESS)
}
