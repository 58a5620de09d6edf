//! Sans-I/O MAVLink frame parsing with counted rejections, and frame encoding.
//!
//! [`FrameParser`] takes bytes in any chunking (a serial read, a UDP
//! datagram, a capture file) and yields decoded `ardupilotmega` messages. It
//! accepts exactly the frames the mavlink 0.21 reader accepts (same marker
//! search, incompatibility-flag check, CRC with the dialect's CRC_EXTRA,
//! one-byte resynchronisation after a rejected candidate; checked by a
//! differential property test), but unlike that reader it *counts* what it
//! rejects, so a bad baud rate or a noisy radio shows up as
//! [`FrameStats::crc_errors`] instead of silence.
//!
//! Signed frames are accepted without verifying the signature (as the
//! mavlink reader does without a signing key).
//!
//! Latency caveat (inherent in MAVLink framing, same in the mavlink reader):
//! a corrupted byte can create a false start marker whose length byte claims
//! up to 255 bytes; the frames behind it are held until enough bytes have
//! arrived to reject the candidate — up to 280 bytes of added delay (49 ms at
//! 57600 baud, 3 ms at 921600 baud). Clock alignment should expect such
//! outliers on noisy links.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

/// MAVLink 1 start-of-frame marker.
const STX_V1: u8 = 0xFE;
/// MAVLink 2 start-of-frame marker.
const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: the frame carries a 13-byte signature.
const IFLAG_SIGNED: u8 = 0x01;
/// MAVLink 2 incompatibility flag: 32-bit system id (mavlink 0.21 extension).
const IFLAG_SYSID32: u8 = 0x02;
/// Signature length of a signed MAVLink 2 frame, bytes.
const SIGNATURE_LEN: usize = 13;

/// Counters of a [`FrameParser`]. All counts are frames except the byte counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Bytes pushed into the parser.
    pub bytes_in: u64,
    /// Frames that passed the CRC and decoded into a [`MavMessage`].
    pub frames_ok: u64,
    /// Complete candidate frames of a message id the dialect knows whose CRC
    /// did not match (corruption, or a marker byte inside other data).
    pub crc_errors: u64,
    /// Candidates whose message id the dialect does not know (another
    /// dialect's message, or a corrupted id).
    pub unknown_ids: u64,
    /// CRC-valid frames whose payload did not decode (an enum value the
    /// dialect does not define).
    pub parse_errors: u64,
    /// MAVLink 2 candidates with incompatibility flags we cannot handle.
    pub bad_flags: u64,
    /// Bytes dropped while searching for a frame start (noise, a rejected
    /// candidate's marker byte, MAVLink 1 frames when not accepted).
    pub bytes_discarded: u64,
}

/// Incremental MAVLink frame parser over pushed bytes; see the
/// [module documentation](self).
#[derive(Debug, Clone)]
pub struct FrameParser {
    buf: Vec<u8>,
    start: usize,
    accept_v1: bool,
    stats: FrameStats,
}

impl Default for FrameParser {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameParser {
    /// A parser for MAVLink 2 frames only (MAVLink 1 bytes count as discarded).
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4096),
            start: 0,
            accept_v1: false,
            stats: FrameStats::default(),
        }
    }

    /// A parser that accepts MAVLink 1 and MAVLink 2 frames.
    pub fn accepting_mavlink1() -> Self {
        Self {
            accept_v1: true,
            ..Self::new()
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
        self.stats.bytes_in += bytes.len() as u64;
    }

    /// Bytes held waiting for the rest of a frame.
    pub fn buffered_len(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Counters so far.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// The next decoded message in the pushed bytes, or `None` when more
    /// bytes are needed. Rejected candidates are counted in
    /// [`stats`](Self::stats) and skipped. Never panics.
    pub fn next_message(&mut self) -> Option<(MavHeader, MavMessage)> {
        loop {
            // Seek the next frame marker.
            let pending = &self.buf[self.start..];
            let accept_v1 = self.accept_v1;
            match pending
                .iter()
                .position(|&b| b == STX_V2 || (accept_v1 && b == STX_V1))
            {
                Some(offset) => {
                    self.start += offset;
                    self.stats.bytes_discarded += offset as u64;
                }
                None => {
                    self.stats.bytes_discarded += pending.len() as u64;
                    self.buf.clear();
                    self.start = 0;
                    return None;
                }
            }

            let cand = &self.buf[self.start..];
            let v2 = cand[0] == STX_V2;
            if cand.len() < if v2 { 3 } else { 2 } {
                return None;
            }
            let flags = if v2 { cand[2] } else { 0 };
            if flags & !(IFLAG_SIGNED | IFLAG_SYSID32) != 0 {
                self.stats.bad_flags += 1;
                self.reject();
                continue;
            }
            let payload_len = usize::from(cand[1]);
            let sysid32 = flags & IFLAG_SYSID32 != 0;
            let header_len = match (v2, sysid32) {
                (false, _) => 5,
                (true, false) => 9,
                (true, true) => 12,
            };
            let signature_len = if flags & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            let checksum_at = 1 + header_len + payload_len;
            let frame_len = checksum_at + 2 + signature_len;
            if cand.len() < frame_len {
                return None;
            }

            let msg_id = match (v2, sysid32) {
                (false, _) => u32::from(cand[5]),
                (true, false) => u32::from_le_bytes([cand[7], cand[8], cand[9], 0]),
                (true, true) => u32::from_le_bytes([cand[10], cand[11], cand[12], 0]),
            };
            let expected = u16::from_le_bytes([cand[checksum_at], cand[checksum_at + 1]]);
            let actual =
                mavlink::calculate_crc(&cand[1..checksum_at], MavMessage::extra_crc(msg_id));
            if actual != expected {
                if is_known_id(msg_id) {
                    self.stats.crc_errors += 1;
                } else {
                    self.stats.unknown_ids += 1;
                }
                self.reject();
                continue;
            }

            let header = match (v2, sysid32) {
                (false, _) => MavHeader {
                    sequence: cand[2],
                    system_id: u32::from(cand[3]),
                    component_id: cand[4],
                },
                (true, false) => MavHeader {
                    sequence: cand[4],
                    system_id: u32::from(cand[5]),
                    component_id: cand[6],
                },
                (true, true) => MavHeader {
                    sequence: cand[4],
                    system_id: u32::from_le_bytes([cand[5], cand[6], cand[7], cand[8]]),
                    component_id: cand[9],
                },
            };
            let version = if v2 {
                MavlinkVersion::V2
            } else {
                MavlinkVersion::V1
            };
            let parsed = MavMessage::parse(version, msg_id, &cand[1 + header_len..checksum_at]);
            self.start += frame_len;
            match parsed {
                Ok(msg) => {
                    self.stats.frames_ok += 1;
                    return Some((header, msg));
                }
                Err(ParserError::UnknownMessage { .. }) => self.stats.unknown_ids += 1,
                Err(_) => self.stats.parse_errors += 1,
            }
        }
    }

    /// Drops the candidate's marker byte and searches again from the next byte.
    fn reject(&mut self) {
        self.start += 1;
        self.stats.bytes_discarded += 1;
    }
}

/// True when the dialect defines message `id`.
fn is_known_id(id: u32) -> bool {
    MavMessage::default_message_from_id(id).is_some()
}

/// The MAVLink message id of `msg` (e.g. 105 for HIGHRES_IMU).
pub fn message_id(msg: &MavMessage) -> u32 {
    Message::message_id(msg)
}

/// The MAVLink name of `msg` (e.g. `"HIGHRES_IMU"`).
pub fn message_name(msg: &MavMessage) -> &'static str {
    Message::message_name(msg)
}

/// Bytes of one unsigned MAVLink 2 frame of message `id` with its whole
/// payload (extensions included: 10 header bytes, the payload, 2 checksum
/// bytes) — an upper bound, as trailing zeros are truncated — for the
/// messages whose rates the programs fit into a link: the streams a
/// companion asks an autopilot for (the IMU messages, GPS_RAW_INT,
/// GPS2_RAW, ATTITUDE) and the estimates it sends back (ODOMETRY,
/// VISION_POSITION_ESTIMATE, VISION_SPEED_ESTIMATE, GPS_INPUT); `None` for
/// other ids. A signed frame is 13 bytes longer.
pub fn stream_frame_len(id: u32) -> Option<usize> {
    use crate::dialect::*;
    use mavlink::MessageData;
    let payload = match id {
        HIGHRES_IMU_DATA::ID => HIGHRES_IMU_DATA::ENCODED_LEN,
        RAW_IMU_DATA::ID => RAW_IMU_DATA::ENCODED_LEN,
        SCALED_IMU_DATA::ID => SCALED_IMU_DATA::ENCODED_LEN,
        SCALED_IMU2_DATA::ID => SCALED_IMU2_DATA::ENCODED_LEN,
        SCALED_IMU3_DATA::ID => SCALED_IMU3_DATA::ENCODED_LEN,
        GPS_RAW_INT_DATA::ID => GPS_RAW_INT_DATA::ENCODED_LEN,
        GPS2_RAW_DATA::ID => GPS2_RAW_DATA::ENCODED_LEN,
        ATTITUDE_DATA::ID => ATTITUDE_DATA::ENCODED_LEN,
        ODOMETRY_DATA::ID => ODOMETRY_DATA::ENCODED_LEN,
        VISION_POSITION_ESTIMATE_DATA::ID => VISION_POSITION_ESTIMATE_DATA::ENCODED_LEN,
        VISION_SPEED_ESTIMATE_DATA::ID => VISION_SPEED_ESTIMATE_DATA::ENCODED_LEN,
        GPS_INPUT_DATA::ID => GPS_INPUT_DATA::ENCODED_LEN,
        _ => return None,
    };
    Some(10 + payload + 2)
}

/// Serialises `msg` as one unsigned MAVLink 2 frame with `header` (sequence
/// number included as given), trailing zero bytes of the payload truncated as
/// the protocol prescribes.
pub fn encode_frame(header: &MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(*header, msg);
    raw.raw_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        self as apm, MavAutopilot, MavModeFlag, MavState, MavType,
    };
    use mavlink::MessageData;

    /// GIVEN a HIGHRES_IMU and an ATTITUDE with no zero byte at the end of
    /// their payloads WHEN encoded THEN the frame is exactly
    /// `stream_frame_len` long (the bound is reached), and ids outside
    /// the streams have none.
    #[test]
    fn a_full_stream_frame_is_as_long_as_its_bound() {
        let imu = MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
            time_usec: 1,
            xacc: 1.0,
            fields_updated: apm::HighresImuUpdatedFlags::all(),
            id: 1,
            ..Default::default()
        });
        let att = MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
            yawspeed: 1.0,
            ..Default::default()
        });
        for (msg, id) in [(imu, 105), (att, 30)] {
            let frame = encode_frame(&MavHeader::default(), &msg);
            assert_eq!(Some(frame.len()), stream_frame_len(id), "id {id}");
        }
        assert_eq!(stream_frame_len(105), Some(75));
        assert_eq!(stream_frame_len(27), Some(41));
        assert_eq!(stream_frame_len(0), None);
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn hdr(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        }
    }

    #[test]
    fn round_trips_a_frame_byte_by_byte() {
        let bytes = encode_frame(&hdr(7), &heartbeat());
        assert_eq!(bytes[0], STX_V2);
        let mut p = FrameParser::new();
        let mut got = Vec::new();
        for b in &bytes {
            p.push(std::slice::from_ref(b));
            while let Some(m) = p.next_message() {
                got.push(m);
            }
        }
        assert_eq!(got, vec![(hdr(7), heartbeat())]);
        assert_eq!(p.stats().frames_ok, 1);
        assert_eq!(p.buffered_len(), 0);
    }

    #[test]
    fn counts_a_corrupted_frame_and_recovers_the_next() {
        let mut bytes = encode_frame(&hdr(1), &heartbeat());
        let n = bytes.len();
        bytes[n - 3] ^= 0x40; // a payload byte
        bytes.extend(encode_frame(&hdr(2), &heartbeat()));
        let mut p = FrameParser::new();
        p.push(&bytes);
        assert_eq!(p.next_message(), Some((hdr(2), heartbeat())));
        assert_eq!(p.next_message(), None);
        let s = p.stats();
        assert_eq!((s.frames_ok, s.crc_errors), (1, 1));
        assert_eq!(s.bytes_discarded, n as u64);
    }

    #[test]
    fn counts_bad_enum_values_as_parse_errors() {
        // HEARTBEAT with system_status = 200 (not a MAV_STATE): valid CRC,
        // payload does not decode.
        let mut bytes = encode_frame(&hdr(1), &heartbeat());
        // payload offset 10; system_status is byte 7 of the payload.
        bytes[10 + 7] = 200;
        let crc_at = bytes.len() - 2;
        let crc = mavlink::calculate_crc(&bytes[1..crc_at], apm::HEARTBEAT_DATA::EXTRA_CRC);
        bytes[crc_at..].copy_from_slice(&crc.to_le_bytes());
        let mut p = FrameParser::new();
        p.push(&bytes);
        assert_eq!(p.next_message(), None);
        assert_eq!(p.stats().parse_errors, 1);
    }

    #[test]
    fn mavlink1_frames_only_when_asked() {
        let mut raw = mavlink::MAVLinkV1MessageRaw::new();
        raw.serialize_message(hdr(3), &heartbeat());
        let bytes = raw.raw_bytes().to_vec();
        let mut v2_only = FrameParser::new();
        v2_only.push(&bytes);
        assert_eq!(v2_only.next_message(), None);
        let mut any = FrameParser::accepting_mavlink1();
        any.push(&bytes);
        assert_eq!(any.next_message(), Some((hdr(3), heartbeat())));
    }
}
