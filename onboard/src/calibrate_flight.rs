//! `mavins-onboard calibrate-flight`: the in-field calibration.
//!
//! 1. `calibrate-flight --print-sequence --vehicle fixedwing` prints the
//!    documented calibration flight
//!    ([`mavins_core::maneuver::calibration_flight`]) as `[[segment]]`
//!    tables (the simulator's scenario format) with its envelope, for the
//!    pilot or a mission planner.
//! 2. The flight is flown with `mavins-onboard run --record flight.mcap`.
//! 3. `calibrate-flight flight.mcap --out cal.toml` reruns the estimator
//!    over the recording (as `replay` does, with the recording's own
//!    configuration, starting from its priors so the flight alone speaks)
//!    and writes what it learnt as a calibration file
//!    ([`crate::calibration`]), listing the states the flight did and did
//!    not teach.

use std::path::Path;

use mavins_core::estimator::Phase;
use mavins_core::maneuver::{
    calibration_flight, Segment, VehicleKind, CALIBRATION_SEQUENCE_VERSION,
};
use serde::Serialize;

use crate::calibration::{from_estimator, Calibration, Provenance};
use crate::pipeline::Pipeline;
use crate::replay::{walk, Item, ReplayError};

/// Why no calibration was written.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// The recording could not be replayed.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The estimator never navigated in it.
    #[error("the estimator never navigated in {0}: nothing to calibrate from (is there GPS and motion in the recording?)")]
    NeverNavigated(String),
}

/// The documented sequence as scenario `[[segment]]` TOML.
pub fn sequence_toml(vehicle: VehicleKind) -> String {
    #[derive(Serialize)]
    struct Doc {
        segment: Vec<Segment>,
    }
    let doc = Doc {
        segment: calibration_flight(vehicle),
    };
    let body = toml::to_string(&doc).unwrap_or_else(|e| format!("# cannot serialise: {e}\n"));
    format!(
        "# mavins calibration flight, sequence version {CALIBRATION_SEQUENCE_VERSION}, {} (docs/CALIBRATION.md).\n\
         # Fly it (or the simulator: these are scenario segments), recording with\n\
         # `mavins-onboard run --record flight.mcap`, then\n\
         # `mavins-onboard calibrate-flight flight.mcap --out cal.toml`.\n{body}",
        vehicle.name()
    )
}

/// Reruns the estimator over `path` and returns the calibration it ends
/// with; `sequence_version` says whether the documented sequence was flown.
pub fn calibrate(
    path: &Path,
    sequence_version: u32,
    created_unix_s: u64,
    progress: impl FnMut(u64, u64),
) -> Result<Calibration, CalibrateError> {
    let mut pipeline: Option<Pipeline> = None;
    let mut first_nav: Option<u64> = None;
    let mut last_nav = 0u64;
    let mut best: Option<Calibration> = None;
    let source = path.display().to_string();
    walk(path, progress, |item| match item {
        Item::Config(cfg) => {
            // The flight alone: start from the recording's priors, not from
            // a calibration it may have been flown with.
            let mut c = cfg.clone();
            c.calibration.values = None;
            pipeline = Some(Pipeline::new(&c));
        }
        Item::Frame {
            role,
            local_us,
            header,
            msg,
        } => {
            let Some(p) = pipeline.as_mut() else { return };
            let step = p.handle(role, local_us, header, msg);
            if step.estimate.is_some() && p.estimator().phase() == Phase::Running {
                first_nav.get_or_insert(local_us);
                last_nav = local_us;
            }
        }
        Item::Estimate(_) | Item::Unparsable => {}
    })?;
    if let Some(p) = &pipeline {
        let vehicle = p
            .autopilot()
            .map_or("unknown", |a| a.vehicle_kind().name())
            .to_string();
        best = from_estimator(
            p.estimator(),
            Provenance {
                source: source.clone(),
                vehicle,
                sequence_version,
                navigated_s: first_nav.map_or(0.0, |t| last_nav.saturating_sub(t) as f64 * 1e-6),
                created_unix_s,
            },
        );
    }
    best.ok_or(CalibrateError::NeverNavigated(source))
}
