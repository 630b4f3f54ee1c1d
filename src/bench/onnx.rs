//! `bench onnx` (and the model part of `bench plan`): inference latency of the learned model
//! through [`OnnxSocialModel`] for one scene, at horizons 1, 3 and 5 s and candidate batches,
//! against the paper's encoder-decoder latency (Table 11: 51.1 / 57.4 / 59.6 ms at 1 / 3 / 5 s on
//! an RTX 3050 laptop GPU). Scenes come from the seeded [`SceneSampler`] with full 4 s histories.

use std::path::PathBuf;
use std::time::Instant;

use crate::dynamics::{Control, N_VEH};
use crate::metrics::stats;
use crate::model::onnx::{OnnxError, OnnxSettings, OnnxSocialModel};
use crate::model::SocialModel;
use crate::scene::{Scene, TH};

use crate::scene::synthetic::SceneSampler;

/// The paper's encoder-decoder latency (ms) per horizon (s), Table 11.
pub(crate) const PAPER_ENCODER_DECODER_MS: [(f64, f64); 3] = [(1.0, 51.1), (3.0, 57.4), (5.0, 59.6)];

/// What to measure.
#[derive(Debug, Clone)]
pub struct OnnxBenchOptions {
    pub model: PathBuf,
    /// Horizons in steps of 0.2 s.
    pub horizons: Vec<usize>,
    /// Candidate plans per call (the batch).
    pub batches: Vec<usize>,
    /// Timed calls per configuration (after 10 warm-up calls); the median is reported.
    pub iters: usize,
    pub threads: usize,
    pub seed: u64,
}

impl Default for OnnxBenchOptions {
    fn default() -> Self {
        Self { model: PathBuf::from("models/mpcformer.onnx"), horizons: vec![5, 15, 25], batches: vec![1, 8], iters: 200, threads: 1, seed: 1 }
    }
}

/// One measured configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxBenchRow {
    pub horizon_steps: usize,
    pub batch: usize,
    /// Median latency of one `predict` call (ms).
    pub ms_per_call: f64,
    /// `ms_per_call / batch`.
    pub ms_per_plan: f64,
    /// The paper's encoder-decoder figure at this horizon (ms), if it reports one.
    pub paper_ms: Option<f64>,
}

/// The results.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxBenchReport {
    pub model: PathBuf,
    pub threads: usize,
    pub rows: Vec<OnnxBenchRow>,
}

impl OnnxBenchReport {
    /// A plain-text table with the ratio paper / measured (how many times faster).
    pub(crate) fn render(&self) -> String {
        let mut s = format!(
            "ONNX model latency, {} (ONNX Runtime via ort, {} intra-op thread(s), CPU), median per predict call\n\
             horizon_s  batch  ms/call  ms/plan  paper_ms(GPU)  paper/measured\n",
            self.model.display(),
            self.threads
        );
        for r in &self.rows {
            let (p, ratio) = match r.paper_ms {
                Some(p) => (format!("{p:.1}"), format!("{:.1}x", p / r.ms_per_call)),
                None => ("-".into(), "-".into()),
            };
            s += &format!(
                "{:>9.1}  {:>5}  {:>7.3}  {:>7.3}  {:>13}  {:>14}\n",
                r.horizon_steps as f64 * crate::scene::MODEL_STEP_S,
                r.batch,
                r.ms_per_call,
                r.ms_per_plan,
                p,
                ratio
            );
        }
        s
    }
}

/// A sampler scene with every present vehicle's 4 s history filled (constant speed backwards).
pub fn bench_scene(seed: u64) -> Scene {
    let mut scene = SceneSampler::new(seed).sample();
    let ego = scene.ego().state;
    for i in 0..N_VEH {
        let Some(v) = scene.vehicles[i] else { continue };
        for h in 0..TH {
            let back = (TH - 1 - h) as f64 * crate::scene::MODEL_STEP_S;
            scene.history[i][h] = [v.state[0] - v.state[1] * back - ego[0], v.state[2] - ego[2], v.state[1], v.state[3], 0.0, 1.0];
        }
    }
    scene
}

/// Measures every (horizon, batch) of `opts`.
pub fn run(opts: &OnnxBenchOptions) -> Result<OnnxBenchReport, OnnxError> {
    let model = OnnxSocialModel::load(&opts.model, OnnxSettings { intra_threads: opts.threads })?;
    let scene = bench_scene(opts.seed);
    let mut rows = Vec::new();
    for &n in &opts.horizons {
        for &b in &opts.batches {
            let plans: Vec<Vec<Control>> = (0..b).map(|c| vec![Control::new(0.3 * c as f64 - 1.0, 0.01 * (c % 3) as f64); n]).collect();
            for _ in 0..10 {
                model.predict(&scene, &plans).map_err(|e| OnnxError::Input(e.to_string()))?;
            }
            let times: Vec<f64> = (0..opts.iters.max(1))
                .map(|_| {
                    let t = Instant::now();
                    let out = model.predict(&scene, &plans);
                    let dt = t.elapsed().as_secs_f64() * 1e3;
                    std::hint::black_box(out).map(|_| dt)
                })
                .collect::<Result<_, _>>()
                .map_err(|e| OnnxError::Input(e.to_string()))?;
            // The nearest-rank median: the upper middle value of an even number of calls.
            let ms = stats::quantile(&times, 0.5);
            let horizon_s = n as f64 * crate::scene::MODEL_STEP_S;
            let paper_ms = PAPER_ENCODER_DECODER_MS.iter().find(|(h, _)| (h - horizon_s).abs() < 1e-9).map(|p| p.1);
            rows.push(OnnxBenchRow { horizon_steps: n, batch: b, ms_per_call: ms, ms_per_plan: ms / b as f64, paper_ms });
        }
    }
    Ok(OnnxBenchReport { model: opts.model.clone(), threads: opts.threads, rows })
}
