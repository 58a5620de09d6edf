//! Typed builders for the messages the mavins programs send.
//!
//! The programs identify themselves as an onboard controller
//! (`MAV_TYPE_ONBOARD_CONTROLLER`, `MAV_AUTOPILOT_INVALID`) with component id
//! [`DEFAULT_COMPONENT_ID`] (191, `MAV_COMP_ID_ONBOARD_COMPUTER`) and, as
//! every component of a vehicle, the autopilot's system id.

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{
    self as apm, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavSeverity, MavState, MavType,
};
use mavlink::MavHeader;
use nalgebra::{Matrix3, Matrix6, Vector3};

/// `MAV_COMP_ID_ONBOARD_COMPUTER`: our component id unless configured otherwise.
pub const DEFAULT_COMPONENT_ID: u8 = 191;
/// `MAV_COMP_ID_AUTOPILOT1`: the component id commands to the autopilot go to.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;
/// Longest STATUSTEXT text, bytes.
pub const STATUSTEXT_MAX_LEN: usize = 50;
/// Longest NAMED_VALUE_FLOAT name, bytes.
pub const NAMED_VALUE_NAME_MAX_LEN: usize = 10;
/// MAVLink protocol version announced in HEARTBEAT (`mavlink_version`).
pub const MAVLINK_VERSION_FIELD: u8 = 3;

/// Why an outbound message could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OutboundError {
    /// NAMED_VALUE_FLOAT name longer than 10 bytes.
    #[error("NAMED_VALUE_FLOAT name '{0}' is longer than 10 bytes; shorten it")]
    NameTooLong(String),
    /// NAMED_VALUE_FLOAT name empty or not printable ASCII.
    #[error("NAMED_VALUE_FLOAT name '{0}' must be 1–10 printable ASCII characters")]
    InvalidName(String),
    /// SET_MESSAGE_INTERVAL for a message id beyond MAVLink's 24 bits.
    #[error("message id {0} is beyond MAVLink's 24-bit range")]
    InvalidMessageId(u32),
}

/// The header our frames carry: the vehicle's `system_id` and our
/// `component_id` (usually [`DEFAULT_COMPONENT_ID`]). The link assigns the
/// sequence number.
pub fn header(system_id: u8, component_id: u8) -> MavHeader {
    MavHeader {
        system_id: u32::from(system_id),
        component_id,
        sequence: 0,
    }
}

/// HEARTBEAT of an onboard controller: type `MAV_TYPE_ONBOARD_CONTROLLER`,
/// autopilot `MAV_AUTOPILOT_INVALID`, no mode flags, custom mode 0, the
/// given `state` (normally `MAV_STATE_ACTIVE`; `MAV_STATE_CRITICAL` while the
/// estimate is unusable). Send at 1 Hz.
pub fn heartbeat(state: MavState) -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: state,
        mavlink_version: MAVLINK_VERSION_FIELD,
    })
}

/// STATUSTEXT with `text` truncated to 50 bytes at a character boundary (the
/// field is UTF-8; a NUL byte ends the text early). Single chunk (`id` 0).
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    let mut end = text.len().min(STATUSTEXT_MAX_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
        severity,
        text: text[..end].into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// NAMED_VALUE_FLOAT `name` = `value` at `time_boot_ms` (ms since our
/// program started). `name`: 1–10 printable ASCII characters, otherwise an
/// error (names are instance keys in GCS plots; truncating would merge them).
pub fn named_value_float(
    time_boot_ms: u32,
    name: &str,
    value: f32,
) -> Result<MavMessage, OutboundError> {
    if name.len() > NAMED_VALUE_NAME_MAX_LEN {
        return Err(OutboundError::NameTooLong(name.to_string()));
    }
    if name.is_empty() || !name.bytes().all(|b| b.is_ascii_graphic() || b == b' ') {
        return Err(OutboundError::InvalidName(name.to_string()));
    }
    Ok(MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value,
        name: name.into(),
    }))
}

/// The rate requested by [`set_message_interval`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageInterval {
    /// Stop sending the message (interval −1).
    Disable,
    /// The autopilot's default rate (interval 0; may be "off").
    Default,
    /// One message per this interval (rounded to whole µs, at least 1 µs).
    Every(Duration),
}

impl MessageInterval {
    /// The interval for a rate in Hz; a non-positive or non-finite rate disables.
    pub fn from_hz(hz: f64) -> Self {
        if hz.is_finite() && hz > 0.0 {
            MessageInterval::Every(Duration::from_secs_f64(1.0 / hz))
        } else {
            MessageInterval::Disable
        }
    }

    /// The value of COMMAND_LONG param2, µs (−1 disable, 0 default).
    pub fn param_us(self) -> f32 {
        match self {
            MessageInterval::Disable => -1.0,
            MessageInterval::Default => 0.0,
            MessageInterval::Every(d) => (d.as_micros().max(1)) as f32,
        }
    }
}

/// COMMAND_LONG `MAV_CMD_SET_MESSAGE_INTERVAL` to (`target_system`,
/// `target_component`): param1 = `message_id`, param2 = interval in µs, param7
/// = 0 (flight-stack default response target). E.g. HIGHRES_IMU (105) every
/// 2.5 ms: `set_message_interval(1, 1, 105, MessageInterval::from_hz(400.0))`.
pub fn set_message_interval(
    target_system: u8,
    target_component: u8,
    message_id: u32,
    interval: MessageInterval,
) -> Result<MavMessage, OutboundError> {
    if message_id > 0x00FF_FFFF {
        return Err(OutboundError::InvalidMessageId(message_id));
    }
    Ok(MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: message_id as f32,
        param2: interval.param_us(),
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system,
        target_component,
        confirmation: 0,
    }))
}

/// Number of entries in a MAVLink upper-triangular 6×6 covariance (row-major).
pub const COVARIANCE_6X6_LEN: usize = 21;

/// The row-major upper triangle of a symmetric 6×6 matrix as MAVLink's
/// `pose_covariance` / `velocity_covariance` / `covariance` arrays want it
/// (index 0 = (0,0), 1 = (0,1), …, 5 = (0,5), 6 = (1,1), …, 20 = (5,5)).
/// The lower triangle of `m` is ignored.
pub fn covariance_upper_triangle(m: &Matrix6<f64>) -> [f32; COVARIANCE_6X6_LEN] {
    let mut out = [0.0f32; COVARIANCE_6X6_LEN];
    let mut k = 0;
    for i in 0..6 {
        for j in i..6 {
            out[k] = m[(i, j)] as f32;
            k += 1;
        }
    }
    out
}

/// Everything ODOMETRY carries, in SI units. Pose on north, east, down
/// axes of a fixed origin, labelled as the receiving stack takes it
/// ([`crate::estimate::odometry_frame`]: `MAV_FRAME_LOCAL_NED` for PX4,
/// `MAV_FRAME_LOCAL_FRD` for ArduPilot), body `MAV_FRAME_BODY_FRD`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    /// The stack it is for (the pose frame's label).
    pub stack: crate::autopilot::Stack,
    /// Time of validity, µs (the sender's time base; PX4 maps it with its
    /// TIMESYNC offset to the companion, ArduPilot with its own jitter filter).
    pub time_usec: u64,
    /// Position, local NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Attitude body FRD → local NED as (w, x, y, z), Hamilton.
    pub q_wxyz: [f64; 4],
    /// Velocity in the **body FRD** frame (`child_frame_id`), m/s.
    pub vel_body_mps: Vector3<f64>,
    /// Angular rate, body FRD, rad/s.
    pub rate_body_radps: Vector3<f64>,
    /// Upper triangle of the 6×6 covariance of (x, y, z, roll, pitch, yaw),
    /// m² and rad²; see [`covariance_upper_triangle`]. NaN in element 0: unknown.
    pub pose_covariance: [f32; COVARIANCE_6X6_LEN],
    /// Upper triangle of the 6×6 covariance of (vx, vy, vz, rollspeed,
    /// pitchspeed, yawspeed), body frame, (m/s)², (rad/s)².
    pub velocity_covariance: [f32; COVARIANCE_6X6_LEN],
    /// Changes (wrapping) whenever the estimate jumps (a reset).
    pub reset_counter: u8,
    /// Quality 0–100 % (−1 failed, 0 unknown).
    pub quality: i8,
}

/// ODOMETRY (331) from our estimate: `frame_id` for its stack
/// ([`crate::estimate::odometry_frame`]), `child_frame_id`
/// `MAV_FRAME_BODY_FRD`, `estimator_type`
/// [`crate::estimate::ODOMETRY_ESTIMATOR_TYPE`] (VIO: PX4 drops GPS_INS).
/// Both receivers use `reset_counter` and `quality` (PX4's EKF2 against
/// `EKF2_EV_QMIN`).
pub fn odometry(o: &Odometry) -> MavMessage {
    MavMessage::ODOMETRY(apm::ODOMETRY_DATA {
        time_usec: o.time_usec,
        x: o.pos_ned_m.x as f32,
        y: o.pos_ned_m.y as f32,
        z: o.pos_ned_m.z as f32,
        q: o.q_wxyz.map(|v| v as f32),
        vx: o.vel_body_mps.x as f32,
        vy: o.vel_body_mps.y as f32,
        vz: o.vel_body_mps.z as f32,
        rollspeed: o.rate_body_radps.x as f32,
        pitchspeed: o.rate_body_radps.y as f32,
        yawspeed: o.rate_body_radps.z as f32,
        pose_covariance: o.pose_covariance,
        velocity_covariance: o.velocity_covariance,
        frame_id: crate::estimate::odometry_frame(o.stack),
        child_frame_id: apm::MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: o.reset_counter,
        estimator_type: crate::estimate::ODOMETRY_ESTIMATOR_TYPE,
        quality: o.quality,
    })
}

/// VISION_POSITION_ESTIMATE (102): position in local NED (m), Euler angles
/// roll, pitch, yaw (rad, z-y-x), `covariance` the upper triangle of the 6×6
/// covariance of (x, y, z, roll, pitch, yaw).
pub fn vision_position_estimate(
    usec: u64,
    pos_ned_m: &Vector3<f64>,
    roll_pitch_yaw_rad: &Vector3<f64>,
    covariance: [f32; COVARIANCE_6X6_LEN],
    reset_counter: u8,
) -> MavMessage {
    MavMessage::VISION_POSITION_ESTIMATE(apm::VISION_POSITION_ESTIMATE_DATA {
        usec,
        x: pos_ned_m.x as f32,
        y: pos_ned_m.y as f32,
        z: pos_ned_m.z as f32,
        roll: roll_pitch_yaw_rad.x as f32,
        pitch: roll_pitch_yaw_rad.y as f32,
        yaw: roll_pitch_yaw_rad.z as f32,
        covariance,
        reset_counter,
    })
}

/// VISION_SPEED_ESTIMATE (103): velocity in local NED (m/s) with its full
/// row-major 3×3 covariance ((m/s)²).
pub fn vision_speed_estimate(
    usec: u64,
    vel_ned_mps: &Vector3<f64>,
    covariance: &Matrix3<f64>,
    reset_counter: u8,
) -> MavMessage {
    let mut cov = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            cov[3 * i + j] = covariance[(i, j)] as f32;
        }
    }
    MavMessage::VISION_SPEED_ESTIMATE(apm::VISION_SPEED_ESTIMATE_DATA {
        usec,
        x: vel_ned_mps.x as f32,
        y: vel_ned_mps.y as f32,
        z: vel_ned_mps.z as f32,
        covariance: cov,
        reset_counter,
    })
}

/// What GPS_INPUT carries, SI units. A virtual GPS: the autopilot's GPS
/// driver (ArduPilot `GPS1_TYPE = 14`) treats it as a receiver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsInput {
    /// Time of validity, µs (sender's time base).
    pub time_usec: u64,
    /// GPS week number (0 when unknown).
    pub time_week: u16,
    /// GPS time of week, ms (0 when unknown).
    pub time_week_ms: u32,
    /// Latitude, rad (WGS-84).
    pub lat_rad: f64,
    /// Longitude, rad.
    pub lon_rad: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Velocity NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Horizontal position accuracy (1σ), m.
    pub horiz_accuracy_m: f64,
    /// Vertical position accuracy (1σ), m.
    pub vert_accuracy_m: f64,
    /// Speed accuracy (1σ), m/s.
    pub speed_accuracy_mps: f64,
    /// HDOP reported (unitless).
    pub hdop: f64,
    /// VDOP reported (unitless).
    pub vdop: f64,
    /// Satellites reported.
    pub satellites_visible: u8,
    /// Fix type reported: 3 = 3-D, 0/1 = no fix.
    pub fix_type: u8,
    /// GPS instance id.
    pub gps_id: u8,
}

/// GPS_INPUT (232). No field is flagged as ignored; `yaw` 0 (not provided).
/// A `fix_type` above 8 is sent as 0 (no GPS).
pub fn gps_input(g: &GpsInput) -> MavMessage {
    let fix = match g.fix_type {
        0 => apm::GpsFixType::GPS_FIX_TYPE_NO_GPS,
        1 => apm::GpsFixType::GPS_FIX_TYPE_NO_FIX,
        2 => apm::GpsFixType::GPS_FIX_TYPE_2D_FIX,
        3 => apm::GpsFixType::GPS_FIX_TYPE_3D_FIX,
        4 => apm::GpsFixType::GPS_FIX_TYPE_DGPS,
        5 => apm::GpsFixType::GPS_FIX_TYPE_RTK_FLOAT,
        6 => apm::GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
        7 => apm::GpsFixType::GPS_FIX_TYPE_STATIC,
        8 => apm::GpsFixType::GPS_FIX_TYPE_PPP,
        _ => apm::GpsFixType::GPS_FIX_TYPE_NO_GPS,
    };
    MavMessage::GPS_INPUT(apm::GPS_INPUT_DATA {
        time_usec: g.time_usec,
        time_week_ms: g.time_week_ms,
        lat: deg_e7(g.lat_rad),
        lon: deg_e7(g.lon_rad),
        alt: g.alt_msl_m as f32,
        hdop: g.hdop as f32,
        vdop: g.vdop as f32,
        vn: g.vel_ned_mps.x as f32,
        ve: g.vel_ned_mps.y as f32,
        vd: g.vel_ned_mps.z as f32,
        speed_accuracy: g.speed_accuracy_mps as f32,
        horiz_accuracy: g.horiz_accuracy_m as f32,
        vert_accuracy: g.vert_accuracy_m as f32,
        ignore_flags: apm::GpsInputIgnoreFlags::empty(),
        time_week: g.time_week,
        gps_id: g.gps_id,
        fix_type: fix,
        satellites_visible: g.satellites_visible,
        yaw: 0,
    })
}

/// Angle in rad → degrees × 10⁷, rounded and saturated to i32.
fn deg_e7(rad: f64) -> i32 {
    let v = (rad.to_degrees() * 1e7).round();
    if v.is_nan() {
        0
    } else {
        v.clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
}

/// ESTIMATOR_STATUS flags with MAVLink's meaning (`ESTIMATOR_STATUS_FLAGS`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimatorFlags {
    /// `ESTIMATOR_ATTITUDE`: the attitude estimate is good.
    pub attitude: bool,
    /// `ESTIMATOR_VELOCITY_HORIZ`: the horizontal velocity estimate is good.
    pub velocity_horiz: bool,
    /// `ESTIMATOR_VELOCITY_VERT`: the vertical velocity estimate is good.
    pub velocity_vert: bool,
    /// `ESTIMATOR_POS_HORIZ_REL`: the horizontal position (relative) is good.
    pub pos_horiz_rel: bool,
    /// `ESTIMATOR_POS_HORIZ_ABS`: the horizontal position (absolute) is good.
    pub pos_horiz_abs: bool,
    /// `ESTIMATOR_POS_VERT_ABS`: the vertical position (absolute) is good.
    pub pos_vert_abs: bool,
    /// `ESTIMATOR_PRED_POS_HORIZ_REL`: enough data for a relative position.
    pub pred_pos_horiz_rel: bool,
    /// `ESTIMATOR_PRED_POS_HORIZ_ABS`: enough data for an absolute position.
    pub pred_pos_horiz_abs: bool,
    /// `ESTIMATOR_GPS_GLITCH`: GPS measurements are being rejected.
    pub gps_glitch: bool,
    /// `ESTIMATOR_ACCEL_ERROR`: bad accelerometer data detected.
    pub accel_error: bool,
}

impl EstimatorFlags {
    /// The MAVLink bitmap.
    pub fn bits(&self) -> u16 {
        self.to_mavlink().bits()
    }

    fn to_mavlink(self) -> apm::EstimatorStatusFlags {
        use apm::EstimatorStatusFlags as F;
        let mut f = F::empty();
        let mut set = |on: bool, flag: F| {
            if on {
                f |= flag;
            }
        };
        set(self.attitude, F::ESTIMATOR_ATTITUDE);
        set(self.velocity_horiz, F::ESTIMATOR_VELOCITY_HORIZ);
        set(self.velocity_vert, F::ESTIMATOR_VELOCITY_VERT);
        set(self.pos_horiz_rel, F::ESTIMATOR_POS_HORIZ_REL);
        set(self.pos_horiz_abs, F::ESTIMATOR_POS_HORIZ_ABS);
        set(self.pos_vert_abs, F::ESTIMATOR_POS_VERT_ABS);
        set(self.pred_pos_horiz_rel, F::ESTIMATOR_PRED_POS_HORIZ_REL);
        set(self.pred_pos_horiz_abs, F::ESTIMATOR_PRED_POS_HORIZ_ABS);
        set(self.gps_glitch, F::ESTIMATOR_GPS_GLITCH);
        set(self.accel_error, F::ESTIMATOR_ACCEL_ERROR);
        f
    }
}

/// What ESTIMATOR_STATUS carries. Test ratios are EKF2's
/// `innovation² / (gate² · variance)`: < 0.5 normal, ≥ 1 rejected.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EstimatorStatus {
    /// Time, µs (sender's time base).
    pub time_usec: u64,
    /// Velocity innovation test ratio.
    pub vel_ratio: f64,
    /// Horizontal position innovation test ratio.
    pub pos_horiz_ratio: f64,
    /// Vertical position innovation test ratio.
    pub pos_vert_ratio: f64,
    /// 1σ horizontal position accuracy relative to the EKF local origin, m.
    pub pos_horiz_accuracy_m: f64,
    /// 1σ vertical position accuracy relative to the EKF local origin, m.
    pub pos_vert_accuracy_m: f64,
    /// Flags.
    pub flags: EstimatorFlags,
}

/// ESTIMATOR_STATUS (230). Magnetometer, height-above-ground and airspeed
/// ratios are 0 (not measured). Non-finite values are sent as NaN, which
/// MAVLink allows for these float fields.
pub fn estimator_status(s: &EstimatorStatus) -> MavMessage {
    MavMessage::ESTIMATOR_STATUS(apm::ESTIMATOR_STATUS_DATA {
        time_usec: s.time_usec,
        vel_ratio: s.vel_ratio as f32,
        pos_horiz_ratio: s.pos_horiz_ratio as f32,
        pos_vert_ratio: s.pos_vert_ratio as f32,
        mag_ratio: 0.0,
        hagl_ratio: 0.0,
        tas_ratio: 0.0,
        pos_horiz_accuracy: s.pos_horiz_accuracy_m as f32,
        pos_vert_accuracy: s.pos_vert_accuracy_m as f32,
        flags: s.flags.to_mavlink(),
    })
}

/// TIMESYNC request: `tc1` = 0, `ts1` = our time in ns. The peer answers
/// with `tc1` = its time (ns) and `ts1` echoed.
pub fn timesync_request(ts1_ns: i64, target_system: u8, target_component: u8) -> MavMessage {
    MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
        tc1: 0,
        ts1: ts1_ns,
        target_system,
        target_component,
    })
}

/// TIMESYNC answer to a request whose `ts1` was `request_ts1_ns`: `tc1` =
/// our time (ns), `ts1` echoed, addressed to the requester.
pub fn timesync_response(
    our_time_ns: i64,
    request_ts1_ns: i64,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
        tc1: our_time_ns,
        ts1: request_ts1_ns,
        target_system,
        target_component,
    })
}

/// An ArduPilot stream group for [`request_data_stream`] (`MAV_DATA_STREAM`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataStream {
    /// `MAV_DATA_STREAM_RAW_SENSORS` (1): RAW_IMU, SCALED_IMU2/3, SCALED_PRESSURE… (ArduPilot `SRn_RAW_SENS`).
    RawSensors,
    /// `MAV_DATA_STREAM_EXTENDED_STATUS` (2): SYS_STATUS, GPS_RAW_INT, GPS2_RAW… (`SRn_EXT_STAT`).
    ExtendedStatus,
    /// `MAV_DATA_STREAM_POSITION` (6): GLOBAL_POSITION_INT, LOCAL_POSITION_NED (`SRn_POSITION`).
    Position,
    /// `MAV_DATA_STREAM_EXTRA1` (10): ATTITUDE… (`SRn_EXTRA1`).
    Extra1,
}

/// REQUEST_DATA_STREAM (66, deprecated but what ArduPilot's `SRn_*` rates
/// answer to): start (`start` true) or stop a stream group at `rate_hz`
/// (1–65535; ArduPilot caps it at its main-loop rate).
#[allow(deprecated)] // deprecated in MAVLink, still what ArduPilot's SRn_* answer to
pub fn request_data_stream(
    target_system: u8,
    target_component: u8,
    stream: DataStream,
    rate_hz: u16,
    start: bool,
) -> MavMessage {
    let id = match stream {
        DataStream::RawSensors => apm::MavDataStream::MAV_DATA_STREAM_RAW_SENSORS,
        DataStream::ExtendedStatus => apm::MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS,
        DataStream::Position => apm::MavDataStream::MAV_DATA_STREAM_POSITION,
        DataStream::Extra1 => apm::MavDataStream::MAV_DATA_STREAM_EXTRA1,
    };
    MavMessage::REQUEST_DATA_STREAM(apm::REQUEST_DATA_STREAM_DATA {
        req_message_rate: rate_hz,
        target_system,
        target_component,
        req_stream_id: id,
        start_stop: u8::from(start),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode_frame, FrameParser};

    fn wire(msg: &MavMessage) -> MavMessage {
        let bytes = encode_frame(&header(7, DEFAULT_COMPONENT_ID), msg);
        let mut p = FrameParser::new();
        p.push(&bytes);
        match p.next_message() {
            Some((h, m)) => {
                assert_eq!((h.system_id, h.component_id), (7, 191));
                m
            }
            None => panic!("frame lost: {:?}", p.stats()),
        }
    }

    #[test]
    fn heartbeat_is_an_onboard_controller() {
        let MavMessage::HEARTBEAT(hb) = wire(&heartbeat(MavState::MAV_STATE_ACTIVE)) else {
            panic!("not a heartbeat");
        };
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        assert_eq!(hb.mavtype as u8, 18);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
        assert_eq!(hb.autopilot as u8, 8);
        assert_eq!(hb.base_mode, MavModeFlag::empty());
        assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
        assert_eq!(hb.mavlink_version, 3);
        assert_eq!(
            apm::MavComponent::MAV_COMP_ID_ONBOARD_COMPUTER as u8,
            DEFAULT_COMPONENT_ID
        );
    }

    #[test]
    fn statustext_truncates_at_50_bytes_on_a_char_boundary() {
        let long = "GPS lost: dead reckoning on INS, horizontal error growing 0.8 m/s";
        let MavMessage::STATUSTEXT(st) = wire(&statustext(MavSeverity::MAV_SEVERITY_WARNING, long))
        else {
            panic!("not statustext");
        };
        assert_eq!(st.severity, MavSeverity::MAV_SEVERITY_WARNING);
        assert_eq!(st.text.to_str(), Ok(&long[..50]));
        // A 2-byte character straddling byte 50 is dropped whole.
        let umlaut = format!("{}ä tail", "x".repeat(49));
        let MavMessage::STATUSTEXT(st) = wire(&statustext(MavSeverity::MAV_SEVERITY_INFO, &umlaut))
        else {
            panic!("not statustext");
        };
        assert_eq!(st.text.to_str().map(str::len), Ok(49));
        let MavMessage::STATUSTEXT(st) = wire(&statustext(MavSeverity::MAV_SEVERITY_INFO, "ok"))
        else {
            panic!("not statustext");
        };
        assert_eq!(st.text.to_str(), Ok("ok"));
    }

    #[test]
    fn named_value_float_checks_the_name() {
        let MavMessage::NAMED_VALUE_FLOAT(nv) =
            wire(&named_value_float(1234, "ins_herr", 2.5).expect("valid"))
        else {
            panic!("not named_value_float");
        };
        assert_eq!(nv.name.to_str(), Ok("ins_herr"));
        assert_eq!((nv.time_boot_ms, nv.value), (1234, 2.5));
        assert!(named_value_float(0, "exactly10c", 0.0).is_ok());
        assert_eq!(
            named_value_float(0, "eleven_char", 0.0),
            Err(OutboundError::NameTooLong("eleven_char".into()))
        );
        assert!(matches!(
            named_value_float(0, "", 0.0),
            Err(OutboundError::InvalidName(_))
        ));
        assert!(matches!(
            named_value_float(0, "tab\there", 0.0),
            Err(OutboundError::InvalidName(_))
        ));
        assert!(matches!(
            named_value_float(0, "größe", 0.0),
            Err(OutboundError::InvalidName(_))
        ));
    }

    #[test]
    fn set_message_interval_command() {
        let msg = set_message_interval(
            1,
            AUTOPILOT_COMPONENT_ID,
            105,
            MessageInterval::from_hz(400.0),
        )
        .expect("valid");
        let MavMessage::COMMAND_LONG(c) = wire(&msg) else {
            panic!("not command_long");
        };
        assert_eq!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
        assert_eq!(c.command as u32, 511);
        assert_eq!((c.target_system, c.target_component), (1, 1));
        assert_eq!((c.param1, c.param2, c.param7), (105.0, 2500.0, 0.0));
        assert_eq!(MessageInterval::Disable.param_us(), -1.0);
        assert_eq!(MessageInterval::Default.param_us(), 0.0);
        assert_eq!(MessageInterval::from_hz(0.0), MessageInterval::Disable);
        assert_eq!(MessageInterval::from_hz(f64::NAN), MessageInterval::Disable);
        // The largest 24-bit id is exact in f32; beyond is an error.
        let max = set_message_interval(1, 1, 0xFF_FFFF, MessageInterval::Default);
        assert!(matches!(max, Ok(MavMessage::COMMAND_LONG(ref c)) if c.param1 == 16_777_215.0));
        assert_eq!(
            set_message_interval(1, 1, 0x100_0000, MessageInterval::Default),
            Err(OutboundError::InvalidMessageId(0x100_0000))
        );
    }

    #[test]
    fn covariance_upper_triangle_is_row_major() {
        let m = Matrix6::from_fn(|i, j| (10 * i + j) as f64);
        let c = covariance_upper_triangle(&m);
        assert_eq!(c[0], 0.0);
        assert_eq!(c[1], 1.0);
        assert_eq!(c[5], 5.0);
        assert_eq!(c[6], 11.0);
        assert_eq!(c[11], 22.0);
        assert_eq!(c[15], 33.0);
        assert_eq!(c[18], 44.0);
        assert_eq!(c[20], 55.0);
    }

    #[test]
    fn odometry_round_trips_with_extension_fields() {
        let mut cov = [0.0f32; COVARIANCE_6X6_LEN];
        cov[0] = 4.0;
        let mut o = Odometry {
            stack: crate::autopilot::Stack::Px4,
            time_usec: 1_234_567,
            pos_ned_m: Vector3::new(1.5, -2.0, -10.0),
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            vel_body_mps: Vector3::new(10.0, 0.5, 0.0),
            rate_body_radps: Vector3::new(0.0, 0.0, 0.25),
            pose_covariance: cov,
            velocity_covariance: cov,
            reset_counter: 3,
            quality: 80,
        };
        let MavMessage::ODOMETRY(m) = wire(&odometry(&o)) else {
            panic!("not odometry");
        };
        assert_eq!(m.time_usec, 1_234_567);
        assert_eq!((m.x, m.y, m.z), (1.5, -2.0, -10.0));
        assert_eq!(m.q, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!((m.vx, m.yawspeed), (10.0, 0.25));
        assert_eq!(m.pose_covariance[0], 4.0);
        assert_eq!(m.frame_id, apm::MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(m.child_frame_id, apm::MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!(
            m.estimator_type,
            apm::MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO
        );
        assert_eq!((m.reset_counter, m.quality), (3, 80));
        o.stack = crate::autopilot::Stack::ArduPilot;
        let MavMessage::ODOMETRY(m) = wire(&odometry(&o)) else {
            panic!("not odometry");
        };
        assert_eq!(m.frame_id, apm::MavFrame::MAV_FRAME_LOCAL_FRD);
        assert_eq!((m.x, m.y, m.z), (1.5, -2.0, -10.0));
    }

    #[test]
    fn vision_messages_round_trip() {
        let cov = [0.5f32; COVARIANCE_6X6_LEN];
        let msg = vision_position_estimate(
            42,
            &Vector3::new(1.0, 2.0, 3.0),
            &Vector3::new(0.1, 0.2, 0.3),
            cov,
            7,
        );
        let MavMessage::VISION_POSITION_ESTIMATE(v) = wire(&msg) else {
            panic!("not vision position");
        };
        assert_eq!((v.usec, v.x, v.y, v.z), (42, 1.0, 2.0, 3.0));
        assert_eq!((v.roll, v.pitch, v.yaw), (0.1, 0.2, 0.3));
        assert_eq!((v.covariance[20], v.reset_counter), (0.5, 7));
        let c = Matrix3::new(1.0, 0.1, 0.2, 0.1, 2.0, 0.3, 0.2, 0.3, 3.0);
        let msg = vision_speed_estimate(43, &Vector3::new(4.0, 5.0, 6.0), &c, 8);
        let MavMessage::VISION_SPEED_ESTIMATE(v) = wire(&msg) else {
            panic!("not vision speed");
        };
        assert_eq!(
            (v.usec, v.x, v.y, v.z, v.reset_counter),
            (43, 4.0, 5.0, 6.0, 8)
        );
        assert_eq!(v.covariance, [1.0, 0.1, 0.2, 0.1, 2.0, 0.3, 0.2, 0.3, 3.0]);
    }

    #[test]
    fn gps_input_scales_degrees_e7() {
        let g = GpsInput {
            time_usec: 5,
            time_week: 2300,
            time_week_ms: 123_456,
            lat_rad: 47.123_456_7f64.to_radians(),
            lon_rad: (-8.5f64).to_radians(),
            alt_msl_m: 432.1,
            vel_ned_mps: Vector3::new(1.0, -2.0, 0.5),
            horiz_accuracy_m: 1.5,
            vert_accuracy_m: 2.5,
            speed_accuracy_mps: 0.3,
            hdop: 0.8,
            vdop: 1.2,
            satellites_visible: 12,
            fix_type: 3,
            gps_id: 0,
        };
        let MavMessage::GPS_INPUT(m) = wire(&gps_input(&g)) else {
            panic!("not gps_input");
        };
        assert_eq!((m.lat, m.lon), (471_234_567, -85_000_000));
        assert_eq!(m.fix_type, apm::GpsFixType::GPS_FIX_TYPE_3D_FIX);
        assert_eq!((m.time_week, m.time_week_ms), (2300, 123_456));
        assert_eq!((m.vn, m.ve, m.vd), (1.0, -2.0, 0.5));
        assert_eq!((m.horiz_accuracy, m.satellites_visible), (1.5, 12));
        assert!(m.ignore_flags.is_empty());
        assert_eq!(deg_e7(f64::NAN), 0);
        assert_eq!(deg_e7(1e9), i32::MAX);
    }

    #[test]
    fn estimator_status_flags_have_mavlink_bits() {
        let flags = EstimatorFlags {
            attitude: true,
            velocity_horiz: true,
            pos_horiz_abs: true,
            gps_glitch: true,
            ..EstimatorFlags::default()
        };
        assert_eq!(flags.bits(), 1 | 2 | 16 | 1024);
        let s = EstimatorStatus {
            time_usec: 9,
            vel_ratio: 0.1,
            pos_horiz_ratio: 0.2,
            pos_vert_ratio: 0.3,
            pos_horiz_accuracy_m: 1.25,
            pos_vert_accuracy_m: 2.5,
            flags,
        };
        let MavMessage::ESTIMATOR_STATUS(m) = wire(&estimator_status(&s)) else {
            panic!("not estimator_status");
        };
        assert_eq!(m.flags.bits(), flags.bits());
        assert_eq!((m.pos_horiz_accuracy, m.pos_vert_accuracy), (1.25, 2.5));
        assert_eq!(
            (m.vel_ratio, m.pos_horiz_ratio, m.pos_vert_ratio),
            (0.1, 0.2, 0.3)
        );
        assert_eq!(m.time_usec, 9);
    }

    #[test]
    #[allow(deprecated)]
    fn timesync_and_request_data_stream() {
        let MavMessage::TIMESYNC(t) = wire(&timesync_request(123, 1, 1)) else {
            panic!("not timesync");
        };
        assert_eq!((t.tc1, t.ts1, t.target_system), (0, 123, 1));
        let MavMessage::TIMESYNC(t) = wire(&timesync_response(999, 123, 1, 0)) else {
            panic!("not timesync");
        };
        assert_eq!((t.tc1, t.ts1), (999, 123));
        let msg = request_data_stream(1, 1, DataStream::RawSensors, 200, true);
        let MavMessage::REQUEST_DATA_STREAM(r) = wire(&msg) else {
            panic!("not request_data_stream");
        };
        assert_eq!(r.req_stream_id as u8, 1);
        assert_eq!((r.req_message_rate, r.start_stop), (200, 1));
        let msg = request_data_stream(1, 1, DataStream::ExtendedStatus, 5, false);
        let MavMessage::REQUEST_DATA_STREAM(r) = wire(&msg) else {
            panic!("not request_data_stream");
        };
        assert_eq!((r.req_stream_id as u8, r.start_stop), (2, 0));
    }
}
