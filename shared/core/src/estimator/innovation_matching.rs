//! Innovation matching: horizontal velocity process noise added while the
//! GPS velocity innovations stay larger than the filter predicts.
//!
//! The white-noise densities are a property of the IMU *and of how it is
//! shaken*: on a rough road a car-roof MEMS gyro sees ±20 °/s of vibration
//! (drive_0708), and the integrated solution then drifts faster than the
//! configured densities allow. The filter, trusting its small covariance,
//! gives the GPS too little gain: the velocity innovation grows over a few
//! seconds until the gate rejects it and the glitch timer resets the state.
//!
//! Covariance matching (Mehra 1972) reads the missing noise off the
//! innovations: for a consistent filter the mean innovation square `ν²`
//! equals the predicted variance `S`. Running means of both (and of the
//! interval Δt between measurements) are kept; while `mean ν² > threshold ·
//! mean S`, the excess `(mean ν² − mean S) / Δt` is added to the horizontal
//! velocity process noise — the prior variance the innovations show was
//! missing — so the covariance opens until they agree with it again.
//! (Scaling the densities by `ν²/S` instead does nothing with an RTK
//! receiver: `S` is then almost all measurement noise.) Only *accepted*
//! innovations count (a GPS glitch is the gate's business, not a reason to
//! trust the IMU less); the added noise fades with the time constant when
//! GPS stops.

use super::config::InnovationMatchingConfig;

/// Running means of the horizontal GPS velocity innovations' squares, of
/// their predicted variances and of the interval between them, and the
/// velocity process noise they imply.
#[derive(Debug, Clone, Copy, Default)]
pub struct InnovationMatching {
    means: Option<Means>,
    last_us: Option<u64>,
}

#[derive(Debug, Clone, Copy)]
struct Means {
    /// ν², (m/s)².
    nu2: f64,
    /// Predicted innovation variance S, (m/s)².
    s: f64,
    /// Interval between fused velocities, s.
    dt_s: f64,
}

impl InnovationMatching {
    /// Records one fused GPS velocity at `t_us` (µs): `nu2` the mean of its
    /// accepted horizontal innovations' squares, (m/s)², `s` the mean of
    /// their predicted variances, (m/s)².
    pub fn observe(&mut self, cfg: &InnovationMatchingConfig, t_us: u64, nu2: f64, s: f64) {
        if !(nu2.is_finite() && s.is_finite() && s > 0.0) || cfg.time_constant_s <= 0.0 {
            return;
        }
        let dt = self
            .last_us
            .map(|l| t_us.saturating_sub(l) as f64 * 1e-6)
            .filter(|&d| d > 0.0);
        self.last_us = Some(t_us);
        let Some(dt) = dt else {
            return;
        };
        let nu2 = nu2.min(cfg.gate_fraction_cap * s);
        self.means = Some(match self.means {
            Some(m) => {
                let a = 1.0 - (-dt / cfg.time_constant_s).exp();
                Means {
                    nu2: m.nu2 + a * (nu2 - m.nu2),
                    s: m.s + a * (s - m.s),
                    dt_s: m.dt_s + a * (dt - m.dt_s),
                }
            }
            None => Means {
                nu2: s,
                s,
                dt_s: dt,
            },
        });
    }

    /// Forgets the history (after a reset of the state).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// The white velocity process noise to add, (m/s²)²/Hz (= m²/s³): while
    /// the mean innovation square exceeds `threshold` × the mean predicted
    /// variance, the excess spread over the interval between measurements
    /// (what the prior covariance lacked), capped at `max_accel_noise_density`².
    /// Without measurements (an outage) it fades with the time constant
    /// from the last one, at `now_us`: nothing tells how long the shaking
    /// lasts.
    pub fn added_velocity_noise(&self, cfg: &InnovationMatchingConfig, now_us: u64) -> f64 {
        match (self.means, self.last_us) {
            (Some(m), Some(last)) if cfg.time_constant_s > 0.0 && m.nu2 > cfg.threshold * m.s => {
                let since_s = now_us.saturating_sub(last) as f64 * 1e-6;
                let fade = (-(since_s - m.dt_s).max(0.0) / cfg.time_constant_s).exp();
                ((m.nu2 - m.s) / m.dt_s).min(cfg.max_accel_noise_density.powi(2)) * fade
            }
            _ => 0.0,
        }
    }

    /// The running ratio of the innovation square to its predicted variance
    /// (1 when the filter is consistent).
    pub fn ratio(&self) -> Option<f64> {
        self.means.map(|m| m.nu2 / m.s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;

    fn cfg() -> InnovationMatchingConfig {
        InnovationMatchingConfig::default()
    }

    /// Mean of two squared N(0, k·S) draws, as the horizontal velocity
    /// innovation gives.
    fn draw(k: f64, s: f64, rng: &mut rand::rngs::StdRng) -> f64 {
        let a: f64 = rng.sample(StandardNormal);
        let b: f64 = rng.sample(StandardNormal);
        k * s * (a * a + b * b) / 2.0
    }

    /// Consistent innovations (ν² ~ S·χ²) add no noise (nearly ever);
    /// innovations 9× their predicted variance add about (9 − 1)·S/Δt; once
    /// consistent again, nothing.
    #[test]
    fn the_added_noise_matches_the_excess_and_returns_to_zero() {
        let c = cfg();
        let mut m = InnovationMatching::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (s, dt_us) = (0.05f64.powi(2), 250_000u64);
        let mut t = 0u64;
        let mut raised = 0;
        for _ in 0..4 * 600 {
            t += dt_us;
            m.observe(&c, t, draw(1.0, s, &mut rng), s);
            if m.added_velocity_noise(&c, t) > 0.0 {
                raised += 1;
            }
        }
        // 10 min of consistent innovations: below 2 % of the epochs.
        assert!(raised < 48, "raised at {raised} of 2400 epochs");
        for _ in 0..4 * 20 {
            t += dt_us;
            m.observe(&c, t, draw(9.0, s, &mut rng), s);
        }
        let q = m.added_velocity_noise(&c, t);
        assert!(
            m.added_velocity_noise(&c, t + 10_000_000) < 0.02 * q,
            "fades in an outage"
        );
        let expect = 8.0 * s / 0.25;
        assert!(
            (0.5 * expect..1.6 * expect).contains(&q),
            "added {q:.3e}, expected about {expect:.3e}"
        );
        for _ in 0..4 * 20 {
            t += dt_us;
            m.observe(&c, t, draw(1.0, s, &mut rng), s);
        }
        assert_eq!(m.added_velocity_noise(&c, t), 0.0);
    }

    /// Off (time constant 0) adds nothing, whatever the innovations.
    #[test]
    fn off_adds_nothing() {
        let c = InnovationMatchingConfig {
            time_constant_s: 0.0,
            ..cfg()
        };
        let mut m = InnovationMatching::default();
        for k in 0..100u64 {
            m.observe(&c, k * 250_000, 1.0, 0.01);
        }
        assert_eq!(m.added_velocity_noise(&c, 25_000_000), 0.0);
    }
}
