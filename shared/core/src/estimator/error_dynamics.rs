//! The error model: the paper's nonlinear equations (1)–(2) over one
//! covariance interval, and their small-angle linearisation (the baseline).
//!
//! Over a covariance interval the strapdown runs many IMU steps; the
//! [`Segment`] accumulates what the error equations need from them — the
//! nominal navigation-frame specific-force increment and the DCM-weighted
//! sums that map sensor errors into the navigation frame — so the error state
//! is propagated once per interval at no loss of the per-step geometry.
//!
//! With `Δλ = exp(φ/2)` (true = `Δλ ∘` computed), `e_g`, `e_a` the remaining
//! gyro and accelerometer errors (computed − true) and `Â` the computed
//! body → NED DCM, the exact equations are
//!
//! ```text
//! (1)  Δλ̇ = −½ Δλ ∘ (Â e_g Âᵀ)            →  Δλ⁺ = R_in(Δλ) ∘ exp(−½ ∫Â e_g dt)
//! (2)  δv̇ = (ΔA(Δλ) − I) Â f̂ − ΔA(Δλ) Â e_a + δg − (2ω_ie + ω_en) × δv
//!      δṗ = δv
//! ```
//!
//! with the full rotation matrix `ΔA(Δλ)`. The linear baseline replaces
//! `ΔA − I` by `[φ×]` and drops `ΔA` in front of `e_a`.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x6, Vector3};

use super::layout::{Block, StateLayout};
use crate::attitude::{quat_from_rotation_vector, rotation_vector_from_quat, skew};

/// Sensor-error map for misalignment: `M ω = Ω(ω) m` with
/// `m = (m01, m02, m10, m12, m20, m21)`.
pub fn misalignment_map(w: &Vector3<f64>) -> Matrix3x6<f64> {
    Matrix3x6::new(
        w.y, w.z, 0.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, w.x, w.z, 0.0, 0.0, //
        0.0, 0.0, 0.0, 0.0, w.x, w.y,
    )
}

/// What the error equations need from the strapdown over one interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Length of the interval, s.
    pub dt_s: f64,
    /// `Σ Â Δv_sf`: nominal NED specific-force velocity increment, m/s.
    pub dv_n_mps: Vector3<f64>,
    /// `Σ Â T`: maps a constant body-frame rate (bias) into NED, s.
    pub c_dt: Matrix3<f64>,
    /// `Σ Â diag(Δθ)`: maps gyro scale-factor errors into NED angle, rad.
    pub c_dtheta: Matrix3<f64>,
    /// `Σ Â diag(Δv)`: maps accelerometer scale errors into NED velocity, m/s.
    pub c_dvel: Matrix3<f64>,
    /// `Σ Â Ω(Δθ)`: maps gyro misalignment into NED angle, rad.
    pub c_mis_theta: Matrix3x6<f64>,
    /// `Σ Â Ω(Δv)`: maps accelerometer misalignment into NED velocity, m/s.
    pub c_mis_vel: Matrix3x6<f64>,
    /// NED-frame rotation rate `ω_in = ω_ie + ω_en` (mean), rad/s.
    pub w_in: Vector3<f64>,
    /// Coriolis rate `2ω_ie + ω_en` (mean), rad/s.
    pub w_cor: Vector3<f64>,
    /// Vertical gravity gradient `2γ/R` (mean), 1/s².
    pub gravity_gradient: f64,
}

impl Default for Segment {
    fn default() -> Self {
        Self {
            dt_s: 0.0,
            dv_n_mps: Vector3::zeros(),
            c_dt: Matrix3::zeros(),
            c_dtheta: Matrix3::zeros(),
            c_dvel: Matrix3::zeros(),
            c_mis_theta: Matrix3x6::zeros(),
            c_mis_vel: Matrix3x6::zeros(),
            w_in: Vector3::zeros(),
            w_cor: Vector3::zeros(),
            gravity_gradient: 0.0,
        }
    }
}

impl Segment {
    /// Adds one strapdown step: `c_bn` the computed DCM at the step, the
    /// compensated increments `dtheta` (rad) and `dvel` (m/s) over `dt_s`,
    /// the frame rates (rad/s) and the gravity gradient (1/s²).
    #[allow(clippy::too_many_arguments)]
    pub fn add_step(
        &mut self,
        c_bn: &Matrix3<f64>,
        dtheta: &Vector3<f64>,
        dvel: &Vector3<f64>,
        dt_s: f64,
        w_in: &Vector3<f64>,
        w_cor: &Vector3<f64>,
        gravity_gradient: f64,
        with_misalignment: bool,
    ) {
        let t_old = self.dt_s;
        self.dt_s += dt_s;
        let blend = if self.dt_s > 0.0 {
            dt_s / self.dt_s
        } else {
            1.0
        };
        self.w_in += (w_in - self.w_in) * blend;
        self.w_cor += (w_cor - self.w_cor) * blend;
        self.gravity_gradient += (gravity_gradient - self.gravity_gradient) * blend;
        let _ = t_old;
        self.dv_n_mps += c_bn * dvel;
        self.c_dt += c_bn * dt_s;
        for j in 0..3 {
            let col = c_bn.column(j);
            let mut d = self.c_dtheta.column_mut(j);
            d += col * dtheta[j];
            let mut d = self.c_dvel.column_mut(j);
            d += col * dvel[j];
        }
        if with_misalignment {
            self.c_mis_theta += c_bn * misalignment_map(dtheta);
            self.c_mis_vel += c_bn * misalignment_map(dvel);
        }
    }
}

/// The sensor-error part of the state mapped into NED over the segment:
/// (angle error ∫Â e_g dt, rad; velocity error ∫Â e_a dt, m/s).
fn sensor_errors_ned(
    layout: &StateLayout,
    seg: &Segment,
    x: &DVector<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let v3 = |b: Block| {
        layout
            .offset(b)
            .map(|o| Vector3::new(x[o], x[o + 1], x[o + 2]))
    };
    // Sensor-parameter errors are true − estimated, so the remaining sensor
    // error e = computed − true = δb + diag(ω) δs + δM ω (first order in the
    // small sensor errors; the attitude error stays exact).
    let mut th = Vector3::zeros();
    let mut dv = Vector3::zeros();
    if let Some(b) = v3(Block::GyroBias) {
        th += seg.c_dt * b;
    }
    if let Some(b) = v3(Block::AccelBias) {
        dv += seg.c_dt * b;
    }
    if let Some(b) = v3(Block::GyroBiasInRun) {
        th += seg.c_dt * b;
    }
    if let Some(b) = v3(Block::AccelBiasInRun) {
        dv += seg.c_dt * b;
    }
    if let Some(s) = v3(Block::GyroScale) {
        th += seg.c_dtheta * s;
    }
    if let Some(s) = v3(Block::AccelScale) {
        dv += seg.c_dvel * s;
    }
    if let Some(o) = layout.offset(Block::GyroMisalignment) {
        th += seg.c_mis_theta * x.fixed_rows::<6>(o);
    }
    if let Some(o) = layout.offset(Block::AccelMisalignment) {
        dv += seg.c_mis_vel * x.fixed_rows::<6>(o);
    }
    (th, dv)
}

/// A first-order Gauss–Markov process's decay `e^{−t/τ}` over `t_s` (s)
/// for correlation time `tau_s` (s); 1 for τ ≤ 0 or ∞ (a random constant
/// or walk).
pub fn markov_decay(t_s: f64, tau_s: f64) -> f64 {
    if tau_s > 0.0 && tau_s.is_finite() {
        (-t_s / tau_s).exp()
    } else {
        1.0
    }
}

/// Gauss–Markov decay of the bias errors over the segment.
#[derive(Debug, Clone, Copy)]
pub struct BiasDecay {
    /// `e^{−T/τ_g}`.
    pub gyro: f64,
    /// `e^{−T/τ_a}`.
    pub accel: f64,
    /// `e^{−T/τ}` of the GPS position error.
    pub gps: f64,
    /// `e^{−T/τ_g}` of the gyro bias's in-run part (`states.in_run_bias`).
    pub gyro_in_run: f64,
    /// `e^{−T/τ_a}` of the accelerometer bias's in-run part.
    pub accel_in_run: f64,
}

impl BiasDecay {
    /// No decay at all (every factor 1).
    pub const NONE: Self = Self {
        gyro: 1.0,
        accel: 1.0,
        gps: 1.0,
        gyro_in_run: 1.0,
        accel_in_run: 1.0,
    };
}

/// Propagates one error-state vector through the exact nonlinear equations
/// (1)–(2) over the segment.
pub fn propagate_nonlinear(
    layout: &StateLayout,
    seg: &Segment,
    decay: BiasDecay,
    x: &DVector<f64>,
) -> DVector<f64> {
    let mut y = x.clone();
    let t = seg.dt_s;
    let phi = Vector3::new(x[0], x[1], x[2]);
    let dv = Vector3::new(x[3], x[4], x[5]);
    let dp = Vector3::new(x[6], x[7], x[8]);
    let (e_th, e_dv) = sensor_errors_ned(layout, seg, x);

    // (1): Δλ⁺ = R_in ∘ Δλ ∘ exp(−½ ∫Â e_g) — the frame rotation turns the
    // error rotation vector by −ω_in T; the gyro error enters on the right.
    let dq = quat_from_rotation_vector(&phi);
    let r_in = quat_from_rotation_vector(&(-seg.w_in * t));
    let dq_rot = r_in * dq * r_in.inverse();
    let dq_new = dq_rot * quat_from_rotation_vector(&(-e_th));
    let phi_new = rotation_vector_from_quat(&dq_new);

    // (2) with the full rotation ΔA(Δλ), evaluated at mid-interval.
    let dq_mid = dq_rot * quat_from_rotation_vector(&(-0.5 * e_th));
    let da = dq_mid.to_rotation_matrix().into_inner();
    let dv_new = dv + (da - Matrix3::identity()) * seg.dv_n_mps - da * e_dv
        + Vector3::new(0.0, 0.0, seg.gravity_gradient * dp.z) * t
        - seg.w_cor.cross(&dv) * t;
    let dp_new = dp + 0.5 * (dv + dv_new) * t;

    y.fixed_rows_mut::<3>(0).copy_from(&phi_new);
    y.fixed_rows_mut::<3>(3).copy_from(&dv_new);
    y.fixed_rows_mut::<3>(6).copy_from(&dp_new);
    for (b, d) in [
        (Block::GyroBias, decay.gyro),
        (Block::AccelBias, decay.accel),
        (Block::GyroBiasInRun, decay.gyro_in_run),
        (Block::AccelBiasInRun, decay.accel_in_run),
    ] {
        if let Some(r) = layout.range(b) {
            for i in r {
                y[i] *= d;
            }
        }
    }
    for (b, i, k) in bias_rate_coupling(layout, t) {
        y[b] += k * x[i];
    }
    y
}

/// Two-loop's drift-rate states: (bias index, rate index, gain) with
/// `δb⁺ = … + T δṙ`. The rate's effect inside the segment (½ δṙ T² on the
/// sensor error, 1e-3 of the bias term at T = 0.25 s) is left to the
/// next segment's bias, in both models alike. (No allocation: it runs for
/// every sigma point.)
fn bias_rate_coupling(
    layout: &StateLayout,
    t: f64,
) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
    [
        (Block::GyroBias, Block::GyroBiasRate),
        (Block::AccelBias, Block::AccelBiasRate),
    ]
    .into_iter()
    .filter_map(move |(bias, rate)| Some((layout.offset(bias)?, layout.offset(rate)?)))
    .flat_map(move |(b, r)| (0..3).map(move |k| (b + k, r + k, t)))
}

/// The linearised transition matrix `F = ∂f/∂x` at `x = 0` (the baseline's
/// model; also the Jacobian of [`propagate_nonlinear`] at zero error).
pub fn transition_matrix(layout: &StateLayout, seg: &Segment, decay: BiasDecay) -> DMatrix<f64> {
    let n = layout.dim();
    let t = seg.dt_s;
    let mut f = DMatrix::<f64>::identity(n, n);
    // Attitude: φ⁺ = R_in φ − ∫Â e_g, R_in = exp(−[ω_in T ×]).
    let r_in = quat_from_rotation_vector(&(-seg.w_in * t))
        .to_rotation_matrix()
        .into_inner();
    f.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_in);
    // Velocity: δv⁺ = δv + [φ_mid×] Σ Âf̂ − ∫Â e_a + G δp T − [w_cor×] δv T,
    // with φ_mid = R_in φ − ½ ∫Â e_g.
    let fv = skew(&seg.dv_n_mps); // [φ×] a = −[a×] φ
    let f_vphi = -fv * r_in;
    f.fixed_view_mut::<3, 3>(3, 0).copy_from(&f_vphi);
    let f_vv = Matrix3::identity() - skew(&seg.w_cor) * t;
    f.fixed_view_mut::<3, 3>(3, 3).copy_from(&f_vv);
    let mut f_vp = Matrix3::zeros();
    f_vp[(2, 2)] = seg.gravity_gradient * t;
    f.fixed_view_mut::<3, 3>(3, 6).copy_from(&f_vp);

    // Sensor-error columns: angle map A_g (∂∫Âe_g/∂x = −map) and velocity map.
    let mut sensor = |b: Block, att_map: Option<DMatrix<f64>>, vel_map: Option<DMatrix<f64>>| {
        if let Some(o) = layout.offset(b) {
            let d = b.dim();
            if let Some(m) = att_map {
                // e_th = m x and φ⁺ = … − e_th.
                f.view_mut((0, o), (3, d)).copy_from(&(-&m));
                // δv⁺ gets −[Σ Âf̂ ×] φ_mid with φ_mid ∋ −½ e_th = −½ m x.
                let dvm = fv * &m * 0.5;
                let mut blk = f.view_mut((3, o), (3, d));
                blk += &dvm;
            }
            if let Some(m) = vel_map {
                // δv⁺ gets −e_dv = −m x.
                let mut blk = f.view_mut((3, o), (3, d));
                blk -= &m;
            }
        }
    };
    let dyn3 = |m: &Matrix3<f64>| DMatrix::from_column_slice(3, 3, m.as_slice());
    let dyn36 = |m: &Matrix3x6<f64>| DMatrix::from_column_slice(3, 6, m.as_slice());
    sensor(Block::GyroBias, Some(dyn3(&seg.c_dt)), None);
    sensor(Block::AccelBias, None, Some(dyn3(&seg.c_dt)));
    sensor(Block::GyroBiasInRun, Some(dyn3(&seg.c_dt)), None);
    sensor(Block::AccelBiasInRun, None, Some(dyn3(&seg.c_dt)));
    sensor(Block::GyroScale, Some(dyn3(&seg.c_dtheta)), None);
    sensor(Block::AccelScale, None, Some(dyn3(&seg.c_dvel)));
    sensor(Block::GyroMisalignment, Some(dyn36(&seg.c_mis_theta)), None);
    sensor(Block::AccelMisalignment, None, Some(dyn36(&seg.c_mis_vel)));

    // Position: δp⁺ = δp + ½ (δv + δv⁺) T.
    let vel_rows = f.rows(3, 3).clone_owned();
    for c in 0..n {
        for r in 0..3 {
            let from_v = if c == 3 + r { 1.0 } else { 0.0 };
            f[(6 + r, c)] =
                if c == 6 + r { 1.0 } else { 0.0 } + 0.5 * t * (from_v + vel_rows[(r, c)]);
        }
    }
    // Gauss–Markov decay.
    for (b, d) in [
        (Block::GyroBias, decay.gyro),
        (Block::AccelBias, decay.accel),
        (Block::GyroBiasInRun, decay.gyro_in_run),
        (Block::AccelBiasInRun, decay.accel_in_run),
    ] {
        if let Some(r) = layout.range(b) {
            for i in r {
                f[(i, i)] = d;
            }
        }
    }
    for (b, i, k) in bias_rate_coupling(layout, t) {
        f[(b, i)] = k;
    }
    f
}

/// Propagates with the linearised model: `x⁺ = F x`.
pub fn propagate_linear(f: &DMatrix<f64>, x: &DVector<f64>) -> DVector<f64> {
    f * x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::quat_from_euler;
    use crate::estimator::layout::StateSelection;

    fn segment(misalignment: bool) -> Segment {
        // A turning, accelerating interval of 0.1 s in 10 steps.
        let mut seg = Segment::default();
        for k in 0..10 {
            let q = quat_from_euler(0.1 + 0.01 * k as f64, -0.05, 1.0 + 0.03 * k as f64);
            let c = q.to_rotation_matrix().into_inner();
            seg.add_step(
                &c,
                &Vector3::new(0.002, -0.001, 0.003),
                &Vector3::new(0.3, 0.1, -0.98),
                0.01,
                &Vector3::new(5e-5, 1e-6, -5e-5),
                &Vector3::new(1e-4, 2e-6, -1e-4),
                3.1e-6,
                misalignment,
            );
        }
        seg
    }

    fn full_layout() -> StateLayout {
        StateLayout::new(&StateSelection {
            scale_factors: true,
            misalignment: true,
            lever_arm: true,
            latencies: true,
            gps_bias: true,
            bias_rates: true,
            in_run_bias: true,
        })
    }

    #[test]
    fn linear_transition_matches_finite_differences_of_nonlinear_model() {
        for layout in [
            StateLayout::new(&StateSelection::core_only()),
            full_layout(),
        ] {
            let seg = segment(true);
            let decay = BiasDecay {
                gyro: 0.99,
                accel: 0.98,
                gps: 0.97,
                gyro_in_run: 0.96,
                accel_in_run: 0.95,
            };
            let f = transition_matrix(&layout, &seg, decay);
            let n = layout.dim();
            let x0 = DVector::zeros(n);
            let mut worst = 0.0f64;
            for j in 0..n {
                let h = 1e-6;
                let mut xp = x0.clone();
                xp[j] += h;
                let mut xm = x0.clone();
                xm[j] -= h;
                let col = (propagate_nonlinear(&layout, &seg, decay, &xp)
                    - propagate_nonlinear(&layout, &seg, decay, &xm))
                    / (2.0 * h);
                for i in 0..n {
                    let scale = f[(i, j)].abs().max(col[i].abs()).max(1e-3);
                    worst = worst.max((f[(i, j)] - col[i]).abs() / scale);
                }
            }
            println!("n = {n}: worst relative Jacobian mismatch {worst:.2e}");
            assert!(worst < 1e-6, "Jacobian mismatch {worst}");
        }
    }

    #[test]
    fn large_attitude_error_uses_the_full_rotation() {
        // A 90° heading error rotates the whole specific-force increment: the
        // velocity error is (ΔA − I) Σ Âf̂, far from the small-angle [φ×] Σ Âf̂.
        let layout = StateLayout::new(&StateSelection::core_only());
        let mut seg = Segment::default();
        let c = Matrix3::identity();
        seg.add_step(
            &c,
            &Vector3::zeros(),
            &Vector3::new(1.0, 0.0, 0.0),
            0.5,
            &Vector3::zeros(),
            &Vector3::zeros(),
            0.0,
            false,
        );
        let mut x = DVector::zeros(15);
        x[2] = std::f64::consts::FRAC_PI_2;
        let decay = BiasDecay::NONE;
        let y = propagate_nonlinear(&layout, &seg, decay, &x);
        // ΔA = Rz(90°): (ΔA − I)[1,0,0] = [−1, 1, 0].
        assert!(
            (y[3] + 1.0).abs() < 1e-12 && (y[4] - 1.0).abs() < 1e-12,
            "{} {}",
            y[3],
            y[4]
        );
        let lin = propagate_linear(&transition_matrix(&layout, &seg, decay), &x);
        assert!((lin[4] - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && lin[3].abs() < 1e-12);
    }

    #[test]
    fn attitude_error_equation_matches_paper_eq1_integrated_finely() {
        // Integrate Δλ̇ = −½ Δλ ∘ (λ̂ ∘ e_g ∘ λ̂*) with tiny Euler steps for a
        // large initial error and compare with the segment propagation.
        let layout = StateLayout::new(&StateSelection::core_only());
        let bias = Vector3::new(0.01, -0.02, 0.015); // gyro bias error, rad/s
        let mut seg = Segment::default();
        let steps = 1000;
        let dt = 1e-3;
        let mut dq = quat_from_rotation_vector(&Vector3::new(0.4, -0.9, 1.5));
        for k in 0..steps {
            let q_hat = quat_from_euler(0.2, 0.1, 0.5 + 1e-3 * k as f64);
            let c = q_hat.to_rotation_matrix().into_inner();
            seg.add_step(
                &c,
                &Vector3::zeros(),
                &Vector3::zeros(),
                dt,
                &Vector3::zeros(),
                &Vector3::zeros(),
                0.0,
                false,
            );
            // e_g = computed − true = δb (δb = true − estimated = bias).
            let e_n = q_hat * bias;
            let half = nalgebra::Quaternion::from_imag(e_n * (-0.5 * dt));
            let d = dq.quaternion() * half;
            dq = nalgebra::UnitQuaternion::new_normalize(dq.quaternion() + d);
        }
        let mut x = DVector::zeros(15);
        x.fixed_rows_mut::<3>(0)
            .copy_from(&Vector3::new(0.4, -0.9, 1.5));
        x.fixed_rows_mut::<3>(9).copy_from(&bias);
        let y = propagate_nonlinear(&layout, &seg, BiasDecay::NONE, &x);
        let got = quat_from_rotation_vector(&Vector3::new(y[0], y[1], y[2]));
        let err = got.angle_to(&dq);
        println!("eq. (1) segment vs fine integration: {err:.2e} rad");
        assert!(err < 1e-4, "{err}");
    }
}
