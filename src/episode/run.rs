//! One closed-loop off-ramp episode: SUMO with the case's background traffic, warm-up, the ego
//! inserted at its start with SUMO's own speed and lane-change control off, then every 0.1 s
//! step: read the scene by subscription, ask the planner every planning interval, integrate the
//! nonlinear kinematic bicycle (eq. 5) and write the pose back with moveToXY so the background
//! traffic sees the ego and reacts to it. Ends in success, failure or collision.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::footprint::Footprint;
use super::forensics::History;
use super::spec::OffRampScenario;
use super::warm::{self, WarmKey, WarmStates};
use crate::dynamics::{bicycle, Control, State, VehicleGeometry};
use crate::metrics::collision::{STATUS_DEADLINE, STATUS_FALLBACK, STATUS_MINIMAL_RISK, STATUS_SOLVED};
use crate::metrics::{CollisionForensics, EpisodeMetrics, EpisodeRecorder, FailureReason, MetricSettings, Outcome, PlannerStats};
use crate::planner::PlanOutcome;
use crate::planner::Planner;
use crate::road::{Corridor, CorridorLane};
use crate::scene::builder::nearest_lane;
use crate::scene::Scene;
use crate::scene::{Observation, SceneBuilder, SceneBuilderSettings, SumoVehicle};
use crate::traci::constants::{lane_change_mode, move_to_xy, speed_mode};
use crate::traci::{launch, Client, LaunchOptions, NewVehicle, StepResults, TypeParam, VehicleRecord, VehicleVar};
use crate::traffic::world_run::{RunPurpose, WorldRun, WorldRunError};

/// SUMO id of the ego.
pub const EGO_ID: &str = "ego";

/// A step of the ego for traces and replays.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceStep {
    /// Simulation time (s).
    pub time_s: f64,
    /// Ego state (s, v, y, psi) and the control applied.
    pub ego: State,
    pub control: Control,
    /// Neighbour ids per slot at the last planning step.
    pub slots: [Option<String>; 7],
    /// Time-averaged Frobenius norm of B_{slot,ego} (the ego's control effect on each neighbour,
    /// the paper's Table 6/10 explanation) at the last planning step; 0 without a social model.
    pub social_norm: [f64; 7],
    /// The slots' neighbours' centre states (s, v, y, psi) at this step (`None`: empty slot or
    /// not seen this step).
    pub neighbour_states: [Option<State>; 7],
    /// The last decision's status ("solved", "deadline", "fallback") and planning time (ms).
    pub planner_status: &'static str,
    pub plan_ms: f64,
    /// The ego's lane as the metrics count lane changes (0 the auxiliary lane, k + 1 main lane
    /// k, -1 the off-ramp, -2 the on-ramp; `i32::MIN` off every lane).
    pub lane: i32,
}

/// How an episode went.
#[derive(Debug, Clone)]
pub struct EpisodeResult {
    pub metrics: EpisodeMetrics,
    pub planner: PlannerStats,
    /// Ego trace, when requested.
    pub trace: Vec<TraceStep>,
    /// SUMO teleports during the episode (background traffic).
    pub teleports: usize,
    /// For a collision: the other vehicle and who detected it ("footprint" or "sumo").
    pub collision_with: Option<(String, &'static str)>,
    /// For a collision: with whom, how, and what happened just before.
    pub collision: Option<CollisionForensics>,
}

/// Why an episode could not be run.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error(transparent)]
    Traci(#[from] crate::traci::TraciError),
    #[error("writing {file}: {source}")]
    Io { file: PathBuf, source: std::io::Error },
    #[error(transparent)]
    World(#[from] crate::traffic::WorldError),
    #[error(transparent)]
    Run(#[from] WorldRunError),
    #[error(transparent)]
    Tool(#[from] crate::tools::ToolError),
    /// The corridor cannot place the ego at its configured start.
    #[error("ego start: {0}")]
    EgoStart(String),
    #[error("no episode is waiting for a decision: call reset first (the last episode has ended or none was started)")]
    NotRunning,
    #[error("SUMO found no room for the ego at s = {s_m:.0} m (main lane {lane}) within {waited_s:.0} s, also after moving the start upstream")]
    NoRoomForEgo { s_m: f64, lane: u8, waited_s: f64 },
}

/// One planning decision for [`EpisodeRunner::step`]: the control held until the next decision
/// and what the episode records about how it was made.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// (a m/s^2, delta_f rad).
    pub control: Control,
    /// Why the planner fell back to its safe manoeuvre (`None`: it did not).
    pub fallback: Option<String>,
    /// Time-averaged Frobenius norm of B_{slot,ego} per slot (0 without a social model).
    pub social_norm: [f64; 7],
    /// Time the planner took (ms).
    pub plan_ms: f64,
    /// The planner's per-step deadline cut its search short.
    pub deadline_cut: bool,
    /// The fallback was a minimal-risk plan (not braking in lane).
    pub minimal_risk: bool,
}

impl Decision {
    /// A bare control (an external policy): no fallback, no social norms, no planning time.
    pub fn control(control: Control) -> Self {
        Self { control, fallback: None, social_norm: [0.0; 7], plan_ms: 0.0, deadline_cut: false, minimal_risk: false }
    }
    /// A planner's outcome that took `plan_ms` to compute.
    pub fn from_plan(plan: &PlanOutcome, plan_ms: f64) -> Self {
        Self {
            control: plan.control,
            fallback: plan.fallback_reason().map(|r| r.to_string()),
            social_norm: std::array::from_fn(|i| plan.social_norms.per_neighbour[i].map_or(0.0, |n| n.b_ego_on_neighbour)),
            plan_ms,
            deadline_cut: plan.stats.deadline_cut,
            minimal_risk: plan.is_minimal_risk(),
        }
    }

    /// The status the forensics record ([`STATUS_SOLVED`], [`STATUS_DEADLINE`], [`STATUS_MINIMAL_RISK`], [`STATUS_FALLBACK`]).
    pub fn status(&self) -> &'static str {
        if self.minimal_risk {
            STATUS_MINIMAL_RISK
        } else if self.fallback.is_some() {
            STATUS_FALLBACK
        } else if self.deadline_cut {
            STATUS_DEADLINE
        } else {
            STATUS_SOLVED
        }
    }
}

/// The state of the episode in progress.
struct Episode<'s> {
    /// Ego centre state (s, v, y, psi).
    x: State,
    ego_length: f64,
    ego_width: f64,
    builder: SceneBuilder<'s>,
    recorder: EpisodeRecorder,
    /// SUMO steps per planning decision.
    plan_every: usize,
    /// SUMO steps of the time limit.
    max_steps: usize,
    /// s of the off-ramp's start (m).
    off_ramp_start: f64,
    control: Control,
    slots: [Option<String>; 7],
    social_norm: [f64; 7],
    trace: Vec<TraceStep>,
    /// Decisions and fallbacks so far (times filled in at the end).
    planner: PlannerStats,
    /// Planning time of each decision (ms).
    step_ms: Vec<f64>,
    /// The last decision's status and time (ms), for traces.
    last_status: (&'static str, f64),
    /// The last seconds' observations and decisions (collision forensics).
    history: History,
    teleports: usize,
    /// The current step's vehicles (ego first).
    observations: Vec<Observation>,
    /// The last step's subscription results.
    out: StepResults,
    /// SUMO steps since the ego was held in place.
    k: usize,
    /// Simulation time at k = 0 (s).
    t_start: f64,
    /// The ego's lane at the current step.
    lane: Option<CorridorLane>,
    /// The scene of the pending decision.
    scene: Option<Scene>,
    /// The scene of the step the episode ended on (its last real state, for the Gymnasium
    /// environment's final observation); nothing reads it for the outcome or the metrics.
    final_scene: Option<Scene>,
    outcome: Option<Outcome>,
    collision_with: Option<(String, &'static str)>,
    collision: Option<CollisionForensics>,
}

/// Runs episodes of one scenario on one SUMO process (reloaded per episode), either whole
/// ([`EpisodeRunner::run`]) or one planning decision at a time ([`EpisodeRunner::reset`],
/// [`EpisodeRunner::step`]).
pub struct EpisodeRunner<'s> {
    scenario: &'s OffRampScenario,
    dir: PathBuf,
    client: Option<Client>,
    episode: Option<Episode<'s>>,
    /// Start episodes from warm states kept here (see [`super::warm`]); `None`: run the warm-up
    /// every episode.
    pub warm_states: Option<WarmStates>,
    /// "SUMO 1.28.0" once asked (part of the warm-state key).
    sumo_version: Option<String>,
    /// The simulation loaded last started from a saved state.
    state_loaded: bool,
    /// Use `sumo-gui` instead of `sumo` (replays).
    pub gui: bool,
    /// Record an ego trace.
    pub record_trace: bool,
    pub metric_settings: MetricSettings,
    /// Ego geometry for the bicycle model.
    pub geom: VehicleGeometry,
}

/// Front-bumper pose in the world frame and the SUMO angle for a Frenet centre state.
fn sumo_pose(corridor: &Corridor, x: &State, length_m: f64) -> (f64, f64, f64) {
    let (s, y, psi) = (x[0], x[2], x[3]);
    let c = corridor.frame.world_from_frenet(s, y);
    let heading = corridor.frame.tangent_angle_at(s) + psi;
    let front = [c[0] + length_m / 2.0 * heading.cos(), c[1] + length_m / 2.0 * heading.sin()];
    (front[0], front[1], corridor.frame.sumo_angle_from_psi(psi, s))
}

/// The centre observation of a TraCI record ([`Observation::from_sumo`], as datasets use it).
pub fn observation(corridor: &Corridor, r: &VehicleRecord) -> Observation {
    let v = SumoVehicle {
        id: &r.id,
        front_x_m: r.x,
        front_y_m: r.y,
        angle_deg: r.angle,
        speed_mps: r.speed,
        accel_mps2: r.acceleration,
        length_m: r.length,
        width_m: r.width,
    };
    Observation::from_sumo(corridor, &v)
}

/// Distance before the off-ramp's start (m) from which a vehicle on an exit lane aims at the
/// ramp itself.
const RAMP_APPROACH_M: f64 = 80.0;

/// How far from the ego's start (m, along its lane) a background vehicle may be for the ego to
/// take its place when SUMO finds no room at the start.
const REPLACE_WITHIN_M: f64 = 60.0;
/// The ego's SUMO minimum gap (m), for its insertion only.
const EGO_INSERTION_MIN_GAP_M: f64 = 0.5;
/// Clearance (m) the ego's place keeps to vehicles beside it, beyond the half widths.
const REPLACE_LATERAL_MARGIN_M: f64 = 0.3;
/// Clearance (m) the ego's place keeps, beyond the half lengths, to a vehicle that overlaps it
/// laterally (one changing lanes, or the leader and follower on its lane).
const REPLACE_LONGITUDINAL_MARGIN_M: f64 = 1.0;
/// How long (steps of 0.1 s) the ego, once in a vacated place, is watched for a lane change
/// into it before the episode starts.
const CUT_IN_WATCH_STEPS: usize = 10;
/// A vehicle this far (m) from its lane's centre is changing lanes.
const CUT_IN_OFFSET_M: f64 = 0.1;
/// Longitudinal window (m, beyond the half lengths) in which a lane change beside the ego counts.
const CUT_IN_LONGITUDINAL_M: f64 = 5.0;
/// Background vehicles whose place is checked, nearest first, before the start moves upstream.
const REPLACE_CANDIDATES: usize = 5;
/// Steps a replacing insertion waits for SUMO to insert the ego at the vacated place.
const REPLACE_WAIT_STEPS: usize = 1;

/// Where to put the ego at once, bypassing SUMO's insertion check: SUMO position of its front
/// bumper (x, y, m), its angle (deg, SUMO's convention), and the edge and lane index as hints.
struct Placement<'a> {
    front_xy: (f64, f64),
    angle_deg: f64,
    edge: &'a str,
    lane_index: i32,
}

/// Adds the ego as `v` (at `placement` if given: moveToXY inserts a vehicle that has not
/// departed yet at that pose, without SUMO's gap check) and steps up to `wait_steps` until SUMO
/// has inserted it: its initial centre state, or None (the ego removed again, one step later) if
/// SUMO did not.
fn try_insert(
    client: &mut Client,
    corridor: &Corridor,
    v: &NewVehicle,
    placement: Option<&Placement>,
    wait_steps: usize,
) -> Result<Option<State>, EpisodeError> {
    client.add_vehicle(EGO_ID, v)?;
    // The ego is driven by the planner, not by SUMO's car-following: a small minimum gap only
    // lets SUMO insert it into a queue (SUMO counts collisions on contact, `collision.mingap-factor 0`).
    client.set_vehicle_min_gap(EGO_ID, EGO_INSERTION_MIN_GAP_M)?;
    if let Some(p) = placement {
        let (x, y) = p.front_xy;
        client.move_to_xy(EGO_ID, p.edge, p.lane_index, x, y, p.angle_deg, move_to_xy::KEEP_ROUTE, move_to_xy::DEFAULT_MATCH_RADIUS_M)?;
    }
    // A vehicle still waiting for insertion answers getters with invalid values: the ego is in
    // once SUMO reports it inserted, in the answer of the step that inserted it (the network's
    // vehicle list, asked after each step, says the same at one more round trip per step).
    client.subscribe_departures()?;
    let mut out = StepResults::new();
    for _ in 0..wait_steps {
        client.step_into(0.0, &mut out)?;
        if out.departed_vehicles().iter().any(|id| id == EGO_ID) {
            client.set_vehicle_speed_mode(EGO_ID, speed_mode::ALL_CHECKS_OFF)?;
            client.set_vehicle_lane_change_mode(EGO_ID, lane_change_mode::NONE)?;
            return Ok(Some(ego_state_now(client, corridor)?));
        }
    }
    client.remove_vehicle(EGO_ID)?;
    client.step()?;
    Ok(None)
}

/// The ego's centre state (s, v, y, psi 0) as SUMO has it now.
fn ego_state_now(client: &mut Client, corridor: &Corridor) -> Result<State, EpisodeError> {
    let (px, py) = client.vehicle_position(EGO_ID)?;
    let rec = VehicleRecord {
        id: EGO_ID.into(),
        x: px,
        y: py,
        speed: client.vehicle_speed(EGO_ID)?,
        angle: client.vehicle_angle(EGO_ID)?,
        length: client.vehicle_length(EGO_ID)?,
        width: client.vehicle_width(EGO_ID)?,
        ..VehicleRecord::default()
    };
    let o = observation(corridor, &rec);
    Ok(State::new(o.s, o.v, o.y, 0.0))
}

/// Whether a vehicle on `lanes` within [`REPLACE_WITHIN_M`] of the ego is changing lanes
/// (SUMO's lateral offset from its lane's centre above [`CUT_IN_OFFSET_M`]) while it overlaps
/// the ego's place longitudinally: one that began a change into the place the ego took (the
/// vacated gap invited it) completes it whatever is there.
fn lane_change_beside_ego(client: &mut Client, corridor: &Corridor, lanes: &[String]) -> Result<bool, EpisodeError> {
    let (s0, _, ego_length, _) = frenet_box(corridor, &client.vehicle_outlines(&[EGO_ID])?[0]);
    let others: Vec<String> = client.lanes_vehicle_ids(lanes)?.into_iter().flatten().filter(|id| id != EGO_ID).collect();
    let offsets = client.vehicle_lateral_lane_positions(&others)?;
    let changing: Vec<&String> = others.iter().zip(offsets).filter(|(_, off)| off.abs() > CUT_IN_OFFSET_M).map(|(id, _)| id).collect();
    Ok(client.vehicle_outlines(&changing)?.iter().any(|rec| {
        let (s, _, length, _) = frenet_box(corridor, rec);
        (s - s0).abs() < 0.5 * (ego_length + length) + CUT_IN_LONGITUDINAL_M
    }))
}

/// The background vehicles on `lane` within [`REPLACE_WITHIN_M`] of `pos_m` (m along the
/// lane), nearest first: (id, position m, speed m/s).
fn nearest_on_lane(client: &mut Client, lane: &str, pos_m: f64) -> Result<Vec<(String, f64, f64)>, EpisodeError> {
    let ids: Vec<String> = client.lane_vehicle_ids(lane)?.into_iter().filter(|id| id != EGO_ID).collect();
    let positions = client.vehicle_lane_positions(&ids)?;
    let (ids, positions): (Vec<String>, Vec<f64>) = ids.into_iter().zip(positions).filter(|(_, pos)| (pos - pos_m).abs() <= REPLACE_WITHIN_M).unzip();
    let speeds = client.vehicle_speeds(&ids)?;
    let mut near: Vec<(String, f64, f64)> = ids.into_iter().zip(positions).zip(speeds).map(|((id, pos), speed)| (id, pos, speed)).collect();
    near.sort_by(|a, b| (a.1 - pos_m).abs().total_cmp(&(b.1 - pos_m).abs()).then_with(|| a.0.cmp(&b.0)));
    Ok(near)
}

/// A vehicle's centre in the corridor's frame: (s, y, length, width), m.
fn frenet_box(corridor: &Corridor, rec: &VehicleRecord) -> (f64, f64, f64, f64) {
    let o = observation(corridor, rec);
    (o.s, o.y, rec.length, rec.width)
}

/// Whether the ego (length, width m) can take `taken`'s place: no other vehicle on `lanes`
/// (the lane and those beside it) overlaps that place laterally with [`REPLACE_LATERAL_MARGIN_M`]
/// or longitudinally with [`REPLACE_LONGITUDINAL_MARGIN_M`]. A vehicle changing lanes into or out of
/// the place (SUMO completes a started change whatever is beside it) makes it unclear.
/// SUMO is asked in a few round trips whatever the number of vehicles (nothing moves between
/// them: no step is taken).
fn place_is_clear(client: &mut Client, corridor: &Corridor, lanes: &[String], taken: &str, ego: (f64, f64)) -> Result<bool, EpisodeError> {
    let (s0, y0, _, _) = frenet_box(corridor, &client.vehicle_outlines(&[taken])?[0]);
    let (ego_length, ego_width) = ego;
    let taken_pos = client.vehicle_lane_position(taken)?;
    let others: Vec<String> = client.lanes_vehicle_ids(lanes)?.into_iter().flatten().filter(|id| id != taken && id != EGO_ID).collect();
    let positions = client.vehicle_lane_positions(&others)?;
    let near: Vec<&String> = others.iter().zip(positions).filter(|(_, pos)| (pos - taken_pos).abs() <= REPLACE_WITHIN_M).map(|(id, _)| id).collect();
    let clear = client.vehicle_outlines(&near)?.iter().all(|rec| {
        let (s, y, length, width) = frenet_box(corridor, rec);
        let overlaps_s = (s - s0).abs() < 0.5 * (ego_length + length) + REPLACE_LONGITUDINAL_MARGIN_M;
        let overlaps_y = (y - y0).abs() < 0.5 * (ego_width + width) + REPLACE_LATERAL_MARGIN_M;
        !(overlaps_s && overlaps_y)
    });
    Ok(clear)
}

/// The centre (Frenet y) of the lane the route wants at (s, y): approaching the off-ramp on a
/// lane that leads to it, the ramp; on another lane that leads to the exit, that lane;
/// elsewhere the exit lane nearest to the ego, so planners head right lane by lane.
pub fn route_lane_y(corridor: &Corridor, s: f64, y: f64) -> f64 {
    let current = nearest_lane(corridor, s, y);
    if current == Some(CorridorLane::OffRamp) {
        return corridor.lane_centre_y(CorridorLane::OffRamp, s).unwrap_or(y);
    }
    let on_exit_lane = current.is_some_and(|l| corridor.leads_to_exit(l, s));
    if let Some((ramp_start, _)) = corridor.lane_range(CorridorLane::OffRamp) {
        if on_exit_lane && s >= ramp_start - RAMP_APPROACH_M {
            if let Some(y_ramp) = corridor.lane_centre_y(CorridorLane::OffRamp, s.max(ramp_start + 1.0)) {
                return y_ramp;
            }
        }
    }
    if on_exit_lane {
        return current.and_then(|l| corridor.lane_centre_y(l, s)).unwrap_or(y);
    }
    corridor
        .freeway_lanes()
        .filter(|&l| corridor.leads_to_exit(l, s))
        .filter_map(|l| corridor.lane_centre_y(l, s))
        .min_by(|a, b| (a - y).abs().total_cmp(&(b - y).abs()))
        .unwrap_or_else(|| corridor.lane_centre_y(CorridorLane::Main(0), s).unwrap_or(1.83))
}

/// Success once the ego's centre is on the off-ramp; a missed exit once it is
/// `missed_exit_margin_m` past the ramp's start without being on it; else still going.
pub fn route_outcome(lane: Option<CorridorLane>, s: f64, off_ramp_start_s: f64, missed_exit_margin_m: f64) -> Option<Outcome> {
    if lane == Some(CorridorLane::OffRamp) {
        Some(Outcome::Success)
    } else if s > off_ramp_start_s + missed_exit_margin_m {
        Some(Outcome::Failure(FailureReason::MissedExit))
    } else {
        None
    }
}

impl Episode<'_> {
    /// Reads the current step's vehicles into `observations` (the ego from its own exact state,
    /// the others from the context subscription) and the scene builder.
    fn observe_step(&mut self, corridor: &Corridor, t_now: f64) {
        let x = self.x;
        self.observations.clear();
        self.observations.push(Observation {
            id: EGO_ID.into(),
            s: x[0],
            y: x[2],
            v: x[1],
            psi: x[3],
            a: self.control[0],
            length_m: self.ego_length,
            width_m: self.ego_width,
        });
        if let Some(ctx) = self.out.contexts().first() {
            self.observations.extend(ctx.vehicles().iter().filter(|r| r.id != EGO_ID).map(|r| observation(corridor, r)));
        }
        self.builder.push_step(t_now, &self.observations);
    }

    /// The scene of the current step with its own slot assignment (the pending decision's slots
    /// are left as they are).
    fn scene_now(&mut self, corridor: &Corridor) -> Scene {
        let route_y = route_lane_y(corridor, self.x[0], self.x[2]);
        let slots = self.builder.assign_slots(EGO_ID).unwrap_or_default();
        self.builder.scene_for_slots(&slots, route_y)
    }
}

impl<'s> EpisodeRunner<'s> {
    /// A runner that keeps its route files in `dir`.
    pub fn new(scenario: &'s OffRampScenario, dir: &Path) -> Self {
        Self {
            scenario,
            dir: dir.to_path_buf(),
            client: None,
            episode: None,
            warm_states: None,
            sumo_version: None,
            state_loaded: false,
            gui: false,
            record_trace: false,
            metric_settings: MetricSettings { dt_s: scenario.world.spec.step_length_s, ..MetricSettings::default() },
            geom: VehicleGeometry::default(),
        }
    }

    /// Writes the route file of (case, seed) and returns the SUMO arguments.
    fn prepare(&self, case_name: &str, seed: u64) -> Result<Vec<String>, EpisodeError> {
        let world = &self.scenario.world;
        let case = world.case(case_name)?;
        let ep = &self.scenario.spec.episode;
        let end = ep.warmup_s + ep.insert_timeout_s + ep.time_limit_s + 30.0;
        let purpose = RunPurpose::Episode { lateral_resolution_m: ep.lateral_resolution_m };
        Ok(WorldRun::of_case(world, case, seed, end, purpose).prepare(&self.dir)?.args())
    }

    fn client(&mut self, args: &[String]) -> Result<&mut Client, EpisodeError> {
        // SUMO keeps options of earlier loads that a new load does not name, `--load-state` among
        // them: a simulation without a state after one with a state needs a fresh process.
        let with_state = args.iter().any(|a| a == "--load-state");
        if self.state_loaded && !with_state {
            if let Some(c) = self.client.take() {
                let _ = c.close();
            }
        }
        self.state_loaded = with_state;
        match &mut self.client {
            Some(c) => {
                if let Err(e) = c.load(args) {
                    self.client = None;
                    return Err(e.into());
                }
            }
            None => {
                let binary = if self.gui { crate::tools::sumo_binary()?.with_file_name("sumo-gui") } else { crate::tools::sumo_binary()? };
                self.client = Some(launch(&LaunchOptions::with_binary(binary, args.iter().cloned()))?);
            }
        }
        Ok(self.client.as_mut().expect("client present"))
    }

    /// The warm-state key of (case, seed) run with `args` (asks SUMO its version once).
    fn warm_key(&mut self, case: &str, seed: u64, args: &[String], cache: &WarmStates) -> Result<WarmKey, EpisodeError> {
        if self.sumo_version.is_none() {
            let v = self.client(args)?.version()?;
            self.sumo_version = Some(v.sumo);
        }
        let version = self.sumo_version.clone().unwrap_or_default();
        WarmKey::new(&version, case, seed, self.scenario.spec.episode.warmup_s, args)
            .map_err(|source| EpisodeError::Io { file: cache.dir().to_path_buf(), source })
    }

    /// The SUMO command line, without TraCI, that simulates what an episode of (case, seed)
    /// simulates: its warm state loaded, then `sim_s` (s) more. For `mpcformer bench sweep`'s
    /// SUMO-alone row; the state must already be in [`EpisodeRunner::warm_states`] (a sweep with
    /// that cache saved it). The route files stay in this runner's folder.
    pub fn sumo_alone_args(&mut self, case: &str, seed: u64, sim_s: f64) -> anyhow::Result<Vec<String>> {
        let cache = self.warm_states.clone().ok_or_else(|| anyhow::anyhow!("SUMO alone runs from warm states: none set"))?;
        let args = self.prepare(case, seed)?;
        let key = self.warm_key(case, seed, &args, &cache)?;
        let warm::Lookup::Hit(state) = cache.lookup(&key) else {
            anyhow::bail!("no warm state of case {case}, seed {seed} in {}", cache.dir().display());
        };
        let warmup_s = self.scenario.spec.episode.warmup_s;
        let mut out = warm::load_args(&args, &state, warmup_s);
        warm::set_option(&mut out, "--end", &(warmup_s + sim_s).to_string());
        Ok(out)
    }

    /// Loads the traffic of `args` warmed up to the scenario's warm-up time: by running the
    /// warm-up, or, with warm states, from the state of (case, seed), saved first if missing.
    fn warm_up(&mut self, case: &str, seed: u64, args: &[String]) -> Result<(), EpisodeError> {
        let warmup_s = self.scenario.spec.episode.warmup_s;
        let io = |file: PathBuf| move |source| EpisodeError::Io { file, source };
        let Some(cache) = self.warm_states.clone() else {
            // Without a cache the warm-up still goes through a saved state: SUMO's state does not
            // keep lane changes in progress (`--lanechange.duration`), so a simulation continued
            // from its state differs from one that ran on; the same round trip in both paths
            // gives the same traffic with or without warm states.
            let mut warm_args = args.to_vec();
            warm_args.extend(warm::SAVE_ARGS.iter().map(|s| s.to_string()));
            let state = self.dir.join("warm_up.state.xml.gz");
            let client = self.client(&warm_args)?;
            client.step_into(warmup_s, &mut StepResults::new())?;
            client.save_state(&state)?;
            let client = self.client(&warm::load_args(args, &state, warmup_s))?;
            client.step_into(warmup_s, &mut StepResults::new())?;
            std::fs::remove_file(&state).map_err(io(state.clone()))?;
            return Ok(());
        };
        let key = self.warm_key(case, seed, args, &cache)?;
        let rebuild = match cache.lookup(&key) {
            warm::Lookup::Hit(state) => Ok(state),
            warm::Lookup::Miss => Err(None),
            warm::Lookup::Bad { state, why } => Err(Some((state, why))),
        };
        let state = match rebuild {
            Ok(state) => state,
            Err(bad) => {
                if let Some((state, why)) = bad {
                    eprintln!("warm state {} of case {case}, seed {seed}: {why}; rebuilding it", state.display());
                }
                let mut warm_args = args.to_vec();
                warm_args.extend(warm::SAVE_ARGS.iter().map(|s| s.to_string()));
                let client = self.client(&warm_args)?;
                client.step_into(warmup_s, &mut StepResults::new())?;
                let scratch = cache.scratch_file(&key).map_err(io(cache.dir().to_path_buf()))?;
                let at = scratch.path().to_path_buf();
                client.save_state(&at)?;
                cache.commit(&key, scratch).map_err(io(at))?
            }
        };
        let client = self.client(&warm::load_args(args, &state, warmup_s))?;
        // A load keeps TraCI's step target of the previous simulation; a step to the state's own
        // time resets it without advancing (else the next one-step commands do nothing).
        client.step_into(warmup_s, &mut StepResults::new())?;
        Ok(())
    }

    /// Inserts the ego at its start and returns its initial centre state. Where SUMO finds no
    /// room there within a quarter of the insertion time-out (in a queue no gap is as long as
    /// SUMO's insertion check asks), the ego takes the place of the background vehicle nearest to
    /// the start on its lane (within [`REPLACE_WITHIN_M`]), which is removed: the ego is put
    /// there by moveToXY (no gap check), its centre where that vehicle's was, at its speed (never
    /// above the lane's limit). If there is none, the start moves 20 m upstream and both are
    /// tried again, up to four times.
    fn insert_ego(&mut self) -> Result<State, EpisodeError> {
        let corridor = &self.scenario.world.corridor;
        let start = corridor.spec.ego_start;
        let ep = self.scenario.spec.episode;
        let step = self.scenario.world.spec.step_length_s;
        let lane = CorridorLane::Main(start.main_lane);
        let client = self.client.as_mut().expect("client started");
        let tries = 4;
        let wait_steps = ((ep.insert_timeout_s / tries as f64) / step).ceil() as usize;
        for attempt in 0..tries {
            let s0 = start.s_m - 20.0 * attempt as f64;
            let sumo_lane = corridor
                .sumo_lane_at(lane, s0)
                .ok_or_else(|| EpisodeError::EgoStart(format!("the corridor has no {lane} at the ego start s = {s0} m")))?
                .to_string();
            let (edge, index) = sumo_lane.rsplit_once('_').ok_or_else(|| EpisodeError::EgoStart(format!("odd lane id {sumo_lane}")))?;
            let (_, s_begin, _) = corridor
                .main_edges_in(s0 - 0.01, s0 + 0.01)
                .into_iter()
                .find(|(e, _, _)| e == edge)
                .ok_or_else(|| EpisodeError::EgoStart(format!("edge {edge} not on the main line")))?;
            let mut v = NewVehicle::on_route("main_off");
            v.depart_lane = index.to_string();
            let pos = (s0 - s_begin).max(0.0);
            v.depart_pos = format!("{pos:.2}");
            // The mean speed on the lane: the ego joins the traffic's flow.
            v.depart_speed = "avg".into();
            if let Some(x) = try_insert(client, corridor, &v, None, wait_steps)? {
                return Ok(x);
            }
            let ego_length = client.vehicle_type_param(&v.type_id, TypeParam::Length)?;
            let ego_width = client.vehicle_type_param(&v.type_id, TypeParam::Width)?;
            let lanes: Vec<String> = [start.main_lane.checked_sub(1), Some(start.main_lane), start.main_lane.checked_add(1)]
                .into_iter()
                .flatten()
                .filter_map(|l| corridor.sumo_lane_at(CorridorLane::Main(l), s0).map(str::to_string))
                .collect();
            // Each candidate taken is removed; a place that a lane change then cuts into is
            // given up (the ego removed again) and the next nearest tried.
            for _ in 0..REPLACE_CANDIDATES {
                let mut chosen = None;
                for (id, their_pos, their_speed) in nearest_on_lane(client, &sumo_lane, pos)?.into_iter().take(REPLACE_CANDIDATES) {
                    if place_is_clear(client, corridor, &lanes, &id, (ego_length, ego_width))? {
                        chosen = Some((id, their_pos, their_speed));
                        break;
                    }
                }
                let Some((id, their_pos, their_speed)) = chosen else {
                    break;
                };
                let their_length = client.vehicle_length(&id)?;
                let (fx, fy) = client.vehicle_position(&id)?;
                let angle_deg = client.vehicle_angle(&id)?;
                client.remove_vehicle(&id)?;
                // The ego's centre where that vehicle's was: its front moves by half the length
                // difference along the heading (SUMO's angle: clockwise from north).
                let shift = 0.5 * (ego_length - their_length);
                let heading = angle_deg.to_radians();
                let front_xy = (fx + shift * heading.sin(), fy + shift * heading.cos());
                v.depart_pos = format!("{:.2}", (their_pos + shift).max(0.0));
                // SUMO refuses a departure faster than the lane allows the ego.
                let limit = client.lane_max_speed(&sumo_lane)?;
                v.depart_speed = format!("{:.3}", their_speed.min(limit));
                let lane_index: i32 = index.parse().map_err(|_| EpisodeError::EgoStart(format!("odd lane id {sumo_lane}")))?;
                let placement = Placement { front_xy, angle_deg, edge, lane_index };
                if try_insert(client, corridor, &v, Some(&placement), REPLACE_WAIT_STEPS)?.is_none() {
                    continue;
                }
                let mut cut_in = false;
                for _ in 0..CUT_IN_WATCH_STEPS {
                    if lane_change_beside_ego(client, corridor, &lanes)? {
                        cut_in = true;
                        break;
                    }
                    client.step()?;
                }
                if !cut_in && !lane_change_beside_ego(client, corridor, &lanes)? {
                    return ego_state_now(client, corridor);
                }
                client.remove_vehicle(EGO_ID)?;
                client.step()?;
            }
        }
        Err(EpisodeError::NoRoomForEgo { s_m: start.s_m, lane: start.main_lane, waited_s: ep.insert_timeout_s })
    }

    /// Starts an episode of `case` with `seed`: SUMO loaded with the case's traffic, warmed up,
    /// the ego inserted and held for one step, then run up to the first planning decision (see
    /// [`EpisodeRunner::scene`]), or to its outcome if it ends before that.
    pub fn reset(&mut self, case: &str, seed: u64) -> Result<(), EpisodeError> {
        self.episode = None;
        let args = self.prepare(case, seed)?;
        let scenario = self.scenario;
        let ep = scenario.spec.episode;
        let corridor = &scenario.world.corridor;
        let step = scenario.world.spec.step_length_s;
        self.warm_up(case, seed, &args)?;
        let mut x = self.insert_ego()?;
        let client = self.client.as_mut().expect("client started");
        let (ego_length, ego_width) = (client.vehicle_length(EGO_ID)?, client.vehicle_width(EGO_ID)?);
        client.subscribe_vehicle_context(EGO_ID, ep.context_range_m, &VehicleVar::SCENE, &[])?;
        client.subscribe_simulation_events()?;
        // One step with the ego held at its state, so the first scene already has its neighbours.
        let mut out = StepResults::new();
        x = bicycle::step(&self.geom, &x, &Control::zeros(), step);
        let (fx, fy, angle) = sumo_pose(corridor, &x, ego_length);
        client.move_to_xy(
            EGO_ID,
            move_to_xy::NO_EDGE,
            move_to_xy::NO_LANE,
            fx,
            fy,
            angle,
            move_to_xy::EXACT_POSITION,
            move_to_xy::DEFAULT_MATCH_RADIUS_M,
        )?;
        client.set_vehicle_speed(EGO_ID, x[1])?;
        client.step_into(0.0, &mut out)?;
        let t_start = client.time()?;
        self.episode = Some(Episode {
            x,
            ego_length,
            ego_width,
            builder: SceneBuilder::new(corridor, SceneBuilderSettings { neighbour_range_m: ep.neighbour_range_m, sim_step_s: step }),
            recorder: EpisodeRecorder::new(self.metric_settings),
            plan_every: (ep.planning_interval_s / step).round() as usize,
            max_steps: (ep.time_limit_s / step).round() as usize,
            off_ramp_start: corridor.lane_range(CorridorLane::OffRamp).map(|r| r.0).unwrap_or(f64::INFINITY),
            control: Control::zeros(),
            slots: Default::default(),
            social_norm: [0.0; 7],
            trace: Vec::new(),
            planner: PlannerStats::default(),
            step_ms: Vec::new(),
            last_status: (STATUS_SOLVED, 0.0),
            history: History::default(),
            teleports: 0,
            observations: Vec::new(),
            out,
            k: 0,
            t_start,
            lane: None,
            scene: None,
            final_scene: None,
            outcome: None,
            collision_with: None,
            collision: None,
        });
        self.advance()
    }

    /// The scene of the pending planning decision; `None` before [`EpisodeRunner::reset`] and
    /// once the episode has ended.
    pub fn scene(&self) -> Option<&Scene> {
        self.episode.as_ref().and_then(|e| e.scene.as_ref())
    }

    /// The scene of the step the episode ended on (the ego and its neighbour slots as they
    /// were then); `None` while the episode runs and before [`EpisodeRunner::reset`].
    pub fn final_scene(&self) -> Option<&Scene> {
        self.episode.as_ref().filter(|e| e.outcome.is_some()).and_then(|e| e.final_scene.as_ref())
    }

    /// The vehicles SUMO reported at the current step (the ego first, from its own exact state;
    /// centres in the corridor's Frenet frame), empty before [`EpisodeRunner::reset`].
    pub fn observations(&self) -> &[Observation] {
        self.episode.as_ref().map_or(&[], |e| e.observations.as_slice())
    }

    /// The ego's exact centre state (s, v, y, psi) now; `None` before [`EpisodeRunner::reset`].
    pub fn ego_state(&self) -> Option<State> {
        self.episode.as_ref().map(|e| e.x)
    }

    /// The episode's outcome once it has ended (`None` while it runs or before a reset).
    pub fn outcome(&self) -> Option<Outcome> {
        self.episode.as_ref().and_then(|e| e.outcome)
    }

    /// The process id of the running SUMO (fault injection in tests, diagnostics).
    pub fn sumo_pid(&self) -> Option<u32> {
        self.client.as_ref().and_then(|c| c.sumo_pid())
    }

    /// Simulation steps (0.1 s) since the ego's insertion.
    pub fn steps(&self) -> usize {
        self.episode.as_ref().map_or(0, |e| e.k)
    }

    /// Applies one planning decision: `decision.control` is held over the planning interval's
    /// SUMO steps (the ego integrated by the bicycle model and written back each 0.1 s step),
    /// then the episode runs to the next decision or to its outcome. Returns the outcome when
    /// the episode ended, `None` when a new decision is pending.
    pub fn step(&mut self, decision: &Decision) -> Result<Option<Outcome>, EpisodeError> {
        let e = self.episode.as_mut().ok_or(EpisodeError::NotRunning)?;
        if e.outcome.is_some() || e.scene.take().is_none() {
            return Err(EpisodeError::NotRunning);
        }
        e.planner.count_plan(decision.fallback.clone());
        if decision.deadline_cut {
            e.planner.deadline_cuts += 1;
        }
        e.step_ms.push(decision.plan_ms);
        e.last_status = (decision.status(), decision.plan_ms);
        e.history.push_decision(e.t_start + e.k as f64 * self.scenario.world.spec.step_length_s, decision.status());
        e.control = decision.control;
        e.social_norm = decision.social_norm;
        if let Err(err) = self.sub_step().and_then(|_| self.advance()) {
            // SUMO may be gone or out of step with the episode: the next reset starts afresh.
            self.episode = None;
            if let Some(c) = self.client.take() {
                let _ = c.close();
            }
            return Err(err);
        }
        Ok(self.outcome())
    }

    /// Ends the episode and returns its result (the ego is removed from SUMO); `None` while it
    /// has no outcome yet.
    pub fn finish(&mut self) -> Option<EpisodeResult> {
        let e = self.episode.take_if(|e| e.outcome.is_some())?;
        let outcome = e.outcome.expect("checked");
        let metrics = e.recorder.finish(outcome);
        let mut planner = e.planner;
        planner.set_times(&e.step_ms);
        // Leave the network clean for the next episode (the next load resets it anyway).
        if let Some(c) = self.client.as_mut() {
            let _ = c.remove_vehicle(EGO_ID);
        }
        Some(EpisodeResult { metrics, planner, trace: e.trace, teleports: e.teleports, collision_with: e.collision_with, collision: e.collision })
    }

    /// Runs one episode of `case` with `seed` under `planner`: [`EpisodeRunner::reset`], then
    /// one [`EpisodeRunner::step`] per planning decision.
    pub fn run(&mut self, case: &str, seed: u64, planner: &mut dyn Planner) -> Result<EpisodeResult, EpisodeError> {
        self.reset(case, seed)?;
        planner.reset();
        while let Some(scene) = self.scene() {
            let t0 = Instant::now();
            let plan = planner.plan(scene);
            let decision = Decision::from_plan(&plan, t0.elapsed().as_secs_f64() * 1e3);
            self.step(&decision)?;
        }
        Ok(self.finish().expect("an episode without a pending decision has ended"))
    }

    /// Observes the current step, classifies it, and either stops at a planning decision or
    /// at an outcome, or advances SUMO by a step; repeats until one of the two.
    fn advance(&mut self) -> Result<(), EpisodeError> {
        let scenario = self.scenario;
        let corridor = &scenario.world.corridor;
        let ep = scenario.spec.episode;
        let step = scenario.world.spec.step_length_s;
        loop {
            let e = self.episode.as_mut().expect("episode running");
            let client = self.client.as_mut().expect("client started");
            let x = e.x;
            let t_now = e.t_start + e.k as f64 * step;
            if e.k >= e.max_steps {
                e.outcome = Some(Outcome::Failure(FailureReason::Timeout));
                // The final scene only: the time limit is checked before the step's outcomes,
                // as always (the history and the outcome do not see this step).
                e.observe_step(corridor, t_now);
                e.final_scene = Some(e.scene_now(corridor));
                return Ok(());
            }
            // The scene as SUMO has it now, with the ego from its own (exact) state.
            e.observe_step(corridor, t_now);
            e.history.push_step(t_now, &e.observations);

            // Outcomes of the current state.
            let ego_fp = Footprint { x: x[0], y: x[2], heading: x[3], length_m: e.ego_length, width_m: e.ego_width };
            let hit_by_footprint = e.observations[1..]
                .iter()
                .find(|o| ego_fp.overlaps(&Footprint { x: o.s, y: o.y, heading: o.psi, length_m: o.length_m, width_m: o.width_m }))
                .map(|o| (o.id.clone(), "footprint"));
            let colliding = e.out.colliding_vehicles();
            let sumo_says_collision = if colliding.iter().any(|i| i == EGO_ID) {
                // SUMO's own report says who ran into whom.
                let detail = client.collisions()?.into_iter().find(|c| c.collider == EGO_ID || c.victim == EGO_ID);
                Some(match &detail {
                    Some(c) if c.collider == EGO_ID => (c.victim.clone(), "sumo: the ego ran into it"),
                    Some(c) => (c.collider.clone(), "sumo: it ran into the ego"),
                    None => (colliding.iter().find(|i| *i != EGO_ID).cloned().unwrap_or_default(), "sumo"),
                })
            } else {
                None
            };
            e.teleports += e.out.teleport_starting_vehicles().len();
            e.lane = nearest_lane(corridor, x[0], x[2]);
            if let Some(hit) = hit_by_footprint.or(sumo_says_collision) {
                e.outcome = Some(Outcome::Collision);
                e.collision = Some(e.history.forensics(corridor, t_now, &e.observations[0], &hit.0, hit.1));
                e.collision_with = Some(hit);
                e.final_scene = Some(e.scene_now(corridor));
                return Ok(());
            }
            if let Some(o) = route_outcome(e.lane, x[0], e.off_ramp_start, ep.missed_exit_margin_m) {
                e.outcome = Some(o);
                e.final_scene = Some(e.scene_now(corridor));
                return Ok(());
            }
            if e.k.is_multiple_of(e.plan_every) {
                let route_y = route_lane_y(corridor, x[0], x[2]);
                e.slots = e.builder.assign_slots(EGO_ID).unwrap_or_default();
                e.scene = Some(e.builder.scene_for_slots(&e.slots, route_y));
                return Ok(());
            }
            self.sub_step()?;
        }
    }

    /// Records the metrics of the current step, moves the ego under the current control and
    /// lets SUMO advance by one step.
    fn sub_step(&mut self) -> Result<(), EpisodeError> {
        let corridor = &self.scenario.world.corridor;
        let step = self.scenario.world.spec.step_length_s;
        let e = self.episode.as_mut().expect("episode running");
        let client = self.client.as_mut().expect("client started");
        let x = e.x;
        let leader_gap = e.slots[crate::scene::slot::FV]
            .as_ref()
            .and_then(|id| e.observations.iter().find(|o| &o.id == id))
            .map(|l| l.s - x[0] - (l.length_m + e.ego_length) / 2.0);
        let (lane_index, offset) = match e.lane {
            Some(l) => {
                let idx = match l {
                    CorridorLane::Main(k) => k as i32 + 1,
                    CorridorLane::Aux => 0,
                    CorridorLane::OffRamp => -1,
                    CorridorLane::OnRamp => -2,
                };
                (idx, corridor.lane_centre_y(l, x[0]).map_or(f64::INFINITY, |c| x[2] - c))
            }
            None => (i32::MIN, f64::INFINITY),
        };
        let met = super::met::traffic_sample(corridor, &e.observations[0], &e.observations[1..], e.lane, offset, self.metric_settings.settle_m);
        e.recorder.push_with_traffic(x[0], x[1], leader_gap, lane_index, offset, &met);
        if self.record_trace {
            e.trace.push(TraceStep {
                time_s: e.t_start + e.k as f64 * step,
                ego: x,
                control: e.control,
                slots: e.slots.clone(),
                social_norm: e.social_norm,
                neighbour_states: std::array::from_fn(|i| {
                    e.slots[i].as_ref().and_then(|id| e.observations.iter().find(|o| &o.id == id)).map(|o| State::new(o.s, o.v, o.y, o.psi))
                }),
                planner_status: e.last_status.0,
                plan_ms: e.last_status.1,
                lane: lane_index,
            });
        }

        // Move the ego and let SUMO advance.
        let mut u = e.control;
        if x[1] + u[0] * step < 0.0 {
            u[0] = -x[1] / step;
        }
        e.x = bicycle::step(&self.geom, &x, &u, step);
        let (fx, fy, angle) = sumo_pose(corridor, &e.x, e.ego_length);
        // Pose and speed travel with the step: one round trip per 0.1 s.
        client.queue_pose_and_speed(EGO_ID, fx, fy, angle, move_to_xy::EXACT_POSITION, move_to_xy::DEFAULT_MATCH_RADIUS_M, e.x[1].max(0.0));
        client.step_into(0.0, &mut e.out)?;
        e.k += 1;
        Ok(())
    }

    /// Closes SUMO (waits for it to exit).
    pub fn close(mut self) {
        if let Some(c) = self.client.take() {
            let _ = c.close();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::road::us101_corridor_file;

    #[test]
    fn outcomes_from_constructed_positions() {
        let c = Corridor::load(&us101_corridor_file()).unwrap();
        let start = c.lane_range(CorridorLane::OffRamp).unwrap().0;
        let on = |s: f64, y: f64| route_outcome(nearest_lane(&c, s, y), s, start, 40.0);
        assert_eq!(on(start + 10.0, -1.83), Some(Outcome::Success), "centre on the ramp");
        assert_eq!(on(start - 50.0, -1.83), None, "still on the auxiliary lane");
        assert_eq!(on(start + 10.0, 1.83), None, "beside the ramp, can still take it");
        assert_eq!(on(start + 41.0, 1.83), Some(Outcome::Failure(FailureReason::MissedExit)));
        assert_eq!(on(start + 41.0, 9.15), Some(Outcome::Failure(FailureReason::MissedExit)));
    }

    #[test]
    fn the_route_heads_right_lane_by_lane_then_onto_the_ramp() {
        let c = Corridor::load(&us101_corridor_file()).unwrap();
        let start = c.lane_range(CorridorLane::OffRamp).unwrap().0;
        // From main lane 3 the route lane is main lane 0, the option lane.
        assert!((route_lane_y(&c, -150.0, 12.81) - 1.83).abs() < 1e-6);
        // On main lane 0 far upstream: stay.
        assert!((route_lane_y(&c, 0.0, 1.83) - 1.83).abs() < 1e-6);
        // On main lane 0 or the auxiliary lane near the ramp: the ramp.
        assert!((route_lane_y(&c, start - 30.0, 1.83) + 1.83).abs() < 1e-6);
        assert!((route_lane_y(&c, start - 30.0, -1.83) + 1.83).abs() < 1e-6);
    }

    #[test]
    fn sumo_pose_and_observation_are_inverse() {
        let c = Corridor::load(&us101_corridor_file()).unwrap();
        let x = State::new(120.0, 12.0, 5.0, 0.05);
        let (fx, fy, angle) = sumo_pose(&c, &x, 4.5);
        let rec = VehicleRecord { id: "e".into(), x: fx, y: fy, angle, speed: 12.0, length: 4.5, width: 1.8, ..VehicleRecord::default() };
        let o = observation(&c, &rec);
        assert!((o.s - 120.0).abs() < 1e-6 && (o.y - 5.0).abs() < 1e-6 && (o.psi - 0.05).abs() < 1e-9, "{o:?}");
    }
}
