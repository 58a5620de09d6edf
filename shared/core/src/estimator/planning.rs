//! Covariance prediction along a candidate trajectory: what a testing
//! maneuver would teach the filter, before flying it (issue 6's planner).
//!
//! [`predict_along`] runs a *copy* of the estimator over the candidate's
//! ideal IMU samples and over GPS solutions that agree with them, so every
//! innovation is (near) zero and only the geometry speaks: the copy's
//! covariance after the candidate is the prediction, computed by exactly the
//! propagation, delayed fusion and gating the estimator itself uses. The
//! estimator is not touched. The candidates are the manoeuvre library's
//! ([`crate::maneuver::catalogue`]), built from the estimator's current
//! velocity and yaw ([`start_state`]) into the same trajectories the
//! simulator flies and the executor turns into setpoints; [`choose`] ranks
//! those inside the operator's [`EnvelopeLimits`] by what they teach the
//! states the observability monitor flags, per second (and per metre of
//! deviation from the mission), and says why in one line.

use nalgebra::{DMatrix, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::attitude::euler_from_quat;
use crate::imu_error::TriadErrorModel;
use crate::kinematics::{TangentKinematics, TangentTrajectory, TruthModel};
use crate::maneuver::{Candidate, EnvelopeLimits, StartState};
use crate::sample::{GpsFixType, GpsSample};

use super::layout::{Block, StateLayout};
use super::{Estimator, Phase};

/// Why no prediction was made.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlanError {
    /// The estimator is not navigating yet.
    #[error("the estimator is not navigating: nothing to predict from")]
    NotRunning,
    /// The copy restarted or reset its filter along the candidate (the
    /// candidate is outside what the estimator accepts, e.g. an IMU rate
    /// below its minimum).
    #[error("the estimator copy restarted along the candidate")]
    Restarted,
    /// Bad arguments (non-positive duration or rates).
    #[error("bad prediction arguments: {0}")]
    BadArguments(&'static str),
}

/// The GPS the prediction assumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsGeometry {
    /// Solution rate, Hz.
    pub rate_hz: f64,
    /// Horizontal position accuracy, m.
    pub h_acc_m: f64,
    /// Vertical position accuracy, m.
    pub v_acc_m: f64,
    /// Speed accuracy, m/s.
    pub s_acc_mps: f64,
}

impl Default for GpsGeometry {
    /// A 5 Hz u-blox-class receiver.
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            h_acc_m: 1.0,
            v_acc_m: 1.5,
            s_acc_mps: 0.2,
        }
    }
}

/// The covariance before and after a candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Error-state covariance now.
    pub p_before: DMatrix<f64>,
    /// Predicted error-state covariance at the candidate's end.
    pub p_after: DMatrix<f64>,
    /// Length of the candidate, s.
    pub duration_s: f64,
}

impl Prediction {
    /// Predicted posterior/prior variance ratio of state `i` (< 1: learnt).
    pub fn variance_ratio(&self, i: usize) -> f64 {
        self.p_after[(i, i)] / self.p_before[(i, i)]
    }
}

/// Where a candidate starts: the estimator's latest output as a
/// [`StartState`] of the manoeuvre library (position 0 of a tangent frame
/// at the estimator's position, its velocity, its yaw). `None` before it
/// navigates.
pub fn start_state(est: &Estimator) -> Option<StartState> {
    let out = est.clone().output()?;
    let (_, _, yaw) = euler_from_quat(&out.q_nb);
    Some(StartState {
        pos_m: Vector3::zeros(),
        vel_mps: out.vel_ned_mps,
        yaw_rad: yaw,
    })
}

/// A trajectory whose body frame is turned by a constant `q_off` so that
/// its attitude at time 0 is the estimator's: the prediction linearises
/// about what the filter believes (after a minute of straight flight its
/// heading may be 20° off the course; a truth with the nose on the course
/// would read as a 20° attitude error and trip the copy's gates in the
/// first turn).
struct Anchored<T> {
    inner: T,
    q_off: UnitQuaternion<f64>,
}

impl<T: TangentTrajectory> TangentTrajectory for Anchored<T> {
    fn kinematics(&self, t_s: f64) -> TangentKinematics {
        let k = self.inner.kinematics(t_s);
        TangentKinematics {
            q_lb: k.q_lb * self.q_off,
            omega_lb_b_radps: self.q_off.inverse() * k.omega_lb_b_radps,
            ..k
        }
    }
}

/// Predicts the covariance after flying `trajectory` (its time 0 = the
/// estimator's latest output, its tangent frame at the estimator's
/// position) for `duration_s` seconds, with IMU samples at `imu_rate_hz` and
/// GPS as `gps` describes, at the estimator's current latency estimates.
/// The body frame is turned (by a constant rotation) so that the
/// trajectory's attitude at time 0 is the estimator's.
pub fn predict_along<T: TangentTrajectory>(
    est: &Estimator,
    trajectory: T,
    duration_s: f64,
    imu_rate_hz: f64,
    gps: GpsGeometry,
) -> Result<Prediction, PlanError> {
    if !(duration_s > 0.0 && imu_rate_hz > 0.0 && gps.rate_hz > 0.0) {
        return Err(PlanError::BadArguments(
            "duration, IMU and GPS rates must be positive",
        ));
    }
    if est.phase() != Phase::Running {
        return Err(PlanError::NotRunning);
    }
    let mut copy = est.clone();
    let start = copy.output().ok_or(PlanError::NotRunning)?;
    let p_before = est.covariance().ok_or(PlanError::NotRunning)?.clone();
    let resets = est.health().counters.reset_total();
    let earth = est.config().mechanisation.earth_rate;
    let q_off = trajectory.kinematics(0.0).q_lb.inverse() * start.q_nb;
    let truth = TruthModel::new(
        Anchored {
            inner: trajectory,
            q_off,
        },
        start.position,
        earth,
    );
    // Raw samples the copy's corrector turns back into the ideal ones.
    let gyro = TriadErrorModel {
        calibration: *copy.corrector().gyro(),
        ..TriadErrorModel::default()
    };
    let accel = TriadErrorModel {
        calibration: *copy.corrector().accel(),
        ..TriadErrorModel::default()
    };
    let zero = Vector3::zeros();
    let imu_dt_us = (1e6 / imu_rate_hz).round().max(1.0) as u64;
    let gps_dt_us = (1e6 / gps.rate_hz).round().max(1.0) as u64;
    let end_us = (duration_s * 1e6) as u64;
    let (mut t, mut next_gps) = (imu_dt_us, gps_dt_us);
    while t <= end_us {
        let ideal = truth.imu_sample(t);
        let raw = crate::sample::ImuSample {
            t_us: start.t_us + t,
            gyro_radps: gyro.apply(&ideal.gyro_radps, None, &zero, &zero),
            accel_mps2: accel.apply(&ideal.accel_mps2, None, &zero, &zero),
            temperature_c: None,
        };
        let _ = copy.push_imu(&raw);
        if t >= next_gps {
            next_gps += gps_dt_us;
            let h = copy.health();
            let lat_p = (h.gps_pos_latency_s * 1e6) as u64;
            let lat_v = (h.gps_vel_latency_s * 1e6) as u64;
            if t > lat_p.max(lat_v) {
                let at_pos = truth.at((t - lat_p) as f64 * 1e-6);
                let at_vel = truth.at((t - lat_v) as f64 * 1e-6);
                let lever = at_pos.q_nb * copy.lever_arm_b_m;
                let _ = copy.push_gps(&GpsSample {
                    t_us: start.t_us + t,
                    position: super::history::shift_position(&at_pos.position, &lever),
                    vel_ned_mps: at_vel.vel_ned_mps,
                    vel_down_valid: true,
                    h_acc_m: gps.h_acc_m,
                    v_acc_m: gps.v_acc_m,
                    s_acc_mps: gps.s_acc_mps,
                    fix_type: GpsFixType::Fix3d,
                    num_sats: 12,
                });
            }
        }
        t += imu_dt_us;
    }
    if copy.phase() != Phase::Running || copy.health().counters.reset_total() != resets {
        return Err(PlanError::Restarted);
    }
    let p_after = copy.covariance().ok_or(PlanError::Restarted)?.clone();
    Ok(Prediction {
        p_before,
        p_after,
        duration_s,
    })
}

/// The planner's choice.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    /// Index of the chosen candidate.
    pub index: usize,
    /// Information gained on the flagged states per candidate, nats
    /// (`½ Σ ln(P⁻ᵢᵢ / P⁺ᵢᵢ)`; negative when they grow), in candidate order.
    pub gain_nats: Vec<f64>,
    /// The predictions, in candidate order (None: the candidate is outside
    /// the limits or could not be predicted, see [`predict_along`]'s errors).
    pub predictions: Vec<Option<Prediction>>,
    /// Why a candidate was not considered, in candidate order (None: it was).
    pub refused: Vec<Option<String>>,
    /// One line: what was chosen and why.
    pub explanation: String,
}

/// The name of state `i` of `layout` (block and component), for messages.
pub fn state_name(layout: &StateLayout, i: usize) -> String {
    const AXES: [&str; 3] = ["x", "y", "z"];
    const NED: [&str; 3] = ["N", "E", "D"];
    for b in layout.blocks() {
        if let Some(r) = layout.range(b).filter(|r| r.contains(&i)) {
            let c = i - r.start;
            return match b {
                Block::Attitude if c == 2 => "heading".into(),
                Block::Attitude => format!("tilt {}", NED[c]),
                Block::Velocity | Block::Position | Block::GpsPosBias => {
                    format!("{b:?} {}", NED[c])
                }
                Block::GpsPosLatency | Block::GpsVelLatency => format!("{b:?}"),
                Block::GyroMisalignment | Block::AccelMisalignment => {
                    const M: [&str; 6] = ["01", "02", "10", "12", "20", "21"];
                    format!("{b:?} m{}", M[c])
                }
                _ => format!("{b:?} {}", AXES[c]),
            };
        }
    }
    format!("state {i}")
}

/// The states to teach: those whose variance ratio over the observability
/// window is above `max_ratio` (learnt too little), among the heading and
/// the sensor-error, lever-arm and latency blocks — and the heading
/// whenever its 1σ is above `heading_aligned_sigma_rad`, however much the
/// window's fusions shaved off it (in straight flight the updates take a
/// little off a large heading variance through second-order terms while
/// the gyro's z bias grows it faster: the ratio alone would call a 17°
/// heading learnt).
pub fn flagged_states(est: &Estimator, max_ratio: f64) -> Vec<usize> {
    let layout = est.layout();
    let now = est.strapdown.as_ref().map_or(0, |s| s.state().t_us);
    let mon = est.observability();
    let heading_sigma = est.covariance().and_then(|p| {
        layout
            .offset(Block::Attitude)
            .map(|o| p[(o + 2, o + 2)].max(0.0).sqrt())
    });
    let mut out = Vec::new();
    for b in layout.blocks() {
        let Some(r) = layout.range(b) else { continue };
        for i in r {
            let heading = b == Block::Attitude && i - layout.offset(b).unwrap_or(0) == 2;
            let weak_kind = match b {
                Block::Attitude => heading,
                // The drift rates (two-loop) follow the biases: taught with
                // them; the in-run parts are a process, not a calibration.
                Block::Velocity
                | Block::Position
                | Block::GpsPosBias
                | Block::GyroBiasRate
                | Block::AccelBiasRate
                | Block::GyroBiasInRun
                | Block::AccelBiasInRun => false,
                _ => true,
            };
            let too_uncertain = heading
                && heading_sigma.is_some_and(|s| s > est.config().heading_aligned_sigma_rad);
            if weak_kind && (mon.variance_ratio(i, now) > max_ratio || too_uncertain) {
                out.push(i);
            }
        }
    }
    out
}

/// Predicts every candidate inside `limits` and picks the one that teaches
/// the `flagged` states most per second (ties: the smaller deviation from
/// the mission), with a one-line explanation. Candidates outside the limits
/// or that the estimator copy cannot fly are skipped (`refused` says why);
/// an error only when none can be predicted.
pub fn choose(
    est: &Estimator,
    candidates: &[Candidate],
    flagged: &[usize],
    limits: &EnvelopeLimits,
    imu_rate_hz: f64,
    gps: GpsGeometry,
) -> Result<Choice, PlanError> {
    let mut predictions = Vec::with_capacity(candidates.len());
    let mut gains = Vec::with_capacity(candidates.len());
    let mut refused = Vec::with_capacity(candidates.len());
    let mut best: Option<(usize, f64)> = None;
    let mut last_err = PlanError::BadArguments("no candidates");
    for (k, c) in candidates.iter().enumerate() {
        if let Some(why) = c.envelope.exceeds(limits) {
            last_err = PlanError::BadArguments("every candidate is outside the limits");
            gains.push(f64::NAN);
            predictions.push(None);
            refused.push(Some(why));
            continue;
        }
        let p = match predict_along(est, &c.trajectory, c.duration_s, imu_rate_hz, gps) {
            Ok(p) => p,
            Err(e) => {
                last_err = e;
                gains.push(f64::NAN);
                predictions.push(None);
                refused.push(Some(e.to_string()));
                continue;
            }
        };
        refused.push(None);
        let gain: f64 = flagged
            .iter()
            .map(|&i| 0.5 * (p.p_before[(i, i)] / p.p_after[(i, i)]).ln())
            .sum();
        let rate = gain / c.duration_s;
        let better = match best {
            None => true,
            Some((b, r)) => {
                rate > r + 1e-12
                    || ((rate - r).abs() <= 1e-12
                        && c.envelope.deviation_max_m < candidates[b].envelope.deviation_max_m)
            }
        };
        if better && rate.is_finite() {
            best = Some((k, rate));
        }
        gains.push(gain);
        predictions.push(Some(p));
    }
    let (index, rate) = best.ok_or(last_err)?;
    let Some(p) = &predictions[index] else {
        return Err(last_err);
    };
    let layout = est.layout();
    // The two flagged states it improves most, as σ before → after.
    let mut gained: Vec<(usize, f64)> = flagged
        .iter()
        .map(|&i| (i, p.p_before[(i, i)] / p.p_after[(i, i)]))
        .collect();
    gained.sort_by(|a, b| b.1.total_cmp(&a.1));
    let parts: Vec<String> = gained
        .iter()
        .take(2)
        .map(|&(i, _)| {
            let (a, b) = (p.p_before[(i, i)].sqrt(), p.p_after[(i, i)].sqrt());
            let name = state_name(layout, i);
            if name == "heading" || name.starts_with("tilt") {
                format!("{name} σ {:.1}° → {:.1}°", a.to_degrees(), b.to_degrees())
            } else {
                format!("{name} σ {a:.2e} → {b:.2e}")
            }
        })
        .collect();
    let c = &candidates[index];
    let considered = refused.iter().filter(|r| r.is_none()).count();
    let explanation = format!(
        "{}: {} ({:.3} nats/s, {:.4} nats/m over {:.0} m off the mission; best of {}{})",
        c.name,
        if parts.is_empty() {
            "no state flagged".to_string()
        } else {
            parts.join(", ")
        },
        rate,
        gains[index] / c.envelope.deviation_max_m.max(1.0),
        c.envelope.deviation_max_m,
        considered,
        if considered < candidates.len() {
            format!(
                ", {} outside the limits or unflyable",
                candidates.len() - considered
            )
        } else {
            String::new()
        }
    );
    Ok(Choice {
        index,
        gain_nats: gains,
        predictions,
        refused,
        explanation,
    })
}
