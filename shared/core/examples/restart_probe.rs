//! The restart probe (docs/ESTIMATOR.md, "Hostile input"): the figure-eight
//! drive of the estimator's integration tests with 1–4 IMU gaps of
//! 0.3–4 s in its first 60 s (each longer than 1 s restarts the estimator
//! and its in-motion alignment), 400 drawn cases; prints the cases that
//! end silently wrong in heading (more than 5° off and more than 3σ of the
//! filter's own heading 1σ at 120 s) and their count.
//!
//! `cargo run --release -p mavins-core --example restart_probe`

#[path = "../tests/common/mod.rs"]
mod common;

use common::{consumer_imu, figure_eight_drive, noisy_fix};
use mavins_core::attitude::euler_from_quat;
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::LocalNed;
use mavins_core::imu_error::white_noise_sample;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT_US: u64 = 5_000;
const CASES: u64 = 400;

/// Heading error and 1σ at the end, rad.
fn run(seed: u64, gaps: &[(f64, f64)]) -> Option<(f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let yaw0 = rng.random_range(-3.1..3.1);
    let truth = figure_eight_drive(yaw0);
    let model = consumer_imu();
    let mut est = Estimator::new(EstimatorConfig::default());
    let frame = LocalNed::new(truth.at(0.0).position);
    let mut end = None;
    for k in 0..(120 * 200u64) {
        let t = k * DT_US;
        let ts = t as f64 * 1e-6;
        let ideal = truth.imu_sample(t);
        let gn = white_noise_sample(&model.gyro.noise, DT_US as f64 * 1e-6, &mut rng);
        let an = white_noise_sample(&model.accel.noise, DT_US as f64 * 1e-6, &mut rng);
        let mut s = model.apply(&ideal, &Default::default(), &gn, &an);
        s.temperature_c = Some(30.0);
        if !gaps.iter().any(|(a, l)| ts >= *a && ts < a + l) {
            if let Ok(Some(out)) = est.push_imu(&s) {
                let (_, _, y) = euler_from_quat(&out.q_nb);
                let (_, _, yt) = euler_from_quat(&truth.at(ts).q_nb);
                let e = (y - yt + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                end = Some((e, out.sigma_att_rad.z));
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
    end
}

fn main() {
    let mut bad = 0;
    for case in 0..CASES {
        let mut r = ChaCha8Rng::seed_from_u64(case + 10_000);
        let n = r.random_range(1..5usize);
        let gaps: Vec<(f64, f64)> = (0..n)
            .map(|_| (r.random_range(1.0..60.0), r.random_range(0.3..4.0)))
            .collect();
        let Some((e, s)) = run(case, &gaps) else {
            println!("case {case}: no output at the end");
            bad += 1;
            continue;
        };
        let (e, s) = (e.to_degrees(), s.to_degrees());
        if e.abs() > 5.0 && e.abs() > 3.0 * s {
            bad += 1;
            let g: Vec<String> = gaps
                .iter()
                .map(|(a, l)| format!("{a:.2}+{l:.2} s"))
                .collect();
            println!(
                "case {case} (gaps {}): heading {e:.1}° off, 1σ {s:.1}°",
                g.join(", ")
            );
        }
    }
    println!("silently wrong in heading at 120 s: {bad} of {CASES}");
}
