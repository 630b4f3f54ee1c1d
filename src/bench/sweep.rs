//! `mpcformer bench sweep`: the same episodes with 1 and with W workers, each once with the
//! warm-up run in every episode ("cold"), once filling an empty warm-state cache ("warm, empty
//! cache") and once from that full cache ("warm"); episodes per minute, the scaling efficiency
//! (rate_W / (W rate_1)) and what warm states buy (warm rate / cold rate at W workers). Then,
//! per planner, the sweep from the full cache at W workers against SUMO alone on the same
//! episodes: each episode's warm state loaded by a plain `sumo` (no TraCI, no ego, no planner)
//! and simulated for the episode's duration, W processes at a time; `sumo_alone_ratio` is the
//! sweep's episodes per minute over SUMO alone's (1: the sweep costs what SUMO's own simulation
//! of the same traffic does).

use std::time::Instant;

use rayon::prelude::*;

use crate::episode::{EpisodeRunner, OffRampScenario, WarmStates};
use crate::planner::PlannerOptions;
use crate::sweep::{run_offramp_sweep, Shard, SweepRequest};

/// How episodes got their warmed-up traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WarmMode {
    /// The warm-up is simulated in every episode.
    Cold,
    /// Warm states, starting from an empty cache (each (case, seed) warmed up and saved once).
    EmptyCache,
    /// Warm states, every (case, seed) already in the cache.
    Warm,
}

impl WarmMode {
    pub fn name(self) -> &'static str {
        match self {
            WarmMode::Cold => "cold (warm-up per episode)",
            WarmMode::EmptyCache => "warm states, empty cache",
            WarmMode::Warm => "warm states, full cache",
        }
    }
}

/// One measured (worker count, warm mode).
#[derive(Debug, Clone)]
pub struct SweepRate {
    pub workers: usize,
    pub mode: WarmMode,
    pub episodes: usize,
    /// s.
    pub wall_s: f64,
    pub episodes_per_min: f64,
}

/// One planner's sweep (W workers, full warm-state cache) and SUMO alone on its episodes.
#[derive(Debug, Clone)]
pub struct AloneRate {
    pub planner: String,
    pub workers: usize,
    pub episodes: usize,
    /// Simulated time of those episodes after their warm-up (s).
    pub sim_s: f64,
    pub sweep_per_min: f64,
    pub alone_per_min: f64,
    /// Wall time of SUMO alone (s) on those episodes, and of the same commands with nothing
    /// simulated (network, routes and state read; s): what a reused process could save at most.
    pub alone_s: f64,
    pub alone_load_s: f64,
}

impl AloneRate {
    /// The sweep's episodes per minute over SUMO alone's.
    pub fn ratio(&self) -> f64 {
        self.sweep_per_min / self.alone_per_min
    }
}

/// What [`run`] measured.
#[derive(Debug, Clone)]
pub struct SweepBench {
    pub rates: Vec<SweepRate>,
    pub alone: Vec<AloneRate>,
}

fn request(planners: &[String], cases: &[String], episodes: u32, workers: usize, warm_states: Option<WarmStates>) -> SweepRequest {
    SweepRequest {
        planners: planners.to_vec(),
        episodes: Some(episodes),
        cases: Some(cases.to_vec()),
        workers,
        shard: Shard::ALL,
        show_progress: false,
        planner_options: PlannerOptions::default(),
        settings: crate::sweep::RunSettings::default(),
        restart: false,
        warm_states,
    }
}

/// Wall time (s) of SUMO alone simulating `episodes` ((case, seed, simulated s after the
/// warm-up)) from their warm states in `cache`, `workers` processes at a time. The command lines
/// (route files, state lookups) are built before the clock starts.
pub fn sumo_alone(scenario: &OffRampScenario, cache: &WarmStates, episodes: &[(String, u64, f64)], workers: usize) -> anyhow::Result<f64> {
    let bin = crate::tools::sumo_binary()?;
    let mut folders = Vec::new();
    let mut commands = Vec::new();
    for (case, seed, sim_s) in episodes {
        let dir = crate::cleanup::tempdir()?;
        let mut runner = EpisodeRunner::new(scenario, dir.path());
        runner.warm_states = Some(cache.clone());
        commands.push(runner.sumo_alone_args(case, *seed, *sim_s)?);
        runner.close();
        folders.push(dir);
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(workers).build()?;
    let t0 = Instant::now();
    pool.install(|| {
        commands.par_iter().try_for_each(|args| -> anyhow::Result<()> {
            let st = crate::tools::sumo_command(&bin)?.args(args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).status()?;
            anyhow::ensure!(st.success(), "sumo alone exited with {st}: {}", args.join(" "));
            Ok(())
        })
    })?;
    Ok(t0.elapsed().as_secs_f64())
}

/// Runs `episodes` per case of `cases` with `planners` at 1 and `workers` workers, in the three
/// warm modes; then each planner alone at `workers` workers from the full cache, and SUMO alone
/// on the episodes it ran.
pub fn run(scenario: &OffRampScenario, planners: &[String], cases: &[String], episodes: u32, workers: usize) -> anyhow::Result<SweepBench> {
    let mut out = Vec::new();
    let mut alone = Vec::new();
    let mut counts = vec![1];
    if workers > 1 {
        counts.push(workers);
    }
    for w in counts {
        let cache = crate::cleanup::tempdir()?;
        for mode in [WarmMode::Cold, WarmMode::EmptyCache, WarmMode::Warm] {
            let dir = crate::cleanup::tempdir()?;
            let req = request(planners, cases, episodes, w, (mode != WarmMode::Cold).then(|| WarmStates::new(cache.path())));
            let t0 = Instant::now();
            let s = run_offramp_sweep(scenario, &req, dir.path())?;
            let wall_s = t0.elapsed().as_secs_f64();
            anyhow::ensure!(s.errors == 0, "{} episodes failed to run", s.errors);
            out.push(SweepRate { workers: w, mode, episodes: s.ok, wall_s, episodes_per_min: s.ok as f64 / wall_s * 60.0 });
        }
        if w != workers {
            continue;
        }
        let states = WarmStates::new(cache.path());
        for planner in planners {
            let dir = crate::cleanup::tempdir()?;
            let req = request(std::slice::from_ref(planner), cases, episodes, w, Some(states.clone()));
            let t0 = Instant::now();
            let s = run_offramp_sweep(scenario, &req, dir.path())?;
            let wall_s = t0.elapsed().as_secs_f64();
            anyhow::ensure!(s.errors == 0, "{} episodes of {planner} failed to run", s.errors);
            let rows = crate::sweep::read_rows(&dir.path().join("episodes.jsonl"))?;
            let jobs: Vec<(String, u64, f64)> =
                rows.iter().filter_map(|r| r.metrics.as_ref().map(|m| (r.case.clone(), r.seed, m.duration_s))).collect();
            anyhow::ensure!(jobs.len() == s.ok, "{planner}: {} rows with measures for {} episodes", jobs.len(), s.ok);
            let alone_s = sumo_alone(scenario, &states, &jobs, w)?;
            let loads: Vec<(String, u64, f64)> = jobs.iter().map(|(c, seed, _)| (c.clone(), *seed, 0.0)).collect();
            let alone_load_s = sumo_alone(scenario, &states, &loads, w)?;
            alone.push(AloneRate {
                planner: planner.clone(),
                workers: w,
                episodes: s.ok,
                sim_s: jobs.iter().map(|j| j.2).sum(),
                sweep_per_min: s.ok as f64 / wall_s * 60.0,
                alone_per_min: s.ok as f64 / alone_s * 60.0,
                alone_s,
                alone_load_s,
            });
        }
    }
    Ok(SweepBench { rates: out, alone })
}

/// The table and, last, `scaling_efficiency=<x> warm_over_cold=<y> workers=<w>` (x: warm rate
/// with W workers / (W x warm rate with 1); y: warm / cold rate at W workers).
pub(crate) fn render(bench: &SweepBench) -> String {
    let rates = &bench.rates;
    let mut s = String::from("| workers | traffic | episodes | wall (s) | episodes/min |\n|---|---|---|---|---|\n");
    for r in rates {
        s.push_str(&format!("| {} | {} | {} | {:.1} | {:.2} |\n", r.workers, r.mode.name(), r.episodes, r.wall_s, r.episodes_per_min));
    }
    let rate = |w: usize, m: WarmMode| rates.iter().find(|r| r.workers == w && r.mode == m).map(|r| r.episodes_per_min);
    let w = rates.iter().map(|r| r.workers).max().unwrap_or(1);
    let mut last = Vec::new();
    if let (Some(one), Some(many)) = (rate(1, WarmMode::Warm), rate(w, WarmMode::Warm)) {
        if w > 1 {
            last.push(format!("scaling_efficiency={:.3}", many / (w as f64 * one)));
        }
    }
    if let (Some(cold), Some(warm)) = (rate(w, WarmMode::Cold), rate(w, WarmMode::Warm)) {
        last.push(format!("warm_over_cold={:.3}", warm / cold));
    }
    last.push(format!("workers={w}"));
    s.push_str(&last.join(" "));
    s.push('\n');
    if !bench.alone.is_empty() {
        s.push_str("\n| planner | workers | episodes | simulated (s) | sweep episodes/min | SUMO alone episodes/min | ratio | SUMO alone wall (s) | of it loading (s) |\n|---|---|---|---|---|---|---|---|---|\n");
        for a in &bench.alone {
            s.push_str(&format!(
                "| {} | {} | {} | {:.0} | {:.2} | {:.2} | {:.3} | {:.1} | {:.1} |\n",
                a.planner,
                a.workers,
                a.episodes,
                a.sim_s,
                a.sweep_per_min,
                a.alone_per_min,
                a.ratio(),
                a.alone_s,
                a.alone_load_s
            ));
        }
        for a in &bench.alone {
            s.push_str(&format!("sumo_alone_ratio={:.3} planner={} workers={}\n", a.ratio(), a.planner, a.workers));
        }
    }
    s
}
