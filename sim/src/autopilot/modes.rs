//! Flight modes and arming as the two stacks encode them, and the decoding
//! of the commands that change them.
//!
//! | mode | PX4 `custom_mode` (main, sub) | ArduPilot Copter | Plane | Rover |
//! |---|---|---|---|---|
//! | [`FlightMode::Mission`] | AUTO.MISSION (4, 4) | AUTO 3 | AUTO 10 | AUTO 10 |
//! | [`FlightMode::Guided`] | OFFBOARD (6, 0) | GUIDED 4 | GUIDED 15 | GUIDED 15 |
//! | [`FlightMode::Hold`] | AUTO.LOITER (4, 3), "Hold" | LOITER 5 | LOITER 12 | HOLD 4 |
//!
//! PX4's `custom_mode` carries the main mode in bits 16–23 and the sub-mode
//! in bits 24–31 ([`ap::px4_custom_mode`]); `MAV_CMD_DO_SET_MODE` carries
//! them as param2 and param3. ArduPilot's is the mode number (param2).
//! Other modes of the stacks exist but are not emulated: asking for one is
//! answered `MAV_RESULT_UNSUPPORTED`.

// SET_MODE is deprecated in common.xml (superseded by DO_SET_MODE), but
// ground stations and MAVROS still send it and both stacks still honour it.
#![allow(deprecated)]

use mavins_link::autopilot::{self as ap, Airframe};
use mavins_link::dialect::{MavModeFlag, MavResult, COMMAND_LONG_DATA, SET_MODE_DATA};

use super::Flavour;

/// PX4 main mode OFFBOARD (`PX4_CUSTOM_MAIN_MODE_OFFBOARD`).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;
/// PX4 AUTO sub-mode LOITER ("Hold", `PX4_CUSTOM_SUB_MODE_AUTO_LOITER`).
pub const PX4_SUB_MODE_AUTO_LOITER: u8 = 3;
/// `MAV_CMD_COMPONENT_ARM_DISARM` param2 that forces a disarm in flight.
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;

/// The flight modes the emulation flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    /// The scenario's plan (PX4 AUTO.MISSION, ArduPilot AUTO).
    Mission,
    /// External setpoints (PX4 OFFBOARD, ArduPilot GUIDED).
    Guided,
    /// Hold where it is (PX4 AUTO.LOITER, ArduPilot LOITER / Rover HOLD).
    Hold,
}

impl FlightMode {
    /// The stack's name of the mode.
    pub fn name(self, flavour: Flavour) -> &'static str {
        match (flavour, self) {
            (Flavour::Px4, FlightMode::Mission) => "AUTO.MISSION",
            (Flavour::Px4, FlightMode::Guided) => "OFFBOARD",
            (Flavour::Px4, FlightMode::Hold) => "AUTO.LOITER",
            (Flavour::ArduPilot, FlightMode::Mission) => "AUTO",
            (Flavour::ArduPilot, FlightMode::Guided) => "GUIDED",
            (Flavour::ArduPilot, FlightMode::Hold) => "LOITER",
        }
    }
}

/// ArduPilot's mode number of `mode` for `airframe`.
fn ardupilot_number(airframe: Airframe, mode: FlightMode) -> u32 {
    match (airframe, mode) {
        (_, FlightMode::Mission) => ap::ardupilot_auto_mode(airframe),
        (Airframe::Multirotor, FlightMode::Guided) => 4,
        (Airframe::FixedWing | Airframe::Rover, FlightMode::Guided) => 15,
        (Airframe::Multirotor, FlightMode::Hold) => 5,
        (Airframe::FixedWing, FlightMode::Hold) => 12,
        (Airframe::Rover, FlightMode::Hold) => 4,
    }
}

/// HEARTBEAT `custom_mode` of `mode`.
pub fn custom_mode(flavour: Flavour, airframe: Airframe, mode: FlightMode) -> u32 {
    match flavour {
        Flavour::Px4 => {
            let (main, sub) = px4_main_sub(mode);
            ap::px4_custom_mode(main, sub)
        }
        Flavour::ArduPilot => ardupilot_number(airframe, mode),
    }
}

fn px4_main_sub(mode: FlightMode) -> (u8, u8) {
    match mode {
        FlightMode::Mission => (ap::PX4_MAIN_MODE_AUTO, ap::PX4_SUB_MODE_AUTO_MISSION),
        FlightMode::Guided => (PX4_MAIN_MODE_OFFBOARD, 0),
        FlightMode::Hold => (ap::PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER),
    }
}

/// The emulated mode with PX4 main mode `main` and sub-mode `sub`
/// (OFFBOARD takes any sub-mode, as PX4 ignores it).
fn from_px4(main: u8, sub: u8) -> Option<FlightMode> {
    match (main, sub) {
        (PX4_MAIN_MODE_OFFBOARD, _) => Some(FlightMode::Guided),
        (ap::PX4_MAIN_MODE_AUTO, ap::PX4_SUB_MODE_AUTO_MISSION) => Some(FlightMode::Mission),
        (ap::PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER) => Some(FlightMode::Hold),
        _ => None,
    }
}

/// The emulated mode ArduPilot mode number `number` means for `airframe`.
fn from_ardupilot(airframe: Airframe, number: u32) -> Option<FlightMode> {
    [FlightMode::Mission, FlightMode::Guided, FlightMode::Hold]
        .into_iter()
        .find(|m| ardupilot_number(airframe, *m) == number)
}

/// A mode request decoded, or why it cannot be honoured.
#[derive(Debug, Clone, PartialEq)]
pub enum ModeRequest {
    /// An emulated mode.
    Mode(FlightMode),
    /// Refused with `result` and a reason for the log.
    Refused {
        /// The COMMAND_ACK result.
        result: MavResult,
        /// Why.
        why: String,
    },
}

fn unsupported(why: String) -> ModeRequest {
    ModeRequest::Refused {
        result: MavResult::MAV_RESULT_UNSUPPORTED,
        why,
    }
}

/// `MAV_CMD_DO_SET_MODE`: param1 base mode (must carry
/// `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`), param2 the custom mode (PX4: main
/// mode), param3 PX4's sub-mode.
pub fn decode_do_set_mode(
    flavour: Flavour,
    airframe: Airframe,
    c: &COMMAND_LONG_DATA,
) -> ModeRequest {
    let whole = |v: f32| v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= 16_777_215.0;
    if !(whole(c.param1) && whole(c.param2) && whole(c.param3)) {
        return ModeRequest::Refused {
            result: MavResult::MAV_RESULT_DENIED,
            why: format!(
                "DO_SET_MODE: params {}, {}, {} are not whole mode numbers",
                c.param1, c.param2, c.param3
            ),
        };
    }
    let base = c.param1 as u32;
    if base & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32 == 0 {
        return unsupported(format!(
            "DO_SET_MODE: base mode {base} without CUSTOM_MODE_ENABLED; only custom modes are emulated"
        ));
    }
    match flavour {
        Flavour::Px4 => {
            let (main, sub) = (c.param2 as u32, c.param3 as u32);
            match (u8::try_from(main), u8::try_from(sub)) {
                (Ok(m), Ok(s)) => from_px4(m, s).map_or_else(
                    || unsupported(format!("PX4 mode {m}.{s} is not emulated (AUTO.MISSION 4.4, AUTO.LOITER 4.3, OFFBOARD 6 are)")),
                    ModeRequest::Mode,
                ),
                _ => unsupported(format!("PX4 mode {main}.{sub} does not exist")),
            }
        }
        Flavour::ArduPilot => {
            let n = c.param2 as u32;
            from_ardupilot(airframe, n).map_or_else(
                || {
                    unsupported(format!(
                        "ArduPilot mode {n} is not emulated for this vehicle"
                    ))
                },
                ModeRequest::Mode,
            )
        }
    }
}

/// The SET_MODE message: `custom_mode` as in HEARTBEAT.
pub fn decode_set_mode(flavour: Flavour, airframe: Airframe, m: &SET_MODE_DATA) -> ModeRequest {
    if !m
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    {
        return unsupported(format!(
            "SET_MODE: base mode {} without CUSTOM_MODE_ENABLED; only custom modes are emulated",
            m.base_mode.bits()
        ));
    }
    let found = match flavour {
        Flavour::Px4 => from_px4(
            ((m.custom_mode >> 16) & 0xFF) as u8,
            ((m.custom_mode >> 24) & 0xFF) as u8,
        ),
        Flavour::ArduPilot => from_ardupilot(airframe, m.custom_mode),
    };
    found.map_or_else(
        || {
            unsupported(format!(
                "SET_MODE: custom mode {:#x} is not emulated",
                m.custom_mode
            ))
        },
        ModeRequest::Mode,
    )
}

/// An arm or disarm request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmRequest {
    /// Arm (param1 = 1).
    Arm,
    /// Disarm (param1 = 0); `force` with param2 = 21196.
    Disarm {
        /// Forced (allowed in flight).
        force: bool,
    },
}

/// `MAV_CMD_COMPONENT_ARM_DISARM`: param1 1 arm / 0 disarm, param2 21196
/// forces; `None` for another param1.
pub fn decode_arm(c: &COMMAND_LONG_DATA) -> Option<ArmRequest> {
    if c.param1 == 1.0 {
        Some(ArmRequest::Arm)
    } else if c.param1 == 0.0 {
        Some(ArmRequest::Disarm {
            force: c.param2 == FORCE_DISARM_MAGIC,
        })
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_mode_round_trips_through_its_number() {
        for flavour in [Flavour::Px4, Flavour::ArduPilot] {
            for airframe in [Airframe::Multirotor, Airframe::FixedWing, Airframe::Rover] {
                for mode in [FlightMode::Mission, FlightMode::Guided, FlightMode::Hold] {
                    let cm = custom_mode(flavour, airframe, mode);
                    let m = SET_MODE_DATA {
                        custom_mode: cm,
                        target_system: 1,
                        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    };
                    assert_eq!(
                        decode_set_mode(flavour, airframe, &m),
                        ModeRequest::Mode(mode)
                    );
                }
            }
        }
        assert_eq!(
            custom_mode(Flavour::Px4, Airframe::Multirotor, FlightMode::Guided),
            6 << 16
        );
        assert_eq!(
            custom_mode(Flavour::Px4, Airframe::Multirotor, FlightMode::Hold),
            (4 << 16) | (3 << 24)
        );
        assert_eq!(
            custom_mode(Flavour::ArduPilot, Airframe::FixedWing, FlightMode::Guided),
            15
        );
        assert_eq!(
            custom_mode(Flavour::ArduPilot, Airframe::Multirotor, FlightMode::Hold),
            5
        );
    }
}
