//! The PAS baseline (paper: PAssively Socially-aware): IDM car following (Treiber, Hennecke &
//! Helbing 2000) and MOBIL lane changes (Kesting, Treiber & Helbing 2007), passive: it changes
//! lanes towards the exit only when MOBIL's safety and incentive criteria both allow, never
//! forcing a gap. Steering comes from the shared [`LateralController`].
//!
//! MOBIL for a change from lane c to lane t (n = new follower in t, o = old follower in c):
//! safety   ã_n >= -b_safe,
//! incentive ã_ego - a_ego + p (ã_n - a_n + ã_o - a_o) + a_bias > a_th,
//! where ã are IDM accelerations after the change and a_bias favours the lane towards the exit.

use super::lateral::LateralController;
use crate::dynamics::{Control, SocialNorms};
use crate::model::physics::IdmParams;
use crate::scene::{slot, Scene, SceneVehicle};

use super::{PlanOutcome, PlanStats, PlanStatus, Planner, PlannerContext, PlannerError, PlannerOptions};

/// Name of the planner.
pub const PAS: &str = "pas";

/// MOBIL parameters (defaults from Kesting et al. 2007, Table 2, with a route bias).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MobilParams {
    /// Politeness p. Default 0.5.
    pub politeness: f64,
    /// Safe braking limit b_safe (m/s^2, positive). Default 4.
    pub b_safe: f64,
    /// Changing threshold a_th (m/s^2). Default 0.1.
    pub threshold: f64,
    /// Bias towards the lane on the route to the exit (m/s^2). Default 0.3.
    pub route_bias: f64,
}

impl Default for MobilParams {
    fn default() -> Self {
        Self { politeness: 0.5, b_safe: 4.0, threshold: 0.1, route_bias: 0.3 }
    }
}

/// The registry's builder of `pas`: IDM + MOBIL at the context's desired speed.
pub(crate) fn build(ctx: &PlannerContext, _opts: &PlannerOptions) -> Result<Box<dyn Planner>, PlannerError> {
    Ok(Box::new(PasPlanner { desired_speed_mps: ctx.desired_speed_setting_mps, ..PasPlanner::default() }))
}

/// IDM + MOBIL.
#[derive(Debug, Clone, Default)]
pub struct PasPlanner {
    pub idm: IdmParams,
    pub mobil: MobilParams,
    pub lateral: LateralController,
    /// The desired-speed setting (m/s) that IDM's v0 follows through
    /// [`crate::scene::RoadFacts::desired_speed_mps`]; `None`: the road's speed limit.
    pub desired_speed_mps: Option<f64>,
    /// (target, origin) lane centres (Frenet y) while a change is under way.
    target_y: Option<(f64, f64)>,
}

/// Bumper gap (m) and speed of `leader` ahead of `follower`.
fn gap(follower: &SceneVehicle, leader: &SceneVehicle) -> (f64, f64) {
    (leader.state[0] - follower.state[0] - (leader.length_m + follower.length_m) / 2.0, leader.state[1])
}

impl PasPlanner {
    fn accel(&self, me: &SceneVehicle, leader: Option<&SceneVehicle>, v0: f64) -> f64 {
        self.idm.accel(me.state[1], v0, leader.map(|l| gap(me, l)))
    }

    /// MOBIL's safety criterion during a change to the right (`right`) or left: the new rear
    /// vehicle would not have to brake harder than b_safe, and no new neighbour overlaps.
    fn still_safe(&self, scene: &Scene, right: bool) -> bool {
        let (front, rear) = slot::beside(!right);
        let ego = scene.ego();
        let v0 = scene.road.desired_speed_mps(self.desired_speed_mps);
        for n in [scene.vehicles[front].as_ref(), scene.vehicles[rear].as_ref()].into_iter().flatten() {
            if (n.state[0] - ego.state[0]).abs() < (n.length_m + ego.length_m) / 2.0 + 1.0 {
                return false;
            }
        }
        scene.vehicles[rear].as_ref().is_none_or(|n| self.accel(n, Some(ego), v0) >= -self.mobil.b_safe)
    }

    /// MOBIL's verdict for changing into the lane whose neighbours are (front, rear).
    fn mobil_allows(&self, scene: &Scene, front: usize, rear: usize, v0: f64) -> bool {
        let ego = scene.ego();
        let v = &scene.vehicles;
        let (fv, rv) = (v[slot::FV].as_ref(), v[slot::RV].as_ref());
        let (new_front, new_rear) = (v[front].as_ref(), v[rear].as_ref());
        // Physical room first: no overlap with the new neighbours.
        for n in [new_front, new_rear].into_iter().flatten() {
            if (n.state[0] - ego.state[0]).abs() < (n.length_m + ego.length_m) / 2.0 + 1.0 {
                return false;
            }
        }
        let a_ego = self.accel(ego, fv, v0);
        let a_ego_new = self.accel(ego, new_front, v0);
        let (a_n, a_n_new) = match new_rear {
            Some(n) => (self.accel(n, new_front, v0), self.accel(n, Some(ego), v0)),
            None => (0.0, 0.0),
        };
        if a_n_new < -self.mobil.b_safe {
            return false;
        }
        let (a_o, a_o_new) = match rv {
            Some(o) => (self.accel(o, Some(ego), v0), self.accel(o, fv, v0)),
            None => (0.0, 0.0),
        };
        let incentive = a_ego_new - a_ego + self.mobil.politeness * (a_n_new - a_n + a_o_new - a_o) + self.mobil.route_bias;
        incentive > self.mobil.threshold
    }
}

impl Planner for PasPlanner {
    fn config(&self) -> serde_json::Value {
        serde_json::json!({
            "idm": self.idm,
            "mobil": self.mobil,
            "lateral": self.lateral,
            "desired_speed_setting_mps": self.desired_speed_mps,
        })
    }

    fn name(&self) -> &str {
        PAS
    }

    fn reset(&mut self) {
        self.target_y = None;
    }

    fn plan(&mut self, scene: &Scene) -> PlanOutcome {
        let ego = *scene.ego();
        let (y, v, psi) = (ego.state[2], ego.state[1], ego.state[3]);
        // Half the ego's lane: "on" a lane, "across" its line.
        let half_lane = 0.5 * scene.ego_lane_width_m();
        let v0 = scene.road.desired_speed_mps(self.desired_speed_mps);
        let lane_centre = scene.ego_lane_centre_y();
        let want = scene.road.route_lane_y_m - lane_centre;
        let mut manoeuvre = "keep lane";
        if let Some((t, origin)) = self.target_y {
            if (y - t).abs() < 0.3 {
                self.target_y = None;
            } else if (y - origin).abs() < half_lane && !self.still_safe(scene, t < origin) {
                // Not yet across the lane line and the gap has closed: back to the old lane.
                self.target_y = None;
                manoeuvre = "abort lane change";
            } else {
                manoeuvre = "changing lane";
            }
        }
        if self.target_y.is_none() {
            if want.abs() < half_lane {
                // On the route lane (or following it onto the ramp): track it.
                if want.abs() > 0.3 {
                    manoeuvre = "follow route lane";
                }
            } else {
                let left = want > 0.0;
                let (front, rear) = slot::beside(left);
                if scene.has_lane_beside(left) && self.mobil_allows(scene, front, rear, v0) {
                    self.target_y = Some((scene.lane_centre_beside(left), lane_centre));
                    manoeuvre = if left { "change left (MOBIL)" } else { "change right (MOBIL)" };
                }
            }
        }
        let y_target = match self.target_y {
            Some((t, _)) => t,
            None if want.abs() < half_lane => scene.road.route_lane_y_m,
            None => lane_centre,
        };
        let leader = scene.vehicles[slot::FV].as_ref();
        let a = self.accel(&ego, leader, v0);
        let delta = self.lateral.steer(y, psi, v, y_target);
        PlanOutcome {
            control: Control::new(a, delta),
            status: PlanStatus::Solved { manoeuvre: manoeuvre.to_string() },
            cost: None,
            planned_controls: Vec::new(),
            planned_ego: Vec::new(),
            social_norms: SocialNorms::default(),
            stats: PlanStats::default(),
        }
    }
}
