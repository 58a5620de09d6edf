//! PX4's HIGHRES_IMU has EKF2's current bias estimates subtracted; while
//! EKF2 still learns them, the bias the estimator sees moves (docs/
//! ESTIMATOR.md, "The autopilot's IMU filter"). PX4's SCALED_IMU is the same
//! `vehicle_imu` sample without them (`SCALED_IMU.hpp`), in counts its C
//! casts truncate (mrad/s, mG) and stamped with the publication time in ms.
//! Paired with the HIGHRES_IMU of the same sample, the difference is EKF2's
//! bias plus the counts' rounding; averaged over a couple of seconds, it is
//! EKF2's bias, which [`Ekf2BiasRestorer::restore`] adds back to every
//! HIGHRES_IMU sample (`[streams] px4_ekf2_bias`). Sans I/O.
//!
//! Whether the two messages carry the same IMU is checked, not assumed
//! (SCALED_IMU is `vehicle_imu` instance 0, HIGHRES_IMU EKF2's primary IMU,
//! which can be another one). For the same sample, a count truncated toward
//! zero and read as the middle of its interval is within half a count of
//! the value (within a count in the zero interval), so the differences of
//! two consecutive pairs cannot differ by more than the two half-widths:
//! EKF2's bias moves by far less in 20 ms (it is republished in steps of
//! about a count at most, each of which can fail one check). Two IMUs'
//! noise breaks that bound in most pairs. PX4 v1.12–v1.13's SCALED_IMU
//! divides the gyro's integral by the accelerometer's interval (fixed in
//! PX4 PR #20925): where the two intervals differ the gyro difference
//! grows with the rate, which the check sees in manoeuvres, not at rest.
//! A session that stops after restoring keeps the last difference, frozen:
//! no step in the IMU mid-flight. [`Ekf2BiasRestorer::same_imu`] gives the verdict
//! (first after [`PAIRS_TO_JUDGE`] checks, then over the last
//! [`PAIRS_TO_VERIFY`]), and [`Ekf2BiasSession`] decides
//! from it, for `mavins-onboard` and the simulator's in-process demo alike,
//! what the next HIGHRES_IMU sample is: held, restored or passed as sent.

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
/// SCALED_IMU's gyro count, rad/s (1 mrad/s).
const GYRO_COUNT_RADPS: f64 = 1e-3;
/// SCALED_IMU's accelerometer count, m/s² (1 mG).
const ACCEL_COUNT_MPS2: f64 = crate::decode::MILLI_G_MPS2;
/// Checks of consecutive pairs the first same-IMU verdict is taken over
/// (0.4 s at 50 Hz: every sample held meanwhile is lost to the estimator).
pub const PAIRS_TO_JUDGE: usize = 20;
/// At most this many of the first [`PAIRS_TO_JUDGE`] checks may fail for
/// the same IMU: room for EKF2 republishing its bias in steps while it
/// learns fast (the same IMU fails no other check at 200–250 Hz: a lost
/// HIGHRES_IMU leaves its SCALED_IMU unpaired, the pairing window cannot
/// hold the neighbouring sample).
const MAX_FAILED_TO_JUDGE: usize = 2;
/// Checks the verdict is kept up over from then on (1 s at 50 Hz).
pub const PAIRS_TO_VERIFY: usize = 50;
/// More failed checks than this among the last [`PAIRS_TO_VERIFY`]: not the
/// same sample any more.
const MAX_FAILED_TO_KEEP: usize = 10;
/// Slack of a check, counts: float32 rounding and EKF2's bias moving
/// between two pairs.
const CHECK_SLACK_COUNTS: f64 = 0.05;
/// Pairs further apart than this, µs, are not checked against each other
/// (EKF2's bias may have moved): 4 Hz, below which PX4 rarely slows a
/// stream it was asked 50 Hz of.
const MAX_CHECK_GAP_US: u64 = 250_000;

/// Whether SCALED_IMU and HIGHRES_IMU carry the same IMU's samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SameImu {
    /// Fewer than [`PAIRS_TO_JUDGE`] checks yet.
    #[default]
    Unknown,
    /// The pairs within their counts' rounding of the ones before (all but
    /// 2 of the first 20 checks, all but 10 of the last 50).
    Same,
    /// Not: the differences jump by more than the counts allow (latched).
    Different,
}

/// One pair's difference (SCALED − HIGHRES) and how far its counts'
/// rounding lets it be from EKF2's bias, per axis (SI units).
#[derive(Debug, Clone, Copy)]
struct PairBound {
    t_us: u64,
    gyro: Vector3<f64>,
    gyro_half_width: Vector3<f64>,
    accel: Vector3<f64>,
    accel_half_width: Vector3<f64>,
}

/// How far a count truncated toward zero and read as the middle of its
/// interval (`decode::CountRounding::TowardZero`) can be from the value,
/// per axis: half a count, a whole one in the zero interval (read as 0).
fn half_width(v: &Vector3<f64>, count: f64) -> Vector3<f64> {
    v.map(|x| {
        if x.abs() < 0.25 * count {
            count
        } else {
            0.5 * count
        }
    })
}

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
    /// The last pair's bound, for the next check.
    last_bound: Option<PairBound>,
    /// The last checks (true: failed), at most [`PAIRS_TO_VERIFY`].
    checks: VecDeque<bool>,
    /// Checks failed in all.
    pub checks_failed: u64,
    verdict: SameImu,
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
        self.check_same_sample(PairBound {
            t_us: t,
            gyro: dg,
            gyro_half_width: half_width(&gyro, GYRO_COUNT_RADPS),
            accel: da,
            accel_half_width: half_width(&accel, ACCEL_COUNT_MPS2),
        });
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

    /// Checks `b` against the pair before (if within
    /// [`MAX_CHECK_GAP_US`]) and updates the verdict.
    fn check_same_sample(&mut self, b: PairBound) {
        let prev = self.last_bound.replace(b);
        let Some(p) = prev.filter(|p| b.t_us > p.t_us && b.t_us - p.t_us <= MAX_CHECK_GAP_US)
        else {
            return;
        };
        let within = |d: Vector3<f64>, w: Vector3<f64>, count: f64| {
            d.iter()
                .zip(w.iter())
                .all(|(d, w)| d.abs() <= w + CHECK_SLACK_COUNTS * count)
        };
        let failed = !(within(
            b.gyro - p.gyro,
            b.gyro_half_width + p.gyro_half_width,
            GYRO_COUNT_RADPS,
        ) && within(
            b.accel - p.accel,
            b.accel_half_width + p.accel_half_width,
            ACCEL_COUNT_MPS2,
        ));
        self.checks_failed += u64::from(failed);
        self.checks.push_back(failed);
        if self.checks.len() > PAIRS_TO_VERIFY {
            self.checks.pop_front();
        }
        if self.checks.len() < PAIRS_TO_JUDGE {
            return;
        }
        let failed = self.checks.iter().filter(|f| **f).count();
        let too_many = if self.verdict == SameImu::Unknown {
            failed > MAX_FAILED_TO_JUDGE
        } else {
            failed > MAX_FAILED_TO_KEEP
        };
        self.verdict = match (self.verdict, too_many) {
            (SameImu::Different, _) | (_, true) => SameImu::Different,
            (_, false) => SameImu::Same,
        };
    }

    /// Whether SCALED_IMU carries HIGHRES_IMU's samples: judged after
    /// [`PAIRS_TO_JUDGE`] checks, then over the last [`PAIRS_TO_VERIFY`]
    /// (see the [module documentation](self)).
    pub fn same_imu(&self) -> SameImu {
        self.verdict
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

/// What to do about the EKF2 biases in HIGHRES_IMU (`mavins-onboard`'s
/// `[streams] px4_ekf2_bias`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ekf2BiasMode {
    /// Restore them once SCALED_IMU is found to carry the same IMU; as
    /// sent otherwise.
    Auto,
    /// Restore them whatever the same-IMU check says.
    Restore,
}

/// What to do with the HIGHRES_IMU sample at hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ekf2BiasGate {
    /// Hold it back: EKF2's biases, or whether SCALED_IMU is the same IMU,
    /// not known yet.
    Hold,
    /// Add EKF2's biases back ([`Ekf2BiasRestorer::restore`]).
    Restore,
    /// Pass it as sent.
    AsSent,
}

/// Why a session stopped restoring (or never started): for the caller's
/// log, given once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ekf2BiasStop {
    /// No SCALED_IMU arrived within [`NO_SCALED_IMU_WAIT_US`].
    NoScaledImu,
    /// SCALED_IMU arrived but too few pairs, or too few checks of them
    /// (pairs more than 0.25 s apart are not checked), within the wait.
    TooFewPairs,
    /// SCALED_IMU carries another IMU ([`SameImu::Different`]; `auto`).
    NotTheSameImu,
    /// HIGHRES_IMU is asked for less often than PX4 integrates samples
    /// (`IMU_INTEG_RATE` above the stream's rate): SCALED_IMU's sample is
    /// often not among those streamed, and the check would call the same
    /// IMU another (`auto`).
    NotEverySampleStreamed,
    /// The firmware is PX4 v1.12–v1.13, whose SCALED_IMU divides the
    /// gyro's integral by the accelerometer's interval (fixed by PX4 PR
    /// #20925): a difference right at rest, wrong in proportion to the rate
    /// once the vehicle turns (`auto`).
    ScaledImuGyroScaling,
}

impl Ekf2BiasStop {
    /// One line for the log.
    pub fn describe(self) -> &'static str {
        match self {
            Self::NoScaledImu => "PX4 streams no SCALED_IMU: EKF2's biases stay subtracted from HIGHRES_IMU",
            Self::TooFewPairs => "PX4's SCALED_IMU did not pair with HIGHRES_IMU often enough in time: EKF2's biases stay subtracted",
            Self::NotTheSameImu => "PX4's SCALED_IMU is not HIGHRES_IMU's IMU, or HIGHRES_IMU does not carry every sample (their differences jump by more than the counts allow): EKF2's biases stay subtracted, or frozen at the last difference if they were being restored",
            Self::NotEverySampleStreamed => "PX4 integrates IMU samples faster (IMU_INTEG_RATE) than HIGHRES_IMU is streamed, so SCALED_IMU cannot be paired sample for sample: EKF2's biases stay subtracted (raise the IMU rate asked, or set px4_ekf2_bias = \"restore\")",
            Self::ScaledImuGyroScaling => "PX4 v1.12-v1.13 scale SCALED_IMU's gyro by the accelerometer's interval (fixed in v1.14, PR #20925): EKF2's biases stay subtracted, or frozen at the difference learnt at rest (update PX4 to restore them)",
        }
    }
}

/// Without a SCALED_IMU this long after the session began, µs, none is
/// coming (PX4 without the stream, or the link cannot carry it).
pub const NO_SCALED_IMU_WAIT_US: u64 = 1_500_000;

/// The restorer and the decision around it, on the caller's clock (µs).
#[derive(Debug, Clone)]
pub struct Ekf2BiasSession {
    mode: Ekf2BiasMode,
    /// Pairing, averaging and the same-IMU check.
    pub restorer: Ekf2BiasRestorer,
    began_us: u64,
    wait_us: u64,
    scaled_seen: bool,
    stopped: Option<Ekf2BiasStop>,
    restoring: bool,
    /// The difference in use when a session that was restoring stopped:
    /// added from then on, unchanged (no step in the IMU).
    frozen: Option<(Vector3<f64>, Vector3<f64>)>,
}

impl Ekf2BiasSession {
    /// A session begun at `now_us` that holds the IMU for at most `wait_s`.
    pub fn new(mode: Ekf2BiasMode, now_us: u64, wait_s: f64) -> Self {
        Self {
            mode,
            restorer: Ekf2BiasRestorer::default(),
            began_us: now_us,
            wait_us: (wait_s.max(0.0) * 1e6) as u64,
            scaled_seen: false,
            stopped: None,
            restoring: false,
            frozen: None,
        }
    }

    /// A SCALED_IMU (see [`Ekf2BiasRestorer::on_scaled`]).
    pub fn on_scaled(
        &mut self,
        time_boot_ms: u32,
        gyro: Vector3<f64>,
        accel: Vector3<f64>,
    ) -> bool {
        self.scaled_seen = true;
        self.restorer.on_scaled(time_boot_ms, gyro, accel)
    }

    /// A HIGHRES_IMU (see [`Ekf2BiasRestorer::on_highres`]).
    pub fn on_highres(&mut self, time_usec: u64, gyro: Vector3<f64>, accel: Vector3<f64>) {
        self.restorer.on_highres(time_usec, gyro, accel);
    }

    /// The autopilot rebooted at `now_us`: EKF2 learns afresh
    /// ([`Ekf2BiasRestorer::relearn`]; the last difference stays in use),
    /// and a session still holding the IMU waits from now.
    pub fn on_reboot(&mut self, now_us: u64) {
        self.restorer.relearn();
        if !self.restoring && self.stopped.is_none() {
            self.began_us = now_us;
        }
    }

    /// True while EKF2's biases are being added back (learnt, or frozen).
    pub fn restoring(&self) -> bool {
        self.restoring
    }

    /// The biases added back (gyro rad/s, accelerometer m/s²) while
    /// restoring: the learnt ones, or the frozen ones after a stop.
    pub fn bias(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        if !self.restoring {
            return None;
        }
        self.frozen.or_else(|| self.restorer.bias())
    }

    /// A HIGHRES_IMU's `gyro` and `accel` with [`Self::bias`] added back;
    /// unchanged when not restoring.
    pub fn restore(&self, gyro: Vector3<f64>, accel: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        match self.bias() {
            Some((bg, ba)) => (gyro + bg, accel + ba),
            None => (gyro, accel),
        }
    }

    /// Why the session stopped, if it did.
    pub fn stopped(&self) -> Option<Ekf2BiasStop> {
        self.stopped
    }

    /// What to do with the HIGHRES_IMU sample at `now_us`, and, the one
    /// time the session stops, why. A session stopped while restoring
    /// restores its frozen difference from then on.
    pub fn gate(&mut self, now_us: u64) -> (Ekf2BiasGate, Option<Ekf2BiasStop>) {
        if self.stopped.is_some() {
            let g = if self.restoring {
                Ekf2BiasGate::Restore
            } else {
                Ekf2BiasGate::AsSent
            };
            return (g, None);
        }
        let verdict = self.restorer.same_imu();
        let stop = if self.mode == Ekf2BiasMode::Auto && verdict == SameImu::Different {
            Some(Ekf2BiasStop::NotTheSameImu)
        } else if self.restoring {
            None
        } else if self.restorer.bias().is_some()
            && (self.mode == Ekf2BiasMode::Restore || verdict == SameImu::Same)
        {
            self.restoring = true;
            None
        } else {
            let waited = now_us.saturating_sub(self.began_us);
            if !self.scaled_seen && waited >= NO_SCALED_IMU_WAIT_US.min(self.wait_us) {
                Some(Ekf2BiasStop::NoScaledImu)
            } else if waited >= self.wait_us {
                Some(Ekf2BiasStop::TooFewPairs)
            } else {
                return (Ekf2BiasGate::Hold, None);
            }
        };
        match stop {
            Some(s) => (self.stop(s), Some(s)),
            None => (Ekf2BiasGate::Restore, None),
        }
    }

    /// Stops the session for `why` (a session restoring freezes its
    /// difference); returns the gate from now on. A second stop keeps the
    /// first reason.
    pub fn stop(&mut self, why: Ekf2BiasStop) -> Ekf2BiasGate {
        if self.stopped.is_none() {
            self.stopped = Some(why);
            if self.restoring {
                self.frozen = self.restorer.bias();
                self.restoring = self.frozen.is_some();
            }
        }
        if self.restoring {
            Ekf2BiasGate::Restore
        } else {
            Ekf2BiasGate::AsSent
        }
    }

    /// `auto` only: PX4's integration interval became known; when
    /// HIGHRES_IMU is asked for less often (`imu_interval_s` more than
    /// 1.2 × `integration_interval_s`), stops with
    /// [`Ekf2BiasStop::NotEverySampleStreamed`] and returns it.
    pub fn on_integration_interval(
        &mut self,
        integration_interval_s: f64,
        imu_interval_s: f64,
    ) -> Option<Ekf2BiasStop> {
        let sparse = integration_interval_s > 0.0 && imu_interval_s > 1.2 * integration_interval_s;
        if !sparse {
            return None;
        }
        self.stop_auto(Ekf2BiasStop::NotEverySampleStreamed)
    }

    /// Stops an `auto` session that has not stopped yet, for `why` (a
    /// reason `restore`, which skips the checks, ignores); returns `why`
    /// when it did.
    pub fn stop_auto(&mut self, why: Ekf2BiasStop) -> Option<Ekf2BiasStop> {
        if self.mode != Ekf2BiasMode::Auto || self.stopped.is_some() {
            return None;
        }
        self.stop(why);
        Some(why)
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
        // The same samples: no check fails, the zero interval included
        // (gyro x crosses zero).
        assert_eq!((r.same_imu(), r.checks_failed), (SameImu::Same, 0));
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

    /// A xorshift normal-ish draw (sum of four uniforms, σ 1).
    fn draws(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            let mut u = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            (u() + u() + u() + u()) * 3f64.sqrt()
        }
    }

    /// HIGHRES_IMU samples held before the first decision.
    fn held_samples(gates: &[Ekf2BiasGate]) -> usize {
        gates
            .iter()
            .take_while(|g| **g == Ekf2BiasGate::Hold)
            .count()
    }

    /// One simulated PX4 run for the session tests.
    #[derive(Debug, Clone, Copy)]
    struct Px4Run {
        /// HIGHRES_IMU samples (200 Hz).
        n: u64,
        /// SCALED_IMU from a second IMU seeing the same motion with its
        /// own bias and noise (σ rad/s, m/s² per sample), from this
        /// sample on.
        other: Option<(f64, f64, u64)>,
        /// SCALED_IMU streamed at all.
        scaled: bool,
        /// Every n-th HIGHRES_IMU lost (0: none).
        drop_every: u64,
        /// At rest: no wobble, every gyro axis and the horizontal
        /// accelerometer in the zero interval.
        still: bool,
        /// The first IMU's noise per sample (rad/s, m/s²).
        noise: (f64, f64),
    }

    impl Px4Run {
        fn new(n: u64) -> Self {
            Self {
                n,
                other: None,
                scaled: true,
                drop_every: 0,
                still: false,
                noise: (0.5e-3, 7e-3),
            }
        }
    }

    /// PX4 at 200 Hz: HIGHRES_IMU (EKF2's bias subtracted, float) every
    /// 5 ms, SCALED_IMU (truncated counts) of every fourth sample, 0.3 ms
    /// after it. EKF2 learns its bias with τ 2 s from a second before the
    /// first sample and republishes it, as `estimator_sensor_bias`, when it
    /// moved by more than 1e-3 or after a second: steps of about a count.
    /// Returns each HIGHRES_IMU's gate and the stop notes.
    fn px4_at_rest(s: &mut Ekf2BiasSession, run: Px4Run) -> (Vec<Ekf2BiasGate>, Vec<Ekf2BiasStop>) {
        use crate::autopilot::Quantise;
        use crate::decode::{CountRounding, MILLI_G_MPS2};
        let mut noise = draws(11);
        let mut noise2 = draws(29);
        let target_g = Vector3::new(2e-3, -1e-3, 0.5e-3);
        let target_a = Vector3::new(0.03, 0.01, -0.02);
        let (mut pub_g, mut pub_a, mut pub_t) = (Vector3::zeros(), Vector3::zeros(), -1.0);
        let (mut gates, mut notes) = (Vec::new(), Vec::new());
        for k in 0..run.n {
            let t_us = 5_000_000 + k * 5_000;
            let t = k as f64 * 0.005;
            let learnt = 1.0 - (-(t + 1.0) / 2.0).exp();
            let (bg, ba) = (target_g * learnt, target_a * learnt);
            if (bg - pub_g).norm() > 1e-3 || (ba - pub_a).norm() > 1e-3 || t - pub_t >= 1.0 {
                (pub_g, pub_a, pub_t) = (bg, ba, t);
            }
            let wobble = if run.still {
                0.0
            } else {
                0.01 * (3.0 * t).sin()
            };
            let motion_g = Vector3::new(wobble, -0.5 * wobble, 0.2 * wobble);
            let motion_a = Vector3::new(0.2 * wobble, 0.1 * wobble, -9.80665);
            let g = motion_g + Vector3::from_fn(|_, _| run.noise.0 * noise());
            let a = motion_a + Vector3::from_fn(|_, _| run.noise.1 * noise());
            if run.drop_every == 0 || k % run.drop_every != 0 {
                s.on_highres(t_us, g - pub_g, a - pub_a);
                let (gate, note) = s.gate(t_us);
                gates.push(gate);
                notes.extend(note);
            }
            if run.scaled && k % 4 == 0 {
                let (sg, sa) = match run.other {
                    Some((ng, na, from)) if k >= from => (
                        motion_g
                            + Vector3::new(1e-3, 2e-3, -1e-3)
                            + Vector3::from_fn(|_, _| ng * noise2()),
                        motion_a
                            + Vector3::new(0.05, 0.0, 0.02)
                            + Vector3::from_fn(|_, _| na * noise2()),
                    ),
                    _ => (g, a),
                };
                let (q, rd) = (Quantise::TowardZero, CountRounding::TowardZero);
                let sg = sg.map(|v| rd.value(q.to_i16(v * 1e3)) * 1e-3);
                let sa = sa.map(|v| rd.value(q.to_i16(v / MILLI_G_MPS2)) * MILLI_G_MPS2);
                s.on_scaled(((t_us + 300) / 1000) as u32, sg, sa);
            }
        }
        (gates, notes)
    }

    /// GIVEN PX4 with a wobble, or at rest (every gyro axis and the
    /// horizontal accelerometer in the zero interval, where a count is read
    /// as 0 and may be a whole count off), EKF2 republishing its bias in
    /// steps WHEN SCALED_IMU is the same IMU THEN `auto` holds the IMU for
    /// ten pairs and 20 checks (≈ 0.4 s), at most the bias steps fail, and
    /// it restores from then on — also with every fifth HIGHRES_IMU lost,
    /// and for a quiet IMU (0.2 mrad/s, 0.2 mG per sample); WHEN SCALED_IMU
    /// is another IMU, as noisy as the first (σ 0.5 mrad/s, 0.7 mG per 5 ms
    /// sample) or quieter (0.3 mrad/s, 0.5 mG), moving or at rest, THEN
    /// most checks fail and the samples go as sent, said once.
    #[test]
    fn auto_restores_only_when_scaled_imu_carries_the_same_samples() {
        let quiet = (0.2e-3, 2e-3);
        for (still, drop_every, noise) in [
            (false, 0, (0.5e-3, 7e-3)),
            (false, 5, (0.5e-3, 7e-3)),
            (true, 0, (0.5e-3, 7e-3)),
            (true, 5, quiet),
        ] {
            let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 5_000_000, 3.0);
            let run = Px4Run {
                still,
                drop_every,
                noise,
                ..Px4Run::new(2_000)
            };
            let (gates, notes) = px4_at_rest(&mut s, run);
            let held = held_samples(&gates);
            println!(
                "same IMU, still {still}, every {drop_every}th lost, noise {noise:?}: held {held} samples, {} checks failed, {} unpaired",
                s.restorer.checks_failed, s.restorer.unpaired
            );
            assert!(notes.is_empty(), "{notes:?}");
            assert_eq!(s.restorer.same_imu(), SameImu::Same);
            assert!(
                s.restorer.checks_failed <= 2,
                "{}",
                s.restorer.checks_failed
            );
            assert!((80..=90).contains(&held), "{held}");
            assert!(gates[held..].iter().all(|g| *g == Ekf2BiasGate::Restore));
            let (bg, _) = s.bias().expect("restoring");
            assert!(
                (bg - Vector3::new(2e-3, -1e-3, 0.5e-3)).amax() < 0.3e-3,
                "{bg}"
            );
        }
        for still in [false, true] {
            for (ng, na) in [(0.5e-3, 7e-3), (0.3e-3, 5e-3)] {
                let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 5_000_000, 3.0);
                let run = Px4Run {
                    other: Some((ng, na, 0)),
                    still,
                    ..Px4Run::new(2_000)
                };
                let (gates, notes) = px4_at_rest(&mut s, run);
                let checks = s.restorer.pairs.saturating_sub(1).max(1);
                println!(
                    "another IMU (σ {:.1} mrad/s, {:.1} mG), still {still}: {} of ≈{checks} checks failed, notes {notes:?}",
                    ng * 1e3,
                    na / 9.80665e-3,
                    s.restorer.checks_failed
                );
                assert_eq!(s.restorer.same_imu(), SameImu::Different);
                assert_eq!(notes, vec![Ekf2BiasStop::NotTheSameImu]);
                assert!(!gates.contains(&Ekf2BiasGate::Restore));
                assert_eq!(*gates.last().expect("gated"), Ekf2BiasGate::AsSent);
                assert!(!s.restoring() && s.bias().is_none());
            }
        }
    }

    /// GIVEN `auto` restoring WHEN SCALED_IMU becomes another IMU at 5 s
    /// (PX4 switched something over) THEN within the 50-check window the
    /// check says so, once, and the difference in use is frozen: every
    /// sample is still restored, by the same difference to the end, though
    /// the restorer's own average goes on moving.
    #[test]
    fn a_switch_to_another_imu_freezes_the_restored_difference() {
        let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 5_000_000, 3.0);
        let before = Px4Run::new(1_100);
        let (gates, notes) = px4_at_rest(&mut s, before);
        assert!(notes.is_empty());
        let at_switch = s.bias().expect("restoring");
        let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 5_000_000, 3.0);
        let run = Px4Run {
            other: Some((0.5e-3, 7e-3, 1_000)),
            ..Px4Run::new(2_000)
        };
        let (gates2, notes) = px4_at_rest(&mut s, run);
        assert_eq!(notes, vec![Ekf2BiasStop::NotTheSameImu]);
        let held = held_samples(&gates);
        assert!(gates2[held..].iter().all(|g| *g == Ekf2BiasGate::Restore));
        let frozen = s.bias().expect("frozen");
        let moving = s.restorer.bias().expect("learnt");
        println!(
            "frozen gyro {:?} mrad/s (at 5.5 s without the switch {:?}), the restorer's own {:?}",
            (frozen.0 * 1e3).as_slice(),
            (at_switch.0 * 1e3).as_slice(),
            (moving.0 * 1e3).as_slice()
        );
        // Frozen within 0.25 s of the switch: close to the same IMU's
        // difference then, far from what the second IMU's pairs teach.
        assert!((frozen.0 - at_switch.0).amax() < 0.3e-3, "{:?}", frozen.0);
        assert!((moving.0 - frozen.0).amax() > 0.8e-3, "{:?}", moving.0);
    }

    /// GIVEN `restore` (forced) WHEN SCALED_IMU is another IMU THEN it
    /// restores anyway once the bias is known (the check only reported);
    /// WHEN no SCALED_IMU comes THEN `auto` gives up after 1.5 s, said once.
    #[test]
    fn restore_ignores_the_check_and_a_missing_scaled_imu_ends_the_wait() {
        let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Restore, 5_000_000, 3.0);
        let run = Px4Run {
            other: Some((0.5e-3, 7e-3, 0)),
            ..Px4Run::new(1_000)
        };
        let (gates, notes) = px4_at_rest(&mut s, run);
        assert!(notes.is_empty());
        assert_eq!(s.restorer.same_imu(), SameImu::Different);
        let held = held_samples(&gates);
        assert!((30..=45).contains(&held), "{held}");
        assert!(gates[held..].iter().all(|g| *g == Ekf2BiasGate::Restore));

        // Begun 1.5 s before the first sample: the wait would be over at
        // once, but a reboot then, while the IMU is held, starts it afresh.
        let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 3_500_000, 3.0);
        s.on_reboot(5_000_000);
        assert_eq!(s.restorer.relearned, 1);
        let run = Px4Run {
            scaled: false,
            ..Px4Run::new(1_000)
        };
        let (gates, notes) = px4_at_rest(&mut s, run);
        assert_eq!(notes, vec![Ekf2BiasStop::NoScaledImu]);
        let held = held_samples(&gates);
        assert_eq!(held, 300, "1.5 s at 200 Hz");
        assert!(gates[held..].iter().all(|g| *g == Ekf2BiasGate::AsSent));
    }

    /// GIVEN `auto` WHEN HIGHRES_IMU is asked every 4 ms and PX4
    /// integrates every 2.5 ms THEN it stops, once; at 4 or 5 ms it does
    /// not; `restore` never stops for it; a restoring session freezes.
    #[test]
    fn an_integration_faster_than_the_stream_stops_auto() {
        let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 0, 3.0);
        assert_eq!(s.on_integration_interval(0.005, 0.004), None);
        assert_eq!(s.on_integration_interval(0.004, 0.004), None);
        assert_eq!(
            s.on_integration_interval(0.0025, 0.004),
            Some(Ekf2BiasStop::NotEverySampleStreamed)
        );
        assert_eq!(s.on_integration_interval(0.0025, 0.004), None);
        assert_eq!(s.gate(1).0, Ekf2BiasGate::AsSent);
        let mut r = Ekf2BiasSession::new(Ekf2BiasMode::Restore, 0, 3.0);
        assert_eq!(r.on_integration_interval(0.0025, 0.004), None);
        // Restoring, then stopped: the difference in use stays.
        let mut s = Ekf2BiasSession::new(Ekf2BiasMode::Auto, 5_000_000, 3.0);
        let (gates, _) = px4_at_rest(&mut s, Px4Run::new(400));
        assert_eq!(*gates.last().expect("gated"), Ekf2BiasGate::Restore);
        let before = s.bias().expect("restoring");
        assert_eq!(s.stop(Ekf2BiasStop::TooFewPairs), Ekf2BiasGate::Restore);
        assert_eq!(s.bias(), Some(before));
        assert_eq!(s.stopped(), Some(Ekf2BiasStop::TooFewPairs));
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
