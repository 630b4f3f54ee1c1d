//! Benchmarks as library functions (the CLI's `bench` subcommands call these).
//!
//! - [`plan`]: per-step planning latency of MPCFormer for horizons 1, 3, 5 s (paper Table 11).
//! - [`mpc_gap`]: the fast MPC solver's cost against the exact branch and bound.
//! - [`scenes`]: the seeded synthetic scene sampler both use (recorded SUMO scenes do not
//!   exist yet).

pub mod scenes;
pub mod mpc_gap;
pub mod plan;
