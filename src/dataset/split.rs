//! The 70/10/20 train/validation/test split (models/README.md "Split"), computed exactly as the
//! Python side does: NumPy's PCG64 permutation is not re-implemented here, the split is
//! computed by `scripts.model.dataset.split_directory` in the project Python
//! ([`crate::tools::python`]), so the Rust evaluation uses exactly the training's test set.
//!
//! - A dataset without a split reference: by ego track id (unique ids sorted, permuted with
//!   `numpy.random.default_rng(seed).permutation`, cut round(0.7 n) / round(0.1 n) / rest).
//! - A dataset with one (the complete NGSIM scenes, [`super::scenes`]): by NGSIM vehicle, so that
//!   a vehicle held out in the reference dataset (the metric subset's) is held out here too. The
//!   manifest's `split_reference` lists the reference's ego track ids and their Vehicle_IDs
//!   ([`SplitReference`]); the reference's own split of those track ids gives each of its
//!   vehicles a part (test over validation over train where a vehicle has several tracks), the
//!   dataset's samples (track id = Vehicle_ID) take their vehicle's part, and the vehicles the
//!   reference does not have are split 70/10/20 among themselves by the same rule.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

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

/// The reference of a split by vehicle: a dataset recorded from an NGSIM file (the metric
/// subset), its distinct ego track ids and the NGSIM Vehicle_ID of each.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitReference {
    /// The reference dataset directory, as given.
    pub dataset: PathBuf,
    /// Its distinct ego track ids, ascending.
    pub track_id: Vec<i64>,
    /// The Vehicle_ID of each of `track_id`.
    pub vehicle_id: Vec<i64>,
}

impl SplitReference {
    /// Reads the reference from the dataset `dir` (its `track_id.npy` and the manifest's
    /// `ngsim_track_vehicle_id`, the Vehicle_ID of each track id, written by `mpcformer record
    /// --ngsim`). Fails naming the file where either is missing or they disagree.
    pub fn read(dir: &Path) -> Result<Self, DatasetError> {
        let man_file = dir.join("manifest.json");
        let text = std::fs::read_to_string(&man_file).map_err(|source| DatasetError::Io { file: man_file.clone(), source })?;
        let man: Value =
            serde_json::from_str(&text).map_err(|e| DatasetError::Parse { file: man_file.clone(), line: e.line(), message: e.to_string() })?;
        let bad = |message: String| DatasetError::Format { file: man_file.clone(), message };
        let vehicles: Vec<i64> = man
            .get("ngsim_track_vehicle_id")
            .and_then(Value::as_array)
            .ok_or_else(|| {
                bad("no `ngsim_track_vehicle_id` (the Vehicle_ID of each track id): a split reference is a dataset recorded from an NGSIM \
                     file by `mpcformer record --ngsim FILE` of this version; record it again"
                    .into())
            })?
            .iter()
            .map(|v| v.as_i64().ok_or_else(|| bad(format!("`ngsim_track_vehicle_id` holds `{v}`, not a Vehicle_ID"))))
            .collect::<Result<_, _>>()?;
        let ids_file = dir.join("track_id.npy");
        let ids = super::npy::read(&ids_file)?;
        if ids.dtype != super::npy::Dtype::I64 {
            return Err(DatasetError::Format { file: ids_file, message: "dtype is not int64".into() });
        }
        let tracks: BTreeSet<i64> = ids.i64().into_iter().collect();
        let mut vehicle_id = Vec::with_capacity(tracks.len());
        for &t in &tracks {
            let v = usize::try_from(t).ok().and_then(|i| vehicles.get(i)).ok_or_else(|| {
                bad(format!("track id {t} of {} has no entry in `ngsim_track_vehicle_id` ({} entries)", ids_file.display(), vehicles.len()))
            })?;
            vehicle_id.push(*v);
        }
        Ok(Self { dataset: dir.to_path_buf(), track_id: tracks.into_iter().collect(), vehicle_id })
    }

    /// The manifest's `split_reference` object.
    pub fn to_json(&self) -> Value {
        json!({
            "rule": "by NGSIM vehicle: the reference's split of its track ids gives its vehicles' parts; other vehicles are split 70/10/20 among themselves",
            "dataset": self.dataset.display().to_string(),
            "track_id": self.track_id,
            "vehicle_id": self.vehicle_id,
        })
    }

    /// How many distinct vehicles of `vehicles` the reference has.
    pub fn shared_vehicles(&self, vehicles: &BTreeSet<i64>) -> usize {
        let mine: BTreeSet<i64> = self.vehicle_id.iter().copied().collect();
        vehicles.intersection(&mine).count()
    }
}
