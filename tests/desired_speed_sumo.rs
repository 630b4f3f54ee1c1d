//! Issue 28, item 1: the ego's desired speed comes from the road (the speed limit) unless the
//! scenario names a number, for every planner, on the real US-101 world with real SUMO.

use mpcformer::episode::{offramp_scenario_file, EpisodeRunner, OffRampScenario};
use mpcformer::planner::{registry, PlannerContext, PlannerOptions};

/// The speed samples (m/s, every 0.5 s) from `from_s` on of one episode of `planner` under
/// `ctx`, and the episode's outcome.
fn speeds(runner: &mut EpisodeRunner, planner: &str, ctx: &PlannerContext, case: &str, seed: u64, from_s: f64) -> Vec<f64> {
    let mut p = registry::build(planner, ctx, &PlannerOptions::default()).unwrap();
    let period = runner.metric_settings.speed_sample_period_s;
    let r = runner.run(case, seed, p.as_mut()).unwrap();
    let skip = (from_s / period).round() as usize;
    eprintln!(
        "{planner} {case} seed {seed} setting {:?}: {} after {:.1} s, mean speed {:.2} m/s, samples from {from_s} s: {:?}",
        ctx.desired_speed_setting_mps,
        r.metrics.outcome.name(),
        r.metrics.duration_s,
        r.metrics.avg_speed_mps,
        r.metrics.speed_samples_mps.iter().skip(skip).map(|v| (v * 10.0).round() / 10.0).collect::<Vec<_>>()
    );
    r.metrics.speed_samples_mps.iter().skip(skip).copied().collect()
}

/// In free traffic (case 4: v/c 0.4, normal drivers) the shipped scenario's ego, driving to the
/// speed limit (29.06 m/s), goes faster than 15 m/s, where the constant 15 m/s of the earlier
/// scenario held it; with that constant as an override, PAS (IDM's v0), the MPC (v_des) and
/// NS (its governor) slow to it from their start speed and stay at or below it from then on.
#[test]
fn the_ego_drives_to_the_speed_limit_by_default_and_obeys_an_override() {
    let sc = OffRampScenario::load(&offramp_scenario_file()).unwrap();
    let default = sc.planner_context();
    assert_eq!(default.desired_speed_setting_mps, None, "the shipped scenario drives at the limit");
    let fifteen = PlannerContext { desired_speed_setting_mps: Some(15.0), ..default };
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    // From 8 s on: the ego starts at the traffic's speed (up to the limit) and needs a few
    // seconds to slow to 15 m/s.
    let from_s = 8.0;
    for planner in ["ns", "pas", "mpcformer"] {
        // The first seed whose episodes both last well past `from_s` (the shipped NS policy,
        // trained on an earlier world, collides early in some).
        let case = "case4";
        let (free, held) = [3, 1, 2, 4, 5, 6, 7, 8]
            .into_iter()
            .map(|seed| (speeds(&mut runner, planner, &default, case, seed, from_s), speeds(&mut runner, planner, &fifteen, case, seed, from_s)))
            .find(|(f, h)| f.len() >= 8 && h.len() >= 8)
            .unwrap_or_else(|| panic!("{planner}: no {case} seed of 8 gives two episodes of at least {} s", from_s + 4.0));
        let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(max(&free) > 17.0, "{planner}: at the limit the ego should go beyond 15 m/s in free traffic: {free:?}");
        // Once it has slowed to the override (it starts at the traffic's speed), it stays there.
        let reached = held.iter().position(|v| *v <= 15.0 + 0.5);
        let reached = reached.unwrap_or_else(|| panic!("{planner}: never slowed to the 15 m/s override: {held:?}"));
        assert!(max(&held[reached..]) <= 15.0 + 0.5, "{planner}: the 15 m/s override is not obeyed: {held:?}");
        // (Means depend on the queues met; the MPC's deadline makes its trajectory depend on
        // the machine's load, so the comparison is of what each setting allows.)
        assert!(max(&free) > max(&held[reached..]) + 1.5, "{planner}: the limit gives a faster ego than 15 m/s: {free:?} against {held:?}");
    }
    runner.close();
}
