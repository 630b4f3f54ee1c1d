//! Calibration against NGSIM: the targets file (Table 7 of the paper), the comparison table
//! (mean +- sd over seeds, error %), its CSV/Markdown texts, and the
//! comparison of the simulated space-time speed field with the NGSIM macro field.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::field::{as_field, field_measures, FieldMeasures};
use super::sim::{RunMeasures, SpeedField, MACRO_ROWS};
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

/// One target row.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    pub key: String,
    /// The row label in Table 7.
    pub label: String,
    pub ngsim: f64,
}

/// The NGSIM macro field reference.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MacroSpec {
    /// Velocity file, relative to the shared NGSIM folder.
    pub velocity_file: String,
    /// Multiply the file's values by this to get m/s (ft/s -> m/s = 0.3048).
    pub to_mps: f64,
}

/// The targets file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Targets {
    pub source: String,
    /// What the lane-change count means and how it is normalised.
    pub lane_change_note: String,
    pub measures: Vec<Target>,
    #[serde(rename = "macro")]
    pub macro_field: MacroSpec,
}

impl Targets {
    pub fn load(file: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(file).map_err(|source| CalibrationError::Io { file: file.to_path_buf(), source })?;
        let t: Targets = toml::from_str(&text).map_err(|e| CalibrationError::Parse { file: file.to_path_buf(), message: e.to_string() })?;
        for (i, m) in t.measures.iter().enumerate() {
            if !MEASURES.iter().any(|(key, _)| *key == m.key) {
                return Err(CalibrationError::Field {
                    file: file.to_path_buf(),
                    field: format!("measures[{i}].key"),
                    message: format!("unknown measure `{}` (known: {})", m.key, MEASURES.map(|(key, _)| key).join(", ")),
                });
            }
            if !(m.ngsim.is_finite() && m.ngsim > 0.0) {
                return Err(CalibrationError::Field {
                    file: file.to_path_buf(),
                    field: format!("measures[{i}].ngsim"),
                    message: format!("must be a positive number, got {}", m.ngsim),
                });
            }
        }
        if t.measures.is_empty() {
            return Err(CalibrationError::Field { file: file.to_path_buf(), field: "measures".into(), message: "no targets".into() });
        }
        Ok(t)
    }
}

/// The value of a measure in one run (NaN for a key [`MEASURES`] does not have; the targets
/// file is checked against it at load).
pub(crate) fn measure_value(m: &RunMeasures, key: &str) -> f64 {
    MEASURES.iter().find(|(k, _)| *k == key).map_or(f64::NAN, |(_, value)| value(m))
}

/// One compared row.
#[derive(Debug, Clone)]
pub struct Row {
    pub key: String,
    pub label: String,
    pub ngsim: f64,
    pub sim_mean: f64,
    /// Sample standard deviation over seeds (0 for one seed).
    pub sim_sd: f64,
    /// |sim_mean - ngsim| / ngsim * 100.
    pub error_pct: f64,
}

/// The comparison table over runs.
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
                ngsim: t.ngsim,
                sim_mean: mean,
                sim_sd: sd,
                error_pct: (mean - t.ngsim).abs() / t.ngsim * 100.0,
            }
        })
        .collect()
}

/// `calibration.csv`: `measure,ngsim,sim_mean,sim_sd,error_pct`.
pub fn csv(rows: &[Row]) -> String {
    let mut s = String::from("measure,ngsim,sim_mean,sim_sd,error_pct\n");
    for r in rows {
        let _ = writeln!(s, "{},{},{:.3},{:.3},{:.3}", r.key, r.ngsim, r.sim_mean, r.sim_sd, r.error_pct);
    }
    s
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
pub(crate) fn compare_fields(sim: &[Vec<Option<f64>>], ngsim: &[Vec<f64>]) -> FieldComparison {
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

/// The field comparison rows: `cell_rmse_kmh` (the seed-mean field against NGSIM; sd over the
/// per-seed RMSEs), `cell_rmse_per_seed_kmh`, and per seed (mean +- sd) `mean_speed_kmh`,
/// `congested_share`, `wave_speed_kmh`, `wave_correlation`; the NGSIM column is the same
/// function applied to the NGSIM field (its own RMSE 0).
pub(crate) fn field_rows(ngsim: &[Vec<f64>], fields: &[&SpeedField]) -> Vec<FieldRow> {
    let reference = as_field(ngsim);
    let cols = fields.first().map_or(0, |f| f.cols).min(ngsim.first().map_or(0, |r| r.len()));
    let ng = field_measures(&reference, &reference, cols);
    let seed_mean = field_measures(&mean_field(fields), &reference, cols);
    let per_seed: Vec<FieldMeasures> = fields.iter().map(|f| field_measures(&mean_field(&[*f]), &reference, cols)).collect();
    let stat = |get: &dyn Fn(&FieldMeasures) -> f64| {
        let xs: Vec<f64> = per_seed.iter().map(get).filter(|v| v.is_finite()).collect();
        if xs.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            mean_sd(&xs)
        }
    };
    let (rmse_seed, rmse_seed_sd) = stat(&|m| m.cell_rmse_kmh);
    let row = |key, get: &dyn Fn(&FieldMeasures) -> f64| {
        let (m, sd) = stat(get);
        FieldRow { key, ngsim: get(&ng), sim_mean: m, sim_sd: sd }
    };
    vec![
        FieldRow { key: "cell_rmse_kmh", ngsim: 0.0, sim_mean: seed_mean.cell_rmse_kmh, sim_sd: rmse_seed_sd },
        FieldRow { key: "cell_rmse_per_seed_kmh", ngsim: 0.0, sim_mean: rmse_seed, sim_sd: rmse_seed_sd },
        row("mean_speed_kmh", &|m| m.mean_speed_kmh),
        row("congested_share", &|m| m.congested_share),
        row("wave_speed_kmh", &|m| m.wave_speed_kmh),
        row("wave_correlation", &|m| m.wave_correlation),
    ]
}

/// `speed_field.csv`: `measure,ngsim,sim_mean,sim_sd`.
pub(crate) fn field_csv(rows: &[FieldRow]) -> String {
    let mut s = String::from("measure,ngsim,sim_mean,sim_sd\n");
    for r in rows {
        let _ = writeln!(s, "{},{:.4},{:.4},{:.4}", r.key, r.ngsim, r.sim_mean, r.sim_sd);
    }
    s
}

/// Share of NGSIM's wave correlation below which the simulated waves count as incoherent: their
/// estimated speed is then the best lag of noise, not a propagation speed.
pub(crate) const COHERENT_WAVE_SHARE: f64 = 0.5;

/// Whether the simulated field has coherent upstream waves: its mean wave correlation is at least
/// [`COHERENT_WAVE_SHARE`] of NGSIM's (NGSIM over 45 minutes: 0.60, so 0.30).
pub(crate) fn waves_coherent(rows: &[FieldRow]) -> bool {
    rows.iter().find(|r| r.key == "wave_correlation").is_some_and(|r| r.sim_mean >= COHERENT_WAVE_SHARE * r.ngsim)
}

/// The goals of the field comparison (issue 13): the seed-mean cell RMSE at most 8 km/h, the
/// congested share and the wave speed within 25 % of NGSIM's, the wave speed only where the waves
/// are coherent ([`waves_coherent`]). Returns (row, met) for each.
pub(crate) fn field_goals(rows: &[FieldRow]) -> Vec<(&'static str, bool)> {
    let coherent = waves_coherent(rows);
    rows.iter()
        .filter_map(|r| match r.key {
            "cell_rmse_kmh" => Some((r.key, r.sim_mean <= 8.0)),
            "congested_share" => Some((r.key, ((r.sim_mean - r.ngsim) / r.ngsim).abs() <= 0.25)),
            "wave_speed_kmh" => Some((r.key, coherent && ((r.sim_mean - r.ngsim) / r.ngsim).abs() <= 0.25)),
            _ => None,
        })
        .collect()
}

/// `calibration.md`: Table 7 layout plus run health and the field comparison.
pub(crate) fn markdown(rows: &[Row], runs: &[RunMeasures], field: Option<&FieldComparison>, field_rows: &[FieldRow], header: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Calibration against NGSIM US-101\n\n{header}\n");
    let _ = writeln!(s, "| Comparison | NGSIM | The calibrated simulation platform | Error |");
    let _ = writeln!(s, "|---|---|---|---|");
    for r in rows {
        let digits = if r.key == "avg_speed_kmh" { 2 } else { 0 };
        let _ = writeln!(s, "| {} | {} | {:.*} ± {:.*} | {:.2}% |", r.label, r.ngsim, digits, r.sim_mean, digits, r.sim_sd, r.error_pct);
    }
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
    if let Some(f) = field {
        let _ = writeln!(
            s,
            "\nSpeed field vs NGSIM macro field (`field.png`, `speed_field.csv`; {} time cells of 5 s x 104 cells of 20 ft): seed-mean field: cell RMSE {:.2} km/h, time-mean profile RMSE {:.2} km/h; mean over compared cells NGSIM {:.2} km/h, simulation {:.2} km/h ({} cells).",
            f.cols, f.cell_rmse_kmh, f.profile_rmse_kmh, f.ngsim_mean_kmh, f.sim_mean_kmh, f.cells
        );
    }
    if !field_rows.is_empty() {
        let goals = field_goals(field_rows);
        let _ = writeln!(s, "\n| Field measure | NGSIM | Simulation (mean ± sd over seeds) | Goal |\n|---|---|---|---|");
        for r in field_rows {
            let goal = match goals.iter().find(|(k, _)| *k == r.key) {
                Some((_, true)) => "met",
                Some((_, false)) => "missed",
                None => "-",
            };
            let _ = writeln!(s, "| {} | {:.3} | {:.3} ± {:.3} | {goal} |", r.key, r.ngsim, r.sim_mean, r.sim_sd);
        }
        let _ = writeln!(
            s,
            "\ncell_rmse_kmh: the seed-mean field against NGSIM (goal <= 8); congested_share: cells below 40 km/h; wave_speed_kmh: upstream propagation speed from the cross-correlation of the detrended speeds of the 8 most upstream and 8 most downstream cells (same estimator on both fields); goals for share and wave speed: within 25 % of NGSIM, the wave speed only with coherent waves (a wave correlation of at least half of NGSIM's; below it the estimate is the best lag of noise)."
        );
    }
    s
}
