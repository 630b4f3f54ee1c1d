//! Planners: the [`Planner`] trait the closed-loop episode calls every planning interval, and
//! the MPCFormer planner over the socially-aware MPC.
//!
//! Names (selectable by the episode/CLI): `mpcformer` (learned ONNX social model) and
//! `mpcformer-physics` (the physics-only ablation, [`crate::model::PhysicsModel`]), and the PAS
//! baseline `pas` (IDM + MOBIL, [`pas`]) with the shared lateral controller ([`lateral`]), and
//! the NS baseline `ns` (a trained PPO lane-change policy through ONNX Runtime, [`ns`]).

pub mod context;
mod fallback;
pub mod lateral;
pub mod mpcformer;
pub mod ns;
pub mod pas;
pub mod registry;

pub use context::{PlannerContext, PlannerError, PlannerOptions};
pub use lateral::LateralController;
pub use mpcformer::MpcFormerPlanner;
pub use ns::NsPlanner;
pub use pas::PasPlanner;
pub use registry::planner_names;

use crate::dynamics::{Control, SocialNorms, State};
use crate::scene::Scene;

/// The MPCFormer planners are named after their social model ([`SocialModel::planner_name`](crate::model::SocialModel::planner_name)).
pub use crate::model::{MPCFORMER, MPCFORMER_PHYSICS};

/// Why a plan is the fallback manoeuvre.
#[derive(Debug, Clone, PartialEq)]
pub enum FallbackReason {
    /// No candidate QP was feasible (or all failed numerically).
    NoFeasibleCandidate,
    /// The social model failed; its message.
    ModelFailed(String),
    /// The scene failed validation; its message.
    BadScene(String),
}

impl std::fmt::Display for FallbackReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FallbackReason::NoFeasibleCandidate => write!(f, "no candidate manoeuvre had a feasible QP"),
            FallbackReason::ModelFailed(m) => write!(f, "the social model failed: {m}"),
            FallbackReason::BadScene(m) => write!(f, "the scene failed validation: {m}"),
        }
    }
}

/// How the plan was obtained.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanStatus {
    /// The MPC solved; the chosen candidate manoeuvre (e.g. "change right after step 5 (gap 1)").
    Solved { manoeuvre: String },
    /// The nominal problem had no feasible plan; the minimal-risk re-solve found one (lane
    /// change aborted, braking to the physical limit, reduced margins; see
    /// [`crate::mpc::MpcSettings::minimal_risk`]). A fallback: counted as one.
    MinimalRisk { manoeuvre: String },
    /// The last resort (brake in lane) was applied.
    Fallback(FallbackReason),
}

/// The reason of every [`PlanStatus::MinimalRisk`] step.
static NO_FEASIBLE_CANDIDATE: FallbackReason = FallbackReason::NoFeasibleCandidate;

/// A planner's decision for one planning interval plus diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOutcome {
    /// First control (a m/s^2, delta_f rad) to apply until the next planning step.
    pub control: Control,
    /// Solver status / fallback.
    pub status: PlanStatus,
    /// Eq. 37's cost of the chosen plan (`None` for the fallback).
    pub cost: Option<f64>,
    /// Planned ego controls u_0..u_{N-1} (empty for the fallback).
    pub planned_controls: Vec<Control>,
    /// Predicted ego states x_1..x_N under the explicit social interaction dynamics.
    pub planned_ego: Vec<State>,
    /// Time-averaged Frobenius norms of the social blocks per neighbour (the explanation).
    pub social_norms: SocialNorms,
    /// Timings and counts of this step.
    pub stats: PlanStats,
}

/// Timings and counts of one planning step, for any planner.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanStats {
    /// Time in learned-model or policy queries (ms).
    pub model_ms: f64,
    /// Time in the planner's own computation: optimisation, rules (ms).
    pub solve_ms: f64,
    /// The planner's per-step deadline cut its search short.
    pub deadline_cut: bool,
    /// What a searching planner (the MPC's branch and bound and candidates) searched; `None`
    /// for a planner that does not search.
    pub search: Option<SearchStats>,
}

/// The search of one planning step of a searching planner.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SearchStats {
    /// Branch-and-bound nodes (first search and polish).
    pub nodes: usize,
    /// Candidate plans of the first round (enumerated manoeuvres, timing-search probes,
    /// branch-and-bound plans).
    pub candidates: usize,
    /// Candidate plans solved over all rounds.
    pub candidate_solves: usize,
    /// Model query rounds.
    pub rounds: usize,
    /// The first exact search did not prove an optimum: the candidates were enumerated.
    pub enumerated: bool,
}

impl PlanOutcome {
    /// True if a fallback was used (the minimal-risk plan or braking in lane).
    pub fn is_fallback(&self) -> bool {
        matches!(self.status, PlanStatus::Fallback(_) | PlanStatus::MinimalRisk { .. })
    }

    /// True if the fallback was the minimal-risk plan.
    pub fn is_minimal_risk(&self) -> bool {
        matches!(self.status, PlanStatus::MinimalRisk { .. })
    }

    /// Why a fallback was used (`None` when the MPC solved).
    pub(crate) fn fallback_reason(&self) -> Option<&FallbackReason> {
        match &self.status {
            PlanStatus::Fallback(r) => Some(r),
            PlanStatus::MinimalRisk { .. } => Some(&NO_FEASIBLE_CANDIDATE),
            PlanStatus::Solved { .. } => None,
        }
    }
}

/// A closed-loop planner.
pub trait Planner {
    /// The planner's name (e.g. `mpcformer-physics`).
    fn name(&self) -> &str;
    /// Decides the ego's control for the scene at one planning instant.
    fn plan(&mut self, scene: &Scene) -> PlanOutcome;
    /// Forgets per-episode state (previous plan). Caches of structure may be kept.
    fn reset(&mut self) {}
    /// Everything that determines its plans (settings, parameters, the model's or policy's
    /// content hash; never a file path), serialised into the fingerprint of its result rows.
    fn config(&self) -> serde_json::Value;
}
