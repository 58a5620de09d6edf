//! The autopilot's firmware version, from AUTOPILOT_VERSION (148), which
//! PX4 and ArduPilot send when asked (`MAV_CMD_REQUEST_MESSAGE`):
//! `flight_sw_version` packs major, minor and patch into its three high
//! bytes and the release type (`FIRMWARE_VERSION_TYPE`: 0 dev, 64 alpha,
//! 128 beta, 192 release candidate, 255 official) into the low one.

use std::fmt;

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage, MavProtocolCapability};

/// AUTOPILOT_VERSION's message id.
pub const MSG_AUTOPILOT_VERSION: u32 = 148;

/// A firmware version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FirmwareVersion {
    /// Major.
    pub major: u8,
    /// Minor.
    pub minor: u8,
    /// Patch.
    pub patch: u8,
    /// Release type (`FIRMWARE_VERSION_TYPE`; 255 official).
    pub kind: u8,
}

impl FirmwareVersion {
    /// An official release `major.minor.patch`.
    pub const fn release(major: u8, minor: u8, patch: u8) -> Self {
        Self {
            major,
            minor,
            patch,
            kind: 255,
        }
    }

    /// From AUTOPILOT_VERSION's `flight_sw_version`; `None` for 0 (not
    /// filled in).
    pub fn from_flight_sw_version(v: u32) -> Option<Self> {
        let [kind, patch, minor, major] = v.to_le_bytes();
        (v != 0).then_some(Self {
            major,
            minor,
            patch,
            kind,
        })
    }

    /// The packed `flight_sw_version`.
    pub fn flight_sw_version(self) -> u32 {
        u32::from_le_bytes([self.kind, self.patch, self.minor, self.major])
    }

    /// True when `major.minor` is within `[from, to)` (patch ignored).
    pub fn minor_in(self, from: (u8, u8), to: (u8, u8)) -> bool {
        let v = (self.major, self.minor);
        v >= from && v < to
    }
}

/// A version string that is not `MAJOR.MINOR.PATCH`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("firmware version '{0}' is not MAJOR.MINOR.PATCH with each 0-255 (e.g. 1.13.3, 4.5.7)")]
pub struct VersionError(pub String);

impl std::str::FromStr for FirmwareVersion {
    type Err = VersionError;

    /// `MAJOR.MINOR.PATCH` (an optional leading `v`), an official release.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || VersionError(s.to_string());
        let parts: Vec<u8> = s
            .trim()
            .trim_start_matches('v')
            .split('.')
            .map(|p| p.parse::<u8>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        match parts[..] {
            [major, minor, patch] => Ok(Self::release(major, minor, patch)),
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}.{}", self.major, self.minor, self.patch)?;
        match self.kind {
            255 => Ok(()),
            0 => write!(f, " (dev)"),
            64..=127 => write!(f, " (alpha)"),
            128..=191 => write!(f, " (beta)"),
            _ => write!(f, " (rc)"),
        }
    }
}

/// The firmware version AUTOPILOT_VERSION carries, if filled in; `None`
/// for every other message.
pub fn decode_autopilot_version(msg: &MavMessage) -> Option<Option<FirmwareVersion>> {
    match msg {
        MavMessage::AUTOPILOT_VERSION(m) => {
            Some(FirmwareVersion::from_flight_sw_version(m.flight_sw_version))
        }
        _ => None,
    }
}

/// AUTOPILOT_VERSION as an autopilot answers it (the simulator):
/// `version`, MAVLink 2 and the SET_POSITION_TARGET capabilities.
pub fn autopilot_version(version: FirmwareVersion, uid: u64) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(apm::AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        flight_sw_version: version.flight_sw_version(),
        uid,
        ..apm::AUTOPILOT_VERSION_DATA::DEFAULT
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode_frame, FrameParser};

    /// PX4 v1.13.3 official: 0x010D03FF (PX4's `px4_firmware_version()`
    /// packs major << 24 | minor << 16 | patch << 8 | type).
    #[test]
    fn flight_sw_version_packs_major_minor_patch_and_type() {
        let v = FirmwareVersion::from_flight_sw_version(0x010D_03FF).expect("filled in");
        assert_eq!(v, FirmwareVersion::release(1, 13, 3));
        assert_eq!(v.to_string(), "1.13.3");
        assert_eq!(v.flight_sw_version(), 0x010D_03FF);
        assert!(v.minor_in((1, 12), (1, 14)));
        assert!(!FirmwareVersion::release(1, 14, 0).minor_in((1, 12), (1, 14)));
        assert!(!FirmwareVersion::release(1, 11, 9).minor_in((1, 12), (1, 14)));
        let beta = FirmwareVersion::from_flight_sw_version(0x0405_0080).expect("filled in");
        assert_eq!(beta.to_string(), "4.5.0 (beta)");
        assert_eq!(FirmwareVersion::from_flight_sw_version(0), None);
        assert_eq!("v1.13.3".parse(), Ok(FirmwareVersion::release(1, 13, 3)));
        for bad in ["1.13", "1.13.3.1", "1.256.0", "x", ""] {
            assert!(bad.parse::<FirmwareVersion>().is_err(), "{bad}");
        }
    }

    #[test]
    fn autopilot_version_round_trips_through_a_frame() {
        let v = FirmwareVersion::release(4, 5, 7);
        let bytes = encode_frame(&crate::outbound::header(1, 1), &autopilot_version(v, 42));
        let mut p = FrameParser::new();
        p.push(&bytes);
        let (_, m) = p.next_message().expect("a frame");
        assert_eq!(decode_autopilot_version(&m), Some(Some(v)));
        assert_eq!(
            decode_autopilot_version(&crate::outbound::heartbeat(apm::MavState::MAV_STATE_ACTIVE)),
            None
        );
    }
}
