//! Loader for the recorded drive `drive_0708`: a consumer MEMS IMU at 100 Hz
//! and a u-blox RTK receiver on a car roof (the author's later config names
//! a TDK ICM-45686 and a u-blox X20), 549 s,
//! 2025-07-08 19:34 GPST, Colorado (files and licence: `FORMAT.md` and
//! `SOURCE.txt` beside the data).
//!
//! [`Drive0708::load`] reads the three files of the folder and returns IMU
//! samples in the body frame (FRD, SI units) and the RTK solution, all stamped
//! in **one time base: GPS seconds of week 2374 × 10⁶ as `t_us`**.
//!
//! # Time base
//!
//! * `.pos` epochs are GPST calendar times; `2025/07/08 19:34:18.499` is
//!   SOW 243 258.499 s, `t_us = 243_258_499_000` (parsed in integer µs, exact).
//! * IMU samples carry `t_ms`, milliseconds of the IMU's own clock. Their GPST
//!   comes from the RTKLIB time-tag file `imu_1934.csv.tag` (layout below) by
//!   the recording author's rule (`FORMAT.md`, and his `convert_imu_file.py`):
//!   `t = start + (t_ms[i] − t_ms[0]) · (end − start) / (t_ms[last] − t_ms[0])`,
//!   `end = start + last_tick / 1000`, where `t_ms[0]`, `t_ms[last]` are the
//!   first and last *kept* lines (the partial first and last lines are dropped
//!   first), then the IMU time offset of **−0.125 s** is added. See
//!   [`ImuClock`].
//!
//! **How good that mapping is** (tests `tag_pairs_index_the_csv_with_crlf_line_endings`
//! and `imu_time_offset_diagnostic`): the rule stretches the IMU clock by
//! +292 ppm (548.731 s of tag ticks over 548.571 s of `t_ms`), but the tag
//! pairs show the host and IMU clocks agree to about +11 ppm: the minimum of
//! `tick − (t_ms − t_ms[0])` over the lines complete at each tick is 140 ms in
//! the first minute and 146 ms in the last. The stretch comes from mapping
//! the first sample to the file-open time and the last one to the last write,
//! so against a constant-latency model the mapped times drift by ≈ 0.15 s
//! over the run. The yaw-rate/course-rate fit sees the same drift: the best
//! *extra* shift of the IMU times is +0.11 s before SOW 243 530 and +0.04 s
//! after (+0.05 s over the whole run); the 0.07 s change is the 281 ppm excess
//! over the ≈ 250 s between the two halves, and both halves imply a constant
//! latency of ≈ 0.11 s. The rule is kept as specified (the −0.125 s was tuned
//! with it). A better one would be `start + (t_ms − t_ms[0]) · (1 + 11e-6) + c`
//! with one fitted constant (c ≈ +0.03 s from these numbers).
//!
//! # Time-tag file layout (checked byte by byte on `imu_1934.csv.tag`)
//!
//! All little endian; it is RTKLIB's 64-byte `TIMETAGH_LEN` header whose last
//! four bytes hold `tick_f`:
//!
//! | offset | size | content | in `imu_1934.csv.tag` |
//! |---|---|---|---|
//! | 0 | 60 | ASCII `TIMETAG RTKLIB demo5`, NUL padded | 20 chars + 40 × `00` |
//! | 60 | 4 | u32 `tick_f`: host tick count (ms) when the file was opened | 1 132 621 244 |
//! | 64 | 4 | u32 `time`: GPST as Unix-style seconds (1970 epoch, **no** leap seconds) | 1 752 003 261 = 2025-07-08 19:34:21 |
//! | 68 | 8 | f64 sub-second of `time` | 0.853 999 999 999 999 2 |
//! | 76 | 8·n | n pairs (u32 `tick_ms` since open, u32 file position in bytes) | n = 37 632, first (131, 37), last (548 731, 2 530 622) |
//!
//! So `start` = GPST SOW 243 261.854 s and `end − start` = 548.731 s. The file
//! positions count **CRLF** line endings: the last one, 2 530 622, is the
//! stored CSV's 2 475 762 bytes plus one stripped `\r` for each of its 54 860
//! lines (the snapshot has LF endings; test
//! `tag_pairs_index_the_csv_with_crlf_line_endings`).
//!
//! # Frames and units
//!
//! The IMU is mounted x back, y right, z up; at rest its accelerometer reads
//! about +1 g on z (a specific force points *up*). [`Drive0708::imu_to_body`]
//! is `C_imu^b` with `f_b = C · f_imu`; body is FRD, so at rest
//! `f_b ≈ (−0.007, 0.203, −9.932) m/s²`, `|f| = 9.934 m/s²`.
//!
//! **`C` is the transpose of `Rz(ψ) Ry(θ) Rx(φ)`** for (φ, θ, ψ) = (180°,
//! −6.79°, 185.35°): the angles are the attitude of the *body* frame relative
//! to the IMU frame, `C_b^imu = Rz Ry Rx`. This is what the recording author's
//! code does (`C_imu_misalign = Euler_to_CTM(...)` from Groves, which returns
//! the transposed, coordinate-transformation matrix) and what the data
//! confirm: the literal reading `C = Rz Ry Rx` leaves a 13.6° pitch error —
//! `f_b = (−2.33, 0.10, −9.66)` at rest and a −2.26 m/s² offset between body-x
//! specific force and the GNSS along-track acceleration while driving, against
//! +0.07 m/s² with the transpose (tests `rest_specific_force_is_level_and_down`
//! and `body_x_specific_force_matches_gnss_along_track_acceleration`). The
//! angles are those of the author's `drive_config.py` at commit c35774d
//! (`[180, 0, 180] + [0, −6.79, 5.35]`); a later version of that file uses
//! `[180, 0, 180] + [−0.29, −6.60, 5.35]`. The 0.20 m/s² body-y force at
//! rest (1.2° of roll) is left to the levelling.
//!
//! The gyro-z bias of "about −0.17 deg/s" in `FORMAT.md` is in the **body FRD
//! frame** (z down): the rest mean is −0.173 °/s about body z, +0.174 °/s
//! about the raw IMU z (up) axis. Accelerations are converted with
//! g₀ = 9.806 65 m/s², angular rates from deg/s to rad/s.
//!
//! # GNSS
//!
//! The RTK solution ([`GnssEpoch`]) is the antenna's; the antenna sits at
//! [`Drive0708::lever_arm_b_m`] = [0, −0.05, 0] m (FRD) from the IMU. With
//! 2 189 fixed epochs of centimetre level it is the truth for the outage
//! protocol ([`OutageProtocol`]).

use std::fmt;
use std::path::{Path, PathBuf};

use mavins_core::attitude::{self, QuatNb};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::sample::{GpsFixType, GpsSample, ImuSample};
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;
use thiserror::Error;

/// GPS week of the recording (2025-07-08 is its Tuesday).
pub const GPS_WEEK: u32 = 2374;
/// The GPS epoch 1980-01-06 00:00:00 as Unix-style seconds.
pub const GPS_EPOCH_UNIX_S: i64 = 315_964_800;
/// Seconds in a GPS week.
pub const SECONDS_PER_WEEK: i64 = 604_800;
/// File name of the IMU log.
pub const IMU_FILE: &str = "imu_1934.csv";
/// File name of the IMU log's RTKLIB time-tag file.
pub const IMU_TAG_FILE: &str = "imu_1934.csv.tag";
/// File name of the RTKLIB solution.
pub const POS_FILE: &str = "gnss_1934_sf.pos";
/// Length of the text part of a time-tag header, bytes.
pub const TAG_TEXT_LEN: usize = 60;
/// Bytes before the first (tick, position) pair: text, `tick_f`, `time`, sub-second.
pub const TAG_PREAMBLE_LEN: usize = 76;
/// How every RTKLIB time-tag header starts.
pub const TAG_MAGIC_PREFIX: &str = "TIMETAG RTKLIB ";
/// IMU time offset added to the tag-derived sample times, µs (the IMU clock lags GPST).
pub const IMU_TIME_OFFSET_US: i64 = -125_000;
/// Standard gravity used to convert the log's accelerations from g, m/s².
pub const STANDARD_GRAVITY_MPS2: f64 = 9.806_65;
/// IMU → body Euler angles (roll, pitch, yaw), degrees, as given in `FORMAT.md`
/// (see the module docs for how they build [`Drive0708::imu_to_body`]).
pub const IMU_TO_BODY_EULER_DEG: [f64; 3] = [180.0, -6.79, 185.35];
/// Lever arm IMU → GNSS antenna, body FRD, m.
pub const LEVER_ARM_IMU_TO_ANTENNA_B_M: [f64; 3] = [0.0, -0.05, 0.0];
/// Horizontal GNSS speed above which the car counts as moving for the rest
/// detection, m/s (the RTK velocity noise at rest is about 0.01 m/s).
pub const REST_SPEED_MPS: f64 = 0.1;
/// Margin kept between the end of the rest period and the first moving GNSS
/// epoch, µs.
pub const REST_MARGIN_US: u64 = 1_000_000;
/// Largest gap between two RTK epochs that [`Drive0708::rtk_truth_at`]
/// interpolates across, µs.
pub const TRUTH_MAX_GAP_US: u64 = 300_000;
/// How many skipped lines [`LoadReport::skipped`] lists in detail.
pub const MAX_SKIPPED_DETAILS: usize = 32;

const IMU_FIELDS: usize = 7;
const POS_FIELDS: usize = 24;

/// What can go wrong loading the recording. Every variant names the file.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// A file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The time-tag file is shorter than its 76-byte preamble.
    #[error("{path}: {len} bytes is too short for a time-tag file (76-byte preamble: 60-byte text, u32 tick_f, u32 time, f64 sub-second)")]
    TagTooShort {
        /// The file.
        path: PathBuf,
        /// Its length, bytes.
        len: usize,
    },
    /// The time-tag header text is not RTKLIB's.
    #[error("{path}: bytes 0..60 are not an RTKLIB time-tag header: expected text starting `TIMETAG RTKLIB `, found {found:?}")]
    TagHeader {
        /// The file.
        path: PathBuf,
        /// The header text found (non-printable bytes escaped).
        found: String,
    },
    /// The time-tag pairs do not fill whole 8-byte records.
    #[error("{path}: {trailing} trailing bytes after the last whole (tick, position) pair at offset {offset}: truncated time-tag file")]
    TagTruncated {
        /// The file.
        path: PathBuf,
        /// Bytes left over.
        trailing: usize,
        /// Offset of the partial record.
        offset: usize,
    },
    /// The time-tag file has a header but no (tick, position) pairs.
    #[error("{path}: no (tick, position) pairs after the header: the end time is undefined")]
    TagNoPairs {
        /// The file.
        path: PathBuf,
    },
    /// The last tag tick is 0 ms: the end time equals the start time.
    #[error("{path}: the last (tick, position) pair has tick 0 ms: the recording spans no time")]
    TagZeroSpan {
        /// The file.
        path: PathBuf,
    },
    /// The time-tag start time is not inside GPS week 2374 (or its sub-second is not in [0, 1)).
    #[error("{path}: start time {time_s} s + {subsec_s} s (GPST, Unix-style, bytes 64..76) is not inside GPS week {GPS_WEEK}")]
    TagTime {
        /// The file.
        path: PathBuf,
        /// Whole seconds read.
        time_s: u32,
        /// Sub-second read.
        subsec_s: f64,
    },
    /// Too few valid IMU lines to define the time mapping.
    #[error("{path}: {found} valid IMU lines after dropping the partial first and last lines; need at least 2")]
    TooFewImuSamples {
        /// The file.
        path: PathBuf,
        /// Valid lines found.
        found: usize,
    },
    /// The solution file has no column header of the expected form.
    #[error("{path}:{line}: column header {found:?} is not RTKLIB's lat/lon/height solution with velocity (`%  GPST latitude(deg) longitude(deg) height(m) Q ns ... vn(m/s) ...`)")]
    PosColumns {
        /// The file.
        path: PathBuf,
        /// Line of the header (1-based).
        line: usize,
        /// The header found.
        found: String,
    },
    /// The solution file has no `%  GPST ...` column-header line at all.
    #[error("{path}: no `%  GPST latitude(deg) ...` column-header line: not an RTKLIB .pos file with lat/lon/height")]
    PosNoHeader {
        /// The file.
        path: PathBuf,
    },
    /// No valid epoch in the solution file.
    #[error(
        "{path}: no valid solution epoch ({malformed} malformed lines; first: {first_reason})"
    )]
    NoGnssEpochs {
        /// The file.
        path: PathBuf,
        /// Malformed lines.
        malformed: usize,
        /// Why the first malformed line was rejected.
        first_reason: String,
    },
}

/// One line skipped while loading, with the reason.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SkippedLine {
    /// File name.
    pub file: String,
    /// Line number, 1-based.
    pub line: usize,
    /// What is wrong with it.
    pub reason: String,
}

impl fmt::Display for SkippedLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.file, self.line, self.reason)
    }
}

/// What [`Drive0708::load`] read, kept and skipped.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct LoadReport {
    /// Lines in the IMU CSV.
    pub imu_lines: usize,
    /// IMU samples kept.
    pub imu_samples: usize,
    /// The first and last IMU lines, dropped as possibly partial (0, 1 or 2).
    pub imu_partial_skipped: usize,
    /// Interior IMU lines skipped as malformed (wrong field count, not a
    /// number, not finite, empty, invalid UTF-8).
    pub imu_malformed: usize,
    /// Interior IMU lines skipped because `t_ms` did not increase.
    pub imu_non_monotonic: usize,
    /// Lines in the solution file.
    pub gnss_lines: usize,
    /// Header (`%`) lines in the solution file.
    pub gnss_header_lines: usize,
    /// Epochs kept.
    pub gnss_epochs: usize,
    /// Solution lines skipped as malformed (including times that do not increase).
    pub gnss_malformed: usize,
    /// (tick, position) pairs in the time-tag file.
    pub tag_pairs: usize,
    /// Tag pairs whose tick went backwards (counted, not used).
    pub tag_non_monotonic: usize,
    /// The first [`MAX_SKIPPED_DETAILS`] skipped lines (partial and malformed) with reasons.
    pub skipped: Vec<SkippedLine>,
}

impl LoadReport {
    fn skip(&mut self, file: &str, line: usize, reason: impl Into<String>) {
        if self.skipped.len() < MAX_SKIPPED_DETAILS {
            self.skipped.push(SkippedLine {
                file: file.to_owned(),
                line,
                reason: reason.into(),
            });
        }
    }
}

/// One (tick, file position) record of a time-tag file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TagPair {
    /// Host tick, ms since the file was opened.
    pub tick_ms: u32,
    /// Bytes written to the logged file by then.
    pub file_pos: u32,
}

/// A parsed RTKLIB time-tag file (layout in the module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimeTag {
    /// Header text after `TIMETAG RTKLIB ` (e.g. `demo5`).
    pub version: String,
    /// Host tick count when the file was opened, ms.
    pub tick_f_ms: u32,
    /// GPST at file open, whole Unix-style seconds (1970 epoch, no leap seconds).
    pub time_s: u32,
    /// Sub-second part of the GPST at file open, s.
    pub subsec_s: f64,
    /// The (tick, position) records in file order.
    pub pairs: Vec<TagPair>,
}

impl TimeTag {
    /// Parses a time-tag file's bytes; `path` only names the file in errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self, DatasetError> {
        if bytes.len() < TAG_PREAMBLE_LEN {
            return Err(DatasetError::TagTooShort {
                path: path.to_owned(),
                len: bytes.len(),
            });
        }
        let text = &bytes[..TAG_TEXT_LEN];
        let text_end = text.iter().position(|&b| b == 0).unwrap_or(TAG_TEXT_LEN);
        let text = &text[..text_end];
        let version = match std::str::from_utf8(text) {
            Ok(s) if s.starts_with(TAG_MAGIC_PREFIX) => s[TAG_MAGIC_PREFIX.len()..].to_owned(),
            _ => {
                return Err(DatasetError::TagHeader {
                    path: path.to_owned(),
                    found: text.escape_ascii().to_string(),
                })
            }
        };
        let u32_at =
            |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let tick_f_ms = u32_at(60);
        let time_s = u32_at(64);
        let mut sub = [0u8; 8];
        sub.copy_from_slice(&bytes[68..76]);
        let subsec_s = f64::from_le_bytes(sub);
        let body = &bytes[TAG_PREAMBLE_LEN..];
        if body.len() % 8 != 0 {
            return Err(DatasetError::TagTruncated {
                path: path.to_owned(),
                trailing: body.len() % 8,
                offset: TAG_PREAMBLE_LEN + body.len() / 8 * 8,
            });
        }
        let pairs: Vec<TagPair> = body
            .chunks_exact(8)
            .map(|c| TagPair {
                tick_ms: u32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                file_pos: u32::from_le_bytes([c[4], c[5], c[6], c[7]]),
            })
            .collect();
        if pairs.is_empty() {
            return Err(DatasetError::TagNoPairs {
                path: path.to_owned(),
            });
        }
        Ok(Self {
            version,
            tick_f_ms,
            time_s,
            subsec_s,
            pairs,
        })
    }

    /// Reads and parses a time-tag file.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        Self::parse(&read_bytes(path)?, path)
    }

    /// GPST at file open as µs of GPS week [`GPS_WEEK`]; `None` when it is
    /// outside that week or the sub-second is not in [0, 1).
    pub fn start_us(&self) -> Option<u64> {
        gpst_unix_to_sow_us(i64::from(self.time_s), self.subsec_s, GPS_WEEK)
    }

    /// Tick of the last pair, ms after file open: `end = start + last_tick / 1000`.
    pub fn last_tick_ms(&self) -> u32 {
        self.pairs.last().map_or(0, |p| p.tick_ms)
    }

    /// Pairs whose tick is smaller than the one before.
    pub fn non_monotonic_pairs(&self) -> usize {
        self.pairs
            .windows(2)
            .filter(|w| w[1].tick_ms < w[0].tick_ms)
            .count()
    }
}

/// GPST given as Unix-style seconds (RTKLIB's `gtime_t` holding GPST: 1970
/// epoch, no leap seconds) → µs of GPS week `week`. `None` when the time is
/// not inside that week or `subsec_s` is not in [0, 1).
pub fn gpst_unix_to_sow_us(time_s: i64, subsec_s: f64, week: u32) -> Option<u64> {
    if !(0.0..1.0).contains(&subsec_s) {
        return None;
    }
    let sow_s = time_s - GPS_EPOCH_UNIX_S - i64::from(week) * SECONDS_PER_WEEK;
    if !(0..SECONDS_PER_WEEK).contains(&sow_s) {
        return None;
    }
    // Round the sub-second to µs; 0.999 999 6 s would round up into the next second.
    let us = u64::try_from(sow_s).ok()? * 1_000_000 + (subsec_s * 1e6).round() as u64;
    (us < SECONDS_PER_WEEK as u64 * 1_000_000).then_some(us)
}

/// GPST calendar date and time (seconds of day in µs) → µs of GPS week `week`;
/// `None` outside that week or for an invalid date.
pub fn gpst_calendar_to_sow_us(
    year: i64,
    month: u32,
    day: u32,
    sod_us: u64,
    week: u32,
) -> Option<u64> {
    // Years outside GPS's era would overflow the day arithmetic below.
    if !(1980..=2200).contains(&year)
        || !(1..=12).contains(&month)
        || !(1..=31).contains(&day)
        || sod_us >= 86_400_000_000
    {
        return None;
    }
    let days = days_from_civil(year, month, day);
    let sod_s = i64::try_from(sod_us / 1_000_000).ok()?;
    let time_s = days * 86_400 + sod_s;
    let whole = gpst_unix_to_sow_us(time_s, 0.0, week)?;
    let us = whole + sod_us % 1_000_000;
    (us < SECONDS_PER_WEEK as u64 * 1_000_000).then_some(us)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's algorithm).
fn days_from_civil(year: i64, month: u32, day: u32) -> i64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = i64::from(month);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(day) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The mapping from the IMU's `t_ms` to the GPST time base (module docs):
/// `t_us = start_us + (t_ms − first_t_ms) · (end_us − start_us) / (last_t_ms − first_t_ms) + offset_us`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImuClock {
    /// GPST of the tag file's open time, µs of week.
    pub start_us: u64,
    /// `start_us + last_tick · 1000`, µs of week.
    pub end_us: u64,
    /// `t_ms` of the first kept IMU line.
    pub first_t_ms: u64,
    /// `t_ms` of the last kept IMU line.
    pub last_t_ms: u64,
    /// Offset added after the mapping, µs ([`IMU_TIME_OFFSET_US`]).
    pub offset_us: i64,
}

impl ImuClock {
    /// GPST (µs of week) of an IMU `t_ms`. Values outside
    /// [`first_t_ms`, `last_t_ms`] extrapolate; times before the week start clamp to 0.
    pub fn t_us(&self, t_ms: u64) -> u64 {
        let rel_ms = t_ms as f64 - self.first_t_ms as f64;
        let t = self.start_us as f64 + rel_ms * self.us_per_ms() + self.offset_us as f64;
        t.round().max(0.0) as u64
    }

    /// IMU-clock scale: GPST µs per IMU ms (1000 for a perfect clock).
    pub fn us_per_ms(&self) -> f64 {
        (self.end_us - self.start_us) as f64 / (self.last_t_ms - self.first_t_ms) as f64
    }
}

/// RTKLIB solution quality `Q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum PosQuality {
    /// 0: no solution.
    NoSolution,
    /// 1: RTK fixed.
    Fix,
    /// 2: RTK float.
    Float,
    /// 3: SBAS.
    Sbas,
    /// 4: DGPS.
    Dgps,
    /// 5: single point.
    Single,
    /// 6: PPP.
    Ppp,
    /// 7: dead reckoning.
    DeadReckoning,
}

impl PosQuality {
    /// From RTKLIB's numeric `Q`.
    pub fn from_code(q: u8) -> Option<Self> {
        Some(match q {
            0 => Self::NoSolution,
            1 => Self::Fix,
            2 => Self::Float,
            3 => Self::Sbas,
            4 => Self::Dgps,
            5 => Self::Single,
            6 => Self::Ppp,
            7 => Self::DeadReckoning,
            _ => return None,
        })
    }

    /// RTKLIB's numeric `Q`.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The MAVLink-ordered fix type: Fix → RtkFixed, Float → RtkFloat,
    /// SBAS/DGPS/PPP → Dgps, Single → Fix3d, none / dead reckoning → NoFix.
    pub fn fix_type(self) -> GpsFixType {
        match self {
            Self::Fix => GpsFixType::RtkFixed,
            Self::Float => GpsFixType::RtkFloat,
            Self::Sbas | Self::Dgps | Self::Ppp => GpsFixType::Dgps,
            Self::Single => GpsFixType::Fix3d,
            Self::NoSolution | Self::DeadReckoning => GpsFixType::NoFix,
        }
    }
}

/// One epoch of the RTKLIB solution (antenna position and velocity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GnssEpoch {
    /// Time of validity, µs of GPS week 2374 (GPST).
    pub t_us: u64,
    /// Antenna position, WGS-84 (latitude, longitude rad; ellipsoidal height m).
    pub position: Geodetic,
    /// Velocity NED, m/s (`[vn, ve, −vu]` of the file).
    pub vel_ned_mps: Vector3<f64>,
    /// Position standard deviations `[sdn, sde, sdu]`, m.
    pub sd_ned_m: Vector3<f64>,
    /// Velocity standard deviations `[sdvn, sdve, sdvu]`, m/s.
    pub sd_vel_ned_mps: Vector3<f64>,
    /// Solution quality `Q`.
    pub q: PosQuality,
    /// Satellites used.
    pub ns: u8,
    /// Age of differential corrections, s.
    pub age_s: f64,
    /// Ambiguity ratio test value.
    pub ratio: f64,
}

impl GnssEpoch {
    /// Horizontal speed, m/s.
    pub fn speed_h_mps(&self) -> f64 {
        self.vel_ned_mps.x.hypot(self.vel_ned_mps.y)
    }

    /// Course over ground `atan2(ve, vn)`, rad in (−π, π].
    pub fn course_rad(&self) -> f64 {
        self.vel_ned_mps.y.atan2(self.vel_ned_mps.x)
    }

    /// True for an RTK fixed epoch (Q = 1).
    pub fn is_fixed(&self) -> bool {
        self.q == PosQuality::Fix
    }

    /// As the estimator's [`GpsSample`]: `t_us` is the time of validity (no
    /// latency in a post-processed solution); `h_acc` is the **larger** of
    /// `sdn`, `sde` (a per-axis σ that understates neither axis when the
    /// filter fuses north and east separately, as EKF2 does with `hAcc`; here
    /// `sdn = sde` in every epoch so it equals `hypot(sdn, sde)/√2`);
    /// `v_acc = sdu`; `s_acc` the larger of `sdvn`, `sdve`; fix type per
    /// [`PosQuality::fix_type`].
    pub fn to_gps_sample(&self) -> GpsSample {
        GpsSample {
            t_us: self.t_us,
            position: self.position,
            vel_ned_mps: self.vel_ned_mps,
            vel_down_valid: true,
            h_acc_m: self.sd_ned_m.x.max(self.sd_ned_m.y),
            v_acc_m: self.sd_ned_m.z,
            s_acc_mps: self.sd_vel_ned_mps.x.max(self.sd_vel_ned_mps.y),
            fix_type: self.q.fix_type(),
            num_sats: self.ns,
        }
    }
}

/// The recording author's IMU noise figures (`FORMAT.md`), in SI.
///
/// In the author's filter (`GNSS_IMU.py`, Groves' loosely coupled EKF) each
/// figure `x` becomes the PSD `(x · √100 Hz)²` and `Q = PSD · τ`, i.e. 10× the
/// root PSDs below; the project's KF-GINS baseline used the figures as given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DatasetNoise {
    /// Gyro white noise (angle random walk) root PSD, rad/s/√Hz (= rad/√s);
    /// 0.0038 deg/s/√Hz.
    pub gyro_white_radps_per_rthz: f64,
    /// Accelerometer white noise (velocity random walk) root PSD,
    /// m/s²/√Hz (= m/s/√s); 70 µg/√Hz with g₀ = 9.806 65 m/s².
    pub accel_white_mps2_per_rthz: f64,
    /// Accelerometer bias random-walk driving noise, m/s³/√Hz; given as
    /// "7 µg/√Hz" (read as 7 µg/s/√Hz: the unit of a bias random walk).
    pub accel_bias_rw_mps3_per_rthz: f64,
    /// Gyro bias random-walk driving noise, rad/s²/√Hz; 3.8e-5 deg/s²/√Hz.
    pub gyro_bias_rw_radps2_per_rthz: f64,
}

impl DatasetNoise {
    /// The figures of `FORMAT.md` converted to SI.
    pub fn drive_0708() -> Self {
        Self {
            gyro_white_radps_per_rthz: 0.0038_f64.to_radians(),
            accel_white_mps2_per_rthz: 70e-6 * STANDARD_GRAVITY_MPS2,
            accel_bias_rw_mps3_per_rthz: 7e-6 * STANDARD_GRAVITY_MPS2,
            gyro_bias_rw_radps2_per_rthz: 3.8e-5_f64.to_radians(),
        }
    }
}

impl Default for DatasetNoise {
    fn default() -> Self {
        Self::drive_0708()
    }
}

/// The recording, loaded: body-frame IMU samples and the RTK solution in the
/// GPST seconds-of-week time base (module docs).
#[derive(Debug, Clone)]
pub struct Drive0708 {
    /// IMU samples, body FRD, rad/s and m/s², `t_us` GPST µs of week, increasing.
    pub imu: Vec<ImuSample>,
    /// RTK epochs (antenna), `t_us` GPST µs of week, increasing.
    pub gnss: Vec<GnssEpoch>,
    /// Lever arm IMU → antenna, body FRD, m.
    pub lever_arm_b_m: Vector3<f64>,
    /// `C_imu^b`: `f_b = imu_to_body · f_imu` (module docs for the convention).
    pub imu_to_body: Matrix3<f64>,
    /// The author's noise figures in SI.
    pub noise: DatasetNoise,
    /// The `t_ms` → GPST mapping used for [`Self::imu`].
    pub imu_clock: ImuClock,
    /// The parsed IMU time-tag file.
    pub time_tag: TimeTag,
    /// What was read, kept and skipped.
    pub report: LoadReport,
}

impl Drive0708 {
    /// Loads `imu_1934.csv`, `imu_1934.csv.tag` and `gnss_1934_sf.pos` from `dir`.
    ///
    /// The first and last IMU lines are always dropped (possibly partial);
    /// malformed lines are skipped and counted in [`Self::report`]. Missing
    /// files, a wrong tag header, a truncated tag file, fewer than two valid
    /// IMU lines or no valid epoch are errors.
    pub fn load(dir: &Path) -> Result<Self, DatasetError> {
        let mut report = LoadReport::default();
        let tag_path = dir.join(IMU_TAG_FILE);
        let time_tag = TimeTag::read(&tag_path)?;
        report.tag_pairs = time_tag.pairs.len();
        report.tag_non_monotonic = time_tag.non_monotonic_pairs();
        let start_us = time_tag.start_us().ok_or_else(|| DatasetError::TagTime {
            path: tag_path.clone(),
            time_s: time_tag.time_s,
            subsec_s: time_tag.subsec_s,
        })?;

        if time_tag.last_tick_ms() == 0 {
            return Err(DatasetError::TagZeroSpan { path: tag_path });
        }
        let imu_path = dir.join(IMU_FILE);
        let raw = parse_imu_csv(&read_bytes(&imu_path)?, &mut report);
        let (first, last) = match (raw.first(), raw.last()) {
            (Some(f), Some(l)) if raw.len() >= 2 => (f.t_ms, l.t_ms),
            _ => {
                return Err(DatasetError::TooFewImuSamples {
                    path: imu_path,
                    found: raw.len(),
                })
            }
        };
        let imu_clock = ImuClock {
            start_us,
            end_us: start_us + u64::from(time_tag.last_tick_ms()) * 1000,
            first_t_ms: first,
            last_t_ms: last,
            offset_us: IMU_TIME_OFFSET_US,
        };
        let imu_to_body = imu_to_body_dcm();
        let imu: Vec<ImuSample> = raw
            .iter()
            .map(|r| ImuSample {
                t_us: imu_clock.t_us(r.t_ms),
                gyro_radps: imu_to_body * r.gyro_dps.map(f64::to_radians),
                accel_mps2: imu_to_body * (r.accel_g * STANDARD_GRAVITY_MPS2),
                temperature_c: None,
            })
            .collect();
        report.imu_samples = imu.len();

        let pos_path = dir.join(POS_FILE);
        let gnss = parse_pos(&read_bytes(&pos_path)?, &pos_path, &mut report)?;
        report.gnss_epochs = gnss.len();

        Ok(Self {
            imu,
            gnss,
            lever_arm_b_m: Vector3::from(LEVER_ARM_IMU_TO_ANTENNA_B_M),
            imu_to_body,
            noise: DatasetNoise::drive_0708(),
            imu_clock,
            time_tag,
            report,
        })
    }

    /// The epoch nearest to `t_us` if it is within `tol_us`.
    pub fn epoch_near(&self, t_us: u64, tol_us: u64) -> Option<&GnssEpoch> {
        let i = self.gnss.partition_point(|e| e.t_us < t_us);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|k| self.gnss.get(k))
            .filter(|e| e.t_us.abs_diff(t_us) <= tol_us)
            .min_by_key(|e| e.t_us.abs_diff(t_us))
    }

    /// RTK truth (antenna) at `t_us`: the fixed epoch itself at an epoch time,
    /// else linear interpolation between the two bracketing epochs; `None`
    /// unless both are RTK fixed and at most [`TRUTH_MAX_GAP_US`] apart, or
    /// outside the solution's span.
    pub fn rtk_truth_at(&self, t_us: u64) -> Option<Geodetic> {
        let i = self.gnss.partition_point(|e| e.t_us < t_us);
        let b = self.gnss.get(i)?;
        if b.t_us == t_us {
            return b.is_fixed().then_some(b.position);
        }
        let a = self.gnss.get(i.checked_sub(1)?)?;
        if !a.is_fixed() || !b.is_fixed() || b.t_us - a.t_us > TRUTH_MAX_GAP_US {
            return None;
        }
        let u = (t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64;
        let (pa, pb) = (a.position, b.position);
        Some(Geodetic {
            lat_rad: pa.lat_rad + u * (pb.lat_rad - pa.lat_rad),
            lon_rad: pa.lon_rad + u * (pb.lon_rad - pa.lon_rad),
            h_m: pa.h_m + u * (pb.h_m - pa.h_m),
        })
    }

    /// End of the initial rest period, µs: [`REST_MARGIN_US`] before the first
    /// epoch whose horizontal speed exceeds [`REST_SPEED_MPS`] (243 295.499 s
    /// here, 33.8 s of IMU data at rest). `None` if the car never moves.
    pub fn rest_end_us(&self) -> Option<u64> {
        self.gnss
            .iter()
            .find(|e| e.speed_h_mps() > REST_SPEED_MPS)
            .map(|e| e.t_us.saturating_sub(REST_MARGIN_US))
    }

    /// Mean body specific force (m/s²) and angular rate (rad/s) over the IMU
    /// samples with `t0_us <= t_us < t1_us`, and how many there were; `None` if none.
    pub fn imu_mean(&self, t0_us: u64, t1_us: u64) -> Option<ImuMean> {
        let i0 = self.imu.partition_point(|s| s.t_us < t0_us);
        let i1 = self.imu.partition_point(|s| s.t_us < t1_us);
        let n = i1.checked_sub(i0).filter(|&n| n > 0)?;
        let (f, w) = self.imu[i0..i1]
            .iter()
            .fold((Vector3::zeros(), Vector3::zeros()), |(f, w), s| {
                (f + s.accel_mps2, w + s.gyro_radps)
            });
        Some(ImuMean {
            accel_mps2: f / n as f64,
            gyro_radps: w / n as f64,
            samples: n,
        })
    }
}

/// Mean of IMU samples over an interval, body FRD.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImuMean {
    /// Mean specific force, m/s².
    pub accel_mps2: Vector3<f64>,
    /// Mean angular rate, rad/s.
    pub gyro_radps: Vector3<f64>,
    /// Samples averaged.
    pub samples: usize,
}

/// `C_imu^b` of the recording: `(Rz(ψ) Ry(θ) Rx(φ))ᵀ` with
/// [`IMU_TO_BODY_EULER_DEG`] — the angles are the attitude of the body frame
/// relative to the IMU frame (module docs for the evidence).
pub fn imu_to_body_dcm() -> Matrix3<f64> {
    let [r, p, y] = IMU_TO_BODY_EULER_DEG.map(f64::to_radians);
    attitude::dcm_from_quat(&attitude::quat_from_euler(r, p, y)).transpose()
}

struct RawImu {
    t_ms: u64,
    accel_g: Vector3<f64>,
    gyro_dps: Vector3<f64>,
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, DatasetError> {
    std::fs::read(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Lines of a text file, split on `\n` with a trailing `\r` removed; the empty
/// piece after a final newline is not a line.
fn split_lines(bytes: &[u8]) -> Vec<&[u8]> {
    let mut lines: Vec<&[u8]> = bytes
        .split(|&b| b == b'\n')
        .map(|l| l.strip_suffix(b"\r").unwrap_or(l))
        .collect();
    if bytes.is_empty() || bytes.ends_with(b"\n") {
        lines.pop();
    }
    lines
}

fn parse_imu_line(line: &[u8]) -> Result<RawImu, String> {
    let text = std::str::from_utf8(line).map_err(|_| "not valid UTF-8".to_owned())?;
    if text.trim().is_empty() {
        return Err("empty line".to_owned());
    }
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    if fields.len() != IMU_FIELDS {
        return Err(format!(
            "expected {IMU_FIELDS} comma-separated fields `ax,ay,az,gx,gy,gz,t_ms`, found {}",
            fields.len()
        ));
    }
    let mut v = [0.0; 6];
    for (k, (slot, name)) in v
        .iter_mut()
        .zip(["ax", "ay", "az", "gx", "gy", "gz"])
        .enumerate()
    {
        *slot = fields[k]
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| {
                format!(
                    "field {} ({name}) {:?} is not a finite number",
                    k + 1,
                    fields[k]
                )
            })?;
    }
    let t_ms = fields[6].parse::<u64>().map_err(|_| {
        format!(
            "field 7 (t_ms) {:?} is not a non-negative integer",
            fields[6]
        )
    })?;
    Ok(RawImu {
        t_ms,
        accel_g: Vector3::new(v[0], v[1], v[2]),
        gyro_dps: Vector3::new(v[3], v[4], v[5]),
    })
}

fn parse_imu_csv(bytes: &[u8], report: &mut LoadReport) -> Vec<RawImu> {
    let lines = split_lines(bytes);
    report.imu_lines = lines.len();
    let n = lines.len();
    let mut out: Vec<RawImu> = Vec::with_capacity(n);
    for (i, line) in lines.iter().enumerate() {
        let lineno = i + 1;
        if i == 0 || i + 1 == n {
            report.imu_partial_skipped += 1;
            let which = if i == 0 { "first" } else { "last" };
            report.skip(
                IMU_FILE,
                lineno,
                format!("{which} line dropped as possibly partial"),
            );
            continue;
        }
        match parse_imu_line(line) {
            Ok(r) => {
                if let Some(prev) = out.last() {
                    if r.t_ms <= prev.t_ms {
                        report.imu_non_monotonic += 1;
                        report.skip(
                            IMU_FILE,
                            lineno,
                            format!(
                                "t_ms {} does not increase (previous kept {})",
                                r.t_ms, prev.t_ms
                            ),
                        );
                        continue;
                    }
                }
                out.push(r);
            }
            Err(reason) => {
                report.imu_malformed += 1;
                report.skip(IMU_FILE, lineno, reason);
            }
        }
    }
    out
}

/// `YYYY/MM/DD` and `HH:MM:SS.sss` (GPST) → µs of week [`GPS_WEEK`].
fn parse_pos_time(date: &str, time: &str) -> Result<u64, String> {
    let bad_date = || format!("date {date:?} is not YYYY/MM/DD");
    let d: Vec<&str> = date.split('/').collect();
    let [y, mo, da] = d.as_slice() else {
        return Err(bad_date());
    };
    let year: i64 = y.parse().map_err(|_| bad_date())?;
    let month: u32 = mo.parse().map_err(|_| bad_date())?;
    let day: u32 = da.parse().map_err(|_| bad_date())?;
    let bad_time = || format!("time {time:?} is not HH:MM:SS.sss");
    let t: Vec<&str> = time.split(':').collect();
    let [hh, mm, ss] = t.as_slice() else {
        return Err(bad_time());
    };
    let h: u64 = hh.parse().map_err(|_| bad_time())?;
    let m: u64 = mm.parse().map_err(|_| bad_time())?;
    let (s_int, s_frac) = ss.split_once('.').unwrap_or((ss, ""));
    let s: u64 = s_int.parse().map_err(|_| bad_time())?;
    if h > 23 || m > 59 || s > 59 || s_frac.len() > 9 || !s_frac.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(bad_time());
    }
    // Fraction to µs, rounding half up beyond 6 digits.
    let mut frac_ns: u64 = 0;
    for k in 0..9 {
        frac_ns = frac_ns * 10 + s_frac.as_bytes().get(k).map_or(0, |b| u64::from(b - b'0'));
    }
    let frac_us = (frac_ns + 500) / 1000;
    let sod_us = ((h * 60 + m) * 60 + s) * 1_000_000 + frac_us;
    gpst_calendar_to_sow_us(year, month, day, sod_us, GPS_WEEK)
        .ok_or_else(|| format!("{date} {time} is not a valid GPST time inside GPS week {GPS_WEEK}"))
}

fn parse_pos_line(text: &str) -> Result<GnssEpoch, String> {
    let f: Vec<&str> = text.split_whitespace().collect();
    if f.len() != POS_FIELDS {
        return Err(format!(
            "expected {POS_FIELDS} whitespace-separated fields (date time lat lon h Q ns sdn sde sdu sdne sdeu sdun age ratio vn ve vu sdvn sdve sdvu sdvne sdveu sdvun), found {}",
            f.len()
        ));
    }
    let t_us = parse_pos_time(f[0], f[1])?;
    const NAMES: [&str; 22] = [
        "lat", "lon", "h", "Q", "ns", "sdn", "sde", "sdu", "sdne", "sdeu", "sdun", "age", "ratio",
        "vn", "ve", "vu", "sdvn", "sdve", "sdvu", "sdvne", "sdveu", "sdvun",
    ];
    let mut v = [0.0; 22];
    for (k, slot) in v.iter_mut().enumerate() {
        *slot = f[k + 2]
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| {
                format!(
                    "field {} ({}) {:?} is not a finite number",
                    k + 3,
                    NAMES[k],
                    f[k + 2]
                )
            })?;
    }
    let small_int = |x: f64, name: &str, max: f64| -> Result<u8, String> {
        if x.fract() == 0.0 && (0.0..=max).contains(&x) {
            Ok(x as u8)
        } else {
            Err(format!("{name} {x} is not an integer in 0..={max}"))
        }
    };
    let q = PosQuality::from_code(small_int(v[3], "Q", 7.0)?)
        .ok_or_else(|| "Q out of range".to_owned())?;
    let ns = small_int(v[4], "ns", 255.0)?;
    if !(-90.0..=90.0).contains(&v[0]) || !(-180.0..=180.0).contains(&v[1]) {
        return Err(format!(
            "latitude {} / longitude {} out of range",
            v[0], v[1]
        ));
    }
    if [v[5], v[6], v[7], v[16], v[17], v[18]]
        .iter()
        .any(|&s| s < 0.0)
    {
        return Err("negative standard deviation".to_owned());
    }
    Ok(GnssEpoch {
        t_us,
        position: Geodetic::from_degrees(v[0], v[1], v[2]),
        vel_ned_mps: Vector3::new(v[13], v[14], -v[15]),
        sd_ned_m: Vector3::new(v[5], v[6], v[7]),
        sd_vel_ned_mps: Vector3::new(v[16], v[17], v[18]),
        q,
        ns,
        age_s: v[11],
        ratio: v[12],
    })
}

fn parse_pos(
    bytes: &[u8],
    path: &Path,
    report: &mut LoadReport,
) -> Result<Vec<GnssEpoch>, DatasetError> {
    let lines = split_lines(bytes);
    report.gnss_lines = lines.len();
    let mut header_seen = false;
    let mut first_reason: Option<String> = None;
    let mut out: Vec<GnssEpoch> = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        let lineno = i + 1;
        let result = std::str::from_utf8(line)
            .map_err(|_| "not valid UTF-8".to_owned())
            .and_then(|text| {
                if let Some(h) = text.strip_prefix('%') {
                    report.gnss_header_lines += 1;
                    if h.contains("GPST") {
                        if !(h.contains("latitude(deg)")
                            && h.contains("height(m)")
                            && h.contains("vn(m/s)"))
                        {
                            return Ok(Err(text.to_owned()));
                        }
                        header_seen = true;
                    }
                    return Ok(Ok(None));
                }
                if text.trim().is_empty() {
                    return Err("empty line".to_owned());
                }
                parse_pos_line(text).map(|e| Ok(Some(e)))
            });
        match result {
            Ok(Err(found)) => {
                return Err(DatasetError::PosColumns {
                    path: path.to_owned(),
                    line: lineno,
                    found,
                })
            }
            Ok(Ok(None)) => {}
            Ok(Ok(Some(e))) => match out.last() {
                Some(prev) if e.t_us <= prev.t_us => {
                    let reason = format!(
                        "time {} µs does not increase (previous {} µs)",
                        e.t_us, prev.t_us
                    );
                    report.gnss_malformed += 1;
                    first_reason.get_or_insert_with(|| format!("line {lineno}: {reason}"));
                    report.skip(POS_FILE, lineno, reason);
                }
                _ => out.push(e),
            },
            Err(reason) => {
                report.gnss_malformed += 1;
                first_reason.get_or_insert_with(|| format!("line {lineno}: {reason}"));
                report.skip(POS_FILE, lineno, reason);
            }
        }
    }
    if !header_seen {
        return Err(DatasetError::PosNoHeader {
            path: path.to_owned(),
        });
    }
    if out.is_empty() {
        return Err(DatasetError::NoGnssEpochs {
            path: path.to_owned(),
            malformed: report.gnss_malformed,
            first_reason: first_reason.unwrap_or_else(|| "no data lines".to_owned()),
        });
    }
    Ok(out)
}

/// The project's outage protocol on this recording (`FORMAT.md`): start at
/// SOW 243 300.749 (the first epoch faster than 3 m/s), initialise position
/// and velocity from RTK, roll from levelling at rest, pitch from the path
/// slope, yaw from the course; withhold GNSS for 15, 30 or 60 s from SOW
/// 243 380, 243 530 and 243 700; report the horizontal error at the end of
/// each window and the RMS over the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OutageProtocol {
    /// Start of the run, µs of week (243 300.749 s).
    pub start_us: u64,
    /// Starts of the three outage windows, µs of week.
    pub outage_starts_us: [u64; 3],
    /// The window lengths the protocol reports on, s.
    pub outage_lengths_s: [f64; 3],
}

impl OutageProtocol {
    /// The protocol of `FORMAT.md`.
    pub const fn drive_0708() -> Self {
        Self {
            start_us: 243_300_749_000,
            outage_starts_us: [243_380_000_000, 243_530_000_000, 243_700_000_000],
            outage_lengths_s: [15.0, 30.0, 60.0],
        }
    }

    /// The three windows `[start, end)` in µs for outages of `len_s` seconds.
    pub fn windows_us(&self, len_s: f64) -> [(u64, u64); 3] {
        let len_us = if len_s.is_finite() && len_s > 0.0 {
            (len_s * 1e6).round() as u64
        } else {
            0
        };
        self.outage_starts_us.map(|s| (s, s + len_us))
    }

    /// True when GNSS at `t_us` is withheld in the variant with `len_s`-second
    /// outages: `start <= t_us < start + len` for one of the windows. The
    /// error "at the end of the window" is taken at `start + len` against
    /// [`Self::rtk_truth_at`], before any GNSS is fused again (no epoch of
    /// this recording falls exactly on a window edge: they are at .249, .499,
    /// .749 and .999 s).
    pub fn withheld(&self, t_us: u64, len_s: f64) -> bool {
        self.windows_us(len_s)
            .iter()
            .any(|&(s, e)| (s..e).contains(&t_us))
    }

    /// RTK truth (antenna position) at `t_us`: [`Drive0708::rtk_truth_at`].
    pub fn rtk_truth_at(&self, data: &Drive0708, t_us: u64) -> Option<Geodetic> {
        data.rtk_truth_at(t_us)
    }

    /// The protocol's initial attitude: [`initial_attitude`] with the rest
    /// period of [`Drive0708::rest_end_us`] and the start epoch [`Self::start_us`].
    pub fn initial_attitude(&self, data: &Drive0708) -> Result<InitialAttitude, AlignError> {
        let rest_end_us = data.rest_end_us().ok_or(AlignError::NoMotion)?;
        initial_attitude(data, rest_end_us, self.start_us)
    }
}

impl Default for OutageProtocol {
    fn default() -> Self {
        Self::drive_0708()
    }
}

/// Why an initial attitude could not be formed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AlignError {
    /// The GNSS speed never exceeds the rest threshold.
    #[error("the GNSS speed never exceeds {REST_SPEED_MPS} m/s: no end of the rest period")]
    NoMotion,
    /// No IMU samples before the end of the rest period.
    #[error("no IMU samples before the end of the rest period at {rest_end_us} µs")]
    NoRestSamples {
        /// End of the rest period, µs.
        rest_end_us: u64,
    },
    /// No GNSS epoch within 125 ms of the start time.
    #[error("no GNSS epoch within 125 ms of the start at {t_us} µs")]
    NoStartEpoch {
        /// Start time, µs.
        t_us: u64,
    },
    /// Too slow at the start epoch for a course.
    #[error("horizontal speed {speed_mps:.3} m/s at {t_us} µs is below 1 m/s: no course")]
    TooSlow {
        /// The start epoch, µs.
        t_us: u64,
        /// Its horizontal speed, m/s.
        speed_mps: f64,
    },
    /// Too few RTK-fixed epochs, or too short a path, before the start for a slope.
    #[error("{epochs} RTK-fixed epochs over {distance_m:.2} m of path in the 2 s before {t_us} µs: need 3 epochs over 2 m for the path slope")]
    NoSlope {
        /// The start epoch, µs.
        t_us: u64,
        /// Fixed epochs in the window.
        epochs: usize,
        /// Along-track distance they cover, m.
        distance_m: f64,
    },
}

/// Length of the window of RTK-fixed heights, ending at the start epoch,
/// that gives the path slope, µs.
pub const SLOPE_WINDOW_US: u64 = 2_000_000;
/// Fewest RTK-fixed epochs, and shortest along-track distance (m), for a path slope.
const SLOPE_MIN_EPOCHS: usize = 3;
const SLOPE_MIN_DISTANCE_M: f64 = 2.0;

/// An initial attitude and how it was formed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InitialAttitude {
    /// Body → NED attitude `quat_from_euler(roll, pitch, yaw)`.
    pub q_nb: QuatNb,
    /// Roll from levelling at rest, rad.
    pub roll_rad: f64,
    /// Pitch from the path slope over the 2 s before the start epoch, rad.
    pub pitch_rad: f64,
    /// Yaw from the course at the start epoch, rad.
    pub yaw_rad: f64,
    /// The rest-period IMU mean used for the roll.
    pub rest: ImuMean,
    /// RTK-fixed epochs that gave the path slope.
    pub slope_epochs: usize,
    /// Time of the GNSS epoch used for the course, µs.
    pub start_epoch_us: u64,
}

/// Initial attitude per the protocol:
///
/// * **roll** from levelling: `atan2(−f_y, −f_z)` of the mean body specific
///   force over the IMU samples before `rest_end_us` (at rest
///   `f_b = C_n^b (0, 0, −g)`, whatever the pitch);
/// * **pitch** from the path slope measured with RTK *heights*: the
///   least-squares slope of height against along-track distance over the
///   RTK-fixed epochs in the [`SLOPE_WINDOW_US`] (2 s) ending at the start
///   epoch (here 9 epochs over 5.2 m of road, 1.81°). Chosen over
///   `atan2(−vd, |v_h|)` of the single epoch (1.67° here) because that is
///   noisy at 3 m/s (σ(vu) ≈ 0.06 m/s → ≈ 1.1°; its values within ±1 s of the
///   start range from −1.3° to +4.0°), and the window ends at the start
///   because the 8 float epochs of the recording follow it
///   (243 300.999–243 302.749 s). Assumes the body x axis follows the path;
///   note that the road crests about 0.3 s after the start (slope +2.5° →
///   −2.5° within 3 s);
/// * **yaw** from the course `atan2(ve, vn)` of the epoch nearest `start_us`
///   (within 125 ms; needs ≥ 1 m/s).
pub fn initial_attitude(
    data: &Drive0708,
    rest_end_us: u64,
    start_us: u64,
) -> Result<InitialAttitude, AlignError> {
    let rest = data
        .imu_mean(0, rest_end_us)
        .ok_or(AlignError::NoRestSamples { rest_end_us })?;
    let f = rest.accel_mps2;
    let roll_rad = (-f.y).atan2(-f.z);

    let epoch = data
        .epoch_near(start_us, 125_000)
        .ok_or(AlignError::NoStartEpoch { t_us: start_us })?;
    let speed_mps = epoch.speed_h_mps();
    if speed_mps < 1.0 {
        return Err(AlignError::TooSlow {
            t_us: epoch.t_us,
            speed_mps,
        });
    }
    let yaw_rad = epoch.course_rad();

    let (pitch_rad, slope_epochs) = path_slope_rad(data, epoch.t_us)?;

    Ok(InitialAttitude {
        q_nb: attitude::quat_from_euler(roll_rad, pitch_rad, yaw_rad),
        roll_rad,
        pitch_rad,
        yaw_rad,
        rest,
        slope_epochs,
        start_epoch_us: epoch.t_us,
    })
}

/// Path slope (rad, positive climbing) from the RTK-fixed epochs in the
/// [`SLOPE_WINDOW_US`] ending at `t_us`: least-squares slope of height on
/// along-track distance (sum of horizontal chords between the epochs).
fn path_slope_rad(data: &Drive0708, t_us: u64) -> Result<(f64, usize), AlignError> {
    let lo = t_us.saturating_sub(SLOPE_WINDOW_US);
    let fixed: Vec<&GnssEpoch> = data
        .gnss
        .iter()
        .filter(|e| (lo..=t_us).contains(&e.t_us) && e.is_fixed())
        .collect();
    let mut pts: Vec<(f64, f64)> = Vec::with_capacity(fixed.len());
    if let Some(first) = fixed.first() {
        let frame = LocalNed::new(first.position);
        let mut s = 0.0;
        let mut prev: Vector3<f64> = Vector3::zeros();
        for e in &fixed {
            let ned = frame.geodetic_to_ned(&e.position);
            s += (ned.x - prev.x).hypot(ned.y - prev.y);
            prev = ned;
            pts.push((s, e.position.h_m));
        }
    }
    let distance_m = pts.last().map_or(0.0, |p| p.0);
    if pts.len() < SLOPE_MIN_EPOCHS || distance_m < SLOPE_MIN_DISTANCE_M {
        return Err(AlignError::NoSlope {
            t_us,
            epochs: pts.len(),
            distance_m,
        });
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let mh = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxh: f64 = pts.iter().map(|(x, h)| (x - mx) * (h - mh)).sum();
    let sxx: f64 = pts.iter().map(|(x, _)| (x - mx).powi(2)).sum();
    Ok((sxh.atan2(sxx), pts.len()))
}

#[cfg(test)]
pub(crate) mod tests {
    //! The real-data tests load `drive_0708` and FAIL (never skip) when it is
    //! missing. Printed numbers (`cargo test -p mavins-onboard dataset -- --nocapture`)
    //! are the ones quoted in the module docs.

    use super::*;

    /// The folder holding the recording: `$MAVINS_DRIVE_0708_DIR`, else
    /// `<repo>/shared/data/drive_0708`, else `<repo>/../shared/data/drive_0708`
    /// (where the project's shared data lives beside the worktrees).
    pub(crate) fn data_dir() -> PathBuf {
        if let Some(p) = std::env::var_os("MAVINS_DRIVE_0708_DIR") {
            return PathBuf::from(p);
        }
        let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
        let candidates = [
            crate_dir.join("../shared/data/drive_0708"),
            crate_dir.join("../../shared/data/drive_0708"),
        ];
        for c in &candidates {
            if c.join(IMU_FILE).is_file() {
                return c.clone();
            }
        }
        panic!(
            "drive_0708 recording not found: looked in {candidates:?} for {IMU_FILE}, {IMU_TAG_FILE} and \
             {POS_FILE} (set MAVINS_DRIVE_0708_DIR to the folder). These tests need the real data and do not skip."
        );
    }

    pub(crate) fn load() -> Drive0708 {
        let dir = data_dir();
        Drive0708::load(&dir).unwrap_or_else(|e| panic!("loading {}: {e}", dir.display()))
    }

    fn sow(t_us: u64) -> f64 {
        t_us as f64 * 1e-6
    }

    /// The literal reading of `FORMAT.md`, `C = Rz(ψ) Ry(θ) Rx(φ)`, kept to show it is wrong.
    fn literal_imu_to_body() -> Matrix3<f64> {
        imu_to_body_dcm().transpose()
    }

    /// ∫ (ω_z − bias) dt over [t0, t1] (rad), IMU times shifted by `shift_us`,
    /// trapezoid with linear interpolation at the ends.
    fn integrate_gyro_z(
        imu: &[ImuSample],
        bias: f64,
        t0_us: u64,
        t1_us: u64,
        shift_us: i64,
    ) -> f64 {
        let t = |s: &ImuSample| s.t_us as f64 + shift_us as f64;
        let (a, b) = (t0_us as f64, t1_us as f64);
        let i0 = imu.partition_point(|s| t(s) < a).saturating_sub(1);
        let mut sum = 0.0;
        for w in imu[i0..].windows(2) {
            let (ta, tb) = (t(&w[0]), t(&w[1]));
            if ta >= b {
                break;
            }
            let (lo, hi) = (ta.max(a), tb.min(b));
            if hi <= lo {
                continue;
            }
            let at = |x: f64| {
                let u = (x - ta) / (tb - ta);
                (w[0].gyro_radps.z - bias) * (1.0 - u) + (w[1].gyro_radps.z - bias) * u
            };
            sum += 0.5 * (at(lo) + at(hi)) * (hi - lo) * 1e-6;
        }
        sum
    }

    /// Non-overlapping 1-s windows (4 epoch intervals, 5 contiguous epochs all
    /// faster than 3 m/s): (start, end, course change rad).
    fn moving_windows(gnss: &[GnssEpoch], lo_us: u64, hi_us: u64) -> Vec<(u64, u64, f64)> {
        let mut out = Vec::new();
        let mut k = 0;
        while k + 4 < gnss.len() {
            let seg = &gnss[k..=k + 4];
            let ok = seg[0].t_us >= lo_us
                && seg[4].t_us <= hi_us
                && seg.iter().all(|e| e.speed_h_mps() > 3.0)
                && seg[4].t_us - seg[0].t_us <= 1_010_000;
            if ok {
                let dc: f64 = seg
                    .windows(2)
                    .map(|w| mavins_core::geodesy::wrap_pi(w[1].course_rad() - w[0].course_rad()))
                    .sum();
                out.push((seg[0].t_us, seg[4].t_us, dc));
            }
            k += 4;
        }
        out
    }

    /// Slope through the origin of y on x, and the RMS residual.
    fn fit_through_origin(xy: &[(f64, f64)]) -> (f64, f64) {
        let sxy: f64 = xy.iter().map(|(x, y)| x * y).sum();
        let sxx: f64 = xy.iter().map(|(x, _)| x * x).sum();
        let s = sxy / sxx;
        let rms =
            (xy.iter().map(|(x, y)| (y - s * x).powi(2)).sum::<f64>() / xy.len() as f64).sqrt();
        (s, rms)
    }

    /// Least-squares line y = a + b x: (b, a, rms residual).
    fn fit_line(xy: &[(f64, f64)]) -> (f64, f64, f64) {
        let n = xy.len() as f64;
        let mx = xy.iter().map(|p| p.0).sum::<f64>() / n;
        let my = xy.iter().map(|p| p.1).sum::<f64>() / n;
        let sxy: f64 = xy.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
        let sxx: f64 = xy.iter().map(|(x, _)| (x - mx).powi(2)).sum();
        let b = sxy / sxx;
        let a = my - b * mx;
        let rms = (xy.iter().map(|(x, y)| (y - a - b * x).powi(2)).sum::<f64>() / n).sqrt();
        (b, a, rms)
    }

    fn rest_bias_z(d: &Drive0708) -> f64 {
        let rest_end = d.rest_end_us().expect("the car moves");
        d.imu_mean(0, rest_end).expect("rest samples").gyro_radps.z
    }

    // ---- time conversions -------------------------------------------------

    #[test]
    fn gpst_conversion_reproduces_the_first_pos_epoch() {
        let sod_us = ((19 * 60 + 34) * 60 + 18) * 1_000_000 + 499_000;
        assert_eq!(
            gpst_calendar_to_sow_us(2025, 7, 8, sod_us, 2374),
            Some(243_258_499_000)
        );
        assert_eq!(
            parse_pos_time("2025/07/08", "19:34:18.499"),
            Ok(243_258_499_000)
        );
        // The tag file's start time.
        assert_eq!(
            gpst_unix_to_sow_us(1_752_003_261, 0.853_999_999_999_999_2, 2374),
            Some(243_261_854_000)
        );
        // Sunday 00:00 starts week 2374; the second before is in week 2373.
        assert_eq!(gpst_calendar_to_sow_us(2025, 7, 6, 0, 2374), Some(0));
        assert_eq!(
            gpst_calendar_to_sow_us(2025, 7, 5, 86_399_000_000, 2374),
            None
        );
        assert_eq!(
            gpst_calendar_to_sow_us(2025, 7, 5, 86_399_000_000, 2373),
            Some(604_799_000_000)
        );
        assert_eq!(gpst_unix_to_sow_us(1_752_003_261, 1.0, 2374), None);
        // A year whose day count would overflow (a corrupt .pos line) is
        // not a date of GPS's era: no overflow, none.
        for year in [i64::MIN, -1, 1979, 2201, 300_000_000_000, i64::MAX] {
            assert_eq!(gpst_calendar_to_sow_us(year, 7, 6, 0, 2374), None, "{year}");
        }
        assert_eq!(gpst_unix_to_sow_us(1_752_003_261, f64::NAN, 2374), None);
        assert!(parse_pos_time("2025/07/08", "19:34:61.0").is_err());
        assert!(parse_pos_time("2374", "243258.499").is_err());
        // Sub-microsecond digits round to the nearest µs.
        assert_eq!(
            parse_pos_time("2025/07/08", "19:34:18.4990006"),
            Ok(243_258_499_001)
        );
    }

    // ---- the real recording -------------------------------------------------

    #[test]
    fn counts_match_format_md() {
        let d = load();
        let r = &d.report;
        let q1 = d.gnss.iter().filter(|e| e.q == PosQuality::Fix).count();
        let q2 = d.gnss.iter().filter(|e| e.q == PosQuality::Float).count();
        println!(
            "imu: {} lines, {} samples, {} partial, {} malformed, {} non-monotonic; tag: {} pairs ({} backwards); \
             gnss: {} lines, {} header, {} epochs (Q1 {q1}, Q2 {q2}), {} malformed",
            r.imu_lines,
            r.imu_samples,
            r.imu_partial_skipped,
            r.imu_malformed,
            r.imu_non_monotonic,
            r.tag_pairs,
            r.tag_non_monotonic,
            r.gnss_lines,
            r.gnss_header_lines,
            r.gnss_epochs,
            r.gnss_malformed
        );
        for s in &r.skipped {
            println!("  skipped {s}");
        }
        assert_eq!(r.imu_lines, 54_860);
        assert_eq!(r.imu_partial_skipped, 2);
        assert_eq!(r.imu_malformed + r.imu_non_monotonic, 0);
        assert_eq!(d.imu.len(), 54_858);
        assert_eq!(r.gnss_malformed, 0);
        assert_eq!(d.gnss.len(), 2_197);
        assert_eq!((q1, q2), (2_189, 8));
        assert_eq!(r.tag_pairs, 37_632);
        assert!(d.imu.iter().all(ImuSample::is_finite));
        assert!(d.imu.windows(2).all(|w| w[1].t_us > w[0].t_us));
    }

    #[test]
    fn time_base_is_gps_seconds_of_week() {
        let d = load();
        assert_eq!(
            d.gnss[0].t_us, 243_258_499_000,
            "first .pos epoch 19:34:18.499 = SOW 243 258.499"
        );
        let c = d.imu_clock;
        let mut dts: Vec<u64> = d.imu.windows(2).map(|w| w[1].t_us - w[0].t_us).collect();
        dts.sort_unstable();
        let median_us = dts[dts.len() / 2];
        let (imu0, imu1) = (d.imu[0].t_us, d.imu[d.imu.len() - 1].t_us);
        let (g0, g1) = (d.gnss[0].t_us, d.gnss[d.gnss.len() - 1].t_us);
        println!(
            "tag start {:.6} end {:.6} (last tick {} ms); t_ms {}..{}; scale {:.3} µs/ms ({:+.1} ppm)",
            sow(c.start_us),
            sow(c.end_us),
            d.time_tag.last_tick_ms(),
            c.first_t_ms,
            c.last_t_ms,
            c.us_per_ms(),
            (c.us_per_ms() / 1000.0 - 1.0) * 1e6
        );
        println!(
            "imu {:.6}..{:.6} s, median dt {median_us} µs, dt range {}..{} µs; gnss {:.3}..{:.3} s",
            sow(imu0),
            sow(imu1),
            dts[0],
            dts[dts.len() - 1],
            sow(g0),
            sow(g1)
        );
        assert_eq!(c.start_us, 243_261_854_000);
        assert_eq!(
            imu0,
            c.start_us - 125_000,
            "first kept sample maps to start − 0.125 s"
        );
        assert!(
            (9_500..=10_500).contains(&median_us),
            "median IMU dt {median_us} µs"
        );
        assert!(imu0 < g1 && g0 < imu1, "IMU and GNSS spans overlap");
        assert!(imu0 < OutageProtocol::drive_0708().start_us && imu1 > 243_760_000_000);
    }

    #[test]
    fn tag_pairs_index_the_csv_with_crlf_line_endings() {
        let d = load();
        let csv = std::fs::read(data_dir().join(IMU_FILE)).expect("csv");
        let lines = split_lines(&csv);
        let last = d.time_tag.pairs[d.time_tag.pairs.len() - 1];
        println!(
            "csv {} bytes, {} lines; last tag pair tick {} ms, file position {}",
            csv.len(),
            lines.len(),
            last.tick_ms,
            last.file_pos
        );
        assert_eq!(
            last.file_pos as usize,
            csv.len() + lines.len(),
            "positions count one \\r per line"
        );
        // End offset of every line in the original CRLF file.
        let mut ends = Vec::with_capacity(lines.len());
        let mut off = 0usize;
        for l in &lines {
            off += l.len() + 2;
            ends.push(off);
        }
        let t_ms: Vec<Option<u64>> = lines
            .iter()
            .map(|l| parse_imu_line(l).ok().map(|r| r.t_ms))
            .collect();
        // Write latency envelope: host tick − IMU time of the last complete line
        // written by then, both from the first kept line. Minimum over the first
        // and last minute.
        let first = d.imu_clock.first_t_ms as f64;
        let mut env = [f64::INFINITY; 2];
        for p in &d.time_tag.pairs {
            let complete = ends.partition_point(|&e| e <= p.file_pos as usize);
            let Some(j) = complete.checked_sub(1) else {
                continue;
            };
            if j == 0 || j + 1 >= lines.len() {
                continue;
            }
            let Some(tm) = t_ms[j] else { continue };
            let lat = f64::from(p.tick_ms) - (tm as f64 - first);
            if p.tick_ms < 60_000 {
                env[0] = env[0].min(lat);
            } else if p.tick_ms > last.tick_ms - 60_000 {
                env[1] = env[1].min(lat);
            }
        }
        let span_ms = (d.imu_clock.last_t_ms - d.imu_clock.first_t_ms) as f64;
        let drift_ppm = (env[1] - env[0]) / span_ms * 1e6;
        println!(
            "min write latency (tick − IMU time since first line): first minute {:.0} ms, last minute {:.0} ms \
             → host vs IMU clock {drift_ppm:+.0} ppm, against the {:+.0} ppm stretch of the FORMAT.md mapping",
            env[0],
            env[1],
            (d.imu_clock.us_per_ms() / 1000.0 - 1.0) * 1e6
        );
        assert!(env[0] > 0.0 && env[1] > 0.0);
        assert!(
            drift_ppm.abs() < 50.0,
            "host and IMU clocks agree to {drift_ppm} ppm"
        );
    }

    #[test]
    fn rest_specific_force_is_level_and_down() {
        let d = load();
        let rest_end = d.rest_end_us().expect("the car moves");
        let m = d.imu_mean(0, rest_end).expect("rest samples");
        let f = m.accel_mps2;
        let w_dps = m.gyro_radps.map(f64::to_degrees);
        let w_imu_dps = (d.imu_to_body.transpose() * m.gyro_radps).map(f64::to_degrees);
        let f_literal = literal_imu_to_body() * d.imu_to_body.transpose() * f;
        let gyro_y_sd_dps = {
            let i1 = d.imu.partition_point(|s| s.t_us < rest_end);
            let mean = m.gyro_radps.y;
            (d.imu[..i1]
                .iter()
                .map(|s| (s.gyro_radps.y - mean).powi(2))
                .sum::<f64>()
                / i1 as f64)
                .sqrt()
                .to_degrees()
        };
        println!(
            "rest {:.3}..{:.3} s, {} samples: f_b = ({:.4}, {:.4}, {:.4}) m/s², |f| = {:.4}; \
             gyro body FRD = ({:.4}, {:.4}, {:.4}) °/s, raw IMU (back,right,up) = ({:.4}, {:.4}, {:.4}) °/s; \
             σ gyro y {gyro_y_sd_dps:.2} °/s; literal C = RzRyRx would give f_b = ({:.3}, {:.3}, {:.3})",
            sow(d.imu[0].t_us),
            sow(rest_end),
            m.samples,
            f.x,
            f.y,
            f.z,
            f.norm(),
            w_dps.x,
            w_dps.y,
            w_dps.z,
            w_imu_dps.x,
            w_imu_dps.y,
            w_imu_dps.z,
            f_literal.x,
            f_literal.y,
            f_literal.z
        );
        assert!((f.norm() - 9.934).abs() < 0.01, "|f| at rest {}", f.norm());
        assert!(
            f.z < 0.0 && f.z.abs() > 0.999 * f.norm(),
            "z down and dominant: {f:?}"
        );
        assert!(f.x.abs() < 0.3 && f.y.abs() < 0.3, "level: {f:?}");
        assert!(
            (w_dps.z + 0.17).abs() < 0.02,
            "FORMAT.md's −0.17 °/s is body z (down): {}",
            w_dps.z
        );
        assert!(
            (w_imu_dps.z - 0.17).abs() < 0.02,
            "raw IMU z (up) reads +0.17 °/s: {}",
            w_imu_dps.z
        );
        assert!(
            f_literal.x < -2.0,
            "the literal C = RzRyRx is 13.6° off in pitch"
        );
    }

    #[test]
    fn body_x_specific_force_matches_gnss_along_track_acceleration() {
        let d = load();
        let to_literal = literal_imu_to_body() * d.imu_to_body.transpose();
        let (mut xy, mut xy_lit) = (Vec::new(), Vec::new());
        for w in d.gnss.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if !(a.is_fixed() && b.is_fixed()) || a.speed_h_mps() < 3.0 || b.speed_h_mps() < 3.0 {
                continue;
            }
            let dt = (b.t_us - a.t_us) as f64 * 1e-6;
            if dt > 0.3 {
                continue;
            }
            let g = mavins_core::geodesy::normal_gravity_mps2(a.position.lat_rad, a.position.h_m);
            let slope = |e: &GnssEpoch| -e.vel_ned_mps.z / e.vel_ned_mps.norm();
            let along = (b.vel_ned_mps.norm() - a.vel_ned_mps.norm()) / dt
                + g * 0.5 * (slope(a) + slope(b));
            let Some(m) = d.imu_mean(a.t_us, b.t_us) else {
                continue;
            };
            xy.push((along, m.accel_mps2.x));
            xy_lit.push((along, (to_literal * m.accel_mps2).x));
        }
        let (b, a, rms) = fit_line(&xy);
        let (bl, al, rmsl) = fit_line(&xy_lit);
        println!(
            "{} epoch pairs > 3 m/s: f_x = {a:+.3} + {b:.3}·(dv/dt + g·slope) m/s², rms {rms:.3}; \
             literal C = RzRyRx: {al:+.3} + {bl:.3}·(…), rms {rmsl:.3}",
            xy.len()
        );
        assert!(xy.len() > 1_500);
        assert!(
            (b - 1.0).abs() < 0.1 && a.abs() < 0.2,
            "slope {b}, offset {a}"
        );
        assert!(
            al < -1.5,
            "the literal reading leaves a gravity offset: {al}"
        );
    }

    #[test]
    fn yaw_rate_matches_course_rate() {
        let d = load();
        let bias = rest_bias_z(&d);
        let win = moving_windows(&d.gnss, 0, u64::MAX);
        let xy: Vec<(f64, f64)> = win
            .iter()
            .map(|&(t0, t1, dc)| (integrate_gyro_z(&d.imu, bias, t0, t1, 0), dc))
            .collect();
        let (s, rms) = fit_through_origin(&xy);
        let turns: Vec<(f64, f64)> = xy
            .iter()
            .copied()
            .filter(|p| p.1.abs() > 5f64.to_radians())
            .collect();
        let (s_turn, rms_turn) = fit_through_origin(&turns);
        let total_turn: f64 = xy.iter().map(|p| p.1.abs()).sum::<f64>().to_degrees();
        println!(
            "{} 1-s windows > 3 m/s (Σ|Δcourse| {total_turn:.0}°): Δcourse = {s:.4}·∫(ω_z − b_z) dt with b_z = {:.4} °/s, \
             rms {:.3}°; {} turn windows (|Δcourse| > 5°): slope {s_turn:.4}, rms {:.3}°",
            xy.len(),
            bias.to_degrees(),
            rms.to_degrees(),
            turns.len(),
            rms_turn.to_degrees()
        );
        assert!(xy.len() > 300 && turns.len() > 50);
        assert!((s - 1.0).abs() < 0.05, "yaw-rate slope {s}");
        assert!((s_turn - 1.0).abs() < 0.05, "turn slope {s_turn}");
    }

    /// Diagnostic of the IMU time base: the shift of the IMU times that best
    /// aligns the body yaw rate with the course rate, over the whole run and
    /// each half. The FORMAT.md mapping with −0.125 s is kept; this records
    /// how well it does.
    #[test]
    fn imu_time_offset_diagnostic() {
        let d = load();
        let bias = rest_bias_z(&d);
        let mid = 243_530_000_000;
        let best = |lo: u64, hi: u64| -> (i64, f64, f64) {
            let win = moving_windows(&d.gnss, lo, hi);
            let mut best = (0, f64::INFINITY, 0.0);
            for k in -40..=40 {
                let shift = k * 10_000;
                let xy: Vec<(f64, f64)> = win
                    .iter()
                    .map(|&(t0, t1, dc)| (integrate_gyro_z(&d.imu, bias, t0, t1, shift), dc))
                    .collect();
                let (s, rms) = fit_through_origin(&xy);
                if rms < best.1 {
                    best = (shift, rms, s);
                }
            }
            best
        };
        let all = best(0, u64::MAX);
        let first = best(0, mid);
        let second = best(mid, u64::MAX);
        for (name, b) in [
            ("whole run", all),
            ("before 243530", first),
            ("after 243530", second),
        ] {
            println!(
                "{name}: best extra IMU time shift {:+.2} s (rms {:.3}°, slope {:.4})",
                b.0 as f64 * 1e-6,
                b.1.to_degrees(),
                b.2
            );
        }
        assert!(all.0.abs() <= 150_000, "best shift {} µs", all.0);
    }

    #[test]
    fn gnss_epochs_convert_to_gps_samples() {
        let d = load();
        let e = &d.gnss[0];
        let g = e.to_gps_sample();
        println!("first epoch {e:?}\n  → {g:?}");
        assert_eq!(g.t_us, 243_258_499_000);
        assert_eq!(g.fix_type, GpsFixType::RtkFixed);
        assert_eq!(g.num_sats, 21);
        assert!((g.position.lat_rad.to_degrees() - 40.096_626_8).abs() < 1e-9);
        assert!((g.position.lon_rad.to_degrees() + 105.147_448_3).abs() < 1e-9);
        assert!((g.position.h_m - 1601.474).abs() < 1e-9);
        assert!(
            (g.vel_ned_mps - Vector3::new(0.010, -0.002, -0.009)).norm() < 1e-12,
            "vu → −vd"
        );
        assert!((g.h_acc_m - 0.009_899_5).abs() < 1e-12 && (g.v_acc_m - 0.01).abs() < 1e-12);
        assert!((g.s_acc_mps - 0.058_689_9).abs() < 1e-12);
        assert!(g.is_finite());
        let float: Vec<f64> = d
            .gnss
            .iter()
            .filter(|e| !e.is_fixed())
            .map(|e| sow(e.t_us))
            .collect();
        println!("float epochs at {float:?}");
        let f = d
            .gnss
            .iter()
            .find(|e| e.q == PosQuality::Float)
            .expect("a float epoch");
        assert_eq!(f.to_gps_sample().fix_type, GpsFixType::RtkFloat);
        assert_eq!(PosQuality::Single.fix_type(), GpsFixType::Fix3d);
        assert_eq!(PosQuality::from_code(8), None);
    }

    #[test]
    fn noise_figures_are_in_si() {
        let n = DatasetNoise::drive_0708();
        println!("{n:?}");
        assert!((n.gyro_white_radps_per_rthz - 6.632_251e-5).abs() < 1e-10);
        assert!((n.accel_white_mps2_per_rthz - 6.864_655e-4).abs() < 1e-9);
        assert!((n.accel_bias_rw_mps3_per_rthz - 6.864_655e-5).abs() < 1e-10);
        assert!((n.gyro_bias_rw_radps2_per_rthz - 6.632_251e-7).abs() < 1e-12);
        assert_eq!(load().noise, n);
    }

    #[test]
    fn outage_protocol() {
        let d = load();
        let p = OutageProtocol::default();
        assert_eq!(p.start_us, 243_300_749_000);
        let start = d.epoch_near(p.start_us, 0).expect("start epoch");
        let first_fast = d
            .gnss
            .iter()
            .find(|e| e.speed_h_mps() > 3.0)
            .expect("moves");
        assert_eq!(
            first_fast.t_us, p.start_us,
            "start = first epoch faster than 3 m/s"
        );
        println!("start epoch speed {:.3} m/s", start.speed_h_mps());
        assert_eq!(p.windows_us(60.0)[2], (243_700_000_000, 243_760_000_000));
        assert!(p.withheld(243_380_000_000, 15.0));
        assert!(p.withheld(243_394_999_999, 15.0));
        assert!(!p.withheld(243_395_000_000, 15.0));
        assert!(!p.withheld(243_379_999_999, 60.0));
        assert!(p.withheld(243_559_000_000, 30.0) && !p.withheld(243_560_000_000, 30.0));
        assert!(!p.withheld(243_500_000_000, f64::NAN));
        for len in p.outage_lengths_s {
            let windows = p.windows_us(len);
            let withheld = d.gnss.iter().filter(|e| p.withheld(e.t_us, len)).count();
            let ends: Vec<bool> = windows
                .iter()
                .map(|w| p.rtk_truth_at(&d, w.1).is_some())
                .collect();
            println!("{len} s: {withheld} epochs withheld; RTK truth at the window ends: {ends:?}");
            assert_eq!(withheld, 3 * (len as usize) * 4);
            assert!(ends.iter().all(|&b| b));
        }
        // Truth at an epoch is the epoch; between epochs it interpolates.
        let (a, b) = (&d.gnss[100], &d.gnss[101]);
        assert_eq!(p.rtk_truth_at(&d, a.t_us), Some(a.position));
        let mid = p
            .rtk_truth_at(&d, (a.t_us + b.t_us) / 2)
            .expect("fixed pair");
        assert!((mid.h_m - 0.5 * (a.position.h_m + b.position.h_m)).abs() < 1e-9);
        assert!((mid.lat_rad - 0.5 * (a.position.lat_rad + b.position.lat_rad)).abs() < 1e-15);
        // Not across a float epoch, not outside the span.
        let k = d
            .gnss
            .iter()
            .position(|e| !e.is_fixed())
            .expect("float epoch");
        assert_eq!(p.rtk_truth_at(&d, d.gnss[k].t_us), None);
        assert_eq!(p.rtk_truth_at(&d, d.gnss[k].t_us - 1), None);
        assert_eq!(p.rtk_truth_at(&d, d.gnss[k].t_us + 1), None);
        assert_eq!(p.rtk_truth_at(&d, d.gnss[0].t_us - 1), None);
        assert_eq!(p.rtk_truth_at(&d, d.gnss[d.gnss.len() - 1].t_us + 1), None);
    }

    #[test]
    fn initial_attitude_per_protocol() {
        let d = load();
        let p = OutageProtocol::default();
        let a = p.initial_attitude(&d).expect("attitude");
        let e0 = d.epoch_near(p.start_us, 0).expect("start epoch");
        let vel_pitch = (-e0.vel_ned_mps.z).atan2(e0.speed_h_mps());
        // What the accelerometer says: sin θ ≈ (f_x − dv/dt) / g over ±1 s.
        let (ea, eb) = (
            d.epoch_near(p.start_us - 1_000_000, 0).expect("epoch"),
            d.epoch_near(p.start_us + 1_000_000, 0).expect("epoch"),
        );
        let dv =
            (eb.vel_ned_mps.norm() - ea.vel_ned_mps.norm()) / ((eb.t_us - ea.t_us) as f64 * 1e-6);
        let fx = d.imu_mean(ea.t_us, eb.t_us).expect("imu").accel_mps2.x;
        let g = mavins_core::geodesy::normal_gravity_mps2(e0.position.lat_rad, e0.position.h_m);
        let accel_pitch = ((fx - dv) / g).asin();
        println!(
            "initial attitude: roll {:.3}° (rest, {} samples), pitch {:.3}° (RTK heights, {} fixed epochs in the 2 s \
             before the start; single-epoch velocity would give {:.3}°, the accelerometer (f_x − dv/dt)/g over ±1 s \
             {:.3}°), yaw {:.3}° (course at {:.3} s); q_nb (w, x, y, z) = ({:.6}, {:.6}, {:.6}, {:.6})",
            a.roll_rad.to_degrees(),
            a.rest.samples,
            a.pitch_rad.to_degrees(),
            a.slope_epochs,
            vel_pitch.to_degrees(),
            accel_pitch.to_degrees(),
            a.yaw_rad.to_degrees(),
            sow(a.start_epoch_us),
            a.q_nb.w,
            a.q_nb.i,
            a.q_nb.j,
            a.q_nb.k
        );
        assert_eq!(a.start_epoch_us, p.start_us);
        assert!((a.roll_rad.to_degrees() + 1.17).abs() < 0.3);
        assert!((a.pitch_rad.to_degrees() - 1.81).abs() < 0.05);
        assert_eq!(a.slope_epochs, 9);
        assert!((a.yaw_rad.to_degrees() + 18.08).abs() < 0.05);
        let (r, pi, y) = attitude::euler_from_quat(&a.q_nb);
        assert!(
            (r - a.roll_rad).abs() < 1e-12
                && (pi - a.pitch_rad).abs() < 1e-12
                && (y - a.yaw_rad).abs() < 1e-12
        );
        assert_eq!(
            initial_attitude(&d, 0, p.start_us),
            Err(AlignError::NoRestSamples { rest_end_us: 0 })
        );
        assert!(matches!(
            initial_attitude(&d, p.start_us, d.gnss[0].t_us),
            Err(AlignError::TooSlow { .. })
        ));
        // 1 s into the float stretch only 4 fixed epochs, 2 s into it only one.
        assert!(matches!(
            initial_attitude(&d, 243_290_000_000, 243_302_749_000),
            Err(AlignError::NoSlope { epochs: 1, .. })
        ));
    }

    // ---- bad input ------------------------------------------------------------

    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let p =
                std::env::temp_dir().join(format!("mavins-dataset-{}-{name}", std::process::id()));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir_all(&p).expect("temp dir");
            Self(p)
        }
        fn write(&self, file: &str, bytes: &[u8]) {
            std::fs::write(self.0.join(file), bytes).expect("write");
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn tag_bytes(text: &[u8], pairs: &[(u32, u32)]) -> Vec<u8> {
        let mut b = vec![0u8; TAG_TEXT_LEN];
        b[..text.len()].copy_from_slice(text);
        b.extend_from_slice(&1_132_621_244u32.to_le_bytes());
        b.extend_from_slice(&1_752_003_261u32.to_le_bytes());
        b.extend_from_slice(&0.854f64.to_le_bytes());
        for (t, p) in pairs {
            b.extend_from_slice(&t.to_le_bytes());
            b.extend_from_slice(&p.to_le_bytes());
        }
        b
    }

    const POS_HEADER: &str = "%  GPST            latitude(deg) longitude(deg) height(m) Q         ns        sdn(m)    sde(m)    sdu(m)    sdne(m)   sdeu(m)   sdun(m)  age(s)     ratio     vn(m/s)   ve(m/s)    vu(m/s)    sdvn      sdve     sdvu       sdvne    sdveu      sdvun\n";

    fn pos_line(time: &str, q: u8) -> String {
        format!(
            "2025/07/08 {time} 40.0966268 -105.1474483 1601.4740000 {q}.0000000 21.0000000 0.0098995 0.0098995 \
             0.0100000 0.0000000 0.0000000 0.0000000 0.0000000 0.0000000 0.0100000 -0.0020000 0.0090000 0.0586899 \
             0.0586899 0.0586899 0.0000000 0.0000000 0.0000000\n"
        )
    }

    fn good_dir(name: &str) -> TempDir {
        let t = TempDir::new(name);
        t.write(
            IMU_TAG_FILE,
            &tag_bytes(
                b"TIMETAG RTKLIB demo5",
                &[(131, 37), (40, 100), (1_000, 400)],
            ),
        );
        t.write(
            IMU_FILE,
            b"9,0.027,1.013,-0.671,3.082,0.198,261906\n\
              0.116,0.031,0.985,-0.359,0.946,0.168,261916\n\
              0.114,0.032,1.009,0.999,-3.815,0.191,261926\n\
              0.114,0.032,1.0x9,0.999,-3.815,0.191,261936\n\
              0.114,0.032\n\
              \n\
              0.114,0.032,1.009,0.999,-3.815,NaN,261946\n\
              0.114,0.032,1.009,0.999,-3.815,0.191,261926.5\n\
              \xff\xfe,0.032,1.009,0.999,-3.815,0.191,261950\n\
              0.114,0.032,1.009,0.999,-3.815,0.191,261926\n\
              0.113,0.030,1.010,0.100,-0.200,0.150,262916\n\
              0.108,0.022,1.0",
        );
        let mut pos = String::from("% program   : RTKPOST ver.demo5\n");
        pos.push_str(POS_HEADER);
        pos.push_str(&pos_line("19:34:18.499", 1));
        pos.push_str("2025/07/08 19:34:18.749 40.0966268 -105.1474483 garbage\n");
        pos.push_str(&pos_line("19:34:18.749", 2).replace("40.0966268", "40.09x"));
        pos.push_str(&pos_line("19:34:18.999", 9));
        pos.push_str(&pos_line("19:34:18.499", 1));
        pos.push_str(&pos_line("19:34:19.249", 2));
        t.write(POS_FILE, pos.as_bytes());
        t
    }

    #[test]
    fn garbled_and_truncated_lines_are_skipped_and_counted() {
        let t = good_dir("garbled");
        let d = Drive0708::load(&t.0).expect("loads despite bad lines");
        let r = &d.report;
        for s in &r.skipped {
            println!("  {s}");
        }
        assert_eq!(r.imu_lines, 12);
        assert_eq!(r.imu_partial_skipped, 2);
        assert_eq!(
            r.imu_malformed, 6,
            "bad number, short line, empty, NaN, fractional t_ms, bad UTF-8"
        );
        assert_eq!(r.imu_non_monotonic, 1);
        assert_eq!(d.imu.len(), 3);
        assert_eq!(r.skipped.len(), 9 + 4, "9 IMU lines and 4 solution lines");
        assert!(
            r.skipped[1]
                .to_string()
                .starts_with("imu_1934.csv:4: field 3 (az)"),
            "{}",
            r.skipped[1]
        );
        assert!(r
            .skipped
            .iter()
            .any(|s| s.line == 10 && s.reason.contains("does not increase")));
        assert_eq!(r.tag_non_monotonic, 1);
        // t_ms 261916..262916 spans the last tick of 1 s: 1 ms of IMU clock = 1 ms of GPST.
        assert_eq!(d.imu[0].t_us, 243_261_854_000 - 125_000);
        assert_eq!(d.imu[2].t_us, 243_262_854_000 - 125_000);
        assert_eq!(r.gnss_header_lines, 2);
        assert_eq!(
            r.gnss_malformed, 4,
            "short line, bad latitude, Q = 9, time going back"
        );
        assert_eq!(d.gnss.len(), 2);
        assert!(r
            .skipped
            .iter()
            .any(|s| s.file == POS_FILE && s.line == 6 && s.reason.contains("Q 9")));
    }

    #[test]
    fn wrong_tag_is_an_error_naming_the_file() {
        let t = good_dir("badtag");
        t.write(IMU_TAG_FILE, &tag_bytes(b"TIMETAG FOO demo5", &[(10, 10)]));
        let e = Drive0708::load(&t.0).expect_err("wrong header");
        println!("{e}");
        assert!(matches!(e, DatasetError::TagHeader { .. }));
        assert!(
            e.to_string().contains(IMU_TAG_FILE) && e.to_string().contains("TIMETAG FOO demo5")
        );

        t.write(
            IMU_TAG_FILE,
            &tag_bytes(b"TIMETAG RTKLIB demo5", &[(10, 10)])[..50],
        );
        let e = Drive0708::load(&t.0).expect_err("short");
        println!("{e}");
        assert!(matches!(e, DatasetError::TagTooShort { len: 50, .. }));

        let mut b = tag_bytes(b"TIMETAG RTKLIB demo5", &[(10, 10), (20, 20)]);
        b.truncate(b.len() - 3);
        t.write(IMU_TAG_FILE, &b);
        let e = Drive0708::load(&t.0).expect_err("truncated");
        println!("{e}");
        assert!(matches!(
            e,
            DatasetError::TagTruncated {
                trailing: 5,
                offset: 84,
                ..
            }
        ));

        t.write(IMU_TAG_FILE, &tag_bytes(b"TIMETAG RTKLIB demo5", &[]));
        assert!(matches!(
            Drive0708::load(&t.0),
            Err(DatasetError::TagNoPairs { .. })
        ));

        let mut b = tag_bytes(b"TIMETAG RTKLIB demo5", &[(10, 10)]);
        b[64..68].copy_from_slice(&1_700_000_000u32.to_le_bytes());
        t.write(IMU_TAG_FILE, &b);
        let e = Drive0708::load(&t.0).expect_err("other week");
        println!("{e}");
        assert!(matches!(e, DatasetError::TagTime { .. }));
    }

    #[test]
    fn missing_or_empty_files_are_errors_naming_them() {
        let t = TempDir::new("missing");
        let e = Drive0708::load(&t.0).expect_err("empty dir");
        println!("{e}");
        assert!(matches!(e, DatasetError::Io { .. }) && e.to_string().contains(IMU_TAG_FILE));

        let t = good_dir("missing-pos");
        std::fs::remove_file(t.0.join(POS_FILE)).expect("rm");
        let e = Drive0708::load(&t.0).expect_err("no pos");
        println!("{e}");
        assert!(e.to_string().contains(POS_FILE));

        t.write(IMU_FILE, b"1,2,3,4,5,6,7\n1,2,3,4,5,6,8\n1,2,3,4,5,6,9\n");
        let e = Drive0708::load(&t.0).expect_err("one valid IMU line");
        println!("{e}");
        assert!(matches!(e, DatasetError::TooFewImuSamples { found: 1, .. }));

        let t = good_dir("pos-columns");
        t.write(
            POS_FILE,
            POS_HEADER.replace("latitude(deg)", "x-ecef(m)").as_bytes(),
        );
        let e = Drive0708::load(&t.0).expect_err("ecef pos");
        println!("{e}");
        assert!(matches!(e, DatasetError::PosColumns { line: 1, .. }));
        t.write(POS_FILE, pos_line("19:34:18.499", 1).as_bytes());
        assert!(matches!(
            Drive0708::load(&t.0),
            Err(DatasetError::PosNoHeader { .. })
        ));
        t.write(
            POS_FILE,
            format!("{POS_HEADER}2374 243258.499 1 2 3\n").as_bytes(),
        );
        let e = Drive0708::load(&t.0).expect_err("no epochs");
        println!("{e}");
        assert!(matches!(e, DatasetError::NoGnssEpochs { malformed: 1, .. }));
    }

    /// Arbitrary bytes in any file give an error or a report, never a panic.
    #[test]
    fn random_bytes_never_panic() {
        let t = good_dir("random");
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let real_tag = tag_bytes(b"TIMETAG RTKLIB demo5", &[(131, 37), (1_000, 400)]);
        for round in 0..300 {
            let len = (next() % 400) as usize;
            let alphabet = b"0123456789.,-+eE \n\r%/:NaIf\xff";
            let bytes: Vec<u8> = (0..len)
                .map(|_| alphabet[(next() % alphabet.len() as u64) as usize])
                .collect();
            match round % 3 {
                0 => t.write(IMU_FILE, &bytes),
                1 => {
                    let mut b = real_tag.clone();
                    b.extend_from_slice(&bytes);
                    t.write(IMU_TAG_FILE, if next() % 2 == 0 { &b } else { &bytes });
                }
                _ => t.write(POS_FILE, &[POS_HEADER.as_bytes(), &bytes].concat()),
            }
            let _ = Drive0708::load(&t.0);
        }
    }
}
