//! Undoes the delay of what the autopilot does to the IMU values before it
//! streams them ([`UpstreamImu`]): each sample is re-stamped at the time
//! its values describe, so the strapdown, the GPS latencies and every
//! output live on the vehicle's own time line.
//!
//! - ArduPilot low-pass filters them ([`crate::lowpass`]): a gyro filtered
//!   at cutoff f_g reads at t what the body did at t − τ_g,
//!   τ_g = √2 / (2π f_g) (and the accelerometer τ_a likewise).
//! - PX4's HIGHRES_IMU is the mean over its integration interval T
//!   (`IMU_INTEG_RATE`, 200 Hz by default: T = 5 ms), stamped at the
//!   interval's last raw sample: the trapezoidal integral of the samples
//!   over [t − T, t] divided by T is, for any motion linear over T, the
//!   value at t − T / 2 ([`interval_mean_delay_s`]), 2.5 ms by default.
//!
//! - ArduPilot's harmonic notches ([`crate::notch`]) delay the gyro alone,
//!   before its low-pass filter: their summed DC group delay.
//!
//! These add per triad. With τ = max(τ_g, τ_a) the sample read at t
//! becomes a sample at t − τ: the more delayed triad as read, the other one
//! read Δ = |τ_g − τ_a| earlier, interpolated linearly between the samples
//! around that time.

use std::collections::VecDeque;

use crate::lowpass::butterworth2_delay_s;
use crate::sample::ImuSample;

/// Longest interval between two kept samples that is interpolated across,
/// µs: over a longer one (a bridged gap) the later sample is taken.
const MAX_INTERPOLATED_US: u64 = 50_000;
/// Most samples kept (Δ is at most 225 ms, cutoffs being at least 1 Hz).
const MAX_KEPT: usize = 4096;

/// What the autopilot did to the IMU values it streams; see the
/// [module documentation](self).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct UpstreamImu {
    /// Cutoff of its two-pole low-pass filter on the gyro (ArduPilot
    /// `INS_GYRO_FILTER`), Hz; 0: none.
    pub gyro_lowpass_hz: f64,
    /// The same on the accelerometer (ArduPilot `INS_ACCEL_FILTER`), Hz.
    pub accel_lowpass_hz: f64,
    /// Each sample is the mean over this interval ending at its stamp, s
    /// (PX4's HIGHRES_IMU: 1 / `IMU_INTEG_RATE`); 0: instantaneous samples.
    pub integration_interval_s: f64,
    /// The gyro's delay through notch filters before the low-pass
    /// (ArduPilot's harmonic notches, [`crate::notch`]), s; 0: none.
    #[serde(default)]
    pub gyro_notch_delay_s: f64,
}

impl UpstreamImu {
    /// Nothing done upstream.
    pub const NONE: Self = Self {
        gyro_lowpass_hz: 0.0,
        accel_lowpass_hz: 0.0,
        integration_interval_s: 0.0,
        gyro_notch_delay_s: 0.0,
    };

    /// What `imu` says.
    pub fn of_config(imu: &crate::increment::RateIntegratorConfig) -> Self {
        Self {
            gyro_lowpass_hz: imu.gyro_lowpass_hz,
            accel_lowpass_hz: imu.accel_lowpass_hz,
            integration_interval_s: imu.integration_interval_s,
            gyro_notch_delay_s: imu.gyro_notch_delay_s,
        }
    }

    /// Low-pass filters only (ArduPilot), Hz.
    pub fn lowpass(gyro_hz: f64, accel_hz: f64) -> Self {
        Self {
            gyro_lowpass_hz: gyro_hz,
            accel_lowpass_hz: accel_hz,
            ..Self::NONE
        }
    }

    /// An interval mean only (PX4), s.
    pub fn interval_mean(interval_s: f64) -> Self {
        Self {
            integration_interval_s: interval_s,
            ..Self::NONE
        }
    }

    /// Cutoffs 0 or 1–1000 Hz ([`crate::lowpass::is_valid_cutoff_hz`]), an
    /// interval 0 or within [`INTEGRATION_INTERVAL_RANGE_S`], a notch delay
    /// within [`is_valid_notch_delay_s`].
    pub fn is_valid(&self) -> bool {
        crate::lowpass::is_valid_cutoff_hz(self.gyro_lowpass_hz)
            && crate::lowpass::is_valid_cutoff_hz(self.accel_lowpass_hz)
            && is_valid_integration_interval_s(self.integration_interval_s)
            && is_valid_notch_delay_s(self.gyro_notch_delay_s)
    }

    /// The gyro's and the accelerometer's delays, s: each low-pass filter's
    /// DC group delay plus half the integration interval, and the gyro's
    /// notch delay.
    pub fn delays_s(&self) -> (f64, f64) {
        let mean = interval_mean_delay_s(self.integration_interval_s);
        let notch = if is_valid_notch_delay_s(self.gyro_notch_delay_s) {
            self.gyro_notch_delay_s
        } else {
            0.0
        };
        (
            butterworth2_delay_s(self.gyro_lowpass_hz) + mean + notch,
            butterworth2_delay_s(self.accel_lowpass_hz) + mean,
        )
    }
}

/// Integration intervals taken, s: PX4 constrains `IMU_INTEG_RATE` to
/// 100–1000 Hz (10–1 ms); 0.1–50 ms leaves room for other stacks.
pub const INTEGRATION_INTERVAL_RANGE_S: (f64, f64) = (1e-4, 0.05);

/// Longest notch delay taken, s: 24 biquads at 10 Hz (ArduPilot's lowest
/// `FREQ`) delay about 50 ms.
pub const MAX_NOTCH_DELAY_S: f64 = 0.05;

/// A notch delay the estimator takes: 0 (none) to [`MAX_NOTCH_DELAY_S`], s.
pub fn is_valid_notch_delay_s(delay_s: f64) -> bool {
    (0.0..=MAX_NOTCH_DELAY_S).contains(&delay_s)
}

/// 0 (instantaneous samples) or an interval within
/// [`INTEGRATION_INTERVAL_RANGE_S`], s.
pub fn is_valid_integration_interval_s(interval_s: f64) -> bool {
    let (lo, hi) = INTEGRATION_INTERVAL_RANGE_S;
    interval_s == 0.0 || (lo..=hi).contains(&interval_s)
}

/// The time a mean over the `interval_s` before its stamp describes, as a
/// delay behind the stamp, s: half the interval (exact for a motion linear
/// over it; PX4's trapezoidal integration of its raw samples keeps that).
/// 0 for 0 or a value that is not finite and positive.
pub fn interval_mean_delay_s(interval_s: f64) -> f64 {
    if interval_s.is_finite() && interval_s > 0.0 {
        0.5 * interval_s
    } else {
        0.0
    }
}

/// Re-stamps IMU samples by the upstream delay; see the
/// [module documentation](self).
#[derive(Debug, Clone, PartialEq)]
pub struct UpstreamDelay {
    gyro_delay_us: u64,
    accel_delay_us: u64,
    /// Samples as read, oldest first, reaching back Δ before the newest.
    read: VecDeque<ImuSample>,
}

impl UpstreamDelay {
    /// The compensation of `upstream` (a cutoff of 0 or not finite: that
    /// triad is not filtered; an interval of 0: instantaneous samples).
    pub fn new(upstream: &UpstreamImu) -> Self {
        let (g, a) = upstream.delays_s();
        let us = |d: f64| (d * 1e6).round() as u64;
        Self {
            gyro_delay_us: us(g),
            accel_delay_us: us(a),
            read: VecDeque::new(),
        }
    }

    /// The gyro's and the accelerometer's delays, s.
    pub fn delays_s(&self) -> (f64, f64) {
        (
            self.gyro_delay_us as f64 * 1e-6,
            self.accel_delay_us as f64 * 1e-6,
        )
    }

    /// How much earlier than its stamp a compensated sample is stamped, µs.
    pub fn shift_us(&self) -> u64 {
        self.gyro_delay_us.max(self.accel_delay_us)
    }

    /// Forgets the samples kept (after a gap the estimator restarts at).
    pub fn clear(&mut self) {
        self.read.clear();
    }

    /// The sample `s` (as read) re-stamped at the time its values describe.
    /// A sample not after the last kept one (the estimator refuses it
    /// later) is re-stamped but not kept.
    pub fn compensate(&mut self, s: &ImuSample) -> ImuSample {
        let shift = self.shift_us();
        let mut out = *s;
        out.t_us = s.t_us.saturating_sub(shift);
        let lead_us = self.gyro_delay_us.abs_diff(self.accel_delay_us);
        if lead_us == 0 {
            return out;
        }
        if self.read.back().is_none_or(|b| s.t_us > b.t_us) {
            self.read.push_back(*s);
        }
        let want_us = s.t_us.saturating_sub(lead_us);
        while (self.read.len() > 2 && self.read[1].t_us <= want_us) || self.read.len() > MAX_KEPT {
            self.read.pop_front();
        }
        let earlier = self.read_at(want_us).unwrap_or(*s);
        if self.gyro_delay_us < self.accel_delay_us {
            out.gyro_radps = earlier.gyro_radps;
        } else {
            out.accel_mps2 = earlier.accel_mps2;
        }
        out
    }

    /// The reading at `t_us`, interpolated between the kept samples (the
    /// oldest one before them; the later one across a gap).
    fn read_at(&self, t_us: u64) -> Option<ImuSample> {
        let a = self.read.front()?;
        let Some(b) = self
            .read
            .get(1)
            .filter(|b| b.t_us > a.t_us && t_us > a.t_us)
        else {
            return Some(*a);
        };
        if b.t_us - a.t_us > MAX_INTERPOLATED_US {
            return Some(*b);
        }
        let w = ((t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64).min(1.0);
        Some(ImuSample {
            t_us,
            gyro_radps: a.gyro_radps + (b.gyro_radps - a.gyro_radps) * w,
            accel_mps2: a.accel_mps2 + (b.accel_mps2 - a.accel_mps2) * w,
            temperature_c: b.temperature_c,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lowpass::Butterworth2;
    use nalgebra::Vector3;

    /// A body rate and a specific force that are smooth functions of time.
    fn truth(t_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let w = 2.0 * std::f64::consts::PI * 0.5;
        (
            Vector3::new((w * t_s).sin(), 0.3 * (w * t_s).cos(), 0.1 * t_s),
            Vector3::new(2.0 * (w * t_s).cos(), -1.0, -9.8 + 0.5 * (w * t_s).sin()),
        )
    }

    /// Filters the truth as an autopilot at `fs` Hz does, compensates, and
    /// returns the largest error of each triad against the truth at the
    /// re-stamped times after 2 s, in units of its own 0.5 Hz amplitude.
    fn worst_after_compensation(fs: f64, fg: f64, fa: f64, on: bool) -> (f64, f64) {
        let mut g = Butterworth2::new(fs, fg).expect("gyro filter");
        let mut a = Butterworth2::new(fs, fa).expect("accel filter");
        let mut comp = UpstreamDelay::new(&if on {
            UpstreamImu::lowpass(fg, fa)
        } else {
            UpstreamImu::NONE
        });
        let (mut eg, mut ea) = (0.0f64, 0.0f64);
        for k in 0..(6.0 * fs) as u64 {
            let t_us = (k as f64 * 1e6 / fs).round() as u64;
            let (w, f) = truth(t_us as f64 * 1e-6);
            let read = ImuSample {
                t_us,
                gyro_radps: g.apply(&w),
                accel_mps2: a.apply(&f),
                temperature_c: None,
            };
            let s = comp.compensate(&read);
            if t_us < 2_000_000 {
                continue;
            }
            let (w0, f0) = truth(s.t_us as f64 * 1e-6);
            eg = eg.max((s.gyro_radps - w0).amax());
            ea = ea.max((s.accel_mps2 - f0).amax() / 2.0);
        }
        (eg, ea)
    }

    #[test]
    fn the_compensated_stream_matches_the_motion_at_its_new_stamps() {
        // ArduCopter's 20 / 20 Hz at its 400 Hz loop; ArduRover's 4 / 10 Hz.
        for (fs, fg, fa) in [(400.0, 20.0, 20.0), (400.0, 4.0, 10.0), (200.0, 20.0, 10.0)] {
            let raw = worst_after_compensation(fs, fg, fa, false);
            let fixed = worst_after_compensation(fs, fg, fa, true);
            println!(
                "fs {fs} Hz, cutoffs {fg} / {fa} Hz: worst error (of the amplitude) gyro {:.4} → {:.4}, accel {:.4} → {:.4}",
                raw.0, fixed.0, raw.1, fixed.1
            );
            // Uncompensated: a delay of τ at 0.5 Hz is an error of 2π·0.5·τ.
            let tau_g = butterworth2_delay_s(fg);
            assert!(raw.0 > 0.8 * std::f64::consts::PI * tau_g, "{raw:?}");
            // Compensated: what is left is the filter's gain droop at 0.5 Hz
            // and its delay's frequency dependence, both second order.
            assert!(fixed.0 < 0.1 * raw.0 && fixed.1 < 0.1 * raw.1, "{fixed:?}");
        }
    }

    /// GIVEN Rover's 4 / 10 Hz filters (the accelerometer read 33.8 ms
    /// earlier than the gyro) WHEN a 0.5 s gap, a repeated stamp and one
    /// going back come in THEN no reading from before the gap is mixed in,
    /// and stamps out of order are re-stamped but not kept.
    #[test]
    fn gaps_and_stamps_out_of_order_do_not_leak_into_the_interpolation() {
        let mut c = UpstreamDelay::new(&UpstreamImu::lowpass(4.0, 10.0));
        let at = |t_us: u64, a: f64| ImuSample {
            t_us,
            gyro_radps: Vector3::zeros(),
            accel_mps2: Vector3::new(a, 0.0, -9.8),
            temperature_c: None,
        };
        for k in 0..100u64 {
            c.compensate(&at(1_000_000 + k * 2_500, 1.0));
        }
        // After the gap the accelerometer reads 5 m/s²: what came 33.8 ms
        // earlier is inside the gap, so the later sample, not a blend.
        let after = c.compensate(&at(1_750_000, 5.0));
        assert_eq!(after.accel_mps2.x, 5.0);
        assert_eq!(after.t_us, 1_750_000 - 56_270);
        // A repeat and a step back: re-stamped, not kept.
        assert_eq!(c.compensate(&at(1_750_000, 7.0)).t_us, 1_750_000 - 56_270);
        assert_eq!(c.compensate(&at(1_740_000, 9.0)).t_us, 1_740_000 - 56_270);
        assert_eq!(c.read.back().map(|s| s.accel_mps2.x), Some(5.0));
        c.clear();
        assert!(c.read.is_empty());
    }

    /// GIVEN PX4's HIGHRES_IMU — raw samples at 1 kHz, integrated
    /// trapezoidally over 5 ms and divided by it, stamped at the interval's
    /// last raw sample — of a smooth motion WHEN compensated for a 5 ms
    /// interval mean THEN each sample matches the motion at its new stamp,
    /// 2.5 ms earlier, where the stamps as sent are off by the motion's
    /// change over 2.5 ms.
    #[test]
    fn an_interval_mean_describes_the_middle_of_its_interval() {
        let mut comp = UpstreamDelay::new(&UpstreamImu::interval_mean(0.005));
        assert_eq!(comp.shift_us(), 2_500);
        let (mut raw_err, mut fixed_err) = (0.0f64, 0.0f64);
        let raw_at = |k: u64| truth(k as f64 * 1e-3);
        for n in 1..1200u64 {
            // Raw samples k = 5(n−1) … 5n; the trapezoid over them.
            let (mut w, mut f) = (Vector3::zeros(), Vector3::zeros());
            for k in 5 * (n - 1)..5 * n {
                let (w0, f0) = raw_at(k);
                let (w1, f1) = raw_at(k + 1);
                w += (w0 + w1) * 0.5e-3;
                f += (f0 + f1) * 0.5e-3;
            }
            let read = ImuSample {
                t_us: 5_000 * n,
                gyro_radps: w / 0.005,
                accel_mps2: f / 0.005,
                temperature_c: None,
            };
            let s = comp.compensate(&read);
            let (w_stamp, _) = truth(read.t_us as f64 * 1e-6);
            let (w_new, f_new) = truth(s.t_us as f64 * 1e-6);
            raw_err = raw_err.max((read.gyro_radps - w_stamp).amax());
            fixed_err = fixed_err
                .max((s.gyro_radps - w_new).amax())
                .max((s.accel_mps2 - f_new).amax() / 2.0);
        }
        println!("5 ms mean of a 0.5 Hz motion: worst error {raw_err:.2e} as stamped, {fixed_err:.2e} re-stamped");
        // As stamped: 2π·0.5 Hz · 2.5 ms of the unit amplitude.
        assert!(raw_err > 0.9 * std::f64::consts::PI * 2.5e-3, "{raw_err}");
        // Re-stamped: the mean's curvature term, (πT)²/24 ≈ 1e-5, and the
        // trapezoid's.
        assert!(fixed_err < 0.01 * raw_err, "{fixed_err}");
    }

    #[test]
    fn filters_and_an_interval_mean_add_and_bad_values_are_refused() {
        let both = UpstreamImu {
            gyro_lowpass_hz: 20.0,
            accel_lowpass_hz: 0.0,
            integration_interval_s: 0.004,
            gyro_notch_delay_s: 0.0015,
        };
        let (g, a) = both.delays_s();
        assert!((g - (butterworth2_delay_s(20.0) + 0.002 + 0.0015)).abs() < 1e-15);
        assert_eq!(a, 0.002);
        assert!(both.is_valid() && UpstreamImu::NONE.is_valid());
        for bad in [-1e-3, 0.06, f64::NAN] {
            let u = UpstreamImu {
                gyro_notch_delay_s: bad,
                ..both
            };
            assert!(!u.is_valid(), "{bad}");
        }
        for bad in [-0.001, 5e-5, 0.06, f64::NAN, f64::INFINITY] {
            assert!(!UpstreamImu::interval_mean(bad).is_valid(), "{bad}");
        }
        assert!(!UpstreamImu::lowpass(0.5, 0.0).is_valid());
        assert_eq!(interval_mean_delay_s(f64::NAN), 0.0);
    }

    #[test]
    fn without_filters_samples_pass_unchanged() {
        let mut c = UpstreamDelay::new(&UpstreamImu::lowpass(0.0, f64::NAN));
        let s = ImuSample {
            t_us: 12_345,
            gyro_radps: Vector3::new(0.1, 0.2, 0.3),
            accel_mps2: Vector3::new(1.0, 2.0, -9.8),
            temperature_c: Some(30.0),
        };
        assert_eq!(c.compensate(&s), s);
        assert_eq!(c.shift_us(), 0);
    }

    #[test]
    fn the_shift_is_the_larger_delay_and_never_goes_below_zero() {
        let mut c = UpstreamDelay::new(&UpstreamImu::lowpass(4.0, 10.0));
        let (g, a) = c.delays_s();
        println!("4 Hz gyro {:.2} ms, 10 Hz accel {:.2} ms", g * 1e3, a * 1e3);
        assert_eq!(c.shift_us(), 56_270);
        let s = ImuSample {
            t_us: 10_000,
            gyro_radps: Vector3::zeros(),
            accel_mps2: Vector3::zeros(),
            temperature_c: None,
        };
        assert_eq!(c.compensate(&s).t_us, 0);
    }
}
