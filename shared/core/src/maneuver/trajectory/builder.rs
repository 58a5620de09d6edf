//! Expands segments and testing manoeuvres into analytic pieces.

use std::f64::consts::TAU;

use nalgebra::Vector3;

use super::{unwrap_near, Motion, Piece, YawLaw};
use crate::maneuver::attitude_law::NOMINAL_GRAVITY_MPS2;
use crate::maneuver::profile::SMOOTHSTEP_PEAK_SLOPE;
use crate::maneuver::segment::{PulseAxis, Segment, VehicleKind, YawMode};

/// Below this horizontal speed (m/s) the vehicle counts as not moving: the
/// course is undefined and the yaw is held.
const MOVING_MPS: f64 = 0.05;

/// Longest accepted duration of one segment, s (about 11.6 days).
const MAX_DURATION_S: f64 = 1e6;

/// Position, velocity and yaw where a trajectory (or an insertion) starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    /// Position in `L`, m (NED of the origin; `z = −height`).
    pub pos_m: Vector3<f64>,
    /// Velocity in `L`, m/s.
    pub vel_mps: Vector3<f64>,
    /// Yaw, rad from north, positive clockwise seen from above.
    pub yaw_rad: f64,
}

/// Builds pieces one after the other, tracking the end state.
pub(super) struct Builder {
    vehicle: VehicleKind,
    yaw_mode: YawMode,
    t: f64,
    state: StartState,
    pieces: Vec<Piece>,
}

fn check_duration(name: &str, d: f64) -> Result<f64, String> {
    if d.is_finite() && d > 0.0 && d <= MAX_DURATION_S {
        Ok(d)
    } else {
        Err(format!(
            "{name} = {d} s is out of range: use a duration in (0, {MAX_DURATION_S:e}] s"
        ))
    }
}

fn check_finite(name: &str, x: f64) -> Result<f64, String> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("{name} = {x} is not a finite number"))
    }
}

impl Builder {
    pub(super) fn new(vehicle: VehicleKind, yaw_mode: YawMode, t0: f64, start: StartState) -> Self {
        Self {
            vehicle,
            yaw_mode,
            t: t0,
            state: start,
            pieces: Vec::new(),
        }
    }

    pub(super) fn time(&self) -> f64 {
        self.t
    }

    pub(super) fn state(&self) -> StartState {
        self.state
    }

    pub(super) fn finish(self) -> Vec<Piece> {
        self.pieces
    }

    fn speed_h(&self) -> f64 {
        self.state.vel_mps.xy().norm()
    }

    fn course(&self) -> Option<f64> {
        let v = self.state.vel_mps;
        (self.speed_h() > MOVING_MPS).then(|| v.y.atan2(v.x))
    }

    /// Horizontal unit vector along the course, or the yaw when at rest.
    fn forward(&self) -> Vector3<f64> {
        let a = self.course().unwrap_or(self.state.yaw_rad);
        Vector3::new(a.cos(), a.sin(), 0.0)
    }

    /// Whether the yaw follows the course for this vehicle and mode.
    fn yaw_follows_course(&self) -> bool {
        match self.vehicle {
            VehicleKind::Multirotor => self.yaw_mode == YawMode::Course,
            VehicleKind::Fixedwing | VehicleKind::Rover => true,
        }
    }

    /// Constant yaw for a piece whose horizontal direction is `dir` (rad),
    /// if any.
    fn yaw_for(&self, dir: Option<f64>) -> f64 {
        match dir {
            Some(c) if self.yaw_follows_course() => unwrap_near(c, self.state.yaw_rad),
            _ => self.state.yaw_rad,
        }
    }

    fn push(&mut self, dur: f64, motion: Motion, yaw: YawLaw) {
        let piece = Piece {
            t0: self.t,
            dur,
            motion,
            yaw,
        };
        let f = piece.flat(piece.end());
        self.pieces.push(piece);
        self.t = piece.end();
        self.state = StartState {
            pos_m: f.pos_m,
            vel_mps: f.vel_mps,
            yaw_rad: f.yaw_rad,
        };
    }

    /// Poly piece `p0 + v0 τ + dv T Σ + dp σ` with yaw `delta` on top. With
    /// `follow_course` (basic segments) the yaw is aligned with the course
    /// of the start (or, from rest, the target) velocity when the mode says
    /// so; manoeuvres hold the yaw they started with.
    fn poly(
        &mut self,
        dur: f64,
        dv: Vector3<f64>,
        dp: Vector3<f64>,
        yaw_delta: f64,
        follow_course: bool,
    ) {
        let v0 = self.state.vel_mps;
        let v1 = v0 + dv;
        let dir = |v: &Vector3<f64>| (v.xy().norm() > MOVING_MPS).then(|| v.y.atan2(v.x));
        let psi0 = if yaw_delta != 0.0 || !follow_course {
            self.state.yaw_rad
        } else {
            self.yaw_for(dir(&v0).or_else(|| dir(&v1)))
        };
        self.push(
            dur,
            Motion::Poly {
                p0: self.state.pos_m,
                v0,
                dv,
                dp,
            },
            YawLaw {
                psi0,
                rate: 0.0,
                delta: yaw_delta,
            },
        );
    }

    fn hold(&mut self, dur: f64) {
        self.poly(dur, Vector3::zeros(), Vector3::zeros(), 0.0, true);
    }

    /// Arc turning by `angle` (rad, signed) at `rate` (rad/s, > 0).
    fn arc(&mut self, angle: f64, rate: f64) -> Result<(), String> {
        let Some(chi0) = self.course() else {
            return Err(format!(
                "a turn needs a horizontal speed above {MOVING_MPS} m/s; accelerate first"
            ));
        };
        if angle == 0.0 {
            return Err("the turn angle is zero".into());
        }
        let rate = rate.copysign(angle);
        let dur = check_duration("turn duration (angle / rate)", angle / rate)?;
        let yaw = if self.yaw_follows_course() {
            YawLaw {
                psi0: unwrap_near(chi0, self.state.yaw_rad),
                rate,
                delta: 0.0,
            }
        } else {
            YawLaw {
                psi0: self.state.yaw_rad,
                rate: 0.0,
                delta: 0.0,
            }
        };
        self.push(
            dur,
            Motion::Arc {
                p0: self.state.pos_m,
                speed: self.speed_h(),
                chi0,
                rate,
                vz: self.state.vel_mps.z,
            },
            yaw,
        );
        Ok(())
    }

    /// Turn rate magnitude (rad/s) from exactly one of rate, radius, bank.
    fn turn_rate(
        &self,
        rate_dps: Option<f64>,
        radius_m: Option<f64>,
        bank_deg: Option<f64>,
    ) -> Result<f64, String> {
        let v = self.speed_h();
        let w = match (rate_dps, radius_m, bank_deg) {
            (Some(r), None, None) if r.is_finite() && r > 0.0 => r.to_radians(),
            (None, Some(r), None) if r.is_finite() && r > 0.0 => v / r,
            (None, None, Some(b)) if b.is_finite() && b > 0.0 && b < 80.0 => {
                NOMINAL_GRAVITY_MPS2 * b.to_radians().tan() / v.max(MOVING_MPS)
            }
            (None, None, None) => {
                return Err("give the turn rate: one of rate_dps, radius_m or bank_deg".into())
            }
            (Some(_), None, None) | (None, Some(_), None) | (None, None, Some(_)) => {
                return Err(
                    "rate_dps and radius_m must be > 0 and bank_deg in (0, 80) degrees".into(),
                )
            }
            _ => return Err("give only one of rate_dps, radius_m or bank_deg".into()),
        };
        if w.is_finite() && w > 0.0 {
            Ok(w)
        } else {
            Err(format!(
                "a turn needs a horizontal speed above {MOVING_MPS} m/s; accelerate first"
            ))
        }
    }

    fn axis(&self, axis: PulseAxis) -> Vector3<f64> {
        let f = self.forward();
        match axis {
            PulseAxis::Forward => f,
            PulseAxis::Right => Vector3::new(-f.y, f.x, 0.0),
            PulseAxis::Down => Vector3::z(),
        }
    }

    fn not_for(&self, kinds: &[VehicleKind], what: &str) -> Result<(), String> {
        if kinds.contains(&self.vehicle) {
            Err(format!(
                "{what} is not possible for a {}",
                self.vehicle.name()
            ))
        } else {
            Ok(())
        }
    }

    /// Expands one segment.
    pub(super) fn push_segment(&mut self, seg: &Segment) -> Result<(), String> {
        let g = NOMINAL_GRAVITY_MPS2;
        match *seg {
            Segment::Hover { duration_s } => {
                let d = check_duration("duration_s", duration_s)?;
                self.not_for(&[VehicleKind::Fixedwing], "hovering")?;
                let v = self.state.vel_mps.norm();
                if v > 1e-9 {
                    return Err(format!(
                        "hover needs zero velocity but the vehicle moves at {v:.3} m/s: decelerate first"
                    ));
                }
                self.hold(d);
            }
            Segment::Straight {
                duration_s,
                distance_m,
            } => {
                let d = match (duration_s, distance_m) {
                    (Some(d), None) => check_duration("duration_s", d)?,
                    (None, Some(x)) => {
                        let v = self.state.vel_mps.norm();
                        if !(x.is_finite() && x > 0.0) {
                            return Err(format!("distance_m = {x} must be > 0"));
                        }
                        if v < MOVING_MPS {
                            return Err("distance_m needs a non-zero speed; use duration_s".into());
                        }
                        check_duration("distance_m / speed", x / v)?
                    }
                    _ => return Err("give exactly one of duration_s and distance_m".into()),
                };
                self.hold(d);
            }
            Segment::Turn {
                angle_deg,
                rate_dps,
                radius_m,
                bank_deg,
            } => {
                let a = check_finite("angle_deg", angle_deg)?.to_radians();
                let w = self.turn_rate(rate_dps, radius_m, bank_deg)?;
                self.arc(a, w)?;
            }
            Segment::Climb {
                height_m,
                duration_s,
            } => {
                let d = check_duration("duration_s", duration_s)?;
                let h = check_finite("height_m", height_m)?;
                if self.vehicle == VehicleKind::Rover && h != 0.0 {
                    return Err("a rover cannot climb".into());
                }
                self.poly(d, Vector3::zeros(), Vector3::new(0.0, 0.0, -h), 0.0, true);
            }
            Segment::Accelerate {
                speed_mps,
                duration_s,
                heading_deg,
            } => {
                let d = check_duration("duration_s", duration_s)?;
                let s = check_finite("speed_mps", speed_mps)?;
                if s < 0.0 {
                    return Err(format!("speed_mps = {s} must be ≥ 0"));
                }
                let dir = match (self.course(), heading_deg) {
                    (Some(c), _) => Vector3::new(c.cos(), c.sin(), 0.0),
                    (None, Some(h)) => {
                        let h = check_finite("heading_deg", h)?.to_radians();
                        Vector3::new(h.cos(), h.sin(), 0.0)
                    }
                    (None, None) => self.forward(),
                };
                let v0 = self.state.vel_mps;
                let v1 = dir * s + Vector3::new(0.0, 0.0, v0.z);
                self.poly(d, v1 - v0, Vector3::zeros(), 0.0, true);
            }
            Segment::YawTurn {
                angle_deg,
                duration_s,
            } => {
                let d = check_duration("duration_s", duration_s)?;
                let a = check_finite("angle_deg", angle_deg)?.to_radians();
                self.not_for(&[VehicleKind::Fixedwing], "a yaw turn")?;
                if self.vehicle == VehicleKind::Rover && self.state.vel_mps.norm() > 1e-9 {
                    return Err("a rover can only turn on the spot when at rest".into());
                }
                self.poly(d, Vector3::zeros(), Vector3::zeros(), a, false);
            }
            Segment::STurn {
                angle_deg,
                count,
                rate_dps,
                radius_m,
                bank_deg,
            } => {
                let a = check_finite("angle_deg", angle_deg)?.to_radians();
                if count == 0 || count > 1000 {
                    return Err(format!("count = {count} must be in 1..=1000"));
                }
                let w = self.turn_rate(rate_dps, radius_m, bank_deg)?;
                for _ in 0..count {
                    self.arc(a, w)?;
                    self.arc(-a, w)?;
                }
            }
            Segment::FigureEight {
                rate_dps,
                radius_m,
                bank_deg,
                gap_s,
            } => {
                let w = self.turn_rate(rate_dps, radius_m, bank_deg)?;
                let gap = gap_s.map(|g| check_duration("gap_s", g)).transpose()?;
                self.arc(TAU, w)?;
                if let Some(g) = gap {
                    self.hold(g);
                }
                self.arc(-TAU, w)?;
            }
            Segment::AccelPulse {
                delta_speed_mps,
                duration_s,
                axis,
            } => {
                let d = check_duration("duration_s", duration_s)?;
                let dv = self.axis(axis) * check_finite("delta_speed_mps", delta_speed_mps)?;
                if self.vehicle == VehicleKind::Rover && axis != PulseAxis::Forward {
                    return Err(
                        "a rover can only pulse along its heading (axis = \"forward\")".into(),
                    );
                }
                self.poly(d, dv, Vector3::zeros(), 0.0, false);
                self.poly(d, -dv, Vector3::zeros(), 0.0, false);
            }
            Segment::RollDoublet {
                roll_deg,
                duration_s,
            } => {
                let d = check_duration("duration_s", duration_s)?;
                let r = check_finite("roll_deg", roll_deg)?;
                if r.is_nan() || r.abs() >= 80.0 {
                    return Err(format!("roll_deg = {r} must be within ±80"));
                }
                let t = r.to_radians().tan();
                match self.vehicle {
                    VehicleKind::Multirotor => {
                        let dv = self.axis(PulseAxis::Right) * (t * g * d / SMOOTHSTEP_PEAK_SLOPE);
                        self.poly(d, dv, Vector3::zeros(), 0.0, false);
                        self.poly(d, -dv, Vector3::zeros(), 0.0, false);
                    }
                    VehicleKind::Fixedwing => {
                        let w = g * t.abs() / self.speed_h().max(MOVING_MPS);
                        let a = (w * d).copysign(r);
                        self.arc(a, w)?;
                        self.arc(-a, w)?;
                    }
                    VehicleKind::Rover => self.not_for(&[VehicleKind::Rover], "a roll doublet")?,
                }
            }
            Segment::PitchDoublet {
                pitch_deg,
                duration_s,
            } => {
                let d = check_duration("duration_s", duration_s)?;
                let p = check_finite("pitch_deg", pitch_deg)?;
                if p.is_nan() || p.abs() >= 80.0 {
                    return Err(format!("pitch_deg = {p} must be within ±80"));
                }
                let t = p.to_radians().tan();
                match self.vehicle {
                    VehicleKind::Multirotor => {
                        // Nose up = accelerate backwards.
                        let dv = -self.forward() * (t * g * d / SMOOTHSTEP_PEAK_SLOPE);
                        self.poly(d, dv, Vector3::zeros(), 0.0, false);
                        self.poly(d, -dv, Vector3::zeros(), 0.0, false);
                    }
                    VehicleKind::Fixedwing => {
                        let dh = self.speed_h() * t * d / SMOOTHSTEP_PEAK_SLOPE;
                        self.poly(d, Vector3::zeros(), Vector3::new(0.0, 0.0, -dh), 0.0, false);
                        self.poly(d, Vector3::zeros(), Vector3::new(0.0, 0.0, dh), 0.0, false);
                    }
                    VehicleKind::Rover => self.not_for(&[VehicleKind::Rover], "a pitch doublet")?,
                }
            }
        }
        Ok(())
    }
}
