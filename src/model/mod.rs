//! The social model: what the MPC asks of the encoder-decoder (paper eqs. 23-25, 43).
//!
//! Given the scene and a batch of candidate ego plans (each N controls u = (a, delta_f)), a
//! [`SocialModel`] returns per candidate the data-driven social blocks of eqs. 15-17 over the
//! horizon ([`SocialMatrices`]) and the neighbours' reactions U_surr as M Gaussian modes
//! ([`ReactionMode`]). The planner uses the most probable mode, as the paper does.
//!
//! The output types are laid out like the ONNX model's tensors, batch element by batch
//! element: C `[B,N,7,7,4,4]`, B_ego `[B,N,7,4,2]`, B_surr `[B,N,7,7,4,2]` (see
//! [`SocialMatrices`]), mu and sigma `[B,M,N,6,2]`, prob `[B,M]` (see [`ReactionMode`]).
//!
//! Implementations: [`PhysicsModel`] (all social blocks zero, rule-based reactions: the
//! `mpcformer-physics` ablation) and [`onnx::OnnxSocialModel`] (the learned encoder-decoder).

pub mod onnx;
pub mod physics;
pub mod policy;

pub use physics::{IdmParams, PhysicsModel};

/// Name of the MPCFormer planner with the learned model (the [`onnx`] model's planner name).
pub const MPCFORMER: &str = "mpcformer";
/// Name of the MPCFormer planner with the physics-only model (ablation; [`PhysicsModel`]'s).
pub const MPCFORMER_PHYSICS: &str = "mpcformer-physics";

use crate::dynamics::{Control, SocialMatrices, N_NEIGHBOURS};
use crate::scene::Scene;

/// One Gaussian mode of the neighbours' reactions over the horizon.
///
/// `mu` and `sigma` are `[N][6][2]` row-major (step, neighbour slot 1..=6 at index 0..6,
/// (a, delta_f)), the layout of one `[M]` slice of the ONNX `[B,M,N,6,2]` outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct ReactionMode {
    /// Mean reactions, `[N][6][2]` in (m/s^2, rad).
    pub mu: Vec<f64>,
    /// Standard deviations, `[N][6][2]` in (m/s^2, rad); zero for a deterministic rule.
    pub sigma: Vec<f64>,
    /// Mode probability (0..=1).
    pub prob: f64,
}

impl ReactionMode {
    /// Mean reaction of neighbour slot `slot` (1..=6) at step `k`.
    pub fn mean(&self, k: usize, slot: usize) -> Control {
        let o = (k * N_NEIGHBOURS + slot - 1) * 2;
        Control::new(self.mu[o], self.mu[o + 1])
    }

    /// All mean reactions per step, as the horizon condensing takes them.
    pub(crate) fn means(&self, n: usize) -> Vec<[Control; N_NEIGHBOURS]> {
        (0..n).map(|k| std::array::from_fn(|j| self.mean(k, j + 1))).collect()
    }
}

/// The model's answer for one candidate ego plan.
#[derive(Debug, Clone, PartialEq)]
pub struct SocialPrediction {
    /// Social blocks of eqs. 15-17 over the horizon.
    pub matrices: SocialMatrices,
    /// Reaction modes (at least one).
    pub modes: Vec<ReactionMode>,
}

impl SocialPrediction {
    /// The mode with the highest probability (the paper's choice; ties: the first).
    pub fn most_probable(&self) -> &ReactionMode {
        let mut best = &self.modes[0];
        for m in &self.modes[1..] {
            if m.prob > best.prob {
                best = m;
            }
        }
        best
    }
}

/// A model query that failed (as opposed to a prediction that is merely unhelpful).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A candidate plan has a different length from the others or is empty.
    #[error("candidate plan {candidate} has {got} steps, expected {expected} (> 0, equal for all candidates)")]
    PlanLength { candidate: usize, got: usize, expected: usize },
    /// The scene cannot be used (e.g. no ego).
    #[error("model input: {0}")]
    Scene(#[from] crate::scene::SceneError),
    /// The inference backend failed or returned tensors of the wrong shape.
    #[error("model inference failed: {0}")]
    Inference(String),
    /// The model returned NaN or infinity (the planner falls back).
    #[error("model output `{tensor}` is not finite ({value}) at index {index:?}")]
    NonFinite { tensor: &'static str, index: Vec<usize>, value: f64 },
    /// The model returned a value outside the contract's bounds (models/README.md section 3;
    /// the planner falls back).
    #[error("model output `{tensor}` is outside the contract's bounds ({bound}, models/README.md section 3): {value} at index {index:?}")]
    OutOfBounds { tensor: &'static str, index: Vec<usize>, value: f64, bound: &'static str },
}

/// The encoder-decoder's contract with the planner (paper eq. 25 / 43).
pub trait SocialModel: Send + Sync {
    /// Name of the planner built on this model (`mpcformer` or `mpcformer-physics`).
    fn planner_name(&self) -> &'static str;

    /// What determines its predictions, for a result's fingerprint: the physics model's
    /// parameters, or the learned model file's content hash (never its path).
    fn config(&self) -> serde_json::Value;

    /// Predicts social blocks and reactions for each candidate plan in `plans` (a batch; every
    /// plan has the same N steps of dt = 0.2 s). Returns one prediction per plan, in order.
    fn predict(&self, scene: &Scene, plans: &[Vec<Control>]) -> Result<Vec<SocialPrediction>, ModelError>;
}

/// Checks that all plans are non-empty and of equal length; returns N.
pub(crate) fn check_plans(plans: &[Vec<Control>]) -> Result<usize, ModelError> {
    let expected = plans.first().map_or(0, |p| p.len());
    for (candidate, p) in plans.iter().enumerate() {
        if p.is_empty() || p.len() != expected {
            return Err(ModelError::PlanLength { candidate, got: p.len(), expected });
        }
    }
    Ok(expected)
}
