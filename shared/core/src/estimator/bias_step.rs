//! Detects a step of the gyro bias the filter does not model: the bias an
//! autopilot's stream carries can jump (PX4 subtracts EKF2's bias estimate
//! from HIGHRES_IMU, and switching to another IMU or an EKF2 bias reset
//! changes what is left), far faster than the Gauss–Markov process noise
//! lets the filter follow.
//!
//! The test. For a consistent filter each GPS update's correction of the
//! gyro bias, δb_k = x⁺ − x⁻ on that block, is zero-mean with covariance
//! P⁻ − P⁺, and the corrections of different updates are uncorrelated (the
//! innovations are white). So over a window the sum S_i = Σ δb_k,i of axis
//! i has variance V_i = Σ (P⁻ − P⁺)_k,ii, and S_i² / V_i is χ²(1). A bias
//! the filter is wrong about by more than it believes makes every
//! correction lean the same way: S_i grows with the window, √V_i only with
//! its square root. The test ratio is max_i S_i² / (V_i · threshold), < 1
//! accepted (EKF2's semantics).
//!
//! Sans I/O, pure: the estimator feeds it its updates, reports a detection
//! (`faults.gyro_bias_step`, `counters.gyro_bias_steps`,
//! `gyro_bias_step_test_ratio`) and, only if configured
//! (`widen`), widens the gyro-bias covariance back to its prior and the
//! attitude's by what such a bias turns it by over the window.

use std::collections::VecDeque;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The test's settings (`bias_step` in the estimator configuration). The
/// window reaches back `window_s` but always holds at least `min_updates`
/// (at 1 Hz GPS the default 20 s would hold 21: it stretches to 25 s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BiasStepConfig {
    /// Window the corrections are summed over, s; 0: the test is off.
    /// Default 20 (100 GPS updates at 5 Hz).
    pub window_s: f64,
    /// Fewest updates in the window before the test is made. Default 25.
    pub min_updates: u32,
    /// χ²(1) threshold of S_i² / V_i. Default 30: a false alarm probability
    /// of 4e-8 per axis and update for a consistent filter (the overlapping
    /// windows' tests are correlated, so fewer in practice).
    pub threshold: f64,
    /// On a detection, widen the gyro-bias variance back to
    /// `initial.gyro_bias_radps` σ_b and each attitude axis's by
    /// (σ_b · `window_s`)² (10° at the defaults, at most 30°; an attitude
    /// reset: `att_resets` counts it and the heading must align again). On `eval imu-input`'s
    /// 0.3 °/s step this recovers the reference's accuracy (the outage
    /// after it 15.8 → 5.0 m, NEES per dof 2.5 → 0.29; widening the bias
    /// alone gave 46.6 m, NEES 5.8). Default off: on the real drive
    /// (drive_0708), whose gyro offset wanders with the road's vibration,
    /// the test flags 12–17 episodes and the 10° widening before an outage
    /// costs more than it buys (60 s windows 217 / 585 / 224 → 586 / 523 /
    /// 814 m).
    pub widen: bool,
}

impl Default for BiasStepConfig {
    fn default() -> Self {
        Self {
            window_s: 20.0,
            min_updates: 25,
            threshold: 30.0,
            widen: false,
        }
    }
}

/// One update's correction of the gyro bias and its predicted variance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    t_us: u64,
    correction: Vector3<f64>,
    variance: Vector3<f64>,
}

/// The test's state; see the [module documentation](self).
#[derive(Debug, Clone, PartialEq)]
pub struct BiasStepTest {
    entries: VecDeque<Entry>,
    sum: Vector3<f64>,
    variance: Vector3<f64>,
    ratio: f64,
    /// A failing test starts an episode only after it passed again.
    armed: bool,
    /// Records since the running sums were last recomputed.
    since_resum: u32,
}

impl Default for BiasStepTest {
    fn default() -> Self {
        Self {
            entries: VecDeque::new(),
            sum: Vector3::zeros(),
            variance: Vector3::zeros(),
            ratio: 0.0,
            armed: true,
            since_resum: 0,
        }
    }
}

/// Records between recomputations of the running sums from the window.
const RESUM_EVERY: u32 = 256;

impl BiasStepTest {
    /// Records the update at `t_us` that corrected the gyro bias by
    /// `correction` (rad/s, body axes) while its covariance's diagonal
    /// shrank by `variance_drop` (P⁻ − P⁺, (rad/s)²). True when the test
    /// starts failing: a bias step (one per episode: the test must pass
    /// again before the next counts). Entries not finite are ignored.
    pub fn record(
        &mut self,
        cfg: &BiasStepConfig,
        t_us: u64,
        correction: &Vector3<f64>,
        variance_drop: &Vector3<f64>,
    ) -> bool {
        if cfg.window_s <= 0.0
            || !correction.iter().all(|v| v.is_finite())
            || !variance_drop.iter().all(|v| v.is_finite())
        {
            return false;
        }
        let e = Entry {
            t_us,
            correction: *correction,
            variance: variance_drop.map(|v| v.max(0.0)),
        };
        self.entries.push_back(e);
        self.sum += e.correction;
        self.variance += e.variance;
        let window_us = (cfg.window_s * 1e6) as u64;
        let keep = (cfg.min_updates as usize).max(1);
        while let Some(old) = self.entries.front().copied() {
            if t_us.saturating_sub(old.t_us) <= window_us || self.entries.len() <= keep {
                break;
            }
            self.entries.pop_front();
            self.sum -= old.correction;
            self.variance -= old.variance;
        }
        // Subtracting what leaves the window accumulates rounding (the
        // first corrections after the start are large): recompute now and
        // then.
        self.since_resum += 1;
        if self.since_resum >= RESUM_EVERY {
            self.resum();
        }
        if self.entries.len() < keep {
            self.ratio = 0.0;
            self.armed = true;
            return false;
        }
        self.ratio = (0..3)
            .filter(|&i| self.variance[i] > 0.0)
            .map(|i| self.sum[i] * self.sum[i] / (self.variance[i] * cfg.threshold))
            .fold(0.0, f64::max);
        let failing = self.ratio >= 1.0;
        let starts = failing && self.armed;
        self.armed = !failing;
        starts
    }

    /// Whether the test fails at the last update.
    pub fn failing(&self) -> bool {
        self.ratio >= 1.0
    }

    /// The last test ratio, max_i S_i² / (V_i · threshold) (0 before the
    /// window has its fewest updates).
    pub fn ratio(&self) -> f64 {
        self.ratio
    }

    /// The summed corrections over the window, rad/s.
    pub fn summed_correction(&self) -> Vector3<f64> {
        self.sum
    }

    /// Forgets the window (after a detection was acted on, or a restart).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    fn resum(&mut self) {
        self.sum = self.entries.iter().map(|e| e.correction).sum();
        self.variance = self.entries.iter().map(|e| e.variance).sum();
        self.since_resum = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    fn normal3(rng: &mut rand::rngs::StdRng) -> Vector3<f64> {
        Vector3::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal))
    }

    /// GIVEN corrections drawn as a consistent filter makes them, 5 Hz for
    /// an hour, with per-axis variances spanning four decades WHEN tested
    /// THEN no alarm, and the statistic behaves as the largest of three
    /// χ²(1) draws (median ≈ 1.64).
    #[test]
    fn a_consistent_filter_raises_no_alarm_in_an_hour() {
        let cfg = BiasStepConfig::default();
        let mut t = BiasStepTest::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let var = Vector3::new(1e-10, 1e-12, 1e-14);
        let mut alarms = 0;
        let mut ratios = Vec::new();
        for k in 0..5 * 3600u64 {
            let c = normal3(&mut rng).component_mul(&var.map(f64::sqrt));
            if t.record(&cfg, k * 200_000, &c, &var) {
                alarms += 1;
            }
            if k % 100 == 99 {
                ratios.push(t.ratio() * cfg.threshold);
            }
        }
        ratios.sort_by(f64::total_cmp);
        let median = ratios[ratios.len() / 2];
        println!("alarms {alarms}, median of max over axes S²/V {median:.2}");
        assert_eq!(alarms, 0);
        // The max of three χ²(1): median ≈ 1.64.
        assert!((0.8..3.0).contains(&median), "{median}");
    }

    /// GIVEN a filter whose corrections lean on one axis (a bias it is
    /// wrong about) WHEN tested THEN S²/V ≈ n·lean²: at a fifth of their
    /// own σ it would pass 30 only at n ≈ 750, more than the 100 updates of
    /// the 20 s window, so no alarm; at 1 σ it passes once the window holds
    /// its fewest 25, once (one episode while it keeps failing); off,
    /// never.
    #[test]
    fn a_persistent_lean_is_detected_and_the_off_switch_holds() {
        let cfg = BiasStepConfig::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let var = Vector3::repeat(1e-12);
        for (lean, want) in [(0.2, None), (1.0, Some(25..=60))] {
            let mut t = BiasStepTest::default();
            let mut first = None;
            let mut episodes = 0;
            for k in 0..500u64 {
                let mut c = normal3(&mut rng) * 1e-6;
                c.y += lean * 1e-6;
                if t.record(&cfg, k * 200_000, &c, &var) {
                    episodes += 1;
                    first.get_or_insert(k + 1);
                }
            }
            println!("lean {lean} σ: first alarm at update {first:?}, {episodes} episodes");
            match want {
                None => assert_eq!(first, None),
                Some(r) => {
                    assert!(first.is_some_and(|n| r.contains(&n)), "{first:?}");
                    assert_eq!(episodes, 1);
                    assert!(t.failing());
                }
            }
        }
        let off = BiasStepConfig {
            window_s: 0.0,
            ..cfg
        };
        let mut t = BiasStepTest::default();
        for k in 0..200u64 {
            assert!(!t.record(&off, k * 200_000, &Vector3::repeat(1.0), &var));
        }
        // At 1 Hz the 20 s window stretches to hold its fewest 25.
        let mut t = BiasStepTest::default();
        let mut alarm = None;
        for k in 0..40u64 {
            let c = Vector3::new(0.0, 2e-6, 0.0);
            if t.record(&cfg, k * 1_000_000, &c, &var) {
                alarm = Some(k + 1);
            }
        }
        assert_eq!(alarm, Some(25), "tested once 25 are in, 24 s apart");
        // NaN ignored, not summed.
        let mut t = BiasStepTest::default();
        assert!(!t.record(&cfg, 0, &Vector3::new(f64::NAN, 0.0, 0.0), &var));
        assert_eq!(t.summed_correction(), Vector3::zeros());
    }
}
