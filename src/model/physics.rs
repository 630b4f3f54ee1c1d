//! The physics-only social model: every social block of eqs. 15-17 is zero, and the neighbours'
//! reactions U_surr come from a transparent rule instead of a network.
//!
//! Reaction rule, per neighbour and step of the horizon, simulated forward with the same
//! discrete dynamics (eq. 13 with zero social blocks) the MPC predicts with:
//! - longitudinal: the Intelligent Driver Model (Treiber, Hennecke, Helbing 2000) towards the
//!   nearest vehicle ahead in its lane, where "ahead in its lane" means larger s and a lateral
//!   offset below half a lane width at that step. The ego counts with its *planned* motion, so a
//!   neighbour brakes for an ego that plans to cut in ahead of it (the leader-follower coupling of
//!   the paper, through U_surr only);
//! - each neighbour's IDM is anchored at what it is seen doing now: its reaction is the change of
//!   its IDM acceleration since the present, a_k = IDM(x_k) - IDM(x_0), so a neighbour whose
//!   situation does not change keeps its speed, exactly like constant velocity, and it reacts
//!   only to what changes ahead of it (a braking leader, an ego plan that cuts in, a leader that
//!   leaves). With the plain IDM (the first version) every neighbour without a visible leader
//!   accelerated towards the 29 m/s speed limit in 10 m/s traffic, and one behind a leader
//!   braked until the IDM's equilibrium gap, which SUMO's and human drivers do not keep: the rule
//!   predicted seven times worse than constant velocity (ADE@5s 5.2 m against 0.7 m on SUMO
//!   data), because the leaders and desired speeds that shape real traffic are mostly outside the
//!   seven slots;
//! - lateral: zero steering (neighbours keep their heading).
//!
//! Deterministic: one mode with probability 1 and zero sigma.

use crate::dynamics::social::{step_social, StackedState};
use crate::dynamics::{Control, SocialMatrices, VehicleGeometry, N_NEIGHBOURS, N_VEH};
use crate::scene::Scene;

use super::{check_plans, ModelError, ReactionMode, SocialModel, SocialPrediction};

/// Intelligent Driver Model parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IdmParams {
    /// Maximum acceleration a (m/s^2). Default 1.5.
    pub a_max: f64,
    /// Comfortable deceleration b (m/s^2). Default 2.0.
    pub b_comf: f64,
    /// Hardest braking a reaction may use (m/s^2, positive). Default 8.0.
    pub b_max: f64,
    /// Desired time gap T (s). Default 1.2.
    pub time_gap_s: f64,
    /// Standstill gap s0 (m). Default 2.0.
    pub min_gap_m: f64,
    /// Acceleration exponent delta. Default 4.
    pub exponent: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        Self { a_max: 1.5, b_comf: 2.0, b_max: 8.0, time_gap_s: 1.2, min_gap_m: 2.0, exponent: 4.0 }
    }
}

impl IdmParams {
    /// IDM acceleration (m/s^2) at speed `v` with desired speed `v0`, and, if there is a leader,
    /// bumper-to-bumper `gap` (m) and the leader's speed `v_lead`. Clamped to [-b_max, a_max].
    pub fn accel(&self, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        self.unclamped(v, v0, leader).clamp(-self.b_max, self.a_max)
    }

    /// The IDM acceleration before the clamp (m/s^2).
    fn unclamped(&self, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v.max(0.0) / v0.max(0.1)).powf(self.exponent);
        let inter = match leader {
            None => 0.0,
            Some((gap, v_lead)) => {
                let s_star = self.min_gap_m + (v * self.time_gap_s + v * (v - v_lead) / (2.0 * (self.a_max * self.b_comf).sqrt())).max(0.0);
                (s_star / gap.max(0.1)).powi(2)
            }
        };
        self.a_max * (free - inter)
    }

    /// The anchored reaction (m/s^2): the change of the IDM acceleration from the present state
    /// (`v_now`, `leader_now`) to the predicted one, clamped to [-b_max, a_max].
    pub fn anchored(&self, v: f64, leader: Option<(f64, f64)>, v_now: f64, leader_now: Option<(f64, f64)>, v0: f64) -> f64 {
        (self.unclamped(v, v0, leader) - self.unclamped(v_now, v0, leader_now)).clamp(-self.b_max, self.a_max)
    }
}

/// The physics-only model (`mpcformer-physics`).
/// Its step is the model step [`crate::scene::MODEL_STEP_S`].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PhysicsModel {
    /// Vehicle geometry used for every vehicle's bicycle model.
    pub geom: VehicleGeometry,
    /// Reaction rule parameters.
    pub idm: IdmParams,
}

impl PhysicsModel {
    /// Reactions (N steps x 6 neighbours) to one ego plan.
    pub fn reactions(&self, scene: &Scene, plan: &[Control]) -> Vec<[Control; N_NEIGHBOURS]> {
        let n = plan.len();
        let mask = scene.mask();
        let social = SocialMatrices::zeros(n);
        // "In its lane": within half a lane width (of the lane it is in) of its y.
        let lanes = &scene.road.lanes;
        let half_lane = |y: f64| 0.5 * lanes.width(lanes.index_of(y));
        let lengths: [f64; N_VEH] = std::array::from_fn(|i| scene.vehicles[i].map_or(0.0, |v| v.length_m));
        let mut x = scene.stacked_state();
        let mut x_prev = scene.stacked_prev_state();
        // The nearest vehicle ahead of i in its lane: (bumper gap m, its speed m/s).
        let leader_of = |x: &StackedState, i: usize| -> Option<(f64, f64)> {
            let (s_i, y_i) = (x[4 * i], x[4 * i + 2]);
            let mut leader: Option<(f64, f64)> = None;
            for j in (0..N_VEH).filter(|&j| mask[j] && j != i) {
                let (s_j, v_j, y_j) = (x[4 * j], x[4 * j + 1], x[4 * j + 2]);
                if s_j <= s_i || (y_j - y_i).abs() >= half_lane(y_i) {
                    continue;
                }
                let gap = s_j - s_i - 0.5 * (lengths[i] + lengths[j]);
                if leader.is_none_or(|(g, _)| gap < g) {
                    leader = Some((gap, v_j));
                }
            }
            leader
        };
        // Each neighbour's present situation, the anchor of its reactions.
        let v0 = scene.road.speed_limit_mps;
        let now: [(f64, Option<(f64, f64)>); N_VEH] = std::array::from_fn(|i| (x[4 * i + 1], leader_of(&x, i)));
        let mut out = Vec::with_capacity(n);
        for (k, u_ego) in plan.iter().enumerate() {
            let mut u_surr = [Control::zeros(); N_NEIGHBOURS];
            for i in (1..N_VEH).filter(|&i| mask[i]) {
                let v_i = x[4 * i + 1];
                let mut a = self.idm.anchored(v_i, leader_of(&x, i), now[i].0, now[i].1, v0);
                // Neighbours stop rather than reverse within the step.
                a = a.max(-v_i.max(0.0) / crate::scene::MODEL_STEP_S);
                u_surr[i - 1] = Control::new(a, 0.0);
            }
            let v_lin: [f64; N_VEH] = std::array::from_fn(|i| x[4 * i + 1]);
            let next = step_social(&self.geom, crate::scene::MODEL_STEP_S, &mask, &v_lin, &x, &x_prev, u_ego, &u_surr, &social, k, true);
            x_prev = x;
            x = next;
            out.push(u_surr);
        }
        out
    }
}

impl SocialModel for PhysicsModel {
    fn planner_name(&self) -> &'static str {
        super::MPCFORMER_PHYSICS
    }

    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "physics": self })
    }

    fn predict(&self, scene: &Scene, plans: &[Vec<Control>]) -> Result<Vec<SocialPrediction>, ModelError> {
        scene.validate()?;
        let n = check_plans(plans)?;
        Ok(plans
            .iter()
            .map(|plan| {
                let reactions = self.reactions(scene, plan);
                let mu: Vec<f64> = reactions.iter().flat_map(|r| r.iter().flat_map(|c| [c[0], c[1]])).collect();
                SocialPrediction { matrices: SocialMatrices::zeros(n), modes: vec![ReactionMode { sigma: vec![0.0; mu.len()], mu, prob: 1.0 }] }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::State;
    use crate::scene::{RoadFacts, SceneVehicle, F_MAP, F_VEH, MAP_LANES, MAP_POINTS, TH};

    fn veh(s: f64, v: f64, y: f64) -> SceneVehicle {
        let st = State::new(s, v, y, 0.0);
        SceneVehicle { state: st, state_prev: st - State::new(v * 0.2, 0.0, 0.0, 0.0), length_m: 5.0, width_m: 1.9 }
    }

    fn scene(vs: [Option<SceneVehicle>; N_VEH]) -> Scene {
        Scene {
            time_s: 0.0,
            vehicles: vs,
            history: [[[0.0; F_VEH]; TH]; N_VEH],
            maps: [[[[0.0; F_MAP]; MAP_POINTS]; MAP_LANES]; N_VEH],
            road: RoadFacts {
                y_right_edge_m: 0.0,
                y_left_edge_m: 18.3,
                speed_limit_mps: 30.0,
                route_lane_y_m: 5.49,
                lanes: crate::scene::Lanes::uniform(0.0, 3.66, 5),
            },
        }
    }

    #[test]
    fn idm_free_road_and_standstill_gap() {
        let p = IdmParams::default();
        assert!((p.accel(0.0, 30.0, None) - 1.5).abs() < 1e-12);
        assert!(p.accel(30.0, 30.0, None).abs() < 1e-12);
        // Stopped behind a stopped leader at s0: balanced (a = 0); at s0 / 2: a_max (1 - 4).
        assert!(p.accel(0.0, 30.0, Some((2.0, 0.0))).abs() < 1e-12);
        assert!((p.accel(0.0, 30.0, Some((1.0, 0.0))) + 4.5).abs() < 1e-12);
    }

    /// The rear vehicle brakes for an ego that plans to decelerate in front of it, and does not
    /// when the ego plans to speed away: the reaction depends on the candidate plan.
    #[test]
    fn rear_vehicle_reacts_to_the_planned_ego_motion() {
        let s = scene([Some(veh(50.0, 25.0, 5.49)), None, Some(veh(25.0, 25.0, 5.49)), None, None, None, None]);
        let m = PhysicsModel::default();
        let brake = vec![Control::new(-3.0, 0.0); 10];
        let go = vec![Control::new(2.0, 0.0); 10];
        let out = m.predict(&s, &[brake, go]).unwrap();
        let a_rv_brake = out[0].most_probable().mean(9, 2)[0];
        let a_rv_go = out[1].most_probable().mean(9, 2)[0];
        assert!(a_rv_brake < -1.0, "RV should brake, got {a_rv_brake}");
        assert!(a_rv_go > a_rv_brake + 1.0);
        assert!(out[0].matrices.is_physics_only(&s.mask()));
        // FV slot is empty: its reaction stays zero.
        assert_eq!(out[0].most_probable().mean(3, 1), Control::zeros());
    }

    #[test]
    fn unequal_plans_are_rejected() {
        let s = scene([Some(veh(0.0, 20.0, 5.49)), None, None, None, None, None, None]);
        let e = PhysicsModel::default().predict(&s, &[vec![Control::zeros(); 3], vec![Control::zeros(); 2]]);
        assert_eq!(e.unwrap_err(), ModelError::PlanLength { candidate: 1, got: 2, expected: 3 });
    }
}
