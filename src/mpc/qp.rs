//! One convex QP of the condensed MPC (a fixed choice of collision half-planes):
//! min 1/2 U'PU + q'U s.t. G U <= h.
//!
//! Method ([`QpMethod`]): by default the dense dual active-set method of [`super::active_set`]
//! with every row (it activates only the rows it needs, and in branch and bound it resumes from
//! the parent node's state, [`QpWorkspace::solve_warm`]); where it fails (P not positive
//! definite, iteration limit, a dependent row violated at rounding level) the QP goes to
//! Clarabel as below. `QpMethod::Clarabel` skips the active-set method (the reference in tests).
//! Measured on coupled problems of the learned model (60 scenes, 200-node searches at N = 25):
//! a Clarabel node costs about 3 ms, a warm-started active-set node about 0.3 ms.
//!
//! Clarabel path:
//! Structure reuse (STYLE item 7): a [`QpWorkspace`] could keep the Clarabel solver of its last
//! problem and overwrite the numbers when the next problem has the same sparsity pattern; this
//! is switched off (`REUSE_CONDENSED`) because updated solves of these dense condensed rows were
//! unreliable, so every solve here is a build. Separable problems use the fixed-pattern
//! state-space halves of [`super::banded`], which are updated in place and checked. Rows are
//! scaled to unit infinity norm before they reach Clarabel.
//!
//! Lazy rows (constraint generation): the control box is always in the QP, but the dense rows
//! (speed, heading and road-edge ranges, and the chosen collision half-planes) enter only when
//! needed: solve with a working set, add every lazy row the solution violates or nearly
//! touches (within 1e-3 scaled units), repeat. When nothing is violated the working-set optimum
//! satisfies all rows and is therefore the optimum of the full QP; if a working set is
//! infeasible so is the full QP. The working set is seeded with the slot's previous final
//! working set and with the rows a hint point (e.g. the box-only optimum) violates.
//!
//! The Clarabel trade-off, measured on this machine at the 5 s horizon: a condensed QP with all ~250
//! dense rows present has a fixed pattern (always updatable) but costs about 1.8 ms per solve;
//! with lazy rows a solve costs about 0.3-0.6 ms even when rebuilt, but patterns then vary with
//! the data and few solves reuse a cached structure. This condensed form is used for coupled
//! problems (the learned model); separable physics-only problems use the fixed-pattern
//! state-space halves of [`super::banded`] instead, which are always updated in place.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use nalgebra::{DMatrix, DVector};

use super::active_set::{ActiveSetSolver, ActiveSetStatus, DualState, SparseRow};
use super::problem::{scale_all, LinRow, MpcProblem};

/// Outcome of one QP.
#[derive(Debug, Clone, PartialEq)]
pub enum QpStatus {
    /// Solved; the solution satisfies every row to 1e-5 (scaled units).
    Solved,
    /// Primal infeasible (an outcome, not an error).
    Infeasible,
    /// Clarabel stopped without a usable answer (iteration limit, numerical trouble).
    Failed(SolverStatus),
}

/// Result of one QP solve.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    /// Outcome.
    pub status: QpStatus,
    /// Controls U (2N); meaningful when `status` is `Solved`.
    pub u: Vec<f64>,
    /// Eq. 37's cost at `u` (`f64::INFINITY` unless solved).
    pub cost: f64,
}

impl QpSolution {
    /// A placeholder for a QP not solved yet (status `Failed(Unsolved)`, infinite cost).
    pub(crate) fn unsolved() -> Self {
        Self { status: QpStatus::Failed(SolverStatus::Unsolved), u: Vec::new(), cost: f64::INFINITY }
    }

    /// True when solved.
    pub fn is_solved(&self) -> bool {
        self.status == QpStatus::Solved
    }
}

struct Cached {
    p_pattern: (Vec<usize>, Vec<usize>),
    a_pattern: (Vec<usize>, Vec<usize>),
    solver: DefaultSolver<f64>,
}

/// A reusable QP solver slot (see the module docs). Counts builds and in-place updates.
#[derive(Default)]
pub struct QpWorkspace {
    cached: Option<Cached>,
    /// Which method solves the QPs (default: active set, Clarabel where it fails).
    pub method: QpMethod,
    active_set: ActiveSetSolver,
    /// QPs answered by the active-set method.
    pub active_set_solves: usize,
    /// QPs the active-set method could not answer (then solved by Clarabel).
    pub active_set_failures: usize,
    /// Solvers built from scratch.
    pub builds: usize,
    /// Solves that reused the cached structure.
    pub updates: usize,
    /// QP solves including lazy-row rounds.
    pub solves: usize,
    /// Lazy rows of the last final working set (seed for the next solve).
    seed: Vec<usize>,
}

/// How the QPs of a solver were answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QpCounts {
    /// Clarabel solvers built from scratch.
    pub builds: usize,
    /// Clarabel solves that updated a kept solver in place.
    pub updates: usize,
    /// QPs answered by the dense active-set method.
    pub active_set: usize,
}

impl std::ops::Add for QpCounts {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self { builds: self.builds + o.builds, updates: self.updates + o.updates, active_set: self.active_set + o.active_set }
    }
}

/// The method of a [`QpWorkspace`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum QpMethod {
    /// The dense dual active-set method ([`super::active_set`]); Clarabel where it fails.
    #[default]
    ActiveSet,
    /// Clarabel with lazy rows only (the reference the active-set method is tested against).
    Clarabel,
}

impl QpWorkspace {
    /// This workspace's counts.
    pub fn counts(&self) -> QpCounts {
        QpCounts { builds: self.builds, updates: self.updates, active_set: self.active_set_solves }
    }

    /// A workspace that solves with `method`.
    pub fn with_method(method: QpMethod) -> Self {
        Self { method, ..Self::default() }
    }
}

impl std::fmt::Debug for QpWorkspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpWorkspace")
            .field("method", &self.method)
            .field("active_set_solves", &self.active_set_solves)
            .field("builds", &self.builds)
            .field("updates", &self.updates)
            .field("solves", &self.solves)
            .finish()
    }
}

/// The Clarabel settings of every QP of the MPC (condensed and banded halves).
pub(super) fn clarabel_settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        presolve_enable: false,
        max_iter: 100,
        // Plans are applied for 0.2 s and re-planned: 1e-7 relative accuracy is ample.
        tol_gap_rel: 1e-7,
        tol_feas: 1e-7,
        // Fewer refinement sweeps: the KKT systems here are small and well conditioned.
        iterative_refinement_max_iter: 3,
        tol_gap_abs: 1e-7,
        iterative_refinement_reltol: 1e-10,
        ..DefaultSettings::default()
    }
}

/// Upper triangle of the dense symmetric P in CSC form, dropping exact zeros.
fn p_csc(pm: &DMatrix<f64>) -> CscMatrix<f64> {
    let n = pm.ncols();
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for c in 0..n {
        for r in 0..=c {
            let v = pm[(r, c)];
            if v != 0.0 {
                rowval.push(r);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(n, n, colptr, rowval, nzval)
}

/// The answer to a QP with a row that can never hold.
fn infeasible(nu: usize) -> QpSolution {
    QpSolution { status: QpStatus::Infeasible, u: vec![0.0; nu], cost: f64::INFINITY }
}

fn row_violation(r: &SparseRow, u: &[f64]) -> f64 {
    r.0.iter().map(|(c, v)| v * u[*c]).sum::<f64>() - r.1
}

/// Whether a cached condensed solver with the same pattern is updated in place. Off: Clarabel
/// keeps the equilibration computed on the first data, and with these dense rows some updated
/// solves then failed or stopped at worse points (`bench mpc-gap --model`, 200 scenes: maximum
/// gap 147 % with updates, 27 % with rebuilds, at the same speed).
const REUSE_CONDENSED: bool = false;

/// Lazy rows that are within this (scaled) distance of their bound join the working set.
const NEAR_ACTIVE: f64 = 1e-3;
/// After this many rounds every lazy row is added.
const MAX_ROUNDS: usize = 6;

impl QpWorkspace {
    /// Solves `prob` (box rows always, its state rows lazily) plus the extra rows `extra` (the
    /// chosen collision half-planes, also lazily); see the module docs.
    pub fn solve(&mut self, prob: &MpcProblem, extra: &[LinRow]) -> QpSolution {
        self.solve_warm(prob, extra, None).0
    }

    /// As [`QpWorkspace::solve`], resuming the active-set method from `warm`: the state of a
    /// solve of the same `prob` whose `extra` rows were the first rows of these `extra` (a
    /// branch-and-bound parent). Returns the final active-set state when the active-set method
    /// solved it (a warm start for this node's children).
    pub(crate) fn solve_warm(&mut self, prob: &MpcProblem, extra: &[LinRow], warm: Option<&DualState>) -> (QpSolution, Option<Box<DualState>>) {
        // The problem's own rows are scaled once per problem (every node and candidate of it
        // shares them); only the extra half-planes are scaled here.
        let Some((box_rows, state_rows)) = prob.scaled_rows() else { return (infeasible(prob.q.len()), None) };
        let (mut sol, state) = self.solve_scaled(&prob.p, &prob.q, box_rows, state_rows, extra, None, warm);
        if sol.is_solved() {
            sol.cost = prob.cost(&sol.u);
        }
        (sol, state)
    }

    /// Solves min 1/2 x'Px + q'x subject to `fixed` rows (always in the working set) and
    /// `lazy_a`, `lazy_b` rows (constraint generation). The returned `cost` is the QP objective
    /// 1/2 x'Px + q'x (without any constant). `hint`: a point (e.g. the optimum without lazy
    /// rows) whose violated or nearly active lazy rows seed the working set.
    pub fn solve_parts(
        &mut self,
        pm: &DMatrix<f64>,
        qv: &DVector<f64>,
        fixed_rows: &[LinRow],
        lazy_a: &[LinRow],
        lazy_b: &[LinRow],
        hint: Option<&[f64]>,
    ) -> QpSolution {
        self.solve_rows_of(pm, qv, fixed_rows, lazy_a, lazy_b, hint, None).0
    }

    #[allow(clippy::too_many_arguments)]
    fn solve_rows_of(
        &mut self,
        pm: &DMatrix<f64>,
        qv: &DVector<f64>,
        fixed_rows: &[LinRow],
        lazy_a: &[LinRow],
        lazy_b: &[LinRow],
        hint: Option<&[f64]>,
        warm: Option<&DualState>,
    ) -> (QpSolution, Option<Box<DualState>>) {
        let (Some(fixed), Some(lazy_a)) = (scale_all(fixed_rows), scale_all(lazy_a)) else { return (infeasible(qv.len()), None) };
        self.solve_scaled(pm, qv, &fixed, &lazy_a, lazy_b, hint, warm)
    }

    /// [`Self::solve_rows_of`] with the fixed rows and the first lazy rows already scaled.
    #[allow(clippy::too_many_arguments)]
    fn solve_scaled(
        &mut self,
        pm: &DMatrix<f64>,
        qv: &DVector<f64>,
        fixed: &[SparseRow],
        lazy_a: &[SparseRow],
        lazy_b: &[LinRow],
        hint: Option<&[f64]>,
        warm: Option<&DualState>,
    ) -> (QpSolution, Option<Box<DualState>>) {
        let nu = qv.len();
        let Some(extra) = scale_all(lazy_b) else { return (infeasible(nu), None) };
        let lazy: Vec<&SparseRow> = lazy_a.iter().chain(&extra).collect();
        if self.method == QpMethod::ActiveSet {
            let all: Vec<&SparseRow> = fixed.iter().chain(lazy.iter().copied()).collect();
            let sol = match warm {
                Some(w) => self.active_set.solve_from(nu, w, &all),
                None => self.active_set.solve(pm, qv, &all),
            };
            match sol.status {
                ActiveSetStatus::Solved => {
                    self.active_set_solves += 1;
                    let x = DVector::from_column_slice(&sol.x);
                    let cost = 0.5 * (x.transpose() * pm * &x)[0] + qv.dot(&x);
                    return (QpSolution { status: QpStatus::Solved, u: sol.x, cost }, sol.state);
                }
                ActiveSetStatus::Infeasible => {
                    self.active_set_solves += 1;
                    return (infeasible(nu), None);
                }
                ActiveSetStatus::Failed => self.active_set_failures += 1,
            }
        }
        let mut in_set = vec![false; lazy.len()];
        for &i in &self.seed {
            if i < lazy.len() {
                in_set[i] = true;
            }
        }
        if let Some(x) = hint {
            for (i, r) in lazy.iter().enumerate() {
                if row_violation(r, x) > -NEAR_ACTIVE {
                    in_set[i] = true;
                }
            }
        }
        for round in 0.. {
            if round >= MAX_ROUNDS {
                in_set.iter_mut().for_each(|b| *b = true);
            }
            let working: Vec<&SparseRow> = fixed.iter().chain(lazy.iter().zip(&in_set).filter(|(_, b)| **b).map(|(r, _)| *r)).collect();
            let sol = self.solve_rows(pm, qv, &working);
            self.solves += 1;
            if !sol.is_solved() {
                self.seed = (0..lazy.len()).filter(|&i| in_set[i]).collect();
                return (sol, None);
            }
            let mut added = false;
            for (i, r) in lazy.iter().enumerate() {
                if !in_set[i] && row_violation(r, &sol.u) > -NEAR_ACTIVE {
                    in_set[i] = true;
                    added = true;
                }
            }
            if !added {
                self.seed = (0..lazy.len()).filter(|&i| in_set[i]).collect();
                return (sol, None);
            }
        }
        unreachable!("the loop returns once every row is in the working set")
    }

    fn solve_rows(&mut self, pm: &DMatrix<f64>, qv: &DVector<f64>, rows: &[&SparseRow]) -> QpSolution {
        let nu = qv.len();
        let m = rows.len();
        // CSC of A (column-major) from the row lists.
        let mut counts = vec![0usize; nu];
        for (nz, _) in rows.iter() {
            for (c, _) in nz {
                counts[*c] += 1;
            }
        }
        let mut colptr = vec![0usize; nu + 1];
        for c in 0..nu {
            colptr[c + 1] = colptr[c] + counts[c];
        }
        let mut next = colptr.clone();
        let mut rowval = vec![0usize; colptr[nu]];
        let mut nzval = vec![0.0; colptr[nu]];
        for (i, (nz, _)) in rows.iter().enumerate() {
            for (c, v) in nz {
                rowval[next[*c]] = i;
                nzval[next[*c]] = *v;
                next[*c] += 1;
            }
        }
        let b: Vec<f64> = rows.iter().map(|(_, h)| *h).collect();
        let infeasible = QpSolution { status: QpStatus::Infeasible, u: vec![0.0; nu], cost: f64::INFINITY };
        let p = p_csc(pm);
        let q: Vec<f64> = qv.iter().copied().collect();
        let a_pattern = (colptr.clone(), rowval.clone());
        let p_pattern = (p.colptr.clone(), p.rowval.clone());
        // In-place updates are off (see the module docs): always rebuilt.
        let reuse = REUSE_CONDENSED && self.cached.as_ref().is_some_and(|c| c.a_pattern == a_pattern && c.p_pattern == p_pattern);
        if reuse {
            let c = self.cached.as_mut().expect("checked");
            let ok = c.solver.update_P(&p.nzval).is_ok()
                && c.solver.update_q(&q).is_ok()
                && c.solver.update_A(&nzval).is_ok()
                && c.solver.update_b(&b).is_ok();
            if ok {
                self.updates += 1;
            } else {
                self.cached = None;
            }
        } else {
            self.cached = None;
        }
        if self.cached.is_none() {
            let a = CscMatrix::new(m, nu, colptr, rowval, nzval);
            let cones = [SupportedConeT::NonnegativeConeT(m)];
            match DefaultSolver::new(&p, &q, &a, &b, &cones, clarabel_settings()) {
                Ok(solver) => {
                    self.builds += 1;
                    self.cached = Some(Cached { p_pattern, a_pattern, solver });
                }
                Err(_) => return QpSolution { status: QpStatus::Failed(SolverStatus::NumericalError), u: vec![0.0; nu], cost: f64::INFINITY },
            }
        }
        let solver = &mut self.cached.as_mut().expect("built").solver;
        solver.solve();
        let status = solver.solution.status;
        let u = solver.solution.x.clone();
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let worst = rows.iter().map(|(nz, h)| nz.iter().map(|(c, v)| v * u[*c]).sum::<f64>() - h).fold(f64::NEG_INFINITY, f64::max);
                if worst <= 1e-5 {
                    let x = DVector::from_column_slice(&u);
                    let cost = 0.5 * (x.transpose() * pm * &x)[0] + qv.dot(&x);
                    QpSolution { status: QpStatus::Solved, u, cost }
                } else {
                    QpSolution { status: QpStatus::Failed(status), u, cost: f64::INFINITY }
                }
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => infeasible,
            other => QpSolution { status: QpStatus::Failed(other), u, cost: f64::INFINITY },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A P that is only positive semi-definite has no Cholesky factor: the active-set method
    /// refuses it and the workspace answers with Clarabel. min -y s.t. y <= 1 with P = diag(1, 0)
    /// has x = 0, y = 1.
    #[test]
    fn active_set_failures_fall_back_to_clarabel() {
        let p = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let q = DVector::from_column_slice(&[0.0, -1.0]);
        let rows = [LinRow { g: vec![0.0, 1.0], h: 1.0 }];
        let mut ws = QpWorkspace::default();
        let sol = ws.solve_parts(&p, &q, &rows, &[], &[], None);
        assert!(sol.is_solved(), "{:?}", sol.status);
        assert!(sol.u[0].abs() < 1e-6 && (sol.u[1] - 1.0).abs() < 1e-6, "{:?}", sol.u);
        assert_eq!((ws.active_set_failures, ws.active_set_solves), (1, 0));
        assert!(ws.builds >= 1);
    }
}
