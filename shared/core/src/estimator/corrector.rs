//! The corrector (the paper's `Wcorr`): the sensor-error compensation fed
//! back to the IMU inputs, with its integrators.
//!
//! Compensation uses the shared IMU error model: the corrector holds a
//! [`TriadCalibration`] per triad (bias, scale factor, misalignment) and
//! inverts the measurement equation `y = (I + S)(I + M) x + b` exactly.
//! Closed loop adds each estimated sensor-error correction into these
//! calibrations (an integrator). Two-loop adds a second integrator: the
//! drift *rate* of each bias, estimated by the filter as its own error
//! state ([`Block::GyroBiasRate`], [`Block::AccelBiasRate`]) and fed back
//! here like the bias, extrapolates the bias compensation between
//! measurements — astatism of second order for a bias ramp (the paper's
//! conclusion 2c) with the filter's own gain on the rate, so the
//! integrator adds no more noise than the rate's information allows.

use nalgebra::{DVector, Matrix3, Vector3};

use super::error_dynamics::markov_decay;
use super::layout::{Block, StateLayout};
use crate::imu_error::{TriadCalibration, TriadErrorModel};
use crate::sample::ImuSample;

/// Off-diagonal index pairs of the misalignment state, in layout order.
pub const MISALIGNMENT_INDEX: [(usize, usize); 6] =
    [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)];

/// One triad's compensation with its cached inverse sensor matrix.
#[derive(Debug, Clone)]
struct TriadCompensation {
    model: TriadErrorModel,
    k_inv: Matrix3<f64>,
}

impl TriadCompensation {
    fn new(calibration: TriadCalibration) -> Self {
        let mut t = Self {
            model: TriadErrorModel {
                calibration,
                ..TriadErrorModel::default()
            },
            k_inv: Matrix3::identity(),
        };
        t.refresh();
        t
    }

    fn refresh(&mut self) {
        let k = self.model.effective_matrix(None);
        self.k_inv = k.try_inverse().unwrap_or_else(Matrix3::identity);
    }

    /// The true input for reading `y`, with `extra_bias` (the in-run
    /// part's compensation) on top of the calibration's bias.
    fn compensate(&self, y: &Vector3<f64>, extra_bias: &Vector3<f64>) -> Vector3<f64> {
        self.k_inv * (y - self.model.calibration.bias - extra_bias)
    }
}

/// Sensor-error compensation applied to every IMU sample.
#[derive(Debug, Clone)]
pub struct Corrector {
    gyro: TriadCompensation,
    accel: TriadCompensation,
    gyro_bias_rate: Vector3<f64>,
    accel_bias_rate: Vector3<f64>,
    two_loop: bool,
    /// The biases' in-run parts fed back (`states.in_run_bias`), decaying
    /// with their correlation times (gyro, accelerometer), s.
    gyro_in_run: Vector3<f64>,
    accel_in_run: Vector3<f64>,
    in_run_tau_s: Option<(f64, f64)>,
}

impl Corrector {
    /// A corrector starting from prior calibrations (from a calibration file,
    /// or perfect). `two_loop` enables the drift-rate integrator (the
    /// filter must then carry the bias-rate states).
    pub fn new(gyro: TriadCalibration, accel: TriadCalibration, two_loop: bool) -> Self {
        Self {
            gyro: TriadCompensation::new(gyro),
            accel: TriadCompensation::new(accel),
            gyro_bias_rate: Vector3::zeros(),
            accel_bias_rate: Vector3::zeros(),
            two_loop,
            gyro_in_run: Vector3::zeros(),
            accel_in_run: Vector3::zeros(),
            in_run_tau_s: None,
        }
    }

    /// Holds the biases' in-run parts (the filter's
    /// [`Block::GyroBiasInRun`] / [`Block::AccelBiasInRun`]) as a
    /// compensation that decays with the Gauss–Markov correlation times
    /// `gyro_tau_s`, `accel_tau_s` (s) — the mean of the Markov process the
    /// filter models, so that the error left behind decays as the filter
    /// expects.
    pub fn with_in_run_decay(mut self, gyro_tau_s: f64, accel_tau_s: f64) -> Self {
        self.in_run_tau_s = Some((gyro_tau_s, accel_tau_s));
        self
    }

    /// The gyro bias's in-run part compensated now, rad/s (zero without
    /// `states.in_run_bias`).
    pub fn gyro_in_run(&self) -> Vector3<f64> {
        self.gyro_in_run
    }

    /// The accelerometer bias's in-run part compensated now, m/s².
    pub fn accel_in_run(&self) -> Vector3<f64> {
        self.accel_in_run
    }

    /// The gyro calibration in force.
    pub fn gyro(&self) -> &TriadCalibration {
        &self.gyro.model.calibration
    }

    /// The accelerometer calibration in force.
    pub fn accel(&self) -> &TriadCalibration {
        &self.accel.model.calibration
    }

    /// Replaces the gyro bias compensation (rad/s, body FRD), e.g. with one
    /// measured while the vehicle stood still.
    pub fn set_gyro_bias(&mut self, bias_radps: Vector3<f64>) {
        self.gyro.model.calibration.bias = bias_radps;
    }

    /// Replaces the accelerometer bias compensation (m/s², body FRD), e.g.
    /// with one measured from yaw turns while hovering.
    pub fn set_accel_bias(&mut self, bias_mps2: Vector3<f64>) {
        self.accel.model.calibration.bias = bias_mps2;
    }

    /// Replaces both triads' calibrations (bias, scale factor,
    /// misalignment; what the filter fed back is lost), keeping the in-run
    /// parts and drift rates.
    pub fn set_calibration(&mut self, gyro: TriadCalibration, accel: TriadCalibration) {
        self.gyro = TriadCompensation::new(gyro);
        self.accel = TriadCompensation::new(accel);
    }

    /// Replaces the two-loop drift rates (gyro rad/s², accelerometer
    /// m/s³).
    pub fn set_bias_rates(&mut self, gyro_radps2: Vector3<f64>, accel_mps3: Vector3<f64>) {
        self.gyro_bias_rate = gyro_radps2;
        self.accel_bias_rate = accel_mps3;
    }

    /// Learnt gyro bias drift rate (two-loop), rad/s².
    pub fn gyro_bias_rate(&self) -> Vector3<f64> {
        self.gyro_bias_rate
    }

    /// Learnt accelerometer bias drift rate (two-loop), m/s³.
    pub fn accel_bias_rate(&self) -> Vector3<f64> {
        self.accel_bias_rate
    }

    /// Removes the estimated sensor errors from a sample.
    pub fn compensate(&self, s: &ImuSample) -> ImuSample {
        ImuSample {
            gyro_radps: self.gyro.compensate(&s.gyro_radps, &self.gyro_in_run),
            accel_mps2: self.accel.compensate(&s.accel_mps2, &self.accel_in_run),
            ..*s
        }
    }

    /// Two-loop: extrapolates the biases by their learnt rates over `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        if self.two_loop {
            self.gyro.model.calibration.bias += self.gyro_bias_rate * dt_s;
            self.accel.model.calibration.bias += self.accel_bias_rate * dt_s;
        }
        if let Some((tg, ta)) = self.in_run_tau_s {
            self.gyro_in_run *= markov_decay(dt_s, tg);
            self.accel_in_run *= markov_decay(dt_s, ta);
        }
    }

    /// Feeds the sensor-error part of the error estimate `x` into the
    /// compensation (the integrator) and, for two-loop, the bias-rate part
    /// into the rate integrator. The caller zeroes what was fed back in the
    /// filter.
    pub fn absorb(&mut self, layout: &StateLayout, x: &DVector<f64>) {
        let v3 = |b: Block| {
            layout
                .offset(b)
                .map(|o| Vector3::new(x[o], x[o + 1], x[o + 2]))
        };
        if let Some(db) = v3(Block::GyroBias) {
            self.gyro.model.calibration.bias += db;
        }
        if let Some(db) = v3(Block::AccelBias) {
            self.accel.model.calibration.bias += db;
        }
        if let Some(dg) = v3(Block::GyroBiasInRun) {
            self.gyro_in_run += dg;
        }
        if let Some(dg) = v3(Block::AccelBiasInRun) {
            self.accel_in_run += dg;
        }
        if self.two_loop {
            if let Some(dr) = v3(Block::GyroBiasRate) {
                self.gyro_bias_rate += dr;
            }
            if let Some(dr) = v3(Block::AccelBiasRate) {
                self.accel_bias_rate += dr;
            }
        }
        // Scale factors and misalignment: the measurement equation is
        // (I + S)(I + M); a small error δs, δM adds to the calibration.
        if let Some(ds) = v3(Block::GyroScale) {
            self.gyro.model.calibration.scale_factor += ds;
        }
        if let Some(ds) = v3(Block::AccelScale) {
            self.accel.model.calibration.scale_factor += ds;
        }
        for (b, triad) in [(Block::GyroMisalignment, 0), (Block::AccelMisalignment, 1)] {
            if let Some(o) = layout.offset(b) {
                let cal = if triad == 0 {
                    &mut self.gyro.model.calibration
                } else {
                    &mut self.accel.model.calibration
                };
                for (k, (i, j)) in MISALIGNMENT_INDEX.iter().enumerate() {
                    cal.misalignment[(*i, *j)] += x[o + k];
                }
            }
        }
        self.gyro.refresh();
        self.accel.refresh();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::layout::StateSelection;

    #[test]
    fn compensation_inverts_the_shared_error_model() {
        let mut cal = TriadCalibration {
            bias: Vector3::new(0.01, -0.02, 0.03),
            scale_factor: Vector3::new(0.01, -0.005, 0.002),
            ..TriadCalibration::default()
        };
        cal.misalignment[(0, 1)] = 0.01;
        cal.misalignment[(2, 0)] = -0.02;
        let model = TriadErrorModel {
            calibration: cal,
            ..TriadErrorModel::default()
        };
        let x = Vector3::new(0.5, -1.0, 2.0);
        let y = model.apply(&x, None, &Vector3::zeros(), &Vector3::zeros());
        let c = Corrector::new(cal, cal, false);
        let s = ImuSample {
            t_us: 0,
            gyro_radps: y,
            accel_mps2: y,
            temperature_c: None,
        };
        assert!((c.compensate(&s).gyro_radps - x).norm() < 1e-14);
    }

    #[test]
    fn two_loop_feeds_the_rate_back_and_extrapolates_the_bias() {
        let layout = StateLayout::new(&StateSelection {
            bias_rates: true,
            ..StateSelection::core_only()
        });
        let rate = layout.offset(Block::GyroBiasRate).expect("rate states");
        let mut x = DVector::zeros(layout.dim());
        x[9] = 1e-3;
        x[rate] = 1e-4;
        let mut c = Corrector::new(
            TriadCalibration::default(),
            TriadCalibration::default(),
            true,
        );
        c.absorb(&layout, &x);
        assert!((c.gyro().bias.x - 1e-3).abs() < 1e-15);
        assert!((c.gyro_bias_rate().x - 1e-4).abs() < 1e-15);
        c.advance(2.0);
        assert!((c.gyro().bias.x - 1.2e-3).abs() < 1e-15);
        // Closed loop: the same estimate moves the bias only.
        let mut closed = Corrector::new(
            TriadCalibration::default(),
            TriadCalibration::default(),
            false,
        );
        closed.absorb(&layout, &x);
        closed.advance(2.0);
        assert!((closed.gyro().bias.x - 1e-3).abs() < 1e-15);
        assert_eq!(closed.gyro_bias_rate().x, 0.0);
    }

    /// With `states.in_run_bias`, the in-run part fed back decays with its
    /// correlation time (the Markov process's mean), the constant part
    /// stays; the compensation subtracts both.
    #[test]
    fn the_in_run_part_decays_as_its_markov_mean() {
        let layout = StateLayout::new(&StateSelection {
            in_run_bias: true,
            ..StateSelection::core_only()
        });
        let o = layout.offset(Block::GyroBiasInRun).expect("in-run states");
        let mut x = DVector::zeros(layout.dim());
        x[9] = 1e-3;
        x[o] = 4e-4;
        let mut c = Corrector::new(
            TriadCalibration::default(),
            TriadCalibration::default(),
            false,
        )
        .with_in_run_decay(30.0, 30.0);
        c.absorb(&layout, &x);
        let s = ImuSample {
            t_us: 0,
            gyro_radps: Vector3::new(1.4e-3, 0.0, 0.0),
            accel_mps2: Vector3::zeros(),
            temperature_c: None,
        };
        assert!(c.compensate(&s).gyro_radps.x.abs() < 1e-15);
        for _ in 0..3000 {
            c.advance(0.01); // 30 s
        }
        assert!((c.gyro().bias.x - 1e-3).abs() < 1e-15);
        let expect = 4e-4 * (-1.0f64).exp();
        assert!((c.gyro_in_run().x - expect).abs() < 1e-12 * 4e-4);
        let left = c.compensate(&s).gyro_radps.x;
        assert!((left - (4e-4 - expect)).abs() < 1e-15, "{left:e}");
    }
}
