//! Health of the estimator, reported with every output, with the semantics
//! of PX4 EKF2's `estimator_status` and MAVLink's `ESTIMATOR_STATUS`: a test
//! ratio is `innovation² / (gate² · innovation variance)`, below 1 the
//! measurement is accepted, below 0.5 it is normal.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// What the estimator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Waiting for IMU data and a 3-D GPS fix.
    WaitingForGps,
    /// Levelled, heading unknown: waiting for horizontal acceleration.
    Aligning,
    /// Navigating.
    Running,
}

/// Fault and status flags.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Faults {
    /// The IMU rate fell below the configured minimum.
    pub imu_rate_low: bool,
    /// The last IMU interval was a gap bridged by holding the last sample.
    pub imu_gap: bool,
    /// The last GPS position was rejected by its innovation gate.
    pub gps_pos_rejected: bool,
    /// The last GPS velocity was rejected by its innovation gate.
    pub gps_vel_rejected: bool,
    /// The covariance needed numerical repair at least once.
    pub covariance_repaired: bool,
    /// The gyro-bias step test ([`super::bias_step`]) failed at the last
    /// update, or an episode began within the last `bias_step.window_s`:
    /// the bias moved by more than the filter believed possible.
    pub gyro_bias_step: bool,
}

/// Counters since start (monotonic).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Counters {
    /// IMU samples accepted.
    pub imu_samples: u64,
    /// IMU samples dropped (NaN, beyond the sensor's range, a rate spike,
    /// time not advancing).
    pub imu_rejected: u64,
    /// IMU gaps bridged.
    pub imu_gaps: u64,
    /// GPS solutions received.
    pub gps_received: u64,
    /// GPS solutions dropped as invalid (NaN, no 3-D fix, implausible or too
    /// inaccurate, duplicate, too old).
    pub gps_invalid: u64,
    /// GPS positions fused.
    pub gps_pos_fused: u64,
    /// GPS positions rejected by the gate.
    pub gps_pos_rejected: u64,
    /// GPS velocities fused.
    pub gps_vel_fused: u64,
    /// GPS velocities rejected by the gate, or by the in-motion alignment
    /// as outliers (`align::OUTLIER_ABS_MPS`).
    pub gps_vel_rejected: u64,
    /// Position resets (glitch recovery), as EKF2's `reset_count_pos_ne`.
    pub pos_resets: u64,
    /// Velocity resets.
    pub vel_resets: u64,
    /// Attitude (heading) resets, including the alignment and the attitude
    /// widening of a velocity reset.
    pub att_resets: u64,
    /// Filter re-initialisations after numerical trouble.
    pub filter_resets: u64,
    /// Gyro-bias step episodes ([`super::bias_step`]; with
    /// `bias_step.widen` each also counts in `att_resets`).
    pub gyro_bias_steps: u64,
}

impl Counters {
    /// Sum of all reset counters: ODOMETRY's `reset_counter` changes when it does.
    pub fn reset_total(&self) -> u64 {
        self.pos_resets + self.vel_resets + self.att_resets + self.filter_resets
    }
}

/// Health at one output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Health {
    /// Phase.
    pub phase: Phase,
    /// Latest GPS position innovation, NED, m.
    pub pos_innovation_m: Vector3<f64>,
    /// Latest GPS velocity innovation, NED, m/s.
    pub vel_innovation_mps: Vector3<f64>,
    /// Horizontal position test ratio (largest of N, E).
    pub pos_horiz_test_ratio: f64,
    /// Vertical position test ratio.
    pub pos_vert_test_ratio: f64,
    /// Velocity test ratio (largest axis).
    pub vel_test_ratio: f64,
    /// Normalised innovation squared of the last GPS fusion (dimension below).
    pub nis: f64,
    /// Degrees of freedom of `nis`.
    pub nis_dof: u32,
    /// 1σ horizontal position: semi-major axis of the N–E covariance, m.
    pub sigma_pos_horiz_m: f64,
    /// 1σ vertical position, m.
    pub sigma_pos_vert_m: f64,
    /// 1σ horizontal velocity (semi-major axis), m/s.
    pub sigma_vel_horiz_mps: f64,
    /// 1σ vertical velocity, m/s.
    pub sigma_vel_vert_mps: f64,
    /// 1σ attitude error about N, E, D (roll-ish, pitch-ish, heading), rad.
    pub sigma_att_rad: Vector3<f64>,
    /// Time since the last fused GPS measurement, s (∞ before the first).
    pub time_since_gps_fusion_s: f64,
    /// No GPS fused for longer than the timeout: the solution is dead reckoning.
    pub dead_reckoning: bool,
    /// The heading is known (EKF2's `yaw_align`): the filter started from a
    /// given state or from the autopilot's attitude, or, after an in-motion
    /// alignment, its heading 1σ has fallen below
    /// [`super::EstimatorConfig::heading_aligned_sigma_rad`] once. Reset by
    /// every (re)start that has to find the heading again, and by a
    /// velocity reset (the inertial solution diverged: its attitude 1σ is
    /// widened to at least 10° tilt and 30° heading, counted in
    /// `att_resets`).
    pub heading_aligned: bool,
    /// Estimated GPS position latency, s.
    pub gps_pos_latency_s: f64,
    /// Its 1σ, s.
    pub gps_pos_latency_sigma_s: f64,
    /// Estimated GPS velocity latency, s.
    pub gps_vel_latency_s: f64,
    /// Its 1σ, s.
    pub gps_vel_latency_sigma_s: f64,
    /// Estimated gyro bias, body, rad/s.
    pub gyro_bias_radps: Vector3<f64>,
    /// Estimated accelerometer bias, body, m/s².
    pub accel_bias_mps2: Vector3<f64>,
    /// Estimated gyro bias drift rate, body, rad/s² (two-loop; zero
    /// otherwise).
    pub gyro_bias_rate_radps2: Vector3<f64>,
    /// Estimated accelerometer bias drift rate, body, m/s³ (two-loop; zero
    /// otherwise).
    pub accel_bias_rate_mps3: Vector3<f64>,
    /// Estimated gyro scale-factor errors.
    pub gyro_scale: Vector3<f64>,
    /// Estimated accelerometer scale-factor errors.
    pub accel_scale: Vector3<f64>,
    /// Measured IMU rate, Hz.
    pub imu_rate_hz: f64,
    /// How much earlier than their stamps the IMU samples are taken to
    /// describe the motion, s: the delay of the autopilot's low-pass filter
    /// on them (`imu.gyro_lowpass_hz` / `imu.accel_lowpass_hz`) plus half
    /// its integration interval (`imu.integration_interval_s`) and the
    /// gyro's notch delay (`imu.gyro_notch_delay_s`), the larger triad's, undone by
    /// re-stamping. Every output is stamped on that time line. 0: none.
    pub imu_filter_delay_s: f64,
    /// White horizontal velocity noise innovation matching adds to the
    /// configured accelerometer density, m/s²/√Hz (0 while the GPS velocity
    /// innovations agree with the covariance; above 0 e.g. on a rough road).
    pub innovation_matched_accel_noise: f64,
    /// The factor κ ≥ 1 by which virtual outages on this run's own data
    /// found the dead-reckoned horizontal variance growth too small
    /// ([`super::outage_calibration`]); 1 when none is applied (the
    /// estimator alone always reports 1). While dead reckoning,
    /// `sigma_pos_horiz_m` already includes it.
    pub outage_sigma_factor: f64,
    /// The gyro-bias step test's ratio ([`super::bias_step`]; < 1 accepted,
    /// as EKF2's test ratios).
    pub gyro_bias_step_test_ratio: f64,
    /// Flags.
    pub faults: Faults,
    /// Counters.
    pub counters: Counters,
    /// How much the weakly observable states were learnt over the
    /// observability window ([`super::observability`]).
    pub observability: Observability,
}

/// Products of the posterior/prior variance ratios over the observability
/// window ([`super::EstimatorConfig::observability_window_s`]): 1 = not
/// learnt at all in the window, → 0 = measured well. States not estimated
/// read 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observability {
    /// Heading (attitude error about D).
    pub heading: f64,
    /// Gyro bias, body x y z.
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias, body x y z.
    pub accel_bias: Vector3<f64>,
    /// Gyro scale factors, body x y z.
    pub gyro_scale: Vector3<f64>,
    /// GPS position latency.
    pub gps_pos_latency: f64,
    /// GPS velocity latency.
    pub gps_vel_latency: f64,
}

impl Default for Observability {
    fn default() -> Self {
        Self {
            heading: 1.0,
            gyro_bias: Vector3::repeat(1.0),
            accel_bias: Vector3::repeat(1.0),
            gyro_scale: Vector3::repeat(1.0),
            gps_pos_latency: 1.0,
            gps_vel_latency: 1.0,
        }
    }
}

impl Default for Health {
    fn default() -> Self {
        Self {
            phase: Phase::WaitingForGps,
            pos_innovation_m: Vector3::zeros(),
            vel_innovation_mps: Vector3::zeros(),
            pos_horiz_test_ratio: 0.0,
            pos_vert_test_ratio: 0.0,
            vel_test_ratio: 0.0,
            nis: 0.0,
            nis_dof: 0,
            sigma_pos_horiz_m: f64::INFINITY,
            sigma_pos_vert_m: f64::INFINITY,
            sigma_vel_horiz_mps: f64::INFINITY,
            sigma_vel_vert_mps: f64::INFINITY,
            sigma_att_rad: Vector3::repeat(std::f64::consts::PI),
            time_since_gps_fusion_s: f64::INFINITY,
            dead_reckoning: false,
            heading_aligned: false,
            gps_pos_latency_s: 0.0,
            gps_pos_latency_sigma_s: 0.0,
            gps_vel_latency_s: 0.0,
            gps_vel_latency_sigma_s: 0.0,
            gyro_bias_radps: Vector3::zeros(),
            accel_bias_mps2: Vector3::zeros(),
            gyro_bias_rate_radps2: Vector3::zeros(),
            accel_bias_rate_mps3: Vector3::zeros(),
            gyro_scale: Vector3::zeros(),
            accel_scale: Vector3::zeros(),
            imu_rate_hz: 0.0,
            imu_filter_delay_s: 0.0,
            gyro_bias_step_test_ratio: 0.0,
            innovation_matched_accel_noise: 0.0,
            outage_sigma_factor: 1.0,
            faults: Faults::default(),
            counters: Counters::default(),
            observability: Observability::default(),
        }
    }
}
