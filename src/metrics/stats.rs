//! The descriptive statistics of the crate, each written once: [`mean`], [`mean_sd`] (sample
//! standard deviation), [`median`] and [`quantile`]. Two quantile definitions are in use, both
//! in committed results, so both are here under their own names: [`median`] averages the two
//! middle values of an even count (the report's medians); [`quantile`] is the nearest rank, the
//! sample at index round((n - 1) q) of the sorted values (the rows' planning-time p50/p90/p99,
//! the plots' boxes, the benchmarks), so `quantile(xs, 0.5)` is the upper middle value of an
//! even count, not [`median`].
//!
//! Every function takes the values as given: callers that skip non-finite values filter first.
//! Sums run in the order given (`Iterator::sum`), so the numbers are those of the code these
//! replaced, bit for bit. Sorting uses `f64::total_cmp`.

/// The arithmetic mean; NaN when `xs` is empty.
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// The mean and the sample standard deviation (divisor n - 1; 0 for a single value): (NaN, 0)
/// when `xs` is empty.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let m = mean(xs);
    let sd = if xs.len() > 1 { (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() as f64 - 1.0)).sqrt() } else { 0.0 };
    (m, sd)
}

/// The median: the middle value, or the mean of the two middle values of an even count; NaN
/// when `xs` is empty.
pub fn median(xs: &[f64]) -> f64 {
    let v = sorted(xs);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// The `q` quantile (0 <= q <= 1) by nearest rank: the value at index round((n - 1) q) of the
/// sorted values (`q = 1` is the largest); NaN when `xs` is empty.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    quantile_of_sorted(&sorted(xs), q)
}

/// [`quantile`] of values already sorted ascending (several quantiles of one sample sort it once).
pub fn quantile_of_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        f64::NAN
    } else {
        sorted[((sorted.len() - 1) as f64 * q).round() as usize]
    }
}

/// `xs` sorted ascending (`f64::total_cmp`).
pub fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
        let (m, sd) = mean_sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(m, 5.0);
        assert!((sd - (32.0f64 / 7.0).sqrt()).abs() < 1e-15, "sample sd (n - 1): {sd}");
        assert_eq!(mean_sd(&[3.5]), (3.5, 0.0), "one value: sd 0");
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5, "even count: the mean of the middle two");
        let xs: Vec<f64> = (1..=10).rev().map(f64::from).collect();
        assert_eq!(quantile(&xs, 0.0), 1.0);
        assert_eq!(quantile(&xs, 0.5), 6.0, "nearest rank: index round(4.5) = 5, the upper middle value");
        assert_eq!(quantile(&xs, 0.9), 9.0, "index round(8.1) = 8");
        assert_eq!(quantile(&xs, 0.99), 10.0);
        assert_eq!(quantile(&xs, 1.0), 10.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 0.5), median(&[1.0, 2.0, 3.0]), "the two agree on odd counts");
    }

    #[test]
    fn empty_input_is_nan_and_one_value_is_itself() {
        assert!(mean(&[]).is_nan());
        let (m, sd) = mean_sd(&[]);
        assert!(m.is_nan());
        assert_eq!(sd, 0.0);
        assert!(median(&[]).is_nan());
        assert!(quantile(&[], 0.5).is_nan());
        for q in [0.0, 0.5, 0.99, 1.0] {
            assert_eq!(quantile(&[7.0], q), 7.0);
        }
        assert_eq!(median(&[7.0]), 7.0);
    }

    /// The sum runs in the given order: the mean of unsorted values is the mean the callers had.
    #[test]
    fn sums_in_the_given_order() {
        let xs = [1e16, 1.0, -1e16, 1.0];
        assert_eq!(mean(&xs), (((1e16 + 1.0) - 1e16) + 1.0) / 4.0);
    }
}
