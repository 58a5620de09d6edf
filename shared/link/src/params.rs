//! The read half of MAVLink's parameter protocol: PARAM_REQUEST_READ by
//! name, PARAM_VALUE decoded. `mavins-onboard` reads the autopilot's IMU
//! filter cutoffs with it; the simulator's ArduPilot answers.

use thiserror::Error;

use crate::dialect::{self as apm, MavParamType};
use crate::MavMessage;

/// Longest parameter name, bytes (`param_id` is `char[16]`, NUL-terminated
/// only when shorter).
pub const PARAM_ID_MAX_LEN: usize = 16;

/// A parameter name the protocol cannot carry.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParamError {
    /// Empty, longer than 16 bytes, or not printable ASCII.
    #[error("parameter name '{0}' must be 1–16 printable ASCII characters")]
    InvalidName(String),
}

/// A parameter as PARAM_VALUE reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValue {
    /// Its name, e.g. `INS_GYRO_FILTER`.
    pub name: String,
    /// Its value. ArduPilot sends every type as the number itself in the
    /// float (integers up to 2²⁴ exactly).
    pub value: f32,
}

fn check_name(name: &str) -> Result<(), ParamError> {
    if name.is_empty()
        || name.len() > PARAM_ID_MAX_LEN
        || !name.bytes().all(|b| b.is_ascii_graphic())
    {
        return Err(ParamError::InvalidName(name.to_string()));
    }
    Ok(())
}

/// PARAM_REQUEST_READ of `name` (by name: `param_index` −1) to the
/// autopilot `target_system` / `target_component`.
pub fn param_request_read(
    target_system: u8,
    target_component: u8,
    name: &str,
) -> Result<MavMessage, ParamError> {
    check_name(name)?;
    Ok(MavMessage::PARAM_REQUEST_READ(
        apm::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system,
            target_component,
            param_id: name.into(),
        },
    ))
}

/// PARAM_VALUE of `name` = `value` (REAL32), index `index` of `count`.
pub fn param_value(
    name: &str,
    value: f32,
    index: u16,
    count: u16,
) -> Result<MavMessage, ParamError> {
    check_name(name)?;
    Ok(MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: value,
        param_count: count,
        param_index: index,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

/// The name of a PARAM_REQUEST_READ asking by name, or None (another
/// message, a request by index, or a name that is not ASCII).
pub fn requested_name(msg: &MavMessage) -> Option<(u8, u8, String)> {
    let MavMessage::PARAM_REQUEST_READ(r) = msg else {
        return None;
    };
    if r.param_index != -1 {
        return None;
    }
    let name = id_to_string(&r.param_id[..])?;
    Some((r.target_system, r.target_component, name))
}

/// The parameter a PARAM_VALUE reports, or None (another message, or a
/// name that is not ASCII).
pub fn decode_param_value(msg: &MavMessage) -> Option<ParamValue> {
    let MavMessage::PARAM_VALUE(v) = msg else {
        return None;
    };
    Some(ParamValue {
        name: id_to_string(&v.param_id[..])?,
        value: v.param_value,
    })
}

/// `param_id` up to its first NUL (all 16 bytes when there is none).
fn id_to_string(id: &[u8]) -> Option<String> {
    let end = id.iter().position(|&b| b == 0).unwrap_or(id.len());
    let bytes = &id[..end];
    bytes
        .is_ascii()
        .then(|| String::from_utf8_lossy(bytes).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode_frame, FrameParser};
    use crate::outbound;

    fn wire(msg: &MavMessage) -> MavMessage {
        let bytes = encode_frame(&outbound::header(1, 1), msg);
        let mut p = FrameParser::new();
        p.push(&bytes);
        match p.next_message() {
            Some((_, m)) => m,
            None => panic!("frame lost: {:?}", p.stats()),
        }
    }

    #[test]
    fn a_request_and_its_answer_survive_the_wire_with_names_up_to_16_bytes() {
        for name in ["INS_GYRO_FILTER", "INS_ACCEL_FILTER", "A"] {
            let req = param_request_read(1, 1, name).expect("valid");
            assert_eq!(requested_name(&wire(&req)), Some((1, 1, name.to_string())));
            let val = param_value(name, 42.5, 3, 900).expect("valid");
            assert_eq!(
                decode_param_value(&wire(&val)),
                Some(ParamValue {
                    name: name.to_string(),
                    value: 42.5
                })
            );
        }
        // 16 bytes: no terminating NUL on the wire, and still read whole.
        let full = param_value("INS_ACCEL_FILTER", 20.0, 1, 2).expect("valid");
        let MavMessage::PARAM_VALUE(v) = wire(&full) else {
            panic!("not a PARAM_VALUE")
        };
        assert_eq!(v.param_id.len(), PARAM_ID_MAX_LEN);
        assert_ne!(v.param_id[PARAM_ID_MAX_LEN - 1], 0);
    }

    #[test]
    fn names_the_protocol_cannot_carry_are_refused() {
        for bad in ["", "SEVENTEEN_BYTES_X", "WITH SPACE", "ÜMLAUT"] {
            assert!(param_request_read(1, 1, bad).is_err(), "{bad}");
        }
        // A request by index is not a request by name.
        let mut req = param_request_read(1, 1, "X").expect("valid");
        if let MavMessage::PARAM_REQUEST_READ(r) = &mut req {
            r.param_index = 5;
        }
        assert_eq!(requested_name(&req), None);
    }
}
