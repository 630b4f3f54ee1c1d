//! `mpcformer calibrate`'s pipelines: the calibration report (the world's calibration case for
//! K seeds in parallel compared with NGSIM: Table 7 and the macro speed field, written to
//! OUT/calibration.csv, calibration.md, speed_field.csv and field.png) and the parameter search
//! ([`super::search`]: Nelder-Mead over the world's `[search]` parameters, the best written to
//! the calibrated file).

use std::path::{Path, PathBuf};

use super::calibration::{compare, compare_fields, csv, field_csv, field_rows, load_matrix, markdown, mean_field, CalibrationError, Targets};
use super::field::{as_field, diagram_png};
use super::search::{search, search_dir, Evaluation, SearchError, SearchOutcome, SearchSettings};
use super::sim::{run_seeds, RunRequest, SimError};
use super::{CaseSpec, World, WorldError};
use crate::metrics::stats::mean_sd;
use crate::tools::Progress;

/// What to calibrate (the arguments of `mpcformer calibrate`).
#[derive(Debug, Clone)]
pub struct CalibrateRequest {
    /// World scenario file.
    pub world: PathBuf,
    /// Output folder (calibration.csv, calibration.md, speed_field.csv, field.png; search/ for the search).
    pub out: PathBuf,
    /// Number of seeds (K, at least 1), run in parallel.
    pub seeds: u64,
    /// First seed; seeds are first..first+K.
    pub first_seed: u64,
    /// Measured duration per run after the warm-up (s, > 0).
    pub duration_s: f64,
    /// Case to run (`None`: the world's calibration_case).
    pub case: Option<String>,
    /// Parallel SUMO processes (`None`: the number of CPUs).
    pub jobs: Option<usize>,
    /// Keep each run's SUMO files under OUT/runs.
    pub keep_runs: bool,
}

/// The calibration report, as written.
#[derive(Debug, Clone)]
pub struct CalibrationReport {
    /// The text of `calibration.md`.
    pub markdown: String,
}

/// A calibration could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// A request field out of range (named by its command-line flag).
    #[error("{0}")]
    Request(String),
    #[error("loading the world {file}")]
    World { file: PathBuf, source: WorldError },
    #[error("loading the calibration targets")]
    Targets(#[source] CalibrationError),
    #[error(transparent)]
    Case(WorldError),
    #[error("loading the NGSIM macro field (set MPCFORMER_SHARED to the folder holding ngsim/)")]
    MacroField(#[source] CalibrationError),
    #[error("{action} {file}")]
    Io { action: &'static str, file: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Pool(#[from] rayon::ThreadPoolBuildError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Search(#[from] SearchError),
    #[error("drawing field.png: {0}")]
    Drawing(String),
}

/// What both pipelines start from.
struct Setup {
    world: World,
    targets: Targets,
    case: CaseSpec,
    ngsim_field: Vec<Vec<f64>>,
    pool: rayon::ThreadPool,
    seeds: Vec<u64>,
}

/// Checks `req`, loads the world, its targets and the NGSIM macro field, and creates the output folder.
fn setup(req: &CalibrateRequest) -> Result<Setup, CalibrateError> {
    if req.seeds == 0 {
        return Err(CalibrateError::Request("--seeds must be at least 1".into()));
    }
    if !(req.duration_s.is_finite() && req.duration_s > 0.0) {
        return Err(CalibrateError::Request(format!("--duration-s must be > 0, got {}", req.duration_s)));
    }
    let world = World::load(&req.world).map_err(|source| CalibrateError::World { file: req.world.clone(), source })?;
    let targets = Targets::load(&world.targets_file).map_err(CalibrateError::Targets)?;
    let case_name = req.case.clone().unwrap_or_else(|| world.spec.calibration_case.clone());
    let case = world.case(&case_name).map_err(CalibrateError::Case)?.clone();
    let macro_file = crate::tools::shared_ngsim_dir().join(&targets.macro_field.velocity_file);
    let ngsim_field = load_matrix(&macro_file, targets.macro_field.to_mps).map_err(CalibrateError::MacroField)?;
    std::fs::create_dir_all(&req.out).map_err(|source| CalibrateError::Io { action: "creating", file: req.out.clone(), source })?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(j) = req.jobs {
        pool = pool.num_threads(j.max(1));
    }
    let pool = pool.build()?;
    let seeds: Vec<u64> = (req.first_seed..req.first_seed + req.seeds).collect();
    Ok(Setup { world, targets, case, ngsim_field, pool, seeds })
}

/// Tunes the world's `[search]` parameters (resumable from OUT/search/evaluations.jsonl) for at
/// most `max_iters` Nelder-Mead iterations and writes the best to the world's calibrated file;
/// `command` is recorded in its provenance. `progress` hears of each evaluation (`true`:
/// replayed from the log).
pub fn calibration_search(
    req: &CalibrateRequest,
    max_iters: u64,
    command: String,
    progress: &(dyn Fn(&Evaluation, bool) + Sync),
) -> Result<SearchOutcome, CalibrateError> {
    let s = setup(req)?;
    let settings = SearchSettings { seeds: s.seeds.clone(), duration_s: req.duration_s, max_iters, out_dir: search_dir(&req.out), command };
    Ok(s.pool.install(|| search(&s.world, &s.targets, &s.ngsim_field, &settings, progress))?)
}

/// Runs the calibration case of `req` for its seeds and writes the report (see the module
/// docs). `progress` hears of the SUMO runs ([`Progress::Start`] with their number, a
/// [`Progress::Step`] per finished run, [`Progress::Done`]).
pub fn calibration_report(req: &CalibrateRequest, progress: &(dyn Fn(Progress) + Sync)) -> Result<CalibrationReport, CalibrateError> {
    let Setup { world, targets, case, ngsim_field, pool, seeds } = setup(req)?;
    let template = RunRequest { flows: world.case_flows(&case), case: case.clone(), seed: 0, duration_s: req.duration_s, speed_field: true };
    progress(Progress::Start { steps: seeds.len() as u64 });
    let runs_dir = req.out.join("runs");
    let done = || progress(Progress::Step);
    let runs = pool.install(|| run_seeds(&world, &template, &seeds, &runs_dir, req.keep_runs, &done))?;
    progress(Progress::Done);
    if !req.keep_runs {
        let _ = std::fs::remove_dir(&runs_dir);
    }
    let rows = compare(&targets, &runs);
    let fields: Vec<_> = runs.iter().filter_map(|r| r.speed_field.as_ref()).collect();
    // Per-seed comparisons (one realisation against NGSIM's one) and the seed-mean field.
    let per_seed: Vec<_> = fields.iter().map(|f| compare_fields(&mean_field(&[*f]), &ngsim_field)).collect();
    let (seed_rmse, seed_rmse_sd) = mean_sd(&per_seed.iter().map(|c| c.cell_rmse_kmh).collect::<Vec<_>>());
    let sim_field = mean_field(&fields);
    let field_cmp = compare_fields(&sim_field, &ngsim_field);
    let first_seed_field = mean_field(&fields[..1]);
    let frows = field_rows(&ngsim_field, &fields);
    let header = format!(
        "World `{}`, case `{}` (v/c {}), {} seeds, {} s measured after {} s warm-up. Targets: {}. Lane changes: {}. OD flows (veh/h): main->main {:.1}, main->off {:.1}, on->main {:.1}, on->off {:.1}; implied capacity {:.0} veh/h.",
        world.file.display(),
        case.name,
        case.vc,
        seeds.len(),
        req.duration_s,
        world.spec.warmup_s,
        targets.source,
        targets.lane_change_note,
        template.flows.main_main,
        template.flows.main_off,
        template.flows.on_main,
        template.flows.on_off,
        world.implied_capacity_vph()
    );
    write(&req.out.join("calibration.csv"), csv(&rows).as_bytes())?;
    write(&req.out.join("speed_field.csv"), field_csv(&frows).as_bytes())?;
    let mut md = markdown(&rows, &runs, Some(&field_cmp), &frows, &header);
    md.push_str(&format!(
        "Per seed (one simulated realisation against NGSIM's one): cell RMSE {seed_rmse:.2} ± {seed_rmse_sd:.2} km/h. `field.png` shows seed {}'s field.\n",
        seeds[0]
    ));
    write(&req.out.join("calibration.md"), md.as_bytes())?;
    diagram_png(
        &req.out.join("field.png"),
        &as_field(&ngsim_field),
        "NGSIM US-101, 15 June 2005, 07:50-08:35",
        &first_seed_field,
        &format!("Simulation, {} seed {}", case.name, seeds[0]),
        field_cmp.cols,
    )
    .map_err(CalibrateError::Drawing)?;
    Ok(CalibrationReport { markdown: md })
}

/// Writes `bytes` to `file` atomically ([`crate::tools::write_atomic`]).
fn write(file: &Path, bytes: &[u8]) -> Result<(), CalibrateError> {
    crate::tools::write_atomic(file, bytes).map_err(|source| CalibrateError::Io { action: "writing", file: file.to_path_buf(), source })
}
