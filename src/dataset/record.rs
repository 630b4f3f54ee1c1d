//! `mpcformer record`'s pipeline: trajectories of the calibrated US-101 world from SUMO (cases x
//! seeds, in parallel), an NGSIM file or the complete NGSIM scenes, cut into sliding windows with
//! the scene builder and written as the dataset directory of models/README.md section 1.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde_json::{json, Map};

use super::scenes::{read_scenes, vehicle_id_of_track};
use super::split::TimeBlocks;
use super::sumo::{record_run, RecordRequest};
use super::{ngsim, windows, write_dataset, DatasetError, Recording, Sample, WindowSettings};
use crate::scene::TH;
use crate::tools::Progress;
use crate::traffic::scenario::{safe_name, SAFE_NAME_RULE};
use crate::traffic::{World, WorldError};

/// What to record (the arguments of `mpcformer record`).
#[derive(Debug, Clone)]
pub struct DatasetRequest {
    /// Output dataset directory.
    pub out: PathBuf,
    /// World scenario file.
    pub world: PathBuf,
    /// Cases to record (SUMO).
    pub cases: Vec<String>,
    /// Seeds per case; seeds are `first_seed..first_seed + seeds`.
    pub seeds: u64,
    pub first_seed: u64,
    /// Recorded time per run after the warm-up (s, > 0).
    pub duration_s: f64,
    /// Warm-up before recording (s; `None`: the world's `warmup_s`).
    pub warmup_s: Option<f64>,
    /// Future steps N of 0.2 s (1..=25).
    pub horizon: usize,
    /// Interval between samples of one ego (s).
    pub sample_every_s: f64,
    /// Read this NGSIM trajectory file instead of running SUMO (source "ngsim").
    pub ngsim: Option<PathBuf>,
    /// With `ngsim`: read at most this many rows.
    pub ngsim_rows: Option<usize>,
    /// Read the complete NGSIM scenes of this folder (`scenes.csv`, `tracks.csv`) instead of
    /// running SUMO (source "ngsim-scenes"; track id = the ego's Vehicle_ID).
    pub ngsim_scenes: Option<PathBuf>,
    /// Egos need this many of the most recent history rows observed (1..=20; `None`: 20, the
    /// full 3.8 s, or 16, 3 s, for `ngsim_scenes`, whose scenes mostly last 8 s).
    pub min_history_steps: Option<usize>,
    /// Parallel SUMO processes (`None`: the number of CPUs).
    pub jobs: Option<usize>,
    /// Keep each run's SUMO files (routes, fcd.xml) under OUT/runs.
    pub keep_runs: bool,
}

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetSummary {
    pub samples: usize,
    /// Distinct ego track ids.
    pub tracks: usize,
    /// The manifest's `source` ("sumo-fcd", "ngsim" or "ngsim-scenes").
    pub source: &'static str,
}

/// A recording could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A request field out of range (named by its command-line flag).
    #[error("{0}")]
    Request(String),
    #[error("loading {file}")]
    World { file: PathBuf, source: WorldError },
    #[error(transparent)]
    Case(WorldError),
    #[error("case name `{0}` cannot name a folder: {SAFE_NAME_RULE}")]
    UnsafeName(String),
    #[error("creating {0}")]
    RunsDir(PathBuf, #[source] std::io::Error),
    #[error("creating the run folder {0} (it must not exist yet)")]
    RunDir(PathBuf, #[source] std::io::Error),
    #[error("recording {case} seed {seed}")]
    Run { case: String, seed: u64, source: DatasetError },
    #[error("no samples: no ego had the required history and a {0}-step future in the study section")]
    NoSamples(usize),
    #[error(transparent)]
    Pool(#[from] rayon::ThreadPoolBuildError),
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// A run folder this process created: removed when dropped (success, error or panic) unless kept.
struct RunDir {
    path: PathBuf,
    keep: bool,
    /// Removed on an interrupt too (unless kept).
    _registered: Option<crate::cleanup::Registered>,
}

impl RunDir {
    /// Creates `path`, which must not exist: a folder that was there before is never ours to delete.
    fn create(path: PathBuf, keep: bool) -> Result<Self, RecordError> {
        std::fs::create_dir(&path).map_err(|e| RecordError::RunDir(path.clone(), e))?;
        let _registered = (!keep).then(|| crate::cleanup::register_dir(&path));
        Ok(Self { path, keep, _registered })
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Records the dataset of `req` into `req.out`. With SUMO, `progress` hears of the runs
/// ([`Progress::Start`] with their number, a [`Progress::Step`] per finished run,
/// [`Progress::Done`]); an NGSIM file or the scenes are read without progress.
pub fn record_dataset(req: &DatasetRequest, progress: &(dyn Fn(Progress) + Sync)) -> Result<DatasetSummary, RecordError> {
    if !(1..=25).contains(&req.horizon) {
        return Err(RecordError::Request(format!("--horizon must be in 1..=25, got {}", req.horizon)));
    }
    if !(req.duration_s.is_finite() && req.duration_s > 0.0) {
        return Err(RecordError::Request(format!("--duration-s must be > 0, got {}", req.duration_s)));
    }
    if req.ngsim.is_some() && req.ngsim_scenes.is_some() {
        return Err(RecordError::Request("--ngsim and --ngsim-scenes: give one source".into()));
    }
    let min_history_steps = req.min_history_steps.unwrap_or(if req.ngsim_scenes.is_some() { 16 } else { TH });
    if !(1..=TH).contains(&min_history_steps) {
        return Err(RecordError::Request(format!("--min-history-steps must be in 1..={TH}, got {min_history_steps}")));
    }
    let world = World::load(&req.world).map_err(|source| RecordError::World { file: req.world.clone(), source })?;
    let settings = WindowSettings { horizon_steps: req.horizon, sample_every_s: req.sample_every_s, min_history_steps, ..WindowSettings::default() };
    let mut extra = Map::new();
    extra.insert("min_history_steps".into(), json!(min_history_steps));
    let (samples, source) = if let Some(file) = &req.ngsim {
        let rows = ngsim::read_rows(file, req.ngsim_rows)?;
        let rec = ngsim::recording(&rows, &file.display().to_string());
        let ids = rec.vehicle_ids();
        let samples = windows(&world.corridor, &rec, &settings, &|id| ids.iter().position(|x| x == id).map_or(-1, |p| p as i64));
        extra.insert("ngsim_file".into(), json!(file.display().to_string()));
        extra.insert("ngsim_rows".into(), json!(rows.len()));
        // The Vehicle_ID of each track id (the index of `ids`): what a split by vehicle reads.
        let vehicle_ids: Vec<i64> = ids.iter().map(|t| vehicle_id_of_track(t).unwrap_or(-1)).collect();
        extra.insert("ngsim_track_vehicle_id".into(), json!(vehicle_ids));
        (samples, "ngsim")
    } else if let Some(dir) = &req.ngsim_scenes {
        (record_scenes(dir, &world, &settings, &mut extra)?, "ngsim-scenes")
    } else {
        (record_sumo(req, &world, &settings, &mut extra, progress)?, "sumo-fcd")
    };
    if samples.is_empty() {
        return Err(RecordError::NoSamples(req.horizon));
    }
    extra.insert("sample_every_s".into(), json!(req.sample_every_s));
    let ngsim_source = source != "sumo-fcd";
    let mut extra_arrays = Map::new();
    extra_arrays.insert("length_m".into(), json!("float32 [S,7], vehicle length per slot (m), 0 for empty slots"));
    if ngsim_source {
        extra_arrays.insert("slot_vehicle_id".into(), json!("int64 [S,7], the NGSIM Vehicle_ID in each slot, -1 for empty slots"));
        extra_arrays.insert("time_ms".into(), json!("int64 [S], the current time t of each sample on NGSIM's clock (Global_Time, ms)"));
        // Both NGSIM sources are split by the same blocks of NGSIM's clock (src/dataset/split.rs).
        extra.insert("split_rule".into(), TimeBlocks::ngsim(req.horizon).to_json());
    }
    extra.insert("extra_arrays".into(), json!(extra_arrays));
    write_dataset(&req.out, &samples, req.horizon, source, &extra)?;
    if ngsim_source {
        // Which vehicles the errors are measured on (the neighbours), e.g. to see which a split
        // by ego leaves in training.
        let ids: Vec<i64> =
            samples.iter().flat_map(|s| s.slot_ids.iter().map(|id| id.as_deref().and_then(vehicle_id_of_track).unwrap_or(-1))).collect();
        let file = req.out.join("slot_vehicle_id.npy");
        super::npy::write_i64(&file, &[samples.len(), crate::dynamics::N_VEH], &ids).map_err(DatasetError::from)?;
        let times: Vec<i64> = samples.iter().map(|s| (s.time_s * 1000.0).round() as i64).collect();
        super::npy::write_i64(&req.out.join("time_ms.npy"), &[samples.len()], &times).map_err(DatasetError::from)?;
    }
    let tracks: BTreeSet<i64> = samples.iter().map(|s| s.track_id).collect();
    Ok(DatasetSummary { samples: samples.len(), tracks: tracks.len(), source })
}

/// The windows of every anchored scene of `dir` (track id = the ego's Vehicle_ID) and their
/// manifest entries in `extra`.
fn record_scenes(
    dir: &Path,
    world: &World,
    settings: &WindowSettings,
    extra: &mut Map<String, serde_json::Value>,
) -> Result<Vec<Sample>, RecordError> {
    let scenes = read_scenes(dir)?;
    let mut samples = Vec::new();
    let mut listed = Vec::new();
    for scene in &scenes.scenes {
        let rec = scene.recording();
        let s = windows(&world.corridor, &rec, settings, &|id| vehicle_id_of_track(id).unwrap_or(-1));
        let ids = rec.vehicle_ids();
        let egos: BTreeSet<i64> = s.iter().map(|x| x.track_id).collect();
        listed.push(json!({"scene": scene.name, "frames": rec.frames.len(), "vehicles": ids.len(), "samples": s.len(), "egos": egos.len()}));
        samples.extend(s);
    }
    extra.insert("ngsim_scenes_dir".into(), json!(dir.display().to_string()));
    extra.insert("track_id".into(), json!("the ego's NGSIM Vehicle_ID"));
    extra.insert("scenes".into(), json!(listed));
    extra.insert("scenes_left_out".into(), json!({"not anchored (no NGSIM local metres)": scenes.left_out}));
    Ok(samples)
}

/// The SUMO runs of `req` in parallel, their samples in job order, and their manifest entries in `extra`.
fn record_sumo(
    req: &DatasetRequest,
    world: &World,
    settings: &WindowSettings,
    extra: &mut Map<String, serde_json::Value>,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Vec<Sample>, RecordError> {
    let warmup_s = req.warmup_s.unwrap_or(world.spec.warmup_s);
    let mut jobs = Vec::new();
    for name in &req.cases {
        let case = world.case(name).map_err(RecordError::Case)?.clone();
        for seed in req.first_seed..req.first_seed + req.seeds {
            jobs.push(RecordRequest { case: case.clone(), seed, duration_s: req.duration_s, warmup_s, s_window_m: (-250.0, 900.0) });
        }
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(req.jobs.unwrap_or(0)).build()?;
    progress(Progress::Start { steps: jobs.len() as u64 });
    // Run folders live in OUT/runs, named from validated case names; only folders this run
    // created are removed.
    let runs_dir = req.out.join("runs");
    let created_runs_dir = !runs_dir.exists();
    std::fs::create_dir_all(&runs_dir).map_err(|e| RecordError::RunsDir(runs_dir.clone(), e))?;
    let results: Vec<Result<(Recording, Vec<Sample>), RecordError>> = pool
        .install(|| jobs.par_iter().enumerate().map(|(r, job)| record_one(world, job, r, &runs_dir, req.keep_runs, settings, progress)).collect());
    progress(Progress::Done);
    if created_runs_dir {
        // Only if empty: kept runs stay.
        let _ = std::fs::remove_dir(&runs_dir);
    }
    let mut samples = Vec::new();
    let mut runs = Vec::new();
    for (job, res) in jobs.iter().zip(results) {
        let (rec, s) = res?;
        runs.push(
            json!({"case": job.case.name, "seed": job.seed, "frames": rec.frames.len(), "vehicles": rec.vehicle_ids().len(), "samples": s.len()}),
        );
        samples.extend(s);
    }
    extra.insert("world".into(), json!(world.file.display().to_string()));
    extra.insert("duration_s".into(), json!(req.duration_s));
    extra.insert("warmup_s".into(), json!(warmup_s));
    extra.insert("lane_change_duration_s".into(), json!(world.spec.lane_change_duration_s));
    extra.insert("runs".into(), json!(runs));
    Ok(samples)
}

/// Run `r` of the job list in its own folder under `runs_dir`, and its windows.
fn record_one(
    world: &World,
    job: &RecordRequest,
    r: usize,
    runs_dir: &Path,
    keep: bool,
    settings: &WindowSettings,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(Recording, Vec<Sample>), RecordError> {
    if !safe_name(&job.case.name) {
        return Err(RecordError::UnsafeName(job.case.name.clone()));
    }
    let dir = RunDir::create(runs_dir.join(format!("{}_seed{}", job.case.name, job.seed)), keep)?;
    let rec = record_run(world, job, &dir.path, keep).map_err(|source| RecordError::Run { case: job.case.name.clone(), seed: job.seed, source })?;
    drop(dir);
    let ids = rec.vehicle_ids();
    // Track ids: run index * 1e6 + the enumeration of the run's vehicles.
    let offset = r as i64 * 1_000_000;
    let samples = windows(&world.corridor, &rec, settings, &|id| offset + ids.iter().position(|x| x == id).map_or(999_999, |p| p as i64));
    progress(Progress::Step);
    Ok((rec, samples))
}
