//! The calibration's plots: the side-by-side time-space diagram of NGSIM's and the simulated
//! speed fields (`field.png`) and the speed by sixth of the section (`speed_sixths.png`: NGSIM,
//! the simulation with its sd over seeds, or every case of the world).

use std::path::Path;

use plotters::prelude::*;

use super::field::Field;
use super::sim::{MACRO_CELL_M, MACRO_CELL_S};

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
    crate::plot_font::register_plot_font()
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
                .x_label_formatter(&|v| if minutes < 10.0 { format!("{v:.1}") } else { format!("{v:.0}") })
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

/// One line of `speed_sixths.png`: per sixth its centre (m from the section's upstream end), the
/// mean speed (km/h) and its sd (km/h, 0 for none: no bar is drawn).
#[derive(Debug, Clone)]
pub(crate) struct ProfileLine {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// The colours of the simulated lines (NGSIM's is black).
const LINE_COLOURS: [RGBColor; 6] =
    [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(255, 127, 14), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];

/// Top of the speed axis of `speed_sixths.png` (km/h): room above the freeway's speeds for the legend.
const PROFILE_MAX_KMH: f64 = 140.0;

/// Writes the speed-by-sixth plot to `file` (PNG, through a temporary file and a rename): x the
/// position along the section (m), y the mean cell speed (km/h), one line per `lines` (the first
/// in black: NGSIM), sd bars where a point has one; non-finite points are left out.
pub(crate) fn sixths_png(file: &Path, title: &str, lines: &[ProfileLine]) -> Result<(), String> {
    crate::plot_font::register_plot_font()
        .map_err(|looked| format!("no font for plot text (looked for {looked}); install fonts-dejavu-core or set MPCFORMER_FONT"))?;
    let length_m = 104.0 * MACRO_CELL_M;
    let draw = |tmp: &Path| -> Result<(), String> {
        let root = BitMapBackend::new(tmp, (1000, 620)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..length_m, 0f64..PROFILE_MAX_KMH)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("position along the section (m, centre of each sixth), direction of travel →")
            .y_desc("mean cell speed (km/h)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, line) in lines.iter().enumerate() {
            let colour = if i == 0 { BLACK } else { LINE_COLOURS[(i - 1) % LINE_COLOURS.len()] };
            let style = ShapeStyle { color: colour.to_rgba(), filled: true, stroke_width: 2 };
            let pts: Vec<(f64, f64, f64)> = line.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), style))
                .map_err(|e| e.to_string())?
                .label(line.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, style))).map_err(|e| e.to_string())?;
            let bars = pts.iter().filter(|p| p.2.is_finite() && p.2 > 0.0);
            let bar = |p: &(f64, f64, f64)| {
                let (x, lo, hi, w) = (p.0, p.1 - p.2, p.1 + p.2, 6.0);
                [vec![(x, lo), (x, hi)], vec![(x - w, lo), (x + w, lo)], vec![(x - w, hi), (x + w, hi)]].map(|pts| PathElement::new(pts, style))
            };
            chart.draw_series(bars.flat_map(bar)).map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())
    };
    crate::tools::write_atomic_with(file, draw, |e| format!("renaming the drawing to {}: {e}", file.display()))
}
