//! One tokio task per link: opens it (reconnecting with exponential backoff
//! after I/O errors, [`mavins_link::LinkError::should_reconnect`]), forwards
//! every received message with its local receive time to the node's
//! channel, and sends what the node queues for it. Frames that do not decode
//! are counted by the link ([`mavins_link::LinkStats::parse_errors`]) and
//! skipped; the counters are reported once a second.

use std::time::{Duration, Instant};

use mavins_link::{LinkOptions, LinkStats, LinkUrl, MavHeader, MavLink, MavMessage};
use tokio::sync::mpsc;
use tracing::{debug, info, warn};

use crate::pacing::RxPacing;
use crate::pipeline::Role;

/// The program's monotonic clock: µs since start. Cheap to copy.
#[derive(Debug, Clone, Copy)]
pub struct LocalClock {
    start: Instant,
}

impl LocalClock {
    /// A clock starting now.
    pub fn start() -> Self {
        Self {
            start: Instant::now(),
        }
    }

    /// µs since the start (at least 1, so that 0 never means "now").
    pub fn now_us(&self) -> u64 {
        (self.start.elapsed().as_micros() as u64).max(1)
    }
}

/// Exponential backoff: `min`, 2·`min`, … up to `max`.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    /// A backoff between `min_s` and `max_s` seconds.
    pub fn new(min_s: f64, max_s: f64) -> Self {
        let min = Duration::from_secs_f64(min_s.max(0.001));
        let max = Duration::from_secs_f64(max_s.max(min_s).max(0.001));
        Self {
            min,
            max,
            next: min,
        }
    }

    /// The delay before the next attempt; doubles the one after.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }

    /// Back to the shortest delay (after a link worked).
    pub fn reset(&mut self) {
        self.next = self.min;
    }
}

/// One link's identity.
#[derive(Debug, Clone)]
pub struct LinkSpec {
    /// Index in the node's link table.
    pub id: usize,
    /// What it is for.
    pub role: Role,
    /// Where.
    pub url: LinkUrl,
}

/// What a link task tells the node.
#[derive(Debug)]
pub enum LinkEvent {
    /// The link opened.
    Up {
        /// Link index.
        link: usize,
    },
    /// The link failed; it will be reopened after a backoff.
    Down {
        /// Link index.
        link: usize,
        /// Why.
        error: String,
        /// Delay before the next attempt.
        retry_in: Duration,
    },
    /// A message arrived.
    Frame {
        /// Link index.
        link: usize,
        /// Local receive time, µs ([`LocalClock`]).
        local_us: u64,
        /// Header.
        header: MavHeader,
        /// Message.
        msg: Box<MavMessage>,
    },
    /// Counters of the current connection (once a second while up).
    Stats {
        /// Link index.
        link: usize,
        /// Counters since this connection opened.
        stats: LinkStats,
    },
}

/// Spawns the task of `spec`; it stops when `outbound`'s sender is dropped
/// or the event channel closes. With `pacing` (the autopilot link), the
/// task naps until the node's resume time ([`crate::pacing`]) — a blocking
/// sleep of the program's thread, on purpose.
pub fn spawn_link(
    spec: LinkSpec,
    options: LinkOptions,
    mut backoff: Backoff,
    clock: LocalClock,
    events: mpsc::Sender<LinkEvent>,
    mut outbound: mpsc::Receiver<(MavHeader, MavMessage)>,
    pacing: Option<RxPacing>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let id = spec.id;
        loop {
            let link = match open(&spec.url, &options).await {
                Ok(l) => l,
                Err(e) => {
                    let retry_in = backoff.next_delay();
                    warn!(link = id, url = %spec.url, error = %e, ?retry_in, "link open failed");
                    if events
                        .send(LinkEvent::Down {
                            link: id,
                            error: e.to_string(),
                            retry_in,
                        })
                        .await
                        .is_err()
                    {
                        return;
                    }
                    if !wait_draining(&mut outbound, retry_in).await {
                        return;
                    }
                    continue;
                }
            };
            info!(link = id, url = %link.url(), "link up");
            if events.send(LinkEvent::Up { link: id }).await.is_err() {
                return;
            }
            let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
            let error = loop {
                if let Some(p) = &pacing {
                    let resume = p.take_resume_at_us();
                    if resume > clock.now_us() {
                        // What the node queued (an output) goes out first.
                        let mut lost = None;
                        while let Ok((header, msg)) = outbound.try_recv() {
                            if let Err(e) = link.send(&header, &msg).await {
                                if e.should_reconnect() {
                                    lost = Some(e.to_string());
                                    break;
                                }
                                debug!(link = id, error = %e, "send error");
                            }
                        }
                        if let Some(e) = lost {
                            break e;
                        }
                        nap_until(clock, resume);
                    }
                }
                tokio::select! {
                    r = link.try_recv() => match r {
                        Ok(Some((header, msg))) => {
                            backoff.reset();
                            let ev = LinkEvent::Frame { link: id, local_us: clock.now_us(), header, msg: Box::new(msg) };
                            if events.send(ev).await.is_err() {
                                return;
                            }
                        }
                        Ok(None) => {}
                        Err(e) if e.should_reconnect() => break e.to_string(),
                        Err(e) => debug!(link = id, error = %e, "receive error"),
                    },
                    out = outbound.recv() => match out {
                        Some((header, msg)) => {
                            if let Err(e) = link.send(&header, &msg).await {
                                if e.should_reconnect() {
                                    break e.to_string();
                                }
                                debug!(link = id, error = %e, "send error");
                            }
                        }
                        None => return,
                    },
                    _ = stats_tick.tick() => {
                        if events.send(LinkEvent::Stats { link: id, stats: link.stats() }).await.is_err() {
                            return;
                        }
                    }
                }
            };
            let _ = events
                .send(LinkEvent::Stats {
                    link: id,
                    stats: link.stats(),
                })
                .await;
            drop(link);
            let retry_in = backoff.next_delay();
            warn!(link = id, url = %spec.url, %error, ?retry_in, "link lost; reconnecting");
            if events
                .send(LinkEvent::Down {
                    link: id,
                    error,
                    retry_in,
                })
                .await
                .is_err()
            {
                return;
            }
            if !wait_draining(&mut outbound, retry_in).await {
                return;
            }
        }
    })
}

/// Blocks the thread until `resume_us` (local µs; no-op when past or 0),
/// at most a second.
fn nap_until(clock: LocalClock, resume_us: u64) {
    let now = clock.now_us();
    if resume_us > now {
        std::thread::sleep(Duration::from_micros((resume_us - now).min(1_000_000)));
    }
}

async fn open(url: &LinkUrl, options: &LinkOptions) -> Result<MavLink, mavins_link::LinkError> {
    MavLink::bind(url, options)?.connect().await
}

/// Waits `d` while discarding what the node queues (the link is down);
/// false when the node has gone.
async fn wait_draining(rx: &mut mpsc::Receiver<(MavHeader, MavMessage)>, d: Duration) -> bool {
    let deadline = tokio::time::sleep(d);
    tokio::pin!(deadline);
    loop {
        tokio::select! {
            _ = &mut deadline => return true,
            m = rx.recv() => if m.is_none() { return false },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_the_cap_and_resets() {
        let mut b = Backoff::new(0.2, 1.0);
        let d: Vec<u128> = (0..5).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(d, vec![200, 400, 800, 1000, 1000]);
        b.reset();
        assert_eq!(b.next_delay().as_millis(), 200);
    }
}
