//! Attitude: quaternions, direction-cosine matrices, Euler angles and rotation
//! vectors.
//!
//! # The one convention
//!
//! * An attitude is the unit quaternion `q_nb` (the paper's `λ`) that rotates
//!   **body (FRD) vectors into the navigation (NED) frame**: `v_n = q_nb ⊗ v_b ⊗ q_nb*`,
//!   written `q_nb * v_b` with nalgebra. Its DCM is `A = C_b^n`, `v_n = A v_b`.
//! * Quaternions are Hamilton, scalar first: `λ = [λ0 λ1 λ2 λ3]` is
//!   `Quaternion::new(λ0, λ1, λ2, λ3)`; the product `∘` is nalgebra's `*`, so
//!   `A(λ1 ∘ λ2) = A(λ1) A(λ2)` (tested below).
//! * The attitude *error* is the paper's `Δλ`, the rotation from the computed
//!   frame to the true one, defined by `λ = Δλ ∘ λ̂` (true = error ∘ computed),
//!   i.e. `Δλ = λ ∘ λ̂*`. It is a left (navigation-frame) error: a rotation
//!   vector `φ` with `Δλ = exp(φ/2)` is expressed in NED.
//! * Euler angles are aerospace z-y-x (yaw ψ, then pitch θ, then roll φ):
//!   `C_b^n = Rz(ψ) Ry(θ) Rx(φ)`.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// Body (FRD) → navigation (NED) attitude quaternion, Hamilton, scalar first.
pub type QuatNb = UnitQuaternion<f64>;

/// Skew-symmetric (cross-product) matrix: `skew(a) · b = a × b`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Quaternion from z-y-x Euler angles (roll φ, pitch θ, yaw ψ), rad:
/// `C_b^n = Rz(ψ) Ry(θ) Rx(φ)`.
pub fn quat_from_euler(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> QuatNb {
    let (sr, cr) = (0.5 * roll_rad).sin_cos();
    let (sp, cp) = (0.5 * pitch_rad).sin_cos();
    let (sy, cy) = (0.5 * yaw_rad).sin_cos();
    UnitQuaternion::new_normalize(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

/// z-y-x Euler angles (roll, pitch, yaw), rad, of a body → NED DCM. Roll and
/// yaw in (−π, π], pitch in [−π/2, π/2]. At pitch ±90° (gimbal lock) roll is
/// reported as 0 and the whole heading goes into yaw.
pub fn euler_from_dcm(c_bn: &Matrix3<f64>) -> (f64, f64, f64) {
    let s_pitch = (-c_bn[(2, 0)]).clamp(-1.0, 1.0);
    let pitch = s_pitch.asin();
    if s_pitch.abs() > 1.0 - 1e-12 {
        let yaw = (-c_bn[(0, 1)]).atan2(c_bn[(1, 1)]);
        return (0.0, pitch, yaw);
    }
    let roll = c_bn[(2, 1)].atan2(c_bn[(2, 2)]);
    let yaw = c_bn[(1, 0)].atan2(c_bn[(0, 0)]);
    (roll, pitch, yaw)
}

/// z-y-x Euler angles (roll, pitch, yaw), rad, of a body → NED quaternion.
pub fn euler_from_quat(q_nb: &QuatNb) -> (f64, f64, f64) {
    euler_from_dcm(&dcm_from_quat(q_nb))
}

/// Body → NED DCM `C_b^n` of a quaternion.
pub fn dcm_from_quat(q_nb: &QuatNb) -> Matrix3<f64> {
    q_nb.to_rotation_matrix().into_inner()
}

/// Quaternion of a rotation matrix (re-orthonormalised by nalgebra's
/// Shepperd-style conversion).
pub fn quat_from_dcm(c_bn: &Matrix3<f64>) -> QuatNb {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*c_bn))
}

/// Quaternion of a rotation vector `φ` (axis × angle, rad): `exp(φ/2)`.
/// Exact for any angle; uses the series for small angles so that
/// `|φ| → 0` loses no precision.
pub fn quat_from_rotation_vector(phi_rad: &Vector3<f64>) -> QuatNb {
    let a2 = phi_rad.norm_squared();
    let a = a2.sqrt();
    let (w, k) = if a < 1e-4 {
        // cos(a/2) and sin(a/2)/a to O(a^6).
        (
            1.0 - a2 / 8.0 + a2 * a2 / 384.0,
            0.5 - a2 / 48.0 + a2 * a2 / 3840.0,
        )
    } else {
        let (s, c) = (0.5 * a).sin_cos();
        (c, s / a)
    };
    UnitQuaternion::new_unchecked(Quaternion::new(
        w,
        k * phi_rad.x,
        k * phi_rad.y,
        k * phi_rad.z,
    ))
}

/// Rotation vector (rad) of a quaternion, the shorter of the two rotations
/// (angle in [0, π]).
pub fn rotation_vector_from_quat(q: &QuatNb) -> Vector3<f64> {
    let q = q.quaternion();
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let s = v.norm();
    if s < 1e-8 {
        // atan2(s, w)·2/s → 2/w (1 − s²/(3w²)) for small s.
        v * (2.0 / w) * (1.0 - s * s / (3.0 * w * w))
    } else {
        v * (2.0 * s.atan2(w) / s)
    }
}

/// The paper's attitude error `Δλ = λ ∘ λ̂*`: the rotation from the computed
/// body→NED attitude `q_hat` to the true one `q_true`, so that
/// `q_true = Δλ ∘ q_hat`.
pub fn attitude_error(q_true: &QuatNb, q_hat: &QuatNb) -> QuatNb {
    q_true * q_hat.inverse()
}

/// Angle of the attitude error between two attitudes, rad, in [0, π].
pub fn attitude_error_angle(q_true: &QuatNb, q_hat: &QuatNb) -> f64 {
    rotation_vector_from_quat(&attitude_error(q_true, q_hat)).norm()
}

/// Renormalises a quaternion that has drifted off the unit sphere by
/// accumulated rounding.
pub fn renormalise(q: &QuatNb) -> QuatNb {
    UnitQuaternion::new_normalize(*q.quaternion())
}

/// Right Jacobian of SO(3) at rotation vector `φ`:
/// `J_r = I − (1 − cos θ)/θ² [φ×] + (θ − sin θ)/θ³ [φ×]²`.
pub fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let k = skew(phi);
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
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn rx(a: f64) -> Matrix3<f64> {
        let (s, c) = a.sin_cos();
        Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    }
    fn ry(a: f64) -> Matrix3<f64> {
        let (s, c) = a.sin_cos();
        Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
    }
    fn rz(a: f64) -> Matrix3<f64> {
        let (s, c) = a.sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    #[test]
    fn scalar_first_constructor_and_rotation_direction() {
        // 90° yaw: body x (forward) points east in NED.
        let q = quat_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let v_n = q * Vector3::x();
        assert_relative_eq!(v_n, Vector3::y(), epsilon = 1e-15);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert_relative_eq!(q.quaternion().w, s, epsilon = 1e-15);
        assert_relative_eq!(q.quaternion().k, s, epsilon = 1e-15);
    }

    #[test]
    fn paper_error_quaternion_convention() {
        // λ = Δλ ∘ λ̂ with Δλ the rotation from the computed frame to the true one.
        let q_true = quat_from_euler(0.3, -0.2, 2.0);
        let q_hat = quat_from_euler(0.25, -0.1, 1.2);
        let dq = attitude_error(&q_true, &q_hat);
        assert_relative_eq!(
            (dq * q_hat).quaternion(),
            q_true.quaternion(),
            epsilon = 1e-14
        );
        // A vector computed with the wrong attitude, rotated by Δλ, is the true one.
        let v_b = Vector3::new(1.0, -2.0, 0.5);
        assert_relative_eq!(dq * (q_hat * v_b), q_true * v_b, epsilon = 1e-14);
        // A(λ1 ∘ λ2) = A(λ1) A(λ2).
        assert_relative_eq!(
            dcm_from_quat(&(dq * q_hat)),
            dcm_from_quat(&dq) * dcm_from_quat(&q_hat),
            epsilon = 1e-14
        );
        // A pure heading error of 0.8 rad shows as a NED z rotation of 0.8 rad.
        let q_hat = quat_from_euler(0.0, 0.0, 1.2);
        let q_true = quat_from_euler(0.0, 0.0, 2.0);
        let phi = rotation_vector_from_quat(&attitude_error(&q_true, &q_hat));
        assert_relative_eq!(phi, Vector3::new(0.0, 0.0, 0.8), epsilon = 1e-14);
    }

    #[test]
    fn rotation_vector_small_and_large_angles() {
        for &a in &[
            0.0,
            1e-12,
            1e-6,
            1e-3,
            0.5,
            3.0,
            std::f64::consts::PI - 1e-9,
        ] {
            let axis = Vector3::new(0.3, -0.5, 0.81).normalize();
            let phi = axis * a;
            let q = quat_from_rotation_vector(&phi);
            assert_relative_eq!(q.quaternion().norm(), 1.0, epsilon = 1e-15);
            let reference = UnitQuaternion::from_scaled_axis(phi);
            assert_relative_eq!(q.quaternion(), reference.quaternion(), epsilon = 1e-15);
            assert_relative_eq!(rotation_vector_from_quat(&q), phi, epsilon = 1e-13);
        }
    }

    #[test]
    fn euler_gimbal_lock_is_finite() {
        let c = dcm_from_quat(&quat_from_euler(0.0, std::f64::consts::FRAC_PI_2, 0.7));
        let (r, p, y) = euler_from_dcm(&c);
        assert_eq!(r, 0.0);
        assert_relative_eq!(p, std::f64::consts::FRAC_PI_2, epsilon = 1e-6);
        assert_relative_eq!(y, 0.7, epsilon = 1e-6);
    }

    proptest! {
        #[test]
        fn euler_matches_zyx_product_and_round_trips(r in -3.1f64..3.1, p in -1.55f64..1.55, y in -3.1f64..3.1) {
            let q = quat_from_euler(r, p, y);
            let c = dcm_from_quat(&q);
            prop_assert!((c - rz(y) * ry(p) * rx(r)).norm() < 1e-14);
            let (r2, p2, y2) = euler_from_quat(&q);
            prop_assert!((r2 - r).abs() < 1e-9 && (p2 - p).abs() < 1e-9 && (y2 - y).abs() < 1e-9);
            prop_assert!((quat_from_dcm(&c).angle_to(&q)) < 1e-12);
        }

        #[test]
        fn product_is_matrix_product(a in prop::array::uniform3(-3.0f64..3.0), b in prop::array::uniform3(-3.0f64..3.0)) {
            let q1 = quat_from_rotation_vector(&Vector3::from(a));
            let q2 = quat_from_rotation_vector(&Vector3::from(b));
            prop_assert!((dcm_from_quat(&(q1 * q2)) - dcm_from_quat(&q1) * dcm_from_quat(&q2)).norm() < 1e-13);
            let phi = rotation_vector_from_quat(&q1);
            prop_assert!(quat_from_rotation_vector(&phi).angle_to(&q1) < 1e-12);
            prop_assert!(phi.norm() <= std::f64::consts::PI + 1e-12);
        }

        #[test]
        fn skew_is_cross(a in prop::array::uniform3(-10.0f64..10.0), b in prop::array::uniform3(-10.0f64..10.0)) {
            let (a, b) = (Vector3::from(a), Vector3::from(b));
            prop_assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-12);
        }
    }
}
