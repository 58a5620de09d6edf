//! Running a simulation against a MAVLink link: the I/O around the sans-I/O
//! [`Autopilot`].
//!
//! One task receives from the link and forwards frames over a channel; the
//! run loop owns the simulation, the autopilot and the records, steps
//! through the simulation's events, applies what arrived between two
//! events, and awaits every send (so a TCP consumer that stops reading
//! stops the simulation too).
//!
//! Time modes ([`TimeMode`]):
//!
//! - **lockstep**: simulated time advances event by event as fast as the
//!   link can be written — flat out with no consumer — optionally capped at
//!   `speed` × real time. Requests apply at the simulation time of the event
//!   they arrive before; what the autopilot sends is a pure function of the
//!   seed and of those request times.
//! - **real time** (default): a `tokio::time::interval` ticks every 2 ms of
//!   wall time and releases the events up to `speed` × the elapsed wall
//!   time; requests apply at the wall-derived simulation time.
//!
//! A `udpin` link has nobody to send to until a peer speaks, so the run
//! starts at the first datagram; a `tcpin` link starts when a client
//! connects. The run ends at the end of the scenario (or `duration_s`), when
//! the stop flag is raised (Ctrl-C), or with an error when a TCP peer goes
//! away. Records are finished in every case.

use std::collections::BTreeMap;
use std::io;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavins_link::{LinkError, LinkOptions, LinkStats, LinkUrl, MavHeader, MavLink, MavMessage};
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{info, warn};

use crate::autopilot::guidance::GuidanceCounters;
use crate::autopilot::{Autopilot, AutopilotConfig, Note};
use crate::record::{LogLevel, RecordError, RecordOptions, Recorder};
use crate::scenario::Scenario;
use crate::score::Score;
use crate::simulation::{SimError, SimEvent, Simulation};

/// How simulated time is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeMode {
    /// As fast as the link can be written, at most `speed` × real time if given.
    Lockstep {
        /// Cap, multiple of real time.
        speed: Option<f64>,
    },
    /// Paced on the wall clock at `speed` × real time (1 = real time).
    RealTime {
        /// Multiple of real time.
        speed: f64,
    },
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The scenario.
    pub scenario: Scenario,
    /// Random seed.
    pub seed: u64,
    /// The emulated autopilot.
    pub autopilot: AutopilotConfig,
    /// The link; `None` runs without one (records only).
    pub link: Option<LinkUrl>,
    /// Time mode.
    pub time: TimeMode,
    /// Stop after this much simulated time, s (default: the scenario's length).
    pub duration_s: Option<f64>,
    /// Records.
    pub records: RecordOptions,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Score of the estimates received.
    pub score: Score,
    /// Simulated time covered, s.
    pub sim_time_s: f64,
    /// Wall time of the run loop (from the first event), s.
    pub wall_time_s: f64,
    /// Simulation events processed.
    pub events: u64,
    /// Messages sent, by name.
    pub sent: BTreeMap<&'static str, u64>,
    /// Link counters at the end.
    pub link: Option<LinkStats>,
    /// Sends that failed with a transient UDP error (nobody listening).
    pub udp_send_errors: u64,
    /// True when the run was stopped by the stop flag.
    pub stopped: bool,
    /// Records written per topic / file.
    pub recorded: BTreeMap<&'static str, u64>,
    /// Setpoints received / executed / ignored / rejected, timeouts, holds,
    /// mode changes (see [`GuidanceCounters`]).
    pub guidance: GuidanceCounters,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario cannot be simulated.
    #[error("simulation: {0}")]
    Sim(#[from] SimError),
    /// Opening or using the link failed.
    #[error("{0}")]
    Link(#[from] LinkError),
    /// A record could not be written.
    #[error("{0}")]
    Record(#[from] RecordError),
    /// A speed that is not a positive number.
    #[error("speed {0} is not a positive multiple of real time; use e.g. --speed 1 or --speed 10")]
    BadSpeed(f64),
}

/// Where a run reports progress to its caller.
#[derive(Debug, Default)]
pub struct RunHooks {
    /// Receives the local address once a `udpin` / `tcpin` link is bound
    /// (port 0 resolved), before the run waits for a peer.
    pub bound: Option<oneshot::Sender<Option<SocketAddr>>>,
    /// Raised (set to true) to stop the run, e.g. on Ctrl-C.
    pub stop: Option<watch::Receiver<bool>>,
}

type Inbound = Result<(MavHeader, MavMessage), LinkError>;

struct Engine {
    recv_task: Option<tokio::task::JoinHandle<()>>,
    sim: Simulation,
    ap: Autopilot,
    rec: Recorder,
    link: Option<Arc<MavLink>>,
    header: MavHeader,
    out: Vec<MavMessage>,
    events: u64,
    now_us: u64,
    udp_send_errors: u64,
}

fn is_transient_send(url: &LinkUrl, e: &LinkError) -> bool {
    match e {
        LinkError::Io { source, .. } => {
            url.is_udp()
                && matches!(
                    source.kind(),
                    io::ErrorKind::ConnectionRefused | io::ErrorKind::ConnectionReset
                )
        }
        _ => false,
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        if let Some(t) = self.recv_task.take() {
            t.abort();
        }
    }
}

impl Engine {
    async fn flush_out(&mut self) -> Result<(), RunError> {
        let Some(link) = self.link.clone() else {
            self.out.clear();
            return Ok(());
        };
        for m in self.out.drain(..) {
            if let Err(e) = link.send(&self.header, &m).await {
                if is_transient_send(link.url(), &e) {
                    if self.udp_send_errors == 0 {
                        warn!("{e}; is anything listening on {}? carrying on", link.url());
                    }
                    self.udp_send_errors += 1;
                } else {
                    return Err(e.into());
                }
            }
        }
        Ok(())
    }

    fn notes(&mut self) -> Result<(), RunError> {
        for note in self.ap.take_notes() {
            match note {
                Note::StreamChanged { msg, interval } => {
                    let text = format!("{msg} interval now {interval:?}");
                    info!(%msg, ?interval, "stream changed");
                    self.rec.log(self.now_us, LogLevel::Info, &text)?;
                }
                Note::Refused(why) => {
                    warn!("{why}");
                    self.rec.log(self.now_us, LogLevel::Warning, &why)?;
                }
                Note::Guidance(what) => {
                    info!("{what}");
                    self.rec.log(self.now_us, LogLevel::Info, &what)?;
                }
                Note::Estimate(s) => {
                    self.rec
                        .estimate(s.t_us, s.position.as_ref(), s.q_nb.as_ref())?;
                }
            }
        }
        Ok(())
    }

    async fn inbound(&mut self, item: Inbound) -> Result<(), RunError> {
        let (h, m) = item?;
        self.ap
            .on_message(&h, &m, self.now_us, &mut self.sim, &mut self.out);
        self.notes()?;
        self.flush_out().await
    }

    async fn event(&mut self, ev: SimEvent) -> Result<(), RunError> {
        self.events += 1;
        self.now_us = self.now_us.max(ev.t_us());
        if self.rec.is_active() {
            match &ev {
                SimEvent::Imu(s) => {
                    if self.rec.truth_due(s.t_us) {
                        let truth = self.sim.truth_at(s.t_us);
                        self.rec.truth(s.t_us, &truth)?;
                    }
                    self.rec.imu(s)?;
                }
                SimEvent::Gps(s) => self.rec.gps(s)?,
                SimEvent::Baro(s) => self.rec.baro(s)?,
            }
            if self.events % 512 == 0 {
                self.rec.maybe_flush()?;
            }
        }
        self.ap.on_event(&ev, &mut self.sim, &mut self.out);
        self.notes()?;
        self.flush_out().await
    }
}

fn stopped(stop: &Option<watch::Receiver<bool>>) -> bool {
    stop.as_ref().is_some_and(|s| *s.borrow())
}

async fn wait_stop(stop: &mut Option<watch::Receiver<bool>>) {
    match stop {
        Some(s) => {
            while !*s.borrow_and_update() {
                if s.changed().await.is_err() {
                    std::future::pending::<()>().await;
                }
            }
        }
        None => std::future::pending::<()>().await,
    }
}

/// Runs `cfg` to its end; see the [module documentation](self).
pub async fn run(cfg: RunConfig, mut hooks: RunHooks) -> Result<RunReport, RunError> {
    let speed = match cfg.time {
        TimeMode::Lockstep { speed } => speed,
        TimeMode::RealTime { speed } => Some(speed),
    };
    if let Some(s) = speed.filter(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(RunError::BadSpeed(s));
    }
    let sim = Simulation::new(&cfg.scenario, cfg.seed)?;
    let end_us = cfg.duration_s.map_or(sim.duration_us(), |d| {
        ((d.max(0.0) * 1e6) as u64).min(sim.duration_us())
    });
    let ap = Autopilot::new(cfg.autopilot, &cfg.scenario);
    let header = ap.header();
    let mut records = cfg.records.clone();
    let meta = [
        ("scenario", cfg.scenario.name.clone()),
        ("seed", cfg.seed.to_string()),
        ("flavour", cfg.autopilot.flavour.to_string()),
        ("origin_lat_deg", cfg.scenario.origin.lat_deg.to_string()),
        ("origin_lon_deg", cfg.scenario.origin.lon_deg.to_string()),
        ("origin_h_m", cfg.scenario.origin.h_m.to_string()),
        ("boot_offset_us", cfg.autopilot.boot_offset_us.to_string()),
    ];
    for (k, v) in meta {
        records.metadata.entry(k.to_string()).or_insert(v);
    }
    // Open the link: bind first so a port-0 server can tell its port.
    let (link, mut rx, recv_task) = match &cfg.link {
        Some(url) => {
            let pending = MavLink::bind(url, &LinkOptions::default())?;
            let local = pending.local_addr();
            if let Some(tx) = hooks.bound.take() {
                let _ = tx.send(local);
            }
            if url.is_server() {
                let bound = local.map_or_else(String::new, |a| a.to_string());
                info!(%bound, "waiting for a peer on {url}");
            }
            let link = tokio::select! {
                r = pending.connect() => Arc::new(r?),
                _ = wait_stop(&mut hooks.stop) => {
                    return Ok(empty_report(ap.score().clone()));
                }
            };
            let (tx, rx) = mpsc::channel::<Inbound>(1024);
            let recv_link = Arc::clone(&link);
            let task = tokio::spawn(async move {
                loop {
                    match recv_link.try_recv().await {
                        Ok(Some(frame)) => {
                            if tx.send(Ok(frame)).await.is_err() {
                                break;
                            }
                        }
                        Ok(None) => {}
                        Err(e) => {
                            let _ = tx.send(Err(e)).await;
                            break;
                        }
                    }
                }
            });
            (Some(link), Some(rx), Some(task))
        }
        None => {
            if let Some(tx) = hooks.bound.take() {
                let _ = tx.send(None);
            }
            (None, None, None)
        }
    };
    // The records are created once the link is open, so that a link that
    // cannot be opened leaves no empty files behind.
    let rec = Recorder::new(&records, cfg.scenario.origin_geodetic())?;
    let mut eng = Engine {
        recv_task,
        sim,
        ap,
        rec,
        link,
        header,
        out: Vec::with_capacity(16),
        events: 0,
        now_us: 0,
        udp_send_errors: 0,
    };
    if let (Some(url), Some(rx)) = (&cfg.link, rx.as_mut()) {
        if matches!(url, LinkUrl::UdpIn { .. }) {
            tokio::select! {
                first = rx.recv() => match first {
                    Some(item) => eng.inbound(item).await?,
                    None => return finish(eng, Instant::now(), false),
                },
                _ = wait_stop(&mut hooks.stop) => return finish(eng, Instant::now(), true),
            }
        }
        info!(flavour = %cfg.autopilot.flavour, "streaming on {url}");
    }
    let flavour_text = format!(
        "run: scenario {} seed {} flavour {} for {:.1} s",
        cfg.scenario.name,
        cfg.seed,
        cfg.autopilot.flavour,
        end_us as f64 * 1e-6
    );
    eng.rec.log(0, LogLevel::Info, &flavour_text)?;
    let start = Instant::now();
    let result = match cfg.time {
        TimeMode::Lockstep { speed } => {
            lockstep(&mut eng, &mut rx, &hooks.stop, end_us, speed, start).await
        }
        TimeMode::RealTime { speed } => {
            real_time(&mut eng, &mut rx, &mut hooks.stop, end_us, speed, start).await
        }
    };
    match result {
        Ok(was_stopped) => {
            let t = eng.now_us;
            eng.rec.log(
                t,
                LogLevel::Info,
                &format!("end: {}", eng.ap.score().one_line()),
            )?;
            finish(eng, start, was_stopped)
        }
        Err(e) => {
            // Finish the records before reporting the error.
            let _ = eng.rec.finish();
            Err(e)
        }
    }
}

fn empty_report(score: Score) -> RunReport {
    RunReport {
        score,
        sim_time_s: 0.0,
        wall_time_s: 0.0,
        events: 0,
        sent: BTreeMap::new(),
        link: None,
        udp_send_errors: 0,
        stopped: true,
        recorded: BTreeMap::new(),
        guidance: GuidanceCounters::default(),
    }
}

fn finish(mut eng: Engine, start: Instant, stopped: bool) -> Result<RunReport, RunError> {
    eng.rec.finish()?;
    Ok(RunReport {
        score: eng.ap.score().clone(),
        sim_time_s: eng.now_us as f64 * 1e-6,
        wall_time_s: start.elapsed().as_secs_f64(),
        events: eng.events,
        sent: eng.ap.sent_counts().clone(),
        link: eng.link.as_ref().map(|l| l.stats()),
        udp_send_errors: eng.udp_send_errors,
        stopped,
        recorded: eng.rec.counts().clone(),
        guidance: *eng.ap.guidance_counters(),
    })
}

/// Drains what arrived; returns false when the link is gone.
async fn drain(eng: &mut Engine, rx: &mut Option<mpsc::Receiver<Inbound>>) -> Result<(), RunError> {
    if let Some(r) = rx.as_mut() {
        loop {
            match r.try_recv() {
                Ok(item) => eng.inbound(item).await?,
                Err(mpsc::error::TryRecvError::Empty) => break,
                Err(mpsc::error::TryRecvError::Disconnected) => {
                    *rx = None;
                    break;
                }
            }
        }
    }
    Ok(())
}

async fn lockstep(
    eng: &mut Engine,
    rx: &mut Option<mpsc::Receiver<Inbound>>,
    stop: &Option<watch::Receiver<bool>>,
    end_us: u64,
    speed: Option<f64>,
    start: Instant,
) -> Result<bool, RunError> {
    loop {
        drain(eng, rx).await?;
        if eng.events % 256 == 0 {
            if stopped(stop) {
                return Ok(true);
            }
            // Let the receiving task and the runtime run.
            tokio::task::yield_now().await;
        }
        let Some(ev) = eng.sim.next_event() else {
            return Ok(false);
        };
        if ev.t_us() > end_us {
            return Ok(false);
        }
        if let Some(speed) = speed {
            let target = start + Duration::from_secs_f64(ev.t_us() as f64 * 1e-6 / speed);
            if target > Instant::now() {
                tokio::time::sleep_until(target.into()).await;
            }
        }
        eng.event(ev).await?;
    }
}

async fn real_time(
    eng: &mut Engine,
    rx: &mut Option<mpsc::Receiver<Inbound>>,
    stop: &mut Option<watch::Receiver<bool>>,
    end_us: u64,
    speed: f64,
    start: Instant,
) -> Result<bool, RunError> {
    let mut ticker = tokio::time::interval(Duration::from_millis(2));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut pending: Option<SimEvent> = None;
    loop {
        let wall_sim_us = || (start.elapsed().as_secs_f64() * speed * 1e6) as u64;
        tokio::select! {
            biased;
            _ = wait_stop(stop) => return Ok(true),
            item = async {
                match rx.as_mut() {
                    Some(r) => r.recv().await,
                    None => std::future::pending().await,
                }
            } => {
                match item {
                    Some(item) => {
                        // Requests apply at the autopilot's "now".
                        eng.now_us = eng.now_us.max(wall_sim_us().min(end_us));
                        eng.inbound(item).await?;
                    }
                    None => *rx = None,
                }
            }
            _ = ticker.tick() => {
                let budget = wall_sim_us();
                loop {
                    let ev = match pending.take() {
                        Some(ev) => ev,
                        None => match eng.sim.next_event() {
                            Some(ev) => ev,
                            None => return Ok(false),
                        },
                    };
                    if ev.t_us() > end_us {
                        return Ok(false);
                    }
                    if ev.t_us() > budget {
                        pending = Some(ev);
                        break;
                    }
                    eng.event(ev).await?;
                }
            }
        }
    }
}
