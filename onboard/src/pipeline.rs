//! The deterministic ingress path: inbound MAVLink messages (with the local
//! time they arrived) → autopilot detection → decoding → clock alignment →
//! the estimator. Pure — no clock, no sockets — so that `replay` feeds a
//! recording through exactly this code and gets bit-identical estimates.
//!
//! Bad input is counted, never a panic: undecodable or out-of-range sensor
//! messages ([`mavins_link::decode::DecodeStats`]), duplicates, reordered and
//! discontinuous time stamps ([`crate::clock::ClockStats`]), estimator
//! rejections and non-finite outputs ([`IngressCounters`]).

use mavins_core::attitude::quat_from_euler;
use mavins_core::estimator::outage_calibration::OutageCalibration;
use mavins_core::estimator::{Estimator, Health, NavOutput, UpstreamImu};
use mavins_core::geodesy::Geodetic;
use mavins_core::sample::GpsSample;
use mavins_link::decode::{self, DecodeOptions, DecodeStats, Decoded, ImuSource, SourceTime};
use mavins_link::dialect::ATTITUDE_DATA;
use mavins_link::ekf2_bias::{Ekf2BiasGate, Ekf2BiasSession, Ekf2BiasStop};
use mavins_link::firmware::{decode_autopilot_version, FirmwareVersion, MSG_AUTOPILOT_VERSION};
use mavins_link::params::{decode_param_value, ParamValue};
use mavins_link::{MavHeader, MavMessage};
use serde::{Deserialize, Serialize};

use crate::autopilot::{self, Autopilot, AutopilotKind, StreamPlan};
use crate::clock::{ClockAligner, ClockStats, StreamId};
use crate::config::OnboardConfig;
use crate::imu_filter::{param_encoding, FilterQuery, ImuUpstream, UpstreamSource};

/// Which kind of link a message came in on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// The autopilot link: sensor data comes from here.
    Autopilot,
    /// A GCS link: only our own health goes out there.
    Gcs,
}

/// Counters of the ingress path (messages).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct IngressCounters {
    /// Messages handled.
    pub messages: u64,
    /// From the detected autopilot.
    pub from_autopilot: u64,
    /// Sensor messages before the autopilot was detected (dropped).
    pub before_detection: u64,
    /// Messages from other systems / components or GCS links (not used).
    pub other_source: u64,
    /// IMU or GPS messages of a stream other than the chosen one.
    pub other_stream: u64,
    /// IMU samples dropped by the clock (duplicate, reordered, discontinuity).
    pub imu_clock_drops: u64,
    /// GPS solutions dropped by the clock (duplicates of ArduPilot's repeats included).
    pub gps_clock_drops: u64,
    /// IMU samples the estimator rejected.
    pub imu_rejected: u64,
    /// GPS solutions the estimator rejected (no 3-D fix, not newer, NaN).
    pub gps_rejected: u64,
    /// GPS messages without a usable velocity / height.
    pub gps_unusable: u64,
    /// IMU samples given to the estimator.
    pub imu_used: u64,
    /// GPS solutions given to the estimator.
    pub gps_used: u64,
    /// Estimates produced.
    pub estimates: u64,
    /// Estimates dropped because a field was not finite.
    pub nonfinite_estimates: u64,
    /// TIMESYNC answers accepted.
    pub timesync_answers: u64,
    /// The autopilot's ATTITUDE messages passed to the estimator (used only
    /// to restart it, `estimator.external_attitude`).
    pub attitude_refs: u64,
    /// ATTITUDE messages rejected (non-finite, or clock: duplicate, old).
    pub attitude_rejected: u64,
    /// Autopilot reboots handled (streams re-requested).
    pub reboots: u64,
    /// IMU messages dropped while the autopilot's IMU filter cutoffs were
    /// not yet known (at most `streams.imu_lowpass_wait_s` after detection),
    /// or PX4's EKF2 biases and whether SCALED_IMU is HIGHRES_IMU's IMU
    /// (`streams.px4_ekf2_bias`).
    pub imu_waiting_for_filter: u64,
    /// SCALED_IMU paired with HIGHRES_IMU for EKF2's biases.
    pub ekf2_bias_pairs: u64,
    /// SCALED_IMU not paired (no HIGHRES_IMU of the same sample, or an
    /// outlier).
    pub ekf2_bias_unpaired: u64,
    /// Local time (µs) EKF2's biases began to be added back, if they were.
    pub ekf2_bias_restoring_since: Option<u64>,
    /// SYSTEM_TIME with a Unix time outside 2000–2200, not used.
    pub implausible_system_time: u64,
}

/// The Unix times (µs) a SYSTEM_TIME may carry to be used: 2000-01-01 to
/// 2200-01-01.
const PLAUSIBLE_UNIX_US: (u64, u64) = (946_684_800_000_000, 7_258_118_400_000_000);

/// What one message did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Step {
    /// The message came from the autopilot.
    pub from_autopilot: bool,
    /// The autopilot was detected by this message.
    pub detected: Option<Autopilot>,
    /// An estimate was produced.
    pub estimate: Option<NavOutput>,
    /// A sensor message was rejected by the decoder (its reason).
    pub decode_error: Option<String>,
    /// The autopilot's clock was re-anchored after a reboot (streams must be re-requested).
    pub rebooted: bool,
    /// What the autopilot does to its IMU stream became known (and the
    /// estimator was given it).
    pub imu_filter: Option<ImuUpstream>,
    /// A parameter of it the estimator uses (a cutoff, PX4's integration
    /// rate) changed on the autopilot since (its new value is not used:
    /// restart `mavins-onboard`).
    pub imu_filter_changed: Option<ParamValue>,
    /// Restoring PX4's EKF2 biases stopped (or never began), and whether
    /// the last difference stays in use, frozen.
    pub ekf2_bias_stop: Option<(Ekf2BiasStop, bool)>,
    /// The autopilot said its firmware version (AUTOPILOT_VERSION; `None`
    /// inside: sent without one).
    pub firmware: Option<Option<FirmwareVersion>>,
}

/// AUTOPILOT_VERSION asks: at detection, then every
/// [`FIRMWARE_ASK_INTERVAL_US`] until answered, [`FIRMWARE_ASKS`] at most.
#[derive(Debug, Clone, Default)]
struct FirmwareQuery {
    asks: u32,
    last_ask_us: Option<u64>,
    answer: Option<Option<FirmwareVersion>>,
}

/// Times AUTOPILOT_VERSION is asked for before going without it.
pub const FIRMWARE_ASKS: u32 = 3;
/// Between two asks, µs.
pub const FIRMWARE_ASK_INTERVAL_US: u64 = 2_000_000;

/// Ingress + estimator; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct Pipeline {
    cfg: OnboardConfig,
    autopilot: Option<Autopilot>,
    plan: Option<StreamPlan>,
    decode_opts: DecodeOptions,
    clock: ClockAligner,
    estimator: Estimator,
    /// Virtual outages beside the estimator (`[outage_calibration]`).
    outage_calibration: OutageCalibration,
    /// The estimator's health with the horizontal σ as calibrated.
    health: Health,
    decode_stats: DecodeStats,
    counters: IngressCounters,
    origin: Option<Geodetic>,
    last_estimate: Option<NavOutput>,
    /// Learns what the autopilot does to its IMU stream (from detection on).
    imu_filter: Option<FilterQuery>,
    /// The estimator has them: IMU samples flow.
    imu_filter_applied: bool,
    /// PX4's EKF2 biases, from paired SCALED_IMU (`px4_ekf2_bias` `auto`
    /// or `restore`), on the local clock.
    ekf2_bias: Option<Ekf2BiasSession>,
    firmware: FirmwareQuery,
    last_gps: Option<GpsSample>,
    last_gps_local_us: Option<u64>,
    last_imu_local_us: Option<u64>,
    unix_minus_local_us: Option<i64>,
}

impl Pipeline {
    /// A pipeline with the estimator and ingress settings of `cfg`.
    pub fn new(cfg: &OnboardConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            autopilot: None,
            plan: None,
            decode_opts: DecodeOptions::default(),
            clock: ClockAligner::new(cfg.clock),
            estimator: match &cfg.calibration.values {
                Some(c) => c.estimator(cfg.estimator),
                None => Estimator::new(cfg.estimator),
            },
            outage_calibration: OutageCalibration::new(cfg.outage_calibration),
            health: Health::default(),
            decode_stats: DecodeStats::default(),
            counters: IngressCounters::default(),
            origin: None,
            last_estimate: None,
            imu_filter: None,
            imu_filter_applied: false,
            ekf2_bias: None,
            firmware: FirmwareQuery::default(),
            last_gps: None,
            last_gps_local_us: None,
            last_imu_local_us: None,
            unix_minus_local_us: None,
        }
    }

    /// The detected autopilot.
    pub fn autopilot(&self) -> Option<&Autopilot> {
        self.autopilot.as_ref()
    }

    /// The stream plan for the detected autopilot.
    pub fn plan(&self) -> Option<&StreamPlan> {
        self.plan.as_ref()
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The estimator's health, its horizontal σ calibrated by the virtual
    /// outages while dead reckoning (`outage_sigma_factor` says by how
    /// much the variance growth was widened).
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// The virtual outages and the factor they measured.
    pub fn outage_calibration(&self) -> &OutageCalibration {
        &self.outage_calibration
    }

    fn fusions(&self) -> (u64, u64) {
        let c = &self.estimator.health().counters;
        (c.gps_pos_fused, c.gps_vel_fused)
    }

    fn refresh_health(&mut self) {
        self.health = *self.estimator.health();
        self.outage_calibration.apply_to_health(&mut self.health);
    }

    /// Clock-alignment counters and state.
    pub fn clock_stats(&self) -> ClockStats {
        self.clock.stats()
    }

    /// Decode counters.
    pub fn decode_stats(&self) -> DecodeStats {
        self.decode_stats
    }

    /// Ingress counters.
    pub fn counters(&self) -> IngressCounters {
        self.counters
    }

    /// The first 3-D GPS fix used: origin of the local NED frame of ODOMETRY
    /// and VISION_* outputs.
    pub fn origin(&self) -> Option<Geodetic> {
        self.origin
    }

    /// The latest estimate.
    pub fn last_estimate(&self) -> Option<&NavOutput> {
        self.last_estimate.as_ref()
    }

    /// The latest GPS solution given to the estimator.
    pub fn last_gps(&self) -> Option<&GpsSample> {
        self.last_gps.as_ref()
    }

    /// Local time of the latest GPS message from the autopilot, µs.
    pub fn last_gps_local_us(&self) -> Option<u64> {
        self.last_gps_local_us
    }

    /// Local time of the latest IMU message from the autopilot, µs.
    pub fn last_imu_local_us(&self) -> Option<u64> {
        self.last_imu_local_us
    }

    /// Unix time − local time, µs, from the autopilot's SYSTEM_TIME (when it
    /// knows the time).
    pub fn unix_minus_local_us(&self) -> Option<i64> {
        self.unix_minus_local_us
    }

    /// What to ask the autopilot at `local_us` (call once a second, right
    /// after detection and after each PARAM_VALUE): the PARAM_REQUEST_READs
    /// for its IMU processing, and AUTOPILOT_VERSION until it answers
    /// ([`FIRMWARE_ASKS`] times at most).
    pub fn autopilot_requests(&mut self, local_us: u64) -> Vec<MavMessage> {
        let mut out = self
            .imu_filter
            .as_mut()
            .map_or_else(Vec::new, |q| q.requests(local_us));
        if let Some(ap) = self.autopilot {
            let f = &mut self.firmware;
            let due = f
                .last_ask_us
                .is_none_or(|t| local_us.saturating_sub(t) >= FIRMWARE_ASK_INTERVAL_US);
            if f.answer.is_none() && f.asks < FIRMWARE_ASKS && due {
                f.asks += 1;
                f.last_ask_us = Some(local_us);
                out.push(mavins_link::autopilot::request_message(
                    ap.system_id,
                    ap.component_id,
                    MSG_AUTOPILOT_VERSION,
                ));
            }
        }
        out
    }

    /// The firmware version the autopilot said, once it did (`None` inside:
    /// it sent AUTOPILOT_VERSION without one).
    pub fn firmware(&self) -> Option<Option<FirmwareVersion>> {
        self.firmware.answer
    }

    /// AUTOPILOT_VERSION from the autopilot: kept, and PX4 v1.12–v1.13
    /// (whose SCALED_IMU divides the gyro's integral by the accelerometer's
    /// interval, fixed by PX4 PR #20925) ends `auto`'s EKF2-bias restore.
    fn on_firmware(&mut self, ap: Autopilot, v: Option<FirmwareVersion>, step: &mut Step) {
        let first = self.firmware.answer.is_none();
        self.firmware.answer = Some(v);
        if first {
            step.firmware = Some(v);
        }
        let buggy =
            ap.kind == AutopilotKind::Px4 && v.is_some_and(|v| v.minor_in((1, 12), (1, 14)));
        if let (true, Some(s)) = (buggy, self.ekf2_bias.as_mut()) {
            if let Some(why) = s.stop_auto(Ekf2BiasStop::ScaledImuGyroScaling) {
                tracing::warn!("{}", why.describe());
                step.ekf2_bias_stop = Some((why, s.restoring()));
            }
        }
    }

    /// What to do with the next HIGHRES_IMU sample about PX4's EKF2
    /// biases (`px4_ekf2_bias`): held while they, or whether SCALED_IMU is
    /// the same IMU, are not known; why restoring stopped is logged once.
    fn ekf2_bias_gate(&mut self, local_us: u64, step: &mut Step) -> Ekf2BiasGate {
        let Some(s) = self.ekf2_bias.as_mut() else {
            return Ekf2BiasGate::AsSent;
        };
        let was_restoring = s.restoring();
        let (gate, stop) = s.gate(local_us);
        step.ekf2_bias_stop = stop.map(|why| (why, s.restoring()));
        match stop {
            // A PX4 without SCALED_IMU is nothing to warn about.
            Some(Ekf2BiasStop::NoScaledImu) => {
                tracing::info!("{}", Ekf2BiasStop::NoScaledImu.describe())
            }
            Some(why) => tracing::warn!(
                checks_failed = s.restorer.checks_failed,
                pairs = s.restorer.pairs,
                was_restoring,
                frozen = s.restoring(),
                "{}",
                why.describe()
            ),
            None => {}
        }
        if gate == Ekf2BiasGate::Restore && self.counters.ekf2_bias_restoring_since.is_none() {
            self.counters.ekf2_bias_restoring_since = Some(local_us);
            if let Some((g, a)) = s.restorer.bias() {
                tracing::info!(
                    gyro_mradps = ?(g * 1e3).as_slice(),
                    accel_mps2 = ?a.as_slice(),
                    same_imu = ?s.restorer.same_imu(),
                    "PX4's EKF2 biases restored to HIGHRES_IMU from SCALED_IMU"
                );
            }
        }
        gate
    }

    /// Why restoring PX4's EKF2 biases stopped (or never began), if it did.
    pub fn ekf2_bias_stopped(&self) -> Option<Ekf2BiasStop> {
        self.ekf2_bias.as_ref().and_then(Ekf2BiasSession::stopped)
    }

    /// PX4's EKF2 biases added back (gyro rad/s, accelerometer m/s²), while
    /// they are.
    pub fn ekf2_bias(&self) -> Option<(nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)> {
        self.ekf2_bias.as_ref().and_then(Ekf2BiasSession::bias)
    }

    /// The autopilot's IMU processing in force, once known.
    pub fn imu_filter(&self) -> Option<ImuUpstream> {
        self.imu_filter.as_ref().and_then(FilterQuery::resolved)
    }

    /// Feeds the filter query a message from the autopilot and, once the
    /// values are known, gives them to the estimator (before its first
    /// IMU sample: those wait until then).
    fn learn_imu_filter(&mut self, msg: &MavMessage, local_us: u64, step: &mut Step) {
        if self.imu_filter_applied {
            // A value changed on the autopilot (ArduPilot announces every
            // set): the time line cannot follow, so it is only reported.
            let (Some(p), Some(q)) = (decode_param_value(msg), self.imu_filter.as_ref()) else {
                return;
            };
            let (Some(c), Some(applied), Some(kind)) = (
                q.resolved(),
                q.value_in_force(&p.name),
                self.autopilot.map(|a| a.kind),
            ) else {
                return;
            };
            let from_autopilot = matches!(
                c.source,
                UpstreamSource::Autopilot | UpstreamSource::AutopilotDefaults
            );
            let now = p.number(param_encoding(kind));
            if from_autopilot && now.is_some_and(|v| (v - applied).abs() > 1e-3) {
                step.imu_filter_changed = Some(p);
            }
            return;
        }
        let Some(q) = self.imu_filter.as_mut() else {
            return;
        };
        if let Some(p) = decode_param_value(msg) {
            q.on_param_value(&p);
        }
        q.time_out(local_us);
        if let Some(c) = q.resolved() {
            // Validated on the way in, and set before the first IMU
            // sample (they wait for it): refused only by a bug.
            let set = self.estimator.set_imu_upstream(c.upstream);
            debug_assert!(set, "upstream IMU processing {c:?} refused");
            self.imu_filter_applied = true;
            step.imu_filter = Some(c);
            // PX4: every integrated sample must be streamed for SCALED_IMU
            // to pair (`px4_ekf2_bias = "auto"`).
            let imu_interval_s = self
                .plan
                .as_ref()
                .and_then(|p| p.requests.first())
                .map_or(0.0, |r| f64::from(r.interval_us) * 1e-6);
            if let Some(s) = self.ekf2_bias.as_mut() {
                if let Some(why) =
                    s.on_integration_interval(c.upstream.integration_interval_s, imu_interval_s)
                {
                    tracing::warn!(
                        integration_interval_ms = c.upstream.integration_interval_s * 1e3,
                        highres_interval_ms = imu_interval_s * 1e3,
                        "{}",
                        why.describe()
                    );
                    step.ekf2_bias_stop = Some((why, s.restoring()));
                }
            }
        }
    }

    /// Handles one inbound message received on a `role` link at `local_us`.
    pub fn handle(
        &mut self,
        role: Role,
        local_us: u64,
        header: &MavHeader,
        msg: &MavMessage,
    ) -> Step {
        self.counters.messages += 1;
        let mut step = Step::default();
        if role != Role::Autopilot {
            self.counters.other_source += 1;
            return step;
        }
        if self.autopilot.is_none() {
            if let Some(ap) = autopilot::detect(header, msg, self.cfg.link.target_sysid) {
                self.decode_opts = DecodeOptions::for_autopilot(ap.mav_autopilot());
                let plan = StreamPlan::for_autopilot(ap.kind, &self.cfg.streams);
                if plan
                    .requests
                    .iter()
                    .any(|r| r.msg_id == crate::autopilot::MSG_SCALED_IMU)
                    && plan.imu.msg_id == crate::autopilot::MSG_HIGHRES_IMU
                {
                    self.ekf2_bias = self.cfg.streams.px4_ekf2_bias.mode().map(|m| {
                        Ekf2BiasSession::new(m, local_us, self.cfg.streams.imu_lowpass_wait_s)
                    });
                }
                // The IMU streamed (ArduPilot's RAW_IMU is IMU 0 whatever
                // `imu_index` says): its notches are the ones that count.
                let streamed_imu = plan.imu.index;
                self.plan = Some(plan);
                let imu = &self.cfg.estimator.imu;
                self.imu_filter = Some(
                    FilterQuery::new(
                        &ap,
                        self.cfg.streams.imu_lowpass,
                        UpstreamImu::of_config(imu),
                        self.cfg.streams.imu_lowpass_wait_s,
                        local_us,
                    )
                    .for_imu(streamed_imu),
                );
                self.autopilot = Some(ap);
                step.detected = Some(ap);
            }
        }
        let Some(ap) = self.autopilot else {
            if decode::decode(msg, &self.decode_opts).is_some() {
                self.counters.before_detection += 1;
            } else {
                self.counters.other_source += 1;
            }
            return step;
        };
        if header.system_id != u32::from(ap.system_id) || header.component_id != ap.component_id {
            self.counters.other_source += 1;
            return step;
        }
        self.counters.from_autopilot += 1;
        step.from_autopilot = true;
        self.learn_imu_filter(msg, local_us, &mut step);
        if let Some(v) = decode_autopilot_version(msg) {
            self.on_firmware(ap, v, &mut step);
            return step;
        }
        match msg {
            MavMessage::TIMESYNC(ts) if ts.tc1 != 0 => {
                if self.clock.timesync_response(ts.tc1, ts.ts1, local_us) {
                    self.counters.timesync_answers += 1;
                }
                return step;
            }
            MavMessage::ATTITUDE(a) => {
                self.on_attitude(a, local_us);
                return step;
            }
            MavMessage::SYSTEM_TIME(st) if st.time_unix_usec > 0 => {
                // Kept for GPS_INPUT's week / time of week; a time outside
                // 2000–2200 (no GPS time yet, a corrupt field) is not used.
                let plausible =
                    (PLAUSIBLE_UNIX_US.0..PLAUSIBLE_UNIX_US.1).contains(&st.time_unix_usec);
                match (plausible, i64::try_from(local_us)) {
                    (true, Ok(local)) => {
                        self.unix_minus_local_us = Some(st.time_unix_usec as i64 - local);
                    }
                    _ => self.counters.implausible_system_time += 1,
                }
                return step;
            }
            _ => {}
        }
        let outcome = decode::decode(msg, &self.decode_opts);
        self.decode_stats.record(&outcome);
        let plan = self.plan.clone();
        let Some(plan) = plan else { return step };
        let reboots_before = self.clock.stats().reboots;
        match outcome {
            None => {}
            Some(Err(e)) => step.decode_error = Some(e.to_string()),
            Some(Ok(Decoded::Imu(mut imu))) => {
                let msg_id = mavins_link::frame::message_id(msg);
                let ours = msg_id == plan.imu.msg_id && imu.imu_index == plan.imu.index;
                if let (Some(r), SourceTime::BootMs(ms), true) = (
                    self.ekf2_bias.as_mut(),
                    imu.time,
                    imu.source == ImuSource::ScaledImu,
                ) {
                    if r.on_scaled(ms, imu.gyro_radps, imu.accel_mps2) {
                        self.counters.ekf2_bias_pairs += 1;
                    } else {
                        self.counters.ekf2_bias_unpaired += 1;
                    }
                    return step;
                }
                if let (true, Some(r), SourceTime::Usec(us)) =
                    (ours, self.ekf2_bias.as_mut(), imu.time)
                {
                    r.on_highres(us, imu.gyro_radps, imu.accel_mps2);
                }
                let ekf2_gate = if ours {
                    self.ekf2_bias_gate(local_us, &mut step)
                } else {
                    Ekf2BiasGate::AsSent
                };
                if !ours {
                    self.counters.other_stream += 1;
                } else if !self.imu_filter_applied || ekf2_gate == Ekf2BiasGate::Hold {
                    self.counters.imu_waiting_for_filter += 1;
                } else {
                    if let (Ekf2BiasGate::Restore, Some(s)) = (ekf2_gate, self.ekf2_bias.as_ref()) {
                        (imu.gyro_radps, imu.accel_mps2) =
                            s.restore(imu.gyro_radps, imu.accel_mps2);
                    }
                    self.last_imu_local_us = Some(local_us);
                    let stream = StreamId::Imu {
                        msg_id,
                        index: imu.imu_index,
                    };
                    match self.clock.map(stream, imu.time.as_us(), local_us) {
                        Err(_) => self.counters.imu_clock_drops += 1,
                        Ok(t_us) => {
                            self.counters.imu_used += 1;
                            let sample = imu.to_sample(t_us);
                            let res = self.estimator.push_imu(&sample);
                            self.outage_calibration.push_imu(
                                &self.estimator,
                                &sample,
                                res.as_ref().ok().and_then(Option::as_ref),
                            );
                            self.refresh_health();
                            match res {
                                Err(_) => self.counters.imu_rejected += 1,
                                Ok(None) => {}
                                Ok(Some(mut nav)) => {
                                    self.outage_calibration.apply_to_output(&mut nav);
                                    if nav_is_finite(&nav) {
                                        self.counters.estimates += 1;
                                        self.last_estimate = Some(nav);
                                        step.estimate = Some(nav);
                                    } else {
                                        self.counters.nonfinite_estimates += 1;
                                    }
                                }
                            }
                        }
                    }
                }
            }
            Some(Ok(Decoded::Gps(gps))) => {
                if gps.gps_index != plan.gps_index {
                    self.counters.other_stream += 1;
                } else {
                    self.last_gps_local_us = Some(local_us);
                    let stream = StreamId::Gps {
                        index: gps.gps_index,
                    };
                    match self.clock.map(stream, gps.time.as_us(), local_us) {
                        Err(_) => self.counters.gps_clock_drops += 1,
                        Ok(t_us) => match gps.to_sample(t_us, &self.cfg.gps.sample_options()) {
                            Err(_) => self.counters.gps_unusable += 1,
                            Ok(sample) => {
                                self.counters.gps_used += 1;
                                let fused_before = self.fusions();
                                let res = self.estimator.push_gps(&sample);
                                if self.fusions() != fused_before {
                                    // Fused at once: the σ is the fused one
                                    // again, whatever the last solution was.
                                    self.outage_calibration.gps_fused();
                                }
                                self.refresh_health();
                                match res {
                                    Err(_) => self.counters.gps_rejected += 1,
                                    Ok(()) => {
                                        if self.origin.is_none() {
                                            self.origin = Some(sample.position);
                                        }
                                        self.last_gps = Some(sample);
                                    }
                                }
                            }
                        },
                    }
                }
            }
        }
        if self.clock.stats().reboots > reboots_before {
            self.counters.reboots += 1;
            step.rebooted = true;
            // EKF2 restarted with the autopilot: its biases are learnt
            // afresh (the last ones in use meanwhile).
            if let Some(s) = self.ekf2_bias.as_mut() {
                s.on_reboot(local_us);
            }
        }
        step
    }
}

impl Pipeline {
    /// The autopilot's attitude → the estimator's external attitude.
    fn on_attitude(&mut self, a: &ATTITUDE_DATA, local_us: u64) {
        let (roll, pitch, yaw) = (f64::from(a.roll), f64::from(a.pitch), f64::from(a.yaw));
        let src_us = u64::from(a.time_boot_ms) * 1000;
        let mapped = if roll.is_finite() && pitch.is_finite() && yaw.is_finite() {
            self.clock.map(StreamId::Attitude, src_us, local_us).ok()
        } else {
            None
        };
        match mapped {
            Some(t_us)
                if self
                    .estimator
                    .push_external_attitude(t_us, quat_from_euler(roll, pitch, yaw)) =>
            {
                self.counters.attitude_refs += 1;
            }
            _ => self.counters.attitude_rejected += 1,
        }
    }
}

/// True when every number of an estimate is finite (the estimator checks
/// position, velocity and attitude; the σ's are checked here).
pub fn nav_is_finite(nav: &NavOutput) -> bool {
    nav.position.is_finite()
        && nav.vel_ned_mps.iter().all(|v| v.is_finite())
        && nav.q_nb.coords.iter().all(|v| v.is_finite())
        && nav.sigma_pos_ned_m.iter().all(|v| v.is_finite())
        && nav.sigma_vel_ned_mps.iter().all(|v| v.is_finite())
        && nav.sigma_att_rad.iter().all(|v| v.is_finite())
        && nav.omega_b_radps.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ImuLowPassSource;
    use crate::imu_filter::UpstreamSource;
    use mavins_link::dialect::{self as apm, MavAutopilot, MavModeFlag, MavState, MavType};
    use mavins_link::params::{param_value, param_value_int32_bytewise};

    const HEADER: MavHeader = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };

    fn heartbeat(autopilot: MavAutopilot, mavtype: MavType) -> MavMessage {
        MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn raw_imu(time_usec: u64) -> MavMessage {
        MavMessage::RAW_IMU(apm::RAW_IMU_DATA {
            time_usec,
            zacc: -1000,
            ..Default::default()
        })
    }

    /// The pipeline after one HEARTBEAT of `autopilot` flying `mavtype` at
    /// local time 1 ms.
    fn detected(cfg: &OnboardConfig, autopilot: MavAutopilot, mavtype: MavType) -> Pipeline {
        let mut p = Pipeline::new(cfg);
        let step = p.handle(
            Role::Autopilot,
            1_000,
            &HEADER,
            &heartbeat(autopilot, mavtype),
        );
        assert!(step.detected.is_some());
        p
    }

    /// GIVEN `[streams] imu_index = 1` on ArduPilot, whose RAW_IMU (what
    /// `auto` takes) is IMU 0 WHEN its first notch is on (not on all IMUs)
    /// THEN the notch counts: it is the streamed IMU's.
    #[test]
    fn ardupilots_notch_counts_for_the_imu_actually_streamed() {
        let mut cfg = OnboardConfig::default();
        cfg.streams.imu_index = 1;
        let ardupilot = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let mut p = detected(&cfg, ardupilot, MavType::MAV_TYPE_QUADROTOR);
        let mut step = Step::default();
        for (k, (n, v)) in [
            ("INS_GYRO_FILTER", 20.0),
            ("INS_ACCEL_FILTER", 20.0),
            ("INS_HNTC2_ENABLE", 0.0),
            ("INS_HNTCH_ENABLE", 1.0),
            ("INS_HNTCH_FREQ", 80.0),
            ("INS_HNTCH_BW", 40.0),
            ("INS_HNTCH_ATT", 40.0),
            ("INS_HNTCH_HMNCS", 3.0),
            ("INS_HNTCH_OPTS", 0.0),
            ("INS_HNTCH_MODE", 1.0),
        ]
        .into_iter()
        .enumerate()
        {
            let m = param_value(n, v, k as u16, 10).expect("valid");
            step = p.handle(Role::Autopilot, 10_000 + k as u64, &HEADER, &m);
        }
        let c = step.imu_filter.expect("known after the last answer");
        let want = mavins_core::notch::HarmonicNotch::ARDUPILOT_DEFAULT
            .delay_s(mavins_core::notch::ARDUPILOT_GYRO_BACKEND_HZ);
        assert_eq!(c.upstream.gyro_notch_delay_s, want);
        let got = p.estimator().health().imu_filter_delay_s * 1e3;
        assert!(
            (got - delay_ms(20.0) - want * 1e3).abs() < 0.002,
            "{got} ms"
        );
    }

    /// PX4 detected with `mode`, IMU_INTEG_RATE answered, then `n`
    /// HIGHRES_IMU at 200 Hz with EKF2's bias `b_g` / `b_a` subtracted and a
    /// SCALED_IMU of every fourth sample without it — of the same sample,
    /// or of a second IMU with its own bias and noise (`other`).
    fn px4_with_ekf2_bias(
        mode: crate::config::Px4Ekf2Bias,
        n: u64,
        other: bool,
        b_g: nalgebra::Vector3<f64>,
        b_a: nalgebra::Vector3<f64>,
    ) -> Pipeline {
        use mavins_core::sample::ImuSample;
        use mavins_link::autopilot::{highres_imu, scaled_imu, Quantise};
        use nalgebra::Vector3;
        let mut cfg = OnboardConfig::default();
        cfg.streams.px4_ekf2_bias = mode;
        let mut p = detected(
            &cfg,
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_QUADROTOR,
        );
        let rate = param_value_int32_bytewise("IMU_INTEG_RATE", 200, 0, 1).expect("valid");
        p.handle(Role::Autopilot, 2_000, &HEADER, &rate);
        for k in 0..n {
            let t_us = 10_000_000 + k * 5_000;
            let wiggle = 2.5e-3 * ((k as f64) * 0.37).sin();
            let truth = ImuSample {
                t_us,
                gyro_radps: Vector3::new(0.1 + wiggle, -0.05 - wiggle, 0.2 + 0.7 * wiggle),
                accel_mps2: Vector3::new(0.3 + 5.0 * wiggle, -0.1, -9.8 + 3.0 * wiggle),
                temperature_c: None,
            };
            let sent = ImuSample {
                gyro_radps: truth.gyro_radps - b_g,
                accel_mps2: truth.accel_mps2 - b_a,
                ..truth
            };
            let local = 20_000 + k * 5_000;
            p.handle(
                Role::Autopilot,
                local,
                &HEADER,
                &highres_imu(t_us, &sent, None),
            );
            if k % 4 == 0 {
                // A second IMU: its own bias and noise of ±1.5 mrad/s,
                // ±15 mG (a deterministic stand-in for noise).
                let jitter = ((k as f64) * 2.39).sin();
                let scaled = if other {
                    ImuSample {
                        gyro_radps: truth.gyro_radps
                            + Vector3::new(1e-3, 2e-3, -1e-3)
                            + Vector3::new(1.5e-3 * jitter, -1.5e-3 * jitter, 0.0),
                        accel_mps2: truth.accel_mps2 + Vector3::repeat(0.15 * jitter),
                        ..truth
                    }
                } else {
                    truth
                };
                let s = scaled_imu((t_us / 1000) as u32, &scaled, Quantise::TowardZero);
                p.handle(Role::Autopilot, local + 100, &HEADER, &s);
            }
        }
        p
    }

    /// GIVEN PX4 with `px4_ekf2_bias = "auto"` WHEN it integrates at 400 Hz
    /// (`IMU_INTEG_RATE`), faster than the 4 ms HIGHRES_IMU asked THEN the
    /// restore stops at once (SCALED_IMU's sample is often not streamed),
    /// said in the step; at 250 Hz it goes on.
    #[test]
    fn px4_integrating_faster_than_highres_imu_streams_is_not_restored() {
        for (rate, stops) in [(400, true), (250, false), (200, false)] {
            let mut p = detected(
                &OnboardConfig::default(),
                MavAutopilot::MAV_AUTOPILOT_PX4,
                MavType::MAV_TYPE_QUADROTOR,
            );
            let m = param_value_int32_bytewise("IMU_INTEG_RATE", rate, 0, 1).expect("valid");
            let step = p.handle(Role::Autopilot, 2_000, &HEADER, &m);
            assert_eq!(
                step.ekf2_bias_stop,
                stops.then_some((Ekf2BiasStop::NotEverySampleStreamed, false)),
                "{rate} Hz"
            );
            assert_eq!(
                p.ekf2_bias_stopped(),
                stops.then_some(Ekf2BiasStop::NotEverySampleStreamed)
            );
        }
    }

    /// GIVEN PX4 detected with `px4_ekf2_bias = "auto"` WHEN its requests
    /// are polled THEN AUTOPILOT_VERSION is asked at once, again every 2 s,
    /// three times at most; WHEN it answers v1.13.3 THEN the asks stop and
    /// the restore ends (its SCALED_IMU gyro is scaled by the accelerometer's
    /// interval); v1.14.0, v1.15.4, and an ArduPilot reporting 1.13.3,
    /// change nothing.
    #[test]
    fn px4_before_1_14_ends_the_ekf2_bias_restore_and_the_version_is_asked_until_answered() {
        use mavins_link::firmware::{autopilot_version, FirmwareVersion};
        let asks = |p: &mut Pipeline, t: u64| {
            p.autopilot_requests(t)
                .iter()
                .filter(|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.param1 == 148.0))
                .count()
        };
        let px4 = MavAutopilot::MAV_AUTOPILOT_PX4;
        let mut p = detected(&OnboardConfig::default(), px4, MavType::MAV_TYPE_QUADROTOR);
        let times = [
            1_000, 1_500_000, 2_001_000, 3_000_000, 4_001_000, 6_001_000, 8_001_000,
        ];
        let n: Vec<usize> = times.iter().map(|&t| asks(&mut p, t)).collect();
        assert_eq!(n, [1, 0, 1, 0, 1, 0, 0], "three asks, 2 s apart");
        for (version, stops) in [
            (FirmwareVersion::release(1, 13, 3), true),
            (FirmwareVersion::release(1, 12, 0), true),
            (FirmwareVersion::release(1, 14, 0), false),
            (FirmwareVersion::release(1, 15, 4), false),
        ] {
            let mut p = detected(&OnboardConfig::default(), px4, MavType::MAV_TYPE_QUADROTOR);
            assert_eq!(asks(&mut p, 1_000), 1);
            let step = p.handle(
                Role::Autopilot,
                5_000,
                &HEADER,
                &autopilot_version(version, 1),
            );
            assert_eq!(step.firmware, Some(Some(version)));
            assert_eq!(p.firmware(), Some(Some(version)));
            assert_eq!(
                step.ekf2_bias_stop,
                stops.then_some((Ekf2BiasStop::ScaledImuGyroScaling, false)),
                "{version}"
            );
            assert_eq!(asks(&mut p, 3_000_000), 0, "answered: not asked again");
        }
        // ArduPilot 1.13 (a number PX4 uses) is not PX4.
        let ardupilot = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let mut p = detected(
            &OnboardConfig::default(),
            ardupilot,
            MavType::MAV_TYPE_QUADROTOR,
        );
        let m = autopilot_version(FirmwareVersion::release(1, 13, 3), 1);
        assert_eq!(
            p.handle(Role::Autopilot, 5_000, &HEADER, &m).ekf2_bias_stop,
            None
        );
    }

    /// GIVEN a detected autopilot WHEN SYSTEM_TIME carries a Unix time
    /// outside 2000–2200 (u64::MAX, i64::MAX: the subtraction from the local
    /// clock would overflow) THEN it is counted and not used; a plausible
    /// one is used.
    #[test]
    fn an_implausible_system_time_is_counted_not_used() {
        use mavins_link::dialect::SYSTEM_TIME_DATA;
        let mut p = detected(
            &OnboardConfig::default(),
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_QUADROTOR,
        );
        for t in [u64::MAX, i64::MAX as u64, 1, 7_300_000_000_000_000] {
            let m = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: t,
                time_boot_ms: 1000,
            });
            p.handle(Role::Autopilot, 5_000, &HEADER, &m);
            assert!(p.unix_minus_local_us.is_none(), "{t}");
        }
        assert_eq!(p.counters().implausible_system_time, 4);
        let m = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: 1_780_272_000_000_000,
            time_boot_ms: 1000,
        });
        p.handle(Role::Autopilot, 5_000, &HEADER, &m);
        assert_eq!(p.unix_minus_local_us, Some(1_780_272_000_000_000 - 5_000));
    }

    /// GIVEN PX4 WHEN HIGHRES_IMU carries EKF2's bias subtracted and
    /// SCALED_IMU the same samples without THEN (`auto`, the default)
    /// SCALED_IMU is asked for, paired (not given to the estimator), the IMU
    /// waits for 20 checks of the pairs (≈ 0.4 s), and the bias restored is
    /// EKF2's within a count's rounding averaged down; `restore` waits for
    /// ten pairs only; WHEN SCALED_IMU is another IMU THEN `auto` passes
    /// HIGHRES_IMU as sent after the check, `restore` restores anyway;
    /// `as-sent` asks for nothing.
    #[test]
    fn px4s_ekf2_bias_is_learnt_from_paired_scaled_imu() {
        use crate::config::Px4Ekf2Bias;
        use nalgebra::Vector3;
        let asks_scaled_imu = |p: &Pipeline| {
            p.plan
                .as_ref()
                .is_some_and(|plan| plan.requests.iter().any(|r| r.msg_id == 26))
        };
        let px4 = MavAutopilot::MAV_AUTOPILOT_PX4;
        let mut cfg = OnboardConfig::default();
        assert_eq!(cfg.streams.px4_ekf2_bias, Px4Ekf2Bias::Auto);
        assert!(asks_scaled_imu(&detected(
            &cfg,
            px4,
            MavType::MAV_TYPE_QUADROTOR
        )));
        cfg.streams.px4_ekf2_bias = Px4Ekf2Bias::AsSent;
        assert!(!asks_scaled_imu(&detected(
            &cfg,
            px4,
            MavType::MAV_TYPE_QUADROTOR
        )));

        let b_g = Vector3::new(4e-3, -3e-3, 2e-3);
        let b_a = Vector3::new(0.05, -0.02, 0.08);
        for (mode, other, waits, restores) in [
            (Px4Ekf2Bias::Auto, false, 80..=86, true),
            (Px4Ekf2Bias::Restore, false, 36..=40, true),
            (Px4Ekf2Bias::Auto, true, 80..=86, false),
            (Px4Ekf2Bias::Restore, true, 36..=40, true),
        ] {
            let p = px4_with_ekf2_bias(mode, 400, other, b_g, b_a);
            let c = p.counters();
            println!(
                "{mode:?}, other IMU {other}: pairs {}, unpaired {}, waited {}, restoring {}",
                c.ekf2_bias_pairs,
                c.ekf2_bias_unpaired,
                c.imu_waiting_for_filter,
                p.ekf2_bias().is_some()
            );
            assert_eq!((c.ekf2_bias_pairs, c.ekf2_bias_unpaired), (100, 0));
            assert!(
                waits.contains(&c.imu_waiting_for_filter),
                "{}",
                c.imu_waiting_for_filter
            );
            assert_eq!(c.imu_used + c.imu_waiting_for_filter, 400);
            assert_eq!(p.ekf2_bias().is_some(), restores);
            assert_eq!(c.ekf2_bias_restoring_since.is_some(), restores);
            if restores && !other {
                let (g, a) = p.ekf2_bias().expect("known");
                println!(
                    "EKF2 bias learnt: gyro {:?} mrad/s, accel {:?} mG",
                    (g * 1e3).as_slice(),
                    (a / 9.80665e-3).as_slice()
                );
                assert!((g - b_g).amax() < 0.3e-3, "{g}");
                assert!((a - b_a).amax() < 0.005, "{a}");
            }
        }
    }

    /// The continuous two-pole Butterworth's delay at DC: √2 / (2π f_c), ms.
    fn delay_ms(f_hz: f64) -> f64 {
        2f64.sqrt() / (2.0 * std::f64::consts::PI * f_hz) * 1e3
    }

    /// GIVEN ArduPilot (auto) WHEN it answers the two parameter reads THEN
    /// its cutoffs are the estimator's, and the IMU messages before the
    /// answer waited (counted); GIVEN it stays silent THEN its defaults for
    /// the vehicle after the wait; PX4 and `configured` are known at once.
    #[test]
    fn the_autopilots_imu_filter_is_read_from_it_before_the_first_imu_sample() {
        let auto = OnboardConfig::default();
        let ardupilot = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let mut p = detected(&auto, ardupilot, MavType::MAV_TYPE_QUADROTOR);
        let asked: Vec<String> = p
            .autopilot_requests(1_000)
            .iter()
            .filter_map(|m| mavins_link::params::requested_name(m).map(|r| r.2))
            .collect();
        assert_eq!(
            asked,
            [
                "INS_GYRO_FILTER",
                "INS_ACCEL_FILTER",
                "INS_HNTCH_ENABLE",
                "INS_HNTC2_ENABLE"
            ]
        );
        for k in 0..3u64 {
            p.handle(
                Role::Autopilot,
                2_000 + k * 5_000,
                &HEADER,
                &raw_imu(10_000_000 + k * 5_000),
            );
        }
        assert_eq!(p.counters().imu_waiting_for_filter, 3);
        assert_eq!(p.counters().imu_used, 0);
        let gyro = param_value("INS_GYRO_FILTER", 60.0, 0, 2).expect("valid");
        let accel = param_value("INS_ACCEL_FILTER", 10.0, 1, 2).expect("valid");
        assert_eq!(
            p.handle(Role::Autopilot, 20_000, &HEADER, &gyro).imu_filter,
            None
        );
        assert_eq!(
            p.handle(Role::Autopilot, 21_000, &HEADER, &accel)
                .imu_filter,
            None
        );
        // Both harmonic notches off (ArduPilot's default).
        let off = |n| param_value(n, 0.0, 2, 4).expect("valid");
        p.handle(Role::Autopilot, 21_500, &HEADER, &off("INS_HNTCH_ENABLE"));
        let step = p.handle(Role::Autopilot, 21_600, &HEADER, &off("INS_HNTC2_ENABLE"));
        let c = step.imu_filter.expect("known");
        assert_eq!(c.upstream, UpstreamImu::lowpass(60.0, 10.0));
        assert_eq!(c.source, UpstreamSource::Autopilot);
        let got = p.estimator().health().imu_filter_delay_s * 1e3;
        assert!((got - delay_ms(10.0)).abs() < 0.001, "{got} ms");
        p.handle(Role::Autopilot, 25_000, &HEADER, &raw_imu(10_020_000));
        assert_eq!(p.counters().imu_used, 1);

        // Set on the autopilot later: reported, not used.
        let changed = param_value("INS_GYRO_FILTER", 40.0, 0, 2).expect("valid");
        let step = p.handle(Role::Autopilot, 30_000, &HEADER, &changed);
        assert_eq!(step.imu_filter_changed.map(|p| p.value), Some(40.0));
        assert_eq!(
            p.imu_filter().map(|c| c.upstream.gyro_lowpass_hz),
            Some(60.0)
        );
        let same = p.handle(Role::Autopilot, 31_000, &HEADER, &accel);
        assert_eq!(same.imu_filter_changed, None);

        // Silent, and nothing ever sent (a replay): ArduRover's 4 / 10 Hz
        // once 3 s have passed since the detection.
        let mut p = detected(&auto, ardupilot, MavType::MAV_TYPE_GROUND_ROVER);
        let hb = heartbeat(ardupilot, MavType::MAV_TYPE_GROUND_ROVER);
        assert_eq!(
            p.handle(Role::Autopilot, 3_000_000, &HEADER, &hb)
                .imu_filter,
            None
        );
        let c = p
            .handle(Role::Autopilot, 3_001_000, &HEADER, &hb)
            .imu_filter
            .expect("timed out");
        assert_eq!(c.upstream, UpstreamImu::lowpass(4.0, 10.0));
        assert_eq!(c.source, UpstreamSource::AutopilotDefaults);
        let got = p.estimator().health().imu_filter_delay_s * 1e3;
        assert!((got - delay_ms(4.0)).abs() < 0.001, "{got} ms");

        // PX4: IMU_INTEG_RATE asked; its bytewise answer of 200 Hz is a
        // 5 ms mean, 2.5 ms late. Changed later: reported, not used.
        let mut p = detected(
            &auto,
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_QUADROTOR,
        );
        let asked: Vec<String> = p
            .autopilot_requests(1_000)
            .iter()
            .filter_map(|m| mavins_link::params::requested_name(m).map(|r| r.2))
            .collect();
        assert_eq!(asked, ["IMU_INTEG_RATE"]);
        assert_eq!(p.imu_filter(), None);
        let rate = |hz| param_value_int32_bytewise("IMU_INTEG_RATE", hz, 0, 1).expect("valid");
        let step = p.handle(Role::Autopilot, 2_000, &HEADER, &rate(200));
        let c = step.imu_filter.expect("known");
        assert_eq!(c.source, UpstreamSource::Autopilot);
        let got = p.estimator().health().imu_filter_delay_s * 1e3;
        assert!((got - 2.5).abs() < 1e-9, "{got} ms");
        let changed = p.handle(Role::Autopilot, 3_000, &HEADER, &rate(400));
        assert!(changed.imu_filter_changed.is_some());
        let same = p.handle(Role::Autopilot, 4_000, &HEADER, &rate(200));
        assert_eq!(same.imu_filter_changed, None);

        // Another autopilot: instantaneous and unfiltered, nothing asked.
        let mut p = detected(
            &auto,
            MavAutopilot::MAV_AUTOPILOT_GENERIC,
            MavType::MAV_TYPE_QUADROTOR,
        );
        // (Only the firmware version: no parameter reads.)
        assert!(!p
            .autopilot_requests(1_000)
            .iter()
            .any(|m| matches!(m, MavMessage::PARAM_REQUEST_READ(_))));
        assert_eq!(
            p.imu_filter().map(|c| c.source),
            Some(UpstreamSource::NotFiltered)
        );
        assert_eq!(p.estimator().health().imu_filter_delay_s, 0.0);

        // Configured: the estimator's own cutoffs, whatever the autopilot.
        let mut tuned = OnboardConfig::default();
        tuned.streams.imu_lowpass = ImuLowPassSource::Configured;
        tuned.estimator.imu.gyro_lowpass_hz = 40.0;
        tuned.estimator.imu.accel_lowpass_hz = 20.0;
        let mut p = detected(&tuned, ardupilot, MavType::MAV_TYPE_FIXED_WING);
        // (Only the firmware version: no parameter reads.)
        assert!(!p
            .autopilot_requests(1_000)
            .iter()
            .any(|m| matches!(m, MavMessage::PARAM_REQUEST_READ(_))));
        let got = p.estimator().health().imu_filter_delay_s * 1e3;
        assert!((got - delay_ms(20.0)).abs() < 0.001, "{got} ms");
    }
}
