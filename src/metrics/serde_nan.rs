//! How the measures of an episode are written (results rows, Python's metrics): a value that
//! does not exist (NaN: no headway sample, no decision) is `null`, and `null` or a missing key
//! reads back as NaN.

use serde::{Deserialize, Deserializer, Serializer};

/// NaN, the value of a measure a row leaves out (serde `default`).
pub(crate) fn nan() -> f64 {
    f64::NAN
}

/// Every band NaN (serde `default` of `headway_band_power`).
pub(crate) fn nan_bands<const N: usize>() -> [f64; N] {
    [f64::NAN; N]
}

/// Whether `x` is written as nothing at all (serde `skip_serializing_if` of measures that
/// rows have always left out when they do not exist).
pub(crate) fn not_finite(x: &f64) -> bool {
    !x.is_finite()
}

/// An f64 as a number, or `null` when it is not finite; `null` reads as NaN.
pub(crate) mod nan_as_null {
    use super::*;

    pub(crate) fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// An array of f64 as a list of numbers and `null`s ([`nan_as_null`] per entry); `null` reads
/// as all NaN, and a list shorter than the array leaves the rest NaN.
pub(crate) mod nans_as_nulls {
    use super::*;
    use serde::ser::SerializeSeq;

    pub(crate) fn serialize<S: Serializer, const N: usize>(x: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(N))?;
        for v in x {
            seq.serialize_element(&v.is_finite().then_some(*v))?;
        }
        seq.end()
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
        let mut out = [f64::NAN; N];
        for (dst, src) in out.iter_mut().zip(Option::<Vec<Option<f64>>>::deserialize(d)?.unwrap_or_default()) {
            *dst = src.unwrap_or(f64::NAN);
        }
        Ok(out)
    }
}
