//! `mpcformer bench ...`.

use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::bench::traci::{run as run_traci, TraciBenchOptions};
use crate::bench::{mpc_gap, plan};
use crate::model::PhysicsModel;

#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    which: Which,
}

#[derive(Debug, Subcommand)]
enum Which {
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
        /// Plan with this learned model (ONNX) instead of the physics-only model.
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        /// Plan on scenes recorded from SUMO traffic of this case of the US-101 world (e.g.
        /// case2) instead of sampled ones; up to --scenes of them.
        #[arg(long)]
        recorded: Option<String>,
        /// Seconds of SUMO traffic recorded for --recorded (after the world's warm-up).
        #[arg(long, default_value_t = 60.0)]
        record_s: f64,
        /// Plan on the scenes the planner met in closed-loop SUMO episodes of this case (e.g.
        /// case3; episode 0 of `mpcformer sweep`, driven by mpcformer-physics), up to --scenes of
        /// them, with the sweep's settings (the scenario's desired speed, one thread): the hard
        /// situations of `bench closed-loop`.
        #[arg(long, conflicts_with = "recorded")]
        closed_loop: Option<String>,
        /// Per-step deadline of the fast solver (ms; 0 = none; default: the MPC setting's).
        #[arg(long)]
        deadline_ms: Option<f64>,
    },
    /// Planning time per step in seeded SUMO episodes (both MPC planners), as the sweep runs them.
    ClosedLoop {
        /// The scenario file.
        #[arg(long, default_value = "scenarios/offramp.toml", value_parser = crate::tools::shipped_path)]
        scenario: std::path::PathBuf,
        #[arg(long = "planner", num_args = 1.., default_values = ["mpcformer-physics", "mpcformer"])]
        planners: Vec<String>,
        #[arg(long = "case", num_args = 1.., default_values = ["case2", "case3", "case6"])]
        cases: Vec<String>,
        /// Episodes per case and planner (the sweep's first episodes and seeds).
        #[arg(long, default_value_t = 2)]
        episodes: u32,
        /// Parallel workers, one SUMO each.
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Per-step deadline of the fast solver (ms; 0 = none; default: the MPC setting's).
        #[arg(long)]
        deadline_ms: Option<f64>,
        /// The learned model for `mpcformer` (default models/mpcformer.onnx).
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        /// Run every warm-up instead of loading warm states.
        #[arg(long)]
        no_warm_states: bool,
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
        /// Compare on the coupled problems of this learned model (ONNX) instead of the
        /// physics-only model.
        #[arg(long)]
        model: Option<std::path::PathBuf>,
    },
    /// Episodes per minute of the off-ramp sweep with 1 and with W workers, cold and from warm
    /// states; then per planner against SUMO alone on the same episodes (`sumo_alone_ratio`).
    Sweep {
        /// The scenario file.
        #[arg(long, default_value = "scenarios/offramp.toml", value_parser = crate::tools::shipped_path)]
        scenario: std::path::PathBuf,
        #[arg(long = "planner", num_args = 1.., default_value = "pas")]
        planners: Vec<String>,
        #[arg(long = "case", num_args = 1.., default_values = ["case1", "case2", "case4", "case5"])]
        cases: Vec<String>,
        /// Episodes per case.
        #[arg(long, default_value_t = 3)]
        episodes: u32,
        /// The larger worker count (default: the number of cores).
        #[arg(long)]
        workers: Option<usize>,
    },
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
        #[arg(long, default_value = "models/mpcformer.onnx", value_parser = crate::tools::shipped_path)]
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
        Which::Plan { scenes, steps, seed, model, recorded, record_s, closed_loop, deadline_ms } => {
            let mut out = std::io::stdout().lock();
            let mut cfg = plan::PlanBenchConfig { scenes, steps_per_scene: steps, seed, ..Default::default() };
            if let Some(d) = deadline_ms {
                cfg.settings.deadline_ms = d;
            }
            let source = match (&recorded, &closed_loop) {
                (None, Some(case)) => {
                    let sc = crate::episode::OffRampScenario::load(&crate::episode::offramp_scenario_file())?;
                    eprintln!("bench plan: collecting the scenes of closed-loop episodes of {case} ...");
                    let given = crate::bench::closed_loop::episode_scenes(&sc, case, scenes)?;
                    anyhow::ensure!(!given.is_empty(), "the episodes of {case} gave no scenes");
                    let text = format!("{} scenes met by mpcformer-physics in closed-loop SUMO episodes ({case}), sweep settings", given.len());
                    cfg.given = Some(given);
                    cfg.settings.v_des_mps = sc.planner_context().desired_speed_setting_mps;
                    cfg.settings.parallel = false;
                    text
                }
                (None, None) => "sampled scenes (seeded synthetic dense traffic)".to_string(),
                (Some(case), _) => {
                    anyhow::ensure!(record_s > 0.0 && record_s.is_finite(), "--record-s must be a positive number of seconds");
                    eprintln!("bench plan: recording {record_s} s of {case} in SUMO ...");
                    let given = crate::bench::recorded::recorded_scenes(case, seed, record_s, scenes)?;
                    anyhow::ensure!(!given.is_empty(), "the recording of {case} gave no scenes");
                    let text = format!("{} scenes recorded from SUMO ({case}, seed {seed}, {record_s} s)", given.len());
                    cfg.given = Some(given);
                    text
                }
            };
            match model {
                None => {
                    let rows = plan::plan_latency(|s| PhysicsModel { geom: s.geom, ..PhysicsModel::default() }, &cfg);
                    plan::write_report(&rows, crate::planner::MPCFORMER_PHYSICS, &source, &mut out)?;
                }
                Some(file) => {
                    // Fail before the benchmark on a missing or mismatched model.
                    crate::model::onnx::OnnxSocialModel::load(&file, Default::default())?;
                    let load = |_: &crate::mpc::MpcSettings| {
                        crate::model::onnx::OnnxSocialModel::load(&file, Default::default()).expect("loaded once already")
                    };
                    let rows = plan::plan_latency(load, &cfg);
                    plan::write_report(&rows, "mpcformer (ONNX)", &source, &mut out)?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Which::MpcGap { scenes, seed, horizon_steps, node_limit, model } => {
            let mut out = std::io::stdout().lock();
            let cfg = mpc_gap::GapBenchConfig { scenes, seed, horizon_steps, node_limit };
            match model {
                None => {
                    let (rows, summary) = mpc_gap::mpc_gap(&PhysicsModel::default(), &cfg);
                    mpc_gap::write_report(&rows, &summary, crate::planner::MPCFORMER_PHYSICS, horizon_steps, &mut out)?;
                }
                Some(file) => {
                    let m = crate::model::onnx::OnnxSocialModel::load(&file, Default::default())?;
                    let (rows, summary) = mpc_gap::mpc_gap(&m, &cfg);
                    mpc_gap::write_report(&rows, &summary, "mpcformer (ONNX)", horizon_steps, &mut out)?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Which::ClosedLoop { scenario, planners, cases, episodes, workers, deadline_ms, model, no_warm_states } => {
            let sc = crate::episode::OffRampScenario::load(&scenario)?;
            let mut options = crate::planner::PlannerOptions::default();
            if let Some(d) = deadline_ms {
                options.mpc.deadline_ms = d;
            }
            if let Some(m) = model {
                options.model_file = m;
            }
            let cfg = crate::bench::closed_loop::ClosedLoopConfig {
                planners,
                cases,
                episodes,
                workers,
                options,
                warm_states: super::sweep::warm_states_of(no_warm_states, None, std::path::Path::new(crate::bench::closed_loop::BENCH_OUT)),
            };
            eprintln!("bench closed-loop: {} episodes on {workers} workers ...", cfg.episodes as usize * cfg.cases.len() * cfg.planners.len());
            let rows = crate::bench::closed_loop::run(&sc, &cfg)?;
            let mut out = std::io::stdout().lock();
            crate::bench::closed_loop::write_report(&rows, sc.spec.episode.planning_interval_s * 1e3, workers, &mut out)?;
            Ok(ExitCode::SUCCESS)
        }
        Which::Sweep { scenario, planners, cases, episodes, workers } => {
            let sc = crate::episode::OffRampScenario::load(&scenario)?;
            let w = workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            eprintln!("bench sweep: {} episodes with 1 and {w} workers ...", episodes as usize * cases.len() * planners.len());
            let rates = crate::bench::sweep::run(&sc, &planners, &cases, episodes, w)?;
            print!("{}", crate::bench::sweep::render(&rates));
            Ok(ExitCode::SUCCESS)
        }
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
