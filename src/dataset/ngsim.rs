//! NGSIM trajectory files -> recordings on the corridor frame.
//!
//! Two layouts, recognised from the first line:
//! - the standard 18-column NGSIM trajectory file (feet; comma or whitespace separated, with or
//!   without a header): Vehicle_ID, Frame_ID, Total_Frames, Global_Time, Local_X, Local_Y,
//!   Global_X, Global_Y, v_Length, v_Width, v_Class, v_Vel, v_Acc, Lane_ID, Preceding, Following,
//!   Space_Headway, Time_Headway;
//! - the redistributed metric subset (`../shared/ngsim/us101_subset/trajectories.csv`, header
//!   `Vehicle_ID,Frame_ID,Total_Frames,Global_Time,local_x(m),local_y(m),v_Vel(m),v_Acc(m),...`),
//!   which has no vehicle size (4.5 x 1.8 m are assumed).
//!
//! Mapping onto the corridor frame (common brief; the study section is taken as straight along
//! s, as the corridor's Frenet frame does): NGSIM Local_Y is the front-centre position along the
//! section from its upstream end and Local_X the lateral position from the section's LEFT edge
//! (lane 1 leftmost, 12 ft lanes). Hence
//! `s = Local_Y - length / 2` (centre) and `y = 5 * 3.66 - Local_X` (m): the left edge of lane 1
//! (our main lane 4) is y = 18.3, lane k (1..5) has its centre at y = (5 - k + 0.5) * 3.66, and
//! lane 6 (the auxiliary lane) at y = -1.83. v = v_Vel, a = v_Acc. NGSIM has no heading:
//! psi = atan2(dy, ds) over a centred window of +-5 frames (1 s), 0 below 1 m/s, clipped to
//! +-0.3 rad. Frames are 0.1 s on NGSIM's one clock, Global_Time (time = Global_Time, in s since
//! the Unix epoch): Frame_ID restarts in each of US-101's three 15-minute periods, so a file that
//! holds several periods (the metric subset does) would otherwise put vehicles of different
//! periods on the road together; Global_Time also places the complete scenes
//! ([`super::scenes`]) on the same timeline, which the split by time block needs
//! ([`super::split`]). A vehicle id whose frames have a gap is split into tracks `id`, `id#1`, ...

use std::collections::BTreeMap;
use std::path::Path;

use super::windows::{Frame, Recording};
use super::DatasetError;
use crate::scene::builder::Observation;

/// Feet to metres.
pub const FT_M: f64 = 0.3048;
/// Lateral position of the section's left edge in the corridor frame (m): five 3.66 m lanes.
pub(crate) const LEFT_EDGE_Y_M: f64 = 5.0 * 3.66;
/// Assumed size where the file has none (m).
pub(crate) const DEFAULT_SIZE_M: (f64, f64) = (4.5, 1.8);
/// NGSIM frame interval (s).
pub(crate) const FRAME_S: f64 = 0.1;

/// One NGSIM row in metres (front-centre positions as in the file).
#[derive(Debug, Clone, PartialEq)]
pub struct NgsimRow {
    pub vehicle_id: i64,
    /// Frame_ID as in the file (it restarts in each period; the recording's clock is `time_ms`).
    pub frame: i64,
    /// NGSIM Global_Time (ms since the Unix epoch; a multiple of the 100 ms frame).
    pub time_ms: i64,
    /// Lateral from the left edge (m).
    pub local_x_m: f64,
    /// Longitudinal front position (m).
    pub local_y_m: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub v_mps: f64,
    pub a_mps2: f64,
    /// NGSIM Lane_ID where the file has it.
    pub lane_id: Option<i64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Layout {
    /// 18 columns, feet.
    Standard,
    /// The metric subset: column indices of local_x, local_y, v, a.
    Metric { t: usize, x: usize, y: usize, v: usize, a: usize },
}

fn split_fields(line: &str) -> Vec<&str> {
    if line.contains(',') {
        line.split(',').map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

/// Reads up to `max_rows` data rows (all if None) of an NGSIM file.
pub fn read_rows(file: &Path, max_rows: Option<usize>) -> Result<Vec<NgsimRow>, DatasetError> {
    let text = std::fs::read_to_string(file).map_err(|source| DatasetError::Io { file: file.to_path_buf(), source })?;
    let bad = |line: usize, message: String| DatasetError::Parse { file: file.to_path_buf(), line, message };
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()).peekable();
    let Some(&(_, first)) = lines.peek() else { return Ok(Vec::new()) };
    let first_fields = split_fields(first);
    let has_header = first_fields.first().is_some_and(|f| f.parse::<f64>().is_err());
    let layout = if has_header {
        let names: Vec<String> = first_fields.iter().map(|f| f.to_ascii_lowercase()).collect();
        let find = |n: &str| names.iter().position(|x| x == n);
        lines.next();
        if let (Some(t), Some(x), Some(y), Some(v), Some(a)) =
            (find("global_time"), find("local_x(m)"), find("local_y(m)"), find("v_vel(m)"), find("v_acc(m)"))
        {
            Layout::Metric { t, x, y, v, a }
        } else if names.len() >= 18 && find("local_x").is_some() && find("v_length").is_some() {
            Layout::Standard
        } else {
            return Err(bad(1, format!("unknown header (expected the 18 NGSIM columns or the metric subset's): {first}")));
        }
    } else {
        Layout::Standard
    };
    let mut rows = Vec::new();
    for (k, line) in lines {
        if max_rows.is_some_and(|m| rows.len() >= m) {
            break;
        }
        let ln = k + 1;
        let f = split_fields(line);
        let num = |i: usize, name: &str| -> Result<f64, DatasetError> {
            let t = f.get(i).ok_or_else(|| bad(ln, format!("missing column {} ({name})", i + 1)))?;
            t.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| bad(ln, format!("column {} ({name}): `{t}` is not a number", i + 1)))
        };
        let row = match layout {
            Layout::Standard => {
                if f.len() < 18 {
                    return Err(bad(ln, format!("{} columns, expected 18", f.len())));
                }
                NgsimRow {
                    vehicle_id: num(0, "Vehicle_ID")? as i64,
                    frame: num(1, "Frame_ID")? as i64,
                    time_ms: num(3, "Global_Time")? as i64,
                    local_x_m: num(4, "Local_X")? * FT_M,
                    local_y_m: num(5, "Local_Y")? * FT_M,
                    length_m: num(8, "v_Length")? * FT_M,
                    width_m: num(9, "v_Width")? * FT_M,
                    v_mps: num(11, "v_Vel")? * FT_M,
                    a_mps2: num(12, "v_Acc")? * FT_M,
                    lane_id: Some(num(13, "Lane_ID")? as i64),
                }
            }
            Layout::Metric { t, x, y, v, a } => NgsimRow {
                vehicle_id: num(0, "Vehicle_ID")? as i64,
                frame: num(1, "Frame_ID")? as i64,
                time_ms: num(t, "Global_Time")? as i64,
                local_x_m: num(x, "local_x(m)")?,
                local_y_m: num(y, "local_y(m)")?,
                length_m: DEFAULT_SIZE_M.0,
                width_m: DEFAULT_SIZE_M.1,
                v_mps: num(v, "v_Vel(m)")?,
                a_mps2: num(a, "v_Acc(m)")?,
                lane_id: None,
            },
        };
        rows.push(row);
    }
    Ok(rows)
}

/// Corridor-frame centre (s, y) of a row (module docs).
pub(crate) fn corridor_position(r: &NgsimRow) -> (f64, f64) {
    (r.local_y_m - 0.5 * r.length_m, LEFT_EDGE_Y_M - r.local_x_m)
}

/// The 0.1 s frame of a row on NGSIM's clock (Global_Time / 100 ms, rounded).
fn clock_frame(r: &NgsimRow) -> i64 {
    (r.time_ms as f64 / (FRAME_S * 1000.0)).round() as i64
}

/// Rows -> one recording (frames 0.1 s apart from the first to the last frame present, on
/// NGSIM's clock: `time_s` = Global_Time in s).
pub fn recording(rows: &[NgsimRow], name: &str) -> Recording {
    // Tracks: per vehicle id, rows sorted by frame, split at gaps.
    let mut by_vehicle: BTreeMap<i64, Vec<&NgsimRow>> = BTreeMap::new();
    for r in rows {
        by_vehicle.entry(r.vehicle_id).or_default().push(r);
    }
    let mut per_frame: BTreeMap<i64, Vec<Observation>> = BTreeMap::new();
    for (id, mut rs) in by_vehicle {
        rs.sort_by_key(|r| clock_frame(r));
        rs.dedup_by_key(|r| clock_frame(r));
        let mut segment = 0;
        let mut start = 0;
        for k in 0..rs.len() {
            let end_of_segment = k + 1 == rs.len() || clock_frame(rs[k + 1]) != clock_frame(rs[k]) + 1;
            if !end_of_segment {
                continue;
            }
            let seg = &rs[start..=k];
            let track = if segment == 0 { id.to_string() } else { format!("{id}#{segment}") };
            let pos: Vec<(f64, f64)> = seg.iter().map(|r| corridor_position(r)).collect();
            for (j, r) in seg.iter().enumerate() {
                let (lo, hi) = (j.saturating_sub(5), (j + 5).min(seg.len() - 1));
                let (ds, dy) = (pos[hi].0 - pos[lo].0, pos[hi].1 - pos[lo].1);
                let psi = if r.v_mps < 1.0 || hi == lo || ds <= 0.0 { 0.0 } else { dy.atan2(ds).clamp(-0.3, 0.3) };
                per_frame.entry(clock_frame(r)).or_default().push(Observation {
                    id: track.clone(),
                    s: pos[j].0,
                    y: pos[j].1,
                    v: r.v_mps,
                    psi,
                    a: r.a_mps2,
                    length_m: r.length_m,
                    width_m: r.width_m,
                });
            }
            segment += 1;
            start = k + 1;
        }
    }
    let (Some(&first), Some(&last)) = (per_frame.keys().next(), per_frame.keys().next_back()) else {
        return Recording { name: name.to_string(), step_s: FRAME_S, frames: Vec::new() };
    };
    let frames = (first..=last).map(|f| Frame { time_s: f as f64 * FRAME_S, vehicles: per_frame.remove(&f).unwrap_or_default() }).collect();
    Recording { name: name.to_string(), step_s: FRAME_S, frames }
}
