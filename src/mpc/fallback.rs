//! The safe fallback used when no candidate QP is feasible (or the model query fails): brake
//! in lane.
//!
//! Longitudinal: decelerate at `fallback_decel` (never below standstill within the step).
//! Lateral: steer back to the centre of the current lane with a heading-reference law,
//! psi_cmd = clamp(-k_y (y - y_lane), +-psi_max) with k_y = 0.15 rad/m, and delta = clamp(L (psi_cmd - psi) / (v T), +-delta_bound(v)) with T = 0.6 s,
//! delta_bound(v) = min(delta_max, a_lat_max L / v^2), the same steering range the MPC uses.

use crate::dynamics::{Control, PSI, V, Y};
use crate::scene::Scene;

use super::settings::MpcSettings;

/// The fallback control for `scene`.
pub fn brake_in_lane(scene: &Scene, settings: &MpcSettings) -> Control {
    let x = scene.ego().state;
    let v = x[V].max(0.0);
    let a = (-settings.fallback_decel).max(-v / settings.dt).min(0.0);
    let w = scene.road.lane_width_m;
    let y_lane = ((x[Y] / w).floor() + 0.5) * w;
    let psi_cmd = (-0.15 * (x[Y] - y_lane)).clamp(-settings.psi_max, settings.psi_max);
    let wb = settings.geom.wheelbase();
    let v_eff = v.max(1.0);
    let d_b = settings.delta_max.min(settings.a_lat_max * wb / (v_eff * v_eff));
    let delta = (wb * (psi_cmd - x[PSI]) / (v_eff * 0.6)).clamp(-d_b, d_b);
    Control::new(a, delta)
}
