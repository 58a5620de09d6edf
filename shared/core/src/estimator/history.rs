//! A short history of the nominal (strapdown) solution, so that measurements
//! can be compared with the solution at their own time of validity.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector3};

use crate::attitude::QuatNb;
use crate::geodesy::Geodetic;

/// One nominal snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Time, µs.
    pub t_us: u64,
    /// Position.
    pub position: Geodetic,
    /// NED velocity, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude body → NED.
    pub q_nb: QuatNb,
    /// NED acceleration relative to the Earth over the last step, m/s².
    pub accel_ned_mps2: Vector3<f64>,
    /// NED specific force over the last step, m/s².
    pub specific_force_ned_mps2: Vector3<f64>,
    /// Compensated body rate, rad/s.
    pub omega_b_radps: Vector3<f64>,
}

/// Bounded history, oldest first.
#[derive(Debug, Clone)]
pub struct History {
    buf: VecDeque<Snapshot>,
    span_us: u64,
}

impl History {
    /// A history keeping at least `span_us` of snapshots.
    pub fn new(span_us: u64) -> Self {
        Self {
            buf: VecDeque::new(),
            span_us,
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// Appends a snapshot (times must increase) and drops the ones older than the span.
    pub fn push(&mut self, s: Snapshot) {
        if let Some(last) = self.buf.back() {
            if s.t_us <= last.t_us {
                return;
            }
        }
        self.buf.push_back(s);
        while let (Some(front), Some(back)) = (self.buf.front(), self.buf.back()) {
            if back.t_us - front.t_us > self.span_us && self.buf.len() > 2 {
                self.buf.pop_front();
            } else {
                break;
            }
        }
    }

    /// Shifts every stored solution by a correction (after a reset of the
    /// strapdown), so that past snapshots stay consistent with the corrected
    /// present: rotation `dq` of attitude, velocity `dv` and position `dp`
    /// (NED metres).
    ///
    /// The metres-to-radians factors are taken once, at the latest snapshot:
    /// over the buffer's span (seconds: metres to a kilometre) `cos(lat)`
    /// changes by at most a few parts in 10⁴ per kilometre, so a correction
    /// of `d` metres is off by ≈ `3·10⁻⁴ d` per kilometre of span (µm for the
    /// centimetre corrections of a fusion; tested).
    pub fn apply_correction(&mut self, dq: &QuatNb, dv: &Vector3<f64>, dp_ned_m: &Vector3<f64>) {
        let Some(ref_pos) = self.buf.back().map(|s| s.position) else {
            return;
        };
        let rm = crate::geodesy::meridian_radius_m(ref_pos.lat_rad) + ref_pos.h_m;
        let rn = crate::geodesy::transverse_radius_m(ref_pos.lat_rad) + ref_pos.h_m;
        let d_lat = dp_ned_m.x / rm;
        let d_lon = dp_ned_m.y / (rn * ref_pos.lat_rad.cos());
        let rot: Matrix3<f64> = dq.to_rotation_matrix().into_inner();
        for s in &mut self.buf {
            s.q_nb = dq * s.q_nb;
            s.vel_ned_mps += dv;
            s.accel_ned_mps2 = rot * s.accel_ned_mps2;
            s.specific_force_ned_mps2 = rot * s.specific_force_ned_mps2;
            s.position.lat_rad += d_lat;
            s.position.lon_rad += d_lon;
            s.position.h_m -= dp_ned_m.z;
        }
    }

    /// The latest snapshot.
    pub fn latest(&self) -> Option<&Snapshot> {
        self.buf.back()
    }

    /// The snapshot at `t_us`, linearly interpolated (attitude by nlerp);
    /// `None` when `t_us` is outside the stored span.
    pub fn at(&self, t_us: u64) -> Option<Snapshot> {
        let first = self.buf.front()?;
        let last = self.buf.back()?;
        if t_us < first.t_us || t_us > last.t_us {
            return None;
        }
        let idx = self.buf.partition_point(|s| s.t_us < t_us);
        let b = self.buf.get(idx)?;
        if b.t_us == t_us || idx == 0 {
            return Some(*b);
        }
        let a = self.buf.get(idx - 1)?;
        let f = (t_us - a.t_us) as f64 / (b.t_us - a.t_us) as f64;
        let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * f;
        Some(Snapshot {
            t_us,
            position: Geodetic {
                lat_rad: a.position.lat_rad + (b.position.lat_rad - a.position.lat_rad) * f,
                lon_rad: a.position.lon_rad + (b.position.lon_rad - a.position.lon_rad) * f,
                h_m: a.position.h_m + (b.position.h_m - a.position.h_m) * f,
            },
            vel_ned_mps: lerp(&a.vel_ned_mps, &b.vel_ned_mps),
            q_nb: a.q_nb.nlerp(&b.q_nb, f),
            accel_ned_mps2: b.accel_ned_mps2,
            specific_force_ned_mps2: b.specific_force_ned_mps2,
            omega_b_radps: b.omega_b_radps,
        })
    }

    /// Number of snapshots held.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }
}

/// Moves a geodetic position by a NED offset (m), with the radii at the point.
pub fn shift_position(p: &Geodetic, d_ned_m: &Vector3<f64>) -> Geodetic {
    let rm = crate::geodesy::meridian_radius_m(p.lat_rad) + p.h_m;
    let rn = crate::geodesy::transverse_radius_m(p.lat_rad) + p.h_m;
    Geodetic {
        lat_rad: p.lat_rad + d_ned_m.x / rm,
        lon_rad: p.lon_rad + d_ned_m.y / (rn * p.lat_rad.cos()),
        h_m: p.h_m - d_ned_m.z,
    }
}

/// NED offset (m) from `from` to `to`, with the radii at `from` (accurate for
/// the short distances between a solution and a measurement).
pub fn ned_offset(from: &Geodetic, to: &Geodetic) -> Vector3<f64> {
    let rm = crate::geodesy::meridian_radius_m(from.lat_rad) + from.h_m;
    let rn = crate::geodesy::transverse_radius_m(from.lat_rad) + from.h_m;
    Vector3::new(
        (to.lat_rad - from.lat_rad) * rm,
        crate::geodesy::wrap_pi(to.lon_rad - from.lon_rad) * rn * from.lat_rad.cos(),
        -(to.h_m - from.h_m),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn snap(t_us: u64, v: f64) -> Snapshot {
        Snapshot {
            t_us,
            position: Geodetic::from_degrees(10.0, 20.0, v),
            vel_ned_mps: Vector3::new(v, 0.0, 0.0),
            q_nb: UnitQuaternion::identity(),
            accel_ned_mps2: Vector3::zeros(),
            specific_force_ned_mps2: Vector3::zeros(),
            omega_b_radps: Vector3::zeros(),
        }
    }

    #[test]
    fn interpolates_and_bounds_span() {
        let mut h = History::new(100_000);
        for k in 0..50u64 {
            h.push(snap(k * 10_000, k as f64));
        }
        assert!(h.at(0).is_none(), "old entries are dropped");
        let s = h.at(455_000).expect("inside span");
        assert!((s.vel_ned_mps.x - 45.5).abs() < 1e-12);
        assert!(h.at(491_000).is_none());
        assert!(h.len() <= 12);
    }

    /// The correction with the latest snapshot's radii agrees with shifting
    /// each snapshot with its own, over a 2 s buffer spanning 1 km at 500 m/s.
    #[test]
    fn correction_matches_per_snapshot_shift() {
        let mut h = History::new(2_000_000);
        let start = Geodetic::from_degrees(60.0, 10.0, 500.0);
        for k in 0..200u64 {
            let mut s = snap(k * 10_000, 0.0);
            s.position = shift_position(&start, &Vector3::new(5.0 * k as f64, 0.0, 0.0));
            h.push(s);
        }
        let before: Vec<Geodetic> = h.buf.iter().map(|s| s.position).collect();
        let d = Vector3::new(3.0, -2.0, 1.0);
        h.apply_correction(&QuatNb::identity(), &Vector3::zeros(), &d);
        let worst = before
            .iter()
            .zip(&h.buf)
            .map(|(b, s)| ned_offset(&shift_position(b, &d), &s.position).norm())
            .fold(0.0, f64::max);
        // Δlat 1.6e-4 rad changes cos(60°) by 2.7e-4: 0.5 mm of the 2 m east.
        assert!(worst < 3e-4 * d.norm(), "{worst} m");
    }

    #[test]
    fn ned_offset_inverts_shift() {
        let p = Geodetic::from_degrees(40.0, -105.0, 1600.0);
        let d = Vector3::new(12.0, -7.0, 3.0);
        let q = shift_position(&p, &d);
        assert!((ned_offset(&p, &q) - d).norm() < 1e-4);
    }
}
