//! The complete NGSIM scenes (`us101_scenes`): the loader on the committed excerpt (two whole
//! scenes, `tests/fixtures/shared/ngsim/us101_scenes`, always) and on the full material where
//! `$MPCFORMER_SHARED/ngsim` or `../shared/ngsim` holds it; malformed files named by file and
//! line; `record --ngsim` and `--ngsim-scenes` split by the same blocks of NGSIM's clock, so that
//! no test neighbour's future lies in a training window of either dataset; `eval-prediction` on the complete-scene test set with the
//! shipped model on ONNX Runtime; the scene dataset the Python loader's test reads.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mpcformer::cli::eval_prediction::{self, EvalPredictionArgs, SplitArg};
use mpcformer::dataset::record::{record_dataset, DatasetRequest};
use mpcformer::dataset::scenes::{read_scenes, vehicle_id_of_track, Scenes};
use mpcformer::dataset::{npy, Dataset};
use mpcformer::eval::prediction::{select, Split};
use mpcformer::eval::EvalError;
use mpcformer::scene::TH;
use mpcformer::traffic::us101_world_file;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn excerpt() -> PathBuf {
    common::fixture_shared().join("ngsim/us101_scenes")
}

/// The CommonRoad heading of every state of `dir`'s anchored scenes turned into the corridor
/// frame (psi = heading_cr + rot - pi/2: the fit's rotation, then the corridor's y to the left
/// of s), keyed by (scene, Vehicle_ID, step), with the speed.
fn commonroad_headings(dir: &Path) -> BTreeMap<(String, i64, i64), (f64, f64)> {
    let scenes = std::fs::read_to_string(dir.join("scenes.csv")).unwrap();
    let mut rot = BTreeMap::new();
    for line in scenes.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if let Ok(r) = f[9].parse::<f64>() {
            rot.insert(f[0].to_string(), r);
        }
    }
    let tracks = std::fs::read_to_string(dir.join("tracks.csv")).unwrap();
    let mut out = BTreeMap::new();
    for line in tracks.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let Some(r) = rot.get(f[0]) else { continue };
        let psi = f[6].parse::<f64>().unwrap() + r - std::f64::consts::FRAC_PI_2;
        let psi = (psi + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
        out.insert((f[0].to_string(), f[1].parse().unwrap(), f[2].parse().unwrap()), (psi, f[7].parse().unwrap()));
    }
    out
}

/// Every state of the anchored scenes lies on the carriageway, and the heading the recording
/// derives from the positions (the subset's rule) agrees with CommonRoad's own heading turned by
/// the fit: the local-metre mapping keeps the orientation (y to the left of s). Returns the
/// number of states compared.
fn check_on_the_corridor(dir: &Path, scenes: &Scenes) -> usize {
    let cr = commonroad_headings(dir);
    let mut diffs = Vec::new();
    for scene in &scenes.scenes {
        let rec = scene.recording();
        assert!((rec.step_s - 0.1).abs() < 1e-12);
        for (k, frame) in rec.frames.iter().enumerate() {
            for o in &frame.vehicles {
                // The carriageway, y = -5.6 .. 18.3 (auxiliary lane and ramps to lane 1's left
                // edge), give or take the rigid fit's error (up to 1.3 m in scene 10_1, whose three
                // leftmost vehicles have local_x down to -1.27 m).
                assert!(o.y > -5.6 && o.y < 19.7, "{}: lateral {} of {} outside the carriageway", scene.name, o.y, o.id);
                assert!(o.s > -10.0 && o.s < 700.0, "{}: s {} of {}", scene.name, o.s, o.id);
                assert!(o.v >= 0.0 && o.v < 40.0 && o.psi.abs() <= 0.3 && o.length_m > 2.0 && o.width_m > 1.0);
                let id = vehicle_id_of_track(&o.id).unwrap();
                let &(psi, v) = cr.get(&(scene.name.clone(), id, k as i64)).unwrap_or_else(|| panic!("{} {id} step {k}", scene.name));
                if v > 5.0 {
                    diffs.push((o.psi - psi).abs());
                }
            }
        }
    }
    assert!(!diffs.is_empty());
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    assert!(mean < 0.03, "mean |psi - CommonRoad heading| {mean} rad over {} states", diffs.len());
    diffs.len()
}

#[test]
fn the_excerpt_scenes_map_onto_the_corridor_frame() {
    let scenes = read_scenes(&excerpt()).unwrap();
    let names: Vec<&str> = scenes.scenes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["USA_US101-26_1_T-1", "USA_US101-29_1_T-1"]);
    assert!(scenes.left_out.is_empty());
    assert_eq!(scenes.scenes[0].rows.len() + scenes.scenes[1].rows.len(), 1591 + 1008);
    // The first state of vehicle 595 in scene 29_1: front-centre local (8.561, 259.459) m, 5.4864 m long.
    let rec = scenes.scenes[1].recording();
    let v = rec.frames[0].vehicles.iter().find(|o| o.id == "595").unwrap();
    assert!((v.s - (259.459 - 0.5 * 5.4864)).abs() < 1e-9 && (v.y - (18.3 - 8.561)).abs() < 1e-9, "{v:?}");
    assert!((v.length_m - 5.4864).abs() < 1e-12 && (v.width_m - 2.1031).abs() < 1e-12 && (v.v - 15.6454).abs() < 1e-12);
    assert_eq!(rec.frames.len(), 49);
    assert!(check_on_the_corridor(&excerpt(), &scenes) > 1500);
}

#[test]
fn the_full_scenes_map_onto_the_corridor_frame() {
    let Some(ngsim) = common::full_ngsim(
        "us101_scenes/tracks.csv",
        "the_full_scenes_map_onto_the_corridor_frame",
        "the_excerpt_scenes_map_onto_the_corridor_frame",
    ) else {
        return;
    };
    let dir = ngsim.join("us101_scenes");
    let scenes = read_scenes(&dir).unwrap();
    // 51 scenes, 27 anchored to the subset (README of the shared folder).
    assert_eq!((scenes.scenes.len(), scenes.left_out.len()), (27, 24));
    assert!(check_on_the_corridor(&dir, &scenes) > 40_000);
}

/// Writes `files` (name -> text) into a fresh folder under `base` and returns the loader's error.
fn error_of(base: &Path, name: &str, scenes: &str, tracks: &str) -> String {
    let dir = base.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("scenes.csv"), scenes).unwrap();
    std::fs::write(dir.join("tracks.csv"), tracks).unwrap();
    format!("{:#}", anyhow::Error::from(read_scenes(&dir).unwrap_err()))
}

#[test]
fn malformed_scene_files_are_named_by_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let scenes = "scene,aliases,n_vehicles,n_steps,duration_s,full_length_tracks,n_lanelets,t0_global_time_ms,t0_s_after_first_frame_0750,rot_rad,tx,ty,fit_points,fit_vehicles,fit_mean_residual_m\n\
                  A,A,1,2,0.1,1,3,0,0,0,0,0,2,2,0.1\nB,B,1,2,0.1,1,3,0,0,,,,,,\n";
    let head = "scene,ngsim_vehicle_id,step,t_s,x_cr_m,y_cr_m,heading_cr_rad,v_mps,a_mps2,length_m,width_m,local_x_m_est,local_y_m_est\n";
    let good = "A,7,0,0.0,0,0,0,10,0,4.5,1.8,5.5,100\nA,7,1,0.1,1,0,0,10,0,4.5,1.8,5.5,101\nB,8,0,0.0,0,0,0,10,0,4.5,1.8,,\n";
    let ok = tmp.path().join("ok");
    std::fs::create_dir_all(&ok).unwrap();
    std::fs::write(ok.join("scenes.csv"), scenes).unwrap();
    std::fs::write(ok.join("tracks.csv"), format!("{head}{good}")).unwrap();
    let read = read_scenes(&ok).unwrap();
    assert_eq!((read.scenes.len(), read.left_out.clone()), (1, vec!["B".to_string()]), "B is not anchored: left out");

    let e = error_of(tmp.path(), "nan", scenes, &format!("{head}A,7,0,0.0,0,0,0,fast,0,4.5,1.8,5.5,100\n"));
    assert!(e.contains("nan/tracks.csv:2") && e.contains("column 8 (`v_mps`): `fast` is not a number"), "{e}");
    let e = error_of(tmp.path(), "unlisted", scenes, &format!("{head}{good}C,7,0,0.0,0,0,0,10,0,4.5,1.8,5.5,100\n"));
    assert!(e.contains("unlisted/tracks.csv:5") && e.contains("scene `C` is not in"), "{e}");
    let e = error_of(tmp.path(), "unanchored_state", scenes, &format!("{head}A,7,0,0.0,0,0,0,10,0,4.5,1.8,,\n"));
    assert!(e.contains("unanchored_state/tracks.csv:2") && e.contains("anchored but this state has no local_x_m_est"), "{e}");
    let e = error_of(tmp.path(), "twice", scenes, &format!("{head}{good}A,7,1,0.1,1,0,0,10,0,4.5,1.8,5.5,101\n"));
    assert!(e.contains("twice/tracks.csv:5") && e.contains("vehicle 7 at step 1 of scene `A` given twice"), "{e}");
    let e = error_of(tmp.path(), "column", scenes, "scene,ngsim_vehicle_id,step\nA,7,0\n");
    assert!(e.contains("column/tracks.csv:1") && e.contains("no column `v_mps`"), "{e}");
    let e = error_of(tmp.path(), "short", scenes, &format!("{head}A,7,0,0.0,0,0,0,10\n"));
    assert!(e.contains("short/tracks.csv:2") && e.contains("missing column 12 (`local_x_m_est`)"), "{e}");
    let e = error_of(tmp.path(), "fit", "scene,fit_vehicles,t0_global_time_ms\nA,two,0\n", head);
    assert!(e.contains("fit/scenes.csv:2") && e.contains("`two` is not a count"), "{e}");
    let e = error_of(tmp.path(), "start", "scene,fit_vehicles,t0_global_time_ms\nA,2,\n", head);
    assert!(e.contains("start/scenes.csv:2") && e.contains("`` is not a Global_Time in ms"), "{e}");
    let e = error_of(tmp.path(), "size", scenes, &format!("{head}A,7,0,0.0,0,0,0,10,0,0,1.8,5.5,100\n"));
    assert!(e.contains("size/tracks.csv:2") && e.contains("must be positive"), "{e}");
    // The material absent: what to do about it.
    let e = format!("{:#}", anyhow::Error::from(read_scenes(&tmp.path().join("absent")).unwrap_err()));
    assert!(e.contains("absent/scenes.csv: missing") && e.contains("scripts/get_ngsim") && e.contains("MPCFORMER_SHARED"), "{e}");
}

fn request(out: &Path) -> DatasetRequest {
    DatasetRequest {
        out: out.to_path_buf(),
        world: us101_world_file(),
        cases: Vec::new(),
        seeds: 0,
        first_seed: 0,
        duration_s: 1.0,
        warmup_s: None,
        horizon: 25,
        sample_every_s: 1.0,
        ngsim: None,
        ngsim_rows: None,
        ngsim_scenes: None,
        min_history_steps: None,
        jobs: None,
        keep_runs: false,
    }
}

/// The subset excerpt's dataset (`record --ngsim`) and the scene excerpt's (`record
/// --ngsim-scenes`), in `base`.
fn record_both(base: &Path, scenes_dir: &Path) -> (PathBuf, PathBuf) {
    let (subset, scenes) = (base.join("subset_ds"), base.join("scenes_ds"));
    let subset_file = common::fixture_shared().join("ngsim/us101_subset/trajectories.csv");
    record_dataset(&DatasetRequest { ngsim: Some(subset_file), sample_every_s: 0.4, ..request(&subset) }, &|_| {}).unwrap();
    record_dataset(&DatasetRequest { ngsim_scenes: Some(scenes_dir.to_path_buf()), ..request(&scenes) }, &|_| {}).unwrap();
    (subset, scenes)
}

/// Part (0 train, 1 validation, 2 test; u8::MAX: a window across two parts, in none) of every
/// sample index of `dir` with `seed`.
fn parts(dir: &Path, data: &Dataset, seed: u64) -> Vec<u8> {
    let mut part = vec![u8::MAX; data.num_samples];
    for (p, split) in [Split::Train, Split::Validation, Split::Test].into_iter().enumerate() {
        let idx = match select(data, dir, split, seed, None) {
            Ok(idx) => idx,
            Err(EvalError::EmptySplit { .. }) => continue,
            Err(e) => panic!("{e:#}"),
        };
        for i in idx {
            assert_eq!(part[i], u8::MAX, "sample {i} in two parts");
            part[i] = p as u8;
        }
    }
    part
}

/// What a dataset's samples read of NGSIM's timeline: per sample its time (ms, Global_Time) and
/// the Vehicle_ID in each slot (-1 empty), and which neighbour future points are valid.
struct Timeline {
    time_ms: Vec<i64>,
    slot_vehicle: Vec<i64>,
    future_valid: Vec<bool>,
    horizon: usize,
}

impl Timeline {
    fn read(dir: &Path, data: &Dataset) -> Self {
        let time_ms = npy::read(&dir.join("time_ms.npy")).unwrap().i64();
        let slot_vehicle = npy::read(&dir.join("slot_vehicle_id.npy")).unwrap().i64();
        assert_eq!((time_ms.len(), slot_vehicle.len()), (data.num_samples, 7 * data.num_samples));
        Self { time_ms, slot_vehicle, future_valid: data.future_valid.clone(), horizon: data.horizon_steps }
    }
}

/// The test neighbour points (vehicle, time) of `parts` (per dataset, 0 train / 2 test per
/// sample) that lie inside a training window of any dataset: a window with current time t reads
/// [t - 3.8 s, t + horizon] of every vehicle in its slots. Returns (test neighbour points, of
/// them inside a training window).
fn test_points_inside_training_windows(sets: &[(&Timeline, &[u8])]) -> (usize, usize) {
    let mut spans: BTreeMap<i64, Vec<(i64, i64)>> = BTreeMap::new();
    for (tl, part) in sets {
        for (i, _) in part.iter().enumerate().filter(|(_, &p)| p == 0) {
            let t = tl.time_ms[i];
            for j in 0..7 {
                let v = tl.slot_vehicle[i * 7 + j];
                if v >= 0 {
                    spans.entry(v).or_default().push((t - 3800, t + 200 * tl.horizon as i64));
                }
            }
        }
    }
    let (mut points, mut inside) = (0, 0);
    for (tl, part) in sets {
        for (i, _) in part.iter().enumerate().filter(|(_, &p)| p == 2) {
            for j in 1..7 {
                let v = tl.slot_vehicle[i * 7 + j];
                for k in 0..tl.horizon {
                    if !tl.future_valid[(i * tl.horizon + k) * 7 + j] {
                        continue;
                    }
                    assert!(v >= 0, "a valid neighbour point has a vehicle");
                    let tau = tl.time_ms[i] + 200 * (k as i64 + 1);
                    points += 1;
                    inside += usize::from(spans.get(&v).is_some_and(|s| s.iter().any(|&(a, b)| a <= tau && tau <= b)));
                }
            }
        }
    }
    (points, inside)
}

#[test]
fn no_test_neighbour_point_lies_in_a_training_window_of_either_ngsim_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let (subset, scenes) = record_both(tmp.path(), &excerpt());
    let (a, b) = (Dataset::read(&subset).unwrap(), Dataset::read(&scenes).unwrap());
    assert_eq!(b.manifest["source"], "ngsim-scenes");
    for man in [&a.manifest, &b.manifest] {
        assert_eq!(man["split_rule"]["rule"], "time-blocks", "both NGSIM datasets carry the split by time block");
        assert_eq!(man["split_rule"], a.manifest["split_rule"], "one rule for both");
    }
    // The scene windows: egos of the 8 s scene with 3 s of history (16 rows), so some lack the
    // oldest rows; the 4.8 s scene has none.
    assert!(b.num_samples >= 8, "{} scene windows", b.num_samples);
    let valid = |i: usize, h: usize| b.traj[((i * 7) * TH + h) * 6 + 5] == 1.0;
    assert!((0..b.num_samples).all(|i| (TH - 16..TH).all(|h| valid(i, h))));
    assert!((0..b.num_samples).any(|i| !valid(i, 0)), "some egos have only 3 s of history");
    let (ta, tb) = (Timeline::read(&subset, &a), Timeline::read(&scenes, &b));
    // The scene excerpt's 8 s scene and three of the subset excerpt's vehicles share the road
    // (Global_Time 1118847000.4-1118847008.4 s).
    let overlap = tb.time_ms.iter().any(|&t| ta.time_ms.iter().any(|&u| (t - u).abs() < 8000));
    assert!(overlap, "the excerpts share time");
    let (mut tested, mut trained) = (0, 0);
    for seed in 0..10 {
        let (pa, pb) = (parts(&subset, &a, seed), parts(&scenes, &b, seed));
        let (points, inside) = test_points_inside_training_windows(&[(&ta, &pa), (&tb, &pb)]);
        assert_eq!(inside, 0, "seed {seed}: {inside} of {points} test neighbour points lie in a training window");
        tested += points;
        trained += pa.iter().chain(&pb).filter(|&&p| p == 0).count();
        // A window across two parts is in none, so every window of a part lies in its blocks.
        for (tl, p) in [(&ta, &pa), (&tb, &pb)] {
            for (i, &part) in p.iter().enumerate() {
                if part == 2 {
                    let other = tl.time_ms.iter().zip(p.iter()).filter(|(_, &q)| q == 0).any(|(&u, _)| (tl.time_ms[i] - u).abs() < 8800 + 8000);
                    assert!(!other, "seed {seed}: test sample {i} within the window length and the guard of a training sample");
                }
            }
        }
    }
    assert!(tested > 1000 && trained > 100, "over the seeds {tested} test neighbour points and {trained} training windows");
    // The same check finds the leak of a split by ego (every second ego track held out, its
    // neighbours left in training): it can fail.
    let by_ego = |d: &Dataset| d.track_id.iter().map(|&t| if t % 2 == 0 { 2 } else { 0 }).collect::<Vec<u8>>();
    let (pa, pb) = (by_ego(&a), by_ego(&b));
    let (points, inside) = test_points_inside_training_windows(&[(&ta, &pa), (&tb, &pb)]);
    assert!(inside > points / 4, "a split by ego leaves {inside} of {points} test neighbour points in training windows");
}

#[test]
fn record_ngsim_scenes_refuses_what_it_cannot_use() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    let e = record_dataset(&DatasetRequest { ngsim_scenes: Some(excerpt()), min_history_steps: Some(21), ..request(&out) }, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("--min-history-steps must be in 1..=20, got 21"), "{e}");
    // The material absent (MPCFORMER_SHARED pointing at an empty folder): what to do about it.
    let empty = tmp.path().join("empty/ngsim/us101_scenes");
    let e = record_dataset(&DatasetRequest { ngsim_scenes: Some(empty), ..request(&out) }, &|_| {}).unwrap_err();
    let e = format!("{:#}", anyhow::Error::from(e));
    assert!(e.contains("us101_scenes/scenes.csv: missing") && e.contains("scripts/get_ngsim --verify"), "{e}");
}

/// `eval-prediction` on the complete-scene test set: the shipped model on ONNX Runtime and every
/// baseline, with ADE, FDE and RMSE, RMSE at 5 s at least the FDE.
#[test]
fn eval_prediction_evaluates_the_complete_scene_test_set() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, scenes) = record_both(tmp.path(), &excerpt());
    let data = Dataset::read(&scenes).unwrap();
    // A seed whose test part holds scene windows.
    let seed = (0..32).find(|&s| select(&data, &scenes, Split::Test, s, None).is_ok()).expect("a seed with a test part");
    let out = tmp.path().join("eval");
    eval_prediction::run(EvalPredictionArgs {
        model: vec![root().join("models/mpcformer.onnx")],
        data: vec![scenes],
        out: out.clone(),
        split: vec![SplitArg::Test],
        seed,
        max_samples: None,
        speed_limit_mps: 29.0,
        threads: 1,
        accel_tau: vec![0.3],
    })
    .unwrap();
    let csv = std::fs::read_to_string(out.join("table4.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    let methods: Vec<&str> = lines[1..].iter().map(|l| l.split(',').nth(3).unwrap()).collect();
    assert_eq!(methods, ["mpcformer-onnx", "constant-velocity", "decaying-accel-0.3s", "physics-only", "physics-idm"]);
    for l in &lines[1..] {
        assert!(l.starts_with("scenes_ds,test,"), "{l}");
        let v: Vec<f64> = l.split(',').skip(4).map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 11, "{l}");
        assert!(v.iter().all(|x| x.is_finite() && *x > 0.0), "{l}");
        assert!(v[10] >= v[5], "RMSE@5s {} < FDE {}: {l}", v[10], v[5]);
    }
    let md = std::fs::read_to_string(out.join("table4.md")).unwrap();
    assert!(md.contains("| CS-LSTM | 0.61 | 1.27 | 2.09 | 3.10 | 4.37 |"), "{md}");
}

/// The manifest without the paths of the machine that wrote it.
fn portable_manifest(dir: &Path) -> serde_json::Value {
    let mut man: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    man["ngsim_scenes_dir"] = "tests/fixtures/shared/ngsim/us101_scenes".into();
    man["note"] = "tests/ngsim_scenes.rs the_scene_dataset_fixture_is_current (regenerate with MPCFORMER_REGEN_FIXTURES=1)".into();
    man
}

/// tests/fixtures/ngsim_scenes_dataset, what tests/python/test_dataset.py reads: the scene
/// excerpt's dataset as `record --ngsim-scenes` writes it (paths made portable).
#[test]
fn the_scene_dataset_fixture_is_current() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, scenes) = record_both(tmp.path(), &excerpt());
    let fixture = root().join("tests/fixtures/ngsim_scenes_dataset");
    let man = portable_manifest(&scenes);
    if std::env::var_os("MPCFORMER_REGEN_FIXTURES").is_some() {
        std::fs::create_dir_all(&fixture).unwrap();
        for e in std::fs::read_dir(&scenes).unwrap() {
            let name = e.unwrap().file_name();
            std::fs::copy(scenes.join(&name), fixture.join(&name)).unwrap();
        }
        std::fs::write(fixture.join("manifest.json"), serde_json::to_string_pretty(&man).unwrap() + "\n").unwrap();
    }
    let mut names: Vec<String> = std::fs::read_dir(&scenes).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names.len(), 13);
    for name in names.iter().filter(|n| *n != "manifest.json") {
        let want = std::fs::read(fixture.join(name)).unwrap_or_else(|e| panic!("{}: {e}", fixture.join(name).display()));
        assert!(std::fs::read(scenes.join(name)).unwrap() == want, "{name} differs from the committed fixture");
    }
    let committed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(committed, man, "manifest.json differs from the committed fixture");
}
