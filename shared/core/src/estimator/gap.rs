//! IMU gaps the estimator bridges (longer than `imu.max_gap_s`, up to
//! [`MAX_BRIDGED_GAP_S`]): one increment from the samples at the gap's two
//! ends, and the uncertainty of what the motion did in between.
//!
//! The body rate (specific force) over a gap of T seconds is modelled as
//! the line between the two samples plus two unknowns: a step of the
//! samples' difference Δ at a time uniform in the gap, variance of its
//! integral (Δ T)² / 12, and a random walk of density q pinned at both
//! samples (a Brownian bridge), variance of its integral q² T³ / 12 — per
//! body axis.

use nalgebra::{Matrix3, Vector3};

use crate::increment::ImuIncrement;
use crate::sample::ImuSample;

/// Longest IMU gap bridged; a longer one restarts the estimator, s.
pub const MAX_BRIDGED_GAP_S: f64 = 1.0;

/// Largest 1σ the bridge may add to the attitude on any body axis, rad
/// (25°): beyond it the gap hid too much (a flip, a fast roll reversal)
/// for the filter's Gaussian to carry, and the estimator restarts.
pub const MAX_BRIDGED_ATTITUDE_SIGMA_RAD: f64 = 0.436;

/// The increment over a gap of `gap_s` ending at `after` (compensated),
/// from it and the sample before the gap (`before`; `after` alone when
/// there is none): the trapezoid.
pub fn bridge_increment(before: Option<&ImuSample>, after: &ImuSample, gap_s: f64) -> ImuIncrement {
    let (w0, f0) = before.map_or((after.gyro_radps, after.accel_mps2), |b| {
        (b.gyro_radps, b.accel_mps2)
    });
    ImuIncrement {
        t_start_us: after.t_us.saturating_sub((gap_s * 1e6).round() as u64),
        t_us: after.t_us,
        dtheta_rad: (w0 + after.gyro_radps) * (0.5 * gap_s),
        dvel_mps: (f0 + after.accel_mps2) * (0.5 * gap_s),
    }
}

/// Variance per body axis of the integral over a gap of `gap_s` of a
/// quantity whose ends differ by `delta` and whose random walk has density
/// `q`: (Δ T)² / 12 + q² T³ / 12 (module documentation).
pub fn bridge_variance(delta: &Vector3<f64>, q: f64, gap_s: f64) -> Vector3<f64> {
    delta
        .map(|d| (d * gap_s).powi(2) / 12.0)
        .add_scalar(q * q * gap_s.powi(3) / 12.0)
}

/// `variance` (body axes, diagonal) in the navigation frame, `c_bn` the
/// body → NED rotation: C D Cᵀ, symmetrised.
pub fn to_navigation_frame(c_bn: &Matrix3<f64>, variance: &Vector3<f64>) -> Matrix3<f64> {
    let m = c_bn * Matrix3::from_diagonal(variance) * c_bn.transpose();
    (m + m.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The q² T³ / 12 of a Brownian bridge, checked by Monte Carlo: rate
    /// paths that random-walk from 0 and are pinned back to 0 at T,
    /// integrated; the trapezoid of the two ends is 0.
    #[test]
    fn the_bridge_variance_is_that_of_pinned_random_walks() {
        let (q, t, n) = (1.3, 0.5, 400usize);
        let dt = t / n as f64;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let runs = 4000;
        let mut sum2 = 0.0;
        for _ in 0..runs {
            let mut w = vec![0.0; n + 1];
            for k in 1..=n {
                let z: f64 = rng.sample(rand_distr::StandardNormal);
                w[k] = w[k - 1] + q * dt.sqrt() * z;
            }
            let end = w[n];
            // Pinned: subtract the line to the end value.
            let integral: f64 = (0..n)
                .map(|k| {
                    let a = w[k] - end * k as f64 / n as f64;
                    let b = w[k + 1] - end * (k + 1) as f64 / n as f64;
                    0.5 * (a + b) * dt
                })
                .sum();
            sum2 += integral * integral;
        }
        let mc = sum2 / runs as f64;
        let want = bridge_variance(&Vector3::zeros(), q, t).x;
        println!("Brownian bridge integral variance: Monte Carlo {mc:.3e}, q² T³ / 12 {want:.3e}");
        // 4000 runs: the estimate's relative 1σ is √(2/4000) = 2.2 %.
        assert!((mc / want - 1.0).abs() < 0.08);
    }

    /// A step of Δ at a uniform time in the gap: its integral's deviation
    /// from the trapezoid has variance (Δ T)² / 12 (Monte Carlo).
    #[test]
    fn a_step_at_an_unknown_time_has_the_bridges_step_variance() {
        let (d, t) = (0.4, 0.5);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let runs = 20_000;
        let trapezoid = 0.5 * d * t;
        let mc = (0..runs)
            .map(|_| {
                let s: f64 = rng.random::<f64>() * t;
                (d * (t - s) - trapezoid).powi(2)
            })
            .sum::<f64>()
            / runs as f64;
        let want = bridge_variance(&Vector3::new(d, 0.0, 0.0), 0.0, t).x;
        println!("step at a uniform time: Monte Carlo {mc:.4e}, (Δ T)² / 12 {want:.4e}");
        assert!((mc / want - 1.0).abs() < 0.05);
    }

    #[test]
    fn the_trapezoid_takes_both_ends() {
        let s = |t_us: u64, w: f64| ImuSample {
            t_us,
            gyro_radps: Vector3::new(w, 0.0, 0.0),
            accel_mps2: Vector3::new(0.0, 0.0, -9.8),
            temperature_c: None,
        };
        let inc = bridge_increment(Some(&s(1_000_000, 0.2)), &s(1_500_000, 0.6), 0.5);
        assert!((inc.dtheta_rad.x - 0.2).abs() < 1e-12);
        assert_eq!(inc.t_start_us, 1_000_000);
        let alone = bridge_increment(None, &s(1_500_000, 0.6), 0.5);
        assert!((alone.dtheta_rad.x - 0.3).abs() < 1e-12);
    }
}
