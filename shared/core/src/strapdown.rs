//! Strapdown inertial mechanisation (the paper's `Wins`): attitude, velocity
//! and position from IMU increments on the WGS-84 Earth.
//!
//! State: geodetic position, NED velocity, body → NED quaternion. One update
//! over an interval of length `T` from increment `(Δθ, Δv)` and, when it is
//! contiguous, the previous increment `(Δθp, Δvp)` of length `Tp`:
//!
//! ```text
//! k      = T² / (6 Tp (Tp + T))                    (1/12 for equal intervals)
//! φ      = Δθ + k Δθp × Δθ                          coning
//! Δv_b   = Δv + ½ Δθ × Δv + k (Δθp × Δv + Δvp × Δθ) rotation + sculling
//! ζ      = (ω_ie^n + ω_en^n)|mid · T                 NED-frame rotation
//! Δv_n   = (I − ½[ζ×]) C_b^n(k−1) Δv_b + (g − (2ω_ie + ω_en) × v)|mid · T
//! q_k    = exp(−ζ) ∘ q_(k−1) ∘ exp(φ)
//! pos_k  = pos_(k−1) + midpoint rule on (v_(k−1) + v_k)/2
//! ```
//!
//! The factor `k` makes the two-sample coning and sculling terms exact to
//! second order for linearly varying rates across *unequal* intervals, so
//! jittered MAVLink sample streams lose no order. The mid-interval Earth
//! terms come from one predictor–corrector pass. The scheme is second order
//! in `T` overall (position error ∝ T²: doubling the IMU rate divides it by
//! about four — checked by `circle_error_is_second_order` below).
//!
//! Earth rate and transport rate are switchable: MEMS gyros cannot sense
//! Earth rate, and small-area flights may treat NED as inertial.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::attitude::{quat_from_rotation_vector, renormalise, QuatNb};
use crate::geodesy::{
    earth_rate_ned_radps, meridian_radius_m, normal_gravity_mps2, transport_rate_ned_radps,
    transverse_radius_m, Geodetic,
};
use crate::increment::ImuIncrement;

/// Which terms the mechanisation models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MechanisationConfig {
    /// Model the Earth's rotation (Earth rate in the attitude update, Coriolis
    /// in the velocity update). Off when the gyros cannot sense it.
    pub earth_rate: bool,
    /// Model the rotation of NED as the vehicle moves over the curved Earth.
    pub transport_rate: bool,
    /// Apply the two-sample coning and sculling corrections.
    pub coning_sculling: bool,
}

impl Default for MechanisationConfig {
    fn default() -> Self {
        Self {
            earth_rate: true,
            transport_rate: true,
            coning_sculling: true,
        }
    }
}

/// The navigation state the mechanisation integrates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavState {
    /// Time of validity, µs in the common time base.
    pub t_us: u64,
    /// Geodetic position of the IMU.
    pub position: Geodetic,
    /// Velocity relative to the Earth, NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude, body (FRD) → NED.
    pub q_nb: QuatNb,
}

impl NavState {
    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.position.is_finite()
            && self.vel_ned_mps.iter().all(|v| v.is_finite())
            && self.q_nb.coords.iter().all(|v| v.is_finite())
    }
}

/// Rotation rates of NED at a point: Earth rate and transport rate, rad/s, NED.
#[derive(Debug, Clone, Copy)]
struct FrameRates {
    w_ie: Vector3<f64>,
    w_en: Vector3<f64>,
    gravity: f64,
}

impl MechanisationConfig {
    fn frame_rates(&self, p: &Geodetic, v: &Vector3<f64>) -> FrameRates {
        FrameRates {
            w_ie: if self.earth_rate {
                earth_rate_ned_radps(p.lat_rad)
            } else {
                Vector3::zeros()
            },
            w_en: if self.transport_rate {
                transport_rate_ned_radps(p, v)
            } else {
                Vector3::zeros()
            },
            gravity: normal_gravity_mps2(p.lat_rad, p.h_m),
        }
    }
}

/// Position after moving at NED velocity `v` for `dt_s`, using the radii at
/// `at` (the midpoint of the step for second-order accuracy).
fn advance_position(p: &Geodetic, at: &Geodetic, v: &Vector3<f64>, dt_s: f64) -> Geodetic {
    let rm = meridian_radius_m(at.lat_rad) + at.h_m;
    let rn = transverse_radius_m(at.lat_rad) + at.h_m;
    Geodetic {
        lat_rad: p.lat_rad + v.x / rm * dt_s,
        lon_rad: p.lon_rad + v.y / (rn * at.lat_rad.cos()) * dt_s,
        h_m: p.h_m - v.z * dt_s,
    }
}

/// Coning/sculling weight `T² / (6 Tp (Tp + T))` for a previous interval of
/// `tp` and a current interval of `t` (s).
fn two_sample_weight(tp: f64, t: f64) -> f64 {
    t * t / (6.0 * tp * (tp + t))
}

/// One mechanisation step from `state` over `inc`; `prev` is the previous
/// increment if it is contiguous with `inc` (else `None`: no coning/sculling
/// correction for this step). Pure: the caller keeps the history.
pub fn mechanise(
    config: &MechanisationConfig,
    state: &NavState,
    inc: &ImuIncrement,
    prev: Option<&ImuIncrement>,
) -> NavState {
    let dt = inc.dt_s();
    let (dth, dv) = (inc.dtheta_rad, inc.dvel_mps);

    // Coning and sculling (body frame).
    let (mut phi, mut dv_b) = (dth, dv + 0.5 * dth.cross(&dv));
    if config.coning_sculling {
        if let Some(p) = prev.filter(|p| p.is_followed_by(inc) && p.dt_s() > 0.0) {
            let k = two_sample_weight(p.dt_s(), dt);
            phi += k * p.dtheta_rad.cross(&dth);
            dv_b += k * (p.dtheta_rad.cross(&dv) + p.dvel_mps.cross(&dth));
        }
    }

    let c_bn = state.q_nb.to_rotation_matrix();
    let dv_n_body = c_bn * dv_b;
    let v0 = state.vel_ned_mps;
    let p0 = state.position;

    // Predictor: Earth terms at the start of the step.
    let velocity_step =
        |rates: &FrameRates, v_mid: &Vector3<f64>| -> (Vector3<f64>, Vector3<f64>) {
            let zeta = (rates.w_ie + rates.w_en) * dt;
            let dv_sf = dv_n_body - 0.5 * zeta.cross(&dv_n_body);
            let dv_gc = (Vector3::new(0.0, 0.0, rates.gravity)
                - (2.0 * rates.w_ie + rates.w_en).cross(v_mid))
                * dt;
            (v0 + dv_sf + dv_gc, zeta)
        };
    let rates0 = config.frame_rates(&p0, &v0);
    let (v1_pred, _) = velocity_step(&rates0, &v0);
    let v_mid_pred = 0.5 * (v0 + v1_pred);
    let p_mid = advance_position(&p0, &p0, &v_mid_pred, 0.5 * dt);

    // Corrector: Earth terms at the midpoint.
    let rates_mid = config.frame_rates(&p_mid, &v_mid_pred);
    let (v1, zeta) = velocity_step(&rates_mid, &v_mid_pred);
    let v_mid = 0.5 * (v0 + v1);
    let p_mid = advance_position(&p0, &p0, &v_mid, 0.5 * dt);
    let p1 = advance_position(&p0, &p_mid, &v_mid, dt);

    let q1 = quat_from_rotation_vector(&(-zeta)) * state.q_nb * quat_from_rotation_vector(&phi);

    NavState {
        t_us: inc.t_us,
        position: p1,
        vel_ned_mps: v1,
        q_nb: renormalise(&q1),
    }
}

/// A mechanisation that remembers the previous increment for the two-sample
/// corrections.
#[derive(Debug, Clone)]
pub struct Strapdown {
    config: MechanisationConfig,
    state: NavState,
    prev: Option<ImuIncrement>,
}

impl Strapdown {
    /// Starts from `state`.
    pub fn new(config: MechanisationConfig, state: NavState) -> Self {
        Self {
            config,
            state,
            prev: None,
        }
    }

    /// The current state.
    pub fn state(&self) -> &NavState {
        &self.state
    }

    /// The configuration.
    pub fn config(&self) -> &MechanisationConfig {
        &self.config
    }

    /// Replaces the state (after a correction); the increment history is kept.
    pub fn set_state(&mut self, state: NavState) {
        self.state = state;
    }

    /// Integrates one increment and returns the new state.
    pub fn update(&mut self, inc: &ImuIncrement) -> &NavState {
        self.state = mechanise(&self.config, &self.state, inc, self.prev.as_ref());
        self.prev = Some(*inc);
        &self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::{attitude_error_angle, quat_from_euler};
    use crate::geodesy::LocalNed;
    use crate::increment::RateIntegrator;
    use crate::kinematics::analytic::*;
    use crate::kinematics::{TangentTrajectory, TruthModel};
    use nalgebra::UnitQuaternion;

    /// Runs the mechanisation on exact increments of `truth` for `duration_s`
    /// at `rate_hz`; returns (horizontal error m, vertical error m, attitude error rad)
    /// at the end, and the largest horizontal error on the way.
    fn run_on_increments<T: TangentTrajectory>(
        truth: &TruthModel<T>,
        config: MechanisationConfig,
        rate_hz: u64,
        duration_s: u64,
    ) -> (f64, f64, f64, f64) {
        let dt_us = 1_000_000 / rate_hz;
        let t0 = truth.at(0.0);
        let mut ins = Strapdown::new(
            config,
            NavState {
                t_us: 0,
                position: t0.position,
                vel_ned_mps: t0.vel_ned_mps,
                q_nb: t0.q_nb,
            },
        );
        let steps = duration_s * rate_hz;
        let mut max_h = 0.0f64;
        let frame = LocalNed::new(t0.position);
        let mut last = (0.0, 0.0, 0.0);
        for i in 0..steps {
            let inc = truth.increment(i * dt_us, (i + 1) * dt_us);
            let s = *ins.update(&inc);
            if (i + 1) % rate_hz == 0 || i + 1 == steps {
                let tr = truth.at(s.t_us as f64 * 1e-6);
                let d = frame.geodetic_to_ned(&s.position) - frame.geodetic_to_ned(&tr.position);
                let h = d.xy().norm();
                max_h = max_h.max(h);
                last = (h, d.z.abs(), attitude_error_angle(&tr.q_nb, &s.q_nb));
            }
        }
        (last.0, last.1, last.2, max_h)
    }

    #[test]
    fn stationary_one_hour_perfect_sensors() {
        // GIVEN perfect sensors at rest (Earth rate in the gyro signal)
        let origin = Geodetic::from_degrees(40.1, -105.15, 1600.0);
        let truth = TruthModel::new(
            Stationary {
                q_lb: quat_from_euler(0.02, -0.03, 1.0),
            },
            origin,
            true,
        );
        // WHEN the mechanisation runs for one hour at 100 Hz
        let (h, _v, att, max_h) =
            run_on_increments(&truth, MechanisationConfig::default(), 100, 3600);
        // THEN horizontal drift < 1 m and attitude drift < 0.01°
        println!(
            "stationary 1 h: horizontal {h:.3e} m (max {max_h:.3e}), attitude {:.3e} deg",
            att.to_degrees()
        );
        assert!(max_h < 1.0, "horizontal drift {max_h} m");
        assert!(
            att.to_degrees() < 0.01,
            "attitude drift {} deg",
            att.to_degrees()
        );
    }

    #[test]
    fn coning_motion_attitude_error_below_1e6_rad() {
        let origin = Geodetic::from_degrees(-33.9, 18.4, 50.0);
        let coning = Coning {
            half_angle_rad: 2f64.to_radians(),
            rate_radps: std::f64::consts::TAU,
        };
        let truth = TruthModel::new(coning, origin, true);
        let (_, _, att, _) = run_on_increments(&truth, MechanisationConfig::default(), 100, 60);
        println!("coning 2°, 1 Hz, 60 s at 100 Hz: attitude error {att:.3e} rad");
        assert!(att < 1e-6, "coning attitude error {att} rad");
        // Without the coning correction the same motion drifts far more:
        // the test is able to see the correction at work.
        let plain = MechanisationConfig {
            coning_sculling: false,
            ..MechanisationConfig::default()
        };
        let (_, _, att_plain, _) = run_on_increments(&truth, plain, 100, 60);
        println!("  without coning correction: {att_plain:.3e} rad");
        assert!(att_plain > 100.0 * att.max(1e-9));
    }

    #[test]
    fn constant_rate_turn_attitude_error_below_1e6_rad() {
        let origin = Geodetic::from_degrees(60.0, 25.0, 0.0);
        let turn = ConstantRateTurn {
            q_lb0: quat_from_euler(0.1, 0.05, -2.0),
            omega_b_radps: Vector3::new(0.2, -0.1, 0.6),
        };
        let truth = TruthModel::new(turn, origin, true);
        let (_, _, att, _) = run_on_increments(&truth, MechanisationConfig::default(), 100, 60);
        println!("constant-rate turn 60 s at 100 Hz: attitude error {att:.3e} rad");
        assert!(att < 1e-6, "turn attitude error {att} rad");
    }

    fn circle() -> TruthModel<CoordinatedCircle> {
        let speed = 20.0;
        let radius = 200.0;
        let bank = (speed * speed / (radius * 9.81f64)).atan();
        TruthModel::new(
            CoordinatedCircle {
                radius_m: radius,
                speed_mps: speed,
                height_m: 300.0,
                bank_rad: bank,
            },
            Geodetic::from_degrees(47.4, 8.5, 400.0),
            true,
        )
    }

    /// GIVEN the circle's exact increments, and the same increments as an
    /// IMU turned by a fixed 2° rotation `R` would deliver them (`R Δθ`,
    /// `R Δv`, both triads turned alike) with its start attitude turned to
    /// match (`C' = C Rᵀ`)
    /// WHEN both are mechanised for 60 s
    /// THEN position and velocity agree to rounding and the attitudes differ
    /// by exactly `R`: a rotation shared by gyro and accelerometer is an
    /// attitude error, invisible to GPS (why only misalignments relative to
    /// one triad are observable: docs/ESTIMATOR.md).
    #[test]
    fn a_rotated_imu_navigates_identically_with_its_attitude_rotated() {
        let truth = circle();
        let r = UnitQuaternion::from_scaled_axis(
            Vector3::new(0.6, -1.4, 1.0).normalize() * 2f64.to_radians(),
        );
        let t0 = truth.at(0.0);
        let start = |q_nb: UnitQuaternion<f64>| NavState {
            t_us: 0,
            position: t0.position,
            vel_ned_mps: t0.vel_ned_mps,
            q_nb,
        };
        let mut body = Strapdown::new(MechanisationConfig::default(), start(t0.q_nb));
        let mut turned =
            Strapdown::new(MechanisationConfig::default(), start(t0.q_nb * r.inverse()));
        let frame = LocalNed::new(t0.position);
        let (mut dp, mut dv, mut datt) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..6000u64 {
            let inc = truth.increment(i * 10_000, (i + 1) * 10_000);
            let mut rot = inc;
            rot.dtheta_rad = r * inc.dtheta_rad;
            rot.dvel_mps = r * inc.dvel_mps;
            let a = *body.update(&inc);
            let b = *turned.update(&rot);
            dp = dp.max(
                (frame.geodetic_to_ned(&a.position) - frame.geodetic_to_ned(&b.position)).norm(),
            );
            dv = dv.max((a.vel_ned_mps - b.vel_ned_mps).norm());
            datt = datt.max(attitude_error_angle(&a.q_nb, &(b.q_nb * r)));
        }
        println!("rotated IMU, 60 s: position {dp:.2e} m, velocity {dv:.2e} m/s, attitude ∘ R {datt:.2e} rad");
        assert!(dp < 1e-6 && dv < 1e-9 && datt < 1e-9, "{dp} {dv} {datt}");
    }

    #[test]
    fn circle_20mps_position_error_below_10cm() {
        let (h, v, att, max_h) =
            run_on_increments(&circle(), MechanisationConfig::default(), 100, 60);
        println!("circle 20 m/s, 60 s at 100 Hz: horizontal {h:.3e} m (max {max_h:.3e}), vertical {v:.3e} m, attitude {att:.3e} rad");
        assert!(max_h < 0.1 && v < 0.1, "circle error {max_h} m / {v} m");
    }

    #[test]
    fn circle_error_is_second_order() {
        // The largest horizontal error over the run, at 100, 200 and 400 Hz:
        // a second-order scheme divides it by ≈ 4 per doubling.
        let e: Vec<f64> = [100, 200, 400]
            .iter()
            .map(|&hz| run_on_increments(&circle(), MechanisationConfig::default(), hz, 60).3)
            .collect();
        let r1 = e[0] / e[1];
        let r2 = e[1] / e[2];
        println!("circle max horizontal error 100/200/400 Hz: {:.3e} {:.3e} {:.3e} m; ratios {r1:.2} {r2:.2}", e[0], e[1], e[2]);
        assert!(
            (3.0..5.5).contains(&r1) && (3.0..5.5).contains(&r2),
            "ratios {r1} {r2}"
        );
    }

    #[test]
    fn rate_samples_with_jitter_and_drops_keep_second_order() {
        // Rate samples (as MAVLink delivers them) at irregular intervals on the
        // circle: jitter ±20 % and every 7th sample dropped. The error must
        // stay small and shrink ≈ 4× when the mean rate doubles.
        let truth = circle();
        let run = |base_us: u64| -> f64 {
            let mut integ = RateIntegrator::default();
            let t0 = truth.at(0.0);
            let mut ins = Strapdown::new(
                MechanisationConfig::default(),
                NavState {
                    t_us: 0,
                    position: t0.position,
                    vel_ned_mps: t0.vel_ned_mps,
                    q_nb: t0.q_nb,
                },
            );
            let frame = LocalNed::new(t0.position);
            let mut t = 0u64;
            let mut i = 0u64;
            let mut max_h = 0.0f64;
            while t <= 60_000_000 {
                if i % 7 != 3 {
                    if let Ok(Some(inc)) = integ.push(&truth.imu_sample(t)) {
                        let s = *ins.update(&inc);
                        let tr = truth.at(s.t_us as f64 * 1e-6);
                        let d = frame.geodetic_to_ned(&s.position)
                            - frame.geodetic_to_ned(&tr.position);
                        max_h = max_h.max(d.xy().norm());
                    }
                }
                // Deterministic jitter in [0.8, 1.2] of the base interval.
                let jitter = ((i * 7919) % 401) as f64 / 1000.0 + 0.8;
                t += (base_us as f64 * jitter) as u64;
                i += 1;
            }
            max_h
        };
        let e1 = run(10_000);
        let e2 = run(5_000);
        println!("jittered rate samples: max horizontal error {e1:.3e} m (≈100 Hz), {e2:.3e} m (≈200 Hz), ratio {:.2}", e1 / e2);
        assert!(e1 < 0.1);
        assert!(e1 / e2 > 3.0, "ratio {}", e1 / e2);
    }

    #[test]
    fn earth_rate_switch_matches_non_rotating_truth() {
        // With the Earth taken as non-rotating in both truth and
        // mechanisation, the result is as exact as with rotation.
        let turn = ConstantRateTurn {
            q_lb0: UnitQuaternion::identity(),
            omega_b_radps: Vector3::new(0.0, 0.0, 0.3),
        };
        let truth = TruthModel::new(turn, Geodetic::from_degrees(10.0, 10.0, 0.0), false);
        let cfg = MechanisationConfig {
            earth_rate: false,
            ..MechanisationConfig::default()
        };
        let (h, _, att, _) = run_on_increments(&truth, cfg, 100, 60);
        assert!(h < 1e-6 && att < 1e-9, "{h} {att}");
        // The mismatch (mechanisation models Earth rate the gyros did not
        // sense) shows up as the expected drift: about ω_ie·t of attitude.
        let (_, _, att_wrong, _) =
            run_on_increments(&truth, MechanisationConfig::default(), 100, 60);
        let expect = crate::geodesy::WGS84_OMEGA_IE_RADPS * 60.0;
        assert!(
            (att_wrong - expect).abs() < 0.05 * expect,
            "{att_wrong} vs {expect}"
        );
    }
}
