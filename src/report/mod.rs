//! `mpcformer report DIR`: tables and plots rebuilt from `DIR/episodes.jsonl` alone.
//!
//! Writes `table9.csv` ([`tables::TABLE9_COLUMNS`]: rates, episodes left out, fallback share,
//! configuration), `table9.md` (paper layout, the paper's figures beside), `metrics.csv`/`metrics.md`,
//! `collisions.md` (each collision's forensics and its `mpcformer replay` command), and PNG
//! plots: `fig12_offramp_duration.png`, `fig13_average_speed.png`, `fig14_time_headway.png`,
//! `fig15_headway_spectrum.png`, `fig16_lane_change_distance.png`, `speed_distribution.png`.
//! When rows come from grid cells (a sweep with `--vc` and `--aggressive-share`), also the
//! matrix of [`matrix`]: `matrix.csv`, `matrix_diff.csv`, `matrix.md` and its heatmaps.
//! Files are written to a temporary name and renamed, so a failed report leaves no half file.
//! Rows of different configurations are reported as separate rows, never pooled; a last line
//! cut by a crash is reported (on stderr and in `table9.md`), not silently skipped. Every row is
//! checked first ([`crate::sweep::check`]): a row that is not valid (schema, required fields,
//! its case's v/c and style, its seed) is left out and named with its line and why, on stderr,
//! in `table9.md` and `matrix.md`, and in `left_out.csv`; two finished rows of one episode that
//! disagree make the report fail, naming both lines.
//!
//! `mpcformer report DIR --compare OTHER` writes `DIR/compare.md` and `DIR/compare.csv`
//! instead ([`compare`]): the two runs side by side with significance tests.

pub mod against_paper;
pub mod compare;
pub mod matrix;
pub mod paper;
pub mod plots;
pub mod tables;

use std::path::{Path, PathBuf};

use crate::sweep::results::{InvalidRow, ResultsError};
use crate::sweep::{check_results, DirectoryRecord};
pub use plots::PlotError;
pub use tables::{group, Group};

/// A report could not be made.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ReportError {
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error("{0} has no episodes")]
    Empty(PathBuf),
    #[error("writing {file}: {source}")]
    Write { file: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Plot(#[from] PlotError),
}

fn write_atomic(file: &Path, text: &str) -> Result<(), ReportError> {
    crate::tools::write_atomic(file, text.as_bytes()).map_err(|source| ReportError::Write { file: file.into(), source })
}

fn plot_atomic(file: &Path, draw: impl FnOnce(&Path) -> Result<(), PlotError>) -> Result<(), ReportError> {
    crate::tools::write_atomic_with(file, |tmp| draw(tmp).map_err(ReportError::from), |source| ReportError::Write { file: file.into(), source })
}

/// What [`load`] returns: the rows, their groups, the notes, the rows left out.
type Loaded = (Vec<crate::sweep::EpisodeRow>, Vec<Group>, String, Vec<InvalidRow>);

/// The rows of `dir/episodes.jsonl` that pass every check ([`crate::sweep::check`], against
/// `dir/sweep.json`), grouped; a note (Markdown, empty when nothing was left out) naming a cut
/// last line and every row left out with why, also printed on stderr; and the rows left out.
fn load(dir: &Path) -> Result<Loaded, ReportError> {
    let results = dir.join("episodes.jsonl");
    let record = DirectoryRecord::load(dir).map_err(|e| ReportError::Results(ResultsError::Record { message: e.to_string() }))?;
    let checked = check_results(&results, &record)?;
    let mut notes = String::new();
    if let Some(line) = checked.cut_last_line {
        let note = format!(
            "{}:{line}: the last line was cut short (a crash during a write?); 1 line left out, {} rows read",
            results.display(),
            checked.rows.len() + checked.left_out.len()
        );
        eprintln!("report: {note}");
        notes.push_str(&format!("\n**Note:** {note}.\n"));
    }
    if !checked.left_out.is_empty() {
        let head = format!(
            "{}: {} row(s) left out (not valid; see left_out.csv; a rerun of the sweep runs them again)",
            results.display(),
            checked.left_out.len()
        );
        eprintln!("report: {head}:");
        notes.push_str(&format!("\n**Note:** {head}:\n\n"));
        for l in checked.left_out_lines() {
            eprintln!("  {l}");
            notes.push_str(&format!("- {l}\n"));
        }
    }
    if !checked.record_checked {
        let note =
            format!("{}: no sweep.json beside it: the rows' v/c, style and seeds were not checked against their configuration", results.display());
        eprintln!("report: {note}");
        notes.push_str(&format!("\n**Note:** {note}.\n"));
    }
    let rows = checked.rows;
    if rows.is_empty() {
        return Err(ReportError::Empty(results));
    }
    let groups = group(&rows);
    Ok((rows, groups, notes, checked.left_out))
}

/// `left_out.csv`: `line,case,planner,episode,reason`, one line per row left out.
fn left_out_csv(left_out: &[InvalidRow]) -> String {
    let mut out = String::from("line,case,planner,episode,reason\n");
    for r in left_out {
        out.push_str(&format!("{},{},{},{},\"{}\"\n", r.line, r.key.case, r.key.planner, r.key.episode, r.reason.replace('"', "\"\"")));
    }
    out
}

/// Writes `dir/compare.md` and `dir/compare.csv`: run `dir` (A) against run `other` (B).
pub(crate) fn write_comparison(dir: &Path, other: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let (_, a, notes_a, _) = load(dir)?;
    let (_, b, notes_b, _) = load(other)?;
    let c = compare::compare(&a, &b);
    let md = compare::compare_md(&c, &dir.display().to_string(), &other.display().to_string()) + &notes_a + &notes_b;
    let mut written = Vec::new();
    for (name, text) in [("compare.md", md), ("compare.csv", compare::compare_csv(&c))] {
        let f = dir.join(name);
        write_atomic(&f, &text)?;
        written.push(f);
    }
    Ok(written)
}

/// Writes every table and plot into `dir` from `dir/episodes.jsonl`; returns the files written.
pub(crate) fn write_report(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let results = dir.join("episodes.jsonl");
    let (rows, groups, notes, left_out) = load(dir)?;
    let mixed = tables::mixed_configurations(&groups);
    if !mixed.is_empty() {
        eprintln!(
            "report: {} holds rows of several configurations for {} (case, planner) pair(s); they are reported as separate rows (see sweep.json)",
            results.display(),
            mixed.len()
        );
    }
    let mut written = Vec::new();
    for (name, text) in [
        ("table9.csv", tables::table9_csv(&groups)),
        ("table9.md", tables::table9_md(&groups) + &notes),
        ("metrics.csv", tables::metrics_csv(&groups)),
        ("metrics.md", tables::metrics_md(&groups) + &against_paper::against_paper_md(&groups)),
        ("collisions.md", tables::collisions_md(&rows, dir, "scenarios/offramp.toml")),
        ("left_out.csv", left_out_csv(&left_out)),
    ] {
        let f = dir.join(name);
        write_atomic(&f, &text)?;
        written.push(f);
    }
    let f = dir.join("fig12_offramp_duration.png");
    plot_atomic(&f, |p| plots::bars(p, "Off-ramp duration (successes)", "s", &groups, |g| g.stats.mean_offramp_duration_s, |_| None))?;
    written.push(f);
    let f = dir.join("fig13_average_speed.png");
    plot_atomic(&f, |p| plots::bars(p, "Average ego speed", "m/s", &groups, |g| g.stats.mean_avg_speed_mps, |_| None))?;
    written.push(f);
    let f = dir.join("fig14_time_headway.png");
    plot_atomic(&f, |p| {
        plots::bars(
            p,
            "Mean time headway below 1 s (actual safety); black: the paper's",
            "s",
            &groups,
            |g| g.stats.mean_actual_safety_headway_s,
            |g| paper::fig14_headway_s(&g.case, &g.planner),
        )
    })?;
    written.push(f);
    let f = dir.join("fig15_headway_spectrum.png");
    plot_atomic(&f, |p| plots::spectrum(p, &groups))?;
    written.push(f);
    let f = dir.join("fig16_lane_change_distance.png");
    plot_atomic(&f, |p| plots::boxes(p, "Lane-change distance", "m", &groups, |g| g.stats.lane_change_distances_m.clone()))?;
    written.push(f);
    let f = dir.join("speed_distribution.png");
    plot_atomic(&f, |p| plots::boxes(p, "Ego speed distribution", "m/s", &groups, |g| g.stats.speed_samples_mps.clone()))?;
    written.push(f);
    if let Some(m) = matrix::Matrix::of(&groups) {
        for (name, text) in
            [("matrix.csv", matrix::matrix_csv(&m)), ("matrix_diff.csv", matrix::matrix_diff_csv(&m)), ("matrix.md", matrix::matrix_md(&m) + &notes)]
        {
            let f = dir.join(name);
            write_atomic(&f, &text)?;
            written.push(f);
        }
        for (name, map) in matrix::heatmaps(&m) {
            let f = dir.join(name);
            plot_atomic(&f, |p| plots::heatmap(p, &map))?;
            written.push(f);
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::{EpisodeRow, PlannerStats, ResultsWriter, RowContext};

    /// Issue 29: a 9 x 5 grid of two planners reports its matrix beside the usual files (the
    /// per-case figures too, with 45 cases on their axis).
    #[test]
    fn a_grid_sweep_reports_its_matrix_and_heatmaps() {
        let d = tempfile::tempdir().unwrap();
        let mut w = ResultsWriter::open(&d.path().join("episodes.jsonl")).unwrap();
        let grid = crate::traffic::Grid::parse("0.2:1.0:0.1", "0,0.25,0.5,0.75,1").unwrap();
        for cell in grid.cells() {
            for seed in 0..3u64 {
                for planner in ["pas", "mpcformer"] {
                    let ctx = RowContext {
                        case: cell.name(),
                        vc: cell.vc,
                        style: "mixed".into(),
                        aggressive_share: Some(cell.aggressive_share),
                        episode: seed as u32,
                        seed,
                        ..RowContext::test("x", planner)
                    };
                    let outcome =
                        if seed == 0 || planner == "mpcformer" { crate::metrics::Outcome::Success } else { crate::metrics::Outcome::Collision };
                    let m = crate::metrics::recorder::steady_episode(10.0 + 5.0 * cell.vc + seed as f64, 30, outcome);
                    w.append(&EpisodeRow::ok(&ctx, &m, &PlannerStats { plans: 5, ..PlannerStats::default() })).unwrap();
                }
            }
        }
        let written = write_report(d.path()).unwrap();
        let names: Vec<String> = written.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
        for f in [
            "table9.csv",
            "fig15_headway_spectrum.png",
            "matrix.csv",
            "matrix_diff.csv",
            "matrix.md",
            "matrix_success_pas.png",
            "matrix_collision_mpcformer.png",
            "matrix_speed_pas.png",
            "matrix_diff_success_mpcformer_vs_pas.png",
        ] {
            assert!(names.iter().any(|n| n == f), "{f} not in {names:?}");
            assert!(d.path().join(f).metadata().unwrap().len() > 100, "{f}");
        }
        assert_eq!(std::fs::read_to_string(d.path().join("matrix.csv")).unwrap().lines().count(), 1 + 45 * 2);
        assert_eq!(std::fs::read_to_string(d.path().join("matrix_diff.csv")).unwrap().lines().count(), 1 + 45);
    }

    /// Issue 15, item 5: a report on a file whose last line was cut used to count fewer
    /// episodes silently.
    #[test]
    fn a_cut_last_line_is_reported_not_silently_dropped() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("episodes.jsonl");
        let ctx = RowContext {
            case: "case1".into(),
            vc: 0.4,
            style: "aggressive".into(),
            aggressive_share: None,
            planner: "pas".into(),
            episode: 0,
            seed: 1,
            config: "ab".into(),
            attempts: 1,
            wall_s: 1.0,
        };
        let mut r = crate::metrics::EpisodeRecorder::new(crate::metrics::MetricSettings::default());
        for i in 0..30 {
            r.push(i as f64, 10.0, Some(8.0), 1, 0.0);
        }
        ResultsWriter::open(&f)
            .unwrap()
            .append(&EpisodeRow::ok(&ctx, &r.finish(crate::metrics::Outcome::Success), &PlannerStats::default()))
            .unwrap();
        let mut file = std::fs::OpenOptions::new().append(true).open(&f).unwrap();
        std::io::Write::write_all(&mut file, b"{\"schema\":2,\"case\":\"case1\",\"vc\"").unwrap();
        write_report(d.path()).unwrap();
        let md = std::fs::read_to_string(d.path().join("table9.md")).unwrap();
        assert!(md.contains("episodes.jsonl:2: the last line was cut short") && md.contains("1 line left out, 1 rows read"), "{md}");
    }
}
