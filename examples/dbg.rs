use mpcformer::bench::scenes::*;
use mpcformer::dynamics::{Control, N_VEH, S, V, Y};
use mpcformer::model::{PhysicsModel, SocialModel};
use mpcformer::mpc::fast::{cheapest, manoeuvre_sides};
use mpcformer::mpc::*;
fn main() {
    let settings = MpcSettings { horizon_steps: 25, parallel: false, ..MpcSettings::default() };
    let model = PhysicsModel::default();
    let mut sampler = SceneSampler::new(2);
    let mut fast = FastSolver::default();
    for i in 0..100 {
        let scene = sampler.sample();
        let u_ref = vec![Control::zeros(); 25];
        let pred = model.predict(&scene, &[u_ref.clone()]).unwrap();
        let targets = Targets::for_scene(&scene, &settings);
        let prob = linearise(&scene, &settings, &pred[0], &u_ref, &targets);
        let res = fast.solve_fixed(&scene, &settings, &prob, &[0.0; 50]);
        let f = cheapest(&res).map(|c| c.solution.clone());
        let e = solve_exact(&prob, 5000, None);
        if let (Some(f), Some(eb)) = (&f, &e.best) {
            if f.cost > eb.cost * 1.001 && (i == 37 || i == 33) {
                println!("scene {i}: fast {} exact {} nodes {}", f.cost, eb.cost, e.nodes);
                let ego = scene.ego();
                println!(" ego s {:.1} v {:.1} y {:.2} ; y_des {:.2} v_des {:.1}", ego.state[S], ego.state[V], ego.state[Y], targets.y_des, targets.v_des);
                for j in 1..N_VEH { if let Some(v) = scene.vehicles[j] { println!("  slot {j}: ds {:.1} v {:.1} y {:.2}", v.state[S]-ego.state[S], v.state[V], v.state[Y]); } }
                let ye: Vec<String> = (1..=25).map(|k| format!("{:.2}", prob.pred.entry(k, Y, &eb.u))).collect();
                let yf: Vec<String> = (1..=25).map(|k| format!("{:.2}", prob.pred.entry(k, Y, &f.u))).collect();
                let se: Vec<String> = (1..=25).map(|k| format!("{:.1}", prob.pred.entry(k, S, &eb.u)-ego.state[S])).collect();
                let sf: Vec<String> = (1..=25).map(|k| format!("{:.1}", prob.pred.entry(k, S, &f.u)-ego.state[S])).collect();
                println!(" exact y {:?}\n fast  y {:?}\n exact s {:?}\n fast  s {:?}", ye, yf, se, sf);
                for c in &res { println!("   cand {} end {} : {:?} {:.1}", c.manoeuvre, c.manoeuvre.end_step, c.solution.status, c.solution.cost); }
                // pairs binding in exact
                for (pi, p) in prob.pairs.iter().enumerate() { let (ds, dy) = prob.pair_offsets(pi, &eb.u); if prob.pair_violation(pi, &eb.u) > -0.05 && !p.always_satisfied { println!("   exact tight pair slot {} k {} ds {:.2} dy {:.2}", p.slot, p.k, ds, dy); } }
                for c in &res { if false { let sides = manoeuvre_sides(&scene, &prob, &c.manoeuvre, &vec![0.0;50]); for (pi, sd) in sides.iter().take(200) { let p = &prob.pairs[*pi]; if p.k <= 3 { println!("     side slot {} k {} {:?} ds.c {:.2} sref {:.2} yref {:.2}", p.slot, p.k, sd, p.ds.c, p.s_ref, p.y_ref); } } } }
            }
        }
    }
}
