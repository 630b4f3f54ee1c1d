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

    /// The width of lane `k` (m), virtual lanes included (the outermost lane's beyond it).
    pub(crate) fn width(&self, k: i32) -> f64 {
        match self.count {
            0 => 0.0,
            n => self.width_m[k.clamp(0, n as i32 - 1) as usize],
        }
    }

    /// The index of the rightmost and of the leftmost lane held (`(0, len() - 1)`).
    pub(crate) fn outermost(&self) -> (i32, i32) {
        (0, self.count.max(1) as i32 - 1)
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
    /// The lanes at the ego (from the road geometry): every lane question of planners and
    /// models goes through them ([`Scene`]'s lane queries, [`Lanes`]).
    pub lanes: Lanes,
}

/// The ego's lanes, from the lane table [`RoadFacts::lanes`] (the road geometry at the ego), the
/// one lane model of every planner: a lane is [right edge, left edge) of the table, so the ego
/// is in the next lane once its centre crosses the lane line.
impl Scene {
    /// The index (in [`RoadFacts::lanes`]) of the lane the ego is in; beyond the outermost lanes
    /// a virtual one (see [`Lanes::index_of`]).
    pub fn ego_lane(&self) -> i32 {
        self.road.lanes.index_of(self.ego().state[crate::dynamics::Y])
    }

    /// The centre y (m) of the lane the ego is in (its own y in a scene without lanes).
    pub fn ego_lane_centre_y(&self) -> f64 {
        if self.road.lanes.is_empty() {
            return self.ego().state[crate::dynamics::Y];
        }
        self.road.lanes.centre_y(self.ego_lane())
    }

    /// The width (m) of the lane the ego is in.
    pub fn ego_lane_width_m(&self) -> f64 {
        self.road.lanes.width(self.ego_lane())
    }

    /// Whether the road has a lane beside the ego's on its left (`left`) or right, here.
    pub fn has_lane_beside(&self, left: bool) -> bool {
        let (right_most, left_most) = self.road.lanes.outermost();
        let k = self.ego_lane() + if left { 1 } else { -1 };
        !self.road.lanes.is_empty() && (right_most..=left_most).contains(&k)
    }

    /// The centre y (m) of the lane beside the ego's on its left (`left`) or right (a virtual
    /// lane's where the road has none: check [`Self::has_lane_beside`]).
    pub fn lane_centre_beside(&self, left: bool) -> f64 {
        self.road.lanes.centre_y(self.ego_lane() + if left { 1 } else { -1 })
    }

    /// The centre y (m) of the rightmost and of the leftmost lane of the road here.
    pub fn outermost_lane_centres_y(&self) -> (f64, f64) {
        let (r, l) = self.road.lanes.outermost();
        (self.road.lanes.centre_y(r), self.road.lanes.centre_y(l))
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
        self.vehicles[slot::EGO].as_ref().expect("scene without ego; validate() first")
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
        if self.vehicles[slot::EGO].is_none() {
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
        if !(r.speed_limit_mps > 0.0 && r.route_lane_y_m.is_finite()) {
            return Err(SceneError::BadRoad { time_s, what: "the speed limit must be positive and the route lane finite" });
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

    #[test]
    fn the_lane_queries_read_the_lane_table() {
        let mut s = ego_only(); // five lanes of 3.66 m from y = 0, the ego at y = 5.49 (lane 1)
        assert_eq!((s.ego_lane(), s.ego_lane_centre_y(), s.ego_lane_width_m()), (1, 5.49, 3.66));
        assert!(s.has_lane_beside(true) && s.has_lane_beside(false));
        assert!((s.lane_centre_beside(true) - 9.15).abs() < 1e-12 && (s.lane_centre_beside(false) - 1.83).abs() < 1e-12);
        assert_eq!(s.outermost_lane_centres_y(), (1.83, 4.5 * 3.66));
        // Across the lane line the ego is in the next lane: no lane to the right of lane 0.
        s.vehicles[slot::EGO].as_mut().unwrap().state[crate::dynamics::Y] = 3.6;
        assert_eq!((s.ego_lane(), s.ego_lane_centre_y()), (0, 1.83));
        assert!(!s.has_lane_beside(false) && s.has_lane_beside(true));
        // Lanes of other widths: each query answers with the lane's own.
        s.road.lanes = Lanes::new(&[(1.5, 3.0), (4.75, 3.5)]);
        assert_eq!((s.ego_lane(), s.ego_lane_width_m(), s.has_lane_beside(true)), (1, 3.5, false));
    }
}
