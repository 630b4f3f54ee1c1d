//! Development profiler: single-thread CPU time per planning step and fast-vs-exact gap for
//! settings variants (not part of the product; `cargo run --release --example prof`).
use mpcformer::bench::{mpc_gap, plan::advance, scenes::SceneSampler};
use mpcformer::model::PhysicsModel;
use mpcformer::mpc::MpcSettings;
use mpcformer::planner::{MpcFormerPlanner, Planner};

fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok().and_then(|s| s.split_whitespace().next()?.parse().ok()).unwrap_or(0)
}

fn main() {
    let variants: Vec<(&str, MpcSettings)> = vec![
        ("5s", MpcSettings::default()),
        ("5s-no-timing", MpcSettings { timing_search_moves: 0, ..MpcSettings::default() }),
        ("5s-1round", MpcSettings { model_iterations: 1, ..MpcSettings::default() }),
        ("3s", MpcSettings::with_horizon_s(3.0)),
    ];
    for (name, s) in variants {
        let s = MpcSettings { parallel: false, ..s };
        let mut p = MpcFormerPlanner::physics(s.clone()).unwrap();
        let mut sampler = SceneSampler::new(1);
        let (mut cpu, mut steps, mut qps, mut fb) = (0u64, 0usize, 0usize, 0usize);
        for _ in 0..40 {
            let mut scene = sampler.sample();
            p.reset();
            for _ in 0..3 {
                let t = thread_cpu_ns();
                let out = p.plan(&scene);
                cpu += thread_cpu_ns() - t;
                steps += 1;
                qps += out.stats.qp_solves;
                fb += usize::from(out.is_fallback());
                scene = advance(&scene, &out.control, s.dt);
            }
        }
        let (b, u) = p.qp_counts();
        println!("{name}: cpu {:.2} ms/step, {:.1} candidate QPs/step, solver builds {b} updates {u}, fallbacks {fb}", cpu as f64 / steps as f64 / 1e6, qps as f64 / steps as f64);
    }
    let _ = mpc_gap::GapBenchConfig::default();
    let _ = PhysicsModel::default();
}
