//! `bench mpc-gap`: the fast candidate solver's cost against the exact branch and bound on the
//! same condensed MIQPs.
//!
//! For each sampled scene (seeded [`crate::scene::synthetic::SceneSampler`]) the model is
//! queried once with the zero reference plan and the problem is linearised once; the fast
//! solver (all candidates, one QP each) and the exact solver then solve that same MIQP. The
//! model-query rounds of the closed loop are left out on purpose: they change the problem,
//! and the comparison must be between two solvers of one problem. The exact search is seeded
//! with the fast solution as incumbent, which only speeds up pruning (it still returns the
//! global optimum). Gap = (J_fast - J_exact) / J_exact * 100 %.
//!
//! The paper solved the MIQP with Gurobi (exact, gap 0 by construction); its MPC time at 5 s was
//! 95.0 ms, which the report sets beside both solvers' times.

use std::io::Write;

use rayon::prelude::*;

use crate::dynamics::Control;
use crate::metrics::stats;
use crate::model::SocialModel;
use crate::mpc::fast::{cheapest, Origin};
use crate::mpc::{linearise, solve_exact, ExactStatus, FastSolver, MpcSettings, Targets};

use crate::scene::synthetic::SceneSampler;

/// Configuration of the gap benchmark.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct GapBenchConfig {
    /// Scenes. Default 1000.
    pub scenes: usize,
    /// Sampler seed. Default 2.
    pub seed: u64,
    /// Horizon (steps of 0.2 s). Default 25 (5 s).
    pub horizon_steps: usize,
    /// Exact solver node limit per scene. Default 20000.
    pub node_limit: usize,
}

impl Default for GapBenchConfig {
    fn default() -> Self {
        Self { scenes: 1000, seed: 2, horizon_steps: 25, node_limit: 20_000 }
    }
}

/// One scene's comparison.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct GapRow {
    /// Scene index.
    pub scene: usize,
    /// Fast solver's cost (`None` if no candidate was feasible).
    pub fast_cost: Option<f64>,
    /// Exact solver's cost (`None` if infeasible or no solution within the node limit).
    pub exact_cost: Option<f64>,
    /// Exact search outcome: "optimal", "infeasible", "node_limit".
    pub exact_status: &'static str,
    /// Exact search nodes (QPs).
    pub nodes: usize,
    /// Where the fast solver's answer came from: "unconstrained", "branch_and_bound" (the short
    /// search or the polish), "enumerated", "side_search" (the half-plane search), or "none".
    pub fast_origin: &'static str,
    /// Fast solver time (ms).
    pub fast_ms: f64,
    /// Exact solver time (ms).
    pub exact_ms: f64,
}

impl GapRow {
    /// Relative gap in percent when both are feasible.
    pub(crate) fn gap_pct(&self) -> Option<f64> {
        match (self.fast_cost, self.exact_cost) {
            (Some(f), Some(e)) => Some((f - e) / e.abs().max(1e-9) * 100.0),
            _ => None,
        }
    }
}

/// Summary of the benchmark.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub(crate) struct GapSummary {
    /// Scenes compared.
    pub scenes: usize,
    /// Scenes where both solvers found a solution.
    pub both_feasible: usize,
    /// Largest gap (%) over scenes where both are feasible and the exact search is optimal.
    pub max_gap_pct: f64,
    /// Mean gap (%).
    pub mean_gap_pct: f64,
    /// Scenes with a fast solution and a proven-optimal exact one that differ by > 0.01 %.
    pub scenes_with_gap: usize,
    /// Scenes the exact solver solved but the fast one found infeasible.
    pub infeasible_when_exact_feasible: usize,
    /// Scenes proven infeasible by the exact solver.
    pub exact_infeasible: usize,
    /// Scenes where the exact search hit the node limit.
    pub exact_node_limit: usize,
    /// Mean fast solver time (ms, one core per scene).
    pub mean_fast_ms: f64,
    /// Mean exact solver time (ms).
    pub mean_exact_ms: f64,
}

/// Runs the comparison on `cfg.scenes` sampled scenes (in parallel over scenes).
pub(crate) fn mpc_gap<M: SocialModel>(model: &M, cfg: &GapBenchConfig) -> (Vec<GapRow>, GapSummary) {
    let settings = MpcSettings { horizon_steps: cfg.horizon_steps, parallel: false, bnb_node_limit: cfg.node_limit, ..MpcSettings::default() };
    let mut sampler = SceneSampler::new(cfg.seed);
    let scenes: Vec<_> = (0..cfg.scenes).map(|_| sampler.sample()).collect();
    let rows: Vec<GapRow> = scenes
        .par_iter()
        .enumerate()
        .map_init(FastSolver::default, |fast, (i, scene)| {
            let targets = Targets::for_scene(scene, &settings);
            let u_ref = vec![Control::zeros(); settings.horizon_steps];
            let u_flat = vec![0.0; 2 * settings.horizon_steps];
            let pred = model.predict(scene, std::slice::from_ref(&u_ref)).expect("sampled scenes are valid");
            let prob = linearise(scene, &settings, &pred[0], &u_ref, &targets);
            let t = std::time::Instant::now();
            let results = fast.solve_fixed(scene, &settings, &prob, &u_flat);
            let chosen = cheapest(&results);
            let fast_origin = match chosen.map(|c| c.origin) {
                None => "none",
                Some(Origin::Unconstrained) => "unconstrained",
                Some(Origin::BranchAndBound) => "branch_and_bound",
                Some(Origin::Enumerated) => "enumerated",
                Some(Origin::SideSearch) => "side_search",
            };
            let best = chosen.map(|c| c.solution.clone());
            let fast_ms = t.elapsed().as_secs_f64() * 1e3;
            let t = std::time::Instant::now();
            let exact = solve_exact(&prob, cfg.node_limit, best.clone());
            let exact_ms = t.elapsed().as_secs_f64() * 1e3;
            let exact_status = match exact.status {
                ExactStatus::Optimal => "optimal",
                ExactStatus::Infeasible => "infeasible",
                ExactStatus::NodeLimit => "node_limit",
            };
            GapRow {
                scene: i,
                fast_cost: best.map(|b| b.cost),
                exact_cost: exact.best.map(|b| b.cost),
                exact_status,
                nodes: exact.nodes,
                fast_origin,
                fast_ms,
                exact_ms,
            }
        })
        .collect();
    let summary = summarise(&rows);
    (rows, summary)
}

fn summarise(rows: &[GapRow]) -> GapSummary {
    let gaps: Vec<f64> = rows.iter().filter(|r| r.exact_status == "optimal").filter_map(GapRow::gap_pct).collect();
    // 0 when there is nothing to average.
    let mean_or_0 = |xs: &[f64]| if xs.is_empty() { 0.0 } else { stats::mean(xs) };
    GapSummary {
        scenes: rows.len(),
        both_feasible: rows.iter().filter(|r| r.gap_pct().is_some()).count(),
        max_gap_pct: gaps.iter().copied().fold(0.0, f64::max),
        mean_gap_pct: mean_or_0(&gaps),
        scenes_with_gap: gaps.iter().filter(|g| **g > 0.01).count(),
        infeasible_when_exact_feasible: rows.iter().filter(|r| r.fast_cost.is_none() && r.exact_cost.is_some()).count(),
        exact_infeasible: rows.iter().filter(|r| r.exact_status == "infeasible").count(),
        exact_node_limit: rows.iter().filter(|r| r.exact_status == "node_limit").count(),
        mean_fast_ms: mean_or_0(&rows.iter().map(|r| r.fast_ms).collect::<Vec<_>>()),
        mean_exact_ms: mean_or_0(&rows.iter().map(|r| r.exact_ms).collect::<Vec<_>>()),
    }
}

/// Writes the report; the last line is `max_gap_pct=<x> infeasible_when_exact_feasible=<n>`.
pub(crate) fn write_report(rows: &[GapRow], s: &GapSummary, model_name: &str, horizon_steps: usize, out: &mut impl Write) -> std::io::Result<()> {
    let mut worst: Vec<&GapRow> = rows.iter().filter(|r| r.gap_pct().is_some_and(|g| g > 0.01)).collect();
    worst.sort_by(|a, b| b.gap_pct().unwrap_or(0.0).total_cmp(&a.gap_pct().unwrap_or(0.0)));
    writeln!(out, "# mpc-gap: model {model_name}, horizon {horizon_steps} steps, {} seeded synthetic scenes", s.scenes)?;
    writeln!(out, "# both feasible: {}, exact infeasible: {}, exact node limit: {}", s.both_feasible, s.exact_infeasible, s.exact_node_limit)?;
    writeln!(out, "# gap: mean {:.4} %, max {:.4} %, scenes with gap > 0.01 %: {}", s.mean_gap_pct, s.max_gap_pct, s.scenes_with_gap)?;
    for r in worst.iter().take(5) {
        writeln!(
            out,
            "#   scene {}: fast {:.3} exact {:.3} gap {:.3} % ({} nodes)",
            r.scene,
            r.fast_cost.unwrap_or(f64::NAN),
            r.exact_cost.unwrap_or(f64::NAN),
            r.gap_pct().unwrap_or(f64::NAN),
            r.nodes
        )?;
    }
    let count = |o: &str| rows.iter().filter(|r| r.fast_origin == o).count();
    writeln!(
        out,
        "# fast answers: unconstrained optimum {}, branch and bound {}, enumerated candidate {}, half-plane search {}, none {}",
        count("unconstrained"),
        count("branch_and_bound"),
        count("enumerated"),
        count("side_search"),
        count("none")
    )?;
    let fast_ms = stats::sorted(&rows.iter().map(|r| r.fast_ms).collect::<Vec<_>>());
    if !fast_ms.is_empty() {
        let q = |p: f64| stats::quantile_of_sorted(&fast_ms, p);
        writeln!(out, "# fast time per scene (one core): median {:.2} ms, p90 {:.2} ms, max {:.2} ms", q(0.5), q(0.9), q(1.0))?;
    }
    let missed: Vec<String> = rows.iter().filter(|r| r.fast_cost.is_none() && r.exact_cost.is_some()).map(|r| r.scene.to_string()).collect();
    if !missed.is_empty() {
        writeln!(out, "# fast infeasible where exact feasible: scenes {}", missed.join(", "))?;
    }
    writeln!(
        out,
        "# time per scene (one core): fast {:.2} ms, exact {:.2} ms; paper (Gurobi, 5 s horizon): MPC 95.0 ms -> ratios {:.3} / {:.3}",
        s.mean_fast_ms,
        s.mean_exact_ms,
        s.mean_fast_ms / 95.0,
        s.mean_exact_ms / 95.0
    )?;
    writeln!(out, "max_gap_pct={:.4} infeasible_when_exact_feasible={}", s.max_gap_pct, s.infeasible_when_exact_feasible)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PhysicsModel;

    #[test]
    fn tiny_run_reports_last_line() {
        let cfg = GapBenchConfig { scenes: 6, seed: 9, horizon_steps: 8, node_limit: 2000 };
        let (rows, s) = mpc_gap(&PhysicsModel::default(), &cfg);
        assert_eq!(rows.len(), 6);
        for r in &rows {
            if let (Some(f), Some(e)) = (r.fast_cost, r.exact_cost) {
                assert!(f >= e - 1e-6 * e.abs().max(1.0), "the exact optimum is never worse: {r:?}");
            }
        }
        let mut buf = Vec::new();
        write_report(&rows, &s, "mpcformer-physics", 8, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let last = text.lines().last().unwrap();
        assert!(last.starts_with("max_gap_pct=") && last.contains(" infeasible_when_exact_feasible="), "{last}");
    }
}
