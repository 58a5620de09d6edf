//! Clock alignment: autopilot time stamps (`time_usec`, `time_boot_ms`) →
//! one monotonic time base, µs, the program's own ("local") clock.
//!
//! Pure: every call is given the local receive time; nothing here reads a
//! clock, so a recording replays bit-exactly.
//!
//! # Model
//!
//! A sample stamped `s` (source µs) is mapped to `t = s + offset`, where
//! `offset` estimates *local − source*. The target offset comes from
//!
//! 1. **TIMESYNC** when the autopilot answers our requests: each round trip
//!    gives `offset = (ts1 + t_recv)/2 − tc1` with its round-trip time; the
//!    estimate is the median offset of the best-RTT quarter of the last
//!    [`ClockConfig::timesync_samples`] round trips (at least 3 needed);
//! 2. otherwise the **running minimum** of `local_recv − source` (the
//!    transport delay's floor), which leaks upwards by
//!    [`ClockConfig::min_delay_leak_ppm`] so that a slower autopilot crystal
//!    does not make the mapped times lag without bound.
//!
//! A TIMESYNC estimate larger than the running minimum by more than
//! [`ClockConfig::timesync_tolerance_ms`] would put samples *after* their own
//! arrival, and one smaller by more than [`ClockConfig::timesync_max_rtt_ms`]
//! would mean a transport delay floor longer than any accepted round trip:
//! either way the sensor stamps are not in the TIMESYNC clock, and the
//! running minimum is used (counted in [`ClockStats::timesync_inconsistent`]).
//!
//! The applied offset follows the target at a bounded slew rate
//! ([`ClockConfig::max_slew_ppm`] of the source time advanced), so sample
//! intervals are distorted by at most that fraction and the mapped times of
//! a stream stay increasing.
//!
//! # Discontinuities
//!
//! Per clock domain (boot time; Unix time separately):
//!
//! * **Reboot**: a source time more than [`ClockConfig::reboot_jump_s`]
//!   behind the largest seen; **forward jump**: more than
//!   [`ClockConfig::forward_jump_s`] ahead of where the local clock says it
//!   should be. Either is a *candidate*; once
//!   [`ClockConfig::confirm_samples`] consecutive samples agree with it the
//!   clock re-anchors at the new time (stream histories and TIMESYNC samples
//!   cleared, counted in [`ClockStats::reboots`] / [`ClockStats::jumps`]). A
//!   candidate that normal samples interrupt was an outlier (counted,
//!   dropped).
//! * **Duplicate**: a stream's source time equal to its last one (ArduPilot
//!   repeats GPS_RAW_INT with the same fix) → dropped, counted.
//! * **Reordered**: older than the stream's last → dropped, counted.

use std::collections::{HashMap, VecDeque};

use serde::{Deserialize, Serialize};

/// Unix-epoch threshold for µs time stamps (as `mavins_link::decode`).
const UNIX_EPOCH_THRESHOLD_US: u64 = 1_000_000_000_000_000;

/// Clock-alignment settings. `Default` gives the documented defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockConfig {
    /// Source time going back by more than this is a reboot candidate, s. Default 1.
    pub reboot_jump_s: f64,
    /// Source time running ahead of the local clock by more than this is a
    /// clock-jump candidate, s. Default 5.
    pub forward_jump_s: f64,
    /// Consecutive agreeing samples that confirm a reboot or jump. Default 3.
    pub confirm_samples: u32,
    /// Largest rate at which the applied offset follows its target, ppm
    /// (µs per s). Default 1000 (0.1 %).
    pub max_slew_ppm: f64,
    /// Upward leak of the running-minimum offset, ppm. Default 200 (four
    /// times a typical crystal tolerance).
    pub min_delay_leak_ppm: f64,
    /// Round trips kept for the TIMESYNC estimate. Default 32.
    pub timesync_samples: usize,
    /// Round trips longer than this are ignored, ms. Default 500.
    pub timesync_max_rtt_ms: f64,
    /// TIMESYNC offset above the running minimum by more than this is
    /// inconsistent with the sensor stamps, ms. Default 20.
    pub timesync_tolerance_ms: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self {
            reboot_jump_s: 1.0,
            forward_jump_s: 5.0,
            confirm_samples: 3,
            max_slew_ppm: 1000.0,
            min_delay_leak_ppm: 200.0,
            timesync_samples: 32,
            timesync_max_rtt_ms: 500.0,
            timesync_tolerance_ms: 20.0,
        }
    }
}

/// A stream whose samples must advance: a message kind and instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum StreamId {
    /// An IMU message stream (its MAVLink message id and IMU index).
    Imu {
        /// MAVLink message id.
        msg_id: u32,
        /// Instance.
        index: u8,
    },
    /// A GPS stream (receiver index).
    Gps {
        /// Receiver index.
        index: u8,
    },
    /// The autopilot's own attitude (ATTITUDE, `time_boot_ms`).
    Attitude,
}

/// Why a sample was not mapped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drop {
    /// Same source time as the stream's last sample.
    Duplicate,
    /// Older than the stream's last sample.
    Reordered,
    /// Part of an unconfirmed reboot or jump.
    Discontinuity,
    /// The mapped time would not advance (only after a re-anchor).
    NotAdvancing,
}

/// Where the applied offset's target comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum OffsetSource {
    /// No sample yet.
    None,
    /// Running minimum of receive − source time.
    MinDelay,
    /// TIMESYNC round trips.
    Timesync,
}

/// Counters and state of the alignment (boot-time domain unless noted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClockStats {
    /// Samples mapped.
    pub mapped: u64,
    /// Duplicates dropped.
    pub duplicates: u64,
    /// Reordered samples dropped.
    pub reordered: u64,
    /// Confirmed reboots (re-anchors after a backward jump).
    pub reboots: u64,
    /// Confirmed forward jumps.
    pub jumps: u64,
    /// Samples dropped as part of a discontinuity (confirmed or not).
    pub discontinuity_drops: u64,
    /// Samples dropped because the mapped time did not advance.
    pub not_advancing: u64,
    /// TIMESYNC round trips accepted.
    pub timesync_rtts: u64,
    /// TIMESYNC estimates rejected as inconsistent with the sensor stamps.
    pub timesync_inconsistent: u64,
    /// Applied offset local − source, µs (NaN before the first sample).
    pub offset_us: f64,
    /// Source of the offset's target.
    pub offset_source: OffsetSource,
    /// Best TIMESYNC round trip in the window, µs (NaN without).
    pub best_rtt_us: f64,
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    reboot: bool,
    offset_us: f64,
    last_src_us: u64,
    count: u32,
}

/// One clock domain (boot time, or Unix time).
#[derive(Debug, Clone)]
struct Domain {
    offset_us: Option<f64>,
    min_offset_us: f64,
    last_local_us: u64,
    max_src_us: u64,
    max_src_local_us: u64,
    last_src: HashMap<StreamId, u64>,
    last_mapped: HashMap<StreamId, u64>,
    candidate: Option<Candidate>,
}

impl Domain {
    fn new() -> Self {
        Self {
            offset_us: None,
            min_offset_us: f64::INFINITY,
            last_local_us: 0,
            max_src_us: 0,
            max_src_local_us: 0,
            last_src: HashMap::new(),
            last_mapped: HashMap::new(),
            candidate: None,
        }
    }

    fn anchor(&mut self, src_us: u64, local_us: u64) {
        let off = local_us as f64 - src_us as f64;
        self.offset_us = Some(off);
        self.min_offset_us = off;
        self.last_local_us = local_us;
        self.max_src_us = src_us;
        self.max_src_local_us = local_us;
        self.last_src.clear();
        self.candidate = None;
    }
}

/// Maps source time stamps into the local time base; see the
/// [module documentation](self).
#[derive(Debug, Clone)]
pub struct ClockAligner {
    cfg: ClockConfig,
    boot: Domain,
    unix: Domain,
    timesync: VecDeque<(f64, f64)>,
    stats: ClockStats,
}

impl ClockAligner {
    /// A new aligner.
    pub fn new(cfg: ClockConfig) -> Self {
        Self {
            cfg,
            boot: Domain::new(),
            unix: Domain::new(),
            timesync: VecDeque::new(),
            stats: ClockStats {
                mapped: 0,
                duplicates: 0,
                reordered: 0,
                reboots: 0,
                jumps: 0,
                discontinuity_drops: 0,
                not_advancing: 0,
                timesync_rtts: 0,
                timesync_inconsistent: 0,
                offset_us: f64::NAN,
                offset_source: OffsetSource::None,
                best_rtt_us: f64::NAN,
            },
        }
    }

    /// Counters and state.
    pub fn stats(&self) -> ClockStats {
        self.stats
    }

    /// Maps one sample of `stream` stamped `src_us` (µs in the source's
    /// clock; `time_boot_ms` × 1000 for ms stamps) received at `local_us`.
    /// Returns its time in the local base, µs, or why it was dropped.
    pub fn map(&mut self, stream: StreamId, src_us: u64, local_us: u64) -> Result<u64, Drop> {
        let unix = src_us >= UNIX_EPOCH_THRESHOLD_US;
        let cfg = self.cfg;
        let ts_target = if unix { None } else { self.timesync_offset() };
        let d = if unix { &mut self.unix } else { &mut self.boot };
        let Some(_) = d.offset_us else {
            d.anchor(src_us, local_us);
            return Self::finish(d, &mut self.stats, stream, src_us, unix);
        };
        // Discontinuity?
        let back = src_us as f64 + cfg.reboot_jump_s * 1e6 < d.max_src_us as f64;
        let expected = d.max_src_us as f64 + local_us.saturating_sub(d.max_src_local_us) as f64;
        let ahead = src_us as f64 > expected + cfg.forward_jump_s * 1e6;
        if back || ahead {
            let off = local_us as f64 - src_us as f64;
            let agrees = d.candidate.is_some_and(|c| {
                c.reboot == back
                    && src_us > c.last_src_us
                    && (off - c.offset_us).abs() < cfg.reboot_jump_s * 1e6
            });
            let count = if agrees {
                d.candidate.map_or(1, |c| c.count + 1)
            } else {
                1
            };
            if count >= cfg.confirm_samples.max(1) {
                if back {
                    self.stats.reboots += 1;
                } else {
                    self.stats.jumps += 1;
                }
                d.anchor(src_us, local_us);
                if !unix {
                    self.timesync.clear();
                }
                return Self::finish(d, &mut self.stats, stream, src_us, unix);
            }
            d.candidate = Some(Candidate {
                reboot: back,
                offset_us: off,
                last_src_us: src_us,
                count,
            });
            self.stats.discontinuity_drops += 1;
            return Err(Drop::Discontinuity);
        }
        // A normal sample ends any candidate (it was an outlier).
        d.candidate = None;
        match d.last_src.get(&stream) {
            Some(&last) if src_us == last => {
                self.stats.duplicates += 1;
                return Err(Drop::Duplicate);
            }
            Some(&last) if src_us < last => {
                self.stats.reordered += 1;
                return Err(Drop::Reordered);
            }
            _ => {}
        }
        // Offset target: leaky running minimum, or TIMESYNC when consistent.
        let dt_local = local_us.saturating_sub(d.last_local_us) as f64;
        d.min_offset_us += cfg.min_delay_leak_ppm * 1e-6 * dt_local;
        d.min_offset_us = d.min_offset_us.min(local_us as f64 - src_us as f64);
        let mut source = OffsetSource::MinDelay;
        let mut target = d.min_offset_us;
        if let Some(ts) = ts_target {
            let lo = d.min_offset_us - cfg.timesync_max_rtt_ms * 1e3;
            let hi = d.min_offset_us + cfg.timesync_tolerance_ms * 1e3;
            if (lo..=hi).contains(&ts) {
                target = ts;
                source = OffsetSource::Timesync;
            } else {
                self.stats.timesync_inconsistent += 1;
            }
        }
        if let Some(off) = d.offset_us.as_mut() {
            // Bounded by the *source* time advanced, so that every sample
            // interval is distorted by at most max_slew_ppm.
            let dt_src = src_us.saturating_sub(d.max_src_us) as f64;
            let max_step = cfg.max_slew_ppm * 1e-6 * dt_src;
            *off += (target - *off).clamp(-max_step, max_step);
        }
        d.last_local_us = d.last_local_us.max(local_us);
        if src_us > d.max_src_us {
            d.max_src_us = src_us;
            d.max_src_local_us = local_us;
        }
        if !unix {
            self.stats.offset_source = source;
        }
        Self::finish(d, &mut self.stats, stream, src_us, unix)
    }

    fn finish(
        d: &mut Domain,
        stats: &mut ClockStats,
        stream: StreamId,
        src_us: u64,
        unix: bool,
    ) -> Result<u64, Drop> {
        let off = d.offset_us.unwrap_or(0.0);
        let t = (src_us as f64 + off).round().max(0.0) as u64;
        d.last_src.insert(stream, src_us);
        if let Some(&last) = d.last_mapped.get(&stream) {
            if t <= last {
                stats.not_advancing += 1;
                return Err(Drop::NotAdvancing);
            }
        }
        d.last_mapped.insert(stream, t);
        stats.mapped += 1;
        if !unix {
            stats.offset_us = off;
            if stats.offset_source == OffsetSource::None {
                stats.offset_source = OffsetSource::MinDelay;
            }
        }
        Ok(t)
    }

    /// Feeds the answer to one of our TIMESYNC requests: `tc1_ns` the
    /// autopilot's time, `ts1_ns` our request time echoed (both ns),
    /// received at `local_us`. Returns false when rejected (RTT negative or
    /// too long, or not an answer).
    pub fn timesync_response(&mut self, tc1_ns: i64, ts1_ns: i64, local_us: u64) -> bool {
        if tc1_ns <= 0 || ts1_ns < 0 {
            return false;
        }
        let sent_us = ts1_ns as f64 * 1e-3;
        let rtt = local_us as f64 - sent_us;
        if !(0.0..=self.cfg.timesync_max_rtt_ms * 1e3).contains(&rtt) {
            return false;
        }
        let offset = 0.5 * (sent_us + local_us as f64) - tc1_ns as f64 * 1e-3;
        self.timesync.push_back((rtt, offset));
        while self.timesync.len() > self.cfg.timesync_samples.max(1) {
            self.timesync.pop_front();
        }
        self.stats.timesync_rtts += 1;
        self.stats.best_rtt_us = self
            .timesync
            .iter()
            .map(|s| s.0)
            .fold(f64::INFINITY, f64::min);
        true
    }

    /// The TIMESYNC offset estimate (local − autopilot, µs): median offset of
    /// the best-RTT quarter of the window; `None` with fewer than 3 round trips.
    pub fn timesync_offset(&self) -> Option<f64> {
        if self.timesync.len() < 3 {
            return None;
        }
        let mut v: Vec<(f64, f64)> = self.timesync.iter().copied().collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let k = (v.len() / 4).max(1);
        let mut best: Vec<f64> = v[..k].iter().map(|s| s.1).collect();
        best.sort_by(f64::total_cmp);
        Some(if k % 2 == 1 {
            best[k / 2]
        } else {
            0.5 * (best[k / 2 - 1] + best[k / 2])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMU: StreamId = StreamId::Imu {
        msg_id: 105,
        index: 0,
    };
    const GPS: StreamId = StreamId::Gps { index: 0 };

    fn ok(r: Result<u64, Drop>) -> u64 {
        match r {
            Ok(t) => t,
            Err(e) => panic!("dropped: {e:?}"),
        }
    }

    #[test]
    fn constant_delay_maps_to_source_plus_offset() {
        let mut c = ClockAligner::new(ClockConfig::default());
        // Autopilot booted 100 s before us; 3 ms transport delay.
        for k in 0..1000u64 {
            let src = 100_000_000 + k * 5_000;
            let local = k * 5_000 + 3_000;
            let t = ok(c.map(IMU, src, local));
            assert_eq!(t, local);
        }
        assert_eq!(c.stats().mapped, 1000);
        assert_eq!(c.stats().offset_source, OffsetSource::MinDelay);
    }

    #[test]
    fn jittered_delay_converges_to_the_minimum_and_intervals_stay_exact() {
        let mut c = ClockAligner::new(ClockConfig::default());
        let mut last = None;
        for k in 0..4000u64 {
            let src = 50_000_000 + k * 5_000;
            // 1 ms floor, up to 9 ms jitter, first sample the slowest.
            let jitter = if k == 0 { 9_000 } else { (k * 7919) % 9_000 };
            let local = k * 5_000 + 1_000 + jitter;
            let t = ok(c.map(IMU, src, local));
            if let Some(l) = last {
                let dt = t - l;
                // Slew ≤ 1000 ppm: 5 ms ± 5 µs.
                assert!(
                    (4_994..=5_006).contains(&dt),
                    "dt {dt} at {k}, {:?}",
                    c.stats()
                );
            }
            last = Some(t);
        }
        // Offset within the leak of the floor: local − src = −50 s + 1 ms.
        let off = c.stats().offset_us;
        assert!((off - (-50_000_000.0 + 1_000.0)).abs() < 100.0, "{off}");
    }

    #[test]
    fn duplicates_and_reordering_are_dropped_and_counted() {
        let mut c = ClockAligner::new(ClockConfig::default());
        ok(c.map(GPS, 1_000_000, 10));
        ok(c.map(GPS, 1_200_000, 200_010));
        assert_eq!(c.map(GPS, 1_200_000, 250_000), Err(Drop::Duplicate));
        assert_eq!(c.map(GPS, 1_100_000, 260_000), Err(Drop::Reordered));
        // Other streams are independent.
        ok(c.map(IMU, 1_150_000, 260_000));
        ok(c.map(GPS, 1_400_000, 400_010));
        let s = c.stats();
        assert_eq!((s.duplicates, s.reordered, s.mapped), (1, 1, 4));
    }

    #[test]
    fn reboot_is_confirmed_then_reanchored() {
        let mut c = ClockAligner::new(ClockConfig::default());
        let mut local = 0u64;
        for k in 0..200u64 {
            local = k * 5_000;
            ok(c.map(IMU, 600_000_000 + k * 5_000, local));
        }
        let before = ok(c.map(IMU, 600_000_000 + 200 * 5_000, local + 5_000));
        // The autopilot reboots: 2 s silence, then time restarts near 0.
        local += 2_000_000;
        let mut outs = Vec::new();
        for k in 0..10u64 {
            outs.push(c.map(IMU, 300_000 + k * 5_000, local + k * 5_000));
        }
        assert_eq!(outs[0], Err(Drop::Discontinuity));
        assert_eq!(outs[1], Err(Drop::Discontinuity));
        let t3 = ok(outs[2]);
        assert!(t3 > before, "mapped time must keep advancing");
        assert!(outs[3..].iter().all(|r| r.is_ok()));
        let s = c.stats();
        assert_eq!((s.reboots, s.discontinuity_drops), (1, 2));
        // After the reboot the stream maps with the new anchor.
        assert_eq!(ok(outs[9]) - t3, 7 * 5_000);
    }

    #[test]
    fn a_single_wild_time_stamp_is_an_outlier_not_a_reboot() {
        let mut c = ClockAligner::new(ClockConfig::default());
        for k in 0..100u64 {
            ok(c.map(IMU, 10_000_000 + k * 5_000, k * 5_000));
        }
        // One sample stamped 9 s in the past (corrupt), one 60 s ahead.
        assert_eq!(c.map(IMU, 1_000_000, 100 * 5_000), Err(Drop::Discontinuity));
        ok(c.map(IMU, 10_000_000 + 101 * 5_000, 101 * 5_000));
        assert_eq!(
            c.map(IMU, 70_000_000, 102 * 5_000),
            Err(Drop::Discontinuity)
        );
        ok(c.map(IMU, 10_000_000 + 103 * 5_000, 103 * 5_000));
        let s = c.stats();
        assert_eq!((s.reboots, s.jumps, s.discontinuity_drops), (0, 0, 2));
    }

    #[test]
    fn forward_jump_is_confirmed() {
        let mut c = ClockAligner::new(ClockConfig::default());
        for k in 0..100u64 {
            ok(c.map(IMU, 10_000_000 + k * 5_000, k * 5_000));
        }
        // The autopilot's clock jumps 100 s ahead and stays there.
        let base = 110_000_000 + 100 * 5_000;
        for k in 0..5u64 {
            let _ = c.map(IMU, base + k * 5_000, (100 + k) * 5_000);
        }
        assert_eq!(c.stats().jumps, 1);
    }

    #[test]
    fn link_outage_is_not_a_jump() {
        let mut c = ClockAligner::new(ClockConfig::default());
        for k in 0..100u64 {
            ok(c.map(IMU, 10_000_000 + k * 5_000, k * 5_000 + 500));
        }
        // 10 s without data (link cut), then the stream resumes.
        let k = 100 + 2_000;
        let t = ok(c.map(IMU, 10_000_000 + k * 5_000, k * 5_000 + 500));
        assert_eq!(t, k * 5_000 + 500);
        let s = c.stats();
        assert_eq!((s.jumps, s.reboots), (0, 0));
    }

    #[test]
    fn timesync_median_of_best_rtts_sets_the_offset() {
        let mut c = ClockAligner::new(ClockConfig::default());
        // True offset local − remote = −20 s; delays 2 ms each way, plus
        // occasional slow answers.
        let true_off = -20_000_000.0;
        for k in 0..32u64 {
            let sent = 1_000_000 + k * 1_000_000;
            let slow = if k % 3 == 0 { 40_000 } else { 0 };
            let remote_at = sent as f64 + 2_000.0 - true_off;
            let recv = sent + 4_000 + slow;
            assert!(c.timesync_response((remote_at * 1e3) as i64, (sent * 1000) as i64, recv));
        }
        let est = c.timesync_offset().expect("estimate");
        assert!((est - true_off).abs() < 1.0, "{est}");
        assert_eq!(c.stats().best_rtt_us, 4_000.0);
        // IMU stamps in the same clock, 2 ms one-way: mapped = true time.
        let mut last = 0;
        for k in 0..3000u64 {
            let local = 40_000_000 + k * 5_000;
            let src = (local as f64 - true_off) as u64 - 2_000;
            last = ok(c.map(IMU, src, local));
        }
        assert_eq!(c.stats().offset_source, OffsetSource::Timesync);
        let src_last = (40_000_000.0 + 2999.0 * 5_000.0 - true_off) as u64 - 2_000;
        assert!(((last as f64) - (src_last as f64 + true_off)).abs() < 2.0);
        // Answers that are not answers, or too slow, are rejected.
        assert!(!c.timesync_response(0, 5, 10));
        assert!(!c.timesync_response(5, 1_000_000_000, 10));
        assert!(!c.timesync_response(5, 0, 10_000_000));
    }

    #[test]
    fn timesync_inconsistent_with_stamps_falls_back_to_min_delay() {
        let mut c = ClockAligner::new(ClockConfig::default());
        // TIMESYNC says offset −10 s, but stamps are in another clock (−5 s).
        for k in 0..8u64 {
            let sent = k * 100_000;
            c.timesync_response(
                ((sent as f64 + 10_000_000.0) * 1e3) as i64,
                (sent * 1000) as i64,
                sent,
            );
        }
        for k in 0..100u64 {
            ok(c.map(IMU, 5_000_000 + k * 5_000, k * 5_000));
        }
        let s = c.stats();
        assert_eq!(s.offset_source, OffsetSource::MinDelay);
        assert!(s.timesync_inconsistent > 0);
        assert_eq!(s.offset_us, -5_000_000.0);
    }

    #[test]
    fn unix_epoch_stamps_have_their_own_domain() {
        let mut c = ClockAligner::new(ClockConfig::default());
        ok(c.map(IMU, 1_000_000, 0));
        let unix = 1_700_000_000_000_000u64;
        let t = ok(c.map(GPS, unix, 5_000));
        assert_eq!(t, 5_000);
        ok(c.map(IMU, 1_005_000, 5_000));
        assert_eq!(c.stats().reboots + c.stats().jumps, 0);
    }
}
