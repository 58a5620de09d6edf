//! Attitude and body rate of each vehicle kind from its translational
//! motion, exactly: the rotation matrix is built from unit vectors of the
//! velocity, acceleration and yaw, and its time derivative from their
//! analytic derivatives (jerk, yaw rate) by the chain rule, so
//! `ω_lb^b = vee(Cᵀ Ċ)` is consistent with the attitude to rounding.

use crate::imu_error::STANDARD_GRAVITY_MPS2;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::maneuver::segment::VehicleKind;

/// Nominal gravity the attitude laws tilt against, m/s², down. The truth's
/// specific force uses the full WGS-84 normal gravity; this only shapes a
/// plausible attitude.
pub const NOMINAL_GRAVITY_MPS2: f64 = STANDARD_GRAVITY_MPS2;

/// Translational motion and yaw at one instant, tangent frame `L` (NED at
/// the origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flat {
    /// Position, m, `L`.
    pub pos_m: Vector3<f64>,
    /// Velocity, m/s, `L`.
    pub vel_mps: Vector3<f64>,
    /// Acceleration, m/s², `L`.
    pub acc_mps2: Vector3<f64>,
    /// Jerk, m/s³, `L`.
    pub jerk_mps3: Vector3<f64>,
    /// Yaw (heading of body x projected on the horizontal), rad; used by the
    /// multirotor and rover laws.
    pub yaw_rad: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
}

/// `u / |u|` and its time derivative given `u̇`.
fn unit_with_rate(u: &Vector3<f64>, du: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let n = u.norm();
    let e = u / n;
    (e, (du - e * e.dot(du)) / n)
}

/// Attitude `q_lb` (body FRD → `L`) and body rate `ω_lb^b` (rad/s, body
/// axes) of a vehicle of `kind` in the motion `f`.
///
/// * multirotor: body z along `g − a` (thrust opposes the specific force),
///   body x in the vertical plane of the yaw;
/// * fixed-wing: body x along the velocity, body z in the plane of `x` and
///   `g − a` (no lateral specific force: coordinated);
/// * rover: level, body x along the yaw.
///
/// Degenerate motions (a multirotor in free fall, a fixed-wing at zero speed
/// or flying along the specific force) give non-finite values; the
/// trajectory builder rejects them.
pub fn attitude(kind: VehicleKind, f: &Flat) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let (s, c) = f.yaw_rad.sin_cos();
    let heading = Vector3::new(c, s, 0.0);
    let d_heading = Vector3::new(-s, c, 0.0) * f.yaw_rate_radps;
    let g = Vector3::new(0.0, 0.0, NOMINAL_GRAVITY_MPS2);
    let (x, dx, y, dy, z, dz) = match kind {
        VehicleKind::Multirotor => {
            let (z, dz) = unit_with_rate(&(g - f.acc_mps2), &(-f.jerk_mps3));
            let w = z.cross(&heading);
            let dw = dz.cross(&heading) + z.cross(&d_heading);
            let (y, dy) = unit_with_rate(&w, &dw);
            (y.cross(&z), dy.cross(&z) + y.cross(&dz), y, dy, z, dz)
        }
        VehicleKind::Fixedwing => {
            let (x, dx) = unit_with_rate(&f.vel_mps, &f.acc_mps2);
            let u = g - f.acc_mps2;
            let du = -f.jerk_mps3;
            let ux = u.dot(&x);
            let m = u - x * ux;
            let dm = du - x * (du.dot(&x) + u.dot(&dx)) - dx * ux;
            let (z, dz) = unit_with_rate(&m, &dm);
            (x, dx, z.cross(&x), dz.cross(&x) + z.cross(&dx), z, dz)
        }
        VehicleKind::Rover => {
            let y = Vector3::new(-s, c, 0.0);
            let dy = Vector3::new(-c, -s, 0.0) * f.yaw_rate_radps;
            (heading, d_heading, y, dy, Vector3::z(), Vector3::zeros())
        }
    };
    let r = Matrix3::from_columns(&[x, y, z]);
    let dr = Matrix3::from_columns(&[dx, dy, dz]);
    let m = r.transpose() * dr;
    let omega = 0.5
        * Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        );
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    (q, omega)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::euler_from_quat;

    fn hover(yaw: f64) -> Flat {
        Flat {
            pos_m: Vector3::zeros(),
            vel_mps: Vector3::zeros(),
            acc_mps2: Vector3::zeros(),
            jerk_mps3: Vector3::zeros(),
            yaw_rad: yaw,
            yaw_rate_radps: 0.3,
        }
    }

    #[test]
    fn given_hover_when_attitude_then_level_with_the_yaw() {
        let (q, w) = attitude(VehicleKind::Multirotor, &hover(1.0));
        let (r, p, y) = euler_from_quat(&q);
        assert!(r.abs() < 1e-15 && p.abs() < 1e-15 && (y - 1.0).abs() < 1e-14);
        assert!((w - Vector3::new(0.0, 0.0, 0.3)).norm() < 1e-15);
    }

    #[test]
    fn given_forward_acceleration_when_attitude_then_nose_down() {
        let mut f = hover(0.0);
        f.acc_mps2 = Vector3::new(NOMINAL_GRAVITY_MPS2, 0.0, 0.0);
        let (q, _) = attitude(VehicleKind::Multirotor, &f);
        let (_, p, _) = euler_from_quat(&q);
        assert!((p + std::f64::consts::FRAC_PI_4).abs() < 1e-12, "pitch {p}");
    }

    #[test]
    fn given_right_turn_when_fixedwing_then_banks_right_with_coordinated_force() {
        let f = Flat {
            pos_m: Vector3::zeros(),
            vel_mps: Vector3::new(20.0, 0.0, 0.0),
            acc_mps2: Vector3::new(0.0, 2.0, 0.0),
            jerk_mps3: Vector3::zeros(),
            yaw_rad: 0.0,
            yaw_rate_radps: 0.0,
        };
        let (q, _) = attitude(VehicleKind::Fixedwing, &f);
        let (r, p, y) = euler_from_quat(&q);
        assert!((r - (2.0 / NOMINAL_GRAVITY_MPS2).atan()).abs() < 1e-12);
        assert!(p.abs() < 1e-12 && y.abs() < 1e-12);
        // Specific force has no body-y component.
        let sf_b = q.inverse() * (f.acc_mps2 - Vector3::new(0.0, 0.0, NOMINAL_GRAVITY_MPS2));
        assert!(sf_b.y.abs() < 1e-12);
    }
}
