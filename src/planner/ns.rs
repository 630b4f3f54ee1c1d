//! The NS baseline (paper Section III.B: "Neutrally Socially-aware", a PPO lane-change policy
//! after Ye et al. 2020, [17]): a trained policy ([`OnnxPolicy`], `models/ns_ppo.onnx`, trained
//! by `scripts/model/train_ns.py` on the Gymnasium environment) maps the observation of
//! [`PolicyObservation`] to an action; [`NsAction`] turns the action into (a, delta_f) through
//! the shared [`LateralController`]. The environment applies the same [`NsAction::control`],
//! so the policy drives the same way in training and in sweeps.
//!
//! Adaptations from [17] (which learns when and how to make one lane change on a straight
//! highway): the task here needs three changes to an off-ramp, so the observation adds the
//! route lane's lateral offset and the distance to the ramp; the action is continuous as in
//! [17], but its lateral part is a target offset from the current lane centre that the
//! project's one lane-keeping law follows (so NS, PAS and the MPC fallback steer alike).
//! models/NS_MODEL_CARD.md lists every adaptation.

use super::fallback::brake_in_lane;
use super::lateral::LateralController;
use super::{FallbackReason, PlanOutcome, PlanStats, PlanStatus, Planner, PlannerContext, PlannerError, PlannerOptions};
use crate::dynamics::{Control, SocialNorms};
use crate::model::policy::{OnnxPolicy, PolicyObservation, ACTION_LEN, A_MAX_MPS2, A_MIN_MPS2, OBS_LEN};
use crate::scene::{slot, Scene, MODEL_STEP_S};

/// Name of the planner.
pub const NS: &str = "ns";

/// Deceleration of `ns`'s fallback (m/s^2): braking in lane when the policy or the scene fails.
const NS_FALLBACK_DECEL_MPS2: f64 = 3.0;

/// The registry's builder of `ns`: the trained policy of `opts.ns_policy_file` on the
/// context's observation, governed at the context's desired speed.
pub(crate) fn build(ctx: &PlannerContext, opts: &PlannerOptions) -> Result<Box<dyn Planner>, PlannerError> {
    let policy = OnnxPolicy::load(&opts.ns_policy_file).map_err(|source| PlannerError::Policy { file: opts.ns_policy_file.clone(), source })?;
    Ok(Box::new(NsPlanner::new(policy, ctx)))
}

/// A policy action: both parts in [-1, 1] (see [`crate::model::policy`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NsAction {
    /// Longitudinal part: -1 = [`A_MIN_MPS2`], 0 = no acceleration, +1 = [`A_MAX_MPS2`]
    /// (linear on each side).
    pub accel: f64,
    /// Lateral target from the centre of the ego's lane, in lane widths (+ left, - right).
    pub lateral: f64,
}

impl NsAction {
    /// From the policy's raw output, clipped to [-1, 1] as stable-baselines3's `predict` clips
    /// a Gaussian policy's action to the box.
    pub fn clipped(raw: [f32; ACTION_LEN]) -> Self {
        Self { accel: (raw[0] as f64).clamp(-1.0, 1.0), lateral: (raw[1] as f64).clamp(-1.0, 1.0) }
    }

    /// The acceleration (m/s^2): `accel` times [`A_MAX_MPS2`] above 0, times -[`A_MIN_MPS2`]
    /// below, so that a policy's initial zero mean holds the speed.
    pub(crate) fn accel_mps2(&self) -> f64 {
        if self.accel >= 0.0 {
            self.accel * A_MAX_MPS2
        } else {
            -self.accel * A_MIN_MPS2
        }
    }

    /// The target lateral position (Frenet y, m): the centre of the ego's lane plus `lateral`
    /// of its widths, kept between the centres of the road's outermost lanes (the scene's lane
    /// queries).
    pub(crate) fn target_y_m(&self, scene: &Scene) -> f64 {
        let (lo, hi) = scene.outermost_lane_centres_y();
        (scene.ego_lane_centre_y() + self.lateral * scene.ego_lane_width_m()).clamp(lo, hi.max(lo))
    }

    /// The acceleration (m/s^2) held for one decision of [`MODEL_STEP_S`] at speed `v_mps`:
    /// [`NsAction::accel_mps2`], lowered where it would take the ego above `limit_mps` (the
    /// desired speed, at most the road's speed limit) by the next decision, never below
    /// [`A_MIN_MPS2`]. A speed governor, as the MPC's speed bound and PAS's IDM (v0 the desired
    /// speed) have one: the policy's reward, like [17]'s, does not stop it from speeding, and
    /// the ego is placed by `moveToXY`, so SUMO's limits do not apply to it.
    pub(crate) fn governed_accel_mps2(&self, v_mps: f64, limit_mps: f64) -> f64 {
        self.accel_mps2().min((limit_mps - v_mps) / MODEL_STEP_S).max(A_MIN_MPS2)
    }

    /// The control held until the next decision: the acceleration governed at the desired
    /// speed ([`NsAction::governed_accel_mps2`] at [`crate::scene::RoadFacts::desired_speed_mps`]
    /// of `desired_speed_setting_mps`, m/s, `None` the speed limit: the rule of every planner),
    /// and the steering of `lateral` towards [`NsAction::target_y_m`].
    pub fn control(&self, scene: &Scene, lateral: &LateralController, desired_speed_setting_mps: Option<f64>) -> Control {
        let ego = scene.ego();
        let accel = self.governed_accel_mps2(ego.state[1], scene.road.desired_speed_mps(desired_speed_setting_mps));
        Control::new(accel, lateral.steer(ego.state[2], ego.state[3], ego.state[1], self.target_y_m(scene)))
    }
}

/// The NS planner: the trained policy on [`PolicyObservation`], its action through
/// [`NsAction::control`].
#[derive(Debug)]
pub struct NsPlanner {
    policy: OnnxPolicy,
    observation: PolicyObservation,
    /// The desired-speed setting the governor follows (m/s; `None`: the speed limit), as
    /// [`NsAction::control`] takes it.
    desired_speed_setting_mps: Option<f64>,
    pub lateral: LateralController,
    /// Every observation the planner was given, when recording (tests compare them with the
    /// environment's).
    pub seen: Option<Vec<[f32; OBS_LEN]>>,
}

impl NsPlanner {
    /// The policy on the scenario's observation (`ctx.policy_observation`), governed at its
    /// desired speed (`ctx.desired_speed_setting_mps`).
    pub fn new(policy: OnnxPolicy, ctx: &PlannerContext) -> Self {
        Self {
            policy,
            observation: ctx.policy_observation,
            desired_speed_setting_mps: ctx.desired_speed_setting_mps,
            lateral: LateralController::default(),
            seen: None,
        }
    }

    /// The loaded policy.
    pub fn policy(&self) -> &OnnxPolicy {
        &self.policy
    }

    /// The fallback when the policy or the scene fails: brake in lane (the MPC planners'
    /// fallback law, [`brake_in_lane`], at [`NS_FALLBACK_DECEL_MPS2`]).
    fn fallback(&self, scene: &Scene, reason: FallbackReason) -> PlanOutcome {
        let control = if scene.vehicles[slot::EGO].is_some() {
            brake_in_lane(scene, NS_FALLBACK_DECEL_MPS2, MODEL_STEP_S, &self.lateral)
        } else {
            Control::new(-NS_FALLBACK_DECEL_MPS2, 0.0)
        };
        outcome(control, PlanStatus::Fallback(reason))
    }
}

fn outcome(control: Control, status: PlanStatus) -> PlanOutcome {
    PlanOutcome {
        control,
        status,
        cost: None,
        planned_controls: Vec::new(),
        planned_ego: Vec::new(),
        social_norms: SocialNorms::default(),
        stats: PlanStats::default(),
    }
}

impl Planner for NsPlanner {
    fn config(&self) -> serde_json::Value {
        serde_json::json!({
            "policy_fnv1a": self.policy.content_hash(),
            "observation": self.observation,
            "lateral": self.lateral,
            "desired_speed_setting_mps": self.desired_speed_setting_mps,
        })
    }

    fn name(&self) -> &str {
        NS
    }

    fn plan(&mut self, scene: &Scene) -> PlanOutcome {
        if let Err(e) = scene.validate() {
            return self.fallback(scene, FallbackReason::BadScene(e.to_string()));
        }
        let obs = self.observation.observe(scene);
        if let Some(seen) = self.seen.as_mut() {
            seen.push(obs);
        }
        match self.policy.act(&obs) {
            Ok(a) => {
                let action = NsAction::clipped(a[0]);
                let manoeuvre = format!("policy a = {:.2} m/s^2, lateral target {:+.2} lanes", action.accel_mps2(), action.lateral);
                outcome(action.control(scene, &self.lateral, self.desired_speed_setting_mps), PlanStatus::Solved { manoeuvre })
            }
            Err(e) => self.fallback(scene, FallbackReason::ModelFailed(e.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_ends_map_onto_the_acceleration_range() {
        let lo = NsAction { accel: -1.0, lateral: 0.0 };
        let hi = NsAction { accel: 1.0, lateral: 0.0 };
        assert_eq!(lo.accel_mps2(), A_MIN_MPS2);
        assert_eq!(hi.accel_mps2(), A_MAX_MPS2);
        assert_eq!(NsAction { accel: 0.0, lateral: 0.0 }.accel_mps2(), 0.0);
        assert_eq!(NsAction { accel: -0.5, lateral: 0.0 }.accel_mps2(), 0.5 * A_MIN_MPS2);
        assert_eq!(NsAction::clipped([3.0, -7.0]), NsAction { accel: 1.0, lateral: -1.0 });
    }

    #[test]
    fn the_governor_keeps_the_ego_at_or_below_the_speed_limit() {
        let full = NsAction { accel: 1.0, lateral: 0.0 };
        assert_eq!(full.governed_accel_mps2(20.0, 29.0), A_MAX_MPS2, "far below the limit: as asked");
        let a = full.governed_accel_mps2(28.9, 29.0);
        assert!((28.9 + a * MODEL_STEP_S - 29.0).abs() < 1e-9, "reaches the limit exactly: {a}");
        assert_eq!(full.governed_accel_mps2(29.0, 29.0), 0.0);
        assert!((full.governed_accel_mps2(30.0, 29.0) - -1.0 / MODEL_STEP_S).abs() < 1e-9, "above it: back to the limit");
        assert_eq!(full.governed_accel_mps2(45.0, 29.0), A_MIN_MPS2, "never harder than the action range");
        let brake = NsAction { accel: -0.5, lateral: 0.0 };
        assert_eq!(brake.governed_accel_mps2(20.0, 29.0), 0.5 * A_MIN_MPS2, "braking is never lowered");
    }
}
