//! `mpcformer bench plan` and `mpcformer bench mpc-gap`: thin wrappers over
//! [`crate::bench::plan`] and [`crate::bench::mpc_gap`] (physics-only social model until the
//! learned ONNX model is wired in).

use std::process::ExitCode;

use crate::bench::{mpc_gap, plan};
use crate::model::PhysicsModel;

/// `bench` subcommands.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub which: BenchWhich,
}

/// Which benchmark.
#[derive(Debug, clap::Subcommand)]
pub enum BenchWhich {
    /// Per-step planning latency for horizons 5, 3, 1 s beside the paper's Table 11.
    Plan {
        /// Sampled scenes per horizon.
        #[arg(long, default_value_t = 200)]
        scenes: usize,
        /// Consecutive planning steps per scene.
        #[arg(long, default_value_t = 5)]
        steps: usize,
        /// Sampler seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Fast MPC solver's cost relative to the exact branch and bound.
    MpcGap {
        /// Sampled scenes.
        #[arg(long, default_value_t = 1000)]
        scenes: usize,
        /// Sampler seed.
        #[arg(long, default_value_t = 2)]
        seed: u64,
        /// Horizon in steps of 0.2 s.
        #[arg(long, default_value_t = 25)]
        horizon_steps: usize,
        /// Exact solver node limit per scene.
        #[arg(long, default_value_t = 20_000)]
        node_limit: usize,
    },
}

/// Runs the chosen benchmark, printing its report to stdout.
pub fn run(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let mut out = std::io::stdout().lock();
    match args.which {
        BenchWhich::Plan { scenes, steps, seed } => {
            let cfg = plan::PlanBenchConfig { scenes, steps_per_scene: steps, seed, ..Default::default() };
            let rows = plan::plan_latency(|s| PhysicsModel { geom: s.geom, dt: s.dt, ..PhysicsModel::default() }, &cfg);
            plan::write_report(&rows, "mpcformer-physics", &mut out)?;
        }
        BenchWhich::MpcGap { scenes, seed, horizon_steps, node_limit } => {
            let cfg = mpc_gap::GapBenchConfig { scenes, seed, horizon_steps, node_limit };
            let (rows, summary) = mpc_gap::mpc_gap(&PhysicsModel::default(), &cfg);
            mpc_gap::write_report(&rows, &summary, "mpcformer-physics", horizon_steps, &mut out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
