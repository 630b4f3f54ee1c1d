//! The `mpcformer` planner over the learned ONNX model (real ONNX Runtime): it plans with the
//! shipped models/mpcformer.onnx on scenes recorded from real SUMO traffic, and a model that outputs NaN (models/test/nan.onnx) makes it
//! apply the documented fallback with the model's error as the reason, instead of failing.

use std::path::Path;

use mpcformer::bench::onnx::bench_scene;
use mpcformer::dataset::sumo::{record_run, RecordRequest};
use mpcformer::dataset::{windows, write_dataset, Dataset, WindowSettings};
use mpcformer::model::onnx::{OnnxSettings, OnnxSocialModel};
use mpcformer::mpc::MpcSettings;
use mpcformer::planner::{FallbackReason, MpcFormerPlanner, PlanStatus, Planner};
use mpcformer::scene::builder::road_facts;
use mpcformer::traffic::{us101_world_file, World};

fn model(file: &str) -> OnnxSocialModel {
    OnnxSocialModel::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(file), OnnxSettings::default()).unwrap()
}

fn settings(m: &OnnxSocialModel) -> MpcSettings {
    // The dynamics must use the model's axle distances (the contract's 1.4 / 1.4 m).
    // The deadline off: what is checked here is what the planner decides, whatever the load.
    // Persisted braking off: it makes 1 of the 12 recorded scenes infeasible (a neighbour seen
    // braking hard is predicted to stop; the planner then falls back), and this test is about
    // the learned model letting the MPC plan, not about that rule (tests/mpc_safety.rs).
    MpcSettings { geom: m.info().geometry, parallel: false, deadline_ms: 0.0, persist_braking_mps2: 0.0, ..MpcSettings::default() }
}

/// Scenes from a short real SUMO recording of the world (case 2), through the dataset path.
fn recorded_scenes() -> Vec<mpcformer::scene::Scene> {
    let world = World::load(&us101_world_file()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let req = RecordRequest { case: world.case("case2").unwrap().clone(), seed: 3, duration_s: 15.0, warmup_s: 90.0, s_window_m: (-250.0, 900.0) };
    let rec = record_run(&world, &req, &dir.path().join("run"), false).unwrap();
    let ids = rec.vehicle_ids();
    let settings = WindowSettings { sample_every_s: 5.0, ..WindowSettings::default() };
    let samples = windows(&world.corridor, &rec, &settings, &|id| ids.iter().position(|x| x == id).unwrap() as i64);
    write_dataset(&dir.path().join("ds"), &samples, 25, "sumo-fcd", &serde_json::Map::new()).unwrap();
    let d = Dataset::read(&dir.path().join("ds")).unwrap();
    (0..d.num_samples.min(12))
        .map(|i| {
            let x = &d.x_now[i * 28..];
            d.scene(i, road_facts(&world.corridor, x[0] as f64, x[2] as f64, 1.83))
        })
        .collect()
}

#[test]
fn planner_plans_with_the_shipped_model() {
    let m = model("models/mpcformer.onnx");
    assert_eq!(m.info().trained_on.as_deref(), Some("ngsim+sumo-fcd"), "the shipped model is trained on NGSIM and SUMO (models/MODEL_CARD.md)");
    let s = settings(&m);
    let mut p = MpcFormerPlanner::new(m, s).unwrap();
    let scenes = recorded_scenes();
    assert!(scenes.len() >= 8, "{} scenes", scenes.len());
    let (mut solved, mut minimal_risk) = (0, 0);
    for sc in &scenes {
        p.reset();
        let out = p.plan(sc);
        assert!(out.control.iter().all(|x| x.is_finite()));
        minimal_risk += usize::from(out.is_minimal_risk());
        if matches!(out.status, PlanStatus::Solved { .. } | PlanStatus::MinimalRisk { .. }) {
            solved += 1;
            assert_eq!(out.planned_controls.len(), p.settings().horizon_steps);
            assert!(out.social_norms.per_neighbour.iter().flatten().count() > 0 || sc.mask()[1..].iter().all(|m| !m));
        }
    }
    assert_eq!(solved, scenes.len(), "the learned model must let the MPC plan on recorded traffic");
    // With the ego moving by its own controls (MpcSettings::ego_social_rows off) two of the 12
    // scenes have no plan within the comfort limits and margins, and the minimal-risk re-solve
    // plans them: the ego at 7.1 m/s 13 m behind a 2 m/s slower leader, a faster car alongside
    // in the lane it must change into (every model so far); and the ego at 5.2 m/s 16 m behind
    // a 3.2 m/s leader with a 3.2 m/s car 2.4 m ahead in the lane it must change into (since
    // the acceleration-prior model of 2026-12-21, which predicts that leader 1.6 m closer at 5 s
    // than the model before it). In the closed loop (Table 9) fallbacks, these plans among them,
    // are 0.16 % of the learned planner's steps.
    // More than two means the model makes recorded traffic unplannable at comfort limits.
    assert!(minimal_risk <= 2, "{minimal_risk} of {} scenes needed the minimal-risk plan", scenes.len());
    // Coupled QPs go to the active-set method; Clarabel only where it fails.
    let c = p.qp_counts();
    assert!(c.active_set > 10 * c.builds.max(1), "{c:?}");
    assert_eq!(p.name(), "mpcformer");
}

#[test]
fn nan_model_output_triggers_the_fallback() {
    let m = model("models/test/nan.onnx");
    let s = settings(&m);
    let mut p = MpcFormerPlanner::new(m, s).unwrap();
    let out = p.plan(&bench_scene(1));
    match &out.status {
        PlanStatus::Fallback(FallbackReason::ModelFailed(msg)) => assert!(msg.contains("`C` is not finite"), "{msg}"),
        other => panic!("expected the model-failure fallback, got {other:?}"),
    }
    assert!(out.control[0] < 0.0, "the fallback brakes: {:?}", out.control);
    assert_eq!(p.fallbacks, 1);
}

/// `bench plan --recorded`: scenes recorded from real SUMO traffic are valid scenes with
/// neighbours, the auxiliary lane as route, and the physics-only planner solves them.
#[test]
fn recorded_bench_scenes_are_valid_and_plannable() {
    let scenes = mpcformer::bench::recorded::recorded_scenes("case2", 4, 10.0, 8).unwrap();
    assert!(!scenes.is_empty() && scenes.len() <= 8, "{} scenes", scenes.len());
    let mut planner = MpcFormerPlanner::new(mpcformer::model::PhysicsModel::default(), MpcSettings::default()).unwrap();
    let mut solved = 0;
    for s in &scenes {
        s.validate().unwrap();
        assert!(s.mask().iter().skip(1).any(|m| *m), "recorded traffic has neighbours");
        assert!((s.road.route_lane_y_m + 1.83).abs() < 1e-9);
        planner.reset();
        solved += usize::from(!planner.plan(s).is_fallback());
    }
    assert!(solved * 2 >= scenes.len(), "solved {solved} of {}", scenes.len());
    assert!(matches!(mpcformer::bench::recorded::recorded_scenes("case99", 4, 10.0, 8), Err(mpcformer::bench::recorded::RecordedError::Case(_))));
}

/// On coupled problems (the learned model's social blocks make every collision row depend on
/// all controls), branch and bound whose condensed nodes are solved by the warm-started
/// active-set method finds the optimum that branch and bound over Clarabel-only nodes finds.
#[test]
fn coupled_branch_and_bound_agrees_between_active_set_and_clarabel() {
    use mpcformer::dynamics::Control;
    use mpcformer::model::SocialModel;
    use mpcformer::mpc::qp::QpMethod;
    use mpcformer::mpc::{linearise, BranchAndBound, ExactStatus, Targets};
    use mpcformer::scene::synthetic::SceneSampler;
    let m = model("models/mpcformer.onnx");
    let settings = MpcSettings { horizon_steps: 15, ..settings(&m) };
    let mut sampler = SceneSampler::new(5);
    let (mut compared, mut equal, mut branched) = (0, 0, 0);
    for _ in 0..40 {
        let scene = sampler.sample();
        let u_ref = vec![Control::zeros(); settings.horizon_steps];
        let targets = Targets::for_scene(&scene, &settings);
        let pred = m.predict(&scene, std::slice::from_ref(&u_ref)).unwrap();
        let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
        assert!(!prob.banded_ok(), "the learned blocks couple the problem");
        let mut active = BranchAndBound::with_method(QpMethod::ActiveSet);
        let a = active.solve(&prob, 150, None);
        let c = BranchAndBound::with_method(QpMethod::Clarabel).solve(&prob, 150, None);
        if a.status != ExactStatus::Optimal || c.status != ExactStatus::Optimal {
            continue;
        }
        let (ca, cc) = (a.best.unwrap().cost, c.best.unwrap().cost);
        // Clarabel nodes that fail are pruned, so its search may end above the optimum; never below.
        assert!(ca <= cc + 1e-5 * cc.abs().max(1.0), "active set {ca} above Clarabel {cc}");
        compared += 1;
        equal += usize::from((ca - cc).abs() <= 1e-5 * cc.abs().max(1.0));
        branched += usize::from(a.nodes > 1);
    }
    assert!(compared >= 25 && branched >= 5, "compared {compared}, branched {branched}");
    assert!(equal * 10 >= compared * 9, "equal optima in {equal} of {compared}");
}
