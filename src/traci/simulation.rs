//! The simulation domain: time, step length, vehicle id lists, collisions.

use super::client::{typed, Client, GetDecoder};
use super::codec::Value;
use super::constants::{domain, domain::SIMULATION, var};
use super::error::{DecodeError, Result, TraciError};
use super::subscription::StepResults;

/// One collision as SUMO reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Collision {
    pub collider: String,
    pub victim: String,
    pub collider_type: String,
    pub victim_type: String,
    /// m/s.
    pub collider_speed: f64,
    /// m/s.
    pub victim_speed: f64,
    /// "collision", "frontal", "junction", ...
    pub kind: String,
    pub lane: String,
    /// m on the lane.
    pub pos: f64,
}

impl Client {
    /// Current simulation time (s).
    pub fn time(&mut self) -> Result<f64> {
        self.get_as(SIMULATION, var::CURRENT_TIME, "", &[])
    }
    /// Step length (s).
    pub fn step_length(&mut self) -> Result<f64> {
        self.get_as(SIMULATION, var::DELTA_T, "", &[])
    }
    /// Vehicles that departed in the last step.
    pub fn departed_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(SIMULATION, var::DEPARTED_VEHICLES_IDS, "", &[])
    }
    /// Vehicles that arrived (left the network) in the last step.
    pub fn arrived_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(SIMULATION, var::ARRIVED_VEHICLES_IDS, "", &[])
    }
    /// Vehicles loaded in the last step.
    pub fn loaded_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(SIMULATION, var::LOADED_VEHICLES_IDS, "", &[])
    }
    /// Vehicles involved in a collision in the last step.
    pub fn colliding_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(SIMULATION, var::COLLIDING_VEHICLES_IDS, "", &[])
    }
    /// Vehicles that started teleporting in the last step.
    pub fn teleport_starting_ids(&mut self) -> Result<Vec<String>> {
        self.get_as(SIMULATION, var::TELEPORT_STARTING_VEHICLES_IDS, "", &[])
    }
    /// Vehicles in the network plus those still waiting to depart.
    pub fn min_expected(&mut self) -> Result<i32> {
        self.get_as(SIMULATION, var::MIN_EXPECTED_VEHICLES, "", &[])
    }
    /// Writes the simulation state (vehicles, their routes and, with `--save-state.rng`, the
    /// random number generators) to `file` (SUMO's `simulation.saveState`).
    pub(crate) fn save_state(&mut self, file: &std::path::Path) -> Result<()> {
        let value = self.encode(|w| {
            w.typed_string(&file.display().to_string());
        });
        self.set(domain::set(SIMULATION), var::SAVE_SIMSTATE, "", &value)
    }
    /// Replaces the running simulation by the state saved in `file` (`simulation.loadState`).
    pub fn load_state(&mut self, file: &std::path::Path) -> Result<()> {
        let value = self.encode(|w| {
            w.typed_string(&file.display().to_string());
        });
        self.set(domain::set(SIMULATION), var::LOAD_SIMSTATE, "", &value)
    }
    /// Collisions of the last step with their details.
    pub fn collisions(&mut self) -> Result<Vec<Collision>> {
        let v = self.get_decoded(SIMULATION, var::COLLISIONS, "", &[], GetDecoder::Collisions)?;
        parse_collisions(v)
    }
}

/// The simulation variables an episode subscribes to each step.
const EVENT_VARS: [u8; 2] = [var::COLLIDING_VEHICLES_IDS, var::TELEPORT_STARTING_VEHICLES_IDS];

impl Client {
    /// Subscribes to the simulation's per-step event lists (vehicles in a collision, vehicles
    /// starting a teleport); read them from each step with [`StepResults::colliding_vehicles`]
    /// and [`StepResults::teleport_starting_vehicles`].
    pub(crate) fn subscribe_simulation_events(&mut self) -> Result<()> {
        self.subscribe(SIMULATION, "", &EVENT_VARS)
    }
    /// Subscribes to the vehicles SUMO inserted in each step (read them with
    /// [`StepResults::departed_vehicles`]): whether a vehicle waiting for insertion is in, with
    /// the step's own answer. Replaces [`Client::subscribe_simulation_events`] (one subscription
    /// per object), and is replaced by it.
    pub(crate) fn subscribe_departures(&mut self) -> Result<()> {
        self.subscribe(SIMULATION, "", &[var::DEPARTED_VEHICLES_IDS])
    }
}

impl StepResults {
    fn simulation_list(&self, variable: u8) -> &[String] {
        match self.generic(domain::subscription_response(SIMULATION), "").and_then(|g| g.value(variable)) {
            Some(Value::StringList(ids)) => ids,
            _ => &[],
        }
    }
    /// Vehicles involved in a collision in this step (empty without
    /// [`Client::subscribe_simulation_events`]).
    pub(crate) fn colliding_vehicles(&self) -> &[String] {
        self.simulation_list(var::COLLIDING_VEHICLES_IDS)
    }
    /// Vehicles that started teleporting in this step (empty without
    /// [`Client::subscribe_simulation_events`]).
    pub(crate) fn teleport_starting_vehicles(&self) -> &[String] {
        self.simulation_list(var::TELEPORT_STARTING_VEHICLES_IDS)
    }
    /// Vehicles SUMO inserted in this step (empty without [`Client::subscribe_departures`]).
    pub(crate) fn departed_vehicles(&self) -> &[String] {
        self.simulation_list(var::DEPARTED_VEHICLES_IDS)
    }
}

/// `Compound([Int(n), 9n typed items])` as the collisions decoder produces it.
pub(crate) fn parse_collisions(v: Value) -> Result<Vec<Collision>> {
    let items = match v {
        Value::Compound(items) => items,
        other => return Err(TraciError::WrongType { what: "collisions".into(), expected: "compound", found: other.kind() }),
    };
    let bad = |what: String| TraciError::Malformed(DecodeError { offset: 0, what });
    let mut it = items.into_iter();
    let n = match it.next() {
        Some(Value::Int(n)) if n >= 0 => n as usize,
        other => return Err(bad(format!("collisions: expected a count, found {other:?}"))),
    };
    let rest: Vec<Value> = it.collect();
    if rest.len() != 9 * n {
        return Err(bad(format!("collisions: {n} collisions need {} items, found {}", 9 * n, rest.len())));
    }
    let s = |v: &Value| typed::<String>(v.clone(), || "collision field".into());
    let d = |v: &Value| typed::<f64>(v.clone(), || "collision field".into());
    rest.chunks(9)
        .map(|c| {
            Ok(Collision {
                collider: s(&c[0])?,
                victim: s(&c[1])?,
                collider_type: s(&c[2])?,
                victim_type: s(&c[3])?,
                collider_speed: d(&c[4])?,
                victim_speed: d(&c[5])?,
                kind: s(&c[6])?,
                lane: s(&c[7])?,
                pos: d(&c[8])?,
            })
        })
        .collect()
}
