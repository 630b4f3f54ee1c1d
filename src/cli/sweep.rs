//! `mpcformer sweep`, `mpcformer merge`, `mpcformer report`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;

use crate::episode::{OffRampScenario, WarmStates};
use crate::planner::PlannerOptions;
use crate::sweep::{merge, run_offramp_sweep, RunSettings, Shard, SweepRequest};
use crate::traffic::Grid;

#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The scenario file (e.g. scenarios/offramp.toml).
    pub scenario: PathBuf,
    /// Planners to compare (pas, ns, mpcformer-physics, mpcformer).
    #[arg(long = "planner", required = true, num_args = 1..)]
    pub planners: Vec<String>,
    /// Episodes per case, at least 1 (default: the scenario's episodes_per_case).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub episodes: Option<u32>,
    /// Only these cases (default: the scenario's).
    #[arg(long = "case", num_args = 1..)]
    pub cases: Option<Vec<String>>,
    /// Instead of the scenario's cases, a grid of v/c x aggressive share (with
    /// --aggressive-share): the v/c values as a comma list (0.4,0.6,0.8) or an inclusive range
    /// start:stop:step (0.2:1.0:0.1), each in (0, 2]. Cells are named vc<v/c>_agg<share>.
    #[arg(long = "vc", value_name = "LIST|START:STOP:STEP", requires = "aggressive_share", conflicts_with = "cases", allow_hyphen_values = true)]
    pub vc: Option<String>,
    /// The grid's shares of aggressive drivers (the rest are normal), in [0, 1]: a comma list
    /// (0,0.25,0.5,0.75,1) or start:stop:step. Needs --vc.
    #[arg(long = "aggressive-share", value_name = "LIST|START:STOP:STEP", requires = "vc", conflicts_with = "cases", allow_hyphen_values = true)]
    pub aggressive_share: Option<String>,
    /// Parallel workers, one SUMO each (default: the number of cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Output directory; episodes.jsonl there is appended to (rerun = resume).
    #[arg(long)]
    pub out: PathBuf,
    /// Run only part i of n (0-based), for a job array; join with `mpcformer merge`.
    #[arg(long, value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    /// The learned model for `mpcformer` (default models/mpcformer.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The trained policy for `ns` (default models/ns_ppo.onnx).
    #[arg(long)]
    pub ns_policy: Option<PathBuf>,
    /// Also write the report (tables and plots) when done.
    #[arg(long)]
    pub report: bool,
    /// If --out holds results of another configuration, move them aside
    /// (episodes.jsonl.replaced-<time>) and start over instead of refusing.
    #[arg(long)]
    pub restart: bool,
    /// An episode whose planner fell back on at least this share of its planning steps is an
    /// error row (0 < share <= 1; 1 = only when it fell back on every step).
    #[arg(long, default_value_t = RunSettings::default().planner_failure_share)]
    pub planner_failure_share: f64,
    /// Stop the sweep when a planner's first N episodes all fail with the same cause (0 = never).
    #[arg(long, default_value_t = RunSettings::default().stop_after_same_cause)]
    pub stop_after_same_cause: usize,
    /// Where warmed-up SUMO states per (case, seed) are kept and reused (default
    /// $MPCFORMER_WARM_STATES, else OUT/warm_states); the traffic is the same with or without them.
    #[arg(long)]
    pub warm_states: Option<PathBuf>,
    /// Run the warm-up in every episode instead of loading warm states.
    #[arg(long, conflicts_with = "warm_states")]
    pub no_warm_states: bool,
    /// Per-step deadline of the MPC planners' search (ms; 0 = none: the plans, and so the
    /// results, do not depend on the machine's speed; default: the MPC setting's, 50).
    #[arg(long)]
    pub deadline_ms: Option<f64>,
}

pub fn run_sweep(args: SweepArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.planner_failure_share > 0.0 && args.planner_failure_share <= 1.0,
        "--planner-failure-share must be in (0, 1], got {}",
        args.planner_failure_share
    );
    let scenario = OffRampScenario::load(&args.scenario)?;
    let scenario = match grid_of(args.vc.as_deref(), args.aggressive_share.as_deref())? {
        Some(grid) => scenario.with_grid(&grid)?,
        None => scenario,
    };
    let workers = args.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    anyhow::ensure!(workers >= 1, "--workers must be at least 1");
    let mut planner_options = PlannerOptions::default();
    if let Some(m) = args.model {
        planner_options.model_file = m;
    }
    if let Some(p) = args.ns_policy {
        planner_options.ns_policy_file = p;
    }
    if let Some(d) = args.deadline_ms {
        planner_options.mpc.deadline_ms = d;
    }
    let req = SweepRequest {
        planners: args.planners,
        episodes: args.episodes,
        cases: args.cases,
        workers,
        shard: args.shard.unwrap_or(Shard::ALL),
        show_progress: true,
        planner_options,
        settings: RunSettings { planner_failure_share: args.planner_failure_share, stop_after_same_cause: args.stop_after_same_cause },
        restart: args.restart,
        warm_states: warm_states_of(args.no_warm_states, args.warm_states, &args.out),
    };
    let t0 = std::time::Instant::now();
    let summary = run_offramp_sweep(&scenario, &req, &args.out)?;
    if let Some(why) = &summary.stopped_early {
        eprintln!("sweep: stopped early: {why}");
    }
    eprintln!(
        "sweep: {} episodes planned, {} already done, {} run now, {} error rows ({:.0} s) -> {}",
        summary.planned,
        summary.skipped,
        summary.ok + summary.errors,
        summary.errors,
        t0.elapsed().as_secs_f64(),
        args.out.join("episodes.jsonl").display()
    );
    if args.report {
        for f in crate::report::write_report(&args.out)? {
            eprintln!("report: {}", f.display());
        }
    }
    // Exit 2: the batch finished (or stopped early) but some episodes could not be run or their
    // planner failed (see their error rows).
    Ok(if summary.complete() { ExitCode::SUCCESS } else { ExitCode::from(2) })
}

/// The grid of `--vc` and `--aggressive-share` (clap makes them come together).
fn grid_of(vc: Option<&str>, aggressive_share: Option<&str>) -> anyhow::Result<Option<Grid>> {
    match (vc, aggressive_share) {
        (Some(vc), Some(share)) => Ok(Some(Grid::parse(vc, share)?)),
        (None, None) => Ok(None),
        _ => anyhow::bail!("--vc and --aggressive-share go together"),
    }
}

/// The warm-state setting of `--no-warm-states` / `--warm-states DIR`.
/// The warm-state cache: `dir` if given, else [`WarmStates::default_dir`] of the results
/// directory `out`; none with `--no-warm-states`.
pub fn warm_states_of(off: bool, dir: Option<PathBuf>, out: &Path) -> Option<WarmStates> {
    (!off).then(|| WarmStates::new(&dir.unwrap_or_else(|| WarmStates::default_dir(out))))
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The merged results file to create.
    #[arg(long)]
    pub out: PathBuf,
    /// Shard results (episodes.jsonl files).
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
}

pub fn run_merge(args: MergeArgs) -> anyhow::Result<ExitCode> {
    let s = merge(&args.inputs, &args.out)?;
    for (file, line) in &s.cut_lines {
        eprintln!("merge: {}:{line}: the last line was cut short (a crash during a write?); 1 line left out", file.display());
    }
    eprintln!("merge: {} episodes from {} files -> {}", s.rows, args.inputs.len(), args.out.display());
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A sweep output directory (with episodes.jsonl).
    pub dir: PathBuf,
    /// Instead of the report: compare DIR (run A) with this run (B), side by side with
    /// significance tests, into DIR/compare.md and DIR/compare.csv.
    #[arg(long, value_name = "OTHER_DIR")]
    pub compare: Option<PathBuf>,
}

pub fn run_report(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let written = match &args.compare {
        Some(other) => crate::report::write_comparison(&args.dir, other)?,
        None => crate::report::write_report(&args.dir)?,
    };
    for f in written {
        println!("{}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}
