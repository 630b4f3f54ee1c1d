//! The v/c x aggressiveness matrix: cases generated from two axes instead of named in the world
//! file (`mpcformer sweep --vc 0.2:1.0:0.1 --aggressive-share 0,0.5,1`).
//!
//! A cell (v/c `vc`, aggressive share `a`) is the case of demand `vc` (the world's OD flows
//! scaled by vc / reference_vc, as any case) and driver mix {aggressive: a, normal: 1 - a}; a
//! style of share 0 is left out of the mix, so the cells at a = 1 and a = 0 are the world's
//! single-style cases (Table 8's case1-3 are the cells (0.4 / 0.6 / 0.8, 1), case4-6 the
//! cells (0.4 / 0.6 / 0.8, 0)). Its name, `vc0.40_agg0.50`, is a function of its two values
//! alone (kept to [`DECIMALS`] decimals), a safe file name, and the same whatever else the grid
//! holds or the order its values were given in; so is the key its episode seeds derive from
//! ([`GridCell::seed_key`]).

use std::collections::BTreeMap;

use super::scenario::CaseSpec;

/// The style whose share the grid's second axis sets.
pub const AGGRESSIVE_STYLE: &str = "aggressive";
/// The style of the rest of the vehicles.
pub const NORMAL_STYLE: &str = "normal";
/// The largest v/c a grid may ask for (the world's v/c 0.8 is already oversaturated); a world's
/// cases have the same bound.
pub use super::scenario::VC_MAX;
/// Grid values are kept to this many decimals (their names and seeds are made of them).
pub const DECIMALS: i32 = 4;
/// The most values one axis may have.
pub const MAX_AXIS_VALUES: usize = 100;

/// A grid flag that cannot be used, with the flag and the text as given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--{flag} `{text}`: {message}")]
pub struct GridError {
    pub flag: &'static str,
    pub text: String,
    pub message: String,
}

/// One cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCell {
    /// Demand as a fraction of capacity.
    pub vc: f64,
    /// Share of the vehicles of style `aggressive`, in [0, 1]; the rest are `normal`.
    pub aggressive_share: f64,
}

impl GridCell {
    /// The case name: `vc<v/c>_agg<share>`, each with 2 to [`DECIMALS`] decimals
    /// (`vc0.40_agg0.50`, `vc0.125_agg1.00`).
    pub fn name(&self) -> String {
        format!("vc{}_agg{}", value_text(self.vc), value_text(self.aggressive_share))
    }

    /// The driver mix: {aggressive: a, normal: 1 - a}, a style of share 0 left out.
    pub fn mix(&self) -> BTreeMap<String, f64> {
        let a = self.aggressive_share;
        let normal = round(1.0 - a);
        [(AGGRESSIVE_STYLE, a), (NORMAL_STYLE, normal)].into_iter().filter(|(_, s)| *s > 0.0).map(|(n, s)| (n.to_string(), s)).collect()
    }

    /// The case this cell stands for.
    pub fn case_spec(&self) -> CaseSpec {
        CaseSpec { name: self.name(), vc: self.vc, mix: self.mix() }
    }

    /// The key the cell's episode seeds derive from (in place of a named case's position):
    /// 64-bit FNV-1a of "grid cell " and its name, so a function of its values alone.
    pub fn seed_key(&self) -> u64 {
        crate::tools::fnv1a64(format!("grid cell {}", self.name()).as_bytes())
    }
}

/// The grid: every v/c with every aggressive share, both ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub vc: Vec<f64>,
    pub aggressive_share: Vec<f64>,
}

impl Grid {
    /// Parses `--vc` and `--aggressive-share`: each a comma list (`0.4,0.6,0.8`) or an
    /// inclusive range `start:stop:step` (`0.2:1.0:0.1`). v/c must be in (0, [`VC_MAX`]],
    /// shares in [0, 1], each value with at most [`DECIMALS`] decimals, no value twice, at most
    /// [`MAX_AXIS_VALUES`] per axis.
    pub fn parse(vc: &str, aggressive_share: &str) -> Result<Grid, GridError> {
        let vc = parse_axis("vc", vc, "v/c", |x| x > 0.0 && x <= VC_MAX, &format!("(0, {VC_MAX}]"))?;
        let aggressive_share = parse_axis("aggressive-share", aggressive_share, "aggressive share", |x| (0.0..=1.0).contains(&x), "[0, 1]")?;
        Ok(Grid { vc, aggressive_share })
    }

    /// The cells, v/c-major (every share of the lowest v/c first).
    pub fn cells(&self) -> Vec<GridCell> {
        self.vc.iter().flat_map(|&vc| self.aggressive_share.iter().map(move |&aggressive_share| GridCell { vc, aggressive_share })).collect()
    }
}

/// `x` rounded to [`DECIMALS`] decimals.
fn round(x: f64) -> f64 {
    let scale = 10f64.powi(DECIMALS);
    (x * scale).round() / scale
}

/// A grid value as its name writes it: 2 to [`DECIMALS`] decimals (0.4 -> "0.40", 0.125 -> "0.125").
fn value_text(x: f64) -> String {
    let mut s = format!("{:.*}", DECIMALS as usize, round(x));
    let min_len = s.find('.').map_or(s.len(), |dot| dot + 3);
    while s.len() > min_len && s.ends_with('0') {
        s.pop();
    }
    s
}

/// Whether `x` has at most [`DECIMALS`] decimals (up to floating-point noise).
fn on_decimal_grid(x: f64) -> bool {
    let scale = 10f64.powi(DECIMALS);
    ((x * scale) - (x * scale).round()).abs() < 1e-6
}

fn parse_axis(flag: &'static str, text: &str, what: &str, valid: impl Fn(f64) -> bool, range: &str) -> Result<Vec<f64>, GridError> {
    let err = |message: String| GridError { flag, text: text.to_string(), message };
    let number = |s: &str| -> Result<f64, GridError> {
        let t = s.trim();
        if t.is_empty() {
            return Err(err("an empty value (a comma list like 0.4,0.6,0.8, or start:stop:step)".into()));
        }
        let x: f64 = t.parse().map_err(|_| err(format!("`{t}` is not a number")))?;
        if !x.is_finite() {
            return Err(err(format!("`{t}` is not a finite number")));
        }
        if !on_decimal_grid(x) {
            return Err(err(format!(
                "{t} has more than {DECIMALS} decimals (grid cells are named and seeded by their values to {DECIMALS} decimals)"
            )));
        }
        Ok(x)
    };
    let mut values = if text.contains(':') {
        let parts: Vec<&str> = text.split(':').collect();
        let [start, stop, step] = parts[..] else {
            return Err(err(format!("a range is start:stop:step, got {} parts", parts.len())));
        };
        let (start, stop, step) = (number(start)?, number(stop)?, number(step)?);
        if step <= 0.0 {
            return Err(err(format!("the step must be > 0, got {step}")));
        }
        if stop < start {
            return Err(err(format!("the stop {stop} is below the start {start}")));
        }
        let steps = ((stop - start) / step).round();
        if (start + steps * step - stop).abs() > 1e-9 {
            return Err(err(format!("the stop {stop} is not the start {start} plus a whole number of steps {step} (the range includes its stop)")));
        }
        if steps as usize + 1 > MAX_AXIS_VALUES {
            return Err(err(format!("{} values; at most {MAX_AXIS_VALUES} per axis", steps as usize + 1)));
        }
        (0..=steps as usize).map(|i| round(start + i as f64 * step)).collect::<Vec<f64>>()
    } else {
        text.split(',').map(|s| number(s).map(round)).collect::<Result<Vec<f64>, GridError>>()?
    };
    if values.len() > MAX_AXIS_VALUES {
        return Err(err(format!("{} values; at most {MAX_AXIS_VALUES} per axis", values.len())));
    }
    if let Some(bad) = values.iter().find(|x| !valid(**x)) {
        return Err(err(format!("{what} {bad} is outside {range}")));
    }
    values.sort_by(f64::total_cmp);
    if let Some(w) = values.windows(2).find(|w| w[0] == w[1]) {
        return Err(err(format!("{what} {} is given twice", w[0])));
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_lists_give_sorted_rounded_values() {
        let g = Grid::parse("0.2:1.0:0.1", "0,0.25,0.5,0.75,1").unwrap();
        assert_eq!(g.vc, vec![0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0], "0.2 + 3 x 0.1 is 0.30000000000000004 before rounding");
        assert_eq!(g.aggressive_share, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(g.cells().len(), 45);
        let g = Grid::parse(" 0.8, 0.4 ,0.6", "1:1:0.5").unwrap();
        assert_eq!((g.vc, g.aggressive_share), (vec![0.4, 0.6, 0.8], vec![1.0]));
        assert_eq!(Grid::parse("0.4", "0.5").unwrap().cells(), vec![GridCell { vc: 0.4, aggressive_share: 0.5 }]);
    }

    #[test]
    fn bad_grids_are_refused_with_the_flag_and_the_reason() {
        let e = |vc: &str, a: &str| Grid::parse(vc, a).unwrap_err().to_string();
        assert_eq!(e("0:1:0.1", "1"), "--vc `0:1:0.1`: v/c 0 is outside (0, 2]");
        assert_eq!(e("0.4,2.5", "1"), "--vc `0.4,2.5`: v/c 2.5 is outside (0, 2]");
        assert_eq!(e("0.4", "0,1.5"), "--aggressive-share `0,1.5`: aggressive share 1.5 is outside [0, 1]");
        assert_eq!(e("0.4", "-0.5"), "--aggressive-share `-0.5`: aggressive share -0.5 is outside [0, 1]");
        assert!(e("", "1").contains("an empty value"), "{}", e("", "1"));
        assert!(e("0.4,,0.6", "1").contains("an empty value"));
        assert!(e("0.4,", "1").contains("an empty value"));
        assert!(e("0.4,x", "1").contains("`x` is not a number"));
        assert!(e("nan", "1").contains("not a finite number"));
        assert!(e("0.2:1.0", "1").contains("a range is start:stop:step, got 2 parts"));
        assert!(e("0.2:1.0:0", "1").contains("the step must be > 0"));
        assert!(e("1.0:0.2:0.1", "1").contains("below the start"));
        assert!(e("0.2:1.0:0.3", "1").contains("not the start 0.2 plus a whole number of steps 0.3"));
        assert!(e("0.001:1.5:0.001", "1").contains("1500 values; at most 100"));
        assert!(e("0.4,0.40", "1").contains("v/c 0.4 is given twice"));
        assert!(e("0.12345", "1").contains("more than 4 decimals"));
    }

    #[test]
    fn names_are_safe_stable_and_made_of_the_values_alone() {
        let cell = |vc, a| GridCell { vc, aggressive_share: a };
        assert_eq!(cell(0.4, 0.5).name(), "vc0.40_agg0.50");
        assert_eq!(cell(0.125, 1.0).name(), "vc0.125_agg1.00");
        assert_eq!(cell(1.0, 0.0).name(), "vc1.00_agg0.00");
        assert_eq!(cell(3.0 * 0.1, 0.0).name(), "vc0.30_agg0.00", "3 x 0.1 is 0.30000000000000004");
        for c in Grid::parse("0.0125:1.25:0.0125", "0:1:0.0625").unwrap().cells() {
            assert!(crate::traffic::scenario::safe_name(&c.name()), "{}", c.name());
        }
        // The same cell in another grid, given in another order: the same name and seed key.
        let a = Grid::parse("0.4,0.6", "0.5,1").unwrap().cells();
        let b = Grid::parse("0.8,0.6,0.2", "1,0.25,0.5").unwrap().cells();
        let pick = |cells: &[GridCell]| *cells.iter().find(|c| c.vc == 0.6 && c.aggressive_share == 0.5).unwrap();
        assert_eq!(pick(&a).name(), pick(&b).name());
        assert_eq!(pick(&a).seed_key(), pick(&b).seed_key());
        assert_ne!(cell(0.6, 0.5).seed_key(), cell(0.5, 0.6).seed_key());
    }

    #[test]
    fn the_mix_leaves_out_a_style_of_share_zero() {
        let mix = |a| GridCell { vc: 0.4, aggressive_share: a }.mix();
        assert_eq!(mix(1.0), BTreeMap::from([("aggressive".to_string(), 1.0)]), "Table 8's case1 mix");
        assert_eq!(mix(0.0), BTreeMap::from([("normal".to_string(), 1.0)]), "Table 8's case4 mix");
        assert_eq!(mix(0.3), BTreeMap::from([("aggressive".to_string(), 0.3), ("normal".to_string(), 0.7)]));
        let spec = GridCell { vc: 0.6, aggressive_share: 0.75 }.case_spec();
        assert_eq!((spec.name.as_str(), spec.vc, spec.mix["normal"]), ("vc0.60_agg0.75", 0.6, 0.25));
    }
}
