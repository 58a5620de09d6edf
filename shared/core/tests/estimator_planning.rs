//! GIVEN a vehicle that has flown straight for a minute (heading unobservable,
//! its 1σ grown) with a consumer IMU and 5 Hz GPS
//! WHEN the planner predicts two candidates by covariance analysis alone
//! THEN straight flight teaches the heading nothing and a level turn
//! most of it, AND the turn's predicted heading variance matches what the
//! filter reaches when the vehicle then really flies it (noisy sensors,
//! real measurements) within 30 %.

use mavins_core::attitude::quat_from_euler;
use mavins_core::estimator::layout::Block;
use mavins_core::estimator::planning::{
    choose, flagged_states, predict_along, state_name, Candidate, GpsGeometry, Maneuver, PlanError,
};
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::imu_error::{white_noise_sample, ImuErrorModel};
use mavins_core::kinematics::{TangentKinematics, TangentTrajectory, TruthModel};
use mavins_core::sample::{GpsFixType, GpsSample};
use mavins_core::strapdown::NavState;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const TURN_AT_S: f64 = 60.0;
const RATE: f64 = 0.15;

/// East at 12 m/s, body level along the track; from `TURN_AT_S` a level turn
/// to the right at `RATE`.
struct StraightThenTurn;

impl TangentTrajectory for StraightThenTurn {
    fn kinematics(&self, t: f64) -> TangentKinematics {
        let v0 = Vector3::new(0.0, 12.0, 0.0);
        let q0 = quat_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        if t <= TURN_AT_S {
            return Maneuver::Straight {
                vel0_ned_mps: v0,
                q0_nb: q0,
            }
            .kinematics(t);
        }
        let mut k = Maneuver::LevelTurn {
            vel0_ned_mps: v0,
            q0_nb: q0,
            rate_radps: RATE,
        }
        .kinematics(t - TURN_AT_S);
        k.pos_l_m += v0 * TURN_AT_S;
        k
    }
}

#[test]
fn a_turn_is_predicted_to_teach_heading_and_does() {
    let truth = TruthModel::new(
        StraightThenTurn,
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
    for k in 200..((TURN_AT_S + 20.0) * 200.0) as u64 {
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
            let noise = Vector3::new(nn() * 0.5, nn() * 0.5, nn() * 0.8);
            let vnoise = Vector3::new(nn() * 0.1, nn() * 0.1, nn() * 0.15);
            let _ = est.push_gps(&GpsSample {
                t_us: t,
                position: frame.ned_to_geodetic(&(frame.geodetic_to_ned(&tp.position) + noise)),
                vel_ned_mps: tp.vel_ned_mps + vnoise,
                vel_down_valid: true,
                h_acc_m: 0.5,
                v_acc_m: 0.8,
                s_acc_mps: 0.1,
                fix_type: GpsFixType::Fix3d,
                num_sats: 12,
            });
        }
        if t == (TURN_AT_S * 1e6) as u64 {
            // Plan from the estimator's own state: no truth.
            let out = est.output().expect("navigating");
            let gps = GpsGeometry {
                rate_hz: 5.0,
                h_acc_m: 0.5,
                v_acc_m: 0.8,
                s_acc_mps: 0.1,
            };
            let straight = predict_along(
                &est,
                Maneuver::Straight {
                    vel0_ned_mps: out.vel_ned_mps,
                    q0_nb: out.q_nb,
                },
                20.0,
                200.0,
                gps,
            )
            .expect("predicts");
            let turn = predict_along(
                &est,
                Maneuver::LevelTurn {
                    vel0_ned_mps: out.vel_ned_mps,
                    q0_nb: out.q_nb,
                    rate_radps: RATE,
                },
                20.0,
                200.0,
                gps,
            )
            .expect("predicts");
            at_turn = heading_var(&est);
            // The monitor flags the heading after a minute of straight
            // flight, and the planner picks the turn.
            let flagged = flagged_states(&est, 0.5);
            assert!(flagged.contains(&2), "heading not flagged: {flagged:?}");
            let cands = [
                Candidate {
                    name: "straight on".into(),
                    maneuver: Maneuver::Straight {
                        vel0_ned_mps: out.vel_ned_mps,
                        q0_nb: out.q_nb,
                    },
                    duration_s: 20.0,
                    deviation_m: 0.0,
                },
                Candidate {
                    name: "right turn 0.15 rad/s".into(),
                    maneuver: Maneuver::LevelTurn {
                        vel0_ned_mps: out.vel_ned_mps,
                        q0_nb: out.q_nb,
                        rate_radps: RATE,
                    },
                    duration_s: 20.0,
                    deviation_m: 2.0 * 12.0 / RATE,
                },
            ];
            let choice = choose(&est, &cands, &flagged, 200.0, gps).expect("chooses");
            println!("planner: {}", choice.explanation);
            assert_eq!(choice.index, 1);
            assert!(
                choice.explanation.starts_with("right turn")
                    && choice.explanation.contains("heading σ")
            );
            predicted = Some((straight, turn));
        }
        actual = heading_var(&est);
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
    assert!(
        rs > 0.9,
        "straight flight should teach heading nothing: {rs}"
    );
    assert!(rt < 0.5, "a turn should teach heading: {rt}");
    assert!(
        (pred / actual - 1.0).abs() < 0.3,
        "predicted {pred} vs reached {actual}"
    );
}

#[test]
fn prediction_needs_a_running_estimator_and_sane_arguments() {
    let est = Estimator::new(EstimatorConfig::default());
    let m = Maneuver::Straight {
        vel0_ned_mps: Vector3::zeros(),
        q0_nb: nalgebra::UnitQuaternion::identity(),
    };
    assert_eq!(
        predict_along(&est, m, 10.0, 200.0, GpsGeometry::default()),
        Err(PlanError::NotRunning)
    );
    assert!(matches!(
        predict_along(&est, m, 0.0, 200.0, GpsGeometry::default()),
        Err(PlanError::BadArguments(_))
    ));
}

/// GIVEN a multirotor hovering for 30 s (horizontal accelerometer bias and
/// tilt give the same reading, only their sum is known) WHEN the planner
/// compares holding still with a yaw turn on the spot THEN it predicts the
/// yaw turn to teach the horizontal bias (the body-fixed bias turns against
/// the Earth-fixed tilt) and holding still to teach it nothing, and picks
/// the yaw turn. (Prints, on this machine: hold 0.963, yaw turn 0.676.)
#[test]
fn a_yaw_turn_on_the_spot_is_predicted_to_teach_the_horizontal_accelerometer_bias() {
    let q0 = quat_from_euler(0.0, 0.0, 0.3);
    let truth = TruthModel::new(
        Maneuver::Straight {
            vel0_ned_mps: Vector3::zeros(),
            q0_nb: q0,
        },
        Geodetic::from_degrees(47.0, 8.0, 400.0),
        true,
    );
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
    let out = est.output().expect("navigating");
    let ob = est.layout().offset(Block::AccelBias).expect("estimated");
    let (bx, by) = (ob, ob + 1);
    assert_eq!(state_name(est.layout(), bx), "AccelBias x");
    let cands = [
        Candidate {
            name: "hold".into(),
            maneuver: Maneuver::Straight {
                vel0_ned_mps: Vector3::zeros(),
                q0_nb: out.q_nb,
            },
            duration_s: 10.0,
            deviation_m: 0.0,
        },
        Candidate {
            name: "yaw turn on the spot".into(),
            maneuver: Maneuver::YawOnSpot {
                q0_nb: out.q_nb,
                rate_radps: 0.4,
            },
            duration_s: 10.0,
            deviation_m: 0.0,
        },
    ];
    let gps = GpsGeometry {
        rate_hz: 5.0,
        h_acc_m: 0.5,
        v_acc_m: 0.8,
        s_acc_mps: 0.1,
    };
    let choice = choose(&est, &cands, &[bx, by], 200.0, gps).expect("chooses");
    let (Some(hold), Some(yaw)) = (&choice.predictions[0], &choice.predictions[1]) else {
        panic!("both candidates predicted");
    };
    println!(
        "planner: {}; accel bias x variance ratio hold {:.3}, yaw turn {:.3}",
        choice.explanation,
        hold.variance_ratio(bx),
        yaw.variance_ratio(bx)
    );
    assert_eq!(choice.index, 1);
    // Holding still teaches the bias nothing new. The yaw turn separates it
    // from the tilt, not from the accelerometer's misalignment towards z
    // (with f_z = −g constant both are a body-fixed offset, 1° ≈ 0.17 m/s²
    // of prior): its variance falls by about a third, not to zero.
    assert!(hold.variance_ratio(bx) > 0.9 && hold.variance_ratio(by) > 0.9);
    assert!(yaw.variance_ratio(bx) < 0.75 && yaw.variance_ratio(by) < 0.75);
}
