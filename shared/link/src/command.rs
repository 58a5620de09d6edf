//! The command path to an autopilot: flight-mode semantics (which
//! `custom_mode` is GUIDED / OFFBOARD, which is the hold we hand control
//! back in), position-target setpoints — built by a companion with
//! [`set_position_target_global`], decoded by an autopilot (or the
//! simulator's emulation of one) with [`decode_setpoint`] — and mode
//! changes.
//!
//! The mode numbers (GUIDED / OFFBOARD, LOITER / HOLD / AUTO.LOITER per
//! stack and airframe) are the table in [`crate::modes`].

use mavlink::dialects::ardupilotmega::{
    self as apm, MavCmd, MavFrame, MavMessage, MavModeFlag, PositionTargetTypemask as Tm,
};

use crate::autopilot::{Airframe, Stack};
use crate::modes::{self, FlightMode};

/// COMMAND_ACK builder, shared with the autopilot side
/// ([`crate::autopilot::command_ack`]).
pub use crate::autopilot::command_ack;
pub use crate::modes::{PX4_MAIN_MODE_OFFBOARD, PX4_SUB_MODE_AUTO_LOITER};

/// The `custom_mode` in which the autopilot follows external setpoints:
/// ArduPilot GUIDED, PX4 OFFBOARD ([`FlightMode::Guided`]).
pub fn guided_mode(stack: Stack, airframe: Airframe) -> u32 {
    modes::custom_mode(stack, airframe, FlightMode::Guided)
}

/// True when `custom_mode` is the mode that follows external setpoints (for
/// PX4 only the main mode is compared: the sub-mode byte is 0 in OFFBOARD).
pub fn is_guided(stack: Stack, airframe: Airframe, custom_mode: u32) -> bool {
    modes::flight_mode(stack, airframe, custom_mode) == Some(FlightMode::Guided)
}

/// The mode control is handed back in after a manoeuvre or an abort we
/// decided: the vehicle holds where it is (ArduPilot Copter / Plane LOITER,
/// Rover HOLD; PX4 AUTO.LOITER, "Hold"; [`FlightMode::Hold`]).
pub fn hold_mode(stack: Stack, airframe: Airframe) -> u32 {
    modes::custom_mode(stack, airframe, FlightMode::Hold)
}

/// COMMAND_LONG `MAV_CMD_DO_SET_MODE` to (`target_system`,
/// `target_component`) for `custom_mode`: param1 = custom mode enabled;
/// ArduPilot param2 = the mode number; PX4 param2 = main mode, param3 =
/// sub-mode.
pub fn set_mode(
    stack: Stack,
    target_system: u8,
    target_component: u8,
    custom_mode: u32,
) -> MavMessage {
    let (p2, p3) = match stack {
        Stack::Px4 => {
            let (main, sub) = modes::px4_main_sub_of(custom_mode);
            (f32::from(main), f32::from(sub))
        }
        Stack::ArduPilot => (custom_mode as f32, 0.0),
    };
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
        param2: p2,
        param3: p3,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system,
        target_component,
        confirmation: 0,
    })
}

/// A full position target: where the vehicle should be, how fast, with
/// which acceleration and yaw, at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalSetpoint {
    /// Latitude and longitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_amsl_m: f64,
    /// Velocity, NED, m/s.
    pub vel_ned_mps: [f64; 3],
    /// Acceleration feed-forward, NED, m/s².
    pub acc_ned_mps2: [f64; 3],
    /// Yaw, rad from north.
    pub yaw_rad: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
}

/// Why a setpoint was not built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SetpointError {
    /// A field was NaN or infinite, or the position out of range.
    #[error("setpoint field not finite or out of range")]
    NotFinite,
}

/// How a companion steers `stack`'s `airframe` in GUIDED / OFFBOARD.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Steering {
    /// SET_POSITION_TARGET_GLOBAL_INT setpoints (position, velocity, yaw):
    /// every PX4 airframe (OFFBOARD) and ArduPilot Copter.
    PositionTargets,
    /// Velocity-only SET_POSITION_TARGET_GLOBAL_INT
    /// ([`velocity_target_global`]): ArduPilot Rover, which given a position
    /// drives to it and stops there, its velocity unused
    /// (`GCS_MAVLink_Rover.cpp`: a position goes to `set_desired_location`
    /// alone; a velocity with position, acceleration, yaw and yaw rate
    /// ignored to `set_desired_heading_and_speed`, heading from the
    /// velocity's direction, speed from its length; a heading alone, with
    /// the velocity ignored as well, to `set_desired_heading_and_speed`
    /// at zero speed — what a stopped rover turns on the spot by
    /// ([`heading_target_global`]).
    VelocityTargets,
    /// A forced bank angle (SET_ATTITUDE_TARGET) and a target altitude:
    /// ArduPlane, whose GUIDED takes only the altitude of a position target
    /// (`GCS_MAVLink_Plane.cpp`: `handle_change_alt_request`;
    /// [`crate::plane_guided`]).
    BankAndAltitude,
}

/// How `stack`'s `airframe` is steered ([`Steering`]).
pub fn steering(stack: Stack, airframe: Airframe) -> Steering {
    match (stack, airframe) {
        (Stack::ArduPilot, Airframe::FixedWing) => Steering::BankAndAltitude,
        (Stack::ArduPilot, Airframe::Rover) => Steering::VelocityTargets,
        _ => Steering::PositionTargets,
    }
}

/// The `type_mask` of [`velocity_target_global`]: position, acceleration,
/// yaw and yaw rate ignored.
pub fn velocity_only_mask() -> Tm {
    Tm::POSITION_TARGET_TYPEMASK_X_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// The `type_mask` of [`heading_target_global`]: everything but the yaw
/// ignored.
pub fn heading_only_mask() -> Tm {
    (velocity_only_mask() - Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        | Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE
}

/// SET_POSITION_TARGET_GLOBAL_INT carrying only a yaw, rad from north
/// ([`heading_only_mask`]): ArduPilot Rover turns to it at zero speed.
///
/// # Errors
///
/// [`SetpointError::NotFinite`] for a non-finite yaw.
pub fn heading_target_global(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
    yaw_rad: f64,
) -> Result<MavMessage, SetpointError> {
    if !yaw_rad.is_finite() {
        return Err(SetpointError::NotFinite);
    }
    Ok(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
        apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
            yaw: yaw_rad as f32,
            ..partial_target_global(
                time_boot_ms,
                target_system,
                target_component,
                heading_only_mask(),
            )
        },
    ))
}

/// A SET_POSITION_TARGET_GLOBAL_INT in `MAV_FRAME_GLOBAL_INT` with
/// `type_mask` and every field zero: the base of the targets that carry
/// only some of them ([`velocity_target_global`], [`heading_target_global`],
/// [`crate::plane_guided::altitude_target`]).
pub(crate) fn partial_target_global(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
    type_mask: Tm,
) -> apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
    apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms,
        type_mask,
        target_system,
        target_component,
        #[allow(deprecated)]
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        ..apm::SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
    }
}

/// SET_POSITION_TARGET_GLOBAL_INT carrying only a velocity, NED, m/s
/// ([`velocity_only_mask`], `MAV_FRAME_GLOBAL_INT`), to (`target_system`,
/// `target_component`): what ArduPilot Rover drives at
/// ([`Steering::VelocityTargets`]).
///
/// # Errors
///
/// [`SetpointError::NotFinite`] for a non-finite component.
pub fn velocity_target_global(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
    vel_ned_mps: [f64; 3],
) -> Result<MavMessage, SetpointError> {
    if !vel_ned_mps.iter().all(|v| v.is_finite()) {
        return Err(SetpointError::NotFinite);
    }
    Ok(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
        apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
            vx: vel_ned_mps[0] as f32,
            vy: vel_ned_mps[1] as f32,
            vz: vel_ned_mps[2] as f32,
            ..partial_target_global(
                time_boot_ms,
                target_system,
                target_component,
                velocity_only_mask(),
            )
        },
    ))
}

/// The `type_mask` our setpoints go with for `stack`: PX4 uses position,
/// velocity and acceleration (feed-forward) in OFFBOARD; ArduPilot's
/// handlers ignore the acceleration of a GLOBAL_INT target (Copter's
/// `set_destination_posvel`) or drop the whole message unless it is
/// flagged ignored (Rover: "acceleration ... must be ignored"), so it is
/// flagged (AX | AY | AZ, 0x01C0).
pub fn setpoint_type_mask(stack: Stack) -> Tm {
    match stack {
        Stack::Px4 => Tm::empty(),
        Stack::ArduPilot => {
            Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        }
    }
}

/// SET_POSITION_TARGET_GLOBAL_INT in `MAV_FRAME_GLOBAL_INT` (altitude
/// AMSL) with position, velocity, yaw and yaw rate used and the
/// acceleration as `type_mask` says ([`setpoint_type_mask`]), to
/// (`target_system`, `target_component`); `time_boot_ms` is ours.
/// [`decode_setpoint`] inverts it (to degE7 and f32 precision).
pub fn set_position_target_global(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
    type_mask: Tm,
    sp: &GlobalSetpoint,
) -> Result<MavMessage, SetpointError> {
    let all = [
        sp.lat_deg,
        sp.lon_deg,
        sp.alt_amsl_m,
        sp.yaw_rad,
        sp.yaw_rate_radps,
    ]
    .into_iter()
    .chain(sp.vel_ned_mps)
    .chain(sp.acc_ned_mps2);
    let finite = all.into_iter().all(f64::is_finite);
    if !finite || sp.lat_deg.abs() > 90.0 || sp.lon_deg.abs() > 180.0 {
        return Err(SetpointError::NotFinite);
    }
    Ok(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
        apm::SET_POSITION_TARGET_GLOBAL_INT_DATA {
            time_boot_ms,
            lat_int: (sp.lat_deg * 1e7).round() as i32,
            lon_int: (sp.lon_deg * 1e7).round() as i32,
            alt: sp.alt_amsl_m as f32,
            vx: sp.vel_ned_mps[0] as f32,
            vy: sp.vel_ned_mps[1] as f32,
            vz: sp.vel_ned_mps[2] as f32,
            afx: sp.acc_ned_mps2[0] as f32,
            afy: sp.acc_ned_mps2[1] as f32,
            afz: sp.acc_ned_mps2[2] as f32,
            yaw: sp.yaw_rad as f32,
            yaw_rate: sp.yaw_rate_radps as f32,
            type_mask,
            target_system,
            target_component,
            // 5, deprecated in favour of MAV_FRAME_GLOBAL (0) since 2024, but
            // the value every PX4 and ArduPilot release accepts here.
            #[allow(deprecated)]
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        },
    ))
}

/// The altitude reference of a SET_POSITION_TARGET_GLOBAL_INT, from its
/// `coordinate_frame`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AltitudeReference {
    /// `MAV_FRAME_GLOBAL(_INT)` (0, 5): above mean sea level.
    Amsl,
    /// `MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)` (3, 6): above the home
    /// position.
    AboveHome,
}

/// The position of a received setpoint; per axis `None` = ignored by its
/// `type_mask`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetPosition {
    /// SET_POSITION_TARGET_LOCAL_NED in `MAV_FRAME_LOCAL_NED`: north, east,
    /// down from the local origin, m.
    LocalNed([Option<f64>; 3]),
    /// SET_POSITION_TARGET_GLOBAL_INT: latitude and longitude (degrees,
    /// from degE7) and altitude (m above `alt_ref`).
    Global {
        /// Latitude, degrees (within ±90°).
        lat_deg: Option<f64>,
        /// Longitude, degrees (within ±180°).
        lon_deg: Option<f64>,
        /// Altitude, m above `alt_ref`.
        alt_m: Option<f64>,
        /// What the altitude is measured from.
        alt_ref: AltitudeReference,
    },
}

impl TargetPosition {
    /// True when some axis of the position is used.
    pub fn is_used(&self) -> bool {
        match self {
            TargetPosition::LocalNed(p) => p.iter().any(Option::is_some),
            TargetPosition::Global {
                lat_deg,
                lon_deg,
                alt_m,
                ..
            } => lat_deg.is_some() || lon_deg.is_some() || alt_m.is_some(),
        }
    }
}

/// A SET_POSITION_TARGET_LOCAL_NED or SET_POSITION_TARGET_GLOBAL_INT as
/// received: the fields its `type_mask` uses (`None` = ignored), in SI
/// units, every used value finite. What the vehicle does with it (frames
/// beyond the message's own, defaults for what is not given) is the
/// receiver's business.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedSetpoint {
    /// The sender's `time_boot_ms`, ms.
    pub time_boot_ms: u32,
    /// Addressed to this system.
    pub target_system: u8,
    /// Addressed to this component.
    pub target_component: u8,
    /// Where.
    pub position: TargetPosition,
    /// Velocity, m/s, NED: the local frame's axes for LOCAL_NED, NED at
    /// the target for GLOBAL_INT.
    pub vel_ned_mps: [Option<f64>; 3],
    /// Acceleration feed-forward, m/s², in the axes of `vel_ned_mps`.
    pub acc_ned_mps2: [Option<f64>; 3],
    /// Yaw, rad from north.
    pub yaw_rad: Option<f64>,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: Option<f64>,
}

/// Why a received setpoint cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetpointDecodeError {
    /// A frame other than the supported ones.
    #[error("{message}: frame {frame:?} is not supported (use {supported})")]
    Frame {
        /// The message.
        message: &'static str,
        /// Its frame.
        frame: MavFrame,
        /// What is supported.
        supported: &'static str,
    },
    /// `POSITION_TARGET_TYPEMASK_FORCE_SET`.
    #[error("{0}: FORCE_SET (force setpoints) is not supported")]
    Force(&'static str),
    /// The receiving stack's handler drops it (why).
    #[error("{0}")]
    NotFollowed(&'static str),
    /// A used field is not finite or out of range.
    #[error("{message}: {field} = {value} is not finite or out of range")]
    NonFinite {
        /// The message.
        message: &'static str,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

impl SetpointDecodeError {
    /// True for a non-finite or out-of-range value (else: unsupported).
    pub fn is_non_finite(&self) -> bool {
        matches!(self, SetpointDecodeError::NonFinite { .. })
    }
}

/// The fields of either setpoint message, as on the wire.
struct Fields {
    message: &'static str,
    mask: Tm,
    pos: [f64; 3],
    vel: [f32; 3],
    acc: [f32; 3],
    yaw: f32,
    yaw_rate: f32,
}

/// The used position, velocity and acceleration of [`Fields`].
type Axes = [[Option<f64>; 3]; 3];

fn finite(
    message: &'static str,
    field: &'static str,
    value: f64,
) -> Result<f64, SetpointDecodeError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(SetpointDecodeError::NonFinite {
            message,
            field,
            value,
        })
    }
}

impl Fields {
    /// FORCE_SET refused, then per axis (x, y, z) the used position,
    /// velocity and acceleration, each checked finite.
    fn axes(&self) -> Result<Axes, SetpointDecodeError> {
        if self.mask.contains(Tm::POSITION_TARGET_TYPEMASK_FORCE_SET) {
            return Err(SetpointDecodeError::Force(self.message));
        }
        const IGNORE: [[Tm; 3]; 3] = [
            [
                Tm::POSITION_TARGET_TYPEMASK_X_IGNORE,
                Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE,
                Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE,
            ],
            [
                Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE,
                Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE,
                Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
            ],
            [
                Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE,
                Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE,
                Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
            ],
        ];
        const NAMES: [[&str; 3]; 3] = [["x", "y", "z"], ["vx", "vy", "vz"], ["afx", "afy", "afz"]];
        let values = [self.pos, self.vel.map(f64::from), self.acc.map(f64::from)];
        let mut out = [[None; 3]; 3];
        for i in 0..3 {
            for k in 0..3 {
                if !self.mask.contains(IGNORE[k][i]) {
                    out[k][i] = Some(finite(self.message, NAMES[k][i], values[k][i])?);
                }
            }
        }
        Ok(out)
    }

    /// The used yaw and yaw rate, each checked finite.
    fn yaw(&self) -> Result<(Option<f64>, Option<f64>), SetpointDecodeError> {
        let yaw = if self.mask.contains(Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE) {
            None
        } else {
            Some(finite(self.message, "yaw", f64::from(self.yaw))?)
        };
        let rate = if self
            .mask
            .contains(Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        {
            None
        } else {
            Some(finite(self.message, "yaw_rate", f64::from(self.yaw_rate))?)
        };
        Ok((yaw, rate))
    }
}

/// Decodes `msg` if it is a position-target setpoint:
///
/// - SET_POSITION_TARGET_LOCAL_NED in `MAV_FRAME_LOCAL_NED` (m, m/s, m/s²
///   along the local north, east, down);
/// - SET_POSITION_TARGET_GLOBAL_INT in `MAV_FRAME_GLOBAL(_INT)` (altitude
///   AMSL) or `MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)` (altitude above home);
///   lat/lon degE7 → degrees; velocity and acceleration NED at the target.
///
/// `type_mask` ignore bits are honoured per axis, and for yaw and yaw rate;
/// values of ignored fields are not looked at (NaN there is fine, as PX4
/// senders use). Errors, in the order checked: another frame
/// ([`SetpointDecodeError::Frame`]); `FORCE_SET` (forces instead of
/// accelerations, [`SetpointDecodeError::Force`]); a used field that is not
/// finite (per axis x, y, z: position, velocity, acceleration), a used
/// latitude beyond ±90° or longitude beyond ±180°, a used yaw, then yaw
/// rate that is not finite ([`SetpointDecodeError::NonFinite`]). `None`
/// for other messages. It inverts [`set_position_target_global`].
pub fn decode_setpoint(msg: &MavMessage) -> Option<Result<DecodedSetpoint, SetpointDecodeError>> {
    Some(match msg {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
            let message = "SET_POSITION_TARGET_LOCAL_NED";
            if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
                return Some(Err(SetpointDecodeError::Frame {
                    message,
                    frame: m.coordinate_frame,
                    supported: "MAV_FRAME_LOCAL_NED",
                }));
            }
            let f = Fields {
                message,
                mask: m.type_mask,
                pos: [f64::from(m.x), f64::from(m.y), f64::from(m.z)],
                vel: [m.vx, m.vy, m.vz],
                acc: [m.afx, m.afy, m.afz],
                yaw: m.yaw,
                yaw_rate: m.yaw_rate,
            };
            decoded(
                &f,
                TargetPosition::LocalNed,
                m.time_boot_ms,
                (m.target_system, m.target_component),
            )
        }
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => {
            let message = "SET_POSITION_TARGET_GLOBAL_INT";
            #[allow(deprecated)]
            let alt_ref = match m.coordinate_frame {
                MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => {
                    AltitudeReference::Amsl
                }
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => AltitudeReference::AboveHome,
                other => {
                    return Some(Err(SetpointDecodeError::Frame {
                        message,
                        frame: other,
                        supported: "MAV_FRAME_GLOBAL_INT or MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
                    }))
                }
            };
            let f = Fields {
                message,
                mask: m.type_mask,
                pos: [
                    f64::from(m.lat_int) * 1e-7,
                    f64::from(m.lon_int) * 1e-7,
                    f64::from(m.alt),
                ],
                vel: [m.vx, m.vy, m.vz],
                acc: [m.afx, m.afy, m.afz],
                yaw: m.yaw,
                yaw_rate: m.yaw_rate,
            };
            let global = |p: [Option<f64>; 3]| TargetPosition::Global {
                lat_deg: p[0],
                lon_deg: p[1],
                alt_m: p[2],
                alt_ref,
            };
            decoded(
                &f,
                global,
                m.time_boot_ms,
                (m.target_system, m.target_component),
            )
        }
        _ => return None,
    })
}

/// The checks and fields common to both messages; `position` places the
/// used position components.
fn decoded(
    f: &Fields,
    position: impl Fn([Option<f64>; 3]) -> TargetPosition,
    time_boot_ms: u32,
    (target_system, target_component): (u8, u8),
) -> Result<DecodedSetpoint, SetpointDecodeError> {
    let [pos, vel, acc] = f.axes()?;
    let position = position(pos);
    if let TargetPosition::Global {
        lat_deg, lon_deg, ..
    } = position
    {
        let out = |v: Option<f64>, limit: f64| v.filter(|d| d.abs() > limit);
        if let Some(value) = out(lat_deg, 90.0).or(out(lon_deg, 180.0)) {
            return Err(SetpointDecodeError::NonFinite {
                message: f.message,
                field: "lat_int/lon_int",
                value,
            });
        }
    }
    let (yaw_rad, yaw_rate_radps) = f.yaw()?;
    Ok(DecodedSetpoint {
        time_boot_ms,
        target_system,
        target_component,
        position,
        vel_ned_mps: vel,
        acc_ned_mps2: acc,
        yaw_rad,
        yaw_rate_radps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode_frame, FrameParser};
    use crate::outbound;
    use apm::{SET_POSITION_TARGET_GLOBAL_INT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA};
    use proptest::prelude::*;

    /// Through a MAVLink 2 frame and back, as the autopilot receives it.
    fn wire(msg: &MavMessage) -> MavMessage {
        let bytes = encode_frame(&outbound::header(7, outbound::DEFAULT_COMPONENT_ID), msg);
        let mut p = FrameParser::new();
        p.push(&bytes);
        match p.next_message() {
            Some((_, m)) => m,
            None => panic!("frame lost: {:?}", p.stats()),
        }
    }

    fn sent_and_decoded(sp: &GlobalSetpoint) -> DecodedSetpoint {
        let msg = set_position_target_global(123_456, 1, 2, Tm::empty(), sp).expect("test data");
        decode_setpoint(&wire(&msg))
            .expect("a setpoint")
            .expect("valid")
    }

    /// GIVEN what the companion sends, WHEN decoded, THEN every field is
    /// back, to the wire's degE7 and f32 precision.
    fn assert_round_trip(sp: &GlobalSetpoint, d: &DecodedSetpoint) {
        let f = |v: f64| Some(f64::from(v as f32));
        assert_eq!(
            (d.time_boot_ms, d.target_system, d.target_component),
            (123_456, 1, 2)
        );
        let TargetPosition::Global {
            lat_deg: Some(lat),
            lon_deg: Some(lon),
            alt_m,
            alt_ref,
        } = d.position
        else {
            panic!("not a full global position: {:?}", d.position);
        };
        assert!(
            (lat - sp.lat_deg).abs() <= 0.5e-7 + 1e-12,
            "{lat} vs {}",
            sp.lat_deg
        );
        assert!(
            (lon - sp.lon_deg).abs() <= 0.5e-7 + 1e-12,
            "{lon} vs {}",
            sp.lon_deg
        );
        assert_eq!(alt_m, f(sp.alt_amsl_m));
        assert_eq!(alt_ref, AltitudeReference::Amsl);
        assert_eq!(d.vel_ned_mps, sp.vel_ned_mps.map(f));
        assert_eq!(d.acc_ned_mps2, sp.acc_ned_mps2.map(f));
        assert_eq!(d.yaw_rad, f(sp.yaw_rad));
        assert_eq!(d.yaw_rate_radps, f(sp.yaw_rate_radps));
    }

    #[test]
    fn modes_follow_each_stack() {
        let g = guided_mode(Stack::Px4, Airframe::Multirotor);
        assert!(is_guided(Stack::Px4, Airframe::FixedWing, g));
        assert_eq!(g, 6 << 16);
        assert!(!is_guided(
            Stack::Px4,
            Airframe::Multirotor,
            hold_mode(Stack::Px4, Airframe::Multirotor)
        ));
        assert!(is_guided(Stack::ArduPilot, Airframe::Multirotor, 4));
        assert!(!is_guided(Stack::ArduPilot, Airframe::FixedWing, 4));
        assert!(is_guided(Stack::ArduPilot, Airframe::FixedWing, 15));
        assert_eq!(hold_mode(Stack::ArduPilot, Airframe::FixedWing), 12);
        let MavMessage::COMMAND_LONG(c) = set_mode(
            Stack::Px4,
            1,
            1,
            hold_mode(Stack::Px4, Airframe::Multirotor),
        ) else {
            panic!("command");
        };
        assert_eq!((c.param2, c.param3), (4.0, 3.0));
        assert_eq!(c.command, MavCmd::MAV_CMD_DO_SET_MODE);
    }

    #[test]
    fn each_stack_is_steered_as_its_handler_reads_and_a_rover_gets_velocity_alone() {
        use Airframe::*;
        for (stack, af, want) in [
            (Stack::Px4, Multirotor, Steering::PositionTargets),
            (Stack::Px4, FixedWing, Steering::PositionTargets),
            (Stack::Px4, Rover, Steering::PositionTargets),
            (Stack::ArduPilot, Multirotor, Steering::PositionTargets),
            (Stack::ArduPilot, FixedWing, Steering::BankAndAltitude),
            (Stack::ArduPilot, Rover, Steering::VelocityTargets),
        ] {
            assert_eq!(steering(stack, af), want, "{stack:?} {af:?}");
        }
        let m = velocity_target_global(5, 1, 1, [1.5, -2.25, 0.0]).expect("finite");
        let d = decode_setpoint(&m).expect("a setpoint").expect("valid");
        assert!(!d.position.is_used(), "{:?}", d.position);
        assert_eq!(d.vel_ned_mps, [Some(1.5), Some(-2.25), Some(0.0)]);
        assert_eq!(d.acc_ned_mps2, [None; 3]);
        assert_eq!((d.yaw_rad, d.yaw_rate_radps), (None, None));
        assert!(velocity_target_global(5, 1, 1, [f64::NAN, 0.0, 0.0]).is_err());
        let m = heading_target_global(6, 1, 1, 2.5).expect("finite");
        let d = decode_setpoint(&m).expect("a setpoint").expect("valid");
        assert!(!d.position.is_used(), "{:?}", d.position);
        assert_eq!(d.vel_ned_mps, [None; 3]);
        assert_eq!(d.acc_ned_mps2, [None; 3]);
        assert_eq!((d.yaw_rad, d.yaw_rate_radps), (Some(2.5), None));
        assert!(heading_target_global(6, 1, 1, f64::INFINITY).is_err());
    }

    #[test]
    fn setpoints_scale_and_refuse_non_finite() {
        let sp = GlobalSetpoint {
            lat_deg: 47.123_456_7,
            lon_deg: 8.5,
            alt_amsl_m: 432.1,
            vel_ned_mps: [1.0, -2.0, 0.5],
            acc_ned_mps2: [0.1, 0.2, -0.3],
            yaw_rad: 1.0,
            yaw_rate_radps: 0.1,
        };
        let MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) =
            set_position_target_global(7, 1, 1, Tm::empty(), &sp).expect("test data")
        else {
            panic!("setpoint");
        };
        assert_eq!(m.lat_int, 471_234_567);
        assert_eq!(m.type_mask.bits(), 0);
        #[allow(deprecated)]
        let frame = MavFrame::MAV_FRAME_GLOBAL_INT;
        assert_eq!(m.coordinate_frame, frame);
        let bad = GlobalSetpoint {
            alt_amsl_m: f64::NAN,
            ..sp
        };
        assert_eq!(
            set_position_target_global(7, 1, 1, Tm::empty(), &bad),
            Err(SetpointError::NotFinite)
        );
    }

    #[test]
    fn given_a_companion_setpoint_when_decoded_then_its_fields_come_back() {
        let sp = GlobalSetpoint {
            lat_deg: -33.856_784_3,
            lon_deg: 151.215_296_4,
            alt_amsl_m: 58.25,
            vel_ned_mps: [4.0, -3.5, 0.25],
            acc_ned_mps2: [0.5, -0.125, 0.0],
            yaw_rad: -2.5,
            yaw_rate_radps: 0.3,
        };
        assert_round_trip(&sp, &sent_and_decoded(&sp));
    }

    proptest! {
        #[test]
        fn every_companion_setpoint_round_trips(
            lat in -90.0f64..=90.0, lon in -180.0f64..=180.0, alt in -500.0f64..9000.0,
            vel in proptest::array::uniform3(-60.0f64..60.0),
            acc in proptest::array::uniform3(-20.0f64..20.0),
            yaw in -3.2f64..3.2, rate in -2.0f64..2.0,
        ) {
            let sp = GlobalSetpoint {
                lat_deg: lat,
                lon_deg: lon,
                alt_amsl_m: alt,
                vel_ned_mps: vel,
                acc_ned_mps2: acc,
                yaw_rad: yaw,
                yaw_rate_radps: rate,
            };
            assert_round_trip(&sp, &sent_and_decoded(&sp));
        }
    }

    fn local(mask: Tm, x: f32) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x,
            y: 2.0,
            z: -3.0,
            vx: 1.0,
            vy: f32::NAN,
            vz: 0.0,
            yaw: f32::NAN,
            type_mask: mask,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
        })
    }

    #[test]
    fn given_ignore_bits_when_decoded_then_only_used_fields_count() {
        let mask = Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
        let d = decode_setpoint(&wire(&local(mask, 1.0)))
            .expect("a setpoint")
            .expect("valid: NaN only in ignored fields");
        assert_eq!(
            d.position,
            TargetPosition::LocalNed([Some(1.0), Some(2.0), Some(-3.0)])
        );
        assert!(d.position.is_used());
        assert_eq!(d.vel_ned_mps, [Some(1.0), None, Some(0.0)]);
        assert_eq!(d.acc_ned_mps2, [None; 3]);
        assert_eq!((d.yaw_rad, d.yaw_rate_radps), (None, Some(0.0)));
        let bad = decode_setpoint(&local(mask, f32::INFINITY)).expect("a setpoint");
        assert!(
            matches!(bad, Err(SetpointDecodeError::NonFinite { field: "x", .. })),
            "{bad:?}"
        );
        assert!(bad.expect_err("refused").is_non_finite());
        let force = decode_setpoint(&local(mask | Tm::POSITION_TARGET_TYPEMASK_FORCE_SET, 1.0));
        assert!(matches!(force, Some(Err(SetpointDecodeError::Force(_)))));
        let all_pos = Tm::POSITION_TARGET_TYPEMASK_X_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        let d = decode_setpoint(&local(mask | all_pos, f32::NAN))
            .expect("a setpoint")
            .expect("valid");
        assert!(!d.position.is_used());
        let other = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::DEFAULT);
        assert!(decode_setpoint(&other).is_none());
    }

    #[test]
    fn given_frames_when_decoded_then_the_altitude_reference_follows() {
        #[allow(deprecated)]
        let cases = [
            (MavFrame::MAV_FRAME_GLOBAL, Some(AltitudeReference::Amsl)),
            (
                MavFrame::MAV_FRAME_GLOBAL_INT,
                Some(AltitudeReference::Amsl),
            ),
            (
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                Some(AltitudeReference::AboveHome),
            ),
            (
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                Some(AltitudeReference::AboveHome),
            ),
            (MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, None),
            (MavFrame::MAV_FRAME_BODY_NED, None),
        ];
        for (frame, want) in cases {
            let msg =
                MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
                    lat_int: 520_000_000,
                    lon_int: 51_000_000,
                    alt: 12.5,
                    // (the dialect's default mask is X_IGNORE)
                    type_mask: Tm::empty(),
                    coordinate_frame: frame,
                    ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
                });
            let got = decode_setpoint(&msg).expect("a setpoint");
            match (got, want) {
                (Ok(d), Some(r)) => assert_eq!(
                    d.position,
                    TargetPosition::Global {
                        lat_deg: Some(52.0),
                        lon_deg: Some(5.1),
                        alt_m: Some(12.5),
                        alt_ref: r,
                    },
                    "{frame:?}"
                ),
                (Err(SetpointDecodeError::Frame { frame: f, .. }), None) => assert_eq!(f, frame),
                other => panic!("{frame:?}: {other:?}"),
            }
        }
        let local_in_global =
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                #[allow(deprecated)]
                coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
                ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
            });
        assert!(matches!(
            decode_setpoint(&local_in_global),
            Some(Err(SetpointDecodeError::Frame { .. }))
        ));
    }

    #[test]
    fn given_a_latitude_beyond_the_pole_when_decoded_then_it_is_refused() {
        let msg = |lat_int, mask| {
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
                lat_int,
                lon_int: 1_900_000_000,
                type_mask: mask,
                #[allow(deprecated)]
                coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
                ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
            })
        };
        // The latitude is reported first, the longitude when the latitude is fine or ignored.
        for (lat_int, mask, value) in [
            (910_000_000, Tm::empty(), 91.0),
            (100_000_000, Tm::empty(), 190.0),
            (910_000_000, Tm::POSITION_TARGET_TYPEMASK_X_IGNORE, 190.0),
        ] {
            let got = decode_setpoint(&msg(lat_int, mask)).expect("a setpoint");
            let Err(SetpointDecodeError::NonFinite {
                field, value: v, ..
            }) = got
            else {
                panic!("{got:?}");
            };
            assert_eq!(field, "lat_int/lon_int");
            assert!((v - value).abs() < 1e-9, "{v} vs {value}");
        }
        let ignored = Tm::POSITION_TARGET_TYPEMASK_X_IGNORE | Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE;
        assert!(decode_setpoint(&msg(910_000_000, ignored))
            .expect("a setpoint")
            .is_ok());
    }
}
