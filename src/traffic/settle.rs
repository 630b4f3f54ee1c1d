//! When the study section settles: a run from an empty road with the downstream boundary held
//! at the series' first value (demand and boundary stationary, [`RunPurpose::Settle`]) counts
//! the vehicles on the study section's main edges in intervals of [`SETTLE_PERIOD_S`]. A case's
//! count is the mean over its seeds per interval. The section has settled at the end of the
//! first interval from which every later count, as a trailing mean over [`SMOOTH_INTERVALS`]
//! intervals, is within [`SETTLE_TOLERANCE`] of its level, the mean count over the run's last
//! [`LEVEL_WINDOW_S`]. Both means are there because a settled section fluctuates: a
//! stop-and-go wave moves a single seed's one-minute count by 15-20 % (at v/c 0.4, about 50
//! vehicles, by 10 of them), so a single seed leaves the band late by chance; its settle time is
//! reported beside the case's. `mpcformer calibrate
//! --settle` measures it per case; the scenario's minimum warm-up (`offramp.toml`,
//! `episode.warmup_s`) is set from it (scenarios/README.md, "When the section settles").

use std::fmt::Write as _;
use std::path::Path;

use super::measure::parse_edge_data;
use super::scenario::{CaseSpec, World};
use super::sim::SimError;
use super::world_run::{RunPurpose, WorldRun};

/// The counting interval (s).
pub const SETTLE_PERIOD_S: f64 = 60.0;
/// A count within this share of the level is settled.
pub const SETTLE_TOLERANCE: f64 = 0.1;
/// The level is the mean count over the run's last this many seconds.
pub const LEVEL_WINDOW_S: f64 = 600.0;
/// Counts are compared with the level as trailing means over this many intervals (fewer at
/// the start).
pub const SMOOTH_INTERVALS: usize = 3;

/// The study section over one settle run, one entry per interval of `period_s` from an empty
/// road at time 0.
#[derive(Debug, Clone, PartialEq)]
pub struct SectionSeries {
    pub case: String,
    pub seed: u64,
    pub period_s: f64,
    /// Mean number of vehicles on the study section's main edges (vehicle-seconds / period).
    pub vehicles: Vec<f64>,
    /// Their space-mean speed (m/s; NaN in an interval without vehicles).
    pub speed_mps: Vec<f64>,
}

impl SectionSeries {
    /// The level: the mean count of the last [`LEVEL_WINDOW_S`] (NaN if the run is shorter).
    pub fn level(&self) -> f64 {
        level_of(&self.vehicles, self.period_s)
    }

    /// When the section settled in this run (s from the empty road; module docs), `None` if
    /// the count never stays within the tolerance of its level.
    pub fn settle_s(&self) -> Option<f64> {
        settle_time_s(&self.vehicles, self.level(), self.period_s)
    }
}

/// The mean of `vehicles` (one count per `period_s`) over the last [`LEVEL_WINDOW_S`] (NaN if
/// there are fewer counts).
fn level_of(vehicles: &[f64], period_s: f64) -> f64 {
    let n = (LEVEL_WINDOW_S / period_s).round() as usize;
    if n == 0 || vehicles.len() < n {
        return f64::NAN;
    }
    vehicles[vehicles.len() - n..].iter().sum::<f64>() / n as f64
}

/// When a case's section settled (s from the empty road): [`settle_time_s`] of the mean count
/// over its seeds' runs (of one length and period); `None` without runs or if it never does.
pub fn case_settle_s(runs: &[&SectionSeries]) -> Option<f64> {
    let first = runs.first()?;
    let mean: Vec<f64> = (0..first.vehicles.len()).map(|i| runs.iter().map(|r| r.vehicles[i]).sum::<f64>() / runs.len() as f64).collect();
    settle_time_s(&mean, level_of(&mean, first.period_s), first.period_s)
}

/// The end of the first interval (s) from which every count of `vehicles` (one per `period_s`),
/// as a trailing mean over [`SMOOTH_INTERVALS`], is within [`SETTLE_TOLERANCE`] of `level`;
/// `None` if the last one is not or `level` is not a positive number.
pub fn settle_time_s(vehicles: &[f64], level: f64, period_s: f64) -> Option<f64> {
    if !(level.is_finite() && level > 0.0) {
        return None;
    }
    let smoothed: Vec<f64> = (0..vehicles.len())
        .map(|i| {
            let w = &vehicles[(i + 1).saturating_sub(SMOOTH_INTERVALS)..=i];
            w.iter().sum::<f64>() / w.len() as f64
        })
        .collect();
    let within = |n: &f64| (n - level).abs() <= SETTLE_TOLERANCE * level;
    let unsettled = smoothed.iter().rposition(|n| !within(n));
    match unsettled {
        None => Some(period_s),
        Some(i) if i + 1 < vehicles.len() => Some((i + 2) as f64 * period_s),
        Some(_) => None,
    }
}

/// Runs the settle run of `case` with `seed` for `duration_s` in `dir` (created; its SUMO
/// files removed afterwards) and reads the section's series.
pub fn section_series(world: &World, case: &CaseSpec, seed: u64, duration_s: f64, dir: &Path) -> Result<SectionSeries, SimError> {
    if !(duration_s.is_finite() && duration_s >= 2.0 * LEVEL_WINDOW_S) {
        return Err(SimError::Request(format!("a settle run needs at least {} s (twice the level window), got {duration_s}", 2.0 * LEVEL_WINDOW_S)));
    }
    let run = WorldRun::of_case(world, case, seed, duration_s, RunPurpose::Settle { period_s: SETTLE_PERIOD_S });
    run.prepare(dir)?.run_process()?;
    let (s0, s1) = world.corridor.study_section();
    let study: Vec<String> = world.corridor.main_edges_in(s0, s1).into_iter().map(|(e, _, _)| e).collect();
    let n = (duration_s / SETTLE_PERIOD_S).floor() as usize;
    let (mut seconds, mut metres) = (vec![0.0; n], vec![0.0; n]);
    for r in parse_edge_data(&dir.join("edgedata.xml"))? {
        let i = (r.begin_s / SETTLE_PERIOD_S).round() as usize;
        if i < n && study.contains(&r.edge) {
            seconds[i] += r.sampled_seconds;
            metres[i] += r.sampled_seconds * r.speed_mps;
        }
    }
    let _ = std::fs::remove_dir_all(dir);
    Ok(SectionSeries {
        case: case.name.clone(),
        seed,
        period_s: SETTLE_PERIOD_S,
        vehicles: seconds.iter().map(|s| s / SETTLE_PERIOD_S).collect(),
        speed_mps: seconds.iter().zip(&metres).map(|(s, m)| if *s > 0.0 { m / s } else { f64::NAN }).collect(),
    })
}

/// `settle.csv`: one line per (case, seed, interval): `case,seed,minute_to,vehicles,speed_kmh`.
pub fn settle_csv(series: &[SectionSeries]) -> String {
    let mut s = String::from("case,seed,minute_to,vehicles,speed_kmh\n");
    for r in series {
        for (i, (n, v)) in r.vehicles.iter().zip(&r.speed_mps).enumerate() {
            let _ = writeln!(s, "{},{},{},{n:.2},{:.2}", r.case, r.seed, (i + 1) as f64 * r.period_s / 60.0, v * 3.6);
        }
    }
    s
}

/// `settle.md`: per case its v/c and style, the level, the case's settle time and each seed's
/// ("not settled" where the count ends outside the band), in the order of `cases`.
pub fn settle_markdown(cases: &[(&CaseSpec, String)], series: &[SectionSeries], duration_s: f64, command: &str) -> String {
    let mut s = format!(
        "# When the study section settles\n\n`{command}`: from an empty road, demand and boundary stationary (the sign at the series' first value), {duration_s} s per seed. \
         Settled: the end of the first {SETTLE_PERIOD_S} s interval from which every later vehicle count on the study section's main edges (a case's: the mean over \
         its seeds), as a trailing mean over {SMOOTH_INTERVALS} intervals, is within {:.0} % of its level (the mean of the last {LEVEL_WINDOW_S} s). A single seed's \
         count fluctuates by 15-20 % in a settled section (stop-and-go waves), so its own settle time can fall late by chance.\n\n",
        SETTLE_TOLERANCE * 100.0
    );
    s.push_str(
        "| case | v/c | style | level (vehicles) | speed at the level (km/h) | settled (s) | settled per seed (s) |\n|---|---|---|---|---|---|---|\n",
    );
    for (case, style) in cases {
        let of: Vec<&SectionSeries> = series.iter().filter(|r| r.case == case.name).collect();
        if of.is_empty() {
            continue;
        }
        let levels: Vec<f64> = of.iter().map(|r| r.level()).collect();
        let window = (LEVEL_WINDOW_S / SETTLE_PERIOD_S).round() as usize;
        let speeds: Vec<f64> = of
            .iter()
            .map(|r| {
                let tail: Vec<f64> = r.speed_mps.iter().rev().take(window).copied().filter(|v| v.is_finite()).collect();
                tail.iter().sum::<f64>() / tail.len().max(1) as f64 * 3.6
            })
            .collect();
        let settles: Vec<Option<f64>> = of.iter().map(|r| r.settle_s()).collect();
        let text = |t: &Option<f64>| t.map_or("not settled".to_string(), |t| format!("{t:.0}"));
        let case_s = case_settle_s(&of);
        let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len() as f64;
        let _ = writeln!(
            s,
            "| {} | {} | {style} | {:.1} | {:.1} | {} | {} |",
            case.name,
            case.vc,
            mean(&levels),
            mean(&speeds),
            text(&case_s),
            settles.iter().map(text).collect::<Vec<_>>().join(", ")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_section_settles_once_every_later_count_is_near_its_level() {
        // Fills, then stays within 10 % of 100 as a mean of three intervals: (85 + 95 + 104) / 3
        // is 94.7, (50 + 85 + 95) / 3 is 76.7.
        let filling = [10.0, 50.0, 85.0, 95.0, 104.0, 98.0, 101.0];
        assert_eq!(settle_time_s(&filling, 100.0, 60.0), Some(5.0 * 60.0));
        // A one-interval dip of a wave is smoothed out; a longer one moves the settle time past it.
        let wave = [100.0, 100.0, 100.0, 80.0, 100.0, 100.0];
        assert_eq!(settle_time_s(&wave, 100.0, 60.0), Some(60.0));
        let long_dip = [100.0, 100.0, 100.0, 70.0, 75.0, 100.0, 100.0, 100.0];
        assert_eq!(settle_time_s(&long_dip, 100.0, 60.0), Some(7.0 * 60.0));
        assert_eq!(settle_time_s(&[100.0, 100.0], 100.0, 60.0), Some(60.0), "settled from the first interval");
        assert_eq!(settle_time_s(&[10.0, 50.0, 80.0], 100.0, 60.0), None, "still filling at the end");
        assert_eq!(settle_time_s(&[0.0, 0.0], 0.0, 60.0), None, "an empty road has no level");
        // The level is the mean of the last ten minutes.
        let r = SectionSeries {
            case: "c".into(),
            seed: 1,
            period_s: 60.0,
            vehicles: [vec![0.0; 5], vec![100.0; 5], vec![110.0; 5]].concat(),
            speed_mps: vec![10.0; 15],
        };
        assert!((r.level() - 105.0).abs() < 1e-12);
        // Smoothed: 33.3 and 66.7 at the 6th and 7th interval, 100 from the 8th.
        assert_eq!(r.settle_s(), Some(8.0 * 60.0));
        assert!(SectionSeries { vehicles: vec![1.0; 9], ..r.clone() }.level().is_nan(), "shorter than the window");
        // A case settles on the mean over its seeds: two seeds whose last waves cancel.
        let up = SectionSeries { vehicles: [vec![0.0; 3], vec![100.0; 12], vec![150.0, 150.0]].concat(), ..r.clone() };
        let down = SectionSeries { vehicles: [vec![0.0; 3], vec![100.0; 12], vec![50.0, 50.0]].concat(), ..r };
        assert_eq!((up.settle_s(), down.settle_s()), (None, None), "each ends outside the band");
        assert_eq!(case_settle_s(&[&up, &down]), Some(6.0 * 60.0));
        assert_eq!(case_settle_s(&[]), None);
    }
}
