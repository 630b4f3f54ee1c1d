//! Measurement: the detectors written into a SUMO additional file (loops at the four
//! entrances/exits of the study section, edge data over it) and quick-xml parsers for SUMO's
//! E1, edgeData, lane-change, FCD and statistic outputs.

use std::fmt::Write as _;
use std::path::Path;

use crate::road::xml::{scan_file, Tag, XmlError};
use crate::road::Corridor;

/// Which flow a loop counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Station {
    MainEntrance,
    OnRampEntrance,
    MainExit,
    OffRampExit,
}

impl Station {
    pub(crate) fn prefix(self) -> &'static str {
        match self {
            Station::MainEntrance => "main_in",
            Station::OnRampEntrance => "on_in",
            Station::MainExit => "main_out",
            Station::OffRampExit => "off_out",
        }
    }

    pub fn of_detector(id: &str) -> Option<Station> {
        [Station::MainEntrance, Station::OnRampEntrance, Station::MainExit, Station::OffRampExit]
            .into_iter()
            .find(|s| id.starts_with(&format!("{}_", s.prefix())))
    }
}

/// One induction loop placement.
#[derive(Debug, Clone)]
pub struct Loop {
    pub id: String,
    pub lane: String,
    /// Position along the lane (m).
    pub pos_m: f64,
    pub station: Station,
}

/// Loops: main entrance at s = 0 (every main lane), main exit just upstream of the study
/// section's end (every main lane), the on-ramp at its middle and the off-ramp 20 m after the
/// diverge.
pub fn loops(corridor: &Corridor) -> Vec<Loop> {
    let net = corridor.network();
    let spec = &corridor.spec;
    let mut out = Vec::new();
    let (_, s_end) = corridor.study_section();
    let push_edge = |edge_id: &str, pos: &dyn Fn(f64) -> f64, station: Station, out: &mut Vec<Loop>| {
        if let Some(edge) = net.edge(edge_id) {
            for lane in &edge.lanes {
                let k = out.iter().filter(|l: &&Loop| l.station == station).count();
                out.push(Loop { id: format!("{}_{k}", station.prefix()), lane: lane.id.clone(), pos_m: pos(lane.length_m), station });
            }
        }
    };
    push_edge(&spec.study_start_edge, &|_| 0.5, Station::MainEntrance, &mut out);
    // The main edge containing s_end - 1.
    if let Some((edge, a, _)) = corridor.main_edges_in(s_end - 1.0, s_end).into_iter().next() {
        let pos = s_end - 1.0 - a;
        push_edge(&edge, &|len| pos.min(len - 0.1), Station::MainExit, &mut out);
    }
    if let Some(e) = spec.on_ramp_edges.first() {
        push_edge(e, &|len| len / 2.0, Station::OnRampEntrance, &mut out);
    }
    if let Some(e) = spec.off_ramp_edges.first() {
        push_edge(e, &|len| 20f64.min(len / 2.0), Station::OffRampExit, &mut out);
    }
    out
}

/// The additional file: loops (aggregated every `period_s`) and edge data over [begin, end).
pub(crate) fn additional_xml(corridor: &Corridor, e1_file: &str, edge_file: &str, period_s: f64, begin_s: f64, end_s: f64) -> String {
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<additional>\n");
    for l in loops(corridor) {
        let _ =
            writeln!(x, "    <inductionLoop id=\"{}\" lane=\"{}\" pos=\"{:.2}\" period=\"{period_s}\" file=\"{e1_file}\"/>", l.id, l.lane, l.pos_m);
    }
    let _ = writeln!(x, "    <edgeData id=\"study\" file=\"{edge_file}\" begin=\"{begin_s}\" end=\"{end_s}\" period=\"{}\"/>", end_s - begin_s);
    x.push_str("</additional>\n");
    x
}

/// One E1 aggregation interval.
#[derive(Debug, Clone, PartialEq)]
pub struct E1Interval {
    pub id: String,
    pub begin_s: f64,
    pub end_s: f64,
    /// Vehicles that passed the loop.
    pub vehicles: f64,
    /// Mean speed (m/s, -1 if none).
    pub speed_mps: f64,
}

/// Parses an E1 (induction loop) output.
pub fn parse_e1(file: &Path) -> Result<Vec<E1Interval>, XmlError> {
    let mut out = Vec::new();
    scan_file(file, |tag| {
        if let Tag::Start(e) = tag {
            if e.name == "interval" {
                out.push(E1Interval {
                    id: e.required("id")?.to_string(),
                    begin_s: e.f64("begin")?,
                    end_s: e.f64("end")?,
                    vehicles: e.f64("nVehContrib")?,
                    speed_mps: e.f64("speed")?,
                });
            }
        }
        Ok(())
    })?;
    Ok(out)
}

/// One edge's edgeData record.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeRecord {
    pub begin_s: f64,
    pub end_s: f64,
    pub edge: String,
    /// Vehicle-seconds on the edge.
    pub sampled_seconds: f64,
    /// Space-mean speed (m/s): distance / sampledSeconds.
    pub speed_mps: f64,
    /// Density (veh/km, all lanes).
    pub density_vpkm: f64,
    pub entered: f64,
    pub left: f64,
    pub lane_changed_from: f64,
}

/// Parses an edgeData output (edges without samples are skipped).
pub fn parse_edge_data(file: &Path) -> Result<Vec<EdgeRecord>, XmlError> {
    let mut out = Vec::new();
    let mut interval = (0.0, 0.0);
    scan_file(file, |tag| {
        if let Tag::Start(e) = tag {
            match e.name.as_str() {
                "interval" => interval = (e.f64("begin")?, e.f64("end")?),
                "edge" => {
                    let sampled = e.opt_f64("sampledSeconds")?.unwrap_or(0.0);
                    if sampled > 0.0 {
                        out.push(EdgeRecord {
                            begin_s: interval.0,
                            end_s: interval.1,
                            edge: e.required("id")?.to_string(),
                            sampled_seconds: sampled,
                            speed_mps: e.f64("speed")?,
                            density_vpkm: e.opt_f64("density")?.unwrap_or(0.0),
                            entered: e.opt_f64("entered")?.unwrap_or(0.0),
                            left: e.opt_f64("left")?.unwrap_or(0.0),
                            lane_changed_from: e.opt_f64("laneChangedFrom")?.unwrap_or(0.0),
                        });
                    }
                }
                _ => {}
            }
        }
        Ok(())
    })?;
    Ok(out)
}

/// One lane change from the lane-change output.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneChange {
    pub vehicle: String,
    pub time_s: f64,
    pub from_lane: String,
    pub to_lane: String,
    /// Position on the lane (m).
    pub pos_m: f64,
    /// Direction: +1 left, -1 right.
    pub dir: i32,
    pub reason: String,
}

/// Parses a `--lanechange-output` file.
pub fn parse_lane_changes(file: &Path) -> Result<Vec<LaneChange>, XmlError> {
    let mut out = Vec::new();
    scan_file(file, |tag| {
        if let Tag::Start(e) = tag {
            if e.name == "change" {
                let dir = e.f64("dir")?;
                out.push(LaneChange {
                    vehicle: e.required("id")?.to_string(),
                    time_s: e.f64("time")?,
                    from_lane: e.required("from")?.to_string(),
                    to_lane: e.required("to")?.to_string(),
                    pos_m: e.f64("pos")?,
                    dir: dir.signum() as i32,
                    reason: e.get("reason").unwrap_or("").to_string(),
                });
            }
        }
        Ok(())
    })?;
    Ok(out)
}

/// One vehicle sample of an FCD output.
#[derive(Debug, Clone, PartialEq)]
pub struct FcdSample {
    pub time_s: f64,
    pub vehicle: String,
    /// Front bumper position, world (m).
    pub x: f64,
    pub y: f64,
    pub speed_mps: f64,
    pub lane: String,
    /// Position along the lane (m).
    pub pos_m: f64,
    /// Bumper-to-bumper gap to the leader (m): SUMO's `leaderGap`, which is the follower's
    /// distance to the leader's back with the follower's minGap added back (SUMO 1.28
    /// src/microsim/output/MSFCDExport.cpp: `leader.second + getMinGap()`); None without a leader
    /// within `--fcd-output.max-leader-distance` (SUMO writes -1) or when not recorded.
    pub leader_gap_m: Option<f64>,
}

/// Streams an FCD output to `visit`, one vehicle sample at a time.
pub fn parse_fcd(file: &Path, mut visit: impl FnMut(&FcdSample)) -> Result<(), XmlError> {
    let mut time = 0.0;
    scan_file(file, |tag| {
        if let Tag::Start(e) = tag {
            match e.name.as_str() {
                "timestep" => time = e.f64("time")?,
                "vehicle" => visit(&FcdSample {
                    time_s: time,
                    vehicle: e.required("id")?.to_string(),
                    x: e.f64("x")?,
                    y: e.f64("y")?,
                    speed_mps: e.f64("speed")?,
                    lane: e.get("lane").unwrap_or("").to_string(),
                    pos_m: e.opt_f64("pos")?.unwrap_or(0.0),
                    leader_gap_m: e.opt_f64("leaderGap")?.filter(|&g| g >= 0.0),
                }),
                _ => {}
            }
        }
        Ok(())
    })
}

/// The parts of `--statistic-output` this project checks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStatistics {
    pub loaded: f64,
    pub inserted: f64,
    pub running: f64,
    /// Vehicles still waiting to be inserted at the end (insertion backlog).
    pub waiting: f64,
    pub teleports: f64,
    pub collisions: f64,
    pub emergency_stops: f64,
}

/// Parses a `--statistic-output` file.
pub fn parse_statistics(file: &Path) -> Result<RunStatistics, XmlError> {
    let mut st = RunStatistics::default();
    let mut seen = false;
    scan_file(file, |tag| {
        if let Tag::Start(e) = tag {
            match e.name.as_str() {
                "vehicles" => {
                    seen = true;
                    st.loaded = e.f64("loaded")?;
                    st.inserted = e.f64("inserted")?;
                    st.running = e.f64("running")?;
                    st.waiting = e.f64("waiting")?;
                }
                "teleports" => st.teleports = e.f64("total")?,
                "safety" => {
                    st.collisions = e.f64("collisions")?;
                    st.emergency_stops = e.opt_f64("emergencyStops")?.unwrap_or(0.0);
                }
                _ => {}
            }
        }
        Ok(())
    })?;
    if !seen {
        return Err(XmlError::Unexpected {
            file: file.to_path_buf(),
            line: 1,
            element: "statistics".into(),
            message: "no <vehicles> element: not a SUMO statistic output".into(),
        });
    }
    Ok(st)
}
