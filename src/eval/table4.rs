//! Table 4 side by side: the open-loop errors of several models (e.g. the training seeds of one
//! configuration) and of the baselines on several datasets (e.g. NGSIM held-out vehicles and SUMO
//! traffic of unseen seeds), with the models' mean and spread, their ratio to constant velocity
//! and the paper's figures beside. `mpcformer eval-prediction` computes the [`Errors`] and writes
//! these tables.

use std::fmt::Write as _;

use super::{Errors, PAPER_TABLE4};
use crate::metrics::stats;

/// Horizons of the table (s).
pub const HORIZONS_S: [usize; 5] = [1, 2, 3, 4, 5];

/// The six figures of a row: ADE@1..5 s and FDE (m); NaN where undefined.
pub fn figures(e: &Errors) -> [f64; 6] {
    let mut out = [f64::NAN; 6];
    for (c, t) in HORIZONS_S.iter().enumerate() {
        out[c] = e.ade(t * 5);
    }
    out[5] = e.fde();
    out
}

/// The errors of every method on one dataset part.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetResult {
    /// Short name of the dataset (its directory name).
    pub label: String,
    /// Which part of it (`test`, `all`, ...).
    pub split: String,
    /// Samples evaluated.
    pub samples: usize,
    /// One per model, in the order given.
    pub models: Vec<Errors>,
    /// Constant velocity, physics-only, physics-IDM.
    pub baselines: Vec<Errors>,
}

/// Mean and sample standard deviation (0 for one value) per column ([`stats::mean_sd`]).
pub fn mean_sd(rows: &[[f64; 6]]) -> ([f64; 6], [f64; 6]) {
    let columns: [(f64, f64); 6] = std::array::from_fn(|c| stats::mean_sd(&rows.iter().map(|r| r[c]).collect::<Vec<_>>()));
    (columns.map(|(m, _)| m), columns.map(|(_, sd)| sd))
}

fn f3(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        String::new()
    }
}

impl DatasetResult {
    fn cv(&self) -> Option<[f64; 6]> {
        self.baselines.iter().find(|e| e.method == "constant-velocity").map(figures)
    }
}

/// Whether `model` beats constant velocity at every horizon, and its relative reduction of
/// ADE@5s against it (fraction; positive is better).
pub fn against_cv(model: &[f64; 6], cv: &[f64; 6]) -> (bool, f64) {
    let every = (0..5).all(|c| model[c] < cv[c]);
    (every, 1.0 - model[4] / cv[4])
}

/// `table4.csv`: `dataset,split,samples,method,ade_1s,...,ade_5s,fde`; with several models also
/// the rows `mpcformer-onnx mean` and `mpcformer-onnx sd` (sample standard deviation over them).
pub fn csv(results: &[DatasetResult]) -> String {
    let mut s = String::from("dataset,split,samples,method,ade_1s,ade_2s,ade_3s,ade_4s,ade_5s,fde\n");
    for r in results {
        let mut row = |name: &str, v: &[f64; 6]| {
            let cells: Vec<String> = v.iter().map(|x| f3(*x)).collect();
            let _ = writeln!(s, "{},{},{},{},{}", r.label, r.split, r.samples, name, cells.join(","));
        };
        for m in &r.models {
            row(&m.method, &figures(m));
        }
        if r.models.len() > 1 {
            let (mean, sd) = mean_sd(&r.models.iter().map(figures).collect::<Vec<_>>());
            row("mpcformer-onnx mean", &mean);
            row("mpcformer-onnx sd", &sd);
        }
        for b in &r.baselines {
            row(&b.method, &figures(b));
        }
    }
    s
}

/// `table4.md`: one block of rows per dataset (models, their mean ± sd, baselines, the paper's
/// MPCFormer), the verdict against constant velocity per model, then the paper's Table 4.
pub fn markdown(results: &[DatasetResult], model_files: &[String]) -> String {
    let mut md = String::from("# Open-loop prediction errors side by side (paper Table 4 analogue)\n\n");
    let _ = writeln!(
        md,
        "Errors are (s, y) displacements (m) of the present neighbours given the ego's true future controls; points \
         without ground truth are skipped. Models: {}.\n",
        model_files.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", ")
    );
    md.push_str("| Dataset (split, samples) | Method | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE | ADE@5s vs CV |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for r in results {
        let cv = r.cv();
        let vs = |v: &[f64; 6]| cv.map_or(String::new(), |c| format!("{:+.1} %", 100.0 * (v[4] / c[4] - 1.0)));
        let head = format!("{} ({}, {})", r.label, r.split, r.samples);
        let mut line = |name: &str, cells: Vec<String>, v: &[f64; 6]| {
            let _ = writeln!(md, "| {head} | {name} | {} | {} |", cells.join(" | "), vs(v));
        };
        for m in &r.models {
            let v = figures(m);
            line(&m.method, v.iter().map(|x| f3(*x)).collect(), &v);
        }
        if r.models.len() > 1 {
            let (mean, sd) = mean_sd(&r.models.iter().map(figures).collect::<Vec<_>>());
            let name = format!("mpcformer-onnx, mean ± sd of {}", r.models.len());
            line(&name, (0..6).map(|c| format!("{} ± {}", f3(mean[c]), f3(sd[c]))).collect(), &mean);
        }
        for b in &r.baselines {
            let v = figures(b);
            line(&b.method, v.iter().map(|x| f3(*x)).collect(), &v);
        }
        let paper = PAPER_TABLE4.iter().find(|(n, _)| *n == "MPCFormer").expect("paper row").1;
        let cells: Vec<String> = paper.iter().map(|x| x.map_or("-".into(), |x| format!("{x:.2}"))).collect();
        let _ = writeln!(md, "| {head} | paper MPCFormer (NGSIM US-101, as published) | {} | |", cells.join(" | "));
    }
    md.push_str("\n## Against constant velocity (goal: below it at every horizon 1..5 s, ADE@5s at least 10 % below)\n\n");
    for r in results {
        let Some(cv) = r.cv() else { continue };
        for m in &r.models {
            let (every, red) = against_cv(&figures(m), &cv);
            let _ = writeln!(
                md,
                "- {} ({}): `{}` {} constant velocity at every horizon; ADE@5s {:.1} % {} it.",
                r.label,
                r.split,
                m.method,
                if every { "beats" } else { "does NOT beat" },
                100.0 * red.abs(),
                if red >= 0.0 { "below" } else { "above" }
            );
        }
    }
    md.push_str("\n## Paper Table 4 (NGSIM US-101, as published)\n\n| Approach | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE |\n|---|---|---|---|---|---|---|\n");
    for (name, v) in PAPER_TABLE4 {
        let cells: Vec<String> = v.iter().map(|x| x.map_or("-".into(), |x| format!("{x:.2}"))).collect();
        let _ = writeln!(md, "| {name} | {} |", cells.join(" | "));
    }
    md.push_str("\nThe paper's figures are on its own NGSIM processing (complete scenes); the measured ones on the datasets above.\n");
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errs(name: &str, per_step: f64) -> Errors {
        // Displacement k * per_step at step k (1-based), one point per step.
        Errors { method: name.into(), per_step: (1..=25).map(|k| (k as f64 * per_step, 1)).collect(), failed: 0 }
    }

    #[test]
    fn mean_sd_and_cv_verdict() {
        let (m, s) = mean_sd(&[[1.0; 6], [3.0; 6]]);
        assert_eq!(m, [2.0; 6]);
        assert!((s[0] - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[[1.0; 6]]).1, [0.0; 6]);
        let cv = figures(&errs("constant-velocity", 0.1));
        // ADE@1s over steps 1..5 = 0.1 * 3; FDE = 2.5.
        assert!((cv[0] - 0.3).abs() < 1e-12 && (cv[5] - 2.5).abs() < 1e-12);
        let (every, red) = against_cv(&figures(&errs("m", 0.08)), &cv);
        assert!(every && (red - 0.2).abs() < 1e-12);
        assert!(!against_cv(&figures(&errs("m", 0.12)), &cv).0);
    }

    #[test]
    fn tables_hold_every_row() {
        let r = DatasetResult {
            label: "ngsim_ds".into(),
            split: "test".into(),
            samples: 7,
            models: vec![errs("mpcformer-onnx[a]", 0.08), errs("mpcformer-onnx[b]", 0.09)],
            baselines: vec![errs("constant-velocity", 0.1), errs("physics-only", 0.1)],
        };
        let c = csv(std::slice::from_ref(&r));
        let lines: Vec<&str> = c.lines().collect();
        assert_eq!(lines.len(), 1 + 2 + 2 + 2);
        assert!(lines[3].starts_with("ngsim_ds,test,7,mpcformer-onnx mean,0.255,") && lines[3].ends_with(",1.105,2.125"), "{}", lines[3]);
        assert!(lines[4].starts_with("ngsim_ds,test,7,mpcformer-onnx sd,0.021,"), "{}", lines[4]);
        let md = markdown(&[r], &["a.onnx".into(), "b.onnx".into()]);
        assert!(md.contains("| ngsim_ds (test, 7) | mpcformer-onnx, mean ± sd of 2 | 0.255 ± 0.021 |"), "{md}");
        assert!(md.contains("| ngsim_ds (test, 7) | mpcformer-onnx[a] | 0.240 | 0.440 | 0.640 | 0.840 | 1.040 | 2.000 | -20.0 % |"), "{md}");
        assert!(md.contains("`mpcformer-onnx[a]` beats constant velocity at every horizon; ADE@5s 20.0 % below it."), "{md}");
        assert!(md.contains("paper MPCFormer (NGSIM US-101, as published) | 0.12 | 0.28 | 0.48 | 0.69 | 0.86 | 2.20 |"));
    }
}
