//! Testing-maneuver advice (`[maneuvers] mode = "advise"`, `--maneuvers
//! advise`): every `interval_s` the observability monitor's weak states
//! are checked and, when there are any, the planner
//! ([`mavins_core::estimator::planning::choose`]) ranks a few candidates from
//! the current state by what they would teach; a candidate better than
//! carrying on is advised by STATUSTEXT (`INS: try …`) and the
//! `MNV_GAIN` NAMED_VALUE_FLOAT (nats/s). Nothing is ever commanded: the
//! `fly` mode of issue 6 is not built.
//!
//! Candidates: moving (> 1 m/s) — straight on, level turns left and right at
//! `turn_rate_radps`; hovering — hold, yaw turns on the spot at
//! `yaw_rate_radps`. Predicted at 100 Hz IMU (covariance analysis needs no
//! more) with the latest GPS solution's accuracies.

use mavins_core::estimator::planning::{choose, flagged_states, Candidate, GpsGeometry, Maneuver};
use mavins_core::estimator::{Estimator, Phase};
use serde::{Deserialize, Serialize};

/// IMU rate the predictions run at, Hz.
pub const ADVICE_IMU_RATE_HZ: f64 = 100.0;

/// What to do with testing maneuvers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ManeuverMode {
    /// Nothing (default).
    #[default]
    Off,
    /// Recommend maneuvers to the pilot / GCS (STATUSTEXT, NAMED_VALUE_FLOAT).
    Advise,
}

/// `[maneuvers]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ManeuverConfig {
    /// Off or advise.
    pub mode: ManeuverMode,
    /// How often the advice is reconsidered, s.
    pub interval_s: f64,
    /// A state is weak when its posterior/prior variance ratio over the
    /// observability window is above this (1: nothing learnt).
    pub flag_ratio: f64,
    /// Length of each candidate, s.
    pub duration_s: f64,
    /// Turn rate of the level-turn candidates, rad/s.
    pub turn_rate_radps: f64,
    /// Yaw rate of the yaw-on-the-spot candidates, rad/s.
    pub yaw_rate_radps: f64,
}

impl Default for ManeuverConfig {
    fn default() -> Self {
        Self {
            mode: ManeuverMode::Off,
            interval_s: 10.0,
            flag_ratio: 0.5,
            duration_s: 20.0,
            turn_rate_radps: 0.15,
            yaw_rate_radps: 0.4,
        }
    }
}

/// One piece of advice.
#[derive(Debug, Clone, PartialEq)]
pub struct Advice {
    /// STATUSTEXT text (≤ 50 bytes).
    pub text: String,
    /// The full explanation (logged).
    pub explanation: String,
    /// Information gained on the weak states, nats/s.
    pub gain_per_s: f64,
}

/// Decides when to advise what.
#[derive(Debug, Clone)]
pub struct Advisor {
    cfg: ManeuverConfig,
    last_us: Option<u64>,
    imu_rate_hz: f64,
    gps: GpsGeometry,
}

impl Advisor {
    /// An advisor with `cfg`, predicting at `imu_rate_hz` with `gps`.
    pub fn new(cfg: ManeuverConfig, imu_rate_hz: f64, gps: GpsGeometry) -> Self {
        Self {
            cfg,
            last_us: None,
            imu_rate_hz,
            gps,
        }
    }

    /// The GPS the predictions assume (the latest solution's accuracies).
    pub fn set_gps(&mut self, gps: GpsGeometry) {
        self.gps = gps;
    }

    /// Called periodically with our time: advice when it is due, there are
    /// weak states and a candidate teaches them more per second than
    /// carrying on.
    pub fn tick(&mut self, now_us: u64, est: &Estimator) -> Option<Advice> {
        if self.cfg.mode == ManeuverMode::Off || est.phase() != Phase::Running {
            return None;
        }
        let due = self
            .last_us
            .is_none_or(|t| now_us.saturating_sub(t) as f64 * 1e-6 >= self.cfg.interval_s);
        if !due {
            return None;
        }
        self.last_us = Some(now_us);
        let flagged = flagged_states(est, self.cfg.flag_ratio);
        if flagged.is_empty() {
            return None;
        }
        let mut copy = est.clone();
        let out = copy.output()?;
        let speed = out.vel_ned_mps.xy().norm();
        let (d, w, y) = (
            self.cfg.duration_s,
            self.cfg.turn_rate_radps,
            self.cfg.yaw_rate_radps,
        );
        let mut cands = Vec::new();
        let carry_on = |name: &str| Candidate {
            name: name.into(),
            maneuver: Maneuver::Straight {
                vel0_ned_mps: out.vel_ned_mps,
                q0_nb: out.q_nb,
            },
            duration_s: d,
            deviation_m: 0.0,
        };
        cands.push(carry_on(if speed > 1.0 { "straight on" } else { "hold" }));
        if speed > 1.0 {
            for (name, rate) in [("right turn", w), ("left turn", -w)] {
                cands.push(Candidate {
                    name: format!("{name} {:.0} deg/s", rate.abs().to_degrees()),
                    maneuver: Maneuver::LevelTurn {
                        vel0_ned_mps: out.vel_ned_mps,
                        q0_nb: out.q_nb,
                        rate_radps: rate,
                    },
                    duration_s: d,
                    deviation_m: 2.0 * speed / w,
                });
            }
        }
        if speed <= 1.0 {
            for (name, rate) in [("yaw right", y), ("yaw left", -y)] {
                cands.push(Candidate {
                    name: format!("{name} {:.0} deg/s", rate.abs().to_degrees()),
                    maneuver: Maneuver::YawOnSpot {
                        q0_nb: out.q_nb,
                        rate_radps: rate,
                    },
                    duration_s: d,
                    deviation_m: 0.0,
                });
            }
        }
        let choice = choose(est, &cands, &flagged, self.imu_rate_hz, self.gps).ok()?;
        if choice.index == 0 {
            return None;
        }
        let c = &cands[choice.index];
        let gain_per_s = choice.gain_nats[choice.index] / c.duration_s;
        let mut text = format!("INS: try {} {:.0}s", c.name, c.duration_s);
        text.truncate(50);
        Some(Advice {
            text,
            explanation: choice.explanation,
            gain_per_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_core::attitude::quat_from_euler;
    use mavins_core::estimator::EstimatorConfig;
    use mavins_core::geodesy::{Geodetic, LocalNed};
    use mavins_core::kinematics::TruthModel;
    use mavins_core::sample::{GpsFixType, GpsSample};
    use mavins_core::strapdown::NavState;
    use nalgebra::Vector3;

    /// An estimator after `secs` of straight flight east at 12 m/s with a
    /// perfect IMU and GPS, started with a 3° heading 1σ.
    fn straight_estimator(secs: u64) -> Estimator {
        let truth = TruthModel::new(
            Maneuver::Straight {
                vel0_ned_mps: Vector3::new(0.0, 12.0, 0.0),
                q0_nb: quat_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            },
            Geodetic::from_degrees(47.0, 8.0, 400.0),
            true,
        );
        let frame = LocalNed::new(truth.at(0.0).position);
        let mut est = Estimator::new(EstimatorConfig::default());
        let t0 = truth.at(0.0);
        est.initialise(
            NavState {
                t_us: 0,
                position: t0.position,
                vel_ned_mps: t0.vel_ned_mps,
                q_nb: t0.q_nb,
            },
            Vector3::new(1.0, 1.0, 3.0).map(f64::to_radians),
            0.2,
            1.0,
        );
        for k in 1..=(secs * 200) {
            let t = k * 5_000;
            let _ = est.push_imu(&truth.imu_sample(t));
            if t % 200_000 == 0 {
                let tp = truth.at((t - 100_000) as f64 * 1e-6);
                let _ = est.push_gps(&GpsSample {
                    t_us: t,
                    position: frame.ned_to_geodetic(&frame.geodetic_to_ned(&tp.position)),
                    vel_ned_mps: tp.vel_ned_mps,
                    vel_down_valid: true,
                    h_acc_m: 0.5,
                    v_acc_m: 0.8,
                    s_acc_mps: 0.1,
                    fix_type: GpsFixType::Fix3d,
                    num_sats: 12,
                });
            }
        }
        est
    }

    /// GIVEN a minute of straight flight (heading unobservable, flagged)
    /// WHEN advice is on THEN a turn is advised, in ≤ 50 bytes, once per
    /// interval; WHEN it is off THEN nothing.
    #[test]
    fn a_turn_is_advised_after_straight_flight_once_per_interval() {
        let est = straight_estimator(60);
        let cfg = ManeuverConfig {
            mode: ManeuverMode::Advise,
            ..ManeuverConfig::default()
        };
        let mut adv = Advisor::new(cfg, ADVICE_IMU_RATE_HZ, GpsGeometry::default());
        let a = adv.tick(60_000_000, &est).expect("advice");
        println!("{} — {}", a.text, a.explanation);
        assert!(
            a.text.starts_with("INS: try ") && a.text.contains("turn"),
            "{a:?}"
        );
        assert!(a.text.len() <= 50);
        assert!(a.explanation.contains("heading"), "{a:?}");
        assert!(a.gain_per_s > 0.0);
        assert!(adv.tick(65_000_000, &est).is_none(), "not due yet");
        let mut off = Advisor::new(
            ManeuverConfig::default(),
            ADVICE_IMU_RATE_HZ,
            GpsGeometry::default(),
        );
        assert!(off.tick(60_000_000, &est).is_none());
        // Before the filter runs: nothing.
        let idle = Estimator::new(EstimatorConfig::default());
        assert!(adv.tick(90_000_000, &idle).is_none());
    }
}
