//! The paper's closed-loop comparisons ([`super::paper::CLAIMS`], Fig. 14's headways) computed
//! on a sweep's groups, for the "Against the paper" section of `metrics.md`.

use std::fmt::Write as _;

use super::paper::{fig14_headway_s, ClaimKind, CLAIMS};
use super::tables::Group;
use crate::metrics::stats;
use crate::model::MPCFORMER;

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

/// The per-case measure of a claim.
fn per_case(kind: ClaimKind) -> PerCase {
    match kind {
        ClaimKind::DurationSaved => duration_saved_s,
        ClaimKind::SpeedGain => speed_gain_pct,
        ClaimKind::Calmer => calmer,
        ClaimKind::LaneChangeSaving => lane_change_saving_pct,
    }
}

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
    for c in CLAIMS {
        let (figure, measure, other, paper, digits) = (c.figure, c.measure, c.against, c.paper, c.digits);
        match compare(groups, other, per_case(c.kind)) {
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
    use crate::planner::{ns::NS, pas::PAS};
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
        let groups = crate::report::tables::group(&rows);
        let c = compare(&groups, PAS, speed_gain_pct).unwrap();
        assert_eq!(c.cases, 2);
        assert!((c.mean - 15.0).abs() < 1e-9 && (c.max - 20.0).abs() < 1e-9, "{c:?}");
        assert_eq!(compare(&groups, NS, speed_gain_pct), None);
        let md = against_paper_md(&groups);
        assert!(md.contains("| Fig. 13 | average speed higher (%) vs PAS | 15.23 | 15.00 | 20.00 | 2 |"), "{md}");
        assert!(md.contains("| Fig. 13 | average speed higher (%) vs NS | 15.75 | - | - | 0 |"), "{md}");
        assert!(md.contains("| case2 | pas |"), "Fig. 14 rows per case: {md}");
    }
}
