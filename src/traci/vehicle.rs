//! The vehicle domain: getters, setters, add, remove.

use super::client::{typed, Client, GetDecoder};
use super::codec::{Value, Writer};
use super::constants::{domain, move_to_xy, remove_reason, var};
use super::error::Result;
use super::subscription::VehicleRecord;

const GET: u8 = domain::VEHICLE;
const SET: u8 = domain::set(domain::VEHICLE);

/// Which neighbours `neighbors` returns (SUMO's mode bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NeighborMode {
    /// Right side (else left).
    pub right: bool,
    /// Leaders (else followers).
    pub leaders: bool,
    /// Only those blocking a lane change.
    pub blocking_only: bool,
}

impl NeighborMode {
    fn bits(self) -> u8 {
        (self.right as u8) | ((self.leaders as u8) << 1) | ((self.blocking_only as u8) << 2)
    }
}

/// Where and how to insert a vehicle (`vehicle.add`); strings as SUMO takes them.
#[derive(Debug, Clone, PartialEq)]
pub struct NewVehicle {
    pub route: String,
    pub type_id: String,
    /// "now" or a time (s).
    pub depart: String,
    /// "first", "best", "random", or an index.
    pub depart_lane: String,
    /// "base", "free", or m.
    pub depart_pos: String,
    /// "0", "max", "desired", or m/s.
    pub depart_speed: String,
    pub arrival_lane: String,
    pub arrival_pos: String,
    pub arrival_speed: String,
}

impl NewVehicle {
    /// On `route` of the default type, departing now on the best lane at the base position.
    pub fn on_route(route: &str) -> Self {
        Self {
            route: route.into(),
            type_id: "DEFAULT_VEHTYPE".into(),
            depart: "now".into(),
            depart_lane: "first".into(),
            depart_pos: "base".into(),
            depart_speed: "0".into(),
            arrival_lane: "current".into(),
            arrival_pos: "max".into(),
            arrival_speed: "current".into(),
        }
    }
}

impl Client {
    fn vget<T: super::client::FromValue>(&mut self, v: u8, id: &str) -> Result<T> {
        self.get_as(GET, v, id, &[])
    }
    fn vset(&mut self, v: u8, id: &str, f: impl FnOnce(&mut Writer)) -> Result<()> {
        let value = self.encode(f);
        self.set(SET, v, id, &value)
    }

    /// Ids of all vehicles in the network.
    pub fn vehicle_ids(&mut self) -> Result<Vec<String>> {
        self.vget(var::ID_LIST, "")
    }
    pub fn vehicle_count(&mut self) -> Result<i32> {
        self.vget(var::ID_COUNT, "")
    }
    /// Front bumper centre (m, network frame).
    pub fn vehicle_position(&mut self, id: &str) -> Result<(f64, f64)> {
        self.vget(var::POSITION, id)
    }
    /// m/s.
    pub fn vehicle_speed(&mut self, id: &str) -> Result<f64> {
        self.vget(var::SPEED, id)
    }
    /// m/s^2.
    pub fn vehicle_acceleration(&mut self, id: &str) -> Result<f64> {
        self.vget(var::ACCELERATION, id)
    }
    /// Degrees, navigational (0 = north, clockwise).
    pub fn vehicle_angle(&mut self, id: &str) -> Result<f64> {
        self.vget(var::ANGLE, id)
    }
    pub fn vehicle_lane_id(&mut self, id: &str) -> Result<String> {
        self.vget(var::LANE_ID, id)
    }
    pub fn vehicle_lane_index(&mut self, id: &str) -> Result<i32> {
        self.vget(var::LANE_INDEX, id)
    }
    /// m from the lane start.
    pub fn vehicle_lane_position(&mut self, id: &str) -> Result<f64> {
        self.vget(var::LANE_POSITION, id)
    }
    /// m from the lane centre, left positive.
    pub fn vehicle_lateral_lane_position(&mut self, id: &str) -> Result<f64> {
        self.vget(var::LATERAL_LANE_POSITION, id)
    }
    pub fn vehicle_road_id(&mut self, id: &str) -> Result<String> {
        self.vget(var::ROAD_ID, id)
    }
    /// [`Client::vehicle_lane_position`] of each of `ids`, in one round trip (m).
    pub fn vehicle_lane_positions(&mut self, ids: &[impl AsRef<str>]) -> Result<Vec<f64>> {
        self.get_each(GET, var::LANE_POSITION, ids)
    }
    /// [`Client::vehicle_lateral_lane_position`] of each of `ids`, in one round trip (m).
    pub fn vehicle_lateral_lane_positions(&mut self, ids: &[impl AsRef<str>]) -> Result<Vec<f64>> {
        self.get_each(GET, var::LATERAL_LANE_POSITION, ids)
    }
    /// [`Client::vehicle_speed`] of each of `ids`, in one round trip (m/s).
    pub fn vehicle_speeds(&mut self, ids: &[impl AsRef<str>]) -> Result<Vec<f64>> {
        self.get_each(GET, var::SPEED, ids)
    }
    /// Each of `ids` as a [`VehicleRecord`] with its position, angle, length and width (the rest
    /// default), in four round trips whatever their number.
    pub fn vehicle_outlines(&mut self, ids: &[impl AsRef<str>]) -> Result<Vec<VehicleRecord>> {
        let positions: Vec<(f64, f64)> = self.get_each(GET, var::POSITION, ids)?;
        let angles: Vec<f64> = self.get_each(GET, var::ANGLE, ids)?;
        let lengths: Vec<f64> = self.get_each(GET, var::LENGTH, ids)?;
        let widths: Vec<f64> = self.get_each(GET, var::WIDTH, ids)?;
        Ok((0..ids.len())
            .map(|i| VehicleRecord {
                id: ids[i].as_ref().to_string(),
                x: positions[i].0,
                y: positions[i].1,
                angle: angles[i],
                length: lengths[i],
                width: widths[i],
                ..VehicleRecord::default()
            })
            .collect())
    }
    /// m.
    pub fn vehicle_length(&mut self, id: &str) -> Result<f64> {
        self.vget(var::LENGTH, id)
    }
    /// m.
    pub fn vehicle_width(&mut self, id: &str) -> Result<f64> {
        self.vget(var::WIDTH, id)
    }
    pub fn vehicle_type(&mut self, id: &str) -> Result<String> {
        self.vget(var::TYPE, id)
    }

    /// The leader within `dist` m: (id, gap in m), or None.
    pub fn vehicle_leader(&mut self, id: &str, dist: f64) -> Result<Option<(String, f64)>> {
        let params = self.encode(|w| {
            w.typed_double(dist);
        });
        let v = self.get(GET, var::LEADER, id, &params)?;
        pair(v, "leader")
    }
    /// The follower within `dist` m: (id, gap in m), or None.
    pub fn vehicle_follower(&mut self, id: &str, dist: f64) -> Result<Option<(String, f64)>> {
        let params = self.encode(|w| {
            w.typed_double(dist);
        });
        let v = self.get(GET, var::FOLLOWER, id, &params)?;
        pair(v, "follower")
    }
    /// Neighbours on the adjacent lane: (id, gap in m).
    pub fn vehicle_neighbors(&mut self, id: &str, mode: NeighborMode) -> Result<Vec<(String, f64)>> {
        let params = self.encode(|w| {
            w.typed_ubyte(mode.bits());
        });
        let v = self.get_decoded(GET, var::NEIGHBORS, id, &params, GetDecoder::NeighborList)?;
        let Value::Compound(items) = v else { unreachable!("the neighbour decoder returns a compound") };
        items
            .into_iter()
            .map(|p| match pair(p, "neighbour")? {
                Some(x) => Ok(x),
                None => Ok((String::new(), -1.0)),
            })
            .collect()
    }

    /// Sets the speed (m/s) for the next steps; -1 gives control back to the car-following model.
    pub fn set_vehicle_speed(&mut self, id: &str, speed: f64) -> Result<()> {
        self.vset(var::SPEED, id, |w| {
            w.typed_double(speed);
        })
    }
    /// The vehicle's own minimum gap (m; its type is copied for it).
    pub fn set_vehicle_min_gap(&mut self, id: &str, gap_m: f64) -> Result<()> {
        self.vset(var::MIN_GAP, id, |w| {
            w.typed_double(gap_m);
        })
    }
    /// Speed mode bits ([`speed_mode`](super::constants::speed_mode)).
    pub fn set_vehicle_speed_mode(&mut self, id: &str, mode: i32) -> Result<()> {
        self.vset(var::SPEED_MODE, id, |w| {
            w.typed_int(mode);
        })
    }
    /// Lane change mode bits ([`lane_change_mode`](super::constants::lane_change_mode)).
    pub fn set_vehicle_lane_change_mode(&mut self, id: &str, mode: i32) -> Result<()> {
        self.vset(var::LANE_CHANGE_MODE, id, |w| {
            w.typed_int(mode);
        })
    }
    /// Changes to lane `index` and stays there for `duration_s`.
    pub fn change_lane(&mut self, id: &str, index: i8, duration_s: f64) -> Result<()> {
        self.vset(var::CHANGE_LANE, id, |w| {
            w.compound_header(2).typed_byte(index).typed_double(duration_s);
        })
    }
    /// Moves `lat_dist_m` sideways (sublane model).
    pub fn change_sublane(&mut self, id: &str, lat_dist_m: f64) -> Result<()> {
        self.vset(var::CHANGE_SUBLANE, id, |w| {
            w.typed_double(lat_dist_m);
        })
    }
    /// Changes speed to `speed` m/s linearly over `duration_s`.
    pub fn slow_down(&mut self, id: &str, speed: f64, duration_s: f64) -> Result<()> {
        self.vset(var::SLOW_DOWN, id, |w| {
            w.compound_header(2).typed_double(speed).typed_double(duration_s);
        })
    }
    /// Moves the vehicle to `pos` m on lane `lane_id` (reason 0 = automatic).
    pub fn move_to(&mut self, id: &str, lane_id: &str, pos: f64) -> Result<()> {
        self.vset(var::MOVE_TO, id, |w| {
            w.compound_header(3).typed_string(lane_id).typed_double(pos).typed_int(0);
        })
    }
    /// Places the vehicle's front bumper at (x, y) with heading `angle_deg` (navigational);
    /// `edge`/`lane` hint the road ([`move_to_xy::NO_EDGE`](super::constants::move_to_xy::NO_EDGE),
    /// [`NO_LANE`](super::constants::move_to_xy::NO_LANE) for none); `keep_route` bits as SUMO defines
    /// ([`move_to_xy`](super::constants::move_to_xy)); `match_threshold_m` how far a lane may be from the point.
    #[allow(clippy::too_many_arguments)]
    pub fn move_to_xy(
        &mut self,
        id: &str,
        edge: &str,
        lane: i32,
        x: f64,
        y: f64,
        angle_deg: f64,
        keep_route: i8,
        match_threshold_m: f64,
    ) -> Result<()> {
        self.vset(var::MOVE_TO_XY, id, |w| {
            w.compound_header(7)
                .typed_string(edge)
                .typed_int(lane)
                .typed_double(x)
                .typed_double(y)
                .typed_double(angle_deg)
                .typed_byte(keep_route)
                .typed_double(match_threshold_m);
        })
    }
    /// [`Client::move_to_xy`] and [`Client::set_vehicle_speed`] queued to travel with the next
    /// step (one round trip per step for an externally driven vehicle).
    #[allow(clippy::too_many_arguments)]
    pub fn queue_pose_and_speed(&mut self, id: &str, x: f64, y: f64, angle_deg: f64, keep_route: i8, match_threshold_m: f64, speed: f64) {
        let pose = self.encode(|w| {
            w.compound_header(7)
                .typed_string(move_to_xy::NO_EDGE)
                .typed_int(move_to_xy::NO_LANE)
                .typed_double(x)
                .typed_double(y)
                .typed_double(angle_deg)
                .typed_byte(keep_route)
                .typed_double(match_threshold_m);
        });
        self.queue_set(SET, var::MOVE_TO_XY, id, &pose);
        let v = self.encode(|w| {
            w.typed_double(speed);
        });
        self.queue_set(SET, var::SPEED, id, &v);
    }

    /// Changes the vehicle's type.
    pub fn set_vehicle_type(&mut self, id: &str, type_id: &str) -> Result<()> {
        self.vset(var::TYPE, id, |w| {
            w.typed_string(type_id);
        })
    }
    /// Sets a generic parameter, e.g. "laneChangeModel.lcAssertive".
    pub fn set_vehicle_parameter(&mut self, id: &str, key: &str, value: &str) -> Result<()> {
        self.vset(var::PARAMETER, id, |w| {
            w.compound_header(2).typed_string(key).typed_string(value);
        })
    }
    /// Inserts a vehicle.
    pub fn add_vehicle(&mut self, id: &str, v: &NewVehicle) -> Result<()> {
        self.vset(var::ADD_FULL, id, |w| {
            w.compound_header(14);
            for s in
                [&v.route, &v.type_id, &v.depart, &v.depart_lane, &v.depart_pos, &v.depart_speed, &v.arrival_lane, &v.arrival_pos, &v.arrival_speed]
            {
                w.typed_string(s);
            }
            w.typed_string("").typed_string("").typed_string("");
            w.typed_int(4).typed_int(0);
        })
    }
    /// Removes a vehicle (vaporized: no arrival is recorded).
    pub fn remove_vehicle(&mut self, id: &str) -> Result<()> {
        self.vset(var::REMOVE, id, |w| {
            w.typed_byte(remove_reason::VAPORIZED);
        })
    }
}

/// compound(2): string id, double gap -> Some((id, gap)), or None for ("", _).
fn pair(v: Value, what: &str) -> Result<Option<(String, f64)>> {
    let Value::Compound(items) = v else {
        return Err(super::error::TraciError::WrongType { what: what.into(), expected: "compound", found: v.kind() });
    };
    let mut it = items.into_iter();
    let (Some(a), Some(b), None) = (it.next(), it.next(), it.next()) else {
        return Err(super::error::TraciError::WrongType { what: what.into(), expected: "compound of 2", found: "compound" });
    };
    let id: String = typed(a, || format!("{what} id"))?;
    let gap: f64 = typed(b, || format!("{what} gap"))?;
    Ok(if id.is_empty() { None } else { Some((id, gap)) })
}
