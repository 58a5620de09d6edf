//! Virtual outages: the dead-reckoning uncertainty checked on the vehicle's
//! own data, while GPS is still there.
//!
//! The filter's covariance growth without GPS is only as good as its error
//! model. On the simulator it is right. On a real car-roof MEMS
//! (drive_0708) the dead-reckoned error after 15–60 s is 2–5× its own σ,
//! while the per-update statistics with GPS look consistent. The missing
//! error is an offset that lasts tens of seconds (a gyro offset that
//! follows the vibration), so only an outage shows it (docs/ACCURACY.md).
//!
//! So we fly outages that are not there. Every `every_s` while GPS is
//! fused, a copy of the estimator is forked and fed the same IMU samples
//! but no GPS, for `horizon_s`. At its end the copy's horizontal position
//! is compared with the estimator's, which kept GPS and serves as the
//! reference. Over the last `memory` comparisons the mean normalised
//! square
//!
//! `κ̂ = mean( d² / (σ²_copy + σ²_ref) )`
//!
//! estimates the factor by which the dead-reckoned variance was too small.
//! Here `d` is the horizontal difference, m; `σ²_copy` the copy's predicted
//! radial horizontal variance and `σ²_ref` the reference's, m². It is a
//! mean of ratios, not a ratio of sums: the first copies after a start
//! carry far larger σ's than later ones and would otherwise outvote them.
//!
//! For an honest filter each ratio is a χ²₂/2 draw (mean 1, variance 1),
//! so κ̂ scatters above 1 half the time. The factor is therefore applied
//! only when the hypothesis "honest" is rejected at 5 %, one-sided: when
//! `κ̂ > 1 + 1.645 / √n_eff`, with `n_eff = n · min(1, every_s /
//! horizon_s)` the independent comparisons among `n` overlapping ones
//! (1.82 with the defaults). Otherwise the factor is 1. It is never more
//! than `max_factor`.
//!
//! In a real outage the reported horizontal variance becomes
//! `σ²₀ + κ (σ² − σ²₀)`. Here `σ₀` is the radial σ of the last solution
//! within `max_fusion_age_s` of a GPS fusion. It is continuous at the
//! outage's start, and only the growth is scaled. The estimate itself is
//! untouched: this is a statement about the uncertainty, not a
//! correction.
//!
//! A copy is abandoned, not compared, when its reference goes without
//! GPS at any moment before the copy's end, when the reference or the copy
//! is reset (a glitch recovery, a restart), or when the copy has no
//! solution.
//!
//! Cost: at most `ceil(horizon_s / every_s)` copies run beside the
//! estimator (3 by default), so about 4× the estimator's work. That is
//! nothing on a companion computer at real time (docs/BENCHMARKS.md: 0.2 %
//! of a core at 1 kHz IMU).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::history::ned_offset;
use crate::sample::ImuSample;

use super::{Estimator, Health, InvalidSetting, NavOutput, Phase};

/// Settings of the virtual outages.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutageCalibrationConfig {
    /// Length of each virtual outage, s (0 turns the calibration off).
    pub horizon_s: f64,
    /// Interval between forks, s.
    pub every_s: f64,
    /// Completed virtual outages the factor is computed over (the latest).
    pub memory: usize,
    /// Completed virtual outages needed before a factor is reported.
    pub min_completed: usize,
    /// Largest factor applied to the variance growth.
    pub max_factor: f64,
    /// A fork starts, and a comparison counts, only within this time of a
    /// GPS fusion of the reference estimator, s.
    pub max_fusion_age_s: f64,
}

impl Default for OutageCalibrationConfig {
    fn default() -> Self {
        Self {
            horizon_s: 30.0,
            every_s: 10.0,
            memory: 12,
            min_completed: 3,
            max_factor: 100.0,
            max_fusion_age_s: 1.0,
        }
    }
}

/// The longest virtual outage accepted, s (a day: beyond it a copy never
/// completes in any flight).
pub const MAX_HORIZON_S: f64 = 86_400.0;

impl OutageCalibrationConfig {
    /// Checks every field: `horizon_s` 0 (off) to [`MAX_HORIZON_S`]; when
    /// on, `every_s` at least `horizon_s / 100` (at most 100 copies in
    /// flight), `max_fusion_age_s` positive, `max_factor` ≥ 1, `memory` ≥ 1
    /// and ≥ `min_completed`.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let check = |field, value, ok, why| InvalidSetting::unless(ok, field, value, why);
        let h = self.horizon_s;
        check(
            "outage_calibration.horizon_s",
            h,
            h.is_finite() && (0.0..=MAX_HORIZON_S).contains(&h),
            "must be 0 (off) to 86400 s",
        )?;
        if h == 0.0 {
            return Ok(());
        }
        check(
            "outage_calibration.every_s",
            self.every_s,
            self.every_s.is_finite() && self.every_s >= h / 100.0,
            "must be at least horizon_s / 100 (at most 100 copies in flight)",
        )?;
        check(
            "outage_calibration.max_fusion_age_s",
            self.max_fusion_age_s,
            self.max_fusion_age_s.is_finite() && self.max_fusion_age_s > 0.0,
            "must be a positive number of seconds",
        )?;
        check(
            "outage_calibration.max_factor",
            self.max_factor,
            self.max_factor.is_finite() && self.max_factor >= 1.0,
            "must be a number ≥ 1",
        )?;
        check(
            "outage_calibration.memory",
            self.memory as f64,
            self.memory > 0 && self.min_completed <= self.memory,
            "must be at least 1 and at least min_completed",
        )
    }

    fn horizon_us(&self) -> u64 {
        (self.horizon_s * 1e6) as u64
    }

    fn every_us(&self) -> u64 {
        (self.every_s * 1e6) as u64
    }

    /// Copies at most in flight: `ceil(horizon_s / every_s)`.
    fn max_in_flight(&self) -> usize {
        (self.horizon_s / self.every_s).ceil().clamp(1.0, 100.0) as usize
    }
}

/// One virtual outage in flight.
#[derive(Debug, Clone)]
struct Fork {
    est: Estimator,
    end_us: u64,
    /// The reference's reset count at the fork.
    reference_resets: u64,
    /// The copy's own reset count at the fork.
    own_resets: u64,
    /// The reference went without GPS for longer than `max_fusion_age_s`
    /// at some moment since the fork.
    interrupted: bool,
}

/// One completed virtual outage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VirtualOutage {
    /// Fork time, µs.
    pub start_us: u64,
    /// Horizontal difference between the copy and the reference at the end, m.
    pub horiz_diff_m: f64,
    /// The copy's predicted horizontal 1σ at the end (radial), m.
    pub fork_sigma_m: f64,
    /// The reference's horizontal 1σ at the end (radial), m.
    pub reference_sigma_m: f64,
}

impl VirtualOutage {
    /// `d² / (σ²_copy + σ²_ref)`: 1 on average for an honest filter.
    pub fn normalised_square(&self) -> Option<f64> {
        let var = self.fork_sigma_m.powi(2) + self.reference_sigma_m.powi(2);
        (var > 0.0).then(|| self.horiz_diff_m.powi(2) / var)
    }
}

/// How many virtual outages completed and how many were abandoned.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct OutageCounts {
    /// Completed and compared, over the whole run (the memory keeps the
    /// latest only).
    pub completed: u64,
    /// Abandoned: the reference went without GPS or was reset before the
    /// end, the copy was reset or had no solution, or the comparison was
    /// not finite.
    pub abandoned: u64,
    /// Not forked because `max_in_flight` copies were already running.
    pub skipped: u64,
}

/// The virtual outages and the factor they measure.
#[derive(Debug, Clone)]
pub struct OutageCalibration {
    cfg: OutageCalibrationConfig,
    forks: Vec<Fork>,
    last_fork_us: Option<u64>,
    completed: VecDeque<VirtualOutage>,
    counts: OutageCounts,
    /// Radial horizontal variance of the reference's latest solution within
    /// `max_fusion_age_s` of a GPS fusion, m².
    var_at_fusion_m2: Option<f64>,
    /// Calibrated over the filter's own horizontal σ at the latest
    /// solution (1 with GPS, or without a factor).
    sigma_ratio: f64,
    /// [`factor`](Self::factor), recomputed when a comparison is recorded
    /// (not per IMU sample).
    factor: Option<f64>,
}

/// Radial horizontal 1σ of a solution, m.
fn horizontal_sigma(o: &NavOutput) -> f64 {
    o.sigma_pos_ned_m.xy().norm()
}

impl OutageCalibration {
    /// No virtual outages yet. An invalid configuration (see
    /// [`OutageCalibrationConfig::validate`]) turns the calibration off:
    /// validate it first to report the error.
    pub fn new(cfg: OutageCalibrationConfig) -> Self {
        let cfg = if cfg.validate().is_ok() {
            cfg
        } else {
            OutageCalibrationConfig {
                horizon_s: 0.0,
                ..cfg
            }
        };
        Self {
            cfg,
            forks: Vec::new(),
            last_fork_us: None,
            completed: VecDeque::new(),
            counts: OutageCounts::default(),
            var_at_fusion_m2: None,
            sigma_ratio: 1.0,
            factor: None,
        }
    }

    /// The settings in use (`horizon_s = 0` when the given ones were
    /// invalid).
    pub fn config(&self) -> &OutageCalibrationConfig {
        &self.cfg
    }

    fn enabled(&self) -> bool {
        self.cfg.horizon_s > 0.0
    }

    /// Feeds one IMU sample to the virtual outages. Call it after the
    /// reference estimator `reference` consumed the same sample, with the
    /// solution `out` it returned (if any). Forks a copy when one is due,
    /// and completes those whose horizon has passed.
    pub fn push_imu(&mut self, reference: &Estimator, sample: &ImuSample, out: Option<&NavOutput>) {
        if !self.enabled() {
            return;
        }
        let fresh = reference.phase() == Phase::Running
            && reference.health().time_since_gps_fusion_s <= self.cfg.max_fusion_age_s;
        for f in &mut self.forks {
            // A copy that restarts or rejects a sample simply has no
            // solution; its comparison is then skipped below.
            let _ = f.est.push_imu(sample);
            f.interrupted |= !fresh;
        }
        let Some(out) = out else {
            return;
        };
        if fresh {
            // Within `max_fusion_age_s` of a fusion: the variance the
            // outage, if one starts now, grows from.
            self.var_at_fusion_m2 = Some(horizontal_sigma(out).powi(2));
        }
        let s = horizontal_sigma(out);
        self.sigma_ratio = if s > 0.0 {
            (self.horizontal_sigma_m(reference, out) / s).max(1.0)
        } else {
            1.0
        };
        let t = out.t_us;
        let reference_resets = reference.health().counters.reset_total();
        let mut i = 0;
        while i < self.forks.len() {
            if t < self.forks[i].end_us {
                i += 1;
                continue;
            }
            let mut f = self.forks.swap_remove(i);
            let copy = f.est.output();
            let usable = fresh
                && !f.interrupted
                && reference_resets == f.reference_resets
                && f.est.health().counters.reset_total() == f.own_resets
                && f.est.phase() == Phase::Running;
            match copy {
                Some(c) if usable => {
                    let d = ned_offset(&out.position, &c.position).xy().norm();
                    self.record(VirtualOutage {
                        start_us: f.end_us.saturating_sub(self.cfg.horizon_us()),
                        horiz_diff_m: d,
                        fork_sigma_m: horizontal_sigma(&c),
                        reference_sigma_m: horizontal_sigma(out),
                    });
                }
                _ => self.counts.abandoned += 1,
            }
        }
        let due = self
            .last_fork_us
            .is_none_or(|l| t >= l.saturating_add(self.cfg.every_us()) || t < l);
        if fresh && due {
            if self.forks.len() >= self.cfg.max_in_flight() {
                self.counts.skipped += 1;
            } else {
                let mut est = reference.clone();
                est.drop_pending_gps();
                let own_resets = est.health().counters.reset_total();
                self.forks.push(Fork {
                    est,
                    end_us: t.saturating_add(self.cfg.horizon_us()),
                    reference_resets,
                    own_resets,
                    interrupted: false,
                });
            }
            self.last_fork_us = Some(t);
        }
    }

    /// The reference fused GPS outside [`push_imu`](Self::push_imu) (its
    /// `push_gps`): its σ is the fused one again until the next solution.
    pub fn gps_fused(&mut self) {
        self.sigma_ratio = 1.0;
    }

    fn record(&mut self, v: VirtualOutage) {
        if !(v.horiz_diff_m.is_finite()
            && v.fork_sigma_m.is_finite()
            && v.reference_sigma_m.is_finite())
        {
            self.counts.abandoned += 1;
            return;
        }
        self.completed.push_back(v);
        self.counts.completed += 1;
        while self.completed.len() > self.cfg.memory {
            self.completed.pop_front();
        }
        self.factor = self.significant_factor();
    }

    /// The measured mean normalised square κ̂ over the memory, once
    /// `min_completed` virtual outages are in it (not clamped, not tested).
    pub fn measured(&self) -> Option<f64> {
        if self.completed.len() < self.cfg.min_completed.max(1) {
            return None;
        }
        let r: Vec<f64> = self
            .completed
            .iter()
            .filter_map(VirtualOutage::normalised_square)
            .collect();
        (!r.is_empty()).then(|| r.iter().sum::<f64>() / r.len() as f64)
    }

    /// The factor κ on the dead-reckoned variance growth, once
    /// `min_completed` virtual outages are in the memory: κ̂ when it is
    /// significantly above 1 (the module documentation's one-sided test
    /// at 5 %), 1 otherwise; at most `max_factor`.
    pub fn factor(&self) -> Option<f64> {
        self.factor
    }

    fn significant_factor(&self) -> Option<f64> {
        let mean = self.measured()?;
        let n = self
            .completed
            .iter()
            .filter(|v| v.normalised_square().is_some())
            .count() as f64;
        let n_eff = (n * (self.cfg.every_s / self.cfg.horizon_s).min(1.0)).max(1.0);
        // Under "honest" each ratio has standard deviation 1 (χ²₂/2).
        let significant = mean > 1.0 + 1.645 / n_eff.sqrt();
        Some(if significant {
            mean.min(self.cfg.max_factor)
        } else {
            1.0
        })
    }

    /// The calibrated radial horizontal 1σ for the reference's solution
    /// `out`, m: `√(σ²₀ + κ (σ² − σ²₀))` while no GPS has been fused for
    /// longer than `max_fusion_age_s` (σ₀ the radial σ of the last solution
    /// before), the filter's own σ otherwise (or without a factor yet).
    pub fn horizontal_sigma_m(&self, reference: &Estimator, out: &NavOutput) -> f64 {
        let s = horizontal_sigma(out);
        let dead_reckoning = reference.health().time_since_gps_fusion_s > self.cfg.max_fusion_age_s;
        match (self.factor(), self.var_at_fusion_m2, dead_reckoning) {
            (Some(k), Some(v0), true) => {
                let v = s * s;
                (v0 + k * (v - v0).max(0.0)).sqrt()
            }
            _ => s,
        }
    }

    /// The calibrated radial horizontal σ over the filter's own at the
    /// reference's latest solution (≥ 1; 1 with GPS or without a factor).
    pub fn sigma_ratio(&self) -> f64 {
        self.sigma_ratio
    }

    /// Applies the calibration to the reference's latest solution: its
    /// north and east σ scaled so that their radial value is
    /// [`horizontal_sigma_m`](Self::horizontal_sigma_m) (the down σ and the
    /// estimate untouched).
    pub fn apply_to_output(&self, out: &mut NavOutput) {
        out.sigma_pos_ned_m.x *= self.sigma_ratio;
        out.sigma_pos_ned_m.y *= self.sigma_ratio;
    }

    /// Applies the calibration to the reference's health: the horizontal
    /// σ scaled as in [`apply_to_output`](Self::apply_to_output), and
    /// `outage_sigma_factor` set to κ (1 without one yet).
    pub fn apply_to_health(&self, h: &mut Health) {
        h.sigma_pos_horiz_m *= self.sigma_ratio;
        h.outage_sigma_factor = self.factor().unwrap_or(1.0);
    }

    /// The completed virtual outages in the memory, oldest first.
    pub fn completed(&self) -> impl Iterator<Item = &VirtualOutage> {
        self.completed.iter()
    }

    /// Completed, abandoned and skipped virtual outages so far.
    pub fn counts(&self) -> OutageCounts {
        self.counts
    }

    /// Virtual outages in flight.
    pub fn in_flight(&self) -> usize {
        self.forks.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn outage(d: f64, fork: f64, reference: f64) -> VirtualOutage {
        VirtualOutage {
            start_us: 0,
            horiz_diff_m: d,
            fork_sigma_m: fork,
            reference_sigma_m: reference,
        }
    }

    /// κ̂ is the mean of d² / (σ²_copy + σ²_ref) over the memory: none
    /// before `min_completed`, the oldest drop out, non-finite comparisons
    /// are abandoned, not counted.
    #[test]
    fn the_measured_factor_is_the_mean_normalised_square_over_the_memory() {
        let cfg = OutageCalibrationConfig {
            memory: 3,
            min_completed: 2,
            ..Default::default()
        };
        let mut c = OutageCalibration::new(cfg);
        c.record(outage(3.0, 1.0, 0.0)); // 9
        assert_eq!(c.measured(), None);
        assert_eq!(c.factor(), None);
        c.record(outage(4.0, 1.0, 1.0)); // 8
        assert!((c.measured().expect("two") - 8.5).abs() < 1e-12);
        c.record(outage(0.0, 1.0, 1.0)); // 0
        assert!((c.measured().expect("three") - 17.0 / 3.0).abs() < 1e-12);
        c.record(outage(1.0, 2.0, 0.0)); // 0.25; the 9 drops out
        assert!((c.measured().expect("three") - 8.25 / 3.0).abs() < 1e-12);
        c.record(outage(f64::NAN, 1.0, 1.0));
        assert_eq!(
            c.counts(),
            OutageCounts {
                completed: 4,
                abandoned: 1,
                skipped: 0
            }
        );
    }

    /// Monte Carlo, 2000 memories of 12 comparisons each: drawn as an
    /// honest filter's (d²/σ² ~ χ²₂/2), the factor stays 1 in at least
    /// 95 % of them (the test's 5 % level; conservative here, where the
    /// draws are independent but `n_eff` assumes a third of them are);
    /// drawn 4× too large, it is applied in at least 90 % and then within
    /// 2σ of 4 in 90 % of those; drawn 10⁴× too large, it stops at
    /// `max_factor`.
    #[test]
    fn the_factor_is_applied_only_when_significant() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut chi2_2_half = || -> f64 {
            let u: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
            -u.ln()
        };
        let (mut false_alarms, mut detected, mut close) = (0, 0, 0);
        let trials = 2000;
        for _ in 0..trials {
            let mut honest = OutageCalibration::new(OutageCalibrationConfig::default());
            let mut over = OutageCalibration::new(OutageCalibrationConfig::default());
            for _ in 0..12 {
                honest.record(outage(chi2_2_half().sqrt(), 1.0, 0.0));
                over.record(outage((4.0 * chi2_2_half()).sqrt(), 1.0, 0.0));
            }
            if honest.factor().expect("12 in memory") > 1.0 {
                false_alarms += 1;
            }
            let k = over.factor().expect("12 in memory");
            if k > 1.0 {
                detected += 1;
                // The mean of 12 draws of 4 · χ²₂/2 has σ 4/√12.
                if (k - 4.0).abs() < 2.0 * 4.0 / 12f64.sqrt() {
                    close += 1;
                }
            }
        }
        assert!(
            false_alarms * 20 <= trials,
            "false alarms {false_alarms} of {trials}"
        );
        assert!(
            detected * 10 >= trials * 9,
            "detected {detected} of {trials}"
        );
        assert!(
            close * 10 >= detected * 9,
            "near 4 in {close} of {detected}"
        );
        let mut huge = OutageCalibration::new(OutageCalibrationConfig::default());
        for _ in 0..12 {
            huge.record(outage(100.0 * (1.0 + chi2_2_half()), 1.0, 0.0));
        }
        assert_eq!(huge.factor(), Some(100.0));
    }

    /// Out-of-range settings are named by `validate` and turn the
    /// calibration off in `new`; horizon 0 is off and valid.
    #[test]
    fn bad_settings_are_rejected_by_name() {
        let ok = OutageCalibrationConfig::default();
        assert_eq!(ok.validate(), Ok(()));
        let off = OutageCalibrationConfig {
            horizon_s: 0.0,
            every_s: 0.0,
            ..ok
        };
        assert_eq!(off.validate(), Ok(()));
        for (cfg, field) in [
            (
                OutageCalibrationConfig {
                    horizon_s: -1.0,
                    ..ok
                },
                "horizon_s",
            ),
            (
                OutageCalibrationConfig {
                    horizon_s: f64::NAN,
                    ..ok
                },
                "horizon_s",
            ),
            (
                OutageCalibrationConfig {
                    horizon_s: 1e9,
                    ..ok
                },
                "horizon_s",
            ),
            (
                OutageCalibrationConfig {
                    every_s: 0.001,
                    ..ok
                },
                "every_s",
            ),
            (
                OutageCalibrationConfig {
                    every_s: f64::INFINITY,
                    ..ok
                },
                "every_s",
            ),
            (
                OutageCalibrationConfig {
                    max_factor: 0.5,
                    ..ok
                },
                "max_factor",
            ),
            (
                OutageCalibrationConfig {
                    max_fusion_age_s: 0.0,
                    ..ok
                },
                "max_fusion_age_s",
            ),
            (OutageCalibrationConfig { memory: 0, ..ok }, "memory"),
            (
                OutageCalibrationConfig {
                    min_completed: 13,
                    ..ok
                },
                "memory",
            ),
        ] {
            let e = cfg.validate().expect_err(field);
            assert_eq!(e.field, format!("outage_calibration.{field}"), "{e}");
            assert!(e
                .to_string()
                .starts_with(&format!("outage_calibration.{field} = ")));
            assert_eq!(OutageCalibration::new(cfg).config().horizon_s, 0.0);
        }
    }
}
