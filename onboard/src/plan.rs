//! `mavins-onboard plan FILE.mcap`: the testing-manoeuvre planner run
//! offline on a recording. The estimator is rerun over the recorded frames
//! exactly as `replay` does (the recording's own configuration), and every
//! `interval_s` of recorded time the advisor ([`crate::advice`]) is asked
//! what it would have advised there — the weak states, the chosen
//! manoeuvre and its one-line explanation — as if `--maneuvers advise` had
//! been on. Nothing is sent anywhere.

use std::path::Path;

use mavins_core::estimator::planning::{flagged_states, state_name, GpsGeometry};
use mavins_core::estimator::Phase;
use mavins_core::maneuver::VehicleKind;
use serde::Serialize;

use crate::advice::{Advisor, ManeuverConfig, ManeuverMode, ADVICE_IMU_RATE_HZ};
use crate::pipeline::Pipeline;
use crate::replay::{walk, Item, ReplayError};

/// One decision of the offline planner.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanDecision {
    /// Recorded time, s since the recording started.
    pub t_s: f64,
    /// The weak states the monitor flagged.
    pub weak_states: Vec<String>,
    /// The STATUSTEXT that would have been sent.
    pub text: String,
    /// The planner's explanation.
    pub explanation: String,
    /// Information gained on the weak states, nats/s.
    pub gain_nats_per_s: f64,
    /// The manoeuvre's envelope.
    pub envelope: mavins_core::maneuver::Envelope,
}

/// What `plan` found.
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    /// The recording.
    pub file: String,
    /// Recorded span, s.
    pub span_s: f64,
    /// Time navigated, s.
    pub navigating_s: f64,
    /// The vehicle kind the catalogue was built for.
    pub vehicle: String,
    /// Every advice, in order.
    pub decisions: Vec<PlanDecision>,
    /// The weak states at the end of the recording.
    pub weak_states_at_end: Vec<String>,
    /// Where a damaged file stopped (e.g. after `kill -9`).
    pub truncated: Option<String>,
}

/// Runs the planner over `path` every `interval_s` (None: the recording's
/// `[maneuvers] interval_s`), for `vehicle` (None: from the recorded
/// HEARTBEAT's type).
pub fn plan(
    path: &Path,
    interval_s: Option<f64>,
    vehicle: Option<VehicleKind>,
    progress: impl FnMut(u64, u64),
) -> Result<PlanReport, ReplayError> {
    let mut pipeline: Option<Pipeline> = None;
    let mut advisor: Option<Advisor> = None;
    let mut decisions = Vec::new();
    let mut flag_ratio = ManeuverConfig::default().flag_ratio;
    let mut gps_rate_hz = 5.0;
    let mut first_nav_us: Option<u64> = None;
    let mut last_nav_us = 0u64;
    let mut kind_used = vehicle;
    let walked = walk(path, progress, |item| match item {
        Item::Config(cfg) => {
            let mut m = cfg.maneuvers;
            m.mode = ManeuverMode::Advise;
            if let Some(i) = interval_s {
                m.interval_s = i;
            }
            flag_ratio = m.flag_ratio;
            gps_rate_hz = cfg.streams.gps_rate_hz.clamp(1.0, 10.0);
            advisor = Some(Advisor::new(m, ADVICE_IMU_RATE_HZ, GpsGeometry::default()));
            pipeline = Some(Pipeline::new(cfg));
        }
        Item::Frame {
            role,
            local_us,
            header,
            msg,
        } => {
            let (Some(p), Some(a)) = (pipeline.as_mut(), advisor.as_mut()) else {
                return;
            };
            let step = p.handle(role, local_us, header, msg);
            if step.estimate.is_none() || p.estimator().phase() != Phase::Running {
                return;
            }
            first_nav_us.get_or_insert(local_us);
            last_nav_us = local_us;
            if let Some(g) = p.last_gps() {
                a.set_gps(GpsGeometry {
                    rate_hz: gps_rate_hz,
                    h_acc_m: g.h_acc_m,
                    v_acc_m: g.v_acc_m,
                    s_acc_mps: g.s_acc_mps,
                });
            }
            let kind = vehicle
                .or_else(|| p.autopilot().map(|ap| ap.vehicle_kind()))
                .unwrap_or(VehicleKind::Multirotor);
            kind_used = Some(kind);
            let est = p.estimator();
            if let Some(adv) = a.tick(local_us, est, kind) {
                let weak = flagged_states(est, flag_ratio)
                    .into_iter()
                    .map(|i| state_name(est.layout(), i))
                    .collect();
                decisions.push(PlanDecision {
                    t_s: local_us as f64 * 1e-6,
                    weak_states: weak,
                    text: adv.text,
                    explanation: adv.explanation,
                    gain_nats_per_s: adv.gain_per_s,
                    envelope: adv.candidate.envelope,
                });
            }
        }
        Item::Estimate(_) | Item::Unparsable => {}
    })?;
    let weak_states_at_end = pipeline
        .as_ref()
        .filter(|p| p.estimator().phase() == Phase::Running)
        .map(|p| {
            let est = p.estimator();
            flagged_states(est, flag_ratio)
                .into_iter()
                .map(|i| state_name(est.layout(), i))
                .collect()
        })
        .unwrap_or_default();
    Ok(PlanReport {
        file: path.display().to_string(),
        span_s: walked.span_s,
        navigating_s: first_nav_us.map_or(0.0, |t| last_nav_us.saturating_sub(t) as f64 * 1e-6),
        vehicle: kind_used.map_or("unknown", VehicleKind::name).to_string(),
        decisions,
        weak_states_at_end,
        truncated: walked.truncated,
    })
}
