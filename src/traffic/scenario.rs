//! The world scenario file (`scenarios/us101_world.toml`): network, origin-destination demand at
//! the reference v/c, driver styles as parameter distributions, the cases (v/c x style mix),
//! and the calibrated overrides file written by `mpcformer calibrate --search`.
//!
//! Two stages (STYLE.md 8): [`WorldSpec`] is the file as written (serde), [`World::load`]
//! validates it into a [`World`] whose every error names the file and the field.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::road::{Corridor, RoadError};

/// A world file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("cannot read {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: field `{field}`: {message}")]
    Field { file: PathBuf, field: String, message: String },
    #[error("network of {file}: {source}")]
    Road { file: PathBuf, source: RoadError },
}

impl WorldError {
    /// The file the error is about.
    pub fn file(&self) -> &Path {
        match self {
            WorldError::Io { file, .. } | WorldError::Parse { file, .. } | WorldError::Field { file, .. } | WorldError::Road { file, .. } => file,
        }
    }
}

/// The longest run of the world's demand (s of simulated time: a day); its warm-up too.
pub const MAX_RUN_S: f64 = 86_400.0;

/// Origin-destination flows (veh/h).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdFlows {
    /// Main line in, main line out.
    pub main_main: f64,
    /// Main line in, off-ramp out (must weave right into the aux lane or use lane 0).
    pub main_off: f64,
    /// On-ramp in, main line out (must leave the aux lane to the left).
    pub on_main: f64,
    /// On-ramp in, off-ramp out (stays in the aux lane).
    pub on_off: f64,
}

impl OdFlows {
    pub(crate) fn scaled(&self, factor: f64) -> OdFlows {
        OdFlows { main_main: self.main_main * factor, main_off: self.main_off * factor, on_main: self.on_main * factor, on_off: self.on_off * factor }
    }

    pub fn total(&self) -> f64 {
        self.main_main + self.main_off + self.on_main + self.on_off
    }

    /// (name, flow) in a fixed order.
    pub fn entries(&self) -> [(&'static str, f64); 4] {
        [("main_main", self.main_main), ("main_off", self.main_off), ("on_main", self.on_main), ("on_off", self.on_off)]
    }
}

/// How departures are drawn within each demand interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arrivals {
    /// Poisson arrivals (exponential headways) at the OD rate.
    Poisson,
    /// The rounded expected count per interval, at uniformly random times within it (a Poisson
    /// process conditioned on its count; Vissim's "exact" vehicle input).
    ExactCount,
}

/// `[demand]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemandSpec {
    /// The v/c at which `od_vph` applies (NGSIM = 0.6 in the paper's Table 8).
    pub reference_vc: f64,
    /// OD flows at `reference_vc` (veh/h).
    pub od_vph: OdFlows,
    pub arrivals: Arrivals,
    /// Length of a demand interval for `exact_count` (s).
    pub interval_s: f64,
    /// SUMO departLane for main-line entries (e.g. "free", "random", "best").
    pub main_depart_lane: String,
    /// SUMO departSpeed for all entries (e.g. "max", "desired", "avg").
    pub depart_speed: String,
}

/// A truncated normal distribution of one vType parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamDist {
    pub mean: f64,
    #[serde(default)]
    pub sd: f64,
    #[serde(default = "neg_inf")]
    pub min: f64,
    #[serde(default = "pos_inf")]
    pub max: f64,
}

fn neg_inf() -> f64 {
    f64::NEG_INFINITY
}
fn pos_inf() -> f64 {
    f64::INFINITY
}

/// `[styles.<name>]`: a driver population.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StyleSpec {
    /// Number of vTypes sampled for the population.
    pub types: usize,
    /// Car-following model (SUMO carFollowModel), e.g. "Krauss", "IDM".
    pub car_follow_model: String,
    /// Lane-change model (SUMO laneChangeModel), e.g. "LC2013".
    pub lane_change_model: String,
    /// vType attribute -> distribution.
    pub params: BTreeMap<String, ParamDist>,
}

/// `[[cases]]`: one test case.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseSpec {
    pub name: String,
    /// Demand as a fraction of capacity; the OD flows scale by vc / reference_vc.
    pub vc: f64,
    /// Style name -> share of the vehicles (normalised).
    pub mix: BTreeMap<String, f64>,
}

/// The overrides file written by the calibration search (all fields optional).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibratedSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub od_vph: Option<OdFlows>,
    /// `boundary.speed_scale` (before the tables: TOML writes plain values first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boundary_speed_scale: Option<f64>,
    /// style -> parameter -> mean.
    #[serde(default)]
    pub style_means: BTreeMap<String, BTreeMap<String, f64>>,
    /// Free-form provenance (command, objective, date).
    #[serde(default)]
    pub provenance: BTreeMap<String, String>,
}

/// The world file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// corridor.toml of the network, relative to this file.
    pub corridor: String,
    /// The calibration targets file, relative to this file.
    pub calibration_targets: String,
    /// The calibrated overrides file (relative); absent file = no overrides.
    pub calibrated: String,
    /// The case the calibration runs.
    pub calibration_case: String,
    /// SUMO step (s).
    pub step_length_s: f64,
    /// Simulated time before measuring (s).
    pub warmup_s: f64,
    /// How long a background lane change moves laterally (SUMO `--lanechange.duration`, s;
    /// 0 = instantaneous). The same for calibration runs, recordings and episodes.
    pub lane_change_duration_s: f64,
    /// The downstream boundary (absent: free outflow).
    #[serde(default)]
    pub boundary: Option<BoundarySpec>,
    pub demand: DemandSpec,
    pub styles: BTreeMap<String, StyleSpec>,
    pub cases: Vec<CaseSpec>,
    /// What `mpcformer calibrate --search` tunes.
    #[serde(default)]
    pub search: Option<SearchSpec>,
}

/// `[boundary]`: the downstream boundary condition. A variable speed sign on `edges` (downstream
/// of the study section) whose speed follows a measured speed series over time (NGSIM's most
/// downstream cells), times `speed_scale`. The same at every v/c: it stands for the road
/// downstream, not for the demand.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundarySpec {
    /// CSV `time_s,speed_mps` (time from the start of the measured period), relative to the world file.
    pub speed_file: String,
    /// Edges whose lanes get the sign (SUMO edge ids).
    pub edges: Vec<String>,
    /// Factor on the measured speeds (calibrated).
    pub speed_scale: f64,
    /// Lowest speed the sign shows (m/s).
    pub min_speed_mps: f64,
}

/// `[search]`: the parameter vector of the calibration search.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchSpec {
    pub params: Vec<SearchParam>,
}

/// One searched parameter: `style.<style>.<vType attribute>` (the distribution's mean),
/// `boundary.speed_scale`, or `od.on_off_share` (share of the on-ramp flow that leaves by the off-ramp, keeping the four
/// entrance/exit totals).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchParam {
    pub path: String,
    /// Initial simplex step.
    pub step: f64,
    pub min: f64,
    pub max: f64,
}

/// vType attributes a style may set (SUMO names).
pub(crate) const STYLE_PARAMETERS: &[&str] = &[
    "accel",
    "decel",
    "emergencyDecel",
    "apparentDecel",
    "tau",
    "minGap",
    "sigma",
    "desiredMaxSpeed",
    "maxSpeed",
    "speedFactor",
    "length",
    "width",
    "actionStepLength",
    "delta",
    "stepping",
    "lcStrategic",
    "lcCooperative",
    "lcSpeedGain",
    "lcKeepRight",
    "lcAssertive",
    "lcLookaheadLeft",
    "lcSpeedGainRight",
    "lcOvertakeRight",
    "lcSpeedGainLookahead",
    "lcCooperativeSpeed",
    "lcStrategicLookahead",
    "lcMaxSpeedLatStanding",
    "lcSigma",
    "jmIgnoreFoeProb",
];

/// The validated world.
#[derive(Debug, Clone)]
pub struct World {
    pub file: PathBuf,
    pub spec: WorldSpec,
    pub corridor: Corridor,
    pub targets_file: PathBuf,
    pub calibrated_file: PathBuf,
    /// Whether the calibrated file existed and was applied.
    pub calibrated_applied: bool,
    /// The boundary's measured speed series (time from the measured period's start s, m/s).
    pub boundary_series: Vec<(f64, f64)>,
}

/// `<repo>/scenarios/us101_world.toml`.
pub fn us101_world_file() -> PathBuf {
    crate::tools::project_file("scenarios/us101_world.toml")
}

impl World {
    /// Reads, applies the calibrated overrides and validates a world file.
    pub fn load(file: &Path) -> Result<Self, WorldError> {
        let text = std::fs::read_to_string(file).map_err(|source| WorldError::Io { file: file.to_path_buf(), source })?;
        let mut spec: WorldSpec = toml::from_str(&text).map_err(|e| toml_error(file, &text, &e))?;
        // Absolute, so SUMO (run in its own folder) finds the files.
        let file = &file.canonicalize().map_err(|source| WorldError::Io { file: file.to_path_buf(), source })?;
        let dir = file.parent().unwrap_or(Path::new("."));
        let calibrated_file = dir.join(&spec.calibrated);
        let mut calibrated_applied = false;
        if calibrated_file.exists() {
            let cal = load_calibrated(&calibrated_file)?;
            apply_calibrated(&mut spec, &cal, &calibrated_file)?;
            calibrated_applied = true;
        }
        validate(&spec, file)?;
        let corridor_file = dir.join(&spec.corridor);
        let corridor = Corridor::load(&corridor_file).map_err(|source| WorldError::Road { file: file.to_path_buf(), source })?;
        let targets_file = dir.join(&spec.calibration_targets);
        let boundary_series = match &spec.boundary {
            Some(b) => load_speed_series(&dir.join(&b.speed_file), file)?,
            None => Vec::new(),
        };
        if let Some(b) = &spec.boundary {
            for (i, e) in b.edges.iter().enumerate() {
                if corridor.network().edge(e).is_none() {
                    return Err(field(file, format!("boundary.edges[{i}]"), format!("no edge `{e}` in the network")));
                }
            }
        }
        Ok(World { file: file.to_path_buf(), spec, corridor, targets_file, calibrated_file, calibrated_applied, boundary_series })
    }

    /// The case called `name`.
    pub fn case(&self, name: &str) -> Result<&CaseSpec, WorldError> {
        self.spec.cases.iter().find(|c| c.name == name).ok_or_else(|| WorldError::Field {
            file: self.file.clone(),
            field: "cases".into(),
            message: format!("no case named `{name}` (known: {})", self.spec.cases.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")),
        })
    }

    /// OD flows of a case: the reference flows scaled by vc / reference_vc (veh/h).
    pub fn case_flows(&self, case: &CaseSpec) -> OdFlows {
        self.spec.demand.od_vph.scaled(case.vc / self.spec.demand.reference_vc)
    }

    /// The capacity the reference v/c implies: total reference demand / reference_vc (veh/h).
    pub fn implied_capacity_vph(&self) -> f64 {
        self.spec.demand.od_vph.total() / self.spec.demand.reference_vc
    }

    /// The network file.
    pub fn net_file(&self) -> &Path {
        &self.corridor.net_file
    }
}

/// Reads a `time_s,speed_mps` CSV (header line, times increasing, speeds >= 0).
fn load_speed_series(csv: &Path, world_file: &Path) -> Result<Vec<(f64, f64)>, WorldError> {
    let text = std::fs::read_to_string(csv).map_err(|source| WorldError::Io { file: csv.to_path_buf(), source })?;
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1).filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |m: &str| WorldError::Parse { file: csv.to_path_buf(), message: format!("line {}: {m}", i + 1) };
        let (t, v) = line.split_once(',').ok_or_else(|| bad("expected `time_s,speed_mps`"))?;
        let t: f64 = t.trim().parse().map_err(|_| bad("time_s is not a number"))?;
        let v: f64 = v.trim().parse().map_err(|_| bad("speed_mps is not a number"))?;
        if !(t.is_finite() && v.is_finite() && v >= 0.0) || out.last().is_some_and(|&(t0, _)| t <= t0) {
            return Err(bad("times must increase and speeds be >= 0"));
        }
        out.push((t, v));
    }
    if out.is_empty() {
        return Err(field(world_file, "boundary.speed_file", format!("{} has no rows", csv.display())));
    }
    Ok(out)
}

/// Reads a calibrated overrides file.
pub(crate) fn load_calibrated(file: &Path) -> Result<CalibratedSpec, WorldError> {
    let text = std::fs::read_to_string(file).map_err(|source| WorldError::Io { file: file.to_path_buf(), source })?;
    toml::from_str(&text).map_err(|e| toml_error(file, &text, &e))
}

/// A TOML error of `file` (its `text`) as "line L, column C: message", without the excerpt of
/// the line that toml's own text adds (the file may not be TOML at all).
pub(crate) fn toml_error(file: &Path, text: &str, e: &toml::de::Error) -> WorldError {
    let message = match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rfind('\n').map_or(before.len(), |i| before.len() - i - 1) + 1;
            format!("line {line}, column {column}: {}", e.message())
        }
        None => e.message().to_string(),
    };
    WorldError::Parse { file: file.to_path_buf(), message }
}

/// Applies calibrated overrides to a spec (OD flows, style parameter means).
pub(crate) fn apply_calibrated(spec: &mut WorldSpec, cal: &CalibratedSpec, file: &Path) -> Result<(), WorldError> {
    if let Some(od) = cal.od_vph {
        spec.demand.od_vph = od;
    }
    if let Some(scale) = cal.boundary_speed_scale {
        let b = spec.boundary.as_mut().ok_or_else(|| WorldError::Field {
            file: file.to_path_buf(),
            field: "boundary_speed_scale".into(),
            message: "the world has no [boundary]".into(),
        })?;
        b.speed_scale = scale;
    }
    for (style, means) in &cal.style_means {
        let st = spec.styles.get_mut(style).ok_or_else(|| WorldError::Field {
            file: file.to_path_buf(),
            field: format!("style_means.{style}"),
            message: "unknown style".into(),
        })?;
        for (param, &mean) in means {
            let dist = st.params.get_mut(param).ok_or_else(|| WorldError::Field {
                file: file.to_path_buf(),
                field: format!("style_means.{style}.{param}"),
                message: "the style has no such parameter".into(),
            })?;
            dist.mean = mean;
        }
    }
    Ok(())
}

fn field(file: &Path, field: impl Into<String>, message: impl Into<String>) -> WorldError {
    WorldError::Field { file: file.to_path_buf(), field: field.into(), message: message.into() }
}

/// Checks every number and name; errors name the field.
/// What a case or style name may contain.
pub(crate) const SAFE_NAME_RULE: &str = "1 to 64 characters of A-Z, a-z, 0-9, '_', '-' and '.', not starting with '.'";

/// Whether `name` may become part of a file name: [`SAFE_NAME_RULE`] (no separators, no `..`).
pub(crate) fn safe_name(name: &str) -> bool {
    (1..=64).contains(&name.len()) && !name.starts_with('.') && name.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(&b))
}

/// The largest v/c of a case (the world's v/c 0.8 is already oversaturated; beyond 2 the
/// demand is not traffic this corridor can hold).
pub const VC_MAX: f64 = 2.0;

pub fn validate(spec: &WorldSpec, file: &Path) -> Result<(), WorldError> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(field(file, name, format!("must be a positive number, got {v}")))
        }
    };
    positive("step_length_s", spec.step_length_s)?;
    if !(spec.warmup_s.is_finite() && spec.warmup_s >= 0.0 && spec.warmup_s <= MAX_RUN_S) {
        return Err(field(file, "warmup_s", format!("must be in [0, {}] s, got {}", MAX_RUN_S, spec.warmup_s)));
    }
    if !(spec.lane_change_duration_s.is_finite() && spec.lane_change_duration_s >= 0.0) {
        return Err(field(file, "lane_change_duration_s", format!("must be >= 0, got {}", spec.lane_change_duration_s)));
    }
    if let Some(b) = &spec.boundary {
        positive("boundary.speed_scale", b.speed_scale)?;
        positive("boundary.min_speed_mps", b.min_speed_mps)?;
        if b.edges.is_empty() {
            return Err(field(file, "boundary.edges", "needs at least one edge"));
        }
    }
    positive("demand.reference_vc", spec.demand.reference_vc)?;
    positive("demand.interval_s", spec.demand.interval_s)?;
    for (name, q) in spec.demand.od_vph.entries() {
        positive(&format!("demand.od_vph.{name}"), q)?;
    }
    if spec.styles.is_empty() {
        return Err(field(file, "styles", "at least one style is needed"));
    }
    for (name, st) in &spec.styles {
        if !safe_name(name) {
            return Err(field(file, format!("styles.{name}"), format!("style names are used in file names: {SAFE_NAME_RULE}")));
        }
        if st.types == 0 {
            return Err(field(file, format!("styles.{name}.types"), "must be at least 1"));
        }
        for (param, d) in &st.params {
            let f = format!("styles.{name}.params.{param}");
            if !STYLE_PARAMETERS.contains(&param.as_str()) {
                return Err(field(file, f, format!("not a vType parameter this project sets (known: {})", STYLE_PARAMETERS.join(", "))));
            }
            if !(d.mean.is_finite() && d.sd.is_finite() && d.sd >= 0.0) || d.min > d.max || d.mean < d.min || d.mean > d.max {
                return Err(field(
                    file,
                    f,
                    format!("needs a finite mean within [min, max] and sd >= 0 (mean {}, sd {}, min {}, max {})", d.mean, d.sd, d.min, d.max),
                ));
            }
        }
    }
    let mut names = std::collections::HashSet::new();
    for (i, case) in spec.cases.iter().enumerate() {
        let at = format!("cases[{i}] ({})", case.name);
        if !names.insert(case.name.clone()) {
            return Err(field(file, format!("{at}.name"), "duplicate case name"));
        }
        if !safe_name(&case.name) {
            return Err(field(file, format!("{at}.name"), format!("case names are used in file names: {SAFE_NAME_RULE}")));
        }
        if !(case.vc.is_finite() && case.vc > 0.0 && case.vc <= VC_MAX) {
            return Err(field(file, format!("{at}.vc"), format!("v/c must be > 0 and at most {VC_MAX}, got {}", case.vc)));
        }
        if case.mix.is_empty() {
            return Err(field(file, format!("{at}.mix"), "needs at least one style"));
        }
        for (style, &share) in &case.mix {
            if !spec.styles.contains_key(style) {
                return Err(field(
                    file,
                    format!("{at}.mix.{style}"),
                    format!("unknown style `{style}` (known: {})", spec.styles.keys().cloned().collect::<Vec<_>>().join(", ")),
                ));
            }
            if !(share.is_finite() && share >= 0.0) {
                return Err(field(file, format!("{at}.mix.{style}"), "share must be >= 0"));
            }
        }
        if case.mix.values().sum::<f64>() <= 0.0 {
            return Err(field(file, format!("{at}.mix"), "shares sum to zero"));
        }
    }
    if !spec.cases.iter().any(|c| c.name == spec.calibration_case) {
        return Err(field(file, "calibration_case", format!("no case named `{}`", spec.calibration_case)));
    }
    Ok(())
}
