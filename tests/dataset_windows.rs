//! Windowing and neighbour assignment on a constructed recording over the real US-101 corridor,
//! the dataset writer against the Python loader (scripts/model/dataset.py, numpy only, run with
//! the project Python), and the Rust reader.

use std::path::Path;

use mpcformer::dataset::store::Dataset;
use mpcformer::dataset::{windows, write_dataset, Frame, Recording, WindowSettings};
use mpcformer::road::{us101_corridor_file, Corridor};
use mpcformer::scene::builder::Observation;

fn y_main(k: u8) -> f64 {
    (k as f64 + 0.5) * 3.66
}

fn obs(id: &str, s: f64, y: f64, v: f64, psi: f64) -> Observation {
    Observation { id: id.into(), s, y, v, psi, a: 0.0, length_m: 4.5, width_m: 1.8 }
}

/// 12 s at 0.1 s. Ego `e` in main lane 2 accelerating at 0.5 m/s^2; `f` ahead (changes to lane 3
/// from t = 5 s), `r` behind, `lf` left ahead, `leaver` left behind (gone from frame 60), `late`
/// right ahead (appears at frame 30), `newbie` right behind (appears at frame 39).
fn recording() -> Recording {
    let mut frames = Vec::new();
    for f in 0..120usize {
        let t = f as f64 * 0.1;
        let mut v = vec![
            obs("e", 100.0 + 15.0 * t + 0.25 * t * t, y_main(2), 15.0 + 0.5 * t, 0.0),
            obs("r", 70.0 + 15.0 * t, y_main(2), 15.0, 0.0),
            obs("lf", 110.0 + 16.0 * t, y_main(3), 16.0, 0.0),
        ];
        let fy = if t < 5.0 { y_main(2) } else { y_main(2) + (t - 5.0).min(3.0) / 3.0 * 3.66 };
        let fpsi = if (5.0..8.0).contains(&t) { (3.66 / 3.0 / 14.0_f64).atan() } else { 0.0 };
        v.push(obs("f", 130.0 + 14.0 * t, fy, 14.0, fpsi));
        if f < 60 {
            v.push(obs("leaver", 90.0 + 15.0 * t, y_main(3), 15.0, 0.0));
        }
        if f >= 30 {
            v.push(obs("late", 150.0 + 15.0 * t, y_main(1), 15.0, 0.0));
        }
        if f >= 39 {
            v.push(obs("newbie", 70.0 + 15.0 * t, y_main(1), 15.0, 0.0));
        }
        frames.push(Frame { time_s: t, vehicles: v });
    }
    Recording { name: "constructed".into(), step_s: 0.1, frames }
}

fn cut() -> (Recording, Vec<mpcformer::dataset::Sample>) {
    let corridor = Corridor::load(&us101_corridor_file()).unwrap();
    let rec = recording();
    let ids = rec.vehicle_ids();
    let samples = windows(&corridor, &rec, &WindowSettings::default(), &|id| ids.iter().position(|x| x == id).unwrap() as i64);
    (rec, samples)
}

#[test]
fn windows_assign_slots_and_follow_the_same_identities() {
    let (rec, samples) = cut();
    let ids = rec.vehicle_ids();
    let e = ids.iter().position(|x| x == "e").unwrap() as i64;
    let ego: Vec<_> = samples.iter().filter(|s| s.track_id == e).collect();
    // Current times 4, 5, 6 s: a full 4 s history (frame >= 38) and a 5 s future (frame + 50 < 120).
    let times: Vec<f64> = ego.iter().map(|s| (s.time_s * 10.0).round() / 10.0).collect();
    assert_eq!(times, vec![4.0, 5.0, 6.0]);
    let s0 = ego[0];
    let names: Vec<Option<&str>> = s0.slot_ids.iter().map(|x| x.as_deref()).collect();
    assert_eq!(names, vec![Some("e"), Some("f"), Some("r"), Some("lf"), Some("leaver"), Some("late"), Some("newbie")]);
    assert!(s0.mask.iter().all(|m| *m));
    let n = 25;
    // The leaver has ground truth for frames <= 59: steps k with 40 + 2 (k + 1) <= 59.
    for k in 0..n {
        assert_eq!(s0.future_valid[k * 7 + 4], k <= 8, "leaver step {k}");
        assert!(s0.future_valid[k * 7], "ego step {k}");
    }
    // f keeps slot 1 through its lane change: its future is its own state (y rises after 5 s).
    for k in 0..n {
        let t = 4.0 + 0.2 * (k + 1) as f64;
        let want_s = 130.0 + 14.0 * t;
        assert!((s0.x_future[k * 28 + 4] as f64 - want_s).abs() < 1e-3, "f s at step {k}");
    }
    assert!(s0.x_future[24 * 28 + 6] as f64 > y_main(2) + 3.0);
    // History: relative to the ego now; `late` seen from frame 30 -> rows 14..19 valid.
    let ego_s = s0.x_now[0] as f64;
    let row = |slot: usize, h: usize| &s0.traj[(slot * 20 + h) * 6..(slot * 20 + h + 1) * 6];
    assert_eq!(row(0, 19)[0], 0.0);
    assert!((row(1, 19)[0] as f64 - (130.0 + 56.0 - ego_s)).abs() < 1e-3);
    assert!((row(0, 0)[2] as f64 - (15.0 + 0.5 * 0.2)).abs() < 1e-4, "ego speed 3.8 s earlier");
    let valid_late: Vec<usize> = (0..20).filter(|&h| row(5, h)[5] == 1.0).collect();
    assert_eq!(valid_late, (14..20).collect::<Vec<_>>());
    assert!(row(5, 13).iter().all(|x| *x == 0.0));
    // x_prev: observed 0.2 s earlier -> that state; `newbie` (first seen 0.1 s earlier) -> s - v dt.
    assert!((s0.x_prev[4 * 5] as f64 - (150.0 + 15.0 * 3.8)).abs() < 1e-3);
    assert!((s0.x_prev[4 * 6] as f64 - (s0.x_now[4 * 6] as f64 - 15.0 * 0.2)).abs() < 1e-3);
    // Ego controls: a = 0.5 m/s^2 (exact recovery), no steering.
    for k in 0..n {
        assert!((s0.u_ego[2 * k] - 0.5).abs() < 1e-3, "a at step {k}: {}", s0.u_ego[2 * k]);
        assert_eq!(s0.u_ego[2 * k + 1], 0.0);
    }
    // The sample at 6 s: the leaver is gone, its slot is empty and all zero.
    let s2 = ego[2];
    assert!(!s2.mask[4]);
    assert!(s2.traj[4 * 120..5 * 120].iter().all(|x| *x == 0.0));
    assert!(s2.map[4 * 150..5 * 150].iter().all(|x| *x == 0.0));
    assert!((0..n).all(|k| !s2.future_valid[k * 7 + 4]));
    // Seen from `lf` (main lane 3) at 4 s: `leaver` behind in its lane, `f` / `e` ahead / behind
    // in the lane to its right, nothing in lane 4 to its left.
    let lf = ids.iter().position(|x| x == "lf").unwrap() as i64;
    let sl = samples.iter().find(|s| s.track_id == lf).unwrap();
    let names: Vec<Option<&str>> = sl.slot_ids.iter().map(|x| x.as_deref()).collect();
    assert_eq!(names, vec![Some("lf"), None, Some("leaver"), None, None, Some("f"), Some("e")]);
}

#[test]
fn written_dataset_passes_the_python_loader_and_reads_back() {
    let (_, samples) = cut();
    let dir = tempfile::tempdir().unwrap();
    let mut extra = serde_json::Map::new();
    extra.insert("note".into(), serde_json::json!("constructed test recording"));
    write_dataset(dir.path(), &samples, 25, "constructed", &extra).unwrap();
    let python = mpcformer::tools::python().unwrap();
    let out = std::process::Command::new(python)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")))
        .args(["-c", "import sys\nfrom scripts.model import dataset as D\nm, a = D.load(sys.argv[1])\nprint(m['num_samples'], a['traj'].shape, int(a['mask'].sum()), m['note'])"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "python loader rejected the dataset: {}", String::from_utf8_lossy(&out.stderr));
    let mask_sum: usize = samples.iter().map(|s| s.mask.iter().filter(|m| **m).count()).sum();
    assert_eq!(stdout.trim(), format!("{} ({}, 7, 20, 6) {mask_sum} constructed test recording", samples.len(), samples.len()));
    let d = Dataset::read(dir.path()).unwrap();
    assert_eq!(d.num_samples, samples.len());
    assert_eq!(d.horizon_steps, 25);
    assert_eq!(d.x_future[..28], samples[0].x_future[..28]);
    assert_eq!(d.track_id[3], samples[3].track_id);
    let sc = d.scene(0, mpcformer::eval::dataset_road(&Corridor::load(&us101_corridor_file()).unwrap(), 29.0));
    sc.validate().unwrap();
    assert_eq!(sc.mask(), samples[0].mask);
    // A broken array is named by file.
    mpcformer::dataset::npy::write_f32(&dir.path().join("x_now.npy"), &[1, 28], &[0.0; 28]).unwrap();
    let e = Dataset::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("x_now.npy") && e.contains("shape [1, 28]"), "{e}");
}

/// tests/fixtures/rust_dataset/ is the dataset Rust writes for the ego `e` of the constructed
/// recording (3 samples); tests/python/test_rust_dataset.py loads it with the Python loader.
/// This test fails when the writer's output changes; regenerate with
/// `MPCFORMER_REGEN_FIXTURES=1 cargo test --test dataset_windows rust_written_fixture`.
#[test]
fn rust_written_fixture_is_current() {
    let (rec, samples) = cut();
    let e = rec.vehicle_ids().iter().position(|x| x == "e").unwrap() as i64;
    let ego: Vec<_> = samples.into_iter().filter(|s| s.track_id == e).collect();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rust_dataset");
    let mut extra = serde_json::Map::new();
    extra.insert(
        "note".into(),
        serde_json::json!("tests/dataset_windows.rs constructed recording, ego `e` (regenerate: see rust_written_fixture_is_current)"),
    );
    if std::env::var_os("MPCFORMER_REGEN_FIXTURES").is_some() {
        write_dataset(&fixture, &ego, 25, "constructed", &extra).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &ego, 25, "constructed", &extra).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names.len(), 11);
    for name in names {
        let want = std::fs::read(fixture.join(&name)).unwrap_or_else(|e| panic!("{}: {e}", fixture.join(&name).display()));
        assert!(std::fs::read(dir.path().join(&name)).unwrap() == want, "{name} differs from the committed fixture");
    }
}
