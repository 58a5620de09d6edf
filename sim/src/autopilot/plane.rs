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
//!
//! An airspeed target (MAV_CMD_GUIDED_CHANGE_SPEED, [`AirspeedTarget`])
//! slews ArduPlane's demanded airspeed towards it at its rate, from the
//! speed at the first target (`calc_airspeed_errors`; a repeat of the
//! current target is ignored, as `handle_change_airspeed` does), no faster
//! than TECS lets its demand move (`AP_TECS::_update_speed_demand`:
//! 0.5 · `TECS_CLMB_MAX` · g / TAS up, 0.9 · `TECS_SINK_MIN` · g /
//! `AIRSPEED_CRUISE` down, with the defaults [`TECS_CLMB_MAX_MPS`] and
//! [`TECS_SINK_MIN_MPS`] and the speed at the first target as the cruise
//! speed); TECS is modelled as
//! the follower flying the demand as the speed along the course, with the
//! slew rate (clipped to ±[`MAX_ALONG_ACCEL_MPS2`], thrust and drag) as
//! its acceleration feed-forward (ArduPlane's energy controller, which
//! also trades height, is not modelled). No wind is simulated, so the
//! airspeed is the speed. It takes effect with the next target the
//! follower re-plans on (the 10 Hz forced rolls of a manoeuvre).

use mavins_core::imu_error::STANDARD_GRAVITY_MPS2;
use mavins_core::maneuver::attitude_law::Flat;
use mavins_core::maneuver::trajectory::{FollowTarget, YawTarget};
use mavins_link::plane_guided::{AirspeedTarget, ForcedAttitude, FORCED_HOLD_US};

/// ArduPlane's default `ROLL_LIMIT_DEG` (45°), rad: a forced roll is
/// clipped to it.
pub const ROLL_LIMIT_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// The simulated aircraft's `AIRSPEED_MIN` / `AIRSPEED_MAX`, m/s: an
/// airspeed target outside is refused. ArduPlane's defaults are 9 / 22 m/s
/// for its 15 m/s default cruise; the `fixedwing` scenario cruises at
/// 20 m/s, so its maximum is set higher, as an integrator would.
pub const AIRSPEED_RANGE_MPS: (f64, f64) = (9.0, 25.0);

/// ArduPlane's default `TECS_CLMB_MAX`, m/s.
pub const TECS_CLMB_MAX_MPS: f64 = 5.0;

/// ArduPlane's default `TECS_SINK_MIN`, m/s.
pub const TECS_SINK_MIN_MPS: f64 = 2.0;

/// Largest along-track acceleration the modelled aircraft makes, m/s².
pub const MAX_ALONG_ACCEL_MPS2: f64 = 3.0;

/// Below this horizontal speed a bank gives no defined turn, m/s.
const MIN_TURN_SPEED_MPS: f64 = 1.0;

/// What a companion has forced in GUIDED so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlaneGuided {
    /// Forced roll, rad, and when it was received, µs.
    roll: Option<(f64, u64)>,
    /// Target altitude as `L`'s down coordinate, m.
    alt_down_m: Option<f64>,
    /// The airspeed demand: the target (its rate the one flown), and the
    /// demand (m/s) at a time (µs) from which it slews.
    airspeed: Option<(AirspeedTarget, f64, u64)>,
    /// The cruise airspeed TECS's deceleration limit is set by (the speed
    /// at the first airspeed target), m/s.
    cruise_mps: Option<f64>,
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

    /// An airspeed target at `now_us`, the aircraft flying at `speed_mps`:
    /// false (refused, nothing changes) outside [`AIRSPEED_RANGE_MPS`].
    pub fn on_airspeed(&mut self, now_us: u64, t: AirspeedTarget, speed_mps: f64) -> bool {
        let (lo, hi) = AIRSPEED_RANGE_MPS;
        if !(lo..=hi).contains(&t.airspeed_mps) {
            return false;
        }
        if self
            .airspeed
            .is_some_and(|(cur, _, _)| cur.airspeed_mps == t.airspeed_mps)
        {
            return true;
        }
        let demand = self.demand_at(now_us).unwrap_or(speed_mps);
        let cruise = *self.cruise_mps.get_or_insert(speed_mps);
        let g = STANDARD_GRAVITY_MPS2;
        let tecs = if t.airspeed_mps > demand {
            0.5 * TECS_CLMB_MAX_MPS * g / speed_mps.max(MIN_TURN_SPEED_MPS)
        } else {
            0.9 * TECS_SINK_MIN_MPS * g / cruise.max(MIN_TURN_SPEED_MPS)
        };
        let flown = AirspeedTarget {
            accel_mps2: t.accel_mps2.min(tecs),
            ..t
        };
        self.airspeed = Some((flown, demand, now_us));
        true
    }

    /// The demanded airspeed at `now_us`, m/s: slewed from the last
    /// target's start towards it at its rate.
    pub fn demand_at(&self, now_us: u64) -> Option<f64> {
        self.airspeed.map(|(t, d0, t0)| {
            let step = t.accel_mps2 * now_us.saturating_sub(t0) as f64 * 1e-6;
            let gap = t.airspeed_mps - d0;
            d0 + gap.signum() * step.min(gap.abs())
        })
    }

    /// The speed along the course TECS flies at `now_us` (the demand), m/s,
    /// and its rate of change (the slew, clipped to
    /// ±[`MAX_ALONG_ACCEL_MPS2`]), m/s²; `None` without an airspeed target.
    fn along(&self, now_us: u64) -> Option<(f64, f64)> {
        let (t, _, _) = self.airspeed?;
        let d = self.demand_at(now_us)?;
        let gap = t.airspeed_mps - d;
        let rate = if gap.abs() > 1e-9 {
            (t.accel_mps2 * gap.signum()).clamp(-MAX_ALONG_ACCEL_MPS2, MAX_ALONG_ACCEL_MPS2)
        } else {
            0.0
        };
        Some((d, rate))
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
        // With an airspeed target the demand is the speed along the course.
        let (v, acc) = match self.along(now_us) {
            Some((d, rate)) if speed > MIN_TURN_SPEED_MPS => {
                let course = v / speed;
                (course * d, acc + course * rate)
            }
            _ => (v, acc),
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

    /// GIVEN ArduPlane at 15 m/s WHEN an airspeed target of 18 m/s at
    /// 1 m/s² arrives THEN the demand slews at 1 m/s² from 15 and stops at
    /// 18, the aircraft accelerates along its track by the slew rate plus
    /// the lag, clipped to 3 m/s²; a target outside 9–22 m/s is refused.
    #[test]
    fn an_airspeed_target_is_slewed_to_and_flown_along_the_track() {
        let mut p = PlaneGuided::default();
        let t = |airspeed_mps| AirspeedTarget {
            airspeed_mps,
            accel_mps2: 1.0,
        };
        assert!(!p.on_airspeed(0, t(25.5), 15.0), "above AIRSPEED_MAX");
        assert!(!p.on_airspeed(0, t(5.0), 15.0), "below AIRSPEED_MIN");
        assert_eq!(p.demand_at(0), None);
        assert!(p.on_airspeed(1_000_000, t(18.0), 15.0));
        assert_eq!(p.demand_at(1_000_000), Some(15.0));
        assert!((p.demand_at(2_500_000).unwrap_or(0.0) - 16.5).abs() < 1e-12);
        assert_eq!(p.demand_at(9_000_000), Some(18.0));
        // At 1.5 s: the demand, 16.5 m/s, along the course, rising at 1.
        let t15 = p.target(2.5, 2_500_000, &flying_north(16.0));
        assert!(
            t15.vel_mps[0].is_some_and(|v| (v - 16.5).abs() < 1e-12),
            "{t15:?}"
        );
        assert!(t15.vel_mps[1].is_some_and(|v| v.abs() < 1e-12));
        assert!(t15.acc_mps2[0].is_some_and(|a| (a - 1.0).abs() < 1e-12));
        // Reached: 18 m/s, no acceleration.
        let t9 = p.target(9.0, 9_000_000, &flying_north(17.0));
        assert_eq!((t9.vel_mps[0], t9.acc_mps2[0]), (Some(18.0), Some(0.0)));
        // A faster slew than TECS lets the demand move is slowed to its
        // limits: 0.5 · 5 · g / 15 = 1.63 m/s² up at 15 m/s; then, cruise
        // 15 m/s, 0.9 · 2 · g / 15 = 1.18 m/s² down.
        let mut q = PlaneGuided::default();
        let fast = |airspeed_mps| AirspeedTarget {
            airspeed_mps,
            accel_mps2: 8.0,
        };
        let g = STANDARD_GRAVITY_MPS2;
        assert!(q.on_airspeed(0, fast(21.0), 15.0));
        let a = q.target(0.1, 100_000, &flying_north(15.0)).acc_mps2;
        assert!(
            a[0].is_some_and(|a| (a - 2.5 * g / 15.0).abs() < 1e-9),
            "{a:?}"
        );
        assert!(q.on_airspeed(10_000_000, fast(12.0), 21.0));
        let a = q.target(10.1, 10_100_000, &flying_north(21.0)).acc_mps2;
        assert!(
            a[0].is_some_and(|a| (a + 1.8 * g / 15.0).abs() < 1e-9),
            "{a:?}"
        );
        // A new target slews from the demand where it is (17 at 3 s).
        assert!(p.on_airspeed(3_000_000, t(12.0), 16.8));
        assert!((p.demand_at(4_000_000).unwrap_or(0.0) - 16.0).abs() < 1e-12);
        // A repeat of it is ignored (the slew goes on from 3 s).
        assert!(p.on_airspeed(3_500_000, t(12.0), 16.5));
        assert!((p.demand_at(4_000_000).unwrap_or(0.0) - 16.0).abs() < 1e-12);
        p.clear();
        assert_eq!(p.demand_at(4_000_000), None);
    }
}
