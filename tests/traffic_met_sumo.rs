//! Issue 28, item 3: what the ego met, per episode, from a real sweep on the US-101 world with
//! real SUMO, and in the report.

use std::path::Path;
use std::process::Command;

use mpcformer::sweep::read_rows;

const BIN: &str = env!("CARGO_BIN_EXE_mpcformer");

/// PAS in free traffic (case 4: v/c 0.4, normal drivers) and in the oversaturated case 6 (v/c
/// 0.8, normal drivers), 2 episodes each, 30 s per episode: every row carries what the ego met,
/// with plausible values (freeway densities, speeds below the drivers' 33 m/s at most), the dense
/// case denser and slower than the light one, one gap entry per lane change, and the report
/// shows them per case and planner.
#[test]
fn a_sweep_records_the_traffic_the_ego_met_and_the_report_shows_it() {
    let d = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenarios/offramp.toml"))
        .unwrap()
        .replace("world = \"us101_world.toml\"", &format!("world = \"{}\"", root.join("scenarios/us101_world.toml").display()))
        .replace("time_limit_s = 90.0", "time_limit_s = 30.0");
    let sc = d.path().join("short.toml");
    std::fs::write(&sc, text).unwrap();
    let out = d.path().join("out");
    let venv = mpcformer::tools::venv().unwrap();
    let o = Command::new(BIN)
        .env("MPCFORMER_VENV", &venv)
        .arg("sweep")
        .arg(&sc)
        .args(["--planner", "pas", "--case", "case4", "case6", "--episodes", "2", "--workers", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = read_rows(&out.join("episodes.jsonl")).unwrap();
    assert_eq!(rows.len(), 4);
    let mut by_case: std::collections::BTreeMap<&str, Vec<(f64, f64)>> = Default::default();
    for r in &rows {
        assert_eq!(r.schema, 4);
        let m = r.ok_metrics().unwrap_or_else(|| panic!("{} #{}: {:?}", r.case, r.episode, r.error));
        let t = m.traffic.as_ref().expect("what the ego met");
        eprintln!(
            "{} #{}: {} after {:.1} s, ego {:.1} m/s; traffic {:.2} m/s, {:.1} veh/km/lane; lane changes {:?}, gaps {:?} front {:?} rear {:?}",
            r.case,
            r.episode,
            m.outcome.name(),
            m.duration_s,
            m.avg_speed_mps,
            t.traffic_speed_mps,
            t.traffic_density_veh_per_km,
            m.lane_change_distances_m,
            t.lane_change_gaps_m,
            t.lane_change_front_gaps_m,
            t.lane_change_rear_gaps_m
        );
        assert!((0.0..=33.5).contains(&t.traffic_speed_mps), "{t:?}");
        // Jam density is about 1000 m / (5 m + 2-2.5 m) = 130-140 vehicles per km of lane.
        assert!((1.0..=150.0).contains(&t.traffic_density_veh_per_km), "{t:?}");
        assert_eq!(t.lane_change_gaps_m.len(), m.lane_change_distances_m.len());
        for g in t.lane_change_gaps_m.iter().flatten() {
            assert!((0.0..=200.0).contains(g), "a gap between two vehicles within 100 m of the ego: {g}");
        }
        by_case.entry(r.case.as_str()).or_default().push((t.traffic_speed_mps, t.traffic_density_veh_per_km));
    }
    let mean = |case: &str, f: fn(&(f64, f64)) -> f64| by_case[case].iter().map(f).sum::<f64>() / by_case[case].len() as f64;
    let (light, dense) = ((mean("case4", |x| x.0), mean("case4", |x| x.1)), (mean("case6", |x| x.0), mean("case6", |x| x.1)));
    assert!(dense.1 > 1.5 * light.1, "v/c 0.8 denser than v/c 0.4: {dense:?} against {light:?} (speed, density)");
    assert!(dense.0 < light.0, "v/c 0.8 slower than v/c 0.4: {dense:?} against {light:?}");
    let o = Command::new(BIN).env("MPCFORMER_VENV", &venv).arg("report").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("metrics.md")).unwrap();
    eprintln!("{md}");
    let header = md.lines().find(|l| l.starts_with("| case |")).expect("the table");
    let columns: Vec<&str> = header.split('|').map(str::trim).collect();
    let at = |name: &str| columns.iter().position(|c| *c == name).unwrap_or_else(|| panic!("no column `{name}`: {header}"));
    let (speed, density) = (at("traffic speed (m/s)"), at("traffic density (veh/km/lane)"));
    at("target-lane gap at lane-change start (m)");
    for case in ["case4", "case6"] {
        let line = md.lines().find(|l| l.starts_with(&format!("| {case} | pas |"))).unwrap_or_else(|| panic!("no row of {case}: {md}"));
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        for col in [speed, density] {
            assert!(cells[col].contains('[') && cells[col].ends_with(']'), "{case}: a mean and its interval: `{}`", cells[col]);
        }
    }
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains(",traffic_speed_mps,") && csv.contains(",traffic_density_veh_per_km,"), "{csv}");
}
