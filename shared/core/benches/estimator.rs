//! Cost of the estimator per IMU sample, against the bare strapdown step in
//! the same run.
//!
//! `cargo bench -p mavins-core --bench estimator`
//!
//! 100 Hz IMU from an analytic figure of motion, 4 Hz GPS; one iteration =
//! one second of data (100 IMU samples + 4 GPS solutions), so the time per
//! iteration is the inverse real-time factor. Filters: the nonlinear
//! cubature filter with the default states (38 today; the benchmark's name
//! carries the count) and the linear baseline (15 states); the strapdown
//! alone is the baseline cost.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::geodesy::Geodetic;
use mavins_core::kinematics::analytic::CoordinatedCircle;
use mavins_core::kinematics::TruthModel;
use mavins_core::sample::{GpsFixType, GpsSample, ImuSample};
use mavins_core::strapdown::{NavState, Strapdown};
use nalgebra::Vector3;

struct Data {
    imu: Vec<ImuSample>,
    gps: Vec<GpsSample>,
    start: NavState,
}

fn data() -> Data {
    let truth = TruthModel::new(
        CoordinatedCircle {
            radius_m: 200.0,
            speed_mps: 15.0,
            height_m: 50.0,
            bank_rad: 0.1,
        },
        Geodetic::from_degrees(40.0, -105.0, 1600.0),
        true,
    );
    let imu: Vec<ImuSample> = (0..6000u64).map(|k| truth.imu_sample(k * 10_000)).collect();
    let gps = (1..240u64)
        .map(|k| {
            let t = k * 250_000;
            let tr = truth.at(t as f64 * 1e-6);
            GpsSample {
                t_us: t,
                position: tr.position,
                vel_ned_mps: tr.vel_ned_mps,
                vel_down_valid: true,
                h_acc_m: 0.5,
                v_acc_m: 0.8,
                s_acc_mps: 0.1,
                fix_type: GpsFixType::Fix3d,
                num_sats: 12,
            }
        })
        .collect();
    let t0 = truth.at(0.0);
    Data {
        imu,
        gps,
        start: NavState {
            t_us: 0,
            position: t0.position,
            vel_ned_mps: t0.vel_ned_mps,
            q_nb: t0.q_nb,
        },
    }
}

/// Runs the estimator through the first `seconds` of data, returning it.
fn warm(cfg: EstimatorConfig, d: &Data, seconds: usize) -> Estimator {
    let mut est = Estimator::new(cfg);
    est.initialise(d.start, Vector3::new(0.02, 0.02, 0.05), 0.2, 0.5);
    let mut gi = 0;
    for s in &d.imu[..seconds * 100] {
        while gi < d.gps.len() && d.gps[gi].t_us <= s.t_us {
            let _ = est.push_gps(&d.gps[gi]);
            gi += 1;
        }
        let _ = est.push_imu(s);
    }
    est
}

fn bench(c: &mut Criterion) {
    let d = data();
    let mut g = c.benchmark_group("one_second_of_data");
    for (kind, cfg) in [
        ("nonlinear", EstimatorConfig::default()),
        ("baseline", EstimatorConfig::baseline()),
        (
            "two_loop",
            EstimatorConfig {
                correction: mavins_core::estimator::CorrectionScheme::TwoLoop,
                ..EstimatorConfig::default()
            },
        ),
    ] {
        let states = warm(cfg, &d, 10).covariance().map_or(0, |p| p.nrows());
        let name = format!("{kind}_{states}");
        g.bench_function(&name, |b| {
            b.iter_batched(
                || warm(cfg, &d, 10),
                |mut est| {
                    let mut gi = d.gps.partition_point(|g| g.t_us <= d.imu[999].t_us);
                    for s in &d.imu[1000..1100] {
                        while gi < d.gps.len() && d.gps[gi].t_us <= s.t_us {
                            let _ = est.push_gps(&d.gps[gi]);
                            gi += 1;
                        }
                        black_box(est.push_imu(s).ok());
                    }
                    est
                },
                BatchSize::LargeInput,
            )
        });
    }
    g.bench_function("strapdown_only", |b| {
        b.iter_batched(
            || Strapdown::new(Default::default(), d.start),
            |mut ins| {
                let mut integ = mavins_core::increment::RateIntegrator::default();
                for s in &d.imu[1000..1100] {
                    if let Ok(Some(inc)) = integ.push(s) {
                        black_box(ins.update(&inc));
                    }
                }
                ins
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

#[allow(missing_docs)]
mod group {
    use super::*;
    criterion_group!(benches, bench);
}
use group::benches;
criterion_main!(benches);
