//! Message streams and the two flight stacks' rules for when a stream is due.
//!
//! Both stacks decide at their main-loop ticks, which here are the simulated
//! IMU samples (and, for PX4's GPS_RAW_INT, the GPS arrivals). Times are the
//! autopilot's boot clock, µs.
//!
//! **PX4** (`MavlinkStream::update` in `src/modules/mavlink/mavlink_stream.cpp`):
//! a stream with interval `I` sends at the first update with
//! `dt = t − last_sent > I − margin` (margin = 3/10 of the MAVLink main-loop
//! delay; 450 µs for the 1.5 ms loop of a fast link), then sets `last_sent
//! += I` if `dt < 1.5 I`, else `last_sent = t`. The first branch keeps the
//! average rate exact when samples fall between deadlines; the second stops
//! bursts after a pause. On PX4 SITL's 4 ms IMU grid this makes asking for
//! 200 Hz (I = 5 ms) yield **125 Hz**: the first sample after 5 ms is at
//! 8 ms, and 8 ms ≥ 1.5 × 5 ms, so the schedule restarts from the send
//! time every time and never catches up — every second sample is sent.
//! Asking 250 Hz or more yields every sample (250 Hz); 100 Hz yields 100 Hz
//! (sends alternate 12 ms / 8 ms apart); 150 Hz yields 150 Hz. On a 5 ms grid
//! (a 200 Hz scenario IMU) 200 Hz yields 200 Hz and 150 Hz yields 100 Hz.
//! [`px4_effective_rate_hz`] computes the rate for any grid.
//!
//! **ArduPilot** (`GCS_MAVLINK::update_send`, deferred-message buckets): a
//! message with interval `I` (whole ms) is due when `now_ms − last_sent_ms
//! ≥ I`, then `last_sent_ms = now_ms`: intervals that are not a multiple of
//! the loop period lose rate (30 Hz on a 5 ms loop gives 28.6 Hz). Intervals
//! below 5 ms are raised to 5 ms: the main loop delivers IMU messages evenly
//! only up to 200 Hz.

use std::fmt;

/// A message the emulated autopilots can stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Msg {
    /// HEARTBEAT (0).
    Heartbeat,
    /// SYSTEM_TIME (2).
    SystemTime,
    /// TIMESYNC (111), PX4's own requests.
    Timesync,
    /// HIGHRES_IMU (105).
    HighresImu,
    /// RAW_IMU (27).
    RawImu,
    /// SCALED_IMU (26).
    ScaledImu,
    /// SCALED_IMU2 (116).
    ScaledImu2,
    /// ATTITUDE (30).
    Attitude,
    /// GPS_RAW_INT (24).
    GpsRawInt,
    /// SIMSTATE (164).
    Simstate,
    /// EKF_STATUS_REPORT (193).
    EkfStatusReport,
    /// VFR_HUD (74).
    VfrHud,
    /// SYS_STATUS (1).
    SysStatus,
}

impl Msg {
    /// Every message, in index order.
    pub const ALL: [Msg; 13] = [
        Msg::Heartbeat,
        Msg::SystemTime,
        Msg::Timesync,
        Msg::HighresImu,
        Msg::RawImu,
        Msg::ScaledImu,
        Msg::ScaledImu2,
        Msg::Attitude,
        Msg::GpsRawInt,
        Msg::Simstate,
        Msg::EkfStatusReport,
        Msg::VfrHud,
        Msg::SysStatus,
    ];

    /// The MAVLink message id.
    pub fn id(self) -> u32 {
        match self {
            Msg::Heartbeat => 0,
            Msg::SystemTime => 2,
            Msg::Timesync => 111,
            Msg::HighresImu => 105,
            Msg::RawImu => 27,
            Msg::ScaledImu => 26,
            Msg::ScaledImu2 => 116,
            Msg::Attitude => 30,
            Msg::GpsRawInt => 24,
            Msg::Simstate => 164,
            Msg::EkfStatusReport => 193,
            Msg::VfrHud => 74,
            Msg::SysStatus => 1,
        }
    }

    /// The message for a MAVLink id, if emulated.
    pub fn from_id(id: u32) -> Option<Msg> {
        Msg::ALL.into_iter().find(|m| m.id() == id)
    }

    /// The MAVLink message name.
    pub fn name(self) -> &'static str {
        match self {
            Msg::Heartbeat => "HEARTBEAT",
            Msg::SystemTime => "SYSTEM_TIME",
            Msg::Timesync => "TIMESYNC",
            Msg::HighresImu => "HIGHRES_IMU",
            Msg::RawImu => "RAW_IMU",
            Msg::ScaledImu => "SCALED_IMU",
            Msg::ScaledImu2 => "SCALED_IMU2",
            Msg::Attitude => "ATTITUDE",
            Msg::GpsRawInt => "GPS_RAW_INT",
            Msg::Simstate => "SIMSTATE",
            Msg::EkfStatusReport => "EKF_STATUS_REPORT",
            Msg::VfrHud => "VFR_HUD",
            Msg::SysStatus => "SYS_STATUS",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Msg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How often a stream sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interval {
    /// Not sent.
    Off,
    /// Every new sample (PX4's "unlimited" rate).
    EveryUpdate,
    /// At most once per this many µs (the stack's rule decides exactly when).
    Us(u64),
}

impl Interval {
    /// The interval of a rate in Hz (non-positive: off).
    pub fn from_hz(hz: f64) -> Interval {
        if hz.is_finite() && hz > 0.0 {
            Interval::Us((1e6 / hz).round().max(1.0) as u64)
        } else {
            Interval::Off
        }
    }

    /// The nominal rate, Hz (`None` for every update, 0 when off).
    pub fn nominal_hz(self) -> Option<f64> {
        match self {
            Interval::Off => Some(0.0),
            Interval::EveryUpdate => None,
            Interval::Us(us) => Some(1e6 / us as f64),
        }
    }
}

/// Which stack's scheduling rule a stream follows (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    /// PX4's `MavlinkStream::update`.
    Px4,
    /// ArduPilot's deferred-message buckets (ms, reset to now, ≥ 5 ms).
    ArduPilot,
}

/// PX4's margin: 3/10 of a 1.5 ms MAVLink main-loop delay, µs.
pub const PX4_MARGIN_US: u64 = 450;
/// ArduPilot's shortest interval, ms (200 Hz).
pub const ARDUPILOT_MIN_INTERVAL_MS: u64 = 5;

/// One stream's schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream {
    /// The interval in force.
    pub interval: Interval,
    last_sent: Option<u64>,
}

impl Stream {
    /// A stream with `interval` that has not sent yet.
    pub fn new(interval: Interval) -> Self {
        Self {
            interval,
            last_sent: None,
        }
    }

    /// Whether to send at update time `t_us` (boot clock) under `rule`;
    /// updates the schedule when it says yes.
    pub fn due(&mut self, rule: Rule, t_us: u64) -> bool {
        let iv = match self.interval {
            Interval::Off => return false,
            Interval::EveryUpdate => return true,
            Interval::Us(iv) => iv,
        };
        match rule {
            Rule::Px4 => {
                let Some(last) = self.last_sent else {
                    self.last_sent = Some(t_us);
                    return true;
                };
                let dt = t_us.saturating_sub(last);
                if dt + PX4_MARGIN_US > iv {
                    // `(int64_t)(1.5f * interval) > dt`
                    self.last_sent = Some(if iv + iv / 2 > dt { last + iv } else { t_us });
                    true
                } else {
                    false
                }
            }
            Rule::ArduPilot => {
                let now_ms = t_us / 1000;
                let iv_ms = (iv / 1000).max(ARDUPILOT_MIN_INTERVAL_MS);
                match self.last_sent {
                    Some(last) if now_ms.saturating_sub(last) < iv_ms => false,
                    _ => {
                        self.last_sent = Some(now_ms);
                        true
                    }
                }
            }
        }
    }
}

/// The streams of one autopilot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Streams {
    rule: Rule,
    streams: [Stream; Msg::ALL.len()],
}

impl Streams {
    /// All streams off, under `rule`.
    pub fn new(rule: Rule) -> Self {
        Self {
            rule,
            streams: [Stream::new(Interval::Off); Msg::ALL.len()],
        }
    }

    /// The rule.
    pub fn rule(&self) -> Rule {
        self.rule
    }

    /// Sets `msg`'s interval (its schedule carries on from its last send).
    pub fn set(&mut self, msg: Msg, interval: Interval) {
        self.streams[msg.index()].interval = interval;
    }

    /// The interval of `msg`.
    pub fn interval(&self, msg: Msg) -> Interval {
        self.streams[msg.index()].interval
    }

    /// Whether `msg` is due at `t_us` (boot clock); see [`Stream::due`].
    pub fn due(&mut self, msg: Msg, t_us: u64) -> bool {
        let rule = self.rule;
        self.streams[msg.index()].due(rule, t_us)
    }

    /// The streams that are on, with their intervals.
    pub fn active(&self) -> Vec<(Msg, Interval)> {
        Msg::ALL
            .into_iter()
            .map(|m| (m, self.interval(m)))
            .filter(|(_, i)| *i != Interval::Off)
            .collect()
    }
}

/// The long-run rate, Hz, at which PX4 sends a stream of `requested_hz` when
/// its data arrives on a `grid_hz` grid (simulated over 10 s of updates).
pub fn px4_effective_rate_hz(requested_hz: f64, grid_hz: f64) -> f64 {
    effective_rate_hz(Rule::Px4, requested_hz, grid_hz)
}

/// The long-run rate, Hz, of a stream of `requested_hz` under `rule` with
/// updates on a `grid_hz` grid (simulated over 10 s of updates).
pub fn effective_rate_hz(rule: Rule, requested_hz: f64, grid_hz: f64) -> f64 {
    let mut s = Stream::new(Interval::from_hz(requested_hz));
    let n = (10.0 * grid_hz).round() as u64;
    let sent = (0..n)
        .filter(|k| s.due(rule, 10_000_000 + k * 1_000_000 / grid_hz.max(1.0) as u64))
        .count();
    sent as f64 / 10.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_on_the_4ms_grid() {
        // PX4 SITL's IMU grid (250 Hz).
        let r = |hz| px4_effective_rate_hz(hz, 250.0);
        assert_eq!(r(200.0), 125.0);
        assert_eq!(r(250.0), 250.0);
        assert_eq!(r(400.0), 250.0);
        assert_eq!(r(100.0), 100.0);
        assert!((r(150.0) - 150.0).abs() <= 0.2);
        assert_eq!(r(50.0), 50.0);
        assert_eq!(r(1.0), 1.0);
    }

    #[test]
    fn px4_on_a_5ms_grid() {
        let r = |hz| px4_effective_rate_hz(hz, 200.0);
        assert_eq!(r(200.0), 200.0);
        assert_eq!(r(150.0), 100.0);
        assert_eq!(r(100.0), 100.0);
        assert_eq!(r(50.0), 50.0);
        assert_eq!(r(30.0), 30.0);
    }

    #[test]
    fn ardupilot_caps_at_200_hz_and_resets_to_now() {
        let r = |hz, grid| effective_rate_hz(Rule::ArduPilot, hz, grid);
        assert_eq!(r(400.0, 400.0), 200.0);
        assert_eq!(r(200.0, 200.0), 200.0);
        assert_eq!(r(50.0, 200.0), 50.0);
        // 33 ms on a 5 ms loop: every 35 ms.
        assert!((r(30.0, 200.0) - 1000.0 / 35.0).abs() < 0.2);
    }

    #[test]
    fn every_update_and_off() {
        let mut s = Stream::new(Interval::EveryUpdate);
        assert!(s.due(Rule::Px4, 1) && s.due(Rule::Px4, 1));
        let mut s = Stream::new(Interval::Off);
        assert!(!s.due(Rule::ArduPilot, 1_000_000));
        assert_eq!(Interval::from_hz(0.0), Interval::Off);
        assert_eq!(Interval::from_hz(200.0), Interval::Us(5000));
        assert_eq!(Interval::Us(20_000).nominal_hz(), Some(50.0));
        for m in Msg::ALL {
            assert_eq!(Msg::from_id(m.id()), Some(m));
        }
        assert_eq!(Msg::from_id(9999), None);
        let mut st = Streams::new(Rule::Px4);
        st.set(Msg::Attitude, Interval::Us(10_000));
        assert_eq!(st.active(), vec![(Msg::Attitude, Interval::Us(10_000))]);
    }
}
