//! Flight modes and arming as the emulation honours them: the decoding of
//! the commands that change them (DO_SET_MODE, SET_MODE, ARM_DISARM) into
//! what is accepted and what is refused with which COMMAND_ACK result.
//!
//! The modes (mission, guided, hold) and their numbers per stack and
//! airframe are the table in [`mavins_link::modes`], the one the
//! companion's command path ([`mavins_link::command`]) uses too. Other
//! modes of the stacks exist but are not emulated: asking for one is
//! answered `MAV_RESULT_UNSUPPORTED`.

// SET_MODE is deprecated in common.xml (superseded by DO_SET_MODE), but
// ground stations and MAVROS still send it and both stacks still honour it.
#![allow(deprecated)]

use mavins_link::autopilot::{Airframe, Stack};
use mavins_link::dialect::{MavModeFlag, MavResult, COMMAND_LONG_DATA, SET_MODE_DATA};
use mavins_link::modes;
/// The flight modes the emulation flies (all of [`mavins_link::modes`]'s).
pub use mavins_link::modes::FlightMode;

use super::Flavour;

/// `MAV_CMD_COMPONENT_ARM_DISARM` param2 that forces a disarm in flight.
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;

/// HEARTBEAT `custom_mode` of `mode` for the emulated `flavour`
/// ([`mavins_link::modes::custom_mode`]).
pub fn custom_mode(flavour: Flavour, airframe: Airframe, mode: FlightMode) -> u32 {
    modes::custom_mode(flavour.stack(), airframe, mode)
}

/// The PX4 modes emulated, for refusals: "AUTO.MISSION 4.4, AUTO.LOITER
/// 4.3, OFFBOARD 6".
fn px4_emulated() -> String {
    [FlightMode::Mission, FlightMode::Hold, FlightMode::Guided]
        .map(|m| match modes::px4_main_sub(m) {
            (main, 0) => format!("{} {main}", m.name(Stack::Px4)),
            (main, sub) => format!("{} {main}.{sub}", m.name(Stack::Px4)),
        })
        .join(", ")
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
                (Ok(m), Ok(s)) => modes::px4_flight_mode(m, s).map_or_else(
                    || {
                        unsupported(format!(
                            "PX4 mode {m}.{s} is not emulated ({} are)",
                            px4_emulated()
                        ))
                    },
                    ModeRequest::Mode,
                ),
                _ => unsupported(format!("PX4 mode {main}.{sub} does not exist")),
            }
        }
        Flavour::ArduPilot => {
            let n = c.param2 as u32;
            modes::ardupilot_flight_mode(airframe, n).map_or_else(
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
    modes::flight_mode(flavour.stack(), airframe, m.custom_mode).map_or_else(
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
    fn refusals_list_the_emulated_px4_modes() {
        assert_eq!(
            px4_emulated(),
            "AUTO.MISSION 4.4, AUTO.LOITER 4.3, OFFBOARD 6"
        );
    }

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
