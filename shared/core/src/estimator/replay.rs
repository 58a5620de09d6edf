//! The inputs before the in-motion alignment, kept so that the filter can
//! start at the beginning of the stretch and replay it, instead of starting
//! at the alignment with everything before it thrown away.
//!
//! Why: the alignment ends in the first horizontal acceleration, where the
//! heading error is still tied to an accelerometer bias (in a steady turn
//! the forward bias and the heading error give the same velocity error,
//! `a_c·δψ − b_x`; in a straight acceleration the lateral bias and roll
//! error). The seconds before — standing still, hover yaw turns, straight
//! flight — pin those biases apart from the tilt, but only a filter that
//! sees them can use it. The replay starts at most
//! [`EstimatorConfig::alignment_replay_s`](super::EstimatorConfig) before
//! the alignment with the aligned attitude carried back with the gyro
//! ([`back_propagate`]), and the covariance says how that carry-back
//! depends on the gyro errors.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix3x6, UnitQuaternion};

use crate::attitude::{quat_from_rotation_vector, QuatNb};
use crate::increment::{IncrementError, RateIntegrator, RateIntegratorConfig};
use crate::sample::{GpsSample, ImuSample};

use super::corrector::Corrector;
use super::error_dynamics::misalignment_map;
use super::gap::{bridge_increment, MAX_BRIDGED_GAP_S};

/// One input as it was pushed (raw: IMU samples before compensation).
#[derive(Debug, Clone)]
pub enum Input {
    /// An IMU sample.
    Imu(ImuSample),
    /// A GPS solution (boxed: it is rare and much larger than a sample).
    Gps(Box<GpsSample>),
}

impl Input {
    /// Time stamp, µs (the GPS arrival time).
    pub fn t_us(&self) -> u64 {
        match self {
            Self::Imu(s) => s.t_us,
            Self::Gps(g) => g.t_us,
        }
    }
}

/// Most inputs kept per second of span (a 2 kHz IMU and its GPS), so that a
/// stream whose time stamps keep jumping back cannot grow the log.
pub const MAX_INPUTS_PER_S: f64 = 2_100.0;

/// The inputs of the last `span_s` seconds, in push order (at most
/// [`MAX_INPUTS_PER_S`] per second of span: the oldest go first).
#[derive(Debug, Clone, Default)]
pub struct InputLog {
    items: VecDeque<Input>,
    span_us: u64,
    max_len: usize,
}

impl InputLog {
    /// A log keeping `span_s` seconds (0: keeps nothing).
    pub fn new(span_s: f64) -> Self {
        let span_s = if span_s.is_finite() {
            span_s.max(0.0)
        } else {
            0.0
        };
        Self {
            items: VecDeque::new(),
            span_us: (span_s * 1e6) as u64,
            max_len: (span_s * MAX_INPUTS_PER_S).ceil() as usize,
        }
    }

    /// True when the log keeps anything.
    pub fn enabled(&self) -> bool {
        self.span_us > 0
    }

    /// Appends one input and drops what is older than the span.
    pub fn push(&mut self, input: Input) {
        if !self.enabled() {
            return;
        }
        let t = input.t_us();
        self.items.push_back(input);
        while self.items.len() > self.max_len
            || self
                .items
                .front()
                .is_some_and(|f| t.saturating_sub(f.t_us()) > self.span_us)
        {
            self.items.pop_front();
        }
    }

    /// Forgets everything and releases the memory.
    pub fn clear(&mut self) {
        self.items = VecDeque::new();
    }

    /// Takes the log out (the log is left empty).
    pub fn take(&mut self) -> VecDeque<Input> {
        std::mem::take(&mut self.items)
    }

    /// Number of inputs kept.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when nothing is kept.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
}

/// The aligned attitude carried back to the replay's start, and how its
/// error there depends on the gyro errors over the carry-back.
#[derive(Debug, Clone, PartialEq)]
pub struct BackPropagation {
    /// Attitude body → NED at the first IMU sample of the span.
    pub q_nb: QuatNb,
    /// `∫ Ĉ_bⁿ dt` over the span (s): with the filter's convention
    /// (attitude error φ̇ = −Ĉ e_g, sensor errors true − estimated), the
    /// error at the start is `φ(t₀) = φ(T) + G x`, this block for the gyro
    /// bias.
    pub g_bias_s: Matrix3<f64>,
    /// `∫ Ĉ diag(dθ)` (rad): the block for the gyro scale factors.
    pub g_scale_rad: Matrix3<f64>,
    /// `∫ Ĉ Ω(dθ)` (rad): the block for the gyro misalignment.
    pub g_misalignment_rad: Matrix3x6<f64>,
}

/// Carries the attitude `q_nb_end` (valid at the last sample) back over
/// `samples` (raw, in time order), compensated with `corrector`, by the
/// same increments the strapdown would integrate forward. The frame rates
/// over the span (Earth rate: 0.13° in 30 s) are neglected, as the
/// aligner neglects them. `None` with fewer than two usable samples.
pub fn back_propagate(
    samples: &[ImuSample],
    corrector: &Corrector,
    imu: RateIntegratorConfig,
    q_nb_end: &QuatNb,
) -> Option<BackPropagation> {
    let mut integ = RateIntegrator::new(imu);
    // Body at the start → body at each step, and the sums in the start's
    // body frame (premultiplied by C_nb(t₀) at the end).
    let mut q_0b = UnitQuaternion::identity();
    let mut s_dt = Matrix3::zeros();
    let mut s_scale = Matrix3::zeros();
    let mut s_mis = Matrix3x6::zeros();
    let mut steps = 0usize;
    for s in samples {
        let comp = corrector.compensate(s);
        let before = integ.last_sample().copied();
        let inc = match integ.push(&comp) {
            Ok(Some(inc)) => inc,
            // Bridged as the forward pass bridges it.
            Err(IncrementError::Gap { gap_s, .. }) if gap_s <= MAX_BRIDGED_GAP_S => {
                bridge_increment(before.as_ref(), &comp, gap_s)
            }
            _ => continue,
        };
        let c = q_0b.to_rotation_matrix().into_inner();
        let dt = inc.dt_s();
        s_dt += c * dt;
        for j in 0..3 {
            let mut col = s_scale.column_mut(j);
            col += c.column(j) * inc.dtheta_rad[j];
        }
        s_mis += c * misalignment_map(&inc.dtheta_rad);
        q_0b *= quat_from_rotation_vector(&inc.dtheta_rad);
        steps += 1;
    }
    if steps == 0 {
        return None;
    }
    let q_nb = q_nb_end * q_0b.inverse();
    let c0 = q_nb.to_rotation_matrix().into_inner();
    Some(BackPropagation {
        q_nb,
        g_bias_s: c0 * s_dt,
        g_scale_rad: c0 * s_scale,
        g_misalignment_rad: c0 * s_mis,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::quat_from_euler;
    use crate::imu_error::TriadCalibration;
    use nalgebra::Vector3;

    fn sample(t_us: u64, w: Vector3<f64>) -> ImuSample {
        ImuSample {
            t_us,
            gyro_radps: w,
            accel_mps2: Vector3::new(0.0, 0.0, -9.8),
            temperature_c: None,
        }
    }

    #[test]
    fn the_log_keeps_its_span_in_push_order() {
        let mut log = InputLog::new(1.0);
        for k in 0..300u64 {
            log.push(Input::Imu(sample(k * 10_000, Vector3::zeros())));
        }
        let items = log.take();
        let first = items.front().map(Input::t_us);
        let last = items.back().map(Input::t_us);
        assert_eq!((first, last), (Some(1_990_000), Some(2_990_000)));
        assert!(log.is_empty());
        let mut off = InputLog::new(0.0);
        off.push(Input::Imu(sample(0, Vector3::zeros())));
        assert!(off.is_empty() && !off.enabled());
        let mut nan = InputLog::new(f64::NAN);
        nan.push(Input::Imu(sample(0, Vector3::zeros())));
        assert!(nan.is_empty());
    }

    /// Time stamps that keep jumping back never trim by age: the count cap
    /// bounds the log.
    #[test]
    fn time_stamps_jumping_back_cannot_grow_the_log() {
        let mut log = InputLog::new(1.0);
        for k in 0..100_000u64 {
            log.push(Input::Imu(sample(1_000_000_000 - k, Vector3::zeros())));
        }
        assert_eq!(log.len(), MAX_INPUTS_PER_S as usize);
    }

    /// A constant body rate for 10 s: the start attitude is the end one
    /// rotated back by the integrated angle, and `G` against a perturbed
    /// gyro bias predicts the change of the carried-back attitude (finite
    /// difference).
    #[test]
    fn carrying_back_inverts_the_rotation_and_its_bias_sensitivity_matches_finite_differences() {
        let w = Vector3::new(0.02, -0.05, 0.3);
        let samples: Vec<_> = (0..=1000u64).map(|k| sample(k * 10_000, w)).collect();
        let q_end = quat_from_euler(0.1, -0.05, 1.2);
        let none = Corrector::new(
            TriadCalibration::default(),
            TriadCalibration::default(),
            false,
        );
        let bp = back_propagate(&samples, &none, RateIntegratorConfig::default(), &q_end)
            .expect("enough samples");
        let expect = q_end * quat_from_rotation_vector(&(w * 10.0)).inverse();
        assert!(
            bp.q_nb.angle_to(&expect) < 1e-9,
            "{}",
            bp.q_nb.angle_to(&expect)
        );
        // A gyro-bias estimate off by δ (true − estimated = δ): the
        // compensated rate is w − δ_est… the carry-back with the bias
        // estimate `e` differs from the one without by φ(t₀) change G·(−e)
        // in the error convention φ = rotation computed → true.
        let e = Vector3::new(2e-4, -1e-4, 3e-4);
        let gyro = TriadCalibration {
            bias: e,
            ..TriadCalibration::default()
        };
        let biased = Corrector::new(gyro, TriadCalibration::default(), false);
        let bp2 = back_propagate(&samples, &biased, RateIntegratorConfig::default(), &q_end)
            .expect("enough samples");
        // Taking bp2 as "computed" and bp as "true" (the true rate is w):
        // the bias error true − estimated is −e, and φ(t₀) = G·(−e).
        let dq = bp.q_nb * bp2.q_nb.inverse();
        let phi = crate::attitude::rotation_vector_from_quat(&dq);
        let predicted = bp2.g_bias_s * (-e);
        let rel = (phi - predicted).norm() / phi.norm();
        assert!(rel < 1e-2, "φ {phi:?} vs G δb {predicted:?} ({rel:.1e})");
    }
}
