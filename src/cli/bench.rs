//! `mpcformer bench ...`.

use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::bench::traci::{run as run_traci, TraciBenchOptions};

#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    which: Which,
}

#[derive(Debug, Subcommand)]
enum Which {
    /// TraCI client vs SUMO alone, Python traci and libsumo on the anchor scenario.
    Traci {
        /// Steps of 0.1 s.
        #[arg(long, default_value_t = 3600)]
        steps: u32,
        /// Runs per variant (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: u32,
        /// Entering flow (veh/h) on the 5-lane 1 km road.
        #[arg(long, default_value_t = 6000.0)]
        flow: f64,
        /// SUMO seed.
        #[arg(long, default_value_t = 42)]
        seed: u64,
    },
    /// ONNX model latency for one scene (horizons 1, 3, 5 s; batches of candidate plans).
    Onnx {
        #[arg(long, default_value = "models/mpcformer.onnx")]
        model: std::path::PathBuf,
        /// Timed calls per configuration (median reported).
        #[arg(long, default_value_t = 200)]
        iters: usize,
        /// Candidate plans per call.
        #[arg(long, value_delimiter = ',', default_value = "1,8")]
        batches: Vec<usize>,
        #[arg(long, default_value_t = 1)]
        threads: usize,
    },
}

pub fn run(args: BenchArgs) -> anyhow::Result<ExitCode> {
    match args.which {
        Which::Traci { steps, repeats, flow, seed } => {
            anyhow::ensure!(steps > 0, "--steps must be positive");
            anyhow::ensure!(flow >= 0.0 && flow.is_finite(), "--flow must be a non-negative number of veh/h");
            let mut opts = TraciBenchOptions { steps, repeats, seed, ..Default::default() };
            opts.road.flow_veh_h = flow;
            let report = run_traci(&opts, |v| eprintln!("bench traci: {v} ..."))?;
            print!("{}", report.render());
            Ok(ExitCode::SUCCESS)
        }
        Which::Onnx { model, iters, batches, threads } => {
            anyhow::ensure!(batches.iter().all(|b| *b > 0), "--batches must be positive");
            let opts = crate::bench::onnx::OnnxBenchOptions { model, iters, batches, threads, ..Default::default() };
            print!("{}", crate::bench::onnx::run(&opts)?.render());
            Ok(ExitCode::SUCCESS)
        }
    }
}
