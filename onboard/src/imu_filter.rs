//! The autopilot's IMU low-pass cutoffs, learnt before the estimator sees
//! its first IMU sample (`[streams] imu_lowpass`), sans I/O.
//!
//! - `auto` on ArduPilot: `INS_GYRO_FILTER` and `INS_ACCEL_FILTER` are
//!   read with PARAM_REQUEST_READ, asked again every second; without both
//!   answers within `imu_lowpass_wait_s` ArduPilot's defaults for the
//!   vehicle type are taken (and a warning raised). IMU messages until
//!   then are dropped, counted in the pipeline's `imu_waiting_for_filter`:
//!   the estimator's time line is fixed at its first sample. The wait runs from the detection, whether or not the
//!   requests are sent (a replay sends none).
//! - `auto` on PX4 and other autopilots: not filtered (PX4's HIGHRES_IMU is
//!   the mean over its integration interval), known at once.
//! - `configured`: `[estimator.imu]`'s cutoffs, known at once.

use mavins_core::lowpass::{ardupilot_default_cutoffs_hz, is_valid_cutoff_hz};
use mavins_link::params::{param_request_read, ParamValue};
use mavins_link::MavMessage;
use serde::Serialize;

use crate::autopilot::{Autopilot, AutopilotKind};
use crate::config::ImuLowPassSource;

/// ArduPilot's gyro filter cutoff parameter, Hz.
pub const GYRO_FILTER_PARAM: &str = "INS_GYRO_FILTER";
/// ArduPilot's accelerometer filter cutoff parameter, Hz.
pub const ACCEL_FILTER_PARAM: &str = "INS_ACCEL_FILTER";
/// Interval between repeated requests, µs.
const ASK_EVERY_US: u64 = 1_000_000;

/// Where the cutoffs in force came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CutoffSource {
    /// The autopilot's parameters.
    Autopilot,
    /// ArduPilot's defaults for the vehicle: its parameters did not answer.
    AutopilotDefaults,
    /// An autopilot that does not filter what it streams.
    NotFiltered,
    /// `[estimator.imu]`.
    Configured,
}

/// The cutoffs in force, Hz (0: not filtered).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Cutoffs {
    /// Gyro cutoff, Hz.
    pub gyro_hz: f64,
    /// Accelerometer cutoff, Hz.
    pub accel_hz: f64,
    /// Where they came from.
    pub source: CutoffSource,
}

/// The query; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct FilterQuery {
    target: (u8, u8),
    defaults: (f64, f64),
    gyro_hz: Option<f64>,
    accel_hz: Option<f64>,
    wait_us: u64,
    started_us: u64,
    last_ask_us: Option<u64>,
    resolved: Option<Cutoffs>,
}

/// A cutoff as a parameter carries it: ArduPilot's 0 disables the filter;
/// anything but 0 or 1–1000 Hz is no cutoff (and ignored).
fn cutoff(value: f32) -> Option<f64> {
    let v = f64::from(value);
    is_valid_cutoff_hz(v).then_some(v)
}

/// The STATUSTEXT when ArduPilot did not answer both reads (≤ 50 bytes).
pub fn fallback_text(c: &Cutoffs) -> String {
    format!(
        "INS: INS_*_FILTER unread, {:.0}/{:.0} Hz assumed",
        c.gyro_hz, c.accel_hz
    )
}

impl FilterQuery {
    /// The query for `autopilot` under `source`, detected at `now_us`
    /// (local µs: the wait runs from here, whether or not the requests are
    /// sent — a replay sends none); `configured` are `[estimator.imu]`'s
    /// cutoffs (gyro, accelerometer), Hz; `wait_s` the longest wait for
    /// the parameters.
    pub fn new(
        autopilot: &Autopilot,
        source: ImuLowPassSource,
        configured: (f64, f64),
        wait_s: f64,
        now_us: u64,
    ) -> Self {
        let defaults = ardupilot_default_cutoffs_hz(autopilot.vehicle_kind());
        let resolved = match (source, autopilot.kind) {
            (ImuLowPassSource::Configured, _) => Some(Cutoffs {
                gyro_hz: configured.0,
                accel_hz: configured.1,
                source: CutoffSource::Configured,
            }),
            (ImuLowPassSource::Auto, AutopilotKind::ArduPilot) => None,
            (ImuLowPassSource::Auto, _) => Some(Cutoffs {
                gyro_hz: 0.0,
                accel_hz: 0.0,
                source: CutoffSource::NotFiltered,
            }),
        };
        Self {
            target: (autopilot.system_id, autopilot.component_id),
            defaults,
            gyro_hz: None,
            accel_hz: None,
            wait_us: (wait_s.max(0.0) * 1e6) as u64,
            started_us: now_us,
            last_ask_us: None,
            resolved,
        }
    }

    /// The cutoffs, once known.
    pub fn resolved(&self) -> Option<Cutoffs> {
        self.resolved
    }

    /// The requests to send at `now_us` (local µs): both parameters at
    /// the start, the unanswered ones again every second while waiting.
    pub fn requests(&mut self, now_us: u64) -> Vec<MavMessage> {
        if self.resolved.is_some()
            || self
                .last_ask_us
                .is_some_and(|t| now_us.saturating_sub(t) < ASK_EVERY_US)
        {
            return Vec::new();
        }
        self.last_ask_us = Some(now_us);
        [
            (GYRO_FILTER_PARAM, self.gyro_hz),
            (ACCEL_FILTER_PARAM, self.accel_hz),
        ]
        .into_iter()
        .filter(|(_, known)| known.is_none())
        .filter_map(|(name, _)| param_request_read(self.target.0, self.target.1, name).ok())
        .collect()
    }

    /// A PARAM_VALUE from the autopilot; true when it was one of ours.
    pub fn on_param_value(&mut self, p: &ParamValue) -> bool {
        if self.resolved.is_some() {
            return false;
        }
        let slot = match p.name.as_str() {
            GYRO_FILTER_PARAM => &mut self.gyro_hz,
            ACCEL_FILTER_PARAM => &mut self.accel_hz,
            _ => return false,
        };
        let Some(v) = cutoff(p.value) else {
            return false;
        };
        *slot = Some(v);
        if let (Some(gyro_hz), Some(accel_hz)) = (self.gyro_hz, self.accel_hz) {
            self.resolved = Some(Cutoffs {
                gyro_hz,
                accel_hz,
                source: CutoffSource::Autopilot,
            });
        }
        true
    }

    /// Resolves to ArduPilot's defaults (for what did not answer) once
    /// `now_us` is `wait_s` past the detection without both answers; the
    /// cutoffs then, or None while waiting (or already resolved before).
    pub fn time_out(&mut self, now_us: u64) -> Option<Cutoffs> {
        if self.resolved.is_some() || now_us.saturating_sub(self.started_us) < self.wait_us {
            return None;
        }
        let c = Cutoffs {
            gyro_hz: self.gyro_hz.unwrap_or(self.defaults.0),
            accel_hz: self.accel_hz.unwrap_or(self.defaults.1),
            source: CutoffSource::AutopilotDefaults,
        };
        self.resolved = Some(c);
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_link::params::requested_name;

    fn ardupilot(mav_type: u8) -> Autopilot {
        Autopilot {
            system_id: 1,
            component_id: 1,
            kind: AutopilotKind::ArduPilot,
            mav_type,
        }
    }

    fn names(msgs: &[MavMessage]) -> Vec<String> {
        msgs.iter()
            .filter_map(|m| requested_name(m).map(|(_, _, n)| n))
            .collect()
    }

    fn value(name: &str, value: f32) -> ParamValue {
        ParamValue {
            name: name.into(),
            value,
        }
    }

    #[test]
    fn ardupilot_is_asked_until_both_cutoffs_answer() {
        let mut q = FilterQuery::new(
            &ardupilot(2),
            ImuLowPassSource::Auto,
            (0.0, 0.0),
            3.0,
            1_000_000,
        );
        assert_eq!(
            names(&q.requests(1_000_000)),
            [GYRO_FILTER_PARAM, ACCEL_FILTER_PARAM]
        );
        // Not again within the second.
        assert!(q.requests(1_500_000).is_empty());
        assert!(q.on_param_value(&value(GYRO_FILTER_PARAM, 80.0)));
        assert!(!q.on_param_value(&value("INS_GYRO_ROT", 1.0)));
        // A negative or sub-hertz cutoff is no answer.
        assert!(!q.on_param_value(&value(ACCEL_FILTER_PARAM, -5.0)));
        assert!(!q.on_param_value(&value(ACCEL_FILTER_PARAM, 1e-30)));
        assert_eq!(q.resolved(), None);
        assert_eq!(names(&q.requests(2_000_000)), [ACCEL_FILTER_PARAM]);
        assert!(q.on_param_value(&value(ACCEL_FILTER_PARAM, 10.0)));
        assert_eq!(
            q.resolved(),
            Some(Cutoffs {
                gyro_hz: 80.0,
                accel_hz: 10.0,
                source: CutoffSource::Autopilot
            })
        );
        assert!(q.requests(3_000_000).is_empty());
        assert_eq!(q.time_out(10_000_000), None);
    }

    #[test]
    fn a_silent_ardupilot_gets_its_defaults_after_the_wait() {
        // A rover (HEARTBEAT type 10): 4 Hz gyro, 10 Hz accelerometer.
        // Detected at 1 s; nothing need be sent (a replay sends nothing).
        let mut q = FilterQuery::new(
            &ardupilot(10),
            ImuLowPassSource::Auto,
            (0.0, 0.0),
            3.0,
            1_000_000,
        );
        q.on_param_value(&value(ACCEL_FILTER_PARAM, 15.0));
        assert_eq!(q.time_out(3_999_999), None);
        let c = q.time_out(4_000_000).expect("timed out");
        assert_eq!((c.gyro_hz, c.accel_hz), (4.0, 15.0), "the answer kept");
        assert_eq!(c.source, CutoffSource::AutopilotDefaults);
        assert_eq!(q.time_out(5_000_000), None, "once");
        // The warning fits one STATUSTEXT (50 bytes) at the widest values.
        let wide = Cutoffs {
            gyro_hz: 1000.0,
            accel_hz: 1000.0,
            ..c
        };
        let text = fallback_text(&wide);
        println!("{text} ({} bytes)", text.len());
        assert!(text.len() <= 50);
    }

    #[test]
    fn px4_and_configured_cutoffs_are_known_at_once_and_nothing_is_asked() {
        let px4 = Autopilot {
            kind: AutopilotKind::Px4,
            ..ardupilot(2)
        };
        let mut q = FilterQuery::new(&px4, ImuLowPassSource::Auto, (20.0, 20.0), 3.0, 0);
        assert_eq!(
            q.resolved().map(|c| c.source),
            Some(CutoffSource::NotFiltered)
        );
        assert!(q.requests(0).is_empty());
        let q = FilterQuery::new(
            &ardupilot(2),
            ImuLowPassSource::Configured,
            (40.0, 20.0),
            3.0,
            0,
        );
        assert_eq!(
            q.resolved(),
            Some(Cutoffs {
                gyro_hz: 40.0,
                accel_hz: 20.0,
                source: CutoffSource::Configured
            })
        );
    }
}
