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
    crate::tools::register_plot_font().map_err(|looked| PlotError::NoFont { looked })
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
    let root = BitMapBackend::new(file, (900, 520)).into_drawing_area();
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
    let root = BitMapBackend::new(file, (900, 520)).into_drawing_area();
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
    let root = BitMapBackend::new(file, (1200, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root.titled("Time-headway power by frequency band (perceived safety)", ("sans-serif", 22)).map_err(|e| err(e.to_string()))?;
    let cols = 3usize;
    let rows = cases.len().div_ceil(cols).max(1);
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
