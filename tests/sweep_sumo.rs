//! The sweep end to end with the real binary and real SUMO: resume after SIGKILL, shards and
//! merge, a SUMO killed mid-episode, and bad input named clearly.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mpcformer::sweep::read_rows;

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_mpcformer");

/// A short version of the shipped scenario (shorter warm-up and time limit) in `dir`.
fn short_scenario(dir: &Path) -> PathBuf {
    scenario_with_warmup(dir, 60.0)
}

/// The shipped scenario with a 25 s time limit and the given warm-up (s).
fn scenario_with_warmup(dir: &Path, warmup_s: f64) -> PathBuf {
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/us101_world.toml");
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/offramp.toml"))
        .unwrap()
        .replace("world = \"us101_world.toml\"", &format!("world = \"{}\"", world.display()))
        .replace("warmup_s = 180.0", &format!("warmup_s = {warmup_s:.1}"))
        .replace("time_limit_s = 90.0", "time_limit_s = 25.0");
    let f = dir.join("short.toml");
    std::fs::write(&f, text).unwrap();
    f
}

fn sweep(scenario: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
        .arg("sweep")
        .arg(scenario)
        .args(["--planner", "pas", "--case", "case1", "case4", "--episodes", "3", "--out"])
        .arg(out)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn rows_in(out: &Path) -> Vec<mpcformer::sweep::EpisodeRow> {
    let f = out.join("episodes.jsonl");
    if f.exists() {
        read_rows(&f).unwrap()
    } else {
        Vec::new()
    }
}

#[test]
fn a_sweep_killed_with_sigkill_resumes_and_records_every_episode_exactly_once() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("out");
    let mut child = sweep(&sc, &out, &["--workers", "2"]).spawn().unwrap();
    let t0 = Instant::now();
    while rows_in(&out).is_empty() && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = rows_in(&out).len();
    assert!((1..6).contains(&before), "killed after {before} of 6 episodes");
    let st = sweep(&sc, &out, &["--workers", "2"]).status().unwrap();
    assert!(st.success(), "{st}");
    let rows = rows_in(&out);
    let mut keys: Vec<_> = rows.iter().map(|r| r.key()).collect();
    keys.sort();
    let n = keys.len();
    keys.dedup();
    assert_eq!(keys.len(), n, "an episode appears twice");
    assert_eq!(n, 6);
    assert!(rows.iter().all(|r| r.is_ok()));
    // A third run has nothing left to do.
    let out3 = sweep(&sc, &out, &[]).output().unwrap();
    assert!(String::from_utf8_lossy(&out3.stderr).contains("6 already done"), "{}", String::from_utf8_lossy(&out3.stderr));
    assert_eq!(rows_in(&out).len(), 6);
}

/// SIGTERM (what a batch system sends before it kills) ends a sweep cleanly: its SUMO children
/// killed, its work folders gone, one line saying so, exit status 143, and every row written
/// before it intact, so the same command resumes.
#[test]
fn a_sweep_ended_by_sigterm_cleans_up_and_keeps_its_rows() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("out");
    let child = sweep(&sc, &out, &["--workers", "2"]).spawn().unwrap();
    let pid = child.id();
    let t0 = Instant::now();
    // Children of any of the sweep's threads (each worker thread starts its own SUMO).
    let children = || -> Vec<u32> {
        std::fs::read_dir(format!("/proc/{pid}/task"))
            .map(|tasks| {
                tasks
                    .flatten()
                    .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
                    .flat_map(|s| s.split_whitespace().filter_map(|p| p.parse().ok()).collect::<Vec<u32>>())
                    .collect()
            })
            .unwrap_or_default()
    };
    // Wait for a row and a running SUMO together: between two episodes a worker may have none.
    let mut sumo_children = Vec::new();
    while (rows_in(&out).is_empty() || sumo_children.is_empty()) && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
        sumo_children = children();
    }
    assert!(!rows_in(&out).is_empty() && !sumo_children.is_empty(), "the sweep runs SUMO while it writes rows");
    // SAFETY: kill(2) on the child this test spawned and has not reaped.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) }, 0);
    let done = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(143), "{stderr}");
    assert!(stderr.contains("interrupted by SIGTERM"), "{stderr}");
    let work = out.join(".work");
    let left: Vec<_> = std::fs::read_dir(&work).map(|r| r.flatten().map(|e| e.path()).collect()).unwrap_or_default();
    assert!(left.is_empty(), "work folders left behind: {left:?}");
    std::thread::sleep(Duration::from_millis(200));
    for c in sumo_children {
        let alive = std::fs::read_to_string(format!("/proc/{c}/stat")).is_ok_and(|s| !s.contains(") Z "));
        assert!(!alive, "SUMO child {c} survived the interrupted sweep");
    }
    let rows = rows_in(&out);
    assert!((1..6).contains(&rows.len()), "{} rows", rows.len());
    assert!(rows.iter().all(|r| r.is_ok()));
}

/// A sweep killed with SIGKILL while its SUMO has not yet accepted the connection (here a
/// "SUMO" that never listens) leaves no process behind: SUMO children die with the sweep.
#[test]
fn a_sumo_still_starting_dies_with_a_sigkilled_sweep() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("out");
    let pid_file = d.path().join("fake.pid");
    let fake = d.path().join("sumo");
    std::fs::write(
        &fake,
        format!("#!/bin/sh\n[ \"$1\" = --version ] && {{ echo 'Eclipse SUMO sumo v1_28_0'; exit 0; }}\necho $$ > {0}.tmp && mv {0}.tmp {0}\nexec sleep 300\n", pid_file.display()),
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let mut child = sweep(&sc, &out, &["--workers", "1", "--no-warm-states"]).env("MPCFORMER_SUMO", &fake).spawn().unwrap();
    let t0 = Instant::now();
    let fake_pid: i32 = loop {
        if let Ok(text) = std::fs::read_to_string(&pid_file) {
            break text.trim().parse().unwrap();
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the fake SUMO never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    let alive = || std::fs::read_to_string(format!("/proc/{fake_pid}/stat")).is_ok_and(|s| !s.contains(") Z "));
    let t1 = Instant::now();
    while alive() && t1.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let survived = alive();
    if survived {
        // SAFETY: kill(2) of the leftover fake, so the test leaves nothing behind either way.
        unsafe { libc::kill(fake_pid, libc::SIGKILL) };
    }
    assert!(!survived, "the SUMO child {fake_pid} outlived its SIGKILLed sweep");
}

#[test]
fn shards_merge_into_the_same_results_as_one_run() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let full = d.path().join("full");
    assert!(sweep(&sc, &full, &["--workers", "2"]).status().unwrap().success());
    let mut parts = Vec::new();
    for i in 0..2 {
        let o = d.path().join(format!("shard{i}"));
        assert!(sweep(&sc, &o, &["--workers", "1", "--shard", &format!("{i}/2")]).status().unwrap().success());
        assert_eq!(rows_in(&o).len(), 3);
        parts.push(o.join("episodes.jsonl"));
    }
    let merged = d.path().join("merged.jsonl");
    let st = Command::new(BIN).arg("merge").arg("--out").arg(&merged).args(&parts).status().unwrap();
    assert!(st.success());
    let strip = |mut rows: Vec<mpcformer::sweep::EpisodeRow>| {
        rows.sort_by_key(|r| r.key());
        rows.into_iter()
            .map(|mut r| {
                r.wall_s = 0.0;
                r.attempts = 0; // a retry after a failed start on a loaded machine changes no number
                                // Timings (and deadline cuts, which depend on them) are not results.
                if let Some(p) = r.planner_stats.as_mut() {
                    (p.ms_mean, p.ms_p50, p.ms_p90, p.ms_p99, p.ms_max) = (0.0, 0.0, 0.0, 0.0, 0.0);
                    p.deadline_cuts = 0;
                }
                serde_json::to_string(&r).unwrap()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(read_rows(&merged).unwrap()), strip(rows_in(&full)), "same seeds, same numbers, whatever the sharding");
    // Any episode replays from its saved seed to the same outcome (exit 0), with its trace.
    let trace = d.path().join("trace.csv");
    let st = Command::new(BIN)
        .env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
        .arg("replay")
        .arg(&sc)
        .arg("--from")
        .arg(&full)
        .args(["--case", "case4", "--planner", "pas", "--episode", "1", "--trace"])
        .arg(&trace)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "replay differs from the sweep: {st}");
    assert!(std::fs::read_to_string(&trace).unwrap().lines().count() > 10);
    // The report is rebuilt from the merged file alone.
    let rep = d.path().join("rep");
    std::fs::create_dir_all(&rep).unwrap();
    std::fs::copy(&merged, rep.join("episodes.jsonl")).unwrap();
    assert!(Command::new(BIN).arg("report").arg(&rep).stdout(Stdio::null()).status().unwrap().success());
    let t9 = std::fs::read_to_string(rep.join("table9.csv")).unwrap();
    assert_eq!(t9.lines().next().unwrap(), mpcformer::report::tables::TABLE9_COLUMNS);
    assert_eq!(t9.lines().count(), 3);
    for f in ["fig12_offramp_duration.png", "fig16_lane_change_distance.png", "table9.md", "metrics.csv"] {
        assert!(rep.join(f).metadata().unwrap().len() > 100, "{f}");
    }
}

#[test]
fn a_sumo_killed_mid_episode_is_retried_once_then_recorded_as_an_error_and_the_sweep_finishes() {
    let d = tempfile::tempdir().unwrap();
    // A long warm-up, so each kill lands inside an episode (its warm-up), not between two.
    let sc = scenario_with_warmup(d.path(), 400.0);
    let out = d.path().join("out");
    let mut child = sweep(&sc, &out, &["--workers", "1"]).spawn().unwrap();
    // Kill the first two SUMOs (the first episode and its retry) once each has run a moment.
    let mut killed = Vec::new();
    let t0 = Instant::now();
    while killed.len() < 2 && t0.elapsed() < Duration::from_secs(120) {
        for pid in common::sumo_children(child.id()) {
            if !killed.contains(&pid) {
                std::thread::sleep(Duration::from_millis(100));
                let _ = Command::new("kill").arg("-9").arg(pid.to_string()).status();
                killed.push(pid);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(2), "a partial sweep exits 2: {stderr}");
    let rows = rows_in(&out);
    assert_eq!(rows.len(), 6, "the sweep went on: {stderr}");
    let errors: Vec<_> = rows.iter().filter(|r| !r.is_ok()).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert_eq!(errors[0].attempts, 2);
    assert!(errors[0].error.as_deref().unwrap().contains("SUMO"), "{:?}", errors[0].error);
    assert!(stderr.contains("failed twice"), "{stderr}");
}

#[test]
fn unknown_planners_cases_and_malformed_scenarios_are_named() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("o");
    let run = |args: &[&str]| {
        let o = Command::new(BIN).env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap()).args(args).output().unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let s = sc.to_str().unwrap();
    let o = out.to_str().unwrap();
    let (code, err) = run(&["sweep", s, "--planner", "teleporter", "--out", o]);
    assert_eq!(code, Some(1));
    assert!(err.contains("unknown planner `teleporter`"), "{err}");
    let (code, err) = run(&["sweep", s, "--planner", "pas", "--case", "case7", "--out", o]);
    assert_eq!(code, Some(1));
    assert!(err.contains("unknown case `case7`"), "{err}");
    let bad = d.path().join("bad.toml");
    std::fs::write(&bad, "world = \"x\"\n[episode\n").unwrap();
    let (code, err) = run(&["sweep", bad.to_str().unwrap(), "--planner", "pas", "--out", o]);
    assert_eq!(code, Some(1));
    assert!(err.contains("bad.toml:2:"), "{err}");
    let (code, err) = run(&["sweep", s, "--planner", "pas", "--episodes", "0", "--out", o]);
    assert_eq!(code, Some(2), "clap's usage error");
    assert!(err.contains("--episodes") && err.contains("0 is not in 1.."), "{err}");
    assert!(!out.join("episodes.jsonl").exists(), "nothing written on bad input");
}

/// The shipped world with absolute paths and `edit` applied, in `dir`; and a short scenario on it.
fn scenario_on_world_copy(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let scen = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let text = std::fs::read_to_string(scen.join("us101_world.toml"))
        .unwrap()
        .replace("corridor = \"", &format!("corridor = \"{}/", scen.display()))
        .replace("calibration_targets = \"", &format!("calibration_targets = \"{}/", scen.display()))
        .replace("calibrated = \"", &format!("calibrated = \"{}/", scen.display()))
        .replace("speed_file = \"", &format!("speed_file = \"{}/", scen.display()));
    std::fs::write(dir.join("us101_world.toml"), edit(text)).unwrap();
    let sc = short_scenario(dir);
    let text = std::fs::read_to_string(&sc).unwrap();
    let shipped = scen.join("us101_world.toml");
    std::fs::write(&sc, text.replace(&shipped.display().to_string(), &dir.join("us101_world.toml").display().to_string())).unwrap();
    sc
}

/// Issue 15, reproduction 1: a changed base seed or a changed v/c used to be resumed into the
/// same results (nothing rerun, or 0.4 and 0.9 episodes under one row). Now refused, naming
/// what differs; --restart moves the old results aside.
#[test]
fn a_rerun_with_another_configuration_is_refused_with_the_difference_named() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario_on_world_copy(d.path(), |t| t);
    let out = d.path().join("out");
    let one = |sc: &Path, extra: &[&str]| {
        let o = Command::new(BIN)
            .env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
            .arg("sweep")
            .arg(sc)
            .args(["--planner", "pas", "--case", "case1", "--episodes", "1", "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (code, err) = one(&sc, &[]);
    assert_eq!(code, Some(0), "{err}");
    let (code, err) = one(&sc, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("1 already done"), "the same configuration resumes: {err}");
    let text = std::fs::read_to_string(&sc).unwrap();
    let base_seed_line = text.lines().find(|l| l.starts_with("base_seed")).unwrap().to_string();
    std::fs::write(&sc, text.replace(&base_seed_line, "base_seed = 987654")).unwrap();
    let (code, err) = one(&sc, &[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("holds results of another configuration") && err.contains("scenario file contents"), "{err}");
    assert!(err.contains("--restart"), "{err}");
    // Issue 28: the desired speed is part of the configuration: the limit (the shipped
    // setting) and a number are different results.
    let setting = text.lines().find(|l| l.starts_with("ego_desired_speed_mps")).unwrap().to_string();
    assert_eq!(setting, "ego_desired_speed_mps = \"limit\"");
    std::fs::write(&sc, text.replace(&setting, "ego_desired_speed_mps = 15.0")).unwrap();
    let (code, err) = one(&sc, &[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("holds results of another configuration") && err.contains("scenario file contents"), "{err}");
    assert!(err.contains("\"ego_desired_speed_mps\":\"limit\"") && err.contains("\"ego_desired_speed_mps\":15.0"), "the setting is named: {err}");
    std::fs::write(&sc, text).unwrap();
    let world = d.path().join("us101_world.toml");
    let w = std::fs::read_to_string(&world).unwrap();
    let at = w.find("name = \"case1\"").unwrap();
    let vc_at = at + w[at..].find("vc = ").unwrap();
    let vc_end = vc_at + w[vc_at..].find('\n').unwrap();
    std::fs::write(&world, format!("{}vc = 0.9{}", &w[..vc_at], &w[vc_end..])).unwrap();
    let (code, err) = one(&sc, &[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("case1 pas: resolved case parameters") && err.contains("\"vc\":0.9"), "{err}");
    let (code, err) = one(&sc, &["--restart"]);
    assert_eq!(code, Some(0), "{err}");
    let rows = rows_in(&out);
    assert_eq!(rows.len(), 1, "only the new configuration's row");
    assert_eq!(rows[0].vc, 0.9);
    let aside: Vec<_> =
        std::fs::read_dir(&out).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().starts_with("episodes.jsonl.replaced-")).collect();
    assert_eq!(aside.len(), 1, "the old results are kept aside");
}

/// Issue 15, reproduction 1b: two sweeps on one --out used to both run everything.
#[test]
fn a_second_sweep_on_a_directory_in_use_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario_with_warmup(d.path(), 400.0);
    let out = d.path().join("out");
    let mut first = sweep(&sc, &out, &["--workers", "1"]).spawn().unwrap();
    let t0 = Instant::now();
    while !out.join(".work").exists() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = sweep(&sc, &out, &["--workers", "1"]).output().unwrap();
    first.kill().unwrap();
    first.wait().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{err}");
    assert!(err.contains("in use by another sweep") && err.contains(&format!("pid {}", first.id())), "{err}");
    // The killed sweep's lock went with its process: the next sweep may start (and clears
    // the killed run's worker folder).
    assert!(out.join(".work").read_dir().unwrap().next().is_some(), "the killed run left its worker folder");
    let sc = short_scenario(d.path());
    let third = Command::new(BIN)
        .env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
        .arg("sweep")
        .arg(&sc)
        .args(["--planner", "pas", "--case", "case1", "--episodes", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(third.status.code(), Some(0), "{}", String::from_utf8_lossy(&third.stderr));
    assert!(!out.join(".work").exists(), "worker folders removed");
}

/// Issue 15, reproduction 2: a model that outputs NaN gave an ordinary-looking failure row and
/// exit 0. Now: an error row of kind planner with the cause, exit 2, the fallback share in
/// table9.md, and the sweep stops once the first episodes all fail the same way.
#[test]
fn a_model_that_outputs_nan_is_a_planner_failure_and_stops_the_sweep_early() {
    let d = tempfile::tempdir().unwrap();
    let sc = short_scenario(d.path());
    let out = d.path().join("out");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/test/nan.onnx");
    let o = Command::new(BIN)
        .env("MPCFORMER_VENV", mpcformer::tools::venv().unwrap())
        .arg("sweep")
        .arg(&sc)
        .args(["--planner", "mpcformer", "--case", "case1", "--episodes", "5", "--workers", "1", "--stop-after-same-cause", "2", "--report"])
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("stopped early: the first 2 episodes of planner mpcformer failed with the same cause"), "{err}");
    let rows = rows_in(&out);
    assert_eq!(rows.len(), 2, "stopped after 2 of 5: {err}");
    for r in &rows {
        assert!(!r.is_ok() && r.is_planner_failure(), "{r:?}");
        let e = r.error.as_deref().unwrap();
        assert!(e.contains("planning step 1: the social model failed") && e.contains("not finite (NaN)"), "{e}");
        let p = r.planner_stats.as_ref().expect("a planner failure keeps the planner's health");
        assert_eq!(p.fallbacks, p.plans);
    }
    let md = std::fs::read_to_string(out.join("table9.md")).unwrap();
    assert!(md.contains("mpcformer (0, 2 planner failed) |  |  |  | 100.0 |"), "{md}");
}
