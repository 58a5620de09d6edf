//! IMU spikes: one corrupt sample (a bit error, a bus glitch) turns the
//! attitude by degrees (an angular rate) or throws the velocity by metres
//! per second (a specific force), and no innovation gate sees it
//! afterwards; before the in-motion alignment, one such sample turns the
//! alignment itself (docs/ESTIMATOR.md, "Hostile input").
//!
//! A sample whose angular rate or specific force differs from the last
//! accepted sample's by more than the largest rate of change times their
//! interval (at least 1 ms) is a spike. At most two samples in a row are
//! dropped, whichever triad spiked: a third is taken as the new reading
//! (it really changed; a sustained change above the limit gets one sample
//! in three through). A sample not after the reference is left to the
//! integrator, which drops it as not advancing, and never becomes the
//! reference.

use nalgebra::Vector3;

use crate::sample::ImuSample;

/// Most spikes dropped in a row before the reading is taken as real.
const MAX_DROPPED_IN_A_ROW: u8 = 2;

/// The last accepted sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reference {
    /// Time, µs.
    t_us: u64,
    /// Angular rate, rad/s.
    gyro_radps: Vector3<f64>,
    /// Specific force, m/s².
    accel_mps2: Vector3<f64>,
    /// Samples dropped since.
    dropped: u8,
}

/// The spike test of both triads.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpikeFilter {
    reference: Option<Reference>,
}

impl SpikeFilter {
    /// Why `sample` is a spike — an angular-rate step faster than
    /// `max_angular_accel_radps2` (rad/s²) or a specific-force step faster
    /// than `max_jerk_mps3` (m/s³) — or None, when it becomes the
    /// reference.
    pub fn spike(
        &mut self,
        sample: &ImuSample,
        max_angular_accel_radps2: f64,
        max_jerk_mps3: f64,
    ) -> Option<&'static str> {
        if let Some(r) = self.reference.as_mut() {
            if sample.t_us <= r.t_us {
                return None;
            }
            let dt = ((sample.t_us - r.t_us) as f64 * 1e-6).max(1e-3);
            let why = if (sample.gyro_radps - r.gyro_radps).amax() > max_angular_accel_radps2 * dt {
                Some("an angular-rate step above imu.max_angular_accel_radps2 (a spike)")
            } else if (sample.accel_mps2 - r.accel_mps2).amax() > max_jerk_mps3 * dt {
                Some("a specific-force step above imu.max_jerk_mps3 (a spike)")
            } else {
                None
            };
            if why.is_some() && r.dropped < MAX_DROPPED_IN_A_ROW {
                r.dropped += 1;
                return why;
            }
        }
        self.reference = Some(Reference {
            t_us: sample.t_us,
            gyro_radps: sample.gyro_radps,
            accel_mps2: sample.accel_mps2,
            dropped: 0,
        });
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample at `t_us` reading `rate` (rad/s, on x) and `accel` (m/s²,
    /// on x; z holds gravity), tested against 1000 rad/s² and 20 000 m/s³:
    /// whether it is a spike.
    fn at(f: &mut SpikeFilter, t_us: u64, rate: f64, accel: f64) -> bool {
        let s = ImuSample {
            t_us,
            gyro_radps: Vector3::new(rate, 0.0, 0.0),
            accel_mps2: Vector3::new(accel, 0.0, -9.81),
            temperature_c: None,
        };
        f.spike(&s, 1000.0, 20_000.0).is_some()
    }

    /// GIVEN a 200 Hz stream, limits 1000 rad/s² and 20 000 m/s³ WHEN one
    /// sample jumps 30 rad/s, a repeated time stamp carries a wild rate, the
    /// rate steps to a new level and stays, or the specific force spikes,
    /// alone or right after a rate spike THEN the spike is dropped, the
    /// repeated stamp neither dropped nor taken as the reference, a step
    /// taken on its third sample, and never more than two samples in a row
    /// dropped whichever triad spiked.
    #[test]
    fn a_spike_is_dropped_and_a_real_step_taken_on_its_third_sample() {
        let mut f = SpikeFilter::default();
        assert!(!at(&mut f, 5_000, 0.1, 0.0));
        assert!(!at(&mut f, 10_000, 0.2, 0.0));
        assert!(at(&mut f, 15_000, 30.0, 0.0));
        assert!(!at(&mut f, 20_000, 0.2, 0.0));
        // A repeated stamp with a wild rate: left to the integrator, and the
        // next good sample still judged against the good reference.
        assert!(!at(&mut f, 20_000, 50.0, 0.0));
        assert!(!at(&mut f, 25_000, 0.3, 0.0));
        // A held step of 20 rad/s: the limit grows with the time since the
        // reference (5, 10, 15 rad/s), the third is taken.
        assert!(at(&mut f, 30_000, 20.0, 0.0));
        assert!(at(&mut f, 35_000, 20.0, 0.0));
        assert!(!at(&mut f, 40_000, 20.0, 0.0));
        assert!(!at(&mut f, 45_000, 20.1, 0.0));
        // A 4 rad/s step at 200 Hz is inside the limit.
        assert!(!at(&mut f, 50_000, 24.0, 0.0));
        // 30 g for one sample (limit 100 m/s² at 200 Hz): dropped; 5 g is
        // inside the limit.
        assert!(at(&mut f, 55_000, 24.0, 294.0));
        assert!(!at(&mut f, 60_000, 24.0, 0.0));
        assert!(!at(&mut f, 65_000, 24.0, 49.0));
        // A rate spike, then a force spike: two dropped, the third taken
        // whatever it reads.
        assert!(at(&mut f, 70_000, 60.0, 49.0));
        assert!(at(&mut f, 75_000, 24.0, 400.0));
        assert!(!at(&mut f, 80_000, 24.0, 400.0));
    }
}
