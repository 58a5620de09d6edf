//! `mavins-onboard run`: opens the links, starts one task per link and the
//! estimator task ([`crate::node::Node`]), stops on SIGINT / SIGTERM (or
//! after `run_for`), finishes the recording and returns the summary.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mavins_link::signing::SigningKey;
use mavins_link::{LinkOptions, LinkSigning, LinkUrl};
use tokio::sync::mpsc;

use crate::config::OnboardConfig;
use crate::links::{spawn_link, Backoff, LinkSpec, LocalClock};
use crate::node::{Node, NodeLink, RunSummary};
use crate::pacing::{RxPacer, RxPacing};
use crate::pipeline::Role;
use crate::record::{RecordError, RecordedLink, Recorder};

/// Capacity of the channel from the link tasks to the estimator task.
const EVENT_QUEUE: usize = 8192;
/// Capacity of each link's outbound queue.
const OUTBOUND_QUEUE: usize = 512;

/// Why `run` could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// No autopilot link configured.
    #[error("no autopilot link: pass --autopilot URL (e.g. udpin:0.0.0.0:14540) or set link.autopilot in the config")]
    NoAutopilot,
    /// A URL did not parse.
    #[error("bad link URL '{url}': {source}")]
    Url {
        /// The URL as given.
        url: String,
        /// Why.
        #[source]
        source: mavins_link::UrlError,
    },
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The signing key could not be loaded.
    #[error(transparent)]
    Key(#[from] mavins_link::signing::KeyError),
}

/// Options of a run beyond the configuration.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Stop after this long (tests, benchmarks); `None` runs until a signal.
    pub run_for: Option<Duration>,
    /// `--maneuvers fly` was given on the command line (fly mode's second
    /// consent, besides `[maneuvers.fly] enabled`).
    pub fly_on_command_line: bool,
}

fn parse(url: &str) -> Result<LinkUrl, RunError> {
    url.parse().map_err(|source| RunError::Url {
        url: url.to_string(),
        source,
    })
}

/// What the autopilot link `url` carries towards us, bytes/s (0:
/// unlimited), said in the log: a UART's baud rate / 10; a USB CDC device
/// (after resolving links such as `/dev/serial/by-id/…`), UDP and TCP
/// unlimited.
fn link_capacity(url: &LinkUrl, share: f64) -> f64 {
    let LinkUrl::Serial { device, baud } = url else {
        return 0.0;
    };
    let name = std::fs::canonicalize(device)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| device.clone());
    match url.serial_bytes_per_s(&name) {
        Some(b) => {
            tracing::info!(
                "autopilot link: {name} at {baud} baud carries {b:.0} bytes/s; the streams asked are fitted into {:.0} % of it (if it is USB, set [streams] link_bytes_per_s = 0)",
                share * 100.0
            );
            b
        }
        None => {
            tracing::info!(
                "autopilot link: {name} is USB (CDC): the baud rate is ignored, streams not limited"
            );
            0.0
        }
    }
}

/// Runs the onboard program; needs a tokio runtime.
pub async fn run(mut cfg: OnboardConfig, opts: RunOptions) -> Result<RunSummary, RunError> {
    let ap = cfg.link.autopilot.clone().ok_or(RunError::NoAutopilot)?;
    let ap_url = parse(&ap)?;
    if cfg.streams.link_bytes_per_s.is_none() {
        // Resolved into the configuration, so a recording replays the
        // same stream plan.
        cfg.streams.link_bytes_per_s = Some(link_capacity(&ap_url, cfg.streams.link_share));
    }
    let capacity = cfg.streams.link_bytes_per_s.unwrap_or(0.0);
    if let Some(note) =
        crate::outputs::fit_rate_to_link(&mut cfg.output, capacity, cfg.streams.link_share)
    {
        tracing::warn!("{note}");
    }
    let mut specs = vec![(
        LinkSpec {
            id: 0,
            role: Role::Autopilot,
            url: ap_url,
        },
        "autopilot".to_string(),
        ap,
    )];
    for (i, g) in cfg.link.gcs.iter().enumerate() {
        specs.push((
            LinkSpec {
                id: i + 1,
                role: Role::Gcs,
                url: parse(g)?,
            },
            format!("gcs{i}"),
            g.clone(),
        ));
    }
    let clock = LocalClock::start();
    let start_unix_ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let recorder = match &cfg.record.path {
        Some(path) => {
            let links: Vec<RecordedLink> = specs
                .iter()
                .map(|(s, name, url)| RecordedLink {
                    name: name.clone(),
                    role: s.role,
                    url: url.clone(),
                })
                .collect();
            Some(Recorder::create(path, &cfg, &links, start_unix_ns)?)
        }
        None => None,
    };
    let key = match &cfg.link.signing_key_file {
        Some(path) => Some(SigningKey::load(path)?),
        None => None,
    };
    let fly_signed = cfg.maneuvers.mode == crate::advice::ManeuverMode::Fly
        && cfg.maneuvers.fly.enabled
        && opts.fly_on_command_line;
    let options = LinkOptions {
        connect_timeout: Duration::from_secs_f64(cfg.link.connect_timeout_s.max(0.1)),
        accept_mavlink1: cfg.link.accept_mavlink1,
        signing: None,
    };
    let (ev_tx, ev_rx) = mpsc::channel(EVENT_QUEUE);
    let mut node_links = Vec::new();
    let mut tasks = Vec::new();
    let pacing = RxPacing::default();
    for (spec, _, _) in specs {
        let (tx, rx) = mpsc::channel(OUTBOUND_QUEUE);
        let mut options = options.clone();
        // Link ids: 0 is the autopilot link, GCS links 1, 2, … The autopilot
        // link is signed too when fly mode can command (docs/SAFETY.md).
        if spec.role == Role::Gcs || (spec.role == Role::Autopilot && fly_signed) {
            options.signing = key.as_ref().map(|key| LinkSigning {
                key: key.clone(),
                link_id: u8::try_from(spec.id).unwrap_or(u8::MAX),
            });
        }
        tasks.push(spawn_link(
            spec.clone(),
            options,
            Backoff::new(cfg.link.reconnect_min_s, cfg.link.reconnect_max_s),
            clock,
            ev_tx.clone(),
            rx,
            (spec.role == Role::Autopilot).then(|| pacing.clone()),
        ));
        node_links.push(NodeLink::new(spec, tx));
    }
    drop(ev_tx);
    let pacer = RxPacer::new(cfg.link.pacing(), pacing);
    let node = Node::new(cfg, clock, node_links, recorder)
        .with_pacer(pacer)
        .with_fly_consent(opts.fly_on_command_line);
    let summary = node.run(ev_rx, shutdown_signal(), opts.run_for).await;
    for t in tasks {
        t.abort();
    }
    Ok(summary)
}

/// Completes on SIGINT or SIGTERM.
async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
