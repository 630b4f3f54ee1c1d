//! `mpcformer eval-prediction`: open-loop prediction errors (paper Table 4) on one or several
//! datasets' splits, given the ego's true future controls: one or several ONNX models, constant
//! velocity, physics-only and physics-IDM. Writes OUT/prediction.csv and .md per dataset and
//! OUT/table4.csv and .md side by side ([`crate::eval::table4`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use indicatif::{ProgressBar, ProgressStyle};

use crate::dataset::split::{split_indices, Part};
use crate::dataset::Dataset;
use crate::eval::table4::{self, DatasetResult};
use crate::eval::{default_road, evaluate, Errors, Method, PAPER_TABLE4};
use crate::model::onnx::{OnnxSettings, OnnxSocialModel};
use crate::model::PhysicsModel;

/// Which samples to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    Train,
    Validation,
    Test,
    /// Every sample (no Python needed for the split).
    All,
}

/// Arguments of `mpcformer eval-prediction`.
#[derive(Debug, clap::Args)]
pub struct EvalPredictionArgs {
    /// The ONNX model(s); several (e.g. the training seeds of one configuration) are reported each
    /// and as mean ± sd.
    #[arg(long, required = true, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// The dataset directory (or several: one block of rows each in OUT/table4.md).
    #[arg(long, required = true, num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Split part (the training's 70/10/20 split by track id with --seed): one for every
    /// dataset, or one per --data in its order (e.g. `--split test all` for NGSIM held-out
    /// vehicles and a SUMO recording of unseen seeds).
    #[arg(long, value_enum, num_args = 1.., default_values_t = [SplitArg::Test])]
    pub split: Vec<SplitArg>,
    /// Seed of the split (as `train --split-seed`, default 0).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluate at most this many samples (the first of the split) per dataset.
    #[arg(long)]
    pub max_samples: Option<usize>,
    /// Speed limit in the road facts of the dataset scenes (m/s); no model uses it as a desired speed.
    #[arg(long, default_value_t = 29.0)]
    pub speed_limit_mps: f64,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Time constants (s, > 0) of the decaying-acceleration baseline, one row each: constant
    /// heading, present acceleration decaying as e^(-t/tau). 0.3 is the shipped model's
    /// acceleration prior (`train --accel-prior-tau`); several values screen it (on `--split validation`).
    #[arg(long, num_args = 1.., default_values_t = [0.3])]
    pub accel_tau: Vec<f64>,
}

/// The split's sample indices.
pub fn select(data: &Dataset, dir: &Path, split: SplitArg, seed: u64, max: Option<usize>) -> anyhow::Result<Vec<usize>> {
    let mut idx = match split {
        SplitArg::All => (0..data.num_samples).collect(),
        SplitArg::Train => split_indices(dir, seed, Part::Train)?,
        SplitArg::Validation => split_indices(dir, seed, Part::Validation)?,
        SplitArg::Test => split_indices(dir, seed, Part::Test)?,
    };
    if let Some(m) = max {
        idx.truncate(m);
    }
    if idx.is_empty() {
        bail!("{}: the {:?} split is empty", dir.display(), split);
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

/// The CSV text (`method,ade_1s,ade_2s,ade_3s,ade_4s,ade_5s,fde`).
pub fn csv(errors: &[Errors]) -> String {
    let mut s = String::from("method,ade_1s,ade_2s,ade_3s,ade_4s,ade_5s,fde\n");
    for e in errors {
        let ades: Vec<String> = (1..=5).map(|t| fmt(e.ade(t * 5))).collect();
        let _ = writeln!(s, "{},{},{}", e.method, ades.join(","), fmt(e.fde()));
    }
    s
}

/// Name of a split part as written in the tables.
fn split_name(split: SplitArg) -> &'static str {
    match split {
        SplitArg::Train => "train",
        SplitArg::Validation => "validation",
        SplitArg::Test => "test",
        SplitArg::All => "all",
    }
}

/// Short label of a dataset directory (its last path component).
fn label(dir: &Path) -> String {
    dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// Runs the subcommand: per dataset OUT/prediction.csv and .md (OUT/<dataset>/ when there are
/// several datasets), and OUT/table4.csv and .md with every dataset side by side.
pub fn run(args: EvalPredictionArgs) -> anyhow::Result<ExitCode> {
    if args.split.len() != 1 && args.split.len() != args.data.len() {
        bail!("--split: {} values for {} --data directories (give one for all, or one per directory)", args.split.len(), args.data.len());
    }
    if let Some(bad) = args.accel_tau.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        bail!("--accel-tau {bad}: each time constant must be a positive number of seconds");
    }
    let mut labels: Vec<String> = args.data.iter().map(|d| label(d)).collect();
    for i in 0..labels.len() {
        if labels[..i].contains(&labels[i]) {
            labels[i] = format!("{}_{}", labels[i], i + 1);
        }
    }
    let models = args.model.iter().map(|m| OnnxSocialModel::load(m, OnnxSettings { intra_threads: args.threads })).collect::<Result<Vec<_>, _>>()?;
    let model_names: Vec<String> = if models.len() == 1 {
        vec!["mpcformer-onnx".into()]
    } else {
        let stems: Vec<String> = args.model.iter().map(|m| m.file_stem().map_or(String::new(), |s| s.to_string_lossy().into_owned())).collect();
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
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut results = Vec::new();
    for (d, dir) in args.data.iter().enumerate() {
        let split = args.split[if args.split.len() == 1 { 0 } else { d }];
        let data = Dataset::read(dir).with_context(|| format!("reading {}", dir.display()))?;
        let idx = select(&data, dir, split, args.seed, args.max_samples)?;
        let physics = PhysicsModel { geom: models[0].info().geometry, ..PhysicsModel::default() };
        let mut methods: Vec<Method> =
            models.iter().zip(&model_names).map(|(m, name)| Method::Social { name: name.clone(), model: m, geometry: m.info().geometry }).collect();
        methods.push(Method::ConstantVelocity);
        methods.extend(args.accel_tau.iter().map(|&tau_s| Method::DecayingAcceleration { tau_s }));
        methods.push(Method::PhysicsOnly);
        methods.push(Method::Social { name: "physics-idm".into(), model: &physics, geometry: physics.geom });
        let bar = ProgressBar::new(idx.len() as u64);
        bar.set_style(ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} samples").expect("template"));
        let mut errors = evaluate(&data, &idx, &methods, default_road(args.speed_limit_mps), &|| bar.inc(1));
        bar.finish_and_clear();
        let out = if args.data.len() == 1 { args.out.clone() } else { args.out.join(&labels[d]) };
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let csv_text = csv(&errors);
        std::fs::write(out.join("prediction.csv"), &csv_text)?;
        std::fs::write(out.join("prediction.md"), prediction_markdown(&args, &models[0], &data, dir, split, idx.len(), &errors))?;
        if args.data.len() == 1 {
            print!("{csv_text}");
        }
        let baselines = errors.split_off(models.len());
        results.push(DatasetResult { label: labels[d].clone(), split: split_name(split).into(), samples: idx.len(), models: errors, baselines });
    }
    let table = table4::csv(&results);
    std::fs::write(args.out.join("table4.csv"), &table)?;
    let files: Vec<String> = args.model.iter().map(|m| m.display().to_string()).collect();
    std::fs::write(args.out.join("table4.md"), table4::markdown(&results, &files))?;
    if args.data.len() > 1 {
        print!("{table}");
    }
    Ok(ExitCode::SUCCESS)
}

/// The per-dataset report (`prediction.md`).
fn prediction_markdown(
    args: &EvalPredictionArgs,
    model: &OnnxSocialModel,
    data: &Dataset,
    dir: &Path,
    split: SplitArg,
    samples: usize,
    errors: &[Errors],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Open-loop prediction errors (paper Table 4 analogue)\n");
    let _ = writeln!(
        md,
        "Model{} `{}` (trained on: {}), dataset `{}` (source `{}`), split `{:?}` (seed {}), {} samples, horizon {} steps of 0.2 s. \
         Errors are (s, y) displacements in m of the present neighbours, given the ego's true future controls; \
         points without ground truth are skipped.\n",
        if args.model.len() > 1 { "s" } else { "" },
        args.model.iter().map(|m| m.display().to_string()).collect::<Vec<_>>().join("`, `"),
        model.info().trained_on.as_deref().unwrap_or("nothing (untrained)"),
        dir.display(),
        data.manifest.get("source").and_then(|v| v.as_str()).unwrap_or("?"),
        split,
        args.seed,
        samples,
        data.horizon_steps
    );
    let _ = writeln!(
        md,
        "## Measured here\n\n| Method | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE | points | failed |\n|---|---|---|---|---|---|---|---|---|"
    );
    for e in errors {
        let ades: Vec<String> = (1..=5).map(|t| fmt(e.ade(t * 5))).collect();
        let _ = writeln!(md, "| {} | {} | {} | {} | {} |", e.method, ades.join(" | "), fmt(e.fde()), e.points(), e.failed);
    }
    let _ = writeln!(md, "\n## Paper Table 4 (NGSIM US-101, as published)\n\n| Approach | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE |\n|---|---|---|---|---|---|---|");
    for (name, v) in PAPER_TABLE4 {
        let cells: Vec<String> = v.iter().map(|x| x.map_or("-".into(), |x| format!("{x:.2}"))).collect();
        let _ = writeln!(md, "| {name} | {} |", cells.join(" | "));
    }
    let _ = writeln!(md, "\nThe paper's figures are on NGSIM; the measured ones on the dataset above. Not the same data.");
    md
}
