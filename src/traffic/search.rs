//! `calibrate --search`: Nelder-Mead (argmin) over the parameter vector of the world's
//! `[search]` section. Each evaluation runs K seeds in parallel; every evaluation is appended
//! to a JSON-lines log so a stopped search resumes by replaying it (Nelder-Mead is
//! deterministic, so the replayed steps hit the log).
//!
//! Objective ([`objective`]): the mean over these terms of the squared error in units of its goal
//! (issue 24), so 1 means "on average at the goal":
//! - every `ngsim_field` row of `calibration.csv`: error_pct / 5 % (Table 7's rows are reported,
//!   not tuned to);
//! - `coarse_cell_rmse_kmh` (the seed-mean field at 100 m x 60 s) / 10 km/h;
//! - `congested_share`: relative error / 25 %;
//! - `wave_correlation`: its shortfall below 0.3, (0.3 - c) / 0.3 (0 at or above 0.3, 1 with no
//!   correlation at all);
//! - `wave_speed_kmh`: relative error / 25 %, capped at missing by 100 % (4), and 4 without
//!   coherent waves (correlation below 0.3: the speed is then the best lag of noise);
//! - each `speed_sixth_k_kmh`: |error| / 5 km/h;
//! - `net_gap_congested_median_s`: |error| / 0.2 s;
//!
//! a term that cannot be estimated (NaN) counts 4; plus 10 per teleport and per vehicle still
//! waiting to be inserted at the end (a world that jams is never "calibrated").
//!
//! The log's lines carry [`LOG_VERSION`]: a log written under another objective is refused
//! (its objectives would be replayed as if they were this one's).

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use argmin::core::{CostFunction, Error as ArgminError, Executor, State};
use argmin::solver::neldermead::NelderMead;
use serde::{Deserialize, Serialize};

use super::calibration::{
    compare, field_rows, waves_coherent, FieldRow, NgsimMacro, Row, TargetSource, Targets, COARSE_RMSE_GOAL_KMH, NET_GAP_GOAL_S, RELATIVE_GOAL,
    ROW_GOAL_PCT, SIXTH_GOAL_KMH, SIXTH_KEYS, WAVE_CORRELATION_GOAL,
};
use super::scenario::{CalibratedSpec, OdFlows, SearchParam, World, WorldError};
use super::sim::{run_seeds, RunRequest};
use crate::metrics::stats;

/// A search could not run.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error("{file}: field `search`: {message}")]
    Spec { file: PathBuf, message: String },
    #[error("cannot use the evaluation log {file}: {message}")]
    Log { file: PathBuf, message: String },
    #[error("optimiser: {0}")]
    Optimiser(String),
    #[error(transparent)]
    World(#[from] WorldError),
}

/// Search settings (from the CLI).
#[derive(Debug, Clone)]
pub struct SearchSettings {
    pub seeds: Vec<u64>,
    pub duration_s: f64,
    /// Maximum Nelder-Mead iterations.
    pub max_iters: u64,
    pub out_dir: PathBuf,
    /// The command line, recorded in the calibrated file's provenance.
    pub command: String,
}

/// The version of the evaluation log: the objective it was written under (1: issue 24's, against
/// NGSIM's field). Logs without it were written under the Table-7 objective.
pub const LOG_VERSION: u32 = 1;

/// One logged evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    /// [`LOG_VERSION`] when written (0 when absent: an older log).
    #[serde(default)]
    pub version: u32,
    pub theta: Vec<f64>,
    pub objective: f64,
    /// key -> simulated mean; a measure that could not be estimated (e.g. no coherent waves for
    /// the wave speed) is left out (JSON has no NaN, and the log must read back).
    pub means: HashMap<String, f64>,
    pub error_pct: HashMap<String, f64>,
}

/// The result of a search.
#[derive(Debug, Clone)]
pub struct SearchOutcome {
    pub best_theta: Vec<f64>,
    pub best_objective: f64,
    pub evaluations: usize,
    pub replayed: usize,
    pub written: PathBuf,
}

fn key(theta: &[f64]) -> String {
    theta.iter().map(|v| format!("{v:.9}")).collect::<Vec<_>>().join(",")
}

/// Reads the current value of a searched parameter from a world.
pub(crate) fn current_value(world: &World, p: &SearchParam) -> Result<f64, SearchError> {
    let bad = |m: String| SearchError::Spec { file: world.file.clone(), message: m };
    let parts: Vec<&str> = p.path.split('.').collect();
    match parts.as_slice() {
        ["style", style, param] => world
            .spec
            .styles
            .get(*style)
            .and_then(|s| s.params.get(*param))
            .map(|d| d.mean)
            .ok_or_else(|| bad(format!("`{}`: no such style parameter", p.path))),
        ["od", "on_off_share"] => {
            let od = world.spec.demand.od_vph;
            Ok(od.on_off / (od.on_off + od.on_main))
        }
        ["boundary", "speed_scale"] => {
            world.spec.boundary.as_ref().map(|b| b.speed_scale).ok_or_else(|| bad(format!("`{}`: the world has no [boundary]", p.path)))
        }
        _ => Err(bad(format!("`{}`: expected style.<style>.<param>, boundary.speed_scale or od.on_off_share", p.path))),
    }
}

/// A world with `theta` applied, and the overrides that express it.
pub fn apply(world: &World, params: &[SearchParam], theta: &[f64]) -> (World, CalibratedSpec) {
    let mut w = world.clone();
    let mut cal = CalibratedSpec::default();
    for (p, &v) in params.iter().zip(theta) {
        let v = v.clamp(p.min, p.max);
        let parts: Vec<&str> = p.path.split('.').collect();
        match parts.as_slice() {
            ["style", style, param] => {
                if let Some(d) = w.spec.styles.get_mut(*style).and_then(|s| s.params.get_mut(*param)) {
                    d.mean = v.clamp(d.min, d.max);
                    cal.style_means.entry(style.to_string()).or_default().insert(param.to_string(), d.mean);
                }
            }
            ["od", "on_off_share"] => {
                let od = w.spec.demand.od_vph;
                let on = od.on_main + od.on_off;
                let off = od.main_off + od.on_off;
                let main = od.main_main + od.main_off;
                let on_off = (v * on).min(off);
                let flows = OdFlows { main_main: main - (off - on_off), main_off: off - on_off, on_main: on - on_off, on_off };
                w.spec.demand.od_vph = flows;
                cal.od_vph = Some(flows);
            }
            ["boundary", "speed_scale"] => {
                if let Some(b) = w.spec.boundary.as_mut() {
                    b.speed_scale = v;
                    cal.boundary_speed_scale = Some(v);
                }
            }
            _ => {}
        }
    }
    (w, cal)
}

struct Problem<'a> {
    world: &'a World,
    targets: &'a Targets,
    params: &'a [SearchParam],
    settings: &'a SearchSettings,
    /// NGSIM's macro fields.
    ngsim: &'a NgsimMacro,
    cache: Mutex<HashMap<String, f64>>,
    log: Mutex<std::fs::File>,
    log_file: PathBuf,
    progress: &'a (dyn Fn(&Evaluation, bool) + Sync),
    count: Mutex<(usize, usize)>,
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, theta: &Vec<f64>) -> Result<f64, ArgminError> {
        let k = key(theta);
        if let Some(&obj) = self.cache.lock().unwrap().get(&k) {
            self.count.lock().unwrap().1 += 1;
            return Ok(obj);
        }
        // Outside the box: a penalty growing with the distance, no simulation.
        let outside: f64 = self.params.iter().zip(theta).map(|(p, &v)| ((p.min - v).max(0.0) + (v - p.max).max(0.0)) / p.step).sum();
        let (world, _) = apply(self.world, self.params, theta);
        let case = world.case(&world.spec.calibration_case).map_err(|e| ArgminError::msg(e.to_string()))?.clone();
        let template = RunRequest { flows: world.case_flows(&case), case, seed: 0, duration_s: self.settings.duration_s, speed_field: true };
        let runs_dir = self.settings.out_dir.join("runs");
        let runs = run_seeds(&world, &template, &self.settings.seeds, &runs_dir, false, &|| {}).map_err(|e| ArgminError::msg(e.to_string()))?;
        let rows = compare(self.targets, &runs);
        let frows = field_rows(self.ngsim, &runs, self.targets);
        let health: f64 = runs.iter().map(|r| r.stats.teleports + r.stats.waiting).sum();
        let objective = objective(&rows, &frows) + 10.0 * health + 1e4 * outside;
        let mut means: HashMap<String, f64> =
            rows.iter().filter(|r| r.source == TargetSource::NgsimField).map(|r| (r.key.clone(), r.sim_mean)).collect();
        means.extend(frows.iter().map(|r| (r.key.to_string(), r.sim_mean)));
        means.retain(|_, v| v.is_finite());
        let error_pct = rows.iter().filter(|r| r.source == TargetSource::NgsimField).map(|r| (r.key.clone(), r.error_pct)).collect();
        let eval = Evaluation { version: LOG_VERSION, theta: theta.clone(), objective, means, error_pct };
        {
            let mut log = self.log.lock().unwrap();
            let line = serde_json::to_string(&eval).map_err(|e| ArgminError::msg(e.to_string()))?;
            writeln!(log, "{line}")
                .and_then(|_| log.flush())
                .map_err(|e| ArgminError::msg(format!("cannot append to {}: {e}", self.log_file.display())))?;
        }
        self.cache.lock().unwrap().insert(k, objective);
        self.count.lock().unwrap().0 += 1;
        (self.progress)(&eval, false);
        Ok(objective)
    }
}

/// The term of a goal missed by 100 % of a 25 % goal, and of a measure that cannot be estimated
/// (a field without coherent waves has no wave speed).
const NO_WAVES_TERM: f64 = 4.0;

/// The search objective (see the module doc): mean squared error in units of each goal.
pub(crate) fn objective(rows: &[Row], field: &[FieldRow]) -> f64 {
    let mut terms: Vec<f64> = rows.iter().filter(|r| r.source == TargetSource::NgsimField).map(|r| r.error_pct / ROW_GOAL_PCT).collect();
    let coherent = waves_coherent(field);
    for r in field {
        let relative = ((r.sim_mean - r.ngsim) / r.ngsim).abs() / RELATIVE_GOAL;
        let t = match r.key {
            "coarse_cell_rmse_kmh" => r.sim_mean / COARSE_RMSE_GOAL_KMH,
            "congested_share" => relative,
            // (f64::max would turn a NaN correlation into "at the goal".)
            "wave_correlation" if r.sim_mean.is_nan() => f64::NAN,
            "wave_correlation" => ((WAVE_CORRELATION_GOAL - r.sim_mean) / WAVE_CORRELATION_GOAL).max(0.0),
            // Without coherent waves the estimated speed is noise (hundreds of km/h at a
            // correlation of 0.1): it counts as no waves, and a wave speed is never worse than none.
            "wave_speed_kmh" if coherent => relative.min(NO_WAVES_TERM),
            "wave_speed_kmh" => NO_WAVES_TERM,
            "net_gap_congested_median_s" => (r.sim_mean - r.ngsim).abs() / NET_GAP_GOAL_S,
            k if SIXTH_KEYS.contains(&k) => (r.sim_mean - r.ngsim).abs() / SIXTH_GOAL_KMH,
            _ => continue,
        };
        terms.push(if t.is_finite() { t } else { NO_WAVES_TERM });
    }
    if terms.is_empty() {
        return 0.0;
    }
    stats::mean(&terms.iter().map(|t| t * t).collect::<Vec<_>>())
}

/// Runs (or resumes) the search and writes the best parameters to the world's calibrated file.
pub fn search(
    world: &World,
    targets: &Targets,
    ngsim: &NgsimMacro,
    settings: &SearchSettings,
    progress: &(dyn Fn(&Evaluation, bool) + Sync),
) -> Result<SearchOutcome, SearchError> {
    let spec = world
        .spec
        .search
        .clone()
        .ok_or_else(|| SearchError::Spec { file: world.file.clone(), message: "the world file has no [search] section".into() })?;
    if spec.params.is_empty() {
        return Err(SearchError::Spec { file: world.file.clone(), message: "no parameters".into() });
    }
    for p in &spec.params {
        if !(p.step > 0.0 && p.min < p.max) {
            return Err(SearchError::Spec { file: world.file.clone(), message: format!("`{}`: needs step > 0 and min < max", p.path) });
        }
    }
    std::fs::create_dir_all(&settings.out_dir).map_err(|e| SearchError::Log { file: settings.out_dir.clone(), message: e.to_string() })?;
    let log_file = settings.out_dir.join("evaluations.jsonl");
    let start_file = settings.out_dir.join("start.json");
    // The start point is fixed by the first run so a resumed search replays the same steps.
    let x0: Vec<f64> = if start_file.exists() {
        let text = std::fs::read_to_string(&start_file).map_err(|e| SearchError::Log { file: start_file.clone(), message: e.to_string() })?;
        serde_json::from_str(&text).map_err(|e| SearchError::Log { file: start_file.clone(), message: e.to_string() })?
    } else {
        let x0 = spec.params.iter().map(|p| current_value(world, p)).collect::<Result<Vec<_>, _>>()?;
        crate::tools::write_atomic(&start_file, serde_json::to_string(&x0).unwrap().as_bytes())
            .map_err(|e| SearchError::Log { file: start_file.clone(), message: e.to_string() })?;
        x0
    };
    if x0.len() != spec.params.len() {
        return Err(SearchError::Log { file: start_file, message: "start point does not match the [search] parameters; use a new --out".into() });
    }
    let mut cache = HashMap::new();
    if log_file.exists() {
        let text = std::fs::read_to_string(&log_file).map_err(|e| SearchError::Log { file: log_file.clone(), message: e.to_string() })?;
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let e: Evaluation =
                serde_json::from_str(line).map_err(|err| SearchError::Log { file: log_file.clone(), message: format!("line {}: {err}", i + 1) })?;
            if e.version != LOG_VERSION {
                return Err(SearchError::Log {
                    file: log_file.clone(),
                    message: format!(
                        "line {}: written under objective version {} (this build's is {LOG_VERSION}: issue 24's, against NGSIM's field); its objectives cannot be replayed: use a new --out or delete the search folder",
                        i + 1,
                        e.version
                    ),
                });
            }
            progress(&e, true);
            cache.insert(key(&e.theta), e.objective);
        }
    }
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_file)
        .map_err(|e| SearchError::Log { file: log_file.clone(), message: e.to_string() })?;
    let mut simplex = vec![x0.clone()];
    for (i, p) in spec.params.iter().enumerate() {
        let mut x = x0.clone();
        x[i] = if x[i] + p.step <= p.max { x[i] + p.step } else { x[i] - p.step };
        simplex.push(x);
    }
    let problem = Problem {
        world,
        targets,
        params: &spec.params,
        settings,
        ngsim,
        cache: Mutex::new(cache),
        log: Mutex::new(log),
        log_file: log_file.clone(),
        progress,
        count: Mutex::new((0, 0)),
    };
    let solver = NelderMead::new(simplex).with_sd_tolerance(0.05).map_err(|e| SearchError::Optimiser(e.to_string()))?;
    let result = Executor::new(problem, solver)
        .configure(|state| state.max_iters(settings.max_iters))
        .run()
        .map_err(|e| SearchError::Optimiser(e.to_string()))?;
    let best_theta = result.state().get_best_param().cloned().unwrap_or(x0);
    let best_objective = result.state().get_best_cost();
    let (evaluations, replayed) = *result.problem.problem.as_ref().map(|p| p.count.lock().unwrap()).unwrap();
    let (_, mut cal) = apply(world, &spec.params, &best_theta);
    cal.provenance.insert("written_by".into(), "mpcformer calibrate --search".into());
    cal.provenance.insert("command".into(), settings.command.clone());
    cal.provenance.insert("objective".into(), format!("{best_objective:.4}"));
    cal.provenance.insert("seeds".into(), format!("{:?}", settings.seeds));
    cal.provenance.insert("duration_s".into(), settings.duration_s.to_string());
    cal.provenance.insert("log".into(), log_file.display().to_string());
    let text = format!(
        "# Calibrated parameters, written by `mpcformer calibrate --search` (do not edit by hand;\n# delete the file to fall back to the values in us101_world.toml).\n{}",
        toml::to_string(&cal).map_err(|e| SearchError::Optimiser(e.to_string()))?
    );
    crate::tools::write_atomic(&world.calibrated_file, text.as_bytes())
        .map_err(|e| SearchError::Log { file: world.calibrated_file.clone(), message: e.to_string() })?;
    Ok(SearchOutcome { best_theta, best_objective, evaluations, replayed, written: world.calibrated_file.clone() })
}

/// Where a search keeps its log under an output folder.
pub(crate) fn search_dir(out: &Path) -> PathBuf {
    out.join("search")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::traffic::calibration::field_goals;

    fn field(wave_kmh: f64, correlation: f64) -> Vec<FieldRow> {
        let row = |key, ngsim, sim_mean| FieldRow { key, ngsim, sim_mean, sim_sd: 0.0 };
        vec![
            row("cell_rmse_kmh", 0.0, 30.0),
            row("coarse_cell_rmse_kmh", 0.0, 10.0),
            row("congested_share", 0.58, 0.58),
            row("wave_speed_kmh", 21.2, wave_kmh),
            row("wave_correlation", 0.6, correlation),
        ]
    }

    fn row(source: TargetSource, error_pct: f64) -> Row {
        Row { key: "avg_speed_kmh".into(), label: "speed".into(), target: 33.4, source, sim_mean: 33.4, sim_sd: 0.0, error_pct, geh: None }
    }

    /// One NGSIM-field row at the goal (5 %) and a Table 7 row far off, which is not tuned to.
    fn rows() -> Vec<Row> {
        vec![row(TargetSource::NgsimField, 5.0), row(TargetSource::PaperTable7, 50.0)]
    }

    #[test]
    fn incoherent_waves_count_as_none_whatever_speed_they_give() {
        // Terms: the field row 1, coarse RMSE 1, share 0, correlation shortfall c, wave t:
        // objective (2 + c^2 + t^2) / 5 (the cell RMSE and Table 7 are not terms).
        let coherent_at_goal = objective(&rows(), &field(21.2, 0.6));
        assert!((coherent_at_goal - 0.4).abs() < 1e-12, "{coherent_at_goal}");
        let four = NO_WAVES_TERM * NO_WAVES_TERM;
        // A noise lag of 178 km/h at correlation 0.10 and one that happens to hit 21 km/h both count
        // as no waves; the correlation's shortfall is (0.3 - 0.1) / 0.3.
        let weak = (2.0 + (2.0f64 / 3.0).powi(2) + four) / 5.0;
        assert!((objective(&rows(), &field(178.0, 0.10)) - weak).abs() < 1e-12);
        assert!((objective(&rows(), &field(21.2, 0.10)) - weak).abs() < 1e-12);
        assert!((objective(&rows(), &field(f64::NAN, f64::NAN)) - (2.0 + 2.0 * four) / 5.0).abs() < 1e-12);
        // Coherent but far off: capped at missing by 100 %.
        assert!((objective(&rows(), &field(178.0, 0.5)) - (2.0 + four) / 5.0).abs() < 1e-12);
        // Coherent and 10 % off: t = 0.4.
        let near = objective(&rows(), &field(21.2 * 1.1, 0.5));
        assert!((near - (2.0 + 0.16) / 5.0).abs() < 1e-9, "{near}");
        // The goal marks agree: the wave speed is met only with coherent waves (correlation >= 0.3).
        let met = |f: &[FieldRow], key| field_goals(f).into_iter().find(|g| g.0 == key).unwrap().1;
        assert!(met(&field(21.2, 0.6), "wave_speed_kmh") && met(&field(21.2 * 1.2, 0.3), "wave_speed_kmh"));
        assert!(!met(&field(21.2, 0.29), "wave_speed_kmh") && !met(&field(21.2 * 1.3, 0.6), "wave_speed_kmh"));
        assert!(met(&field(21.2, 0.3), "wave_correlation") && !met(&field(21.2, 0.29), "wave_correlation"));
    }

    #[test]
    fn sixths_and_the_net_gap_count_in_their_goals_units() {
        let r = |key, ngsim, sim_mean| FieldRow { key, ngsim, sim_mean, sim_sd: 0.0 };
        // A sixth 2.5 km/h off (0.5 of its 5 km/h goal), the net gap 0.1 s off (0.5 of 0.2 s),
        // one field row 10 % off (2): (0.25 + 0.25 + 4) / 3.
        let field = [r("speed_sixth_1_kmh", 30.0, 32.5), r("net_gap_congested_median_s", 1.575, 1.475)];
        let o = objective(&[row(TargetSource::NgsimField, 10.0)], &field);
        assert!((o - 4.5 / 3.0).abs() < 1e-12, "{o}");
    }
}
