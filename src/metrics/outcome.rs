//! How an episode ended. An outcome is a value, never an error.

/// Why an episode failed without a collision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FailureReason {
    /// The ego passed the last point from which it could reach the off-ramp.
    MissedExit,
    /// The time limit ran out before the ego reached the off-ramp.
    Timeout,
}

/// The end of one closed-loop episode (paper Table 9's three classes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Outcome {
    /// The ego reached the off-ramp.
    Success,
    Failure(FailureReason),
    /// The ego's footprint overlapped another vehicle's, or SUMO reported a collision of the ego.
    Collision,
}

impl Outcome {
    /// "success", "failure" or "collision".
    pub fn class(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Failure(_) => "failure",
            Outcome::Collision => "collision",
        }
    }
    /// A stable name including the failure reason.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Failure(FailureReason::MissedExit) => "failure_missed_exit",
            Outcome::Failure(FailureReason::Timeout) => "failure_timeout",
            Outcome::Collision => "collision",
        }
    }
    /// Inverse of [`Outcome::name`].
    pub(crate) fn from_name(s: &str) -> Option<Self> {
        Some(match s {
            "success" => Outcome::Success,
            "failure_missed_exit" => Outcome::Failure(FailureReason::MissedExit),
            "failure_timeout" => Outcome::Failure(FailureReason::Timeout),
            "collision" => Outcome::Collision,
            _ => return None,
        })
    }
}

/// An outcome is written as its [`Outcome::name`] (results rows, Python's metrics).
impl serde::Serialize for Outcome {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Outcome {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Outcome::from_name(&name).ok_or_else(|| serde::de::Error::custom(format!("unknown outcome `{name}`")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for o in [Outcome::Success, Outcome::Failure(FailureReason::MissedExit), Outcome::Failure(FailureReason::Timeout), Outcome::Collision] {
            assert_eq!(Outcome::from_name(o.name()), Some(o));
        }
        assert_eq!(Outcome::from_name("won"), None);
        assert_eq!(Outcome::Failure(FailureReason::Timeout).class(), "failure");
    }
}
