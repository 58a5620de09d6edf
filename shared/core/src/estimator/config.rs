//! Estimator configuration. Every field has a documented default; the whole
//! struct deserialises from TOML (`#[serde(default)]`, unknown fields rejected).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::layout::{StateLayout, StateSelection};
use super::upstream_delay;
use crate::increment::RateIntegratorConfig;
use crate::strapdown::MechanisationConfig;

/// Which filter estimates the error state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// Sigma-point (unscented) error-state filter propagating the paper's
    /// exact nonlinear error equations (1)–(2) with the full rotation `ΔA(Δλ)`.
    Nonlinear,
    /// The classical small-angle linearised error-state EKF (`ΔA ≈ I + [φ×]`):
    /// the baseline every accuracy figure is compared with.
    LinearEkf,
}

/// How a feedback turns the attitude block of the covariance
/// (`estimator::attitude_reset_jacobian` / `attitude_reset_rotation` /
/// `reset_observability_constrained`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttitudeReset {
    /// By the attitude error's own reset Jacobian `J_l(φ̂) ≈ I + ½[φ̂×]`
    /// alone (the default until 2026-12-17): leaks information along the
    /// rotation both triads share.
    AttitudeError,
    /// By the whole fed-back rotation `exp([φ̂×])`: keeps the rotation both
    /// sensor triads share unobservable (honest tilt), but slows the
    /// heading's convergence from an unknown start (docs/ESTIMATOR.md).
    WholeRotation,
    /// Observability-constrained: the attitude error's own Jacobian, plus
    /// the coupling to the misalignments' shared (antisymmetric) part that
    /// maps the triads' shared rotation at the old estimate onto the same
    /// rotation at the new one (`estimator::reset_observability_constrained`). The
    /// default.
    #[default]
    ObservabilityConstrained,
}

/// How estimates are fed back (the paper's Fig. 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CorrectionScheme {
    /// Output correction only (`Wobs`): the strapdown runs uncorrected and the
    /// filter's error estimate is added to its outputs.
    OpenLoop,
    /// Compensation (`Wcorr`): navigation errors are reset into the strapdown
    /// and sensor-error estimates are fed back to the inputs through an
    /// integrator (astatism of first order).
    ClosedLoop,
    /// Both feedbacks: closed loop plus a second integrator in the corrector
    /// (the bias drift rates, estimated by the filter as six more error
    /// states and fed back, extrapolate the compensation between
    /// measurements) — astatism of second order.
    TwoLoop,
}

/// Process noise of the error model (continuous-time figures).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessNoise {
    /// Gyro white noise (angle random walk), rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Accelerometer white noise (velocity random walk), m/s²/√Hz.
    pub accel_noise_density: f64,
    /// Gyro bias Gauss–Markov steady-state σ, rad/s.
    pub gyro_bias_sigma: f64,
    /// Gyro bias correlation time, s (the paper: 10–50 s for MEMS).
    pub gyro_bias_tau_s: f64,
    /// Accelerometer bias Gauss–Markov steady-state σ, m/s².
    pub accel_bias_sigma: f64,
    /// Accelerometer bias correlation time, s.
    pub accel_bias_tau_s: f64,
    /// Two-loop only: 1σ of the gyro bias drift rate, rad/s² (prior and
    /// Gauss–Markov steady state, correlation time
    /// `two_loop_rate_time_constant_s`).
    pub gyro_bias_rate_sigma: f64,
    /// Two-loop only: 1σ of the accelerometer bias drift rate, m/s³.
    pub accel_bias_rate_sigma: f64,
    /// With `states.in_run_bias` only: random walk of the constant bias
    /// parts, rad/s/√s — the drift that is neither constant nor
    /// mean-reverting (temperature, ageing).
    pub gyro_bias_random_walk: f64,
    /// With `states.in_run_bias` only: the accelerometer's, m/s²/√s.
    pub accel_bias_random_walk: f64,
    /// Scale-factor and misalignment random walk, 1/√s.
    pub scale_random_walk: f64,
    /// Latency random walk, s/√s.
    pub latency_random_walk: f64,
    /// Lever-arm random walk, m/√s.
    pub lever_arm_random_walk: f64,
    /// Multiplies every process-noise density (1 = as configured). Set below
    /// 1 only to study an over-confident filter.
    pub scale: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        // Consumer MEMS (ICM-426xx class, `imu_error::ImuPrior::consumer`):
        // white noise about 2× the datasheet density (vibration, quantisation
        // and the unmodelled temperature drift), bias noise covering the
        // prior's in-run Gauss–Markov part plus its thermal drift during a
        // warm-up. Chosen with `mavins-sim eval consistency|outage --config`;
        // see docs/ACCURACY.md. The gyro bias σ was 3e-4 until 2026-12-17:
        // after the attitude-reset fix that left the attitude NEES below its
        // band (2.10); 2e-4 puts it back in (2.98) and, with innovation
        // matching on (before it: RMS 0.289 m), keeps drive_0708's RMS with
        // GNSS at 0.05 m.
        Self {
            gyro_noise_density: 1.0e-4,
            accel_noise_density: 1.4e-3,
            gyro_bias_sigma: 2e-4,
            gyro_bias_tau_s: 30.0,
            accel_bias_sigma: 0.006,
            accel_bias_tau_s: 30.0,
            // Two-loop's drift rates: 7e-6 rad/s² is 0.12 °/s in 5 min, a
            // consumer gyro warming up (0.005–0.02 °/s/°C over 10–20 °C).
            // Larger tracks a ramp faster, but the z-bias uncertainty it
            // adds loosens the heading (`eval heading`, seed 1: 78/100 at
            // 1.5e-5, 81 at 1e-5, 86 at 7e-6, 86 at 5e-6; `eval astatism`
            // ramp ratio 0.18 / 0.22 / 0.30 at 1.5e-5 / 7e-6 / 5e-6, seeds
            // 11 and 21 at 7e-6: 0.25 / 0.28; measured 2026-12-17,
            // docs/ACCURACY.md).
            // The accelerometer's: 5e-5 m/s³ is 1.5 mg in 5 min (outage
            // median 48.4 m at 2e-4, 38.6 at 1e-4, 38.3 at 5e-5).
            gyro_bias_rate_sigma: 7e-6,
            accel_bias_rate_sigma: 5e-5,
            gyro_bias_random_walk: 2e-5,
            accel_bias_random_walk: 2e-4,
            scale_random_walk: 1e-5,
            latency_random_walk: 1e-4,
            lever_arm_random_walk: 1e-4,
            scale: 1.0,
        }
    }
}

/// 1σ uncertainty of the initial state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialUncertainty {
    /// Roll and pitch after levelling, rad.
    pub level_rad: f64,
    /// Heading after alignment, rad (before alignment it is unknown).
    pub heading_rad: f64,
    /// Velocity, m/s (the GPS figure is used when larger).
    pub vel_mps: f64,
    /// Position, m (the GPS figure is used when larger).
    pub pos_m: f64,
    /// Gyro bias, rad/s.
    pub gyro_bias_radps: f64,
    /// Accelerometer bias, m/s².
    pub accel_bias_mps2: f64,
    /// Scale factors (dimensionless); the accelerometer's too unless
    /// [`accel_scale`](Self::accel_scale) is set.
    pub scale: f64,
    /// Misalignment, rad; the accelerometer's too unless
    /// [`accel_misalignment_rad`](Self::accel_misalignment_rad) is set.
    pub misalignment_rad: f64,
    /// Accelerometer scale factors (dimensionless), when they differ from
    /// the gyro's: PX4 and ArduPilot send accelerometer data corrected by
    /// the user's accelerometer calibration (≈ 0.1–0.2 % left), while the
    /// gyro's scale is never calibrated. Default none (= `scale`).
    pub accel_scale: Option<f64>,
    /// Accelerometer misalignment, rad, when it differs from the gyro's
    /// (after an autopilot's accelerometer calibration ≈ 0.2°). Default
    /// none (= `misalignment_rad`).
    pub accel_misalignment_rad: Option<f64>,
    /// Lever arm, m.
    pub lever_arm_m: f64,
    /// Latencies, s.
    pub latency_s: f64,
}

impl InitialUncertainty {
    /// 1σ of the accelerometer scale factors: `accel_scale`, else `scale`.
    pub fn accel_scale_sigma(&self) -> f64 {
        self.accel_scale.unwrap_or(self.scale)
    }

    /// 1σ of the accelerometer misalignments, rad: `accel_misalignment_rad`,
    /// else `misalignment_rad`.
    pub fn accel_misalignment_sigma_rad(&self) -> f64 {
        self.accel_misalignment_rad.unwrap_or(self.misalignment_rad)
    }
}

impl Default for InitialUncertainty {
    fn default() -> Self {
        Self {
            level_rad: 2f64.to_radians(),
            heading_rad: 10f64.to_radians(),
            vel_mps: 0.5,
            pos_m: 3.0,
            gyro_bias_radps: 0.5f64.to_radians(),
            accel_bias_mps2: 0.3,
            scale: 0.01,
            misalignment_rad: 1f64.to_radians(),
            accel_scale: None,
            accel_misalignment_rad: None,
            lever_arm_m: 0.1,
            latency_s: 0.1,
        }
    }
}

/// GPS fusion settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpsFusionConfig {
    /// Innovation gate for position, in standard deviations (EKF2's
    /// `EKF2_GPS_P_GATE`): a test ratio ≥ 1 rejects.
    pub pos_gate_sigma: f64,
    /// Innovation gate for velocity, standard deviations (`EKF2_GPS_V_GATE`).
    pub vel_gate_sigma: f64,
    /// Lower bound on the horizontal position noise used in fusion, m.
    pub min_pos_noise_m: f64,
    /// Lower bound on the velocity noise used in fusion, m/s.
    pub min_vel_noise_mps: f64,
    /// Initial position-latency estimate, s (no PPS: estimated online).
    pub pos_latency_s: f64,
    /// Initial velocity-latency estimate, s.
    pub vel_latency_s: f64,
    /// Position rejected for longer than this while velocity is accepted
    /// means a glitch or a jump: the position is reset to GPS, s.
    pub glitch_reset_s: f64,
    /// GPS silent for longer than this starts dead reckoning, s.
    pub timeout_s: f64,
    /// Fraction of the reported position accuracy that is slowly varying
    /// (multipath, atmosphere, orbit): modelled as a Gauss–Markov state
    /// rather than white noise, 0–1.
    pub pos_error_correlated_fraction: f64,
    /// Correlation time of that error, s.
    pub pos_error_tau_s: f64,
    /// Accuracy assumed before the first GPS solution reports one, m.
    pub pos_error_default_m: f64,
    /// A solution reporting a horizontal accuracy above this is not used
    /// (counted as invalid), m; its vertical accuracy may be twice this.
    /// One solution claiming kilometres would otherwise open the receiver
    /// error's model so wide that any later offset is blamed on the
    /// receiver.
    pub max_h_acc_m: f64,
    /// A solution reporting a speed accuracy above this is not used, m/s.
    pub max_s_acc_mps: f64,
}

impl Default for GpsFusionConfig {
    fn default() -> Self {
        Self {
            pos_gate_sigma: 5.0,
            vel_gate_sigma: 5.0,
            min_pos_noise_m: 0.05,
            min_vel_noise_mps: 0.05,
            pos_latency_s: 0.1,
            vel_latency_s: 0.1,
            glitch_reset_s: 5.0,
            timeout_s: 1.0,
            pos_error_correlated_fraction: 0.7,
            pos_error_tau_s: 100.0,
            pos_error_default_m: 2.0,
            max_h_acc_m: 50.0,
            max_s_acc_mps: 5.0,
        }
    }
}

/// Innovation matching ([`super::innovation_matching`]): horizontal velocity
/// process noise added while the GPS velocity innovations stay larger than
/// the covariance predicts (vibration the configured densities do not cover).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InnovationMatchingConfig {
    /// Time constant of the running means of the innovation square `ν²` and
    /// its predicted variance `S`, s; 0 turns the matching off. Default 2 s
    /// (8 GPS epochs at 4 Hz).
    pub time_constant_s: f64,
    /// The ratio of the mean innovation square to the mean predicted
    /// variance above which noise is added (1 = consistent; the mean of 16
    /// χ²₁ draws exceeds 2 with probability 0.01). Default 2.
    pub threshold: f64,
    /// Each innovation square counts at most this many predicted variances
    /// (one outlier must not open the filter alone). Default 25 (the 5σ gate).
    pub gate_fraction_cap: f64,
    /// Largest white velocity noise added, m/s²/√Hz. Default 0.5.
    pub max_accel_noise_density: f64,
}

impl Default for InnovationMatchingConfig {
    fn default() -> Self {
        Self {
            time_constant_s: 2.0,
            threshold: 2.0,
            gate_fraction_cap: 25.0,
            max_accel_noise_density: 0.5,
        }
    }
}

/// Everything the estimator can be told.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// The filter.
    pub filter: FilterKind,
    /// The correction scheme (default: closed loop; see the field comment in `Default`).
    pub correction: CorrectionScheme,
    /// How each feedback turns the attitude covariance (default:
    /// observability-constrained).
    pub attitude_reset: AttitudeReset,
    /// Which optional error states are estimated.
    pub states: StateSelection,
    /// Strapdown terms.
    pub mechanisation: MechanisationConfig,
    /// Process noise.
    pub noise: ProcessNoise,
    /// Initial uncertainty.
    pub initial: InitialUncertainty,
    /// GPS fusion.
    pub gps: GpsFusionConfig,
    /// Process noise raised while the innovations exceed the covariance.
    pub innovation_matching: InnovationMatchingConfig,
    /// The test for a step of the gyro bias ([`super::bias_step`]),
    /// reported in health.
    pub bias_step: super::bias_step::BiasStepConfig,
    /// IMU stream limits.
    pub imu: RateIntegratorConfig,
    /// Lowest IMU rate the estimator accepts before it reports the input as
    /// too poor, Hz.
    pub min_imu_rate_hz: f64,
    /// Longest interval between covariance propagations, s (the strapdown
    /// runs at the IMU rate; the covariance is propagated at this rate and at
    /// every GPS epoch, as EKF2 does).
    pub covariance_interval_s: f64,
    /// GPS antenna position relative to the IMU, body FRD, m (the a-priori
    /// lever arm; estimated further when `states.lever_arm`).
    pub lever_arm_b_m: Vector3<f64>,
    /// Align heading from GPS velocity changes before the filter starts
    /// (no magnetometer needed). Off: start with heading 0 and `π` uncertainty.
    pub heading_alignment: bool,
    /// Correlation time of the two-loop bias drift rates (Gauss–Markov,
    /// σ from `noise.*_bias_rate_sigma`), s: how long a learnt drift rate
    /// is trusted to hold.
    pub two_loop_rate_time_constant_s: f64,
    /// Horizontal specific-force change needed for heading alignment, m/s
    /// (integrated horizontal velocity change seen by both GPS and IMU).
    pub alignment_min_dv_mps: f64,
    /// The in-motion alignment completes once its heading 1σ — from its
    /// own vector pairs, the residual gyro and accelerometer biases solved
    /// with it and marginalised at the filter's starting 1σ
    /// ([`super::align`]) — is at most this, rad (default 25°). An
    /// extended window (`alignment_extended_window_s`) that ends first
    /// gives its best solution. (The filter starts from the larger of the
    /// misfit rule's heading 1σ, `initial.heading_rad` at least, and this
    /// 1σ capped at 15°; docs/ESTIMATOR.md.)
    pub alignment_max_heading_sigma_rad: f64,
    /// How long an alignment window that met the velocity-change criteria
    /// goes on for its heading 1σ (`alignment_max_heading_sigma_rad`), s
    /// (default 15; a window that has not met them starts afresh after 8
    /// s). The biases' effect is carried to first order, which holds for
    /// about that long at 0.5 °/s (the second-order error β² g t³ / 6 is
    /// 0.4 m/s at 15 s).
    pub alignment_extended_window_s: f64,
    /// Seconds of input kept before the in-motion alignment and replayed
    /// through the filter when it completes, the filter starting at their
    /// beginning with the aligned attitude carried back by the gyro
    /// ([`super::replay`]). 0: the filter starts at the alignment. Default
    /// 30 (≈ 2.4 MB at 1 kHz IMU): the `heading` suite's raw consumer IMU
    /// passes 80/100 with it, 48/100 before it; 0 in
    /// [`Self::for_autopilot_imu`].
    pub alignment_replay_s: f64,
    /// Forgetting time constant of the observability monitor, s
    /// ([`super::observability`], [`super::Health::observability`]).
    /// Default 30 (the paper's 10–50 s bias correlation times).
    pub observability_window_s: f64,
    /// Measure the gyro bias while the vehicle stands still before it
    /// navigates (see [`super::stillness`]) and start from it.
    pub still_gyro_bias: bool,
    /// Measure the horizontal accelerometer bias (with the misalignment
    /// towards z it cannot be told from in a hover) from yaw turns while the
    /// vehicle holds its position before it navigates (see
    /// [`super::hover_bias`]), and fuse it at the filter's start. Default
    /// off; on in [`Self::for_autopilot_imu`]: with calibrated-accelerometer
    /// priors the split between bias and misalignment is well determined
    /// and the demo's attitude improves (median 0.99° → 0.92°), with the
    /// uncalibrated priors (1° misalignment) the `heading` suite loses 3
    /// of 48 passes (docs/ACCURACY.md).
    pub hover_accel_bias: bool,
    /// When an external attitude (the autopilot's own, MAVLink ATTITUDE:
    /// its EKF has a magnetometer) may start the filter in place of the
    /// in-motion heading alignment. Default: after a restart only, so that a
    /// link cut does not wait for the next turn; the first start stays free
    /// of the compass.
    pub external_attitude: ExternalAttitude,
    /// 1σ of the external attitude's heading, rad (its roll and pitch take
    /// `initial.level_rad`). Default 10°: a compass heading, uncalibrated.
    pub external_heading_sigma_rad: f64,
    /// Largest time between the external attitude and the start of the
    /// filter, s (it is carried over that time with the measured body
    /// rate). Default 0.3.
    pub external_attitude_max_age_s: f64,
    /// Heading 1σ, rad, below which an in-motion alignment counts as done
    /// ([`super::Health::heading_aligned`]; `mavins-onboard` sends nothing
    /// to the autopilot before). Default 3°: in the first seconds after the
    /// alignment the heading still swings by ±2–4° with each GPS update
    /// (`mavins-sim eval demo`, docs/ACCURACY.md).
    pub heading_aligned_sigma_rad: f64,
}

/// When an external attitude may start the filter
/// ([`super::Estimator::push_external_attitude`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExternalAttitude {
    /// Never: always align heading from GPS velocity changes.
    Never,
    /// After a restart (an IMU gap too long to bridge), not at the first
    /// start.
    AfterRestart,
    /// At every start, the first included.
    Always,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            filter: FilterKind::Nonlinear,
            // Two-loop is selectable and, since the sparse propagation,
            // affordable (44 states ≥ 4000× real time); on every suite but
            // the designed ramp its drift-rate states cost more than they
            // buy (heading −5/100 over three seeds, outage after the
            // testing maneuvers +19 %: docs/ESTIMATOR.md), so the default is
            // closed loop.
            correction: CorrectionScheme::ClosedLoop,
            attitude_reset: AttitudeReset::ObservabilityConstrained,
            states: StateSelection::default(),
            mechanisation: MechanisationConfig {
                earth_rate: true,
                transport_rate: true,
                coning_sculling: true,
            },
            noise: ProcessNoise::default(),
            initial: InitialUncertainty::default(),
            gps: GpsFusionConfig::default(),
            innovation_matching: InnovationMatchingConfig::default(),
            bias_step: super::bias_step::BiasStepConfig::default(),
            imu: RateIntegratorConfig::default(),
            min_imu_rate_hz: 40.0,
            covariance_interval_s: 0.25,
            lever_arm_b_m: Vector3::zeros(),
            heading_alignment: true,
            two_loop_rate_time_constant_s: 300.0,
            alignment_min_dv_mps: 3.0,
            alignment_max_heading_sigma_rad: 25f64.to_radians(),
            alignment_extended_window_s: 15.0,
            alignment_replay_s: 30.0,
            observability_window_s: 30.0,
            still_gyro_bias: true,
            hover_accel_bias: false,
            external_attitude: ExternalAttitude::AfterRestart,
            external_heading_sigma_rad: 10f64.to_radians(),
            external_attitude_max_age_s: 0.3,
            heading_aligned_sigma_rad: 3f64.to_radians(),
        }
    }
}

/// A setting outside its allowed range (from a configuration file).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {why}")]
pub struct InvalidSetting {
    /// Dotted field name, e.g. `noise.gyro_bias_sigma`.
    pub field: &'static str,
    /// The value as given.
    pub value: f64,
    /// What is allowed.
    pub why: &'static str,
}

impl InvalidSetting {
    /// `Ok` when `ok`, else the setting `field` = `value` with `why`.
    pub(crate) fn unless(
        ok: bool,
        field: &'static str,
        value: f64,
        why: &'static str,
    ) -> Result<(), Self> {
        if ok {
            Ok(())
        } else {
            Err(Self { field, value, why })
        }
    }
}

impl EstimatorConfig {
    /// Checks every number the filter's covariance is built from: noise
    /// densities and σ finite and ≥ 0, correlation times > 0 (∞ allowed: a
    /// random walk), initial 1σ finite and > 0, intervals finite and > 0. A
    /// NaN here would turn every covariance into NaN; a negative density
    /// would make it indefinite. And the input limits (`imu.*`,
    /// `gps.max_*`) > 0.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let check = |field, value, ok, why| InvalidSetting::unless(ok, field, value, why);
        let n = &self.noise;
        for (field, v) in [
            ("noise.gyro_noise_density", n.gyro_noise_density),
            ("noise.accel_noise_density", n.accel_noise_density),
            ("noise.gyro_bias_sigma", n.gyro_bias_sigma),
            ("noise.accel_bias_sigma", n.accel_bias_sigma),
            ("noise.gyro_bias_rate_sigma", n.gyro_bias_rate_sigma),
            ("noise.accel_bias_rate_sigma", n.accel_bias_rate_sigma),
            ("noise.gyro_bias_random_walk", n.gyro_bias_random_walk),
            ("noise.accel_bias_random_walk", n.accel_bias_random_walk),
            ("noise.scale_random_walk", n.scale_random_walk),
            ("noise.latency_random_walk", n.latency_random_walk),
            ("noise.lever_arm_random_walk", n.lever_arm_random_walk),
            ("noise.scale", n.scale),
            ("imu.gap_rate_random_walk", self.imu.gap_rate_random_walk),
            ("imu.gap_accel_random_walk", self.imu.gap_accel_random_walk),
        ] {
            check(
                field,
                v,
                v.is_finite() && v >= 0.0,
                "must be a finite number ≥ 0",
            )?;
        }
        let gps = &self.gps;
        for (field, v) in [
            ("gps.max_h_acc_m", gps.max_h_acc_m),
            ("gps.max_s_acc_mps", gps.max_s_acc_mps),
            ("imu.max_gap_s", self.imu.max_gap_s),
            ("imu.max_gyro_radps", self.imu.max_gyro_radps),
            ("imu.max_accel_mps2", self.imu.max_accel_mps2),
            (
                "imu.max_angular_accel_radps2",
                self.imu.max_angular_accel_radps2,
            ),
            ("imu.max_jerk_mps3", self.imu.max_jerk_mps3),
        ] {
            check(field, v, v > 0.0, "must be > 0 (inf: no limit)")?;
        }
        for (field, v) in [
            ("imu.gyro_lowpass_hz", self.imu.gyro_lowpass_hz),
            ("imu.accel_lowpass_hz", self.imu.accel_lowpass_hz),
        ] {
            check(
                field,
                v,
                crate::lowpass::is_valid_cutoff_hz(v),
                "must be 0 (the autopilot does not filter) or a cutoff of 1–1000 Hz",
            )?;
        }
        check(
            "imu.integration_interval_s",
            self.imu.integration_interval_s,
            upstream_delay::is_valid_integration_interval_s(self.imu.integration_interval_s),
            "must be 0 (instantaneous samples) or 0.0001–0.05 s (PX4: 1 / IMU_INTEG_RATE)",
        )?;
        check(
            "imu.gyro_notch_delay_s",
            self.imu.gyro_notch_delay_s,
            upstream_delay::is_valid_notch_delay_s(self.imu.gyro_notch_delay_s),
            "must be 0 (no notch) to 0.05 s (the summed delay of the autopilot's gyro notches)",
        )?;
        let b = &self.bias_step;
        check(
            "bias_step.window_s",
            b.window_s,
            b.window_s.is_finite() && b.window_s >= 0.0,
            "must be a finite number ≥ 0 s (0: the test is off)",
        )?;
        check(
            "bias_step.threshold",
            b.threshold,
            b.threshold.is_finite() && b.threshold > 0.0,
            "must be a finite χ² threshold > 0 (30: 4e-8 per axis and update)",
        )?;
        check(
            "bias_step.min_updates",
            f64::from(b.min_updates),
            b.min_updates >= 1,
            "must be at least 1",
        )?;
        check(
            "alignment_max_heading_sigma_rad",
            self.alignment_max_heading_sigma_rad,
            self.alignment_max_heading_sigma_rad > 0.0,
            "must be > 0 rad (inf: complete on the velocity change alone)",
        )?;
        check(
            "alignment_extended_window_s",
            self.alignment_extended_window_s,
            self.alignment_extended_window_s.is_finite() && self.alignment_extended_window_s >= 8.0,
            "must be a finite number ≥ 8 s (the window it extends; 15: the default)",
        )?;
        let m = &self.innovation_matching;
        check(
            "innovation_matching.time_constant_s",
            m.time_constant_s,
            m.time_constant_s.is_finite() && m.time_constant_s >= 0.0,
            "must be a finite number ≥ 0 s (0: off)",
        )?;
        for (field, v) in [
            ("innovation_matching.threshold", m.threshold),
            ("innovation_matching.gate_fraction_cap", m.gate_fraction_cap),
        ] {
            check(
                field,
                v,
                v.is_finite() && v >= 1.0,
                "must be a finite number ≥ 1",
            )?;
        }
        check(
            "innovation_matching.max_accel_noise_density",
            m.max_accel_noise_density,
            m.max_accel_noise_density.is_finite() && m.max_accel_noise_density >= 0.0,
            "must be a finite number ≥ 0 (m/s²/√Hz)",
        )?;
        for (field, v) in [
            ("noise.gyro_bias_tau_s", n.gyro_bias_tau_s),
            ("noise.accel_bias_tau_s", n.accel_bias_tau_s),
            (
                "two_loop_rate_time_constant_s",
                self.two_loop_rate_time_constant_s,
            ),
        ] {
            check(field, v, v > 0.0, "must be > 0 s (inf: a random walk)")?;
        }
        let i = &self.initial;
        for (field, v) in [
            ("initial.level_rad", i.level_rad),
            ("initial.heading_rad", i.heading_rad),
            ("initial.vel_mps", i.vel_mps),
            ("initial.pos_m", i.pos_m),
            ("initial.gyro_bias_radps", i.gyro_bias_radps),
            ("initial.accel_bias_mps2", i.accel_bias_mps2),
            ("initial.scale", i.scale),
            ("initial.misalignment_rad", i.misalignment_rad),
            ("initial.accel_scale", i.accel_scale_sigma()),
            (
                "initial.accel_misalignment_rad",
                i.accel_misalignment_sigma_rad(),
            ),
            ("initial.lever_arm_m", i.lever_arm_m),
            ("initial.latency_s", i.latency_s),
            ("covariance_interval_s", self.covariance_interval_s),
            ("min_imu_rate_hz", self.min_imu_rate_hz),
        ] {
            check(
                field,
                v,
                v.is_finite() && v > 0.0,
                "must be a finite number > 0",
            )?;
        }
        Ok(())
    }

    /// The error-state selection the estimator runs: `states`, plus the
    /// bias drift-rate states when the correction scheme is two-loop.
    pub fn state_selection(&self) -> StateSelection {
        StateSelection {
            bias_rates: self.correction == CorrectionScheme::TwoLoop,
            ..self.states
        }
    }

    /// The error-state layout the estimator runs ([`Self::state_selection`]).
    pub fn layout(&self) -> StateLayout {
        StateLayout::new(&self.state_selection())
    }

    /// The defaults for IMU data as PX4 and ArduPilot stream it over MAVLink:
    /// corrected by the user's accelerometer calibration (bias ≈ 3 mg, scale
    /// ≈ 0.1–0.2 %, misalignment ≈ 0.2° left, plus thermal drift), so the
    /// accelerometer priors are tighter (0.05 m/s², 0.2 %, 0.2°); the gyro
    /// keeps the uncalibrated priors; the hover yaw-turn fit of the
    /// horizontal accelerometer bias is on. What `mavins-onboard` starts
    /// from.
    /// Tilt RMS on the demo 0.54° → 0.32° (`mavins-sim eval demo`,
    /// docs/ACCURACY.md).
    pub fn for_autopilot_imu() -> Self {
        let mut c = Self::default();
        c.initial.accel_bias_mps2 = 0.05;
        c.initial.accel_scale = Some(0.002);
        c.initial.accel_misalignment_rad = Some(0.2f64.to_radians());
        c.hover_accel_bias = true;
        // With accelerometer-calibrated data the alignment's own window is
        // the better start: the replay through the hover yaw turns lets the
        // gyro misalignment (1°, uncalibrated) leak into the horizontal
        // accelerometer bias and from it into the heading (`eval demo`:
        // median 0.80° / 0.77° without, 0.82° / 0.87° with; seed 1, the
        // end-to-end test's, 0.91° → 1.44°; docs/ACCURACY.md).
        c.alignment_replay_s = 0.0;
        c
    }

    /// The classical baseline: 15-state linearised EKF, closed loop, no
    /// latency or scale states, no heading alignment.
    pub fn baseline() -> Self {
        Self::default().as_baseline()
    }

    /// The baseline filter with this configuration's noise, initial
    /// uncertainty, GPS and IMU settings: what a side-by-side comparison on
    /// the same data uses.
    pub fn as_baseline(&self) -> Self {
        Self {
            filter: FilterKind::LinearEkf,
            correction: CorrectionScheme::ClosedLoop,
            states: StateSelection::core_only(),
            heading_alignment: false,
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// GIVEN a configuration with a NaN bias σ, a negative density or a
    /// zero correlation time WHEN validated THEN it is refused naming the
    /// field; the defaults and the presets pass.
    #[test]
    fn settings_that_would_break_the_covariance_are_refused_by_name() {
        for ok in [
            EstimatorConfig::default(),
            EstimatorConfig::for_autopilot_imu(),
            EstimatorConfig::baseline(),
        ] {
            assert_eq!(ok.validate(), Ok(()));
        }
        let mut c = EstimatorConfig::default();
        c.noise.gyro_bias_sigma = f64::NAN;
        assert_eq!(
            c.validate().map_err(|e| e.field),
            Err("noise.gyro_bias_sigma")
        );
        let mut c = EstimatorConfig::default();
        c.noise.accel_noise_density = -1e-3;
        assert_eq!(
            c.validate().map_err(|e| e.field),
            Err("noise.accel_noise_density")
        );
        let mut c = EstimatorConfig::default();
        c.noise.gyro_bias_tau_s = 0.0;
        assert_eq!(
            c.validate().map_err(|e| e.field),
            Err("noise.gyro_bias_tau_s")
        );
        let mut c = EstimatorConfig::default();
        c.noise.gyro_bias_tau_s = f64::INFINITY; // a random walk
        assert_eq!(c.validate(), Ok(()));
        let mut c = EstimatorConfig::default();
        c.initial.accel_scale = Some(0.0);
        let e = c.validate().expect_err("zero σ");
        assert_eq!(e.field, "initial.accel_scale");
        assert!(e.to_string().contains("initial.accel_scale = 0"), "{e}");
    }
}
