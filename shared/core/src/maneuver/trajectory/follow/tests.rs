use super::*;

fn peak(f: impl Fn(f64) -> f64) -> f64 {
    (0..200_000)
        .map(|i| f(i as f64 * 1e-4).abs())
        .fold(0.0, f64::max)
}

#[test]
fn given_the_unit_responses_when_sampled_then_their_peaks_are_the_constants() {
    let e = |x: f64| (-x).exp();
    let pos_accel = peak(|x| (x.powi(3) / 6.0 - x * x / 2.0) * e(x));
    let pos_speed = peak(|x| x.powi(3) / 6.0 * e(x));
    let vel_accel = peak(|x| (0.5 * x.powi(3) - 2.0 * x * x) * e(x));
    let velmode = peak(|x| 0.5 * x * x * e(x));
    for (got, want) in [
        (pos_accel, RESPONSE.pos_accel),
        (pos_speed, RESPONSE.pos_speed),
        (vel_accel, RESPONSE.vel_accel),
        (velmode, RESPONSE.velmode_accel),
    ] {
        assert!((got - want).abs() < 2e-4, "{got} vs {want}");
    }
}

use crate::maneuver::segment::Segment;
use crate::maneuver::StartState;

fn hovering(height_m: f64) -> Trajectory {
    Trajectory::build(
        VehicleKind::Multirotor,
        YawMode::Course,
        StartState {
            pos_m: Vector3::new(0.0, 0.0, -height_m),
            vel_mps: Vector3::zeros(),
            yaw_rad: 0.3,
        },
        &[Segment::Hover { duration_s: 600.0 }],
        1.0,
    )
    .expect("hover builds")
}

fn cruising() -> Trajectory {
    Trajectory::build(
        VehicleKind::Fixedwing,
        YawMode::Course,
        StartState {
            pos_m: Vector3::new(0.0, 0.0, -100.0),
            vel_mps: Vector3::new(0.0, 20.0, 0.0),
            yaw_rad: std::f64::consts::FRAC_PI_2,
        },
        &[
            Segment::Straight {
                duration_s: Some(10.0),
                distance_m: None,
            },
            Segment::Turn {
                angle_deg: 90.0,
                rate_dps: Some(6.0),
                radius_m: None,
                bank_deg: None,
            },
            Segment::Straight {
                duration_s: Some(600.0),
                distance_m: None,
            },
        ],
        5.0,
    )
    .expect("cruise builds")
}

fn velocity(t_ref_s: f64, v: [f64; 3]) -> FollowTarget {
    FollowTarget {
        t_ref_s,
        vel_mps: v.map(Some),
        ..FollowTarget::default()
    }
}

fn position(t_ref_s: f64, p: [f64; 3]) -> FollowTarget {
    FollowTarget {
        t_ref_s,
        pos_m: p.map(Some),
        ..FollowTarget::default()
    }
}

/// Point, velocity and acceleration of a circle of radius `r` about
/// `(cn, ce)` at height `h`, flown clockwise at `speed` from angle 0 at t0.
fn circle(t: f64, t0: f64, r: f64, speed: f64, c: (f64, f64), h: f64) -> FollowTarget {
    let w = speed / r;
    let th = w * (t - t0);
    let (s, co) = th.sin_cos();
    FollowTarget {
        t_ref_s: t,
        pos_m: [Some(c.0 + r * co), Some(c.1 + r * s), Some(-h)],
        vel_mps: [Some(-speed * s), Some(speed * co), Some(0.0)],
        acc_mps2: [Some(-speed * w * co), Some(-speed * w * s), Some(0.0)],
        jerk_mps3: [
            Some(speed * w * w * s),
            Some(-speed * w * w * co),
            Some(0.0),
        ],
        yaw: YawTarget::Auto,
    }
}

fn flat_diff(a: &Flat, b: &Flat) -> [f64; 6] {
    [
        (a.pos_m - b.pos_m).norm(),
        (a.vel_mps - b.vel_mps).norm(),
        (a.acc_mps2 - b.acc_mps2).norm(),
        (a.jerk_mps3 - b.jerk_mps3).norm(),
        (a.yaw_rad - b.yaw_rad).abs(),
        (a.yaw_rate_radps - b.yaw_rate_radps).abs(),
    ]
}

#[test]
fn given_replans_when_crossed_then_the_motion_is_c3_and_the_past_is_unchanged() {
    // GIVEN a hover and its motion before t = 5 s
    let mut traj = hovering(10.0);
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    let before: Vec<Flat> = (0..500).map(|i| traj.flat(i as f64 * 0.01)).collect();
    // WHEN it is re-planned toward a velocity, then a circle, then a position
    let plans = [
        (5.0, velocity(5.0, [3.0, -1.0, -0.5])),
        (5.1, circle(5.1, 5.1, 20.0, 4.0, (0.0, -20.0), 12.0)),
        (5.35, position(5.35, [10.0, 5.0, -8.0])),
        (
            7.0,
            FollowTarget {
                yaw: YawTarget::Angle {
                    yaw_rad: 2.0,
                    rate_radps: 0.1,
                },
                ..position(7.0, [10.0, 5.0, -8.0])
            },
        ),
    ];
    for (t, target) in plans {
        let f = traj.follow_from(t, &target, &lim, 5.0).expect("follows");
        assert_eq!(f.t_start_s, t);
    }
    // THEN nothing before 5 s changed, bit for bit
    for (i, b) in before.iter().enumerate() {
        assert_eq!(traj.flat(i as f64 * 0.01), *b, "t = {}", i as f64 * 0.01);
    }
    // AND position, velocity, acceleration, jerk, yaw and yaw rate are
    // continuous across every re-plan
    assert_eq!(traj.follow_piece_count(), 4);
    for (t, _) in plans {
        let d = flat_diff(&traj.flat(t - 1e-9), &traj.flat(t + 1e-9));
        assert!(d.iter().all(|x| *x < 1e-6), "at {t}: {d:?}");
    }
}

#[test]
fn given_a_following_piece_when_differentiated_numerically_then_derivatives_are_exact() {
    let mut traj = hovering(10.0);
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    let target = FollowTarget {
        yaw: YawTarget::Angle {
            yaw_rad: -1.0,
            rate_radps: 0.2,
        },
        ..circle(2.0, 2.0, 15.0, 5.0, (-15.0, 0.0), 15.0)
    };
    traj.follow_from(2.0, &target, &lim, 30.0).expect("follows");
    let h = 1e-4;
    let mut worst = [0.0f64; 4];
    for i in 0..200 {
        let t = 2.01 + i as f64 * 0.1;
        let d = |f: &dyn Fn(f64) -> Vector3<f64>| {
            (f(t - 2.0 * h) - f(t - h) * 8.0 + f(t + h) * 8.0 - f(t + 2.0 * h)) / (12.0 * h)
        };
        let x = traj.flat(t);
        worst[0] = worst[0].max((d(&|s| traj.flat(s).pos_m) - x.vel_mps).norm());
        worst[1] = worst[1].max((d(&|s| traj.flat(s).vel_mps) - x.acc_mps2).norm());
        worst[2] = worst[2].max((d(&|s| traj.flat(s).acc_mps2) - x.jerk_mps3).norm());
        let yaw = |s: f64| Vector3::new(traj.flat(s).yaw_rad, 0.0, 0.0);
        worst[3] = worst[3].max((d(&yaw).x - x.yaw_rate_radps).abs());
    }
    assert!(worst.iter().all(|w| *w < 1e-7), "{worst:?}");
}

/// Re-plans `traj` toward `target(t)` every `period_s` from `t0` to `t1`;
/// returns the largest |acceleration| and speed flown (sampled at 50 Hz).
fn stream(
    traj: &mut Trajectory,
    lim: &FollowLimits,
    t0: f64,
    t1: f64,
    period_s: f64,
    target: impl Fn(f64) -> FollowTarget,
) -> (f64, f64) {
    let n = ((t1 - t0) / period_s).round() as usize;
    let (mut a_max, mut v_max) = (0.0f64, 0.0f64);
    for k in 0..n {
        let t = t0 + k as f64 * period_s;
        traj.follow_from(t, &target(t), lim, 3.0)
            .unwrap_or_else(|e| panic!("at {t}: {e}"));
        for j in 0..50 {
            let f = traj.flat(t + period_s * j as f64 / 50.0);
            a_max = a_max.max(f.acc_mps2.norm());
            v_max = v_max.max(f.vel_mps.norm());
        }
    }
    (a_max, v_max)
}

#[test]
fn given_a_velocity_step_when_followed_then_the_acceleration_stays_bounded() {
    // GIVEN a hover, WHEN 10 m/s north is commanded at 10 Hz for 20 s
    let mut traj = hovering(10.0);
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    let (a_max, v_max) = stream(&mut traj, &lim, 1.0, 21.0, 0.1, |t| {
        velocity(t, [10.0, 0.0, 0.0])
    });
    // THEN the vehicle reaches it without exceeding the error budget
    let v = traj.flat(21.0).vel_mps;
    println!("velocity step: a_max {a_max:.3} m/s², v_max {v_max:.3} m/s, v(21 s) {v:.4?}");
    assert!((v - Vector3::new(10.0, 0.0, 0.0)).norm() < 0.01, "{v:?}");
    assert!(a_max <= lim.err_accel_mps2 * 1.25, "{a_max}");
    assert!(
        v_max < 10.0 + 1e-6,
        "velocity law has no overshoot: {v_max}"
    );
}

#[test]
fn given_a_far_position_when_followed_then_speed_and_acceleration_stay_within_limits() {
    // GIVEN a hover, WHEN a point 400 m away is commanded at 10 Hz
    let mut traj = hovering(10.0);
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    let (a_max, v_max) = stream(&mut traj, &lim, 1.0, 121.0, 0.1, |t| {
        position(t, [300.0, -264.6, -30.0])
    });
    let p = traj.flat(121.0).pos_m;
    println!("far point: a_max {a_max:.3} m/s², v_max {v_max:.3} m/s, p(121 s) {p:.3?}");
    // THEN it gets there, at most at the speed limit and the budget
    assert!(
        (p - Vector3::new(300.0, -264.6, -30.0)).norm() < 0.5,
        "{p:?}"
    );
    assert!(v_max <= lim.max_speed_mps + 1e-6, "{v_max}");
    assert!(a_max <= lim.err_accel_mps2 * 1.25, "{a_max}");
}

#[test]
fn given_a_circle_stream_when_followed_then_the_truth_stays_on_it() {
    // GIVEN a hover at 10 m on the circle's start point, WHEN a 5 m/s circle
    // of 25 m radius is streamed at 10 Hz with position, velocity and
    // acceleration (and, second run, jerk estimated by the caller)
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    for with_jerk in [false, true] {
        let mut traj = hovering(10.0);
        let c = |t: f64| {
            let mut s = circle(t, 2.0, 25.0, 5.0, (-25.0, 0.0), 10.0);
            if !with_jerk {
                s.jerk_mps3 = [None; 3];
            }
            s
        };
        stream(&mut traj, &lim, 2.0, 62.0, 0.1, c);
        let err = |t: f64| {
            let s = c(t);
            let want = Vector3::from_fn(|k, _| s.pos_m[k].unwrap_or(0.0));
            (traj.flat(t).pos_m - want).norm()
        };
        let at: Vec<String> = [3.0, 5.0, 8.0, 10.0, 15.0]
            .iter()
            .map(|&t| format!("{t} s {:.3} m", err(t)))
            .collect();
        let worst = (0..4000)
            .map(|i| err(22.0 + i as f64 * 0.01))
            .fold(0.0, f64::max);
        println!(
            "circle (jerk feed-forward {with_jerk}): {}; worst after 20 s {worst:.4} m",
            at.join(", ")
        );
        // THEN after the entry transient the truth stays on it: within the
        // 4 j / ω³ = 0.1 m lag without jerk, within 1 cm with it
        assert!(worst < if with_jerk { 0.01 } else { 0.15 }, "{worst}");
    }
    assert_eq!(std::mem::size_of::<TrackPiece>(), 248);
}

#[test]
fn given_a_fixedwing_when_asked_below_its_minimum_speed_then_it_is_refused_and_unchanged() {
    let mut traj = cruising();
    let lim = FollowLimits::for_vehicle(VehicleKind::Fixedwing);
    let before = traj.clone();
    let err = traj.follow_from(3.0, &velocity(3.0, [0.0, 5.0, 0.0]), &lim, 3.0);
    assert!(
        matches!(err, Err(TrajectoryError::BelowMinSpeed { speed_mps, .. }) if (speed_mps - 5.0).abs() < 1e-9),
        "{err:?}"
    );
    assert_eq!(traj, before);
    let err = traj.follow_from(3.0, &velocity(3.0, [0.0, f64::NAN, 0.0]), &lim, 3.0);
    assert!(
        matches!(err, Err(TrajectoryError::NonFinite { what: "velocity" })),
        "{err:?}"
    );
    assert_eq!(traj, before);
}

#[test]
fn given_a_fixedwing_when_sent_behind_itself_or_held_then_it_turns_and_keeps_flying() {
    // GIVEN a fixed-wing cruising east at 20 m/s, WHEN a point 300 m behind
    // it is commanded (re-planned at 10 Hz as a flight stack's loop would)
    let mut traj = cruising();
    let lim = FollowLimits::for_vehicle(VehicleKind::Fixedwing);
    let behind = [0.0, -300.0, -120.0];
    let mut v_min = f64::INFINITY;
    for k in 0..300 {
        let t = 5.0 + k as f64 * 0.1;
        traj.follow_from(t, &position(t, behind), &lim, 3.0)
            .unwrap_or_else(|e| panic!("at {t}: {e}"));
        v_min = v_min.min(traj.flat(t).vel_mps.norm());
    }
    // THEN it turned back toward it without slowing below its minimum
    let f = traj.flat(35.0);
    println!(
        "fixed-wing turn-back: v_min {v_min:.2} m/s, v(35 s) {:.2?}",
        f.vel_mps
    );
    assert!(v_min > lim.min_speed_mps, "{v_min}");
    assert!(f.vel_mps.y < -15.0, "flies west now: {:?}", f.vel_mps);
    // WHEN it is held THEN it flies straight and level at its speed
    let t = 35.0;
    let hold = FollowTarget::hold(VehicleKind::Fixedwing, t, &traj.flat(t));
    traj.follow_from(t, &hold, &lim, 600.0).expect("holds");
    let (a, b) = (traj.flat(t), traj.flat(t + 60.0));
    assert!((b.vel_mps.norm() - a.vel_mps.norm()).abs() < 0.5);
    assert!(
        b.vel_mps.z.abs() < 1e-3 && b.acc_mps2.norm() < 1e-3,
        "{b:?}"
    );
}

#[test]
fn given_a_multirotor_hold_when_flown_then_it_stops() {
    let mut traj = hovering(10.0);
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    traj.follow_from(1.0, &velocity(1.0, [8.0, 6.0, 0.0]), &lim, 3.0)
        .expect("follows");
    let t = 15.0;
    let hold = FollowTarget::hold(VehicleKind::Multirotor, t, &traj.flat(t));
    traj.follow_from(t, &hold, &lim, 3.0).expect("holds");
    let end = traj.flat(t + 20.0);
    assert!(end.vel_mps.norm() < 1e-3, "{:?}", end.vel_mps);
    // Insertion into a plan that is no longer flown is refused.
    let err = traj.insert_after(
        40.0,
        &[Segment::RollDoublet {
            roll_deg: 10.0,
            duration_s: 2.0,
        }],
    );
    assert!(matches!(err, Err(TrajectoryError::Following { since_s }) if since_s == 1.0));
}

#[test]
fn given_an_hour_of_10_hz_setpoints_when_followed_then_memory_is_one_piece_each() {
    // GIVEN a hover, WHEN a 25 m circle is streamed at 10 Hz for an hour
    let mut traj = Trajectory::build(
        VehicleKind::Multirotor,
        YawMode::Course,
        StartState {
            pos_m: Vector3::new(0.0, 0.0, -10.0),
            vel_mps: Vector3::zeros(),
            yaw_rad: 0.0,
        },
        &[Segment::Hover { duration_s: 3700.0 }],
        1.0,
    )
    .expect("hover builds");
    let lim = FollowLimits::for_vehicle(VehicleKind::Multirotor);
    let c = |t: f64| circle(t, 2.0, 25.0, 5.0, (-25.0, 0.0), 10.0);
    let start = std::time::Instant::now();
    for k in 0..36_000 {
        let t = 2.0 + k as f64 * 0.1;
        traj.follow_from(t, &c(t), &lim, 0.7)
            .unwrap_or_else(|e| panic!("at {t}: {e}"));
    }
    let bytes = traj.follow_piece_count() * std::mem::size_of::<TrackPiece>();
    let end = traj.flat(3601.95).pos_m;
    let want = Vector3::from_fn(|k, _| c(3601.95).pos_m[k].unwrap_or(0.0));
    println!(
        "an hour at 10 Hz: {} pieces, {:.1} MB, {:.2} s to plan, error at the end {:.4} m",
        traj.follow_piece_count(),
        bytes as f64 / 1e6,
        start.elapsed().as_secs_f64(),
        (end - want).norm()
    );
    // THEN one piece per setpoint, ≈ 9 MB, still on the circle
    assert_eq!(traj.follow_piece_count(), 36_000);
    assert!(bytes < 9_000_000);
    assert!((end - want).norm() < 0.01);
}
