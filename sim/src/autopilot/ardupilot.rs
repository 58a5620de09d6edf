//! What the ArduPilot flavour streams, and its stream groups.
//!
//! ArduPilot streams nothing but HEARTBEAT on a link until asked: the
//! companion sends REQUEST_DATA_STREAM for a group (the `SRn_*` parameters'
//! groups) or SET_MESSAGE_INTERVAL per message. The groups below are
//! ArduPilot's `STREAM_*_msgs` tables restricted to the messages emulated here.

use super::streams::{Interval, Msg, Streams};

/// `MAV_DATA_STREAM_ALL`.
pub const STREAM_ALL: u8 = 0;
/// `MAV_DATA_STREAM_RAW_SENSORS`: RAW_IMU, SCALED_IMU2 (and SCALED_IMU3,
/// SCALED_PRESSURE*, not emulated).
pub const STREAM_RAW_SENSORS: u8 = 1;
/// `MAV_DATA_STREAM_EXTENDED_STATUS`: SYS_STATUS, GPS_RAW_INT (and …).
pub const STREAM_EXTENDED_STATUS: u8 = 2;
/// `MAV_DATA_STREAM_EXTRA1`: ATTITUDE, SIMSTATE (and AHRS2, PID_TUNING).
pub const STREAM_EXTRA1: u8 = 10;
/// `MAV_DATA_STREAM_EXTRA2`: VFR_HUD.
pub const STREAM_EXTRA2: u8 = 11;
/// `MAV_DATA_STREAM_EXTRA3`: SYSTEM_TIME, EKF_STATUS_REPORT (and AHRS,
/// VIBRATION, …).
pub const STREAM_EXTRA3: u8 = 12;

/// The emulated members of stream group `stream_id` (`MAV_DATA_STREAM`);
/// empty for groups with no emulated member. SCALED_IMU is in no group
/// (SET_MESSAGE_INTERVAL only), as in ArduPilot.
pub fn group(stream_id: u8) -> &'static [Msg] {
    match stream_id {
        STREAM_ALL => &[
            Msg::RawImu,
            Msg::ScaledImu2,
            Msg::GpsRawInt,
            Msg::Attitude,
            Msg::Simstate,
            Msg::SystemTime,
            Msg::EkfStatusReport,
            Msg::VfrHud,
            Msg::SysStatus,
        ],
        STREAM_RAW_SENSORS => &[Msg::RawImu, Msg::ScaledImu2],
        STREAM_EXTENDED_STATUS => &[Msg::SysStatus, Msg::GpsRawInt],
        STREAM_EXTRA1 => &[Msg::Attitude, Msg::Simstate],
        STREAM_EXTRA2 => &[Msg::VfrHud],
        STREAM_EXTRA3 => &[Msg::SystemTime, Msg::EkfStatusReport],
        _ => &[],
    }
}

/// ArduPilot's default for `msg` (what interval 0 restores): HEARTBEAT at
/// 1 Hz, everything else off.
pub fn default_interval(msg: Msg) -> Interval {
    match msg {
        Msg::Heartbeat => Interval::Us(1_000_000),
        _ => Interval::Off,
    }
}

/// True for the messages the ArduPilot flavour can send.
pub fn supports(msg: Msg) -> bool {
    matches!(
        msg,
        Msg::Heartbeat
            | Msg::RawImu
            | Msg::ScaledImu
            | Msg::ScaledImu2
            | Msg::GpsRawInt
            | Msg::Attitude
            | Msg::SystemTime
            | Msg::Simstate
            | Msg::EkfStatusReport
            | Msg::VfrHud
            | Msg::SysStatus
    )
}

/// ArduPilot at boot: HEARTBEAT only.
pub fn default_streams(streams: &mut Streams) {
    for m in Msg::ALL {
        streams.set(m, default_interval(m));
    }
}

/// Applies REQUEST_DATA_STREAM: every member of the group at `rate_hz`
/// (interval ⌊1000 / rate⌋ ms), or off when `start` is false or the rate 0.
/// Returns the members changed.
pub fn request_data_stream(
    streams: &mut Streams,
    stream_id: u8,
    rate_hz: u16,
    start: bool,
) -> &'static [Msg] {
    let interval = if start && rate_hz > 0 {
        Interval::Us(1000 * (1000 / u64::from(rate_hz)).max(1))
    } else {
        Interval::Off
    };
    let members = group(stream_id);
    for &m in members {
        streams.set(m, interval);
    }
    members
}
