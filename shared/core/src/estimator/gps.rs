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
//! Δλ(t_m) = Δλ ∘ exp(½ Δt Â e_g)                       (ΔA = ΔA(Δλ(t_m)) below)
//! δv(t_m) = δv − Δt · [(ΔA − I) f̂ⁿ − ΔA Â e_a]        δp(t_m) = δp − Δt δv + ½ Δt² δv̇
//! z_p − ẑ_p = δp(t_m) − v̂(t_m) δL_p + (ΔA − I) Â l̂ + ΔA Â δl + b_gps
//! z_v − ẑ_v = δv(t_m) − â(t_m) δL_v + (ΔA − I) Â (ω̂ × l̂) + Â (ω̂ × δl)
//! ```
//!
//! with the full rotation `ΔA(Δλ)` and the whole sensor errors, gyro
//! `e_g = b_g + diag(ω̂) s_g + Ω(ω̂) m_g` and accelerometer
//! `e_a = b + diag(f̂) s + Ω(f̂) m` (the propagation's sensor maps: a part
//! left out would act in the propagation but not over Δt, and let the
//! filter learn from the delay alone what the sensors cannot tell it —
//! the bias from the misalignment, or in turns the rotation both triads
//! share); the Jacobian is exact at the evaluation point and checked
//! against finite differences.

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
        let dl = v3(Block::LeverArm).unwrap_or_else(Vector3::zeros);

        // Position: z_p = δp − Δt δv − ½ Δt² fⁿ + ΔA (u_p + θ × u₀) − Â l̂
        // − v̂ δL_p + b_gps, with u_p = ½ Δt² (fⁿ − eⁿ) + Â (l̂ + δl) and θ
        // the attitude the gyro error turned over Δt ([`back_rotation`]).
        let a = &self.pos_at;
        let t = a.dt_back_s;
        let e_n = a.c_bn * accel_error_body(l, x, &f_body(a));
        let u_p = position_rotated(a, &e_n, &self.lever_arm_b_m, &dl);
        let u0 = position_rotated(a, &Vector3::zeros(), &self.lever_arm_b_m, &Vector3::zeros());
        let turned = back_rotation(l, x, a).cross(&u0);
        let mut zp = dp - t * dv - 0.5 * t * t * a.specific_force_ned_mps2 + da * (u_p + turned)
            - a.c_bn * self.lever_arm_b_m;
        if let Some(b) = v3(Block::GpsPosBias) {
            zp += b;
        }
        if let Some(d) = s1(Block::GpsPosLatency) {
            zp -= a.vel_ned_mps * d;
        }
        // Velocity: z_v = δv + Δt fⁿ + ΔA (u_v + θ × u₀) − Â (ω̂ × l̂)
        // + Â (ω̂ × δl) − â δL_v, with u_v = −Δt (fⁿ − eⁿ) + Â (ω̂ × l̂).
        let a = &self.vel_at;
        let t = a.dt_back_s;
        let e_n = a.c_bn * accel_error_body(l, x, &f_body(a));
        let w_l = a.omega_b_radps.cross(&self.lever_arm_b_m);
        let u_v = velocity_rotated(a, &e_n, &self.lever_arm_b_m);
        let u0 = velocity_rotated(a, &Vector3::zeros(), &self.lever_arm_b_m);
        let turned = back_rotation(l, x, a).cross(&u0);
        let mut zv = dv + t * a.specific_force_ned_mps2 + da * (u_v + turned) - a.c_bn * w_l
            + a.c_bn * a.omega_b_radps.cross(&dl);
        if let Some(d) = s1(Block::GpsVelLatency) {
            zv -= a.accel_ned_mps2 * d;
        }
        [zp.x, zp.y, zp.z, zv.x, zv.y, zv.z]
    }
}

/// Body specific force of a nominal, m/s².
fn f_body(a: &NominalAt) -> Vector3<f64> {
    a.c_bn.transpose() * a.specific_force_ned_mps2
}

/// What the attitude error rotates in the position rows: `½ Δt² (fⁿ − eⁿ)
/// + Â (l̂ + δl)`, NED.
fn position_rotated(
    a: &NominalAt,
    e_n: &Vector3<f64>,
    lever_arm_b_m: &Vector3<f64>,
    dl: &Vector3<f64>,
) -> Vector3<f64> {
    let t = a.dt_back_s;
    0.5 * t * t * (a.specific_force_ned_mps2 - e_n) + a.c_bn * (lever_arm_b_m + dl)
}

/// What the attitude error rotates in the velocity rows: `−Δt (fⁿ − eⁿ) +
/// Â (ω̂ × l̂)`, NED.
fn velocity_rotated(
    a: &NominalAt,
    e_n: &Vector3<f64>,
    lever_arm_b_m: &Vector3<f64>,
) -> Vector3<f64> {
    -a.dt_back_s * (a.specific_force_ned_mps2 - e_n) + a.c_bn * a.omega_b_radps.cross(lever_arm_b_m)
}

/// The attitude the gyro error turned over Δt, `θ = Δt Â e_g`, rad (NED),
/// with the whole gyro error `e_g = b + diag(ω̂) s + Ω(ω̂) m`: the attitude
/// error at the time of validity is `Δλ(t_m) = Δλ(t) ∘ exp(½ θ)` (the
/// propagation's `Δλ⁺ = Δλ ∘ exp(−½ ∫Â e_g)` run back over Δt). As for the
/// accelerometer, a part left out would act in the propagation but not over
/// Δt: a rotation shared by both triads, unobservable, would turn
/// observable in turns. The model takes it to first order, `ΔA(Δλ(t_m)) u
/// ≈ ΔA (u + θ × u₀)` with `u₀` the rotated vector without sensor errors
/// (θ is ≈ 1e-3 rad: the second order is 1e-6 of the term), so that with
/// the attitude fixed the model stays linear in every other state — what
/// the filter's attitude-subspace shortcut needs to stay exact.
fn back_rotation(l: &StateLayout, x: &DVector<f64>, a: &NominalAt) -> Vector3<f64> {
    a.dt_back_s * a.c_bn * sensor_error_body(l, x, &a.omega_b_radps, Triad::Gyro)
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
        let jr = crate::attitude::right_jacobian(&phi);
        let mut h = DMatrix::<f64>::zeros(6, n);
        let dl = l
            .offset(Block::LeverArm)
            .map(|o| Vector3::new(x[o], x[o + 1], x[o + 2]))
            .unwrap_or_else(Vector3::zeros);
        // The rows of one nominal: z = … + ΔA (u(x) + θ(x) × u₀).
        // ∂/∂φ = −ΔA [(u + θ × u₀)×] J_r(φ); ∂/∂(gyro states) =
        // −ΔA [u₀×] Δt Â K_g; ∂/∂(states inside u) = ΔA ∂u.
        let rotated_cols = |h: &mut DMatrix<f64>,
                            row: usize,
                            a: &NominalAt,
                            u: &Vector3<f64>,
                            u0: &Vector3<f64>| {
            let turned = back_rotation(l, x, a).cross(u0);
            let att = -da * crate::attitude::skew(&(u + turned)) * jr;
            let mut blk = h.view_mut((row, 0), (3, 3));
            blk += &att;
            let g = -da * crate::attitude::skew(u0) * a.c_bn * a.dt_back_s;
            let g = DMatrix::from_column_slice(3, 3, g.as_slice());
            for (b, k) in sensor_error_blocks(l, &a.omega_b_radps, Triad::Gyro) {
                if let Some(o) = l.offset(b) {
                    let mut blk = h.view_mut((row, o), (3, b.dim()));
                    blk += &g * k;
                }
            }
        };

        // Position rows.
        let a = &self.pos_at;
        let t = a.dt_back_s;
        let e_n = a.c_bn * accel_error_body(l, x, &f_body(a));
        let u = position_rotated(a, &e_n, &self.lever_arm_b_m, &dl);
        let u0 = position_rotated(a, &Vector3::zeros(), &self.lever_arm_b_m, &Vector3::zeros());
        rotated_cols(&mut h, 0, a, &u, &u0);
        h.view_mut((0, 3), (3, 3)).copy_from(&(-ident * t));
        h.view_mut((0, 6), (3, 3)).copy_from(&ident);
        // u ∋ −½ Δt² Â e_a.
        let sensor = DMatrix::from_column_slice(3, 3, (da * a.c_bn).as_slice());
        for (b, k) in sensor_error_blocks(l, &f_body(a), Triad::Accel) {
            if let Some(o) = l.offset(b) {
                let mut blk = h.view_mut((0, o), (3, b.dim()));
                blk -= 0.5 * t * t * &sensor * k;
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
        let u = velocity_rotated(a, &e_n, &self.lever_arm_b_m);
        let u0 = velocity_rotated(a, &Vector3::zeros(), &self.lever_arm_b_m);
        rotated_cols(&mut h, 3, a, &u, &u0);
        h.view_mut((3, 3), (3, 3)).copy_from(&ident);
        // u ∋ +Δt Â e_a.
        let sensor = DMatrix::from_column_slice(3, 3, (da * a.c_bn).as_slice());
        for (b, k) in sensor_error_blocks(l, &f_body(a), Triad::Accel) {
            if let Some(o) = l.offset(b) {
                let mut blk = h.view_mut((3, o), (3, b.dim()));
                blk += t * &sensor * k;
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

/// Which sensor triad an error map is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Triad {
    Gyro,
    Accel,
}

impl Triad {
    /// Its bias's in-run block (`states.in_run_bias`).
    fn in_run_block(self) -> Block {
        match self {
            Triad::Gyro => Block::GyroBiasInRun,
            Triad::Accel => Block::AccelBiasInRun,
        }
    }

    /// Its (bias, scale-factor, misalignment) blocks.
    fn blocks(self) -> (Block, Block, Block) {
        match self {
            Triad::Gyro => (Block::GyroBias, Block::GyroScale, Block::GyroMisalignment),
            Triad::Accel => (
                Block::AccelBias,
                Block::AccelScale,
                Block::AccelMisalignment,
            ),
        }
    }
}

/// Accelerometer error in the body frame for error state `x` at body
/// specific force `f_b` (m/s²): `b + diag(f_b) s + Ω(f_b) m`, m/s² — the
/// same sensor map the propagation uses.
fn accel_error_body(l: &StateLayout, x: &DVector<f64>, f_b: &Vector3<f64>) -> Vector3<f64> {
    sensor_error_body(l, x, f_b, Triad::Accel)
}

/// A triad's error in the body frame for error state `x` at its body input
/// `v` (specific force, m/s², or rate, rad/s): `b + diag(v) s + Ω(v) m`.
/// (Allocation-free: it runs for every sigma point.)
fn sensor_error_body(
    l: &StateLayout,
    x: &DVector<f64>,
    v: &Vector3<f64>,
    triad: Triad,
) -> Vector3<f64> {
    let (bias, scale, mis) = triad.blocks();
    let in_run = triad.in_run_block();
    let v3 = |o: usize| Vector3::new(x[o], x[o + 1], x[o + 2]);
    let mut e = Vector3::zeros();
    if let Some(o) = l.offset(bias) {
        e += v3(o);
    }
    if let Some(o) = l.offset(in_run) {
        e += v3(o);
    }
    if let Some(o) = l.offset(scale) {
        e += v.component_mul(&v3(o));
    }
    if let Some(o) = l.offset(mis) {
        e += super::error_dynamics::misalignment_map(v) * x.fixed_rows::<6>(o);
    }
    e
}

/// A triad's error blocks present in `l` with their maps from the block's
/// states to the body-frame error at input `v`.
fn sensor_error_blocks(
    l: &StateLayout,
    v: &Vector3<f64>,
    triad: Triad,
) -> Vec<(Block, DMatrix<f64>)> {
    let (bias, scale, mis) = triad.blocks();
    let mut out = Vec::with_capacity(4);
    if l.has(bias) {
        out.push((bias, DMatrix::identity(3, 3)));
    }
    if l.has(triad.in_run_block()) {
        out.push((triad.in_run_block(), DMatrix::identity(3, 3)));
    }
    if l.has(scale) {
        out.push((
            scale,
            DMatrix::from_diagonal(&DVector::from_column_slice(v.as_slice())),
        ));
    }
    if l.has(mis) {
        let m = super::error_dynamics::misalignment_map(v);
        out.push((mis, DMatrix::from_column_slice(3, 6, m.as_slice())));
    }
    out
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

    /// GIVEN a turning nominal (yaw rate 0.4 rad/s) and a gyro error over
    /// the delay — a bias, or a misalignment (z rate read on x) giving the
    /// same body rate error — WHEN the measurement is mapped back THEN it
    /// predicts what the attitude error at the time of validity predicts
    /// with no gyro error: the attitude the gyro error turned over Δt is
    /// taken back (left out, a rotation shared by both triads — invisible
    /// to GPS — would act in turns through the delay alone).
    #[test]
    fn a_gyro_error_maps_back_as_the_attitude_it_turned() {
        let layout = StateLayout::new(&StateSelection::default());
        let c_bn = quat_from_euler(0.2, 0.05, 1.2)
            .to_rotation_matrix()
            .into_inner();
        let omega = Vector3::new(0.0, 0.08, 0.4);
        let at = |dt: f64| NominalAt {
            c_bn,
            vel_ned_mps: Vector3::new(12.0, 16.0, 0.0),
            accel_ned_mps2: Vector3::new(-3.0, 2.0, 0.0),
            specific_force_ned_mps2: Vector3::new(-3.0, 2.0, -9.8),
            omega_b_radps: omega,
            dt_back_s: dt,
        };
        let n = layout.dim();
        let phi_m = Vector3::new(0.02, -0.03, 0.3);
        let e = 0.004; // body-x rate error, rad/s
        for (dt, position) in [(0.15, true), (0.25, false)] {
            let model = GpsModel {
                layout: &layout,
                pos_at: at(dt),
                vel_at: at(dt),
                lever_arm_b_m: Vector3::new(0.2, 0.0, -0.1),
                parts: GpsParts {
                    position,
                    vel_horizontal: !position,
                    vel_vertical: !position,
                },
            };
            // The attitude error now, after the gyro error turned it over Δt.
            let phi_t = crate::attitude::rotation_vector_from_quat(
                &(quat_from_rotation_vector(&phi_m)
                    * quat_from_rotation_vector(&(-dt * c_bn * Vector3::new(e, 0.0, 0.0)))),
            );
            let with = |b: Option<(Block, usize, f64)>, phi: &Vector3<f64>| {
                let mut x = DVector::zeros(n);
                x.fixed_rows_mut::<3>(0).copy_from(phi);
                if let Some((b, k, v)) = b {
                    x[layout.offset(b).expect("default layout") + k] = v;
                }
                model.predict(&x)
            };
            let reference = with(None, &phi_m);
            let by_bias = with(Some((Block::GyroBias, 0, e)), &phi_t);
            // m02 (order m01, m02, …) reads ω_z on x.
            let by_mis = with(Some((Block::GyroMisalignment, 1, e / omega.z)), &phi_t);
            let ignored = with(None, &phi_t);
            println!(
                "Δt {dt} s: by bias {:.2e}, by misalignment {:.2e} off the time-of-validity attitude; {:.2e} if the gyro error were ignored",
                (&by_bias - &reference).norm(),
                (&by_mis - &reference).norm(),
                (&ignored - &reference).norm()
            );
            // First order in the turned angle (≈ 1e-3 rad): what is left
            // is its square.
            let off = (&ignored - &reference).norm();
            assert!(off > 1e-4, "the turn must show");
            assert!((&by_bias - &reference).norm() < 2e-3 * off);
            assert!((&by_mis - &reference).norm() < 2e-3 * off);
        }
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
            in_run_bias: true,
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
