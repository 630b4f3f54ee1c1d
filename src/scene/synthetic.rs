//! Seeded synthetic scenes for the planner benchmarks (`bench plan`, `bench mpc-gap`) and the
//! solver tests, next to the scenes recorded from SUMO ([`crate::bench::recorded`]). The
//! documented sampler: a straight stretch of the study corridor (5 main lanes of 3.66 m,
//! y = 0 on the right edge of the rightmost main lane, an auxiliary lane at y < 0 in half of the
//! scenes), the ego in one of main lanes 0-3 at 15-28 m/s, and dense traffic around it: each
//! neighbour slot whose lane exists is filled with probability 0.8, same-lane leaders/followers
//! 8-45 m (centre to centre) away, side-lane vehicles 0-40 m ahead (LFV, RFV) or behind (LRV,
//! RRV), speeds within +-5 m/s of the ego, lateral jitter N(0, 0.25 m) around the lane centre.
//! The route lane is the lane to the right of the ego (towards the off-ramp) with probability
//! 0.6, else the ego's own lane. Histories are constant-velocity back-extrapolations, maps are
//! the straight corridor's lanes.

use crate::dynamics::{State, N_VEH, S, V, Y};
use crate::rng::Rng;
use crate::scene::{Lanes, LocalMap, RoadFacts, Scene, SceneVehicle, F_MAP, F_VEH, MAP_LANES, MAP_POINTS, TH};

/// Lane width of the corridor (m).
pub const LANE_W: f64 = 3.66;
/// Speed limit used by the sampler (m/s, 65 mph).
pub const SPEED_LIMIT: f64 = 29.0;

/// Centre y of lane index `lane` (-1 = auxiliary, 0..=4 main).
pub fn lane_centre(lane: i32) -> f64 {
    (f64::from(lane) + 0.5) * LANE_W
}

/// A 4.8 m x 1.9 m car at (s, v, y) with zero heading; x_{t-1} by constant velocity.
pub fn car(s: f64, v: f64, y: f64) -> SceneVehicle {
    let state = State::new(s, v, y, 0.0);
    SceneVehicle { state, state_prev: State::new(s - 0.2 * v, v, y, 0.0), length_m: 4.8, width_m: 1.9 }
}

/// A straight-corridor scene from the vehicles (slot order) with histories and maps filled
/// consistently. `aux_lane`: whether the auxiliary lane (y in [-3.66, 0]) exists.
pub fn corridor_scene(vehicles: [Option<SceneVehicle>; N_VEH], route_lane_y_m: f64, aux_lane: bool) -> Scene {
    let ego = vehicles[0].expect("ego");
    let lowest = if aux_lane { -1 } else { 0 };
    let mut history = [[[0.0; F_VEH]; TH]; N_VEH];
    let mut maps: [LocalMap; N_VEH] = [[[[0.0; F_MAP]; MAP_POINTS]; MAP_LANES]; N_VEH];
    for (i, v) in vehicles.iter().enumerate() {
        let Some(v) = v else { continue };
        for (h, row) in history[i].iter_mut().enumerate() {
            let back = (TH - 1 - h) as f64 * 0.2;
            let s = v.state[S] - v.state[V] * back;
            *row = [s - ego.state[S], v.state[Y] - ego.state[Y], v.state[V], v.state[3], 0.0, 1.0];
        }
        let lane = (v.state[Y] / LANE_W).floor() as i32;
        for (li, off) in [0, 1, -1].into_iter().enumerate() {
            let l = lane + off;
            let exists = l >= lowest && l <= 4;
            for p in 0..MAP_POINTS {
                maps[i][li][p] = if exists {
                    [10.0 * p as f64, lane_centre(l) - v.state[Y], 1.0, 200.0, if l == lowest { 1.0 } else { 0.0 }]
                } else {
                    [10.0 * p as f64, 0.0, 0.0, 0.0, 0.0]
                };
            }
        }
    }
    Scene {
        time_s: 0.0,
        vehicles,
        history,
        maps,
        road: RoadFacts {
            y_right_edge_m: if aux_lane { -LANE_W } else { 0.0 },
            y_left_edge_m: 5.0 * LANE_W,
            speed_limit_mps: SPEED_LIMIT,
            route_lane_y_m,
            lanes: if aux_lane { Lanes::uniform(-LANE_W, LANE_W, 6) } else { Lanes::uniform(0.0, LANE_W, 5) },
        },
    }
}

/// The seeded dense-traffic sampler of the module docs.
#[derive(Debug, Clone)]
pub struct SceneSampler {
    rng: Rng,
}

impl SceneSampler {
    /// A sampler with `seed` (same seed, same scenes).
    pub fn new(seed: u64) -> Self {
        Self { rng: Rng::from_state(seed) }
    }

    /// The next scene.
    pub fn sample(&mut self) -> Scene {
        let r = &mut self.rng;
        let aux = r.uniform() < 0.5;
        let lane0 = (r.uniform() * 4.0).floor() as i32;
        let v0 = r.range(15.0, 28.0);
        let s0 = 200.0;
        let ego = SceneVehicle { state: State::new(s0, v0, lane_centre(lane0) + 0.2 * r.normal(), r.range(-0.01, 0.01)), ..car(0.0, 0.0, 0.0) };
        let ego = SceneVehicle { state_prev: State::new(s0 - 0.2 * v0, v0, ego.state[Y], ego.state[3]), ..ego };
        let lowest = if aux { -1 } else { 0 };
        let mut vehicles: [Option<SceneVehicle>; N_VEH] = [None; N_VEH];
        vehicles[0] = Some(ego);
        // (slot, lane offset, ds range)
        let slots =
            [(1, 0, (8.0, 45.0)), (2, 0, (-45.0, -8.0)), (3, 1, (0.0, 40.0)), (4, 1, (-40.0, 0.0)), (5, -1, (0.0, 40.0)), (6, -1, (-40.0, 0.0))];
        for (slot, off, (a, b)) in slots {
            let lane = lane0 + off;
            if lane < lowest || lane > 4 || r.uniform() >= 0.8 {
                continue;
            }
            let ds = r.range(a, b);
            let v = (v0 + r.range(-5.0, 5.0)).max(0.0);
            let y = lane_centre(lane) + 0.25 * r.normal();
            vehicles[slot] = Some(car(s0 + ds, v, y));
        }
        let route = if r.uniform() < 0.6 && lane0 > lowest { lane_centre(lane0 - 1) } else { lane_centre(lane0) };
        corridor_scene(vehicles, route, aux)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampler_is_deterministic_and_valid() {
        let a: Vec<Scene> = {
            let mut s = SceneSampler::new(3);
            (0..20).map(|_| s.sample()).collect()
        };
        let b: Vec<Scene> = {
            let mut s = SceneSampler::new(3);
            (0..20).map(|_| s.sample()).collect()
        };
        assert_eq!(a, b);
        for s in &a {
            s.validate().unwrap();
            assert!(s.mask().iter().skip(1).any(|m| *m), "dense traffic expected");
        }
    }
}
