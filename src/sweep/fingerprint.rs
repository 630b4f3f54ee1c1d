//! The configuration a result row was computed under, and the record of it that a results
//! directory keeps (`sweep.json`), so a rerun with another configuration is refused instead of
//! mixed in, and a report can tell configurations apart.
//!
//! A row's identity is (case, planner, episode); what determined its numbers is its `config`
//! (a fingerprint of: the scenario file's bytes, the world file with its calibrated overrides,
//! corridor and network files, the resolved case parameters and the styles it samples, the
//! planner's name and settings, the model file's bytes for learned planners, and the crate
//! version) plus its `seed`, a field of the row. The fingerprint is 64-bit FNV-1a in hex: an
//! identity check, not a defence against someone forging files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// 64-bit FNV-1a of `bytes` ([`crate::tools::fnv1a64`]), 16 hex digits.
pub(crate) fn fnv1a_hex(bytes: &[u8]) -> String {
    format!("{:016x}", crate::tools::fnv1a64(bytes))
}

/// The hash of a file's bytes, or why it could not be read.
pub(crate) fn file_hash(path: &Path) -> Result<String, std::io::Error> {
    Ok(fnv1a_hex(&std::fs::read(path)?))
}

/// Parts of a configuration that every row of a directory shares.
pub(crate) const SHARED_PARTS: [&str; 3] = ["scenario", "world", "version"];

/// What determined the rows of one (case, planner): named parts, each a short description or
/// a hash of file contents.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunConfig {
    pub case: String,
    pub planner: String,
    /// Part name -> value (`scenario`, `world`, `case`, `planner`, `model`, `version`).
    pub parts: BTreeMap<String, String>,
}

impl RunConfig {
    /// The fingerprint stored in each row.
    pub fn fingerprint(&self) -> String {
        let mut text = format!("{}\n{}\n", self.case, self.planner);
        for (k, v) in &self.parts {
            text.push_str(k);
            text.push('=');
            text.push_str(v);
            text.push('\n');
        }
        fnv1a_hex(text.as_bytes())
    }

    /// The parts that differ from `other`, as "name: old -> new" (long values shortened).
    pub(crate) fn differences(&self, other: &RunConfig) -> Vec<String> {
        let mut names: Vec<&String> = self.parts.keys().chain(other.parts.keys()).collect();
        names.sort();
        names.dedup();
        names
            .into_iter()
            .filter(|n| self.parts.get(*n) != other.parts.get(*n))
            .map(|n| {
                let (a, b) = (self.parts.get(n), other.parts.get(n));
                let at = match (a, b) {
                    (Some(a), Some(b)) => a.chars().zip(b.chars()).take_while(|(x, y)| x == y).count(),
                    _ => 0,
                };
                format!("{}: {} -> {}", describe_part(n), short(a, at), short(b, at))
            })
            .collect()
    }
}

fn describe_part(name: &str) -> String {
    match name {
        "scenario" => "scenario file contents".into(),
        "world" => "world files (world, calibrated overrides, corridor, network) contents".into(),
        "case" => "resolved case parameters".into(),
        "planner" => "planner settings".into(),
        "model" => "model file contents".into(),
        "version" => "mpcformer version".into(),
        other => other.into(),
    }
}

/// A value for a message: whole when short, else the part around `at` (where two values
/// start to differ), so the difference itself shows.
fn short(v: Option<&String>, at: usize) -> String {
    match v {
        None => "(none)".into(),
        Some(s) if s.chars().count() > 160 => {
            let from = at.saturating_sub(40);
            let part: String = s.chars().skip(from).take(120).collect();
            let tail = if from + 120 < s.chars().count() { "..." } else { "" };
            format!("...{part}{tail}")
        }
        Some(s) => s.clone(),
    }
}

/// `sweep.json` of a results directory: every configuration its rows were computed under.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DirectoryRecord {
    /// Fingerprint -> configuration.
    pub configs: BTreeMap<String, RunConfig>,
    /// Case -> how its episodes' seeds derive (absent in records written before it): a row's
    /// seed must be [`super::job::episode_seed_of_key`] of these and its episode.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub seeds: BTreeMap<String, CaseSeeds>,
}

/// How the seeds of a case's episodes derive: from the scenario's base seed and the case's seed
/// key (a named case's position in the sweep's case list, a grid cell's values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CaseSeeds {
    pub base_seed: u64,
    pub key: u64,
}

/// A problem with `sweep.json`.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a sweep record: {message}")]
    Parse { path: PathBuf, message: String },
}

impl DirectoryRecord {
    /// The record file of a results directory.
    pub fn file(dir: &Path) -> PathBuf {
        dir.join("sweep.json")
    }

    /// Reads `dir/sweep.json` (missing: an empty record).
    pub fn load(dir: &Path) -> Result<Self, RecordError> {
        let path = Self::file(dir);
        match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| RecordError::Parse { path, message: e.to_string() }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(RecordError::Io { path, source }),
        }
    }

    /// Writes `dir/sweep.json` (to a temporary name, then renamed: [`crate::tools::write_atomic`]).
    pub fn save(&self, dir: &Path) -> Result<(), RecordError> {
        let path = Self::file(dir);
        let text = serde_json::to_string_pretty(self).expect("records serialise");
        crate::tools::write_atomic(&path, text.as_bytes()).map_err(|source| RecordError::Io { path, source })
    }

    /// Adds configurations (by fingerprint).
    pub fn add(&mut self, configs: impl IntoIterator<Item = RunConfig>) {
        for c in configs {
            self.configs.insert(c.fingerprint(), c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(vc: &str) -> RunConfig {
        let mut parts = BTreeMap::new();
        parts.insert("scenario".into(), "aa".into());
        parts.insert("case".into(), format!("{{\"vc\":{vc}}}"));
        RunConfig { case: "case1".into(), planner: "pas".into(), parts }
    }

    #[test]
    fn fingerprints_follow_every_part_and_differences_name_them() {
        assert_eq!(fnv1a_hex(b""), "cbf29ce484222325");
        assert_eq!(config("0.4").fingerprint(), config("0.4").fingerprint());
        assert_ne!(config("0.4").fingerprint(), config("0.9").fingerprint());
        let d = config("0.4").differences(&config("0.9"));
        assert_eq!(d, vec!["resolved case parameters: {\"vc\":0.4} -> {\"vc\":0.9}".to_string()]);
        let long = |vc: &str| {
            let mut c = config(vc);
            c.parts.insert("case".into(), format!("{{\"episode\":\"{}\",\"vc\":{vc}}}", "x".repeat(300)));
            c
        };
        let d = long("0.4").differences(&long("0.9"));
        assert!(
            d[0].starts_with("resolved case parameters: ...xxx") && d[0].contains("\"vc\":0.4} -> ...") && d[0].ends_with("\"vc\":0.9}"),
            "{d:?}"
        );
        assert!(d[0].len() < 200, "{d:?}");
    }

    #[test]
    fn the_record_round_trips_through_its_file() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(DirectoryRecord::load(dir.path()).unwrap(), DirectoryRecord::default());
        let mut r = DirectoryRecord::default();
        r.add([config("0.4"), config("0.9")]);
        r.save(dir.path()).unwrap();
        assert_eq!(DirectoryRecord::load(dir.path()).unwrap(), r);
        std::fs::write(DirectoryRecord::file(dir.path()), "{").unwrap();
        assert!(DirectoryRecord::load(dir.path()).unwrap_err().to_string().contains("sweep.json"));
    }
}
