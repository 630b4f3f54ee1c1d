use mpcformer::bench::scenes::*;
use mpcformer::dynamics::bicycle;
use mpcformer::mpc::MpcSettings;
use mpcformer::planner::{MpcFormerPlanner, Planner};

#[test]
fn quick() {
    let mut p = MpcFormerPlanner::physics(MpcSettings::default()).unwrap();
    let mut ego = car(0.0, 15.0, lane_centre(2));
    for step in 0..30 {
        let sc = corridor_scene([Some(ego), None, None, None, None, None, None], lane_centre(1), false);
        let t = std::time::Instant::now();
        let out = p.plan(&sc);
        let dt = t.elapsed().as_secs_f64()*1e3;
        println!("step {step} {:?} u={:?} v={:.2} y={:.2} psi={:.3} ms={dt:.1} stats={:?}", out.status, out.control.as_slice(), ego.state[1], ego.state[2], ego.state[3], out.stats);
        let prev = ego.state;
        ego.state = bicycle::step(&Default::default(), &ego.state, &out.control, 0.2);
        ego.state_prev = prev;
    }
    println!("qp counts {:?}", p.qp_counts());
}
