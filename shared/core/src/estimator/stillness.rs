//! Gyro bias from the vehicle standing still before it navigates.
//!
//! A consumer MEMS gyro's turn-on bias (tenths of a degree per second) tilts
//! whatever the in-motion alignment integrates, and once the filter runs, the
//! tilt it inherits is indistinguishable in level flight from an
//! accelerometer bias. Before take-off the vehicle usually stands still: the
//! mean gyro output is then the bias plus the Earth rate (≤ 7.3e-5 rad/s,
//! left in, and in the reported σ). [`StillnessDetector`] finds still
//! intervals in blocks of [`BLOCK_S`] and averages the gyro over the latest
//! one.
//!
//! A block is still when, within it, the sample standard deviations of the
//! gyro and accelerometer stay below [`StillnessConfig`]'s thresholds and
//! the mean specific force is gravity-sized; consecutive still blocks join
//! a run only while their mean gyro and accelerometer outputs agree (a slow
//! steady rotation has a small spread but a mean that moves). Pure: time
//! comes with each sample.

use nalgebra::Vector3;

/// Length of a detection block, s.
pub const BLOCK_S: f64 = 0.5;

/// Earth rotation rate, rad/s (the part of a still gyro's mean that is not
/// bias).
const EARTH_RATE_RADPS: f64 = 7.292_115e-5;

/// Largest difference between the mean specific-force magnitude and 9.8
/// m/s² in a still block, m/s². An uncalibrated consumer accelerometer
/// reads gravity off by its z bias plus scale (prior 1σ 0.2 m/s² and 0.5 %
/// of g, so ±0.5 m/s² is a 2σ case: survey seed 29 reads 10.33 m/s² at
/// rest and was never found still); a vehicle accelerating vertically by
/// more moves too much for the spread and step tests anyway.
pub const MAX_GRAVITY_OFFSET_MPS2: f64 = 1.0;

/// Thresholds of the stillness test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillnessConfig {
    /// Largest gyro standard deviation within a block, rad/s.
    pub max_gyro_std_radps: f64,
    /// Largest accelerometer standard deviation within a block, m/s².
    pub max_accel_std_mps2: f64,
    /// Largest change of the mean gyro between blocks of one run, rad/s.
    pub max_gyro_step_radps: f64,
    /// Largest change of the mean specific force between blocks, m/s².
    pub max_accel_step_mps2: f64,
    /// Shortest run whose mean is used, s.
    pub min_duration_s: f64,
}

impl Default for StillnessConfig {
    fn default() -> Self {
        Self {
            max_gyro_std_radps: 0.01,
            max_accel_std_mps2: 0.15,
            max_gyro_step_radps: 0.002,
            max_accel_step_mps2: 0.05,
            min_duration_s: 2.0,
        }
    }
}

/// The gyro bias measured over a still interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillGyroBias {
    /// Mean gyro output over the run, rad/s, body FRD (bias + Earth rate).
    pub bias_radps: Vector3<f64>,
    /// 1σ of that estimate per axis, rad/s: the noise of the mean and the
    /// Earth rate left in.
    pub sigma_radps: f64,
    /// Length of the run, s.
    pub duration_s: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: f64,
    dt: f64,
    g: Vector3<f64>,
    g2: Vector3<f64>,
    a: Vector3<f64>,
    a2: Vector3<f64>,
}

impl Sums {
    fn add(&mut self, dt: f64, g: &Vector3<f64>, a: &Vector3<f64>) {
        self.n += 1.0;
        self.dt += dt;
        self.g += g;
        self.g2 += g.component_mul(g);
        self.a += a;
        self.a2 += a.component_mul(a);
    }

    fn mean_g(&self) -> Vector3<f64> {
        self.g / self.n.max(1.0)
    }

    fn mean_a(&self) -> Vector3<f64> {
        self.a / self.n.max(1.0)
    }

    /// Largest per-axis standard deviation of (sum, sum of squares).
    fn std(&self, s: &Vector3<f64>, s2: &Vector3<f64>) -> f64 {
        let n = self.n.max(1.0);
        (0..3)
            .map(|i| (s2[i] / n - (s[i] / n).powi(2)).max(0.0).sqrt())
            .fold(0.0, f64::max)
    }

    fn merge(&mut self, o: &Sums) {
        self.n += o.n;
        self.dt += o.dt;
        self.g += o.g;
        self.g2 += o.g2;
        self.a += o.a;
        self.a2 += o.a2;
    }
}

/// Finds still intervals and averages the gyro over the latest one.
#[derive(Debug, Clone)]
pub struct StillnessDetector {
    cfg: StillnessConfig,
    block: Sums,
    run: Sums,
    last_block: Option<(Vector3<f64>, Vector3<f64>)>,
    latest: Option<StillGyroBias>,
}

impl StillnessDetector {
    /// A detector with `cfg`'s thresholds.
    pub fn new(cfg: StillnessConfig) -> Self {
        Self {
            cfg,
            block: Sums::default(),
            run: Sums::default(),
            last_block: None,
            latest: None,
        }
    }

    /// Adds one raw sample: `dt_s` since the previous one, gyro rad/s and
    /// specific force m/s², body FRD. Non-finite samples are ignored.
    pub fn push(&mut self, dt_s: f64, gyro_radps: &Vector3<f64>, accel_mps2: &Vector3<f64>) {
        let finite = gyro_radps
            .iter()
            .chain(accel_mps2.iter())
            .all(|v| v.is_finite());
        let dt_ok = dt_s.is_finite() && dt_s >= 0.0;
        if !(finite && dt_ok) {
            return;
        }
        self.block.add(dt_s, gyro_radps, accel_mps2);
        if self.block.dt < BLOCK_S {
            return;
        }
        let b = std::mem::take(&mut self.block);
        let (mg, ma) = (b.mean_g(), b.mean_a());
        let still = b.std(&b.g, &b.g2) < self.cfg.max_gyro_std_radps
            && b.std(&b.a, &b.a2) < self.cfg.max_accel_std_mps2
            && (ma.norm() - 9.8).abs() < MAX_GRAVITY_OFFSET_MPS2
            && mg.norm() < 0.2;
        let continues = self.last_block.is_some_and(|(g0, a0)| {
            (mg - g0).amax() < self.cfg.max_gyro_step_radps
                && (ma - a0).amax() < self.cfg.max_accel_step_mps2
        });
        if !still {
            self.run = Sums::default();
            self.last_block = None;
            return;
        }
        if !continues {
            self.run = Sums::default();
        }
        self.run.merge(&b);
        self.last_block = Some((mg, ma));
        if self.run.dt >= self.cfg.min_duration_s {
            let n = self.run.n.max(1.0);
            let noise = self.run.std(&self.run.g, &self.run.g2) / n.sqrt();
            self.latest = Some(StillGyroBias {
                bias_radps: self.run.mean_g(),
                sigma_radps: noise.hypot(EARTH_RATE_RADPS),
                duration_s: self.run.dt,
            });
        }
    }

    /// True while the latest blocks form a still run long enough to use.
    pub fn is_still(&self) -> bool {
        self.last_block.is_some() && self.run.dt >= self.cfg.min_duration_s
    }

    /// The bias measured over the latest still run of at least
    /// `min_duration_s`, if any.
    pub fn latest(&self) -> Option<StillGyroBias> {
        self.latest
    }

    /// Forgets everything.
    pub fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn noisy(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
        let n = Normal::new(0.0, s).expect("σ > 0");
        Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng))
    }

    const DT: f64 = 0.005;

    #[test]
    fn a_still_second_run_recovers_the_bias_within_its_sigma() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let bias = Vector3::new(0.0027, -0.015, 0.0012);
        let grav = Vector3::new(0.1, -0.2, -9.79);
        let mut d = StillnessDetector::new(StillnessConfig::default());
        for _ in 0..(3.0 / DT) as usize {
            let g = bias + noisy(&mut rng, 5e-4);
            let a = grav + noisy(&mut rng, 7e-3);
            d.push(DT, &g, &a);
        }
        let est = d.latest().expect("still for 3 s");
        assert!(d.is_still());
        assert!((est.duration_s - 3.0).abs() < 1e-9);
        // σ of the mean: 5e-4/√600 = 2e-5, plus the Earth rate.
        assert!(est.sigma_radps > 7e-5 && est.sigma_radps < 8e-5, "{est:?}");
        assert!((est.bias_radps - bias).amax() < 4.0 * 2.1e-5, "{est:?}");
    }

    #[test]
    fn motion_breaks_the_run_and_short_runs_are_not_used() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let bias = Vector3::new(0.01, 0.0, 0.0);
        let grav = Vector3::new(0.0, 0.0, -9.81);
        let mut d = StillnessDetector::new(StillnessConfig::default());
        // 1.5 s still: too short.
        for _ in 0..(1.5 / DT) as usize {
            d.push(
                DT,
                &(bias + noisy(&mut rng, 5e-4)),
                &(grav + noisy(&mut rng, 7e-3)),
            );
        }
        assert!(d.latest().is_none() && !d.is_still());
        // Vibration (motors spinning up): the run breaks.
        for _ in 0..(1.0 / DT) as usize {
            d.push(
                DT,
                &(bias + noisy(&mut rng, 0.05)),
                &(grav + noisy(&mut rng, 1.0)),
            );
        }
        assert!(d.latest().is_none());
        // A rotation that speeds up moves the mean block to block and
        // never forms a run.
        let mut t = 0.0;
        for _ in 0..(4.0 / DT) as usize {
            t += DT;
            let yaw = Vector3::new(0.0, 0.0, 0.01 * t);
            d.push(
                DT,
                &(bias + yaw + noisy(&mut rng, 5e-4)),
                &(grav + noisy(&mut rng, 7e-3)),
            );
        }
        assert!(d.latest().is_none(), "{:?}", d.latest());
    }

    #[test]
    fn non_finite_samples_are_ignored() {
        let mut d = StillnessDetector::new(StillnessConfig::default());
        let nan = Vector3::repeat(f64::NAN);
        let g = Vector3::zeros();
        let a = Vector3::new(0.0, 0.0, -9.81);
        for _ in 0..(3.0 / DT) as usize {
            d.push(DT, &nan, &a);
            d.push(DT, &g, &a);
        }
        let est = d.latest().expect("the finite samples form a run");
        assert!(est.bias_radps.iter().all(|v| v.is_finite()));
    }

    /// GIVEN an uncalibrated accelerometer reading 10.33 m/s² at rest (z bias
    /// −0.45 m/s² and +0.8 % scale, survey seed 29) THEN the run is still
    /// found; a block 1.5 m/s² off gravity (a vertical acceleration) is not.
    #[test]
    fn an_uncalibrated_accelerometer_off_gravity_by_half_a_metre_still_counts() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let bias = Vector3::new(0.0003, -0.0027, -0.0050);
        for (fz, still) in [(-10.33, true), (-11.3, false)] {
            let mut d = StillnessDetector::new(StillnessConfig::default());
            for _ in 0..(3.0 / DT) as usize {
                let a = Vector3::new(-0.02, -0.06, fz) + noisy(&mut rng, 7e-3);
                d.push(DT, &(bias + noisy(&mut rng, 5e-4)), &a);
            }
            assert_eq!(d.latest().is_some(), still, "f_z {fz}");
        }
    }
}
