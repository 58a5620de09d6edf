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
//!   Its harmonic notches on the gyro are read the same way:
//!   `INS_HNTCH_ENABLE` and `INS_HNTC2_ENABLE` (ArduPilot's default 0,
//!   off), and for one that is on its `FREQ`, `BW`, `ATT`, `HMNCS`, `OPTS`
//!   and `MODE` (hidden by ArduPilot while it is off); their delay is
//!   `mavins_core::notch`'s at ArduPilot's 1 kHz gyro backend, with the
//!   motors of per-motor notches from the HEARTBEAT's vehicle type.
//! - `auto` on PX4: HIGHRES_IMU is the mean over its integration interval
//!   (not filtered); `IMU_INTEG_RATE` is read the same way (INT32, bytewise
//!   encoding), PX4's default 200 Hz (a 5 ms interval, 2.5 ms late) when it
//!   does not answer.
//! - `auto` on other autopilots: taken as instantaneous, unfiltered
//!   samples, known at once.
//! - `configured`: `[estimator.imu]`'s `gyro_lowpass_hz`,
//!   `accel_lowpass_hz`, `integration_interval_s` and
//!   `gyro_notch_delay_s`, known at once.
//!
//! IMU messages until it is known are dropped, counted in the pipeline's
//! `imu_waiting_for_filter`: the estimator's time line is fixed at its
//! first sample. The wait runs from the detection, whether or not the
//! requests are sent (a replay sends none).

use mavins_core::estimator::UpstreamImu;
use mavins_core::lowpass::{ardupilot_default_cutoffs_hz, is_valid_cutoff_hz};
use mavins_core::notch::{HarmonicNotch, ARDUPILOT_GYRO_BACKEND_HZ, OPT_ALL_IMUS};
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
/// ArduPilot's two harmonic notches' parameters: `ENABLE`, `FREQ`, `BW`,
/// `ATT`, `HMNCS`, `OPTS`, `MODE` (the order of [`NOTCH_DEFAULTS`]).
pub const NOTCH_PARAMS: [[&str; 7]; 2] = [
    [
        "INS_HNTCH_ENABLE",
        "INS_HNTCH_FREQ",
        "INS_HNTCH_BW",
        "INS_HNTCH_ATT",
        "INS_HNTCH_HMNCS",
        "INS_HNTCH_OPTS",
        "INS_HNTCH_MODE",
    ],
    [
        "INS_HNTC2_ENABLE",
        "INS_HNTC2_FREQ",
        "INS_HNTC2_BW",
        "INS_HNTC2_ATT",
        "INS_HNTC2_HMNCS",
        "INS_HNTC2_OPTS",
        "INS_HNTC2_MODE",
    ],
];
/// ArduPilot's defaults of [`NOTCH_PARAMS`]: off; once on, 80 Hz, 40 Hz
/// wide, 40 dB, harmonics 1 and 2, no options, throttle tracking.
pub const NOTCH_DEFAULTS: [f64; 7] = [0.0, 80.0, 40.0, 40.0, 3.0, 0.0, 1.0];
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
    /// The first parameter that did not answer (its default taken), if any.
    pub unanswered: Option<&'static str>,
    /// A notch's `ENABLE` (or `OPTS`) that never answered while the rest
    /// did: taken as a parameter this firmware does not have (ArduPilot
    /// before 4.2 has no `INS_HNTC2_*`, before 4.0 no `INS_HNTCH_*`), its
    /// default.
    pub absent: Option<&'static str>,
    /// ArduPilot's harmonic notches in force (`INS_HNTCH_*`, `INS_HNTC2_*`).
    pub notches: [Option<HarmonicNotch>; 2],
}

impl ImuUpstream {
    /// Values known without asking the autopilot.
    fn known(upstream: UpstreamImu, source: UpstreamSource) -> Self {
        Self {
            upstream,
            source,
            unanswered: None,
            absent: None,
            notches: [None; 2],
        }
    }
}

/// The motors of an ArduPilot vehicle by its HEARTBEAT type (ArduCopter
/// reports its frame class so): what its per-motor notches track; 4 for a
/// type with no fixed count.
pub fn motors_of_mav_type(mav_type: u8) -> u8 {
    match mav_type {
        3 => 2,   // MAV_TYPE_COAXIAL
        19 => 2,  // MAV_TYPE_VTOL_TAILSITTER_DUOROTOR
        35 => 10, // MAV_TYPE_DECAROTOR
        13 => 6,  // MAV_TYPE_HEXAROTOR (and Y6)
        14 => 8,  // MAV_TYPE_OCTOROTOR (and octa-quad)
        15 => 3,  // MAV_TYPE_TRICOPTER
        29 => 12, // MAV_TYPE_DODECAROTOR
        4 => 1,   // MAV_TYPE_HELICOPTER
        _ => 4,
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
    /// The parameters asked for, each with its default and its answer;
    /// a notch's details join once its `ENABLE` answers 1.
    params: Vec<(&'static str, f64, Option<f64>)>,
    /// Motors of per-motor notches.
    motors: u8,
    /// The IMU streamed (`[streams] imu_index`): ArduPilot notches only its
    /// primary one, IMU 0 unless the EKF switched lanes, unless a notch's
    /// `OPTS` says all.
    imu_index: u8,
    wait_us: u64,
    started_us: u64,
    last_ask_us: Option<u64>,
    /// Parameters added since the last ask (a notch's details): asked at
    /// the next call, whatever the second's throttle.
    fresh: Vec<&'static str>,
    resolved: Option<ImuUpstream>,
}

/// A parameter's number as one of ours, or None: a cutoff must be 0
/// (ArduPilot's "no filter") or 1–1000 Hz; an integration rate such that
/// its interval is taken by the estimator (20 Hz – 10 kHz; PX4 constrains
/// it to 100–1000 Hz); a notch's enable 0 or 1, its frequency and
/// bandwidth 0–1000 Hz, its attenuation 0–100 dB, its bitmasks and mode
/// whole numbers 0–65535.
fn accepted(name: &str, v: f64) -> Option<f64> {
    let whole = v.is_finite() && v.fract() == 0.0 && (0.0..=65535.0).contains(&v);
    let ok = match name {
        PX4_INTEGRATION_RATE_PARAM => {
            v > 0.0
                && mavins_core::estimator::upstream_delay::is_valid_integration_interval_s(1.0 / v)
        }
        n if n.ends_with("_ENABLE") => v == 0.0 || v == 1.0,
        n if n.ends_with("_FREQ") || n.ends_with("_BW") => v > 0.0 && v <= 1000.0,
        n if n.ends_with("_ATT") => (0.0..=100.0).contains(&v),
        n if n.ends_with("_HMNCS") || n.ends_with("_OPTS") || n.ends_with("_MODE") => whole,
        _ => is_valid_cutoff_hz(v),
    };
    ok.then_some(v)
}

/// The STATUSTEXT when the autopilot did not answer (≤ 50 bytes).
pub fn fallback_text(c: &ImuUpstream) -> String {
    let u = &c.upstream;
    if let Some(name) = c.unanswered.filter(|n| n.starts_with("INS_HNTC")) {
        format!("INS: {name} unread, default assumed")
    } else if u.integration_interval_s > 0.0 {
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
            (ImuLowPassSource::Configured, _) => {
                Some(ImuUpstream::known(configured, UpstreamSource::Configured))
            }
            (ImuLowPassSource::Auto, AutopilotKind::ArduPilot | AutopilotKind::Px4) => None,
            (ImuLowPassSource::Auto, _) => Some(ImuUpstream::known(
                UpstreamImu::NONE,
                UpstreamSource::NotFiltered,
            )),
        };
        let mut params = params;
        if params.iter().any(|(n, _, _)| *n == GYRO_FILTER_PARAM) {
            params.extend(NOTCH_PARAMS.iter().map(|p| (p[0], NOTCH_DEFAULTS[0], None)));
        }
        Self {
            target: (autopilot.system_id, autopilot.component_id),
            kind: autopilot.kind,
            params,
            motors: motors_of_mav_type(autopilot.mav_type),
            imu_index: 0,
            wait_us: (wait_s.max(0.0) * 1e6) as u64,
            started_us: now_us,
            last_ask_us: None,
            fresh: Vec::new(),
            resolved,
        }
    }

    /// The query for IMU `index` (0 by default): notches count for it only
    /// when it is IMU 0 or their `OPTS` put them on every IMU.
    pub fn for_imu(mut self, index: u8) -> Self {
        self.imu_index = index;
        self
    }

    /// The values, once known.
    pub fn resolved(&self) -> Option<ImuUpstream> {
        self.resolved
    }

    /// The requests to send at `now_us` (local µs): every parameter at the
    /// start, the unanswered ones again every second while waiting.
    pub fn requests(&mut self, now_us: u64) -> Vec<MavMessage> {
        let fresh = std::mem::take(&mut self.fresh);
        if self.resolved.is_some() {
            return Vec::new();
        }
        let due = self
            .last_ask_us
            .is_none_or(|t| now_us.saturating_sub(t) >= ASK_EVERY_US);
        if due {
            self.last_ask_us = Some(now_us);
        }
        self.params
            .iter()
            .filter(|(name, _, known)| known.is_none() && (due || fresh.contains(name)))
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
        // A notch that is on: its details (ArduPilot hides them while off),
        // asked at once; off again: not waited for.
        if let Some(notch) = NOTCH_PARAMS.iter().find(|n| n[0] == p.name) {
            let listed = self.params.iter().any(|(n, _, _)| *n == notch[1]);
            if v == 1.0 && !listed {
                self.params.extend(
                    notch[1..]
                        .iter()
                        .zip(&NOTCH_DEFAULTS[1..])
                        .map(|(n, d)| (*n, *d, None)),
                );
                self.fresh.extend(&notch[1..]);
            } else if v == 0.0 && listed {
                self.params.retain(|(n, _, _)| !notch[1..].contains(n));
            }
        }
        if self.params.iter().all(|(_, _, known)| known.is_some()) {
            self.resolved = Some(self.values(UpstreamSource::Autopilot));
        }
        true
    }

    /// The value in force of the parameter `name` (its answer, or the
    /// default taken for it), in the parameter's own unit; None for one
    /// not asked.
    pub fn value_in_force(&self, name: &str) -> Option<f64> {
        self.params
            .iter()
            .find(|(n, _, _)| *n == name)
            .map(|(_, default, known)| known.unwrap_or(*default))
    }

    /// ArduPilot's harmonic notch `k` (0: `INS_HNTCH_`, 1: `INS_HNTC2_`)
    /// when it is on.
    fn notch(&self, k: usize) -> Option<HarmonicNotch> {
        let p = &NOTCH_PARAMS[k];
        if self.value_in_force(p[0]) != Some(1.0) {
            return None;
        }
        let v = |i: usize| self.value_in_force(p[i]).unwrap_or(NOTCH_DEFAULTS[i]);
        Some(HarmonicNotch::from_ardupilot_params(
            v(1),
            v(2),
            v(3),
            v(4) as u32,
            v(5) as u32,
            v(6) as u32,
            self.motors,
        ))
    }

    /// The values from the answers, the defaults for what did not answer.
    fn values(&self, source: UpstreamSource) -> ImuUpstream {
        let get = |name: &str| self.value_in_force(name);
        let notches = [self.notch(0), self.notch(1)];
        let on_this_imu = |k: usize| {
            self.imu_index == 0
                || self
                    .value_in_force(NOTCH_PARAMS[k][5])
                    .is_some_and(|o| o as u32 & OPT_ALL_IMUS != 0)
        };
        let notch_delay_s = notches
            .iter()
            .enumerate()
            .filter(|(k, _)| on_this_imu(*k))
            .filter_map(|(_, n)| n.as_ref())
            .map(|n| n.delay_s(ARDUPILOT_GYRO_BACKEND_HZ))
            // fold from +0 (`sum` starts at −0: "−0 ms" with no notch)
            .fold(0.0, |total, d| total + d)
            .min(mavins_core::estimator::upstream_delay::MAX_NOTCH_DELAY_S);
        ImuUpstream {
            upstream: UpstreamImu {
                gyro_lowpass_hz: get(GYRO_FILTER_PARAM).unwrap_or(0.0),
                accel_lowpass_hz: get(ACCEL_FILTER_PARAM).unwrap_or(0.0),
                integration_interval_s: get(PX4_INTEGRATION_RATE_PARAM).map_or(0.0, |hz| 1.0 / hz),
                gyro_notch_delay_s: notch_delay_s,
            },
            source,
            unanswered: self
                .params
                .iter()
                .find(|(_, _, known)| known.is_none())
                .map(|(n, _, _)| *n),
            absent: None,
            notches,
        }
    }

    /// Resolves to the autopilot's defaults (for what did not answer) once
    /// `now_us` is `wait_s` past the detection without every answer; the
    /// values then, or None while waiting (or already resolved before).
    /// When only notches' `ENABLE` (or `OPTS`) went unanswered and
    /// everything else answered, the link works and this firmware has no
    /// such parameter: its default (off; no options), and the values count
    /// as the autopilot's ([`ImuUpstream::absent`]).
    pub fn time_out(&mut self, now_us: u64) -> Option<ImuUpstream> {
        if self.resolved.is_some() || now_us.saturating_sub(self.started_us) < self.wait_us {
            return None;
        }
        // ENABLE (a notch the firmware lacks) and OPTS (ArduPilot 4.0 had
        // none): their defaults, 0, are what such a firmware does.
        let may_lack = |n: &str| NOTCH_PARAMS.iter().any(|p| p[0] == n || p[5] == n);
        let answered_any = self.params.iter().any(|(_, _, k)| k.is_some());
        let mut silent = self.params.iter().filter(|(_, _, k)| k.is_none());
        let absent_only = answered_any && silent.clone().all(|(n, _, _)| may_lack(n));
        let u = if absent_only {
            ImuUpstream {
                unanswered: None,
                absent: silent.next().map(|(n, _, _)| *n),
                ..self.values(UpstreamSource::Autopilot)
            }
        } else {
            self.values(UpstreamSource::AutopilotDefaults)
        };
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

    /// The motor counts follow MAVLink's MAV_TYPE numbers (the dialect's
    /// enum, not hand-copied numbers): a coaxial copter is 3, not 21 (a
    /// tilt-rotor VTOL, counted 4); a QuadPlane says fixed wing (4).
    #[test]
    fn motors_follow_the_dialects_vehicle_types() {
        use mavins_link::dialect::MavType as T;
        for (t, motors) in [
            (T::MAV_TYPE_QUADROTOR, 4),
            (T::MAV_TYPE_COAXIAL, 2),
            (T::MAV_TYPE_HELICOPTER, 1),
            (T::MAV_TYPE_TRICOPTER, 3),
            (T::MAV_TYPE_HEXAROTOR, 6),
            (T::MAV_TYPE_OCTOROTOR, 8),
            (T::MAV_TYPE_DECAROTOR, 10),
            (T::MAV_TYPE_DODECAROTOR, 12),
            (T::MAV_TYPE_VTOL_TAILSITTER_DUOROTOR, 2),
            (T::MAV_TYPE_VTOL_TILTROTOR, 4),
            (T::MAV_TYPE_FIXED_WING, 4),
        ] {
            assert_eq!(motors_of_mav_type(t as u8), motors, "{t:?}");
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

    /// The query of an ArduPilot of HEARTBEAT type `mav_type`, detected at
    /// 0, waiting at most 3 s.
    fn ardupilot_query(mav_type: u8) -> FilterQuery {
        FilterQuery::new(
            &ardupilot(mav_type),
            ImuLowPassSource::Auto,
            UpstreamImu::NONE,
            3.0,
            0,
        )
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
            [
                GYRO_FILTER_PARAM,
                ACCEL_FILTER_PARAM,
                "INS_HNTCH_ENABLE",
                "INS_HNTC2_ENABLE"
            ]
        );
        // Not again within the second.
        assert!(q.requests(1_500_000).is_empty());
        assert!(q.on_param_value(&value(GYRO_FILTER_PARAM, 80.0)));
        assert!(!q.on_param_value(&value("INS_GYRO_ROT", 1.0)));
        // A negative or sub-hertz cutoff is no answer.
        assert!(!q.on_param_value(&value(ACCEL_FILTER_PARAM, -5.0)));
        assert!(!q.on_param_value(&value(ACCEL_FILTER_PARAM, 1e-30)));
        assert!(q.on_param_value(&value("INS_HNTCH_ENABLE", 0.0)));
        // An enable that is neither 0 nor 1 is no answer.
        assert!(!q.on_param_value(&value("INS_HNTC2_ENABLE", 2.0)));
        assert_eq!(q.resolved(), None);
        assert_eq!(
            names(&q.requests(2_000_000)),
            [ACCEL_FILTER_PARAM, "INS_HNTC2_ENABLE"]
        );
        assert!(q.on_param_value(&value(ACCEL_FILTER_PARAM, 10.0)));
        assert_eq!(q.resolved(), None, "the second notch's enable is due");
        assert!(q.on_param_value(&value("INS_HNTC2_ENABLE", 0.0)));
        let c = q.resolved().expect("known");
        assert_eq!(c.upstream, UpstreamImu::lowpass(80.0, 10.0));
        assert_eq!(c.source, UpstreamSource::Autopilot);
        assert_eq!((c.unanswered, c.notches), (None, [None, None]));
        assert!(q.requests(3_000_000).is_empty());
        assert_eq!(q.time_out(10_000_000), None);
    }

    /// GIVEN an ArduCopter hexacopter with per-motor notches (ESC
    /// telemetry) on its first harmonic notch WHEN it answers THEN the
    /// notch's details are asked only once its ENABLE reads 1, and the gyro
    /// is re-stamped by their delay at ArduPilot's 1 kHz backend: 6 motors
    /// × 2 harmonics of 50 Hz, about 16 ms. GIVEN a detail that does not
    /// answer THEN its default, named in the warning.
    #[test]
    fn ardupilots_harmonic_notches_are_read_once_enabled_and_delay_the_gyro() {
        let mut q = ardupilot_query(13);
        assert_eq!(q.requests(0).len(), 4, "at detection");
        for (n, v) in [
            (GYRO_FILTER_PARAM, 20.0),
            (ACCEL_FILTER_PARAM, 20.0),
            ("INS_HNTCH_ENABLE", 1.0),
            ("INS_HNTC2_ENABLE", 0.0),
        ] {
            assert!(q.on_param_value(&value(n, v)), "{n}");
        }
        assert_eq!(q.resolved(), None);
        // The details go out at once, not a second after the first ask.
        assert_eq!(names(&q.requests(10_000)), &NOTCH_PARAMS[0][1..]);
        assert!(q.requests(20_000).is_empty());
        // Out of range: no answer.
        assert!(!q.on_param_value(&value("INS_HNTCH_ATT", 200.0)));
        assert!(!q.on_param_value(&value("INS_HNTCH_HMNCS", 2.5)));
        for (n, v) in [
            ("INS_HNTCH_FREQ", 50.0),
            ("INS_HNTCH_BW", 25.0),
            ("INS_HNTCH_ATT", 40.0),
            ("INS_HNTCH_HMNCS", 3.0),
            ("INS_HNTCH_OPTS", 2.0),
            ("INS_HNTCH_MODE", 3.0),
        ] {
            assert!(q.on_param_value(&value(n, v)), "{n}");
        }
        let c = q.resolved().expect("known");
        let want = HarmonicNotch::from_ardupilot_params(50.0, 25.0, 40.0, 3, 2, 3, 6);
        assert_eq!(want.sources, 6);
        assert_eq!(c.notches, [Some(want), None]);
        let d = c.upstream.gyro_notch_delay_s;
        println!("hexacopter per-motor notches: {:.2} ms", d * 1e3);
        assert_eq!(d, want.delay_s(ARDUPILOT_GYRO_BACKEND_HZ));
        assert!((0.014..0.018).contains(&d), "{d}");
        assert_eq!(q.value_in_force("INS_HNTCH_FREQ"), Some(50.0));
        assert_eq!(q.value_in_force("INS_HNTC2_FREQ"), None);

        // FREQ silent: ArduPilot's 80 Hz, and the warning names it.
        let mut q = ardupilot_query(2);
        for (n, v) in [
            (GYRO_FILTER_PARAM, 20.0),
            (ACCEL_FILTER_PARAM, 20.0),
            ("INS_HNTCH_ENABLE", 0.0),
            ("INS_HNTC2_ENABLE", 1.0),
            ("INS_HNTC2_BW", 40.0),
            ("INS_HNTC2_ATT", 40.0),
            ("INS_HNTC2_HMNCS", 3.0),
            ("INS_HNTC2_OPTS", 0.0),
            ("INS_HNTC2_MODE", 1.0),
        ] {
            assert!(q.on_param_value(&value(n, v)), "{n}");
        }
        let c = q.time_out(3_000_000).expect("timed out");
        assert_eq!(c.source, UpstreamSource::AutopilotDefaults);
        assert_eq!(c.notches, [None, Some(HarmonicNotch::ARDUPILOT_DEFAULT)]);
        assert_eq!(c.unanswered, Some("INS_HNTC2_FREQ"));
        let text = fallback_text(&c);
        println!("{text} ({} bytes)", text.len());
        assert!(
            text.len() <= 50 && text.contains("INS_HNTC2_FREQ"),
            "{text}"
        );
    }

    /// GIVEN ArduPilot 4.1 (no `INS_HNTC2_*`) WHEN everything but
    /// `INS_HNTC2_ENABLE` answers THEN after the wait that notch is taken
    /// as absent: off, the values the autopilot's, no warning; GIVEN a
    /// link that answers nothing THEN the defaults, with the warning.
    #[test]
    fn a_notch_the_firmware_does_not_have_is_off_without_a_warning() {
        let mut q = ardupilot_query(2);
        for (n, v) in [
            (GYRO_FILTER_PARAM, 20.0),
            (ACCEL_FILTER_PARAM, 20.0),
            ("INS_HNTCH_ENABLE", 0.0),
        ] {
            assert!(q.on_param_value(&value(n, v)), "{n}");
        }
        assert_eq!(q.time_out(2_999_999), None);
        let c = q.time_out(3_000_000).expect("timed out");
        assert_eq!(c.source, UpstreamSource::Autopilot);
        assert_eq!((c.unanswered, c.absent), (None, Some("INS_HNTC2_ENABLE")));
        assert_eq!(c.notches, [None, None]);
        assert_eq!(c.upstream, UpstreamImu::lowpass(20.0, 20.0));
        // Nothing answered: the defaults, and the warning's source.
        let mut q = ardupilot_query(2);
        let c = q.time_out(3_000_000).expect("timed out");
        assert_eq!(c.source, UpstreamSource::AutopilotDefaults);
        assert_eq!(c.absent, None);
    }

    /// GIVEN a notch's ENABLE read 1, then 0 (set off before the details
    /// answered) THEN its details are no longer waited for. GIVEN
    /// ArduPilot 4.0 (no `OPTS`) THEN a silent OPTS is its default.
    /// GIVEN IMU 1 streamed THEN a notch counts only with `OPTS` bit 3 (on
    /// every IMU; ArduPilot notches only the primary otherwise).
    #[test]
    fn notches_switched_off_missing_options_and_other_imus() {
        let q0 = || {
            let mut q = ardupilot_query(2);
            for (n, v) in [
                (GYRO_FILTER_PARAM, 20.0),
                (ACCEL_FILTER_PARAM, 20.0),
                ("INS_HNTC2_ENABLE", 0.0),
                ("INS_HNTCH_ENABLE", 1.0),
            ] {
                assert!(q.on_param_value(&value(n, v)), "{n}");
            }
            q
        };
        let mut q = q0();
        assert!(q.on_param_value(&value("INS_HNTCH_ENABLE", 0.0)));
        let c = q.resolved().expect("nothing left to wait for");
        assert_eq!(c.notches, [None, None]);

        let details = |q: &mut FilterQuery, opts: Option<f32>| {
            for (n, v) in [
                ("INS_HNTCH_FREQ", 80.0),
                ("INS_HNTCH_BW", 40.0),
                ("INS_HNTCH_ATT", 40.0),
                ("INS_HNTCH_HMNCS", 3.0),
                ("INS_HNTCH_MODE", 1.0),
            ] {
                assert!(q.on_param_value(&value(n, v)), "{n}");
            }
            if let Some(o) = opts {
                assert!(q.on_param_value(&value("INS_HNTCH_OPTS", o)));
            }
        };
        let mut q = q0();
        details(&mut q, None);
        let c = q.time_out(3_000_000).expect("timed out");
        assert_eq!(c.source, UpstreamSource::Autopilot);
        assert_eq!(c.absent, Some("INS_HNTCH_OPTS"));
        assert_eq!(c.notches, [Some(HarmonicNotch::ARDUPILOT_DEFAULT), None]);
        let default_ms = HarmonicNotch::ARDUPILOT_DEFAULT.delay_s(ARDUPILOT_GYRO_BACKEND_HZ);
        assert_eq!(c.upstream.gyro_notch_delay_s, default_ms);

        for (opts, counts) in [(0.0, false), (8.0, true)] {
            let mut q = q0().for_imu(1);
            details(&mut q, Some(opts));
            let c = q.resolved().expect("known");
            let want = if counts { default_ms } else { 0.0 };
            assert_eq!(c.upstream.gyro_notch_delay_s, want, "OPTS {opts}");
        }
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
        assert_eq!(c.unanswered, Some(GYRO_FILTER_PARAM));
        assert_eq!(c.notches, [None, None], "ArduPilot's default: off");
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
        assert_eq!(q.value_in_force(PX4_INTEGRATION_RATE_PARAM), Some(250.0));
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
        assert_eq!(q.value_in_force(GYRO_FILTER_PARAM), None);
        assert!(q.requests(0).is_empty());
        let configured = UpstreamImu {
            gyro_lowpass_hz: 40.0,
            accel_lowpass_hz: 20.0,
            integration_interval_s: 0.0025,
            gyro_notch_delay_s: 0.002,
        };
        for ap in [ardupilot(2), px4()] {
            let mut q = FilterQuery::new(&ap, ImuLowPassSource::Configured, configured, 3.0, 0);
            assert!(q.requests(0).is_empty());
            assert_eq!(
                q.resolved(),
                Some(ImuUpstream::known(configured, UpstreamSource::Configured))
            );
        }
    }
}
