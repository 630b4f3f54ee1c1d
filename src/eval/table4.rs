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

/// Model steps (0.2 s) per second of horizon.
const STEPS_PER_S: usize = 5;

/// Figures of a row: ADE@1..5 s, FDE, RMSE@1..5 s (m); see [`figures`].
pub const FIGURES: usize = 11;

/// Column of ADE@5s in [`figures`].
const ADE_5S: usize = 4;
/// Column of the first RMSE (1 s) in [`figures`].
const RMSE_1S: usize = 6;
/// Column of RMSE@5s in [`figures`].
const RMSE_5S: usize = 10;

/// The CSV names of the [`figures`] columns.
pub const FIGURE_NAMES: [&str; FIGURES] =
    ["ade_1s", "ade_2s", "ade_3s", "ade_4s", "ade_5s", "fde", "rmse_1s", "rmse_2s", "rmse_3s", "rmse_4s", "rmse_5s"];

/// RMSE at 1..5 s (m) published for NGSIM by the trajectory-prediction literature, with its
/// source. Their protocol: NGSIM US-101 and I-80 together, 3 s history, 5 s future at 5 Hz, the
/// target vehicle's position error given its neighbours' history (not the ego's future controls).
pub const LITERATURE_RMSE: [(&str, [f64; 5], &str); 2] = [
    (
        "CS-LSTM",
        [0.61, 1.27, 2.09, 3.10, 4.37],
        "Deo & Trivedi 2018, \"Convolutional Social Pooling for Vehicle Trajectory Prediction\", CVPR Workshops, Table 1",
    ),
    (
        "M-LSTM",
        [0.58, 1.26, 2.12, 3.24, 4.66],
        "Deo & Trivedi 2018, \"Multi-Modal Trajectory Prediction of Surrounding Vehicles with Maneuver based LSTMs\", IEEE IV",
    ),
];

/// The figures of a row: ADE@1..5 s, FDE, RMSE@1..5 s (m; RMSE at exactly that step); NaN where
/// undefined.
pub fn figures(e: &Errors) -> [f64; FIGURES] {
    let mut out = [f64::NAN; FIGURES];
    for (c, t) in HORIZONS_S.iter().enumerate() {
        out[c] = e.ade(t * STEPS_PER_S);
        out[RMSE_1S + c] = e.rmse_at(t * STEPS_PER_S);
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
    /// Constant velocity, the decaying-acceleration baselines, physics-only, physics-IDM.
    pub baselines: Vec<Errors>,
}

/// Mean and sample standard deviation (0 for one value) per column ([`stats::mean_sd`]).
pub fn mean_sd(rows: &[[f64; FIGURES]]) -> ([f64; FIGURES], [f64; FIGURES]) {
    let columns: [(f64, f64); FIGURES] = std::array::from_fn(|c| stats::mean_sd(&rows.iter().map(|r| r[c]).collect::<Vec<_>>()));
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
    fn baseline(&self, method: &str) -> Option<[f64; FIGURES]> {
        self.baselines.iter().find(|e| e.method == method).map(figures)
    }

    fn cv(&self) -> Option<[f64; FIGURES]> {
        self.baseline("constant-velocity")
    }
}

/// Whether `model` beats constant velocity at every horizon, and its relative reduction of
/// ADE@5s against it (fraction; positive is better).
pub fn against_cv(model: &[f64; FIGURES], cv: &[f64; FIGURES]) -> (bool, f64) {
    let every = (0..5).all(|c| model[c] < cv[c]);
    (every, 1.0 - model[ADE_5S] / cv[ADE_5S])
}

/// The horizons (s) at which `model` is NOT below `baseline`: for ADE (first) and for RMSE (second).
pub fn horizons_not_below(model: &[f64; FIGURES], baseline: &[f64; FIGURES]) -> (Vec<usize>, Vec<usize>) {
    let not_below =
        |first: usize| HORIZONS_S.iter().enumerate().filter(|(c, _)| !(model[first + c] < baseline[first + c])).map(|(_, t)| *t).collect();
    (not_below(0), not_below(RMSE_1S))
}

/// `table4.csv`: `dataset,split,samples,method,ade_1s,...,ade_5s,fde,rmse_1s,...,rmse_5s`; with
/// several models also the rows `mpcformer-onnx mean` and `mpcformer-onnx sd` (sample standard
/// deviation over them).
pub fn csv(results: &[DatasetResult]) -> String {
    let mut s = format!("dataset,split,samples,method,{}\n", FIGURE_NAMES.join(","));
    for r in results {
        let mut row = |name: &str, v: &[f64; FIGURES]| {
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
/// MPCFormer, the literature's RMSE), the verdicts against constant velocity and the
/// decaying-acceleration baselines per model, then the paper's Table 4 and the literature's RMSE
/// with their sources.
pub fn markdown(results: &[DatasetResult], model_files: &[String]) -> String {
    let mut md = String::from("# Open-loop prediction errors side by side (paper Table 4 analogue)\n\n");
    let _ = writeln!(
        md,
        "Errors are (s, y) displacements (m) of the present neighbours given the ego's true future controls; points \
         without ground truth are skipped. ADE@T: mean over the steps up to T; FDE: mean at the last step; RMSE@T: root of \
         the mean squared displacement at exactly T. Models: {}.\n",
        model_files.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", ")
    );
    md.push_str(
        "| Dataset (split, samples) | Method | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE | RMSE@1s | RMSE@2s | RMSE@3s | RMSE@4s | RMSE@5s | ADE@5s vs CV | RMSE@5s / CV |\n",
    );
    md.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in results {
        let cv = r.cv();
        let vs = |v: &[f64; FIGURES]| {
            cv.map_or(" | ".into(), |c| format!("{:+.1} % | {:.2}", 100.0 * (v[ADE_5S] / c[ADE_5S] - 1.0), v[RMSE_5S] / c[RMSE_5S]))
        };
        let head = format!("{} ({}, {})", r.label, r.split, r.samples);
        let mut line = |name: &str, cells: Vec<String>, v: &[f64; FIGURES]| {
            let _ = writeln!(md, "| {head} | {name} | {} | {} |", cells.join(" | "), vs(v));
        };
        for m in &r.models {
            let v = figures(m);
            line(&m.method, v.iter().map(|x| f3(*x)).collect(), &v);
        }
        if r.models.len() > 1 {
            let (mean, sd) = mean_sd(&r.models.iter().map(figures).collect::<Vec<_>>());
            let name = format!("mpcformer-onnx, mean ± sd of {}", r.models.len());
            line(&name, (0..FIGURES).map(|c| format!("{} ± {}", f3(mean[c]), f3(sd[c]))).collect(), &mean);
        }
        for b in &r.baselines {
            let v = figures(b);
            line(&b.method, v.iter().map(|x| f3(*x)).collect(), &v);
        }
        let paper = PAPER_TABLE4.iter().find(|(n, _)| *n == "MPCFormer").expect("paper row").1;
        let cells: Vec<String> = paper.iter().map(|x| x.map_or("-".into(), |x| format!("{x:.2}"))).collect();
        let _ = writeln!(md, "| {head} | paper MPCFormer (NGSIM US-101, as published) | {} | - | - | - | - | - | | |", cells.join(" | "));
        for (name, rmse, _) in LITERATURE_RMSE {
            let cells: Vec<String> = rmse.iter().map(|x| format!("{x:.2}")).collect();
            let _ = writeln!(md, "| {head} | {name} (NGSIM, as published) | - | - | - | - | - | - | {} | | |", cells.join(" | "));
        }
    }
    md.push_str(
        "\n## Against the baselines (goals of issue 25: below constant velocity and below the decaying-acceleration baseline at every \
         horizon 1..5 s, for ADE and for RMSE; RMSE@5s at most 0.70 x constant velocity's, CS-LSTM's ratio 4.37 / 6.25)\n\n",
    );
    for r in results {
        let Some(cv) = r.cv() else { continue };
        let decaying: Vec<&Errors> = r.baselines.iter().filter(|b| b.method.starts_with("decaying-accel-")).collect();
        for m in &r.models {
            let v = figures(m);
            let (every, red) = against_cv(&v, &cv);
            let _ = writeln!(
                md,
                "- {} ({}): `{}` {} constant velocity at every horizon; ADE@5s {:.1} % {} it; RMSE@5s {:.2} x its ({}).",
                r.label,
                r.split,
                m.method,
                if every { "beats" } else { "does NOT beat" },
                100.0 * red.abs(),
                if red >= 0.0 { "below" } else { "above" },
                v[RMSE_5S] / cv[RMSE_5S],
                if v[RMSE_5S] <= 0.70 * cv[RMSE_5S] { "goal <= 0.70 met" } else { "goal <= 0.70 NOT met" }
            );
            let mut baselines: Vec<(String, [f64; FIGURES])> = vec![("constant-velocity".into(), cv)];
            baselines.extend(decaying.iter().map(|b| (b.method.clone(), figures(b))));
            for (name, b) in &baselines {
                let (ade, rmse) = horizons_not_below(&v, b);
                let say = |h: &[usize]| {
                    if h.is_empty() {
                        "below at every horizon".to_string()
                    } else {
                        format!("NOT below at {} s", h.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "))
                    }
                };
                let _ = writeln!(md, "  - against `{name}`: ADE {}; RMSE {}.", say(&ade), say(&rmse));
            }
        }
    }
    md.push_str("\n## Paper Table 4 (NGSIM US-101, as published)\n\n| Approach | ADE@1s | ADE@2s | ADE@3s | ADE@4s | ADE@5s | FDE |\n|---|---|---|---|---|---|---|\n");
    for (name, v) in PAPER_TABLE4 {
        let cells: Vec<String> = v.iter().map(|x| x.map_or("-".into(), |x| format!("{x:.2}"))).collect();
        let _ = writeln!(md, "| {name} | {} |", cells.join(" | "));
    }
    md.push_str("\n## RMSE on NGSIM in the literature (as published)\n\n| Approach | RMSE@1s | RMSE@2s | RMSE@3s | RMSE@4s | RMSE@5s | Source |\n|---|---|---|---|---|---|---|\n");
    for (name, v, source) in LITERATURE_RMSE {
        let cells: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
        let _ = writeln!(md, "| {name} | {} | {source} |", cells.join(" | "));
    }
    md.push_str(
        "\nThe paper's figures are on its own NGSIM processing (complete scenes); the literature's RMSE on NGSIM US-101 and I-80 with 3 s \
         of history, predicting one target vehicle from its neighbours' histories; the measured ones on the datasets above, \
         predicting the ego's neighbours given the ego's future controls. Not the same protocol.\n",
    );
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errs(name: &str, per_step: f64) -> Errors {
        // Displacement k * per_step at step k (1-based), one point per step.
        let mut e = Errors::new(name.into(), 25);
        for (k, step) in e.per_step.iter_mut().enumerate() {
            step.add((k + 1) as f64 * per_step);
        }
        e
    }

    /// Two points per step, displacements (k - 1) * 0.1 and (k + 1) * 0.1 at step k: the mean is
    /// k * 0.1, the RMSE sqrt((k^2 + 1)) * 0.1 (above the mean by Jensen).
    #[test]
    fn rmse_is_the_root_mean_square_at_exactly_the_horizon_step() {
        let mut e = Errors::new("m".into(), 25);
        for (k, step) in e.per_step.iter_mut().enumerate() {
            let k = (k + 1) as f64;
            step.add((k - 1.0) * 0.1);
            step.add((k + 1.0) * 0.1);
        }
        let f = figures(&e);
        for (c, t) in HORIZONS_S.iter().enumerate() {
            let k = (5 * t) as f64;
            assert!((f[RMSE_1S + c] - 0.1 * (k * k + 1.0).sqrt()).abs() < 1e-12, "RMSE@{t}s {}", f[RMSE_1S + c]);
            assert!((e.mean_at(5 * t) - 0.1 * k).abs() < 1e-12);
        }
        assert!((f[5] - 2.5).abs() < 1e-12 && f[RMSE_5S] > f[5]);
        assert!(e.rmse_at(0).is_nan() && e.rmse_at(26).is_nan() && Errors::new("x".into(), 25).rmse_at(5).is_nan());
    }

    #[test]
    fn mean_sd_and_cv_verdict() {
        let (m, s) = mean_sd(&[[1.0; FIGURES], [3.0; FIGURES]]);
        assert_eq!(m, [2.0; FIGURES]);
        assert!((s[0] - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[[1.0; FIGURES]]).1, [0.0; FIGURES]);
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
            baselines: vec![errs("constant-velocity", 0.1), errs("decaying-accel-0.3s", 0.085), errs("physics-only", 0.1)],
        };
        let c = csv(std::slice::from_ref(&r));
        let lines: Vec<&str> = c.lines().collect();
        assert_eq!(lines[0], "dataset,split,samples,method,ade_1s,ade_2s,ade_3s,ade_4s,ade_5s,fde,rmse_1s,rmse_2s,rmse_3s,rmse_4s,rmse_5s");
        assert_eq!(lines.len(), 1 + 2 + 2 + 3);
        assert!(
            lines[3].starts_with("ngsim_ds,test,7,mpcformer-onnx mean,0.255,") && lines[3].ends_with(",1.105,2.125,0.425,0.850,1.275,1.700,2.125"),
            "{}",
            lines[3]
        );
        assert!(lines[4].starts_with("ngsim_ds,test,7,mpcformer-onnx sd,0.021,"), "{}", lines[4]);
        let md = markdown(&[r], &["a.onnx".into(), "b.onnx".into()]);
        assert!(md.contains("| ngsim_ds (test, 7) | mpcformer-onnx, mean ± sd of 2 | 0.255 ± 0.021 |"), "{md}");
        assert!(
            md.contains(
                "| ngsim_ds (test, 7) | mpcformer-onnx[a] | 0.240 | 0.440 | 0.640 | 0.840 | 1.040 | 2.000 | 0.400 | 0.800 | 1.200 | 1.600 | 2.000 | -20.0 % | 0.80 |"
            ),
            "{md}"
        );
        assert!(
            md.contains(
                "`mpcformer-onnx[a]` beats constant velocity at every horizon; ADE@5s 20.0 % below it; RMSE@5s 0.80 x its (goal <= 0.70 NOT met)."
            ),
            "{md}"
        );
        assert!(md.contains("  - against `decaying-accel-0.3s`: ADE below at every horizon; RMSE below at every horizon."), "{md}");
        assert!(md.contains("`mpcformer-onnx[b]` beats constant velocity"), "{md}");
        assert!(md.contains("  - against `decaying-accel-0.3s`: ADE NOT below at 1, 2, 3, 4, 5 s; RMSE NOT below at 1, 2, 3, 4, 5 s."), "{md}");
        assert!(md.contains("paper MPCFormer (NGSIM US-101, as published) | 0.12 | 0.28 | 0.48 | 0.69 | 0.86 | 2.20 |"));
        assert!(
            md.contains("| ngsim_ds (test, 7) | CS-LSTM (NGSIM, as published) | - | - | - | - | - | - | 0.61 | 1.27 | 2.09 | 3.10 | 4.37 | | |"),
            "{md}"
        );
        assert!(md.contains("| CS-LSTM | 0.61 | 1.27 | 2.09 | 3.10 | 4.37 | Deo & Trivedi 2018"), "{md}");
    }
}
