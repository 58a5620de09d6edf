//! Guided / offboard flight: the armed state, the flight mode, and what the
//! vehicle does with the setpoints it receives.
//!
//! The scenario starts armed in its mission mode, flying its plan. In
//! GUIDED (ArduPilot) or OFFBOARD (PX4), armed, each valid setpoint
//! re-plans the truth toward it ([`Simulation::follow`]); anywhere else it is
//! ignored and counted. Once the truth has left the plan it never returns to
//! it (resuming a mission is not modelled): AUTO afterwards holds.
//!
//! **PX4** (OFFBOARD): switching in is refused (`MAV_RESULT_DENIED`) unless
//! setpoints have been arriving for [`PX4_STREAM_NEEDED_US`] with no gap
//! longer than [`PX4_OFFBOARD_TIMEOUT_US`] (PX4 needs the "proof of life"
//! stream before the switch); on the switch the latest setpoint is flown.
//! [`PX4_OFFBOARD_TIMEOUT_US`] without a setpoint in OFFBOARD is a failsafe:
//! the mode becomes AUTO.LOITER and the vehicle holds.
//!
//! **ArduPilot** (GUIDED): entering it holds where the vehicle is (as Copter
//! and Plane set the current location as the guided target); a setpoint
//! with a velocity or acceleration older than [`ARDUPILOT_GUIDED_TIMEOUT_US`]
//! makes the vehicle hold (it stays in GUIDED, as Copter's `GUID_TIMEOUT`
//! stops it); a position-only target is held indefinitely.
//!
//! Hold ([`FollowTarget::hold`]): a multirotor or rover decelerates to rest
//! and stays where it stops; a fixed-wing flies straight and level at its
//! current speed (the real stacks loiter in a circle; not modelled).
//!
//! While a re-plan was shaped by a limit (a far target, a fixed-wing turn),
//! the autopilot re-plans the current objective every
//! [`REPLAN_PERIOD_US`], as a flight stack's controller runs on between
//! setpoints. A jerk feed-forward is estimated from consecutive setpoint
//! accelerations (MAVLink carries none) and dropped once the latest setpoint
//! is older than [`JERK_FF_MAX_AGE_US`], so a stale setpoint extrapolates
//! with a constant acceleration, as in the stacks, until its timeout.
//!
//! Disarming is refused in flight (`MAV_RESULT_DENIED`) unless forced
//! (param2 = 21196); a disarmed vehicle ignores setpoints. The motion of a
//! vehicle disarmed in flight is not modelled: it holds.

use mavins_core::maneuver::trajectory::{FollowLimits, FollowTarget, TrajectoryError};
use mavins_link::autopilot::Airframe;
use mavins_link::command::SetpointDecodeError;
use mavins_link::dialect::MavResult;
use serde::Serialize;

use super::modes::{self, ArmRequest, FlightMode, ModeRequest};
use super::{Flavour, Note};
use crate::segment::VehicleKind;
use crate::simulation::{SimError, Simulation};

/// PX4: OFFBOARD without a setpoint for this long fails over to hold, µs.
pub const PX4_OFFBOARD_TIMEOUT_US: u64 = 500_000;
/// PX4: how long setpoints must have been streaming before OFFBOARD is
/// accepted, µs.
pub const PX4_STREAM_NEEDED_US: u64 = 1_000_000;
/// ArduPilot: a velocity / acceleration target older than this stops the
/// vehicle, µs (Copter `GUID_TIMEOUT` default 3 s).
pub const ARDUPILOT_GUIDED_TIMEOUT_US: u64 = 3_000_000;
/// Period of the autopilot's own re-plans while a limit shapes the motion, µs.
pub const REPLAN_PERIOD_US: u64 = 100_000;
/// Age of the latest setpoint after which its estimated jerk is dropped, µs.
pub const JERK_FF_MAX_AGE_US: u64 = 300_000;
/// Consecutive setpoints closer than this (or farther than the jerk age) do
/// not give a jerk estimate, µs.
const JERK_MIN_DT_US: u64 = 20_000;
/// At most one log line about unexecuted setpoints per this period, µs.
const LOG_PERIOD_US: u64 = 1_000_000;
/// A multirotor higher than this above the origin, or faster, is flying.
const FLYING_HEIGHT_M: f64 = 0.5;
/// See [`FLYING_HEIGHT_M`], m/s.
const FLYING_SPEED_MPS: f64 = 0.3;

/// What happened to the setpoints and mode requests, for the run report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct GuidanceCounters {
    /// Setpoint messages received (LOCAL_NED and GLOBAL_INT).
    pub received: u64,
    /// Setpoints flown (the truth was re-planned toward them).
    pub executed: u64,
    /// Ignored: the vehicle was disarmed.
    pub ignored_disarmed: u64,
    /// Ignored: the mode was not GUIDED / OFFBOARD.
    pub ignored_mode: u64,
    /// Ignored by the injected fault "accepts guided targets but does not
    /// fly them" ([`Guidance::ignore_targets`]).
    pub ignored_fault: u64,
    /// Refused: a used field was not finite (or a latitude out of range).
    pub rejected_non_finite: u64,
    /// Refused: an unsupported frame or FORCE_SET.
    pub rejected_unsupported: u64,
    /// Refused: a fixed-wing below its minimum speed.
    pub rejected_below_min_speed: u64,
    /// Refused: the attitude law could not follow (the previous motion goes on).
    pub rejected_unflyable: u64,
    /// Setpoint timeouts (PX4 failsafe to hold, ArduPilot stop).
    pub timeouts: u64,
    /// Holds started (mode changes, timeouts, disarm in flight).
    pub holds: u64,
    /// The autopilot's own re-plans (shaped motion, stale jerk dropped).
    pub replans: u64,
    /// Own re-plans the attitude law could not follow (the motion went on).
    pub replan_failures: u64,
    /// Mode changes accepted.
    pub mode_changes: u64,
    /// Mode or arming requests refused.
    pub refused_commands: u64,
}

impl GuidanceCounters {
    /// Setpoints received but not flown.
    pub fn not_executed(&self) -> u64 {
        self.ignored_disarmed
            + self.ignored_mode
            + self.ignored_fault
            + self.rejected_non_finite
            + self.rejected_unsupported
            + self.rejected_below_min_speed
            + self.rejected_unflyable
    }

    /// True when nothing guidance-related happened.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// One human-readable line.
    pub fn one_line(&self) -> String {
        format!(
            "setpoints: {} received, {} executed, ignored {} disarmed / {} mode / {} by the injected fault, rejected {} non-finite / {} unsupported / {} below min speed / {} unflyable; {} timeouts, {} holds, {} re-plans ({} failed), {} mode changes, {} commands refused",
            self.received,
            self.executed,
            self.ignored_disarmed,
            self.ignored_mode,
            self.ignored_fault,
            self.rejected_non_finite,
            self.rejected_unsupported,
            self.rejected_below_min_speed,
            self.rejected_unflyable,
            self.timeouts,
            self.holds,
            self.replans,
            self.replan_failures,
            self.mode_changes,
            self.refused_commands
        )
    }
}

/// A setpoint as received (in `L`), with its arrival time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Received {
    t_us: u64,
    target: FollowTarget,
}

/// What the vehicle is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Objective {
    /// Flying the scenario's plan.
    Plan,
    /// Following a setpoint.
    Target {
        rx: Received,
        /// Its jerk feed-forward is in the flown piece.
        jerk_used: bool,
    },
    /// Holding.
    Hold(FollowTarget),
}

/// The guidance state of an emulated autopilot; see the [module docs](self).
#[derive(Debug, Clone)]
pub struct Guidance {
    flavour: Flavour,
    airframe: Airframe,
    vehicle: VehicleKind,
    limits: FollowLimits,
    armed: bool,
    mode: FlightMode,
    objective: Objective,
    /// The last re-plan was shaped by a limit.
    shaped: bool,
    next_replan_us: u64,
    /// Start of the current unbroken setpoint stream, µs.
    stream_since_us: Option<u64>,
    /// The latest valid setpoint received (executed or not).
    latest: Option<Received>,
    counters: GuidanceCounters,
    last_log_us: Option<u64>,
    /// Injected fault: valid targets in GUIDED / OFFBOARD are accepted
    /// (the PX4 stream condition still counts them) but not flown — an
    /// autopilot with a guided-mode option off, a car-steered rover given a
    /// spot turn.
    ignore_targets: bool,
}

impl Guidance {
    /// Armed, in the mission mode, flying the plan.
    pub fn new(
        flavour: Flavour,
        airframe: Airframe,
        vehicle: VehicleKind,
        limits: FollowLimits,
    ) -> Self {
        Self {
            flavour,
            airframe,
            vehicle,
            limits,
            armed: true,
            mode: FlightMode::Mission,
            objective: Objective::Plan,
            shaped: false,
            next_replan_us: 0,
            stream_since_us: None,
            latest: None,
            counters: GuidanceCounters::default(),
            last_log_us: None,
            ignore_targets: false,
        }
    }

    /// Injects (or clears) the fault "accepts guided targets but does not
    /// fly them".
    pub fn ignore_targets(&mut self, on: bool) {
        self.ignore_targets = on;
    }

    /// True when armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The flight mode.
    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    /// HEARTBEAT `custom_mode` of the flight mode.
    pub fn custom_mode(&self) -> u32 {
        modes::custom_mode(self.flavour, self.airframe, self.mode)
    }

    /// The counters.
    pub fn counters(&self) -> &GuidanceCounters {
        &self.counters
    }

    /// The follower's limits.
    pub fn limits(&self) -> &FollowLimits {
        &self.limits
    }

    /// How long a following piece must stay flyable: until the stack's
    /// timeout (plus a re-plan period), or for ever for an ArduPilot
    /// position-only target (it settles on a steady motion).
    fn horizon_s(&self, target: &FollowTarget) -> f64 {
        let t_us = match self.flavour {
            Flavour::Px4 => PX4_OFFBOARD_TIMEOUT_US,
            Flavour::ArduPilot if target.has_velocity() || target.has_acceleration() => {
                ARDUPILOT_GUIDED_TIMEOUT_US
            }
            Flavour::ArduPilot => return f64::INFINITY,
        };
        (t_us + 2 * REPLAN_PERIOD_US) as f64 * 1e-6
    }

    fn log(&mut self, now_us: u64, notes: &mut Vec<Note>, why: &str) {
        if self.last_log_us.is_some_and(|t| now_us < t + LOG_PERIOD_US) {
            return;
        }
        self.last_log_us = Some(now_us);
        let c = &self.counters;
        notes.push(Note::Refused(format!(
            "setpoint not executed: {why} ({} received, {} executed, {} not executed so far)",
            c.received,
            c.executed,
            c.not_executed()
        )));
    }

    fn say(&self, notes: &mut Vec<Note>, text: String) {
        notes.push(Note::Guidance(text));
    }

    fn stream_alive(&self, now_us: u64) -> bool {
        match (self.latest, self.stream_since_us) {
            (Some(l), Some(since)) => {
                now_us.saturating_sub(l.t_us) <= PX4_OFFBOARD_TIMEOUT_US
                    && now_us.saturating_sub(since) >= PX4_STREAM_NEEDED_US
            }
            _ => false,
        }
    }

    /// A SET_POSITION_TARGET_* decoded at `now_us`.
    pub fn on_setpoint(
        &mut self,
        now_us: u64,
        decoded: Result<FollowTarget, SetpointDecodeError>,
        sim: &mut Simulation,
        notes: &mut Vec<Note>,
    ) {
        self.counters.received += 1;
        let mut target = match decoded {
            Ok(t) => t,
            Err(e) => {
                if e.is_non_finite() {
                    self.counters.rejected_non_finite += 1;
                } else {
                    self.counters.rejected_unsupported += 1;
                }
                self.log(now_us, notes, &e.to_string());
                return;
            }
        };
        // Jerk feed-forward from the previous setpoint's acceleration (MAVLink
        // carries none), unless the target brings its own (ArduPlane's
        // coordinated turn, `super::plane`).
        if let Some(prev) = self.latest {
            let dt_us = now_us.saturating_sub(prev.t_us);
            if (JERK_MIN_DT_US..=JERK_FF_MAX_AGE_US).contains(&dt_us) {
                let dt = dt_us as f64 * 1e-6;
                for i in 0..3 {
                    if target.jerk_mps3[i].is_some() {
                        continue;
                    }
                    if let (Some(a), Some(a0)) = (target.acc_mps2[i], prev.target.acc_mps2[i]) {
                        target.jerk_mps3[i] = Some((a - a0) / dt);
                    }
                }
            }
        }
        let gap = self
            .latest
            .map_or(u64::MAX, |l| now_us.saturating_sub(l.t_us));
        if gap > PX4_OFFBOARD_TIMEOUT_US {
            self.stream_since_us = Some(now_us);
        }
        let rx = Received {
            t_us: now_us,
            target,
        };
        self.latest = Some(rx);
        if !self.armed {
            self.counters.ignored_disarmed += 1;
            self.log(now_us, notes, "the vehicle is disarmed");
            return;
        }
        if self.mode != FlightMode::Guided {
            self.counters.ignored_mode += 1;
            let why = format!(
                "the mode is {}, not {}",
                self.mode.name(self.flavour.stack()),
                FlightMode::Guided.name(self.flavour.stack())
            );
            self.log(now_us, notes, &why);
            return;
        }
        if self.ignore_targets {
            self.counters.ignored_fault += 1;
            self.log(now_us, notes, "the injected fault ignores guided targets");
            return;
        }
        if self.execute(now_us, rx, sim, notes) {
            self.counters.executed += 1;
        }
    }

    /// Re-plans toward `rx`; false (counted, logged) when refused.
    fn execute(
        &mut self,
        now_us: u64,
        rx: Received,
        sim: &mut Simulation,
        notes: &mut Vec<Note>,
    ) -> bool {
        let horizon = self.horizon_s(&rx.target);
        match sim.follow(now_us, &rx.target, &self.limits, horizon) {
            Ok(f) => {
                self.objective = Objective::Target {
                    rx,
                    jerk_used: rx.target.jerk_mps3.iter().any(Option::is_some),
                };
                self.shaped = f.shaped;
                self.next_replan_us = now_us + REPLAN_PERIOD_US;
                true
            }
            Err(SimError::Trajectory(e)) => {
                match e {
                    TrajectoryError::BelowMinSpeed { .. } => {
                        self.counters.rejected_below_min_speed += 1;
                    }
                    TrajectoryError::NonFinite { .. } => self.counters.rejected_non_finite += 1,
                    _ => self.counters.rejected_unflyable += 1,
                }
                self.log(now_us, notes, &e.to_string());
                false
            }
        }
    }

    /// Starts holding (no-op when already holding).
    fn hold(&mut self, now_us: u64, sim: &mut Simulation, notes: &mut Vec<Note>, why: &str) {
        if matches!(self.objective, Objective::Hold(_)) {
            return;
        }
        match sim.hold(now_us, &self.limits, f64::INFINITY) {
            Ok((target, f)) => {
                self.objective = Objective::Hold(target);
                self.shaped = f.shaped;
                self.next_replan_us = now_us + REPLAN_PERIOD_US;
                self.counters.holds += 1;
                self.say(notes, format!("holding: {why}"));
            }
            Err(e) => {
                self.counters.rejected_unflyable += 1;
                notes.push(Note::Refused(format!("cannot hold ({why}): {e}")));
            }
        }
    }

    /// True once the truth has left the plan.
    fn following(sim: &Simulation) -> bool {
        sim.truth_model().trajectory().following_since_s().is_some()
    }

    /// A mode request at `now_us`; returns the COMMAND_ACK result.
    pub fn on_mode_request(
        &mut self,
        now_us: u64,
        req: ModeRequest,
        sim: &mut Simulation,
        notes: &mut Vec<Note>,
    ) -> MavResult {
        let mode = match req {
            ModeRequest::Mode(m) => m,
            ModeRequest::Refused { result, why } => {
                self.counters.refused_commands += 1;
                notes.push(Note::Refused(why));
                return result;
            }
        };
        if mode == self.mode {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let name = mode.name(self.flavour.stack());
        if mode == FlightMode::Guided && self.flavour == Flavour::Px4 && !self.stream_alive(now_us)
        {
            self.counters.refused_commands += 1;
            notes.push(Note::Refused(format!(
                "{name} refused: no setpoint stream (PX4 needs setpoints for {} s, each within {} s, before the switch)",
                PX4_STREAM_NEEDED_US as f64 * 1e-6,
                PX4_OFFBOARD_TIMEOUT_US as f64 * 1e-6
            )));
            return MavResult::MAV_RESULT_DENIED;
        }
        let from = self.mode.name(self.flavour.stack());
        self.mode = mode;
        self.counters.mode_changes += 1;
        self.say(notes, format!("mode {from} → {name}"));
        if self.armed {
            self.engage(now_us, sim, notes);
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// What the vehicle does on entering its mode armed.
    fn engage(&mut self, now_us: u64, sim: &mut Simulation, notes: &mut Vec<Note>) {
        match self.mode {
            FlightMode::Guided => match (self.flavour, self.latest) {
                // The latest setpoint (already counted as ignored) is flown
                // (not with the injected fault: nothing is).
                (Flavour::Px4, Some(rx)) if self.stream_alive(now_us) && !self.ignore_targets => {
                    if !self.execute(now_us, rx, sim, notes) {
                        self.hold(now_us, sim, notes, "the latest setpoint cannot be flown");
                    }
                }
                _ => self.hold(
                    now_us,
                    sim,
                    notes,
                    "GUIDED entered: holding until a setpoint",
                ),
            },
            FlightMode::Hold => self.hold(now_us, sim, notes, "hold mode"),
            FlightMode::Mission => {
                if Self::following(sim) {
                    self.hold(
                        now_us,
                        sim,
                        notes,
                        "resuming the mission after guided flight is not modelled",
                    );
                }
            }
        }
    }

    /// An arm / disarm request (`None`: a bad param1); returns the result.
    pub fn on_arm_request(
        &mut self,
        now_us: u64,
        req: Option<ArmRequest>,
        sim: &mut Simulation,
        notes: &mut Vec<Note>,
    ) -> MavResult {
        match req {
            None => {
                self.counters.refused_commands += 1;
                notes.push(Note::Refused(
                    "COMPONENT_ARM_DISARM: param1 must be 1 (arm) or 0 (disarm)".into(),
                ));
                MavResult::MAV_RESULT_DENIED
            }
            Some(ArmRequest::Arm) => {
                if !self.armed {
                    self.armed = true;
                    self.say(notes, "armed".into());
                    if self.mode != FlightMode::Mission || Self::following(sim) {
                        self.engage(now_us, sim, notes);
                    }
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            Some(ArmRequest::Disarm { force }) => {
                if !self.armed {
                    return MavResult::MAV_RESULT_ACCEPTED;
                }
                if self.flying(now_us, sim) && !force {
                    self.counters.refused_commands += 1;
                    notes.push(Note::Refused(
                        "disarm refused: the vehicle is flying (param2 = 21196 forces)".into(),
                    ));
                    return MavResult::MAV_RESULT_DENIED;
                }
                self.armed = false;
                self.say(notes, "disarmed".into());
                if Self::following(sim) {
                    self.hold(
                        now_us,
                        sim,
                        notes,
                        "disarmed (the motion of a disarmed vehicle is not modelled)",
                    );
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
        }
    }

    fn flying(&self, now_us: u64, sim: &Simulation) -> bool {
        let f = sim.flat_at(now_us as f64 * 1e-6);
        match self.vehicle {
            VehicleKind::Fixedwing => true,
            VehicleKind::Rover => false,
            VehicleKind::Multirotor => {
                -f.pos_m.z > FLYING_HEIGHT_M || f.vel_mps.norm() > FLYING_SPEED_MPS
            }
        }
    }

    /// The autopilot's own re-plan toward `target` (not a new setpoint:
    /// failures are counted apart and the previous motion goes on).
    fn replan(&mut self, now_us: u64, target: &FollowTarget, sim: &mut Simulation) -> bool {
        self.next_replan_us = now_us + REPLAN_PERIOD_US;
        let horizon = match self.objective {
            Objective::Hold(_) => f64::INFINITY,
            _ => self.horizon_s(target),
        };
        match sim.follow(now_us, target, &self.limits, horizon) {
            Ok(f) => {
                self.shaped = f.shaped;
                self.counters.replans += 1;
                true
            }
            Err(_) => {
                self.counters.replan_failures += 1;
                false
            }
        }
    }

    /// The autopilot's main-loop tick at `now_us`: timeouts and its own
    /// re-plans.
    pub fn tick(&mut self, now_us: u64, sim: &mut Simulation, notes: &mut Vec<Note>) {
        if !self.armed {
            return;
        }
        let age = self
            .latest
            .map_or(u64::MAX, |l| now_us.saturating_sub(l.t_us));
        if self.flavour == Flavour::Px4
            && self.mode == FlightMode::Guided
            && age > PX4_OFFBOARD_TIMEOUT_US
        {
            self.counters.timeouts += 1;
            let from = self.mode.name(self.flavour.stack());
            self.mode = FlightMode::Hold;
            self.say(
                notes,
                format!(
                    "offboard lost: no setpoint for {} s, failsafe {from} → {}",
                    PX4_OFFBOARD_TIMEOUT_US as f64 * 1e-6,
                    self.mode.name(self.flavour.stack())
                ),
            );
            self.hold(now_us, sim, notes, "offboard failsafe");
            return;
        }
        match self.objective {
            Objective::Plan => {}
            Objective::Target { rx, jerk_used } => {
                let moving = rx.target.has_velocity() || rx.target.has_acceleration();
                // ArduPilot times out from the last target it accepted.
                let accepted_age = now_us.saturating_sub(rx.t_us);
                if self.flavour == Flavour::ArduPilot
                    && moving
                    && accepted_age > ARDUPILOT_GUIDED_TIMEOUT_US
                {
                    self.counters.timeouts += 1;
                    self.hold(
                        now_us,
                        sim,
                        notes,
                        "no velocity/acceleration setpoint for 3 s: stopping",
                    );
                } else if jerk_used && accepted_age > JERK_FF_MAX_AGE_US {
                    let mut stale = rx;
                    stale.target.jerk_mps3 = [None; 3];
                    self.objective = Objective::Target {
                        rx: stale,
                        jerk_used: false,
                    };
                    self.replan(now_us, &stale.target, sim);
                } else if self.shaped && now_us >= self.next_replan_us {
                    self.replan(now_us, &rx.target, sim);
                }
            }
            Objective::Hold(target) => {
                if self.shaped && now_us >= self.next_replan_us {
                    self.replan(now_us, &target, sim);
                }
            }
        }
    }
}
