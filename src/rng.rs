//! The project's one deterministic random source, SplitMix64 (Steele, Lea, Flood 2014): demand
//! and driver sampling, the sweep's episode seeds, the benchmark scene sampler. The same seed
//! gives the same numbers on every platform.

/// SplitMix64's increment (the golden ratio in 64 bits).
const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// One SplitMix64 output for generator state `state`: the output of a generator whose state is
/// `state` (the state is advanced by the increment, then mixed). Also a good 64-bit mixing of
/// seed inputs.
pub fn splitmix64(state: u64) -> u64 {
    let mut z = state.wrapping_add(GOLDEN_GAMMA);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A SplitMix64 generator.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed` and a stream label (so demand and styles draw independently): the
    /// seed mixed with the label's 64-bit FNV-1a.
    pub fn new(seed: u64, stream: &str) -> Self {
        Rng(seed ^ crate::tools::fnv1a64(stream.as_bytes()).rotate_left(17))
    }

    /// A generator whose initial state is `seed` itself (no stream label).
    pub(crate) fn from_state(seed: u64) -> Self {
        Rng(seed)
    }

    /// Next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        let out = splitmix64(self.0);
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        out
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Normal(mean, sd) truncated to [lo, hi] by rejection (clamped after 100 tries).
    pub fn truncated_normal(&mut self, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
        if sd <= 0.0 {
            return mean.clamp(lo, hi);
        }
        for _ in 0..100 {
            let x = mean + sd * self.normal();
            if x >= lo && x <= hi {
                return x;
            }
        }
        mean.clamp(lo, hi)
    }
}

/// Standard normal CDF (Abramowitz-Stegun 7.1.26 via erf, |error| < 1.5e-7).
pub(crate) fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.3275911 * z);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// Standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9).
pub(crate) fn normal_quantile(p: f64) -> f64 {
    let p = p.clamp(1e-15, 1.0 - 1e-15);
    const A: [f64; 6] =
        [-3.969683028665376e1, 2.209460984245205e2, -2.759285104469687e2, 1.383_577_518_672_69e2, -3.066479806614716e1, 2.506628277459239];
    const B: [f64; 5] = [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [-7.784894002430293e-3, -3.223964580411365e-1, -2.400758277161838, -2.549732539343734, 4.374664141464968, 2.938163982698783];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let tail =
        |q: f64| (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0);
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Quantile `u` in (0, 1) of Normal(mean, sd) truncated to [lo, hi].
pub(crate) fn truncated_normal_quantile(u: f64, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    if sd <= 0.0 {
        return mean.clamp(lo, hi);
    }
    let (a, b) = (normal_cdf((lo - mean) / sd), normal_cdf((hi - mean) / sd));
    (mean + sd * normal_quantile(a + u * (b - a))).clamp(lo, hi)
}

impl Rng {
    /// A Latin-hypercube sample of size n of one variable: one uniform per stratum
    /// [k/n, (k+1)/n), in random order.
    pub(crate) fn stratified_uniforms(&mut self, n: usize) -> Vec<f64> {
        let mut u: Vec<f64> = (0..n).map(|k| (k as f64 + self.uniform()) / n as f64).collect();
        for i in (1..n).rev() {
            let j = (self.uniform() * (i + 1) as f64) as usize;
            u.swap(i, j.min(i));
        }
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_inverts_cdf() {
        for &x in &[-3.0, -1.0, 0.0, 0.5, 2.0] {
            assert!((normal_quantile(normal_cdf(x)) - x).abs() < 1e-4, "{x}");
        }
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-5);
        let q = truncated_normal_quantile(0.5, 10.0, 2.0, 4.0, 16.0);
        assert!((q - 10.0).abs() < 1e-6);
        assert!(truncated_normal_quantile(0.0, 10.0, 2.0, 9.0, 16.0) >= 9.0);
    }

    /// The reference SplitMix64 outputs for state 0 (as in the authors' and Vigna's reference
    /// implementations): every seeded result of the project rests on this stream.
    #[test]
    fn matches_the_reference_stream() {
        let mut r = Rng::from_state(0);
        assert_eq!([r.next_u64(), r.next_u64(), r.next_u64()], [0xE220_A839_7B1D_CDAF, 0x6E78_9E6A_A1B9_65F4, 0x06C4_5D18_8009_454F]);
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn same_seed_same_numbers_different_streams_differ() {
        let a: Vec<u64> = (0..5)
            .map({
                let mut r = Rng::new(7, "demand");
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..5)
            .map({
                let mut r = Rng::new(7, "demand");
                move |_| r.next_u64()
            })
            .collect();
        let c: Vec<u64> = (0..5)
            .map({
                let mut r = Rng::new(7, "styles");
                move |_| r.next_u64()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn truncated_normal_stays_in_bounds_with_the_right_mean() {
        let mut r = Rng::new(1, "t");
        let xs: Vec<f64> = (0..20000).map(|_| r.truncated_normal(10.0, 2.0, 4.0, 16.0)).collect();
        assert!(xs.iter().all(|&x| (4.0..=16.0).contains(&x)));
        let mean = crate::metrics::stats::mean(&xs);
        assert!((mean - 10.0).abs() < 0.05, "{mean}");
    }
}
