//! IMU spikes: one corrupt sample (a bit error, a bus glitch) turns the
//! attitude by degrees (an angular rate) or throws the velocity by metres
//! per second (a specific force), and no innovation gate sees it
//! afterwards; before the in-motion alignment, one such sample turns the
//! alignment itself (docs/ESTIMATOR.md, "Hostile input").
//!
//! A sample whose reading differs from the last accepted one by more than
//! the largest rate of change times their interval (at least 1 ms) is a
//! spike. At most two in a row are dropped: a third is taken as the new
//! reading (it really changed; a sustained change above the limit gets one
//! sample in three through). A sample not after the reference is left to
//! the integrator, which drops it as not advancing, and never becomes the
//! reference. One [`SpikeFilter`] watches the gyro, one the accelerometer.

use nalgebra::Vector3;

/// Most spikes dropped in a row before the reading is taken as real.
const MAX_DROPPED_IN_A_ROW: u8 = 2;

/// The spike test of one triad: the last accepted reading.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpikeFilter {
    /// Time µs and reading of the last accepted sample, and the spikes
    /// dropped since.
    reference: Option<(u64, Vector3<f64>, u8)>,
}

impl SpikeFilter {
    /// Whether `reading` (any unit u) at `t_us` is a spike against a
    /// largest rate of change of `max_rate` (u/s: rad/s² for an angular
    /// rate, m/s³ for a specific force); records it as the reference when
    /// it is not.
    pub fn is_spike(&mut self, t_us: u64, reading: &Vector3<f64>, max_rate: f64) -> bool {
        if let Some((t, r, dropped)) = self.reference {
            if t_us <= t {
                return false;
            }
            let dt = ((t_us - t) as f64 * 1e-6).max(1e-3);
            let step = (reading - r).amax();
            if step > max_rate * dt && dropped < MAX_DROPPED_IN_A_ROW {
                self.reference = Some((t, r, dropped + 1));
                return true;
            }
        }
        self.reference = Some((t_us, *reading, 0));
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A spike test of an angular rate `rate` (rad/s, on x) at `t_us`
    /// against 1000 rad/s².
    fn at(f: &mut SpikeFilter, t_us: u64, rate: f64) -> bool {
        f.is_spike(t_us, &Vector3::new(rate, 0.0, 0.0), 1000.0)
    }

    /// GIVEN a 200 Hz stream and a 1000 rad/s² limit WHEN one sample jumps
    /// 30 rad/s, a repeated time stamp carries a wild rate, or the rate
    /// steps to a new level and stays THEN the spike is dropped, the
    /// repeated stamp neither dropped nor taken as the reference, and the
    /// step taken on its third sample.
    #[test]
    fn a_spike_is_dropped_and_a_real_step_taken_on_its_third_sample() {
        let mut f = SpikeFilter::default();
        assert!(!at(&mut f, 5_000, 0.1));
        assert!(!at(&mut f, 10_000, 0.2));
        assert!(at(&mut f, 15_000, 30.0));
        assert!(!at(&mut f, 20_000, 0.2));
        // A repeated stamp with a wild rate: left to the integrator, and the
        // next good sample still judged against the good reference.
        assert!(!at(&mut f, 20_000, 50.0));
        assert!(!at(&mut f, 25_000, 0.3));
        // A held step of 20 rad/s: the limit grows with the time since the
        // reference (5, 10, 15 rad/s), the third is taken.
        assert!(at(&mut f, 30_000, 20.0));
        assert!(at(&mut f, 35_000, 20.0));
        assert!(!at(&mut f, 40_000, 20.0));
        assert!(!at(&mut f, 45_000, 20.1));
        // A 4 rad/s step at 200 Hz is inside the limit.
        assert!(!at(&mut f, 50_000, 24.0));
    }
}
