//! External navigation estimates a companion computer sends to the autopilot
//! — ODOMETRY (331), VISION_POSITION_ESTIMATE (102), GPS_INPUT (232) —
//! as builders (for the companion) and decoders (for the autopilot side,
//! e.g. the simulator's scoring), each the other's inverse.
//!
//! Frames: local positions are NED in metres from the autopilot's local
//! origin (`MAV_FRAME_LOCAL_NED`); attitudes are body FRD → NED; GPS_INPUT
//! is geodetic with MSL altitude.

use mavins_core::attitude::{euler_from_quat, quat_from_euler, QuatNb};
use mavins_core::sample::GpsFixType;
use mavlink::dialects::ardupilotmega::{
    self as apm, GpsInputIgnoreFlags, MavEstimatorType, MavFrame, MavMessage,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::autopilot::{mav_fix_type, Stack};
use crate::decode::SourceTime;

/// ODOMETRY's pose frame for `stack`, as its receiver accepts it:
/// ArduPilot's `handle_odometry` drops every ODOMETRY that is not
/// `MAV_FRAME_LOCAL_FRD` with child `MAV_FRAME_BODY_FRD` (an earth-fixed
/// FRD frame whose yaw it aligns itself: north-aligned NED axes are one
/// such frame); PX4's `mavlink_receiver` takes `MAV_FRAME_LOCAL_NED` (and
/// LOCAL_FRD) with a BODY_FRD child.
pub fn odometry_frame(stack: Stack) -> MavFrame {
    match stack {
        Stack::Px4 => MavFrame::MAV_FRAME_LOCAL_NED,
        Stack::ArduPilot => MavFrame::MAV_FRAME_LOCAL_FRD,
    }
}

/// ODOMETRY's `estimator_type`: PX4 routes ODOMETRY by it (UNKNOWN, NAIVE,
/// VISION and VIO to EKF2's external vision, MOCAP to motion capture) and
/// drops GPS, GPS_INS, LIDAR and AUTOPILOT as unsupported, so an INS
/// estimate goes as `MAV_ESTIMATOR_TYPE_VIO` (ArduPilot ignores the field).
pub const ODOMETRY_ESTIMATOR_TYPE: MavEstimatorType = MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO;

/// Which message an estimate came in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EstimateSource {
    /// ODOMETRY.
    Odometry,
    /// VISION_POSITION_ESTIMATE.
    VisionPositionEstimate,
    /// GPS_INPUT.
    GpsInput,
}

impl EstimateSource {
    /// The MAVLink message name.
    pub fn name(self) -> &'static str {
        match self {
            EstimateSource::Odometry => "ODOMETRY",
            EstimateSource::VisionPositionEstimate => "VISION_POSITION_ESTIMATE",
            EstimateSource::GpsInput => "GPS_INPUT",
        }
    }
}

/// An estimated position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EstimatePosition {
    /// NED from the autopilot's local origin, m.
    LocalNed(Vector3<f64>),
    /// Geodetic (WGS-84).
    Global {
        /// Latitude, rad.
        lat_rad: f64,
        /// Longitude, rad.
        lon_rad: f64,
        /// Altitude above mean sea level, m (`None`: flagged as ignored).
        alt_msl_m: Option<f64>,
    },
}

/// One decoded external estimate. Fields the message leaves unknown (NaN,
/// or flagged as ignored) are `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExternalEstimate {
    /// The message it came in.
    pub source: EstimateSource,
    /// The sender's time stamp (µs; boot or Unix time, by magnitude).
    pub time: SourceTime,
    /// Position.
    pub position: Option<EstimatePosition>,
    /// Attitude, body FRD → NED.
    pub q_nb: Option<QuatNb>,
    /// Velocity, NED, m/s.
    pub vel_ned_mps: Option<Vector3<f64>>,
}

/// Why an estimate message was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// ODOMETRY in a frame the stack does not take.
    #[error("{stack:?} drops ODOMETRY with frame_id {frame:?}; send {wanted:?}")]
    UnsupportedFrame {
        /// The receiving stack.
        stack: Stack,
        /// The frame sent.
        frame: MavFrame,
        /// What it takes.
        wanted: MavFrame,
    },
    /// ODOMETRY child frame other than `MAV_FRAME_BODY_FRD`.
    #[error("ODOMETRY child_frame_id {0:?} is not supported; send MAV_FRAME_BODY_FRD (12)")]
    UnsupportedChildFrame(MavFrame),
    /// ODOMETRY of an estimator type PX4 does not route anywhere.
    #[error("PX4 drops ODOMETRY with estimator_type {0:?} (it takes UNKNOWN, NAIVE, VISION, VIO, MOCAP); send MAV_ESTIMATOR_TYPE_VIO (3)")]
    UnsupportedEstimatorType(MavEstimatorType),
    /// A message the stack has no receiver for.
    #[error("{stack:?} has no {message} receiver; send {instead}")]
    NotReceived {
        /// The receiving stack.
        stack: Stack,
        /// The message.
        message: &'static str,
        /// What to send instead.
        instead: &'static str,
    },
    /// A quaternion that is far from unit length.
    #[error("{message} quaternion has norm {norm}; send a unit quaternion (w, x, y, z) or NaN for unknown")]
    BadQuaternion {
        /// Message name.
        message: &'static str,
        /// Its norm.
        norm: f64,
    },
    /// Latitude / longitude out of range.
    #[error("GPS_INPUT lat/lon ({lat_deg}, {lon_deg}) is outside ±90° / ±180°")]
    BadLatLon {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
    },
}

fn finite3(x: f32, y: f32, z: f32) -> Option<Vector3<f64>> {
    let v = Vector3::new(f64::from(x), f64::from(y), f64::from(z));
    v.iter().all(|c| c.is_finite()).then_some(v)
}

/// Decodes ODOMETRY, VISION_POSITION_ESTIMATE and GPS_INPUT as `stack`
/// receives them (what it drops is an error saying what it takes); `None`
/// for every other message. PX4 has no GPS_INPUT receiver (its
/// `mavlink_receiver` handles HIL_GPS only).
pub fn decode_estimate(
    msg: &MavMessage,
    stack: Stack,
) -> Option<Result<ExternalEstimate, EstimateError>> {
    Some(match msg {
        MavMessage::ODOMETRY(m) => decode_odometry(m, stack),
        MavMessage::VISION_POSITION_ESTIMATE(m) => Ok(decode_vision_position_estimate(m)),
        MavMessage::GPS_INPUT(_) if stack == Stack::Px4 => Err(EstimateError::NotReceived {
            stack,
            message: "GPS_INPUT",
            instead: "ODOMETRY (--output odometry)",
        }),
        MavMessage::GPS_INPUT(m) => decode_gps_input(m),
        _ => return None,
    })
}

/// ODOMETRY → [`ExternalEstimate`] as `stack` takes it: `frame_id`
/// LOCAL_NED or LOCAL_FRD for PX4 (v1.13's `mavlink_receiver`) with an
/// estimator type it routes, LOCAL_FRD for ArduPilot; `child_frame_id`
/// BODY_FRD. Position x, y, z (m; NED axes — a LOCAL_FRD frame is taken as
/// north-aligned, its yaw offset being the receiver's to align; NaN x =
/// unknown), `q` = (w, x, y, z) body → NED (NaN w = unknown), velocity in
/// the child (body) frame rotated into NED with `q` (needs `q`).
pub fn decode_odometry(
    m: &apm::ODOMETRY_DATA,
    stack: Stack,
) -> Result<ExternalEstimate, EstimateError> {
    let frame_ok = match stack {
        Stack::Px4 => matches!(
            m.frame_id,
            MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_FRD
        ),
        Stack::ArduPilot => m.frame_id == MavFrame::MAV_FRAME_LOCAL_FRD,
    };
    if !frame_ok {
        return Err(EstimateError::UnsupportedFrame {
            stack,
            frame: m.frame_id,
            wanted: odometry_frame(stack),
        });
    }
    if m.child_frame_id != MavFrame::MAV_FRAME_BODY_FRD {
        return Err(EstimateError::UnsupportedChildFrame(m.child_frame_id));
    }
    if stack == Stack::Px4
        && !matches!(
            m.estimator_type,
            MavEstimatorType::MAV_ESTIMATOR_TYPE_UNKNOWN
                | MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE
                | MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION
                | MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO
                | MavEstimatorType::MAV_ESTIMATOR_TYPE_MOCAP
        )
    {
        return Err(EstimateError::UnsupportedEstimatorType(m.estimator_type));
    }
    let q = Quaternion::new(
        f64::from(m.q[0]),
        f64::from(m.q[1]),
        f64::from(m.q[2]),
        f64::from(m.q[3]),
    );
    let q_nb = if q.coords.iter().all(|c| c.is_finite()) {
        let norm = q.norm();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(EstimateError::BadQuaternion {
                message: "ODOMETRY",
                norm,
            });
        }
        Some(UnitQuaternion::new_normalize(q))
    } else {
        None
    };
    let vel_ned_mps = match (finite3(m.vx, m.vy, m.vz), q_nb) {
        (Some(v_b), Some(q)) => Some(q * v_b),
        _ => None,
    };
    Ok(ExternalEstimate {
        source: EstimateSource::Odometry,
        time: SourceTime::Usec(m.time_usec),
        position: finite3(m.x, m.y, m.z).map(EstimatePosition::LocalNed),
        q_nb,
        vel_ned_mps,
    })
}

/// VISION_POSITION_ESTIMATE → [`ExternalEstimate`]: x, y, z (m, local NED),
/// roll, pitch, yaw (rad, z-y-x); NaN = unknown. Never fails.
pub fn decode_vision_position_estimate(m: &apm::VISION_POSITION_ESTIMATE_DATA) -> ExternalEstimate {
    ExternalEstimate {
        source: EstimateSource::VisionPositionEstimate,
        time: SourceTime::Usec(m.usec),
        position: finite3(m.x, m.y, m.z).map(EstimatePosition::LocalNed),
        q_nb: finite3(m.roll, m.pitch, m.yaw).map(|e| quat_from_euler(e.x, e.y, e.z)),
        vel_ned_mps: None,
    }
}

/// GPS_INPUT → [`ExternalEstimate`]: lat/lon degE7, `alt` m MSL, vn/ve/vd
/// m/s; fields flagged in `ignore_flags` (ALT, VEL_HORIZ, VEL_VERT) are
/// `None` (a velocity needs both horizontal and vertical).
pub fn decode_gps_input(m: &apm::GPS_INPUT_DATA) -> Result<ExternalEstimate, EstimateError> {
    let lat_deg = f64::from(m.lat) * 1e-7;
    let lon_deg = f64::from(m.lon) * 1e-7;
    if lat_deg.abs() > 90.0 || lon_deg.abs() > 180.0 {
        return Err(EstimateError::BadLatLon { lat_deg, lon_deg });
    }
    let ignore = m.ignore_flags;
    let alt_msl_m = (!ignore.contains(GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_ALT)
        && m.alt.is_finite())
    .then_some(f64::from(m.alt));
    let vel_ok = !ignore.intersects(
        GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VEL_HORIZ
            | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VEL_VERT,
    );
    Ok(ExternalEstimate {
        source: EstimateSource::GpsInput,
        time: SourceTime::Usec(m.time_usec),
        position: Some(EstimatePosition::Global {
            lat_rad: lat_deg.to_radians(),
            lon_rad: lon_deg.to_radians(),
            alt_msl_m,
        }),
        q_nb: None,
        vel_ned_mps: if vel_ok {
            finite3(m.vn, m.ve, m.vd)
        } else {
            None
        },
    })
}

/// ODOMETRY for `stack` ([`odometry_frame`], child BODY_FRD): position
/// `pos_ned_m` (m), attitude `q_nb`, velocity `vel_ned_mps` sent in the
/// body frame (as both expect for a BODY_FRD child), rates and covariances
/// unknown (NaN first element), [`ODOMETRY_ESTIMATOR_TYPE`], `quality`
/// 0–100 (0 = unknown).
pub fn odometry(
    stack: Stack,
    time_usec: u64,
    pos_ned_m: &Vector3<f64>,
    q_nb: &QuatNb,
    vel_ned_mps: &Vector3<f64>,
    quality: i8,
) -> MavMessage {
    let v_b = q_nb.inverse() * vel_ned_mps;
    let q = q_nb.quaternion();
    let mut unknown = [0.0f32; 21];
    unknown[0] = f32::NAN;
    MavMessage::ODOMETRY(apm::ODOMETRY_DATA {
        time_usec,
        x: pos_ned_m.x as f32,
        y: pos_ned_m.y as f32,
        z: pos_ned_m.z as f32,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        vx: v_b.x as f32,
        vy: v_b.y as f32,
        vz: v_b.z as f32,
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: unknown,
        velocity_covariance: unknown,
        frame_id: odometry_frame(stack),
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 0,
        estimator_type: ODOMETRY_ESTIMATOR_TYPE,
        quality,
    })
}

/// VISION_POSITION_ESTIMATE: local NED position (m) and the z-y-x Euler
/// angles of `q_nb` (rad); covariance unknown (NaN first element).
pub fn vision_position_estimate(usec: u64, pos_ned_m: &Vector3<f64>, q_nb: &QuatNb) -> MavMessage {
    let (roll, pitch, yaw) = euler_from_quat(q_nb);
    let mut covariance = [0.0f32; 21];
    covariance[0] = f32::NAN;
    MavMessage::VISION_POSITION_ESTIMATE(apm::VISION_POSITION_ESTIMATE_DATA {
        usec,
        x: pos_ned_m.x as f32,
        y: pos_ned_m.y as f32,
        z: pos_ned_m.z as f32,
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        covariance,
        reset_counter: 0,
    })
}

/// The fields of a GPS_INPUT, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsInputFix {
    /// `time_usec`, µs.
    pub time_usec: u64,
    /// Latitude, rad.
    pub lat_rad: f64,
    /// Longitude, rad.
    pub lon_rad: f64,
    /// Altitude above mean sea level, m.
    pub alt_msl_m: f64,
    /// Velocity, NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Horizontal accuracy, m.
    pub h_acc_m: f64,
    /// Vertical accuracy, m.
    pub v_acc_m: f64,
    /// Speed accuracy, m/s.
    pub s_acc_mps: f64,
    /// Fix quality.
    pub fix_type: GpsFixType,
    /// Satellites visible.
    pub satellites: u8,
}

/// GPS_INPUT (receiver `gps_id` 0) with every field used (HDOP / VDOP
/// flagged as ignored), no GPS week time, yaw 0 (none).
pub fn gps_input(f: &GpsInputFix) -> MavMessage {
    MavMessage::GPS_INPUT(apm::GPS_INPUT_DATA {
        time_usec: f.time_usec,
        time_week_ms: 0,
        lat: (f.lat_rad.to_degrees() * 1e7).round() as i32,
        lon: (f.lon_rad.to_degrees() * 1e7).round() as i32,
        alt: f.alt_msl_m as f32,
        hdop: 0.0,
        vdop: 0.0,
        vn: f.vel_ned_mps.x as f32,
        ve: f.vel_ned_mps.y as f32,
        vd: f.vel_ned_mps.z as f32,
        speed_accuracy: f.s_acc_mps as f32,
        horiz_accuracy: f.h_acc_m as f32,
        vert_accuracy: f.v_acc_m as f32,
        ignore_flags: GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_HDOP
            | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VDOP,
        time_week: 0,
        gps_id: 0,
        fix_type: mav_fix_type(f.fix_type),
        satellites_visible: f.satellites,
        yaw: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode_frame, FrameParser};
    use crate::outbound;
    use mavins_core::attitude::attitude_error_angle;
    use proptest::prelude::*;

    fn wire(msg: &MavMessage) -> MavMessage {
        let bytes = encode_frame(&outbound::header(1, outbound::DEFAULT_COMPONENT_ID), msg);
        let mut p = FrameParser::new();
        p.push(&bytes);
        match p.next_message() {
            Some((_, m)) => m,
            None => panic!("frame lost: {:?}", p.stats()),
        }
    }

    fn decoded(msg: &MavMessage) -> ExternalEstimate {
        decoded_by(msg, Stack::Px4)
    }

    fn decoded_by(msg: &MavMessage, stack: Stack) -> ExternalEstimate {
        match decode_estimate(&wire(msg), stack) {
            Some(Ok(e)) => e,
            other => panic!("not an estimate: {other:?}"),
        }
    }

    proptest! {
        #[test]
        fn odometry_and_vision_round_trip(x in -1e4f64..1e4, y in -1e4f64..1e4, z in -500.0f64..100.0,
                                          roll in -1.5f64..1.5, pitch in -1.4f64..1.4, yaw in -3.1f64..3.1,
                                          vn in -30.0f64..30.0, ve in -30.0f64..30.0, vd in -5.0f64..5.0) {
            let p = Vector3::new(x, y, z);
            let q = quat_from_euler(roll, pitch, yaw);
            let v = Vector3::new(vn, ve, vd);
            let stack = if x > 0.0 { Stack::Px4 } else { Stack::ArduPilot };
            let e = decoded_by(&odometry(stack, 77, &p, &q, &v, 90), stack);
            prop_assert_eq!(e.source, EstimateSource::Odometry);
            prop_assert_eq!(e.time, SourceTime::Usec(77));
            let Some(EstimatePosition::LocalNed(pd)) = e.position else { panic!("no position") };
            // f32: 1e4 m carries ~1 mm.
            prop_assert!((pd - p).norm() < 2e-3);
            prop_assert!(attitude_error_angle(&q, &e.q_nb.unwrap_or_default()) < 1e-6);
            prop_assert!((e.vel_ned_mps.unwrap_or_default() - v).norm() < 1e-4);
            let e = decoded(&vision_position_estimate(78, &p, &q));
            prop_assert_eq!(e.source, EstimateSource::VisionPositionEstimate);
            prop_assert!(attitude_error_angle(&q, &e.q_nb.unwrap_or_default()) < 1e-6);
            prop_assert_eq!(e.vel_ned_mps, None);
        }
    }

    #[test]
    fn gps_input_round_trips_and_honours_ignore_flags() {
        let f = GpsInputFix {
            time_usec: 5_000_000,
            lat_rad: 47.397_742f64.to_radians(),
            lon_rad: 8.545_594f64.to_radians(),
            alt_msl_m: 488.25,
            vel_ned_mps: Vector3::new(8.0, -0.5, 0.25),
            h_acc_m: 1.0,
            v_acc_m: 1.5,
            s_acc_mps: 0.2,
            fix_type: GpsFixType::Fix3d,
            satellites: 14,
        };
        let e = decoded_by(&gps_input(&f), Stack::ArduPilot);
        // PX4 has no GPS_INPUT receiver.
        assert!(matches!(
            decode_estimate(&gps_input(&f), Stack::Px4),
            Some(Err(EstimateError::NotReceived { .. }))
        ));
        let Some(EstimatePosition::Global {
            lat_rad,
            lon_rad,
            alt_msl_m,
        }) = e.position
        else {
            panic!("not global")
        };
        assert!((lat_rad - f.lat_rad).abs() < 1e-9);
        assert!((lon_rad - f.lon_rad).abs() < 1e-9);
        assert_eq!(alt_msl_m, Some(488.25));
        assert_eq!(e.vel_ned_mps, Some(Vector3::new(8.0, -0.5, 0.25)));
        let MavMessage::GPS_INPUT(mut m) = gps_input(&f) else {
            panic!()
        };
        m.ignore_flags |= GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_ALT
            | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VEL_VERT;
        let e = decode_gps_input(&m).expect("valid");
        assert!(matches!(
            e.position,
            Some(EstimatePosition::Global {
                alt_msl_m: None,
                ..
            })
        ));
        assert_eq!(e.vel_ned_mps, None);
        m.lat = 950_000_000;
        assert!(matches!(
            decode_gps_input(&m),
            Err(EstimateError::BadLatLon { .. })
        ));
    }

    #[test]
    fn odometry_unknowns_and_bad_frames() {
        let q = quat_from_euler(0.0, 0.0, 1.0);
        let MavMessage::ODOMETRY(mut m) =
            odometry(Stack::Px4, 1, &Vector3::zeros(), &q, &Vector3::zeros(), 0)
        else {
            panic!()
        };
        assert_eq!(m.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
        m.x = f32::NAN;
        m.q[0] = f32::NAN;
        let e = decode_odometry(&m, Stack::Px4).expect("valid");
        assert_eq!((e.position, e.q_nb, e.vel_ned_mps), (None, None, None));
        m.q = [2.0, 0.0, 0.0, 0.0];
        assert!(matches!(
            decode_odometry(&m, Stack::Px4),
            Err(EstimateError::BadQuaternion { .. })
        ));
        m.q = [1.0, 0.0, 0.0, 0.0];
        // PX4 takes LOCAL_FRD too; ArduPilot nothing else.
        m.frame_id = MavFrame::MAV_FRAME_LOCAL_FRD;
        assert!(decode_odometry(&m, Stack::Px4).is_ok());
        assert!(decode_odometry(&m, Stack::ArduPilot).is_ok());
        m.frame_id = MavFrame::MAV_FRAME_LOCAL_NED;
        assert_eq!(
            decode_odometry(&m, Stack::ArduPilot),
            Err(EstimateError::UnsupportedFrame {
                stack: Stack::ArduPilot,
                frame: MavFrame::MAV_FRAME_LOCAL_NED,
                wanted: MavFrame::MAV_FRAME_LOCAL_FRD,
            })
        );
        // PX4 drops the INS types; ArduPilot does not look.
        m.estimator_type = MavEstimatorType::MAV_ESTIMATOR_TYPE_GPS_INS;
        assert_eq!(
            decode_odometry(&m, Stack::Px4),
            Err(EstimateError::UnsupportedEstimatorType(
                MavEstimatorType::MAV_ESTIMATOR_TYPE_GPS_INS
            ))
        );
        m.frame_id = MavFrame::MAV_FRAME_LOCAL_FRD;
        assert!(decode_odometry(&m, Stack::ArduPilot).is_ok());
        m.estimator_type = ODOMETRY_ESTIMATOR_TYPE;
        m.child_frame_id = MavFrame::MAV_FRAME_GLOBAL;
        assert!(matches!(
            decode_odometry(&m, Stack::Px4),
            Err(EstimateError::UnsupportedChildFrame(_))
        ));
        assert_eq!(
            decode_estimate(
                &outbound::heartbeat(mavlink::dialects::ardupilotmega::MavState::MAV_STATE_ACTIVE),
                Stack::Px4
            ),
            None
        );
        assert_eq!(EstimateSource::GpsInput.name(), "GPS_INPUT");
    }
}
