//! [`HealthTracker`]: the pure (sans-I/O) core of the side-car.
//!
//! Fed decoded MAVLink observations ([`mavins_link::gcs::Observed`]) with
//! the local receive time `t_s` (seconds, any monotonic origin; the caller
//! owns the clock), it keeps per vehicle (system id) the state of our
//! onboard estimator (component 191 by default) and of the autopilot's own
//! EKF, detects GPS outages, fits the 1σ growth, predicts the time to the
//! limit, judges the filter's honesty at GPS return and queues [`Alert`]s.
//! [`HealthTracker::tick`] advances time without a message (timeouts).
//!
//! Everything is bounded: vehicles, components per vehicle, histories,
//! outage samples (decimated), events, outages kept.

use std::collections::{BTreeMap, VecDeque};

use mavins_link::gcs::{Observation, Observed, Severity, MAV_TYPE_ONBOARD_CONTROLLER};
use serde::Serialize;

use crate::fit::{fit_growth, GrowthFit};
use crate::honesty::{max2_chi2_quantile, normalised_jump_sq, verdict, Verdict};

/// Tracker settings. `Default` gives the documented defaults.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackerConfig {
    /// Horizontal 1σ limit, m (10).
    pub limit_m: f64,
    /// Warn when the fitted model predicts the limit within this time, s (20).
    pub warn_lead_s: f64,
    /// Also warn when σ passes this fraction of the limit (0.8).
    pub near_fraction: f64,
    /// GPS counts as lost when `GPS_LOSS_S` (time since the last fused GPS)
    /// exceeds this, s (0.5; a 5 Hz receiver normally reads ≤ 0.25).
    pub gps_loss_threshold_s: f64,
    /// The onboard estimator's position innovation gate, σ (its
    /// `estimator.gps.pos_gate_sigma`, 5): turns test ratios into `ν²/S`.
    pub gate_sigma: f64,
    /// Probability of the honesty test (0.99): see [`crate::honesty`].
    pub honesty_probability: f64,
    /// After GPS returns, the first new horizontal test ratio reported within
    /// this window is the jump, s (1). (Set the onboard's
    /// `telemetry.estimator_status_hz` above the GPS rate so that every
    /// fusion is reported.)
    pub jump_window_s: f64,
    /// The component id of our onboard estimator (191).
    pub onboard_component_id: u8,
    /// Shortest interval between two alerts of the same kind for one vehicle, s (5).
    pub alert_min_interval_s: f64,
    /// The onboard component counts as silent after this long without a message, s (3).
    pub silent_after_s: f64,
    /// Autopilot GPS_RAW_INT counts as stalled after this long without one, s (1).
    pub autopilot_gps_stall_s: f64,
    /// Seconds into an outage at which the TTL prediction is scored (10).
    pub ttl_check_at_s: f64,
    /// Most vehicles tracked (16).
    pub max_vehicles: usize,
    /// Most components kept per vehicle (16).
    pub max_components: usize,
    /// Most σ / ratio history samples kept per vehicle (1200: 10 min at 2 Hz).
    pub max_history: usize,
    /// Most σ samples kept per outage; beyond, every other one is dropped (2048).
    pub max_outage_samples: usize,
    /// Most events kept per vehicle (200).
    pub max_events: usize,
    /// Most finished outages kept per vehicle (32).
    pub max_outages: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            limit_m: 10.0,
            warn_lead_s: 20.0,
            near_fraction: 0.8,
            gps_loss_threshold_s: 0.5,
            gate_sigma: 5.0,
            honesty_probability: 0.99,
            jump_window_s: 1.0,
            onboard_component_id: 191,
            alert_min_interval_s: 5.0,
            silent_after_s: 3.0,
            autopilot_gps_stall_s: 1.0,
            ttl_check_at_s: 10.0,
            max_vehicles: 16,
            max_components: 16,
            max_history: 1200,
            max_outage_samples: 2048,
            max_events: 200,
            max_outages: 32,
        }
    }
}

/// What an alert is about (the rate limit is per vehicle and kind).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlertKind {
    /// GPS lost: outage started.
    OutageStart,
    /// The limit will be passed soon (or σ is near it).
    LimitSoon,
    /// σ passed the limit.
    LimitExceeded,
    /// GPS back: outage ended.
    OutageEnd,
    /// Verdict at GPS return: honest.
    Honest,
    /// Verdict at GPS return: over-confident.
    OverConfident,
    /// Our onboard estimator went silent.
    OnboardSilent,
    /// An innovation test ratio turned red (≥ 0.8).
    RatioHigh,
}

/// An alert for the terminal and the GCS link.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Alert {
    /// Local time, s.
    pub t_s: f64,
    /// Vehicle.
    pub system_id: u8,
    /// Kind.
    pub kind: AlertKind,
    /// Severity (as STATUSTEXT).
    pub severity: Severity,
    /// Text, ≤ 50 bytes, starting `GCS:`.
    pub text: String,
}

/// Prefix of every alert text (and how the tracker recognises its own echo).
pub const ALERT_PREFIX: &str = "GCS:";

/// An entry of a vehicle's event log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// Local time, s.
    pub t_s: f64,
    /// Severity.
    pub severity: Severity,
    /// Who said it: `onboard`, `autopilot`, `gcs` or `comp N`.
    pub source: String,
    /// Text.
    pub text: String,
}

/// Mission Planner's colour bands for innovation test ratios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RatioBand {
    /// < 0.5.
    Green,
    /// 0.5 – 0.8.
    Amber,
    /// ≥ 0.8.
    Red,
}

/// The band of a test ratio (NaN counts as green: not measured).
pub fn ratio_band(r: f64) -> RatioBand {
    if r >= 0.8 {
        RatioBand::Red
    } else if r >= 0.5 {
        RatioBand::Amber
    } else {
        RatioBand::Green
    }
}

/// Innovation test ratios (1 = at the rejection gate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ratios {
    /// Velocity.
    pub vel: f64,
    /// Horizontal position.
    pub pos_h: f64,
    /// Vertical position / height.
    pub pos_v: f64,
    /// Compass (autopilot only; NaN otherwise).
    pub mag: f64,
}

impl Default for Ratios {
    fn default() -> Self {
        Self {
            vel: f64::NAN,
            pos_h: f64::NAN,
            pos_v: f64::NAN,
            mag: f64::NAN,
        }
    }
}

/// Our onboard estimator's latest report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OnboardState {
    /// Last message from it, local s.
    pub last_seen_s: f64,
    /// `PHASE`: 0 waiting for GPS, 1 aligning, 2 navigating (NaN: unknown).
    pub phase: f64,
    /// `GPS_LOSS_S`, s.
    pub gps_loss_s: f64,
    /// `DR` (dead reckoning).
    pub dead_reckoning: bool,
    /// 1σ horizontal position, m.
    pub sigma_h_m: f64,
    /// 1σ vertical position, m.
    pub sigma_v_m: f64,
    /// 1σ horizontal velocity, m/s.
    pub sigma_vh_mps: f64,
    /// 1σ heading, deg.
    pub heading_sigma_deg: f64,
    /// The onboard's own time to limit (`TTL_S`), s.
    pub ttl_onboard_s: f64,
    /// `NIS` of the last GPS fusion.
    pub nis: f64,
    /// Test ratios from ESTIMATOR_STATUS.
    pub ratios: Ratios,
    /// HEARTBEAT `system_status`.
    pub system_status: u8,
    /// `OBS_HDG`: the heading's posterior/prior variance ratio over the
    /// onboard observability window (1: not learnt; NaN: not reported).
    pub heading_learnt_ratio: f64,
    /// `IM_ACC`: the velocity noise the onboard filter added from its
    /// innovations, m/s²/√Hz (0: its covariance agrees with the GPS; NaN:
    /// not reported).
    pub innovation_matched_accel_noise: f64,
    /// `DR_KAPPA`: the factor the onboard's virtual outages put on its
    /// dead-reckoned variance growth (1: its covariance held on this
    /// vehicle's data; NaN: not reported). `SIG_H_M` includes it.
    pub outage_sigma_factor: f64,
    /// `SIG_H_OWN`: the onboard filter's own horizontal 1σ before that
    /// widening, m (NaN: not reported).
    pub sigma_h_own_m: f64,
    /// The latest testing maneuver advised (`INS: try …`, `MNV_GAIN`).
    pub advice: Option<ManeuverAdvice>,
    /// What `--maneuvers fly` last said of a manoeuvre it flies (`INS:
    /// flying …`, `INS: … done, hold`, `INS: maneuver aborted …`).
    pub fly: Option<FlyReport>,
}

/// A manoeuvre flown by the onboard (`--maneuvers fly`), as its
/// STATUSTEXTs tell it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlyReport {
    /// When the STATUSTEXT arrived, local s.
    pub t_s: f64,
    /// What happened.
    pub state: FlyState,
}

/// The state of a flown manoeuvre.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum FlyState {
    /// Started (`INS: flying S-turns 45 deg 13s`): the name and duration
    /// as sent (`S-turns 45 deg 13s`).
    Flying(String),
    /// Flown to its end and handed back (`INS: S-turns 45 deg done, hold`).
    Done(String),
    /// Stopped (`INS: maneuver aborted (tracking): 23 m off plan`): the
    /// reason as sent (`(tracking): 23 m off plan`).
    Aborted(String),
}

impl FlyState {
    /// A started manoeuvre's duration, s, from its text's `… 13s` end.
    pub fn duration_s(&self) -> Option<f64> {
        let Self::Flying(w) = self else {
            return None;
        };
        w.rsplit(' ')
            .next()
            .and_then(|d| d.strip_suffix('s'))
            .and_then(|d| d.parse::<f64>().ok())
            .filter(|d| d.is_finite() && *d >= 0.0)
    }

    /// The state a STATUSTEXT of the onboard announces, if any.
    pub fn from_statustext(text: &str) -> Option<Self> {
        if let Some(what) = text.strip_prefix("INS: flying ") {
            return Some(Self::Flying(what.to_string()));
        }
        if let Some(why) = text.strip_prefix("INS: maneuver aborted ") {
            return Some(Self::Aborted(why.to_string()));
        }
        text.strip_prefix("INS: ")
            .and_then(|t| t.strip_suffix(" done, hold"))
            .map(|what| Self::Done(what.to_string()))
    }
}

/// A testing maneuver the onboard estimator advised.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ManeuverAdvice {
    /// When it arrived, local s.
    pub t_s: f64,
    /// What to fly (the STATUSTEXT after `INS: try `).
    pub what: String,
    /// Information it would give the weak states, nats/s (`MNV_GAIN`; NaN
    /// until it arrives).
    pub gain_per_s: f64,
}

impl Default for OnboardState {
    fn default() -> Self {
        Self {
            last_seen_s: f64::NAN,
            phase: f64::NAN,
            gps_loss_s: f64::NAN,
            dead_reckoning: false,
            sigma_h_m: f64::NAN,
            sigma_v_m: f64::NAN,
            sigma_vh_mps: f64::NAN,
            heading_sigma_deg: f64::NAN,
            ttl_onboard_s: f64::NAN,
            nis: f64::NAN,
            ratios: Ratios::default(),
            heading_learnt_ratio: f64::NAN,
            innovation_matched_accel_noise: f64::NAN,
            outage_sigma_factor: f64::NAN,
            sigma_h_own_m: f64::NAN,
            advice: None,
            fly: None,
            system_status: 0,
        }
    }
}

/// The autopilot's latest report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AutopilotState {
    /// Last message from it, local s.
    pub last_seen_s: f64,
    /// `MAV_AUTOPILOT` (3 ArduPilot, 12 PX4).
    pub autopilot: u8,
    /// Test ratios of its EKF (EKF_STATUS_REPORT or ESTIMATOR_STATUS).
    pub ratios: Ratios,
    /// Its 1σ horizontal accuracy (ESTIMATOR_STATUS, PX4), m.
    pub sigma_h_m: f64,
    /// GPS fix type (GPS_RAW_INT).
    pub gps_fix: u8,
    /// Satellites (GPS_RAW_INT).
    pub satellites: u8,
    /// Last GPS_RAW_INT, local s.
    pub gps_last_s: f64,
    /// GPS_RAW_INT messages seen.
    pub gps_messages: u64,
}

impl Default for AutopilotState {
    fn default() -> Self {
        Self {
            last_seen_s: f64::NAN,
            autopilot: 0,
            ratios: Ratios::default(),
            sigma_h_m: f64::NAN,
            gps_fix: 0,
            satellites: 0,
            gps_last_s: f64::NAN,
            gps_messages: 0,
        }
    }
}

/// A component seen on a vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Component {
    /// Last message, local s.
    pub last_seen_s: f64,
    /// HEARTBEAT `MAV_TYPE` (0 until one arrives).
    pub mav_type: u8,
    /// Messages the tracker used from it.
    pub messages: u64,
}

/// How an outage was detected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DetectedBy {
    /// `GPS_LOSS_S` above the threshold.
    GpsLossS,
    /// `DR` = 1.
    DeadReckoning,
    /// An `INS: GPS lost` / `INS: dead reckoning` STATUSTEXT.
    StatusText,
    /// The autopilot's GPS_RAW_INT lost its 3-D fix or stopped.
    AutopilotGps,
}

/// One σ sample: local time, s; horizontal and vertical 1σ, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SigmaSample {
    /// Local time, s.
    pub t_s: f64,
    /// 1σ horizontal, m.
    pub h_m: f64,
    /// 1σ vertical, m (NaN: not reported with this sample).
    pub v_m: f64,
}

/// One innovation sample after a GPS fusion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NisSample {
    /// Local time, s.
    pub t_s: f64,
    /// `NIS`.
    pub nis: f64,
}

/// The jump at GPS return and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Jump {
    /// Horizontal test ratio of the first fusion after GPS returned.
    pub pos_horiz_ratio: f64,
    /// `z² = gate² · ratio`: the jump normalised by its predicted variance.
    pub z_sq: f64,
    /// The threshold (χ² quantile) it was compared with.
    pub threshold: f64,
    /// The predicted 1σ horizontal at GPS return, m.
    pub predicted_sigma_m: f64,
    /// The jump in metres, ≈ `z · σ_own` (the GPS noise is small beside σ
    /// after an outage), m. `σ_own` is the filter's own σ (`SIG_H_OWN`) at
    /// the end, since `z` is normalised by its own covariance; the widened
    /// `predicted_sigma_m` when the onboard does not report it.
    pub jump_m: f64,
    /// NIS of that first fusion (as reported), when one arrived.
    pub nis: f64,
    /// Every horizontal test ratio reported in the window: (s after the end, ratio).
    pub ratios: Vec<(f64, f64)>,
    /// Verdict.
    pub verdict: Verdict,
}

/// An outage (in progress or finished).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outage {
    /// Ordinal per vehicle, from 1.
    pub index: u32,
    /// Start (the last fused GPS, back-dated from `GPS_LOSS_S`), local s.
    pub start_s: f64,
    /// When the tracker noticed, local s.
    pub detected_s: f64,
    /// `detected_s − start_s`, s.
    pub detect_latency_s: f64,
    /// How it was noticed.
    pub detected_by: DetectedBy,
    /// End (GPS fused again), local s.
    pub end_s: Option<f64>,
    /// Duration, s (so far while in progress).
    pub duration_s: f64,
    /// σ samples since the start (decimated beyond the bound).
    pub samples: Vec<SigmaSample>,
    /// The latest growth fit on τ = t − start.
    pub fit: Option<GrowthFit>,
    /// Latest predicted time to the limit from the fit, s.
    pub ttl_fit_s: Option<f64>,
    /// The onboard's own TTL at the latest sample, s.
    pub ttl_onboard_s: f64,
    /// Largest σ_h seen, m.
    pub peak_sigma_h_m: f64,
    /// τ at which the limit warning was raised, s.
    pub warned_tau_s: Option<f64>,
    /// τ at which σ_h was seen to pass the limit (interpolated), s.
    pub crossed_tau_s: Option<f64>,
    /// Lead time of the warning, s: `crossed − warned`.
    pub lead_time_s: Option<f64>,
    /// The prediction scored at `ttl_check_at_s`: (τ, predicted TTL), s.
    pub ttl_check: Option<(f64, f64)>,
    /// Actual TTL from the check τ (`crossed − τ`), s.
    pub ttl_actual_s: Option<f64>,
    /// `|predicted − actual| / actual · 100`.
    pub ttl_error_pct: Option<f64>,
    /// The jump at GPS return.
    pub jump: Option<Jump>,
    /// When GPS measurements were tested again (the first new test ratio
    /// while dead reckoning, fused or rejected), local s.
    pub gps_back_s: Option<f64>,
    /// That first new horizontal test ratio (≥ 1: the GPS was rejected).
    pub first_ratio: Option<f64>,
    /// Time GPS was back but rejected before a fusion, s.
    pub rejected_s: Option<f64>,
    /// The onboard's `DR_KAPPA` when the outage was detected: the factor
    /// its virtual outages put on the dead-reckoned variance growth that
    /// `SIG_H_M` now carries (1: its own covariance held; NaN: not
    /// reported).
    pub onboard_outage_factor: f64,
    #[serde(skip)]
    stale_ratio: f64,
    #[serde(skip)]
    jump_deadline_s: f64,
    #[serde(skip)]
    sigma_at_end_m: f64,
    /// The filter's own σ (`SIG_H_OWN`) at the end, m (NaN: not reported).
    #[serde(skip)]
    own_sigma_at_end_m: f64,
}

impl Outage {
    /// In progress?
    pub fn active(&self) -> bool {
        self.end_s.is_none()
    }

    fn add_sample(&mut self, s: SigmaSample, max: usize) {
        if s.t_s < self.start_s {
            return;
        }
        self.samples.push(s);
        if self.samples.len() > max {
            // Keep the first sample and every other one after it.
            let mut keep = Vec::with_capacity(max / 2 + 2);
            for (i, x) in self.samples.iter().enumerate() {
                if i == 0 || i % 2 == 0 || i + 1 == self.samples.len() {
                    keep.push(*x);
                }
            }
            self.samples = keep;
        }
        self.peak_sigma_h_m = self.peak_sigma_h_m.max(s.h_m);
    }
}

/// Everything about one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Vehicle {
    /// System id.
    pub system_id: u8,
    /// First message, local s.
    pub first_seen_s: f64,
    /// Last message, local s.
    pub last_seen_s: f64,
    /// Components seen (bounded).
    pub components: BTreeMap<u8, Component>,
    /// Has our onboard component spoken?
    pub has_onboard: bool,
    /// Our estimator.
    pub onboard: OnboardState,
    /// The autopilot.
    pub autopilot: AutopilotState,
    /// The outage in progress, if any.
    pub outage: Option<Outage>,
    /// Finished outages (bounded, oldest dropped).
    pub outages: VecDeque<Outage>,
    /// Outages so far (including dropped ones).
    pub outage_count: u32,
    /// Recent σ samples (bounded).
    pub sigma_history: VecDeque<SigmaSample>,
    /// NIS history (bounded).
    pub nis_history: VecDeque<NisSample>,
    /// Event log (bounded).
    pub events: VecDeque<Event>,
    /// Messages dropped because the component table was full.
    pub dropped_components: u64,
    #[serde(skip)]
    recent_ratios: VecDeque<(f64, f64, f64)>,
    #[serde(skip)]
    last_alert_s: BTreeMap<AlertKind, f64>,
    #[serde(skip)]
    silent_alerted: bool,
    #[serde(skip)]
    ratio_red: bool,
    /// GPS was seen fused while navigating (outages are tracked only after that).
    #[serde(skip)]
    nav_fused: bool,
}

impl Vehicle {
    fn new(system_id: u8, t_s: f64) -> Self {
        Self {
            system_id,
            first_seen_s: t_s,
            last_seen_s: t_s,
            components: BTreeMap::new(),
            has_onboard: false,
            onboard: OnboardState::default(),
            autopilot: AutopilotState::default(),
            outage: None,
            outages: VecDeque::new(),
            outage_count: 0,
            sigma_history: VecDeque::new(),
            nis_history: VecDeque::new(),
            events: VecDeque::new(),
            dropped_components: 0,
            recent_ratios: VecDeque::new(),
            last_alert_s: BTreeMap::new(),
            silent_alerted: false,
            ratio_red: false,
            nav_fused: false,
        }
    }

    /// The latest outage, in progress or finished.
    pub fn latest_outage(&self) -> Option<&Outage> {
        self.outage.as_ref().or_else(|| self.outages.back())
    }

    /// All outages, finished then in progress.
    pub fn all_outages(&self) -> impl Iterator<Item = &Outage> {
        self.outages.iter().chain(self.outage.iter())
    }
}

/// Counters of the whole tracker.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TrackerStats {
    /// Observations fed.
    pub observed: u64,
    /// Messages the caller counted as not used ([`HealthTracker::count_unused`]).
    pub unused: u64,
    /// Observations dropped because the vehicle table was full.
    pub dropped_vehicles: u64,
    /// Vehicles evicted to make room.
    pub evicted_vehicles: u64,
    /// Alerts suppressed by the rate limit.
    pub alerts_suppressed: u64,
    /// Alerts raised.
    pub alerts: u64,
}

/// The side-car's state: every vehicle on the link.
#[derive(Debug, Clone)]
pub struct HealthTracker {
    cfg: TrackerConfig,
    threshold: f64,
    vehicles: BTreeMap<u8, Vehicle>,
    alerts: VecDeque<Alert>,
    stats: TrackerStats,
}

/// Most alerts queued between two [`HealthTracker::drain_alerts`] calls.
pub const MAX_QUEUED_ALERTS: usize = 256;

fn truncate(mut s: String, n: usize) -> String {
    if s.len() > n {
        let mut end = n;
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        s.truncate(end);
    }
    s
}

fn push_bounded<T>(q: &mut VecDeque<T>, x: T, max: usize) {
    q.push_back(x);
    while q.len() > max {
        q.pop_front();
    }
}

impl HealthTracker {
    /// A tracker with these settings.
    pub fn new(cfg: TrackerConfig) -> Self {
        let threshold = max2_chi2_quantile(cfg.honesty_probability);
        Self {
            cfg,
            threshold,
            vehicles: BTreeMap::new(),
            alerts: VecDeque::new(),
            stats: TrackerStats::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// The honesty threshold on `z²` (χ² quantile).
    pub fn honesty_threshold(&self) -> f64 {
        self.threshold
    }

    /// Every vehicle, by system id.
    pub fn vehicles(&self) -> &BTreeMap<u8, Vehicle> {
        &self.vehicles
    }

    /// Counters.
    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Count a message that [`mavins_link::gcs::observe`] did not use.
    pub fn count_unused(&mut self) {
        self.stats.unused += 1;
    }

    /// Alerts raised since the last call (bounded queue; oldest dropped).
    pub fn drain_alerts(&mut self) -> Vec<Alert> {
        self.alerts.drain(..).collect()
    }

    /// Feed one observation received at local time `t_s`.
    pub fn observe(&mut self, t_s: f64, o: &Observed) {
        self.stats.observed += 1;
        if !self.admit(o.system_id, o.component_id, t_s) {
            self.stats.dropped_vehicles += 1;
            return;
        }
        let cfg = self.cfg.clone();
        let threshold = self.threshold;
        let mut alerts = Vec::new();
        let Some(v) = self.vehicles.get_mut(&o.system_id) else {
            return;
        };
        v.last_seen_s = t_s;
        // Components (bounded).
        let is_known = v.components.contains_key(&o.component_id);
        if !is_known && v.components.len() >= cfg.max_components {
            v.dropped_components += 1;
            return;
        }
        let comp = v.components.entry(o.component_id).or_insert(Component {
            last_seen_s: t_s,
            mav_type: 0,
            messages: 0,
        });
        comp.last_seen_s = t_s;
        comp.messages += 1;
        if let Observation::Heartbeat { mav_type, .. } = o.observation {
            comp.mav_type = mav_type;
        }
        let comp_type = comp.mav_type;
        let onboard = o.component_id == cfg.onboard_component_id
            || (comp_type == MAV_TYPE_ONBOARD_CONTROLLER && o.component_id != 1);
        if onboard {
            v.has_onboard = true;
            v.silent_alerted = false;
            on_onboard(v, &cfg, threshold, t_s, &o.observation, &mut alerts);
        } else if o.component_id == 1 {
            on_autopilot(v, &cfg, t_s, &o.observation, &mut alerts);
        } else if let Observation::StatusText { severity, text } = &o.observation {
            if !text.starts_with(ALERT_PREFIX) {
                push_bounded(
                    &mut v.events,
                    Event {
                        t_s,
                        severity: *severity,
                        source: format!("comp {}", o.component_id),
                        text: text.clone(),
                    },
                    cfg.max_events,
                );
            }
        }
        self.emit(alerts);
    }

    /// Advance time to `t_s` without a message: checks the onboard
    /// component's silence and the autopilot's GPS stream for stalls.
    pub fn tick(&mut self, t_s: f64) {
        let cfg = self.cfg.clone();
        let mut alerts = Vec::new();
        for v in self.vehicles.values_mut() {
            if v.has_onboard
                && !v.silent_alerted
                && t_s - v.onboard.last_seen_s > cfg.silent_after_s
            {
                v.silent_alerted = true;
                alerts.push(alert(
                    v.system_id,
                    t_s,
                    AlertKind::OnboardSilent,
                    Severity::Error,
                    format!(
                        "{ALERT_PREFIX} INS silent {:.0} s",
                        t_s - v.onboard.last_seen_s
                    ),
                ));
            }
            // Autopilot GPS stream stopped (only used when the onboard is absent
            // or silent: the onboard's GPS_LOSS_S is the better source).
            let onboard_live = v.has_onboard && t_s - v.onboard.last_seen_s <= cfg.silent_after_s;
            if !onboard_live
                && v.outage.is_none()
                && v.autopilot.gps_messages >= 5
                && t_s - v.autopilot.gps_last_s > cfg.autopilot_gps_stall_s
            {
                let start = v.autopilot.gps_last_s;
                start_outage(v, &cfg, t_s, start, DetectedBy::AutopilotGps, &mut alerts);
            }
            if let Some(o) = v.outage.as_mut() {
                o.duration_s = t_s - o.start_s;
            }
            finish_jump_if_due(v, &cfg, self.threshold, t_s, &mut alerts);
        }
        self.emit(alerts);
    }

    fn emit(&mut self, alerts: Vec<Alert>) {
        for a in alerts {
            let Some(v) = self.vehicles.get_mut(&a.system_id) else {
                continue;
            };
            let last = v.last_alert_s.get(&a.kind).copied();
            if last.is_some_and(|l| a.t_s - l < self.cfg.alert_min_interval_s) {
                self.stats.alerts_suppressed += 1;
                continue;
            }
            v.last_alert_s.insert(a.kind, a.t_s);
            push_bounded(
                &mut v.events,
                Event {
                    t_s: a.t_s,
                    severity: a.severity,
                    source: "gcs".into(),
                    text: a.text.clone(),
                },
                self.cfg.max_events,
            );
            self.stats.alerts += 1;
            push_bounded(&mut self.alerts, a, MAX_QUEUED_ALERTS);
        }
    }

    /// Make room for `system_id` if needed. Vehicles with our onboard
    /// component are never evicted for one without it; the longest-silent
    /// vehicle without it goes first, then any vehicle silent for 60 s.
    fn admit(&mut self, system_id: u8, component_id: u8, t_s: f64) -> bool {
        if self.vehicles.contains_key(&system_id) {
            return true;
        }
        if self.vehicles.len() >= self.cfg.max_vehicles {
            let newcomer_onboard = component_id == self.cfg.onboard_component_id;
            let victim = self
                .vehicles
                .values()
                .filter(|v| !v.has_onboard)
                .min_by(|a, b| a.last_seen_s.total_cmp(&b.last_seen_s))
                .filter(|v| newcomer_onboard || t_s - v.last_seen_s > 10.0)
                .or_else(|| {
                    self.vehicles
                        .values()
                        .filter(|v| t_s - v.last_seen_s > 60.0)
                        .min_by(|a, b| a.last_seen_s.total_cmp(&b.last_seen_s))
                })
                .map(|v| v.system_id);
            match victim {
                Some(id) => {
                    self.vehicles.remove(&id);
                    self.stats.evicted_vehicles += 1;
                }
                None => return false,
            }
        }
        self.vehicles
            .insert(system_id, Vehicle::new(system_id, t_s));
        true
    }
}

fn alert(system_id: u8, t_s: f64, kind: AlertKind, severity: Severity, text: String) -> Alert {
    Alert {
        t_s,
        system_id,
        kind,
        severity,
        text: truncate(text, mavins_link::outbound::STATUSTEXT_MAX_LEN),
    }
}

fn start_outage(
    v: &mut Vehicle,
    cfg: &TrackerConfig,
    t_s: f64,
    start_s: f64,
    by: DetectedBy,
    alerts: &mut Vec<Alert>,
) {
    if v.outage.is_some() {
        return;
    }
    v.outage_count += 1;
    let start_s = if start_s.is_finite() {
        start_s.min(t_s)
    } else {
        t_s
    };
    let mut o = Outage {
        index: v.outage_count,
        start_s,
        detected_s: t_s,
        detect_latency_s: t_s - start_s,
        detected_by: by,
        end_s: None,
        duration_s: t_s - start_s,
        samples: Vec::new(),
        fit: None,
        ttl_fit_s: None,
        ttl_onboard_s: v.onboard.ttl_onboard_s,
        peak_sigma_h_m: f64::NAN,
        warned_tau_s: None,
        crossed_tau_s: None,
        lead_time_s: None,
        ttl_check: None,
        ttl_actual_s: None,
        ttl_error_pct: None,
        jump: None,
        gps_back_s: None,
        first_ratio: None,
        rejected_s: None,
        onboard_outage_factor: v.onboard.outage_sigma_factor,
        stale_ratio: v.onboard.ratios.pos_h,
        jump_deadline_s: f64::NAN,
        sigma_at_end_m: f64::NAN,
        own_sigma_at_end_m: f64::NAN,
    };
    // Seed with the samples since the start (before the detection), plus
    // the last one before it as τ = 0 when the start falls between samples.
    let mut before: Option<SigmaSample> = None;
    for s in &v.sigma_history {
        if s.t_s < start_s {
            before = Some(*s);
        } else {
            if o.samples.is_empty() {
                if let Some(b) = before {
                    o.add_sample(SigmaSample { t_s: start_s, ..b }, cfg.max_outage_samples);
                }
            }
            o.add_sample(*s, cfg.max_outage_samples);
        }
    }
    v.outage = Some(o);
    alerts.push(alert(
        v.system_id,
        t_s,
        AlertKind::OutageStart,
        Severity::Warning,
        if v.onboard.sigma_h_m.is_finite() {
            format!(
                "{ALERT_PREFIX} GPS lost, sigma_h {:.1} m",
                v.onboard.sigma_h_m
            )
        } else {
            format!("{ALERT_PREFIX} GPS lost")
        },
    ));
}

fn end_outage(v: &mut Vehicle, cfg: &TrackerConfig, t_s: f64, end_s: f64, alerts: &mut Vec<Alert>) {
    let Some(mut o) = v.outage.take() else {
        return;
    };
    let end_s = end_s.clamp(o.start_s, t_s);
    o.end_s = Some(end_s);
    o.duration_s = end_s - o.start_s;
    // Samples after the first fusion (reported before the end was noticed)
    // belong to the filter with GPS again.
    o.samples.retain(|s| s.t_s < end_s);
    o.sigma_at_end_m = o.samples.last().map_or(v.onboard.sigma_h_m, |s| s.h_m);
    o.rejected_s = o.gps_back_s.map(|b| (end_s - b).max(0.0));
    o.jump_deadline_s = t_s + cfg.jump_window_s;
    alerts.push(alert(
        v.system_id,
        t_s,
        AlertKind::OutageEnd,
        Severity::Info,
        format!(
            "{ALERT_PREFIX} GPS back after {:.1} s, sigma {:.1} m",
            o.duration_s, o.sigma_at_end_m
        ),
    ));
    push_bounded(&mut v.outages, o, cfg.max_outages);
}

/// Judge the jump of the latest finished outage once its window has passed.
fn finish_jump_if_due(
    v: &mut Vehicle,
    cfg: &TrackerConfig,
    threshold: f64,
    t_s: f64,
    alerts: &mut Vec<Alert>,
) {
    let Some(o) = v.outages.back_mut() else {
        return;
    };
    if o.jump.is_some() || !o.jump_deadline_s.is_finite() || t_s < o.jump_deadline_s {
        return;
    }
    let end = o.end_s.unwrap_or(t_s);
    // Ratios reported after the first fusion: their onboard time stamps are
    // not comparable with local time, so the window is by arrival.
    let window: Vec<&(f64, f64, f64)> = v
        .recent_ratios
        .iter()
        .filter(|(t, _, _)| *t >= end && *t <= o.jump_deadline_s)
        .collect();
    o.jump_deadline_s = f64::NAN;
    // The ratio still reported from the last fusion before the outage
    // (stale) is skipped; the first new value is the first fusion's.
    let stale = v
        .recent_ratios
        .iter()
        .rev()
        .find(|(t, _, _)| *t < end)
        .map(|x| x.1);
    let Some(r) = o.first_ratio.or_else(|| {
        window
            .iter()
            .map(|x| x.1)
            .filter(|r| r.is_finite())
            .find(|r| Some(*r) != stale)
            .or_else(|| window.iter().map(|x| x.1).find(|r| r.is_finite()))
    }) else {
        return;
    };
    let nis = window
        .iter()
        .map(|x| x.2)
        .find(|n| n.is_finite())
        .unwrap_or(f64::NAN);
    let z_sq = normalised_jump_sq(r, cfg.gate_sigma);
    let verdict = verdict(z_sq, threshold);
    let ratios = window.iter().map(|x| (x.0 - end, x.1)).collect();
    let jump = Jump {
        ratios,
        pos_horiz_ratio: r,
        z_sq,
        threshold,
        predicted_sigma_m: o.sigma_at_end_m,
        // z is normalised by the filter's own covariance (its test ratio),
        // so the metres come from its own σ, not the widened SIG_H_M.
        jump_m: z_sq.sqrt()
            * if o.own_sigma_at_end_m.is_finite() {
                o.own_sigma_at_end_m
            } else {
                o.sigma_at_end_m
            },
        nis,
        verdict,
    };
    o.jump = Some(jump);
    let (kind, sev) = match verdict {
        Verdict::Honest => (AlertKind::Honest, Severity::Info),
        Verdict::OverConfident => (AlertKind::OverConfident, Severity::Error),
    };
    alerts.push(alert(
        v.system_id,
        t_s,
        kind,
        sev,
        format!(
            "{ALERT_PREFIX} INS {} at GPS return, z2 {:.1}",
            verdict.as_str(),
            z_sq
        ),
    ));
}

fn on_sigma(
    v: &mut Vehicle,
    cfg: &TrackerConfig,
    t_s: f64,
    h_m: f64,
    v_m: f64,
    alerts: &mut Vec<Alert>,
) {
    if !h_m.is_finite() {
        return;
    }
    let s = SigmaSample { t_s, h_m, v_m };
    push_bounded(&mut v.sigma_history, s, cfg.max_history);
    let Some(o) = v.outage.as_mut() else {
        return;
    };
    let prev = o.samples.last().copied();
    o.add_sample(s, cfg.max_outage_samples);
    o.duration_s = t_s - o.start_s;
    let tau = t_s - o.start_s;
    // The crossing, interpolated between the samples around it.
    if o.crossed_tau_s.is_none() && h_m >= cfg.limit_m {
        let tc = match prev {
            Some(p) if p.h_m < cfg.limit_m && h_m > p.h_m => {
                p.t_s + (cfg.limit_m - p.h_m) / (h_m - p.h_m) * (t_s - p.t_s)
            }
            _ => t_s,
        } - o.start_s;
        o.crossed_tau_s = Some(tc);
        if let Some(w) = o.warned_tau_s {
            o.lead_time_s = Some(tc - w);
        }
        if let Some((tau_c, pred)) = o.ttl_check {
            let actual = tc - tau_c;
            o.ttl_actual_s = Some(actual);
            if actual > 0.0 {
                o.ttl_error_pct = Some((pred - actual).abs() / actual * 100.0);
            }
        }
        alerts.push(alert(
            v.system_id,
            t_s,
            AlertKind::LimitExceeded,
            Severity::Critical,
            format!(
                "{ALERT_PREFIX} sigma_h {:.1} m > limit {:.0} m",
                h_m, cfg.limit_m
            ),
        ));
    }
    let pts: Vec<(f64, f64)> = o
        .samples
        .iter()
        .map(|s| (s.t_s - o.start_s, s.h_m))
        .collect();
    let span = pts.last().map_or(0.0, |p| p.0) - pts.first().map_or(0.0, |p| p.0);
    if pts.len() >= 5 && span >= 2.0 {
        o.fit = fit_growth(&pts);
    }
    o.ttl_fit_s = o.fit.and_then(|f| f.time_to_limit_s(cfg.limit_m, tau));
    o.ttl_onboard_s = v.onboard.ttl_onboard_s;
    if o.ttl_check.is_none() && tau >= cfg.ttl_check_at_s && o.crossed_tau_s.is_none() {
        if let Some(ttl) = o.ttl_fit_s {
            o.ttl_check = Some((tau, ttl));
        }
    }
    let soon =
        o.ttl_fit_s.is_some_and(|t| t <= cfg.warn_lead_s) || h_m >= cfg.near_fraction * cfg.limit_m;
    if soon && o.warned_tau_s.is_none() && o.crossed_tau_s.is_none() {
        o.warned_tau_s = Some(tau);
        let text = match o.ttl_fit_s {
            Some(t) => format!(
                "{ALERT_PREFIX} sigma_h {:.1} m, limit {:.0} m in {:.0} s",
                h_m, cfg.limit_m, t
            ),
            None => format!(
                "{ALERT_PREFIX} sigma_h {:.1} m near limit {:.0} m",
                h_m, cfg.limit_m
            ),
        };
        alerts.push(alert(
            v.system_id,
            t_s,
            AlertKind::LimitSoon,
            Severity::Warning,
            text,
        ));
    }
}

fn on_onboard(
    v: &mut Vehicle,
    cfg: &TrackerConfig,
    threshold: f64,
    t_s: f64,
    obs: &Observation,
    alerts: &mut Vec<Alert>,
) {
    v.onboard.last_seen_s = t_s;
    match obs {
        Observation::Heartbeat { system_status, .. } => v.onboard.system_status = *system_status,
        Observation::EstimatorStatus {
            vel_ratio,
            pos_horiz_ratio,
            pos_vert_ratio,
            pos_horiz_accuracy_m,
            pos_vert_accuracy_m,
            ..
        } => {
            v.onboard.ratios = Ratios {
                vel: *vel_ratio,
                pos_h: *pos_horiz_ratio,
                pos_v: *pos_vert_ratio,
                mag: f64::NAN,
            };
            push_bounded(
                &mut v.recent_ratios,
                (t_s, *pos_horiz_ratio, v.onboard.nis),
                64,
            );
            // GPS tested again while dead reckoning: the first new ratio is
            // the first fusion attempt's, accepted or rejected. (Not in the
            // first 1.5 s, when the last fusion before the outage may still
            // be reported.)
            if let Some(o) = v.outage.as_mut() {
                if o.gps_back_s.is_none()
                    && pos_horiz_ratio.is_finite()
                    && o.stale_ratio.is_finite()
                    && *pos_horiz_ratio != o.stale_ratio
                    && t_s - o.start_s >= 1.5
                {
                    o.gps_back_s = Some(t_s);
                    o.first_ratio = Some(*pos_horiz_ratio);
                    if *pos_horiz_ratio >= 1.0 {
                        push_bounded(
                            &mut v.events,
                            Event {
                                t_s,
                                severity: Severity::Warning,
                                source: "gcs".into(),
                                text: format!(
                                    "GPS back but rejected by the INS (z2 {:.0})",
                                    normalised_jump_sq(*pos_horiz_ratio, cfg.gate_sigma)
                                ),
                            },
                            cfg.max_events,
                        );
                    }
                }
            }
            if pos_horiz_accuracy_m.is_finite() {
                v.onboard.sigma_h_m = *pos_horiz_accuracy_m;
                v.onboard.sigma_v_m = *pos_vert_accuracy_m;
            }
            on_sigma(
                v,
                cfg,
                t_s,
                *pos_horiz_accuracy_m,
                *pos_vert_accuracy_m,
                alerts,
            );
            let worst = vel_ratio.max(*pos_horiz_ratio).max(*pos_vert_ratio);
            let red = ratio_band(worst) == RatioBand::Red && v.outage.is_none();
            if red && !v.ratio_red {
                alerts.push(alert(
                    v.system_id,
                    t_s,
                    AlertKind::RatioHigh,
                    Severity::Warning,
                    format!("{ALERT_PREFIX} INS innovation ratio {worst:.2}"),
                ));
            }
            v.ratio_red = red;
        }
        Observation::NamedValue { name, value, .. } => {
            let x = *value;
            match name.as_str() {
                "PHASE" => {
                    if x < 1.5 {
                        v.nav_fused = false; // restarted: wait for GPS again
                    }
                    v.onboard.phase = x;
                }
                "GPS_LOSS_S" => {
                    v.onboard.gps_loss_s = x;
                    on_gps_loss(v, cfg, t_s, x, alerts);
                }
                "DR" => {
                    v.onboard.dead_reckoning = x >= 0.5;
                    if x >= 0.5 && v.outage.is_none() && v.onboard.phase >= 1.5 && v.nav_fused {
                        let loss = v.onboard.gps_loss_s;
                        let start = if loss.is_finite() && loss >= 0.0 {
                            t_s - loss
                        } else {
                            t_s
                        };
                        start_outage(v, cfg, t_s, start, DetectedBy::DeadReckoning, alerts);
                    }
                }
                "SIG_H_M" => {
                    v.onboard.sigma_h_m = x;
                    let sv = v.onboard.sigma_v_m;
                    on_sigma(v, cfg, t_s, x, sv, alerts);
                }
                "SIG_V_M" => v.onboard.sigma_v_m = x,
                "SIG_VH_MS" => v.onboard.sigma_vh_mps = x,
                "HDG_SIG_D" => v.onboard.heading_sigma_deg = x,
                "TTL_S" => v.onboard.ttl_onboard_s = x,
                "OBS_HDG" => v.onboard.heading_learnt_ratio = x,
                "IM_ACC" => v.onboard.innovation_matched_accel_noise = x,
                "DR_KAPPA" => v.onboard.outage_sigma_factor = x,
                "SIG_H_OWN" => {
                    v.onboard.sigma_h_own_m = x;
                    // The latest while GPS is still lost: the σ the jump's
                    // test ratio was normalised by at the return.
                    if let Some(o) = v.outage.as_mut().filter(|o| o.active()) {
                        o.own_sigma_at_end_m = x;
                    }
                }
                "MNV_GAIN" => {
                    if let Some(a) = v.onboard.advice.as_mut() {
                        a.gain_per_s = x;
                    }
                }
                "NIS" => {
                    if x != v.onboard.nis {
                        push_bounded(
                            &mut v.nis_history,
                            NisSample { t_s, nis: x },
                            cfg.max_history,
                        );
                    }
                    v.onboard.nis = x;
                }
                _ => {}
            }
        }
        Observation::StatusText { severity, text } => {
            if text.starts_with(ALERT_PREFIX) {
                return; // our own alert echoed back by a router
            }
            push_bounded(
                &mut v.events,
                Event {
                    t_s,
                    severity: *severity,
                    source: "onboard".into(),
                    text: text.clone(),
                },
                cfg.max_events,
            );
            if let Some(state) = FlyState::from_statustext(text) {
                v.onboard.fly = Some(FlyReport { t_s, state });
            }
            if let Some(what) = text.strip_prefix("INS: try ") {
                v.onboard.advice = Some(ManeuverAdvice {
                    t_s,
                    what: what.to_string(),
                    gain_per_s: f64::NAN,
                });
            }
            if (text.starts_with("INS: GPS lost") || text.starts_with("INS: dead reckoning"))
                && v.outage.is_none()
                && v.nav_fused
            {
                let loss = v.onboard.gps_loss_s;
                let start = if loss.is_finite() && loss >= 0.0 {
                    t_s - loss
                } else {
                    t_s
                };
                start_outage(v, cfg, t_s, start, DetectedBy::StatusText, alerts);
            }
        }
        _ => {}
    }
    finish_jump_if_due(v, cfg, threshold, t_s, alerts);
}

fn on_gps_loss(
    v: &mut Vehicle,
    cfg: &TrackerConfig,
    t_s: f64,
    loss_s: f64,
    alerts: &mut Vec<Alert>,
) {
    if !loss_s.is_finite() || loss_s < 0.0 || v.onboard.phase < 1.5 {
        return; // before the first fusion, or not navigating
    }
    if loss_s > cfg.gps_loss_threshold_s {
        // Right after alignment GPS_LOSS_S may still be stale: an outage
        // needs GPS to have been fused while navigating first.
        if v.outage.is_none() && v.nav_fused {
            start_outage(v, cfg, t_s, t_s - loss_s, DetectedBy::GpsLossS, alerts);
        }
    } else {
        v.nav_fused = true;
        if v.outage.is_some() {
            end_outage(v, cfg, t_s, t_s - loss_s, alerts);
        }
    }
}

fn on_autopilot(
    v: &mut Vehicle,
    cfg: &TrackerConfig,
    t_s: f64,
    obs: &Observation,
    alerts: &mut Vec<Alert>,
) {
    v.autopilot.last_seen_s = t_s;
    match obs {
        Observation::Heartbeat { autopilot, .. } => v.autopilot.autopilot = *autopilot,
        Observation::EkfStatusReport {
            velocity,
            pos_horiz,
            pos_vert,
            compass,
            ..
        } => {
            v.autopilot.ratios = Ratios {
                vel: *velocity,
                pos_h: *pos_horiz,
                pos_v: *pos_vert,
                mag: *compass,
            }
        }
        Observation::EstimatorStatus {
            vel_ratio,
            pos_horiz_ratio,
            pos_vert_ratio,
            pos_horiz_accuracy_m,
            ..
        } => {
            v.autopilot.ratios = Ratios {
                vel: *vel_ratio,
                pos_h: *pos_horiz_ratio,
                pos_v: *pos_vert_ratio,
                mag: v.autopilot.ratios.mag,
            };
            v.autopilot.sigma_h_m = *pos_horiz_accuracy_m;
        }
        Observation::GpsRaw {
            fix_type,
            satellites,
            ..
        } => {
            v.autopilot.gps_fix = *fix_type;
            v.autopilot.satellites = satellites.unwrap_or(0);
            v.autopilot.gps_messages += 1;
            let had = v.autopilot.gps_last_s;
            v.autopilot.gps_last_s = t_s;
            let onboard_live = v.has_onboard && t_s - v.onboard.last_seen_s <= cfg.silent_after_s;
            if !onboard_live {
                if *fix_type < 3 && v.outage.is_none() && v.autopilot.gps_messages > 1 {
                    start_outage(v, cfg, t_s, had.min(t_s), DetectedBy::AutopilotGps, alerts);
                } else if *fix_type >= 3 && v.outage.is_some() {
                    end_outage(v, cfg, t_s, t_s, alerts);
                }
            }
        }
        Observation::StatusText { severity, text } => push_bounded(
            &mut v.events,
            Event {
                t_s,
                severity: *severity,
                source: "autopilot".into(),
                text: text.clone(),
            },
            cfg.max_events,
        ),
        _ => {}
    }
}

#[cfg(test)]
mod tests;
