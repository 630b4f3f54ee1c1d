//! Datasets for the socially-aware encoder-decoder (models/README.md section 1): trajectory
//! sources (SUMO FCD runs of the calibrated world, NGSIM files) -> [`windows::Recording`]s ->
//! sliding-window [`windows::Sample`]s built with the one scene builder -> the dataset directory
//! (`manifest.json` + `.npy`) that `scripts/model/train.py` reads.
//!
//! - [`sumo`]: record a case and seed from SUMO (FCD every 0.1 s), convert to corridor Frenet.
//! - [`ngsim`]: the standard 18-column NGSIM file and the shared metric subset.
//! - [`scenes`]: the complete local NGSIM scenes (`us101_scenes`), one recording per scene.
//! - [`windows`](mod@windows): 4 s history / N-step future windows, neighbour slots, control recovery.
//! - [`store`]: write and read the dataset directory; [`npy`]: the `.npy` format.
//! - [`split`]: the 70/10/20 split by track id, or by NGSIM vehicle after a reference dataset
//!   (the scenes after the subset), computed exactly as the Python side does.
//! - [`record`]: `mpcformer record`'s pipeline, from the world's cases (or an NGSIM file) to a
//!   dataset directory.

pub mod ngsim;
pub mod npy;
pub mod record;
pub mod scenes;
pub mod split;
pub mod store;
pub mod sumo;
pub mod windows;

pub use store::{write_dataset, Dataset};
pub use windows::{recover_ego_controls, windows, Frame, Recording, Sample, WindowSettings};

use std::path::PathBuf;

/// A dataset source or directory that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("{file}:{line}: {message}")]
    Parse { file: PathBuf, line: usize, message: String },
    #[error("{file}: {message}")]
    Format { file: PathBuf, message: String },
    #[error(transparent)]
    Npy(#[from] npy::NpyError),
    #[error(transparent)]
    Xml(Box<crate::road::XmlError>),
    #[error("{0}")]
    Sumo(String),
    #[error("invalid dataset: {what}")]
    Invalid { what: String },
}

impl From<crate::road::XmlError> for DatasetError {
    fn from(e: crate::road::XmlError) -> Self {
        DatasetError::Xml(Box::new(e))
    }
}
