//! `mpcformer record`: records trajectories of the calibrated US-101 world from SUMO (cases x
//! seeds, in parallel), or reads an NGSIM file or the complete NGSIM scenes, cuts sliding windows with the scene builder and
//! writes the dataset directory of models/README.md section 1 ([`crate::dataset::record`]).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::dataset::record::{record_dataset, DatasetRequest};

/// Arguments of `mpcformer record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Output dataset directory.
    #[arg(long)]
    pub out: PathBuf,
    /// World scenario file.
    #[arg(long, default_value = "scenarios/us101_world.toml", value_parser = crate::tools::shipped_path)]
    pub world: PathBuf,
    /// Cases to record (comma separated).
    #[arg(long, value_delimiter = ',', default_value = "case1,case2,case3,case4,case5,case6")]
    pub cases: Vec<String>,
    /// Seeds per case; seeds are first-seed..first-seed+seeds.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// Recorded time per run after the warm-up (s).
    #[arg(long, default_value_t = 180.0)]
    pub duration_s: f64,
    /// Warm-up before recording (s; default: the world's warmup_s).
    #[arg(long)]
    pub warmup_s: Option<f64>,
    /// Future steps N of 0.2 s (1..=25).
    #[arg(long, default_value_t = 25)]
    pub horizon: usize,
    /// Interval between samples of one ego (s).
    #[arg(long, default_value_t = 1.0)]
    pub sample_every_s: f64,
    /// Read this NGSIM trajectory file instead of running SUMO (source "ngsim").
    #[arg(long)]
    pub ngsim: Option<PathBuf>,
    /// With --ngsim: read at most this many rows.
    #[arg(long)]
    pub ngsim_rows: Option<usize>,
    /// Read the complete NGSIM scenes of this folder (scenes.csv, tracks.csv; e.g.
    /// ../shared/ngsim/us101_scenes) instead of running SUMO (source "ngsim-scenes"); split by
    /// the same blocks of NGSIM's clock as the subset's dataset.
    #[arg(long)]
    pub ngsim_scenes: Option<PathBuf>,
    /// Egos need this many of the most recent history rows (0.2 s apart, of 20) observed
    /// (default 20, the full 3.8 s; 16, 3 s, with --ngsim-scenes).
    #[arg(long)]
    pub min_history_steps: Option<usize>,
    /// Parallel SUMO processes (default: the number of CPUs).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Keep each run's SUMO files (routes, fcd.xml) under OUT/runs.
    #[arg(long)]
    pub keep_runs: bool,
}

/// Runs the subcommand.
pub fn run(args: RecordArgs) -> anyhow::Result<ExitCode> {
    let req = DatasetRequest {
        out: args.out,
        world: args.world,
        cases: args.cases,
        seeds: args.seeds,
        first_seed: args.first_seed,
        duration_s: args.duration_s,
        warmup_s: args.warmup_s,
        horizon: args.horizon,
        sample_every_s: args.sample_every_s,
        ngsim: args.ngsim,
        ngsim_rows: args.ngsim_rows,
        ngsim_scenes: args.ngsim_scenes,
        min_history_steps: args.min_history_steps,
        jobs: args.jobs,
        keep_runs: args.keep_runs,
    };
    let s = record_dataset(&req, &super::progress_bars("{elapsed_precise} [{bar:30}] {pos}/{len} runs {msg}", false))?;
    println!("wrote {} samples ({} ego tracks, source {}) to {}", s.samples, s.tracks, s.source, req.out.display());
    Ok(ExitCode::SUCCESS)
}
