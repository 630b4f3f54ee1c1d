//! Cross-check against SUMO's own Python client: the same seeded scenario stepped by Python
//! `traci` and by this client gives identical positions and speeds for every vehicle at every
//! step (same subscriptions, exact floats).

mod common;

use std::process::Command;

use common::build;
use mpcformer::bench::straight_road::StraightRoad;
use mpcformer::traci::constants::{domain, var};
use mpcformer::traci::{launch, LaunchOptions, StepResults, Value, VehicleVar};

const STEPS: usize = 600;

type Row = (String, f64, f64, f64);

fn python_trace(args: &[String]) -> Vec<Vec<Row>> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/traci_reference.py");
    let dir = tempfile::tempdir().unwrap();
    let trace_file = dir.path().join("trace.jsonl");
    let out = Command::new(mpcformer::tools::python().unwrap())
        .env("SUMO_HOME", mpcformer::tools::sumo_home().unwrap())
        .arg(script)
        .arg("--sumo")
        .arg(mpcformer::tools::sumo_binary().unwrap())
        .args(["--backend", "traci", "--mode", "trace", "--steps", &STEPS.to_string(), "--out"])
        .arg(&trace_file)
        .arg("--")
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success(), "python failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&trace_file).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), STEPS + 1, "one line per step plus the timing line");
    lines[..STEPS]
        .iter()
        .map(|l| {
            let rows: Vec<(String, f64, f64, f64)> = serde_json::from_str(l).unwrap();
            rows
        })
        .collect()
}

fn rust_trace(args: &[String]) -> Vec<Vec<Row>> {
    let mut c = launch(&LaunchOptions::new(args.to_vec()).unwrap()).unwrap();
    c.subscribe(domain::SIMULATION, "", &[var::DEPARTED_VEHICLES_IDS]).unwrap();
    let mut out = StepResults::new();
    let mut trace = Vec::with_capacity(STEPS);
    for _ in 0..STEPS {
        c.step_into(0.0, &mut out).unwrap();
        let mut rows: Vec<Row> = out.vehicles().iter().map(|v| (v.id.clone(), v.x, v.y, v.speed)).collect();
        rows.sort_by(|a, b| a.0.cmp(&b.0));
        trace.push(rows);
        let resp = domain::subscription_response(domain::SIMULATION);
        if let Some(Value::StringList(ids)) = out.generic(resp, "").and_then(|g| g.value(var::DEPARTED_VEHICLES_IDS)) {
            for id in ids.clone() {
                c.queue_vehicle_subscription(&id, &[VehicleVar::Position, VehicleVar::Speed]);
            }
        }
    }
    c.close().unwrap();
    trace
}

#[test]
fn rust_and_python_traci_see_identical_traffic() {
    let road = StraightRoad { flow_veh_h: 4000.0, flow_end_s: 120.0, ..StraightRoad::default() };
    let (_d, built) = build(&road);
    let args = built.sumo_args(1234);
    let py = python_trace(&args);
    let rs = rust_trace(&args);
    let mut compared = 0;
    for (step, (p, r)) in py.iter().zip(&rs).enumerate() {
        assert_eq!(p.len(), r.len(), "vehicle count differs at step {step}");
        for (a, b) in p.iter().zip(r) {
            assert_eq!(a, b, "step {step}");
            compared += 1;
        }
    }
    assert!(compared > 10_000, "only {compared} vehicle-steps compared");
}
