//! The one scene builder: from per-step vehicle states in the corridor frame (live from TraCI
//! in an episode, or from recorded trajectories in a dataset) to the [`Scene`] planners and
//! models see. Training and planning therefore see features computed by the same code.
//!
//! Neighbour slots (paper Fig. 3): the lane of a vehicle is the corridor lane containing its
//! centre (by lateral position, so a vehicle half-way through a lane change counts where its
//! centre is); FV / RV are the nearest vehicles ahead / behind in the ego's lane, LFV / LRV and
//! RFV / RRV the same in the lanes to its left and right, all within `neighbour_range_m` along s.

use std::collections::{HashMap, VecDeque};

use super::{slot, History, Lanes, LocalMap, RoadFacts, Scene, SceneVehicle, F_MAP, F_VEH, MAP_LANES, MAP_POINTS, TH};
use crate::dynamics::N_VEH;
use crate::road::{Corridor, CorridorLane};

/// One vehicle at one simulation step, in the corridor Frenet frame. Positions are of the
/// vehicle's centre (SUMO reports the front bumper; convert first).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub id: String,
    /// m along the corridor.
    pub s: f64,
    /// m, left positive.
    pub y: f64,
    /// m/s.
    pub v: f64,
    /// Heading relative to the corridor tangent (rad).
    pub psi: f64,
    /// m/s^2.
    pub a: f64,
    pub length_m: f64,
    pub width_m: f64,
}

/// A vehicle as SUMO reports it (a TraCI record or an FCD sample), in SUMO's network frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SumoVehicle<'a> {
    pub id: &'a str,
    /// Front-bumper centre, network frame (m).
    pub front_x_m: f64,
    pub front_y_m: f64,
    /// SUMO's navigational angle (degrees clockwise from north).
    pub angle_deg: f64,
    /// m/s.
    pub speed_mps: f64,
    /// m/s^2; a non-finite value (SUMO's "unknown") counts as 0.
    pub accel_mps2: f64,
    pub length_m: f64,
    pub width_m: f64,
}

impl Observation {
    /// The one SUMO -> observation conversion: front bumper to centre and network frame to the
    /// corridor's Frenet frame ([`Corridor::vehicle_frenet`]). Episodes (TraCI records) and
    /// datasets (FCD files) both call it, so training and planning see the same features.
    pub(crate) fn from_sumo(corridor: &Corridor, v: &SumoVehicle<'_>) -> Self {
        let (s, y, psi) = corridor.vehicle_frenet([v.front_x_m, v.front_y_m], v.angle_deg, v.length_m);
        let a = if v.accel_mps2.is_finite() { v.accel_mps2 } else { 0.0 };
        Observation { id: v.id.to_string(), s, y, v: v.speed_mps, psi, a, length_m: v.length_m, width_m: v.width_m }
    }
}

/// Builder settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBuilderSettings {
    /// Neighbours farther than this along s (m) leave their slot empty. Default 100.
    pub neighbour_range_m: f64,
    /// Interval between `push_step` calls (s). Default 0.1 (the SUMO step).
    pub sim_step_s: f64,
}

impl Default for SceneBuilderSettings {
    fn default() -> Self {
        Self { neighbour_range_m: 100.0, sim_step_s: 0.1 }
    }
}

/// Keeps the recent history of every vehicle and builds scenes.
#[derive(Debug, Clone)]
pub struct SceneBuilder<'c> {
    corridor: &'c Corridor,
    settings: SceneBuilderSettings,
    /// Steps between history samples (2 for 0.1 s steps and 0.2 s model steps).
    stride: usize,
    time_s: f64,
    /// Latest observations, in the order pushed.
    latest: Vec<Observation>,
    /// Per vehicle: its observations, newest last, at most `stride * (TH - 1) + 1`.
    tracks: HashMap<String, VecDeque<Observation>>,
}

impl<'c> SceneBuilder<'c> {
    pub fn new(corridor: &'c Corridor, settings: SceneBuilderSettings) -> Self {
        let stride = ((super::MODEL_STEP_S / settings.sim_step_s).round() as usize).max(1);
        Self { corridor, settings, stride, time_s: f64::NAN, latest: Vec::new(), tracks: HashMap::new() }
    }

    /// The corridor scenes are built on.
    pub fn corridor(&self) -> &'c Corridor {
        self.corridor
    }

    /// Time of the latest step (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The latest observations.
    pub fn latest(&self) -> &[Observation] {
        &self.latest
    }

    /// Forgets everything (a new episode).
    pub fn clear(&mut self) {
        self.latest.clear();
        self.tracks.clear();
        self.time_s = f64::NAN;
    }

    /// Records one simulation step of all vehicles present. Vehicles absent from it are
    /// forgotten (they left the network).
    pub fn push_step(&mut self, time_s: f64, vehicles: &[Observation]) {
        self.time_s = time_s;
        self.latest.clear();
        self.latest.extend_from_slice(vehicles);
        let keep = self.stride * (TH - 1) + 1;
        self.tracks.retain(|id, _| vehicles.iter().any(|v| &v.id == id));
        for v in vehicles {
            let track = self.tracks.entry(v.id.clone()).or_default();
            if track.len() == keep {
                track.pop_front();
            }
            track.push_back(v.clone());
        }
    }

    fn observation(&self, id: &str) -> Option<&Observation> {
        self.tracks.get(id).and_then(|t| t.back())
    }

    /// The corridor lane a vehicle is in: the lane containing its centre, else the freeway lane
    /// whose centre is nearest (a vehicle straddling a lane edge or slightly off the road).
    pub fn lane_of(&self, s: f64, y: f64) -> Option<CorridorLane> {
        nearest_lane(self.corridor, s, y)
    }

    /// Slot ids for `ego` at the latest step: [ego, FV, RV, LFV, LRV, RFV, RRV].
    pub(crate) fn assign_slots(&self, ego: &str) -> Option<[Option<String>; N_VEH]> {
        let e = self.observation(ego)?;
        let idx = assign_slots(self.corridor, e, &self.latest, self.settings.neighbour_range_m);
        Some(std::array::from_fn(|i| idx[i].map(|k| self.latest[k].id.clone())))
    }

    /// The scene for `ego` at the latest step; `route_lane_y_m` is the centre of the lane the
    /// route wants (see [`RoadFacts::route_lane_y_m`]). None if `ego` is not present.
    pub fn scene(&self, ego: &str, route_lane_y_m: f64) -> Option<Scene> {
        let slots = self.assign_slots(ego)?;
        Some(self.scene_for_slots(&slots, route_lane_y_m))
    }

    /// The scene with the given slot assignment (slot 0 must be present at the latest step).
    pub(crate) fn scene_for_slots(&self, slots: &[Option<String>; N_VEH], route_lane_y_m: f64) -> Scene {
        let ego_id = slots[slot::EGO].as_deref().expect("slot 0 is the ego");
        let e = self.observation(ego_id).expect("the ego is present").clone();
        let mut vehicles: [Option<SceneVehicle>; N_VEH] = [None; N_VEH];
        let mut history: [History; N_VEH] = [[[0.0; F_VEH]; TH]; N_VEH];
        let mut maps: [LocalMap; N_VEH] = [[[[0.0; F_MAP]; MAP_POINTS]; MAP_LANES]; N_VEH];
        for (i, slot) in slots.iter().enumerate() {
            let Some(id) = slot else { continue };
            let Some(track) = self.tracks.get(id) else { continue };
            let Some(now) = track.back() else { continue };
            let prev = track.len().checked_sub(1 + self.stride).map(|k| &track[k]).unwrap_or(now);
            vehicles[i] = Some(SceneVehicle {
                state: crate::dynamics::State::new(now.s, now.v, now.y, now.psi),
                state_prev: crate::dynamics::State::new(prev.s, prev.v, prev.y, prev.psi),
                length_m: now.length_m,
                width_m: now.width_m,
            });
            for (k, row) in history[i].iter_mut().enumerate() {
                let back = self.stride * (TH - 1 - k);
                if let Some(o) = track.len().checked_sub(1 + back).map(|j| &track[j]) {
                    *row = [o.s - e.s, o.y - e.y, o.v, o.psi, o.a, 1.0];
                }
            }
            if let Some(lane) = nearest_lane(self.corridor, now.s, now.y) {
                maps[i] = self.corridor.local_map(now.s, now.y, lane);
            }
        }
        Scene { time_s: self.time_s, vehicles, history, maps, road: road_facts(self.corridor, e.s, e.y, route_lane_y_m) }
    }
}

/// The lane containing (s, y), else the freeway lane at s whose centre is nearest.
pub(crate) fn nearest_lane(corridor: &Corridor, s: f64, y: f64) -> Option<CorridorLane> {
    if let Some(l) = corridor.lane_at(s, y) {
        return Some(l);
    }
    corridor
        .freeway_lanes()
        .filter_map(|l| corridor.lane_centre_y(l, s).map(|c| (l, (c - y).abs())))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(l, _)| l)
}

/// Indices into `others` for the slots [ego, FV, RV, LFV, LRV, RFV, RRV] (the ego itself is
/// found in `others` by id; slot 0 is None if it is not there).
pub(crate) fn assign_slots(corridor: &Corridor, ego: &Observation, others: &[Observation], range_m: f64) -> [Option<usize>; N_VEH] {
    let mut slots = [None; N_VEH];
    slots[slot::EGO] = others.iter().position(|o| o.id == ego.id);
    let Some(ego_lane) = nearest_lane(corridor, ego.s, ego.y) else { return slots };
    let (left, right) = corridor.neighbours(ego_lane, ego.s);
    // (slot ahead, slot behind) per lane.
    let lanes = [(Some(ego_lane), slot::FV, slot::RV), (left, slot::LFV, slot::LRV), (right, slot::RFV, slot::RRV)];
    let mut best: [f64; N_VEH] = [f64::INFINITY; N_VEH];
    for (k, o) in others.iter().enumerate() {
        if o.id == ego.id {
            continue;
        }
        let ds = o.s - ego.s;
        if ds.abs() > range_m {
            continue;
        }
        let Some(lane) = nearest_lane(corridor, o.s, o.y) else { continue };
        for (l, ahead, behind) in lanes {
            if l == Some(lane) {
                let slot = if ds >= 0.0 { ahead } else { behind };
                if ds.abs() < best[slot] {
                    best[slot] = ds.abs();
                    slots[slot] = Some(k);
                }
            }
        }
    }
    slots
}

/// The road facts at the ego (s, y).
pub fn road_facts(corridor: &Corridor, s: f64, y: f64, route_lane_y_m: f64) -> RoadFacts {
    let width = corridor.lane_width_m();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut speed_limit: f64 = 0.0;
    let mut lanes: Vec<(f64, f64)> = Vec::new();
    for lane in corridor.freeway_lanes() {
        if let Some(c) = corridor.lane_centre_y(lane, s) {
            lanes.push((c, width));
            lo = lo.min(c - width / 2.0);
            hi = hi.max(c + width / 2.0);
            if let Some(sumo) = corridor.sumo_lane_at(lane, s) {
                if let Some((_, l)) = corridor.network().lane(sumo) {
                    speed_limit = speed_limit.max(l.speed_mps);
                }
            }
        }
    }
    if !lo.is_finite() {
        // Off the freeway (on a ramp): the lane the vehicle is in bounds it.
        lo = y - width / 2.0;
        hi = y + width / 2.0;
        let centre = nearest_lane(corridor, s, y).and_then(|l| corridor.lane_centre_y(l, s)).unwrap_or(y);
        lanes.push((centre, width));
    }
    if speed_limit <= 0.0 {
        speed_limit = 30.0;
    }
    RoadFacts { y_right_edge_m: lo, y_left_edge_m: hi, speed_limit_mps: speed_limit, route_lane_y_m, lanes: Lanes::new(&lanes) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::road::us101_corridor_file;

    fn corridor() -> Corridor {
        Corridor::load(&us101_corridor_file()).unwrap()
    }

    fn obs(id: &str, s: f64, lane_y: f64, v: f64) -> Observation {
        Observation { id: id.into(), s, y: lane_y, v, psi: 0.0, a: 0.0, length_m: 4.5, width_m: 1.8 }
    }

    fn y_main(k: u8) -> f64 {
        (k as f64 + 0.5) * 3.66
    }

    #[test]
    fn six_neighbours_go_to_their_slots_and_far_or_two_lanes_away_stay_out() {
        let c = corridor();
        let vs = vec![
            obs("ego", -200.0, y_main(3), 10.0),
            obs("fv", -180.0, y_main(3), 10.0),
            obs("fv_far", -150.0, y_main(3), 10.0),
            obs("rv", -230.0, y_main(3), 10.0),
            obs("lfv", -190.0, y_main(4), 10.0),
            obs("lrv", -205.0, y_main(4) + 0.8, 10.0),
            obs("rfv", -199.0, y_main(2) - 0.5, 10.0),
            obs("rrv", -260.0, y_main(2), 10.0),
            obs("two_right", -195.0, y_main(1), 10.0),
            obs("too_far", -350.0, y_main(2), 10.0),
        ];
        let idx = assign_slots(&c, &vs[0], &vs, 100.0);
        let ids: Vec<Option<&str>> = idx.iter().map(|i| i.map(|k| vs[k].id.as_str())).collect();
        assert_eq!(ids, vec![Some("ego"), Some("fv"), Some("rv"), Some("lfv"), Some("lrv"), Some("rfv"), Some("rrv")]);
    }

    #[test]
    fn leftmost_lane_has_no_left_slots() {
        let c = corridor();
        let vs = vec![obs("ego", -100.0, y_main(4), 10.0), obs("r", -90.0, y_main(3), 10.0)];
        let idx = assign_slots(&c, &vs[0], &vs, 100.0);
        assert_eq!(idx, [Some(0), None, None, None, None, Some(1), None]);
    }

    #[test]
    fn histories_are_sampled_every_0_2_s_relative_to_the_ego_now() {
        let c = corridor();
        let mut b = SceneBuilder::new(&c, SceneBuilderSettings::default());
        // 50 steps of 0.1 s; ego at 10 m/s in lane 3, FV 20 m ahead from step 30 on.
        for k in 0..50 {
            let t = k as f64 * 0.1;
            let mut vs = vec![obs("ego", -300.0 + 10.0 * t, y_main(3), 10.0)];
            if k >= 30 {
                vs.push(obs("fv", -280.0 + 10.0 * t, y_main(3), 10.0));
            }
            b.push_step(t, &vs);
        }
        let sc = b.scene("ego", y_main(0)).unwrap();
        sc.validate().unwrap();
        assert_eq!(sc.mask(), [true, true, false, false, false, false, false]);
        let h = &sc.history[0];
        // Newest row = now: zero offsets; row k is (19 - k) * 0.2 s earlier: -2 m per row.
        assert_eq!(h[TH - 1], [0.0, 0.0, 10.0, 0.0, 0.0, 1.0]);
        assert!((h[TH - 2][0] + 2.0).abs() < 1e-9);
        assert!((h[0][0] + 38.0).abs() < 1e-9);
        // The FV was seen for 20 steps (2 s): 10 history rows valid, the older ones not.
        let fv = &sc.history[1];
        assert_eq!(fv.iter().filter(|r| r[5] == 1.0).count(), 10);
        assert!((fv[TH - 1][0] - 20.0).abs() < 1e-9);
        assert_eq!(fv[0], [0.0; F_VEH]);
        // x_{t-1} is 0.2 s earlier.
        let ego = sc.ego();
        assert!((ego.state[0] - ego.state_prev[0] - 2.0).abs() < 1e-9);
        // Local map of the ego: current lane exists ahead.
        assert_eq!(sc.maps[0][0][0][2], 1.0);
        assert!(sc.road.y_left_edge_m > y_main(4));
        assert!(sc.road.y_right_edge_m <= 0.0 + 1e-9);
        assert!(sc.road.speed_limit_mps > 10.0);
    }

    #[test]
    fn vehicles_that_leave_are_forgotten() {
        let c = corridor();
        let mut b = SceneBuilder::new(&c, SceneBuilderSettings::default());
        b.push_step(0.0, &[obs("a", 0.0, y_main(1), 5.0), obs("b", 10.0, y_main(1), 5.0)]);
        b.push_step(0.1, &[obs("a", 0.5, y_main(1), 5.0)]);
        assert!(b.scene("b", 0.0).is_none());
        assert_eq!(b.assign_slots("a").unwrap()[1], None);
    }
}
