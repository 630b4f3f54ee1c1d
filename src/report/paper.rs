//! The numbers the MPCFormer paper reports for its closed-loop results (Section III.B), in one
//! place; [`super::against_paper`] computes the same measures on a sweep for the side-by-side in
//! `metrics.md`.
//!
//! Per case and planner the paper gives Table 9 (success / failure / collision %) and, in the
//! text of III.B.8, the Fig. 14 headways. Figures 12, 13 and 16 are given only as comparisons
//! of MPCFormer against the two baselines (seconds saved, percent faster, percent shorter), and
//! Fig. 15 only in words ([`CLAIMS`]); `against_paper_md` computes those comparisons on our rows
//! the same way, so they can be read side by side. The paper's planner names map to ours: PAS = `pas`,
//! NS = `ns` (PPO), the proposed planner = `mpcformer`.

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

/// What a comparison of the paper's Figs. 12, 13, 15 and 16 measures, per case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ClaimKind {
    /// Seconds of off-ramp duration MPCFormer saves (Fig. 12).
    DurationSaved,
    /// Percent higher average speed of MPCFormer (Fig. 13).
    SpeedGain,
    /// Whether MPCFormer's headway power at or above 1 Hz is lower (Fig. 15).
    Calmer,
    /// Percent of the other's lane-change distance MPCFormer saves (Fig. 16).
    LaneChangeSaving,
}

/// One comparison the paper states of MPCFormer against a baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Claim {
    pub figure: &'static str,
    pub measure: &'static str,
    /// The baseline (our planner name).
    pub against: &'static str,
    /// The paper's value, as it states it.
    pub paper: &'static str,
    pub kind: ClaimKind,
    /// Decimals of ours in the table.
    pub digits: usize,
}

/// The comparisons the paper states for Figs. 12, 13, 15 and 16 (Section III.B).
pub(crate) const CLAIMS: [Claim; 7] = [
    Claim {
        figure: "Fig. 12",
        measure: "off-ramp duration saved (s) vs NS",
        against: NS,
        paper: "9.15 (up to 11.23)",
        kind: ClaimKind::DurationSaved,
        digits: 2,
    },
    Claim {
        figure: "Fig. 12",
        measure: "off-ramp duration saved (s) vs PAS",
        against: PAS,
        paper: "9.19 (up to 14.62)",
        kind: ClaimKind::DurationSaved,
        digits: 2,
    },
    Claim { figure: "Fig. 13", measure: "average speed higher (%) vs NS", against: NS, paper: "15.75", kind: ClaimKind::SpeedGain, digits: 2 },
    Claim { figure: "Fig. 13", measure: "average speed higher (%) vs PAS", against: PAS, paper: "15.23", kind: ClaimKind::SpeedGain, digits: 2 },
    Claim {
        figure: "Fig. 15",
        measure: "share of cases with less headway power >= 1 Hz vs NS",
        against: NS,
        paper: "1 (every case)",
        kind: ClaimKind::Calmer,
        digits: 2,
    },
    Claim {
        figure: "Fig. 15",
        measure: "share of cases with less headway power >= 1 Hz vs PAS",
        against: PAS,
        paper: "1 (every case)",
        kind: ClaimKind::Calmer,
        digits: 2,
    },
    Claim {
        figure: "Fig. 16",
        measure: "lane-change distance saved (%) vs PAS",
        against: PAS,
        paper: "49.01",
        kind: ClaimKind::LaneChangeSaving,
        digits: 1,
    },
];

#[cfg(test)]
mod tests {
    use super::*;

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
