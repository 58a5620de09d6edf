//! The two-pole low-pass filter autopilots run on their IMU data before they
//! stream it, and the delay it puts between a sample's time stamp and the
//! motion the sample describes.
//!
//! ArduPilot's RAW_IMU / SCALED_IMU2 carry the output of
//! `LowPassFilter2p` (a Butterworth biquad from the bilinear transform,
//! pre-warped at the cutoff), with the cutoffs `INS_GYRO_FILTER` and
//! `INS_ACCEL_FILTER`: 20 Hz / 20 Hz on Copter and Plane, 4 Hz / 10 Hz on
//! Rover. At low frequency such a filter is a pure delay — its group delay
//! at DC, 11.25 ms at 20 Hz and 56 ms at 4 Hz — so an estimator that takes
//! the stamps at their word navigates that far in the past, and reports the
//! difference as GPS latency. PX4's HIGHRES_IMU is the mean over the
//! integration interval (`sensor_combined`): no filter of this kind.

use nalgebra::Vector3;
use thiserror::Error;

use crate::maneuver::VehicleKind;

/// A cutoff this filter cannot have.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LowPassError {
    /// The cutoff is not below the Nyquist frequency of the filter's rate.
    #[error("cutoff {cutoff_hz} Hz is not inside (0, {nyquist_hz}) Hz, the band below the Nyquist frequency of a filter run at {} Hz", 2.0 * .nyquist_hz)]
    Cutoff {
        /// The cutoff asked for, Hz.
        cutoff_hz: f64,
        /// Half the filter's sample rate, Hz.
        nyquist_hz: f64,
    },
}

/// Lowest cutoff taken for an autopilot's filter, Hz (its delay 225 ms).
pub const MIN_CUTOFF_HZ: f64 = 1.0;
/// Highest cutoff taken for an autopilot's filter, Hz.
pub const MAX_CUTOFF_HZ: f64 = 1000.0;

/// Whether `f_hz` can be an autopilot filter's cutoff: 0 (no filter, as
/// ArduPilot's 0 disables it) or [`MIN_CUTOFF_HZ`]–[`MAX_CUTOFF_HZ`].
pub fn is_valid_cutoff_hz(f_hz: f64) -> bool {
    f_hz == 0.0 || (MIN_CUTOFF_HZ..=MAX_CUTOFF_HZ).contains(&f_hz)
}

/// Group delay at DC of the continuous two-pole Butterworth low-pass with
/// cutoff `cutoff_hz`: √2 / (2π f_c), s (11.25 ms at 20 Hz). The digital
/// filter run at `f_s` ≥ 10 f_c delays within 4 % of it (within 0.4 ms at
/// 20 Hz from 200 Hz up), so it is the delay of an autopilot's filter whose
/// rate is not known. Zero for a cutoff ≤ 0 or not finite (no filter).
pub fn butterworth2_delay_s(cutoff_hz: f64) -> f64 {
    if cutoff_hz > 0.0 && cutoff_hz.is_finite() {
        std::f64::consts::SQRT_2 / (2.0 * std::f64::consts::PI * cutoff_hz)
    } else {
        0.0
    }
}

/// ArduPilot's default cutoffs of its IMU filters (`INS_GYRO_FILTER`,
/// `INS_ACCEL_FILTER`) for a vehicle, Hz: 20 / 20 on Copter and Plane, 4 /
/// 10 on Rover. What its RAW_IMU carries unless the user tuned them.
pub fn ardupilot_default_cutoffs_hz(vehicle: VehicleKind) -> (f64, f64) {
    match vehicle {
        VehicleKind::Rover => (4.0, 10.0),
        VehicleKind::Multirotor | VehicleKind::Fixedwing => (20.0, 20.0),
    }
}

/// ArduPilot's `LowPassFilter2p` on a triad: a two-pole Butterworth
/// low-pass, direct form II, started at the first sample's value.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth2 {
    b0: f64,
    a1: f64,
    a2: f64,
    sample_hz: f64,
    d1: Vector3<f64>,
    d2: Vector3<f64>,
    started: bool,
}

impl Butterworth2 {
    /// A filter with cutoff `cutoff_hz` run at `sample_hz`, both Hz.
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Result<Self, LowPassError> {
        let nyquist_hz = 0.5 * sample_hz;
        if !(cutoff_hz > 0.0 && cutoff_hz < nyquist_hz && sample_hz.is_finite()) {
            return Err(LowPassError::Cutoff {
                cutoff_hz,
                nyquist_hz,
            });
        }
        let ohm = (std::f64::consts::PI * cutoff_hz / sample_hz).tan();
        let k = 2.0 * std::f64::consts::FRAC_PI_4.cos() * ohm;
        let c = 1.0 + k + ohm * ohm;
        Ok(Self {
            b0: ohm * ohm / c,
            a1: 2.0 * (ohm * ohm - 1.0) / c,
            a2: (1.0 - k + ohm * ohm) / c,
            sample_hz,
            d1: Vector3::zeros(),
            d2: Vector3::zeros(),
            started: false,
        })
    }

    /// Filters one sample (taken at the filter's rate) and returns the
    /// output. The first sample sets the filter's state to its steady state
    /// at that value, as ArduPilot does.
    pub fn apply(&mut self, x: &Vector3<f64>) -> Vector3<f64> {
        if !self.started {
            let d = x / (1.0 + self.a1 + self.a2);
            self.d1 = d;
            self.d2 = d;
            self.started = true;
        }
        let d0 = x - self.d1 * self.a1 - self.d2 * self.a2;
        let y = (d0 + self.d1 * 2.0 + self.d2) * self.b0;
        self.d2 = self.d1;
        self.d1 = d0;
        y
    }

    /// Group delay at DC of this digital filter, s: the lag of its output
    /// behind a ramp, once settled.
    pub fn dc_group_delay_s(&self) -> f64 {
        // Numerator 1 + 2z⁻¹ + z⁻² is centred on one sample; the
        // denominator's delay at z = 1 is Σ k a_k / Σ a_k.
        let den = (self.a1 + 2.0 * self.a2) / (1.0 + self.a1 + self.a2);
        (1.0 - den) / self.sample_hz
    }

    /// Gain at `f_hz`, |H(e^{jωT})|.
    pub fn gain_at(&self, f_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / self.sample_hz;
        let z1 = nalgebra::Complex::new(w.cos(), -w.sin());
        let z2 = z1 * z1;
        let num = (z1 * 2.0 + z2 + 1.0) * self.b0;
        let den = z1 * self.a1 + z2 * self.a2 + 1.0;
        (num / den).norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_passes_dc_and_halves_the_power_at_its_cutoff() {
        for (fs, fc) in [(200.0, 20.0), (400.0, 20.0), (50.0, 4.0), (1000.0, 30.0)] {
            let f = Butterworth2::new(fs, fc).expect("valid");
            let at_cut = f.gain_at(fc);
            println!(
                "fs {fs} fc {fc}: gain at DC {:.6}, at fc {at_cut:.6}",
                f.gain_at(0.0)
            );
            assert!((f.gain_at(0.0) - 1.0).abs() < 1e-12);
            // Pre-warped at the cutoff: −3 dB there exactly.
            assert!((at_cut - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);
            // Two poles: −12 dB per octave well above the cutoff.
            assert!(f.gain_at(2.0 * fc) < 0.25);
        }
    }

    #[test]
    fn a_settled_ramp_lags_by_the_dc_group_delay() {
        for (fs, fc) in [(200.0, 20.0), (400.0, 20.0), (400.0, 4.0), (1000.0, 10.0)] {
            let mut f = Butterworth2::new(fs, fc).expect("valid");
            let slope = Vector3::new(1.0, -2.0, 0.5);
            let n = (fs * 5.0) as usize;
            let mut y = Vector3::zeros();
            for k in 0..=n {
                y = f.apply(&(slope * (k as f64 / fs)));
            }
            let t_end = n as f64 / fs;
            let lag = (slope * t_end - y).component_div(&slope);
            let want = f.dc_group_delay_s();
            println!(
                "fs {fs} fc {fc}: ramp lag {:.6} ms, DC group delay {:.6} ms, analog {:.6} ms",
                lag.x * 1e3,
                want * 1e3,
                butterworth2_delay_s(fc) * 1e3
            );
            for l in lag.iter() {
                assert!((l - want).abs() < 1e-9, "{l} against {want}");
            }
            // From 10 f_c up the digital delay is the analog one within 4 %.
            assert!((want / butterworth2_delay_s(fc) - 1.0).abs() < 0.04);
        }
    }

    #[test]
    fn a_constant_input_passes_from_the_first_sample() {
        let mut f = Butterworth2::new(400.0, 20.0).expect("valid");
        let x = Vector3::new(0.1, -9.8, 3.0);
        for _ in 0..5 {
            assert!((f.apply(&x) - x).amax() < 1e-12);
        }
    }

    #[test]
    fn a_cutoff_outside_the_nyquist_band_is_refused() {
        for (fs, fc) in [
            (50.0, 25.0),
            (50.0, 30.0),
            (200.0, 0.0),
            (200.0, -1.0),
            (200.0, f64::NAN),
        ] {
            let e = Butterworth2::new(fs, fc).expect_err("refused");
            println!("{e}");
        }
        assert_eq!(butterworth2_delay_s(0.0), 0.0);
        assert_eq!(butterworth2_delay_s(f64::NAN), 0.0);
    }
}
