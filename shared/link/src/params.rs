//! The read half of MAVLink's parameter protocol: PARAM_REQUEST_READ by
//! name, PARAM_VALUE decoded. `mavins-onboard` reads what the autopilot
//! did to its IMU stream with it (ArduPilot's filter cutoffs, PX4's
//! integration rate); the simulator's autopilots answer.
//!
//! PARAM_VALUE carries every type in a float field, in one of two
//! encodings ([`ParamEncoding`]): PX4 copies an integer's bytes into it
//! (`MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`), ArduPilot converts the
//! number (`…_ENCODE_C_CAST`). PX4's `IMU_INTEG_RATE` = 200 (INT32) arrives
//! as the float whose bits are 200, 2.8e-43.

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

/// How an autopilot puts a parameter of any type into PARAM_VALUE's float.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamEncoding {
    /// The value's bytes, little-endian, in the float's (PX4).
    Bytewise,
    /// The number converted to a float (ArduPilot; integers exact to 2²⁴).
    CCast,
}

/// A parameter as PARAM_VALUE reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValue {
    /// Its name, e.g. `INS_GYRO_FILTER`.
    pub name: String,
    /// The float field as received; [`ParamValue::number`] reads it.
    pub value: f32,
    /// The type the autopilot declares.
    pub param_type: MavParamType,
}

impl ParamValue {
    /// The parameter's number under `encoding`; None for a bytewise type
    /// wider than 32 bits (not carried whole) or a value that is not finite.
    pub fn number(&self, encoding: ParamEncoding) -> Option<f64> {
        use MavParamType as T;
        let v = match encoding {
            ParamEncoding::CCast => f64::from(self.value),
            ParamEncoding::Bytewise => {
                let b = self.value.to_le_bytes();
                match self.param_type {
                    T::MAV_PARAM_TYPE_UINT8 => f64::from(b[0]),
                    T::MAV_PARAM_TYPE_INT8 => f64::from(b[0] as i8),
                    T::MAV_PARAM_TYPE_UINT16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
                    T::MAV_PARAM_TYPE_INT16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                    T::MAV_PARAM_TYPE_UINT32 => f64::from(u32::from_le_bytes(b)),
                    T::MAV_PARAM_TYPE_INT32 => f64::from(i32::from_le_bytes(b)),
                    T::MAV_PARAM_TYPE_REAL32 => f64::from(self.value),
                    _ => return None,
                }
            }
        };
        v.is_finite().then_some(v)
    }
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

/// PARAM_VALUE of the INT32 `name` = `value` as PX4 sends it (bytewise),
/// index `index` of `count`.
pub fn param_value_int32_bytewise(
    name: &str,
    value: i32,
    index: u16,
    count: u16,
) -> Result<MavMessage, ParamError> {
    check_name(name)?;
    Ok(MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
        param_value: f32::from_le_bytes(value.to_le_bytes()),
        param_count: count,
        param_index: index,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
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
        param_type: v.param_type,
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
                    value: 42.5,
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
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
    fn an_integer_reads_back_in_its_autopilots_encoding() {
        // PX4's IMU_INTEG_RATE = 200, bytewise: the float's bits are 200.
        let px4 = param_value_int32_bytewise("IMU_INTEG_RATE", 200, 0, 1).expect("valid");
        let p = decode_param_value(&wire(&px4)).expect("decoded");
        assert_eq!(p.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
        assert_eq!(p.value.to_bits(), 200);
        assert_eq!(p.number(ParamEncoding::Bytewise), Some(200.0));
        // Read as ArduPilot's encoding it is a denormal, not 200.
        let as_cast = p.number(ParamEncoding::CCast).expect("finite");
        assert!(as_cast > 0.0 && as_cast < 1e-40, "{as_cast}");
        // Negative and narrower types, bytewise.
        let neg = param_value_int32_bytewise("X", -7, 0, 1).expect("valid");
        let p = decode_param_value(&wire(&neg)).expect("decoded");
        assert_eq!(p.number(ParamEncoding::Bytewise), Some(-7.0));
        let p8 = ParamValue {
            name: "Y".into(),
            value: f32::from_le_bytes([0xff, 0, 0, 0]),
            param_type: MavParamType::MAV_PARAM_TYPE_INT8,
        };
        assert_eq!(p8.number(ParamEncoding::Bytewise), Some(-1.0));
        // ArduPilot's INS_GYRO_FILTER (INT16) = 20, C-cast: 20.0 itself.
        let ap = ParamValue {
            name: "INS_GYRO_FILTER".into(),
            value: 20.0,
            param_type: MavParamType::MAV_PARAM_TYPE_INT16,
        };
        assert_eq!(ap.number(ParamEncoding::CCast), Some(20.0));
        // 64-bit types are not carried whole.
        let wide = ParamValue {
            param_type: MavParamType::MAV_PARAM_TYPE_INT64,
            ..ap
        };
        assert_eq!(wide.number(ParamEncoding::Bytewise), None);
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
