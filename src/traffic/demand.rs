//! Demand and driver populations as a SUMO route file: sampled vTypes per style, the four OD
//! routes, and the vehicles of one run (deterministic per seed).

use std::collections::{HashMap, HashSet, VecDeque};
use std::fmt::Write as _;

use super::scenario::{Arrivals, CaseSpec, OdFlows, StyleSpec, World};
use crate::rng::{truncated_normal_quantile, Rng};
use crate::road::Network;
use crate::tools::{xml_comment, xml_escape as esc};

/// One sampled vehicle type.
#[derive(Debug, Clone)]
pub struct SampledType {
    /// `<style>_<k>`.
    pub id: String,
    pub style: String,
    pub car_follow_model: String,
    pub lane_change_model: String,
    /// SUMO attribute -> value.
    pub params: Vec<(String, f64)>,
}

/// Samples `spec.types` vTypes of a style (deterministic per seed and style name): a Latin
/// hypercube over the parameters (each parameter's values cover its distribution's strata
/// once, independently shuffled), so the population's moments vary little between seeds.
pub(crate) fn sample_style(name: &str, spec: &StyleSpec, seed: u64) -> Vec<SampledType> {
    let mut rng = Rng::new(seed, &format!("style:{name}"));
    let n = spec.types;
    let columns: Vec<(String, Vec<f64>)> = spec
        .params
        .iter()
        .map(|(p, d)| {
            let u = rng.stratified_uniforms(n);
            (p.clone(), u.into_iter().map(|u| truncated_normal_quantile(u, d.mean, d.sd, d.min, d.max)).collect())
        })
        .collect();
    (0..n)
        .map(|k| SampledType {
            id: format!("{name}_{k:02}"),
            style: name.to_string(),
            car_follow_model: spec.car_follow_model.clone(),
            lane_change_model: spec.lane_change_model.clone(),
            params: columns.iter().map(|(p, v)| (p.clone(), v[k])).collect(),
        })
        .collect()
}

/// A route of the four ODs.
#[derive(Debug, Clone)]
pub struct OdRoute {
    /// "main_main", "main_off", "on_main" or "on_off".
    pub od: &'static str,
    pub edges: Vec<String>,
}

/// Demand could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum DemandError {
    #[error("{net}: no route from edge `{from}` to edge `{to}` for OD {od}")]
    NoRoute { net: String, od: &'static str, from: String, to: String },
    #[error("a run of {end_s} s of simulated time at {flow_vph:.0} veh/h would be {vehicles:.3e} vehicles; at most {MAX_RUN_S} s and {MAX_VEHICLES} vehicles per run")]
    TooLong { end_s: f64, flow_vph: f64, vehicles: f64 },
}

pub use super::scenario::MAX_RUN_S;
/// The most vehicles one run's route file holds.
pub const MAX_VEHICLES: f64 = 2.0e6;

/// Refuses a run of `end_s` at `flows` whose departures would not fit the bounds above, before
/// they are generated (each is allocated).
pub(crate) fn check_run_size(flows: &OdFlows, end_s: f64) -> Result<(), DemandError> {
    let flow_vph = flows.total();
    let vehicles = flow_vph * end_s / 3600.0;
    if !((0.0..=MAX_RUN_S).contains(&end_s) && vehicles.is_finite() && vehicles <= MAX_VEHICLES) {
        return Err(DemandError::TooLong { end_s, flow_vph, vehicles });
    }
    Ok(())
}

/// Shortest edge path (by edge count) through the connections.
fn edge_path(net: &Network, from: &str, to: &str) -> Option<Vec<String>> {
    let mut next: HashMap<&str, Vec<&str>> = HashMap::new();
    for c in &net.connections {
        if !c.from_edge.starts_with(':') && !c.to_edge.starts_with(':') {
            next.entry(c.from_edge.as_str()).or_default().push(c.to_edge.as_str());
        }
    }
    let mut prev: HashMap<&str, &str> = HashMap::new();
    let mut seen: HashSet<&str> = HashSet::from([from]);
    let mut queue = VecDeque::from([from]);
    while let Some(e) = queue.pop_front() {
        if e == to {
            let mut path = vec![to.to_string()];
            let mut cur = to;
            while let Some(&p) = prev.get(cur) {
                path.push(p.to_string());
                cur = p;
            }
            path.reverse();
            return Some(path);
        }
        for &n in next.get(e).map(|v| v.as_slice()).unwrap_or(&[]) {
            if seen.insert(n) {
                prev.insert(n, e);
                queue.push_back(n);
            }
        }
    }
    None
}

/// The four OD routes of the corridor (origins: first main edge and first on-ramp edge;
/// destinations: last main edge and last off-ramp edge).
pub fn od_routes(world: &World) -> Result<Vec<OdRoute>, DemandError> {
    let spec = &world.corridor.spec;
    let net = world.corridor.network();
    let main_in = spec.main_edges.first().unwrap().clone();
    let main_out = spec.main_edges.last().unwrap().clone();
    let on_in = spec.on_ramp_edges.first().cloned().unwrap_or_default();
    let off_out = spec.off_ramp_edges.last().cloned().unwrap_or_default();
    let pairs: [(&'static str, &String, &String); 4] =
        [("main_main", &main_in, &main_out), ("main_off", &main_in, &off_out), ("on_main", &on_in, &main_out), ("on_off", &on_in, &off_out)];
    pairs
        .into_iter()
        .map(|(od, from, to)| {
            edge_path(net, from, to).map(|edges| OdRoute { od, edges }).ok_or_else(|| DemandError::NoRoute {
                net: net.file.display().to_string(),
                od,
                from: from.clone(),
                to: to.clone(),
            })
        })
        .collect()
}

/// One generated vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Departure {
    pub id: String,
    pub od: &'static str,
    pub type_id: String,
    /// Departure time (s).
    pub depart_s: f64,
}

/// Departure times of one OD flow over [0, end_s) (s, sorted).
pub(crate) fn departure_times(flow_vph: f64, end_s: f64, arrivals: Arrivals, interval_s: f64, rng: &mut Rng) -> Vec<f64> {
    let rate = flow_vph / 3600.0;
    let mut times = Vec::new();
    match arrivals {
        Arrivals::Poisson => {
            let mut t = 0.0;
            loop {
                t += -(1.0 - rng.uniform()).ln() / rate;
                if t >= end_s {
                    break;
                }
                times.push(t);
            }
        }
        Arrivals::ExactCount => {
            // Cumulative rounding keeps the total right without bias.
            let mut begin = 0.0;
            let mut done = 0i64;
            while begin < end_s {
                let end = (begin + interval_s).min(end_s);
                let target = (rate * end).round() as i64;
                let n = (target - done).max(0);
                let mut block: Vec<f64> = (0..n).map(|_| begin + rng.uniform() * (end - begin)).collect();
                block.sort_by(f64::total_cmp);
                times.extend(block);
                done = target;
                begin = end;
            }
        }
    }
    times
}

/// The vehicles of one run of `case` (flows `flows`) until `end_s`, deterministic per seed.
pub fn departures(world: &World, case: &CaseSpec, flows: &OdFlows, types: &[SampledType], end_s: f64, seed: u64) -> Vec<Departure> {
    let demand = &world.spec.demand;
    let mut rng = Rng::new(seed, "demand");
    let total_share: f64 = case.mix.values().sum();
    let mut out = Vec::new();
    for (od, q) in flows.entries() {
        let times = departure_times(q, end_s, demand.arrivals, demand.interval_s, &mut rng);
        for (k, t) in times.into_iter().enumerate() {
            // Style by share, then a type of that style uniformly.
            let mut u = rng.uniform() * total_share;
            let mut style = case.mix.keys().next().unwrap();
            for (name, share) in &case.mix {
                style = name;
                if u < *share {
                    break;
                }
                u -= share;
            }
            let of_style: Vec<&SampledType> = types.iter().filter(|t| &t.style == style).collect();
            let ty = of_style[((rng.uniform() * of_style.len() as f64) as usize).min(of_style.len() - 1)];
            out.push(Departure { id: format!("{od}.{k}"), od, type_id: ty.id.clone(), depart_s: t });
        }
    }
    out.sort_by(|a, b| a.depart_s.total_cmp(&b.depart_s).then(a.id.cmp(&b.id)));
    out
}

/// The types of all styles a case uses (sampled with `seed`).
pub fn case_types(world: &World, case: &CaseSpec, seed: u64) -> Vec<SampledType> {
    case.mix.iter().filter(|(_, &share)| share > 0.0).flat_map(|(name, _)| sample_style(name, &world.spec.styles[name], seed)).collect()
}

/// The SUMO route file text: vTypes, a `background` vTypeDistribution weighted by the case
/// mix (for vehicles added at run time), the OD routes and the vehicles.
pub fn route_file_xml(world: &World, case: &CaseSpec, types: &[SampledType], routes: &[OdRoute], vehicles: &[Departure]) -> String {
    let mut x = String::new();
    let _ = writeln!(x, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>");
    let _ = writeln!(
        x,
        "<!-- mpcformer demand: world {}, case {} (v/c {}) -->",
        xml_comment(&world.file.display().to_string()),
        xml_comment(&case.name),
        case.vc
    );
    let _ = writeln!(x, "<routes>");
    let total_share: f64 = case.mix.values().sum();
    for t in types {
        let _ = write!(
            x,
            "    <vType id=\"{}\" vClass=\"passenger\" carFollowModel=\"{}\" laneChangeModel=\"{}\"",
            esc(&t.id),
            esc(&t.car_follow_model),
            esc(&t.lane_change_model)
        );
        let has_speed_factor = t.params.iter().any(|(p, _)| p == "speedFactor");
        if !has_speed_factor {
            // Desired speeds come from the sampled desiredMaxSpeed, not a random speed factor.
            let _ = write!(x, " speedFactor=\"1\" speedDev=\"0\"");
        }
        for (p, v) in &t.params {
            // Parameter names are checked against STYLE_PARAMETERS at load.
            let _ = write!(x, " {p}=\"{v:.4}\"");
        }
        let _ = writeln!(x, "/>");
    }
    let _ = write!(x, "    <vTypeDistribution id=\"background\" vTypes=\"");
    let _ = write!(x, "{}", esc(&types.iter().map(|t| t.id.as_str()).collect::<Vec<_>>().join(" ")));
    let _ = write!(x, "\" probabilities=\"");
    let probs: Vec<String> = types
        .iter()
        .map(|t| {
            let n = types.iter().filter(|o| o.style == t.style).count() as f64;
            format!("{:.6}", case.mix[&t.style] / total_share / n)
        })
        .collect();
    let _ = writeln!(x, "{}\"/>", probs.join(" "));
    for r in routes {
        let _ = writeln!(x, "    <route id=\"{}\" edges=\"{}\"/>", r.od, esc(&r.edges.join(" ")));
    }
    let d = &world.spec.demand;
    for v in vehicles {
        let lane = if v.od.starts_with("main") { d.main_depart_lane.as_str() } else { "0" };
        let _ = writeln!(
            x,
            "    <vehicle id=\"{}\" type=\"{}\" route=\"{}\" depart=\"{:.2}\" departLane=\"{}\" departSpeed=\"{}\"/>",
            esc(&v.id),
            esc(&v.type_id),
            v.od,
            v.depart_s,
            esc(lane),
            esc(&d.depart_speed)
        );
    }
    let _ = writeln!(x, "</routes>");
    x
}

/// Writes the route file of one run of `case` (flows scaled by its v/c, types and departures
/// sampled with `seed`, vehicles until `end_s`) to `file`, and returns the vehicles. The route
/// ids are the OD names (`main_off` is the ego's route in the closed-loop test); vType
/// distribution `background` holds the case's driver mix.
pub fn write_route_file(world: &World, case: &CaseSpec, seed: u64, end_s: f64, file: &std::path::Path) -> Result<Vec<Departure>, WriteError> {
    let flows = world.case_flows(case);
    check_run_size(&flows, end_s)?;
    let types = case_types(world, case, seed);
    let routes = od_routes(world)?;
    let vehicles = departures(world, case, &flows, &types, end_s, seed);
    std::fs::write(file, route_file_xml(world, case, &types, &routes, &vehicles))
        .map_err(|source| WriteError::Io { file: file.to_path_buf(), source })?;
    Ok(vehicles)
}

/// A route file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error(transparent)]
    Demand(#[from] DemandError),
    #[error("cannot write {file}: {source}")]
    Io { file: std::path::PathBuf, source: std::io::Error },
}
