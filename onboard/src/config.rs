//! The onboard program's configuration: one TOML file, every field optional
//! with a documented default (`onboard/mavins-onboard.example.toml` lists
//! them all), the estimator's configuration nested as `[estimator]`.
//! Command-line flags override the file.
//!
//! Unknown fields are errors, reported with their line and column.

use std::path::{Path, PathBuf};

use mavins_core::estimator::outage_calibration::OutageCalibrationConfig;
use mavins_core::estimator::EstimatorConfig;
use mavins_link::decode::{GpsSampleOptions, HeightSource};
use serde::{Deserialize, Serialize};

use crate::advice::ManeuverConfig;
use crate::clock::ClockConfig;

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or names an unknown field / wrong type.
    /// The message names the line, column and field.
    #[error("bad config {path}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line, column and the offending key).
        #[source]
        source: toml::de::Error,
    },
    /// A value is outside its allowed range.
    #[error("bad config: {field} = {value}: {why}")]
    Invalid {
        /// Dotted field name, e.g. `streams.imu_rate_hz`.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What is allowed.
        why: &'static str,
    },
    /// An `[estimator]` setting is outside its allowed range.
    #[error("bad config: estimator.{0}")]
    Estimator(#[from] mavins_core::estimator::InvalidSetting),
    /// An `[outage_calibration]` setting is outside its allowed range.
    #[error("bad config: {0}")]
    OutageCalibration(mavins_core::estimator::InvalidSetting),
    /// `[calibration] file` could not be used.
    #[error("bad config: calibration.file: {0}")]
    Calibration(#[from] crate::calibration::CalibrationError),
}

/// Everything the onboard program can be told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnboardConfig {
    /// Links and our identity.
    pub link: LinkConfig,
    /// Which sensor messages to ask for, at what rates.
    pub streams: StreamConfig,
    /// Clock alignment.
    pub clock: ClockConfig,
    /// GPS message interpretation.
    pub gps: GpsConfig,
    /// Estimates sent back to the autopilot.
    pub output: OutputConfig,
    /// Health sent to the GCS.
    pub telemetry: TelemetryConfig,
    /// MCAP recording.
    pub record: RecordConfig,
    /// Testing-maneuver advice ([`crate::advice`]).
    pub maneuvers: ManeuverConfig,
    /// A calibration file to start from ([`crate::calibration`]).
    pub calibration: CalibrationConfig,
    /// The estimator (mavins-core `EstimatorConfig`). Default:
    /// [`EstimatorConfig::for_autopilot_imu`] (the autopilot streams
    /// accelerometer-calibrated IMU data).
    pub estimator: EstimatorConfig,
    /// Virtual outages that check the dead-reckoned σ on the vehicle's own
    /// data and widen it where it proved too small
    /// (`mavins_core::estimator::outage_calibration`). On by default;
    /// `horizon_s = 0` turns it off.
    pub outage_calibration: OutageCalibrationConfig,
}

impl Default for OnboardConfig {
    fn default() -> Self {
        Self {
            link: LinkConfig::default(),
            streams: StreamConfig::default(),
            clock: ClockConfig::default(),
            gps: GpsConfig::default(),
            output: OutputConfig::default(),
            telemetry: TelemetryConfig::default(),
            record: RecordConfig::default(),
            maneuvers: ManeuverConfig::default(),
            calibration: CalibrationConfig::default(),
            estimator: EstimatorConfig::for_autopilot_imu(),
            outage_calibration: OutageCalibrationConfig::default(),
        }
    }
}

/// `[calibration]`: start from a calibration flight's result.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// A `mavins-onboard calibrate-flight` result (relative paths: to the
    /// configuration file's directory), loaded at start (or
    /// `run --calibration FILE`).
    pub file: Option<PathBuf>,
    /// The values loaded from `file` (filled in when the configuration is
    /// read, so recordings carry them and `replay` needs no file).
    pub values: Option<crate::calibration::Calibration>,
}

impl CalibrationConfig {
    /// Loads `file` into `values` (relative to `base_dir`).
    pub fn resolve(&mut self, base_dir: &Path) -> Result<(), ConfigError> {
        let Some(f) = &self.file else { return Ok(()) };
        let path = if f.is_relative() {
            base_dir.join(f)
        } else {
            f.clone()
        };
        self.values = Some(crate::calibration::Calibration::load(&path)?);
        Ok(())
    }
}

/// Overwrites `base` with `over`, table by table.
fn merge_table(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_table(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Links and our identity on them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// The autopilot link (MAVProxy form, e.g. `udpin:0.0.0.0:14540`,
    /// `serial:/dev/ttyAMA0:921600`, `tcpout:127.0.0.1:5760`). Required
    /// (here or `--autopilot`).
    pub autopilot: Option<String>,
    /// GCS links; our health messages go to each. Default none.
    pub gcs: Vec<String>,
    /// Our system id; 0 (default) = the autopilot's, as MAVLink expects of a
    /// companion computer (1 until the autopilot is seen).
    pub sysid: u8,
    /// Our component id. Default 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`).
    pub compid: u8,
    /// Only accept an autopilot with this system id; 0 (default) = the
    /// first autopilot HEARTBEAT seen.
    pub target_sysid: u8,
    /// Accept MAVLink 1 frames too. Default false.
    pub accept_mavlink1: bool,
    /// First reconnect delay after a link error, s. Default 0.2.
    pub reconnect_min_s: f64,
    /// Longest reconnect delay (the delay doubles up to this), s. Default 5.
    pub reconnect_max_s: f64,
    /// Longest wait for a `tcpout` connection, s. Default 5.
    pub connect_timeout_s: f64,
    /// HEARTBEAT rate, Hz. Default 1.
    pub heartbeat_hz: f64,
    /// MAVLink 2 signing key for the GCS links: a file of 64 hex digits
    /// (`openssl rand -hex 32`) or 32 raw bytes. When set, every frame we
    /// send on a GCS link is signed (link id 1 for the first `gcs` link, 2
    /// for the second, …) and only frames correctly signed with this key are
    /// accepted from it (rejections are counted and reported). Default none
    /// (unsigned). The autopilot link is never signed.
    pub signing_key_file: Option<PathBuf>,
    /// Receive pacing of the autopilot link, ms: between outputs the
    /// program leaves the autopilot's messages queued in the kernel for up
    /// to this long and reads them in one burst instead of waking up for
    /// each (see docs/BENCHMARKS.md for the CPU saved at 1 kHz IMU). It is
    /// awake again `rx_guard_ms` before each output is due, so output
    /// latency is unchanged, and reads at once while its own TIMESYNC
    /// request is out. GCS links, and TIMESYNC requests *from* the
    /// autopilot, may be served up to this late. 0 = wake for every
    /// message. Default 20.
    pub rx_batch_ms: f64,
    /// How long before an output is due the paced link is read again, ms
    /// (covers the sleep's wake-up jitter). Default 1.
    pub rx_guard_ms: f64,
}

impl LinkConfig {
    /// The receive pacing of the autopilot link.
    pub fn pacing(&self) -> crate::pacing::PacingConfig {
        let us = |ms: f64| (ms.clamp(0.0, 1000.0) * 1000.0) as u64;
        crate::pacing::PacingConfig {
            batch_us: us(self.rx_batch_ms),
            guard_us: us(self.rx_guard_ms),
        }
    }
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            autopilot: None,
            gcs: Vec::new(),
            sysid: 0,
            compid: mavins_link::outbound::DEFAULT_COMPONENT_ID,
            target_sysid: 0,
            accept_mavlink1: false,
            reconnect_min_s: 0.2,
            reconnect_max_s: 5.0,
            connect_timeout_s: 5.0,
            heartbeat_hz: 1.0,
            signing_key_file: None,
            rx_batch_ms: 20.0,
            rx_guard_ms: 1.0,
        }
    }
}

/// What to do about the EKF2 biases PX4 subtracts from HIGHRES_IMU
/// (`[streams] px4_ekf2_bias`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Px4Ekf2Bias {
    /// EKF2's biases added back from paired SCALED_IMU once its samples are
    /// found to be HIGHRES_IMU's (the same IMU); as sent otherwise.
    Auto,
    /// HIGHRES_IMU as PX4 sends it (SCALED_IMU not asked for).
    AsSent,
    /// EKF2's biases added back from paired SCALED_IMU, whatever the
    /// same-IMU check says.
    Restore,
}

impl Px4Ekf2Bias {
    /// The restoring session's mode; `None` for `as-sent`.
    pub fn mode(self) -> Option<mavins_link::ekf2_bias::Ekf2BiasMode> {
        use mavins_link::ekf2_bias::Ekf2BiasMode;
        match self {
            Self::Auto => Some(Ekf2BiasMode::Auto),
            Self::AsSent => None,
            Self::Restore => Some(Ekf2BiasMode::Restore),
        }
    }
}

/// Where what the autopilot does to the IMU values it streams is learnt
/// (its low-pass filter, its integration interval: the estimator re-stamps
/// the samples by their delay, `mavins_core::estimator::upstream_delay`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImuLowPassSource {
    /// From the detected autopilot: ArduPilot's `INS_GYRO_FILTER` /
    /// `INS_ACCEL_FILTER`, read with PARAM_REQUEST_READ (its defaults for
    /// the vehicle, 20 / 20 Hz on Copter and Plane and 4 / 10 Hz on Rover,
    /// when it does not answer within `imu_lowpass_wait_s`), and its
    /// harmonic notches (`INS_HNTCH_*`, `INS_HNTC2_*`; off when they do
    /// not answer); PX4's
    /// `IMU_INTEG_RATE` (HIGHRES_IMU is the mean over its integration
    /// interval; 200 Hz when it does not answer); instantaneous, unfiltered
    /// samples from other autopilots.
    Auto,
    /// `[estimator.imu] gyro_lowpass_hz` / `accel_lowpass_hz` /
    /// `integration_interval_s` / `gyro_notch_delay_s` as written (0: none).
    Configured,
}

/// Which IMU message the estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImuMessage {
    /// HIGHRES_IMU for PX4 and unknown autopilots, RAW_IMU for ArduPilot
    /// (µs time stamps; SCALED_IMU has only ms).
    Auto,
    /// HIGHRES_IMU (105).
    HighresImu,
    /// RAW_IMU (27; ArduPilot scaling only).
    RawImu,
    /// SCALED_IMU (26).
    ScaledImu,
    /// SCALED_IMU2 (116).
    ScaledImu2,
    /// SCALED_IMU3 (129).
    ScaledImu3,
}

/// Which GPS message the estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GpsMessage {
    /// GPS_RAW_INT (24), the first receiver.
    GpsRawInt,
    /// GPS2_RAW (124), the second receiver.
    Gps2Raw,
}

/// Stream set-up and supervision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamConfig {
    /// IMU message. Default `auto`.
    pub imu_message: ImuMessage,
    /// IMU instance (HIGHRES_IMU / RAW_IMU `id`) for HIGHRES_IMU and
    /// RAW_IMU. Default 0.
    pub imu_index: u8,
    /// IMU rate to ask for, Hz. Default 200 (ArduPilot delivers evenly up to
    /// 200 Hz).
    pub imu_rate_hz: f64,
    /// Where what the autopilot does to its IMU stream (low-pass cutoffs,
    /// integration interval) is learnt. Default `auto`.
    pub imu_lowpass: ImuLowPassSource,
    /// `auto` on ArduPilot and PX4: longest wait for its answers to the
    /// parameter reads before its defaults are taken, s (0: at once); the
    /// IMU messages meanwhile are dropped, counted. Default 3.
    pub imu_lowpass_wait_s: f64,
    /// PX4 only: HIGHRES_IMU has EKF2's current bias estimates subtracted,
    /// which move while EKF2 learns them. SCALED_IMU (instance 0's sample
    /// without them) is asked for at 50 Hz, paired with HIGHRES_IMU, and
    /// their averaged difference added back (`mavins_link::ekf2_bias`).
    /// `auto`: only once 20 checks of consecutive pairs (at most 2 failed)
    /// show the same IMU (their differences within the counts' rounding);
    /// kept checked over the last 50, and the difference frozen if more
    /// than 10 fail; IMU messages wait for it,
    /// at most `imu_lowpass_wait_s` (1.5 s when no SCALED_IMU comes), then
    /// go as sent, logged. `restore`: without the check, after 10 pairs.
    /// `as-sent`: SCALED_IMU not asked for. Default `auto`.
    pub px4_ekf2_bias: Px4Ekf2Bias,
    /// PX4 only: round the IMU interval down to PX4's 4 ms sensor grid (200
    /// Hz asked gives 100 Hz from PX4; 250 Hz asked gives about 240 Hz), so
    /// the default 200 Hz becomes a 4 ms request. Default true.
    pub px4_imu_grid: bool,
    /// GPS message. Default `gps-raw-int`.
    pub gps_message: GpsMessage,
    /// The GPS receiver's rate, Hz; the autopilot is asked for twice it (an
    /// interval rule drops fixes that arrive early: PX4 loses one in five
    /// when asked for exactly the receiver's rate; ArduPilot repeats fixes
    /// instead, which are dropped as duplicates), and a delivered rate below
    /// `rate_warn_fraction` of it is warned about. Default 5.
    pub gps_rate_hz: f64,
    /// ATTITUDE (the autopilot's own attitude) rate to ask for, Hz; the
    /// estimator restarts from it after a link cut instead of waiting for the
    /// next turn (`estimator.external_attitude`). 0 = not asked. Default 10.
    pub attitude_rate_hz: f64,
    /// Send MAV_CMD_SET_MESSAGE_INTERVAL at all. Default true (false: take
    /// whatever the autopilot streams).
    pub request_streams: bool,
    /// ArduPilot: also send REQUEST_DATA_STREAM (RAW_SENSORS,
    /// EXTENDED_STATUS) when a request is refused or nothing arrives.
    /// Default true.
    pub request_data_stream_fallback: bool,
    /// Repeat a request when its stream delivers less than half its rate
    /// this long after the last request, s. Default 5.
    pub rerequest_s: f64,
    /// Sliding window of the delivered-rate measurement, s. Default 2.
    pub rate_window_s: f64,
    /// Warn when a stream delivers less than this fraction of the rate
    /// asked. Default 0.8.
    pub rate_warn_fraction: f64,
    /// Grace period after a request before rates are judged, s. Default 5.
    pub rate_warn_after_s: f64,
    /// What the autopilot link carries towards us, bytes/s; the streams
    /// asked for are fitted into `link_share` of it (SCALED_IMU for PX4's
    /// EKF2 biases dropped first, then the IMU rate lowered), each change
    /// warned about. Not set (the default): from a serial URL's baud rate,
    /// baud / 10 (8N1), except on USB CDC devices (`ttyACM…`,
    /// `…usbmodem…`: USB ignores the baud rate); unlimited over UDP and
    /// TCP. 0: unlimited.
    pub link_bytes_per_s: Option<f64>,
    /// Fraction of `link_bytes_per_s` the streams asked for may take; the
    /// rest is left for the autopilot's own streams. Default 0.6.
    pub link_share: f64,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            imu_message: ImuMessage::Auto,
            imu_index: 0,
            imu_rate_hz: 200.0,
            imu_lowpass: ImuLowPassSource::Auto,
            imu_lowpass_wait_s: 3.0,
            px4_ekf2_bias: Px4Ekf2Bias::Auto,
            px4_imu_grid: true,
            gps_message: GpsMessage::GpsRawInt,
            gps_rate_hz: 5.0,
            attitude_rate_hz: 10.0,
            request_streams: true,
            request_data_stream_fallback: true,
            rerequest_s: 5.0,
            rate_window_s: 2.0,
            rate_warn_fraction: 0.8,
            rate_warn_after_s: 5.0,
            link_bytes_per_s: None,
            link_share: 0.6,
        }
    }
}

/// How GPS_RAW_INT / GPS2_RAW become estimator samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpsConfig {
    /// Geoid undulation N added to the MSL altitude (h = H + N), m. Default 0
    /// (heights are then MSL throughout, consistently).
    pub geoid_undulation_m: f64,
    /// User-equivalent range error for accuracies from DOPs, m. Default 5.
    pub uere_m: f64,
    /// Horizontal accuracy when neither h_acc nor HDOP is known, m. Default 10.
    pub fallback_h_acc_m: f64,
    /// Vertical accuracy when neither v_acc nor VDOP is known, m. Default 15.
    pub fallback_v_acc_m: f64,
    /// Speed accuracy when vel_acc is not reported, m/s. Default 1.
    pub fallback_s_acc_mps: f64,
}

impl Default for GpsConfig {
    fn default() -> Self {
        let d = GpsSampleOptions::default();
        Self {
            geoid_undulation_m: 0.0,
            uere_m: d.uere_m,
            fallback_h_acc_m: d.fallback_h_acc_m,
            fallback_v_acc_m: d.fallback_v_acc_m,
            fallback_s_acc_mps: d.fallback_s_acc_mps,
        }
    }
}

impl GpsConfig {
    /// The link crate's sample options.
    pub fn sample_options(&self) -> GpsSampleOptions {
        GpsSampleOptions {
            height: HeightSource::Msl {
                geoid_undulation_m: self.geoid_undulation_m,
            },
            uere_m: self.uere_m,
            fallback_h_acc_m: self.fallback_h_acc_m,
            fallback_v_acc_m: self.fallback_v_acc_m,
            fallback_s_acc_mps: self.fallback_s_acc_mps,
        }
    }
}

/// What is sent back to the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutputMode {
    /// Nothing (the default).
    None,
    /// ODOMETRY (331).
    Odometry,
    /// VISION_POSITION_ESTIMATE (102) + VISION_SPEED_ESTIMATE (103).
    Vision,
    /// GPS_INPUT (232): a virtual GPS.
    GpsInput,
}

/// Estimates sent back to the autopilot, and when.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Mode. Default `none`.
    pub mode: OutputMode,
    /// Send rate, Hz (at most the IMU rate). Default 30.
    pub rate_hz: f64,
    /// Healthy only while the 1σ horizontal position is below this, m. Default 5.
    pub max_sigma_h_m: f64,
    /// Healthy only while every GPS test ratio is below this. Default 1.
    pub max_test_ratio: f64,
    /// Send nothing before the heading is known: after an in-motion
    /// alignment, until its heading 1σ fell below
    /// `estimator.heading_aligned_sigma_rad` (3°), and again after a
    /// velocity reset (it widens the attitude); at once after a start from
    /// the autopilot's attitude. Default true.
    pub wait_for_heading: bool,
    /// Longest wait for the heading, s from the filter's (re)start: after it
    /// estimates go out with the heading 1σ they have (in a steady turn, a
    /// loiter, heading and a body-x accelerometer bias cannot be told apart
    /// and the 1σ may stay above the threshold). Default 30.
    pub max_heading_wait_s: f64,
    /// Stop sending while dead reckoning (GPS not fused). Default false: the
    /// INS bridging GPS outages is the point.
    pub stop_when_dead_reckoning: bool,
    /// 1σ of the angular rates reported in ODOMETRY's covariance, rad/s.
    /// Default 0.01.
    pub rate_sigma_radps: f64,
    /// GPS_INPUT: satellites reported. Default 10.
    pub gps_input_satellites: u8,
    /// GPS_INPUT: `gps_id`. Default 0.
    pub gps_input_id: u8,
    /// GPS_INPUT: UERE used to turn σ into HDOP/VDOP, m. Default 5.
    pub gps_input_uere_m: f64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            mode: OutputMode::None,
            rate_hz: 30.0,
            max_sigma_h_m: 5.0,
            max_test_ratio: 1.0,
            wait_for_heading: true,
            max_heading_wait_s: 30.0,
            stop_when_dead_reckoning: false,
            rate_sigma_radps: 0.01,
            gps_input_satellites: 10,
            gps_input_id: 0,
            gps_input_uere_m: 5.0,
        }
    }
}

/// Health messages to the GCS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// ESTIMATOR_STATUS rate, Hz. Default 2.
    pub estimator_status_hz: f64,
    /// NAMED_VALUE_FLOAT rate (each name), Hz. Default 1.
    pub named_value_hz: f64,
    /// Shortest interval between two STATUSTEXTs of the same kind, s. Default 5.
    pub statustext_min_interval_s: f64,
    /// The horizontal 1σ limit for `TTL_S` and the limit events, m. Default 10.
    pub limit_sigma_h_m: f64,
    /// "Limit near" when 1σ horizontal exceeds this fraction of the limit.
    /// Default 0.8.
    pub near_fraction: f64,
    /// "GPS lost" when no GPS message arrived for this long, s. Default 1.5.
    pub gps_lost_after_s: f64,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            estimator_status_hz: 2.0,
            named_value_hz: 1.0,
            statustext_min_interval_s: 5.0,
            limit_sigma_h_m: 10.0,
            near_fraction: 0.8,
            gps_lost_after_s: 1.5,
        }
    }
}

/// MCAP recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// File to record to; none (default) = no recording (`--record` sets it).
    pub path: Option<PathBuf>,
    /// Flush interval, s: a `kill -9` loses at most about this much. Default 1.
    pub flush_interval_s: f64,
    /// Target chunk size before compression, bytes. Default 1 MiB.
    pub chunk_size_bytes: u64,
    /// LZ4-compress chunks. Default true.
    pub compress: bool,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            path: None,
            flush_interval_s: 1.0,
            chunk_size_bytes: 1 << 20,
            compress: true,
        }
    }
}

impl OnboardConfig {
    /// Parses TOML text; `path` only names the source in errors.
    ///
    /// Every field the file leaves out takes *this* program's default, also
    /// inside nested tables: a partial `[estimator.initial]` keeps the
    /// autopilot-IMU priors of [`EstimatorConfig::for_autopilot_imu`] for
    /// the fields it does not name (plain serde defaults would take the
    /// core crate's).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let parse_err = |source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        };
        // First pass: unknown fields and bad values, with their line.
        let plain: Self = toml::from_str(text).map_err(parse_err)?;
        let file: toml::Table = toml::from_str(text).map_err(parse_err)?;
        let cfg = match toml::Table::try_from(Self::default()) {
            Ok(mut merged) => {
                merge_table(&mut merged, file);
                Self::deserialize(toml::Value::Table(merged)).map_err(parse_err)?
            }
            // Our defaults always serialise; should they not, plain serde
            // defaults are the fallback.
            Err(_) => plain,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and parses a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::from_toml(&text, path)?;
        cfg.calibration
            .resolve(path.parent().unwrap_or_else(|| Path::new(".")))?;
        Ok(cfg)
    }

    /// The configuration as TOML (stored in recordings; parses back to an
    /// equal configuration).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise: {e}"))
    }

    /// `[clock]`'s ranges: every value feeds the offset arithmetic (a NaN or
    /// negative slew limit would stop it, a negative jump threshold make
    /// every sample a reboot).
    fn validate_clock(&self) -> Result<(), ConfigError> {
        let c = &self.clock;
        for (field, v, lo, hi, why) in [
            (
                "clock.reboot_jump_s",
                c.reboot_jump_s,
                1e-3,
                3600.0,
                "must be 0.001 to 3600 s",
            ),
            (
                "clock.forward_jump_s",
                c.forward_jump_s,
                1e-3,
                3600.0,
                "must be 0.001 to 3600 s",
            ),
            (
                "clock.max_slew_ppm",
                c.max_slew_ppm,
                0.0,
                1e6,
                "must be 0 to 1e6 ppm",
            ),
            (
                "clock.min_delay_leak_ppm",
                c.min_delay_leak_ppm,
                0.0,
                1e6,
                "must be 0 to 1e6 ppm",
            ),
            (
                "clock.timesync_max_rtt_ms",
                c.timesync_max_rtt_ms,
                1e-3,
                1e5,
                "must be 0.001 to 100 000 ms",
            ),
            (
                "clock.timesync_tolerance_ms",
                c.timesync_tolerance_ms,
                1e-3,
                1e5,
                "must be 0.001 to 100 000 ms",
            ),
            (
                "clock.confirm_samples",
                f64::from(c.confirm_samples),
                1.0,
                1000.0,
                "must be 1 to 1000 samples",
            ),
            (
                "clock.timesync_samples",
                c.timesync_samples as f64,
                3.0,
                10_000.0,
                "must be 3 to 10 000 round trips",
            ),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(ConfigError::Invalid {
                    field,
                    value: v.to_string(),
                    why,
                });
            }
        }
        Ok(())
    }

    /// `[maneuvers.fly]`'s ranges: these are the safety limits of the
    /// command path (docs/SAFETY.md), so a NaN, which every comparison
    /// would let through, is refused.
    fn validate_fly(&self) -> Result<(), ConfigError> {
        let f = &self.maneuvers.fly;
        let bad = |field: &'static str, v: f64, why: &'static str| ConfigError::Invalid {
            field,
            value: v.to_string(),
            why,
        };
        for (field, v, lo, hi, why) in [
            (
                "maneuvers.fly.fence_radius_m",
                f.fence_radius_m,
                1.0,
                1e5,
                "must be 1 to 100 000 m",
            ),
            (
                "maneuvers.fly.min_height_m",
                f.min_height_m,
                -1e4,
                1e4,
                "must be −10 000 to 10 000 m",
            ),
            (
                "maneuvers.fly.max_height_m",
                f.max_height_m,
                -1e4,
                1e4,
                "must be −10 000 to 10 000 m",
            ),
            (
                "maneuvers.fly.setpoint_rate_hz",
                f.setpoint_rate_hz,
                5.0,
                100.0,
                "must be 5 to 100 Hz (PX4 wants more than 2 Hz to stay in OFFBOARD)",
            ),
            (
                "maneuvers.fly.heartbeat_timeout_s",
                f.heartbeat_timeout_s,
                0.1,
                60.0,
                "must be 0.1 to 60 s",
            ),
            (
                "maneuvers.fly.rc_deadband_us",
                f.rc_deadband_us,
                1.0,
                1000.0,
                "must be 1 to 1000 µs",
            ),
            (
                "maneuvers.fly.max_sigma_h_m",
                f.max_sigma_h_m,
                1e-3,
                1e4,
                "must be 0.001 to 10 000 m",
            ),
            (
                "maneuvers.fly.max_track_error_m",
                f.max_track_error_m,
                1.0,
                1e4,
                "must be 1 to 10 000 m",
            ),
            (
                "maneuvers.fly.max_track_error_fixedwing_m",
                f.max_track_error_fixedwing_m,
                1.0,
                1e4,
                "must be 1 to 10 000 m",
            ),
            (
                "maneuvers.fly.plane_max_speed_rate_mps2",
                f.plane_max_speed_rate_mps2,
                0.05,
                20.0,
                "must be 0.05 to 20 m/s²",
            ),
            (
                "maneuvers.fly.plane_airspeed_min_mps",
                f.plane_airspeed_min_mps,
                1.0,
                200.0,
                "must be 1 to 200 m/s",
            ),
            (
                "maneuvers.fly.plane_airspeed_max_mps",
                f.plane_airspeed_max_mps,
                1.0,
                200.0,
                "must be 1 to 200 m/s",
            ),
            (
                "maneuvers.fly.max_heading_error_deg",
                f.max_heading_error_deg,
                1.0,
                180.0,
                "must be 1 to 180 deg",
            ),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(bad(field, v, why));
            }
        }
        if f.min_height_m >= f.max_height_m {
            return Err(bad(
                "maneuvers.fly.min_height_m",
                f.min_height_m,
                "must be below maneuvers.fly.max_height_m",
            ));
        }
        if f.plane_airspeed_min_mps >= f.plane_airspeed_max_mps {
            return Err(bad(
                "maneuvers.fly.plane_airspeed_min_mps",
                f.plane_airspeed_min_mps,
                "must be below maneuvers.fly.plane_airspeed_max_mps",
            ));
        }
        if let Some([lat, lon, alt]) = f.home {
            if !(lat.is_finite() && lat.abs() <= 90.0) {
                return Err(bad(
                    "maneuvers.fly.home",
                    lat,
                    "latitude must be −90 to 90°",
                ));
            }
            if !(lon.is_finite() && lon.abs() <= 180.0) {
                return Err(bad(
                    "maneuvers.fly.home",
                    lon,
                    "longitude must be −180 to 180°",
                ));
            }
            if !(alt.is_finite() && alt.abs() <= 1e5) {
                return Err(bad(
                    "maneuvers.fly.home",
                    alt,
                    "altitude must be within ±100 km",
                ));
            }
        }
        Ok(())
    }

    /// Range checks the parser cannot do.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn positive(field: &'static str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    field,
                    value: v.to_string(),
                    why: "must be a positive number",
                })
            }
        }
        /// A finite number in `lo..=hi`.
        fn within(
            field: &'static str,
            v: f64,
            lo: f64,
            hi: f64,
            why: &'static str,
        ) -> Result<(), ConfigError> {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    field,
                    value: v.to_string(),
                    why,
                })
            }
        }
        /// A positive number of seconds up to an hour (timers and
        /// durations are built from them).
        fn seconds(field: &'static str, v: f64) -> Result<(), ConfigError> {
            positive(field, v)?;
            within(
                field,
                v,
                0.0,
                3600.0,
                "must be a number of seconds up to 3600",
            )
        }
        /// A positive rate up to 1 kHz.
        fn rate(field: &'static str, v: f64) -> Result<(), ConfigError> {
            positive(field, v)?;
            within(field, v, 0.0, 1000.0, "must be a rate in Hz up to 1000")
        }
        self.estimator.validate()?;
        self.outage_calibration
            .validate()
            .map_err(ConfigError::OutageCalibration)?;
        self.validate_clock()?;
        self.validate_fly()?;
        if let Some(c) = &self.calibration.values {
            c.check(Path::new("[calibration.values]"))?;
        }
        positive("streams.imu_rate_hz", self.streams.imu_rate_hz)?;
        let wait = self.streams.imu_lowpass_wait_s;
        if !(wait.is_finite() && wait >= 0.0) {
            return Err(ConfigError::Invalid {
                field: "streams.imu_lowpass_wait_s",
                value: wait.to_string(),
                why: "must be a number of seconds ≥ 0 (0: ArduPilot's defaults at once)",
            });
        }
        let m = &self.maneuvers;
        positive("maneuvers.interval_s", m.interval_s)?;
        let c = &m.catalogue;
        for (field, v) in [
            ("maneuvers.catalogue.reference_s", c.reference_s),
            ("maneuvers.catalogue.turn_rate_dps", c.turn_rate_dps),
            ("maneuvers.catalogue.yaw_rate_dps", c.yaw_rate_dps),
            ("maneuvers.catalogue.pulse_speed_mps", c.pulse_speed_mps),
            ("maneuvers.catalogue.pulse_s", c.pulse_s),
            ("maneuvers.catalogue.climb_m", c.climb_m),
            ("maneuvers.catalogue.roll_deg", c.roll_deg),
        ] {
            positive(field, v)?;
        }
        for (field, v) in m.limits.fields() {
            positive(field, v)?;
        }
        seconds("maneuvers.limits.max_duration_s", m.limits.max_duration_s)?;
        seconds("maneuvers.interval_s", m.interval_s)?;
        seconds("maneuvers.catalogue.reference_s", c.reference_s)?;
        seconds("maneuvers.catalogue.pulse_s", c.pulse_s)?;
        if !(c.eight_bank_deg > 0.0 && c.eight_bank_deg <= 60.0) {
            return Err(ConfigError::Invalid {
                field: "maneuvers.catalogue.eight_bank_deg",
                value: c.eight_bank_deg.to_string(),
                why: "must be above 0 and at most 60 degrees",
            });
        }
        if !(m.flag_ratio > 0.0 && m.flag_ratio < 1.0) {
            return Err(ConfigError::Invalid {
                field: "maneuvers.flag_ratio",
                value: m.flag_ratio.to_string(),
                why: "must be between 0 and 1 (exclusive)",
            });
        }
        positive("streams.gps_rate_hz", self.streams.gps_rate_hz)?;
        let att = self.streams.attitude_rate_hz;
        if !(att.is_finite() && (0.0..=1000.0).contains(&att)) {
            return Err(ConfigError::Invalid {
                field: "streams.attitude_rate_hz",
                value: att.to_string(),
                why: "must be 0 (not asked) to 1000 Hz",
            });
        }
        if let Some(b) = self.streams.link_bytes_per_s {
            if !(b.is_finite() && (0.0..=1e9).contains(&b)) {
                return Err(ConfigError::Invalid {
                    field: "streams.link_bytes_per_s",
                    value: b.to_string(),
                    why: "must be 0 (unlimited) to 1e9 bytes/s (57600 baud: 5760), or left out to take it from the serial URL",
                });
            }
        }
        let share = self.streams.link_share;
        if !(share > 0.0 && share <= 1.0) {
            return Err(ConfigError::Invalid {
                field: "streams.link_share",
                value: share.to_string(),
                why:
                    "must be above 0 and at most 1 (the fraction of the link our streams may take)",
            });
        }
        seconds("streams.rerequest_s", self.streams.rerequest_s)?;
        seconds("streams.rate_window_s", self.streams.rate_window_s)?;
        seconds("streams.imu_lowpass_wait_s", wait.max(f64::MIN_POSITIVE))?;
        rate("streams.imu_rate_hz", self.streams.imu_rate_hz)?;
        rate("streams.gps_rate_hz", self.streams.gps_rate_hz)?;
        rate("output.rate_hz", self.output.rate_hz)?;
        positive("output.max_sigma_h_m", self.output.max_sigma_h_m)?;
        positive("output.max_test_ratio", self.output.max_test_ratio)?;
        seconds("output.max_heading_wait_s", self.output.max_heading_wait_s)?;
        rate(
            "telemetry.estimator_status_hz",
            self.telemetry.estimator_status_hz,
        )?;
        rate("telemetry.named_value_hz", self.telemetry.named_value_hz)?;
        positive("telemetry.limit_sigma_h_m", self.telemetry.limit_sigma_h_m)?;
        rate("link.heartbeat_hz", self.link.heartbeat_hz)?;
        seconds("link.connect_timeout_s", self.link.connect_timeout_s)?;
        seconds("link.reconnect_min_s", self.link.reconnect_min_s)?;
        seconds("link.reconnect_max_s", self.link.reconnect_max_s)?;
        seconds("record.flush_interval_s", self.record.flush_interval_s)?;
        for (field, v) in [
            ("link.rx_batch_ms", self.link.rx_batch_ms),
            ("link.rx_guard_ms", self.link.rx_guard_ms),
        ] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return Err(ConfigError::Invalid {
                    field,
                    value: v.to_string(),
                    why: "must be between 0 and 1000 ms",
                });
            }
        }
        if self.link.compid == 0 {
            return Err(ConfigError::Invalid {
                field: "link.compid",
                value: "0".into(),
                why: "0 is MAV_COMP_ID_ALL; use 191 (onboard computer) or 192–194",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_defaults() {
        let cfg = OnboardConfig::from_toml("", Path::new("x.toml")).expect("parses");
        assert_eq!(cfg, OnboardConfig::default());
        assert_eq!(cfg.link.compid, 191);
        assert_eq!(cfg.output.mode, OutputMode::None);
    }

    #[test]
    fn a_virtual_outage_setting_that_would_pile_up_copies_is_refused() {
        let text = "[outage_calibration]\nevery_s = 0.001\n";
        let err = OnboardConfig::from_toml(text, Path::new("x.toml"))
            .expect_err("30 000 copies in flight")
            .to_string();
        assert!(err.contains("outage_calibration.every_s = 0.001"), "{err}");
        assert!(err.contains("at most 100 copies"), "{err}");
        let off = "[outage_calibration]\nhorizon_s = 0.0\nevery_s = 0.0\n";
        assert!(OnboardConfig::from_toml(off, Path::new("x.toml")).is_ok());
    }

    #[test]
    fn an_estimator_setting_that_would_break_the_covariance_is_refused() {
        let text = "[estimator.noise]\ngyro_bias_tau_s = 0.0\n";
        let err = OnboardConfig::from_toml(text, Path::new("x.toml"))
            .expect_err("zero correlation time")
            .to_string();
        assert!(err.contains("estimator.noise.gyro_bias_tau_s = 0"), "{err}");
        assert!(err.contains("> 0"), "{err}");
    }

    #[test]
    fn link_capacity_and_share_are_range_checked() {
        for (text, field) in [
            (
                "[streams]\nlink_bytes_per_s = -1.0\n",
                "streams.link_bytes_per_s",
            ),
            (
                "[streams]\nlink_bytes_per_s = nan\n",
                "streams.link_bytes_per_s",
            ),
            ("[streams]\nlink_share = 0.0\n", "streams.link_share"),
            ("[streams]\nlink_share = 1.5\n", "streams.link_share"),
            ("[streams]\nlink_share = nan\n", "streams.link_share"),
        ] {
            let err = OnboardConfig::from_toml(text, Path::new("x"))
                .expect_err(text)
                .to_string();
            assert!(err.contains(field), "{text}: {err}");
        }
        let ok = OnboardConfig::from_toml("[streams]\nlink_bytes_per_s = 0.0\n", Path::new("x"))
            .expect("0 is unlimited");
        assert_eq!(ok.streams.link_bytes_per_s, Some(0.0));
    }

    #[test]
    fn unknown_field_error_names_field_and_line() {
        let text = "[link]\nautopilot = \"udpin:0.0.0.0:14540\"\n\n[streams]\nimu_rate = 400\n";
        let err = OnboardConfig::from_toml(text, Path::new("bad.toml"))
            .expect_err("unknown field")
            .to_string();
        assert!(err.contains("bad.toml"), "{err}");
        assert!(err.contains("line 5"), "{err}");
        assert!(err.contains("imu_rate"), "{err}");
        let text = "[estimator]\nfilter = \"kalman\"\n";
        let err = OnboardConfig::from_toml(text, Path::new("e.toml"))
            .expect_err("bad variant")
            .to_string();
        assert!(err.contains("line 2") && err.contains("kalman"), "{err}");
    }

    #[test]
    fn invalid_values_are_named() {
        let err = OnboardConfig::from_toml("[streams]\nimu_rate_hz = -1.0\n", Path::new("x"))
            .expect_err("negative rate")
            .to_string();
        assert!(err.contains("streams.imu_rate_hz"), "{err}");
    }

    /// GIVEN values that would stop the clock's arithmetic, switch a fly
    /// mode safety limit off (NaN passes every comparison), open the
    /// output gate, or overflow a timer WHEN the file is read THEN each is
    /// refused, naming the field.
    #[test]
    fn values_that_would_panic_or_disable_a_check_are_refused() {
        for (text, field) in [
            (
                "[clock]
max_slew_ppm = nan
",
                "clock.max_slew_ppm",
            ),
            (
                "[clock]
max_slew_ppm = -1.0
",
                "clock.max_slew_ppm",
            ),
            (
                "[clock]
max_slew_ppm = inf
",
                "clock.max_slew_ppm",
            ),
            (
                "[clock]
reboot_jump_s = -1.0
",
                "clock.reboot_jump_s",
            ),
            (
                "[clock]
forward_jump_s = 0.0
",
                "clock.forward_jump_s",
            ),
            (
                "[clock]
timesync_samples = 0
",
                "clock.timesync_samples",
            ),
            (
                "[maneuvers.fly]
fence_radius_m = nan
",
                "maneuvers.fly.fence_radius_m",
            ),
            (
                "[maneuvers.fly]
max_height_m = nan
",
                "maneuvers.fly.max_height_m",
            ),
            (
                "[maneuvers.fly]
min_height_m = 200.0
",
                "maneuvers.fly.min_height_m",
            ),
            (
                "[maneuvers.fly]
max_track_error_m = nan
",
                "maneuvers.fly.max_track_error_m",
            ),
            (
                "[maneuvers.fly]
max_heading_error_deg = 270.0
",
                "maneuvers.fly.max_heading_error_deg",
            ),
            (
                "[maneuvers.fly]
max_sigma_h_m = nan
",
                "maneuvers.fly.max_sigma_h_m",
            ),
            (
                "[maneuvers.fly]
rc_deadband_us = nan
",
                "maneuvers.fly.rc_deadband_us",
            ),
            (
                "[maneuvers.fly]
home = [nan, 8.0, 400.0]
",
                "maneuvers.fly.home",
            ),
            (
                "[maneuvers.fly]
home = [47.0, 200.0, 400.0]
",
                "maneuvers.fly.home",
            ),
            (
                "[maneuvers.limits]
max_duration_s = 1e12
",
                "maneuvers.limits.max_duration_s",
            ),
            (
                "[output]
max_test_ratio = nan
",
                "output.max_test_ratio",
            ),
            (
                "[link]
connect_timeout_s = 1e30
",
                "link.connect_timeout_s",
            ),
            (
                "[link]
connect_timeout_s = inf
",
                "link.connect_timeout_s",
            ),
            (
                "[link]
reconnect_min_s = 1e19
",
                "link.reconnect_min_s",
            ),
            (
                "[link]
heartbeat_hz = 1e10
",
                "link.heartbeat_hz",
            ),
            (
                "[telemetry]
named_value_hz = 5e9
",
                "telemetry.named_value_hz",
            ),
        ] {
            let err = OnboardConfig::from_toml(text, Path::new("x"))
                .expect_err(text)
                .to_string();
            assert!(err.contains(field), "{text}: {err}");
        }
        // Inline calibration values get the file's checks.
        let mut cfg = OnboardConfig::default();
        let mut c = crate::calibration::tests::sample();
        c.gps_pos_latency_s = [f64::NAN, 0.01];
        cfg.calibration.values = Some(c);
        let err = cfg.validate().expect_err("NaN latency").to_string();
        assert!(err.contains("[calibration.values]"), "{err}");
    }

    #[test]
    fn maneuver_settings_are_checked() {
        let cfg = OnboardConfig::from_toml("[maneuvers]\nmode = \"advise\"\n", Path::new("x"))
            .expect("parses");
        assert_eq!(cfg.maneuvers.mode, crate::advice::ManeuverMode::Advise);
        let cfg = OnboardConfig::from_toml("[maneuvers]\nmode = \"fly\"\n", Path::new("x"))
            .expect("parses");
        assert_eq!(cfg.maneuvers.mode, crate::advice::ManeuverMode::Fly);
        let err = OnboardConfig::from_toml("[maneuvers]\nmode = \"loop\"\n", Path::new("x"))
            .expect_err("no such mode")
            .to_string();
        assert!(err.contains("fly") && err.contains("advise"), "{err}");
        let err =
            OnboardConfig::from_toml("[maneuvers.limits]\nmax_tilt_deg = -3\n", Path::new("x"))
                .expect_err("negative tilt")
                .to_string();
        assert!(err.contains("maneuvers.limits.max_tilt_deg"), "{err}");
        let err =
            OnboardConfig::from_toml("[maneuvers.catalogue]\nturn_rate_dps = 0\n", Path::new("x"))
                .expect_err("zero rate")
                .to_string();
        assert!(err.contains("maneuvers.catalogue.turn_rate_dps"), "{err}");
        for bad in ["0", "75", "nan"] {
            let err = OnboardConfig::from_toml(
                &format!("[maneuvers.catalogue]\neight_bank_deg = {bad}\n"),
                Path::new("x"),
            )
            .expect_err("bank out of range")
            .to_string();
            assert!(
                err.contains("maneuvers.catalogue.eight_bank_deg"),
                "{bad}: {err}"
            );
        }
        let err = OnboardConfig::from_toml("[maneuvers]\nflag_ratio = 1.5\n", Path::new("x"))
            .expect_err("out of range")
            .to_string();
        assert!(err.contains("maneuvers.flag_ratio"), "{err}");
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let mut cfg = OnboardConfig::default();
        cfg.link.gcs = vec!["udpout:127.0.0.1:14550".into()];
        cfg.record.path = Some(PathBuf::from("/tmp/x.mcap"));
        cfg.output.mode = OutputMode::Odometry;
        let text = cfg.to_toml();
        let back = OnboardConfig::from_toml(&text, Path::new("rt")).expect("parses back");
        assert_eq!(back, cfg, "{text}");
        // Bit-exact floats (the estimator's noise densities are not short decimals).
        assert_eq!(
            back.estimator.noise.gyro_noise_density.to_bits(),
            cfg.estimator.noise.gyro_noise_density.to_bits()
        );
    }

    #[test]
    fn a_partial_table_keeps_this_programs_defaults() {
        let text =
            "[estimator.initial]\nlevel_rad = 0.05\n[estimator]\ncorrection = \"two-loop\"\n";
        let cfg = OnboardConfig::from_toml(text, Path::new("x.toml")).expect("parses");
        let preset = EstimatorConfig::for_autopilot_imu();
        assert_eq!(cfg.estimator.initial.level_rad, 0.05);
        assert_eq!(
            cfg.estimator.correction,
            mavins_core::estimator::CorrectionScheme::TwoLoop
        );
        // Not the core crate's 0.3 m/s² / none.
        assert_eq!(cfg.estimator.initial.accel_bias_mps2, 0.05);
        assert_eq!(
            cfg.estimator.initial.accel_scale,
            preset.initial.accel_scale
        );
        assert_ne!(
            preset.initial.accel_bias_mps2,
            EstimatorConfig::default().initial.accel_bias_mps2
        );
        // Errors still name the line.
        let err = OnboardConfig::from_toml("[estimator.initial]\nlevel = 1\n", Path::new("y.toml"))
            .expect_err("unknown field");
        assert!(err.to_string().contains("line 2"), "{err}");
    }

    #[test]
    fn example_file_parses_and_lists_every_section() {
        let text = include_str!("../mavins-onboard.example.toml");
        let cfg = OnboardConfig::from_toml(text, Path::new("example")).expect("example parses");
        // The example documents the defaults.
        let mut expected = OnboardConfig::default();
        expected.link.autopilot = cfg.link.autopilot.clone();
        assert_eq!(cfg, expected);
        for section in [
            "[link]",
            "[streams]",
            "[clock]",
            "[gps]",
            "[output]",
            "[telemetry]",
            "[record]",
            "[maneuvers]",
            "[maneuvers.catalogue]",
            "[maneuvers.limits]",
            "[maneuvers.fly]",
            "[calibration]",
            "[outage_calibration]",
            "[estimator]",
        ] {
            assert!(text.contains(section), "{section} missing");
        }
    }
}
