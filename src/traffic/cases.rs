//! Every case of the world side by side (`mpcformer calibrate --all-cases`): each case's summary
//! file (`case.csv` in its report folder, read back so a stopped run resumes) and the tables and
//! plot over all cases: `cases.csv` (`case,vc,style,ego_region_speed_kmh,congested_share`, seed
//! means), `cases.md` (with the sds and the v/c goal) and `speed_sixths.png` (NGSIM and every
//! case's speed by sixth).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::calibration::{FieldRow, SIXTH_KEYS};
use super::field::sixth_centres_m;
use super::plots::ProfileLine;
use super::scenario::CaseSpec;
use super::sim::{RunMeasures, MACRO_ROWS};
use crate::metrics::stats::mean_sd;

/// A case's summary file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}; delete the case's folder to rerun it")]
pub struct CaseFileError {
    pub file: PathBuf,
    pub message: String,
}

/// A case report's summary file, read back by `--all-cases`.
pub(crate) const CASE_FILE: &str = "case.csv";

/// What `cases.csv` takes from one case's report (means and sds over seeds).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CaseSummary {
    pub case: String,
    pub vc: f64,
    /// The case's styles and shares, e.g. `aggressive` or `aggressive 0.5 + normal 0.5`.
    pub style: String,
    /// (mean, sd), km/h ([`super::sim::FcdMeasures::ego_region_speed_kmh`]).
    pub ego_region_speed_kmh: (f64, f64),
    /// (mean, sd) of the share of cells below 40 km/h.
    pub congested_share: (f64, f64),
    /// Per sixth: (centre m, mean km/h, sd km/h).
    pub sixths: Vec<(f64, f64, f64)>,
}

/// The style column of a case: its single style, or each style with its share.
pub(crate) fn style_label(case: &CaseSpec) -> String {
    if case.mix.len() == 1 {
        return case.mix.keys().next().cloned().unwrap_or_default();
    }
    let total: f64 = case.mix.values().sum();
    case.mix.iter().map(|(k, v)| format!("{k} {:.2}", v / total)).collect::<Vec<_>>().join(" + ")
}

impl CaseSummary {
    /// The summary of a case's runs and field rows.
    pub(crate) fn of(case: &CaseSpec, runs: &[RunMeasures], frows: &[FieldRow]) -> Self {
        let finite: Vec<f64> = runs.iter().map(|r| r.fcd.ego_region_speed_kmh).filter(|v| v.is_finite()).collect();
        let ego = if finite.is_empty() { (f64::NAN, f64::NAN) } else { mean_sd(&finite) };
        let row = |key: &str| frows.iter().find(|r| r.key == key).map_or((f64::NAN, f64::NAN), |r| (r.sim_mean, r.sim_sd));
        let centres = sixth_centres_m(MACRO_ROWS);
        let sixths = SIXTH_KEYS.iter().zip(centres).map(|(k, x)| (x, row(k).0, row(k).1)).collect();
        CaseSummary {
            case: case.name.clone(),
            vc: case.vc,
            style: style_label(case),
            ego_region_speed_kmh: ego,
            congested_share: row("congested_share"),
            sixths,
        }
    }

    /// `case.csv`: `case,vc,style,ego_region_speed_kmh,ego_region_speed_sd_kmh,congested_share,
    /// congested_share_sd,sixth_centres_m,sixth_means_kmh,sixth_sds_kmh` (the last three `;`-separated).
    pub(crate) fn csv(&self) -> String {
        let join = |f: fn(&(f64, f64, f64)) -> f64| self.sixths.iter().map(|p| format!("{:.4}", f(p))).collect::<Vec<_>>().join(";");
        format!(
            "case,vc,style,ego_region_speed_kmh,ego_region_speed_sd_kmh,congested_share,congested_share_sd,sixth_centres_m,sixth_means_kmh,sixth_sds_kmh\n{},{},{},{:.4},{:.4},{:.4},{:.4},{},{},{}\n",
            self.case,
            self.vc,
            self.style,
            self.ego_region_speed_kmh.0,
            self.ego_region_speed_kmh.1,
            self.congested_share.0,
            self.congested_share.1,
            join(|p| p.0),
            join(|p| p.1),
            join(|p| p.2)
        )
    }

    /// Reads a `case.csv` written by [`Self::csv`]; the error names the file.
    pub(crate) fn read(file: &Path) -> Result<Self, CaseFileError> {
        let text = std::fs::read_to_string(file).map_err(|e| CaseFileError { file: file.to_path_buf(), message: e.to_string() })?;
        let bad = |m: &str| CaseFileError { file: file.to_path_buf(), message: m.to_string() };
        let line = text.lines().nth(1).ok_or_else(|| bad("no data row"))?;
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 10 {
            return Err(bad(&format!("{} fields, expected 10", f.len())));
        }
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad(&format!("`{s}` is not a number")));
        let list = |s: &str| s.split(';').map(num).collect::<Result<Vec<f64>, _>>();
        let (xs, ms, sds) = (list(f[7])?, list(f[8])?, list(f[9])?);
        let sixths = xs.iter().zip(&ms).zip(&sds).map(|((x, m), sd)| (*x, *m, *sd)).collect();
        Ok(CaseSummary {
            case: f[0].to_string(),
            vc: num(f[1])?,
            style: f[2].to_string(),
            ego_region_speed_kmh: (num(f[3])?, num(f[4])?),
            congested_share: (num(f[5])?, num(f[6])?),
            sixths,
        })
    }
}

/// The goal of issue 24: the ego-region speed at the high v/c at most this share of that at the
/// low v/c, for each style.
pub(crate) const VC_SPEED_RATIO_GOAL: f64 = 0.75;

/// The summaries of every case and NGSIM's speed by sixth.
#[derive(Debug, Clone)]
pub(crate) struct Cases {
    pub summaries: Vec<CaseSummary>,
    pub ngsim: ProfileLine,
}

impl Cases {
    /// `cases.csv`: `case,vc,style,ego_region_speed_kmh,congested_share` (seed means).
    pub(crate) fn csv(&self) -> String {
        let mut s = String::from("case,vc,style,ego_region_speed_kmh,congested_share\n");
        for c in &self.summaries {
            let _ = writeln!(s, "{},{},{},{:.3},{:.4}", c.case, c.vc, c.style, c.ego_region_speed_kmh.0, c.congested_share.0);
        }
        s
    }

    /// Per style with at least two v/c values: (style, lowest v/c, its speed, highest v/c, its speed).
    pub(crate) fn vc_contrasts(&self) -> Vec<(String, f64, f64, f64, f64)> {
        let mut styles: Vec<&str> = self.summaries.iter().map(|c| c.style.as_str()).collect();
        styles.dedup();
        styles.sort();
        styles.dedup();
        styles
            .into_iter()
            .filter_map(|style| {
                let of: Vec<&CaseSummary> = self.summaries.iter().filter(|c| c.style == style).collect();
                let lo = of.iter().min_by(|a, b| a.vc.total_cmp(&b.vc))?;
                let hi = of.iter().max_by(|a, b| a.vc.total_cmp(&b.vc))?;
                (hi.vc > lo.vc).then(|| (style.to_string(), lo.vc, lo.ego_region_speed_kmh.0, hi.vc, hi.ego_region_speed_kmh.0))
            })
            .collect()
    }

    /// `cases.md`: the table with sds and, per style, the ego-region speed at the highest v/c over
    /// that at the lowest against [`VC_SPEED_RATIO_GOAL`].
    pub(crate) fn markdown(&self, header: &str) -> String {
        let mut s = format!("# The world's cases\n\n{header}\n\n");
        s.push_str("| Case | v/c | Style | Ego-region speed (km/h, mean ± sd) | Congested share (cells < 40 km/h) |\n|---|---|---|---|---|\n");
        for c in &self.summaries {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.1} ± {:.1} | {:.2} ± {:.2} |",
                c.case, c.vc, c.style, c.ego_region_speed_kmh.0, c.ego_region_speed_kmh.1, c.congested_share.0, c.congested_share.1
            );
        }
        s.push_str("\nEgo-region speed: space-mean speed (mean of the 1 s samples) on the freeway lanes from the closed-loop ego's start (`corridor.toml` `[ego_start] s_m`) to where the off-ramp diverges; congested share over the study section's 20 ft x 5 s cells.\n");
        for (style, lo_vc, lo, hi_vc, hi) in self.vc_contrasts() {
            let ratio = hi / lo;
            let met = if ratio <= VC_SPEED_RATIO_GOAL { "met" } else { "missed" };
            let _ = writeln!(s, "\n{style}: ego-region speed at v/c {hi_vc} / at v/c {lo_vc} = {hi:.1} / {lo:.1} = {ratio:.2} (goal <= {VC_SPEED_RATIO_GOAL}: {met}).");
        }
        s
    }

    /// The lines of `speed_sixths.png`: NGSIM, then each case (with its sd bars).
    pub(crate) fn lines(&self) -> Vec<ProfileLine> {
        let mut lines = vec![self.ngsim.clone()];
        lines.extend(
            self.summaries.iter().map(|c| ProfileLine { label: format!("{} (v/c {}, {})", c.case, c.vc, c.style), points: c.sixths.clone() }),
        );
        lines
    }
}
