//! The learned social model through real ONNX Runtime (libonnxruntime 1.31.1 of the project venv):
//! parity with the Python onnxruntime outputs of models/test/tiny.onnx (schema version 2, one
//! scene shared by the plans; tests/fixtures/onnx_tiny_io.json, |got - want| <= 1e-4) and of
//! models/test/tiny_v1.onnx (version 1, the scene repeated per plan; onnx_tiny_v1_io.json), the
//! batched `SocialModel` path from a `Scene` (both layouts predict the same), the contract check
//! naming every mismatch of models/test/mismatch.onnx, and a NaN output (models/test/nan.onnx)
//! becoming an error. The two hand-built files come from `python -m scripts.model.make_bad_models`.

use std::path::{Path, PathBuf};

use mpcformer::dynamics::{Control, State, N_VEH};
use mpcformer::model::onnx::{OnnxError, OnnxInputs, OnnxSettings, OnnxSocialModel, SceneLayout};
use mpcformer::model::{ModelError, SocialModel};
use mpcformer::scene::{RoadFacts, Scene, SceneVehicle, F_MAP, F_VEH, MAP_LANES, MAP_POINTS, TH};
use serde_json::Value;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

struct T {
    shape: Vec<usize>,
    data: Vec<f64>,
}

fn tensor(v: &Value) -> T {
    let shape = v["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
    let data = v["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| match x {
            Value::Bool(b) => f64::from(u8::from(*b)),
            x => x.as_f64().unwrap(),
        })
        .collect();
    T { shape, data }
}

fn fixture_file(file: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(repo(file)).unwrap()).unwrap()
}

fn fixture() -> Value {
    fixture_file("tests/fixtures/onnx_tiny_io.json")
}

fn load(file: &str) -> OnnxSocialModel {
    OnnxSocialModel::load(&repo(file), OnnxSettings::default()).unwrap_or_else(|e| panic!("{file} must load: {e}"))
}

fn tiny() -> OnnxSocialModel {
    load("models/test/tiny.onnx")
}

fn inputs_of(case: &Value) -> OnnxInputs {
    let traj = tensor(&case["inputs"]["traj"]);
    let map = tensor(&case["inputs"]["map"]);
    let mask = tensor(&case["inputs"]["mask"]);
    let u = tensor(&case["inputs"]["u_ego"]);
    OnnxInputs {
        batch: u.shape[0],
        scenes: traj.shape[0],
        horizon: u.shape[1],
        traj: traj.data.iter().map(|&x| x as f32).collect(),
        map: map.data.iter().map(|&x| x as f32).collect(),
        mask: mask.data.iter().map(|&x| x != 0.0).collect(),
        u_ego: u.data.iter().map(|&x| x as f32).collect(),
    }
}

fn assert_close(name: &str, case: &str, got: &[f64], want: &T, tol: f64) {
    assert_eq!(got.len(), want.data.len(), "{case}/{name}: length");
    let (worst, at) =
        got.iter().zip(&want.data).enumerate().map(|(i, (g, w))| ((g - w).abs(), i)).fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
    assert!(worst <= tol, "{case}/{name}: max |got - want| = {worst} at flat index {at} (tolerance {tol})");
}

#[test]
fn tiny_models_of_both_layouts_reproduce_their_onnxruntime_fixtures() {
    for (file, fixture, layout) in [
        ("models/test/tiny.onnx", "tests/fixtures/onnx_tiny_io.json", SceneLayout::Shared),
        ("models/test/tiny_v1.onnx", "tests/fixtures/onnx_tiny_v1_io.json", SceneLayout::PerPlan),
    ] {
        let model = load(file);
        assert_eq!(model.info().layout, layout, "{file}");
        reproduces_fixture(&model, &fixture_file(fixture));
    }
}

fn reproduces_fixture(model: &OnnxSocialModel, fx: &Value) {
    let tol = fx["tolerance_abs"].as_f64().unwrap();
    assert_eq!(tol, 1e-4);
    assert_eq!(model.info().geometry.l_f, 1.4);
    assert_eq!(model.info().trained_on, None);
    for case in fx["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let out = model.infer(&inputs_of(case)).unwrap();
        let o = &case["outputs"];
        let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        assert_close("C", name, &f(&out.c), &tensor(&o["C"]), tol);
        assert_close("B_ego", name, &f(&out.b_ego), &tensor(&o["B_ego"]), tol);
        assert_close("B_surr", name, &f(&out.b_surr), &tensor(&o["B_surr"]), tol);
        assert_close("mu", name, &f(&out.mu), &tensor(&o["mu"]), tol);
        assert_close("sigma", name, &f(&out.sigma), &tensor(&o["sigma"]), tol);
        assert_close("prob", name, &f(&out.prob), &tensor(&o["prob"]), tol);
    }
}

/// A `Scene` holding the fixture's batch element `b` (states are irrelevant to the network).
fn scene_of(case: &Value, b: usize) -> Scene {
    let traj = tensor(&case["inputs"]["traj"]);
    let map = tensor(&case["inputs"]["map"]);
    let mask = tensor(&case["inputs"]["mask"]);
    let st = State::new(0.0, 20.0, 5.49, 0.0);
    let veh = SceneVehicle { state: st, state_prev: st, length_m: 4.8, width_m: 1.9 };
    let mut scene = Scene {
        time_s: 0.0,
        vehicles: std::array::from_fn(|i| (mask.data[b * N_VEH + i] != 0.0).then_some(veh)),
        history: [[[0.0; F_VEH]; TH]; N_VEH],
        maps: [[[[0.0; F_MAP]; MAP_POINTS]; MAP_LANES]; N_VEH],
        road: RoadFacts {
            y_right_edge_m: 0.0,
            y_left_edge_m: 18.3,
            speed_limit_mps: 29.0,
            route_lane_y_m: 1.83,
            lanes: mpcformer::scene::Lanes::uniform(0.0, 3.66, 5),
        },
    };
    for i in 0..N_VEH {
        for h in 0..TH {
            for f in 0..F_VEH {
                scene.history[i][h][f] = traj.data[((b * N_VEH + i) * TH + h) * F_VEH + f];
            }
        }
        for l in 0..MAP_LANES {
            for p in 0..MAP_POINTS {
                for f in 0..F_MAP {
                    scene.maps[i][l][p][f] = map.data[(((b * N_VEH + i) * MAP_LANES + l) * MAP_POINTS + p) * F_MAP + f];
                }
            }
        }
    }
    scene
}

/// `predict` packs the scene once and the candidates as the batch (one run) and unpacks per
/// candidate: the fixture's scene with its plan 1 reproduces the fixture, and a different plan in
/// the other batch slot does not disturb it. The version-1 file (the same seeded network, the
/// scene repeated per plan) predicts the same.
#[test]
fn predict_batches_candidate_plans_over_one_scene() {
    let fx = fixture();
    let case = &fx["cases"][0];
    let u = tensor(&case["inputs"]["u_ego"]);
    let n = u.shape[1];
    let plan = |b: usize| -> Vec<Control> { (0..n).map(|k| Control::new(u.data[(b * n + k) * 2], u.data[(b * n + k) * 2 + 1])).collect() };
    let scene = scene_of(case, 0);
    let model = tiny();
    let other: Vec<Control> = vec![Control::new(2.5, 0.05); n];
    let preds = model.predict(&scene, &[other, plan(1)]).unwrap();
    assert_eq!(preds.len(), 2);
    let want_c = tensor(&case["outputs"]["C"]);
    let per = n * N_VEH * N_VEH * 16;
    let want1 = T { shape: vec![], data: want_c.data[per..2 * per].to_vec() };
    assert_close("C", "predict/scene1", &preds[1].matrices.c, &want1, 1e-4);
    let mu = tensor(&case["outputs"]["mu"]);
    let prob = tensor(&case["outputs"]["prob"]);
    let per_mode = n * 12;
    for m in 0..3 {
        let want = T { shape: vec![], data: mu.data[(3 + m) * per_mode..(4 + m) * per_mode].to_vec() };
        assert_close("mu", "predict/scene1", &preds[1].modes[m].mu, &want, 1e-4);
        assert!((preds[1].modes[m].prob - prob.data[3 + m]).abs() <= 1e-4);
    }
    // The other plan's reactions differ (the decoder reads u_ego).
    assert!(preds[0].modes[0].mu.iter().zip(&preds[1].modes[0].mu).any(|(a, b)| (a - b).abs() > 1e-4));
    let v1 = load("models/test/tiny_v1.onnx").predict(&scene, &[vec![Control::new(2.5, 0.05); n], plan(1)]).unwrap();
    for (p1, p2) in v1.iter().zip(&preds) {
        let want = T { shape: vec![], data: p2.matrices.c.clone() };
        assert_close("C", "v1 vs v2", &p1.matrices.c, &want, 1e-4);
        for m in 0..3 {
            assert_close("mu", "v1 vs v2", &p1.modes[m].mu, &T { shape: vec![], data: p2.modes[m].mu.clone() }, 1e-4);
        }
    }
    assert_eq!(model.planner_name(), "mpcformer");
    // Unequal plans are refused before any run.
    let e = model.predict(&scene, &[vec![Control::zeros(); 3], vec![Control::zeros(); 2]]).unwrap_err();
    assert!(matches!(e, ModelError::PlanLength { candidate: 1, .. }), "{e}");
}

#[test]
fn mismatched_model_is_rejected_with_every_problem_named() {
    let file = repo("models/test/mismatch.onnx");
    let e = OnnxSocialModel::load(&file, OnnxSettings::default()).unwrap_err();
    let OnnxError::Contract { problems, .. } = &e else { panic!("expected a contract error, got {e}") };
    let text = e.to_string();
    assert!(text.contains("mismatch.onnx"), "{text}");
    let expect = [
        "input `traj`: dim 3 expected 6, found 5",
        "input `mask`: dim 0 expected dynamic, found fixed 1",
        "output `C`: missing",
        "output `C_blocks`: not in the contract",
        "output `mu`: dim 1 expected 3, found 2",
        "output `sigma`: dim 1 expected 3, found 2",
        "output `prob`: dim 1 expected 3, found 2",
        "metadata `mpcformer`.dt: expected 0.2, found 0.1",
        "metadata `mpcformer`.num_modes: expected 3, found 2",
        "metadata `mpcformer`.linearisation: expected \"current-speed\", found nothing (field missing)",
    ];
    for want in expect {
        assert!(problems.iter().any(|p| p.starts_with(want)), "missing problem `{want}` in:\n{text}");
    }
    assert_eq!(problems.len(), expect.len(), "{text}");
}

#[test]
fn missing_and_broken_files_are_clear_errors() {
    let e = OnnxSocialModel::load(&repo("models/test/no_such_model.onnx"), OnnxSettings::default()).unwrap_err();
    assert!(e.to_string().contains("no_such_model.onnx") && e.to_string().contains("no such file"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("garbage.onnx");
    std::fs::write(&bad, b"not an onnx file").unwrap();
    let e = OnnxSocialModel::load(&bad, OnnxSettings::default()).unwrap_err();
    assert!(matches!(e, OnnxError::Load { .. }) && e.to_string().contains("garbage.onnx"), "{e}");
}

#[test]
fn nan_output_is_a_model_error() {
    let model = OnnxSocialModel::load(&repo("models/test/nan.onnx"), OnnxSettings { intra_threads: 2 }).expect("nan.onnx follows the contract");
    let fx = fixture();
    let scene = scene_of(&fx["cases"][1], 0);
    let e = model.predict(&scene, &[vec![Control::new(0.5, 0.0); 5]]).unwrap_err();
    match &e {
        ModelError::NonFinite { tensor, index, value } => {
            assert_eq!(*tensor, "C");
            assert_eq!(index, &vec![0, 0, 0, 0, 0, 0]);
            assert!(value.is_nan());
        }
        other => panic!("expected NonFinite, got {other}"),
    }
}

/// Issue 27, probe 3: finite outputs far outside the contract's bounds were used as
/// predictions. Each hand-built model (scripts/model/make_bad_models.py) is now an error naming
/// the output, the bound and where.
#[test]
fn outputs_outside_the_contracts_bounds_are_model_errors_naming_the_output() {
    let fx = fixture();
    let scene = scene_of(&fx["cases"][1], 0);
    for (file, tensor, bound, value) in [
        ("out_of_bounds_C.onnx", "C", "|C| <= 0.5", 1e30),
        ("out_of_bounds_B_ego.onnx", "B_ego", "|B_ego| <= 0.5", 1e30),
        ("negative_sigma.onnx", "sigma", "sigma > 0", -1.0),
        ("zero_prob.onnx", "prob", "the modes' prob sum to 1", 0.0),
    ] {
        let model = OnnxSocialModel::load(&repo(&format!("models/test/{file}")), OnnxSettings::default()).expect("follows the interface");
        let e = model.predict(&scene, &[vec![Control::new(0.5, 0.0); 5]]).unwrap_err();
        match &e {
            ModelError::OutOfBounds { tensor: t, bound: b, value: v, index } => {
                assert!(*t == tensor && b.starts_with(bound), "{file}: {e}");
                assert!((v - value).abs() <= 1e-6 * value.abs().max(1.0), "{file}: {e}");
                assert!(index.iter().all(|i| *i == 0), "the first value: {index:?}");
            }
            other => panic!("{file}: expected OutOfBounds, got {other}"),
        }
        assert!(e.to_string().contains(&format!("model output `{tensor}` is outside the contract's bounds ({bound}")), "{e}");
    }
}

/// Raw inputs whose scene count does not fit the file's layout are refused before any run.
#[test]
fn inputs_of_the_wrong_layout_are_refused() {
    let fx = fixture();
    let mut inputs = inputs_of(&fx["cases"][0]);
    assert_eq!((inputs.batch, inputs.scenes), (2, 1));
    let per_scene = inputs.traj.len();
    inputs.traj.extend_from_within(..per_scene);
    let per_map = inputs.map.len();
    inputs.map.extend_from_within(..per_map);
    inputs.mask.extend_from_within(..7);
    inputs.scenes = 2;
    let e = tiny().infer(&inputs).unwrap_err();
    assert!(matches!(e, OnnxError::Input(_)) && e.to_string().contains("2 scene(s) for batch 2"), "{e}");
    inputs.scenes = 3;
    let e = tiny().infer(&inputs).unwrap_err();
    assert!(e.to_string().contains("expected 1 (shared) or 2"), "{e}");
}
