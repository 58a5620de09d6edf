//! The command path to an autopilot: flight-mode semantics (which
//! `custom_mode` is GUIDED / OFFBOARD, which is the hold we hand control
//! back in), position-target setpoints, mode changes.
//!
//! Mode numbers: ArduPilot Copter GUIDED 4, LOITER 5; Plane GUIDED 15,
//! LOITER 12; Rover GUIDED 15, HOLD 4. PX4: main mode OFFBOARD 6; AUTO (4)
//! sub-mode LOITER 3 ("Hold"), in the `custom_mode` layout of
//! [`crate::autopilot::px4_custom_mode`].

use mavlink::dialects::ardupilotmega::{
    self as apm, MavCmd, MavFrame, MavMessage, MavModeFlag, PositionTargetTypemask,
};

use crate::autopilot::{px4_custom_mode, Airframe, Stack};

/// PX4 main mode OFFBOARD (`PX4_CUSTOM_MAIN_MODE_OFFBOARD`).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;
/// PX4 AUTO sub-mode LOITER ("Hold", `PX4_CUSTOM_SUB_MODE_AUTO_LOITER`).
pub const PX4_SUB_MODE_AUTO_LOITER: u8 = 3;

/// The `custom_mode` in which the autopilot follows external setpoints:
/// ArduPilot GUIDED, PX4 OFFBOARD.
pub fn guided_mode(stack: Stack, airframe: Airframe) -> u32 {
    match stack {
        Stack::Px4 => px4_custom_mode(PX4_MAIN_MODE_OFFBOARD, 0),
        Stack::ArduPilot => match airframe {
            Airframe::Multirotor => 4,
            Airframe::FixedWing | Airframe::Rover => 15,
        },
    }
}

/// True when `custom_mode` is the mode that follows external setpoints (for
/// PX4 only the main mode is compared: the sub-mode byte is 0 in OFFBOARD).
pub fn is_guided(stack: Stack, airframe: Airframe, custom_mode: u32) -> bool {
    match stack {
        Stack::Px4 => (custom_mode >> 16) & 0xFF == u32::from(PX4_MAIN_MODE_OFFBOARD),
        Stack::ArduPilot => custom_mode == guided_mode(stack, airframe),
    }
}

/// The mode control is handed back in after a manoeuvre or an abort we
/// decided: the vehicle holds where it is (ArduPilot Copter / Plane LOITER,
/// Rover HOLD; PX4 AUTO.LOITER, "Hold").
pub fn hold_mode(stack: Stack, airframe: Airframe) -> u32 {
    match stack {
        Stack::Px4 => px4_custom_mode(
            crate::autopilot::PX4_MAIN_MODE_AUTO,
            PX4_SUB_MODE_AUTO_LOITER,
        ),
        Stack::ArduPilot => match airframe {
            Airframe::Multirotor => 5,
            Airframe::FixedWing => 12,
            Airframe::Rover => 4,
        },
    }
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
        Stack::Px4 => (
            ((custom_mode >> 16) & 0xFF) as f32,
            ((custom_mode >> 24) & 0xFF) as f32,
        ),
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

/// COMMAND_ACK for `command` with `result` to (`target_system`,
/// `target_component`), no progress or extra result.
pub fn command_ack(
    command: MavCmd,
    result: apm::MavResult,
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

/// SET_POSITION_TARGET_GLOBAL_INT in `MAV_FRAME_GLOBAL_INT` (altitude
/// AMSL) with position, velocity, acceleration, yaw and yaw rate all used
/// (`type_mask` 0), to (`target_system`, `target_component`);
/// `time_boot_ms` is ours.
pub fn set_position_target_global(
    time_boot_ms: u32,
    target_system: u8,
    target_component: u8,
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
            type_mask: PositionTargetTypemask::empty(),
            target_system,
            target_component,
            // 5, deprecated in favour of MAV_FRAME_GLOBAL (0) since 2024, but
            // the value every PX4 and ArduPilot release accepts here.
            #[allow(deprecated)]
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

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
            set_position_target_global(7, 1, 1, &sp).expect("test data")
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
            set_position_target_global(7, 1, 1, &bad),
            Err(SetpointError::NotFinite)
        );
    }
}
