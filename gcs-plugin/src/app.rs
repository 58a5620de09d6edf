//! The link loop: one receive task per link feeding a channel to the task
//! that owns the [`HealthTracker`]; that task ticks the tracker, prints
//! (dashboard or lines), sends alerts as STATUSTEXT into the link, records
//! MCAP and writes the summary and report at the end.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use mavins_link::gcs::{self, Observed};
use mavins_link::{LinkUrl, MavLink};
use tokio::sync::{mpsc, watch};

use crate::record::Recorder;
use crate::report::{self, Summary};
use crate::tracker::{HealthTracker, TrackerConfig};
use crate::{dashboard, lines};

/// How the session is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Display {
    /// The ratatui dashboard.
    Tui,
    /// Plain lines.
    Lines,
    /// Nothing on stdout (alerts still go to the link and the record).
    Quiet,
}

/// Everything the loop needs.
#[derive(Debug, Clone)]
pub struct AppOptions {
    /// The link.
    pub url: LinkUrl,
    /// The link as given.
    pub url_text: String,
    /// Tracker settings.
    pub tracker: TrackerConfig,
    /// MCAP file.
    pub record: Option<PathBuf>,
    /// Report directory.
    pub report: Option<PathBuf>,
    /// Summary JSON file.
    pub summary_json: Option<PathBuf>,
    /// Display.
    pub display: Display,
    /// Stop after this long.
    pub run_for: Option<Duration>,
    /// Send alerts as STATUSTEXT into the link.
    pub send_alerts: bool,
    /// Component id the alerts are sent from (system id: the vehicle's).
    pub alert_component_id: u8,
    /// Our own HEARTBEAT's system id (0: send none).
    pub heartbeat_system_id: u8,
    /// Interval of the status lines in `--lines` mode, s.
    pub status_interval_s: f64,
}

enum Inbound {
    Obs(f64, Observed),
    Unused,
}

/// Capacity of the receive channel; beyond it frames are dropped and counted.
pub const CHANNEL_CAPACITY: usize = 65_536;

struct Counters {
    frames: std::sync::atomic::AtomicU64,
    dropped: std::sync::atomic::AtomicU64,
    parse_errors: std::sync::atomic::AtomicU64,
}

async fn receive(
    url: LinkUrl,
    first: Arc<MavLink>,
    tx: mpsc::Sender<Inbound>,
    current: watch::Sender<Arc<MavLink>>,
    counters: Arc<Counters>,
    t0: Instant,
) {
    use std::sync::atomic::Ordering::Relaxed;
    let mut link = first;
    let mut backoff = Duration::from_millis(200);
    loop {
        match link.try_recv().await {
            Ok(Some((h, m))) => {
                counters.frames.fetch_add(1, Relaxed);
                let item = match gcs::observe(&h, &m) {
                    Some(o) => Inbound::Obs(t0.elapsed().as_secs_f64(), o),
                    None => Inbound::Unused,
                };
                match tx.try_send(item) {
                    Ok(()) => {}
                    Err(mpsc::error::TrySendError::Full(_)) => {
                        counters.dropped.fetch_add(1, Relaxed);
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => return,
                }
                backoff = Duration::from_millis(200);
            }
            Ok(None) => {
                counters
                    .parse_errors
                    .store(link.stats().parse_errors, Relaxed);
            }
            Err(e) => {
                tracing::warn!(error = %e, "link error; reopening");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(5));
                match MavLink::open(&url).await {
                    Ok(l) => {
                        link = Arc::new(l);
                        let _ = current.send(link.clone());
                    }
                    Err(e) => tracing::warn!(error = %e, "reopen failed"),
                }
                if tx.is_closed() {
                    return;
                }
            }
        }
    }
}

struct Tui {
    terminal: ratatui::Terminal<ratatui::backend::CrosstermBackend<std::io::Stdout>>,
}

impl Tui {
    fn start() -> anyhow::Result<Self> {
        crossterm::terminal::enable_raw_mode().context("terminal raw mode")?;
        let mut out = std::io::stdout();
        crossterm::execute!(out, crossterm::terminal::EnterAlternateScreen)
            .context("alternate screen")?;
        let terminal = ratatui::Terminal::new(ratatui::backend::CrosstermBackend::new(out))
            .context("terminal")?;
        Ok(Self { terminal })
    }

    /// True when the user asked to quit (q, Esc, Ctrl-C).
    fn quit_requested(&self) -> bool {
        use crossterm::event::{self, Event, KeyCode, KeyModifiers};
        while event::poll(Duration::ZERO).unwrap_or(false) {
            if let Ok(Event::Key(k)) = event::read() {
                if matches!(k.code, KeyCode::Char('q') | KeyCode::Esc)
                    || (k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL))
                {
                    return true;
                }
            }
        }
        false
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
        let _ = crossterm::execute!(
            self.terminal.backend_mut(),
            crossterm::terminal::LeaveAlternateScreen
        );
        let _ = self.terminal.show_cursor();
    }
}

/// Run the side-car until `run_for`, Ctrl-C / SIGTERM, or `q` in the dashboard.
pub async fn run(opts: AppOptions) -> anyhow::Result<Summary> {
    use std::sync::atomic::Ordering::Relaxed;
    let link = Arc::new(
        MavLink::open(&opts.url)
            .await
            .with_context(|| format!("opening {}", opts.url_text))?,
    );
    let t0 = Instant::now();
    let start_unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut recorder = match &opts.record {
        Some(p) => Some(
            Recorder::create(p, start_unix_ns)
                .with_context(|| format!("recording to {}", p.display()))?,
        ),
        None => None,
    };
    let (tx, mut rx) = mpsc::channel(CHANNEL_CAPACITY);
    let (cur_tx, cur_rx) = watch::channel(link.clone());
    let counters = Arc::new(Counters {
        frames: 0.into(),
        dropped: 0.into(),
        parse_errors: 0.into(),
    });
    let rx_task = tokio::spawn(receive(
        opts.url.clone(),
        link,
        tx,
        cur_tx,
        counters.clone(),
        t0,
    ));
    let mut tracker = HealthTracker::new(opts.tracker.clone());
    let mut tui = match opts.display {
        Display::Tui => Some(Tui::start()?),
        _ => None,
    };
    let deadline = opts
        .run_for
        .and_then(|d| tokio::time::Instant::now().checked_add(d));
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut next_status = opts.status_interval_s;
    let mut next_flush = 1.0;
    let mut next_health = 0.5;
    let mut next_heartbeat = 0.0;
    let mut next_draw = 0.0;
    let mut statustext_sent = 0u64;
    let mut recorded_outages: std::collections::BTreeMap<u8, u32> = Default::default();
    let stdout = std::io::stdout();
    #[cfg(unix)]
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("SIGTERM handler")?;
    loop {
        #[cfg(unix)]
        let term = sigterm.recv();
        #[cfg(not(unix))]
        let term = std::future::pending::<Option<()>>();
        let sleep_deadline = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            _ = tokio::signal::ctrl_c() => break,
            _ = term => break,
            _ = sleep_deadline => break,
            _ = tick.tick() => {}
            item = rx.recv() => {
                match item {
                    Some(Inbound::Obs(t, o)) => tracker.observe(t, &o),
                    Some(Inbound::Unused) => tracker.count_unused(),
                    None => break,
                }
                // Drain what is queued before doing periodic work.
                let mut n = 0;
                while n < 10_000 {
                    match rx.try_recv() {
                        Ok(Inbound::Obs(t, o)) => tracker.observe(t, &o),
                        Ok(Inbound::Unused) => tracker.count_unused(),
                        Err(_) => break,
                    }
                    n += 1;
                }
            }
        }
        let t = t0.elapsed().as_secs_f64();
        tracker.tick(t);
        let alerts = tracker.drain_alerts();
        if !alerts.is_empty() {
            let l = cur_rx.borrow().clone();
            for a in &alerts {
                if opts.display == Display::Lines {
                    let mut out = stdout.lock();
                    let _ = writeln!(out, "{}", lines::alert_line(a));
                }
                tracing::info!(sysid = a.system_id, severity = a.severity.name(), text = %a.text, "alert");
                if opts.send_alerts {
                    let h = gcs::header(a.system_id, opts.alert_component_id);
                    match l
                        .send(&h, &gcs::alert_statustext(a.severity, &a.text))
                        .await
                    {
                        Ok(_) => statustext_sent += 1,
                        Err(e) => tracing::debug!(error = %e, "alert not sent"),
                    }
                }
                if let Some(r) = recorder.as_mut() {
                    if let Err(e) = r.alert(a) {
                        tracing::warn!(error = %e, "recording stopped");
                        recorder = None;
                    }
                }
            }
        }
        if opts.heartbeat_system_id != 0 && t >= next_heartbeat {
            next_heartbeat = t + 1.0;
            let l = cur_rx.borrow().clone();
            let _ = l
                .send(
                    &gcs::header(opts.heartbeat_system_id, 190),
                    &gcs::gcs_heartbeat(),
                )
                .await;
        }
        if opts.display == Display::Lines && t >= next_status {
            next_status = t + opts.status_interval_s;
            let mut out = stdout.lock();
            for v in tracker
                .vehicles()
                .values()
                .filter(|v| v.has_onboard || v.outage_count > 0)
            {
                let _ = writeln!(out, "{}", lines::status_line(v, t));
            }
            let _ = out.flush();
        }
        if let Some(tui) = tui.as_mut() {
            if tui.quit_requested() {
                break;
            }
            if t >= next_draw {
                next_draw = t + 0.25;
                let _ = tui
                    .terminal
                    .draw(|f| dashboard::draw(f, &tracker, t, &opts.url_text));
            }
        }
        if let Some(r) = recorder.as_mut() {
            let mut failed = None;
            if t >= next_health {
                next_health = t + 0.5;
                for v in tracker.vehicles().values().filter(|v| v.has_onboard) {
                    if let Err(e) = r.health(v, t) {
                        failed = Some(e);
                    }
                }
            }
            for v in tracker.vehicles().values() {
                let done = recorded_outages.entry(v.system_id).or_insert(0);
                let last = *done;
                for o in v
                    .outages
                    .iter()
                    .filter(|o| o.index > last && o.jump.is_some())
                {
                    if let Err(e) = r.outage(v.system_id, o, t) {
                        failed = Some(e);
                    }
                    *done = o.index;
                }
            }
            if t >= next_flush {
                next_flush = t + 1.0;
                if let Err(e) = r.flush() {
                    failed = Some(e);
                }
            }
            if let Some(e) = failed {
                tracing::warn!(error = %e, "recording stopped");
                recorder = None;
            }
        }
    }
    drop(tui);
    rx_task.abort();
    let duration_s = t0.elapsed().as_secs_f64();
    if let Some(r) = recorder.take() {
        r.finish().context("finishing the recording")?;
    }
    let (peak, rss) = report::memory_kb();
    let summary = Summary {
        version: env!("CARGO_PKG_VERSION"),
        link: opts.url_text.clone(),
        duration_s,
        config: opts.tracker.clone(),
        honesty_threshold: tracker.honesty_threshold(),
        stats: tracker.stats(),
        frames_received: counters.frames.load(Relaxed),
        parse_errors: counters.parse_errors.load(Relaxed),
        frames_dropped: counters.dropped.load(Relaxed),
        statustext_sent,
        peak_rss_kb: peak,
        rss_kb: rss,
        vehicles: report::vehicles(&tracker),
    };
    if let Some(p) = &opts.summary_json {
        let text = serde_json::to_string_pretty(&summary).context("summary JSON")?;
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(dir) = &opts.report {
        report::write_report(dir, &tracker, &summary)
            .with_context(|| format!("writing the report in {}", dir.display()))?;
    }
    Ok(summary)
}
