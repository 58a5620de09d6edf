//! `mavins-sim score`: an estimate log's errors against a recorded truth.
//!
//! Truth: an MCAP written by `mavins-sim run --record` (`/truth/fix`,
//! `/truth/pose`; the origin from its `mavins.run` metadata, else the first
//! fix). Estimates, by file extension:
//!
//! - `.mcap`: `foxglove.LocationFix` messages on topics starting with
//!   `/estimate` (position; altitude = ellipsoidal height) and
//!   `foxglove.PoseInFrame` messages there (attitude, body FRD → NED);
//!   the time is the message's log time.
//! - `.csv`: a header line naming the columns; `t_us` (µs of simulation
//!   time) and a position — `lat_deg,lon_deg,h_m` or `north_m,east_m,down_m`
//!   (from the origin) — and/or an attitude — `qw,qx,qy,qz` or
//!   `roll_deg,pitch_deg,yaw_deg`. Other columns are ignored, so a run's
//!   `truth.csv` scores 0.
//!
//! The truth is interpolated at each estimate's time (linear in position,
//! spherical in attitude); estimates outside the truth's time span are
//! skipped and counted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mavins_core::attitude::{attitude_error_angle, quat_from_euler, QuatNb};
use mavins_core::geodesy::{Geodetic, LocalNed};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::record::{schemas, topics};
use crate::score::{Score, ScoreSummary};

/// Why a log could not be scored.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP is not readable.
    #[error("{path} is not a readable MCAP file: {source} (was it finished? try `mcap recover`)")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The reason.
        #[source]
        source: mcap::McapError,
    },
    /// The MCAP's messages end at a damaged record or before the file's
    /// data end.
    #[error("{path}: the MCAP read stopped early: {why} (was it finished? try `mcap recover`)")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// The reader's reason.
        why: String,
    },
    /// A message or CSV line does not parse.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The truth file has no truth.
    #[error("{0} has no {TRUTH} messages; record the truth with `mavins-sim run --record FILE.mcap`", TRUTH = topics::TRUTH_FIX)]
    NoTruth(PathBuf),
    /// The estimate file is neither .mcap nor .csv.
    #[error("{0}: unknown estimate format; give a .mcap or a .csv file")]
    UnknownFormat(PathBuf),
}

/// The result of [`score_files`], as printed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OfflineScore {
    /// The truth file.
    pub truth: String,
    /// The estimate file.
    pub estimates: String,
    /// Estimates skipped for lying outside the truth's time span.
    pub outside_truth: u64,
    /// The errors.
    #[serde(flatten)]
    pub score: ScoreSummary,
}

#[derive(Deserialize)]
struct FixJson {
    latitude: f64,
    longitude: f64,
    altitude: f64,
}

#[derive(Deserialize)]
struct QuatJson {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Deserialize)]
struct PoseJson {
    orientation: QuatJson,
}

#[derive(Deserialize)]
struct PoseInFrameJson {
    pose: PoseJson,
}

/// Truth tracks: NED positions from the origin, and attitudes, by time.
struct Truth {
    frame: LocalNed,
    pos: Vec<(u64, Vector3<f64>)>,
    att: Vec<(u64, QuatNb)>,
}

fn interp<T: Copy>(track: &[(u64, T)], t: u64, lerp: impl Fn(&T, &T, f64) -> T) -> Option<T> {
    let i = track.partition_point(|(ti, _)| *ti < t);
    if i < track.len() && track[i].0 == t {
        return Some(track[i].1);
    }
    if i == 0 || i >= track.len() {
        return None;
    }
    let (t0, a) = &track[i - 1];
    let (t1, b) = &track[i];
    let f = (t - t0) as f64 / (t1 - t0) as f64;
    Some(lerp(a, b, f))
}

impl Truth {
    fn position(&self, t: u64) -> Option<Vector3<f64>> {
        interp(&self.pos, t, |a, b, f| a + (b - a) * f)
    }

    fn attitude(&self, t: u64) -> Option<QuatNb> {
        interp(&self.att, t, |a, b, f| a.slerp(b, f))
    }
}

fn read(path: &Path) -> Result<Vec<u8>, OfflineError> {
    std::fs::read(path).map_err(|source| OfflineError::Read {
        path: path.to_path_buf(),
        source,
    })
}

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> OfflineError + '_ {
    move |source| OfflineError::Mcap {
        path: path.to_path_buf(),
        source,
    }
}

/// Every message of the MCAP file `buf` (read from `path`), read within
/// bounds (`mavins_link::mcap_read`); a file that ends early is an error,
/// not a shorter log.
fn mcap_messages(path: &Path, buf: &[u8]) -> Result<Vec<mcap::Message<'static>>, OfflineError> {
    let read = mavins_link::mcap_read::read_lenient(buf);
    match read.stopped_at {
        Some(why) => Err(OfflineError::Damaged {
            path: path.to_path_buf(),
            why,
        }),
        None => Ok(read.messages),
    }
}

fn json<'a, T: Deserialize<'a>>(
    path: &Path,
    topic: &str,
    data: &'a [u8],
) -> Result<T, OfflineError> {
    serde_json::from_slice(data).map_err(|e| OfflineError::Format {
        path: path.to_path_buf(),
        what: format!("message on {topic}: {e}"),
    })
}

/// The origin stored in a run's `mavins.run` metadata.
fn metadata_origin(path: &Path, buf: &[u8]) -> Result<Option<Geodetic>, OfflineError> {
    let Some(summary) = mcap::Summary::read(buf).map_err(mcap_err(path))? else {
        return Ok(None);
    };
    for idx in &summary.metadata_indexes {
        if idx.name != "mavins.run" {
            continue;
        }
        let m = mcap::read::metadata(buf, idx).map_err(mcap_err(path))?;
        let get = |k: &str| m.metadata.get(k).and_then(|v| v.parse::<f64>().ok());
        if let (Some(lat), Some(lon), Some(h)) = (
            get("origin_lat_deg"),
            get("origin_lon_deg"),
            get("origin_h_m"),
        ) {
            return Ok(Some(Geodetic::from_degrees(lat, lon, h)));
        }
    }
    Ok(None)
}

fn q_from_json(q: &QuatJson) -> QuatNb {
    UnitQuaternion::new_normalize(Quaternion::new(q.w, q.x, q.y, q.z))
}

fn load_truth(path: &Path) -> Result<Truth, OfflineError> {
    let buf = read(path)?;
    let origin = metadata_origin(path, &buf)?;
    let mut fixes: Vec<(u64, Geodetic)> = Vec::new();
    let mut att = Vec::new();
    for m in mcap_messages(path, &buf)? {
        let t_us = m.log_time / 1000;
        match m.channel.topic.as_str() {
            topics::TRUTH_FIX => {
                let f: FixJson = json(path, topics::TRUTH_FIX, &m.data)?;
                fixes.push((
                    t_us,
                    Geodetic::from_degrees(f.latitude, f.longitude, f.altitude),
                ));
            }
            topics::TRUTH_POSE => {
                let p: PoseInFrameJson = json(path, topics::TRUTH_POSE, &m.data)?;
                att.push((t_us, q_from_json(&p.pose.orientation)));
            }
            _ => {}
        }
    }
    let Some(first) = fixes.first().map(|f| f.1) else {
        return Err(OfflineError::NoTruth(path.to_path_buf()));
    };
    let frame = LocalNed::new(origin.unwrap_or(first));
    let mut pos: Vec<_> = fixes
        .iter()
        .map(|(t, g)| (*t, frame.geodetic_to_ned(g)))
        .collect();
    pos.sort_by_key(|p| p.0);
    att.sort_by_key(|a| a.0);
    Ok(Truth { frame, pos, att })
}

/// One estimate of the log.
enum Est {
    Pos(u64, Vector3<f64>),
    Att(u64, QuatNb),
}

fn load_mcap_estimates(path: &Path, frame: &LocalNed) -> Result<Vec<Est>, OfflineError> {
    let buf = read(path)?;
    let mut out = Vec::new();
    for m in mcap_messages(path, &buf)? {
        if !m.channel.topic.starts_with("/estimate") {
            continue;
        }
        let t_us = m.log_time / 1000;
        let schema = m.channel.schema.as_ref().map(|s| s.name.as_str());
        match schema {
            Some(schemas::LOCATION_FIX) => {
                let f: FixJson = json(path, &m.channel.topic, &m.data)?;
                let g = Geodetic::from_degrees(f.latitude, f.longitude, f.altitude);
                out.push(Est::Pos(t_us, frame.geodetic_to_ned(&g)));
            }
            Some(schemas::POSE_IN_FRAME) => {
                let p: PoseInFrameJson = json(path, &m.channel.topic, &m.data)?;
                out.push(Est::Att(t_us, q_from_json(&p.pose.orientation)));
            }
            _ => {}
        }
    }
    Ok(out)
}

fn load_csv_estimates(path: &Path, frame: &LocalNed) -> Result<Vec<Est>, OfflineError> {
    let text = String::from_utf8_lossy(&read(path)?).into_owned();
    let mut lines = text.lines().enumerate();
    let fmt = |what: String| OfflineError::Format {
        path: path.to_path_buf(),
        what,
    };
    let Some((_, header)) = lines.next() else {
        return Err(fmt(
            "empty file; the first line must name the columns".into()
        ));
    };
    let cols: BTreeMap<&str, usize> = header
        .split(',')
        .enumerate()
        .map(|(i, c)| (c.trim(), i))
        .collect();
    let idx = |names: &[&str]| -> Option<Vec<usize>> {
        names.iter().map(|n| cols.get(n).copied()).collect()
    };
    let t_col = idx(&["t_us"]).ok_or_else(|| fmt("no t_us column".into()))?[0];
    let geo = idx(&["lat_deg", "lon_deg", "h_m"]);
    let ned = idx(&["north_m", "east_m", "down_m"]);
    let quat = idx(&["qw", "qx", "qy", "qz"]);
    let euler = idx(&["roll_deg", "pitch_deg", "yaw_deg"]);
    if geo.is_none() && ned.is_none() && quat.is_none() && euler.is_none() {
        return Err(fmt(
            "no position (lat_deg,lon_deg,h_m or north_m,east_m,down_m) and no attitude (qw,qx,qy,qz or roll_deg,pitch_deg,yaw_deg) columns".into(),
        ));
    }
    let mut out = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<f64, OfflineError> {
            fields
                .get(i)
                .and_then(|f| f.trim().parse::<f64>().ok())
                .ok_or_else(|| fmt(format!("line {}: column {} is not a number", n + 1, i + 1)))
        };
        let t_us = num(t_col)?.max(0.0) as u64;
        if let Some(c) = &geo {
            let g = Geodetic::from_degrees(num(c[0])?, num(c[1])?, num(c[2])?);
            out.push(Est::Pos(t_us, frame.geodetic_to_ned(&g)));
        } else if let Some(c) = &ned {
            out.push(Est::Pos(
                t_us,
                Vector3::new(num(c[0])?, num(c[1])?, num(c[2])?),
            ));
        }
        if let Some(c) = &quat {
            let q = Quaternion::new(num(c[0])?, num(c[1])?, num(c[2])?, num(c[3])?);
            out.push(Est::Att(t_us, UnitQuaternion::new_normalize(q)));
        } else if let Some(c) = &euler {
            let (r, p, y) = (num(c[0])?, num(c[1])?, num(c[2])?);
            out.push(Est::Att(
                t_us,
                quat_from_euler(r.to_radians(), p.to_radians(), y.to_radians()),
            ));
        }
    }
    Ok(out)
}

/// Scores the estimates in `estimates` against the truth in `truth`.
pub fn score_files(truth: &Path, estimates: &Path) -> Result<OfflineScore, OfflineError> {
    let tr = load_truth(truth)?;
    let ext = estimates
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let ests = match ext.as_deref() {
        Some("mcap") => load_mcap_estimates(estimates, &tr.frame)?,
        Some("csv") => load_csv_estimates(estimates, &tr.frame)?,
        _ => return Err(OfflineError::UnknownFormat(estimates.to_path_buf())),
    };
    let mut score = Score::default();
    let mut outside = 0;
    for e in &ests {
        match e {
            Est::Pos(t, p) => match tr.position(*t) {
                Some(truth) => {
                    score.received += 1;
                    let d = p - truth;
                    score.horizontal_m.add(d.xy().norm());
                    score.vertical_m.add(d.z);
                }
                None => outside += 1,
            },
            Est::Att(t, q) => match tr.attitude(*t) {
                Some(truth) => {
                    score
                        .attitude_deg
                        .add(attitude_error_angle(&truth, q).to_degrees());
                }
                None => outside += 1,
            },
        }
    }
    Ok(OfflineScore {
        truth: truth.display().to_string(),
        estimates: estimates.display().to_string(),
        outside_truth: outside,
        score: score.summary(),
    })
}
