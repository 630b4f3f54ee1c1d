//! The off-ramp scenario file (`scenarios/offramp.toml`): which world, which cases, how many
//! episodes, and how one episode runs. Two stages: the serde spec as written, then
//! [`OffRampScenario::load`] resolves and validates it into runtime values before any work.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::traffic::{Grid, GridCell, World, WorldError};

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffRampSpec {
    /// The world file (network, demand, styles, cases), relative to this file.
    pub world: String,
    /// Case names of the world to run (default: all of them).
    #[serde(default)]
    pub cases: Vec<String>,
    /// Episodes per case and planner (the paper: 100).
    pub episodes_per_case: u32,
    /// Base seed from which every episode's seed is derived.
    pub base_seed: u64,
    pub episode: EpisodeSpec,
}

/// How one episode runs.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSpec {
    /// Simulated time before the ego is inserted (s): traffic reaches steady state.
    pub warmup_s: f64,
    /// Longest time from the ego's insertion to reaching the off-ramp (s).
    pub time_limit_s: f64,
    /// Planning interval (s); must equal the model step [`crate::scene::MODEL_STEP_S`] (0.2 s).
    pub planning_interval_s: f64,
    /// Radius of the ego's context subscription (m); must exceed the neighbour range.
    pub context_range_m: f64,
    /// Neighbours farther than this along s leave their slot empty (m).
    pub neighbour_range_m: f64,
    /// The ego has missed the exit once it is this far (m) past the start of the off-ramp
    /// without being on it.
    pub missed_exit_margin_m: f64,
    /// Longest wait for SUMO to find room for the ego at its start (s).
    pub insert_timeout_s: f64,
    /// The ego's desired speed for every planner, the NS speed governor and the Gymnasium
    /// reward: `"limit"` (the default, also when absent) for the speed limit of the road at the
    /// ego, or a number of m/s, capped at that limit. Applied by
    /// [`crate::scene::RoadFacts::desired_speed_mps`], the one rule.
    #[serde(default)]
    pub ego_desired_speed_mps: DesiredSpeed,
    /// Use SUMO's sublane model (`--lateral-resolution`, m); 0 = off.
    #[serde(default)]
    pub lateral_resolution_m: f64,
}

/// The scenario's desired-speed setting (`episode.ego_desired_speed_mps`): the road's speed
/// limit, or a number of m/s (capped at the limit where it is applied). Written in the file as
/// `"limit"` or a number; serialised the same way (the fingerprint's case part).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum DesiredSpeed {
    /// The speed limit of the road at the ego (the default).
    #[default]
    Limit,
    /// This many m/s, capped at the speed limit.
    Mps(f64),
}

impl DesiredSpeed {
    /// The setting as [`crate::scene::RoadFacts::desired_speed_mps`] takes it (m/s; `None`: the
    /// speed limit).
    pub fn setting_mps(self) -> Option<f64> {
        match self {
            Self::Limit => None,
            Self::Mps(v) => Some(v),
        }
    }
}

impl serde::Serialize for DesiredSpeed {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Limit => s.serialize_str("limit"),
            Self::Mps(v) => s.serialize_f64(*v),
        }
    }
}

impl<'de> Deserialize<'de> for DesiredSpeed {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Written {
            Number(f64),
            Word(String),
        }
        match Written::deserialize(d).map_err(|_| serde::de::Error::custom("ego_desired_speed_mps: expected \"limit\" or a number of m/s"))? {
            Written::Number(v) => Ok(Self::Mps(v)),
            Written::Word(w) if w == "limit" => Ok(Self::Limit),
            Written::Word(w) => Err(serde::de::Error::custom(format!("ego_desired_speed_mps: expected \"limit\" or a number of m/s, got \"{w}\""))),
        }
    }
}

/// The longest warm-up, time limit or insertion wait of an episode (s of simulated time).
pub const MAX_EPISODE_PART_S: f64 = 3600.0;

/// A problem with the scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error("{file}:{line}:{column}: {message}")]
    Parse { file: PathBuf, line: usize, column: usize, message: String },
    #[error("{file}: field `{field}`: {message}")]
    Field { file: PathBuf, field: &'static str, message: String },
    #[error("{file}: unknown case `{case}` (the world {world} has: {known})")]
    UnknownCase { file: PathBuf, case: String, world: PathBuf, known: String },
    #[error(transparent)]
    World(#[from] WorldError),
    /// The file the scenario's `world` names cannot be read or is not a world file.
    #[error("{file}: field `world` names {world}, which is not a readable world file: {source}")]
    WorldFile { file: PathBuf, world: String, source: WorldError },
    #[error("grid cell `{cell}`: {message}")]
    GridCell { cell: String, message: String },
}

/// A resolved scenario.
#[derive(Debug, Clone)]
pub struct OffRampScenario {
    pub file: PathBuf,
    pub spec: OffRampSpec,
    pub world: World,
    /// The cases to run, in order.
    pub cases: Vec<String>,
    /// The cells of the cases generated from a grid ([`OffRampScenario::with_grid`]); empty
    /// for a scenario as loaded.
    pub grid_cells: Vec<GridCell>,
}

/// `<repo>/scenarios/offramp.toml`.
pub fn offramp_scenario_file() -> PathBuf {
    crate::tools::project_file("scenarios/offramp.toml")
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rfind('\n').map_or(before.len(), |i| before.len() - i - 1) + 1;
    (line, column)
}

impl OffRampScenario {
    /// Reads, resolves and validates a scenario file.
    pub fn load(file: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(file).map_err(|source| ScenarioError::Io { file: file.into(), source })?;
        let spec: OffRampSpec = toml::from_str(&text).map_err(|e| {
            let (line, column) = e.span().map(|s| line_col(&text, s.start)).unwrap_or((0, 0));
            ScenarioError::Parse { file: file.into(), line, column, message: e.message().to_string() }
        })?;
        let field = |field: &'static str, message: String| ScenarioError::Field { file: file.into(), field, message };
        let ep = &spec.episode;
        let positive = [
            ("episode.warmup_s", ep.warmup_s),
            ("episode.time_limit_s", ep.time_limit_s),
            ("episode.planning_interval_s", ep.planning_interval_s),
            ("episode.context_range_m", ep.context_range_m),
            ("episode.neighbour_range_m", ep.neighbour_range_m),
            ("episode.insert_timeout_s", ep.insert_timeout_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(field(name, format!("must be a positive number, got {v}")));
            }
        }
        if let DesiredSpeed::Mps(v) = ep.ego_desired_speed_mps {
            if !(v.is_finite() && v > 0.0) {
                return Err(field("episode.ego_desired_speed_mps", format!("must be \"limit\" or a positive number of m/s, got {v}")));
            }
        }
        // An episode's route file holds its whole demand: bounded before it is generated.
        let durations =
            [("episode.warmup_s", ep.warmup_s), ("episode.time_limit_s", ep.time_limit_s), ("episode.insert_timeout_s", ep.insert_timeout_s)];
        for (name, v) in durations {
            if v > MAX_EPISODE_PART_S {
                return Err(field(name, format!("must be at most {MAX_EPISODE_PART_S} s (an hour of simulated time), got {v}")));
            }
        }
        // The social model, the scene histories and the MPC are discretised at the model step;
        // the planner would otherwise apply each plan for a different time than it predicted.
        let model_step = crate::scene::MODEL_STEP_S;
        if (ep.planning_interval_s - model_step).abs() > 1e-9 {
            return Err(field(
                "episode.planning_interval_s",
                format!("must equal the model step {model_step} s (the MPC and the social model run at it), got {}", ep.planning_interval_s),
            ));
        }
        if !(ep.missed_exit_margin_m.is_finite() && ep.missed_exit_margin_m >= 0.0) {
            return Err(field("episode.missed_exit_margin_m", "must be >= 0".into()));
        }
        if !(ep.lateral_resolution_m.is_finite() && ep.lateral_resolution_m >= 0.0) {
            return Err(field("episode.lateral_resolution_m", "must be >= 0".into()));
        }
        if ep.context_range_m <= ep.neighbour_range_m {
            return Err(field("episode.context_range_m", "must exceed episode.neighbour_range_m".into()));
        }
        if spec.episodes_per_case == 0 {
            return Err(field("episodes_per_case", "must be at least 1".into()));
        }
        let world_file = file.parent().unwrap_or(Path::new(".")).join(&spec.world);
        let world = World::load(&world_file).map_err(|e| match e {
            WorldError::Io { .. } | WorldError::Parse { .. } if e.file() == world_file.as_path() => {
                ScenarioError::WorldFile { file: file.into(), world: format!("\"{}\"", spec.world), source: e }
            }
            other => ScenarioError::World(other),
        })?;
        let step = world.spec.step_length_s;
        let ratio = ep.planning_interval_s / step;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio.round() < 1.0 {
            return Err(field("episode.planning_interval_s", format!("must be a multiple of the world's step {step} s")));
        }
        if ep.lateral_resolution_m > 0.0 {
            if let Some((name, _)) = world.spec.styles.iter().find(|(_, st)| st.lane_change_model == "LC2013") {
                return Err(field(
                    "episode.lateral_resolution_m",
                    format!("the sublane model needs lane-change model SL2015, but style `{name}` of {} uses LC2013", world_file.display()),
                ));
            }
        }
        let known: Vec<String> = world.spec.cases.iter().map(|c| c.name.clone()).collect();
        let cases = if spec.cases.is_empty() { known.clone() } else { spec.cases.clone() };
        for c in &cases {
            if !known.contains(c) {
                return Err(ScenarioError::UnknownCase { file: file.into(), case: c.clone(), world: world_file.clone(), known: known.join(", ") });
            }
        }
        Ok(Self { file: file.into(), spec, world, cases, grid_cells: Vec::new() })
    }

    /// This scenario with the cells of `grid` as its cases: each cell's case
    /// ([`GridCell::case_spec`]) is appended to the world's cases, so everything that looks a
    /// case up by name (`World::case`, [`Self::describe`], episodes, warm states, replay) finds
    /// it, and the cases to run become the cells, in the grid's order (instead of the
    /// scenario's). Fails when a cell needs a style the world lacks or has the name of a case
    /// the world already has.
    pub fn with_grid(mut self, grid: &Grid) -> Result<Self, ScenarioError> {
        let cells = grid.cells();
        self.cases.clear();
        for cell in cells {
            let spec = cell.case_spec();
            let err = |message: String| ScenarioError::GridCell { cell: spec.name.clone(), message };
            if let Some(style) = spec.mix.keys().find(|s| !self.world.spec.styles.contains_key(*s)) {
                let known: Vec<&str> = self.world.spec.styles.keys().map(String::as_str).collect();
                return Err(err(format!(
                    "its mix needs style `{style}`, which the world {} lacks (it has: {}); a grid's aggressive share a is the mix {{aggressive: a, normal: 1 - a}}",
                    self.world.file.display(),
                    known.join(", ")
                )));
            }
            if self.world.spec.cases.iter().any(|c| c.name == spec.name) {
                return Err(err(format!("the world {} already has a case of that name", self.world.file.display())));
            }
            self.cases.push(spec.name.clone());
            self.world.spec.cases.push(spec);
            self.grid_cells.push(cell);
        }
        Ok(self)
    }

    /// The grid cell a case was generated from (`None` for the world's named cases).
    pub fn grid_cell(&self, case: &str) -> Option<&GridCell> {
        self.grid_cells.iter().find(|c| c.name() == case)
    }

    /// What the NS policy's observation needs from this scenario: the off-ramp's start (s, m;
    /// infinite on a corridor without one) and the neighbour range.
    pub fn policy_observation(&self) -> crate::model::policy::PolicyObservation {
        let exit_start_s_m = self.world.corridor.lane_range(crate::road::CorridorLane::OffRamp).map_or(f64::INFINITY, |r| r.0);
        crate::model::policy::PolicyObservation { exit_start_s_m, neighbour_range_m: self.spec.episode.neighbour_range_m }
    }

    /// What every planner is built from ([`crate::planner::registry::build`]): the desired-speed
    /// setting and the `ns` observation's facts.
    pub fn planner_context(&self) -> crate::planner::PlannerContext {
        crate::planner::PlannerContext {
            desired_speed_setting_mps: self.spec.episode.ego_desired_speed_mps.setting_mps(),
            policy_observation: self.policy_observation(),
        }
    }

    /// (v/c, style name) of a case: the style is the mix's only style, or "mixed".
    pub(crate) fn describe(&self, case: &str) -> (f64, String) {
        match self.world.case(case) {
            Ok(c) => {
                let styles: Vec<&String> = c.mix.iter().filter(|(_, s)| **s > 0.0).map(|(n, _)| n).collect();
                let style = if styles.len() == 1 { styles[0].clone() } else { "mixed".to_string() };
                (c.vc, style)
            }
            Err(_) => (f64::NAN, "unknown".into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_scenario_loads_with_the_six_cases() {
        let s = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        assert_eq!(s.cases, vec!["case1", "case2", "case3", "case4", "case5", "case6"]);
        assert_eq!(s.describe("case2"), (0.6, "aggressive".to_string()));
        assert_eq!(s.describe("case4"), (0.4, "normal".to_string()));
    }

    /// Issue 29: grid cells are cases like the world's own: found by name, described, and at
    /// Table 8's points the same v/c and mix as the named case.
    #[test]
    fn grid_cells_become_the_cases_of_the_scenario() {
        let s = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        let grid = Grid::parse("0.6,0.4", "0.5,1").unwrap();
        let g = s.clone().with_grid(&grid).unwrap();
        assert_eq!(g.cases, vec!["vc0.40_agg0.50", "vc0.40_agg1.00", "vc0.60_agg0.50", "vc0.60_agg1.00"]);
        assert_eq!(g.world.spec.cases.len(), s.world.spec.cases.len() + 4, "appended to the world's cases");
        assert_eq!(g.describe("vc0.40_agg0.50"), (0.4, "mixed".to_string()));
        assert_eq!(g.describe("vc0.60_agg1.00"), (0.6, "aggressive".to_string()));
        let (cell, case2) = (g.world.case("vc0.60_agg1.00").unwrap(), g.world.case("case2").unwrap());
        assert_eq!((cell.vc, &cell.mix), (case2.vc, &case2.mix), "Table 8's case2 is the cell (0.6, 1)");
        assert_eq!(g.grid_cell("vc0.40_agg0.50").map(|c| c.aggressive_share), Some(0.5));
        assert_eq!(g.grid_cell("case1"), None);
        assert_eq!(s.grid_cell("vc0.40_agg0.50"), None);
        // A world without the styles a cell needs.
        let mut no_normal = s.clone();
        no_normal.world.spec.styles.remove("normal");
        let e = no_normal.clone().with_grid(&grid).unwrap_err().to_string();
        assert!(e.starts_with("grid cell `vc0.40_agg0.50`: its mix needs style `normal`") && e.contains("it has: aggressive"), "{e}");
        assert!(no_normal.with_grid(&Grid::parse("0.4", "1").unwrap()).is_ok(), "share 1 needs no normal drivers");
        let e = g.with_grid(&Grid::parse("0.4", "0.5").unwrap()).unwrap_err().to_string();
        assert!(e.contains("already has a case of that name"), "{e}");
    }

    /// Issue 28: the desired speed is the road's limit unless the scenario names a number;
    /// `"limit"` and an absent setting are the same, anything else is refused naming the field.
    #[test]
    fn the_desired_speed_setting_is_the_limit_by_default_or_a_positive_number() {
        let shipped = OffRampScenario::load(&offramp_scenario_file()).unwrap();
        assert_eq!(shipped.spec.episode.ego_desired_speed_mps, DesiredSpeed::Limit, "the shipped scenario drives at the limit");
        assert_eq!(shipped.planner_context().desired_speed_setting_mps, None);
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("s.toml");
        let good = std::fs::read_to_string(offramp_scenario_file()).unwrap();
        let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/us101_world.toml");
        let text = good.replace("world = \"us101_world.toml\"", &format!("world = \"{}\"", world.display()));
        let line = text.lines().find(|l| l.starts_with("ego_desired_speed_mps")).expect("the shipped file sets it").to_string();
        let with = |setting: &str| {
            let t = if setting.is_empty() { text.replace(&line, "") } else { text.replace(&line, &format!("ego_desired_speed_mps = {setting}")) };
            std::fs::write(&f, t).unwrap();
            OffRampScenario::load(&f).map(|s| (s.spec.episode.ego_desired_speed_mps, s.planner_context().desired_speed_setting_mps))
        };
        assert_eq!(with("").unwrap(), (DesiredSpeed::Limit, None), "absent: the limit");
        assert_eq!(with("\"limit\"").unwrap(), (DesiredSpeed::Limit, None));
        assert_eq!(with("15.0").unwrap(), (DesiredSpeed::Mps(15.0), Some(15.0)));
        assert_eq!(with("12").unwrap(), (DesiredSpeed::Mps(12.0), Some(12.0)), "an integer is a number of m/s");
        for bad in ["-3.0", "0.0", "\"fast\""] {
            let e = with(bad).unwrap_err().to_string();
            assert!(e.contains("ego_desired_speed_mps") && e.contains("\"limit\""), "{bad}: {e}");
        }
        // Serialised as written (the fingerprint's case part follows the setting).
        assert_eq!(serde_json::to_string(&DesiredSpeed::Limit).unwrap(), "\"limit\"");
        assert_eq!(serde_json::to_string(&DesiredSpeed::Mps(15.0)).unwrap(), "15.0");
    }

    #[test]
    fn malformed_files_name_line_and_column_and_bad_fields_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, "world = \"x.toml\"\nepisodes_per_case = [1\n").unwrap();
        let e = OffRampScenario::load(&f).unwrap_err().to_string();
        assert!(e.contains("bad.toml:2:"), "{e}");
        let good = std::fs::read_to_string(offramp_scenario_file()).unwrap();
        let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/us101_world.toml");
        let text = good.replace("world = \"us101_world.toml\"", &format!("world = \"{}\"", world.display()));
        std::fs::write(&f, text.replace("time_limit_s = ", "time_limit_s = -")).unwrap();
        let e = OffRampScenario::load(&f).unwrap_err().to_string();
        assert!(e.contains("episode.time_limit_s"), "{e}");
        std::fs::write(&f, text.replace("cases = [", "cases = [\"case9\", ")).unwrap();
        let e = OffRampScenario::load(&f).unwrap_err().to_string();
        assert!(e.contains("unknown case `case9`"), "{e}");
        std::fs::write(&f, text.replace("planning_interval_s = 0.2", "planning_interval_s = 0.3")).unwrap();
        let e = OffRampScenario::load(&f).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("episode.planning_interval_s") && e.contains("model step 0.2 s"), "{e}");
        std::fs::write(&f, text.replace("lateral_resolution_m = 0.0", "lateral_resolution_m = 0.8")).unwrap();
        let e = OffRampScenario::load(&f).unwrap_err().to_string();
        assert!(e.contains("SL2015") && e.contains("LC2013"), "{e}");
    }
}
