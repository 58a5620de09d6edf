//! The autopilot's side of a link: builders for what PX4 and ArduPilot send
//! to a companion computer, and decoders for the requests an autopilot
//! receives from it (commands, stream requests, TIMESYNC).
//!
//! The simulator uses these to emulate an autopilot; tests use them to play
//! one. Every sensor builder inverts the matching decoder in
//! [`crate::decode`] (checked by round-trip tests below):
//!
//! | builder | message | units on the wire |
//! |---|---|---|
//! | [`highres_imu`] | HIGHRES_IMU (105) | `time_usec` µs since boot, rad/s, m/s², °C, hPa, m (f32) |
//! | [`raw_imu`] | RAW_IMU (27) | `time_usec` µs, mG, mrad/s, cdegC (i16), ArduPilot's scaling |
//! | [`scaled_imu`], [`scaled_imu2`] | SCALED_IMU / SCALED_IMU2 (26 / 116) | `time_boot_ms` ms, mG, mrad/s, cdegC |
//! | [`gps_raw_int`] | GPS_RAW_INT (24) | degE7, mm, DOP × 100, cm/s, cdeg, mm, mm/s |
//! | [`attitude`] | ATTITUDE (30) | ms, rad, rad/s |
//! | [`system_time`] | SYSTEM_TIME (2) | µs since the Unix epoch, ms since boot |
//! | [`simstate`] | SIMSTATE (164, ardupilotmega) | rad, m/s², rad/s, degE7 |
//! | [`ekf_status_report`] | EKF_STATUS_REPORT (193, ardupilotmega) | test ratios (unitless) |
//! | [`command_ack`], [`timesync`] | COMMAND_ACK (77), TIMESYNC (111) | |
//!
//! **Integer quantisation.** ArduPilot fills the i16 fields of RAW_IMU and
//! SCALED_IMU* by C's implicit float → int16 conversion
//! (`accel.x * 1000.0f / GRAVITY_MSS` passed to an `int16_t` parameter),
//! i.e. truncation toward zero: every value is pulled up to one count
//! toward zero (half a count on average: 0.5 mrad/s ≈ 0.029 °/s on a turning
//! gyro axis). [`Quantise::TowardZero`] reproduces that, [`Quantise::Nearest`]
//! rounds. Both invert the decoders exactly: a value that decodes from the
//! integer `n` encodes back to `n`.

// REQUEST_DATA_STREAM and MAV_DATA_STREAM are deprecated in common.xml
// (superseded by SET_MESSAGE_INTERVAL), but they are how ArduPilot's stream
// groups are asked for, and ArduPilot still answers them.
#![allow(deprecated)]

use mavins_core::sample::{GpsFixType, ImuSample};
use mavlink::dialects::ardupilotmega::{
    self as apm, EkfStatusFlags, GpsFixType as MavFixType, HighresImuUpdatedFlags, MavAutopilot,
    MavCmd, MavDataStream, MavMessage, MavModeFlag, MavResult, MavState, MavType,
};
use nalgebra::{Vector2, Vector3};

use crate::decode::MILLI_G_MPS2;
use crate::outbound::{MessageInterval, MAVLINK_VERSION_FIELD};

/// `MAV_COMP_ID_AUTOPILOT1`: the component id an autopilot sends from.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// Which flight stack an emulated autopilot claims to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stack {
    /// PX4 (`MAV_AUTOPILOT_PX4`, 12).
    Px4,
    /// ArduPilot (`MAV_AUTOPILOT_ARDUPILOTMEGA`, 3).
    ArduPilot,
}

/// The airframe class announced in HEARTBEAT's `type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Airframe {
    /// `MAV_TYPE_QUADROTOR` (2).
    Multirotor,
    /// `MAV_TYPE_FIXED_WING` (1).
    FixedWing,
    /// `MAV_TYPE_GROUND_ROVER` (10).
    Rover,
}

impl Airframe {
    /// The MAVLink vehicle type.
    pub fn mav_type(self) -> MavType {
        match self {
            Airframe::Multirotor => MavType::MAV_TYPE_QUADROTOR,
            Airframe::FixedWing => MavType::MAV_TYPE_FIXED_WING,
            Airframe::Rover => MavType::MAV_TYPE_GROUND_ROVER,
        }
    }
}

// The mode numbers are defined in `crate::modes`; re-exported here beside
// the heartbeat builder whose `custom_mode` they fill.
pub use crate::modes::{
    ardupilot_auto_mode, px4_custom_mode, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION,
};

/// HEARTBEAT of an armed autopilot flying a mission: `autopilot` from
/// `stack`, `type` from `airframe`, `base_mode` = custom mode enabled,
/// stabilise, guided, auto and (if `armed`) safety armed, the given
/// `custom_mode` (see [`px4_custom_mode`], [`ardupilot_auto_mode`]),
/// `system_status` ACTIVE. Autopilots send it at 1 Hz.
pub fn autopilot_heartbeat(
    stack: Stack,
    airframe: Airframe,
    custom_mode: u32,
    armed: bool,
) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode,
        mavtype: airframe.mav_type(),
        autopilot: match stack {
            Stack::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            Stack::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        },
        base_mode,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: MAVLINK_VERSION_FIELD,
    })
}

/// Barometer fields of a HIGHRES_IMU that carries a new barometer sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighresBaro {
    /// Absolute pressure, hPa (= mbar).
    pub abs_pressure_hpa: f64,
    /// Pressure altitude, m.
    pub pressure_alt_m: f64,
    /// Barometer temperature, °C.
    pub temperature_c: f64,
}

/// `fields_updated` bits of the six accelerometer and gyro fields (0x003F).
pub const HIGHRES_ACC_GYRO: HighresImuUpdatedFlags =
    HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC)
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC)
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO)
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO)
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO);

/// `fields_updated` bits of a barometer update: abs_pressure, pressure_alt,
/// temperature (0x1A00).
pub const HIGHRES_BARO: HighresImuUpdatedFlags =
    HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ABS_PRESSURE
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_PRESSURE_ALT)
        .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_TEMPERATURE);

/// HIGHRES_IMU as PX4 sends it: `time_usec` = the sample's time, µs since
/// the autopilot booted; gyro (rad/s) and accelerometer (m/s², body FRD) of
/// `imu` as f32 with bits 0–5 of `fields_updated` set; when `baro` is given
/// (a new barometer sample since the last message), abs_pressure,
/// pressure_alt and temperature with bits 9, 11 and 12. PX4 fills
/// `temperature` from the barometer (`air_data.baro_temp_celcius`), not the
/// IMU, so `imu.temperature_c` is not used. No magnetometer, no
/// differential pressure (bits 6–8 and 10 clear). IMU `id` 0.
pub fn highres_imu(time_usec: u64, imu: &ImuSample, baro: Option<&HighresBaro>) -> MavMessage {
    let g = imu.gyro_radps.map(|v| v as f32);
    let a = imu.accel_mps2.map(|v| v as f32);
    let mut m = apm::HIGHRES_IMU_DATA {
        time_usec,
        xacc: a.x,
        yacc: a.y,
        zacc: a.z,
        xgyro: g.x,
        ygyro: g.y,
        zgyro: g.z,
        fields_updated: HIGHRES_ACC_GYRO,
        id: 0,
        ..apm::HIGHRES_IMU_DATA::DEFAULT
    };
    if let Some(b) = baro {
        m.abs_pressure = b.abs_pressure_hpa as f32;
        m.pressure_alt = b.pressure_alt_m as f32;
        m.temperature = b.temperature_c as f32;
        m.fields_updated |= HIGHRES_BARO;
    }
    MavMessage::HIGHRES_IMU(m)
}

/// How a float is turned into a message's integer count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Quantise {
    /// Round to the nearest count (error ±0.5 count).
    #[default]
    Nearest,
    /// Truncate toward zero, as ArduPilot's C float → int16 conversion does
    /// (error up to one count, biased toward zero).
    TowardZero,
}

impl Quantise {
    /// `value` (in counts) as an i16, saturating at the i16 range. A value
    /// within 1e-6 count of an integer is that integer in both modes, so that
    /// decoded integers encode back exactly.
    pub fn to_i16(self, counts: f64) -> i16 {
        if !counts.is_finite() {
            return if counts > 0.0 {
                i16::MAX
            } else if counts < 0.0 {
                i16::MIN
            } else {
                0
            };
        }
        let nearest = counts.round();
        let q = if (counts - nearest).abs() < 1e-6 {
            nearest
        } else {
            match self {
                Quantise::Nearest => nearest,
                Quantise::TowardZero => counts.trunc(),
            }
        };
        // `as` saturates at the i16 range.
        q as i16
    }
}

/// Accelerometer m/s² → mG counts (`× 1000 / 9.80665`).
fn accel_counts(q: Quantise, a: &Vector3<f64>) -> [i16; 3] {
    [
        q.to_i16(a.x / MILLI_G_MPS2),
        q.to_i16(a.y / MILLI_G_MPS2),
        q.to_i16(a.z / MILLI_G_MPS2),
    ]
}

/// Gyro rad/s → mrad/s counts.
fn gyro_counts(q: Quantise, g: &Vector3<f64>) -> [i16; 3] {
    [
        q.to_i16(g.x * 1e3),
        q.to_i16(g.y * 1e3),
        q.to_i16(g.z * 1e3),
    ]
}

/// Temperature °C → cdegC (0 when unknown: the decoders read 0 as "not
/// reported", so a true 0.00 °C reads as unknown, as from ArduPilot).
fn temperature_counts(q: Quantise, t: Option<f64>) -> i16 {
    t.map_or(0, |c| q.to_i16(c * 100.0))
}

/// RAW_IMU as ArduPilot fills it (IMU 0, `id` 0): `time_usec` = send time,
/// µs since boot; accel mG (`a × 1000 / 9.80665`), gyro mrad/s, magnetometer
/// 0, temperature cdegC (0 = unknown); counts by `q`. Inverse of
/// [`crate::decode::decode_raw_imu`] with `RawImuScaling::ArduPilot`.
pub fn raw_imu(time_usec: u64, imu: &ImuSample, q: Quantise) -> MavMessage {
    let [xacc, yacc, zacc] = accel_counts(q, &imu.accel_mps2);
    let [xgyro, ygyro, zgyro] = gyro_counts(q, &imu.gyro_radps);
    MavMessage::RAW_IMU(apm::RAW_IMU_DATA {
        time_usec,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag: 0,
        ymag: 0,
        zmag: 0,
        id: 0,
        temperature: temperature_counts(q, imu.temperature_c),
    })
}

/// SCALED_IMU (IMU 0): `time_boot_ms` = send time, ms since boot; scalings
/// as [`raw_imu`]. Inverse of [`crate::decode::decode_scaled_imu`].
pub fn scaled_imu(time_boot_ms: u32, imu: &ImuSample, q: Quantise) -> MavMessage {
    let [xacc, yacc, zacc] = accel_counts(q, &imu.accel_mps2);
    let [xgyro, ygyro, zgyro] = gyro_counts(q, &imu.gyro_radps);
    MavMessage::SCALED_IMU(apm::SCALED_IMU_DATA {
        time_boot_ms,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag: 0,
        ymag: 0,
        zmag: 0,
        temperature: temperature_counts(q, imu.temperature_c),
    })
}

/// SCALED_IMU2 (IMU 1): as [`scaled_imu`]. Inverse of
/// [`crate::decode::decode_scaled_imu2`].
pub fn scaled_imu2(time_boot_ms: u32, imu: &ImuSample, q: Quantise) -> MavMessage {
    let [xacc, yacc, zacc] = accel_counts(q, &imu.accel_mps2);
    let [xgyro, ygyro, zgyro] = gyro_counts(q, &imu.gyro_radps);
    MavMessage::SCALED_IMU2(apm::SCALED_IMU2_DATA {
        time_boot_ms,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag: 0,
        ymag: 0,
        zmag: 0,
        temperature: temperature_counts(q, imu.temperature_c),
    })
}

/// One GPS solution as GPS_RAW_INT carries it, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsRawFix {
    /// The message's `time_usec`, µs since boot (PX4: the driver's publish
    /// time; ArduPilot: `last_fix_time_ms × 1000`).
    pub time_usec: u64,
    /// Fix quality.
    pub fix_type: GpsFixType,
    /// Latitude, rad (WGS-84).
    pub lat_rad: f64,
    /// Longitude, rad (WGS-84).
    pub lon_rad: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Height above the WGS-84 ellipsoid, m.
    pub alt_ellipsoid_m: f64,
    /// Horizontal velocity (north, east), m/s.
    pub vel_ne_mps: Vector2<f64>,
    /// HDOP (unitless).
    pub hdop: f64,
    /// VDOP (unitless).
    pub vdop: f64,
    /// Horizontal position accuracy (1σ), m.
    pub h_acc_m: f64,
    /// Vertical position accuracy (1σ), m.
    pub v_acc_m: f64,
    /// Speed accuracy (1σ), m/s.
    pub s_acc_mps: f64,
    /// Satellites visible.
    pub satellites: u8,
}

/// Core fix type → MAVLink `GPS_FIX_TYPE`.
pub fn mav_fix_type(fix: GpsFixType) -> MavFixType {
    match fix {
        GpsFixType::NoFix => MavFixType::GPS_FIX_TYPE_NO_FIX,
        GpsFixType::Fix2d => MavFixType::GPS_FIX_TYPE_2D_FIX,
        GpsFixType::Fix3d => MavFixType::GPS_FIX_TYPE_3D_FIX,
        GpsFixType::Dgps => MavFixType::GPS_FIX_TYPE_DGPS,
        GpsFixType::RtkFloat => MavFixType::GPS_FIX_TYPE_RTK_FLOAT,
        GpsFixType::RtkFixed => MavFixType::GPS_FIX_TYPE_RTK_FIXED,
    }
}

fn round_i32(v: f64) -> i32 {
    // `as` saturates; NaN → 0.
    v.round() as i32
}

/// A known (non-marker) u16: rounded, at most 65534 (65535 means unknown).
fn known_u16(v: f64) -> u16 {
    v.round().clamp(0.0, 65534.0) as u16
}

/// A known (non-zero) u32 accuracy in mm or mm/s: rounded, at least 1 (0
/// means unknown), below the `u32::MAX` marker.
fn known_acc_u32(v: f64) -> u32 {
    v.round().clamp(1.0, f64::from(u32::MAX - 1)) as u32
}

/// GPS_RAW_INT (receiver 0): lat/lon degE7, `alt` mm MSL, `alt_ellipsoid`
/// mm (never 0, which means unknown), eph/epv = DOP × 100, `vel` = ground
/// speed cm/s, `cog` = course over ground cdeg in [0, 36000) from
/// (north, east), h_acc / v_acc mm, vel_acc mm/s (all at least 1: 0 means
/// unknown), satellites, fix type; `yaw` 0 (no dual-antenna heading).
/// Inverse of [`crate::decode::decode_gps_raw_int`] up to the wire's
/// resolution.
pub fn gps_raw_int(fix: &GpsRawFix) -> MavMessage {
    let speed = fix.vel_ne_mps.norm();
    let mut cog_cdeg = known_u16(
        fix.vel_ne_mps
            .y
            .atan2(fix.vel_ne_mps.x)
            .to_degrees()
            .rem_euclid(360.0)
            * 100.0,
    );
    if cog_cdeg >= 36000 {
        cog_cdeg = 0;
    }
    let alt_ellipsoid = match round_i32(fix.alt_ellipsoid_m * 1e3) {
        0 => 1,
        v => v,
    };
    MavMessage::GPS_RAW_INT(apm::GPS_RAW_INT_DATA {
        time_usec: fix.time_usec,
        lat: round_i32(fix.lat_rad.to_degrees() * 1e7),
        lon: round_i32(fix.lon_rad.to_degrees() * 1e7),
        alt: round_i32(fix.alt_msl_m * 1e3),
        eph: known_u16(fix.hdop * 100.0),
        epv: known_u16(fix.vdop * 100.0),
        vel: known_u16(speed * 100.0),
        cog: cog_cdeg,
        fix_type: mav_fix_type(fix.fix_type),
        satellites_visible: fix.satellites.min(254),
        alt_ellipsoid,
        h_acc: known_acc_u32(fix.h_acc_m * 1e3),
        v_acc: known_acc_u32(fix.v_acc_m * 1e3),
        vel_acc: known_acc_u32(fix.s_acc_mps * 1e3),
        hdg_acc: 0,
        yaw: 0,
    })
}

/// ATTITUDE: `time_boot_ms` ms since boot; roll, pitch, yaw (z-y-x Euler
/// angles of body FRD → NED), rad; body angular rates, rad/s.
pub fn attitude(
    time_boot_ms: u32,
    roll_pitch_yaw_rad: (f64, f64, f64),
    rate_radps: &Vector3<f64>,
) -> MavMessage {
    let (roll, pitch, yaw) = roll_pitch_yaw_rad;
    MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms,
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        rollspeed: rate_radps.x as f32,
        pitchspeed: rate_radps.y as f32,
        yawspeed: rate_radps.z as f32,
    })
}

/// SYS_STATUS with the sensors `present`, `enabled` and `healthy` (the
/// other fields unknown: battery −1, load 0).
pub fn sys_status(
    present: apm::MavSysStatusSensor,
    enabled: apm::MavSysStatusSensor,
    healthy: apm::MavSysStatusSensor,
) -> MavMessage {
    MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: enabled,
        onboard_control_sensors_health: healthy,
        voltage_battery: u16::MAX,
        current_battery: -1,
        battery_remaining: -1,
        ..apm::SYS_STATUS_DATA::DEFAULT
    })
}

/// VFR_HUD: airspeed and ground speed, m/s; heading, deg (0–359); throttle,
/// %; altitude AMSL, m; climb rate, m/s (up positive).
pub fn vfr_hud(
    airspeed_mps: f64,
    groundspeed_mps: f64,
    heading_deg: f64,
    alt_amsl_m: f64,
    climb_mps: f64,
) -> MavMessage {
    MavMessage::VFR_HUD(apm::VFR_HUD_DATA {
        airspeed: airspeed_mps as f32,
        groundspeed: groundspeed_mps as f32,
        alt: alt_amsl_m as f32,
        climb: climb_mps as f32,
        heading: heading_deg.rem_euclid(360.0) as i16,
        throttle: 0,
    })
}

/// SYSTEM_TIME: `time_unix_usec` µs since the Unix epoch, `time_boot_ms` ms
/// since boot.
pub fn system_time(time_unix_usec: u64, time_boot_ms: u32) -> MavMessage {
    MavMessage::SYSTEM_TIME(apm::SYSTEM_TIME_DATA {
        time_unix_usec,
        time_boot_ms,
    })
}

/// The simulator's truth as ArduPilot's SITL reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimState {
    /// z-y-x Euler angles (roll, pitch, yaw) of body FRD → NED, rad.
    pub roll_pitch_yaw_rad: (f64, f64, f64),
    /// True specific force, body FRD, m/s².
    pub accel_mps2: Vector3<f64>,
    /// True angular rate, body FRD, rad/s.
    pub gyro_radps: Vector3<f64>,
    /// Latitude, rad.
    pub lat_rad: f64,
    /// Longitude, rad.
    pub lon_rad: f64,
}

/// SIMSTATE (ardupilotmega): roll/pitch/yaw rad, accelerations m/s², rates
/// rad/s (f32), lat/lng degE7.
pub fn simstate(s: &SimState) -> MavMessage {
    let (roll, pitch, yaw) = s.roll_pitch_yaw_rad;
    MavMessage::SIMSTATE(apm::SIMSTATE_DATA {
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        xacc: s.accel_mps2.x as f32,
        yacc: s.accel_mps2.y as f32,
        zacc: s.accel_mps2.z as f32,
        xgyro: s.gyro_radps.x as f32,
        ygyro: s.gyro_radps.y as f32,
        zgyro: s.gyro_radps.z as f32,
        lat: round_i32(s.lat_rad.to_degrees() * 1e7),
        lng: round_i32(s.lon_rad.to_degrees() * 1e7),
    })
}

/// EKF_STATUS_REPORT fields: test ratios (1 = at the rejection gate) and flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfStatus {
    /// Velocity innovation test ratio.
    pub velocity: f64,
    /// Horizontal position innovation test ratio.
    pub pos_horiz: f64,
    /// Vertical position innovation test ratio.
    pub pos_vert: f64,
    /// Compass innovation test ratio.
    pub compass: f64,
    /// Terrain altitude innovation test ratio.
    pub terrain_alt: f64,
    /// `EKF_STATUS_FLAGS`.
    pub flags: EkfStatusFlags,
}

/// The flags of a healthy EKF with GPS: attitude, horizontal and vertical
/// velocity, relative and absolute horizontal position, absolute vertical
/// position, predicted relative and absolute horizontal position.
pub const EKF_HEALTHY_FLAGS: EkfStatusFlags = EkfStatusFlags::EKF_ATTITUDE
    .union(EkfStatusFlags::EKF_VELOCITY_HORIZ)
    .union(EkfStatusFlags::EKF_VELOCITY_VERT)
    .union(EkfStatusFlags::EKF_POS_HORIZ_REL)
    .union(EkfStatusFlags::EKF_POS_HORIZ_ABS)
    .union(EkfStatusFlags::EKF_POS_VERT_ABS)
    .union(EkfStatusFlags::EKF_PRED_POS_HORIZ_REL)
    .union(EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS);

/// EKF_STATUS_REPORT (ardupilotmega); airspeed variance 0.
pub fn ekf_status_report(s: &EkfStatus) -> MavMessage {
    MavMessage::EKF_STATUS_REPORT(apm::EKF_STATUS_REPORT_DATA {
        velocity_variance: s.velocity as f32,
        pos_horiz_variance: s.pos_horiz as f32,
        pos_vert_variance: s.pos_vert as f32,
        compass_variance: s.compass as f32,
        terrain_alt_variance: s.terrain_alt as f32,
        flags: s.flags,
        airspeed_variance: 0.0,
    })
}

/// COMMAND_ACK for `command` with `result`, addressed to the sender
/// (`target_system`, `target_component`).
pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}

/// TIMESYNC with `tc1` and `ts1` (ns). A request has `tc1` = 0 and `ts1` =
/// the sender's time; the answer has `tc1` = the answerer's time and `ts1`
/// echoed. Targets: the peer (0, 0 = broadcast, as older senders use).
pub fn timesync(tc1_ns: i64, ts1_ns: i64, target_system: u8, target_component: u8) -> MavMessage {
    MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
        tc1: tc1_ns,
        ts1: ts1_ns,
        target_system,
        target_component,
    })
}

/// A request an autopilot acts on, decoded from what a companion sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// COMMAND_LONG `MAV_CMD_SET_MESSAGE_INTERVAL` (511).
    SetMessageInterval {
        /// Message id (param1).
        message_id: u32,
        /// Requested interval (param2: −1 disable, 0 default, > 0 µs).
        interval: MessageInterval,
    },
    /// COMMAND_LONG `MAV_CMD_REQUEST_MESSAGE` (512): send `message_id` once.
    RequestMessage {
        /// Message id (param1).
        message_id: u32,
    },
    /// Any other COMMAND_LONG (to be answered `MAV_RESULT_UNSUPPORTED`).
    OtherCommand {
        /// The command.
        command: MavCmd,
    },
    /// REQUEST_DATA_STREAM (66; ArduPilot's stream groups).
    RequestDataStream {
        /// `MAV_DATA_STREAM` id (0 = all).
        stream_id: u8,
        /// Requested rate, Hz (0 with `start` false stops).
        rate_hz: u16,
        /// `start_stop` = 1.
        start: bool,
    },
    /// TIMESYNC (111).
    Timesync {
        /// `tc1`, ns (0 in a request).
        tc1_ns: i64,
        /// `ts1`, ns (the requester's time).
        ts1_ns: i64,
    },
}

impl Request {
    /// The COMMAND_LONG command this request came from, if any.
    pub fn command(&self) -> Option<MavCmd> {
        match self {
            Request::SetMessageInterval { .. } => Some(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
            Request::RequestMessage { .. } => Some(MavCmd::MAV_CMD_REQUEST_MESSAGE),
            Request::OtherCommand { command } => Some(*command),
            _ => None,
        }
    }
}

/// Why a request was not understood; answered `MAV_RESULT_DENIED`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RequestError {
    /// param1 is not a whole message id in 0…2²⁴−1.
    #[error("{command:?}: param1 = {value} is not a message id (a whole number 0…16777215)")]
    BadMessageId {
        /// The command.
        command: MavCmd,
        /// param1 as sent.
        value: f32,
    },
    /// SET_MESSAGE_INTERVAL param2 is not −1, 0 or a positive interval.
    #[error(
        "SET_MESSAGE_INTERVAL: param2 = {0} is not an interval (−1 disable, 0 default, > 0 µs)"
    )]
    BadInterval(f32),
}

/// Decodes what an autopilot acts on (COMMAND_LONG, REQUEST_DATA_STREAM,
/// TIMESYNC); `None` for every other message.
pub fn decode_request(msg: &MavMessage) -> Option<Result<Request, RequestError>> {
    match msg {
        MavMessage::COMMAND_LONG(c) => Some(decode_command_long(c)),
        MavMessage::REQUEST_DATA_STREAM(r) => Some(Ok(Request::RequestDataStream {
            stream_id: r.req_stream_id as u8,
            rate_hz: r.req_message_rate,
            start: r.start_stop != 0,
        })),
        MavMessage::TIMESYNC(t) => Some(Ok(Request::Timesync {
            tc1_ns: t.tc1,
            ts1_ns: t.ts1,
        })),
        _ => None,
    }
}

fn message_id(command: MavCmd, value: f32) -> Result<u32, RequestError> {
    if value.is_finite() && (0.0..=16_777_215.0).contains(&value) && value.fract() == 0.0 {
        Ok(value as u32)
    } else {
        Err(RequestError::BadMessageId { command, value })
    }
}

/// COMMAND_LONG → [`Request`]: SET_MESSAGE_INTERVAL (param1 id, param2
/// interval µs: −1 disable, 0 default, > 0 rounded to whole µs, at least 1),
/// REQUEST_MESSAGE (param1 id), anything else as [`Request::OtherCommand`].
pub fn decode_command_long(c: &apm::COMMAND_LONG_DATA) -> Result<Request, RequestError> {
    match c.command {
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
            let message_id = message_id(c.command, c.param1)?;
            let p = c.param2;
            let interval = if p == -1.0 {
                MessageInterval::Disable
            } else if p == 0.0 {
                MessageInterval::Default
            } else if p.is_finite() && p > 0.0 {
                MessageInterval::Every(std::time::Duration::from_micros(
                    (f64::from(p).round() as u64).max(1),
                ))
            } else {
                return Err(RequestError::BadInterval(p));
            };
            Ok(Request::SetMessageInterval {
                message_id,
                interval,
            })
        }
        MavCmd::MAV_CMD_REQUEST_MESSAGE => Ok(Request::RequestMessage {
            message_id: message_id(c.command, c.param1)?,
        }),
        command => Ok(Request::OtherCommand { command }),
    }
}

/// COMMAND_LONG `MAV_CMD_REQUEST_MESSAGE` for `message_id` (param1), sent to
/// (`target_system`, `target_component`).
pub fn request_message(target_system: u8, target_component: u8, message_id: u32) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: message_id as f32,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system,
        target_component,
        confirmation: 0,
    })
}

/// REQUEST_DATA_STREAM for ArduPilot's stream group `stream` at `rate_hz`
/// (`start` false stops it).
pub fn request_data_stream(
    target_system: u8,
    target_component: u8,
    stream: MavDataStream,
    rate_hz: u16,
    start: bool,
) -> MavMessage {
    MavMessage::REQUEST_DATA_STREAM(apm::REQUEST_DATA_STREAM_DATA {
        req_message_rate: rate_hz,
        target_system,
        target_component,
        req_stream_id: stream,
        start_stop: u8::from(start),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::{self, DecodeOptions, Decoded, RawImuScaling, SourceTime};
    use crate::frame::{encode_frame, FrameParser};
    use crate::outbound::{self, set_message_interval};
    use proptest::prelude::*;
    use std::time::Duration;

    fn wire(msg: &MavMessage) -> MavMessage {
        let bytes = encode_frame(&outbound::header(1, AUTOPILOT_COMPONENT_ID), msg);
        let mut p = FrameParser::new();
        p.push(&bytes);
        match p.next_message() {
            Some((_, m)) => m,
            None => panic!("frame lost: {:?}", p.stats()),
        }
    }

    fn imu(g: [f64; 3], a: [f64; 3], t: Option<f64>) -> ImuSample {
        ImuSample {
            t_us: 0,
            gyro_radps: Vector3::from(g),
            accel_mps2: Vector3::from(a),
            temperature_c: t,
        }
    }

    fn decoded_imu(msg: &MavMessage) -> decode::DecodedImu {
        decoded_imu_as(msg, decode::CountRounding::Nearest)
    }

    fn decoded_imu_as(msg: &MavMessage, counts: decode::CountRounding) -> decode::DecodedImu {
        let opts = DecodeOptions {
            raw_imu: RawImuScaling::ArduPilot,
            counts,
        };
        match decode::decode(&wire(msg), &opts) {
            Some(Ok(Decoded::Imu(i))) => i,
            other => panic!("not an IMU: {other:?}"),
        }
    }

    #[test]
    fn heartbeats_identify_the_stack() {
        let MavMessage::HEARTBEAT(px4) = wire(&autopilot_heartbeat(
            Stack::Px4,
            Airframe::Multirotor,
            px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION),
            true,
        )) else {
            panic!("not a heartbeat")
        };
        assert_eq!(px4.autopilot as u8, 12);
        assert_eq!(px4.mavtype as u8, 2);
        assert_eq!(px4.custom_mode, 0x0404_0000);
        assert!(px4
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
        assert!(px4
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        let MavMessage::HEARTBEAT(ap) = wire(&autopilot_heartbeat(
            Stack::ArduPilot,
            Airframe::FixedWing,
            ardupilot_auto_mode(Airframe::FixedWing),
            false,
        )) else {
            panic!("not a heartbeat")
        };
        assert_eq!(ap.autopilot as u8, 3);
        assert_eq!(ap.mavtype as u8, 1);
        assert_eq!(ap.custom_mode, 10);
        assert!(!ap
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        assert_eq!(Airframe::Rover.mav_type() as u8, 10);
        assert_eq!(ardupilot_auto_mode(Airframe::Multirotor), 3);
    }

    #[test]
    fn highres_imu_round_trips_with_px4_flags() {
        let s = imu([0.01, -0.02, 1.5], [0.25, -0.5, -9.81], Some(45.0));
        let m = highres_imu(12_345_678, &s, None);
        let d = decoded_imu(&m);
        assert_eq!(d.time, SourceTime::Usec(12_345_678));
        assert_eq!(d.gyro_radps, s.gyro_radps.map(|v| f64::from(v as f32)));
        assert_eq!(d.accel_mps2, s.accel_mps2.map(|v| f64::from(v as f32)));
        // PX4 puts the barometer's temperature there, only with a baro update.
        assert_eq!(d.temperature_c, None);
        let MavMessage::HIGHRES_IMU(h) = &m else {
            panic!()
        };
        assert_eq!(h.fields_updated.bits(), 0x003F);
        let baro = HighresBaro {
            abs_pressure_hpa: 966.1,
            pressure_alt_m: 412.5,
            temperature_c: 31.25,
        };
        let m = highres_imu(1, &s, Some(&baro));
        let MavMessage::HIGHRES_IMU(h) = wire(&m) else {
            panic!()
        };
        assert_eq!(h.fields_updated.bits(), 0x1A3F);
        assert_eq!((h.abs_pressure, h.pressure_alt), (966.1f32, 412.5f32));
        assert_eq!(decoded_imu(&m).temperature_c, Some(31.25));
    }

    #[test]
    fn every_i16_count_encodes_back_exactly() {
        // The decoders are the reference: decode(n) must encode to n, for
        // every count and both quantisations.
        for q in [Quantise::Nearest, Quantise::TowardZero] {
            for n in i16::MIN..=i16::MAX {
                let mg = f64::from(n) * MILLI_G_MPS2;
                let mrad = f64::from(n) * 1e-3;
                let cdeg = f64::from(n) * 0.01;
                assert_eq!(q.to_i16(mg / MILLI_G_MPS2), n, "{q:?} accel {n}");
                assert_eq!(q.to_i16(mrad * 1e3), n, "{q:?} gyro {n}");
                assert_eq!(q.to_i16(cdeg * 100.0), n, "{q:?} temperature {n}");
            }
        }
        // Read as truncated (the middle of the count's interval), a count
        // truncates back to itself.
        let tz = decode::CountRounding::TowardZero;
        for n in i16::MIN..=i16::MAX {
            assert_eq!(Quantise::TowardZero.to_i16(tz.value(n)), n, "{n}");
        }
    }

    #[test]
    fn ardupilot_truncates_toward_zero() {
        let q = Quantise::TowardZero;
        assert_eq!(q.to_i16(10.9), 10);
        assert_eq!(q.to_i16(-10.9), -10);
        assert_eq!(Quantise::Nearest.to_i16(-10.9), -11);
        assert_eq!(q.to_i16(1e9), i16::MAX);
        assert_eq!(q.to_i16(-1e9), i16::MIN);
        assert_eq!(q.to_i16(f64::NAN), 0);
        assert_eq!(q.to_i16(f64::INFINITY), i16::MAX);
        // 1 g up (a level vehicle's specific force) is -1000 mG exactly.
        let s = imu([0.0105, -0.0105, 0.0], [0.0, 0.0, -9.80665], Some(40.999));
        let MavMessage::RAW_IMU(r) = raw_imu(5, &s, q) else {
            panic!()
        };
        assert_eq!(
            (r.xgyro, r.ygyro, r.zacc, r.temperature),
            (10, -10, -1000, 4099)
        );
        let MavMessage::RAW_IMU(r) = raw_imu(5, &s, Quantise::Nearest) else {
            panic!()
        };
        assert_eq!((r.xgyro, r.ygyro, r.temperature), (11, -11, 4100));
    }

    proptest! {
        /// encode → wire → decode is within the quantisation of each message.
        #[test]
        fn ardupilot_imus_round_trip(g in prop::array::uniform3(-30.0f64..30.0),
                                     a in prop::array::uniform3(-300.0f64..300.0),
                                     t in -40.0f64..85.0, ms in any::<u32>(), us in any::<u64>()) {
            let s = imu(g, a, Some(t));
            // Truncated counts read as truncated: within half a count, but
            // inside (−1, 1) counts, where 0 stands for both sides.
            let half_or_one = |v: f64| if v.abs() < 1.0 { 1.0 } else { 0.5 };
            for (q, counts) in [
                (Quantise::Nearest, decode::CountRounding::Nearest),
                (Quantise::TowardZero, decode::CountRounding::TowardZero),
            ] {
                for (m, time) in [
                    (raw_imu(us, &s, q), SourceTime::Usec(us)),
                    (scaled_imu(ms, &s, q), SourceTime::BootMs(ms)),
                    (scaled_imu2(ms, &s, q), SourceTime::BootMs(ms)),
                ] {
                    let d = decoded_imu_as(&m, counts);
                    prop_assert_eq!(d.time, time);
                    for i in 0..3 {
                        let (lg, la) = if q == Quantise::Nearest {
                            (0.5, 0.5)
                        } else {
                            (half_or_one(g[i] * 1e3), half_or_one(a[i] / MILLI_G_MPS2))
                        };
                        // The messages carry f32 values: the count is of the
                        // value rounded to f32 (8.863999999 rad/s → 8.864,
                        // count 8864, read 8864.5 mrad/s).
                        let (fg, fa) = (g[i].abs() * 1.2e-7, a[i].abs() * 1.2e-7);
                        prop_assert!((d.gyro_radps[i] - g[i]).abs() <= lg * 1e-3 + fg + 1e-12);
                        prop_assert!(
                            (d.accel_mps2[i] - a[i]).abs() <= la * MILLI_G_MPS2 + fa + 1e-12
                        );
                    }
                    // Temperatures are not dequantised (whole centidegrees).
                    let lsb = if q == Quantise::Nearest { 0.5 } else { 1.0 };
                    let dt = d.temperature_c.unwrap_or(0.0) - t;
                    prop_assert!(dt.abs() <= lsb * 0.01 + 1e-12);
                }
            }
        }

        /// GPS_RAW_INT: decode(encode(fix)) reproduces the fix to the wire's resolution.
        #[test]
        fn gps_raw_int_round_trips(lat in -89.0f64..89.0, lon in -179.9f64..179.9,
                                   alt in -400.0f64..9000.0, n in 0.5f64..40.0,
                                   vn in -60.0f64..60.0, ve in -60.0f64..60.0,
                                   hacc in 0.01f64..50.0, sats in 0u8..40) {
            let fix = GpsRawFix {
                time_usec: 123_456_000,
                fix_type: GpsFixType::Fix3d,
                lat_rad: lat.to_radians(),
                lon_rad: lon.to_radians(),
                alt_msl_m: alt,
                alt_ellipsoid_m: alt + n,
                vel_ne_mps: Vector2::new(vn, ve),
                hdop: hacc / 1.5,
                vdop: hacc / 1.0,
                h_acc_m: hacc,
                v_acc_m: 1.5 * hacc,
                s_acc_mps: 0.1 * hacc,
                satellites: sats,
            };
            let Some(Ok(Decoded::Gps(d))) = decode::decode(&wire(&gps_raw_int(&fix)), &DecodeOptions::default()) else {
                panic!("GPS_RAW_INT did not decode");
            };
            prop_assert_eq!(d.time, SourceTime::Usec(123_456_000));
            prop_assert_eq!(d.fix_type, GpsFixType::Fix3d);
            prop_assert!((d.lat_rad - fix.lat_rad).abs() <= 0.5e-7f64.to_radians() + 1e-15);
            prop_assert!((d.lon_rad - fix.lon_rad).abs() <= 0.5e-7f64.to_radians() + 1e-15);
            prop_assert!((d.alt_msl_m - alt).abs() <= 0.5e-3 + 1e-9);
            prop_assert!((d.alt_ellipsoid_m.unwrap_or(f64::NAN) - (alt + n)).abs() <= 0.5e-3 + 1e-9);
            let speed = fix.vel_ne_mps.norm();
            let v = d.vel_ne_mps.unwrap_or_default();
            // speed ±0.005 m/s, course ±0.005° (cdeg rounding) times the speed.
            prop_assert!((v - fix.vel_ne_mps).norm() <= 0.005 + speed * 0.005f64.to_radians() + 1e-9);
            prop_assert!((d.hdop.unwrap_or(0.0) - hacc / 1.5).abs() <= 0.005 + 1e-9);
            prop_assert!((d.h_acc_m.unwrap_or(0.0) - hacc).abs() <= 0.5e-3 + 1e-9);
            prop_assert!((d.v_acc_m.unwrap_or(0.0) - 1.5 * hacc).abs() <= 0.5e-3 + 1e-9);
            prop_assert!((d.s_acc_mps.unwrap_or(0.0) - 0.1 * hacc).abs() <= 0.5e-3 + 1e-9);
            prop_assert_eq!(d.num_sats, Some(sats));
            prop_assert_eq!(d.yaw_rad, None);
        }
    }

    #[test]
    fn gps_raw_int_markers_and_edges() {
        let fix = GpsRawFix {
            time_usec: 1,
            fix_type: GpsFixType::Fix2d,
            lat_rad: 0.0,
            lon_rad: 0.0,
            alt_msl_m: 0.0,
            alt_ellipsoid_m: 0.0,
            vel_ne_mps: Vector2::new(5.0, -1e-9),
            hdop: 1e6,
            vdop: 0.9,
            h_acc_m: 0.0,
            v_acc_m: 1e12,
            s_acc_mps: 0.3,
            satellites: 255,
        };
        let MavMessage::GPS_RAW_INT(m) = wire(&gps_raw_int(&fix)) else {
            panic!()
        };
        // Course just west of north wraps to 0, not 36000.
        assert_eq!(m.cog, 0);
        assert_eq!(m.vel, 500);
        assert_eq!(m.eph, 65534);
        // 0 would mean "unknown"; u32::MAX too.
        assert_eq!((m.alt_ellipsoid, m.h_acc), (1, 1));
        assert_eq!(m.v_acc, u32::MAX - 1);
        assert_eq!(m.satellites_visible, 254);
        assert_eq!(m.fix_type, MavFixType::GPS_FIX_TYPE_2D_FIX);
        let east = GpsRawFix {
            vel_ne_mps: Vector2::new(0.0, 2.0),
            ..fix
        };
        let MavMessage::GPS_RAW_INT(m) = gps_raw_int(&east) else {
            panic!()
        };
        assert_eq!(m.cog, 9000);
        for (core, mav) in [
            (GpsFixType::NoFix, 1u8),
            (GpsFixType::Fix3d, 3),
            (GpsFixType::Dgps, 4),
            (GpsFixType::RtkFloat, 5),
            (GpsFixType::RtkFixed, 6),
        ] {
            assert_eq!(mav_fix_type(core) as u8, mav);
            assert_eq!(decode::fix_type(mav_fix_type(core)), core);
        }
    }

    #[test]
    fn attitude_system_time_simstate_ekf_survive_the_wire() {
        let m = wire(&attitude(
            1500,
            (0.1, -0.2, 3.0),
            &Vector3::new(0.01, 0.02, -0.03),
        ));
        let MavMessage::ATTITUDE(a) = m else { panic!() };
        assert_eq!(
            (a.time_boot_ms, a.roll, a.yaw, a.yawspeed),
            (1500, 0.1, 3.0, -0.03)
        );
        let MavMessage::SYSTEM_TIME(t) = wire(&system_time(1_780_000_000_000_000, 42)) else {
            panic!()
        };
        assert_eq!(
            (t.time_unix_usec, t.time_boot_ms),
            (1_780_000_000_000_000, 42)
        );
        let s = SimState {
            roll_pitch_yaw_rad: (0.0, 0.1, -1.0),
            accel_mps2: Vector3::new(0.0, 0.0, -9.8),
            gyro_radps: Vector3::new(0.0, 0.0, 0.5),
            lat_rad: 47.4f64.to_radians(),
            lon_rad: (-8.5f64).to_radians(),
        };
        let MavMessage::SIMSTATE(m) = wire(&simstate(&s)) else {
            panic!()
        };
        assert_eq!((m.lat, m.lng), (474_000_000, -85_000_000));
        assert_eq!((m.zacc, m.zgyro, m.yaw), (-9.8, 0.5, -1.0));
        let e = EkfStatus {
            velocity: 0.1,
            pos_horiz: 0.2,
            pos_vert: 0.3,
            compass: 0.0,
            terrain_alt: 0.0,
            flags: EKF_HEALTHY_FLAGS,
        };
        let MavMessage::EKF_STATUS_REPORT(m) = wire(&ekf_status_report(&e)) else {
            panic!()
        };
        assert_eq!(m.flags, EKF_HEALTHY_FLAGS);
        assert_eq!(
            m.flags.bits(),
            0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20 | 0x100 | 0x200
        );
        assert_eq!(m.pos_horiz_variance, 0.2);
    }

    #[test]
    fn requests_decode_what_the_builders_send() {
        let m = set_message_interval(1, 1, 105, outbound::MessageInterval::from_hz(400.0))
            .expect("valid");
        assert_eq!(
            decode_request(&wire(&m)),
            Some(Ok(Request::SetMessageInterval {
                message_id: 105,
                interval: MessageInterval::Every(Duration::from_micros(2500)),
            }))
        );
        for iv in [MessageInterval::Disable, MessageInterval::Default] {
            let m = set_message_interval(1, 1, 27, iv).expect("valid");
            assert_eq!(
                decode_request(&m),
                Some(Ok(Request::SetMessageInterval {
                    message_id: 27,
                    interval: iv
                }))
            );
        }
        assert_eq!(
            decode_request(&wire(&request_message(1, 1, 2))),
            Some(Ok(Request::RequestMessage { message_id: 2 }))
        );
        assert_eq!(
            decode_request(&wire(&request_data_stream(
                1,
                1,
                MavDataStream::MAV_DATA_STREAM_RAW_SENSORS,
                50,
                true
            ))),
            Some(Ok(Request::RequestDataStream {
                stream_id: 1,
                rate_hz: 50,
                start: true
            }))
        );
        assert_eq!(
            decode_request(&wire(&timesync(0, 77, 0, 0))),
            Some(Ok(Request::Timesync {
                tc1_ns: 0,
                ts1_ns: 77
            }))
        );
        assert_eq!(
            decode_request(&outbound::heartbeat(MavState::MAV_STATE_ACTIVE)),
            None
        );
        let MavMessage::COMMAND_LONG(mut c) = m else {
            panic!()
        };
        c.param2 = -5.0;
        assert_eq!(
            decode_command_long(&c),
            Err(RequestError::BadInterval(-5.0))
        );
        c.param2 = f32::NAN;
        assert!(decode_command_long(&c).is_err());
        c.param2 = 1000.0;
        c.param1 = 1.5;
        assert!(matches!(
            decode_command_long(&c),
            Err(RequestError::BadMessageId { .. })
        ));
        c.param1 = 0.0;
        c.command = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
        let r = decode_command_long(&c);
        assert_eq!(
            r,
            Ok(Request::OtherCommand {
                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
            })
        );
        assert_eq!(
            r.ok().and_then(|r| r.command()),
            Some(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
        );
        let MavMessage::COMMAND_ACK(a) = wire(&command_ack(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            MavResult::MAV_RESULT_ACCEPTED,
            1,
            191,
        )) else {
            panic!()
        };
        assert_eq!((a.command as u32, a.result as u8), (511, 0));
        assert_eq!((a.target_system, a.target_component), (1, 191));
    }
}
