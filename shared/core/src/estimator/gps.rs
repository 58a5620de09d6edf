//! GPS position and velocity measurement models (pure functions), fused at
//! the measurement's own time of validity with estimated latencies.
//!
//! The filter's error state refers to the latest IMU time `t`; a GPS solution
//! that arrived at `t_a` is valid at `t_a − L` with `L` the (unknown,
//! estimated) latency, different for position and velocity. The nominal
//! solution at `t_m = t_a − L̂` comes from the state history; the error at
//! `t_m` is mapped from the error at `t` by running the error equations back
//! over `Δt = t − t_m` (a few hundred ms):
//!
//! ```text
//! δv(t_m) = δv − Δt · [(ΔA − I) f̂ⁿ − ΔA Â e_a]        δp(t_m) = δp − Δt δv + ½ Δt² δv̇
//! z_p − ẑ_p = δp(t_m) − v̂(t_m) δL_p + (ΔA − I) Â l̂ + ΔA Â δl + b_gps
//! z_v − ẑ_v = δv(t_m) − â(t_m) δL_v + (ΔA − I) Â (ω̂ × l̂) + Â (ω̂ × δl)
//! ```
//!
//! with the full rotation `ΔA(Δλ)` and the whole accelerometer error
//! `e_a = b + diag(f̂) s + Ω(f̂) m` (the propagation's sensor map: a part
//! left out would act in the propagation but not over Δt, and let the
//! filter tell it from the bias by the delay alone); the Jacobian is exact
//! at the evaluation point and checked against finite differences.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::filter::MeasurementModel;
use super::layout::{Block, StateLayout};
use crate::attitude::quat_from_rotation_vector;

/// The nominal solution at a measurement's time of validity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalAt {
    /// Computed body → NED DCM.
    pub c_bn: Matrix3<f64>,
    /// Computed NED velocity, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Computed NED acceleration relative to the Earth, m/s².
    pub accel_ned_mps2: Vector3<f64>,
    /// Computed NED specific force `Â f̂`, m/s².
    pub specific_force_ned_mps2: Vector3<f64>,
    /// Compensated body rate, rad/s.
    pub omega_b_radps: Vector3<f64>,
    /// Time from the measurement's validity to the filter time, s (≥ 0).
    pub dt_back_s: f64,
}

/// Which parts of a GPS solution are fused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GpsParts {
    /// Fuse the 3-D position.
    pub position: bool,
    /// Fuse the horizontal velocity.
    pub vel_horizontal: bool,
    /// Fuse the vertical velocity.
    pub vel_vertical: bool,
}

/// GPS measurement model for the selected parts: rows are position N, E, D
/// then velocity N, E, D, keeping only the selected ones.
#[derive(Debug, Clone)]
pub struct GpsModel<'a> {
    /// State layout.
    pub layout: &'a StateLayout,
    /// Nominal at the position's time of validity.
    pub pos_at: NominalAt,
    /// Nominal at the velocity's time of validity.
    pub vel_at: NominalAt,
    /// Current lever-arm estimate, body, m.
    pub lever_arm_b_m: Vector3<f64>,
    /// Rows to fuse.
    pub parts: GpsParts,
}

impl GpsModel<'_> {
    fn rows(&self) -> Vec<usize> {
        let mut r = Vec::with_capacity(6);
        if self.parts.position {
            r.extend([0, 1, 2]);
        }
        if self.parts.vel_horizontal {
            r.extend([3, 4]);
        }
        if self.parts.vel_vertical {
            r.push(5);
        }
        r
    }

    /// All six residual components for error state `x`.
    fn predict_all(&self, x: &DVector<f64>) -> [f64; 6] {
        let l = self.layout;
        let v3 = |b: Block| l.offset(b).map(|o| Vector3::new(x[o], x[o + 1], x[o + 2]));
        let s1 = |b: Block| l.offset(b).map(|o| x[o]);
        let phi = Vector3::new(x[0], x[1], x[2]);
        let dv = Vector3::new(x[3], x[4], x[5]);
        let dp = Vector3::new(x[6], x[7], x[8]);
        let da = quat_from_rotation_vector(&phi)
            .to_rotation_matrix()
            .into_inner();
        let ident = Matrix3::identity();
        let accel_err = |at: &NominalAt| -> Vector3<f64> {
            // The whole accelerometer error (bias, scale, misalignment) in
            // NED: leaving any part out tells the filter that part does not
            // act over Δt while the bias does — information it does not have.
            let f_b = at.c_bn.transpose() * at.specific_force_ned_mps2;
            let e = at.c_bn * accel_error_body(l, x, &f_b);
            (da - ident) * at.specific_force_ned_mps2 - da * e
        };
        let dl = v3(Block::LeverArm).unwrap_or_else(Vector3::zeros);

        // Position.
        let a = &self.pos_at;
        let dvdot = accel_err(a);
        let dp_m = dp - a.dt_back_s * dv + 0.5 * a.dt_back_s * a.dt_back_s * dvdot;
        let mut zp = dp_m + (da - ident) * a.c_bn * self.lever_arm_b_m + da * a.c_bn * dl;
        if let Some(b) = v3(Block::GpsPosBias) {
            zp += b;
        }
        if let Some(d) = s1(Block::GpsPosLatency) {
            zp -= a.vel_ned_mps * d;
        }
        // Velocity.
        let a = &self.vel_at;
        let dv_m = dv - a.dt_back_s * accel_err(a);
        let w_l = a.omega_b_radps.cross(&self.lever_arm_b_m);
        let mut zv = dv_m + (da - ident) * a.c_bn * w_l + a.c_bn * a.omega_b_radps.cross(&dl);
        if let Some(d) = s1(Block::GpsVelLatency) {
            zv -= a.accel_ned_mps2 * d;
        }
        [zp.x, zp.y, zp.z, zv.x, zv.y, zv.z]
    }
}

impl MeasurementModel for GpsModel<'_> {
    fn dim(&self) -> usize {
        self.rows().len()
    }

    fn predict(&self, x: &DVector<f64>) -> DVector<f64> {
        let all = self.predict_all(x);
        DVector::from_iterator(self.dim(), self.rows().into_iter().map(|i| all[i]))
    }

    /// Central-difference-free analytic Jacobian at `x`, assembled block by
    /// block; the test checks it against finite differences.
    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let l = self.layout;
        let n = l.dim();
        let phi = Vector3::new(x[0], x[1], x[2]);
        let da = quat_from_rotation_vector(&phi)
            .to_rotation_matrix()
            .into_inner();
        let ident = Matrix3::identity();
        // ∂(ΔA a)/∂φ: ΔA = exp([φ×]); derivative via the right Jacobian
        // of SO(3): ∂(ΔA a)/∂φ = −ΔA [a×] J_r(φ).
        let jr = right_jacobian(&phi);
        let d_rot = |a: &Vector3<f64>| -> Matrix3<f64> { -da * crate::attitude::skew(a) * jr };
        let mut h = DMatrix::<f64>::zeros(6, n);
        let dl = l
            .offset(Block::LeverArm)
            .map(|o| Vector3::new(x[o], x[o + 1], x[o + 2]))
            .unwrap_or_else(Vector3::zeros);
        let f_body = |a: &NominalAt| a.c_bn.transpose() * a.specific_force_ned_mps2;
        // ∂(ΔA Â e)/∂(sensor states) for each accelerometer-error block.
        let sensor_cols = |a: &NominalAt, k: &DMatrix<f64>| -> DMatrix<f64> {
            DMatrix::from_column_slice(3, 3, (da * a.c_bn).as_slice()) * k
        };

        // Position rows.
        let a = &self.pos_at;
        let t = a.dt_back_s;
        let e_n = a.c_bn * accel_error_body(l, x, &f_body(a));
        let d_dvdot_dphi = d_rot(&a.specific_force_ned_mps2) - d_rot(&e_n);
        let mut att = 0.5 * t * t * d_dvdot_dphi
            + d_rot(&(a.c_bn * self.lever_arm_b_m))
            + d_rot(&(a.c_bn * dl));
        h.view_mut((0, 0), (3, 3)).copy_from(&att);
        h.view_mut((0, 3), (3, 3)).copy_from(&(-ident * t));
        h.view_mut((0, 6), (3, 3)).copy_from(&ident);
        for (b, k) in accel_error_blocks(l, &f_body(a)) {
            if let Some(o) = l.offset(b) {
                let c = sensor_cols(a, &k);
                h.view_mut((0, o), (3, b.dim()))
                    .copy_from(&(-0.5 * t * t * c));
            }
        }
        if let Some(o) = l.offset(Block::LeverArm) {
            h.view_mut((0, o), (3, 3)).copy_from(&(da * a.c_bn));
        }
        if let Some(o) = l.offset(Block::GpsPosLatency) {
            h.view_mut((0, o), (3, 1)).copy_from(&(-a.vel_ned_mps));
        }
        if let Some(o) = l.offset(Block::GpsPosBias) {
            h.view_mut((0, o), (3, 3)).copy_from(&ident);
        }
        // Velocity rows.
        let a = &self.vel_at;
        let t = a.dt_back_s;
        let e_n = a.c_bn * accel_error_body(l, x, &f_body(a));
        let w_l = a.omega_b_radps.cross(&self.lever_arm_b_m);
        att = -t * (d_rot(&a.specific_force_ned_mps2) - d_rot(&e_n)) + d_rot(&(a.c_bn * w_l));
        h.view_mut((3, 0), (3, 3)).copy_from(&att);
        h.view_mut((3, 3), (3, 3)).copy_from(&ident);
        for (b, k) in accel_error_blocks(l, &f_body(a)) {
            if let Some(o) = l.offset(b) {
                let c = sensor_cols(a, &k);
                h.view_mut((3, o), (3, b.dim())).copy_from(&(t * c));
            }
        }
        if let Some(o) = l.offset(Block::LeverArm) {
            h.view_mut((3, o), (3, 3))
                .copy_from(&(a.c_bn * crate::attitude::skew(&a.omega_b_radps)));
        }
        if let Some(o) = l.offset(Block::GpsVelLatency) {
            h.view_mut((3, o), (3, 1)).copy_from(&(-a.accel_ned_mps2));
        }
        let rows = self.rows();
        DMatrix::from_fn(rows.len(), n, |r, c| h[(rows[r], c)])
    }
}

/// Accelerometer error in the body frame for error state `x` at body
/// specific force `f_b` (m/s²): `b + diag(f_b) s + Ω(f_b) m`, m/s² — the
/// same sensor map the propagation uses.
fn accel_error_body(l: &StateLayout, x: &DVector<f64>, f_b: &Vector3<f64>) -> Vector3<f64> {
    let mut e = Vector3::zeros();
    for (b, k) in accel_error_blocks(l, f_b) {
        if let Some(o) = l.offset(b) {
            e += k * x.rows(o, b.dim());
        }
    }
    e
}

/// The accelerometer-error blocks present in `l` with their maps from the
/// block's states to the body-frame error at specific force `f_b`.
fn accel_error_blocks(l: &StateLayout, f_b: &Vector3<f64>) -> Vec<(Block, DMatrix<f64>)> {
    let mut out = Vec::with_capacity(3);
    if l.has(Block::AccelBias) {
        out.push((Block::AccelBias, DMatrix::identity(3, 3)));
    }
    if l.has(Block::AccelScale) {
        out.push((
            Block::AccelScale,
            DMatrix::from_diagonal(&DVector::from_column_slice(f_b.as_slice())),
        ));
    }
    if l.has(Block::AccelMisalignment) {
        let m = super::error_dynamics::misalignment_map(f_b);
        out.push((
            Block::AccelMisalignment,
            DMatrix::from_column_slice(3, 6, m.as_slice()),
        ));
    }
    out
}

/// Right Jacobian of SO(3) at rotation vector `φ`:
/// `J_r = I − (1 − cos θ)/θ² [φ×] + (θ − sin θ)/θ³ [φ×]²`.
pub fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let k = crate::attitude::skew(phi);
    let (a, b) = if th2 < 1e-8 {
        (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
    } else {
        let th = th2.sqrt();
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    Matrix3::identity() - a * k + b * k * k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::quat_from_euler;
    use crate::estimator::layout::StateSelection;

    /// GIVEN a nominal at a steady specific force (level flight, f_b =
    /// (0.5, 0, −9.8) m/s²) and three error states that give the same body
    /// accelerometer error — a bias, a scale-factor error, a misalignment
    /// (f_z read on x) — WHEN the measurement is mapped back to its time of
    /// validity THEN all three predict the same residual: the sensor cannot
    /// tell them apart, so neither may the back-mapping (it once carried
    /// only the bias, which let the filter "learn" the misalignment in
    /// straight flight from the delay alone).
    #[test]
    fn every_accelerometer_error_maps_back_alike() {
        let layout = StateLayout::new(&StateSelection::default());
        let c_bn = quat_from_euler(0.0, 0.05, 1.2)
            .to_rotation_matrix()
            .into_inner();
        let f_b = Vector3::new(0.5, 0.0, -9.8);
        let at = |dt: f64| NominalAt {
            c_bn,
            vel_ned_mps: Vector3::new(12.0, 16.0, 0.0),
            accel_ned_mps2: Vector3::zeros(),
            specific_force_ned_mps2: c_bn * f_b,
            omega_b_radps: Vector3::zeros(),
            dt_back_s: dt,
        };
        let model = GpsModel {
            layout: &layout,
            pos_at: at(0.15),
            vel_at: at(0.25),
            lever_arm_b_m: Vector3::zeros(),
            parts: GpsParts {
                position: true,
                vel_horizontal: true,
                vel_vertical: true,
            },
        };
        let n = layout.dim();
        let x_with = |b: Block, k: usize, v: f64| {
            let mut x = DVector::zeros(n);
            x[layout.offset(b).expect("default layout") + k] = v;
            x
        };
        let e = 0.02; // body-x accelerometer error, m/s²
        let by_bias = model.predict(&x_with(Block::AccelBias, 0, e));
        let by_scale = model.predict(&x_with(Block::AccelScale, 0, e / f_b.x));
        // m02 (order m01, m02, …) reads f_z on x.
        let by_mis = model.predict(&x_with(Block::AccelMisalignment, 1, e / f_b.z));
        println!("residual by bias {:?}", by_bias.as_slice());
        assert!(by_bias.norm() > 1e-3, "the error must show: {by_bias}");
        assert!((&by_scale - &by_bias).norm() < 1e-12 * by_bias.norm().max(1.0));
        assert!((&by_mis - &by_bias).norm() < 1e-12 * by_bias.norm().max(1.0));
    }

    #[test]
    fn gps_jacobian_matches_finite_differences() {
        let layout = StateLayout::new(&StateSelection {
            scale_factors: true,
            misalignment: true,
            lever_arm: true,
            latencies: true,
            gps_bias: true,
            bias_rates: true,
        });
        let at = |dt: f64| NominalAt {
            c_bn: quat_from_euler(0.1, -0.2, 2.0)
                .to_rotation_matrix()
                .into_inner(),
            vel_ned_mps: Vector3::new(8.0, -3.0, 0.5),
            accel_ned_mps2: Vector3::new(1.5, 0.7, -0.1),
            specific_force_ned_mps2: Vector3::new(1.5, 0.7, -9.9),
            omega_b_radps: Vector3::new(0.1, -0.2, 0.4),
            dt_back_s: dt,
        };
        let model = GpsModel {
            layout: &layout,
            pos_at: at(0.12),
            vel_at: at(0.2),
            lever_arm_b_m: Vector3::new(0.3, -0.1, -0.2),
            parts: GpsParts {
                position: true,
                vel_horizontal: true,
                vel_vertical: true,
            },
        };
        // At a non-zero (large-attitude-error) point as well as at zero.
        let n = layout.dim();
        let mut x1 = DVector::zeros(n);
        for i in 0..n {
            x1[i] = 0.01 * ((i * 7 % 5) as f64 - 2.0);
        }
        x1[0] = 0.6;
        x1[1] = -0.4;
        x1[2] = 1.2;
        for x in [DVector::zeros(n), x1] {
            let hj = model.jacobian(&x);
            let mut worst = 0.0f64;
            for j in 0..n {
                let eps = 1e-6;
                let mut xp = x.clone();
                xp[j] += eps;
                let mut xm = x.clone();
                xm[j] -= eps;
                let col = (model.predict(&xp) - model.predict(&xm)) / (2.0 * eps);
                for i in 0..col.len() {
                    let scale = hj[(i, j)].abs().max(col[i].abs()).max(1e-2);
                    worst = worst.max((hj[(i, j)] - col[i]).abs() / scale);
                }
            }
            println!("GPS Jacobian worst relative mismatch {worst:.2e}");
            assert!(worst < 1e-6, "{worst}");
        }
    }
}
