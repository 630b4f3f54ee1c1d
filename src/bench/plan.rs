//! `bench plan`: per-step planning latency of MPCFormer for horizons of 5, 3 and 1 s, beside the
//! paper's Table 11.
//!
//! Scenes come from the seeded [`crate::scene::synthetic::SceneSampler`], or, with
//! `--recorded CASE`, from a SUMO recording of the US-101 world ([`super::recorded`]). Each
//! scene is planned for `steps_per_scene` consecutive
//! steps in a short open-world loop (the ego follows its plan with the nonlinear bicycle of
//! eq. 5, neighbours keep their speed), so the previous-plan warm start and the QP structure
//! cache work as in an episode; one planner per horizon is kept across scenes (reset between
//! scenes). Reported figures are medians over all planned steps: `model_ms` is the time in the
//! social model's queries, `mpc_ms` linearising, condensing and solving, `total_ms` the wall
//! time of `Planner::plan`. Only the first step of a recorded scene is the recorded traffic;
//! later steps advance it as above (histories and maps rebuilt for the straight corridor).

use std::io::Write;

use crate::dynamics::{bicycle, State, N_VEH, S, V};
use crate::metrics::stats;
use crate::model::SocialModel;
use crate::mpc::MpcSettings;
use crate::planner::{MpcFormerPlanner, Planner};
use crate::scene::Scene;

use crate::scene::synthetic::{corridor_scene, SceneSampler};

/// The paper's Table 11 (RTX 3050 laptop GPU + i5-12500H): (horizon s, encoder-decoder ms,
/// MPC ms, total ms).
pub(crate) const PAPER_TABLE_11: [(f64, f64, f64, f64); 3] = [(5.0, 59.6, 95.0, 154.6), (3.0, 57.4, 61.0, 137.4), (1.0, 51.1, 24.9, 76.0)];

/// Configuration of the latency benchmark.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PlanBenchConfig {
    /// Scenes sampled per horizon. Default 200.
    pub scenes: usize,
    /// Consecutive planning steps per scene. Default 5.
    pub steps_per_scene: usize,
    /// Sampler seed. Default 1.
    pub seed: u64,
    /// Horizons (s). Default 5, 3, 1.
    pub horizons_s: Vec<f64>,
    /// Plan on these scenes (e.g. recorded from SUMO) instead of sampled ones; `scenes` is then
    /// ignored. Default none.
    pub given: Option<Vec<Scene>>,
    /// MPC settings apart from the horizon (default: [`MpcSettings::default`]; closed-loop
    /// scenes use the sweep's: the scenario's desired speed, one thread).
    pub settings: MpcSettings,
}

impl Default for PlanBenchConfig {
    fn default() -> Self {
        Self { scenes: 200, steps_per_scene: 5, seed: 1, horizons_s: vec![5.0, 3.0, 1.0], given: None, settings: MpcSettings::default() }
    }
}

/// One result row (medians, ms).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct PlanLatencyRow {
    /// Horizon (s).
    pub horizon_s: f64,
    /// Median social-model time per step (ms).
    pub model_ms: f64,
    /// Median MPC time per step (ms).
    pub mpc_ms: f64,
    /// Median total planning time per step (ms).
    pub total_ms: f64,
    /// 90th percentile of the total planning time per step (ms).
    #[serde(skip)]
    pub p90_total_ms: f64,
    /// Largest total planning time of one step (ms).
    #[serde(skip)]
    pub max_total_ms: f64,
    /// Steps measured.
    #[serde(skip)]
    pub steps: usize,
    /// Steps that used the fallback.
    #[serde(skip)]
    pub fallbacks: usize,
    /// Mean CPU time per step of the same planner run single-threaded (ms, Linux only, else
    /// NaN): independent of other load on the machine (up to cache and SMT contention).
    #[serde(skip)]
    pub cpu_single_thread_ms: f64,
    /// Clarabel solvers built from scratch / updated in place, and active-set solves, during
    /// the timed pass.
    #[serde(skip)]
    pub qp_counts: crate::mpc::qp::QpCounts,
}

use super::closed_loop::thread_cpu_ns;

/// Advances the scene by one planning step: the ego applies `u` (eq. 5), neighbours keep speed.
pub(crate) fn advance(scene: &Scene, u: &crate::dynamics::Control, dt: f64) -> Scene {
    let geom = bicycle::VehicleGeometry::default();
    let mut vehicles = scene.vehicles;
    for (i, v) in vehicles.iter_mut().enumerate() {
        let Some(v) = v else { continue };
        let prev = v.state;
        v.state = if i == 0 {
            let mut x = bicycle::step(&geom, &v.state, u, dt);
            x[V] = x[V].max(0.0);
            x
        } else {
            State::new(v.state[S] + v.state[V] * dt, v.state[V], v.state[2], v.state[3])
        };
        v.state_prev = prev;
    }
    let aux = scene.road.y_right_edge_m < 0.0;
    let mut next = corridor_scene(vehicles, scene.road.route_lane_y_m, aux);
    next.time_s = scene.time_s + dt;
    let _ = N_VEH;
    next
}

/// The scenes of one pass: the given ones, or `cfg.scenes` sampled with `cfg.seed`.
fn scenes_of(cfg: &PlanBenchConfig) -> Vec<Scene> {
    match &cfg.given {
        Some(s) => s.clone(),
        None => {
            let mut sampler = SceneSampler::new(cfg.seed);
            (0..cfg.scenes).map(|_| sampler.sample()).collect()
        }
    }
}

/// Runs the benchmark with models from `make_model` (one per horizon) and returns the rows.
pub(crate) fn plan_latency<M: SocialModel>(make_model: impl Fn(&MpcSettings) -> M, cfg: &PlanBenchConfig) -> Vec<PlanLatencyRow> {
    let mut rows = Vec::new();
    for &h in &cfg.horizons_s {
        let settings = MpcSettings { horizon_steps: MpcSettings::with_horizon_s(h).horizon_steps, ..cfg.settings.clone() };
        // Single-threaded pass for the load-independent CPU figure.
        let mut cpu_mean = f64::NAN;
        {
            let st = MpcSettings { parallel: false, ..settings.clone() };
            let mut planner = MpcFormerPlanner::new(make_model(&st), st.clone()).expect("default settings are valid");
            let scenes = scenes_of(cfg);
            // The kernel's per-thread counter is only updated at scheduling events, so it is read
            // around the whole pass (scene sampling excluded, scene advancing included).
            let t0 = thread_cpu_ns();
            for mut scene in scenes {
                planner.reset();
                for _ in 0..cfg.steps_per_scene {
                    let out = planner.plan(&scene);
                    scene = advance(&scene, &out.control, st.dt());
                }
            }
            if let (Some(a), Some(b)) = (t0, thread_cpu_ns()) {
                cpu_mean = (b - a) as f64 / 1e6 / (cfg.scenes * cfg.steps_per_scene).max(1) as f64;
            }
        }
        let mut planner = MpcFormerPlanner::new(make_model(&settings), settings.clone()).expect("default settings are valid");
        let (mut model, mut mpc, mut total) = (Vec::new(), Vec::new(), Vec::new());
        let mut fallbacks = 0;
        for mut scene in scenes_of(cfg) {
            planner.reset();
            for _ in 0..cfg.steps_per_scene {
                let t = std::time::Instant::now();
                let out = planner.plan(&scene);
                total.push(t.elapsed().as_secs_f64() * 1e3);
                model.push(out.stats.model_ms);
                mpc.push(out.stats.solve_ms);
                fallbacks += usize::from(out.is_fallback());
                scene = advance(&scene, &out.control, settings.dt());
            }
        }
        rows.push(PlanLatencyRow {
            horizon_s: h,
            p90_total_ms: stats::quantile(&total, 0.9),
            max_total_ms: stats::quantile(&total, 1.0),
            steps: total.len(),
            model_ms: stats::median(&model),
            mpc_ms: stats::median(&mpc),
            total_ms: stats::median(&total),
            fallbacks,
            cpu_single_thread_ms: cpu_mean,
            qp_counts: planner.qp_counts(),
        });
    }
    rows
}

/// Writes the rows as CSV (`horizon_s,model_ms,mpc_ms,total_ms`) followed by the comparison with
/// the paper's Table 11 (ratios ours / paper).
pub(crate) fn write_report(rows: &[PlanLatencyRow], model_name: &str, scenes: &str, out: &mut impl Write) -> std::io::Result<()> {
    writeln!(out, "horizon_s,model_ms,mpc_ms,total_ms")?;
    for r in rows {
        writeln!(out, "{},{:.3},{:.3},{:.3}", r.horizon_s, r.model_ms, r.mpc_ms, r.total_ms)?;
    }
    writeln!(out)?;
    writeln!(out, "# model: {model_name}; medians over {scenes}")?;
    writeln!(out, "# paper Table 11: RTX 3050 laptop GPU + i5-12500H; Gurobi MIQP")?;
    writeln!(
        out,
        "# wall-clock medians with rayon over the machine's cores; cpu1 = mean single-thread CPU time per step (independent of other load)"
    )?;
    writeln!(out, "# horizon_s | ours model/mpc/total ms | paper model/mpc/total ms | ratio mpc | ratio total | total p90 / max ms | cpu1 ms | steps | fallbacks | Clarabel builds/updates | active-set QPs")?;
    for r in rows {
        let paper = PAPER_TABLE_11.iter().find(|p| (p.0 - r.horizon_s).abs() < 1e-9);
        match paper {
            Some(p) => writeln!(
                out,
                "# {:>4} | {:.2} / {:.2} / {:.2} | {:.1} / {:.1} / {:.1} | {:.3} | {:.3} | {:.1} / {:.1} | {:.2} | {} | {} | {} / {} | {}",
                r.horizon_s,
                r.model_ms,
                r.mpc_ms,
                r.total_ms,
                p.1,
                p.2,
                p.3,
                r.mpc_ms / p.2,
                r.total_ms / p.3,
                r.p90_total_ms,
                r.max_total_ms,
                r.cpu_single_thread_ms,
                r.steps,
                r.fallbacks,
                r.qp_counts.builds,
                r.qp_counts.updates,
                r.qp_counts.active_set
            )?,
            None => writeln!(
                out,
                "# {:>4} | {:.2} / {:.2} / {:.2} | (no paper figure) | | | {:.1} / {:.1} | {:.2} | {} | {} | {} / {} | {}",
                r.horizon_s,
                r.model_ms,
                r.mpc_ms,
                r.total_ms,
                r.p90_total_ms,
                r.max_total_ms,
                r.cpu_single_thread_ms,
                r.steps,
                r.fallbacks,
                r.qp_counts.builds,
                r.qp_counts.updates,
                r.qp_counts.active_set
            )?,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PhysicsModel;

    #[test]
    fn tiny_run_writes_exact_columns_and_paper_rows() {
        let cfg = PlanBenchConfig { scenes: 2, steps_per_scene: 2, seed: 5, horizons_s: vec![1.0, 2.0], ..PlanBenchConfig::default() };
        let rows = plan_latency(|_| PhysicsModel::default(), &cfg);
        assert_eq!(rows.len(), 2);
        assert!(rows.iter().all(|r| r.steps == 4 && r.total_ms > 0.0 && r.total_ms >= r.mpc_ms));
        let mut buf = Vec::new();
        write_report(&rows, "mpcformer-physics", "sampled scenes", &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("horizon_s,model_ms,mpc_ms,total_ms"));
        assert!(lines.next().unwrap().starts_with("1,"));
        assert!(text.contains("| 76.0 |") || text.contains("51.1 / 24.9 / 76.0"), "{text}");
        assert!(text.contains("(no paper figure)"));
    }
}
