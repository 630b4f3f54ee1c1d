//! `mpcformer eval-prediction`'s pipeline: open-loop prediction errors (paper Table 4) on one or
//! several datasets' splits, given the ego's true future controls: one or several ONNX models,
//! constant velocity, the decaying-acceleration baselines, physics-only and physics-IDM. Writes
//! OUT/prediction.csv and .md per dataset (OUT/<dataset>/ when there are several) and
//! OUT/table4.csv and .md side by side ([`super::table4`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::table4::{self, DatasetResult};
use super::{dataset_road, evaluate, Errors, EvalError, Method, PAPER_TABLE4};
use crate::dataset::split::{split_indices, Part};
use crate::dataset::Dataset;
use crate::model::onnx::{OnnxSettings, OnnxSocialModel};
use crate::model::PhysicsModel;
use crate::road::{us101_corridor_file, Corridor};
use crate::tools::Progress;

/// Which samples of a dataset are evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// A part of the training's 70/10/20 split by track id.
    Train,
    Validation,
    Test,
    /// Every sample (no Python needed for the split).
    All,
}

impl Split {
    /// The name written in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
            Split::All => "all",
        }
    }
}

/// What to evaluate (the arguments of `mpcformer eval-prediction`).
#[derive(Debug, Clone)]
pub struct PredictionRequest {
    /// The ONNX models; several (e.g. the training seeds of one configuration) are reported each
    /// and as mean ± sd.
    pub models: Vec<PathBuf>,
    /// The dataset directories (one block of rows each in OUT/table4.md).
    pub data: Vec<PathBuf>,
    /// Output folder.
    pub out: PathBuf,
    /// One split for every dataset, or one per dataset in its order.
    pub split: Vec<Split>,
    /// Seed of the split (as `train --split-seed`).
    pub seed: u64,
    /// Evaluate at most this many samples (the first of the split) per dataset.
    pub max_samples: Option<usize>,
    /// Speed limit in the road facts of the dataset scenes (m/s); no model uses it as a desired speed.
    pub speed_limit_mps: f64,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
    /// Time constants (s, > 0) of the decaying-acceleration baseline, one row each.
    pub accel_tau: Vec<f64>,
}

/// What was evaluated and written.
#[derive(Debug, Clone)]
pub struct PredictionReport {
    /// Per dataset, in the request's order: its `prediction.csv` text.
    pub prediction_csv: Vec<String>,
    /// `table4.csv` (every dataset side by side).
    pub table4_csv: String,
}

/// The split's sample indices of `data` (read from `dir`), at most `max`.
pub fn select(data: &Dataset, dir: &Path, split: Split, seed: u64, max: Option<usize>) -> Result<Vec<usize>, EvalError> {
    let mut idx = match split {
        Split::All => (0..data.num_samples).collect(),
        Split::Train => split_indices(dir, seed, Part::Train)?,
        Split::Validation => split_indices(dir, seed, Part::Validation)?,
        Split::Test => split_indices(dir, seed, Part::Test)?,
    };
    if let Some(m) = max {
        idx.truncate(m);
    }
    if idx.is_empty() {
        return Err(EvalError::EmptySplit { dir: dir.to_path_buf(), split });
    }
    Ok(idx)
}

fn fmt(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        String::new()
    }
}

/// The CSV text (`method,ade_1s,...,ade_5s,fde,rmse_1s,...,rmse_5s`, m: [`table4::figures`]).
pub fn csv(errors: &[Errors]) -> String {
    let mut s = format!("method,{}\n", table4::FIGURE_NAMES.join(","));
    for e in errors {
        let cells: Vec<String> = table4::figures(e).iter().map(|x| fmt(*x)).collect();
        let _ = writeln!(s, "{},{}", e.method, cells.join(","));
    }
    s
}

/// Short label of a dataset directory (its last path component).
fn label(dir: &Path) -> String {
    dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// Writes `text` to `file`.
fn write(file: &Path, text: &str) -> Result<(), EvalError> {
    std::fs::write(file, text).map_err(|source| EvalError::Io { action: "writing", file: file.to_path_buf(), source })
}

fn create_dir(dir: &Path) -> Result<(), EvalError> {
    std::fs::create_dir_all(dir).map_err(|source| EvalError::Io { action: "creating", file: dir.to_path_buf(), source })
}

/// Evaluates every model and baseline on every dataset of `req` and writes the tables (see the
/// module docs). `progress` hears of each dataset ([`Progress::Start`] with its samples, a
/// [`Progress::Step`] per sample, [`Progress::Done`]).
pub fn evaluate_prediction(req: &PredictionRequest, progress: &(dyn Fn(Progress) + Sync)) -> Result<PredictionReport, EvalError> {
    if req.split.len() != 1 && req.split.len() != req.data.len() {
        return Err(EvalError::Request(format!(
            "--split: {} values for {} --data directories (give one for all, or one per directory)",
            req.split.len(),
            req.data.len()
        )));
    }
    if let Some(bad) = req.accel_tau.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        return Err(EvalError::Request(format!("--accel-tau {bad}: each time constant must be a positive number of seconds")));
    }
    let corridor = Corridor::load(&us101_corridor_file())?;
    let mut labels: Vec<String> = req.data.iter().map(|d| label(d)).collect();
    for i in 0..labels.len() {
        if labels[..i].contains(&labels[i]) {
            labels[i] = format!("{}_{}", labels[i], i + 1);
        }
    }
    let models = req.models.iter().map(|m| OnnxSocialModel::load(m, OnnxSettings { intra_threads: req.threads })).collect::<Result<Vec<_>, _>>()?;
    let model_names: Vec<String> = if models.len() == 1 {
        vec!["mpcformer-onnx".into()]
    } else {
        let stems: Vec<String> = req.models.iter().map(|m| m.file_stem().map_or(String::new(), |s| s.to_string_lossy().into_owned())).collect();
        (0..stems.len())
            .map(|i| {
                if stems[..i].contains(&stems[i]) {
                    format!("mpcformer-onnx[{}_{}]", stems[i], i + 1)
                } else {
                    format!("mpcformer-onnx[{}]", stems[i])
                }
            })
            .collect()
    };
    create_dir(&req.out)?;
    let mut results = Vec::new();
    let mut prediction_csv = Vec::new();
    for (d, dir) in req.data.iter().enumerate() {
        let split = req.split[if req.split.len() == 1 { 0 } else { d }];
        let data = Dataset::read(dir).map_err(|source| EvalError::Read { dir: dir.clone(), source })?;
        let idx = select(&data, dir, split, req.seed, req.max_samples)?;
        let physics = PhysicsModel { geom: models[0].info().geometry, ..PhysicsModel::default() };
        let mut methods: Vec<Method> =
            models.iter().zip(&model_names).map(|(m, name)| Method::Social { name: name.clone(), model: m, geometry: m.info().geometry }).collect();
        methods.push(Method::ConstantVelocity);
        methods.extend(req.accel_tau.iter().map(|&tau_s| Method::DecayingAcceleration { tau_s }));
        methods.push(Method::PhysicsOnly);
        methods.push(Method::Social { name: "physics-idm".into(), model: &physics, geometry: physics.geom });
        progress(Progress::Start { steps: idx.len() as u64 });
        let mut errors = evaluate(&data, &idx, &methods, dataset_road(&corridor, req.speed_limit_mps), &|| progress(Progress::Step));
        progress(Progress::Done);
        let out = if req.data.len() == 1 { req.out.clone() } else { req.out.join(&labels[d]) };
        create_dir(&out)?;
        let csv_text = csv(&errors);
        write(&out.join("prediction.csv"), &csv_text)?;
        write(&out.join("prediction.md"), &prediction_markdown(req, &models[0], &data, dir, split, idx.len(), &errors))?;
        prediction_csv.push(csv_text);
        let baselines = errors.split_off(models.len());
        results.push(DatasetResult { label: labels[d].clone(), split: split.name().into(), samples: idx.len(), models: errors, baselines });
    }
    let table4_csv = table4::csv(&results);
    write(&req.out.join("table4.csv"), &table4_csv)?;
    let files: Vec<String> = req.models.iter().map(|m| m.display().to_string()).collect();
    write(&req.out.join("table4.md"), &table4::markdown(&results, &files))?;
    Ok(PredictionReport { prediction_csv, table4_csv })
}

/// The per-dataset report (`prediction.md`).
fn prediction_markdown(
    req: &PredictionRequest,
    model: &OnnxSocialModel,
    data: &Dataset,
    dir: &Path,
    split: Split,
    samples: usize,
    errors: &[Errors],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Open-loop prediction errors (paper Table 4 analogue)\n");
    let _ = writeln!(
        md,
        "Model{} `{}` (trained on: {}), dataset `{}` (source `{}`), split `{:?}` (seed {}), {} samples, horizon {} steps of 0.2 s. \
         Errors are (s, y) displacements in m of the present neighbours, given the ego's true future controls; \
         points without ground truth are skipped; RMSE@T is at exactly T.\n",
        if req.models.len() > 1 { "s" } else { "" },
        req.models.iter().map(|m| m.display().to_string()).collect::<Vec<_>>().join("`, `"),
        model.info().trained_on.as_deref().unwrap_or("nothing (untrained)"),
        dir.display(),
        data.manifest.get("source").and_then(|v| v.as_str()).unwrap_or("?"),
        split,
        req.seed,
        samples,
        data.horizon_steps
    );
    let _ = writeln!(
        md,
        "## Measured here\n\n| Method | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE | RMSE@1s | RMSE@2s | RMSE@3s | RMSE@4s | RMSE@5s | points | failed |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for e in errors {
        let cells: Vec<String> = table4::figures(e).iter().map(|x| fmt(*x)).collect();
        let _ = writeln!(md, "| {} | {} | {} | {} |", e.method, cells.join(" | "), e.points(), e.failed);
    }
    let _ = writeln!(md, "\n## Paper Table 4 (NGSIM US-101, as published)\n\n| Approach | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE |\n|---|---|---|---|---|---|---|");
    for (name, v) in PAPER_TABLE4 {
        let cells: Vec<String> = v.iter().map(|x| x.map_or("-".into(), |x| format!("{x:.2}"))).collect();
        let _ = writeln!(md, "| {name} | {} |", cells.join(" | "));
    }
    let _ = writeln!(md, "\n## RMSE on NGSIM in the literature (as published)\n\n| Approach | RMSE@1s | RMSE@2s | RMSE@3s | RMSE@4s | RMSE@5s | Source |\n|---|---|---|---|---|---|---|");
    for (name, v, source) in table4::LITERATURE_RMSE {
        let cells: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
        let _ = writeln!(md, "| {name} | {} | {source} |", cells.join(" | "));
    }
    let _ = writeln!(md, "\nThe paper's and the literature's figures are on NGSIM with their own processing; the measured ones on the dataset above. Not the same data.");
    md
}
