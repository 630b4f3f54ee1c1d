//! Trajectory sources: the NGSIM reader on a hand-made 18-column fixture
//! (tests/fixtures/ngsim_tiny.csv: 3 vehicles x 12 frames in feet, written by hand from simple
//! formulas: vehicle 1 in lane 2 at 40 ft/s, vehicle 2 in lane 6 (auxiliary) accelerating at
//! 2 ft/s^2, vehicle 3 in lane 1 with frames 6-7 missing), on real NGSIM vehicles of the metric
//! subset (the committed excerpt, four whole vehicles, always; the first 4000 rows of the full
//! subset where `$MPCFORMER_SHARED/ngsim` or `../shared/ngsim` holds it), and a short real SUMO
//! recording of the calibrated world.

mod common;

use std::path::Path;

use mpcformer::dataset::ngsim::{read_rows, recording, FT_M};
use mpcformer::dataset::sumo::{record_run, RecordRequest};
use mpcformer::dataset::{windows, write_dataset, WindowSettings};
use mpcformer::traffic::{us101_world_file, World};

#[test]
fn ngsim_standard_file_maps_onto_the_corridor_frame() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ngsim_tiny.csv");
    let rows = read_rows(&file, None).unwrap();
    assert_eq!(rows.len(), 12 + 12 + 10);
    let rec = recording(&rows, "tiny");
    assert_eq!(rec.frames.len(), 12);
    // Global_Time in s: about 1.1e9, where an f64 resolves 2.4e-7 s.
    assert!((rec.frames[1].time_s - rec.frames[0].time_s - 0.1).abs() < 1e-6);
    let ids = rec.vehicle_ids();
    assert_eq!(ids, vec!["1", "2", "3", "3#1"]);
    let f0 = &rec.frames[0].vehicles;
    let v1 = f0.iter().find(|o| o.id == "1").unwrap();
    // Lane 2 (second from the left) = main lane 3 of the corridor: centre y = 3.5 * 3.66.
    assert!((v1.y - (18.3 - 18.0 * FT_M)).abs() < 1e-9);
    assert!((v1.y - 3.5 * 3.66).abs() < 0.01, "{}", v1.y);
    // s is the centre: front (100 ft) minus half the length (15 ft).
    assert!((v1.s - (100.0 - 7.5) * FT_M).abs() < 1e-9);
    assert!((v1.v - 40.0 * FT_M).abs() < 1e-9);
    assert!((v1.length_m - 15.0 * FT_M).abs() < 1e-9);
    assert_eq!(v1.psi, 0.0);
    let v2 = f0.iter().find(|o| o.id == "2").unwrap();
    assert!((v2.y + 1.83).abs() < 0.02, "auxiliary lane centre, got {}", v2.y);
    assert!((v2.a - 2.0 * FT_M).abs() < 1e-9);
    // Vehicle 3's gap splits it; frames 6 and 7 hold no vehicle 3.
    assert!(rec.frames[5].vehicles.iter().all(|o| !o.id.starts_with('3')));
    assert!(rec.frames[7].vehicles.iter().any(|o| o.id == "3#1"));
}

/// Regression: Frame_ID restarts in each 15-minute period of US-101, so in a file holding two
/// periods (the metric subset holds three) rows with the same Frame_ID 15 minutes apart were put
/// on the road together, each vehicle the other's neighbour. The recording's clock is
/// Global_Time: they are 15 minutes apart.
#[test]
fn ngsim_rows_of_two_periods_with_the_same_frame_ids_are_not_on_the_road_together() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("two_periods.csv");
    let head = "Vehicle_ID,Frame_ID,Total_Frames,Global_Time,local_x(m),local_y(m),v_Vel(m),v_Acc(m)\n";
    let mut text = head.to_string();
    for k in 0..3 {
        // Vehicle 1 in the first period, vehicle 2 in the second, 10 m behind it at the same Frame_IDs.
        text += &format!("1,{},3,{},5.5,{},10,0\n", 100 + k, 1118846978900_i64 + 100 * (100 + k), 100 + k);
        text += &format!("2,{},3,{},5.5,{},10,0\n", 100 + k, 1118847842000_i64 + 100 * (100 + k), 90 + k);
    }
    std::fs::write(&f, text).unwrap();
    let rows = read_rows(&f, None).unwrap();
    assert_eq!(rows[1].time_ms, 1118847852000);
    let rec = recording(&rows, "two periods");
    assert!(rec.frames.iter().all(|fr| fr.vehicles.len() <= 1), "a frame holds vehicles of two periods");
    let (first, last) = (rec.frames.first().unwrap(), rec.frames.last().unwrap());
    assert!((first.time_s - 1118846988.9).abs() < 1e-3 && (last.time_s - first.time_s - 863.3).abs() < 1e-3, "{} {}", first.time_s, last.time_s);
}

#[test]
fn ngsim_bad_rows_name_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.txt");
    std::fs::write(&f, "1 1 12 0 18 100 0 0 15 6 2 40 0 2 0 0 0 0\n1 2 12 0 18 x 0 0 15 6 2 40 0 2 0 0 0 0\n").unwrap();
    let e = read_rows(&f, None).unwrap_err().to_string();
    assert!(e.contains("bad.txt:2") && e.contains("column 6 (Local_Y)") && e.contains("`x`"), "{e}");
    std::fs::write(&f, "1 1 12 0 18 100\n").unwrap();
    let e = read_rows(&f, None).unwrap_err().to_string();
    assert!(e.contains("bad.txt:1") && e.contains("6 columns, expected 18"), "{e}");
}

/// Reads `rows` rows of a metric-subset file (all with None) and checks they map onto the
/// carriageway and make windows whose recovered controls follow the recorded speeds; returns the
/// number of rows read.
fn check_subset_file(file: &Path, rows: Option<usize>) -> usize {
    let read = read_rows(file, rows).unwrap_or_else(|e| panic!("{e}"));
    let rec = recording(&read, "subset");
    let world = World::load(&us101_world_file()).unwrap();
    let mut n_obs = 0;
    for f in &rec.frames {
        for o in &f.vehicles {
            n_obs += 1;
            assert!(o.y > -3.7 && o.y < 18.4, "lateral {} of {} outside the carriageway", o.y, o.id);
            assert!(o.s > -5.0 && o.s < 660.0, "s {} of {}", o.s, o.id);
            assert!(o.v >= 0.0 && o.v < 40.0 && o.psi.abs() <= 0.3);
        }
    }
    assert_eq!(n_obs, read.len(), "every row is one observation");
    let ids = rec.vehicle_ids();
    let settings = WindowSettings { sample_every_s: 2.0, ..WindowSettings::default() };
    let samples = windows(&world.corridor, &rec, &settings, &|id| ids.iter().position(|x| x == id).unwrap() as i64);
    assert!(!samples.is_empty(), "whole trajectories of a few vehicles make windows");
    // The ego's recovered controls follow the recorded speeds.
    let s = &samples[0];
    let a0 = (s.x_future[1] - s.x_now[1]) / 0.2;
    assert!((s.u_ego[0] - a0).abs() < 1e-4);
    read.len()
}

#[test]
fn ngsim_subset_excerpt_reads_in_place() {
    let file = common::fixture_shared().join("ngsim/us101_subset/trajectories.csv");
    let lines = std::fs::read_to_string(&file).unwrap().lines().count();
    // Four whole vehicles (scripts/ngsim_fixtures), every row read.
    assert_eq!(check_subset_file(&file, None), lines - 1);
    let vehicles: std::collections::BTreeSet<_> = read_rows(&file, None).unwrap().iter().map(|r| r.vehicle_id).collect();
    assert_eq!(vehicles.len(), 4, "{vehicles:?}");
}

#[test]
fn ngsim_full_subset_reads_in_place() {
    let Some(dir) = common::full_ngsim("us101_subset/trajectories.csv", "ngsim_full_subset_reads_in_place", "ngsim_subset_excerpt_reads_in_place")
    else {
        return;
    };
    assert_eq!(check_subset_file(&dir.join("us101_subset/trajectories.csv"), Some(4000)), 4000);
}

#[test]
fn sumo_recording_of_the_world_makes_a_loadable_dataset() {
    let world = World::load(&us101_world_file()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let req = RecordRequest { case: world.case("case3").unwrap().clone(), seed: 7, duration_s: 12.0, warmup_s: 60.0, s_window_m: (-250.0, 900.0) };
    let rec = record_run(&world, &req, &dir.path().join("run"), false).unwrap();
    assert!(!dir.path().join("run/fcd.xml").exists(), "the FCD is removed unless kept");
    // Frames every 0.1 s from warm-up - 4 s.
    assert!((rec.frames[0].time_s - 56.0).abs() < 1e-6, "{}", rec.frames[0].time_s);
    assert!(rec.frames.windows(2).all(|w| (w[1].time_s - w[0].time_s - 0.1).abs() < 1e-6));
    let ids = rec.vehicle_ids();
    assert!(ids.len() > 20, "{} vehicles", ids.len());
    for o in rec.frames.iter().flat_map(|f| &f.vehicles) {
        // Ramps lie right of the carriageway (y well below 0); nothing is left of its left edge.
        assert!(o.y < 18.4 && o.length_m >= 3.5, "{o:?}");
        // Headings follow the road: small at speed; a continuous lane change at a crawl in the
        // congested world moves sideways at about lane width / duration while hardly moving on,
        // so only "not across or against the road" holds there.
        assert!(o.psi.abs() < std::f64::consts::FRAC_PI_2, "{o:?}");
        if o.v > 5.0 {
            assert!(o.psi.abs() < 0.6, "{o:?}");
        }
    }
    let settings = WindowSettings { horizon_steps: 10, sample_every_s: 2.0, ..WindowSettings::default() };
    let samples = windows(&world.corridor, &rec, &settings, &|id| ids.iter().position(|x| x == id).unwrap() as i64);
    assert!(samples.len() > 10, "{} samples", samples.len());
    let out = dir.path().join("ds");
    write_dataset(&out, &samples, 10, "sumo-fcd", &serde_json::Map::new()).unwrap();
    let python = mpcformer::tools::python().unwrap();
    let res = std::process::Command::new(python)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["-c", "import sys\nfrom scripts.model import dataset as D\nm, a = D.load(sys.argv[1])\nprint(m['num_samples'])"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    assert_eq!(String::from_utf8_lossy(&res.stdout).trim(), samples.len().to_string());
}
