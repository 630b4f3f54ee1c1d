//! The socially-aware MPC of one planning step as a condensed mixed-integer QP in the 2N ego
//! controls U = (a_0, delta_0, ..., a_{N-1}, delta_{N-1}).
//!
//! Cost, eq. 37 (weights per [`CostWeights`](super::CostWeights)):
//! ```text
//! J = 1/2 sum_k [ w_s (s_k - s_des,k)^2 + w_v (v_k - v_des)^2 + w_y (y_k - y_des)^2 + w_psi psi_k^2 ]
//!   + 1/2 sum_k [ w_a a_k^2 + w_delta delta_k^2 ].
//! ```
//! Eq. 37 sums the state terms over t = 0..N-1; X_t is fixed and u_{N-1} would then be
//! unpenalised by any state, so we sum the state terms over the predicted states k = 1..N and
//! the control terms over k = 0..N-1 (an index shift; the constant X_t term is dropped).
//! With X_k = F_k + G_k U this is J = 1/2 U'PU + q'U + c0 (eqs. 38-40, condensed).
//!
//! Targets in the off-ramp task ([`Targets`]): y_des is the centre of the lane the ego should
//! be in next (the adjacent lane towards the route's off-ramp lane, or the current lane once on
//! it; the current lane with `MpcSettings::keep_lane`, the minimal-risk re-solve's aborted lane
//! change); v_des is the desired speed (the speed limit unless configured) capped at the speed
//! of the lane the ego heads for plus `MpcSettings::merge_speed_margin_mps` (the next lane
//! towards the route while a change is to come, else its leader); s_des,k is a longitudinal
//! target moving from the current speed towards v_des at a comfortable acceleration, i.e. "where
//! the ego would be if it drove at the desired speed profile", so the s term rewards progress
//! without pulling to a fixed point.
//!
//! Convex constraints: the dynamics (eliminated by condensing), acceleration and steering ranges
//! (steering tightened by a lateral-acceleration bound at the reference speed), speed range,
//! heading range, road edges. Collision avoidance (Algorithm 1): for every step k = 1..N and
//! present neighbour j, either |s_j - s_ego| >= s_ref or |y_j - y_ego| >= y_ref. Each such
//! disjunction is a choice of one of four half-planes ([`Side`]); the solvers choose them.

use nalgebra::{DMatrix, DVector};

use crate::dynamics::{HorizonPrediction, EGO, N_VEH, PSI, S, V, Y};
use crate::scene::Scene;

use super::active_set::SparseRow;
use super::settings::{MpcSettings, MERGE_LANE_RANGE_M};

/// One linear inequality g . U <= h.
#[derive(Debug, Clone, PartialEq)]
pub struct LinRow {
    /// Coefficients (2N).
    pub g: Vec<f64>,
    /// Right-hand side.
    pub h: f64,
}

impl LinRow {
    /// g . U - h: positive means violated.
    pub(crate) fn violation(&self, u: &[f64]) -> f64 {
        self.g.iter().zip(u).map(|(a, b)| a * b).sum::<f64>() - self.h
    }
}

/// Scales `r` to unit infinity norm; `Err(())` if it is 0 <= h < 0, `Ok(None)` if trivially true.
fn scaled(r: &LinRow) -> Result<Option<SparseRow>, ()> {
    let scale = r.g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if scale < 1e-12 {
        return if r.h < -1e-9 { Err(()) } else { Ok(None) };
    }
    let nz = r.g.iter().enumerate().filter(|(_, x)| **x != 0.0).map(|(c, x)| (c, x / scale)).collect();
    Ok(Some((nz, r.h / scale)))
}

/// Every row of `rows` scaled ([`scaled`]; trivially true rows dropped); `None` if one can
/// never hold (0 <= h < 0), which makes the QP infeasible.
pub(crate) fn scale_all(rows: &[LinRow]) -> Option<Vec<SparseRow>> {
    let mut out = Vec::with_capacity(rows.len());
    for r in rows {
        match scaled(r) {
            Err(()) => return None,
            Ok(Some(x)) => out.push(x),
            Ok(None) => {}
        }
    }
    Some(out)
}

/// An affine function c + g . U of the ego controls.
#[derive(Debug, Clone, PartialEq)]
pub struct Affine {
    /// Constant part.
    pub c: f64,
    /// Coefficients (2N).
    pub g: Vec<f64>,
}

impl Affine {
    fn eval(&self, u: &[f64]) -> f64 {
        self.c + self.g.iter().zip(u).map(|(a, b)| a * b).sum::<f64>()
    }

    fn range(&self, lo: &[f64], hi: &[f64]) -> (f64, f64) {
        let (mut a, mut b) = (self.c, self.c);
        for ((g, l), h) in self.g.iter().zip(lo).zip(hi) {
            a += (g * l).min(g * h);
            b += (g * l).max(g * h);
        }
        (a, b)
    }
}

/// Which half-plane of Algorithm 1's disjunction a (neighbour, step) pair uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// s_sv - s_ego >= s_ref.
    EgoBehind,
    /// s_ego - s_sv >= s_ref.
    EgoAhead,
    /// y_sv - y_ego >= y_ref (the neighbour is to the left).
    EgoRight,
    /// y_ego - y_sv >= y_ref (the neighbour is to the right).
    EgoLeft,
}

impl Side {
    /// All four sides.
    pub(crate) const ALL: [Side; 4] = [Side::EgoBehind, Side::EgoAhead, Side::EgoRight, Side::EgoLeft];
}

/// The geometry of one collision-avoidance disjunction.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    /// Neighbour slot (1..=6).
    pub slot: usize,
    /// Step (1..=N).
    pub k: usize,
    /// s_sv - s_ego as a function of U.
    pub ds: Affine,
    /// y_sv - y_ego as a function of U.
    pub dy: Affine,
    /// Longitudinal reference distance s_ref (m).
    pub s_ref: f64,
    /// Lateral reference distance y_ref (m).
    pub y_ref: f64,
    /// True when the disjunction holds for every U in the control box (no constraint needed).
    pub always_satisfied: bool,
}

/// The cost targets (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    /// Longitudinal target s_des,k for k = 1..N (m).
    pub s_des: Vec<f64>,
    /// Desired speed v_des (m/s).
    pub v_des: f64,
    /// Desired lateral position y_des (m).
    pub y_des: f64,
    /// Steering applied over the last interval, delta_{-1} (rad), for the steering-rate cost
    /// ([`CostWeights::delta_rate`](super::CostWeights::delta_rate), a cost, not a bound);
    /// `None` at the start of an episode (delta_0 not penalised against it).
    pub delta_prev: Option<f64>,
}

impl Targets {
    /// Targets for `scene` under `settings` (see the module docs).
    pub fn for_scene(scene: &Scene, settings: &MpcSettings) -> Self {
        let ego = scene.ego();
        let lanes = &scene.road.lanes;
        let lane_now = lanes.index_of(ego.state[Y]);
        let lane_route = lanes.index_of(scene.road.route_lane_y_m);
        let lane_next = if settings.keep_lane { lane_now } else { lane_now + (lane_route - lane_now).clamp(-1, 1) };
        let v_des = scene.road.desired_speed_mps(settings.v_des_mps);
        let v_des = match settings.merge_speed_margin_mps {
            Some(margin) => heading_lane_speed(scene, lane_route, lane_now).map_or(v_des, |v| v_des.min(v + margin)),
            None => v_des,
        };
        let half = 0.5 * ego.width_m;
        let y_des = lanes
            .centre_y(lane_next)
            .clamp(scene.road.y_right_edge_m + half, (scene.road.y_left_edge_m - half).max(scene.road.y_right_edge_m + half));
        let (dt, acc) = (settings.dt(), settings.target_accel_mps2);
        let mut s = ego.state[S];
        let mut s_des = Vec::with_capacity(settings.horizon_steps);
        for k in 0..settings.horizon_steps {
            let t = k as f64 * dt;
            let v = ego.state[V] + (v_des - ego.state[V]).clamp(-acc * t, acc * t);
            s += v * dt;
            s_des.push(s);
        }
        Self { s_des, v_des, y_des, delta_prev: None }
    }
}

/// The speed (m/s) of the traffic of the lane the ego heads for: while a lane change towards
/// the route (lane `route`; the ego is in `now`) is to come, the mean speed of the next lane's
/// front and rear slots; on the route lane, its leader's. Only vehicles within
/// [`MERGE_LANE_RANGE_M`] count; `None` if there are none.
fn heading_lane_speed(scene: &Scene, route: i32, now: i32) -> Option<f64> {
    let slots: &[usize] = match route.cmp(&now) {
        std::cmp::Ordering::Less => &[crate::scene::slot::RFV, crate::scene::slot::RRV],
        std::cmp::Ordering::Greater => &[crate::scene::slot::LFV, crate::scene::slot::LRV],
        std::cmp::Ordering::Equal => &[crate::scene::slot::FV],
    };
    let s_ego = scene.ego().state[S];
    let speeds: Vec<f64> = slots
        .iter()
        .filter_map(|&j| scene.vehicles[j].as_ref())
        .filter(|sv| (sv.state[S] - s_ego).abs() <= MERGE_LANE_RANGE_M)
        .map(|sv| sv.state[V])
        .collect();
    (!speeds.is_empty()).then(|| speeds.iter().sum::<f64>() / speeds.len() as f64)
}

/// The condensed MIQP of one planning step for one linearisation / model answer.
#[derive(Debug, Clone)]
pub struct MpcProblem {
    /// Horizon N.
    pub n: usize,
    /// Hessian P (2N x 2N, symmetric).
    pub p: DMatrix<f64>,
    /// Linear cost q (2N).
    pub q: DVector<f64>,
    /// Constant cost c0, so that J(U) = 1/2 U'PU + q'U + c0 is eq. 37's value.
    pub c0: f64,
    /// Control-box rows (one non-zero each; always in the QP).
    pub rows: Vec<LinRow>,
    /// Speed, heading and road-edge range rows (dense in U; added lazily by the QP solver).
    pub state_rows: Vec<LinRow>,
    /// Collision-avoidance disjunctions of the present neighbours.
    pub pairs: Vec<Pair>,
    /// Control box lower bounds (2N).
    pub u_lo: Vec<f64>,
    /// Control box upper bounds (2N).
    pub u_hi: Vec<f64>,
    /// The prediction matrices the problem was built from.
    pub pred: HorizonPrediction,
    /// True when the problem separates into a longitudinal QP in the accelerations and a
    /// lateral QP in the steering angles (no cost or row couples them; the case for the
    /// physics-only model, whose neighbours do not respond to U within the QP).
    pub separable: bool,
    /// The ego's own dynamics, cost and ranges in state-space form (for [`super::banded`]).
    pub ego: EgoStateSpace,
    /// `rows` and `state_rows` scaled for the condensed QP solver, made once at the first
    /// solve and shared by every node and candidate of this problem (`None`: a row that can
    /// never hold). The rows must not change after the first solve.
    scaled: std::sync::OnceLock<Option<ScaledRows>>,
}

/// The box rows and the state rows of a problem, scaled ([`scale_all`]).
type ScaledRows = (Vec<SparseRow>, Vec<SparseRow>);

/// The ego's part of the problem before condensing: what the state-space halves of
/// [`super::banded`] are built from. Valid for the banded form only when
/// [`MpcProblem::banded_ok`] (physics-only prediction, separable problem).
#[derive(Debug, Clone)]
pub struct EgoStateSpace {
    /// Ego state X_t = (s, v, y, psi) (m, m/s, m, rad).
    pub x0: crate::dynamics::State,
    /// Linearisation speeds v_lin,k (m/s), k = 0..N-1.
    pub v_lin: Vec<f64>,
    /// Step (s).
    pub dt: f64,
    /// Wheelbase l_f + l_r (m).
    pub wheelbase: f64,
    /// Cost weights of eq. 37.
    pub weights: super::settings::CostWeights,
    /// Cost targets.
    pub targets: Targets,
    /// Speed range (lo, hi) of v_k, k = 1..N (m/s), start envelope included.
    pub v_range: Vec<(f64, f64)>,
    /// Heading range of psi_k, k = 1..N (rad).
    pub psi_range: Vec<(f64, f64)>,
    /// Lateral range of y_k, k = 1..N (m).
    pub y_range: Vec<(f64, f64)>,
}

/// One half of a separable problem: the QP in a subset of the controls.
#[derive(Debug, Clone)]
pub struct SubProblem {
    /// Columns of U this half owns (even: a_k, odd: delta_k).
    pub cols: Vec<usize>,
    /// Hessian block.
    pub p: DMatrix<f64>,
    /// Linear cost block.
    pub q: DVector<f64>,
    /// Box rows restricted to the columns.
    pub rows: Vec<LinRow>,
    /// State-range rows restricted to the columns.
    pub state_rows: Vec<LinRow>,
}

impl SubProblem {
    /// `r` restricted to this half's columns.
    pub fn restrict(&self, r: &LinRow) -> LinRow {
        LinRow { g: self.cols.iter().map(|&c| r.g[c]).collect(), h: r.h }
    }
}

/// Which columns a row touches: 0 only a's, 1 only delta's, 2 both, 3 none.
fn row_class(g: &[f64]) -> u8 {
    let a = g.iter().step_by(2).any(|x| *x != 0.0);
    let d = g.iter().skip(1).step_by(2).any(|x| *x != 0.0);
    match (a, d) {
        (true, false) => 0,
        (false, true) => 1,
        (true, true) => 2,
        (false, false) => 3,
    }
}

impl Side {
    /// The control class the half-plane constrains when the problem is separable: 0 for the
    /// longitudinal sides (accelerations), 1 for the lateral ones (steering).
    pub(crate) fn class(self) -> usize {
        match self {
            Side::EgoBehind | Side::EgoAhead => 0,
            Side::EgoRight | Side::EgoLeft => 1,
        }
    }
}

impl MpcProblem {
    /// Builds the problem from the condensed prediction `pred` (its mask says which neighbours
    /// exist), the ego's reference speeds `v_ref[k]` (k = 0..N-1, for the steering range) and
    /// the targets.
    pub fn build(scene: &Scene, settings: &MpcSettings, pred: HorizonPrediction, v_ref: &[f64], targets: &Targets) -> Self {
        let n = pred.n;
        let nu = 2 * n;
        let w = &settings.weights;
        let ego = scene.ego();
        let wb = settings.geom.wheelbase();
        // Cost: state terms k = 1..N, control terms k = 0..N-1.
        let mut p = DMatrix::<f64>::zeros(nu, nu);
        let mut q = DVector::<f64>::zeros(nu);
        let mut c0 = 0.0;
        for k in 1..=n {
            let g = &pred.g[k];
            let f = &pred.f[k];
            let refs = [(S, w.s, targets.s_des[k - 1]), (V, w.v, targets.v_des), (Y, w.y, targets.y_des), (PSI, w.psi, 0.0)];
            for (row, weight, target) in refs {
                if weight == 0.0 {
                    continue;
                }
                let r = 4 * EGO + row;
                let e = f[r] - target;
                c0 += 0.5 * weight * e * e;
                let cols = 2 * k;
                for a in 0..cols {
                    let ga = g[(r, a)];
                    if ga == 0.0 {
                        continue;
                    }
                    q[a] += weight * ga * e;
                    for b in 0..cols {
                        p[(a, b)] += weight * ga * g[(r, b)];
                    }
                }
            }
        }
        for k in 0..n {
            p[(2 * k, 2 * k)] += w.a;
            p[(2 * k + 1, 2 * k + 1)] += w.delta;
        }
        // Steering-rate smoothness (not in eq. 37, see CostWeights::delta_rate).
        let wr = w.delta_rate / (settings.dt() * settings.dt());
        if wr > 0.0 {
            for k in 1..n {
                let (c, d) = (2 * k + 1, 2 * k - 1);
                p[(c, c)] += wr;
                p[(d, d)] += wr;
                p[(c, d)] -= wr;
                p[(d, c)] -= wr;
            }
            if let Some(d0) = targets.delta_prev {
                p[(1, 1)] += wr;
                q[1] -= wr * d0;
                c0 += 0.5 * wr * d0 * d0;
            }
        }
        // Control box.
        let mut u_lo = vec![0.0; nu];
        let mut u_hi = vec![0.0; nu];
        let mut rows = Vec::new();
        let unit = |c: usize, sign: f64| {
            let mut g = vec![0.0; nu];
            g[c] = sign;
            g
        };
        for k in 0..n {
            let v = v_ref.get(k).copied().unwrap_or(ego.state[V]).abs().max(1.0);
            let d_b = settings.delta_max.min(settings.a_lat_max * wb / (v * v));
            u_lo[2 * k] = settings.a_min;
            u_hi[2 * k] = settings.a_max;
            u_lo[2 * k + 1] = -d_b;
            u_hi[2 * k + 1] = d_b;
            rows.push(LinRow { g: unit(2 * k, 1.0), h: settings.a_max });
            rows.push(LinRow { g: unit(2 * k, -1.0), h: -settings.a_min });
            rows.push(LinRow { g: unit(2 * k + 1, 1.0), h: d_b });
            rows.push(LinRow { g: unit(2 * k + 1, -1.0), h: d_b });
        }
        let mut state_rows = Vec::new();
        let (mut v_range, mut psi_range, mut y_range) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        // State ranges with a start envelope: a state already outside a range at t is allowed
        // to return at the rate the controls allow, instead of making the QP infeasible.
        let v_max = scene.road.speed_limit_mps * settings.speed_limit_factor;
        let half_w = 0.5 * ego.width_m;
        let (mut y_lo, mut y_hi) = (scene.road.y_right_edge_m, scene.road.y_left_edge_m);
        if settings.stay_in_lane && !scene.road.lanes.is_empty() {
            let lane = scene.ego_lane();
            let (centre, half_lane) = (scene.road.lanes.centre_y(lane), 0.5 * scene.road.lanes.width(lane));
            (y_lo, y_hi) = (y_lo.max(centre - half_lane), y_hi.min(centre + half_lane));
        }
        let y_lo = y_lo + half_w;
        let y_hi = (y_hi - half_w).max(y_lo);
        let x0 = &ego.state;
        let v_rec = -settings.a_min * settings.dt();
        let psi_rec = settings.dt() * x0[V].abs().max(1.0) / wb * settings.delta_max.min(settings.a_lat_max * wb / x0[V].abs().max(1.0).powi(2));
        let y_rec = 0.3;
        for k in 1..=n {
            let kf = k as f64;
            let env = |excess: f64, rate: f64| (excess - rate * (kf - 1.0)).max(0.0);
            let v_hi_k = v_max + env(x0[V] - v_max, v_rec) + 1e-6;
            let v_lo_k = settings.v_min - env(settings.v_min - x0[V], settings.a_max * settings.dt()) - 1e-6;
            let psi_k = settings.psi_max + env(x0[PSI].abs() - settings.psi_max, psi_rec) + 1e-6;
            let y1 = pred.f[1][Y]; // y_1 does not depend on U
            let y_hi_k = y_hi + env(y1 - y_hi, y_rec) + 1e-6;
            let y_lo_k = y_lo - env(y_lo - y1, y_rec) - 1e-6;
            v_range.push((v_lo_k, v_hi_k));
            psi_range.push((-psi_k, psi_k));
            y_range.push((y_lo_k, y_hi_k));
            for (row, lo, hi) in [(V, v_lo_k, v_hi_k), (PSI, -psi_k, psi_k), (Y, y_lo_k, y_hi_k)] {
                let a = affine_row(&pred, k, 4 * EGO + row);
                state_rows.push(LinRow { g: a.g.clone(), h: hi - a.c });
                state_rows.push(LinRow { g: a.g.iter().map(|x| -x).collect(), h: a.c - lo });
            }
        }
        // Collision-avoidance pairs.
        let mut pairs = Vec::new();
        for slot in 1..N_VEH {
            let Some(sv) = scene.vehicles[slot].filter(|_| pred.mask[slot]) else { continue };
            let s_ref0 = 0.5 * (ego.length_m + sv.length_m) + settings.s_margin_m;
            let y_ref0 = 0.5 * (ego.width_m + sv.width_m) + settings.y_margin_m;
            // Start envelope: X_1 does not depend on U (eq. 13 is explicit), so if the
            // prediction of step 1 is already inside the reference box (the plant drifted a few
            // cm past a plan that rode the boundary), shrink both references by that intrusion
            // plus 5 cm and let them recover at 5 cm per step (well within the lateral authority
            // the steering range gives) instead of declaring every plan infeasible.
            let ds1 = pred.f[1][4 * slot + S] - pred.f[1][4 * EGO + S];
            let dy1 = pred.f[1][4 * slot + Y] - pred.f[1][4 * EGO + Y];
            let intrusion = (s_ref0 - ds1.abs()).min(y_ref0 - dy1.abs());
            for k in 1..=n {
                let shrink =
                    if intrusion > 0.0 && intrusion <= MAX_INTRUSION_M { (intrusion + 0.05 - 0.05 * (k as f64 - 1.0)).max(0.0) } else { 0.0 };
                let (s_ref, y_ref) = ((s_ref0 - shrink).max(0.0), (y_ref0 - shrink).max(0.0));
                let ds = diff_row(&pred, k, 4 * slot + S, 4 * EGO + S);
                let dy = diff_row(&pred, k, 4 * slot + Y, 4 * EGO + Y);
                let (s_lo, s_hi) = ds.range(&u_lo, &u_hi);
                let (y_lo_r, y_hi_r) = dy.range(&u_lo, &u_hi);
                let always = s_lo >= s_ref || s_hi <= -s_ref || y_lo_r >= y_ref || y_hi_r <= -y_ref;
                pairs.push(Pair { slot, k, ds, dy, s_ref, y_ref, always_satisfied: always });
            }
        }
        let ego_ss = EgoStateSpace {
            x0: ego.state,
            v_lin: if pred.ego_v_lin.len() >= n { pred.ego_v_lin.clone() } else { vec![ego.state[V]; n] },
            dt: settings.dt(),
            wheelbase: wb,
            weights: *w,
            targets: targets.clone(),
            v_range,
            psi_range,
            y_range,
        };
        let mut prob =
            Self { n, p, q, c0, rows, state_rows, pairs, u_lo, u_hi, pred, separable: false, ego: ego_ss, scaled: std::sync::OnceLock::new() };
        prob.separable = prob.check_separable();
        prob
    }

    /// The box rows and state rows scaled for the condensed QP solver (made at the first call).
    pub(crate) fn scaled_rows(&self) -> Option<&ScaledRows> {
        self.scaled.get_or_init(|| Some((scale_all(&self.rows)?, scale_all(&self.state_rows)?))).as_ref()
    }

    /// True when the halves can be solved in the state-space form of [`super::banded`]: the
    /// problem is separable and came from a physics-only prediction (the ego evolves by its own
    /// block of eq. 13, neighbours do not depend on U).
    pub fn banded_ok(&self) -> bool {
        self.separable && self.pred.physics_only && self.ego.v_lin.len() == self.n
    }

    fn check_separable(&self) -> bool {
        let nu = 2 * self.n;
        for a in (0..nu).step_by(2) {
            for d in (1..nu).step_by(2) {
                if self.p[(a, d)] != 0.0 {
                    return false;
                }
            }
        }
        let rows_ok = self.rows.iter().chain(&self.state_rows).all(|r| row_class(&r.g) != 2);
        let pairs_ok = self.pairs.iter().all(|p| matches!(row_class(&p.ds.g), 0 | 3) && matches!(row_class(&p.dy.g), 1 | 3));
        rows_ok && pairs_ok
    }

    /// The two halves (accelerations, steering) of a separable problem.
    pub fn split(&self) -> [SubProblem; 2] {
        let nu = 2 * self.n;
        std::array::from_fn(|class| {
            let cols: Vec<usize> = (class..nu).step_by(2).collect();
            let m = cols.len();
            let p = DMatrix::from_fn(m, m, |i, j| self.p[(cols[i], cols[j])]);
            let q = DVector::from_fn(m, |i, _| self.q[cols[i]]);
            let pick = |rows: &[LinRow]| -> Vec<LinRow> {
                rows.iter()
                    .filter(|r| row_class(&r.g) as usize == class)
                    .map(|r| LinRow { g: cols.iter().map(|&c| r.g[c]).collect(), h: r.h })
                    .collect()
            };
            // Rows touching no column (constant checks) go to the first half.
            let mut rows = pick(&self.rows);
            let mut state_rows = pick(&self.state_rows);
            if class == 0 {
                let consts = |rs: &[LinRow]| -> Vec<LinRow> {
                    rs.iter().filter(|r| row_class(&r.g) == 3).map(|r| LinRow { g: vec![0.0; m], h: r.h }).collect()
                };
                rows.extend(consts(&self.rows));
                state_rows.extend(consts(&self.state_rows));
            }
            SubProblem { cols, p, q, rows, state_rows }
        })
    }

    /// Eq. 37's value J(U).
    pub fn cost(&self, u: &[f64]) -> f64 {
        let uv = DVector::from_column_slice(u);
        0.5 * (uv.transpose() * &self.p * &uv)[0] + self.q.dot(&uv) + self.c0
    }

    /// The half-plane `side` of pair `i` as g . U <= h.
    pub(crate) fn side_row(&self, i: usize, side: Side) -> LinRow {
        let p = &self.pairs[i];
        let neg = |a: &Affine| a.g.iter().map(|x| -x).collect::<Vec<_>>();
        match side {
            Side::EgoBehind => LinRow { g: neg(&p.ds), h: p.ds.c - p.s_ref },
            Side::EgoAhead => LinRow { g: p.ds.g.clone(), h: -p.s_ref - p.ds.c },
            Side::EgoRight => LinRow { g: neg(&p.dy), h: p.dy.c - p.y_ref },
            Side::EgoLeft => LinRow { g: p.dy.g.clone(), h: -p.y_ref - p.dy.c },
        }
    }

    /// How far U is from satisfying pair `i`'s disjunction (m; <= 0 means satisfied).
    pub(crate) fn pair_violation(&self, i: usize, u: &[f64]) -> f64 {
        let p = &self.pairs[i];
        let (ds, dy) = (p.ds.eval(u), p.dy.eval(u));
        (p.s_ref - ds.abs()).min(p.y_ref - dy.abs())
    }

    /// Worst disjunction violation over all pairs (m; <= 0 means collision-free as predicted).
    pub fn max_pair_violation(&self, u: &[f64]) -> f64 {
        (0..self.pairs.len()).map(|i| self.pair_violation(i, u)).fold(f64::NEG_INFINITY, f64::max)
    }

    /// Worst violation of the convex rows.
    pub fn max_row_violation(&self, u: &[f64]) -> f64 {
        self.rows.iter().chain(&self.state_rows).map(|r| r.violation(u)).fold(f64::NEG_INFINITY, f64::max)
    }

    /// True if `side` of pair `i` cannot hold for any U in the control box.
    pub(crate) fn side_impossible(&self, i: usize, side: Side) -> bool {
        let r = self.side_row(i, side);
        let min: f64 = r.g.iter().zip(&self.u_lo).zip(&self.u_hi).map(|((g, l), h)| (g * l).min(g * h)).sum();
        min > r.h + 1e-9
    }

    /// Predicted (s_sv - s_ego, y_sv - y_ego) of pair `i` for controls U.
    pub(crate) fn pair_offsets(&self, i: usize, u: &[f64]) -> (f64, f64) {
        (self.pairs[i].ds.eval(u), self.pairs[i].dy.eval(u))
    }
}

/// Largest step-1 intrusion into a reference box that the start envelope absorbs (m); deeper
/// intrusions are genuine conflicts and leave the MIQP infeasible.
pub(crate) const MAX_INTRUSION_M: f64 = 0.5;

fn affine_row(pred: &HorizonPrediction, k: usize, row: usize) -> Affine {
    let g = &pred.g[k];
    Affine { c: pred.f[k][row], g: (0..g.ncols()).map(|c| g[(row, c)]).collect() }
}

/// Row `a` minus row `b` of X_k = F_k + G_k U as an affine function of U (one allocation).
fn diff_row(pred: &HorizonPrediction, k: usize, a: usize, b: usize) -> Affine {
    let g = &pred.g[k];
    Affine { c: pred.f[k][a] - pred.f[k][b], g: (0..g.ncols()).map(|c| g[(a, c)] - g[(b, c)]).collect() }
}

/// The reference of one linearisation: the model's answer for a reference ego plan, rolled out
/// with eq. 13 at self-consistent speeds, condensed, and turned into the MIQP.
///
/// The speeds at which A and B are evaluated (eqs. 8-9) are the reference rollout's speeds, so
/// the condensed model is exact along `u_ref` and first-order accurate near it.
pub fn linearise(
    scene: &Scene,
    settings: &MpcSettings,
    prediction: &crate::model::SocialPrediction,
    u_ref: &[crate::dynamics::Control],
    targets: &Targets,
) -> MpcProblem {
    use crate::dynamics::social::step_social;
    let n = prediction.matrices.horizon();
    let mask = scene.mask();
    let mut reactions = prediction.most_probable().means(n);
    let x0 = scene.stacked_state();
    let xp = scene.stacked_prev_state();
    // Neighbours seen braking hard are predicted to keep braking until they stop (see
    // `MpcSettings::persist_braking_mps2`): a model that assumes they keep their speed lets the
    // ego close in on a stopping leader until only the fallback is left.
    let braking: [Option<f64>; N_VEH] = std::array::from_fn(|i| {
        let a = (x0[4 * i + V] - xp[4 * i + V]) / settings.dt();
        (i != EGO && mask[i] && settings.persist_braking_mps2 > 0.0 && a <= -settings.persist_braking_mps2).then_some(a)
    });
    let mut v_lin = Vec::with_capacity(n);
    let (mut x, mut prev) = (x0, xp);
    for k in 0..n {
        for (i, a_seen) in braking.iter().enumerate() {
            if let Some(a_seen) = a_seen {
                let r = &mut reactions[k][i - 1][0];
                *r = r.min(*a_seen).max(-x[4 * i + V].max(0.0) / settings.dt());
            }
        }
        let v: [f64; N_VEH] = std::array::from_fn(|i| x[4 * i + V]);
        v_lin.push(v);
        let next = step_social(
            &settings.geom,
            settings.dt(),
            &mask,
            &v,
            &x,
            &prev,
            &u_ref[k],
            &reactions[k],
            &prediction.matrices,
            k,
            settings.ego_social_rows,
        );
        prev = x;
        x = next;
    }
    let pred =
        crate::dynamics::condense(&settings.geom, settings.dt(), &mask, &x0, &xp, &v_lin, &prediction.matrices, &reactions, settings.ego_social_rows);
    let v_ref: Vec<f64> = v_lin.iter().map(|v| v[EGO]).collect();
    MpcProblem::build(scene, settings, pred, &v_ref, targets)
}
