//! Tables from results: Table 9 (success / failure / collision per case and planner) and the
//! other closed-loop metrics, as CSV and Markdown.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::metrics::significance::{mcnemar_exact, wilson, MeanInterval, RateInterval, Z95};
use crate::metrics::{stats, CaseStats, EpisodeMetrics, Outcome, PlannerStats};
use crate::sweep::EpisodeRow;

/// The episodes of one (case, planner, configuration).
#[derive(Debug, Clone)]
pub struct Group {
    pub case: String,
    pub vc: f64,
    pub style: String,
    /// The aggressive share of a grid cell's rows (`None`: a named case).
    pub aggressive_share: Option<f64>,
    pub planner: String,
    /// Configuration fingerprint of the rows (`None`: schema-1 rows, configuration unknown).
    pub config: Option<String>,
    /// The episodes the rates rest on (ok rows).
    pub episodes: Vec<EpisodeMetrics>,
    /// The seed of each entry of `episodes` (planners of one case share seeds: the pairing of
    /// the paired comparison).
    pub seeds: Vec<u64>,
    /// Episodes that could not be run (error rows of kind "run").
    pub not_run: usize,
    /// Episodes whose planner failed (error rows of kind "planner"): left out of the rates.
    pub planner_failed: usize,
    /// Error rows of either kind.
    pub errors: usize,
    /// Sum of planner fallbacks over the episodes that ran (ok and planner-failed rows).
    pub fallbacks: u64,
    /// Sum of planning steps over the same episodes (0 when the rows do not say: schema 1).
    pub plans: u64,
    /// Mean planning time per decision over the episodes (ms).
    pub planner_ms_mean: f64,
    /// Median of the episodes' median planning times, the largest of their 99th percentiles
    /// and the largest planning time of any decision (ms; NaN when the rows do not say).
    pub planner_ms_p50: f64,
    pub planner_ms_p99: f64,
    pub planner_ms_max: f64,
    /// Decisions cut by the per-step deadline.
    pub deadline_cuts: u64,
    pub stats: CaseStats,
}

impl Group {
    /// 95 % Wilson interval of the share of episodes that ended in `outcome`'s kind.
    pub(crate) fn rate(&self, outcome: fn(&Outcome) -> bool) -> RateInterval {
        let k = self.episodes.iter().filter(|m| outcome(&m.outcome)).count();
        wilson(k as u64, self.episodes.len() as u64, Z95)
    }

    /// Fallback planning steps / planning steps over the episodes that ran (NaN if unknown).
    pub fn fallback_share(&self) -> f64 {
        if self.plans == 0 {
            f64::NAN
        } else {
            self.fallbacks as f64 / self.plans as f64
        }
    }
}

/// Groups the latest rows by (case, planner, configuration), in that order: rows of different
/// configurations are never pooled.
pub fn group(rows: &[EpisodeRow]) -> Vec<Group> {
    let mut m: BTreeMap<(String, String, Option<String>), Vec<&EpisodeRow>> = BTreeMap::new();
    for r in rows {
        m.entry((r.case.clone(), r.planner.clone(), r.config.clone())).or_default().push(r);
    }
    m.into_iter()
        .map(|((case, planner, config), rs)| {
            let (seeds, episodes): (Vec<u64>, Vec<EpisodeMetrics>) = rs.iter().filter_map(|r| r.ok_metrics().map(|m| (r.seed, m.clone()))).unzip();
            // The planner parts of the rows that have one (schema 1 counts no plans).
            let ran = || rs.iter().filter_map(|r| r.planner_stats.as_ref());
            let finite = |f: fn(&PlannerStats) -> f64| ran().map(f).filter(|x| x.is_finite()).collect::<Vec<f64>>();
            let ms = finite(|p| p.ms_mean);
            Group {
                vc: rs[0].vc,
                style: rs[0].style.clone(),
                aggressive_share: rs[0].aggressive_share,
                config,
                not_run: rs.iter().filter(|r| !r.is_ok() && !r.is_planner_failure()).count(),
                planner_failed: rs.iter().filter(|r| r.is_planner_failure()).count(),
                errors: rs.iter().filter(|r| !r.is_ok()).count(),
                fallbacks: ran().filter(|p| p.plans > 0).map(|p| u64::from(p.fallbacks)).sum(),
                plans: ran().map(|p| u64::from(p.plans)).sum(),
                planner_ms_mean: stats::mean(&ms),
                planner_ms_p50: median(&finite(|p| p.ms_p50)),
                planner_ms_p99: finite(|p| p.ms_p99).into_iter().fold(f64::NAN, f64::max),
                planner_ms_max: finite(|p| p.ms_max).into_iter().fold(f64::NAN, f64::max),
                deadline_cuts: ran().map(|p| u64::from(p.deadline_cuts)).sum(),
                stats: CaseStats::of(&episodes),
                episodes,
                seeds,
                case,
                planner,
            }
        })
        .collect()
}

pub(crate) fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        String::new()
    }
}

/// The columns of `table9.csv`.
/// The first eight are the original columns, in their original order; later ones are appended.
pub const TABLE9_COLUMNS: &str = "case,vc,style,planner,episodes,success_pct,failure_pct,collision_pct,config,not_run,planner_failed,fallback_share,success_lo,success_hi,collision_lo,collision_hi";

/// `table9.csv` ([`TABLE9_COLUMNS`]): the rates rest on `episodes` (ok rows); `not_run` episodes
/// could not be run and `planner_failed` ones ran with a failed planner, both left out of the
/// rates; `fallback_share` is fallback planning steps / planning steps of the episodes that
/// ran; `config` the configuration fingerprint ("unknown" for schema-1 rows); `success_lo/hi`
/// and `collision_lo/hi` the 95 % Wilson score interval of the rate (%).
pub(crate) fn table9_csv(groups: &[Group]) -> String {
    let mut s = format!("{TABLE9_COLUMNS}\n");
    for g in groups {
        let st = &g.stats;
        let (succ, coll) = (g.rate(is_success), g.rate(is_collision));
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            g.case,
            g.vc,
            g.style,
            g.planner,
            st.episodes,
            num(st.success_pct, 2),
            num(st.failure_pct, 2),
            num(st.collision_pct, 2),
            g.config.as_deref().unwrap_or("unknown"),
            g.not_run,
            g.planner_failed,
            num(g.fallback_share(), 4),
            num(100.0 * succ.lo, 2),
            num(100.0 * succ.hi, 2),
            num(100.0 * coll.lo, 2),
            num(100.0 * coll.hi, 2)
        );
    }
    s
}

pub(crate) fn is_success(o: &Outcome) -> bool {
    *o == Outcome::Success
}

pub(crate) fn is_collision(o: &Outcome) -> bool {
    *o == Outcome::Collision
}

/// A rate (%) with its 95 % interval, "96.0 [90.1, 98.4]" (empty without episodes).
pub(crate) fn rate_cell(r: RateInterval) -> String {
    if r.rate.is_nan() {
        return String::new();
    }
    format!("{} [{}, {}]", num(100.0 * r.rate, 1), num(100.0 * r.lo, 1), num(100.0 * r.hi, 1))
}

/// Counts (pairs, episodes where only `a` ended in `kind`, episodes where only `b` did) over the
/// seeds both groups ran.
pub(crate) fn discordant(a: &Group, b: &Group, kind: fn(&Outcome) -> bool) -> (u64, u64, u64) {
    let b_by_seed: BTreeMap<u64, bool> = b.seeds.iter().zip(&b.episodes).map(|(s, m)| (*s, kind(&m.outcome))).collect();
    let (mut n, mut only_a, mut only_b) = (0, 0, 0);
    for (seed, m) in a.seeds.iter().zip(&a.episodes) {
        if let Some(&b_ok) = b_by_seed.get(seed) {
            n += 1;
            match (kind(&m.outcome), b_ok) {
                (true, false) => only_a += 1,
                (false, true) => only_b += 1,
                _ => {}
            }
        }
    }
    (n, only_a, only_b)
}

/// The paired comparison of `mpcformer` with every other planner run on the same seeds:
/// McNemar's exact test on success, per case and over all cases (Markdown; empty without
/// `mpcformer` rows or without shared seeds).
pub(crate) fn paired_md(groups: &[Group]) -> String {
    let reference = crate::model::MPCFORMER;
    let mut rows = Vec::new();
    let mut overall: BTreeMap<String, (u64, u64, u64)> = BTreeMap::new();
    for a in groups.iter().filter(|g| g.planner == reference) {
        for b in groups.iter().filter(|g| g.case == a.case && g.planner != reference && g.config.is_some() == a.config.is_some()) {
            let (n, only_a, only_b) = discordant(a, b, is_success);
            if n == 0 {
                continue;
            }
            let t = overall.entry(b.planner.clone()).or_default();
            *t = (t.0 + n, t.1 + only_a, t.2 + only_b);
            rows.push((a.case.clone(), b.planner.clone(), n, only_a, only_b));
        }
    }
    if rows.is_empty() {
        return String::new();
    }
    let mut s = format!(
        "\n## Paired comparison on success ({reference} against each planner, same seeds)\n\nMcNemar's exact test: of the episodes both planners ran on the same seed, those only {reference} completed against those only the other planner completed; p is two-sided (small p: the success rates differ beyond chance).\n\n| Case | Against | Pairs | Only {reference} succeeded | Only the other succeeded | p |\n|---|---|---|---|---|---|\n"
    );
    for (case, other, n, only_a, only_b) in rows
        .iter()
        .map(|(c, o, n, a, b)| (c.as_str(), o.as_str(), *n, *a, *b))
        .chain(overall.iter().map(|(o, &(n, a, b))| ("all cases", o.as_str(), n, a, b)))
    {
        let _ = writeln!(s, "| {case} | {other} | {n} | {only_a} | {only_b} | {:.4} |", mcnemar_exact(only_a, only_b));
    }
    s
}

/// The (case, planner) pairs whose rows come from more than one configuration, with those
/// configurations ("unknown" for schema-1 rows). Every (case, planner) has its own fingerprint
/// (the case and planner are part of it), so only several within one pair mean mixed runs.
pub(crate) fn mixed_configurations(groups: &[Group]) -> Vec<(String, String, Vec<String>)> {
    let mut m: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    for g in groups {
        m.entry((g.case.clone(), g.planner.clone())).or_default().push(g.config.clone().unwrap_or_else(|| "unknown".into()));
    }
    m.into_iter()
        .filter_map(|((case, planner), mut configs)| {
            configs.sort();
            configs.dedup();
            (configs.len() > 1).then_some((case, planner, configs))
        })
        .collect()
}

/// `table9.md`: the paper's layout, with the paper's figures beside ours where they exist.
pub(crate) fn table9_md(groups: &[Group]) -> String {
    let mut s = String::from("# Success / failure / collision rates (paper Table 9 layout)\n\n");
    s.push_str("Episodes the rates rest on in parentheses, with the episodes left out (not run; planner failed: it fell back on too many planning steps). Fallback share: planning steps on the fallback manoeuvre over all planning steps of the episodes that ran. The paper's figures (Vissim, 100 runs) beside ours where the planner exists there.\n\n");
    let mixed = mixed_configurations(groups);
    if !mixed.is_empty() {
        let list: Vec<String> = mixed.iter().map(|(case, planner, configs)| format!("{case}/{planner}: {}", configs.join(", "))).collect();
        let _ = writeln!(
            s,
            "**Some (case, planner) rows come from several configurations ({}); rows of different configurations are kept apart (see sweep.json for what each one is).**\n",
            list.join("; ")
        );
    }
    s.push_str("Success and collision rates carry their 95 % Wilson score interval in brackets.\n\n");
    s.push_str("| Case type | Planner type | Success (%) | Failure (%) | Collision (%) | Fallback share (%) | Paper S / F / C (%) |\n|---|---|---|---|---|---|---|\n");
    let mut last_case = String::new();
    for g in groups {
        let case_cell = if g.case != last_case { format!("{} (v/c {}, {})", g.case, g.vc, g.style) } else { String::new() };
        last_case = g.case.clone();
        let st = &g.stats;
        let paper = super::paper::table9(&g.case, &g.planner).map(|(a, b, c)| format!("{a} / {b} / {c}")).unwrap_or_else(|| "-".into());
        let mut left_out = String::new();
        if g.not_run > 0 {
            left_out.push_str(&format!(", {} not run", g.not_run));
        }
        if g.planner_failed > 0 {
            left_out.push_str(&format!(", {} planner failed", g.planner_failed));
        }
        let several = mixed.iter().any(|(case, planner, _)| *case == g.case && *planner == g.planner);
        let config = if several { format!(" [config {}]", g.config.as_deref().unwrap_or("unknown")) } else { String::new() };
        let _ = writeln!(
            s,
            "| {case_cell} | {}{config} ({}{left_out}) | {} | {} | {} | {} | {paper} |",
            g.planner,
            st.episodes,
            rate_cell(g.rate(is_success)),
            num(st.failure_pct, 1),
            rate_cell(g.rate(is_collision)),
            num(100.0 * g.fallback_share(), 1)
        );
    }
    s.push_str(&pooled_md(groups));
    s.push_str(&paired_md(groups));
    s
}

/// Each planner's rates over every case it ran, its episodes pooled, with the mean of the
/// paper's per-case figures over the same cases ("-" where the paper lacks one of them).
/// Empty when no planner ran more than one case.
pub(crate) fn pooled_md(groups: &[Group]) -> String {
    let mut by_planner: BTreeMap<&str, Vec<&Group>> = BTreeMap::new();
    for g in groups {
        by_planner.entry(g.planner.as_str()).or_default().push(g);
    }
    if by_planner.values().all(|gs| gs.len() < 2) {
        return String::new();
    }
    let mut s = String::from("\n## All cases pooled\n\nEvery episode a planner ran, over all its cases, in one rate (95 % Wilson interval); beside it the mean of the paper's per-case figures for the same cases.\n\n| Planner | Cases | Episodes | Success (%) | Failure (%) | Collision (%) | Paper S / F / C (%), mean of its cases |\n|---|---|---|---|---|---|---|\n");
    for (planner, gs) in by_planner {
        let n: usize = gs.iter().map(|g| g.episodes.len()).sum();
        if n == 0 {
            continue;
        }
        let count = |kind: fn(&Outcome) -> bool| gs.iter().flat_map(|g| &g.episodes).filter(|m| kind(&m.outcome)).count() as u64;
        let failures = count(|o| matches!(o, Outcome::Failure(_)));
        let mut cases: Vec<&str> = gs.iter().map(|g| g.case.as_str()).collect();
        cases.dedup();
        let paper: Option<Vec<(u32, u32, u32)>> = cases.iter().map(|c| super::paper::table9(c, planner)).collect();
        let paper = paper.map_or_else(
            || "-".to_string(),
            |p| {
                let mean = |f: fn(&(u32, u32, u32)) -> u32| stats::mean(&p.iter().map(|t| f64::from(f(t))).collect::<Vec<_>>());
                format!("{:.1} / {:.1} / {:.1}", mean(|t| t.0), mean(|t| t.1), mean(|t| t.2))
            },
        );
        let _ = writeln!(
            s,
            "| {planner} | {} | {n} | {} | {} | {} | {paper} |",
            cases.len(),
            rate_cell(wilson(count(is_success), n as u64, Z95)),
            num(100.0 * failures as f64 / n as f64, 1),
            rate_cell(wilson(count(is_collision), n as u64, Z95)),
        );
    }
    s
}

/// The [`stats::median`] of the finite values; NaN when there are none.
fn median(xs: &[f64]) -> f64 {
    stats::median(&xs.iter().copied().filter(|x| x.is_finite()).collect::<Vec<_>>())
}

/// One column of a metrics table: its name (the CSV column, or the Markdown heading with its
/// unit) and its cell of a group. A new metric is one line in each table it belongs to.
type Column = (&'static str, fn(&Group) -> String);

/// The columns of `metrics.csv`: efficiency (Figs. 12-13), safety (Figs. 14-15), flexibility
/// (Fig. 16), the planner's health.
const METRICS_CSV: [Column; 25] = [
    ("case", |g| g.case.clone()),
    ("vc", |g| g.vc.to_string()),
    ("style", |g| g.style.clone()),
    ("planner", |g| g.planner.clone()),
    ("episodes", |g| g.stats.episodes.to_string()),
    ("errors", |g| g.errors.to_string()),
    ("mean_offramp_duration_s", |g| num(g.stats.mean_offramp_duration_s, 3)),
    ("mean_avg_speed_mps", |g| num(g.stats.mean_avg_speed_mps, 3)),
    ("mean_actual_safety_headway_s", |g| num(g.stats.mean_actual_safety_headway_s, 3)),
    ("mean_headway_power_above_1hz_s2", |g| num(g.stats.mean_headway_power_above_cutoff, 5)),
    ("median_lane_change_distance_m", |g| num(median(&g.stats.lane_change_distances_m), 2)),
    ("lane_changes", |g| g.stats.lane_change_distances_m.len().to_string()),
    ("planner_fallbacks", |g| g.fallbacks.to_string()),
    ("planner_ms_mean", |g| num(g.planner_ms_mean, 3)),
    ("traffic_speed_mps", |g| num(g.stats.traffic_speed_mps.mean, 3)),
    ("traffic_speed_lo", |g| num(g.stats.traffic_speed_mps.lo, 3)),
    ("traffic_speed_hi", |g| num(g.stats.traffic_speed_mps.hi, 3)),
    ("traffic_density_veh_per_km", |g| num(g.stats.traffic_density_veh_per_km.mean, 3)),
    ("traffic_density_lo", |g| num(g.stats.traffic_density_veh_per_km.lo, 3)),
    ("traffic_density_hi", |g| num(g.stats.traffic_density_veh_per_km.hi, 3)),
    ("lane_change_gap_m", |g| num(g.stats.lane_change_gap_m.mean, 2)),
    ("lane_change_gap_lo", |g| num(g.stats.lane_change_gap_m.lo, 2)),
    ("lane_change_gap_hi", |g| num(g.stats.lane_change_gap_m.hi, 2)),
    ("lane_change_front_gap_m", |g| num(g.stats.lane_change_front_gap_m.mean, 2)),
    ("lane_change_rear_gap_m", |g| num(g.stats.lane_change_rear_gap_m.mean, 2)),
];

/// The columns of `metrics.md` (rounded for reading; the CSV keeps more digits).
const METRICS_MD: [Column; 19] = [
    ("case", |g| g.case.clone()),
    ("planner", |g| g.planner.clone()),
    ("episodes", |g| g.stats.episodes.to_string()),
    ("off-ramp duration (s)", |g| num(g.stats.mean_offramp_duration_s, 1)),
    ("avg speed (m/s)", |g| num(g.stats.mean_avg_speed_mps, 2)),
    ("headway < 1 s (s)", |g| num(g.stats.mean_actual_safety_headway_s, 2)),
    ("headway power >= 1 Hz (s^2)", |g| num(g.stats.mean_headway_power_above_cutoff, 4)),
    ("median lane-change distance (m)", |g| num(median(&g.stats.lane_change_distances_m), 1)),
    ("traffic speed (m/s)", |g| interval_cell(g.stats.traffic_speed_mps, 1)),
    ("traffic density (veh/km/lane)", |g| interval_cell(g.stats.traffic_density_veh_per_km, 1)),
    ("target-lane gap at lane-change start (m)", |g| interval_cell(g.stats.lane_change_gap_m, 1)),
    ("front / rear gap (m)", |g| front_rear_cell(&g.stats)),
    ("fallbacks", |g| g.fallbacks.to_string()),
    ("fallback share (%)", |g| num(100.0 * g.fallback_share(), 2)),
    ("plan time mean (ms)", |g| num(g.planner_ms_mean, 2)),
    ("p50 (ms)", |g| num(g.planner_ms_p50, 2)),
    ("p99 (ms)", |g| num(g.planner_ms_p99, 1)),
    ("max (ms)", |g| num(g.planner_ms_max, 1)),
    ("deadline cuts", |g| g.deadline_cuts.to_string()),
];

/// A mean with its 95 % interval, "21.3 [19.8, 22.9]"; the mean alone with one value, empty
/// without values.
fn interval_cell(m: MeanInterval, digits: usize) -> String {
    match (m.mean.is_finite(), m.lo.is_finite() && m.hi.is_finite()) {
        (false, _) => String::new(),
        (true, false) => num(m.mean, digits),
        (true, true) => format!("{} [{}, {}]", num(m.mean, digits), num(m.lo, digits), num(m.hi, digits)),
    }
}

/// The mean front and rear gaps at the start of a lane change, "7.5 / 15.0" (empty when
/// neither was measured).
fn front_rear_cell(st: &CaseStats) -> String {
    let (front, rear) = (st.lane_change_front_gap_m.mean, st.lane_change_rear_gap_m.mean);
    if front.is_finite() || rear.is_finite() {
        format!("{} / {}", num(front, 1), num(rear, 1))
    } else {
        String::new()
    }
}

/// `metrics.csv` ([`METRICS_CSV`]).
pub(crate) fn metrics_csv(groups: &[Group]) -> String {
    let header: Vec<&str> = METRICS_CSV.iter().map(|(name, _)| *name).collect();
    let mut s = format!("{}\n", header.join(","));
    for g in groups {
        let cells: Vec<String> = METRICS_CSV.iter().map(|(_, cell)| cell(g)).collect();
        let _ = writeln!(s, "{}", cells.join(","));
    }
    s
}

/// `metrics.md`: the same as a Markdown table with units ([`METRICS_MD`]).
pub(crate) fn metrics_md(groups: &[Group]) -> String {
    let mut s = String::from("# Closed-loop metrics by case and planner\n\n");
    s.push_str("Off-ramp duration: successes only. Actual safety: mean time headway below 1 s, collision-free episodes (paper Fig. 14). Perceived safety: headway oscillation power at or above 1 Hz (Fig. 15). Lane-change distance: s covered per lane change (Fig. 16).\n\n");
    s.push_str("What the ego met (rows of schema 4 on; `crate::metrics::traffic`): traffic speed, the space-mean speed of the vehicles within 100 m ahead and behind on the ego's lane and, during a lane change, the lane it moves into; traffic density, their number per km of those lanes, a time mean over the episode; both the mean over episodes with its 95 % t interval. Target-lane gap: at the start of each lane change, the space between the target lane's follower and leader around the ego (both within 100 m), with the ego's front and rear gaps to them; over all lane changes of the episodes pooled, with its 95 % t interval.\n\n");
    s.push_str("Plan time: mean over the episodes' decisions; p50 the median of the episodes' medians; p99 the worst episode's 99th percentile; max the slowest decision. Deadline cuts: decisions whose search the per-step deadline stopped early.\n\n");
    let headings: Vec<&str> = METRICS_MD.iter().map(|(name, _)| *name).collect();
    let _ = writeln!(s, "| {} |\n|{}", headings.join(" | "), "---|".repeat(headings.len()));
    for g in groups {
        let cells: Vec<String> = METRICS_MD.iter().map(|(_, cell)| cell(g)).collect();
        let _ = writeln!(s, "| {} |", cells.join(" | "));
    }
    s
}

/// `collisions.md`: every collision row with its forensics and the `mpcformer replay` command
/// that re-runs it with a trace (`scenario` is the scenario file to name in the commands).
pub(crate) fn collisions_md(rows: &[EpisodeRow], dir: &std::path::Path, scenario: &str) -> String {
    let mut s = String::from("# Collisions\n\n");
    let mut hits: Vec<&EpisodeRow> = rows.iter().filter(|r| r.metrics.as_ref().is_some_and(|m| m.outcome == Outcome::Collision)).collect();
    hits.sort_by(|a, b| (&a.case, &a.planner, a.episode).cmp(&(&b.case, &b.planner, b.episode)));
    if hits.is_empty() {
        s.push_str("No episode ended in a collision.\n");
        return s;
    }
    s.push_str("Kind: who ran into whom, or a side contact during whose lane change. Relative speed: v_ego - v_partner. Partner lane changes: in the last 3 s. Planner: its status at each decision of the last 2 s, oldest first (s solved, d deadline cut, M minimal-risk plan: nothing nominal was feasible, F braked in lane).\n\n");
    s.push_str("| case | planner | episode | seed | t (s) | partner | kind | rel. speed (m/s) | ego / partner speed (m/s) | ds, dy (m) | partner lane changes | planner (last 2 s) | replay |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in hits {
        let replay = format!(
            "`mpcformer replay {scenario} --from {} --case {} --planner {} --episode {} --trace {}`",
            dir.display(),
            r.case,
            r.planner,
            r.episode,
            dir.join(format!("replay_{}_{}_{}.csv", r.case, r.planner, r.episode)).display()
        );
        let opt = |x: Option<f64>, d: usize| x.map_or(String::from("?"), |v| format!("{v:.d$}"));
        let _ = match &r.collision {
            Some(c) => {
                let statuses: String = c
                    .planner_status_2s
                    .iter()
                    .map(|x| match x.as_str() {
                        "solved" => 's',
                        "deadline" => 'd',
                        "minimal_risk" => 'M',
                        "fallback" => 'F',
                        _ => '?',
                    })
                    .collect();
                writeln!(
                    s,
                    "| {} | {} | {} | {} | {:.1} | {} ({}) | {} | {} | {:.1} / {} | {}, {} | {} | {} | {} |",
                    r.case,
                    r.planner,
                    r.episode,
                    r.seed,
                    c.time_s,
                    c.partner,
                    c.detected_by,
                    c.kind,
                    opt(c.relative_speed_mps, 2),
                    c.ego_speed_mps,
                    opt(c.partner_speed_mps, 1),
                    opt(c.ds_m, 1),
                    opt(c.dy_m, 2),
                    c.partner_lane_changes_3s,
                    statuses,
                    replay
                )
            }
            None => {
                writeln!(s, "| {} | {} | {} | {} | | (no forensics in this row) | | | | | | | {} |", r.case, r.planner, r.episode, r.seed, replay)
            }
        };
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{recorder::steady_episode, Outcome};
    use crate::sweep::{PlannerStats, RowContext};

    fn row(case: &str, planner: &str, ep: u32, outcome: Outcome) -> EpisodeRow {
        let ctx = RowContext { episode: ep, ..RowContext::test(case, planner) };
        let stats =
            PlannerStats { fallbacks: 1, ms_mean: 2.0, plans: 4, first_fallback: Some("planning step 3: x".into()), ..PlannerStats::default() };
        EpisodeRow::ok(&ctx, &steady_episode(10.0, 30, outcome), &stats)
    }

    #[test]
    fn collisions_are_listed_with_their_forensics_and_replay_command() {
        use crate::metrics::{CollisionForensics, CollisionKind};
        let f = CollisionForensics {
            partner_id: "f.3".into(),
            detected_by: "footprint".into(),
            kind: CollisionKind::EgoRearEnds,
            time_s: 201.4,
            relative_speed_mps: 4.5,
            ds_m: 4.6,
            dy_m: 0.1,
            ego_speed_mps: 14.0,
            partner_speed_mps: 9.5,
            partner_lane_changes_3s: 1,
            ego_changing: false,
            planner_status_2s: vec!["solved".into(), "deadline".into(), "fallback".into()],
        };
        let rows = vec![row("case3", "mpcformer", 7, Outcome::Collision).with_collision(Some(&f)), row("case3", "mpcformer", 8, Outcome::Success)];
        let md = collisions_md(&rows, std::path::Path::new("out/x"), "scenarios/offramp.toml");
        assert_eq!(md.matches("mpcformer replay").count(), 1, "{md}");
        assert!(md.contains("`mpcformer replay scenarios/offramp.toml --from out/x --case case3 --planner mpcformer --episode 7 --trace out/x/replay_case3_mpcformer_7.csv`"), "{md}");
        assert!(md.contains("| f.3 (footprint) | ego_rear_ends | 4.50 |") && md.contains("| 1 | sdF |"), "{md}");
        // The forensics survive the row's JSON.
        let back: EpisodeRow = serde_json::from_str(&serde_json::to_string(&rows[0]).unwrap()).unwrap();
        assert_eq!(back.collision, rows[0].collision);
        assert!(collisions_md(&rows[1..], std::path::Path::new("out/x"), "s.toml").contains("No episode ended in a collision"));
    }

    #[test]
    fn every_planner_is_pooled_over_its_cases_beside_the_papers_mean() {
        let missed = Outcome::Failure(crate::metrics::FailureReason::MissedExit);
        let rows = vec![
            row("case1", "pas", 0, Outcome::Success),
            row("case1", "pas", 1, Outcome::Collision),
            row("case2", "pas", 0, missed),
            row("case2", "pas", 1, Outcome::Success),
            row("case1", "mpcformer-physics", 0, Outcome::Success),
        ];
        let md = pooled_md(&group(&rows));
        // PAS: 2 of 4 successes, 1 missed exit, 1 collision; the paper's cases 1 and 2 are
        // 39 / 44 / 17 and 31 / 46 / 23.
        assert!(md.contains("| pas | 2 | 4 | 50.0 [15.0, 85.0] | 25.0 | 25.0 [4.6, 69.9] | 35.0 / 45.0 / 20.0 |"), "{md}");
        assert!(md.contains("| mpcformer-physics | 1 | 1 | 100.0 [20.7, 100.0] | 0.0 | 0.0 [0.0, 79.3] | - |"), "{md}");
    }

    #[test]
    fn table9_has_the_exact_columns_and_rates() {
        let rows = vec![
            row("case1", "pas", 0, Outcome::Success),
            row("case1", "pas", 1, Outcome::Collision),
            row("case1", "mpcformer", 0, Outcome::Success),
        ];
        let g = group(&rows);
        let csv = table9_csv(&g);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], TABLE9_COLUMNS);
        assert_eq!(lines[1], "case1,0.4,aggressive,mpcformer,1,100.00,0.00,0.00,c0ffee,0,0,0.2500,20.65,100.00,0.00,79.35");
        assert_eq!(lines[2], "case1,0.4,aggressive,pas,2,50.00,0.00,50.00,c0ffee,0,0,0.2500,9.45,90.55,9.45,90.55");
        let md = table9_md(&g);
        assert!(md.contains("| pas (2) | 50.0 [9.5, 90.5] | 0.0 | 50.0 [9.5, 90.5] | 25.0 | 39 / 44 / 17 |"), "{md}");
        assert!(!md.contains("All cases pooled"), "one case each: nothing to pool: {md}");
        let m = metrics_csv(&g);
        assert!(m.starts_with("case,vc,style,planner,episodes,errors,mean_offramp_duration_s,mean_avg_speed_mps,mean_actual_safety_headway_s,mean_headway_power_above_1hz_s2,median_lane_change_distance_m,lane_changes,planner_fallbacks,planner_ms_mean,traffic_speed_mps,"));
        assert!(m.lines().nth(2).unwrap().contains(",2,0,3.000,10.000,0.800,"), "{m}");
    }
}

#[cfg(test)]
mod traffic_tests {
    use super::*;
    use crate::metrics::{EpisodeRecorder, LaneGap, MetricSettings, TrafficSample};
    use crate::sweep::{PlannerStats, RowContext};

    /// An episode that met `vehicles` on one lane (0.2 km) at `speed_mps`, with one lane change
    /// into a gap of `gap_m`.
    fn met(ep: u32, vehicles: u32, speed_mps: f64, gap_m: f64) -> EpisodeRow {
        let mut r = EpisodeRecorder::new(MetricSettings::default());
        let at = TrafficSample { vehicles, lane_km: 0.2, speed_sum_mps: f64::from(vehicles) * speed_mps, target_gap: None };
        let gap = TrafficSample { target_gap: Some(LaneGap { gap_m: Some(gap_m), front_m: Some(gap_m / 4.0), rear_m: Some(gap_m / 2.0) }), ..at };
        for (i, (lane, off, s)) in [(2, 0.0, &at), (2, -0.5, &gap), (1, 0.5, &at), (1, 0.0, &at)].into_iter().enumerate() {
            r.push_with_traffic(i as f64, 10.0, None, lane, off, s);
        }
        let ctx = RowContext { episode: ep, ..RowContext::test("case3", "pas") };
        EpisodeRow::ok(&ctx, &r.finish(Outcome::Success), &PlannerStats { plans: 2, ..PlannerStats::default() })
    }

    #[test]
    fn the_traffic_met_is_reported_with_its_interval_per_case_and_planner() {
        // Densities 20, 30, 40 veh/km: mean 30, t(2) 4.3027 x 10 / sqrt(3) = 24.84 each side.
        let rows = vec![met(0, 4, 8.0, 20.0), met(1, 6, 8.0, 30.0), met(2, 8, 8.0, 40.0)];
        let g = group(&rows);
        let st = &g[0].stats;
        assert_eq!(st.lane_change_distances_m.len(), 3);
        assert!((st.traffic_density_veh_per_km.mean - 30.0).abs() < 1e-9 && (st.traffic_density_veh_per_km.hi - 54.84).abs() < 0.01, "{st:?}");
        let md = metrics_md(&g);
        assert!(
            md.contains("traffic speed (m/s) | traffic density (veh/km/lane) | target-lane gap at lane-change start (m) | front / rear gap (m)"),
            "{md}"
        );
        assert!(md.contains("| 8.0 [8.0, 8.0] | 30.0 [5.2, 54.8] | 30.0 [5.2, 54.8] | 7.5 / 15.0 |"), "{md}");
        let csv = metrics_csv(&g);
        assert!(csv.lines().next().unwrap().ends_with(",traffic_speed_mps,traffic_speed_lo,traffic_speed_hi,traffic_density_veh_per_km,traffic_density_lo,traffic_density_hi,lane_change_gap_m,lane_change_gap_lo,lane_change_gap_hi,lane_change_front_gap_m,lane_change_rear_gap_m"), "{csv}");
        // Rows without what the ego met (schema 3) leave the cells empty.
        let old = vec![row_without_traffic()];
        let md = metrics_md(&group(&old));
        assert!(md.contains("| 3.0 |  |  |  |  | 0 |"), "{md}");
    }

    fn row_without_traffic() -> EpisodeRow {
        let mut r = met(0, 4, 8.0, 20.0);
        r.schema = 3;
        r.metrics.as_mut().unwrap().traffic = None;
        r
    }
}

#[cfg(test)]
mod paired_tests {
    use super::*;
    use crate::sweep::{PlannerStats, RowContext};

    fn row(planner: &str, seed: u64, outcome: Outcome) -> EpisodeRow {
        let ctx = RowContext { vc: 0.6, episode: seed as u32, seed, ..RowContext::test("case2", planner) };
        let m = crate::metrics::recorder::steady_episode(10.0, 1, outcome);
        EpisodeRow::ok(&ctx, &m, &PlannerStats { plans: 1, ..PlannerStats::default() })
    }

    /// Five seeds that only mpcformer completed and one that only PAS completed: McNemar's exact
    /// p = 2 P(Bin(6, 1/2) <= 1) = 14/64; seeds the other planner did not run are not paired.
    #[test]
    fn the_paired_test_counts_discordant_seeds_only() {
        let missed = Outcome::Failure(crate::metrics::FailureReason::MissedExit);
        let mut rows: Vec<EpisodeRow> = (1..=5).flat_map(|s| [row("mpcformer", s, Outcome::Success), row("pas", s, missed)]).collect();
        rows.extend([row("mpcformer", 6, missed), row("pas", 6, Outcome::Success)]);
        rows.extend([row("mpcformer", 7, Outcome::Success), row("pas", 7, Outcome::Success)]);
        rows.push(row("mpcformer", 8, Outcome::Success));
        let md = paired_md(&group(&rows));
        assert!(md.contains("| case2 | pas | 7 | 5 | 1 | 0.2188 |"), "{md}");
        assert!(md.contains("| all cases | pas | 7 | 5 | 1 | 0.2188 |"), "{md}");
        assert_eq!(paired_md(&group(&rows[..0])), "");
    }
}

#[cfg(test)]
mod left_out_tests {
    use super::*;
    use crate::sweep::{PlannerStats, RowContext};

    fn ctx(ep: u32, config: &str) -> RowContext {
        RowContext { episode: ep, config: config.into(), ..RowContext::test("case1", "mpcformer") }
    }

    #[test]
    fn errors_are_counted_apart_from_the_rates_and_configurations_are_never_pooled() {
        let mut r = crate::metrics::EpisodeRecorder::new(crate::metrics::MetricSettings::default());
        r.push(0.0, 0.1, None, 1, 0.0);
        let m = r.finish(crate::metrics::Outcome::Failure(crate::metrics::FailureReason::Timeout));
        let broken = PlannerStats {
            fallbacks: 450,
            ms_mean: 1.0,
            plans: 450,
            first_fallback: Some("planning step 1: model output NaN".into()),
            ..PlannerStats::default()
        };
        // Another case has its own fingerprint, as every case does: not a mixed run.
        let other_case = RowContext { case: "case2".into(), ..ctx(0, "cccc") };
        let rows = vec![
            EpisodeRow::planner_failed(&ctx(0, "aaaa"), &m, &broken, "fell back on every step"),
            EpisodeRow::error(&ctx(1, "aaaa"), "SUMO died"),
            EpisodeRow::ok(&ctx(2, "bbbb"), &m, &PlannerStats { plans: 10, ..PlannerStats::default() }),
            EpisodeRow::ok(&other_case, &m, &PlannerStats { plans: 10, ..PlannerStats::default() }),
        ];
        let g = group(&rows);
        assert_eq!(g.len(), 3, "two configurations of case1, two rows; one of case2");
        assert_eq!((g[0].stats.episodes, g[0].not_run, g[0].planner_failed), (0, 1, 1));
        assert_eq!(g[0].fallback_share(), 1.0);
        let csv = table9_csv(&g);
        assert!(csv.contains("case1,0.4,aggressive,mpcformer,0,,,,aaaa,1,1,1.0000,0.00,100.00,0.00,100.00"), "{csv}");
        assert!(csv.contains("case1,0.4,aggressive,mpcformer,1,0.00,100.00,0.00,bbbb,0,0,0.0000,0.00,79.35,0.00,79.35"), "{csv}");
        let md = table9_md(&g);
        assert!(md.contains("several configurations (case1/mpcformer: aaaa, bbbb)"), "{md}");
        assert!(md.contains("| case2 (v/c 0.4, aggressive) | mpcformer (1) |"), "case2 is not tagged: {md}");
        assert!(md.contains("| mpcformer [config aaaa] (0, 1 not run, 1 planner failed) |  |  |  | 100.0 |"), "{md}");
    }
}
