//! Testing-maneuver advice (`[maneuvers] mode = "advise"`, `--maneuvers
//! advise`): every `interval_s` the observability monitor's weak states
//! are checked and, when there are any, the planner
//! ([`mavins_core::estimator::planning::choose`]) ranks the manoeuvre
//! library's candidates from the current state
//! ([`mavins_core::maneuver::catalogue`]: the trajectories the simulator
//! flies) inside the operator's `[maneuvers.limits]` by what they would
//! teach; a candidate better than carrying on is advised by STATUSTEXT
//! (`INS: try …`) and the `MNV_GAIN` NAMED_VALUE_FLOAT (nats/s). Advice
//! commands nothing; the `fly` mode ([`crate::fly`]) flies the chosen one.
//!
//! Predicted at 100 Hz IMU (covariance analysis needs no more) with the
//! latest GPS solution's accuracies.

use mavins_core::estimator::planning::{choose, flagged_states, start_state, GpsGeometry};
use mavins_core::estimator::{Estimator, Phase};
use mavins_core::maneuver::{
    calibration_flight, catalogue, Candidate, CatalogueParams, EnvelopeLimits, VehicleKind,
    CALIBRATION_SEQUENCE_VERSION,
};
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
    /// Fly the recommended maneuvers through GUIDED / OFFBOARD setpoints —
    /// only with `[maneuvers.fly] enabled = true` as well, and inside its
    /// safety checks (docs/SAFETY.md).
    Fly,
}

/// `[maneuvers.limits]`: what a manoeuvre may ask, relative to where it
/// starts (the operator's envelope; degrees here, radians inside).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// Longest manoeuvre, s.
    pub max_duration_s: f64,
    /// Highest horizontal ground speed, m/s.
    pub max_speed_mps: f64,
    /// Largest bank / lean, degrees.
    pub max_tilt_deg: f64,
    /// Largest horizontal distance from where it starts, m.
    pub max_radius_m: f64,
    /// Largest climb above where it starts, m.
    pub max_climb_m: f64,
    /// Largest descent below where it starts, m.
    pub max_descent_m: f64,
    /// Largest horizontal deviation from the mission, m: from the mission
    /// line (the course it starts on) for a manoeuvre that ends back on
    /// that course, else from where flying straight on would have been.
    pub max_deviation_m: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        let d = EnvelopeLimits::default();
        Self {
            max_duration_s: d.max_duration_s,
            max_speed_mps: d.max_speed_mps,
            max_tilt_deg: d.max_tilt_rad.to_degrees(),
            max_radius_m: d.max_radius_m,
            max_climb_m: d.max_climb_m,
            max_descent_m: d.max_descent_m,
            max_deviation_m: d.max_deviation_m,
        }
    }
}

impl LimitsConfig {
    /// The planner's limits.
    pub fn envelope(&self) -> EnvelopeLimits {
        EnvelopeLimits {
            max_duration_s: self.max_duration_s,
            max_speed_mps: self.max_speed_mps,
            max_tilt_rad: self.max_tilt_deg.to_radians(),
            max_radius_m: self.max_radius_m,
            max_climb_m: self.max_climb_m,
            max_descent_m: self.max_descent_m,
            max_deviation_m: self.max_deviation_m,
        }
    }

    /// Every limit as `(field, value)`, for validation.
    pub fn fields(&self) -> [(&'static str, f64); 7] {
        [
            ("maneuvers.limits.max_duration_s", self.max_duration_s),
            ("maneuvers.limits.max_speed_mps", self.max_speed_mps),
            ("maneuvers.limits.max_tilt_deg", self.max_tilt_deg),
            ("maneuvers.limits.max_radius_m", self.max_radius_m),
            ("maneuvers.limits.max_climb_m", self.max_climb_m),
            ("maneuvers.limits.max_descent_m", self.max_descent_m),
            ("maneuvers.limits.max_deviation_m", self.max_deviation_m),
        ]
    }
}

/// `[maneuvers]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ManeuverConfig {
    /// Off, advise or fly.
    pub mode: ManeuverMode,
    /// How often the advice is reconsidered, s.
    pub interval_s: f64,
    /// A state is weak when its posterior/prior variance ratio over the
    /// observability window is above this (1: nothing learnt).
    pub flag_ratio: f64,
    /// `[maneuvers.catalogue]`: the amplitudes the candidates are flown at.
    pub catalogue: CatalogueParams,
    /// `[maneuvers.limits]`: the operator's envelope.
    pub limits: LimitsConfig,
    /// `[maneuvers.fly]`: flying them (docs/SAFETY.md).
    pub fly: crate::fly::FlyConfig,
    /// Offer the documented calibration flight (docs/CALIBRATION.md) once,
    /// before anything the planner picks: advised once in `advise`; in
    /// `fly` offered to the executor until it is engaged, under the same
    /// checks as any manoeuvre — raise `[maneuvers.limits]` and the fence
    /// to fit it (fixed-wing 165 s at 20 m/s and banked up to 44°, so also
    /// `max_tilt_deg` 45; multirotor 179 s, leant up to 29°).
    pub calibration_flight: bool,
}

impl Default for ManeuverConfig {
    fn default() -> Self {
        Self {
            mode: ManeuverMode::Off,
            interval_s: 10.0,
            flag_ratio: 0.5,
            catalogue: CatalogueParams::default(),
            limits: LimitsConfig::default(),
            fly: crate::fly::FlyConfig::default(),
            calibration_flight: false,
        }
    }
}

/// Name of the calibration flight's candidate.
pub const CALIBRATION_FLIGHT_NAME: &str = "calibration flight";

/// One piece of advice.
#[derive(Debug, Clone, PartialEq)]
pub struct Advice {
    /// STATUSTEXT text (≤ 50 bytes).
    pub text: String,
    /// The full explanation (logged).
    pub explanation: String,
    /// Information gained on the weak states, nats/s.
    pub gain_per_s: f64,
    /// The chosen manoeuvre (its trajectory starts at the estimator's
    /// output the advice was computed from).
    pub candidate: Candidate,
}

/// Decides when to advise what.
#[derive(Debug, Clone)]
pub struct Advisor {
    cfg: ManeuverConfig,
    /// The calibration flight is still to be offered.
    calibration_pending: bool,
    last_us: Option<u64>,
    imu_rate_hz: f64,
    gps: GpsGeometry,
    /// How the autopilot is steered, once known: in fly mode only what it
    /// can fly is chosen ([`crate::fly::steerable`]).
    steering: Option<mavins_link::command::Steering>,
    /// Candidates the executor refused as not steerable for a reason the
    /// advisor cannot see (ArduPlane's airspeed, its limits, its sensor),
    /// by name, and until when they are not chosen, µs.
    avoided: Vec<(String, u64)>,
}

/// How long a candidate the executor refused as not steerable is not
/// chosen again, s.
pub const AVOID_REFUSED_S: f64 = 60.0;

impl Advisor {
    /// An advisor with `cfg`, predicting at `imu_rate_hz` with `gps`.
    pub fn new(cfg: ManeuverConfig, imu_rate_hz: f64, gps: GpsGeometry) -> Self {
        Self {
            cfg,
            calibration_pending: cfg.calibration_flight,
            last_us: None,
            imu_rate_hz,
            gps,
            steering: None,
            avoided: Vec::new(),
        }
    }

    /// The executor refused `name` at `now_us` as not steerable (a reason
    /// of the vehicle's state: ArduPlane's airspeed or its sensor): it is
    /// not chosen for [`AVOID_REFUSED_S`], so the others are flown
    /// meanwhile instead of the same refusal at every interval.
    pub fn avoid(&mut self, name: &str, now_us: u64) {
        let until = now_us + (AVOID_REFUSED_S * 1e6) as u64;
        self.avoided.retain(|(n, _)| n != name);
        self.avoided.push((name.to_string(), until));
    }

    /// True while `name` is avoided at `now_us`.
    fn avoided(&self, name: &str, now_us: u64) -> bool {
        self.avoided
            .iter()
            .any(|(n, until)| n == name && now_us < *until)
    }

    /// The autopilot is steered as `steering` (fly mode: candidates it
    /// cannot fly are not chosen; the calibration flight is offered once
    /// and refused with its reason).
    pub fn set_steering(&mut self, steering: mavins_link::command::Steering) {
        self.steering = Some(steering);
    }

    /// True when `c` can be flown by the autopilot (always outside fly mode).
    fn flyable(&self, c: &Candidate) -> bool {
        match (self.cfg.mode, self.steering) {
            (ManeuverMode::Fly, Some(s)) => crate::fly::steerable(s, &self.cfg.fly, c).is_ok(),
            _ => true,
        }
    }

    /// The executor engaged the calibration flight: it is not offered again.
    pub fn calibration_started(&mut self) {
        self.calibration_pending = false;
    }

    /// The documented calibration flight from the estimator's state, with
    /// what keeps it outside the operator's limits, if anything.
    fn calibration_advice(&mut self, est: &Estimator, vehicle: VehicleKind) -> Option<Advice> {
        let start = start_state(est)?;
        let c = Candidate::build(
            CALIBRATION_FLIGHT_NAME,
            vehicle,
            start,
            calibration_flight(vehicle),
        )?;
        let outside = c
            .envelope
            .exceeds(&self.cfg.limits.envelope())
            .map(|why| format!("; outside [maneuvers.limits]: {why} — raise them to fly it"))
            .unwrap_or_default();
        let explanation = format!(
            "documented calibration flight (sequence version {CALIBRATION_SEQUENCE_VERSION}, {:.0} s, {vehicle:?}) for every modelled sensor error, docs/CALIBRATION.md{outside}",
            c.duration_s
        );
        if self.cfg.mode == ManeuverMode::Advise || !self.flyable(&c) {
            // Advised once; or, not flyable by this autopilot, offered once
            // so that its refusal says why.
            self.calibration_pending = false;
        }
        let mut text = format!("INS: calibration flight {:.0}s", c.duration_s);
        text.truncate(50);
        Some(Advice {
            text,
            explanation,
            gain_per_s: 0.0,
            candidate: c,
        })
    }

    /// The GPS the predictions assume (the latest solution's accuracies).
    pub fn set_gps(&mut self, gps: GpsGeometry) {
        self.gps = gps;
    }

    /// Called periodically with our time: advice when it is due, there are
    /// weak states and a candidate for a `vehicle` inside the limits teaches
    /// them more per second than carrying on.
    pub fn tick(&mut self, now_us: u64, est: &Estimator, vehicle: VehicleKind) -> Option<Advice> {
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
        if self.calibration_pending {
            return self.calibration_advice(est, vehicle);
        }
        let flagged = flagged_states(est, self.cfg.flag_ratio);
        if flagged.is_empty() {
            return None;
        }
        let start = start_state(est)?;
        // The first candidate is the reference (carrying on); the others
        // only if the autopilot can fly them.
        let cands: Vec<Candidate> = catalogue(vehicle, start, &self.cfg.catalogue)
            .into_iter()
            .enumerate()
            .filter(|(i, c)| *i == 0 || (self.flyable(c) && !self.avoided(&c.name, now_us)))
            .map(|(_, c)| c)
            .collect();
        let limits = self.cfg.limits.envelope();
        let choice = choose(est, &cands, &flagged, &limits, self.imu_rate_hz, self.gps).ok()?;
        if choice.index == 0 {
            return None;
        }
        let c = cands.into_iter().nth(choice.index)?;
        let gain_per_s = choice.gain_nats[choice.index] / c.duration_s;
        let mut text = format!("INS: try {} {:.0}s", c.name, c.duration_s);
        text.truncate(50);
        Some(Advice {
            text,
            explanation: choice.explanation,
            gain_per_s,
            candidate: c,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_core::estimator::EstimatorConfig;
    use mavins_core::geodesy::{Geodetic, LocalNed};
    use mavins_core::kinematics::TruthModel;
    use mavins_core::maneuver::{Segment, StartState, Trajectory, YawMode};
    use mavins_core::sample::{GpsFixType, GpsSample};
    use mavins_core::strapdown::NavState;
    use nalgebra::Vector3;

    /// An estimator after `secs` of straight flight east at 12 m/s with a
    /// perfect IMU and GPS, started with a 3° heading 1σ.
    fn straight_estimator(secs: u64) -> Estimator {
        let start = StartState {
            pos_m: Vector3::zeros(),
            vel_mps: Vector3::new(0.0, 12.0, 0.0),
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        let straight = [Segment::Straight {
            duration_s: Some(secs as f64 + 10.0),
            distance_m: None,
        }];
        let traj = Trajectory::build(
            VehicleKind::Fixedwing,
            YawMode::Course,
            start,
            &straight,
            0.5,
        )
        .expect("flyable");
        let truth = TruthModel::new(traj, Geodetic::from_degrees(47.0, 8.0, 400.0), true);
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
    /// WHEN advice is on THEN a manoeuvre that teaches the heading is
    /// advised, in ≤ 50 bytes, once per interval, inside the limits; WHEN it
    /// is off THEN nothing; WHEN the limits leave only carrying on THEN
    /// nothing.
    #[test]
    fn a_turn_is_advised_after_straight_flight_once_per_interval() {
        let est = straight_estimator(60);
        let cfg = ManeuverConfig {
            mode: ManeuverMode::Advise,
            ..ManeuverConfig::default()
        };
        let mut adv = Advisor::new(cfg, ADVICE_IMU_RATE_HZ, GpsGeometry::default());
        let fw = VehicleKind::Fixedwing;
        let a = adv.tick(60_000_000, &est, fw).expect("advice");
        println!("{} — {}", a.text, a.explanation);
        assert!(a.text.starts_with("INS: try "), "{a:?}");
        assert!(a.text.len() <= 50);
        assert!(a.explanation.contains("heading"), "{a:?}");
        assert!(a.gain_per_s > 0.0);
        assert!(a
            .candidate
            .envelope
            .exceeds(&cfg.limits.envelope())
            .is_none());
        assert!(adv.tick(65_000_000, &est, fw).is_none(), "not due yet");
        // Nothing may leave the straight line by a metre, nor its height by
        // half a metre, nor speed up along it (12 m/s): carrying on is all
        // there is.
        let boxed = ManeuverConfig {
            limits: LimitsConfig {
                max_deviation_m: 1.0,
                max_speed_mps: 12.5,
                max_climb_m: 0.5,
                max_descent_m: 0.5,
                ..LimitsConfig::default()
            },
            ..cfg
        };
        let mut none = Advisor::new(boxed, ADVICE_IMU_RATE_HZ, GpsGeometry::default());
        assert!(none.tick(60_000_000, &est, fw).is_none());
        let mut off = Advisor::new(
            ManeuverConfig::default(),
            ADVICE_IMU_RATE_HZ,
            GpsGeometry::default(),
        );
        assert!(off.tick(60_000_000, &est, fw).is_none());
        // Before the filter runs: nothing.
        let idle = Estimator::new(EstimatorConfig::default());
        assert!(adv.tick(90_000_000, &idle, fw).is_none());
    }

    /// GIVEN `calibration_flight = true` and a navigating estimator
    /// WHEN advice is due
    /// THEN the documented sequence comes first, naming what keeps it
    /// outside the default limits; `advise` says it once, `fly` offers it
    /// until the executor engages it; then the planner's advice follows.
    #[test]
    fn the_calibration_flight_is_offered_first() {
        use mavins_core::maneuver::calibration_flight;
        let est = straight_estimator(60);
        let fw = VehicleKind::Fixedwing;
        let cfg = ManeuverConfig {
            mode: ManeuverMode::Advise,
            calibration_flight: true,
            ..ManeuverConfig::default()
        };
        let mut adv = Advisor::new(cfg, ADVICE_IMU_RATE_HZ, GpsGeometry::default());
        let a = adv.tick(60_000_000, &est, fw).expect("advice");
        println!("{} — {}", a.text, a.explanation);
        assert_eq!(a.candidate.name, CALIBRATION_FLIGHT_NAME);
        assert_eq!(a.candidate.maneuver, calibration_flight(fw));
        assert!(a.text.len() <= 50 && a.text.starts_with("INS: calibration flight"));
        assert!(
            a.explanation.contains("outside [maneuvers.limits]: lasts"),
            "{}",
            a.explanation
        );
        let b = adv
            .tick(70_000_000, &est, fw)
            .expect("the planner's advice");
        assert_ne!(b.candidate.name, CALIBRATION_FLIGHT_NAME, "advised once");
        let raised = LimitsConfig {
            max_duration_s: 300.0,
            max_tilt_deg: 45.0,
            max_radius_m: 2500.0,
            max_deviation_m: 2500.0,
            ..LimitsConfig::default()
        };
        let mut fly = Advisor::new(
            ManeuverConfig {
                mode: ManeuverMode::Fly,
                limits: raised,
                ..cfg
            },
            ADVICE_IMU_RATE_HZ,
            GpsGeometry::default(),
        );
        for t in [60_000_000, 70_000_000] {
            let a = fly.tick(t, &est, fw).expect("advice");
            assert_eq!(a.candidate.name, CALIBRATION_FLIGHT_NAME, "until engaged");
            assert!(!a.explanation.contains("outside"), "{}", a.explanation);
        }
        fly.calibration_started();
        let c = fly
            .tick(80_000_000, &est, fw)
            .expect("the planner's advice");
        assert_ne!(c.candidate.name, CALIBRATION_FLIGHT_NAME);
    }

    /// GIVEN fly mode and the planner's first choice WHEN the executor
    /// refuses it as not steerable (`avoid`) THEN the next advice is
    /// another candidate, and the refused one may be chosen again once
    /// [`AVOID_REFUSED_S`] has passed.
    #[test]
    fn a_candidate_the_executor_refused_is_avoided_for_a_while() {
        let est = straight_estimator(60);
        let fw = VehicleKind::Fixedwing;
        let cfg = ManeuverConfig {
            mode: ManeuverMode::Fly,
            interval_s: 5.0,
            ..ManeuverConfig::default()
        };
        let mut adv = Advisor::new(cfg, ADVICE_IMU_RATE_HZ, GpsGeometry::default());
        let t0 = 60_000_000;
        let first = adv.tick(t0, &est, fw).expect("advice").candidate.name;
        adv.avoid(&first, t0);
        let other = adv.tick(t0 + 5_000_000, &est, fw).expect("advice");
        println!("{first} refused; then {}", other.candidate.name);
        assert_ne!(other.candidate.name, first);
        let later = t0 + (AVOID_REFUSED_S * 1e6) as u64;
        let again = adv.tick(later, &est, fw).expect("advice");
        assert_eq!(again.candidate.name, first, "no longer avoided");
    }
}
