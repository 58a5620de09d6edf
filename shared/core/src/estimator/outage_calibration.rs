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
//! reference. The ratio of sums over the last `memory` forks
//!
//! `κ = Σ d² / Σ (σ²_fork + σ²_ref)`
//!
//! is the factor by which the dead-reckoned variance was too small. Here
//! `d` is the horizontal difference, m; `σ²_fork` the copy's predicted
//! horizontal variance and `σ²_ref` the estimator's, m². κ is never taken
//! below 1: the calibration only widens.
//!
//! In a real outage the reported horizontal variance becomes
//! `σ²₀ + κ (σ² − σ²₀)`, with `σ₀` the 1σ at the last GPS fusion. It is
//! continuous at the outage's start, and only the growth is scaled. The
//! estimate itself is untouched: this is a statement about the
//! uncertainty, not a correction.
//!
//! Cost: up to `horizon_s / every_s` copies run beside the estimator (3 by
//! default), so about 4× the estimator's work. That is nothing on a
//! companion computer at real time (the estimator runs thousands of times
//! faster than real time), so the figure is opt-in for batch replays.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::history::ned_offset;
use crate::sample::ImuSample;

use super::{Estimator, Health, NavOutput, Phase};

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

/// One virtual outage in flight.
#[derive(Debug, Clone)]
struct Fork {
    est: Estimator,
    end_us: u64,
    /// The reference's reset count at the fork: a reset of the reference
    /// (a GPS glitch recovery, a restart) before the end makes it no
    /// reference for this copy.
    reference_resets: u64,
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

/// The virtual outages and the factor they measure.
#[derive(Debug, Clone)]
pub struct OutageCalibration {
    cfg: OutageCalibrationConfig,
    forks: Vec<Fork>,
    last_fork_us: Option<u64>,
    completed: VecDeque<VirtualOutage>,
    /// Completed over the whole run (including those the memory dropped).
    completed_total: u64,
    /// Forks abandoned: the reference lost GPS or was reset before their
    /// end, or the comparison was not finite.
    abandoned: u64,
    /// Radial horizontal variance of the reference's latest solution within
    /// `max_fusion_age_s` of a GPS fusion, m².
    var_at_fusion_m2: Option<f64>,
    /// Calibrated over the filter's own horizontal σ at the latest
    /// solution (1 with GPS, or without a factor yet).
    sigma_ratio: f64,
}

/// Radial horizontal 1σ of a solution, m.
fn horizontal_sigma(o: &NavOutput) -> f64 {
    o.sigma_pos_ned_m.xy().norm()
}

impl OutageCalibration {
    /// No virtual outages yet.
    pub fn new(cfg: OutageCalibrationConfig) -> Self {
        Self {
            cfg,
            forks: Vec::new(),
            last_fork_us: None,
            completed: VecDeque::new(),
            completed_total: 0,
            abandoned: 0,
            var_at_fusion_m2: None,
            sigma_ratio: 1.0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &OutageCalibrationConfig {
        &self.cfg
    }

    fn enabled(&self) -> bool {
        self.cfg.horizon_s > 0.0 && self.cfg.every_s > 0.0 && self.cfg.memory > 0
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
        let mut i = 0;
        while i < self.forks.len() {
            if t < self.forks[i].end_us {
                i += 1;
                continue;
            }
            let mut f = self.forks.swap_remove(i);
            let copy = f.est.output();
            let same_reference = reference.health().counters.reset_total() == f.reference_resets;
            match (fresh && same_reference, copy) {
                (true, Some(c)) if f.est.phase() == Phase::Running => {
                    let d = ned_offset(&out.position, &c.position).xy().norm();
                    self.record(VirtualOutage {
                        start_us: f.end_us.saturating_sub((self.cfg.horizon_s * 1e6) as u64),
                        horiz_diff_m: d,
                        fork_sigma_m: horizontal_sigma(&c),
                        reference_sigma_m: horizontal_sigma(out),
                    });
                }
                _ => self.abandoned += 1,
            }
        }
        let due = self
            .last_fork_us
            .is_none_or(|l| t >= l + (self.cfg.every_s * 1e6) as u64);
        if fresh && due {
            let mut est = reference.clone();
            est.drop_pending_gps();
            self.forks.push(Fork {
                est,
                end_us: t + (self.cfg.horizon_s * 1e6) as u64,
                reference_resets: reference.health().counters.reset_total(),
            });
            self.last_fork_us = Some(t);
        }
    }

    fn record(&mut self, v: VirtualOutage) {
        if !(v.horiz_diff_m.is_finite()
            && v.fork_sigma_m.is_finite()
            && v.reference_sigma_m.is_finite())
        {
            self.abandoned += 1;
            return;
        }
        self.completed.push_back(v);
        self.completed_total += 1;
        while self.completed.len() > self.cfg.memory {
            self.completed.pop_front();
        }
    }

    /// The factor κ ≥ 1 on the dead-reckoned variance growth, once
    /// `min_completed` virtual outages are in the memory.
    pub fn factor(&self) -> Option<f64> {
        if self.completed.len() < self.cfg.min_completed.max(1) {
            return None;
        }
        let ratios: Vec<f64> = self
            .completed
            .iter()
            .filter_map(|v| {
                let var = v.fork_sigma_m.powi(2) + v.reference_sigma_m.powi(2);
                (var > 0.0).then(|| v.horiz_diff_m.powi(2) / var)
            })
            .collect();
        if ratios.is_empty() {
            return None;
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        Some(mean.clamp(1.0, self.cfg.max_factor))
    }

    /// The calibrated radial horizontal 1σ for the reference's solution
    /// `out`, m: `√(σ²₀ + κ (σ² − σ²₀))` while no GPS has been fused for
    /// longer than `max_fusion_age_s`, the filter's own σ otherwise (or
    /// without a factor yet).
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

    /// Virtual outages completed over the run, and those abandoned (the
    /// reference itself lost GPS or was reset before the end, or the copy
    /// had no solution).
    pub fn counts(&self) -> (u64, u64) {
        (self.completed_total, self.abandoned)
    }

    /// Virtual outages in flight.
    pub fn in_flight(&self) -> usize {
        self.forks.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outage(d: f64, fork: f64, reference: f64) -> VirtualOutage {
        VirtualOutage {
            start_us: 0,
            horiz_diff_m: d,
            fork_sigma_m: fork,
            reference_sigma_m: reference,
        }
    }

    /// κ is the mean of d² / (σ²_fork + σ²_ref) over the memory: none
    /// before `min_completed`, never below 1, at most `max_factor`; the
    /// oldest drop out; non-finite comparisons are abandoned, not counted.
    #[test]
    fn the_factor_is_the_mean_normalised_square_over_the_memory() {
        let cfg = OutageCalibrationConfig {
            memory: 3,
            min_completed: 2,
            max_factor: 50.0,
            ..Default::default()
        };
        let mut c = OutageCalibration::new(cfg);
        c.record(outage(3.0, 1.0, 0.0)); // 9
        assert_eq!(c.factor(), None);
        c.record(outage(4.0, 1.0, 1.0)); // 8
        assert!((c.factor().expect("a factor") - 8.5).abs() < 1e-12);
        c.record(outage(0.0, 1.0, 1.0)); // 0
        assert!((c.factor().expect("a factor") - 17.0 / 3.0).abs() < 1e-12);
        c.record(outage(1.0, 2.0, 0.0)); // 0.25; the 9 drops out
        assert!((c.factor().expect("a factor") - 8.25 / 3.0).abs() < 1e-12);
        c.record(outage(f64::NAN, 1.0, 1.0));
        assert_eq!(c.counts(), (4, 1));
        for _ in 0..3 {
            c.record(outage(0.1, 1.0, 1.0));
        }
        assert_eq!(
            c.factor(),
            Some(1.0),
            "an over-cautious filter is left alone"
        );
        for _ in 0..3 {
            c.record(outage(100.0, 1.0, 0.0));
        }
        assert_eq!(c.factor(), Some(50.0));
    }

    /// Off (horizon 0): no forks, no factor, the σ untouched.
    #[test]
    fn off_does_nothing() {
        let mut c = OutageCalibration::new(OutageCalibrationConfig {
            horizon_s: 0.0,
            ..Default::default()
        });
        let est = Estimator::new(super::super::EstimatorConfig::default());
        let s = ImuSample {
            t_us: 1_000,
            gyro_radps: nalgebra::Vector3::zeros(),
            accel_mps2: nalgebra::Vector3::new(0.0, 0.0, -9.8),
            temperature_c: None,
        };
        c.push_imu(&est, &s, None);
        assert_eq!(c.in_flight(), 0);
        assert_eq!(c.factor(), None);
    }
}
