//! Open-loop evaluation: the ADE/FDE bookkeeping on a constructed dataset whose truth is known
//! in closed form, and the `eval-prediction` / `explain` commands end to end with the real
//! ONNX Runtime and models/test/tiny.onnx (untrained: only the plumbing is checked).

use std::path::Path;

use mpcformer::cli::eval_prediction::{self, EvalPredictionArgs, SplitArg};
use mpcformer::cli::explain::{self, ExplainArgs};
use mpcformer::dataset::{windows, write_dataset, Dataset, Frame, Recording, WindowSettings};
use mpcformer::eval::{counterfactual_plan, dataset_road, evaluate, predict_states, Method};
use mpcformer::road::{us101_corridor_file, Corridor};
use mpcformer::scene::builder::Observation;

fn obs(id: &str, s: f64, lane: u8, v: f64, a: f64) -> Observation {
    Observation { id: id.into(), s, y: (lane as f64 + 0.5) * 3.66, v, psi: 0.0, a, length_m: 4.5, width_m: 1.8 }
}

/// Ego in lane 2 at 15 m/s; FV and LFV at constant speed; RV accelerating at 1 m/s^2 from t = 4 s.
fn dataset(dir: &Path) -> Dataset {
    let corridor = Corridor::load(&us101_corridor_file()).unwrap();
    let mut frames = Vec::new();
    for f in 0..100usize {
        let t = f as f64 * 0.1;
        let tr = (t - 4.0).max(0.0);
        frames.push(Frame {
            time_s: t,
            vehicles: vec![
                obs("e", 100.0 + 15.0 * t, 2, 15.0, 0.0),
                obs("fv", 130.0 + 14.0 * t, 2, 14.0, 0.0),
                obs("lfv", 110.0 + 16.0 * t, 3, 16.0, 0.0),
                obs("rv", 70.0 + 15.0 * t + 0.5 * tr * tr, 2, 15.0 + tr, if t > 4.0 { 1.0 } else { 0.0 }),
            ],
        });
    }
    let rec = Recording { name: "constructed".into(), step_s: 0.1, frames };
    let settings = WindowSettings { sample_every_s: 1.0, ..WindowSettings::default() };
    let samples: Vec<_> =
        windows(&corridor, &rec, &settings, &|id| if id == "e" { 0 } else { 1 + id.len() as i64 }).into_iter().filter(|s| s.track_id == 0).collect();
    assert_eq!(samples.len(), 1, "one ego sample at t = 4 s");
    assert!((samples[0].time_s - 4.0).abs() < 1e-9);
    write_dataset(dir, &samples, 25, "constructed", &serde_json::Map::new()).unwrap();
    Dataset::read(dir).unwrap()
}

#[test]
fn ade_and_fde_follow_the_closed_form_truth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dataset(dir.path());
    // At t = 4 s every present acceleration is 0: the decaying-acceleration baseline is constant velocity.
    let methods = [Method::ConstantVelocity, Method::DecayingAcceleration { tau_s: 0.3 }, Method::PhysicsOnly];
    let errs = evaluate(&d, &[0], &methods, dataset_road(&Corridor::load(&us101_corridor_file()).unwrap(), 29.0), &|| {});
    for e in &errs {
        assert_eq!(e.points(), 3 * 25, "{}", e.method);
        // Only the RV deviates: 0.5 * 1 * t^2 at t = 0.2 (k + 1); three neighbours per step.
        let want_ade_1s = [0.2f64, 0.4, 0.6, 0.8, 1.0].iter().map(|t| 0.5 * t * t).sum::<f64>() / 15.0;
        assert!((e.ade(5) - want_ade_1s).abs() < 2e-3, "{}: ADE@1s {} vs {want_ade_1s}", e.method, e.ade(5));
        assert!((e.fde() - 12.5 / 3.0).abs() < 2e-3, "{}: FDE {}", e.method, e.fde());
        assert!(e.ade(30).is_nan(), "beyond the horizon");
    }
}

#[test]
fn eval_prediction_and_explain_write_their_tables() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let _ = dataset(&data);
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/test/tiny.onnx");
    let out = dir.path().join("eval");
    eval_prediction::run(EvalPredictionArgs {
        model: vec![model.clone()],
        data: vec![data.clone()],
        out: out.clone(),
        split: vec![SplitArg::All],
        seed: 0,
        max_samples: None,
        speed_limit_mps: 29.0,
        threads: 1,
        accel_tau: vec![0.3],
    })
    .unwrap();
    let csv = std::fs::read_to_string(out.join("prediction.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "method,ade_1s,ade_2s,ade_3s,ade_4s,ade_5s,fde,rmse_1s,rmse_2s,rmse_3s,rmse_4s,rmse_5s");
    let methods: Vec<&str> = lines[1..].iter().map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(methods, vec!["mpcformer-onnx", "constant-velocity", "decaying-accel-0.3s", "physics-only", "physics-idm"]);
    for l in &lines[1..] {
        let vals: Vec<f64> = l.split(',').skip(1).map(|x| x.parse().unwrap()).collect();
        assert_eq!(vals.len(), 11);
        assert!(vals.iter().all(|v| v.is_finite() && *v >= 0.0), "{l}");
    }
    let md = std::fs::read_to_string(out.join("prediction.md")).unwrap();
    assert!(md.contains("| MPCFormer | 0.12 | 0.28 | 0.48 | 0.69 | 0.86 | 2.20 |"), "{md}");
    assert!(md.contains("| VCIFormer | - | - | - | - | 0.95 | 2.22 |"));

    let out2 = dir.path().join("explain");
    explain::run(ExplainArgs {
        model,
        data,
        out: out2.clone(),
        sample: Some(0),
        split: SplitArg::All,
        seed: 0,
        extra_accel: 0.5,
        lane_change_m: 3.66,
        lane_change_s: 4.0,
    })
    .unwrap();
    let norms = std::fs::read_to_string(out2.join("explain_norms.csv")).unwrap();
    assert!(norms.starts_with("slot,present,b_ego_on_neighbour,c_from_ego,c_on_ego\nFV,true,"), "{norms}");
    assert!(norms.contains("RFV,false,,,"));
    let cf = std::fs::read_to_string(out2.join("explain_counterfactual.csv")).unwrap();
    let rows: Vec<Vec<f64>> =
        cf.lines().skip(1).filter(|l| l.contains(",true,")).map(|l| l.split(',').skip(2).map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 4, "{cf}");
    assert!(rows.iter().flatten().all(|v| v.is_finite()), "{cf}");
    assert!(std::fs::read_to_string(out2.join("explain.md")).unwrap().contains("paper Table 6"));
}

/// Two models on two datasets (one split each): Table 4 side by side with one block per
/// dataset, the models' mean and spread, the baselines, and per-dataset reports in subfolders.
#[test]
fn eval_prediction_puts_several_models_and_datasets_side_by_side() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("set_a"), dir.path().join("set_b"));
    let _ = dataset(&a);
    let _ = dataset(&b);
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/test/tiny.onnx");
    let out = dir.path().join("eval");
    let args = |split: Vec<SplitArg>| EvalPredictionArgs {
        model: vec![model.clone(), model.clone()],
        data: vec![a.clone(), b.clone()],
        out: out.clone(),
        split,
        seed: 0,
        max_samples: None,
        speed_limit_mps: 29.0,
        threads: 1,
        accel_tau: vec![0.3],
    };
    let e = eval_prediction::run(args(vec![SplitArg::All; 3])).unwrap_err().to_string();
    assert!(e.contains("--split: 3 values for 2 --data"), "{e}");
    for bad in [0.0, -0.3, f64::NAN] {
        let e = eval_prediction::run(EvalPredictionArgs { accel_tau: vec![0.3, bad], ..args(vec![SplitArg::All]) }).unwrap_err().to_string();
        assert!(e.contains(&format!("--accel-tau {bad}: each time constant must be a positive number of seconds")), "{e}");
    }
    eval_prediction::run(args(vec![SplitArg::All, SplitArg::All])).unwrap();
    let csv = std::fs::read_to_string(out.join("table4.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "dataset,split,samples,method,ade_1s,ade_2s,ade_3s,ade_4s,ade_5s,fde,rmse_1s,rmse_2s,rmse_3s,rmse_4s,rmse_5s");
    let methods: Vec<String> = lines[1..9].iter().map(|l| l.split(',').take(4).collect::<Vec<_>>().join(",")).collect();
    assert_eq!(
        methods,
        [
            "set_a,all,1,mpcformer-onnx[tiny]",
            "set_a,all,1,mpcformer-onnx[tiny_2]",
            "set_a,all,1,mpcformer-onnx mean",
            "set_a,all,1,mpcformer-onnx sd",
            "set_a,all,1,constant-velocity",
            "set_a,all,1,decaying-accel-0.3s",
            "set_a,all,1,physics-only",
            "set_a,all,1,physics-idm"
        ]
    );
    assert_eq!(lines.len(), 1 + 2 * 8);
    assert!(lines[9].starts_with("set_b,all,1,mpcformer-onnx[tiny],"));
    // The same model twice: zero spread.
    assert!(lines[4].ends_with(&",0.000".repeat(11)), "{}", lines[4]);
    let md = std::fs::read_to_string(out.join("table4.md")).unwrap();
    assert!(md.contains("| set_b (all, 1) | mpcformer-onnx, mean ± sd of 2 |"), "{md}");
    assert!(md.contains("| set_a (all, 1) | paper MPCFormer (NGSIM US-101, as published) | 0.12 | 0.28 | 0.48 | 0.69 | 0.86 | 2.20 |"), "{md}");
    assert!(md.contains("constant velocity at every horizon"), "{md}");
    for d in ["set_a", "set_b"] {
        let p = std::fs::read_to_string(out.join(d).join("prediction.csv")).unwrap();
        assert_eq!(p.lines().count(), 1 + 2 + 4, "{p}");
    }
}

/// A neighbour with present acceleration a_0 moves v t + a_0 tau (t - tau (1 - e^(-t/tau))) along
/// its heading under the decaying-acceleration baseline; the others move as under constant velocity.
#[test]
fn decaying_acceleration_follows_its_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let d = dataset(dir.path());
    let mut scene = d.scene(0, dataset_road(&Corridor::load(&us101_corridor_file()).unwrap(), 29.0));
    let plan = d.ego_controls(0);
    let (rv, tau, a0) = (2, 0.3, 2.0);
    assert!(scene.vehicles[rv].is_some(), "slot 2 (RV) is present");
    scene.history[rv][mpcformer::scene::TH - 1][4] = a0;
    let cv = predict_states(&Method::ConstantVelocity, &scene, &plan).unwrap();
    let da = predict_states(&Method::DecayingAcceleration { tau_s: tau }, &scene, &plan).unwrap();
    for (k, (c, a)) in cv.iter().zip(&da).enumerate() {
        let t = 0.2 * (k + 1) as f64;
        let want = a0 * tau * (t - tau * (1.0 - (-t / tau).exp()));
        assert!((a[4 * rv] - c[4 * rv] - want).abs() < 1e-9, "step {k}: {} vs {want}", a[4 * rv] - c[4 * rv]);
        assert!((a[4 * rv + 2] - c[4 * rv + 2]).abs() < 1e-12, "heading 0: no lateral difference");
        for i in (0..7).filter(|&i| i != rv) {
            assert_eq!(a[4 * i], c[4 * i], "slot {i} has no acceleration");
        }
    }
    // Long after the decay the extra distance grows like a_0 tau t: the speed settles a_0 tau higher.
    let t = 5.0;
    assert!((a0 * tau * (t - tau) - (da[24][4 * rv] - cv[24][4 * rv])).abs() < 1e-6);
}

/// The counterfactual plan of Table 5 under the physics-only dynamics: the ego ends exactly one
/// lane (3.66 m) further left and 0.5 * 0.5 * sum of steps farther along, 2.5 m/s faster.
#[test]
fn counterfactual_plan_is_an_accelerating_left_lane_change() {
    let dir = tempfile::tempdir().unwrap();
    let d = dataset(dir.path());
    let scene = d.scene(0, dataset_road(&Corridor::load(&us101_corridor_file()).unwrap(), 29.0));
    let plan = d.ego_controls(0);
    let v = scene.ego().state[1];
    let cf = counterfactual_plan(&plan, v, 2.8, 0.5, 3.66, 20);
    let a = predict_states(&Method::PhysicsOnly, &scene, &plan).unwrap();
    let b = predict_states(&Method::PhysicsOnly, &scene, &cf).unwrap();
    let n = plan.len();
    let (ds, dy, dv) = (b[n - 1][0] - a[n - 1][0], b[n - 1][2] - a[n - 1][2], b[n - 1][1] - a[n - 1][1]);
    // Discrete: v gains 0.1 m/s per step; s gains dt * sum_{k<25} 0.1 k = 0.2 * 0.1 * 300 = 6 m.
    assert!((dv - 2.5).abs() < 1e-9, "{dv}");
    assert!((ds - 6.0).abs() < 1e-9, "{ds}");
    assert!((dy - 3.66).abs() < 1e-9, "{dy}");
    // Half-way through the manoeuvre it is half-way across.
    assert!((b[10][2] - a[10][2] - 1.83).abs() < 1e-9, "{}", b[10][2] - a[10][2]);
    // Neighbours do not move under the physics-only model.
    assert!((b[n - 1][4] - a[n - 1][4]).abs() < 1e-12);
}

/// RMSE at a step is the root of the mean square, never below the mean (Jensen): at every
/// horizon step of every method RMSE >= the mean displacement there, so RMSE at the last step
/// >= FDE, with equality only when every point has the same error.
fn assert_rmse_at_least_mean(errors: &[mpcformer::eval::Errors], what: &str) {
    for e in errors {
        assert!(e.points() > 0, "{what}: {} has no points", e.method);
        for k in 1..=e.per_step.len() {
            let (rmse, mean) = (e.rmse_at(k), e.mean_at(k));
            if e.per_step[k - 1].count == 0 {
                assert!(rmse.is_nan() && mean.is_nan(), "{what}: {} step {k}", e.method);
                continue;
            }
            assert!(rmse >= mean * (1.0 - 1e-12), "{what}: {} step {k}: RMSE {rmse} < mean {mean}", e.method);
        }
        let n = e.per_step.len();
        assert!(e.rmse_at(n) >= e.fde() * (1.0 - 1e-12), "{what}: {}: RMSE@5s {} < FDE {}", e.method, e.rmse_at(n), e.fde());
    }
}

/// Real data and the real model: NGSIM vehicles of the committed excerpt of the metric subset
/// (four whole vehicles), the shipped ONNX model on ONNX Runtime and every baseline.
#[test]
fn rmse_at_the_last_horizon_is_at_least_the_fde_on_real_ngsim_vehicles_and_the_shipped_model() {
    use mpcformer::dataset::ngsim::{read_rows, recording};
    use mpcformer::model::onnx::{OnnxSettings, OnnxSocialModel};
    use mpcformer::model::PhysicsModel;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rows = read_rows(&root.join("tests/fixtures/shared/ngsim/us101_subset/trajectories.csv"), None).unwrap();
    let rec = recording(&rows, "subset excerpt");
    let corridor = Corridor::load(&us101_corridor_file()).unwrap();
    let ids = rec.vehicle_ids();
    let samples = windows(&corridor, &rec, &WindowSettings { sample_every_s: 1.0, ..WindowSettings::default() }, &|id| {
        ids.iter().position(|x| x == id).unwrap() as i64
    });
    assert!(samples.len() >= 20, "{} samples", samples.len());
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &samples, 25, "ngsim", &serde_json::Map::new()).unwrap();
    let data = Dataset::read(dir.path()).unwrap();
    let model = OnnxSocialModel::load(&root.join("models/mpcformer.onnx"), OnnxSettings { intra_threads: 1 }).unwrap();
    let physics = PhysicsModel { geom: model.info().geometry, ..PhysicsModel::default() };
    let methods = [
        Method::Social { name: "mpcformer-onnx".into(), model: &model, geometry: model.info().geometry },
        Method::ConstantVelocity,
        Method::DecayingAcceleration { tau_s: 0.3 },
        Method::PhysicsOnly,
        Method::Social { name: "physics-idm".into(), model: &physics, geometry: physics.geom },
    ];
    let idx: Vec<usize> = (0..data.num_samples).collect();
    let errors = evaluate(&data, &idx, &methods, dataset_road(&corridor, 29.0), &|| {});
    assert!(errors.iter().all(|e| e.failed == 0));
    assert_rmse_at_least_mean(&errors, "NGSIM excerpt");
    // Real errors spread: the inequality is strict at 5 s for every method.
    for e in &errors {
        assert!(e.rmse_at(25) > e.fde() * 1.01, "{}: RMSE@5s {} vs FDE {}", e.method, e.rmse_at(25), e.fde());
    }
}

/// A random recording: `n` vehicles on the corridor's main lanes with random positions, speeds,
/// accelerations, lateral drifts and per-frame noise (seeded), 10 s at 0.1 s; vehicle 0 is in
/// the study section for the whole time, so there is always an ego, and the others near it.
fn random_recording(seed: u64, n: usize) -> Recording {
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut uniform = move || {
        // SplitMix64 to [0, 1).
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (s_ego, v_ego, lane_ego) = (150.0 + 50.0 * uniform(), 8.0 + 20.0 * uniform(), 1.0 + (uniform() * 3.0).floor().min(2.0));
    let vehicles: Vec<[f64; 5]> = (0..n)
        .map(|i| {
            // The others within 60 m and 4 m/s of the ego: neighbours at every window.
            let s0 = if i == 0 { s_ego } else { s_ego + 120.0 * uniform() - 60.0 };
            // The others in the ego's lane or one beside (the lanes of the neighbour slots).
            let lane = if i == 0 { lane_ego } else { lane_ego + (uniform() * 3.0).floor().min(2.0) - 1.0 };
            let v0 = if i == 0 { v_ego } else { v_ego + 8.0 * uniform() - 4.0 };
            let a = -0.05 * v0 + 2.0 * uniform() - 0.5;
            let drift = if uniform() < 0.3 { 0.6 * uniform() - 0.3 } else { 0.0 };
            [s0, (lane + 0.5) * 3.66, v0, a, drift]
        })
        .collect();
    let mut frames = Vec::new();
    for f in 0..100usize {
        let t = f as f64 * 0.1;
        let vs = vehicles
            .iter()
            .enumerate()
            .map(|(i, &[s0, y0, v0, a, drift])| {
                let v = (v0 + a * t).max(0.5);
                Observation {
                    id: format!("v{i}"),
                    s: s0 + v0 * t + 0.5 * a * t * t + 0.05 * (uniform() - 0.5),
                    y: (y0 + drift * t).clamp(0.3, 18.0),
                    v,
                    psi: (drift / v).atan(),
                    a,
                    length_m: 4.5,
                    width_m: 1.8,
                }
            })
            .collect();
        frames.push(Frame { time_s: t, vehicles: vs });
    }
    Recording { name: format!("random seed {seed}"), step_s: 0.1, frames }
}

proptest::proptest! {
    #![proptest_config(proptest::test_runner::Config { cases: 16, ..proptest::test_runner::Config::default() })]
    /// Random traffic, every baseline: RMSE >= the mean displacement at every step, RMSE@5s >= FDE.
    #[test]
    fn rmse_at_the_last_horizon_is_at_least_the_fde_on_random_traffic(seed in proptest::prelude::any::<u64>(), n in 2usize..9) {
        let corridor = Corridor::load(&us101_corridor_file()).unwrap();
        let rec = random_recording(seed, n);
        let ids = rec.vehicle_ids();
        let samples = windows(&corridor, &rec, &WindowSettings::default(), &|id| ids.iter().position(|x| x == id).unwrap() as i64);
        proptest::prop_assert!(!samples.is_empty(), "vehicle 0 is always an ego");
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), &samples, 25, "random", &serde_json::Map::new()).unwrap();
        let data = Dataset::read(dir.path()).unwrap();
        let methods = [Method::ConstantVelocity, Method::DecayingAcceleration { tau_s: 0.3 }, Method::PhysicsOnly];
        let idx: Vec<usize> = (0..data.num_samples).collect();
        let errors = evaluate(&data, &idx, &methods, dataset_road(&corridor, 29.0), &|| {});
        assert_rmse_at_least_mean(&errors, &format!("seed {seed}, {n} vehicles"));
    }
}
