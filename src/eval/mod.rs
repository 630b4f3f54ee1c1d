//! Open-loop evaluation of social models on a dataset (paper Section III.A, Tables 4-6).
//!
//! Given the ego's TRUE future controls (the dataset's `u_ego`), each method predicts the
//! neighbours' states over the horizon; errors are the (s, y) displacements (m) of present
//! neighbours at steps where the ground truth exists:
//! - ADE@T = mean over all valid (sample, neighbour, step k < T / dt) points;
//! - FDE = mean over valid (sample, neighbour) points at the last horizon step;
//! - RMSE@T = the root of the mean squared displacement over the valid (sample, neighbour) points
//!   at exactly the step T / dt (the NGSIM literature's figure, e.g. CS-LSTM's); never below
//!   the mean displacement at that step (Jensen), so RMSE at the last step >= FDE.
//!
//! Methods ([`Method`]): the learned model (eq. 13 rolled out with its matrices and the most
//! probable mode's reactions, the model's l_f/l_r, current-speed linearisation), constant
//! velocity (each neighbour keeps its speed and heading: s += v cos(psi) dt, y += v sin(psi) dt),
//! constant velocity plus decaying acceleration (along the heading, each neighbour's present
//! acceleration a_0, the history's last `a`, decays as a_0 e^(-t/tau): displacement
//! v t + a_0 tau (t - tau (1 - e^(-t/tau))); the kinematic form of the training's acceleration
//! prior, `--accel-prior-tau`), physics-only (eq. 13 with every learned block and U_surr zero, the
//! training script's baseline) and physics-IDM (the `mpcformer-physics` model: zero social blocks, IDM reactions, [`crate::model::PhysicsModel`]).

pub mod explain;
pub mod prediction;
pub mod table4;

use std::path::PathBuf;

use crate::dataset::{Dataset, DatasetError};
use crate::dynamics::{rollout_linear, Control, SocialMatrices, StackedState, VehicleGeometry, N_NEIGHBOURS, N_VEH};
use crate::model::onnx::OnnxError;
use crate::model::{ModelError, SocialModel, SocialPrediction};
use crate::road::{Corridor, CorridorLane, RoadError};
use crate::scene::builder::road_facts;
use crate::scene::{RoadFacts, Scene, MODEL_STEP_S};

/// An evaluation ([`prediction::evaluate_prediction`], [`explain::explain_sample`]) could not be made.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A request field out of range (named by its command-line flag).
    #[error("{0}")]
    Request(String),
    #[error("reading {dir}")]
    Read { dir: PathBuf, source: DatasetError },
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{}: the {split:?} split is empty", dir.display())]
    EmptySplit { dir: PathBuf, split: prediction::Split },
    #[error(transparent)]
    Load(#[from] OnnxError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("{action} {}", file.display())]
    Io { action: &'static str, file: PathBuf, source: std::io::Error },
    /// The corridor whose cross-section dataset scenes are set on.
    #[error("loading the corridor for dataset scenes")]
    Corridor(#[from] RoadError),
}

/// A predictor under evaluation.
pub enum Method<'m> {
    /// A social model (the ONNX model or [`PhysicsModel`](crate::model::PhysicsModel)) rolled out through eq. 13.
    Social { name: String, model: &'m dyn SocialModel, geometry: VehicleGeometry },
    /// Constant speed and heading per neighbour.
    ConstantVelocity,
    /// Constant heading; the present acceleration decays with time constant `tau_s` (s, > 0;
    /// 0 is constant velocity).
    DecayingAcceleration { tau_s: f64 },
    /// Eq. 13 with zero social blocks and zero reactions.
    PhysicsOnly,
}

impl Method<'_> {
    /// Method name as written in the results.
    pub fn name(&self) -> String {
        match self {
            Method::Social { name, .. } => name.clone(),
            Method::ConstantVelocity => "constant-velocity".into(),
            Method::DecayingAcceleration { tau_s } => format!("decaying-accel-{tau_s}s"),
            Method::PhysicsOnly => "physics-only".into(),
        }
    }
}

/// Predicted stacked states X_1..X_N of a scene for one ego plan.
pub fn predict_states(method: &Method, scene: &Scene, plan: &[Control]) -> Result<Vec<StackedState>, ModelError> {
    let n = plan.len();
    let mask = scene.mask();
    let x0 = scene.stacked_state();
    let xp = scene.stacked_prev_state();
    let v_lin: [f64; N_VEH] = std::array::from_fn(|i| x0[4 * i + 1]);
    let contract = VehicleGeometry { l_f: 1.4, l_r: 1.4 };
    let xs = match method {
        Method::Social { model, geometry, .. } => {
            let pred = model.predict(scene, &[plan.to_vec()])?.remove(0);
            rollout_prediction(geometry, scene, &pred, plan)
        }
        Method::PhysicsOnly => {
            let zeros = vec![[Control::zeros(); N_NEIGHBOURS]; n];
            rollout_linear(&contract, MODEL_STEP_S, &mask, &x0, &xp, &vec![v_lin; n], &SocialMatrices::zeros(n), &zeros, plan)
        }
        Method::ConstantVelocity => along_heading(&x0, n, |i, t| x0[4 * i + 1] * t),
        Method::DecayingAcceleration { tau_s } => {
            let tau = *tau_s;
            let a0: [f64; N_VEH] = std::array::from_fn(|i| present_acceleration(scene, i));
            along_heading(&x0, n, |i, t| {
                let decayed = if tau > 0.0 { a0[i] * tau * (t - tau * (1.0 - (-t / tau).exp())) } else { 0.0 };
                x0[4 * i + 1] * t + decayed
            })
        }
    };
    Ok(xs[1..].to_vec())
}

/// X_0..X_n with every vehicle moved `distance(slot, t)` metres along its present heading by t = k dt.
fn along_heading(x0: &StackedState, n: usize, distance: impl Fn(usize, f64) -> f64) -> Vec<StackedState> {
    let mut out = vec![*x0];
    for k in 1..=n {
        let mut x = *x0;
        for i in 0..N_VEH {
            let (d, psi) = (distance(i, MODEL_STEP_S * k as f64), x0[4 * i + 3]);
            x[4 * i] += d * psi.cos();
            x[4 * i + 2] += d * psi.sin();
        }
        out.push(x);
    }
    out
}

/// The present acceleration (m/s^2) of slot `i`: its history's last `a`, 0 where that row is not valid.
fn present_acceleration(scene: &Scene, i: usize) -> f64 {
    let now = scene.history[i][crate::scene::TH - 1];
    if now[5] > 0.5 && now[4].is_finite() {
        now[4]
    } else {
        0.0
    }
}

/// Eq. 13 over the horizon with a prediction's matrices and most probable reactions.
pub(crate) fn rollout_prediction(geometry: &VehicleGeometry, scene: &Scene, pred: &SocialPrediction, plan: &[Control]) -> Vec<StackedState> {
    let n = plan.len();
    let mask = scene.mask();
    let x0 = scene.stacked_state();
    let xp = scene.stacked_prev_state();
    let v_lin: [f64; N_VEH] = std::array::from_fn(|i| x0[4 * i + 1]);
    let u_surr = pred.most_probable().means(n);
    rollout_linear(geometry, MODEL_STEP_S, &mask, &x0, &xp, &vec![v_lin; n], &pred.matrices, &u_surr, plan)
}

/// The displacement errors at one horizon step, summed over the valid points.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepErrors {
    /// Sum of the displacements (m).
    pub sum_m: f64,
    /// Sum of the squared displacements (m^2).
    pub sum_sq_m2: f64,
    /// Valid points.
    pub count: usize,
}

impl StepErrors {
    /// Adds one point's displacement `d` (m).
    pub fn add(&mut self, d: f64) {
        self.sum_m += d;
        self.sum_sq_m2 += d * d;
        self.count += 1;
    }

    /// Adds another accumulation's points.
    pub fn merge(&mut self, other: &StepErrors) {
        self.sum_m += other.sum_m;
        self.sum_sq_m2 += other.sum_sq_m2;
        self.count += other.count;
    }
}

/// Accumulated displacement errors of one method.
#[derive(Debug, Clone, PartialEq)]
pub struct Errors {
    pub method: String,
    /// Per horizon step k (index k - 1): the summed displacements.
    pub per_step: Vec<StepErrors>,
    /// Samples the method failed on (model errors).
    pub failed: usize,
}

impl Errors {
    /// No points yet, `n` horizon steps.
    pub fn new(method: String, n: usize) -> Self {
        Self { method, per_step: vec![StepErrors::default(); n], failed: 0 }
    }

    /// ADE over the first `steps` steps (m); NaN when there are fewer steps or no points.
    pub fn ade(&self, steps: usize) -> f64 {
        if steps > self.per_step.len() {
            return f64::NAN;
        }
        let (s, c) = self.per_step[..steps].iter().fold((0.0, 0), |a, b| (a.0 + b.sum_m, a.1 + b.count));
        if c == 0 {
            f64::NAN
        } else {
            s / c as f64
        }
    }

    /// Mean displacement at exactly step `step` (1-based; m); NaN beyond the horizon or without points.
    pub fn mean_at(&self, step: usize) -> f64 {
        match step.checked_sub(1).and_then(|k| self.per_step.get(k)) {
            Some(e) if e.count > 0 => e.sum_m / e.count as f64,
            _ => f64::NAN,
        }
    }

    /// RMSE at exactly step `step` (1-based; m): the root of the mean squared displacement there;
    /// NaN beyond the horizon or without points.
    pub fn rmse_at(&self, step: usize) -> f64 {
        match step.checked_sub(1).and_then(|k| self.per_step.get(k)) {
            Some(e) if e.count > 0 => (e.sum_sq_m2 / e.count as f64).sqrt(),
            _ => f64::NAN,
        }
    }

    /// FDE at the last step (m).
    pub fn fde(&self) -> f64 {
        self.mean_at(self.per_step.len())
    }

    /// Valid (neighbour, step) points evaluated.
    pub fn points(&self) -> usize {
        self.per_step.iter().map(|p| p.count).sum()
    }
}

/// Road facts for dataset scenes: `corridor`'s cross-section in the middle of its study
/// section (the weaving section: the auxiliary lane and every main lane), with the speed limit
/// `speed_limit_mps` (no prediction reads it; the physics-IDM reactions keep each neighbour's own
/// speed, see `model::physics`). The route lane is main lane 0.
pub fn dataset_road(corridor: &Corridor, speed_limit_mps: f64) -> RoadFacts {
    let (s0, s1) = corridor.study_section();
    let s = 0.5 * (s0 + s1);
    let route_y = corridor.lane_centre_y(CorridorLane::Main(0), s).unwrap_or(0.5 * corridor.lane_width_m());
    RoadFacts { speed_limit_mps, ..road_facts(corridor, s, route_y, route_y) }
}

/// Samples per chunk of [`evaluate`]: chunks are evaluated in parallel and merged in their order,
/// so the sums (and every printed figure) do not depend on the number of threads.
const EVAL_CHUNK: usize = 64;

/// Evaluates `methods` on the samples `indices` of `data` (chunks of samples on rayon's threads;
/// the same numbers as one thread, bit for bit).
pub fn evaluate(data: &Dataset, indices: &[usize], methods: &[Method], road: RoadFacts, progress: &(dyn Fn() + Sync)) -> Vec<Errors> {
    use rayon::prelude::*;
    let n = data.horizon_steps;
    let chunks: Vec<Vec<Errors>> = indices.par_chunks(EVAL_CHUNK).map(|chunk| evaluate_serial(data, chunk, methods, road, progress)).collect();
    let mut out: Vec<Errors> = methods.iter().map(|m| Errors::new(m.name(), n)).collect();
    for chunk in chunks {
        for (acc, e) in out.iter_mut().zip(chunk) {
            for (a, b) in acc.per_step.iter_mut().zip(&e.per_step) {
                a.merge(b);
            }
            acc.failed += e.failed;
        }
    }
    out
}

/// [`evaluate`] on one thread, samples in order.
fn evaluate_serial(data: &Dataset, indices: &[usize], methods: &[Method], road: RoadFacts, progress: &(dyn Fn() + Sync)) -> Vec<Errors> {
    let n = data.horizon_steps;
    let mut out: Vec<Errors> = methods.iter().map(|m| Errors::new(m.name(), n)).collect();
    for &i in indices {
        let scene = data.scene(i, road);
        let plan = data.ego_controls(i);
        let mask = data.mask_of(i);
        for (m, method) in methods.iter().enumerate() {
            let Ok(xs) = predict_states(method, &scene, &plan) else {
                out[m].failed += 1;
                continue;
            };
            for (k, x) in xs.iter().enumerate() {
                for j in (1..N_VEH).filter(|&j| mask[j]) {
                    let (Some(s), Some(y)) = (data.future(i, k, j, 0), data.future(i, k, j, 2)) else { continue };
                    let d = (x[4 * j] - s).hypot(x[4 * j + 2] - y);
                    out[m].per_step[k].add(d);
                }
            }
        }
        progress();
    }
    out
}

/// The paper's Table 4 (ADE@1..5 s, FDE, m); None = not reported.
pub(crate) const PAPER_TABLE4: [(&str, [Option<f64>; 6]); 9] = [
    ("S-GAN", [Some(0.19), Some(0.34), Some(0.57), Some(0.83), Some(1.21), Some(2.55)]),
    ("STGAT", [Some(0.28), Some(0.58), Some(0.95), Some(1.39), Some(1.88), Some(4.35)]),
    ("PECNet", [Some(0.28), Some(0.50), Some(0.68), Some(0.82), Some(0.88), Some(0.43)]),
    ("STM", [Some(0.23), Some(0.54), Some(1.01), Some(1.63), Some(2.08), Some(2.88)]),
    ("VCIFormer", [None, None, None, None, Some(0.95), Some(2.22)]),
    ("MPIDL", [Some(0.16), Some(0.46), Some(0.71), Some(0.96), Some(1.33), Some(2.84)]),
    ("C2F-TP", [Some(0.20), Some(0.47), Some(0.78), Some(1.08), Some(1.45), Some(1.36)]),
    ("SSTT", [Some(0.12), Some(0.48), Some(0.89), Some(1.34), Some(1.91), Some(2.18)]),
    ("MPCFormer", [Some(0.12), Some(0.28), Some(0.48), Some(0.69), Some(0.86), Some(2.20)]),
];

/// The paper's Table 5 (EAV, FV, RV, LFV, LRV, RFV, RRV): longitudinal m, lateral m, speed m/s.
pub(crate) const PAPER_TABLE5: [(&str, [f64; 7]); 3] = [
    ("Longitudinal (m)", [5.28, 4.11, -0.77, 1.42, 1.62, 1.58, 0.27]),
    ("Lateral (m)", [3.69, -0.36, -0.25, -0.22, -0.08, -0.12, -0.20]),
    ("Speed (m/s)", [3.11, 1.32, -0.10, 0.60, 0.71, 0.63, 0.25]),
];

/// The paper's Table 6: time-averaged ||B_ego,j||_F for FV, RV, LFV, LRV, RFV, RRV.
pub(crate) const PAPER_TABLE6: [f64; 6] = [0.70, 0.26, 0.35, 0.36, 0.36, 0.27];

/// The counterfactual ego plan of Table 5: the true plan plus a constant extra acceleration
/// `extra_accel` (m/s^2) and a left lane change of `lane_change_m` (m) completed after
/// `duration_steps` steps with a smooth (cosine) lateral profile, expressed as extra steering
/// through the linearised eq. 13 at the current speed `v_now` (m/s) and wheelbase `wheelbase` (m).
pub fn counterfactual_plan(
    plan: &[Control],
    v_now: f64,
    wheelbase: f64,
    extra_accel: f64,
    lane_change_m: f64,
    duration_steps: usize,
) -> Vec<Control> {
    let n = plan.len();
    let v = v_now.max(1.0);
    let dy = |k: usize| -> f64 {
        // Extra lateral offset at step k (k = 0 is now); zero for k <= 1 (psi_0 is fixed).
        if k <= 1 {
            return 0.0;
        }
        let t = ((k - 1) as f64 / duration_steps.max(1) as f64).min(1.0);
        lane_change_m * 0.5 * (1.0 - (std::f64::consts::PI * t).cos())
    };
    let dpsi = |k: usize| (dy(k + 1) - dy(k)) / (MODEL_STEP_S * v);
    (0..n)
        .map(|k| {
            let d_delta = (dpsi(k + 1) - dpsi(k)) * wheelbase / (MODEL_STEP_S * v);
            Control::new(plan[k][0] + extra_accel, (plan[k][1] + d_delta).clamp(-0.5, 0.5))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::road::us101_corridor_file;

    /// Dataset scenes stand on the weaving section's cross-section: the auxiliary lane and the
    /// five main lanes of 3.66 m (the US-101 facts once typed in by hand), the route on main
    /// lane 0, the given speed limit.
    #[test]
    fn dataset_scenes_stand_on_the_weaving_sections_cross_section() {
        let road = dataset_road(&Corridor::load(&us101_corridor_file()).unwrap(), 29.0);
        assert_eq!(road.speed_limit_mps, 29.0);
        assert_eq!(road.lanes.len(), 6);
        assert!((road.y_right_edge_m + 3.66).abs() < 1e-9 && (road.y_left_edge_m - 18.3).abs() < 1e-9, "{road:?}");
        assert!((road.route_lane_y_m - 1.83).abs() < 1e-9 && (road.lanes.width(0) - 3.66).abs() < 1e-9, "{road:?}");
    }
}
