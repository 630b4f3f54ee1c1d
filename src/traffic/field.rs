//! The space-time speed field of the study section (rows = 20 ft cells from the upstream end,
//! columns = 5 s cells; m/s, None where no vehicle was): the measures compared with NGSIM
//! (`speed_field.csv`) and the side-by-side time-space diagram (`field.png`).
//!
//! Every measure is computed by the same function on both fields, so the comparison does not
//! depend on how a field was made.

use std::path::Path;

use plotters::prelude::*;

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
}

/// A reference field (no gaps) as an optional field.
pub(crate) fn as_field(rows: &[Vec<f64>]) -> Vec<Vec<Option<f64>>> {
    rows.iter().map(|r| r.iter().map(|&v| Some(v)).collect()).collect()
}

/// The measures of `field` (first `cols` columns), with the RMSE against `reference`.
pub(crate) fn field_measures(field: &Field, reference: &Field, cols: usize) -> FieldMeasures {
    let rows = field.len().min(reference.len());
    let (mut se, mut n_both) = (0.0, 0usize);
    let (mut sum, mut n, mut slow) = (0.0, 0usize, 0usize);
    for r in 0..rows {
        for c in 0..cols.min(field[r].len()) {
            if let Some(v) = field[r][c] {
                sum += v;
                n += 1;
                if v * 3.6 < CONGESTED_BELOW_KMH {
                    slow += 1;
                }
                if let Some(Some(g)) = reference[r].get(c) {
                    se += ((v - g) * 3.6).powi(2);
                    n_both += 1;
                }
            }
        }
    }
    let (wave_speed_kmh, wave_correlation) = wave_speed(field, cols);
    FieldMeasures {
        cell_rmse_kmh: if n_both > 0 { (se / n_both as f64).sqrt() } else { f64::NAN },
        mean_speed_kmh: if n > 0 { sum / n as f64 * 3.6 } else { f64::NAN },
        congested_share: if n > 0 { slow as f64 / n as f64 } else { f64::NAN },
        wave_speed_kmh,
        wave_correlation,
    }
}

/// Mean speed per column over a band of rows; gaps filled with the band's overall mean.
fn band_series(field: &Field, rows: std::ops::Range<usize>, cols: usize) -> Vec<f64> {
    let raw: Vec<Option<f64>> = (0..cols)
        .map(|c| {
            let v: Vec<f64> = rows.clone().filter_map(|r| field.get(r).and_then(|row| row.get(c)).copied().flatten()).collect();
            (!v.is_empty()).then(|| stats::mean(&v))
        })
        .collect();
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

/// Wave speed (km/h, positive upstream) and its correlation: the detrended speed series of the
/// most upstream and most downstream bands, cross-correlated over lags 1..=[`WAVE_MAX_LAG`]
/// cells with the downstream band leading; the best lag (refined by a parabola through its
/// neighbours) over the distance between the band centres.
pub(crate) fn wave_speed(field: &Field, cols: usize) -> (f64, f64) {
    let rows = field.len();
    if rows < 2 * WAVE_BAND_ROWS || cols < WAVE_MAX_LAG + 2 {
        return (f64::NAN, f64::NAN);
    }
    let up = detrend(&band_series(field, 0..WAVE_BAND_ROWS, cols), WAVE_DETREND);
    let down = detrend(&band_series(field, rows - WAVE_BAND_ROWS..rows, cols), WAVE_DETREND);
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

/// Colour of a speed on the diagram's scale (red slow, yellow, green fast); grey for no data.
fn colour(v_kmh: Option<f64>, max_kmh: f64) -> RGBColor {
    let Some(v) = v_kmh else { return RGBColor(210, 210, 210) };
    let t = (v / max_kmh).clamp(0.0, 1.0);
    if t < 0.5 {
        RGBColor(215, (30.0 + 400.0 * t) as u8, 30)
    } else {
        RGBColor((215.0 - 390.0 * (t - 0.5)) as u8, 230 - (60.0 * (t - 0.5)) as u8, 30)
    }
}

/// Top of the colour scale of `field.png` (km/h).
pub(crate) const DIAGRAM_MAX_KMH: f64 = 100.0;

/// Writes the side-by-side time-space diagram to `file` (PNG, through a temporary file and a
/// rename): `left` and `right` (m/s) with their titles, time in minutes to the right, position
/// in metres up (the direction of travel), one colour bar in km/h for both panels.
pub(crate) fn diagram_png(file: &Path, left: &Field, left_title: &str, right: &Field, right_title: &str, cols: usize) -> Result<(), String> {
    crate::tools::register_plot_font()
        .map_err(|looked| format!("no font for plot text (looked for {looked}); install fonts-dejavu-core or set MPCFORMER_FONT"))?;
    let (w, h) = (1500u32, 620u32);
    let draw = |tmp: &Path| -> Result<(), String> {
        let root = BitMapBackend::new(tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (panels, bar) = root.split_horizontally(w - 130);
        let halves = panels.split_evenly((1, 2));
        let minutes = cols as f64 * MACRO_CELL_S / 60.0;
        for (area, field, title) in [(&halves[0], left, left_title), (&halves[1], right, right_title)] {
            let rows = field.len();
            let length_m = rows as f64 * MACRO_CELL_M;
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 22))
                .margin(12)
                .x_label_area_size(48)
                .y_label_area_size(70)
                .build_cartesian_2d(0f64..minutes, 0f64..length_m)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("time (min)")
                .y_desc("position (m), direction of travel ↑")
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_label_formatter(&|v| format!("{v:.0}"))
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .draw()
                .map_err(|e| e.to_string())?;
            let dt = MACRO_CELL_S / 60.0;
            chart
                .draw_series((0..rows).flat_map(|r| {
                    (0..cols.min(field[r].len())).map(move |c| {
                        let v = field[r][c].map(|v| v * 3.6);
                        let (t0, s0) = (c as f64 * dt, r as f64 * MACRO_CELL_M);
                        Rectangle::new([(t0, s0), (t0 + dt, s0 + MACRO_CELL_M)], colour(v, DIAGRAM_MAX_KMH).filled())
                    })
                }))
                .map_err(|e| e.to_string())?;
        }
        let mut chart = ChartBuilder::on(&bar)
            .caption("speed (km/h)", ("sans-serif", 15))
            .margin_top(40)
            .margin_bottom(60)
            .margin_right(60)
            .y_label_area_size(0)
            .right_y_label_area_size(45)
            .build_cartesian_2d(0f64..1.0, 0f64..DIAGRAM_MAX_KMH)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
        let steps = 100;
        chart
            .draw_series((0..steps).map(|i| {
                let (a, b) = (i as f64 * DIAGRAM_MAX_KMH / steps as f64, (i + 1) as f64 * DIAGRAM_MAX_KMH / steps as f64);
                Rectangle::new([(0.0, a), (1.0, b)], colour(Some((a + b) / 2.0), DIAGRAM_MAX_KMH).filled())
            }))
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    };
    crate::tools::write_atomic_with(file, draw, |e| format!("renaming the drawing to {}: {e}", file.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
