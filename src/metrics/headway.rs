//! Time headway (paper: actual and perceived safety). The headway at a step is the bumper-to-
//! bumper gap to the leader in the ego's lane divided by the ego's speed (s); steps with no
//! leader or a near-standstill ego have no headway.

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::serde_nan::{nan, nan_as_null};
use super::stats;

/// Speeds below this (m/s) give no headway sample (the ratio is meaningless at standstill).
pub(crate) const MIN_SPEED_FOR_HEADWAY: f64 = 0.5;

/// The headway (s) for a gap (m) and speed (m/s), if defined.
pub(crate) fn time_headway(gap_m: f64, speed: f64) -> Option<f64> {
    (gap_m.is_finite() && speed >= MIN_SPEED_FOR_HEADWAY).then(|| gap_m.max(0.0) / speed)
}

/// Summary of a headway series. Written into an episode's metrics as `headway_mean_s`,
/// `headway_mean_below_threshold_s`, `headway_share_below_threshold`, `headway_min_s`
/// (NaN as `null`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeadwayStats {
    /// Mean of all defined samples (s); NaN when none.
    #[serde(rename = "headway_mean_s", with = "nan_as_null", default = "nan")]
    pub mean_s: f64,
    /// Mean of the samples below the safety threshold (s): the paper's "actual safety"; NaN
    /// when the ego never came that close.
    #[serde(rename = "headway_mean_below_threshold_s", with = "nan_as_null", default = "nan")]
    pub mean_below_threshold_s: f64,
    /// Share of defined samples below the threshold.
    #[serde(rename = "headway_share_below_threshold", with = "nan_as_null", default = "nan")]
    pub share_below_threshold: f64,
    /// Minimum sample (s).
    #[serde(rename = "headway_min_s", with = "nan_as_null", default = "nan")]
    pub min_s: f64,
}

impl HeadwayStats {
    /// Statistics of the defined samples (`None` entries are steps without a leader).
    pub fn of(samples: &[Option<f64>], threshold_s: f64) -> Self {
        let defined: Vec<f64> = samples.iter().flatten().copied().collect();
        let below: Vec<f64> = defined.iter().copied().filter(|h| *h < threshold_s).collect();
        Self {
            mean_s: stats::mean(&defined),
            mean_below_threshold_s: stats::mean(&below),
            share_below_threshold: if defined.is_empty() { 0.0 } else { below.len() as f64 / defined.len() as f64 },
            min_s: defined.iter().copied().fold(f64::NAN, f64::min),
        }
    }
}

/// Power spectrum of the headway (paper Fig. 15, perceived safety): the mean-removed series,
/// with undefined steps filled by the last defined value, through an FFT.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadwaySpectrum {
    /// Bin frequencies (Hz), 0 .. Nyquist.
    pub freq_hz: Vec<f64>,
    /// Power per bin (s^2, |X_k|^2 / n^2, one-sided).
    pub power: Vec<f64>,
}

impl HeadwaySpectrum {
    /// The spectrum of samples taken every `dt_s`; None with fewer than 8 defined samples.
    pub fn of(samples: &[Option<f64>], dt_s: f64) -> Option<Self> {
        let first = samples.iter().position(|s| s.is_some())?;
        let mut last = samples[first].unwrap();
        let series: Vec<f64> = samples[first..]
            .iter()
            .map(|s| {
                if let Some(v) = s {
                    last = *v;
                }
                last
            })
            .collect();
        if samples.iter().flatten().count() < 8 {
            return None;
        }
        let n = series.len();
        let mean = stats::mean(&series);
        let mut buf: Vec<Complex<f64>> = series.iter().map(|x| Complex::new(x - mean, 0.0)).collect();
        FftPlanner::new().plan_fft_forward(n).process(&mut buf);
        let half = n / 2 + 1;
        let scale = 1.0 / (n as f64 * n as f64);
        let power = (0..half)
            .map(|k| {
                let p = buf[k].norm_sqr() * scale;
                // One-sided: double every bin that has a mirror image.
                if k == 0 || (n.is_multiple_of(2) && k == n / 2) {
                    p
                } else {
                    2.0 * p
                }
            })
            .collect();
        let freq_hz = (0..half).map(|k| k as f64 / (n as f64 * dt_s)).collect();
        Some(Self { freq_hz, power })
    }

    /// Total power at or above `f_hz` (s^2).
    pub(crate) fn power_above(&self, f_hz: f64) -> f64 {
        self.freq_hz.iter().zip(&self.power).filter(|(f, _)| **f >= f_hz).map(|(_, p)| p).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headway_is_gap_over_speed_and_undefined_at_standstill() {
        assert_eq!(time_headway(20.0, 10.0), Some(2.0));
        assert_eq!(time_headway(20.0, 0.1), None);
        assert_eq!(time_headway(f64::INFINITY, 10.0), None);
    }

    #[test]
    fn stats_of_a_known_series() {
        let s = [Some(0.2), None, Some(0.4), Some(2.0), Some(1.0)];
        let st = HeadwayStats::of(&s, 0.5);
        assert!((st.mean_s - 0.9).abs() < 1e-12);
        assert!((st.mean_below_threshold_s - 0.3).abs() < 1e-12);
        assert!((st.share_below_threshold - 0.5).abs() < 1e-12);
        assert_eq!(st.min_s, 0.2);
        assert!(HeadwayStats::of(&[None], 0.5).mean_s.is_nan());
    }

    #[test]
    fn a_pure_tone_lands_in_its_bin_with_its_power() {
        // 2 Hz sine of amplitude 0.3 s sampled at 10 Hz for 10 s: power A^2/2 = 0.045 at 2 Hz.
        let dt = 0.1;
        let s: Vec<Option<f64>> = (0..100).map(|i| Some(1.0 + 0.3 * (2.0 * std::f64::consts::PI * 2.0 * i as f64 * dt).sin())).collect();
        let sp = HeadwaySpectrum::of(&s, dt).unwrap();
        let k = sp.power.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
        assert!((sp.freq_hz[k] - 2.0).abs() < 1e-9);
        assert!((sp.power[k] - 0.045).abs() < 1e-9, "{}", sp.power[k]);
        assert!((sp.power_above(1.0) - 0.045).abs() < 1e-6);
        assert!(sp.power_above(3.0) < 1e-12);
    }

    #[test]
    fn a_constant_series_has_no_power() {
        let s = vec![Some(0.8); 50];
        assert!(HeadwaySpectrum::of(&s, 0.1).unwrap().power_above(0.0) < 1e-20);
        assert!(HeadwaySpectrum::of(&[Some(1.0); 3], 0.1).is_none());
    }
}
