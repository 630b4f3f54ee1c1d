//! Lane and edge getters used for calibration and checks.

use super::client::Client;
use super::constants::{domain, var};
use super::error::Result;

impl Client {
    pub fn lane_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(domain::LANE, var::ID_LIST, "", &[])
    }
    /// m.
    pub fn lane_length(&mut self, lane: &str) -> Result<f64> {
        self.get_as(domain::LANE, var::LANE_LENGTH, lane, &[])
    }
    /// m/s.
    pub fn lane_max_speed(&mut self, lane: &str) -> Result<f64> {
        self.get_as(domain::LANE, var::LANE_MAX_SPEED, lane, &[])
    }
    /// m.
    pub fn lane_width(&mut self, lane: &str) -> Result<f64> {
        self.get_as(domain::LANE, var::LANE_WIDTH, lane, &[])
    }
    pub fn lane_edge_id(&mut self, lane: &str) -> Result<String> {
        self.get_as(domain::LANE, var::LANE_EDGE_ID, lane, &[])
    }
    /// Vehicles on the lane in the last step.
    pub fn lane_vehicle_number(&mut self, lane: &str) -> Result<i32> {
        self.get_as(domain::LANE, var::LAST_STEP_VEHICLE_NUMBER, lane, &[])
    }
    /// Ids of the vehicles on the lane in the last step.
    pub fn lane_vehicle_ids(&mut self, lane: &str) -> Result<Vec<String>> {
        self.get_as(domain::LANE, var::LAST_STEP_VEHICLE_ID_LIST, lane, &[])
    }
    /// [`Client::lane_vehicle_ids`] of each of `lanes`, in one round trip.
    pub fn lanes_vehicle_ids(&mut self, lanes: &[impl AsRef<str>]) -> Result<Vec<Vec<String>>> {
        self.get_each(domain::LANE, var::LAST_STEP_VEHICLE_ID_LIST, lanes)
    }
    /// m/s, last step.
    pub fn lane_mean_speed(&mut self, lane: &str) -> Result<f64> {
        self.get_as(domain::LANE, var::LAST_STEP_MEAN_SPEED, lane, &[])
    }
    /// Percent, last step.
    pub fn lane_occupancy(&mut self, lane: &str) -> Result<f64> {
        self.get_as(domain::LANE, var::LAST_STEP_OCCUPANCY, lane, &[])
    }
    pub fn edge_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(domain::EDGE, var::ID_LIST, "", &[])
    }
    pub fn edge_lane_number(&mut self, edge: &str) -> Result<i32> {
        self.get_as(domain::EDGE, var::LANE_INDEX, edge, &[])
    }
    pub fn edge_vehicle_number(&mut self, edge: &str) -> Result<i32> {
        self.get_as(domain::EDGE, var::LAST_STEP_VEHICLE_NUMBER, edge, &[])
    }
    /// m/s, last step.
    pub fn edge_mean_speed(&mut self, edge: &str) -> Result<f64> {
        self.get_as(domain::EDGE, var::LAST_STEP_MEAN_SPEED, edge, &[])
    }
    /// Percent, last step.
    pub fn edge_occupancy(&mut self, edge: &str) -> Result<f64> {
        self.get_as(domain::EDGE, var::LAST_STEP_OCCUPANCY, edge, &[])
    }
}
