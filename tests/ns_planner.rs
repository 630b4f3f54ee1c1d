//! The `ns` planner: the shipped policy file (models/ns_ppo.onnx) loaded and checked against the
//! policy contract by real ONNX Runtime, wrong files refused with the mismatches named, and
//! closed-loop episodes on the real US-101 network with real SUMO.

use std::path::PathBuf;

use mpcformer::episode::{offramp_scenario_file, EpisodeRunner, OffRampScenario};
use mpcformer::model::onnx::OnnxError;
use mpcformer::model::policy::{OnnxPolicy, ACTION_LEN, OBS_LEN};
use mpcformer::planner::ns::{NsPlanner, NS};
use mpcformer::planner::registry::build;
use mpcformer::planner::Planner;
use mpcformer::planner::{PlannerError, PlannerOptions};

fn project(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

#[test]
fn the_shipped_policy_loads_and_answers_a_batch() {
    let p = OnnxPolicy::load(&project("models/ns_ppo.onnx")).unwrap();
    assert!(p.metadata().get("trained_on").is_some(), "the shipped policy says what it was trained on");
    let obs: Vec<f32> = (0..3 * OBS_LEN).map(|i| (i % 7) as f32 - 3.0).collect();
    let a = p.act(&obs).unwrap();
    assert_eq!(a.len(), 3);
    assert!(a.iter().flatten().all(|x| x.is_finite()));
    assert_eq!(a[0].len(), ACTION_LEN);
    // A batch of one gives the batch's rows.
    assert_eq!(p.act(&obs[OBS_LEN..2 * OBS_LEN]).unwrap()[0], a[1]);
    assert!(matches!(p.act(&obs[..OBS_LEN - 1]), Err(OnnxError::Input(_))));
}

#[test]
fn wrong_files_are_refused_with_what_is_wrong() {
    // The encoder-decoder is an ONNX model but not a policy.
    let e = OnnxPolicy::load(&project("models/test/tiny.onnx")).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, OnnxError::PolicyContract { .. }), "{text}");
    assert!(text.contains("input `obs`: missing") && text.contains("output `action`: missing"), "{text}");
    assert!(text.contains("metadata `mpcformer`.schema: expected \"mpcformer-ns-policy\""), "{text}");
    let e = OnnxPolicy::load(&project("models/none.onnx")).unwrap_err();
    assert!(e.to_string().contains("no such file"), "{e}");
    // Through the registry: the planner names its file and the contract.
    let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
    let ctx = sc.planner_context();
    let opts = PlannerOptions { ns_policy_file: project("models/test/tiny.onnx"), ..Default::default() };
    let e = build(NS, &ctx, &opts).err().expect("refused");
    assert!(matches!(e, PlannerError::Policy { .. }));
    let chain = format!("{e}: {}", std::error::Error::source(&e).unwrap());
    assert!(chain.contains("tiny.onnx") && chain.contains("section 8"), "{chain}");
}

#[test]
fn ns_episodes_run_to_an_outcome_on_the_policy_and_repeat_for_a_seed() {
    let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    let policy = OnnxPolicy::load(&project("models/ns_ppo.onnx")).unwrap();
    let mut ns = NsPlanner::new(policy, &sc.planner_context());
    ns.seen = Some(Vec::new());
    assert_eq!(ns.name(), NS);
    let a = runner.run("case4", 5, &mut ns).unwrap();
    let seen = ns.seen.replace(Vec::new()).unwrap();
    assert!(a.planner.plans > 5 && a.planner.plans as usize == seen.len(), "{} plans, {} observations", a.planner.plans, seen.len());
    assert_eq!(a.planner.fallbacks, 0, "the policy answered every decision");
    // The first observation: the ego in main lane 3, three lanes from the route lane, before the ramp.
    assert!(seen[0][2] < -3.0 * 3.0 && seen[0][3] > 100.0, "{:?}", &seen[0][..5]);
    let b = runner.run("case4", 5, &mut ns).unwrap();
    assert_eq!(format!("{:?}", a.metrics), format!("{:?}", b.metrics), "same seed, same numbers");
    assert_eq!(seen, ns.seen.take().unwrap());
    runner.close();
}
