//! One builder of a SUMO run of the world, used by every run: calibration runs, recordings
//! and closed-loop episodes. It writes the route file and the downstream boundary and
//! assembles the command line, so the three see the same traffic by construction; where they
//! must differ, the difference is a [`RunPurpose`] with its reason (outputs, how the run ends,
//! the boundary's clock, whether SUMO's warnings are kept), never a flag written at a call site.
//!
//! The downstream boundary is a variable speed sign whose speed follows the measured series over
//! time (a bottleneck whose queue enters the study section from its downstream end).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::demand::{case_types, departures, od_routes, route_file_xml, DemandError, SampledType};
use super::scenario::{CaseSpec, OdFlows, World};
use crate::rng::Rng;
use crate::tools;

/// What a run is for: the one thing that may make two runs' command lines differ.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RunPurpose {
    /// `mpcformer calibrate`: a plain process to `end_s` with detector, edge, lane-change and
    /// statistics outputs (and, with `speed_field`, FCD every second with the leader gap on the
    /// edges of [`fcd_edges`]: the speed field, lane densities, net gaps, the ego region);
    /// SUMO's warnings are kept, in the run folder's `sumo.log`, for whoever inspects a run.
    Calibration { speed_field: bool },
    /// `mpcformer record`: a plain process to `end_s` with FCD every step from `fcd_begin_s`
    /// (the history before the first window); warnings off, as in episodes.
    Recording { fcd_begin_s: f64 },
    /// A closed-loop episode, stepped over TraCI (no `--end`). Its boundary runs on a stretch of
    /// the measured series drawn from the seed ([`BoundaryClock::Episode`]), so episodes meet
    /// the whole morning; `lateral_resolution_m` > 0 turns on SUMO's sublane model (the
    /// scenario loader refuses it with LC2013 drivers).
    Episode { lateral_resolution_m: f64 },
}

/// The options every run of the world gets, whatever its purpose. None of them changes the
/// traffic beyond what the world file says:
/// - the step log and duration log off (console noise);
/// - collisions are physical contact (gap < 0, `mingap-factor 0`, junctions checked) and only
///   warned about: detection, never a change to the traffic;
/// - teleports after 300 s of standstill (SUMO's default, stated so that it is one value);
/// - no schema validation of our own network, route and state files (Xerces loading the XSDs
///   took about a fifth of an episode reset; README "Environment speed");
/// - eager insertion: every waiting vehicle is tried on its own, so a queue of background
///   vehicles waiting at the corridor's entrance (an oversaturated case) does not also hold
///   back a vehicle departing further along the same edge (the closed-loop ego, s = -150 m).
pub(crate) const COMMON_ARGS: [&str; 20] = [
    "--no-step-log",
    "true",
    "--duration-log.disable",
    "true",
    "--collision.action",
    "warn",
    "--collision.check-junctions",
    "true",
    "--collision.mingap-factor",
    "0",
    "--time-to-teleport",
    "300",
    "--xml-validation",
    "never",
    "--xml-validation.net",
    "never",
    "--xml-validation.routes",
    "never",
    "--eager-insert",
    "true",
];

/// Leaders farther than this are not written to a calibration run's FCD (m): the same bound as
/// NGSIM's net-gap samples (space headway below 150 m).
pub(crate) const FCD_MAX_LEADER_DISTANCE_M: f64 = 150.0;

/// The edges a calibration run's FCD covers: the main edges from the ego's start (or the study
/// section's start, whichever is further upstream) to the section's end, and both ramps (their
/// samples count in the auxiliary-lane density, NGSIM's lanes 6-8).
pub(crate) fn fcd_edges(world: &World) -> Vec<String> {
    let corridor = &world.corridor;
    let (s0, s1) = corridor.study_section();
    let from = corridor.spec.ego_start.s_m.min(s0);
    let mut edges: Vec<String> = corridor.main_edges_in(from, s1).into_iter().map(|(e, _, _)| e).collect();
    edges.extend(corridor.spec.on_ramp_edges.iter().chain(&corridor.spec.off_ramp_edges).cloned());
    edges
}

/// A run of the world could not be prepared or failed.
#[derive(Debug, thiserror::Error)]
pub enum WorldRunError {
    #[error(transparent)]
    Tool(#[from] tools::ToolError),
    #[error("building the routes")]
    Demand(#[from] DemandError),
    #[error("writing {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("sumo failed in {dir} (exit {status}): {stderr}")]
    Sumo { dir: PathBuf, status: String, stderr: String },
}

/// One run of the world: a case with its flows, a seed and the time its demand lasts.
#[derive(Debug, Clone)]
pub(crate) struct WorldRun<'w> {
    pub world: &'w World,
    pub case: &'w CaseSpec,
    /// OD flows (veh/h), normally `world.case_flows(case)` (calibration's search varies them).
    pub flows: OdFlows,
    pub seed: u64,
    /// Vehicles depart until this SUMO time (s); a plain process also ends there.
    pub end_s: f64,
    pub purpose: RunPurpose,
}

/// A prepared run: its files written, its command line assembled.
#[derive(Debug, Clone)]
pub(crate) struct PreparedRun {
    /// The folder the run's files are in (and a plain process runs in).
    pub dir: PathBuf,
    /// The arguments every purpose shares: network, routes, seed, the world's options, the
    /// additional files (the boundary, and the purpose's detectors), [`COMMON_ARGS`].
    pub world_args: Vec<String>,
    /// The arguments the purpose adds: outputs, `--end`, warnings, the sublane model.
    pub purpose_args: Vec<String>,
    /// The sampled vehicle types (recordings read their dimensions).
    pub types: Vec<SampledType>,
}

fn write(file: &Path, text: &str) -> Result<(), WorldRunError> {
    std::fs::write(file, text).map_err(|source| WorldRunError::Io { file: file.to_path_buf(), source })
}

impl WorldRun<'_> {
    /// The run of `case` with its own flows.
    pub(crate) fn of_case<'w>(world: &'w World, case: &'w CaseSpec, seed: u64, end_s: f64, purpose: RunPurpose) -> WorldRun<'w> {
        WorldRun { world, case, flows: world.case_flows(case), seed, end_s, purpose }
    }

    /// The boundary's clock: calibration and recordings measure from the end of the warm-up,
    /// an episode runs on a stretch drawn from its seed.
    pub(crate) fn clock(&self) -> BoundaryClock {
        match self.purpose {
            RunPurpose::Calibration { .. } | RunPurpose::Recording { .. } => BoundaryClock::AfterWarmup,
            RunPurpose::Episode { .. } => BoundaryClock::Episode { seed: self.seed, length_s: self.end_s },
        }
    }

    /// Writes the route file (`routes.rou.xml`), the boundary (`boundary.add.xml`) and the
    /// purpose's additional files into `dir` (created) and assembles the command line. Every
    /// path in it is absolute: SUMO may run in another working directory.
    pub(crate) fn prepare(&self, dir: &Path) -> Result<PreparedRun, WorldRunError> {
        let io = |file: &Path| {
            let file = file.to_path_buf();
            move |source| WorldRunError::Io { file, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let dir = std::path::absolute(dir).map_err(io(dir))?;
        let world = self.world;
        super::demand::check_run_size(&self.flows, self.end_s)?;
        let types = case_types(world, self.case, self.seed);
        let routes = od_routes(world)?;
        let vehicles = departures(world, self.case, &self.flows, &types, self.end_s, self.seed);
        let route_file = dir.join("routes.rou.xml");
        write(&route_file, &route_file_xml(world, self.case, &types, &routes, &vehicles))?;
        let zero = series_time_at_zero(world, self.clock());
        let mut additional: Vec<PathBuf> = Vec::new();
        if world.spec.boundary.is_some() {
            let file = dir.join("boundary.add.xml");
            write(&file, &boundary_xml(world, &boundary_steps(world, zero)))?;
            additional.push(file);
        }
        let warmup = world.spec.warmup_s;
        let mut purpose: Vec<String> = Vec::new();
        let mut push = |xs: &[&str]| purpose.extend(xs.iter().map(|s| s.to_string()));
        match &self.purpose {
            RunPurpose::Calibration { speed_field } => {
                let detectors = dir.join("detectors.add.xml");
                write(&detectors, &super::measure::additional_xml(&world.corridor, "e1.xml", "edgedata.xml", 60.0, warmup, self.end_s))?;
                additional.push(detectors);
                push(&["--end", &self.end_s.to_string()]);
                push(&["--lanechange-output", "lanechanges.xml", "--statistic-output", "statistics.xml"]);
                if *speed_field {
                    let selection: String = fcd_edges(world).iter().map(|e| format!("edge:{e}\n")).collect();
                    write(&dir.join("fcd_edges.txt"), &selection)?;
                    push(&["--fcd-output", "fcd.xml", "--device.fcd.period", "1", "--device.fcd.begin", &warmup.to_string()]);
                    push(&["--fcd-output.filter-edges.input-file", "fcd_edges.txt", "--fcd-output.attributes", "id,x,y,speed,lane,pos,leaderGap"]);
                    push(&["--fcd-output.max-leader-distance", &FCD_MAX_LEADER_DISTANCE_M.to_string()]);
                }
            }
            RunPurpose::Recording { fcd_begin_s } => {
                push(&["--end", &self.end_s.to_string(), "--no-warnings", "true"]);
                push(&["--fcd-output", "fcd.xml", "--device.fcd.begin", &fcd_begin_s.to_string()]);
                push(&["--fcd-output.attributes", "id,x,y,angle,type,speed,acceleration,lane"]);
            }
            RunPurpose::Episode { lateral_resolution_m } => {
                push(&["--no-warnings", "true"]);
                if *lateral_resolution_m > 0.0 {
                    push(&["--lateral-resolution", &lateral_resolution_m.to_string()]);
                }
            }
        }
        let mut args: Vec<String> = vec![
            "-n".into(),
            world.net_file().display().to_string(),
            "-r".into(),
            route_file.display().to_string(),
            "--seed".into(),
            self.seed.to_string(),
            "--begin".into(),
            "0".into(),
            "--step-length".into(),
            world.spec.step_length_s.to_string(),
            "--lanechange.duration".into(),
            world.spec.lane_change_duration_s.to_string(),
        ];
        if !additional.is_empty() {
            let files: Vec<String> = additional.iter().map(|p| p.display().to_string()).collect();
            args.extend(["-a".to_string(), files.join(",")]);
        }
        args.extend(COMMON_ARGS.iter().map(|s| s.to_string()));
        Ok(PreparedRun { dir, world_args: args, purpose_args: purpose, types })
    }
}

impl PreparedRun {
    /// SUMO's arguments after the binary: the world's, then the purpose's.
    pub(crate) fn args(&self) -> Vec<String> {
        self.world_args.iter().chain(&self.purpose_args).cloned().collect()
    }

    /// Runs SUMO as a plain process in the run's folder until it ends (calibration and
    /// recordings); SUMO's standard error is written to `sumo.log` there and returned. The
    /// process is bound to this one: killed on an interrupt (registered with `cleanup`) and by
    /// the kernel when this process dies.
    pub(crate) fn run_process(&self) -> Result<String, WorldRunError> {
        let sumo = tools::sumo_binary()?;
        let mut cmd = tools::sumo_command(&sumo)?;
        cmd.current_dir(&self.dir).args(self.args()).stdin(std::process::Stdio::null());
        cmd.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped());
        let io = |source| WorldRunError::Io { file: sumo.clone(), source };
        let child = crate::cleanup::spawn_bound_to_process(cmd).map_err(io)?;
        let registered = crate::cleanup::register_child(child.id());
        let output = child.wait_with_output().map_err(io)?;
        drop(registered);
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        let _ = std::fs::write(self.dir.join("sumo.log"), &stderr);
        if !output.status.success() {
            let tail: Vec<&str> = stderr.lines().rev().take(10).collect();
            let tail = tail.into_iter().rev().collect::<Vec<_>>().join("\n");
            return Err(WorldRunError::Sumo { dir: self.dir.clone(), status: output.status.to_string(), stderr: tail });
        }
        Ok(stderr)
    }
}

/// Where the boundary's clock stands: which time of the measured series SUMO's time 0 is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum BoundaryClock {
    /// Calibration: the measured period starts when the warm-up ends.
    AfterWarmup,
    /// An episode of `length_s`: it runs on a stretch of the measured period drawn from the
    /// seed (uniform over the stretches that fit), so episodes see the whole morning.
    Episode { seed: u64, length_s: f64 },
}

/// The measured-series time at SUMO time 0 for a clock (s).
pub(crate) fn series_time_at_zero(world: &World, clock: BoundaryClock) -> f64 {
    match clock {
        BoundaryClock::AfterWarmup => -world.spec.warmup_s,
        BoundaryClock::Episode { seed, length_s } => {
            let span = world.boundary_series.last().map_or(0.0, |&(t, _)| t);
            let room = (span - length_s).max(0.0);
            // A stream of its own, so the draw does not shift the demand's random numbers.
            let mut rng = Rng::new(seed, "boundary");
            (rng.uniform() * room).floor()
        }
    }
}

/// The sign's speed at every change (SUMO time s, m/s): the measured series shifted by the
/// clock, times the scale, floored at the minimum; before the series starts its first value.
pub(crate) fn boundary_steps(world: &World, series_time_at_zero_s: f64) -> Vec<(f64, f64)> {
    let Some(b) = &world.spec.boundary else { return Vec::new() };
    let speed = |v: f64| (v * b.speed_scale).max(b.min_speed_mps);
    let mut steps: Vec<(f64, f64)> = Vec::new();
    for &(t, v) in &world.boundary_series {
        let sim_t = (t - series_time_at_zero_s).max(0.0);
        match steps.last_mut() {
            Some(last) if last.0 >= sim_t => last.1 = speed(v),
            // Before the series starts (the warm-up) the sign shows its first value.
            None if sim_t > 0.0 => steps.extend([(0.0, speed(v)), (sim_t, speed(v))]),
            _ => steps.push((sim_t, speed(v))),
        }
    }
    steps
}

/// The additional file of the boundary: one variable speed sign over all lanes of its edges.
pub(crate) fn boundary_xml(world: &World, steps: &[(f64, f64)]) -> String {
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<additional>\n");
    if let Some(b) = &world.spec.boundary {
        let net = world.corridor.network();
        let lanes: Vec<String> = b.edges.iter().filter_map(|e| net.edge(e)).flat_map(|e| e.lanes.iter().map(|l| l.id.clone())).collect();
        let _ = writeln!(x, "    <variableSpeedSign id=\"downstream_boundary\" lanes=\"{}\">", crate::tools::xml_escape(&lanes.join(" ")));
        for (t, v) in steps {
            let _ = writeln!(x, "        <step time=\"{t:.1}\" speed=\"{v:.3}\"/>");
        }
        x.push_str("    </variableSpeedSign>\n");
    }
    x.push_str("</additional>\n");
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::traffic::us101_world_file;

    #[test]
    fn the_boundary_follows_the_series_shifted_scaled_and_floored() {
        let w = World::load(&us101_world_file()).unwrap();
        let b = w.spec.boundary.clone().unwrap();
        let series = &w.boundary_series;
        let warmup = w.spec.warmup_s;
        let steps = boundary_steps(&w, series_time_at_zero(&w, BoundaryClock::AfterWarmup));
        // The warm-up shows the first value, then every measured value at its time + warm-up.
        assert_eq!(steps[0], (0.0, (series[0].1 * b.speed_scale).max(b.min_speed_mps)));
        assert_eq!(steps.len(), series.len() + 1);
        for (&(t, v), &(st, sv)) in series.iter().zip(&steps[1..]) {
            assert_eq!(st, t + warmup);
            assert!((sv - (v * b.speed_scale).max(b.min_speed_mps)).abs() < 1e-12 && sv >= b.min_speed_mps);
        }
        // An episode's stretch lies inside the series, is the same for a seed and differs between seeds.
        let length_s = 330.0;
        let offsets: Vec<f64> = (1..=20).map(|seed| series_time_at_zero(&w, BoundaryClock::Episode { seed, length_s })).collect();
        let span = series.last().unwrap().0;
        assert!(offsets.iter().all(|&o| o >= 0.0 && o + length_s <= span), "{offsets:?}");
        assert_eq!(offsets[0], series_time_at_zero(&w, BoundaryClock::Episode { seed: 1, length_s }));
        assert!(offsets.iter().any(|&o| o != offsets[0]));
        let ep = boundary_steps(&w, offsets[0]);
        assert_eq!(ep[0].0, 0.0);
        assert!(ep.windows(2).all(|p| p[0].0 < p[1].0));
        let xml = boundary_xml(&w, &ep);
        assert!(xml.contains("lanes=\"down_0 down_1 down_2 down_3 down_4\"") && xml.matches("<step ").count() == ep.len());
    }

    /// Calibration, recordings and episodes: the same world arguments (network, routes with the
    /// same contents, seed, world options, common options), differing only in what
    /// [`RunPurpose`] names: the purpose's own arguments, its additional output files and the
    /// boundary's clock (an episode's stretch of the series).
    #[test]
    fn the_three_purposes_agree_except_where_named() {
        let w = World::load(&us101_world_file()).unwrap();
        let case = w.case("case2").unwrap();
        let d = tempfile::tempdir().unwrap();
        let purposes = [
            RunPurpose::Calibration { speed_field: true },
            RunPurpose::Recording { fcd_begin_s: 56.0 },
            RunPurpose::Episode { lateral_resolution_m: 0.0 },
        ];
        let runs: Vec<PreparedRun> = purposes
            .iter()
            .enumerate()
            .map(|(i, p)| WorldRun::of_case(&w, case, 7, 400.0, p.clone()).prepare(&d.path().join(i.to_string())).unwrap())
            .collect();
        // Paths name each run's own folder; the files they name are compared by contents.
        let normalised = |r: &PreparedRun| -> Vec<String> {
            let dir = r.dir.display().to_string();
            r.world_args
                .iter()
                .map(|a| a.split(',').filter(|f| !f.ends_with("detectors.add.xml")).collect::<Vec<_>>().join(","))
                .map(|a| a.replace(&dir, "DIR"))
                .collect()
        };
        let reference = normalised(&runs[2]);
        let routes = std::fs::read_to_string(runs[2].dir.join("routes.rou.xml")).unwrap();
        for r in &runs {
            assert_eq!(normalised(r), reference, "{:?}", r.purpose_args);
            assert_eq!(std::fs::read_to_string(r.dir.join("routes.rou.xml")).unwrap(), routes);
            let args = r.args();
            let value = |k: &str| args.iter().position(|a| a == k).map(|i| args[i + 1].clone());
            assert_eq!(value("--step-length").unwrap().parse::<f64>().unwrap(), w.spec.step_length_s);
            assert_eq!(value("--lanechange.duration").unwrap().parse::<f64>().unwrap(), w.spec.lane_change_duration_s);
            assert_eq!(value("--collision.mingap-factor").as_deref(), Some("0"));
            // Each option once: SUMO refuses an option given twice.
            let names: Vec<&String> = args.iter().filter(|a| a.starts_with('-')).collect();
            let unique: std::collections::HashSet<&&String> = names.iter().collect();
            assert_eq!(unique.len(), names.len(), "{args:?}");
        }
        // The purposes' own arguments are outputs, the end, warnings and the sublane model only.
        let allowed = ["--end", "--no-warnings", "--lateral-resolution", "--lanechange-output", "--statistic-output"];
        for r in &runs {
            for name in r.purpose_args.iter().filter(|a| a.starts_with('-')) {
                assert!(allowed.contains(&name.as_str()) || name.starts_with("--fcd-output") || name.starts_with("--device.fcd"), "{name}");
            }
        }
        // Calibration and recordings share the boundary's clock; an episode has its own stretch.
        let boundary = |r: &PreparedRun| std::fs::read_to_string(r.dir.join("boundary.add.xml")).unwrap();
        assert_eq!(boundary(&runs[0]), boundary(&runs[1]));
        let zero = series_time_at_zero(&w, BoundaryClock::Episode { seed: 7, length_s: 400.0 });
        assert_eq!(boundary(&runs[2]), boundary_xml(&w, &boundary_steps(&w, zero)));
    }
}
