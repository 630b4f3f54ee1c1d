//! The 70/10/20 train/validation/test split (models/README.md "Split"), computed exactly as the
//! Python side does: NumPy's PCG64 permutation is not re-implemented here, the split is
//! computed by `scripts.model.dataset.split_directory` in the project Python
//! ([`crate::tools::python`]), so the Rust evaluation uses exactly the training's test set.
//!
//! - A dataset without a `split_rule`: by ego track id (unique ids sorted, permuted with
//!   `numpy.random.default_rng(seed).permutation`, cut round(0.7 n) / round(0.1 n) / rest).
//! - The NGSIM datasets (the metric subset and the complete scenes), whose manifests carry a
//!   `split_rule`: by time block of NGSIM's clock ([`TimeBlocks`]), the same blocks for both, so
//!   a held-out stretch of time is held out in both and no test window shares an instant with a
//!   training window. (Until 2026-12-22 the subset was split by ego and the scenes by vehicle
//!   after it; a held-out ego's neighbours, on which the errors are measured, were then mostly
//!   training egos at the same time. Datasets recorded then still read with that rule: a
//!   manifest's `split_reference`.)
//!
//! The SUMO datasets are split by ego track: their evaluation is on unseen seeds, whole.

use std::path::Path;

use serde_json::{json, Value};

use super::DatasetError;

/// Which part of the split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Part {
    Train,
    Validation,
    Test,
}

/// Sample indices of `part` of the split of the dataset `dir` with `seed` (module docs).
pub(crate) fn split_indices(dir: &Path, seed: u64, part: Part) -> Result<Vec<usize>, DatasetError> {
    let python = crate::tools::python().map_err(|e| DatasetError::Sumo(e.to_string()))?;
    let k = match part {
        Part::Train => 0,
        Part::Validation => 1,
        Part::Test => 2,
    };
    let code = format!(
        "import sys\nfrom scripts.model.dataset import split_directory\n\
         print(' '.join(str(int(i)) for i in split_directory(sys.argv[1], {seed})[{k}]))"
    );
    let file = dir.join("track_id.npy");
    let out = std::process::Command::new(&python)
        .current_dir(crate::tools::project_root().map_err(|e| DatasetError::Format { file: dir.join("track_id.npy"), message: e.to_string() })?)
        .args(["-c", &code])
        .arg(dir)
        .output()
        .map_err(|source| DatasetError::Io { file: python.clone(), source })?;
    if !out.status.success() {
        return Err(DatasetError::Format { file, message: format!("split failed: {}", String::from_utf8_lossy(&out.stderr).trim()) });
    }
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .map(|t| t.parse::<usize>().map_err(|_| DatasetError::Format { file: file.clone(), message: format!("bad split index `{t}`") }))
        .collect()
}

/// The split of the NGSIM datasets (the metric subset and the complete scenes) by time block of
/// NGSIM's clock, written into their manifests as `split_rule` and applied by
/// `scripts.model.dataset.split` (module docs).
///
/// Global_Time is cut into blocks of [`Self::block_s`]; block b (= floor(t / block_s), t in s
/// since the Unix epoch) belongs to part `pattern[(b + seed) mod 10]` (7 train, 1 validation, 2
/// test in every 10 blocks, the two test blocks together, so the test time is spread over the
/// recording and every 5 minutes hold all three parts). A window with current time t belongs to
/// a part when everything it reads, [t - window_before_s, t + window_after_s], widened by half
/// the guard on each side, lies in blocks of that part; a window across two parts is in none.
/// So no instant of NGSIM's timeline is read by windows of two parts (and windows of two parts
/// are at least `guard_s` apart): a test neighbour's future is never a training window's ego or
/// neighbour at the same time, whichever dataset (subset or scenes) either comes from, which the
/// split by ego vehicle did not give (the errors are measured on the neighbours).
#[derive(Debug, Clone, PartialEq)]
pub struct TimeBlocks {
    /// Block length (s).
    pub block_s: f64,
    /// Least time between windows of two parts (s).
    pub guard_s: f64,
    /// History a window reads before its current time (s).
    pub window_before_s: f64,
    /// Future a window reads after its current time (s).
    pub window_after_s: f64,
}

/// The parts of 10 consecutive blocks (rotated by the split seed).
pub const TIME_BLOCK_PATTERN: [&str; 10] = ["train", "train", "train", "test", "test", "train", "train", "validation", "train", "train"];

impl TimeBlocks {
    /// The rule for windows of `horizon_steps` future steps and the full history: 30 s blocks,
    /// an 8 s guard.
    pub fn ngsim(horizon_steps: usize) -> Self {
        let dt = crate::scene::MODEL_STEP_S;
        Self { block_s: 30.0, guard_s: 8.0, window_before_s: (crate::scene::TH - 1) as f64 * dt, window_after_s: horizon_steps as f64 * dt }
    }

    /// The manifest's `split_rule` object.
    pub fn to_json(&self) -> Value {
        json!({
            "rule": "time-blocks",
            "doc": "src/dataset/split.rs TimeBlocks: block b = floor(time / block_s) is in part pattern[(b + seed) % 10]; a window is in a part when \
                    [t - window_before_s - guard_s / 2, t + window_after_s + guard_s / 2] lies in blocks of that part, else in none",
            "time_array": "time_ms",
            "block_s": self.block_s,
            "guard_s": self.guard_s,
            "window_before_s": self.window_before_s,
            "window_after_s": self.window_after_s,
            "pattern": TIME_BLOCK_PATTERN,
        })
    }
}
