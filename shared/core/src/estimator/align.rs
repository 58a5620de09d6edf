//! Attitude alignment without a magnetometer.
//!
//! * [`level_from_specific_force`]: roll and pitch from the mean specific
//!   force at rest (heading unknown).
//! * [`MotionAligner`]: full attitude, heading included, from the first
//!   seconds of motion, by matching GPS velocity changes to the specific
//!   force integrated in the body frame frozen at the start (`b0`):
//!
//!   ```text
//!   v(t_k) − v(t_0) − g (t_k − t_0) = C_b0ⁿ · ∫ C_bb0 f dt    (Coriolis neglected)
//!   ```
//!
//!   Every GPS epoch adds one vector pair; `C_b0ⁿ` solves Wahba's problem
//!   (SVD), exact for any initial heading — no linearisation, no initial
//!   guess. It completes once the horizontal velocity has changed by a
//!   configured amount, i.e. once heading became observable.
//!
//!   The sensors' residual biases matter over the window: a gyro bias `β_g`
//!   tilts the frozen frame and leaks gravity into the horizontal
//!   (`≈ β_g g t² / 2`), an accelerometer bias `β_a` adds `β_a t`. A roll
//!   bias of 0.3 °/s turned a restart alignment (8 s on a figure-eight's
//!   loop, Δv 10 m/s) 21° with a misfit of 0.1 m/s. With
//!   [`MotionAligner::with_bias_priors`] the aligner carries both biases'
//!   first-order effect on every pair, `u(β) = û + J_g β_g + J_a β_a`
//!   (`J_g ≈ ∫ [C_bb0 f ×] G dt`, `J_a ≈ −G`, `G = ∫ C_bb0 dt`;
//!   accumulated with the track as the exact derivatives of its discrete
//!   integration, [`MotionAligner::push_increment`]),
//!   and solves rotation and biases together, the biases held to their
//!   priors (alternating Wahba for the rotation and linear least squares for
//!   the biases, each step lowering the same cost; stopped after 30 steps,
//!   short of the optimum on purpose: `joint_solve`). From that solve
//!   it takes
//!   the heading, with its 1σ from the problem's information (biases
//!   marginalised), and the gyro bias; the tilt comes from the solve with
//!   the gyro bias alone (why: [`MotionAligner::with_bias_priors`]). With a
//!   heading 1σ limit ([`MotionAligner::with_heading_sigma_limit`]) a
//!   window that is excited enough goes on until the heading is that good,
//!   up to an extended length ([`MotionAligner::with_windows_s`]).

use std::collections::VecDeque;

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::attitude::{
    euler_from_quat, quat_from_dcm, quat_from_euler, quat_from_rotation_vector, right_jacobian,
    QuatNb,
};
use crate::increment::ImuIncrement;

/// Roll and pitch (rad) of a body at rest whose accelerometers read the mean
/// specific force `f_b` (FRD, m/s²): at rest `f_b = −C_nᵇ g`.
pub fn level_from_specific_force(f_b: &Vector3<f64>) -> (f64, f64) {
    let roll = (-f_b.y).atan2(-f_b.z);
    let pitch = f_b.x.atan2((f_b.y * f_b.y + f_b.z * f_b.z).sqrt());
    (roll, pitch)
}

/// Levelled attitude with yaw 0.
pub fn levelled_attitude(f_b: &Vector3<f64>) -> QuatNb {
    let (r, p) = level_from_specific_force(f_b);
    quat_from_euler(r, p, 0.0)
}

/// A GPS velocity is an outlier when `| |v| − |u| |`, the difference of the
/// lengths of its velocity change (gravity removed) and of the integrated
/// specific force, exceeds this plus [`OUTLIER_REL`] `|u|` plus the
/// accelerometer-bias allowance times the time since the window's start
/// ([`MotionAligner::with_bias_allowance`]), m/s: the GPS velocity's noise
/// is 0.1–0.3 m/s.
pub const OUTLIER_ABS_MPS: f64 = 2.0;
/// The accelerometer bias a new aligner allows for in its outlier test,
/// m/s²: three times the default prior 1σ (`initial.accel_bias_mps2`,
/// 0.3 m/s²).
pub const DEFAULT_BIAS_ALLOWANCE_MPS2: f64 = 0.9;
/// The part of `|u|` (m/s) the outlier test allows on top of
/// [`OUTLIER_ABS_MPS`]: scale-factor errors (1 %) and the neglected
/// Coriolis term.
pub const OUTLIER_REL: f64 = 0.02;

/// The integration at one IMU time: the attitude of the body relative to
/// `b0`, the specific force integrated in `b0` and their bias Jacobians.
#[derive(Debug, Clone, Copy)]
struct Track {
    t_us: u64,
    q_b0b: UnitQuaternion<f64>,
    u_b0: Vector3<f64>,
    /// `G ≈ ∫ C_bb0 dt` (s): a body-frame gyro bias β tilts `b0` by `−G β`.
    g_b0: Matrix3<f64>,
    /// `∂u/∂β_g` (m/s per rad/s; `≈ ∫ [C_bb0 f ×] G dt`).
    jg_b0: Matrix3<f64>,
    /// `∂u/∂β_a` (s; `≈ −G`).
    ja_b0: Matrix3<f64>,
}

/// One vector pair of the window: the velocity change with gravity removed
/// (NED, m/s), the integrated specific force (`b0`, m/s) and its Jacobian
/// with respect to the residual biases `[β_g (rad/s), β_a (m/s²)]`.
#[derive(Debug, Clone, Copy)]
struct Pair {
    v: Vector3<f64>,
    u: Vector3<f64>,
    j: SMatrix<f64, 3, 6>,
}

/// An alignment window's length, s, unless extended
/// ([`MotionAligner::with_windows_s`]): a longer one lets an unknown gyro
/// bias tilt the integrated gravity into the horizontal (≈ b g t² / 2).
pub const WINDOW_S: f64 = 8.0;

/// Velocity noise the bias-aware solve weights each pair with, m/s: two GPS
/// velocities' difference (0.1–0.3 m/s each) and what the model leaves out
/// (scale factors, Coriolis, the latency's error).
pub const PAIR_SIGMA_MPS: f64 = 0.3;
/// Most alternations of the bias-aware solve (each lowers the cost; it
/// stops once the biases move by less than 1e-12).
const BIAS_SOLVE_ITERATIONS: usize = 30;

/// The result of a completed alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// Attitude body → NED at `t_us`.
    pub q_nb: QuatNb,
    /// Time of validity, µs (the last IMU time).
    pub t_us: u64,
    /// RMS misfit of the vector pairs, m/s.
    pub residual_mps: f64,
    /// Largest horizontal velocity change used, m/s.
    pub horizontal_dv_mps: f64,
    /// 1σ of the heading from the pairs' information with the biases
    /// marginalised (rad), when solved with bias priors
    /// ([`MotionAligner::with_bias_priors`]); `None` without them.
    pub heading_sigma_rad: Option<f64>,
    /// The residual gyro bias the solve found (rad/s, body FRD; the
    /// increments less it give [`Self::q_nb`]), zero without bias priors.
    /// The accelerometer bias it solves for is not reported
    /// ([`MotionAligner::with_bias_priors`] says why).
    pub gyro_bias_radps: Vector3<f64>,
}

/// In-motion attitude alignment from GPS velocity and IMU increments.
#[derive(Debug, Clone)]
pub struct MotionAligner {
    track: VecDeque<Track>,
    /// The integration at the latest increment (the track's last entry
    /// until the track is trimmed; kept through fresh windows).
    head: Track,
    start: Option<(u64, Vector3<f64>)>,
    b: Matrix3<f64>,
    pair_log: Vec<Pair>,
    /// Prior 1σ of the residual gyro (rad/s) and accelerometer (m/s²)
    /// biases; `None`: plain Wahba.
    bias_priors: Option<(f64, f64)>,
    /// With bias priors: complete only once the heading's 1σ is at most
    /// this, rad.
    max_heading_sigma_rad: f64,
    /// The window has met every criterion but the heading 1σ: when the
    /// extended window runs out its pairs give the solution, with its 1σ.
    excited: bool,
    /// Once excited, the window goes on up to this, s.
    extended_window_s: f64,
    pairs: usize,
    max_dv_h: f64,
    sum_v2: f64,
    sum_u2: f64,
    sum_uu: Matrix3<f64>,
    min_dv_h_mps: f64,
    max_window_s: f64,
    outliers: u64,
    bias_allowance_mps2: f64,
    /// The residual biases of the latest joint solve of an extended window
    /// and their covariance (rotation marginalised): later pairs are
    /// tested against the specific force they correct, within its 3σ.
    bias_fit: Option<BiasFit>,
}

/// Residual biases `β = [β_g; β_a]` (rad/s, m/s²) and their covariance.
#[derive(Debug, Clone, Copy)]
struct BiasFit {
    beta: SVector<f64, 6>,
    cov: SMatrix<f64, 6, 6>,
}

impl MotionAligner {
    /// An aligner that completes once, within one window of at most 8 s
    /// (see [`Self::with_windows_s`]), the
    /// horizontal velocity changed by `min_dv_h_mps` (m/s) *and* the
    /// integrated specific force spread across its dominant (gravity)
    /// direction by a tenth of that (RMS) — together the excitation that
    /// makes heading observable.
    pub fn new(min_dv_h_mps: f64) -> Self {
        Self {
            track: VecDeque::new(),
            head: Track {
                t_us: 0,
                q_b0b: UnitQuaternion::identity(),
                u_b0: Vector3::zeros(),
                g_b0: Matrix3::zeros(),
                jg_b0: Matrix3::zeros(),
                ja_b0: Matrix3::zeros(),
            },
            start: None,
            b: Matrix3::zeros(),
            pair_log: Vec::new(),
            bias_priors: None,
            max_heading_sigma_rad: f64::INFINITY,
            excited: false,
            extended_window_s: WINDOW_S,
            pairs: 0,
            max_dv_h: 0.0,
            sum_v2: 0.0,
            sum_u2: 0.0,
            sum_uu: Matrix3::zeros(),
            min_dv_h_mps,
            max_window_s: WINDOW_S,
            outliers: 0,
            bias_allowance_mps2: DEFAULT_BIAS_ALLOWANCE_MPS2,
            bias_fit: None,
        }
    }

    /// The same aligner allowing an uncompensated accelerometer bias of up
    /// to `bias_mps2` (m/s², e.g. three prior 1σ) in its outlier test: the
    /// bias grows `|u|` by up to `bias · t` over the window.
    pub fn with_bias_allowance(mut self, bias_mps2: f64) -> Self {
        self.bias_allowance_mps2 = bias_mps2;
        self
    }

    /// The same aligner solving for the residual gyro and accelerometer
    /// biases with the rotation, held to prior 1σ `gyro_radps` (rad/s) and
    /// `accel_mps2` (m/s²) — what the compensation may still be off by (the
    /// module's doc has the model). The alignment then takes its heading,
    /// with the heading's 1σ (biases marginalised), and the gyro bias from
    /// this joint solve; its roll and pitch from the solve with the gyro
    /// bias alone, where a horizontal accelerometer bias tilts the solution
    /// by β_a / g as a levelling at rest does. The joint solve splits tilt
    /// and that bias by the prior's trade (they are told apart only as the
    /// body turns) and model errors move the split; the accelerometer bias
    /// is therefore not reported.
    pub fn with_bias_priors(mut self, gyro_radps: f64, accel_mps2: f64) -> Self {
        self.bias_priors = Some((gyro_radps.max(1e-9), accel_mps2.max(1e-9)));
        self
    }

    /// The same aligner completing, with bias priors, only once the
    /// heading's 1σ (biases marginalised) is at most `rad`.
    pub fn with_heading_sigma_limit(mut self, rad: f64) -> Self {
        self.max_heading_sigma_rad = rad;
        self
    }

    /// The same aligner with windows of at most `s` seconds (default
    /// [`WINDOW_S`]),
    /// extended up to `extended_s` while a solution that meets every
    /// criterion but the heading 1σ ([`Self::with_heading_sigma_limit`])
    /// waits for it; at that end the solution is taken with its 1σ.
    pub fn with_windows_s(mut self, s: f64, extended_s: f64) -> Self {
        self.max_window_s = s;
        self.extended_window_s = extended_s.max(s);
        self
    }

    /// A fresh window with this aligner's settings, the IMU track and the
    /// outlier count kept.
    fn fresh_window(&mut self) {
        let fresh = Self::new(self.min_dv_h_mps).with_bias_allowance(self.bias_allowance_mps2);
        let old = std::mem::replace(self, fresh);
        self.max_window_s = old.max_window_s;
        self.outliers = old.outliers;
        self.bias_priors = old.bias_priors;
        self.max_heading_sigma_rad = old.max_heading_sigma_rad;
        self.extended_window_s = old.extended_window_s;
        self.track = old.track;
        self.head = old.head;
    }

    /// GPS velocities refused as outliers since this aligner was made: the
    /// length of their velocity change disagreed with the integrated
    /// specific force's by more than [`OUTLIER_ABS_MPS`] allows.
    pub fn outliers(&self) -> u64 {
        self.outliers
    }

    /// Integrates one (compensated) IMU increment:
    /// `u ← u + C (Δv + ½ Δθ × Δv)`, `C ← C Exp(Δθ)`, and the derivatives
    /// of both with respect to residual biases β (`Δθ − β_g Δt`, `Δv − β_a
    /// Δt`), exact to first order for this discrete scheme: the attitude's
    /// error `δφ = −G β_g` (in `b0`) with `G ← G + C⁺ J_r(Δθ) Δt`,
    /// `J_g ← J_g + [(C w) ×] G + ½ C [Δv ×] Δt`, `J_a ← J_a − C (I + ½
    /// [Δθ ×]) Δt`.
    pub fn push_increment(&mut self, inc: &ImuIncrement) {
        let (dth, dvel) = (inc.dtheta_rad, inc.dvel_mps);
        let w_b = dvel + 0.5 * dth.cross(&dvel);
        let h = &mut self.head;
        let c = h.q_b0b.to_rotation_matrix().into_inner();
        let q_next = h.q_b0b * quat_from_rotation_vector(&dth);
        let c_next = q_next.to_rotation_matrix().into_inner();
        let dt = inc.dt_s();
        let w = c * w_b;
        h.jg_b0 += w.cross_matrix() * h.g_b0 + c * dvel.cross_matrix() * (0.5 * dt);
        h.ja_b0 -= c * (Matrix3::identity() + dth.cross_matrix() * 0.5) * dt;
        h.g_b0 += c_next * right_jacobian(&dth) * dt;
        h.u_b0 += w;
        h.q_b0b = q_next;
        h.t_us = inc.t_us;
        self.track.push_back(*h);
        // Keep 2 s for interpolation at delayed GPS times.
        while let (Some(f), Some(b)) = (self.track.front(), self.track.back()) {
            if b.t_us - f.t_us > 2_000_000 && self.track.len() > 2 {
                self.track.pop_front();
            } else {
                break;
            }
        }
    }

    fn track_at(&self, t_us: u64) -> Option<Track> {
        let first = self.track.front()?;
        let last = self.track.back()?;
        if t_us < first.t_us || t_us > last.t_us {
            return None;
        }
        let i = self.track.partition_point(|s| s.t_us < t_us);
        let b = self.track.get(i)?;
        if i == 0 || b.t_us == t_us {
            return Some(*b);
        }
        let a = self.track.get(i - 1)?;
        let f = (t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64;
        Some(Track {
            t_us,
            q_b0b: a.q_b0b.nlerp(&b.q_b0b, f),
            u_b0: a.u_b0 + (b.u_b0 - a.u_b0) * f,
            g_b0: a.g_b0 + (b.g_b0 - a.g_b0) * f,
            jg_b0: a.jg_b0 + (b.jg_b0 - a.jg_b0) * f,
            ja_b0: a.ja_b0 + (b.ja_b0 - a.ja_b0) * f,
        })
    }

    /// Adds a GPS velocity valid at `t_valid_us` (NED, m/s) with normal
    /// gravity `gravity_mps2` (down). Returns the alignment once complete.
    pub fn push_gps_velocity(
        &mut self,
        t_valid_us: u64,
        vel_ned_mps: &Vector3<f64>,
        gravity_mps2: f64,
    ) -> Option<Alignment> {
        let now = self.track_at(t_valid_us)?;
        let u_now = now.u_b0;
        let Some((t0, v0)) = self.start else {
            // The reference epoch: subtract its integral so U(t0) = 0.
            self.start = Some((t_valid_us, *vel_ned_mps));
            // Re-base the track on the body frame at t0 (R = C_b0'b0):
            // u' = R (u − u0), G' = R (G − G0),
            // J_g' = R (J_g − J_g0 − [(u − u0) ×] G0), J_a' = R (J_a − J_a0)
            // (the new frame is the body at t0, itself tilted by −G0 β_g).
            let r = now.q_b0b.inverse();
            let rm = r.to_rotation_matrix().into_inner();
            let rebase = |s: &mut Track| {
                let du = s.u_b0 - now.u_b0;
                s.jg_b0 = rm * (s.jg_b0 - now.jg_b0 - du.cross_matrix() * now.g_b0);
                s.ja_b0 = rm * (s.ja_b0 - now.ja_b0);
                s.g_b0 = rm * (s.g_b0 - now.g_b0);
                s.u_b0 = rm * du;
                s.q_b0b = r * s.q_b0b;
            };
            for s in &mut self.track {
                rebase(s);
            }
            rebase(&mut self.head);
            return None;
        };
        let dt = (t_valid_us.saturating_sub(t0)) as f64 * 1e-6;
        if dt <= 0.0 {
            return None;
        }
        if dt > self.max_window_s && self.excited && dt <= self.extended_window_s {
            // Excited enough, but the heading not yet as good as asked:
            // the window goes on, the biases being solved for.
        } else if dt > self.max_window_s {
            if let (true, Some((sg, sa)), Some(last)) =
                (self.excited, self.bias_priors, self.track.back().copied())
            {
                // The extended window ran out before the heading became as
                // good as asked: the best its pairs give, at the latest IMU
                // time, with its honest 1σ.
                return self.joint_solve(&last, sg, sa).map(|(a, _)| a);
            }
            // A long window lets gyro bias tilt the integrated gravity into
            // the horizontal (error ≈ b·g·t²/2): start a fresh window here.
            self.fresh_window();
            return self.push_gps_velocity(t_valid_us, vel_ned_mps, gravity_mps2);
        }
        let v = vel_ned_mps - v0 - Vector3::new(0.0, 0.0, gravity_mps2 * dt);
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&now.jg_b0);
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&now.ja_b0);
        // A rotation keeps lengths: |v| and |u| differ only by the sensors'
        // errors. A GPS velocity that breaks that is an outlier (a glitch,
        // a corrupt solution): one such pair would turn the whole solution.
        // Until the biases are solved for, they are allowed for at the
        // configured bound (`bias_allowance_mps2 · t`, 13.5 m/s at 15 s);
        // in an extended window, whose joint solve has them, the length of
        // the corrected `u + J β` is compared within 3σ of its own
        // uncertainty instead.
        let (u_len, bias_allowance) = match &self.bias_fit {
            Some(fit) => {
                let u_fit = u_now + j * fit.beta;
                let dir = u_fit / u_fit.norm().max(1e-9);
                let var = (dir.transpose() * j * fit.cov * j.transpose() * dir)[(0, 0)];
                // A non-finite variance refuses the pair (below).
                let sd = if var.is_finite() {
                    var.max(0.0).sqrt()
                } else {
                    f64::NAN
                };
                (u_fit.norm(), 3.0 * sd)
            }
            None => (u_now.norm(), self.bias_allowance_mps2 * dt),
        };
        let allowed = OUTLIER_ABS_MPS + OUTLIER_REL * u_len + bias_allowance;
        let misfit = (v.norm() - u_len).abs();
        if !(misfit.is_finite() && allowed.is_finite()) || misfit > allowed {
            self.outliers += 1;
            if self.pairs == 0 {
                // The reference epoch may be the outlier: start the window
                // again from this one. (When it was this one instead, the
                // next good epoch is refused against it too, and counted:
                // one glitch there costs two epochs.)
                self.fresh_window();
                return self.push_gps_velocity(t_valid_us, vel_ned_mps, gravity_mps2);
            }
            return None;
        }
        self.b += v * u_now.transpose();
        self.pair_log.push(Pair { v, u: u_now, j });
        self.sum_v2 += v.norm_squared();
        self.sum_u2 += u_now.norm_squared();
        self.pairs += 1;
        self.sum_uu += u_now * u_now.transpose();
        // Heading is observable only through the part of the integrated
        // specific force that is not along its dominant (gravity) direction:
        // in a steady coordinated turn the specific force stays on the body z
        // axis and heading stays hidden however large the horizontal
        // acceleration. Wait until that part reaches the threshold.
        // The RMS of that part over the pairs is √(λ₂/N), λ₂ the second
        // eigenvalue of Σ u uᵀ.
        let mut ev: Vec<f64> = self
            .sum_uu
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        ev.sort_by(|a, b| b.total_cmp(a));
        let orth = (ev[1].max(0.0) / self.pairs as f64).sqrt();
        self.max_dv_h = self.max_dv_h.max((vel_ned_mps - v0).xy().norm());
        if self.max_dv_h < self.min_dv_h_mps || orth < 0.1 * self.min_dv_h_mps || self.pairs < 3 {
            return None;
        }
        let last = *self.track.back()?;
        if let Some((sg, sa)) = self.bias_priors {
            let (a, fit) = self.joint_solve(&last, sg, sa)?;
            if a.heading_sigma_rad
                .is_some_and(|s| s <= self.max_heading_sigma_rad)
            {
                return Some(a);
            }
            self.excited = true;
            self.bias_fit = Some(fit);
            return None;
        }
        let c = wahba(&self.b)?;
        // Misfit: Σ|v − C u|² = Σ|v|² + Σ|u|² − 2 tr(Cᵀ B).
        let misfit = (self.sum_v2 + self.sum_u2 - 2.0 * (c.transpose() * self.b).trace()).max(0.0);
        let q_nb0 = quat_from_dcm(&c);
        Some(Alignment {
            q_nb: q_nb0 * last.q_b0b,
            t_us: last.t_us,
            residual_mps: (misfit / self.pairs as f64).sqrt(),
            horizontal_dv_mps: self.max_dv_h,
            heading_sigma_rad: None,
            gyro_bias_radps: Vector3::zeros(),
        })
    }

    /// Rotation and residual biases together (see the module's doc):
    /// minimises `Σ |v − C (û + J β)|² / σ² + βᵀ Λ⁻¹ β` by alternating
    /// Wahba (C given β) and linear least squares (β given C); the final
    /// attitude carries the gyro bias's tilt of `b0`, `C_nb = C Exp(−G β_g)
    /// Ĉ_b0b`. Returns the alignment, and the residual biases it found with
    /// their covariance (the rotation marginalised).
    fn joint_solve(&self, last: &Track, sg: f64, sa: f64) -> Option<(Alignment, BiasFit)> {
        let s2 = PAIR_SIGMA_MPS * PAIR_SIGMA_MPS;
        let prior = SVector::<f64, 6>::new(
            s2 / (sg * sg),
            s2 / (sg * sg),
            s2 / (sg * sg),
            s2 / (sa * sa),
            s2 / (sa * sa),
            s2 / (sa * sa),
        );
        let mut jtj = SMatrix::<f64, 6, 6>::from_diagonal(&prior);
        for p in &self.pair_log {
            jtj += p.j.transpose() * p.j;
        }
        let jtj_inv = jtj.try_inverse()?;
        let mut beta = SVector::<f64, 6>::zeros();
        let mut c = wahba(&self.b)?;
        for _ in 0..BIAS_SOLVE_ITERATIONS {
            let mut rhs = SVector::<f64, 6>::zeros();
            for p in &self.pair_log {
                rhs += p.j.transpose() * (c.transpose() * p.v - p.u);
            }
            let next = jtj_inv * rhs;
            let step = (next - beta).norm();
            beta = next;
            let mut b = Matrix3::zeros();
            for p in &self.pair_log {
                b += p.v * (p.u + p.j * beta).transpose();
            }
            c = wahba(&b)?;
            if step < 1e-12 {
                break;
            }
        }
        // Information of (α, β), α the rotation error in NED:
        // r = v − Exp(α) C ũ ⇒ ∂r/∂α = [C ũ ×], ∂r/∂β = −C J.
        let mut h = SMatrix::<f64, 9, 9>::zeros();
        for p in &self.pair_log {
            let cu = c * (p.u + p.j * beta);
            let mut a = SMatrix::<f64, 3, 9>::zeros();
            a.fixed_view_mut::<3, 3>(0, 0).copy_from(&cu.cross_matrix());
            a.fixed_view_mut::<3, 6>(0, 3).copy_from(&(-c * p.j));
            h += a.transpose() * a / s2;
        }
        for k in 0..6 {
            h[(3 + k, 3 + k)] += prior[k] / s2;
        }
        // Where heading and a horizontal accelerometer bias trade against
        // each other the alternation crawls (its rate is one less the ratio
        // of their conditional and marginal variances), so 30 steps leave it
        // short of the optimum, nearer the plain solution it started from.
        // That is kept on purpose: five Gauss–Newton steps on both together
        // after it, reaching the optimum, made the restart probe worse (5
        // runs of 400 silently wrong instead of 0; one 37° off) — the
        // optimum's split is the prior's and the model errors' (a latency,
        // scale factors), not the data's.
        let cov = h.try_inverse()?;
        // The final attitude's NED error: α − C G(T) β_g.
        let mut m = SMatrix::<f64, 3, 9>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-c * last.g_b0));
        let heading_var = (m * cov * m.transpose())[(2, 2)];
        if !heading_var.is_finite() || !beta.iter().all(|b| b.is_finite()) {
            return None;
        }
        // The heading comes from this joint solve, where the accelerometer
        // bias's horizontal integral β_a t does not turn it; the tilt from
        // the solve with the gyro bias alone, where a horizontal
        // accelerometer bias tilts the solution by β_a / g — the levelling
        // error the filter's level 1σ is set for. (The joint solve splits
        // the two by the prior's trade, told apart only as the body turns,
        // and model errors such as a latency's move the split: on the
        // figure-eight it put the accelerometer bias 0.3 m/s² off and the
        // roll 2.5° off for 200 s.) Only the gyro bias is reported, to be
        // fed back: the attitude is carried back through the replay with
        // it.
        let bg = Vector3::new(beta[0], beta[1], beta[2]);
        let mut b_g = Matrix3::zeros();
        for p in &self.pair_log {
            let jg = p.j.fixed_view::<3, 3>(0, 0).into_owned();
            b_g += p.v * (p.u + jg * bg).transpose();
        }
        let c_tilt = wahba(&b_g)?;
        let mut misfit = 0.0;
        for p in &self.pair_log {
            misfit += (p.v - c * (p.u + p.j * beta)).norm_squared();
        }
        let gyro_tilt = quat_from_rotation_vector(&(-(last.g_b0 * bg)));
        let joint = quat_from_dcm(&c) * gyro_tilt * last.q_b0b;
        let levelled = quat_from_dcm(&c_tilt) * gyro_tilt * last.q_b0b;
        let (roll, pitch, _) = euler_from_quat(&levelled);
        let (_, _, yaw) = euler_from_quat(&joint);
        let fit = BiasFit {
            beta,
            cov: cov.fixed_view::<6, 6>(3, 3).into_owned(),
        };
        let alignment = Alignment {
            q_nb: quat_from_euler(roll, pitch, yaw),
            t_us: last.t_us,
            residual_mps: (misfit / self.pairs as f64).sqrt(),
            horizontal_dv_mps: self.max_dv_h,
            heading_sigma_rad: Some(heading_var.max(0.0).sqrt()),
            gyro_bias_radps: bg,
        };
        Some((alignment, fit))
    }
}

/// Wahba's problem: the rotation `C` maximising `tr(Cᵀ B)` (SVD solution).
pub fn wahba(b: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = b.svd(true, true);
    let u = svd.u?;
    let vt = svd.v_t?;
    let d = (u * vt).determinant().signum();
    let m = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    Some(u * m * vt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{attitude_error_angle, euler_from_quat};
    use crate::geodesy::{normal_gravity_mps2, Geodetic};
    use crate::kinematics::analytic::FigureEight;
    use crate::kinematics::{TangentKinematics, TangentTrajectory, TruthModel};

    #[test]
    fn levelling_recovers_roll_and_pitch() {
        let q = quat_from_euler(0.2, -0.3, 1.0);
        let f_b = q.inverse() * Vector3::new(0.0, 0.0, -9.8);
        let (r, p) = level_from_specific_force(&f_b);
        assert!((r - 0.2).abs() < 1e-12 && (p + 0.3).abs() < 1e-12);
    }

    /// Accelerating along a heading, then turning.
    struct Accelerate {
        yaw0: f64,
    }
    impl TangentTrajectory for Accelerate {
        fn kinematics(&self, t: f64) -> TangentKinematics {
            // Speed ramps smoothly 0 → 4 m/s over 4 s along yaw0, then cruises.
            let w = std::f64::consts::PI / 4.0;
            let (acc, vel, pos) = if t < 4.0 {
                (
                    1.0 - (w * t).cos(),
                    t - (w * t).sin() / w,
                    0.5 * t * t + ((w * t).cos() - 1.0) / (w * w),
                )
            } else {
                (0.0, 4.0, 8.0 - 2.0 / (w * w) + 4.0 * (t - 4.0))
            };
            let dir = Vector3::new(self.yaw0.cos(), self.yaw0.sin(), 0.0);
            TangentKinematics {
                pos_l_m: dir * pos,
                vel_l_mps: dir * vel,
                acc_l_mps2: dir * acc,
                q_lb: quat_from_euler(0.03, -0.02, self.yaw0),
                omega_lb_b_radps: Vector3::zeros(),
            }
        }
    }

    /// GIVEN the accelerating vehicle and one GPS velocity off by 50 m/s
    /// (the window's reference epoch, or one inside it) WHEN aligning THEN
    /// the outlier is refused and counted and the alignment is as good as
    /// without it.
    #[test]
    fn a_gps_velocity_outlier_is_refused_not_aligned_to() {
        for (spike_epoch, counted) in [(1u64, 1), (2, 2), (4, 1)] {
            let origin = Geodetic::from_degrees(47.0, 8.0, 500.0);
            let truth = TruthModel::new(Accelerate { yaw0: 1.0 }, origin, true);
            let mut al = MotionAligner::new(3.0);
            let g = normal_gravity_mps2(origin.lat_rad, origin.h_m);
            let mut done = None;
            for i in 0..1000u64 {
                al.push_increment(&truth.increment(i * 10_000, (i + 1) * 10_000));
                if (i + 1) % 20 == 0 {
                    let t = (i + 1) * 10_000 - 50_000;
                    let mut v = truth.at(t as f64 * 1e-6).vel_ned_mps;
                    if (i + 1) / 20 == spike_epoch {
                        v.y += 50.0;
                    }
                    if let Some(a) = al.push_gps_velocity(t, &v, g) {
                        done = Some(a);
                        break;
                    }
                }
            }
            let a = done.expect("alignment completes");
            let err = attitude_error_angle(&truth.at(a.t_us as f64 * 1e-6).q_nb, &a.q_nb);
            assert!(
                err < 0.5f64.to_radians(),
                "spike at epoch {spike_epoch}: error {}°",
                err.to_degrees()
            );
            assert!(a.residual_mps < 0.1, "residual {} m/s", a.residual_mps);
            assert_eq!(al.outliers(), counted, "spike at epoch {spike_epoch}");
        }
    }

    /// The restart probe's drive: a 200 m figure-eight at Ω 0.06 rad/s
    /// (about 12 m/s), where the acceleration turns slowly on the loops.
    fn figure_eight(yaw0: f64) -> FigureEight {
        FigureEight {
            yaw0,
            radius_m: 200.0,
            rate_radps: 0.06,
        }
    }

    /// An increment with residual biases `bg` (rad/s) and `ba` (m/s²) left
    /// in it: what the aligner sees when the compensation is off by them.
    fn biased(inc: &ImuIncrement, bg: &Vector3<f64>, ba: &Vector3<f64>) -> ImuIncrement {
        let dt = inc.dt_s();
        ImuIncrement {
            dtheta_rad: inc.dtheta_rad + bg * dt,
            dvel_mps: inc.dvel_mps + ba * dt,
            ..*inc
        }
    }

    /// GIVEN the figure-eight's increments, a reference epoch (the re-base)
    /// a third of the way WHEN a bias ±ε is left in them THEN the
    /// integrated specific force and the frozen frame's tilt change as the
    /// accumulated Jacobians say, within 1e-6 relative (central
    /// differences): by `−J ε` and `+G ε`, the Jacobians being those of the
    /// true value with respect to a bias taken out.
    #[test]
    fn the_bias_jacobians_match_finite_differences() {
        let origin = Geodetic::from_degrees(47.0, 8.0, 400.0);
        let truth = TruthModel::new(figure_eight(0.7), origin, true);
        let g = normal_gravity_mps2(origin.lat_rad, origin.h_m);
        let run = |bg: Vector3<f64>, ba: Vector3<f64>| {
            let mut al = MotionAligner::new(1e9);
            for i in 0..1200u64 {
                let t0 = 20_000_000 + i * 5_000;
                al.push_increment(&biased(&truth.increment(t0, t0 + 5_000), &bg, &ba));
                if i == 400 {
                    let v = truth.at((t0 + 5_000) as f64 * 1e-6).vel_ned_mps;
                    assert!(al.push_gps_velocity(t0 + 5_000, &v, g).is_none());
                }
            }
            al
        };
        let nominal = run(Vector3::zeros(), Vector3::zeros());
        for k in 0..6 {
            let eps = if k < 3 { 1e-5 } else { 1e-4 };
            let mut d = SVector::<f64, 6>::zeros();
            d[k] = eps;
            let plus = run(d.fixed_rows::<3>(0).into(), d.fixed_rows::<3>(3).into());
            let minus = run(-d.fixed_rows::<3>(0), -d.fixed_rows::<3>(3));
            let du = (plus.head.u_b0 - minus.head.u_b0) / (2.0 * eps);
            let j = -if k < 3 {
                nominal.head.jg_b0.column(k).into_owned()
            } else {
                nominal.head.ja_b0.column(k - 3).into_owned()
            };
            assert!(
                (du - j).norm() <= 1e-6 * j.norm(),
                "∂u/∂β[{k}]: finite differences {du:?}, Jacobian {j:?}"
            );
            if k < 3 {
                // The true frame is tilted by δφ = −G β_g from the one
                // integrated (left perturbation, in b0): this one by +G ε.
                let tilt = |a: &MotionAligner| {
                    crate::attitude::rotation_vector_from_quat(
                        &(a.head.q_b0b * nominal.head.q_b0b.inverse()),
                    )
                };
                let dphi = (tilt(&plus) - tilt(&minus)) / (2.0 * eps);
                let gk = nominal.head.g_b0.column(k).into_owned();
                assert!(
                    (dphi - gk).norm() <= 1e-6 * gk.norm(),
                    "∂φ/∂β_g[{k}]: finite differences {dphi:?}, −G {gk:?}"
                );
            }
        }
    }

    /// GIVEN the figure-eight with a consumer IMU's residual biases (gyro
    /// 0.3 / −0.2 / 0.25 °/s, accelerometer 0.08 / −0.05 / 0.1 m/s²: no
    /// calibration after a restart) WHEN aligning from eight points on its
    /// loops THEN plain Wahba misses by tens of degrees while its misfit
    /// says a few; the bias-aware solve misses less, and never by more than
    /// three of its own heading 1σ.
    #[test]
    fn with_bias_priors_the_alignment_is_honest_about_residual_biases() {
        let origin = Geodetic::from_degrees(47.0, 8.0, 400.0);
        let truth = TruthModel::new(figure_eight(-0.4), origin, true);
        let g = normal_gravity_mps2(origin.lat_rad, origin.h_m);
        let bg = Vector3::new(0.3, -0.2, 0.25).map(f64::to_radians);
        let ba = Vector3::new(0.08, -0.05, 0.1);
        let align = |t_start_s: f64, priors: bool| {
            let mut al = MotionAligner::new(3.0);
            if priors {
                al = al
                    .with_bias_priors(0.5f64.to_radians(), 0.3)
                    .with_heading_sigma_limit(25f64.to_radians())
                    .with_windows_s(WINDOW_S, 15.0);
            }
            let k0 = (t_start_s * 200.0) as u64;
            for k in k0..k0 + 12_000 {
                let (t0, t1) = (k * 5_000, (k + 1) * 5_000);
                al.push_increment(&biased(&truth.increment(t0, t1), &bg, &ba));
                if t1 % 200_000 == 0 {
                    let tv = t1 - 200_000;
                    let v = truth.at(tv as f64 * 1e-6).vel_ned_mps;
                    if let Some(a) = al.push_gps_velocity(tv, &v, g) {
                        let (_, _, y) = euler_from_quat(&a.q_nb);
                        let (_, _, yt) = euler_from_quat(&truth.at(a.t_us as f64 * 1e-6).q_nb);
                        let e = (y - yt + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                            - std::f64::consts::PI;
                        return (e.abs(), a);
                    }
                }
            }
            panic!("no alignment from {t_start_s} s");
        };
        let (mut plain, mut aware) = (Vec::new(), Vec::new());
        for k in 0..8 {
            let t = 8.0 + 12.0 * k as f64;
            let (e, a) = align(t, false);
            plain.push(e);
            let (e2, a2) = align(t, true);
            let s = a2.heading_sigma_rad.expect("a 1σ with bias priors");
            assert!(
                e2 <= 3.0 * s,
                "from {t} s: {:.1}° off against a 1σ of {:.1}°",
                e2.to_degrees(),
                s.to_degrees()
            );
            eprintln!(
                "from {t} s: plain {:.1}° (misfit {:.3} m/s over {:.1}), bias-aware {:.1}° (1σ {:.1}°)",
                e.to_degrees(),
                a.residual_mps,
                a.horizontal_dv_mps,
                e2.to_degrees(),
                s.to_degrees()
            );
            aware.push(e2);
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            0.5 * (v[3] + v[4])
        };
        let (mp, ma) = (median(&mut plain), median(&mut aware));
        assert!(ma < mp, "median error: bias-aware {ma} rad, plain {mp} rad");
    }

    /// GIVEN the figure-eight with the residual biases of the test above
    /// and an extended window (excited, its heading 1σ not yet 25°) WHEN
    /// one GPS velocity comes with a 6 m/s vertical glitch — the length of
    /// the velocity change (gravity's integral in it) 6 m/s off, inside the
    /// allowance for unsolved biases after 7 s (2 m/s + 2 % + 0.9 m/s² · t)
    /// THEN the window's own bias solve refuses it, counted, and the
    /// alignment is what it is without the glitch.
    #[test]
    fn in_an_extended_window_a_gps_velocity_is_tested_against_the_solved_biases() {
        let origin = Geodetic::from_degrees(47.0, 8.0, 400.0);
        let truth = TruthModel::new(figure_eight(-0.4), origin, true);
        let g = normal_gravity_mps2(origin.lat_rad, origin.h_m);
        let bg = Vector3::new(0.3, -0.2, 0.25).map(f64::to_radians);
        let ba = Vector3::new(0.08, -0.05, 0.1);
        // Returns the heading error, rad, the outliers counted, and whether
        // the spike went in (`spike`: 6 m/s down at the second epoch after
        // the window became excited).
        let align = |t_start_s: f64, spike: bool| {
            let mut al = MotionAligner::new(3.0)
                .with_bias_priors(0.5f64.to_radians(), 0.3)
                .with_heading_sigma_limit(25f64.to_radians())
                .with_windows_s(WINDOW_S, 15.0);
            let k0 = (t_start_s * 200.0) as u64;
            let mut excited_epochs = 0;
            let mut spiked = false;
            for k in k0..k0 + 12_000 {
                let (t0, t1) = (k * 5_000, (k + 1) * 5_000);
                al.push_increment(&biased(&truth.increment(t0, t1), &bg, &ba));
                if t1 % 200_000 == 0 {
                    let tv = t1 - 200_000;
                    let mut v = truth.at(tv as f64 * 1e-6).vel_ned_mps;
                    if al.excited {
                        excited_epochs += 1;
                    }
                    if spike && excited_epochs == 2 {
                        v.z += 6.0;
                        spiked = true;
                    }
                    if let Some(a) = al.push_gps_velocity(tv, &v, g) {
                        let (_, _, y) = euler_from_quat(&a.q_nb);
                        let (_, _, yt) = euler_from_quat(&truth.at(a.t_us as f64 * 1e-6).q_nb);
                        let e = (y - yt + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                            - std::f64::consts::PI;
                        return (e.abs(), al.outliers(), spiked);
                    }
                }
            }
            panic!("no alignment from {t_start_s} s");
        };
        let mut tested = 0;
        for k in 0..8 {
            let t = 8.0 + 12.0 * k as f64;
            let (e0, n0, _) = align(t, false);
            let (e1, n1, spiked) = align(t, true);
            if !spiked {
                continue; // this start never needed an extended window
            }
            tested += 1;
            eprintln!(
                "from {t} s: {:.2}° clean, {:.2}° with the spike; outliers {n0} → {n1}",
                e0.to_degrees(),
                e1.to_degrees()
            );
            assert_eq!(n1, n0 + 1, "from {t} s: the spike counted as an outlier");
            // (One pair fewer: the same alignment to a tenth of a degree.)
            assert!(
                (e1 - e0).abs() < 0.25f64.to_radians(),
                "from {t} s: {e1} vs {e0} rad"
            );
        }
        assert!(tested >= 2, "{tested} starts went into an extended window");
    }

    #[test]
    fn aligns_from_any_heading_with_perfect_sensors() {
        for k in 0..12 {
            let yaw0 = -3.1 + 0.52 * k as f64;
            let origin = Geodetic::from_degrees(47.0, 8.0, 500.0);
            let truth = TruthModel::new(Accelerate { yaw0 }, origin, true);
            let mut al = MotionAligner::new(3.0);
            let g = normal_gravity_mps2(origin.lat_rad, origin.h_m);
            let mut done = None;
            for i in 0..1000u64 {
                let inc = truth.increment(i * 10_000, (i + 1) * 10_000);
                al.push_increment(&inc);
                if (i + 1) % 20 == 0 {
                    let t = (i + 1) * 10_000 - 50_000; // GPS valid 50 ms in the past
                    let v = truth.at(t as f64 * 1e-6).vel_ned_mps;
                    if let Some(a) = al.push_gps_velocity(t, &v, g) {
                        done = Some(a);
                        break;
                    }
                }
            }
            let a = done.expect("alignment completes");
            let tr = truth.at(a.t_us as f64 * 1e-6);
            let err = attitude_error_angle(&tr.q_nb, &a.q_nb);
            let (_, _, yaw) = euler_from_quat(&a.q_nb);
            assert!(
                err < 0.5f64.to_radians(),
                "yaw0 {yaw0}: error {} deg (yaw {yaw})",
                err.to_degrees()
            );
        }
    }
}
