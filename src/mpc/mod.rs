//! The socially-aware MPC planner's optimisation (paper Section II.D, eqs. 34-42, Algorithm 1).
//!
//! - [`problem`]: the condensed mixed-integer QP of one planning step: eq. 37's cost, the
//!   explicit social interaction dynamics eliminated through the prediction matrices of
//!   [`crate::dynamics::horizon`], the convex ranges and Algorithm 1's collision disjunctions.
//! - [`qp`]: one convex condensed QP (a fixed choice of half-planes): the dense active-set
//!   method of [`active_set`] first, Clarabel with lazy rows where it fails.
//! - [`banded`]: the two halves of a separable (physics-only) problem as state-space QPs with a
//!   fixed sparsity pattern: built once, numbers updated per solve.
//! - [`exact`]: branch and bound over QP relaxations: the reference solution (the paper used
//!   Gurobi's MIQP, which is not available here).
//! - [`candidates`]: the fast solver's candidate manoeuvres and the half-planes each fixes.
//! - [`fast`]: the closed-loop solver: a budgeted branch and bound, candidate manoeuvres when it
//!   does not finish, a budgeted polish, a half-plane search, and the model-query iterations,
//!   all within the per-step [`deadline`].
//!
//! What the planner does when nothing is feasible (brake in lane) is the planner's
//! (`planner::fallback`), with the lane-keeping law of the other planners.
//!
//! No IO. Infeasible or failed solves are outcomes ([`qp::QpStatus`]), never errors.

pub mod active_set;
pub mod banded;
pub mod candidates;
pub mod deadline;
pub mod exact;
pub mod fast;
pub mod problem;
pub mod qp;
pub mod settings;

pub use candidates::Manoeuvre;
pub use deadline::Deadline;
pub use exact::{solve_exact, BranchAndBound, ExactSolution, ExactStatus};
pub use fast::{plan_fast, FastOutcome, FastSolver, FastStats};
pub use problem::{linearise, MpcProblem, Side, Targets};
pub use qp::{QpSolution, QpStatus, QpWorkspace};
pub use settings::{CostWeights, MpcSettings, SettingsError, MERGE_LANE_RANGE_M};
