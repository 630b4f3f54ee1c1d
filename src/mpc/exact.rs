//! Exact solver of the condensed MIQP: branch and bound over convex QP relaxations.
//!
//! The paper hands Algorithm 1's big-M disjunctions to Gurobi. Here each node fixes a set of
//! (pair, half-plane) choices and drops all other collision disjunctions (a valid relaxation:
//! every node's optimum bounds its subtree from below). At a node's optimum the most violated
//! disjunction is branched into its four half-planes ([`Side`]); half-planes that no control
//! in the box can satisfy are skipped, nodes whose bound reaches the incumbent are pruned,
//! and nodes are explored best-bound first. A solution with every disjunction satisfied is
//! feasible for the MIQP, so the search returns the global optimum of the condensed MIQP (to
//! the relative tolerance 1e-7) unless the node limit stops it, which it reports.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::problem::{MpcProblem, Side};
use super::qp::{QpSolution, QpWorkspace};

/// Violation (m) above which a disjunction counts as violated at a node's solution.
pub const PAIR_TOL: f64 = 1e-4;
const REL_TOL: f64 = 1e-7;

/// How the exact search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExactStatus {
    /// Proven optimal.
    Optimal,
    /// Proven infeasible (no choice of half-planes admits a solution).
    Infeasible,
    /// Node limit reached; `best` (if any) is feasible but not proven optimal.
    NodeLimit,
}

/// Result of the exact search.
#[derive(Debug, Clone)]
pub struct ExactSolution {
    /// How the search ended.
    pub status: ExactStatus,
    /// Best feasible solution found (its `cost` is eq. 37's value).
    pub best: Option<QpSolution>,
    /// Nodes (QPs) solved.
    pub nodes: usize,
    /// Proven lower bound on the optimum (equals the best cost when optimal).
    pub lower_bound: f64,
}

struct Node {
    bound: f64,
    fixed: Vec<(usize, Side)>,
}

impl PartialEq for Node {
    fn eq(&self, o: &Self) -> bool {
        self.bound.total_cmp(&o.bound) == Ordering::Equal && self.fixed.len() == o.fixed.len()
    }
}
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Node {
    // Max-heap: the smallest bound first; deeper nodes first among equal bounds (dives).
    fn cmp(&self, o: &Self) -> Ordering {
        o.bound.total_cmp(&self.bound).then(self.fixed.len().cmp(&o.fixed.len()))
    }
}

/// Branch and bound on `prob` (see the module docs). `incumbent` may seed the search with a
/// known feasible solution (e.g. the fast solver's); it only speeds up pruning.
pub fn solve_exact(prob: &MpcProblem, node_limit: usize, incumbent: Option<QpSolution>) -> ExactSolution {
    let mut ws = QpWorkspace::default();
    let mut best = incumbent.filter(|s| s.is_solved() && prob.max_pair_violation(&s.u) <= PAIR_TOL);
    let mut heap = BinaryHeap::new();
    heap.push(Node { bound: f64::NEG_INFINITY, fixed: Vec::new() });
    let mut nodes = 0;
    let prune = |bound: f64, best: &Option<QpSolution>| best.as_ref().is_some_and(|b| bound >= b.cost - REL_TOL * b.cost.abs().max(1.0));
    while let Some(node) = heap.pop() {
        if prune(node.bound, &best) {
            continue;
        }
        if nodes >= node_limit {
            let open_bound = heap.iter().map(|n| n.bound).fold(node.bound, f64::min);
            let lower_bound = best.as_ref().map_or(open_bound, |b| open_bound.min(b.cost));
            return ExactSolution { status: ExactStatus::NodeLimit, best, nodes, lower_bound };
        }
        nodes += 1;
        let extra: Vec<_> = node.fixed.iter().map(|(i, s)| prob.side_row(*i, *s)).collect();
        let sol = ws.solve(prob, &extra);
        if !sol.is_solved() || prune(sol.cost, &best) {
            continue;
        }
        let fixed_pairs: Vec<usize> = node.fixed.iter().map(|(i, _)| *i).collect();
        let mut worst: Option<(usize, f64)> = None;
        for (i, pair) in prob.pairs.iter().enumerate() {
            if pair.always_satisfied || fixed_pairs.contains(&i) {
                continue;
            }
            let v = prob.pair_violation(i, &sol.u);
            if v > PAIR_TOL && worst.is_none_or(|(_, w)| v > w) {
                worst = Some((i, v));
            }
        }
        match worst {
            None => best = Some(sol),
            Some((i, _)) => {
                for side in Side::ALL {
                    if prob.side_impossible(i, side) {
                        continue;
                    }
                    let mut fixed = node.fixed.clone();
                    fixed.push((i, side));
                    heap.push(Node { bound: sol.cost, fixed });
                }
            }
        }
    }
    let status = if best.is_some() { ExactStatus::Optimal } else { ExactStatus::Infeasible };
    let lower_bound = best.as_ref().map_or(f64::INFINITY, |b| b.cost);
    ExactSolution { status, best, nodes, lower_bound }
}
