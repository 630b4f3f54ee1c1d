//! mpcformer: the MPCFormer socially-aware planner (explicit social interaction dynamics learned
//! by a Transformer encoder-decoder, planned with MPC) as a SUMO co-simulation controller.
//!
//! See ARCHITECTURE.md for the map of the layers and their invariants.

pub mod tools;
pub mod traci;
pub mod road;
pub mod traffic;
pub mod scene;
pub mod dynamics;
pub mod model;
pub mod dataset;
pub mod eval;
pub mod mpc;
pub mod planner;
pub mod episode;
pub mod bench;
pub mod metrics;
pub mod sweep;
pub mod report;
pub mod cli;
