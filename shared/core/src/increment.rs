//! IMU increments, and their construction from the *rate samples* that
//! MAVLink delivers at irregular intervals.
//!
//! An increment is what an ideal integrating IMU reports over one interval
//! `[t_start, t_end]`: the integral of the body angular rate (the "delta
//! angle", rad) and of the specific force (the "delta velocity", m/s), each in
//! the *instantaneous* body frame — the rotation of the body during the
//! interval (coning, sculling) is left to the mechanisation.
//!
//! [`RateIntegrator`] turns a stream of [`ImuSample`]s into increments by the
//! trapezoidal rule, which is exact when the rate varies linearly between two
//! samples, for any interval length; the mechanisation's two-sample coning and
//! sculling corrections are written for unequal intervals, so the pair is
//! second-order accurate for jittered or dropped samples as well.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::sample::ImuSample;

/// Delta angle and delta velocity over one interval, body FRD.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuIncrement {
    /// Start of the interval, µs in the common time base.
    pub t_start_us: u64,
    /// End of the interval (the time of validity of the new state), µs.
    pub t_us: u64,
    /// ∫ ω_ib^b dt over the interval, body FRD, rad.
    pub dtheta_rad: Vector3<f64>,
    /// ∫ f^b dt over the interval, body FRD, m/s.
    pub dvel_mps: Vector3<f64>,
}

impl ImuIncrement {
    /// Length of the interval, s.
    pub fn dt_s(&self) -> f64 {
        self.t_us.saturating_sub(self.t_start_us) as f64 * 1e-6
    }

    /// True when `next` starts where this one ends.
    pub fn is_followed_by(&self, next: &ImuIncrement) -> bool {
        self.t_us == next.t_start_us
    }
}

/// Limits on the IMU sample stream: the gap [`RateIntegrator`] bridges, and
/// the ranges and rate steps the estimator accepts (`Estimator::push_imu`;
/// the integrator itself checks only finiteness, time order and gaps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RateIntegratorConfig {
    /// Longest interval between two samples that is still bridged by linear
    /// interpolation, s. A longer gap restarts integration at the new sample.
    pub max_gap_s: f64,
    /// Largest angular rate a sample may read on any axis, rad/s; above it
    /// the sample is corrupt (no MEMS gyro reads past its full scale) and
    /// dropped. Default 4000 °/s, twice the ±2000 °/s full scale PX4 and
    /// ArduPilot set their IMUs to (parts built for more, up to ±20 000 °/s,
    /// need this raised).
    pub max_gyro_radps: f64,
    /// Largest specific force a sample may read on any axis, m/s². Default
    /// 50 g (consumer parts saturate at 16–32 g).
    pub max_accel_mps2: f64,
    /// Largest change of the angular rate between two samples, per second
    /// of their interval (at least 1 ms), rad/s². A sample further from the
    /// last accepted one is a spike (a bit error, a bus glitch: one such
    /// sample turns the attitude by degrees) and dropped, twice at most in
    /// a row — a third is taken as the new rate (so a sustained angular
    /// acceleration above the limit gets one sample in three through).
    /// Default 1000 rad/s²: 5 rad/s between two samples at 200 Hz; a
    /// quadrotor reaching a 2000 °/s flip rate in a tenth of a second
    /// accelerates at about 350 rad/s².
    pub max_angular_accel_radps2: f64,
    /// Largest change of the specific force between two samples, per
    /// second of their interval (at least 1 ms), m/s³: the accelerometer's
    /// spike test, as the gyro's above. Default 20 000 m/s³: 100 m/s²
    /// (10 g) between two samples at 200 Hz, 20 m/s² at 1 kHz. The rough
    /// road of drive_0708 peaks at 1000 m/s³ (10 m/s² in 10 ms), and the
    /// IMU data the autopilots stream is smoothed (ArduPilot's low-pass
    /// filtered at 20 Hz by default, PX4's a 5 ms mean), so even a hard
    /// landing's shock reaches it spread over 5 to tens of milliseconds. One 30 g sample at 200 Hz throws the
    /// velocity by 1.5 m/s — before the in-motion alignment, enough to turn
    /// the heading by 80° (the hostile-input test found it).
    pub max_jerk_mps3: f64,
    /// Cutoff of the autopilot's low-pass filter on the gyro values it
    /// streams (ArduPilot `INS_GYRO_FILTER`), Hz; 0: not filtered. The
    /// estimator re-stamps each sample by the filter's delay
    /// ([`crate::estimator::upstream_delay`]; 11.25 ms at 20 Hz). Default
    /// 0; `mavins-onboard` sets the attached autopilot's.
    pub gyro_lowpass_hz: f64,
    /// The same for the accelerometer (ArduPilot `INS_ACCEL_FILTER`), Hz.
    pub accel_lowpass_hz: f64,
    /// Each IMU sample is the mean over this interval ending at its stamp,
    /// s (PX4's HIGHRES_IMU: 1 / `IMU_INTEG_RATE`, 5 ms by default); the
    /// estimator re-stamps by half of it. 0 (default): instantaneous
    /// samples; else 0.1–50 ms. `mavins-onboard` sets the attached PX4's.
    pub integration_interval_s: f64,
    /// The gyro's delay through the autopilot's notch filters, s
    /// (ArduPilot's harmonic notches, `INS_HNTCH_*` / `INS_HNTC2_*`: their
    /// summed DC group delay, [`crate::notch::HarmonicNotch::delay_s`];
    /// 1.65 ms for one notch at ArduPilot's defaults). The estimator
    /// re-stamps the gyro by it. 0 (default): none; at most 0.05 s.
    /// `mavins-onboard` sets the attached ArduPilot's.
    pub gyro_notch_delay_s: f64,
    /// What a gap the estimator bridges (over `max_gap_s`, up to 1 s)
    /// cannot know of the body rate:
    /// the density of a random walk pinned at the interval's two samples,
    /// rad/s/√s. The attitude covariance grows by q² T³ / 12 per axis (and
    /// by the rate's change across the gap, (Δω T)² / 12, a step at an
    /// unknown time). Default 0.3: a 0.5 s gap adds 1.8° (1σ) beyond the
    /// step term, a 0.3 s one 0.8°. Chosen with `eval imu-input`: at 1 the
    /// filter came out of gaps at random phases 13× too cautious (outage
    /// NEES per dof 0.003), at 0.1 gaps in roll reversals left it 2.2× too
    /// sure (NEES 5.0); 0.3 gives 0.016 and 2.3. Shorter gaps are
    /// interpolated linearly and add nothing: a smooth motion's rate departs
    /// from a line over tens of milliseconds by far less than a random walk
    /// would (widening every interval over three times the usual and 20 ms
    /// — at 200 Hz with 20 % dropped, the 25 ms holes of four drops in a
    /// row — made that stream's filter 2.5× too cautious). So the treatment
    /// steps at `max_gap_s`.
    pub gap_rate_random_walk: f64,
    /// The same for the specific force, m/s²/√s, into the velocity
    /// covariance. Default 1.5: a 0.5 s gap adds 0.15 m/s beyond the step
    /// term.
    pub gap_accel_random_walk: f64,
}

impl Default for RateIntegratorConfig {
    fn default() -> Self {
        Self {
            // 0.25 s: a dozen dropped samples at 50 Hz; beyond it a linear
            // rate model between the two ends is no longer credible.
            max_gap_s: 0.25,
            max_gyro_radps: 4000f64.to_radians(),
            max_accel_mps2: 50.0 * 9.80665,
            max_angular_accel_radps2: 1000.0,
            max_jerk_mps3: 20_000.0,
            gyro_lowpass_hz: 0.0,
            accel_lowpass_hz: 0.0,
            integration_interval_s: 0.0,
            gyro_notch_delay_s: 0.0,
            gap_rate_random_walk: 0.3,
            gap_accel_random_walk: 1.5,
        }
    }
}

impl RateIntegratorConfig {
    /// Why `sample` (finite) reads beyond what a sensor can, or None.
    pub fn out_of_range(&self, sample: &ImuSample) -> Option<&'static str> {
        if sample.gyro_radps.amax() > self.max_gyro_radps {
            Some("an angular rate above imu.max_gyro_radps")
        } else if sample.accel_mps2.amax() > self.max_accel_mps2 {
            Some("a specific force above imu.max_accel_mps2")
        } else {
            None
        }
    }
}

/// Why a sample produced no increment.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum IncrementError {
    /// A field was NaN or infinite; the sample was dropped.
    #[error("IMU sample at t = {t_us} µs has a non-finite field; dropped")]
    NonFinite {
        /// Time stamp of the dropped sample, µs.
        t_us: u64,
    },
    /// A field read beyond what the sensor can, or the angular rate or the
    /// specific force jumped further than a body turns or is shaken between
    /// two samples (a spike); the sample was dropped (by the estimator's
    /// input check).
    #[error("IMU sample at t = {t_us} µs reads {what}; dropped")]
    OutOfRange {
        /// Time stamp of the dropped sample, µs.
        t_us: u64,
        /// What was out of range.
        what: &'static str,
    },
    /// The time stamp did not advance; the sample was dropped.
    #[error("IMU time went from {prev_us} µs to {t_us} µs (not forward); sample dropped")]
    NotForward {
        /// Time of the last accepted sample, µs.
        prev_us: u64,
        /// Time of the dropped sample, µs.
        t_us: u64,
    },
    /// The gap since the previous sample exceeded the limit; integration
    /// restarted at this sample.
    #[error("IMU gap of {gap_s:.3} s (limit {limit_s:.3} s); integration restarted")]
    Gap {
        /// Length of the gap, s.
        gap_s: f64,
        /// The configured limit, s.
        limit_s: f64,
    },
}

/// Counters of what [`RateIntegrator`] accepted and rejected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RateIntegratorStats {
    /// Increments produced.
    pub increments: u64,
    /// Samples dropped for non-finite fields.
    pub non_finite: u64,
    /// Samples dropped because time did not advance.
    pub not_forward: u64,
    /// Gaps longer than the limit.
    pub gaps: u64,
}

/// Converts rate samples at arbitrary, irregular intervals into increments.
#[derive(Debug, Clone, Default)]
pub struct RateIntegrator {
    config: RateIntegratorConfig,
    last: Option<ImuSample>,
    stats: RateIntegratorStats,
}

impl RateIntegrator {
    /// A new integrator with the given limits.
    pub fn new(config: RateIntegratorConfig) -> Self {
        Self {
            config,
            last: None,
            stats: RateIntegratorStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> RateIntegratorStats {
        self.stats
    }

    /// The last accepted sample.
    pub fn last_sample(&self) -> Option<&ImuSample> {
        self.last.as_ref()
    }

    /// Forgets the previous sample (after a reset of the time base).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Feeds one sample. Returns the increment over `[previous sample, this
    /// sample]`, `Ok(None)` for the first sample, or an error saying why the
    /// sample gave none (the error is also counted).
    pub fn push(&mut self, sample: &ImuSample) -> Result<Option<ImuIncrement>, IncrementError> {
        if !sample.is_finite() {
            self.stats.non_finite += 1;
            return Err(IncrementError::NonFinite { t_us: sample.t_us });
        }
        let Some(prev) = self.last else {
            self.last = Some(*sample);
            return Ok(None);
        };
        if sample.t_us <= prev.t_us {
            self.stats.not_forward += 1;
            return Err(IncrementError::NotForward {
                prev_us: prev.t_us,
                t_us: sample.t_us,
            });
        }
        self.last = Some(*sample);
        let dt_s = (sample.t_us - prev.t_us) as f64 * 1e-6;
        if dt_s > self.config.max_gap_s {
            self.stats.gaps += 1;
            return Err(IncrementError::Gap {
                gap_s: dt_s,
                limit_s: self.config.max_gap_s,
            });
        }
        self.stats.increments += 1;
        Ok(Some(trapezoid_increment(&prev, sample)))
    }
}

/// Increment between two rate samples by the trapezoidal rule: exact when
/// rate and specific force vary linearly between them.
pub fn trapezoid_increment(a: &ImuSample, b: &ImuSample) -> ImuIncrement {
    let dt_s = b.t_us.saturating_sub(a.t_us) as f64 * 1e-6;
    ImuIncrement {
        t_start_us: a.t_us,
        t_us: b.t_us,
        dtheta_rad: (a.gyro_radps + b.gyro_radps) * (0.5 * dt_s),
        dvel_mps: (a.accel_mps2 + b.accel_mps2) * (0.5 * dt_s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn sample(t_us: u64, g: [f64; 3], a: [f64; 3]) -> ImuSample {
        ImuSample {
            t_us,
            gyro_radps: Vector3::from(g),
            accel_mps2: Vector3::from(a),
            temperature_c: None,
        }
    }

    #[test]
    fn linear_rate_is_integrated_exactly_for_any_interval() {
        // ω(t) = ω0 + ω1 t, integrate over irregular intervals and compare
        // with the analytic integral.
        let w = |t: f64| Vector3::new(0.1 + 0.5 * t, -0.2 + 0.01 * t, 0.3 - 0.7 * t);
        let f = |t: f64| Vector3::new(1.0 - 2.0 * t, 0.5 * t, -9.8 + 0.1 * t);
        let mut integ = RateIntegrator::default();
        let times = [0u64, 2_500, 7_000, 20_000, 21_000, 120_000, 121_250];
        let mut total_theta = Vector3::zeros();
        let mut total_vel = Vector3::zeros();
        for &t in &times {
            let ts = t as f64 * 1e-6;
            let s = ImuSample {
                t_us: t,
                gyro_radps: w(ts),
                accel_mps2: f(ts),
                temperature_c: Some(30.0),
            };
            if let Some(inc) = integ.push(&s).expect("valid sample") {
                total_theta += inc.dtheta_rad;
                total_vel += inc.dvel_mps;
            }
        }
        let t1 = 0.121_25;
        let exact_theta = Vector3::new(
            0.1 * t1 + 0.25 * t1 * t1,
            -0.2 * t1 + 0.005 * t1 * t1,
            0.3 * t1 - 0.35 * t1 * t1,
        );
        let exact_vel = Vector3::new(t1 - t1 * t1, 0.25 * t1 * t1, -9.8 * t1 + 0.05 * t1 * t1);
        assert_relative_eq!(total_theta, exact_theta, epsilon = 1e-15);
        assert_relative_eq!(total_vel, exact_vel, epsilon = 1e-14);
        assert_eq!(integ.stats().increments, 6);
    }

    #[test]
    fn bad_samples_are_rejected_and_counted() {
        let mut integ = RateIntegrator::new(RateIntegratorConfig {
            max_gap_s: 0.1,
            ..Default::default()
        });
        assert_eq!(
            integ.push(&sample(1_000, [0.0; 3], [0.0, 0.0, -9.8])),
            Ok(None)
        );
        let nan = sample(2_000, [f64::NAN, 0.0, 0.0], [0.0; 3]);
        assert!(matches!(
            integ.push(&nan),
            Err(IncrementError::NonFinite { .. })
        ));
        assert!(matches!(
            integ.push(&sample(1_000, [0.0; 3], [0.0; 3])),
            Err(IncrementError::NotForward { .. })
        ));
        assert!(matches!(
            integ.push(&sample(500, [0.0; 3], [0.0; 3])),
            Err(IncrementError::NotForward { .. })
        ));
        let inc = integ
            .push(&sample(11_000, [0.0; 3], [0.0, 0.0, -9.8]))
            .expect("ok")
            .expect("increment");
        assert_eq!(inc.t_start_us, 1_000);
        assert_relative_eq!(inc.dt_s(), 0.01);
        assert!(matches!(
            integ.push(&sample(311_000, [0.0; 3], [0.0; 3])),
            Err(IncrementError::Gap { .. })
        ));
        // After the gap integration resumes from the late sample.
        let inc = integ
            .push(&sample(321_000, [0.0; 3], [0.0; 3]))
            .expect("ok")
            .expect("increment");
        assert_eq!(inc.t_start_us, 311_000);
        let s = integ.stats();
        assert_eq!(
            (s.increments, s.non_finite, s.not_forward, s.gaps),
            (2, 1, 2, 1)
        );
    }
}
