//! The planner in the loop of an evaluation run: every `interval_s` while
//! nothing is being flown, the observability monitor's weak states are
//! checked and the planner (`mavins_core::estimator::planning::choose`)
//! picks a manoeuvre from the library's catalogue built from the
//! *estimator's* state; the simulator inserts it into the truth
//! (`Simulation::insert_maneuver`) — the same segments, so the same
//! trajectory the planner predicted along. Each planned manoeuvre records
//! its predicted and, once flown, its achieved information gain on the
//! flagged states, so the prediction can be checked against what the filter
//! really learnt.

use mavins_core::estimator::planning::{choose, flagged_states, start_state, GpsGeometry};
use mavins_core::estimator::{Estimator, Phase};
use mavins_core::maneuver::{catalogue, CatalogueParams, EnvelopeLimits, VehicleKind};
use mavins_core::sample::GpsSample;

use crate::Simulation;

/// IMU rate of the predictions, Hz (as onboard's advisor).
const PREDICTION_IMU_HZ: f64 = 100.0;

/// How the planner is run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planning {
    /// First decision, s.
    pub from_s: f64,
    /// No manoeuvre starts after this, s.
    pub until_s: f64,
    /// Time between decisions while nothing is flown, s.
    pub interval_s: f64,
    /// Weak-state threshold of the monitor's variance ratio.
    pub flag_ratio: f64,
    /// The catalogue's amplitudes.
    pub catalogue: CatalogueParams,
    /// The operator's envelope.
    pub limits: EnvelopeLimits,
    /// The vehicle.
    pub vehicle: VehicleKind,
    /// The GPS rate the predictions assume, Hz (the accuracies are the
    /// latest fix's, as onboard's advisor takes them).
    pub gps_rate_hz: f64,
}

/// One planned manoeuvre.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedManeuver {
    /// Candidate name.
    pub name: String,
    /// Decision time, s.
    pub planned_at_s: f64,
    /// Insertion time in the truth, s.
    pub start_s: f64,
    /// End of the manoeuvre (and its settling), s.
    pub end_s: f64,
    /// The flagged states.
    pub flagged: Vec<usize>,
    /// Predicted information gain on them, nats.
    pub predicted_gain_nats: f64,
    /// Achieved gain from the decision to the end, nats (NaN until flown).
    pub achieved_gain_nats: f64,
    /// The one-line explanation.
    pub explanation: String,
    /// Covariance diagonal at the decision (for the achieved gain).
    p_before: Vec<f64>,
}

/// The planner's state over one run.
#[derive(Debug, Clone)]
pub struct LoopPlanner {
    cfg: Planning,
    next_us: u64,
    busy_until_us: u64,
    /// What was planned, in order.
    pub flown: Vec<PlannedManeuver>,
}

impl LoopPlanner {
    /// A planner with `cfg`.
    pub fn new(cfg: Planning) -> Self {
        Self {
            cfg,
            next_us: (cfg.from_s * 1e6) as u64,
            busy_until_us: 0,
            flown: Vec::new(),
        }
    }

    /// Called after each GPS fix `gps` given to the estimator at simulation
    /// time `t_us`.
    pub fn step(&mut self, t_us: u64, est: &Estimator, sim: &mut Simulation, gps: &GpsSample) {
        if let Some(last) = self.flown.last_mut() {
            if last.achieved_gain_nats.is_nan() && t_us >= self.busy_until_us {
                if let Some(p) = est.covariance() {
                    last.achieved_gain_nats = last
                        .flagged
                        .iter()
                        .zip(&last.p_before)
                        .map(|(&i, &b)| 0.5 * (b / p[(i, i)]).ln())
                        .sum();
                }
            }
        }
        let until_us = (self.cfg.until_s * 1e6) as u64;
        if t_us < self.next_us || t_us < self.busy_until_us || t_us > until_us {
            return;
        }
        self.next_us = t_us + (self.cfg.interval_s * 1e6) as u64;
        if est.phase() != Phase::Running {
            return;
        }
        let flagged = flagged_states(est, self.cfg.flag_ratio);
        let (Some(start), Some(p)) = (start_state(est), est.covariance()) else {
            return;
        };
        if flagged.is_empty() {
            return;
        }
        let cands = catalogue(self.cfg.vehicle, start, &self.cfg.catalogue);
        let Ok(choice) = choose(
            est,
            &cands,
            &flagged,
            &self.cfg.limits,
            PREDICTION_IMU_HZ,
            GpsGeometry {
                rate_hz: self.cfg.gps_rate_hz,
                h_acc_m: gps.h_acc_m,
                v_acc_m: gps.v_acc_m,
                s_acc_mps: gps.s_acc_mps,
            },
        ) else {
            return;
        };
        if choice.index == 0 {
            return;
        }
        let c = &cands[choice.index];
        let Ok(t_ins_us) = sim.insert_maneuver(t_us, &c.segments) else {
            return;
        };
        let end_us = t_ins_us + (c.duration_s * 1e6) as u64;
        self.busy_until_us = end_us;
        self.flown.push(PlannedManeuver {
            name: c.name.clone(),
            planned_at_s: t_us as f64 * 1e-6,
            start_s: t_ins_us as f64 * 1e-6,
            end_s: end_us as f64 * 1e-6,
            p_before: flagged.iter().map(|&i| p[(i, i)]).collect(),
            flagged,
            predicted_gain_nats: choice.gain_nats[choice.index],
            achieved_gain_nats: f64::NAN,
            explanation: choice.explanation,
        });
    }
}
