//! The numbers the MPCFormer paper reports for its closed-loop results (Section III.B), in one
//! place, and the same measures computed on a sweep for the side-by-side in `metrics.md`.
//!
//! Per case and planner the paper gives Table 9 (success / failure / collision %) and, in the
//! text of III.B.8, the Fig. 14 headways. Figures 12, 13 and 16 are given only as comparisons
//! of MPCFormer against the two baselines (seconds saved, percent faster, percent shorter), and
//! Fig. 15 only in words; [`against_paper_md`] computes those comparisons on our rows the same
//! way, so they can be read side by side. The paper's planner names map to ours: PAS = `pas`,
//! NS = `ns` (PPO), the proposed planner = `mpcformer`.

use std::fmt::Write as _;

use super::tables::Group;
use crate::metrics::stats;
use crate::model::MPCFORMER;
use crate::planner::ns::NS;
use crate::planner::pas::PAS;

/// Row of a planner in the paper's per-case figures: PAS, NS, MPCFormer.
fn planner_index(planner: &str) -> Option<usize> {
    match planner {
        PAS => Some(0),
        NS | "ppo" => Some(1),
        MPCFORMER => Some(2),
        _ => None,
    }
}

/// Index of `caseN` (case1..case6).
fn case_index(case: &str) -> Option<usize> {
    let k: usize = case.strip_prefix("case")?.parse().ok()?;
    (1..=6).contains(&k).then(|| k - 1)
}

/// The paper's Table 9: (success, failure, collision) in % of 100 runs, by case and planner.
pub fn table9(case: &str, planner: &str) -> Option<(u32, u32, u32)> {
    const T: [[(u32, u32, u32); 3]; 6] = [
        [(39, 44, 17), (72, 9, 19), (96, 4, 0)],
        [(31, 46, 23), (69, 9, 22), (94, 6, 0)],
        [(29, 49, 22), (56, 12, 32), (90, 8, 2)],
        [(49, 38, 13), (82, 6, 12), (99, 1, 0)],
        [(49, 35, 16), (76, 8, 16), (95, 5, 0)],
        [(39, 46, 15), (71, 10, 19), (94, 5, 1)],
    ];
    Some(T[case_index(case)?][planner_index(planner)?])
}

/// The paper's Fig. 14 (actual safety: mean time headway under the safety threshold, s, in
/// collision-free runs), from the text of Section III.B.8, which lists them per case in the
/// order (proposed, NS, PAS).
pub(crate) fn fig14_headway_s(case: &str, planner: &str) -> Option<f64> {
    // (proposed, NS, PAS) as in the text.
    const T: [(f64, f64, f64); 6] =
        [(0.39, 0.30, 0.34), (0.25, 0.22, 0.31), (0.34, 0.20, 0.42), (0.43, 0.20, 0.43), (0.34, 0.27, 0.44), (0.43, 0.15, 0.31)];
    let (mpc, ns, pas) = T[case_index(case)?];
    Some([pas, ns, mpc][planner_index(planner)?])
}

/// A comparison of MPCFormer against one baseline over the cases both were run on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Comparison {
    /// Cases compared.
    pub cases: usize,
    /// Mean over those cases.
    pub mean: f64,
    /// Largest over those cases.
    pub max: f64,
}

/// A measure of MPCFormer's group against another planner's group of the same case.
type PerCase = fn(&Group, &Group) -> f64;

/// `per_case(mpcformer_group, other_group)` over every case where both planners have a finite
/// value; `None` when there is no such case.
fn compare(groups: &[Group], other: &str, per_case: impl Fn(&Group, &Group) -> f64) -> Option<Comparison> {
    let values: Vec<f64> = groups
        .iter()
        .filter(|g| g.planner == MPCFORMER)
        .filter_map(|m| {
            let o = groups.iter().find(|o| o.planner == other && o.case == m.case && o.config.is_some() == m.config.is_some())?;
            Some(per_case(m, o)).filter(|v| v.is_finite())
        })
        .collect();
    (!values.is_empty()).then(|| Comparison {
        cases: values.len(),
        mean: stats::mean(&values),
        max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// Seconds of off-ramp duration MPCFormer saves over `other` (Fig. 12), per case.
fn duration_saved_s(m: &Group, o: &Group) -> f64 {
    o.stats.mean_offramp_duration_s - m.stats.mean_offramp_duration_s
}

/// Percent higher average speed of MPCFormer than `other` (Fig. 13), per case.
fn speed_gain_pct(m: &Group, o: &Group) -> f64 {
    100.0 * (m.stats.mean_avg_speed_mps / o.stats.mean_avg_speed_mps - 1.0)
}

/// Percent of `other`'s mean lane-change distance that MPCFormer saves (Fig. 16), per case.
fn lane_change_saving_pct(m: &Group, o: &Group) -> f64 {
    100.0 * (1.0 - stats::mean(&m.stats.lane_change_distances_m) / stats::mean(&o.stats.lane_change_distances_m))
}

/// 1 where MPCFormer's headway power at or above 1 Hz is below `other`'s (Fig. 15), else 0.
fn calmer(m: &Group, o: &Group) -> f64 {
    let (a, b) = (m.stats.mean_headway_power_above_cutoff, o.stats.mean_headway_power_above_cutoff);
    if a.is_finite() && b.is_finite() {
        f64::from(u8::from(a < b))
    } else {
        f64::NAN
    }
}

/// The "against the paper" section of `metrics.md`: each comparison the paper states for
/// Figs. 12, 13, 15 and 16, the paper's value and ours (mean and largest over the cases run
/// with both planners), and Fig. 14 per case beside the paper's headways.
pub(crate) fn against_paper_md(groups: &[Group]) -> String {
    let mut s = String::from("\n## Against the paper (Figs. 12-16)\n\n");
    s.push_str("The paper states Figs. 12, 13, 15 and 16 only as comparisons of MPCFormer with the baselines; the same comparisons on these rows, per case and then averaged over the cases that ran both planners (`-`: a planner missing). Ours rest on the episodes of each row (see the episode counts above); the paper's on 100 runs per case.\n\n");
    s.push_str("| figure | measure (MPCFormer against) | paper | ours: mean over cases | ours: largest | cases |\n|---|---|---|---|---|---|\n");
    let claims: [(&str, &str, &str, &str, PerCase, usize); 7] = [
        ("Fig. 12", "off-ramp duration saved (s) vs NS", NS, "9.15 (up to 11.23)", duration_saved_s, 2),
        ("Fig. 12", "off-ramp duration saved (s) vs PAS", PAS, "9.19 (up to 14.62)", duration_saved_s, 2),
        ("Fig. 13", "average speed higher (%) vs NS", NS, "15.75", speed_gain_pct, 2),
        ("Fig. 13", "average speed higher (%) vs PAS", PAS, "15.23", speed_gain_pct, 2),
        ("Fig. 15", "share of cases with less headway power >= 1 Hz vs NS", NS, "1 (every case)", calmer, 2),
        ("Fig. 15", "share of cases with less headway power >= 1 Hz vs PAS", PAS, "1 (every case)", calmer, 2),
        ("Fig. 16", "lane-change distance saved (%) vs PAS", PAS, "49.01", lane_change_saving_pct, 1),
    ];
    for (figure, measure, other, paper, f, digits) in claims {
        match compare(groups, other, f) {
            Some(c) => {
                let _ = writeln!(s, "| {figure} | {measure} | {paper} | {:.*} | {:.*} | {} |", digits, c.mean, digits, c.max, c.cases);
            }
            None => {
                let _ = writeln!(s, "| {figure} | {measure} | {paper} | - | - | 0 |");
            }
        }
    }
    s.push_str("\nFig. 14, actual safety (mean time headway under 1 s in collision-free episodes, s), ours against the paper's per case:\n\n| case | planner | ours | paper |\n|---|---|---|---|\n");
    for g in groups {
        if let Some(p) = fig14_headway_s(&g.case, &g.planner) {
            let ours = g.stats.mean_actual_safety_headway_s;
            let ours = if ours.is_finite() { format!("{ours:.2}") } else { "-".into() };
            let _ = writeln!(s, "| {} | {} | {ours} | {p:.2} |", g.case, g.planner);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{recorder::steady_episode, Outcome};
    use crate::sweep::{EpisodeRow, PlannerStats, RowContext};

    /// An ok row of `planner` on `case` driving at `speed` m/s.
    fn row(case: &str, planner: &str, speed: f64) -> EpisodeRow {
        let stats = PlannerStats { ms_mean: 2.0, plans: 4, ..PlannerStats::default() };
        EpisodeRow::ok(&RowContext::test(case, planner), &steady_episode(speed, 30, Outcome::Success), &stats)
    }

    #[test]
    fn the_comparisons_are_computed_per_case_and_averaged() {
        // MPCFormer 20 % faster than PAS in case1, 10 % in case2; no NS rows.
        let rows = vec![row("case1", MPCFORMER, 12.0), row("case1", PAS, 10.0), row("case2", MPCFORMER, 11.0), row("case2", PAS, 10.0)];
        let groups = super::super::tables::group(&rows);
        let c = compare(&groups, PAS, speed_gain_pct).unwrap();
        assert_eq!(c.cases, 2);
        assert!((c.mean - 15.0).abs() < 1e-9 && (c.max - 20.0).abs() < 1e-9, "{c:?}");
        assert_eq!(compare(&groups, NS, speed_gain_pct), None);
        let md = against_paper_md(&groups);
        assert!(md.contains("| Fig. 13 | average speed higher (%) vs PAS | 15.23 | 15.00 | 20.00 | 2 |"), "{md}");
        assert!(md.contains("| Fig. 13 | average speed higher (%) vs NS | 15.75 | - | - | 0 |"), "{md}");
        assert!(md.contains("| case2 | pas |"), "Fig. 14 rows per case: {md}");
    }

    #[test]
    fn the_papers_figures_are_found_by_case_and_planner() {
        assert_eq!(table9("case3", MPCFORMER), Some((90, 8, 2)));
        assert_eq!(table9("case1", PAS), Some((39, 44, 17)));
        assert_eq!(table9("case6", NS), Some((71, 10, 19)));
        assert_eq!(table9("case7", PAS), None);
        assert_eq!(table9("case1", "mpcformer-physics"), None);
        // Text order (proposed, NS, PAS): "Case2 (0.25, 0.22, 0.31)", PAS best there.
        assert_eq!(fig14_headway_s("case2", PAS), Some(0.31));
        assert_eq!(fig14_headway_s("case2", MPCFORMER), Some(0.25));
        assert_eq!(fig14_headway_s("case6", NS), Some(0.15));
    }
}
