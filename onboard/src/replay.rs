//! `mavins-onboard replay FILE.mcap`: reruns the estimator on a recording
//! and checks that it reproduces the recorded estimates bit for bit.
//!
//! The recording's own configuration (`/mavins/config`) is used. Every raw
//! inbound frame (`/mavlink/raw/*`) is parsed again and fed, with the local
//! receive time recovered from its `log_time`, through the same
//! [`Pipeline`] the live program uses; each estimate is serialised as the
//! recorder does and compared byte for byte with the recorded
//! `/mavins/estimate` messages, in order. A file cut by `kill -9` is read
//! up to its last flush.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};

use mavins_core::estimator::NavOutput;
use mavins_link::{FrameParser, MavHeader, MavMessage};

use crate::config::OnboardConfig;
use crate::pipeline::{IngressCounters, Pipeline, Role};
use crate::record::{estimate_json, read_lenient, TOPIC_CONFIG, TOPIC_ESTIMATE, TOPIC_RAW_PREFIX};

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: std::io::Error,
    },
    /// Not an MCAP file, or damaged before its first message.
    #[error("{path} is not a readable MCAP file: {why}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The reader's reason.
        why: String,
    },
    /// The recording has no configuration message.
    #[error("{0} has no {TOPIC_CONFIG} message (not recorded by mavins-onboard run?)")]
    NoConfig(PathBuf),
    /// The recorded configuration does not parse.
    #[error("the configuration in the recording does not parse: {0}")]
    Config(String),
}

/// What a replay found.
#[derive(Debug, Clone)]
pub struct ReplaySummary {
    /// Messages in the recording (read).
    pub messages: usize,
    /// Raw frames replayed.
    pub frames: u64,
    /// Frames that did not parse again (should be 0).
    pub unparsable: u64,
    /// Estimates recorded.
    pub recorded_estimates: u64,
    /// Estimates the replay produced.
    pub replayed_estimates: u64,
    /// Pairs compared that were bit-identical.
    pub identical: u64,
    /// Index and time (µs) of the first estimate that differed.
    pub first_mismatch: Option<(u64, u64)>,
    /// The file ended at a damaged or missing record (e.g. after `kill -9`).
    pub truncated: Option<String>,
    /// Ingress counters of the replay.
    pub ingress: IngressCounters,
    /// Recorded span, s.
    pub span_s: f64,
    /// Last replayed estimate.
    pub last_estimate: Option<NavOutput>,
}

impl ReplaySummary {
    /// True when every compared estimate matched and the counts agree.
    pub fn bit_exact(&self) -> bool {
        self.first_mismatch.is_none()
            && self.recorded_estimates == self.replayed_estimates
            && self.identical == self.recorded_estimates
    }
}

impl std::fmt::Display for ReplaySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "replayed {} frames ({} messages, {:.1} s recorded)",
            self.frames, self.messages, self.span_s
        )?;
        writeln!(
            f,
            "  estimates: {} recorded, {} replayed, {} bit-identical{}",
            self.recorded_estimates,
            self.replayed_estimates,
            self.identical,
            if self.bit_exact() {
                " — bit-exact"
            } else {
                ""
            }
        )?;
        if let Some((i, t)) = self.first_mismatch {
            writeln!(f, "  first mismatch: estimate #{i} at t = {t} µs")?;
        }
        if self.unparsable > 0 {
            writeln!(f, "  {} frames did not parse", self.unparsable)?;
        }
        if let Some(why) = &self.truncated {
            writeln!(
                f,
                "  the file ends early ({why}): replayed up to its last flush"
            )?;
        }
        let i = &self.ingress;
        writeln!(
            f,
            "  ingress: {} IMU / {} GPS used, clock drops IMU {} GPS {}",
            i.imu_used, i.gps_used, i.imu_clock_drops, i.gps_clock_drops
        )?;
        if let Some(e) = &self.last_estimate {
            writeln!(
                f,
                "  last estimate: lat {:.7}° lon {:.7}° h {:.2} m",
                e.position.lat_rad.to_degrees(),
                e.position.lon_rad.to_degrees(),
                e.position.h_m
            )?;
        }
        Ok(())
    }
}

/// One item of a recording, in order ([`walk`]).
pub(crate) enum Item<'a> {
    /// The recording's configuration (first, once).
    Config(&'a OnboardConfig),
    /// A recorded estimate (`/mavins/estimate`, serialised).
    Estimate(&'a [u8]),
    /// A raw inbound frame parsed again, at its local receive time.
    Frame {
        /// The link's role.
        role: Role,
        /// Local receive time, µs since the recording started.
        local_us: u64,
        /// Header.
        header: &'a MavHeader,
        /// Message.
        msg: &'a MavMessage,
    },
    /// A raw record none of whose bytes parsed into a frame.
    Unparsable,
}

/// What [`walk`] saw besides the items.
pub(crate) struct Walked {
    /// Messages in the recording.
    pub messages: usize,
    /// Where a damaged file stopped.
    pub truncated: Option<String>,
    /// Recorded span, s.
    pub span_s: f64,
}

/// Reads `path` and hands its configuration, estimates and raw frames to
/// `visit` in recording order; `progress` receives (messages done, total).
pub(crate) fn walk(
    path: &Path,
    mut progress: impl FnMut(u64, u64),
    mut visit: impl FnMut(Item<'_>),
) -> Result<Walked, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let read = read_lenient(&bytes);
    if let (true, Some(why)) = (read.messages.is_empty(), &read.stopped_at) {
        return Err(ReplayError::Mcap {
            path: path.to_path_buf(),
            why: why.clone(),
        });
    }
    let msgs = read.messages;
    let config = msgs
        .iter()
        .find(|m| m.channel.topic == TOPIC_CONFIG)
        .ok_or_else(|| ReplayError::NoConfig(path.to_path_buf()))?;
    let start_unix_ns = config.log_time;
    let v: serde_json::Value =
        serde_json::from_slice(&config.data).map_err(|e| ReplayError::Config(e.to_string()))?;
    let text = v["toml"].as_str().unwrap_or_default();
    let cfg =
        OnboardConfig::from_toml(text, path).map_err(|e| ReplayError::Config(e.to_string()))?;
    visit(Item::Config(&cfg));
    let mut parsers: HashMap<u16, FrameParser> = HashMap::new();
    let total = msgs.len() as u64;
    let mut span_s = 0.0f64;
    for (k, m) in msgs.iter().enumerate() {
        if k % 1024 == 0 {
            progress(k as u64, total);
        }
        let local_us = m.log_time.saturating_sub(start_unix_ns) / 1000;
        span_s = span_s.max(local_us as f64 * 1e-6);
        if m.channel.topic == TOPIC_ESTIMATE {
            visit(Item::Estimate(&m.data));
        } else if m.channel.topic.starts_with(TOPIC_RAW_PREFIX) {
            let role = match m.channel.metadata.get("role").map(String::as_str) {
                Some("autopilot") => Role::Autopilot,
                _ => Role::Gcs,
            };
            let p = parsers.entry(m.channel.id).or_default();
            p.push(&m.data);
            let mut got = false;
            while let Some((header, msg)) = p.next_message() {
                got = true;
                visit(Item::Frame {
                    role,
                    local_us,
                    header: &header,
                    msg: &msg,
                });
            }
            if !got {
                visit(Item::Unparsable);
            }
        }
    }
    progress(total, total);
    Ok(Walked {
        messages: msgs.len(),
        truncated: read.stopped_at,
        span_s,
    })
}

/// Replays `path`; `progress` receives (messages done, messages total).
pub fn replay(path: &Path, progress: impl FnMut(u64, u64)) -> Result<ReplaySummary, ReplayError> {
    let mut pipeline: Option<Pipeline> = None;
    let mut recorded: VecDeque<Vec<u8>> = VecDeque::new();
    let mut replayed: VecDeque<(Vec<u8>, u64)> = VecDeque::new();
    let mut s = ReplaySummary {
        messages: 0,
        frames: 0,
        unparsable: 0,
        recorded_estimates: 0,
        replayed_estimates: 0,
        identical: 0,
        first_mismatch: None,
        truncated: None,
        ingress: IngressCounters::default(),
        span_s: 0.0,
        last_estimate: None,
    };
    let mut compared = 0u64;
    let walked = walk(path, progress, |item| {
        match item {
            Item::Config(cfg) => pipeline = Some(Pipeline::new(cfg)),
            Item::Estimate(data) => {
                s.recorded_estimates += 1;
                recorded.push_back(data.to_vec());
            }
            Item::Unparsable => s.unparsable += 1,
            Item::Frame {
                role,
                local_us,
                header,
                msg,
            } => {
                s.frames += 1;
                if let Some(p) = pipeline.as_mut() {
                    let step = p.handle(role, local_us, header, msg);
                    if let Some(nav) = step.estimate {
                        s.replayed_estimates += 1;
                        replayed.push_back((estimate_json(&nav), nav.t_us));
                        s.last_estimate = Some(nav);
                    }
                }
            }
        }
        while let (Some(_), Some(_)) = (recorded.front(), replayed.front()) {
            let (a, b) = (recorded.pop_front(), replayed.pop_front());
            if let (Some(a), Some((b, t))) = (a, b) {
                if a == b {
                    s.identical += 1;
                } else if s.first_mismatch.is_none() {
                    s.first_mismatch = Some((compared, t));
                }
                compared += 1;
            }
        }
    })?;
    s.messages = walked.messages;
    s.truncated = walked.truncated;
    s.span_s = walked.span_s;
    if let Some(p) = &pipeline {
        s.ingress = p.counters();
    }
    Ok(s)
}
