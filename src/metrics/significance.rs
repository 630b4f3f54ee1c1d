//! Uncertainty of the closed-loop rates: Wilson score intervals for a binomial rate, McNemar's
//! exact test for two planners run on the same seeds (paired outcomes), and Fisher's exact test
//! for two independent samples (e.g. two runs on different seeds); and Student's t interval of
//! a mean (the grid report's ego speed). Pure computation.
//!
//! The rates of Table 9 are binomial proportions over 100 episodes; a normal-approximation
//! interval (p +- 1.96 sqrt(p(1-p)/n)) collapses to zero width at 0 % and 100 %, which are
//! exactly the rates a good planner reaches, so the Wilson score interval is used (Wilson 1927;
//! Brown, Cai and DasGupta 2001 recommend it for all n).

/// z of a two-sided 95 % interval.
pub(crate) const Z95: f64 = 1.959_963_984_540_054;

/// A rate with its 95 % Wilson score interval, all as fractions in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateInterval {
    pub rate: f64,
    pub lo: f64,
    pub hi: f64,
}

/// Wilson score interval of `successes` out of `n` at the normal quantile `z` (use [`Z95`]).
/// `n = 0` gives NaN rate and the uninformative interval [0, 1].
pub(crate) fn wilson(successes: u64, n: u64, z: f64) -> RateInterval {
    if n == 0 {
        return RateInterval { rate: f64::NAN, lo: 0.0, hi: 1.0 };
    }
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At k = 0 (k = n) the bound is exactly 0 (1); clamp rounding.
    let lo = if k == 0.0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if k == n { 1.0 } else { (centre + half).min(1.0) };
    RateInterval { rate: p, lo, hi }
}

/// A mean with its 95 % interval (the unit of the values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanInterval {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
}

/// The 97.5 % quantile of Student's t with `df` degrees of freedom (`df` >= 1): tabulated to
/// 4 decimals up to 30, the Cornish-Fisher expansion in 1/df above (error < 1e-4 there).
pub(crate) fn t975(df: u64) -> f64 {
    const TABLE: [f64; 30] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098,
        2.1009, 2.0930, 2.0860, 2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => TABLE[df as usize - 1],
        _ => {
            let (z, v) = (Z95, df as f64);
            z + (z.powi(3) + z) / (4.0 * v)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v)
                + (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / (384.0 * v.powi(3))
        }
    }
}

/// The mean of `xs` with its 95 % Student t interval, mean +- t975(n - 1) sd / sqrt(n) (sd the
/// sample standard deviation). One value: NaN bounds; none: all NaN.
pub(crate) fn mean_interval95(xs: &[f64]) -> MeanInterval {
    let (mean, sd) = super::stats::mean_sd(xs);
    let n = xs.len() as u64;
    if n < 2 {
        return MeanInterval { mean, lo: f64::NAN, hi: f64::NAN };
    }
    let half = t975(n - 1) * sd / (n as f64).sqrt();
    MeanInterval { mean, lo: mean - half, hi: mean + half }
}

/// ln C(n, k).
fn ln_choose(n: u64, k: u64) -> f64 {
    ln_factorial(n) - ln_factorial(k) - ln_factorial(n - k)
}

/// ln n!, exact summation below 256 and Stirling's series above (relative error < 1e-15).
fn ln_factorial(n: u64) -> f64 {
    if n < 256 {
        return (2..=n).map(|i| (i as f64).ln()).sum();
    }
    let x = n as f64 + 1.0;
    // ln Gamma(x) by Stirling's series with three correction terms.
    (x - 0.5) * x.ln() - x + 0.5 * (2.0 * std::f64::consts::PI).ln() + 1.0 / (12.0 * x) - 1.0 / (360.0 * x.powi(3)) + 1.0 / (1260.0 * x.powi(5))
}

/// McNemar's exact test for paired binary outcomes: `only_a` pairs where A succeeded and B did
/// not, `only_b` the reverse (the concordant pairs carry no information). Two-sided p-value:
/// twice the smaller binomial tail of Bin(only_a + only_b, 1/2), at most 1. No discordant pair:
/// p = 1.
pub(crate) fn mcnemar_exact(only_a: u64, only_b: u64) -> f64 {
    let n = only_a + only_b;
    if n == 0 {
        return 1.0;
    }
    let k = only_a.min(only_b);
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    let tail: f64 = (0..=k).map(|i| (ln_choose(n, i) + ln_half_n).exp()).sum();
    (2.0 * tail).min(1.0)
}

/// Fisher's exact test on the 2x2 table [[a, b], [c, d]] (rows: sample 1 successes, failures;
/// sample 2 successes, failures). Two-sided p-value: the summed probability of all tables with
/// the same margins that are no more likely than the observed one.
pub fn fisher_exact(a: u64, b: u64, c: u64, d: u64) -> f64 {
    let (row1, row2, col1) = (a + b, c + d, a + c);
    let n = row1 + row2;
    if n == 0 {
        return 1.0;
    }
    let ln_p = |x: u64| ln_choose(row1, x) + ln_choose(row2, col1 - x) - ln_choose(n, col1);
    let observed = ln_p(a);
    let lo = col1.saturating_sub(row2);
    let hi = col1.min(row1);
    // Relative tolerance for "no more likely" (ties computed along different paths).
    let p: f64 = (lo..=hi).map(ln_p).filter(|&l| l <= observed + 1e-7).map(f64::exp).sum();
    p.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn wilson_matches_published_values() {
        // Newcombe (1998), Table I, method 3 (score interval without continuity correction).
        let r = wilson(81, 263, Z95);
        assert!(close(r.lo, 0.2553, 5e-5) && close(r.hi, 0.3662, 5e-5), "{r:?}");
        let r = wilson(15, 148, Z95);
        assert!(close(r.lo, 0.0624, 5e-5) && close(r.hi, 0.1605, 5e-5), "{r:?}");
        let r = wilson(0, 20, Z95);
        assert!(r.lo == 0.0 && close(r.hi, 0.1611, 5e-5), "{r:?}");
        let r = wilson(1, 29, Z95);
        assert!(close(r.lo, 0.0061, 5e-5) && close(r.hi, 0.1718, 5e-5), "{r:?}");
    }

    #[test]
    fn wilson_is_symmetric_and_bounded() {
        for n in [1u64, 3, 10, 100, 600] {
            for k in 0..=n {
                let r = wilson(k, n, Z95);
                let m = wilson(n - k, n, Z95);
                assert!(r.lo >= 0.0 && r.hi <= 1.0 && r.lo <= r.rate && r.rate <= r.hi, "{k}/{n}: {r:?}");
                assert!(close(r.lo, 1.0 - m.hi, 1e-12) && close(r.hi, 1.0 - m.lo, 1e-12), "{k}/{n}");
            }
        }
        let none = wilson(0, 0, Z95);
        assert!(none.rate.is_nan() && none.lo == 0.0 && none.hi == 1.0);
    }

    #[test]
    fn mcnemar_exact_known_answers() {
        // Bin(10, 1/2): P(X <= 1) = 11/1024; two-sided 22/1024.
        assert!(close(mcnemar_exact(1, 9), 22.0 / 1024.0, 1e-12));
        assert!(close(mcnemar_exact(9, 1), 22.0 / 1024.0, 1e-12));
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert_eq!(mcnemar_exact(5, 5), 1.0);
        // Bin(20, 1/2): P(X <= 4) = 6196/1048576.
        assert!(close(mcnemar_exact(4, 16), 2.0 * 6196.0 / 1_048_576.0, 1e-12));
        // Large n: a 550/450 split of 1000 discordant pairs (exact two-sided p = 0.0017305, summed in Python with integers).
        assert!(close(mcnemar_exact(550, 450), 0.001_730_536, 1e-8), "{}", mcnemar_exact(550, 450));
    }

    #[test]
    fn fisher_exact_known_answers() {
        // Fisher's tea-tasting table: two-sided p = 34/70.
        assert!(close(fisher_exact(3, 1, 1, 3), 34.0 / 70.0, 1e-12));
        // Identical samples: p = 1.
        assert!(close(fisher_exact(5, 5, 5, 5), 1.0, 1e-12));
        // 10/10 against 0/10: p = 2 / C(20, 10).
        assert!(close(fisher_exact(10, 0, 0, 10), 2.0 / 184_756.0, 1e-15));
        // Symmetric in the two samples.
        assert!(close(fisher_exact(7, 3, 2, 8), fisher_exact(2, 8, 7, 3), 1e-12));
    }

    #[test]
    fn t_quantiles_and_the_mean_interval() {
        // Student t 0.975 quantiles (e.g. NIST/SEMATECH e-Handbook, Table 1.3.6.7.2).
        assert_eq!((t975(1), t975(9), t975(19), t975(30)), (12.7062, 2.2622, 2.0930, 2.0423));
        assert!(close(t975(31), 2.0395, 1e-4) && close(t975(40), 2.0211, 1e-4) && close(t975(100), 1.9840, 1e-4), "{}", t975(40));
        assert!(close(t975(1_000_000), Z95, 1e-5) && t975(0).is_nan());
        // 2, 4, 6: mean 4, sd 2, half width 4.3027 x 2 / sqrt(3).
        let m = mean_interval95(&[2.0, 4.0, 6.0]);
        assert!(m.mean == 4.0 && close(m.hi - 4.0, 4.3027 * 2.0 / 3f64.sqrt(), 1e-12) && close(4.0 - m.lo, m.hi - 4.0, 1e-12), "{m:?}");
        let one = mean_interval95(&[3.0]);
        assert!(one.mean == 3.0 && one.lo.is_nan() && one.hi.is_nan());
        assert!(mean_interval95(&[]).mean.is_nan());
    }

    #[test]
    fn ln_factorial_is_continuous_at_the_switch() {
        let exact: f64 = (2..=256u64).map(|i| (i as f64).ln()).sum();
        assert!((ln_factorial(256) - exact).abs() < 1e-9 * exact);
    }
}
