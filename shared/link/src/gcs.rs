//! What a ground-station health tracker (`mavins-gcs`) reads and sends.
//!
//! [`observe`] turns the messages the tracker uses — from our onboard
//! component (HEARTBEAT, ESTIMATOR_STATUS, NAMED_VALUE_FLOAT, STATUSTEXT)
//! and from the autopilot (HEARTBEAT, ESTIMATOR_STATUS, EKF_STATUS_REPORT,
//! GPS_RAW_INT, GLOBAL_POSITION_INT) — into one concrete, dialect-free
//! [`Observation`] with its sender's system and component ids, so the
//! tracker never touches the generated `mavlink` types. Anything else is
//! `None` (the tracker counts it as foreign traffic).
//!
//! [`alert_statustext`] and [`gcs_heartbeat`] build what the tracker sends
//! back into the GCS link.

use mavlink::dialects::ardupilotmega::{
    self as apm, MavAutopilot, MavMessage, MavModeFlag, MavSeverity, MavState, MavType,
};
use mavlink::MavHeader;

use crate::outbound::{self, MAVLINK_VERSION_FIELD};

/// `MAV_TYPE_ONBOARD_CONTROLLER`: the HEARTBEAT type of our onboard program.
pub const MAV_TYPE_ONBOARD_CONTROLLER: u8 = 18;
/// `MAV_TYPE_GCS`.
pub const MAV_TYPE_GCS: u8 = 6;
/// `MAV_AUTOPILOT_INVALID`: a component that is not a flight controller.
pub const MAV_AUTOPILOT_INVALID: u8 = 8;

/// STATUSTEXT severity (`MAV_SEVERITY`, 0 = emergency … 7 = debug).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
pub enum Severity {
    /// 0: system unusable.
    Emergency,
    /// 1: action needed immediately.
    Alert,
    /// 2: critical condition.
    Critical,
    /// 3: error.
    Error,
    /// 4: warning.
    Warning,
    /// 5: normal but significant.
    Notice,
    /// 6: informational.
    Info,
    /// 7: debug.
    Debug,
}

impl Severity {
    /// From the MAVLink value (values above 7 are `Debug`).
    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => Severity::Emergency,
            1 => Severity::Alert,
            2 => Severity::Critical,
            3 => Severity::Error,
            4 => Severity::Warning,
            5 => Severity::Notice,
            6 => Severity::Info,
            _ => Severity::Debug,
        }
    }

    /// The MAVLink value.
    pub fn as_u8(self) -> u8 {
        self as u8
    }

    /// Short upper-case name (`WARNING`, `CRITICAL`, …).
    pub fn name(self) -> &'static str {
        match self {
            Severity::Emergency => "EMERGENCY",
            Severity::Alert => "ALERT",
            Severity::Critical => "CRITICAL",
            Severity::Error => "ERROR",
            Severity::Warning => "WARNING",
            Severity::Notice => "NOTICE",
            Severity::Info => "INFO",
            Severity::Debug => "DEBUG",
        }
    }

    fn to_mavlink(self) -> MavSeverity {
        match self {
            Severity::Emergency => MavSeverity::MAV_SEVERITY_EMERGENCY,
            Severity::Alert => MavSeverity::MAV_SEVERITY_ALERT,
            Severity::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
            Severity::Error => MavSeverity::MAV_SEVERITY_ERROR,
            Severity::Warning => MavSeverity::MAV_SEVERITY_WARNING,
            Severity::Notice => MavSeverity::MAV_SEVERITY_NOTICE,
            Severity::Info => MavSeverity::MAV_SEVERITY_INFO,
            Severity::Debug => MavSeverity::MAV_SEVERITY_DEBUG,
        }
    }
}

/// One message the tracker uses, in SI units, dialect-free.
#[derive(Debug, Clone, PartialEq)]
pub enum Observation {
    /// HEARTBEAT (0).
    Heartbeat {
        /// `MAV_TYPE` value (18: onboard controller, 6: GCS, 2: quadrotor…).
        mav_type: u8,
        /// `MAV_AUTOPILOT` value (3: ArduPilot, 12: PX4, 8: invalid/none).
        autopilot: u8,
        /// `MAV_STATE` value (3 standby, 4 active, 5 critical…).
        system_status: u8,
    },
    /// ESTIMATOR_STATUS (230): test ratios `ν²/(gate² S)` and 1σ accuracies.
    EstimatorStatus {
        /// Sender's time, µs.
        time_usec: u64,
        /// Velocity test ratio.
        vel_ratio: f64,
        /// Horizontal position test ratio.
        pos_horiz_ratio: f64,
        /// Vertical position test ratio.
        pos_vert_ratio: f64,
        /// 1σ horizontal position accuracy, m (NaN: unknown).
        pos_horiz_accuracy_m: f64,
        /// 1σ vertical position accuracy, m (NaN: unknown).
        pos_vert_accuracy_m: f64,
        /// `ESTIMATOR_STATUS_FLAGS` bitmap.
        flags: u16,
    },
    /// NAMED_VALUE_FLOAT (251).
    NamedValue {
        /// Sender's time since boot, ms.
        time_boot_ms: u32,
        /// Name (≤ 10 bytes, NULs stripped).
        name: String,
        /// Value.
        value: f64,
    },
    /// STATUSTEXT (253), one chunk.
    StatusText {
        /// Severity.
        severity: Severity,
        /// Text (≤ 50 bytes, NULs stripped).
        text: String,
    },
    /// EKF_STATUS_REPORT (193, ArduPilot): test ratios ("variances"; 1 = gate).
    EkfStatusReport {
        /// Velocity test ratio.
        velocity: f64,
        /// Horizontal position test ratio.
        pos_horiz: f64,
        /// Vertical position test ratio.
        pos_vert: f64,
        /// Compass test ratio.
        compass: f64,
        /// Terrain altitude test ratio.
        terrain_alt: f64,
        /// `EKF_STATUS_FLAGS` bitmap.
        flags: u16,
    },
    /// GPS_RAW_INT (24).
    GpsRaw {
        /// `GPS_FIX_TYPE` (0 no GPS, 1 no fix, 2 2-D, 3 3-D, 4 DGPS, 5/6 RTK…).
        fix_type: u8,
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Altitude above mean sea level, m.
        alt_msl_m: f64,
        /// Reported horizontal accuracy, m (`None`: not sent).
        h_acc_m: Option<f64>,
        /// Satellites visible (`None`: unknown).
        satellites: Option<u8>,
    },
    /// GLOBAL_POSITION_INT (33): the autopilot's fused position.
    GlobalPosition {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Altitude above mean sea level, m.
        alt_msl_m: f64,
    },
}

impl Observation {
    /// The MAVLink message name.
    pub fn message_name(&self) -> &'static str {
        match self {
            Observation::Heartbeat { .. } => "HEARTBEAT",
            Observation::EstimatorStatus { .. } => "ESTIMATOR_STATUS",
            Observation::NamedValue { .. } => "NAMED_VALUE_FLOAT",
            Observation::StatusText { .. } => "STATUSTEXT",
            Observation::EkfStatusReport { .. } => "EKF_STATUS_REPORT",
            Observation::GpsRaw { .. } => "GPS_RAW_INT",
            Observation::GlobalPosition { .. } => "GLOBAL_POSITION_INT",
        }
    }
}

/// An [`Observation`] with its sender.
#[derive(Debug, Clone, PartialEq)]
pub struct Observed {
    /// Sender's system id (the vehicle).
    pub system_id: u8,
    /// Sender's component id (1 autopilot, 191 our onboard program…).
    pub component_id: u8,
    /// What it said.
    pub observation: Observation,
}

fn text_of(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// The tracker's view of `msg` from `header`'s sender; `None` for messages
/// it does not use, and for senders whose id does not fit 8 bits (a
/// MAVLink 2 32-bit system id: truncated, it would be taken for another
/// vehicle).
pub fn observe(header: &MavHeader, msg: &MavMessage) -> Option<Observed> {
    let system_id = u8::try_from(header.system_id).ok()?;
    let observation = match msg {
        MavMessage::HEARTBEAT(m) => Observation::Heartbeat {
            mav_type: m.mavtype as u8,
            autopilot: m.autopilot as u8,
            system_status: m.system_status as u8,
        },
        MavMessage::ESTIMATOR_STATUS(m) => Observation::EstimatorStatus {
            time_usec: m.time_usec,
            vel_ratio: f64::from(m.vel_ratio),
            pos_horiz_ratio: f64::from(m.pos_horiz_ratio),
            pos_vert_ratio: f64::from(m.pos_vert_ratio),
            pos_horiz_accuracy_m: f64::from(m.pos_horiz_accuracy),
            pos_vert_accuracy_m: f64::from(m.pos_vert_accuracy),
            flags: m.flags.bits(),
        },
        MavMessage::NAMED_VALUE_FLOAT(m) => Observation::NamedValue {
            time_boot_ms: m.time_boot_ms,
            name: text_of(&m.name[..]),
            value: f64::from(m.value),
        },
        MavMessage::STATUSTEXT(m) => Observation::StatusText {
            severity: Severity::from_u8(m.severity as u8),
            text: text_of(&m.text[..]),
        },
        MavMessage::EKF_STATUS_REPORT(m) => Observation::EkfStatusReport {
            velocity: f64::from(m.velocity_variance),
            pos_horiz: f64::from(m.pos_horiz_variance),
            pos_vert: f64::from(m.pos_vert_variance),
            compass: f64::from(m.compass_variance),
            terrain_alt: f64::from(m.terrain_alt_variance),
            flags: m.flags.bits(),
        },
        MavMessage::GPS_RAW_INT(m) => Observation::GpsRaw {
            fix_type: m.fix_type as u8,
            lat_deg: f64::from(m.lat) * 1e-7,
            lon_deg: f64::from(m.lon) * 1e-7,
            alt_msl_m: f64::from(m.alt) * 1e-3,
            h_acc_m: (m.h_acc != 0).then(|| f64::from(m.h_acc) * 1e-3),
            satellites: (m.satellites_visible != u8::MAX).then_some(m.satellites_visible),
        },
        MavMessage::GLOBAL_POSITION_INT(m) => Observation::GlobalPosition {
            lat_deg: f64::from(m.lat) * 1e-7,
            lon_deg: f64::from(m.lon) * 1e-7,
            alt_msl_m: f64::from(m.alt) * 1e-3,
        },
        _ => return None,
    };
    Some(Observed {
        system_id,
        component_id: header.component_id,
        observation,
    })
}

/// STATUSTEXT alert (`text` truncated to 50 bytes at a character boundary)
/// for the GCS link: QGroundControl and Mission Planner show and speak these.
pub fn alert_statustext(severity: Severity, text: &str) -> MavMessage {
    outbound::statustext(severity.to_mavlink(), text)
}

/// HEARTBEAT of the side-car itself: `MAV_TYPE_GCS`, `MAV_AUTOPILOT_INVALID`,
/// active. Lets routers (mavlink-router, MAVProxy) learn the route to it.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: MAVLINK_VERSION_FIELD,
    })
}

/// The header of the side-car's own frames.
pub fn header(system_id: u8, component_id: u8) -> MavHeader {
    outbound::header(system_id, component_id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::outbound::{estimator_status, named_value_float, EstimatorStatus};

    fn hdr(s: u8, c: u8) -> MavHeader {
        header(s, c)
    }

    #[test]
    fn named_value_round_trips_with_its_sender() {
        let msg = named_value_float(1234, "SIG_H_M", 3.5).expect("valid name");
        let o = observe(&hdr(7, 191), &msg).expect("used");
        assert_eq!(o.system_id, 7);
        assert_eq!(o.component_id, 191);
        assert_eq!(
            o.observation,
            Observation::NamedValue {
                time_boot_ms: 1234,
                name: "SIG_H_M".into(),
                value: 3.5
            }
        );
    }

    /// GIVEN the same message from system 257 (a 32-bit id), 1 and 255 WHEN
    /// observed THEN 257 is not taken for system 1 (its low byte): it is
    /// not observed at all; 1 and 255 are.
    #[test]
    fn a_32_bit_system_id_is_not_taken_for_its_low_byte() {
        let msg = named_value_float(1, "SIG_H_M", 3.5).expect("valid name");
        let mut wide = hdr(1, 191);
        wide.system_id = 257;
        assert!(observe(&wide, &msg).is_none());
        assert_eq!(observe(&hdr(1, 191), &msg).map(|o| o.system_id), Some(1));
        assert_eq!(
            observe(&hdr(255, 191), &msg).map(|o| o.system_id),
            Some(255)
        );
    }

    #[test]
    fn estimator_status_keeps_ratios_and_accuracies() {
        let msg = estimator_status(&EstimatorStatus {
            time_usec: 5,
            pos_horiz_ratio: 0.25,
            pos_horiz_accuracy_m: 2.5,
            pos_vert_accuracy_m: f64::NAN,
            ..Default::default()
        });
        let Some(Observed {
            observation:
                Observation::EstimatorStatus {
                    pos_horiz_ratio,
                    pos_horiz_accuracy_m,
                    pos_vert_accuracy_m,
                    ..
                },
            ..
        }) = observe(&hdr(1, 191), &msg)
        else {
            panic!("not an estimator status")
        };
        assert_eq!(pos_horiz_ratio, 0.25);
        assert_eq!(pos_horiz_accuracy_m, 2.5);
        assert!(pos_vert_accuracy_m.is_nan());
    }

    #[test]
    fn statustext_alert_round_trips_severity_and_text() {
        for v in 0..8u8 {
            let sev = Severity::from_u8(v);
            assert_eq!(sev.as_u8(), v);
            let msg = alert_statustext(sev, "GCS: hello");
            match observe(&hdr(1, 191), &msg).map(|o| o.observation) {
                Some(Observation::StatusText { severity, text }) => {
                    assert_eq!(severity, sev);
                    assert_eq!(text, "GCS: hello");
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn unused_messages_are_none() {
        let msg = MavMessage::SYSTEM_TIME(apm::SYSTEM_TIME_DATA::default());
        assert!(observe(&hdr(1, 1), &msg).is_none());
    }
}
