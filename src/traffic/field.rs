//! The space-time speed field of the study section (rows = 20 ft cells from the upstream end,
//! columns = 5 s cells; m/s, None where no vehicle was): the measures compared with NGSIM
//! (`speed_field.csv`, `speed_by_time.csv`): cell and coarse-cell RMSE, mean and space-mean
//! speed, congested share, waves, the speed by sixth of the section and by 5-minute window.
//!
//! Every measure is computed by the same function on both fields, so the comparison does not
//! depend on how a field was made.

use super::sim::{MACRO_CELL_M, MACRO_CELL_S};
use crate::metrics::stats;

/// A cell slower than this is congested (km/h).
pub(crate) const CONGESTED_BELOW_KMH: f64 = 40.0;
/// Cells averaged at each end of the section for the wave speed (8 x 20 ft = 49 m).
pub(crate) const WAVE_BAND_ROWS: usize = 8;
/// Longest lag searched for the wave speed (cells of 5 s: 300 s).
pub(crate) const WAVE_MAX_LAG: usize = 60;
/// Moving-mean window removed before the cross-correlation (cells of 5 s: 300 s), so the slow
/// trend of the morning does not dominate the waves.
pub(crate) const WAVE_DETREND: usize = 60;

/// Coarse cells of the smoothed comparison: 100 m ...
pub(crate) const COARSE_CELL_M: f64 = 100.0;
/// ... x 60 s.
pub(crate) const COARSE_CELL_S: f64 = 60.0;
/// Parts of the section the speed profile is cut into (by rows, upstream first).
pub(crate) const SIXTHS: usize = 6;
/// The window of the speed over time (s): 5 minutes.
pub(crate) const TIME_WINDOW_S: f64 = 300.0;

/// A field of optional speeds (m/s).
pub type Field = [Vec<Option<f64>>];

/// The measures of one field (km/h, share in 0..1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FieldMeasures {
    /// RMSE against the reference field over cells both have (0 for the reference itself).
    pub cell_rmse_kmh: f64,
    /// Mean over cells with data.
    pub mean_speed_kmh: f64,
    /// Share of cells with data below [`CONGESTED_BELOW_KMH`].
    pub congested_share: f64,
    /// Speed at which speed variations travel from the downstream band to the upstream band
    /// (positive = upstream, as stop-and-go waves do); NaN when the correlation is not positive.
    pub wave_speed_kmh: f64,
    /// The cross-correlation at the chosen lag.
    pub wave_correlation: f64,
    /// RMSE against the reference after both are averaged into [`coarse`] cells.
    pub coarse_cell_rmse_kmh: f64,
    /// Mean cell speed of each sixth of the rows ([`sixths_kmh`]).
    pub sixths_kmh: [f64; SIXTHS],
}

/// A reference field (no gaps) as an optional field.
pub(crate) fn as_field(rows: &[Vec<f64>]) -> Vec<Vec<Option<f64>>> {
    rows.iter().map(|r| r.iter().map(|&v| Some(v)).collect()).collect()
}

/// The measures of `field` (first `cols` columns), with the RMSEs against `reference`: every
/// measure but the fine cell RMSE is made from the fields' [`FieldSummary`]s, so a reference
/// known only by its summary gives the same figures (`fine: None`).
pub(crate) fn field_measures(field: &Field, reference: &Reference, cols: usize) -> FieldMeasures {
    let own = FieldSummary::of(field, None);
    let mut m = own.measures(cols);
    m.coarse_cell_rmse_kmh = rmse_kmh(&own.coarse(cols), &reference.summary.coarse(cols));
    m.cell_rmse_kmh = match reference.fine {
        Some(fine) => {
            let crop = |f: &Field| -> Vec<Vec<Option<f64>>> { f.iter().map(|r| r.iter().take(cols).copied().collect()).collect() };
            rmse_kmh(&crop(field), &crop(fine))
        }
        None => f64::NAN,
    };
    m
}

/// A reference field: its summary, and the fine field where it is known.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Reference<'a> {
    pub summary: &'a FieldSummary,
    /// The fine field (None: only the summary is known; the fine cell RMSE is NaN then).
    pub fine: Option<&'a Field>,
}

/// The flow (veh/s) and density (veh/m) fields beside a speed field, same shape.
pub type FlowDensity<'a> = (&'a [Vec<f64>], &'a [Vec<f64>]);

/// A cell sum: the sum of the speeds (m/s) of the cells with data, and their number.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CellSum {
    pub sum: f64,
    pub n: usize,
}

impl CellSum {
    fn add(&mut self, v: f64) {
        self.sum += v;
        self.n += 1;
    }

    fn merge(&mut self, o: &CellSum) {
        self.sum += o.sum;
        self.n += o.n;
    }

    fn mean(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

/// One 5 s column of a [`FieldSummary`].
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnSummary {
    /// Per coarse row ([`COARSE_CELL_M`], upstream first): the cells of the column in it.
    pub coarse: Vec<CellSum>,
    /// Per sixth of the rows ([`sixths_kmh`]), upstream first.
    pub sixths: [CellSum; SIXTHS],
    /// The [`WAVE_BAND_ROWS`] most upstream and most downstream rows.
    pub up: CellSum,
    pub down: CellSum,
    /// Cells with data below [`CONGESTED_BELOW_KMH`].
    pub slow: usize,
    /// Sums over the rows of the flow (veh/s) and the density (veh/m) where the field has them
    /// (NGSIM's; None for a simulated field, whose space-mean speed comes from its samples).
    pub flow_density: Option<(f64, f64)>,
}

/// Per 5 s column of a speed field, the sums and counts every measure of [`field_measures`] but
/// the fine cell RMSE is made of: the form NGSIM's macro field is shipped in
/// (`scenarios/ngsim_macro_summary.csv`, written by `mpcformer ngsim-summary`), so `calibrate`
/// compares all but the fine cell RMSE, the profile RMSE and the picture of NGSIM's fine field
/// without the full field.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldSummary {
    /// Fine rows (20 ft cells) of the summarised field.
    pub rows: usize,
    /// First column first.
    pub columns: Vec<ColumnSummary>,
}

/// The coarse cell (along one axis) holding the centre of fine cell `i`.
fn coarse_of(i: usize, cell: f64, coarse_cell: f64) -> usize {
    ((i as f64 + 0.5) * cell / coarse_cell) as usize
}

impl FieldSummary {
    /// The summary of `field` (rows of 20 ft from the upstream end, columns of 5 s), with the
    /// flow (veh/s) and density (veh/m) fields of the same shape where known.
    pub fn of(field: &Field, flow_density: Option<FlowDensity>) -> Self {
        let rows = field.len();
        let cols = field.iter().map(Vec::len).max().unwrap_or(0);
        let n_coarse = if rows == 0 { 0 } else { coarse_of(rows - 1, MACRO_CELL_M, COARSE_CELL_M) + 1 };
        let columns = (0..cols)
            .map(|c| {
                let mut col = ColumnSummary {
                    coarse: vec![CellSum::default(); n_coarse],
                    sixths: [CellSum::default(); SIXTHS],
                    up: CellSum::default(),
                    down: CellSum::default(),
                    slow: 0,
                    flow_density: flow_density.map(|(q, k)| {
                        let total = |m: &[Vec<f64>]| m.iter().filter_map(|r| r.get(c)).sum::<f64>();
                        (total(q), total(k))
                    }),
                };
                for (r, row) in field.iter().enumerate() {
                    let Some(Some(v)) = row.get(c).copied() else { continue };
                    col.coarse[coarse_of(r, MACRO_CELL_M, COARSE_CELL_M)].add(v);
                    col.sixths[r * SIXTHS / rows].add(v);
                    if r < WAVE_BAND_ROWS {
                        col.up.add(v);
                    }
                    if r + WAVE_BAND_ROWS >= rows {
                        col.down.add(v);
                    }
                    if v * 3.6 < CONGESTED_BELOW_KMH {
                        col.slow += 1;
                    }
                }
                col
            })
            .collect();
        FieldSummary { rows, columns }
    }

    /// The first `cols` columns (all there are if fewer).
    fn first(&self, cols: usize) -> &[ColumnSummary] {
        &self.columns[..cols.min(self.columns.len())]
    }

    /// All cells of one column.
    fn total(col: &ColumnSummary) -> CellSum {
        let mut t = CellSum::default();
        col.sixths.iter().for_each(|s| t.merge(s));
        t
    }

    /// The measures of the summarised field over its first `cols` columns; its RMSEs are NaN
    /// (they need a second field: [`field_measures`]).
    pub(crate) fn measures(&self, cols: usize) -> FieldMeasures {
        let columns = self.first(cols);
        let mut all = CellSum::default();
        columns.iter().for_each(|c| all.merge(&Self::total(c)));
        let slow: usize = columns.iter().map(|c| c.slow).sum();
        let (wave_speed_kmh, wave_correlation) = self.wave_speed(cols);
        FieldMeasures {
            cell_rmse_kmh: f64::NAN,
            coarse_cell_rmse_kmh: f64::NAN,
            mean_speed_kmh: all.mean().map_or(f64::NAN, |v| v * 3.6),
            congested_share: if all.n > 0 { slow as f64 / all.n as f64 } else { f64::NAN },
            wave_speed_kmh,
            wave_correlation,
            sixths_kmh: self.sixths_kmh(cols),
        }
    }

    /// [`sixths_kmh`] of the summarised field.
    pub(crate) fn sixths_kmh(&self, cols: usize) -> [f64; SIXTHS] {
        std::array::from_fn(|k| {
            let mut s = CellSum::default();
            self.first(cols).iter().for_each(|c| s.merge(&c.sixths[k]));
            s.mean().map_or(f64::NAN, |v| v * 3.6)
        })
    }

    /// [`window_means_kmh`] of the summarised field.
    pub(crate) fn window_means_kmh(&self, cols: usize) -> Vec<f64> {
        let per = (TIME_WINDOW_S / MACRO_CELL_S).round() as usize;
        self.first(cols)
            .chunks(per)
            .map(|w| {
                let mut s = CellSum::default();
                w.iter().for_each(|c| s.merge(&Self::total(c)));
                s.mean().map_or(f64::NAN, |v| v * 3.6)
            })
            .collect()
    }

    /// [`coarse`] of the summarised field.
    pub(crate) fn coarse(&self, cols: usize) -> Vec<Vec<Option<f64>>> {
        let columns = self.first(cols);
        let Some(first) = columns.first() else { return Vec::new() };
        let n_cols = coarse_of(columns.len() - 1, MACRO_CELL_S, COARSE_CELL_S) + 1;
        let mut sum = vec![vec![CellSum::default(); n_cols]; first.coarse.len()];
        for (c, col) in columns.iter().enumerate() {
            for (k, s) in col.coarse.iter().enumerate() {
                sum[k][coarse_of(c, MACRO_CELL_S, COARSE_CELL_S)].merge(s);
            }
        }
        sum.into_iter().map(|row| row.iter().map(CellSum::mean).collect()).collect()
    }

    /// [`space_mean_speed_kmh`] of the summarised field; NaN without flows and densities.
    pub(crate) fn space_mean_speed_kmh(&self, cols: usize) -> f64 {
        let (mut q, mut k) = (0.0, 0.0);
        for c in self.first(cols) {
            let Some((cq, ck)) = c.flow_density else { return f64::NAN };
            q += cq;
            k += ck;
        }
        if k > 0.0 {
            q / k * 3.6
        } else {
            f64::NAN
        }
    }

    /// [`wave_speed`] of the summarised field.
    pub(crate) fn wave_speed(&self, cols: usize) -> (f64, f64) {
        let columns = self.first(cols);
        let series = |band: fn(&ColumnSummary) -> CellSum| fill_gaps(columns.iter().map(|c| band(c).mean()).collect());
        wave_of_bands(&series(|c| c.up), &series(|c| c.down), self.rows, columns.len())
    }

    /// The summary as CSV text (values written so that they read back exactly); `comments`
    /// become `#` lines above the header.
    pub fn to_csv(&self, comments: &[String]) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        for c in comments {
            let _ = writeln!(s, "# {c}");
        }
        let n_coarse = self.columns.first().map_or(0, |c| c.coarse.len());
        let _ = writeln!(s, "# fine_rows={}", self.rows);
        let mut header = vec!["column".to_string(), "slow".into(), "flow_vehps".into(), "density_vehpm".into()];
        let mut names = vec!["up".to_string(), "down".to_string()];
        names.extend((1..=SIXTHS).map(|k| format!("sixth{k}")));
        names.extend((1..=n_coarse).map(|k| format!("coarse{k}")));
        for n in &names {
            header.push(format!("{n}_sum"));
            header.push(format!("{n}_n"));
        }
        let _ = writeln!(s, "{}", header.join(","));
        for (i, c) in self.columns.iter().enumerate() {
            let (q, k) = c.flow_density.map_or((String::new(), String::new()), |(q, k)| (q.to_string(), k.to_string()));
            let _ = write!(s, "{i},{},{q},{k}", c.slow);
            for cell in [c.up, c.down].iter().chain(&c.sixths).chain(&c.coarse) {
                let _ = write!(s, ",{},{}", cell.sum, cell.n);
            }
            s.push('\n');
        }
        s
    }

    /// Reads [`FieldSummary::to_csv`]'s text; the error names the line and what is wrong.
    pub fn from_csv(text: &str) -> Result<Self, String> {
        let mut rows = None;
        let mut header: Option<Vec<&str>> = None;
        let mut columns = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let at = |m: String| format!("line {}: {m}", i + 1);
            if let Some(c) = line.strip_prefix('#') {
                if let Some(r) = c.trim().strip_prefix("fine_rows=") {
                    rows = Some(r.parse::<usize>().map_err(|e| at(format!("fine_rows `{r}`: {e}")))?);
                }
                continue;
            }
            let Some(h) = &header else {
                let names: Vec<&str> = line.split(',').collect();
                if names.len() < 4 || !names.len().is_multiple_of(2) {
                    return Err(at(format!("header with {} columns: expected 4 and pairs of sum and count", names.len())));
                }
                header = Some(names);
                continue;
            };
            let f: Vec<&str> = line.split(',').collect();
            if f.len() != h.len() {
                return Err(at(format!("{} fields, the header has {}", f.len(), h.len())));
            }
            let num = |j: usize| f[j].parse::<f64>().map_err(|e| at(format!("column `{}`: `{}`: {e}", h[j], f[j])));
            let count = |j: usize| f[j].parse::<usize>().map_err(|e| at(format!("column `{}`: `{}`: {e}", h[j], f[j])));
            if count(0)? != columns.len() {
                return Err(at(format!("column index {}, expected {}", f[0], columns.len())));
            }
            let flow_density = if f[2].is_empty() { None } else { Some((num(2)?, num(3)?)) };
            let cells: Vec<CellSum> =
                (4..f.len()).step_by(2).map(|j| Ok(CellSum { sum: num(j)?, n: count(j + 1)? })).collect::<Result<_, String>>()?;
            if cells.len() < 2 + SIXTHS {
                return Err(at(format!("{} cell sums, expected at least {}", cells.len(), 2 + SIXTHS)));
            }
            columns.push(ColumnSummary {
                up: cells[0],
                down: cells[1],
                sixths: std::array::from_fn(|k| cells[2 + k]),
                coarse: cells[2 + SIXTHS..].to_vec(),
                slow: count(1)?,
                flow_density,
            });
        }
        let rows = rows.ok_or("no `# fine_rows=` line")?;
        if header.is_none() {
            return Err("no header line".into());
        }
        Ok(FieldSummary { rows, columns })
    }
}

/// RMSE (km/h) of `a` against `b` (m/s) over the cells both have; NaN without one.
pub(crate) fn rmse_kmh(a: &Field, b: &Field) -> f64 {
    let (mut se, mut n) = (0.0, 0usize);
    for (ra, rb) in a.iter().zip(b) {
        for (va, vb) in ra.iter().zip(rb) {
            if let (Some(x), Some(y)) = (va, vb) {
                se += ((x - y) * 3.6).powi(2);
                n += 1;
            }
        }
    }
    if n > 0 {
        (se / n as f64).sqrt()
    } else {
        f64::NAN
    }
}

#[cfg(test)]
/// The mean over the cells with data of `field` (first `cols` columns) whose (row, column) `keep`
/// accepts, in km/h; NaN without one.
fn mean_where(field: &Field, cols: usize, keep: impl Fn(usize, usize) -> bool) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (r, row) in field.iter().enumerate() {
        for (c, v) in row.iter().take(cols).enumerate() {
            if let Some(v) = v.filter(|_| keep(r, c)) {
                sum += v;
                n += 1;
            }
        }
    }
    if n > 0 {
        sum / n as f64 * 3.6
    } else {
        f64::NAN
    }
}

#[cfg(test)]
/// `field` (first `cols` columns of 20 ft x 5 s cells) averaged into [`COARSE_CELL_M`] x
/// [`COARSE_CELL_S`] cells: a fine cell belongs to the coarse cell holding its centre (position
/// from the upstream end, time from the window's start); a coarse cell is the mean of its fine
/// cells with data (None without one); the last, partial cells in space and time are kept.
pub(crate) fn coarse(field: &Field, cols: usize) -> Vec<Vec<Option<f64>>> {
    let (rows, cols) = (field.len(), cols.min(field.first().map_or(0, |r| r.len())));
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    let (n_rows, n_cols) = (coarse_of(rows - 1, MACRO_CELL_M, COARSE_CELL_M) + 1, coarse_of(cols - 1, MACRO_CELL_S, COARSE_CELL_S) + 1);
    let mut sum = vec![vec![(0.0, 0usize); n_cols]; n_rows];
    for (r, row) in field.iter().enumerate() {
        for (c, v) in row.iter().take(cols).enumerate() {
            if let Some(v) = v {
                let cell = &mut sum[coarse_of(r, MACRO_CELL_M, COARSE_CELL_M)][coarse_of(c, MACRO_CELL_S, COARSE_CELL_S)];
                cell.0 += v;
                cell.1 += 1;
            }
        }
    }
    sum.into_iter().map(|row| row.into_iter().map(|(s, n)| (n > 0).then(|| s / n as f64)).collect()).collect()
}

#[cfg(test)]
/// The mean cell speed (km/h) of each sixth of the rows (upstream first; row r is in sixth
/// floor(6 r / rows)), first `cols` columns, cells with data.
pub(crate) fn sixths_kmh(field: &Field, cols: usize) -> [f64; SIXTHS] {
    let rows = field.len().max(1);
    std::array::from_fn(|k| mean_where(field, cols, |r, _| r * SIXTHS / rows == k))
}

/// The centre of each sixth of a field of `rows` rows (m from the upstream end).
pub(crate) fn sixth_centres_m(rows: usize) -> [f64; SIXTHS] {
    std::array::from_fn(|k| {
        let members: Vec<f64> = (0..rows).filter(|r| r * SIXTHS / rows.max(1) == k).map(|r| (r as f64 + 0.5) * MACRO_CELL_M).collect();
        stats::mean(&members)
    })
}

#[cfg(test)]
/// The mean cell speed (km/h) over all rows of each [`TIME_WINDOW_S`] window of the first `cols`
/// columns (the last, partial window kept), cells with data.
pub(crate) fn window_means_kmh(field: &Field, cols: usize) -> Vec<f64> {
    let per = (TIME_WINDOW_S / MACRO_CELL_S).round() as usize;
    (0..cols.div_ceil(per)).map(|w| mean_where(field, cols, |_, c| c / per == w)).collect()
}

/// Edie's space-mean speed (km/h) of a region: total distance travelled over total time spent,
/// i.e. the sum of the cells' flows (veh/s) over the sum of their densities (veh/m), first `cols`
/// columns. The same estimator for NGSIM's flow and density fields and for the simulation's
/// (whose cell flow and density come from its 1 s samples, [`super::sim::SpeedField::flow_density`]:
/// there it is the mean of the samples' speeds).
pub(crate) fn space_mean_speed_kmh(flow: &[Vec<f64>], density: &[Vec<f64>], cols: usize) -> f64 {
    let total = |m: &[Vec<f64>]| m.iter().map(|r| r.iter().take(cols).sum::<f64>()).sum::<f64>();
    let k = total(density);
    if k > 0.0 {
        total(flow) / k * 3.6
    } else {
        f64::NAN
    }
}

#[cfg(test)]
/// Mean speed per column over a band of rows; gaps filled with the band's overall mean.
fn band_series(field: &Field, rows: std::ops::Range<usize>, cols: usize) -> Vec<f64> {
    fill_gaps(
        (0..cols)
            .map(|c| {
                let v: Vec<f64> = rows.clone().filter_map(|r| field.get(r).and_then(|row| row.get(c)).copied().flatten()).collect();
                (!v.is_empty()).then(|| stats::mean(&v))
            })
            .collect(),
    )
}

/// `raw` with its gaps filled with the mean of its known values (0 without one).
fn fill_gaps(raw: Vec<Option<f64>>) -> Vec<f64> {
    let known: Vec<f64> = raw.iter().flatten().copied().collect();
    let fill = if known.is_empty() { 0.0 } else { stats::mean(&known) };
    raw.into_iter().map(|v| v.unwrap_or(fill)).collect()
}

/// `x` minus its centred moving mean over `w` samples (edges use the available samples).
fn detrend(x: &[f64], w: usize) -> Vec<f64> {
    let h = w / 2;
    (0..x.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(h), (i + w - h).min(x.len()));
            x[i] - stats::mean(&x[a..b])
        })
        .collect()
}

/// Pearson correlation of `up[lag..]` with `down[..len - lag]` (downstream leads by `lag`).
fn lagged_correlation(up: &[f64], down: &[f64], lag: usize) -> f64 {
    let n = up.len().min(down.len());
    if lag + 2 > n {
        return f64::NAN;
    }
    let (a, b) = (&up[lag..n], &down[..n - lag]);
    let (ma, mb) = (stats::mean(a), stats::mean(b));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return f64::NAN;
    }
    sab / (saa * sbb).sqrt()
}

#[cfg(test)]
/// Wave speed (km/h, positive upstream) and its correlation: the detrended speed series of the
/// most upstream and most downstream bands, cross-correlated over lags 1..=[`WAVE_MAX_LAG`]
/// cells with the downstream band leading; the best lag (refined by a parabola through its
/// neighbours) over the distance between the band centres.
pub(crate) fn wave_speed(field: &Field, cols: usize) -> (f64, f64) {
    let rows = field.len();
    if rows < 2 * WAVE_BAND_ROWS {
        return (f64::NAN, f64::NAN);
    }
    let up = band_series(field, 0..WAVE_BAND_ROWS, cols);
    let down = band_series(field, rows - WAVE_BAND_ROWS..rows, cols);
    wave_of_bands(&up, &down, rows, cols)
}

/// [`wave_speed`] from the two bands' series (`cols` long) of a field of `rows` rows.
fn wave_of_bands(up: &[f64], down: &[f64], rows: usize, cols: usize) -> (f64, f64) {
    if rows < 2 * WAVE_BAND_ROWS || cols < WAVE_MAX_LAG + 2 {
        return (f64::NAN, f64::NAN);
    }
    let up = detrend(up, WAVE_DETREND);
    let down = detrend(down, WAVE_DETREND);
    let corr: Vec<f64> = (0..=WAVE_MAX_LAG + 1).map(|l| lagged_correlation(&up, &down, l)).collect();
    let best = (1..=WAVE_MAX_LAG).filter(|&l| corr[l].is_finite()).max_by(|&a, &b| corr[a].total_cmp(&corr[b]));
    let Some(best) = best else { return (f64::NAN, f64::NAN) };
    if corr[best] <= 0.0 {
        return (f64::NAN, corr[best]);
    }
    let (c0, c1, c2) = (corr[best - 1], corr[best], corr[best + 1]);
    let denom = c0 - 2.0 * c1 + c2;
    let shift = if c0.is_finite() && c2.is_finite() && denom < 0.0 { (0.5 * (c0 - c2) / denom).clamp(-0.5, 0.5) } else { 0.0 };
    let lag_s = (best as f64 + shift) * MACRO_CELL_S;
    let distance_m = (rows - WAVE_BAND_ROWS) as f64 * MACRO_CELL_M;
    (distance_m / lag_s * 3.6, c1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `field_measures` against a reference known fully.
    fn field_measures(field: &Field, reference: &Field, cols: usize) -> FieldMeasures {
        let summary = FieldSummary::of(reference, None);
        super::field_measures(field, &Reference { summary: &summary, fine: Some(reference) }, cols)
    }

    /// A field with a wave entering at the downstream end and travelling upstream at `w` km/h.
    fn wave_field(w_kmh: f64, cols: usize) -> Vec<Vec<Option<f64>>> {
        let rows = 104;
        (0..rows)
            .map(|r| {
                let dist = (rows - 1 - r) as f64 * MACRO_CELL_M;
                (0..cols)
                    .map(|c| {
                        let t = c as f64 * MACRO_CELL_S - dist / (w_kmh / 3.6);
                        Some(12.0 + 6.0 * (t / 40.0).sin() + 3.0 * (t / 17.0).cos())
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn wave_speed_finds_a_constructed_upstream_wave() {
        for w in [15.0, 21.0, 30.0] {
            let (speed, corr) = wave_speed(&wave_field(w, 540), 540);
            assert!((speed - w).abs() / w < 0.08, "constructed {w} km/h, estimated {speed}");
            assert!(corr > 0.9);
        }
    }

    #[test]
    fn measures_of_a_field_against_itself_and_a_shifted_copy() {
        let f = wave_field(20.0, 200);
        let m = field_measures(&f, &f, 200);
        assert_eq!(m.cell_rmse_kmh, 0.0);
        let slower: Vec<Vec<Option<f64>>> = f.iter().map(|r| r.iter().map(|v| v.map(|x| x - 1.0)).collect()).collect();
        let m2 = field_measures(&slower, &f, 200);
        assert!((m2.cell_rmse_kmh - 3.6).abs() < 1e-9);
        assert!((m.mean_speed_kmh - m2.mean_speed_kmh - 3.6).abs() < 1e-9);
        assert!(m2.congested_share >= m.congested_share);
    }

    fn constant(rows: usize, cols: usize, v: impl Fn(usize, usize) -> Option<f64>) -> Vec<Vec<Option<f64>>> {
        (0..rows).map(|r| (0..cols).map(|c| v(r, c)).collect()).collect()
    }

    #[test]
    fn coarse_cells_average_by_centre_and_keep_the_partial_last_cells() {
        // 104 rows of 6.096 m -> 7 coarse rows (the 7th partial: 600-634 m); 24 columns of 5 s ->
        // 2 coarse columns. Coarse cell (0, 0) holds rows 0..=15 ((15.5 x 6.096) < 100 m) and
        // columns 0..=11.
        let a = constant(104, 24, |_, _| Some(10.0));
        let b = constant(104, 24, |r, c| Some(if r <= 15 && c <= 11 { 11.0 } else { 10.0 }));
        let (ca, cb) = (coarse(&a, 24), coarse(&b, 24));
        assert_eq!((cb.len(), cb[0].len()), (7, 2));
        assert_eq!(cb[0][0], Some(11.0));
        assert_eq!(cb[1][0], Some(10.0));
        assert!((rmse_kmh(&cb, &ca) - 3.6 / 14f64.sqrt()).abs() < 1e-12);
        assert!((rmse_kmh(&b, &a) - 3.6 * (192.0f64 / 2496.0).sqrt()).abs() < 1e-12);
        let m = field_measures(&b, &a, 24);
        assert!((m.coarse_cell_rmse_kmh - 3.6 / 14f64.sqrt()).abs() < 1e-12);
        // +-1 m/s alternating by column averages out in a coarse cell: the fine RMSE is 3.6 km/h, the coarse 0.
        let alternating = constant(104, 24, |_, c| Some(if c % 2 == 0 { 11.0 } else { 9.0 }));
        assert!((rmse_kmh(&alternating, &a) - 3.6).abs() < 1e-12);
        assert!(rmse_kmh(&coarse(&alternating, 24), &ca).abs() < 1e-12);
        // A 25th column is a partial coarse column of its own; a cell without data is left out.
        let partial = constant(104, 25, |r, c| {
            if c == 24 {
                Some(20.0)
            } else if r == 0 {
                None
            } else {
                Some(10.0)
            }
        });
        let cp = coarse(&partial, 25);
        assert_eq!(cp[0].len(), 3);
        assert_eq!(cp[0][2], Some(20.0));
        assert_eq!(cp[0][0], Some(10.0));
        assert_eq!(coarse(&constant(2, 3, |_, _| None), 3), vec![vec![None]]);
    }

    #[test]
    fn sixths_and_five_minute_windows_are_means_over_their_cells() {
        // Speed = row index (m/s): sixth 1 holds rows 0..=17 (17 x 6 / 104 < 1), sixth 6 rows 87..=103.
        let by_row = constant(104, 10, |r, _| Some(r as f64));
        let six = sixths_kmh(&by_row, 10);
        assert!((six[0] - 8.5 * 3.6).abs() < 1e-9 && (six[5] - 95.0 * 3.6).abs() < 1e-9, "{six:?}");
        assert!(six.windows(2).all(|w| w[0] < w[1]));
        let centres = sixth_centres_m(104);
        assert!((centres[0] - 9.0 * MACRO_CELL_M).abs() < 1e-9 && centres.windows(2).all(|w| w[0] < w[1]));
        // Speed = column index (m/s), 130 columns of 5 s: windows of 60 columns, the third partial.
        let by_col = constant(104, 130, |r, c| (r != 3).then_some(c as f64));
        let w = window_means_kmh(&by_col, 130);
        assert_eq!(w.len(), 3);
        assert!((w[0] - 29.5 * 3.6).abs() < 1e-9 && (w[2] - 124.5 * 3.6).abs() < 1e-9, "{w:?}");
        // Only the first `cols` columns count.
        assert_eq!(window_means_kmh(&by_col, 60).len(), 1);
    }

    #[test]
    fn space_mean_speed_is_distance_over_time_for_both_kinds_of_field() {
        // NGSIM-like cells: total flow over total density, not the mean of the cells' speeds.
        let (q, k) = (vec![vec![1.0, 1.0]], vec![vec![0.1, 0.01]]);
        assert!((space_mean_speed_kmh(&q, &k, 2) - 2.0 / 0.11 * 3.6).abs() < 1e-9);
        assert!((space_mean_speed_kmh(&q, &k, 1) - 10.0 * 3.6).abs() < 1e-9);
        // Simulated samples: the mean of the 1 s samples' speeds.
        let mut f = super::super::sim::SpeedField::new(2, 1, MACRO_CELL_M, MACRO_CELL_S);
        f.add(1.0, 1.0, 10.0);
        f.add(1.0, 2.0, 20.0);
        f.add(7.0, 2.0, 30.0);
        let (q, k): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (0..2).map(|r| (vec![f.flow_density(r, 0, 1.0).0], vec![f.flow_density(r, 0, 1.0).1])).unzip();
        assert!((space_mean_speed_kmh(&q, &k, 1) - 20.0 * 3.6).abs() < 1e-9);
    }

    /// The wave field with gaps: a hole in the upstream band, a missing row, a late column.
    fn gappy(cols: usize) -> Vec<Vec<Option<f64>>> {
        let mut f = wave_field(20.0, cols);
        for (r, row) in f.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                if (r < 5 && (30..40).contains(&c)) || r == 50 || (c == cols - 1 && r % 3 == 0) {
                    *v = None;
                }
                if let Some(x) = v {
                    // Some cells congested.
                    *x = (*x - 5.0 * (c % 7) as f64).max(0.5);
                }
            }
        }
        f
    }

    #[test]
    fn the_summary_gives_every_measure_the_field_gives() {
        let f = gappy(200);
        let s = FieldSummary::of(&f, None);
        for cols in [1, 13, 61, 62, 130, 200, 250] {
            let m = s.measures(cols);
            let close =
                |a: f64, b: f64, what: &str| assert!((a.is_nan() && b.is_nan()) || (a - b).abs() < 1e-9, "{what} at {cols} columns: {a} vs {b}");
            let n = cols.min(200);
            // The direct definitions, cell by cell.
            let direct_mean = mean_where(&f, n, |_, _| true);
            let cells: Vec<f64> = f.iter().flat_map(|r| r.iter().take(n).flatten().copied()).collect();
            close(m.mean_speed_kmh, direct_mean, "mean speed");
            close(m.congested_share, cells.iter().filter(|v| **v * 3.6 < CONGESTED_BELOW_KMH).count() as f64 / cells.len() as f64, "congested share");
            let (ws, wc) = wave_speed(&f, n);
            close(m.wave_speed_kmh, ws, "wave speed");
            close(m.wave_correlation, wc, "wave correlation");
            for (a, b) in m.sixths_kmh.iter().zip(sixths_kmh(&f, n)) {
                close(*a, b, "sixth");
            }
            for (a, b) in s.window_means_kmh(cols).iter().zip(window_means_kmh(&f, n)) {
                close(*a, b, "5-minute window");
            }
            assert_eq!(s.window_means_kmh(cols).len(), window_means_kmh(&f, n).len());
            let (a, b) = (s.coarse(cols), coarse(&f, n));
            assert_eq!((a.len(), a[0].len()), (b.len(), b[0].len()));
            for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
                assert!(x.zip(*y).is_none_or(|(x, y)| (x - y).abs() < 1e-12) && x.is_some() == y.is_some(), "coarse {x:?} vs {y:?}");
            }
        }
        // Against a summary-only reference: the same measures and coarse RMSE, no fine RMSE.
        let slower: Vec<Vec<Option<f64>>> = f.iter().map(|r| r.iter().map(|v| v.map(|x| x - 1.0)).collect()).collect();
        let full = field_measures(&slower, &f, 200);
        let only = super::field_measures(&slower, &Reference { summary: &s, fine: None }, 200);
        assert!((full.cell_rmse_kmh - 3.6).abs() < 1e-9 && only.cell_rmse_kmh.is_nan());
        assert_eq!(FieldMeasures { cell_rmse_kmh: 0.0, ..full }, FieldMeasures { cell_rmse_kmh: 0.0, ..only });
        assert!((full.coarse_cell_rmse_kmh - 3.6).abs() < 1e-9, "{}", full.coarse_cell_rmse_kmh);
    }

    #[test]
    fn space_mean_speed_of_the_summary_is_the_fields() {
        let f = constant(4, 3, |_, _| Some(10.0));
        let q = vec![vec![1.0, 2.0, 1.0]; 4];
        let k = vec![vec![0.1, 0.05, 0.2]; 4];
        let s = FieldSummary::of(&f, Some((&q, &k)));
        for cols in 1..=3 {
            assert!((s.space_mean_speed_kmh(cols) - space_mean_speed_kmh(&q, &k, cols)).abs() < 1e-9);
        }
        assert!(FieldSummary::of(&f, None).space_mean_speed_kmh(3).is_nan(), "a simulated field's comes from its samples");
    }

    #[test]
    fn the_summary_reads_back_exactly_and_bad_text_names_the_line() {
        let f = gappy(70);
        let q: Vec<Vec<f64>> = (0..104).map(|r| (0..70).map(|c| 0.1 + 1e-3 * (r * c) as f64 / 7.0).collect()).collect();
        let s = FieldSummary::of(&f, Some((&q, &q)));
        let text = s.to_csv(&["a comment".into()]);
        assert!(text.starts_with("# a comment\n# fine_rows=104\ncolumn,slow,flow_vehps,density_vehpm,up_sum,up_n,"), "{}", &text[..200]);
        assert_eq!(FieldSummary::from_csv(&text).unwrap(), s, "every value round-trips bit for bit");
        let sim = FieldSummary::of(&f, None);
        assert_eq!(FieldSummary::from_csv(&sim.to_csv(&[])).unwrap(), sim);
        let bad = text.replacen("\n3,", "\n3,x", 1);
        let e = FieldSummary::from_csv(&bad).unwrap_err();
        assert!(e.contains("line 7") && e.contains("`slow`"), "{e}");
        let e = FieldSummary::from_csv(&text.replacen("\n5,", "\n6,", 1)).unwrap_err();
        assert!(e.contains("line 9") && e.contains("column index 6, expected 5"), "{e}");
        assert!(FieldSummary::from_csv("column,slow\n").unwrap_err().contains("header with 2 columns"));
        assert!(FieldSummary::from_csv("column,slow,flow_vehps,density_vehpm,up_sum,up_n\n").unwrap_err().contains("fine_rows"));
    }
}
