//! Issue 29: a v/c x aggressive-share grid end to end with the real binary and real SUMO: the
//! cells generated, run, resumed, reported as a matrix, and replayed; bad grids named.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use mpcformer::sweep::read_rows;

const BIN: &str = env!("CARGO_BIN_EXE_mpcformer");

/// The shipped scenario with a 60 s warm-up and a 25 s time limit, in `dir`.
fn short_scenario(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let world = root.join("scenarios/us101_world.toml");
    let text = std::fs::read_to_string(root.join("scenarios/offramp.toml"))
        .unwrap()
        .replace("world = \"us101_world.toml\"", &format!("world = \"{}\"", world.display()))
        .replace("warmup_s = 180.0", "warmup_s = 60.0")
        .replace("time_limit_s = 90.0", "time_limit_s = 25.0");
    let f = dir.join("short.toml");
    std::fs::write(&f, text).unwrap();
    f
}

fn run(args: &[&str], paths: &[(&str, &Path)]) -> Output {
    let mut c = Command::new(BIN);
    c.env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap()).args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    for (flag, p) in paths {
        if flag.is_empty() {
            c.arg(p);
        } else {
            c.arg(flag).arg(p);
        }
    }
    c.output().unwrap()
}

/// `mpcformer sweep SCENARIO --out OUT` with the 2 x 2 grid and `extra`.
fn grid_sweep(scenario: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["sweep", "--planner", "pas", "--vc", "0.6,0.4", "--aggressive-share", "0,1", "--episodes", "1", "--workers", "2"];
    args.extend_from_slice(extra);
    run(&args, &[("", scenario), ("--out", out)])
}

#[test]
fn a_grid_runs_its_cells_resumes_and_reports_a_matrix() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("out");
    let first = grid_sweep(&sc, &out, &[]);
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{err}");
    let rows = read_rows(&out.join("episodes.jsonl")).unwrap();
    let cases: BTreeSet<&str> = rows.iter().map(|r| r.case.as_str()).collect();
    assert_eq!(cases, BTreeSet::from(["vc0.40_agg0.00", "vc0.40_agg1.00", "vc0.60_agg0.00", "vc0.60_agg1.00"]));
    for r in &rows {
        let expected = (if r.case.starts_with("vc0.40") { 0.4 } else { 0.6 }, if r.case.ends_with("agg1.00") { 1.0 } else { 0.0 });
        assert_eq!((r.vc, r.aggressive_share), (expected.0, Some(expected.1)), "{}", r.case);
        assert!(r.is_ok(), "{r:?}");
    }
    let configs: BTreeSet<&str> = rows.iter().filter_map(|r| r.config.as_deref()).collect();
    assert_eq!(configs.len(), 4, "every cell has its own fingerprint");
    let seeds: BTreeSet<u64> = rows.iter().map(|r| r.seed).collect();
    assert_eq!(seeds.len(), 4, "every cell has its own seeds");

    // The same command again resumes: nothing to run.
    let again = grid_sweep(&sc, &out, &[]);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success() && err.contains("4 episodes planned, 4 already done, 0 run now"), "{err}");
    assert_eq!(read_rows(&out.join("episodes.jsonl")).unwrap().len(), 4);

    let report = run(&["report"], &[("", &out)]);
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    let csv = std::fs::read_to_string(out.join("matrix.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], mpcformer::report::matrix::MATRIX_COLUMNS);
    assert_eq!(lines.len(), 1 + 4, "4 cells x 1 planner: {csv}");
    assert!(lines[1].starts_with("0.4,0,pas,1,") && lines[4].starts_with("0.6,1,pas,1,"), "{csv}");
    for f in ["matrix_success_pas.png", "matrix_collision_pas.png", "matrix_speed_pas.png", "matrix.md", "table9.csv"] {
        assert!(out.join(f).metadata().unwrap().len() > 100, "{f}");
    }
    assert!(!out.join("matrix_diff_success_pas_vs_pas.png").exists());

    // A grid cell replays from its row alone (no grid flags), to the same outcome.
    let replay = run(&["replay", "--case", "vc0.60_agg1.00", "--planner", "pas", "--episode", "0"], &[("", &sc), ("--from", &out)]);
    assert!(
        replay.status.success(),
        "replay differs from the sweep: {}{}",
        String::from_utf8_lossy(&replay.stdout),
        String::from_utf8_lossy(&replay.stderr)
    );
}

#[test]
fn bad_grids_are_refused_before_anything_runs() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("out");
    let refused = |extra: &[&str]| {
        let mut args = vec!["sweep", "--planner", "pas"];
        args.extend_from_slice(extra);
        let o = run(&args, &[("", &sc), ("--out", &out)]);
        assert!(!o.status.success(), "{extra:?} was accepted");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = refused(&["--vc", "0.4,2.5", "--aggressive-share", "0,1"]);
    assert!(e.contains("--vc `0.4,2.5`: v/c 2.5 is outside (0, 2]"), "{e}");
    let e = refused(&["--vc", "0.4", "--aggressive-share", "-0.5"]);
    assert!(e.contains("aggressive share -0.5 is outside [0, 1]"), "{e}");
    let e = refused(&["--vc", "0.2:1.0:0.3", "--aggressive-share", "1"]);
    assert!(e.contains("not the start 0.2 plus a whole number of steps"), "{e}");
    let e = refused(&["--vc", "0.4,,0.6", "--aggressive-share", "1"]);
    assert!(e.contains("an empty value"), "{e}");
    let e = refused(&["--vc", "0.4", "--aggressive-share", "1", "--case", "case1"]);
    assert!(e.contains("cannot be used with") && e.contains("--case"), "{e}");
    let e = refused(&["--vc", "0.4"]);
    assert!(e.contains("--aggressive-share"), "{e}");
    assert!(!out.join("episodes.jsonl").exists(), "nothing written on bad input");
}
