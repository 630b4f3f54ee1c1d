//! Per-episode and per-case measures of the paper's closed-loop evaluation (Section III.B.4):
//! success / failure / collision, off-ramp duration, average speed, time headway and its
//! spectrum, lane-change distance, speed distribution, what the ego met (the traffic around it and
//! the gaps it changed lanes into, [`traffic`]), and the crate's descriptive statistics
//! ([`stats`]). Pure computation, no IO.

pub mod case_stats;
pub mod collision;
pub mod headway;
pub mod lane_change;
pub mod outcome;
pub mod recorder;
mod serde_nan;
pub mod significance;
pub mod stats;
pub mod traffic;

pub use case_stats::CaseStats;
pub use collision::{CollisionForensics, CollisionKind};
pub use headway::{HeadwaySpectrum, HeadwayStats};
pub use lane_change::LaneChangeTracker;
pub use outcome::{FailureReason, Outcome};
pub use recorder::{EpisodeMetrics, EpisodeRecorder, MetricSettings, PlannerStats};
pub use traffic::{LaneGap, TrafficMet, TrafficSample, TRAFFIC_WINDOW_M};
