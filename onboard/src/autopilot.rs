//! Autopilot detection from HEARTBEAT and sensor-stream set-up and
//! supervision (pure: times are given, messages are returned to be sent).
//!
//! * [`detect`]: the first HEARTBEAT whose `autopilot` is not
//!   `MAV_AUTOPILOT_INVALID` and whose type is not a GCS or companion
//!   computer names the autopilot (PX4, ArduPilot or other).
//! * [`StreamPlan::for_autopilot`]: which IMU and GPS messages to ask for and
//!   at what interval. PX4 places HIGHRES_IMU on its IMU's 4 ms grid: asking
//!   200 Hz yields 100 Hz, asking ≥ 250 Hz about 240 Hz; with
//!   [`StreamConfig::px4_imu_grid`] the interval is rounded down to a
//!   multiple of 4 ms (200 Hz → 4 ms). ArduPilot gets RAW_IMU (µs stamps,
//!   IMU 0) and streams nothing but HEARTBEAT until asked.
//! * [`StreamSupervisor`]: sends MAV_CMD_SET_MESSAGE_INTERVAL once the
//!   autopilot is known, re-sends it while a stream delivers less than half
//!   its rate, falls back to REQUEST_DATA_STREAM on ArduPilot when a request
//!   is refused or does not help, and warns when a delivered rate (sliding
//!   window) falls short of what was asked.

use std::collections::HashMap;

use mavins_link::dialect::{self as apm, MavAutopilot, MavResult, MavType};
use mavins_link::outbound::{self, DataStream, MessageInterval};
use mavins_link::{MavHeader, MavMessage};
use serde::Serialize;

use crate::config::{GpsMessage, ImuMessage, StreamConfig};
use crate::rates::RateMeter;

/// HIGHRES_IMU message id.
pub const MSG_HIGHRES_IMU: u32 = 105;
/// RAW_IMU message id.
pub const MSG_RAW_IMU: u32 = 27;
/// SCALED_IMU message id.
pub const MSG_SCALED_IMU: u32 = 26;
/// SCALED_IMU2 message id.
pub const MSG_SCALED_IMU2: u32 = 116;
/// SCALED_IMU3 message id.
pub const MSG_SCALED_IMU3: u32 = 129;
/// GPS_RAW_INT message id.
pub const MSG_GPS_RAW_INT: u32 = 24;
/// GPS2_RAW message id.
pub const MSG_GPS2_RAW: u32 = 124;
/// ATTITUDE message id.
pub const MSG_ATTITUDE: u32 = 30;
/// PX4's sensor grid for HIGHRES_IMU, µs.
pub const PX4_IMU_GRID_US: u32 = 4_000;

/// The flight stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum AutopilotKind {
    /// PX4 (`MAV_AUTOPILOT_PX4`).
    Px4,
    /// ArduPilot (`MAV_AUTOPILOT_ARDUPILOTMEGA`).
    ArduPilot,
    /// Anything else that is an autopilot (the `autopilot` field as sent).
    Other(u8),
}

/// The autopilot we attach to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Autopilot {
    /// Its system id.
    pub system_id: u8,
    /// Its component id (normally 1).
    pub component_id: u8,
    /// The flight stack.
    pub kind: AutopilotKind,
    /// HEARTBEAT `type` as sent.
    pub mav_type: u8,
}

impl Autopilot {
    /// The manoeuvre library's vehicle kind for its HEARTBEAT `type`:
    /// fixed-wing (1) flies the fixed-wing catalogue, ground rovers and
    /// boats (10, 11) the rover's, everything else (multirotors, helicopters,
    /// VTOLs, which hover) the multirotor's.
    pub fn vehicle_kind(&self) -> mavins_core::maneuver::VehicleKind {
        use mavins_core::maneuver::VehicleKind;
        match self.mav_type {
            1 => VehicleKind::Fixedwing,
            10 | 11 => VehicleKind::Rover,
            _ => VehicleKind::Multirotor,
        }
    }

    /// The stack whose receivers our estimates are built for (ODOMETRY's
    /// frame label): ArduPilot's, else PX4's (the MAVLink standard's).
    pub fn receiver_stack(&self) -> mavins_link::autopilot::Stack {
        match self.kind {
            AutopilotKind::ArduPilot => mavins_link::autopilot::Stack::ArduPilot,
            _ => mavins_link::autopilot::Stack::Px4,
        }
    }

    /// The `autopilot` field value for decoding (RAW_IMU scaling).
    pub fn mav_autopilot(&self) -> MavAutopilot {
        match self.kind {
            AutopilotKind::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            AutopilotKind::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            AutopilotKind::Other(_) => MavAutopilot::MAV_AUTOPILOT_GENERIC,
        }
    }
}

/// The autopilot a HEARTBEAT announces, if it is one (and has system id
/// `want_sysid`, unless that is 0).
pub fn detect(header: &MavHeader, msg: &MavMessage, want_sysid: u8) -> Option<Autopilot> {
    let MavMessage::HEARTBEAT(hb) = msg else {
        return None;
    };
    let sysid = u8::try_from(header.system_id).ok()?;
    if want_sysid != 0 && sysid != want_sysid {
        return None;
    }
    if matches!(
        hb.mavtype,
        MavType::MAV_TYPE_GCS
            | MavType::MAV_TYPE_ONBOARD_CONTROLLER
            | MavType::MAV_TYPE_GIMBAL
            | MavType::MAV_TYPE_CAMERA
            | MavType::MAV_TYPE_ADSB
            | MavType::MAV_TYPE_ODID
    ) {
        return None;
    }
    let kind = match hb.autopilot {
        MavAutopilot::MAV_AUTOPILOT_INVALID => return None,
        MavAutopilot::MAV_AUTOPILOT_PX4 => AutopilotKind::Px4,
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => AutopilotKind::ArduPilot,
        other => AutopilotKind::Other(other as u8),
    };
    Some(Autopilot {
        system_id: sysid,
        component_id: header.component_id,
        kind,
        mav_type: hb.mavtype as u8,
    })
}

/// SCALED_IMU's interval when asked for EKF2's biases (`[streams]
/// px4_ekf2_bias` `auto` or `restore`), µs: 50 Hz, on PX4's 4 ms grid.
pub const PX4_SCALED_IMU_INTERVAL_US: u32 = 20_000;

/// The IMU stream the estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ImuChoice {
    /// Message id.
    pub msg_id: u32,
    /// IMU instance (0-based, as `DecodedImu::imu_index`).
    pub index: u8,
}

/// One requested stream.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StreamRequest {
    /// MAVLink message id.
    pub msg_id: u32,
    /// Message name.
    pub name: &'static str,
    /// Interval requested, µs.
    pub interval_us: u32,
    /// Rate expected from that interval, Hz.
    pub expected_hz: f64,
}

/// What to ask a given autopilot for.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamPlan {
    /// The IMU stream used.
    pub imu: ImuChoice,
    /// The GPS receiver index used (0 GPS_RAW_INT, 1 GPS2_RAW).
    pub gps_index: u8,
    /// SET_MESSAGE_INTERVAL requests: IMU first, then GPS, then ATTITUDE
    /// (when asked).
    pub requests: Vec<StreamRequest>,
    /// REQUEST_DATA_STREAM fallback (ArduPilot only): stream group and rate.
    pub data_streams: Vec<(DataStream, u16)>,
    /// What fitting the streams into the link changed
    /// ([`StreamConfig::link_bytes_per_s`]), one warning each.
    pub link_notes: Vec<LinkNote>,
}

/// One change made to fit the streams into a slow link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkNote {
    /// For the ground station: at most 50 bytes.
    pub statustext: String,
    /// For the log: what, why, and what to change.
    pub detail: String,
}

/// Lowest IMU rate the link fitting asks for, Hz (below it the estimator
/// flags the stream as too slow anyway; asking less would only hide it).
pub const MIN_FITTED_IMU_HZ: f64 = 10.0;

/// Bytes/s that `r` takes on the link: its whole frame at its rate.
fn stream_bytes_per_s(r: &StreamRequest) -> f64 {
    let frame = mavins_link::frame::stream_frame_len(r.msg_id).unwrap_or(0);
    frame as f64 * 1e6 / f64::from(r.interval_us.max(1))
}

/// Fits `requests` (the IMU first) into `cfg.link_share` of
/// `cfg.link_bytes_per_s`: SCALED_IMU beside HIGHRES_IMU (PX4's EKF2
/// biases) is dropped first — pairing needs HIGHRES_IMU at PX4's
/// integration rate, 250 × 75 bytes/s, which a link this slow cannot
/// carry anyway — then the IMU interval is lengthened (onto PX4's 4 ms
/// grid when `px4_grid`), not below [`MIN_FITTED_IMU_HZ`]. Returns what
/// changed, for the operator.
fn fit_to_link(
    requests: &mut Vec<StreamRequest>,
    px4_grid: bool,
    cfg: &StreamConfig,
) -> Vec<LinkNote> {
    let mut notes = Vec::new();
    let Some(capacity) = cfg.link_bytes_per_s.filter(|c| *c > 0.0) else {
        return notes;
    };
    let budget = cfg.link_share * capacity;
    let total = |rs: &[StreamRequest]| rs.iter().map(stream_bytes_per_s).sum::<f64>();
    if total(requests) <= budget {
        return notes;
    }
    let link = format!(
        "link {capacity:.0} B/s ({:.0} % for our streams)",
        cfg.link_share * 100.0
    );
    if let Some(k) = requests
        .iter()
        .skip(1)
        .position(|r| r.msg_id == MSG_SCALED_IMU)
    {
        requests.remove(k + 1);
        notes.push(LinkNote {
            statustext: "INS: slow link: EKF2 biases left as sent".into(),
            detail: format!(
                "{link}: SCALED_IMU not asked, PX4's EKF2 biases stay subtracted in HIGHRES_IMU as sent (restoring them needs HIGHRES_IMU at PX4's integration rate)"
            ),
        });
    }
    let others = total(&requests[1..]);
    let Some(imu) = requests.first_mut() else {
        return notes;
    };
    let frame = mavins_link::frame::stream_frame_len(imu.msg_id).unwrap_or(1) as f64;
    let asked_hz = imu.expected_hz;
    if stream_bytes_per_s(imu) + others <= budget {
        return notes;
    }
    let fits_hz = ((budget - others) / frame).max(MIN_FITTED_IMU_HZ);
    let mut interval = (1e6 / fits_hz).ceil().min(f64::from(u32::MAX)) as u32;
    if px4_grid {
        interval = interval.div_ceil(PX4_IMU_GRID_US) * PX4_IMU_GRID_US;
    }
    imu.interval_us = interval.max(imu.interval_us);
    imu.expected_hz = 1e6 / f64::from(imu.interval_us);
    notes.push(LinkNote {
        statustext: format!(
            "INS: slow link: {} {:.0} Hz of {asked_hz:.0}",
            imu.name, imu.expected_hz
        ),
        detail: format!(
            "{link}: {} asked at {:.0} Hz instead of {asked_hz:.0} Hz; a faster link (921600 baud) carries it in full",
            imu.name, imu.expected_hz
        ),
    });
    notes
}

fn imu_name(msg_id: u32) -> &'static str {
    match msg_id {
        MSG_HIGHRES_IMU => "HIGHRES_IMU",
        MSG_RAW_IMU => "RAW_IMU",
        MSG_SCALED_IMU => "SCALED_IMU",
        MSG_SCALED_IMU2 => "SCALED_IMU2",
        _ => "SCALED_IMU3",
    }
}

impl StreamPlan {
    /// The plan for `kind` under `cfg`.
    pub fn for_autopilot(kind: AutopilotKind, cfg: &StreamConfig) -> Self {
        let (msg_id, index) = match cfg.imu_message {
            ImuMessage::Auto => match kind {
                AutopilotKind::ArduPilot => (MSG_RAW_IMU, 0),
                _ => (MSG_HIGHRES_IMU, cfg.imu_index),
            },
            ImuMessage::HighresImu => (MSG_HIGHRES_IMU, cfg.imu_index),
            ImuMessage::RawImu => (MSG_RAW_IMU, cfg.imu_index),
            ImuMessage::ScaledImu => (MSG_SCALED_IMU, 0),
            ImuMessage::ScaledImu2 => (MSG_SCALED_IMU2, 1),
            ImuMessage::ScaledImu3 => (MSG_SCALED_IMU3, 2),
        };
        let mut imu_interval = interval_us(cfg.imu_rate_hz);
        if kind == AutopilotKind::Px4 && cfg.px4_imu_grid && msg_id == MSG_HIGHRES_IMU {
            imu_interval = (imu_interval / PX4_IMU_GRID_US).max(1) * PX4_IMU_GRID_US;
        }
        let (gps_id, gps_index, gps_name) = match cfg.gps_message {
            GpsMessage::GpsRawInt => (MSG_GPS_RAW_INT, 0, "GPS_RAW_INT"),
            GpsMessage::Gps2Raw => (MSG_GPS2_RAW, 1, "GPS2_RAW"),
        };
        // Asked at twice the receiver's rate: a stream's interval rule drops
        // a fix that arrives a little early (PX4 lost one in five at the
        // receiver's own rate, `mavins-sim eval demo`); ArduPilot repeats
        // fixes instead, dropped as duplicates by their time.
        let gps_interval = interval_us(2.0 * cfg.gps_rate_hz);
        let requests = vec![
            StreamRequest {
                msg_id,
                name: imu_name(msg_id),
                interval_us: imu_interval,
                expected_hz: 1e6 / f64::from(imu_interval),
            },
            StreamRequest {
                msg_id: gps_id,
                name: gps_name,
                interval_us: gps_interval,
                expected_hz: cfg.gps_rate_hz,
            },
        ];
        let mut requests = requests;
        if kind == AutopilotKind::Px4
            && cfg.px4_ekf2_bias.mode().is_some()
            && msg_id == MSG_HIGHRES_IMU
        {
            requests.push(StreamRequest {
                msg_id: MSG_SCALED_IMU,
                name: "SCALED_IMU",
                interval_us: PX4_SCALED_IMU_INTERVAL_US,
                expected_hz: 1e6 / f64::from(PX4_SCALED_IMU_INTERVAL_US),
            });
        }
        if cfg.attitude_rate_hz > 0.0 {
            let interval = interval_us(cfg.attitude_rate_hz);
            requests.push(StreamRequest {
                msg_id: MSG_ATTITUDE,
                name: "ATTITUDE",
                interval_us: interval,
                expected_hz: 1e6 / f64::from(interval),
            });
        }
        let px4_grid = kind == AutopilotKind::Px4 && cfg.px4_imu_grid && msg_id == MSG_HIGHRES_IMU;
        let link_notes = fit_to_link(&mut requests, px4_grid, cfg);
        let imu_hz = requests.first().map_or(cfg.imu_rate_hz, |r| r.expected_hz);
        let data_streams = if kind == AutopilotKind::ArduPilot {
            let mut d = vec![
                (
                    DataStream::RawSensors,
                    imu_hz.round().clamp(1.0, 400.0) as u16,
                ),
                (
                    DataStream::ExtendedStatus,
                    (2.0 * cfg.gps_rate_hz).round().clamp(1.0, 50.0) as u16,
                ),
            ];
            if cfg.attitude_rate_hz > 0.0 {
                d.push((
                    DataStream::Extra1,
                    cfg.attitude_rate_hz.round().clamp(1.0, 50.0) as u16,
                ));
            }
            d
        } else {
            Vec::new()
        };
        Self {
            imu: ImuChoice { msg_id, index },
            gps_index,
            requests,
            data_streams,
            link_notes,
        }
    }
}

fn interval_us(rate_hz: f64) -> u32 {
    (1e6 / rate_hz.max(1e-3))
        .round()
        .clamp(1.0, f64::from(u32::MAX)) as u32
}

/// What the supervisor wants done.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamAction {
    /// Send this message to the autopilot.
    Send(Box<MavMessage>),
    /// Warn the operator (tracing + STATUSTEXT) with this text.
    Warn(String),
    /// A stream recovered (tracing only).
    Recovered(String),
}

#[derive(Debug, Clone)]
struct Tracked {
    req: StreamRequest,
    meter: RateMeter,
    requested_at_us: Option<u64>,
    requests_sent: u32,
    short: bool,
}

/// Delivered-rate report of one stream.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RateReport {
    /// Message name.
    pub name: &'static str,
    /// Rate expected, Hz.
    pub expected_hz: f64,
    /// Rate delivered over the window, Hz.
    pub delivered_hz: f64,
    /// Requests sent.
    pub requests_sent: u32,
}

/// Stream set-up and supervision for one autopilot; see the
/// [module documentation](self).
#[derive(Debug, Clone)]
pub struct StreamSupervisor {
    cfg: StreamConfig,
    autopilot: Autopilot,
    plan: StreamPlan,
    tracked: Vec<Tracked>,
    acks: HashMap<u8, u32>,
    refused: bool,
    fallback_sent_at_us: Option<u64>,
    fallback_count: u32,
    started_us: Option<u64>,
}

impl StreamSupervisor {
    /// A supervisor for `autopilot` under `cfg`.
    pub fn new(autopilot: Autopilot, cfg: &StreamConfig) -> Self {
        let plan = StreamPlan::for_autopilot(autopilot.kind, cfg);
        let tracked = plan
            .requests
            .iter()
            .map(|&req| Tracked {
                req,
                meter: RateMeter::new(cfg.rate_window_s),
                requested_at_us: None,
                requests_sent: 0,
                short: false,
            })
            .collect();
        Self {
            cfg: cfg.clone(),
            autopilot,
            plan,
            tracked,
            acks: HashMap::new(),
            refused: false,
            fallback_sent_at_us: None,
            fallback_count: 0,
            started_us: None,
        }
    }

    /// The plan in force.
    pub fn plan(&self) -> &StreamPlan {
        &self.plan
    }

    /// REQUEST_DATA_STREAM fallbacks sent.
    pub fn fallbacks_sent(&self) -> u32 {
        self.fallback_count
    }

    /// COMMAND_ACKs for SET_MESSAGE_INTERVAL seen, by `MAV_RESULT`.
    pub fn acks(&self) -> &HashMap<u8, u32> {
        &self.acks
    }

    /// A message from the autopilot with id `msg_id` arrived at `local_us`.
    pub fn on_message(&mut self, msg_id: u32, local_us: u64) {
        for t in &mut self.tracked {
            if t.req.msg_id == msg_id {
                t.meter.record(local_us);
            }
        }
    }

    /// A COMMAND_ACK arrived.
    pub fn on_ack(&mut self, ack: &apm::COMMAND_ACK_DATA) {
        if ack.command != apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL {
            return;
        }
        let n = self.acks.entry(ack.result as u8).or_insert(0);
        *n = n.saturating_add(1);
        if !matches!(
            ack.result,
            MavResult::MAV_RESULT_ACCEPTED | MavResult::MAV_RESULT_IN_PROGRESS
        ) {
            self.refused = true;
        }
    }

    /// Stops supervising the stream of `msg_id` (no more rate warnings or
    /// re-requests) and returns the request that turns it off, if it was
    /// supervised and streams are requested at all.
    pub fn stop_stream(&mut self, msg_id: u32) -> Option<MavMessage> {
        let before = self.tracked.len();
        self.tracked.retain(|t| t.req.msg_id != msg_id);
        self.plan.requests.retain(|r| r.msg_id != msg_id);
        if self.tracked.len() == before || !self.cfg.request_streams {
            return None;
        }
        let target = (self.autopilot.system_id, self.autopilot.component_id);
        outbound::set_message_interval(target.0, target.1, msg_id, MessageInterval::Disable).ok()
    }

    /// The autopilot rebooted: ask for everything again.
    pub fn restart(&mut self) {
        for t in &mut self.tracked {
            t.requested_at_us = None;
        }
        self.fallback_sent_at_us = None;
        self.refused = false;
    }

    /// Delivered rates now.
    pub fn rates(&mut self, now_us: u64) -> Vec<RateReport> {
        self.tracked
            .iter_mut()
            .map(|t| RateReport {
                name: t.req.name,
                expected_hz: t.req.expected_hz,
                delivered_hz: t.meter.rate_hz(now_us),
                requests_sent: t.requests_sent,
            })
            .collect()
    }

    /// Delivered rate of the IMU stream, Hz.
    pub fn imu_rate_hz(&mut self, now_us: u64) -> f64 {
        self.tracked
            .first_mut()
            .map_or(0.0, |t| t.meter.rate_hz(now_us))
    }

    /// Delivered rate of the GPS stream, Hz.
    pub fn gps_rate_hz(&mut self, now_us: u64) -> f64 {
        self.tracked
            .get_mut(1)
            .map_or(0.0, |t| t.meter.rate_hz(now_us))
    }

    /// Periodic step (call about once a second, and once right after
    /// detection): returns the messages to send and the warnings to raise.
    pub fn tick(&mut self, now_us: u64) -> Vec<StreamAction> {
        let mut out = Vec::new();
        self.started_us.get_or_insert(now_us);
        let rerequest_us = (self.cfg.rerequest_s * 1e6) as u64;
        let grace_us = (self.cfg.rate_warn_after_s * 1e6) as u64;
        let target = (self.autopilot.system_id, self.autopilot.component_id);
        let mut failing = false;
        for t in &mut self.tracked {
            let rate = t.meter.rate_hz(now_us);
            let prev_request = t.requested_at_us;
            let due = match t.requested_at_us {
                None => true,
                Some(at) => {
                    now_us.saturating_sub(at) >= rerequest_us && rate < 0.5 * t.req.expected_hz
                }
            };
            if due && t.requested_at_us.is_some() {
                failing = true;
            }
            if due && self.cfg.request_streams {
                if let Ok(msg) = outbound::set_message_interval(
                    target.0,
                    target.1,
                    t.req.msg_id,
                    MessageInterval::Every(std::time::Duration::from_micros(u64::from(
                        t.req.interval_us,
                    ))),
                ) {
                    out.push(StreamAction::Send(Box::new(msg)));
                    t.requests_sent += 1;
                }
                t.requested_at_us = Some(now_us);
            } else if due {
                t.requested_at_us = Some(now_us);
            }
            // Rate judgement after the grace period (from the previous request).
            let since_req = prev_request.map_or(0, |at| now_us.saturating_sub(at));
            let since_start = self.started_us.map_or(0, |s| now_us.saturating_sub(s));
            if since_start >= grace_us && since_req >= grace_us.min(rerequest_us) {
                let short = rate < self.cfg.rate_warn_fraction * t.req.expected_hz;
                if short && !t.short {
                    out.push(StreamAction::Warn(format!(
                        "{} {:.0} Hz < {:.0} Hz asked",
                        t.req.name, rate, t.req.expected_hz
                    )));
                } else if !short && t.short {
                    out.push(StreamAction::Recovered(format!(
                        "{} back to {:.0} Hz",
                        t.req.name, rate
                    )));
                }
                t.short = short;
            }
        }
        let fallback_due = self.cfg.request_data_stream_fallback
            && self.cfg.request_streams
            && !self.plan.data_streams.is_empty()
            && (self.refused || failing)
            && self
                .fallback_sent_at_us
                .is_none_or(|at| now_us.saturating_sub(at) >= rerequest_us);
        if fallback_due {
            for &(stream, rate) in &self.plan.data_streams {
                out.push(StreamAction::Send(Box::new(outbound::request_data_stream(
                    target.0, target.1, stream, rate, true,
                ))));
            }
            self.fallback_sent_at_us = Some(now_us);
            self.fallback_count += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_link::dialect::{MavModeFlag, MavState};

    fn hb(sysid: u32, autopilot: MavAutopilot, mavtype: MavType) -> (MavHeader, MavMessage) {
        (
            MavHeader {
                system_id: sysid,
                component_id: 1,
                sequence: 0,
            },
            MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype,
                autopilot,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_STANDBY,
                mavlink_version: 3,
            }),
        )
    }

    #[test]
    fn detects_px4_ardupilot_and_others_but_not_gcs() {
        let (h, m) = hb(
            1,
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_QUADROTOR,
        );
        assert_eq!(detect(&h, &m, 0).map(|a| a.kind), Some(AutopilotKind::Px4));
        let (h, m) = hb(
            3,
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            MavType::MAV_TYPE_GROUND_ROVER,
        );
        let a = detect(&h, &m, 0).expect("ardupilot");
        assert_eq!((a.kind, a.system_id), (AutopilotKind::ArduPilot, 3));
        assert_eq!(detect(&h, &m, 4), None, "other sysid wanted");
        let (h, m) = hb(
            1,
            MavAutopilot::MAV_AUTOPILOT_GENERIC,
            MavType::MAV_TYPE_FIXED_WING,
        );
        assert_eq!(
            detect(&h, &m, 0).map(|a| a.kind),
            Some(AutopilotKind::Other(0))
        );
        let (h, m) = hb(
            255,
            MavAutopilot::MAV_AUTOPILOT_INVALID,
            MavType::MAV_TYPE_GCS,
        );
        assert_eq!(detect(&h, &m, 0), None);
        let (h, m) = hb(1, MavAutopilot::MAV_AUTOPILOT_PX4, MavType::MAV_TYPE_GCS);
        assert_eq!(detect(&h, &m, 0), None);
    }

    #[test]
    fn plans_follow_the_autopilot() {
        let cfg = StreamConfig::default();
        let px4 = StreamPlan::for_autopilot(AutopilotKind::Px4, &cfg);
        assert_eq!(px4.imu.msg_id, MSG_HIGHRES_IMU);
        // 200 Hz asked → 4 ms grid (PX4 would give 100 Hz for 5 ms).
        assert_eq!(px4.requests[0].interval_us, 4_000);
        assert_eq!(px4.requests[1].msg_id, MSG_GPS_RAW_INT);
        assert_eq!(
            px4.requests[1].interval_us, 100_000,
            "twice the receiver's rate"
        );
        assert_eq!(px4.requests[1].expected_hz, 5.0);
        // EKF2's biases (`px4_ekf2_bias = "auto"`): SCALED_IMU at 50 Hz.
        assert_eq!(px4.requests[2].msg_id, MSG_SCALED_IMU);
        assert_eq!(px4.requests[2].interval_us, 20_000);
        assert_eq!(px4.requests[3].msg_id, MSG_ATTITUDE);
        assert_eq!(px4.requests[3].interval_us, 100_000);
        assert!(px4.data_streams.is_empty());
        let ap = StreamPlan::for_autopilot(AutopilotKind::ArduPilot, &cfg);
        assert_eq!(ap.imu.msg_id, MSG_RAW_IMU);
        assert_eq!(ap.requests[0].interval_us, 5_000);
        assert_eq!(
            ap.data_streams,
            vec![
                (DataStream::RawSensors, 200),
                (DataStream::ExtendedStatus, 10),
                (DataStream::Extra1, 10)
            ]
        );
        let no_attitude = StreamConfig {
            attitude_rate_hz: 0.0,
            ..cfg.clone()
        };
        let ap = StreamPlan::for_autopilot(AutopilotKind::ArduPilot, &no_attitude);
        assert_eq!(ap.requests.len(), 2);
        assert_eq!(ap.data_streams.len(), 2);
        let no_grid = StreamConfig {
            px4_imu_grid: false,
            ..cfg.clone()
        };
        let px4 = StreamPlan::for_autopilot(AutopilotKind::Px4, &no_grid);
        assert_eq!(px4.requests[0].interval_us, 5_000);
        let fast = StreamConfig {
            imu_rate_hz: 1000.0,
            ..cfg
        };
        let px4 = StreamPlan::for_autopilot(AutopilotKind::Px4, &fast);
        assert_eq!(px4.requests[0].interval_us, 4_000, "never below the grid");
    }

    /// Bytes/s of a plan's requests, from frames actually encoded: each
    /// stream's message with every payload byte non-zero (so nothing is
    /// truncated), times its rate.
    fn plan_bytes_per_s(plan: &StreamPlan) -> f64 {
        use mavins_link::frame::encode_frame;
        let full = |id: u32| -> MavMessage {
            match id {
                MSG_HIGHRES_IMU => MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
                    time_usec: 1,
                    fields_updated: apm::HighresImuUpdatedFlags::all(),
                    id: 1,
                    ..Default::default()
                }),
                MSG_RAW_IMU => MavMessage::RAW_IMU(apm::RAW_IMU_DATA {
                    time_usec: 1,
                    id: 1,
                    temperature: 0x0101,
                    ..Default::default()
                }),
                MSG_SCALED_IMU => MavMessage::SCALED_IMU(apm::SCALED_IMU_DATA {
                    time_boot_ms: 1,
                    temperature: 0x0101,
                    ..Default::default()
                }),
                MSG_GPS_RAW_INT => MavMessage::GPS_RAW_INT(apm::GPS_RAW_INT_DATA {
                    time_usec: 1,
                    yaw: 0x0101, // the last extension: both bytes non-zero
                    ..Default::default()
                }),
                _ => MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
                    yawspeed: 1.0,
                    ..Default::default()
                }),
            }
        };
        plan.requests
            .iter()
            .map(|r| {
                let frame = encode_frame(&MavHeader::default(), &full(r.msg_id)).len();
                frame as f64 * 1e6 / f64::from(r.interval_us)
            })
            .sum()
    }

    /// GIVEN the default streams and an autopilot link of 57600 / 115200 /
    /// 921600 baud or an unlimited one WHEN planned THEN what is asked fits
    /// 60 % of the link (bytes counted from encoded frames), as much IMU as
    /// fits is asked (one step — a PX4 grid step, or 1 µs — shorter would
    /// not fit), SCALED_IMU goes first, and every change is noted.
    #[test]
    fn the_streams_asked_fit_a_slow_serial_link() {
        let at = |baud: f64| StreamConfig {
            link_bytes_per_s: Some(baud / 10.0),
            ..StreamConfig::default()
        };
        for (kind, baud, imu_hz, scaled_imu, notes) in [
            // PX4: 0.6 × 5760 B/s less GPS (10 × 64) and ATTITUDE (10 ×
            // 40) leaves 2416 B/s: 32.2 HIGHRES_IMU (75 B), 32 ms on the grid.
            (AutopilotKind::Px4, 57_600.0, 31.25, false, 2),
            // 0.6 × 11520 − 1040 = 5872 B/s: 78.3 Hz, 16 ms on the grid.
            (AutopilotKind::Px4, 115_200.0, 62.5, false, 2),
            (AutopilotKind::Px4, 921_600.0, 250.0, true, 0),
            // ArduPilot's RAW_IMU (41 B): 2416 / 41 = 58.9 Hz.
            (AutopilotKind::ArduPilot, 57_600.0, 58.9, false, 1),
            (AutopilotKind::ArduPilot, 115_200.0, 143.2, false, 1),
            (AutopilotKind::ArduPilot, 921_600.0, 200.0, false, 0),
        ] {
            let cfg = at(baud);
            let plan = StreamPlan::for_autopilot(kind, &cfg);
            let what = format!("{kind:?} at {baud} baud: {:?}", plan.link_notes);
            let got_hz = plan.requests[0].expected_hz;
            assert!((got_hz - imu_hz).abs() < 0.1, "{what}: IMU {got_hz} Hz");
            assert_eq!(
                plan.requests.iter().any(|r| r.msg_id == MSG_SCALED_IMU),
                scaled_imu,
                "{what}"
            );
            assert_eq!(plan.link_notes.len(), notes, "{what}");
            for n in &plan.link_notes {
                assert!(n.statustext.len() <= 50, "{}", n.statustext);
            }
            let budget = 0.6 * baud / 10.0;
            assert!(plan_bytes_per_s(&plan) <= budget, "{what}");
            if notes > 0 {
                let mut more = plan.clone();
                let step = if kind == AutopilotKind::Px4 {
                    PX4_IMU_GRID_US
                } else {
                    1
                };
                more.requests[0].interval_us -= step;
                assert!(
                    plan_bytes_per_s(&more) > budget,
                    "{what}: not the most that fits"
                );
            }
            if kind == AutopilotKind::ArduPilot {
                assert_eq!(
                    plan.data_streams[0],
                    (DataStream::RawSensors, imu_hz.round() as u16),
                    "{what}"
                );
            }
        }
        for unlimited in [None, Some(0.0)] {
            let cfg = StreamConfig {
                link_bytes_per_s: unlimited,
                ..StreamConfig::default()
            };
            let plan = StreamPlan::for_autopilot(AutopilotKind::Px4, &cfg);
            assert_eq!(
                plan,
                StreamPlan::for_autopilot(AutopilotKind::Px4, &StreamConfig::default())
            );
            assert!(plan.link_notes.is_empty());
        }
        // A link too slow for anything: the IMU is still asked at 10 Hz.
        let plan = StreamPlan::for_autopilot(AutopilotKind::ArduPilot, &at(1200.0));
        assert_eq!(plan.requests[0].expected_hz, MIN_FITTED_IMU_HZ);
    }

    fn sends(actions: &[StreamAction]) -> Vec<MavMessage> {
        actions
            .iter()
            .filter_map(|a| match a {
                StreamAction::Send(m) => Some((**m).clone()),
                _ => None,
            })
            .collect()
    }

    #[test]
    #[allow(deprecated)] // REQUEST_DATA_STREAM
    fn supervisor_requests_rerequests_falls_back_and_warns() {
        let (h, m) = hb(
            1,
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            MavType::MAV_TYPE_QUADROTOR,
        );
        let ap = detect(&h, &m, 0).expect("ap");
        let mut s = StreamSupervisor::new(ap, &StreamConfig::default());
        let first = sends(&s.tick(0));
        assert_eq!(first.len(), 3);
        let ids: Vec<(f32, f32)> = first
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) => Some((c.param1, c.param2)),
                _ => None,
            })
            .collect();
        assert_eq!(
            ids,
            vec![(27.0, 5_000.0), (24.0, 100_000.0), (30.0, 100_000.0)]
        );
        // Nothing arrives for 5 s: re-request + REQUEST_DATA_STREAM fallback, and a warning.
        let later = s.tick(5_000_000);
        let msgs = sends(&later);
        assert_eq!(msgs.len(), 6, "{later:?}");
        assert!(msgs
            .iter()
            .any(|m| matches!(m, MavMessage::REQUEST_DATA_STREAM(r) if r.req_message_rate == 200)));
        assert!(later
            .iter()
            .any(|a| matches!(a, StreamAction::Warn(w) if w.contains("RAW_IMU"))));
        assert_eq!(s.fallbacks_sent(), 1);
        // Streams arrive at full rate: no more requests, a recovery.
        for k in 0..2000u64 {
            s.on_message(MSG_RAW_IMU, 5_000_000 + k * 5_000);
            if k % 40 == 0 {
                s.on_message(MSG_GPS_RAW_INT, 5_000_000 + k * 5_000);
            }
            if k % 20 == 0 {
                s.on_message(MSG_ATTITUDE, 5_000_000 + k * 5_000);
            }
        }
        let ok = s.tick(15_000_000);
        assert!(sends(&ok).is_empty(), "{ok:?}");
        assert!(ok.iter().any(|a| matches!(a, StreamAction::Recovered(_))));
        let r = s.rates(15_000_000);
        assert!((r[0].delivered_hz - 200.0).abs() < 2.0, "{r:?}");
        // A refused request triggers the fallback on the next tick.
        s.restart();
        s.on_ack(&apm::COMMAND_ACK_DATA {
            command: apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            result: MavResult::MAV_RESULT_DENIED,
            ..Default::default()
        });
        let again = sends(&s.tick(16_000_000));
        assert!(again
            .iter()
            .any(|m| matches!(m, MavMessage::REQUEST_DATA_STREAM(_))));
        assert_eq!(s.acks().get(&2), Some(&1));
    }

    /// GIVEN PX4 asked for SCALED_IMU (EKF2's biases) WHEN it never comes
    /// THEN the supervisor warns and asks again; once the stream is stopped
    /// it is turned off (interval −1) once, and never warned about or asked
    /// for again.
    #[test]
    fn a_stopped_stream_is_turned_off_and_no_longer_supervised() {
        let (h, m) = hb(
            1,
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_QUADROTOR,
        );
        let ap = detect(&h, &m, 0).expect("ap");
        let mut s = StreamSupervisor::new(ap, &StreamConfig::default());
        let asks_scaled = |msgs: &[MavMessage]| {
            msgs.iter().any(|m| {
                matches!(m, MavMessage::COMMAND_LONG(c)
                    if c.param1 == MSG_SCALED_IMU as f32 && c.param2 > 0.0)
            })
        };
        assert!(asks_scaled(&sends(&s.tick(0))));
        let late = s.tick(5_000_000);
        assert!(asks_scaled(&sends(&late)));
        assert!(late
            .iter()
            .any(|a| matches!(a, StreamAction::Warn(w) if w.contains("SCALED_IMU"))));
        let Some(MavMessage::COMMAND_LONG(off)) = s.stop_stream(MSG_SCALED_IMU) else {
            panic!("an interval request");
        };
        assert_eq!((off.param1, off.param2), (MSG_SCALED_IMU as f32, -1.0));
        assert!(s.stop_stream(MSG_SCALED_IMU).is_none());
        assert!(s.plan().requests.iter().all(|r| r.msg_id != MSG_SCALED_IMU));
        for t_s in [10, 15, 20] {
            let acts = s.tick(t_s * 1_000_000);
            assert!(!asks_scaled(&sends(&acts)));
            assert!(!acts
                .iter()
                .any(|a| matches!(a, StreamAction::Warn(w) if w.contains("SCALED_IMU"))));
        }
    }

    #[test]
    fn px4_gets_no_request_data_stream() {
        let (h, m) = hb(
            1,
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_QUADROTOR,
        );
        let ap = detect(&h, &m, 0).expect("px4");
        let mut s = StreamSupervisor::new(ap, &StreamConfig::default());
        s.tick(0);
        let later = sends(&s.tick(6_000_000));
        assert!(later
            .iter()
            .all(|m| matches!(m, MavMessage::COMMAND_LONG(_))));
    }
}
