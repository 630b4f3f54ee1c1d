//! Dense dual active-set QP solver (Goldfarb and Idnani, 1983) for the small, dense condensed
//! QPs of coupled problems: min 1/2 x'Px + q'x subject to rows g'x <= h, P positive definite.
//!
//! Why not only Clarabel: with the learned model's social blocks every collision row depends on
//! all 2N controls, and a Clarabel solve of such a node (50 controls, about 160 rows at N = 25)
//! costs about 2.3 ms here (12 interior-point iterations of about 190 us, most of it the LDL
//! factorisation of the KKT system and its refinement), rebuilt per node because interior-point
//! methods cannot start from the parent's answer. A dual active-set method starts from the
//! unconstrained optimum and adds one violated row at a time; it touches only the rows that
//! become active (a dozen or two, box rows included), each step costing O(n^2) with n = 2N,
//! and it ends at the exact optimum (to rounding), or proves the rows infeasible.
//!
//! Method: P = L L' (Cholesky, computed once per P and cached); J = L^-T. The invariant is
//! J' N_A = [R; 0] for the normals N_A of the active rows (R upper triangular): the first |A|
//! columns of J span the active normals in the P-metric and the others span their null space.
//! With n+ the normal of the violated row p and d = J'n+, the primal step direction is
//! z = J_2 d_2 and the change of the active multipliers is -r with R r = d_1. The step is the
//! smaller of the full step (row p becomes exactly active) and the partial step (an active
//! multiplier reaches zero and that row is dropped). Adding a row rotates d_2 onto its first
//! component with Givens rotations applied to J; dropping one restores R's triangle with row
//! rotations applied to J's columns. No row ever has z = 0 and no positive r: then the rows
//! are infeasible (Goldfarb and Idnani's dual unboundedness).
//!
//! Rows are expected scaled to unit infinity norm (as [`super::qp`] does); a row counts as
//! violated when g'x - h > [`VIOLATION_TOL`]. The answer is checked against every row before it
//! is returned; the caller falls back to Clarabel on [`ActiveSetStatus::Failed`].

use nalgebra::{DMatrix, DVector};

/// Scaled violation above which a row is violated (the answer satisfies every row to this;
/// Clarabel's answers are accepted at 1e-5).
pub(crate) const VIOLATION_TOL: f64 = 1e-8;
/// Below this fraction of |d|^2, z'n+ (the curvature of the step along the new row) counts as
/// zero: the row is dependent on the active ones.
const ZERO_CURVATURE: f64 = 1e-14;
/// Below this, a multiplier change counts as zero.
const ZERO_STEP: f64 = 1e-14;
/// A dependent row violated by less than this (scaled) is not called infeasible: the status
/// is `Failed` and the caller's Clarabel decides.
const INFEASIBLE_MIN_VIOLATION: f64 = 1e-4;

/// Outcome of an active-set solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActiveSetStatus {
    /// Optimal: every row satisfied to [`VIOLATION_TOL`], multipliers non-negative.
    Solved,
    /// The rows admit no point.
    Infeasible,
    /// P is not positive definite, or the iteration limit was reached: use another solver.
    Failed,
}

/// Answer of one active-set solve.
#[derive(Debug, Clone)]
pub struct ActiveSetSolution {
    /// Outcome.
    pub status: ActiveSetStatus,
    /// The optimum (meaningful when solved).
    pub x: Vec<f64>,
    /// Indices of the active rows at the optimum.
    pub active: Vec<usize>,
    /// Add and drop steps taken.
    pub steps: usize,
    /// The final state when solved: a warm start for problems that add rows.
    pub state: Option<Box<DualState>>,
}

/// Cached factor of one P: J = L^-T (column-major, n x n).
#[derive(Debug)]
struct Factor {
    p: DMatrix<f64>,
    /// J, column-major: J[(k, j)] = j0[k + n * j].
    j0: Vec<f64>,
}

/// A dense active-set solver that keeps the factor of the last P (branch-and-bound nodes and
/// candidates of one problem share P, so the Cholesky factorisation runs once per problem).
#[derive(Debug, Default)]
pub(crate) struct ActiveSetSolver {
    factor: Option<Factor>,
}

impl ActiveSetSolver {
    /// Solves min 1/2 x'Px + q'x s.t. g_i'x <= h_i for every `(g_i, h_i)` in `rows` (g_i as
    /// (column, value) pairs). See the module docs.
    pub fn solve(&mut self, p: &DMatrix<f64>, q: &DVector<f64>, rows: &[&SparseRow]) -> ActiveSetSolution {
        let n = q.len();
        let failed = |steps| ActiveSetSolution { status: ActiveSetStatus::Failed, x: vec![0.0; n], active: Vec::new(), steps, state: None };
        if !self.factor.as_ref().is_some_and(|f| f.p == *p) {
            self.factor = None;
            let Some(chol) = nalgebra::Cholesky::new(p.clone()) else { return failed(0) };
            // J = L^-T: solve L X = I, then transpose.
            let Some(linv) = chol.l().solve_lower_triangular(&DMatrix::identity(n, n)) else { return failed(0) };
            let j = linv.transpose();
            self.factor = Some(Factor { p: p.clone(), j0: j.as_slice().to_vec() });
        }
        let factor = self.factor.as_ref().expect("factor set above");
        dual_active_set(n, DualState::cold(n, &factor.j0, q.as_slice()), rows)
    }
}

/// A row g'x <= h with g as (column, value) pairs.
pub(crate) type SparseRow = (Vec<(usize, f64)>, f64);

impl ActiveSetSolver {
    /// As [`ActiveSetSolver::solve`], resuming from `start`: the state of a solve with the same
    /// P and q whose rows are the first rows of `rows` (the caller's contract; only the count
    /// is checked). From a parent's state a child with one more row usually needs a few steps.
    pub(crate) fn solve_from(&mut self, q_len: usize, start: &DualState, rows: &[&SparseRow]) -> ActiveSetSolution {
        assert!(rows.len() >= start.rows && start.x.len() == q_len, "a warm start must come from a problem whose rows are a prefix of these");
        dual_active_set(q_len, start.clone(), rows)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn sparse_dot(a: &[(usize, f64)], x: &[f64]) -> f64 {
    a.iter().map(|(c, v)| v * x[*c]).sum()
}

/// Applies the rotation (c, s) to columns a and b of the column-major n x n matrix `m`.
fn rotate_columns(m: &mut [f64], n: usize, a: usize, b: usize, c: f64, s: f64) {
    let (lo, hi) = m.split_at_mut(b * n);
    let ca = &mut lo[a * n..a * n + n];
    let cb = &mut hi[..n];
    for (x, y) in ca.iter_mut().zip(cb.iter_mut()) {
        let (u, v) = (*x, *y);
        *x = c * u + s * v;
        *y = -s * u + c * v;
    }
}

/// The Goldfarb-Idnani iteration from the unconstrained optimum.
/// The iteration's state (its invariant is in the module docs): optimal for the QP with the
/// active rows only, with non-negative multipliers. It is a valid start for any problem with
/// the same P and q whose rows begin with the rows it was computed on (a branch-and-bound
/// child adds rows at the end): see [`ActiveSetSolver::solve_from`].
#[derive(Debug, Clone)]
pub struct DualState {
    x: Vec<f64>,
    /// J, column-major n x n.
    j: Vec<f64>,
    /// R, upper triangular, column-major n x n (first `active.len()` columns used).
    r_mat: Vec<f64>,
    active: Vec<usize>,
    /// Multipliers of the active rows.
    u: Vec<f64>,
    /// Rows of the problem it was computed on.
    rows: usize,
}

impl DualState {
    /// The unconstrained optimum x = -P^-1 q = -J J' q with no active row.
    fn cold(n: usize, j0: &[f64], q: &[f64]) -> Self {
        let j = j0.to_vec();
        let jtq: Vec<f64> = (0..n).map(|c| dot(&j[c * n..c * n + n], q)).collect();
        let mut x = vec![0.0; n];
        for c in 0..n {
            let col = &j[c * n..c * n + n];
            for k in 0..n {
                x[k] -= col[k] * jtq[c];
            }
        }
        Self { x, j, r_mat: vec![0.0; n * n], active: Vec::new(), u: Vec::new(), rows: 0 }
    }
}

/// The Goldfarb-Idnani iteration from `state`.
fn dual_active_set(n: usize, state: DualState, rows: &[&SparseRow]) -> ActiveSetSolution {
    let m = rows.len();
    let DualState { mut x, mut j, mut r_mat, mut active, mut u, .. } = state;
    let mut in_active = vec![false; m];
    active.iter().for_each(|&i| in_active[i] = true);
    let mut d = vec![0.0; n];
    let mut z = vec![0.0; n];
    let mut r = vec![0.0; n];
    let mut steps = 0;
    let step_limit = 4 * (m + n) + 50;
    let violation = |x: &[f64], i: usize| sparse_dot(&rows[i].0, x) - rows[i].1;
    loop {
        // The most violated inactive row.
        let mut worst: Option<(usize, f64)> = None;
        for i in 0..m {
            if in_active[i] {
                continue;
            }
            let v = violation(&x, i);
            if v > VIOLATION_TOL && worst.is_none_or(|(_, w)| v > w) {
                worst = Some((i, v));
            }
        }
        let Some((p, _)) = worst else {
            let state = Box::new(DualState { x: x.clone(), j, r_mat, active: active.clone(), u, rows: m });
            return ActiveSetSolution { status: ActiveSetStatus::Solved, x, active, steps, state: Some(state) };
        };
        // Normal of the row in the >= convention: n+ = -g, n+'x >= -h.
        let np = &rows[p].0;
        let mut u_new = 0.0;
        loop {
            steps += 1;
            if steps > step_limit {
                return ActiveSetSolution { status: ActiveSetStatus::Failed, x, active, steps, state: None };
            }
            let qa = active.len();
            for c in 0..n {
                let col = &j[c * n..c * n + n];
                d[c] = -sparse_dot(np, col);
            }
            z.iter_mut().for_each(|v| *v = 0.0);
            for c in qa..n {
                let col = &j[c * n..c * n + n];
                for k in 0..n {
                    z[k] += col[k] * d[c];
                }
            }
            // R r = d_1 (back substitution).
            for i in (0..qa).rev() {
                let mut s = d[i];
                for k in i + 1..qa {
                    s -= r_mat[i + n * k] * r[k];
                }
                r[i] = s / r_mat[i + n * i];
            }
            // Partial (dual) step: the first active multiplier to reach zero.
            let mut t1 = f64::INFINITY;
            let mut drop = None;
            for i in 0..qa {
                if r[i] > ZERO_STEP {
                    let t = u[i] / r[i];
                    if t < t1 {
                        t1 = t;
                        drop = Some(i);
                    }
                }
            }
            // Full (primal) step: row p becomes active.
            // z'n+ = |d_2|^2: zero (relative to |d|^2 = n+'P^-1 n+) when n+ is dependent on
            // the active normals.
            let curvature = -sparse_dot(np, &z);
            let d_norm2 = dot(&d, &d);
            let violated_by = sparse_dot(np, &x) - rows[p].1;
            let t2 = if curvature > ZERO_CURVATURE * d_norm2 { violated_by / curvature } else { f64::INFINITY };
            if t1.is_infinite() && t2.is_infinite() {
                // A dependent row that the active rows keep violated: infeasible, unless the
                // violation is at rounding level (then let the caller's Clarabel decide).
                let status = if violated_by > INFEASIBLE_MIN_VIOLATION { ActiveSetStatus::Infeasible } else { ActiveSetStatus::Failed };
                return ActiveSetSolution { status, x, active, steps, state: None };
            }
            let t = t1.min(t2);
            if t2.is_finite() {
                for k in 0..n {
                    x[k] += t * z[k];
                }
            }
            for i in 0..qa {
                u[i] -= t * r[i];
            }
            u_new += t;
            if t2 <= t1 {
                // Add row p: rotate d_2 onto d[qa], the same rotations on J's columns.
                for c in (qa + 1..n).rev() {
                    if d[c] == 0.0 {
                        continue;
                    }
                    let h = d[c - 1].hypot(d[c]);
                    let (cs, sn) = (d[c - 1] / h, d[c] / h);
                    d[c - 1] = h;
                    d[c] = 0.0;
                    rotate_columns(&mut j, n, c - 1, c, cs, sn);
                }
                for i in 0..=qa {
                    r_mat[i + n * qa] = d[i];
                }
                active.push(p);
                u.push(u_new);
                in_active[p] = true;
                break;
            }
            // Drop the active row whose multiplier reached zero; restore R's triangle.
            let l = drop.expect("a finite partial step has a row to drop");
            in_active[active[l]] = false;
            active.remove(l);
            u.remove(l);
            for c in l..qa - 1 {
                for i in 0..n {
                    r_mat[i + n * c] = r_mat[i + n * (c + 1)];
                }
            }
            for i in 0..n {
                r_mat[i + n * (qa - 1)] = 0.0;
            }
            for c in l..qa - 1 {
                let (a, b) = (r_mat[c + n * c], r_mat[c + 1 + n * c]);
                if b == 0.0 {
                    continue;
                }
                let h = a.hypot(b);
                let (cs, sn) = (a / h, b / h);
                for k in c..qa - 1 {
                    let (ra, rb) = (r_mat[c + n * k], r_mat[c + 1 + n * k]);
                    r_mat[c + n * k] = cs * ra + sn * rb;
                    r_mat[c + 1 + n * k] = -sn * ra + cs * rb;
                }
                r_mat[c + 1 + n * c] = 0.0;
                rotate_columns(&mut j, n, c, c + 1, cs, sn);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc::problem::LinRow;
    use crate::mpc::qp::{QpMethod, QpStatus, QpWorkspace};
    use crate::rng::Rng;

    /// KKT conditions of an answer: feasible, multipliers of active rows non-negative,
    /// stationarity P x + q + sum lambda_i g_i = 0 (least squares on the active rows).
    fn sparse(rows: &[(Vec<f64>, f64)]) -> Vec<SparseRow> {
        rows.iter().map(|(g, h)| (g.iter().copied().enumerate().filter(|(_, v)| *v != 0.0).collect(), *h)).collect()
    }

    fn solve(p: &DMatrix<f64>, q: &DVector<f64>, rows: &[(Vec<f64>, f64)]) -> ActiveSetSolution {
        let sp = sparse(rows);
        let refs: Vec<&SparseRow> = sp.iter().collect();
        ActiveSetSolver::default().solve(p, q, &refs)
    }

    fn check_kkt(p: &DMatrix<f64>, q: &DVector<f64>, rows: &[(Vec<f64>, f64)], sol: &ActiveSetSolution) {
        let n = q.len();
        let x = DVector::from_column_slice(&sol.x);
        for (g, h) in rows {
            assert!(dot(g, &sol.x) - h <= 1e-8, "row violated by {}", dot(g, &sol.x) - h);
        }
        let grad = p * &x + q;
        if sol.active.is_empty() {
            assert!(grad.norm() <= 1e-8 * (1.0 + q.norm()), "stationarity {}", grad.norm());
            return;
        }
        let g = DMatrix::from_fn(n, sol.active.len(), |k, c| rows[sol.active[c]].0[k]);
        let lambda = (g.transpose() * &g).lu().solve(&(-(g.transpose() * &grad))).expect("independent active rows");
        assert!(lambda.iter().all(|l| *l >= -1e-7), "negative multiplier {lambda}");
        let residual = grad + g * lambda;
        assert!(residual.norm() <= 1e-7 * (1.0 + q.norm()), "stationarity {}", residual.norm());
    }

    /// P, q and rows (a, b) meaning a'x <= b.
    type RandomQp = (DMatrix<f64>, DVector<f64>, Vec<(Vec<f64>, f64)>);

    /// A random strictly convex QP; `feasible`: right-hand sides >= 0 (x = 0 is feasible).
    fn random_qp(rng: &mut Rng, n: usize, m: usize, feasible: bool) -> RandomQp {
        let a = DMatrix::from_fn(n, n, |_, _| rng.normal());
        let p = &a * a.transpose() + DMatrix::identity(n, n) * 0.1;
        let q = DVector::from_fn(n, |_, _| 3.0 * rng.normal());
        let lo = if feasible { 0.0 } else { -1.0 };
        let rows = (0..m)
            .map(|_| {
                let g: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
                let scale = g.iter().fold(0.0f64, |s, v| s.max(v.abs()));
                (g.iter().map(|v| v / scale).collect(), rng.range(lo, 1.0))
            })
            .collect();
        (p, q, rows)
    }

    /// Random strictly convex QPs: every answer meets the KKT conditions, and status and
    /// objective agree with Clarabel's (an interior-point method, independent of this code).
    #[test]
    fn random_qps_meet_the_kkt_conditions_and_agree_with_clarabel() {
        let mut rng = Rng::from_state(3);
        let (mut solved, mut infeasible) = (0, 0);
        for case in 0..300 {
            let (n, m) = (2 + case % 9, 1 + (case * 7) % 40);
            let (p, q, rows) = random_qp(&mut rng, n, m, case % 2 == 0);
            let sol = solve(&p, &q, &rows);
            let lin: Vec<LinRow> = rows.iter().map(|(g, h)| LinRow { g: g.clone(), h: *h }).collect();
            let reference = QpWorkspace::with_method(QpMethod::Clarabel).solve_parts(&p, &q, &lin, &[], &[], None);
            match sol.status {
                ActiveSetStatus::Solved => {
                    check_kkt(&p, &q, &rows, &sol);
                    assert!(reference.is_solved(), "case {case}: Clarabel says {:?}", reference.status);
                    let x = DVector::from_column_slice(&sol.x);
                    let cost = 0.5 * (x.transpose() * &p * &x)[0] + q.dot(&x);
                    assert!(
                        (cost - reference.cost).abs() <= 1e-6 * reference.cost.abs().max(1.0),
                        "case {case}: {cost} vs Clarabel {}",
                        reference.cost
                    );
                    solved += 1;
                }
                ActiveSetStatus::Infeasible => {
                    assert_eq!(reference.status, QpStatus::Infeasible, "case {case}");
                    infeasible += 1;
                }
                ActiveSetStatus::Failed => panic!("case {case} failed"),
            }
        }
        assert!(solved >= 150 && infeasible >= 30, "solved {solved}, infeasible {infeasible}");
    }

    /// A hand-solved case: min (x-2)^2 + (y-2)^2 s.t. x + y <= 2, x <= 0.5 has x = 0.5, y = 1.5.
    #[test]
    fn two_variable_case_solved_by_hand() {
        let p = DMatrix::identity(2, 2) * 2.0;
        let q = DVector::from_column_slice(&[-4.0, -4.0]);
        let rows = vec![(vec![1.0, 1.0], 2.0), (vec![1.0, 0.0], 0.5)];
        let sol = solve(&p, &q, &rows);
        assert_eq!(sol.status, ActiveSetStatus::Solved);
        assert!((sol.x[0] - 0.5).abs() < 1e-12 && (sol.x[1] - 1.5).abs() < 1e-12, "{:?}", sol.x);
        let mut active = sol.active.clone();
        active.sort_unstable();
        assert_eq!(active, vec![0, 1]);
    }

    /// x <= -1 and -x <= -1 (x >= 1) cannot both hold.
    #[test]
    fn contradictory_rows_are_infeasible() {
        let p = DMatrix::identity(1, 1);
        let q = DVector::from_column_slice(&[0.0]);
        let rows = vec![(vec![1.0], -1.0), (vec![-1.0], -1.0)];
        assert_eq!(solve(&p, &q, &rows).status, ActiveSetStatus::Infeasible);
    }

    /// A P that is not positive definite is refused (the caller then uses Clarabel).
    #[test]
    fn indefinite_p_fails() {
        let p = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let q = DVector::from_column_slice(&[0.0, 0.0]);
        assert_eq!(solve(&p, &q, &[]).status, ActiveSetStatus::Failed);
    }
}
