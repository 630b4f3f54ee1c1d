//! The traffic world on real SUMO: demand scaling and deterministic route files, output parsers
//! on real SUMO output, the six cases without teleports, and bad-input errors.

use std::path::{Path, PathBuf};

use mpcformer::traffic::demand::{case_types, departures, od_routes, route_file_xml};
use mpcformer::traffic::measure::{loops, parse_e1, parse_edge_data, parse_fcd, parse_lane_changes, parse_statistics, Station};
use mpcformer::traffic::sim::{run, RunRequest};
use mpcformer::traffic::{us101_world_file, World, WorldError};

fn world() -> World {
    World::load(&us101_world_file()).expect("the shipped world loads")
}

/// A copy of the scenarios folder (and the network it points to) with `edit` applied to the
/// world file.
fn edited_world(edit: impl Fn(String) -> String) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let scen = dir.path().join("scenarios");
    std::fs::create_dir_all(&scen).unwrap();
    let src = us101_world_file().parent().unwrap().to_path_buf();
    for name in ["us101_world.toml", "calibration_targets.toml", "us101_calibrated.toml", "ngsim_downstream_speed.csv", "ngsim_macro_summary.csv"] {
        if src.join(name).exists() {
            std::fs::copy(src.join(name), scen.join(name)).unwrap();
        }
    }
    let text = std::fs::read_to_string(scen.join("us101_world.toml")).unwrap();
    let net_dir = src.join("../sumo_networks/us101").canonicalize().unwrap();
    let text = text.replace("../sumo_networks/us101/corridor.toml", &net_dir.join("corridor.toml").display().to_string());
    let file = scen.join("us101_world.toml");
    std::fs::write(&file, edit(text)).unwrap();
    (dir, file)
}

#[test]
fn demand_scales_with_vc_and_routes_are_deterministic() {
    let w = world();
    let base = w.spec.demand.od_vph;
    for case in &w.spec.cases {
        let f = w.case_flows(case);
        let factor = case.vc / w.spec.demand.reference_vc;
        for ((name, q), (_, q0)) in f.entries().iter().zip(base.entries()) {
            assert!((q - q0 * factor).abs() < 1e-9, "{} {name}", case.name);
        }
    }
    let c4 = w.case("case1").unwrap();
    let c8 = w.case("case3").unwrap();
    assert!((w.case_flows(c8).total() / w.case_flows(c4).total() - 2.0).abs() < 1e-12);
    // The reference case carries NGSIM's measured field flows (scenarios/calibration_targets.toml,
    // ngsim_field rows: main in 7572.0, on-ramp 513.2 veh/h).
    let c2 = w.case("case2").unwrap();
    let f2 = w.case_flows(c2);
    assert!((f2.main_main + f2.main_off - 7572.0).abs() < 0.5 && (f2.on_main + f2.on_off - 513.2).abs() < 0.5, "{f2:?}");
    assert!((w.implied_capacity_vph() - f2.total() / 0.6).abs() < 1e-9);

    let routes = od_routes(&w).unwrap();
    let names: Vec<_> = routes.iter().map(|r| (r.od, r.edges.join(" "))).collect();
    assert_eq!(
        names,
        vec![
            ("main_main", "up sec_in weave sec_out down".to_string()),
            ("main_off", "up sec_in weave off_ramp".to_string()),
            ("on_main", "on_ramp weave sec_out down".to_string()),
            ("on_off", "on_ramp weave off_ramp".to_string()),
        ]
    );
    let text = |seed| {
        let types = case_types(&w, c2, seed);
        let veh = departures(&w, c2, &f2, &types, 3600.0, seed);
        (route_file_xml(&w, c2, &types, &routes, &veh), veh)
    };
    let (a, veh) = text(5);
    assert_eq!(a, text(5).0, "same seed, same route file");
    assert_ne!(a, text(6).0, "another seed, other departures and types");
    // exact_count: one hour holds the hourly flows (rounded).
    for (od, q) in f2.entries() {
        let n = veh.iter().filter(|v| v.od == od).count() as f64;
        assert!((n - q).abs() <= 1.0, "{od}: {n} vehicles for {q} veh/h");
    }
    assert!(veh.windows(2).all(|p| p[0].depart_s <= p[1].depart_s));
    assert_eq!(case_types(&w, c2, 5).len(), w.spec.styles["aggressive"].types);
    // The convenience writer gives the same file.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("r.rou.xml");
    let written = mpcformer::traffic::demand::write_route_file(&w, c2, 5, 3600.0, &f).unwrap();
    assert_eq!(std::fs::read_to_string(&f).unwrap(), a);
    assert_eq!(written, veh);
    // A mixed population draws both styles.
    let mut mixed = c2.clone();
    mixed.mix = [("aggressive".to_string(), 0.5), ("normal".to_string(), 0.5)].into_iter().collect();
    let types = case_types(&w, &mixed, 5);
    let veh = departures(&w, &mixed, &f2, &types, 3600.0, 5);
    let normal = veh.iter().filter(|v| v.type_id.starts_with("normal")).count() as f64 / veh.len() as f64;
    assert!((normal - 0.5).abs() < 0.05, "{normal}");
}

fn short_run(case: &str, seed: u64, duration_s: f64, dir: &Path) -> mpcformer::traffic::sim::RunMeasures {
    let w = world();
    let case = w.case(case).unwrap().clone();
    let flows = w.case_flows(&case);
    run(&w, &RunRequest { case, flows, seed, duration_s, speed_field: true }, dir).expect("SUMO runs")
}

#[test]
fn parsers_read_real_sumo_output() {
    let dir = tempfile::tempdir().unwrap();
    let m = short_run("case2", 3, 180.0, dir.path());
    let w = world();
    let warmup = w.spec.warmup_s;
    // E1: one interval per loop per minute over the whole run.
    let e1 = parse_e1(&dir.path().join("e1.xml")).unwrap();
    let n_loops = loops(&w.corridor).len();
    assert_eq!(n_loops, 5 + 5 + 1 + 1);
    assert_eq!(e1.len(), n_loops * ((warmup + 180.0) / 60.0) as usize);
    assert!(e1.iter().all(|i| i.end_s - i.begin_s == 60.0 && Station::of_detector(&i.id).is_some()));
    let main_in: f64 = e1.iter().filter(|i| i.id.starts_with("main_in") && i.begin_s >= warmup).map(|i| i.vehicles).sum();
    assert!((main_in / 0.05 - m.main_entrance_vph).abs() < 1e-6);
    // Edge data over the measured window: the study edges carry traffic at plausible speeds.
    let ed = parse_edge_data(&dir.path().join("edgedata.xml")).unwrap();
    let weave = ed.iter().find(|r| r.edge == "weave").expect("weave has samples");
    assert_eq!((weave.begin_s, weave.end_s), (warmup, warmup + 180.0));
    assert!(weave.speed_mps > 1.0 && weave.speed_mps < 30.0 && weave.lane_changed_from > 0.0);
    // Lane changes: real records with lanes of this network.
    let lc = parse_lane_changes(&dir.path().join("lanechanges.xml")).unwrap();
    assert!(!lc.is_empty());
    assert!(lc.iter().all(|c| w.corridor.corridor_lane_of(&c.from_lane).is_some() && (c.dir == 1 || c.dir == -1)));
    assert!(m.lane_changes > 0 && m.lane_changes <= lc.len());
    // Statistics: what was demanded was inserted (at NGSIM's flows a few vehicles may be waiting
    // at the entrance at the last step), no teleports, no collisions.
    let st = parse_statistics(&dir.path().join("statistics.xml")).unwrap();
    assert_eq!(st, m.stats);
    assert!(st.inserted > 100.0 && st.waiting <= 0.01 * st.loaded && st.teleports == 0.0 && st.collisions == 0.0, "{st:?}");
    // The speed field summarised the FCD (then removed); free flow at freeway speeds leaves some
    // 20 ft x 5 s cells without a vehicle, so most but not all cells have data.
    let field = m.speed_field.as_ref().unwrap();
    assert_eq!((field.rows, field.cols), (104, 36));
    let filled = (0..104).flat_map(|r| (0..36).map(move |c| (r, c))).filter(|&(r, c)| field.mean(r, c).is_some()).count();
    assert!(filled > 104 * 36 / 2, "{filled} cells with data");
    assert!(m.avg_speed_kmh > 5.0 && m.avg_speed_kmh < 110.0);
    // The world's boundary was loaded: a variable speed sign on every lane of `down`.
    let vss = std::fs::read_to_string(dir.path().join("boundary.add.xml")).unwrap();
    assert!(vss.contains("lanes=\"down_0 down_1 down_2 down_3 down_4\"") && vss.matches("<step ").count() > 80, "{vss}");
}

#[test]
fn fcd_parser_streams_real_output() {
    // A run that keeps its FCD: drive SUMO directly with the generated files.
    let dir = tempfile::tempdir().unwrap();
    let w = world();
    let case = w.case("case1").unwrap().clone();
    let flows = w.case_flows(&case);
    let types = case_types(&w, &case, 1);
    let veh = departures(&w, &case, &flows, &types, 120.0, 1);
    std::fs::write(dir.path().join("r.rou.xml"), route_file_xml(&w, &case, &types, &od_routes(&w).unwrap(), &veh)).unwrap();
    let sumo = mpcformer::tools::sumo_binary().unwrap();
    let status = mpcformer::tools::sumo_command(&sumo)
        .unwrap()
        .current_dir(dir.path())
        .arg("-n")
        .arg(w.net_file())
        .args(["-r", "r.rou.xml", "--step-length", "0.1", "--end", "120", "--fcd-output", "fcd.xml", "--no-step-log", "true"])
        .status()
        .unwrap();
    assert!(status.success());
    let mut n = 0;
    let mut last_t = 0.0;
    parse_fcd(&dir.path().join("fcd.xml"), |s| {
        n += 1;
        assert!(s.time_s >= last_t);
        last_t = s.time_s;
        assert!(w.corridor.corridor_lane_of(&s.lane).is_some(), "{}", s.lane);
        // The world position agrees with the lane position along the corridor (straight road).
        if !s.lane.starts_with(':') && !s.lane.contains("ramp") {
            let (sx, _) = w.corridor.frame.frenet_from_world([s.x, s.y]);
            let sl = w.corridor.s_of_lane_pos(&s.lane, s.pos_m).unwrap();
            assert!((sx - sl).abs() < 0.05, "{sx} vs {sl}");
        }
    })
    .unwrap();
    assert!(n > 1000, "{n} samples");
}

#[test]
fn six_cases_run_without_teleports_and_density_grows_with_vc() {
    let dir = tempfile::tempdir().unwrap();
    let w = world();
    let mut density = std::collections::HashMap::new();
    for case in &w.spec.cases {
        let m = short_run(&case.name, 11, 240.0, &dir.path().join(&case.name));
        assert_eq!(m.stats.teleports, 0.0, "{}", case.name);
        assert_eq!(m.stats.collisions, 0.0, "{}", case.name);
        // v/c 0.8 is oversaturated by design (NGSIM's demand x 4/3, scenarios/README.md "The
        // NGSIM world"): a backlog there is measured, not an error; below v/c 0.6 there is none.
        if case.vc < 0.6 {
            assert_eq!(m.stats.waiting, 0.0, "{}: insertion backlog", case.name);
        }
        density.insert(case.name.clone(), m.density_vpkm);
    }
    for (lo, mid, hi) in [("case1", "case2", "case3"), ("case4", "case5", "case6")] {
        assert!(density[lo] < density[mid] && density[mid] < density[hi], "{density:?}");
    }
}

/// `text` with the first line `key = ...` set to `key = value` (whatever the shipped value is).
fn with_value(text: &str, key: &str, value: &str) -> String {
    let prefix = format!("{key} = ");
    let mut done = false;
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            if !done && l.starts_with(&prefix) {
                done = true;
                format!("{prefix}{value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(done, "no line `{prefix}...`");
    lines.join("\n") + "\n"
}

fn load_err(edit: impl Fn(String) -> String) -> String {
    let (_dir, file) = edited_world(edit);
    World::load(&file).unwrap_err().to_string()
}

#[test]
fn bad_world_files_name_the_field() {
    let e = load_err(|t| with_value(&t, "main_off", "-3.0"));
    assert!(e.contains("demand.od_vph.main_off") && e.contains("us101_world.toml"), "{e}");
    let e = load_err(|t| with_value(&t, "on_off", "0.0"));
    assert!(e.contains("demand.od_vph.on_off"), "{e}");
    let e = load_err(|t| t.replacen("vc = 0.4", "vc = 0.0", 1));
    assert!(e.contains("cases[0] (case1).vc") && e.contains("v/c must be > 0"), "{e}");
    let e = load_err(|t| t.replacen("mix = { normal = 1.0 }", "mix = { sporty = 1.0 }", 1));
    assert!(e.contains("mix.sporty") && e.contains("unknown style"), "{e}");
    let e = load_err(|t| t.replacen("lcAssertive = {", "lcAggressive = {", 1));
    assert!(e.contains("styles.aggressive.params.lcAggressive"), "{e}");
    // The calibrated overrides must match the world's styles.
    let (_dcal, file) = edited_world(|t| t.replacen("lcKeepRight = {", "lcKeepLeft = {", 1));
    std::fs::write(file.with_file_name("us101_calibrated.toml"), "[style_means.aggressive]\nlcKeepRight = 0.2\n").unwrap();
    let e = World::load(&file).unwrap_err().to_string();
    assert!(e.contains("us101_calibrated.toml") && e.contains("style_means.aggressive.lcKeepRight"), "{e}");
    let e = load_err(|t| t.replace("corridor.toml", "nowhere.toml"));
    assert!(e.contains("nowhere.toml"), "{e}");
    let e = load_err(|t| t.replace("lane_change_duration_s = 3.0", "lane_change_duration_s = -1.0"));
    assert!(e.contains("lane_change_duration_s"), "{e}");
    let e = load_err(|t| t.replace("edges = [\"down\"]", "edges = [\"nowhere\"]"));
    assert!(e.contains("boundary.edges[0]") && e.contains("nowhere"), "{e}");
    let e = load_err(|t| t.replace("ngsim_downstream_speed.csv", "missing_speed.csv"));
    assert!(e.contains("missing_speed.csv"), "{e}");
    let (_dir, file) = edited_world(|t| t.replace("reference_vc = 0.6", "reference_vc = -0.6"));
    assert!(matches!(World::load(&file).unwrap_err(), WorldError::Field { .. }));
}

fn calibrate(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_mpcformer")).arg("calibrate").args(args).output().unwrap()
}

/// `mpcformer calibrate` with `MPCFORMER_SHARED` set to `shared`.
fn calibrate_with_shared(shared: &Path, args: &[String]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_mpcformer")).arg("calibrate").args(args).env("MPCFORMER_SHARED", shared).output().unwrap()
}

/// The rows of a CSV text after its header, split at commas.
fn csv_rows(text: &str) -> Vec<Vec<String>> {
    text.lines().skip(1).map(|l| l.split(',').map(str::to_string).collect()).collect()
}

/// The NGSIM excerpts of the tests, laid out like the shared folder.
fn fixture_shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/shared")
}

/// A short calibration on the committed excerpt of the full macro field (the first 6 minutes,
/// `tests/fixtures/shared`), then the same without any shared folder (the shipped summary):
/// every output agrees but the fine cell RMSE, which only the full field gives.
#[test]
fn a_short_calibration_writes_the_table() {
    let out = tempfile::tempdir().unwrap();
    let o = out.path().join("cal");
    let world = us101_world_file();
    let args = |o: &Path| -> Vec<String> {
        ["--world", world.to_str().unwrap(), "--out", o.to_str().unwrap(), "--seeds", "2", "--duration-s", "120"].map(String::from).to_vec()
    };
    let r = calibrate_with_shared(&fixture_shared(), &args(&o));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("NGSIM's macro field: the full field") && err.contains("tests/fixtures/shared/ngsim"), "{err}");
    check_calibration_outputs(&o);
    let no_shared = tempfile::tempdir().unwrap();
    let o2 = out.path().join("cal_summary");
    let r = calibrate_with_shared(no_shared.path(), &args(&o2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("is absent, so the shipped summary") && err.contains("scripts/get_ngsim"), "{err}");
    for f in ["calibration.csv", "speed_by_time.csv", "lane_density.csv"] {
        assert_eq!(std::fs::read_to_string(o.join(f)).unwrap(), std::fs::read_to_string(o2.join(f)).unwrap(), "{f}");
    }
    let (full, summary) = (std::fs::read_to_string(o.join("speed_field.csv")).unwrap(), std::fs::read_to_string(o2.join("speed_field.csv")).unwrap());
    assert_eq!(full.lines().count(), summary.lines().count());
    for (a, b) in full.lines().zip(summary.lines()) {
        if a.starts_with("cell_rmse_kmh,") || a.starts_with("cell_rmse_per_seed_kmh,") {
            let key = a.split(',').next().unwrap();
            assert_eq!(b, format!("{key},0.0000,NaN,NaN"), "only the full field gives the fine RMSE: {b}");
            assert!(a.split(',').nth(2).unwrap().parse::<f64>().unwrap().is_finite(), "{a}");
        } else {
            assert_eq!(a, b, "the summary gives the full field's figures");
        }
    }
    let md = std::fs::read_to_string(o2.join("calibration.md")).unwrap();
    assert!(
        md.contains("from the shipped summary") && md.contains("`scripts/get_ngsim` fetches") && !md.contains("Speed field vs NGSIM macro field"),
        "{md}"
    );
    assert_eq!(&std::fs::read(o2.join("field.png")).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
}

/// The outputs of a 2-seed x 120 s calibration with the full field in `o`.
fn check_calibration_outputs(o: &Path) {
    let csv = std::fs::read_to_string(o.join("calibration.csv")).unwrap();
    assert_eq!(csv.lines().next().unwrap(), "measure,target,sim_mean,sim_sd,error_pct,target_source,geh");
    let rows = csv_rows(&csv);
    let keys = ["main_entrance_vph", "on_entrance_vph", "main_exit_vph", "off_exit_vph", "avg_speed_kmh", "lane_changes"];
    // One row per target row: NGSIM's field, then Table 7 (the shipped file's order).
    let listed: Vec<(&str, &str)> = rows.iter().map(|r| (r[0].as_str(), r[5].as_str())).collect();
    let expected: Vec<(&str, &str)> = ["ngsim_field", "paper_table7"].iter().flat_map(|s| keys.iter().map(move |k| (*k, *s))).collect();
    assert_eq!(listed, expected);
    for r in &rows {
        let v: Vec<f64> = r[1..5].iter().map(|x| x.parse().unwrap()).collect();
        assert!((v[3] - (v[1] - v[0]).abs() / v[0] * 100.0).abs() < 0.01, "{r:?}");
        assert!(v[2] >= 0.0);
        if r[0].ends_with("_vph") {
            let geh: f64 = r[6].parse().unwrap();
            assert!((geh - (2.0 * (v[1] - v[0]).powi(2) / (v[1] + v[0])).sqrt()).abs() < 0.01, "{r:?}");
        } else {
            assert_eq!(r[6], "", "GEH only for flows: {r:?}");
        }
    }
    let md = std::fs::read_to_string(o.join("calibration.md")).unwrap();
    let entrance = md.lines().find(|l| l.starts_with("| Main-lane entrance (veh/h) | ")).unwrap_or_default();
    assert!(entrance.contains(" | 3240 | ") && md.contains("±") && md.contains("RMSE"), "{md}");
    assert!(md.contains("less than half of NGSIM's measured field") && md.contains("| NGSIM lane |") && md.contains("| Minutes |"), "{md}");
    let field = std::fs::read_to_string(o.join("speed_field.csv")).unwrap();
    assert_eq!(field.lines().next().unwrap(), "measure,ngsim,sim_mean,sim_sd");
    let frows = csv_rows(&field);
    let value = |key: &str, col: usize| -> f64 {
        frows.iter().find(|r| r[0] == key).unwrap_or_else(|| panic!("{key} missing in {field}"))[col].parse().unwrap()
    };
    let mut finite =
        vec!["cell_rmse_kmh", "coarse_cell_rmse_kmh", "mean_speed_kmh", "space_mean_speed_kmh", "congested_share", "net_gap_congested_median_s"];
    let sixths: Vec<String> = (1..=6).map(|k| format!("speed_sixth_{k}_kmh")).collect();
    finite.extend(sixths.iter().map(String::as_str));
    for k in &finite {
        assert!(value(k, 1).is_finite() && value(k, 2).is_finite(), "{k} not finite in {field}");
    }
    // Two minutes are too short for waves (the estimator needs 62 columns): the rows are there.
    for k in ["wave_speed_kmh", "wave_correlation", "cell_rmse_per_seed_kmh"] {
        let _ = value(k, 2);
    }
    assert!(field.lines().nth(1).unwrap().starts_with("cell_rmse_kmh,0.0000,"), "NGSIM's own RMSE is 0: {field}");
    assert_eq!(value("coarse_cell_rmse_kmh", 1), 0.0);
    assert_eq!(value("net_gap_congested_median_s", 1), 1.575, "NGSIM's net gap is the targets file's");
    let gap = value("net_gap_congested_median_s", 2);
    assert!(gap > 0.2 && gap < 10.0, "net gap {gap} s");
    // NGSIM's speed rises downstream over its first two minutes too.
    assert!(value("speed_sixth_6_kmh", 1) > value("speed_sixth_1_kmh", 1));
    let by_time = std::fs::read_to_string(o.join("speed_by_time.csv")).unwrap();
    assert_eq!(by_time.lines().next().unwrap(), "minute_from,ngsim_kmh,sim_mean_kmh,sim_sd_kmh");
    let trows = csv_rows(&by_time);
    assert_eq!(trows.len(), 1, "120 s is one (partial) 5-minute window: {by_time}");
    assert!(trows[0][1..].iter().all(|x| x.parse::<f64>().unwrap().is_finite()) && trows[0][0] == "0");
    let lanes = std::fs::read_to_string(o.join("lane_density.csv")).unwrap();
    assert_eq!(lanes.lines().next().unwrap(), "ngsim_lane,target_vpkm,sim_mean,sim_sd,error_pct");
    let lrows = csv_rows(&lanes);
    assert_eq!(lrows.iter().map(|r| r[0].as_str()).collect::<Vec<_>>(), ["1", "2", "3", "4", "5", "678"]);
    let densities: Vec<f64> = lrows.iter().map(|r| r[2].parse().unwrap()).collect();
    assert!(densities[..5].iter().all(|&d| d > 0.0 && d < 200.0), "{lanes}");
    // The lanes together carry about what the edge data count over the section (all lanes).
    let total: f64 = densities.iter().sum();
    let dens: f64 = md.split("Mean density in the section: ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!((total - dens).abs() / dens < 0.25, "lanes {total} vs edges {dens} veh/km");
    for png in ["field.png", "speed_sixths.png"] {
        let bytes = std::fs::read(o.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    assert!(!o.join("runs").exists(), "run folders are cleaned up");
    assert!(std::fs::read_dir(o).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().ends_with(".tmp")));
}

#[test]
fn all_cases_write_the_cases_table_and_resume() {
    let out = tempfile::tempdir().unwrap();
    let o = out.path().join("cases");
    let world_file = us101_world_file();
    let args = ["--world", world_file.to_str().unwrap(), "--out", o.to_str().unwrap(), "--seeds", "1", "--duration-s", "60", "--all-cases"];
    let r = calibrate(&args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let w = world();
    let text = std::fs::read_to_string(o.join("cases.csv")).unwrap();
    assert_eq!(text.lines().next().unwrap(), "case,vc,style,ego_region_speed_kmh,congested_share");
    let rows = csv_rows(&text);
    assert_eq!(rows.iter().map(|r| r[0].clone()).collect::<Vec<_>>(), w.spec.cases.iter().map(|c| c.name.clone()).collect::<Vec<_>>());
    for (r, case) in rows.iter().zip(&w.spec.cases) {
        assert_eq!(r[1].parse::<f64>().unwrap(), case.vc);
        assert!(case.mix.contains_key(r[2].split(' ').next().unwrap()), "{r:?}");
        let speed: f64 = r[3].parse().unwrap();
        let share: f64 = r[4].parse().unwrap();
        assert!(speed > 1.0 && speed < 130.0 && (0.0..=1.0).contains(&share), "{r:?}");
        assert!(o.join(&case.name).join("calibration.csv").exists());
    }
    let md = std::fs::read_to_string(o.join("cases.md")).unwrap();
    assert!(md.contains("| Case | v/c | Style |") && md.contains("goal <= 0.75"), "{md}");
    assert_eq!(&std::fs::read(o.join("speed_sixths.png")).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    // A second run finds every case's outputs and skips them: the same table, no SUMO run.
    let r2 = calibrate(&args);
    let err = String::from_utf8_lossy(&r2.stderr);
    assert!(r2.status.success() && err.matches("skipped").count() == w.spec.cases.len(), "{err}");
    assert_eq!(std::fs::read_to_string(o.join("cases.csv")).unwrap(), text);
}

#[test]
fn calibrate_rejects_bad_input_and_writes_nothing() {
    let out = tempfile::tempdir().unwrap();
    let check = |world: &Path, extra: &[&str], needle: &str| {
        let o = out.path().join(format!("o{}", needle.len()));
        let mut args = vec!["--world", world.to_str().unwrap(), "--out", o.to_str().unwrap(), "--seeds", "1", "--duration-s", "60"];
        args.extend_from_slice(extra);
        let r = calibrate(&args);
        let err = String::from_utf8_lossy(&r.stderr).to_string();
        assert!(!r.status.success(), "should fail: {needle}");
        assert!(err.contains(needle), "expected `{needle}` in: {err}");
        assert!(!o.join("calibration.csv").exists() && !o.join("calibration.md").exists());
    };
    let (_d1, missing_targets) = edited_world(|t| t.replace("calibration_targets.toml", "no_targets.toml"));
    check(&missing_targets, &[], "no_targets.toml");
    let (_d2, neg) = edited_world(|t| with_value(&t, "main_main", "-1.0"));
    check(&neg, &[], "demand.od_vph.main_main");
    check(&us101_world_file(), &["--case", "case9"], "no case named `case9`");
    check(&us101_world_file(), &["--duration-s", "0"], "--duration-s");
    check(Path::new("/nonexistent/world.toml"), &[], "/nonexistent/world.toml");
    let (_d3, bad_style) = edited_world(|t| t.replacen("mix = { aggressive = 1.0 }", "mix = { calm = 1.0 }", 2));
    check(&bad_style, &[], "unknown style `calm`");
}

#[test]
fn search_logs_resumes_and_writes_the_calibrated_file() {
    // A copy of the scenarios so the shipped calibrated file is untouched.
    let (dir, world) = edited_world(|t| t);
    let calibrated = world.with_file_name("us101_calibrated.toml");
    let _ = std::fs::remove_file(&calibrated);
    let w0 = World::load(&world).unwrap();
    let out = dir.path().join("out");
    let args =
        ["--world", world.to_str().unwrap(), "--out", out.to_str().unwrap(), "--seeds", "1", "--duration-s", "60", "--search", "--max-iters", "1"];
    let r = calibrate(&args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let log = std::fs::read_to_string(out.join("search/evaluations.jsonl")).unwrap();
    let n = log.lines().count();
    assert!(n > w0.spec.search.as_ref().map_or(0, |s| s.params.len()), "an n-parameter simplex needs n + 1 evaluations, got {n}");
    let cal = std::fs::read_to_string(&calibrated).expect("the best parameters are written");
    assert!(cal.contains("[style_means.aggressive]") && cal.contains("tau") && cal.contains("boundary_speed_scale"), "{cal}");
    // The written overrides are applied by the world loader.
    let w = World::load(&world).unwrap();
    assert!(w.calibrated_applied);
    // Resuming replays the log: no new evaluation, same result.
    let r2 = calibrate(&args);
    let stdout = String::from_utf8_lossy(&r2.stdout);
    assert!(r2.status.success() && stdout.contains("(0 new evaluations"), "{stdout}");
    assert_eq!(std::fs::read_to_string(out.join("search/evaluations.jsonl")).unwrap().lines().count(), n);
    // A log written under the Table-7 objective (no version) is refused, not replayed.
    let old = dir.path().join("old");
    std::fs::create_dir_all(old.join("search")).unwrap();
    std::fs::write(old.join("search/evaluations.jsonl"), "{\"theta\":[1.0],\"objective\":0.5,\"means\":{},\"error_pct\":{}}\n").unwrap();
    let mut old_args = args.to_vec();
    old_args[3] = old.to_str().unwrap();
    let r3 = calibrate(&old_args);
    let err = String::from_utf8_lossy(&r3.stderr);
    assert!(!r3.status.success() && err.contains("evaluations.jsonl") && err.contains("objective version 0"), "{err}");
}
