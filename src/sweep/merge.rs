//! `mpcformer merge`: joins the `episodes.jsonl` of several shards into one.
//!
//! Shards must come from one configuration: rows of one (case, planner, episode) with
//! different fingerprints, or shard records (`sweep.json` beside each input) that disagree on
//! the scenario, world or version, are refused. The records are joined into `sweep.json`
//! beside the output. A shard whose last line was cut is reported, not silently shortened.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::check::same_result;
use super::fingerprint::{DirectoryRecord, RecordError, SHARED_PARTS};
use super::job::JobKey;
use super::results::{read_results, EpisodeRow, ResultsError, ResultsWriter};

/// A problem merging shards.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error("{case} {planner} #{episode} has different results in {first} and {second}: the same seed must give the same numbers")]
    Conflict { case: String, planner: String, episode: u32, first: PathBuf, second: PathBuf },
    #[error("the output {0} already exists; choose a new file")]
    OutputExists(PathBuf),
    #[error("{case} {planner} #{episode} was computed under configuration {first_config} in {first} and {second_config} in {second}: shards of different configurations cannot be merged")]
    OtherConfiguration { case: String, planner: String, episode: u32, first: PathBuf, first_config: String, second: PathBuf, second_config: String },
    #[error("the shards' records disagree on the {part} ({first} vs {second}): shards of different configurations cannot be merged")]
    SharedPart { part: &'static str, first: String, second: String },
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// What a merge did.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MergeSummary {
    /// Rows written.
    pub rows: usize,
    /// Inputs whose last line was cut (file and line), left out.
    pub cut_lines: Vec<(PathBuf, usize)>,
}

/// Merges shard result files into `out` (which must not exist). An ok row wins over an error
/// row of the same episode; two ok rows must agree (apart from wall time and attempts).
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeSummary, MergeError> {
    if out.exists() {
        return Err(MergeError::OutputExists(out.into()));
    }
    let parent = |p: &Path| p.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut record = DirectoryRecord::load(&parent(out))?;
    for input in inputs {
        let shard = DirectoryRecord::load(&parent(input))?;
        for (case, rule) in shard.seeds {
            match record.seeds.get(&case) {
                Some(other) if *other != rule => {
                    return Err(MergeError::SharedPart {
                        part: "seed rule",
                        first: format!("{case}: {other:?}"),
                        second: format!("{case}: {rule:?}"),
                    })
                }
                _ => {
                    record.seeds.insert(case, rule);
                }
            }
        }
        record.configs.extend(shard.configs);
    }
    for part in SHARED_PARTS {
        let mut values = record.configs.values().filter_map(|c| c.parts.get(part));
        if let Some(first) = values.next() {
            if let Some(other) = values.find(|v| *v != first) {
                return Err(MergeError::SharedPart { part, first: first.clone(), second: other.clone() });
            }
        }
    }
    let mut summary = MergeSummary::default();
    let mut merged: BTreeMap<JobKey, (EpisodeRow, PathBuf)> = BTreeMap::new();
    for input in inputs {
        let file = read_results(input)?;
        if let Some(bad) = file.invalid.first() {
            return Err(MergeError::Results(ResultsError::BadRow { path: input.clone(), line: bad.line, message: bad.reason.clone() }));
        }
        if let Some(line) = file.cut_last_line {
            summary.cut_lines.push((input.clone(), line));
        }
        for row in file.rows {
            let key = row.key();
            match merged.get(&key) {
                None => {
                    merged.insert(key, (row, input.clone()));
                }
                Some((prev, from)) => {
                    if prev.config != row.config {
                        let name = |c: &Option<String>| c.clone().unwrap_or_else(|| "unknown (schema 1)".into());
                        return Err(MergeError::OtherConfiguration {
                            case: key.case,
                            planner: key.planner,
                            episode: key.episode,
                            first: from.clone(),
                            first_config: name(&prev.config),
                            second: input.clone(),
                            second_config: name(&row.config),
                        });
                    }
                    if prev.is_ok() && row.is_ok() {
                        if !same_result(prev, &row) {
                            return Err(MergeError::Conflict {
                                case: key.case,
                                planner: key.planner,
                                episode: key.episode,
                                first: from.clone(),
                                second: input.clone(),
                            });
                        }
                    } else if row.is_ok() || !prev.is_ok() {
                        merged.insert(key, (row, input.clone()));
                    }
                }
            }
        }
    }
    crate::tools::write_atomic_with(
        out,
        |tmp| {
            let mut w = ResultsWriter::open(tmp)?;
            merged.values().try_for_each(|(row, _)| w.append(row))
        },
        |source| ResultsError::Io { path: out.into(), source },
    )?;
    if !record.configs.is_empty() {
        record.save(&parent(out))?;
    }
    summary.rows = merged.len();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::recorder::steady_episode;
    use crate::metrics::{Outcome, PlannerStats};
    use crate::sweep::results::{read_rows, RowContext};

    fn ctx(ep: u32, wall: f64) -> RowContext {
        RowContext { vc: 0.6, style: "normal".into(), episode: ep, config: "f00d".into(), wall_s: wall, ..RowContext::test("c", "pas") }
    }

    fn write(path: &Path, rows: &[EpisodeRow]) {
        let mut w = ResultsWriter::open(path).unwrap();
        for r in rows {
            w.append(r).unwrap();
        }
    }

    #[test]
    fn shards_join_and_ok_beats_error() {
        let d = tempfile::tempdir().unwrap();
        let a = d.path().join("a.jsonl");
        let b = d.path().join("b.jsonl");
        write(&a, &[EpisodeRow::error(&ctx(0, 1.0), "died"), EpisodeRow::error(&ctx(1, 1.0), "died")]);
        let ok0 = EpisodeRow::ok(&ctx(0, 2.0), &steady_episode(10.0, 20, Outcome::Success), &PlannerStats::default());
        write(&b, std::slice::from_ref(&ok0));
        let out = d.path().join("merged.jsonl");
        assert_eq!(merge(&[a.clone(), b.clone()], &out).unwrap().rows, 2);
        let rows = read_rows(&out).unwrap();
        assert!(rows[0].is_ok());
        assert!(!rows[1].is_ok());
        assert!(matches!(merge(&[a, b], &out), Err(MergeError::OutputExists(_))));
    }

    #[test]
    fn disagreeing_results_for_one_seed_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let mk = |outcome: Outcome, wall: f64| {
            // A different planning time per run: timings are not results.
            EpisodeRow::ok(
                &ctx(0, wall),
                &steady_episode(10.0, 20, outcome),
                &PlannerStats { plans: 3, ms_mean: wall, ms_p50: wall, ..PlannerStats::default() },
            )
        };
        let a = d.path().join("a.jsonl");
        let b = d.path().join("b.jsonl");
        let c = d.path().join("c.jsonl");
        write(&a, &[mk(Outcome::Success, 1.0)]);
        write(&b, &[mk(Outcome::Success, 9.0)]);
        write(&c, &[mk(Outcome::Collision, 1.0)]);
        assert_eq!(merge(&[a.clone(), b], &d.path().join("m1.jsonl")).unwrap().rows, 1);
        assert!(matches!(merge(&[a.clone(), c], &d.path().join("m2.jsonl")), Err(MergeError::Conflict { .. })));
        let mut other = mk(Outcome::Success, 1.0);
        other.config = Some("beef".into());
        let e = d.path().join("e.jsonl");
        write(&e, &[other]);
        let err = merge(&[a, e], &d.path().join("m3.jsonl")).unwrap_err().to_string();
        assert!(err.contains("f00d") && err.contains("beef") && err.contains("different configurations"), "{err}");
    }

    #[test]
    fn a_cut_last_line_is_reported() {
        let d = tempfile::tempdir().unwrap();
        let a = d.path().join("a.jsonl");
        write(&a, &[EpisodeRow::error(&ctx(0, 1.0), "x")]);
        let mut f = std::fs::OpenOptions::new().append(true).open(&a).unwrap();
        std::io::Write::write_all(&mut f, b"{\"schema\":2,\"ca").unwrap();
        let s = merge(std::slice::from_ref(&a), &d.path().join("m.jsonl")).unwrap();
        assert_eq!(s, MergeSummary { rows: 1, cut_lines: vec![(a, 2)] });
    }
}
