//! The calibration file: what a calibration flight taught the estimator
//! about the IMU (biases, scale factors, misalignments of both triads, with
//! their 1σ) and the GPS latencies, as versioned TOML that `run` loads at
//! start (`[calibration] file = …` or `--calibration FILE`).
//!
//! Written by `mavins-onboard calibrate-flight FILE.mcap --out cal.toml`
//! ([`from_estimator`] after rerunning the estimator over the recording of
//! the flight). Loaded values seed the estimator's compensation
//! (`Estimator::with_calibration`) and its priors shrink to the file's 1σ
//! (never below a floor: a file is a measurement, not the truth). The
//! loaded values travel inside the configuration (`[calibration.values]`),
//! so a recording carries them and `replay` stays exact.
//!
//! Units: gyro rad/s, accelerometer m/s², scale factors dimensionless
//! (0.01 = reads 1 % high), misalignment rad (`measured = (I + M) true`,
//! zero diagonal), latencies s. Body axes FRD of the IMU.

use std::path::{Path, PathBuf};

use mavins_core::estimator::layout::Block;
use mavins_core::estimator::{Estimator, EstimatorConfig};
use mavins_core::imu_error::TriadCalibration;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The file format this program writes and reads.
pub const CALIBRATION_FORMAT_VERSION: u32 = 1;

/// Largest accepted scale factor and misalignment in a file (larger is a
/// failed calibration, not a sensor).
const MAX_SCALE: f64 = 0.1;
/// Largest accepted misalignment, rad (≈ 6°).
const MAX_MISALIGNMENT_RAD: f64 = 0.1;
/// Floors of the priors taken from a file: scale, misalignment (rad),
/// latency (s).
const PRIOR_FLOORS: (f64, f64, f64) = (2e-4, 2e-4, 0.002);

/// Why a calibration file was not used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// Cannot read or write it.
    #[error("calibration file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML of this format.
    #[error("calibration file {path} does not parse: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// Another format version.
    #[error("calibration file {path} has format_version {found}; this mavins-onboard reads {CALIBRATION_FORMAT_VERSION} (run calibrate-flight again)")]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
    /// A value out of range or not finite.
    #[error("calibration file {path}: {field} = {value} is not plausible ({why})")]
    Implausible {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// The value.
        value: f64,
        /// The bound.
        why: &'static str,
    },
}

/// One triad's calibration with its 1σ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriadValues {
    /// Bias per sensor axis (rad/s or m/s²).
    pub bias: [f64; 3],
    /// Scale-factor error per axis.
    pub scale_factor: [f64; 3],
    /// Misalignment rows, rad (zero diagonal).
    pub misalignment: [[f64; 3]; 3],
    /// 1σ of `bias`.
    pub bias_sigma: [f64; 3],
    /// 1σ of `scale_factor`.
    pub scale_factor_sigma: [f64; 3],
    /// 1σ of `misalignment`'s off-diagonal terms (diagonal 0).
    pub misalignment_sigma: [[f64; 3]; 3],
}

impl TriadValues {
    /// As the core's calibration (temperature coefficients zero).
    pub fn triad(&self) -> TriadCalibration {
        TriadCalibration {
            bias: Vector3::from(self.bias),
            scale_factor: Vector3::from(self.scale_factor),
            misalignment: Matrix3::from_fn(|r, c| self.misalignment[r][c]),
            ..TriadCalibration::default()
        }
    }

    fn largest_sigmas(&self) -> (f64, f64) {
        let s = self.scale_factor_sigma.iter().copied().fold(0.0, f64::max);
        let m = self
            .misalignment_sigma
            .iter()
            .flatten()
            .copied()
            .fold(0.0, f64::max);
        (s, m)
    }

    fn check(&self, path: &Path, name: &str) -> Result<(), CalibrationError> {
        let bad = |field: String, value: f64, why: &'static str| CalibrationError::Implausible {
            path: path.to_path_buf(),
            field,
            value,
            why,
        };
        let all = self
            .bias
            .iter()
            .chain(&self.scale_factor)
            .chain(self.misalignment.iter().flatten())
            .chain(&self.bias_sigma)
            .chain(&self.scale_factor_sigma)
            .chain(self.misalignment_sigma.iter().flatten());
        for &v in all {
            if !v.is_finite() {
                return Err(bad(format!("{name}.*"), v, "not a finite number"));
            }
        }
        for (i, &s) in self.scale_factor.iter().enumerate() {
            if s.abs() > MAX_SCALE {
                return Err(bad(format!("{name}.scale_factor[{i}]"), s, "|scale| ≤ 0.1"));
            }
        }
        for (r, row) in self.misalignment.iter().enumerate() {
            for (c, &m) in row.iter().enumerate() {
                if m.abs() > MAX_MISALIGNMENT_RAD {
                    return Err(bad(
                        format!("{name}.misalignment[{r}][{c}]"),
                        m,
                        "|misalignment| ≤ 0.1 rad",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// [`CALIBRATION_FORMAT_VERSION`].
    pub format_version: u32,
    /// The documented calibration sequence flown
    /// (`mavins_core::maneuver::CALIBRATION_SEQUENCE_VERSION`), 0 when the
    /// recording was some other flight.
    pub sequence_version: u32,
    /// When it was written, s since the Unix epoch.
    pub created_unix_s: u64,
    /// The recording it came from.
    pub source: String,
    /// Vehicle kind of the flight.
    pub vehicle: String,
    /// Seconds the estimator navigated in the recording.
    pub navigated_s: f64,
    /// Gyro, rad/s.
    pub gyro: TriadValues,
    /// Accelerometer, m/s².
    pub accel: TriadValues,
    /// GPS position latency and its 1σ, s.
    pub gps_pos_latency_s: [f64; 2],
    /// GPS velocity latency and its 1σ, s.
    pub gps_vel_latency_s: [f64; 2],
    /// States the flight taught (1σ below half its prior).
    pub learnt: Vec<String>,
    /// States it did not (left near their prior: fly more, or keep the
    /// prior).
    pub not_learnt: Vec<String>,
}

impl Calibration {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let c: Self = toml::from_str(&text).map_err(|e| CalibrationError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        c.check(path)?;
        Ok(c)
    }

    /// Version and range checks.
    pub fn check(&self, path: &Path) -> Result<(), CalibrationError> {
        if self.format_version != CALIBRATION_FORMAT_VERSION {
            return Err(CalibrationError::Version {
                path: path.to_path_buf(),
                found: self.format_version,
            });
        }
        self.gyro.check(path, "gyro")?;
        self.accel.check(path, "accel")?;
        for (name, [v, s]) in [
            ("gps_pos_latency_s", self.gps_pos_latency_s),
            ("gps_vel_latency_s", self.gps_vel_latency_s),
        ] {
            if !(v.is_finite() && s.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(CalibrationError::Implausible {
                    path: path.to_path_buf(),
                    field: name.into(),
                    value: v,
                    why: "a latency in [0, 1] s with a finite 1σ",
                });
            }
        }
        Ok(())
    }

    /// Writes it as TOML (to a temporary file renamed into place, so a
    /// crash never leaves half a file), with a header comment.
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        let io = |source| CalibrationError::Io {
            path: path.to_path_buf(),
            source,
        };
        let body = toml::to_string(self).map_err(|e| CalibrationError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let text = format!(
            "# mavins IMU / GPS-latency calibration (mavins-onboard calibrate-flight).\n\
             # Load with `[calibration] file = \"{}\"` or `run --calibration FILE`.\n\
             # Units: rad/s, m/s², rad, s; scale factors dimensionless.\n{body}",
            path.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        );
        let tmp = path.with_extension("toml.tmp");
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// The estimator configuration for starting from this calibration:
    /// priors of scale, misalignment and latency shrunk to the file's
    /// largest 1σ per group (not below a floor), latencies from the file.
    pub fn estimator_config(&self, base: EstimatorConfig) -> EstimatorConfig {
        let mut c = base;
        let (fs, fm, fl) = PRIOR_FLOORS;
        let (gs, gm) = self.gyro.largest_sigmas();
        let (as_, am) = self.accel.largest_sigmas();
        c.initial.scale = gs.max(fs).min(c.initial.scale);
        c.initial.misalignment_rad = gm.max(fm).min(c.initial.misalignment_rad);
        c.initial.accel_scale = Some(
            as_.max(fs)
                .min(c.initial.accel_scale.unwrap_or(f64::INFINITY)),
        );
        c.initial.accel_misalignment_rad = Some(
            am.max(fm)
                .min(c.initial.accel_misalignment_rad.unwrap_or(f64::INFINITY)),
        );
        c.gps.pos_latency_s = self.gps_pos_latency_s[0];
        c.gps.vel_latency_s = self.gps_vel_latency_s[0];
        c.initial.latency_s = self.gps_pos_latency_s[1]
            .max(self.gps_vel_latency_s[1])
            .max(fl)
            .min(c.initial.latency_s);
        c
    }

    /// An estimator starting from this calibration.
    pub fn estimator(&self, base: EstimatorConfig) -> Estimator {
        Estimator::with_calibration(
            self.estimator_config(base),
            self.gyro.triad(),
            self.accel.triad(),
        )
    }
}

/// What the file says besides the estimator's numbers.
#[derive(Debug, Clone)]
pub struct Provenance {
    /// The recording.
    pub source: String,
    /// Vehicle kind name.
    pub vehicle: String,
    /// The documented sequence's version, or 0.
    pub sequence_version: u32,
    /// Seconds navigated.
    pub navigated_s: f64,
    /// Now, s since the Unix epoch.
    pub created_unix_s: u64,
}

/// The calibration an estimator holds now: its compensation plus the
/// filter's mean (absorbed as a feedback would), with 1σ from its
/// covariance; `learnt` lists the states whose 1σ fell below half of
/// the prior `initial` gave them. `None` before it navigates.
pub fn from_estimator(est: &Estimator, p: Provenance) -> Option<Calibration> {
    let cov = est.covariance()?;
    let layout = est.layout();
    let mut corr = est.corrector().clone();
    if let Some(x) = est.error_mean() {
        corr.absorb(layout, x);
    }
    let sigma = |i: usize| cov[(i, i)].max(0.0).sqrt();
    let block3 = |b: Block| -> [f64; 3] {
        layout
            .offset(b)
            .map_or([0.0; 3], |o| [sigma(o), sigma(o + 1), sigma(o + 2)])
    };
    // The misalignment block's order (m01, m02, m10, m12, m20, m21).
    const M: [(usize, usize); 6] = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)];
    let mis_sigma = |b: Block| -> [[f64; 3]; 3] {
        let mut m = [[0.0; 3]; 3];
        if let Some(o) = layout.offset(b) {
            for (k, &(r, c)) in M.iter().enumerate() {
                m[r][c] = sigma(o + k);
            }
        }
        m
    };
    let triad = |t: &TriadCalibration, bias: Block, scale: Block, mis: Block| TriadValues {
        bias: t.bias.into(),
        scale_factor: t.scale_factor.into(),
        misalignment: std::array::from_fn(|r| std::array::from_fn(|c| t.misalignment[(r, c)])),
        bias_sigma: block3(bias),
        scale_factor_sigma: block3(scale),
        misalignment_sigma: mis_sigma(mis),
    };
    let gyro = triad(
        corr.gyro(),
        Block::GyroBias,
        Block::GyroScale,
        Block::GyroMisalignment,
    );
    let accel = triad(
        corr.accel(),
        Block::AccelBias,
        Block::AccelScale,
        Block::AccelMisalignment,
    );
    let h = est.health();
    let one = |b: Block| layout.offset(b).map_or(0.0, sigma);
    // Learnt: 1σ below half the prior.
    let cfg = est.config();
    let i = &cfg.initial;
    let prior = |b: Block| -> f64 {
        match b {
            Block::GyroBias => i.gyro_bias_radps,
            Block::AccelBias => i.accel_bias_mps2,
            Block::GyroScale => i.scale,
            Block::AccelScale => i.accel_scale_sigma(),
            Block::GyroMisalignment => i.misalignment_rad,
            Block::AccelMisalignment => i.accel_misalignment_sigma_rad(),
            Block::GpsPosLatency | Block::GpsVelLatency => i.latency_s,
            _ => f64::NAN,
        }
    };
    let (mut learnt, mut not_learnt) = (Vec::new(), Vec::new());
    for b in [
        Block::GyroBias,
        Block::AccelBias,
        Block::GyroScale,
        Block::AccelScale,
        Block::GyroMisalignment,
        Block::AccelMisalignment,
        Block::GpsPosLatency,
        Block::GpsVelLatency,
    ] {
        let Some(r) = layout.range(b) else { continue };
        for k in r {
            let name = mavins_core::estimator::planning::state_name(layout, k);
            if sigma(k) < 0.5 * prior(b) {
                learnt.push(name);
            } else {
                not_learnt.push(name);
            }
        }
    }
    Some(Calibration {
        format_version: CALIBRATION_FORMAT_VERSION,
        sequence_version: p.sequence_version,
        created_unix_s: p.created_unix_s,
        source: p.source,
        vehicle: p.vehicle,
        navigated_s: p.navigated_s,
        gyro,
        accel,
        gps_pos_latency_s: [h.gps_pos_latency_s, one(Block::GpsPosLatency)],
        gps_vel_latency_s: [h.gps_vel_latency_s, one(Block::GpsVelLatency)],
        learnt,
        not_learnt,
    })
}

#[cfg(test)]
pub(crate) mod tests;
