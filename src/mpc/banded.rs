//! The halves of a separable MPC problem as state-space QPs with a fixed sparsity pattern:
//! each solver is built once per workspace and horizon, and every later solve only overwrites
//! its numbers (STYLE item 7, "build the QP once per episode and update its numbers per step").
//!
//! A problem is separable in this sense when it comes from a physics-only prediction
//! ([`MpcProblem::banded_ok`]): the ego evolves by its own block of eq. 13 (all social blocks
//! zero) and no neighbour's predicted state depends on the ego's controls. Then each half keeps
//! the ego's states as variables instead of condensing them away, and every constraint touches
//! one or three variables, so the KKT system is banded and cheap to factor.
//!
//! Longitudinal half (class 0), z = (a_0, s~_1, v_1, ..., a_{N-1}, s~_N, v_N) with
//! s~_k = s_k - s_t (m, relative to the current position, to keep magnitudes small):
//!
//! - min 1/2 sum_{k=1..N} [w_s (s~_k - s~_des,k)^2 + w_v (v_k - v_des)^2] + 1/2 sum_k w_a a_k^2;
//! - s~_{k+1} = s~_k + dt v_k, v_{k+1} = v_k + dt a_k (eq. 13 with eq. 8-9's ego block);
//! - a_min <= a_k <= a_max; v_lo,k <= v_k <= v_hi,k;
//! - per (neighbour slot j = 1..6, step k = 1..N) one row sigma s~_k <= b: EgoBehind
//!   (sigma = 1, b = s~_j,k - s_ref), EgoAhead (sigma = -1, b = -(s~_j,k + s_ref)), or unused
//!   (sigma = 0, b = 1).
//!
//! Lateral half (class 1), z = (delta_0, y_1, psi_1, ..., delta_{N-1}, y_N, psi_N):
//!
//! - min 1/2 sum_{k=1..N} [w_y (y_k - y_des)^2 + w_psi psi_k^2] + 1/2 sum_k w_delta delta_k^2
//!   + 1/2 w_rate sum_k (delta_k - delta_{k-1})^2 (see `CostWeights::delta_rate`);
//! - y_{k+1} = y_k + dt v_lin,k psi_k, psi_{k+1} = psi_k + dt v_lin,k / (l_f + l_r) delta_k;
//! - steering box, heading and road-edge ranges, and per (slot, step) one row sigma y_k <= b
//!   (EgoRight: sigma = 1, b = y_j,k - y_ref; EgoLeft: sigma = -1, b = -(y_j,k + y_ref)).
//!
//! This is the same QP as the condensed half ([`MpcProblem::split`]) up to a constant in the
//! objective: the condensed form substitutes the equalities. Every (slot, step) owns its row
//! whether a candidate constrains it or not, so the pattern depends on N only. Clarabel's
//! equilibration is computed once, at build, on a template in which every pair row is active
//! (an unused row, all zero, would otherwise get the largest scaling and keep it after it is
//! updated to an active one).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use crate::dynamics::{N_VEH, PSI, S, V, Y};

use super::problem::{MpcProblem, Side};
use super::qp::{clarabel_settings, QpSolution, QpStatus};

/// Neighbour slots that own pair rows (1..=6).
const SLOTS: usize = N_VEH - 1;

/// A sparse matrix under assembly: (row, column, value) in a fixed order.
struct Triplets {
    rows: usize,
    cols: usize,
    entries: Vec<(usize, usize, f64)>,
}

impl Triplets {
    fn new(rows: usize, cols: usize) -> Self {
        Self { rows, cols, entries: Vec::new() }
    }

    fn push(&mut self, r: usize, c: usize, v: f64) {
        self.entries.push((r, c, v));
    }

    /// CSC form; the pattern depends only on the order and positions pushed, never on values
    /// (explicit zeros are kept).
    fn csc(&self) -> CscMatrix<f64> {
        let mut order: Vec<usize> = (0..self.entries.len()).collect();
        order.sort_by_key(|&i| (self.entries[i].1, self.entries[i].0));
        let mut colptr = vec![0usize; self.cols + 1];
        let mut rowval = Vec::with_capacity(order.len());
        let mut nzval = Vec::with_capacity(order.len());
        for &i in &order {
            let (r, c, v) = self.entries[i];
            colptr[c + 1] += 1;
            rowval.push(r);
            nzval.push(v);
        }
        for c in 0..self.cols {
            colptr[c + 1] += colptr[c];
        }
        CscMatrix::new(self.rows, self.cols, colptr, rowval, nzval)
    }
}

/// The numbers of one half-QP in Clarabel's form: min 1/2 z'Pz + q'z, A z + s = b,
/// s in {0}^(2N) x R+^m.
struct HalfData {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    n_eq: usize,
    /// State offsets o1_k, o2_k (k = 1..N at index k - 1): z holds x - o.
    o1: Vec<f64>,
    o2: Vec<f64>,
}

/// Position (relative to the ego for s) of neighbour `slot` at step `k` from pair data:
/// ds.c = s_j,k - F_k[s_ego] (the neighbour does not depend on U in a banded problem).
fn neighbour_pos(prob: &MpcProblem, class: usize, pair: usize) -> f64 {
    let p = &prob.pairs[pair];
    if class == 0 {
        p.ds.c + prob.pred.f[p.k][S] - prob.ego.x0[S]
    } else {
        p.dy.c + prob.pred.f[p.k][Y]
    }
}

/// Builds the half `class` of `prob` with the pair rows `sides` active (others unused); with
/// `template`, every pair row is active with coefficient 1 (for the equilibration).
fn half_data(prob: &MpcProblem, class: usize, sides: &[(usize, Side)], template: bool) -> HalfData {
    let n = prob.n;
    let e = &prob.ego;
    let w = &e.weights;
    let dt = e.dt;
    let nz = 3 * n;
    // Variable indices: control k at 3k, first state of step k+1 at 3k+1, second at 3k+2.
    let (u, x1, x2) = (|k: usize| 3 * k, |k: usize| 3 * (k - 1) + 1, |k: usize| 3 * (k - 1) + 2);
    // States are kept as deviations from their cost targets, xi = x - o_k (o: s~_des,k and
    // v_des; y_des and 0), so the objective carries no large linear terms and Clarabel's
    // relative gap tolerance means the same as for the condensed QP.
    let (o1, o2): (Vec<f64>, Vec<f64>) = if class == 0 {
        ((0..n).map(|k| e.targets.s_des[k] - e.x0[S]).collect(), vec![e.targets.v_des; n])
    } else {
        (vec![e.targets.y_des; n], vec![0.0; n])
    };
    // Offsets of step k = 1..N are o1[k - 1], o2[k - 1].
    let mut p = Triplets::new(nz, nz);
    let mut q = vec![0.0; nz];
    let wr = w.delta_rate / (dt * dt);
    for k in 0..n {
        if class == 0 {
            p.push(u(k), u(k), w.a);
            p.push(x1(k + 1), x1(k + 1), w.s);
            p.push(x2(k + 1), x2(k + 1), w.v);
        } else {
            // Rate terms (delta_k - delta_{k-1})^2 for k = 1..N-1 and, with a previous steering,
            // (delta_0 - delta_prev)^2.
            let mut diag = w.delta;
            if k > 0 {
                diag += wr;
            }
            if k + 1 < n {
                diag += wr;
            }
            if k == 0 {
                if let Some(d0) = e.targets.delta_prev {
                    diag += wr;
                    q[u(0)] = -wr * d0;
                }
            }
            p.push(u(k), u(k), diag);
            if k > 0 {
                p.push(u(k - 1), u(k), -wr);
            }
            p.push(x1(k + 1), x1(k + 1), w.y);
            p.push(x2(k + 1), x2(k + 1), w.psi);
        }
    }
    // Constraints.
    let n_eq = 2 * n;
    let m = n_eq + 2 * n + 2 * n + if class == 0 { 0 } else { 2 * n } + SLOTS * n;
    let mut a = Triplets::new(m, nz);
    let mut b = vec![0.0; m];
    // Dynamics (eq. 13, ego block): x1_{k+1} = x1_k + dt c_k x2_k, x2_{k+1} = x2_k + dt d_k u_k,
    // in deviations: xi1_{k+1} - xi1_k - dt c_k xi2_k = o1_k + dt c_k o2_k - o1_{k+1}, etc.
    let (x1_0, x2_0) = if class == 0 { (0.0, e.x0[V]) } else { (e.x0[Y], e.x0[PSI]) };
    for k in 0..n {
        let c = if class == 0 { 1.0 } else { e.v_lin[k] };
        let d = if class == 0 { 1.0 } else { e.v_lin[k] / e.wheelbase };
        let (r1, r2) = (2 * k, 2 * k + 1);
        a.push(r1, x1(k + 1), 1.0);
        a.push(r2, x2(k + 1), 1.0);
        a.push(r2, u(k), -dt * d);
        let (o1k, o2k) = if k == 0 { (x1_0, x2_0) } else { (o1[k - 1], o2[k - 1]) };
        b[r1] = o1k + dt * c * o2k - o1[k];
        b[r2] = o2k - o2[k];
        if k > 0 {
            a.push(r1, x1(k), -1.0);
            a.push(r1, x2(k), -dt * c);
            a.push(r2, x2(k), -1.0);
        }
    }
    let mut r = n_eq;
    // Control box.
    for k in 0..n {
        let col = 2 * k + class;
        a.push(r, u(k), 1.0);
        b[r] = prob.u_hi[col];
        a.push(r + 1, u(k), -1.0);
        b[r + 1] = -prob.u_lo[col];
        r += 2;
    }
    // State ranges: v (class 0); psi and y (class 1), shifted by the offsets.
    let ranges: Vec<(&Vec<(f64, f64)>, bool)> = if class == 0 { vec![(&e.v_range, false)] } else { vec![(&e.psi_range, false), (&e.y_range, true)] };
    for (range, first) in ranges {
        for k in 1..=n {
            let (lo, hi) = range[k - 1];
            let (idx, off) = if first { (x1(k), o1[k - 1]) } else { (x2(k), o2[k - 1]) };
            a.push(r, idx, 1.0);
            b[r] = hi - off;
            a.push(r + 1, idx, -1.0);
            b[r + 1] = off - lo;
            r += 2;
        }
    }
    // Pair rows: one per (slot, step), in that order.
    let pair_base = r;
    let mut sigma = vec![if template { 1.0 } else { 0.0 }; SLOTS * n];
    let mut rhs = vec![if template { 1e3 } else { 1.0 }; SLOTS * n];
    for &(i, side) in sides {
        if side.class() != class {
            continue;
        }
        let pr = &prob.pairs[i];
        let at = (pr.slot - 1) * n + (pr.k - 1);
        let pos = neighbour_pos(prob, class, i);
        let reference = if class == 0 { pr.s_ref } else { pr.y_ref };
        let (sg, bb) = match side {
            Side::EgoBehind | Side::EgoRight => (1.0, pos - reference),
            Side::EgoAhead | Side::EgoLeft => (-1.0, -(pos + reference)),
        };
        sigma[at] = sg;
        rhs[at] = bb - sg * o1[pr.k - 1];
    }
    for slot in 0..SLOTS {
        for k in 1..=n {
            let at = slot * n + (k - 1);
            a.push(pair_base + at, x1(k), sigma[at]);
            b[pair_base + at] = rhs[at];
        }
    }
    debug_assert_eq!(pair_base + SLOTS * n, m);
    HalfData { p: p.csc(), q, a: a.csc(), b, n_eq, o1, o2 }
}

/// A reusable solver slot for half-QPs of one class and horizon (see the module docs). Counts
/// builds and in-place updates.
#[derive(Default)]
pub(crate) struct BandedWorkspace {
    solver: Option<(usize, usize, DefaultSolver<f64>)>,
    /// Solvers built from scratch.
    pub builds: usize,
    /// Solves that reused the built solver.
    pub updates: usize,
}

impl std::fmt::Debug for BandedWorkspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BandedWorkspace").field("builds", &self.builds).field("updates", &self.updates).finish()
    }
}

/// Feasibility tolerance of the returned controls against the rows, relative to 1 + |b|.
const ROW_TOL: f64 = 1e-5;

impl BandedWorkspace {
    /// Solves half `class` (0: accelerations, 1: steering) of `prob` with the pair half-planes
    /// `sides` of that class (others ignored). Requires [`MpcProblem::banded_ok`]. The returned
    /// `u` holds the half's N controls; `cost` is the half's objective up to a constant.
    pub fn solve(&mut self, prob: &MpcProblem, class: usize, sides: &[(usize, Side)]) -> QpSolution {
        debug_assert!(prob.banded_ok(), "banded form needs a separable physics-only problem");
        let n = prob.n;
        let data = half_data(prob, class, sides, false);
        let fresh = !matches!(&self.solver, Some((nn, c, _)) if *nn == n && *c == class);
        if fresh {
            let t = half_data(prob, class, sides, true);
            let cones = [SupportedConeT::ZeroConeT(t.n_eq), SupportedConeT::NonnegativeConeT(t.b.len() - t.n_eq)];
            match DefaultSolver::new(&t.p, &t.q, &t.a, &t.b, &cones, clarabel_settings()) {
                Ok(s) => {
                    self.solver = Some((n, class, s));
                    self.builds += 1;
                }
                Err(_) => {
                    self.solver = None;
                    return QpSolution { status: QpStatus::Failed(SolverStatus::NumericalError), u: vec![0.0; n], cost: f64::INFINITY };
                }
            }
        } else {
            self.updates += 1;
        }
        let (_, _, solver) = self.solver.as_mut().expect("built above");
        let ok = solver.update_P(&data.p.nzval).is_ok()
            && solver.update_q(&data.q).is_ok()
            && solver.update_A(&data.a.nzval).is_ok()
            && solver.update_b(&data.b).is_ok();
        if !ok {
            self.solver = None;
            return QpSolution { status: QpStatus::Failed(SolverStatus::NumericalError), u: vec![0.0; n], cost: f64::INFINITY };
        }
        solver.solve();
        let status = solver.solution.status;
        let z = &solver.solution.x;
        let u: Vec<f64> = (0..n).map(|k| z[3 * k]).collect();
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                if violation(&data, &u, prob, class) <= 0.0 {
                    let cost = solver.solution.obj_val;
                    QpSolution { status: QpStatus::Solved, u, cost }
                } else {
                    QpSolution { status: QpStatus::Failed(status), u, cost: f64::INFINITY }
                }
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpSolution { status: QpStatus::Infeasible, u: vec![0.0; n], cost: f64::INFINITY }
            }
            other => QpSolution { status: QpStatus::Failed(other), u, cost: f64::INFINITY },
        }
    }
}

/// Joins the answers of the two halves into one solution of `prob` with eq. 37's cost.
pub fn join(prob: &MpcProblem, lon: &QpSolution, lat: &QpSolution) -> QpSolution {
    let nu = 2 * prob.n;
    if lon.is_solved() && lat.is_solved() {
        let mut u = vec![0.0; nu];
        for k in 0..prob.n {
            u[2 * k] = lon.u[k];
            u[2 * k + 1] = lat.u[k];
        }
        let cost = prob.cost(&u);
        return QpSolution { status: QpStatus::Solved, u, cost };
    }
    let status = if lon.status == QpStatus::Infeasible || lat.status == QpStatus::Infeasible {
        QpStatus::Infeasible
    } else if !lon.is_solved() {
        lon.status.clone()
    } else {
        lat.status.clone()
    };
    QpSolution { status, u: vec![0.0; nu], cost: f64::INFINITY }
}

/// Solves both halves of `prob` under the half-planes `sides` and joins them.
pub(crate) fn solve_both(ws: &mut [BandedWorkspace; 2], prob: &MpcProblem, sides: &[(usize, Side)]) -> QpSolution {
    let lon = ws[0].solve(prob, 0, sides);
    if lon.status == QpStatus::Infeasible {
        return join(prob, &lon, &lon);
    }
    let lat = ws[1].solve(prob, 1, sides);
    join(prob, &lon, &lat)
}

/// Worst scaled violation of the inequality rows by the states rolled out exactly from the
/// controls `u` (the solver's own state variables are not trusted): positive means violated
/// beyond [`ROW_TOL`].
fn violation(data: &HalfData, u: &[f64], prob: &MpcProblem, class: usize) -> f64 {
    let n = prob.n;
    let o = (&data.o1, &data.o2);
    let e = &prob.ego;
    let mut z = vec![0.0; 3 * n];
    let (mut x1, mut x2) = if class == 0 { (0.0, e.x0[V]) } else { (e.x0[Y], e.x0[PSI]) };
    for k in 0..n {
        let c = if class == 0 { 1.0 } else { e.v_lin[k] };
        let d = if class == 0 { 1.0 } else { e.v_lin[k] / e.wheelbase };
        let nx1 = x1 + e.dt * c * x2;
        let nx2 = x2 + e.dt * d * u[k];
        z[3 * k] = u[k];
        z[3 * k + 1] = nx1 - o.0[k];
        z[3 * k + 2] = nx2 - o.1[k];
        x1 = nx1;
        x2 = nx2;
    }
    // A z <= b on the inequality rows (CSC: accumulate A z column by column).
    let a = &data.a;
    let mut az = vec![0.0; a.m];
    for c in 0..a.n {
        for idx in a.colptr[c]..a.colptr[c + 1] {
            az[a.rowval[idx]] += a.nzval[idx] * z[c];
        }
    }
    (data.n_eq..a.m).map(|r| az[r] - data.b[r] - ROW_TOL * (1.0 + data.b[r].abs())).fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Control;
    use crate::model::{PhysicsModel, SocialModel};
    use crate::mpc::candidates::{enumerate, manoeuvre_sides};
    use crate::mpc::qp::QpWorkspace;
    use crate::mpc::{linearise, MpcSettings, Targets};
    use crate::scene::synthetic::SceneSampler;

    /// The state-space half and the condensed half are the same QP: equal optimal controls and
    /// equal feasibility, for every candidate of several sampled dense scenes.
    #[test]
    fn banded_halves_match_condensed_halves() {
        let settings = MpcSettings { horizon_steps: 12, ..MpcSettings::default() };
        let mut sampler = SceneSampler::new(11);
        let mut ws = [BandedWorkspace::default(), BandedWorkspace::default()];
        let (mut compared, mut infeasible) = (0, 0);
        for _ in 0..8 {
            let scene = sampler.sample();
            let n = settings.horizon_steps;
            let u_ref = vec![Control::zeros(); n];
            let targets = Targets { delta_prev: Some(0.01), ..Targets::for_scene(&scene, &settings) };
            let pred = PhysicsModel::default().predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
            let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
            assert!(prob.banded_ok());
            let halves = prob.split();
            let u_flat = vec![0.0; 2 * n];
            for m in enumerate(&scene, &settings, &prob, &u_flat) {
                let sides = manoeuvre_sides(&scene, &prob, &m, &u_flat);
                for class in 0..2 {
                    let half = &halves[class];
                    let extra: Vec<_> =
                        sides.iter().filter(|(_, s)| s.class() == class).map(|(i, s)| half.restrict(&prob.side_row(*i, *s))).collect();
                    let dense = QpWorkspace::default().solve_parts(&half.p, &half.q, &half.rows, &half.state_rows, &extra, None);
                    let banded = ws[class].solve(&prob, class, &sides);
                    assert_eq!(dense.is_solved(), banded.is_solved(), "{m}: class {class}: {:?} vs {:?}", dense.status, banded.status);
                    if dense.is_solved() {
                        // Same optimum: equal condensed objective (the controls themselves may
                        // differ within the solver tolerance along flat directions).
                        let obj = |u: &[f64]| {
                            let x = nalgebra::DVector::from_column_slice(u);
                            0.5 * (x.transpose() * &half.p * &x)[0] + half.q.dot(&x)
                        };
                        let (jd, jb) = (obj(&dense.u), obj(&banded.u));
                        assert!((jd - jb).abs() <= 1e-6 * jd.abs().max(1.0) + 1e-6, "{m}: class {class}: objective {jd} vs {jb}");
                        compared += 1;
                    } else {
                        infeasible += 1;
                    }
                }
            }
        }
        assert!(compared > 20, "compared {compared} (infeasible {infeasible})");
        assert!(ws[0].builds == 1 && ws[1].builds == 1, "one build per class: {:?}", ws);
        assert!(ws[0].updates > 10);
    }
}
