//! ArduPlane's GUIDED as a companion can steer it: a bank angle and an
//! altitude, not a position target.
//!
//! What ArduPlane takes (`ArduPlane/GCS_MAVLink_Plane.cpp`,
//! `ArduPlane/mode_guided.cpp`):
//!
//! - **SET_ATTITUDE_TARGET** in GUIDED only: `type_mask` is inverted
//!   (`type_mask ^ 0xFF`) and its low bits then say which Euler angles of
//!   `q` are *forced* — the roll when the roll-rate bit is clear, the pitch
//!   when the pitch-rate bit is clear, the yaw when the yaw-rate bit is
//!   clear, all three when only the attitude bit is clear — and the
//!   throttle (`thrust` × 100 %) when the throttle bit is clear. The body
//!   rates themselves are never used. Each forced value holds for 3 s
//!   ([`FORCED_HOLD_US`]); the roll is clipped to `ROLL_LIMIT_DEG`. An
//!   unforced roll comes from the navigation (a loiter about the GUIDED
//!   point), an unforced pitch and throttle from TECS (the target altitude
//!   and airspeed).
//! - **SET_POSITION_TARGET_GLOBAL_INT** in GUIDED only: its altitude, unless
//!   `Z_IGNORE` is set, becomes the target altitude
//!   (`handle_change_alt_request`); latitude, longitude, velocity,
//!   acceleration and yaw are not used.
//!
//! - **COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED** (43000) in GUIDED only
//!   (`handle_command_int_guided_slew_commands`, `ModeGuided::
//!   handle_change_airspeed`): `param1` must be `SPEED_TYPE_AIRSPEED` (0,
//!   else DENIED), `param2` the airspeed, m/s, inside `AIRSPEED_MIN` …
//!   `AIRSPEED_MAX` (else refused), `param3` the rate at which the target
//!   airspeed is slewed to it, m/s² (0: at once). Outside GUIDED it is
//!   FAILED; leaving GUIDED forgets it (LOITER flies the cruise airspeed).
//!
//! So a fixed-wing manoeuvre is flown as its bank-angle schedule
//! ([`bank_target`], roll forced, pitch and throttle left to TECS) with its
//! altitude profile ([`altitude_target`]) and, where it changes the speed,
//! its airspeed profile ([`airspeed_target`]). [`decode_forced_attitude`]
//! and [`decode_airspeed_target`] are the autopilot's side (the simulator's
//! ArduPlane).

use mavlink::dialects::ardupilotmega::{
    self as apm, AttitudeTargetTypemask as Am, MavCmd, MavFrame, MavMessage,
    PositionTargetTypemask as Tm,
};

use crate::command::{SetpointDecodeError, SetpointError};

/// How long ArduPlane holds a forced roll, pitch or throttle after the
/// SET_ATTITUDE_TARGET that set it, µs (`mode_guided.cpp`: 3000 ms).
pub const FORCED_HOLD_US: u64 = 3_000_000;

/// The `type_mask` of [`bank_target`]: pitch rate, yaw rate, throttle and
/// attitude "ignored", the roll rate not — in ArduPlane's inverted reading,
/// the roll of `q` forced and nothing else (0xC6).
pub const BANK_ONLY_MASK: Am = Am::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    .union(Am::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    .union(Am::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
    .union(Am::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE);

/// The `type_mask` of [`altitude_target`]: everything but the altitude
/// ignored.
pub fn altitude_only_mask() -> Tm {
    Tm::all() - Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE - Tm::POSITION_TARGET_TYPEMASK_FORCE_SET
}

/// SET_ATTITUDE_TARGET forcing ArduPlane's roll to `roll_rad` (rad, right
/// wing down positive) and nothing else ([`BANK_ONLY_MASK`]), to
/// (`target_system`, `target_component`); `time_boot_ms` is ours.
///
/// # Errors
///
/// [`SetpointError::NotFinite`] for a non-finite roll, or one beyond ±90°
/// (no bank a fixed-wing can hold).
pub fn bank_target(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
    roll_rad: f64,
) -> Result<MavMessage, SetpointError> {
    if !roll_rad.is_finite() || roll_rad.abs() >= std::f64::consts::FRAC_PI_2 {
        return Err(SetpointError::NotFinite);
    }
    let (s, c) = (0.5 * roll_rad).sin_cos();
    Ok(MavMessage::SET_ATTITUDE_TARGET(
        apm::SET_ATTITUDE_TARGET_DATA {
            time_boot_ms,
            q: [c as f32, s as f32, 0.0, 0.0],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: 0.0,
            target_system,
            target_component,
            type_mask: BANK_ONLY_MASK,
            thrust_body: [0.0; 3],
        },
    ))
}

/// SET_POSITION_TARGET_GLOBAL_INT carrying only an altitude above mean sea
/// level, m ([`altitude_only_mask`], `MAV_FRAME_GLOBAL_INT`), to
/// (`target_system`, `target_component`).
///
/// # Errors
///
/// [`SetpointError::NotFinite`] for a non-finite altitude.
pub fn altitude_target(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
    alt_amsl_m: f64,
) -> Result<MavMessage, SetpointError> {
    if !alt_amsl_m.is_finite() {
        return Err(SetpointError::NotFinite);
    }
    Ok(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
        apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
            alt: alt_amsl_m as f32,
            ..crate::command::partial_target_global(
                time_boot_ms,
                target_system,
                target_component,
                altitude_only_mask(),
            )
        },
    ))
}

/// `SPEED_TYPE_AIRSPEED`: `param1` of MAV_CMD_GUIDED_CHANGE_SPEED.
const SPEED_TYPE_AIRSPEED: f32 = 0.0;

/// COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED: ArduPlane's target airspeed
/// `airspeed_mps` (m/s), slewed to at `accel_mps2` (m/s², > 0), to
/// (`target_system`, `target_component`).
///
/// # Errors
///
/// [`SetpointError::NotFinite`] for a non-finite or non-positive airspeed,
/// or a non-finite or non-positive rate (0 would mean "at once" to
/// ArduPlane: a step the plan never asks for).
pub fn airspeed_target(
    target_system: u8,
    target_component: u8,
    airspeed_mps: f64,
    accel_mps2: f64,
) -> Result<MavMessage, SetpointError> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(airspeed_mps) && positive(accel_mps2)) {
        return Err(SetpointError::NotFinite);
    }
    Ok(MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
        target_system,
        target_component,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        command: MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
        param1: SPEED_TYPE_AIRSPEED,
        param2: airspeed_mps as f32,
        param3: accel_mps2 as f32,
        ..apm::COMMAND_INT_DATA::DEFAULT
    }))
}

/// An airspeed target as ArduPlane takes it: the airspeed, m/s, and the
/// rate it is slewed to it at, m/s² (1000 for ArduPlane's "0: at once").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirspeedTarget {
    /// Target airspeed, m/s.
    pub airspeed_mps: f64,
    /// Slew rate of the target airspeed, m/s².
    pub accel_mps2: f64,
}

/// Why ArduPlane refuses a MAV_CMD_GUIDED_CHANGE_SPEED (before its mode and
/// `AIRSPEED_MIN`/`MAX` checks, which are the vehicle's).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AirspeedTargetError {
    /// `param1` is not `SPEED_TYPE_AIRSPEED` (ArduPlane: DENIED).
    #[error("MAV_CMD_GUIDED_CHANGE_SPEED: speed type {0} (only 0, airspeed, is supported)")]
    SpeedType(f32),
    /// A non-finite airspeed or rate (refused here; ArduPlane would compare
    /// a NaN with its limits and accept it).
    #[error("MAV_CMD_GUIDED_CHANGE_SPEED: {0} not finite")]
    NotFinite(&'static str),
}

/// Decodes `msg` as ArduPlane reads MAV_CMD_GUIDED_CHANGE_SPEED (see the
/// module docs); `None` for any other message.
///
/// # Errors
///
/// [`AirspeedTargetError`] for a speed type other than airspeed or a
/// non-finite value.
pub fn decode_airspeed_target(
    msg: &MavMessage,
) -> Option<Result<AirspeedTarget, AirspeedTargetError>> {
    let MavMessage::COMMAND_INT(c) = msg else {
        return None;
    };
    if c.command != MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED {
        return None;
    }
    // ArduPlane: `int(packet.param1) != SPEED_TYPE_AIRSPEED`.
    if !c.param1.is_finite() || c.param1.trunc() != SPEED_TYPE_AIRSPEED {
        return Some(Err(AirspeedTargetError::SpeedType(c.param1)));
    }
    let (v, a) = (f64::from(c.param2), f64::from(c.param3));
    if !v.is_finite() {
        return Some(Err(AirspeedTargetError::NotFinite("airspeed")));
    }
    if !a.is_finite() {
        return Some(Err(AirspeedTargetError::NotFinite("acceleration")));
    }
    Some(Ok(AirspeedTarget {
        airspeed_mps: v,
        accel_mps2: if a == 0.0 { 1000.0 } else { a.abs() },
    }))
}

/// What a SET_ATTITUDE_TARGET forces in ArduPlane's GUIDED; `None`: left to
/// the autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcedAttitude {
    /// Roll, rad (the Euler roll of `q`).
    pub roll_rad: Option<f64>,
    /// Pitch, rad.
    pub pitch_rad: Option<f64>,
    /// Yaw, rad.
    pub yaw_rad: Option<f64>,
    /// Throttle, 0–1 (`thrust`).
    pub throttle: Option<f64>,
    /// (`target_system`, `target_component`).
    pub target: (u8, u8),
}

/// Decodes `msg` as ArduPlane's GUIDED reads a SET_ATTITUDE_TARGET (see
/// the module docs); `None` for any other message.
///
/// # Errors
///
/// [`SetpointDecodeError::NonFinite`] when a forced value is not finite
/// (ArduPlane would fly a NaN; we refuse it).
pub fn decode_forced_attitude(
    msg: &MavMessage,
) -> Option<Result<ForcedAttitude, SetpointDecodeError>> {
    let MavMessage::SET_ATTITUDE_TARGET(m) = msg else {
        return None;
    };
    let message = "SET_ATTITUDE_TARGET";
    let used = !m.type_mask.bits();
    let angles = used & 0b1000_0111;
    // `attitude_mask & (0b1000_0000 | bit)`: the attitude bit forces all
    // three angles, a rate bit alone its own.
    let forced = |bit: u8| angles & (0b1000_0000 | bit) != 0;
    let [w, x, y, z] = m.q.map(f64::from);
    let bad = |field: &'static str, value: f64| SetpointDecodeError::NonFinite {
        message,
        field,
        value,
    };
    let mut out = ForcedAttitude {
        roll_rad: None,
        pitch_rad: None,
        yaw_rad: None,
        throttle: None,
        target: (m.target_system, m.target_component),
    };
    let any_angle = forced(1) || forced(2) || forced(4);
    if any_angle {
        if let Some(v) = [w, x, y, z].into_iter().find(|v| !v.is_finite()) {
            return Some(Err(bad("q", v)));
        }
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if n < 1e-6 {
            return Some(Err(bad("q (norm)", n)));
        }
        let (w, x, y, z) = (w / n, x / n, y / n, z / n);
        if forced(1) {
            out.roll_rad = Some((2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y)));
        }
        if forced(2) {
            out.pitch_rad = Some((2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin());
        }
        if forced(4) {
            out.yaw_rad = Some((2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)));
        }
    }
    if used & 0b0100_0000 != 0 {
        let t = f64::from(m.thrust);
        if !t.is_finite() {
            return Some(Err(bad("thrust", t)));
        }
        out.throttle = Some(t);
    }
    Some(Ok(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::{decode_setpoint, TargetPosition};

    #[test]
    fn a_bank_target_forces_the_roll_and_nothing_else() {
        for deg in [-38.0f64, -5.0, 0.0, 12.5, 44.0] {
            let m = bank_target(7, 1, 1, deg.to_radians()).expect("finite");
            let f = decode_forced_attitude(&m)
                .expect("an attitude target")
                .expect("valid");
            let roll = f.roll_rad.expect("roll forced");
            assert!((roll.to_degrees() - deg).abs() < 1e-4, "{deg}: {roll}");
            assert_eq!((f.pitch_rad, f.yaw_rad, f.throttle), (None, None, None));
            assert_eq!(f.target, (1, 1));
        }
        // The mask on the wire is ArduPlane's "partial, including roll".
        assert_eq!(BANK_ONLY_MASK.bits(), 0xC6);
        assert!(bank_target(0, 1, 1, f64::NAN).is_err());
        assert!(bank_target(0, 1, 1, 91f64.to_radians()).is_err());
    }

    #[test]
    fn an_airspeed_target_is_read_back_as_arduplane_reads_it() {
        let m = airspeed_target(1, 1, 18.5, 1.2).expect("finite");
        let MavMessage::COMMAND_INT(c) = &m else {
            panic!("{m:?}");
        };
        assert_eq!(c.command as u32, 43000, "MAV_CMD_GUIDED_CHANGE_SPEED");
        assert_eq!((c.target_system, c.target_component), (1, 1));
        let t = decode_airspeed_target(&m).expect("ours").expect("valid");
        assert!((t.airspeed_mps - 18.5).abs() < 1e-6 && (t.accel_mps2 - 1.2).abs() < 1e-6);
        // ArduPlane's 0 rate is "at once"; a negative one its magnitude.
        for (param3, want) in [(0.0f32, 1000.0), (-2.0, 2.0)] {
            let m = MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
                param3,
                ..match &m {
                    MavMessage::COMMAND_INT(c) => c.clone(),
                    _ => unreachable!(),
                }
            });
            let t = decode_airspeed_target(&m).expect("ours").expect("valid");
            assert_eq!(t.accel_mps2, want);
        }
        // Only airspeed (type 0; 1.7 truncates to 1, ground speed): refused.
        for param1 in [1.0f32, 1.7, 2.0, f32::NAN] {
            let m = MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
                param1,
                command: MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
                param2: 15.0,
                ..apm::COMMAND_INT_DATA::DEFAULT
            });
            assert!(matches!(
                decode_airspeed_target(&m),
                Some(Err(AirspeedTargetError::SpeedType(_)))
            ));
        }
        // We never send a NaN, a step (rate 0) or a non-positive airspeed.
        assert!(airspeed_target(1, 1, f64::NAN, 1.0).is_err());
        assert!(airspeed_target(1, 1, 15.0, 0.0).is_err());
        assert!(airspeed_target(1, 1, -3.0, 1.0).is_err());
        // Other commands are not ours.
        let other = MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA::DEFAULT);
        assert!(decode_airspeed_target(&other).is_none());
    }

    #[test]
    fn arduplane_reads_the_inverted_mask() {
        // Only the attitude bit clear: roll, pitch and yaw all forced.
        let q = nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.1, 1.2);
        let m = MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            thrust: 0.6,
            type_mask: Am::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | Am::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | Am::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            ..apm::SET_ATTITUDE_TARGET_DATA::DEFAULT
        });
        let f = decode_forced_attitude(&m).expect("target").expect("valid");
        let near = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-5);
        assert!(
            near(f.roll_rad, 0.3) && near(f.pitch_rad, -0.1) && near(f.yaw_rad, 1.2),
            "{f:?}"
        );
        assert!(near(f.throttle, 0.6), "{f:?}");
        // The attitude ignored, one rate bit clear: that angle alone.
        for (clear, pitch, yaw) in [
            (
                Am::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                true,
                false,
            ),
            (
                Am::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
                false,
                true,
            ),
        ] {
            let m = MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
                q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                type_mask: Am::all() - clear,
                ..apm::SET_ATTITUDE_TARGET_DATA::DEFAULT
            });
            let f = decode_forced_attitude(&m).expect("target").expect("valid");
            assert_eq!(f.roll_rad, None, "{clear:?}");
            assert_eq!(f.throttle, None, "{clear:?}");
            assert_eq!(f.pitch_rad.is_some(), pitch, "{clear:?}");
            assert_eq!(f.yaw_rad.is_some(), yaw, "{clear:?}");
            assert!(near(
                f.pitch_rad.or(f.yaw_rad),
                if pitch { -0.1 } else { 1.2 }
            ));
        }
        // Everything ignored: nothing forced.
        let m = MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
            type_mask: Am::all(),
            ..apm::SET_ATTITUDE_TARGET_DATA::DEFAULT
        });
        let f = decode_forced_attitude(&m).expect("target").expect("valid");
        assert_eq!(
            (f.roll_rad, f.pitch_rad, f.yaw_rad, f.throttle),
            (None, None, None, None)
        );
        // A NaN in a forced quaternion is refused, not flown.
        let m = MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
            q: [f32::NAN, 0.0, 0.0, 0.0],
            type_mask: BANK_ONLY_MASK,
            ..apm::SET_ATTITUDE_TARGET_DATA::DEFAULT
        });
        assert!(decode_forced_attitude(&m).expect("target").is_err());
        assert!(decode_forced_attitude(&MavMessage::HEARTBEAT(Default::default())).is_none());
    }

    #[test]
    fn an_altitude_target_carries_the_altitude_alone() {
        let m = altitude_target(9, 1, 1, 512.25).expect("finite");
        let d = decode_setpoint(&m).expect("a setpoint").expect("valid");
        match d.position {
            TargetPosition::Global {
                lat_deg,
                lon_deg,
                alt_m,
                ..
            } => {
                assert_eq!((lat_deg, lon_deg), (None, None));
                assert_eq!(alt_m, Some(512.25));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(d.vel_ned_mps, [None; 3]);
        assert_eq!(d.acc_ned_mps2, [None; 3]);
        assert_eq!((d.yaw_rad, d.yaw_rate_radps), (None, None));
        assert!(altitude_target(0, 1, 1, f64::INFINITY).is_err());
    }
}
