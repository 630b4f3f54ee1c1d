//! The observation planners and social models see at one planning instant: the ego and its six
//! neighbour slots in the corridor Frenet frame, their histories, local maps, and the road facts
//! the MPC needs. A plain data type: [`builder`] fills it (live from TraCI or
//! from recorded trajectories), planners and models only read it.
//!
//! Conventions (project-wide): slot order 0 ego, 1 FV, 2 RV, 3 LFV, 4 LRV, 5 RFV, 6 RRV; an
//! empty slot is `None` (the mask), never a fake far-away car; states x = (s, v, y, psi) in
//! (m, m/s, m, rad) with y positive to the left, y = 0 on the right edge of the rightmost main lane.

pub mod builder;
pub mod synthetic;

pub use builder::{Observation, SceneBuilder, SceneBuilderSettings, SumoVehicle};

use crate::dynamics::{StackedState, State, N_VEH};

/// The model step (s): the interval of histories and of x_{t-1}, the step of the social model's
/// horizon and of the MPC (the paper's 0.2 s). An episode's planning interval must equal it.
pub(crate) const MODEL_STEP_S: f64 = 0.2;
/// History length Th (steps of [`MODEL_STEP_S`], ending at the current time).
pub const TH: usize = 20;
/// Trajectory features per history step (f_veh).
pub const F_VEH: usize = 6;
/// The local map and its sizes are the road's ([`crate::road::LocalMap`]), which computes it.
pub use crate::road::{LocalMap, F_MAP, MAP_LANES, MAP_POINTS};

/// Slot names in the fixed vehicle order.
pub const SLOT_NAMES: [&str; N_VEH] = ["EAV", "FV", "RV", "LFV", "LRV", "RFV", "RRV"];
/// The slots of a scene by meaning (indices of [`Scene::vehicles`], order of [`SLOT_NAMES`]):
/// the ego, its leader and follower in its lane, and the leaders and followers in the lanes to
/// its left and right (paper Fig. 3).
pub mod slot {
    /// The ego's slot: its index in the stacked state of the dynamics.
    pub const EGO: usize = crate::dynamics::EGO;
    pub const FV: usize = 1;
    pub const RV: usize = 2;
    pub const LFV: usize = 3;
    pub const LRV: usize = 4;
    pub const RFV: usize = 5;
    pub const RRV: usize = 6;

    /// The (front, rear) slots of the lane beside the ego on its left (`left`) or right.
    pub const fn beside(left: bool) -> (usize, usize) {
        if left {
            (LFV, LRV)
        } else {
            (RFV, RRV)
        }
    }
}

/// Lanes of a local map ([`LocalMap`]'s first index) by meaning.
mod map_lane {
    pub const CURRENT: usize = 0;
    pub const LEFT: usize = 1;
    pub const RIGHT: usize = 2;
}
/// Features of a local-map waypoint by meaning.
mod map_feature {
    pub const DY: usize = 1;
    pub const EXISTS: usize = 2;
}

/// History of one vehicle, [TH][F_VEH]: per step (oldest first, last = now)
/// [s - s_ego_now (m), y - y_ego_now (m), v (m/s), psi (rad), a (m/s^2), valid (0/1)].
pub type History = [[f64; F_VEH]; TH];

/// One present vehicle at the planning instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneVehicle {
    /// Current state x_t = (s, v, y, psi).
    pub state: State,
    /// State one model step (0.2 s) earlier, x_{t-1}, needed by eq. 13's C (X_t - X_{t-1})
    /// term. A vehicle seen for the first time uses its current state (zero increment).
    pub state_prev: State,
    /// Vehicle length (m).
    pub length_m: f64,
    /// Vehicle width (m).
    pub width_m: f64,
}

/// Most lanes [`Lanes`] holds.
pub(crate) const MAX_LANES: usize = 8;

/// The lanes of the road's cross-section at the ego, right to left, from the road geometry:
/// the one lane model of the MPC (candidate lanes, targets, the fallback's lane). Indices are
/// relative (0 = the rightmost lane held); beyond the outermost lanes they continue as virtual
/// lanes of the outermost lane's width, so a route lane off the table (the off-ramp before it
/// begins) still has a direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lanes {
    centre_y_m: [f64; MAX_LANES],
    width_m: [f64; MAX_LANES],
    count: usize,
}

impl Lanes {
    /// Lanes from (centre y, width) pairs in any order (sorted right to left; beyond
    /// [`MAX_LANES`] the leftmost are dropped).
    pub fn new(lanes: &[(f64, f64)]) -> Self {
        let mut sorted: Vec<(f64, f64)> = lanes.to_vec();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out = Self { centre_y_m: [0.0; MAX_LANES], width_m: [0.0; MAX_LANES], count: sorted.len().min(MAX_LANES) };
        for (k, (c, w)) in sorted.into_iter().take(MAX_LANES).enumerate() {
            out.centre_y_m[k] = c;
            out.width_m[k] = w;
        }
        out
    }

    /// `count` adjacent lanes of width `width_m`, the first with its right edge at `y_right_m`.
    pub fn uniform(y_right_m: f64, width_m: f64, count: usize) -> Self {
        let lanes: Vec<(f64, f64)> = (0..count).map(|k| (y_right_m + (k as f64 + 0.5) * width_m, width_m)).collect();
        Self::new(&lanes)
    }

    /// Lanes held.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True when no lane is held (a scene that fails [`Scene::validate`]).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The index of the lane containing lateral position `y` (m; a lane holds [right edge, left
    /// edge)); right of the rightmost lane negative, left of the leftmost beyond `len() - 1`,
    /// counting virtual lanes of the outermost width; between two lanes the nearer one.
    pub(crate) fn index_of(&self, y: f64) -> i32 {
        let n = self.count;
        if n == 0 {
            return 0;
        }
        let right = self.centre_y_m[0] - 0.5 * self.width_m[0];
        if y < right {
            return -(((right - y) / self.width_m[0]).ceil() as i32);
        }
        let left = self.centre_y_m[n - 1] + 0.5 * self.width_m[n - 1];
        if y >= left {
            return (n - 1) as i32 + ((y - left) / self.width_m[n - 1]).floor() as i32 + 1;
        }
        (0..n)
            .find(|&k| y >= self.centre_y_m[k] - 0.5 * self.width_m[k] && y < self.centre_y_m[k] + 0.5 * self.width_m[k])
            .unwrap_or_else(|| (0..n).min_by(|&a, &b| (self.centre_y_m[a] - y).abs().total_cmp(&(self.centre_y_m[b] - y).abs())).expect("n > 0"))
            as i32
    }

    /// The centre y of lane `k` (m), virtual lanes included (see [`Self::index_of`]).
    pub(crate) fn centre_y(&self, k: i32) -> f64 {
        let n = self.count as i32;
        if n == 0 {
            return 0.0;
        }
        if k < 0 {
            self.centre_y_m[0] + f64::from(k) * self.width_m[0]
        } else if k >= n {
            let last = (n - 1) as usize;
            self.centre_y_m[last] + f64::from(k - n + 1) * self.width_m[last]
        } else {
            self.centre_y_m[k as usize]
        }
    }
}

/// Road facts at the ego that the MPC constrains against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadFacts {
    /// Lateral position of the right edge of the drivable road at the ego (m, Frenet y).
    pub y_right_edge_m: f64,
    /// Lateral position of the left edge of the drivable road at the ego (m, Frenet y).
    pub y_left_edge_m: f64,
    /// Speed limit (m/s); the MPC's upper speed bound and the default desired speed.
    pub speed_limit_mps: f64,
    /// Centre (Frenet y, m) of the lane the route wants the ego in: the off-ramp route lane, or
    /// the current lane once the ego is on it. The planner heads for the adjacent lane towards it.
    pub route_lane_y_m: f64,
    /// Lane width (m), 3.66 on the study corridor.
    pub lane_width_m: f64,
    /// The lanes at the ego (from the road geometry).
    pub lanes: Lanes,
}

impl Scene {
    /// The centre y (m) of the lane the ego is in, as its local map has it (the corridor lane
    /// SUMO has the ego in; during a lane change it switches when SUMO moves the ego).
    pub fn ego_lane_centre_y(&self) -> f64 {
        self.ego().state[crate::dynamics::Y] + self.maps[slot::EGO][map_lane::CURRENT][0][map_feature::DY]
    }

    /// Whether the ego's local map has a lane beside it on its left (`left`) or right, here.
    pub fn has_lane_beside(&self, left: bool) -> bool {
        let lane = if left { map_lane::LEFT } else { map_lane::RIGHT };
        self.maps[slot::EGO][lane][0][map_feature::EXISTS] > 0.5
    }
}

impl RoadFacts {
    /// The ego's desired speed here (m/s): `setting_mps` (the scenario's
    /// `ego_desired_speed_mps`) capped at the speed limit, or the limit when none is set. The one
    /// rule of every planner (PAS's IDM v0, the MPC's v_des) and of the Gymnasium reward.
    pub fn desired_speed_mps(&self, setting_mps: Option<f64>) -> f64 {
        setting_mps.map_or(self.speed_limit_mps, |v| v.min(self.speed_limit_mps))
    }
}

/// The scene at one planning instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Simulation time (s) of the observation.
    pub time_s: f64,
    /// Present vehicles per slot (slot 0, the ego, must be present); `None` = empty slot.
    pub vehicles: [Option<SceneVehicle>; N_VEH],
    /// Histories per slot (all zero with valid = 0 for empty slots).
    pub history: [History; N_VEH],
    /// Local maps per slot (all zero for empty slots).
    pub maps: [LocalMap; N_VEH],
    /// Road facts at the ego.
    pub road: RoadFacts,
}

/// A scene that cannot be planned on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// Slot 0 is empty.
    #[error("scene at t = {time_s} s has no ego (slot 0 is empty)")]
    NoEgo { time_s: f64 },
    /// A state or dimension is NaN/infinite or a dimension is not positive.
    #[error("scene at t = {time_s} s: slot {slot} ({name}) has a non-finite state or a bad size ({what})")]
    BadVehicle { time_s: f64, slot: usize, name: &'static str, what: &'static str },
    /// The road facts are inconsistent.
    #[error("scene at t = {time_s} s: bad road facts: {what}")]
    BadRoad { time_s: f64, what: &'static str },
}

impl Scene {
    /// The mask: which slots hold a vehicle.
    pub fn mask(&self) -> [bool; N_VEH] {
        std::array::from_fn(|i| self.vehicles[i].is_some())
    }

    /// The ego (slot 0). Panics if absent; call [`Scene::validate`] first.
    pub fn ego(&self) -> &SceneVehicle {
        self.vehicles[0].as_ref().expect("scene without ego; validate() first")
    }

    /// Stacked current state X_t (eq. 10); entries of empty slots are zero.
    pub(crate) fn stacked_state(&self) -> StackedState {
        self.stacked(|v| v.state)
    }

    /// Stacked previous state X_{t-1}; entries of empty slots are zero.
    pub(crate) fn stacked_prev_state(&self) -> StackedState {
        self.stacked(|v| v.state_prev)
    }

    fn stacked(&self, f: impl Fn(&SceneVehicle) -> State) -> StackedState {
        let mut x = StackedState::zeros();
        for (i, v) in self.vehicles.iter().enumerate() {
            if let Some(v) = v {
                x.fixed_rows_mut::<4>(4 * i).copy_from(&f(v));
            }
        }
        x
    }

    /// Checks the invariants planners rely on.
    pub fn validate(&self) -> Result<(), SceneError> {
        let time_s = self.time_s;
        if self.vehicles[0].is_none() {
            return Err(SceneError::NoEgo { time_s });
        }
        for (slot, v) in self.vehicles.iter().enumerate() {
            let Some(v) = v else { continue };
            let bad = |what| SceneError::BadVehicle { time_s, slot, name: SLOT_NAMES[slot], what };
            if !v.state.iter().chain(v.state_prev.iter()).all(|x| x.is_finite()) {
                return Err(bad("state"));
            }
            if !(v.length_m > 0.0 && v.width_m > 0.0 && v.length_m.is_finite() && v.width_m.is_finite()) {
                return Err(bad("length/width"));
            }
        }
        let r = &self.road;
        if !(r.y_right_edge_m < r.y_left_edge_m) {
            return Err(SceneError::BadRoad { time_s, what: "right edge must lie right of (below) the left edge" });
        }
        if !(r.speed_limit_mps > 0.0 && r.lane_width_m > 0.0 && r.route_lane_y_m.is_finite()) {
            return Err(SceneError::BadRoad { time_s, what: "speed limit, lane width and route lane must be finite and positive" });
        }
        let l = &r.lanes;
        if l.is_empty() || !(0..l.len()).all(|k| l.centre_y_m[k].is_finite() && l.width_m[k] > 0.0 && l.width_m[k].is_finite()) {
            return Err(SceneError::BadRoad { time_s, what: "the lane table must hold at least one lane with a finite centre and a positive width" });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_desired_speed_is_the_setting_capped_at_the_limit_or_the_limit() {
        let road = RoadFacts { speed_limit_mps: 29.0, ..ego_only().road };
        assert_eq!(road.desired_speed_mps(Some(15.0)), 15.0);
        assert_eq!(road.desired_speed_mps(Some(35.0)), 29.0);
        assert_eq!(road.desired_speed_mps(None), 29.0);
    }

    fn ego_only() -> Scene {
        let v = SceneVehicle { state: State::new(10.0, 20.0, 5.49, 0.0), state_prev: State::new(6.0, 20.0, 5.49, 0.0), length_m: 4.8, width_m: 1.9 };
        Scene {
            time_s: 1.0,
            vehicles: [Some(v), None, None, None, None, None, None],
            history: [[[0.0; F_VEH]; TH]; N_VEH],
            maps: [[[[0.0; F_MAP]; MAP_POINTS]; MAP_LANES]; N_VEH],
            road: RoadFacts {
                y_right_edge_m: 0.0,
                y_left_edge_m: 18.3,
                speed_limit_mps: 29.0,
                route_lane_y_m: 1.83,
                lane_width_m: 3.66,
                lanes: Lanes::uniform(0.0, 3.66, 5),
            },
        }
    }

    #[test]
    fn validate_names_the_bad_slot() {
        let mut s = ego_only();
        assert!(s.validate().is_ok());
        let mut fv = *s.ego();
        fv.state[1] = f64::NAN;
        s.vehicles[1] = Some(fv);
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("slot 1 (FV)") && e.contains("state"), "{e}");
        s.vehicles[0] = None;
        assert!(matches!(s.validate(), Err(SceneError::NoEgo { .. })));
    }

    #[test]
    fn stacked_state_puts_slots_in_order() {
        let s = ego_only();
        let x = s.stacked_state();
        assert_eq!(x[0], 10.0);
        assert_eq!(x[2], 5.49);
        assert!(x.rows(4, 24).iter().all(|v| *v == 0.0));
        assert_eq!(s.mask(), [true, false, false, false, false, false, false]);
        assert_eq!(s.stacked_prev_state()[0], 6.0);
    }
}
