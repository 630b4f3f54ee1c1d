//! `mpcformer eval-prediction`: open-loop prediction errors (paper Table 4) on one or several
//! datasets' splits, given the ego's true future controls: one or several ONNX models, constant
//! velocity, physics-only and physics-IDM. Writes OUT/prediction.csv and .md per dataset and
//! OUT/table4.csv and .md side by side ([`crate::eval::prediction`]).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::eval::prediction::{evaluate_prediction, PredictionRequest, Split};

/// Which samples to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    Train,
    Validation,
    Test,
    /// Every sample (no Python needed for the split).
    All,
}

impl From<SplitArg> for Split {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Train => Split::Train,
            SplitArg::Validation => Split::Validation,
            SplitArg::Test => Split::Test,
            SplitArg::All => Split::All,
        }
    }
}

/// Arguments of `mpcformer eval-prediction`.
#[derive(Debug, clap::Args)]
pub struct EvalPredictionArgs {
    /// The ONNX model(s); several (e.g. the training seeds of one configuration) are reported each
    /// and as mean ± sd.
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// The dataset directory (or several: one block of rows each in OUT/table4.md).
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Split part (the training's 70/10/20 split by track id with --seed): one for every
    /// dataset, or one per --data in its order (e.g. `--split test all` for NGSIM held-out
    /// vehicles and a SUMO recording of unseen seeds).
    #[arg(long, value_enum, num_args = 1.., default_values_t = [SplitArg::Test])]
    pub split: Vec<SplitArg>,
    /// Seed of the split (as `train --split-seed`, default 0).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluate at most this many samples (the first of the split) per dataset.
    #[arg(long)]
    pub max_samples: Option<usize>,
    /// Speed limit in the road facts of the dataset scenes (m/s); no model uses it as a desired speed.
    #[arg(long, default_value_t = 29.0)]
    pub speed_limit_mps: f64,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Time constants (s, > 0) of the decaying-acceleration baseline, one row each: constant
    /// heading, present acceleration decaying as e^(-t/tau). 0.3 is the shipped model's
    /// acceleration prior (`train --accel-prior-tau`); several values screen it (on `--split validation`).
    #[arg(long, num_args = 1.., default_values_t = [0.3])]
    pub accel_tau: Vec<f64>,
}

/// Runs the subcommand: per dataset OUT/prediction.csv and .md (OUT/<dataset>/ when there are
/// several datasets), and OUT/table4.csv and .md with every dataset side by side; prints the one
/// dataset's CSV, or Table 4 for several.
pub fn run(args: EvalPredictionArgs) -> anyhow::Result<ExitCode> {
    let req = PredictionRequest {
        models: args.model,
        data: args.data,
        out: args.out,
        split: args.split.into_iter().map(Split::from).collect(),
        seed: args.seed,
        max_samples: args.max_samples,
        speed_limit_mps: args.speed_limit_mps,
        threads: args.threads,
        accel_tau: args.accel_tau,
    };
    let report = evaluate_prediction(&req, &super::progress_bars("{elapsed_precise} [{bar:30}] {pos}/{len} samples", true))?;
    match report.prediction_csv.as_slice() {
        [one] => print!("{one}"),
        _ => print!("{}", report.table4_csv),
    }
    Ok(ExitCode::SUCCESS)
}
