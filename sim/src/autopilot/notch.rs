//! ArduPilot's gyro backend running its harmonic notch
//! ([`mavins_core::notch`]) on the simulated samples.
//!
//! ArduPilot runs the notches at its gyro backend's rate (about 1 kHz),
//! above the simulated IMU's 200–400 Hz. Between two simulated samples the
//! backend sees the rate interpolated linearly, at sub-steps as close to
//! [`ARDUPILOT_GYRO_BACKEND_HZ`] as divide the interval (five at 200 Hz,
//! three at 400 Hz: 1.2 kHz); what is streamed is the output at the
//! sample's time. A linear interpolation passes a ramp unchanged, so the
//! stream lags the motion by the notches' DC group delay at that rate
//! (the defaults' 1.65 ms at 1 kHz, 1.67 ms at 1.2 kHz).

use mavins_core::notch::{HarmonicNotch, HarmonicNotchFilter, ARDUPILOT_GYRO_BACKEND_HZ};
use nalgebra::Vector3;

/// `INS_HNTCH_OPTS` for `notch`: double (bit 0) or triple (bit 4),
/// multi-source (bit 1) when it notches more than one source.
pub fn ardupilot_notch_opts(notch: &HarmonicNotch) -> u32 {
    let composite = match notch.composite {
        2 => 1,
        3 => 1 << 4,
        _ => 0,
    };
    composite | if notch.sources > 1 { 1 << 1 } else { 0 }
}

/// Most sub-steps per simulated sample (a 1 s hole at 1 kHz).
const MAX_SUBSTEPS: u64 = 1000;

/// The notch on the gyro as ArduPilot's backend runs it; see the
/// [module documentation](self).
#[derive(Debug, Clone, PartialEq)]
pub struct GyroNotchBackend {
    notch: HarmonicNotch,
    filter: HarmonicNotchFilter,
    /// The backend's rate the filter was built for, Hz.
    built_hz: f64,
    last: Option<(u64, Vector3<f64>)>,
}

impl GyroNotchBackend {
    /// The backend running `notch`.
    pub fn new(notch: HarmonicNotch) -> Self {
        Self {
            notch,
            filter: notch.filter(ARDUPILOT_GYRO_BACKEND_HZ),
            built_hz: ARDUPILOT_GYRO_BACKEND_HZ,
            last: None,
        }
    }

    /// The notch.
    pub fn notch(&self) -> HarmonicNotch {
        self.notch
    }

    /// The gyro sample `gyro_radps` at `t_us` through the notch.
    pub fn apply(&mut self, t_us: u64, gyro_radps: &Vector3<f64>) -> Vector3<f64> {
        let Some((t0, g0)) = self.last.filter(|(t0, _)| t_us > *t0) else {
            if self.last.is_none() {
                self.last = Some((t_us, *gyro_radps));
                return self.filter.apply(gyro_radps);
            }
            // A repeated or earlier stamp: the sample as it is.
            return *gyro_radps;
        };
        let dt_s = (t_us - t0) as f64 * 1e-6;
        let n = ((dt_s * ARDUPILOT_GYRO_BACKEND_HZ).round() as u64).clamp(1, MAX_SUBSTEPS);
        let rate_hz = n as f64 / dt_s;
        if (rate_hz - self.built_hz).abs() > 1e-6 * rate_hz {
            self.rebuild(rate_hz);
        }
        let mut out = *gyro_radps;
        for j in 1..=n {
            let w = j as f64 / n as f64;
            out = self.filter.apply(&(g0 + (gyro_radps - g0) * w));
        }
        self.last = Some((t_us, *gyro_radps));
        out
    }

    /// The notch's delay at the rate it runs at, s.
    pub fn delay_s(&self) -> f64 {
        self.notch.delay_s(self.built_hz)
    }

    /// A filter for `rate_hz` (the sample interval changed), its state
    /// kept: the coefficients change, the past inputs and outputs do not.
    fn rebuild(&mut self, rate_hz: f64) {
        let mut f = self.notch.filter(rate_hz);
        f.take_state_from(&self.filter);
        self.filter = f;
        self.built_hz = rate_hz;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// GIVEN a yaw-rate ramp sampled at 200 and 400 Hz WHEN the backend
    /// runs the defaults' notch on it THEN the output lags the ramp by the
    /// notch's delay at the backend's rate, within 2 % of 1 kHz's.
    #[test]
    fn the_streamed_gyro_lags_a_ramp_by_the_notchs_delay() {
        for rate in [200u64, 400] {
            let mut b = GyroNotchBackend::new(HarmonicNotch::ARDUPILOT_DEFAULT);
            let slope = 0.5;
            let dt_us = 1_000_000 / rate;
            let mut out = Vector3::zeros();
            let mut t_us = 0;
            for k in 0..2 * rate {
                t_us = k * dt_us;
                out = b.apply(t_us, &Vector3::repeat(slope * t_us as f64 * 1e-6));
            }
            let lag = t_us as f64 * 1e-6 - out.z / slope;
            let at_1k = HarmonicNotch::ARDUPILOT_DEFAULT.delay_s(ARDUPILOT_GYRO_BACKEND_HZ);
            println!(
                "{rate} Hz: lag {:.4} ms, the notch's {:.4} ms, at 1 kHz {:.4} ms",
                lag * 1e3,
                b.delay_s() * 1e3,
                at_1k * 1e3
            );
            assert!((lag - b.delay_s()).abs() < 1e-7);
            assert!((lag / at_1k - 1.0).abs() < 0.02);
        }
    }
}
