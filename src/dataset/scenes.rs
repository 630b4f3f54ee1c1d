//! Complete local scenes of NGSIM US-101 (`us101_scenes/`: `scenes.csv`, `tracks.csv`; the
//! shared folder's README, section "us101_scenes") -> one [`Recording`] per scene on the corridor
//! frame.
//!
//! Each scene holds EVERY vehicle of a 150-260 m patch for 2.7-16.6 s at 10 Hz (flattened from
//! CommonRoad's `USA_US101-*.xml`; the underlying data is NGSIM, same Vehicle_IDs as the metric
//! subset). Only the scenes anchored to the subset by a rigid fit (`scenes.csv` `fit_vehicles`
//! filled) carry NGSIM local metres (`local_x_m_est`, `local_y_m_est`: front-centre, x from the
//! section's left edge); they are read, the others are left out and named ([`Scenes::left_out`]):
//! without the anchor their lanes are unknown. A state becomes an [`NgsimRow`] (frame = the
//! scene's `step`, 0.1 s apart, at NGSIM's Global_Time `t0_global_time_ms` + 100 ms x step, the
//! subset's clock; the vehicle's own length and width) and the scene a recording
//! through [`ngsim::recording`], so positions (s = local_y - length / 2, y = 18.3 - local_x) and
//! headings (from the positions over +-0.5 s) follow exactly the rule of the subset's datasets.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::ngsim::{self, NgsimRow};
use super::windows::Recording;
use super::DatasetError;

/// What to do where the material is absent: the files cannot be fetched, only checked.
pub const SCENES_MISSING_HELP: &str = "the complete scenes (us101_scenes/scenes.csv and tracks.csv) are this project's flattening of \
     CommonRoad 2018b's USA_US101-*.xml scenarios (repository hans66hsu/commonroad-search, folder scenarios/exercise): scripts/get_ngsim \
     cannot fetch them but checks a copy against scripts/ngsim_manifest.tsv (`scripts/get_ngsim --verify`); put them in \
     $MPCFORMER_SHARED/ngsim/us101_scenes (default ../shared/ngsim); tests/fixtures/shared/ngsim/us101_scenes holds an excerpt";

/// One anchored scene: its states as NGSIM rows (frame = step).
#[derive(Debug, Clone, PartialEq)]
pub struct NgsimScene {
    /// The CommonRoad scenario name (e.g. `USA_US101-26_1_T-1`).
    pub name: String,
    /// Every state of every vehicle of the scene, in file order.
    pub rows: Vec<NgsimRow>,
}

impl NgsimScene {
    /// The scene on the corridor frame (tracks named by Vehicle_ID; `id#1` after a gap).
    pub fn recording(&self) -> Recording {
        ngsim::recording(&self.rows, &self.name)
    }
}

/// The complete scenes of one folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenes {
    /// The anchored scenes, in the order of `scenes.csv`.
    pub scenes: Vec<NgsimScene>,
    /// Scenes of `scenes.csv` left out because they are not anchored (no NGSIM local metres).
    pub left_out: Vec<String>,
}

/// Column indices of `file`'s header line `header` for `names`, or an error naming the first missing one.
fn columns<const K: usize>(file: &Path, header: &str, names: [&str; K]) -> Result<[usize; K], DatasetError> {
    let fields: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut out = [0; K];
    for (slot, name) in out.iter_mut().zip(names) {
        *slot = fields.iter().position(|f| *f == name).ok_or_else(|| DatasetError::Parse {
            file: file.to_path_buf(),
            line: 1,
            message: format!("header has no column `{name}` (got: {header})"),
        })?;
    }
    Ok(out)
}

fn read_text(file: &Path) -> Result<String, DatasetError> {
    if !file.exists() {
        return Err(DatasetError::Format { file: file.to_path_buf(), message: format!("missing: {SCENES_MISSING_HELP}") });
    }
    std::fs::read_to_string(file).map_err(|source| DatasetError::Io { file: file.to_path_buf(), source })
}

/// Reads `dir/scenes.csv` and `dir/tracks.csv`. Fails naming the file and line for a missing
/// file or column, a field that is not a number, a track of a scene `scenes.csv` does not list,
/// an anchored scene's state without its local metres, or a (vehicle, step) given twice.
pub fn read_scenes(dir: &Path) -> Result<Scenes, DatasetError> {
    let scenes_file = dir.join("scenes.csv");
    let tracks_file = dir.join("tracks.csv");
    let scenes_text = read_text(&scenes_file)?;
    let tracks_text = read_text(&tracks_file)?;

    // scenes.csv: the scene names and whether each is anchored.
    let mut lines = scenes_text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| DatasetError::Format { file: scenes_file.clone(), message: "empty file".into() })?;
    let [c_scene, c_fit, c_t0] = columns(&scenes_file, header, ["scene", "fit_vehicles", "t0_global_time_ms"])?;
    let mut anchored: BTreeMap<String, bool> = BTreeMap::new();
    let mut t0_ms: BTreeMap<String, i64> = BTreeMap::new();
    let mut order = Vec::new();
    for (k, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |message: String| DatasetError::Parse { file: scenes_file.clone(), line: k + 1, message };
        let name = f.get(c_scene).filter(|s| !s.is_empty()).ok_or_else(|| bad("no scene name".into()))?;
        let fit = f.get(c_fit).copied().unwrap_or("");
        let is_anchored =
            if fit.is_empty() { false } else { fit.parse::<u32>().map_err(|_| bad(format!("column `fit_vehicles`: `{fit}` is not a count")))? >= 1 };
        if anchored.insert(name.to_string(), is_anchored).is_some() {
            return Err(bad(format!("scene `{name}` listed twice")));
        }
        if is_anchored {
            let t0 = f.get(c_t0).copied().unwrap_or("");
            let t0 = t0
                .parse::<i64>()
                .map_err(|_| bad(format!("column `t0_global_time_ms`: `{t0}` is not a Global_Time in ms (an anchored scene needs its start)")))?;
            t0_ms.insert(name.to_string(), t0);
        }
        order.push(name.to_string());
    }

    // tracks.csv: the anchored scenes' states.
    let mut lines = tracks_text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| DatasetError::Format { file: tracks_file.clone(), message: "empty file".into() })?;
    let names = ["scene", "ngsim_vehicle_id", "step", "v_mps", "a_mps2", "length_m", "width_m", "local_x_m_est", "local_y_m_est"];
    let [c_scene, c_id, c_step, c_v, c_a, c_len, c_wid, c_lx, c_ly] = columns(&tracks_file, header, names)?;
    let mut rows: BTreeMap<String, Vec<NgsimRow>> = BTreeMap::new();
    let mut seen: std::collections::HashSet<(String, i64, i64)> = std::collections::HashSet::new();
    for (k, line) in lines {
        let ln = k + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |message: String| DatasetError::Parse { file: tracks_file.clone(), line: ln, message };
        let field =
            |c: usize| f.get(c).copied().ok_or_else(|| bad(format!("missing column {} (`{}`)", c + 1, header.split(',').nth(c).unwrap_or("?"))));
        let num = |c: usize| -> Result<f64, DatasetError> {
            let t = field(c)?;
            t.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("column {} (`{}`): `{t}` is not a number", c + 1, header.split(',').nth(c).unwrap_or("?"))))
        };
        let scene = field(c_scene)?;
        let Some(&is_anchored) = anchored.get(scene) else {
            return Err(bad(format!("scene `{scene}` is not in {}", scenes_file.display())));
        };
        if !is_anchored {
            continue;
        }
        if field(c_lx)?.is_empty() || field(c_ly)?.is_empty() {
            return Err(bad(format!("scene `{scene}` is anchored but this state has no local_x_m_est / local_y_m_est")));
        }
        let id = num(c_id)?;
        let step = num(c_step)?;
        if id.fract() != 0.0 || step.fract() != 0.0 || step < 0.0 {
            return Err(bad(format!("ngsim_vehicle_id `{}` and step `{}` must be whole numbers, the step >= 0", field(c_id)?, field(c_step)?)));
        }
        let (id, step) = (id as i64, step as i64);
        if !seen.insert((scene.to_string(), id, step)) {
            return Err(bad(format!("vehicle {id} at step {step} of scene `{scene}` given twice")));
        }
        let (length_m, width_m) = (num(c_len)?, num(c_wid)?);
        if length_m <= 0.0 || width_m <= 0.0 {
            return Err(bad(format!("vehicle size {length_m} x {width_m} m must be positive")));
        }
        rows.entry(scene.to_string()).or_default().push(NgsimRow {
            vehicle_id: id,
            frame: step,
            time_ms: t0_ms[scene] + 100 * step,
            local_x_m: num(c_lx)?,
            local_y_m: num(c_ly)?,
            length_m,
            width_m,
            v_mps: num(c_v)?,
            a_mps2: num(c_a)?,
            lane_id: None,
        });
    }
    let mut scenes = Vec::new();
    let mut left_out = Vec::new();
    for name in order {
        if !anchored[&name] {
            left_out.push(name);
        } else if let Some(r) = rows.remove(&name) {
            scenes.push(NgsimScene { name, rows: r });
        }
    }
    Ok(Scenes { scenes, left_out })
}

/// The NGSIM Vehicle_ID of a recording's track name (`595`, or `595#1` after a gap).
pub fn vehicle_id_of_track(track: &str) -> Option<i64> {
    track.split('#').next()?.parse().ok()
}

/// The shared folder's complete scenes: `$MPCFORMER_SHARED/ngsim/us101_scenes`, else
/// `../shared/ngsim/us101_scenes` beside the project.
pub fn shared_scenes_dir() -> PathBuf {
    crate::tools::shared_ngsim_dir().join("us101_scenes")
}
