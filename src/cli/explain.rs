//! `mpcformer explain`: explainability of the learned social dynamics on one dataset sample
//! (paper Figure 9, Tables 5 and 6): the time-averaged Frobenius norms of the social blocks per
//! neighbour, and the counterfactual where the ego's true future is replaced by an accelerating
//! left lane change (each vehicle's longitudinal, lateral and speed difference at the end of the
//! horizon). Writes OUT/explain_norms.csv, OUT/explain_counterfactual.csv and OUT/explain.md
//! ([`crate::eval::explain::explain_sample`]).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::eval::explain::{explain_sample, Counterfactual, ExplainRequest};

use super::eval_prediction::SplitArg;

/// Arguments of `mpcformer explain`.
#[derive(Debug, clap::Args)]
pub struct ExplainArgs {
    /// The ONNX model.
    #[arg(long)]
    pub model: PathBuf,
    /// The dataset directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Sample index in the dataset (default: the first sample of the split with all six
    /// neighbours present, else the one with the most).
    #[arg(long)]
    pub sample: Option<usize>,
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    pub split: SplitArg,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Counterfactual: extra ego acceleration (m/s^2).
    #[arg(long, default_value_t = 0.5)]
    pub extra_accel: f64,
    /// Counterfactual: left lane change (m).
    #[arg(long, default_value_t = 3.66)]
    pub lane_change_m: f64,
    /// Counterfactual: lane change duration (s).
    #[arg(long, default_value_t = 4.0)]
    pub lane_change_s: f64,
}

/// Runs the subcommand.
pub fn run(args: ExplainArgs) -> anyhow::Result<ExitCode> {
    let req = ExplainRequest {
        model: args.model,
        data: args.data,
        out: args.out,
        sample: args.sample,
        split: args.split.into(),
        seed: args.seed,
        counterfactual: Counterfactual { extra_accel_mps2: args.extra_accel, lane_change_m: args.lane_change_m, lane_change_s: args.lane_change_s },
    };
    let report = explain_sample(&req)?;
    print!("{}{}", report.norms_csv, report.counterfactual_csv);
    Ok(ExitCode::SUCCESS)
}
