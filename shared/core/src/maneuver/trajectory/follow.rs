//! Following setpoints: one analytic piece per re-plan that takes the
//! vehicle from its exact state to a reference motion.
//!
//! # Why not cut-and-blend
//!
//! Joining each new setpoint by a smoothstep blend of fixed width (as the
//! segment junctions are) nests blends whenever setpoints arrive faster
//! than the blend is wide (10 Hz against ~1 s), and a step in the
//! commanded velocity becomes an acceleration of `Δv · 35/16 / (2h)` that no
//! limit bounds. Instead each re-plan starts a piece whose **error** with
//! respect to a reference obeys a linear, critically damped law:
//!
//! `p(τ) = r(τ) + q(τ) e^{−ωτ}`, `r(τ) = r₀ + v_r τ + ½ a_r τ² + ⅙ j_r τ³`,
//! `q` a cubic,
//!
//! per axis, `τ = t − t₀`. The cubic's four coefficients are fixed by the
//! vehicle's position, velocity, acceleration **and jerk** at `t₀`, so the
//! joined trajectory is C³ at every re-plan (continuous acceleration and
//! body rate) without any blend window, never changes the past (nothing
//! before `t₀` is touched) and costs one exponential to evaluate.
//!
//! * **Position axes** (a position was commanded): `r` is the setpoint
//!   extrapolated with its own velocity and acceleration feed-forward; the
//!   error obeys `(D + ω)⁴ e = 0` (four poles at `−ω`) and decays to zero.
//! * **Velocity axes** (velocity and/or acceleration only): `q` is a
//!   quadratic and `r₀` is chosen so that the *velocity* error obeys
//!   `(D + ω)³ ė = 0`: the vehicle settles on the commanded velocity
//!   without pulling back to a position.
//!
//! # Bounds
//!
//! The response of either law to an initial error is a fixed shape scaled
//! by the error and by powers of `ω` ([`RESPONSE`] holds the peaks), so the
//! bandwidth `ω` is chosen per piece — the nominal
//! [`FollowLimits::omega_radps`], or less when the errors are large — such
//! that the error's own acceleration stays within
//! [`FollowLimits::err_accel_mps2`] and the speed within
//! [`FollowLimits::max_speed_mps`]. A far position target is therefore
//! approached slowly and smoothly by one piece, then faster as later
//! re-plans see a smaller error. Feed-forward acceleration is clamped to
//! [`FollowLimits::max_accel_mps2`]. A fixed-wing is kept flying: commanded
//! speeds below [`FollowLimits::min_speed_mps`] are refused, a position
//! without velocity feed-forward (or far away) becomes a velocity toward it
//! at the current speed, and the course change per re-plan is limited to
//! [`FollowLimits::max_turn_rad`] (the caller re-plans while
//! [`Followed::shaped`] says a limit was applied). The trajectory's
//! degeneracy check is applied to each new piece over the horizon given by
//! the caller (the time by which it promises to re-plan or hold), plus a
//! stall check for a fixed-wing.
//!
//! Yaw: `ψ(τ) = ψ_r + ψ̇_r τ + (d₀ + d₁ τ) e^{−ω_ψ τ}` — continuous yaw and
//! yaw rate (so a continuous body rate), with `ω_ψ` bounded so that the
//! yaw rate stays near [`FollowLimits::max_yaw_rate_radps`].

use nalgebra::Vector3;

use crate::maneuver::attitude_law::Flat;
use crate::maneuver::segment::{VehicleKind, YawMode};

use super::{unwrap_near, Trajectory, TrajectoryError};

/// Peaks of the unit responses of the error laws, in units of `ωτ` (see
/// the module docs; checked numerically in the tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResponsePeaks {
    /// Position law, unit initial position error: peak |acceleration| / ω²
    /// (`max |(x³/6 − x²/2) e^{−x}|` = 0.1306 at `x = 3 − √3`).
    pub pos_accel: f64,
    /// Position law, unit initial position error: peak |velocity| / ω
    /// (`max x³/6 e^{−x}` = 0.2240 at `x = 3`).
    pub pos_speed: f64,
    /// Position law, unit initial velocity error: peak |acceleration| / ω
    /// (`max |(½x³ − 2x²) e^{−x}|` = 0.6290 at `x = (7 − √17)/2`).
    pub vel_accel: f64,
    /// Velocity law, unit initial velocity error: peak |acceleration| / ω
    /// (`max ½x² e^{−x}` = 0.2707 at `x = 2`).
    pub velmode_accel: f64,
}

/// The response peaks of the two laws.
pub const RESPONSE: ResponsePeaks = ResponsePeaks {
    pos_accel: 0.130_6,
    pos_speed: 0.224_1,
    vel_accel: 0.629_0,
    velmode_accel: 0.270_7,
};

/// Lowest bandwidth a piece is given, rad/s (a target so far away that a
/// lower one would be needed is approached at this rate and re-planned).
pub const MIN_OMEGA_RADPS: f64 = 0.02;

/// Nominal yaw bandwidth, rad/s.
const YAW_OMEGA_RADPS: f64 = 2.0;

/// Horizontal speed below which the course is undefined, m/s.
const COURSE_MIN_MPS: f64 = 0.5;

/// How the yaw is commanded.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum YawTarget {
    /// Not commanded: the nose follows the course (fixed-wing, rover, or a
    /// multirotor in [`YawMode::Course`] when moving), else the yaw is held.
    #[default]
    Auto,
    /// A yaw angle, rad from north (clockwise seen from above), changing at
    /// `rate_radps` (0 if no rate was given) from the target's time on.
    Angle {
        /// Yaw, rad.
        yaw_rad: f64,
        /// Yaw rate feed-forward, rad/s.
        rate_radps: f64,
    },
    /// A yaw rate only, rad/s.
    Rate(f64),
}

/// What the vehicle is asked to follow, tangent frame `L` (NED at the
/// trajectory's origin). Each axis (north, east, down) may carry a
/// position, a velocity and an acceleration; `None` = not commanded.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FollowTarget {
    /// Time at which the values hold, s (the trajectory's time base): the
    /// reference is extrapolated from it with its own velocity and
    /// acceleration.
    pub t_ref_s: f64,
    /// Position, m, `L`.
    pub pos_m: [Option<f64>; 3],
    /// Velocity, m/s, `L`.
    pub vel_mps: [Option<f64>; 3],
    /// Acceleration feed-forward, m/s², `L`.
    pub acc_mps2: [Option<f64>; 3],
    /// Jerk feed-forward, m/s³, `L`; used only with an acceleration on the
    /// same axis. MAVLink setpoints carry none; a caller may estimate it
    /// from consecutive accelerations so that a curved path is tracked
    /// without the lag a missing jerk causes (`4 j / ω³` for the position
    /// law: 0.1 m on a 5 m/s, 25 m circle at ω = 2 rad/s).
    pub jerk_mps3: [Option<f64>; 3],
    /// Yaw.
    pub yaw: YawTarget,
}

impl FollowTarget {
    /// The hold a flight stack falls back to from `state` at `t_s`: a
    /// multirotor (or rover) decelerates to rest and stays where it stops
    /// (velocity 0 on every axis, yaw held); a fixed-wing flies straight and
    /// level at its current speed along its current course.
    pub fn hold(vehicle: VehicleKind, t_s: f64, state: &Flat) -> Self {
        let vel = match vehicle {
            VehicleKind::Multirotor | VehicleKind::Rover => Vector3::zeros(),
            VehicleKind::Fixedwing => {
                let v = state.vel_mps;
                let h = v.xy().norm();
                if h > COURSE_MIN_MPS {
                    Vector3::new(v.x, v.y, 0.0) * (v.norm() / h)
                } else {
                    // Climbing or diving vertically: level out along the yaw.
                    let (s, c) = state.yaw_rad.sin_cos();
                    Vector3::new(c, s, 0.0) * v.norm()
                }
            }
        };
        Self {
            t_ref_s: t_s,
            pos_m: [None; 3],
            vel_mps: [Some(vel.x), Some(vel.y), Some(vel.z)],
            acc_mps2: [Some(0.0); 3],
            jerk_mps3: [None; 3],
            yaw: match vehicle {
                VehicleKind::Multirotor => YawTarget::Angle {
                    yaw_rad: state.yaw_rad,
                    rate_radps: 0.0,
                },
                _ => YawTarget::Auto,
            },
        }
    }

    /// True when any velocity component is commanded.
    pub fn has_velocity(&self) -> bool {
        self.vel_mps.iter().any(Option::is_some)
    }

    /// True when any acceleration component is commanded.
    pub fn has_acceleration(&self) -> bool {
        self.acc_mps2.iter().any(Option::is_some)
    }

    /// True when any position component is commanded.
    pub fn has_position(&self) -> bool {
        self.pos_m.iter().any(Option::is_some)
    }

    /// The first non-finite commanded value, by name.
    pub fn non_finite(&self) -> Option<&'static str> {
        if !self.t_ref_s.is_finite() {
            return Some("time");
        }
        let bad = |a: &[Option<f64>; 3]| a.iter().flatten().any(|v| !v.is_finite());
        if bad(&self.pos_m) {
            return Some("position");
        }
        if bad(&self.vel_mps) {
            return Some("velocity");
        }
        if bad(&self.acc_mps2) {
            return Some("acceleration");
        }
        if bad(&self.jerk_mps3) {
            return Some("jerk");
        }
        match self.yaw {
            YawTarget::Angle {
                yaw_rad,
                rate_radps,
            } if !(yaw_rad.is_finite() && rate_radps.is_finite()) => Some("yaw"),
            YawTarget::Rate(r) if !r.is_finite() => Some("yaw rate"),
            _ => None,
        }
    }
}

/// Limits of the follower for one vehicle; [`FollowLimits::for_vehicle`]
/// gives the defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowLimits {
    /// Nominal bandwidth of the error laws, rad/s (multirotor 2, fixed-wing
    /// 1, rover 1.5): the error settles in about `6/ω` s.
    pub omega_radps: f64,
    /// Largest acceleration the error response may add to the
    /// feed-forward, m/s² (3).
    pub err_accel_mps2: f64,
    /// Largest feed-forward acceleration, m/s² (multirotor 6, fixed-wing 5,
    /// rover 3).
    pub max_accel_mps2: f64,
    /// Largest feed-forward jerk, m/s³ (5).
    pub max_jerk_mps3: f64,
    /// Largest speed of the reference and of the transient, m/s
    /// (multirotor 15, fixed-wing 35, rover 8).
    pub max_speed_mps: f64,
    /// Fixed-wing stall guard, m/s (8; 0 for the others): commanded speeds
    /// below it are refused, flown speeds must stay above 0.8 × it.
    pub min_speed_mps: f64,
    /// Largest yaw rate, rad/s (45°/s).
    pub max_yaw_rate_radps: f64,
    /// Fixed-wing: largest change of course of one re-plan, rad (15°).
    pub max_turn_rad: f64,
    /// Fixed-wing: speed at which it flies toward a position commanded
    /// without velocity, m/s (20; 0 for the others).
    pub cruise_speed_mps: f64,
}

impl FollowLimits {
    /// Defaults for `vehicle` (see the fields).
    pub fn for_vehicle(vehicle: VehicleKind) -> Self {
        let base = Self {
            omega_radps: 2.0,
            err_accel_mps2: 3.0,
            max_accel_mps2: 6.0,
            max_jerk_mps3: 5.0,
            max_speed_mps: 15.0,
            min_speed_mps: 0.0,
            max_yaw_rate_radps: 45f64.to_radians(),
            max_turn_rad: std::f64::consts::PI,
            cruise_speed_mps: 0.0,
        };
        match vehicle {
            VehicleKind::Multirotor => base,
            VehicleKind::Fixedwing => Self {
                omega_radps: 1.0,
                max_accel_mps2: 5.0,
                max_speed_mps: 35.0,
                min_speed_mps: 8.0,
                max_turn_rad: 15f64.to_radians(),
                cruise_speed_mps: 20.0,
                ..base
            },
            VehicleKind::Rover => Self {
                omega_radps: 1.5,
                max_accel_mps2: 3.0,
                max_speed_mps: 8.0,
                ..base
            },
        }
    }
}

/// What a re-plan did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Followed {
    /// Start of the new piece, s.
    pub t_start_s: f64,
    /// Bandwidth the piece was given, rad/s (below the nominal when the
    /// errors were large).
    pub omega_radps: f64,
    /// True when a limit shaped the reference (bandwidth lowered, course
    /// change or speed clamped, a fixed-wing flying toward a point): the
    /// piece alone does not reach the target, so the caller should re-plan
    /// again soon (a flight stack's controller runs continuously).
    pub shaped: bool,
}

/// Why a target could not be followed (the trajectory is unchanged).
#[derive(Debug, Clone, PartialEq)]
pub(super) enum PlanError {
    /// A fixed-wing was commanded a speed below its minimum.
    BelowMinSpeed {
        /// Commanded speed, m/s.
        speed_mps: f64,
    },
    /// A commanded value is not finite.
    NonFinite(&'static str),
}

/// Yaw of a following piece.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TrackYaw {
    psi_r: f64,
    rate: f64,
    d0: f64,
    d1: f64,
    omega: f64,
}

/// One analytic following piece, valid from `t0` until the next one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct TrackPiece {
    pub(super) t0: f64,
    r0: Vector3<f64>,
    rv: Vector3<f64>,
    ra: Vector3<f64>,
    rj: Vector3<f64>,
    /// Coefficients of the error cubic `q(τ)`, constant to cubic.
    c: [Vector3<f64>; 4],
    omega: f64,
    yaw: TrackYaw,
}

impl TrackPiece {
    /// Motion at `t_s` (analytic for any `t_s`; used for `t_s ≥ t0`).
    pub(super) fn flat(&self, t_s: f64) -> Flat {
        let tau = t_s - self.t0;
        let w = self.omega;
        let e = (-w * tau).exp();
        let [c0, c1, c2, c3] = self.c;
        let q = c0 + (c1 + (c2 + c3 * tau) * tau) * tau;
        let q1 = c1 + (c2 * 2.0 + c3 * (3.0 * tau)) * tau;
        let q2 = c2 * 2.0 + c3 * (6.0 * tau);
        let q3 = c3 * 6.0;
        let e0 = q * e;
        let e1 = (q1 - q * w) * e;
        let e2 = (q2 - q1 * (2.0 * w) + q * (w * w)) * e;
        let e3 = (q3 - q2 * (3.0 * w) + q1 * (3.0 * w * w) - q * (w * w * w)) * e;
        let y = &self.yaw;
        let ey = (-y.omega * tau).exp();
        Flat {
            pos_m: self.r0 + (self.rv + (self.ra * 0.5 + self.rj * (tau / 6.0)) * tau) * tau + e0,
            vel_mps: self.rv + (self.ra + self.rj * (0.5 * tau)) * tau + e1,
            acc_mps2: self.ra + self.rj * tau + e2,
            jerk_mps3: self.rj + e3,
            yaw_rad: y.psi_r + y.rate * tau + (y.d0 + y.d1 * tau) * ey,
            yaw_rate_radps: y.rate + (y.d1 - y.omega * (y.d0 + y.d1 * tau)) * ey,
        }
    }

    /// True when the reference has no acceleration (the piece settles on a
    /// steady motion).
    pub(super) fn settles(&self) -> bool {
        self.ra == Vector3::zeros() && self.rj == Vector3::zeros()
    }

    /// Time the error takes to settle (12 time constants of the slower law), s.
    pub(super) fn settle_s(&self) -> f64 {
        12.0 / self.omega.min(self.yaw.omega)
    }
}

/// How one axis is followed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Axis {
    /// Position `p` with velocity and acceleration feed-forward.
    Position { p: f64, v: f64, a: f64 },
    /// Velocity `v` with acceleration feed-forward.
    Velocity { v: f64, a: f64 },
}

impl Axis {
    fn vel(&self) -> f64 {
        match *self {
            Axis::Position { v, .. } | Axis::Velocity { v, .. } => v,
        }
    }
    fn acc(&self) -> f64 {
        match *self {
            Axis::Position { a, .. } | Axis::Velocity { a, .. } => a,
        }
    }
}

/// Plans the piece from state `x` at `t0` toward `target`.
pub(super) fn plan(
    vehicle: VehicleKind,
    yaw_mode: YawMode,
    t0: f64,
    x: &Flat,
    target: &FollowTarget,
    lim: &FollowLimits,
) -> Result<(TrackPiece, bool), PlanError> {
    if let Some(what) = target.non_finite() {
        return Err(PlanError::NonFinite(what));
    }
    let dt = t0 - target.t_ref_s;
    // Feed-forward jerk and acceleration, clamped in norm.
    let mut j_ff = Vector3::from_fn(|i, _| match target.acc_mps2[i] {
        Some(_) => target.jerk_mps3[i].unwrap_or(0.0),
        None => 0.0,
    });
    if j_ff.norm() > lim.max_jerk_mps3 {
        j_ff *= lim.max_jerk_mps3 / j_ff.norm();
    }
    let mut a_ff = Vector3::from_fn(|i, _| target.acc_mps2[i].unwrap_or(0.0));
    if a_ff.norm() > lim.max_accel_mps2 {
        a_ff *= lim.max_accel_mps2 / a_ff.norm();
        j_ff = Vector3::zeros();
    }
    let mut axes = [Axis::Velocity { v: 0.0, a: 0.0 }; 3];
    for (i, ax) in axes.iter_mut().enumerate() {
        let (a0, j) = (a_ff[i], j_ff[i]);
        let a = a0 + j * dt;
        let v_cmd = target.vel_mps[i];
        *ax = match (target.pos_m[i], v_cmd) {
            (Some(p), Some(v)) => Axis::Position {
                p: p + (v + (0.5 * a0 + j * dt / 6.0) * dt) * dt,
                v: v + (a0 + 0.5 * j * dt) * dt,
                a,
            },
            // A position alone is held where it is.
            (Some(p), None) => Axis::Position { p, v: 0.0, a: 0.0 },
            (None, Some(v)) => Axis::Velocity {
                v: v + (a0 + 0.5 * j * dt) * dt,
                a,
            },
            (None, None) if target.acc_mps2[i].is_some() => Axis::Velocity { v: x.vel_mps[i], a },
            (None, None) => match vehicle {
                // Fixed-wing: keep the horizontal velocity, level off.
                VehicleKind::Fixedwing if i < 2 => Axis::Velocity {
                    v: x.vel_mps[i],
                    a: 0.0,
                },
                _ => Axis::Velocity { v: 0.0, a: 0.0 },
            },
        };
    }
    let mut shaped = false;
    if vehicle == VehicleKind::Rover {
        axes[2] = Axis::Velocity { v: 0.0, a: 0.0 };
    }
    if vehicle == VehicleKind::Fixedwing {
        shaped |= shape_fixedwing(&mut axes, x, target, lim)?;
    } else {
        shaped |= approach_far(&mut axes, x, lim);
    }
    // Speed limit of the reference.
    let v_ref = Vector3::from_fn(|i, _| axes[i].vel());
    if v_ref.norm() > lim.max_speed_mps {
        let k = lim.max_speed_mps / v_ref.norm();
        for ax in &mut axes {
            match ax {
                Axis::Position { v, .. } | Axis::Velocity { v, .. } => *v *= k,
            }
        }
        shaped = true;
    }
    let v_ref = Vector3::from_fn(|i, _| axes[i].vel());
    let a_ref = Vector3::from_fn(|i, _| axes[i].acc());
    // Jerk feed-forward only where an acceleration is fed forward.
    let j_ref = Vector3::from_fn(|i, _| if a_ref[i] == 0.0 { 0.0 } else { j_ff[i] });
    // Errors at t0.
    let e_v = x.vel_mps - v_ref;
    let e_a = x.acc_mps2 - a_ref;
    let e_j = x.jerk_mps3 - j_ref;
    let mut e_p_pos = 0.0f64;
    let mut e_v_pos = 0.0f64;
    let mut e_v_vel = 0.0f64;
    for (i, ax) in axes.iter().enumerate() {
        match ax {
            Axis::Position { p, .. } => {
                e_p_pos += (x.pos_m[i] - p).powi(2);
                e_v_pos += e_v[i].powi(2);
            }
            Axis::Velocity { .. } => e_v_vel += e_v[i].powi(2),
        }
    }
    let (e_p_pos, e_v_pos, e_v_vel) = (e_p_pos.sqrt(), e_v_pos.sqrt(), e_v_vel.sqrt());
    let omega = choose_omega(lim, e_p_pos, e_v_pos, e_v_vel);
    shaped |= omega < lim.omega_radps;
    // Coefficients, per axis.
    let w = omega;
    let mut c = [Vector3::zeros(); 4];
    let mut r0 = Vector3::zeros();
    for (i, ax) in axes.iter().enumerate() {
        let (e1, e2, e3) = (e_v[i], e_a[i], e_j[i]);
        let c0 = match ax {
            Axis::Position { p, .. } => x.pos_m[i] - p,
            // The quadratic error of the velocity law: c3 = 0.
            Axis::Velocity { .. } => -(e3 + 3.0 * w * e2 + 3.0 * w * w * e1) / (w * w * w),
        };
        let c1 = e1 + w * c0;
        let c2 = 0.5 * (e2 + 2.0 * w * c1 - w * w * c0);
        let c3 = match ax {
            Axis::Position { .. } => (e3 + 6.0 * w * c2 - 3.0 * w * w * c1 + w * w * w * c0) / 6.0,
            Axis::Velocity { .. } => 0.0,
        };
        r0[i] = x.pos_m[i] - c0;
        c[0][i] = c0;
        c[1][i] = c1;
        c[2][i] = c2;
        c[3][i] = c3;
    }
    let yaw = plan_yaw(vehicle, yaw_mode, x, target, &axes, dt, lim);
    Ok((
        TrackPiece {
            t0,
            r0,
            rv: v_ref,
            ra: a_ref,
            rj: j_ref,
            c,
            omega,
            yaw,
        },
        shaped,
    ))
}

/// The largest bandwidth ≤ nominal whose error response stays within the
/// acceleration budget (see the module docs).
fn choose_omega(lim: &FollowLimits, e_p: f64, e_v_pos: f64, e_v_vel: f64) -> f64 {
    let r = RESPONSE;
    let budget = lim.err_accel_mps2;
    let mut w = lim.omega_radps;
    // ω² P + ω V ≤ budget for the position axes.
    let pa = r.pos_accel * e_p;
    let va = r.vel_accel * e_v_pos;
    if pa > 0.0 {
        let root = (-va + (va * va + 4.0 * pa * budget).sqrt()) / (2.0 * pa);
        w = w.min(root);
    } else if va > 0.0 {
        w = w.min(budget / va);
    }
    if e_v_vel > 0.0 {
        w = w.min(budget / (r.velmode_accel * e_v_vel));
    }
    w.max(MIN_OMEGA_RADPS)
}

/// A position error beyond [`far_distance_m`] is flown as a velocity toward
/// the target on a square-root profile (ArduPilot's sqrt controller: the
/// speed from which the vehicle can brake at half the budget), on top of
/// the velocity feed-forward, capped at the speed limit. Returns whether it
/// applied.
fn approach_far(axes: &mut [Axis; 3], x: &Flat, lim: &FollowLimits) -> bool {
    let mut d = Vector3::zeros();
    for (i, ax) in axes.iter().enumerate() {
        if let Axis::Position { p, .. } = ax {
            d[i] = p - x.pos_m[i];
        }
    }
    let far = far_distance_m(lim);
    let dist = d.norm();
    if dist <= far {
        return false;
    }
    let v_switch = RESPONSE.pos_speed * lim.omega_radps * far;
    let brake = 0.5 * lim.err_accel_mps2;
    let v_des = (v_switch * v_switch + 2.0 * brake * (dist - far))
        .sqrt()
        .min(lim.max_speed_mps);
    for (i, ax) in axes.iter_mut().enumerate() {
        if let Axis::Position { v, a, .. } = *ax {
            *ax = Axis::Velocity {
                v: v + d[i] / dist * v_des,
                a,
            };
        }
    }
    true
}

/// Position error up to which the position law at the nominal bandwidth
/// stays within the acceleration budget from rest, m (5.7 m for a
/// multirotor).
pub fn far_distance_m(lim: &FollowLimits) -> f64 {
    lim.err_accel_mps2 / (RESPONSE.pos_accel * lim.omega_radps * lim.omega_radps)
}

/// Fixed-wing shaping of the axes; returns whether a limit was applied.
fn shape_fixedwing(
    axes: &mut [Axis; 3],
    x: &Flat,
    target: &FollowTarget,
    lim: &FollowLimits,
) -> Result<bool, PlanError> {
    let mut shaped = false;
    if target.has_velocity() {
        let v = Vector3::from_fn(|i, _| axes[i].vel());
        if v.norm() < lim.min_speed_mps {
            return Err(PlanError::BelowMinSpeed {
                speed_mps: v.norm(),
            });
        }
    }
    let v_now = x.vel_mps;
    let speed_now = v_now.norm().max(lim.min_speed_mps);
    // Horizontal position: followed as a position only with velocity
    // feed-forward and nearby; otherwise flown toward at the current speed.
    let horiz_pos = match (axes[0], axes[1]) {
        (Axis::Position { p: pn, v: vn, .. }, Axis::Position { p: pe, v: ve, .. }) => {
            Some((pn, pe, vn, ve))
        }
        _ => None,
    };
    if let Some((pn, pe, vn, ve)) = horiz_pos {
        let d = Vector3::new(pn - x.pos_m.x, pe - x.pos_m.y, 0.0);
        let ff = nalgebra::Vector2::new(vn, ve).norm();
        let near = (2.0 * speed_now).max(20.0);
        if !(target.has_velocity() && ff >= lim.min_speed_mps && d.norm() <= near) {
            let dir = if d.norm() > 1e-3 {
                d / d.norm()
            } else {
                let h = Vector3::new(v_now.x, v_now.y, 0.0);
                h / h.norm().max(1e-9)
            };
            let speed = ff.max(lim.cruise_speed_mps).max(lim.min_speed_mps);
            axes[0] = Axis::Velocity {
                v: dir.x * speed,
                a: 0.0,
            };
            axes[1] = Axis::Velocity {
                v: dir.y * speed,
                a: 0.0,
            };
            shaped = true;
        }
    }
    // Course change per re-plan, for horizontal velocity axes.
    if let (Axis::Velocity { v: vn, a: an }, Axis::Velocity { v: ve, a: ae }) = (axes[0], axes[1]) {
        let chi_want = ve.atan2(vn);
        let h_now = v_now.xy();
        if h_now.norm() > COURSE_MIN_MPS {
            let chi_now = h_now.y.atan2(h_now.x);
            let turn = crate::geodesy::wrap_pi(chi_want - chi_now);
            if turn.abs() > lim.max_turn_rad {
                let chi = chi_now + lim.max_turn_rad.copysign(turn);
                let s = vn.hypot(ve).max(lim.min_speed_mps);
                axes[0] = Axis::Velocity {
                    v: s * chi.cos(),
                    a: an,
                };
                axes[1] = Axis::Velocity {
                    v: s * chi.sin(),
                    a: ae,
                };
                shaped = true;
            }
        }
    }
    Ok(shaped)
}

/// The yaw law of a piece.
fn plan_yaw(
    vehicle: VehicleKind,
    yaw_mode: YawMode,
    x: &Flat,
    target: &FollowTarget,
    axes: &[Axis; 3],
    dt: f64,
    lim: &FollowLimits,
) -> TrackYaw {
    let rmax = lim.max_yaw_rate_radps;
    let follows_course = match vehicle {
        VehicleKind::Multirotor => yaw_mode == YawMode::Course,
        VehicleKind::Fixedwing | VehicleKind::Rover => true,
    };
    let (psi_r, rate) = match target.yaw {
        YawTarget::Angle {
            yaw_rad,
            rate_radps,
        } if vehicle != VehicleKind::Fixedwing => {
            let rate = rate_radps.clamp(-rmax, rmax);
            (unwrap_near(yaw_rad + rate * dt, x.yaw_rad), rate)
        }
        YawTarget::Rate(r) if vehicle != VehicleKind::Fixedwing => {
            (x.yaw_rad, r.clamp(-rmax, rmax))
        }
        _ if follows_course => {
            let v = Vector3::from_fn(|i, _| axes[i].vel());
            let a = Vector3::from_fn(|i, _| axes[i].acc());
            let toward = match (axes[0], axes[1]) {
                (Axis::Position { p: pn, .. }, Axis::Position { p: pe, .. }) => {
                    Some(nalgebra::Vector2::new(pn - x.pos_m.x, pe - x.pos_m.y))
                }
                _ => None,
            };
            if v.xy().norm() > COURSE_MIN_MPS {
                let chi = v.y.atan2(v.x);
                let chi_dot = (v.x * a.y - v.y * a.x) / v.xy().norm_squared();
                (unwrap_near(chi, x.yaw_rad), chi_dot.clamp(-rmax, rmax))
            } else if let Some(d) = toward.filter(|d| d.norm() > 2.0) {
                (unwrap_near(d.y.atan2(d.x), x.yaw_rad), 0.0)
            } else {
                (x.yaw_rad, 0.0)
            }
        }
        _ => (x.yaw_rad, 0.0),
    };
    let d0 = x.yaw_rad - psi_r;
    // Peak rate of the error response from d0 is ω |d0| / e.
    let omega = if d0.abs() > 1e-9 {
        YAW_OMEGA_RADPS.min(rmax * std::f64::consts::E / d0.abs())
    } else {
        YAW_OMEGA_RADPS
    }
    .max(MIN_OMEGA_RADPS);
    TrackYaw {
        psi_r,
        rate,
        d0,
        d1: (x.yaw_rate_radps - rate) + omega * d0,
        omega,
    }
}

/// Samples of a new following piece's check.
const FOLLOW_SAMPLES: usize = 240;
/// Longest stretch of a following piece that is checked, s.
const MAX_CHECK_S: f64 = 3600.0;
/// Fraction of the minimum speed a fixed-wing may dip to in a transient.
const STALL_MARGIN: f64 = 0.8;

impl Trajectory {
    /// Re-plans the motion from `t_s` on toward `target`: everything at or
    /// after `t_s` is replaced by one analytic following piece (see the
    /// [module documentation](self)); nothing before `t_s` changes. A
    /// re-plan at the same `t_s` as the previous one replaces it (the
    /// latest target wins); a `t_s` before the previous re-plan is moved up
    /// to it. The piece is checked over `[t_s, t_s + horizon_s]` — the
    /// caller promises to re-plan or hold by then — or until it settles,
    /// if it settles earlier on a steady motion.
    ///
    /// The number of pieces grows by one per re-plan (248 bytes each:
    /// 9 MB for an hour of 10 Hz setpoints); pieces are never dropped,
    /// because the truth may be evaluated at any earlier time.
    ///
    /// # Errors
    ///
    /// [`TrajectoryError::NonFinite`] for a non-finite value,
    /// [`TrajectoryError::BelowMinSpeed`] for a fixed-wing commanded (or
    /// transiently flying) below its minimum speed,
    /// [`TrajectoryError::Degenerate`] when the attitude law cannot follow;
    /// the trajectory is unchanged on error.
    pub fn follow_from(
        &mut self,
        t_s: f64,
        target: &FollowTarget,
        limits: &FollowLimits,
        horizon_s: f64,
    ) -> Result<Followed, TrajectoryError> {
        if !t_s.is_finite() {
            return Err(TrajectoryError::NonFinite { what: "start time" });
        }
        let t0 = self.follow.last().map_or(t_s, |p| t_s.max(p.t0));
        let x = self.flat(t0);
        let (piece, shaped) =
            plan(self.vehicle, self.yaw_mode, t0, &x, target, limits).map_err(|e| match e {
                PlanError::BelowMinSpeed { speed_mps } => TrajectoryError::BelowMinSpeed {
                    speed_mps,
                    min_mps: limits.min_speed_mps,
                },
                PlanError::NonFinite(what) => TrajectoryError::NonFinite { what },
            })?;
        let replaced = match self.follow.last() {
            Some(p) if p.t0 == t0 => self.follow.pop(),
            _ => None,
        };
        self.follow.push(piece);
        let speed0 = x.vel_mps.norm();
        if let Err(e) = self.check_follow(&piece, limits, horizon_s, speed0) {
            self.follow.pop();
            self.follow.extend(replaced);
            return Err(e);
        }
        Ok(Followed {
            t_start_s: t0,
            omega_radps: piece.omega,
            shaped,
        })
    }

    /// Start of the first following piece, s, once the plan has been left.
    pub fn following_since_s(&self) -> Option<f64> {
        self.follow.first().map(|p| p.t0)
    }

    /// Number of following pieces.
    pub fn follow_piece_count(&self) -> usize {
        self.follow.len()
    }

    /// Checks the last following piece (`piece`) over its horizon.
    fn check_follow(
        &self,
        piece: &TrackPiece,
        limits: &FollowLimits,
        horizon_s: f64,
        speed0: f64,
    ) -> Result<(), TrajectoryError> {
        let mut h = if horizon_s.is_finite() {
            horizon_s.max(0.0)
        } else {
            MAX_CHECK_S
        };
        if piece.settles() {
            h = h.min(piece.settle_s());
        }
        let h = h.clamp(0.1, MAX_CHECK_S);
        let stall = if self.vehicle == VehicleKind::Fixedwing {
            STALL_MARGIN * limits.min_speed_mps.min(speed0)
        } else {
            0.0
        };
        for i in 0..=FOLLOW_SAMPLES {
            let t = piece.t0 + h * i as f64 / FOLLOW_SAMPLES as f64;
            if let Some(reason) = self.degenerate_at(t) {
                return Err(TrajectoryError::Degenerate {
                    t_s: t,
                    segment: None,
                    reason,
                });
            }
            let speed = self.flat(t).vel_mps.norm();
            if speed < stall {
                return Err(TrajectoryError::BelowMinSpeed {
                    speed_mps: speed,
                    min_mps: limits.min_speed_mps,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
