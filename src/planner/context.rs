//! What every planner is built from: the scenario's facts ([`PlannerContext`], built once by
//! [`crate::episode::OffRampScenario::planner_context`], so no call site fills them field by
//! field) and the user's choices ([`PlannerOptions`]), both handed to
//! [`super::registry::build`]; and why a build fails ([`PlannerError`]).

use std::path::PathBuf;

use crate::model::policy::PolicyObservation;
use crate::mpc::MpcSettings;

/// The scenario's facts every planner sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerContext {
    /// The scenario's desired-speed setting (m/s, `episode.ego_desired_speed_mps`); `None`: the
    /// road's speed limit. Applied by [`crate::scene::RoadFacts::desired_speed_mps`], the one
    /// rule, in every planner that drives to it.
    pub desired_speed_setting_mps: Option<f64>,
    /// The `ns` observation's facts: the route's exit and the neighbour range.
    pub policy_observation: PolicyObservation,
}

/// How planners are built: the user's choices (the scenario's facts are the [`PlannerContext`]).
#[derive(Debug, Clone)]
pub struct PlannerOptions {
    /// MPC settings of the MPCFormer planners (their `parallel` flag is forced off: the sweep
    /// already runs one episode per core; their desired speed comes from the context).
    pub mpc: MpcSettings,
    /// The learned model of `mpcformer`. Default `models/mpcformer.onnx`.
    pub model_file: PathBuf,
    /// The trained policy of `ns`. Default `models/ns_ppo.onnx`.
    pub ns_policy_file: PathBuf,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self { mpc: MpcSettings::default(), model_file: default_model_file(), ns_policy_file: default_ns_policy_file() }
    }
}

/// `<project root>/models/ns_ppo.onnx`; `--ns-policy` picks another file.
pub(crate) fn default_ns_policy_file() -> PathBuf {
    crate::tools::project_file("models/ns_ppo.onnx")
}

/// `<project root>/models/mpcformer.onnx` ([`crate::tools::project_file`]); `--model` picks
/// another file.
pub(crate) fn default_model_file() -> PathBuf {
    crate::tools::project_file("models/mpcformer.onnx")
}

/// A planner could not be built.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error("unknown planner `{name}` (known: {known})")]
    Unknown { name: String, known: String },
    #[error("planner `{name}`: invalid MPC settings")]
    Settings {
        name: String,
        #[source]
        source: crate::mpc::SettingsError,
    },
    #[error("planner `{name}`: cannot load its model {} (train one with scripts/model, see models/MODEL_CARD.md, pass --model, or use `mpcformer-physics`){hint}", file.display())]
    Model {
        name: String,
        file: PathBuf,
        /// Why the default file was not found where expected (no project root), or empty.
        hint: String,
        #[source]
        source: crate::model::onnx::OnnxError,
    },
    #[error("planner `ns`: cannot load its policy {} (train one with scripts/model/train_ns.py, see models/NS_MODEL_CARD.md, or pass --ns-policy)", file.display())]
    Policy {
        file: PathBuf,
        #[source]
        source: crate::model::onnx::OnnxError,
    },
}
