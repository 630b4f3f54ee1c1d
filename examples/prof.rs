use mpcformer::bench::scenes::SceneSampler;
use mpcformer::dynamics::Control;
use mpcformer::model::{PhysicsModel, SocialModel};
use mpcformer::mpc::*;
use std::time::Instant;
fn main() {
    let settings = MpcSettings { parallel: false, ..MpcSettings::default() };
    let model = PhysicsModel::default();
    let mut s = SceneSampler::new(1);
    let (mut t_pred, mut t_lin, mut t_fast, mut nc, mut nrows, mut npairs) = (0.0, 0.0, 0.0, 0, 0, 0);
    let mut fast = FastSolver::default();
    let scenes = 50;
    for _ in 0..scenes {
        let sc = s.sample();
        let u = vec![Control::zeros(); 25];
        let t = Instant::now();
        let p = model.predict(&sc, &[u.clone()]).unwrap();
        t_pred += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let tg = Targets::for_scene(&sc, &settings);
        let prob = linearise(&sc, &settings, &p[0], &u, &tg);
        t_lin += t.elapsed().as_secs_f64();
        nrows += prob.rows.len();
        npairs += prob.pairs.iter().filter(|p| !p.always_satisfied).count();
        let t = Instant::now();
        let r = fast.solve_fixed(&sc, &settings, &prob, &vec![0.0; 50]);
        t_fast += t.elapsed().as_secs_f64();
        nc += r.len();
    }
    let f = scenes as f64;
    println!("pred {:.3} ms, linearise {:.3} ms, fast {:.3} ms for {:.1} candidates ({:.3} ms/QP), rows {:.0}, active pairs {:.0}", t_pred/f*1e3, t_lin/f*1e3, t_fast/f*1e3, nc as f64/f, t_fast*1e3/nc as f64, nrows as f64/f, npairs as f64/f);
    println!("qp counts {:?}", fast.qp_counts());
    // repeated solve of the same problem: build vs update
    let sc = SceneSampler::new(1).sample();
    let u = vec![Control::zeros(); 25];
    let p = model.predict(&sc, &[u.clone()]).unwrap();
    let tg = Targets::for_scene(&sc, &settings);
    let prob = linearise(&sc, &settings, &p[0], &u, &tg);
    let mut ws = QpWorkspace::default();
    for i in 0..5 {
        let t = Instant::now();
        let r = ws.solve(&prob, &[]);
        println!("solve {i}: {:.3} ms status {:?} cost {:.2}", t.elapsed().as_secs_f64()*1e3, r.status, r.cost);
    }
    println!("{:?}", ws);
    let mut small = prob.clone();
    small.rows.truncate(100);
    let mut ws2 = QpWorkspace::default();
    for i in 0..5 {
        let t = Instant::now();
        let r = ws2.solve(&small, &[]);
        println!("box-only solve {i}: {:.3} ms status {:?} cost {:.2}", t.elapsed().as_secs_f64()*1e3, r.status, r.cost);
    }
}
#[allow(dead_code)]
fn unused() {}
