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
//!
//! Node order (`NodeOrder`): best bound first ([`solve_exact`], the fast solver's first
//! search), or with plunging (the fast solver's polish): each node taken from the heap starts a
//! dive that goes on with one child, the half-plane that the node's solution violates least,
//! until the dive is pruned, infeasible or feasible; the other children wait in the heap. Both
//! orders return the optimum when they finish; they differ in what a budget that stops them
//! early has found: best bound first raises the lower bound evenly and meets feasible plans
//! late, a dive reaches one in about as many nodes as the plan has fixed half-planes.
//!
//! Node QPs: for problems the state-space halves can solve ([`MpcProblem::banded_ok`], the
//! physics-only model) a node's QP is its longitudinal and lateral halves, each memoised by
//! the half-planes of its class; a child adds one half-plane, so it costs one half-QP (the
//! other half is a memo hit). Other (coupled) problems solve the condensed QP of [`super::qp`]
//! by the dual active-set method, each child resuming from its parent's final state (the
//! child's rows are the parent's plus one half-plane at the end), with Clarabel where that
//! fails; their answers are memoised by the half-planes in branching order (the order the
//! state's row indices refer to).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::rc::Rc;

use super::active_set::DualState;

use super::banded::{join, BandedWorkspace};
use super::deadline::Deadline;
use super::problem::{LinRow, MpcProblem, Side};
use super::qp::{QpCounts, QpMethod, QpSolution, QpWorkspace};

/// Violation (m) above which a disjunction counts as violated at a node's solution.
pub(crate) const PAIR_TOL: f64 = 1e-4;
const REL_TOL: f64 = 1e-7;

/// How the exact search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExactStatus {
    /// Proven optimal.
    Optimal,
    /// Proven infeasible (no choice of half-planes admits a solution).
    Infeasible,
    /// Node limit or deadline reached; `best` (if any) is feasible but not proven optimal.
    NodeLimit,
}

/// The order in which the search takes nodes (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum NodeOrder {
    /// Always the open node with the smallest bound.
    BestBound,
    /// Best bound, each taken node followed by a dive through its least violated child.
    Plunging,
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
    /// The search stopped at its deadline (status [`ExactStatus::NodeLimit`]).
    pub deadline_cut: bool,
}

struct Node {
    bound: f64,
    fixed: Vec<(usize, Side)>,
    /// The parent's active-set state (condensed nodes): the child resumes from it.
    warm: Option<Rc<DualState>>,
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
    BranchAndBound::default().solve(prob, node_limit, incumbent)
}

/// A branch-and-bound workspace whose QP solvers are kept between searches (built once, their
/// numbers updated per node).
///
/// Memo: half-QP answers are remembered by their half-planes until [`BranchAndBound::forget`],
/// so several searches on one problem (a short one first, a longer one later) share them. Call
/// `forget` before a search on a different problem.
#[derive(Default)]
pub struct BranchAndBound {
    full: QpWorkspace,
    halves: Box<[BandedWorkspace; 2]>,
    memo: [HashMap<Vec<(usize, Side)>, QpSolution>; 2],
    full_memo: FullMemo,
}

/// Condensed node answers by their half-planes in branching order (the order of the rows the
/// active-set state refers to) with the state for the node's children.
type FullMemo = HashMap<Vec<(usize, Side)>, (QpSolution, Option<Rc<DualState>>)>;

impl std::fmt::Debug for BranchAndBound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BranchAndBound").field("full", &self.full).field("halves", &self.halves).finish()
    }
}

impl BranchAndBound {
    /// A workspace whose condensed nodes are solved by `method` (the default is the
    /// active-set method; [`QpMethod::Clarabel`] is the reference).
    pub fn with_method(method: QpMethod) -> Self {
        Self { full: QpWorkspace::with_method(method), ..Self::default() }
    }

    /// How the workspace's QPs were answered (Clarabel builds and updates, active-set solves).
    pub fn qp_counts(&self) -> QpCounts {
        self.halves.iter().fold(self.full.counts(), |c, h| c + QpCounts { builds: h.builds, updates: h.updates, active_set: 0 })
    }

    /// Branch and bound on `prob`, as [`solve_exact`]; remembered half-QPs are reused (see
    /// the type's docs).
    pub fn solve(&mut self, prob: &MpcProblem, node_limit: usize, incumbent: Option<QpSolution>) -> ExactSolution {
        self.solve_until(prob, node_limit, incumbent, Deadline::NONE, NodeOrder::BestBound)
    }

    /// [`Self::solve`] that also stops when `deadline` passes (checked before each node), in
    /// node order `order`.
    pub(crate) fn solve_until(
        &mut self,
        prob: &MpcProblem,
        node_limit: usize,
        incumbent: Option<QpSolution>,
        deadline: Deadline,
        order: NodeOrder,
    ) -> ExactSolution {
        let mut ws = NodeSolver::new(prob, &mut self.full, &mut self.full_memo, &mut self.halves, &mut self.memo);
        search(prob, node_limit, incumbent, deadline, order, &mut ws)
    }

    /// Forgets the remembered half-QPs (call before a search on another problem).
    pub(crate) fn forget(&mut self) {
        self.memo.iter_mut().for_each(HashMap::clear);
        self.full_memo.clear();
    }
}

/// The shared search loop.
fn search(
    prob: &MpcProblem,
    node_limit: usize,
    incumbent: Option<QpSolution>,
    deadline: Deadline,
    order: NodeOrder,
    ws: &mut NodeSolver<'_>,
) -> ExactSolution {
    let mut best = incumbent.filter(|s| s.is_solved() && prob.max_pair_violation(&s.u) <= PAIR_TOL);
    let mut heap = BinaryHeap::new();
    heap.push(Node { bound: f64::NEG_INFINITY, fixed: Vec::new(), warm: None });
    let mut nodes = 0;
    let prune = |bound: f64, best: &Option<QpSolution>| best.as_ref().is_some_and(|b| bound >= b.cost - REL_TOL * b.cost.abs().max(1.0));
    // The next node of the current dive (plunging only).
    let mut dive: Option<Node> = None;
    while let Some(node) = dive.take().or_else(|| heap.pop()) {
        if prune(node.bound, &best) {
            continue;
        }
        let deadline_cut = nodes > 0 && deadline.passed();
        if nodes >= node_limit || deadline_cut {
            let open_bound = heap.iter().map(|n| n.bound).fold(node.bound, f64::min);
            let lower_bound = best.as_ref().map_or(open_bound, |b| open_bound.min(b.cost));
            return ExactSolution { status: ExactStatus::NodeLimit, best, nodes, lower_bound, deadline_cut };
        }
        nodes += 1;
        let (sol, state) = ws.solve(prob, &node.fixed, node.warm.as_deref());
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
                let sides: Vec<Side> = Side::ALL.into_iter().filter(|side| !prob.side_impossible(i, *side)).collect();
                let next = match order {
                    NodeOrder::BestBound => None,
                    NodeOrder::Plunging => {
                        sides.iter().copied().min_by(|a, b| prob.side_row(i, *a).violation(&sol.u).total_cmp(&prob.side_row(i, *b).violation(&sol.u)))
                    }
                };
                for side in sides {
                    let mut fixed = node.fixed.clone();
                    fixed.push((i, side));
                    let child = Node { bound: sol.cost, fixed, warm: state.clone() };
                    if Some(side) == next {
                        dive = Some(child);
                    } else {
                        heap.push(child);
                    }
                }
            }
        }
    }
    let status = if best.is_some() { ExactStatus::Optimal } else { ExactStatus::Infeasible };
    let lower_bound = best.as_ref().map_or(f64::INFINITY, |b| b.cost);
    ExactSolution { status, best, nodes, lower_bound, deadline_cut: false }
}

/// Solves node QPs: by halves with memos (banded problems) or as one condensed QP.
enum NodeSolver<'a> {
    Full(&'a mut QpWorkspace, Option<&'a mut FullMemo>),
    Split { ws: &'a mut [BandedWorkspace; 2], memo: &'a mut [HashMap<Vec<(usize, Side)>, QpSolution>; 2] },
}

impl<'a> NodeSolver<'a> {
    fn new(
        prob: &MpcProblem,
        full: &'a mut QpWorkspace,
        full_memo: &'a mut FullMemo,
        halves: &'a mut [BandedWorkspace; 2],
        memo: &'a mut [HashMap<Vec<(usize, Side)>, QpSolution>; 2],
    ) -> Self {
        if prob.banded_ok() {
            Self::Split { ws: halves, memo }
        } else {
            Self::Full(full, Some(full_memo))
        }
    }

    /// The QP of the node that fixes `fixed` (every other disjunction dropped); `warm`: the
    /// parent's active-set state (its `fixed` is this one's without the last entry). Returns
    /// this node's state for its children (condensed nodes solved by the active-set method).
    fn solve(&mut self, prob: &MpcProblem, fixed: &[(usize, Side)], warm: Option<&DualState>) -> (QpSolution, Option<Rc<DualState>>) {
        match self {
            Self::Full(ws, memo) => {
                if let Some(hit) = memo.as_ref().and_then(|m| m.get(fixed)) {
                    return hit.clone();
                }
                let extra: Vec<LinRow> = fixed.iter().map(|(i, s)| prob.side_row(*i, *s)).collect();
                let (sol, state) = ws.solve_warm(prob, &extra, warm);
                let answer = (sol, state.map(|b| Rc::new(*b)));
                if let Some(m) = memo {
                    m.insert(fixed.to_vec(), answer.clone());
                }
                answer
            }
            Self::Split { ws, memo } => {
                let mut halves: [Option<QpSolution>; 2] = [None, None];
                for class in 0..2 {
                    let mut key: Vec<(usize, Side)> = fixed.iter().copied().filter(|(_, s)| s.class() == class).collect();
                    key.sort_unstable_by_key(|(i, s)| (*i, *s as u8));
                    let sol = match memo[class].get(&key) {
                        Some(sol) => sol.clone(),
                        None => {
                            let sol = ws[class].solve(prob, class, &key);
                            memo[class].insert(key, sol.clone());
                            sol
                        }
                    };
                    if !sol.is_solved() {
                        return (join(prob, &sol, &sol), None);
                    }
                    halves[class] = Some(sol);
                }
                let [Some(lon), Some(lat)] = halves else { unreachable!("both halves solved") };
                (join(prob, &lon, &lat), None)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Control;
    use crate::model::{PhysicsModel, SocialModel};
    use crate::mpc::{linearise, MpcSettings, Targets};
    use crate::scene::synthetic::SceneSampler;

    /// Branch and bound by memoised banded halves finds the same optimum as branch and bound
    /// over the condensed QP (the reference form), whose nodes are solved both by the
    /// warm-started active-set method and by Clarabel alone, on sampled dense scenes.
    #[test]
    fn split_nodes_find_the_same_optimum_as_condensed_nodes() {
        let settings = MpcSettings { horizon_steps: 10, ..MpcSettings::default() };
        let mut sampler = SceneSampler::new(21);
        let mut compared = 0;
        for _ in 0..20 {
            let scene = sampler.sample();
            let u_ref = vec![Control::zeros(); settings.horizon_steps];
            let targets = Targets::for_scene(&scene, &settings);
            let pred = PhysicsModel::default().predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
            let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
            assert!(prob.banded_ok());
            let split = solve_exact(&prob, 5000, None);
            let mut active_ws = QpWorkspace::default();
            let active = search(&prob, 5000, None, Deadline::NONE, NodeOrder::BestBound, &mut NodeSolver::Full(&mut active_ws, None));
            let mut clarabel_ws = QpWorkspace::with_method(QpMethod::Clarabel);
            let clarabel = search(&prob, 5000, None, Deadline::NONE, NodeOrder::BestBound, &mut NodeSolver::Full(&mut clarabel_ws, None));
            assert!(active_ws.active_set_solves > 0 && active_ws.builds == 0, "active-set nodes, no Clarabel fallback: {active_ws:?}");
            assert_eq!(split.status, active.status);
            assert_eq!(split.status, clarabel.status);
            if let (Some(a), Some(b), Some(c)) = (&split.best, &active.best, &clarabel.best) {
                assert!((a.cost - b.cost).abs() <= 1e-5 * b.cost.abs().max(1.0), "split {} vs condensed active set {}", a.cost, b.cost);
                assert!((c.cost - b.cost).abs() <= 1e-5 * b.cost.abs().max(1.0), "condensed Clarabel {} vs active set {}", c.cost, b.cost);
                compared += 1;
            }
        }
        assert!(compared >= 15, "compared {compared}");
    }

    /// Without a budget both node orders prove the same optimum (or infeasibility).
    #[test]
    fn plunging_finds_the_same_optimum_as_best_bound() {
        let settings = MpcSettings { horizon_steps: 12, ..MpcSettings::default() };
        let mut sampler = SceneSampler::new(5);
        let mut branched = 0;
        for _ in 0..20 {
            let scene = sampler.sample();
            let u_ref = vec![Control::zeros(); settings.horizon_steps];
            let targets = Targets::for_scene(&scene, &settings);
            let pred = PhysicsModel::default().predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
            let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
            let best_bound = BranchAndBound::default().solve_until(&prob, 20_000, None, Deadline::NONE, NodeOrder::BestBound);
            let plunging = BranchAndBound::default().solve_until(&prob, 20_000, None, Deadline::NONE, NodeOrder::Plunging);
            assert_eq!(best_bound.status, plunging.status);
            if let (Some(a), Some(b)) = (&best_bound.best, &plunging.best) {
                assert!((a.cost - b.cost).abs() <= 1e-6 * a.cost.abs().max(1.0), "best bound {} vs plunging {}", a.cost, b.cost);
            }
            branched += usize::from(best_bound.nodes > 1);
        }
        assert!(branched >= 5, "scenes that needed branching: {branched}");
    }
}
