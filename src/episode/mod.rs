//! Closed-loop off-ramp episodes (paper Section III.B): the scenario file, one episode on SUMO
//! with the ego actuated through the kinematic bicycle model, the ego's footprint check, and what
//! the ego meets at each step (`met`).

pub mod footprint;
pub mod forensics;
mod met;
pub mod run;
pub mod spec;
pub mod trace;
pub mod warm;

pub use footprint::Footprint;
pub use run::{observation, route_lane_y, route_outcome, Decision, EpisodeError, EpisodeResult, EpisodeRunner, TraceStep, EGO_ID};
pub use spec::{offramp_scenario_file, DesiredSpeed, EpisodeSpec, OffRampScenario, OffRampSpec, ScenarioError};
pub use warm::WarmStates;
