//! Health for the GCS (pure): ESTIMATOR_STATUS contents, the
//! NAMED_VALUE_FLOAT list, the time-to-limit model, and STATUSTEXT events
//! with rate limiting. The names and their meaning are documented in
//! `docs/TELEMETRY.md`.

use mavins_core::estimator::{Health, Phase};
use mavins_link::dialect::MavSeverity;
use mavins_link::outbound::{EstimatorFlags, EstimatorStatus};
use serde::Serialize;

use crate::config::TelemetryConfig;

/// Standard gravity for the tilt term of the growth model, m/s².
const G_MPS2: f64 = 9.80665;
/// Longest time-to-limit reported, s.
pub const TTL_CAP_S: f64 = 3600.0;

/// What the telemetry is computed from at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Local time, µs.
    pub now_us: u64,
    /// The estimator's health (its horizontal σ calibrated by the virtual
    /// outages while dead reckoning).
    pub health: &'a Health,
    /// The filter's own horizontal 1σ (semi-major axis), m: `health`'s
    /// before the virtual outages widened it.
    pub own_sigma_pos_horiz_m: f64,
    /// Time since the last GPS message from the autopilot, s (∞: never).
    pub gps_age_s: f64,
    /// Delivered IMU rate, Hz.
    pub imu_rate_hz: f64,
    /// Delivered GPS rate, Hz.
    pub gps_rate_hz: f64,
    /// Autopilot reboots detected so far.
    pub reboots: u64,
    /// IMU / GPS messages rejected by the decoder so far (non-finite, out of range).
    pub sensor_rejects: u64,
    /// The autopilot has been detected.
    pub autopilot_seen: bool,
}

/// ESTIMATOR_STATUS from the health, with MAVLink's meaning: attitude and
/// velocity flags while navigating; the horizontal position flags while
/// navigating *and* the 1σ horizontal error is below `limit_sigma_h_m`; the
/// "predicted" flags while aligning or navigating; GPS glitch while a GPS
/// position or velocity is being rejected; accelerometer error when sensor
/// messages were rejected since the last report (`sensor_fault`). Accuracy
/// fields are the 1σ position errors (NaN while not navigating).
pub fn estimator_status(
    h: &Health,
    time_usec: u64,
    limit_sigma_h_m: f64,
    sensor_fault: bool,
) -> EstimatorStatus {
    let running = h.phase == Phase::Running;
    let pos_ok = running && h.sigma_pos_horiz_m < limit_sigma_h_m;
    let finite_or_nan = |v: f64| {
        if running && v.is_finite() {
            v
        } else {
            f64::NAN
        }
    };
    EstimatorStatus {
        time_usec,
        vel_ratio: h.vel_test_ratio,
        pos_horiz_ratio: h.pos_horiz_test_ratio,
        pos_vert_ratio: h.pos_vert_test_ratio,
        pos_horiz_accuracy_m: finite_or_nan(h.sigma_pos_horiz_m),
        pos_vert_accuracy_m: finite_or_nan(h.sigma_pos_vert_m),
        flags: EstimatorFlags {
            attitude: running,
            velocity_horiz: running,
            velocity_vert: running,
            pos_horiz_rel: pos_ok,
            pos_horiz_abs: pos_ok,
            pos_vert_abs: running,
            pred_pos_horiz_rel: h.phase != Phase::WaitingForGps,
            pred_pos_horiz_abs: h.phase != Phase::WaitingForGps,
            gps_glitch: h.faults.gps_pos_rejected || h.faults.gps_vel_rejected,
            accel_error: sensor_fault,
        },
    }
}

/// Time until the 1σ horizontal error reaches `limit_m` if no GPS is fused
/// from now on, s: the growth model `σ(τ) = σ_h + σ_vh τ + ½ (g σ_tilt + b) τ²`
/// with the current horizontal position and velocity σ's, the larger tilt σ
/// and the accelerometer bias magnitude `b`, its growth terms scaled by
/// `√κ` (`outage_sigma_factor`, the virtual outages' widening of the
/// variance growth; 1 without). 0 when already at or over the limit;
/// capped at [`TTL_CAP_S`]; NaN while not navigating.
pub fn time_to_limit_s(h: &Health, limit_m: f64) -> f64 {
    if h.phase != Phase::Running || !h.sigma_pos_horiz_m.is_finite() {
        return f64::NAN;
    }
    let s0 = h.sigma_pos_horiz_m;
    if s0 >= limit_m {
        return 0.0;
    }
    let widen = if h.outage_sigma_factor.is_finite() {
        h.outage_sigma_factor.max(1.0).sqrt()
    } else {
        1.0
    };
    let v = h.sigma_vel_horiz_mps.max(0.0) * widen;
    let tilt = h.sigma_att_rad.x.max(h.sigma_att_rad.y).max(0.0);
    let a = 0.5 * (G_MPS2 * tilt + h.accel_bias_mps2.xy().norm()) * widen;
    let r = limit_m - s0;
    // a τ² + v τ − r = 0, positive root.
    let tau = if a > 1e-12 {
        (-v + (v * v + 4.0 * a * r).sqrt()) / (2.0 * a)
    } else if v > 1e-12 {
        r / v
    } else {
        TTL_CAP_S
    };
    tau.clamp(0.0, TTL_CAP_S)
}

/// The NAMED_VALUE_FLOAT names, in send order, with their meaning (also in
/// `docs/TELEMETRY.md`). Every name is ≤ 10 characters.
pub const NAMED_VALUES: [(&str, &str); 19] = [
    ("PHASE", "0 waiting for GPS, 1 aligning, 2 navigating"),
    (
        "GPS_LOSS_S",
        "time since the last fused GPS measurement, s (-1 before the first)",
    ),
    (
        "DR",
        "dead reckoning (no GPS fused within the timeout): 1, else 0",
    ),
    (
        "SIG_H_M",
        "1-sigma horizontal position error (semi-major axis), m",
    ),
    ("SIG_V_M", "1-sigma vertical position error, m"),
    ("SIG_VH_MS", "1-sigma horizontal velocity error, m/s"),
    ("HDG_SIG_D", "1-sigma heading error, deg"),
    (
        "TTL_S",
        "time until SIG_H_M reaches the limit without GPS, s (NaN: not navigating)",
    ),
    (
        "NIS",
        "normalised innovation squared of the last GPS fusion",
    ),
    ("LAT_POS_MS", "estimated GPS position latency, ms"),
    ("LAT_VEL_MS", "estimated GPS velocity latency, ms"),
    ("IMU_HZ", "delivered IMU message rate, Hz"),
    ("GPS_HZ", "delivered GPS message rate, Hz"),
    (
        "RESETS",
        "estimator resets so far (ODOMETRY reset_counter before wrapping)",
    ),
    ("REBOOTS", "autopilot reboots detected so far"),
    (
        "OBS_HDG",
        "heading learnt over the observability window: posterior/prior variance ratio, 1 = not learnt (straight flight), near 0 = well learnt",
    ),
    (
        "IM_ACC",
        "innovation matching: horizontal velocity noise the filter added because the GPS innovations showed it missing, m/s2/sqrt(Hz) (0 = they agree with its covariance)",
    ),
    (
        "DR_KAPPA",
        "virtual outages: factor on the dead-reckoned horizontal variance growth (1 = the filter's own covariance held; SIG_H_M and TTL_S include it)",
    ),
    (
        "SIG_H_OWN",
        "the filter's own 1-sigma horizontal position error before the virtual outages widened it (= SIG_H_M with GPS), m",
    ),
];

/// The NAMED_VALUE_FLOAT values for `s`, in [`NAMED_VALUES`] order.
pub fn named_values(s: &Snapshot<'_>, limit_sigma_h_m: f64) -> Vec<(&'static str, f32)> {
    let h = s.health;
    let phase = match h.phase {
        Phase::WaitingForGps => 0.0,
        Phase::Aligning => 1.0,
        Phase::Running => 2.0,
    };
    let gps_loss = if h.time_since_gps_fusion_s.is_finite() {
        h.time_since_gps_fusion_s
    } else {
        -1.0
    };
    let values = [
        phase,
        gps_loss,
        if h.dead_reckoning { 1.0 } else { 0.0 },
        h.sigma_pos_horiz_m,
        h.sigma_pos_vert_m,
        h.sigma_vel_horiz_mps,
        h.sigma_att_rad.z.to_degrees(),
        time_to_limit_s(h, limit_sigma_h_m),
        h.nis,
        h.gps_pos_latency_s * 1e3,
        h.gps_vel_latency_s * 1e3,
        s.imu_rate_hz,
        s.gps_rate_hz,
        h.counters.reset_total() as f64,
        s.reboots as f64,
        h.observability.heading,
        h.innovation_matched_accel_noise,
        h.outage_sigma_factor,
        s.own_sigma_pos_horiz_m,
    ];
    NAMED_VALUES
        .iter()
        .zip(values)
        .map(|(&(name, _), v)| (name, if v.is_finite() { v as f32 } else { f32::NAN }))
        .collect()
}

/// Kinds of STATUSTEXT event (each kind is rate-limited on its own).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum EventKind {
    /// No GPS message for `gps_lost_after_s`.
    GpsLost,
    /// GPS messages again.
    GpsBack,
    /// The estimator started dead reckoning.
    DeadReckoning,
    /// GPS fused again after dead reckoning.
    DeadReckoningEnd,
    /// σ_h above the near fraction of the limit.
    LimitNear,
    /// σ_h above the limit.
    LimitExceeded,
    /// A GPS glitch was rejected (position reset).
    GlitchRejected,
    /// Sensor data rejected / IMU rate low.
    SensorFault,
    /// Autopilot reboot detected.
    Reboot,
    /// The estimator aligned and navigates.
    Navigating,
    /// The estimator restarted (numerical trouble, long IMU gap).
    EstimatorRestart,
    /// A stream delivers less than asked.
    RateLow,
    /// A testing maneuver is advised ([`crate::advice`]).
    Maneuver,
    /// Fly mode started, finished or aborted a manoeuvre ([`crate::fly`]).
    Fly,
    /// Fly mode refused to start one (rate-limited: repeats with the advice).
    FlyRefused,
    /// The estimator's gyro-bias step test started failing (its own kind,
    /// so that a sensor fault in the same seconds does not rate-limit it
    /// away).
    GyroBiasStep,
    /// A set-up problem found when the autopilot is detected (a link too
    /// slow for the streams, an output the autopilot ignores).
    Setup,
}

/// One STATUSTEXT event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Kind.
    pub kind: EventKind,
    /// Severity.
    pub severity: MavSeverity,
    /// Text (≤ 50 bytes).
    pub text: String,
}

/// Turns health transitions into rate-limited STATUSTEXT events.
#[derive(Debug, Clone)]
pub struct EventMonitor {
    cfg: TelemetryConfig,
    last_sent: std::collections::HashMap<EventKind, u64>,
    gps_lost: bool,
    dead_reckoning: bool,
    dr_since_us: u64,
    gps_lost_since_us: u64,
    near: bool,
    exceeded: bool,
    pos_resets: u64,
    filter_resets: u64,
    sensor_rejects: u64,
    imu_rate_low: bool,
    gyro_bias_steps: u64,
    reboots: u64,
    running: bool,
    suppressed: u64,
}

impl EventMonitor {
    /// A monitor with `cfg`'s limits and rate limit.
    pub fn new(cfg: TelemetryConfig) -> Self {
        Self {
            cfg,
            last_sent: Default::default(),
            gps_lost: false,
            dead_reckoning: false,
            dr_since_us: 0,
            gps_lost_since_us: 0,
            near: false,
            exceeded: false,
            pos_resets: 0,
            filter_resets: 0,
            sensor_rejects: 0,
            imu_rate_low: false,
            gyro_bias_steps: 0,
            reboots: 0,
            running: false,
            suppressed: 0,
        }
    }

    /// Events suppressed by the rate limit so far.
    pub fn suppressed(&self) -> u64 {
        self.suppressed
    }

    /// Passes an event through the rate limit; `None` when suppressed.
    pub fn limit(&mut self, now_us: u64, ev: Event) -> Option<Event> {
        let min_us = (self.cfg.statustext_min_interval_s * 1e6) as u64;
        if let Some(&t) = self.last_sent.get(&ev.kind) {
            if now_us.saturating_sub(t) < min_us {
                self.suppressed += 1;
                return None;
            }
        }
        self.last_sent.insert(ev.kind, now_us);
        Some(ev)
    }

    /// The events since the last call (already rate-limited).
    pub fn update(&mut self, s: &Snapshot<'_>) -> Vec<Event> {
        use MavSeverity::*;
        let h = s.health;
        let mut evs = Vec::new();
        let mut push = |kind, severity, text: String| {
            evs.push(Event {
                kind,
                severity,
                text,
            })
        };
        let lost = s.autopilot_seen && s.gps_age_s > self.cfg.gps_lost_after_s;
        if lost && !self.gps_lost {
            self.gps_lost_since_us = s.now_us;
            push(
                EventKind::GpsLost,
                MAV_SEVERITY_WARNING,
                "INS: GPS lost".into(),
            );
        } else if !lost && self.gps_lost {
            let d = s.now_us.saturating_sub(self.gps_lost_since_us) as f64 * 1e-6;
            push(
                EventKind::GpsBack,
                MAV_SEVERITY_INFO,
                format!("INS: GPS back after {d:.1} s"),
            );
        }
        self.gps_lost = lost;
        let running = h.phase == Phase::Running;
        if running && !self.running {
            push(
                EventKind::Navigating,
                MAV_SEVERITY_INFO,
                "INS: aligned, navigating".into(),
            );
        }
        self.running = running;
        let dr = running && h.dead_reckoning;
        if dr && !self.dead_reckoning {
            self.dr_since_us = s.now_us;
            push(
                EventKind::DeadReckoning,
                MAV_SEVERITY_WARNING,
                format!("INS: dead reckoning, sigma_h {:.1} m", h.sigma_pos_horiz_m),
            );
        } else if !dr && self.dead_reckoning && running {
            let d = s.now_us.saturating_sub(self.dr_since_us) as f64 * 1e-6;
            push(
                EventKind::DeadReckoningEnd,
                MAV_SEVERITY_INFO,
                format!("INS: GPS fused again after {d:.1} s"),
            );
        }
        self.dead_reckoning = dr;
        let limit = self.cfg.limit_sigma_h_m;
        let sig = h.sigma_pos_horiz_m;
        let exceeded = running && sig > limit;
        let near = running && sig > self.cfg.near_fraction * limit;
        if exceeded && !self.exceeded {
            push(
                EventKind::LimitExceeded,
                MAV_SEVERITY_CRITICAL,
                format!("INS: sigma_h {sig:.1} m > limit {limit:.0} m"),
            );
        } else if near && !self.near && !exceeded {
            push(
                EventKind::LimitNear,
                MAV_SEVERITY_WARNING,
                format!("INS: sigma_h {sig:.1} m near limit {limit:.0} m"),
            );
        }
        self.exceeded = exceeded;
        self.near = near;
        let c = &h.counters;
        if c.pos_resets > self.pos_resets {
            push(
                EventKind::GlitchRejected,
                MAV_SEVERITY_WARNING,
                format!("INS: GPS glitch rejected, pos reset #{}", c.pos_resets),
            );
        }
        self.pos_resets = c.pos_resets;
        if c.filter_resets > self.filter_resets {
            push(
                EventKind::EstimatorRestart,
                MAV_SEVERITY_ERROR,
                format!("INS: filter restarted (#{})", c.filter_resets),
            );
        }
        self.filter_resets = c.filter_resets;
        if s.sensor_rejects > self.sensor_rejects {
            push(
                EventKind::SensorFault,
                MAV_SEVERITY_WARNING,
                format!(
                    "INS: sensor fault, {} bad samples",
                    s.sensor_rejects - self.sensor_rejects
                ),
            );
        }
        self.sensor_rejects = s.sensor_rejects;
        let low = h.faults.imu_rate_low;
        if low && !self.imu_rate_low {
            push(
                EventKind::SensorFault,
                MAV_SEVERITY_WARNING,
                format!("INS: sensor fault, IMU rate {:.0} Hz", h.imu_rate_hz),
            );
        }
        self.imu_rate_low = low;
        if c.gyro_bias_steps > self.gyro_bias_steps {
            push(
                EventKind::GyroBiasStep,
                MAV_SEVERITY_WARNING,
                format!("INS: gyro bias step detected (#{})", c.gyro_bias_steps),
            );
        }
        self.gyro_bias_steps = c.gyro_bias_steps;
        if s.reboots > self.reboots {
            push(
                EventKind::Reboot,
                MAV_SEVERITY_WARNING,
                "INS: autopilot reboot detected".into(),
            );
        }
        self.reboots = s.reboots;
        let now = s.now_us;
        evs.into_iter().filter_map(|e| self.limit(now, e)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn running_health() -> Health {
        Health {
            phase: Phase::Running,
            sigma_pos_horiz_m: 1.0,
            sigma_pos_vert_m: 2.0,
            sigma_vel_horiz_mps: 0.1,
            sigma_vel_vert_mps: 0.2,
            sigma_att_rad: Vector3::new(0.01, 0.01, 0.05),
            time_since_gps_fusion_s: 0.1,
            ..Health::default()
        }
    }

    fn snap(h: &Health, now_us: u64) -> Snapshot<'_> {
        Snapshot {
            now_us,
            health: h,
            own_sigma_pos_horiz_m: h.sigma_pos_horiz_m,
            gps_age_s: 0.1,
            imu_rate_hz: 200.0,
            gps_rate_hz: 5.0,
            reboots: 0,
            sensor_rejects: 0,
            autopilot_seen: true,
        }
    }

    #[test]
    fn names_fit_mavlink() {
        for (name, _) in NAMED_VALUES {
            assert!(name.len() <= 10 && !name.is_empty(), "{name}");
            assert!(mavins_link::outbound::named_value_float(0, name, 0.0).is_ok());
        }
        let h = running_health();
        let v = named_values(&snap(&h, 0), 10.0);
        assert_eq!(v.len(), NAMED_VALUES.len());
        assert_eq!(v[0], ("PHASE", 2.0));
        assert_eq!(v[3], ("SIG_H_M", 1.0));
        assert!((v[6].1 - 0.05f32.to_degrees()).abs() < 1e-4);
        let w = named_values(&snap(&Health::default(), 0), 10.0);
        assert_eq!(w[1], ("GPS_LOSS_S", -1.0));
        assert!(w[7].1.is_nan(), "TTL NaN while not navigating");
    }

    #[test]
    fn time_to_limit_follows_the_growth_model() {
        let mut h = running_health();
        // σ(τ) = 1 + 0.1 τ + ½ (g 0.01) τ²; limit 10.
        let tau = time_to_limit_s(&h, 10.0);
        let a = 0.5 * G_MPS2 * 0.01;
        assert!(
            (1.0 + 0.1 * tau + a * tau * tau - 10.0).abs() < 1e-9,
            "{tau}"
        );
        h.sigma_pos_horiz_m = 12.0;
        assert_eq!(time_to_limit_s(&h, 10.0), 0.0);
        h.sigma_pos_horiz_m = 1.0;
        h.sigma_vel_horiz_mps = 0.0;
        h.sigma_att_rad = Vector3::zeros();
        assert_eq!(time_to_limit_s(&h, 10.0), TTL_CAP_S);
    }

    #[test]
    fn estimator_status_flags() {
        let h = running_health();
        let s = estimator_status(&h, 5, 10.0, false);
        assert!(s.flags.attitude && s.flags.pos_horiz_abs && !s.flags.gps_glitch);
        assert_eq!(s.pos_horiz_accuracy_m, 1.0);
        let mut far = h;
        far.sigma_pos_horiz_m = 20.0;
        let s = estimator_status(&far, 5, 10.0, true);
        assert!(s.flags.attitude && !s.flags.pos_horiz_abs && s.flags.accel_error);
        let s = estimator_status(&Health::default(), 5, 10.0, false);
        assert_eq!(s.flags.bits(), 0);
        assert!(s.pos_horiz_accuracy_m.is_nan());
    }

    /// GIVEN a running filter WHEN its gyro-bias step counter rises in the
    /// same update as a sensor fault THEN both warnings go out (their own
    /// kinds: neither rate-limits the other), the bias step's fits a
    /// STATUSTEXT, and not again while the counter holds.
    #[test]
    fn a_gyro_bias_step_is_reported_once() {
        let mut m = EventMonitor::new(TelemetryConfig::default());
        let mut h = running_health();
        m.update(&snap(&h, 0));
        h.counters.gyro_bias_steps = 1;
        let mut s = snap(&h, 20_000_000);
        s.sensor_rejects = 3;
        let evs = m.update(&s);
        let kinds: Vec<_> = evs.iter().map(|e| e.kind).collect();
        assert_eq!(
            kinds,
            [EventKind::SensorFault, EventKind::GyroBiasStep],
            "{evs:?}"
        );
        let evs: Vec<_> = evs.into_iter().skip(1).collect();
        assert_eq!(evs[0].severity, MavSeverity::MAV_SEVERITY_WARNING);
        assert_eq!(evs[0].text, "INS: gyro bias step detected (#1)");
        assert!(evs[0].text.len() <= 50);
        assert!(m.update(&snap(&h, 40_000_000)).is_empty());
    }

    #[test]
    #[allow(deprecated)]
    fn events_fire_on_edges_and_are_rate_limited() {
        let mut m = EventMonitor::new(TelemetryConfig::default());
        let mut h = running_health();
        let evs = m.update(&snap(&h, 0));
        assert_eq!(evs.len(), 1);
        assert_eq!(evs[0].kind, EventKind::Navigating);
        // GPS stops: lost, then dead reckoning, then σ grows past near and limit.
        fn lost(h: &Health) -> Snapshot<'_> {
            let mut s = snap(h, 1_000_000);
            s.gps_age_s = 2.0;
            s
        }
        let evs = m.update(&lost(&h));
        assert_eq!(evs[0].kind, EventKind::GpsLost);
        h.dead_reckoning = true;
        h.sigma_pos_horiz_m = 8.5;
        let evs = m.update(&lost(&h));
        let kinds: Vec<_> = evs.iter().map(|e| e.kind).collect();
        assert_eq!(kinds, vec![EventKind::DeadReckoning, EventKind::LimitNear]);
        h.sigma_pos_horiz_m = 11.0;
        let evs = m.update(&lost(&h));
        assert_eq!(evs[0].kind, EventKind::LimitExceeded);
        assert_eq!(evs[0].severity, MavSeverity::MAV_SEVERITY_CRITICAL);
        // GPS back; a glitch rejected; a reboot.
        h.dead_reckoning = false;
        h.sigma_pos_horiz_m = 1.0;
        h.counters.pos_resets = 1;
        let mut s2 = snap(&h, 20_000_000);
        s2.reboots = 1;
        let kinds: Vec<_> = m.update(&s2).iter().map(|e| e.kind).collect();
        assert!(kinds.contains(&EventKind::GpsBack), "{kinds:?}");
        assert!(kinds.contains(&EventKind::DeadReckoningEnd));
        assert!(kinds.contains(&EventKind::GlitchRejected));
        assert!(kinds.contains(&EventKind::Reboot));
        for e in m.update(&s2) {
            assert!(e.text.len() <= 50);
        }
        // A second glitch within 5 s is suppressed.
        h.counters.pos_resets = 2;
        let evs = m.update(&snap(&h, 21_000_000));
        assert!(evs.is_empty(), "{evs:?}");
        assert_eq!(m.suppressed(), 1);
    }
}
