//! The learned social model: the exported encoder-decoder (paper Section II.C, eqs. 18-25) run
//! through ONNX Runtime (`ort`, load-dynamic, ONNX Runtime 1.31.1).
//!
//! The file contract is models/README.md section 3: inputs `traj [S,7,20,6]`, `map [S,7,3,10,5]`,
//! `mask [S,7]` (bool), `u_ego [B,n,2]`; outputs `C [B,n,7,7,4,4]`, `B_ego [B,n,7,4,2]`,
//! `B_surr [B,n,7,7,4,2]`, `mu`/`sigma [B,M,n,6,2]`, `prob [B,M]`, M = 3; metadata key
//! `mpcformer` (JSON). [`OnnxSocialModel::load`] checks all of it and names every mismatch.
//! The scene count S is the [`SceneLayout`] of the file: 1 (schema version 2: the scene is
//! encoded once and shared by the B plans) or B (version 1: the scene repeated once per plan).
//!
//! One [`SocialModel::predict`] call is one ONNX Runtime run with batch B = number of candidate
//! plans. A non-finite output value is an error ([`ModelError::NonFinite`]), and so is a value
//! outside the contract's bounds ([`ModelError::OutOfBounds`], [`check_bounds`]); the planner
//! then uses its fallback.
//!
//! ONNX Runtime is loaded once per process from [`crate::tools::onnxruntime_library`] (one
//! `ort` environment per process, see [`environment`]).

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};

use super::{check_plans, ModelError, ReactionMode, SocialModel, SocialPrediction};
use crate::dynamics::{Control, SocialMatrices, VehicleGeometry, N_NEIGHBOURS, N_VEH};
use crate::scene::{Scene, F_MAP, F_VEH, MAP_LANES, MAP_POINTS, TH};

/// Model schema written by `scripts/model/export.py`.
pub const MODEL_SCHEMA: &str = "mpcformer-social-model";
/// Model schema version `scripts/model/export.py` writes ([`SceneLayout::Shared`]).
pub(crate) const MODEL_SCHEMA_VERSION: i64 = 2;

/// How a model file takes the scene of a batch of candidate plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneLayout {
    /// Schema version 1: `traj`, `map`, `mask` have the batch's leading dim B (the scene
    /// repeated once per plan; the encoder runs B times).
    PerPlan,
    /// Schema version 2: `traj`, `map`, `mask` have leading dim 1; the graph encodes the scene
    /// once and only the reaction decoder runs per plan.
    Shared,
}

impl SceneLayout {
    /// The layout of a schema version, None for versions this loader does not read.
    fn of_version(version: i64) -> Option<Self> {
        match version {
            1 => Some(Self::PerPlan),
            2 => Some(Self::Shared),
            _ => None,
        }
    }

    /// Scene tensors in a run of `batch` plans.
    pub fn scenes(self, batch: usize) -> usize {
        match self {
            Self::PerPlan => batch,
            Self::Shared => 1,
        }
    }
}
/// Number of reaction modes M.
pub(crate) const NUM_MODES: usize = 3;
/// Longest horizon the model decodes (steps of dt).
pub(crate) const HORIZON_MAX: usize = 25;
/// Model step (s).
/// Axle distances of the contract (m): both sides use exactly these.
pub(crate) const CONTRACT_L_F_M: f64 = 1.4;
/// See [`CONTRACT_L_F_M`].
pub(crate) const CONTRACT_L_R_M: f64 = 1.4;
/// Linearisation of the contract's eq. 13.
pub(crate) const LINEARISATION: &str = "current-speed";
/// Metadata key holding the JSON description.
pub(crate) const METADATA_KEY: &str = "mpcformer";

/// Settings of an ONNX Runtime session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OnnxSettings {
    /// Intra-op threads of the session. Default 1: the sweep runs one episode per core.
    pub intra_threads: usize,
}

impl Default for OnnxSettings {
    fn default() -> Self {
        Self { intra_threads: 1 }
    }
}

/// Loading or running the ONNX model failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OnnxError {
    /// libonnxruntime could not be found or initialised.
    #[error("cannot initialise ONNX Runtime from {library}: {message}")]
    Runtime { library: String, message: String },
    /// The model file cannot be opened or parsed by ONNX Runtime.
    #[error("{file}: cannot load the ONNX model: {message}")]
    Load { file: PathBuf, message: String },
    /// The model does not follow models/README.md section 3; one line per mismatch.
    #[error("{file}: the model does not match the contract (models/README.md section 3):\n  {}", problems.join("\n  "))]
    Contract { file: PathBuf, problems: Vec<String> },
    /// A policy file does not follow models/README.md section 8 (the NS policy); one line per
    /// mismatch.
    #[error("{file}: the policy does not match the contract (models/README.md section 8):\n  {}", problems.join("\n  "))]
    PolicyContract { file: PathBuf, problems: Vec<String> },
    /// A run failed inside ONNX Runtime or returned tensors of an unexpected shape.
    #[error("{file}: inference failed: {message}")]
    Inference { file: PathBuf, message: String },
    /// An output holds NaN or infinity.
    #[error("{file}: output `{tensor}` is not finite ({value}) at index {index:?}")]
    NonFinite { file: PathBuf, tensor: &'static str, index: Vec<usize>, value: f32 },
    /// An output value is outside the contract's bounds ([`check_bounds`]).
    #[error("{file}: output `{tensor}` is outside the contract's bounds ({bound}, models/README.md section 3): {value} at index {index:?}")]
    OutOfBounds { file: PathBuf, tensor: &'static str, index: Vec<usize>, value: f32, bound: &'static str },
    /// The inputs have inconsistent sizes (a programming error of the caller).
    #[error("bad model input: {0}")]
    Input(String),
}

impl From<OnnxError> for ModelError {
    fn from(e: OnnxError) -> Self {
        match e {
            OnnxError::NonFinite { tensor, index, value, .. } => ModelError::NonFinite { tensor, index, value: value as f64 },
            OnnxError::OutOfBounds { tensor, index, value, bound, .. } => ModelError::OutOfBounds { tensor, index, value: value as f64, bound },
            other => ModelError::Inference(other.to_string()),
        }
    }
}

static ENVIRONMENT: OnceLock<Result<Environment, OnnxError>> = OnceLock::new();

/// The process-wide `ort` environment, created on first use from
/// [`crate::tools::onnxruntime_library`] (the `onnxruntime` wheel of `MPCFORMER_VENV`, or
/// `ORT_DYLIB_PATH`). ONNX Runtime allows one environment per process; every session of this
/// crate is built on this one.
pub fn environment() -> Result<&'static Environment, OnnxError> {
    ENVIRONMENT
        .get_or_init(|| {
            let library =
                crate::tools::onnxruntime_library().map_err(|e| OnnxError::Runtime { library: "libonnxruntime".into(), message: e.to_string() })?;
            let shown = library.display().to_string();
            let builder = ort::init_from(&library).map_err(|e| OnnxError::Runtime { library: shown.clone(), message: e.to_string() })?;
            builder.with_name("mpcformer").with_telemetry(false).build().map_err(|e| OnnxError::Runtime { library: shown, message: e.to_string() })
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// One batch of model inputs, row-major float32 as the ONNX tensors.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxInputs {
    /// Batch size B (candidate plans).
    pub batch: usize,
    /// Scenes S in `traj`, `map`, `mask`: 1 or B (see [`SceneLayout`]).
    pub scenes: usize,
    /// Horizon n (1..=25).
    pub horizon: usize,
    /// `[S,7,20,6]`.
    pub traj: Vec<f32>,
    /// `[S,7,3,10,5]`.
    pub map: Vec<f32>,
    /// `[S,7]`.
    pub mask: Vec<bool>,
    /// `[B,n,2]`.
    pub u_ego: Vec<f32>,
}

/// Per-scene input sizes.
const TRAJ_LEN: usize = N_VEH * TH * F_VEH;
const MAP_LEN: usize = N_VEH * MAP_LANES * MAP_POINTS * F_MAP;

impl OnnxInputs {
    /// The scene's tensors (once, or repeated once per plan for [`SceneLayout::PerPlan`]) and
    /// the candidate plans (batch = `plans.len()`).
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn from_scene(scene: &Scene, plans: &[Vec<Control>], layout: SceneLayout) -> Self {
        let batch = plans.len();
        let scenes = layout.scenes(batch);
        let horizon = plans.first().map_or(0, |p| p.len());
        let mut one_traj = Vec::with_capacity(TRAJ_LEN);
        let mut one_map = Vec::with_capacity(MAP_LEN);
        let mask = scene.mask();
        for i in 0..N_VEH {
            for h in &scene.history[i] {
                one_traj.extend(h.iter().map(|&x| if mask[i] { x as f32 } else { 0.0 }));
            }
            for lane in &scene.maps[i] {
                for wp in lane {
                    one_map.extend(wp.iter().map(|&x| if mask[i] { x as f32 } else { 0.0 }));
                }
            }
        }
        let mut out = OnnxInputs {
            batch,
            scenes,
            horizon,
            traj: Vec::with_capacity(scenes * TRAJ_LEN),
            map: Vec::with_capacity(scenes * MAP_LEN),
            mask: Vec::with_capacity(scenes * N_VEH),
            u_ego: Vec::with_capacity(batch * horizon * 2),
        };
        for _ in 0..scenes {
            out.traj.extend_from_slice(&one_traj);
            out.map.extend_from_slice(&one_map);
            out.mask.extend_from_slice(&mask);
        }
        for plan in plans {
            out.u_ego.extend(plan.iter().flat_map(|u| [u[0] as f32, u[1] as f32]));
        }
        out
    }

    fn check(&self) -> Result<(), OnnxError> {
        let (b, s, n) = (self.batch, self.scenes, self.horizon);
        if b == 0 || n == 0 || n > HORIZON_MAX {
            return Err(OnnxError::Input(format!("batch {b} and horizon {n} must be >= 1 (horizon <= {HORIZON_MAX})")));
        }
        if s != 1 && s != b {
            return Err(OnnxError::Input(format!("{s} scenes for batch {b}: expected 1 (shared) or {b} (one per plan)")));
        }
        let sizes = [
            ("traj", self.traj.len(), s * TRAJ_LEN),
            ("map", self.map.len(), s * MAP_LEN),
            ("mask", self.mask.len(), s * N_VEH),
            ("u_ego", self.u_ego.len(), b * n * 2),
        ];
        for (name, got, want) in sizes {
            if got != want {
                return Err(OnnxError::Input(format!("`{name}` has {got} values, expected {want} for batch {b}, {s} scene(s), horizon {n}")));
            }
        }
        Ok(())
    }
}

/// The raw outputs of one run, row-major float32 as the ONNX tensors (shapes in the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxOutputs {
    pub batch: usize,
    pub horizon: usize,
    /// Modes M.
    pub modes: usize,
    pub c: Vec<f32>,
    pub b_ego: Vec<f32>,
    pub b_surr: Vec<f32>,
    pub mu: Vec<f32>,
    pub sigma: Vec<f32>,
    pub prob: Vec<f32>,
}

impl OnnxOutputs {
    /// The prediction for batch element `b` (matrices and modes as f64).
    pub fn prediction(&self, b: usize) -> SocialPrediction {
        let n = self.horizon;
        let slice = |v: &[f32], per: usize| v[b * per..(b + 1) * per].iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let c = slice(&self.c, n * N_VEH * N_VEH * 16);
        let b_ego = slice(&self.b_ego, n * N_VEH * 8);
        let b_surr = slice(&self.b_surr, n * N_VEH * N_VEH * 8);
        let matrices = SocialMatrices::from_parts(n, c, b_ego, b_surr).expect("output sizes are checked after the run");
        let per_mode = n * N_NEIGHBOURS * 2;
        let modes = (0..self.modes)
            .map(|m| {
                let o = (b * self.modes + m) * per_mode;
                ReactionMode {
                    mu: self.mu[o..o + per_mode].iter().map(|&x| x as f64).collect(),
                    sigma: self.sigma[o..o + per_mode].iter().map(|&x| x as f64).collect(),
                    prob: self.prob[b * self.modes + m] as f64,
                }
            })
            .collect();
        SocialPrediction { matrices, modes }
    }
}

/// What the loader read from the model's `mpcformer` metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// The metadata JSON object as stored.
    pub metadata: serde_json::Value,
    /// Axle geometry the model was trained with (the contract's 1.4 / 1.4 m).
    pub geometry: VehicleGeometry,
    /// The dataset source it was trained on (`trained_on`), None for untrained test models.
    pub trained_on: Option<String>,
    /// How the file takes the scene (from `schema_version`).
    pub layout: SceneLayout,
}

/// The learned encoder-decoder as a [`SocialModel`] (planner name `mpcformer`).
pub struct OnnxSocialModel {
    file: PathBuf,
    /// FNV-1a of the file's bytes (16 hex digits): the model's identity in fingerprints.
    content_hash: String,
    session: Mutex<Session>,
    info: ModelInfo,
    settings: OnnxSettings,
}

impl std::fmt::Debug for OnnxSocialModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxSocialModel").field("file", &self.file).field("settings", &self.settings).finish()
    }
}

/// Expected tensors: name, element type, dims (Some = fixed, None = dynamic axis name).
pub(crate) type TensorSpec = (&'static str, TensorElementType, &'static [Option<i64>]);
const B: Option<i64> = None;
/// Inputs of [`SceneLayout::PerPlan`] files.
const INPUTS_PER_PLAN: [TensorSpec; 4] = [
    ("traj", TensorElementType::Float32, &[B, Some(7), Some(20), Some(6)]),
    ("map", TensorElementType::Float32, &[B, Some(7), Some(3), Some(10), Some(5)]),
    ("mask", TensorElementType::Bool, &[B, Some(7)]),
    ("u_ego", TensorElementType::Float32, &[B, None, Some(2)]),
];
/// Inputs of [`SceneLayout::Shared`] files: one scene.
const INPUTS_SHARED: [TensorSpec; 4] = [
    ("traj", TensorElementType::Float32, &[Some(1), Some(7), Some(20), Some(6)]),
    ("map", TensorElementType::Float32, &[Some(1), Some(7), Some(3), Some(10), Some(5)]),
    ("mask", TensorElementType::Bool, &[Some(1), Some(7)]),
    ("u_ego", TensorElementType::Float32, &[B, None, Some(2)]),
];
const OUTPUTS: [TensorSpec; 6] = [
    ("C", TensorElementType::Float32, &[B, None, Some(7), Some(7), Some(4), Some(4)]),
    ("B_ego", TensorElementType::Float32, &[B, None, Some(7), Some(4), Some(2)]),
    ("B_surr", TensorElementType::Float32, &[B, None, Some(7), Some(7), Some(4), Some(2)]),
    ("mu", TensorElementType::Float32, &[B, Some(NUM_MODES as i64), None, Some(6), Some(2)]),
    ("sigma", TensorElementType::Float32, &[B, Some(NUM_MODES as i64), None, Some(6), Some(2)]),
    ("prob", TensorElementType::Float32, &[B, Some(NUM_MODES as i64)]),
];

fn dims_text(d: &[Option<i64>]) -> String {
    let parts: Vec<String> = d.iter().map(|x| x.map_or("dynamic".to_string(), |v| v.to_string())).collect();
    format!("[{}]", parts.join(", "))
}

fn found_dims_text(d: &[i64]) -> String {
    let parts: Vec<String> = d.iter().map(|&x| if x < 0 { "dynamic".to_string() } else { x.to_string() }).collect();
    format!("[{}]", parts.join(", "))
}

/// Checks one side (inputs or outputs) of the graph against the contract.
pub(crate) fn check_io(kind: &str, found: &[(String, ValueType)], want: &[TensorSpec], problems: &mut Vec<String>) {
    for (name, ty, dims) in want {
        let Some((_, vt)) = found.iter().find(|(n, _)| n == name) else {
            let names: Vec<&str> = found.iter().map(|(n, _)| n.as_str()).collect();
            problems.push(format!("{kind} `{name}`: missing (the model's {kind}s are {names:?})"));
            continue;
        };
        match vt {
            ValueType::Tensor { ty: got_ty, shape, .. } => {
                if got_ty != ty {
                    problems.push(format!("{kind} `{name}`: element type expected {ty}, found {got_ty}"));
                }
                let expected = dims_text(dims);
                if shape.len() != dims.len() {
                    problems.push(format!(
                        "{kind} `{name}`: rank expected {} {expected}, found {} {}",
                        dims.len(),
                        shape.len(),
                        found_dims_text(shape)
                    ));
                    continue;
                }
                for (axis, (want_d, &got_d)) in dims.iter().zip(shape.iter()).enumerate() {
                    match want_d {
                        Some(w) if got_d != *w => problems.push(format!(
                            "{kind} `{name}`: dim {axis} expected {w}, found {} (shape expected {expected}, found {})",
                            if got_d < 0 { "dynamic".to_string() } else { got_d.to_string() },
                            found_dims_text(shape)
                        )),
                        None if got_d >= 0 => problems.push(format!(
                            "{kind} `{name}`: dim {axis} expected dynamic, found fixed {got_d} (shape expected {expected}, found {})",
                            found_dims_text(shape)
                        )),
                        _ => {}
                    }
                }
            }
            other => problems.push(format!("{kind} `{name}`: expected a tensor, found {other:?}")),
        }
    }
    for (name, _) in found {
        if !want.iter().any(|(w, _, _)| w == name) {
            problems.push(format!("{kind} `{name}`: not in the contract (unexpected {kind})"));
        }
    }
}

/// Checks the metadata JSON; returns the geometry it states and the scene layout of its
/// `schema_version` ([`SceneLayout::Shared`] when the version is unreadable, after naming it).
fn check_metadata(meta: &serde_json::Value, problems: &mut Vec<String>) -> (VehicleGeometry, SceneLayout) {
    let key = METADATA_KEY;
    let get = |field: &str| meta.get(field);
    let expect_str = |field: &str, want: &str, problems: &mut Vec<String>| match get(field).and_then(|v| v.as_str()) {
        Some(got) if got == want => {}
        Some(got) => problems.push(format!("metadata `{key}`.{field}: expected \"{want}\", found \"{got}\"")),
        None => problems.push(format!("metadata `{key}`.{field}: expected \"{want}\", found {}", show(get(field)))),
    };
    expect_str("schema", MODEL_SCHEMA, problems);
    expect_str("linearisation", LINEARISATION, problems);
    let layout = match get("schema_version").and_then(|v| v.as_i64()).map(|v| (v, SceneLayout::of_version(v))) {
        Some((_, Some(layout))) => layout,
        _ => {
            problems.push(format!(
                "metadata `{key}`.schema_version: expected {MODEL_SCHEMA_VERSION} (or 1, the scene repeated per plan), found {}",
                show(get("schema_version"))
            ));
            SceneLayout::Shared
        }
    };
    let int_fields: [(&str, i64); 3] = [("num_modes", NUM_MODES as i64), ("history_steps", TH as i64), ("horizon_max", HORIZON_MAX as i64)];
    for (field, want) in int_fields {
        match get(field).and_then(|v| v.as_i64()) {
            Some(got) if got == want => {}
            _ => problems.push(format!("metadata `{key}`.{field}: expected {want}, found {}", show(get(field)))),
        }
    }
    let num = |field: &str, want: f64, problems: &mut Vec<String>| -> f64 {
        match get(field).and_then(|v| v.as_f64()) {
            Some(got) if (got - want).abs() <= 1e-9 => got,
            _ => {
                problems.push(format!("metadata `{key}`.{field}: expected {want}, found {}", show(get(field))));
                want
            }
        }
    };
    num("dt", crate::scene::MODEL_STEP_S, problems);
    let l_f = num("l_f", CONTRACT_L_F_M, problems);
    let l_r = num("l_r", CONTRACT_L_R_M, problems);
    (VehicleGeometry { l_f, l_r }, layout)
}

/// Opens an ONNX file in a session of `intra_threads` (at least 1) intra-op threads, one
/// inter-op thread and sequential execution (the sweep runs one episode per core); a missing
/// or unreadable file is [`OnnxError::Load`] naming it.
#[allow(clippy::result_large_err)]
pub(crate) fn open_session(path: &Path, intra_threads: usize) -> Result<Session, OnnxError> {
    if !path.is_file() {
        return Err(OnnxError::Load { file: path.to_path_buf(), message: "no such file".into() });
    }
    let env = environment()?;
    let load_err = |message: String| OnnxError::Load { file: path.to_path_buf(), message };
    let builder = Session::builder(env).map_err(|e| load_err(e.to_string()))?;
    let mut builder = builder
        .with_intra_threads(intra_threads.max(1))
        .and_then(|b| b.with_inter_threads(1))
        .and_then(|b| b.with_parallel_execution(false))
        .map_err(|e| load_err(e.to_string()))?;
    builder.commit_from_file(path).map_err(|e| load_err(e.to_string()))
}

/// Checks a session's inputs and outputs against a contract's tensor specs; each mismatch is
/// appended to `problems`.
pub(crate) fn check_session_io(session: &Session, inputs: &[TensorSpec], outputs: &[TensorSpec], problems: &mut Vec<String>) {
    let have_in: Vec<(String, ValueType)> = session.inputs().iter().map(|o| (o.name().to_string(), o.dtype().clone())).collect();
    let have_out: Vec<(String, ValueType)> = session.outputs().iter().map(|o| (o.name().to_string(), o.dtype().clone())).collect();
    check_io("input", &have_in, inputs, problems);
    check_io("output", &have_out, outputs, problems);
}

pub(crate) fn show(v: Option<&serde_json::Value>) -> String {
    v.map_or("nothing (field missing)".to_string(), |v| v.to_string())
}

impl OnnxSocialModel {
    /// Loads `path` and checks it against models/README.md section 3 (tensor names, element
    /// types, ranks, fixed and dynamic dims, and the `mpcformer` metadata: schema,
    /// schema_version, num_modes, history_steps, horizon_max, dt, l_f, l_r, linearisation).
    /// Every mismatch is listed in [`OnnxError::Contract`].
    #[allow(clippy::result_large_err)] // ort's builder error carries the builder back
    pub fn load(path: &Path, settings: OnnxSettings) -> Result<Self, OnnxError> {
        let file = path.to_path_buf();
        let load_err = |message: String| OnnxError::Load { file: path.to_path_buf(), message };
        let session = open_session(path, settings.intra_threads)?;
        let mut problems = Vec::new();
        let metadata_text = session.metadata().map_err(|e| load_err(e.to_string()))?.custom(METADATA_KEY);
        let contract_geometry = VehicleGeometry { l_f: CONTRACT_L_F_M, l_r: CONTRACT_L_R_M };
        let (metadata, geometry, layout) = match metadata_text {
            None => {
                problems.push(format!("metadata `{METADATA_KEY}`: missing (metadata_props has no key \"{METADATA_KEY}\")"));
                (serde_json::Value::Null, contract_geometry, SceneLayout::Shared)
            }
            Some(text) => match serde_json::from_str::<serde_json::Value>(&text) {
                Ok(v) if v.is_object() => {
                    let (g, layout) = check_metadata(&v, &mut problems);
                    (v, g, layout)
                }
                Ok(_) | Err(_) => {
                    problems.push(format!("metadata `{METADATA_KEY}`: not a JSON object: {:.80}", text));
                    (serde_json::Value::Null, contract_geometry, SceneLayout::Shared)
                }
            },
        };
        let inputs = match layout {
            SceneLayout::PerPlan => &INPUTS_PER_PLAN,
            SceneLayout::Shared => &INPUTS_SHARED,
        };
        // The graph's problems first (as before), then the metadata's.
        let mut io_problems = Vec::new();
        check_session_io(&session, inputs, &OUTPUTS, &mut io_problems);
        io_problems.append(&mut problems);
        let problems = io_problems;
        if !problems.is_empty() {
            return Err(OnnxError::Contract { file, problems });
        }
        let trained_on = metadata.get("trained_on").and_then(|v| v.as_str()).map(str::to_string);
        let content_hash = crate::tools::file_fnv1a_hex(path).map_err(|e| load_err(format!("reading it for its content hash: {e}")))?;
        Ok(Self { file, content_hash, session: Mutex::new(session), info: ModelInfo { metadata, geometry, trained_on, layout }, settings })
    }

    /// The model file.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// What the metadata says (geometry the dynamics must use with this model, training source).
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The session settings.
    pub fn settings(&self) -> OnnxSettings {
        self.settings
    }

    /// One ONNX Runtime run on raw inputs; outputs are checked for shape, finiteness and the
    /// contract's bounds ([`check_bounds`]).
    pub fn infer(&self, inputs: &OnnxInputs) -> Result<OnnxOutputs, OnnxError> {
        inputs.check()?;
        let (b, s, n) = (inputs.batch, inputs.scenes, inputs.horizon);
        if s != self.info.layout.scenes(b) {
            return Err(OnnxError::Input(format!("{s} scene(s) for batch {b}, but the file's layout is {:?}", self.info.layout)));
        }
        let err = |message: String| OnnxError::Inference { file: self.file.clone(), message };
        // Views of the caller's buffers: no copy of the inputs.
        let t_traj = TensorRef::from_array_view(([s, N_VEH, TH, F_VEH], inputs.traj.as_slice())).map_err(|e| err(e.to_string()))?;
        let t_map = TensorRef::from_array_view(([s, N_VEH, MAP_LANES, MAP_POINTS, F_MAP], inputs.map.as_slice())).map_err(|e| err(e.to_string()))?;
        let t_mask = TensorRef::from_array_view(([s, N_VEH], inputs.mask.as_slice())).map_err(|e| err(e.to_string()))?;
        let t_u = TensorRef::from_array_view(([b, n, 2], inputs.u_ego.as_slice())).map_err(|e| err(e.to_string()))?;
        let mut session = self.session.lock().unwrap_or_else(|p| p.into_inner());
        let outputs =
            session.run(ort::inputs!["traj" => t_traj, "map" => t_map, "mask" => t_mask, "u_ego" => t_u]).map_err(|e| err(e.to_string()))?;
        let m = NUM_MODES;
        let specs: [(&'static str, Vec<usize>); 6] = [
            ("C", vec![b, n, N_VEH, N_VEH, 4, 4]),
            ("B_ego", vec![b, n, N_VEH, 4, 2]),
            ("B_surr", vec![b, n, N_VEH, N_VEH, 4, 2]),
            ("mu", vec![b, m, n, N_NEIGHBOURS, 2]),
            ("sigma", vec![b, m, n, N_NEIGHBOURS, 2]),
            ("prob", vec![b, m]),
        ];
        let mut data: Vec<Vec<f32>> = Vec::with_capacity(6);
        for (name, shape) in specs {
            let value = outputs.get(name).ok_or_else(|| err(format!("output `{name}` missing from the run")))?;
            let (got_shape, values) = value.try_extract_tensor::<f32>().map_err(|e| err(format!("output `{name}`: {e}")))?;
            let got: Vec<usize> = got_shape.iter().map(|&d| d.max(0) as usize).collect();
            if got != shape {
                return Err(err(format!("output `{name}` has shape {got:?}, expected {shape:?}")));
            }
            if let Some(pos) = values.iter().position(|x| !x.is_finite()) {
                return Err(OnnxError::NonFinite { file: self.file.clone(), tensor: name, index: unravel(pos, &shape), value: values[pos] });
            }
            if let Some((index, value, bound)) = check_bounds(name, values, &shape) {
                return Err(OnnxError::OutOfBounds { file: self.file.clone(), tensor: name, index, value, bound });
            }
            data.push(values.to_vec());
        }
        let mut it = data.into_iter();
        let mut next = || it.next().expect("six outputs");
        Ok(OnnxOutputs { batch: b, horizon: n, modes: m, c: next(), b_ego: next(), b_surr: next(), mu: next(), sigma: next(), prob: next() })
    }
}

/// The contract's bound on the interaction blocks C, B_ego and B_surr (models/README.md
/// section 3: `c_max`, `b_max`; tanh heads, so a float32 saturation may reach it exactly).
pub const BLOCK_BOUND: f32 = 0.5;
/// The bounds on the modes' means: |a| <= 5 m/s^2, |delta_f| <= 0.2 rad.
pub const MU_BOUNDS: [f32; 2] = [5.0, 0.2];
/// How far the mode probabilities of one plan may sum from 1.
pub const PROB_SUM_TOLERANCE: f32 = 1e-3;

/// The first value of output `name` (finite, of `shape`) outside the contract's bounds
/// (models/README.md section 3): its index, value and the bound it breaks. The planner builds
/// its dynamics from these outputs, so a value outside them is a broken model, not a prediction.
pub(crate) fn check_bounds(name: &'static str, values: &[f32], shape: &[usize]) -> Option<(Vec<usize>, f32, &'static str)> {
    let first = |bad: &dyn Fn(usize, f32) -> bool| values.iter().enumerate().find(|(i, x)| bad(*i, **x)).map(|(i, x)| (unravel(i, shape), *x));
    match name {
        "C" => first(&|_, x| x.abs() > BLOCK_BOUND).map(|(i, x)| (i, x, "|C| <= 0.5")),
        "B_ego" => first(&|_, x| x.abs() > BLOCK_BOUND).map(|(i, x)| (i, x, "|B_ego| <= 0.5")),
        "B_surr" => first(&|_, x| x.abs() > BLOCK_BOUND).map(|(i, x)| (i, x, "|B_surr| <= 0.5")),
        "mu" => first(&|i, x| x.abs() > MU_BOUNDS[i % 2]).map(|(i, x)| (i, x, "|mu_a| <= 5 m/s^2, |mu_delta| <= 0.2 rad")),
        "sigma" => first(&|_, x| x <= 0.0).map(|(i, x)| (i, x, "sigma > 0")),
        "prob" => {
            if let Some(bad) = first(&|_, x| !(0.0..=1.0).contains(&x)) {
                return Some((bad.0, bad.1, "0 <= prob <= 1"));
            }
            let modes = shape.last().copied().unwrap_or(1).max(1);
            values.chunks(modes).enumerate().find_map(|(b, p)| {
                let sum: f32 = p.iter().sum();
                ((sum - 1.0).abs() > PROB_SUM_TOLERANCE).then(|| (vec![b], sum, "the modes' prob sum to 1 (the value is the sum)"))
            })
        }
        _ => None,
    }
}

/// Row-major multi-index of flat position `pos` in `shape`.
pub(crate) fn unravel(mut pos: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (a, &d) in shape.iter().enumerate().rev() {
        idx[a] = pos % d.max(1);
        pos /= d.max(1);
    }
    idx
}

impl SocialModel for OnnxSocialModel {
    fn planner_name(&self) -> &'static str {
        super::MPCFORMER
    }

    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "onnx_fnv1a": self.content_hash, "intra_threads": self.settings.intra_threads })
    }

    fn predict(&self, scene: &Scene, plans: &[Vec<Control>]) -> Result<Vec<SocialPrediction>, ModelError> {
        scene.validate()?;
        let n = check_plans(plans)?;
        if n > HORIZON_MAX {
            return Err(ModelError::Inference(format!("horizon {n} exceeds the model's {HORIZON_MAX} steps")));
        }
        if plans.iter().flatten().any(|u| !u.iter().all(|x| x.is_finite())) {
            return Err(ModelError::Inference("a candidate plan holds a non-finite control".into()));
        }
        let inputs = OnnxInputs::from_scene(scene, plans, self.info.layout);
        let out = self.infer(&inputs)?;
        Ok((0..plans.len()).map(|b| out.prediction(b)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contracts_bounds_name_the_first_value_outside_them() {
        assert_eq!(check_bounds("C", &[0.1, -0.5, 0.5], &[3]), None, "the bound itself (a saturated tanh) is inside");
        assert_eq!(check_bounds("C", &[0.1, -0.6], &[2]), Some((vec![1], -0.6, "|C| <= 0.5")));
        // mu: (a, delta_f) pairs.
        assert_eq!(check_bounds("mu", &[4.9, 0.19, -5.0, -0.2], &[2, 2]), None);
        assert_eq!(check_bounds("mu", &[0.1, 0.21], &[1, 2]).map(|b| b.0), Some(vec![0, 1]));
        assert_eq!(check_bounds("sigma", &[1.0, 0.0], &[2]).map(|b| b.0), Some(vec![1]));
        // prob: each plan's modes sum to 1.
        assert_eq!(check_bounds("prob", &[0.2, 0.3, 0.5, 1.0, 0.0, 0.0], &[2, 3]), None);
        assert_eq!(
            check_bounds("prob", &[0.2, 0.3, 0.5, 0.5, 0.0, 0.0], &[2, 3]),
            Some((vec![1], 0.5, "the modes' prob sum to 1 (the value is the sum)"))
        );
        assert_eq!(check_bounds("prob", &[1.5, -0.5, 0.0], &[1, 3]).map(|b| b.2), Some("0 <= prob <= 1"));
    }

    #[test]
    fn unravel_is_row_major() {
        assert_eq!(unravel(0, &[2, 3, 4]), vec![0, 0, 0]);
        assert_eq!(unravel(23, &[2, 3, 4]), vec![1, 2, 3]);
        assert_eq!(unravel(13, &[2, 3, 4]), vec![1, 0, 1]);
    }

    #[test]
    fn metadata_mismatches_are_named() {
        let meta = serde_json::json!({
            "schema": "mpcformer-social-model", "schema_version": 1, "num_modes": 2, "history_steps": 20,
            "horizon_max": 25, "dt": 0.1, "l_f": 1.4, "linearisation": "per-step"
        });
        let mut p = Vec::new();
        let (_, layout) = check_metadata(&meta, &mut p);
        assert_eq!(layout, SceneLayout::PerPlan);
        let all = p.join("\n");
        assert_eq!(p.len(), 4, "{all}");
        assert!(all.contains("num_modes: expected 3, found 2"), "{all}");
        assert!(all.contains("dt: expected 0.2, found 0.1"), "{all}");
        assert!(all.contains("l_r: expected 1.4, found nothing (field missing)"), "{all}");
        assert!(all.contains("linearisation: expected \"current-speed\", found \"per-step\""), "{all}");
    }

    #[test]
    fn schema_versions_give_the_scene_layout() {
        let meta = |v: i64| {
            serde_json::json!({
                "schema": "mpcformer-social-model", "schema_version": v, "num_modes": 3, "history_steps": 20,
                "horizon_max": 25, "dt": 0.2, "l_f": 1.4, "l_r": 1.4, "linearisation": "current-speed"
            })
        };
        for (v, layout) in [(1, SceneLayout::PerPlan), (2, SceneLayout::Shared)] {
            let mut p = Vec::new();
            assert_eq!(check_metadata(&meta(v), &mut p).1, layout);
            assert!(p.is_empty(), "{p:?}");
        }
        let mut p = Vec::new();
        check_metadata(&meta(3), &mut p);
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].contains("schema_version: expected 2 (or 1, the scene repeated per plan), found 3"), "{}", p[0]);
    }
}
