//! GIVEN a vehicle that has flown straight for a minute (heading unobservable,
//! its 1σ grown) with a consumer IMU and 5 Hz GPS
//! WHEN the planner predicts the manoeuvre library's candidates by covariance
//! analysis alone
//! THEN straight flight teaches the heading nothing and a coordinated turn
//! most of it, AND the turn's predicted heading variance matches what the
//! filter reaches when the vehicle then really flies it (noisy sensors,
//! real measurements) within 30 % (prints 1.57° predicted, 1.43° reached),
//! AND the envelope limits decide which candidates may be chosen.

mod common;

use common::noisy_fix;
use mavins_core::estimator::layout::Block;
use mavins_core::estimator::planning::{
    choose, flagged_states, predict_along, start_state, state_name, GpsGeometry, PlanError,
};
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::imu_error::{white_noise_sample, ImuErrorModel};
use mavins_core::kinematics::TruthModel;
use mavins_core::maneuver::{
    catalogue, CatalogueParams, EnvelopeLimits, Segment, StartState, Trajectory, VehicleKind,
    YawMode,
};
use mavins_core::sample::{GpsFixType, GpsSample};
use mavins_core::strapdown::NavState;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const TURN_AT_S: f64 = 60.0;
/// Turn rate, °/s (0.15 rad/s).
const RATE_DPS: f64 = 8.594;

/// A fixed-wing east at 12 m/s; at `TURN_AT_S` a coordinated 180° turn to
/// the right at `RATE_DPS` — the manoeuvre library's, as the simulator
/// flies it.
fn straight_then_turn() -> Trajectory {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(0.0, 12.0, 0.0),
        yaw_rad: std::f64::consts::FRAC_PI_2,
    };
    let segments = [
        Segment::Straight {
            duration_s: Some(TURN_AT_S),
            distance_m: None,
        },
        Segment::Turn {
            angle_deg: 180.0,
            rate_dps: Some(RATE_DPS),
            radius_m: None,
            bank_deg: None,
        },
        Segment::Straight {
            duration_s: Some(60.0),
            distance_m: None,
        },
    ];
    Trajectory::build(
        VehicleKind::Fixedwing,
        YawMode::Course,
        start,
        &segments,
        0.5,
    )
    .expect("flyable")
}

#[test]
fn a_turn_is_predicted_to_teach_heading_and_does() {
    let truth = TruthModel::new(
        straight_then_turn(),
        Geodetic::from_degrees(47.0, 8.0, 400.0),
        true,
    );
    let frame = LocalNed::new(truth.at(0.0).position);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut model = ImuErrorModel::default();
    model.gyro.calibration.bias = Vector3::new(0.05, -0.04, 0.03).map(f64::to_radians);
    model.accel.calibration.bias = Vector3::new(0.05, -0.03, 0.08);
    model.gyro.noise.white_noise_density = Vector3::repeat(2.8e-3f64.to_radians());
    model.accel.noise.white_noise_density = Vector3::repeat(70e-6 * 9.81);
    let mut est = Estimator::new(EstimatorConfig::default());
    let dt_us = 5_000u64;
    let tr0 = truth.at(1.0);
    let mut predicted = None;
    let heading_var = |e: &Estimator| e.covariance().map_or(f64::NAN, |p| p[(2, 2)]);
    let mut at_turn = f64::NAN;
    let mut actual = f64::NAN;
    // Plan where the truth's turn begins to roll in (its blend's start).
    let plan_us = ((TURN_AT_S - 0.5) * 1e6) as u64;
    let mut reach_us = u64::MAX;
    for k in 200..((TURN_AT_S + 30.0) * 200.0) as u64 {
        let t = k * dt_us;
        if k == 200 {
            est.initialise(
                NavState {
                    t_us: t,
                    position: tr0.position,
                    vel_ned_mps: tr0.vel_ned_mps,
                    q_nb: tr0.q_nb,
                },
                Vector3::new(1.0, 1.0, 3.0).map(f64::to_radians),
                0.2,
                1.0,
            );
        }
        let ideal = truth.imu_sample(t);
        let gn = white_noise_sample(&model.gyro.noise, dt_us as f64 * 1e-6, &mut rng);
        let an = white_noise_sample(&model.accel.noise, dt_us as f64 * 1e-6, &mut rng);
        let _ = est.push_imu(&model.apply(&ideal, &Default::default(), &gn, &an));
        if t % 200_000 == 0 {
            let tp = truth.at((t - 100_000) as f64 * 1e-6);
            let mut nn = || -> f64 {
                rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng)
            };
            let _ = est.push_gps(&noisy_fix(
                &frame,
                t,
                &tp.position,
                tp.vel_ned_mps,
                Vector3::zeros(),
                &mut nn,
            ));
        }
        if t == plan_us {
            // Plan from the estimator's own state: no truth.
            let gps = GpsGeometry {
                rate_hz: 5.0,
                h_acc_m: 0.5,
                v_acc_m: 0.8,
                s_acc_mps: 0.1,
            };
            let start = start_state(&est).expect("navigating");
            let params = CatalogueParams {
                turn_rate_dps: RATE_DPS,
                ..CatalogueParams::default()
            };
            let cands = catalogue(VehicleKind::Fixedwing, start, &params);
            assert_eq!(cands[0].name, "straight on");
            let turn_at = cands
                .iter()
                .position(|c| c.name == "right turn 180 deg")
                .expect("a right turn in the catalogue");
            let straight =
                predict_along(&est, &cands[0].trajectory, 20.0, 200.0, gps).expect("predicts");
            let turn_c = &cands[turn_at];
            let turn = predict_along(&est, &turn_c.trajectory, turn_c.duration_s, 200.0, gps)
                .expect("predicts");
            reach_us = plan_us + (turn_c.duration_s * 1e6) as u64;
            at_turn = heading_var(&est);
            // The monitor flags the heading after a minute of straight
            // flight, and the planner picks a manoeuvre that teaches it.
            // (The heading's ratio over the window is ≈ 0.35 here — the
            // fusions shave a little off a 15° variance through
            // second-order terms — but its 1σ is far above the 3° of an
            // aligned heading, and that flags it.)
            let flagged = flagged_states(&est, 0.4);
            let now = (plan_us as f64 * 1e-6, plan_us);
            println!(
                "heading variance ratio over the window at {:.1} s: {:.3}",
                now.0,
                est.observability().variance_ratio(2, now.1)
            );
            assert!(flagged.contains(&2), "heading not flagged: {flagged:?}");
            let limits = EnvelopeLimits::default();
            let choice = choose(&est, &cands, &flagged, &limits, 200.0, gps).expect("chooses");
            println!("planner: {}", choice.explanation);
            for (c, (g, r)) in cands
                .iter()
                .zip(choice.gain_nats.iter().zip(&choice.refused))
            {
                println!(
                    "  {:<22} {:>5.1} s  {:>7.3} nats/s  {}",
                    c.name,
                    c.duration_s,
                    g / c.duration_s,
                    r.as_deref().unwrap_or("")
                );
            }
            assert_ne!(choice.index, 0, "carrying on teaches nothing");
            assert!(
                choice.explanation.contains("heading σ"),
                "{}",
                choice.explanation
            );
            // A 180° turn reverses the course: 340 m from the straight
            // continuation at its end, past the default 300 m.
            assert!(choice.refused[turn_at]
                .as_deref()
                .unwrap_or("")
                .contains("deviates"));
            assert!(choice.refused[0].is_none());
            // The figure-eight ends back on the course: its deviation is
            // from the mission line (2 radii), inside the default 300 m,
            // so it is predicted, not refused.
            let eight_at = cands
                .iter()
                .position(|c| c.name.starts_with("figure eight"))
                .expect("an eight in the catalogue");
            assert!(
                choice.refused[eight_at].is_none(),
                "{:?}",
                choice.refused[eight_at]
            );
            // A tight limit on the horizontal deviation leaves the carry-on
            // and what stays on the mission line (the vertical manoeuvres
            // and the speed pulse: how far along the line it gets is not a
            // deviation), and says why the rest were refused.
            let tight = EnvelopeLimits {
                max_deviation_m: 1.0,
                ..limits
            };
            let only = choose(&est, &cands, &flagged, &tight, 200.0, gps).expect("chooses");
            println!("within 1 m of the mission: {}", only.explanation);
            assert!(cands[only.index].envelope.deviation_max_m <= 1.0);
            let on_the_line = ["climb", "pitch", "speed pulse"];
            assert!(
                on_the_line
                    .iter()
                    .any(|p| cands[only.index].name.starts_with(p)),
                "{}",
                cands[only.index].name
            );
            for (c, why) in cands.iter().zip(&only.refused) {
                if c.name.contains("turn") || c.name.starts_with("figure eight") {
                    let why = why.as_deref().unwrap_or("");
                    assert!(why.contains("deviates"), "{}: {why}", c.name);
                }
            }
            predicted = Some((straight, turn));
        }
        if t <= reach_us {
            actual = heading_var(&est);
        }
    }
    let (straight, turn) = predicted.expect("planned at the turn");
    let (rs, rt) = (straight.variance_ratio(2), turn.variance_ratio(2));
    let pred = turn.p_after[(2, 2)];
    println!(
        "heading 1σ at the turn {:.2}°; predicted after 20 s straight {:.2}° (ratio {rs:.3}), after the turn {:.2}° (ratio {rt:.3}); reached flying the turn {:.2}°",
        at_turn.sqrt().to_degrees(),
        straight.p_after[(2, 2)].sqrt().to_degrees(),
        pred.sqrt().to_degrees(),
        actual.sqrt().to_degrees()
    );
    // Straight flight leaves most of the heading variance (σ 18.7° → 16.1°:
    // ratio 0.74; it grew to 1.5 before the attitude reset's Jacobian was
    // corrected on 2026-12-17 — the heading now keeps its correlation with
    // the tilt and accelerometer bias that straight flight does teach); the
    // turn takes it to 1.5°, a hundred times less.
    assert!(
        rs > 0.5,
        "straight flight should teach heading little: {rs}"
    );
    assert!(rt < 0.5, "a turn should teach heading: {rt}");
    assert!(
        rt < 0.02 * rs,
        "the turn teaches heading far more: {rt} vs {rs}"
    );
    assert!(
        (pred / actual - 1.0).abs() < 0.3,
        "predicted {pred} vs reached {actual}"
    );
}

/// A multirotor hovering for `secs` with its nose 0.3 rad east of north.
fn hover(secs: f64) -> Trajectory {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::zeros(),
        yaw_rad: 0.3,
    };
    let segments = [Segment::Hover { duration_s: secs }];
    Trajectory::build(
        VehicleKind::Multirotor,
        YawMode::Hold,
        start,
        &segments,
        0.5,
    )
    .expect("flyable")
}

#[test]
fn prediction_needs_a_running_estimator_and_sane_arguments() {
    let est = Estimator::new(EstimatorConfig::default());
    let m = hover(10.0);
    assert_eq!(
        predict_along(&est, &m, 10.0, 200.0, GpsGeometry::default()),
        Err(PlanError::NotRunning)
    );
    assert!(start_state(&est).is_none());
    assert!(matches!(
        predict_along(&est, &m, 0.0, 200.0, GpsGeometry::default()),
        Err(PlanError::BadArguments(_))
    ));
}

/// GIVEN a multirotor hovering for 30 s (horizontal accelerometer bias and
/// tilt give the same reading, only their sum is known) WHEN the planner
/// compares holding still with a yaw turn on the spot THEN it predicts the
/// yaw turn to teach the horizontal bias (the body-fixed bias turns against
/// the Earth-fixed tilt) and holding still to teach it nothing, and picks
/// a manoeuvre over holding. (Prints, on this machine: hold 0.955, yaw turn
/// 0.667; the planner's pick over the whole hover catalogue is the down
/// pulse, which also teaches the vertical bias.)
#[test]
fn a_yaw_turn_on_the_spot_is_predicted_to_teach_the_horizontal_accelerometer_bias() {
    let truth = TruthModel::new(hover(60.0), Geodetic::from_degrees(47.0, 8.0, 400.0), true);
    let frame = LocalNed::new(truth.at(0.0).position);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut model = ImuErrorModel::default();
    model.accel.calibration.bias = Vector3::new(0.06, -0.04, 0.05);
    model.gyro.noise.white_noise_density = Vector3::repeat(2.8e-3f64.to_radians());
    model.accel.noise.white_noise_density = Vector3::repeat(70e-6 * 9.81);
    let mut est = Estimator::new(EstimatorConfig::default());
    let tr0 = truth.at(0.0);
    est.initialise(
        NavState {
            t_us: 0,
            position: tr0.position,
            vel_ned_mps: tr0.vel_ned_mps,
            q_nb: tr0.q_nb,
        },
        Vector3::new(1.0, 1.0, 3.0).map(f64::to_radians),
        0.2,
        1.0,
    );
    let dt_us = 5_000u64;
    for k in 1..=(30 * 200u64) {
        let t = k * dt_us;
        let ideal = truth.imu_sample(t);
        let gn = white_noise_sample(&model.gyro.noise, dt_us as f64 * 1e-6, &mut rng);
        let an = white_noise_sample(&model.accel.noise, dt_us as f64 * 1e-6, &mut rng);
        let _ = est.push_imu(&model.apply(&ideal, &Default::default(), &gn, &an));
        if t % 200_000 == 0 {
            let tp = truth.at(t as f64 * 1e-6);
            let _ = est.push_gps(&GpsSample {
                t_us: t,
                position: frame.ned_to_geodetic(&frame.geodetic_to_ned(&tp.position)),
                vel_ned_mps: tp.vel_ned_mps,
                vel_down_valid: true,
                h_acc_m: 0.5,
                v_acc_m: 0.8,
                s_acc_mps: 0.1,
                fix_type: GpsFixType::Fix3d,
                num_sats: 12,
            });
        }
    }
    let ob = est.layout().offset(Block::AccelBias).expect("estimated");
    let (bx, by) = (ob, ob + 1);
    assert_eq!(state_name(est.layout(), bx), "AccelBias x");
    let start = start_state(&est).expect("navigating");
    let params = CatalogueParams {
        reference_s: 10.0,
        ..CatalogueParams::default()
    };
    let cands = catalogue(VehicleKind::Multirotor, start, &params);
    assert_eq!(cands[0].name, "hold");
    let yaw_at = cands
        .iter()
        .position(|c| c.name == "yaw right 180 deg")
        .expect("a yaw turn in the catalogue");
    let gps = GpsGeometry {
        rate_hz: 5.0,
        h_acc_m: 0.5,
        v_acc_m: 0.8,
        s_acc_mps: 0.1,
    };
    let limits = EnvelopeLimits::default();
    let choice = choose(&est, &cands, &[bx, by], &limits, 200.0, gps).expect("chooses");
    let (Some(hold), Some(yaw)) = (&choice.predictions[0], &choice.predictions[yaw_at]) else {
        panic!("both candidates predicted");
    };
    println!(
        "planner: {}; accel bias x variance ratio hold {:.3}, yaw turn {:.3}",
        choice.explanation,
        hold.variance_ratio(bx),
        yaw.variance_ratio(bx)
    );
    assert_ne!(choice.index, 0, "holding still teaches nothing");
    // Holding still teaches the bias nothing new. The yaw turn separates it
    // from the tilt, not from the accelerometer's misalignment towards z:
    // with f_z = −g constant both are one body-fixed offset (1° of prior ≈
    // 0.17 m/s²), so even a perfect separation from the tilt leaves the
    // variance ratio above σ_m²g² / (σ_b² + σ_m²g²) (≈ 0.45 here). Only a
    // change of f_z — a vertical pulse — tells the bias from the
    // misalignment, and the planner picks one.
    let sm_g = est.config().initial.misalignment_rad * 9.81;
    let sb2 = est.covariance().expect("running")[(bx, bx)];
    let floor = sm_g * sm_g / (sb2 + sm_g * sm_g);
    println!("bound from the misalignment: {floor:.3}");
    assert!(hold.variance_ratio(bx) > 0.9 && hold.variance_ratio(by) > 0.9);
    for r in [yaw.variance_ratio(bx), yaw.variance_ratio(by)] {
        assert!(r < 0.9 && r > floor, "yaw turn ratio {r}, floor {floor:.3}");
    }
    let chosen = choice.predictions[choice.index]
        .as_ref()
        .expect("the choice was predicted");
    assert!(
        cands[choice.index].name.contains("down"),
        "{}",
        cands[choice.index].name
    );
    assert!(chosen.variance_ratio(bx) < yaw.variance_ratio(bx));
}
