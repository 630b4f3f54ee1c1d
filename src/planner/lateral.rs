//! The shared lateral controller: turns a target lane centre into a steering angle, for
//! planners that decide lanes rather than steering (PAS, NS). MPCFormer steers directly.
//!
//! Heading reference psi_ref = atan((y_target - y) / L_ahead), limited to +-psi_max, with the
//! look-ahead L_ahead = max(v * t_ahead, min_ahead); the steering then closes the heading error
//! in `tau_s` through the kinematic bicycle, psi' = v / (l_f + l_r) * tan(delta), limited to
//! +-delta_max.

use crate::dynamics::VehicleGeometry;

/// Lateral controller gains.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LateralController {
    /// Look-ahead time (s). Default 2.0.
    pub t_ahead_s: f64,
    /// Shortest look-ahead (m). Default 8.
    pub min_ahead_m: f64,
    /// Heading limit (rad). Default 0.12 (the MPC's heading range).
    pub psi_max: f64,
    /// Heading error time constant (s). Default 0.5.
    pub tau_s: f64,
    /// Steering limit (rad). Default 0.3.
    pub delta_max: f64,
    pub geom: VehicleGeometry,
}

impl Default for LateralController {
    fn default() -> Self {
        Self { t_ahead_s: 2.0, min_ahead_m: 8.0, psi_max: 0.12, tau_s: 0.5, delta_max: 0.3, geom: VehicleGeometry::default() }
    }
}

impl LateralController {
    /// Steering angle (rad) towards `y_target` from lateral position `y` (m), heading `psi`
    /// (rad) at speed `v` (m/s).
    pub(crate) fn steer(&self, y: f64, psi: f64, v: f64, y_target: f64) -> f64 {
        let ahead = (v * self.t_ahead_s).max(self.min_ahead_m);
        let psi_ref = ((y_target - y) / ahead).atan().clamp(-self.psi_max, self.psi_max);
        let psi_rate = (psi_ref - psi) / self.tau_s;
        let v_eff = v.max(1.0);
        (psi_rate * self.geom.wheelbase() / v_eff).atan().clamp(-self.delta_max, self.delta_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{bicycle, Control, State};

    #[test]
    fn converges_to_the_target_lane_without_overshoot_beyond_a_decimetre() {
        let c = LateralController::default();
        let geom = VehicleGeometry::default();
        let mut x = State::new(0.0, 15.0, 0.0, 0.0);
        let target = -3.66;
        let mut min_y: f64 = 0.0;
        for _ in 0..100 {
            let delta = c.steer(x[2], x[3], x[1], target);
            x = bicycle::step(&geom, &x, &Control::new(0.0, delta), 0.1);
            min_y = min_y.min(x[2]);
        }
        assert!((x[2] - target).abs() < 0.05, "y = {}", x[2]);
        assert!(min_y > target - 0.1, "overshoot to {min_y}");
        assert!(x[3].abs() < 0.01);
    }
}
