//! The estimator task: owns the [`Pipeline`], the stream supervisor, the
//! recorder and the telemetry state; receives every link's messages through
//! one channel and queues outbound messages on each link's channel. No locks,
//! no globals: one task owns the state.
//!
//! Timers: HEARTBEAT (`link.heartbeat_hz`), ESTIMATOR_STATUS
//! (`telemetry.estimator_status_hz`), NAMED_VALUE_FLOAT
//! (`telemetry.named_value_hz`), stream supervision, STATUSTEXT events and
//! TIMESYNC requests (1 Hz), recording flush (`record.flush_interval_s`).

use std::fmt;
use std::future::Future;
use std::time::Duration;

use mavins_core::estimator::planning::GpsGeometry;
use mavins_core::estimator::{NavOutput, Phase};
use mavins_core::geodesy::LocalNed;
use mavins_link::decode::{DecodeOptions, DecodeStats};
use mavins_link::dialect::{MavSeverity, MavState};
use mavins_link::frame::message_id;
use mavins_link::outbound;
use mavins_link::{LinkStats, MavHeader, MavMessage};
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;
use tracing::{debug, info, warn};

use crate::advice::{Advisor, ADVICE_IMU_RATE_HZ};

mod flying;
use crate::autopilot::{Autopilot, StreamAction, StreamSupervisor};
use crate::clock::ClockStats;
use crate::config::{ImuLowPassSource, OnboardConfig, OutputMode};
use crate::imu_filter::{fallback_text, ImuUpstream, UpstreamSource};
use crate::links::{LinkEvent, LinkSpec, LocalClock};
use crate::outputs::{self, Gate, OutputContext};
use crate::pacing::RxPacer;
use crate::pipeline::{IngressCounters, Pipeline, Role};
use crate::record::Recorder;
use crate::telemetry::{self, Event, EventKind, EventMonitor, Snapshot};

/// The node's view of one link.
#[derive(Debug)]
pub struct NodeLink {
    /// Identity.
    pub spec: LinkSpec,
    /// Outbound queue of the link task.
    pub tx: mpsc::Sender<(MavHeader, MavMessage)>,
    up: bool,
    ups: u64,
    closed: LinkStats,
    current: LinkStats,
    dropped_outbound: u64,
}

impl NodeLink {
    /// A link table entry.
    pub fn new(spec: LinkSpec, tx: mpsc::Sender<(MavHeader, MavMessage)>) -> Self {
        Self {
            spec,
            tx,
            up: false,
            ups: 0,
            closed: LinkStats::default(),
            current: LinkStats::default(),
            dropped_outbound: 0,
        }
    }

    fn total(&self) -> LinkStats {
        self.closed.plus(&self.current)
    }
}

/// Per-link figures of a run.
#[derive(Debug, Clone)]
pub struct LinkSummary {
    /// URL.
    pub url: String,
    /// Role.
    pub role: Role,
    /// Counters over all connections.
    pub stats: LinkStats,
    /// Times the link came up.
    pub connections: u64,
    /// Outbound messages dropped because the link's queue was full.
    pub dropped_outbound: u64,
    /// MAVLink 2 signing was on for this link.
    pub signed: bool,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Wall time, s.
    pub duration_s: f64,
    /// The autopilot, if detected.
    pub autopilot: Option<Autopilot>,
    /// Links.
    pub links: Vec<LinkSummary>,
    /// Ingress counters.
    pub ingress: IngressCounters,
    /// Decoder counters.
    pub decode: DecodeStats,
    /// Clock alignment.
    pub clock: ClockStats,
    /// Estimates sent to the autopilot.
    pub outputs_sent: u64,
    /// STATUSTEXTs sent / suppressed by the rate limit.
    pub statustexts: (u64, u64),
    /// Messages recorded (when recording).
    pub recorded: Option<u64>,
    /// Last estimate.
    pub last_estimate: Option<NavOutput>,
    /// Phase at the end.
    pub phase: Phase,
    /// Fly mode's counters (fly mode only).
    pub fly: Option<crate::fly::FlyCounters>,
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "mavins-onboard ran {:.1} s", self.duration_s)?;
        match &self.autopilot {
            Some(a) => writeln!(
                f,
                "  autopilot: {:?} sysid {} compid {}",
                a.kind, a.system_id, a.component_id
            )?,
            None => writeln!(f, "  autopilot: not detected")?,
        }
        for l in &self.links {
            writeln!(
                f,
                "  link {} ({:?}): {} frames in, {} sent, {} parse errors, {} I/O errors, {} connections, {} dropped outbound",
                l.url,
                l.role,
                l.stats.frames_ok,
                l.stats.frames_sent,
                l.stats.parse_errors,
                l.stats.io_errors,
                l.connections,
                l.dropped_outbound
            )?;
            if l.signed {
                writeln!(
                    f,
                    "    signed (MAVLink 2): {} accepted, {} rejected ({} unsigned, {} bad signature)",
                    l.stats.frames_ok,
                    l.stats.signing_rejected(),
                    l.stats.unsigned_rejected,
                    l.stats.bad_signatures
                )?;
            }
        }
        let i = &self.ingress;
        writeln!(
            f,
            "  ingress: {} IMU / {} GPS used, {} estimates ({} non-finite dropped), clock drops IMU {} GPS {}, estimator rejects IMU {} GPS {}, IMU before the filter cutoffs were known {}",
            i.imu_used, i.gps_used, i.estimates, i.nonfinite_estimates, i.imu_clock_drops, i.gps_clock_drops, i.imu_rejected, i.gps_rejected, i.imu_waiting_for_filter
        )?;
        let d = &self.decode;
        writeln!(
            f,
            "  decode: {} IMU, {} GPS ok; rejected non-finite {}, out of range {}, not updated {}, missing {}",
            d.imu_ok, d.gps_ok, d.non_finite, d.out_of_range, d.not_updated, d.missing
        )?;
        let c = &self.clock;
        writeln!(
            f,
            "  clock: offset from {:?}, {} duplicates, {} reordered, {} reboots, {} jumps, {} TIMESYNC round trips",
            c.offset_source, c.duplicates, c.reordered, c.reboots, c.jumps, c.timesync_rtts
        )?;
        writeln!(
            f,
            "  phase {:?}; {} estimates sent to the autopilot; STATUSTEXT {} sent, {} suppressed",
            self.phase, self.outputs_sent, self.statustexts.0, self.statustexts.1
        )?;
        if let Some(n) = self.recorded {
            writeln!(f, "  recorded {n} MCAP messages")?;
        }
        if let Some(c) = &self.fly {
            writeln!(
                f,
                "  fly: {} manoeuvres started, {} completed, {} setpoints; refused {:?}; aborted {:?}; largest tracking error {:.1} m, yaw {:.1}°",
                c.started,
                c.completed,
                c.setpoints_sent,
                c.refused,
                c.aborted,
                c.max_track_error_m,
                c.max_heading_error_deg
            )?;
        }
        if let Some(e) = &self.last_estimate {
            writeln!(
                f,
                "  last estimate: lat {:.7}° lon {:.7}° h {:.2} m, σ N/E/D {:.2}/{:.2}/{:.2} m",
                e.position.lat_rad.to_degrees(),
                e.position.lon_rad.to_degrees(),
                e.position.h_m,
                e.sigma_pos_ned_m.x,
                e.sigma_pos_ned_m.y,
                e.sigma_pos_ned_m.z
            )?;
        }
        Ok(())
    }
}

/// Longest the autopilot link is read unpaced after a TIMESYNC request of
/// ours (until the answer arrives), µs.
const TIMESYNC_AWAKE_US: u64 = 50_000;

/// The estimator task; see the [module documentation](self).
pub struct Node {
    cfg: OnboardConfig,
    clock: LocalClock,
    pipeline: Pipeline,
    supervisor: Option<StreamSupervisor>,
    links: Vec<NodeLink>,
    recorder: Option<Recorder>,
    events: EventMonitor,
    origin: Option<LocalNed>,
    last_output_us: Option<u64>,
    gate: Gate,
    /// The filter start the heading wait counts from: its `att_resets`
    /// count and the first estimate's time, µs.
    running_since: Option<(u64, u64)>,
    outputs_sent: u64,
    statustexts_sent: u64,
    sensor_rejects_at_status: u64,
    record_failed: bool,
    pacer: Option<RxPacer>,
    advisor: Advisor,
    /// The fly-mode executor, once the autopilot is known (fly mode only).
    fly: Option<crate::fly::Executor>,
    /// `--maneuvers fly` was given on the command line.
    fly_on_command_line: bool,
}

impl Node {
    /// A node over `links` (the autopilot link and GCS links), recording to
    /// `recorder` if given.
    pub fn new(
        cfg: OnboardConfig,
        clock: LocalClock,
        links: Vec<NodeLink>,
        recorder: Option<Recorder>,
    ) -> Self {
        Self {
            advisor: Advisor::new(cfg.maneuvers, ADVICE_IMU_RATE_HZ, GpsGeometry::default()),
            pipeline: Pipeline::new(&cfg),
            events: EventMonitor::new(cfg.telemetry),
            cfg,
            clock,
            supervisor: None,
            links,
            recorder,
            origin: None,
            last_output_us: None,
            gate: Gate::NotRunning,
            running_since: None,
            outputs_sent: 0,
            statustexts_sent: 0,
            sensor_rejects_at_status: 0,
            record_failed: false,
            pacer: None,
            fly: None,
            fly_on_command_line: false,
        }
    }

    /// `--maneuvers fly` was given on the command line: the second consent
    /// fly mode needs besides `[maneuvers.fly] enabled` (docs/SAFETY.md).
    pub fn with_fly_consent(mut self, on_command_line: bool) -> Self {
        self.fly_on_command_line = on_command_line;
        self
    }

    /// Paces the autopilot link's reads with `pacer` ([`crate::pacing`]).
    pub fn with_pacer(mut self, pacer: RxPacer) -> Self {
        self.pacer = Some(pacer);
        self
    }

    /// Local time at which the next output falls due (None: none flowing).
    fn next_output_due_us(&self) -> Option<u64> {
        if self.cfg.output.mode == OutputMode::None || self.gate != Gate::Open {
            return None;
        }
        let period_us = (1e6 / self.cfg.output.rate_hz) as u64;
        self.last_output_us.map(|t| t.saturating_add(period_us))
    }

    /// Runs until the event channel closes, `shutdown` completes or
    /// `run_for` has passed; finishes the recording and returns the summary.
    pub async fn run(
        mut self,
        mut rx: mpsc::Receiver<LinkEvent>,
        shutdown: impl Future<Output = ()>,
        run_for: Option<Duration>,
    ) -> RunSummary {
        let every = |hz: f64| {
            let mut i = tokio::time::interval(Duration::from_secs_f64(1.0 / hz.max(1e-3)));
            i.set_missed_tick_behavior(MissedTickBehavior::Delay);
            i
        };
        let mut heartbeat = every(self.cfg.link.heartbeat_hz);
        let mut status = every(self.cfg.telemetry.estimator_status_hz);
        let mut named = every(self.cfg.telemetry.named_value_hz);
        let mut supervise = every(1.0);
        let mut flush = every(1.0 / self.cfg.record.flush_interval_s.max(1e-3));
        let deadline =
            tokio::time::sleep(run_for.unwrap_or(Duration::from_secs(100 * 365 * 86_400)));
        tokio::pin!(shutdown);
        tokio::pin!(deadline);
        loop {
            tokio::select! {
                ev = rx.recv() => match ev {
                    Some(ev) => self.on_event(ev),
                    None => break,
                },
                _ = heartbeat.tick() => self.send_heartbeat(),
                _ = status.tick() => self.send_estimator_status(),
                _ = named.tick() => self.send_named_values(),
                _ = supervise.tick() => self.supervise(),
                _ = flush.tick() => self.flush_recording(),
                _ = &mut shutdown => { info!("shutting down"); break }
                _ = &mut deadline => { info!("run time over"); break }
            }
        }
        self.finish()
    }

    fn finish(mut self) -> RunSummary {
        let recorded = self.recorder.take().map(|r| {
            let path = r.path().display().to_string();
            match r.finish() {
                Ok(n) => {
                    info!(path, messages = n, "recording finished");
                    n
                }
                Err(e) => {
                    warn!(path, error = %e, "recording could not be finished");
                    0
                }
            }
        });
        let h = *self.pipeline.health();
        RunSummary {
            duration_s: self.clock.now_us() as f64 * 1e-6,
            autopilot: self.pipeline.autopilot().copied(),
            links: self
                .links
                .iter()
                .map(|l| LinkSummary {
                    url: l.spec.url.to_string(),
                    role: l.spec.role,
                    stats: l.total(),
                    connections: l.ups,
                    dropped_outbound: l.dropped_outbound,
                    signed: self.cfg.link.signing_key_file.is_some()
                        && (l.spec.role == Role::Gcs || self.fly_signed()),
                })
                .collect(),
            ingress: self.pipeline.counters(),
            decode: self.pipeline.decode_stats(),
            clock: self.pipeline.clock_stats(),
            outputs_sent: self.outputs_sent,
            statustexts: (self.statustexts_sent, self.events.suppressed()),
            recorded,
            last_estimate: self.pipeline.last_estimate().copied(),
            phase: h.phase,
            fly: self.fly_counters(),
        }
    }

    fn our_header(&self) -> MavHeader {
        let sysid = if self.cfg.link.sysid != 0 {
            self.cfg.link.sysid
        } else {
            self.pipeline.autopilot().map_or(1, |a| a.system_id)
        };
        outbound::header(sysid, self.cfg.link.compid)
    }

    fn send_to(&mut self, link: usize, msg: MavMessage) {
        let header = self.our_header();
        if let Some(l) = self.links.get_mut(link) {
            if l.tx.try_send((header, msg)).is_err() {
                l.dropped_outbound += 1;
            }
        }
    }

    fn broadcast(&mut self, msg: &MavMessage) {
        for i in 0..self.links.len() {
            self.send_to(i, msg.clone());
        }
    }

    fn send_autopilot(&mut self, msg: MavMessage) {
        for i in 0..self.links.len() {
            if self.links[i].spec.role == Role::Autopilot {
                self.send_to(i, msg.clone());
            }
        }
    }

    fn record_result(&mut self, r: Result<(), crate::record::RecordError>) {
        if let Err(e) = r {
            if !self.record_failed {
                warn!(error = %e, "recording failed; continuing without it");
            }
            self.record_failed = true;
            self.recorder = None;
        }
    }

    fn on_event(&mut self, ev: LinkEvent) {
        match ev {
            LinkEvent::Up { link } => {
                if let Some(l) = self.links.get_mut(link) {
                    l.up = true;
                    l.ups += 1;
                }
            }
            LinkEvent::Down { link, error, .. } => {
                if let Some(l) = self.links.get_mut(link) {
                    if l.up {
                        let cur = std::mem::take(&mut l.current);
                        l.closed = l.closed.plus(&cur);
                    }
                    l.up = false;
                    debug!(link, %error, "link down");
                }
            }
            LinkEvent::Stats { link, stats } => {
                if let Some(l) = self.links.get_mut(link) {
                    if stats.signing_rejected() > l.current.signing_rejected() {
                        warn!(
                            link,
                            url = %l.spec.url,
                            unsigned = stats.unsigned_rejected,
                            bad_signature = stats.bad_signatures,
                            "frames rejected by MAVLink 2 signing"
                        );
                    }
                    l.current = stats;
                }
            }
            LinkEvent::Frame {
                link,
                local_us,
                header,
                msg,
            } => self.on_frame(link, local_us, &header, &msg),
        }
    }

    fn on_frame(&mut self, link: usize, local_us: u64, header: &MavHeader, msg: &MavMessage) {
        let Some(role) = self.links.get(link).map(|l| l.spec.role) else {
            return;
        };
        if let Some(rec) = self.recorder.as_mut() {
            let r = rec.inbound(link, local_us, header, msg);
            self.record_result(r);
        }
        // Answer TIMESYNC requests (PX4 uses them to map our time stamps).
        if let MavMessage::TIMESYNC(ts) = msg {
            if ts.tc1 != 0 && role == Role::Autopilot {
                if let Some(p) = self.pacer.as_mut() {
                    p.end_awake();
                }
            }
            if ts.tc1 == 0 && role == Role::Autopilot {
                let now_ns = self.clock.now_us() as i64 * 1000;
                let reply = outbound::timesync_response(
                    now_ns,
                    ts.ts1,
                    // A 32-bit sender id (MAVLink 2's extension) cannot be
                    // targeted in the 8-bit field: broadcast (0) rather
                    // than name another system.
                    u8::try_from(header.system_id).unwrap_or(0),
                    header.component_id,
                );
                self.send_to(link, reply);
            }
        }
        let had_origin = self.pipeline.origin().is_some();
        let step = self.pipeline.handle(role, local_us, header, msg);
        if step.detected.is_none() && matches!(msg, MavMessage::PARAM_VALUE(_)) {
            // An answer may call for more (a notch's details once its
            // ENABLE reads 1): asked at once, not at the next second.
            for m in self.pipeline.autopilot_requests(local_us) {
                self.send_autopilot(m);
            }
        }
        if let Some(ap) = step.detected {
            info!(kind = ?ap.kind, sysid = ap.system_id, compid = ap.component_id, "autopilot detected");
            for m in self.pipeline.autopilot_requests(local_us) {
                self.send_autopilot(m);
            }
            if ap.kind == crate::autopilot::AutopilotKind::Px4
                && self.cfg.output.mode == crate::config::OutputMode::GpsInput
            {
                // PX4's mavlink_receiver has no GPS_INPUT handler (HIL_GPS only).
                warn!("--output gps-input: PX4 has no GPS_INPUT receiver, it will ignore every one; use --output odometry (docs/AUTOPILOT.md)");
                let ev = Event {
                    kind: EventKind::Setup,
                    severity: MavSeverity::MAV_SEVERITY_WARNING,
                    text: "INS: PX4 ignores GPS_INPUT: use odometry".into(),
                };
                self.statustext(local_us, ev, false);
            }
            let mut sup = StreamSupervisor::new(ap, &self.cfg.streams);
            let plan = sup.plan().clone();
            for note in &plan.link_notes {
                warn!("{}", note.detail);
                let ev = Event {
                    kind: EventKind::Setup,
                    severity: MavSeverity::MAV_SEVERITY_WARNING,
                    text: note.statustext.clone(),
                };
                self.statustext(local_us, ev, false);
            }
            for r in &plan.requests {
                info!(
                    message = r.name,
                    interval_us = r.interval_us,
                    "stream requested"
                );
            }
            if let Some(rec) = self.recorder.as_mut() {
                rec.set_decode_options(DecodeOptions::for_autopilot(ap.mav_autopilot()));
            }
            let actions = sup.tick(local_us);
            self.supervisor = Some(sup);
            self.apply_stream_actions(actions);
            self.fly_on_autopilot(ap);
        }
        self.fly_on_frame(role, local_us, header, msg);
        if step.from_autopilot {
            if let Some(sup) = self.supervisor.as_mut() {
                sup.on_message(message_id(msg), local_us);
                if let MavMessage::COMMAND_ACK(ack) = msg {
                    sup.on_ack(ack);
                }
            }
        }
        if let Some(c) = step.imu_filter {
            self.on_imu_filter(c);
        }
        if let Some(p) = &step.imu_filter_changed {
            let ev = Event {
                kind: EventKind::SensorFault,
                severity: MavSeverity::MAV_SEVERITY_WARNING,
                text: format!("INS: {} changed: restart onboard", p.name),
            };
            let value = self
                .pipeline
                .autopilot()
                .and_then(|a| p.number(crate::imu_filter::param_encoding(a.kind)));
            warn!(param = %p.name, ?value, "autopilot IMU filter or integration rate changed; its delay is re-stamped only at start (PX4 applies IMU_INTEG_RATE after a reboot: restart onboard after it)");
            self.statustext(self.clock.now_us(), ev, true);
        }
        if let (Some(v), Some(ap)) = (step.firmware, self.pipeline.autopilot()) {
            match v {
                Some(v) => info!(kind = ?ap.kind, "autopilot firmware {v}"),
                None => {
                    info!(kind = ?ap.kind, "autopilot sent AUTOPILOT_VERSION without a version")
                }
            }
        }
        if let Some((why, frozen)) = step.ekf2_bias_stop {
            let text = match (why, frozen) {
                (mavins_link::ekf2_bias::Ekf2BiasStop::NoScaledImu, _) => None,
                (mavins_link::ekf2_bias::Ekf2BiasStop::NotTheSameImu, true) => {
                    Some("INS: other IMU on SCALED_IMU: EKF2 bias frozen")
                }
                (mavins_link::ekf2_bias::Ekf2BiasStop::NotTheSameImu, false) => {
                    Some("INS: SCALED_IMU is another IMU: HIGHRES as sent")
                }
                (mavins_link::ekf2_bias::Ekf2BiasStop::TooFewPairs, _) => {
                    Some("INS: SCALED_IMU unpaired: HIGHRES as sent")
                }
                (mavins_link::ekf2_bias::Ekf2BiasStop::NotEverySampleStreamed, _) => {
                    Some("INS: IMU_INTEG_RATE > IMU rate: HIGHRES as sent")
                }
                (mavins_link::ekf2_bias::Ekf2BiasStop::ScaledImuGyroScaling, true) => {
                    Some("INS: PX4 <1.14 SCALED_IMU: EKF2 bias frozen")
                }
                (mavins_link::ekf2_bias::Ekf2BiasStop::ScaledImuGyroScaling, false) => {
                    Some("INS: PX4 <1.14 SCALED_IMU: HIGHRES as sent")
                }
            };
            if let Some(text) = text {
                let ev = Event {
                    kind: EventKind::SensorFault,
                    severity: MavSeverity::MAV_SEVERITY_WARNING,
                    text: text.to_string(),
                };
                self.statustext(self.clock.now_us(), ev, true);
            }
        }
        if step.rebooted {
            warn!("autopilot reboot detected: requesting streams again");
            if let Some(sup) = self.supervisor.as_mut() {
                sup.restart();
            }
        }
        if let Some(e) = &step.decode_error {
            debug!(error = %e, "sensor message rejected");
        }
        if !had_origin {
            if let Some(o) = self.pipeline.origin() {
                info!(
                    lat_deg = o.lat_rad.to_degrees(),
                    lon_deg = o.lon_rad.to_degrees(),
                    "local frame origin (first fix)"
                );
                self.origin = Some(LocalNed::new(o));
                if let Some(rec) = self.recorder.as_mut() {
                    rec.set_origin(o);
                }
            }
        }
        if let Some(nav) = step.estimate {
            if let Some(rec) = self.recorder.as_mut() {
                let r = rec.estimate(local_us, &nav);
                self.record_result(r);
            }
            self.maybe_output(&nav);
            self.fly_tick(self.clock.now_us(), Some(&nav));
        }
        if role == Role::Autopilot {
            let due = self.next_output_due_us();
            if let Some(p) = self.pacer.as_mut() {
                p.after_message(self.clock.now_us(), due);
            }
        }
    }

    fn maybe_output(&mut self, nav: &NavOutput) {
        let mode = self.cfg.output.mode;
        if mode == OutputMode::None {
            return;
        }
        let period_us = (1e6 / self.cfg.output.rate_hz) as u64;
        if self
            .last_output_us
            .is_some_and(|t| nav.t_us < t.saturating_add(period_us))
        {
            return;
        }
        let health = *self.pipeline.health();
        // Every (re)start of the filter counts an attitude reset.
        let starts = health.counters.att_resets;
        let since_us = match self.running_since {
            Some((n, t)) if n == starts => t,
            _ => {
                self.running_since = Some((starts, nav.t_us));
                nav.t_us
            }
        };
        let running_for_s = nav.t_us.saturating_sub(since_us) as f64 * 1e-6;
        let gate = outputs::gate(&health, &self.cfg.output, running_for_s);
        let was_open = self.gate == Gate::Open;
        let open = gate == Gate::Open;
        if open != was_open {
            let text = if open {
                format!("INS: sending {mode:?}")
            } else {
                format!("INS: {mode:?} stopped ({gate:?})")
            };
            info!(
                ?gate,
                "output gate {}",
                if open { "open" } else { "closed" }
            );
            let now = self.clock.now_us();
            self.statustext(
                now,
                Event {
                    kind: EventKind::Navigating,
                    severity: if open {
                        MavSeverity::MAV_SEVERITY_INFO
                    } else {
                        MavSeverity::MAV_SEVERITY_WARNING
                    },
                    text,
                },
                false,
            );
        }
        self.gate = gate;
        if !open {
            return;
        }
        let Some(origin) = self.origin else { return };
        let stack = self
            .pipeline
            .autopilot()
            .map_or(mavins_link::autopilot::Stack::Px4, |a| a.receiver_stack());
        let ctx = OutputContext {
            origin: &origin,
            stack,
            unix_minus_local_us: self.pipeline.unix_minus_local_us(),
            geoid_undulation_m: self.cfg.gps.geoid_undulation_m,
        };
        for m in outputs::build(mode, nav, &health, &ctx, &self.cfg.output) {
            self.send_autopilot(m);
        }
        self.outputs_sent += 1;
        self.last_output_us = Some(nav.t_us);
    }

    fn send_heartbeat(&mut self) {
        let h = self.pipeline.health();
        let state = match h.phase {
            Phase::Running if h.sigma_pos_horiz_m > self.cfg.telemetry.limit_sigma_h_m => {
                MavState::MAV_STATE_CRITICAL
            }
            Phase::Running => MavState::MAV_STATE_ACTIVE,
            _ => MavState::MAV_STATE_STANDBY,
        };
        self.broadcast(&outbound::heartbeat(state));
        // TIMESYNC requests ride on the heartbeat timer (1 Hz by default).
        if let Some(ap) = self.pipeline.autopilot().copied() {
            let now_us = self.clock.now_us();
            if let Some(p) = self.pacer.as_mut() {
                p.stay_awake(now_us + TIMESYNC_AWAKE_US);
            }
            let now_ns = self.clock.now_us() as i64 * 1000;
            self.send_autopilot(outbound::timesync_request(
                now_ns,
                ap.system_id,
                ap.component_id,
            ));
        }
    }

    fn sensor_rejects(&self) -> u64 {
        let d = self.pipeline.decode_stats();
        d.non_finite + d.out_of_range + d.not_updated
    }

    fn send_estimator_status(&mut self) {
        let rejects = self.sensor_rejects();
        let fault = rejects > self.sensor_rejects_at_status;
        self.sensor_rejects_at_status = rejects;
        let s = telemetry::estimator_status(
            self.pipeline.health(),
            self.clock.now_us(),
            self.cfg.telemetry.limit_sigma_h_m,
            fault,
        );
        self.broadcast(&outbound::estimator_status(&s));
    }

    fn snapshot_parts(&mut self) -> (u64, f64, f64, f64) {
        let now = self.clock.now_us();
        // "GPS lost" needs a GPS that was there: before the first message
        // the age is 0 (a missing stream is the rate supervisor's warning).
        let gps_age = self
            .pipeline
            .last_gps_local_us()
            .map_or(0.0, |t| now.saturating_sub(t) as f64 * 1e-6);
        let (imu_hz, gps_hz) = match self.supervisor.as_mut() {
            Some(s) => (s.imu_rate_hz(now), s.gps_rate_hz(now)),
            None => (0.0, 0.0),
        };
        (now, gps_age, imu_hz, gps_hz)
    }

    fn send_named_values(&mut self) {
        let (now, gps_age, imu_hz, gps_hz) = self.snapshot_parts();
        let health = *self.pipeline.health();
        let snap = Snapshot {
            now_us: now,
            health: &health,
            own_sigma_pos_horiz_m: self.pipeline.estimator().health().sigma_pos_horiz_m,
            gps_age_s: gps_age,
            imu_rate_hz: imu_hz,
            gps_rate_hz: gps_hz,
            reboots: self.pipeline.clock_stats().reboots,
            sensor_rejects: self.sensor_rejects(),
            autopilot_seen: self.pipeline.autopilot().is_some(),
        };
        let t_ms = (now / 1000) as u32;
        for (name, value) in telemetry::named_values(&snap, self.cfg.telemetry.limit_sigma_h_m) {
            if let Ok(m) = outbound::named_value_float(t_ms, name, value) {
                self.broadcast(&m);
            }
        }
    }

    fn apply_stream_actions(&mut self, actions: Vec<StreamAction>) {
        let now = self.clock.now_us();
        for a in actions {
            match a {
                StreamAction::Send(m) => self.send_autopilot(*m),
                StreamAction::Warn(text) => {
                    let ev = Event {
                        kind: EventKind::RateLow,
                        severity: MavSeverity::MAV_SEVERITY_WARNING,
                        text: format!("INS: {text}"),
                    };
                    self.statustext(now, ev, true);
                }
                StreamAction::Recovered(text) => info!("{text}"),
            }
        }
    }

    fn statustext(&mut self, now_us: u64, ev: Event, rate_limit: bool) {
        let ev = if rate_limit {
            match self.events.limit(now_us, ev) {
                Some(e) => e,
                None => return,
            }
        } else {
            ev
        };
        match ev.severity {
            MavSeverity::MAV_SEVERITY_INFO | MavSeverity::MAV_SEVERITY_NOTICE => {
                info!(kind = ?ev.kind, "{}", ev.text)
            }
            _ => warn!(kind = ?ev.kind, "{}", ev.text),
        }
        self.broadcast(&outbound::statustext(ev.severity, &ev.text));
        self.statustexts_sent += 1;
        if let Some(rec) = self.recorder.as_mut() {
            let r = rec.log(now_us, ev.severity, &ev.text);
            self.record_result(r);
        }
    }

    /// What the autopilot does to its IMU stream became known: logged, and
    /// a warning when it is only the autopilot's defaults.
    fn on_imu_filter(&mut self, c: ImuUpstream) {
        let delay_ms = self.pipeline.estimator().health().imu_filter_delay_s * 1e3;
        let configured = mavins_core::estimator::UpstreamImu::of_config(&self.cfg.estimator.imu);
        if self.cfg.streams.imu_lowpass == ImuLowPassSource::Auto
            && configured != mavins_core::estimator::UpstreamImu::NONE
        {
            warn!("[estimator.imu] gyro_lowpass_hz / accel_lowpass_hz / integration_interval_s / gyro_notch_delay_s are not used with [streams] imu_lowpass = \"auto\"; set \"configured\" to use them");
        }
        if delay_ms == 0.0 {
            info!(source = ?c.source, "autopilot IMU stream taken as unfiltered, instantaneous samples");
        } else {
            info!(
                gyro_hz = c.upstream.gyro_lowpass_hz,
                accel_hz = c.upstream.accel_lowpass_hz,
                integration_interval_ms = c.upstream.integration_interval_s * 1e3,
                gyro_notches = c.notches.iter().flatten().count(),
                gyro_notch_ms = c.upstream.gyro_notch_delay_s * 1e3,
                source = ?c.source,
                delay_ms,
                "autopilot IMU processing: samples re-stamped by its delay"
            );
        }
        if c.upstream.gyro_notch_delay_s
            >= mavins_core::estimator::upstream_delay::MAX_NOTCH_DELAY_S
        {
            warn!(
                gyro_notches = c.notches.iter().flatten().count(),
                "the autopilot's gyro notches delay it by 50 ms or more (a low INS_HNTCH_FREQ with a wide INS_HNTCH_BW?): the estimator takes 50 ms"
            );
        }
        if let Some(name) = c.absent {
            info!(param = name, "autopilot did not answer for this notch while answering the rest: taken as a notch its firmware does not have (off)");
        }
        if c.source == UpstreamSource::AutopilotDefaults {
            let ev = Event {
                kind: EventKind::SensorFault,
                severity: MavSeverity::MAV_SEVERITY_WARNING,
                text: fallback_text(&c),
            };
            self.statustext(self.clock.now_us(), ev, false);
        }
    }

    fn supervise(&mut self) {
        let now = self.clock.now_us();
        self.fly_tick(now, None);
        for m in self.pipeline.autopilot_requests(now) {
            self.send_autopilot(m);
        }
        if let Some(sup) = self.supervisor.as_mut() {
            // SCALED_IMU serves only the EKF2-bias restore: once that has
            // stopped (none streamed, another IMU), it is turned off.
            let off = self
                .pipeline
                .ekf2_bias_stopped()
                .and_then(|_| sup.stop_stream(crate::autopilot::MSG_SCALED_IMU));
            let actions = sup.tick(now);
            if let Some(m) = off {
                info!("SCALED_IMU no longer asked for (EKF2's biases not restored)");
                self.send_autopilot(m);
            }
            self.apply_stream_actions(actions);
        }
        let (now, gps_age, imu_hz, gps_hz) = self.snapshot_parts();
        let health = *self.pipeline.health();
        let snap = Snapshot {
            now_us: now,
            health: &health,
            own_sigma_pos_horiz_m: self.pipeline.estimator().health().sigma_pos_horiz_m,
            gps_age_s: gps_age,
            imu_rate_hz: imu_hz,
            gps_rate_hz: gps_hz,
            reboots: self.pipeline.clock_stats().reboots,
            sensor_rejects: self.sensor_rejects(),
            autopilot_seen: self.pipeline.autopilot().is_some(),
        };
        for ev in self.events.update(&snap) {
            self.statustext(now, ev, false);
        }
        if let Some(rec) = self.recorder.as_mut() {
            let r = rec.health(now, &health);
            self.record_result(r);
        }
        self.advise(now);
    }

    /// Testing-maneuver advice, when enabled and due ([`crate::advice`]).
    fn advise(&mut self, now_us: u64) {
        if let Some(g) = self.pipeline.last_gps() {
            self.advisor.set_gps(GpsGeometry {
                rate_hz: self.cfg.streams.gps_rate_hz.clamp(1.0, 10.0),
                h_acc_m: g.h_acc_m,
                v_acc_m: g.v_acc_m,
                s_acc_mps: g.s_acc_mps,
            });
        }
        let vehicle = self
            .pipeline
            .autopilot()
            .map_or(mavins_core::maneuver::VehicleKind::Multirotor, |a| {
                a.vehicle_kind()
            });
        if self.fly_calibrating() {
            self.advisor.calibration_started();
        }
        if self.fly_busy() {
            return;
        }
        let Some(a) = self
            .advisor
            .tick(now_us, self.pipeline.estimator(), vehicle)
        else {
            return;
        };
        info!("maneuver advice: {}", a.explanation);
        let ev = Event {
            kind: EventKind::Maneuver,
            severity: MavSeverity::MAV_SEVERITY_INFO,
            text: a.text,
        };
        self.statustext(now_us, ev, true);
        if let Ok(m) =
            outbound::named_value_float((now_us / 1000) as u32, "MNV_GAIN", a.gain_per_s as f32)
        {
            self.broadcast(&m);
        }
        if self.fly_wanted() {
            self.fly_offer(now_us, &a.candidate);
            if self.fly_calibrating() {
                self.advisor.calibration_started();
            }
        }
    }

    fn flush_recording(&mut self) {
        if let Some(rec) = self.recorder.as_mut() {
            let r = rec.flush();
            self.record_result(r);
        }
    }
}
