//! Flying testing manoeuvres (`--maneuvers fly` *and* `[maneuvers.fly]
//! enabled = true`): the chosen candidate's trajectory streamed to the
//! autopilot as SET_POSITION_TARGET_GLOBAL_INT setpoints — or, to
//! ArduPlane, whose GUIDED flies no position targets, as its bank-angle
//! schedule (SET_ATTITUDE_TARGET, the roll forced), altitude profile and,
//! in a speed change, airspeed profile ([`mavins_link::plane_guided`]) —
//! inside the safety model of
//! docs/SAFETY.md. Pure (no I/O, no clock): the node feeds it the
//! autopilot's HEARTBEAT, RC_CHANNELS, GCS commands and the estimator's
//! output, and sends what it returns.
//!
//! A manoeuvre starts only when every check passes: enabled twice (config
//! and command line), a HEARTBEAT from the autopilot younger than
//! `heartbeat_timeout_s` (on a signed command path only signed frames
//! arrive), armed, in GUIDED (ArduPilot) / OFFBOARD (PX4), the estimator
//! navigating with GPS and σ_h ≤ `max_sigma_h_m`, the candidate inside the
//! envelope limits, and its whole trajectory inside the geofence (radius
//! around home, height band). It aborts on a mode change, disarming, a stick
//! moved by more than `rc_deadband_us` from where it was at the start, an
//! RC_CHANNELS_OVERRIDE from anyone, the HEARTBEAT timing out, the vehicle
//! leaving the fence or band, the estimator degrading, the vehicle not
//! following (the tracking watchdog: off the plan beyond
//! `max_track_error_m` or `max_heading_error_deg` for 2 s), the autopilot
//! refusing one of the manoeuvre's commands (ArduPlane's airspeed target),
//! or a GCS command (MAV_CMD_DO_PAUSE_CONTINUE with param1 = 0 to our
//! component, or a MAV_CMD_DO_SET_MODE from a GCS). One manoeuvre per
//! engagement: after it, or after an abort, nothing more is sent until the
//! vehicle has left GUIDED/OFFBOARD and the pilot engages it again.
//!
//! Hand-back: a manoeuvre that ends, or an abort we decide (fence, estimator,
//! tracking, a refused command, GCS pause), switches the vehicle to its hold mode (ArduPilot LOITER /
//! Rover HOLD, PX4 Hold); an abort the pilot caused (mode change, stick,
//! override, disarm) sends nothing; on a link loss nothing can be sent and
//! the autopilot's own setpoint-timeout failsafe acts.

use mavins_core::attitude::euler_from_quat;
use mavins_core::estimator::{Health, NavOutput, Phase};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::kinematics::TangentTrajectory;
use mavins_core::maneuver::{Candidate, EnvelopeLimits};
use mavins_link::autopilot::{Airframe, Stack};
use mavins_link::command::{self, GlobalSetpoint, Steering};
use mavins_link::dialect::{MavCmd, MavResult, MavSeverity};
use mavins_link::plane_guided;
use mavins_link::MavMessage;
use serde::{Deserialize, Serialize};

/// Period of the fence check along a candidate's trajectory, s.
const FENCE_CHECK_STEP_S: f64 = 0.5;

/// How long a PX4 pre-stream waits for the pilot to engage OFFBOARD, s.
pub const PRESTREAM_MAX_S: f64 = 15.0;

/// ArduPlane: gain of the course correction added to the planned turn
/// rate, 1/s (the course error closes with a 2 s time constant, slower
/// than ArduPlane's roll loop).
pub const PLANE_COURSE_GAIN_PER_S: f64 = 0.5;

/// ArduPlane: period of the altitude targets beside the 5–10 Hz bank
/// targets, µs (TECS climbs towards the latest).
pub const PLANE_ALTITUDE_PERIOD_US: u64 = 500_000;

/// ArduPlane: look-ahead time of the cross-track correction, s (the
/// course is turned towards the planned track by atan(e / (V T))).
pub const PLANE_CROSS_TRACK_LOOKAHEAD_S: f64 = 5.0;

/// ArduPlane: steepest bank ever forced, rad, whatever the tilt limit
/// (a bank target must stay below 90°).
pub const PLANE_MAX_BANK_RAD: f64 = 1.2;

/// ArduPlane: largest vertical acceleration of a manoeuvre it is asked to
/// fly, m/s². Its pitch stays with TECS (only the roll is forced, the
/// altitude given at 2 Hz), so pitch doublets and quick climbs cannot be
/// flown as planned and are refused ([`steerable`]); turns, S-turns,
/// figure-eights, roll doublets and speed pulses ask none vertically.
pub const PLANE_MAX_VERTICAL_MPS2: f64 = 0.5;

/// ArduPlane: a manoeuvre asking more than this along the track, m/s²,
/// changes the speed: it is flown with airspeed targets
/// (MAV_CMD_GUIDED_CHANGE_SPEED, [`plane_guided::airspeed_target`]) beside
/// the bank targets, and needs the autopilot's airspeed (VFR_HUD). Turns
/// ask ≤ 0.07 m/s² along the track.
pub const PLANE_SPEED_CHANGE_MPS2: f64 = 0.5;

/// ArduPlane: an airspeed (VFR_HUD) older than this is unknown, µs.
pub const PLANE_AIRSPEED_MAX_AGE_US: u64 = 2_000_000;

/// ArduPlane: a SYS_STATUS older than this says nothing about its
/// airspeed sensor, µs.
pub const PLANE_SENSOR_STATUS_MAX_AGE_US: u64 = 3_000_000;

/// ArduPlane: the airspeed targets lead the plan by this much, s (each
/// asks the planned airspeed this far ahead, at the rate that reaches it
/// then: ArduPlane's slewed demand then follows the plan).
pub const PLANE_AIRSPEED_LEAD_S: f64 = 0.5;

/// ArduPilot Rover: gain of the position correction added to the planned
/// velocity, 1/s (Rover flies no position target on the move: it drives to
/// one and stops, so the track is closed here).
pub const ROVER_POSITION_GAIN_PER_S: f64 = 0.5;

/// ArduPilot Rover: largest position correction, m/s.
pub const ROVER_MAX_CORRECTION_MPS: f64 = 2.0;

/// Below this planned speed a rover gets a heading target (the planned
/// yaw, at zero speed) instead of a velocity, m/s: Rover turns to a
/// velocity's direction even when it is nearly zero, so a stop or a spot
/// turn is steered by the heading.
pub const ROVER_MIN_DIRECTED_MPS: f64 = 0.2;

/// How long the vehicle must stay off the plan (beyond
/// `max_track_error_m` / `max_heading_error_deg`) before the tracking
/// watchdog aborts, s: a single outlying estimate (a GPS glitch being
/// recovered) does not end a manoeuvre.
pub const TRACK_ERROR_PERSIST_S: f64 = 2.0;

/// Standard gravity, m/s² (the coordinated-turn relation `ω = g tan φ / V`).
const G_MPS2: f64 = mavins_core::imu_error::STANDARD_GRAVITY_MPS2;

/// `[maneuvers.fly]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlyConfig {
    /// The operator's consent in the config file; `--maneuvers fly` on the
    /// command line is needed as well.
    pub enabled: bool,
    /// Geofence: largest horizontal distance from home, m.
    pub fence_radius_m: f64,
    /// Lowest height above home, m (negative: below home).
    pub min_height_m: f64,
    /// Highest height above home, m.
    pub max_height_m: f64,
    /// Home `[lat_deg, lon_deg, alt_m]` (altitude as the estimator's, MSL
    /// with `gps.geoid_undulation_m` = 0); unset: the first position the
    /// estimator navigated at.
    pub home: Option<[f64; 3]>,
    /// Setpoint rate, Hz (PX4 leaves OFFBOARD below 2 Hz).
    pub setpoint_rate_hz: f64,
    /// The autopilot's HEARTBEAT older than this is a link loss, s.
    pub heartbeat_timeout_s: f64,
    /// A roll, pitch or yaw stick (RC channels 1, 2, 4) this far from where
    /// it was at the start is the pilot taking over, µs.
    pub rc_deadband_us: f64,
    /// Fly only while the estimator's horizontal 1σ is below this, m.
    pub max_sigma_h_m: f64,
    /// PX4 only: PX4 refuses OFFBOARD unless setpoints already stream.
    /// With this on, an offer that passes every check but the mode starts
    /// a stream of "stay as you are" setpoints (the estimator's position,
    /// velocity and yaw, no acceleration) for up to 15 s, so the pilot can
    /// engage OFFBOARD; the manoeuvre then starts, rebuilt from the state at
    /// engagement. The one exception to "no setpoint outside OFFBOARD"
    /// (docs/SAFETY.md); off by default.
    pub px4_prestream: bool,
    /// Tracking watchdog: abort (and hand back to hold) when the estimated
    /// position stays farther than this from the planned one for
    /// [`TRACK_ERROR_PERSIST_S`] — the autopilot accepts the commands but
    /// does not fly them. Stacks steered by position or velocity targets
    /// (PX4, ArduCopter, ArduPilot Rover), m.
    pub max_track_error_m: f64,
    /// The same for fixed-wing aircraft (ArduPlane, steered by its bank
    /// alone; PX4's, whose OFFBOARD follows a path through the position
    /// targets), m.
    pub max_track_error_fixedwing_m: f64,
    /// Tracking watchdog on the heading, where a yaw is commanded and
    /// flown (a multirotor's position targets; Rover's heading targets at
    /// a stop or spot turn; never a fixed-wing, whose heading differs from
    /// its course in wind): the estimated yaw this far from the planned
    /// one for [`TRACK_ERROR_PERSIST_S`] aborts, deg.
    pub max_heading_error_deg: f64,
    /// ArduPlane: the fastest change of airspeed a speed change may ask,
    /// m/s². ArduPlane's TECS slews its airspeed demand at most at
    /// 0.5 · `TECS_CLMB_MAX` · g / TAS up and 0.9 · `TECS_SINK_MIN` · g /
    /// `AIRSPEED_CRUISE` down (`AP_TECS::_update_speed_demand`): 1.2 and
    /// 0.9 m/s² at 20 m/s with the defaults (5 and 2 m/s). Set the smaller
    /// of the two for the aircraft.
    pub plane_max_speed_rate_mps2: f64,
    /// ArduPlane's `AIRSPEED_MIN` / `AIRSPEED_MAX` (set them to the
    /// vehicle's parameters), m/s: a speed change that would ask an
    /// airspeed outside is refused before it starts (ArduPlane would refuse
    /// the target in flight, and the manoeuvre would be aborted).
    pub plane_airspeed_min_mps: f64,
    /// See `plane_airspeed_min_mps`.
    pub plane_airspeed_max_mps: f64,
    /// ArduPlane: fly speed changes only while SYS_STATUS shows an airspeed
    /// sensor (differential pressure) present, enabled and healthy.
    /// Without one TECS ignores the airspeed demand (unless
    /// `TECS_SYNAIRSPEED` is set: then set this false).
    pub plane_require_airspeed_sensor: bool,
}

impl Default for FlyConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            fence_radius_m: 300.0,
            min_height_m: -30.0,
            max_height_m: 120.0,
            home: None,
            setpoint_rate_hz: 10.0,
            heartbeat_timeout_s: 3.0,
            rc_deadband_us: 100.0,
            max_sigma_h_m: 3.0,
            px4_prestream: false,
            max_track_error_m: 15.0,
            max_track_error_fixedwing_m: 60.0,
            max_heading_error_deg: 60.0,
            plane_max_speed_rate_mps2: 0.8,
            plane_airspeed_min_mps: 9.0,
            plane_airspeed_max_mps: 22.0,
            plane_require_airspeed_sensor: true,
        }
    }
}

/// Why a manoeuvre was not started.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Refusal {
    /// Not enabled both in the config and on the command line.
    NotEnabled,
    /// No HEARTBEAT from the autopilot within the timeout (on a signed
    /// command path: no correctly signed one).
    NoHeartbeat,
    /// Disarmed.
    NotArmed,
    /// Not in GUIDED / OFFBOARD.
    NotGuided,
    /// The estimator is not good enough to fly on.
    Estimator(String),
    /// The candidate asks more than the envelope limits allow.
    Envelope(String),
    /// The candidate would leave the geofence or the height band.
    Fence(String),
    /// Already flown or aborted in this engagement: leave GUIDED/OFFBOARD
    /// and engage again.
    Latched,
    /// The stack cannot be steered through this candidate (ArduPlane: a
    /// pitch manoeuvre, or a speed change without a known airspeed;
    /// [`steerable`]).
    NotSteerable(String),
}

impl Refusal {
    /// STATUSTEXT (≤ 50 bytes).
    pub fn text(&self) -> String {
        let why = match self {
            Refusal::NotEnabled => "not enabled (config + --maneuvers fly)".to_string(),
            Refusal::NoHeartbeat => "no autopilot HEARTBEAT".to_string(),
            Refusal::NotArmed => "not armed".to_string(),
            Refusal::NotGuided => "not in GUIDED/OFFBOARD".to_string(),
            Refusal::Estimator(w)
            | Refusal::Envelope(w)
            | Refusal::Fence(w)
            | Refusal::NotSteerable(w) => w.clone(),
            Refusal::Latched => "re-engage GUIDED/OFFBOARD first".to_string(),
        };
        let mut t = format!("INS: fly refused: {why}");
        truncate(&mut t);
        t
    }

    /// A short name for counters.
    pub fn name(&self) -> &'static str {
        match self {
            Refusal::NotEnabled => "not_enabled",
            Refusal::NoHeartbeat => "no_heartbeat",
            Refusal::NotArmed => "not_armed",
            Refusal::NotGuided => "not_guided",
            Refusal::Estimator(_) => "estimator",
            Refusal::Envelope(_) => "envelope",
            Refusal::Fence(_) => "fence",
            Refusal::Latched => "latched",
            Refusal::NotSteerable(_) => "not_steerable",
        }
    }
}

/// Why a manoeuvre in flight was stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum Abort {
    /// The vehicle left GUIDED / OFFBOARD.
    ModeChange,
    /// Disarmed.
    Disarmed,
    /// A stick moved, or someone sent RC_CHANNELS_OVERRIDE.
    RcOverride,
    /// The autopilot's HEARTBEAT timed out.
    LinkLost,
    /// The vehicle left the geofence or the height band.
    Fence(String),
    /// The estimator degraded.
    Estimator(String),
    /// A GCS asked us to pause (MAV_CMD_DO_PAUSE_CONTINUE 0 to our
    /// component): we hand back to hold.
    GcsPause,
    /// The vehicle stayed off the plan (position or heading) for
    /// [`TRACK_ERROR_PERSIST_S`]: it is not flying what it is sent.
    Tracking(String),
    /// The autopilot refused a command of the manoeuvre (ArduPlane: an
    /// airspeed target outside `AIRSPEED_MIN` … `AIRSPEED_MAX`, or a build
    /// without GUIDED slews).
    Refused(String),
    /// A sensor the manoeuvre needs stopped working (ArduPlane's airspeed
    /// sensor in a speed change: SYS_STATUS unhealthy, or none for 3 s).
    Sensor(String),
    /// A GCS commanded the autopilot (a mode, or a pause): its command
    /// stands, nothing is sent after it.
    GcsModeCommand,
}

impl Abort {
    /// True when we decide the hand-back (a hold-mode command follows);
    /// false when the pilot or the link did.
    fn we_hand_back(&self) -> bool {
        matches!(
            self,
            Abort::Fence(_)
                | Abort::Estimator(_)
                | Abort::GcsPause
                | Abort::Tracking(_)
                | Abort::Refused(_)
                | Abort::Sensor(_)
        )
    }

    fn name(&self) -> &'static str {
        match self {
            Abort::ModeChange => "mode change",
            Abort::Disarmed => "disarmed",
            Abort::RcOverride => "RC override",
            Abort::LinkLost => "link lost",
            Abort::Fence(_) => "fence",
            Abort::Estimator(_) => "estimator",
            Abort::GcsPause => "GCS pause",
            Abort::GcsModeCommand => "GCS mode command",
            Abort::Tracking(_) => "tracking",
            Abort::Refused(_) => "refused",
            Abort::Sensor(_) => "sensor",
        }
    }
}

/// What the node must do.
#[derive(Debug, Clone, PartialEq)]
pub enum FlyAction {
    /// Send to the autopilot.
    Send(Box<MavMessage>),
    /// STATUSTEXT to the GCS (and the log).
    Report(MavSeverity, String),
    /// An offer refused by a start check: STATUSTEXT WARNING with
    /// [`Refusal::text`]. It repeats with every offer, so the node
    /// rate-limits it.
    Refused(Refusal),
}

/// Counters for the run summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FlyCounters {
    /// Setpoints sent (position targets; to ArduPlane, bank targets).
    pub setpoints_sent: u64,
    /// ArduPlane: altitude targets sent beside the bank targets.
    pub altitude_targets_sent: u64,
    /// ArduPlane: airspeed targets sent beside the bank targets.
    pub airspeed_targets_sent: u64,
    /// "Stay as you are" setpoints of PX4 pre-streams.
    pub prestream_setpoints_sent: u64,
    /// Manoeuvres started.
    pub started: u64,
    /// Manoeuvres flown to their end.
    pub completed: u64,
    /// Refusals, by reason.
    pub refused: std::collections::BTreeMap<&'static str, u64>,
    /// Aborts, by reason.
    pub aborted: std::collections::BTreeMap<&'static str, u64>,
    /// Hand-backs (our hold-mode command) the autopilot refused.
    pub hand_backs_refused: u64,
    /// Largest distance of the estimated position from the planned one
    /// during manoeuvres, m (the tracking watchdog's measure).
    pub max_track_error_m: f64,
    /// Largest heading error where a yaw was commanded, deg.
    pub max_heading_error_deg: f64,
}

/// The vehicle as its messages describe it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct VehicleState {
    armed: bool,
    custom_mode: u32,
    heartbeat_us: Option<u64>,
    /// RC channels 1, 2, 4 (roll, pitch, yaw), µs.
    sticks: Option<[u16; 3]>,
    override_seen: bool,
    /// ArduPlane's airspeed (VFR_HUD), m/s, and when it came, µs.
    airspeed: Option<(f64, u64)>,
    /// Whether SYS_STATUS showed an airspeed sensor present, enabled and
    /// healthy, and when, µs.
    airspeed_sensor: Option<(bool, u64)>,
}

/// A manoeuvre in flight.
#[derive(Debug, Clone)]
struct Active {
    candidate: Candidate,
    frame: LocalNed,
    start_us: u64,
    next_setpoint_us: u64,
    /// ArduPlane: when the next altitude target is due, µs.
    next_altitude_us: u64,
    sticks0: Option<[u16; 3]>,
    /// Since when the vehicle has been off the plan beyond the tracking
    /// watchdog's limits, µs.
    off_track_since_us: Option<u64>,
    /// ArduPlane flying a speed change: the airspeed at the start, m/s
    /// (the airspeed targets are it plus the planned change of speed).
    airspeed0_mps: Option<f64>,
}

/// An offer waiting for the pilot to engage OFFBOARD (PX4 pre-stream).
#[derive(Debug, Clone)]
struct Pending {
    candidate: Candidate,
    offered_us: u64,
    next_setpoint_us: u64,
}

/// The executor: start gate, setpoint stream, aborts.
#[derive(Debug, Clone)]
pub struct Executor {
    cfg: FlyConfig,
    on_command_line: bool,
    limits: EnvelopeLimits,
    stack: Stack,
    airframe: Airframe,
    target: (u8, u8),
    geoid_undulation_m: f64,
    vehicle: VehicleState,
    home: Option<Geodetic>,
    active: Option<Active>,
    pending: Option<Pending>,
    latched: bool,
    gcs_abort: Option<Abort>,
    /// Our hold-mode command went out and its COMMAND_ACK has not come.
    awaiting_hand_back_ack: bool,
    counters: FlyCounters,
}

impl Executor {
    /// An executor for the autopilot `stack` / `airframe` at (`target_system`,
    /// `target_component`). `on_command_line`: `--maneuvers fly` was given.
    pub fn new(
        cfg: FlyConfig,
        on_command_line: bool,
        limits: EnvelopeLimits,
        stack: Stack,
        airframe: Airframe,
        target: (u8, u8),
        geoid_undulation_m: f64,
    ) -> Self {
        let home = cfg
            .home
            .map(|[lat, lon, alt]| Geodetic::from_degrees(lat, lon, alt));
        Self {
            cfg,
            on_command_line,
            limits,
            stack,
            airframe,
            target,
            geoid_undulation_m,
            vehicle: VehicleState::default(),
            home,
            active: None,
            pending: None,
            latched: false,
            gcs_abort: None,
            awaiting_hand_back_ack: false,
            counters: FlyCounters::default(),
        }
    }

    /// The name of the manoeuvre being flown, if any.
    pub fn flying_name(&self) -> Option<&str> {
        self.active.as_ref().map(|a| a.candidate.name.as_str())
    }

    /// True while a manoeuvre is flown.
    pub fn flying(&self) -> bool {
        self.active.is_some()
    }

    /// The counters.
    pub fn counters(&self) -> &FlyCounters {
        &self.counters
    }

    /// The autopilot's HEARTBEAT at our time `now_us`.
    pub fn on_heartbeat(&mut self, now_us: u64, armed: bool, custom_mode: u32) {
        self.vehicle.armed = armed;
        self.vehicle.custom_mode = custom_mode;
        self.vehicle.heartbeat_us = Some(now_us);
        if !self.guided() && self.active.is_none() {
            // The pilot left GUIDED/OFFBOARD: the next engagement may fly.
            self.latched = false;
        }
    }

    /// The autopilot's RC_CHANNELS: channels 1, 2 and 4, µs (0 or
    /// `u16::MAX`: not received).
    pub fn on_rc_channels(&mut self, roll_us: u16, pitch_us: u16, yaw_us: u16) {
        let valid = |c: u16| c != 0 && c != u16::MAX;
        if valid(roll_us) && valid(pitch_us) && valid(yaw_us) {
            self.vehicle.sticks = Some([roll_us, pitch_us, yaw_us]);
        }
    }

    /// The autopilot's COMMAND_ACK: when it refuses our hand-back (the
    /// hold-mode command), the vehicle is still in GUIDED / OFFBOARD with
    /// nothing streaming — said at once, so the pilot takes over.
    pub fn on_command_ack(&mut self, command: MavCmd, result: MavResult) -> Vec<FlyAction> {
        if command == MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED {
            let speed_change = self
                .active
                .as_ref()
                .is_some_and(|a| a.airspeed0_mps.is_some());
            if !speed_change
                || matches!(
                    result,
                    MavResult::MAV_RESULT_ACCEPTED | MavResult::MAV_RESULT_IN_PROGRESS
                )
            {
                return Vec::new();
            }
            return self.abort(Abort::Refused(format!("speed {}", short_result(result))));
        }
        if !self.awaiting_hand_back_ack || command != MavCmd::MAV_CMD_DO_SET_MODE {
            return Vec::new();
        }
        if result == MavResult::MAV_RESULT_IN_PROGRESS {
            return Vec::new();
        }
        self.awaiting_hand_back_ack = false;
        if result == MavResult::MAV_RESULT_ACCEPTED {
            return Vec::new();
        }
        self.counters.hand_backs_refused += 1;
        let short = short_result(result);
        let mut t = format!("INS: hold refused ({short}): take over");
        truncate(&mut t);
        vec![FlyAction::Report(MavSeverity::MAV_SEVERITY_CRITICAL, t)]
    }

    /// The autopilot's VFR_HUD at our time `now_us`: its airspeed, m/s
    /// (ArduPlane's speed changes are flown relative to it).
    pub fn on_vfr_hud(&mut self, now_us: u64, airspeed_mps: f32) {
        let a = f64::from(airspeed_mps);
        if a.is_finite() && a > 0.0 {
            self.vehicle.airspeed = Some((a, now_us));
        }
    }

    /// The autopilot's SYS_STATUS sensor bits at our time `now_us`
    /// (`MAV_SYS_STATUS_SENSOR`): whether its airspeed sensor is present,
    /// enabled and healthy.
    pub fn on_sys_status(&mut self, now_us: u64, present: u32, enabled: u32, healthy: u32) {
        let bit =
            mavins_link::dialect::MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
                .bits();
        let ok = present & enabled & healthy & bit != 0;
        self.vehicle.airspeed_sensor = Some((ok, now_us));
    }

    /// True when SYS_STATUS showed a working airspeed sensor lately.
    fn airspeed_sensor_ok(&self, now_us: u64) -> bool {
        self.vehicle
            .airspeed_sensor
            .is_some_and(|(ok, t)| ok && now_us.saturating_sub(t) <= PLANE_SENSOR_STATUS_MAX_AGE_US)
    }

    /// The autopilot's airspeed if fresh at `now_us`, m/s.
    fn airspeed(&self, now_us: u64) -> Option<f64> {
        self.vehicle
            .airspeed
            .filter(|(_, t)| now_us.saturating_sub(*t) <= PLANE_AIRSPEED_MAX_AGE_US)
            .map(|(a, _)| a)
    }

    /// Someone (not us) sent RC_CHANNELS_OVERRIDE.
    pub fn on_rc_override(&mut self) {
        self.vehicle.override_seen = true;
    }

    /// A GCS asked us to pause (DO_PAUSE_CONTINUE 0 to our component):
    /// the stream stops and we hand back to hold.
    pub fn on_gcs_pause(&mut self) {
        self.gcs_abort = Some(Abort::GcsPause);
    }

    /// A GCS commanded the autopilot (DO_SET_MODE, or a pause to it): the
    /// stream stops and nothing follows — a hold-mode command of ours would
    /// override the mode the operator chose.
    pub fn on_gcs_mode_command(&mut self) {
        self.gcs_abort = Some(Abort::GcsModeCommand);
    }

    fn guided(&self) -> bool {
        command::is_guided(self.stack, self.airframe, self.vehicle.custom_mode)
    }

    fn heartbeat_fresh(&self, now_us: u64) -> bool {
        self.vehicle
            .heartbeat_us
            .is_some_and(|t| now_us.saturating_sub(t) as f64 * 1e-6 <= self.cfg.heartbeat_timeout_s)
    }

    fn estimator_problem(&self, health: &Health) -> Option<String> {
        if health.phase != Phase::Running {
            return Some("estimator not navigating".into());
        }
        if health.dead_reckoning {
            return Some("no GPS fused (dead reckoning)".into());
        }
        if health.sigma_pos_horiz_m.is_nan() || health.sigma_pos_horiz_m > self.cfg.max_sigma_h_m {
            return Some(format!(
                "sigma_h {:.1} m > {:.1} m",
                health.sigma_pos_horiz_m, self.cfg.max_sigma_h_m
            ));
        }
        None
    }

    /// Horizontal distance from home and height above it of `p`.
    fn fence_problem(&self, p: &Geodetic) -> Option<String> {
        let home = self.home?;
        let d = LocalNed::new(home).geodetic_to_ned(p);
        let (r, h) = (d.xy().norm(), -d.z);
        if r > self.cfg.fence_radius_m {
            return Some(format!(
                "{r:.0} m from home > {:.0} m",
                self.cfg.fence_radius_m
            ));
        }
        if h < self.cfg.min_height_m || h > self.cfg.max_height_m {
            return Some(format!(
                "height {h:.0} m outside {:.0}..{:.0} m",
                self.cfg.min_height_m, self.cfg.max_height_m
            ));
        }
        None
    }

    /// Every start check for `candidate` from `nav`, in the order of
    /// docs/SAFETY.md.
    pub fn check(
        &self,
        now_us: u64,
        candidate: &Candidate,
        nav: &NavOutput,
        health: &Health,
    ) -> Result<(), Refusal> {
        self.check_with(now_us, candidate, nav, health, true)
    }

    fn check_with(
        &self,
        now_us: u64,
        candidate: &Candidate,
        nav: &NavOutput,
        health: &Health,
        require_guided: bool,
    ) -> Result<(), Refusal> {
        if !(self.cfg.enabled && self.on_command_line) {
            return Err(Refusal::NotEnabled);
        }
        if !self.heartbeat_fresh(now_us) {
            return Err(Refusal::NoHeartbeat);
        }
        if !self.vehicle.armed {
            return Err(Refusal::NotArmed);
        }
        if require_guided && !self.guided() {
            return Err(Refusal::NotGuided);
        }
        if self.latched {
            return Err(Refusal::Latched);
        }
        if let Some(w) = self.estimator_problem(health) {
            return Err(Refusal::Estimator(w));
        }
        if let Some(w) = candidate.envelope.exceeds(&self.limits) {
            return Err(Refusal::Envelope(w));
        }
        let steering = command::steering(self.stack, self.airframe);
        steerable(steering, &self.cfg, candidate).map_err(Refusal::NotSteerable)?;
        if steering == Steering::BankAndAltitude && changes_speed(candidate) {
            if self.cfg.plane_require_airspeed_sensor && !self.airspeed_sensor_ok(now_us) {
                return Err(Refusal::NotSteerable(
                    "ArduPlane: no airspeed sensor".into(),
                ));
            }
            let Some(a0) = self.airspeed(now_us) else {
                return Err(Refusal::NotSteerable(
                    "ArduPlane: no airspeed (VFR_HUD)".into(),
                ));
            };
            let (lo, hi) = speed_range(candidate);
            let (min, max) = (
                self.cfg.plane_airspeed_min_mps,
                self.cfg.plane_airspeed_max_mps,
            );
            if a0 + hi > max {
                return Err(Refusal::NotSteerable(format!(
                    "ArduPlane: {:.1} m/s > max {max:.1}",
                    a0 + hi
                )));
            }
            if a0 + lo < min {
                return Err(Refusal::NotSteerable(format!(
                    "ArduPlane: {:.1} m/s < min {min:.1}",
                    a0 + lo
                )));
            }
        }
        if self.home.is_none() {
            return Err(Refusal::Fence("no home yet".into()));
        }
        let frame = LocalNed::new(nav.position);
        let n = (candidate.duration_s / FENCE_CHECK_STEP_S).ceil() as usize;
        for i in 0..=n {
            let t = (i as f64 * FENCE_CHECK_STEP_S).min(candidate.duration_s);
            let p = frame.ned_to_geodetic(&candidate.trajectory.kinematics(t).pos_l_m);
            if let Some(w) = self.fence_problem(&p) {
                return Err(Refusal::Fence(format!("would go {w}")));
            }
        }
        Ok(())
    }

    /// Offers the planner's `candidate` (built from `nav`): starts it when
    /// every check passes, else reports why not.
    pub fn offer(
        &mut self,
        now_us: u64,
        candidate: &Candidate,
        nav: &NavOutput,
        health: &Health,
    ) -> Vec<FlyAction> {
        self.observe_home(nav);
        if self.active.is_some() || self.pending.is_some() {
            return Vec::new();
        }
        match self.check(now_us, candidate, nav, health) {
            Err(Refusal::NotGuided)
                if self.stack == Stack::Px4
                    && self.cfg.px4_prestream
                    && self
                        .check_with(now_us, candidate, nav, health, false)
                        .is_ok() =>
            {
                self.pending = Some(Pending {
                    candidate: candidate.clone(),
                    offered_us: now_us,
                    next_setpoint_us: now_us,
                });
                let mut t = format!("INS: fly ready, engage OFFBOARD: {}", candidate.name);
                truncate(&mut t);
                let mut out = vec![FlyAction::Report(MavSeverity::MAV_SEVERITY_NOTICE, t)];
                out.extend(self.tick(now_us, Some(nav), health));
                out
            }
            Err(r) => self.refuse(r),
            Ok(()) => self.start(now_us, candidate, nav, health),
        }
    }

    fn refuse(&mut self, r: Refusal) -> Vec<FlyAction> {
        *self.counters.refused.entry(r.name()).or_default() += 1;
        vec![FlyAction::Refused(r)]
    }

    fn start(
        &mut self,
        now_us: u64,
        candidate: &Candidate,
        nav: &NavOutput,
        health: &Health,
    ) -> Vec<FlyAction> {
        self.counters.started += 1;
        self.gcs_abort = None;
        self.vehicle.override_seen = false;
        self.active = Some(Active {
            candidate: candidate.clone(),
            frame: LocalNed::new(nav.position),
            start_us: now_us,
            next_setpoint_us: now_us,
            next_altitude_us: now_us,
            sticks0: self.vehicle.sticks,
            off_track_since_us: None,
            airspeed0_mps: match command::steering(self.stack, self.airframe) {
                Steering::BankAndAltitude if changes_speed(candidate) => self.airspeed(now_us),
                _ => None,
            },
        });
        let mut t = format!(
            "INS: flying {} {:.0}s",
            candidate.name, candidate.duration_s
        );
        truncate(&mut t);
        let mut out = vec![FlyAction::Report(MavSeverity::MAV_SEVERITY_NOTICE, t)];
        out.extend(self.tick(now_us, Some(nav), health));
        out
    }

    fn observe_home(&mut self, nav: &NavOutput) {
        if self.home.is_none() {
            self.home = Some(nav.position);
        }
    }

    /// Called with every estimator output (`nav`) and periodically without
    /// one: the abort checks, then the setpoint when one is due, then the
    /// hand-back at the end.
    pub fn tick(
        &mut self,
        now_us: u64,
        nav: Option<&NavOutput>,
        health: &Health,
    ) -> Vec<FlyAction> {
        if let Some(n) = nav {
            self.observe_home(n);
        }
        if self.active.is_none() && self.pending.is_some() {
            return self.prestream(now_us, nav, health);
        }
        let Some(active) = &self.active else {
            return Vec::new();
        };
        if let Some(abort) = self.abort_reason(now_us, nav, health, active) {
            return self.abort(abort);
        }
        let t_s = now_us.saturating_sub(active.start_us) as f64 * 1e-6;
        if t_s >= active.candidate.duration_s {
            return self.complete();
        }
        if let Some(abort) = nav.and_then(|n| self.watch_tracking(now_us, t_s, n)) {
            return self.abort(abort);
        }
        let Some(active) = &self.active else {
            return Vec::new();
        };
        if now_us < active.next_setpoint_us {
            return Vec::new();
        }
        let period_us = (1e6 / self.cfg.setpoint_rate_hz.max(5.0)) as u64;
        let altitude_due = now_us >= active.next_altitude_us;
        let due = self.commands_due(active, now_us, t_s, nav, altitude_due);
        let Ok((setpoint, beside)) = due else {
            return self.abort(Abort::Estimator("setpoint not finite".into()));
        };
        self.counters.setpoints_sent += 1;
        let sent_altitude = altitude_due && !beside.is_empty();
        let mut out = vec![FlyAction::Send(Box::new(setpoint))];
        for m in beside {
            if matches!(m, MavMessage::COMMAND_INT(_)) {
                self.counters.airspeed_targets_sent += 1;
            } else {
                self.counters.altitude_targets_sent += 1;
            }
            out.push(FlyAction::Send(Box::new(m)));
        }
        if let Some(a) = self.active.as_mut() {
            a.next_setpoint_us = now_us + period_us;
            if sent_altitude {
                a.next_altitude_us = now_us + PLANE_ALTITUDE_PERIOD_US;
            }
        }
        out
    }

    /// The setpoint due at `t_s` into `active`'s manoeuvre, as the stack
    /// is steered ([`Steering`]), and beside it, when `altitude_due`,
    /// ArduPlane's altitude target and, in a speed change, its airspeed
    /// target: the airspeed at the start plus the planned change of speed
    /// [`PLANE_AIRSPEED_LEAD_S`] ahead, at the rate that gets there then.
    fn commands_due(
        &self,
        active: &Active,
        now_us: u64,
        t_s: f64,
        nav: Option<&NavOutput>,
        altitude_due: bool,
    ) -> Result<(MavMessage, Vec<MavMessage>), command::SetpointError> {
        let time_boot_ms = (now_us / 1000) as u32;
        let (sys, comp) = self.target;
        match command::steering(self.stack, self.airframe) {
            Steering::PositionTargets => {
                let sp = self.setpoint(active, t_s);
                let mask = command::setpoint_type_mask(self.stack);
                Ok((
                    command::set_position_target_global(time_boot_ms, sys, comp, mask, &sp)?,
                    Vec::new(),
                ))
            }
            Steering::VelocityTargets => Ok((
                self.rover_target(active, time_boot_ms, t_s, nav)?,
                Vec::new(),
            )),
            Steering::BankAndAltitude => {
                let k = active.candidate.trajectory.kinematics(t_s);
                let bank =
                    plane_guided::bank_target(time_boot_ms, sys, comp, self.bank(active, &k, nav))?;
                let mut beside = Vec::new();
                if altitude_due {
                    let h = active.frame.ned_to_geodetic(&k.pos_l_m).h_m;
                    let amsl = h - self.geoid_undulation_m;
                    beside.push(plane_guided::altitude_target(
                        time_boot_ms,
                        sys,
                        comp,
                        amsl,
                    )?);
                    if let Some(a0) = active.airspeed0_mps {
                        let traj = &active.candidate.trajectory;
                        let speed = |t: f64| {
                            traj.kinematics(t.min(active.candidate.duration_s))
                                .vel_l_mps
                                .norm()
                        };
                        let v0 = speed(0.0);
                        let (now, ahead) = (speed(t_s), speed(t_s + PLANE_AIRSPEED_LEAD_S));
                        let rate = ((ahead - now).abs() / PLANE_AIRSPEED_LEAD_S).max(0.05);
                        beside.push(plane_guided::airspeed_target(
                            sys,
                            comp,
                            a0 + ahead - v0,
                            rate,
                        )?);
                    }
                }
                Ok((bank, beside))
            }
        }
    }

    /// A PX4 pre-stream: "stay as you are" setpoints while every check but
    /// the mode passes; the manoeuvre starts (rebuilt from the current
    /// state) once OFFBOARD is engaged; dropped when a check fails or the
    /// pilot does not engage within [`PRESTREAM_MAX_S`].
    fn prestream(
        &mut self,
        now_us: u64,
        nav: Option<&NavOutput>,
        health: &Health,
    ) -> Vec<FlyAction> {
        let Some(p) = self.pending.clone() else {
            return Vec::new();
        };
        if now_us.saturating_sub(p.offered_us) as f64 * 1e-6 > PRESTREAM_MAX_S {
            self.pending = None;
            return vec![FlyAction::Report(
                MavSeverity::MAV_SEVERITY_INFO,
                "INS: OFFBOARD not engaged, offer dropped".into(),
            )];
        }
        let Some(nav) = nav else {
            // Without an estimate only the link and mode can be judged.
            if !self.heartbeat_fresh(now_us) || !self.vehicle.armed {
                self.pending = None;
                return self.refuse(if self.vehicle.armed {
                    Refusal::NoHeartbeat
                } else {
                    Refusal::NotArmed
                });
            }
            return Vec::new();
        };
        if self.guided() {
            self.pending = None;
            let (_, _, yaw) = euler_from_quat(&nav.q_nb);
            let start = mavins_core::maneuver::StartState {
                pos_m: nalgebra::Vector3::zeros(),
                vel_mps: nav.vel_ned_mps,
                yaw_rad: yaw,
            };
            let Some(c) = p.candidate.rebuilt(start) else {
                return self.refuse(Refusal::Envelope("cannot be flown from here now".into()));
            };
            return match self.check(now_us, &c, nav, health) {
                Ok(()) => self.start(now_us, &c, nav, health),
                Err(r) => self.refuse(r),
            };
        }
        if let Err(r) = self.check_with(now_us, &p.candidate, nav, health, false) {
            self.pending = None;
            return self.refuse(r);
        }
        if now_us < p.next_setpoint_us {
            return Vec::new();
        }
        let period_us = (1e6 / self.cfg.setpoint_rate_hz.max(5.0)) as u64;
        if let Some(q) = self.pending.as_mut() {
            q.next_setpoint_us = now_us + period_us;
        }
        let (_, _, yaw) = euler_from_quat(&nav.q_nb);
        let v = nav.vel_ned_mps;
        let sp = GlobalSetpoint {
            lat_deg: nav.position.lat_rad.to_degrees(),
            lon_deg: nav.position.lon_rad.to_degrees(),
            alt_amsl_m: nav.position.h_m - self.geoid_undulation_m,
            vel_ned_mps: [v.x, v.y, v.z],
            acc_ned_mps2: [0.0; 3],
            yaw_rad: yaw,
            yaw_rate_radps: 0.0,
        };
        let time_boot_ms = (now_us / 1000) as u32;
        match command::set_position_target_global(
            time_boot_ms,
            self.target.0,
            self.target.1,
            command::setpoint_type_mask(self.stack),
            &sp,
        ) {
            Ok(m) => {
                self.counters.prestream_setpoints_sent += 1;
                vec![FlyAction::Send(Box::new(m))]
            }
            Err(_) => {
                self.pending = None;
                self.refuse(Refusal::Estimator("estimate not finite".into()))
            }
        }
    }

    fn abort_reason(
        &self,
        now_us: u64,
        nav: Option<&NavOutput>,
        health: &Health,
        active: &Active,
    ) -> Option<Abort> {
        if !self.heartbeat_fresh(now_us) {
            return Some(Abort::LinkLost);
        }
        if !self.vehicle.armed {
            return Some(Abort::Disarmed);
        }
        if !self.guided() {
            return Some(Abort::ModeChange);
        }
        if self.vehicle.override_seen {
            return Some(Abort::RcOverride);
        }
        if let (Some(s0), Some(s)) = (active.sticks0, self.vehicle.sticks) {
            let moved = s0
                .iter()
                .zip(s)
                .any(|(a, b)| (f64::from(*a) - f64::from(b)).abs() > self.cfg.rc_deadband_us);
            if moved {
                return Some(Abort::RcOverride);
            }
        }
        if let Some(a) = &self.gcs_abort {
            return Some(a.clone());
        }
        if let Some(w) = self.estimator_problem(health) {
            return Some(Abort::Estimator(w));
        }
        if let Some(w) = nav.and_then(|n| self.fence_problem(&n.position)) {
            return Some(Abort::Fence(w));
        }
        if active.airspeed0_mps.is_some()
            && self.cfg.plane_require_airspeed_sensor
            && !self.airspeed_sensor_ok(now_us)
        {
            return Some(Abort::Sensor("airspeed sensor".into()));
        }
        None
    }

    /// The tracking watchdog at `t_s` into the manoeuvre: how far the
    /// estimate `nav` is from the plan (position; heading where a yaw is
    /// commanded), kept in the counters; an abort once it has been beyond
    /// the configured limits for [`TRACK_ERROR_PERSIST_S`].
    fn watch_tracking(&mut self, now_us: u64, t_s: f64, nav: &NavOutput) -> Option<Abort> {
        let steering = command::steering(self.stack, self.airframe);
        let fixed_wing = self.airframe == Airframe::FixedWing;
        let active = self.active.as_mut()?;
        let k = active.candidate.trajectory.kinematics(t_s);
        let (track_m, heading_deg) = tracking_error(steering, fixed_wing, &active.frame, &k, nav);
        let max_track_m = if fixed_wing {
            self.cfg.max_track_error_fixedwing_m
        } else {
            self.cfg.max_track_error_m
        };
        let c = &mut self.counters;
        c.max_track_error_m = c.max_track_error_m.max(track_m);
        if let Some(h) = heading_deg {
            c.max_heading_error_deg = c.max_heading_error_deg.max(h);
        }
        // NaN (a broken estimate) counts as off the plan.
        let off_track = track_m.is_nan() || track_m > max_track_m;
        let off_heading =
            heading_deg.is_some_and(|h| h.is_nan() || h > self.cfg.max_heading_error_deg);
        if !(off_track || off_heading) {
            active.off_track_since_us = None;
            return None;
        }
        let since = *active.off_track_since_us.get_or_insert(now_us);
        if (now_us.saturating_sub(since) as f64) * 1e-6 < TRACK_ERROR_PERSIST_S {
            return None;
        }
        Some(Abort::Tracking(if off_track {
            format!("{track_m:.0} m off plan")
        } else {
            format!("yaw {:.0} deg off", heading_deg.unwrap_or(f64::NAN))
        }))
    }

    fn setpoint(&self, active: &Active, t_s: f64) -> GlobalSetpoint {
        let k = active.candidate.trajectory.kinematics(t_s);
        let p = active.frame.ned_to_geodetic(&k.pos_l_m);
        let (_, _, yaw) = euler_from_quat(&k.q_lb);
        let yaw_rate = (k.q_lb * k.omega_lb_b_radps).z;
        GlobalSetpoint {
            lat_deg: p.lat_rad.to_degrees(),
            lon_deg: p.lon_rad.to_degrees(),
            alt_amsl_m: p.h_m - self.geoid_undulation_m,
            vel_ned_mps: [k.vel_l_mps.x, k.vel_l_mps.y, k.vel_l_mps.z],
            acc_ned_mps2: [k.acc_l_mps2.x, k.acc_l_mps2.y, k.acc_l_mps2.z],
            yaw_rad: yaw,
            yaw_rate_radps: yaw_rate,
        }
    }

    /// ArduPilot Rover: the velocity target due at `t_s` into the
    /// manoeuvre — the planned velocity plus [`ROVER_POSITION_GAIN_PER_S`]
    /// times the horizontal position error against the estimate `nav`
    /// (at most [`ROVER_MAX_CORRECTION_MPS`], and never slowing it below
    /// half the planned speed), level; where the planned speed is below
    /// [`ROVER_MIN_DIRECTED_MPS`] a heading target with the planned yaw.
    fn rover_target(
        &self,
        active: &Active,
        time_boot_ms: u32,
        t_s: f64,
        nav: Option<&NavOutput>,
    ) -> Result<MavMessage, command::SetpointError> {
        let k = active.candidate.trajectory.kinematics(t_s);
        let planned = nalgebra::Vector2::new(k.vel_l_mps.x, k.vel_l_mps.y);
        let (sys, comp) = self.target;
        if planned.norm() < ROVER_MIN_DIRECTED_MPS {
            // Stopped or turning on the spot: the planned heading alone,
            // no position correction (one would drive the rover off the
            // spot, or turn it round to a stop it overshot).
            let (_, _, yaw) = euler_from_quat(&k.q_lb);
            return command::heading_target_global(time_boot_ms, sys, comp, yaw);
        }
        let mut v = planned;
        if let Some(n) = nav {
            let err = (k.pos_l_m - active.frame.geodetic_to_ned(&n.position)).xy();
            let mut c = err * ROVER_POSITION_GAIN_PER_S;
            if c.norm() > ROVER_MAX_CORRECTION_MPS {
                c *= ROVER_MAX_CORRECTION_MPS / c.norm();
            }
            // Never slower than half the planned speed, never back:
            // Rover turns round to drive a velocity that points back.
            let along = planned / planned.norm();
            let slowest = -0.5 * planned.norm();
            let c_along = c.dot(&along);
            if c_along < slowest {
                c -= along * (c_along - slowest);
            }
            v += c;
        }
        command::velocity_target_global(time_boot_ms, sys, comp, [v.x, v.y, 0.0])
    }

    /// ArduPlane's bank for the planned motion `k`, rad: the planned bank
    /// as a turn rate (`g tan φ / V`) plus [`PLANE_COURSE_GAIN_PER_S`]
    /// times the course error against the estimate `nav` — the planned
    /// course turned towards the planned track by atan(e / (V T)), e the
    /// cross-track offset, T [`PLANE_CROSS_TRACK_LOOKAHEAD_S`] — flown at
    /// the estimated ground speed and clipped to the envelope's tilt limit
    /// (and [`PLANE_MAX_BANK_RAD`]). Without an estimate (or below 1 m/s)
    /// the planned bank alone.
    fn bank(
        &self,
        active: &Active,
        k: &mavins_core::kinematics::TangentKinematics,
        nav: Option<&NavOutput>,
    ) -> f64 {
        let (roll_ff, _, _) = euler_from_quat(&k.q_lb);
        let max = self.limits.max_tilt_rad.min(PLANE_MAX_BANK_RAD);
        let v_ref = k.vel_l_mps.xy();
        let Some(n) = nav.filter(|n| n.vel_ned_mps.xy().norm() > 1.0 && v_ref.norm() > 1.0) else {
            return roll_ff.clamp(-max, max);
        };
        let v = n.vel_ned_mps.xy();
        // Cross-track offset, right of the planned velocity positive.
        let right = nalgebra::Vector2::new(-v_ref.y, v_ref.x) / v_ref.norm();
        let offset = (active.frame.geodetic_to_ned(&n.position) - k.pos_l_m).xy();
        let toward_track =
            -(offset.dot(&right) / (v.norm() * PLANE_CROSS_TRACK_LOOKAHEAD_S)).atan();
        let course_err =
            mavins_core::geodesy::wrap_pi(v_ref.y.atan2(v_ref.x) + toward_track - v.y.atan2(v.x));
        let rate = G_MPS2 * roll_ff.tan() / v_ref.norm() + PLANE_COURSE_GAIN_PER_S * course_err;
        (v.norm() * rate / G_MPS2).atan().clamp(-max, max)
    }

    fn hand_back(&mut self) -> FlyAction {
        self.awaiting_hand_back_ack = true;
        let mode = command::hold_mode(self.stack, self.airframe);
        FlyAction::Send(Box::new(command::set_mode(
            self.stack,
            self.target.0,
            self.target.1,
            mode,
        )))
    }

    fn complete(&mut self) -> Vec<FlyAction> {
        let Some(a) = self.active.take() else {
            return Vec::new();
        };
        self.counters.completed += 1;
        self.latched = true;
        // The name is shortened, not the suffix the GCS plugin reads.
        let mut name = a.candidate.name.clone();
        let room = 50 - "INS:  done, hold".len();
        if name.len() > room {
            let mut end = room;
            while !name.is_char_boundary(end) {
                end -= 1;
            }
            name.truncate(end);
        }
        let t = format!("INS: {name} done, hold");
        vec![
            self.hand_back(),
            FlyAction::Report(MavSeverity::MAV_SEVERITY_NOTICE, t),
        ]
    }

    fn abort(&mut self, why: Abort) -> Vec<FlyAction> {
        self.active = None;
        self.latched = true;
        self.gcs_abort = None;
        *self.counters.aborted.entry(why.name()).or_default() += 1;
        let detail = match &why {
            Abort::Fence(w)
            | Abort::Estimator(w)
            | Abort::Tracking(w)
            | Abort::Refused(w)
            | Abort::Sensor(w) => {
                format!(": {w}")
            }
            _ => String::new(),
        };
        let mut t = format!("INS: maneuver aborted ({}){detail}", why.name());
        truncate(&mut t);
        let mut out = Vec::new();
        if why.we_hand_back() {
            out.push(self.hand_back());
        }
        out.push(FlyAction::Report(MavSeverity::MAV_SEVERITY_WARNING, t));
        out
    }
}

/// Whether a stack steered as `steering` can fly `candidate` as planned:
/// ArduPlane ([`Steering::BankAndAltitude`]) only what asks at most
/// [`PLANE_MAX_VERTICAL_MPS2`] vertically and `cfg`'s
/// `plane_max_speed_rate_mps2` along the track (checked every 0.25 s of
/// its trajectory); every other stack anything. The error names what it
/// would need.
pub fn steerable(steering: Steering, cfg: &FlyConfig, candidate: &Candidate) -> Result<(), String> {
    if steering != Steering::BankAndAltitude {
        return Ok(());
    }
    let (along, vertical) = peak_accelerations(candidate);
    if vertical > PLANE_MAX_VERTICAL_MPS2 {
        return Err(format!("ArduPlane: no pitch/climb {vertical:.1}m/s2"));
    }
    let max = cfg.plane_max_speed_rate_mps2;
    if along > max {
        return Err(format!("ArduPlane: speed rate {along:.1} > {max:.1}m/s2"));
    }
    Ok(())
}

/// A MAV_RESULT as a short word for a STATUSTEXT (≤ 11 bytes).
fn short_result(r: MavResult) -> &'static str {
    match r {
        MavResult::MAV_RESULT_ACCEPTED => "ACCEPTED",
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => "REJECTED",
        MavResult::MAV_RESULT_DENIED => "DENIED",
        MavResult::MAV_RESULT_UNSUPPORTED => "UNSUPPORTED",
        MavResult::MAV_RESULT_FAILED => "FAILED",
        MavResult::MAV_RESULT_IN_PROGRESS => "IN_PROGRESS",
        MavResult::MAV_RESULT_CANCELLED => "CANCELLED",
        _ => "REFUSED",
    }
}

/// True when `candidate` changes the speed (more than
/// [`PLANE_SPEED_CHANGE_MPS2`] along the track).
fn changes_speed(candidate: &Candidate) -> bool {
    peak_accelerations(candidate).0 > PLANE_SPEED_CHANGE_MPS2
}

/// The lowest and highest planned speed of `candidate` less its start
/// speed (every 0.25 s), m/s.
fn speed_range(candidate: &Candidate) -> (f64, f64) {
    let speed = |t: f64| candidate.trajectory.kinematics(t).vel_l_mps.norm();
    let v0 = speed(0.0);
    let n = (candidate.duration_s / 0.25).ceil() as usize;
    (0..=n)
        .map(|i| speed((i as f64 * 0.25).min(candidate.duration_s)) - v0)
        .fold((0.0f64, 0.0f64), |(lo, hi), d| (lo.min(d), hi.max(d)))
}

/// The largest along-track and vertical accelerations of `candidate`'s
/// trajectory (every 0.25 s), m/s².
fn peak_accelerations(candidate: &Candidate) -> (f64, f64) {
    let n = (candidate.duration_s / 0.25).ceil() as usize;
    let (mut along, mut vertical) = (0.0f64, 0.0f64);
    for i in 0..=n {
        let k = candidate
            .trajectory
            .kinematics((i as f64 * 0.25).min(candidate.duration_s));
        let (v, a) = (k.vel_l_mps, k.acc_l_mps2);
        if v.norm() > 1e-3 {
            along = along.max((a.dot(&v) / v.norm()).abs());
        }
        vertical = vertical.max(a.z.abs());
    }
    (along, vertical)
}

/// How far the estimate `nav` is from the planned motion `k` (in
/// `frame`): the position distance, m, and — where the stack steered as
/// `steering` is given a yaw it flies (position targets to anything but a
/// `fixed_wing`; Rover's heading targets, below
/// [`ROVER_MIN_DIRECTED_MPS`]) — the absolute heading error, deg.
fn tracking_error(
    steering: Steering,
    fixed_wing: bool,
    frame: &LocalNed,
    k: &mavins_core::kinematics::TangentKinematics,
    nav: &NavOutput,
) -> (f64, Option<f64>) {
    let track_m = (frame.geodetic_to_ned(&nav.position) - k.pos_l_m).norm();
    let yaw_commanded = match steering {
        Steering::PositionTargets => !fixed_wing,
        Steering::VelocityTargets => k.vel_l_mps.xy().norm() < ROVER_MIN_DIRECTED_MPS,
        Steering::BankAndAltitude => false,
    };
    let heading_deg = yaw_commanded.then(|| {
        let (_, _, planned) = euler_from_quat(&k.q_lb);
        let (_, _, estimated) = euler_from_quat(&nav.q_nb);
        mavins_core::geodesy::wrap_pi(estimated - planned)
            .abs()
            .to_degrees()
    });
    (track_m, heading_deg)
}

/// Truncates a STATUSTEXT to 50 bytes at a character boundary.
fn truncate(t: &mut String) {
    let mut end = t.len().min(50);
    while !t.is_char_boundary(end) {
        end -= 1;
    }
    t.truncate(end);
}

#[cfg(test)]
mod tests;
