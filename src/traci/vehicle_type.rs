//! The vehicle type domain: car-following and lane-change parameters.

use super::client::Client;
use super::constants::{domain, var};
use super::error::Result;

const GET: u8 = domain::VEHICLE_TYPE;
const SET: u8 = domain::set(domain::VEHICLE_TYPE);

/// A numeric vehicle-type parameter (typed double in TraCI).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TypeParam {
    /// m/s^2.
    Accel,
    /// m/s^2.
    Decel,
    /// m/s^2.
    EmergencyDecel,
    /// s (desired time headway).
    Tau,
    /// m.
    MinGap,
    /// Driver imperfection in [0, 1] (Krauss).
    Sigma,
    /// Multiplier on the speed limit.
    SpeedFactor,
    /// Standard deviation of the speed factor.
    SpeedDeviation,
    /// m/s.
    MaxSpeed,
    /// m.
    Length,
    /// m.
    Width,
    /// m/s (sublane model).
    MaxSpeedLat,
    /// m (sublane model).
    MinGapLat,
}

impl TypeParam {
    pub const fn id(self) -> u8 {
        match self {
            TypeParam::Accel => var::ACCEL,
            TypeParam::Decel => var::DECEL,
            TypeParam::EmergencyDecel => var::EMERGENCY_DECEL,
            TypeParam::Tau => var::TAU,
            TypeParam::MinGap => var::MIN_GAP,
            TypeParam::Sigma => var::SIGMA,
            TypeParam::SpeedFactor => var::SPEED_FACTOR,
            TypeParam::SpeedDeviation => var::SPEED_DEVIATION,
            TypeParam::MaxSpeed => var::MAX_SPEED,
            TypeParam::Length => var::LENGTH,
            TypeParam::Width => var::WIDTH,
            TypeParam::MaxSpeedLat => var::MAX_SPEED_LAT,
            TypeParam::MinGapLat => var::MIN_GAP_LAT,
        }
    }
}

impl Client {
    /// Ids of all vehicle types.
    pub fn vehicle_type_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(GET, var::ID_LIST, "", &[])
    }
    /// A numeric parameter of a type.
    pub fn vehicle_type_param(&mut self, type_id: &str, p: TypeParam) -> Result<f64> {
        self.get_as(GET, p.id(), type_id, &[])
    }
    /// Sets a numeric parameter of a type.
    pub fn set_vehicle_type_param(&mut self, type_id: &str, p: TypeParam, value: f64) -> Result<()> {
        let v = self.encode(|w| {
            w.typed_double(value);
        });
        self.set(SET, p.id(), type_id, &v)
    }
    /// The vehicle class ("passenger", ...).
    pub fn vehicle_type_class(&mut self, type_id: &str) -> Result<String> {
        self.get_as(GET, var::VEHICLE_CLASS, type_id, &[])
    }
    /// A generic parameter such as "lcStrategic" or "carFollowModel"; "" when unset.
    pub fn vehicle_type_parameter(&mut self, type_id: &str, key: &str) -> Result<String> {
        let params = self.encode(|w| {
            w.typed_string(key);
        });
        self.get_as(GET, var::PARAMETER, type_id, &params)
    }
    /// Sets a generic parameter of a type (lane-change parameters set this way apply only to
    /// vehicles created afterwards; use `set_vehicle_parameter` for running vehicles).
    pub fn set_vehicle_type_parameter(&mut self, type_id: &str, key: &str, value: &str) -> Result<()> {
        let v = self.encode(|w| {
            w.compound_header(2).typed_string(key).typed_string(value);
        });
        self.set(SET, var::PARAMETER, type_id, &v)
    }
}
