//! Collects per-step samples of one episode and turns them into [`EpisodeMetrics`].

use super::headway::{time_headway, HeadwaySpectrum, HeadwayStats};
use super::lane_change::LaneChangeTracker;
use super::outcome::Outcome;
use super::serde_nan::{nan, nan_as_null, nan_bands, nans_as_nulls, not_finite};
use super::stats;
use super::traffic::{TrafficMet, TrafficRecorder, TrafficSample};

/// How samples are turned into metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricSettings {
    /// Simulation step (s). Default 0.1.
    pub dt_s: f64,
    /// Headways below this count for "actual safety" (s). Default 1.0: the paper reports mean
    /// headways of 0.15-0.44 s under its (unstated) threshold, so it must be about 1 s or less.
    pub headway_threshold_s: f64,
    /// Frequency above which headway oscillation power is summed (Hz). Default 1.0 (paper Fig. 15).
    pub spectrum_cutoff_hz: f64,
    /// Lateral offset from a lane centre under which the ego counts as settled in it (m).
    /// Default 0.3.
    pub settle_m: f64,
    /// Speed samples are kept every this many seconds (for distributions). Default 0.5.
    pub speed_sample_period_s: f64,
}

impl Default for MetricSettings {
    fn default() -> Self {
        Self { dt_s: 0.1, headway_threshold_s: 1.0, spectrum_cutoff_hz: 1.0, settle_m: 0.3, speed_sample_period_s: 0.5 }
    }
}

/// The metrics of one episode: the one shape of an episode's result. Its serialisation (serde,
/// NaN as `null`, the outcome as [`Outcome::name`]) is the metrics part of a results row
/// (`crate::sweep::EpisodeRow`, `episodes.jsonl`), what reports read back, and the Python
/// environment's `info["metrics"]`: a new measure is a field here and appears in all three.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeMetrics {
    pub outcome: Outcome,
    /// From the ego's insertion to the end of the episode (s).
    #[serde(with = "nan_as_null", default = "nan")]
    pub duration_s: f64,
    /// From the ego's insertion to reaching the off-ramp (s); successes only.
    #[serde(default)]
    pub offramp_duration_s: Option<f64>,
    /// Mean ego speed over the episode (m/s).
    #[serde(with = "nan_as_null", default = "nan")]
    pub avg_speed_mps: f64,
    #[serde(flatten)]
    pub headway: HeadwayStats,
    /// Headway oscillation power at or above the cutoff (s^2); NaN when too few samples.
    #[serde(with = "nan_as_null", default = "nan")]
    pub headway_power_above_cutoff: f64,
    /// Headway power in the bands [0, 0.25), [0.25, 0.5), [0.5, 1), [1, 2), [2, 5] Hz (s^2).
    #[serde(with = "nans_as_nulls", default = "nan_bands")]
    pub headway_band_power: [f64; 5],
    /// Distances of the completed lane changes (m).
    #[serde(default)]
    pub lane_change_distances_m: Vec<f64>,
    /// Ego speed every `speed_sample_period_s` (m/s).
    #[serde(default)]
    pub speed_samples_mps: Vec<f64>,
    /// What the ego met: the traffic around it and the gaps it changed lanes into
    /// ([`super::traffic`]); `None` in rows written before schema 4.
    #[serde(flatten)]
    pub traffic: Option<TrafficMet>,
}

impl EpisodeMetrics {
    /// The keys of the serialised metrics (sorted): the metrics part of a results row and of
    /// Python's `info["metrics"]`.
    pub fn keys() -> Vec<String> {
        let blank = EpisodeRecorder::new(MetricSettings::default()).finish(Outcome::Success);
        match serde_json::to_value(blank) {
            Ok(serde_json::Value::Object(m)) => m.keys().cloned().collect(),
            _ => unreachable!("the metrics serialise to an object"),
        }
    }
}

/// What a planner reports about itself over an episode. Written into a results row as
/// `planner_plans`, `planner_fallbacks`, `planner_first_fallback`, `planner_ms_mean`,
/// `planner_ms_p50` .. `planner_ms_max` (left out when not finite) and
/// `planner_deadline_cuts`; a row without `planner_fallbacks` has no planner part.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PlannerStats {
    /// Planning steps (decisions) of the episode (0 in schema-1 rows, which do not say).
    #[serde(rename = "planner_plans", default)]
    pub plans: u32,
    /// Planning steps where the planner used its safe fallback.
    #[serde(rename = "planner_fallbacks")]
    pub fallbacks: u32,
    /// Why the planner first fell back and at which planning step (1-based), e.g. "planning
    /// step 1: the social model failed: ... output `C` is not finite (NaN) ...".
    #[serde(rename = "planner_first_fallback", default)]
    pub first_fallback: Option<String>,
    /// Mean planning time per decision (ms).
    #[serde(rename = "planner_ms_mean", with = "nan_as_null", default = "nan")]
    pub ms_mean: f64,
    /// Quantiles of the planning time per decision (ms, nearest rank): p50, p90, p99, max;
    /// NaN without decisions.
    #[serde(rename = "planner_ms_p50", with = "nan_as_null", default = "nan", skip_serializing_if = "not_finite")]
    pub ms_p50: f64,
    #[serde(rename = "planner_ms_p90", with = "nan_as_null", default = "nan", skip_serializing_if = "not_finite")]
    pub ms_p90: f64,
    #[serde(rename = "planner_ms_p99", with = "nan_as_null", default = "nan", skip_serializing_if = "not_finite")]
    pub ms_p99: f64,
    #[serde(rename = "planner_ms_max", with = "nan_as_null", default = "nan", skip_serializing_if = "not_finite")]
    pub ms_max: f64,
    /// Decisions whose search the planner's per-step deadline cut short.
    #[serde(rename = "planner_deadline_cuts", default)]
    pub deadline_cuts: u32,
}

impl PlannerStats {
    /// The share of planning steps that fell back (0 without plans).
    pub(crate) fn fallback_share(&self) -> f64 {
        if self.plans == 0 {
            0.0
        } else {
            self.fallbacks as f64 / self.plans as f64
        }
    }

    /// Sets the mean and the quantiles of the planning time from every decision's time (ms).
    pub fn set_times(&mut self, step_ms: &[f64]) {
        let v = stats::sorted(step_ms);
        let q = |p: f64| stats::quantile_of_sorted(&v, p);
        // Of the sorted times, as the rows have always been computed.
        self.ms_mean = stats::mean(&v);
        (self.ms_p50, self.ms_p90, self.ms_p99, self.ms_max) = (q(0.5), q(0.9), q(0.99), q(1.0));
    }

    /// Counts one decision; `fallback` is the planner's reason when it fell back.
    pub(crate) fn count_plan(&mut self, fallback: Option<String>) {
        self.plans += 1;
        if let Some(why) = fallback {
            self.fallbacks += 1;
            if self.first_fallback.is_none() {
                self.first_fallback = Some(format!("planning step {}: {why}", self.plans));
            }
        }
    }
}

/// Band edges of [`EpisodeMetrics::headway_band_power`] (Hz).
pub(crate) const HEADWAY_BANDS_HZ: [(f64, f64); 5] = [(0.0, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 5.0 + 1e-9)];

/// Per-step accumulation for one episode.
#[derive(Debug, Clone)]
pub struct EpisodeRecorder {
    settings: MetricSettings,
    steps: usize,
    speed_sum: f64,
    headways: Vec<Option<f64>>,
    lane_changes: LaneChangeTracker,
    speed_samples: Vec<f64>,
    sample_every: usize,
    traffic: TrafficRecorder,
}

impl EpisodeRecorder {
    pub fn new(settings: MetricSettings) -> Self {
        let sample_every = ((settings.speed_sample_period_s / settings.dt_s).round() as usize).max(1);
        Self {
            settings,
            steps: 0,
            speed_sum: 0.0,
            headways: Vec::new(),
            lane_changes: LaneChangeTracker::new(settings.settle_m),
            speed_samples: Vec::new(),
            sample_every,
            traffic: TrafficRecorder::new(settings.settle_m),
        }
    }

    /// One simulation step of the ego: its s (m), speed (m/s), bumper gap to the leader in its
    /// lane (m, `None` without a leader), the nearest lane and the offset from its centre (m),
    /// with no traffic measured (see [`Self::push_with_traffic`]).
    pub fn push(&mut self, s_m: f64, speed_mps: f64, leader_gap_m: Option<f64>, nearest_lane: i32, offset_from_centre_m: f64) {
        self.push_with_traffic(s_m, speed_mps, leader_gap_m, nearest_lane, offset_from_centre_m, &TrafficSample::default());
    }

    /// [`Self::push`] with the traffic the ego met at this step ([`super::traffic`]).
    pub fn push_with_traffic(
        &mut self,
        s_m: f64,
        speed_mps: f64,
        leader_gap_m: Option<f64>,
        nearest_lane: i32,
        offset_from_centre_m: f64,
        traffic: &TrafficSample,
    ) {
        if self.steps.is_multiple_of(self.sample_every) {
            self.speed_samples.push(speed_mps);
        }
        self.steps += 1;
        self.speed_sum += speed_mps;
        self.headways.push(leader_gap_m.and_then(|g| time_headway(g, speed_mps)));
        let changes = self.lane_changes.distances_m().len();
        self.lane_changes.push(s_m, nearest_lane, offset_from_centre_m);
        self.traffic.push(traffic, offset_from_centre_m, self.lane_changes.distances_m().len() > changes);
    }

    /// Steps recorded so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The metrics, given how the episode ended.
    pub fn finish(self, outcome: Outcome) -> EpisodeMetrics {
        let duration_s = self.steps as f64 * self.settings.dt_s;
        let spectrum = HeadwaySpectrum::of(&self.headways, self.settings.dt_s);
        let mut bands = [f64::NAN; 5];
        if let Some(sp) = &spectrum {
            for (b, (lo, hi)) in HEADWAY_BANDS_HZ.iter().enumerate() {
                bands[b] = sp.freq_hz.iter().zip(&sp.power).filter(|(f, _)| **f >= *lo && **f < *hi).map(|(_, p)| p).sum();
            }
        }
        EpisodeMetrics {
            outcome,
            duration_s,
            offramp_duration_s: (outcome == Outcome::Success).then_some(duration_s),
            avg_speed_mps: if self.steps == 0 { f64::NAN } else { self.speed_sum / self.steps as f64 },
            headway: HeadwayStats::of(&self.headways, self.settings.headway_threshold_s),
            headway_power_above_cutoff: spectrum.as_ref().map(|s| s.power_above(self.settings.spectrum_cutoff_hz)).unwrap_or(f64::NAN),
            headway_band_power: bands,
            lane_change_distances_m: self.lane_changes.distances_m().to_vec(),
            speed_samples_mps: self.speed_samples,
            traffic: Some(self.traffic.finish()),
        }
    }
}

/// For unit tests elsewhere: an episode driven at a steady `speed_mps` for `steps` steps of 0.1 s
/// in lane 1 on its centre, 8 m behind a leader, ending in `outcome`.
#[cfg(test)]
pub(crate) fn steady_episode(speed_mps: f64, steps: usize, outcome: Outcome) -> EpisodeMetrics {
    let mut r = EpisodeRecorder::new(MetricSettings::default());
    for i in 0..steps {
        r.push(i as f64 * speed_mps * 0.1, speed_mps, Some(8.0), 1, 0.0);
    }
    r.finish(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_speed_follow_and_one_lane_change() {
        let mut r = EpisodeRecorder::new(MetricSettings::default());
        for i in 0..200 {
            let s = i as f64 * 2.0; // 20 m/s at 0.1 s steps
            let (lane, off) = if i < 50 {
                (2, 0.0)
            } else if i < 60 {
                (if i < 55 { 2 } else { 1 }, 1.0)
            } else {
                (1, 0.0)
            };
            r.push(s, 20.0, Some(10.0), lane, off);
        }
        let m = r.finish(Outcome::Success);
        assert!((m.duration_s - 20.0).abs() < 1e-9);
        assert_eq!(m.offramp_duration_s, Some(m.duration_s));
        assert_eq!(m.avg_speed_mps, 20.0);
        assert!((m.headway.mean_s - 0.5).abs() < 1e-12);
        assert!((m.headway.mean_below_threshold_s - 0.5).abs() < 1e-12);
        assert!(m.headway_power_above_cutoff < 1e-20);
        // Settled in lane 2 last at s = 98 (i = 49), in lane 1 first at s = 120 (i = 60).
        assert_eq!(m.lane_change_distances_m, vec![22.0]);
        assert_eq!(m.speed_samples_mps.len(), 40);
    }

    #[test]
    fn no_success_no_offramp_duration() {
        let mut r = EpisodeRecorder::new(MetricSettings::default());
        r.push(0.0, 10.0, None, 3, 0.0);
        let m = r.finish(Outcome::Collision);
        assert_eq!(m.offramp_duration_s, None);
        assert!(m.headway.mean_s.is_nan());
    }
}
