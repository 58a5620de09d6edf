//! What the PX4 flavour streams, and how it answers stream requests.
//!
//! PX4 streams on its onboard link (`MAV_x_MODE` = Onboard, the mode of a
//! companion-computer link) without being asked. The defaults below are
//! that mode's `configure_stream_local` rates in `mavlink_main.cpp`,
//! restricted to the messages emulated here.

use super::streams::{Interval, Msg, Streams};

/// PX4's onboard-link default for `msg` (what interval 0 restores).
pub fn default_interval(msg: Msg) -> Interval {
    match msg {
        Msg::Heartbeat => Interval::Us(1_000_000),
        Msg::HighresImu => Interval::Us(20_000),
        Msg::Attitude => Interval::Us(10_000),
        Msg::GpsRawInt => Interval::EveryUpdate,
        Msg::SystemTime => Interval::Us(1_000_000),
        Msg::Timesync => Interval::Us(100_000),
        _ => Interval::Off,
    }
}

/// True for the messages the PX4 flavour can send (others are answered
/// `MAV_RESULT_DENIED`: PX4 has no such stream).
pub fn supports(msg: Msg) -> bool {
    matches!(
        msg,
        Msg::Heartbeat
            | Msg::HighresImu
            | Msg::ScaledImu
            | Msg::Attitude
            | Msg::GpsRawInt
            | Msg::SystemTime
            | Msg::Timesync
    )
}

/// The streams PX4 starts with on an onboard link: HEARTBEAT 1 Hz,
/// HIGHRES_IMU 50 Hz, ATTITUDE 100 Hz, GPS_RAW_INT on every new fix,
/// SYSTEM_TIME 1 Hz, TIMESYNC 10 Hz.
pub fn default_streams(streams: &mut Streams) {
    for m in Msg::ALL {
        streams.set(m, default_interval(m));
    }
}
