//! What the ego meets at one step: the vehicles within [`TRAFFIC_WINDOW_M`] ahead and behind on
//! the lanes it is on, and, while it changes lanes, the gaps in the lane it moves towards (the
//! definitions are in [`crate::metrics::traffic`], which averages these samples over the
//! episode).

use crate::metrics::{LaneGap, TrafficSample, TRAFFIC_WINDOW_M};
use crate::road::{Corridor, CorridorLane};
use crate::scene::builder::nearest_lane;
use crate::scene::Observation;

/// The traffic `ego` meets among `others` (the background vehicles SUMO reported, ego left out
/// by id) on `ego_lane` (its nearest lane, `None` off every lane: nothing measured) when its
/// centre is `offset_m` (m, + left) from that lane's centre; the lane beside on the offset's
/// side counts too, and its gaps are measured, once the offset exceeds `settle_m` (m).
pub(crate) fn traffic_sample(
    corridor: &Corridor,
    ego: &Observation,
    others: &[Observation],
    ego_lane: Option<CorridorLane>,
    offset_m: f64,
    settle_m: f64,
) -> TrafficSample {
    let Some(lane) = ego_lane else { return TrafficSample::default() };
    let target = if offset_m.abs() > settle_m {
        let (left, right) = corridor.neighbours(lane, ego.s);
        if offset_m > 0.0 {
            left
        } else {
            right
        }
    } else {
        None
    };
    let (from, to) = (ego.s - TRAFFIC_WINDOW_M, ego.s + TRAFFIC_WINDOW_M);
    let km_within = |l: CorridorLane| corridor.lane_range(l).map_or(0.0, |(a, b)| (b.min(to) - a.max(from)).max(0.0) / 1000.0);
    let mut sample = TrafficSample { lane_km: km_within(lane) + target.map_or(0.0, km_within), ..TrafficSample::default() };
    // Nearest leader and follower in the target lane: (ds, observation).
    let mut leader: Option<(f64, &Observation)> = None;
    let mut follower: Option<(f64, &Observation)> = None;
    for o in others.iter().filter(|o| o.id != ego.id) {
        let ds = o.s - ego.s;
        if ds.abs() > TRAFFIC_WINDOW_M {
            continue;
        }
        let Some(their_lane) = nearest_lane(corridor, o.s, o.y) else { continue };
        if their_lane != lane && Some(their_lane) != target {
            continue;
        }
        sample.vehicles += 1;
        sample.speed_sum_mps += o.v;
        if Some(their_lane) == target {
            let slot = if ds >= 0.0 { &mut leader } else { &mut follower };
            if slot.is_none_or(|(best, _)| ds.abs() < best.abs()) {
                *slot = Some((ds, o));
            }
        }
    }
    if target.is_some() {
        let half = |o: &Observation| o.length_m / 2.0;
        sample.target_gap = Some(LaneGap {
            gap_m: leader.zip(follower).map(|((_, l), (_, f))| l.s - f.s - half(l) - half(f)),
            front_m: leader.map(|(ds, l)| ds - half(l) - half(ego)),
            rear_m: follower.map(|(ds, f)| -ds - half(f) - half(ego)),
        });
    }
    sample
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::road::us101_corridor_file;

    fn car(id: &str, s: f64, y: f64, v: f64) -> Observation {
        Observation { id: id.into(), s, y, v, psi: 0.0, a: 0.0, length_m: 5.0, width_m: 1.8 }
    }

    /// Main lane 3 (y 12.81) and lane 2 (y 9.15) at s = 0, far from where lanes begin or end.
    #[test]
    fn vehicles_within_the_window_on_the_lanes_met_and_the_target_lanes_gaps() {
        let c = Corridor::load(&us101_corridor_file()).unwrap();
        let (y3, y2) = (c.lane_centre_y(CorridorLane::Main(3), 0.0).unwrap(), c.lane_centre_y(CorridorLane::Main(2), 0.0).unwrap());
        assert!(y3 > y2, "lane 3 is left of lane 2");
        let ego = car("ego", 0.0, y3, 20.0);
        let others = vec![
            ego.clone(),
            car("ahead3", 40.0, y3, 10.0),
            car("behind3", -99.0, y3, 20.0),
            car("far3", 101.0, y3, 30.0),
            car("lead2", 20.0, y2, 12.0),
            car("lead2_far", 60.0, y2, 12.0),
            car("follow2", -15.0, y2, 14.0),
            car("lane1", 5.0, c.lane_centre_y(CorridorLane::Main(1), 0.0).unwrap(), 9.0),
        ];
        // Settled in lane 3: lane 3 only, 0.2 km, two vehicles.
        let settled = traffic_sample(&c, &ego, &others, Some(CorridorLane::Main(3)), 0.1, 0.3);
        assert_eq!((settled.vehicles, settled.target_gap), (2, None));
        assert!((settled.lane_km - 0.2).abs() < 1e-9 && (settled.speed_sum_mps - 30.0).abs() < 1e-9, "{settled:?}");
        // 0.5 m to the right of lane 3's centre: lanes 3 and 2, and lane 2's gaps.
        let ego_right = car("ego", 0.0, y3 - 0.5, 20.0);
        let changing = traffic_sample(&c, &ego_right, &others, Some(CorridorLane::Main(3)), -0.5, 0.3);
        assert_eq!(changing.vehicles, 5);
        assert!((changing.lane_km - 0.4).abs() < 1e-9, "{changing:?}");
        let g = changing.target_gap.unwrap();
        assert_eq!((g.gap_m, g.front_m, g.rear_m), (Some(30.0), Some(15.0), Some(10.0)));
        // Towards the left of lane 3, where lane 4 has nobody: open gaps.
        let left = traffic_sample(&c, &ego, &others, Some(CorridorLane::Main(3)), 0.5, 0.3);
        assert_eq!(left.target_gap, Some(LaneGap::default()));
        // Off every lane: nothing measured.
        assert_eq!(traffic_sample(&c, &ego, &others, None, 0.0, 0.3), TrafficSample::default());
    }
}
