//! Undoes the delay of the autopilot's low-pass filter on the IMU values it
//! streams ([`crate::lowpass`]): each sample is re-stamped at the time its
//! values describe, so the strapdown, the GPS latencies and every output
//! live on the vehicle's own time line.
//!
//! A gyro filtered at cutoff f_g reads at t what the body did at
//! t − τ_g, τ_g = √2 / (2π f_g) (and the accelerometer τ_a likewise). With
//! τ = max(τ_g, τ_a) the sample read at t becomes a sample at t − τ: the
//! more delayed triad as read, the other one read Δ = |τ_g − τ_a| earlier,
//! interpolated linearly between the samples around that time.

use std::collections::VecDeque;

use crate::lowpass::butterworth2_delay_s;
use crate::sample::ImuSample;

/// Longest interval between two kept samples that is interpolated across,
/// µs: over a longer one (a bridged gap) the later sample is taken.
const MAX_INTERPOLATED_US: u64 = 50_000;
/// Most samples kept (Δ is at most 225 ms, cutoffs being at least 1 Hz).
const MAX_KEPT: usize = 4096;

/// Re-stamps IMU samples by the upstream filter's delay; see the
/// [module documentation](self).
#[derive(Debug, Clone, PartialEq)]
pub struct UpstreamDelay {
    gyro_delay_us: u64,
    accel_delay_us: u64,
    /// Samples as read, oldest first, reaching back Δ before the newest.
    read: VecDeque<ImuSample>,
}

impl UpstreamDelay {
    /// The compensation of filters with cutoffs `gyro_lowpass_hz` and
    /// `accel_lowpass_hz` (Hz; 0 or not finite: that triad is not
    /// filtered).
    pub fn new(gyro_lowpass_hz: f64, accel_lowpass_hz: f64) -> Self {
        let us = |f| (butterworth2_delay_s(f) * 1e6).round() as u64;
        Self {
            gyro_delay_us: us(gyro_lowpass_hz),
            accel_delay_us: us(accel_lowpass_hz),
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
        let mut comp = if on {
            UpstreamDelay::new(fg, fa)
        } else {
            UpstreamDelay::new(0.0, 0.0)
        };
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
        let mut c = UpstreamDelay::new(4.0, 10.0);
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

    #[test]
    fn without_filters_samples_pass_unchanged() {
        let mut c = UpstreamDelay::new(0.0, f64::NAN);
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
        let mut c = UpstreamDelay::new(4.0, 10.0);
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
