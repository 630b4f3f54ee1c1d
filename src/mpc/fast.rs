//! Fast solver for the closed loop. One planning step's MIQP is solved in three stages, each
//! with a fixed budget (deterministic: the same problem gives the same answer):
//!
//! 1. A short exact search: branch and bound ([`super::exact`]) with at most
//!    `exact_first_nodes` nodes (default 200). Its root is the QP without any collision
//!    constraint; when that optimum is collision-free it is the MIQP's optimum at the cost of
//!    one QP (in about 70 % of the sampled dense scenes of `bench mpc-gap`). A search that
//!    finishes within the budget is proven optimal and ends the step.
//! 2. Otherwise, enumerated candidate manoeuvres, each of which fixes every collision
//!    disjunction, one small convex QP per candidate (in parallel with rayon), and a timing
//!    search around the best one: they always give a feasible plan quickly when one exists
//!    among them.
//! 3. A polish: branch and bound again, seeded with the best candidate as incumbent (which
//!    prunes most of the tree) and the half-QPs already solved in stage 1, within
//!    `polish_nodes` nodes (default 400), plunging (`exact::NodeOrder::Plunging`).
//! 4. A half-plane search from the best plan so far (below), `side_search_moves` rounds
//!    (default 5).
//!
//! These budgets are for separable problems (one half-QP per node). Coupled problems (the
//! learned model) have condensed nodes, each solved by the active-set method of
//! [`super::active_set`] resumed from its parent's state (about 0.3 ms); their budgets
//! (`coupled_nodes`, default 1000 and 400) give the first search more nodes, because coupled
//! scenes that need several hundred nodes were otherwise left to the enumeration (`bench
//! mpc-gap --model`, 1000 scenes: maximum gap 9.9 % and one scene without a plan with (200,
//! 400), none with (1000, 400), on seeds 2 and 7). The polish reuses the first search's nodes
//! (memo by half-planes in branching order), so it continues that tree.
//!
//! Tried and not kept: choosing the topology of coupled problems on a decoupled surrogate (all
//! social blocks zero, neighbours on the model's reactions to the reference plan; banded
//! halves) and solving only the best topologies on the coupled problem. It halved the learned
//! planner's time in SUMO, but on `bench mpc-gap --model` (200 scenes) its worst gap was 212-281 %
//! against 27 % for the stages above, because the coupling moves the optimum to other
//! topologies.
//!
//! Every answer is feasible for the full MIQP, so the fast optimum is an upper bound of the
//! exact one; `bench mpc-gap` measures the gap against an unbudgeted branch and bound.
//!
//! Why this order: measured on 1000 sampled dense scenes (N = 25), the enumeration alone took
//! about 22 ms per scene on one core and missed the optimum by up to 152 % (pass-and-return,
//! escapes after a change, gaps its timing search does not reach), while the exact search with
//! banded half-QPs took 7 ms on average (median one node). The budgets bound the worst case;
//! the enumeration guarantees an incumbent when the search alone would not finish.
//!
//! The candidates ([`Manoeuvre`]: a lane to keep or change to, an insertion gap, an entry and a
//! clearance step) and the half-planes each fixes are enumerated in [`super::candidates`].
//!
//! Timing search: the switch between lateral and longitudinal half-planes is a per-step
//! decision, and costs are sensitive to it (a step too early means braking for a car still
//! alongside). From the cheapest lane-change candidate a pattern search moves the entry step,
//! the clearance step, both, or the entry behind/ahead of one target-lane neighbour, by one step
//! (all moves probed in parallel, the best repeated while it improves), for
//! `timing_search_moves` rounds.
//!
//! Polish order: best bound first, a budgeted search spends its nodes raising the lower bound
//! and meets feasible plans only near the end. Scene 681 of `bench mpc-gap` (seed 2; since the
//! physics model's reactions are anchored at the present, commit 90942f2) is a pass-and-return:
//! change left, overtake the own lane's leader (braking for the reference plan's ego, which
//! drives into it) and the right lane's leader, come back towards the route lane. No single
//! lane change expresses it (best manoeuvre 54641 against the optimum 41241, +32.5 %) and best
//! bound first finds it only at its 1293rd node, with or without the incumbent; a plunging polish
//! finds it within its 400 nodes (`tests::pass_and_return_is_found_within_the_budgets`).
//!
//! Half-plane search: the plan's topology is the side of every pair where it has the most margin
//! (`sides_at`); per neighbour that is a sequence of sides over the steps (behind, then left
//! of, then ahead, ...). A move shifts one switch of one neighbour's sequence by one step (the
//! pair before the switch takes the later side or the pair after it the earlier one); every move
//! is probed (one QP each, separable halves from the step's memo, in parallel), the best kept
//! while it improves. The timing search does this for the entry and clearance steps of a lane
//! change; this search does it for any plan and any neighbour: seed 3's scene 681 needed the own
//! lane's leader cleared one step later than its follower (+1.45 % -> +0.09 %).
//!
//! Separable problems (the physics-only model: neighbours do not respond to U inside the QP, so
//! no cost term or row couples accelerations and steering): each candidate, and each branch and
//! bound node, splits into a longitudinal QP in the N accelerations and a lateral QP in the N
//! steering angles, solved in the fixed-pattern state-space form of [`super::banded`]; equal
//! halves are solved once per planning step. Coupled problems (the learned model) solve the
//! condensed QP of [`super::qp`] (active set first, Clarabel with lazy rows where it fails).
//!
//! Iterations ([`plan_fast`]): round 0 linearises once around a reference plan (the previous
//! plan shifted by one step) and solves stages 1-3 against that shared model answer; each
//! further round (up to `model_iterations`, default 2) re-queries the model with the
//! `refine_top` cheapest candidates' own plans in one batch, re-linearises each around its own
//! plan (speeds in A, B and the reactions U_surr), and re-solves with the same topology (an
//! enumerated candidate's manoeuvre, judged again on the new prediction; a branch-and-bound
//! plan's half-planes, each pair on the side where the plan had the most margin). After the
//! second round the
//! reactions the plan is judged against are the model's reactions *to that plan*, which is what
//! the leader-follower formulation asks for; more rounds are possible but were not needed for
//! the tests and cost one batched model query plus `refine_top` QPs each.
//!
//! Deadline (anytime): each step has `deadline_ms` (default 50 ms, wall clock). The first
//! exact search stops at half of it; past the deadline the enumeration solves only the
//! keep-lane candidate, the timing search and the polish stop, and no refinement round starts
//! that would end past it (estimated from round 0's model time), so the step returns the best plan found so far (a proven optimum only when the first
//! search finished). The model query and the keep-lane QP always run. Whether the deadline cut
//! a step is in [`FastStats::deadline_cut`].

use rayon::prelude::*;

use crate::dynamics::{Control, N_VEH};
use crate::model::{ModelError, SocialModel};
use crate::scene::Scene;

use super::banded::{join, solve_both, BandedWorkspace};
use super::candidates::{enumerate, manoeuvre_sides, Manoeuvre};
use super::deadline::Deadline;
use super::exact::{BranchAndBound, ExactSolution, ExactStatus, NodeOrder};
use super::problem::{linearise, LinRow, MpcProblem, Side, Targets};
use super::qp::{QpCounts, QpSolution, QpWorkspace};
use super::settings::MpcSettings;

/// A manoeuvre's half-planes as rows (moved to [`super::candidates`]; kept here for the
/// integration tests, which use it through this module).
pub use super::candidates::manoeuvre_rows;

/// One candidate's result.
#[derive(Debug, Clone)]
pub struct CandidateResult {
    /// The manoeuvre (for a branch-and-bound plan: the manoeuvre it improved on).
    pub manoeuvre: Manoeuvre,
    /// Where the plan came from.
    pub origin: Origin,
    /// For plans not described by a manoeuvre: the half-plane of every pair, chosen where the
    /// plan has the most margin (what the refinement rounds keep fixed).
    pub sides: Option<Vec<(usize, Side)>>,
    /// Its QP's answer.
    pub solution: QpSolution,
}

/// How the fast solver found a candidate plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// One of the enumerated manoeuvres (or the timing search's moves).
    Enumerated,
    /// The optimum without any collision constraint, which happened to be collision-free: the
    /// MIQP's optimum (branch and bound's root node).
    Unconstrained,
    /// The budgeted branch and bound: the first search (proven optimal) or the polish seeded
    /// with the best manoeuvre.
    BranchAndBound,
    /// The half-plane search from the best plan of the stages before it.
    SideSearch,
}

impl CandidateResult {
    fn enumerated(manoeuvre: Manoeuvre, solution: QpSolution) -> Self {
        Self { manoeuvre, origin: Origin::Enumerated, sides: None, solution }
    }

    /// A human-readable description for plan status and explanation traces.
    pub(crate) fn describe(&self) -> String {
        match self.origin {
            Origin::Enumerated => self.manoeuvre.to_string(),
            Origin::Unconstrained => "unconstrained optimum (no conflict)".to_string(),
            Origin::BranchAndBound => format!("branch and bound, improving on {}", self.manoeuvre),
            Origin::SideSearch => format!("half-plane search, improving on {}", self.manoeuvre),
        }
    }
}

/// For each pair of `prob` that can be violated, the half-plane with the largest margin at `u`.
pub(crate) fn sides_at(prob: &MpcProblem, u: &[f64]) -> Vec<(usize, Side)> {
    let mut out = Vec::new();
    for (i, p) in prob.pairs.iter().enumerate() {
        if p.always_satisfied {
            continue;
        }
        let (ds, dy) = prob.pair_offsets(i, u);
        let margins =
            [(Side::EgoBehind, ds - p.s_ref), (Side::EgoAhead, -ds - p.s_ref), (Side::EgoRight, dy - p.y_ref), (Side::EgoLeft, -dy - p.y_ref)];
        let best = margins.iter().max_by(|a, b| a.1.total_cmp(&b.1)).expect("four sides").0;
        out.push((i, best));
    }
    out
}

/// The half-plane sets one step from `sides` (pair order, as [`sides_at`] gives them): for two
/// consecutive listed pairs of one neighbour on different sides, the earlier pair takes the
/// later one's side or the later pair the earlier one's (the switch one step earlier or later).
fn switch_moves(prob: &MpcProblem, sides: &[(usize, Side)]) -> Vec<Vec<(usize, Side)>> {
    let mut out = Vec::new();
    for w in 1..sides.len() {
        let ((i, a), (j, b)) = (sides[w - 1], sides[w]);
        if a == b || prob.pairs[i].slot != prob.pairs[j].slot {
            continue;
        }
        for (pos, pair, side) in [(w - 1, i, b), (w, j, a)] {
            if !prob.side_impossible(pair, side) {
                let mut s = sides.to_vec();
                s[pos].1 = side;
                out.push(s);
            }
        }
    }
    out
}

/// A pool of QP workspaces, one per candidate index, kept across planning steps, plus pools for
/// the halves of separable problems.
#[derive(Debug, Default)]
pub struct FastSolver {
    workspaces: Vec<(QpWorkspace, [BandedWorkspace; 2])>,
    halves: [Vec<BandedWorkspace>; 2],
    /// Branch and bound for the root check and the polish.
    bnb: BranchAndBound,
    /// Solved halves of the problem of the current [`Self::solve_fixed`] (cleared at its start;
    /// read only for that problem's candidates, see [`Self::solve_candidates`]).
    memo: [std::collections::HashMap<Vec<(usize, Side)>, QpSolution>; 2],
    /// The step's deadline, and the earlier one of its first exact search (set by
    /// [`plan_fast`]; none when [`Self::solve_fixed`] is called directly).
    deadline: Deadline,
    first_deadline: Deadline,
}

/// What a stage of [`FastSolver::solve_fixed`], or the solves of a refinement round, did; the
/// stages' reports add up to one planning step's part of [`FastStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct StageReport {
    /// The deadline cut the stage short (a QP skipped, a search or a probe round stopped).
    pub(crate) cut: bool,
    /// Branch-and-bound nodes solved.
    pub(crate) nodes: usize,
    /// The step went past the first exact search (enumeration, timing search, polish, half-plane
    /// search).
    pub(crate) enumerated: bool,
}

impl StageReport {
    /// A stage the deadline skipped or stopped.
    const CUT: Self = Self { cut: true, nodes: 0, enumerated: false };

    /// A branch-and-bound search's nodes and deadline cut.
    fn search(found: &ExactSolution) -> Self {
        Self { cut: found.deadline_cut, nodes: found.nodes, enumerated: false }
    }
}

impl std::ops::AddAssign for StageReport {
    fn add_assign(&mut self, o: Self) {
        self.cut |= o.cut;
        self.nodes += o.nodes;
        self.enumerated |= o.enumerated;
    }
}

impl FastSolver {
    /// How the pool's QPs were answered (Clarabel builds and updates, active-set solves).
    pub fn qp_counts(&self) -> QpCounts {
        let full = self.workspaces.iter().fold(QpCounts::default(), |c, (w, _)| c + w.counts());
        let banded = self.workspaces.iter().flat_map(|(_, h)| h.iter()).chain(self.halves.iter().flatten());
        let c = banded.fold(full, |c, w| c + QpCounts { builds: w.builds, updates: w.updates, active_set: 0 });
        c + self.bnb.qp_counts()
    }

    /// Separable case: candidates of one problem share halves, so each distinct longitudinal
    /// and lateral half-plane set is solved once (a QP in N variables), then combined.
    fn solve_separable(
        &mut self,
        scene: &Scene,
        prob: &MpcProblem,
        u_ref: &[f64],
        jobs: &[(usize, Manoeuvre)],
        parallel: bool,
    ) -> (Vec<(usize, CandidateResult)>, StageReport) {
        let sides: Vec<(usize, Vec<(usize, Side)>)> = jobs.iter().map(|(slot, m)| (*slot, manoeuvre_sides(scene, prob, m, u_ref))).collect();
        let (sols, report) = self.solve_sides_separable(prob, &sides, parallel);
        (jobs.iter().zip(sols).map(|((slot, m), solution)| (*slot, CandidateResult::enumerated(*m, solution))).collect(), report)
    }

    /// The QPs of the half-plane sets `jobs` = (candidate index, sides) of the separable problem
    /// of the current [`Self::solve_fixed`]: each distinct half solved once (memo `self.memo`).
    fn solve_sides_separable(&mut self, prob: &MpcProblem, jobs: &[(usize, Vec<(usize, Side)>)], parallel: bool) -> (Vec<QpSolution>, StageReport) {
        let mut keys: [Vec<Vec<(usize, Side)>>; 2] = [Vec::new(), Vec::new()];
        let mut index: [std::collections::HashMap<Vec<(usize, Side)>, usize>; 2] = Default::default();
        let mut per_job: Vec<[usize; 2]> = Vec::with_capacity(jobs.len());
        for (_, sides) in jobs {
            let mut ids = [0usize; 2];
            for class in 0..2 {
                let key: Vec<(usize, Side)> = sides.iter().copied().filter(|(_, s)| s.class() == class).collect();
                let next = keys[class].len();
                ids[class] = *index[class].entry(key.clone()).or_insert_with(|| {
                    keys[class].push(key);
                    next
                });
            }
            per_job.push(ids);
        }
        let mut tasks: Vec<(usize, usize, BandedWorkspace)> = Vec::new();
        for class in 0..2 {
            if self.halves[class].len() < keys[class].len() {
                self.halves[class].resize_with(keys[class].len(), BandedWorkspace::default);
            }
            for i in 0..keys[class].len() {
                if !self.memo[class].contains_key(&keys[class][i]) {
                    tasks.push((class, i, std::mem::take(&mut self.halves[class][i])));
                }
            }
        }
        // Past the deadline only the halves of candidate 0 (keep the lane) are still solved.
        let first_ids = jobs.iter().zip(&per_job).find(|((slot, _), _)| *slot == 0).map(|(_, ids)| *ids);
        let deadline = self.deadline;
        let run = |(class, i, ws): &mut (usize, usize, BandedWorkspace)| {
            if first_ids.is_none_or(|ids| ids[*class] != *i) && deadline.passed() {
                return None;
            }
            Some(ws.solve(prob, *class, &keys[*class][*i]))
        };
        let sols: Vec<Option<QpSolution>> = if parallel { tasks.par_iter_mut().map(run).collect() } else { tasks.iter_mut().map(run).collect() };
        let mut report = StageReport::default();
        for ((class, i, ws), sol) in tasks.into_iter().zip(sols) {
            self.halves[class][i] = ws;
            match sol {
                Some(sol) => {
                    self.memo[class].insert(keys[class][i].clone(), sol);
                }
                None => report.cut = true,
            }
        }
        let memo = &self.memo;
        let sols = per_job
            .into_iter()
            .map(|ids| match (memo[0].get(&keys[0][ids[0]]), memo[1].get(&keys[1][ids[1]])) {
                (Some(a), Some(b)) => join(prob, a, b),
                _ => QpSolution::unsolved(),
            })
            .collect();
        (sols, report)
    }

    /// Local search on the half-planes of `start`'s plan (see the module docs, "Half-plane
    /// search"): from the side of every pair where the plan has the most margin, move one
    /// neighbour's switch between two sides by one step, every such move probed (one QP each),
    /// the best kept while it improves, for at most `rounds` rounds. Returns the improving plans.
    fn side_search(
        &mut self,
        scene: &Scene,
        prob: &MpcProblem,
        start: &CandidateResult,
        rounds: usize,
        parallel: bool,
    ) -> (Vec<CandidateResult>, StageReport) {
        let mut current = CandidateResult { origin: Origin::SideSearch, sides: Some(sides_at(prob, &start.solution.u)), ..start.clone() };
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        let mut report = StageReport::default();
        let mut probes = vec![current.sides.clone().expect("set above")];
        seen.insert(probes[0].clone());
        for round in 0..=rounds {
            if self.deadline.passed() {
                report.cut = true;
                break;
            }
            if round > 0 {
                probes = switch_moves(prob, current.sides.as_deref().expect("set")).into_iter().filter(|p| seen.insert(p.clone())).collect();
            }
            if probes.is_empty() {
                break;
            }
            // Candidate indices from 1: past the deadline none of them is solved (0 is the
            // keep-lane candidate, the plan of last resort).
            let jobs: Vec<(usize, Vec<(usize, Side)>)> = probes.drain(..).enumerate().map(|(i, p)| (i + 1, p)).collect();
            let solved: Vec<(Vec<(usize, Side)>, QpSolution)> = if prob.banded_ok() {
                let (sols, r) = self.solve_sides_separable(prob, &jobs, parallel);
                report += r;
                jobs.into_iter().map(|(_, p)| p).zip(sols).collect()
            } else {
                let cands = jobs.into_iter().map(|(i, p)| (i, prob, CandidateResult { sides: Some(p), ..current.clone() }, Vec::new())).collect();
                let (solved, r) = self.solve_candidates(scene, cands, parallel);
                report += r;
                solved.into_iter().map(|(_, c)| (c.sides.expect("kept"), c.solution)).collect()
            };
            let best = solved.into_iter().filter(|(_, s)| s.is_solved()).min_by(|a, b| a.1.cost.total_cmp(&b.1.cost));
            match best.filter(|(_, s)| s.cost < current.solution.cost - 1e-9 * current.solution.cost.abs().max(1.0)) {
                Some((sides, solution)) => {
                    current = CandidateResult { sides: Some(sides), solution, ..current };
                    out.push(current.clone());
                }
                // The start's own half-planes (round 0) need not improve on it; a move must.
                None if round > 0 => break,
                None => {}
            }
        }
        (out, report)
    }

    /// Solves the manoeuvres `jobs` = (candidate index, manoeuvre) of the problem `prob` of the
    /// current [`Self::solve_fixed`] (lanes judged on `u_ref`), in parallel if `parallel`.
    /// Separable problems share halves through `self.memo`, which holds that problem's halves
    /// only.
    fn solve_jobs(
        &mut self,
        scene: &Scene,
        prob: &MpcProblem,
        u_ref: &[f64],
        jobs: Vec<(usize, Manoeuvre)>,
        parallel: bool,
    ) -> (Vec<(usize, CandidateResult)>, StageReport) {
        if prob.banded_ok() {
            return self.solve_separable(scene, prob, u_ref, &jobs, parallel);
        }
        let jobs = jobs.into_iter().map(|(i, m)| (i, prob, CandidateResult::enumerated(m, QpSolution::unsolved()), u_ref.to_vec())).collect();
        self.solve_candidates(scene, jobs, parallel)
    }

    /// Solves jobs (candidate index, problem, candidate whose topology to keep, u_ref for lane
    /// judgement): enumerated candidates by their manoeuvre, others by their fixed sides. Each
    /// job's QP is solved against its own problem (never from `self.memo`, which belongs to the
    /// problem of the last [`Self::solve_fixed`]: a refinement round's re-linearised problems
    /// would otherwise get round 0's answers back).
    fn solve_candidates(
        &mut self,
        scene: &Scene,
        jobs: Vec<(usize, &MpcProblem, CandidateResult, Vec<f64>)>,
        parallel: bool,
    ) -> (Vec<(usize, CandidateResult)>, StageReport) {
        let need = jobs.iter().map(|j| j.0 + 1).max().unwrap_or(0);
        if self.workspaces.len() < need {
            self.workspaces.resize_with(need, Default::default);
        }
        type Slot = (QpWorkspace, [BandedWorkspace; 2]);
        let mut taken: Vec<(usize, &MpcProblem, CandidateResult, Vec<f64>, Slot)> =
            jobs.into_iter().map(|(i, p, c, u)| (i, p, c, u, std::mem::take(&mut self.workspaces[i]))).collect();
        let deadline = self.deadline;
        let skipped = std::sync::atomic::AtomicBool::new(false);
        let run = |(i, p, c, u, (ws, banded)): &mut (usize, &MpcProblem, CandidateResult, Vec<f64>, Slot)| {
            // Past the deadline only candidate 0 (keep the lane) is still solved: the plan of last resort.
            if *i > 0 && deadline.passed() {
                skipped.store(true, std::sync::atomic::Ordering::Relaxed);
                return (*i, CandidateResult { solution: QpSolution::unsolved(), ..c.clone() });
            }
            let sides = match &c.sides {
                Some(sides) => sides.clone(),
                None => manoeuvre_sides(scene, p, &c.manoeuvre, u),
            };
            let solution = if p.banded_ok() {
                solve_both(banded, p, &sides)
            } else {
                let rows: Vec<LinRow> = sides.iter().map(|(pi, side)| p.side_row(*pi, *side)).collect();
                ws.solve(p, &rows)
            };
            (*i, CandidateResult { solution, ..c.clone() })
        };
        let results: Vec<(usize, CandidateResult)> =
            if parallel { taken.par_iter_mut().map(run).collect() } else { taken.iter_mut().map(run).collect() };
        for (i, _, _, _, ws) in taken {
            self.workspaces[i] = ws;
        }
        (results, StageReport { cut: skipped.into_inner(), ..StageReport::default() })
    }

    /// Solves every candidate against one fixed problem (no model re-query): the form compared
    /// with the exact solver. Returns all candidates' results in enumeration order.
    pub fn solve_fixed(&mut self, scene: &Scene, settings: &MpcSettings, prob: &MpcProblem, u_ref: &[f64]) -> Vec<CandidateResult> {
        self.solve_stages(scene, settings, prob, u_ref).0
    }

    /// [`Self::solve_fixed`] with the stages' reports added up.
    pub(crate) fn solve_stages(
        &mut self,
        scene: &Scene,
        settings: &MpcSettings,
        prob: &MpcProblem,
        u_ref: &[f64],
    ) -> (Vec<CandidateResult>, StageReport) {
        self.memo.iter_mut().for_each(|m| m.clear());
        self.bnb.forget();
        let (first_nodes, polish_nodes) = settings.node_budgets(prob.banded_ok());
        let mut report = StageReport::default();
        if first_nodes > 0 {
            let (proven, r) = self.first_search(prob, first_nodes);
            report += r;
            if let Some(proven) = proven {
                return (vec![proven], report);
            }
        }
        report.enumerated = true;
        let (mut results, r) = self.solve_enumerated(scene, settings, prob, u_ref);
        report += r;
        if polish_nodes > 0 {
            let (found, r) = self.polish(prob, polish_nodes, &results);
            report += r;
            results.extend(found);
        }
        if settings.side_search_moves > 0 {
            if self.deadline.passed() {
                report += StageReport::CUT;
            } else if let Some(best) = cheapest(&results).cloned() {
                let (found, r) = self.side_search(scene, prob, &best, settings.side_search_moves, settings.parallel);
                report += r;
                results.extend(found);
            }
        }
        (results, report)
    }

    /// Stage 1, the short exact search: when the optimum without collision constraints is
    /// collision-free, or a few branchings prove the optimum, nothing else is needed. Returns
    /// the proven optimum, if the search finished with one.
    fn first_search(&mut self, prob: &MpcProblem, nodes: usize) -> (Option<CandidateResult>, StageReport) {
        let first = self.bnb.solve_until(prob, nodes, None, self.first_deadline, NodeOrder::BestBound);
        let report = StageReport::search(&first);
        let proven = match (first.status, first.best) {
            (ExactStatus::Optimal, Some(sol)) => {
                let origin = if first.nodes == 1 { Origin::Unconstrained } else { Origin::BranchAndBound };
                Some(CandidateResult { manoeuvre: keep_lane(prob.n), origin, sides: Some(sides_at(prob, &sol.u)), solution: sol })
            }
            _ => None,
        };
        (proven, report)
    }

    /// Stage 3, the polish: branch and bound seeded with the cheapest of `results`, within
    /// `nodes` nodes, plunging: its dives meet better plans than best bound first, which a
    /// budget stops while it is still raising the bound (see the module docs). Returns its plan
    /// if it is cheaper.
    fn polish(&mut self, prob: &MpcProblem, nodes: usize, results: &[CandidateResult]) -> (Option<CandidateResult>, StageReport) {
        if self.deadline.passed() {
            return (None, StageReport::CUT);
        }
        let best = cheapest(results);
        let incumbent = best.map(|b| b.solution.clone());
        let found = self.bnb.solve_until(prob, nodes, incumbent, self.deadline, NodeOrder::Plunging);
        let report = StageReport::search(&found);
        let better = found.best.filter(|sol| best.is_none_or(|b| sol.cost < b.solution.cost - 1e-9 * b.solution.cost.abs().max(1.0))).map(|sol| {
            let manoeuvre = best.map_or(keep_lane(prob.n), |b| b.manoeuvre);
            CandidateResult { manoeuvre, origin: Origin::BranchAndBound, sides: Some(sides_at(prob, &sol.u)), solution: sol }
        });
        (better, report)
    }

    /// Stage 2, the enumerated candidates and the timing search (see the module docs).
    fn solve_enumerated(&mut self, scene: &Scene, settings: &MpcSettings, prob: &MpcProblem, u_ref: &[f64]) -> (Vec<CandidateResult>, StageReport) {
        let mut cands = enumerate(scene, settings, prob, u_ref);
        // Candidates that fix the same half-planes are the same QP: keep the first.
        let mut seen = std::collections::HashSet::new();
        cands.retain(|m| seen.insert(manoeuvre_sides(scene, prob, m, u_ref)));
        let jobs = cands.iter().enumerate().map(|(i, m)| (i, *m)).collect();
        let (mut r, mut report) = self.solve_jobs(scene, prob, u_ref, jobs, settings.parallel);
        r.sort_by_key(|(i, _)| *i);
        let mut results: Vec<CandidateResult> = r.into_iter().map(|(_, c)| c).collect();
        // Timing search: from the cheapest lane-change candidate, move its entry and clearance
        // steps by one while that lowers the cost (each probe one QP, probes in parallel).
        let mut slot = cands.len();
        let start = results
            .iter()
            .filter(|c| c.solution.is_solved() && c.manoeuvre.lane_change != 0)
            .min_by(|a, b| a.solution.cost.total_cmp(&b.solution.cost))
            .cloned();
        if let Some(mut current) = start {
            // Moves: (start, end, neighbour slot for a per-neighbour entry shift or 0, step).
            let n = prob.n as i64;
            let apply = |m: &Manoeuvre, mv: (i64, i64, usize, i8)| -> Option<Manoeuvre> {
                let (ds, de, j, dj) = mv;
                let (st, en) = (m.start_step as i64 + ds, m.end_step as i64 + de);
                if st < 0 || st >= n || en < st || en > n {
                    return None;
                }
                let mut probe = Manoeuvre { start_step: st as usize, end_step: en as usize, ..*m };
                if j > 0 {
                    probe.enter_shift[j] = probe.enter_shift[j].saturating_add(dj);
                    let e = st + i64::from(probe.enter_shift[j]);
                    if e < 0 || e >= n {
                        return None;
                    }
                }
                Some(probe)
            };
            let mut all_moves: Vec<(i64, i64, usize, i8)> =
                vec![(-1, 0, 0, 0), (1, 0, 0, 0), (0, -1, 0, 0), (0, 1, 0, 0), (-1, -1, 0, 0), (1, 1, 0, 0)];
            for j in 1..N_VEH {
                all_moves.push((0, 0, j, -1));
                all_moves.push((0, 0, j, 1));
            }
            // Pattern search: probe every move, then repeat the best one while it keeps
            // improving; start over from there, for `timing_search_moves` full rounds.
            for _ in 0..settings.timing_search_moves {
                if self.deadline.passed() {
                    report.cut = true;
                    break;
                }
                let mut probes = Vec::new();
                let mut probe_moves = Vec::new();
                for &mv in &all_moves {
                    if let Some(p) = apply(&current.manoeuvre, mv) {
                        if seen.insert(manoeuvre_sides(scene, prob, &p, u_ref)) {
                            probes.push(p);
                            probe_moves.push(mv);
                        }
                    }
                }
                if probes.is_empty() {
                    break;
                }
                let jobs = probes.iter().enumerate().map(|(i, p)| (slot + i, *p)).collect();
                slot += probes.len();
                let (solved, r) = self.solve_jobs(scene, prob, u_ref, jobs, settings.parallel);
                report += r;
                let best = solved
                    .iter()
                    .zip(&probe_moves)
                    .filter(|((_, c), _)| c.solution.is_solved())
                    .min_by(|a, b| a.0 .1.solution.cost.total_cmp(&b.0 .1.solution.cost))
                    .map(|((_, c), mv)| (c.clone(), *mv));
                results.extend(solved.into_iter().map(|(_, c)| c));
                let Some((b, mv)) = best.filter(|(b, _)| b.solution.cost < current.solution.cost - 1e-9) else { break };
                current = b;
                // Line search along the improving move.
                while let Some(p) = apply(&current.manoeuvre, mv) {
                    if self.deadline.passed() {
                        report.cut = true;
                        break;
                    }
                    if !seen.insert(manoeuvre_sides(scene, prob, &p, u_ref)) {
                        break;
                    }
                    let (solved, r) = self.solve_jobs(scene, prob, u_ref, vec![(slot, p)], settings.parallel);
                    report += r;
                    slot += 1;
                    let c = solved.into_iter().next().expect("one job").1;
                    results.push(c.clone());
                    if c.solution.is_solved() && c.solution.cost < current.solution.cost - 1e-9 {
                        current = c;
                    } else {
                        break;
                    }
                }
            }
        }
        (results, report)
    }
}

/// The label of plans that no manoeuvre describes (the first search's optimum; a polish without
/// an incumbent): keep the lane.
fn keep_lane(n: usize) -> Manoeuvre {
    Manoeuvre { lane_change: 0, start_step: n, end_step: n, gap: 0, ahead_of: [false; N_VEH], enter_shift: [0; N_VEH] }
}

/// The cheapest solved candidate.
pub fn cheapest(results: &[CandidateResult]) -> Option<&CandidateResult> {
    results.iter().filter(|c| c.solution.is_solved()).min_by(|a, b| a.solution.cost.total_cmp(&b.solution.cost))
}

/// Timings and counts of one fast planning step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FastStats {
    /// Time spent in model queries (ms).
    pub model_ms: f64,
    /// Time spent linearising, condensing and solving QPs (ms).
    pub mpc_ms: f64,
    /// Candidate plans of round 0: enumerated manoeuvres, timing-search probes and
    /// branch-and-bound plans.
    pub candidates: usize,
    /// Candidates feasible after the last round.
    pub feasible: usize,
    /// Candidate plans solved over all rounds. Not a QP count: a separable candidate is two
    /// half-QPs, often memo hits, and a branch-and-bound plan stands for many node QPs; the QPs
    /// actually solved are in [`FastSolver::qp_counts`].
    pub candidate_solves: usize,
    /// Model query rounds run.
    pub rounds: usize,
    /// The per-step deadline cut the search short (a stage skipped or stopped early).
    pub deadline_cut: bool,
    /// Branch-and-bound nodes of round 0 (first search and polish).
    pub nodes: usize,
    /// Round 0 went past the first exact search (enumeration, timing search, polish).
    pub enumerated: bool,
}

/// The fast solver's answer for one planning step.
#[derive(Debug, Clone)]
pub struct FastOutcome {
    /// The chosen candidate and its (final-round) solution; `None` if none was feasible.
    pub chosen: Option<CandidateResult>,
    /// The problem the chosen solution was solved against (for diagnostics).
    pub problem: Option<MpcProblem>,
    /// The model's social matrices for the chosen plan's final round.
    pub social: Option<crate::dynamics::SocialMatrices>,
    /// Timings and counts.
    pub stats: FastStats,
}

fn to_controls(u: &[f64]) -> Vec<Control> {
    u.chunks(2).map(|c| Control::new(c[0], c[1])).collect()
}

/// Share of the per-step deadline the first exact search may use.
const FIRST_SEARCH_SHARE: f64 = 0.5;

/// One planning step with the fast solver and the model-query iterations of the module docs,
/// within `settings.deadline_ms` (see the module docs, "Deadline").
pub fn plan_fast<M: SocialModel + ?Sized>(
    solver: &mut FastSolver,
    model: &M,
    scene: &Scene,
    settings: &MpcSettings,
    u_ref: &[Control],
    delta_prev: Option<f64>,
) -> Result<FastOutcome, ModelError> {
    let mut stats = FastStats::default();
    let targets = Targets { delta_prev, ..Targets::for_scene(scene, settings) };
    let t0 = std::time::Instant::now();
    solver.deadline = Deadline::after_ms(t0, settings.deadline_ms);
    // The first exact search gets half the step: the enumeration after it guarantees a plan.
    solver.first_deadline = Deadline::after_ms(t0, FIRST_SEARCH_SHARE * settings.deadline_ms);
    let preds = model.predict(scene, &[u_ref.to_vec()])?;
    stats.model_ms += t0.elapsed().as_secs_f64() * 1e3;
    let t1 = std::time::Instant::now();
    let u_flat: Vec<f64> = u_ref.iter().flat_map(|c| [c[0], c[1]]).collect();
    let prob0 = linearise(scene, settings, &preds[0], u_ref, &targets);
    let (results, report) = solver.solve_stages(scene, settings, &prob0, &u_flat);
    stats.candidates = results.len();
    stats.candidate_solves += results.len();
    stats.rounds = 1;
    (stats.deadline_cut, stats.nodes, stats.enumerated) = (report.cut, report.nodes, report.enumerated);
    stats.mpc_ms += t1.elapsed().as_secs_f64() * 1e3;
    // (candidate index, result, its problem and social matrices) of the current round's
    // survivors; `None`: round 0's, shared (about 0.3 MB a problem at N = 25: not cloned).
    type Survivor = (usize, CandidateResult, Option<(MpcProblem, crate::dynamics::SocialMatrices)>);
    let mut survivors: Vec<Survivor> = {
        let mut idx: Vec<usize> = (0..results.len()).filter(|&i| results[i].solution.is_solved()).collect();
        idx.sort_by(|a, b| results[*a].solution.cost.total_cmp(&results[*b].solution.cost));
        idx.truncate(if settings.model_iterations > 1 { settings.refine_top } else { 1 });
        idx.into_iter().map(|i| (i, results[i].clone(), None)).collect()
    };
    let round0 = (prob0, preds.into_iter().next().expect("one prediction").matrices);
    for _round in 1..settings.model_iterations {
        if survivors.is_empty() {
            break;
        }
        // A round costs about one model query per plan (round 0's time as the estimate): one
        // that would end past the deadline is not started; round 0's plans (judged on the
        // reference plan's prediction) stand.
        if solver.deadline.left_ms() < stats.model_ms * survivors.len() as f64 {
            stats.deadline_cut = true;
            break;
        }
        let plans: Vec<Vec<Control>> = survivors.iter().map(|s| to_controls(&s.1.solution.u)).collect();
        let t0 = std::time::Instant::now();
        let preds = model.predict(scene, &plans)?;
        stats.model_ms += t0.elapsed().as_secs_f64() * 1e3;
        let t1 = std::time::Instant::now();
        let probs: Vec<MpcProblem> = if settings.parallel {
            plans.par_iter().zip(&preds).map(|(p, pr)| linearise(scene, settings, pr, p, &targets)).collect()
        } else {
            plans.iter().zip(&preds).map(|(p, pr)| linearise(scene, settings, pr, p, &targets)).collect()
        };
        let jobs = survivors.iter().zip(&probs).map(|(s, p)| (s.0, p, s.1.clone(), s.1.solution.u.clone())).collect();
        let (solved, report) = solver.solve_candidates(scene, jobs, settings.parallel);
        stats.deadline_cut |= report.cut;
        stats.candidate_solves += solved.len();
        stats.rounds += 1;
        let mut next = Vec::new();
        for (((i, res), prob), pred) in solved.into_iter().zip(probs).zip(preds) {
            if res.solution.is_solved() {
                next.push((i, res, Some((prob, pred.matrices))));
            }
        }
        stats.mpc_ms += t1.elapsed().as_secs_f64() * 1e3;
        if next.is_empty() && report.cut {
            // The deadline skipped this round's QPs: the previous round's plans stand.
            break;
        }
        survivors = next;
    }
    stats.feasible = survivors.len();
    let best = survivors.into_iter().min_by(|a, b| a.1.solution.cost.total_cmp(&b.1.solution.cost));
    Ok(match best {
        Some((_, res, own)) => {
            let (prob, social) = own.unwrap_or(round0);
            FastOutcome { chosen: Some(res), problem: Some(prob), social: Some(social), stats }
        }
        None => FastOutcome { chosen: None, problem: None, social: None, stats },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::State;
    use crate::model::PhysicsModel;
    use crate::mpc::solve_exact;
    use crate::scene::synthetic::{car, corridor_scene, lane_centre};
    use crate::scene::SceneVehicle;

    /// A corridor scene with the auxiliary lane and the route lane 0 (right of the ego's lane
    /// 1), as `SceneSampler` makes them: the ego (s, v, y, psi) with a constant-velocity
    /// history, neighbours `(slot, s, v, y)`.
    fn scene(ego: [f64; 4], neighbours: &[(usize, f64, f64, f64)]) -> Scene {
        let [s, v, y, psi] = ego;
        let ego = SceneVehicle { state: State::new(s, v, y, psi), state_prev: State::new(s - 0.2 * v, v, y, psi), ..car(0.0, 0.0, 0.0) };
        let mut vehicles = [None; N_VEH];
        vehicles[0] = Some(ego);
        for &(slot, s, v, y) in neighbours {
            vehicles[slot] = Some(car(s, v, y));
        }
        corridor_scene(vehicles, lane_centre(0), true)
    }

    /// The fast solver's plan (no deadline) and the exact optimum of `scene`'s MIQP, with the
    /// cheapest plan of the enumeration stage alone. Without the merge speed: the scenes were
    /// found hard (by `bench mpc-gap`) under the cost of the plain desired speed.
    fn fast_and_exact(scene: &Scene) -> (CandidateResult, f64, f64) {
        let settings = MpcSettings { parallel: false, merge_speed_margin_mps: None, ..MpcSettings::default() };
        let n = settings.horizon_steps;
        let u_ref = vec![Control::zeros(); n];
        let pred = PhysicsModel::default().predict(scene, std::slice::from_ref(&u_ref)).unwrap();
        let prob = linearise(scene, &settings, &pred[0], &u_ref, &Targets::for_scene(scene, &settings));
        assert!(prob.banded_ok());
        let results = FastSolver::default().solve_fixed(scene, &settings, &prob, &vec![0.0; 2 * n]);
        let best = cheapest(&results).expect("a plan").clone();
        assert!(prob.max_pair_violation(&best.solution.u) <= 1e-4 && prob.max_row_violation(&best.solution.u) <= 1e-4, "feasible");
        let enumerated = results
            .iter()
            .filter(|c| c.origin == Origin::Enumerated && c.solution.is_solved())
            .map(|c| c.solution.cost)
            .fold(f64::INFINITY, f64::min);
        let exact = solve_exact(&prob, 20_000, None);
        assert_eq!(exact.status, ExactStatus::Optimal);
        (best, exact.best.expect("optimal").cost, enumerated)
    }

    /// Scene 681 of `bench mpc-gap` (`SceneSampler` seed 2, physics-only model), rebuilt from its
    /// numbers: the optimum is a pass-and-return (change left, overtake the own lane's leader and
    /// the right lane's leader, come back towards the route lane), which no enumerated manoeuvre
    /// expresses (+32 %) and which best bound first reaches only at its 1293rd node; the polish
    /// must find it within its budget.
    #[test]
    fn pass_and_return_is_found_within_the_budgets() {
        let scene = scene(
            [200.0, 24.83319918643408, 5.646215068477146, 0.0022077356418553334],
            &[
                (1, 210.8037314733566, 20.30413512587139, 5.494236715428806),
                (2, 175.62440714483444, 21.54017174114576, 5.585165716944129),
                (3, 206.70727679479643, 25.2166991661589, 9.295451839384176),
                (4, 161.6276586305627, 25.384050451844278, 9.107089277874053),
                (5, 211.9697342682451, 21.03910119878349, 1.5327967932446798),
                (6, 189.7299855259383, 26.175325051037234, 2.2400930838524813),
            ],
        );
        let (best, exact, enumerated) = fast_and_exact(&scene);
        assert!(enumerated > 1.2 * exact, "the hard case: the enumeration alone is far off ({enumerated} against {exact})");
        assert!(best.solution.cost <= 1.01 * exact, "fast {} ({:?}) against exact {exact}", best.solution.cost, best.origin);
    }

    /// Scene 681 of `bench mpc-gap --seed 3`, rebuilt from its numbers: the best manoeuvre clears
    /// the own lane's leader and follower at the same step (+1.45 %); the optimum clears the
    /// leader one step later, which the half-plane search reaches in one move.
    #[test]
    fn half_plane_search_shifts_one_neighbours_switch() {
        let scene = scene(
            [200.0, 21.48566851085792, 5.472300106922745, -0.008917146570834653],
            &[
                (1, 209.77643344865623, 19.664879840426853, 5.586081560732702),
                (2, 188.29579549174105, 21.06628410919477, 5.521856288644165),
                (5, 208.42776638168522, 21.74580684981456, 1.8346103701643477),
                (6, 192.8274019190399, 23.540942886115175, 1.6664322749553198),
            ],
        );
        let (best, exact, enumerated) = fast_and_exact(&scene);
        assert!(enumerated > 1.01 * exact, "the enumeration alone is more than 1 % off ({enumerated} against {exact})");
        assert_eq!(best.origin, Origin::SideSearch);
        assert!(best.solution.cost <= 1.01 * exact, "fast {} against exact {exact}", best.solution.cost);
    }
}
