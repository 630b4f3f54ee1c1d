//! The typed TraCI client against a real SUMO process.

mod common;

use std::time::{Duration, Instant};

use common::{build, empty_road, start};
use mpcformer::bench::straight_road::StraightRoad;
use mpcformer::traci::constants::{domain, var};
use mpcformer::traci::{Batch, ContextFilter, LaunchOptions, NeighborMode, NewVehicle, StepResults, TraciError, TypeParam, Value, VehicleVar};

#[test]
fn version_time_and_stepping() {
    let (_d, built) = build(&empty_road(2, 300.0));
    let mut c = start(&built, 1, &[]);
    if std::path::Path::new("/proc/net/tcp").exists() {
        assert_eq!(c.peer_is_own_process(), Some(true), "the launch verifies the real SUMO as its peer through /proc");
    }
    let v = c.version().unwrap();
    assert_eq!(v.api, 22);
    assert!(v.sumo.contains("1.28.0"), "{}", v.sumo);
    assert_eq!(c.step_length().unwrap(), 0.1);
    for _ in 0..10 {
        c.step().unwrap();
    }
    assert!((c.time().unwrap() - 1.0).abs() < 1e-9);
    let mut out = StepResults::new();
    c.step_into(2.5, &mut out).unwrap();
    assert!((c.time().unwrap() - 2.5).abs() < 1e-9);
    assert_eq!(c.close().unwrap(), Some(0));
}

#[test]
fn variable_subscriptions_match_individual_gets() {
    let road = StraightRoad { flow_veh_h: 3000.0, flow_end_s: 60.0, ..StraightRoad::default() };
    let (_d, built) = build(&road);
    let mut c = start(&built, 7, &[]);
    c.subscribe(domain::SIMULATION, "", &[var::DEPARTED_VEHICLES_IDS]).unwrap();
    let mut out = StepResults::new();
    let mut checked = 0;
    for step in 0..300 {
        c.step_into(0.0, &mut out).unwrap();
        if step % 50 == 49 {
            for rec in out.vehicles().to_vec() {
                assert_eq!(c.vehicle_position(&rec.id).unwrap(), (rec.x, rec.y));
                assert_eq!(c.vehicle_speed(&rec.id).unwrap(), rec.speed);
                assert_eq!(c.vehicle_lane_index(&rec.id).unwrap(), rec.lane_index);
                assert_eq!(c.vehicle_lane_id(&rec.id).unwrap(), rec.lane_id);
                assert_eq!(c.vehicle_lane_position(&rec.id).unwrap(), rec.lane_position);
                assert_eq!(c.vehicle_length(&rec.id).unwrap(), rec.length);
                assert_eq!(c.vehicle_angle(&rec.id).unwrap(), rec.angle);
                assert_eq!(c.vehicle_acceleration(&rec.id).unwrap(), rec.acceleration);
                assert_eq!(c.vehicle_lateral_lane_position(&rec.id).unwrap(), rec.lateral_lane_position);
                checked += 1;
            }
        }
        let departed = match out.generic(domain::subscription_response(domain::SIMULATION), "") {
            Some(g) => match g.value(var::DEPARTED_VEHICLES_IDS) {
                Some(Value::StringList(ids)) => ids.clone(),
                other => panic!("departed ids missing: {other:?}"),
            },
            None => panic!("simulation subscription missing"),
        };
        for id in departed {
            c.subscribe_vehicle(&id, &VehicleVar::SCENE).unwrap();
        }
    }
    assert!(checked > 50, "only {checked} records checked");
    assert_eq!(out.vehicles().len() as i32, c.vehicle_count().unwrap() - count_unsubscribed(&mut c, &out));
}

#[test]
fn batched_getters_match_individual_gets_and_name_a_failing_object() {
    let road = StraightRoad { flow_veh_h: 3000.0, flow_end_s: 60.0, ..StraightRoad::default() };
    let (_d, built) = build(&road);
    let mut c = start(&built, 7, &[]);
    for _ in 0..200 {
        c.step().unwrap();
    }
    let lanes = c.lane_ids().unwrap();
    let per_lane = c.lanes_vehicle_ids(&lanes).unwrap();
    assert_eq!(per_lane.len(), lanes.len());
    for (lane, ids) in lanes.iter().zip(&per_lane) {
        assert_eq!(&c.lane_vehicle_ids(lane).unwrap(), ids, "lane {lane}");
    }
    let ids: Vec<String> = per_lane.into_iter().flatten().collect();
    assert!(ids.len() > 10, "only {} vehicles to check", ids.len());
    let positions = c.vehicle_lane_positions(&ids).unwrap();
    let speeds = c.vehicle_speeds(&ids).unwrap();
    let offsets = c.vehicle_lateral_lane_positions(&ids).unwrap();
    let outlines = c.vehicle_outlines(&ids).unwrap();
    for (i, id) in ids.iter().enumerate() {
        assert_eq!(c.vehicle_lane_position(id).unwrap(), positions[i], "{id}");
        assert_eq!(c.vehicle_speed(id).unwrap(), speeds[i], "{id}");
        assert_eq!(c.vehicle_lateral_lane_position(id).unwrap(), offsets[i], "{id}");
        assert_eq!(outlines[i].id, *id);
        assert_eq!(c.vehicle_position(id).unwrap(), (outlines[i].x, outlines[i].y), "{id}");
        assert_eq!(c.vehicle_angle(id).unwrap(), outlines[i].angle, "{id}");
        assert_eq!(c.vehicle_length(id).unwrap(), outlines[i].length, "{id}");
        assert_eq!(c.vehicle_width(id).unwrap(), outlines[i].width, "{id}");
    }
    assert!(c.vehicle_speeds(&[] as &[&str]).unwrap().is_empty());
    // One unknown vehicle among known ones: an error naming it, and the connection stays usable.
    let err = c.vehicle_speeds(&[ids[0].as_str(), "no_such_vehicle", ids[1].as_str()]).unwrap_err();
    assert!(format!("{err}").contains("no_such_vehicle"), "{err}");
    assert_eq!(c.vehicle_speed(&ids[0]).unwrap(), c.vehicle_speeds(&ids[..1]).unwrap()[0]);
    c.step().unwrap();
}

/// Vehicles that departed in the last step are in the network but not yet subscribed.
fn count_unsubscribed(c: &mut mpcformer::traci::Client, out: &StepResults) -> i32 {
    let ids = c.vehicle_ids().unwrap();
    ids.iter().filter(|id| out.vehicle(id).is_none()).count() as i32
}

/// Adds a vehicle at `pos` on lane `lane` of e0 and pins its speed.
fn place(c: &mut mpcformer::traci::Client, id: &str, lane: u32, pos: f64, speed: f64) {
    let mut v = NewVehicle::on_route("r0");
    v.type_id = "car".into();
    v.depart_lane = lane.to_string();
    v.depart_pos = format!("{pos}");
    v.depart_speed = format!("{speed}");
    c.add_vehicle(id, &v).unwrap();
}

#[test]
fn context_subscription_with_lane_and_distance_filters() {
    let (_d, built) = build(&empty_road(5, 1000.0));
    let mut c = start(&built, 1, &[]);
    place(&mut c, "ego", 2, 400.0, 10.0);
    // Around the ego: ahead / behind on its lane and the two adjacent ones, plus far and
    // two-lanes-away vehicles the filters must drop.
    place(&mut c, "same_ahead", 2, 440.0, 10.0);
    place(&mut c, "same_behind", 2, 370.0, 10.0);
    place(&mut c, "left_ahead", 3, 430.0, 10.0);
    place(&mut c, "right_behind", 1, 380.0, 10.0);
    place(&mut c, "far_ahead", 2, 600.0, 10.0);
    place(&mut c, "two_left", 4, 405.0, 10.0);
    for id in ["ego", "same_ahead", "same_behind", "left_ahead", "right_behind", "far_ahead", "two_left"] {
        c.set_vehicle_speed(id, 10.0).unwrap();
        c.set_vehicle_lane_change_mode(id, 0).unwrap();
    }
    c.step().unwrap();
    c.subscribe_vehicle_context(
        "ego",
        300.0,
        &[VehicleVar::Position, VehicleVar::LaneIndex, VehicleVar::Speed],
        &[ContextFilter::Lanes(vec![-1, 0, 1]), ContextFilter::Downstream(100.0), ContextFilter::Upstream(50.0)],
    )
    .unwrap();
    let out = c.step().unwrap();
    assert_eq!(out.contexts().len(), 1);
    let ctx = &out.contexts()[0];
    assert_eq!(ctx.ego, "ego");
    let mut ids: Vec<&str> = ctx.vehicles().iter().map(|v| v.id.as_str()).collect();
    ids.sort();
    assert_eq!(ids, vec!["ego", "left_ahead", "right_behind", "same_ahead", "same_behind"]);
    let left = ctx.vehicles().iter().find(|v| v.id == "left_ahead").unwrap();
    assert_eq!(left.lane_index, 3);
    assert!((left.speed - 10.0).abs() < 1e-9);

    // Typed getters of the neighbourhood agree with the context.
    let (leader, gap) = c.vehicle_leader("ego", 100.0).unwrap().unwrap();
    assert_eq!(leader, "same_ahead");
    assert!(gap > 30.0 && gap < 40.0, "gap {gap}");
    let (follower, _) = c.vehicle_follower("ego", 100.0).unwrap().unwrap();
    assert_eq!(follower, "same_behind");
    let left_leaders = c.vehicle_neighbors("ego", NeighborMode { right: false, leaders: true, blocking_only: false }).unwrap();
    assert_eq!(left_leaders.iter().map(|p| p.0.as_str()).collect::<Vec<_>>(), vec!["left_ahead"]);
    let right_followers = c.vehicle_neighbors("ego", NeighborMode { right: true, leaders: false, blocking_only: false }).unwrap();
    assert_eq!(right_followers.iter().map(|p| p.0.as_str()).collect::<Vec<_>>(), vec!["right_behind"]);
    assert!(c.vehicle_leader("far_ahead", 100.0).unwrap().is_none());
}

#[test]
fn add_move_to_xy_and_remove() {
    let (_d, built) = build(&empty_road(3, 1000.0));
    let mut c = start(&built, 1, &[]);
    place(&mut c, "v", 0, 10.0, 0.0);
    c.step().unwrap();
    assert_eq!(c.vehicle_ids().unwrap(), vec!["v".to_string()]);
    c.set_vehicle_speed_mode("v", 32).unwrap();
    // Lane 1's centre: lanes are 3.2 m wide, y of lane k centre = -(lanes - k - 0.5) * 3.2.
    let y_lane1 = -(3.0 - 1.0 - 0.5) * 3.2;
    c.move_to_xy("v", "e0", 1, 500.0, y_lane1, 90.0, 2, 100.0).unwrap();
    c.step().unwrap();
    let (x, y) = c.vehicle_position("v").unwrap();
    assert!((x - 500.0).abs() < 1e-6 && (y - y_lane1).abs() < 1e-6, "({x}, {y})");
    assert_eq!(c.vehicle_lane_index("v").unwrap(), 1);
    assert_eq!(c.vehicle_road_id("v").unwrap(), "e0");
    c.move_to("v", "e0_2", 700.0).unwrap();
    c.step().unwrap();
    assert_eq!(c.vehicle_lane_id("v").unwrap(), "e0_2");
    c.remove_vehicle("v").unwrap();
    c.step().unwrap();
    assert!(c.vehicle_ids().unwrap().is_empty());
}

#[test]
fn setters_take_effect() {
    let (_d, built) = build(&empty_road(3, 2000.0));
    let mut c = start(&built, 1, &[]);
    place(&mut c, "v", 0, 10.0, 10.0);
    c.step().unwrap();
    c.slow_down("v", 5.0, 1.0).unwrap();
    for _ in 0..10 {
        c.step().unwrap();
    }
    let v = c.vehicle_speed("v").unwrap();
    assert!((v - 5.0).abs() < 0.6, "slowDown reached {v}");
    c.change_lane("v", 2, 10.0).unwrap();
    for _ in 0..40 {
        c.step().unwrap();
    }
    assert_eq!(c.vehicle_lane_index("v").unwrap(), 2, "changeLane");
    c.set_vehicle_type_param("car", TypeParam::Tau, 1.4).unwrap();
    assert_eq!(c.vehicle_type_param("car", TypeParam::Tau).unwrap(), 1.4);
    c.set_vehicle_type_param("car", TypeParam::MinGap, 1.5).unwrap();
    assert_eq!(c.vehicle_type_param("car", TypeParam::MinGap).unwrap(), 1.5);
    assert_eq!(c.vehicle_type_param("car", TypeParam::Accel).unwrap(), 2.6);
    assert_eq!(c.vehicle_type_class("car").unwrap(), "passenger");
    c.set_vehicle_type_parameter("car", "myKey", "42").unwrap();
    assert_eq!(c.vehicle_type_parameter("car", "myKey").unwrap(), "42");
    c.set_vehicle_parameter("v", "laneChangeModel.lcAssertive", "2").unwrap();
    place(&mut c, "w", 1, 10.0, 0.0);
    c.step().unwrap();
    c.set_vehicle_type("w", "DEFAULT_VEHTYPE").unwrap();
    assert_eq!(c.vehicle_type("w").unwrap(), "DEFAULT_VEHTYPE");
    assert_eq!(c.vehicle_width("w").unwrap(), 1.8);
    // Lanes and edges.
    assert_eq!(c.edge_lane_number("e0").unwrap(), 3);
    assert_eq!(c.lane_length("e0_1").unwrap(), 2000.0);
    assert_eq!(c.lane_max_speed("e0_1").unwrap(), 30.0);
    assert_eq!(c.lane_edge_id("e0_1").unwrap(), "e0");
    assert_eq!(c.lane_width("e0_1").unwrap(), 3.2);
    assert_eq!(c.edge_vehicle_number("e0").unwrap(), 2);
    assert!(c.lane_ids().unwrap().contains(&"e0_2".to_string()));
    assert!(c.edge_ids().unwrap().contains(&"e0".to_string()));
    assert!(c.edge_mean_speed("e0").unwrap() > 0.0);
}

#[test]
fn detectors_count_passing_vehicles() {
    let road = StraightRoad { lanes: 2, length_m: 400.0, flow_veh_h: 3600.0, flow_end_s: 60.0, speed_limit: 30.0 };
    let (dir, built) = build(&road);
    let add = dir.path().join("det.add.xml");
    std::fs::write(
        &add,
        "<additional>\n  <inductionLoop id=\"loop0\" lane=\"e0_0\" pos=\"200\" period=\"10\" file=\"NUL\"/>\n  <laneAreaDetector id=\"area0\" lane=\"e0_0\" pos=\"100\" endPos=\"300\" period=\"10\" file=\"NUL\"/>\n</additional>\n",
    )
    .unwrap();
    let mut c = start(&built, 3, &["-a", add.to_str().unwrap()]);
    assert_eq!(c.induction_loop_ids().unwrap(), vec!["loop0".to_string()]);
    assert_eq!(c.lane_area_ids().unwrap(), vec!["area0".to_string()]);
    let mut seen = std::collections::BTreeSet::new();
    let mut area_max = 0;
    for _ in 0..600 {
        c.step().unwrap();
        for id in c.induction_loop_vehicle_ids("loop0").unwrap() {
            seen.insert(id);
        }
        area_max = area_max.max(c.lane_area_vehicle_number("area0").unwrap());
        let _ = c.induction_loop_occupancy("loop0").unwrap();
        let _ = c.lane_area_jam_length("area0").unwrap();
    }
    assert!(seen.len() > 5, "loop saw {} vehicles", seen.len());
    assert!(area_max >= 1);
    assert!(c.induction_loop_last_interval_vehicle_number("loop0").unwrap() >= 0);
}

#[test]
fn forced_collision_is_reported() {
    let (_d, built) = build(&empty_road(1, 1000.0));
    let mut c = start(&built, 1, &["--collision.action", "warn", "--collision.check-junctions", "true"]);
    place(&mut c, "leader", 0, 300.0, 0.0);
    // Inserted at rest (SUMO refuses to insert at speed behind a stopped car), then driven into
    // the leader with every speed check off.
    place(&mut c, "rammer", 0, 200.0, 0.0);
    c.step().unwrap();
    c.set_vehicle_speed("leader", 0.0).unwrap();
    c.set_vehicle_speed_mode("rammer", 32).unwrap();
    c.set_vehicle_speed("rammer", 25.0).unwrap();
    let mut collisions = Vec::new();
    let mut colliding = Vec::new();
    for _ in 0..100 {
        c.step().unwrap();
        collisions.extend(c.collisions().unwrap());
        colliding.extend(c.colliding_ids().unwrap());
        if !collisions.is_empty() {
            break;
        }
    }
    let hit = collisions.first().expect("SUMO must report the collision");
    assert_eq!(hit.collider, "rammer");
    assert_eq!(hit.victim, "leader");
    assert_eq!(hit.lane, "e0_0");
    assert!(hit.collider_speed > 20.0);
    assert!(colliding.contains(&"rammer".to_string()));
}

#[test]
fn error_status_names_the_object_and_keeps_the_connection() {
    let (_d, built) = build(&empty_road(1, 200.0));
    let mut c = start(&built, 1, &[]);
    match c.vehicle_speed("nobody") {
        Err(TraciError::Sumo { object, message, .. }) => {
            assert_eq!(object.as_deref(), Some("nobody"));
            assert!(message.contains("nobody"), "{message}");
        }
        other => panic!("expected a SUMO error, got {other:?}"),
    }
    // Still usable.
    c.step().unwrap();
    assert!(c.time().unwrap() > 0.0);
}

#[test]
fn batch_of_gets_answers_in_order_with_per_command_errors() {
    let (_d, built) = build(&empty_road(2, 500.0));
    let mut c = start(&built, 1, &[]);
    for i in 0..20 {
        place(&mut c, &format!("v{i}"), (i % 2) as u32, 10.0 + 20.0 * i as f64, 5.0);
    }
    c.step().unwrap();
    let mut b = Batch::new();
    for i in 0..20 {
        b.get(domain::VEHICLE, var::SPEED, &format!("v{i}"), &[]);
        b.get(domain::VEHICLE, var::LANE_INDEX, &format!("v{i}"), &[]);
    }
    b.get(domain::VEHICLE, var::SPEED, "ghost", &[]);
    b.get(domain::SIMULATION, var::CURRENT_TIME, "", &[]);
    let replies = c.run(&b).unwrap();
    assert_eq!(replies.len(), 42);
    for i in 0..20 {
        assert!(matches!(replies[2 * i], Ok(Some(Value::Double(_)))));
        assert_eq!(replies[2 * i + 1].as_ref().unwrap(), &Some(Value::Int((i % 2) as i32)));
    }
    assert!(matches!(replies[40], Err(TraciError::Sumo { .. })));
    assert_eq!(replies[41].as_ref().unwrap(), &Some(Value::Double(0.1)));
}

#[test]
fn killed_sumo_surfaces_as_an_error_within_a_second() {
    let road = StraightRoad { flow_veh_h: 2000.0, ..StraightRoad::default() };
    let (_d, built) = build(&road);
    let mut c = start(&built, 1, &[]);
    for _ in 0..20 {
        c.step().unwrap();
    }
    let pid = c.process().unwrap().pid();
    let status = std::process::Command::new("kill").arg("-9").arg(pid.to_string()).status().unwrap();
    assert!(status.success());
    std::thread::sleep(Duration::from_millis(50));
    // The closed socket ends the step at once; the client then waits at most
    // `traci::client::SUMO_EXIT_WAIT` for the exit status. A missed end of stream would instead
    // take the read timeout (60 s), so the bound below separates the two by a wide margin.
    let t0 = Instant::now();
    let err = c.step().unwrap_err();
    let took = t0.elapsed();
    assert!(took < mpcformer::traci::client::SUMO_EXIT_WAIT + Duration::from_secs(5), "took {took:?}");
    match err {
        TraciError::SumoExited { exit_code, .. } => assert_eq!(exit_code, None, "killed by a signal"),
        other => panic!("expected SumoExited, got {other}"),
    }
    // The exit was observed (reaped), not given up on after the wait.
    assert!(c.process_mut().unwrap().has_exited());
}

#[test]
fn sumo_that_fails_to_start_reports_its_stderr() {
    let opts = LaunchOptions::new(["-n", "/nonexistent/net.xml"]).unwrap();
    let err = mpcformer::traci::launch(&opts).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, TraciError::Launch { .. }), "{text}");
    assert!(text.contains("nonexistent"), "stderr should name the missing file: {text}");
}

#[test]
fn many_parallel_launches_never_collide_on_ports() {
    let (_d, built) = build(&empty_road(1, 100.0));
    let handles: Vec<_> = (0..6)
        .map(|i| {
            let built = built.clone();
            std::thread::spawn(move || {
                let mut c = start(&built, i, &[]);
                c.step().unwrap();
                let port = c.process().unwrap().port();
                c.close().unwrap();
                port
            })
        })
        .collect();
    let mut ports: Vec<u16> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    ports.sort();
    ports.dedup();
    assert_eq!(ports.len(), 6);
}

#[test]
fn load_restarts_the_simulation() {
    let (_d, built) = build(&empty_road(1, 100.0));
    let mut c = start(&built, 1, &[]);
    for _ in 0..30 {
        c.step().unwrap();
    }
    assert!(c.time().unwrap() > 2.9);
    c.load(&built.sumo_args(2)).unwrap();
    assert_eq!(c.time().unwrap(), 0.0);
    c.step().unwrap();
    assert!((c.time().unwrap() - 0.1).abs() < 1e-9);
}

#[test]
fn dropping_the_client_kills_sumo() {
    let (_d, built) = build(&empty_road(1, 100.0));
    let c = start(&built, 1, &[]);
    let pid = c.process().unwrap().pid();
    drop(c);
    let alive = std::path::Path::new(&format!("/proc/{pid}")).exists()
        && !std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default().contains(") Z ");
    assert!(!alive, "SUMO {pid} still running after drop");
}

#[test]
fn pose_and_speed_queued_with_the_step_take_effect_and_their_errors_surface_there() {
    let (_d, built) = build(&empty_road(3, 1000.0));
    let mut c = start(&built, 1, &[]);
    place(&mut c, "v", 0, 10.0, 0.0);
    c.step().unwrap();
    c.set_vehicle_speed_mode("v", 32).unwrap();
    let y_lane2 = -(3.0 - 2.0 - 0.5) * 3.2;
    c.queue_pose_and_speed("v", 300.0, y_lane2, 90.0, 2, 100.0, 12.5);
    c.step().unwrap();
    let (x, y) = c.vehicle_position("v").unwrap();
    assert!((x - 300.0).abs() < 1e-6 && (y - y_lane2).abs() < 1e-6, "({x}, {y})");
    assert_eq!(c.vehicle_lane_index("v").unwrap(), 2);
    assert!((c.vehicle_speed("v").unwrap() - 12.5).abs() < 1e-9);
    c.queue_pose_and_speed("ghost", 300.0, y_lane2, 90.0, 2, 100.0, 1.0);
    match c.step() {
        Err(TraciError::Sumo { object, .. }) => assert_eq!(object.as_deref(), Some("ghost")),
        other => panic!("expected the queued command's error, got {other:?}"),
    }
}
