//! The last-resort fallback of every planner that can fail (the MPCFormer planners, when neither
//! the nominal problem nor the minimal-risk re-solve has a feasible plan or the model query
//! fails; `ns`, when its policy or the scene fails): brake in lane.
//!
//! Longitudinal: decelerate at the planner's fallback deceleration (never below standstill
//! within the step). Lateral: back to the centre of the current lane (the scene's lane table,
//! from the road geometry) with the shared [`LateralController`]; the MPC planners limit its
//! heading and steering to the MPC's ranges (|psi| <= psi_max, |delta| <= min(delta_max,
//! a_lat_max L / v^2)).

use crate::dynamics::{Control, PSI, V, Y};
use crate::mpc::MpcSettings;
use crate::scene::Scene;

use super::lateral::LateralController;

/// Brake in lane for `scene` (which must have an ego): decelerate at `decel_mps2` (> 0) but not
/// below standstill within a step of `dt_s`, steer with `lateral` to the current lane's centre.
pub(crate) fn brake_in_lane(scene: &Scene, decel_mps2: f64, dt_s: f64, lateral: &LateralController) -> Control {
    let x = scene.ego().state;
    let v = x[V].max(0.0);
    let a = (-decel_mps2).max(-v / dt_s).min(0.0);
    // A scene without lanes (one that failed validation) keeps its lateral position.
    Control::new(a, lateral.steer(x[Y], x[PSI], v, scene.ego_lane_centre_y()))
}

/// The MPC planners' fallback: [`brake_in_lane`] at `fallback_decel`, the lateral controller
/// held to the MPC's ranges.
pub(crate) fn mpc_brake_in_lane(scene: &Scene, settings: &MpcSettings) -> Control {
    let v_eff = scene.ego().state[V].max(1.0);
    let wb = settings.geom.wheelbase();
    let delta_bound = settings.delta_max.min(settings.a_lat_max * wb / (v_eff * v_eff));
    let lateral = LateralController { psi_max: settings.psi_max, delta_max: delta_bound, geom: settings.geom, ..LateralController::default() };
    brake_in_lane(scene, settings.fallback_decel, settings.dt(), &lateral)
}
