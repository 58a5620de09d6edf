//! Helpers shared by the estimator's integration tests (each test file
//! includes this module with `mod common;`).
#![allow(dead_code)] // each test file uses part of it

use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::imu_error::ImuErrorModel;
pub use mavins_core::kinematics::analytic::FigureEight;
use mavins_core::kinematics::TruthModel;
use mavins_core::sample::{GpsFixType, GpsSample};
use nalgebra::Vector3;

/// The ground vehicle's drive of the figure-eight tests: a 200 m
/// figure-eight at Ω 0.06 rad/s (about 12 m/s) near 47° N, 8° E, 400 m,
/// rotated by `yaw0` (rad).
pub fn figure_eight_drive(yaw0: f64) -> TruthModel<FigureEight> {
    TruthModel::new(
        FigureEight {
            yaw0,
            radius_m: 200.0,
            rate_radps: 0.06,
        },
        Geodetic::from_degrees(47.0, 8.0, 400.0),
        true,
    )
}

/// The consumer IMU of the figure-eight tests: gyro bias 0.3 / −0.2 /
/// 0.25 °/s, accelerometer bias 0.08 / −0.05 / 0.1 m/s², white noise
/// 2.8e-3 °/s/√Hz and 70 µg/√Hz.
pub fn consumer_imu() -> ImuErrorModel {
    let mut model = ImuErrorModel::default();
    model.gyro.calibration.bias = Vector3::new(0.3, -0.2, 0.25).map(f64::to_radians);
    model.accel.calibration.bias = Vector3::new(0.08, -0.05, 0.1);
    model.gyro.noise.white_noise_density = Vector3::repeat(2.8e-3f64.to_radians());
    model.accel.noise.white_noise_density = Vector3::repeat(70e-6 * 9.81);
    model
}

/// A 3-D-fix u-blox-class GPS solution at `t_us` from the truth (position,
/// NED velocity m/s) with white noise drawn from `normal` (N(0, 1)), in
/// this order: position N, E, D (σ 0.5, 0.5, 0.8 m), velocity N, E, D (σ
/// 0.1, 0.1, 0.15 m/s); `pos_offset_m` (NED) added on top, e.g. a glitch.
pub fn noisy_fix(
    frame: &LocalNed,
    t_us: u64,
    position: &Geodetic,
    vel_ned_mps: Vector3<f64>,
    pos_offset_m: Vector3<f64>,
    normal: &mut impl FnMut() -> f64,
) -> GpsSample {
    let noise = Vector3::new(normal() * 0.5, normal() * 0.5, normal() * 0.8);
    let vnoise = Vector3::new(normal() * 0.1, normal() * 0.1, normal() * 0.15);
    GpsSample {
        t_us,
        position: frame.ned_to_geodetic(&(frame.geodetic_to_ned(position) + noise + pos_offset_m)),
        vel_ned_mps: vel_ned_mps + vnoise,
        vel_down_valid: true,
        h_acc_m: 0.5,
        v_acc_m: 0.8,
        s_acc_mps: 0.1,
        fix_type: GpsFixType::Fix3d,
        num_sats: 12,
    }
}

/// What [`drive_with_imu_gaps`] saw: per solution the time (s), the heading
/// error (estimate − truth, wrapped to ±π, rad) and the filter's heading
/// 1σ (rad); and the estimator's restarts.
pub struct GapDrive {
    /// (time s, heading error rad, heading 1σ rad) of every solution.
    pub headings: Vec<(f64, f64, f64)>,
    /// `counters.filter_resets` at the end.
    pub filter_resets: u64,
}

/// The figure-eight drive (rotated by a yaw drawn from `seed`) for 120 s
/// with the consumer IMU at 200 Hz and a 5 Hz GPS lagging 120 / 200 ms
/// (one noise stream from `seed`), fed to `est`. Each IMU sample passes
/// `imu_hook(t_s, sample)` first (false: not delivered); after each one
/// delivered, `observe(t_s, est, output)`.
pub fn run_figure_eight_drive(
    seed: u64,
    est: &mut mavins_core::estimator::Estimator,
    mut imu_hook: impl FnMut(f64, &mut mavins_core::sample::ImuSample) -> bool,
    mut observe: impl FnMut(
        f64,
        &mavins_core::estimator::Estimator,
        Option<&mavins_core::estimator::NavOutput>,
    ),
) -> TruthModel<FigureEight> {
    use mavins_core::imu_error::white_noise_sample;
    use rand::{Rng, SeedableRng};
    const DT_US: u64 = 5_000;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let yaw0 = rng.random_range(-3.1..3.1);
    let truth = figure_eight_drive(yaw0);
    let model = consumer_imu();
    let frame = LocalNed::new(truth.at(0.0).position);
    for k in 0..(120 * 200u64) {
        let t = k * DT_US;
        let ts = t as f64 * 1e-6;
        let ideal = truth.imu_sample(t);
        let gn = white_noise_sample(&model.gyro.noise, DT_US as f64 * 1e-6, &mut rng);
        let an = white_noise_sample(&model.accel.noise, DT_US as f64 * 1e-6, &mut rng);
        let mut s = model.apply(&ideal, &Default::default(), &gn, &an);
        s.temperature_c = Some(30.0);
        if imu_hook(ts, &mut s) {
            let out = est.push_imu(&s);
            observe(ts, est, out.as_ref().ok().and_then(|o| o.as_ref()));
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
    truth
}

/// [`run_figure_eight_drive`] with the default estimator and no IMU
/// samples inside `gaps_s` ((start, length), s): the restart test and the
/// restart probe.
pub fn drive_with_imu_gaps(seed: u64, gaps_s: &[(f64, f64)]) -> GapDrive {
    use mavins_core::attitude::euler_from_quat;
    use mavins_core::estimator::{Estimator, EstimatorConfig};
    use std::f64::consts::{PI, TAU};
    let mut est = Estimator::new(EstimatorConfig::default());
    let mut outputs = Vec::new();
    let truth = run_figure_eight_drive(
        seed,
        &mut est,
        |ts, _| !gaps_s.iter().any(|(a, l)| ts >= *a && ts < a + l),
        |ts, _, out| {
            if let Some(o) = out {
                outputs.push((ts, *o));
            }
        },
    );
    let headings = outputs
        .iter()
        .map(|(ts, out)| {
            let (_, _, yaw) = euler_from_quat(&out.q_nb);
            let (_, _, yaw_true) = euler_from_quat(&truth.at(*ts).q_nb);
            let err = (yaw - yaw_true + PI).rem_euclid(TAU) - PI;
            (*ts, err, out.sigma_att_rad.z)
        })
        .collect();
    GapDrive {
        headings,
        filter_resets: est.health().counters.filter_resets,
    }
}
