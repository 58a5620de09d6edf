use super::*;
use crate::attitude::rotation_vector_from_quat;
use crate::maneuver::segment::PulseAxis;

fn start(speed: f64, height: f64) -> StartState {
    StartState {
        pos_m: Vector3::new(0.0, 0.0, -height),
        vel_mps: Vector3::new(speed, 0.0, 0.0),
        yaw_rad: 0.0,
    }
}

fn multirotor_segments() -> Vec<Segment> {
    use Segment::*;
    vec![
        Hover { duration_s: 2.0 },
        Climb {
            height_m: 10.0,
            duration_s: 5.0,
        },
        YawTurn {
            angle_deg: 90.0,
            duration_s: 3.0,
        },
        YawTurn {
            angle_deg: -180.0,
            duration_s: 4.0,
        },
        Accelerate {
            speed_mps: 8.0,
            duration_s: 4.0,
            heading_deg: Some(30.0),
        },
        Straight {
            duration_s: Some(3.0),
            distance_m: None,
        },
        Turn {
            angle_deg: 90.0,
            rate_dps: Some(30.0),
            radius_m: None,
            bank_deg: None,
        },
        Straight {
            duration_s: None,
            distance_m: Some(20.0),
        },
        Turn {
            angle_deg: -180.0,
            rate_dps: None,
            radius_m: Some(10.0),
            bank_deg: None,
        },
        STurn {
            angle_deg: 30.0,
            count: 1,
            rate_dps: Some(40.0),
            radius_m: None,
            bank_deg: None,
        },
        FigureEight {
            rate_dps: None,
            radius_m: Some(15.0),
            bank_deg: None,
            gap_s: None,
        },
        AccelPulse {
            delta_speed_mps: 2.0,
            duration_s: 1.5,
            axis: PulseAxis::Forward,
        },
        AccelPulse {
            delta_speed_mps: -1.0,
            duration_s: 1.0,
            axis: PulseAxis::Down,
        },
        AccelPulse {
            delta_speed_mps: 1.5,
            duration_s: 1.0,
            axis: PulseAxis::Right,
        },
        RollDoublet {
            roll_deg: 15.0,
            duration_s: 1.0,
        },
        PitchDoublet {
            pitch_deg: 10.0,
            duration_s: 1.0,
        },
        YawTurn {
            angle_deg: 90.0,
            duration_s: 2.0,
        },
        Accelerate {
            speed_mps: 0.0,
            duration_s: 4.0,
            heading_deg: None,
        },
        Climb {
            height_m: -10.0,
            duration_s: 5.0,
        },
        Hover { duration_s: 2.0 },
    ]
}

fn fixedwing_segments() -> Vec<Segment> {
    use Segment::*;
    vec![
        Straight {
            duration_s: Some(5.0),
            distance_m: None,
        },
        Turn {
            angle_deg: 360.0,
            rate_dps: None,
            radius_m: None,
            bank_deg: Some(30.0),
        },
        Climb {
            height_m: 20.0,
            duration_s: 10.0,
        },
        STurn {
            angle_deg: 45.0,
            count: 2,
            rate_dps: Some(10.0),
            radius_m: None,
            bank_deg: None,
        },
        FigureEight {
            rate_dps: None,
            radius_m: Some(100.0),
            bank_deg: None,
            gap_s: Some(1.0),
        },
        RollDoublet {
            roll_deg: 20.0,
            duration_s: 2.0,
        },
        PitchDoublet {
            pitch_deg: 8.0,
            duration_s: 2.0,
        },
        AccelPulse {
            delta_speed_mps: 3.0,
            duration_s: 3.0,
            axis: PulseAxis::Forward,
        },
        Accelerate {
            speed_mps: 25.0,
            duration_s: 5.0,
            heading_deg: None,
        },
        Straight {
            duration_s: Some(5.0),
            distance_m: None,
        },
    ]
}

fn rover_segments() -> Vec<Segment> {
    use Segment::*;
    vec![
        Hover { duration_s: 1.0 },
        YawTurn {
            angle_deg: 90.0,
            duration_s: 3.0,
        },
        Accelerate {
            speed_mps: 5.0,
            duration_s: 4.0,
            heading_deg: None,
        },
        Turn {
            angle_deg: 90.0,
            rate_dps: None,
            radius_m: Some(10.0),
            bank_deg: None,
        },
        Straight {
            duration_s: Some(4.0),
            distance_m: None,
        },
        STurn {
            angle_deg: 60.0,
            count: 1,
            rate_dps: None,
            radius_m: Some(15.0),
            bank_deg: None,
        },
        FigureEight {
            rate_dps: None,
            radius_m: Some(10.0),
            bank_deg: None,
            gap_s: None,
        },
        AccelPulse {
            delta_speed_mps: 2.0,
            duration_s: 2.0,
            axis: PulseAxis::Forward,
        },
        Accelerate {
            speed_mps: 0.0,
            duration_s: 3.0,
            heading_deg: None,
        },
        Hover { duration_s: 1.0 },
    ]
}

fn all_cases() -> Vec<(&'static str, Trajectory)> {
    let build = |v, m, s, segs: &[Segment]| {
        Trajectory::build(v, m, s, segs, 1.0).expect("test trajectory builds")
    };
    vec![
        (
            "multirotor/course",
            build(
                VehicleKind::Multirotor,
                YawMode::Course,
                start(0.0, 0.0),
                &multirotor_segments(),
            ),
        ),
        (
            "multirotor/hold",
            build(
                VehicleKind::Multirotor,
                YawMode::Hold,
                start(0.0, 0.0),
                &multirotor_segments(),
            ),
        ),
        (
            "fixedwing",
            build(
                VehicleKind::Fixedwing,
                YawMode::Course,
                start(20.0, 100.0),
                &fixedwing_segments(),
            ),
        ),
        (
            "rover",
            build(
                VehicleKind::Rover,
                YawMode::Course,
                start(0.0, 0.0),
                &rover_segments(),
            ),
        ),
    ]
}

/// Largest finite-difference mismatches (vel, acc, jerk, body rate) of `traj`
/// over `times`.
/// (The five-point stencil `(8 D(h) − D(2h)) / 12h` with `D(h) = f(t+h) − f(t−h)`
/// has truncation error O(h⁴); for the attitude `D(h)` is the rotation vector
/// of `q(t−h)⁻¹ q(t+h)`, odd in `h`, so the same stencil applies.)
fn fd_errors(traj: &Trajectory, times: &[f64]) -> [f64; 4] {
    let h = FD_H;
    let five = |d1: Vector3<f64>, d2: Vector3<f64>| (8.0 * d1 - d2) / (12.0 * h);
    let mut e = [0.0f64; 4];
    for &t in times {
        let f = traj.flat(t);
        let k = traj.kinematics(t);
        let fm: Vec<Flat> = [-2.0, -1.0, 1.0, 2.0]
            .iter()
            .map(|s| traj.flat(t + s * h))
            .collect();
        let qm: Vec<_> = [-2.0, -1.0, 1.0, 2.0]
            .iter()
            .map(|s| traj.kinematics(t + s * h).q_lb)
            .collect();
        let d =
            |g: &dyn Fn(&Flat) -> Vector3<f64>| five(g(&fm[2]) - g(&fm[1]), g(&fm[3]) - g(&fm[0]));
        e[0] = e[0].max((d(&|x| x.pos_m) - f.vel_mps).norm());
        e[1] = e[1].max((d(&|x| x.vel_mps) - f.acc_mps2).norm());
        e[2] = e[2].max((d(&|x| x.acc_mps2) - f.jerk_mps3).norm());
        let w_fd = five(
            rotation_vector_from_quat(&(qm[1].inverse() * qm[2])),
            rotation_vector_from_quat(&(qm[0].inverse() * qm[3])),
        );
        e[3] = e[3].max((w_fd - k.omega_lb_b_radps).norm());
    }
    e
}

/// Finite-difference step, s.
const FD_H: f64 = 1e-4;
/// Distance from a breakpoint at which the stencil (±2h) just fits, s.
const NEAR: f64 = 2.5 * FD_H;

#[test]
fn given_every_segment_and_maneuver_when_differentiated_numerically_then_derivatives_are_exact() {
    for (name, traj) in all_cases() {
        let bps = traj.breakpoints();
        // A grid that keeps the stencil off the breakpoints (C³, not C⁴, there)…
        let mut times: Vec<f64> = (0..)
            .map(|i| i as f64 * 0.013)
            .take_while(|&t| t < traj.duration_s())
            .filter(|t| bps.iter().all(|b| (b - t).abs() > NEAR))
            .collect();
        // Just inside every breakpoint too (the FD stencil must not straddle it).
        for b in traj.breakpoints() {
            times.extend([b - NEAR, b + NEAR]);
        }
        let e = fd_errors(&traj, &times);
        println!(
            "{name}: {:.0} s, {} breakpoints; max |FD − analytic|: vel {:.2e} m/s, acc {:.2e} m/s², jerk {:.2e} m/s³, body rate {:.2e} rad/s",
            traj.duration_s(),
            traj.breakpoints().len(),
            e[0], e[1], e[2], e[3]
        );
        assert!(e.iter().all(|&x| x < 1e-6), "{name}: {e:?}");
    }
}

#[test]
fn given_every_boundary_when_crossed_then_acceleration_and_body_rate_do_not_jump() {
    let eps = 1e-9;
    for (name, traj) in all_cases() {
        let (mut ja, mut jw, mut jp) = (0.0f64, 0.0f64, 0.0f64);
        for b in traj.breakpoints() {
            let (k0, k1) = (traj.kinematics(b - eps), traj.kinematics(b + eps));
            jp = jp.max((k1.pos_l_m - k0.pos_l_m).norm());
            ja = ja.max((k1.acc_l_mps2 - k0.acc_l_mps2).norm());
            jw = jw.max((k1.omega_lb_b_radps - k0.omega_lb_b_radps).norm());
        }
        println!("{name}: largest jump across a boundary: position {jp:.2e} m, acceleration {ja:.2e} m/s², body rate {jw:.2e} rad/s");
        assert!(
            ja < 1e-6 && jw < 1e-6 && jp < 1e-6,
            "{name}: {ja} {jw} {jp}"
        );
    }
}

#[test]
fn given_maneuvers_when_flown_then_velocity_is_restored_and_amplitudes_are_as_asked() {
    use Segment::*;
    // Roll doublet of 15° from hover: peak roll ≈ 15°.
    let segs = [
        Hover { duration_s: 3.0 },
        RollDoublet {
            roll_deg: 15.0,
            duration_s: 2.0,
        },
        Hover { duration_s: 3.0 },
    ];
    let t = Trajectory::build(
        VehicleKind::Multirotor,
        YawMode::Course,
        start(0.0, 10.0),
        &segs,
        1.0,
    )
    .expect("builds");
    let peak = (0..800)
        .map(|i| {
            let (r, _, _) = crate::attitude::euler_from_quat(&t.kinematics(i as f64 * 0.01).q_lb);
            r.abs()
        })
        .fold(0.0, f64::max);
    println!("roll doublet 15°: peak roll {:.2}°", peak.to_degrees());
    assert!((peak.to_degrees() - 15.0).abs() < 1.0);
    assert!(t.flat(7.5).vel_mps.norm() < 1e-12);
    // Yaw turn of 180° ends 180° away.
    let segs = [
        Hover { duration_s: 2.0 },
        YawTurn {
            angle_deg: 180.0,
            duration_s: 4.0,
        },
        Hover { duration_s: 2.0 },
    ];
    let t = Trajectory::build(
        VehicleKind::Multirotor,
        YawMode::Hold,
        start(0.0, 10.0),
        &segs,
        1.0,
    )
    .expect("builds");
    assert!((t.flat(8.0).yaw_rad - std::f64::consts::PI).abs() < 1e-12);
}

#[test]
fn given_impossible_segments_when_built_then_errors_name_the_segment() {
    use Segment::*;
    let cases: Vec<(VehicleKind, StartState, Vec<Segment>, &str)> = vec![
        (
            VehicleKind::Multirotor,
            start(0.0, 0.0),
            vec![
                Hover { duration_s: 1.0 },
                Turn {
                    angle_deg: 90.0,
                    rate_dps: Some(10.0),
                    radius_m: None,
                    bank_deg: None,
                },
            ],
            "segment 1 (turn)",
        ),
        (
            VehicleKind::Multirotor,
            start(0.0, 0.0),
            vec![Hover { duration_s: -1.0 }],
            "duration_s = -1",
        ),
        (
            VehicleKind::Fixedwing,
            start(20.0, 100.0),
            vec![Hover { duration_s: 1.0 }],
            "not possible for a fixedwing",
        ),
        (
            VehicleKind::Fixedwing,
            start(20.0, 100.0),
            vec![Accelerate {
                speed_mps: 0.0,
                duration_s: 5.0,
                heading_deg: None,
            }],
            "at least 1 m/s",
        ),
        (
            VehicleKind::Multirotor,
            start(0.0, 0.0),
            vec![Turn {
                angle_deg: 90.0,
                rate_dps: Some(10.0),
                radius_m: Some(3.0),
                bank_deg: None,
            }],
            "only one",
        ),
        (
            VehicleKind::Rover,
            start(0.0, 0.0),
            vec![Climb {
                height_m: 3.0,
                duration_s: 2.0,
            }],
            "cannot climb",
        ),
        (
            VehicleKind::Fixedwing,
            start(20.0, 100.0),
            vec![FigureEight {
                rate_dps: Some(15.0),
                radius_m: None,
                bank_deg: None,
                gap_s: Some(-1.0),
            }],
            "gap_s = -1",
        ),
        (VehicleKind::Multirotor, start(0.0, 0.0), vec![], "empty"),
        (
            VehicleKind::Multirotor,
            start(0.0, 200.0),
            vec![
                Hover { duration_s: 1.0 },
                Climb {
                    height_m: -100.0,
                    duration_s: 2.0,
                },
            ],
            "segment 1",
        ),
        (
            VehicleKind::Multirotor,
            start(0.0, 0.0),
            vec![
                Hover { duration_s: 1.0 },
                YawTurn {
                    angle_deg: f64::NAN,
                    duration_s: 2.0,
                },
            ],
            "not a finite number",
        ),
    ];
    for (v, s, segs, want) in cases {
        let e = Trajectory::build(v, YawMode::Course, s, &segs, 1.0).expect_err("must fail");
        println!("{e}");
        assert!(e.to_string().contains(want), "{e} does not contain {want}");
    }
}

#[test]
fn given_a_running_plan_when_a_maneuver_is_inserted_then_the_past_is_unchanged_and_the_rest_follows(
) {
    for (name, traj) in all_cases() {
        if name == "multirotor/hold" {
            continue;
        }
        let maneuver = match traj.vehicle() {
            VehicleKind::Rover => Segment::AccelPulse {
                delta_speed_mps: 1.0,
                duration_s: 1.0,
                axis: PulseAxis::Forward,
            },
            _ => Segment::STurn {
                angle_deg: 20.0,
                count: 1,
                rate_dps: Some(20.0),
                radius_m: None,
                bank_deg: None,
            },
        };
        let mut changed = traj.clone();
        let t_req = 0.5 * traj.duration_s();
        // The multirotor is mid-way in a turn or moving; the rover too.
        let t_ins = match changed.insert_after(t_req, std::slice::from_ref(&maneuver)) {
            Ok(t) => t,
            Err(TrajectoryError::Segment { .. }) => continue,
            Err(e) => panic!("{name}: {e}"),
        };
        assert!(t_ins >= t_req + 1.0 - 1e-12, "{name}: {t_ins}");
        let dt = changed.duration_s() - traj.duration_s();
        assert!(dt > 0.0);
        let mut t = 0.0;
        while t < t_req {
            assert_eq!(traj.kinematics(t), changed.kinematics(t), "{name} at {t}");
            t += 0.01;
        }
        // After the insertion the old plan continues, shifted by dt.
        let end_old = traj.flat(traj.duration_s() - 0.5);
        let end_new = changed.flat(changed.duration_s() - 0.5);
        assert!((end_old.vel_mps - end_new.vel_mps).norm() < 1e-9, "{name}");
        let e = fd_errors(
            &changed,
            &changed
                .breakpoints()
                .iter()
                .flat_map(|b| [b - NEAR, b + NEAR])
                .collect::<Vec<_>>(),
        );
        assert!(e.iter().all(|&x| x < 1e-6), "{name}: {e:?}");
        println!("{name}: inserted at {t_ins:.2} s (asked {t_req:.2} s), plan longer by {dt:.2} s");
    }
    // A velocity-changing segment is refused and leaves the plan as it was.
    let (_, traj) = &all_cases()[0];
    let mut t2 = traj.clone();
    let e = t2.insert_after(
        10.0,
        &[Segment::Accelerate {
            speed_mps: 3.0,
            duration_s: 2.0,
            heading_deg: None,
        }],
    );
    assert!(
        matches!(e, Err(TrajectoryError::ChangesVelocity { .. })),
        "{e:?}"
    );
    assert_eq!(&t2, traj);
}

#[test]
fn given_a_very_long_segment_when_built_then_the_check_stays_fast() {
    let t0 = std::time::Instant::now();
    let t = Trajectory::build(
        VehicleKind::Multirotor,
        YawMode::Course,
        start(0.0, 0.0),
        &[
            Segment::Hover { duration_s: 1e6 },
            Segment::Climb {
                height_m: 5.0,
                duration_s: 1e5,
            },
        ],
        1.0,
    )
    .expect("builds");
    assert!(t.duration_s() > 1e6);
    assert!(t0.elapsed().as_secs_f64() < 1.0);
}
