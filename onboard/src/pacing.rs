//! Receive pacing of the autopilot link: fewer wake-ups at high IMU rates.
//!
//! Waking up for every datagram costs a context switch each: at 1 kHz
//! HIGHRES_IMU that is most of the program's CPU (`mavins-onboard bench`,
//! docs/BENCHMARKS.md). Between two outputs nothing the program sends
//! depends on the IMU messages that arrive, so it may leave them queued in
//! the kernel and read them in one burst:
//!
//! * after each message the node computes the **resume time** — the next
//!   output's due time minus [`PacingConfig::guard_us`] (so that the output
//!   is still sent as soon as the IMU message that makes it due arrives: its
//!   latency does not change), at most [`PacingConfig::batch_us`] later;
//! * after its sends, the autopilot link's task puts the program's one
//!   thread to sleep until then (a blocking sleep on purpose: a tokio timer
//!   would not help, as the socket stays registered with epoll and every
//!   datagram would wake the thread anyway); the other links, timers and
//!   signals wait too, at most `batch_us`; then the queue is drained, one
//!   message at a time as always;
//! * while a TIMESYNC request of ours is out ([`RxPacer::stay_awake`]) there
//!   is no pacing, so that the round trip measures the link, not the pacing.
//!
//! Receive time stamps of queued messages are the drain time, not the
//! arrival: the clock alignment only uses the *smallest* delays (best-RTT
//! TIMESYNC, the running minimum of receive − source), which the messages
//! read while awake provide. TIMESYNC requests *from* the autopilot are
//! answered when read, up to `batch_us` late (docs/AUTOPILOT.md). With
//! `batch_us = 0` every message wakes the program.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The resume time shared by the node (writer) and the autopilot link's
/// task (reader): µs of the [`crate::links::LocalClock`]; 0 = read now.
#[derive(Debug, Clone, Default)]
pub struct RxPacing(Arc<AtomicU64>);

impl RxPacing {
    /// When the link may be read again, local µs (0 = now).
    pub fn resume_at_us(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    /// Consumes the resume time: returns it and clears it (a nap is taken
    /// once, whatever the node decides next).
    pub fn take_resume_at_us(&self) -> u64 {
        self.0.swap(0, Ordering::Relaxed)
    }

    fn set(&self, us: u64) {
        self.0.store(us, Ordering::Relaxed);
    }
}

/// Pacing settings, µs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacingConfig {
    /// Longest a message may wait in the kernel's queue; 0 = no pacing.
    pub batch_us: u64,
    /// How long before an output is due the link is read again.
    pub guard_us: u64,
}

/// The node's side: decides the resume time after each message.
#[derive(Debug, Clone)]
pub struct RxPacer {
    cfg: PacingConfig,
    shared: RxPacing,
    awake_until_us: u64,
}

impl RxPacer {
    /// A pacer writing to `shared`.
    pub fn new(cfg: PacingConfig, shared: RxPacing) -> Self {
        Self {
            cfg,
            shared,
            awake_until_us: 0,
        }
    }

    /// A message from the autopilot was handled at `now_us`; the next output
    /// is due when an estimate of local time `next_output_us` arrives (None:
    /// no output is flowing). Sets the resume time and returns it.
    pub fn after_message(&mut self, now_us: u64, next_output_us: Option<u64>) -> u64 {
        let resume = self.resume_time(now_us, next_output_us);
        self.shared.set(resume);
        resume
    }

    /// No pacing until `until_us` (a TIMESYNC request of ours is out).
    pub fn stay_awake(&mut self, until_us: u64) {
        self.awake_until_us = self.awake_until_us.max(until_us);
        self.shared.set(0);
    }

    /// The TIMESYNC answer arrived: pace again from the next message.
    pub fn end_awake(&mut self) {
        self.awake_until_us = 0;
    }

    fn resume_time(&self, now_us: u64, next_output_us: Option<u64>) -> u64 {
        if self.cfg.batch_us == 0 || now_us < self.awake_until_us {
            return 0;
        }
        let latest = now_us.saturating_add(self.cfg.batch_us);
        let target = match next_output_us {
            Some(due) => due.saturating_sub(self.cfg.guard_us).min(latest),
            None => latest,
        };
        if target <= now_us {
            0
        } else {
            target
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pacer(batch_us: u64, guard_us: u64) -> (RxPacer, RxPacing) {
        let shared = RxPacing::default();
        (
            RxPacer::new(PacingConfig { batch_us, guard_us }, shared.clone()),
            shared,
        )
    }

    #[test]
    fn sleeps_until_the_guard_before_the_next_output() {
        let (mut p, shared) = pacer(20_000, 2_000);
        // Output sent at 1.000 s, the next one due at 1.020 s.
        assert_eq!(p.after_message(1_000_300, Some(1_020_000)), 1_018_000);
        assert_eq!(shared.resume_at_us(), 1_018_000);
        // Inside the guard window: read every message.
        assert_eq!(p.after_message(1_018_500, Some(1_020_000)), 0);
        assert_eq!(shared.resume_at_us(), 0);
        // Late output (estimate time lags): still awake.
        assert_eq!(p.after_message(1_021_000, Some(1_020_000)), 0);
    }

    #[test]
    fn never_sleeps_longer_than_the_batch() {
        let (mut p, shared) = pacer(5_000, 1_000);
        assert_eq!(p.after_message(1_000_000, Some(1_100_000)), 1_005_000);
        assert_eq!(p.after_message(2_000_000, None), 2_005_000);
        // A nap is taken once.
        assert_eq!(shared.take_resume_at_us(), 2_005_000);
        assert_eq!(shared.resume_at_us(), 0);
    }

    #[test]
    fn zero_batch_and_timesync_keep_it_awake() {
        let (mut p, _) = pacer(0, 2_000);
        assert_eq!(p.after_message(1_000_000, Some(1_020_000)), 0);
        let (mut p, shared) = pacer(20_000, 2_000);
        assert_eq!(p.after_message(1_000_000, None), 1_020_000);
        p.stay_awake(1_050_000);
        assert_eq!(shared.resume_at_us(), 0);
        assert_eq!(p.after_message(1_010_000, None), 0);
        assert_eq!(p.after_message(1_050_000, None), 1_070_000);
        p.stay_awake(1_100_000);
        p.end_awake();
        assert_eq!(p.after_message(1_060_000, None), 1_080_000);
    }
}
