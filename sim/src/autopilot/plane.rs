//! ArduPlane's GUIDED as a companion steers it
//! ([`mavins_link::plane_guided`]): a forced roll (SET_ATTITUDE_TARGET,
//! held [`FORCED_HOLD_US`], clipped to [`ROLL_LIMIT_RAD`]) and a target
//! altitude (the altitude of a SET_POSITION_TARGET_GLOBAL_INT; its other
//! fields are not used), turned into the [`FollowTarget`] the simulator's
//! follower flies: the current horizontal velocity turning at
//! `ω = g tan φ / V` (the coordinated turn's centripetal acceleration and
//! its jerk `−ω² v`, so the speed holds), and the altitude as a position
//! on the down axis (TECS: pitch and throttle are not forced). Without a
//! fresh forced roll the aircraft flies straight and level at its speed
//! (ArduPlane would loiter about its GUIDED point; not modelled).

use mavins_core::imu_error::STANDARD_GRAVITY_MPS2;
use mavins_core::maneuver::attitude_law::Flat;
use mavins_core::maneuver::trajectory::{FollowTarget, YawTarget};
use mavins_link::plane_guided::{ForcedAttitude, FORCED_HOLD_US};

/// ArduPlane's default `ROLL_LIMIT_DEG` (45°), rad: a forced roll is
/// clipped to it.
pub const ROLL_LIMIT_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Below this horizontal speed a bank gives no defined turn, m/s.
const MIN_TURN_SPEED_MPS: f64 = 1.0;

/// What a companion has forced in GUIDED so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlaneGuided {
    /// Forced roll, rad, and when it was received, µs.
    roll: Option<(f64, u64)>,
    /// Target altitude as `L`'s down coordinate, m.
    alt_down_m: Option<f64>,
}

impl PlaneGuided {
    /// Forgets everything forced (the vehicle left GUIDED).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// A SET_ATTITUDE_TARGET's forced values at `now_us` (only the roll
    /// shapes the motion here; a forced pitch or throttle is not modelled).
    pub fn on_forced(&mut self, now_us: u64, f: &ForcedAttitude) {
        if let Some(r) = f.roll_rad {
            self.roll = Some((r.clamp(-ROLL_LIMIT_RAD, ROLL_LIMIT_RAD), now_us));
        }
    }

    /// A target altitude, `L` down, m.
    pub fn on_altitude(&mut self, down_m: f64) {
        self.alt_down_m = Some(down_m);
    }

    /// The forced roll in effect at `now_us`, rad.
    pub fn roll_at(&self, now_us: u64) -> Option<f64> {
        self.roll
            .filter(|(_, t)| now_us.saturating_sub(*t) < FORCED_HOLD_US)
            .map(|(r, _)| r)
    }

    /// The motion to follow from the state `x` at `t_s` (`now_us`).
    pub fn target(&self, t_s: f64, now_us: u64, x: &Flat) -> FollowTarget {
        let v = x.vel_mps.xy();
        let speed = v.norm();
        let (acc, jerk) = match self.roll_at(now_us) {
            Some(phi) if speed > MIN_TURN_SPEED_MPS => {
                // Right of the course (NED): (−v_e, v_n) / |v|.
                let right = nalgebra::Vector2::new(-v.y, v.x) / speed;
                let a = STANDARD_GRAVITY_MPS2 * phi.tan();
                let omega = a / speed;
                (right * a, -v * omega * omega)
            }
            _ => (nalgebra::Vector2::zeros(), nalgebra::Vector2::zeros()),
        };
        let (pos_z, vel_z) = match self.alt_down_m {
            Some(z) => (Some(z), None),
            None => (None, Some(0.0)),
        };
        FollowTarget {
            t_ref_s: t_s,
            pos_m: [None, None, pos_z],
            vel_mps: [Some(v.x), Some(v.y), vel_z],
            acc_mps2: [Some(acc.x), Some(acc.y), None],
            jerk_mps3: [Some(jerk.x), Some(jerk.y), None],
            yaw: YawTarget::Auto,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn flying_north(speed: f64) -> Flat {
        Flat {
            pos_m: Vector3::new(0.0, 0.0, -100.0),
            vel_mps: Vector3::new(speed, 0.0, 0.0),
            acc_mps2: Vector3::zeros(),
            jerk_mps3: Vector3::zeros(),
            yaw_rad: 0.0,
            yaw_rate_radps: 0.0,
        }
    }

    #[test]
    fn a_forced_bank_is_a_coordinated_turn_for_three_seconds() {
        let mut p = PlaneGuided::default();
        let f = ForcedAttitude {
            roll_rad: Some(30f64.to_radians()),
            pitch_rad: None,
            yaw_rad: None,
            throttle: None,
            target: (1, 1),
        };
        p.on_forced(1_000_000, &f);
        let t = p.target(1.0, 1_000_000, &flying_north(20.0));
        // Right bank flying north: accelerate east at g tan 30°.
        let a = STANDARD_GRAVITY_MPS2 * 30f64.to_radians().tan();
        assert!(t.acc_mps2[0].is_some_and(|x| x.abs() < 1e-12));
        assert!(
            t.acc_mps2[1].is_some_and(|y| (y - a).abs() < 1e-12),
            "{t:?}"
        );
        // The jerk turns the acceleration with the velocity: −ω² v.
        let w = a / 20.0;
        assert!(t.jerk_mps3[0].is_some_and(|x| (x + w * w * 20.0).abs() < 1e-12));
        assert_eq!(t.vel_mps[2], Some(0.0), "level without an altitude target");
        // 3 s later ArduPlane's forced roll has lapsed: straight and level.
        let late = p.target(4.0, 4_000_001, &flying_north(20.0));
        assert_eq!(late.acc_mps2[1], Some(0.0));
        // A roll beyond ROLL_LIMIT_DEG is clipped to it.
        p.on_forced(
            5_000_000,
            &ForcedAttitude {
                roll_rad: Some(-1.2),
                ..f
            },
        );
        assert_eq!(p.roll_at(5_000_000), Some(-ROLL_LIMIT_RAD));
        // An altitude target is a position on the down axis only.
        p.on_altitude(-130.0);
        let t = p.target(5.0, 5_000_000, &flying_north(20.0));
        assert_eq!(t.pos_m, [None, None, Some(-130.0)]);
        assert_eq!(t.vel_mps[2], None);
        p.clear();
        assert_eq!(p.roll_at(5_000_000), None);
    }
}
