//! A SET_POSITION_TARGET_LOCAL_NED or SET_POSITION_TARGET_GLOBAL_INT,
//! decoded by [`mavins_link::command::decode_setpoint`] (frames, `type_mask`
//! ignore bits, degE7, finiteness: the MAVLink semantics, shared with the
//! companion that encodes it), placed as a [`FollowTarget`] in the
//! scenario's tangent frame `L`:
//!
//! - LOCAL_NED: north, east, down from the scenario origin (the origin of
//!   the local frame the scorer uses for ODOMETRY); `L` is that frame.
//! - GLOBAL_INT: altitude AMSL is h = alt + N (the autopilot's geoid
//!   undulation), altitude above home is above the origin's height.
//!   Positions are converted with [`LocalNed::geodetic_to_ned`]; velocity
//!   and acceleration (NED at the target, or at the vehicle when no
//!   position is given) are rotated into `L`.
//!
//! A yaw without a rate turns at 0 rad/s; neither is [`YawTarget::Auto`].
//! The message's `time_boot_ms` is not used: a setpoint holds at its
//! arrival.

use mavins_core::geodesy::{dcm_ecef_to_ned, Geodetic, LocalNed};
use mavins_core::maneuver::trajectory::{FollowTarget, YawTarget};
use mavins_link::command::{self, AltitudeReference, SetpointDecodeError, TargetPosition};
use mavins_link::MavMessage;
use nalgebra::Vector3;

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
) -> Option<Result<FollowTarget, SetpointDecodeError>> {
    let d = match command::decode_setpoint(msg)? {
        Ok(d) => d,
        Err(e) => return Some(Err(e)),
    };
    let mut vel = d.vel_ned_mps;
    let mut acc = d.acc_ned_mps2;
    let pos = match d.position {
        TargetPosition::LocalNed(p) => p,
        TargetPosition::Global {
            lat_deg,
            lon_deg,
            alt_m,
            alt_ref,
        } => {
            let here = frame.ned_to_geodetic(current_l_m);
            let h_base = match alt_ref {
                AltitudeReference::AboveHome => frame.origin().h_m,
                AltitudeReference::Amsl => geoid_undulation_m,
            };
            // Geodetic → L: ignored lat/lon (or alt) are the vehicle's own,
            // only to place the point; they are dropped again below.
            let mut pos = [None; 3];
            let mut at = None;
            if d.position.is_used() {
                let g = Geodetic::from_degrees(
                    lat_deg.unwrap_or(here.lat_rad.to_degrees()),
                    lon_deg.unwrap_or(here.lon_rad.to_degrees()),
                    alt_m.map_or(here.h_m, |a| a + h_base),
                );
                let l = frame.geodetic_to_ned(&g);
                for (i, used) in [lat_deg, lon_deg, alt_m].iter().enumerate() {
                    if used.is_some() {
                        pos[i] = Some(l[i]);
                    }
                }
                at = Some(g);
            }
            // NED at the target (or at the vehicle) → L; components that
            // are not given are taken as 0 for the rotation only.
            let g = at.unwrap_or(here);
            let c_ln =
                frame.dcm_ecef_to_local() * dcm_ecef_to_ned(g.lat_rad, g.lon_rad).transpose();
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
            pos
        }
    };
    let yaw = match (d.yaw_rad, d.yaw_rate_radps) {
        (Some(yaw_rad), rate) => YawTarget::Angle {
            yaw_rad,
            rate_radps: rate.unwrap_or(0.0),
        },
        (None, Some(rate)) => YawTarget::Rate(rate),
        (None, None) => YawTarget::Auto,
    };
    Some(Ok(FollowTarget {
        t_ref_s,
        pos_m: pos,
        vel_mps: vel,
        acc_mps2: acc,
        jerk_mps3: [None; 3],
        yaw,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_link::dialect::{
        MavFrame, PositionTargetTypemask as Tm, SET_POSITION_TARGET_GLOBAL_INT_DATA,
        SET_POSITION_TARGET_LOCAL_NED_DATA,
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
            matches!(bad, Err(SetpointDecodeError::NonFinite { field: "x", .. })),
            "{bad:?}"
        );
        let force = decode_setpoint(
            &local(mask | Tm::POSITION_TARGET_TYPEMASK_FORCE_SET, 1.0),
            3.0,
            &frame(),
            0.0,
            &here,
        );
        assert!(matches!(force, Some(Err(SetpointDecodeError::Force(_)))));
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
