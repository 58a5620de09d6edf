//! GIVEN the figure-eight drive of `estimator_figure_eight` (consumer IMU
//! at 200 Hz, 5 Hz GPS lagging 120 / 200 ms, heading unknown at start)
//! WHEN the IMU stream stops twice for longer than the estimator bridges
//! (1.34 s from 10.77 s, 1.08 s from 21.31 s: a restart each, and a new
//! in-motion alignment)
//! THEN after the second restart the heading stays within 3σ of its own
//! uncertainty until the end, and ends within 3°.
//!
//! Seed 163 of the restart probe (docs/ESTIMATOR.md, "Hostile input"):
//! the first filter ran 4 s, fed back a gyro bias 0.57 °/s off that it had
//! not learnt (posterior 1σ 0.32–0.5 °/s of the 0.5 °/s prior), the restart
//! kept it, and the next alignment came out 73° off against its 10° 1σ;
//! the filter then ended 5° off with a 1σ of 1.3°. A restart now keeps only
//! what the filter had learnt.

mod common;

use common::{consumer_imu, figure_eight_drive, noisy_fix};
use mavins_core::attitude::euler_from_quat;
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::LocalNed;
use mavins_core::imu_error::white_noise_sample;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// IMU period, µs (200 Hz).
const DT_US: u64 = 5_000;
/// The IMU gaps, s (start, length).
const GAPS_S: [(f64, f64); 2] = [(10.770336, 1.33675), (21.3113, 1.08447)];

#[test]
fn after_two_imu_gap_restarts_the_heading_is_honest_to_the_end() {
    let mut rng = ChaCha8Rng::seed_from_u64(163);
    let yaw0 = rand::Rng::random_range(&mut rng, -3.1..3.1);
    let truth = figure_eight_drive(yaw0);
    let model = consumer_imu();
    let mut est = Estimator::new(EstimatorConfig::default());
    let frame = LocalNed::new(truth.at(0.0).position);
    let last_gap_end_s = GAPS_S[1].0 + GAPS_S[1].1;
    let mut worst_ratio: f64 = 0.0;
    let mut end = None;
    for k in 0..(120 * 200u64) {
        let t = k * DT_US;
        let ts = t as f64 * 1e-6;
        let ideal = truth.imu_sample(t);
        let gn = white_noise_sample(&model.gyro.noise, DT_US as f64 * 1e-6, &mut rng);
        let an = white_noise_sample(&model.accel.noise, DT_US as f64 * 1e-6, &mut rng);
        let mut s = model.apply(&ideal, &Default::default(), &gn, &an);
        s.temperature_c = Some(30.0);
        let in_gap = GAPS_S.iter().any(|(a, l)| ts >= *a && ts < a + l);
        if !in_gap {
            if let Ok(Some(out)) = est.push_imu(&s) {
                let (_, _, yaw) = euler_from_quat(&out.q_nb);
                let (_, _, yaw_true) = euler_from_quat(&truth.at(ts).q_nb);
                let err = (yaw - yaw_true + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                let sigma = out.sigma_att_rad.z;
                if ts > last_gap_end_s {
                    worst_ratio = worst_ratio.max(err.abs() / sigma);
                }
                end = Some((err, sigma));
            }
        }
        if t % 200_000 == 0 && t >= 200_000 {
            let tp = truth.at((t - 120_000) as f64 * 1e-6);
            let tv = truth.at((t - 200_000) as f64 * 1e-6);
            let mut nn = || -> f64 {
                rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng)
            };
            let g = noisy_fix(
                &frame,
                t,
                &tp.position,
                tv.vel_ned_mps,
                Vector3::zeros(),
                &mut nn,
            );
            let _ = est.push_gps(&g);
        }
    }
    let resets = est.health().counters.filter_resets;
    let (err, sigma) = end.expect("navigating at the end");
    println!(
        "restarts {resets}; after the last: worst |error|/σ {worst_ratio:.2}; end heading error {:.2}° (1σ {:.2}°)",
        err.to_degrees(),
        sigma.to_degrees()
    );
    assert_eq!(resets, 2, "each gap restarts the estimator");
    assert!(
        worst_ratio <= 3.0,
        "heading error {worst_ratio:.1}σ after the restarts"
    );
    assert!(
        err.abs().to_degrees() < 3.0,
        "ends {:.1}° off",
        err.to_degrees()
    );
}
