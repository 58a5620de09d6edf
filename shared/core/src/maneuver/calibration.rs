//! The calibration flight: a fixed, documented sequence from the manoeuvre
//! library that excites every modelled sensor error, for calibrating in the
//! field without a test stand (`mavins-onboard calibrate-flight`).
//!
//! What each part makes observable (with GPS position and velocity only):
//! - heading and the gyro z bias: any horizontal acceleration (turns,
//!   pulses);
//! - gyro scale factors: large rotations about each axis (multirotor: yaw
//!   turns of ±360° for z; fixed-wing: full circles both ways for z, roll
//!   and pitch doublets for x, y);
//! - gyro misalignment: rotation about one axis read on another, so both
//!   signs of each rotation (figure-eight, S-turns, doublets);
//! - accelerometer bias and scale: specific force changing along each body
//!   axis (vertical: climbs and descents; forward: a fixed-wing's speed
//!   pulses). A fixed-wing in coordinated flight never has a lateral
//!   specific force, and a multirotor's thrust is along its body z (it
//!   accelerates by tilting, so its x and y accelerometers see only drag):
//!   the scale factors and misalignments multiplying a specific force the
//!   vehicle never has stay at their priors — and cost it nothing;
//! - accelerometer misalignment: the same changes, read on the other axes
//!   (a rotation shared by both triads is an attitude error and never
//!   observable with GPS: only misalignments relative to one triad are);
//! - GPS latencies: velocity changing quickly (every pulse and turn entry),
//!   above all reversing (a fixed-wing's steep figure-eights).
//!
//! Both sequences start and end in the state they begin with (multirotor:
//! hovering; fixed-wing: straight at its speed), so they can be flown from
//! a hover or from cruise and inserted into a plan.

use super::catalogue::figure_eight_with_gap;
use super::segment::{PulseAxis, Segment, VehicleKind};

/// Version of the sequence below (written into the calibration file, so a
/// file says which flight produced it).
/// 1: the first sequence; 2: the multirotor's horizontal pulses 6 m/s over
/// 3 s each way (were 2 m/s over 2 s); 3: the fixed-wing's two
/// figure-eights banked [`FIXEDWING_EIGHT_BANK_DEG`] (were 12 °/s, a 23°
/// bank at 20 m/s), 176 s instead of 217 s; 4: the fixed-wing's and the
/// multirotor's figure-eights flown as two loops joined by a 1 s straight
/// ([`figure_eight_with_gap`], whose roll reversal overshoots the bank by
/// ≈ 6° instead of ≈ 1.32×), the fixed-wing's banked 38° (were 33° loop
/// into loop), 165 s instead of 176 s; the multirotor's figure-eight at 20 °/s (a 12° lean at 6 m/s)
/// replaced by two leant [`MULTIROTOR_EIGHT_BANK_DEG`], 179 s instead of
/// 171 s.
pub const CALIBRATION_SEQUENCE_VERSION: u32 = 4;

/// Bank of the fixed-wing's figure-eights, degrees. What teaches the GPS
/// position latency: a latency error δτ puts the GPS track v·δτ behind the
/// inertial one; on one circle that equals a heading error of ω·δτ, and the
/// figure-eight flips ω every loop; the faster the velocity reverses
/// (πv / (g tan φ) at bank φ), the less the receiver's correlated drift
/// moves in between. At 38° (22 °/s and a 52 m radius at 20 m/s), with
/// the loops joined by a 1 s straight, the bank reversal peaks at 44.3°
/// with the executor's 0.5 s blends: inside ArduPlane's default
/// `ROLL_LIMIT_DEG` of 45° (PX4's `FW_R_LIM` is 50°). Loop into loop (as
/// in sequence version 3) 33° already peaked at 44°. The operator's
/// `max_tilt_deg` must allow 45°.
pub const FIXEDWING_EIGHT_BANK_DEG: f64 = 38.0;

/// Lean of the multirotor's two figure-eights, degrees: each two loops
/// joined by a straight ([`figure_eight_with_gap`]), at 6 m/s 34 °/s and
/// a 10 m radius, so the velocity reverses every 5 s (the eight at 20 °/s it
/// replaced leant 12° and reversed every 9 s). The lean peaks at 29° in the
/// blends, inside ArduCopter's default `ANGLE_MAX` of 30°.
pub const MULTIROTOR_EIGHT_BANK_DEG: f64 = 20.0;

fn straight(s: f64) -> Segment {
    Segment::Straight {
        duration_s: Some(s),
        distance_m: None,
    }
}

fn pulse(axis: PulseAxis, dv: f64, s: f64) -> Segment {
    Segment::AccelPulse {
        delta_speed_mps: dv,
        duration_s: s,
        axis,
    }
}

/// The calibration flight for a `vehicle`, in flying order.
///
/// Multirotor (from a hover, 179 s): yaw +360° and −360°; "hard
/// accelerate / stop legs" (ArduPilot's GPS-delay recipe) forward and
/// right, 0 → 6 → 0 m/s over 6 s (tilt up to 24°, inside ArduPilot's
/// default `ANGLE_MAX` of 30°), each both
/// ways; pulses of 2 m/s down and up; then set off at 6 m/s:
/// S-turns, two figure-eights leant [`MULTIROTOR_EIGHT_BANK_DEG`], roll and
/// pitch doublets of 15° / 10°,
/// climbs of ±8 m; back to a hover; yaw ±180°.
///
/// Fixed-wing (from cruise, 165 s at 20 m/s): a figure-eight banked
/// [`FIXEDWING_EIGHT_BANK_DEG`] (a full circle each way, a 1 s straight
/// between), S-turns, roll doublets of 25°, pitch doublets
/// of 8°, climbs and descents of 15 m, speed pulses of ±4 m/s, a second
/// figure-eight.
///
/// Rover (88 s): the multirotor's horizontal part on the ground (pulses
/// forward, S-turns, a figure-eight at 15 °/s).
pub fn calibration_flight(vehicle: VehicleKind) -> Vec<Segment> {
    use PulseAxis::{Down, Forward, Right};
    match vehicle {
        VehicleKind::Multirotor => vec![
            Segment::Hover { duration_s: 5.0 },
            Segment::YawTurn {
                angle_deg: 360.0,
                duration_s: 12.0,
            },
            Segment::Hover { duration_s: 3.0 },
            Segment::YawTurn {
                angle_deg: -360.0,
                duration_s: 12.0,
            },
            Segment::Hover { duration_s: 3.0 },
            pulse(Forward, 6.0, 3.0),
            pulse(Forward, -6.0, 3.0),
            pulse(Right, 6.0, 3.0),
            pulse(Right, -6.0, 3.0),
            pulse(Down, 2.0, 2.0),
            pulse(Down, -2.0, 2.0),
            Segment::Hover { duration_s: 3.0 },
            Segment::Accelerate {
                speed_mps: 6.0,
                duration_s: 6.0,
                heading_deg: None,
            },
            Segment::STurn {
                angle_deg: 45.0,
                count: 2,
                rate_dps: Some(20.0),
                radius_m: None,
                bank_deg: None,
            },
            figure_eight_with_gap(MULTIROTOR_EIGHT_BANK_DEG),
            figure_eight_with_gap(MULTIROTOR_EIGHT_BANK_DEG),
            Segment::RollDoublet {
                roll_deg: 15.0,
                duration_s: 2.0,
            },
            Segment::PitchDoublet {
                pitch_deg: 10.0,
                duration_s: 2.0,
            },
            Segment::Climb {
                height_m: 8.0,
                duration_s: 6.0,
            },
            Segment::Climb {
                height_m: -8.0,
                duration_s: 6.0,
            },
            straight(4.0),
            Segment::Accelerate {
                speed_mps: 0.0,
                duration_s: 6.0,
                heading_deg: None,
            },
            Segment::Hover { duration_s: 3.0 },
            Segment::YawTurn {
                angle_deg: 180.0,
                duration_s: 6.0,
            },
            Segment::YawTurn {
                angle_deg: -180.0,
                duration_s: 6.0,
            },
            Segment::Hover { duration_s: 5.0 },
        ],
        VehicleKind::Fixedwing => vec![
            straight(10.0),
            figure_eight_with_gap(FIXEDWING_EIGHT_BANK_DEG),
            straight(5.0),
            Segment::STurn {
                angle_deg: 45.0,
                count: 2,
                rate_dps: Some(12.0),
                radius_m: None,
                bank_deg: None,
            },
            Segment::RollDoublet {
                roll_deg: 25.0,
                duration_s: 3.0,
            },
            straight(3.0),
            Segment::PitchDoublet {
                pitch_deg: 8.0,
                duration_s: 3.0,
            },
            straight(3.0),
            Segment::Climb {
                height_m: 15.0,
                duration_s: 10.0,
            },
            Segment::Climb {
                height_m: -15.0,
                duration_s: 10.0,
            },
            pulse(Forward, 4.0, 4.0),
            pulse(Forward, -4.0, 4.0),
            straight(3.0),
            figure_eight_with_gap(FIXEDWING_EIGHT_BANK_DEG),
            straight(10.0),
        ],
        VehicleKind::Rover => vec![
            Segment::Hover { duration_s: 5.0 },
            Segment::Accelerate {
                speed_mps: 4.0,
                duration_s: 5.0,
                heading_deg: None,
            },
            pulse(Forward, 2.0, 2.0),
            pulse(Forward, -2.0, 2.0),
            Segment::STurn {
                angle_deg: 45.0,
                count: 2,
                rate_dps: Some(15.0),
                radius_m: None,
                bank_deg: None,
            },
            Segment::FigureEight {
                rate_dps: Some(15.0),
                radius_m: None,
                bank_deg: None,
                gap_s: None,
            },
            Segment::Accelerate {
                speed_mps: 0.0,
                duration_s: 5.0,
                heading_deg: None,
            },
            Segment::Hover { duration_s: 5.0 },
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::TangentTrajectory;
    use crate::maneuver::{Envelope, StartState, Trajectory, YawMode};
    use nalgebra::Vector3;

    #[test]
    fn every_sequence_is_flyable_and_ends_as_it_began() {
        for (vehicle, v0, yaw_mode) in [
            (VehicleKind::Multirotor, 0.0, YawMode::Hold),
            (VehicleKind::Fixedwing, 20.0, YawMode::Course),
            (VehicleKind::Rover, 0.0, YawMode::Course),
        ] {
            let start = StartState {
                pos_m: Vector3::zeros(),
                vel_mps: Vector3::new(v0, 0.0, 0.0),
                yaw_rad: 0.0,
            };
            let seq = calibration_flight(vehicle);
            let t = Trajectory::build(vehicle, yaw_mode, start, &seq, 0.5)
                .unwrap_or_else(|e| panic!("{vehicle:?}: {e}"));
            let end = t.kinematics(t.duration_s());
            assert!(
                (end.vel_l_mps - start.vel_mps).norm() < 1e-6,
                "{vehicle:?}: {end:?}"
            );
            let env = Envelope::of(&t, 0.0, t.duration_s()).expect("envelope");
            println!(
                "{vehicle:?}: {:.1} s, tilt ≤ {:.1}°, ≤ {:.0} m from the start, ≤ {:.0} m from the mission, height {:+.0}..{:+.0} m",
                env.duration_s,
                env.tilt_max_rad.to_degrees(),
                env.radius_max_m,
                env.deviation_max_m,
                env.height_min_m,
                env.height_max_m
            );
            assert!(env.duration_s > 60.0 && env.duration_s < 300.0, "{env:?}");
            // Multirotor: inside ArduPilot's default ANGLE_MAX of 30°;
            // fixed-wing: its figure-eights' roll reversals inside
            // ArduPlane's default ROLL_LIMIT_DEG of 45°.
            let tilt_limit_deg = match vehicle {
                VehicleKind::Fixedwing => 45.0,
                _ => 30.0,
            };
            assert!(
                env.tilt_max_rad < f64::to_radians(tilt_limit_deg),
                "{vehicle:?}: {env:?}"
            );
            // Rotations about the vertical both ways: the gyro z scale and
            // its misalignments need both signs.
            let (mut pos, mut neg) = (0.0f64, 0.0f64);
            let n = (t.duration_s() * 20.0) as usize;
            for i in 0..n {
                let k = t.kinematics(i as f64 * 0.05);
                let wz = (k.q_lb * k.omega_lb_b_radps).z;
                pos = pos.max(wz);
                neg = neg.min(wz);
            }
            assert!(
                pos > 0.15 && neg < -0.15,
                "{vehicle:?}: yaw rates {neg}..{pos}"
            );
        }
    }
}
