use mpcformer::bench::scenes::*;
use mpcformer::dynamics::{bicycle, N_VEH, S, V, Y, PSI};
use mpcformer::mpc::*;
use mpcformer::planner::{MpcFormerPlanner, Planner};
fn main() {
    let settings = MpcSettings::default();
    let mut p = MpcFormerPlanner::physics(settings.clone()).unwrap();
    let v = 22.0;
    let mut vehicles = [Some(car(100.0, v, lane_centre(2))), None, None, None, None, None, None];
    vehicles[5] = Some(car(104.0, v, lane_centre(1)));
    vehicles[6] = Some(car(95.0, v, lane_centre(1)));
    vehicles[1] = Some(car(130.0, v, lane_centre(2)));
    let geom = bicycle::VehicleGeometry::default();
    for step in 0..40 {
        let scene = corridor_scene(vehicles, lane_centre(1), false);
        let out = p.plan(&scene);
        let e = scene.ego().state;
        println!("{step}: {:?} u=({:.2},{:.4}) s={:.1} v={:.2} y={:.2} psi={:.3} feas {} / {}", out.status, out.control[0], out.control[1], e[S], e[V], e[Y], e[PSI], out.stats.feasible, out.stats.candidates);
        for (i, vv) in vehicles.iter_mut().enumerate() {
            let Some(vv) = vv else { continue };
            let prev = vv.state;
            if i == 0 { vv.state = bicycle::step(&geom, &vv.state, &out.control, 0.2); } else { vv.state[S] += vv.state[V] * 0.2; }
            vv.state_prev = prev;
        }
        let _ = N_VEH;
    }
}
