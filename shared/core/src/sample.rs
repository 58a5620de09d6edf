//! Timestamped sensor samples in SI units, as the estimator receives them.
//!
//! Every sample carries `t_us`, microseconds in **one** monotonic time base
//! (the link layer maps autopilot clocks into it). Samples are *values*
//! (rates, specific forces), not increments: MAVLink delivers them so — taken
//! as instantaneous unless the estimator is told what the autopilot did to
//! them (a low-pass filter, PX4's mean over its integration interval:
//! [`crate::estimator::upstream_delay`]).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::geodesy::Geodetic;

/// One IMU sample: angular rate and specific force in the body (FRD) frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Time of validity, µs in the common time base.
    pub t_us: u64,
    /// Angular rate of the body relative to inertial space, body FRD, rad/s.
    pub gyro_radps: Vector3<f64>,
    /// Specific force (non-gravitational acceleration), body FRD, m/s².
    pub accel_mps2: Vector3<f64>,
    /// Sensor temperature, °C, when the source reports one.
    pub temperature_c: Option<f64>,
}

impl ImuSample {
    /// True when every numeric field is finite.
    pub fn is_finite(&self) -> bool {
        self.gyro_radps.iter().all(|v| v.is_finite())
            && self.accel_mps2.iter().all(|v| v.is_finite())
            && self.temperature_c.is_none_or(f64::is_finite)
    }
}

/// GPS fix quality, following MAVLink's `GPS_FIX_TYPE` ordering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum GpsFixType {
    /// No fix (or no GPS).
    NoFix,
    /// 2-D fix: horizontal position only.
    Fix2d,
    /// 3-D fix.
    Fix3d,
    /// Differential (SBAS/DGPS) 3-D fix.
    Dgps,
    /// RTK float.
    RtkFloat,
    /// RTK fixed.
    RtkFixed,
}

impl GpsFixType {
    /// True when the fix gives a usable 3-D position and velocity.
    pub fn is_3d(self) -> bool {
        self >= GpsFixType::Fix3d
    }
}

/// One GPS solution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GpsSample {
    /// Time the receiver's message arrived, µs in the common time base. The
    /// position and velocity are valid *earlier* by their (unknown,
    /// estimated) latencies: a cheap receiver gives no PPS.
    pub t_us: u64,
    /// Antenna position (WGS-84).
    pub position: Geodetic,
    /// Velocity, NED, m/s. The down component is a measurement only when
    /// `vel_down_valid` (MAVLink's GPS_RAW_INT carries none).
    pub vel_ned_mps: Vector3<f64>,
    /// True when `vel_ned_mps.z` was measured.
    #[serde(default = "default_true")]
    pub vel_down_valid: bool,
    /// Reported horizontal position accuracy (1σ), m.
    pub h_acc_m: f64,
    /// Reported vertical position accuracy (1σ), m.
    pub v_acc_m: f64,
    /// Reported speed accuracy (1σ), m/s.
    pub s_acc_mps: f64,
    /// Fix quality.
    pub fix_type: GpsFixType,
    /// Satellites used.
    pub num_sats: u8,
}

impl GpsSample {
    /// True when every numeric field is finite.
    pub fn is_finite(&self) -> bool {
        self.position.is_finite()
            && self.vel_ned_mps.iter().all(|v| v.is_finite())
            && self.h_acc_m.is_finite()
            && self.v_acc_m.is_finite()
            && self.s_acc_mps.is_finite()
    }

    /// Why this (finite) solution cannot be a real one or is too
    /// inaccurate to use, or None: a latitude beyond ±90° or a longitude
    /// beyond ±180°, a height outside −2 km … 100 km, a speed above
    /// [`MAX_GPS_SPEED_MPS`], a negative accuracy, a horizontal accuracy
    /// above `max_h_acc_m` (m; the vertical may be twice that) or a speed
    /// accuracy above `max_s_acc_mps` (m/s). An accuracy of 0 is allowed:
    /// some sources write 0 for "very good" (RTKLIB's σ, a MAVLink HDOP of
    /// 0), and the estimator's noise floors apply to it.
    pub fn implausibility(&self, max_h_acc_m: f64, max_s_acc_mps: f64) -> Option<&'static str> {
        use std::f64::consts::{FRAC_PI_2, PI};
        let p = &self.position;
        if p.lat_rad.abs() > FRAC_PI_2 {
            Some("latitude beyond ±90°")
        } else if p.lon_rad.abs() > PI + 1e-9 {
            Some("longitude beyond ±180°")
        } else if !(-2_000.0..=100_000.0).contains(&p.h_m) {
            Some("height outside −2 km … 100 km")
        } else if self.vel_ned_mps.norm() > MAX_GPS_SPEED_MPS {
            Some("speed above a receiver's 600 m/s limit")
        } else if self.h_acc_m < 0.0 || self.v_acc_m < 0.0 || self.s_acc_mps < 0.0 {
            Some("a negative accuracy")
        } else if self.h_acc_m > max_h_acc_m || self.v_acc_m > 2.0 * max_h_acc_m {
            Some("position accuracy above gps.max_h_acc_m (too poor to use)")
        } else if self.s_acc_mps > max_s_acc_mps {
            Some("speed accuracy above gps.max_s_acc_mps (too poor to use)")
        } else {
            None
        }
    }
}

/// Fastest speed a GPS solution may report, m/s: receivers stop reporting
/// at 515 m/s (the export limit), so more is a corrupt solution.
pub const MAX_GPS_SPEED_MPS: f64 = 600.0;

fn default_true() -> bool {
    true
}

/// One barometric altitude sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaroSample {
    /// Time of validity, µs in the common time base.
    pub t_us: u64,
    /// Pressure altitude, m (positive up, arbitrary datum).
    pub alt_m: f64,
}

/// A sample of any kind, in arrival order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Sample {
    /// IMU.
    Imu(ImuSample),
    /// GPS.
    Gps(GpsSample),
    /// Barometer.
    Baro(BaroSample),
}

impl Sample {
    /// Time stamp of the sample, µs.
    pub fn t_us(&self) -> u64 {
        match self {
            Sample::Imu(s) => s.t_us,
            Sample::Gps(s) => s.t_us,
            Sample::Baro(s) => s.t_us,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geodesy::Geodetic;

    fn fix() -> GpsSample {
        GpsSample {
            t_us: 1,
            position: Geodetic::from_degrees(47.0, 8.0, 400.0),
            vel_ned_mps: Vector3::new(10.0, 0.0, 0.0),
            vel_down_valid: true,
            h_acc_m: 1.0,
            v_acc_m: 1.5,
            s_acc_mps: 0.2,
            fix_type: GpsFixType::Fix3d,
            num_sats: 12,
        }
    }

    /// GIVEN a good solution and copies with one field each beyond what a
    /// receiver reports WHEN checked THEN the good one passes and each bad
    /// one names its field.
    #[test]
    fn impossible_or_useless_gps_solutions_say_why() {
        assert_eq!(fix().implausibility(50.0, 5.0), None);
        type Spoil = fn(&mut GpsSample);
        let cases: [(Spoil, &str); 9] = [
            (|g| g.position.lat_rad = 91f64.to_radians(), "latitude"),
            (|g| g.position.lon_rad = 181f64.to_radians(), "longitude"),
            (|g| g.position.h_m = 200_000.0, "height"),
            (|g| g.vel_ned_mps.x = 700.0, "speed above"),
            (|g| g.h_acc_m = -0.1, "negative"),
            (|g| g.s_acc_mps = -1.0, "negative"),
            (|g| g.h_acc_m = 1e9, "position accuracy"),
            (|g| g.v_acc_m = 101.0, "position accuracy"),
            (|g| g.s_acc_mps = 6.0, "speed accuracy"),
        ];
        for (spoil, want) in cases {
            let mut g = fix();
            spoil(&mut g);
            let why = g.implausibility(50.0, 5.0);
            assert!(why.is_some_and(|w| w.contains(want)), "{want}: {why:?}");
        }
        // The pole itself and the antimeridian are real places, and an
        // accuracy of 0 a (very) good one.
        let mut g = fix();
        g.position.lat_rad = std::f64::consts::FRAC_PI_2;
        g.position.lon_rad = std::f64::consts::PI;
        g.h_acc_m = 0.0;
        g.s_acc_mps = 0.0;
        assert_eq!(g.implausibility(50.0, 5.0), None);
    }
}
