//! `mpcformer replay`: re-runs one episode of a sweep from its saved seed (same seed, same
//! numbers), optionally in sumo-gui, optionally writing the ego's trace ([`crate::episode::trace`]).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;

use crate::episode::trace::write_trace;
use crate::episode::{EpisodeRunner, OffRampScenario};
use crate::planner::{registry, PlannerOptions};
use crate::sweep::results::{latest_by_key, read_rows, EpisodeRow};
use crate::sweep::JobKey;
use crate::traffic::{Grid, GridCell};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The scenario file the sweep ran.
    pub scenario: PathBuf,
    /// The sweep directory (with episodes.jsonl).
    #[arg(long)]
    pub from: PathBuf,
    #[arg(long)]
    pub case: String,
    #[arg(long)]
    pub planner: String,
    #[arg(long)]
    pub episode: u32,
    /// Show it in sumo-gui (needs a display).
    #[arg(long)]
    pub gui: bool,
    /// Write the ego's trace (CSV: time, state, control, planner status and time, neighbour
    /// slots, social norms, the slots' neighbours' states s, v, y, psi).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// The learned model for `mpcformer` (default models/mpcformer.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The trained policy for `ns` (default models/ns_ppo.onnx).
    #[arg(long)]
    pub ns_policy: Option<PathBuf>,
    /// Warm states as in `mpcformer sweep` (use the sweep's setting).
    #[arg(long)]
    pub warm_states: Option<PathBuf>,
    /// Run the warm-up instead of loading a warm state (as `mpcformer sweep --no-warm-states`).
    #[arg(long, conflicts_with = "warm_states")]
    pub no_warm_states: bool,
    /// Per-step deadline of the MPC planners (ms; 0 = none). Default: the one the sweep ran
    /// with (from its `sweep.json`), else the MPC setting's.
    #[arg(long)]
    pub deadline_ms: Option<f64>,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let scenario = OffRampScenario::load(&args.scenario)?;
    let rows = latest_by_key(read_rows(&args.from.join("episodes.jsonl"))?);
    let key = JobKey { case: args.case.clone(), planner: args.planner.clone(), episode: args.episode };
    let row: &EpisodeRow = rows
        .get(&key)
        .ok_or_else(|| anyhow::anyhow!("{} has no episode {} #{} of planner {}", args.from.display(), args.case, args.episode, args.planner))?;
    let scenario = with_grid_cell_of(scenario, row)?;
    let mut opts = PlannerOptions::default();
    if let Some(m) = args.model {
        opts.model_file = m;
    }
    if let Some(p) = args.ns_policy {
        opts.ns_policy_file = p;
    }
    if let Some(d) = args.deadline_ms.or_else(|| swept_deadline_ms(&args.from, row)) {
        opts.mpc.deadline_ms = d;
    }
    let mut planner = registry::build(&args.planner, &scenario.planner_context(), &opts)?;
    let dir = crate::cleanup::tempdir()?;
    let mut runner = EpisodeRunner::new(&scenario, dir.path());
    runner.gui = args.gui;
    runner.warm_states = super::sweep::warm_states_of(args.no_warm_states, args.warm_states, &args.from);
    runner.record_trace = args.trace.is_some();
    let r = runner.run(&args.case, row.seed, planner.as_mut())?;
    runner.close();
    let outcome = r.metrics.outcome.name();
    println!(
        "replay {} {} #{} (seed {}): {outcome} after {:.1} s; the sweep recorded {}",
        args.case,
        args.planner,
        args.episode,
        row.seed,
        r.metrics.duration_s,
        row.metrics.as_ref().map_or("an error", |m| m.outcome.name())
    );
    if let Some(c) = &r.collision {
        println!(
            "collision with {} (detected by {}) at t = {:.1} s: {}, relative speed {:.2} m/s (ego {:.1}, partner {:.1}), ds {:.1} m, dy {:.2} m, partner lane changes in the last 3 s: {}, planner in the last 2 s: {}",
            c.partner_id,
            c.detected_by,
            c.time_s,
            c.kind.name(),
            c.relative_speed_mps,
            c.ego_speed_mps,
            c.partner_speed_mps,
            c.ds_m,
            c.dy_m,
            c.partner_lane_changes_3s,
            c.planner_status_2s.join(" ")
        );
    }
    if let Some(path) = args.trace {
        write_trace(&path, &r.trace).with_context(|| format!("writing the trace {}", path.display()))?;
        println!("trace: {} ({} steps)", path.display(), r.trace.len());
    }
    let same = row.metrics.as_ref().is_some_and(|m| m.outcome == r.metrics.outcome && (m.duration_s - r.metrics.duration_s).abs() < 1e-9);
    Ok(if same { ExitCode::SUCCESS } else { ExitCode::from(3) })
}

/// The scenario with the case of `row` when that case was generated from a grid: the cell is
/// rebuilt from the row's `vc` and `aggressive_share` (its name is made of them, and must be
/// the row's case), so a grid cell replays without its sweep's grid flags. Rows of named cases
/// leave the scenario as it is.
fn with_grid_cell_of(scenario: OffRampScenario, row: &EpisodeRow) -> anyhow::Result<OffRampScenario> {
    let Some(aggressive_share) = row.aggressive_share else { return Ok(scenario) };
    let cell = GridCell { vc: row.vc, aggressive_share };
    anyhow::ensure!(
        cell.name() == row.case,
        "the row of case {} says v/c {} and aggressive share {aggressive_share}, which is grid cell {}: not the case it names",
        row.case,
        row.vc,
        cell.name()
    );
    let grid = Grid { vc: vec![cell.vc], aggressive_share: vec![aggressive_share] };
    Ok(scenario.with_grid(&grid)?)
}

/// The MPC deadline (ms) the sweep in `dir` ran `row` with, read from the planner part of the
/// row's configuration in `sweep.json` (`None` when it is not recorded there).
fn swept_deadline_ms(dir: &std::path::Path, row: &EpisodeRow) -> Option<f64> {
    let record = crate::sweep::DirectoryRecord::load(dir).ok()?;
    let planner = record.configs.get(row.config.as_ref()?)?.parts.get("planner")?;
    deadline_of_planner_part(planner)
}

/// The MPC's `deadline_ms` out of a planner part: `{"name": ..., "config": {"mpc": {...}}}`
/// (the planner's own configuration, [`crate::planner::Planner::config`]); `None` for a planner
/// without an MPC. Directories written before that format (the part was
/// `"<name> MpcSettings { ..., deadline_ms: X, ... } desired speed ..."`, Rust's Debug text) are
/// read by the old rule.
fn deadline_of_planner_part(part: &str) -> Option<f64> {
    match serde_json::from_str::<serde_json::Value>(part) {
        Ok(v) => v.pointer("/config/mpc/deadline_ms")?.as_f64(),
        Err(_) => {
            let rest = &part[part.find("deadline_ms: ")? + "deadline_ms: ".len()..];
            rest[..rest.find([',', ' ', '}'])?].parse().ok()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 29: a grid cell's row brings its case back; a named case's row changes nothing.
    #[test]
    fn a_grid_cells_row_rebuilds_its_case() {
        let scenario = crate::episode::OffRampScenario::load(&crate::episode::offramp_scenario_file()).unwrap();
        let ctx = crate::sweep::RowContext {
            case: "vc0.50_agg0.25".into(),
            vc: 0.5,
            aggressive_share: Some(0.25),
            ..crate::sweep::RowContext::test("x", "pas")
        };
        let row = EpisodeRow::error(&ctx, "x");
        let s = with_grid_cell_of(scenario.clone(), &row).unwrap();
        let case = s.world.case("vc0.50_agg0.25").unwrap();
        assert_eq!((case.vc, case.mix["aggressive"], case.mix["normal"]), (0.5, 0.25, 0.75));
        let named = EpisodeRow::error(&crate::sweep::RowContext::test("case1", "pas"), "x");
        assert_eq!(with_grid_cell_of(scenario.clone(), &named).unwrap().world.spec.cases.len(), scenario.world.spec.cases.len());
        let renamed = EpisodeRow { case: "vc0.50_agg0.50".into(), ..row };
        let e = with_grid_cell_of(scenario, &renamed).unwrap_err().to_string();
        assert!(e.contains("which is grid cell vc0.50_agg0.25: not the case it names"), "{e}");
    }

    #[test]
    fn the_deadline_is_read_from_the_sweeps_planner_part() {
        let ctx = crate::episode::OffRampScenario::load(&crate::episode::offramp_scenario_file()).unwrap().planner_context();
        let part = |name: &str, deadline_ms: f64| {
            let opts = PlannerOptions { mpc: crate::mpc::MpcSettings { deadline_ms, ..Default::default() }, ..Default::default() };
            let config = registry::build(name, &ctx, &opts).unwrap().config();
            serde_json::json!({ "name": name, "config": config }).to_string()
        };
        assert_eq!(deadline_of_planner_part(&part("mpcformer-physics", 0.0)), Some(0.0));
        assert_eq!(deadline_of_planner_part(&part("mpcformer-physics", 35.0)), Some(35.0));
        assert_eq!(deadline_of_planner_part(&part("pas", 35.0)), None);
        // The format of directories written before the planners' own configurations.
        let part = format!("mpcformer {:?} desired speed Some(15.0)", crate::mpc::MpcSettings { deadline_ms: 0.0, ..Default::default() });
        assert_eq!(deadline_of_planner_part(&part), Some(0.0));
        let part = format!("mpcformer {:?} desired speed None", crate::mpc::MpcSettings::default());
        assert_eq!(deadline_of_planner_part(&part), Some(50.0));
        assert_eq!(deadline_of_planner_part("pas"), None);
    }
}
