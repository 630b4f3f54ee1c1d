//! mpcformer: the MPCFormer socially-aware planner (explicit social interaction dynamics learned
//! by a Transformer encoder-decoder, planned with MPC) as a SUMO co-simulation controller.
//!
//! See ARCHITECTURE.md for the map of the layers and their invariants.

pub mod bench;
pub mod cleanup;
pub mod cli;
pub mod dataset;
pub mod dynamics;
pub mod episode;
pub mod eval;
pub mod metrics;
pub mod model;
pub mod mpc;
pub mod planner;
pub mod plot_font;
pub mod report;
pub mod rng;
pub mod road;
pub mod scene;
pub mod sweep;
pub mod tools;
pub mod traci;
pub mod traffic;
