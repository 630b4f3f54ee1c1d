//! What the ego met: the traffic around it over an episode and the gaps it changed lanes into
//! (issue 28). Which vehicles and lanes count at a step is decided where the road is known
//! (`crate::episode::met`); this module averages the per-step samples.
//!
//! Definitions (units: m, m/s, vehicles per km of lane):
//! - At each 0.1 s step the *lanes met* are the ego's lane (the corridor lane whose centre is
//!   nearest to the ego's centre) and, while the ego is changing lanes (more than
//!   `MetricSettings::settle_m`, 0.3 m, from that lane's centre, the lane-change tracker's
//!   rule), the lane beside it on the side of its offset: the two lanes it is between. The
//!   *vehicles met* are the background vehicles whose nearest lane is one of them and whose
//!   centre is within [`TRAFFIC_WINDOW_M`] (100 m) ahead of or behind the ego's along s.
//! - A step's density is the vehicles met over the length of the lanes met inside the window
//!   (km of lane: 0.2 km per lane where the lane runs through the whole window); the episode's
//!   `traffic_density_veh_per_km` is its mean over the steps (a time mean), `null` without steps.
//! - `traffic_speed_mps` is the mean speed of every (vehicle, step) sample met, Edie's
//!   space-mean speed of the moving window: vehicles that stay near the ego count for as long
//!   as they stay; `null` when the ego met no vehicle at all.
//! - A lane change begins at the first step the ego leaves the centre band (0.3 m) of a lane it
//!   was settled in, towards the lane it then settles in (aborted changes, back to the same
//!   lane, are not lane changes, as for `lane_change_distances_m`). At that step the *target
//!   lane* is the lane beside on the side of the offset; its leader is the nearest vehicle in it
//!   at or ahead of the ego's s, its follower the nearest behind, each within 100 m. Per
//!   completed lane change, in the order of `lane_change_distances_m`: `lane_change_gaps_m`, the
//!   gap between the follower's front bumper and the leader's rear bumper (the space the ego
//!   moves into); `lane_change_front_gaps_m`, from the ego's front bumper to the leader's rear;
//!   `lane_change_rear_gaps_m`, from the follower's front bumper to the ego's rear (negative
//!   where they overlap along s). `null` where the leader or follower it needs is not within
//!   100 m (an open gap) or the road has no lane there.

use super::serde_nan::{nan_as_null, not_finite};

/// How far ahead of and behind the ego (m, along s) a vehicle is met.
pub const TRAFFIC_WINDOW_M: f64 = 100.0;

/// The gaps in the target lane when a lane change began (m; `None`: no such vehicle within
/// [`TRAFFIC_WINDOW_M`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LaneGap {
    /// The target lane's follower's front bumper to its leader's rear bumper.
    pub gap_m: Option<f64>,
    /// The ego's front bumper to the leader's rear bumper.
    pub front_m: Option<f64>,
    /// The follower's front bumper to the ego's rear bumper.
    pub rear_m: Option<f64>,
}

/// The traffic met at one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrafficSample {
    /// Vehicles met.
    pub vehicles: u32,
    /// Length of the lanes met within the window (km of lane); 0: nothing was measured.
    pub lane_km: f64,
    /// Sum of the speeds of the vehicles met (m/s).
    pub speed_sum_mps: f64,
    /// While the ego is off its lane's centre band: the gaps in the lane it moves towards
    /// (`None` when settled, or where there is no lane beside on that side).
    pub target_gap: Option<LaneGap>,
}

/// What the ego met over an episode (module docs): the `traffic_*` and `lane_change_*_gaps_m`
/// fields of a results row (schema 4; rows of earlier schemas have none of them).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrafficMet {
    /// Space-mean speed of the vehicles met (m/s); NaN (`null`) when none was met.
    #[serde(with = "nan_as_null")]
    pub traffic_speed_mps: f64,
    /// Time-mean density of the vehicles met (vehicles per km of lane); NaN without steps.
    #[serde(with = "nan_as_null")]
    pub traffic_density_veh_per_km: f64,
    /// Per completed lane change: the target lane's gap between follower and leader (m).
    pub lane_change_gaps_m: Vec<Option<f64>>,
    /// Per completed lane change: the ego's front bumper to the target lane's leader (m).
    pub lane_change_front_gaps_m: Vec<Option<f64>>,
    /// Per completed lane change: the target lane's follower to the ego's rear bumper (m).
    pub lane_change_rear_gaps_m: Vec<Option<f64>>,
}

impl TrafficMet {
    /// What is wrong with these values for an episode of `lane_changes` completed lane changes,
    /// if anything: a negative or infinite speed or density, a gap list of another length, an
    /// infinite gap.
    pub fn problem(&self, lane_changes: usize) -> Option<String> {
        for (name, v) in [("traffic_speed_mps", self.traffic_speed_mps), ("traffic_density_veh_per_km", self.traffic_density_veh_per_km)] {
            if !(v.is_nan() || (v.is_finite() && v >= 0.0)) {
                return Some(format!("`{name}` {v} is not a non-negative number"));
            }
        }
        for (name, gaps) in [
            ("lane_change_gaps_m", &self.lane_change_gaps_m),
            ("lane_change_front_gaps_m", &self.lane_change_front_gaps_m),
            ("lane_change_rear_gaps_m", &self.lane_change_rear_gaps_m),
        ] {
            if gaps.len() != lane_changes {
                return Some(format!("`{name}` has {} entries for {lane_changes} lane changes", gaps.len()));
            }
            if gaps.iter().flatten().any(not_finite) {
                return Some(format!("`{name}` holds a value that is not finite"));
            }
        }
        None
    }
}

/// Accumulates [`TrafficSample`]s and the gap at the start of each lane change.
#[derive(Debug, Clone)]
pub(crate) struct TrafficRecorder {
    settle_m: f64,
    density_sum: f64,
    density_steps: usize,
    speed_sum_mps: f64,
    vehicle_samples: u64,
    /// Whether the ego was within the centre band at the previous step.
    was_settled: bool,
    /// The gap at the start of the change under way.
    pending: Option<LaneGap>,
    gaps: Vec<LaneGap>,
}

impl TrafficRecorder {
    /// `settle_m`: the centre band (m) of the lane-change tracker.
    pub(crate) fn new(settle_m: f64) -> Self {
        Self {
            settle_m,
            density_sum: 0.0,
            density_steps: 0,
            speed_sum_mps: 0.0,
            vehicle_samples: 0,
            was_settled: false,
            pending: None,
            gaps: Vec::new(),
        }
    }

    /// One step: its sample, the ego's offset from its lane's centre (m), and whether the
    /// lane-change tracker completed a lane change at this step.
    pub(crate) fn push(&mut self, sample: &TrafficSample, offset_from_centre_m: f64, completed_change: bool) {
        if sample.lane_km > 0.0 {
            self.density_sum += f64::from(sample.vehicles) / sample.lane_km;
            self.density_steps += 1;
            self.speed_sum_mps += sample.speed_sum_mps;
            self.vehicle_samples += u64::from(sample.vehicles);
        }
        let settled = offset_from_centre_m.abs() <= self.settle_m;
        if settled {
            if completed_change {
                self.gaps.push(self.pending.unwrap_or_default());
            }
            self.pending = None;
        } else if self.was_settled {
            self.pending = Some(sample.target_gap.unwrap_or_default());
        }
        self.was_settled = settled;
    }

    pub(crate) fn finish(self) -> TrafficMet {
        let mean = |sum: f64, n: f64| if n > 0.0 { sum / n } else { f64::NAN };
        TrafficMet {
            traffic_speed_mps: mean(self.speed_sum_mps, self.vehicle_samples as f64),
            traffic_density_veh_per_km: mean(self.density_sum, self.density_steps as f64),
            lane_change_gaps_m: self.gaps.iter().map(|g| g.gap_m).collect(),
            lane_change_front_gaps_m: self.gaps.iter().map(|g| g.front_m).collect(),
            lane_change_rear_gaps_m: self.gaps.iter().map(|g| g.rear_m).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(vehicles: u32, lane_km: f64, speed_mps: f64) -> TrafficSample {
        TrafficSample { vehicles, lane_km, speed_sum_mps: f64::from(vehicles) * speed_mps, target_gap: None }
    }

    #[test]
    fn density_is_a_time_mean_and_speed_a_mean_over_vehicle_samples() {
        let mut r = TrafficRecorder::new(0.3);
        // 4 vehicles on one lane (0.2 km) at 10 m/s, then 2 on two lanes (0.4 km) at 25 m/s.
        r.push(&sample(4, 0.2, 10.0), 0.0, false);
        r.push(&sample(2, 0.4, 25.0), 0.0, false);
        // A step without a measurement counts for neither.
        r.push(&TrafficSample::default(), 0.0, false);
        let m = r.finish();
        assert!((m.traffic_density_veh_per_km - (20.0 + 5.0) / 2.0).abs() < 1e-12, "{m:?}");
        assert!((m.traffic_speed_mps - (40.0 + 50.0) / 6.0).abs() < 1e-12, "{m:?}");
        assert!(m.lane_change_gaps_m.is_empty());
        let none = TrafficRecorder::new(0.3).finish();
        assert!(none.traffic_speed_mps.is_nan() && none.traffic_density_veh_per_km.is_nan());
        // An empty road: density 0, speed undefined.
        let mut r = TrafficRecorder::new(0.3);
        r.push(&sample(0, 0.2, 0.0), 0.0, false);
        let m = r.finish();
        assert_eq!(m.traffic_density_veh_per_km, 0.0);
        assert!(m.traffic_speed_mps.is_nan());
    }

    #[test]
    fn the_gap_is_the_one_at_the_first_step_off_the_lane_centre_of_a_completed_change() {
        let gap =
            |g: f64| TrafficSample { target_gap: Some(LaneGap { gap_m: Some(g), front_m: Some(g / 2.0), rear_m: None }), ..sample(1, 0.2, 10.0) };
        let mut r = TrafficRecorder::new(0.3);
        r.push(&sample(1, 0.2, 10.0), 0.0, false);
        // Leaves the centre with a 30 m gap beside it; later steps (other gaps) do not count.
        r.push(&gap(30.0), 0.5, false);
        r.push(&gap(12.0), 1.5, false);
        r.push(&gap(8.0), -1.0, false);
        r.push(&sample(1, 0.2, 10.0), 0.1, true);
        // Drifts out and back: no lane change, its gap is dropped.
        r.push(&gap(50.0), 0.4, false);
        r.push(&sample(1, 0.2, 10.0), 0.0, false);
        // A second change that began where no lane was beside (no gap measured).
        r.push(&sample(1, 0.2, 10.0), -0.5, false);
        r.push(&gap(9.0), -1.0, false);
        r.push(&sample(1, 0.2, 10.0), 0.0, true);
        let m = r.finish();
        assert_eq!(m.lane_change_gaps_m, vec![Some(30.0), None]);
        assert_eq!(m.lane_change_front_gaps_m, vec![Some(15.0), None]);
        assert_eq!(m.lane_change_rear_gaps_m, vec![None, None]);
        assert_eq!(m.problem(2), None);
        assert!(m.problem(3).unwrap().contains("`lane_change_gaps_m` has 2 entries for 3 lane changes"));
        let bad = TrafficMet { traffic_density_veh_per_km: -1.0, ..m };
        assert!(bad.problem(2).unwrap().contains("traffic_density_veh_per_km"));
    }
}
