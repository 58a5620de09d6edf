//! What the autopilot did to the IMU values it streams, learnt before the
//! estimator sees its first IMU sample (`[streams] imu_lowpass`), sans I/O.
//! The estimator re-stamps every sample by the delay it implies
//! (`mavins_core::estimator::upstream_delay`).
//!
//! - `auto` on ArduPilot: RAW_IMU carries its low-pass filtered values;
//!   `INS_GYRO_FILTER` and `INS_ACCEL_FILTER` are read with
//!   PARAM_REQUEST_READ (C-cast encoding), asked again every second;
//!   without both answers within `imu_lowpass_wait_s` ArduPilot's defaults
//!   for the vehicle type are taken (and a warning raised).
//! - `auto` on PX4: HIGHRES_IMU is the mean over its integration interval
//!   (not filtered); `IMU_INTEG_RATE` is read the same way (INT32, bytewise
//!   encoding), PX4's default 200 Hz (a 5 ms interval, 2.5 ms late) when it
//!   does not answer.
//! - `auto` on other autopilots: taken as instantaneous, unfiltered
//!   samples, known at once.
//! - `configured`: `[estimator.imu]`'s `gyro_lowpass_hz`,
//!   `accel_lowpass_hz` and `integration_interval_s`, known at once.
//!
//! IMU messages until it is known are dropped, counted in the pipeline's
//! `imu_waiting_for_filter`: the estimator's time line is fixed at its
//! first sample. The wait runs from the detection, whether or not the
//! requests are sent (a replay sends none).

use mavins_core::estimator::UpstreamImu;
use mavins_core::lowpass::{ardupilot_default_cutoffs_hz, is_valid_cutoff_hz};
use mavins_link::params::{param_request_read, ParamEncoding, ParamValue};
use mavins_link::MavMessage;
use serde::Serialize;

use crate::autopilot::{Autopilot, AutopilotKind};
use crate::config::ImuLowPassSource;

/// ArduPilot's gyro filter cutoff parameter, Hz.
pub const GYRO_FILTER_PARAM: &str = "INS_GYRO_FILTER";
/// ArduPilot's accelerometer filter cutoff parameter, Hz.
pub const ACCEL_FILTER_PARAM: &str = "INS_ACCEL_FILTER";
/// PX4's IMU integration rate parameter, Hz (INT32).
pub const PX4_INTEGRATION_RATE_PARAM: &str = "IMU_INTEG_RATE";
/// PX4's default `IMU_INTEG_RATE`, Hz.
pub const PX4_DEFAULT_INTEGRATION_RATE_HZ: f64 = 200.0;
/// Interval between repeated requests, µs.
const ASK_EVERY_US: u64 = 1_000_000;

/// Where the values in force came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpstreamSource {
    /// The autopilot's parameters.
    Autopilot,
    /// The autopilot's defaults: its parameters did not answer.
    AutopilotDefaults,
    /// An autopilot not known to process what it streams.
    NotFiltered,
    /// `[estimator.imu]`.
    Configured,
}

/// What the autopilot does to the IMU values it streams, and where that
/// was learnt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImuUpstream {
    /// The values, as the estimator takes them.
    pub upstream: UpstreamImu,
    /// Where they came from.
    pub source: UpstreamSource,
}

impl ImuUpstream {
    /// The value in force of the parameter `name`, in the parameter's own
    /// unit (Hz), or None for a name that is not one of these.
    pub fn param(&self, name: &str) -> Option<f64> {
        let u = &self.upstream;
        match name {
            GYRO_FILTER_PARAM => Some(u.gyro_lowpass_hz),
            ACCEL_FILTER_PARAM => Some(u.accel_lowpass_hz),
            PX4_INTEGRATION_RATE_PARAM if u.integration_interval_s > 0.0 => {
                Some(1.0 / u.integration_interval_s)
            }
            _ => None,
        }
    }
}

/// The parameter encoding of `kind`: PX4 bytewise, ArduPilot C-cast; the
/// MAVLink parameter protocol's bytewise for others (not read: nothing is
/// asked of them).
pub fn param_encoding(kind: AutopilotKind) -> ParamEncoding {
    match kind {
        AutopilotKind::ArduPilot => ParamEncoding::CCast,
        AutopilotKind::Px4 | AutopilotKind::Other(_) => ParamEncoding::Bytewise,
    }
}

/// The query; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct FilterQuery {
    target: (u8, u8),
    kind: AutopilotKind,
    /// The parameters asked for, each with its default and its answer.
    params: Vec<(&'static str, f64, Option<f64>)>,
    wait_us: u64,
    started_us: u64,
    last_ask_us: Option<u64>,
    resolved: Option<ImuUpstream>,
}

/// A parameter's number as one of ours, or None: a cutoff must be 0
/// (ArduPilot's "no filter") or 1–1000 Hz; an integration rate such that
/// its interval is taken by the estimator (20 Hz – 10 kHz; PX4 constrains
/// it to 100–1000 Hz).
fn accepted(name: &str, v: f64) -> Option<f64> {
    let ok = match name {
        PX4_INTEGRATION_RATE_PARAM => {
            v > 0.0
                && mavins_core::estimator::upstream_delay::is_valid_integration_interval_s(1.0 / v)
        }
        _ => is_valid_cutoff_hz(v),
    };
    ok.then_some(v)
}

/// The STATUSTEXT when the autopilot did not answer (≤ 50 bytes).
pub fn fallback_text(c: &ImuUpstream) -> String {
    let u = &c.upstream;
    if u.integration_interval_s > 0.0 {
        format!(
            "INS: IMU_INTEG_RATE unread, {:.0} Hz assumed",
            1.0 / u.integration_interval_s
        )
    } else {
        format!(
            "INS: INS_*_FILTER unread, {:.0}/{:.0} Hz assumed",
            u.gyro_lowpass_hz, u.accel_lowpass_hz
        )
    }
}

impl FilterQuery {
    /// The query for `autopilot` under `source`, detected at `now_us`
    /// (local µs: the wait runs from here, whether or not the requests are
    /// sent — a replay sends none); `configured` is `[estimator.imu]`'s
    /// view; `wait_s` the longest wait for the parameters.
    pub fn new(
        autopilot: &Autopilot,
        source: ImuLowPassSource,
        configured: UpstreamImu,
        wait_s: f64,
        now_us: u64,
    ) -> Self {
        let (gyro_default, accel_default) = ardupilot_default_cutoffs_hz(autopilot.vehicle_kind());
        let params = match (source, autopilot.kind) {
            (ImuLowPassSource::Auto, AutopilotKind::ArduPilot) => vec![
                (GYRO_FILTER_PARAM, gyro_default, None),
                (ACCEL_FILTER_PARAM, accel_default, None),
            ],
            (ImuLowPassSource::Auto, AutopilotKind::Px4) => vec![(
                PX4_INTEGRATION_RATE_PARAM,
                PX4_DEFAULT_INTEGRATION_RATE_HZ,
                None,
            )],
            _ => Vec::new(),
        };
        let resolved = match (source, autopilot.kind) {
            (ImuLowPassSource::Configured, _) => Some(ImuUpstream {
                upstream: configured,
                source: UpstreamSource::Configured,
            }),
            (ImuLowPassSource::Auto, AutopilotKind::ArduPilot | AutopilotKind::Px4) => None,
            (ImuLowPassSource::Auto, _) => Some(ImuUpstream {
                upstream: UpstreamImu::NONE,
                source: UpstreamSource::NotFiltered,
            }),
        };
        Self {
            target: (autopilot.system_id, autopilot.component_id),
            kind: autopilot.kind,
            params,
            wait_us: (wait_s.max(0.0) * 1e6) as u64,
            started_us: now_us,
            last_ask_us: None,
            resolved,
        }
    }

    /// The values, once known.
    pub fn resolved(&self) -> Option<ImuUpstream> {
        self.resolved
    }

    /// The requests to send at `now_us` (local µs): every parameter at the
    /// start, the unanswered ones again every second while waiting.
    pub fn requests(&mut self, now_us: u64) -> Vec<MavMessage> {
        if self.resolved.is_some()
            || self
                .last_ask_us
                .is_some_and(|t| now_us.saturating_sub(t) < ASK_EVERY_US)
        {
            return Vec::new();
        }
        self.last_ask_us = Some(now_us);
        self.params
            .iter()
            .filter(|(_, _, known)| known.is_none())
            .filter_map(|(name, _, _)| param_request_read(self.target.0, self.target.1, name).ok())
            .collect()
    }

    /// A PARAM_VALUE from the autopilot; true when it was one of ours.
    pub fn on_param_value(&mut self, p: &ParamValue) -> bool {
        if self.resolved.is_some() {
            return false;
        }
        let encoding = param_encoding(self.kind);
        let Some(slot) = self.params.iter_mut().find(|(n, _, _)| *n == p.name) else {
            return false;
        };
        let Some(v) = p.number(encoding).and_then(|v| accepted(slot.0, v)) else {
            return false;
        };
        slot.2 = Some(v);
        if self.params.iter().all(|(_, _, known)| known.is_some()) {
            self.resolved = Some(self.values(UpstreamSource::Autopilot));
        }
        true
    }

    /// The values from the answers, the defaults for what did not answer.
    fn values(&self, source: UpstreamSource) -> ImuUpstream {
        let get = |name: &str| {
            self.params
                .iter()
                .find(|(n, _, _)| *n == name)
                .map(|(_, default, known)| known.unwrap_or(*default))
        };
        ImuUpstream {
            upstream: UpstreamImu {
                gyro_lowpass_hz: get(GYRO_FILTER_PARAM).unwrap_or(0.0),
                accel_lowpass_hz: get(ACCEL_FILTER_PARAM).unwrap_or(0.0),
                integration_interval_s: get(PX4_INTEGRATION_RATE_PARAM).map_or(0.0, |hz| 1.0 / hz),
            },
            source,
        }
    }

    /// Resolves to the autopilot's defaults (for what did not answer) once
    /// `now_us` is `wait_s` past the detection without every answer; the
    /// values then, or None while waiting (or already resolved before).
    pub fn time_out(&mut self, now_us: u64) -> Option<ImuUpstream> {
        if self.resolved.is_some() || now_us.saturating_sub(self.started_us) < self.wait_us {
            return None;
        }
        let u = self.values(UpstreamSource::AutopilotDefaults);
        self.resolved = Some(u);
        Some(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_link::dialect::MavParamType;
    use mavins_link::params::{decode_param_value, param_value_int32_bytewise, requested_name};

    fn ardupilot(mav_type: u8) -> Autopilot {
        Autopilot {
            system_id: 1,
            component_id: 1,
            kind: AutopilotKind::ArduPilot,
            mav_type,
        }
    }

    fn px4() -> Autopilot {
        Autopilot {
            kind: AutopilotKind::Px4,
            ..ardupilot(2)
        }
    }

    fn names(msgs: &[MavMessage]) -> Vec<String> {
        msgs.iter()
            .filter_map(|m| requested_name(m).map(|(_, _, n)| n))
            .collect()
    }

    /// ArduPilot's answer: the number itself in the float.
    fn value(name: &str, value: f32) -> ParamValue {
        ParamValue {
            name: name.into(),
            value,
            param_type: MavParamType::MAV_PARAM_TYPE_INT16,
        }
    }

    /// PX4's answer to an INT32: its bytes in the float.
    fn px4_value(name: &str, v: i32) -> ParamValue {
        let m = param_value_int32_bytewise(name, v, 0, 1).expect("valid");
        decode_param_value(&m).expect("a PARAM_VALUE")
    }

    #[test]
    fn ardupilot_is_asked_until_both_cutoffs_answer() {
        let mut q = FilterQuery::new(
            &ardupilot(2),
            ImuLowPassSource::Auto,
            UpstreamImu::NONE,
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
            Some(ImuUpstream {
                upstream: UpstreamImu::lowpass(80.0, 10.0),
                source: UpstreamSource::Autopilot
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
            UpstreamImu::NONE,
            3.0,
            1_000_000,
        );
        q.on_param_value(&value(ACCEL_FILTER_PARAM, 15.0));
        assert_eq!(q.time_out(3_999_999), None);
        let c = q.time_out(4_000_000).expect("timed out");
        assert_eq!(
            c.upstream,
            UpstreamImu::lowpass(4.0, 15.0),
            "the answer kept"
        );
        assert_eq!(c.source, UpstreamSource::AutopilotDefaults);
        assert_eq!(q.time_out(5_000_000), None, "once");
        // The warning fits one STATUSTEXT (50 bytes) at the widest values.
        let wide = ImuUpstream {
            upstream: UpstreamImu::lowpass(1000.0, 1000.0),
            ..c
        };
        let text = fallback_text(&wide);
        println!("{text} ({} bytes)", text.len());
        assert!(text.len() <= 50);
    }

    /// GIVEN PX4 WHEN it answers IMU_INTEG_RATE (bytewise) THEN the
    /// interval is its inverse; read as ArduPilot's encoding the same
    /// frame is no rate at all; silent, PX4's default 200 Hz after the
    /// wait, with a warning that fits a STATUSTEXT.
    #[test]
    fn px4_is_asked_for_its_integration_rate_in_its_own_encoding() {
        let mut q = FilterQuery::new(&px4(), ImuLowPassSource::Auto, UpstreamImu::NONE, 3.0, 0);
        assert_eq!(names(&q.requests(0)), [PX4_INTEGRATION_RATE_PARAM]);
        assert_eq!(q.resolved(), None);
        // An out-of-range rate is no answer; 250 Hz is.
        assert!(!q.on_param_value(&px4_value(PX4_INTEGRATION_RATE_PARAM, 0)));
        assert!(!q.on_param_value(&px4_value(PX4_INTEGRATION_RATE_PARAM, -200)));
        assert!(q.on_param_value(&px4_value(PX4_INTEGRATION_RATE_PARAM, 250)));
        let u = q.resolved().expect("known");
        assert_eq!(u.source, UpstreamSource::Autopilot);
        assert_eq!(u.upstream, UpstreamImu::interval_mean(1.0 / 250.0));
        assert_eq!(u.param(PX4_INTEGRATION_RATE_PARAM), Some(250.0));
        // ArduPilot's encoding reads PX4's bytes as a denormal: refused.
        let mut ap = FilterQuery::new(
            &ardupilot(2),
            ImuLowPassSource::Auto,
            UpstreamImu::NONE,
            3.0,
            0,
        );
        let mut p = px4_value(GYRO_FILTER_PARAM, 20);
        p.param_type = MavParamType::MAV_PARAM_TYPE_INT16;
        assert!(!ap.on_param_value(&p));
        // Silent: the default.
        let mut q = FilterQuery::new(&px4(), ImuLowPassSource::Auto, UpstreamImu::NONE, 3.0, 0);
        let u = q.time_out(3_000_000).expect("timed out");
        assert_eq!(u.source, UpstreamSource::AutopilotDefaults);
        assert_eq!(u.upstream, UpstreamImu::interval_mean(1.0 / 200.0));
        let text = fallback_text(&u);
        println!("{text} ({} bytes)", text.len());
        assert!(text.len() <= 50 && text.contains("200 Hz"), "{text}");
    }

    #[test]
    fn other_autopilots_and_configured_values_are_known_at_once_and_nothing_is_asked() {
        let other = Autopilot {
            kind: AutopilotKind::Other(0),
            ..ardupilot(2)
        };
        let mut q = FilterQuery::new(
            &other,
            ImuLowPassSource::Auto,
            UpstreamImu::lowpass(20.0, 20.0),
            3.0,
            0,
        );
        assert_eq!(
            q.resolved().map(|c| c.source),
            Some(UpstreamSource::NotFiltered)
        );
        assert!(q.requests(0).is_empty());
        let configured = UpstreamImu {
            gyro_lowpass_hz: 40.0,
            accel_lowpass_hz: 20.0,
            integration_interval_s: 0.0025,
        };
        for ap in [ardupilot(2), px4()] {
            let mut q = FilterQuery::new(&ap, ImuLowPassSource::Configured, configured, 3.0, 0);
            assert!(q.requests(0).is_empty());
            assert_eq!(
                q.resolved(),
                Some(ImuUpstream {
                    upstream: configured,
                    source: UpstreamSource::Configured
                })
            );
        }
    }
}
