//! Exact navigation truth from a trajectory described in a local tangent frame.
//!
//! A trajectory is given as smooth functions of time in a tangent frame `L`
//! (north-east-down axes at an origin, fixed to the Earth): position,
//! velocity, acceleration, attitude `q_lb` (body → L) and body rate `ω_lb^b`,
//! all analytic. [`TruthModel`] turns them into what an ideal IMU on the
//! rotating, ellipsoidal Earth senses — specific force and inertial angular
//! rate in the body frame — and into the geodetic position, NED velocity and
//! body → NED attitude that the mechanisation should reproduce. No
//! approximation is made: with `r_e = r_0 + C_L^e p_L`,
//!
//! ```text
//! f^b    = C_e^b (a_e + 2 ω_ie × v_e − g_e(r_e))      (g: normal gravity incl. centrifugal)
//! ω_ib^b = C_e^b ω_ie^e + ω_lb^b
//! ```
//!
//! so perfect sensors integrated by the mechanisation must return to the
//! truth up to the mechanisation's own algorithmic error. The simulator, the
//! mechanisation tests and the estimator's evaluations share it.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::attitude::{quat_from_dcm, quat_from_euler, quat_from_rotation_vector, QuatNb};
use crate::geodesy::{
    dcm_ecef_to_ned, ecef_to_geodetic, normal_gravity_mps2, Geodetic, LocalNed,
    WGS84_OMEGA_IE_RADPS,
};
use crate::increment::ImuIncrement;
use crate::sample::ImuSample;

/// Kinematics of the body in the tangent frame `L` at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TangentKinematics {
    /// Position in `L` (north, east, down of the origin), m.
    pub pos_l_m: Vector3<f64>,
    /// Velocity relative to the Earth, `L` axes, m/s.
    pub vel_l_mps: Vector3<f64>,
    /// Acceleration relative to the Earth, `L` axes, m/s².
    pub acc_l_mps2: Vector3<f64>,
    /// Attitude, body (FRD) → `L`.
    pub q_lb: UnitQuaternion<f64>,
    /// Angular rate of the body relative to `L` (and so to the Earth), body axes, rad/s.
    pub omega_lb_b_radps: Vector3<f64>,
}

/// A trajectory with analytic derivatives, in the tangent frame.
pub trait TangentTrajectory {
    /// Kinematics at time `t_s` (s from the trajectory's start).
    fn kinematics(&self, t_s: f64) -> TangentKinematics;
}

/// A borrowed trajectory is one too (the planner predicts along candidates
/// it keeps).
impl<T: TangentTrajectory + ?Sized> TangentTrajectory for &T {
    fn kinematics(&self, t_s: f64) -> TangentKinematics {
        (**self).kinematics(t_s)
    }
}

/// The navigation truth at one instant, in the mechanisation's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavTruth {
    /// Geodetic position of the body.
    pub position: Geodetic,
    /// Velocity relative to the Earth, NED at the body's position, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude, body (FRD) → local NED.
    pub q_nb: QuatNb,
    /// Specific force an ideal accelerometer senses, body FRD, m/s².
    pub specific_force_b_mps2: Vector3<f64>,
    /// Inertial angular rate an ideal gyro senses, body FRD, rad/s.
    pub omega_ib_b_radps: Vector3<f64>,
}

/// Converts tangent-frame kinematics into navigation truth on the WGS-84 Earth.
#[derive(Debug, Clone, Copy)]
pub struct TruthModel<T> {
    trajectory: T,
    frame: LocalNed,
    earth_rotation: bool,
}

impl<T: TangentTrajectory> TruthModel<T> {
    /// Truth for `trajectory` with its tangent frame at `origin`. With
    /// `earth_rotation` false the Earth is taken as non-rotating (ideal
    /// gyros then sense no Earth rate, and there is no Coriolis force).
    pub fn new(trajectory: T, origin: Geodetic, earth_rotation: bool) -> Self {
        Self {
            trajectory,
            frame: LocalNed::new(origin),
            earth_rotation,
        }
    }

    /// The tangent frame.
    pub fn frame(&self) -> &LocalNed {
        &self.frame
    }

    /// The trajectory.
    pub fn trajectory(&self) -> &T {
        &self.trajectory
    }

    /// The trajectory, to change it (e.g. re-plan its future; the frame
    /// stays).
    pub fn trajectory_mut(&mut self) -> &mut T {
        &mut self.trajectory
    }

    /// Navigation truth at `t_s`.
    pub fn at(&self, t_s: f64) -> NavTruth {
        let k = self.trajectory.kinematics(t_s);
        let c_le = self.frame.dcm_ecef_to_local().transpose();
        let r_e = self.frame.ned_to_ecef(&k.pos_l_m);
        let v_e = c_le * k.vel_l_mps;
        let a_e = c_le * k.acc_l_mps2;
        let position = ecef_to_geodetic(&r_e);
        let c_en = dcm_ecef_to_ned(position.lat_rad, position.lon_rad);
        let c_ne = c_en.transpose();
        let g_e = c_ne
            * Vector3::new(
                0.0,
                0.0,
                normal_gravity_mps2(position.lat_rad, position.h_m),
            );
        let w_ie_e = if self.earth_rotation {
            Vector3::new(0.0, 0.0, WGS84_OMEGA_IE_RADPS)
        } else {
            Vector3::zeros()
        };
        let f_e = a_e + 2.0 * w_ie_e.cross(&v_e) - g_e;
        let c_lb = k.q_lb.to_rotation_matrix().into_inner();
        let c_eb: Matrix3<f64> = c_le * c_lb; // body → ECEF
        let c_be = c_eb.transpose();
        let c_nb = c_en * c_eb;
        NavTruth {
            position,
            vel_ned_mps: c_en * v_e,
            q_nb: quat_from_dcm(&c_nb),
            specific_force_b_mps2: c_be * f_e,
            omega_ib_b_radps: c_be * w_ie_e + k.omega_lb_b_radps,
        }
    }

    /// The ideal IMU sample at `t_us` (µs from the trajectory's start).
    pub fn imu_sample(&self, t_us: u64) -> ImuSample {
        let truth = self.at(t_us as f64 * 1e-6);
        ImuSample {
            t_us,
            gyro_radps: truth.omega_ib_b_radps,
            accel_mps2: truth.specific_force_b_mps2,
            temperature_c: None,
        }
    }

    /// The ideal increment over `[t_start_us, t_us]`: ∫ ω_ib^b dt and ∫ f^b dt
    /// by 6-point Gauss–Legendre quadrature (exact for polynomials of degree
    /// 11; for the smooth motions here its error is far below rounding).
    pub fn increment(&self, t_start_us: u64, t_us: u64) -> ImuIncrement {
        // Nodes and weights on [−1, 1].
        const NODES: [f64; 6] = [
            -0.932_469_514_203_152,
            -0.661_209_386_466_264_5,
            -0.238_619_186_083_196_9,
            0.238_619_186_083_196_9,
            0.661_209_386_466_264_5,
            0.932_469_514_203_152,
        ];
        const WEIGHTS: [f64; 6] = [
            0.171_324_492_379_170_3,
            0.360_761_573_048_138_6,
            0.467_913_934_572_691_1,
            0.467_913_934_572_691_1,
            0.360_761_573_048_138_6,
            0.171_324_492_379_170_3,
        ];
        let t0 = t_start_us as f64 * 1e-6;
        let t1 = t_us as f64 * 1e-6;
        let half = 0.5 * (t1 - t0);
        let mid = 0.5 * (t1 + t0);
        let mut dtheta = Vector3::zeros();
        let mut dvel = Vector3::zeros();
        for (x, w) in NODES.iter().zip(WEIGHTS.iter()) {
            let truth = self.at(mid + half * x);
            dtheta += truth.omega_ib_b_radps * (w * half);
            dvel += truth.specific_force_b_mps2 * (w * half);
        }
        ImuIncrement {
            t_start_us,
            t_us,
            dtheta_rad: dtheta,
            dvel_mps: dvel,
        }
    }
}

/// Analytic trajectories used by tests, benchmarks and simple scenarios.
pub mod analytic {
    use super::*;

    /// At rest at the origin with a fixed attitude.
    #[derive(Debug, Clone, Copy)]
    pub struct Stationary {
        /// Attitude, body → L.
        pub q_lb: UnitQuaternion<f64>,
    }

    impl TangentTrajectory for Stationary {
        fn kinematics(&self, _t_s: f64) -> TangentKinematics {
            TangentKinematics {
                pos_l_m: Vector3::zeros(),
                vel_l_mps: Vector3::zeros(),
                acc_l_mps2: Vector3::zeros(),
                q_lb: self.q_lb,
                omega_lb_b_radps: Vector3::zeros(),
            }
        }
    }

    /// At rest at the origin, turning at a constant body rate.
    #[derive(Debug, Clone, Copy)]
    pub struct ConstantRateTurn {
        /// Attitude at t = 0, body → L.
        pub q_lb0: UnitQuaternion<f64>,
        /// Constant body rate relative to L, body axes, rad/s.
        pub omega_b_radps: Vector3<f64>,
    }

    impl TangentTrajectory for ConstantRateTurn {
        fn kinematics(&self, t_s: f64) -> TangentKinematics {
            TangentKinematics {
                pos_l_m: Vector3::zeros(),
                vel_l_mps: Vector3::zeros(),
                acc_l_mps2: Vector3::zeros(),
                q_lb: self.q_lb0 * quat_from_rotation_vector(&(self.omega_b_radps * t_s)),
                omega_lb_b_radps: self.omega_b_radps,
            }
        }
    }

    /// Classical coning: the body z axis sweeps a cone of half-angle `beta`
    /// about L's z axis at `rate` rad/s, `C_b^L = Rz(Ωt) Rx(β) Rz(−Ωt)`, so
    /// `ω^b = Ω [−sin β sin Ωt, sin β cos Ωt, cos β − 1]` (the pure coning
    /// environment that exposes non-commutativity errors).
    #[derive(Debug, Clone, Copy)]
    pub struct Coning {
        /// Cone half-angle β, rad.
        pub half_angle_rad: f64,
        /// Coning frequency Ω, rad/s.
        pub rate_radps: f64,
    }

    impl TangentTrajectory for Coning {
        fn kinematics(&self, t_s: f64) -> TangentKinematics {
            let (b, w) = (self.half_angle_rad, self.rate_radps);
            let a = quat_from_euler(0.0, 0.0, w * t_s);
            let q_lb = a * quat_from_euler(b, 0.0, 0.0) * a.inverse();
            let (s, c) = (w * t_s).sin_cos();
            TangentKinematics {
                pos_l_m: Vector3::zeros(),
                vel_l_mps: Vector3::zeros(),
                acc_l_mps2: Vector3::zeros(),
                q_lb,
                omega_lb_b_radps: w * Vector3::new(-b.sin() * s, b.sin() * c, b.cos() - 1.0),
            }
        }
    }

    /// A level coordinated (banked) circle at constant speed and height in
    /// the tangent frame, turning right (clockwise seen from above).
    #[derive(Debug, Clone, Copy)]
    pub struct CoordinatedCircle {
        /// Radius, m.
        pub radius_m: f64,
        /// Ground speed, m/s.
        pub speed_mps: f64,
        /// Height above the tangent plane, m.
        pub height_m: f64,
        /// Bank angle, rad (e.g. `atan(v²/(R g))` for a coordinated turn).
        pub bank_rad: f64,
    }

    impl TangentTrajectory for CoordinatedCircle {
        fn kinematics(&self, t_s: f64) -> TangentKinematics {
            let w = self.speed_mps / self.radius_m;
            let (s, c) = (w * t_s).sin_cos();
            let r = self.radius_m;
            let yaw = w * t_s + std::f64::consts::FRAC_PI_2;
            TangentKinematics {
                // Starts at (0, 0); centre at (−R, 0).
                pos_l_m: Vector3::new(r * c - r, r * s, -self.height_m),
                vel_l_mps: Vector3::new(-r * w * s, r * w * c, 0.0),
                acc_l_mps2: Vector3::new(-r * w * w * c, -r * w * w * s, 0.0),
                q_lb: quat_from_euler(self.bank_rad, 0.0, yaw),
                omega_lb_b_radps: w * Vector3::new(0.0, self.bank_rad.sin(), self.bank_rad.cos()),
            }
        }
    }

    /// A level figure-eight (Gerono lemniscate) rotated by `yaw0`:
    /// `p = R [sin Ωt, ½ sin 2Ωt]`, heading along the velocity, body level.
    /// Acceleration changes direction in the body frame all the time, so
    /// heading and the accelerometer biases are separable (a constant-rate
    /// turn alone would leave heading and a body-fixed accelerometer bias
    /// indistinguishable); on the loops it turns slowly.
    #[derive(Debug, Clone, Copy)]
    pub struct FigureEight {
        /// Rotation of the whole figure about down, rad.
        pub yaw0: f64,
        /// Half-length, m.
        pub radius_m: f64,
        /// Angular rate of the parameter, rad/s.
        pub rate_radps: f64,
    }

    impl TangentTrajectory for FigureEight {
        fn kinematics(&self, t: f64) -> TangentKinematics {
            let (r, w) = (self.radius_m, self.rate_radps);
            let (s1, c1) = (w * t).sin_cos();
            let (s2, c2) = (2.0 * w * t).sin_cos();
            let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw0);
            let p = Vector3::new(r * s1, 0.5 * r * s2, 0.0);
            let v = Vector3::new(r * w * c1, r * w * c2, 0.0);
            let a = Vector3::new(-r * w * w * s1, -2.0 * r * w * w * s2, 0.0);
            let yaw = v.y.atan2(v.x) + self.yaw0;
            let yaw_rate = (v.x * a.y - v.y * a.x) / (v.x * v.x + v.y * v.y);
            TangentKinematics {
                pos_l_m: rot * p,
                vel_l_mps: rot * v,
                acc_l_mps2: rot * a,
                q_lb: quat_from_euler(0.0, 0.0, yaw),
                omega_lb_b_radps: Vector3::new(0.0, 0.0, yaw_rate),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::analytic::*;
    use super::*;
    use approx::assert_relative_eq;

    /// Central finite difference of the trajectory's attitude gives its body rate.
    fn check_rate<T: TangentTrajectory>(traj: &T, t: f64) {
        let h = 1e-5;
        let q0 = traj.kinematics(t - h).q_lb;
        let q1 = traj.kinematics(t + h).q_lb;
        let w_fd = crate::attitude::rotation_vector_from_quat(&(q0.inverse() * q1)) / (2.0 * h);
        let w = traj.kinematics(t).omega_lb_b_radps;
        assert!((w_fd - w).norm() < 1e-8 * (1.0 + w.norm()), "{w_fd} vs {w}");
        let k0 = traj.kinematics(t - h);
        let k1 = traj.kinematics(t + h);
        let k = traj.kinematics(t);
        assert!(((k1.pos_l_m - k0.pos_l_m) / (2.0 * h) - k.vel_l_mps).norm() < 1e-6);
        assert!(((k1.vel_l_mps - k0.vel_l_mps) / (2.0 * h) - k.acc_l_mps2).norm() < 1e-6);
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        for &t in &[0.0, 0.37, 5.0, 41.3] {
            check_rate(
                &Coning {
                    half_angle_rad: 0.1,
                    rate_radps: 6.0,
                },
                t,
            );
            check_rate(
                &CoordinatedCircle {
                    radius_m: 200.0,
                    speed_mps: 20.0,
                    height_m: 100.0,
                    bank_rad: 0.2,
                },
                t,
            );
            check_rate(
                &ConstantRateTurn {
                    q_lb0: quat_from_euler(0.1, 0.2, 0.3),
                    omega_b_radps: Vector3::new(0.1, -0.3, 0.5),
                },
                t,
            );
        }
    }

    #[test]
    fn stationary_imu_senses_gravity_and_earth_rate() {
        let origin = Geodetic::from_degrees(45.0, 7.0, 200.0);
        let truth = TruthModel::new(
            Stationary {
                q_lb: UnitQuaternion::identity(),
            },
            origin,
            true,
        );
        let s = truth.at(10.0);
        assert_relative_eq!(
            s.specific_force_b_mps2.z,
            -normal_gravity_mps2(origin.lat_rad, 200.0),
            epsilon = 1e-9
        );
        assert!(s.specific_force_b_mps2.xy().norm() < 1e-9);
        assert_relative_eq!(
            s.omega_ib_b_radps.norm(),
            WGS84_OMEGA_IE_RADPS,
            epsilon = 1e-15
        );
        assert_relative_eq!(
            s.omega_ib_b_radps,
            crate::geodesy::earth_rate_ned_radps(origin.lat_rad),
            epsilon = 1e-15
        );
    }

    #[test]
    fn gauss_legendre_increment_is_exact_for_constant_rates() {
        let origin = Geodetic::from_degrees(0.0, 0.0, 0.0);
        let turn = ConstantRateTurn {
            q_lb0: UnitQuaternion::identity(),
            omega_b_radps: Vector3::new(0.0, 0.0, 0.5),
        };
        let truth = TruthModel::new(turn, origin, false);
        let inc = truth.increment(1_000_000, 1_010_000);
        assert_relative_eq!(
            inc.dtheta_rad,
            Vector3::new(0.0, 0.0, 0.005),
            epsilon = 1e-17
        );
    }
}
