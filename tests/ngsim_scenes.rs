//! The complete NGSIM scenes (`us101_scenes`): the loader on the committed excerpt (two whole
//! scenes, `tests/fixtures/shared/ngsim/us101_scenes`, always) and on the full material where
//! `$MPCFORMER_SHARED/ngsim` or `../shared/ngsim` holds it; malformed files named by file and
//! line; `record --ngsim-scenes` split by vehicle after the subset's dataset (a vehicle held out
//! there is held out in the scenes); `eval-prediction` on the complete-scene test set with the
//! shipped model on ONNX Runtime; the scene dataset the Python loader's test reads.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use mpcformer::cli::eval_prediction::{self, EvalPredictionArgs, SplitArg};
use mpcformer::dataset::record::{record_dataset, DatasetRequest};
use mpcformer::dataset::scenes::{read_scenes, vehicle_id_of_track, Scenes};
use mpcformer::dataset::Dataset;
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
    let e = error_of(tmp.path(), "fit", "scene,fit_vehicles\nA,two\n", head);
    assert!(e.contains("fit/scenes.csv:2") && e.contains("`two` is not a count"), "{e}");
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
        split_reference: None,
        min_history_steps: None,
        jobs: None,
        keep_runs: false,
    }
}

/// The subset excerpt's dataset (`record --ngsim`) and the scene excerpt's (`record
/// --ngsim-scenes --split-reference` it), in `base`.
fn record_both(base: &Path, scenes_dir: &Path) -> (PathBuf, PathBuf) {
    let (subset, scenes) = (base.join("subset_ds"), base.join("scenes_ds"));
    let subset_file = common::fixture_shared().join("ngsim/us101_subset/trajectories.csv");
    record_dataset(&DatasetRequest { ngsim: Some(subset_file), sample_every_s: 0.4, ..request(&subset) }, &|_| {}).unwrap();
    record_dataset(
        &DatasetRequest { ngsim_scenes: Some(scenes_dir.to_path_buf()), split_reference: Some(subset.clone()), ..request(&scenes) },
        &|_| {},
    )
    .unwrap();
    (subset, scenes)
}

/// Part (0 train, 1 validation, 2 test) of every sample index of `dir` with `seed`.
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
    assert!(part.iter().all(|&p| p != u8::MAX), "every sample in a part");
    part
}

#[test]
fn the_scene_windows_keep_the_subsets_held_out_vehicles_held_out() {
    let tmp = tempfile::tempdir().unwrap();
    let (subset, scenes) = record_both(tmp.path(), &excerpt());
    let (a, b) = (Dataset::read(&subset).unwrap(), Dataset::read(&scenes).unwrap());
    assert_eq!(b.manifest["source"], "ngsim-scenes");
    // The subset's track ids are indices into its manifest's Vehicle_IDs.
    let track_vehicle: Vec<i64> = a.manifest["ngsim_track_vehicle_id"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    assert_eq!(track_vehicle.iter().copied().collect::<BTreeSet<i64>>(), BTreeSet::from([11, 31, 37, 40]));
    // The scene windows: egos of the 8 s scene with 3 s of history (16 rows), so some lack the
    // oldest rows; the 4.8 s scene has none.
    assert!(b.num_samples >= 8, "{} scene windows", b.num_samples);
    let scene_vehicles: BTreeSet<i64> = b.track_id.iter().copied().collect();
    let valid = |i: usize, h: usize| b.traj[((i * 7) * TH + h) * 6 + 5] == 1.0;
    assert!((0..b.num_samples).all(|i| (TH - 16..TH).all(|h| valid(i, h))));
    assert!((0..b.num_samples).any(|i| !valid(i, 0)), "some egos have only 3 s of history");
    let shared: BTreeSet<i64> = scene_vehicles.iter().copied().filter(|v| track_vehicle.contains(v)).collect();
    assert!(!shared.is_empty(), "the excerpts share egos: {scene_vehicles:?}");
    let (mut held_out, mut trained) = (0, 0);
    for seed in 0..10 {
        let (pa, pb) = (parts(&subset, &a, seed), parts(&scenes, &b, seed));
        // Each subset vehicle's part (its most held-out track's).
        let mut of_vehicle: BTreeMap<i64, u8> = BTreeMap::new();
        for (i, &t) in a.track_id.iter().enumerate() {
            let v = track_vehicle[t as usize];
            let p = of_vehicle.entry(v).or_insert(0);
            *p = (*p).max(pa[i]);
        }
        let mut in_scenes: BTreeMap<i64, BTreeSet<u8>> = BTreeMap::new();
        for (i, &v) in b.track_id.iter().enumerate() {
            in_scenes.entry(v).or_default().insert(pb[i]);
        }
        for (v, ps) in &in_scenes {
            assert_eq!(ps.len(), 1, "seed {seed}: vehicle {v} in parts {ps:?} of the scenes");
            if let Some(&p) = of_vehicle.get(v) {
                assert_eq!(ps.first(), Some(&p), "seed {seed}: vehicle {v} is in part {p} of the subset, {ps:?} of the scenes");
                held_out += usize::from(p == 2);
                trained += usize::from(p == 0);
            }
        }
    }
    assert!(held_out > 0 && trained > 0, "over the seeds the shared vehicles were held out {held_out} and trained {trained} times");
}

#[test]
fn record_ngsim_scenes_refuses_what_it_cannot_use() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    let e = record_dataset(&DatasetRequest { ngsim_scenes: Some(excerpt()), ..request(&out) }, &|_| {}).unwrap_err().to_string();
    assert!(e.contains("--ngsim-scenes needs --split-reference DIR"), "{e}");
    let e = record_dataset(
        &DatasetRequest { ngsim_scenes: Some(excerpt()), split_reference: Some(tmp.path().into()), min_history_steps: Some(21), ..request(&out) },
        &|_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--min-history-steps must be in 1..=20, got 21"), "{e}");
    // A reference without the Vehicle_IDs of its tracks (a SUMO or an older NGSIM dataset).
    let reference = tmp.path().join("ref");
    std::fs::create_dir_all(&reference).unwrap();
    std::fs::write(reference.join("manifest.json"), "{\"source\": \"sumo-fcd\"}").unwrap();
    let e = record_dataset(&DatasetRequest { ngsim_scenes: Some(excerpt()), split_reference: Some(reference.clone()), ..request(&out) }, &|_| {})
        .unwrap_err();
    let e = format!("{:#}", anyhow::Error::from(e));
    assert!(e.contains("ref/manifest.json") && e.contains("no `ngsim_track_vehicle_id`") && e.contains("record --ngsim FILE"), "{e}");
    // The material absent (MPCFORMER_SHARED pointing at an empty folder): what to do about it.
    let (subset, _) = record_both(tmp.path(), &excerpt());
    let empty = tmp.path().join("empty/ngsim/us101_scenes");
    let e = record_dataset(&DatasetRequest { ngsim_scenes: Some(empty), split_reference: Some(subset), ..request(&out) }, &|_| {}).unwrap_err();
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
    man["split_reference"]["dataset"] = "the dataset of tests/fixtures/shared/ngsim/us101_subset (record --ngsim --sample-every-s 0.4)".into();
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
    assert_eq!(names.len(), 12);
    for name in names.iter().filter(|n| *n != "manifest.json") {
        let want = std::fs::read(fixture.join(name)).unwrap_or_else(|e| panic!("{}: {e}", fixture.join(name).display()));
        assert!(std::fs::read(scenes.join(name)).unwrap() == want, "{name} differs from the committed fixture");
    }
    let committed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(committed, man, "manifest.json differs from the committed fixture");
}
