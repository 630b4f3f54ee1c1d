//! The v/c x aggressive-share matrix of a grid sweep (`mpcformer sweep --vc ... --aggressive-share
//! ...`): the groups whose rows carry an aggressive share, laid out by (v/c, share) per
//! planner. `matrix.csv` ([`MATRIX_COLUMNS`]), `matrix_diff.csv` ([`MATRIX_DIFF_COLUMNS`]),
//! `matrix.md` and the heatmaps of [`heatmaps`]: success, collision and mean ego speed per
//! planner, and the success difference of each pair of planners with McNemar's exact p on the
//! seeds both ran (the planners of a cell share its seeds).
//!
//! Rates carry their 95 % Wilson score interval, the mean ego speed its 95 % Student t
//! interval over the episodes. A (cell, planner) with rows of several configurations is never
//! pooled: `matrix.csv` has a line per configuration and the heatmaps mark the cell grey.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::plots::{HeatCell, Heatmap, Ramp};
use super::tables::{discordant, is_collision, is_success, num, rate_cell, Group};
use crate::metrics::significance::{mcnemar_exact, mean_interval95, MeanInterval, RateInterval};
use crate::metrics::Outcome;

/// The columns of `matrix.csv`: a line per (v/c, aggressive share, planner, configuration);
/// rates and their 95 % Wilson bounds in %, the mean ego speed and its 95 % t bounds in m/s.
pub const MATRIX_COLUMNS: &str = "vc,aggressive_share,planner,episodes,success_pct,success_lo,success_hi,collision_pct,collision_lo,collision_hi,avg_speed_mps,avg_speed_lo,avg_speed_hi,failure_pct,not_run,planner_failed,case,config";

/// The columns of `matrix_diff.csv`: a line per (v/c, aggressive share, pair of planners);
/// `pairs` the seeds both ran, `only_a` / `only_b` those only one of them completed,
/// `success_diff_pp` the success rate of A minus B's on those pairs (percentage points),
/// `mcnemar_p` McNemar's exact two-sided p.
pub const MATRIX_DIFF_COLUMNS: &str =
    "vc,aggressive_share,planner_a,planner_b,pairs,only_a,only_b,success_a_pct,success_b_pct,success_diff_pp,mcnemar_p";

/// The grid of a report: its axes, planners, and the groups of each (cell, planner).
#[derive(Debug)]
pub(crate) struct Matrix<'g> {
    /// v/c values, ascending.
    pub vcs: Vec<f64>,
    /// Aggressive shares, ascending.
    pub shares: Vec<f64>,
    /// `mpcformer` first (the reference of the comparisons, as in Table 9), then by name.
    pub planners: Vec<String>,
    /// (v/c index, share index, planner index) -> its groups (more than one: several configurations).
    cells: BTreeMap<(usize, usize, usize), Vec<&'g Group>>,
}

/// What a (cell, planner) of the matrix holds.
enum Slot<'g> {
    Missing,
    One(&'g Group),
    Several(usize),
}

impl<'g> Matrix<'g> {
    /// The matrix of the groups of grid cells (rows with an aggressive share); `None` when
    /// there are none.
    pub fn of(groups: &'g [Group]) -> Option<Self> {
        let grid: Vec<&Group> = groups.iter().filter(|g| g.aggressive_share.is_some()).collect();
        if grid.is_empty() {
            return None;
        }
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        };
        let vcs = sorted(grid.iter().map(|g| g.vc).collect());
        let shares = sorted(grid.iter().filter_map(|g| g.aggressive_share).collect());
        let mut planners: Vec<String> = grid.iter().map(|g| g.planner.clone()).collect();
        planners.sort_by_key(|p| (p != crate::model::MPCFORMER, p.clone()));
        planners.dedup();
        let mut cells: BTreeMap<(usize, usize, usize), Vec<&Group>> = BTreeMap::new();
        for g in grid {
            let at = |v: &[f64], x: f64| v.iter().position(|y| *y == x).expect("axis values come from the groups");
            let pi = planners.iter().position(|p| *p == g.planner).expect("planners come from the groups");
            cells.entry((at(&vcs, g.vc), at(&shares, g.aggressive_share.expect("grid group")), pi)).or_default().push(g);
        }
        Some(Self { vcs, shares, planners, cells })
    }

    fn slot(&self, vi: usize, si: usize, pi: usize) -> Slot<'g> {
        match self.cells.get(&(vi, si, pi)).map(Vec::as_slice) {
            None | Some([]) => Slot::Missing,
            Some([g]) => Slot::One(g),
            Some(gs) => Slot::Several(gs.len()),
        }
    }

    /// Every (v/c index, share index), v/c-major.
    fn positions(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.vcs.len()).flat_map(move |vi| (0..self.shares.len()).map(move |si| (vi, si)))
    }

    /// The pairs of planners compared: (a, b) for a before b in [`Self::planners`].
    fn pairs(&self) -> Vec<(usize, usize)> {
        let n = self.planners.len();
        (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect()
    }

    /// The paired success comparison of planners `a` and `b` in a cell; `None` unless both
    /// have exactly one group there.
    fn paired(&self, vi: usize, si: usize, a: usize, b: usize) -> Option<Paired> {
        match (self.slot(vi, si, a), self.slot(vi, si, b)) {
            (Slot::One(ga), Slot::One(gb)) => Some(Paired::of(ga, gb)),
            _ => None,
        }
    }
}

/// Two planners' successes on the seeds both ran.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Paired {
    pairs: u64,
    only_a: u64,
    only_b: u64,
    /// Success rates over the pairs (%; NaN without pairs).
    a_pct: f64,
    b_pct: f64,
    /// a_pct - b_pct (percentage points).
    diff_pp: f64,
    /// McNemar's exact two-sided p (1 without discordant pairs).
    p: f64,
}

impl Paired {
    fn of(a: &Group, b: &Group) -> Self {
        let (pairs, only_a, only_b) = discordant(a, b, is_success);
        let b_seeds: std::collections::BTreeSet<u64> = b.seeds.iter().copied().collect();
        let both_ran_a_succeeded = a.seeds.iter().zip(&a.episodes).filter(|(s, e)| b_seeds.contains(s) && is_success(&e.outcome)).count() as u64;
        let n = pairs as f64;
        let pct = |k: u64| if pairs == 0 { f64::NAN } else { 100.0 * k as f64 / n };
        let b_succeeded = both_ran_a_succeeded - only_a + only_b;
        Self {
            pairs,
            only_a,
            only_b,
            a_pct: pct(both_ran_a_succeeded),
            b_pct: pct(b_succeeded),
            diff_pp: pct(both_ran_a_succeeded) - pct(b_succeeded),
            p: mcnemar_exact(only_a, only_b),
        }
    }
}

/// The mean ego speed of a group's episodes with its 95 % interval (m/s).
fn speed(g: &Group) -> MeanInterval {
    let v: Vec<f64> = g.episodes.iter().map(|e| e.avg_speed_mps).filter(|x| x.is_finite()).collect();
    mean_interval95(&v)
}

/// A file-name-safe form of a planner name.
pub(crate) fn file_part(planner: &str) -> String {
    planner.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect()
}

/// A grid value as the tables write it (the shortest form that reads back the same).
fn value(x: f64) -> String {
    format!("{x}")
}

/// `matrix.csv` ([`MATRIX_COLUMNS`]).
pub(crate) fn matrix_csv(m: &Matrix) -> String {
    let mut s = format!("{MATRIX_COLUMNS}\n");
    for (vi, si) in m.positions() {
        for pi in 0..m.planners.len() {
            for g in m.cells.get(&(vi, si, pi)).into_iter().flatten() {
                let (succ, coll, sp) = (g.rate(is_success), g.rate(is_collision), speed(g));
                let pct = |r: RateInterval| [num(100.0 * r.rate, 2), num(100.0 * r.lo, 2), num(100.0 * r.hi, 2)].join(",");
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    value(m.vcs[vi]),
                    value(m.shares[si]),
                    g.planner,
                    g.stats.episodes,
                    pct(succ),
                    pct(coll),
                    num(sp.mean, 3),
                    num(sp.lo, 3),
                    num(sp.hi, 3),
                    num(g.stats.failure_pct, 2),
                    g.not_run,
                    g.planner_failed,
                    g.case,
                    g.config.as_deref().unwrap_or("unknown")
                );
            }
        }
    }
    s
}

/// `matrix_diff.csv` ([`MATRIX_DIFF_COLUMNS`]); only the header with fewer than two planners.
pub(crate) fn matrix_diff_csv(m: &Matrix) -> String {
    let mut s = format!("{MATRIX_DIFF_COLUMNS}\n");
    for (a, b) in m.pairs() {
        for (vi, si) in m.positions() {
            let Some(d) = m.paired(vi, si, a, b) else { continue };
            let p = if d.pairs > 0 { format!("{:.4}", d.p) } else { String::new() };
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{p}",
                value(m.vcs[vi]),
                value(m.shares[si]),
                m.planners[a],
                m.planners[b],
                d.pairs,
                d.only_a,
                d.only_b,
                num(d.a_pct, 2),
                num(d.b_pct, 2),
                num(d.diff_pp, 2)
            );
        }
    }
    s
}

/// The axes of every heatmap of `m`.
fn frame(m: &Matrix, title: String, colour_desc: &str, range: (f64, f64), ramp: Ramp, cells: Vec<HeatCell>) -> Heatmap {
    Heatmap {
        title,
        x_desc: "v/c (demand / capacity, dimensionless)".into(),
        y_desc: "aggressive share (fraction of drivers)".into(),
        x_labels: m.vcs.iter().map(|v| format!("{v:.2}")).collect(),
        y_labels: m.shares.iter().map(|a| format!("{a:.2}")).collect(),
        colour_desc: colour_desc.into(),
        range,
        ramp,
        cells,
    }
}

/// The text of a (cell, planner) without one group: nothing run, or several configurations.
fn no_value(slot: &Slot) -> Vec<String> {
    match slot {
        Slot::Several(k) => vec![format!("{k} configurations"), "see matrix.csv".into()],
        _ => vec!["not run".into()],
    }
}

/// A rate heatmap of planner `pi`: `kind` the outcome counted.
fn rate_heatmap(m: &Matrix, pi: usize, what: &str, kind: fn(&Outcome) -> bool, ramp: Ramp) -> Heatmap {
    let cells = m
        .positions()
        .map(|(vi, si)| {
            let slot = m.slot(vi, si, pi);
            let (value, lines) = match &slot {
                Slot::One(g) if g.stats.episodes > 0 => {
                    let r = g.rate(kind);
                    (
                        100.0 * r.rate,
                        vec![
                            format!("{:.1} %", 100.0 * r.rate),
                            format!("[{:.1}, {:.1}]", 100.0 * r.lo, 100.0 * r.hi),
                            format!("n = {}", g.stats.episodes),
                        ],
                    )
                }
                Slot::One(g) => (f64::NAN, vec!["n = 0".into(), format!("{} errors", g.errors)]),
                _ => (f64::NAN, no_value(&slot)),
            };
            HeatCell { x: vi, y: si, value, lines }
        })
        .collect();
    let title = format!("{what} of {} (%, 95 % Wilson interval)", m.planners[pi]);
    frame(m, title, &format!("{what} (%)"), (0.0, 100.0), ramp, cells)
}

/// The mean ego speed heatmap of planner `pi`.
fn speed_heatmap(m: &Matrix, pi: usize) -> Heatmap {
    let mut seen = Vec::new();
    let cells = m
        .positions()
        .map(|(vi, si)| {
            let slot = m.slot(vi, si, pi);
            let (value, lines) = match &slot {
                Slot::One(g) if speed(g).mean.is_finite() => {
                    let sp = speed(g);
                    seen.push(sp.mean);
                    let interval = if sp.lo.is_finite() { format!("[{:.1}, {:.1}]", sp.lo, sp.hi) } else { "[no interval]".into() };
                    (sp.mean, vec![format!("{:.1} m/s", sp.mean), interval, format!("n = {}", g.stats.episodes)])
                }
                Slot::One(g) => (f64::NAN, vec!["n = 0".into(), format!("{} errors", g.errors)]),
                _ => (f64::NAN, no_value(&slot)),
            };
            HeatCell { x: vi, y: si, value, lines }
        })
        .collect();
    let lo = seen.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = seen.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let range = if lo.is_finite() { (lo.floor(), hi.ceil().max(lo.floor() + 1.0)) } else { (0.0, 1.0) };
    let title = format!("Mean ego speed of {} (m/s, 95 % t interval)", m.planners[pi]);
    frame(m, title, "mean ego speed (m/s)", range, Ramp::Sequential, cells)
}

/// The success difference heatmap of planners `a` - `b` on shared seeds, with McNemar's p.
fn diff_heatmap(m: &Matrix, a: usize, b: usize) -> Heatmap {
    let cells = m
        .positions()
        .map(|(vi, si)| {
            let (value, lines) = match m.paired(vi, si, a, b) {
                Some(d) if d.pairs > 0 => (d.diff_pp, vec![format!("{:+.1} pp", d.diff_pp), format!("p = {:.3}", d.p), format!("{} pairs", d.pairs)]),
                Some(_) => (f64::NAN, vec!["no shared seeds".into()]),
                None => {
                    let (sa, sb) = (m.slot(vi, si, a), m.slot(vi, si, b));
                    let several = matches!(sa, Slot::Several(_)) || matches!(sb, Slot::Several(_));
                    (f64::NAN, if several { vec!["several configurations".into(), "see matrix.csv".into()] } else { vec!["not run".into()] })
                }
            };
            HeatCell { x: vi, y: si, value, lines }
        })
        .collect();
    let (pa, pb) = (&m.planners[a], &m.planners[b]);
    let title = format!("Success of {pa} minus {pb} (pp, same seeds; McNemar's exact p)");
    frame(m, title, &format!("success {pa} - {pb} (pp)"), (-100.0, 100.0), Ramp::Diverging, cells)
}

/// Every heatmap of the matrix with its file name: `matrix_success_<planner>.png`,
/// `matrix_collision_<planner>.png`, `matrix_speed_<planner>.png` per planner and
/// `matrix_diff_success_<a>_vs_<b>.png` per pair.
pub(crate) fn heatmaps(m: &Matrix) -> Vec<(String, Heatmap)> {
    let mut out = Vec::new();
    for (pi, p) in m.planners.iter().enumerate() {
        let p = file_part(p);
        out.push((format!("matrix_success_{p}.png"), rate_heatmap(m, pi, "Success", is_success, Ramp::HighGood)));
        out.push((format!("matrix_collision_{p}.png"), rate_heatmap(m, pi, "Collision", is_collision, Ramp::HighBad)));
        out.push((format!("matrix_speed_{p}.png"), speed_heatmap(m, pi)));
    }
    for (a, b) in m.pairs() {
        let name = format!("matrix_diff_success_{}_vs_{}.png", file_part(&m.planners[a]), file_part(&m.planners[b]));
        out.push((name, diff_heatmap(m, a, b)));
    }
    out
}

/// Table 8's cases as grid cells (name, v/c, aggressive share): case1-3 are aggressive drivers
/// only at v/c 0.4 / 0.6 / 0.8, case4-6 normal drivers only.
const TABLE8_CELLS: [(&str, f64, f64); 6] =
    [("case1", 0.4, 1.0), ("case2", 0.6, 1.0), ("case3", 0.8, 1.0), ("case4", 0.4, 0.0), ("case5", 0.6, 0.0), ("case6", 0.8, 0.0)];

/// One Markdown table of the matrix for planner `pi`: rows the shares (highest first, as in the
/// heatmaps), columns the v/c values, `cell` the text of one group.
fn md_table(m: &Matrix, pi: usize, cell: impl Fn(&Group) -> String) -> String {
    let mut s = format!(
        "| aggressive share \\ v/c | {} |\n|---|{}\n",
        m.vcs.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(" | "),
        "---|".repeat(m.vcs.len())
    );
    for si in (0..m.shares.len()).rev() {
        let cells: Vec<String> = (0..m.vcs.len())
            .map(|vi| match m.slot(vi, si, pi) {
                Slot::One(g) => cell(g),
                Slot::Several(k) => format!("{k} configurations"),
                Slot::Missing => "-".into(),
            })
            .collect();
        let _ = writeln!(s, "| {:.2} | {} |", m.shares[si], cells.join(" | "));
    }
    s
}

/// `matrix.md`: the matrix as tables per planner (success, collision, speed), the paired
/// differences, where Table 8's cases lie in the grid, and what is not reported.
pub(crate) fn matrix_md(m: &Matrix) -> String {
    let mut s = String::from("# v/c x aggressive share matrix\n\n");
    let _ = writeln!(
        s,
        "{} v/c values x {} aggressive shares, planners {}. A cell (v/c, a) is the world's demand scaled to that v/c with a share a of `aggressive` drivers and 1 - a of `normal` ones; its planners share its seeds. Rates in %, with their 95 % Wilson score interval in brackets and the episodes they rest on; the mean ego speed in m/s with its 95 % Student t interval. Heatmaps: `matrix_success_<planner>.png`, `matrix_collision_<planner>.png`, `matrix_speed_<planner>.png`, `matrix_diff_success_<a>_vs_<b>.png`; numbers in `matrix.csv` and `matrix_diff.csv`.\n",
        m.vcs.len(),
        m.shares.len(),
        m.planners.join(", ")
    );
    s.push_str("Traffic met by the ego (traffic speed and density around it) is not reported: the rows of `episodes.jsonl` have no such field yet, so there is no traffic heatmap.\n\n");
    let in_grid: Vec<String> = TABLE8_CELLS
        .iter()
        .filter(|(_, vc, a)| m.vcs.contains(vc) && m.shares.contains(a))
        .map(|(case, vc, a)| format!("{case} = cell ({vc}, {a})"))
        .collect();
    if !in_grid.is_empty() {
        let _ = writeln!(s, "Table 8's cases in this grid (the same v/c and driver mix, other seeds): {}.\n", in_grid.join(", "));
    }
    for (pi, p) in m.planners.iter().enumerate() {
        let _ = writeln!(s, "## {p}\n\nSuccess (%):\n\n{}", md_table(m, pi, |g| format!("{} ({})", rate_cell(g.rate(is_success)), g.stats.episodes)));
        let _ = writeln!(s, "Collision (%):\n\n{}", md_table(m, pi, |g| rate_cell(g.rate(is_collision))));
        let _ = writeln!(
            s,
            "Mean ego speed (m/s):\n\n{}",
            md_table(m, pi, |g| {
                let sp = speed(g);
                if sp.lo.is_finite() {
                    format!("{} [{}, {}]", num(sp.mean, 1), num(sp.lo, 1), num(sp.hi, 1))
                } else {
                    num(sp.mean, 1)
                }
            })
        );
    }
    for (a, b) in m.pairs() {
        let (pa, pb) = (&m.planners[a], &m.planners[b]);
        let _ = writeln!(
            s,
            "## Success of {pa} minus {pb}\n\nOn the seeds both ran: the difference in percentage points and McNemar's exact two-sided p (bold below 0.05).\n\n| aggressive share \\ v/c | {} |\n|---|{}",
            m.vcs.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>().join(" | "),
            "---|".repeat(m.vcs.len())
        );
        for si in (0..m.shares.len()).rev() {
            let cells: Vec<String> = (0..m.vcs.len())
                .map(|vi| match m.paired(vi, si, a, b) {
                    Some(d) if d.pairs > 0 => {
                        let p_text = if d.p < 0.05 { format!("**p {:.3}**", d.p) } else { format!("p {:.3}", d.p) };
                        format!("{:+.1} ({p_text}, {} pairs)", d.diff_pp, d.pairs)
                    }
                    _ => "-".into(),
                })
                .collect();
            let _ = writeln!(s, "| {:.2} | {} |", m.shares[si], cells.join(" | "));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{recorder::steady_episode, FailureReason};
    use crate::report::tables::group;
    use crate::sweep::{EpisodeRow, PlannerStats, RowContext};

    /// A row of grid cell (vc, a) for `planner`, seed `seed`, at `speed` m/s.
    fn row(vc: f64, a: f64, planner: &str, seed: u64, outcome: Outcome, speed: f64) -> EpisodeRow {
        let cell = crate::traffic::GridCell { vc, aggressive_share: a };
        let ctx = RowContext {
            case: cell.name(),
            vc,
            style: "mixed".into(),
            aggressive_share: Some(a),
            episode: seed as u32,
            seed,
            config: format!("cfg-{planner}"),
            ..RowContext::test("x", planner)
        };
        EpisodeRow::ok(&ctx, &steady_episode(speed, 30, outcome), &PlannerStats { plans: 10, ..PlannerStats::default() })
    }

    fn two_by_two() -> Vec<EpisodeRow> {
        let missed = Outcome::Failure(FailureReason::MissedExit);
        let mut rows = Vec::new();
        for (vc, a) in [(0.4, 0.0), (0.4, 1.0), (0.8, 0.0), (0.8, 1.0)] {
            for seed in 0..4 {
                // mpcformer succeeds on every seed; pas on seeds 0 and 1 only, and collides on
                // seed 3 at v/c 0.8.
                rows.push(row(vc, a, "mpcformer", seed, Outcome::Success, 15.0 + seed as f64));
                let pas = if seed < 2 {
                    Outcome::Success
                } else if vc == 0.8 && seed == 3 {
                    Outcome::Collision
                } else {
                    missed
                };
                rows.push(row(vc, a, "pas", seed, pas, 12.0));
            }
        }
        rows
    }

    #[test]
    fn named_cases_make_no_matrix() {
        let rows = vec![EpisodeRow::ok(&RowContext::test("case1", "pas"), &steady_episode(10.0, 30, Outcome::Success), &PlannerStats::default())];
        assert!(Matrix::of(&group(&rows)).is_none());
    }

    #[test]
    fn the_matrix_csv_has_a_line_per_cell_and_planner_with_intervals() {
        let groups = group(&two_by_two());
        let m = Matrix::of(&groups).unwrap();
        assert_eq!(
            (m.vcs.clone(), m.shares.clone(), m.planners.clone()),
            (vec![0.4, 0.8], vec![0.0, 1.0], vec!["mpcformer".to_string(), "pas".to_string()])
        );
        let csv = matrix_csv(&m);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], MATRIX_COLUMNS);
        assert_eq!(lines.len(), 1 + 4 * 2);
        // Speeds 15, 16, 17, 18: mean 16.5, sd 1.29099, t975(3) = 3.1824.
        assert_eq!(lines[1], "0.4,0,mpcformer,4,100.00,51.01,100.00,0.00,0.00,48.99,16.500,14.446,18.554,0.00,0,0,vc0.40_agg0.00,cfg-mpcformer");
        assert_eq!(lines[2], "0.4,0,pas,4,50.00,15.00,85.00,0.00,0.00,48.99,12.000,12.000,12.000,50.00,0,0,vc0.40_agg0.00,cfg-pas");
        assert_eq!(lines[8], "0.8,1,pas,4,50.00,15.00,85.00,25.00,4.56,69.94,12.000,12.000,12.000,25.00,0,0,vc0.80_agg1.00,cfg-pas");
        let diff = matrix_diff_csv(&m);
        let lines: Vec<&str> = diff.lines().collect();
        assert_eq!(lines[0], MATRIX_DIFF_COLUMNS);
        // 2 seeds only mpcformer completed, none only pas: p = 2 x (1/2)^2 = 0.5.
        assert_eq!(lines[1], "0.4,0,mpcformer,pas,4,2,0,100.00,50.00,50.00,0.5000");
        assert_eq!(lines.len(), 5);
    }

    #[test]
    fn heatmaps_carry_every_cells_value_interval_and_count() {
        let groups = group(&two_by_two());
        let m = Matrix::of(&groups).unwrap();
        let maps = heatmaps(&m);
        let names: Vec<&str> = maps.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "matrix_success_mpcformer.png",
                "matrix_collision_mpcformer.png",
                "matrix_speed_mpcformer.png",
                "matrix_success_pas.png",
                "matrix_collision_pas.png",
                "matrix_speed_pas.png",
                "matrix_diff_success_mpcformer_vs_pas.png"
            ]
        );
        let success_pas = &maps[3].1;
        assert_eq!(success_pas.cells.len(), 4);
        assert_eq!(success_pas.cells[0], HeatCell { x: 0, y: 0, value: 50.0, lines: vec!["50.0 %".into(), "[15.0, 85.0]".into(), "n = 4".into()] });
        assert_eq!(
            (success_pas.x_labels.clone(), success_pas.y_labels.clone()),
            (vec!["0.40".to_string(), "0.80".into()], vec!["0.00".to_string(), "1.00".into()])
        );
        assert!(success_pas.x_desc.contains("v/c") && success_pas.y_desc.contains("aggressive share") && success_pas.colour_desc.contains('%'));
        let diff = &maps[6].1;
        assert_eq!(diff.cells[3].lines, vec!["+50.0 pp".to_string(), "p = 0.500".into(), "4 pairs".into()]);
        assert_eq!(diff.range, (-100.0, 100.0));
        assert_eq!(maps[2].1.range, (16.0, 17.0), "the speed scale spans the cells' means (16.5 in each), at least 1 m/s");
    }

    #[test]
    fn several_configurations_of_a_cell_are_not_pooled() {
        let mut rows = two_by_two();
        let mut other = row(0.4, 0.0, "pas", 9, Outcome::Success, 12.0);
        other.config = Some("cfg-other".into());
        rows.push(other);
        let groups = group(&rows);
        let m = Matrix::of(&groups).unwrap();
        assert_eq!(matrix_csv(&m).lines().filter(|l| l.starts_with("0.4,0,pas,")).count(), 2);
        let maps = heatmaps(&m);
        let success_pas = &maps[3].1;
        assert!(success_pas.cells[0].value.is_nan() && success_pas.cells[0].lines[0] == "2 configurations");
        assert_eq!(maps[6].1.cells[0].lines[0], "several configurations");
        let md = matrix_md(&m);
        assert!(md.contains("2 configurations") && md.contains("no such field yet"), "{md}");
    }

    #[test]
    fn the_markdown_places_table_8s_cases_in_the_grid() {
        let groups = group(&two_by_two());
        let md = matrix_md(&Matrix::of(&groups).unwrap());
        assert!(md.contains("Table 8's cases in this grid (the same v/c and driver mix, other seeds): case1 = cell (0.4, 1), case3 = cell (0.8, 1), case4 = cell (0.4, 0), case6 = cell (0.8, 0)."), "{md}");
        assert!(md.contains("| 1.00 | 50.0 [15.0, 85.0] (4) | 50.0 [15.0, 85.0] (4) |"), "{md}");
        assert!(md.contains("| 0.00 | +50.0 (p 0.500, 4 pairs) | +50.0 (p 0.500, 4 pairs) |"), "{md}");
    }
}
