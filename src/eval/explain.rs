//! The explanation of one scene (paper Figure 9, Tables 5 and 6) and its tables: the
//! time-averaged Frobenius norms of the social blocks per neighbour, and the counterfactual in
//! which the ego's plan is replaced by [`counterfactual_plan`] (each vehicle's longitudinal,
//! lateral and speed difference, modified minus original prediction, at the end of the horizon).
//! [`explain_sample`] is `mpcformer explain`'s pipeline: one dataset sample explained, the
//! tables written to OUT/explain_norms.csv, OUT/explain_counterfactual.csv and OUT/explain.md.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::dataset::Dataset;
use crate::dynamics::social::{NeighbourNorms, SocialNorms};
use crate::dynamics::{Control, VehicleGeometry, N_VEH};
use crate::model::onnx::{OnnxSettings, OnnxSocialModel};
use crate::model::{ModelError, SocialModel};
use crate::road::{us101_corridor_file, Corridor};
use crate::scene::{Scene, MODEL_STEP_S, SLOT_NAMES};

use super::prediction::{select, Split};
use super::{counterfactual_plan, dataset_road, rollout_prediction, EvalError, PAPER_TABLE5, PAPER_TABLE6};

/// What to explain (the arguments of `mpcformer explain`).
#[derive(Debug, Clone)]
pub struct ExplainRequest {
    /// The ONNX model.
    pub model: PathBuf,
    /// The dataset directory.
    pub data: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Sample index in the dataset (`None`: the first sample of the split with all six
    /// neighbours present, else the one with the most).
    pub sample: Option<usize>,
    /// The split the default sample is taken from, and its seed.
    pub split: Split,
    pub seed: u64,
    /// The counterfactual plan.
    pub counterfactual: Counterfactual,
}

/// The tables written, as text.
#[derive(Debug, Clone)]
pub struct ExplainReport {
    /// `explain_norms.csv`.
    pub norms_csv: String,
    /// `explain_counterfactual.csv`.
    pub counterfactual_csv: String,
}

/// Explains one sample of `req.data` with `req.model` and writes the tables (see the module docs).
pub fn explain_sample(req: &ExplainRequest) -> Result<ExplainReport, EvalError> {
    let data = Dataset::read(&req.data).map_err(|source| EvalError::Read { dir: req.data.clone(), source })?;
    let i = match req.sample {
        Some(i) if i < data.num_samples => i,
        Some(i) => return Err(EvalError::Request(format!("--sample {i}: the dataset has {} samples", data.num_samples))),
        None => {
            let idx = select(&data, &req.data, req.split, req.seed, None)?;
            *idx.iter().max_by_key(|&&i| (data.mask_of(i).iter().filter(|m| **m).count(), std::cmp::Reverse(i))).expect("non-empty")
        }
    };
    let model = OnnxSocialModel::load(&req.model, OnnxSettings::default())?;
    let corridor = Corridor::load(&us101_corridor_file())?;
    let scene = data.scene(i, dataset_road(&corridor, 29.0));
    let ex = explain(&model, &model.info().geometry, &scene, &data.ego_controls(i), req.counterfactual)?;
    let (norms_csv, counterfactual_csv) = (ex.norms_csv(), ex.counterfactual_csv());
    std::fs::create_dir_all(&req.out).map_err(|source| EvalError::Io { action: "creating", file: req.out.clone(), source })?;
    let write = |name: &str, text: &str| {
        let file = req.out.join(name);
        std::fs::write(&file, text).map_err(|source| EvalError::Io { action: "writing", file, source })
    };
    write("explain_norms.csv", &norms_csv)?;
    write("explain_counterfactual.csv", &counterfactual_csv)?;
    let mut md = String::new();
    let _ = writeln!(md, "# Explainability (paper Tables 5-6 analogue)\n");
    let _ = writeln!(
        md,
        "Model `{}` (trained on: {}), dataset `{}`, sample {i} (track {}), present slots: {}.\n",
        req.model.display(),
        model.info().trained_on.as_deref().unwrap_or("nothing (untrained)"),
        req.data.display(),
        data.track_id[i],
        (0..N_VEH).filter(|&j| ex.mask[j]).map(|j| SLOT_NAMES[j]).collect::<Vec<_>>().join(", ")
    );
    md.push_str(&ex.tables_markdown());
    write("explain.md", &md)?;
    Ok(ExplainReport { norms_csv, counterfactual_csv })
}

/// The counterfactual: extra acceleration (m/s^2) and a left lane change (m) over a duration (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Counterfactual {
    pub extra_accel_mps2: f64,
    pub lane_change_m: f64,
    pub lane_change_s: f64,
}

/// The explanation of one scene under one ego plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    /// Which slots are present.
    pub mask: [bool; N_VEH],
    /// Norms of the social blocks for the original plan.
    pub norms: SocialNorms,
    /// Per slot: (longitudinal m, lateral m, speed m/s) difference at the end of the horizon;
    /// NaN for empty slots.
    pub diffs: [[f64; 3]; N_VEH],
    /// The counterfactual asked for.
    pub counterfactual: Counterfactual,
    /// Horizon (s).
    pub horizon_s: f64,
}

/// Explains `scene` under the ego plan `plan` with `model` (integrated with `geom`).
pub fn explain(
    model: &dyn SocialModel,
    geom: &VehicleGeometry,
    scene: &Scene,
    plan: &[Control],
    cf: Counterfactual,
) -> Result<Explanation, ModelError> {
    let mask = scene.mask();
    let v_now = scene.ego().state[1];
    let steps = ((cf.lane_change_s / MODEL_STEP_S).round() as usize).max(1);
    let modified = counterfactual_plan(plan, v_now, geom.wheelbase(), cf.extra_accel_mps2, cf.lane_change_m, steps);
    let preds = model.predict(scene, &[plan.to_vec(), modified.clone()])?;
    let orig = rollout_prediction(geom, scene, &preds[0], plan);
    let modif = rollout_prediction(geom, scene, &preds[1], &modified);
    let n = plan.len();
    let mut diffs = [[f64::NAN; 3]; N_VEH];
    for j in (0..N_VEH).filter(|&j| mask[j]) {
        let (a, b) = (&orig[n], &modif[n]);
        diffs[j] = [b[4 * j] - a[4 * j], b[4 * j + 2] - a[4 * j + 2], b[4 * j + 1] - a[4 * j + 1]];
    }
    Ok(Explanation { mask, norms: preds[0].matrices.norms(&mask), diffs, counterfactual: cf, horizon_s: n as f64 * MODEL_STEP_S })
}

impl Explanation {
    /// `slot,present,b_ego_on_neighbour,c_from_ego,c_on_ego` per neighbour.
    pub(crate) fn norms_csv(&self) -> String {
        let mut csv = String::from("slot,present,b_ego_on_neighbour,c_from_ego,c_on_ego\n");
        for (j, name) in SLOT_NAMES.iter().enumerate().skip(1) {
            let _ = match self.norms.per_neighbour[j] {
                Some(v) => writeln!(csv, "{name},true,{:.4},{:.4},{:.4}", v.b_ego_on_neighbour, v.c_from_ego, v.c_on_ego),
                None => writeln!(csv, "{name},false,,,"),
            };
        }
        csv
    }

    /// `slot,present,longitudinal_m,lateral_m,speed_mps` per slot.
    pub(crate) fn counterfactual_csv(&self) -> String {
        let mut csv = String::from("slot,present,longitudinal_m,lateral_m,speed_mps\n");
        for (j, d) in self.diffs.iter().enumerate() {
            let _ = if self.mask[j] {
                writeln!(csv, "{},true,{:.3},{:.3},{:.3}", SLOT_NAMES[j], d[0], d[1], d[2])
            } else {
                writeln!(csv, "{},false,,,", SLOT_NAMES[j])
            };
        }
        csv
    }

    /// The Table 6 and Table 5 analogues in Markdown, each beside the paper's values.
    pub(crate) fn tables_markdown(&self) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "## Time-averaged Frobenius norms of the social blocks (Table 6 analogue)\n");
        let _ = writeln!(md, "| | FV | RV | LFV | LRV | RFV | RRV |\n|---|---|---|---|---|---|---|");
        let cell = |j: usize, f: &dyn Fn(&NeighbourNorms) -> f64| self.norms.per_neighbour[j].map_or("-".into(), |v| format!("{:.2}", f(&v)));
        let row = |f: &dyn Fn(&NeighbourNorms) -> f64| (1..N_VEH).map(|j| cell(j, f)).collect::<Vec<_>>().join(" | ");
        let _ = writeln!(md, "| mean_k ‖B_ego,j‖_F (measured) | {} |", row(&|v| v.b_ego_on_neighbour));
        let _ = writeln!(md, "| mean_k ‖C_j,ego‖_F (measured) | {} |", row(&|v| v.c_from_ego));
        let _ = writeln!(md, "| mean_k ‖C_ego,j‖_F (measured) | {} |", row(&|v| v.c_on_ego));
        let paper: Vec<String> = PAPER_TABLE6.iter().map(|x| format!("{x:.2}")).collect();
        let _ = writeln!(md, "| paper Table 6, ‖B_ego,j‖_F | {} |", paper.join(" | "));
        let cf = &self.counterfactual;
        let _ = writeln!(
            md,
            "\n## Counterfactual (Table 5 analogue)\n\nThe ego's true future controls plus {} m/s^2 and a {} m left lane change over {} s; \
             differences (modified minus original prediction) at the end of the horizon ({:.1} s).\n",
            cf.extra_accel_mps2, cf.lane_change_m, cf.lane_change_s, self.horizon_s
        );
        let _ = writeln!(md, "| Difference | EAV | FV | RV | LFV | LRV | RFV | RRV |\n|---|---|---|---|---|---|---|---|");
        let names = ["Longitudinal (m)", "Lateral (m)", "Speed (m/s)"];
        for (r, name) in names.iter().enumerate() {
            let cells: Vec<String> =
                (0..N_VEH).map(|j| if self.diffs[j][r].is_finite() { format!("{:.2}", self.diffs[j][r]) } else { "-".into() }).collect();
            let _ = writeln!(md, "| {name} (measured) | {} |", cells.join(" | "));
        }
        for (name, v) in PAPER_TABLE5 {
            let cells: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
            let _ = writeln!(md, "| {name} (paper) | {} |", cells.join(" | "));
        }
        md
    }
}
