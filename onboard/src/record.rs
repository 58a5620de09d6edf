//! MCAP recording: every inbound MAVLink message and every estimate, with
//! Foxglove's JSON schemas so the file opens in Foxglove as it is.
//!
//! | topic | schema (JSON unless noted) | content |
//! |---|---|---|
//! | `/mavins/config` | `mavins.Config` | the configuration as run (TOML text), first message |
//! | `/mavlink/raw/<link>` | none, encoding `mavlink2` | the MAVLink 2 frame (re-encoded from the decoded message with its header: same ids, sequence and payload, unsigned); channel metadata `role`, `url` |
//! | `/mavlink/json` | `mavins.MavlinkMessage` | link, ids, name, and for sensor messages the decoded SI values |
//! | `/mavins/estimate` | `mavins.Estimate` | the estimator's `NavOutput` (serde), bit-exact replay reference |
//! | `/mavins/location` | `foxglove.LocationFix` | position with ENU covariance |
//! | `/mavins/pose` | `foxglove.PoseInFrame` | pose in the local NED frame of the first fix (frame `ned_first_fix`) |
//! | `/mavins/log` | `foxglove.Log` | the STATUSTEXT events |
//! | `/mavins/health` | `mavins.Health` | the estimator's `Health` (serde; non-finite numbers as null) once a second: innovations, test ratios, 1σ, latencies, biases, counters and the observability monitor's variance ratios |
//!
//! `log_time` = Unix time of program start + the local receive time (ns),
//! so the local µs time stamp the pipeline used is recovered exactly.
//!
//! Chunked (LZ4 by default) and flushed once a second by the node: a flush
//! closes the chunk and writes it out, so after a `kill -9` everything up to
//! the last flush is readable by a lenient reader (see [`read_lenient`]).
//! `finish` writes the summary and footer on SIGINT / SIGTERM.

pub use mavins_link::mcap_read::{read_lenient, record_length_limit, LenientRead};

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mavins_core::estimator::NavOutput;
use mavins_link::decode::{self, DecodeOptions, Decoded};
use mavins_link::dialect::MavSeverity;
use mavins_link::frame::{encode_frame, message_id, message_name};
use mavins_link::{MavHeader, MavMessage};
use serde_json::json;

use crate::config::OnboardConfig;
use crate::pipeline::Role;

/// Topic of the configuration.
pub const TOPIC_CONFIG: &str = "/mavins/config";
/// Topic prefix of the raw inbound frames (one channel per link).
pub const TOPIC_RAW_PREFIX: &str = "/mavlink/raw/";
/// Topic of the decoded message summaries.
pub const TOPIC_JSON: &str = "/mavlink/json";
/// Topic of the estimates (replay reference).
pub const TOPIC_ESTIMATE: &str = "/mavins/estimate";
/// Topic of the Foxglove location.
pub const TOPIC_LOCATION: &str = "/mavins/location";
/// Topic of the Foxglove pose.
pub const TOPIC_POSE: &str = "/mavins/pose";
/// Topic of the Foxglove log.
pub const TOPIC_LOG: &str = "/mavins/log";
/// The estimator's health, once a second.
pub const TOPIC_HEALTH: &str = "/mavins/health";

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create recording {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer failed (disk full, …).
    #[error("MCAP write failed: {0}")]
    Mcap(#[from] mcap::McapError),
}

const SCHEMA_LOCATION_FIX: &str = r#"{"title":"foxglove.LocationFix","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"latitude":{"type":"number"},"longitude":{"type":"number"},"altitude":{"type":"number"},"position_covariance":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"position_covariance_type":{"type":"integer","description":"0 unknown, 1 approximated, 2 diagonal known, 3 known"}}}"#;
const SCHEMA_POSE_IN_FRAME: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;
const SCHEMA_LOG: &str = r#"{"title":"foxglove.Log","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"level":{"type":"integer","description":"0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer","minimum":0}}}"#;
const SCHEMA_HEALTH: &str = r#"{"title":"mavins.Health","type":"object","description":"mavins_core estimator Health (serde): phase, innovations, test ratios, NIS, 1-sigma, time since GPS fusion, dead reckoning, heading_aligned, latencies, biases, scale factors, faults, counters, observability (posterior/prior variance ratios over the window: 1 = not learnt), outage_sigma_factor (the virtual outages' kappa; sigma_pos_horiz_m includes it while dead reckoning), imu_filter_delay_s (the upstream filter's delay plus half the integration interval, undone by re-stamping), gyro_bias_step_test_ratio (< 1 accepted; faults.gyro_bias_step, counters.gyro_bias_steps)"}"#;
const SCHEMA_ESTIMATE: &str = r#"{"title":"mavins.Estimate","type":"object","description":"mavins_core NavOutput: t_us (µs, local base), position (lat_rad, lon_rad, h_m), vel_ned_mps, q_nb ([x,y,z,w]), 1-sigma position/velocity (NED) and attitude (about N,E,D), omega_b_radps"}"#;
const SCHEMA_MAVLINK: &str = r#"{"title":"mavins.MavlinkMessage","type":"object","properties":{"link":{"type":"string"},"sysid":{"type":"integer"},"compid":{"type":"integer"},"seq":{"type":"integer"},"msgid":{"type":"integer"},"name":{"type":"string"},"decoded":{"type":"object"},"text":{"type":"string"}}}"#;
const SCHEMA_CONFIG: &str = r#"{"title":"mavins.Config","type":"object","properties":{"toml":{"type":"string"},"version":{"type":"string"}}}"#;

/// A link as the recording names it.
#[derive(Debug, Clone)]
pub struct RecordedLink {
    /// Short name used in the topic (`autopilot`, `gcs0`, …).
    pub name: String,
    /// Role.
    pub role: Role,
    /// URL as given.
    pub url: String,
}

/// An open recording; see the [module documentation](self).
pub struct Recorder {
    w: mcap::Writer<BufWriter<File>>,
    raw: Vec<u16>,
    links: Vec<RecordedLink>,
    json: u16,
    estimate: u16,
    location: u16,
    pose: u16,
    log: u16,
    health: u16,
    start_unix_ns: u64,
    seq: u32,
    messages: u64,
    path: PathBuf,
    decode_opts: DecodeOptions,
    origin: Option<mavins_core::geodesy::LocalNed>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish()
    }
}

/// The bytes recorded on [`TOPIC_ESTIMATE`] for an estimate (serde JSON of
/// `NavOutput`; shortest round-trip floats, so equal bytes ⇔ equal bits).
pub fn estimate_json(nav: &NavOutput) -> Vec<u8> {
    serde_json::to_vec(nav).unwrap_or_default()
}

fn stamp(ns: u64) -> serde_json::Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

impl Recorder {
    /// Creates `path` and writes the schemas, channels and configuration.
    pub fn create(
        path: &Path,
        cfg: &OnboardConfig,
        links: &[RecordedLink],
        start_unix_ns: u64,
    ) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let compression = if cfg.record.compress {
            Some(mcap::Compression::Lz4)
        } else {
            None
        };
        let mut w = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(cfg.record.chunk_size_bytes.max(4096)))
            .profile("")
            .create(BufWriter::new(file))?;
        let none = BTreeMap::new();
        let js = "jsonschema";
        let s_cfg = w.add_schema("mavins.Config", js, SCHEMA_CONFIG.as_bytes())?;
        let s_msg = w.add_schema("mavins.MavlinkMessage", js, SCHEMA_MAVLINK.as_bytes())?;
        let s_est = w.add_schema("mavins.Estimate", js, SCHEMA_ESTIMATE.as_bytes())?;
        let s_loc = w.add_schema("foxglove.LocationFix", js, SCHEMA_LOCATION_FIX.as_bytes())?;
        let s_pose = w.add_schema("foxglove.PoseInFrame", js, SCHEMA_POSE_IN_FRAME.as_bytes())?;
        let s_log = w.add_schema("foxglove.Log", js, SCHEMA_LOG.as_bytes())?;
        let config = w.add_channel(s_cfg, TOPIC_CONFIG, "json", &none)?;
        let mut raw = Vec::new();
        for l in links {
            let meta: BTreeMap<String, String> = [
                ("role".to_string(), role_name(l.role).to_string()),
                ("url".to_string(), l.url.clone()),
            ]
            .into();
            raw.push(w.add_channel(
                0,
                &format!("{TOPIC_RAW_PREFIX}{}", l.name),
                "mavlink2",
                &meta,
            )?);
        }
        let json_ch = w.add_channel(s_msg, TOPIC_JSON, "json", &none)?;
        let estimate = w.add_channel(s_est, TOPIC_ESTIMATE, "json", &none)?;
        let location = w.add_channel(s_loc, TOPIC_LOCATION, "json", &none)?;
        let pose = w.add_channel(s_pose, TOPIC_POSE, "json", &none)?;
        let log = w.add_channel(s_log, TOPIC_LOG, "json", &none)?;
        let s_health = w.add_schema("mavins.Health", js, SCHEMA_HEALTH.as_bytes())?;
        let health = w.add_channel(s_health, TOPIC_HEALTH, "json", &none)?;
        let mut r = Self {
            w,
            raw,
            links: links.to_vec(),
            json: json_ch,
            estimate,
            location,
            pose,
            log,
            health,
            start_unix_ns,
            seq: 0,
            messages: 0,
            path: path.to_path_buf(),
            decode_opts: DecodeOptions::default(),
            origin: None,
        };
        let body = json!({"toml": cfg.to_toml(), "version": env!("CARGO_PKG_VERSION")});
        r.put(config, 0, body.to_string().as_bytes())?;
        r.flush()?;
        Ok(r)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn put(&mut self, channel: u16, local_us: u64, data: &[u8]) -> Result<(), RecordError> {
        let t = self.start_unix_ns + local_us * 1000;
        self.seq = self.seq.wrapping_add(1);
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: self.seq,
                log_time: t,
                publish_time: t,
            },
            data,
        )?;
        self.messages += 1;
        Ok(())
    }

    /// Decodes the summaries as the autopilot, once known, implies
    /// (ArduPilot's RAW_IMU scaling, truncated counts).
    pub fn set_decode_options(&mut self, opts: DecodeOptions) {
        self.decode_opts = opts;
    }

    /// Sets the origin of the pose topic (the first fix).
    pub fn set_origin(&mut self, origin: mavins_core::geodesy::Geodetic) {
        self.origin = Some(mavins_core::geodesy::LocalNed::new(origin));
    }

    /// Records one inbound message of link `link` received at `local_us`.
    pub fn inbound(
        &mut self,
        link: usize,
        local_us: u64,
        header: &MavHeader,
        msg: &MavMessage,
    ) -> Result<(), RecordError> {
        let Some(&ch) = self.raw.get(link) else {
            return Ok(());
        };
        let frame = encode_frame(header, msg);
        self.put(ch, local_us, &frame)?;
        let mut summary = json!({
            "link": self.links[link].name,
            "sysid": header.system_id,
            "compid": header.component_id,
            "seq": header.sequence,
            "msgid": message_id(msg),
            "name": message_name(msg),
        });
        match decode::decode(msg, &self.decode_opts) {
            Some(Ok(Decoded::Imu(i))) => {
                summary["decoded"] = json!({
                    "time_us": i.time.as_us(),
                    "imu_index": i.imu_index,
                    "gyro_radps": [i.gyro_radps.x, i.gyro_radps.y, i.gyro_radps.z],
                    "accel_mps2": [i.accel_mps2.x, i.accel_mps2.y, i.accel_mps2.z],
                    "temperature_c": i.temperature_c,
                });
            }
            Some(Ok(Decoded::Gps(g))) => {
                summary["decoded"] = json!({
                    "time_us": g.time.as_us(),
                    "gps_index": g.gps_index,
                    "fix_type": g.fix_type_raw,
                    "lat_deg": g.lat_rad.to_degrees(),
                    "lon_deg": g.lon_rad.to_degrees(),
                    "alt_msl_m": g.alt_msl_m,
                    "vel_ne_mps": g.vel_ne_mps.map(|v| [v.x, v.y]),
                    "h_acc_m": g.h_acc_m,
                    "v_acc_m": g.v_acc_m,
                    "s_acc_mps": g.s_acc_mps,
                    "num_sats": g.num_sats,
                });
            }
            Some(Err(e)) => summary["error"] = json!(e.to_string()),
            None => summary["text"] = json!(format!("{msg:?}")),
        }
        let bytes = summary.to_string();
        let ch = self.json;
        self.put(ch, local_us, bytes.as_bytes())
    }

    /// Records one estimate produced at `local_us`.
    pub fn estimate(&mut self, local_us: u64, nav: &NavOutput) -> Result<(), RecordError> {
        let ch = self.estimate;
        self.put(ch, local_us, &estimate_json(nav))?;
        let t_ns = self.start_unix_ns + nav.t_us * 1000;
        let s = nav.sigma_pos_ned_m;
        let loc = json!({
            "timestamp": stamp(t_ns),
            "frame_id": "wgs84",
            "latitude": nav.position.lat_rad.to_degrees(),
            "longitude": nav.position.lon_rad.to_degrees(),
            "altitude": nav.position.h_m,
            // ENU: east, north, up.
            "position_covariance": [s.y * s.y, 0.0, 0.0, 0.0, s.x * s.x, 0.0, 0.0, 0.0, s.z * s.z],
            "position_covariance_type": 2,
        });
        let ch = self.location;
        self.put(ch, local_us, loc.to_string().as_bytes())?;
        if let Some(origin) = &self.origin {
            let p = origin.geodetic_to_ned(&nav.position);
            let q = nav.q_nb.quaternion();
            let pose = json!({
                "timestamp": stamp(t_ns),
                "frame_id": "ned_first_fix",
                "pose": {
                    "position": {"x": p.x, "y": p.y, "z": p.z},
                    "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
                },
            });
            let ch = self.pose;
            self.put(ch, local_us, pose.to_string().as_bytes())?;
        }
        Ok(())
    }

    /// Records one event (as sent by STATUSTEXT).
    pub fn log(
        &mut self,
        local_us: u64,
        severity: MavSeverity,
        text: &str,
    ) -> Result<(), RecordError> {
        let level = match severity {
            MavSeverity::MAV_SEVERITY_DEBUG => 1,
            MavSeverity::MAV_SEVERITY_INFO | MavSeverity::MAV_SEVERITY_NOTICE => 2,
            MavSeverity::MAV_SEVERITY_WARNING => 3,
            MavSeverity::MAV_SEVERITY_ERROR => 4,
            _ => 5,
        };
        let body = json!({
            "timestamp": stamp(self.start_unix_ns + local_us * 1000),
            "level": level,
            "message": text,
            "name": "mavins-onboard",
            "file": "",
            "line": 0,
        });
        let ch = self.log;
        self.put(ch, local_us, body.to_string().as_bytes())
    }

    /// Records the estimator's health at `local_us`.
    pub fn health(
        &mut self,
        local_us: u64,
        health: &mavins_core::estimator::Health,
    ) -> Result<(), RecordError> {
        let body = serde_json::to_vec(health).unwrap_or_else(|_| b"{}".to_vec());
        let ch = self.health;
        self.put(ch, local_us, &body)
    }

    /// Closes the current chunk and writes it to the OS.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.w.flush()?;
        Ok(())
    }

    /// Writes the summary and footer; returns the messages written.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        self.w.finish()?;
        Ok(self.messages)
    }
}

/// The role's name in channel metadata.
pub fn role_name(r: Role) -> &'static str {
    match r {
        Role::Autopilot => "autopilot",
        Role::Gcs => "gcs",
    }
}
