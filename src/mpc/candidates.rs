//! Candidate manoeuvres of the fast solver ([`super::fast`], stage 2): which lane-keeping and
//! lane-change plans are tried, and which half-plane of every collision disjunction each one
//! fixes, so that a candidate is one convex QP.
//!
//! A candidate ([`Manoeuvre`]) is a lateral plan, "keep the lane" or "change one lane left or
//! right", with an insertion gap among the target lane's vehicles, an entry time (a step at
//! which that gap opens within the ego's reachable positions, plus the delays
//! `change_start_s`), and a time after which the ego must be laterally clear of its current
//! lane's vehicles (the earliest clearance its fastest lateral motion allows plus
//! `change_window_s`, or never within the horizon). It fixes the half-plane of every
//! (neighbour, step) pair: a neighbour in a lane the ego occupies at that step gets a
//! longitudinal half-plane (ahead of or behind it, by the gap choice; the current order for the
//! ego's own lane), any other neighbour the lateral half-plane on its side. The QP then decides
//! the motion within that topology. Candidates that fix identical half-planes are solved once.
//! Each candidate's answer is feasible for the full MIQP.
//!
//! Changes to "away from the route lane" are enumerated only as an escape (no delays).

use crate::dynamics::{N_VEH, S, Y};
use crate::scene::Scene;

use super::problem::{LinRow, MpcProblem, Side};
use super::settings::MpcSettings;

/// A candidate manoeuvre of the fast solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Manoeuvre {
    /// Lane change: -1 right, 0 keep, +1 left.
    pub lane_change: i32,
    /// Last step (0..N) at which the ego is only in its current lane.
    pub start_step: usize,
    /// Last step at which the ego may still overlap its current lane.
    pub end_step: usize,
    /// Insertion gap among the target lane's vehicles sorted by s: ego ahead of the `gap`
    /// rearmost ones, behind the others.
    pub gap: usize,
    /// Per slot: keep ahead of (true) or behind (false) that neighbour when longitudinal.
    pub ahead_of: [bool; N_VEH],
    /// Per slot: entry step offset for target-lane neighbours (the ego may be longitudinal-only
    /// to neighbour j from step `start_step + enter_shift[j] + 1` on); set by the timing search.
    pub enter_shift: [i8; N_VEH],
}

impl std::fmt::Display for Manoeuvre {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.lane_change {
            0 => write!(f, "keep lane"),
            d => write!(f, "change {} after step {} (gap {})", if d > 0 { "left" } else { "right" }, self.start_step, self.gap),
        }
    }
}

/// Bounds on the ego's s_k (k = 0..=n) under eq. 13 with a in [a_lo, a_hi] and v in
/// [0, v_max]: throttle up to v_max, braking down to standstill.
fn reachable_s(settings: &MpcSettings, x: &crate::dynamics::State, v_max: f64, n: usize, a_lo: f64, a_hi: f64) -> (Vec<f64>, Vec<f64>) {
    let dt = settings.dt();
    let v0 = x[crate::dynamics::V];
    let (mut s_lo, mut v_lo, mut s_hi, mut v_hi) = (x[S], v0, x[S], v0);
    let (mut lo, mut hi) = (vec![s_lo], vec![s_hi]);
    for _ in 0..n {
        s_lo += dt * v_lo;
        s_hi += dt * v_hi;
        v_lo = (v_lo + dt * a_lo).max(0.0_f64.min(v0));
        v_hi = (v_hi + dt * a_hi).min(v_max.max(v0));
        lo.push(s_lo);
        hi.push(s_hi);
    }
    (lo, hi)
}

/// Steps k >= 1 at which the gap opens: some reachable ego position is at least s_ref behind
/// every target-lane vehicle ranked >= `gap` and s_ref ahead of those ranked < `gap` (neighbour
/// positions as predicted for `u_ref`) at k but not at k - 1. A gap can open, close (a faster
/// follower catches up) and open again (it brakes for its own leader), hence several.
fn gap_opens(prob: &MpcProblem, u_ref: &[f64], in_target: &[(f64, usize)], gap: usize, s_min: &[f64], s_max: &[f64]) -> Vec<usize> {
    let n = prob.n;
    let refs: Vec<(usize, f64)> = in_target.iter().map(|(_, j)| (*j, prob.pairs.iter().find(|p| p.slot == *j).map_or(0.0, |p| p.s_ref))).collect();
    let open = |k: usize| {
        let mut lo = s_min[k];
        let mut hi = s_max[k];
        for (rank, (j, s_ref)) in refs.iter().enumerate() {
            let s_j = prob.pred.entry(k, 4 * j + S, u_ref);
            if rank < gap {
                lo = lo.max(s_j + s_ref);
            } else {
                hi = hi.min(s_j - s_ref);
            }
        }
        lo <= hi
    };
    let mut out = Vec::new();
    let mut was_open = false;
    for k in 1..=n {
        let o = open(k);
        if o && !was_open {
            out.push(k);
        }
        was_open = o;
    }
    out
}

/// Steps until the ego could reach lateral position `y_clear` moving in direction `d`, with the
/// fastest lateral motion the ranges allow (steering at its lateral-acceleration bound until the
/// heading reaches psi_max, linear model of eq. 13 at the current speed); `n` if not within `n`.
fn earliest_clearance(settings: &MpcSettings, x: &crate::dynamics::State, d: i32, y_clear: f64, n: usize) -> usize {
    let dt = settings.dt();
    let wb = settings.geom.wheelbase();
    let v = x[crate::dynamics::V].abs().max(1.0);
    let d_b = settings.delta_max.min(settings.a_lat_max * wb / (v * v));
    let dir = f64::from(d);
    let (mut y, mut psi) = (x[Y], x[crate::dynamics::PSI]);
    for k in 1..=n {
        y += dt * v * psi;
        psi = (psi + dt * v / wb * d_b * dir).clamp(-settings.psi_max, settings.psi_max);
        if (y - y_clear) * dir >= 0.0 {
            return k;
        }
    }
    n
}

/// Acceleration bound (m/s^2) of the "comfortable" reachable set used to time lane-change entries.
const COMFORT_ACCEL: f64 = 1.5;

/// Enumerates the candidates for `prob` (linearised around `u_ref`).
pub fn enumerate(scene: &Scene, settings: &MpcSettings, prob: &MpcProblem, u_ref: &[f64]) -> Vec<Manoeuvre> {
    let ego = scene.ego();
    let lanes = &scene.road.lanes;
    let n = prob.n;
    let lane0 = lanes.index_of(ego.state[Y]);
    let mut ahead_of = [false; N_VEH];
    for j in 1..N_VEH {
        if let Some(v) = &scene.vehicles[j] {
            ahead_of[j] = ego.state[S] > v.state[S];
        }
    }
    let keep = Manoeuvre { lane_change: 0, start_step: n, end_step: n, gap: 0, ahead_of, enter_shift: [0; N_VEH] };
    let mut out = vec![keep];
    let half = 0.5 * ego.width_m;
    let lane_route = lanes.index_of(scene.road.route_lane_y_m);
    let steps = |t: &f64| (t / settings.dt()).round() as i64;
    let v_max = scene.road.speed_limit_mps * settings.speed_limit_factor;
    let (s_min, s_max) = reachable_s(settings, &ego.state, v_max, n, settings.a_min, settings.a_max);
    // Positions reachable with comfortable accelerations: a gap that opens only by hard braking
    // early may open comfortably later, which is often the cheaper entry.
    let (c_min, c_max) = reachable_s(settings, &ego.state, v_max, n, -COMFORT_ACCEL, COMFORT_ACCEL);
    for d in [-1i32, 1] {
        // A change away from the route lane adds w_y ((2w)^2 - w^2) / 2, about 2000 per step, to
        // the cost; it is only an escape: no delayed entries.
        // With the lane change aborted (`keep_lane`, the minimal-risk re-solve) both sides are escapes.
        let away = settings.keep_lane || (lane_route != lane0 && (lane_route - lane0).signum() != d);
        let centre = lanes.centre_y(lane0 + d);
        if centre < scene.road.y_right_edge_m + half - 1e-9 || centre > scene.road.y_left_edge_m - half + 1e-9 {
            continue;
        }
        // Target-lane neighbours sorted by s: (s, slot).
        let mut in_target: Vec<(f64, usize)> = (1..N_VEH)
            .filter(|&j| prob.pred.mask[j])
            .filter_map(|j| scene.vehicles[j].map(|v| (v.state, j)))
            .filter(|(x, _)| lanes.index_of(x[Y]) == lane0 + d)
            .map(|(x, j)| (x[S], j))
            .collect();
        in_target.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Current-lane neighbours the ego must clear laterally: the y it must pass.
        let clear_y: Option<f64> = (1..N_VEH)
            .filter(|&j| prob.pred.mask[j])
            .filter_map(|j| scene.vehicles[j])
            .filter(|v| lanes.index_of(v.state[Y]) == lane0)
            .map(|v| v.state[Y] + f64::from(d) * (0.5 * (ego.width_m + v.width_m) + settings.y_margin_m))
            .reduce(|a, b| if d > 0 { a.max(b) } else { a.min(b) });
        let k_clear = clear_y.map(|yc| earliest_clearance(settings, &ego.state, d, yc, n));
        for gap in 0..=in_target.len() {
            let mut a = ahead_of;
            for (rank, (_, j)) in in_target.iter().enumerate() {
                a[*j] = rank < gap;
            }
            // Earliest step at which the gap is open within the ego's reachable s range.
            let mut entries = gap_opens(prob, u_ref, &in_target, gap, &s_min, &s_max);
            entries.truncate(if away { 1 } else { 2 });
            if !away {
                entries.extend(gap_opens(prob, u_ref, &in_target, gap, &c_min, &c_max).into_iter().take(1));
            }
            let mut starts: Vec<usize> = entries
                .iter()
                .flat_map(|&k_enter| {
                    settings
                        .change_start_s
                        .iter()
                        .take(if away { 1 } else { usize::MAX })
                        .map(move |t| (k_enter as i64 - 1 + steps(t)).clamp(0, n as i64 - 1) as usize)
                })
                .collect();
            starts.sort_unstable();
            starts.dedup();
            for &k_s in &starts {
                let mut ends: Vec<usize> = match k_clear {
                    Some(k_c) => settings
                        .change_window_s
                        .iter()
                        .map(|t| (k_s as i64 + k_c as i64 - 1 + steps(t)).clamp(k_s as i64, n as i64) as usize)
                        .collect(),
                    None => Vec::new(),
                };
                ends.push(n);
                ends.dedup();
                for &end in &ends {
                    out.push(Manoeuvre { lane_change: d, start_step: k_s, end_step: end, gap, ahead_of: a, enter_shift: [0; N_VEH] });
                }
            }
        }
    }
    let _ = u_ref;
    out
}

/// The half-planes manoeuvre `m` fixes, as rows for `prob`, judged on the neighbours' lanes
/// predicted for controls `u_ref`.
pub fn manoeuvre_rows(scene: &Scene, prob: &MpcProblem, m: &Manoeuvre, u_ref: &[f64]) -> Vec<LinRow> {
    manoeuvre_sides(scene, prob, m, u_ref).into_iter().map(|(i, side)| prob.side_row(i, side)).collect()
}

/// The (pair index, half-plane) choices manoeuvre `m` fixes (pairs that always hold omitted).
pub(crate) fn manoeuvre_sides(scene: &Scene, prob: &MpcProblem, m: &Manoeuvre, u_ref: &[f64]) -> Vec<(usize, Side)> {
    let lanes = &scene.road.lanes;
    let lane0 = lanes.index_of(scene.ego().state[Y]);
    let mut rows = Vec::new();
    for (i, pair) in prob.pairs.iter().enumerate() {
        if pair.always_satisfied {
            continue;
        }
        let lane_j = lanes.index_of(prob.pred.entry(pair.k, 4 * pair.slot + Y, u_ref));
        let (k, d) = (pair.k as i64, m.lane_change);
        let target = lane0 + d;
        let in_origin = d == 0 || k <= m.end_step as i64;
        let in_target = d != 0 && k > m.start_step as i64 + i64::from(m.enter_shift[pair.slot]);
        let longitudinal = if lane_j == lane0 { in_origin } else { d != 0 && lane_j == target && in_target };
        let side = if longitudinal {
            if m.ahead_of[pair.slot] {
                Side::EgoAhead
            } else {
                Side::EgoBehind
            }
        } else {
            // The ego's lateral position relative to this neighbour's lane.
            let ego_lane = if lane_j == lane0 && d != 0 {
                target // left the current lane: on the target side of it
            } else if lane_j == target && d != 0 {
                lane0 // not yet entered for this neighbour: on the current-lane side
            } else if in_target && !in_origin {
                target
            } else {
                lane0
            };
            let lateral = if lane_j > ego_lane { Side::EgoRight } else { Side::EgoLeft };
            // A neighbour in another lane that is still longitudinally clear (at the reference)
            // where the lateral half-plane is tight, e.g. a faster car approaching from behind
            // in the next lane while the ego is over the line: keep the longitudinal side where
            // the lateral one is violated at the reference within the first three steps (where
            // the steering has almost no lateral authority yet).
            let longi = if m.ahead_of[pair.slot] { Side::EgoAhead } else { Side::EgoBehind };
            if pair.k <= 3 && prob.side_row(i, lateral).violation(u_ref) > 0.0 && prob.side_row(i, longi).violation(u_ref) < -0.05 {
                longi
            } else {
                lateral
            }
        };
        rows.push((i, side));
    }
    rows
}
