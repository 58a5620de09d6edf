//! Autopilot emulation, sans I/O: an [`Autopilot`] turns the simulation's
//! events into the MAVLink messages PX4 or ArduPilot would send, answers
//! the requests a companion computer sends, and scores the estimates it
//! receives. The runner (`crate::runner`) moves the messages over a link.
//!
//! Clocks: the autopilot's boot clock runs [`AutopilotConfig::boot_offset_us`]
//! ahead of simulation time (the vehicle was powered up before the scenario
//! starts); its Unix clock is [`AutopilotConfig::unix_time_at_start_us`] +
//! simulation time. Both are fixed, so a run is a pure function of the seed
//! and of the requests and the simulation times at which they arrive.
//!
//! | | `px4` | `ardupilot` |
//! |---|---|---|
//! | HEARTBEAT | `MAV_AUTOPILOT_PX4`, armed, AUTO.MISSION at start, 1 Hz | `MAV_AUTOPILOT_ARDUPILOTMEGA`, armed, AUTO at start, 1 Hz |
//! | streams at start | HIGHRES_IMU 50 Hz, ATTITUDE 100 Hz, GPS_RAW_INT every fix, SYSTEM_TIME 1 Hz, TIMESYNC 10 Hz | none |
//! | IMU | HIGHRES_IMU: `time_usec` = sample time; temperature = the barometer's; the mean of the sample and the one before (PX4's trapezoidal integration over `IMU_INTEG_RATE` = the IMU's rate, stamped at the interval's end: half a sample interval late) | RAW_IMU (`time_usec`), SCALED_IMU / SCALED_IMU2 (`time_boot_ms`) = send time; counts truncated toward zero; the sample through the gyro's harmonic notch when on ([`notch`]) and `LowPassFilter2p` at `INS_GYRO_FILTER` / `INS_ACCEL_FILTER` ([`ImuLowPass`]) |
//! | GPS_RAW_INT | each new fix once, `time_usec` = arrival (µs) | at the stream rate, repeating the last fix (same `time_usec` = arrival ms × 1000) |
//! | also | ATTITUDE (truth + the autopilot's own attitude error, `attitude_error_rpy_rad`) | ATTITUDE (the same), SIMSTATE (truth), SYSTEM_TIME, EKF_STATUS_REPORT |
//! | rate rule | [`streams::Rule::Px4`] | [`streams::Rule::ArduPilot`], ≤ 200 Hz |
//! | requests | SET_MESSAGE_INTERVAL, REQUEST_MESSAGE | + REQUEST_DATA_STREAM, PARAM_REQUEST_READ of `INS_GYRO_FILTER` / `INS_ACCEL_FILTER` and the harmonic notches' (`INS_HNTCH_*`, [`notch`]) |
//! | flight | DO_SET_MODE / SET_MODE (AUTO.MISSION, AUTO.LOITER, OFFBOARD), ARM_DISARM, setpoints in OFFBOARD | the same (AUTO, LOITER / HOLD, GUIDED), setpoints in GUIDED |
//!
//! Both answer TIMESYNC requests (`tc1` = boot clock in ns, `ts1` echoed)
//! and score ODOMETRY / VISION_POSITION_ESTIMATE / GPS_INPUT against the
//! truth ([`crate::score`]). The simulator has one IMU: ArduPilot's
//! SCALED_IMU2 (its second IMU) repeats IMU 0's sample.
//!
//! Flight modes, arming and SET_POSITION_TARGET_LOCAL_NED /
//! SET_POSITION_TARGET_GLOBAL_INT setpoints: [`guidance`] (what the vehicle
//! does), [`modes`] (which mode and arming requests are honoured; the
//! stacks' mode numbers are [`mavins_link::modes`]), [`setpoint`] (a
//! setpoint decoded by [`mavins_link::command::decode_setpoint`], placed in
//! the scenario's tangent frame), [`plane`] (ArduPlane's GUIDED: a forced
//! bank from SET_ATTITUDE_TARGET and a GLOBAL_INT's altitude, its only
//! way of being steered).

pub mod ardupilot;
pub mod guidance;
pub mod modes;
pub mod notch;
pub mod plane;
pub mod px4;
pub mod setpoint;
pub mod streams;

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

use mavins_core::attitude::euler_from_quat;
use mavins_core::geodesy::LocalNed;
use mavins_core::lowpass::{ardupilot_default_cutoffs_hz, Butterworth2};
use mavins_core::maneuver::trajectory::{FollowLimits, FollowTarget};
use mavins_core::sample::{BaroSample, GpsSample, ImuSample};
use mavins_link::autopilot::{
    self as ap, Airframe, EkfStatus, GpsRawFix, HighresBaro, Quantise, Request, SimState, Stack,
    AUTOPILOT_COMPONENT_ID, EKF_HEALTHY_FLAGS,
};
use mavins_link::command::SetpointDecodeError;
use mavins_link::dialect::{EkfStatusFlags, MavCmd, MavResult};
use mavins_link::estimate::{decode_estimate, ExternalEstimate};
use mavins_link::firmware::{autopilot_version, FirmwareVersion, MSG_AUTOPILOT_VERSION};
use mavins_link::outbound::MessageInterval;
use mavins_link::params;
use mavins_link::plane_guided;
use mavins_link::{MavHeader, MavMessage};
use nalgebra::Vector2;
use nalgebra::Vector3;

use crate::scenario::Scenario;
use crate::score::{Score, Scored, Scorer};
use crate::segment::VehicleKind;
use crate::simulation::{SimEvent, Simulation};
use guidance::{Guidance, GuidanceCounters};
use modes::FlightMode;
use notch::ardupilot_notch_opts;
use streams::{Interval, Msg, Rule, Streams};

/// Which autopilot to emulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Flavour {
    /// PX4 on an onboard link.
    Px4,
    /// ArduPilot (Copter, Plane or Rover by the scenario's vehicle).
    ArduPilot,
}

impl Flavour {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Flavour::Px4 => "px4",
            Flavour::ArduPilot => "ardupilot",
        }
    }

    /// The stack in `mavins_link`'s terms (its mode table, heartbeats).
    pub fn stack(self) -> Stack {
        match self {
            Flavour::Px4 => Stack::Px4,
            Flavour::ArduPilot => Stack::ArduPilot,
        }
    }

    fn rule(self) -> Rule {
        match self {
            Flavour::Px4 => Rule::Px4,
            Flavour::ArduPilot => Rule::ArduPilot,
        }
    }

    /// True for the messages this flavour can send.
    pub fn supports(self, msg: Msg) -> bool {
        match self {
            Flavour::Px4 => px4::supports(msg),
            Flavour::ArduPilot => ardupilot::supports(msg),
        }
    }

    /// The interval `msg` has at start and that interval 0 restores.
    pub fn default_interval(self, msg: Msg) -> Interval {
        match self {
            Flavour::Px4 => px4::default_interval(msg),
            Flavour::ArduPilot => ardupilot::default_interval(msg),
        }
    }
}

impl fmt::Display for Flavour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown flavour name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown flavour '{0}'; use px4 or ardupilot")]
pub struct UnknownFlavour(pub String);

impl FromStr for Flavour {
    type Err = UnknownFlavour;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "px4" => Ok(Flavour::Px4),
            "ardupilot" | "apm" | "arducopter" => Ok(Flavour::ArduPilot),
            _ => Err(UnknownFlavour(s.to_string())),
        }
    }
}

/// Settings of an emulated autopilot. `AutopilotConfig::new` gives the
/// documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutopilotConfig {
    /// Which autopilot.
    pub flavour: Flavour,
    /// MAVLink system id (default 1); the component id is 1 (AUTOPILOT1).
    pub system_id: u8,
    /// Boot clock at simulation time 0, µs (default 10 s).
    pub boot_offset_us: u64,
    /// Unix time at simulation time 0, µs (default 2026-06-01T00:00:00Z).
    pub unix_time_at_start_us: u64,
    /// Geoid undulation N, m: GPS_RAW_INT `alt` = h − N (default 0: the
    /// simulated geoid is the ellipsoid).
    pub geoid_undulation_m: f64,
    /// A fixed-wing reports an airspeed sensor in SYS_STATUS (default
    /// true; false: the aircraft flies on the AHRS's airspeed estimate).
    pub airspeed_sensor: bool,
    /// Injected fault: guided targets are accepted but not flown (default
    /// false).
    pub ignore_guided_targets: bool,
    /// The autopilot's own attitude error in its ATTITUDE messages (its EKF
    /// uses a magnetometer): roll, pitch, yaw offsets from the truth, rad
    /// (default 0.3°, −0.4°, 4°: a typical compass heading error).
    pub attitude_error_rpy_rad: [f64; 3],
    /// The low-pass filter on the IMU values the autopilot streams; None:
    /// the stack's default for the vehicle ([`ImuLowPass::stack_default`]).
    pub imu_lowpass: Option<ImuLowPass>,
    /// PX4 only: HIGHRES_IMU has EKF2's bias estimates subtracted, here
    /// modelled as a first-order lag of the true effective biases with this
    /// time constant, s, started from zero at boot (EKF2 starts knowing no
    /// bias). None (default): not subtracted.
    pub ekf2_bias_tau_s: Option<f64>,
    /// ArduPilot only: its first harmonic notch on the gyro
    /// (`INS_HNTCH_*`), run before the low-pass filter as its 1 kHz gyro
    /// backend does ([`notch::GyroNotchBackend`]). None (default): off, as
    /// ArduPilot ships (`INS_HNTCH_ENABLE` = 0). A multi-source notch
    /// answers `MODE` 3 (ESC telemetry), whose sources a companion counts
    /// from the HEARTBEAT's vehicle type: give it 4 sources (the simulated
    /// multirotor is a quad; a fixed wing counts as 4 too).
    pub gyro_notch: Option<mavins_core::notch::HarmonicNotch>,
    /// PX4 only: SCALED_IMU from a second IMU, as when EKF2's primary (what
    /// HIGHRES_IMU carries) is not instance 0: the same motion with this
    /// IMU's own offset and white noise. None (default): SCALED_IMU is
    /// HIGHRES_IMU's IMU.
    pub px4_scaled_imu_second_imu: Option<SecondImu>,
    /// The firmware version AUTOPILOT_VERSION reports when asked
    /// (`MAV_CMD_REQUEST_MESSAGE` 148). Default: PX4 1.15.4, ArduPilot
    /// 4.5.7.
    pub firmware: FirmwareVersion,
}

/// A second IMU on the same board: what it adds to the first one's
/// sample (SI units, body axes; noise per sample, seeded).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondImu {
    /// Gyro offset from the first IMU, rad/s.
    pub gyro_offset_radps: [f64; 3],
    /// Accelerometer offset, m/s².
    pub accel_offset_mps2: [f64; 3],
    /// Gyro white noise per sample, rad/s (1σ).
    pub gyro_noise_radps: f64,
    /// Accelerometer white noise per sample, m/s² (1σ).
    pub accel_noise_mps2: f64,
    /// Seed of its noise.
    pub seed: u64,
}

impl SecondImu {
    /// An ICM-42688-P beside the first: 1–2 mrad/s and 20–50 mG apart, and
    /// the datasheet's noise densities (2.8 mdeg/s/√Hz, 70 µg/√Hz) per
    /// sample at 200 Hz (over the 100 Hz Nyquist band).
    pub fn consumer(seed: u64) -> Self {
        Self {
            gyro_offset_radps: [1e-3, 2e-3, -1.5e-3],
            accel_offset_mps2: [0.2, -0.3, 0.5],
            gyro_noise_radps: 2.8e-3f64.to_radians() * 10.0,
            accel_noise_mps2: 70e-6 * 9.80665 * 10.0,
            seed,
        }
    }
}

/// Cutoffs of an autopilot's two-pole low-pass filter on the IMU values it
/// streams ([`mavins_core::lowpass`]), Hz; 0 = no filter. The filter runs
/// at the scenario's IMU rate (the emulated main loop); a cutoff not below
/// that rate's Nyquist frequency is no filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuLowPass {
    /// Gyro cutoff (ArduPilot `INS_GYRO_FILTER`), Hz.
    pub gyro_hz: f64,
    /// Accelerometer cutoff (ArduPilot `INS_ACCEL_FILTER`), Hz.
    pub accel_hz: f64,
}

impl ImuLowPass {
    /// No filter.
    pub const NONE: Self = Self {
        gyro_hz: 0.0,
        accel_hz: 0.0,
    };

    /// What `flavour` streams by default for `vehicle`: ArduPilot's
    /// RAW_IMU / SCALED_IMU2 are its filtered values (`INS_GYRO_FILTER` /
    /// `INS_ACCEL_FILTER` 20 / 20 Hz on Copter and Plane, 4 / 10 Hz on
    /// Rover); PX4 does not low-pass filter HIGHRES_IMU (it is the mean
    /// over its integration interval instead, [`Autopilot`]).
    pub fn stack_default(flavour: Flavour, vehicle: VehicleKind) -> Self {
        match flavour {
            Flavour::Px4 => Self::NONE,
            Flavour::ArduPilot => {
                let (gyro_hz, accel_hz) = ardupilot_default_cutoffs_hz(vehicle);
                Self { gyro_hz, accel_hz }
            }
        }
    }
}

/// 2026-06-01T00:00:00Z, µs since the Unix epoch.
pub const DEFAULT_UNIX_START_US: u64 = 1_780_272_000_000_000;

impl AutopilotConfig {
    /// The defaults for `flavour`.
    pub fn new(flavour: Flavour) -> Self {
        Self {
            flavour,
            system_id: 1,
            boot_offset_us: 10_000_000,
            unix_time_at_start_us: DEFAULT_UNIX_START_US,
            geoid_undulation_m: 0.0,
            airspeed_sensor: true,
            ignore_guided_targets: false,
            attitude_error_rpy_rad: [0.3f64.to_radians(), -0.4f64.to_radians(), 4f64.to_radians()],
            imu_lowpass: None,
            ekf2_bias_tau_s: None,
            gyro_notch: None,
            px4_scaled_imu_second_imu: None,
            firmware: match flavour {
                Flavour::Px4 => FirmwareVersion::release(1, 15, 4),
                Flavour::ArduPilot => FirmwareVersion::release(4, 5, 7),
            },
        }
    }
}

/// Something the autopilot did that a log should show.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// A stream's interval changed.
    StreamChanged {
        /// The message.
        msg: Msg,
        /// Its new interval.
        interval: Interval,
    },
    /// A request that was refused.
    Refused(String),
    /// An estimate, scored.
    Estimate(Scored),
    /// A flight-mode, arming or hold event.
    Guidance(String),
}

/// PX4's IMU integration rate parameter, Hz (INT32).
pub const PX4_INTEGRATION_RATE_PARAM: &str = "IMU_INTEG_RATE";

/// Helper: GPS age after which ArduPilot's EKF loses absolute position, µs.
const EKF_GPS_TIMEOUT_US: u64 = 1_000_000;
/// ArduPilot's GPS timeout (`AP_GPS` reports no fix after it), µs.
const ARDUPILOT_GPS_TIMEOUT_US: u64 = 4_000_000;

/// An emulated autopilot; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct Autopilot {
    cfg: AutopilotConfig,
    airframe: Airframe,
    guidance: Guidance,
    /// ArduPlane's forced roll and target altitude in GUIDED.
    plane: plane::PlaneGuided,
    frame: LocalNed,
    streams: Streams,
    scorer: Scorer,
    last_imu: Option<ImuSample>,
    /// The last simulated sample (PX4's interval mean starts from it).
    last_raw_imu: Option<ImuSample>,
    /// PX4's `vehicle_imu` (the interval mean before EKF2's biases are
    /// subtracted): what its SCALED_IMU carries.
    last_vehicle_imu: Option<ImuSample>,
    /// The second IMU's noise (`px4_scaled_imu_second_imu`).
    second_imu_rng: Option<rand_chacha::ChaCha8Rng>,
    /// The simulated IMU's rate, Hz.
    imu_rate_hz: u32,
    /// PX4's EKF2 bias estimates (gyro rad/s, accelerometer m/s²) and
    /// when they were last advanced (µs), when modelled.
    ekf2_bias: Option<(Vector3<f64>, Vector3<f64>, u64)>,
    /// The streamed IMU values' low-pass filters (gyro, accelerometer).
    imu_filters: (Option<Butterworth2>, Option<Butterworth2>),
    /// Their cutoffs (`INS_GYRO_FILTER`, `INS_ACCEL_FILTER`).
    imu_lowpass: ImuLowPass,
    /// ArduPilot's harmonic notch on the gyro, when on.
    gyro_notch: Option<notch::GyroNotchBackend>,
    last_gps: Option<GpsSample>,
    pending_baro: Option<BaroSample>,
    now_us: u64,
    sent: BTreeMap<&'static str, u64>,
    notes: Vec<Note>,
}

impl Autopilot {
    /// An autopilot flying `scenario`'s vehicle, streams as at boot.
    pub fn new(cfg: AutopilotConfig, scenario: &Scenario) -> Self {
        let airframe = match scenario.vehicle {
            VehicleKind::Multirotor => Airframe::Multirotor,
            VehicleKind::Fixedwing => Airframe::FixedWing,
            VehicleKind::Rover => Airframe::Rover,
        };
        let mut limits = FollowLimits::for_vehicle(scenario.vehicle);
        if scenario.vehicle == VehicleKind::Fixedwing
            && scenario.initial.speed_mps >= limits.min_speed_mps
        {
            limits.cruise_speed_mps = scenario.initial.speed_mps;
        }
        if cfg.flavour == Flavour::ArduPilot && airframe == Airframe::FixedWing {
            // ArduPlane banks up to its ROLL_LIMIT_DEG when a companion
            // forces the roll ([`plane`]): a turn's acceleration up to
            // g tan 45°.
            limits.max_accel_mps2 = limits
                .max_accel_mps2
                .max(mavins_core::imu_error::STANDARD_GRAVITY_MPS2 * plane::ROLL_LIMIT_RAD.tan());
        }
        let mut guidance = Guidance::new(cfg.flavour, airframe, scenario.vehicle, limits);
        guidance.ignore_targets(cfg.ignore_guided_targets);
        let lowpass = cfg
            .imu_lowpass
            .unwrap_or_else(|| ImuLowPass::stack_default(cfg.flavour, scenario.vehicle));
        let rate_hz = f64::from(scenario.imu.rate_hz);
        // What is not filtered (a cutoff at or above Nyquist) answers 0.
        let answered = ImuLowPass {
            gyro_hz: if Butterworth2::new(rate_hz, lowpass.gyro_hz).is_ok() {
                lowpass.gyro_hz
            } else {
                0.0
            },
            accel_hz: if Butterworth2::new(rate_hz, lowpass.accel_hz).is_ok() {
                lowpass.accel_hz
            } else {
                0.0
            },
        };
        let imu_filters = (
            Butterworth2::new(rate_hz, lowpass.gyro_hz).ok(),
            Butterworth2::new(rate_hz, lowpass.accel_hz).ok(),
        );
        let mut streams = Streams::new(cfg.flavour.rule());
        match cfg.flavour {
            Flavour::Px4 => px4::default_streams(&mut streams),
            Flavour::ArduPilot => ardupilot::default_streams(&mut streams),
        }
        Self {
            cfg,
            airframe,
            guidance,
            plane: plane::PlaneGuided::default(),
            frame: LocalNed::new(scenario.origin_geodetic()),
            streams,
            scorer: Scorer::new(
                scenario.origin_geodetic(),
                cfg.geoid_undulation_m,
                cfg.boot_offset_us,
            )
            .with_outages(
                scenario
                    .gps
                    .outages
                    .iter()
                    .map(|o| {
                        let a = (o.start_s * 1e6) as u64;
                        (a, a + (o.duration_s * 1e6) as u64)
                    })
                    .collect(),
            ),
            last_imu: None,
            last_raw_imu: None,
            last_vehicle_imu: None,
            second_imu_rng: None,
            imu_rate_hz: scenario.imu.rate_hz,
            ekf2_bias: None,
            imu_filters,
            imu_lowpass: answered,
            gyro_notch: cfg
                .gyro_notch
                .filter(|_| cfg.flavour == Flavour::ArduPilot)
                .map(notch::GyroNotchBackend::new),
            last_gps: None,
            pending_baro: None,
            now_us: 0,
            sent: BTreeMap::new(),
            notes: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &AutopilotConfig {
        &self.cfg
    }

    /// The header of the autopilot's frames (system id, component 1).
    pub fn header(&self) -> MavHeader {
        mavins_link::outbound::header(self.cfg.system_id, AUTOPILOT_COMPONENT_ID)
    }

    /// The score of the estimates received so far.
    pub fn score(&self) -> &Score {
        self.scorer.score()
    }

    /// Messages produced so far, by name.
    pub fn sent_counts(&self) -> &BTreeMap<&'static str, u64> {
        &self.sent
    }

    /// What happened to setpoints and mode requests so far.
    pub fn guidance_counters(&self) -> &GuidanceCounters {
        self.guidance.counters()
    }

    /// True when armed.
    pub fn armed(&self) -> bool {
        self.guidance.armed()
    }

    /// The flight mode.
    pub fn flight_mode(&self) -> FlightMode {
        self.guidance.mode()
    }

    /// The interval of `msg` now.
    pub fn interval(&self, msg: Msg) -> Interval {
        self.streams.interval(msg)
    }

    /// Takes the notes (stream changes, refusals, scored estimates) since
    /// the last call.
    pub fn take_notes(&mut self) -> Vec<Note> {
        std::mem::take(&mut self.notes)
    }

    /// Boot clock at simulation time `t_us`, µs.
    pub fn boot_us(&self, t_us: u64) -> u64 {
        t_us + self.cfg.boot_offset_us
    }

    fn boot_ms(&self, t_us: u64) -> u32 {
        // Wraps after 49.7 days, as the field does.
        (self.boot_us(t_us) / 1000) as u32
    }

    fn emit(&mut self, msg: Msg, m: MavMessage, out: &mut Vec<MavMessage>) {
        *self.sent.entry(msg.name()).or_default() += 1;
        out.push(m);
    }

    /// Handles one simulation event, appending what the autopilot sends at
    /// its time to `out`. At IMU samples (its main-loop ticks) the guidance
    /// checks its timeouts and re-plans, which may change the truth's future.
    pub fn on_event(&mut self, ev: &SimEvent, sim: &mut Simulation, out: &mut Vec<MavMessage>) {
        self.now_us = self.now_us.max(ev.t_us());
        match ev {
            SimEvent::Imu(s) => {
                let mut streamed = *s;
                if self.cfg.flavour == Flavour::Px4 {
                    // PX4's `vehicle_imu`: the raw samples integrated
                    // trapezoidally over its interval (here one sample, as
                    // `IMU_INTEG_RATE` = the IMU's rate) and divided by it,
                    // stamped at the interval's last sample — the motion
                    // half an interval before the stamp. (The first sample
                    // has nothing before it and goes as it is: the
                    // estimator re-stamps it by half an interval too, a
                    // negligible error once.)
                    if let Some(p) = self.last_raw_imu {
                        streamed.gyro_radps = (p.gyro_radps + s.gyro_radps) * 0.5;
                        streamed.accel_mps2 = (p.accel_mps2 + s.accel_mps2) * 0.5;
                    }
                }
                self.last_raw_imu = Some(*s);
                self.last_vehicle_imu = Some(streamed);
                if let (Flavour::Px4, Some(tau_s)) = (self.cfg.flavour, self.cfg.ekf2_bias_tau_s) {
                    // EKF2 has run since boot (`boot_offset_us` before the
                    // simulation's start), from zero.
                    let e = sim.sensor_errors();
                    let boot_us = self.boot_us(s.t_us);
                    let (g, a, last) =
                        self.ekf2_bias
                            .get_or_insert((Vector3::zeros(), Vector3::zeros(), 0));
                    let k = 1.0
                        - (-(boot_us.saturating_sub(*last) as f64 * 1e-6) / tau_s.max(1e-3)).exp();
                    *g += (e.gyro_bias_radps - *g) * k;
                    *a += (e.accel_bias_mps2 - *a) * k;
                    *last = boot_us;
                    streamed.gyro_radps -= *g;
                    streamed.accel_mps2 -= *a;
                }
                // The notch, then the low-pass filter (ArduPilot's; PX4 only
                // when configured for a test) run on what the stack has made
                // of the sample.
                if let Some(n) = &mut self.gyro_notch {
                    streamed.gyro_radps = n.apply(s.t_us, &streamed.gyro_radps);
                }
                if let Some(f) = &mut self.imu_filters.0 {
                    streamed.gyro_radps = f.apply(&streamed.gyro_radps);
                }
                if let Some(f) = &mut self.imu_filters.1 {
                    streamed.accel_mps2 = f.apply(&streamed.accel_mps2);
                }
                self.last_imu = Some(streamed);
                self.guidance.tick(s.t_us, sim, &mut self.notes);
                self.tick(s.t_us, sim, out);
            }
            SimEvent::Gps(g) => {
                self.last_gps = Some(*g);
                if self.cfg.flavour == Flavour::Px4
                    && self.streams.due(Msg::GpsRawInt, self.boot_us(g.t_us))
                {
                    let m = self.gps_message(g, g.t_us);
                    self.emit(Msg::GpsRawInt, m, out);
                }
            }
            SimEvent::Baro(b) => self.pending_baro = Some(*b),
        }
    }

    /// The autopilot's main-loop tick at an IMU sample.
    fn tick(&mut self, t_us: u64, sim: &Simulation, out: &mut Vec<MavMessage>) {
        let boot = self.boot_us(t_us);
        for msg in Msg::ALL {
            if msg == Msg::GpsRawInt && self.cfg.flavour == Flavour::Px4 {
                continue; // PX4 sends each new fix at its arrival.
            }
            if self.streams.interval(msg) == Interval::Off || !self.streams.due(msg, boot) {
                continue;
            }
            if let Some(m) = self.build(msg, t_us, sim) {
                self.emit(msg, m, out);
            }
        }
    }

    /// The message `msg` at simulation time `t_us`, if there is data for it.
    fn build(&mut self, msg: Msg, t_us: u64, sim: &Simulation) -> Option<MavMessage> {
        let boot = self.boot_us(t_us);
        let ms = self.boot_ms(t_us);
        let q = match self.cfg.flavour {
            Flavour::Px4 => Quantise::Nearest,
            Flavour::ArduPilot => Quantise::TowardZero,
        };
        Some(match msg {
            Msg::Heartbeat => ap::autopilot_heartbeat(
                self.cfg.flavour.stack(),
                self.airframe,
                self.guidance.custom_mode(),
                self.guidance.armed(),
            ),
            Msg::SystemTime => ap::system_time(self.cfg.unix_time_at_start_us + t_us, ms),
            Msg::Timesync => ap::timesync(0, (boot * 1000) as i64, 0, 0),
            Msg::HighresImu => {
                let imu = self.last_imu?;
                let baro = self.pending_baro.take().map(|b| HighresBaro {
                    abs_pressure_hpa: isa_pressure_hpa(b.alt_m),
                    pressure_alt_m: b.alt_m,
                    // The barometer sits on the IMU's board.
                    temperature_c: imu.temperature_c.unwrap_or(20.0),
                });
                ap::highres_imu(self.boot_us(imu.t_us), &imu, baro.as_ref())
            }
            Msg::RawImu => ap::raw_imu(boot, &self.last_imu?, q),
            // PX4's SCALED_IMU: `vehicle_imu` without EKF2's biases, in
            // counts its C casts truncate, stamped with the publication's ms.
            Msg::ScaledImu if self.cfg.flavour == Flavour::Px4 => {
                let mut imu = self.last_vehicle_imu?;
                if let Some(s) = self.cfg.px4_scaled_imu_second_imu {
                    use rand::{Rng, SeedableRng};
                    let rng = self
                        .second_imu_rng
                        .get_or_insert_with(|| rand_chacha::ChaCha8Rng::seed_from_u64(s.seed));
                    let mut n = || -> f64 { rng.sample(rand_distr::StandardNormal) };
                    imu.gyro_radps += Vector3::from(s.gyro_offset_radps)
                        + Vector3::new(n(), n(), n()) * s.gyro_noise_radps;
                    imu.accel_mps2 += Vector3::from(s.accel_offset_mps2)
                        + Vector3::new(n(), n(), n()) * s.accel_noise_mps2;
                }
                ap::scaled_imu(ms, &imu, Quantise::TowardZero)
            }
            Msg::ScaledImu => ap::scaled_imu(ms, &self.last_imu?, q),
            Msg::ScaledImu2 => ap::scaled_imu2(ms, &self.last_imu?, q),
            Msg::Attitude => {
                let truth = sim.truth_at(t_us);
                let (r, p, y) = euler_from_quat(&truth.q_nb);
                let [er, ep, ey] = self.cfg.attitude_error_rpy_rad;
                let wrap = |a: f64| (a + PI).rem_euclid(2.0 * PI) - PI;
                ap::attitude(ms, (r + er, p + ep, wrap(y + ey)), &truth.omega_ib_b_radps)
            }
            Msg::GpsRawInt => {
                let g = self.last_gps?;
                self.gps_message(&g, t_us)
            }
            Msg::Simstate => {
                let truth = sim.truth_at(t_us);
                ap::simstate(&SimState {
                    roll_pitch_yaw_rad: euler_from_quat(&truth.q_nb),
                    accel_mps2: truth.specific_force_b_mps2,
                    gyro_radps: truth.omega_ib_b_radps,
                    lat_rad: truth.position.lat_rad,
                    lon_rad: truth.position.lon_rad,
                })
            }
            Msg::EkfStatusReport => ap::ekf_status_report(&self.ekf_status(t_us)),
            Msg::SysStatus => {
                // IMU, GPS and barometer; a fixed-wing has an airspeed
                // sensor (differential pressure), all healthy.
                use mavins_link::dialect::MavSysStatusSensor as S;
                let mut s = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                    | S::MAV_SYS_STATUS_SENSOR_GPS;
                if self.airframe == Airframe::FixedWing && self.cfg.airspeed_sensor {
                    s |= S::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE;
                }
                ap::sys_status(s, s, s)
            }
            Msg::VfrHud => {
                // No wind is simulated: the airspeed is the true speed.
                let f = sim.flat_at(t_us as f64 * 1e-6);
                let truth = sim.truth_at(t_us);
                let (_, _, yaw) = euler_from_quat(&truth.q_nb);
                ap::vfr_hud(
                    f.vel_mps.norm(),
                    f.vel_mps.xy().norm(),
                    yaw.to_degrees(),
                    truth.position.h_m - self.cfg.geoid_undulation_m,
                    -f.vel_mps.z,
                )
            }
        })
    }

    /// GPS_RAW_INT of fix `g` sent at simulation time `t_us`.
    fn gps_message(&self, g: &GpsSample, t_us: u64) -> MavMessage {
        let arrival_boot = self.boot_us(g.t_us);
        let (time_usec, mut fix_type) = match self.cfg.flavour {
            Flavour::Px4 => (arrival_boot, g.fix_type),
            // `last_fix_time_ms * 1000`: millisecond resolution.
            Flavour::ArduPilot => (arrival_boot / 1000 * 1000, g.fix_type),
        };
        let stale = t_us.saturating_sub(g.t_us) > ARDUPILOT_GPS_TIMEOUT_US;
        if stale {
            fix_type = mavins_core::sample::GpsFixType::NoFix;
        }
        ap::gps_raw_int(&GpsRawFix {
            time_usec,
            fix_type,
            lat_rad: g.position.lat_rad,
            lon_rad: g.position.lon_rad,
            alt_msl_m: g.position.h_m - self.cfg.geoid_undulation_m,
            alt_ellipsoid_m: g.position.h_m,
            vel_ne_mps: Vector2::new(g.vel_ned_mps.x, g.vel_ned_mps.y),
            hdop: g.h_acc_m / HACC_PER_HDOP_M,
            vdop: g.v_acc_m / HACC_PER_HDOP_M,
            h_acc_m: g.h_acc_m,
            v_acc_m: g.v_acc_m,
            s_acc_mps: g.s_acc_mps,
            satellites: if stale { 0 } else { g.num_sats },
        })
    }

    /// A caricature of ArduPilot's EKF health: all good while GPS is fresh;
    /// after a second without GPS the absolute horizontal position flags
    /// drop and the test ratios grow with the GPS age.
    fn ekf_status(&self, t_us: u64) -> EkfStatus {
        let age_us = self
            .last_gps
            .map_or(u64::MAX, |g| t_us.saturating_sub(g.t_us));
        let age_s = age_us as f64 * 1e-6;
        let mut flags = EKF_HEALTHY_FLAGS;
        if age_us > EKF_GPS_TIMEOUT_US {
            flags
                .remove(EkfStatusFlags::EKF_POS_HORIZ_ABS | EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS);
        }
        let ratio = (0.05 + 0.02 * age_s).min(1.0);
        EkfStatus {
            velocity: ratio,
            pos_horiz: ratio,
            pos_vert: 0.05,
            compass: 0.05,
            terrain_alt: 0.0,
            flags,
        }
    }

    /// PARAM_VALUE for a read of `name`: ArduPilot's two IMU filter
    /// cutoffs and its two harmonic notches' `ENABLE` (the second always
    /// 0), with the first's details while it is on (hidden while off, as
    /// ArduPilot hides them) — the only parameters emulated —, PX4's
    /// `IMU_INTEG_RATE` (the IMU's rate: one sample per integration; INT32,
    /// bytewise as PX4 encodes it); nothing for any other name.
    fn param_value(&self, name: &str) -> Option<MavMessage> {
        if self.cfg.flavour == Flavour::Px4 {
            return (name == PX4_INTEGRATION_RATE_PARAM)
                .then(|| {
                    params::param_value_int32_bytewise(name, self.imu_rate_hz as i32, 0, 1).ok()
                })
                .flatten();
        }
        let notch = self.gyro_notch.as_ref().map(|n| n.notch());
        let on = |v: f64| notch.map(|_| v);
        let (index, value) = match (name, notch) {
            ("INS_GYRO_FILTER", _) => (0, self.imu_lowpass.gyro_hz),
            ("INS_ACCEL_FILTER", _) => (1, self.imu_lowpass.accel_hz),
            ("INS_HNTCH_ENABLE", _) => (2, on(1.0).unwrap_or(0.0)),
            ("INS_HNTC2_ENABLE", _) => (3, 0.0),
            ("INS_HNTCH_FREQ", Some(n)) => (4, n.base_hz),
            ("INS_HNTCH_BW", Some(n)) => (5, n.bandwidth_hz),
            ("INS_HNTCH_ATT", Some(n)) => (6, n.attenuation_db),
            ("INS_HNTCH_HMNCS", Some(n)) => (7, f64::from(n.harmonics)),
            ("INS_HNTCH_OPTS", Some(n)) => (8, f64::from(ardupilot_notch_opts(&n))),
            ("INS_HNTCH_MODE", Some(n)) => (9, if n.sources > 1 { 3.0 } else { 1.0 }),
            _ => return None,
        };
        let count = if notch.is_some() { 10 } else { 4 };
        params::param_value(name, value as f32, index, count).ok()
    }

    /// Handles one message from the companion at simulation time `now_us`
    /// (the autopilot's "now": time answers, scoring and setpoints use it),
    /// appending the answers to `out`. Setpoints and mode changes may
    /// change the truth's future (never what samples already used).
    pub fn on_message(
        &mut self,
        from: &MavHeader,
        msg: &MavMessage,
        now_us: u64,
        sim: &mut Simulation,
        out: &mut Vec<MavMessage>,
    ) {
        self.now_us = self.now_us.max(now_us);
        let now_us = self.now_us;
        let (sys, comp) = (from.system_id as u8, from.component_id);
        if self.on_flight_message(msg, now_us, sim, sys, comp, out) {
            return;
        }
        if let Some(est) = decode_estimate(msg, self.cfg.flavour.stack()) {
            match est {
                Ok(e) => self.on_estimate(&e, now_us, sim),
                Err(e) => {
                    let name = mavlink_name(msg);
                    self.scorer.reject(name, &e.to_string());
                    self.notes.push(Note::Refused(e.to_string()));
                }
            }
            return;
        }
        if let Some((target, _, name)) = params::requested_name(msg) {
            if target == self.cfg.system_id || target == 0 {
                out.extend(self.param_value(&name));
            }
            return;
        }
        let Some(req) = ap::decode_request(msg) else {
            return;
        };
        let req = match req {
            Ok(r) => r,
            Err(e) => {
                let command = match msg {
                    MavMessage::COMMAND_LONG(c) => c.command,
                    _ => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                };
                self.notes.push(Note::Refused(e.to_string()));
                out.push(ap::command_ack(
                    command,
                    MavResult::MAV_RESULT_DENIED,
                    sys,
                    comp,
                ));
                return;
            }
        };
        match req {
            Request::Timesync { tc1_ns, ts1_ns } => {
                if tc1_ns == 0 {
                    let tc1 = (self.boot_us(now_us) * 1000) as i64;
                    out.push(ap::timesync(tc1, ts1_ns, sys, comp));
                }
                // tc1 ≠ 0: an answer to our own request; nothing to do.
            }
            Request::SetMessageInterval {
                message_id,
                interval,
            } => {
                let result = self.set_interval(message_id, interval);
                out.push(ap::command_ack(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    result,
                    sys,
                    comp,
                ));
            }
            Request::RequestMessage {
                message_id: MSG_AUTOPILOT_VERSION,
            } => {
                out.push(ap::command_ack(
                    MavCmd::MAV_CMD_REQUEST_MESSAGE,
                    MavResult::MAV_RESULT_ACCEPTED,
                    sys,
                    comp,
                ));
                out.push(autopilot_version(
                    self.cfg.firmware,
                    u64::from(self.cfg.system_id),
                ));
            }
            Request::RequestMessage { message_id } => {
                let m = Msg::from_id(message_id).filter(|m| self.cfg.flavour.supports(*m));
                let built = m.and_then(|m| self.build(m, now_us, sim).map(|b| (m, b)));
                let result = match (&m, &built) {
                    (None, _) => MavResult::MAV_RESULT_DENIED,
                    (Some(_), None) => MavResult::MAV_RESULT_FAILED,
                    (Some(_), Some(_)) => MavResult::MAV_RESULT_ACCEPTED,
                };
                out.push(ap::command_ack(
                    MavCmd::MAV_CMD_REQUEST_MESSAGE,
                    result,
                    sys,
                    comp,
                ));
                if let Some((m, b)) = built {
                    self.emit(m, b, out);
                }
            }
            Request::OtherCommand { command } => {
                out.push(ap::command_ack(
                    command,
                    MavResult::MAV_RESULT_UNSUPPORTED,
                    sys,
                    comp,
                ));
            }
            Request::RequestDataStream {
                stream_id,
                rate_hz,
                start,
            } => {
                if self.cfg.flavour == Flavour::ArduPilot {
                    let changed = ardupilot::request_data_stream(
                        &mut self.streams,
                        stream_id,
                        rate_hz,
                        start,
                    );
                    for &m in changed {
                        self.notes.push(Note::StreamChanged {
                            msg: m,
                            interval: self.streams.interval(m),
                        });
                    }
                } else {
                    // PX4 ignores REQUEST_DATA_STREAM (no answer).
                    self.notes
                        .push(Note::Refused("PX4 ignores REQUEST_DATA_STREAM".into()));
                }
            }
        }
    }

    /// SET_MESSAGE_INTERVAL: the result to acknowledge.
    fn set_interval(&mut self, message_id: u32, interval: MessageInterval) -> MavResult {
        let Some(msg) = Msg::from_id(message_id).filter(|m| self.cfg.flavour.supports(*m)) else {
            self.notes.push(Note::Refused(format!(
                "SET_MESSAGE_INTERVAL for message {message_id}, which the {} flavour does not send",
                self.cfg.flavour
            )));
            return MavResult::MAV_RESULT_DENIED;
        };
        let iv = match interval {
            MessageInterval::Disable => Interval::Off,
            MessageInterval::Default => self.cfg.flavour.default_interval(msg),
            MessageInterval::Every(d) => Interval::Us((d.as_micros() as u64).max(1)),
        };
        self.streams.set(msg, iv);
        self.notes.push(Note::StreamChanged { msg, interval: iv });
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// True for ArduPlane (ArduPilot's fixed-wing), steered by [`plane`].
    fn is_arduplane(&self) -> bool {
        self.cfg.flavour == Flavour::ArduPilot && self.airframe == Airframe::FixedWing
    }

    /// What ArduPilot's handlers do with a position target (PX4 takes it
    /// as decoded): ArduPlane's GUIDED takes only a GLOBAL_INT's altitude
    /// ([`plane`]; a LOCAL_NED target is refused);
    /// Rover drops any whose acceleration is not flagged ignored and flies
    /// a position without its velocity and yaw; Copter
    /// drops a GLOBAL_INT's acceleration (`set_destination_posvel`).
    fn ardupilot_takes(
        &mut self,
        msg: &MavMessage,
        mut t: FollowTarget,
        now_us: u64,
        sim: &Simulation,
    ) -> Result<FollowTarget, SetpointDecodeError> {
        if self.cfg.flavour != Flavour::ArduPilot {
            return Ok(t);
        }
        match self.airframe {
            Airframe::FixedWing => {
                let (MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_), Some(down_m)) = (msg, t.pos_m[2])
                else {
                    return Err(SetpointDecodeError::NotFollowed(
                        "ArduPlane's GUIDED takes only the altitude of a SET_POSITION_TARGET_GLOBAL_INT",
                    ));
                };
                if self.guidance.mode() == FlightMode::Guided {
                    self.plane.on_altitude(down_m);
                }
                Ok(self.plane.target(t.t_ref_s, now_us, &sim.flat_at(t.t_ref_s)))
            }
            Airframe::Rover if t.acc_mps2.iter().any(Option::is_some) => Err(
                SetpointDecodeError::NotFollowed(
                    "Rover drops position targets whose acceleration is not ignored (type_mask AX|AY|AZ)",
                ),
            ),
            Airframe::Rover if t.has_position() => {
                // Rover drives to a position and stops there: the velocity
                // and yaw of the same target are not used
                // (`set_desired_location` alone).
                t.vel_mps = [None; 3];
                t.yaw = mavins_core::maneuver::trajectory::YawTarget::Auto;
                Ok(t)
            }
            _ => {
                if matches!(msg, MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_)) {
                    t.acc_mps2 = [None; 3];
                }
                Ok(t)
            }
        }
    }

    /// Setpoints, SET_MODE, DO_SET_MODE and ARM_DISARM; false for others.
    // SET_MODE is deprecated in common.xml but still sent and honoured.
    #[allow(deprecated)]
    fn on_flight_message(
        &mut self,
        msg: &MavMessage,
        now_us: u64,
        sim: &mut Simulation,
        sys: u8,
        comp: u8,
        out: &mut Vec<MavMessage>,
    ) -> bool {
        if matches!(
            msg,
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
                | MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_)
        ) {
            let t_ref_s = now_us as f64 * 1e-6;
            let here = sim.flat_at(t_ref_s).pos_m;
            let n = self.cfg.geoid_undulation_m;
            if let Some(decoded) = setpoint::decode_setpoint(msg, t_ref_s, &self.frame, n, &here) {
                let decoded = decoded.and_then(|t| self.ardupilot_takes(msg, t, now_us, sim));
                self.guidance
                    .on_setpoint(now_us, decoded, sim, &mut self.notes);
            }
            return true;
        }
        if matches!(msg, MavMessage::SET_ATTITUDE_TARGET(_)) {
            let Some(decoded) = plane_guided::decode_forced_attitude(msg) else {
                return true;
            };
            let t_ref_s = now_us as f64 * 1e-6;
            // Outside GUIDED ArduPlane drops it (counted as ignored); the
            // forced state was cleared when GUIDED was left (below).
            let decoded = if self.is_arduplane() {
                decoded.map(|f| {
                    if self.guidance.mode() == FlightMode::Guided {
                        self.plane.on_forced(now_us, &f);
                    }
                    self.plane.target(t_ref_s, now_us, &sim.flat_at(t_ref_s))
                })
            } else {
                Err(SetpointDecodeError::NotFollowed(
                    "SET_ATTITUDE_TARGET is modelled for ArduPlane's GUIDED only",
                ))
            };
            self.guidance
                .on_setpoint(now_us, decoded, sim, &mut self.notes);
            return true;
        }
        if let Some(decoded) = plane_guided::decode_airspeed_target(msg) {
            let result = self.on_airspeed_target(decoded, now_us, sim);
            if result != MavResult::MAV_RESULT_ACCEPTED {
                self.notes.push(Note::Refused(format!(
                    "MAV_CMD_GUIDED_CHANGE_SPEED: {result:?}"
                )));
            }
            out.push(ap::command_ack(
                MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
                result,
                sys,
                comp,
            ));
            return true;
        }
        let (flavour, airframe) = (self.cfg.flavour, self.airframe);
        let before = (self.guidance.mode(), self.guidance.armed());
        let (command, result) = match msg {
            MavMessage::SET_MODE(m) => {
                let req = modes::decode_set_mode(flavour, airframe, m);
                let r = self
                    .guidance
                    .on_mode_request(now_us, req, sim, &mut self.notes);
                // ArduPilot and PX4 answer SET_MODE with a COMMAND_ACK; the
                // dialect has no command 11 (ArduPilot's id), so it is
                // acknowledged as DO_SET_MODE, as PX4 does.
                (MavCmd::MAV_CMD_DO_SET_MODE, r)
            }
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                let req = modes::decode_do_set_mode(flavour, airframe, c);
                let r = self
                    .guidance
                    .on_mode_request(now_us, req, sim, &mut self.notes);
                (c.command, r)
            }
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let req = modes::decode_arm(c);
                let r = self
                    .guidance
                    .on_arm_request(now_us, req, sim, &mut self.notes);
                (c.command, r)
            }
            _ => return false,
        };
        if (self.guidance.mode(), self.guidance.armed()) != before {
            // A new engagement (or arming) starts from the current state:
            // ArduPlane's GUIDED targets where it is entered.
            self.plane.clear();
        }
        out.push(ap::command_ack(command, result, sys, comp));
        true
    }

    /// MAV_CMD_GUIDED_CHANGE_SPEED as ArduPlane answers it: UNSUPPORTED
    /// by every other vehicle, FAILED outside GUIDED or outside
    /// `AIRSPEED_MIN` … `AIRSPEED_MAX`, DENIED for a speed type other than
    /// airspeed (or a NaN).
    fn on_airspeed_target(
        &mut self,
        decoded: Result<plane_guided::AirspeedTarget, plane_guided::AirspeedTargetError>,
        now_us: u64,
        sim: &Simulation,
    ) -> MavResult {
        if !self.is_arduplane() {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        if self.guidance.mode() != FlightMode::Guided {
            return MavResult::MAV_RESULT_FAILED;
        }
        let Ok(t) = decoded else {
            return MavResult::MAV_RESULT_DENIED;
        };
        let speed = sim.flat_at(now_us as f64 * 1e-6).vel_mps.norm();
        if self.plane.on_airspeed(now_us, t, speed) {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_FAILED
        }
    }

    fn on_estimate(&mut self, e: &ExternalEstimate, now_us: u64, sim: &Simulation) {
        let scored = self.scorer.add(e, now_us, |t| sim.truth_at(t));
        self.notes.push(Note::Estimate(scored));
    }
}

/// Ratio of horizontal accuracy to HDOP, m (a consumer receiver's typical
/// user-equivalent range error): GPS_RAW_INT's `eph` = 100 · h_acc / 1.5 m.
pub const HACC_PER_HDOP_M: f64 = 1.5;

/// ISA pressure at pressure altitude `alt_m`, hPa.
pub fn isa_pressure_hpa(alt_m: f64) -> f64 {
    1013.25 * (1.0 - 2.255_77e-5 * alt_m).max(0.0).powf(5.255_88)
}

fn mavlink_name(msg: &MavMessage) -> &'static str {
    match msg {
        MavMessage::ODOMETRY(_) => "ODOMETRY",
        MavMessage::VISION_POSITION_ESTIMATE(_) => "VISION_POSITION_ESTIMATE",
        MavMessage::GPS_INPUT(_) => "GPS_INPUT",
        _ => "other",
    }
}

#[cfg(test)]
mod tests;
