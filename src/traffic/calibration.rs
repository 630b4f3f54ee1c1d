//! Calibration against NGSIM: the targets file (NGSIM's measured field and the paper's Table 7,
//! each row naming its source), the comparison tables (mean +- sd over seeds, error %, GEH for
//! flows) and their CSV/Markdown texts: `calibration.csv`, `speed_field.csv` (the simulated
//! space-time speed field against NGSIM's macro field, and the net time gaps),
//! `speed_by_time.csv` and `lane_density.csv`.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::field::{as_field, field_measures, space_mean_speed_kmh, FieldMeasures, FieldSummary, Reference, SIXTHS, TIME_WINDOW_S};
use super::sim::{RunMeasures, SpeedField, FCD_PERIOD_S, MACRO_ROWS, NGSIM_LANES};
use crate::metrics::stats::{self, mean_sd};

/// A calibration input could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("cannot read {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: field `{field}`: {message}")]
    Field { file: PathBuf, field: String, message: String },
    #[error("{file}:{line}: {message}")]
    Data { file: PathBuf, line: usize, message: String },
}

/// How a measure is read off one run.
pub(crate) type MeasureOf = fn(&RunMeasures) -> f64;

/// Every measure a target may name, with how it is read off one run: a new measure is one
/// line here (and its field of [`RunMeasures`], if the run does not measure it yet) plus its
/// target in the targets file.
pub(crate) const MEASURES: [(&str, MeasureOf); 6] = [
    ("main_entrance_vph", |m| m.main_entrance_vph),
    ("on_entrance_vph", |m| m.on_entrance_vph),
    ("main_exit_vph", |m| m.main_exit_vph),
    ("off_exit_vph", |m| m.off_exit_vph),
    ("avg_speed_kmh", |m| m.avg_speed_kmh),
    ("lane_changes", |m| m.lane_changes_per_ngsim_period),
];

/// Whether a measure is an hourly flow (veh/h): its rows get a GEH statistic.
pub(crate) fn is_flow(key: &str) -> bool {
    key.ends_with("_vph")
}

/// The GEH statistic of a modelled hourly flow `m` against a counted one `c` (veh/h):
/// sqrt(2 (m - c)^2 / (m + c)); 0 when both are 0, NaN for a negative sum.
pub(crate) fn geh(m: f64, c: f64) -> f64 {
    if m + c == 0.0 {
        return 0.0;
    }
    (2.0 * (m - c).powi(2) / (m + c)).sqrt()
}

/// Where a target comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum TargetSource {
    /// NGSIM's measured field (scripts/ngsim_targets): the truth the world follows.
    NgsimField,
    /// The paper's Table 7, kept beside it.
    PaperTable7,
}

impl TargetSource {
    /// The name in the targets file and in `calibration.csv`.
    pub fn name(self) -> &'static str {
        match self {
            TargetSource::NgsimField => "ngsim_field",
            TargetSource::PaperTable7 => "paper_table7",
        }
    }

    fn parse(name: &str) -> Option<Self> {
        [TargetSource::NgsimField, TargetSource::PaperTable7].into_iter().find(|s| s.name() == name)
    }
}

/// One target row as written in the targets file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetSpec {
    key: String,
    label: String,
    target: f64,
    target_source: String,
    derivation: String,
}

/// One target row.
#[derive(Debug, Clone)]
pub struct Target {
    /// A key of [`MEASURES`].
    pub key: String,
    /// The row label (Table 7's wording).
    pub label: String,
    /// The target value, in the measure's unit.
    pub target: f64,
    pub source: TargetSource,
    /// One sentence: how the target was obtained.
    pub derivation: String,
}

/// The NGSIM macro field reference.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MacroSpec {
    /// Velocity file, relative to the shared NGSIM folder.
    pub velocity_file: String,
    /// Metres per length unit of the files (ft: 0.3048): velocity x this = m/s, density / this = veh/m.
    pub to_mps: f64,
    /// Flow file (veh/s), relative to the shared NGSIM folder; default `flow_vehps.txt` beside the velocity file.
    #[serde(default)]
    pub flow_file: Option<String>,
    /// Density file (veh per length unit), relative to the shared NGSIM folder; default
    /// `density_vehpft.txt` beside the velocity file.
    #[serde(default)]
    pub density_file: Option<String>,
    /// The three fields' [`FieldSummary`] (relative to the targets file's folder), shipped with
    /// the project and derived from them by `mpcformer ngsim-summary`: what `calibrate` compares
    /// with when the shared folder does not hold the fields.
    pub summary_file: PathBuf,
}

impl MacroSpec {
    fn sibling(&self, name: &str) -> String {
        match self.velocity_file.rsplit_once('/') {
            Some((dir, _)) => format!("{dir}/{name}"),
            None => name.to_string(),
        }
    }

    /// The flow file (relative to the shared NGSIM folder).
    pub fn flow_file(&self) -> String {
        self.flow_file.clone().unwrap_or_else(|| self.sibling("flow_vehps.txt"))
    }

    /// The density file (relative to the shared NGSIM folder).
    pub fn density_file(&self) -> String {
        self.density_file.clone().unwrap_or_else(|| self.sibling("density_vehpft.txt"))
    }
}

/// Targets that are not rows of `calibration.csv`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldTargets {
    /// NGSIM's median net time gap in congestion (s): (space headway - leader length) / speed.
    pub net_gap_congested_median_s: f64,
    /// One sentence: where it comes from.
    pub net_gap_source: String,
}

/// One lane's density target.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneDensityTarget {
    /// "1".."5" (main lanes, 1 = leftmost) or "678" (auxiliary lane and ramps together).
    pub ngsim_lane: String,
    /// Mean over the section and the 45 minutes (veh per km of section length).
    pub target_vpkm: f64,
}

/// The targets file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetsSpec {
    source: String,
    lane_change_note: String,
    measures: Vec<TargetSpec>,
    #[serde(rename = "macro")]
    macro_field: MacroSpec,
    field_targets: FieldTargets,
    lane_densities: Vec<LaneDensityTarget>,
}

/// The targets file, checked.
#[derive(Debug, Clone)]
pub struct Targets {
    pub source: String,
    /// What the lane-change count means and how it is normalised.
    pub lane_change_note: String,
    /// In file order; a key appears at most once per source.
    pub measures: Vec<Target>,
    pub macro_field: MacroSpec,
    pub field_targets: FieldTargets,
    /// In file order; each NGSIM lane at most once.
    pub lane_densities: Vec<LaneDensityTarget>,
}

impl Targets {
    /// Loads and checks a targets file: every key one of [`MEASURES`], every source
    /// `ngsim_field` or `paper_table7`, no key twice for a source, every target positive; the
    /// error names the file and the field.
    pub fn load(file: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(file).map_err(|source| CalibrationError::Io { file: file.to_path_buf(), source })?;
        let spec: TargetsSpec = toml::from_str(&text).map_err(|e| CalibrationError::Parse { file: file.to_path_buf(), message: e.to_string() })?;
        let bad = |field: String, message: String| CalibrationError::Field { file: file.to_path_buf(), field, message };
        let positive =
            |field: String, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(bad(field, format!("must be a positive number, got {v}"))) };
        let mut seen = HashSet::new();
        let mut measures = Vec::new();
        for (i, m) in spec.measures.into_iter().enumerate() {
            if !MEASURES.iter().any(|(key, _)| *key == m.key) {
                return Err(bad(
                    format!("measures[{i}].key"),
                    format!("unknown measure `{}` (known: {})", m.key, MEASURES.map(|(key, _)| key).join(", ")),
                ));
            }
            let source = TargetSource::parse(&m.target_source).ok_or_else(|| {
                bad(format!("measures[{i}].target_source"), format!("unknown target source `{}` (known: ngsim_field, paper_table7)", m.target_source))
            })?;
            positive(format!("measures[{i}].target"), m.target)?;
            if !seen.insert((m.key.clone(), source)) {
                return Err(bad(format!("measures[{i}]"), format!("`{}` from `{}` appears twice", m.key, source.name())));
            }
            measures.push(Target { key: m.key, label: m.label, target: m.target, source, derivation: m.derivation });
        }
        if measures.is_empty() {
            return Err(bad("measures".into(), "no targets".into()));
        }
        positive("field_targets.net_gap_congested_median_s".into(), spec.field_targets.net_gap_congested_median_s)?;
        let mut lanes = HashSet::new();
        for (i, l) in spec.lane_densities.iter().enumerate() {
            if !NGSIM_LANES.contains(&l.ngsim_lane.as_str()) {
                return Err(bad(
                    format!("lane_densities[{i}].ngsim_lane"),
                    format!("unknown lane `{}` (known: {})", l.ngsim_lane, NGSIM_LANES.join(", ")),
                ));
            }
            if !lanes.insert(l.ngsim_lane.clone()) {
                return Err(bad(format!("lane_densities[{i}].ngsim_lane"), format!("lane `{}` appears twice", l.ngsim_lane)));
            }
            positive(format!("lane_densities[{i}].target_vpkm"), l.target_vpkm)?;
        }
        let mut macro_field = spec.macro_field;
        macro_field.summary_file = file.parent().unwrap_or(Path::new(".")).join(&macro_field.summary_file);
        Ok(Targets {
            source: spec.source,
            lane_change_note: spec.lane_change_note,
            measures,
            macro_field,
            field_targets: spec.field_targets,
            lane_densities: spec.lane_densities,
        })
    }

    /// The target of `key` from `source`, if the file has one.
    pub fn target(&self, key: &str, source: TargetSource) -> Option<&Target> {
        self.measures.iter().find(|t| t.key == key && t.source == source)
    }
}

/// The value of a measure in one run (NaN for a key [`MEASURES`] does not have; the targets
/// file is checked against it at load).
pub(crate) fn measure_value(m: &RunMeasures, key: &str) -> f64 {
    MEASURES.iter().find(|(k, _)| *k == key).map_or(f64::NAN, |(_, value)| value(m))
}

/// One compared row of `calibration.csv`.
#[derive(Debug, Clone)]
pub struct Row {
    pub key: String,
    pub label: String,
    pub target: f64,
    pub source: TargetSource,
    pub sim_mean: f64,
    /// Sample standard deviation over seeds (0 for one seed).
    pub sim_sd: f64,
    /// |sim_mean - target| / target * 100.
    pub error_pct: f64,
    /// GEH of the seed-mean flow against the target ([`geh`]); flows only.
    pub geh: Option<f64>,
}

/// The comparison table over runs: one row per target row, in the file's order.
pub fn compare(targets: &Targets, runs: &[RunMeasures]) -> Vec<Row> {
    targets
        .measures
        .iter()
        .map(|t| {
            let xs: Vec<f64> = runs.iter().map(|r| measure_value(r, &t.key)).collect();
            let (mean, sd) = mean_sd(&xs);
            Row {
                key: t.key.clone(),
                label: t.label.clone(),
                target: t.target,
                source: t.source,
                sim_mean: mean,
                sim_sd: sd,
                error_pct: (mean - t.target).abs() / t.target * 100.0,
                geh: is_flow(&t.key).then(|| geh(mean, t.target)),
            }
        })
        .collect()
}

/// `calibration.csv`: `measure,target,sim_mean,sim_sd,error_pct,target_source,geh` (`geh`
/// empty for rows that are not hourly flows).
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from("measure,target,sim_mean,sim_sd,error_pct,target_source,geh\n");
    for r in rows {
        let geh = r.geh.map_or(String::new(), |g| format!("{g:.3}"));
        let _ = writeln!(s, "{},{},{:.3},{:.3},{:.3},{},{geh}", r.key, r.target, r.sim_mean, r.sim_sd, r.error_pct, r.source.name());
    }
    s
}

/// NGSIM's macro field (104 x 540 cells of 20 ft x 5 s, upstream first) as the calibration
/// compares with it: its summary always, its fine speed field where the shared folder holds it.
#[derive(Debug, Clone)]
pub struct NgsimMacro {
    /// Every NGSIM-side measure comes from this ([`FieldSummary`]).
    pub summary: FieldSummary,
    /// The fine speed field (m/s) when loaded from the shared folder: the fine cell RMSE, the
    /// time-mean profile RMSE and `field.png`'s NGSIM panel need it.
    pub speed: Option<Vec<Vec<Option<f64>>>>,
    /// Where it came from (one sentence for the report).
    pub origin: String,
}

/// What a calibration without the full macro field cannot compare, and what to fetch.
pub const WITHOUT_FULL_FIELD: &str = "the fine cell RMSE (20 ft x 5 s, `cell_rmse_kmh`, `cell_rmse_per_seed_kmh`) and the time-mean profile RMSE are not computed and `field.png` shows NGSIM at 100 m x 60 s; every other measure is the same as with the full field. `scripts/get_ngsim` fetches the full material into $MPCFORMER_SHARED/ngsim (us101_macro/)";

impl NgsimMacro {
    /// The fields `spec` names under `shared_ngsim` when its velocity file is there (the three
    /// must have one shape), else the shipped summary `spec.summary_file`.
    pub(crate) fn load(spec: &MacroSpec, shared_ngsim: &Path) -> Result<Self, CalibrationError> {
        let speed_file = shared_ngsim.join(&spec.velocity_file);
        if !speed_file.exists() {
            let file = &spec.summary_file;
            let text = std::fs::read_to_string(file).map_err(|source| CalibrationError::Io { file: file.clone(), source })?;
            let summary = FieldSummary::from_csv(&text).map_err(|message| CalibrationError::Parse { file: file.clone(), message })?;
            let origin = format!(
                "NGSIM's macro field from the shipped summary {} ({} not found): {WITHOUT_FULL_FIELD}.",
                file.display(),
                speed_file.display()
            );
            return Ok(NgsimMacro { summary, speed: None, origin });
        }
        let full = NgsimFields::load(spec, shared_ngsim)?;
        let speed = as_field(&full.speed);
        let summary = FieldSummary::of(&speed, Some((&full.flow, &full.density)));
        Ok(NgsimMacro { summary, speed: Some(speed), origin: format!("NGSIM's macro field from {}.", speed_file.display()) })
    }

    /// The reference of the field comparisons.
    pub(crate) fn reference(&self) -> Reference<'_> {
        Reference { summary: &self.summary, fine: self.speed.as_deref() }
    }

    /// Time cells of 5 s.
    pub(crate) fn cols(&self) -> usize {
        self.summary.columns.len()
    }
}

/// NGSIM's three macro fields as read, in SI units.
#[derive(Debug, Clone)]
pub struct NgsimFields {
    /// m/s.
    pub speed: Vec<Vec<f64>>,
    /// veh/s (all lanes).
    pub flow: Vec<Vec<f64>>,
    /// veh/m (all lanes).
    pub density: Vec<Vec<f64>>,
}

impl NgsimFields {
    /// Loads the fields `spec` names under `shared_ngsim`; the three must have one shape.
    pub fn load(spec: &MacroSpec, shared_ngsim: &Path) -> Result<Self, CalibrationError> {
        let speed_file = shared_ngsim.join(&spec.velocity_file);
        let speed = load_matrix(&speed_file, spec.to_mps)?;
        let flow_file = shared_ngsim.join(spec.flow_file());
        let flow = load_matrix(&flow_file, 1.0)?;
        let density_file = shared_ngsim.join(spec.density_file());
        let density = load_matrix(&density_file, 1.0 / spec.to_mps)?;
        let shape = |m: &[Vec<f64>]| (m.len(), m.first().map_or(0, |r| r.len()));
        for (file, m) in [(&flow_file, &flow), (&density_file, &density)] {
            if shape(m) != shape(&speed) {
                return Err(CalibrationError::Data {
                    file: file.clone(),
                    line: 1,
                    message: format!("{:?} rows x columns, the velocity file has {:?}", shape(m), shape(&speed)),
                });
            }
        }
        Ok(NgsimFields { speed, flow, density })
    }

    /// The summary of the three fields.
    pub fn summary(&self) -> FieldSummary {
        FieldSummary::of(&as_field(&self.speed), Some((&self.flow, &self.density)))
    }
}

/// A whitespace-separated matrix (rows x columns), values times `scale`.
pub(crate) fn load_matrix(file: &Path, scale: f64) -> Result<Vec<Vec<f64>>, CalibrationError> {
    let text = std::fs::read_to_string(file).map_err(|source| CalibrationError::Io { file: file.to_path_buf(), source })?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let row: Result<Vec<f64>, _> = line.split_whitespace().map(|t| t.parse::<f64>().map(|v| v * scale)).collect();
        let row = row.map_err(|e| CalibrationError::Data { file: file.to_path_buf(), line: i + 1, message: e.to_string() })?;
        if let Some(first) = rows.first() {
            let first: &Vec<f64> = first;
            if first.len() != row.len() {
                return Err(CalibrationError::Data {
                    file: file.to_path_buf(),
                    line: i + 1,
                    message: format!("{} columns, expected {}", row.len(), first.len()),
                });
            }
        }
        rows.push(row);
    }
    Ok(rows)
}

/// The mean over seeds of simulated fields (cells without data in every seed stay None).
pub(crate) fn mean_field(fields: &[&SpeedField]) -> Vec<Vec<Option<f64>>> {
    let (rows, cols) = (fields[0].rows, fields[0].cols);
    (0..rows)
        .map(|r| {
            (0..cols)
                .map(|c| {
                    let v: Vec<f64> = fields.iter().filter_map(|f| f.mean(r, c)).collect();
                    (!v.is_empty()).then(|| stats::mean(&v))
                })
                .collect()
        })
        .collect()
}

/// Field comparison figures (km/h).
#[derive(Debug, Clone)]
pub(crate) struct FieldComparison {
    /// RMSE over space-time cells of the compared window (sim mean field vs NGSIM, first
    /// `cols` columns of NGSIM).
    pub cell_rmse_kmh: f64,
    /// RMSE of the time-mean speed profile along the section (104 cells).
    pub profile_rmse_kmh: f64,
    pub ngsim_mean_kmh: f64,
    pub sim_mean_kmh: f64,
    pub cells: usize,
    pub cols: usize,
}

/// Compares a simulated mean field (m/s) with the NGSIM field (m/s, 104 x 540).
pub(crate) fn compare_fields(sim: &[Vec<Option<f64>>], ngsim: &[Vec<Option<f64>>]) -> FieldComparison {
    let ngsim: Vec<Vec<f64>> = ngsim.iter().map(|r| r.iter().map(|v| v.unwrap_or(f64::NAN)).collect()).collect();
    let rows = sim.len().min(ngsim.len()).min(MACRO_ROWS);
    let cols = sim.first().map_or(0, |r| r.len()).min(ngsim.first().map_or(0, |r| r.len()));
    let (mut se, mut n, mut sum_sim, mut sum_ng) = (0.0, 0usize, 0.0, 0.0);
    let mut profile_se = 0.0;
    let mut profile_n = 0;
    for r in 0..rows {
        let (mut ps, mut pn, mut pg) = (0.0, 0usize, 0.0);
        for c in 0..cols {
            pg += ngsim[r][c];
            if let Some(v) = sim[r][c] {
                let d = (v - ngsim[r][c]) * 3.6;
                se += d * d;
                n += 1;
                sum_sim += v;
                sum_ng += ngsim[r][c];
                ps += v;
                pn += 1;
            }
        }
        if pn > 0 && cols > 0 {
            let d = (ps / pn as f64 - pg / cols as f64) * 3.6;
            profile_se += d * d;
            profile_n += 1;
        }
    }
    FieldComparison {
        cell_rmse_kmh: (se / n.max(1) as f64).sqrt(),
        profile_rmse_kmh: (profile_se / profile_n.max(1) as f64).sqrt(),
        ngsim_mean_kmh: sum_ng / n.max(1) as f64 * 3.6,
        sim_mean_kmh: sum_sim / n.max(1) as f64 * 3.6,
        cells: n,
        cols,
    }
}

/// One row of `speed_field.csv`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FieldRow {
    pub key: &'static str,
    pub ngsim: f64,
    pub sim_mean: f64,
    pub sim_sd: f64,
}

/// The keys of the sixths' rows, upstream first.
pub(crate) const SIXTH_KEYS: [&str; SIXTHS] =
    ["speed_sixth_1_kmh", "speed_sixth_2_kmh", "speed_sixth_3_kmh", "speed_sixth_4_kmh", "speed_sixth_5_kmh", "speed_sixth_6_kmh"];

/// Mean and sd over the finite values of `xs`; (NaN, NaN) without one.
fn finite_mean_sd(xs: impl Iterator<Item = f64>) -> (f64, f64) {
    let xs: Vec<f64> = xs.filter(|v| v.is_finite()).collect();
    if xs.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        mean_sd(&xs)
    }
}

/// The simulated cell flows and densities of `field` ([`SpeedField::flow_density`]).
fn flow_density(field: &SpeedField) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let cell = |r, c| field.flow_density(r, c, FCD_PERIOD_S);
    let grid = |pick: fn((f64, f64)) -> f64| (0..field.rows).map(|r| (0..field.cols).map(|c| pick(cell(r, c))).collect()).collect();
    (grid(|(q, _)| q), grid(|(_, k)| k))
}

/// The field comparison rows of `speed_field.csv`; the NGSIM column is the same function applied
/// to NGSIM's field (its own RMSEs 0):
/// - `cell_rmse_kmh`: the seed-mean field (20 ft x 5 s) against NGSIM (sd: over the per-seed
///   RMSEs); `cell_rmse_per_seed_kmh`: the per-seed RMSEs' mean (both NaN without NGSIM's fine
///   field, [`WITHOUT_FULL_FIELD`]);
/// - `coarse_cell_rmse_kmh`: both fields averaged into 100 m x 60 s cells
///   ([`super::field::coarse`]), the seed-mean field (sd over seeds); `coarse_cell_rmse_per_seed_kmh`;
/// - per seed, mean +- sd: `mean_speed_kmh` (cells), `space_mean_speed_kmh` (Edie: total flow
///   over total density, [`space_mean_speed_kmh`]), `congested_share`, `wave_speed_kmh`,
///   `wave_correlation`, `speed_sixth_1_kmh`..`speed_sixth_6_kmh`;
/// - `net_gap_congested_median_s`: the runs' medians (mean +- sd) against the targets file's.
pub(crate) fn field_rows(ngsim: &NgsimMacro, runs: &[RunMeasures], targets: &Targets) -> Vec<FieldRow> {
    let fields: Vec<&SpeedField> = runs.iter().filter_map(|r| r.speed_field.as_ref()).collect();
    if fields.is_empty() {
        return Vec::new();
    }
    let reference = ngsim.reference();
    let cols = fields[0].cols.min(ngsim.cols());
    let ng = ngsim.summary.measures(cols);
    let seed_mean = field_measures(&mean_field(&fields), &reference, cols);
    let per_seed: Vec<FieldMeasures> = fields.iter().map(|f| field_measures(&mean_field(&[*f]), &reference, cols)).collect();
    let stat = |get: &dyn Fn(&FieldMeasures) -> f64| finite_mean_sd(per_seed.iter().map(get));
    let row = |key, get: &dyn Fn(&FieldMeasures) -> f64| {
        let (m, sd) = stat(get);
        FieldRow { key, ngsim: get(&ng), sim_mean: m, sim_sd: sd }
    };
    let (rmse_seed, rmse_seed_sd) = stat(&|m| m.cell_rmse_kmh);
    let (coarse_seed, coarse_seed_sd) = stat(&|m| m.coarse_cell_rmse_kmh);
    let (sms, sms_sd) = finite_mean_sd(fields.iter().map(|f| {
        let (q, k) = flow_density(f);
        space_mean_speed_kmh(&q, &k, cols)
    }));
    let (gap, gap_sd) = finite_mean_sd(runs.iter().map(|r| r.fcd.net_gap_congested_median_s));
    let mut rows = vec![
        FieldRow { key: "cell_rmse_kmh", ngsim: 0.0, sim_mean: seed_mean.cell_rmse_kmh, sim_sd: rmse_seed_sd },
        FieldRow { key: "cell_rmse_per_seed_kmh", ngsim: 0.0, sim_mean: rmse_seed, sim_sd: rmse_seed_sd },
        FieldRow { key: "coarse_cell_rmse_kmh", ngsim: 0.0, sim_mean: seed_mean.coarse_cell_rmse_kmh, sim_sd: coarse_seed_sd },
        FieldRow { key: "coarse_cell_rmse_per_seed_kmh", ngsim: 0.0, sim_mean: coarse_seed, sim_sd: coarse_seed_sd },
        row("mean_speed_kmh", &|m| m.mean_speed_kmh),
        FieldRow { key: "space_mean_speed_kmh", ngsim: ngsim.summary.space_mean_speed_kmh(cols), sim_mean: sms, sim_sd: sms_sd },
        row("congested_share", &|m| m.congested_share),
        row("wave_speed_kmh", &|m| m.wave_speed_kmh),
        row("wave_correlation", &|m| m.wave_correlation),
    ];
    for (k, key) in SIXTH_KEYS.into_iter().enumerate() {
        rows.push(row(key, &|m| m.sixths_kmh[k]));
    }
    rows.push(FieldRow { key: "net_gap_congested_median_s", ngsim: targets.field_targets.net_gap_congested_median_s, sim_mean: gap, sim_sd: gap_sd });
    rows
}

/// `speed_field.csv`: `measure,ngsim,sim_mean,sim_sd`.
pub(crate) fn field_csv(rows: &[FieldRow]) -> String {
    let mut s = String::from("measure,ngsim,sim_mean,sim_sd\n");
    for r in rows {
        let _ = writeln!(s, "{},{:.4},{:.4},{:.4}", r.key, r.ngsim, r.sim_mean, r.sim_sd);
    }
    s
}

/// One row of `speed_by_time.csv`: a [`TIME_WINDOW_S`] window from `minute_from`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TimeRow {
    pub minute_from: f64,
    pub ngsim_kmh: f64,
    pub sim_mean_kmh: f64,
    pub sim_sd_kmh: f64,
}

/// The mean cell speed of each 5-minute window ([`window_means_kmh`], all rows): NGSIM's and the
/// simulation's per seed (mean +- sd), windows of the simulated duration.
pub(crate) fn time_rows(ngsim: &NgsimMacro, runs: &[RunMeasures]) -> Vec<TimeRow> {
    let fields: Vec<&SpeedField> = runs.iter().filter_map(|r| r.speed_field.as_ref()).collect();
    let Some(first) = fields.first() else { return Vec::new() };
    let cols = first.cols.min(ngsim.cols());
    let ng = ngsim.summary.window_means_kmh(cols);
    let per_seed: Vec<Vec<f64>> = fields.iter().map(|f| FieldSummary::of(&mean_field(&[*f]), None).window_means_kmh(cols)).collect();
    ng.iter()
        .enumerate()
        .map(|(w, &ngsim_kmh)| {
            let (m, sd) = finite_mean_sd(per_seed.iter().map(|s| s[w]));
            TimeRow { minute_from: w as f64 * TIME_WINDOW_S / 60.0, ngsim_kmh, sim_mean_kmh: m, sim_sd_kmh: sd }
        })
        .collect()
}

/// `speed_by_time.csv`: `minute_from,ngsim_kmh,sim_mean_kmh,sim_sd_kmh`.
pub(crate) fn time_csv(rows: &[TimeRow]) -> String {
    let mut s = String::from("minute_from,ngsim_kmh,sim_mean_kmh,sim_sd_kmh\n");
    for r in rows {
        let _ = writeln!(s, "{},{:.3},{:.3},{:.3}", r.minute_from, r.ngsim_kmh, r.sim_mean_kmh, r.sim_sd_kmh);
    }
    s
}

/// One row of `lane_density.csv`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LaneRow {
    pub ngsim_lane: String,
    pub target_vpkm: f64,
    pub sim_mean: f64,
    pub sim_sd: f64,
    pub error_pct: f64,
}

/// The per-lane densities ([`super::sim::FcdMeasures::lane_density_vpkm`], mean +- sd over
/// seeds) against the targets file's `[[lane_densities]]`, in its order.
pub(crate) fn lane_rows(targets: &Targets, runs: &[RunMeasures]) -> Vec<LaneRow> {
    targets
        .lane_densities
        .iter()
        .filter_map(|t| {
            let i = NGSIM_LANES.iter().position(|l| *l == t.ngsim_lane)?;
            let (m, sd) = finite_mean_sd(runs.iter().map(|r| r.fcd.lane_density_vpkm[i]));
            Some(LaneRow {
                ngsim_lane: t.ngsim_lane.clone(),
                target_vpkm: t.target_vpkm,
                sim_mean: m,
                sim_sd: sd,
                error_pct: (m - t.target_vpkm).abs() / t.target_vpkm * 100.0,
            })
        })
        .collect()
}

/// `lane_density.csv`: `ngsim_lane,target_vpkm,sim_mean,sim_sd,error_pct`.
pub(crate) fn lane_csv(rows: &[LaneRow]) -> String {
    let mut s = String::from("ngsim_lane,target_vpkm,sim_mean,sim_sd,error_pct\n");
    for r in rows {
        let _ = writeln!(s, "{},{},{:.3},{:.3},{:.3}", r.ngsim_lane, r.target_vpkm, r.sim_mean, r.sim_sd, r.error_pct);
    }
    s
}

/// The wave correlation at and above which the simulated waves count as coherent (issue 24's
/// goal); below it the estimated wave speed is the best lag of noise, not a propagation speed.
pub(crate) const WAVE_CORRELATION_GOAL: f64 = 0.3;
/// Goal: the coarse-cell RMSE at most this (km/h).
pub(crate) const COARSE_RMSE_GOAL_KMH: f64 = 10.0;
/// Goal: the congested share and the wave speed within this share of NGSIM's.
pub(crate) const RELATIVE_GOAL: f64 = 0.25;
/// Goal: every sixth's speed within this of NGSIM's (km/h).
pub(crate) const SIXTH_GOAL_KMH: f64 = 5.0;
/// Goal: the median net gap in congestion within this of NGSIM's (s).
pub(crate) const NET_GAP_GOAL_S: f64 = 0.2;
/// Goal: every `ngsim_field` row within this (%), ...
pub(crate) const ROW_GOAL_PCT: f64 = 5.0;
/// ... and every flow's GEH below this.
pub(crate) const GEH_GOAL: f64 = 5.0;

/// Whether the simulated field has coherent upstream waves: its mean wave correlation is at
/// least [`WAVE_CORRELATION_GOAL`].
pub(crate) fn waves_coherent(rows: &[FieldRow]) -> bool {
    rows.iter().find(|r| r.key == "wave_correlation").is_some_and(|r| r.sim_mean >= WAVE_CORRELATION_GOAL)
}

/// The goals of the field comparison (issue 24): the seed-mean coarse-cell RMSE at most 10 km/h;
/// the congested share within 25 % of NGSIM's; the wave correlation at least 0.3 and the wave
/// speed within 25 % of NGSIM's, the latter only with coherent waves ([`waves_coherent`]); every
/// sixth within 5 km/h; the net gap within 0.2 s. Returns (row, met) for each.
pub(crate) fn field_goals(rows: &[FieldRow]) -> Vec<(&'static str, bool)> {
    let coherent = waves_coherent(rows);
    let relative = |r: &FieldRow| ((r.sim_mean - r.ngsim) / r.ngsim).abs();
    rows.iter()
        .filter_map(|r| match r.key {
            "coarse_cell_rmse_kmh" => Some((r.key, r.sim_mean <= COARSE_RMSE_GOAL_KMH)),
            "congested_share" => Some((r.key, relative(r) <= RELATIVE_GOAL)),
            "wave_correlation" => Some((r.key, coherent)),
            "wave_speed_kmh" => Some((r.key, coherent && relative(r) <= RELATIVE_GOAL)),
            "net_gap_congested_median_s" => Some((r.key, (r.sim_mean - r.ngsim).abs() <= NET_GAP_GOAL_S)),
            k if SIXTH_KEYS.contains(&k) => Some((r.key, (r.sim_mean - r.ngsim).abs() <= SIXTH_GOAL_KMH)),
            _ => None,
        })
        .collect()
}

/// The comparison tables of one calibration report, as `calibration.md` shows them.
pub(crate) struct Tables<'a> {
    pub rows: &'a [Row],
    pub runs: &'a [RunMeasures],
    pub field: Option<&'a FieldComparison>,
    pub field_rows: &'a [FieldRow],
    pub time_rows: &'a [TimeRow],
    pub lane_rows: &'a [LaneRow],
}

/// "met", "missed" or "-" (no goal) for `key` among `goals`.
fn goal_mark(goals: &[(&str, bool)], key: &str) -> &'static str {
    match goals.iter().find(|(k, _)| *k == key) {
        Some((_, true)) => "met",
        Some((_, false)) => "missed",
        None => "-",
    }
}

/// `calibration.md`: the Table 7 layout with NGSIM's field and Table 7 side by side, run health,
/// the field comparison, the speed over time and the per-lane densities.
pub(crate) fn markdown(t: &Tables, header: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Calibration against NGSIM US-101\n\n{header}\n");
    let _ = writeln!(
        s,
        "| Comparison | NGSIM field | Table 7 | The calibrated simulation platform | Error vs NGSIM field | GEH vs NGSIM field | Error vs Table 7 |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    let mut keys: Vec<&str> = Vec::new();
    for r in t.rows {
        if !keys.contains(&r.key.as_str()) {
            keys.push(&r.key);
        }
    }
    for key in keys {
        let of = |source| t.rows.iter().find(|r| r.key == key && r.source == source);
        let (field, table7) = (of(TargetSource::NgsimField), of(TargetSource::PaperTable7));
        let Some(any) = field.or(table7) else { continue };
        let digits = if key == "avg_speed_kmh" { 2 } else { 0 };
        let target = |r: Option<&Row>| r.map_or("-".to_string(), |r| format!("{}", r.target));
        let error = |r: Option<&Row>| r.map_or("-".to_string(), |r| format!("{:.2}%", r.error_pct));
        let geh = field.and_then(|r| r.geh).map_or("-".to_string(), |g| format!("{g:.2}"));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.*} ± {:.*} | {} | {geh} | {} |",
            any.label,
            target(field),
            target(table7),
            digits,
            any.sim_mean,
            digits,
            any.sim_sd,
            error(field),
            error(table7)
        );
    }
    let _ = writeln!(
        s,
        "\nThe flow rows differ between the two sources because Table 7's flows are less than half of NGSIM's measured field at the same speed: they cannot coexist with NGSIM's speeds and headways (scripts/ngsim_consistency), so the world follows the field (goals: every NGSIM-field row within {ROW_GOAL_PCT} %, flows with GEH < {GEH_GOAL}; GEH = sqrt(2 (m - c)^2 / (m + c)) of the hourly flows)."
    );
    let runs = t.runs;
    let teleports: f64 = runs.iter().map(|r| r.stats.teleports).sum();
    let collisions: f64 = runs.iter().map(|r| r.stats.collisions).sum();
    let backlog = runs.iter().map(|r| r.stats.waiting).fold(0.0, f64::max);
    let (dens, _) = mean_sd(&runs.iter().map(|r| r.density_vpkm).collect::<Vec<_>>());
    let _ = writeln!(
        s,
        "\nRuns: {} seeds ({}), {} s measured each. Teleports: {teleports}, collisions: {collisions}, largest insertion backlog at the end: {backlog} vehicles. Mean density in the section: {dens:.1} veh/km (all lanes).",
        runs.len(),
        runs.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", "),
        runs.first().map_or(0.0, |r| r.duration_s)
    );
    if let Some(f) = t.field {
        let _ = writeln!(
            s,
            "\nSpeed field vs NGSIM macro field (`field.png`, `speed_field.csv`; {} time cells of 5 s x 104 cells of 20 ft): seed-mean field: cell RMSE {:.2} km/h, time-mean profile RMSE {:.2} km/h; mean over compared cells NGSIM {:.2} km/h, simulation {:.2} km/h ({} cells).",
            f.cols, f.cell_rmse_kmh, f.profile_rmse_kmh, f.ngsim_mean_kmh, f.sim_mean_kmh, f.cells
        );
    }
    if !t.field_rows.is_empty() {
        let goals = field_goals(t.field_rows);
        let _ = writeln!(s, "\n| Field measure | NGSIM | Simulation (mean ± sd over seeds) | Goal |\n|---|---|---|---|");
        for r in t.field_rows {
            let _ = writeln!(s, "| {} | {:.3} | {:.3} ± {:.3} | {} |", r.key, r.ngsim, r.sim_mean, r.sim_sd, goal_mark(&goals, r.key));
        }
        let _ = writeln!(
            s,
            "\ncell_rmse_kmh: the seed-mean field against NGSIM at 20 ft x 5 s; coarse_cell_rmse_kmh: both averaged into 100 m x 60 s cells first (goal <= {COARSE_RMSE_GOAL_KMH}; one realisation cannot reproduce every wave's phase cell by cell); mean_speed_kmh: mean over cells; space_mean_speed_kmh: total flow over total density (Edie; NGSIM from us101_macro's flow and density, the simulation from its 1 s samples: the mean of their speeds); congested_share: cells below 40 km/h (goal: within 25 %); wave_speed_kmh: upstream propagation speed from the cross-correlation of the detrended speeds of the 8 most upstream and 8 most downstream cells (same estimator on both fields; goal: within 25 %, only with coherent waves: wave_correlation >= {WAVE_CORRELATION_GOAL}); speed_sixth_k_kmh: mean cell speed over the k-th sixth of the 104 rows, upstream first (`speed_sixths.png`; goal: within {SIXTH_GOAL_KMH} km/h); net_gap_congested_median_s: median over samples on freeway lanes in the section between 0.5 m/s and 40 km/h of the bumper-to-bumper gap to the leader / own speed (per run; mean ± sd over seeds; goal: within {NET_GAP_GOAL_S} s)."
        );
    }
    if !t.time_rows.is_empty() {
        let _ = writeln!(s, "\nSpeed over time (`speed_by_time.csv`: mean cell speed of each 5-minute window, all 104 rows):\n\n| Minutes | NGSIM (km/h) | Simulation (km/h, mean ± sd) |\n|---|---|---|");
        for r in t.time_rows {
            let _ = writeln!(
                s,
                "| {}-{} | {:.1} | {:.1} ± {:.1} |",
                r.minute_from,
                r.minute_from + TIME_WINDOW_S / 60.0,
                r.ngsim_kmh,
                r.sim_mean_kmh,
                r.sim_sd_kmh
            );
        }
    }
    if !t.lane_rows.is_empty() {
        let _ = writeln!(
            s,
            "\nDensity per lane (`lane_density.csv`; veh per km of section length, mean over the section and the measured window; NGSIM lane 1 = leftmost = SUMO main lane 4, 678 = the auxiliary lane of `weave` and both ramps where they lie beside the section):\n\n| NGSIM lane | NGSIM (us101_lanes) | Simulation (mean ± sd) | Error |\n|---|---|---|---|"
        );
        for r in t.lane_rows {
            let _ = writeln!(s, "| {} | {:.2} | {:.2} ± {:.2} | {:.1}% |", r.ngsim_lane, r.target_vpkm, r.sim_mean, r.sim_sd, r.error_pct);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geh_of_known_flows() {
        // sqrt(2 * 200^2 / 2000) = sqrt(40).
        assert!((geh(1100.0, 900.0) - 40f64.sqrt()).abs() < 1e-12);
        assert_eq!(geh(500.0, 500.0), 0.0);
        assert_eq!(geh(0.0, 0.0), 0.0);
        // Symmetric in model and count.
        assert_eq!(geh(7566.0, 7200.0), geh(7200.0, 7566.0));
        assert!(is_flow("main_entrance_vph") && !is_flow("avg_speed_kmh") && !is_flow("lane_changes"));
    }

    /// The shipped targets file with `edit` applied, loaded from a temporary copy.
    fn load_edited(edit: impl Fn(String) -> String) -> Result<Targets, CalibrationError> {
        let shipped = crate::tools::project_root().unwrap().join("scenarios/calibration_targets.toml");
        let text = std::fs::read_to_string(&shipped).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("targets.toml");
        std::fs::write(&file, edit(text)).unwrap();
        Targets::load(&file)
    }

    #[test]
    fn the_shipped_targets_load_with_both_sources() {
        let t = load_edited(|t| t).unwrap();
        assert_eq!(t.measures.len(), 12);
        for (key, _) in MEASURES {
            assert!(t.target(key, TargetSource::NgsimField).is_some() && t.target(key, TargetSource::PaperTable7).is_some(), "{key}");
        }
        assert_eq!(t.target("main_entrance_vph", TargetSource::PaperTable7).unwrap().target, 3240.0);
        assert_eq!(t.lane_densities.iter().map(|l| l.ngsim_lane.as_str()).collect::<Vec<_>>(), NGSIM_LANES);
        assert!(t.field_targets.net_gap_congested_median_s > 0.0);
        assert_eq!(t.macro_field.flow_file(), "us101_macro/flow_vehps.txt");
        assert_eq!(t.macro_field.density_file(), "us101_macro/density_vehpft.txt");
    }

    #[test]
    fn bad_targets_name_the_file_and_the_field() {
        let err = |edit: &dyn Fn(String) -> String| load_edited(edit).unwrap_err().to_string();
        let e = err(&|t| t.replacen("target_source = \"ngsim_field\"", "target_source = \"ngsim_guess\"", 1));
        assert!(e.contains("targets.toml") && e.contains("measures[0].target_source") && e.contains("ngsim_guess"), "{e}");
        // The second row made a duplicate of the first (same key, same source).
        let e = err(&|t| t.replacen("key = \"on_entrance_vph\"", "key = \"main_entrance_vph\"", 1));
        assert!(e.contains("measures[1]") && e.contains("`main_entrance_vph` from `ngsim_field` appears twice"), "{e}");
        let e = err(&|t| t.replacen("key = \"main_entrance_vph\"", "key = \"main_entrance\"", 1));
        assert!(e.contains("measures[0].key") && e.contains("unknown measure `main_entrance`"), "{e}");
        let e = err(&|t| t.replacen("\ntarget = ", "\ntarget = -", 1));
        assert!(e.contains("measures[0].target") && e.contains("positive"), "{e}");
        let e = err(&|t| t.replacen("ngsim_lane = \"678\"", "ngsim_lane = \"6\"", 1));
        assert!(e.contains("lane_densities[5].ngsim_lane") && e.contains("unknown lane `6`"), "{e}");
        let e = err(&|t| t.replacen("ngsim_lane = \"2\"", "ngsim_lane = \"1\"", 1));
        assert!(e.contains("lane_densities[1].ngsim_lane") && e.contains("appears twice"), "{e}");
        let e = err(&|t| t.replace("net_gap_congested_median_s = 1.575", "net_gap_congested_median_s = 0.0"));
        assert!(e.contains("field_targets.net_gap_congested_median_s"), "{e}");
        // The old schema (`ngsim = ...`) is refused by name.
        let e = err(&|t| t.replacen("\ntarget = ", "\nngsim = ", 1));
        assert!(e.contains("targets.toml") && e.contains("ngsim"), "{e}");
    }

    #[test]
    fn csv_rows_carry_their_source_and_flows_their_geh() {
        let row = |key: &str, source, target, sim_mean| Row {
            key: key.into(),
            label: key.into(),
            target,
            source,
            sim_mean,
            sim_sd: 1.0,
            error_pct: (sim_mean - target) / target * 100.0,
            geh: is_flow(key).then(|| geh(sim_mean, target)),
        };
        let text =
            csv(&[row("main_entrance_vph", TargetSource::NgsimField, 900.0, 1100.0), row("avg_speed_kmh", TargetSource::PaperTable7, 34.23, 34.23)]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "measure,target,sim_mean,sim_sd,error_pct,target_source,geh");
        assert_eq!(lines[1], "main_entrance_vph,900,1100.000,1.000,22.222,ngsim_field,6.325");
        assert_eq!(lines[2], "avg_speed_kmh,34.23,34.230,1.000,0.000,paper_table7,");
    }
}
