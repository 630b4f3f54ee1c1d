//! `mpcformer calibrate`'s pipelines: the calibration report (one case for K seeds in parallel
//! compared with NGSIM: its measured field and Table 7, the macro speed field, the speed over
//! time, per-lane densities and net gaps, written to OUT/calibration.csv, calibration.md,
//! speed_field.csv, speed_by_time.csv, lane_density.csv, case.csv, field.png and
//! speed_sixths.png), every case of the world ([`super::cases`]) and the parameter search
//! ([`super::search`]: Nelder-Mead over the world's `[search]` parameters, the best written to
//! the calibrated file).

use std::path::{Path, PathBuf};

use super::calibration::{
    compare, compare_fields, csv, field_csv, field_rows, lane_csv, lane_rows, markdown, mean_field, time_csv, time_rows, CalibrationError, FieldRow,
    NgsimMacro, Tables, Targets, SIXTH_KEYS,
};
use super::cases::{CaseFileError, CaseSummary, Cases, CASE_FILE};
use super::field::{sixth_centres_m, COARSE_CELL_M};
use super::plots::{diagram_png, sixths_png, ProfileLine};
use super::search::{search, search_dir, Evaluation, SearchError, SearchOutcome, SearchSettings};
use super::sim::{run_seeds, RunRequest, SimError, MACRO_CELL_S, MACRO_ROWS};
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
    #[error("loading the NGSIM macro field (the shipped summary, or the full field under $MPCFORMER_SHARED/ngsim: scripts/get_ngsim fetches it)")]
    MacroField(#[source] CalibrationError),
    #[error("{action} {file}")]
    Io { action: &'static str, file: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Pool(#[from] rayon::ThreadPoolBuildError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Search(#[from] SearchError),
    #[error("drawing a plot: {0}")]
    Drawing(String),
    #[error(transparent)]
    CaseFile(#[from] CaseFileError),
}

/// What both pipelines start from.
struct Setup {
    world: World,
    targets: Targets,
    case: CaseSpec,
    ngsim: NgsimMacro,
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
    let ngsim = NgsimMacro::load(&targets.macro_field, &crate::tools::shared_ngsim_dir()).map_err(CalibrateError::MacroField)?;
    std::fs::create_dir_all(&req.out).map_err(|source| CalibrateError::Io { action: "creating", file: req.out.clone(), source })?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(j) = req.jobs {
        pool = pool.num_threads(j.max(1));
    }
    let pool = pool.build()?;
    let seeds: Vec<u64> = (req.first_seed..req.first_seed + req.seeds).collect();
    Ok(Setup { world, targets, case, ngsim, pool, seeds })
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
    Ok(s.pool.install(|| search(&s.world, &s.targets, &s.ngsim, &settings, progress))?)
}

/// Runs the case of `req` (default: the world's calibration case) for its seeds and writes the
/// report (see the module docs). `progress` hears of the SUMO runs ([`Progress::Start`] with
/// their number, a [`Progress::Step`] per finished run, [`Progress::Done`]).
pub fn calibration_report(req: &CalibrateRequest, progress: &(dyn Fn(Progress) + Sync)) -> Result<CalibrationReport, CalibrateError> {
    let s = setup(req)?;
    report_case(&s, &s.case, req, progress)
}

/// Runs `case` for the seeds of `setup` and writes its report into `req.out` (created).
fn report_case(
    setup: &Setup,
    case: &CaseSpec,
    req: &CalibrateRequest,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CalibrationReport, CalibrateError> {
    let Setup { world, targets, ngsim, pool, seeds, .. } = setup;
    std::fs::create_dir_all(&req.out).map_err(|source| CalibrateError::Io { action: "creating", file: req.out.clone(), source })?;
    let template = RunRequest { flows: world.case_flows(case), case: case.clone(), seed: 0, duration_s: req.duration_s, speed_field: true };
    progress(Progress::Start { steps: seeds.len() as u64 });
    let runs_dir = req.out.join("runs");
    let done = || progress(Progress::Step);
    let runs = pool.install(|| run_seeds(world, &template, seeds, &runs_dir, req.keep_runs, &done))?;
    progress(Progress::Done);
    if !req.keep_runs {
        let _ = std::fs::remove_dir(&runs_dir);
    }
    let rows = compare(targets, &runs);
    let fields: Vec<_> = runs.iter().filter_map(|r| r.speed_field.as_ref()).collect();
    // Per-seed comparisons (one realisation against NGSIM's one) and the seed-mean field.
    let sim_field = mean_field(&fields);
    let (field_cmp, seed_rmse) = match &ngsim.speed {
        Some(fine) => {
            let per_seed: Vec<_> = fields.iter().map(|f| compare_fields(&mean_field(&[*f]), fine).cell_rmse_kmh).collect();
            (Some(compare_fields(&sim_field, fine)), Some(mean_sd(&per_seed)))
        }
        None => (None, None),
    };
    let first_seed_field = mean_field(&fields[..1]);
    let frows = field_rows(ngsim, &runs, targets);
    let trows = time_rows(ngsim, &runs);
    let lrows = lane_rows(targets, &runs);
    let summary = CaseSummary::of(case, &runs, &frows);
    let header = format!(
        "World `{}`, case `{}` (v/c {}), {} seeds, {} s measured after {} s warm-up. Targets: {}. {} Lane changes: {}. OD flows (veh/h): main->main {:.1}, main->off {:.1}, on->main {:.1}, on->off {:.1}; implied capacity {:.0} veh/h.",
        world.file.display(),
        case.name,
        case.vc,
        seeds.len(),
        req.duration_s,
        world.spec.warmup_s,
        targets.source,
        ngsim.origin,
        targets.lane_change_note,
        template.flows.main_main,
        template.flows.main_off,
        template.flows.on_main,
        template.flows.on_off,
        world.implied_capacity_vph()
    );
    write(&req.out.join("calibration.csv"), csv(&rows).as_bytes())?;
    write(&req.out.join("speed_field.csv"), field_csv(&frows).as_bytes())?;
    write(&req.out.join("speed_by_time.csv"), time_csv(&trows).as_bytes())?;
    write(&req.out.join("lane_density.csv"), lane_csv(&lrows).as_bytes())?;
    let tables = Tables { rows: &rows, runs: &runs, field: field_cmp.as_ref(), field_rows: &frows, time_rows: &trows, lane_rows: &lrows };
    let mut md = markdown(&tables, &header);
    let per_seed = match seed_rmse {
        Some((m, sd)) => format!("Per seed (one simulated realisation against NGSIM's one): cell RMSE {m:.2} ± {sd:.2} km/h. "),
        None => String::new(),
    };
    md.push_str(&format!(
        "\n{per_seed}`field.png` shows seed {}'s field. Ego region (freeway lanes from the ego's start, s = {} m, to the off-ramp's diverge, s = {:.1} m): space-mean speed {:.1} ± {:.1} km/h.\n",
        seeds[0],
        world.corridor.spec.ego_start.s_m,
        super::sim::off_ramp_diverge_s(&world.corridor).unwrap_or(f64::NAN),
        summary.ego_region_speed_kmh.0,
        summary.ego_region_speed_kmh.1
    ));
    let cols = first_seed_field.first().map_or(0, |r| r.len()).min(ngsim.cols());
    let (ngsim_picture, ngsim_title) = match &ngsim.speed {
        Some(fine) => (fine.clone(), "NGSIM US-101, 15 June 2005, 07:50-08:35"),
        None => (coarse_as_fine(ngsim, cols), "NGSIM US-101, 15 June 2005, 07:50-08:35 (100 m x 60 s cells: shipped summary)"),
    };
    diagram_png(
        &req.out.join("field.png"),
        &ngsim_picture,
        ngsim_title,
        &first_seed_field,
        &format!("Simulation, {} seed {}", case.name, seeds[0]),
        cols,
    )
    .map_err(CalibrateError::Drawing)?;
    let lines = [
        ngsim_sixths(&frows),
        ProfileLine { label: format!("simulation, {} (mean ± sd over {} seeds)", case.name, seeds.len()), points: summary.sixths.clone() },
    ];
    sixths_png(&req.out.join("speed_sixths.png"), "Speed by sixth of the study section", &lines).map_err(CalibrateError::Drawing)?;
    // Written last: its presence marks the case as done for `--all-cases`.
    write(&req.out.join("calibration.md"), md.as_bytes())?;
    write(&req.out.join(CASE_FILE), summary.csv().as_bytes())?;
    Ok(CalibrationReport { markdown: md })
}

/// NGSIM's coarse field (100 m x 60 s, from its summary) spread over the fine cells of its first
/// `cols` columns: the picture of `field.png` without the fine field.
fn coarse_as_fine(ngsim: &NgsimMacro, cols: usize) -> Vec<Vec<Option<f64>>> {
    let coarse = ngsim.summary.coarse(cols);
    let per_col = (super::field::COARSE_CELL_S / MACRO_CELL_S).round() as usize;
    (0..ngsim.summary.rows)
        .map(|r| {
            let k = ((r as f64 + 0.5) * super::sim::MACRO_CELL_M / COARSE_CELL_M) as usize;
            (0..cols).map(|c| coarse.get(k).and_then(|row| row.get(c / per_col)).copied().flatten()).collect()
        })
        .collect()
}

/// The label of NGSIM's line in `speed_sixths.png`.
const NGSIM_LINE: &str = "NGSIM US-101 (us101_macro)";

/// NGSIM's line of `speed_sixths.png` from the field rows.
fn ngsim_sixths(frows: &[FieldRow]) -> ProfileLine {
    let centres = sixth_centres_m(MACRO_ROWS);
    let points =
        SIXTH_KEYS.iter().zip(centres).map(|(key, x)| (x, frows.iter().find(|r| r.key == *key).map_or(f64::NAN, |r| r.ngsim), 0.0)).collect();
    ProfileLine { label: NGSIM_LINE.into(), points }
}

/// Runs every case of the world (each into OUT/<case>/, skipping a case whose report is complete)
/// and writes OUT/cases.csv, cases.md and speed_sixths.png ([`super::cases`]). `progress` hears of
/// each case's SUMO runs; `note` of each case started or skipped.
pub fn all_cases_report(req: &CalibrateRequest, progress: &(dyn Fn(Progress) + Sync), note: &dyn Fn(&str)) -> Result<String, CalibrateError> {
    let s = setup(req)?;
    let mut summaries = Vec::new();
    let n = s.world.spec.cases.len();
    for (i, case) in s.world.spec.cases.iter().enumerate() {
        let dir = req.out.join(&case.name);
        let done = [CASE_FILE, "calibration.md", "speed_field.csv"].iter().all(|f| dir.join(f).exists());
        if done {
            note(&format!("case {}/{n} `{}`: outputs exist in {}, skipped", i + 1, case.name, dir.display()));
        } else {
            note(&format!("case {}/{n} `{}`: {} seeds x {} s", i + 1, case.name, s.seeds.len(), req.duration_s));
            let case_req = CalibrateRequest { out: dir.clone(), case: Some(case.name.clone()), ..req.clone() };
            report_case(&s, case, &case_req, progress)?;
        }
        summaries.push(CaseSummary::read(&dir.join(CASE_FILE)).map_err(CalibrateError::CaseFile)?);
    }
    let cols = ((req.duration_s / MACRO_CELL_S).ceil() as usize).min(s.ngsim.cols());
    let ngsim = s.ngsim.summary.sixths_kmh(cols);
    let centres = sixth_centres_m(MACRO_ROWS);
    let ngsim = ProfileLine { label: NGSIM_LINE.into(), points: centres.iter().zip(ngsim).map(|(&x, v)| (x, v, 0.0)).collect() };
    let table = Cases { summaries, ngsim };
    write(&req.out.join("cases.csv"), table.csv().as_bytes())?;
    let md = table.markdown(&format!("World `{}`, {} seeds x {} s per case.", s.world.file.display(), s.seeds.len(), req.duration_s));
    write(&req.out.join("cases.md"), md.as_bytes())?;
    sixths_png(&req.out.join("speed_sixths.png"), "Speed by sixth of the study section, every case", &table.lines())
        .map_err(CalibrateError::Drawing)?;
    Ok(md)
}

/// What `mpcformer ngsim-summary` derived.
#[derive(Debug, Clone)]
pub struct SummaryOutcome {
    /// The summary file (the targets file's `[macro] summary_file`).
    pub file: PathBuf,
    /// The derived text.
    pub text: String,
    /// Whether the file on disk already held exactly this text (before writing, if written).
    pub up_to_date: bool,
    /// Lines of figures to print: the source files with their FNV-1a 64 hashes and the
    /// measures of the whole field.
    pub lines: Vec<String>,
}

/// Derives the summary of NGSIM's macro field under `shared_ngsim` (the fields the world's
/// targets file names) and writes it to the targets file's `summary_file` unless `check`.
pub fn ngsim_summary(world_file: &Path, shared_ngsim: &Path, check: bool) -> Result<SummaryOutcome, CalibrateError> {
    let world = World::load(world_file).map_err(|source| CalibrateError::World { file: world_file.to_path_buf(), source })?;
    let targets = Targets::load(&world.targets_file).map_err(CalibrateError::Targets)?;
    let spec = &targets.macro_field;
    let fields = super::calibration::NgsimFields::load(spec, shared_ngsim).map_err(CalibrateError::MacroField)?;
    let summary = fields.summary();
    let mut sources = Vec::new();
    for name in [spec.velocity_file.clone(), spec.flow_file(), spec.density_file()] {
        let file = shared_ngsim.join(&name);
        let bytes = std::fs::read(&file).map_err(|source| CalibrateError::Io { action: "reading", file: file.clone(), source })?;
        sources.push(format!("{name} ({} bytes, FNV-1a 64 {:016x})", bytes.len(), crate::tools::fnv1a64(&bytes)));
    }
    let cols = summary.columns.len();
    let comments = vec![
        format!("NGSIM US-101 macro field summary: per 5 s column (0..{cols}) of the {} x {cols} field of 20 ft x 5 s cells, the sums (m/s) and counts of the speed cells of each wave band (8 rows at each end), sixth and 100 m coarse row, the congested cells (< 40 km/h) and the sums over the rows of flow (veh/s) and density (veh/m).", summary.rows),
        format!("Derived by `mpcformer ngsim-summary` (src/traffic/field.rs, FieldSummary) from {}.", sources.join(", ")),
        "What calibrate compares with when $MPCFORMER_SHARED/ngsim/us101_macro is absent; rerun with the shared folder to regenerate, --check to compare.".to_string(),
    ];
    let text = summary.to_csv(&comments);
    let m = summary.measures(cols);
    let mut lines = sources.iter().map(|s| format!("source: {s}")).collect::<Vec<_>>();
    lines.push(format!(
        "field: {} rows x {cols} columns; mean cell speed {:.3} km/h, space-mean speed {:.3} km/h, congested share {:.4}, wave speed {:.2} km/h (correlation {:.3})",
        summary.rows,
        m.mean_speed_kmh,
        summary.space_mean_speed_kmh(cols),
        m.congested_share,
        m.wave_speed_kmh,
        m.wave_correlation
    ));
    lines.push(format!("speed by sixth (km/h): {}", m.sixths_kmh.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(" / ")));
    lines.push(format!("summary: {} bytes, FNV-1a 64 {:016x}", text.len(), crate::tools::fnv1a64(text.as_bytes())));
    let file = spec.summary_file.clone();
    let up_to_date = std::fs::read_to_string(&file).is_ok_and(|old| old == text);
    if !check && !up_to_date {
        write(&file, text.as_bytes())?;
    }
    Ok(SummaryOutcome { file, text, up_to_date, lines })
}

/// One sentence: which NGSIM macro field `calibrate` of `world_file` compares with (the full
/// field of the shared folder, or the shipped summary and what that leaves out).
pub fn ngsim_reference_note(world_file: &Path) -> Result<String, CalibrateError> {
    let world = World::load(world_file).map_err(|source| CalibrateError::World { file: world_file.to_path_buf(), source })?;
    let targets = Targets::load(&world.targets_file).map_err(CalibrateError::Targets)?;
    let velocity = crate::tools::shared_ngsim_dir().join(&targets.macro_field.velocity_file);
    Ok(if velocity.exists() {
        format!("NGSIM's macro field: the full field, {}", velocity.display())
    } else {
        format!(
            "NGSIM's macro field: {} is absent, so the shipped summary {}: {}",
            velocity.display(),
            targets.macro_field.summary_file.display(),
            super::calibration::WITHOUT_FULL_FIELD
        )
    })
}

/// Writes `bytes` to `file` atomically ([`crate::tools::write_atomic`]).
fn write(file: &Path, bytes: &[u8]) -> Result<(), CalibrateError> {
    crate::tools::write_atomic(file, bytes).map_err(|source| CalibrateError::Io { action: "writing", file: file.to_path_buf(), source })
}
