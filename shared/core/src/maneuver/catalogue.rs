//! The planner's candidates: the library's testing manoeuvres instantiated
//! from the vehicle's current state, each built into the same analytic
//! [`Trajectory`] the simulator flies and the executor turns into setpoints,
//! with its [`Envelope`].
//!
//! The first candidate is always "carry on" (straight on at the current
//! velocity, or hold the hover) over the reference duration: what the
//! others are compared with.

use serde::{Deserialize, Serialize};

use super::envelope::Envelope;
use super::segment::{PulseAxis, Segment, VehicleKind, YawMode};
use super::trajectory::{StartState, Trajectory};

/// Below this horizontal speed, m/s, the vehicle counts as stationary (the
/// hover catalogue).
pub const MOVING_MPS: f64 = 1.0;

/// Settling time after each manoeuvre, s: flown (so the closing blend is
/// part of the candidate) and counted in its duration.
const SETTLE_S: f64 = 2.0;

/// Blend half-width of candidate trajectories, s (the simulator's default).
const BLEND_S: f64 = 0.5;

/// Lead-in before each manoeuvre, s: flown as it is now (straight on or
/// hovering), so the manoeuvre's entry blend lies inside the candidate and
/// its start is the current state (a first segment's motion would
/// otherwise extend back to time 0: a turn would start already banked).
const LEAD_IN_S: f64 = 2.0 * BLEND_S;

/// Straight flight between the figure-eight's two loops, s (part of
/// calibration sequence version 4: not to be changed without a new
/// version). Each loop's exit and the next one's entry then blend against
/// a straight line instead of the opposite circle, which lowers the
/// reversal's peak: measured with 0.5 s blends (unit tests
/// `the_fixedwing_figure_eight_reverses_the_course_inside_the_default_limits`,
/// `every_sequence_is_flyable_and_ends_as_it_began`), a fixed-wing banked
/// 29° / 38° peaks at 34.7° / 44.3° (loop into loop: ≈ 1.32 × the bank), a
/// multirotor leant 20° at 28.6°. The blends on each side of it are 0.5 s
/// whatever the trajectory's blend width (at most half a neighbouring
/// piece).
pub const EIGHT_GAP_S: f64 = 1.0;

/// A figure-eight of two full loops banked `bank_deg` (right, then left)
/// joined by an [`EIGHT_GAP_S`] straight: it ends on the course and speed it
/// started with, and its reversal peaks above `bank_deg` by ≈ 6° for a
/// fixed-wing, ≈ 9° for a multirotor leant 20° ([`EIGHT_GAP_S`]).
pub fn figure_eight_with_gap(bank_deg: f64) -> Segment {
    Segment::FigureEight {
        rate_dps: None,
        radius_m: None,
        bank_deg: Some(bank_deg),
        gap_s: Some(EIGHT_GAP_S),
    }
}

/// The amplitudes the catalogue's manoeuvres are flown at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CatalogueParams {
    /// Duration of the "carry on" reference, s.
    pub reference_s: f64,
    /// Rate of level turns and S-turns, °/s.
    pub turn_rate_dps: f64,
    /// Bank of a fixed-wing's figure-eight, degrees. Its loops are joined
    /// by a [`EIGHT_GAP_S`] straight, so the roll reversal between them
    /// peaks at about this + 6° (straight into the opposite loop it would
    /// be ≈ 1.32 × this); 29° (34.7°) keeps it inside the default 35°
    /// limit. Other vehicles fly their figure-eight at twice
    /// `turn_rate_dps` (a bank set at a multirotor's or rover's low speed
    /// would ask for a tiny, fast circle).
    pub eight_bank_deg: f64,
    /// Yaw rate of yaw turns on the spot, °/s.
    pub yaw_rate_dps: f64,
    /// Speed change of acceleration pulses, m/s.
    pub pulse_speed_mps: f64,
    /// Duration of each half of a pulse or doublet, s.
    pub pulse_s: f64,
    /// Height change of the climb-and-descend manoeuvre, m.
    pub climb_m: f64,
    /// Peak roll of the roll doublet, degrees.
    pub roll_deg: f64,
}

impl Default for CatalogueParams {
    fn default() -> Self {
        Self {
            reference_s: 20.0,
            turn_rate_dps: 9.0,
            eight_bank_deg: 29.0,
            yaw_rate_dps: 23.0,
            pulse_speed_mps: 3.0,
            pulse_s: 3.0,
            climb_m: 10.0,
            roll_deg: 15.0,
        }
    }
}

/// One candidate manoeuvre, built from the current state.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Short name for the operator (≤ 30 bytes, e.g. "left turn 180 deg").
    pub name: String,
    /// The segments, as a plan or scenario file would write them (lead-in,
    /// manoeuvre, settling).
    pub segments: Vec<Segment>,
    /// The manoeuvre's own segments (without lead-in and settling).
    pub maneuver: Vec<Segment>,
    /// The vehicle kind it was built for.
    pub vehicle: VehicleKind,
    /// The trajectory from the current state (time 0 = now, tangent frame
    /// at the current position, `L` NED).
    pub trajectory: Trajectory,
    /// Length of the candidate, s (the manoeuvre and its settling).
    pub duration_s: f64,
    /// What flying it asks, over `[0, duration_s]`.
    pub envelope: Envelope,
}

impl Candidate {
    /// Builds the candidate `segments` from `start` (a lead-in and a
    /// settling segment are added); `None` when the vehicle cannot fly them
    /// from there.
    pub fn build(
        name: impl Into<String>,
        vehicle: VehicleKind,
        start: StartState,
        maneuver: Vec<Segment>,
    ) -> Option<Self> {
        let mut segments = maneuver.clone();
        let moving = start.vel_mps.xy().norm() > MOVING_MPS;
        let hold = |d: f64| {
            if moving || vehicle == VehicleKind::Fixedwing {
                Segment::Straight {
                    duration_s: Some(d),
                    distance_m: None,
                }
            } else {
                Segment::Hover { duration_s: d }
            }
        };
        segments.insert(0, hold(LEAD_IN_S));
        segments.push(hold(SETTLE_S));
        let yaw_mode = if moving {
            YawMode::Course
        } else {
            YawMode::Hold
        };
        let trajectory = Trajectory::build(vehicle, yaw_mode, start, &segments, BLEND_S).ok()?;
        let duration_s = trajectory.duration_s();
        let envelope = Envelope::of(&trajectory, 0.0, duration_s)?;
        Some(Self {
            name: name.into(),
            segments,
            maneuver,
            vehicle,
            trajectory,
            duration_s,
            envelope,
        })
    }
}

impl Candidate {
    /// The same manoeuvre built again from a later `start` (e.g. when the
    /// pilot engages it some seconds after it was offered).
    pub fn rebuilt(&self, start: StartState) -> Option<Self> {
        Self::build(
            self.name.clone(),
            self.vehicle,
            start,
            self.maneuver.clone(),
        )
    }
}

/// The catalogue from `start` for a `vehicle`: "carry on" first, then every
/// manoeuvre of the library the vehicle can fly from there (moving: turns
/// both ways, S-turns, figure-eight, speed pulse, climb and descend, roll
/// and pitch doublets; a stationary multirotor: yaw turns both ways, pulses
/// forward, right and down, doublets). Candidates that cannot be built
/// (e.g. a fixed-wing pulse below its minimum speed) are left out.
pub fn catalogue(vehicle: VehicleKind, start: StartState, p: &CatalogueParams) -> Vec<Candidate> {
    let moving = start.vel_mps.xy().norm() > MOVING_MPS || vehicle == VehicleKind::Fixedwing;
    // A stationary vehicle's estimated velocity is a few cm/s of noise: the
    // hover manoeuvres start from rest.
    let start = if moving {
        start
    } else {
        StartState {
            vel_mps: nalgebra::Vector3::zeros(),
            ..start
        }
    };
    let rate = Some(p.turn_rate_dps);
    let mut list: Vec<(String, Vec<Segment>)> = Vec::new();
    let pulse = |axis, dv: f64| Segment::AccelPulse {
        delta_speed_mps: dv,
        duration_s: p.pulse_s,
        axis,
    };
    if moving {
        list.push((
            "straight on".into(),
            vec![Segment::Straight {
                duration_s: Some(p.reference_s),
                distance_m: None,
            }],
        ));
        for (side, sign) in [("right", 1.0), ("left", -1.0)] {
            list.push((
                format!("{side} turn 180 deg"),
                vec![Segment::Turn {
                    angle_deg: sign * 180.0,
                    rate_dps: rate,
                    radius_m: None,
                    bank_deg: None,
                }],
            ));
        }
        list.push((
            "S-turns 45 deg".into(),
            vec![Segment::STurn {
                angle_deg: 45.0,
                count: 1,
                rate_dps: rate,
                radius_m: None,
                bank_deg: None,
            }],
        ));
        let (eight_name, eight) = if vehicle == VehicleKind::Fixedwing {
            (
                format!("figure eight {:.0} deg", p.eight_bank_deg),
                figure_eight_with_gap(p.eight_bank_deg),
            )
        } else {
            (
                "figure eight".to_string(),
                Segment::FigureEight {
                    rate_dps: Some(2.0 * p.turn_rate_dps),
                    radius_m: None,
                    bank_deg: None,
                    gap_s: Some(EIGHT_GAP_S),
                },
            )
        };
        list.push((eight_name, vec![eight]));
        list.push((
            format!("speed pulse +{:.0} m/s", p.pulse_speed_mps),
            vec![pulse(PulseAxis::Forward, p.pulse_speed_mps)],
        ));
        list.push((
            format!("climb {:.0} m and back", p.climb_m),
            vec![
                Segment::Climb {
                    height_m: p.climb_m,
                    duration_s: 2.0 * p.pulse_s,
                },
                Segment::Climb {
                    height_m: -p.climb_m,
                    duration_s: 2.0 * p.pulse_s,
                },
            ],
        ));
    } else {
        list.push((
            "hold".into(),
            vec![Segment::Hover {
                duration_s: p.reference_s,
            }],
        ));
        let yaw_s = 180.0 / p.yaw_rate_dps.max(1e-3);
        for (side, sign) in [("right", 1.0), ("left", -1.0)] {
            list.push((
                format!("yaw {side} 180 deg"),
                vec![Segment::YawTurn {
                    angle_deg: sign * 180.0,
                    duration_s: yaw_s,
                }],
            ));
        }
        for (name, axis) in [
            ("forward", PulseAxis::Forward),
            ("right", PulseAxis::Right),
            ("down", PulseAxis::Down),
        ] {
            list.push((
                format!("{name} pulse {:.0} m/s", p.pulse_speed_mps),
                vec![pulse(axis, p.pulse_speed_mps)],
            ));
        }
    }
    list.push((
        format!("roll doublet {:.0} deg", p.roll_deg),
        vec![Segment::RollDoublet {
            roll_deg: p.roll_deg,
            duration_s: p.pulse_s,
        }],
    ));
    list.push((
        format!("pitch doublet {:.0} deg", 0.6 * p.roll_deg),
        vec![Segment::PitchDoublet {
            pitch_deg: 0.6 * p.roll_deg,
            duration_s: p.pulse_s,
        }],
    ));
    list.into_iter()
        .filter_map(|(name, segs)| Candidate::build(name, vehicle, start, segs))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::TangentTrajectory;
    use crate::maneuver::EnvelopeLimits;
    use nalgebra::Vector3;

    fn start(v: Vector3<f64>) -> StartState {
        StartState {
            pos_m: Vector3::zeros(),
            vel_mps: v,
            yaw_rad: v.y.atan2(v.x),
        }
    }

    #[test]
    fn a_fixedwing_gets_the_moving_catalogue_that_starts_where_it_is() {
        let s = start(Vector3::new(0.0, 15.0, 0.0));
        let c = catalogue(VehicleKind::Fixedwing, s, &CatalogueParams::default());
        let names: Vec<&str> = c.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names[0], "straight on");
        for want in [
            "right turn 180 deg",
            "left turn 180 deg",
            "figure eight 29 deg",
            "climb 10 m and back",
        ] {
            assert!(names.contains(&want), "{names:?}");
        }
        for cand in &c {
            let k = cand.trajectory.kinematics(0.0);
            assert!(k.pos_l_m.norm() < 1e-9, "{}", cand.name);
            assert!((k.vel_l_mps - s.vel_mps).norm() < 1e-9, "{}", cand.name);
            assert!(cand.name.len() <= 30);
        }
        // A 180° turn at 9 °/s: 20 s, plus the lead-in and the settling;
        // level and straight at its start.
        let turn = c
            .iter()
            .find(|c| c.name == "left turn 180 deg")
            .expect("test data");
        let k0 = turn.trajectory.kinematics(0.0);
        assert!(
            (k0.q_lb * Vector3::z()).z > 1.0 - 1e-9,
            "level at the start"
        );
        assert!(
            (turn.duration_s - (LEAD_IN_S + 20.0 + SETTLE_S)).abs() < 1e-6,
            "{}",
            turn.duration_s
        );
        // Radius V / ω = 15 / 0.157 = 95.5 m: the vehicle ends ≈ 191 m to the side.
        assert!(
            (turn.envelope.radius_max_m - 191.0).abs() < 20.0,
            "{:?}",
            turn.envelope
        );
        let climb = c
            .iter()
            .find(|c| c.name.starts_with("climb"))
            .expect("test data");
        assert!(
            (climb.envelope.height_max_m - 10.0).abs() < 1e-6,
            "{:?}",
            climb.envelope
        );
    }

    #[test]
    fn the_fixedwing_figure_eight_reverses_the_course_inside_the_default_limits() {
        let p = CatalogueParams::default();
        let g = 9.80665;
        for speed in [15.0, 20.0] {
            let s = start(Vector3::new(speed, 0.0, 0.0));
            let c = catalogue(VehicleKind::Fixedwing, s, &p);
            let eight = c
                .iter()
                .find(|c| c.name.starts_with("figure eight"))
                .expect("an eight");
            // Two loops at ω = g·tan φ / V, the gap, lead-in and settling.
            let w = g * p.eight_bank_deg.to_radians().tan() / speed;
            let want = 2.0 * std::f64::consts::TAU / w + EIGHT_GAP_S + LEAD_IN_S + SETTLE_S;
            assert!(
                (eight.duration_s - want).abs() < 1e-6,
                "{} vs {want}",
                eight.duration_s
            );
            // Halfway round each loop (away from the blends) it is banked
            // as asked and flies back along the mission line, the loops on
            // opposite sides of it.
            let r = speed / w;
            let loop_s = std::f64::consts::TAU / w;
            let at = |t: f64| eight.trajectory.kinematics(t);
            let a = at(LEAD_IN_S + 0.5 * loop_s);
            let b = at(LEAD_IN_S + loop_s + EIGHT_GAP_S + 0.5 * loop_s);
            for k in [&a, &b] {
                let tilt = (k.q_lb * Vector3::z()).z.acos().to_degrees();
                assert!(
                    (tilt - p.eight_bank_deg).abs() < 0.1,
                    "{speed} m/s: {tilt}°"
                );
                assert!(k.vel_l_mps.x < -0.99 * speed, "reversed: {:?}", k.vel_l_mps);
            }
            assert!(
                (a.pos_l_m.y - 2.0 * r).abs() < 1.0 && (b.pos_l_m.y + 2.0 * r).abs() < 1.0,
                "{speed} m/s: {:?} {:?} (r {r})",
                a.pos_l_m,
                b.pos_l_m
            );
            // Back on its course at the end: its deviation is the distance
            // from the mission line, a loop's diameter.
            let e = eight.envelope;
            assert!((e.deviation_max_m - 2.0 * r).abs() < 3.0, "{e:?}");
            // The roll reversal through the gap peaks within 7° of the
            // loops' bank, inside the default 35°.
            let peak = e.tilt_max_rad.to_degrees();
            println!(
                "{speed} m/s: reversal peak {peak:.2}°, deviation {:.0} m",
                e.deviation_max_m
            );
            assert!(
                peak > p.eight_bank_deg && peak < p.eight_bank_deg + 7.0,
                "{peak}°"
            );
            assert_eq!(e.exceeds(&EnvelopeLimits::default()), None, "{e:?}");
        }
    }

    /// A moving multirotor or rover flies its figure-eight at twice the
    /// turn rate, not at the fixed-wing's bank (at 3 m/s a 29° bank would
    /// be a 1.7 m circle at 104 °/s).
    #[test]
    fn other_vehicles_fly_the_figure_eight_at_twice_the_turn_rate() {
        let p = CatalogueParams::default();
        for vehicle in [VehicleKind::Multirotor, VehicleKind::Rover] {
            let s = start(Vector3::new(3.0, 0.0, 0.0));
            let c = catalogue(vehicle, s, &p);
            let eight = c
                .iter()
                .find(|c| c.name.starts_with("figure eight"))
                .expect("an eight");
            let w = (2.0 * p.turn_rate_dps).to_radians();
            let loop_s = std::f64::consts::TAU / w;
            let k = eight.trajectory.kinematics(LEAD_IN_S + 0.5 * loop_s);
            let yaw_rate = (k.q_lb * k.omega_lb_b_radps).z;
            assert!(
                (yaw_rate - w).abs() < 0.01 * w,
                "{vehicle:?}: {yaw_rate} vs {w}"
            );
            let want = 2.0 * loop_s + EIGHT_GAP_S + LEAD_IN_S + SETTLE_S;
            assert!((eight.duration_s - want).abs() < 1e-6, "{vehicle:?}");
        }
    }

    #[test]
    fn a_hovering_multirotor_gets_yaw_turns_and_pulses() {
        let s = start(Vector3::new(0.03, -0.02, 0.01));
        let c = catalogue(VehicleKind::Multirotor, s, &CatalogueParams::default());
        let names: Vec<&str> = c.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names[0], "hold");
        assert!(
            names.contains(&"yaw left 180 deg") && names.contains(&"down pulse 3 m/s"),
            "{names:?}"
        );
        assert!(!names.iter().any(|n| n.contains("turn 180")), "{names:?}");
        let yaw = c
            .iter()
            .find(|c| c.name == "yaw right 180 deg")
            .expect("test data");
        let end = yaw.trajectory.kinematics(yaw.duration_s);
        assert!(end.pos_l_m.norm() < 1e-6 && yaw.envelope.radius_max_m < 1e-6);
        // The nose has turned by 180° from the start's yaw.
        let x = end.q_lb * Vector3::x();
        let x0 = Vector3::new(s.yaw_rad.cos(), s.yaw_rad.sin(), 0.0);
        assert!((x + x0).norm() < 1e-6, "{x:?} vs {x0:?}");
    }
}
