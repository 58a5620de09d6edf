//! PX4's HIGHRES_IMU has EKF2's current bias estimates subtracted; while
//! EKF2 still learns them, the bias the estimator sees moves (docs/
//! ESTIMATOR.md, "The autopilot's IMU filter"). PX4's SCALED_IMU is the same
//! `vehicle_imu` sample without them (`SCALED_IMU.hpp`), in counts its C
//! casts truncate (mrad/s, mG) and stamped with the publication time in ms.
//! Paired with the HIGHRES_IMU of the same sample, the difference is EKF2's
//! bias plus the counts' rounding; averaged over a couple of seconds, it is
//! EKF2's bias, which [`Ekf2BiasRestorer::restore`] adds back to every
//! HIGHRES_IMU sample (`[streams] px4_ekf2_bias = "restore"`). Sans I/O.

use std::collections::VecDeque;

use nalgebra::Vector3;

/// HIGHRES_IMU samples kept for pairing, s of their stamps.
const KEPT_US: u64 = 200_000;
/// A SCALED_IMU's publication follows its sample by at most this, µs.
const MAX_PUBLICATION_LAG_US: u64 = 3_000;
/// Averaging time of the difference, s.
const AVERAGE_S: f64 = 2.0;
/// Pairs before the bias counts as known.
pub const PAIRS_TO_KNOW: u64 = 10;
/// A pair whose gyro difference is further than this from the average,
/// rad/s, is not the same sample (or EKF2 reset its bias): not used.
const GYRO_OUTLIER_RADPS: f64 = 0.02;
/// The same for the accelerometer, m/s².
const ACCEL_OUTLIER_MPS2: f64 = 0.3;
/// This many outliers in a row (0.5 s at 50 Hz) mean the difference itself
/// moved (an EKF2 bias reset, another primary IMU): learnt afresh.
const OUTLIERS_TO_RELEARN: u32 = 25;
/// Largest weight of one pair in the average (after a pause in the pairs).
const MAX_WEIGHT: f64 = 0.1;

/// The per-axis median of `v` (not empty).
fn median(v: &[Vector3<f64>]) -> Vector3<f64> {
    Vector3::from_fn(|i, _| {
        let mut x: Vec<f64> = v.iter().map(|p| p[i]).collect();
        x.sort_by(f64::total_cmp);
        0.5 * (x[(x.len() - 1) / 2] + x[x.len() / 2])
    })
}

/// EKF2's biases from paired HIGHRES_IMU / SCALED_IMU; see the [module
/// documentation](self).
#[derive(Debug, Clone, Default)]
pub struct Ekf2BiasRestorer {
    /// HIGHRES_IMU as received: stamp (µs, PX4's boot clock), gyro, accel.
    recent: VecDeque<(u64, Vector3<f64>, Vector3<f64>)>,
    gyro: Vector3<f64>,
    accel: Vector3<f64>,
    last_pair_us: Option<u64>,
    /// The first pairs' differences (gyro, accel): their median starts the
    /// average, so one wrong pair cannot.
    first: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Outliers in a row.
    outliers_in_a_row: u32,
    /// Pairs used.
    pub pairs: u64,
    /// SCALED_IMU with no HIGHRES_IMU of the same sample, or an outlier.
    pub unpaired: u64,
    /// Times the difference was learnt afresh (outliers in a row, a
    /// reboot).
    pub relearned: u64,
    /// A difference has been known (kept in use while learnt afresh).
    ever_known: bool,
}

impl Ekf2BiasRestorer {
    /// A HIGHRES_IMU as received (`time_usec` on PX4's boot clock), kept
    /// for pairing.
    pub fn on_highres(&mut self, time_usec: u64, gyro: Vector3<f64>, accel: Vector3<f64>) {
        if !(gyro.iter().chain(accel.iter()).all(|v| v.is_finite())) {
            return;
        }
        // Time far back (a reboot, a corrupt stamp): start the queue over.
        if self
            .recent
            .back()
            .is_some_and(|b| time_usec.saturating_add(KEPT_US) < b.0)
        {
            self.recent.clear();
        }
        if self.recent.back().is_some_and(|b| time_usec <= b.0) {
            return;
        }
        self.recent.push_back((time_usec, gyro, accel));
        while self
            .recent
            .front()
            .is_some_and(|f| time_usec.saturating_sub(f.0) > KEPT_US)
        {
            self.recent.pop_front();
        }
    }

    /// A SCALED_IMU (decoded, counts read as truncated) published at
    /// `time_boot_ms`: paired with the HIGHRES_IMU of the same sample (its
    /// stamp at most 3 ms before the publication's millisecond, the one
    /// nearest the average difference); true when used.
    pub fn on_scaled(
        &mut self,
        time_boot_ms: u32,
        gyro: Vector3<f64>,
        accel: Vector3<f64>,
    ) -> bool {
        if !(gyro.iter().chain(accel.iter()).all(|v| v.is_finite())) {
            self.unpaired += 1;
            return false;
        }
        let pub_us = u64::from(time_boot_ms) * 1000;
        let known = self.pairs >= PAIRS_TO_KNOW;
        let earliest_us = pub_us.saturating_sub(MAX_PUBLICATION_LAG_US);
        let best = self
            .recent
            .iter()
            .filter(|(t, _, _)| *t < pub_us + 1000 && *t >= earliest_us)
            .map(|(t, g, a)| {
                let dg = gyro - g;
                let da = accel - a;
                let off = if known {
                    (dg - self.gyro).norm()
                } else {
                    // Before the average: the latest sample not after the
                    // publication.
                    pub_us.saturating_sub(*t) as f64 * 1e-9
                };
                (off, *t, dg, da)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, t, dg, da)) = best else {
            self.unpaired += 1;
            return false;
        };
        if known
            && ((dg - self.gyro).amax() > GYRO_OUTLIER_RADPS
                || (da - self.accel).amax() > ACCEL_OUTLIER_MPS2)
        {
            self.unpaired += 1;
            self.outliers_in_a_row += 1;
            if self.outliers_in_a_row >= OUTLIERS_TO_RELEARN {
                self.relearn();
            }
            return false;
        }
        self.outliers_in_a_row = 0;
        let dt_s = self
            .last_pair_us
            .map_or(0.0, |l| t.saturating_sub(l) as f64 * 1e-6);
        self.last_pair_us = Some(t);
        self.pairs += 1;
        if !known {
            self.first.push((dg, da));
            if self.first.len() as u64 == PAIRS_TO_KNOW {
                let gyros: Vec<Vector3<f64>> = self.first.iter().map(|p| p.0).collect();
                let accels: Vec<Vector3<f64>> = self.first.iter().map(|p| p.1).collect();
                self.gyro = median(&gyros);
                self.accel = median(&accels);
                self.first.clear();
                self.ever_known = true;
            }
            return true;
        }
        let k = (dt_s / AVERAGE_S).clamp(0.0, MAX_WEIGHT);
        self.gyro += (dg - self.gyro) * k;
        self.accel += (da - self.accel) * k;
        true
    }

    /// Starts learning afresh (outliers in a row, or a reboot); the last
    /// difference stays in use until the new one is known.
    pub fn relearn(&mut self) {
        self.pairs = 0;
        self.first.clear();
        self.outliers_in_a_row = 0;
        self.relearned += 1;
    }

    /// EKF2's gyro (rad/s) and accelerometer (m/s²) biases, once the median
    /// of [`PAIRS_TO_KNOW`] pairs started the average (while learnt afresh,
    /// the last one).
    pub fn bias(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        self.ever_known.then_some((self.gyro, self.accel))
    }

    /// `gyro` and `accel` of a HIGHRES_IMU with EKF2's biases added back;
    /// unchanged while they are not known.
    pub fn restore(&self, gyro: Vector3<f64>, accel: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        match self.bias() {
            Some((bg, ba)) => (gyro + bg, accel + ba),
            None => (gyro, accel),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::Quantise;
    use crate::decode::CountRounding;

    /// GIVEN a turning, accelerating body sampled every 5 ms, EKF2's bias
    /// learnt from zero towards (4, −3, 2) mrad/s with τ 20 s, HIGHRES_IMU
    /// with it subtracted and SCALED_IMU without, in truncated counts at 50
    /// Hz, published 0.3 ms after the sample WHEN paired THEN the restored
    /// HIGHRES_IMU reads the uncompensated value within 0.3 mrad/s (the
    /// average's lag behind a bias still moving), where
    /// HIGHRES_IMU itself is off by up to 5 mrad/s.
    #[test]
    fn restored_highres_reads_what_px4_measured_before_ekf2_subtracted() {
        let mut r = Ekf2BiasRestorer::default();
        let target = Vector3::new(4e-3, -3e-3, 2e-3);
        let accel_target = Vector3::new(0.05, -0.02, 0.08);
        let (mut worst_raw, mut worst_restored) = (0.0f64, 0.0f64);
        let mut seed = 7u64;
        let mut noise = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 4e-3
        };
        for k in 0..12_000u64 {
            let t_us = 1_000_000 + k * 5_000;
            let t = k as f64 * 0.005;
            let frac = 1.0 - (-t / 20.0).exp();
            let b_g = target * frac;
            let b_a = accel_target * frac;
            let truth_g = Vector3::new((0.7 * t).sin(), 0.3 * (0.4 * t).cos(), 0.2)
                + Vector3::repeat(noise());
            let truth_a =
                Vector3::new(2.0 * (0.5 * t).sin(), 0.3, -9.8) + Vector3::repeat(25.0 * noise());
            let (hg, ha) = (truth_g - b_g, truth_a - b_a);
            r.on_highres(t_us, hg, ha);
            if k % 4 == 0 {
                let q = Quantise::TowardZero;
                let rd = CountRounding::TowardZero;
                let sg = truth_g.map(|v| rd.value(q.to_i16(v * 1e3)) * 1e-3);
                let sa = truth_a.map(|v| {
                    rd.value(q.to_i16(v / crate::decode::MILLI_G_MPS2))
                        * crate::decode::MILLI_G_MPS2
                });
                let pub_ms = ((t_us + 300) / 1000) as u32;
                r.on_scaled(pub_ms, sg, sa);
            }
            if t > 10.0 {
                let (rg, _) = r.restore(hg, ha);
                worst_raw = worst_raw.max((hg - truth_g).amax());
                worst_restored = worst_restored.max((rg - truth_g).amax());
            }
        }
        println!(
            "gyro off by {:.2} mrad/s as sent, {:.3} restored; {} pairs, {} unpaired",
            worst_raw * 1e3,
            worst_restored * 1e3,
            r.pairs,
            r.unpaired
        );
        assert!(worst_raw > 3e-3, "{worst_raw}");
        assert!(worst_restored < 0.3e-3, "{worst_restored}");
        assert_eq!(r.unpaired, 0);
        let (_, ba) = r.bias().expect("known");
        assert!((ba - accel_target).amax() < 0.01, "{ba}");
    }

    /// GIVEN the difference known WHEN it steps by 10 mrad/s (EKF2 reset
    /// its bias) THEN the pairs are outliers, 25 in a row relearn it, and the
    /// new difference replaces the old; one wrong first pair does not
    /// start the average (the median of ten).
    #[test]
    fn a_moved_difference_is_learnt_afresh_and_one_bad_pair_does_not_start_it() {
        let mut r = Ekf2BiasRestorer::default();
        let g = |x: f64| Vector3::new(x, 0.0, 0.0);
        let zero = Vector3::zeros();
        let mut t_us = 1_000_000u64;
        let pair = |r: &mut Ekf2BiasRestorer, d: f64, t_us: &mut u64| {
            *t_us += 20_000;
            r.on_highres(*t_us, g(0.1), zero);
            r.on_scaled((*t_us / 1000) as u32, g(0.1 + d), zero)
        };
        // The first pair is wrong (a SCALED_IMU of zeros would be −0.1).
        pair(&mut r, -0.1, &mut t_us);
        for _ in 0..9 {
            pair(&mut r, 2e-3, &mut t_us);
        }
        let (bg, _) = r.bias().expect("known");
        assert!((bg.x - 2e-3).abs() < 1e-12, "{bg}");
        for _ in 0..24 {
            assert!(!pair(&mut r, 0.03, &mut t_us));
        }
        assert_eq!(r.relearned, 0);
        assert!(!pair(&mut r, 0.03, &mut t_us));
        assert_eq!(r.relearned, 1);
        // The old difference in use until ten new pairs are in.
        assert!((r.bias().expect("kept").0.x - 2e-3).abs() < 1e-12);
        for _ in 0..10 {
            assert!(pair(&mut r, 0.03, &mut t_us));
        }
        assert!((r.bias().expect("new").0.x - 0.03).abs() < 1e-12);
        // NaN is refused; time going far back starts the queue over.
        r.on_highres(t_us + 20_000, Vector3::repeat(f64::NAN), zero);
        assert!(!r.on_scaled(((t_us + 20_000) / 1000) as u32, g(0.1), zero));
        r.on_highres(5_000, g(0.1), zero);
        assert!(r.on_scaled(5, g(0.13), zero));
    }

    #[test]
    fn without_pairs_nothing_is_restored() {
        let mut r = Ekf2BiasRestorer::default();
        let g = Vector3::new(0.1, 0.2, 0.3);
        assert_eq!(r.restore(g, g), (g, g));
        // A SCALED_IMU with no HIGHRES_IMU near it is not paired.
        r.on_highres(1_000_000, g, g);
        assert!(!r.on_scaled(1_500, g, g));
        assert_eq!((r.pairs, r.unpaired), (0, 1));
        assert!(r.bias().is_none());
    }
}
