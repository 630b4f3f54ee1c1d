//! Every row of a results file checked before a report or a resumed sweep uses it: against the
//! schema ([`super::results::row_problem`]), against the configuration its fingerprint stands
//! for in `sweep.json` (the row's v/c, style and aggressive share are its case's; its seed is
//! the one the sweep derives for its case and episode), and against the other rows of the same
//! episode (two finished rows that disagree are refused, as `merge` refuses them). What is left
//! out is named, with its line and why; a resumed sweep reruns it.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::fingerprint::{DirectoryRecord, RunConfig};
use super::job::{episode_seed_of_key, JobKey};
use super::results::{read_results, EpisodeRow, InvalidRow, ResultsError};

/// The rows of a results file that may be used, and what was left out.
#[derive(Debug, Clone, Default)]
pub struct CheckedRows {
    /// One row per episode (the latest valid finished row, else the latest valid row), in key
    /// order.
    pub rows: Vec<EpisodeRow>,
    /// Rows left out, in line order, with why.
    pub left_out: Vec<InvalidRow>,
    /// The 1-based number of a last line cut by a crash, which is not a row.
    pub cut_last_line: Option<usize>,
    /// Whether `sweep.json` was there to check the rows against.
    pub record_checked: bool,
}

impl CheckedRows {
    /// One line per row left out: "line L (case planner #e): why".
    pub fn left_out_lines(&self) -> Vec<String> {
        self.left_out.iter().map(|r| format!("line {} ({} {} #{}): {}", r.line, r.key.case, r.key.planner, r.key.episode, r.reason)).collect()
    }
}

/// Whether two finished rows of one episode give the same result (wall time, attempts and
/// planning times aside, which differ between runs of the same episode).
pub(crate) fn same_result(a: &EpisodeRow, b: &EpisodeRow) -> bool {
    let mut a = a.clone();
    let mut b = b.clone();
    for r in [&mut a, &mut b] {
        r.wall_s = 0.0;
        r.attempts = 0;
        // Timings (and the deadline cuts they cause) differ between runs of the same episode.
        if let Some(p) = r.planner_stats.as_mut() {
            (p.ms_mean, p.ms_p50, p.ms_p90, p.ms_p99, p.ms_max) = (0.0, 0.0, 0.0, 0.0, 0.0);
            p.deadline_cuts = 0;
        }
    }
    a == b
}

/// The style name a case's mix gives its rows: its only style of a positive share, or "mixed".
fn style_of(mix: &serde_json::Map<String, serde_json::Value>) -> String {
    let present: Vec<&String> = mix.iter().filter(|(_, s)| s.as_f64().is_some_and(|s| s > 0.0)).map(|(n, _)| n).collect();
    if present.len() == 1 {
        present[0].clone()
    } else {
        "mixed".into()
    }
}

/// What is wrong with `row` against its configuration `config` (its case part: v/c and mix).
fn config_problem(row: &EpisodeRow, fp: &str, config: &RunConfig) -> Option<String> {
    if config.case != row.case || config.planner != row.planner {
        return Some(format!("configuration {fp} is of {} {} in sweep.json, not of this row's case and planner", config.case, config.planner));
    }
    let case: serde_json::Value = serde_json::from_str(config.parts.get("case")?).ok()?;
    if let Some(vc) = case.get("vc").and_then(|v| v.as_f64()) {
        if (vc - row.vc).abs() > 1e-9 {
            return Some(format!("v/c {} contradicts its case's v/c {vc} (sweep.json, configuration {fp})", row.vc));
        }
    }
    if let Some(mix) = case.get("mix").and_then(|m| m.as_object()) {
        let style = style_of(mix);
        if style != row.style {
            return Some(format!("style `{}` contradicts its case's mix (style `{style}`; sweep.json, configuration {fp})", row.style));
        }
        let total: f64 = mix.values().filter_map(|s| s.as_f64()).sum();
        let aggressive = mix.get("aggressive").and_then(|s| s.as_f64()).unwrap_or(0.0) / total;
        if let Some(a) = row.aggressive_share {
            if (a - aggressive).abs() > 1e-9 {
                return Some(format!("aggressive share {a} contradicts its case's mix ({aggressive}; sweep.json, configuration {fp})"));
            }
        }
    }
    None
}

/// Reads `path` and checks every row (module docs) against `record` (the directory's
/// `sweep.json`; an empty record checks the rows' schema and their agreement only). Two
/// finished rows of one episode that disagree are [`ResultsError::Conflict`].
pub fn check_results(path: &Path, record: &DirectoryRecord) -> Result<CheckedRows, ResultsError> {
    let file = read_results(path)?;
    let mut left_out = file.invalid;
    let record_checked = !record.configs.is_empty();
    let mut candidates: Vec<(usize, EpisodeRow)> = Vec::new();
    for (row, line) in file.rows.into_iter().zip(file.lines) {
        let why = match (&row.config, record_checked) {
            (Some(fp), true) => match record.configs.get(fp) {
                None => Some(format!("its configuration {fp} is not in sweep.json")),
                Some(config) => config_problem(&row, fp, config),
            },
            _ => None,
        };
        let why = why.or_else(|| {
            let rule = record.seeds.get(&row.case)?;
            let want = episode_seed_of_key(rule.base_seed, rule.key, row.episode);
            (row.seed != want)
                .then(|| format!("seed {} is not the seed of its case and episode ({want}: base seed {}, sweep.json)", row.seed, rule.base_seed))
        });
        match why {
            Some(reason) => left_out.push(InvalidRow { line, key: row.key(), reason }),
            None => candidates.push((line, row)),
        }
    }
    // Without a seed rule: the planners of an episode share its seed; a row with another seed
    // than the others of its episode is left out (all of them when no seed is the most common).
    let mut seeds: HashMap<(String, u32), BTreeMap<u64, usize>> = HashMap::new();
    for (_, r) in candidates.iter().filter(|(_, r)| !record.seeds.contains_key(&r.case)) {
        *seeds.entry((r.case.clone(), r.episode)).or_default().entry(r.seed).or_default() += 1;
    }
    let mut kept: Vec<(usize, EpisodeRow)> = Vec::new();
    for (line, row) in candidates {
        if let Some(counts) = seeds.get(&(row.case.clone(), row.episode)).filter(|c| c.len() > 1) {
            let best = counts.values().max().copied().unwrap_or(0);
            let winners: Vec<u64> = counts.iter().filter(|(_, n)| **n == best).map(|(s, _)| *s).collect();
            if winners.len() > 1 || winners[0] != row.seed {
                let others: Vec<String> = counts.keys().filter(|s| **s != row.seed).map(|s| s.to_string()).collect();
                left_out.push(InvalidRow {
                    line,
                    key: row.key(),
                    reason: format!(
                        "seed {} differs from the seed {} of other planners' rows of this episode (planners share an episode's seed)",
                        row.seed,
                        others.join(", ")
                    ),
                });
                continue;
            }
        }
        kept.push((line, row));
    }
    // One row per episode: finished rows must agree; the latest finished one is used, else the
    // latest error row.
    let mut by_key: BTreeMap<JobKey, Vec<(usize, EpisodeRow)>> = BTreeMap::new();
    for (line, row) in kept {
        by_key.entry(row.key()).or_default().push((line, row));
    }
    let mut rows = Vec::with_capacity(by_key.len());
    for (key, versions) in by_key {
        let finished: Vec<&(usize, EpisodeRow)> = versions.iter().filter(|(_, r)| r.is_ok()).collect();
        if let Some((first_line, first)) = finished.first() {
            for (line, other) in &finished[1..] {
                let what = if first.config != other.config {
                    format!("configuration {} vs {}", first.config.as_deref().unwrap_or("(none)"), other.config.as_deref().unwrap_or("(none)"))
                } else if first.seed != other.seed {
                    format!("seed {} vs {}", first.seed, other.seed)
                } else if !same_result(first, other) {
                    let outcome = |r: &EpisodeRow| r.metrics.as_ref().map_or("?".to_string(), |m| m.outcome.name().to_string());
                    format!("{} vs {}", outcome(first), outcome(other))
                } else {
                    continue;
                };
                return Err(ResultsError::Conflict {
                    path: path.into(),
                    case: key.case,
                    planner: key.planner,
                    episode: key.episode,
                    first_line: *first_line,
                    second_line: *line,
                    what,
                });
            }
        }
        let chosen_line = finished.last().map(|(l, _)| *l);
        for (line, row) in &versions {
            if let Some(ok_line) = chosen_line {
                if !row.is_ok() && *line > ok_line {
                    left_out.push(InvalidRow {
                        line: *line,
                        key: key.clone(),
                        reason: format!("an error row after the finished row at line {ok_line} of the same episode (that one is used)"),
                    });
                }
            }
        }
        let chosen = match chosen_line {
            Some(l) => versions.into_iter().find(|(line, _)| *line == l),
            None => versions.into_iter().last(),
        };
        rows.extend(chosen.map(|(_, r)| r));
    }
    left_out.sort_by_key(|r| r.line);
    Ok(CheckedRows { rows, left_out, cut_last_line: file.cut_last_line, record_checked })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::recorder::steady_episode;
    use crate::metrics::{Outcome, PlannerStats};
    use crate::sweep::fingerprint::CaseSeeds;
    use crate::sweep::results::{ResultsWriter, RowContext};

    fn record() -> DirectoryRecord {
        let mut parts = BTreeMap::new();
        parts.insert("case".to_string(), r#"{"vc":0.4,"mix":{"aggressive":1.0}}"#.to_string());
        let mut r = DirectoryRecord::default();
        r.configs.insert("c0ffee".into(), RunConfig { case: "case1".into(), planner: "pas".into(), parts });
        r.seeds.insert("case1".into(), CaseSeeds { base_seed: 7, key: 0 });
        r
    }

    fn row(episode: u32, outcome: Outcome) -> EpisodeRow {
        let ctx = RowContext { episode, seed: episode_seed_of_key(7, 0, episode), ..RowContext::test("case1", "pas") };
        EpisodeRow::ok(&ctx, &steady_episode(12.0, 30, outcome), &PlannerStats { plans: 5, ..PlannerStats::default() })
    }

    fn file_of(dir: &Path, rows: &[serde_json::Value]) -> std::path::PathBuf {
        let p = dir.join("episodes.jsonl");
        std::fs::write(&p, rows.iter().map(|r| format!("{r}\n")).collect::<String>()).unwrap();
        p
    }

    fn v(r: &EpisodeRow) -> serde_json::Value {
        serde_json::to_value(r).unwrap()
    }

    /// Issue 27, probes 2 and 4: rows with an unknown or missing outcome, without their
    /// measures, or contradicting their case or seed were counted (or silently dropped); now
    /// each is left out and named with its line.
    #[test]
    fn invalid_rows_are_left_out_with_their_line_and_reason() {
        let d = tempfile::tempdir().unwrap();
        let mut bad_outcome = v(&row(1, Outcome::Success));
        bad_outcome["outcome"] = "succes".into();
        let mut no_outcome = v(&row(2, Outcome::Success));
        no_outcome.as_object_mut().unwrap().remove("outcome");
        let mut no_duration = v(&row(3, Outcome::Success));
        for k in ["duration_s", "avg_speed_mps", "planner_plans"] {
            no_duration.as_object_mut().unwrap().remove(k);
        }
        let mut wrong_seed = v(&row(4, Outcome::Success));
        wrong_seed["seed"] = 12345.into();
        let mut wrong_vc = v(&row(5, Outcome::Success));
        wrong_vc["vc"] = 0.8.into();
        let mut wrong_style = v(&row(6, Outcome::Success));
        wrong_style["style"] = "normal".into();
        let mut bad_status = v(&row(7, Outcome::Success));
        bad_status["status"] = "fine".into();
        let p =
            file_of(d.path(), &[v(&row(0, Outcome::Success)), bad_outcome, no_outcome, no_duration, wrong_seed, wrong_vc, wrong_style, bad_status]);
        let c = check_results(&p, &record()).unwrap();
        assert_eq!(c.rows.len(), 1, "only the valid row: {:?}", c.left_out_lines());
        let lines = c.left_out_lines();
        let expect = [
            "line 2 (case1 pas #1): the metrics do not parse: unknown outcome `succes`",
            "line 3 (case1 pas #2): a finished (\"ok\") row without its `outcome`",
            "line 4 (case1 pas #3): a finished (\"ok\") row without `duration_s`, `avg_speed_mps`, `planner_plans`",
            "line 5 (case1 pas #4): seed 12345 is not the seed of its case and episode",
            "line 6 (case1 pas #5): v/c 0.8 contradicts its case's v/c 0.4",
            "line 7 (case1 pas #6): style `normal` contradicts its case's mix (style `aggressive`",
            "line 8 (case1 pas #7): status `fine` is neither \"ok\" nor \"error\"",
        ];
        assert_eq!(lines.len(), expect.len(), "{lines:#?}");
        for (got, want) in lines.iter().zip(expect) {
            assert!(got.starts_with(want), "{got}\n  expected to start with: {want}");
        }
        // A configuration sweep.json does not know.
        let mut unknown = v(&row(0, Outcome::Success));
        unknown["config"] = "feedface".into();
        let p = file_of(d.path(), &[unknown]);
        assert!(check_results(&p, &record()).unwrap().left_out_lines()[0].contains("configuration feedface is not in sweep.json"));
    }

    /// Issue 27, probe 4: a later conflicting row of the same episode silently won; now the
    /// two finished rows that disagree are refused, naming both lines (as merge does).
    #[test]
    fn conflicting_finished_rows_of_one_episode_are_refused_and_agreeing_ones_kept_once() {
        let d = tempfile::tempdir().unwrap();
        let mut again = row(0, Outcome::Success);
        again.wall_s = 9.0;
        let p = file_of(d.path(), &[v(&row(0, Outcome::Success)), v(&again), v(&row(1, Outcome::Success))]);
        assert_eq!(check_results(&p, &record()).unwrap().rows.len(), 2, "the same result twice is one row");
        let p = file_of(d.path(), &[v(&row(0, Outcome::Success)), v(&row(1, Outcome::Success)), v(&row(0, Outcome::Collision))]);
        let e = check_results(&p, &record()).unwrap_err().to_string();
        assert!(e.contains("lines 1 and 3 are both finished rows of case1 pas #0 and they disagree (success vs collision)"), "{e}");
        // An error row then a finished one: the finished one, nothing left out; the other way
        // round the finished one is used too and the error row named.
        let ctx = RowContext { episode: 0, seed: episode_seed_of_key(7, 0, 0), ..RowContext::test("case1", "pas") };
        let error = EpisodeRow::error(&ctx, "SUMO exited");
        let p = file_of(d.path(), &[v(&error), v(&row(0, Outcome::Success))]);
        let c = check_results(&p, &record()).unwrap();
        assert!(c.rows[0].is_ok() && c.left_out.is_empty());
        let p = file_of(d.path(), &[v(&row(0, Outcome::Success)), v(&error)]);
        let c = check_results(&p, &record()).unwrap();
        assert!(c.rows[0].is_ok());
        assert!(
            c.left_out_lines()[0].starts_with("line 2 (case1 pas #0): an error row after the finished row at line 1"),
            "{:?}",
            c.left_out_lines()
        );
    }

    /// Without a seed rule in sweep.json (directories written before it), a row whose seed
    /// differs from the other planners' rows of its episode is left out.
    #[test]
    fn without_a_seed_rule_planners_of_an_episode_must_share_its_seed() {
        let d = tempfile::tempdir().unwrap();
        let mut rec = record();
        rec.seeds.clear();
        for p in ["mpcformer", "ns"] {
            let mut c = rec.configs["c0ffee"].clone();
            c.planner = p.into();
            rec.configs.insert(format!("c0ffee-{p}"), c);
        }
        let of = |planner: &str, seed: u64| {
            let ctx = RowContext { seed, config: format!("c0ffee-{planner}"), ..RowContext::test("case1", planner) };
            let mut r = EpisodeRow::ok(&ctx, &steady_episode(12.0, 30, Outcome::Success), &PlannerStats { plans: 5, ..PlannerStats::default() });
            if planner == "pas" {
                r.config = Some("c0ffee".into());
            }
            r
        };
        let p = file_of(d.path(), &[v(&of("pas", 5)), v(&of("mpcformer", 5)), v(&of("ns", 6))]);
        let c = check_results(&p, &rec).unwrap();
        assert_eq!(c.rows.len(), 2);
        assert!(c.left_out_lines()[0].starts_with("line 3 (case1 ns #0): seed 6 differs from the seed 5"), "{:?}", c.left_out_lines());
    }

    /// The shipped Table 9 results (schema 2, a record without seed rules) are all valid.
    #[test]
    fn the_shipped_results_pass_every_check() {
        let dir = crate::tools::project_root().unwrap().join("scenarios/results/table9");
        let c = check_results(&dir.join("episodes.jsonl"), &DirectoryRecord::load(&dir).unwrap()).unwrap();
        assert!(c.record_checked);
        assert_eq!((c.rows.len(), c.left_out_lines()), (2400, Vec::<String>::new()));
    }

    #[test]
    fn an_empty_record_checks_only_the_schema_and_the_rows_agreement() {
        let d = tempfile::tempdir().unwrap();
        let mut w = ResultsWriter::open(&d.path().join("episodes.jsonl")).unwrap();
        w.append(&row(0, Outcome::Success)).unwrap();
        let c = check_results(&d.path().join("episodes.jsonl"), &DirectoryRecord::default()).unwrap();
        assert!(!c.record_checked && c.rows.len() == 1);
    }
}
