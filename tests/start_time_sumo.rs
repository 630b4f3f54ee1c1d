//! Issue 28, item 2: the ego starts at a time of the world's timeline drawn from its seed
//! (`episode.start_time`), after the pre-roll `episode.warmup_s`, on the real US-101 world with
//! real SUMO: the same seed gives the same start and the same episode (from a warm state or
//! without one), different seeds start at different times, and the downstream boundary SUMO
//! runs at the start is the timeline's value at that time.

use std::path::{Path, PathBuf};

use mpcformer::episode::{offramp_scenario_file, EpisodeRunner, OffRampScenario, WarmStates};
use mpcformer::planner::PasPlanner;
use mpcformer::traci::{launch, LaunchOptions};

/// The shipped scenario with `start_time` set to `setting` (a copy in `dir`).
fn scenario_with_start(dir: &Path, setting: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(offramp_scenario_file()).unwrap();
    let line = text.lines().find(|l| l.starts_with("start_time")).expect("the shipped scenario draws its start").to_string();
    let text = text
        .replace("world = \"us101_world.toml\"", &format!("world = \"{}\"", root.join("scenarios/us101_world.toml").display()))
        .replace(&line, setting);
    let file = dir.join("offramp.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// The speed the downstream sign shows at `timeline_s` (m/s): the measured series' last value
/// at or before it, scaled and floored as the world says.
fn boundary_speed_at(sc: &OffRampScenario, timeline_s: f64) -> f64 {
    let b = sc.world.spec.boundary.as_ref().expect("the NGSIM world has a boundary");
    let &(_, v) = sc.world.boundary_series.iter().rev().find(|(t, _)| *t <= timeline_s).expect("the start is on the timeline");
    (v * b.speed_scale).max(b.min_speed_mps)
}

#[test]
fn the_ego_starts_at_its_seeds_time_on_the_timeline_and_the_same_seed_gives_the_same_episode() {
    let dir = tempfile::tempdir().unwrap();
    // A part of the timeline, so that the warm-ups stay short enough for a test.
    let sc = OffRampScenario::load(&scenario_with_start(dir.path(), "start_time = { from_s = 200.0, to_s = 900.0 }")).unwrap();
    let ep = sc.spec.episode;
    let (a, b) = (sc.episode_start(1), sc.episode_start(2));
    assert_ne!(a.timeline_s, b.timeline_s, "seeds 1 and 2 start at different times");
    for st in [a, b] {
        assert!((200.0..=900.0).contains(&st.timeline_s), "{st:?}");
        assert_eq!(st.warmup_s, ep.warmup_s + st.timeline_s, "the pre-roll, then the timeline up to the start");
    }
    let work = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let mut runner = EpisodeRunner::new(&sc, work.path());
    runner.record_trace = true;
    let mut pas = PasPlanner::default();
    let case = "case2";
    for (seed, start) in [(1, a), (2, b)] {
        runner.warm_states = None;
        let t0 = std::time::Instant::now();
        let cold = runner.run(case, seed, &mut pas).unwrap();
        let cold_s = t0.elapsed().as_secs_f64();
        runner.warm_states = Some(WarmStates::new(cache.path()));
        let computed = runner.run(case, seed, &mut pas).unwrap();
        let t0 = std::time::Instant::now();
        let cached = runner.run(case, seed, &mut pas).unwrap();
        eprintln!(
            "{case} seed {seed}: start {} s on the timeline, warm-up {} s; {} after {:.1} s; wall {cold_s:.1} s without warm states, {:.1} s from the cache",
            start.timeline_s,
            start.warmup_s,
            cold.metrics.outcome.name(),
            cold.metrics.duration_s,
            t0.elapsed().as_secs_f64()
        );
        // The ego is inserted once the warm-up ends, within the insertion wait.
        let inserted = cold.trace.first().expect("a trace").time_s;
        assert!(inserted >= start.warmup_s && inserted <= start.warmup_s + ep.insert_timeout_s + 1.0, "inserted at {inserted} s: {start:?}");
        // Same seed, same episode: without warm states, saving its state and loading it.
        assert_eq!(format!("{:?}", cold.metrics), format!("{:?}", computed.metrics), "seed {seed}: the same traffic with or without warm states");
        assert_eq!(format!("{:?}", computed.metrics), format!("{:?}", cached.metrics), "seed {seed}: the cache is not a source of truth");
        assert_eq!(cold.trace.first().map(|s| s.time_s), cached.trace.first().map(|s| s.time_s));
        // The state SUMO starts the episode from stands at the start's time of the timeline:
        // the downstream sign shows the timeline's value there.
        let args = runner.sumo_alone_args(case, seed, 1.0).unwrap();
        let mut sumo = launch(&LaunchOptions::with_binary(mpcformer::tools::sumo_binary().unwrap(), args)).unwrap();
        sumo.step().unwrap();
        let time = sumo.time().unwrap();
        let shown = sumo.lane_max_speed("down_0").unwrap();
        let _ = sumo.close();
        let want = boundary_speed_at(&sc, start.timeline_s + (time - start.warmup_s));
        assert!((time - start.warmup_s - 0.1).abs() < 1e-6, "the state is saved at the warm-up's end: {time} s");
        assert!(
            (shown - want).abs() < 1e-3,
            "seed {seed}: the sign shows {shown} m/s at the start, the timeline {want} m/s at {} s",
            start.timeline_s
        );
    }
    let states =
        std::fs::read_dir(cache.path()).unwrap().filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".state.xml.gz")).count();
    assert_eq!(states, 2, "one warm state per (case, seed), keyed by its start");
    runner.close();
}

/// One SUMO for episodes that start at different times: an episode loaded from its warm state
/// after one that started later in the same SUMO starts at its own time and is the episode a
/// fresh SUMO gives. (SUMO ran such a load on to the later episode's start before it answered,
/// then ignored one-step commands up to there: the ego was never inserted, `NoRoomForEgo`.)
#[test]
fn an_episode_after_one_that_started_later_in_the_same_sumo_is_a_fresh_sumos_episode() {
    let dir = tempfile::tempdir().unwrap();
    let sc = OffRampScenario::load(&scenario_with_start(dir.path(), "start_time = { from_s = 200.0, to_s = 900.0 }")).unwrap();
    let ep = sc.spec.episode;
    let case = "case2";
    let (later, earlier) = if sc.episode_start(1).timeline_s > sc.episode_start(2).timeline_s { (1, 2) } else { (2, 1) };
    let start = sc.episode_start(earlier);
    assert!(sc.episode_start(later).warmup_s > start.warmup_s + 10.0);
    let cache = tempfile::tempdir().unwrap();
    let work = tempfile::tempdir().unwrap();
    let mut shared = EpisodeRunner::new(&sc, work.path());
    shared.warm_states = Some(WarmStates::new(cache.path()));
    shared.record_trace = true;
    // The states saved first: saving a missing one after a load takes a new SUMO.
    for seed in [later, earlier] {
        shared.reset(case, seed).unwrap();
    }
    let mut pas = PasPlanner::default();
    shared.run(case, later, &mut pas).unwrap();
    let pid = shared.sumo_pid();
    let reused = shared.run(case, earlier, &mut pas).unwrap();
    assert_eq!(shared.sumo_pid(), pid, "the episode ran in the SUMO of the one before it");
    shared.close();
    let inserted = reused.trace.first().expect("a trace").time_s;
    assert!(inserted >= start.warmup_s && inserted <= start.warmup_s + ep.insert_timeout_s + 1.0, "inserted at {inserted} s: {start:?}");
    let work = tempfile::tempdir().unwrap();
    let mut fresh = EpisodeRunner::new(&sc, work.path());
    fresh.warm_states = Some(WarmStates::new(cache.path()));
    fresh.record_trace = true;
    let want = fresh.run(case, earlier, &mut PasPlanner::default()).unwrap();
    fresh.close();
    assert_eq!(format!("{:?}", reused.metrics), format!("{:?}", want.metrics));
    let times =
        |r: &mpcformer::episode::EpisodeResult| -> Vec<(f64, String)> { r.trace.iter().map(|t| (t.time_s, format!("{:?}", t.ego))).collect() };
    assert_eq!(times(&reused), times(&want), "the same ego trace at the same times");
}

/// A start on the timeline is a scenario option: absent, the fixed warm-up (the ego `warmup_s`
/// after the empty road); bad values are refused at load naming the file and the field.
#[test]
fn bad_start_times_are_refused_naming_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    for (setting, field) in [
        ("start_time = { from_s = -1.0, to_s = 10.0 }", "episode.start_time.from_s"),
        ("start_time = { from_s = 0.0, to_s = inf }", "episode.start_time.to_s"),
        ("start_time = { from_s = 0.0, to_s = 2700.0 }", "episode.start_time.to_s"),
    ] {
        let file = scenario_with_start(dir.path(), setting);
        let e = OffRampScenario::load(&file).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: field `{field}`", file.display())), "{setting}: {e}");
    }
    let fixed = OffRampScenario::load(&scenario_with_start(dir.path(), "")).unwrap();
    let st = fixed.episode_start(3);
    assert_eq!((st.warmup_s, st.timeline_preroll_s), (fixed.spec.episode.warmup_s, None));
}
