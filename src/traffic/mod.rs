//! Traffic in the US-101 world: origin-destination demand scaled by v/c, driver styles as
//! parameter distributions, the downstream boundary and SUMO options every run shares,
//! measurement of SUMO runs, and calibration against NGSIM.

pub mod calibration;
pub mod calibration_report;
pub mod cases;
pub mod demand;
pub mod field;
pub mod grid;
pub mod measure;
pub mod plots;
pub mod scenario;
pub mod search;
pub mod sim;
pub mod world_run;

pub use grid::{Grid, GridCell, GridError};
pub use scenario::{us101_world_file, Arrivals, CaseSpec, OdFlows, World, WorldError, WorldSpec};
