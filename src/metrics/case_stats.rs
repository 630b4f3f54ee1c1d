//! Per-case aggregation of episode metrics (paper Table 9 and Figs. 12-16).

use super::outcome::Outcome;
use super::recorder::EpisodeMetrics;
use super::significance::{mean_interval95, MeanInterval};

/// Statistics of the episodes of one (case, planner).
#[derive(Debug, Clone, PartialEq)]
pub struct CaseStats {
    /// Episodes that finished with an outcome (errors excluded).
    pub episodes: usize,
    pub success_pct: f64,
    pub failure_pct: f64,
    pub collision_pct: f64,
    /// Mean off-ramp duration of the successes (s).
    pub mean_offramp_duration_s: f64,
    /// Mean of the episodes' average speeds (m/s).
    pub mean_avg_speed_mps: f64,
    /// Mean of the episodes' mean headway below the threshold, collision-free episodes only (s).
    pub mean_actual_safety_headway_s: f64,
    /// Mean headway power above the cutoff (s^2).
    pub mean_headway_power_above_cutoff: f64,
    /// All lane-change distances (m).
    pub lane_change_distances_m: Vec<f64>,
    /// All speed samples (m/s).
    pub speed_samples_mps: Vec<f64>,
    /// What the ego met ([`super::traffic`]), each a mean with its 95 % Student t interval:
    /// the episodes' `traffic_speed_mps` (m/s) and `traffic_density_veh_per_km` (vehicles per
    /// km of lane) over the episodes that have one (rows before schema 4 have none), and the
    /// target-lane gaps at the start of a lane change (m) over every lane change with that
    /// gap measured, all episodes pooled.
    pub traffic_speed_mps: MeanInterval,
    pub traffic_density_veh_per_km: MeanInterval,
    pub lane_change_gap_m: MeanInterval,
    pub lane_change_front_gap_m: MeanInterval,
    pub lane_change_rear_gap_m: MeanInterval,
}

/// The mean of the finite values; NaN when there are none.
fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    super::stats::mean(&xs.filter(|x| x.is_finite()).collect::<Vec<_>>())
}

/// The mean and 95 % interval of the finite values.
fn interval(xs: impl Iterator<Item = f64>) -> MeanInterval {
    mean_interval95(&xs.filter(|x| x.is_finite()).collect::<Vec<_>>())
}

impl CaseStats {
    pub fn of<'a>(episodes: impl IntoIterator<Item = &'a EpisodeMetrics>) -> Self {
        let eps: Vec<&EpisodeMetrics> = episodes.into_iter().collect();
        let met = || eps.iter().filter_map(|e| e.traffic.as_ref());
        let gaps = |f: fn(&super::TrafficMet) -> &Vec<Option<f64>>| interval(met().flat_map(move |t| f(t).iter().flatten().copied()));
        let n = eps.len();
        let pct =
            |f: &dyn Fn(&Outcome) -> bool| if n == 0 { f64::NAN } else { 100.0 * eps.iter().filter(|e| f(&e.outcome)).count() as f64 / n as f64 };
        Self {
            episodes: n,
            success_pct: pct(&|o| *o == Outcome::Success),
            failure_pct: pct(&|o| matches!(o, Outcome::Failure(_))),
            collision_pct: pct(&|o| *o == Outcome::Collision),
            mean_offramp_duration_s: mean(eps.iter().filter_map(|e| e.offramp_duration_s)),
            mean_avg_speed_mps: mean(eps.iter().map(|e| e.avg_speed_mps)),
            mean_actual_safety_headway_s: mean(eps.iter().filter(|e| e.outcome != Outcome::Collision).map(|e| e.headway.mean_below_threshold_s)),
            mean_headway_power_above_cutoff: mean(eps.iter().map(|e| e.headway_power_above_cutoff)),
            lane_change_distances_m: eps.iter().flat_map(|e| e.lane_change_distances_m.iter().copied()).collect(),
            speed_samples_mps: eps.iter().flat_map(|e| e.speed_samples_mps.iter().copied()).collect(),
            traffic_speed_mps: interval(met().map(|t| t.traffic_speed_mps)),
            traffic_density_veh_per_km: interval(met().map(|t| t.traffic_density_veh_per_km)),
            lane_change_gap_m: gaps(|t| &t.lane_change_gaps_m),
            lane_change_front_gap_m: gaps(|t| &t.lane_change_front_gaps_m),
            lane_change_rear_gap_m: gaps(|t| &t.lane_change_rear_gaps_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{EpisodeRecorder, FailureReason, MetricSettings};

    fn ep(outcome: Outcome, speed: f64) -> EpisodeMetrics {
        let mut r = EpisodeRecorder::new(MetricSettings::default());
        for i in 0..100 {
            r.push(i as f64, speed, Some(5.0), 1, 0.0);
        }
        r.finish(outcome)
    }

    #[test]
    fn rates_and_means() {
        let eps = vec![
            ep(Outcome::Success, 10.0),
            ep(Outcome::Success, 20.0),
            ep(Outcome::Failure(FailureReason::MissedExit), 10.0),
            ep(Outcome::Collision, 10.0),
        ];
        let s = CaseStats::of(&eps);
        assert_eq!(s.episodes, 4);
        assert_eq!((s.success_pct, s.failure_pct, s.collision_pct), (50.0, 25.0, 25.0));
        assert!((s.mean_offramp_duration_s - 10.0).abs() < 1e-9);
        assert!((s.mean_avg_speed_mps - 12.5).abs() < 1e-12);
        // Collision excluded: headways 0.5, 0.25, 0.5 s.
        assert!((s.mean_actual_safety_headway_s - (0.5 + 0.25 + 0.5) / 3.0).abs() < 1e-12);
        assert!(CaseStats::of(&[]).success_pct.is_nan());
    }
}
