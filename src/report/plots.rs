//! PNG plots of the closed-loop metrics by case and planner (paper Figs. 12-16): grouped bars
//! for the means, box plots for the distributions, band power lines for the headway spectrum.
//! Text uses the DejaVu Sans font from the system (`fonts-dejavu-core`, installed by
//! scripts/setup).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::tables::Group;
use crate::metrics::recorder::HEADWAY_BANDS_HZ;
use crate::metrics::stats;

/// Where the font is looked for (override with MPCFORMER_FONT).
/// A plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("no font for plot text (looked for {looked}); install fonts-dejavu-core or set MPCFORMER_FONT")]
    NoFont { looked: String },
    #[error("drawing {file}: {message}")]
    Draw { file: PathBuf, message: String },
}

pub(crate) fn ensure_font() -> Result<(), PlotError> {
    crate::plot_font::register_plot_font().map_err(|looked| PlotError::NoFont { looked })
}

fn draw_err(file: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError::Draw { file: file.into(), message }
}

fn planner_colour(i: usize) -> RGBColor {
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40), RGBColor(148, 103, 189)][i % 5]
}

/// The case name at an integer x (groups are centred on integers).
fn case_label(cases: &[String], x: f64) -> String {
    if (x - x.round()).abs() > 0.01 || x < -0.01 {
        return String::new();
    }
    cases.get(x.round() as usize).cloned().unwrap_or_default()
}

fn cases_and_planners(groups: &[Group]) -> (Vec<String>, Vec<String>) {
    let mut cases: Vec<String> = groups.iter().map(|g| g.case.clone()).collect();
    cases.dedup();
    let mut planners: Vec<String> = groups.iter().map(|g| g.planner.clone()).collect();
    planners.sort();
    planners.dedup();
    (cases, planners)
}

/// The width of a chart with `cases` slots along x (px): 900, wider for a grid's many cases so
/// that their names stay apart.
fn case_axis_width(cases: usize) -> u32 {
    900.max(110 * cases as u32)
}

/// A chart with one slot per case along x (centred on integers) and 0..y_max along y.
fn case_axes<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    cases: &[String],
    y_max: f64,
) -> Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>, String>
{
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5f64..cases.len() as f64 - 0.5, 0f64..y_max)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .max_light_lines(1)
        .x_labels(cases.len().max(1))
        .x_label_formatter(&|x| case_label(cases, *x))
        .y_desc(y_label)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// Grouped bars of `value(group)` by case (groups of bars) and planner (colours), with a black
/// mark across a bar at `paper(group)` where the paper reports that value.
pub(crate) fn bars(
    file: &Path,
    title: &str,
    y_label: &str,
    groups: &[Group],
    value: impl Fn(&Group) -> f64,
    paper: impl Fn(&Group) -> Option<f64>,
) -> Result<(), PlotError> {
    ensure_font()?;
    let err = draw_err(file);
    let (cases, planners) = cases_and_planners(groups);
    let values: Vec<f64> = groups.iter().map(&value).chain(groups.iter().filter_map(&paper)).filter(|v| v.is_finite()).collect();
    let y_max = values.iter().copied().fold(0.0f64, f64::max).max(1e-9) * LEGEND_HEADROOM;
    let root = BitMapBackend::new(file, (case_axis_width(cases.len()), 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let n_p = planners.len().max(1) as f64;
    let mut chart = case_axes(&root, title, y_label, &cases, y_max).map_err(&err)?;
    for (pi, p) in planners.iter().enumerate() {
        let colour = planner_colour(pi);
        let rects: Vec<Rectangle<(f64, f64)>> = groups
            .iter()
            .filter(|g| &g.planner == p)
            .filter_map(|g| {
                let ci = cases.iter().position(|c| c == &g.case)? as f64;
                let v = value(g);
                v.is_finite().then(|| {
                    let x0 = ci - 0.4 + 0.8 * pi as f64 / n_p;
                    Rectangle::new([(x0, 0.0), (x0 + 0.8 / n_p * 0.9, v)], colour.filled())
                })
            })
            .collect();
        chart
            .draw_series(rects)
            .map_err(|e| err(e.to_string()))?
            .label(p.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled()));
    }
    let marks: Vec<PathElement<(f64, f64)>> = groups
        .iter()
        .filter_map(|g| {
            let v = paper(g)?;
            let ci = cases.iter().position(|c| c == &g.case)? as f64;
            let pi = planners.iter().position(|p| p == &g.planner)? as f64;
            let x0 = ci - 0.4 + 0.8 * pi / n_p;
            Some(PathElement::new(vec![(x0, v), (x0 + 0.8 / n_p * 0.9, v)], BLACK.stroke_width(3)))
        })
        .collect();
    if !marks.is_empty() {
        chart
            .draw_series(marks)
            .map_err(|e| err(e.to_string()))?
            .label("paper")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 10, y)], BLACK.stroke_width(3)));
    }
    legend_above_the_data(&mut chart).map_err(&err)?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// The y axis of bar and box plots reaches this factor above the largest value, so that the
/// legend (upper right) sits above the data instead of over it.
const LEGEND_HEADROOM: f64 = 1.5;

/// The series legend in the upper right corner, over the headroom `LEGEND_HEADROOM` leaves.
fn legend_above_the_data<'a, 'b: 'a>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

/// Box plots of `samples(group)` by case and planner.
pub(crate) fn boxes(file: &Path, title: &str, y_label: &str, groups: &[Group], samples: impl Fn(&Group) -> Vec<f64>) -> Result<(), PlotError> {
    ensure_font()?;
    let err = draw_err(file);
    let (cases, planners) = cases_and_planners(groups);
    let all: Vec<f64> = groups.iter().flat_map(&samples).filter(|v| v.is_finite()).collect();
    let y_max = all.iter().copied().fold(0.0f64, f64::max).max(1e-9) * LEGEND_HEADROOM;
    let root = BitMapBackend::new(file, (case_axis_width(cases.len()), 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let n_p = planners.len().max(1) as f64;
    let mut chart = case_axes(&root, title, y_label, &cases, y_max).map_err(&err)?;
    for (pi, p) in planners.iter().enumerate() {
        let colour = planner_colour(pi);
        let mut elements = Vec::new();
        for g in groups.iter().filter(|g| &g.planner == p) {
            let Some(ci) = cases.iter().position(|c| c == &g.case) else { continue };
            let mut v: Vec<f64> = samples(g).into_iter().filter(|x| x.is_finite()).collect();
            if v.is_empty() {
                continue;
            }
            v.sort_by(f64::total_cmp);
            let q = |f: f64| stats::quantile_of_sorted(&v, f);
            let (lo, q1, q2, q3, hi) = (v[0], q(0.25), q(0.5), q(0.75), v[v.len() - 1]);
            let x0 = ci as f64 - 0.4 + 0.8 * pi as f64 / n_p;
            let x1 = x0 + 0.8 / n_p * 0.8;
            let xm = (x0 + x1) / 2.0;
            elements.push(PathElement::new(vec![(xm, lo), (xm, q1)], colour.stroke_width(2)));
            elements.push(PathElement::new(vec![(xm, q3), (xm, hi)], colour.stroke_width(2)));
            elements.push(PathElement::new(vec![(x0, q1), (x1, q1), (x1, q3), (x0, q3), (x0, q1)], colour.stroke_width(2)));
            elements.push(PathElement::new(vec![(x0, q2), (x1, q2)], BLACK.stroke_width(2)));
        }
        chart
            .draw_series(elements)
            .map_err(|e| err(e.to_string()))?
            .label(p.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled()));
    }
    legend_above_the_data(&mut chart).map_err(&err)?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Headway spectrum (Fig. 15): mean power per frequency band, one panel per case, one line
/// per planner.
pub(crate) fn spectrum(file: &Path, groups: &[Group]) -> Result<(), PlotError> {
    ensure_font()?;
    let err = draw_err(file);
    let (cases, planners) = cases_and_planners(groups);
    let cols = 3usize;
    let rows = cases.len().div_ceil(cols).max(1);
    // 700 px for up to two rows of panels (the six cases), 330 px more per row beyond.
    let height = 700.max(40 + 330 * rows as u32);
    let root = BitMapBackend::new(file, (1200, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root.titled("Time-headway power by frequency band (perceived safety)", ("sans-serif", 22)).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((rows, cols));
    let band_mean = |g: &Group, b: usize| {
        let v: Vec<f64> = g.episodes.iter().map(|e| e.headway_band_power[b]).filter(|x| x.is_finite()).collect();
        stats::mean(&v)
    };
    for (ci, case) in cases.iter().enumerate() {
        let area = &panels[ci];
        let here: Vec<&Group> = groups.iter().filter(|g| &g.case == case).collect();
        let y_max = here
            .iter()
            .flat_map(|g| (0..HEADWAY_BANDS_HZ.len()).map(move |b| band_mean(g, b)))
            .filter(|x| x.is_finite())
            .fold(0.0f64, f64::max)
            .max(1e-9)
            * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(case, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..(HEADWAY_BANDS_HZ.len() - 1) as f64, 0f64..y_max)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_labels(HEADWAY_BANDS_HZ.len())
            .x_label_formatter(&|x| HEADWAY_BANDS_HZ.get(x.round() as usize).map(|(lo, hi)| format!("{lo}-{:.2}", hi)).unwrap_or_default())
            .x_desc("Hz")
            .y_desc("s^2")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for g in here {
            let pi = planners.iter().position(|p| p == &g.planner).unwrap_or(0);
            let colour = planner_colour(pi);
            let pts: Vec<(f64, f64)> = (0..HEADWAY_BANDS_HZ.len()).map(|b| (b as f64, band_mean(g, b))).filter(|p| p.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(g.planner.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 12, y)], colour.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// One cell of a heatmap: its column and row (0 at the left and the bottom), the value its
/// colour shows (NaN: grey, no value), and the lines of text written in it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeatCell {
    pub x: usize,
    pub y: usize,
    pub value: f64,
    pub lines: Vec<String>,
}

/// How values map to colours, from the low end of the range to the high end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Ramp {
    /// Red (low) - yellow - green (high): a rate where high is good (success).
    HighGood,
    /// Green (low) - yellow - red (high): a rate where high is bad (collisions).
    HighBad,
    /// Dark blue - green - yellow (viridis-like): a quantity without a better end (speed).
    Sequential,
    /// Red (low) - white (middle) - blue (high): a signed difference.
    Diverging,
}

impl Ramp {
    /// The colour at `t` in [0, 1] (clamped), linear between the ramp's stops.
    fn colour(self, t: f64) -> RGBColor {
        const RD_YL_GN: [(u8, u8, u8); 3] = [(215, 48, 39), (254, 224, 139), (26, 152, 80)];
        const VIRIDIS: [(u8, u8, u8); 5] = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)];
        const RD_BU: [(u8, u8, u8); 3] = [(178, 24, 43), (247, 247, 247), (33, 102, 172)];
        let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
        let (stops, t): (&[(u8, u8, u8)], f64) = match self {
            Ramp::HighGood => (&RD_YL_GN, t),
            Ramp::HighBad => (&RD_YL_GN, 1.0 - t),
            Ramp::Sequential => (&VIRIDIS, t),
            Ramp::Diverging => (&RD_BU, t),
        };
        let at = t * (stops.len() - 1) as f64;
        let i = (at.floor() as usize).min(stops.len() - 2);
        let f = at - i as f64;
        let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
        let (a, b) = (stops[i], stops[i + 1]);
        RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
    }
}

/// A heatmap: categorical axes, a colour per cell with its text, and a colour bar.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Heatmap {
    pub title: String,
    /// Axis descriptions, with their units.
    pub x_desc: String,
    pub y_desc: String,
    /// The column and row labels, left to right and bottom to top.
    pub x_labels: Vec<String>,
    pub y_labels: Vec<String>,
    /// What the colour bar shows, with its unit.
    pub colour_desc: String,
    /// The values at the two ends of the colour bar.
    pub range: (f64, f64),
    pub ramp: Ramp,
    pub cells: Vec<HeatCell>,
}

/// Pixels per heatmap cell (wide enough for "[100.0, 100.0]" at the cell font).
const HEAT_CELL_PX: (u32, u32) = (124, 70);
/// The colour bar's strip on the right of a heatmap (px).
const COLOUR_BAR_PX: u32 = 150;

/// The label of the integer category at `x` (empty between categories).
fn category_label(labels: &[String], x: f64) -> String {
    if (x - x.round()).abs() > 0.01 || x < -0.01 {
        return String::new();
    }
    labels.get(x.round() as usize).cloned().unwrap_or_default()
}

/// Draws a heatmap: each cell filled with its value's colour (grey without a value) and its
/// lines of text, black or white by the fill's brightness; a colour bar on the right.
pub(crate) fn heatmap(file: &Path, h: &Heatmap) -> Result<(), PlotError> {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    ensure_font()?;
    let err = draw_err(file);
    let e = |x: &dyn std::fmt::Display| err(x.to_string());
    let (nx, ny) = (h.x_labels.len().max(1), h.y_labels.len().max(1));
    let width = (nx as u32 * HEAT_CELL_PX.0 + 130 + COLOUR_BAR_PX).max(640);
    let height = (ny as u32 * HEAT_CELL_PX.1 + 150).max(380);
    let root = BitMapBackend::new(file, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root.titled(&h.title, ("sans-serif", 20)).map_err(|x| e(&x))?;
    let (main, bar) = root.split_horizontally(width - COLOUR_BAR_PX);
    let mut chart = ChartBuilder::on(&main)
        .margin(10)
        .x_label_area_size(50)
        .y_label_area_size(110)
        .build_cartesian_2d(-0.5f64..nx as f64 - 0.5, -0.5f64..ny as f64 - 0.5)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(nx)
        .y_labels(ny)
        .x_label_formatter(&|x| category_label(&h.x_labels, *x))
        .y_label_formatter(&|y| category_label(&h.y_labels, *y))
        .x_desc(h.x_desc.as_str())
        .y_desc(h.y_desc.as_str())
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(|x| e(&x))?;
    let (lo, hi) = h.range;
    let t = |v: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
    let fill = |c: &HeatCell| if c.value.is_finite() { h.ramp.colour(t(c.value)) } else { RGBColor(200, 200, 200) };
    chart
        .draw_series(h.cells.iter().map(|c| {
            let (x, y) = (c.x as f64, c.y as f64);
            Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], fill(c).filled())
        }))
        .map_err(|x| e(&x))?;
    chart
        .draw_series(h.cells.iter().map(|c| {
            let (x, y) = (c.x as f64, c.y as f64);
            Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], WHITE.stroke_width(2))
        }))
        .map_err(|x| e(&x))?;
    const LINE_PX: i32 = 17;
    for c in &h.cells {
        let RGBColor(r, g, b) = fill(c);
        let luminance = (0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64) / 255.0;
        let ink = if luminance < 0.5 { WHITE } else { BLACK };
        let style = ("sans-serif", 14).into_font().color(&ink).pos(Pos::new(HPos::Center, VPos::Center));
        let first = -(LINE_PX * (c.lines.len() as i32 - 1)) / 2;
        chart
            .draw_series(c.lines.iter().enumerate().map(|(i, line)| {
                EmptyElement::at((c.x as f64, c.y as f64)) + Text::new(line.clone(), (0, first + LINE_PX * i as i32), style.clone())
            }))
            .map_err(|x| e(&x))?;
    }
    // The colour bar.
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut scale = ChartBuilder::on(&bar)
        .margin_top(20)
        .margin_bottom(60)
        .margin_left(10)
        .margin_right(10)
        .right_y_label_area_size(85)
        .build_cartesian_2d(0f64..1f64, lo..lo + span)
        .map_err(|x| e(&x))?;
    scale
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_desc(h.colour_desc.as_str())
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(|x| e(&x))?;
    const STEPS: usize = 100;
    scale
        .draw_series((0..STEPS).map(|i| {
            let (a, b) = (lo + span * i as f64 / STEPS as f64, lo + span * (i + 1) as f64 / STEPS as f64);
            Rectangle::new([(0.0, a), (1.0, b)], h.ramp.colour((i as f64 + 0.5) / STEPS as f64).filled())
        }))
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
