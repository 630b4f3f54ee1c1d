//! The NS policy contract: the observation vector a lane-change policy sees, the meaning of
//! its action, and the ONNX file of a trained policy (models/README.md section 8), run
//! through `ort` like the encoder-decoder ([`super::onnx`]).
//!
//! One observation builder, [`PolicyObservation::observe`], serves the Gymnasium
//! environment (`python/src/lib.rs`) and the `ns` planner ([`crate::planner::ns`]), so
//! training and closed-loop planning see the same numbers.
//!
//! Observation (`OBS_LEN` = 29 float32): the ego's speed (m/s), heading to the road (rad), the
//! route lane's centre minus the ego's lateral position (m), the distance from the ego to the
//! off-ramp's start along s (m), the ego's height above the road's right edge (m); then per
//! neighbour slot FV, RV, LFV, LRV, RFV, RRV: present (0/1), ds, dy, dv relative to the ego
//! (m, m, m/s); an empty slot reads (0, +range, 0, 0) for leaders and (0, -range, 0, 0) for
//! followers.
//!
//! Action (`ACTION_LEN` = 2, each in [-1, 1]): a[0] the longitudinal acceleration, mapped
//! linearly onto [0, `A_MAX_MPS2`] above 0 and onto [`A_MIN_MPS2`, 0] below; a[1] the lateral target relative to the centre
//! of the ego's lane in lane widths (-1: the centre of the lane to the right, +1: to the
//! left), which the shared lateral controller turns into a steering angle
//! ([`crate::planner::ns::NsAction`]).
//!
//! File: input `obs` float32 `[B, 29]`, output `action` float32 `[B, 2]` (the policy's
//! deterministic action, the mean of its Gaussian before clipping), metadata key `mpcformer`
//! with `schema` = "mpcformer-ns-policy", `schema_version` = 1, `obs_len`, `action_len`,
//! `observation` = [`OBSERVATION_LAYOUT`], `action` = [`ACTION_LAYOUT`], `a_min`, `a_max`;
//! `trained_on` (free text: the world and budget) is kept for reports.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::{TensorElementType, TensorRef};

use super::onnx::{check_session_io, open_session, show, unravel, OnnxError, TensorSpec, METADATA_KEY};
use crate::dynamics::State;
use crate::scene::{slot, Scene};

/// Features of the ego.
pub const EGO_FEATURES: usize = 5;
/// Features per neighbour slot.
pub const SLOT_FEATURES: usize = 4;
/// Neighbour slots (FV, RV, LFV, LRV, RFV, RRV).
pub const SLOTS: usize = 6;
/// Length of an observation.
pub const OBS_LEN: usize = EGO_FEATURES + SLOTS * SLOT_FEATURES;
/// Length of an action.
pub const ACTION_LEN: usize = 2;
/// a[0] = -1 (m/s^2).
pub const A_MIN_MPS2: f64 = -6.0;
/// a[0] = +1 (m/s^2).
pub const A_MAX_MPS2: f64 = 3.0;
/// Policy file schema.
pub const POLICY_SCHEMA: &str = "mpcformer-ns-policy";
/// Policy file schema version this loader reads.
pub const POLICY_SCHEMA_VERSION: i64 = 1;
/// Name of the observation layout above (changes whenever a feature does).
pub const OBSERVATION_LAYOUT: &str = "ns-obs-v1: ego(v, psi, route_dy, to_exit, y_above_edge) + 6 slots(present, ds, dy, dv)";
/// Name of the action layout above.
pub const ACTION_LAYOUT: &str =
    "ns-action-v1: accel [-1,0,1] -> [a_min,0,a_max] piecewise linear; lateral target [-1,1] lane widths from the lane centre";

/// What the observation needs beyond the scene: where the route's exit starts and the range
/// that empty slots read.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PolicyObservation {
    /// s of the off-ramp's start (m).
    pub exit_start_s_m: f64,
    /// Neighbour range (m): an empty slot reads +-this.
    pub neighbour_range_m: f64,
}

impl PolicyObservation {
    /// The observation of a planning instant.
    pub fn observe(&self, scene: &Scene) -> [f32; OBS_LEN] {
        let mut obs = self.empty();
        let Some(ego) = scene.vehicles[slot::EGO].as_ref() else { return obs };
        let (s, v, y, psi) = (ego.state[0], ego.state[1], ego.state[2], ego.state[3]);
        obs[0] = v as f32;
        obs[1] = psi as f32;
        obs[2] = (scene.road.route_lane_y_m - y) as f32;
        obs[3] = (self.exit_start_s_m - s) as f32;
        obs[4] = (y - scene.road.y_right_edge_m) as f32;
        for slot in 1..=SLOTS {
            if let Some(n) = scene.vehicles[slot].as_ref() {
                let o = EGO_FEATURES + (slot - 1) * SLOT_FEATURES;
                obs[o] = 1.0;
                obs[o + 1] = (n.state[0] - s) as f32;
                obs[o + 2] = (n.state[2] - y) as f32;
                obs[o + 3] = (n.state[1] - v) as f32;
            }
        }
        obs
    }

    /// The observation after the episode has ended: the ego alone at its final state (speed,
    /// heading, distance to the exit; the lateral features 0), every slot empty.
    pub fn observe_final(&self, ego: &State) -> [f32; OBS_LEN] {
        let mut obs = self.empty();
        obs[0] = ego[1] as f32;
        obs[1] = ego[3] as f32;
        obs[3] = (self.exit_start_s_m - ego[0]) as f32;
        obs
    }

    /// Every slot empty, the ego's features 0.
    fn empty(&self) -> [f32; OBS_LEN] {
        let mut obs = [0.0f32; OBS_LEN];
        for slot in 1..=SLOTS {
            // Odd slots lead (FV, LFV, RFV), even ones follow.
            let range = self.neighbour_range_m as f32;
            obs[EGO_FEATURES + (slot - 1) * SLOT_FEATURES + 1] = if slot % 2 == 1 { range } else { -range };
        }
        obs
    }
}

const B: Option<i64> = None;
const INPUTS: [TensorSpec; 1] = [("obs", TensorElementType::Float32, &[B, Some(OBS_LEN as i64)])];
const OUTPUTS: [TensorSpec; 1] = [("action", TensorElementType::Float32, &[B, Some(ACTION_LEN as i64)])];

/// Checks the policy metadata JSON against the contract.
fn check_metadata(meta: &serde_json::Value, problems: &mut Vec<String>) {
    let key = METADATA_KEY;
    let get = |field: &str| meta.get(field);
    for (field, want) in [("schema", POLICY_SCHEMA), ("observation", OBSERVATION_LAYOUT), ("action", ACTION_LAYOUT)] {
        match get(field).and_then(|v| v.as_str()) {
            Some(got) if got == want => {}
            Some(got) => problems.push(format!("metadata `{key}`.{field}: expected \"{want}\", found \"{got}\"")),
            None => problems.push(format!("metadata `{key}`.{field}: expected \"{want}\", found {}", show(get(field)))),
        }
    }
    for (field, want) in [("schema_version", POLICY_SCHEMA_VERSION), ("obs_len", OBS_LEN as i64), ("action_len", ACTION_LEN as i64)] {
        match get(field).and_then(|v| v.as_i64()) {
            Some(got) if got == want => {}
            _ => problems.push(format!("metadata `{key}`.{field}: expected {want}, found {}", show(get(field)))),
        }
    }
    for (field, want) in [("a_min", A_MIN_MPS2), ("a_max", A_MAX_MPS2)] {
        match get(field).and_then(|v| v.as_f64()) {
            Some(got) if (got - want).abs() <= 1e-9 => {}
            _ => problems.push(format!("metadata `{key}`.{field}: expected {want}, found {}", show(get(field)))),
        }
    }
}

/// A trained lane-change policy (observation -> action) through ONNX Runtime.
pub struct OnnxPolicy {
    file: PathBuf,
    /// FNV-1a of the file's bytes (16 hex digits): the policy's identity in fingerprints.
    content_hash: String,
    session: Mutex<Session>,
    metadata: serde_json::Value,
}

impl std::fmt::Debug for OnnxPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxPolicy").field("file", &self.file).finish()
    }
}

impl OnnxPolicy {
    /// FNV-1a of the policy file's bytes (16 hex digits): its identity in fingerprints.
    pub fn content_hash(&self) -> &str {
        &self.content_hash
    }

    /// Loads `path` (one intra-op thread: the sweep runs one episode per core) and checks it
    /// against the contract (tensor names, types, shapes, metadata); every mismatch is named
    /// in [`OnnxError::PolicyContract`].
    pub fn load(path: &Path) -> Result<Self, OnnxError> {
        let file = path.to_path_buf();
        let load_err = |message: String| OnnxError::Load { file: path.to_path_buf(), message };
        let session = open_session(path, 1)?;
        let mut problems = Vec::new();
        check_session_io(&session, &INPUTS, &OUTPUTS, &mut problems);
        let metadata = match session.metadata().map_err(|e| load_err(e.to_string()))?.custom(METADATA_KEY) {
            None => {
                problems.push(format!("metadata `{METADATA_KEY}`: missing (metadata_props has no key \"{METADATA_KEY}\")"));
                serde_json::Value::Null
            }
            Some(text) => match serde_json::from_str::<serde_json::Value>(&text) {
                Ok(v) if v.is_object() => {
                    check_metadata(&v, &mut problems);
                    v
                }
                _ => {
                    problems.push(format!("metadata `{METADATA_KEY}`: not a JSON object: {text:.80}"));
                    serde_json::Value::Null
                }
            },
        };
        if !problems.is_empty() {
            return Err(OnnxError::PolicyContract { file, problems });
        }
        let content_hash = crate::tools::file_fnv1a_hex(path).map_err(|e| load_err(format!("reading it for its content hash: {e}")))?;
        Ok(Self { file, content_hash, session: Mutex::new(session), metadata })
    }

    /// The policy file.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// The metadata JSON as stored (`trained_on` and the training settings).
    pub fn metadata(&self) -> &serde_json::Value {
        &self.metadata
    }

    /// The deterministic actions of a batch of observations (`obs.len()` a multiple of
    /// [`OBS_LEN`]), unclipped; a non-finite output is an error.
    pub fn act(&self, obs: &[f32]) -> Result<Vec<[f32; ACTION_LEN]>, OnnxError> {
        if obs.is_empty() || !obs.len().is_multiple_of(OBS_LEN) {
            return Err(OnnxError::Input(format!("{} observation values are not a whole number of {OBS_LEN}-value observations", obs.len())));
        }
        let b = obs.len() / OBS_LEN;
        let err = |message: String| OnnxError::Inference { file: self.file.clone(), message };
        let t = TensorRef::from_array_view(([b, OBS_LEN], obs)).map_err(|e| err(e.to_string()))?;
        let mut session = self.session.lock().unwrap_or_else(|p| p.into_inner());
        let outputs = session.run(ort::inputs!["obs" => t]).map_err(|e| err(e.to_string()))?;
        let value = outputs.get("action").ok_or_else(|| err("output `action` missing from the run".into()))?;
        let (shape, values) = value.try_extract_tensor::<f32>().map_err(|e| err(format!("output `action`: {e}")))?;
        let got: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
        if got != [b, ACTION_LEN] {
            return Err(err(format!("output `action` has shape {got:?}, expected [{b}, {ACTION_LEN}]")));
        }
        if let Some(pos) = values.iter().position(|x| !x.is_finite()) {
            return Err(OnnxError::NonFinite { file: self.file.clone(), tensor: "action", index: unravel(pos, &got), value: values[pos] });
        }
        Ok(values.chunks_exact(ACTION_LEN).map(|c| [c[0], c[1]]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_mismatches_are_named() {
        let meta = serde_json::json!({"schema": POLICY_SCHEMA, "schema_version": 1, "obs_len": 30, "action_len": 2, "a_min": -6.0,
            "observation": "other", "action": ACTION_LAYOUT});
        let mut p = Vec::new();
        check_metadata(&meta, &mut p);
        let all = p.join("\n");
        assert_eq!(p.len(), 3, "{all}");
        assert!(all.contains("obs_len: expected 29, found 30"), "{all}");
        assert!(all.contains("observation: expected"), "{all}");
        assert!(all.contains("a_max: expected 3, found nothing (field missing)"), "{all}");
    }

    #[test]
    fn empty_slots_read_the_range_and_the_final_observation_is_the_ego_alone() {
        let po = PolicyObservation { exit_start_s_m: 500.0, neighbour_range_m: 100.0 };
        let o = po.observe_final(&State::new(450.0, 12.0, 3.0, 0.01));
        assert_eq!(o[0], 12.0);
        assert_eq!(o[3], 50.0);
        for slot in 0..SLOTS {
            let base = EGO_FEATURES + slot * SLOT_FEATURES;
            assert_eq!(o[base], 0.0);
            assert_eq!(o[base + 1], if slot % 2 == 0 { 100.0 } else { -100.0 });
        }
    }
}
