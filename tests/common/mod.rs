//! Helpers shared by the integration tests: small real networks and real SUMO processes.
#![allow(dead_code)]

use mpcformer::bench::straight_road::{BuiltScenario, StraightRoad};
use mpcformer::traci::{launch, Client, LaunchOptions};

/// Builds a straight road into a fresh temporary directory.
pub fn build(road: &StraightRoad) -> (tempfile::TempDir, BuiltScenario) {
    let dir = tempfile::tempdir().unwrap();
    let built = road.build(dir.path()).expect("netconvert must build the test road");
    (dir, built)
}

/// A road with no background flow.
pub fn empty_road(lanes: u32, length_m: f64) -> StraightRoad {
    StraightRoad { lanes, length_m, speed_limit: 30.0, flow_veh_h: 0.0, flow_end_s: 0.0 }
}

/// Starts real SUMO on `built` with extra arguments.
pub fn start(built: &BuiltScenario, seed: u64, extra: &[&str]) -> Client {
    let mut args = built.sumo_args(seed);
    args.extend(extra.iter().map(|s| s.to_string()));
    launch(&LaunchOptions::new(args).unwrap()).expect("SUMO must start")
}

/// SUMO processes of this machine whose parent is `parent` (not zombies).
pub fn sumo_children(parent: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        let Some((name, rest)) = stat.split_once(") ") else { continue };
        let ppid: u32 = rest.split_whitespace().nth(1).and_then(|p| p.parse().ok()).unwrap_or(0);
        if ppid == parent && name.ends_with("(sumo") && !rest.starts_with('Z') {
            out.push(pid);
        }
    }
    out
}

/// The NGSIM excerpts committed for the tests, laid out like the shared folder
/// (`tests/fixtures/shared/ngsim`, cut by `scripts/ngsim_fixtures`): `MPCFORMER_SHARED` for a
/// command that should run on them.
pub fn fixture_shared() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/shared")
}

/// The full NGSIM folder (`$MPCFORMER_SHARED/ngsim`, else `../shared/ngsim`) when it holds
/// `file`; otherwise None, after printing (visibly) that the full-data test `test` has nothing to check
/// and which always-run test covers the excerpt instead.
pub fn full_ngsim(file: &str, test: &str, fixture_test: &str) -> Option<std::path::PathBuf> {
    let dir = mpcformer::tools::shared_ngsim_dir();
    if dir.join(file).exists() {
        Some(dir)
    } else {
        // Straight to stderr, past the test harness's capture, so a run shows it.
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stderr(),
            "{test}: the full NGSIM material is not here ({} is absent): only the excerpt was checked, by {fixture_test}; scripts/get_ngsim fetches it",
            dir.join(file).display()
        );
        None
    }
}
