//! The corridor: the US-101 network seen as lanes along one Frenet frame.
//!
//! Corridor lanes are [`CorridorLane::Main`]`(k)` (k = 0 rightmost main lane .. 4 leftmost),
//! [`CorridorLane::Aux`] (the auxiliary lane, y < 0), and the two ramps. Each is a chain of
//! SUMO lanes with a centre line in Frenet coordinates. The frame follows the common brief:
//! y = 0 on the right boundary of the rightmost main lane, positive left, s = 0 at the upstream
//! end of the study section (negative upstream).
//!
//! The corridor is described by a small TOML file next to the network
//! (`sumo_networks/us101/corridor.toml`): which edges form the main line, how many main lanes,
//! which edges are ramps, where the study section starts. Everything else is read from the net.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::frenet::{offset_polyline, FrenetFrame};
use super::net::Network;
use super::xml::XmlError;

/// Lanes in a local map: current, left, right.
pub const MAP_LANES: usize = 3;
/// Waypoints per lane in a local map, at 0, 10, ..., 90 m ahead.
pub const MAP_POINTS: usize = 10;
/// Spacing of the local-map waypoints ahead of the vehicle (m).
pub const MAP_SPACING_M: f64 = 10.0;
/// Features per waypoint (f_map): dx, dy, exists, to_lane_end, leads_to_exit.
pub const F_MAP: usize = 5;
/// Cap of the to_lane_end feature (m).
pub const LANE_END_CAP_M: f64 = 200.0;

/// A vehicle's local map, the one definition of the model input's map (the scene, the ONNX
/// input and the dataset's `map` array use it): `[lane: current, left, right][waypoint at 0,
/// 10, .., 90 m][feature]` with features `[dx (m), dy (m, lane centreline relative to the
/// vehicle), exists (0/1), to_lane_end (m, <= 200), leads_to_exit (0/1)]`.
pub type LocalMap = [[[f64; F_MAP]; MAP_POINTS]; MAP_LANES];

/// A lane of the corridor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CorridorLane {
    /// Main lane k, 0 = rightmost.
    Main(u8),
    /// The auxiliary lane between the on-ramp and the off-ramp.
    Aux,
    OnRamp,
    OffRamp,
}

impl CorridorLane {
    /// True for lanes of the freeway carriageway (main and auxiliary).
    pub(crate) fn is_freeway(self) -> bool {
        matches!(self, CorridorLane::Main(_) | CorridorLane::Aux)
    }
}

impl std::fmt::Display for CorridorLane {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CorridorLane::Main(k) => write!(f, "main lane {k}"),
            CorridorLane::Aux => write!(f, "auxiliary lane"),
            CorridorLane::OnRamp => write!(f, "on-ramp"),
            CorridorLane::OffRamp => write!(f, "off-ramp"),
        }
    }
}

/// The corridor description file (`corridor.toml`), as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorridorSpec {
    /// The network file, relative to the spec file.
    pub net: String,
    /// Main-line edges in driving order.
    pub main_edges: Vec<String>,
    /// Number of main lanes (the leftmost lanes of each main edge); extra lanes on the right of
    /// a main edge are auxiliary.
    pub main_lanes: usize,
    /// s = 0 at the start of this main edge (the upstream end of the study section).
    pub study_start_edge: String,
    /// Length of the study section (m).
    pub study_length_m: f64,
    pub on_ramp_edges: Vec<String>,
    pub off_ramp_edges: Vec<String>,
    /// Where the closed-loop ego starts.
    pub ego_start: EgoStart,
}

/// The closed-loop test's ego start, from the corridor file.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgoStart {
    /// Main lane index (0 = rightmost).
    pub main_lane: u8,
    /// Start position s (m).
    pub s_m: f64,
}

/// A corridor could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RoadError {
    #[error(transparent)]
    Xml(#[from] XmlError),
    #[error("cannot read {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("{file}: {message}")]
    Spec { file: PathBuf, message: String },
    #[error("{file}: edge `{edge}` named in {spec}: {message}")]
    Edge { file: PathBuf, spec: PathBuf, edge: String, message: String },
}

/// One SUMO lane as a piece of a corridor lane.
#[derive(Debug, Clone)]
struct Span {
    lane: CorridorLane,
    sumo_lane: String,
    edge: String,
    index: usize,
    s_begin: f64,
    s_end: f64,
    /// Centre line as (s, y) points, s increasing.
    centre: Vec<[f64; 2]>,
    width_m: f64,
}

impl Span {
    fn centre_y(&self, s: f64) -> f64 {
        interp(&self.centre, s)
    }
}

fn interp(points: &[[f64; 2]], s: f64) -> f64 {
    if s <= points[0][0] {
        return points[0][1];
    }
    for w in points.windows(2) {
        if s <= w[1][0] {
            let d = w[1][0] - w[0][0];
            if d <= 1e-12 {
                return w[1][1];
            }
            return w[0][1] + (w[1][1] - w[0][1]) * (s - w[0][0]) / d;
        }
    }
    points.last().unwrap()[1]
}

/// The corridor: network, frame and lane model.
#[derive(Debug, Clone)]
pub struct Corridor {
    pub spec: CorridorSpec,
    pub spec_file: PathBuf,
    pub net_file: PathBuf,
    pub frame: FrenetFrame,
    net: Network,
    spans: Vec<Span>,
    /// Per corridor lane: (s_begin, s_end) of its chain of spans, junction gaps included.
    ranges: HashMap<CorridorLane, (f64, f64)>,
    /// The lanes of `ranges`, sorted (main lanes first): the search order of [`Self::lane_at`].
    lanes_sorted: Vec<CorridorLane>,
    /// Corridor lane a chain continues into after its end.
    continuation: HashMap<CorridorLane, CorridorLane>,
    /// SUMO lane id (normal and internal) -> corridor lane.
    by_sumo_lane: HashMap<String, CorridorLane>,
    /// SUMO lanes from which the off-ramp is reachable without a lane change.
    exit_reachable: HashSet<String>,
}

impl Corridor {
    /// Loads `corridor.toml` and the network it names.
    pub fn load(spec_file: &Path) -> Result<Self, RoadError> {
        let text = std::fs::read_to_string(spec_file).map_err(|source| RoadError::Io { file: spec_file.to_path_buf(), source })?;
        let spec: CorridorSpec = toml::from_str(&text).map_err(|e| RoadError::Spec { file: spec_file.to_path_buf(), message: e.to_string() })?;
        let spec_file = &spec_file.canonicalize().map_err(|source| RoadError::Io { file: spec_file.to_path_buf(), source })?;
        let net_file = spec_file.parent().unwrap_or(Path::new(".")).join(&spec.net);
        let net = Network::load(&net_file)?;
        Self::build(spec, spec_file.to_path_buf(), net)
    }

    fn build(spec: CorridorSpec, spec_file: PathBuf, net: Network) -> Result<Self, RoadError> {
        let net_file = net.file.clone();
        let edge_err =
            |edge: &str, message: String| RoadError::Edge { file: net_file.clone(), spec: spec_file.clone(), edge: edge.to_string(), message };
        if spec.main_lanes == 0 || spec.main_edges.is_empty() {
            return Err(RoadError::Spec { file: spec_file.clone(), message: "main_edges and main_lanes must not be empty/zero".into() });
        }
        if !spec.main_edges.contains(&spec.study_start_edge) {
            return Err(RoadError::Spec {
                file: spec_file.clone(),
                message: format!("study_start_edge `{}` is not one of main_edges", spec.study_start_edge),
            });
        }
        // Reference line: the right boundary of the rightmost main lane along the main edges.
        let mut reference: Vec<[f64; 2]> = Vec::new();
        let mut origin = None;
        for id in &spec.main_edges {
            let edge = net.edge(id).ok_or_else(|| edge_err(id, "no such edge in the network".into()))?;
            if edge.lanes.len() < spec.main_lanes {
                return Err(edge_err(id, format!("has {} lanes, fewer than main_lanes = {}", edge.lanes.len(), spec.main_lanes)));
            }
            let lane = &edge.lanes[edge.lanes.len() - spec.main_lanes];
            let boundary = offset_polyline(&lane.shape, -lane.width_m / 2.0);
            if id == &spec.study_start_edge {
                origin = Some(boundary[0]);
            }
            reference.extend(boundary);
        }
        let frame = FrenetFrame::new(&reference, origin.expect("checked above"))
            .ok_or_else(|| RoadError::Spec { file: spec_file.clone(), message: "main edges give a degenerate reference line".into() })?;

        let mut spans = Vec::new();
        let add_edge = |id: &str, kind: &dyn Fn(usize, usize) -> CorridorLane, spans: &mut Vec<Span>| -> Result<(), RoadError> {
            let edge = net.edge(id).ok_or_else(|| edge_err(id, "no such edge in the network".into()))?;
            for lane in &edge.lanes {
                let centre: Vec<[f64; 2]> = lane
                    .shape
                    .iter()
                    .map(|&p| {
                        let (s, y) = frame.frenet_from_world(p);
                        [s, y]
                    })
                    .collect();
                if centre.windows(2).any(|w| w[1][0] < w[0][0] - 1e-6) {
                    return Err(edge_err(id, format!("lane {} runs against the corridor direction", lane.id)));
                }
                spans.push(Span {
                    lane: kind(lane.index, edge.lanes.len()),
                    sumo_lane: lane.id.clone(),
                    edge: id.to_string(),
                    index: lane.index,
                    s_begin: centre[0][0],
                    s_end: centre.last().unwrap()[0],
                    centre,
                    width_m: lane.width_m,
                });
            }
            Ok(())
        };
        let main_lanes = spec.main_lanes;
        for id in &spec.main_edges {
            add_edge(
                id,
                &|index, n| {
                    let aux = n - main_lanes;
                    if index < aux {
                        CorridorLane::Aux
                    } else {
                        CorridorLane::Main((index - aux) as u8)
                    }
                },
                &mut spans,
            )?;
        }
        for id in &spec.on_ramp_edges {
            add_edge(id, &|_, _| CorridorLane::OnRamp, &mut spans)?;
        }
        for id in &spec.off_ramp_edges {
            add_edge(id, &|_, _| CorridorLane::OffRamp, &mut spans)?;
        }
        spans.sort_by(|a, b| a.lane.cmp(&b.lane).then(a.s_begin.total_cmp(&b.s_begin)));

        let mut by_sumo_lane: HashMap<String, CorridorLane> = spans.iter().map(|sp| (sp.sumo_lane.clone(), sp.lane)).collect();
        // Internal (junction) lanes belong to the corridor lane they come from.
        for c in &net.connections {
            if let Some(via) = &c.via {
                if let Some(edge) = net.edge(&c.from_edge) {
                    if let Some(l) = edge.lanes.get(c.from_lane) {
                        if let Some(&cl) = by_sumo_lane.get(&l.id) {
                            by_sumo_lane.entry(via.clone()).or_insert(cl);
                        }
                    }
                }
            }
        }
        // Chain continuations: where the last span of a lane leads when the lane itself stops.
        let mut continuation = HashMap::new();
        let mut ranges: HashMap<CorridorLane, (f64, f64)> = HashMap::new();
        for sp in &spans {
            let r = ranges.entry(sp.lane).or_insert((sp.s_begin, sp.s_end));
            r.0 = r.0.min(sp.s_begin);
            r.1 = r.1.max(sp.s_end);
        }
        let lanes: Vec<CorridorLane> = ranges.keys().copied().collect();
        for lane in lanes {
            let last = spans.iter().filter(|sp| sp.lane == lane).max_by(|a, b| a.s_end.total_cmp(&b.s_end)).unwrap();
            let mut targets: Vec<CorridorLane> = net
                .outgoing(&last.edge, last.index)
                .filter_map(|c| net.edge(&c.to_edge).and_then(|e| e.lanes.get(c.to_lane)))
                .filter_map(|l| by_sumo_lane.get(&l.id).copied())
                .filter(|&t| t != lane)
                .collect();
            targets.sort();
            if let Some(&next) = targets.first() {
                continuation.insert(lane, next);
                // The junction between the two belongs to the upstream lane.
                let next_begin = ranges[&next].0;
                if next_begin > ranges[&lane].1 {
                    ranges.get_mut(&lane).unwrap().1 = next_begin;
                }
            }
        }
        // Lanes from which an off-ramp edge is reachable by following connections only.
        let mut exit_reachable = HashSet::new();
        for sp in &spans {
            let mut stack = vec![(sp.edge.clone(), sp.index)];
            let mut seen = HashSet::new();
            while let Some((edge, index)) = stack.pop() {
                if spec.off_ramp_edges.contains(&edge) {
                    exit_reachable.insert(sp.sumo_lane.clone());
                    break;
                }
                if !seen.insert((edge.clone(), index)) {
                    continue;
                }
                for c in net.outgoing(&edge, index) {
                    if !c.to_edge.starts_with(':') {
                        stack.push((c.to_edge.clone(), c.to_lane));
                    }
                }
            }
        }
        let ego = spec.ego_start.main_lane as usize;
        if ego >= spec.main_lanes {
            return Err(RoadError::Spec {
                file: spec_file.clone(),
                message: format!("ego_start.main_lane = {ego} but there are {} main lanes", spec.main_lanes),
            });
        }
        let mut lanes_sorted: Vec<CorridorLane> = ranges.keys().copied().collect();
        lanes_sorted.sort();
        Ok(Corridor { spec, spec_file, net_file, frame, net, spans, ranges, lanes_sorted, continuation, by_sumo_lane, exit_reachable })
    }

    /// The parsed network.
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// The freeway lanes, right to left: main lanes 0..`spec.main_lanes`, then the auxiliary
    /// lane (which may not exist at a given s).
    pub(crate) fn freeway_lanes(&self) -> impl Iterator<Item = CorridorLane> {
        (0..self.spec.main_lanes as u8).map(CorridorLane::Main).chain(std::iter::once(CorridorLane::Aux))
    }

    /// Main lane width of the rightmost main lane (m).
    pub fn lane_width_m(&self) -> f64 {
        self.spans.iter().find(|sp| sp.lane == CorridorLane::Main(0)).map_or(3.66, |sp| sp.width_m)
    }

    /// (s_begin, s_end) of a corridor lane (m), or None if the network has no such lane.
    pub fn lane_range(&self, lane: CorridorLane) -> Option<(f64, f64)> {
        self.ranges.get(&lane).copied()
    }

    /// Does `lane` exist at `s`?
    pub fn lane_exists(&self, lane: CorridorLane, s: f64) -> bool {
        self.lane_range(lane).is_some_and(|(a, b)| s >= a && s <= b)
    }

    fn span_at(&self, lane: CorridorLane, s: f64) -> Option<&Span> {
        if !self.lane_exists(lane, s) {
            return None;
        }
        let mut best: Option<&Span> = None;
        for sp in self.spans.iter().filter(|sp| sp.lane == lane) {
            if s >= sp.s_begin - 1e-9 && s <= sp.s_end + 1e-9 {
                return Some(sp);
            }
            // In a junction gap: the last span that starts before s.
            if sp.s_begin <= s {
                best = Some(sp);
            }
        }
        best.or_else(|| self.spans.iter().find(|sp| sp.lane == lane))
    }

    /// Centre-line y of `lane` at `s` (m), None where the lane does not exist.
    pub fn lane_centre_y(&self, lane: CorridorLane, s: f64) -> Option<f64> {
        self.span_at(lane, s).map(|sp| sp.centre_y(s))
    }

    /// The corridor lane containing Frenet point (s, y), if any (main lanes first).
    pub fn lane_at(&self, s: f64, y: f64) -> Option<CorridorLane> {
        self.lanes_sorted.iter().copied().find(|&lane| self.span_at(lane, s).is_some_and(|sp| (y - sp.centre_y(s)).abs() <= sp.width_m / 2.0 + 1e-9))
    }

    /// The corridor lane of a SUMO lane id (internal junction lanes included).
    pub fn corridor_lane_of(&self, sumo_lane_id: &str) -> Option<CorridorLane> {
        self.by_sumo_lane.get(sumo_lane_id).copied()
    }

    /// The SUMO lane id of `lane` at `s` (a normal lane; the upstream one inside a junction).
    pub fn sumo_lane_at(&self, lane: CorridorLane, s: f64) -> Option<&str> {
        self.span_at(lane, s).map(|sp| sp.sumo_lane.as_str())
    }

    /// The lane the chain of `lane` continues into after its end (on-ramp -> aux -> off-ramp).
    pub fn continuation(&self, lane: CorridorLane) -> Option<CorridorLane> {
        self.continuation.get(&lane).copied()
    }

    /// s where `lane` ends as a freeway lane (m): the end of the last freeway lane in its chain
    /// when that chain continues onto a ramp (the auxiliary lane ends at the off-ramp); None
    /// when the lane runs on to the network's end (main lanes, the off-ramp).
    pub fn lane_end_s(&self, lane: CorridorLane) -> Option<f64> {
        let mut current = lane;
        for _ in 0..8 {
            match self.continuation(current) {
                Some(next) if next.is_freeway() => current = next,
                Some(_) => return self.lane_range(current).map(|r| r.1),
                None => return None,
            }
        }
        None
    }

    /// Does `lane` at `s` lead to the off-ramp without a lane change?
    pub fn leads_to_exit(&self, lane: CorridorLane, s: f64) -> bool {
        self.span_at(lane, s).is_some_and(|sp| self.exit_reachable.contains(&sp.sumo_lane))
    }

    /// The lane a vehicle in `lane` is in at `s` further along: itself while it exists, then its
    /// continuation chain.
    pub(crate) fn lane_along(&self, lane: CorridorLane, s: f64) -> Option<CorridorLane> {
        let mut current = lane;
        for _ in 0..8 {
            if self.lane_exists(current, s) {
                return Some(current);
            }
            let (_, end) = self.lane_range(current)?;
            if s < end {
                return None;
            }
            current = self.continuation(current)?;
        }
        None
    }

    /// The lanes to the left and right of `lane` at `s`: neighbours on the same SUMO edge, so
    /// a lane change between them is possible.
    pub fn neighbours(&self, lane: CorridorLane, s: f64) -> (Option<CorridorLane>, Option<CorridorLane>) {
        let Some(sp) = self.span_at(lane, s) else { return (None, None) };
        let find = |index: usize| self.spans.iter().find(|o| o.edge == sp.edge && o.index == index).map(|o| o.lane);
        let left = find(sp.index + 1);
        let right = if sp.index > 0 { find(sp.index - 1) } else { None };
        (left, right)
    }

    /// The local map of a vehicle at Frenet (s, y) in `lane` (see [`LocalMap`]).
    /// Where a lane does not exist its row holds dx, the nominal dy (one lane width beside the
    /// current lane) and zeros.
    pub fn local_map(&self, s: f64, y: f64, lane: CorridorLane) -> LocalMap {
        let mut map = [[[0.0; F_MAP]; MAP_POINTS]; MAP_LANES];
        let width = self.lane_width_m();
        for j in 0..MAP_POINTS {
            let dx = j as f64 * MAP_SPACING_M;
            let s_wp = s + dx;
            let current = self.lane_along(lane, s_wp);
            let current_y = current.and_then(|l| self.lane_centre_y(l, s_wp));
            let (left, right) = current.map_or((None, None), |l| self.neighbours(l, s_wp));
            let rows = [(current, 0.0), (left, width), (right, -width)];
            for (r, (l, nominal)) in rows.into_iter().enumerate() {
                let feat = &mut map[r][j];
                feat[0] = dx;
                let nominal_y = current_y.unwrap_or(y) + nominal;
                match l.and_then(|l| self.lane_centre_y(l, s_wp).map(|cy| (l, cy))) {
                    Some((l, cy)) => {
                        feat[1] = cy - y;
                        feat[2] = 1.0;
                        feat[3] = self.lane_end_s(l).map_or(LANE_END_CAP_M, |end| (end - s_wp).clamp(0.0, LANE_END_CAP_M));
                        feat[4] = if self.leads_to_exit(l, s_wp) { 1.0 } else { 0.0 };
                    }
                    None => feat[1] = nominal_y - y,
                }
            }
        }
        map
    }

    /// Frenet state (s, y, psi) of a vehicle's centre from what SUMO reports: the front-bumper
    /// world position (m), the SUMO angle (degrees, clockwise from north) and the length (m).
    pub fn vehicle_frenet(&self, front_world: [f64; 2], sumo_angle_deg: f64, length_m: f64) -> (f64, f64, f64) {
        let heading = (90.0 - sumo_angle_deg).to_radians();
        let centre = [front_world[0] - 0.5 * length_m * heading.cos(), front_world[1] - 0.5 * length_m * heading.sin()];
        let (s, y) = self.frame.frenet_from_world(centre);
        (s, y, self.frame.psi_from_sumo_angle(sumo_angle_deg, s))
    }

    /// The study section's s range (m): (0, study_length_m).
    pub fn study_section(&self) -> (f64, f64) {
        (0.0, self.spec.study_length_m)
    }

    /// The SUMO edges that carry the main line within the study section, with the s range each
    /// covers (used by the calibration measurements).
    pub(crate) fn main_edges_in(&self, s_from: f64, s_to: f64) -> Vec<(String, f64, f64)> {
        let mut out: Vec<(String, f64, f64)> = Vec::new();
        for id in &self.spec.main_edges {
            let r = self
                .spans
                .iter()
                .filter(|sp| &sp.edge == id)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |r, sp| (r.0.min(sp.s_begin), r.1.max(sp.s_end)));
            if r.1 > s_from + 1e-6 && r.0 < s_to - 1e-6 {
                out.push((id.clone(), r.0, r.1));
            }
        }
        out
    }

    /// s of a position `pos_m` along SUMO lane `sumo_lane_id` (m from the lane's start).
    pub fn s_of_lane_pos(&self, sumo_lane_id: &str, pos_m: f64) -> Option<f64> {
        let (_, lane) = self.net.lane(sumo_lane_id)?;
        let mut remaining = pos_m.max(0.0);
        let pts = &lane.shape;
        // SUMO lengths may differ slightly from the geometric length; scale to the shape.
        let geo: f64 = pts.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        if lane.length_m > 0.0 && geo > 0.0 {
            remaining *= geo / lane.length_m;
        }
        for w in pts.windows(2) {
            let seg = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            if remaining <= seg || std::ptr::eq(w.as_ptr(), pts[pts.len() - 2..].as_ptr()) {
                let t = if seg > 0.0 { (remaining / seg).min(1.0) } else { 0.0 };
                let p = [w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])];
                return Some(self.frame.frenet_from_world(p).0);
            }
            remaining -= seg;
        }
        None
    }
}

/// `<project root>/sumo_networks/us101/corridor.toml` ([`crate::tools::project_file`]).
pub fn us101_corridor_file() -> PathBuf {
    crate::tools::project_file("sumo_networks/us101/corridor.toml")
}
