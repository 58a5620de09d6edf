//! The truth trajectory: a chain of analytic pieces (constant-velocity and
//! smoothstep velocity/height profiles, circular arcs, yaw profiles) built
//! from a scenario's segments and joined by septic smoothstep blends.
//!
//! Within a piece the motion is closed-form; in a blend window of half-width
//! `h` around a junction the trajectory is `(1 − s) A + s B` of the two
//! pieces' analytic extensions, `s` the septic smoothstep, so position is C³
//! (continuous acceleration and jerk) and the attitude laws of
//! [`crate::maneuver::attitude_law`] give a continuous body rate. All derivatives are
//! analytic (product rule through the blend), never finite differences.
//!
//! Run-time insertion of manoeuvres: [`Trajectory::insert_after`].
//! Following setpoints (guided / offboard flight): [`Trajectory::follow_from`],
//! which replaces the plan from a time on by analytic following pieces
//! ([`follow`]).

use crate::geodesy::wrap_pi;
use crate::kinematics::{TangentKinematics, TangentTrajectory};
use nalgebra::Vector3;
use thiserror::Error;

use crate::maneuver::attitude_law::{attitude, Flat};
use crate::maneuver::profile::{smoothstep, smoothstep_integral};
use crate::maneuver::segment::{Segment, VehicleKind, YawMode};

mod builder;
pub mod follow;

pub use builder::StartState;
pub use follow::{
    FollowLimits, FollowTarget, Followed, ResponsePeaks, YawTarget, MIN_OMEGA_RADPS, RESPONSE,
};

/// Why a trajectory could not be built or changed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    /// A segment cannot be flown from the state the previous ones left.
    #[error("segment {index} ({kind}): {reason}")]
    Segment {
        /// Index of the segment in the list, from 0.
        index: usize,
        /// Its `kind`.
        kind: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The segment list is empty.
    #[error("the segment list is empty: give at least one [[segment]]")]
    Empty,
    /// The motion is physically degenerate for the vehicle's attitude law.
    #[error("at t = {t_s:.3} s{}: {reason}", segment.map(|i| format!(" (segment {i})")).unwrap_or_default())]
    Degenerate {
        /// Time, s.
        t_s: f64,
        /// Index of the scenario segment flown then, if known.
        segment: Option<usize>,
        /// What is wrong.
        reason: String,
    },
    /// A run-time insertion would not return to the velocity it started
    /// with, so the rest of the plan could not continue.
    #[error("inserted segments change the velocity by {dv_mps:.3} m/s; only velocity-preserving manoeuvres can be inserted")]
    ChangesVelocity {
        /// Norm of the velocity change, m/s.
        dv_mps: f64,
    },
    /// No point at or after the requested time where the plan can be split.
    #[error("no insertion point after t = {t_s:.3} s")]
    NoInsertionPoint {
        /// Requested time, s.
        t_s: f64,
    },
    /// The plan has been left for setpoints; manoeuvres can no longer be
    /// inserted into it.
    #[error("the vehicle follows setpoints since t = {since_s:.3} s; the plan is no longer flown")]
    Following {
        /// Start of the first following piece, s.
        since_s: f64,
    },
    /// A fixed-wing was commanded a speed below its minimum.
    #[error("a fixed-wing cannot fly at {speed_mps:.2} m/s: the minimum is {min_mps:.2} m/s")]
    BelowMinSpeed {
        /// Commanded (or flown) speed, m/s.
        speed_mps: f64,
        /// Minimum, m/s.
        min_mps: f64,
    },
    /// A commanded value is not a finite number.
    #[error("the setpoint's {what} is not a finite number")]
    NonFinite {
        /// Which value.
        what: &'static str,
    },
}

/// Translational motion of one piece in `L`, relative to its start time.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// `p = p0 + v0 τ + dv T Σ(τ/T) + dp σ(τ/T)`.
    Poly {
        p0: Vector3<f64>,
        v0: Vector3<f64>,
        dv: Vector3<f64>,
        dp: Vector3<f64>,
    },
    /// Horizontal circle at `speed`, course `χ = chi0 + rate τ`, plus a
    /// constant vertical velocity `vz`.
    Arc {
        p0: Vector3<f64>,
        speed: f64,
        chi0: f64,
        rate: f64,
        vz: f64,
    },
}

/// Yaw of one piece: `ψ = psi0 + rate τ + delta σ(τ/T)`, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
struct YawLaw {
    psi0: f64,
    rate: f64,
    delta: f64,
}

/// One analytic piece of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece {
    t0: f64,
    dur: f64,
    motion: Motion,
    yaw: YawLaw,
}

impl Piece {
    fn end(&self) -> f64 {
        self.t0 + self.dur
    }

    /// Motion at `t` (analytically extended outside the piece).
    fn flat(&self, t: f64) -> Flat {
        let tau = t - self.t0;
        let x = tau / self.dur;
        let s = smoothstep(x);
        let t1 = self.dur;
        let (pos_m, vel_mps, acc_mps2, jerk_mps3) = match self.motion {
            Motion::Poly { p0, v0, dv, dp } => (
                p0 + v0 * tau + dv * (t1 * smoothstep_integral(x)) + dp * s.value,
                v0 + dv * s.value + dp * (s.d1 / t1),
                dv * (s.d1 / t1) + dp * (s.d2 / (t1 * t1)),
                dv * (s.d2 / (t1 * t1)) + dp * (s.d3 / (t1 * t1 * t1)),
            ),
            Motion::Arc {
                p0,
                speed,
                chi0,
                rate,
                vz,
            } => {
                let chi = chi0 + rate * tau;
                let (sn, cs) = chi.sin_cos();
                let (sn0, cs0) = chi0.sin_cos();
                let r = speed / rate;
                (
                    p0 + Vector3::new(r * (sn - sn0), r * (cs0 - cs), vz * tau),
                    Vector3::new(speed * cs, speed * sn, vz),
                    Vector3::new(-sn, cs, 0.0) * (speed * rate),
                    Vector3::new(cs, sn, 0.0) * (-speed * rate * rate),
                )
            }
        };
        Flat {
            pos_m,
            vel_mps,
            acc_mps2,
            jerk_mps3,
            yaw_rad: self.yaw.psi0 + self.yaw.rate * tau + self.yaw.delta * s.value,
            yaw_rate_radps: self.yaw.rate + self.yaw.delta * s.d1 / t1,
        }
    }

    /// True when the piece can be cut anywhere into two pieces of the same
    /// form (steady motion and a linear yaw).
    fn splittable(&self) -> bool {
        let steady = match self.motion {
            Motion::Poly { dv, dp, .. } => dv == Vector3::zeros() && dp == Vector3::zeros(),
            Motion::Arc { .. } => true,
        };
        steady && self.yaw.delta == 0.0
    }

    /// The same motion restarted at `t` (only for [`Piece::splittable`]).
    fn restarted_at(&self, t: f64, end: f64) -> Piece {
        let f = self.flat(t);
        let motion = match self.motion {
            Motion::Poly { v0, .. } => Motion::Poly {
                p0: f.pos_m,
                v0,
                dv: Vector3::zeros(),
                dp: Vector3::zeros(),
            },
            Motion::Arc {
                speed,
                rate,
                vz,
                chi0,
                ..
            } => Motion::Arc {
                p0: f.pos_m,
                speed,
                chi0: chi0 + rate * (t - self.t0),
                rate,
                vz,
            },
        };
        Piece {
            t0: t,
            dur: end - t,
            motion,
            yaw: YawLaw {
                psi0: f.yaw_rad,
                rate: self.yaw.rate,
                delta: 0.0,
            },
        }
    }

    /// Shifted by `dt` seconds, `dp` metres and `dpsi` radians of yaw.
    fn shifted(&self, dt: f64, dp: &Vector3<f64>, dpsi: f64) -> Piece {
        let mut p = *self;
        p.t0 += dt;
        match &mut p.motion {
            Motion::Poly { p0, .. } | Motion::Arc { p0, .. } => *p0 += dp,
        }
        p.yaw.psi0 += dpsi;
        p
    }
}

/// Blend of two pieces across a junction at `tc` with half-width `h`.
fn blend(a: &Piece, b: &Piece, tc: f64, h: f64, t: f64) -> Flat {
    let fa = a.flat(t);
    let fb = b.flat(t);
    let w = 2.0 * h;
    let s = smoothstep((t - (tc - h)) / w);
    let (s0, s1, s2, s3) = (s.value, s.d1 / w, s.d2 / (w * w), s.d3 / (w * w * w));
    let dp = fb.pos_m - fa.pos_m;
    let dv = fb.vel_mps - fa.vel_mps;
    let da = fb.acc_mps2 - fa.acc_mps2;
    let dj = fb.jerk_mps3 - fa.jerk_mps3;
    let dpsi = fb.yaw_rad - fa.yaw_rad;
    let drate = fb.yaw_rate_radps - fa.yaw_rate_radps;
    Flat {
        pos_m: fa.pos_m + dp * s0,
        vel_mps: fa.vel_mps + dv * s0 + dp * s1,
        acc_mps2: fa.acc_mps2 + da * s0 + dv * (2.0 * s1) + dp * s2,
        jerk_mps3: fa.jerk_mps3 + dj * s0 + da * (3.0 * s1) + dv * (3.0 * s2) + dp * s3,
        yaw_rad: fa.yaw_rad + dpsi * s0,
        yaw_rate_radps: fa.yaw_rate_radps + drate * s0 + dpsi * s1,
    }
}

/// The truth trajectory in the tangent frame `L` (NED at the scenario
/// origin), time in seconds from the start of the run.
///
/// Before its start and after its end the first and last pieces continue
/// analytically (at rest, at constant velocity or on their circle).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    vehicle: VehicleKind,
    yaw_mode: YawMode,
    blend_s: f64,
    pieces: Vec<Piece>,
    /// Half-width of the blend at the junction after piece `j`, s.
    half_widths: Vec<f64>,
    /// `(start, end)` time of each scenario segment, s.
    segment_spans: Vec<(f64, f64)>,
    /// Following pieces by start time; from the first one's start on they
    /// replace the plan (empty while the plan is flown).
    follow: Vec<follow::TrackPiece>,
}

/// Samples per piece of [`Trajectory`]'s degeneracy check.
const PIECE_SAMPLES: usize = 200;
/// Samples per blend window of the degeneracy check.
const WINDOW_SAMPLES: usize = 100;

impl Trajectory {
    /// Builds the trajectory of `segments` flown by a `vehicle` from `start`,
    /// with junction blends of half-width up to `blend_s` seconds (each at
    /// most half of the shorter neighbouring piece, so windows never overlap).
    ///
    /// # Errors
    ///
    /// [`TrajectoryError::Segment`] naming the first segment that cannot be
    /// flown, [`TrajectoryError::Empty`], or [`TrajectoryError::Degenerate`]
    /// when the motion defeats the attitude law (e.g. free fall of a
    /// multirotor, a fixed-wing slower than 1 m/s).
    pub fn build(
        vehicle: VehicleKind,
        yaw_mode: YawMode,
        start: StartState,
        segments: &[Segment],
        blend_s: f64,
    ) -> Result<Self, TrajectoryError> {
        if segments.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        let mut b = builder::Builder::new(vehicle, yaw_mode, 0.0, start);
        let mut segment_spans = Vec::with_capacity(segments.len());
        for (index, seg) in segments.iter().enumerate() {
            let t_start = b.time();
            b.push_segment(seg)
                .map_err(|reason| TrajectoryError::Segment {
                    index,
                    kind: seg.kind(),
                    reason,
                })?;
            segment_spans.push((t_start, b.time()));
        }
        let pieces = b.finish();
        let mut traj = Self {
            vehicle,
            yaw_mode,
            blend_s: blend_s.max(1e-3),
            half_widths: Vec::new(),
            pieces,
            segment_spans,
            follow: Vec::new(),
        };
        traj.recompute_half_widths(0);
        traj.check(0.0)?;
        Ok(traj)
    }

    /// The vehicle kind.
    pub fn vehicle(&self) -> VehicleKind {
        self.vehicle
    }

    /// End time of the planned motion, s.
    pub fn duration_s(&self) -> f64 {
        self.pieces.last().map_or(0.0, Piece::end)
    }

    /// `(start, end)` times of the scenario's segments, s (insertions move
    /// the later ones).
    pub fn segment_spans(&self) -> &[(f64, f64)] {
        &self.segment_spans
    }

    /// Every time where a piece starts or ends or a blend window opens or
    /// closes, s, ascending: where continuity must be checked.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut v = Vec::new();
        for (j, p) in self.pieces.iter().enumerate() {
            v.push(p.t0);
            if let Some(h) = self.half_widths.get(j) {
                v.extend([p.end() - h, p.end() + h]);
            }
        }
        v.push(self.duration_s());
        v.extend(self.follow.iter().map(|p| p.t0));
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    }

    /// Translational motion and yaw at `t_s`.
    pub fn flat(&self, t_s: f64) -> Flat {
        let k = self.follow.partition_point(|p| p.t0 <= t_s);
        if k > 0 {
            return self.follow[k - 1].flat(t_s);
        }
        self.plan_flat(t_s)
    }

    /// The plan's motion at `t_s` (ignoring any following pieces).
    fn plan_flat(&self, t_s: f64) -> Flat {
        let n = self.pieces.len();
        let i = self
            .pieces
            .partition_point(|p| p.t0 <= t_s)
            .saturating_sub(1)
            .min(n.saturating_sub(1));
        let p = &self.pieces[i];
        if i + 1 < n && t_s > p.end() - self.half_widths[i] {
            return blend(p, &self.pieces[i + 1], p.end(), self.half_widths[i], t_s);
        }
        if i >= 1 && t_s < p.t0 + self.half_widths[i - 1] {
            return blend(&self.pieces[i - 1], p, p.t0, self.half_widths[i - 1], t_s);
        }
        p.flat(t_s)
    }

    /// Inserts `segments` (velocity-preserving manoeuvres) into the plan at
    /// the earliest point at or after `t_s + blend_s` where it can be split
    /// (inside a steady piece, or at a junction), so the motion before `t_s`
    /// is unchanged. The rest of the plan follows, shifted in time and
    /// position; a net yaw change of the insertion is undone over the next
    /// blend (whole turns are kept). Returns the insertion time, s.
    ///
    /// # Errors
    ///
    /// [`TrajectoryError::Segment`] for a segment that cannot be flown there,
    /// [`TrajectoryError::ChangesVelocity`], [`TrajectoryError::Empty`],
    /// [`TrajectoryError::Degenerate`]; the plan is unchanged on error.
    pub fn insert_after(&mut self, t_s: f64, segments: &[Segment]) -> Result<f64, TrajectoryError> {
        if segments.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        if let Some(since_s) = self.following_since_s() {
            return Err(TrajectoryError::Following { since_s });
        }
        let earliest = t_s + self.blend_s;
        let (i, t_cut) = self
            .insertion_point(earliest)
            .ok_or(TrajectoryError::NoInsertionPoint { t_s })?;
        let mut new = self.clone();
        // Cut piece i at t_cut into A (kept) and B (the rest, moved later).
        let piece = new.pieces[i];
        let mut tail: Vec<Piece> = Vec::new();
        if t_cut < piece.end() {
            new.pieces[i].dur = t_cut - piece.t0;
            tail.push(piece.restarted_at(t_cut, piece.end()));
        } else if t_cut > piece.end() {
            // Past the end of the plan: stretch the final steady piece.
            new.pieces[i].dur = t_cut - piece.t0;
        }
        tail.extend_from_slice(&self.pieces[i + 1..]);
        let f = new.pieces[i].flat(t_cut);
        let start = StartState {
            pos_m: f.pos_m,
            vel_mps: f.vel_mps,
            yaw_rad: f.yaw_rad,
        };
        let mut b = builder::Builder::new(self.vehicle, self.yaw_mode, t_cut, start);
        for (index, seg) in segments.iter().enumerate() {
            b.push_segment(seg)
                .map_err(|reason| TrajectoryError::Segment {
                    index,
                    kind: seg.kind(),
                    reason,
                })?;
        }
        let end = b.state();
        let dv = (end.vel_mps - start.vel_mps).norm();
        if dv > 1e-6 * (1.0 + start.vel_mps.norm()) {
            return Err(TrajectoryError::ChangesVelocity { dv_mps: dv });
        }
        let dt = b.time() - t_cut;
        let dp = end.pos_m - start.pos_m;
        let turns = ((end.yaw_rad - start.yaw_rad) / std::f64::consts::TAU).round();
        let dpsi = turns * std::f64::consts::TAU;
        let inserted = b.finish();
        new.pieces.truncate(i + 1);
        new.pieces.extend(inserted);
        new.pieces
            .extend(tail.iter().map(|p| p.shifted(dt, &dp, dpsi)));
        for span in &mut new.segment_spans {
            if span.0 >= t_cut {
                span.0 += dt;
            }
            if span.1 > t_cut {
                span.1 += dt;
            }
        }
        new.recompute_half_widths(i);
        new.check(t_cut - self.blend_s)?;
        *self = new;
        Ok(t_cut)
    }

    /// `(piece index, cut time)` of the first admissible split at or after
    /// `earliest`.
    fn insertion_point(&self, earliest: f64) -> Option<(usize, f64)> {
        let n = self.pieces.len();
        for (i, p) in self.pieces.iter().enumerate() {
            let start_window = if i == 0 { 0.0 } else { self.half_widths[i - 1] };
            let last = i + 1 == n;
            if p.splittable() {
                let t = earliest.max(p.t0 + start_window + self.blend_s);
                if t < p.end() || last {
                    return Some((i, t));
                }
            }
            if !last && p.end() >= earliest {
                return Some((i, p.end()));
            }
        }
        None
    }

    /// Recomputes the blend half-widths of the junctions from `first` on:
    /// `min(blend, ½ of each neighbour)`, and for junction `first` also no
    /// more than what is left of piece `first` after its starting blend.
    fn recompute_half_widths(&mut self, first: usize) {
        let n = self.pieces.len();
        self.half_widths.truncate(first);
        for j in first..n.saturating_sub(1) {
            let a = &self.pieces[j];
            let b = &self.pieces[j + 1];
            let mut h = self.blend_s.min(0.5 * b.dur);
            if j == first && j > 0 {
                h = h.min(a.dur - self.half_widths[j - 1]);
            } else {
                h = h.min(0.5 * a.dur);
            }
            self.half_widths.push(h);
        }
    }

    /// Index of the scenario segment flown at `t_s`.
    fn segment_at(&self, t_s: f64) -> Option<usize> {
        self.segment_spans
            .iter()
            .position(|&(a, b)| t_s >= a && t_s <= b)
    }

    /// Samples the trajectory from `from_s` to the end (200 points per
    /// piece, 100 per blend window, every breakpoint) and rejects motions
    /// the attitude law cannot follow.
    fn check(&self, from_s: f64) -> Result<(), TrajectoryError> {
        let mut times: Vec<f64> = Vec::new();
        for (j, p) in self.pieces.iter().enumerate() {
            times.extend(
                (0..=PIECE_SAMPLES).map(|i| p.t0 + p.dur * i as f64 / PIECE_SAMPLES as f64),
            );
            if let Some(&h) = self.half_widths.get(j) {
                let a = p.end() - h;
                times.extend(
                    (0..=WINDOW_SAMPLES).map(|i| a + 2.0 * h * i as f64 / WINDOW_SAMPLES as f64),
                );
            }
        }
        times.extend(self.breakpoints());
        times.retain(|&t| t >= from_s);
        for t in times {
            if let Some(reason) = self.degenerate_at(t) {
                return Err(TrajectoryError::Degenerate {
                    t_s: t,
                    segment: self.segment_at(t),
                    reason,
                });
            }
        }
        Ok(())
    }

    /// Why the motion at `t_s` defeats the attitude law, if it does.
    fn degenerate_at(&self, t_s: f64) -> Option<String> {
        let f = self.flat(t_s);
        if self.vehicle == VehicleKind::Fixedwing && f.vel_mps.norm() < 1.0 {
            return Some(format!(
                "a fixed-wing needs a speed of at least 1 m/s, has {:.3} m/s",
                f.vel_mps.norm()
            ));
        }
        if self.vehicle == VehicleKind::Multirotor {
            let up = crate::maneuver::attitude_law::NOMINAL_GRAVITY_MPS2 - f.acc_mps2.z;
            if up < 0.1 * f.acc_mps2.xy().norm().max(1.0) {
                return Some(format!(
                    "a multirotor cannot follow this: it would tilt past ~84° or need downward thrust (acceleration {:.2?} m/s²)",
                    f.acc_mps2.as_slice()
                ));
            }
        }
        let k = self.kinematics(t_s);
        let finite = k.pos_l_m.iter().all(|v| v.is_finite())
            && k.q_lb.coords.iter().all(|v| v.is_finite())
            && k.omega_lb_b_radps.iter().all(|v| v.is_finite());
        (!finite).then(|| "non-finite kinematics".into())
    }
}

impl TangentTrajectory for Trajectory {
    fn kinematics(&self, t_s: f64) -> TangentKinematics {
        let f = self.flat(t_s);
        let (q_lb, omega_lb_b_radps) = attitude(self.vehicle, &f);
        TangentKinematics {
            pos_l_m: f.pos_m,
            vel_l_mps: f.vel_mps,
            acc_l_mps2: f.acc_mps2,
            q_lb,
            omega_lb_b_radps,
        }
    }
}

/// Yaw `target` unwrapped to within ±π of `near`, rad.
fn unwrap_near(target: f64, near: f64) -> f64 {
    near + wrap_pi(target - near)
}

#[cfg(test)]
mod tests;
