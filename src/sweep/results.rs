//! The append-only results file `episodes.jsonl`: one JSON object per finished episode.
//!
//! Schema (version [`SCHEMA_VERSION`]); every row has `schema`, `case`, `vc`, `style`,
//! `planner`, `episode`, `seed`, `config`, `status` ("ok" or "error"), `attempts`, `wall_s`;
//! "ok" rows add the metrics, the fields of [`EpisodeMetrics`] (its serialisation is the one
//! shape of an episode's result: `outcome` one of success / failure_missed_exit /
//! failure_timeout / collision, `duration_s`, `offramp_duration_s`, `avg_speed_mps`,
//! `headway_*`, `lane_change_distances_m`, `speed_samples_mps`), and the planner's health, the
//! fields of [`PlannerStats`] (`planner_plans`, `planner_fallbacks`, `planner_first_fallback`,
//! `planner_ms_*`, `planner_deadline_cuts`); "error" rows add `error` and `error_kind`: "run"
//! (the episode could not be run: SUMO, inputs; no metrics) or "planner" (it ran, but the
//! planner fell back on at least the sweep's `planner_failure_share` of its planning steps; such
//! a row keeps its metrics and planner fields, and reports leave its outcome out of the rates).
//! Values that do not exist (no headway sample, no success) are `null`. Units: s, m, m/s.
//! `config` is the fingerprint of everything but the seed that determined the row
//! ([`super::fingerprint`]); the directory's `sweep.json` maps it to its parts.
//!
//! Rows of a case generated from a grid (`mpcformer sweep --vc ... --aggressive-share ...`,
//! [`crate::traffic::grid`]) add `aggressive_share` (the share of `aggressive` drivers, 0-1;
//! the rest `normal`); rows of the world's named cases leave it out, so their lines are as
//! before, and rows without it read as named cases.
//!
//! Versions: 2 added `config`, `error_kind`, `planner_plans` and `planner_first_fallback`.
//! 3: the metrics and planner parts are [`EpisodeMetrics`] and [`PlannerStats`] flattened, so a
//! "run" error row has none of their keys (version 2 wrote them as `null` and empty lists);
//! "ok" and planner-failure rows are written byte for byte as in version 2
//! (`version_2_rows_read_back_and_are_written_byte_for_byte_as_before`). Versions 1 and 2 are
//! still read (version 1's missing fields empty, the configuration unknown), so old results
//! can be reported; a sweep refuses to append to version 1 (no configuration).
//! 4 (issue 28) added what the ego met ([`crate::metrics::TrafficMet`], defined in
//! [`crate::metrics::traffic`]): `traffic_speed_mps` (m/s) and `traffic_density_veh_per_km`
//! (vehicles per km of lane; both `null` where nothing was measured), and per completed lane
//! change, in the order of `lane_change_distances_m`, `lane_change_gaps_m`,
//! `lane_change_front_gaps_m` and `lane_change_rear_gaps_m` (m; `null` entries where the target
//! lane had no leader or follower within 100 m). Rows of versions 1-3 have none of them and
//! are read and written back as they were; from version 4 on a row with metrics must have them.
//!
//! A row is written with one `write` and flushed; a line cut short by a kill is cut off on the
//! next open for appending, and reported (not silently skipped) by readers. A row that does not
//! follow the schema is read as an [`InvalidRow`] with its line and why ([`row_problem`]);
//! [`super::check`] checks the rest (the row against its configuration and seed, the rows of
//! one episode against each other: a later error row does not undo a finished one, two
//! finished ones must agree) before a report or a resumed sweep uses them.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::job::JobKey;
use crate::metrics::{CollisionForensics, EpisodeMetrics, PlannerStats};

pub const SCHEMA_VERSION: u32 = 4;
/// Older schema versions this program still reads.
pub(crate) const READABLE_SCHEMAS: [u32; 4] = [1, 2, 3, 4];

/// One line of `episodes.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeRow {
    pub schema: u32,
    pub case: String,
    /// The case's v/c ratio.
    pub vc: f64,
    /// The case's driver style mix.
    pub style: String,
    /// For a case generated from a grid: its aggressive share (absent in other rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aggressive_share: Option<f64>,
    pub planner: String,
    pub episode: u32,
    pub seed: u64,
    /// Fingerprint of the configuration (schema 2; `None` in schema-1 rows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
    /// "ok" or "error".
    pub status: String,
    pub attempts: u32,
    /// Wall time of the episode (s).
    pub wall_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// For "error" rows: "run" or "planner" (schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_kind: Option<String>,
    /// The episode's measures ("ok" rows and planner failures; `None` in rows of episodes that
    /// could not be run): [`EpisodeMetrics`]'s fields, flattened into the row.
    #[serde(flatten)]
    pub metrics: Option<EpisodeMetrics>,
    /// The planner's health, where [`Self::metrics`] is: [`PlannerStats`]'s `planner_*` fields,
    /// flattened into the row.
    #[serde(flatten)]
    pub planner_stats: Option<PlannerStats>,
    /// For a collision: with whom, how, and what happened just before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision: Option<CollisionRow>,
}

/// The `collision` object of a collision row ([`CollisionForensics`]; NaN values as `null`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollisionRow {
    /// SUMO id of the other vehicle.
    pub partner: String,
    /// "footprint" or SUMO's report.
    pub detected_by: String,
    /// ego_rear_ends, ego_rear_ended, side_ego_lane_change, side_partner_lane_change,
    /// side_both_lane_change or side.
    pub kind: String,
    /// Simulation time of the contact (s).
    pub time_s: f64,
    /// v_ego - v_partner (m/s).
    pub relative_speed_mps: Option<f64>,
    /// s_partner - s_ego, y_partner - y_ego at the contact (m).
    pub ds_m: Option<f64>,
    pub dy_m: Option<f64>,
    pub ego_speed_mps: f64,
    pub partner_speed_mps: Option<f64>,
    /// The partner's lane changes in the last 3 s.
    pub partner_lane_changes_3s: u32,
    pub ego_changing_lane: bool,
    /// The planner's status at each decision of the last 2 s, oldest first: solved, deadline, fallback.
    pub planner_status_2s: Vec<String>,
}

impl From<&CollisionForensics> for CollisionRow {
    fn from(f: &CollisionForensics) -> Self {
        Self {
            partner: f.partner_id.clone(),
            detected_by: f.detected_by.clone(),
            kind: f.kind.name().into(),
            time_s: f.time_s,
            relative_speed_mps: finite(f.relative_speed_mps),
            ds_m: finite(f.ds_m),
            dy_m: finite(f.dy_m),
            ego_speed_mps: f.ego_speed_mps,
            partner_speed_mps: finite(f.partner_speed_mps),
            partner_lane_changes_3s: f.partner_lane_changes_3s,
            ego_changing_lane: f.ego_changing,
            planner_status_2s: f.planner_status_2s.clone(),
        }
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Where and what a row is about.
#[derive(Debug, Clone, PartialEq)]
pub struct RowContext {
    pub case: String,
    pub vc: f64,
    pub style: String,
    /// A grid cell's aggressive share (`None` for a named case).
    pub aggressive_share: Option<f64>,
    pub planner: String,
    pub episode: u32,
    pub seed: u64,
    /// Configuration fingerprint.
    pub config: String,
    pub attempts: u32,
    pub wall_s: f64,
}

impl EpisodeRow {
    fn base(c: &RowContext, status: &str) -> Self {
        Self {
            schema: SCHEMA_VERSION,
            case: c.case.clone(),
            vc: c.vc,
            style: c.style.clone(),
            aggressive_share: c.aggressive_share,
            planner: c.planner.clone(),
            episode: c.episode,
            seed: c.seed,
            config: Some(c.config.clone()),
            status: status.into(),
            attempts: c.attempts,
            wall_s: c.wall_s,
            error: None,
            error_kind: None,
            metrics: None,
            planner_stats: None,
            collision: None,
        }
    }

    /// A finished episode.
    pub fn ok(c: &RowContext, m: &EpisodeMetrics, p: &PlannerStats) -> Self {
        Self { metrics: Some(m.clone()), planner_stats: Some(p.clone()), ..Self::base(c, "ok") }
    }

    /// This row with the forensics of its collision.
    pub(crate) fn with_collision(mut self, f: Option<&CollisionForensics>) -> Self {
        self.collision = f.map(CollisionRow::from);
        self
    }

    /// An episode that could not be run (after its retries).
    pub fn error(c: &RowContext, message: &str) -> Self {
        let mut r = Self::base(c, "error");
        r.error = Some(message.into());
        r.error_kind = Some("run".into());
        r
    }

    /// An episode that ran but whose planner failed (see the module doc): an error row that
    /// keeps the metrics and the planner's health for the record.
    pub(crate) fn planner_failed(c: &RowContext, m: &EpisodeMetrics, p: &PlannerStats, message: &str) -> Self {
        let mut r = Self::ok(c, m, p);
        r.status = "error".into();
        r.error = Some(message.into());
        r.error_kind = Some("planner".into());
        r
    }

    /// Whether this is an error row of a planner failure (not a failure to run).
    pub fn is_planner_failure(&self) -> bool {
        self.error_kind.as_deref() == Some("planner")
    }

    /// The share of planning steps that fell back (`None` without planner fields or plans).
    pub fn fallback_share(&self) -> Option<f64> {
        self.planner_stats.as_ref().filter(|p| p.plans > 0).map(PlannerStats::fallback_share)
    }

    pub fn key(&self) -> JobKey {
        JobKey { case: self.case.clone(), planner: self.planner.clone(), episode: self.episode }
    }

    pub fn is_ok(&self) -> bool {
        self.status == "ok"
    }

    /// The metrics of an "ok" row (a planner failure's are in [`Self::metrics`], left out of
    /// the rates).
    pub fn ok_metrics(&self) -> Option<&EpisodeMetrics> {
        self.metrics.as_ref().filter(|_| self.is_ok())
    }
}

/// Rows are equal when they are written the same (NaN measures are `null` on both sides).
impl PartialEq for EpisodeRow {
    fn eq(&self, other: &Self) -> bool {
        serde_json::to_value(self).ok() == serde_json::to_value(other).ok()
    }
}

/// A problem with a results file.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}:{line}: not a results row: {message}")]
    BadRow { path: PathBuf, line: usize, message: String },
    #[error("{path}:{line}: schema version {found}; this program reads versions {READABLE_SCHEMAS:?} (see src/sweep/results.rs)")]
    Schema { path: PathBuf, line: usize, found: u32 },
    /// The directory's `sweep.json` could not be read.
    #[error("{message}")]
    Record { message: String },
    /// Two finished rows of one episode that disagree (as `merge` refuses them).
    #[error(
        "{path}: lines {first_line} and {second_line} are both finished rows of {case} {planner} #{episode} and they disagree ({what}): the same configuration and seed must give the same result; remove the wrong line (or move the file aside) and rerun"
    )]
    Conflict { path: PathBuf, case: String, planner: String, episode: u32, first_line: usize, second_line: usize, what: String },
}

/// A line that is a row (its case, planner and episode read) but not a valid one: left out of
/// reports, rerun by a resumed sweep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidRow {
    /// 1-based line number.
    pub line: usize,
    pub key: JobKey,
    /// What is wrong with it.
    pub reason: String,
}

/// The rows of a results file and what was left out of them.
#[derive(Debug, Clone, Default)]
pub struct ResultsFile {
    pub rows: Vec<EpisodeRow>,
    /// The 1-based line number of each of `rows`.
    pub lines: Vec<usize>,
    /// Rows that do not follow the schema (see [`row_problem`]), with their line and why.
    pub invalid: Vec<InvalidRow>,
    /// The 1-based number of a last line without its newline (cut by a crash during a
    /// write), which is not a row.
    pub cut_last_line: Option<usize>,
}

/// Reads every row and reports a cut last line. Rows that do not follow the schema (a finished
/// row without its outcome or measures, an unknown outcome, an error row without its message,
/// [`row_problem`]) are in [`ResultsFile::invalid`], not in its rows. Any other malformed line
/// (not JSON, not a row), bytes that are not UTF-8, or an unknown schema version are errors
/// naming the line.
pub fn read_results(path: &Path) -> Result<ResultsFile, ResultsError> {
    let io = |source| ResultsError::Io { path: path.into(), source };
    let bytes = std::fs::read(path).map_err(io)?;
    let mut out = ResultsFile::default();
    let lines: Vec<&[u8]> = bytes.split_inclusive(|b| *b == b'\n').collect();
    for (i, raw) in lines.iter().enumerate() {
        let line_no = i + 1;
        let Some(line) = raw.strip_suffix(b"\n") else {
            out.cut_last_line = Some(line_no);
            break;
        };
        let line = std::str::from_utf8(line).map_err(|e| ResultsError::BadRow {
            path: path.into(),
            line: line_no,
            message: format!("not UTF-8 (invalid byte at column {})", e.valid_up_to() + 1),
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| ResultsError::BadRow { path: path.into(), line: line_no, message };
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| bad(e.to_string()))?;
        let found = v.get("schema").and_then(|s| s.as_u64()).unwrap_or(0) as u32;
        if !READABLE_SCHEMAS.contains(&found) {
            return Err(ResultsError::Schema { path: path.into(), line: line_no, found });
        }
        let row: EpisodeRow = serde_json::from_value(v.clone()).map_err(|e| bad(e.to_string()))?;
        match row_problem(&row, &v) {
            Some(reason) => out.invalid.push(InvalidRow { line: line_no, key: row.key(), reason }),
            None => {
                out.rows.push(row);
                out.lines.push(line_no);
            }
        }
    }
    Ok(out)
}

/// What makes `row` (read from the JSON object `v`) not a valid row of its schema, if anything.
/// A flattened part that does not parse is `None` in `row`, not a parse error: this names it.
/// Finished ("ok") rows need an outcome and, from schema 2 on, `duration_s`, `avg_speed_mps`,
/// `planner_plans` and `planner_fallbacks` (and a success its `offramp_duration_s`); error rows
/// need their message and, from schema 2 on, a kind ("run", or "planner" with the metrics).
pub(crate) fn row_problem(row: &EpisodeRow, v: &serde_json::Value) -> Option<String> {
    let has = |key: &str| v.get(key).is_some_and(|x| !x.is_null());
    if has("outcome") && row.metrics.is_none() {
        let why = EpisodeMetrics::deserialize(v).err().map_or_else(String::new, |e| e.to_string());
        return Some(format!("the metrics do not parse: {why}"));
    }
    const TRAFFIC_KEYS: [&str; 5] =
        ["traffic_speed_mps", "traffic_density_veh_per_km", "lane_change_gaps_m", "lane_change_front_gaps_m", "lane_change_rear_gaps_m"];
    if let Some(m) = &row.metrics {
        match &m.traffic {
            None if TRAFFIC_KEYS.iter().any(|k| v.get(*k).is_some()) => {
                let why = crate::metrics::TrafficMet::deserialize(v).err().map_or_else(String::new, |e| e.to_string());
                return Some(format!("the traffic fields do not parse: {why}"));
            }
            None if row.schema >= 4 => {
                return Some("a schema-4 row with metrics but without what the ego met (`traffic_density_veh_per_km`, ...)".into())
            }
            Some(t) => {
                if let Some(why) = t.problem(m.lane_change_distances_m.len()) {
                    return Some(why);
                }
            }
            None => {}
        }
    }
    if has("planner_fallbacks") && row.planner_stats.is_none() {
        let why = PlannerStats::deserialize(v).err().map_or_else(String::new, |e| e.to_string());
        return Some(format!("the planner fields do not parse: {why}"));
    }
    if !(row.vc.is_finite() && row.vc > 0.0) {
        return Some(format!("v/c {} is not a positive number", row.vc));
    }
    if row.seed >= 1 << 31 {
        return Some(format!("seed {} is not an episode seed (they are below 2^31)", row.seed));
    }
    let missing = |keys: &[&str]| -> Option<String> {
        let absent: Vec<String> = keys.iter().filter(|k| !has(k)).map(|k| format!("`{k}`")).collect();
        (!absent.is_empty()).then(|| absent.join(", "))
    };
    match row.status.as_str() {
        "ok" => {
            if row.metrics.is_none() {
                return Some("a finished (\"ok\") row without its `outcome`".into());
            }
            if has("error") || has("error_kind") {
                return Some("a finished (\"ok\") row with an error".into());
            }
            if row.schema >= 2 {
                if let Some(keys) = missing(&["duration_s", "avg_speed_mps", "planner_plans", "planner_fallbacks"]) {
                    return Some(format!("a finished (\"ok\") row without {keys}"));
                }
                let m = row.metrics.as_ref().expect("checked above");
                if m.outcome == crate::metrics::Outcome::Success && !has("offramp_duration_s") {
                    return Some("a success without `offramp_duration_s`".into());
                }
                if !(m.duration_s >= 0.0 && m.avg_speed_mps >= 0.0) {
                    return Some(format!("duration {} s or average speed {} m/s is negative", m.duration_s, m.avg_speed_mps));
                }
            }
            None
        }
        "error" => {
            if row.error.as_deref().is_none_or(|e| e.trim().is_empty()) {
                return Some("an error row without its `error` message".into());
            }
            match (row.schema, row.error_kind.as_deref()) {
                (1, _) | (_, Some("run")) => None,
                (_, Some("planner")) if row.metrics.is_some() && row.planner_stats.is_some() => None,
                (_, Some("planner")) => Some("a planner-failure row without its metrics and planner fields".into()),
                (_, kind) => {
                    Some(format!("error kind {} is neither \"run\" nor \"planner\"", kind.map_or("(none)".to_string(), |k| format!("`{k}`"))))
                }
            }
        }
        other => Some(format!("status `{other}` is neither \"ok\" nor \"error\"")),
    }
}

/// Reads every row; a cut last line (see [`read_results`]) is left out, an invalid row is an
/// error naming its line.
pub fn read_rows(path: &Path) -> Result<Vec<EpisodeRow>, ResultsError> {
    let file = read_results(path)?;
    if let Some(bad) = file.invalid.first() {
        return Err(ResultsError::BadRow { path: path.into(), line: bad.line, message: bad.reason.clone() });
    }
    Ok(file.rows)
}

/// The latest row per key (later rows supersede earlier ones), in key order.
pub(crate) fn latest_by_key(rows: Vec<EpisodeRow>) -> BTreeMap<JobKey, EpisodeRow> {
    let mut m = BTreeMap::new();
    for r in rows {
        m.insert(r.key(), r);
    }
    m
}

/// An open results file for appending.
#[derive(Debug)]
pub struct ResultsWriter {
    path: PathBuf,
    file: File,
}

impl ResultsWriter {
    /// Opens (creating) `path` for appending; a trailing partial line is cut off first.
    pub fn open(path: &Path) -> Result<Self, ResultsError> {
        let io = |source| ResultsError::Io { path: path.into(), source };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut file = OpenOptions::new().create(true).read(true).append(true).open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if len > 0 {
            let mut reader = BufReader::new(&mut file);
            reader.seek(SeekFrom::Start(0)).map_err(io)?;
            let mut good = 0u64;
            let mut pos = 0u64;
            let mut line = Vec::new();
            loop {
                line.clear();
                let n = reader.read_until(b'\n', &mut line).map_err(io)?;
                if n == 0 {
                    break;
                }
                pos += n as u64;
                if line.ends_with(b"\n") {
                    good = pos;
                }
            }
            if good < len {
                file.set_len(good).map_err(io)?;
            }
        }
        Ok(Self { path: path.into(), file })
    }

    /// Appends one row (one write, then flush and sync).
    pub fn append(&mut self, row: &EpisodeRow) -> Result<(), ResultsError> {
        let io = |source| ResultsError::Io { path: self.path.clone(), source };
        let mut line = serde_json::to_string(row).expect("rows serialise");
        line.push('\n');
        self.file.write_all(line.as_bytes()).map_err(io)?;
        self.file.flush().map_err(io)?;
        self.file.sync_data().map_err(io)
    }
}

/// For unit tests elsewhere: `planner`'s episode 0 on `case` (v/c 0.4, aggressive), seed 1,
/// configuration `c0ffee`, one attempt of 1 s; change fields with `RowContext { .., ..test(..) }`.
#[cfg(test)]
impl RowContext {
    pub(crate) fn test(case: &str, planner: &str) -> Self {
        Self {
            case: case.into(),
            vc: 0.4,
            style: "aggressive".into(),
            aggressive_share: None,
            planner: planner.into(),
            episode: 0,
            seed: 1,
            config: "c0ffee".into(),
            attempts: 1,
            wall_s: 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{EpisodeRecorder, MetricSettings, Outcome};

    fn ctx(ep: u32) -> RowContext {
        RowContext { episode: ep, seed: 9, config: "abc".into(), wall_s: 1.5, ..RowContext::test("case1", "pas") }
    }

    fn metrics() -> EpisodeMetrics {
        let mut r = EpisodeRecorder::new(MetricSettings::default());
        for i in 0..50 {
            r.push(i as f64, 10.0, if i % 2 == 0 { Some(5.0) } else { None }, 1, 0.0);
        }
        r.finish(Outcome::Success)
    }

    #[test]
    fn rows_round_trip_through_the_file_and_keep_the_metrics() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("episodes.jsonl");
        let mut w = ResultsWriter::open(&p).unwrap();
        let m = metrics();
        w.append(&EpisodeRow::ok(
            &ctx(0),
            &m,
            &PlannerStats { fallbacks: 2, ms_mean: 0.5, plans: 9, first_fallback: None, ..PlannerStats::default() },
        ))
        .unwrap();
        w.append(&EpisodeRow::error(&ctx(1), "SUMO exited")).unwrap();
        let rows = read_rows(&p).unwrap();
        assert_eq!(rows.len(), 2);
        let back = rows[0].ok_metrics().unwrap();
        assert_eq!(back.outcome, m.outcome);
        assert_eq!(back.avg_speed_mps, m.avg_speed_mps);
        assert_eq!(back.headway.mean_s, m.headway.mean_s);
        assert_eq!(back.speed_samples_mps, m.speed_samples_mps);
        assert_eq!(rows[1].error.as_deref(), Some("SUMO exited"));
        assert!(rows[1].metrics.is_none() && rows[1].planner_stats.is_none());
    }

    #[test]
    fn a_line_cut_by_a_kill_is_dropped_and_appending_continues_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("episodes.jsonl");
        let mut w = ResultsWriter::open(&p).unwrap();
        w.append(&EpisodeRow::error(&ctx(0), "x")).unwrap();
        drop(w);
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"schema\":1,\"case\":\"ca").unwrap();
        drop(f);
        let file = read_results(&p).unwrap();
        assert_eq!((file.rows.len(), file.cut_last_line), (1, Some(2)), "the cut line is counted, not silently dropped");
        let mut w = ResultsWriter::open(&p).unwrap();
        w.append(&EpisodeRow::error(&ctx(1), "y")).unwrap();
        let rows = read_rows(&p).unwrap();
        assert_eq!(rows.iter().map(|r| r.episode).collect::<Vec<_>>(), vec![0, 1]);
    }

    #[test]
    fn a_corrupt_line_names_its_line_and_a_foreign_schema_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.jsonl");
        std::fs::write(&p, "{\"schema\":1}\nnot json\n").unwrap();
        let e = read_rows(&p).unwrap_err().to_string();
        assert!(e.contains(":1:") || e.contains(":2:"), "{e}");
        std::fs::write(&p, "{\"schema\":99}\n").unwrap();
        assert!(matches!(read_rows(&p), Err(ResultsError::Schema { found: 99, .. })));
        let mut bytes = serde_json::to_vec(&EpisodeRow::error(&ctx(0), "x")).unwrap();
        bytes.push(b'\n');
        bytes.extend_from_slice(b"{\"schema\":2,\"case\":\"\xff\xfe\"}\n");
        std::fs::write(&p, &bytes).unwrap();
        let e = read_rows(&p).unwrap_err().to_string();
        assert!(e.contains("e.jsonl:2: not a results row: not UTF-8"), "{e}");
    }

    #[test]
    fn schema_1_rows_are_still_read_without_a_configuration() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.jsonl");
        let v1 = r#"{"schema":1,"case":"case1","vc":0.4,"style":"aggressive","planner":"pas","episode":0,"seed":9,"status":"ok","attempts":1,"wall_s":1.0,"outcome":"success","planner_fallbacks":0}"#;
        std::fs::write(&p, format!("{v1}\n")).unwrap();
        let rows = read_rows(&p).unwrap();
        let planner = rows[0].planner_stats.as_ref().map(|p| (p.plans, p.fallbacks));
        assert_eq!((rows[0].config.as_deref(), planner, rows[0].is_ok()), (None, Some((0, 0)), true));
        assert_eq!(rows[0].ok_metrics().map(|m| (m.outcome, m.duration_s.is_nan())), Some((Outcome::Success, true)));
    }

    #[test]
    fn later_rows_supersede_earlier_ones() {
        let rows = vec![EpisodeRow::error(&ctx(0), "x"), EpisodeRow::ok(&ctx(0), &metrics(), &PlannerStats::default())];
        let m = latest_by_key(rows);
        assert_eq!(m.len(), 1);
        assert!(m.values().next().unwrap().is_ok());
    }

    fn keys(v: &impl Serialize) -> std::collections::BTreeSet<String> {
        serde_json::to_value(v).unwrap().as_object().unwrap().keys().cloned().collect()
    }

    /// The row's own fields: what and where (its context), its status and its run.
    const CONTEXT_KEYS: [&str; 11] = ["schema", "case", "vc", "style", "planner", "episode", "seed", "config", "status", "attempts", "wall_s"];

    #[test]
    fn a_rows_keys_are_its_context_and_the_metrics_and_planner_keys() {
        let (m, p) = (metrics(), PlannerStats { plans: 3, ms_p50: 1.0, ms_p90: 1.0, ms_p99: 1.0, ms_max: 1.0, ..PlannerStats::default() });
        let context: std::collections::BTreeSet<String> = CONTEXT_KEYS.iter().map(|k| k.to_string()).collect();
        let (mk, pk) = (keys(&m), keys(&p));
        assert!(mk.contains("outcome") && mk.contains("headway_mean_s") && pk.contains("planner_fallbacks"), "{mk:?} {pk:?}");
        assert!(mk.is_disjoint(&pk) && mk.is_disjoint(&context) && pk.is_disjoint(&context));
        let ok = keys(&EpisodeRow::ok(&ctx(0), &m, &p));
        assert_eq!(ok, &(&context | &mk) | &pk, "an ok row: the context, the metrics and the planner's health, nothing else");
        let extra = |v: &[&str]| v.iter().map(|k| k.to_string()).collect::<std::collections::BTreeSet<_>>();
        let failed = keys(&EpisodeRow::planner_failed(&ctx(0), &m, &p, "x"));
        assert_eq!(failed, &ok | &extra(&["error", "error_kind"]));
        assert_eq!(keys(&EpisodeRow::error(&ctx(0), "x")), &context | &extra(&["error", "error_kind"]), "a run error has no metrics");
    }

    #[test]
    fn version_2_rows_read_back_and_are_written_byte_for_byte_as_before() {
        let lines = [
            r#"{"schema":2,"case":"case1","vc":0.4,"style":"aggressive","planner":"pas","episode":0,"seed":785441164,"config":"b9e54aa991a0d88d","status":"ok","attempts":1,"wall_s":1.031954194,"outcome":"success","duration_s":35.9,"offramp_duration_s":35.9,"avg_speed_mps":15.524530683049694,"headway_mean_s":3.5910044207737974,"headway_mean_below_threshold_s":null,"headway_share_below_threshold":0.0,"headway_min_s":1.2065708136647366,"headway_power_above_cutoff":0.0891975198124898,"headway_band_power":[2.550210818928368,0.17773755706225594,null,0.051383414067886775,0.03781410574460306],"lane_change_distances_m":[75.95696808075157,59.56554571510365],"speed_samples_mps":[27.308104538753362,23.308104538753376],"planner_plans":180,"planner_fallbacks":0,"planner_first_fallback":null,"planner_ms_mean":0.0042,"planner_ms_p50":0.004,"planner_ms_p90":0.005,"planner_ms_p99":0.01,"planner_ms_max":0.02,"planner_deadline_cuts":0}"#,
            r#"{"schema":2,"case":"g1","vc":0.6,"style":"mixed","aggressive_share":0.25,"planner":"mpcformer","episode":3,"seed":9,"config":"abc","status":"error","attempts":1,"wall_s":2.5,"error":"the planner fell back","error_kind":"planner","outcome":"collision","duration_s":4.0,"offramp_duration_s":null,"avg_speed_mps":12.0,"headway_mean_s":null,"headway_mean_below_threshold_s":null,"headway_share_below_threshold":null,"headway_min_s":null,"headway_power_above_cutoff":null,"headway_band_power":[null,null,null,null,null],"lane_change_distances_m":[],"speed_samples_mps":[12.0],"planner_plans":20,"planner_fallbacks":20,"planner_first_fallback":"planning step 1: x","planner_ms_mean":null,"planner_deadline_cuts":2,"collision":{"partner":"v1","detected_by":"footprint","kind":"ego_rear_ends","time_s":4.0,"relative_speed_mps":3.0,"ds_m":4.5,"dy_m":0.1,"ego_speed_mps":12.0,"partner_speed_mps":9.0,"partner_lane_changes_3s":0,"ego_changing_lane":false,"planner_status_2s":["fallback"]}}"#,
        ];
        for line in lines {
            let row: EpisodeRow = serde_json::from_str(line).unwrap();
            assert!(row.metrics.is_some() && row.planner_stats.is_some(), "{line}");
            assert_eq!(serde_json::to_string(&row).unwrap(), line);
        }
        // A version-2 run error (its metrics written as nulls) reads as a row without metrics.
        let run_error = r#"{"schema":2,"case":"case1","vc":0.4,"style":"aggressive","planner":"pas","episode":1,"seed":9,"config":"abc","status":"error","attempts":2,"wall_s":1.5,"error":"SUMO exited","error_kind":"run","duration_s":null,"offramp_duration_s":null,"avg_speed_mps":null,"headway_mean_s":null,"headway_mean_below_threshold_s":null,"headway_share_below_threshold":null,"headway_min_s":null,"headway_power_above_cutoff":null,"headway_band_power":null,"lane_change_distances_m":[],"speed_samples_mps":[],"planner_plans":null,"planner_fallbacks":null,"planner_first_fallback":null,"planner_ms_mean":null}"#;
        let row: EpisodeRow = serde_json::from_str(run_error).unwrap();
        assert!(row.metrics.is_none() && row.planner_stats.is_none() && row.error.is_some());
    }

    #[test]
    fn the_shipped_results_are_written_byte_for_byte_as_read() {
        let file = crate::tools::project_root().unwrap().join("scenarios/results/table9/episodes.jsonl");
        let text = std::fs::read_to_string(&file).unwrap();
        let rows = read_rows(&file).unwrap();
        assert_eq!(rows.len(), text.lines().count());
        for (row, line) in rows.iter().zip(text.lines()) {
            assert_eq!(serde_json::to_string(row).unwrap(), line);
        }
    }

    /// Issue 28: rows of schema 4 carry what the ego met; older rows, without it, are still
    /// valid; a schema-4 row without it, with a field that does not parse or with a gap list
    /// that does not match its lane changes is left out, naming why.
    #[test]
    fn what_the_ego_met_is_required_from_schema_4_and_checked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.jsonl");
        let mut rec = EpisodeRecorder::new(MetricSettings::default());
        let sample = crate::metrics::TrafficSample { vehicles: 3, lane_km: 0.2, speed_sum_mps: 45.0, target_gap: None };
        for i in 0..20 {
            rec.push_with_traffic(i as f64, 15.0, Some(10.0), 1, 0.0, &sample);
        }
        let m = rec.finish(Outcome::Failure(crate::metrics::FailureReason::Timeout));
        let row = serde_json::to_value(EpisodeRow::ok(&ctx(0), &m, &PlannerStats { plans: 5, ..PlannerStats::default() })).unwrap();
        assert_eq!(row["schema"], 4);
        assert_eq!((row["traffic_speed_mps"].as_f64(), row["traffic_density_veh_per_km"].as_f64()), (Some(15.0), Some(15.0)));
        assert_eq!(row["lane_change_gaps_m"], serde_json::json!([]));
        let edited = |edit: &dyn Fn(&mut serde_json::Value)| {
            let mut r = row.clone();
            edit(&mut r);
            std::fs::write(&p, format!("{r}\n")).unwrap();
            read_results(&p).unwrap()
        };
        let good = edited(&|_| {});
        assert_eq!((good.rows.len(), good.invalid.len()), (1, 0));
        assert_eq!(good.rows[0].ok_metrics().and_then(|m| m.traffic.as_ref()), m.traffic.as_ref());
        let reason = |f: &ResultsFile| f.invalid.first().map(|r| r.reason.clone()).unwrap_or_default();
        let strip = |r: &mut serde_json::Value| {
            let o = r.as_object_mut().unwrap();
            for k in ["traffic_speed_mps", "traffic_density_veh_per_km", "lane_change_gaps_m", "lane_change_front_gaps_m", "lane_change_rear_gaps_m"]
            {
                o.remove(k);
            }
        };
        let old = edited(&|r| {
            strip(r);
            r["schema"] = 3.into();
        });
        assert_eq!((old.rows.len(), old.rows[0].metrics.as_ref().map(|m| m.traffic.is_none())), (1, Some(true)), "a schema-3 row has none");
        assert_eq!(serde_json::to_value(&old.rows[0]).unwrap().get("traffic_speed_mps"), None, "and is written back without them");
        let missing = edited(&strip);
        assert!(reason(&missing).contains("schema-4 row with metrics but without what the ego met"), "{}", reason(&missing));
        let bad = edited(&|r| r["traffic_density_veh_per_km"] = "dense".into());
        assert!(reason(&bad).contains("the traffic fields do not parse"), "{}", reason(&bad));
        let negative = edited(&|r| r["traffic_speed_mps"] = (-2.0).into());
        assert!(reason(&negative).contains("`traffic_speed_mps` -2 is not a non-negative number"), "{}", reason(&negative));
        let longer = edited(&|r| r["lane_change_front_gaps_m"] = serde_json::json!([3.0]));
        assert!(reason(&longer).contains("`lane_change_front_gaps_m` has 1 entries for 0 lane changes"), "{}", reason(&longer));
        let nothing_met = edited(&|r| r["traffic_speed_mps"] = serde_json::Value::Null);
        assert_eq!(nothing_met.invalid.len(), 0, "null: no vehicle met");
    }

    #[test]
    fn a_metrics_field_that_does_not_parse_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.jsonl");
        let mut row = serde_json::to_value(EpisodeRow::ok(&ctx(0), &metrics(), &PlannerStats::default())).unwrap();
        row["duration_s"] = serde_json::json!("long");
        std::fs::write(&p, format!("{row}\n")).unwrap();
        let e = read_rows(&p).unwrap_err().to_string();
        assert!(e.contains("e.jsonl:1: not a results row: the metrics do not parse"), "{e}");
    }
}
