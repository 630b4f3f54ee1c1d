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
/// The FCD period of calibration runs (s): each sample stands for this many vehicle-seconds.
pub(crate) const FCD_PERIOD_S: f64 = 1.0;
/// Net-gap samples are taken below this speed (km/h): congestion, as NGSIM's target.
pub(crate) const NET_GAP_BELOW_KMH: f64 = 40.0;
/// ... and above this speed (m/s): a standing vehicle's time gap is infinite (NGSIM's target
/// uses the same bound).
pub(crate) const NET_GAP_ABOVE_MPS: f64 = 0.5;
/// NGSIM's lanes as the per-lane density targets name them: 1..5 the main lanes from the left,
/// "678" the auxiliary lane and both ramps together.
pub const NGSIM_LANES: [&str; 6] = ["1", "2", "3", "4", "5", "678"];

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
    /// Record FCD (1 s, [`super::world_run::fcd_edges`]) for the speed field and [`FcdMeasures`].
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

    /// Edie's flow (veh/s) and density (veh/m) of a cell from its samples, each standing for
    /// `sample_s` vehicle-seconds: distance travelled and time spent over the cell's area.
    pub fn flow_density(&self, row: usize, col: usize, sample_s: f64) -> (f64, f64) {
        let i = row * self.cols + col;
        let area = self.cell_m * self.cell_s;
        (self.sum[i] * sample_s / area, self.count[i] as f64 * sample_s / area)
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
    /// The FCD measures (with `speed_field`; NaN without).
    pub fcd: FcdMeasures,
}

/// What a calibration run's FCD (1 s) gives besides the speed field.
#[derive(Debug, Clone)]
pub struct FcdMeasures {
    /// Median net time gap in congestion (s): over samples on freeway lanes in the study section
    /// between [`NET_GAP_ABOVE_MPS`] and [`NET_GAP_BELOW_KMH`] with a leader, bumper-to-bumper
    /// gap / own speed; NaN without samples.
    pub net_gap_congested_median_s: f64,
    /// Samples behind the median.
    pub net_gap_samples: usize,
    /// Mean density per NGSIM lane ([`NGSIM_LANES`] order), veh/km of section length:
    /// vehicle-seconds in the section (s = 0..640 m) / (duration x section length).
    pub lane_density_vpkm: [f64; 6],
    /// Space-mean speed (km/h, the mean of the 1 s samples) on freeway lanes from the ego's start
    /// (`corridor.toml` `[ego_start] s_m`) to where the off-ramp diverges.
    pub ego_region_speed_kmh: f64,
}

impl FcdMeasures {
    fn none() -> Self {
        FcdMeasures { net_gap_congested_median_s: f64::NAN, net_gap_samples: 0, lane_density_vpkm: [f64::NAN; 6], ego_region_speed_kmh: f64::NAN }
    }
}

/// The NGSIM lane ([`NGSIM_LANES`] index) of a corridor lane: main lane k (0 = rightmost) of
/// `main_lanes` is NGSIM lane `main_lanes - k`; the auxiliary lane and the ramps are "678".
pub(crate) fn ngsim_lane_index(lane: CorridorLane, main_lanes: usize) -> Option<usize> {
    match lane {
        CorridorLane::Main(k) if (k as usize) < main_lanes && main_lanes <= 5 => Some(main_lanes - 1 - k as usize),
        CorridorLane::Main(_) => None,
        CorridorLane::Aux | CorridorLane::OnRamp | CorridorLane::OffRamp => Some(5),
    }
}

/// s where the off-ramp diverges from the freeway (m): the start of the off-ramp's lane chain.
pub(crate) fn off_ramp_diverge_s(corridor: &crate::road::Corridor) -> Option<f64> {
    corridor.lane_range(CorridorLane::OffRamp).map(|(a, _)| a)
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
    let (speed_field, fcd) = if req.speed_field {
        let (field, fcd) = measure_fcd(world, req, &dir.join("fcd.xml"))?;
        (Some(field), fcd)
    } else {
        (None, FcdMeasures::none())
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
        fcd,
    })
}

/// One pass over a calibration run's FCD (removed afterwards: it is large and fully summarised):
/// the speed field of the study section and the [`FcdMeasures`].
fn measure_fcd(world: &World, req: &RunRequest, fcd: &Path) -> Result<(SpeedField, FcdMeasures), SimError> {
    let warmup = world.spec.warmup_s;
    let end = warmup + req.duration_s;
    let corridor = &world.corridor;
    let (s0, s1) = corridor.study_section();
    let (ego_from, ego_to) = (corridor.spec.ego_start.s_m, off_ramp_diverge_s(corridor).unwrap_or(s1));
    let cols = (req.duration_s / MACRO_CELL_S).ceil() as usize;
    let mut field = SpeedField::new(MACRO_ROWS, cols, MACRO_CELL_M, MACRO_CELL_S);
    let mut gaps: Vec<f64> = Vec::new();
    let mut lane_seconds = [0.0f64; 6];
    let (mut ego_sum, mut ego_n) = (0.0, 0usize);
    let main_lanes = corridor.spec.main_lanes;
    parse_fcd(fcd, |v| {
        if v.time_s < warmup || v.time_s >= end {
            return;
        }
        let Some(lane) = corridor.corridor_lane_of(&v.lane) else { return };
        let (s, _) = corridor.frame.frenet_from_world([v.x, v.y]);
        let in_section = s >= s0 && s < s1;
        if in_section {
            if let Some(i) = ngsim_lane_index(lane, main_lanes) {
                lane_seconds[i] += FCD_PERIOD_S;
            }
        }
        if !lane.is_freeway() {
            return;
        }
        field.add(s - s0, v.time_s - warmup, v.speed_mps);
        if in_section && v.speed_mps > NET_GAP_ABOVE_MPS && v.speed_mps * 3.6 < NET_GAP_BELOW_KMH {
            if let Some(gap) = v.leader_gap_m {
                gaps.push(gap / v.speed_mps);
            }
        }
        if s >= ego_from && s < ego_to {
            ego_sum += v.speed_mps;
            ego_n += 1;
        }
    })?;
    let _ = std::fs::remove_file(fcd);
    let km_seconds = (s1 - s0) / 1000.0 * req.duration_s;
    let fcd = FcdMeasures {
        net_gap_samples: gaps.len(),
        net_gap_congested_median_s: crate::metrics::stats::median(&gaps),
        lane_density_vpkm: lane_seconds.map(|vs| vs / km_seconds),
        ego_region_speed_kmh: if ego_n > 0 { ego_sum / ego_n as f64 * 3.6 } else { f64::NAN },
    };
    Ok((field, fcd))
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
