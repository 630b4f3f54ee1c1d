//! `mpcformer merge`: joins the `episodes.jsonl` of several shards into one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::job::JobKey;
use super::results::{read_rows, EpisodeRow, ResultsError, ResultsWriter};

/// A problem merging shards.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error("{case} {planner} #{episode} has different results in {first} and {second}: the same seed must give the same numbers")]
    Conflict { case: String, planner: String, episode: u32, first: PathBuf, second: PathBuf },
    #[error("the output {0} already exists; choose a new file")]
    OutputExists(PathBuf),
}

/// Merges shard result files into `out` (which must not exist). An ok row wins over an error
/// row of the same episode; two ok rows must agree (apart from wall time and attempts).
/// Returns the number of rows written.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<usize, MergeError> {
    if out.exists() {
        return Err(MergeError::OutputExists(out.into()));
    }
    let mut merged: BTreeMap<JobKey, (EpisodeRow, PathBuf)> = BTreeMap::new();
    for input in inputs {
        for row in read_rows(input)? {
            let key = row.key();
            match merged.get(&key) {
                None => {
                    merged.insert(key, (row, input.clone()));
                }
                Some((prev, from)) => {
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
    let tmp = out.with_extension("jsonl.partial");
    let _ = std::fs::remove_file(&tmp);
    {
        let mut w = ResultsWriter::open(&tmp)?;
        for (row, _) in merged.values() {
            w.append(row)?;
        }
    }
    std::fs::rename(&tmp, out).map_err(|source| ResultsError::Io { path: out.into(), source })?;
    Ok(merged.len())
}

fn same_result(a: &EpisodeRow, b: &EpisodeRow) -> bool {
    let mut a = a.clone();
    let mut b = b.clone();
    a.wall_s = 0.0;
    b.wall_s = 0.0;
    a.attempts = 0;
    b.attempts = 0;
    a.planner_ms_mean = None;
    b.planner_ms_mean = None;
    a == b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::results::RowContext;

    fn ctx(ep: u32, wall: f64) -> RowContext {
        RowContext { case: "c".into(), vc: 0.6, style: "normal".into(), planner: "pas".into(), episode: ep, seed: 1, attempts: 1, wall_s: wall }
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
        let mut ok0 = EpisodeRow::error(&ctx(0, 2.0), "");
        ok0.status = "ok".into();
        ok0.error = None;
        ok0.outcome = Some("success".into());
        write(&b, &[ok0.clone()]);
        let out = d.path().join("merged.jsonl");
        assert_eq!(merge(&[a.clone(), b.clone()], &out).unwrap(), 2);
        let rows = read_rows(&out).unwrap();
        assert!(rows[0].is_ok());
        assert!(!rows[1].is_ok());
        assert!(matches!(merge(&[a, b], &out), Err(MergeError::OutputExists(_))));
    }

    #[test]
    fn disagreeing_results_for_one_seed_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let mk = |outcome: &str, wall: f64| {
            let mut r = EpisodeRow::error(&ctx(0, wall), "");
            r.status = "ok".into();
            r.error = None;
            r.outcome = Some(outcome.into());
            r
        };
        let a = d.path().join("a.jsonl");
        let b = d.path().join("b.jsonl");
        let c = d.path().join("c.jsonl");
        write(&a, &[mk("success", 1.0)]);
        write(&b, &[mk("success", 9.0)]);
        write(&c, &[mk("collision", 1.0)]);
        assert_eq!(merge(&[a.clone(), b], &d.path().join("m1.jsonl")).unwrap(), 1);
        assert!(matches!(merge(&[a, c], &d.path().join("m2.jsonl")), Err(MergeError::Conflict { .. })));
    }
}
