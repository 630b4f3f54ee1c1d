//! The Rust eq. 13 against the shared numeric fixture tests/fixtures/social_dynamics_fixture.json
//! (independent float64 numpy assembly of the full matrices, models/README.md section 2),
//! tolerance 1e-9, with the contract's l_f = l_r = 1.4 m and the current-speed linearisation.
//!
//! Compared: the present vehicles' states at every step. Empty slots are not compared: the
//! contract gives them no meaning ("carry no meaning"); the Rust step writes zeros there while
//! the reference evolves them by physics with zero control.

use std::path::Path;

use mpcformer::dynamics::{rollout_linear, Control, SocialMatrices, StackedState, VehicleGeometry, N_NEIGHBOURS, N_VEH};
use serde_json::Value;

fn flat(v: &Value, out: &mut Vec<f64>) {
    match v {
        Value::Array(a) => a.iter().for_each(|x| flat(x, out)),
        x => out.push(x.as_f64().unwrap()),
    }
}

fn flat_of(v: &Value) -> Vec<f64> {
    let mut out = Vec::new();
    flat(v, &mut out);
    out
}

fn load() -> Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/social_dynamics_fixture.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn run(fx: &Value, learned: bool) -> Vec<StackedState> {
    let n = fx["steps"].as_u64().unwrap() as usize;
    let dt = fx["dt"].as_f64().unwrap();
    let geom = VehicleGeometry { l_f: fx["l_f"].as_f64().unwrap(), l_r: fx["l_r"].as_f64().unwrap() };
    let mask: [bool; N_VEH] = std::array::from_fn(|i| fx["mask"][i].as_bool().unwrap());
    let x0 = StackedState::from_column_slice(&flat_of(&fx["x_now"]));
    let xp = StackedState::from_column_slice(&flat_of(&fx["x_prev"]));
    let v_lin: [f64; N_VEH] = std::array::from_fn(|i| x0[4 * i + 1]);
    for i in 0..N_VEH {
        assert_eq!(fx["linearisation_speeds"][i].as_f64().unwrap(), v_lin[i]);
    }
    let social = if learned {
        SocialMatrices::from_parts(n, flat_of(&fx["C"]), flat_of(&fx["B_ego"]), flat_of(&fx["B_surr"])).expect("fixture sizes")
    } else {
        SocialMatrices::zeros(n)
    };
    let u_ego: Vec<Control> = (0..n).map(|k| Control::new(fx["u_ego"][k][0].as_f64().unwrap(), fx["u_ego"][k][1].as_f64().unwrap())).collect();
    let u_surr: Vec<[Control; N_NEIGHBOURS]> = (0..n)
        .map(|k| {
            std::array::from_fn(|j| {
                if learned {
                    Control::new(fx["u_surr"][k][j][0].as_f64().unwrap(), fx["u_surr"][k][j][1].as_f64().unwrap())
                } else {
                    Control::zeros()
                }
            })
        })
        .collect();
    rollout_linear(&geom, dt, &mask, &x0, &xp, &vec![v_lin; n], &social, &u_surr, &u_ego)
}

fn compare(fx: &Value, key: &str, xs: &[StackedState]) {
    let tol = fx["tolerance_abs"].as_f64().unwrap();
    let mask: Vec<bool> = (0..N_VEH).map(|i| fx["mask"][i].as_bool().unwrap()).collect();
    let names = ["s", "v", "y", "psi"];
    for (k, want) in fx[key].as_array().unwrap().iter().enumerate() {
        let want = flat_of(want);
        for i in (0..N_VEH).filter(|&i| mask[i]) {
            for c in 0..4 {
                let (g, w) = (xs[k + 1][4 * i + c], want[4 * i + c]);
                assert!((g - w).abs() <= tol, "{key}: step {} slot {i} {}: rust {g} vs fixture {w}", k + 1, names[c]);
            }
        }
    }
}

#[test]
fn learned_rollout_matches_the_fixture() {
    let fx = load();
    assert_eq!(fx["tolerance_abs"].as_f64().unwrap(), 1e-9);
    compare(&fx, "expected_x", &run(&fx, true));
}

#[test]
fn physics_only_rollout_matches_the_fixture() {
    let fx = load();
    compare(&fx, "expected_x_physics_only", &run(&fx, false));
}
