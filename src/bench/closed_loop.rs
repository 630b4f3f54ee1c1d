//! `bench closed-loop`: planning time per step in real SUMO episodes, the figure the closed
//! loop lives by (issue 11). A fixed set of seeded episodes (the sweep's seeds: episode `i` of a
//! case here is episode `i` of `mpcformer sweep`) runs on `workers` threads, one SUMO each,
//! planners built as the sweep builds them (`parallel` off, the scenario's desired speed).
//!
//! Prints `planner,case,steps,mean_ms,p50_ms,p99_ms,max_ms` rows, `#` lines with where the time
//! goes (model and MPC time, CPU time of the planning thread, branch-and-bound nodes, steps that
//! needed the enumeration, deadline cuts, fallbacks), and a last line
//! `closed_loop_mean_ms=<m> closed_loop_p99_ms=<p> over_interval=<n>` for the learned planner
//! (`mpcformer`), over all its steps; `over_interval` counts steps longer than the planning
//! interval. The peer in the same run is the physics-only planner on the same seeds.

use std::io::Write;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use crate::episode::{Decision, EpisodeError, EpisodeRunner, OffRampScenario, WarmStates};
use crate::metrics::stats;
use crate::planner::registry::build;
use crate::planner::{Planner, PlannerError, PlannerOptions, MPCFORMER};
use crate::scene::Scene;
use crate::sweep::job::episode_seed;

/// What to run.
#[derive(Debug, Clone)]
pub struct ClosedLoopConfig {
    pub planners: Vec<String>,
    pub cases: Vec<String>,
    /// Episodes per case and planner.
    pub episodes: u32,
    /// Worker threads (one SUMO each).
    pub workers: usize,
    /// Planner options (MPC settings, model file); the desired speed is the scenario's.
    pub options: PlannerOptions,
    /// Warm states (as the sweep), or `None` to run every warm-up.
    pub warm_states: Option<WarmStates>,
}

/// Where the benchmarks keep their warm states (relative to the working directory; as a
/// sweep's `--out`, `$MPCFORMER_WARM_STATES` overrides it).
pub(crate) const BENCH_OUT: &str = "out/bench";

/// One planning step's measurements.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepSample {
    /// Wall time of `Planner::plan` (ms).
    pub total_ms: f64,
    /// CPU time of the planning thread over the call (ms; NaN off Linux).
    pub cpu_ms: f64,
    pub model_ms: f64,
    pub mpc_ms: f64,
    /// Branch-and-bound nodes of round 0.
    pub nodes: usize,
    /// Candidate plans of round 0.
    pub candidates: usize,
    /// The step went past the first exact search.
    pub enumerated: bool,
    pub deadline_cut: bool,
    /// A fallback step (the minimal-risk plan or braking in lane).
    pub fallback: bool,
    /// The fallback was the minimal-risk plan.
    pub minimal_risk: bool,
}

/// The samples of one (planner, case).
#[derive(Debug, Clone, Default)]
pub struct CaseSamples {
    pub planner: String,
    pub case: String,
    pub episodes: u32,
    pub collisions: u32,
    pub steps: Vec<StepSample>,
}

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopError {
    #[error(transparent)]
    Planner(#[from] PlannerError),
    #[error("{case} {planner} #{episode} (seed {seed}): {source}")]
    Episode { case: String, planner: String, episode: u32, seed: u64, source: EpisodeError },
    #[error("unknown case {0}")]
    UnknownCase(String),
    #[error("temporary directory: {0}")]
    Io(#[from] std::io::Error),
}

/// CPU time consumed by the calling thread (ns), from /proc/thread-self/schedstat (Linux).
pub(crate) fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

/// Runs one episode of `case` with `seed` under `planner`, measuring each planning step; calls
/// `on_scene` with every scene the planner was given. Returns the samples and whether it ended
/// in a collision.
pub(crate) fn measured_episode(
    runner: &mut EpisodeRunner<'_>,
    planner: &mut dyn Planner,
    case: &str,
    seed: u64,
    mut on_scene: impl FnMut(&Scene),
) -> Result<(Vec<StepSample>, bool), EpisodeError> {
    runner.reset(case, seed)?;
    planner.reset();
    let mut samples = Vec::new();
    while let Some(scene) = runner.scene() {
        on_scene(scene);
        let c0 = thread_cpu_ns();
        let t0 = Instant::now();
        let plan = planner.plan(scene);
        let total_ms = t0.elapsed().as_secs_f64() * 1e3;
        let cpu_ms = match (c0, thread_cpu_ns()) {
            (Some(a), Some(b)) => (b.saturating_sub(a)) as f64 / 1e6,
            _ => f64::NAN,
        };
        let st = &plan.stats;
        let search = st.search.unwrap_or_default();
        samples.push(StepSample {
            total_ms,
            cpu_ms,
            model_ms: st.model_ms,
            mpc_ms: st.solve_ms,
            nodes: search.nodes,
            candidates: search.candidates,
            enumerated: search.enumerated,
            deadline_cut: st.deadline_cut,
            fallback: plan.is_fallback(),
            minimal_risk: plan.is_minimal_risk(),
        });
        runner.step(&Decision::from_plan(&plan, total_ms))?;
    }
    let r = runner.finish().expect("an episode without a pending decision has ended");
    Ok((samples, r.collision.is_some()))
}

/// Runs the episodes and returns the samples per (planner, case), in the order of the config.
pub fn run(scenario: &OffRampScenario, cfg: &ClosedLoopConfig) -> Result<Vec<CaseSamples>, ClosedLoopError> {
    let (ctx, opts) = (scenario.planner_context(), &cfg.options);
    for p in &cfg.planners {
        build(p, &ctx, opts)?; // fail before any episode on a bad name or model
    }
    let mut jobs = Vec::new();
    for case in &cfg.cases {
        let ci = scenario.cases.iter().position(|c| c == case).ok_or_else(|| ClosedLoopError::UnknownCase(case.clone()))?;
        for episode in 0..cfg.episodes {
            for p in &cfg.planners {
                jobs.push((p.clone(), case.clone(), episode, episode_seed(scenario.spec.base_seed, ci, episode)));
            }
        }
    }
    let out: Mutex<Vec<CaseSamples>> = Mutex::new(
        cfg.planners
            .iter()
            .flat_map(|p| cfg.cases.iter().map(move |c| CaseSamples { planner: p.clone(), case: c.clone(), ..Default::default() }))
            .collect(),
    );
    let next = AtomicUsize::new(0);
    let failure: Mutex<Option<ClosedLoopError>> = Mutex::new(None);
    let workers = cfg.workers.max(1).min(jobs.len().max(1));
    // The sweep's arrangement: a rayon pool of `workers` threads, one episode worker each.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(workers).build().expect("thread pool");
    pool.scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| {
                let result = (|| -> Result<(), ClosedLoopError> {
                    let dir = crate::cleanup::tempdir()?;
                    let mut runner = EpisodeRunner::new(scenario, dir.path());
                    runner.warm_states = cfg.warm_states.clone();
                    let mut planners: Vec<(String, Box<dyn Planner>)> = Vec::new();
                    for p in &cfg.planners {
                        planners.push((p.clone(), build(p, &ctx, opts)?));
                    }
                    loop {
                        if failure.lock().map(|f| f.is_some()).unwrap_or(true) {
                            return Ok(());
                        }
                        let Some((planner, case, episode, seed)) = jobs.get(next.fetch_add(1, Ordering::SeqCst)).cloned() else {
                            runner.close();
                            return Ok(());
                        };
                        let p = planners.iter_mut().find(|(n, _)| *n == planner).map(|(_, p)| p).expect("built");
                        let (samples, collided) = measured_episode(&mut runner, p.as_mut(), &case, seed, |_| {})
                            .map_err(|source| ClosedLoopError::Episode { case: case.clone(), planner: planner.clone(), episode, seed, source })?;
                        let mut all = out.lock().expect("no panics while holding the lock");
                        let row = all.iter_mut().find(|r| r.planner == planner && r.case == case).expect("row per planner and case");
                        row.episodes += 1;
                        row.collisions += u32::from(collided);
                        row.steps.extend(samples);
                    }
                })();
                if let Err(e) = result {
                    if let Ok(mut f) = failure.lock() {
                        f.get_or_insert(e);
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    Ok(out.into_inner().expect("no panics while holding the lock"))
}

/// The scenes `mpcformer-physics` met in episodes 0 and 1 of `case` (the sweep's seeds, warm
/// states in [`BENCH_OUT`]), evenly thinned to at most `max`: closed-loop situations for
/// `bench plan --closed-loop`.
pub(crate) fn episode_scenes(scenario: &OffRampScenario, case: &str, max: usize) -> Result<Vec<Scene>, ClosedLoopError> {
    let ci = scenario.cases.iter().position(|c| c == case).ok_or_else(|| ClosedLoopError::UnknownCase(case.to_string()))?;
    let mut planner = build(crate::planner::MPCFORMER_PHYSICS, &scenario.planner_context(), &PlannerOptions::default())?;
    let dir = crate::cleanup::tempdir()?;
    let mut runner = EpisodeRunner::new(scenario, dir.path());
    runner.warm_states = Some(WarmStates::new(&WarmStates::default_dir(std::path::Path::new(BENCH_OUT))));
    let mut scenes = Vec::new();
    for episode in 0..2 {
        let seed = episode_seed(scenario.spec.base_seed, ci, episode);
        measured_episode(&mut runner, planner.as_mut(), case, seed, |s| scenes.push(s.clone())).map_err(|source| ClosedLoopError::Episode {
            case: case.to_string(),
            planner: crate::planner::MPCFORMER_PHYSICS.to_string(),
            episode,
            seed,
            source,
        })?;
    }
    runner.close();
    let n = scenes.len();
    if n <= max || max == 0 {
        return Ok(scenes);
    }
    Ok((0..max).map(|i| scenes[i * n / max].clone()).collect())
}

/// The mean of `v` ([`stats::mean`]).
fn mean(v: impl Iterator<Item = f64>) -> f64 {
    stats::mean(&v.collect::<Vec<_>>())
}

/// Writes the rows, the breakdown and the last line (see the module docs); `interval_ms` is
/// the planning interval.
pub(crate) fn write_report(rows: &[CaseSamples], interval_ms: f64, workers: usize, out: &mut impl Write) -> std::io::Result<()> {
    writeln!(out, "planner,case,steps,mean_ms,p50_ms,p99_ms,max_ms")?;
    for r in rows {
        let t: Vec<f64> = r.steps.iter().map(|s| s.total_ms).collect();
        writeln!(
            out,
            "{},{},{},{:.3},{:.3},{:.3},{:.3}",
            r.planner,
            r.case,
            t.len(),
            mean(t.iter().copied()),
            stats::quantile(&t, 0.5),
            stats::quantile(&t, 0.99),
            stats::quantile(&t, 1.0)
        )?;
    }
    writeln!(out, "# {workers} workers; wall time of Planner::plan per planning step; cpu = CPU time of the planning thread (load-independent)")?;
    writeln!(out, "# planner | case | episodes | collisions | model / mpc / cpu ms (mean) | B&B nodes mean / p99 | candidates mean | enumerated % | deadline cuts | fallbacks % (of which minimal-risk plans %)")?;
    for r in rows {
        let s = &r.steps;
        let n = s.len().max(1) as f64;
        let nodes: Vec<f64> = s.iter().map(|x| x.nodes as f64).collect();
        writeln!(
            out,
            "# {} | {} | {} | {} | {:.2} / {:.2} / {:.2} | {:.1} / {:.0} | {:.1} | {:.1} | {} | {:.2} ({:.2})",
            r.planner,
            r.case,
            r.episodes,
            r.collisions,
            mean(s.iter().map(|x| x.model_ms)),
            mean(s.iter().map(|x| x.mpc_ms)),
            mean(s.iter().map(|x| x.cpu_ms)),
            mean(nodes.iter().copied()),
            stats::quantile(&nodes, 0.99),
            mean(s.iter().map(|x| x.candidates as f64)),
            100.0 * s.iter().filter(|x| x.enumerated).count() as f64 / n,
            s.iter().filter(|x| x.deadline_cut).count(),
            100.0 * s.iter().filter(|x| x.fallback).count() as f64 / n,
            100.0 * s.iter().filter(|x| x.minimal_risk).count() as f64 / n
        )?;
    }
    let learned: Vec<&StepSample> = rows.iter().filter(|r| r.planner == MPCFORMER).flat_map(|r| &r.steps).collect();
    let t: Vec<f64> = learned.iter().map(|s| s.total_ms).collect();
    let physics: Vec<f64> = rows.iter().filter(|r| r.planner != MPCFORMER).flat_map(|r| &r.steps).map(|s| s.total_ms).collect();
    if !t.is_empty() && !physics.is_empty() {
        writeln!(
            out,
            "# ratio mean mpcformer / mpcformer-physics on the same seeds: {:.2}",
            mean(t.iter().copied()) / mean(physics.iter().copied())
        )?;
    }
    let fallback_pct = 100.0 * learned.iter().filter(|s| s.fallback).count() as f64 / learned.len().max(1) as f64;
    let minimal_risk_pct = 100.0 * learned.iter().filter(|s| s.minimal_risk).count() as f64 / learned.len().max(1) as f64;
    writeln!(out, "# mpcformer fallback share: {fallback_pct:.2} % of {} steps ({minimal_risk_pct:.2} % minimal-risk plans)", learned.len())?;
    writeln!(
        out,
        "closed_loop_mean_ms={:.3} closed_loop_p99_ms={:.3} over_interval={}",
        mean(t.iter().copied()),
        stats::quantile(&t, 0.99),
        t.iter().filter(|x| **x > interval_ms).count()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_line_is_the_learned_planners_and_counts_steps_over_the_interval() {
        let step = |ms: f64| StepSample { total_ms: ms, ..StepSample::default() };
        let rows = vec![
            CaseSamples { planner: MPCFORMER.into(), case: "case2".into(), episodes: 1, collisions: 0, steps: vec![step(10.0), step(250.0)] },
            CaseSamples { planner: "mpcformer-physics".into(), case: "case2".into(), episodes: 1, collisions: 0, steps: vec![step(999.0)] },
        ];
        let mut buf = Vec::new();
        write_report(&rows, 200.0, 2, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "planner,case,steps,mean_ms,p50_ms,p99_ms,max_ms");
        assert_eq!(lines[1], "mpcformer,case2,2,130.000,250.000,250.000,250.000");
        assert_eq!(*lines.last().unwrap(), "closed_loop_mean_ms=130.000 closed_loop_p99_ms=250.000 over_interval=1");
    }
}
