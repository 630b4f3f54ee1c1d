//! `mpcformer._mpcformer`: the Rust episode session ([`mpcformer::episode::EpisodeRunner`]) for
//! Python. `mpcformer.OffRampEnv` (python/mpcformer/env.py) wraps [`EpisodeCore`] as a
//! `gymnasium.Env`. The observation ([`mpcformer::model::policy::PolicyObservation`]) and the action ([`NsAction`]) are
//! the crate's, the ones the `ns` planner uses in sweeps; their sizes are exported as constants.
//! [`VecEpisodeCore`] runs several sessions (one SUMO each) and steps them all at once on scoped
//! threads, the GIL released, for `mpcformer.OffRampVectorEnv`. Every call that waits on SUMO
//! releases the GIL.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use mpcformer::dynamics::Control;
use mpcformer::episode::{Decision, EpisodeRunner, OffRampScenario, WarmStates};
use mpcformer::metrics::Outcome;
use mpcformer::model::policy::{
    OnnxPolicy, ACTION_LAYOUT, ACTION_LEN, A_MAX_MPS2, A_MIN_MPS2, EGO_FEATURES, OBSERVATION_LAYOUT, OBS_LEN, POLICY_SCHEMA, POLICY_SCHEMA_VERSION,
    SLOTS, SLOT_FEATURES,
};
use mpcformer::planner::ns::{NsAction, NsPlanner};
use mpcformer::planner::{LateralController, PlannerContext};
use mpcformer::road::CorridorLane;
use mpcformer::scene::RoadFacts;
use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod standby;
use standby::Standby;

/// Scenarios are loaded once per file and process and shared by every environment of it.
fn scenario(file: &Path) -> PyResult<&'static OffRampScenario> {
    static LOADED: OnceLock<Mutex<HashMap<PathBuf, &'static OffRampScenario>>> = OnceLock::new();
    let mut map = LOADED.get_or_init(Default::default).lock().map_err(|_| PyRuntimeError::new_err("scenario cache poisoned"))?;
    let key = file.canonicalize().unwrap_or_else(|_| file.to_path_buf());
    if let Some(s) = map.get(&key) {
        return Ok(s);
    }
    let s = OffRampScenario::load(file).map_err(|e| PyValueError::new_err(format!("{e}")))?;
    let leaked: &'static OffRampScenario = Box::leak(Box::new(s));
    map.insert(key, leaked);
    Ok(leaked)
}

/// One off-ramp episode session on its own SUMO, without Python: what [`EpisodeCore`] and each
/// environment of [`VecEpisodeCore`] run. `Send`, so a vector of them steps on threads.
struct Session {
    scenario: &'static OffRampScenario,
    runner: EpisodeRunner<'static>,
    /// The scenario's facts the planners see (the `ns` observation, the desired-speed rule).
    context: PlannerContext,
    /// The road at the last planning instant (for the desired speed after an episode ended).
    last_road: Option<RoadFacts>,
    lateral: LateralController,
    /// Registered with `mpcformer::cleanup`, so [`clean_up_before_exit`] removes it too.
    _dir: mpcformer::cleanup::TempDir,
}

/// An observation and the outcome once the episode has ended.
type Observed = (Vec<f32>, Option<&'static str>);

fn err(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(format!("{e}"))
}

/// SUMO reads `--seed` as a 32-bit signed integer: larger seeds are refused here, with the
/// range, instead of by SUMO's option parser (the Python environments map Gymnasium's seeds
/// into this range first).
const MAX_SUMO_SEED: u64 = i32::MAX as u64;

fn check_seed(seed: u64) -> PyResult<()> {
    if seed > MAX_SUMO_SEED {
        return Err(PyValueError::new_err(format!(
            "seed {seed} is outside SUMO's range 0..={MAX_SUMO_SEED} (map larger seeds first, as mpcformer.env.sumo_seed does)"
        )));
    }
    Ok(())
}

/// A case's v/c and driver mix (style -> share), for the environments' `info`.
fn case_facts<'py>(py: Python<'py>, scenario: &OffRampScenario, case: &str) -> PyResult<Bound<'py, PyDict>> {
    let spec = scenario.world.case(case).map_err(|e| PyValueError::new_err(format!("{e}")))?;
    let d = PyDict::new(py);
    d.set_item("vc", spec.vc)?;
    let total: f64 = spec.mix.values().sum();
    let mix = PyDict::new(py);
    for (style, share) in &spec.mix {
        mix.set_item(style, if total > 0.0 { share / total } else { *share })?;
    }
    d.set_item("mix", mix)?;
    Ok(d)
}

impl Session {
    /// Simulated time since the ego's insertion (s).
    fn elapsed_s(&self) -> f64 {
        self.runner.steps() as f64 * self.scenario.world.spec.step_length_s
    }

    /// The ego's road speed limit (m/s) at the current (or last) planning instant; NaN before
    /// any episode.
    fn speed_limit_mps(&self) -> f64 {
        self.last_road.map_or(f64::NAN, |r| r.speed_limit_mps)
    }

    /// What `render()` draws, in the corridor's Frenet frame (m): the vehicles of the current
    /// step (`(s, y, psi, length, width, kind)`, kind 0 the ego, 1 a neighbour-slot vehicle, 2
    /// another), each lane's centre y at `s_samples` (NaN where the lane does not exist), the
    /// lane width and the off-ramp's start s.
    fn render_frame<'py>(&self, py: Python<'py>, behind_m: f64, ahead_m: f64, samples: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        let vehicles = self.runner.observations();
        let Some(ego) = vehicles.first() else { return Ok(None) };
        let scene = self.runner.scene().or(self.runner.final_scene());
        let in_slot = |o: &mpcformer::scene::Observation| {
            scene.is_some_and(|sc| sc.vehicles[1..].iter().flatten().any(|v| (v.state[0] - o.s).abs() < 1e-6 && (v.state[2] - o.y).abs() < 1e-6))
        };
        let rows: Vec<[f64; 6]> = vehicles
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let kind = match (i, in_slot(o)) {
                    (0, _) => 0.0,
                    (_, true) => 1.0,
                    _ => 2.0,
                };
                [o.s, o.y, o.psi, o.length_m, o.width_m, kind]
            })
            .collect();
        let corridor = &self.scenario.world.corridor;
        let n = samples.max(2);
        let s_samples: Vec<f64> = (0..n).map(|k| ego.s - behind_m + (behind_m + ahead_m) * k as f64 / (n - 1) as f64).collect();
        let lanes = PyDict::new(py);
        let mut kinds: Vec<(String, CorridorLane)> =
            (0..corridor.spec.main_lanes as u8).map(|k| (format!("main{k}"), CorridorLane::Main(k))).collect();
        kinds.extend([("aux".to_string(), CorridorLane::Aux), ("on_ramp".into(), CorridorLane::OnRamp), ("off_ramp".into(), CorridorLane::OffRamp)]);
        for (name, lane) in kinds {
            let ys: Vec<f64> = s_samples.iter().map(|&s| corridor.lane_centre_y(lane, s).unwrap_or(f64::NAN)).collect();
            if ys.iter().any(|y| y.is_finite()) {
                lanes.set_item(name, PyArray1::from_vec(py, ys))?;
            }
        }
        let d = PyDict::new(py);
        let flat: Vec<f64> = rows.iter().flatten().copied().collect();
        let arr = numpy::ndarray::Array2::from_shape_vec((rows.len(), 6), flat).map_err(err)?;
        d.set_item("vehicles", PyArray2::from_owned_array(py, arr))?;
        d.set_item("s_samples", PyArray1::from_vec(py, s_samples))?;
        d.set_item("lanes", lanes)?;
        d.set_item("lane_width_m", corridor.lane_width_m())?;
        d.set_item("exit_start_s", self.context.policy_observation.exit_start_s_m)?;
        d.set_item("ego_s", ego.s)?;
        d.set_item("ego_y", ego.y)?;
        Ok(Some(d))
    }

    fn new(scenario: &'static OffRampScenario, warm_states: Option<&Path>, gui: bool) -> PyResult<Self> {
        let dir = mpcformer::cleanup::tempdir().map_err(err)?;
        let mut runner = EpisodeRunner::new(scenario, dir.path());
        runner.warm_states = warm_states.map(WarmStates::new);
        runner.gui = gui;
        let context = scenario.planner_context();
        Ok(Self { scenario, runner, context, last_road: None, lateral: LateralController::default(), _dir: dir })
    }

    fn check_case(&self, case: &str) -> PyResult<()> {
        if self.scenario.cases.iter().any(|c| c == case) {
            Ok(())
        } else {
            Err(PyValueError::new_err(format!("unknown case `{case}` (the scenario has: {})", self.scenario.cases.join(", "))))
        }
    }

    fn observe(&mut self) -> Vec<f32> {
        if let Some(scene) = self.runner.scene().or(self.runner.final_scene()) {
            self.last_road = Some(scene.road);
        }
        let observation = &self.context.policy_observation;
        // At the end of an episode the scene of the step it ended on: its last real state.
        match (self.runner.scene().or(self.runner.final_scene()), self.runner.ego_state()) {
            (Some(scene), _) => observation.observe(scene).to_vec(),
            (None, Some(x)) => observation.observe_final(&x).to_vec(),
            (None, None) => vec![0.0; OBS_LEN],
        }
    }

    /// The ego's desired speed (m/s) at the current planning instant (the last one after the
    /// episode ended) under `setting_mps` (m/s; `None`: the scenario's setting): the planners'
    /// rule, [`mpcformer::scene::RoadFacts::desired_speed_mps`]; before any episode, the
    /// setting (NaN for the speed limit, which needs a road).
    fn desired_speed_mps(&self, setting_mps: Option<f64>) -> f64 {
        let setting = setting_mps.or(self.context.desired_speed_setting_mps);
        match self.last_road {
            Some(road) => road.desired_speed_mps(setting),
            None => setting.unwrap_or(f64::NAN),
        }
    }

    /// Starts an episode (the case checked by the caller; the seed by [`check_seed`]). A reset that
    /// fails (this session's SUMO died, or did not start) is tried once more on a fresh SUMO, as
    /// a sweep retries an episode: a session recovers from a dead SUMO at its next reset.
    fn reset(&mut self, case: &str, seed: u64) -> Result<Observed, String> {
        self.last_road = None;
        if let Err(first) = self.runner.reset(case, seed) {
            self.close();
            self.runner.reset(case, seed).map_err(|e| format!("{e} (and before, on the SUMO that was running: {first})"))?;
        }
        Ok((self.observe(), self.runner.outcome().map(Outcome::class)))
    }

    /// The NS action (accel, lateral in [-1, 1]) over one planning interval.
    fn step(&mut self, accel: f64, lateral: f64) -> Result<Observed, String> {
        let scene =
            self.runner.scene().ok_or("no episode is waiting for a decision: call reset first (the last episode has ended or none was started)")?;
        let control = NsAction { accel, lateral }.control(scene, &self.lateral, self.context.desired_speed_setting_mps);
        self.apply(control)
    }

    fn apply(&mut self, control: Control) -> Result<Observed, String> {
        let outcome = self.runner.step(&Decision::control(control)).map_err(|e| format!("{e}"))?;
        Ok((self.observe(), outcome.map(Outcome::class)))
    }

    fn close(&mut self) {
        let dir = self._dir.path().to_path_buf();
        let mut fresh = EpisodeRunner::new(self.scenario, &dir);
        fresh.warm_states = self.runner.warm_states.clone();
        let old = std::mem::replace(&mut self.runner, fresh);
        old.close();
    }
}

/// One off-ramp episode session on its own SUMO: reset(case, seed), step(accel, lateral).
#[pyclass(unsendable)]
struct EpisodeCore {
    session: Session,
}

fn observed<'py>(py: Python<'py>, r: Result<Observed, String>) -> PyResult<(Bound<'py, PyArray1<f32>>, Option<&'static str>)> {
    let (obs, outcome) = r.map_err(PyRuntimeError::new_err)?;
    Ok((PyArray1::from_vec(py, obs), outcome))
}

#[pymethods]
impl EpisodeCore {
    /// A session of the scenario file; warm states kept in `warm_states` (a directory), or none;
    /// `gui`: SUMO runs as `sumo-gui` (needs a display).
    #[new]
    #[pyo3(signature = (scenario_file, warm_states=None, gui=false))]
    fn new(scenario_file: PathBuf, warm_states: Option<PathBuf>, gui: bool) -> PyResult<Self> {
        Ok(Self { session: Session::new(scenario(&scenario_file)?, warm_states.as_deref(), gui)? })
    }

    /// Planning decisions of the time limit (the scenario's time limit / planning interval):
    /// an episode that is still running after this many decisions ends as a time-out.
    #[getter]
    fn max_decisions(&self) -> usize {
        max_decisions(self.session.scenario)
    }

    /// Planning interval (s): simulated time per decision.
    #[getter]
    fn planning_interval_s(&self) -> f64 {
        self.session.scenario.spec.episode.planning_interval_s
    }

    /// Simulated time since the ego's insertion (s).
    #[getter]
    fn elapsed_s(&self) -> f64 {
        self.session.elapsed_s()
    }

    /// The road's speed limit at the ego (m/s) at the current (or last) planning instant; NaN
    /// before the first reset.
    #[getter]
    fn speed_limit_mps(&self) -> f64 {
        self.session.speed_limit_mps()
    }

    /// `{"vc": v/c, "mix": {style: share}}` of a case.
    fn case_facts<'py>(&self, py: Python<'py>, case: &str) -> PyResult<Bound<'py, PyDict>> {
        case_facts(py, self.session.scenario, case)
    }

    /// The current step's vehicles and the lanes around the ego for drawing (see
    /// `Session::render_frame`), `behind_m` / `ahead_m` along s; None before the first reset.
    #[pyo3(signature = (behind_m=50.0, ahead_m=100.0, samples=64))]
    fn render_frame<'py>(&self, py: Python<'py>, behind_m: f64, ahead_m: f64, samples: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.session.render_frame(py, behind_m, ahead_m, samples)
    }

    /// The scenario's cases.
    #[getter]
    fn cases(&self) -> Vec<String> {
        self.session.scenario.cases.clone()
    }

    /// The corridor's lane width (m): the road's, for the reward's lanes to go.
    #[getter]
    fn lane_width_m(&self) -> f64 {
        self.session.scenario.world.corridor.lane_width_m()
    }

    /// Neighbour range (m): empty slots read +-this.
    #[getter]
    fn neighbour_range_m(&self) -> f64 {
        self.session.scenario.spec.episode.neighbour_range_m
    }

    /// The ego's desired speed (m/s) at the current planning instant: the planners' rule (the
    /// scenario's setting capped at the road's speed limit), the reward's v_des.
    #[getter]
    fn desired_speed_mps(&self) -> f64 {
        self.session.desired_speed_mps(None)
    }

    /// The desired speed (m/s) at the current planning instant under `setting_mps` instead of
    /// the scenario's setting (m/s, capped at the road's limit; None: the scenario's): the same
    /// rule, for a reward with its own v_des.
    #[pyo3(signature = (setting_mps))]
    fn desired_speed_with(&self, setting_mps: Option<f64>) -> f64 {
        self.session.desired_speed_mps(setting_mps)
    }

    /// Starts an episode; returns the first observation and the outcome if it already ended.
    fn reset<'py>(&mut self, py: Python<'py>, case: &str, seed: u64) -> PyResult<(Bound<'py, PyArray1<f32>>, Option<&'static str>)> {
        self.session.check_case(case)?;
        check_seed(seed)?;
        let session = &mut self.session;
        let r = py.allow_threads(|| session.reset(case, seed));
        observed(py, r)
    }

    /// Applies the NS action (accel, lateral), each in [-1, 1] (`mpcformer::model::policy`),
    /// over one planning interval; returns the observation, and the outcome ("success" /
    /// "failure" / "collision") once the episode has ended.
    fn step<'py>(&mut self, py: Python<'py>, accel: f64, lateral: f64) -> PyResult<(Bound<'py, PyArray1<f32>>, Option<&'static str>)> {
        let session = &mut self.session;
        let r = py.allow_threads(|| session.step(accel, lateral));
        observed(py, r)
    }

    /// Holds a raw control (a m/s^2, delta_f rad) over one planning interval, bypassing the
    /// NS action (for other controllers).
    fn step_control<'py>(&mut self, py: Python<'py>, a: f64, delta_f: f64) -> PyResult<(Bound<'py, PyArray1<f32>>, Option<&'static str>)> {
        let session = &mut self.session;
        let r = py.allow_threads(|| session.apply(Control::new(a, delta_f)));
        observed(py, r)
    }

    /// The ended episode's metrics (what a sweep row records, the keys of `METRIC_FIELDS`);
    /// None while it runs.
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(r) = self.session.runner.finish() else { return Ok(None) };
        metrics_dict(py, &r)
    }

    /// Runs one whole episode with the `ns` planner on `policy_file` exactly as a sweep does
    /// (`EpisodeRunner::run`); returns (the observations the planner was given, the metrics).
    fn run_ns_planner<'py>(&mut self, py: Python<'py>, case: &str, seed: u64, policy_file: PathBuf) -> PyResult<(Vec<Vec<f32>>, Bound<'py, PyDict>)> {
        check_seed(seed)?;
        let policy = OnnxPolicy::load(&policy_file).map_err(|e| PyValueError::new_err(format!("{e}")))?;
        let mut planner = NsPlanner::new(policy, &self.session.context);
        planner.seen = Some(Vec::new());
        let r = self.session.runner.run(case, seed, &mut planner).map_err(err)?;
        let seen = planner.seen.take().unwrap_or_default().into_iter().map(|o| o.to_vec()).collect();
        Ok((seen, metrics_dict(py, &r)?.expect("a result")))
    }

    /// Simulation steps (0.1 s) since the ego's insertion.
    #[getter]
    fn sim_steps(&self) -> usize {
        self.session.runner.steps()
    }

    /// Process id of this session's SUMO (None before the first reset).
    #[getter]
    fn sumo_pid(&self) -> Option<u32> {
        self.session.runner.sumo_pid()
    }

    /// Closes SUMO.
    fn close(&mut self) {
        self.session.close();
    }
}

/// Planning decisions of the scenario's time limit.
fn max_decisions(scenario: &OffRampScenario) -> usize {
    let ep = scenario.spec.episode;
    (ep.time_limit_s / ep.planning_interval_s).round() as usize
}

/// Runs `f` on every session at once (one scoped thread per session beyond the first, which
/// runs on the calling thread); the results in session order.
fn on_all<T: Send>(sessions: &mut [&mut Session], f: impl Fn(usize, &mut Session) -> T + Sync) -> Vec<T> {
    let f = &f;
    std::thread::scope(|scope| {
        let mut it = sessions.iter_mut().enumerate();
        let first = it.next();
        let handles: Vec<_> = it.map(|(i, s)| scope.spawn(move || f(i, s))).collect();
        let mut out = Vec::with_capacity(handles.len() + 1);
        if let Some((i, s)) = first {
            out.push(f(i, s));
        }
        out.extend(handles.into_iter().map(|h| h.join().expect("an environment's thread panicked")));
        out
    })
}

/// One case and one seed per listed environment, or an error naming `call` and the lengths.
fn check_episode_lists(call: &str, indices: &[usize], cases: &[String], seeds: &[u64]) -> PyResult<()> {
    if cases.len() != indices.len() || seeds.len() != indices.len() {
        return Err(PyValueError::new_err(format!(
            "{call}: {} indices, {} cases and {} seeds (one of each per environment)",
            indices.len(),
            cases.len(),
            seeds.len()
        )));
    }
    Ok(())
}

/// Several off-ramp sessions, one SUMO each, stepped together: one call steps every environment
/// on its own thread with the GIL released, so the SUMOs compute at the same time (no worker
/// processes, no pipes). The vector environment `mpcformer.OffRampVectorEnv` wraps it.
#[pyclass(unsendable)]
struct VecEpisodeCore {
    sessions: Vec<Session>,
    /// Each environment's second session ([`Standby`]), once [`VecEpisodeCore::prepare`] made one.
    standbys: Vec<Option<Standby>>,
    warm_states: Option<PathBuf>,
}

/// (observations `[n, OBS_LEN]`, the outcome of each environment, None while it runs).
type VecObserved<'py> = (Bound<'py, PyArray2<f32>>, Vec<Option<&'static str>>);
/// [`VecObserved`] and each environment's error (None where its step worked; its observation
/// is then zeros and its episode over).
type VecStepped<'py> = (Bound<'py, PyArray2<f32>>, Vec<Option<&'static str>>, Vec<Option<String>>);

impl VecEpisodeCore {
    /// The observations and outcomes in order, an error message where a session failed.
    fn collect<'py>(py: Python<'py>, results: Vec<(usize, Result<Observed, String>)>) -> PyResult<VecStepped<'py>> {
        let mut flat = Vec::with_capacity(results.len() * OBS_LEN);
        let mut outcomes = Vec::with_capacity(results.len());
        let mut errors = Vec::with_capacity(results.len());
        for (i, r) in results {
            match r {
                Ok((obs, outcome)) => {
                    flat.extend_from_slice(&obs);
                    outcomes.push(outcome);
                    errors.push(None);
                }
                Err(e) => {
                    flat.extend(std::iter::repeat_n(0.0, OBS_LEN));
                    outcomes.push(None);
                    errors.push(Some(format!("environment {i}: {e}")));
                }
            }
        }
        let n = outcomes.len();
        let obs = numpy::ndarray::Array2::from_shape_vec((n, OBS_LEN), flat).map_err(err)?;
        Ok((PyArray2::from_owned_array(py, obs), outcomes, errors))
    }

    /// As [`Self::collect`], but any failure is an error naming every failed environment.
    fn gather<'py>(py: Python<'py>, results: Vec<(usize, Result<Observed, String>)>) -> PyResult<VecObserved<'py>> {
        let (obs, outcomes, errors) = Self::collect(py, results)?;
        let failures: Vec<String> = errors.into_iter().flatten().collect();
        if !failures.is_empty() {
            return Err(PyRuntimeError::new_err(failures.join("; ")));
        }
        Ok((obs, outcomes))
    }

    fn session(&mut self, i: usize) -> PyResult<&mut Session> {
        let n = self.sessions.len();
        self.sessions.get_mut(i).ok_or_else(|| PyValueError::new_err(format!("environment index {i} out of range (there are {n})")))
    }
}

#[pymethods]
impl VecEpisodeCore {
    /// `num_envs` sessions of the scenario file, sharing the warm states in `warm_states`.
    #[new]
    #[pyo3(signature = (scenario_file, num_envs, warm_states=None))]
    fn new(scenario_file: PathBuf, num_envs: usize, warm_states: Option<PathBuf>) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let scenario = scenario(&scenario_file)?;
        let sessions = (0..num_envs).map(|_| Session::new(scenario, warm_states.as_deref(), false)).collect::<PyResult<_>>()?;
        Ok(Self { sessions, standbys: (0..num_envs).map(|_| None).collect(), warm_states })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.sessions.len()
    }

    /// The scenario's cases.
    #[getter]
    fn cases(&self) -> Vec<String> {
        self.sessions[0].scenario.cases.clone()
    }

    /// The corridor's lane width (m), as `EpisodeCore.lane_width_m`.
    #[getter]
    fn lane_width_m(&self) -> f64 {
        self.sessions[0].scenario.world.corridor.lane_width_m()
    }

    /// Planning decisions of the time limit (as `EpisodeCore.max_decisions`).
    #[getter]
    fn max_decisions(&self) -> usize {
        max_decisions(self.sessions[0].scenario)
    }

    /// Planning interval (s): simulated time per decision.
    #[getter]
    fn planning_interval_s(&self) -> f64 {
        self.sessions[0].scenario.spec.episode.planning_interval_s
    }

    /// Each environment's simulated time since its ego's insertion (s).
    #[getter]
    fn elapsed_s(&self) -> Vec<f64> {
        self.sessions.iter().map(Session::elapsed_s).collect()
    }

    /// Each environment's road speed limit at the ego (m/s; as `EpisodeCore.speed_limit_mps`).
    #[getter]
    fn speed_limit_mps(&self) -> Vec<f64> {
        self.sessions.iter().map(Session::speed_limit_mps).collect()
    }

    /// `{"vc": v/c, "mix": {style: share}}` of a case.
    fn case_facts<'py>(&self, py: Python<'py>, case: &str) -> PyResult<Bound<'py, PyDict>> {
        case_facts(py, self.sessions[0].scenario, case)
    }

    /// Environment `i`'s drawing data (as `EpisodeCore.render_frame`).
    #[pyo3(signature = (i, behind_m=50.0, ahead_m=100.0, samples=64))]
    fn render_frame<'py>(&mut self, py: Python<'py>, i: usize, behind_m: f64, ahead_m: f64, samples: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.session(i)?.render_frame(py, behind_m, ahead_m, samples)
    }

    /// Each environment's desired speed (m/s) at its current planning instant (as
    /// `EpisodeCore.desired_speed_mps`).
    #[getter]
    fn desired_speed_mps(&self) -> Vec<f64> {
        self.sessions.iter().map(|s| s.desired_speed_mps(None)).collect()
    }

    /// Each environment's desired speed (m/s) under `setting_mps` (as
    /// `EpisodeCore.desired_speed_with`).
    #[pyo3(signature = (setting_mps))]
    fn desired_speed_with(&self, setting_mps: Option<f64>) -> Vec<f64> {
        self.sessions.iter().map(|s| s.desired_speed_mps(setting_mps)).collect()
    }

    /// Starts an episode in each environment `indices[k]` with `cases[k]` and `seeds[k]`, all
    /// at once; returns their first observations `[len(indices), OBS_LEN]` and outcomes.
    fn reset<'py>(&mut self, py: Python<'py>, indices: Vec<usize>, cases: Vec<String>, seeds: Vec<u64>) -> PyResult<VecObserved<'py>> {
        check_episode_lists("reset", &indices, &cases, &seeds)?;
        for &seed in &seeds {
            check_seed(seed)?;
        }
        let mut seen = vec![false; self.sessions.len()];
        for (&i, case) in indices.iter().zip(&cases) {
            self.session(i)?.check_case(case)?;
            if std::mem::replace(&mut seen[i], true) {
                return Err(PyValueError::new_err(format!("reset: environment {i} listed twice")));
            }
        }
        // Environments whose standby prepared exactly this episode swap to it (its preparation
        // finished, or waited for with the GIL released); the others reset here.
        let mut swapped: Vec<(usize, Result<Observed, String>)> = Vec::new();
        for (k, &i) in indices.iter().enumerate() {
            if !self.standbys[i].as_ref().is_some_and(|s| s.prepares(&cases[k], seeds[k])) {
                continue;
            }
            let standby = self.standbys[i].take().expect("checked");
            let (session, prepared) = py.allow_threads(|| standby.wait());
            match prepared {
                Some(Ok(observed)) => {
                    let old = std::mem::replace(&mut self.sessions[i], *session);
                    self.standbys[i] = Some(Standby::Idle(Box::new(old)));
                    swapped.push((i, Ok(observed)));
                    seen[i] = false;
                }
                // A preparation that failed is redone here, on the active session, which
                // reports the failure as a reset does (and retries it on a fresh SUMO).
                _ => self.standbys[i] = Some(Standby::Idle(session)),
            }
        }
        let mut chosen: Vec<(usize, &mut Session)> = self.sessions.iter_mut().enumerate().filter(|(i, _)| seen[*i]).collect();
        // In the order of `indices`.
        chosen.sort_by_key(|(i, _)| indices.iter().position(|j| j == i));
        let order: Vec<usize> = chosen.iter().map(|(i, _)| *i).collect();
        let mut refs: Vec<&mut Session> = chosen.into_iter().map(|(_, s)| s).collect();
        let position = |i: usize| indices.iter().position(|&j| j == i).expect("listed");
        let results = py.allow_threads(|| on_all(&mut refs, |k, s| s.reset(&cases[position(order[k])], seeds[position(order[k])])));
        let mut all: Vec<(usize, Result<Observed, String>)> = order.into_iter().zip(results).chain(swapped).collect();
        all.sort_by_key(|(i, _)| position(*i));
        Self::gather(py, all)
    }

    /// Starts the next episode of each environment `indices[k]` (`cases[k]`, `seeds[k]`) in the
    /// background on its standby session (created at the first call: a second SUMO per
    /// environment), while the environments step; a later [`VecEpisodeCore::reset`] of that
    /// environment with the same case and seed swaps to it instead of waiting for a reset. A
    /// standby still preparing something else goes on to this one when that is done (that
    /// episode dropped); the call does not wait.
    fn prepare(&mut self, indices: Vec<usize>, cases: Vec<String>, seeds: Vec<u64>) -> PyResult<()> {
        check_episode_lists("prepare", &indices, &cases, &seeds)?;
        for ((&i, case), &seed) in indices.iter().zip(&cases).zip(&seeds) {
            check_seed(seed)?;
            self.session(i)?.check_case(case)?;
        }
        for ((&i, case), &seed) in indices.iter().zip(&cases).zip(&seeds) {
            let standby = match self.standbys[i].take() {
                Some(standby) => standby,
                None => Standby::Idle(Box::new(Session::new(self.sessions[i].scenario, self.warm_states.as_deref(), false)?)),
            };
            self.standbys[i] = Some(standby.prepare(case.clone(), seed));
        }
        Ok(())
    }

    /// Waits until every standby's preparation has finished (the prepared episodes are kept).
    fn wait_prepared(&mut self, py: Python<'_>) {
        let standbys = &mut self.standbys;
        py.allow_threads(|| {
            for slot in standbys.iter_mut() {
                *slot = slot.take().map(Standby::finished);
            }
        });
    }

    /// Process ids of the standby sessions' SUMOs (None where an environment has none, or its
    /// standby has not started SUMO yet).
    #[getter]
    fn standby_sumo_pids(&self) -> Vec<Option<u32>> {
        self.standbys.iter().map(|s| s.as_ref().and_then(Standby::sumo_pid)).collect()
    }

    /// Applies one NS action per environment (`actions[i] = (accel, lateral)`, each in [-1, 1])
    /// over one planning interval, all environments at once, except those in `skip` (their
    /// current observation and outcome are returned as they are: next-step autoreset resets
    /// them instead); returns the observations `[num_envs, OBS_LEN]`, each environment's outcome
    /// once its episode has ended, and each environment's error: an environment whose step
    /// failed (its SUMO died) has an error message and zeros; the others' steps stand, and a
    /// reset of the failed one alone starts it on a fresh SUMO.
    #[pyo3(signature = (actions, skip=Vec::new()))]
    fn step<'py>(&mut self, py: Python<'py>, actions: PyReadonlyArray2<'py, f64>, skip: Vec<usize>) -> PyResult<VecStepped<'py>> {
        let a = actions.as_array();
        if a.shape() != [self.sessions.len(), ACTION_LEN] {
            return Err(PyValueError::new_err(format!("step: actions of shape {:?}, expected [{}, {ACTION_LEN}]", a.shape(), self.sessions.len())));
        }
        if let Some(&i) = skip.iter().find(|&&i| i >= self.sessions.len()) {
            return Err(PyValueError::new_err(format!("step: environment index {i} in skip out of range (there are {})", self.sessions.len())));
        }
        let a: Vec<[f64; 2]> = a.rows().into_iter().map(|r| [r[0], r[1]]).collect();
        let mut refs: Vec<&mut Session> = self.sessions.iter_mut().collect();
        let skip = &skip;
        let results = py.allow_threads(|| {
            on_all(
                &mut refs,
                |i, s| if skip.contains(&i) { Ok((s.observe(), s.runner.outcome().map(Outcome::class))) } else { s.step(a[i][0], a[i][1]) },
            )
        });
        Self::collect(py, results.into_iter().enumerate().collect())
    }

    /// Environment `i`'s ended episode's metrics (what a sweep row records); None while it runs.
    fn finish<'py>(&mut self, py: Python<'py>, i: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(r) = self.session(i)?.runner.finish() else { return Ok(None) };
        metrics_dict(py, &r)
    }

    /// Process ids of the environments' SUMOs (None before an environment's first reset).
    #[getter]
    fn sumo_pids(&self) -> Vec<Option<u32>> {
        self.sessions.iter().map(|s| s.runner.sumo_pid()).collect()
    }

    /// Closes every SUMO (the standbys' too, after their preparations finish).
    fn close(&mut self, py: Python<'_>) {
        let standbys: Vec<Standby> = self.standbys.iter_mut().filter_map(Option::take).collect();
        let mut spare: Vec<Session> = py.allow_threads(|| standbys.into_iter().map(|s| *s.wait().0).collect());
        let mut refs: Vec<&mut Session> = self.sessions.iter_mut().chain(spare.iter_mut()).collect();
        py.allow_threads(|| on_all(&mut refs, |_, s| s.close()));
    }
}

/// The episode's metrics as a dict: [`mpcformer::metrics::EpisodeMetrics`]'s serialisation,
/// the metrics part of a sweep row (same keys, same values; what does not exist is None, the
/// outcome its detailed name, e.g. "failure_timeout").
fn metrics_dict<'py>(py: Python<'py>, r: &mpcformer::episode::EpisodeResult) -> PyResult<Option<Bound<'py, PyDict>>> {
    let json = serde_json::to_string(&r.metrics).map_err(err)?;
    let d = py.import("json")?.call_method1("loads", (json,))?;
    Ok(Some(d.downcast_into::<PyDict>()?))
}

/// The `ns` planner's policy as the Rust side runs it (ONNX Runtime through `ort`): for parity
/// checks against the Python policy.
#[pyclass(unsendable)]
struct NsPolicy {
    policy: OnnxPolicy,
}

#[pymethods]
impl NsPolicy {
    /// Loads and checks a policy file against the contract (ValueError naming every mismatch).
    #[new]
    fn new(policy_file: PathBuf) -> PyResult<Self> {
        Ok(Self { policy: OnnxPolicy::load(&policy_file).map_err(|e| PyValueError::new_err(format!("{e}")))? })
    }

    /// The action the `ns` planner applies for each observation (rows of 29), clipped to
    /// [-1, 1] as `NsAction::clipped` does.
    fn act<'py>(&self, py: Python<'py>, obs: Vec<f32>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let actions = self.policy.act(&obs).map_err(|e| PyValueError::new_err(format!("{e}")))?;
        let flat: Vec<f32> = actions
            .into_iter()
            .flat_map(|a| {
                let c = NsAction::clipped(a);
                [c.accel as f32, c.lateral as f32]
            })
            .collect();
        Ok(PyArray1::from_vec(py, flat))
    }
}

/// Kills every SUMO and removes every temporary folder of this process's environments (what the
/// binary does on SIGTERM); returns (SUMO processes killed, folders removed). For a signal
/// handler right before the process exits: no environment can be used after it.
#[pyfunction]
fn clean_up_before_exit() -> (usize, usize) {
    mpcformer::cleanup::clean_up_before_exit()
}

/// Length of an observation vector.
#[pyfunction]
fn observation_length() -> usize {
    OBS_LEN
}

#[pymodule]
fn _mpcformer(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<EpisodeCore>()?;
    m.add_class::<VecEpisodeCore>()?;
    m.add_class::<NsPolicy>()?;
    m.add_function(wrap_pyfunction!(observation_length, m)?)?;
    m.add_function(wrap_pyfunction!(clean_up_before_exit, m)?)?;
    m.add("EGO_FEATURES", EGO_FEATURES)?;
    m.add("SLOT_FEATURES", SLOT_FEATURES)?;
    m.add("SLOTS", SLOTS)?;
    // The scene's slot names in order (ego first), the meaning of the observation's slots.
    m.add("SLOT_NAMES", mpcformer::scene::SLOT_NAMES.to_vec())?;
    // The keys of a finished episode's metrics dict (`finish`), a sweep row's metrics.
    m.add("METRIC_FIELDS", mpcformer::metrics::EpisodeMetrics::keys())?;
    m.add("ACTION_LEN", ACTION_LEN)?;
    m.add("A_MIN_MPS2", A_MIN_MPS2)?;
    m.add("A_MAX_MPS2", A_MAX_MPS2)?;
    m.add("OBS_LEN", OBS_LEN)?;
    m.add("MAX_SUMO_SEED", MAX_SUMO_SEED)?;
    m.add("POLICY_SCHEMA", POLICY_SCHEMA)?;
    m.add("POLICY_SCHEMA_VERSION", POLICY_SCHEMA_VERSION)?;
    m.add("OBSERVATION_LAYOUT", OBSERVATION_LAYOUT)?;
    m.add("ACTION_LAYOUT", ACTION_LAYOUT)?;
    Ok(())
}
