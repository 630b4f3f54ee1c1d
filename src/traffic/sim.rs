//! One measured SUMO run of the world (a plain SUMO process, no TraCI): writes the route and
//! detector files for a case and seed, runs SUMO, parses its outputs into [`RunMeasures`].

use std::path::{Path, PathBuf};

use super::measure::{parse_e1, parse_edge_data, parse_fcd, parse_lane_changes, parse_statistics, RunStatistics, Station};
use super::scenario::{CaseSpec, OdFlows, World};
use super::world_run::{RunPurpose, WorldRun, WorldRunError};
use crate::road::{CorridorLane, XmlError};
use crate::tools;

/// NGSIM's observation period (s): lane-change counts are normalised to it.
pub(crate) const NGSIM_PERIOD_S: f64 = 2700.0;
/// Space cell of the NGSIM macro fields: 20 ft (m).
pub(crate) const MACRO_CELL_M: f64 = 20.0 * 0.3048;
/// Time cell of the NGSIM macro fields (s).
pub(crate) const MACRO_CELL_S: f64 = 5.0;
/// Space cells of the NGSIM macro fields (upstream first).
pub(crate) const MACRO_ROWS: usize = 104;

/// A run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Tool(#[from] tools::ToolError),
    #[error(transparent)]
    Run(#[from] WorldRunError),
    #[error(transparent)]
    Xml(#[from] XmlError),
    #[error("cannot write {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("bad run request: {0}")]
    Request(String),
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunRequest {
    pub case: CaseSpec,
    /// OD flows (veh/h) for this run (normally `world.case_flows(&case)`).
    pub flows: OdFlows,
    pub seed: u64,
    /// Measured duration after the warm-up (s).
    pub duration_s: f64,
    /// Record FCD (1 s) over the study section for the speed field.
    pub speed_field: bool,
}

/// A space-time field of mean speeds over the study section (row = space cell from s = 0,
/// column = time cell from the end of the warm-up).
#[derive(Debug, Clone)]
pub struct SpeedField {
    pub rows: usize,
    pub cols: usize,
    pub cell_m: f64,
    pub cell_s: f64,
    sum: Vec<f64>,
    count: Vec<u32>,
}

impl SpeedField {
    pub fn new(rows: usize, cols: usize, cell_m: f64, cell_s: f64) -> Self {
        SpeedField { rows, cols, cell_m, cell_s, sum: vec![0.0; rows * cols], count: vec![0; rows * cols] }
    }

    /// Adds one speed sample (m/s) at (s from the section start, t from the window start).
    pub fn add(&mut self, s_m: f64, t_s: f64, speed: f64) {
        if s_m < 0.0 || t_s < 0.0 {
            return;
        }
        let (r, c) = ((s_m / self.cell_m) as usize, (t_s / self.cell_s) as usize);
        if r < self.rows && c < self.cols {
            self.sum[r * self.cols + c] += speed;
            self.count[r * self.cols + c] += 1;
        }
    }

    /// Mean speed of a cell (m/s), None if no vehicle was there.
    pub fn mean(&self, row: usize, col: usize) -> Option<f64> {
        let i = row * self.cols + col;
        (self.count[i] > 0).then(|| self.sum[i] / self.count[i] as f64)
    }
}

/// The measured figures of one run.
#[derive(Debug, Clone)]
pub struct RunMeasures {
    pub seed: u64,
    pub duration_s: f64,
    pub main_entrance_vph: f64,
    pub on_entrance_vph: f64,
    pub main_exit_vph: f64,
    pub off_exit_vph: f64,
    /// Space-mean speed over the study section (main and auxiliary lanes), km/h.
    pub avg_speed_kmh: f64,
    /// Mean density over the study section (veh/km, all lanes).
    pub density_vpkm: f64,
    /// Lane changes with their position in the study section during the window.
    pub lane_changes: usize,
    /// `lane_changes` scaled to NGSIM's 45 minutes.
    pub lane_changes_per_ngsim_period: f64,
    pub stats: RunStatistics,
    pub speed_field: Option<SpeedField>,
}

/// Runs SUMO for `req` in `dir` (created; its files stay for inspection) and measures.
pub fn run(world: &World, req: &RunRequest, dir: &Path) -> Result<RunMeasures, SimError> {
    if !(req.duration_s.is_finite() && req.duration_s > 0.0) {
        return Err(SimError::Request(format!("duration must be > 0 s, got {}", req.duration_s)));
    }
    std::fs::create_dir_all(dir).map_err(|source| SimError::Io { file: dir.to_path_buf(), source })?;
    let end = world.spec.warmup_s + req.duration_s;
    let run = WorldRun {
        world,
        case: &req.case,
        flows: req.flows,
        seed: req.seed,
        end_s: end,
        purpose: RunPurpose::Calibration { speed_field: req.speed_field },
    };
    run.prepare(dir)?.run_process()?;
    measure(world, req, dir)
}

/// Parses the outputs of a finished run in `dir`.
pub fn measure(world: &World, req: &RunRequest, dir: &Path) -> Result<RunMeasures, SimError> {
    let warmup = world.spec.warmup_s;
    let end = warmup + req.duration_s;
    let hours = req.duration_s / 3600.0;
    let mut counts = [0.0f64; 4];
    for iv in parse_e1(&dir.join("e1.xml"))? {
        if iv.begin_s + 1e-6 >= warmup && iv.end_s <= end + 1e-6 {
            if let Some(st) = Station::of_detector(&iv.id) {
                counts[st as usize] += iv.vehicles;
            }
        }
    }
    let (s0, s1) = world.corridor.study_section();
    let study: Vec<String> = world.corridor.main_edges_in(s0, s1).into_iter().map(|(e, _, _)| e).collect();
    let (mut dist, mut time, mut dens_len, mut len) = (0.0, 0.0, 0.0, 0.0);
    for r in parse_edge_data(&dir.join("edgedata.xml"))? {
        if study.contains(&r.edge) {
            dist += r.speed_mps * r.sampled_seconds;
            time += r.sampled_seconds;
            let l = world.corridor.network().edge(&r.edge).map_or(0.0, |e| e.lanes[0].length_m);
            dens_len += r.density_vpkm * l;
            len += l;
        }
    }
    let lane_changes = parse_lane_changes(&dir.join("lanechanges.xml"))?
        .into_iter()
        .filter(|c| c.time_s >= warmup && c.time_s < end)
        .filter(|c| world.corridor.s_of_lane_pos(&c.from_lane, c.pos_m).is_some_and(|s| s >= s0 && s <= s1))
        .count();
    let stats = parse_statistics(&dir.join("statistics.xml"))?;
    let speed_field = if req.speed_field {
        let cols = (req.duration_s / MACRO_CELL_S).ceil() as usize;
        let mut field = SpeedField::new(MACRO_ROWS, cols, MACRO_CELL_M, MACRO_CELL_S);
        let corridor = &world.corridor;
        let fcd = dir.join("fcd.xml");
        parse_fcd(&fcd, |v| {
            let on_freeway = corridor.corridor_lane_of(&v.lane).is_some_and(CorridorLane::is_freeway);
            if on_freeway && v.time_s < end {
                let (s, _) = corridor.frame.frenet_from_world([v.x, v.y]);
                field.add(s - s0, v.time_s - warmup, v.speed_mps);
            }
        })?;
        // The FCD is large and fully summarised by the field.
        let _ = std::fs::remove_file(&fcd);
        Some(field)
    } else {
        None
    };
    Ok(RunMeasures {
        seed: req.seed,
        duration_s: req.duration_s,
        main_entrance_vph: counts[Station::MainEntrance as usize] / hours,
        on_entrance_vph: counts[Station::OnRampEntrance as usize] / hours,
        main_exit_vph: counts[Station::MainExit as usize] / hours,
        off_exit_vph: counts[Station::OffRampExit as usize] / hours,
        avg_speed_kmh: if time > 0.0 { dist / time * 3.6 } else { f64::NAN },
        density_vpkm: if len > 0.0 { dens_len / len } else { 0.0 },
        lane_changes,
        lane_changes_per_ngsim_period: lane_changes as f64 * NGSIM_PERIOD_S / req.duration_s,
        stats,
        speed_field,
    })
}

/// Runs `template` once per seed of `seeds` in parallel (rayon's current pool; the template's
/// own seed is ignored), each in `runs_dir/seed_<n>`, calling `done` after each run. Run
/// directories are removed afterwards unless `keep` is set.
pub(crate) fn run_seeds(
    world: &World,
    template: &RunRequest,
    seeds: &[u64],
    runs_dir: &Path,
    keep: bool,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<RunMeasures>, SimError> {
    use rayon::prelude::*;
    let results: Vec<Result<RunMeasures, SimError>> = seeds
        .par_iter()
        .map(|&seed| {
            let dir = runs_dir.join(format!("seed_{seed}"));
            let req = RunRequest { seed, ..template.clone() };
            let registered = (!keep).then(|| crate::cleanup::register_dir(&dir));
            let r = run(world, &req, &dir);
            drop(registered);
            if r.is_ok() && !keep {
                let _ = std::fs::remove_dir_all(&dir);
            }
            done();
            r
        })
        .collect();
    results.into_iter().collect()
}
