//! `mpcformer record` never deletes what it did not create: names from the world file are
//! checked at load, run folders live in OUT/runs and must be new.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped world with absolute paths, written into `dir`, with `edit` applied.
fn world_copy(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let scen = repo().join("scenarios");
    let text = std::fs::read_to_string(scen.join("us101_world.toml")).unwrap();
    let text = text
        .replace("corridor = \"", &format!("corridor = \"{}/", scen.display()))
        .replace("calibration_targets = \"", &format!("calibration_targets = \"{}/", scen.display()))
        .replace("calibrated = \"", &format!("calibrated = \"{}/", scen.display()))
        .replace("speed_file = \"", &format!("speed_file = \"{}/", scen.display()));
    let f = dir.join("world.toml");
    std::fs::write(&f, edit(text)).unwrap();
    f
}

fn record(world: &Path, out: &Path, case: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mpcformer"))
        .args(["record", "--seeds", "1", "--duration-s", "2", "--warmup-s", "1", "--cases", case])
        .arg("--world")
        .arg(world)
        .arg("--out")
        .arg(out)
        .env("MPCFORMER_VENV", repo().join(".venv"))
        .output()
        .unwrap()
}

/// The reproduction of issue 15: a case named `../../victim` made `record` remove the
/// sibling folder `victim_seed1` of --out. Now the world file is refused at load.
#[test]
fn a_case_name_with_path_separators_is_refused_and_deletes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let world = world_copy(d.path(), |t| t.replacen("name = \"case1\"", "name = \"../../victim\"", 1));
    let victim = d.path().join("victim_seed1");
    std::fs::create_dir(&victim).unwrap();
    std::fs::write(victim.join("data.txt"), "precious").unwrap();
    let out = record(&world, &d.path().join("out"), "../../victim");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("cases[0] (../../victim).name") && stderr.contains("case names are used in file names"), "{stderr}");
    assert_eq!(std::fs::read_to_string(victim.join("data.txt")).unwrap(), "precious");

    let e = mpcformer::traffic::World::load(&world_copy(d.path(), |t| {
        t + "\n[styles.\"../x\"]\ntypes = 1\ncar_follow_model = \"Krauss\"\nlane_change_model = \"LC2013\"\n[styles.\"../x\".params]\n"
    }))
    .unwrap_err();
    assert!(e.to_string().contains("style names are used in file names"), "{e}");
}

/// A run folder that exists before the run is not reused and not removed.
#[test]
fn an_existing_run_folder_is_left_alone() {
    let d = tempfile::tempdir().unwrap();
    let world = world_copy(d.path(), |t| t);
    let out = d.path().join("out");
    let mine = out.join("runs").join("case1_seed1");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "mine").unwrap();
    let res = record(&world, &out, "case1");
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(!res.status.success());
    assert!(stderr.contains("it must not exist yet"), "{stderr}");
    assert_eq!(std::fs::read_to_string(mine.join("notes.txt")).unwrap(), "mine");
}

/// From a directory outside the project, with the default world (found through the project
/// root) and a relative --out: it records (the boundary file SUMO is given was once relative to
/// the caller's directory while SUMO runs in the run folder: "boundary.add.xml is not
/// accessible"; the default world was looked up in the working directory only).
#[test]
fn a_relative_out_directory_and_the_default_world_work_from_elsewhere() {
    let d = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mpcformer"))
        .current_dir(d.path())
        .args(["record", "--seeds", "1", "--duration-s", "15", "--warmup-s", "60", "--cases", "case1", "--out", "rel_out"])
        .env("MPCFORMER_ROOT", repo())
        .env("MPCFORMER_VENV", repo().join(".venv"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("wrote") || String::from_utf8_lossy(&out.stdout).contains("wrote"), "{stderr}");
    assert!(std::fs::read_dir(d.path().join("rel_out")).unwrap().next().is_some(), "the dataset is in rel_out");
}

/// A recording ended by SIGTERM while its plain SUMO runs (no TraCI) kills that SUMO and
/// removes its run folder: the plain runs of recording and calibration are bound to the
/// process like TraCI's (`cleanup::spawn_bound_to_process`), not left to run to their end.
#[test]
fn a_recording_ended_by_sigterm_leaves_no_sumo_behind() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mpcformer"))
        .args(["record", "--seeds", "1", "--duration-s", "3000", "--cases", "case1", "--jobs", "1"])
        .arg("--out")
        .arg(&out)
        .env("MPCFORMER_VENV", repo().join(".venv"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let t0 = std::time::Instant::now();
    let mut sumo = Vec::new();
    while sumo.is_empty() && t0.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(50));
        sumo = common::sumo_children(pid);
    }
    assert!(!sumo.is_empty(), "the recording runs SUMO");
    // Past SUMO's start-up messages: a SUMO that no longer writes to its (closed) pipes would
    // otherwise die of SIGPIPE by itself and hide an unbound process.
    std::thread::sleep(std::time::Duration::from_secs(3));
    assert!(sumo.iter().all(|s| std::fs::metadata(format!("/proc/{s}")).is_ok()), "SUMO still runs before the interrupt");
    // SAFETY: kill(2) on the child this test spawned and has not reaped.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGTERM) }, 0);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(143));
    std::thread::sleep(std::time::Duration::from_millis(300));
    for s in sumo {
        let alive = std::fs::read_to_string(format!("/proc/{s}/stat")).is_ok_and(|st| !st.contains(") Z "));
        assert!(!alive, "SUMO {s} of the interrupted recording survived");
    }
}
