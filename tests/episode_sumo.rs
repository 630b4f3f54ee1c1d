//! Closed-loop episodes on the real US-101 network with real SUMO, and the reactive traffic
//! the ego's actuation relies on.

mod common;

use mpcformer::episode::{offramp_scenario_file, EpisodeRunner, OffRampScenario};
use mpcformer::metrics::{FailureReason, Outcome};
use mpcformer::mpc::MpcSettings;
use mpcformer::planner::{MpcFormerPlanner, PasPlanner, Planner};

fn scenario() -> OffRampScenario {
    OffRampScenario::load(&offramp_scenario_file()).unwrap()
}

#[test]
fn pas_reaches_the_exit_in_some_traffic_and_the_same_seed_gives_the_same_numbers() {
    let sc = scenario();
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    let mut pas = PasPlanner::default();
    // MOBIL accepts all three gaps (main 3 -> 2 -> 1 -> 0) only in some traffic: find a seed
    // of the lightest cases (v/c 0.4, normal drivers first).
    let mut success = None;
    'search: for case in ["case4", "case1"] {
        for seed in 1..=12 {
            let r = runner.run(case, seed, &mut pas).unwrap();
            assert!(r.metrics.duration_s > 1.0);
            if r.metrics.outcome == Outcome::Success {
                success = Some((case, seed, r));
                break 'search;
            }
        }
    }
    let (case, seed, a) = success.expect("PAS never reached the exit in 12 episodes each of cases 4 and 1");
    assert!(a.metrics.lane_change_distances_m.len() >= 3, "{:?}", a.metrics.lane_change_distances_m);
    assert!(a.metrics.offramp_duration_s.unwrap() > 20.0);
    assert!(a.metrics.avg_speed_mps > 3.0 && a.metrics.avg_speed_mps < 35.0);
    assert_eq!(a.planner.fallbacks, 0);
    let b = runner.run(case, seed, &mut pas).unwrap();
    // Debug text compares NaN fields (no headway below the threshold) as equal.
    assert_eq!(format!("{:?}", a.metrics), format!("{:?}", b.metrics), "same seed, same numbers");
    runner.close();
}

#[test]
fn stepping_decision_by_decision_gives_the_episode_that_run_gives() {
    use mpcformer::episode::{Decision, EpisodeError};
    let sc = scenario();
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    assert!(
        matches!(runner.step(&Decision::control(mpcformer::dynamics::Control::zeros())), Err(EpisodeError::NotRunning)),
        "no step before a reset"
    );
    let mut pas = PasPlanner::default();
    let whole = runner.run("case2", 5, &mut pas).unwrap();
    runner.reset("case2", 5).unwrap();
    pas.reset();
    let mut decisions = 0;
    while let Some(scene) = runner.scene() {
        assert!(runner.final_scene().is_none(), "no final scene while the episode runs");
        let plan = pas.plan(scene);
        let before = runner.steps();
        let ended = runner.step(&Decision::from_plan(&plan, 0.0)).unwrap();
        // One decision per planning interval (0.2 s = 2 SUMO steps) unless the episode ended.
        assert!(ended.is_some() || runner.steps() == before + 2, "{before} -> {}", runner.steps());
        decisions += 1;
    }
    let outcome = runner.outcome().expect("ended");
    // The scene of the step the episode ended on: the ego at its last state (the Gymnasium
    // environment's final observation), the step's vehicles with it.
    let last = runner.final_scene().expect("a final scene once the episode has ended");
    assert_eq!(last.vehicles[0].as_ref().expect("the ego").state, runner.ego_state().unwrap());
    assert_eq!(runner.observations()[0].s, runner.ego_state().unwrap()[0]);
    assert!(runner.observations().len() > 1, "the last step's neighbours");
    let stepped = runner.finish().unwrap();
    assert_eq!(stepped.metrics.outcome, outcome);
    assert!(decisions > 10);
    assert_eq!(format!("{:?}", whole.metrics), format!("{:?}", stepped.metrics), "same seed, same episode, whole or stepped");
    assert!(matches!(runner.step(&Decision::control(mpcformer::dynamics::Control::zeros())), Err(EpisodeError::NotRunning)), "no step after the end");
    runner.close();
}

#[test]
fn an_mpcformer_physics_episode_runs_to_an_outcome() {
    let sc = scenario();
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    runner.record_trace = true;
    let mut mpc = MpcFormerPlanner::physics(MpcSettings { parallel: false, ..MpcSettings::default() }).unwrap();
    assert_eq!(mpc.name(), "mpcformer-physics");
    let r = runner.run("case4", 11, &mut mpc).unwrap();
    assert!(r.planner.ms_mean.is_finite() && r.planner.ms_mean > 0.0);
    assert!(!r.trace.is_empty());
    // The ego moved forward along the corridor under the planner's control.
    assert!(r.trace.last().unwrap().ego[0] > r.trace[0].ego[0] + 10.0);
    // Whatever the outcome, it is the one the episode's own record implies (one trace row and one
    // metrics step per 0.1 s SUMO step, the outcome step excluded).
    let ep = &sc.spec.episode;
    let step = sc.world.spec.step_length_s;
    assert_eq!(r.trace.len(), (r.metrics.duration_s / step).round() as usize);
    assert_eq!(r.collision_with.is_some(), r.metrics.outcome == Outcome::Collision, "{:?} / {:?}", r.metrics.outcome, r.collision_with);
    let last = r.trace.last().unwrap();
    let corridor = &sc.world.corridor;
    let ramp_start = corridor.lane_range(mpcformer::road::CorridorLane::OffRamp).unwrap().0;
    match r.metrics.outcome {
        Outcome::Failure(FailureReason::Timeout) => assert!((r.metrics.duration_s - ep.time_limit_s).abs() < step / 2.0),
        Outcome::Failure(FailureReason::MissedExit) => {
            assert!(r.metrics.duration_s < ep.time_limit_s);
            // The last recorded state is at most one step short of the missed-exit line.
            assert!(last.ego[0] + last.ego[1] * step + 1.0 > ramp_start + ep.missed_exit_margin_m, "s = {}", last.ego[0]);
        }
        Outcome::Success => {
            assert!(r.metrics.duration_s < ep.time_limit_s);
            assert_eq!(r.metrics.offramp_duration_s, Some(r.metrics.duration_s));
            // The last recorded state is one step before the one on the ramp.
            assert!(
                last.ego[0] + last.ego[1] * step + 1.0 > ramp_start,
                "on the ramp before its start? s = {} (ramp from {ramp_start})",
                last.ego[0]
            );
        }
        Outcome::Collision => assert!(r.metrics.duration_s < ep.time_limit_s),
    }
    runner.close();
}

#[test]
fn background_traffic_reacts_to_an_ego_that_cuts_in() {
    use mpcformer::bench::straight_road::StraightRoad;
    use mpcformer::traci::NewVehicle;
    // A follower at 15 m/s in lane 0; the ego, placed by moveToXY exactly as episodes do
    // (keepRoute 2, speed set, SUMO's checks off), cuts in 12 m ahead of it at 8 m/s.
    let road = StraightRoad { lanes: 2, length_m: 1000.0, speed_limit: 30.0, flow_veh_h: 0.0, flow_end_s: 0.0 };
    let (_d, built) = common::build(&road);
    let mut c = common::start(&built, 1, &[]);
    let add = |c: &mut mpcformer::traci::Client, id: &str, lane: &str, pos: &str, speed: &str| {
        let mut v = NewVehicle::on_route("r0");
        v.type_id = "car".into();
        v.depart_lane = lane.into();
        v.depart_pos = pos.into();
        v.depart_speed = speed.into();
        c.add_vehicle(id, &v).unwrap();
    };
    add(&mut c, "bg", "0", "100", "15");
    add(&mut c, "ego", "1", "112", "8");
    c.step().unwrap();
    c.set_vehicle_speed_mode("ego", 32).unwrap();
    c.set_vehicle_lane_change_mode("ego", 0).unwrap();
    c.set_vehicle_lane_change_mode("bg", 0).unwrap();
    let y_lane0 = -(2.0 - 0.5) * 3.2;
    let (bx, _) = c.vehicle_position("bg").unwrap();
    let mut ego_x = bx + 12.0 + 5.0;
    let v_before = c.vehicle_speed("bg").unwrap();
    let mut v_min = v_before;
    for _ in 0..30 {
        ego_x += 8.0 * 0.1;
        c.move_to_xy("ego", "", -1, ego_x, y_lane0, 90.0, 2, 100.0).unwrap();
        c.set_vehicle_speed("ego", 8.0).unwrap();
        c.step().unwrap();
        v_min = v_min.min(c.vehicle_speed("bg").unwrap());
    }
    assert_eq!(c.vehicle_lane_index("ego").unwrap(), 0, "SUMO maps the ego onto the lane it was moved to");
    assert_eq!(c.vehicle_leader("bg", 100.0).unwrap().map(|l| l.0), Some("ego".to_string()));
    assert!(v_min < v_before - 3.0, "the follower must brake for the ego: {v_before} -> {v_min}");
}

#[test]
fn warm_states_give_the_same_episode_from_the_cache_as_when_computed() {
    use mpcformer::episode::WarmStates;
    let sc = scenario();
    let dir = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    let mut pas = PasPlanner::default();
    // SUMO's state file does not carry lane changes in progress, so a run continued from a state
    // differs from one that ran on; a run without warm states makes the same round trip through
    // a state, so cold == computed == cached.
    let cold = runner.run("case3", 3, &mut pas).unwrap();
    runner.warm_states = Some(WarmStates::new(cache.path()));
    let computed = runner.run("case3", 3, &mut pas).unwrap();
    let states: Vec<_> = std::fs::read_dir(cache.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(states.iter().filter(|n| n.ends_with(".state.xml.gz")).count(), 1, "one state saved: {states:?}");
    let cached = runner.run("case3", 3, &mut pas).unwrap();
    assert_eq!(format!("{:?}", computed.metrics), format!("{:?}", cached.metrics), "the cache is not a source of truth");
    assert_eq!(format!("{:?}", cold.metrics), format!("{:?}", computed.metrics), "the same traffic with or without warm states");
    // Another seed is another state; back to cold runs in the same runner (a fresh SUMO: loads
    // keep an earlier --load-state otherwise).
    runner.run("case3", 4, &mut pas).unwrap();
    runner.warm_states = None;
    let cold_again = runner.run("case3", 3, &mut pas).unwrap();
    assert_eq!(format!("{:?}", cold.metrics), format!("{:?}", cold_again.metrics));
    runner.close();
}

/// A sweep's worker keeps one SUMO for all its episodes (`simulation.load` over the open
/// connection, network and state read again, no new process). On a mix of cases and seeds, run
/// back to back in one runner, every episode is the episode a freshly started SUMO gives: the
/// same measures and the same ego trace step by step. (Saving a missing warm state after a
/// simulation that loaded one needs a new process, see `EpisodeRunner::client`: the cache is
/// filled first, as a sweep's is after its first episode of each (case, seed).)
#[test]
fn one_sumo_for_many_episodes_gives_what_a_fresh_sumo_per_episode_gives() {
    use mpcformer::episode::WarmStates;
    let sc = scenario();
    let cache = tempfile::tempdir().unwrap();
    let episodes = [("case1", 5), ("case3", 7), ("case6", 2), ("case3", 7), ("case4", 9), ("case2", 1), ("case5", 11), ("case1", 5)];
    let fill_dir = tempfile::tempdir().unwrap();
    let mut fill = EpisodeRunner::new(&sc, fill_dir.path());
    fill.warm_states = Some(WarmStates::new(cache.path()));
    for (case, seed) in episodes {
        fill.run(case, seed, &mut PasPlanner::default()).unwrap();
    }
    fill.close();
    let dir = tempfile::tempdir().unwrap();
    let mut shared = EpisodeRunner::new(&sc, dir.path());
    shared.warm_states = Some(WarmStates::new(cache.path()));
    shared.record_trace = true;
    let mut pas = PasPlanner::default();
    let pid = |r: &EpisodeRunner| r.sumo_pid().expect("a SUMO runs");
    let mut pids = Vec::new();
    let mut back_to_back = Vec::new();
    for (case, seed) in episodes {
        let r = shared.run(case, seed, &mut pas).unwrap();
        pids.push(pid(&shared));
        back_to_back.push(r);
    }
    shared.close();
    assert!(pids.windows(2).all(|w| w[0] == w[1]), "one SUMO process for every episode: {pids:?}");
    for ((case, seed), a) in episodes.iter().zip(&back_to_back) {
        let dir = tempfile::tempdir().unwrap();
        let mut fresh = EpisodeRunner::new(&sc, dir.path());
        fresh.warm_states = Some(WarmStates::new(cache.path()));
        fresh.record_trace = true;
        let b = fresh.run(case, *seed, &mut PasPlanner::default()).unwrap();
        fresh.close();
        assert_eq!(format!("{:?}", a.metrics), format!("{:?}", b.metrics), "{case} seed {seed}: measures");
        assert_eq!(a.trace.len(), b.trace.len(), "{case} seed {seed}: trace length");
        // Everything but the planner's wall time per step.
        let steps = |r: &mpcformer::episode::EpisodeResult| -> Vec<String> {
            r.trace
                .iter()
                .map(|t| {
                    format!(
                        "{} {:?} {:?} {:?} {:?} {:?} {} {}",
                        t.time_s, t.ego, t.control, t.slots, t.social_norm, t.neighbour_states, t.planner_status, t.lane
                    )
                })
                .collect()
        };
        assert_eq!(steps(a), steps(&b), "{case} seed {seed}: ego trace");
        assert_eq!(a.teleports, b.teleports);
    }
    // The mix is not degenerate: the episodes differ from one another.
    assert_ne!(format!("{:?}", back_to_back[0].metrics), format!("{:?}", back_to_back[1].metrics));
}

/// A forced collision: the ego holds full throttle in its lane through dense traffic (case 3)
/// until it runs into someone; the row's forensics name the partner and say how it happened.
#[test]
fn a_forced_collision_is_recorded_with_its_forensics() {
    use mpcformer::episode::Decision;
    use mpcformer::metrics::CollisionKind;
    let sc = scenario();
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    runner.record_trace = true;
    runner.reset("case3", 7).unwrap();
    let throttle = Decision { plan_ms: 1.0, ..Decision::control(mpcformer::dynamics::Control::new(3.0, 0.0)) };
    while runner.scene().is_some() {
        runner.step(&throttle).unwrap();
    }
    assert_eq!(runner.outcome(), Some(Outcome::Collision));
    let r = runner.finish().unwrap();
    let c = r.collision.expect("a collision has its forensics");
    assert!(!c.partner_id.is_empty() && c.partner_id != "ego");
    assert_eq!(Some(c.partner_id.as_str()), r.collision_with.as_ref().map(|(id, _)| id.as_str()));
    assert_eq!(c.kind, CollisionKind::EgoRearEnds, "{c:?}");
    assert!(c.relative_speed_mps > 0.0 && c.ds_m > 0.0, "the ego was faster and behind: {c:?}");
    assert!((c.ego_speed_mps - c.partner_speed_mps - c.relative_speed_mps).abs() < 1e-9);
    // 2 s of decisions at 0.2 s, all of this external policy's (neither cut nor fallback).
    assert!((10..=11).contains(&c.planner_status_2s.len()) && c.planner_status_2s.iter().all(|s| s == "solved"), "{:?}", c.planner_status_2s);
    assert_eq!(r.planner.ms_p50, 1.0);
    // The trace carries the neighbours' states: the leader (FV) just before the contact.
    let last = r.trace.last().unwrap();
    let fv = last.neighbour_states[1].expect("a leader in the last traced step");
    assert!(fv[0] > last.ego[0] && fv[1] >= 0.0);
    runner.close();
}

#[test]
fn the_ego_takes_a_background_vehicles_place_in_a_queue() {
    // Queues that leave no gap at the ego's start that SUMO's insertion check accepts: normal
    // drivers at v/c 0.6 (this seed fails with the replacement switched off) and at v/c 0.8
    // (seeds that failed even with the replacement by SUMO's own insertion). The ego takes a
    // background vehicle's place (`EpisodeRunner::insert_ego`), and the place it takes is one
    // nobody is changing lanes into: PAS, which brakes for what is on its lane, drives the
    // first 3 s without a collision (with warm states, the case3 seeds collided 1.4 s after
    // the start when the ego was not watched for a lane change into its place).
    let sc = scenario();
    let dir = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, dir.path());
    // PAS as the sweep builds it (the scenario's desired speed).
    let mut pas = PasPlanner::default();
    pas.desired_speed_mps = sc.planner_context().desired_speed_setting_mps;
    for (case, seed) in [("case5", 935661882), ("case6", 781787966), ("case6", 1944989851), ("case3", 627041159), ("case3", 748223405)] {
        let r = runner.run(case, seed, &mut pas).unwrap_or_else(|e| panic!("{case} seed {seed}: {e}"));
        assert!(
            r.metrics.outcome != Outcome::Collision || r.metrics.duration_s > 3.0,
            "{case} seed {seed}: a collision {:.1} s after the start",
            r.metrics.duration_s
        );
    }
    runner.close();
}
