//! The envelope of a stretch of trajectory: what flying it asks of the
//! vehicle and of the airspace (speed, bank, distance from the start, height
//! band, duration, deviation from the mission), measured on the trajectory
//! itself rather than declared per manoeuvre kind, so a candidate can be
//! checked against the operator's limits whatever segments it is made of.

use nalgebra::Vector3;
use serde::Serialize;

use crate::kinematics::TangentTrajectory;
use crate::maneuver::catalogue::MOVING_MPS;

/// Samples per second of [`Envelope::of`] (the library's fastest features,
/// 2 s acceleration halves and 4 s yaw turns, are resolved to < 1 %; the
/// figure-eights' ≈ 0.3 s reversal peaks read the same to 0.1° as at
/// 200 Hz: 44.3° and 28.6° for the calibration flights).
const SAMPLES_PER_S: f64 = 20.0;

/// Limits of one stretch of a trajectory, relative to its start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Envelope {
    /// Duration of the stretch, s.
    pub duration_s: f64,
    /// Lowest and highest horizontal ground speed, m/s.
    pub speed_min_mps: f64,
    /// Highest horizontal ground speed, m/s.
    pub speed_max_mps: f64,
    /// Largest tilt of the body's z axis from the vertical (a fixed-wing's
    /// bank/pitch, a multirotor's lean), rad.
    pub tilt_max_rad: f64,
    /// Largest horizontal distance from the starting point, m (the geofence
    /// radius the stretch needs around where it starts).
    pub radius_max_m: f64,
    /// Lowest height relative to the start, m (≤ 0; positive up).
    pub height_min_m: f64,
    /// Highest height relative to the start, m (≥ 0; positive up).
    pub height_max_m: f64,
    /// Largest horizontal deviation from the mission that the stretch
    /// costs, m. A stretch that ends on the course and speed it started
    /// with ([`back_on_course`]) is measured from the mission line, the
    /// straight line through its start along the starting velocity:
    /// falling behind (or getting ahead) along that line is paid for by
    /// its duration, not by airspace — how far along the line it goes is
    /// bounded by [`radius_max_m`](Self::radius_max_m). One that ends on
    /// another course (a 180° turn) is measured from where the vehicle
    /// would have been flying straight on at its starting velocity.
    /// Starting slower than [`MOVING_MPS`] (a hover), from the start.
    pub deviation_max_m: f64,
}

/// Whether a stretch that started at horizontal velocity `v0` and ended
/// at `v1` (m/s, NED) is back on the mission's course: moving at the
/// start, and the end velocity within 1 m/s and within 5 % of the
/// starting speed of it (at 20 m/s a course change under ≈ 2.9°).
pub fn back_on_course(v0: &Vector3<f64>, v1: &Vector3<f64>) -> bool {
    let speed = v0.xy().norm();
    speed > MOVING_MPS && (v1.xy() - v0.xy()).norm() <= (0.05 * speed).min(1.0)
}

impl Envelope {
    /// The envelope of `trajectory` over `[t0_s, t1_s]`, sampled at 20 Hz
    /// plus both ends. Returns `None` when the span is empty or not finite.
    pub fn of<T: TangentTrajectory>(trajectory: &T, t0_s: f64, t1_s: f64) -> Option<Self> {
        if !(t0_s.is_finite() && t1_s.is_finite() && t1_s > t0_s) {
            return None;
        }
        let k0 = trajectory.kinematics(t0_s);
        let p0 = k0.pos_l_m;
        let v0 = Vector3::new(k0.vel_l_mps.x, k0.vel_l_mps.y, 0.0);
        // Unit vector along the mission line (none from a hover).
        let along = (v0.norm() > MOVING_MPS).then(|| v0 / v0.norm());
        let n = ((t1_s - t0_s) * SAMPLES_PER_S).ceil().max(1.0) as usize;
        let mut env = Self {
            duration_s: t1_s - t0_s,
            speed_min_mps: f64::INFINITY,
            speed_max_mps: 0.0,
            tilt_max_rad: 0.0,
            radius_max_m: 0.0,
            height_min_m: 0.0,
            height_max_m: 0.0,
            deviation_max_m: 0.0,
        };
        // Largest distances from the mission line and from the point
        // flying straight on; which one is the deviation is decided at
        // the end.
        let (mut off_line_m, mut off_point_m) = (0.0f64, 0.0f64);
        for i in 0..=n {
            let tau = (t1_s - t0_s) * i as f64 / n as f64;
            let k = trajectory.kinematics(t0_s + tau);
            let speed = k.vel_l_mps.xy().norm();
            env.speed_min_mps = env.speed_min_mps.min(speed);
            env.speed_max_mps = env.speed_max_mps.max(speed);
            let z_body_in_l = k.q_lb * Vector3::z();
            env.tilt_max_rad = env.tilt_max_rad.max(z_body_in_l.z.clamp(-1.0, 1.0).acos());
            let d = k.pos_l_m - p0;
            env.radius_max_m = env.radius_max_m.max(d.xy().norm());
            env.height_min_m = env.height_min_m.min(-d.z);
            env.height_max_m = env.height_max_m.max(-d.z);
            off_point_m = off_point_m.max((d - v0 * tau).xy().norm());
            let dh = Vector3::new(d.x, d.y, 0.0);
            let cross = match along {
                Some(u) => (dh - u * u.dot(&dh)).norm(),
                None => dh.norm(),
            };
            off_line_m = off_line_m.max(cross);
        }
        let v1 = trajectory.kinematics(t1_s).vel_l_mps;
        env.deviation_max_m = if back_on_course(&v0, &v1) || along.is_none() {
            off_line_m
        } else {
            off_point_m
        };
        let finite = [
            env.speed_min_mps,
            env.speed_max_mps,
            env.tilt_max_rad,
            env.radius_max_m,
            env.height_min_m,
            env.height_max_m,
            env.deviation_max_m,
        ]
        .iter()
        .all(|v| v.is_finite());
        finite.then_some(env)
    }

    /// The first limit of `limits` this envelope exceeds, as a sentence for
    /// the operator, or `None` when it fits.
    pub fn exceeds(&self, limits: &EnvelopeLimits) -> Option<String> {
        let checks = [
            (
                self.duration_s > limits.max_duration_s,
                format!(
                    "lasts {:.0} s > {:.0} s",
                    self.duration_s, limits.max_duration_s
                ),
            ),
            (
                self.speed_max_mps > limits.max_speed_mps,
                format!(
                    "{:.1} m/s > {:.1} m/s",
                    self.speed_max_mps, limits.max_speed_mps
                ),
            ),
            (
                self.tilt_max_rad > limits.max_tilt_rad,
                format!(
                    "tilts {:.0}° > {:.0}°",
                    self.tilt_max_rad.to_degrees(),
                    limits.max_tilt_rad.to_degrees()
                ),
            ),
            (
                self.radius_max_m > limits.max_radius_m,
                format!(
                    "goes {:.0} m from its start > {:.0} m",
                    self.radius_max_m, limits.max_radius_m
                ),
            ),
            (
                self.height_max_m > limits.max_climb_m || -self.height_min_m > limits.max_descent_m,
                format!(
                    "height band {:+.0}..{:+.0} m outside −{:.0}..+{:.0} m",
                    self.height_min_m, self.height_max_m, limits.max_descent_m, limits.max_climb_m
                ),
            ),
            (
                self.deviation_max_m > limits.max_deviation_m,
                format!(
                    "deviates {:.0} m from the mission > {:.0} m",
                    self.deviation_max_m, limits.max_deviation_m
                ),
            ),
        ];
        checks.into_iter().find(|(bad, _)| *bad).map(|(_, why)| why)
    }
}

/// The operator's limits on a manoeuvre, relative to where it starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnvelopeLimits {
    /// Longest manoeuvre, s.
    pub max_duration_s: f64,
    /// Highest horizontal ground speed, m/s.
    pub max_speed_mps: f64,
    /// Largest tilt (bank, lean), rad.
    pub max_tilt_rad: f64,
    /// Largest horizontal distance from the start, m.
    pub max_radius_m: f64,
    /// Largest climb above the start, m.
    pub max_climb_m: f64,
    /// Largest descent below the start, m.
    pub max_descent_m: f64,
    /// Largest deviation from the mission, m (as
    /// [`Envelope::deviation_max_m`] measures it).
    pub max_deviation_m: f64,
}

impl Default for EnvelopeLimits {
    /// Conservative limits for a small drone: 60 s, 30 m/s, 35°, 300 m,
    /// ±20 m, 300 m deviation.
    fn default() -> Self {
        Self {
            max_duration_s: 60.0,
            max_speed_mps: 30.0,
            max_tilt_rad: 35f64.to_radians(),
            max_radius_m: 300.0,
            max_climb_m: 20.0,
            max_descent_m: 20.0,
            max_deviation_m: 300.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maneuver::{Segment, StartState, Trajectory, VehicleKind, YawMode};

    fn fixedwing(segments: &[Segment]) -> Trajectory {
        let start = StartState {
            pos_m: Vector3::zeros(),
            vel_mps: Vector3::new(15.0, 0.0, 0.0),
            yaw_rad: 0.0,
        };
        Trajectory::build(
            VehicleKind::Fixedwing,
            YawMode::Course,
            start,
            segments,
            0.5,
        )
        .expect("test data")
    }

    /// 5 s straight, a turn of `angle_deg` at a 30 m radius, 5 s straight.
    fn turn_between_legs(angle_deg: f64) -> Trajectory {
        fixedwing(&[
            Segment::Straight {
                duration_s: Some(5.0),
                distance_m: None,
            },
            Segment::Turn {
                angle_deg,
                rate_dps: None,
                radius_m: Some(30.0),
                bank_deg: None,
            },
            Segment::Straight {
                duration_s: Some(5.0),
                distance_m: None,
            },
        ])
    }

    #[test]
    fn a_full_circle_has_its_diameter_bank_and_deviation() {
        // 360° at 30 m radius, 15 m/s: ω = 0.5 rad/s, bank atan(V ω / g).
        let t = turn_between_legs(360.0);
        let (a, b) = t.segment_spans()[1];
        let env = Envelope::of(&t, a, b).expect("test data");
        assert!((env.duration_s - std::f64::consts::TAU * 2.0).abs() < 1e-6);
        // The blend at each end shortens the circle a little: within 2 m.
        assert!((env.radius_max_m - 60.0).abs() < 2.0, "{env:?}");
        // Mid-turn the bank is the coordinated turn's atan(V ω / g); the
        // envelope's maximum includes the entry blend's roll-in on top.
        let bank = (15.0 * 0.5 / 9.80665f64).atan();
        let mid = Envelope::of(&t, 0.5 * (a + b), 0.5 * (a + b) + 0.01).expect("test data");
        assert!((mid.tilt_max_rad - bank).abs() < 1e-3, "{mid:?} vs {bank}");
        assert!(
            env.tilt_max_rad >= bank && env.tilt_max_rad < bank + 0.15,
            "{env:?}"
        );
        // The blends of the radius change the speed by ~0.1 %.
        assert!((env.speed_max_mps - 15.0).abs() < 0.05 && (env.speed_min_mps - 15.0).abs() < 0.05);
        // It ends on the course it started on: the deviation is the
        // distance from the mission line, the circle's diameter (straight
        // on it would have gone 15 · 4π = 188 m, which is its duration's
        // cost, not airspace).
        assert!((env.deviation_max_m - 60.0).abs() < 2.0, "{env:?}");
        assert!(env.height_min_m.abs() < 1e-9 && env.height_max_m.abs() < 1e-9);
    }

    #[test]
    fn a_turn_onto_another_course_deviates_from_where_it_would_have_flown() {
        // 180° at 30 m radius, 15 m/s: π · 2 s. At its end the vehicle is
        // 60 m across the mission line heading back, while straight on it
        // would be 15 · 2π = 94 m ahead: √(94² + 60²) = 112 m away.
        let t = turn_between_legs(180.0);
        let (a, b) = t.segment_spans()[1];
        let env = Envelope::of(&t, a, b).expect("test data");
        let straight_on = (15.0f64 * (b - a)).hypot(60.0);
        assert!(
            (env.deviation_max_m - straight_on).abs() < 3.0,
            "{env:?} vs {straight_on}"
        );
        assert!((env.radius_max_m - 60.0).abs() < 2.0, "{env:?}");
    }

    #[test]
    fn back_on_course_needs_a_start_in_motion_and_the_same_course_at_the_end() {
        let v = |n: f64, e: f64| Vector3::new(n, e, 0.0);
        let turned = |speed: f64, deg: f64| {
            let a = deg.to_radians();
            v(speed * a.cos(), speed * a.sin())
        };
        // From a hover nothing is a course: a reversal at 0.5 m/s is not
        // "back on course".
        assert!(!back_on_course(&v(0.5, 0.0), &v(-0.5, 0.0)));
        // Slow: 5 % of the speed, not 1 m/s (a 29° change at 2 m/s is off).
        assert!(!back_on_course(&v(2.0, 0.0), &turned(2.0, 29.0)));
        assert!(back_on_course(&v(2.0, 0.0), &turned(2.0, 2.0)));
        // Fast: within 1 m/s (at 20 m/s under ≈ 2.9°).
        assert!(back_on_course(&v(20.0, 0.0), &turned(20.0, 2.5)));
        assert!(!back_on_course(&v(20.0, 0.0), &turned(20.0, 3.5)));
        assert!(!back_on_course(&v(20.0, 0.0), &v(18.5, 0.0)));
    }

    #[test]
    fn a_straight_leg_deviates_nowhere_and_a_climb_has_its_band() {
        let t = fixedwing(&[
            Segment::Straight {
                duration_s: Some(10.0),
                distance_m: None,
            },
            Segment::Climb {
                height_m: 12.0,
                duration_s: 10.0,
            },
            Segment::Straight {
                duration_s: Some(10.0),
                distance_m: None,
            },
        ]);
        let straight = Envelope::of(&t, 0.5, 9.0).expect("test data");
        assert!(straight.deviation_max_m < 1e-9 && straight.tilt_max_rad < 1e-9);
        assert!((straight.radius_max_m - 15.0 * 8.5).abs() < 1e-6);
        let (a, b) = t.segment_spans()[1];
        let climb = Envelope::of(&t, a, b + 1.0).expect("test data");
        assert!((climb.height_max_m - 12.0).abs() < 1e-6, "{climb:?}");
        assert!(climb.height_min_m.abs() < 1e-9);
        let limits = EnvelopeLimits {
            max_climb_m: 10.0,
            ..EnvelopeLimits::default()
        };
        let why = climb.exceeds(&limits).expect("test data");
        assert!(why.contains("height band"), "{why}");
        assert!(climb.exceeds(&EnvelopeLimits::default()).is_none());
        assert!(Envelope::of(&t, 3.0, 3.0).is_none());
        assert!(Envelope::of(&t, f64::NAN, 3.0).is_none());
    }
}
