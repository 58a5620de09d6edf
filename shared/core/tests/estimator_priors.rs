//! GIVEN an estimator configuration with separate accelerometer priors (an
//! autopilot's accelerometer calibration, the gyro uncalibrated)
//! WHEN the filter starts
//! THEN the accelerometer's scale and misalignment blocks start from those
//! priors and the gyro's from the shared ones; without them both share.

use mavins_core::attitude::quat_from_euler;
use mavins_core::estimator::layout::Block;
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::Geodetic;
use mavins_core::strapdown::NavState;
use nalgebra::Vector3;

fn initial_sigmas(config: EstimatorConfig) -> Vec<(Block, Vec<f64>)> {
    let mut est = Estimator::new(config);
    est.initialise(
        NavState {
            t_us: 1_000_000,
            position: Geodetic::from_degrees(47.4, 8.5, 500.0),
            vel_ned_mps: Vector3::zeros(),
            q_nb: quat_from_euler(0.0, 0.0, 0.3),
        },
        Vector3::repeat(0.01),
        0.1,
        1.0,
    );
    let p = est.covariance().expect("running").clone();
    [
        Block::GyroScale,
        Block::AccelScale,
        Block::GyroMisalignment,
        Block::AccelMisalignment,
    ]
    .into_iter()
    .map(|b| {
        let r = est.layout().range(b).expect("default layout has it");
        (b, r.map(|i| p[(i, i)].sqrt()).collect())
    })
    .collect()
}

#[test]
fn accelerometer_priors_apply_to_the_accelerometer_blocks_only() {
    let mut cfg = EstimatorConfig::default();
    cfg.initial.scale = 0.01;
    cfg.initial.misalignment_rad = 0.02;
    cfg.initial.accel_scale = Some(0.002);
    cfg.initial.accel_misalignment_rad = Some(0.0035);
    for (b, sig) in initial_sigmas(cfg) {
        let want = match b {
            Block::GyroScale => 0.01,
            Block::AccelScale => 0.002,
            Block::GyroMisalignment => 0.02,
            _ => 0.0035,
        };
        assert!(
            sig.iter().all(|s| (s - want).abs() < 1e-12 * want.max(1.0)),
            "{b:?}: {sig:?}, want {want}"
        );
    }
}

#[test]
fn without_accelerometer_priors_both_triads_share() {
    let mut cfg = EstimatorConfig::default();
    cfg.initial.scale = 0.007;
    cfg.initial.misalignment_rad = 0.011;
    for (b, sig) in initial_sigmas(cfg) {
        let want = match b {
            Block::GyroScale | Block::AccelScale => 0.007,
            _ => 0.011,
        };
        assert!(
            sig.iter().all(|s| (s - want).abs() < 1e-12),
            "{b:?}: {sig:?}, want {want}"
        );
    }
}
