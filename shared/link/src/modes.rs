//! Flight modes as PX4 and ArduPilot number them: the one table of the
//! `custom_mode` values mavins commands, reports and emulates.
//!
//! | mode | PX4 `custom_mode` (main, sub) | ArduPilot Copter | Plane | Rover |
//! |---|---|---|---|---|
//! | [`FlightMode::Mission`] | AUTO.MISSION (4, 4) | AUTO 3 | AUTO 10 | AUTO 10 |
//! | [`FlightMode::Guided`] | OFFBOARD (6, 0) | GUIDED 4 | GUIDED 15 | GUIDED 15 |
//! | [`FlightMode::Hold`] | AUTO.LOITER (4, 3), "Hold" | LOITER 5 | LOITER 12 | HOLD 4 |
//!
//! PX4's `custom_mode` carries the main mode in bits 16–23 and the sub-mode
//! in bits 24–31 ([`px4_custom_mode`]); `MAV_CMD_DO_SET_MODE` carries them
//! as param2 and param3. ArduPilot's is the mode number (param2). Other
//! modes of the stacks exist; mavins neither commands nor emulates them
//! ([`flight_mode`] is `None` for them).
//!
//! The companion's command path ([`crate::command::guided_mode`],
//! [`crate::command::is_guided`], [`crate::command::hold_mode`]) and the
//! simulator's autopilot emulation both read this table.
//!
//! ```
//! use mavins_link::autopilot::{Airframe, Stack};
//! use mavins_link::modes::{custom_mode, flight_mode, FlightMode};
//! let cm = custom_mode(Stack::Px4, Airframe::Multirotor, FlightMode::Hold);
//! assert_eq!(cm, 0x0304_0000);
//! assert_eq!(flight_mode(Stack::Px4, Airframe::Multirotor, cm), Some(FlightMode::Hold));
//! assert_eq!(custom_mode(Stack::ArduPilot, Airframe::FixedWing, FlightMode::Guided), 15);
//! ```

use crate::autopilot::{Airframe, Stack};

/// PX4 main mode AUTO (`PX4_CUSTOM_MAIN_MODE_AUTO`).
pub const PX4_MAIN_MODE_AUTO: u8 = 4;
/// PX4 main mode OFFBOARD (`PX4_CUSTOM_MAIN_MODE_OFFBOARD`).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;
/// PX4 AUTO sub-mode LOITER ("Hold", `PX4_CUSTOM_SUB_MODE_AUTO_LOITER`).
pub const PX4_SUB_MODE_AUTO_LOITER: u8 = 3;
/// PX4 AUTO sub-mode MISSION (`PX4_CUSTOM_SUB_MODE_AUTO_MISSION`).
pub const PX4_SUB_MODE_AUTO_MISSION: u8 = 4;

/// The flight modes mavins knows: the vehicle flies its own plan, follows
/// external setpoints, or holds where it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    /// The autopilot's plan (PX4 AUTO.MISSION, ArduPilot AUTO).
    Mission,
    /// External setpoints (PX4 OFFBOARD, ArduPilot GUIDED).
    Guided,
    /// Hold where it is (PX4 AUTO.LOITER, ArduPilot LOITER / Rover HOLD).
    Hold,
}

impl FlightMode {
    /// Every mode, in declaration order.
    pub const ALL: [FlightMode; 3] = [FlightMode::Mission, FlightMode::Guided, FlightMode::Hold];

    /// The stack's name of the mode (ArduPilot's hold is named LOITER for
    /// every airframe, though Rover calls it HOLD).
    pub fn name(self, stack: Stack) -> &'static str {
        match (stack, self) {
            (Stack::Px4, FlightMode::Mission) => "AUTO.MISSION",
            (Stack::Px4, FlightMode::Guided) => "OFFBOARD",
            (Stack::Px4, FlightMode::Hold) => "AUTO.LOITER",
            (Stack::ArduPilot, FlightMode::Mission) => "AUTO",
            (Stack::ArduPilot, FlightMode::Guided) => "GUIDED",
            (Stack::ArduPilot, FlightMode::Hold) => "LOITER",
        }
    }
}

/// PX4's `custom_mode` encoding: main mode in bits 16–23, sub-mode in bits
/// 24–31 (`px4_custom_mode` union in PX4's `px4_custom_mode.h`).
pub fn px4_custom_mode(main_mode: u8, sub_mode: u8) -> u32 {
    (u32::from(main_mode) << 16) | (u32::from(sub_mode) << 24)
}

/// PX4's (main mode, sub-mode) of a `custom_mode`: bits 16–23, 24–31.
pub fn px4_main_sub_of(custom_mode: u32) -> (u8, u8) {
    (
        ((custom_mode >> 16) & 0xFF) as u8,
        ((custom_mode >> 24) & 0xFF) as u8,
    )
}

/// PX4's (main mode, sub-mode) of `mode` (OFFBOARD has sub-mode 0).
pub fn px4_main_sub(mode: FlightMode) -> (u8, u8) {
    match mode {
        FlightMode::Mission => (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION),
        FlightMode::Guided => (PX4_MAIN_MODE_OFFBOARD, 0),
        FlightMode::Hold => (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER),
    }
}

/// The mode with PX4 main mode `main` and sub-mode `sub`; OFFBOARD takes
/// any sub-mode, as PX4 ignores it. `None` for a mode not in the table.
pub fn px4_flight_mode(main: u8, sub: u8) -> Option<FlightMode> {
    match (main, sub) {
        (PX4_MAIN_MODE_OFFBOARD, _) => Some(FlightMode::Guided),
        (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION) => Some(FlightMode::Mission),
        (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER) => Some(FlightMode::Hold),
        _ => None,
    }
}

/// ArduPilot's mode number of `mode` for `airframe` (Copter, Plane, Rover).
pub fn ardupilot_mode_number(airframe: Airframe, mode: FlightMode) -> u32 {
    match (airframe, mode) {
        (Airframe::Multirotor, FlightMode::Mission) => 3,
        (Airframe::FixedWing | Airframe::Rover, FlightMode::Mission) => 10,
        (Airframe::Multirotor, FlightMode::Guided) => 4,
        (Airframe::FixedWing | Airframe::Rover, FlightMode::Guided) => 15,
        (Airframe::Multirotor, FlightMode::Hold) => 5,
        (Airframe::FixedWing, FlightMode::Hold) => 12,
        (Airframe::Rover, FlightMode::Hold) => 4,
    }
}

/// ArduPilot's AUTO mode number for an airframe (Copter `AUTO` = 3, Plane
/// and Rover `AUTO` = 10): the `custom_mode` of a vehicle flying a mission.
pub fn ardupilot_auto_mode(airframe: Airframe) -> u32 {
    ardupilot_mode_number(airframe, FlightMode::Mission)
}

/// The mode ArduPilot mode number `number` means for `airframe`; `None`
/// for a mode not in the table.
pub fn ardupilot_flight_mode(airframe: Airframe, number: u32) -> Option<FlightMode> {
    FlightMode::ALL
        .into_iter()
        .find(|m| ardupilot_mode_number(airframe, *m) == number)
}

/// HEARTBEAT / SET_MODE `custom_mode` of `mode` on `stack` and `airframe`
/// (PX4's does not depend on the airframe).
pub fn custom_mode(stack: Stack, airframe: Airframe, mode: FlightMode) -> u32 {
    match stack {
        Stack::Px4 => {
            let (main, sub) = px4_main_sub(mode);
            px4_custom_mode(main, sub)
        }
        Stack::ArduPilot => ardupilot_mode_number(airframe, mode),
    }
}

/// The mode a HEARTBEAT / SET_MODE `custom_mode` means on `stack` and
/// `airframe`, `None` for a mode not in the table. PX4: only bits 16–31
/// are read, and any sub-mode of OFFBOARD is OFFBOARD.
pub fn flight_mode(stack: Stack, airframe: Airframe, custom_mode: u32) -> Option<FlightMode> {
    match stack {
        Stack::Px4 => {
            let (main, sub) = px4_main_sub_of(custom_mode);
            px4_flight_mode(main, sub)
        }
        Stack::ArduPilot => ardupilot_flight_mode(airframe, custom_mode),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const AIRFRAMES: [Airframe; 3] = [Airframe::Multirotor, Airframe::FixedWing, Airframe::Rover];

    #[test]
    fn every_mode_round_trips_through_its_number() {
        for stack in [Stack::Px4, Stack::ArduPilot] {
            for airframe in AIRFRAMES {
                for mode in FlightMode::ALL {
                    let cm = custom_mode(stack, airframe, mode);
                    assert_eq!(
                        flight_mode(stack, airframe, cm),
                        Some(mode),
                        "{stack:?} {airframe:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_table_holds_the_stacks_numbers() {
        let px4 = |m| custom_mode(Stack::Px4, Airframe::Multirotor, m);
        assert_eq!(px4(FlightMode::Mission), 0x0404_0000);
        assert_eq!(px4(FlightMode::Guided), 0x0006_0000);
        assert_eq!(px4(FlightMode::Hold), 0x0304_0000);
        let ap = |a| FlightMode::ALL.map(|m| custom_mode(Stack::ArduPilot, a, m));
        assert_eq!(ap(Airframe::Multirotor), [3, 4, 5]);
        assert_eq!(ap(Airframe::FixedWing), [10, 15, 12]);
        assert_eq!(ap(Airframe::Rover), [10, 15, 4]);
        assert_eq!(ardupilot_auto_mode(Airframe::Rover), 10);
    }

    #[test]
    fn other_modes_are_not_in_the_table() {
        // PX4 POSCTL (3.0), AUTO.RTL (4.5); OFFBOARD with any sub-mode is OFFBOARD.
        assert_eq!(
            flight_mode(Stack::Px4, Airframe::Multirotor, px4_custom_mode(3, 0)),
            None
        );
        assert_eq!(
            flight_mode(Stack::Px4, Airframe::Multirotor, px4_custom_mode(4, 5)),
            None
        );
        assert_eq!(
            flight_mode(Stack::Px4, Airframe::Multirotor, px4_custom_mode(6, 7)),
            Some(FlightMode::Guided)
        );
        // ArduPilot Copter STABILIZE 0, RTL 6; Plane GUIDED is not Copter's.
        assert_eq!(flight_mode(Stack::ArduPilot, Airframe::Multirotor, 0), None);
        assert_eq!(flight_mode(Stack::ArduPilot, Airframe::Multirotor, 6), None);
        assert_eq!(
            flight_mode(Stack::ArduPilot, Airframe::Multirotor, 15),
            None
        );
        assert_eq!(px4_main_sub_of(0x0304_0000), (4, 3));
    }
}
