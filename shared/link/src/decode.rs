//! Pure conversion of inbound sensor messages into SI units and the
//! `mavins-core` conventions (body FRD, NED, radians).
//!
//! | message | time | gyro | accel | temperature |
//! |---|---|---|---|---|
//! | HIGHRES_IMU (105) | `time_usec`, µs | rad/s (f32) | m/s² (f32) | °C (f32), only if flagged |
//! | SCALED_IMU / 2 / 3 (26 / 116 / 129) | `time_boot_ms`, ms | mrad/s (i16) | mG (i16) | cdegC (i16), 0 = none |
//! | RAW_IMU (27), ArduPilot only | `time_usec`, µs | mrad/s (i16) | mG (i16) | cdegC (i16), 0 = none |
//! | GPS_RAW_INT (24) / GPS2_RAW (124) | `time_usec`, µs | | | |
//!
//! 1 mG = 9.80665 × 10⁻³ m/s² (ArduPilot's `GRAVITY_MSS`). The IMU messages
//! carry *rates* (angular rate, specific force), not increments, in the
//! sender's body frame (FRD for PX4 and ArduPilot: "NED body frame" in the
//! message definition).
//!
//! Times are returned as the source's own clock ([`SourceTime`]); mapping
//! them into the estimator's time base is the clock-alignment step's job.
//! What the autopilots actually put there (checked in ArduPilot's
//! `GCS_Common.cpp` and `AP_GPS.cpp`): the *send* time, not the sample
//! time — `AP_HAL::micros64()` for HIGHRES_IMU and RAW_IMU, `AP_HAL::millis()`
//! for SCALED_IMU*, and `last_fix_time_ms × 1000` (so millisecond
//! resolution) for GPS_RAW_INT. The IMU values ArduPilot sends are its
//! low-pass-filtered `get_accel()` / `get_gyro()` snapshots.
//!
//! **RAW_IMU** is defined as "raw values without any scaling", i.e. sensor
//! counts of unknown scale. ArduPilot nevertheless fills it exactly like
//! SCALED_IMU (`accel × 1000 / GRAVITY_MSS`, `gyro × 1000`, temperature
//! × 100, id 0, from IMU instance 0), so it is decoded only when the caller
//! says the sender is ArduPilot ([`RawImuScaling::ArduPilot`]). From
//! ArduPilot, RAW_IMU and SCALED_IMU describe the same IMU 0: use one.
//!
//! **Counts truncated toward zero.** ArduPilot and PX4 fill those i16
//! fields by C's float → integer conversion, which truncates: a count n > 0
//! stands for a value in [n, n + 1), n < 0 for (n − 1, n]. Taken as n, every
//! value is half a count too close to zero on average — 0.5 mrad/s (0.029
//! °/s) on a gyro axis, whose sign follows the rate's: a bias that flips
//! with each turn, 2.6× this estimator's gyro-bias σ, which no bias state
//! follows. With [`CountRounding::TowardZero`] (what
//! [`CountRounding::for_autopilot`] gives both stacks) a count n ≠ 0 decodes
//! as n ± ½, the middle of its interval; 0 stays 0, the middle of (−1, 1).
//!
//! **HIGHRES_IMU's temperature** is whatever the sender chooses; ArduPilot
//! puts the *barometer's* temperature there (flagged with the TEMPERATURE
//! bit), not the IMU's.
//!
//! Every decoder returns a typed [`DecodeError`] for non-finite values,
//! values outside the message's documented or physically plausible range,
//! and stale HIGHRES_IMU fields; none of them panics.

use mavins_core::geodesy::Geodetic;
use mavins_core::sample::{GpsFixType, GpsSample, ImuSample};
use mavlink::dialects::ardupilotmega::{
    self as apm, GpsFixType as MavFixType, HighresImuUpdatedFlags, MavAutopilot, MavMessage,
};
use nalgebra::{Vector2, Vector3};

/// Standard gravity, m/s², as used for MAVLink's mG (ArduPilot `GRAVITY_MSS`).
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;
/// One milli-g in m/s².
pub const MILLI_G_MPS2: f64 = STANDARD_GRAVITY_MPS2 * 1e-3;
/// Largest angular rate accepted from a float IMU message, rad/s (≈ 5700 °/s,
/// above every MEMS gyro's full scale). Larger values are rejected as garbage.
pub const MAX_GYRO_RADPS: f64 = 100.0;
/// Largest specific force accepted from a float IMU message, m/s² (≈ 204 g).
pub const MAX_ACCEL_MPS2: f64 = 2000.0;
/// Accepted sensor temperature range, °C.
pub const TEMPERATURE_RANGE_C: (f64, f64) = (-100.0, 200.0);
/// Accepted GPS altitude range (MSL and ellipsoidal), m.
pub const GPS_ALT_RANGE_M: (f64, f64) = (-2_000.0, 100_000.0);
/// `time_usec` values at or above this (2001-09-09 as Unix time, or 31.7
/// years of uptime) are Unix-epoch times; below, time since boot. MAVLink's
/// own rule: "infer the format from the magnitude of the number".
pub const UNIX_EPOCH_THRESHOLD_US: u64 = 1_000_000_000_000_000;

/// The source's timestamp of a message, in the source's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceTime {
    /// Microseconds: since boot, or since the Unix epoch (see
    /// [`is_unix_epoch`](Self::is_unix_epoch)).
    Usec(u64),
    /// Milliseconds since the sender booted (wraps after 49.7 days).
    BootMs(u32),
}

impl SourceTime {
    /// The time in µs (`BootMs` × 1000).
    pub fn as_us(self) -> u64 {
        match self {
            SourceTime::Usec(us) => us,
            SourceTime::BootMs(ms) => u64::from(ms) * 1000,
        }
    }

    /// True for a µs time stamp large enough to be Unix-epoch time.
    pub fn is_unix_epoch(self) -> bool {
        matches!(self, SourceTime::Usec(us) if us >= UNIX_EPOCH_THRESHOLD_US)
    }
}

/// Which message an IMU sample came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImuSource {
    /// HIGHRES_IMU (float SI values).
    HighresImu,
    /// SCALED_IMU (IMU 0).
    ScaledImu,
    /// SCALED_IMU2 (IMU 1).
    ScaledImu2,
    /// SCALED_IMU3 (IMU 2).
    ScaledImu3,
    /// RAW_IMU (ArduPilot scaling).
    RawImu,
}

/// How to read RAW_IMU, whose scale the standard leaves to the sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RawImuScaling {
    /// Unknown sender: RAW_IMU is rejected with
    /// [`DecodeError::RawImuScalingUnknown`]. The default.
    #[default]
    Unknown,
    /// ArduPilot: mG, mrad/s, cdegC, like SCALED_IMU.
    ArduPilot,
}

impl RawImuScaling {
    /// The scaling implied by a HEARTBEAT's `autopilot` field.
    pub fn for_autopilot(autopilot: MavAutopilot) -> Self {
        match autopilot {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => RawImuScaling::ArduPilot,
            _ => RawImuScaling::Unknown,
        }
    }
}

/// How the sender turned the integer IMU fields (SCALED_IMU*, RAW_IMU) into
/// counts; see the [module documentation](self).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CountRounding {
    /// Rounded to the nearest count (or unknown): a count is its value.
    /// The default.
    #[default]
    Nearest,
    /// Truncated toward zero (C's conversion: ArduPilot, PX4): a count
    /// n ≠ 0 is read as n ± ½.
    TowardZero,
}

impl CountRounding {
    /// The rounding of the stack a HEARTBEAT's `autopilot` field names:
    /// ArduPilot and PX4 truncate; others are taken at their word.
    pub fn for_autopilot(autopilot: MavAutopilot) -> Self {
        match autopilot {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA | MavAutopilot::MAV_AUTOPILOT_PX4 => {
                CountRounding::TowardZero
            }
            _ => CountRounding::Nearest,
        }
    }

    /// The value, in counts, the count `n` stands for: the middle of the
    /// interval it was rounded or truncated from.
    pub fn value(self, n: i16) -> f64 {
        let v = f64::from(n);
        match self {
            CountRounding::TowardZero if n != 0 => v + 0.5 * v.signum(),
            _ => v,
        }
    }
}

/// Options of [`decode`]. `Default`: RAW_IMU rejected, counts taken as
/// rounded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeOptions {
    /// How to read RAW_IMU.
    pub raw_imu: RawImuScaling,
    /// How the integer IMU messages' counts were made.
    pub counts: CountRounding,
}

impl DecodeOptions {
    /// What a HEARTBEAT's `autopilot` field implies for both.
    pub fn for_autopilot(autopilot: MavAutopilot) -> Self {
        Self {
            raw_imu: RawImuScaling::for_autopilot(autopilot),
            counts: CountRounding::for_autopilot(autopilot),
        }
    }
}

/// One IMU sample in SI units, body FRD, with the source's time stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedImu {
    /// The message it came from.
    pub source: ImuSource,
    /// IMU instance, 0-based (HIGHRES_IMU / RAW_IMU `id`; 0, 1, 2 for
    /// SCALED_IMU, SCALED_IMU2, SCALED_IMU3).
    pub imu_index: u8,
    /// The source's time stamp.
    pub time: SourceTime,
    /// Angular rate, body FRD, rad/s.
    pub gyro_radps: Vector3<f64>,
    /// Specific force, body FRD, m/s².
    pub accel_mps2: Vector3<f64>,
    /// Temperature, °C, when reported (see the module notes on HIGHRES_IMU).
    pub temperature_c: Option<f64>,
}

impl DecodedImu {
    /// The core sample, stamped `t_us` in the common time base.
    pub fn to_sample(&self, t_us: u64) -> ImuSample {
        ImuSample {
            t_us,
            gyro_radps: self.gyro_radps,
            accel_mps2: self.accel_mps2,
            temperature_c: self.temperature_c,
        }
    }
}

/// One GPS solution in SI units with the source's time stamp. Unknown fields
/// (the message's "unknown" markers, or MAVLink 2 extension fields left 0)
/// are `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedGps {
    /// Receiver instance, 0-based (0 for GPS_RAW_INT, 1 for GPS2_RAW).
    pub gps_index: u8,
    /// The source's time stamp.
    pub time: SourceTime,
    /// Fix quality (STATIC → 3-D, PPP → DGPS; NO_GPS → no fix).
    pub fix_type: GpsFixType,
    /// The `fix_type` value as sent (`GPS_FIX_TYPE`, 0–8).
    pub fix_type_raw: u8,
    /// Geodetic latitude, rad (WGS-84).
    pub lat_rad: f64,
    /// Longitude, rad (WGS-84).
    pub lon_rad: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Height above the WGS-84 ellipsoid, m (`alt_ellipsoid`; `None` when 0,
    /// which ArduPilot sends until the receiver reports the geoid undulation).
    pub alt_ellipsoid_m: Option<f64>,
    /// Ground speed, m/s (`None`: unknown).
    pub ground_speed_mps: Option<f64>,
    /// Course over ground, rad from north, clockwise, in [0, 2π] (`None`: unknown).
    pub course_rad: Option<f64>,
    /// Horizontal velocity (north, east), m/s, from ground speed and course;
    /// `None` when either is unknown.
    pub vel_ne_mps: Option<Vector2<f64>>,
    /// Vertical (down) velocity, m/s. **Always `None`**: GPS_RAW_INT and
    /// GPS2_RAW carry no vertical velocity.
    pub vel_d_mps: Option<f64>,
    /// Horizontal dilution of precision (unitless; `eph` / 100).
    pub hdop: Option<f64>,
    /// Vertical dilution of precision (unitless; `epv` / 100).
    pub vdop: Option<f64>,
    /// Reported horizontal position accuracy, m (`h_acc`).
    pub h_acc_m: Option<f64>,
    /// Reported vertical position accuracy, m (`v_acc`).
    pub v_acc_m: Option<f64>,
    /// Reported speed accuracy, m/s (`vel_acc`).
    pub s_acc_mps: Option<f64>,
    /// Satellites visible (`None`: unknown, 255).
    pub num_sats: Option<u8>,
    /// GPS yaw (dual-antenna heading), rad from north in [0, 2π); `None`
    /// when not configured (0) or unavailable (65535).
    pub yaw_rad: Option<f64>,
}

/// Which height [`DecodedGps::to_sample`] puts into the ellipsoidal `h_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeightSource {
    /// `alt_ellipsoid`; messages without it are rejected.
    Ellipsoid,
    /// `alt` (MSL) plus a fixed geoid undulation N: h = H + N. Consistent for
    /// every message (ArduPilot only fills `alt_ellipsoid` once the receiver
    /// reports N, so switching sources mid-flight would make h jump by N).
    Msl {
        /// Geoid undulation N, m (height of the geoid above the ellipsoid).
        geoid_undulation_m: f64,
    },
}

/// Options of [`DecodedGps::to_sample`]. `Default`: MSL height with N = 0,
/// UERE 5 m, fallbacks 10 m / 15 m / 1 m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSampleOptions {
    /// Height source.
    pub height: HeightSource,
    /// User-equivalent range error, m: when `h_acc` / `v_acc` are not
    /// reported, the accuracy is HDOP × UERE / VDOP × UERE.
    pub uere_m: f64,
    /// Horizontal accuracy when neither `h_acc` nor HDOP is known, m.
    pub fallback_h_acc_m: f64,
    /// Vertical accuracy when neither `v_acc` nor VDOP is known, m.
    pub fallback_v_acc_m: f64,
    /// Speed accuracy when `vel_acc` is not reported, m/s.
    pub fallback_s_acc_mps: f64,
}

impl Default for GpsSampleOptions {
    fn default() -> Self {
        Self {
            height: HeightSource::Msl {
                geoid_undulation_m: 0.0,
            },
            uere_m: 5.0,
            fallback_h_acc_m: 10.0,
            fallback_v_acc_m: 15.0,
            fallback_s_acc_mps: 1.0,
        }
    }
}

impl DecodedGps {
    /// True when the message carried a vertical velocity (never, for
    /// GPS_RAW_INT / GPS2_RAW).
    pub fn has_vertical_velocity(&self) -> bool {
        self.vel_d_mps.is_some()
    }

    /// The core sample, stamped `t_us` in the common time base.
    ///
    /// `vel_ned_mps.z` is `vel_d_mps` when known and otherwise **0.0, which
    /// is not a measurement**: check [`has_vertical_velocity`](Self::has_vertical_velocity)
    /// before fusing the down component. Fails with [`DecodeError::Missing`]
    /// when the horizontal velocity is unknown or [`HeightSource::Ellipsoid`]
    /// is asked for and absent. Fix quality is passed through, not gated.
    pub fn to_sample(&self, t_us: u64, opts: &GpsSampleOptions) -> Result<GpsSample, DecodeError> {
        let msg = self.message_name();
        let vel_ne = self.vel_ne_mps.ok_or(DecodeError::Missing {
            message: msg,
            field: "vel/cog",
        })?;
        let h_m = match opts.height {
            HeightSource::Ellipsoid => self.alt_ellipsoid_m.ok_or(DecodeError::Missing {
                message: msg,
                field: "alt_ellipsoid",
            })?,
            HeightSource::Msl { geoid_undulation_m } => self.alt_msl_m + geoid_undulation_m,
        };
        let h_acc_m = self
            .h_acc_m
            .or(self.hdop.map(|d| d * opts.uere_m))
            .unwrap_or(opts.fallback_h_acc_m);
        let v_acc_m = self
            .v_acc_m
            .or(self.vdop.map(|d| d * opts.uere_m))
            .unwrap_or(opts.fallback_v_acc_m);
        let sample = GpsSample {
            t_us,
            position: Geodetic {
                lat_rad: self.lat_rad,
                lon_rad: self.lon_rad,
                h_m,
            },
            vel_ned_mps: Vector3::new(vel_ne.x, vel_ne.y, self.vel_d_mps.unwrap_or(0.0)),
            vel_down_valid: self.vel_d_mps.is_some(),
            h_acc_m,
            v_acc_m,
            s_acc_mps: self.s_acc_mps.unwrap_or(opts.fallback_s_acc_mps),
            fix_type: self.fix_type,
            num_sats: self.num_sats.unwrap_or(0),
        };
        if sample.is_finite() {
            Ok(sample)
        } else {
            Err(DecodeError::NonFinite {
                message: msg,
                field: "options",
                value: f64::NAN,
            })
        }
    }

    fn message_name(&self) -> &'static str {
        if self.gps_index == 0 {
            "GPS_RAW_INT"
        } else {
            "GPS2_RAW"
        }
    }
}

/// A decoded sensor message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    /// An IMU sample.
    Imu(DecodedImu),
    /// A GPS solution.
    Gps(DecodedGps),
}

/// Why a sensor message was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// A float field is NaN or infinite.
    #[error("{message}.{field} is not finite ({value})")]
    NonFinite {
        /// Message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A field is outside its documented or physically plausible range.
    #[error("{message}.{field} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
        /// The value, in the field's SI unit.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// HIGHRES_IMU whose `fields_updated` does not flag all six accelerometer
    /// and gyro fields as new: the values are (partly) repeats.
    #[error("HIGHRES_IMU fields_updated = {fields_updated:#06x} does not flag all of xacc..zgyro as new")]
    NotUpdated {
        /// The bitmap as sent.
        fields_updated: u16,
    },
    /// RAW_IMU from a sender whose scaling is unknown.
    #[error("RAW_IMU has no defined scale for this sender (only ArduPilot's mG / mrad/s is supported); use SCALED_IMU or HIGHRES_IMU")]
    RawImuScalingUnknown,
    /// A field needed for the requested output is unknown.
    #[error("{message} has no usable {field}")]
    Missing {
        /// Message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
    },
}

/// Reason code of a [`DecodeError`], for counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// [`DecodeError::NonFinite`].
    NonFinite,
    /// [`DecodeError::OutOfRange`].
    OutOfRange,
    /// [`DecodeError::NotUpdated`].
    NotUpdated,
    /// [`DecodeError::RawImuScalingUnknown`].
    RawImuScalingUnknown,
    /// [`DecodeError::Missing`].
    Missing,
}

impl DecodeError {
    /// The reason code.
    pub fn reason(&self) -> RejectReason {
        match self {
            DecodeError::NonFinite { .. } => RejectReason::NonFinite,
            DecodeError::OutOfRange { .. } => RejectReason::OutOfRange,
            DecodeError::NotUpdated { .. } => RejectReason::NotUpdated,
            DecodeError::RawImuScalingUnknown => RejectReason::RawImuScalingUnknown,
            DecodeError::Missing { .. } => RejectReason::Missing,
        }
    }
}

/// Counters of decode outcomes (messages).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// IMU samples decoded.
    pub imu_ok: u64,
    /// GPS solutions decoded.
    pub gps_ok: u64,
    /// Messages that are not sensor messages [`decode`] handles.
    pub not_sensor: u64,
    /// Rejected: non-finite value.
    pub non_finite: u64,
    /// Rejected: value out of range.
    pub out_of_range: u64,
    /// Rejected: HIGHRES_IMU fields not updated.
    pub not_updated: u64,
    /// Rejected: RAW_IMU with unknown scaling.
    pub raw_imu_scaling_unknown: u64,
    /// Rejected: a needed field unknown.
    pub missing: u64,
}

impl DecodeStats {
    /// Counts one [`decode`] outcome.
    pub fn record(&mut self, outcome: &Option<Result<Decoded, DecodeError>>) {
        match outcome {
            None => self.not_sensor += 1,
            Some(Ok(Decoded::Imu(_))) => self.imu_ok += 1,
            Some(Ok(Decoded::Gps(_))) => self.gps_ok += 1,
            Some(Err(e)) => self.record_error(e),
        }
    }

    /// Counts one rejection.
    pub fn record_error(&mut self, e: &DecodeError) {
        let c = match e.reason() {
            RejectReason::NonFinite => &mut self.non_finite,
            RejectReason::OutOfRange => &mut self.out_of_range,
            RejectReason::NotUpdated => &mut self.not_updated,
            RejectReason::RawImuScalingUnknown => &mut self.raw_imu_scaling_unknown,
            RejectReason::Missing => &mut self.missing,
        };
        *c += 1;
    }
}

/// Decodes the sensor messages this crate understands; `None` for every other
/// message.
pub fn decode(msg: &MavMessage, opts: &DecodeOptions) -> Option<Result<Decoded, DecodeError>> {
    Some(match msg {
        MavMessage::HIGHRES_IMU(m) => decode_highres_imu(m).map(Decoded::Imu),
        MavMessage::SCALED_IMU(m) => decode_scaled_imu(m, opts.counts).map(Decoded::Imu),
        MavMessage::SCALED_IMU2(m) => decode_scaled_imu2(m, opts.counts).map(Decoded::Imu),
        MavMessage::SCALED_IMU3(m) => decode_scaled_imu3(m, opts.counts).map(Decoded::Imu),
        MavMessage::RAW_IMU(m) => decode_raw_imu(m, opts.raw_imu, opts.counts).map(Decoded::Imu),
        MavMessage::GPS_RAW_INT(m) => decode_gps_raw_int(m).map(Decoded::Gps),
        MavMessage::GPS2_RAW(m) => decode_gps2_raw(m).map(Decoded::Gps),
        _ => return None,
    })
}

const ACC_GYRO_FLAGS: HighresImuUpdatedFlags = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO);

/// HIGHRES_IMU → [`DecodedImu`]: `time_usec` µs, `x/y/zgyro` rad/s,
/// `x/y/zacc` m/s², `temperature` °C (only when its `fields_updated` bit is
/// set). All six accelerometer and gyro bits must be set, else
/// [`DecodeError::NotUpdated`].
pub fn decode_highres_imu(m: &apm::HIGHRES_IMU_DATA) -> Result<DecodedImu, DecodeError> {
    const MSG: &str = "HIGHRES_IMU";
    if !m.fields_updated.contains(ACC_GYRO_FLAGS) {
        return Err(DecodeError::NotUpdated {
            fields_updated: m.fields_updated.bits(),
        });
    }
    let g = |field, v: f32| checked(MSG, field, f64::from(v), -MAX_GYRO_RADPS, MAX_GYRO_RADPS);
    let a = |field, v: f32| checked(MSG, field, f64::from(v), -MAX_ACCEL_MPS2, MAX_ACCEL_MPS2);
    let gyro_radps = Vector3::new(
        g("xgyro", m.xgyro)?,
        g("ygyro", m.ygyro)?,
        g("zgyro", m.zgyro)?,
    );
    let accel_mps2 = Vector3::new(a("xacc", m.xacc)?, a("yacc", m.yacc)?, a("zacc", m.zacc)?);
    let temperature_c = if m
        .fields_updated
        .contains(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE)
    {
        Some(checked(
            MSG,
            "temperature",
            f64::from(m.temperature),
            TEMPERATURE_RANGE_C.0,
            TEMPERATURE_RANGE_C.1,
        )?)
    } else {
        None
    };
    Ok(DecodedImu {
        source: ImuSource::HighresImu,
        imu_index: m.id,
        time: SourceTime::Usec(m.time_usec),
        gyro_radps,
        accel_mps2,
        temperature_c,
    })
}

/// SCALED_IMU → [`DecodedImu`] (IMU 0): `time_boot_ms` ms, accel
/// mG × 9.80665 × 10⁻³ → m/s², gyro mrad/s × 10⁻³ → rad/s, temperature
/// cdegC × 0.01 → °C (0 = not reported); each count read as `counts`
/// says. Integer fields cannot be
/// non-finite, and every i16 value is within the plausible range, so this
/// never fails; it returns `Result` for uniformity.
pub fn decode_scaled_imu(
    m: &apm::SCALED_IMU_DATA,
    counts: CountRounding,
) -> Result<DecodedImu, DecodeError> {
    Ok(scaled_imu(
        counts,
        ImuSource::ScaledImu,
        0,
        m.time_boot_ms,
        [m.xacc, m.yacc, m.zacc],
        [m.xgyro, m.ygyro, m.zgyro],
        m.temperature,
    ))
}

/// SCALED_IMU2 → [`DecodedImu`] (IMU 1); scalings as [`decode_scaled_imu`].
pub fn decode_scaled_imu2(
    m: &apm::SCALED_IMU2_DATA,
    counts: CountRounding,
) -> Result<DecodedImu, DecodeError> {
    Ok(scaled_imu(
        counts,
        ImuSource::ScaledImu2,
        1,
        m.time_boot_ms,
        [m.xacc, m.yacc, m.zacc],
        [m.xgyro, m.ygyro, m.zgyro],
        m.temperature,
    ))
}

/// SCALED_IMU3 → [`DecodedImu`] (IMU 2); scalings as [`decode_scaled_imu`].
pub fn decode_scaled_imu3(
    m: &apm::SCALED_IMU3_DATA,
    counts: CountRounding,
) -> Result<DecodedImu, DecodeError> {
    Ok(scaled_imu(
        counts,
        ImuSource::ScaledImu3,
        2,
        m.time_boot_ms,
        [m.xacc, m.yacc, m.zacc],
        [m.xgyro, m.ygyro, m.zgyro],
        m.temperature,
    ))
}

fn scaled_imu(
    counts: CountRounding,
    source: ImuSource,
    imu_index: u8,
    time_boot_ms: u32,
    acc_mg: [i16; 3],
    gyro_mradps: [i16; 3],
    temperature_cdeg: i16,
) -> DecodedImu {
    DecodedImu {
        source,
        imu_index,
        time: SourceTime::BootMs(time_boot_ms),
        gyro_radps: scaled_gyro(gyro_mradps, counts),
        accel_mps2: scaled_accel(acc_mg, counts),
        temperature_c: cdeg_temperature(temperature_cdeg),
    }
}

/// RAW_IMU → [`DecodedImu`] under `scaling`: with
/// [`RawImuScaling::ArduPilot`], `time_usec` µs, accel mG, gyro mrad/s,
/// temperature cdegC (0 = not reported), index = `id`; otherwise
/// [`DecodeError::RawImuScalingUnknown`].
pub fn decode_raw_imu(
    m: &apm::RAW_IMU_DATA,
    scaling: RawImuScaling,
    counts: CountRounding,
) -> Result<DecodedImu, DecodeError> {
    match scaling {
        RawImuScaling::Unknown => Err(DecodeError::RawImuScalingUnknown),
        RawImuScaling::ArduPilot => Ok(DecodedImu {
            source: ImuSource::RawImu,
            imu_index: m.id,
            time: SourceTime::Usec(m.time_usec),
            gyro_radps: scaled_gyro([m.xgyro, m.ygyro, m.zgyro], counts),
            accel_mps2: scaled_accel([m.xacc, m.yacc, m.zacc], counts),
            temperature_c: cdeg_temperature(m.temperature),
        }),
    }
}

/// The fields GPS_RAW_INT and GPS2_RAW share, in their wire units.
#[derive(Debug, Clone, Copy)]
struct GpsRawFields {
    gps_index: u8,
    time_usec: u64,
    fix_type: MavFixType,
    lat: i32,
    lon: i32,
    alt: i32,
    eph: u16,
    epv: u16,
    vel: u16,
    cog: u16,
    satellites_visible: u8,
    alt_ellipsoid: i32,
    h_acc: u32,
    v_acc: u32,
    vel_acc: u32,
    yaw: u16,
}

/// GPS_RAW_INT → [`DecodedGps`] (index 0): lat/lon degE7 → rad, alt mm →
/// m, eph/epv ÷ 100 → DOP (unitless, **not** metres), vel cm/s → m/s, cog
/// cdeg → rad, (vel, cog) → north = vel·cos(cog), east = vel·sin(cog);
/// h_acc/v_acc mm → m, vel_acc mm/s → m/s, yaw cdeg → rad. Unknown markers
/// (`u16::MAX` for eph, epv, vel, cog; `u8::MAX` satellites; 0 for the
/// MAVLink 2 extensions alt_ellipsoid, h_acc, v_acc, vel_acc; 0 and
/// `u16::MAX` yaw) become `None`. Rejects latitude beyond ±90°, longitude
/// beyond ±180°, altitudes outside [`GPS_ALT_RANGE_M`], and cog / yaw above
/// 36000 cdeg (other than the `u16::MAX` marker).
pub fn decode_gps_raw_int(m: &apm::GPS_RAW_INT_DATA) -> Result<DecodedGps, DecodeError> {
    decode_gps_fields(&GpsRawFields {
        gps_index: 0,
        time_usec: m.time_usec,
        fix_type: m.fix_type,
        lat: m.lat,
        lon: m.lon,
        alt: m.alt,
        eph: m.eph,
        epv: m.epv,
        vel: m.vel,
        cog: m.cog,
        satellites_visible: m.satellites_visible,
        alt_ellipsoid: m.alt_ellipsoid,
        h_acc: m.h_acc,
        v_acc: m.v_acc,
        vel_acc: m.vel_acc,
        yaw: m.yaw,
    })
}

/// GPS2_RAW → [`DecodedGps`] (index 1); scalings and checks as [`decode_gps_raw_int`].
pub fn decode_gps2_raw(m: &apm::GPS2_RAW_DATA) -> Result<DecodedGps, DecodeError> {
    decode_gps_fields(&GpsRawFields {
        gps_index: 1,
        time_usec: m.time_usec,
        fix_type: m.fix_type,
        lat: m.lat,
        lon: m.lon,
        alt: m.alt,
        eph: m.eph,
        epv: m.epv,
        vel: m.vel,
        cog: m.cog,
        satellites_visible: m.satellites_visible,
        alt_ellipsoid: m.alt_ellipsoid,
        h_acc: m.h_acc,
        v_acc: m.v_acc,
        vel_acc: m.vel_acc,
        yaw: m.yaw,
    })
}

fn decode_gps_fields(f: &GpsRawFields) -> Result<DecodedGps, DecodeError> {
    let msg = if f.gps_index == 0 {
        "GPS_RAW_INT"
    } else {
        "GPS2_RAW"
    };
    let lat_deg = checked(msg, "lat", f64::from(f.lat) * 1e-7, -90.0, 90.0)?;
    let lon_deg = checked(msg, "lon", f64::from(f.lon) * 1e-7, -180.0, 180.0)?;
    let (alt_lo, alt_hi) = GPS_ALT_RANGE_M;
    let alt_msl_m = checked(msg, "alt", f64::from(f.alt) * 1e-3, alt_lo, alt_hi)?;
    let alt_ellipsoid_m = match f.alt_ellipsoid {
        0 => None,
        v => Some(checked(
            msg,
            "alt_ellipsoid",
            f64::from(v) * 1e-3,
            alt_lo,
            alt_hi,
        )?),
    };
    let ground_speed_mps = unknown_if(f.vel, u16::MAX).map(|v| f64::from(v) * 0.01);
    let course_rad = match f.cog {
        u16::MAX => None,
        c if c <= 36000 => Some((f64::from(c) * 0.01).to_radians()),
        c => {
            return Err(DecodeError::OutOfRange {
                message: msg,
                field: "cog",
                value: f64::from(c) * 0.01,
                min: 0.0,
                max: 360.0,
            })
        }
    };
    let yaw_rad = match f.yaw {
        0 | u16::MAX => None,
        36000 => Some(0.0),
        y if y < 36000 => Some((f64::from(y) * 0.01).to_radians()),
        y => {
            return Err(DecodeError::OutOfRange {
                message: msg,
                field: "yaw",
                value: f64::from(y) * 0.01,
                min: 0.0,
                max: 360.0,
            })
        }
    };
    let vel_ne_mps = match (ground_speed_mps, course_rad) {
        (Some(v), Some(c)) => Some(Vector2::new(v * c.cos(), v * c.sin())),
        _ => None,
    };
    let mm = |v: u32| match v {
        0 | u32::MAX => None,
        v => Some(f64::from(v) * 1e-3),
    };
    Ok(DecodedGps {
        gps_index: f.gps_index,
        time: SourceTime::Usec(f.time_usec),
        fix_type: fix_type(f.fix_type),
        fix_type_raw: f.fix_type as u8,
        lat_rad: lat_deg.to_radians(),
        lon_rad: lon_deg.to_radians(),
        alt_msl_m,
        alt_ellipsoid_m,
        ground_speed_mps,
        course_rad,
        vel_ne_mps,
        vel_d_mps: None,
        hdop: unknown_if(f.eph, u16::MAX).map(|v| f64::from(v) * 0.01),
        vdop: unknown_if(f.epv, u16::MAX).map(|v| f64::from(v) * 0.01),
        h_acc_m: mm(f.h_acc),
        v_acc_m: mm(f.v_acc),
        s_acc_mps: mm(f.vel_acc),
        num_sats: unknown_if(f.satellites_visible, u8::MAX),
        yaw_rad,
    })
}

/// MAVLink `GPS_FIX_TYPE` → core [`GpsFixType`]. STATIC (a surveyed base
/// station) counts as 3-D, PPP as DGPS (better than plain 3-D, not RTK).
pub fn fix_type(t: MavFixType) -> GpsFixType {
    match t {
        MavFixType::GPS_FIX_TYPE_NO_GPS | MavFixType::GPS_FIX_TYPE_NO_FIX => GpsFixType::NoFix,
        MavFixType::GPS_FIX_TYPE_2D_FIX => GpsFixType::Fix2d,
        MavFixType::GPS_FIX_TYPE_3D_FIX | MavFixType::GPS_FIX_TYPE_STATIC => GpsFixType::Fix3d,
        MavFixType::GPS_FIX_TYPE_DGPS | MavFixType::GPS_FIX_TYPE_PPP => GpsFixType::Dgps,
        MavFixType::GPS_FIX_TYPE_RTK_FLOAT => GpsFixType::RtkFloat,
        MavFixType::GPS_FIX_TYPE_RTK_FIXED => GpsFixType::RtkFixed,
    }
}

fn unknown_if<T: PartialEq>(v: T, marker: T) -> Option<T> {
    if v == marker {
        None
    } else {
        Some(v)
    }
}

fn scaled_accel(mg: [i16; 3], counts: CountRounding) -> Vector3<f64> {
    Vector3::from(mg.map(|n| counts.value(n) * MILLI_G_MPS2))
}

fn scaled_gyro(mradps: [i16; 3], counts: CountRounding) -> Vector3<f64> {
    Vector3::from(mradps.map(|n| counts.value(n) * 1e-3))
}

fn cdeg_temperature(cdeg: i16) -> Option<f64> {
    (cdeg != 0).then(|| f64::from(cdeg) * 0.01)
}

fn checked(
    message: &'static str,
    field: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<f64, DecodeError> {
    if !value.is_finite() {
        Err(DecodeError::NonFinite {
            message,
            field,
            value,
        })
    } else if value < min || value > max {
        Err(DecodeError::OutOfRange {
            message,
            field,
            value,
            min,
            max,
        })
    } else {
        Ok(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode_frame, FrameParser};
    use mavlink::MavHeader;
    use proptest::prelude::*;

    /// Encodes `msg` with the mavlink crate, parses the bytes back with both
    /// the mavlink reader and our parser, checks they agree, returns it.
    fn over_the_wire(msg: &MavMessage) -> MavMessage {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 42,
        };
        let bytes = encode_frame(&header, msg);
        let mut reader = mavlink::MavlinkReader::new(&bytes[..]);
        let theirs = reader.read_message::<MavMessage>(mavlink::MavlinkVersion::V2);
        let mut parser = FrameParser::new();
        parser.push(&bytes);
        let ours = parser.next_message();
        match (theirs, ours) {
            (Ok((h1, m1)), Some((h2, m2))) => {
                assert_eq!(h1, header);
                assert_eq!(h2, header);
                // Compare re-encoded bytes: NaN != NaN under PartialEq.
                assert_eq!(encode_frame(&h1, &m1), encode_frame(&h2, &m2));
                assert_eq!(encode_frame(&h2, &m2), bytes);
                m2
            }
            (theirs, ours) => panic!("frame did not survive: {theirs:?} / {ours:?}"),
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn highres_imu_si_passthrough() {
        let msg = MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
            time_usec: 123_456_789,
            xacc: 0.25,
            yacc: -0.5,
            zacc: -9.81,
            xgyro: 0.01,
            ygyro: -0.02,
            zgyro: 1.5,
            temperature: 41.5,
            fields_updated: ACC_GYRO_FLAGS
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE,
            id: 1,
            ..apm::HIGHRES_IMU_DATA::DEFAULT
        });
        let wire = over_the_wire(&msg);
        let Some(Ok(Decoded::Imu(imu))) = decode(&wire, &DecodeOptions::default()) else {
            panic!("not decoded");
        };
        assert_eq!(imu.source, ImuSource::HighresImu);
        assert_eq!(imu.imu_index, 1);
        assert_eq!(imu.time, SourceTime::Usec(123_456_789));
        // f32 → f64: exact for these binary fractions, within f32 ulp otherwise.
        assert_eq!(
            imu.accel_mps2,
            Vector3::new(0.25, -0.5, f64::from(-9.81f32))
        );
        assert!(close(imu.gyro_radps.x, 0.01, 1e-9));
        assert!(close(imu.gyro_radps.y, -0.02, 1e-9));
        assert_eq!(imu.gyro_radps.z, 1.5);
        assert_eq!(imu.temperature_c, Some(41.5));
        let s = imu.to_sample(7);
        assert_eq!(s.t_us, 7);
        assert!(s.is_finite());
    }

    #[test]
    fn highres_imu_uses_only_flagged_fields() {
        let base = apm::HIGHRES_IMU_DATA {
            temperature: 30.0,
            fields_updated: ACC_GYRO_FLAGS,
            ..apm::HIGHRES_IMU_DATA::DEFAULT
        };
        // Temperature not flagged → None, even though the field holds 30.
        let imu = decode_highres_imu(&base).expect("decodes");
        assert_eq!(imu.temperature_c, None);
        // Gyro z not flagged → stale → rejected.
        let stale = apm::HIGHRES_IMU_DATA {
            fields_updated: ACC_GYRO_FLAGS
                .difference(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO),
            ..base.clone()
        };
        assert_eq!(
            decode_highres_imu(&stale),
            Err(DecodeError::NotUpdated {
                fields_updated: 0x1F
            })
        );
        // Only mag/baro updated.
        let baro_only = apm::HIGHRES_IMU_DATA {
            fields_updated: HighresImuUpdatedFlags::from_bits_retain(0x1E00),
            ..base
        };
        assert_eq!(
            decode_highres_imu(&baro_only).map_err(|e| e.reason()),
            Err(RejectReason::NotUpdated)
        );
    }

    #[test]
    fn highres_imu_rejects_non_finite_and_absurd() {
        let ok = apm::HIGHRES_IMU_DATA {
            fields_updated: ACC_GYRO_FLAGS,
            ..apm::HIGHRES_IMU_DATA::DEFAULT
        };
        let nan = apm::HIGHRES_IMU_DATA {
            ygyro: f32::NAN,
            ..ok.clone()
        };
        assert!(matches!(
            decode_highres_imu(&nan),
            Err(DecodeError::NonFinite { field: "ygyro", .. })
        ));
        let inf = apm::HIGHRES_IMU_DATA {
            zacc: f32::NEG_INFINITY,
            ..ok.clone()
        };
        assert!(matches!(
            decode_highres_imu(&inf),
            Err(DecodeError::NonFinite { field: "zacc", .. })
        ));
        let huge = apm::HIGHRES_IMU_DATA {
            xgyro: 1e30,
            ..ok.clone()
        };
        assert!(matches!(
            decode_highres_imu(&huge),
            Err(DecodeError::OutOfRange { field: "xgyro", .. })
        ));
        let hot = apm::HIGHRES_IMU_DATA {
            temperature: f32::NAN,
            fields_updated: ACC_GYRO_FLAGS
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE,
            ..ok
        };
        assert!(matches!(
            decode_highres_imu(&hot),
            Err(DecodeError::NonFinite {
                field: "temperature",
                ..
            })
        ));
        // NaN survives the wire bit-exactly and is still rejected after it.
        let wire = over_the_wire(&MavMessage::HIGHRES_IMU(nan));
        assert!(matches!(
            decode(&wire, &DecodeOptions::default()),
            Some(Err(DecodeError::NonFinite { .. }))
        ));
    }

    #[test]
    fn scaled_imus_hand_computed() {
        // 1000 mG = 9.80665 m/s²; -981 mG = -9.62032... m/s²; 17 mrad/s = 0.017 rad/s.
        let m = apm::SCALED_IMU2_DATA {
            time_boot_ms: 60_000,
            xacc: 1000,
            yacc: -981,
            zacc: 0,
            xgyro: 17,
            ygyro: -32768,
            zgyro: 32767,
            temperature: 4523,
            ..apm::SCALED_IMU2_DATA::DEFAULT
        };
        let wire = over_the_wire(&MavMessage::SCALED_IMU2(m));
        let Some(Ok(Decoded::Imu(imu))) = decode(&wire, &DecodeOptions::default()) else {
            panic!("not decoded");
        };
        assert_eq!(imu.source, ImuSource::ScaledImu2);
        assert_eq!(imu.imu_index, 1);
        assert_eq!(imu.time, SourceTime::BootMs(60_000));
        assert_eq!(imu.time.as_us(), 60_000_000);
        assert!(close(imu.accel_mps2.x, 9.80665, 1e-12));
        assert!(close(imu.accel_mps2.y, -9.620_323_65, 1e-9));
        assert_eq!(imu.accel_mps2.z, 0.0);
        assert!(close(imu.gyro_radps.x, 0.017, 1e-12));
        assert!(close(imu.gyro_radps.y, -32.768, 1e-12));
        assert!(close(imu.gyro_radps.z, 32.767, 1e-12));
        assert!(imu.temperature_c.is_some_and(|t| close(t, 45.23, 1e-12)));

        // Temperature 0 = "not reported"; SCALED_IMU is IMU 0, SCALED_IMU3 IMU 2.
        let m0 = decode_scaled_imu(
            &apm::SCALED_IMU_DATA {
                temperature: 0,
                ..apm::SCALED_IMU_DATA::DEFAULT
            },
            CountRounding::Nearest,
        )
        .expect("decodes");
        assert_eq!((m0.imu_index, m0.temperature_c), (0, None));
        let m3 = decode_scaled_imu3(
            &apm::SCALED_IMU3_DATA {
                temperature: 1, // 0.01 °C: how "0 °C" must be sent
                ..apm::SCALED_IMU3_DATA::DEFAULT
            },
            CountRounding::Nearest,
        )
        .expect("decodes");
        assert_eq!(m3.imu_index, 2);
        assert!(m3.temperature_c.is_some_and(|t| close(t, 0.01, 1e-15)));
    }

    /// GIVEN values spread over ±40 counts, encoded as ArduPilot does
    /// (truncated toward zero) WHEN decoded as counts THEN they are half a
    /// count too close to zero on average, with the sign of the value; read
    /// as truncated THEN only the values inside (−1, 1) count, read as 0,
    /// keep an error of their side (1/40 of them, ∓0.5: ∓0.0125 on
    /// average), the mean over both sides is zero within its Monte Carlo
    /// spread, and no value is more than a count off.
    #[test]
    fn truncated_counts_decode_to_the_middle_of_their_interval() {
        use crate::autopilot::Quantise;
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut as_count, mut as_truncated, mut worst) = ([0.0f64; 2], [0.0f64; 2], 0.0f64);
        let n = 200_000;
        for _ in 0..n {
            let v = 80.0 * uniform() - 40.0;
            let c = Quantise::TowardZero.to_i16(v);
            let side = usize::from(v < 0.0);
            as_count[side] += CountRounding::Nearest.value(c) - v;
            let e = CountRounding::TowardZero.value(c) - v;
            as_truncated[side] += e;
            worst = worst.max(e.abs());
        }
        let m = |s: [f64; 2]| s.map(|x| x / (0.5 * n as f64));
        println!(
            "mean error, positive / negative values: as counts {:?}, as truncated {:?}",
            m(as_count),
            m(as_truncated)
        );
        // As counts: −0.5 for positive values, +0.5 for negative ones.
        assert!((m(as_count)[0] + 0.5).abs() < 0.01 && (m(as_count)[1] - 0.5).abs() < 0.01);
        // A uniform error's mean over 100 000 draws: σ 0.29 / √1e5 ≈ 1e-3.
        let t = m(as_truncated);
        assert!(
            (t[0] + 0.0125).abs() < 0.005 && (t[1] - 0.0125).abs() < 0.005,
            "{t:?}"
        );
        assert!((t[0] + t[1]).abs() < 0.005, "{t:?}");
        assert!(worst <= 1.0);
        // Both stacks truncate; a stack not known is taken at its word.
        for (ap, want) in [
            (
                MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                CountRounding::TowardZero,
            ),
            (MavAutopilot::MAV_AUTOPILOT_PX4, CountRounding::TowardZero),
            (MavAutopilot::MAV_AUTOPILOT_GENERIC, CountRounding::Nearest),
        ] {
            assert_eq!(DecodeOptions::for_autopilot(ap).counts, want);
        }
        // And through a frame: SCALED_IMU2 17 mrad/s from ArduPilot is
        // 17.5 mrad/s, −981 mG is −981.5 mG, 0 stays 0.
        let wire = over_the_wire(&MavMessage::SCALED_IMU2(apm::SCALED_IMU2_DATA {
            xgyro: 17,
            yacc: -981,
            ..apm::SCALED_IMU2_DATA::DEFAULT
        }));
        let opts = DecodeOptions::for_autopilot(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        let Some(Ok(Decoded::Imu(imu))) = decode(&wire, &opts) else {
            panic!("not decoded");
        };
        assert!(close(imu.gyro_radps.x, 0.0175, 1e-15));
        assert!(close(imu.accel_mps2.y, -981.5 * MILLI_G_MPS2, 1e-12));
        assert_eq!((imu.gyro_radps.y, imu.accel_mps2.x), (0.0, 0.0));
    }

    #[test]
    fn raw_imu_only_with_ardupilot_scaling() {
        let m = apm::RAW_IMU_DATA {
            time_usec: 5_000_000,
            xacc: -12,
            yacc: 3,
            zacc: -1001,
            xgyro: -5,
            ygyro: 0,
            zgyro: 250,
            id: 0,
            temperature: -1050,
            ..apm::RAW_IMU_DATA::DEFAULT
        };
        let wire = over_the_wire(&MavMessage::RAW_IMU(m));
        assert_eq!(
            decode(&wire, &DecodeOptions::default()),
            Some(Err(DecodeError::RawImuScalingUnknown))
        );
        let ap = DecodeOptions {
            raw_imu: RawImuScaling::for_autopilot(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA),
            counts: CountRounding::Nearest,
        };
        assert_eq!(ap.raw_imu, RawImuScaling::ArduPilot);
        assert_eq!(
            RawImuScaling::for_autopilot(MavAutopilot::MAV_AUTOPILOT_PX4),
            RawImuScaling::Unknown
        );
        let Some(Ok(Decoded::Imu(imu))) = decode(&wire, &ap) else {
            panic!("not decoded");
        };
        assert_eq!(imu.source, ImuSource::RawImu);
        assert_eq!(imu.time, SourceTime::Usec(5_000_000));
        assert!(close(imu.accel_mps2.x, -0.117_679_8, 1e-12));
        assert!(close(imu.accel_mps2.z, -9.816_456_65, 1e-9));
        assert!(close(imu.gyro_radps.z, 0.25, 1e-15));
        assert!(imu.temperature_c.is_some_and(|t| close(t, -10.5, 1e-12)));
    }

    fn gps_raw_int() -> apm::GPS_RAW_INT_DATA {
        apm::GPS_RAW_INT_DATA {
            time_usec: 1_234_000,
            fix_type: MavFixType::GPS_FIX_TYPE_3D_FIX,
            lat: 473_977_420, // 47.3977420°
            lon: 85_455_940,  // 8.5455940°
            alt: 488_123,     // 488.123 m MSL
            eph: 121,         // HDOP 1.21
            epv: u16::MAX,    // VDOP unknown
            vel: 1000,        // 10 m/s
            cog: 9000,        // due east
            satellites_visible: 14,
            alt_ellipsoid: 535_456, // 535.456 m
            h_acc: 1500,            // 1.5 m
            v_acc: 0,               // unknown
            vel_acc: 250,           // 0.25 m/s
            hdg_acc: 0,
            yaw: 36000, // north
        }
    }

    #[test]
    fn gps_raw_int_hand_computed() {
        let wire = over_the_wire(&MavMessage::GPS_RAW_INT(gps_raw_int()));
        let Some(Ok(Decoded::Gps(g))) = decode(&wire, &DecodeOptions::default()) else {
            panic!("not decoded");
        };
        assert_eq!(g.gps_index, 0);
        assert_eq!(g.time, SourceTime::Usec(1_234_000));
        assert_eq!(g.fix_type, GpsFixType::Fix3d);
        assert_eq!(g.fix_type_raw, 3);
        assert!(close(g.lat_rad, 47.397_742_f64.to_radians(), 1e-15));
        assert!(close(g.lon_rad, 8.545_594_f64.to_radians(), 1e-15));
        assert!(close(g.alt_msl_m, 488.123, 1e-9));
        assert!(g.alt_ellipsoid_m.is_some_and(|h| close(h, 535.456, 1e-9)));
        assert!(g.hdop.is_some_and(|d| close(d, 1.21, 1e-12)));
        assert_eq!(g.vdop, None);
        assert!(g.h_acc_m.is_some_and(|a| close(a, 1.5, 1e-12)));
        assert_eq!(g.v_acc_m, None);
        assert!(g.s_acc_mps.is_some_and(|a| close(a, 0.25, 1e-12)));
        assert_eq!(g.num_sats, Some(14));
        assert_eq!(g.yaw_rad, Some(0.0));
        let v = g.vel_ne_mps.expect("velocity known");
        assert!(close(v.x, 0.0, 1e-12) && close(v.y, 10.0, 1e-12));
        assert!(!g.has_vertical_velocity());

        // Default options: MSL height + N = 0; v_acc from nothing → fallback
        // (VDOP unknown); h_acc reported.
        let s = g
            .to_sample(99, &GpsSampleOptions::default())
            .expect("sample");
        assert_eq!(s.t_us, 99);
        assert!(close(s.position.h_m, 488.123, 1e-9));
        assert!(close(s.h_acc_m, 1.5, 1e-12));
        assert_eq!(s.v_acc_m, GpsSampleOptions::default().fallback_v_acc_m);
        assert_eq!(s.vel_ned_mps.z, 0.0);
        assert_eq!(s.num_sats, 14);
        let ell = GpsSampleOptions {
            height: HeightSource::Ellipsoid,
            ..GpsSampleOptions::default()
        };
        let s = g.to_sample(99, &ell).expect("sample");
        assert!(close(s.position.h_m, 535.456, 1e-9));
    }

    #[test]
    fn gps_unknown_markers_and_missing_extensions() {
        let m = apm::GPS_RAW_INT_DATA {
            eph: u16::MAX,
            vel: u16::MAX,
            cog: 4500,
            satellites_visible: u8::MAX,
            alt_ellipsoid: 0,
            h_acc: 0,
            v_acc: 0,
            vel_acc: 0,
            yaw: 0,
            fix_type: MavFixType::GPS_FIX_TYPE_NO_FIX,
            ..gps_raw_int()
        };
        let g = decode_gps_raw_int(&m).expect("decodes");
        assert_eq!(g.fix_type, GpsFixType::NoFix);
        assert_eq!(
            (g.hdop, g.ground_speed_mps, g.vel_ne_mps, g.num_sats),
            (None, None, None, None)
        );
        assert!(g.course_rad.is_some());
        assert_eq!(
            (g.alt_ellipsoid_m, g.h_acc_m, g.v_acc_m, g.s_acc_mps),
            (None, None, None, None)
        );
        assert_eq!(g.yaw_rad, None);
        assert_eq!(
            g.to_sample(0, &GpsSampleOptions::default())
                .map_err(|e| e.reason()),
            Err(RejectReason::Missing)
        );
        // h_acc from HDOP × UERE when not reported.
        let g = decode_gps_raw_int(&apm::GPS_RAW_INT_DATA {
            h_acc: 0,
            ..gps_raw_int()
        })
        .expect("decodes");
        let s = g
            .to_sample(0, &GpsSampleOptions::default())
            .expect("sample");
        assert!(close(s.h_acc_m, 1.21 * 5.0, 1e-12));
        let no_ell = GpsSampleOptions {
            height: HeightSource::Ellipsoid,
            ..GpsSampleOptions::default()
        };
        assert!(decode_gps_raw_int(&m)
            .map(|g| g.to_sample(0, &no_ell))
            .is_ok_and(|r| r.is_err()));
    }

    #[test]
    fn gps_rejects_out_of_range() {
        let bad = |m: apm::GPS_RAW_INT_DATA| decode_gps_raw_int(&m).map_err(|e| e.reason());
        let g = gps_raw_int();
        assert_eq!(
            bad(apm::GPS_RAW_INT_DATA {
                lat: 900_000_001,
                ..g.clone()
            }),
            Err(RejectReason::OutOfRange)
        );
        assert_eq!(
            bad(apm::GPS_RAW_INT_DATA {
                lon: i32::MIN,
                ..g.clone()
            }),
            Err(RejectReason::OutOfRange)
        );
        assert_eq!(
            bad(apm::GPS_RAW_INT_DATA {
                alt: i32::MAX,
                ..g.clone()
            }),
            Err(RejectReason::OutOfRange)
        );
        assert_eq!(
            bad(apm::GPS_RAW_INT_DATA {
                cog: 36001,
                ..g.clone()
            }),
            Err(RejectReason::OutOfRange)
        );
        assert_eq!(
            bad(apm::GPS_RAW_INT_DATA {
                yaw: 40000,
                ..g.clone()
            }),
            Err(RejectReason::OutOfRange)
        );
        assert!(bad(apm::GPS_RAW_INT_DATA {
            lat: -900_000_000,
            lon: 1_800_000_000,
            cog: 36000,
            yaw: u16::MAX,
            ..g
        })
        .is_ok());
    }

    #[test]
    fn gps2_raw_is_receiver_1() {
        let m = apm::GPS2_RAW_DATA {
            time_usec: 10,
            fix_type: MavFixType::GPS_FIX_TYPE_RTK_FIXED,
            lat: -337_000_000,
            lon: 1_511_000_000,
            alt: -5_000,
            eph: 70,
            epv: 110,
            vel: 500,
            cog: 18000, // south
            satellites_visible: 20,
            ..apm::GPS2_RAW_DATA::DEFAULT
        };
        let wire = over_the_wire(&MavMessage::GPS2_RAW(m));
        let Some(Ok(Decoded::Gps(g))) = decode(&wire, &DecodeOptions::default()) else {
            panic!("not decoded");
        };
        assert_eq!(g.gps_index, 1);
        assert_eq!(g.fix_type, GpsFixType::RtkFixed);
        assert!(close(g.alt_msl_m, -5.0, 1e-12));
        let v = g.vel_ne_mps.expect("velocity");
        assert!(close(v.x, -5.0, 1e-12) && close(v.y, 0.0, 1e-12));
        // VDOP known → v_acc = VDOP × UERE.
        let s = g
            .to_sample(0, &GpsSampleOptions::default())
            .expect("sample");
        assert!(close(s.v_acc_m, 1.10 * 5.0, 1e-12));
    }

    #[test]
    fn fix_type_mapping() {
        use MavFixType::*;
        let all = [
            (GPS_FIX_TYPE_NO_GPS, GpsFixType::NoFix),
            (GPS_FIX_TYPE_NO_FIX, GpsFixType::NoFix),
            (GPS_FIX_TYPE_2D_FIX, GpsFixType::Fix2d),
            (GPS_FIX_TYPE_3D_FIX, GpsFixType::Fix3d),
            (GPS_FIX_TYPE_DGPS, GpsFixType::Dgps),
            (GPS_FIX_TYPE_RTK_FLOAT, GpsFixType::RtkFloat),
            (GPS_FIX_TYPE_RTK_FIXED, GpsFixType::RtkFixed),
            (GPS_FIX_TYPE_STATIC, GpsFixType::Fix3d),
            (GPS_FIX_TYPE_PPP, GpsFixType::Dgps),
        ];
        for (m, c) in all {
            assert_eq!(fix_type(m), c, "{m:?}");
        }
    }

    #[test]
    fn other_messages_are_not_sensor_messages() {
        let hb = crate::outbound::heartbeat(apm::MavState::MAV_STATE_ACTIVE);
        let out = decode(&hb, &DecodeOptions::default());
        assert_eq!(out, None);
        let mut stats = DecodeStats::default();
        stats.record(&out);
        stats.record(&Some(Err(DecodeError::RawImuScalingUnknown)));
        assert_eq!((stats.not_sensor, stats.raw_imu_scaling_unknown), (1, 1));
    }

    #[test]
    fn source_time_epoch_heuristic() {
        assert!(!SourceTime::Usec(3_600_000_000).is_unix_epoch());
        assert!(SourceTime::Usec(1_765_000_000_000_000).is_unix_epoch());
        assert!(!SourceTime::BootMs(u32::MAX).is_unix_epoch());
        assert_eq!(SourceTime::BootMs(u32::MAX).as_us(), 4_294_967_295_000);
    }

    fn any_fix() -> impl Strategy<Value = MavFixType> {
        (0u8..=8).prop_map(|v| match v {
            0 => MavFixType::GPS_FIX_TYPE_NO_GPS,
            1 => MavFixType::GPS_FIX_TYPE_NO_FIX,
            2 => MavFixType::GPS_FIX_TYPE_2D_FIX,
            3 => MavFixType::GPS_FIX_TYPE_3D_FIX,
            4 => MavFixType::GPS_FIX_TYPE_DGPS,
            5 => MavFixType::GPS_FIX_TYPE_RTK_FLOAT,
            6 => MavFixType::GPS_FIX_TYPE_RTK_FIXED,
            7 => MavFixType::GPS_FIX_TYPE_STATIC,
            _ => MavFixType::GPS_FIX_TYPE_PPP,
        })
    }

    proptest! {
        /// Any bit pattern in the float fields: either a finite, in-range
        /// sample or a typed error; never a panic, never a NaN sample.
        #[test]
        fn highres_any_bits(bits in proptest::array::uniform7(any::<u32>()), flags in any::<u16>()) {
            let f = |i: usize| f32::from_bits(bits[i]);
            let m = apm::HIGHRES_IMU_DATA {
                xacc: f(0), yacc: f(1), zacc: f(2), xgyro: f(3), ygyro: f(4), zgyro: f(5),
                temperature: f(6),
                fields_updated: HighresImuUpdatedFlags::from_bits_retain(flags),
                ..apm::HIGHRES_IMU_DATA::DEFAULT
            };
            match decode_highres_imu(&m) {
                Ok(imu) => {
                    prop_assert!(imu.to_sample(0).is_finite());
                    prop_assert!(imu.gyro_radps.amax() <= MAX_GYRO_RADPS);
                    prop_assert!(imu.accel_mps2.amax() <= MAX_ACCEL_MPS2);
                    prop_assert_eq!(f64::from(m.xacc), imu.accel_mps2.x);
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
        }

        /// SCALED_IMU decoding is exactly the documented linear scaling.
        #[test]
        fn scaled_imu_is_linear(acc in proptest::array::uniform3(any::<i16>()),
                                gyro in proptest::array::uniform3(any::<i16>()),
                                t in any::<i16>(), ms in any::<u32>()) {
            let m = apm::SCALED_IMU_DATA {
                time_boot_ms: ms,
                xacc: acc[0], yacc: acc[1], zacc: acc[2],
                xgyro: gyro[0], ygyro: gyro[1], zgyro: gyro[2],
                temperature: t,
                ..apm::SCALED_IMU_DATA::DEFAULT
            };
            let imu = decode_scaled_imu(&m, CountRounding::Nearest).map_err(|e| TestCaseError::fail(e.to_string()))?;
            for i in 0..3 {
                prop_assert_eq!(imu.accel_mps2[i], f64::from(acc[i]) * 9.80665e-3);
                prop_assert_eq!(imu.gyro_radps[i], f64::from(gyro[i]) * 1e-3);
            }
            prop_assert_eq!(imu.temperature_c.is_none(), t == 0);
            prop_assert_eq!(imu.time.as_us(), u64::from(ms) * 1000);
        }

        /// Any GPS_RAW_INT field values: a finite decode or a typed error.
        #[test]
        fn gps_any_values(lat in any::<i32>(), lon in any::<i32>(), alt in any::<i32>(),
                          eph in any::<u16>(), vel in any::<u16>(), cog in any::<u16>(),
                          yaw in any::<u16>(), h_acc in any::<u32>(), alt_ell in any::<i32>(),
                          fix in any_fix()) {
            let m = apm::GPS_RAW_INT_DATA {
                lat, lon, alt, eph, vel, cog, yaw, h_acc, alt_ellipsoid: alt_ell, fix_type: fix,
                ..gps_raw_int()
            };
            if let Ok(g) = decode_gps_raw_int(&m) {
                prop_assert!(g.lat_rad.abs() <= std::f64::consts::FRAC_PI_2);
                prop_assert!(g.lon_rad.abs() <= std::f64::consts::PI);
                if let Ok(s) = g.to_sample(1, &GpsSampleOptions::default()) {
                    prop_assert!(s.is_finite());
                    let speed = s.vel_ned_mps.xy().norm();
                    prop_assert!((speed - f64::from(vel) * 0.01).abs() < 1e-9);
                }
            }
        }
    }
}
