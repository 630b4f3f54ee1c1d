//! Sliding windows over recorded trajectories: one sample per (ego, current time t) with a 4 s
//! history (20 steps of 0.2 s ending at t, from the scene builder), the six neighbours the scene
//! builder assigns at t, their local maps, and the N-step future (0.2 s steps) of the SAME
//! vehicle identities, with `future_valid`, and the ego's controls recovered exactly as
//! models/README.md "Controls recovered from ground truth" defines.

use std::collections::HashMap;

use crate::dynamics::N_VEH;
use crate::road::Corridor;
use crate::scene::builder::{nearest_lane, Observation, SceneBuilder, SceneBuilderSettings};
use crate::scene::{F_MAP, F_VEH, MAP_LANES, MAP_POINTS, MODEL_STEP_S, TH};

/// Axle distances of the contract (m), used by the control recovery.
pub(crate) const L_F_M: f64 = 1.4;
/// See [`L_F_M`].
pub(crate) const L_R_M: f64 = 1.4;
/// Longest horizon of a dataset (steps).
pub(crate) const HORIZON_MAX: usize = 25;

/// One simulation (or recording) step: every vehicle present, centre positions in the corridor
/// frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub time_s: f64,
    pub vehicles: Vec<Observation>,
}

/// A recording: consecutive frames `step_s` apart (0.1 s for SUMO and NGSIM).
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Free text naming the source (e.g. `case3/seed2`).
    pub name: String,
    /// Interval between frames (s).
    pub step_s: f64,
    pub frames: Vec<Frame>,
}

impl Recording {
    /// Vehicle ids in order of first appearance (the track enumeration of this recording).
    pub fn vehicle_ids(&self) -> Vec<String> {
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        for f in &self.frames {
            for v in &f.vehicles {
                if seen.insert(v.id.as_str()) {
                    out.push(v.id.clone());
                }
            }
        }
        out
    }
}

/// Which windows to cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowSettings {
    /// Future steps N of dt = 0.2 s (1..=25). Default 25 (5 s).
    pub horizon_steps: usize,
    /// Interval between the current times of consecutive samples of one ego (s). Default 1.0.
    pub sample_every_s: f64,
    /// Egos are taken where their s lies in this range (m). Default (0, 640): the study section.
    pub ego_s_range_m: (f64, f64),
    /// Egos need at least this many of the most recent history rows (0.2 s apart, of the 20)
    /// observed: 20 (the default) is the full history, 3.8 s back; 16 is 3 s back, the NGSIM
    /// literature's history. 1..=20.
    pub min_history_steps: usize,
    /// Scene builder settings (neighbour range 100 m, step = the recording's step).
    pub builder: SceneBuilderSettings,
}

impl Default for WindowSettings {
    fn default() -> Self {
        Self {
            horizon_steps: HORIZON_MAX,
            sample_every_s: 1.0,
            ego_s_range_m: (0.0, 640.0),
            min_history_steps: TH,
            builder: SceneBuilderSettings::default(),
        }
    }
}

/// One sample in the dataset layout (float32, row-major), models/README.md section 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// `[7,20,6]`.
    pub traj: Vec<f32>,
    /// `[7,3,10,5]`.
    pub map: Vec<f32>,
    pub mask: [bool; N_VEH],
    /// `[28]`.
    pub x_now: [f32; 28],
    /// `[28]`.
    pub x_prev: [f32; 28],
    /// `[N,28]`.
    pub x_future: Vec<f32>,
    /// `[N,7]`.
    pub future_valid: Vec<bool>,
    /// `[N,2]`.
    pub u_ego: Vec<f32>,
    /// The ego's track id (set by the caller's enumeration).
    pub track_id: i64,
    /// Vehicle lengths per slot (m; 0 for empty slots). Extra, not part of the contract.
    pub length_m: [f32; N_VEH],
    /// Slot vehicle ids (for inspection; not written).
    pub slot_ids: [Option<String>; N_VEH],
    /// Current time t (s).
    pub time_s: f64,
}

/// The ego controls of models/README.md "Controls recovered from ground truth", computed in
/// float64 from the float32 states as the Python loader does: `x_now` `[28]`, `x_future` `[N,28]`.
pub fn recover_ego_controls(x_now: &[f32; 28], x_future: &[f32], n: usize) -> Vec<f32> {
    let v_t = x_now[1] as f64;
    let wheelbase = L_F_M + L_R_M;
    let mut prev = (x_now[1] as f64, x_now[3] as f64);
    let mut out = Vec::with_capacity(2 * n);
    for k in 0..n {
        let (v, psi) = (x_future[k * 28 + 1] as f64, x_future[k * 28 + 3] as f64);
        let a = (v - prev.0) / MODEL_STEP_S;
        let delta = ((psi - prev.1) / MODEL_STEP_S * wheelbase / v_t.max(1.0)).clamp(-0.5, 0.5);
        out.push(a as f32);
        out.push(delta as f32);
        prev = (v, psi);
    }
    out
}

/// Cuts the windows of one recording. `track_id_of` maps a vehicle id to its track id.
pub fn windows(corridor: &Corridor, rec: &Recording, settings: &WindowSettings, track_id_of: &dyn Fn(&str) -> i64) -> Vec<Sample> {
    let n = settings.horizon_steps.clamp(1, HORIZON_MAX);
    let stride = ((MODEL_STEP_S / rec.step_s).round() as usize).max(1);
    let every = ((settings.sample_every_s / rec.step_s).round() as usize).max(1);
    let mut builder_settings = settings.builder;
    builder_settings.sim_step_s = rec.step_s;
    let mut builder = SceneBuilder::new(corridor, builder_settings);
    let index: Vec<HashMap<&str, usize>> =
        rec.frames.iter().map(|f| f.vehicles.iter().enumerate().map(|(k, v)| (v.id.as_str(), k)).collect()).collect();
    let mut out = Vec::new();
    for (fi, frame) in rec.frames.iter().enumerate() {
        builder.push_step(frame.time_s, &frame.vehicles);
        if fi % every != 0 || fi + stride * n >= rec.frames.len() {
            continue;
        }
        for ego in &frame.vehicles {
            if !(ego.s >= settings.ego_s_range_m.0 && ego.s <= settings.ego_s_range_m.1) {
                continue;
            }
            if !nearest_lane(corridor, ego.s, ego.y).is_some_and(|l| l.is_freeway()) {
                continue;
            }
            let future_ok = (1..=n).all(|k| index[fi + stride * k].contains_key(ego.id.as_str()));
            if !future_ok {
                continue;
            }
            let Some(slots) = builder.assign_slots(&ego.id) else { continue };
            let route_y = ego.y;
            let scene = builder.scene_for_slots(&slots, route_y);
            if scene.history[0][TH - settings.min_history_steps.clamp(1, TH)..].iter().any(|r| r[5] == 0.0) {
                continue;
            }
            let mask = scene.mask();
            let mut s = Sample {
                traj: Vec::with_capacity(N_VEH * TH * F_VEH),
                map: Vec::with_capacity(N_VEH * MAP_LANES * MAP_POINTS * F_MAP),
                mask,
                x_now: [0.0; 28],
                x_prev: [0.0; 28],
                x_future: vec![0.0; n * 28],
                future_valid: vec![false; n * N_VEH],
                u_ego: Vec::new(),
                track_id: track_id_of(&ego.id),
                length_m: [0.0; N_VEH],
                slot_ids: slots.clone(),
                time_s: frame.time_s,
            };
            for i in 0..N_VEH {
                for row in &scene.history[i] {
                    s.traj.extend(row.iter().map(|&x| if mask[i] { x as f32 } else { 0.0 }));
                }
                for lane in &scene.maps[i] {
                    for wp in lane {
                        s.map.extend(wp.iter().map(|&x| if mask[i] { x as f32 } else { 0.0 }));
                    }
                }
                let Some(v) = &scene.vehicles[i] else { continue };
                let st = v.state;
                // Not observed 0.2 s earlier: the contract's (s - v dt, v, y, psi).
                let prev = if scene.history[i][TH - 2][5] == 0.0 {
                    [st[0] - st[1] * MODEL_STEP_S, st[1], st[2], st[3]]
                } else {
                    [v.state_prev[0], v.state_prev[1], v.state_prev[2], v.state_prev[3]]
                };
                for c in 0..4 {
                    s.x_now[4 * i + c] = st[c] as f32;
                    s.x_prev[4 * i + c] = prev[c] as f32;
                }
                s.length_m[i] = v.length_m as f32;
                let id = slots[i].as_deref().expect("present slot has an id");
                for k in 0..n {
                    let f = fi + stride * (k + 1);
                    if let Some(&j) = index[f].get(id) {
                        let o = &rec.frames[f].vehicles[j];
                        let x = [o.s, o.v, o.y, o.psi];
                        for (c, xc) in x.iter().enumerate() {
                            s.x_future[k * 28 + 4 * i + c] = *xc as f32;
                        }
                        s.future_valid[k * N_VEH + i] = true;
                    }
                }
            }
            s.u_ego = recover_ego_controls(&s.x_now, &s.x_future, n);
            let finite = s.traj.iter().chain(&s.map).chain(&s.x_now).chain(&s.x_prev).chain(&s.x_future).chain(&s.u_ego).all(|x| x.is_finite());
            if finite {
                out.push(s);
            }
        }
    }
    out
}
