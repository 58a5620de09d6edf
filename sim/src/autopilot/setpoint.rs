//! Decoding SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT
//! into a [`FollowTarget`] in the scenario's tangent frame `L`.
//!
//! - LOCAL_NED, frame `MAV_FRAME_LOCAL_NED`: north, east, down from the
//!   scenario origin (the origin of the local frame the scorer uses for
//!   ODOMETRY), m, m/s, m/s²; `L` is that frame.
//! - GLOBAL_INT, frames `MAV_FRAME_GLOBAL(_INT)` (altitude AMSL: h = alt + N,
//!   the autopilot's geoid undulation) and `MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)`
//!   (altitude above home = the origin's height); lat/lon degE7. Positions
//!   are converted with [`LocalNed::geodetic_to_ned`]; velocity and
//!   acceleration (NED at the target) are rotated into `L`.
//!
//! `type_mask` ignore bits are honoured per axis; a yaw and/or yaw rate
//! likewise. Values of ignored fields are not looked at (NaN there is fine,
//! as PX4 senders use); a used field that is not finite, or a latitude
//! beyond ±90°, is an error. `FORCE_SET` (forces instead of accelerations)
//! and other frames are not supported. The message's `time_boot_ms` is not
//! used: a setpoint holds at its arrival.

use mavins_core::geodesy::{dcm_ecef_to_ned, Geodetic, LocalNed};
use mavins_core::maneuver::trajectory::{FollowTarget, YawTarget};
use mavins_link::dialect::{MavFrame, PositionTargetTypemask as Tm};
use mavins_link::MavMessage;
use nalgebra::Vector3;

/// Why a setpoint cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetpointError {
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

impl SetpointError {
    /// True for a non-finite or out-of-range value (else: unsupported).
    pub fn is_non_finite(&self) -> bool {
        matches!(self, SetpointError::NonFinite { .. })
    }
}

/// The fields of either setpoint message.
struct Fields {
    message: &'static str,
    mask: Tm,
    pos: [f64; 3],
    vel: [f32; 3],
    acc: [f32; 3],
    yaw: f32,
    yaw_rate: f32,
}

fn used(mask: Tm, bits: [Tm; 3]) -> [bool; 3] {
    bits.map(|b| !mask.contains(b))
}

fn finite(message: &'static str, field: &'static str, value: f64) -> Result<f64, SetpointError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(SetpointError::NonFinite {
            message,
            field,
            value,
        })
    }
}

/// Decodes `msg` if it is a position-target setpoint, arriving at `t_ref_s`
/// (s). `frame` is the scenario's tangent frame, `geoid_undulation_m` the
/// autopilot's N (h = AMSL + N), `current_l_m` the vehicle's position in
/// `L` (for a GLOBAL_INT target that ignores latitude/longitude but not the
/// altitude, and to rotate a velocity given without a position).
pub fn decode_setpoint(
    msg: &MavMessage,
    t_ref_s: f64,
    frame: &LocalNed,
    geoid_undulation_m: f64,
    current_l_m: &Vector3<f64>,
) -> Option<Result<FollowTarget, SetpointError>> {
    Some(match msg {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
            if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
                return Some(Err(SetpointError::Frame {
                    message: "SET_POSITION_TARGET_LOCAL_NED",
                    frame: m.coordinate_frame,
                    supported: "MAV_FRAME_LOCAL_NED",
                }));
            }
            let f = Fields {
                message: "SET_POSITION_TARGET_LOCAL_NED",
                mask: m.type_mask,
                pos: [f64::from(m.x), f64::from(m.y), f64::from(m.z)],
                vel: [m.vx, m.vy, m.vz],
                acc: [m.afx, m.afy, m.afz],
                yaw: m.yaw,
                yaw_rate: m.yaw_rate,
            };
            build(
                &f,
                t_ref_s,
                |p| Ok((Vector3::from_fn(|i, _| p[i].unwrap_or(0.0)), None)),
                None,
            )
        }
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => {
            #[allow(deprecated)]
            let relative = match m.coordinate_frame {
                MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => false,
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => true,
                other => {
                    return Some(Err(SetpointError::Frame {
                        message: "SET_POSITION_TARGET_GLOBAL_INT",
                        frame: other,
                        supported: "MAV_FRAME_GLOBAL_INT or MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
                    }))
                }
            };
            let message = "SET_POSITION_TARGET_GLOBAL_INT";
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
            let here = frame.ned_to_geodetic(current_l_m);
            let h_base = if relative {
                frame.origin().h_m
            } else {
                geoid_undulation_m
            };
            // Geodetic → L: ignored lat/lon (or alt) are the vehicle's own,
            // only to place the point; the caller drops them again.
            let to_l =
                |p: [Option<f64>; 3]| -> Result<(Vector3<f64>, Option<Geodetic>), SetpointError> {
                    let lat_deg = p[0].unwrap_or(here.lat_rad.to_degrees());
                    let lon_deg = p[1].unwrap_or(here.lon_rad.to_degrees());
                    if lat_deg.abs() > 90.0 || lon_deg.abs() > 180.0 {
                        return Err(SetpointError::NonFinite {
                            message,
                            field: "lat_int/lon_int",
                            value: if lat_deg.abs() > 90.0 {
                                lat_deg
                            } else {
                                lon_deg
                            },
                        });
                    }
                    let h_m = p[2].map_or(here.h_m, |a| a + h_base);
                    let g = Geodetic::from_degrees(lat_deg, lon_deg, h_m);
                    Ok((frame.geodetic_to_ned(&g), Some(g)))
                };
            // NED at the target → L.
            let c_le = frame.dcm_ecef_to_local();
            build(&f, t_ref_s, to_l, Some((c_le, here)))
        }
        _ => return None,
    })
}

type Placed = (Vector3<f64>, Option<Geodetic>);

/// Builds the target from the fields: `place` turns the (partly used)
/// position into `L` (and the geodetic point, for rotating NED vectors);
/// `rotate` = (C_LE, the vehicle's geodetic position) for GLOBAL_INT.
fn build(
    f: &Fields,
    t_ref_s: f64,
    place: impl Fn([Option<f64>; 3]) -> Result<Placed, SetpointError>,
    rotate: Option<(nalgebra::Matrix3<f64>, Geodetic)>,
) -> Result<FollowTarget, SetpointError> {
    if f.mask.contains(Tm::POSITION_TARGET_TYPEMASK_FORCE_SET) {
        return Err(SetpointError::Force(f.message));
    }
    let pos_used = used(
        f.mask,
        [
            Tm::POSITION_TARGET_TYPEMASK_X_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_Y_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_Z_IGNORE,
        ],
    );
    let vel_used = used(
        f.mask,
        [
            Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        ],
    );
    let acc_used = used(
        f.mask,
        [
            Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE,
            Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
        ],
    );
    const POS: [&str; 3] = ["x", "y", "z"];
    const VEL: [&str; 3] = ["vx", "vy", "vz"];
    const ACC: [&str; 3] = ["afx", "afy", "afz"];
    let mut pos_in = [None; 3];
    let mut vel = [None; 3];
    let mut acc = [None; 3];
    for i in 0..3 {
        if pos_used[i] {
            pos_in[i] = Some(finite(f.message, POS[i], f.pos[i])?);
        }
        if vel_used[i] {
            vel[i] = Some(finite(f.message, VEL[i], f64::from(f.vel[i]))?);
        }
        if acc_used[i] {
            acc[i] = Some(finite(f.message, ACC[i], f64::from(f.acc[i]))?);
        }
    }
    let mut pos = [None; 3];
    let mut at = None;
    if pos_in.iter().any(Option::is_some) {
        let (l, g) = place(pos_in)?;
        at = g;
        for i in 0..3 {
            if pos_used[i] {
                pos[i] = Some(l[i]);
            }
        }
    }
    if let Some((c_le, here)) = rotate {
        // NED at the target (or at the vehicle) → L; components that are
        // not given are taken as 0 for the rotation only.
        let g = at.unwrap_or(here);
        let c_ln = c_le * dcm_ecef_to_ned(g.lat_rad, g.lon_rad).transpose();
        for v in [&mut vel, &mut acc] {
            if v.iter().any(Option::is_some) {
                let n = Vector3::from_fn(|i, _| v[i].unwrap_or(0.0));
                let l = c_ln * n;
                for i in 0..3 {
                    if v[i].is_some() {
                        v[i] = Some(l[i]);
                    }
                }
            }
        }
    }
    let yaw_used = !f.mask.contains(Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
    let rate_used = !f
        .mask
        .contains(Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE);
    let yaw = match (yaw_used, rate_used) {
        (true, r) => YawTarget::Angle {
            yaw_rad: finite(f.message, "yaw", f64::from(f.yaw))?,
            rate_radps: if r {
                finite(f.message, "yaw_rate", f64::from(f.yaw_rate))?
            } else {
                0.0
            },
        },
        (false, true) => YawTarget::Rate(finite(f.message, "yaw_rate", f64::from(f.yaw_rate))?),
        (false, false) => YawTarget::Auto,
    };
    Ok(FollowTarget {
        t_ref_s,
        pos_m: pos,
        vel_mps: vel,
        acc_mps2: acc,
        jerk_mps3: [None; 3],
        yaw,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_link::dialect::{
        SET_POSITION_TARGET_GLOBAL_INT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
    };

    fn frame() -> LocalNed {
        LocalNed::new(Geodetic::from_degrees(52.0, 5.1, 45.0))
    }

    fn local(mask: Tm, x: f32) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x,
            y: 2.0,
            z: -3.0,
            vx: 1.0,
            vy: f32::NAN,
            vz: 0.0,
            type_mask: mask,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
        })
    }

    #[test]
    fn given_ignore_bits_when_decoded_then_only_used_fields_count() {
        let here = Vector3::zeros();
        let mask = Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
        let t = decode_setpoint(&local(mask, 1.0), 3.0, &frame(), 0.0, &here)
            .expect("a setpoint")
            .expect("valid: NaN only in an ignored field");
        assert_eq!(t.pos_m, [Some(1.0), Some(2.0), Some(-3.0)]);
        assert_eq!(t.vel_mps, [Some(1.0), None, Some(0.0)]);
        assert_eq!(t.acc_mps2, [None; 3]);
        assert_eq!(t.yaw, YawTarget::Rate(0.0));
        assert_eq!(t.t_ref_s, 3.0);
        let bad = decode_setpoint(&local(mask, f32::INFINITY), 3.0, &frame(), 0.0, &here)
            .expect("a setpoint");
        assert!(
            matches!(bad, Err(SetpointError::NonFinite { field: "x", .. })),
            "{bad:?}"
        );
        let force = decode_setpoint(
            &local(mask | Tm::POSITION_TARGET_TYPEMASK_FORCE_SET, 1.0),
            3.0,
            &frame(),
            0.0,
            &here,
        );
        assert!(matches!(force, Some(Err(SetpointError::Force(_)))));
    }

    #[test]
    fn given_a_global_target_when_decoded_then_it_lands_on_its_local_point() {
        // GIVEN a point 300 m north, 200 m west and 40 m above the origin
        let fr = frame();
        let want = Vector3::new(300.0, -200.0, -40.0);
        let g = fr.ned_to_geodetic(&want);
        let n_geoid = 47.0;
        for relative in [false, true] {
            #[allow(deprecated)]
            let (frame_id, alt) = if relative {
                (MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, g.h_m - 45.0)
            } else {
                (MavFrame::MAV_FRAME_GLOBAL_INT, g.h_m - n_geoid)
            };
            let msg =
                MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
                    lat_int: (g.lat_rad.to_degrees() * 1e7).round() as i32,
                    lon_int: (g.lon_rad.to_degrees() * 1e7).round() as i32,
                    alt: alt as f32,
                    vx: 3.0,
                    type_mask: Tm::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                        | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                    coordinate_frame: frame_id,
                    ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
                });
            // WHEN decoded
            let t = decode_setpoint(&msg, 0.0, &fr, n_geoid, &Vector3::zeros())
                .expect("a setpoint")
                .expect("valid");
            // THEN the position is the local point to the degE7 rounding
            // and the NED velocity is (nearly) the L velocity
            let p = Vector3::from_fn(|i, _| t.pos_m[i].expect("used"));
            assert!((p - want).norm() < 0.02, "relative {relative}: {p:?}");
            let v = Vector3::from_fn(|i, _| t.vel_mps[i].expect("used"));
            assert!((v - Vector3::new(3.0, 0.0, 0.0)).norm() < 1e-3, "{v:?}");
            assert!((v.norm() - 3.0).abs() < 1e-9);
        }
    }
}
