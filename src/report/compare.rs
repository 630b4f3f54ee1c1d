//! `mpcformer report DIR --compare OTHER`: two runs side by side, so that a user sees what a
//! change did. For each (case, planner) both runs hold, the success and collision rates of
//! both with their 95 % Wilson intervals, the difference in points, and whether it is beyond
//! chance: McNemar's exact test when both runs ran the same seeds (paired episodes), Fisher's
//! exact test otherwise (independent samples). Mean planning time and mean ego speed beside, as
//! plain numbers. A (case, planner) with rows of several configurations in one run is not
//! compared (it is named instead): compare one configuration at a time.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use super::tables::Group;
use crate::metrics::significance::{fisher_exact, mcnemar_exact, wilson, RateInterval, Z95};
use crate::metrics::Outcome;

/// p below which a difference is marked as significant.
pub(crate) const ALPHA: f64 = 0.05;

/// How two groups' rates were compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Test {
    /// McNemar's exact test over the seeds both ran (the seed sets are equal).
    McNemar,
    /// Fisher's exact test on the two samples as independent.
    Fisher,
}

impl Test {
    fn name(self) -> &'static str {
        match self {
            Test::McNemar => "McNemar (paired seeds)",
            Test::Fisher => "Fisher (independent)",
        }
    }
}

/// One rate of both runs and its test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RateDiff {
    pub a: RateInterval,
    pub b: RateInterval,
    /// b - a (percentage points).
    pub diff_pp: f64,
    pub p: f64,
}

/// One (case, planner) of both runs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Row {
    pub case: String,
    pub planner: String,
    pub episodes: (usize, usize),
    pub test: Test,
    pub success: RateDiff,
    pub collision: RateDiff,
    pub plan_ms: (f64, f64),
    pub speed_mps: (f64, f64),
}

/// The comparison of run A (`a`) with run B (`b`): rows for every (case, planner) in both, and
/// the keys left out because a run holds several configurations for them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Comparison {
    pub rows: Vec<Row>,
    pub ambiguous: Vec<(String, String)>,
    pub only_a: Vec<(String, String)>,
    pub only_b: Vec<(String, String)>,
}

fn by_key(groups: &[Group]) -> BTreeMap<(String, String), Vec<&Group>> {
    let mut m: BTreeMap<(String, String), Vec<&Group>> = BTreeMap::new();
    for g in groups {
        m.entry((g.case.clone(), g.planner.clone())).or_default().push(g);
    }
    m
}

fn rate_diff(a: &Group, b: &Group, test: Test, kind: fn(&Outcome) -> bool) -> RateDiff {
    let count = |g: &Group| g.episodes.iter().filter(|m| kind(&m.outcome)).count() as u64;
    let (ka, kb) = (count(a), count(b));
    let (na, nb) = (a.episodes.len() as u64, b.episodes.len() as u64);
    let (ra, rb) = (wilson(ka, na, Z95), wilson(kb, nb, Z95));
    let p = match test {
        Test::McNemar => {
            let (_, only_a, only_b) = super::tables::discordant(a, b, kind);
            mcnemar_exact(only_a, only_b)
        }
        Test::Fisher => fisher_exact(ka, na - ka, kb, nb - kb),
    };
    RateDiff { a: ra, b: rb, diff_pp: 100.0 * (rb.rate - ra.rate), p }
}

/// Compares run A's groups with run B's.
pub(crate) fn compare(a: &[Group], b: &[Group]) -> Comparison {
    let (ka, kb) = (by_key(a), by_key(b));
    let mut out = Comparison { rows: Vec::new(), ambiguous: Vec::new(), only_a: Vec::new(), only_b: Vec::new() };
    for (key, ga) in &ka {
        let Some(gb) = kb.get(key) else {
            out.only_a.push(key.clone());
            continue;
        };
        if ga.len() > 1 || gb.len() > 1 {
            out.ambiguous.push(key.clone());
            continue;
        }
        let (ga, gb) = (ga[0], gb[0]);
        let seeds = |g: &Group| g.seeds.iter().copied().collect::<BTreeSet<u64>>();
        let test = if !ga.seeds.is_empty() && seeds(ga) == seeds(gb) && ga.seeds.len() == gb.seeds.len() { Test::McNemar } else { Test::Fisher };
        out.rows.push(Row {
            case: key.0.clone(),
            planner: key.1.clone(),
            episodes: (ga.episodes.len(), gb.episodes.len()),
            test,
            success: rate_diff(ga, gb, test, |o| *o == Outcome::Success),
            collision: rate_diff(ga, gb, test, |o| *o == Outcome::Collision),
            plan_ms: (ga.planner_ms_mean, gb.planner_ms_mean),
            speed_mps: (ga.stats.mean_avg_speed_mps, gb.stats.mean_avg_speed_mps),
        });
    }
    out.only_b = kb.keys().filter(|k| !ka.contains_key(*k)).cloned().collect();
    out
}

fn pct(r: RateInterval) -> String {
    if r.rate.is_nan() {
        return String::new();
    }
    format!("{:.1} [{:.1}, {:.1}]", 100.0 * r.rate, 100.0 * r.lo, 100.0 * r.hi)
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        String::new()
    }
}

fn p_cell(p: f64) -> String {
    if p < ALPHA {
        format!("**{p:.4}**")
    } else {
        format!("{p:.4}")
    }
}

/// The comparison as Markdown; `a` and `b` name the runs (their directories).
pub(crate) fn compare_md(c: &Comparison, a: &str, b: &str) -> String {
    let mut s = format!("# Comparison of two runs\n\n- A: `{a}`\n- B: `{b}`\n\n");
    let _ = writeln!(
        s,
        "Rates (%) with their 95 % Wilson interval; difference B - A in points; p two-sided, bold below {ALPHA}: McNemar's exact test when both runs ran the same seeds, Fisher's exact test otherwise.\n"
    );
    s.push_str("| Case | Planner | Episodes A / B | Success A | Success B | Diff (pp) | p | Collision A | Collision B | Diff (pp) | p | Test | Plan ms A / B | Speed m/s A / B |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &c.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} / {} | {} | {} | {:+.1} | {} | {} | {} | {:+.1} | {} | {} | {} / {} | {} / {} |",
            r.case,
            r.planner,
            r.episodes.0,
            r.episodes.1,
            pct(r.success.a),
            pct(r.success.b),
            r.success.diff_pp,
            p_cell(r.success.p),
            pct(r.collision.a),
            pct(r.collision.b),
            r.collision.diff_pp,
            p_cell(r.collision.p),
            r.test.name(),
            num(r.plan_ms.0, 2),
            num(r.plan_ms.1, 2),
            num(r.speed_mps.0, 2),
            num(r.speed_mps.1, 2),
        );
    }
    let list = |v: &[(String, String)]| v.iter().map(|(c, p)| format!("{c}/{p}")).collect::<Vec<_>>().join(", ");
    if !c.ambiguous.is_empty() {
        let _ = writeln!(
            s,
            "\nNot compared (a run holds rows of several configurations for them; compare one configuration at a time): {}.",
            list(&c.ambiguous)
        );
    }
    if !c.only_a.is_empty() {
        let _ = writeln!(s, "\nOnly in A: {}.", list(&c.only_a));
    }
    if !c.only_b.is_empty() {
        let _ = writeln!(s, "\nOnly in B: {}.", list(&c.only_b));
    }
    s
}

/// The columns of `compare.csv`.
pub(crate) const COMPARE_COLUMNS: &str = "case,planner,episodes_a,episodes_b,test,success_a_pct,success_b_pct,success_diff_pp,success_p,collision_a_pct,collision_b_pct,collision_diff_pp,collision_p,plan_ms_a,plan_ms_b,speed_mps_a,speed_mps_b";

/// The comparison as CSV ([`COMPARE_COLUMNS`]; test `mcnemar` or `fisher`).
pub(crate) fn compare_csv(c: &Comparison) -> String {
    let mut s = format!("{COMPARE_COLUMNS}\n");
    for r in &c.rows {
        let test = match r.test {
            Test::McNemar => "mcnemar",
            Test::Fisher => "fisher",
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{test},{},{},{:.2},{:.6},{},{},{:.2},{:.6},{},{},{},{}",
            r.case,
            r.planner,
            r.episodes.0,
            r.episodes.1,
            num(100.0 * r.success.a.rate, 2),
            num(100.0 * r.success.b.rate, 2),
            r.success.diff_pp,
            r.success.p,
            num(100.0 * r.collision.a.rate, 2),
            num(100.0 * r.collision.b.rate, 2),
            r.collision.diff_pp,
            r.collision.p,
            num(r.plan_ms.0, 3),
            num(r.plan_ms.1, 3),
            num(r.speed_mps.0, 3),
            num(r.speed_mps.1, 3),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::recorder::steady_episode;
    use crate::report::group;
    use crate::sweep::{EpisodeRow, PlannerStats, RowContext};

    /// Rows of one (case, planner, config): episode i on seed `first_seed + i` ends in `outcomes[i]`.
    fn rows(planner: &str, config: &str, first_seed: u64, outcomes: &[Outcome]) -> Vec<EpisodeRow> {
        outcomes
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let ctx = RowContext {
                    vc: 0.8,
                    episode: i as u32,
                    seed: first_seed + i as u64,
                    config: config.into(),
                    ..RowContext::test("case3", planner)
                };
                EpisodeRow::ok(&ctx, &steady_episode(10.0, 30, *o), &PlannerStats::default())
            })
            .collect()
    }

    fn outcomes(success: usize, collision: usize) -> Vec<Outcome> {
        let mut v = vec![Outcome::Success; success];
        v.extend(vec![Outcome::Collision; collision]);
        v
    }

    #[test]
    fn same_seeds_are_paired_and_a_large_change_is_significant() {
        let a = group(&rows("mpcformer", "c1", 100, &outcomes(20, 0)));
        let b = group(&rows("mpcformer", "c2", 100, &outcomes(8, 12)));
        let c = compare(&a, &b);
        assert_eq!(c.rows.len(), 1);
        let r = &c.rows[0];
        assert_eq!((r.test, r.episodes), (Test::McNemar, (20, 20)));
        assert!((r.success.diff_pp + 60.0).abs() < 1e-9, "{r:?}");
        // 12 discordant pairs, all one way: p = 2 / 2^12.
        assert!((r.success.p - 2.0 / 4096.0).abs() < 1e-12, "{r:?}");
        assert!((r.collision.p - 2.0 / 4096.0).abs() < 1e-12, "{r:?}");
        let md = compare_md(&c, "A", "B");
        assert!(md.contains("| case3 | mpcformer | 20 / 20 | 100.0 [83.9, 100.0] | 40.0 [21.9, 61.3] | -60.0 | **0.0005** |"), "{md}");
        assert!(compare_csv(&c).lines().nth(1).unwrap().starts_with("case3,mpcformer,20,20,mcnemar,100.00,40.00,-60.00,0.000488,"));
    }

    #[test]
    fn other_seeds_use_fisher_and_a_small_change_is_not_significant() {
        let a = group(&rows("pas", "c1", 100, &outcomes(9, 1)));
        let b = group(&rows("pas", "c1", 500, &outcomes(8, 2)));
        let c = compare(&a, &b);
        let r = &c.rows[0];
        assert_eq!(r.test, Test::Fisher);
        assert!((r.success.p - fisher_exact(9, 1, 8, 2)).abs() < 1e-12);
        assert!(r.success.p > ALPHA, "{r:?}");
        assert!(!compare_md(&c, "A", "B").contains("**"));
    }

    #[test]
    fn several_configurations_and_missing_rows_are_named_not_pooled() {
        let mut a_rows = rows("pas", "c1", 100, &outcomes(5, 0));
        a_rows.extend(rows("pas", "c2", 200, &outcomes(5, 0)));
        a_rows.extend(rows("mpcformer", "c1", 100, &outcomes(5, 0)));
        let b_rows = [rows("pas", "c3", 100, &outcomes(5, 0)), rows("ns", "c3", 100, &outcomes(5, 0))].concat();
        let c = compare(&group(&a_rows), &group(&b_rows));
        assert!(c.rows.is_empty(), "{:?}", c.rows);
        let key = |p: &str| ("case3".to_string(), p.to_string());
        assert_eq!((c.ambiguous.clone(), c.only_a.clone(), c.only_b.clone()), (vec![key("pas")], vec![key("mpcformer")], vec![key("ns")]));
        let md = compare_md(&c, "A", "B");
        assert!(md.contains("several configurations") && md.contains("Only in A: case3/mpcformer.") && md.contains("Only in B: case3/ns."), "{md}");
    }

    #[test]
    fn write_comparison_writes_both_files_into_the_first_run() {
        let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        for (d, rs) in [(&da, rows("pas", "c1", 1, &outcomes(3, 1))), (&db, rows("pas", "c1", 1, &outcomes(4, 0)))] {
            let mut w = crate::sweep::ResultsWriter::open(&d.path().join("episodes.jsonl")).unwrap();
            for r in &rs {
                w.append(r).unwrap();
            }
        }
        let files = crate::report::write_comparison(da.path(), db.path()).unwrap();
        assert_eq!(files, vec![da.path().join("compare.md"), da.path().join("compare.csv")]);
        let csv = std::fs::read_to_string(da.path().join("compare.csv")).unwrap();
        assert!(csv.starts_with(COMPARE_COLUMNS) && csv.contains("case3,pas,4,4,mcnemar,75.00,100.00,25.00,1.000000,"), "{csv}");
        let e = crate::report::write_comparison(da.path(), &da.path().join("missing")).unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
    }
}
