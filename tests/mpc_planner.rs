//! Behaviour of the socially-aware MPC and the MPCFormer planner on small scenes with known
//! answers (physics-only social model, the real Clarabel solver, the nonlinear bicycle as plant).

use mpcformer::dynamics::{bicycle, Control, SocialMatrices, N_VEH, PSI, S, V, Y};
use mpcformer::model::{ModelError, PhysicsModel, SocialModel, SocialPrediction};
use mpcformer::mpc::fast::cheapest;
use mpcformer::mpc::{linearise, solve_exact, ExactStatus, FastSolver, MpcSettings, QpWorkspace, Targets, MERGE_LANE_RANGE_M};
use mpcformer::planner::{FallbackReason, MpcFormerPlanner, PlanStatus, Planner};
use mpcformer::scene::synthetic::{car, corridor_scene, lane_centre, SceneSampler, LANE_W, SPEED_LIMIT};
use mpcformer::scene::{Scene, SceneVehicle};

/// Closed loop: plan, apply the first control to the nonlinear bicycle (eq. 5) for 0.2 s,
/// move neighbours at constant speed; returns the per-step (scene, outcome) pairs.
fn closed_loop(
    planner: &mut impl Planner,
    mut vehicles: [Option<SceneVehicle>; N_VEH],
    route_y: f64,
    aux: bool,
    steps: usize,
) -> Vec<(Scene, mpcformer::planner::PlanOutcome)> {
    let geom = bicycle::VehicleGeometry::default();
    let mut out = Vec::new();
    for _ in 0..steps {
        let scene = corridor_scene(vehicles, route_y, aux);
        let plan = planner.plan(&scene);
        for (i, v) in vehicles.iter_mut().enumerate() {
            let Some(v) = v else { continue };
            let prev = v.state;
            if i == 0 {
                v.state = bicycle::step(&geom, &v.state, &plan.control, 0.2);
            } else {
                v.state[S] += v.state[V] * 0.2;
            }
            v.state_prev = prev;
        }
        out.push((scene, plan));
    }
    out
}

fn only_ego(ego: SceneVehicle) -> [Option<SceneVehicle>; N_VEH] {
    [Some(ego), None, None, None, None, None, None]
}

#[test]
fn free_road_accelerates_to_v_des_within_bounds() {
    let settings = MpcSettings::default();
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let run = closed_loop(&mut p, only_ego(car(0.0, 12.0, lane_centre(2))), lane_centre(2), false, 80);
    let mut last_v = 0.0;
    for (scene, out) in &run {
        assert!(matches!(out.status, PlanStatus::Solved { .. }), "{:?}", out.status);
        let a = out.control[0];
        assert!(a >= settings.a_min - 1e-6 && a <= settings.a_max + 1e-6, "a = {a}");
        for x in &out.planned_ego {
            assert!(x[V] <= SPEED_LIMIT + 1e-3 && x[PSI].abs() <= settings.psi_max + 1e-6);
        }
        last_v = scene.ego().state[V];
    }
    assert!((last_v - SPEED_LIMIT).abs() < 0.3, "speed after 16 s: {last_v}");
    // It accelerated (not stayed slow) and never exceeded the limit in the real plant.
    assert!(run.iter().all(|(s, _)| s.ego().state[V] <= SPEED_LIMIT + 0.05));
}

#[test]
fn lane_change_without_traffic_reaches_y_des_smoothly() {
    let settings = MpcSettings::default();
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let y0 = lane_centre(2);
    let y_des = lane_centre(1);
    let run = closed_loop(&mut p, only_ego(car(0.0, 25.0, y0)), y_des, false, 50);
    let ys: Vec<f64> = run.iter().map(|(s, _)| s.ego().state[Y]).collect();
    // Monotone towards the target (no weaving), no overshoot beyond 5 cm, settled within 5 cm.
    for w in ys.windows(2) {
        assert!(w[1] <= w[0] + 0.02, "lateral reversal: {ys:?}");
    }
    assert!(ys.iter().all(|y| *y >= y_des - 0.05), "overshoot: {ys:?}");
    assert!((ys[ys.len() - 1] - y_des).abs() < 0.05, "final y {}", ys[ys.len() - 1]);
    // Reached the lane within 6 s; steering stays within the lateral-acceleration range and
    // changes smoothly between planning steps.
    let k_in = ys.iter().position(|y| (y - y_des).abs() < 0.3).expect("reaches the lane");
    assert!(k_in as f64 * 0.2 < 6.0, "lane change took {} s", k_in as f64 * 0.2);
    let wb = settings.geom.wheelbase();
    let mut prev_delta = 0.0;
    for (s, out) in &run {
        let v = s.ego().state[V];
        let bound = settings.delta_max.min(settings.a_lat_max * wb / (v * v));
        assert!(out.control[1].abs() <= bound + 1e-6);
        assert!((out.control[1] - prev_delta).abs() <= 2.0 * bound + 1e-9);
        prev_delta = out.control[1];
        assert!(s.ego().state[PSI].abs() <= settings.psi_max + 0.02);
    }
}

/// The target (right) lane holds a dense platoon moving at the ego's speed: whatever the plan,
/// no predicted state of any plan violates Algorithm 1's disjunctions, and the real closed loop
/// keeps the reference distances up to the model mismatch.
#[test]
fn blocked_target_lane_never_violates_collision_constraints() {
    // The deadline off: a cut that skips the refinement round leaves round 0's plan, judged on
    // the reference plan's prediction, which the re-linearisation below does not reproduce
    // (seen at 2 cm on a loaded machine).
    let settings = MpcSettings { deadline_ms: 0.0, ..MpcSettings::default() };
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let v = 22.0;
    let mut vehicles = only_ego(car(100.0, v, lane_centre(2)));
    vehicles[5] = Some(car(104.0, v, lane_centre(1))); // RFV, nearly alongside
    vehicles[6] = Some(car(95.0, v, lane_centre(1))); // RRV, nearly alongside
    vehicles[1] = Some(car(130.0, v, lane_centre(2))); // FV
    let run = closed_loop(&mut p, vehicles, lane_centre(1), false, 40);
    let model = PhysicsModel::default();
    let mut worst_actual: f64 = f64::NEG_INFINITY;
    for (scene, out) in &run {
        if out.is_fallback() {
            continue;
        }
        // Re-linearise around the chosen plan exactly as the planner's last round did and check
        // every disjunction on the plan.
        let pred = model.predict(scene, std::slice::from_ref(&out.planned_controls)).unwrap();
        let targets = Targets::for_scene(scene, &settings);
        let prob = linearise(scene, &settings, &pred[0], &out.planned_controls, &targets);
        let u: Vec<f64> = out.planned_controls.iter().flat_map(|c| [c[0], c[1]]).collect();
        assert!(prob.max_pair_violation(&u) <= 1e-3, "plan violates a disjunction by {}", prob.max_pair_violation(&u));
        // Actual separation in the plant.
        let e = scene.ego();
        for slot in 1..N_VEH {
            if let Some(sv) = &scene.vehicles[slot] {
                let s_ref = 0.5 * (e.length_m + sv.length_m) + settings.s_margin_m;
                let y_ref = 0.5 * (e.width_m + sv.width_m) + settings.y_margin_m;
                let viol = (s_ref - (sv.state[S] - e.state[S]).abs()).min(y_ref - (sv.state[Y] - e.state[Y]).abs());
                worst_actual = worst_actual.max(viol);
            }
        }
    }
    assert!(worst_actual <= 0.15, "closed loop came {worst_actual} m inside the reference box");
    assert!(run.iter().filter(|(_, o)| o.is_fallback()).count() <= 2);
}

/// Two cars on a one-lane road, N = 2, by hand. The FV ahead is slower than the ego and
/// reacts by the IDM free-road rule (no leader); the ego wants the speed limit (the merge
/// speed off: with it the ego would want the leader's speed + 3 m/s and the cap not bind). Eq. 13 (forward
/// Euler) gives s_2 = s_0 + 2 dt v_0 + dt^2 a_0, so s_FV,2 - s_2 >= s_ref caps a_0; a_1 only
/// moves v_2 and then minimises 1/2 [w_v (v_0 + dt a_0 + dt a_1 - v_des)^2 + w_a a_1^2].
#[test]
fn two_cars_one_lane_matches_hand_solution() {
    let settings = MpcSettings { horizon_steps: 2, merge_speed_margin_mps: None, ..MpcSettings::default() };
    let dt = settings.dt();
    let (v0, v_fv, gap0) = (25.0, 20.0, 8.85);
    let mut vehicles = only_ego(car(0.0, v0, lane_centre(0)));
    vehicles[1] = Some(car(gap0, v_fv, lane_centre(0)));
    let mut scene = corridor_scene(vehicles, lane_centre(0), false);
    scene.road.y_left_edge_m = LANE_W; // one lane: no lateral way around
    let model = PhysicsModel::default();
    let u_ref = vec![Control::zeros(); 2];
    let pred = model.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
    let targets = Targets::for_scene(&scene, &settings);
    let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
    let exact = solve_exact(&prob, 1000, None);
    assert_eq!(exact.status, ExactStatus::Optimal);
    let u = exact.best.unwrap().u;
    // Hand solution.
    // The FV's predicted reaction at step 0 (its leaderless IDM, anchored at the present: 0).
    let a_fv = pred[0].most_probable().mean(0, 1)[0];
    let s_fv2 = gap0 + dt * v_fv + dt * (v_fv + dt * a_fv);
    let s_ref = 4.8 + settings.s_margin_m;
    let a0 = (s_fv2 - s_ref - 2.0 * dt * v0) / (dt * dt);
    assert!(a0 > 0.0 && a0 < settings.a_max, "test set-up: the collision cap {a0} must bind inside the box");
    let (w_v, w_a) = (settings.weights.v, settings.weights.a);
    let a1 = -w_v * dt * (v0 + dt * a0 - SPEED_LIMIT) / (w_v * dt * dt + w_a);
    assert!((u[0] - a0).abs() < 1e-4, "a_0 = {} vs hand {a0}", u[0]);
    assert!((u[2] - a1.clamp(settings.a_min, settings.a_max)).abs() < 1e-4, "a_1 = {} vs hand {a1}", u[2]);
    assert!(u[1].abs() < 1e-6 && u[3].abs() < 1e-6, "no steering needed");
    // The fast solver finds the same.
    let mut fast = FastSolver::default();
    let res = fast.solve_fixed(&scene, &settings, &prob, &[0.0; 4]);
    let best = cheapest(&res).unwrap();
    assert!((best.solution.u[0] - a0).abs() < 1e-4);
}

/// Ego alone, N = 1, by hand: v_1 = v_0 + dt a_0 and psi_1 = psi_0 + dt v/L delta_0 are the only
/// states the controls move, so a_0 = -w_v dt (v_0 - v_des) / (w_v dt^2 + w_a) and
/// delta_0 = -w_psi c psi_0 / (w_psi c^2 + w_delta) with c = dt v / L.
#[test]
fn single_step_double_integrator_matches_hand_solution() {
    let settings = MpcSettings { horizon_steps: 1, ..MpcSettings::default() };
    let mut ego = car(0.0, 20.0, lane_centre(2));
    ego.state[PSI] = 0.05;
    let scene = corridor_scene(only_ego(ego), lane_centre(2), false);
    let model = PhysicsModel::default();
    let u_ref = vec![Control::zeros(); 1];
    let pred = model.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
    let targets = Targets::for_scene(&scene, &settings);
    let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
    let sol = QpWorkspace::default().solve(&prob, &[]);
    assert!(sol.is_solved());
    let w = settings.weights;
    let dt = settings.dt();
    let a = -w.v * dt * (20.0 - SPEED_LIMIT) / (w.v * dt * dt + w.a);
    let c = dt * 20.0 / settings.geom.wheelbase();
    let d = -w.psi * c * 0.05 / (w.psi * c * c + w.delta);
    assert!((sol.u[0] - a.min(settings.a_max)).abs() < 1e-5, "{} vs {a}", sol.u[0]);
    let bound = settings.a_lat_max * settings.geom.wheelbase() / 400.0;
    assert!((sol.u[1] - d.clamp(-bound, bound)).abs() < 1e-6, "{} vs {d}", sol.u[1]);
}

#[test]
fn exact_and_fast_agree_on_small_scenes() {
    // polish_nodes 0: the enumerated candidates alone (feasible upper bounds, no optimality
    // claim); the default: budgeted branch and bound + candidates + polish (within 1 %).
    for polish in [0, MpcSettings::default().polish_nodes] {
        let first = if polish == 0 { 0 } else { MpcSettings::default().exact_first_nodes };
        let settings = MpcSettings { horizon_steps: 8, parallel: false, polish_nodes: polish, exact_first_nodes: first, ..MpcSettings::default() };
        let model = PhysicsModel::default();
        let mut sampler = SceneSampler::new(11);
        let mut fast = FastSolver::default();
        let (mut compared, mut equal) = (0, 0);
        for _ in 0..25 {
            let scene = sampler.sample();
            let u_ref = vec![Control::zeros(); 8];
            let pred = model.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
            let targets = Targets::for_scene(&scene, &settings);
            let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
            let res = fast.solve_fixed(&scene, &settings, &prob, &[0.0; 16]);
            let f = cheapest(&res).map(|c| c.solution.clone());
            let e = solve_exact(&prob, 5000, None);
            assert_ne!(e.status, ExactStatus::NodeLimit);
            match (&f, &e.best) {
                (Some(f), Some(e)) => {
                    compared += 1;
                    assert!(f.cost >= e.cost - 1e-6 * e.cost.abs(), "exact {} worse than fast {}", e.cost, f.cost);
                    if polish > 0 {
                        assert!(f.cost <= e.cost * 1.01 + 1e-6, "fast {} more than 1 % above exact {}", f.cost, e.cost);
                    }
                    equal += usize::from(f.cost <= e.cost * (1.0 + 1e-5) + 1e-6);
                    // Both solutions satisfy every disjunction and every convex row.
                    assert!(prob.max_pair_violation(&f.u) <= 1e-3 && prob.max_pair_violation(&e.u) <= 1e-3);
                    assert!(prob.max_row_violation(&f.u) <= 1e-3, "fast plan violates a range");
                }
                (None, Some(_)) => panic!("fast (polish {polish}) infeasible where exact is feasible"),
                (_, None) => assert_eq!(e.status, ExactStatus::Infeasible),
            }
        }
        assert!(compared >= 20, "only {compared} feasible scenes");
        let need = if polish > 0 { compared } else { compared * 8 / 10 };
        assert!(equal >= need, "polish {polish}: fast optimal in only {equal} of {compared}");
    }
}

/// "Build the QP once per episode, update its numbers per step": a planner driven twice through
/// the same closed loop builds no Clarabel solver in the second pass (physics-only model, whose
/// halves have a fixed sparsity pattern), and almost every solve in the first pass is an update.
#[test]
fn qp_structures_are_built_once_and_updated() {
    // The deadline off: cuts under load change which QPs a pass solves.
    let mut planner = MpcFormerPlanner::new(PhysicsModel::default(), MpcSettings { deadline_ms: 0.0, ..MpcSettings::default() }).unwrap();
    let vehicles = |_: ()| {
        let mut v: [Option<SceneVehicle>; N_VEH] = [None; N_VEH];
        v[0] = Some(car(100.0, 20.0, lane_centre(2)));
        v[1] = Some(car(125.0, 17.0, lane_centre(2)));
        v[5] = Some(car(108.0, 19.0, lane_centre(1)));
        v[6] = Some(car(88.0, 21.0, lane_centre(1)));
        v
    };
    closed_loop(&mut planner, vehicles(()), lane_centre(1), false, 30);
    let c = planner.qp_counts();
    let (builds1, updates1) = (c.builds, c.updates);
    assert!(updates1 > 10 * builds1, "first pass: {builds1} builds, {updates1} updates");
    planner.reset();
    closed_loop(&mut planner, vehicles(()), lane_centre(1), false, 30);
    let c = planner.qp_counts();
    let (builds2, updates2) = (c.builds, c.updates);
    assert_eq!(builds2, builds1, "the second pass built new solvers");
    assert!(updates2 > updates1);
}

/// A model that writes huge social blocks and reactions into the rows and columns of absent
/// vehicles: the mask must remove them, so plans are identical to the physics model's.
struct GarbageForAbsent(PhysicsModel);

impl SocialModel for GarbageForAbsent {
    fn planner_name(&self) -> &'static str {
        "garbage-for-absent"
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "garbage_for_absent": self.0.config() })
    }
    fn predict(&self, scene: &Scene, plans: &[Vec<Control>]) -> Result<Vec<SocialPrediction>, ModelError> {
        let mut out = self.0.predict(scene, plans)?;
        let mask = scene.mask();
        for p in &mut out {
            let n = p.matrices.horizon();
            let mut m = SocialMatrices::zeros(n);
            for k in 0..n {
                for i in 0..N_VEH {
                    for j in 0..N_VEH {
                        if !mask[i] || !mask[j] {
                            m.set_c_block(k, i, j, &(nalgebra::Matrix4::identity() * 50.0));
                            m.set_b_surr_block(k, i, j, &(nalgebra::Matrix4x2::repeat(9.0)));
                        }
                    }
                    if !mask[i] {
                        m.set_b_ego_block(k, i, &nalgebra::Matrix4x2::repeat(7.0));
                    }
                }
                for j in 1..N_VEH {
                    if !mask[j] {
                        let o = (k * 6 + j - 1) * 2;
                        p.modes[0].mu[o] = 1e3;
                        p.modes[0].mu[o + 1] = -1.0;
                    }
                }
            }
            p.matrices = m;
        }
        Ok(out)
    }
}

#[test]
fn masked_neighbours_change_nothing() {
    // The deadline off: it could cut one of the compared searches on a loaded machine.
    let settings = MpcSettings { horizon_steps: 15, parallel: false, deadline_ms: 0.0, ..MpcSettings::default() };
    let mut vehicles = only_ego(car(50.0, 20.0, lane_centre(2)));
    vehicles[1] = Some(car(75.0, 18.0, lane_centre(2)));
    vehicles[5] = Some(car(45.0, 21.0, lane_centre(1)));
    let scene = corridor_scene(vehicles, lane_centre(1), false);
    let mut garbage_arrays = scene.clone();
    for slot in [2, 3, 4, 6] {
        garbage_arrays.history[slot] = [[123.0; 6]; 20];
        garbage_arrays.maps[slot] = [[[-7.0; 5]; 10]; 3];
    }
    let mut a = MpcFormerPlanner::new(PhysicsModel::default(), settings.clone()).unwrap();
    let mut b = MpcFormerPlanner::new(GarbageForAbsent(PhysicsModel::default()), settings.clone()).unwrap();
    let mut c = MpcFormerPlanner::new(PhysicsModel::default(), settings).unwrap();
    let (oa, ob, oc) = (a.plan(&scene), b.plan(&scene), c.plan(&garbage_arrays));
    assert!(!oa.is_fallback());
    assert_eq!(oa.planned_controls, ob.planned_controls);
    assert_eq!(oa.planned_controls, oc.planned_controls);
    assert_eq!(oa.social_norms, ob.social_norms);
    assert!(oa.social_norms.per_neighbour[2].is_none() && oa.social_norms.per_neighbour[1].is_some());
}

#[test]
fn infeasible_case_yields_the_fallback_not_a_panic() {
    let settings = MpcSettings::default();
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    // One-lane road, a leader 3 m ahead (centre to centre; overlapping bodies) and a follower
    // 3 m behind: no half-plane can hold at step 1.
    let mut vehicles = only_ego(car(50.0, 20.0, lane_centre(0)));
    vehicles[1] = Some(car(53.0, 20.0, lane_centre(0)));
    vehicles[2] = Some(car(47.0, 20.0, lane_centre(0)));
    let mut scene = corridor_scene(vehicles, lane_centre(0), false);
    scene.road.y_left_edge_m = LANE_W;
    let out = p.plan(&scene);
    assert_eq!(out.status, PlanStatus::Fallback(FallbackReason::NoFeasibleCandidate));
    assert!((out.control[0] + settings.fallback_decel).abs() < 1e-12, "brakes: {:?}", out.control);
    assert!(out.control[1].abs() < 1e-9, "centred and straight: no steering");
    assert_eq!(p.fallbacks, 1);
    // A scene with a NaN state is a bad scene, also answered by the fallback.
    let mut bad = scene.clone();
    bad.vehicles[1].as_mut().unwrap().state[S] = f64::NAN;
    let out = p.plan(&bad);
    assert!(matches!(out.status, PlanStatus::Fallback(FallbackReason::BadScene(_))), "{:?}", out.status);
    assert_eq!(p.fallbacks, 2);
    // The exact solver proves the infeasibility.
    let model = PhysicsModel::default();
    let u_ref = vec![Control::zeros(); settings.horizon_steps];
    let pred = model.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
    let prob = linearise(&scene, &settings, &pred[0], &u_ref, &Targets::for_scene(&scene, &settings));
    assert_eq!(solve_exact(&prob, 1000, None).status, ExactStatus::Infeasible);
}

#[test]
fn a_cut_in_inside_the_margins_gets_the_minimal_risk_plan_instead_of_braking_in_lane() {
    // One-lane road, a leader 6.0 m ahead (centre to centre: 1.2 m between bumpers, inside the
    // nominal reference distance of 4.8 + 2 m by 0.8 m, deeper than the start envelope
    // absorbs) and 1 m/s slower: the nominal problem is infeasible; with the margins reduced
    // and braking to the physical limit a plan exists, and it brakes without steering.
    let settings = MpcSettings { deadline_ms: 0.0, parallel: false, ..MpcSettings::default() };
    let mut vehicles = only_ego(car(50.0, 15.0, lane_centre(0)));
    vehicles[1] = Some(car(56.0, 14.0, lane_centre(0)));
    let mut scene = corridor_scene(vehicles, lane_centre(0), false);
    scene.road.y_left_edge_m = LANE_W;
    let model = PhysicsModel::default();
    let u_ref = vec![Control::zeros(); settings.horizon_steps];
    let pred = model.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
    let prob = linearise(&scene, &settings, &pred[0], &u_ref, &Targets::for_scene(&scene, &settings));
    assert_eq!(solve_exact(&prob, 1000, None).status, ExactStatus::Infeasible, "the nominal problem must be infeasible");
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let out = p.plan(&scene);
    assert!(matches!(out.status, PlanStatus::MinimalRisk { .. }), "{:?}", out.status);
    assert!(out.is_fallback() && out.is_minimal_risk());
    assert_eq!((p.fallbacks, p.minimal_risk_plans), (1, 1));
    let a = out.control[0];
    assert!(a < -0.5 && a >= -settings.physical_decel_mps2 - 1e-9, "brakes within the physical limit: {a}");
    assert!(out.control[1].abs() < 1e-6, "keeps the lane: {:?}", out.control);
    // Without it, the last resort: brake in lane at fallback_decel.
    let mut q = MpcFormerPlanner::physics(MpcSettings { minimal_risk: false, ..settings.clone() }).unwrap();
    let out = q.plan(&scene);
    assert_eq!(out.status, PlanStatus::Fallback(FallbackReason::NoFeasibleCandidate));
    assert!((out.control[0] + settings.fallback_decel).abs() < 1e-12);
}

#[test]
fn the_minimal_risk_plan_keeps_the_ego_in_its_lane_behind_a_slower_leader() {
    // Five lanes; the ego in lane 2 at 20 m/s, its leader 11 m ahead (centre to centre) at
    // 12 m/s: braking at the comfort bound (6 m/s^2) cannot keep the nominal 6.8 m, and the
    // lanes beside are closed by vehicles alongside, so the nominal problem is infeasible. Lane
    // 3's vehicle is 5.5 m ahead, so the ego's centre may go 2.2 m left of the leader's (the
    // minimal-risk lateral reference) without meeting it: a plan could pass the leader beside it
    // with 0.3 m between the bodies, half over the lane line. The minimal-risk plan must brake in
    // its lane instead: every planned position of the ego's body inside lane 2.
    let settings = MpcSettings { deadline_ms: 0.0, parallel: false, ..MpcSettings::default() };
    let mut vehicles = only_ego(car(50.0, 20.0, lane_centre(2)));
    vehicles[1] = Some(car(61.0, 12.0, lane_centre(2))); // FV
    vehicles[3] = Some(car(55.5, 20.0, lane_centre(3))); // LFV
    vehicles[5] = Some(car(50.5, 20.0, lane_centre(1))); // RFV
    let scene = corridor_scene(vehicles, lane_centre(2), false);
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let out = p.plan(&scene);
    assert!(matches!(out.status, PlanStatus::MinimalRisk { .. }), "{:?}", out.status);
    let half_free = 0.5 * (LANE_W - 1.9);
    for (k, x) in out.planned_ego.iter().enumerate() {
        let off = (x[Y] - lane_centre(2)).abs();
        assert!(off <= half_free + 1e-3, "step {}: the body {:.3} m off the lane centre, more than {half_free:.3}", k + 1, off);
    }
    assert!(out.control[0] < -1.0, "brakes: {:?}", out.control);
}

#[test]
fn the_desired_speed_is_capped_at_the_speed_of_the_lane_the_ego_heads_for() {
    let settings = MpcSettings::default();
    let margin = settings.merge_speed_margin_mps.expect("on by default");
    let v_des =
        |vehicles: [Option<SceneVehicle>; N_VEH], route_y: f64| Targets::for_scene(&corridor_scene(vehicles, route_y, false), &settings).v_des;
    let ego = car(100.0, 25.0, lane_centre(2));
    // A change to the right is to come: the right lane's front and rear slots, averaged.
    let mut v = only_ego(ego);
    v[5] = Some(car(120.0, 10.0, lane_centre(1)));
    v[6] = Some(car(90.0, 14.0, lane_centre(1)));
    assert!((v_des(v, lane_centre(0)) - (12.0 + margin)).abs() < 1e-9);
    // Beyond the range a vehicle does not count; with none left, the limit.
    v[5] = Some(car(100.0 + MERGE_LANE_RANGE_M + 1.0, 10.0, lane_centre(1)));
    assert!((v_des(v, lane_centre(0)) - (14.0 + margin)).abs() < 1e-9);
    v[6] = None;
    assert_eq!(v_des(v, lane_centre(0)), SPEED_LIMIT);
    // On the route lane: its leader; the lanes beside do not count.
    let mut v = only_ego(ego);
    v[1] = Some(car(140.0, 8.0, lane_centre(2)));
    v[5] = Some(car(110.0, 2.0, lane_centre(1)));
    assert!((v_des(v, lane_centre(2)) - (8.0 + margin)).abs() < 1e-9);
    // A fast lane never raises it above the limit; off, the limit whatever the traffic.
    v[1] = Some(car(140.0, 28.0, lane_centre(2)));
    assert_eq!(v_des(v, lane_centre(2)), SPEED_LIMIT);
    v[1] = Some(car(140.0, 8.0, lane_centre(2)));
    let off = MpcSettings { merge_speed_margin_mps: None, ..settings.clone() };
    assert_eq!(Targets::for_scene(&corridor_scene(v, lane_centre(2), false), &off).v_des, SPEED_LIMIT);
}

#[test]
fn same_scene_same_plan() {
    let mut s1 = SceneSampler::new(4);
    let scene = s1.sample();
    // The deadline off: same scene, same plan holds whatever the machine's load.
    let settings = MpcSettings { deadline_ms: 0.0, ..MpcSettings::default() };
    let mut a = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let mut b = MpcFormerPlanner::physics(MpcSettings { parallel: false, ..settings }).unwrap();
    assert_eq!(a.plan(&scene).planned_controls, b.plan(&scene).planned_controls);
}

/// A model with real social coupling: the rear vehicle copies half of the ego's acceleration and
/// brakes when the ego steers (B_{RV,ego}, which mixes steering into a longitudinal state), and
/// the model says the ego's speed responds to the leader's speed changes (C_{ego,FV}; the MPC
/// leaves the ego's own rows out by default, `MpcSettings::ego_social_rows`, but the explanation
/// reports them). The problem is then not separable, the joint QP path runs, the plan respects
/// Algorithm 1 under the coupled prediction, and the explanation reports the coupling per
/// neighbour.
struct CoupledModel(PhysicsModel);

impl SocialModel for CoupledModel {
    fn planner_name(&self) -> &'static str {
        "coupled-test"
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "coupled_test": self.0.config() })
    }
    fn predict(&self, scene: &Scene, plans: &[Vec<Control>]) -> Result<Vec<SocialPrediction>, ModelError> {
        let mut out = self.0.predict(scene, plans)?;
        for p in &mut out {
            for k in 0..p.matrices.horizon() {
                let mut b = nalgebra::Matrix4x2::zeros();
                b[(1, 0)] = 0.5;
                b[(1, 1)] = -20.0;
                p.matrices.set_b_ego_block(k, 2, &b);
                let mut c = nalgebra::Matrix4::zeros();
                c[(1, 1)] = 0.3;
                p.matrices.set_c_block(k, 0, 1, &c);
            }
        }
        Ok(out)
    }
}

#[test]
fn coupled_social_model_plans_safely_and_explains() {
    let settings = MpcSettings { horizon_steps: 15, ..MpcSettings::default() };
    let mut vehicles = only_ego(car(50.0, 22.0, lane_centre(1)));
    vehicles[1] = Some(car(72.0, 20.0, lane_centre(1)));
    vehicles[2] = Some(car(35.0, 22.0, lane_centre(1)));
    vehicles[5] = Some(car(60.0, 22.0, lane_centre(0)));
    let scene = corridor_scene(vehicles, lane_centre(0), false);
    let model = CoupledModel(PhysicsModel::default());
    let u_ref = vec![Control::zeros(); 15];
    let pred = model.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
    let prob = linearise(&scene, &settings, &pred[0], &u_ref, &Targets::for_scene(&scene, &settings));
    assert!(!prob.separable, "coupling through B_ego and C must make the QP non-separable");
    let mut planner = MpcFormerPlanner::new(CoupledModel(PhysicsModel::default()), settings.clone()).unwrap();
    let out = planner.plan(&scene);
    assert!(!out.is_fallback(), "{:?}", out.status);
    let pred = model.predict(&scene, std::slice::from_ref(&out.planned_controls)).unwrap();
    let prob = linearise(&scene, &settings, &pred[0], &out.planned_controls, &Targets::for_scene(&scene, &settings));
    let u: Vec<f64> = out.planned_controls.iter().flat_map(|c| [c[0], c[1]]).collect();
    assert!(prob.max_pair_violation(&u) <= 1e-3);
    let rv = out.social_norms.per_neighbour[2].unwrap();
    let fv = out.social_norms.per_neighbour[1].unwrap();
    assert!((rv.b_ego_on_neighbour - (0.25f64 + 400.0).sqrt()).abs() < 1e-9 && (fv.c_on_ego - 0.3).abs() < 1e-12);
    assert_eq!(out.social_norms.per_neighbour[5].unwrap().c_on_ego, 0.0);
    // The coupled prediction differs from the physics-only one: RV's predicted speed follows
    // the ego's planned acceleration and steering.
    let pp = PhysicsModel::default().predict(&scene, std::slice::from_ref(&out.planned_controls)).unwrap();
    let prob_phys = linearise(&scene, &settings, &pp[0], &out.planned_controls, &Targets::for_scene(&scene, &settings));
    let v_rv = |p: &mpcformer::mpc::MpcProblem| p.pred.entry(15, 4 * 2 + V, &u);
    let shift: f64 = out.planned_controls.iter().map(|c| 0.5 * c[0] - 20.0 * c[1]).sum::<f64>() * settings.dt();
    assert!((v_rv(&prob) - v_rv(&prob_phys) - shift).abs() < 1e-9, "{} vs {}", v_rv(&prob) - v_rv(&prob_phys), shift);
}

/// Regression (issue 14, item 1): a refinement round with a single surviving candidate on a
/// separable (physics-only) problem must solve the re-linearised problem, not return the
/// round-0 halves memoised under the same half-planes. Over sampled dense scenes, wherever
/// re-linearising moves the optimum (the neighbours' IDM reactions depend on the ego's plan),
/// the refined plan is the re-linearised problem's optimum for the kept manoeuvre.
#[test]
fn refinement_with_one_survivor_solves_the_relinearised_problem() {
    use mpcformer::mpc::fast::manoeuvre_rows;
    use mpcformer::mpc::plan_fast;
    let settings = MpcSettings {
        horizon_steps: 10,
        exact_first_nodes: 0,
        polish_nodes: 0,
        // A half-plane-search plan is not the QP of its manoeuvre's rows alone (it moves single
        // pairs' sides): off, like the searches above, so that the check below is about the refinement.
        side_search_moves: 0,
        refine_top: 1,
        model_iterations: 2,
        parallel: false,
        deadline_ms: 0.0,
        ..MpcSettings::default()
    };
    let model = PhysicsModel::default();
    let u_ref = vec![Control::zeros(); settings.horizon_steps];
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let mut sampler = SceneSampler::new(5);
    let mut moved_scenes = 0;
    for _ in 0..40 {
        let scene = sampler.sample();
        let one_round = MpcSettings { model_iterations: 1, ..settings.clone() };
        let Some(round0) = plan_fast(&mut FastSolver::default(), &model, &scene, &one_round, &u_ref, None).unwrap().chosen else { continue };
        let out = plan_fast(&mut FastSolver::default(), &model, &scene, &settings, &u_ref, None).unwrap();
        assert_eq!(out.stats.rounds, 2);
        let (Some(chosen), Some(prob)) = (out.chosen, out.problem) else { continue };
        // The refined candidate keeps its manoeuvre, judged on the round-0 plan: solve that QP afresh.
        let rows = manoeuvre_rows(&scene, &prob, &chosen.manoeuvre, &round0.solution.u);
        let fresh = QpWorkspace::default().solve(&prob, &rows);
        // Moved by more than the two QP methods' disagreement (about 1e-4 here), so that the
        // round-0 plan returned unchanged fails the check below.
        if !fresh.is_solved() || dist(&fresh.u, &round0.solution.u) < 5e-3 {
            continue;
        }
        moved_scenes += 1;
        let off = dist(&fresh.u, &chosen.solution.u);
        assert!(
            off < 1e-3,
            "refined plan is {off} away from the re-linearised optimum (the round-0 plan returned?); chosen {:?} {:?}, round 0 {:?} {:?}",
            chosen.origin,
            chosen.manoeuvre,
            round0.origin,
            round0.manoeuvre
        );
    }
    eprintln!("{moved_scenes} scenes where re-linearising moved the optimum");
    assert!(moved_scenes >= 2, "test set-up: only {moved_scenes} scenes where re-linearising moves the optimum");
}

/// A scene built to need a long search: the ego boxed in on all sides in dense traffic, its
/// route two lanes to the right; no candidate is feasible, and proving it takes the enumeration,
/// the timing search and the polish hundreds of QPs (about a second on one core without a
/// deadline). With the deadline the step returns within the planning interval, says the
/// deadline cut it, and applies the fallback.
#[test]
fn the_deadline_cuts_a_long_search_within_the_planning_interval() {
    let v = [
        Some(car(0.0, 15.0, lane_centre(2))),
        Some(car(15.0, 10.0, lane_centre(2))),
        Some(car(-10.0, 17.0, lane_centre(2))),
        Some(car(5.0, 14.0, lane_centre(3))),
        Some(car(-8.0, 16.0, lane_centre(3))),
        Some(car(6.0, 12.0, lane_centre(1))),
        Some(car(-9.0, 16.0, lane_centre(1))),
    ];
    let scene = corridor_scene(v, lane_centre(0), false);
    let plan_with = |deadline_ms: f64| {
        let st = MpcSettings { parallel: false, deadline_ms, ..MpcSettings::default() };
        let mut p = MpcFormerPlanner::physics(st).unwrap();
        let t = std::time::Instant::now();
        let out = p.plan(&scene);
        (out, t.elapsed().as_secs_f64() * 1e3)
    };
    let (full, _) = plan_with(0.0);
    let full_search = full.stats.search.unwrap();
    assert!(!full.stats.deadline_cut && full_search.enumerated, "{:?}", full.stats);
    let (cut, ms) = plan_with(20.0);
    let cut_search = cut.stats.search.unwrap();
    assert!(cut.stats.deadline_cut, "{:?}", cut.stats);
    assert!(cut_search.nodes < full_search.nodes, "the cut search did less: {:?} vs {:?}", cut.stats, full.stats);
    assert!(ms < 200.0, "the step took {ms:.1} ms, over the 200 ms planning interval");
    assert_eq!(cut.is_fallback(), full.is_fallback(), "{:?} vs {:?}", cut.status, full.status);
}
