//! Trajectories from SUMO: the calibrated US-101 world (src/traffic) run for a case and seed
//! with FCD output every step (0.1 s), converted to corridor Frenet observations.
//!
//! Conversion per FCD sample: [`Observation::from_sumo`], the function live episodes use on
//! TraCI records (front bumper and navigational angle to the centre in the corridor frame);
//! a = SUMO's `acceleration` attribute (m/s^2, the value TraCI's getAcceleration gives a live
//! episode). Lengths and
//! widths come from the run's sampled vTypes (SUMO's passenger defaults 5.0 x 1.8 m where a type
//! does not set them). Lane changes last the world's `lane_change_duration_s` (SUMO
//! `--lanechange.duration`, the same in episodes) so that y and psi move continuously. Only vehicles on corridor lanes within `s_window_m` are kept.

use std::collections::HashMap;
use std::path::Path;

use super::windows::{Frame, Recording};
use super::DatasetError;
use crate::road::xml::{scan_file, Tag};
use crate::road::Corridor;
use crate::scene::builder::{Observation, SumoVehicle};
use crate::traffic::world_run::{RunPurpose, WorldRun};
use crate::traffic::{CaseSpec, World};

/// SUMO's passenger-car default length (m).
pub const DEFAULT_LENGTH_M: f64 = 5.0;
/// SUMO's passenger-car default width (m).
pub const DEFAULT_WIDTH_M: f64 = 1.8;

/// One recording run.
#[derive(Debug, Clone)]
pub struct RecordRequest {
    pub case: CaseSpec,
    pub seed: u64,
    /// Recorded time after the warm-up (s).
    pub duration_s: f64,
    /// Warm-up before recording starts (s); normally the world's `warmup_s`.
    pub warmup_s: f64,
    /// Keep vehicles whose s lies in this range (m).
    pub s_window_m: (f64, f64),
}

/// Runs SUMO for `req` in `dir` (created) and returns the recording (FCD deleted unless `keep`).
pub fn record_run(world: &World, req: &RecordRequest, dir: &Path, keep: bool) -> Result<Recording, DatasetError> {
    let end = req.warmup_s + req.duration_s;
    // History needs 4 s before the first sample: record from warm-up - 4 s.
    let fcd_begin_s = (req.warmup_s - 4.0).max(0.0);
    let run = WorldRun::of_case(world, &req.case, req.seed, end, RunPurpose::Recording { fcd_begin_s });
    let prepared = run.prepare(dir).map_err(|e| DatasetError::Sumo(crate::tools::error_chain(&e)))?;
    let mut dims: HashMap<String, (f64, f64)> = HashMap::new();
    for t in &prepared.types {
        let get = |k: &str, d: f64| t.params.iter().find(|(p, _)| p == k).map_or(d, |(_, v)| *v);
        dims.insert(t.id.clone(), (get("length", DEFAULT_LENGTH_M), get("width", DEFAULT_WIDTH_M)));
    }
    prepared.run_process().map_err(|e| DatasetError::Sumo(crate::tools::error_chain(&e)))?;
    let fcd = dir.join("fcd.xml");
    let name = format!("{}/seed{}", req.case.name, req.seed);
    let rec = read_fcd(&world.corridor, &fcd, &dims, world.spec.step_length_s, req.s_window_m, name)?;
    if !keep {
        let _ = std::fs::remove_file(&fcd);
    }
    Ok(rec)
}

/// Reads a SUMO FCD file (attributes id, x, y, angle, type, speed, acceleration, lane) into a
/// recording on `corridor`. `dims` maps vType id -> (length, width) m.
#[allow(clippy::result_large_err)] // the crate's XmlError, as in traffic::measure
pub fn read_fcd(
    corridor: &Corridor,
    file: &Path,
    dims: &HashMap<String, (f64, f64)>,
    step_s: f64,
    s_window_m: (f64, f64),
    name: String,
) -> Result<Recording, DatasetError> {
    let mut frames: Vec<Frame> = Vec::new();
    scan_file(file, |tag| {
        if let Tag::Start(e) = tag {
            match e.name.as_str() {
                "timestep" => frames.push(Frame { time_s: e.f64("time")?, vehicles: Vec::new() }),
                "vehicle" => {
                    let lane = e.get("lane").unwrap_or("");
                    if corridor.corridor_lane_of(lane).is_none() {
                        return Ok(());
                    }
                    let (length_m, width_m) = e.get("type").and_then(|t| dims.get(t)).copied().unwrap_or((DEFAULT_LENGTH_M, DEFAULT_WIDTH_M));
                    let v = SumoVehicle {
                        id: e.required("id")?,
                        front_x_m: e.f64("x")?,
                        front_y_m: e.f64("y")?,
                        angle_deg: e.f64("angle")?,
                        speed_mps: e.f64("speed")?,
                        accel_mps2: e.opt_f64("acceleration")?.unwrap_or(0.0),
                        length_m,
                        width_m,
                    };
                    let obs = Observation::from_sumo(corridor, &v);
                    if obs.s < s_window_m.0 || obs.s > s_window_m.1 {
                        return Ok(());
                    }
                    match frames.last_mut() {
                        Some(f) => f.vehicles.push(obs),
                        None => return Err(e.unexpected("<vehicle> before any <timestep>")),
                    }
                }
                _ => {}
            }
        }
        Ok(())
    })?;
    Ok(Recording { name, step_s, frames })
}
