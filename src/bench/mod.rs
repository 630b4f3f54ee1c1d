//! Benchmarks (`mpcformer bench ...`): each prints a ratio against a peer measured in the
//! same run. Never timed tests.

pub mod straight_road;
pub mod traci;
