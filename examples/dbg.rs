//! Development helper: prints one mpc-gap scene's fast and exact solutions
//! (`cargo run --release --example dbg -- <scene index> [seed]`).
use mpcformer::bench::scenes::*;
use mpcformer::dynamics::{Control, N_VEH, S, V, Y};
use mpcformer::model::{PhysicsModel, SocialModel};
use mpcformer::mpc::fast::cheapest;
use mpcformer::mpc::*;
fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (want, seed) = (args[0], args.get(1).copied().unwrap_or(2) as u64);
    let settings = MpcSettings { parallel: false, ..MpcSettings::default() };
    let n = settings.horizon_steps;
    let model = PhysicsModel::default();
    let mut sampler = SceneSampler::new(seed);
    let scene = (0..=want).map(|_| sampler.sample()).last().unwrap();
    let u_ref = vec![Control::zeros(); n];
    let pred = model.predict(&scene, &[u_ref.clone()]).unwrap();
    let targets = Targets::for_scene(&scene, &settings);
    let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
    let res = FastSolver::default().solve_fixed(&scene, &settings, &prob, &vec![0.0; 2 * n]);
    let f = cheapest(&res).map(|c| c.solution.clone());
    let e = solve_exact(&prob, 20000, None);
    let ego = scene.ego();
    println!("ego v {:.1} y {:.2}; y_des {:.2}; exact {:?} {:?}, fast {:?}", ego.state[V], ego.state[Y], targets.y_des, e.status, e.best.as_ref().map(|b| b.cost), f.as_ref().map(|b| b.cost));
    for j in 1..N_VEH { if let Some(v) = scene.vehicles[j] { println!("  slot {j}: ds {:.1} v {:.1} y {:.2}", v.state[S]-ego.state[S], v.state[V], v.state[Y]); } }
    let show = |u: &[f64], what: &str| {
        let y: Vec<String> = (1..=n).map(|k| format!("{:.1}", prob.pred.entry(k, Y, u))).collect();
        let s: Vec<String> = (1..=n).map(|k| format!("{:.0}", prob.pred.entry(k, S, u) - ego.state[S])).collect();
        println!(" {what} y {}\n {what} s {}", y.join(" "), s.join(" "));
    };
    if let Some(b) = &e.best { show(&b.u, "exact"); for (pi, p) in prob.pairs.iter().enumerate() { if !p.always_satisfied && prob.pair_violation(pi, &b.u) > -0.05 { let (ds, dy) = prob.pair_offsets(pi, &b.u); println!("   exact tight slot {} k {} ds {:.2} dy {:.2}", p.slot, p.k, ds, dy); } } }
    if let Some(b) = &f { show(&b.u, "fast "); }
    let mut best: Vec<_> = res.iter().filter(|c| c.solution.is_solved()).collect();
    best.sort_by(|a, b| a.solution.cost.total_cmp(&b.solution.cost));
    for c in best.iter().take(6) { println!("   cand {} start {} end {} shift {:?}: {:.1}", c.manoeuvre, c.manoeuvre.start_step, c.manoeuvre.end_step, c.manoeuvre.enter_shift, c.solution.cost); }
    println!("   {} candidates, {} solved", res.len(), best.len());
    for c in &res {
        let sides = mpcformer::mpc::fast::manoeuvre_sides(&scene, &prob, &c.manoeuvre, &vec![0.0; 2 * n]);
        let rows: Vec<_> = sides.iter().map(|(i, sd)| prob.side_row(*i, *sd)).collect();
        let joint = QpWorkspace::default().solve(&prob, &rows);
        let bare = QpWorkspace::default().solve(&prob, &[]);
        println!("   cand {} start {} end {}: separable {:?}, joint {:?}, no-collision {:?}", c.manoeuvre, c.manoeuvre.start_step, c.manoeuvre.end_step, c.solution.status, joint.status, bare.status);
        if c.manoeuvre.lane_change == 0 { for (i, sd) in &sides { let p = &prob.pairs[*i]; if (p.slot != 1 && p.slot != 2 && matches!(sd, Side::EgoAhead | Side::EgoBehind)) || p.k <= 1 { println!("      slot {} k {} {:?} ds {:.2} dy {:.2}", p.slot, p.k, sd, p.ds.c, p.dy.c); } } }
    }
}
