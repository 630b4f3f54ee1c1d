//! MPC settings: plain struct, documented defaults, validated once before planning starts.

use crate::dynamics::VehicleGeometry;

/// Weights of the cost of eq. 37, named after its terms.
///
/// The paper lists the values "10, 10, 10, 100, 10, 50" as theta_1..theta_6. Eqs. 34-35 put
/// theta_1..4 on the states (s, v, y, psi) and theta_5..6 on the controls (a, delta_f), but
/// eq. 37 labels theta_3 as the acceleration term and theta_4 as the lateral term. We follow
/// eq. 37's terms: s 10, v 10, a 10, y 100, psi 10, delta_f 50.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CostWeights {
    /// theta_1, longitudinal target (s - s_des)^2, per m^2. Default 10.
    pub s: f64,
    /// theta_2, driving efficiency (v - v_des)^2, per (m/s)^2. Default 10.
    pub v: f64,
    /// theta_3, ride comfort a^2, per (m/s^2)^2. Default 10.
    pub a: f64,
    /// theta_4, lane-changing request (y - y_des)^2, per m^2. Default 100.
    pub y: f64,
    /// theta_5, heading smoothness psi^2, per rad^2. Default 10.
    pub psi: f64,
    /// theta_6, steering smoothness delta_f^2, per rad^2. Default 50.
    pub delta: f64,
    /// Steering-rate smoothness ((delta_k - delta_{k-1}) / dt)^2, per (rad/s)^2, with
    /// delta_{-1} the steering applied over the last interval. NOT in the paper (set 0 for
    /// eq. 37 exactly). Default 100. Without it the forward-Euler model of eq. 13 (y moves with
    /// the heading at the start of the step; eq. 9 drops the v phi side-slip term) drives the
    /// real bicycle into a period-2 steering flicker (+-0.015 rad, heading +-0.7 deg) around the
    /// lane centre. A hard rate bound instead made plans that ride the heading bound infeasible
    /// one step later under the same model mismatch.
    pub delta_rate: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        Self { s: 10.0, v: 10.0, a: 10.0, y: 100.0, psi: 10.0, delta: 50.0, delta_rate: 100.0 }
    }
}

/// Settings of the socially-aware MPC (both solvers and the planner loop).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MpcSettings {
    /// Horizon N (steps of the model step [`MpcSettings::dt`], 0.2 s). Default 25 (5 s).
    pub horizon_steps: usize,
    /// Ego geometry for the bicycle model. Default: typical passenger car.
    pub geom: VehicleGeometry,
    /// Cost weights of eq. 37.
    pub weights: CostWeights,
    /// Desired speed v_des (m/s); `None` uses the scene's speed limit. Default `None`.
    pub v_des_mps: Option<f64>,
    /// Acceleration of the longitudinal target profile s_des,k (m/s^2): the target position moves
    /// from the current speed towards v_des at this rate. Default 1.0.
    pub target_accel_mps2: f64,
    /// Lower acceleration bound (m/s^2, negative: the hardest braking a plan may use). Default -6.
    pub a_min: f64,
    /// Upper acceleration bound (m/s^2). Default 3.
    pub a_max: f64,
    /// Absolute steering bound (rad). Default 0.5.
    pub delta_max: f64,
    /// Lateral acceleration bound that tightens the steering range with speed:
    /// |delta_k| <= min(delta_max, a_lat_max (l_f + l_r) / v_ref,k^2) (m/s^2). Default 3.
    pub a_lat_max: f64,
    /// Heading range |psi| <= psi_max (rad). Default 0.12.
    pub psi_max: f64,
    /// Lowest speed (m/s). Default 0. The upper bound is the scene's speed limit times
    /// `speed_limit_factor`.
    pub v_min: f64,
    /// Factor on the speed limit for the speed bound. Default 1.0.
    pub speed_limit_factor: f64,
    /// Longitudinal safety margin (m): s_ref = (L_ego + L_sv) / 2 + this. Default 2.0.
    pub s_margin_m: f64,
    /// Lateral safety margin (m): y_ref = (W_ego + W_sv) / 2 + this. Default 1.0, so y_ref =
    /// 2.9 m for two 1.9 m cars: an ego kept laterally clear of a neighbour on the adjacent lane
    /// centre (3.66 m away) stays within its own lane instead of hanging 0.6 m over the line.
    pub y_margin_m: f64,
    /// Model query + QP rounds per step (see [`crate::mpc::fast`]). Default 2.
    pub model_iterations: usize,
    /// Candidates carried into each refinement round (cheapest first). Default 2.
    pub refine_top: usize,
    /// Delays (s) of a candidate's lane-change entry after the earliest time its gap is open
    /// (the first value also serves the single "away from the route" escape). Default 0, 0.6
    /// (with 0 alone the worst gap to the exact solver on 100 scenes grew from 2.5 % to 33 %).
    pub change_start_s: Vec<f64>,
    /// When a changing ego must be laterally clear of its current lane's vehicles, as extra time
    /// (s) after the earliest clearance its fastest lateral motion allows; one candidate per
    /// value, plus one that stays longitudinally separated from them to the end of the horizon.
    /// Default -0.4, 0, 0.6 (negative: the ego may pre-position laterally before entering).
    pub change_window_s: Vec<f64>,
    /// Full probe rounds of the fast solver's timing search (see [`crate::mpc::fast`]). Default 3.
    pub timing_search_moves: usize,
    /// Rounds of the fast solver's half-plane search from its best plan after the polish (see
    /// [`crate::mpc::fast`]; 0: none). Default 5.
    pub side_search_moves: usize,
    /// Node budget of the branch and bound that polishes the fast solver's best candidate
    /// (see [`crate::mpc::fast`]) on separable problems (physics-only model, one half-QP per
    /// node). Default 400.
    pub polish_nodes: usize,
    /// Node budget of the short exact search the fast solver tries before enumerating
    /// candidates on separable problems (0: none; 1: only the root check). Default 200.
    pub exact_first_nodes: usize,
    /// The same two budgets (short search, polish) for coupled problems (the learned model),
    /// whose nodes are condensed QPs solved by the warm-started active-set method (about 0.3 ms
    /// each at N = 25). Default (1000, 400): with (200, 400) two of 1000 `bench mpc-gap --model`
    /// scenes that need 600-660 nodes got a 9.9 % worse plan or none (see [`crate::mpc::fast`]).
    /// With Clarabel nodes (about 3 ms each) the budgets were (200, 20).
    pub coupled_nodes: (usize, usize),
    /// Deceleration of the fallback manoeuvre (m/s^2, positive). Default 9, the physical limit
    /// (`physical_decel_mps2`): the last resort comes when not even the minimal-risk re-solve,
    /// which may brake that hard, found a plan, so the ego is already too close (with 6, the
    /// comfort bound -a_min, an ego of case 3 braked so for five steps and still ran at 4.6 m/s
    /// into a vehicle that had just changed into its lane).
    pub fallback_decel: f64,
    /// Keep the social model's blocks acting on the ego itself (its rows of C and B_surr in
    /// eq. 13: how a human driver in its place would react to the neighbours) in the MPC's
    /// prediction. Default false: the MPC's ego moves by its own controls alone, as the plant
    /// (the bicycle) does; the explanation still reports those blocks. With
    /// them, the shipped learned model predicts that the ego slows down by itself behind a
    /// braking leader, and the plan throttles at +3 m/s^2 into it (`tests/mpc_safety.rs`: the
    /// planned speed 1 s ahead was 14.4 m/s where the bicycle under the same controls gives 18.0).
    pub ego_social_rows: bool,
    /// The minimal-risk re-solve when the nominal problem has no feasible plan (see
    /// [`MpcSettings::minimal_risk`]; false: brake in lane at once, the earlier fallback).
    /// Default true.
    pub minimal_risk: bool,
    /// The physical braking limit (m/s^2, positive) the minimal-risk re-solve may use instead of
    /// the comfort bound `-a_min`. Default 9: about 0.9 g, a passenger car on dry asphalt, and
    /// the background drivers' `emergencyDecel` (scenarios/us101_world.toml).
    pub physical_decel_mps2: f64,
    /// Longitudinal and lateral safety margins (m) of the minimal-risk re-solve, in place of
    /// `s_margin_m` and `y_margin_m`: what is left of the reference boxes is the two bodies plus
    /// a little for the plant's drift from the linear prediction over one step. Default
    /// (0.5, 0.3).
    pub minimal_risk_margins_m: (f64, f64),
    /// Target the centre of the lane the ego is in (its lane change aborted) instead of the next
    /// lane towards the route. Set by [`MpcSettings::minimal_risk`]; default false.
    pub keep_lane: bool,
    /// Merge speed: v_des is capped at the speed of the lane the ego heads for plus this (m/s).
    /// While the ego still has to change lanes towards its route, that is the mean speed of the
    /// next lane's front and rear slots, so that it meets that lane's traffic at a speed it can
    /// enter at (a gap passed at 15 m/s closing speed changes every planning step); on the route
    /// lane, its leader's, so that it follows instead of passing a slower leader beside it.
    /// Vehicles within [`MERGE_LANE_RANGE_M`] of the ego count. `None`: off. Default 3.
    pub merge_speed_margin_mps: Option<f64>,
    /// Keep the ego's body inside the lane its centre is in (the lateral range is that lane's
    /// edges less half the ego's width, not the road's), so that no neighbour of the lane is
    /// passed beside it. Set by [`MpcSettings::minimal_risk`], whose reduced lateral margin
    /// would otherwise let a plan squeeze past a slower leader within 0.3 m; default false.
    pub stay_in_lane: bool,
    /// Node limit of the exact branch and bound. Default 20000.
    pub bnb_node_limit: usize,
    /// Solve the fast solver's candidate QPs in parallel with rayon. Default true.
    pub parallel: bool,
    /// Per-step deadline of the fast solver (ms, wall clock from the start of the step; 0: none).
    /// Default 50, a quarter of the 0.2 s planning interval: the search returns the best plan
    /// found by then (see [`crate::mpc::fast`]); the model query and the keep-lane candidate
    /// always run, so a step can overrun it by about one of each.
    pub deadline_ms: f64,
    /// A neighbour whose speed fell at this rate or more over the last model step (m/s^2,
    /// positive; 0: off) is predicted to keep that deceleration until it stops, whatever the
    /// social model predicts, so the collision constraints hold against a leader that brakes
    /// hard. Default 2: well beyond the noise of SUMO's and NGSIM's speeds, below an emergency
    /// stop (`tests/mpc_safety.rs`: a leader braking at 8 m/s^2 15 m ahead is hit without it).
    pub persist_braking_mps2: f64,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            horizon_steps: 25,
            geom: VehicleGeometry::default(),
            weights: CostWeights::default(),
            v_des_mps: None,
            target_accel_mps2: 1.0,
            a_min: -6.0,
            a_max: 3.0,
            delta_max: 0.5,
            a_lat_max: 3.0,
            psi_max: 0.12,
            v_min: 0.0,
            speed_limit_factor: 1.0,
            s_margin_m: 2.0,
            y_margin_m: 1.0,
            model_iterations: 2,
            refine_top: 2,
            change_start_s: vec![0.0, 0.6],
            change_window_s: vec![-0.4, 0.0, 0.6],
            timing_search_moves: 3,
            side_search_moves: 5,
            polish_nodes: 400,
            exact_first_nodes: 200,
            coupled_nodes: (1000, 400),
            fallback_decel: 9.0,
            ego_social_rows: false,
            minimal_risk: true,
            physical_decel_mps2: 9.0,
            minimal_risk_margins_m: (0.5, 0.3),
            keep_lane: false,
            merge_speed_margin_mps: Some(3.0),
            stay_in_lane: false,
            bnb_node_limit: 20_000,
            parallel: true,
            deadline_ms: 50.0,
            persist_braking_mps2: 2.0,
        }
    }
}

/// How far ahead or behind the ego (m, centre to centre) a vehicle counts for the merge speed ([`MpcSettings::merge_speed_margin_mps`]).
pub const MERGE_LANE_RANGE_M: f64 = 60.0;

/// A setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid MPC setting `{field}`: {why}")]
pub struct SettingsError {
    /// The field name.
    pub field: &'static str,
    /// What is wrong with it.
    pub why: &'static str,
}

impl MpcSettings {
    /// The model and planning step (s): the model step [`crate::scene::MODEL_STEP_S`] by
    /// construction (the histories', the social model's and the MPC's one step), not a setting.
    pub const fn dt(&self) -> f64 {
        crate::scene::MODEL_STEP_S
    }
    /// The fast solver's (short search, polish) node budgets for a problem whose halves are
    /// `banded` ([`crate::mpc::MpcProblem::banded_ok`]) or not.
    pub(crate) fn node_budgets(&self, banded: bool) -> (usize, usize) {
        if banded {
            (self.exact_first_nodes, self.polish_nodes)
        } else {
            self.coupled_nodes
        }
    }

    /// The settings of the minimal-risk re-solve (the fallback's first try when nothing is
    /// feasible): the lane change aborted (`keep_lane`), the body kept in its lane
    /// (`stay_in_lane`), braking allowed down to the physical
    /// limit, the safety margins reduced to `minimal_risk_margins_m`, one model round, and the
    /// deadline `deadline_ms` (the caller passes what is left of the step).
    pub(crate) fn minimal_risk(&self, deadline_ms: f64) -> Self {
        let (s_margin_m, y_margin_m) = self.minimal_risk_margins_m;
        Self {
            keep_lane: true,
            stay_in_lane: true,
            a_min: self.a_min.min(-self.physical_decel_mps2),
            s_margin_m: s_margin_m.min(self.s_margin_m),
            y_margin_m: y_margin_m.min(self.y_margin_m),
            model_iterations: 1,
            deadline_ms,
            minimal_risk: false,
            ..self.clone()
        }
    }

    /// Settings for a horizon of `seconds` (rounded to whole steps of `dt`).
    pub(crate) fn with_horizon_s(seconds: f64) -> Self {
        let d = Self::default();
        Self { horizon_steps: ((seconds / d.dt()).round() as usize).max(1), ..d }
    }

    /// Checks ranges; call once before planning.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let err = |field, why| Err(SettingsError { field, why });
        if self.horizon_steps == 0 || self.horizon_steps > 200 {
            return err("horizon_steps", "must be in 1..=200");
        }
        let w = &self.weights;
        if [w.s, w.v, w.a, w.y, w.psi, w.delta, w.delta_rate].iter().any(|x| !(*x >= 0.0 && x.is_finite())) {
            return err("weights", "must be finite and non-negative");
        }
        if !(w.a > 0.0 && w.delta > 0.0) {
            return err("weights", "control weights a and delta must be positive (strictly convex QP)");
        }
        if !(self.a_min < 0.0 && self.a_max > 0.0) {
            return err("a_min/a_max", "need a_min < 0 < a_max");
        }
        if !(self.delta_max > 0.0 && self.a_lat_max > 0.0 && self.psi_max > 0.0) {
            return err("delta_max/a_lat_max/psi_max", "must be positive");
        }
        if !(self.s_margin_m >= 0.0 && self.y_margin_m >= 0.0) {
            return err("s_margin_m/y_margin_m", "must be non-negative");
        }
        if self.model_iterations == 0 {
            return err("model_iterations", "must be at least 1");
        }
        if self.refine_top == 0 {
            return err("refine_top", "must be at least 1");
        }
        if self.change_start_s.iter().any(|t| !(*t >= 0.0 && t.is_finite())) {
            return err("change_start_s", "delays must be finite and non-negative (s)");
        }
        if self.change_window_s.iter().any(|t| !t.is_finite()) {
            return err("change_window_s", "extra times must be finite (s; negative values are allowed)");
        }
        if !(self.deadline_ms >= 0.0 && self.deadline_ms.is_finite()) {
            return err("deadline_ms", "must be finite and non-negative (ms; 0 = none)");
        }
        if !(self.persist_braking_mps2 >= 0.0 && self.persist_braking_mps2.is_finite()) {
            return err("persist_braking_mps2", "must be finite and non-negative (m/s^2; 0 = off)");
        }
        if !(self.physical_decel_mps2 > 0.0 && self.physical_decel_mps2.is_finite()) {
            return err("physical_decel_mps2", "must be positive and finite (m/s^2)");
        }
        let (ms, my) = self.minimal_risk_margins_m;
        if !(ms >= 0.0 && my >= 0.0 && ms.is_finite() && my.is_finite()) {
            return err("minimal_risk_margins_m", "must be finite and non-negative (m)");
        }
        if self.merge_speed_margin_mps.is_some_and(|m| !(m.is_finite() && m >= 0.0)) {
            return err("merge_speed_margin_mps", "must be finite and non-negative (m/s)");
        }
        if !(self.fallback_decel > 0.0) {
            return err("fallback_decel", "must be positive");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_messages_name_the_field() {
        assert_eq!(MpcSettings::default().validate(), Ok(()));
        // The default change_window_s holds a negative value: allowed, as documented.
        assert!(MpcSettings::default().change_window_s.iter().any(|t| *t < 0.0));
        let bad = MpcSettings { change_start_s: vec![-0.1], ..MpcSettings::default() };
        assert_eq!(bad.validate().unwrap_err().field, "change_start_s");
        let bad = MpcSettings { change_window_s: vec![f64::NAN], ..MpcSettings::default() };
        assert_eq!(bad.validate().unwrap_err().field, "change_window_s");
    }
}
