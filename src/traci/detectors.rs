//! Induction loop (E1) and lane area (E2) detector getters.

use super::client::Client;
use super::constants::{domain, var};
use super::error::Result;

impl Client {
    pub fn induction_loop_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(domain::INDUCTION_LOOP, var::ID_LIST, "", &[])
    }
    /// Vehicles over the loop in the last step.
    pub fn induction_loop_vehicle_number(&mut self, id: &str) -> Result<i32> {
        self.get_as(domain::INDUCTION_LOOP, var::LAST_STEP_VEHICLE_NUMBER, id, &[])
    }
    /// m/s, last step (-1 if none).
    pub fn induction_loop_mean_speed(&mut self, id: &str) -> Result<f64> {
        self.get_as(domain::INDUCTION_LOOP, var::LAST_STEP_MEAN_SPEED, id, &[])
    }
    pub fn induction_loop_vehicle_ids(&mut self, id: &str) -> Result<Vec<String>> {
        self.get_as(domain::INDUCTION_LOOP, var::LAST_STEP_VEHICLE_ID_LIST, id, &[])
    }
    /// Percent, last step.
    pub fn induction_loop_occupancy(&mut self, id: &str) -> Result<f64> {
        self.get_as(domain::INDUCTION_LOOP, var::LAST_STEP_OCCUPANCY, id, &[])
    }
    /// Vehicles counted in the last completed aggregation interval.
    pub fn induction_loop_last_interval_vehicle_number(&mut self, id: &str) -> Result<i32> {
        self.get_as(domain::INDUCTION_LOOP, 0x29, id, &[])
    }
    pub fn lane_area_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(domain::LANE_AREA, var::ID_LIST, "", &[])
    }
    pub fn lane_area_vehicle_number(&mut self, id: &str) -> Result<i32> {
        self.get_as(domain::LANE_AREA, var::LAST_STEP_VEHICLE_NUMBER, id, &[])
    }
    /// m/s, last step.
    pub fn lane_area_mean_speed(&mut self, id: &str) -> Result<f64> {
        self.get_as(domain::LANE_AREA, var::LAST_STEP_MEAN_SPEED, id, &[])
    }
    /// Percent, last step.
    pub fn lane_area_occupancy(&mut self, id: &str) -> Result<f64> {
        self.get_as(domain::LANE_AREA, var::LAST_STEP_OCCUPANCY, id, &[])
    }
    /// m of queue, last step.
    pub fn lane_area_jam_length(&mut self, id: &str) -> Result<f64> {
        self.get_as(domain::LANE_AREA, var::JAM_LENGTH_METERS, id, &[])
    }
}
