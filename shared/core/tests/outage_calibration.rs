//! GIVEN a ground vehicle on a level figure-eight with a consumer IMU and a
//! 5 Hz GPS that drops out for 30 s every 90 s
//! WHEN virtual outages run beside the estimator
//! THEN with an IMU the filter's error model describes, the calibration
//! leaves the σ alone (κ near 1); with a gyro offset the model does not
//! describe (it jumps by 0.1 °/s every 20 s, as the real drive's
//! vibration-dependent offset does), the filter is over-confident in the
//! real outages and the calibrated σ covers their errors.

mod common;

use common::{noisy_fix, FigureEight};
use mavins_core::estimator::outage_calibration::{
    OutageCalibration, OutageCalibrationConfig, OutageCounts,
};
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::imu_error::{white_noise_sample, ImuErrorModel};
use mavins_core::kinematics::TruthModel;
use mavins_core::strapdown::NavState;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// One real outage: error against the truth, the filter's radial 1σ and
/// the calibrated one at its end, m, and κ then.
#[derive(Debug)]
struct Judged {
    err_m: f64,
    sigma_m: f64,
    calibrated_m: f64,
    factor: Option<f64>,
}

const OUTAGE_S: f64 = 30.0;
const PERIOD_S: f64 = 90.0;
const FIRST_OUTAGE_S: f64 = 200.0;
const END_S: f64 = 560.0;

fn in_outage(t_s: f64) -> bool {
    t_s >= FIRST_OUTAGE_S && (t_s - FIRST_OUTAGE_S) % PERIOD_S < OUTAGE_S
}

/// Runs the scenario; `offset_jump_radps`: σ of the unmodelled gyro offset
/// redrawn every 20 s on each axis (0: none); `glitch`: the GPS position
/// jumps 40 m north from 100 to 112 s (the estimator resets its position
/// to it, and back). Returns the judged outages and the virtual outages
/// (completed, abandoned).
fn run(
    seed: u64,
    offset_jump_radps: f64,
    glitch: bool,
    cfg: OutageCalibrationConfig,
) -> (Vec<Judged>, OutageCounts) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let truth = TruthModel::new(
        FigureEight {
            yaw0: 0.0,
            radius_m: 200.0,
            rate_radps: 0.06,
        },
        Geodetic::from_degrees(47.0, 8.0, 400.0),
        true,
    );
    let mut model = ImuErrorModel::default();
    model.gyro.noise.white_noise_density = Vector3::repeat(2.8e-3f64.to_radians());
    model.accel.noise.white_noise_density = Vector3::repeat(70e-6 * 9.81);
    let config = EstimatorConfig::default();
    let mut est = Estimator::new(config);
    let frame = LocalNed::new(truth.at(0.0).position);
    let mut cal = OutageCalibration::new(cfg);
    let dt_us = 10_000u64; // 100 Hz
    let t0 = truth.at(0.0);
    est.initialise(
        NavState {
            t_us: 0,
            position: t0.position,
            vel_ned_mps: t0.vel_ned_mps,
            q_nb: t0.q_nb,
        },
        Vector3::repeat(0.5f64.to_radians()),
        0.1,
        0.5,
    );
    let mut offset = Vector3::zeros();
    let mut judged = Vec::new();
    let mut next_end = FIRST_OUTAGE_S + OUTAGE_S;
    let mut normal = move || -> f64 { StandardNormal.sample(&mut rng) };
    for k in 1..=((END_S * 1e6) as u64 / dt_us) {
        let t = k * dt_us;
        let t_s = t as f64 * 1e-6;
        if t % 20_000_000 == 0 {
            offset = Vector3::new(normal(), normal(), normal()) * offset_jump_radps;
        }
        let ideal = truth.imu_sample(t);
        let mut gn = {
            let mut r = ChaCha8Rng::seed_from_u64(seed ^ k);
            white_noise_sample(&model.gyro.noise, dt_us as f64 * 1e-6, &mut r)
        };
        gn += offset;
        let an = {
            let mut r = ChaCha8Rng::seed_from_u64(!seed ^ k);
            white_noise_sample(&model.accel.noise, dt_us as f64 * 1e-6, &mut r)
        };
        let meas = model.apply(&ideal, &Default::default(), &gn, &an);
        let res = est.push_imu(&meas);
        let out = res.ok().flatten();
        cal.push_imu(&est, &meas, out.as_ref());
        if let Some(o) = out {
            if t_s >= next_end {
                let d = frame.geodetic_to_ned(&o.position)
                    - frame.geodetic_to_ned(&truth.at(t_s).position);
                judged.push(Judged {
                    err_m: d.xy().norm(),
                    sigma_m: o.sigma_pos_ned_m.xy().norm(),
                    calibrated_m: cal.horizontal_sigma_m(&est, &o),
                    factor: cal.factor(),
                });
                next_end += PERIOD_S;
            }
        }
        if t % 200_000 == 0 && !in_outage(t_s) {
            let tr = truth.at(t_s);
            let glitch_m = if glitch && (100.0..112.0).contains(&t_s) {
                Vector3::new(40.0, 0.0, 0.0)
            } else {
                Vector3::zeros()
            };
            let _ = est.push_gps(&noisy_fix(
                &frame,
                t,
                &tr.position,
                tr.vel_ned_mps,
                glitch_m,
                &mut normal,
            ));
        }
    }
    (judged, cal.counts())
}

fn mean_sq(j: &[Judged], sigma: impl Fn(&Judged) -> f64) -> f64 {
    j.iter().map(|x| (x.err_m / sigma(x)).powi(2)).sum::<f64>() / j.len() as f64
}

#[test]
fn virtual_outages_leave_an_honest_filter_alone_and_widen_an_over_confident_one() {
    for seed in [1u64, 2] {
        let on = OutageCalibrationConfig::default();
        let (honest, counts) = run(seed, 0.0, false, on);
        let (biased, _) = run(seed, 0.1f64.to_radians(), false, on);
        assert!(counts.completed >= 20, "{counts:?}");
        println!("seed {seed}\n  honest {honest:?}\n  offset {biased:?}");
        assert_eq!(honest.len(), 4);
        assert_eq!(biased.len(), 4);
        // An IMU the model describes: κ stays near 1, the σ barely moves.
        for j in &honest {
            let k = j.factor.expect("a factor by the first outage");
            assert!(k < 2.0, "honest: κ {k:.2}");
            assert!(j.calibrated_m <= 1.5 * j.sigma_m, "{j:?}");
        }
        // The unmodelled offset: the filter's own σ is over-confident in
        // the real outages, the calibrated one is not, and not absurdly
        // wide either.
        let own = mean_sq(&biased, |j| j.sigma_m);
        let calibrated = mean_sq(&biased, |j| j.calibrated_m);
        println!("  mean (error/σ)²: own {own:.2}, calibrated {calibrated:.2}");
        assert!(own > 4.0, "the scenario must defeat the model: {own:.2}");
        assert!(
            (0.1..3.0).contains(&calibrated),
            "calibrated mean (error/σ)² {calibrated:.2}"
        );
        assert!(biased.iter().all(|j| j.factor.is_some_and(|k| k > 2.0)));
    }
}

/// GIVEN the honest IMU and a 40 m GPS position jump for 12 s, which the
/// estimator's glitch recovery follows with a position reset and back
/// WHEN virtual outages span those resets
/// THEN they are abandoned, not compared with a reference that jumped, and
/// κ stays near 1.
#[test]
fn virtual_outages_across_a_reference_reset_are_abandoned() {
    let on = OutageCalibrationConfig::default();
    let (judged, counts) = run(3, 0.0, true, on);
    let (done, abandoned) = (counts.completed, counts.abandoned);
    // The real outages abandon the copies that run into them, glitch or not.
    let without_glitch = run(3, 0.0, false, on).1.abandoned;
    println!(
        "{judged:?}\ncompleted {done}, abandoned {abandoned} ({without_glitch} without the glitch)"
    );
    assert!(
        abandoned >= without_glitch + 2,
        "abandoned {abandoned}, {without_glitch} without the glitch"
    );
    for j in &judged {
        let k = j.factor.expect("a factor by the first outage");
        assert!(k < 2.0, "κ {k:.2} after the glitch");
    }
}

/// GIVEN the over-confident case (the unmodelled gyro offset)
/// WHEN the calibration is off (`horizon_s = 0`)
/// THEN no copy is forked and the σ stays the filter's own.
#[test]
fn off_forks_nothing_and_leaves_the_sigma_alone() {
    let off = OutageCalibrationConfig {
        horizon_s: 0.0,
        ..Default::default()
    };
    let (judged, counts) = run(1, 0.1f64.to_radians(), false, off);
    assert_eq!(counts, OutageCounts::default());
    assert_eq!(judged.len(), 4);
    for j in &judged {
        assert_eq!(j.factor, None);
        assert_eq!(j.calibrated_m, j.sigma_m);
    }
}
