//! The nonlinear error-state corrector: strapdown (`Wins`) + corrector
//! (`Wcorr`) + observer (`Wobs`), sans-I/O.
//!
//! Feed it timestamped samples ([`Estimator::push_imu`],
//! [`Estimator::push_gps`]); read the corrected solution
//! ([`Estimator::output`]) and its [`Health`]. It never reads a clock: time
//! is the samples' `t_us`. See `docs/ESTIMATOR.md` for the design.
//!
//! Control flow ("control" apart from "fusion", as in EKF2): this module owns
//! the phase machine, gating, resets and feedback; the math sits in
//! [`error_dynamics`], [`filter`], [`gps`], [`align`] and [`corrector`].

pub mod align;
pub mod bias_step;
pub mod config;
pub mod corrector;
pub mod error_dynamics;
pub mod filter;
pub mod gap;
pub mod gps;
pub mod health;
pub mod history;
pub mod hover_bias;
pub mod innovation_matching;
pub mod layout;
pub mod observability;
pub mod outage_calibration;
pub mod planning;
pub mod replay;
pub mod spike;
pub mod stillness;
pub mod upstream_delay;

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, Matrix2, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::attitude::{quat_from_rotation_vector, QuatNb};
use crate::geodesy::{
    earth_rate_ned_radps, meridian_radius_m, normal_gravity_mps2, transport_rate_ned_radps,
    transverse_radius_m, Geodetic,
};
use crate::imu_error::TriadCalibration;
use crate::increment::{ImuIncrement, IncrementError, RateIntegrator};
use crate::sample::{GpsSample, ImuSample};
use crate::strapdown::{NavState, Strapdown};

use self::align::{levelled_attitude, Alignment, MotionAligner};
use self::bias_step::BiasStepTest;
pub use self::config::{
    AttitudeReset, CorrectionScheme, EstimatorConfig, ExternalAttitude, FilterKind, InvalidSetting,
};
use self::corrector::Corrector;
use self::error_dynamics::{markov_decay, BiasDecay, Segment};
use self::filter::{ErrorFilter, FilterError};
use self::gap::{
    bridge_increment, bridge_variance, to_navigation_frame, MAX_BRIDGED_ATTITUDE_SIGMA_RAD,
    MAX_BRIDGED_GAP_S,
};
use self::gps::{GpsModel, GpsParts, NominalAt};
pub use self::health::{Counters, Faults, Health, Observability, Phase};
use self::history::{ned_offset, shift_position, History, Snapshot};
use self::hover_bias::{HoverAccelBias, HoverBiasFit};
use self::innovation_matching::InnovationMatching;
use self::layout::{Block, StateLayout};
use self::observability::ObservabilityMonitor;
use self::replay::{back_propagate, BackPropagation, Input, InputLog};
use self::spike::SpikeFilter;
use self::stillness::{StillGyroBias, StillnessConfig, StillnessDetector};
use self::upstream_delay::UpstreamDelay;
pub use self::upstream_delay::UpstreamImu;

/// Shortest stretch before the alignment worth replaying, s. The aligner's
/// own window is up to 8 s long (up to `alignment_extended_window_s` when
/// it waits for its heading 1σ): a replay of no more than that shows the
/// filter nothing new but starts it less certain (the figure-eight test,
/// which aligns 6 s after starting to move: largest heading error after
/// 60 s 3.7° without the replay, 6.6° with it).
pub const MIN_REPLAY_S: f64 = 10.0;

/// Largest σ of a hover accelerometer-bias fit that is applied, m/s².
const HOVER_BIAS_MAX_SIGMA_MPS2: f64 = 0.02;

/// Smallest noise σ given to a hover fit, m/s² (the hover's own small
/// accelerations and tilt changes the fit does not model).
const HOVER_BIAS_MIN_SIGMA_MPS2: f64 = 0.01;

/// Horizontal GPS speed below which the vehicle holds its position, m/s.
const HOLDING_SPEED_MPS: f64 = 0.3;
/// A learnt calibration further than this many prior 1σ from the prior is
/// not kept across a restart.
const PLAUSIBLE_PRIOR_SIGMAS: f64 = 4.0;
/// A calibration element the filter fed back survives a restart only when
/// the filter had learnt it: its posterior 1σ at most this fraction of the
/// 1σ the filter started from ([`Estimator::drop_unlearnt_calibration`]).
const LEARNT_SIGMA_FRACTION: f64 = 0.5;
/// The largest heading 1σ a filter starting from an in-motion alignment
/// takes from the alignment's own 1σ, rad (15°): that 1σ is ≈ 25° when a
/// window completes on it, and the cubature rule samples a heading that
/// spread poorly (docs/ESTIMATOR.md, restart probe runs silently wrong of
/// 400: uncapped 3, capped at 20° 2, at 15° 0, the misfit rule alone 1;
/// uncapped, the figure-eight test's heading after 60 s was 7.0°, 4.7°
/// with the misfit rule alone, which left a restart 3.6σ off).
const ALIGNED_HEADING_SIGMA_CAP_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// An in-motion aligner with `config`'s velocity change, heading 1σ and
/// windows, solving for the residual biases at the gyro's
/// `gyro_bias_sigma_radps` and the accelerometer's prior 1σ, its outlier
/// test allowing three of the latter.
fn new_aligner(config: &EstimatorConfig, gyro_bias_sigma_radps: f64) -> MotionAligner {
    MotionAligner::new(config.alignment_min_dv_mps)
        .with_bias_allowance(3.0 * config.initial.accel_bias_mps2)
        .with_bias_priors(gyro_bias_sigma_radps, config.initial.accel_bias_mps2)
        .with_heading_sigma_limit(config.alignment_max_heading_sigma_rad)
        .with_windows_s(align::WINDOW_S, config.alignment_extended_window_s)
}

/// The tilt 1σ a velocity reset leaves at least, rad (10°;
/// [`Estimator::recover_from_rejections`]).
const DIVERGED_TILT_SIGMA_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// The heading 1σ a velocity reset leaves at least, rad (30°).
const DIVERGED_HEADING_SIGMA_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// The corrected navigation solution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavOutput {
    /// Time of validity, µs.
    pub t_us: u64,
    /// Corrected IMU position.
    pub position: Geodetic,
    /// Corrected NED velocity, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// Corrected attitude, body → NED.
    pub q_nb: QuatNb,
    /// 1σ position, NED, m.
    pub sigma_pos_ned_m: Vector3<f64>,
    /// 1σ velocity, NED, m/s.
    pub sigma_vel_ned_mps: Vector3<f64>,
    /// 1σ attitude error about N, E, D, rad.
    pub sigma_att_rad: Vector3<f64>,
    /// Compensated body rate, rad/s.
    pub omega_b_radps: Vector3<f64>,
}

/// Why an input sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum InputError {
    /// The IMU sample was rejected (counted).
    #[error(transparent)]
    Imu(#[from] IncrementError),
    /// The GPS sample had a non-finite field (counted).
    #[error("GPS sample at {t_us} µs has a non-finite field; dropped")]
    GpsNonFinite {
        /// Time stamp, µs.
        t_us: u64,
    },
    /// The GPS sample has no 3-D fix (counted).
    #[error("GPS sample at {t_us} µs has no 3-D fix; dropped")]
    GpsNoFix {
        /// Time stamp, µs.
        t_us: u64,
    },
    /// The GPS sample cannot be a real solution, or is too inaccurate to
    /// use (counted): a latitude or longitude out of range, a height
    /// outside −2 … 100 km, a speed beyond a receiver's limit, a negative
    /// accuracy, or one above the configured maximum
    /// ([`GpsSample::implausibility`]).
    #[error("GPS sample at {t_us} µs dropped: {why}")]
    GpsImplausible {
        /// Time stamp, µs.
        t_us: u64,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The GPS sample repeats or precedes the previous one (counted).
    #[error("GPS sample at {t_us} µs is not newer than the last ({last_us} µs); dropped")]
    GpsNotNewer {
        /// Time stamp, µs.
        t_us: u64,
        /// The last accepted GPS time, µs.
        last_us: u64,
    },
}

/// The estimator.
#[derive(Debug, Clone)]
pub struct Estimator {
    config: EstimatorConfig,
    layout: StateLayout,
    phase: Phase,
    integrator: RateIntegrator,
    corrector: Corrector,
    /// The prior calibration: the corrector as constructed, with the still
    /// gyro bias once measured. A restart goes back to it when what the
    /// filter learnt is implausible ([`Self::restart`]).
    prior_corrector: Corrector,
    strapdown: Option<Strapdown>,
    filter: Option<ErrorFilter>,
    segment: Segment,
    history: History,
    aligner: MotionAligner,
    level_accel_mps2: Option<Vector3<f64>>,
    still: StillnessDetector,
    still_bias: Option<StillGyroBias>,
    hover: HoverBiasFit,
    hover_bias: Option<HoverAccelBias>,
    /// Layout indices and posterior covariance of the sensor errors the
    /// hover fit measured (kept for the filter's start).
    hover_posterior: Option<(Vec<usize>, DMatrix<f64>)>,
    /// 1σ of every error state the filter started from (its prior, before
    /// any data: [`Self::drop_unlearnt_calibration`] measures what it
    /// learnt against it).
    start_sigma: Option<DVector<f64>>,
    /// Time of the latest GPS solution and whether it showed the vehicle
    /// holding its horizontal position.
    gps_holding: Option<(u64, bool)>,
    last_raw_imu_us: Option<u64>,
    /// The angular-rate and specific-force spike test ([`spike`]).
    spikes: SpikeFilter,
    /// Re-stamps the samples by the autopilot's IMU filter delay.
    upstream: UpstreamDelay,
    last_omega_b: Vector3<f64>,
    pending_gps: VecDeque<GpsSample>,
    last_gps_us: Option<u64>,
    last_fusion_us: Option<u64>,
    pos_reject_since_us: Option<u64>,
    vel_reject_since_us: Option<u64>,
    pos_latency_s: f64,
    vel_latency_s: f64,
    lever_arm_b_m: Vector3<f64>,
    imu_dt_ema_s: Option<f64>,
    last_gps_acc_m: Option<(f64, f64)>,
    external_attitude: Option<(u64, QuatNb)>,
    /// The inputs before the alignment, replayed when it completes.
    inputs: InputLog,
    /// Replaying `inputs` (nothing is logged meanwhile).
    replaying: bool,
    /// What the measurements teach each state.
    observability: ObservabilityMonitor,
    /// Adds velocity process noise while the GPS innovations exceed `S`.
    innovation_matching: InnovationMatching,
    /// The gyro-bias step test, and when it last failed (µs).
    bias_step: BiasStepTest,
    last_bias_step_us: Option<u64>,
    health: Health,
}

impl Estimator {
    /// A new estimator with perfect prior calibration.
    pub fn new(config: EstimatorConfig) -> Self {
        Self::with_calibration(
            config,
            TriadCalibration::default(),
            TriadCalibration::default(),
        )
    }

    /// A new estimator starting from prior sensor calibrations (e.g. loaded
    /// from a calibration file).
    pub fn with_calibration(
        config: EstimatorConfig,
        gyro: TriadCalibration,
        accel: TriadCalibration,
    ) -> Self {
        let two_loop = config.correction == CorrectionScheme::TwoLoop;
        let layout = config.layout();
        let in_run = layout.has(Block::GyroBiasInRun);
        let corrector = {
            let c = Corrector::new(gyro, accel, two_loop);
            let n = &config.noise;
            if in_run {
                c.with_in_run_decay(n.gyro_bias_tau_s, n.accel_bias_tau_s)
            } else {
                c
            }
        };
        let upstream = UpstreamDelay::new(&UpstreamImu::of_config(&config.imu));
        let upstream_shift_s = upstream.shift_us() as f64 * 1e-6;
        Self {
            observability: ObservabilityMonitor::new(layout.dim(), config.observability_window_s),
            layout,
            phase: Phase::WaitingForGps,
            integrator: RateIntegrator::new(config.imu),
            corrector: corrector.clone(),
            prior_corrector: corrector,
            strapdown: None,
            filter: None,
            segment: Segment::default(),
            history: History::new(1_500_000),
            aligner: new_aligner(&config, config.initial.gyro_bias_radps),
            level_accel_mps2: None,
            still: StillnessDetector::new(StillnessConfig::default()),
            still_bias: None,
            hover: HoverBiasFit::new(),
            hover_bias: None,
            hover_posterior: None,
            start_sigma: None,
            gps_holding: None,
            last_raw_imu_us: None,
            spikes: SpikeFilter::default(),
            upstream,
            last_omega_b: Vector3::zeros(),
            pending_gps: VecDeque::new(),
            last_gps_us: None,
            last_fusion_us: None,
            pos_reject_since_us: None,
            vel_reject_since_us: None,
            pos_latency_s: config.gps.pos_latency_s,
            vel_latency_s: config.gps.vel_latency_s,
            lever_arm_b_m: config.lever_arm_b_m,
            imu_dt_ema_s: None,
            last_gps_acc_m: None,
            external_attitude: None,
            inputs: InputLog::new(if config.heading_alignment {
                config.alignment_replay_s
            } else {
                0.0
            }),
            replaying: false,
            innovation_matching: InnovationMatching::default(),
            bias_step: BiasStepTest::default(),
            last_bias_step_us: None,
            health: Health {
                imu_filter_delay_s: upstream_shift_s,
                ..Health::default()
            },
            config,
        }
    }

    /// Drops the GPS samples still waiting for fusion, so that a copy
    /// dead-reckons from now on (the virtual outages of
    /// [`outage_calibration`]).
    pub fn drop_pending_gps(&mut self) {
        self.pending_gps.clear();
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The error-state layout.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The error-state covariance (for observability analysis), if running.
    pub fn covariance(&self) -> Option<&DMatrix<f64>> {
        self.filter.as_ref().map(|f| &f.p)
    }

    /// The error-state mean (non-zero only between feedbacks, or in open loop).
    pub fn error_mean(&self) -> Option<&DVector<f64>> {
        self.filter.as_ref().map(|f| &f.x)
    }

    /// The sensor compensation in force.
    pub fn corrector(&self) -> &Corrector {
        &self.corrector
    }

    /// The observability monitor (since the filter's latest start).
    pub fn observability(&self) -> &ObservabilityMonitor {
        &self.observability
    }

    /// Health at the latest output.
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Moves to `phase`, in health too at once (an output is not made
    /// before the filter runs again, so health would otherwise still say
    /// `Running` through a restart's whole alignment).
    fn set_phase(&mut self, phase: Phase) {
        self.phase = phase;
        self.health.phase = phase;
    }

    /// Starts navigating from a known state (e.g. a dataset's protocol or a
    /// test), skipping levelling and alignment. `sigma_att_rad` is the 1σ
    /// attitude uncertainty about N, E, D.
    pub fn initialise(
        &mut self,
        state: NavState,
        sigma_att_rad: Vector3<f64>,
        sigma_vel_mps: f64,
        sigma_pos_m: f64,
    ) {
        self.start_running(
            state,
            sigma_att_rad,
            Vector3::repeat(sigma_vel_mps),
            Vector3::repeat(sigma_pos_m),
            true,
        );
    }

    /// Starts the filter. `heading_known`: the heading came from a source
    /// (a given state, the autopilot's attitude), not from an alignment whose
    /// σ must first come down ([`Health::heading_aligned`]).
    fn start_running(
        &mut self,
        state: NavState,
        sigma_att: Vector3<f64>,
        sigma_vel: Vector3<f64>,
        sigma_pos: Vector3<f64>,
        heading_known: bool,
    ) {
        self.health.heading_aligned = heading_known;
        self.hover_posterior = None;
        self.innovation_matching.reset();
        // A replay shows the filter the hover itself: fusing the fit too
        // would count the same yaw turns twice.
        if let Some(h) = self
            .hover
            .estimate()
            .filter(|_| self.config.hover_accel_bias && !self.replaying)
        {
            if h.sigma_mps2 <= HOVER_BIAS_MAX_SIGMA_MPS2 && self.fuse_hover_fit(&h).is_some() {
                self.hover_bias = Some(h);
            }
        }
        let mut p0 = self.initial_covariance(sigma_att, sigma_vel, sigma_pos);
        self.start_sigma = Some(p0.diagonal().map(|v| v.max(0.0).sqrt()));
        if let Some((idx, post)) = &self.hover_posterior {
            // What the hover fit left of the bias / misalignment uncertainty.
            for (a, &i) in idx.iter().enumerate() {
                for (b, &j) in idx.iter().enumerate() {
                    p0[(i, j)] = post[(a, b)];
                }
            }
        }
        self.filter = Some(ErrorFilter::new(
            self.config.filter,
            self.layout.clone(),
            p0,
        ));
        self.bias_step.clear();
        self.observability =
            ObservabilityMonitor::new(self.layout.dim(), self.config.observability_window_s);
        self.strapdown = Some(Strapdown::new(self.config.mechanisation, state));
        self.segment = Segment::default();
        self.history.clear();
        self.record_snapshot(
            Vector3::zeros(),
            Vector3::new(
                0.0,
                0.0,
                -normal_gravity_mps2(state.position.lat_rad, state.position.h_m),
            ),
        );
        self.set_phase(Phase::Running);
        self.refresh_health();
    }

    /// 1σ of the GPS receiver's correlated position error (horizontal,
    /// vertical), m: the configured fraction of the latest reported accuracy.
    fn gps_error_sigma(&self) -> (f64, f64) {
        let g = &self.config.gps;
        let (h, v) = self
            .last_gps_acc_m
            .unwrap_or((g.pos_error_default_m, 1.5 * g.pos_error_default_m));
        (
            g.pos_error_correlated_fraction * h,
            g.pos_error_correlated_fraction * v,
        )
    }

    fn initial_covariance(
        &self,
        sigma_att: Vector3<f64>,
        sigma_vel: Vector3<f64>,
        sigma_pos: Vector3<f64>,
    ) -> DMatrix<f64> {
        let init = &self.config.initial;
        let n = self.layout.dim();
        let mut d = DVector::zeros(n);
        let mut set = |b: Block, v: &[f64]| {
            if let Some(o) = self.layout.offset(b) {
                for (i, s) in v.iter().enumerate() {
                    d[o + i] = s * s;
                }
            }
        };
        set(Block::Attitude, sigma_att.as_slice());
        set(Block::Velocity, sigma_vel.as_slice());
        set(Block::Position, sigma_pos.as_slice());
        set(Block::GyroBias, &[self.gyro_bias_start_sigma(); 3]);
        set(Block::AccelBias, &[init.accel_bias_mps2; 3]);
        // The in-run parts start at their stationary σ.
        set(
            Block::GyroBiasInRun,
            &[self.config.noise.gyro_bias_sigma; 3],
        );
        set(
            Block::AccelBiasInRun,
            &[self.config.noise.accel_bias_sigma; 3],
        );
        set(
            Block::GyroBiasRate,
            &[self.config.noise.gyro_bias_rate_sigma; 3],
        );
        set(
            Block::AccelBiasRate,
            &[self.config.noise.accel_bias_rate_sigma; 3],
        );
        set(Block::GyroScale, &[init.scale; 3]);
        set(Block::AccelScale, &[init.accel_scale_sigma(); 3]);
        set(Block::GyroMisalignment, &[init.misalignment_rad; 6]);
        let am = init.accel_misalignment_sigma_rad();
        set(Block::AccelMisalignment, &[am; 6]);
        set(Block::LeverArm, &[init.lever_arm_m; 3]);
        set(Block::GpsPosLatency, &[init.latency_s]);
        set(Block::GpsVelLatency, &[init.latency_s]);
        let (bh, bv) = self.gps_error_sigma();
        set(Block::GpsPosBias, &[bh, bh, bv]);
        DMatrix::from_diagonal(&d)
    }

    /// Feeds an external attitude (body FRD → NED) valid at `t_us`, e.g. the
    /// autopilot's own (MAVLink ATTITUDE). Used only to start the filter,
    /// as [`EstimatorConfig::external_attitude`] allows; never fused while
    /// running. Non-finite input is ignored (false).
    pub fn push_external_attitude(&mut self, t_us: u64, q_nb: QuatNb) -> bool {
        if !q_nb.coords.iter().all(|c| c.is_finite()) {
            return false;
        }
        self.external_attitude = Some((t_us, q_nb));
        true
    }

    /// The external attitude carried to `t_us` with the latest compensated
    /// body rate, when it may start the filter then.
    fn usable_external_attitude(&self, t_us: u64) -> Option<QuatNb> {
        let allowed = match self.config.external_attitude {
            ExternalAttitude::Never => false,
            ExternalAttitude::AfterRestart => self.health.counters.filter_resets > 0,
            ExternalAttitude::Always => true,
        };
        let (t, q) = self.external_attitude?;
        let ahead_s = (t_us as f64 - t as f64) * 1e-6;
        if !allowed || ahead_s.abs() > self.config.external_attitude_max_age_s {
            return None;
        }
        Some(q * quat_from_rotation_vector(&(self.last_omega_b * ahead_s)))
    }

    /// Sets what the autopilot did to the IMU values it streams
    /// (`imu.gyro_lowpass_hz`, `imu.accel_lowpass_hz`,
    /// `imu.integration_interval_s`, `imu.gyro_notch_delay_s`), once the autopilot is known. Only
    /// before the first IMU sample: later the re-stamping would move the
    /// time line under the filter (and under a state given to
    /// [`Self::initialise`]). False (and nothing changed) then, or for
    /// values [`UpstreamImu::is_valid`] refuses.
    pub fn set_imu_upstream(&mut self, upstream: UpstreamImu) -> bool {
        if self.last_raw_imu_us.is_some() || self.strapdown.is_some() || !upstream.is_valid() {
            return false;
        }
        self.config.imu.gyro_lowpass_hz = upstream.gyro_lowpass_hz;
        self.config.imu.accel_lowpass_hz = upstream.accel_lowpass_hz;
        self.config.imu.integration_interval_s = upstream.integration_interval_s;
        self.config.imu.gyro_notch_delay_s = upstream.gyro_notch_delay_s;
        self.upstream = UpstreamDelay::new(&upstream);
        self.health.imu_filter_delay_s = self.upstream.shift_us() as f64 * 1e-6;
        true
    }

    /// Feeds one IMU sample. Returns the corrected solution when navigating.
    pub fn push_imu(&mut self, sample: &ImuSample) -> Result<Option<NavOutput>, InputError> {
        if !sample.is_finite() {
            self.health.counters.imu_rejected += 1;
            return Err(IncrementError::NonFinite { t_us: sample.t_us }.into());
        }
        // The logged inputs a replay pushes again passed these once.
        let checked = if self.replaying {
            None
        } else {
            let imu = &self.config.imu;
            imu.out_of_range(sample).or_else(|| {
                self.spikes
                    .spike(sample, imu.max_angular_accel_radps2, imu.max_jerk_mps3)
            })
        };
        if let Some(what) = checked {
            self.health.counters.imu_rejected += 1;
            return Err(IncrementError::OutOfRange {
                t_us: sample.t_us,
                what,
            }
            .into());
        }
        // The logged inputs are already re-stamped. A sample describing
        // motion before the time line's zero (the first milliseconds of a
        // simulation) is skipped, uncounted.
        let restamped;
        let sample = if self.replaying {
            sample
        } else if sample.t_us < self.upstream.shift_us() {
            return Ok(None);
        } else {
            restamped = self.upstream.compensate(sample);
            &restamped
        };
        if self.phase != Phase::Running && !self.replaying {
            self.inputs.push(Input::Imu(*sample));
        }
        self.observe_stillness(sample);
        let comp = self.corrector.compensate(sample);
        self.observe_hover(&comp);
        self.health.faults.imu_gap = false;
        // The last sample before this one: the interval's other end.
        let before = self.integrator.last_sample().copied();
        let mut bridged = false;
        let inc = match self.integrator.push(&comp) {
            Ok(Some(inc)) => inc,
            Ok(None) => return Ok(None),
            Err(IncrementError::Gap { gap_s, .. })
                if gap_s <= MAX_BRIDGED_GAP_S
                    && self.bridge_attitude_sigma_rad(gap_s, before.as_ref(), &comp)
                        <= MAX_BRIDGED_ATTITUDE_SIGMA_RAD =>
            {
                self.health.counters.imu_gaps += 1;
                self.health.faults.imu_gap = true;
                // Both ends, linearly between them (the trapezoid the
                // integrator uses inside `max_gap_s`); what the motion did
                // besides is covered below (`widen_for_interval`).
                bridged = true;
                bridge_increment(before.as_ref(), &comp, gap_s)
            }
            Err(IncrementError::Gap { .. }) => {
                // Too long to bridge, or hiding too much rotation: start
                // over.
                self.health.counters.imu_gaps += 1;
                self.health.faults.imu_gap = true;
                self.restart();
                return Ok(None);
            }
            Err(e) => {
                self.health.counters.imu_rejected += 1;
                return Err(e.into());
            }
        };
        self.health.counters.imu_samples += 1;
        self.track_imu_rate(inc.dt_s());
        self.last_omega_b = comp.gyro_radps;
        match self.phase {
            Phase::WaitingForGps | Phase::Aligning if bridged => {
                // The alignment's window cannot hold what the gap hid:
                // it starts afresh after it.
                self.aligner = self.new_aligner();
            }
            Phase::WaitingForGps | Phase::Aligning => {
                let a = comp.accel_mps2;
                self.level_accel_mps2 = Some(match self.level_accel_mps2 {
                    None => a,
                    Some(m) => m + (a - m) * (inc.dt_s() / 1.0).min(1.0),
                });
                self.aligner.push_increment(&inc);
            }
            Phase::Running => {
                self.navigate(&inc);
                if let (true, Some(b)) = (bridged, before) {
                    self.widen_for_interval(
                        inc.dt_s(),
                        &(comp.gyro_radps - b.gyro_radps),
                        &(comp.accel_mps2 - b.accel_mps2),
                    );
                }
            }
        }
        self.process_pending_gps(inc.t_us);
        Ok(self.output())
    }

    /// The gyro bias 1σ a filter starting now gets, rad/s: the still
    /// measurement and what the bias may have drifted since (the in-run
    /// part's own state when it has one), else the prior.
    fn gyro_bias_start_sigma(&self) -> f64 {
        match self.still_bias {
            Some(b) if self.layout.has(Block::GyroBiasInRun) => b.sigma_radps,
            Some(b) => b.sigma_radps.hypot(self.config.noise.gyro_bias_sigma),
            None => self.config.initial.gyro_bias_radps,
        }
    }

    /// An in-motion aligner for the current compensation: the residual gyro
    /// bias held to [`Self::gyro_bias_start_sigma`].
    fn new_aligner(&self) -> MotionAligner {
        new_aligner(&self.config, self.gyro_bias_start_sigma())
    }

    /// Before navigating: measures the gyro bias over still intervals and,
    /// when a new measurement is available, compensates it from now on and
    /// starts the alignment window afresh (what it integrated carried the
    /// bias).
    fn observe_stillness(&mut self, sample: &ImuSample) {
        let dt = self
            .last_raw_imu_us
            .map_or(0.0, |t| sample.t_us.saturating_sub(t) as f64 * 1e-6);
        self.last_raw_imu_us = Some(sample.t_us);
        if !self.config.still_gyro_bias || self.phase == Phase::Running || dt > 0.1 {
            return;
        }
        self.still.push(dt, &sample.gyro_radps, &sample.accel_mps2);
        let Some(b) = self.still.latest() else { return };
        if self.still_bias.is_some_and(|a| a == b) {
            return;
        }
        self.corrector.set_gyro_bias(b.bias_radps);
        self.prior_corrector.set_gyro_bias(b.bias_radps);
        self.still_bias = Some(b);
        self.aligner = self.new_aligner();
        self.integrator.reset();
    }

    /// Before navigating: fits the horizontal accelerometer bias over yaw
    /// turns made while holding position ([`hover_bias`]); the filter's
    /// start fuses the latest fit ([`Self::fuse_hover_fit`]).
    fn observe_hover(&mut self, comp: &ImuSample) {
        if !self.config.hover_accel_bias || self.phase == Phase::Running {
            return;
        }
        let Some(last) = self.integrator.last_sample().map(|s| s.t_us) else {
            return;
        };
        let dt = comp.t_us.saturating_sub(last) as f64 * 1e-6;
        let holding = self
            .gps_holding
            .is_some_and(|(t, h)| h && comp.t_us.saturating_sub(t) < 500_000);
        self.hover
            .push(dt, &comp.gyro_radps, &comp.accel_mps2, holding);
    }

    /// The hover fit as a measurement of the sensor errors at the filter's
    /// start, `y = δb_xy + δM_{xz,yz} f_z` (linear, exact update of their
    /// prior): the estimate goes into the compensation, the posterior
    /// covariance of those states into the initial covariance. (Applying it
    /// before the in-motion alignment instead, and restarting that, made
    /// the alignment worse: `mavins-sim eval demo`, docs/ACCURACY.md.)
    fn fuse_hover_fit(&mut self, h: &HoverAccelBias) -> Option<()> {
        let ob = self.layout.offset(Block::AccelBias)?;
        let init = self.config.initial;
        // States: b_x, b_y, and (when estimated) m02, m12.
        let mut idx = vec![ob, ob + 1];
        let mut prior = vec![init.accel_bias_mps2, init.accel_bias_mps2];
        if let Some(om) = self.layout.offset(Block::AccelMisalignment) {
            let m = init.accel_misalignment_sigma_rad();
            // Order m01, m02, m10, m12, m20, m21: x from z is m02, y from z m12.
            idx.extend([om + 1, om + 3]);
            prior.extend([m, m]);
        }
        let k = idx.len();
        let p = DMatrix::from_diagonal(&DVector::from_iterator(k, prior.iter().map(|s| s * s)));
        let mut hm = DMatrix::zeros(2, k);
        hm[(0, 0)] = 1.0;
        hm[(1, 1)] = 1.0;
        if k == 4 {
            hm[(0, 2)] = h.mean_fz_mps2;
            hm[(1, 3)] = h.mean_fz_mps2;
        }
        let r = h.sigma_mps2.max(HOVER_BIAS_MIN_SIGMA_MPS2).powi(2);
        let pht = &p * hm.transpose();
        let mut sm = &hm * &pht;
        sm[(0, 0)] += r;
        sm[(1, 1)] += r;
        let gain = &pht * sm.try_inverse()?;
        let y = DVector::from_column_slice(&[h.bias_xy_mps2.x, h.bias_xy_mps2.y]);
        let dx = &gain * y;
        let post = &p - &gain * pht.transpose();
        let mut x = DVector::zeros(self.layout.dim());
        for (a, &i) in idx.iter().enumerate() {
            x[i] = dx[a];
        }
        self.corrector.absorb(&self.layout, &x);
        self.hover_posterior = Some((idx, (&post + post.transpose()) * 0.5));
        Some(())
    }

    /// Whether what the filter fed back into the corrector is a
    /// calibration this sensor can have: every bias, scale factor and
    /// misalignment within [`PLAUSIBLE_PRIOR_SIGMAS`] of the prior's 1σ
    /// (`initial.*`) from the prior calibration.
    fn learnt_calibration_plausible(&self) -> bool {
        let i = &self.config.initial;
        let k = PLAUSIBLE_PRIOR_SIGMAS;
        let (g, g0) = (self.corrector.gyro(), self.prior_corrector.gyro());
        let (a, a0) = (self.corrector.accel(), self.prior_corrector.accel());
        let within = |x: f64, sigma: f64| x.is_finite() && x <= k * sigma;
        within((g.bias - g0.bias).amax(), i.gyro_bias_radps)
            && within((a.bias - a0.bias).amax(), i.accel_bias_mps2)
            && within((g.scale_factor - g0.scale_factor).amax(), i.scale)
            && within(
                (a.scale_factor - a0.scale_factor).amax(),
                i.accel_scale_sigma(),
            )
            && within(
                (g.misalignment - g0.misalignment).amax(),
                i.misalignment_rad,
            )
            && within(
                (a.misalignment - a0.misalignment).amax(),
                i.accel_misalignment_sigma_rad(),
            )
    }

    /// Puts every calibration element the filter fed back but had not
    /// learnt — posterior 1σ above [`LEARNT_SIGMA_FRACTION`] of the 1σ the
    /// filter started from (its prior: `initial.*`, or the still-bias
    /// measurement) — back to the prior calibration's value, and zeroes a
    /// two-loop drift rate it had not learnt. Such a value is what a short
    /// or poorly excited run made of its noise (a gyro bias 1.5 posterior σ
    /// off after 4 s of driving); kept over a restart, it starts the next
    /// in-motion alignment from a body frame that drifts, and the alignment
    /// does not know it (seed 163 of the restart probe: 73° off against its
    /// 10° 1σ). Without a filter nothing was fed back.
    fn drop_unlearnt_calibration(&mut self) {
        let (Some(f), Some(start)) = (&self.filter, &self.start_sigma) else {
            return;
        };
        let layout = &self.layout;
        let unlearnt = |b: Block, k: usize| {
            layout.offset(b).is_some_and(|o| {
                // A non-finite variance is not learnt either.
                let var = f.p[(o + k, o + k)];
                !var.is_finite() || var.max(0.0).sqrt() > LEARNT_SIGMA_FRACTION * start[o + k]
            })
        };
        let (g0, a0) = (*self.prior_corrector.gyro(), *self.prior_corrector.accel());
        let (mut g, mut a) = (*self.corrector.gyro(), *self.corrector.accel());
        let mut gr = self.corrector.gyro_bias_rate();
        let mut ar = self.corrector.accel_bias_rate();
        for k in 0..3 {
            if unlearnt(Block::GyroBias, k) {
                g.bias[k] = g0.bias[k];
            }
            if unlearnt(Block::AccelBias, k) {
                a.bias[k] = a0.bias[k];
            }
            if unlearnt(Block::GyroScale, k) {
                g.scale_factor[k] = g0.scale_factor[k];
            }
            if unlearnt(Block::AccelScale, k) {
                a.scale_factor[k] = a0.scale_factor[k];
            }
            if unlearnt(Block::GyroBiasRate, k) {
                gr[k] = 0.0;
            }
            if unlearnt(Block::AccelBiasRate, k) {
                ar[k] = 0.0;
            }
        }
        for (k, ij) in corrector::MISALIGNMENT_INDEX.iter().enumerate() {
            if unlearnt(Block::GyroMisalignment, k) {
                g.misalignment[*ij] = g0.misalignment[*ij];
            }
            if unlearnt(Block::AccelMisalignment, k) {
                a.misalignment[*ij] = a0.misalignment[*ij];
            }
        }
        self.corrector.set_calibration(g, a);
        self.corrector.set_bias_rates(gr, ar);
    }

    /// Starts over (a gap too long to bridge). What the filter learnt of
    /// the sensors is kept when it had learnt it
    /// ([`Self::drop_unlearnt_calibration`]) and plausible
    /// ([`Self::learnt_calibration_plausible`]);
    /// otherwise — learnt from corrupt input, or under an attitude gone
    /// wrong, and it would spoil the next alignment — the corrector goes
    /// back to the prior calibration. (A real calibration beyond 4 prior σ,
    /// e.g. a 2 °/s gyro bias with no still period to measure it, is lost
    /// too: widen `initial.*` for such a sensor. Only the constant parts
    /// are checked; an in-run part decays by itself.)
    fn restart(&mut self) {
        self.upstream.clear();
        self.drop_unlearnt_calibration();
        if !self.learnt_calibration_plausible() {
            self.corrector = self.prior_corrector.clone();
        }
        self.set_phase(Phase::WaitingForGps);
        self.health.heading_aligned = false;
        self.strapdown = None;
        self.filter = None;
        self.bias_step.clear();
        self.last_bias_step_us = None;
        self.history.clear();
        self.aligner = self.new_aligner();
        self.integrator.reset();
        self.level_accel_mps2 = None;
        self.hover.reset();
        self.hover_posterior = None;
        self.inputs.clear();
        self.health.counters.filter_resets += 1;
    }

    /// Widens the attitude and velocity covariance by what a bridged IMU
    /// gap of `dt` s (over `imu.max_gap_s`, up to 1 s) cannot know
    /// ([`gap`]): the body rate and specific force, whose ends differ by
    /// `dw_b` (rad/s) and `df_b` (m/s², body FRD), as a step at an unknown
    /// time plus a random walk of density `imu.gap_rate_random_walk` /
    /// `imu.gap_accel_random_walk` pinned at both samples; per body axis
    /// (Δ · dt)² / 12 + q² · dt³ / 12, rotated into the navigation frame with
    /// the attitude after the gap. (Not added: the cross-covariance the
    /// attitude's share of the velocity would bring.) Without this a 0.5 s
    /// gap in a roll reversal left the attitude 40° off with the filter sure
    /// of it to a degree (`eval imu-input`).
    fn widen_for_interval(&mut self, dt: f64, dw_b: &Vector3<f64>, df_b: &Vector3<f64>) {
        self.flush_segment();
        let Some(ins) = self.strapdown.as_ref() else {
            return;
        };
        let c_bn = ins.state().q_nb.to_rotation_matrix().into_inner();
        let imu = &self.config.imu;
        let att = to_navigation_frame(&c_bn, &bridge_variance(dw_b, imu.gap_rate_random_walk, dt));
        let vel = to_navigation_frame(&c_bn, &bridge_variance(df_b, imu.gap_accel_random_walk, dt));
        let layout = self.layout.clone();
        let Some(f) = self.filter.as_mut() else {
            return;
        };
        for (block, add) in [(Block::Attitude, att), (Block::Velocity, vel)] {
            if let Some(o) = layout.offset(block) {
                let mut v = f.p.view_mut((o, o), (3, 3));
                v += add;
            }
        }
        self.refresh_health();
    }

    /// The largest 1σ a bridge of `gap_s` from `before` to `after` adds to
    /// the attitude on a body axis, rad ([`gap`]).
    fn bridge_attitude_sigma_rad(
        &self,
        gap_s: f64,
        before: Option<&ImuSample>,
        after: &ImuSample,
    ) -> f64 {
        let dw = before.map_or(Vector3::zeros(), |b| after.gyro_radps - b.gyro_radps);
        bridge_variance(&dw, self.config.imu.gap_rate_random_walk, gap_s)
            .amax()
            .sqrt()
    }

    fn track_imu_rate(&mut self, dt: f64) {
        let ema = match self.imu_dt_ema_s {
            None => dt,
            Some(e) => e + (dt - e) * 0.01,
        };
        self.imu_dt_ema_s = Some(ema);
        self.health.imu_rate_hz = if ema > 0.0 { 1.0 / ema } else { 0.0 };
        self.health.faults.imu_rate_low = self.health.imu_rate_hz < self.config.min_imu_rate_hz;
    }

    fn frame_terms(&self, s: &NavState) -> (Vector3<f64>, Vector3<f64>, f64) {
        let m = &self.config.mechanisation;
        let w_ie = if m.earth_rate {
            earth_rate_ned_radps(s.position.lat_rad)
        } else {
            Vector3::zeros()
        };
        let w_en = if m.transport_rate {
            transport_rate_ned_radps(&s.position, &s.vel_ned_mps)
        } else {
            Vector3::zeros()
        };
        let r = (meridian_radius_m(s.position.lat_rad) * transverse_radius_m(s.position.lat_rad))
            .sqrt()
            + s.position.h_m;
        let g = normal_gravity_mps2(s.position.lat_rad, s.position.h_m);
        (w_ie + w_en, 2.0 * w_ie + w_en, 2.0 * g / r)
    }

    fn navigate(&mut self, inc: &ImuIncrement) {
        let Some(ins) = self.strapdown.as_mut() else {
            return;
        };
        let before = *ins.state();
        let after = *ins.update(inc);
        let dt = inc.dt_s();
        let c_bn = before.q_nb.to_rotation_matrix().into_inner();
        let (w_in, w_cor, grad) = self.frame_terms(&before);
        self.segment.add_step(
            &c_bn,
            &inc.dtheta_rad,
            &inc.dvel_mps,
            dt,
            &w_in,
            &w_cor,
            grad,
            self.layout.has(Block::GyroMisalignment),
        );
        self.corrector.advance(dt);
        let accel = if dt > 0.0 {
            (after.vel_ned_mps - before.vel_ned_mps) / dt
        } else {
            Vector3::zeros()
        };
        let sf = if dt > 0.0 {
            c_bn * inc.dvel_mps / dt
        } else {
            Vector3::zeros()
        };
        self.record_snapshot(accel, sf);
        if self.segment.dt_s >= self.config.covariance_interval_s {
            self.flush_segment();
        }
    }

    fn record_snapshot(&mut self, accel: Vector3<f64>, sf: Vector3<f64>) {
        if let Some(ins) = &self.strapdown {
            let s = ins.state();
            self.history.push(Snapshot {
                t_us: s.t_us,
                position: s.position,
                vel_ned_mps: s.vel_ned_mps,
                q_nb: s.q_nb,
                accel_ned_mps2: accel,
                specific_force_ned_mps2: sf,
                omega_b_radps: self.last_omega_b,
            });
        }
    }

    /// Discrete process noise over `t` seconds, per state.
    fn process_noise(&self, t: f64) -> DVector<f64> {
        let n = &self.config.noise;
        let k = n.scale;
        let mut q = DVector::zeros(self.layout.dim());
        let mut set = |b: Block, v: f64| {
            if let Some(r) = self.layout.range(b) {
                for i in r {
                    q[i] = v * k;
                }
            }
        };
        set(Block::Attitude, n.gyro_noise_density.powi(2) * t);
        set(Block::Velocity, n.accel_noise_density.powi(2) * t);
        let gm = |sigma: f64, tau: f64| {
            if tau > 0.0 && tau.is_finite() {
                sigma * sigma * (1.0 - (-2.0 * t / tau).exp())
            } else {
                sigma * sigma * t
            }
        };
        if self.layout.has(Block::GyroBiasInRun) {
            // The constant residuals walk slowly (temperature, ageing); the
            // in-run parts carry the Gauss–Markov noise (and decay, `decay`).
            set(Block::GyroBias, n.gyro_bias_random_walk.powi(2) * t);
            set(Block::AccelBias, n.accel_bias_random_walk.powi(2) * t);
            set(
                Block::GyroBiasInRun,
                gm(n.gyro_bias_sigma, n.gyro_bias_tau_s),
            );
            set(
                Block::AccelBiasInRun,
                gm(n.accel_bias_sigma, n.accel_bias_tau_s),
            );
        } else {
            set(Block::GyroBias, gm(n.gyro_bias_sigma, n.gyro_bias_tau_s));
            set(Block::AccelBias, gm(n.accel_bias_sigma, n.accel_bias_tau_s));
        }
        let rate_tau = self.config.two_loop_rate_time_constant_s;
        set(Block::GyroBiasRate, gm(n.gyro_bias_rate_sigma, rate_tau));
        set(Block::AccelBiasRate, gm(n.accel_bias_rate_sigma, rate_tau));
        let rw = n.scale_random_walk.powi(2) * t;
        set(Block::GyroScale, rw);
        set(Block::AccelScale, rw);
        set(Block::GyroMisalignment, rw);
        set(Block::AccelMisalignment, rw);
        set(Block::LeverArm, n.lever_arm_random_walk.powi(2) * t);
        set(Block::GpsPosLatency, n.latency_random_walk.powi(2) * t);
        set(Block::GpsVelLatency, n.latency_random_walk.powi(2) * t);
        // Innovation matching: the horizontal velocity noise the innovations
        // show the configured densities lack (not scaled by `noise.scale`:
        // it is measured, not configured).
        let added = self.innovation_matching.added_velocity_noise(
            &self.config.innovation_matching,
            self.strapdown.as_ref().map_or(0, |ins| ins.state().t_us),
        );
        if let Some(r) = self.layout.range(Block::Velocity) {
            for i in r.take(2) {
                q[i] += added * t;
            }
        }
        // The GPS error is a stationary Gauss–Markov process: its noise is
        // not scaled by `noise.scale` (it describes the receiver, not us).
        if let Some(r) = self.layout.range(Block::GpsPosBias) {
            let (bh, bv) = self.gps_error_sigma();
            let tau = self.config.gps.pos_error_tau_s;
            let f = if tau > 0.0 && tau.is_finite() {
                1.0 - (-2.0 * t / tau).exp()
            } else {
                0.0
            };
            for (k, i) in r.enumerate() {
                let sig = if k < 2 { bh } else { bv };
                q[i] = sig * sig * f;
            }
        }
        q
    }

    fn decay(&self, t: f64) -> BiasDecay {
        let d = |tau: f64| markov_decay(t, tau);
        BiasDecay {
            gyro: d(self.config.noise.gyro_bias_tau_s),
            accel: d(self.config.noise.accel_bias_tau_s),
            gps: d(self.config.gps.pos_error_tau_s),
            gyro_in_run: d(self.config.noise.gyro_bias_tau_s),
            accel_in_run: d(self.config.noise.accel_bias_tau_s),
        }
    }

    /// Propagates the covariance over the accumulated segment.
    fn flush_segment(&mut self) {
        if self.segment.dt_s <= 0.0 {
            return;
        }
        let seg = std::mem::take(&mut self.segment);
        let q = self.process_noise(seg.dt_s);
        let decay = self.decay(seg.dt_s);
        // The bias error is the corrector's residual: a random constant (the
        // part of the turn-on bias not yet learnt, held by the integrator)
        // plus the Gauss–Markov in-run part. Its covariance therefore does
        // not decay; the GM process adds its noise σ²(1 − e^{−2T/τ}). Only
        // the mean (non-zero in open loop) decays with e^{−T/τ}.
        // With `states.in_run_bias` the in-run parts are states of their
        // own and decay, mean and covariance, as Gauss–Markov processes.
        let no_decay = BiasDecay {
            gyro: 1.0,
            accel: 1.0,
            ..decay
        };
        let layout = self.layout.clone();
        let result = match self.filter.as_mut() {
            Some(f) => {
                let r = f.propagate(&seg, no_decay, &q);
                for (b, d) in [
                    (Block::GyroBias, decay.gyro),
                    (Block::AccelBias, decay.accel),
                ] {
                    if let Some(range) = layout.range(b) {
                        for i in range {
                            f.x[i] *= d;
                        }
                    }
                }
                r
            }
            None => return,
        };
        self.handle_filter_result(result.map(|_| ()));
        // The propagation leaves a small mean (the cubature's second-order
        // shift). Fed back at once, as after every fusion, the mean stays
        // zero and the next propagation or fusion takes the six-point rule
        // (`ErrorFilter::propagate_fast`, exact there) instead of all 2n
        // points: through a GPS outage too.
        self.feed_back_residual_mean();
        self.refresh_health();
    }

    /// Feeds back a mean left by the propagation (closed loop and two-loop;
    /// open loop keeps it), so the six-point rules stay exact.
    fn feed_back_residual_mean(&mut self) {
        if self.config.correction != CorrectionScheme::OpenLoop
            && self
                .filter
                .as_ref()
                .is_some_and(|f| !f.attitude_subspace_exact())
        {
            self.feedback();
        }
    }

    fn handle_filter_result(&mut self, r: Result<(), FilterError>) {
        if let Some(f) = &self.filter {
            self.health.faults.covariance_repaired |= f.repairs > 0;
        }
        if r.is_err() {
            // Numerical trouble: keep the strapdown, restart the covariance.
            self.health.counters.filter_resets += 1;
            let init = &self.config.initial;
            let p0 = self.initial_covariance(
                Vector3::new(init.level_rad, init.level_rad, init.heading_rad),
                Vector3::repeat(init.vel_mps),
                Vector3::repeat(init.pos_m),
            );
            self.start_sigma = Some(p0.diagonal().map(|v| v.max(0.0).sqrt()));
            self.filter = Some(ErrorFilter::new(
                self.config.filter,
                self.layout.clone(),
                p0,
            ));
        }
    }

    /// Feeds one GPS solution (its `t_us` is the arrival time). It is fused
    /// once the IMU has reached that time.
    pub fn push_gps(&mut self, sample: &GpsSample) -> Result<(), InputError> {
        self.health.counters.gps_received += 1;
        if !sample.is_finite() {
            self.health.counters.gps_invalid += 1;
            return Err(InputError::GpsNonFinite { t_us: sample.t_us });
        }
        if !sample.fix_type.is_3d() {
            self.health.counters.gps_invalid += 1;
            return Err(InputError::GpsNoFix { t_us: sample.t_us });
        }
        if let Some(why) =
            sample.implausibility(self.config.gps.max_h_acc_m, self.config.gps.max_s_acc_mps)
        {
            self.health.counters.gps_invalid += 1;
            return Err(InputError::GpsImplausible {
                t_us: sample.t_us,
                why,
            });
        }
        if let Some(last) = self.last_gps_us {
            if sample.t_us <= last {
                self.health.counters.gps_invalid += 1;
                return Err(InputError::GpsNotNewer {
                    t_us: sample.t_us,
                    last_us: last,
                });
            }
        }
        self.last_gps_us = Some(sample.t_us);
        self.gps_holding = Some((
            sample.t_us,
            sample.vel_ned_mps.xy().norm() < HOLDING_SPEED_MPS,
        ));
        if self.phase != Phase::Running && !self.replaying {
            self.inputs.push(Input::Gps(Box::new(*sample)));
        }
        self.pending_gps.push_back(*sample);
        if let Some(t) = self.integrator.last_sample().map(|s| s.t_us) {
            self.process_pending_gps(t);
        }
        Ok(())
    }

    fn process_pending_gps(&mut self, imu_t_us: u64) {
        while let Some(g) = self.pending_gps.front().copied() {
            if g.t_us > imu_t_us {
                break;
            }
            self.pending_gps.pop_front();
            self.process_gps(&g, imu_t_us);
        }
    }

    fn latency_s(&self, b: Block) -> f64 {
        let nominal = if b == Block::GpsPosLatency {
            self.pos_latency_s
        } else {
            self.vel_latency_s
        };
        let err = match (&self.filter, self.layout.offset(b)) {
            (Some(f), Some(o)) => f.x[o],
            _ => 0.0,
        };
        (nominal + err).clamp(0.0, 1.0)
    }

    /// Times of validity (position, velocity) of a GPS solution that
    /// arrived at `t_us`, at the current latency estimates, µs.
    fn gps_valid_times(&self, t_us: u64) -> (u64, u64) {
        let back = |b: Block| t_us.saturating_sub((self.latency_s(b) * 1e6) as u64);
        (back(Block::GpsPosLatency), back(Block::GpsVelLatency))
    }

    fn process_gps(&mut self, g: &GpsSample, now_us: u64) {
        let (t_pos, t_vel) = self.gps_valid_times(g.t_us);
        if self.phase != Phase::Running {
            if let Some(q) = self.usable_external_attitude(now_us) {
                let state = self.state_from_gps(g, q, now_us, t_pos, t_vel);
                let i = self.config.initial;
                self.health.counters.att_resets += 1;
                self.start_running(
                    state,
                    Vector3::new(
                        i.level_rad,
                        i.level_rad,
                        self.config.external_heading_sigma_rad,
                    ),
                    Vector3::repeat(i.vel_mps.max(g.s_acc_mps)),
                    Vector3::new(
                        i.pos_m.max(g.h_acc_m),
                        i.pos_m.max(g.h_acc_m),
                        i.pos_m.max(g.v_acc_m),
                    ),
                    true,
                );
                return;
            }
        }
        match self.phase {
            Phase::WaitingForGps => {
                if self.config.heading_alignment {
                    let grav = normal_gravity_mps2(g.position.lat_rad, g.position.h_m);
                    let before = self.aligner.outliers();
                    let done = self.aligner.push_gps_velocity(t_vel, &g.vel_ned_mps, grav);
                    self.count_alignment_outliers(before);
                    if done.is_none() {
                        self.set_phase(Phase::Aligning);
                    }
                } else if let Some(f) = self.level_accel_mps2 {
                    let q = levelled_attitude(&f);
                    let state = self.state_from_gps(g, q, now_us, t_pos, t_vel);
                    let i = &self.config.initial;
                    self.start_running(
                        state,
                        Vector3::new(i.level_rad, i.level_rad, std::f64::consts::PI),
                        Vector3::repeat(i.vel_mps.max(g.s_acc_mps)),
                        Vector3::new(
                            i.pos_m.max(g.h_acc_m),
                            i.pos_m.max(g.h_acc_m),
                            i.pos_m.max(g.v_acc_m),
                        ),
                        false,
                    );
                }
            }
            Phase::Aligning => {
                let grav = normal_gravity_mps2(g.position.lat_rad, g.position.h_m);
                let before = self.aligner.outliers();
                let done = self.aligner.push_gps_velocity(t_vel, &g.vel_ned_mps, grav);
                self.count_alignment_outliers(before);
                if let Some(a) = done {
                    self.absorb_alignment_gyro_bias(&a);
                    if self.start_with_replay(&a, now_us) {
                        return;
                    }
                    let state = self.state_from_gps(g, a.q_nb, a.t_us.max(now_us), t_pos, t_vel);
                    self.health.counters.att_resets += 1;
                    let (att, vel, pos) = self.aligned_sigmas(&a, g);
                    self.start_running(state, att, vel, pos, false);
                }
            }
            Phase::Running => self.fuse_gps(g, now_us, t_pos, t_vel),
        }
    }

    /// Feeds the residual gyro bias the alignment solved for with its
    /// attitude into the compensation, before the replay carries the
    /// attitude back through the logged increments and the filter starts:
    /// the attitude was fitted to the increments with that bias taken out.
    /// (Its 1σ stays the filter's starting one; `restart` drops it again
    /// unless the filter learnt it.) Measured in docs/ESTIMATOR.md ("The
    /// alignment's residual biases").
    fn absorb_alignment_gyro_bias(&mut self, a: &Alignment) {
        let gb = self.corrector.gyro().bias;
        self.corrector.set_gyro_bias(gb + a.gyro_bias_radps);
    }

    /// Counts the GPS velocities the aligner refused since it held
    /// `before` outliers, as rejected velocity fusions.
    fn count_alignment_outliers(&mut self, before: u64) {
        self.health.counters.gps_vel_rejected += self.aligner.outliers().saturating_sub(before);
    }

    /// The 1σ (attitude about N, E, D in rad; velocity, m/s; position, m)
    /// a filter starting from alignment `a` and GPS solution `g` gets.
    fn aligned_sigmas(
        &self,
        a: &Alignment,
        g: &GpsSample,
    ) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let i = self.config.initial;
        // The alignment's misfit bounds its accuracy: a misfit of r m/s
        // over a horizontal change of Δv m/s is r/Δv rad.
        // And the alignment's own heading 1σ (biases marginalised) up to
        // ALIGNED_HEADING_SIGMA_CAP_RAD.
        let heading = i
            .heading_rad
            .max(3.0 * a.residual_mps / a.horizontal_dv_mps.max(1e-3))
            .max(
                a.heading_sigma_rad
                    .unwrap_or(0.0)
                    .min(ALIGNED_HEADING_SIGMA_CAP_RAD),
            );
        (
            Vector3::new(
                i.level_rad,
                i.level_rad,
                heading.min(std::f64::consts::FRAC_PI_2),
            ),
            Vector3::repeat(i.vel_mps.max(g.s_acc_mps)),
            Vector3::new(
                i.pos_m.max(g.h_acc_m),
                i.pos_m.max(g.h_acc_m),
                i.pos_m.max(g.v_acc_m),
            ),
        )
    }

    /// Starts the filter at the beginning of the logged inputs with the
    /// alignment `a` (valid at the latest IMU sample, `now_us`) carried
    /// back by the gyro, and replays the log through it ([`replay`]).
    /// False (nothing changed but the log, which is used up) when the log
    /// is off or holds less than [`MIN_REPLAY_S`] before the alignment.
    fn start_with_replay(&mut self, a: &Alignment, now_us: u64) -> bool {
        if !self.inputs.enabled() || self.replaying {
            return false;
        }
        let items = self.inputs.take();
        let Some(t_first) = items.iter().find_map(|i| match i {
            Input::Imu(s) => Some(s.t_us),
            Input::Gps(_) => None,
        }) else {
            return false;
        };
        // Start at the first GPS solution after the first IMU sample, from
        // the IMU sample just before it.
        let Some(start) = items
            .iter()
            .position(|i| matches!(i, Input::Gps(g) if g.t_us > t_first))
        else {
            return false;
        };
        let Input::Gps(g0) = &items[start] else {
            return false;
        };
        let g0 = **g0;
        if now_us.saturating_sub(g0.t_us) < (MIN_REPLAY_S * 1e6) as u64 {
            return false;
        }
        let seed = items
            .range(..start)
            .rposition(|i| matches!(i, Input::Imu(_)))
            .unwrap_or(0);
        let imu: Vec<ImuSample> = items
            .iter()
            .skip(seed)
            .filter_map(|i| match i {
                Input::Imu(s) if s.t_us <= a.t_us => Some(*s),
                _ => None,
            })
            .collect();
        let Some(t0) = imu.first().map(|s| s.t_us) else {
            return false;
        };
        let Some(bp) = back_propagate(&imu, &self.corrector, self.config.imu, &a.q_nb) else {
            return false;
        };
        drop(imu);
        let (t_pos, t_vel) = self.gps_valid_times(g0.t_us);
        let state = self.state_from_gps(&g0, bp.q_nb, t0, t_pos, t_vel);
        let (att, vel, pos) = self.aligned_sigmas(a, &g0);
        self.health.counters.att_resets += 1;
        self.replaying = true;
        self.integrator.reset();
        self.start_running(state, att, vel, pos, false);
        self.carry_back_covariance(&bp);
        let pending = std::mem::take(&mut self.pending_gps);
        let last_gps = self.last_gps_us.take();
        let counters = self.health.counters;
        for (k, item) in items.iter().enumerate().skip(seed) {
            match item {
                Input::Imu(s) if s.t_us <= now_us => {
                    let _ = self.push_imu(s);
                }
                Input::Gps(g) if k > start && g.t_us <= now_us => {
                    let _ = self.push_gps(g);
                }
                _ => {}
            }
        }
        self.replaying = false;
        self.pending_gps.extend(pending);
        self.last_gps_us = last_gps.max(self.last_gps_us);
        // The replayed inputs were counted when they first arrived.
        let c = &mut self.health.counters;
        c.imu_samples = counters.imu_samples;
        c.imu_rejected = counters.imu_rejected;
        c.imu_gaps = counters.imu_gaps;
        c.gps_received = counters.gps_received;
        c.gps_invalid = counters.gps_invalid;
        true
    }

    /// Adds to the starting covariance what carrying the attitude back
    /// leaves: `φ(t₀) = φ(T) + G x_gyro` ([`BackPropagation`]), i.e. the
    /// covariance `T P Tᵀ` with `T = I + E_att G`.
    fn carry_back_covariance(&mut self, bp: &BackPropagation) {
        let n = self.layout.dim();
        let (Some(oa), Some(f)) = (self.layout.offset(Block::Attitude), self.filter.as_mut())
        else {
            return;
        };
        let mut t = DMatrix::<f64>::identity(n, n);
        let mut put = |b: Block, g: &dyn Fn(usize, usize) -> f64, cols: usize| {
            if let Some(o) = self.layout.offset(b) {
                for r in 0..3 {
                    for c in 0..cols {
                        t[(oa + r, o + c)] = g(r, c);
                    }
                }
            }
        };
        put(Block::GyroBias, &|r, c| bp.g_bias_s[(r, c)], 3);
        // The in-run part maps like the constant over the replayed window
        // (its decay over those seconds left out).
        put(Block::GyroBiasInRun, &|r, c| bp.g_bias_s[(r, c)], 3);
        put(Block::GyroScale, &|r, c| bp.g_scale_rad[(r, c)], 3);
        put(
            Block::GyroMisalignment,
            &|r, c| bp.g_misalignment_rad[(r, c)],
            6,
        );
        let p = &t * &f.p * t.transpose();
        f.p = (&p + p.transpose()) * 0.5;
    }

    /// A navigation state at `now_us` from a GPS solution valid earlier.
    fn state_from_gps(
        &self,
        g: &GpsSample,
        q_nb: QuatNb,
        now_us: u64,
        t_pos: u64,
        _t_vel: u64,
    ) -> NavState {
        let ahead = now_us.saturating_sub(t_pos) as f64 * 1e-6;
        let lever_n = q_nb * self.lever_arm_b_m;
        let pos = shift_position(&g.position, &(g.vel_ned_mps * ahead - lever_n));
        NavState {
            t_us: now_us,
            position: pos,
            vel_ned_mps: g.vel_ned_mps,
            q_nb,
        }
    }

    fn nominal_at(&self, t_us: u64, now_us: u64) -> Option<(Snapshot, NominalAt)> {
        let s = self.history.at(t_us).or_else(|| {
            // Slightly newer than the history (GPS latency below one IMU step).
            self.history.latest().copied().filter(|l| t_us >= l.t_us)
        })?;
        let c_bn = s.q_nb.to_rotation_matrix().into_inner();
        Some((
            s,
            NominalAt {
                c_bn,
                vel_ned_mps: s.vel_ned_mps,
                accel_ned_mps2: s.accel_ned_mps2,
                specific_force_ned_mps2: s.specific_force_ned_mps2,
                omega_b_radps: s.omega_b_radps,
                dt_back_s: now_us.saturating_sub(s.t_us) as f64 * 1e-6,
            },
        ))
    }

    fn fuse_gps(&mut self, g: &GpsSample, now_us: u64, t_pos: u64, t_vel: u64) {
        // The propagation's residual mean is fed back there, so the
        // measurement is predicted by the fast rule (`ErrorFilter::
        // predict_fast`, exact for a zero mean) instead of all 2n points.
        self.flush_segment();
        let (Some((sp, pos_at)), Some((sv, vel_at))) = (
            self.nominal_at(t_pos, now_us),
            self.nominal_at(t_vel, now_us),
        ) else {
            self.health.counters.gps_invalid += 1;
            return;
        };
        let lever = self.lever_arm_b_m;
        let y_pos = ned_offset(&sp.position, &g.position) - pos_at.c_bn * lever;
        let y_vel = g.vel_ned_mps - (sv.vel_ned_mps + vel_at.c_bn * sv.omega_b_radps.cross(&lever));
        let gc = &self.config.gps;
        // With the correlated-error states, only the white part of the
        // reported accuracy is measurement noise.
        let white = if self.layout.has(Block::GpsPosBias) {
            (1.0 - gc.pos_error_correlated_fraction.powi(2))
                .max(0.0)
                .sqrt()
        } else {
            1.0
        };
        let hp = (g.h_acc_m * white).max(gc.min_pos_noise_m);
        let vp = (g.v_acc_m * white).max(gc.min_pos_noise_m);
        let first_accuracy = self.last_gps_acc_m.is_none();
        self.last_gps_acc_m = Some((g.h_acc_m, g.v_acc_m));
        if first_accuracy {
            // The GPS error's prior came from a default accuracy: restart it
            // from the receiver's own figure.
            let (bh, bv) = self.gps_error_sigma();
            if let (Some(f), Some(r)) = (self.filter.as_mut(), self.layout.range(Block::GpsPosBias))
            {
                for (k, i) in r.enumerate() {
                    f.x[i] = 0.0;
                    for j in 0..f.p.ncols() {
                        f.p[(i, j)] = 0.0;
                        f.p[(j, i)] = 0.0;
                    }
                    f.p[(i, i)] = if k < 2 { bh * bh } else { bv * bv };
                }
            }
        }
        let sv_n = g.s_acc_mps.max(gc.min_vel_noise_mps);
        let r_all = [
            hp * hp,
            hp * hp,
            vp * vp,
            sv_n * sv_n,
            sv_n * sv_n,
            (1.5 * sv_n).powi(2),
        ];
        let y_all = [y_pos.x, y_pos.y, y_pos.z, y_vel.x, y_vel.y, y_vel.z];
        let all = GpsParts {
            position: true,
            vel_horizontal: true,
            vel_vertical: true,
        };
        let layout = self.layout.clone();
        let Some(filter) = self.filter.as_mut() else {
            return;
        };

        // Gate every component first (EKF2 test ratios).
        let model = GpsModel {
            layout: &layout,
            pos_at,
            vel_at,
            lever_arm_b_m: lever,
            parts: all,
        };
        let y6 = DVector::from_row_slice(&y_all);
        let r6 = DVector::from_row_slice(&r_all);
        let pred = match filter.predict(&model) {
            Ok(v) => v,
            Err(e) => {
                self.handle_filter_result(Err(e));
                return;
            }
        };
        let (nu, s) = pred.innovation(&y6, &r6);
        let ratio = |i: usize, gate: f64| nu[i] * nu[i] / (gate * gate * s[(i, i)]);
        let pg = gc.pos_gate_sigma;
        let vg = gc.vel_gate_sigma;
        let pos_h_ratio = ratio(0, pg).max(ratio(1, pg));
        let pos_v_ratio = ratio(2, pg);
        let vel_ratio = if g.vel_down_valid {
            ratio(3, vg).max(ratio(4, vg)).max(ratio(5, vg))
        } else {
            ratio(3, vg).max(ratio(4, vg))
        };
        let pos_ok = pos_h_ratio < 1.0 && pos_v_ratio < 1.0;
        let vel_ok = vel_ratio < 1.0;
        self.health.pos_innovation_m = Vector3::new(nu[0], nu[1], nu[2]);
        self.health.vel_innovation_mps = Vector3::new(nu[3], nu[4], nu[5]);
        self.health.pos_horiz_test_ratio = pos_h_ratio;
        self.health.pos_vert_test_ratio = pos_v_ratio;
        self.health.vel_test_ratio = vel_ratio;
        self.health.faults.gps_pos_rejected = !pos_ok;
        self.health.faults.gps_vel_rejected = !vel_ok;

        let vel_d_ok = vel_ok && g.vel_down_valid;
        let idx: Vec<usize> = [
            (pos_ok, 0usize),
            (pos_ok, 1),
            (pos_ok, 2),
            (vel_ok, 3),
            (vel_ok, 4),
            (vel_d_ok, 5),
        ]
        .iter()
        .filter(|(ok, _)| *ok)
        .map(|(_, i)| *i)
        .collect();
        if !idx.is_empty() {
            let y = DVector::from_iterator(idx.len(), idx.iter().map(|&i| y_all[i]));
            let r = DVector::from_iterator(idx.len(), idx.iter().map(|&i| r_all[i]));
            let prior = filter.p.clone();
            let x_prior = filter.x.clone();
            match filter.update_rows(&pred, &idx, &y, &r) {
                Ok(o) => {
                    self.observability.record_update(now_us, &prior, &filter.p);
                    self.health.nis = o.nis;
                    self.health.nis_dof = idx.len() as u32;
                    self.last_fusion_us = Some(now_us);
                }
                Err(e) => {
                    self.handle_filter_result(Err(e));
                    return;
                }
            }
            self.test_bias_step(now_us, &prior, &x_prior);
        }
        if vel_ok {
            self.innovation_matching.observe(
                &self.config.innovation_matching,
                now_us,
                (nu[3] * nu[3] + nu[4] * nu[4]) / 2.0,
                (s[(3, 3)] + s[(4, 4)]) / 2.0,
            );
        }
        let c = &mut self.health.counters;
        if pos_ok {
            c.gps_pos_fused += 1;
            self.pos_reject_since_us = None;
        } else {
            c.gps_pos_rejected += 1;
            self.pos_reject_since_us.get_or_insert(now_us);
        }
        if vel_ok {
            c.gps_vel_fused += 1;
            self.vel_reject_since_us = None;
        } else {
            c.gps_vel_rejected += 1;
            self.vel_reject_since_us.get_or_insert(now_us);
        }
        self.feedback();
        self.recover_from_rejections(g, now_us, t_pos);
        self.refresh_health();
    }

    /// The gyro-bias step test ([`bias_step`]) on the update just made at
    /// `now_us` from `prior` / `x_prior`; on a new episode it is counted
    /// and, with `bias_step.widen`, acted on.
    fn test_bias_step(&mut self, now_us: u64, prior: &DMatrix<f64>, x_prior: &DVector<f64>) {
        let (Some(f), Some(rg)) = (self.filter.as_mut(), self.layout.range(Block::GyroBias)) else {
            return;
        };
        // The bias is the constant part plus, when estimated, the in-run
        // part: the test takes their sum.
        let o = rg.start;
        let r = self.layout.offset(Block::GyroBiasInRun);
        let sum_x = |x: &DVector<f64>, i: usize| x[o + i] + r.map_or(0.0, |r| x[r + i]);
        let sum_var = |p: &DMatrix<f64>, i: usize| match r {
            Some(r) => p[(o + i, o + i)] + p[(r + i, r + i)] + 2.0 * p[(o + i, r + i)],
            None => p[(o + i, o + i)],
        };
        let dx = Vector3::from_fn(|i, _| sum_x(&f.x, i) - sum_x(x_prior, i));
        let dp = Vector3::from_fn(|i, _| sum_var(prior, i) - sum_var(&f.p, i));
        let cfg = self.config.bias_step;
        let starts = self.bias_step.record(&cfg, now_us, &dx, &dp);
        self.health.gyro_bias_step_test_ratio = self.bias_step.ratio();
        if !starts {
            return;
        }
        // A step: what the filter had learnt of the bias no longer holds,
        // nor the attitude it integrated. Counted; with `widen` the bias
        // variance goes back to its prior and the attitude's grows by what
        // that bias turns it by over the window (at most 30°: an attitude
        // reset, so the heading must align again). Adding to the diagonal
        // keeps P positive definite and the cross terms; the window starts
        // afresh.
        self.last_bias_step_us = Some(now_us);
        self.health.counters.gyro_bias_steps += 1;
        if !cfg.widen {
            return;
        }
        let prior_var = self.config.initial.gyro_bias_radps.powi(2);
        for i in rg.chain(r.map_or(0..0, |r| r..r + 3)) {
            f.p[(i, i)] = f.p[(i, i)].max(prior_var);
        }
        if let Some(oa) = self.layout.offset(Block::Attitude) {
            let add = (prior_var * cfg.window_s.powi(2)).min(DIVERGED_HEADING_SIGMA_RAD.powi(2));
            for i in oa..oa + 3 {
                f.p[(i, i)] += add;
            }
        }
        self.health.heading_aligned = false;
        self.health.counters.att_resets += 1;
        self.bias_step.clear();
    }

    /// Glitch recovery: a position rejected for `glitch_reset_s` while the
    /// velocity still agrees is a jump of the GPS (or of our solution): reset
    /// the position to GPS. Both rejected that long: reset both.
    fn recover_from_rejections(&mut self, g: &GpsSample, now_us: u64, t_pos: u64) {
        let limit_us = (self.config.gps.glitch_reset_s * 1e6) as u64;
        let long = |since: Option<u64>| since.is_some_and(|s| now_us.saturating_sub(s) >= limit_us);
        let pos_long = long(self.pos_reject_since_us);
        let vel_long = long(self.vel_reject_since_us);
        if !pos_long && !vel_long {
            return;
        }
        let gps_err = self.gps_error_sigma();
        let Some(ins) = self.strapdown.as_mut() else {
            return;
        };
        let mut s = *ins.state();
        let ahead = now_us.saturating_sub(t_pos) as f64 * 1e-6;
        let gc = self.config.gps;
        let mut reset_blocks = Vec::new();
        if pos_long {
            let lever_n = s.q_nb * self.lever_arm_b_m;
            s.position = shift_position(&g.position, &(g.vel_ned_mps * ahead - lever_n));
            self.health.counters.pos_resets += 1;
            self.pos_reject_since_us = None;
            let h = g.h_acc_m.max(gc.min_pos_noise_m);
            reset_blocks.push((
                Block::Position,
                [h * h, h * h, g.v_acc_m.max(gc.min_pos_noise_m).powi(2)],
            ));
            reset_blocks.push((
                Block::GpsPosBias,
                [gps_err.0.powi(2), gps_err.0.powi(2), gps_err.1.powi(2)],
            ));
        }
        if vel_long {
            s.vel_ned_mps = g.vel_ned_mps;
            self.innovation_matching.reset();
            self.health.counters.vel_resets += 1;
            self.vel_reject_since_us = None;
            let v = g.s_acc_mps.max(gc.min_vel_noise_mps).powi(2);
            reset_blocks.push((Block::Velocity, [v, v, v]));
            // Velocity rejected that long is the inertial solution that
            // diverged (a GPS glitch moves the position, not the velocity
            // too): its attitude is suspect. Widen it, so that the GPS
            // velocities now accepted can correct it (a filter sure of a
            // tilt 10° off rejects them for ever and only resets again).
            let (t, h) = (
                DIVERGED_TILT_SIGMA_RAD.powi(2),
                DIVERGED_HEADING_SIGMA_RAD.powi(2),
            );
            if let Some(f) = self.filter.as_ref() {
                if let Some(o) = self.layout.offset(Block::Attitude) {
                    let var = |i: usize, floor: f64| f.p[(o + i, o + i)].max(floor);
                    reset_blocks.push((Block::Attitude, [var(0, t), var(1, t), var(2, h)]));
                }
            }
            // Aligned again only once the heading 1σ is back below the
            // threshold; counted as an attitude reset (its covariance was),
            // so that consumers that time the heading from the last one
            // (mavins-onboard's output gate) wait again.
            self.health.heading_aligned = false;
            self.health.counters.att_resets += 1;
        }
        ins.set_state(s);
        self.history.clear();
        self.record_snapshot(Vector3::zeros(), Vector3::zeros());
        if let Some(f) = self.filter.as_mut() {
            for (b, var) in reset_blocks {
                if let Some(r) = self.layout.range(b) {
                    for i in r.clone() {
                        f.x[i] = 0.0;
                        for j in 0..f.p.ncols() {
                            f.p[(i, j)] = 0.0;
                            f.p[(j, i)] = 0.0;
                        }
                    }
                    for (k, i) in r.enumerate() {
                        f.p[(i, i)] = var[k];
                    }
                }
            }
        }
    }

    /// Feeds the estimates back according to the correction scheme (for
    /// two-loop the bias drift rates too, into the corrector's second
    /// integrator).
    fn feedback(&mut self) {
        if self.config.correction == CorrectionScheme::OpenLoop {
            return;
        }
        let Some(f) = self.filter.as_mut() else {
            return;
        };
        let Some(ins) = self.strapdown.as_mut() else {
            return;
        };
        let x = f.x.clone();
        let phi = Vector3::new(x[0], x[1], x[2]);
        let dv = Vector3::new(x[3], x[4], x[5]);
        let dp = Vector3::new(x[6], x[7], x[8]);
        let dq = quat_from_rotation_vector(&phi);
        let mut s = *ins.state();
        let q_nb_before = s.q_nb;
        s.q_nb = crate::attitude::renormalise(&(dq * s.q_nb));
        s.vel_ned_mps += dv;
        s.position = shift_position(&s.position, &dp);
        ins.set_state(s);
        self.history.apply_correction(&dq, &dv, &dp);
        self.corrector.absorb(&self.layout, &x);
        if let Some(o) = self.layout.offset(Block::GpsPosLatency) {
            self.pos_latency_s = (self.pos_latency_s + x[o]).clamp(0.0, 1.0);
        }
        if let Some(o) = self.layout.offset(Block::GpsVelLatency) {
            self.vel_latency_s = (self.vel_latency_s + x[o]).clamp(0.0, 1.0);
        }
        if let Some(o) = self.layout.offset(Block::LeverArm) {
            self.lever_arm_b_m += Vector3::new(x[o], x[o + 1], x[o + 2]);
        }
        // Reset: the new attitude error is Δλ ∘ Δλ̂⁻¹, whose covariance
        // transforms with G = J_l(φ̂) ≈ I + ½[φ̂×] ([`attitude_reset_jacobian`]);
        // by default plus the coupling to the misalignments that keeps the
        // triads' shared rotation unobservable
        // ([`reset_observability_constrained`]); or, selectable, by the
        // whole rotation ([`attitude_reset_rotation`]: keeps it too but slows
        // the heading's convergence from an unknown start, docs/ESTIMATOR.md).
        let n = self.layout.dim();
        match self.config.attitude_reset {
            AttitudeReset::AttitudeError => {
                turn_attitude_covariance(&mut f.p, &attitude_reset_jacobian(&phi));
            }
            AttitudeReset::WholeRotation => {
                turn_attitude_covariance(&mut f.p, &attitude_reset_rotation(&phi));
            }
            AttitudeReset::ObservabilityConstrained => {
                let c_nb_before = q_nb_before.to_rotation_matrix().into_inner();
                reset_observability_constrained(&mut f.p, &self.layout, &phi, &c_nb_before);
            }
        }
        // Everything is fed back except the GPS receiver's own error.
        let keep = self.layout.range(Block::GpsPosBias);
        for i in 0..n {
            if !keep.as_ref().is_some_and(|r| r.contains(&i)) {
                f.x[i] = 0.0;
            }
        }
    }

    /// Recomputes the covariance-derived health figures. The covariance
    /// and the error mean change only at covariance propagation and at
    /// fusion, so this runs there, not per IMU sample.
    fn refresh_health(&mut self) {
        let Some(f) = self.filter.as_ref() else {
            return;
        };
        let (x, p) = (&f.x, &f.p);
        let sd = |i: usize| p[(i, i)].max(0.0).sqrt();
        let semi_major = |i: usize| {
            let m = Matrix2::new(p[(i, i)], p[(i, i + 1)], p[(i + 1, i)], p[(i + 1, i + 1)]);
            m.symmetric_eigenvalues().max().max(0.0).sqrt()
        };
        // Failing at the last update, or started within the window; both
        // expire with time during an outage too (this runs at every
        // propagation).
        let window_us = (self.config.bias_step.window_s * 1e6) as u64;
        let now = self.last_raw_imu_us.unwrap_or(0);
        let recent = |t: Option<u64>| t.is_some_and(|t| now.saturating_sub(t) < window_us);
        self.health.faults.gyro_bias_step = (self.bias_step.failing()
            && recent(self.last_fusion_us))
            || recent(self.last_bias_step_us);
        let h = &mut self.health;
        h.innovation_matched_accel_noise = self
            .innovation_matching
            .added_velocity_noise(
                &self.config.innovation_matching,
                self.last_fusion_us.unwrap_or(0),
            )
            .sqrt();
        h.sigma_pos_horiz_m = semi_major(6);
        h.sigma_pos_vert_m = sd(8);
        h.sigma_vel_horiz_mps = semi_major(3);
        h.sigma_vel_vert_mps = sd(5);
        h.sigma_att_rad = Vector3::new(sd(0), sd(1), sd(2));
        h.heading_aligned |= sd(2) < self.config.heading_aligned_sigma_rad;
        let lat = |b: Block, nominal: f64| match self.layout.offset(b) {
            Some(o) => (nominal + x[o], sd(o)),
            None => (nominal, 0.0),
        };
        (h.gps_pos_latency_s, h.gps_pos_latency_sigma_s) =
            lat(Block::GpsPosLatency, self.pos_latency_s);
        (h.gps_vel_latency_s, h.gps_vel_latency_sigma_s) =
            lat(Block::GpsVelLatency, self.vel_latency_s);
        let v3 = |b: Block, base: Vector3<f64>| match self.layout.offset(b) {
            Some(o) => base + Vector3::new(x[o], x[o + 1], x[o + 2]),
            None => base,
        };
        // The bias estimate: constant part plus in-run part (zero without
        // `states.in_run_bias`), compensation and filter mean alike.
        h.gyro_bias_radps = v3(Block::GyroBias, self.corrector.gyro().bias)
            + v3(Block::GyroBiasInRun, self.corrector.gyro_in_run());
        h.accel_bias_mps2 = v3(Block::AccelBias, self.corrector.accel().bias)
            + v3(Block::AccelBiasInRun, self.corrector.accel_in_run());
        h.gyro_bias_rate_radps2 = v3(Block::GyroBiasRate, self.corrector.gyro_bias_rate());
        h.accel_bias_rate_mps3 = v3(Block::AccelBiasRate, self.corrector.accel_bias_rate());
        h.gyro_scale = v3(Block::GyroScale, self.corrector.gyro().scale_factor);
        h.accel_scale = v3(Block::AccelScale, self.corrector.accel().scale_factor);
        let now = self.strapdown.as_ref().map_or(0, |s| s.state().t_us);
        let mon = &self.observability;
        let ratio = |b: Block, k: usize| {
            self.layout
                .offset(b)
                .map_or(1.0, |o| mon.variance_ratio(o + k, now))
        };
        let r3 = |b: Block| Vector3::new(ratio(b, 0), ratio(b, 1), ratio(b, 2));
        h.observability = Observability {
            heading: ratio(Block::Attitude, 2),
            gyro_bias: r3(Block::GyroBias),
            accel_bias: r3(Block::AccelBias),
            gyro_scale: r3(Block::GyroScale),
            gps_pos_latency: ratio(Block::GpsPosLatency, 0),
            gps_vel_latency: ratio(Block::GpsVelLatency, 0),
        };
    }

    /// The corrected solution at the latest IMU time.
    pub fn output(&mut self) -> Option<NavOutput> {
        let ins = self.strapdown.as_ref()?;
        let f = self.filter.as_ref()?;
        let s = *ins.state();
        let x = &f.x;
        // Output correction (Wobs): the error estimate on top of the strapdown.
        let phi = Vector3::new(x[0], x[1], x[2]);
        let q = crate::attitude::renormalise(&(quat_from_rotation_vector(&phi) * s.q_nb));
        let vel = s.vel_ned_mps + Vector3::new(x[3], x[4], x[5]);
        let pos = shift_position(&s.position, &Vector3::new(x[6], x[7], x[8]));
        let p = &f.p;
        let sd = |i: usize| p[(i, i)].max(0.0).sqrt();
        let h = &mut self.health;
        h.phase = self.phase;
        h.time_since_gps_fusion_s = self
            .last_fusion_us
            .map_or(f64::INFINITY, |t| s.t_us.saturating_sub(t) as f64 * 1e-6);
        h.dead_reckoning = h.time_since_gps_fusion_s > self.config.gps.timeout_s;
        let out = NavOutput {
            t_us: s.t_us,
            position: pos,
            vel_ned_mps: vel,
            q_nb: q,
            sigma_pos_ned_m: Vector3::new(sd(6), sd(7), sd(8)),
            sigma_vel_ned_mps: Vector3::new(sd(3), sd(4), sd(5)),
            sigma_att_rad: Vector3::new(sd(0), sd(1), sd(2)),
            omega_b_radps: self.last_omega_b,
        };
        let finite = out.position.is_finite()
            && out.vel_ned_mps.iter().all(|v| v.is_finite())
            && out.q_nb.coords.iter().all(|v| v.is_finite());
        finite.then_some(out)
    }
}

/// Jacobian of the attitude-error reset `Δλ⁺ = Δλ ∘ Δλ̂⁻¹` (NED-frame
/// error, `λ = Δλ ∘ λ̂`) with respect to the error before it, at the mean
/// `φ̂` that is fed back: the left Jacobian of SO(3), `J_l(φ̂) = J_r(−φ̂) ≈
/// I + ½[φ̂×]`. (The body-frame error's reset has `I − ½[φ̂×]`; the code
/// used that until 2026-12-17, which turned every reset's attitude
/// covariance the wrong way and let the filter gain information along the
/// rotation both triads share, which GPS cannot see: docs/ACCURACY.md. Even
/// this one leaks a little along it: [`attitude_reset_rotation`].)
pub fn attitude_reset_jacobian(phi_hat: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    crate::attitude::right_jacobian(&(-phi_hat))
}

/// An alternative to [`attitude_reset_jacobian`] for the feedback
/// (`attitude_reset = "whole-rotation"`; measured, not the default): turn the attitude block of the covariance by the whole
/// rotation `exp([φ̂×])` the estimate turns by, not by the attitude error's
/// own reset Jacobian (`≈ I + ½[φ̂×]`).
///
/// Why: the gyro and accelerometer triads may share a rotation `ρ` (both
/// misalignments `−[ρ×]`, attitude error `−Ĉρ`) that no GPS measurement
/// can see. That direction turns with the estimate `Ĉ`; turning the
/// covariance by only half of `φ̂` at each feedback leaves `½[φ̂×]Ĉρ` of it
/// in observable directions, and the filter gains information it cannot
/// have (measured: the information along it +4.1e4 from the feedbacks over
/// 100 s, +6 from the GPS updates; tilt NEES per dof 1.51 with per-axis GPS
/// speed accuracy, 0.91–1.01 with this rotation; docs/ACCURACY.md). The
/// whole rotation keeps that direction in the null space exactly — an
/// observability-constrained reset; the attitude-only Jacobian differs from
/// it by `½[φ̂×]`, second order in the fed-back angle. Not the default: with
/// large heading corrections (an unknown initial heading) it is the wrong
/// transformation for the attitude error itself, and the figure-eight's
/// heading after 60 s worsens (seeds 1–3, closed loop: 6.7° / 1.8° / 1.5° →
/// 8.4° / 2.4° / 2.7°).
pub fn attitude_reset_rotation(phi_hat: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    quat_from_rotation_vector(phi_hat)
        .to_rotation_matrix()
        .into_inner()
}

/// The non-zero parts of the observability-constrained reset's attitude
/// rows ([`reset_observability_constrained`]): `J_l(φ̂)`, and (with
/// misalignment states) the 3 × 6 coupling `½K S` with the offsets of the
/// gyro and accelerometer misalignment blocks it sits at.
#[allow(clippy::type_complexity)]
fn shared_rotation_parts(
    layout: &StateLayout,
    phi_hat: &Vector3<f64>,
    c_nb: &nalgebra::Matrix3<f64>,
) -> (
    nalgebra::Matrix3<f64>,
    Option<(nalgebra::SMatrix<f64, 3, 6>, [usize; 2])>,
) {
    let jl = attitude_reset_jacobian(phi_hat);
    let (Some(g), Some(a)) = (
        layout.offset(Block::GyroMisalignment),
        layout.offset(Block::AccelMisalignment),
    ) else {
        return (jl, None);
    };
    // Each block carries the shared ρ whole; the coupling is split evenly.
    let k = (jl - attitude_reset_rotation(phi_hat)) * c_nb * 0.5;
    // ρ = S m, m = (m01, m02, m10, m12, m20, m21).
    #[rustfmt::skip]
    let s = nalgebra::SMatrix::<f64, 3, 6>::new(
        0.0, 0.0, 0.0, 0.5, 0.0, -0.5,
        0.0, -0.5, 0.0, 0.0, 0.5, 0.0,
        0.5, 0.0, -0.5, 0.0, 0.0, 0.0,
    );
    (jl, Some((k * s, [g, a])))
}

/// The observability-constrained attitude reset `P → T P Tᵀ` (`x⁺ = T x`,
/// `T` the identity below its first three rows `W`), for the
/// feedback of `φ̂` (rad, NED) at the pre-feedback attitude `Ĉ` (`c_nb`,
/// body FRD → NED): `W = [J_l(φ̂) | 0 … | ½K S | ½K S]`, with `S` taking the
/// six off-diagonal misalignment errors (m01, m02, m10, m12, m20, m21) to
/// their antisymmetric part `ρ = ((m12 − m21)/2, (m20 − m02)/2, (m01 −
/// m10)/2)` in each of the gyro and accelerometer blocks, and `K = (J_l(φ̂)
/// − exp([φ̂×])) Ĉ`.
///
/// Why: the rotation `ρ` both triads may share (attitude error `−Ĉρ`, both
/// misalignments `−[ρ×]`) is unobservable; its attitude part turns with
/// the estimate by the whole `exp([φ̂×])`, the attitude error's own reset
/// Jacobian by `J_l(φ̂) ≈ I + ½[φ̂×]`. `T` maps the shared rotation at the old
/// estimate exactly onto the one at the new (`T u(Ĉ) = u(exp([φ̂×])Ĉ)`), so
/// the feedback cannot add information along it, while an error with no
/// misalignment part is reset by `J_l(φ̂)` as before — the large heading
/// corrections of an unknown start keep their own Jacobian, which
/// [`attitude_reset_rotation`] does not. The constraint is the one of the
/// observability-constrained EKF (modified Jacobians that keep the
/// unobservable directions in the null space); the coupling is second
/// order, `½|φ̂|` times a misalignment error. Without misalignment states it
/// is `J_l(φ̂)` alone.
///
/// Computed from `W`'s non-zero blocks only: `W P = J_l P₀ + ½KS (P_g +
/// P_a)`, `W P Wᵀ` from the columns of `W P` at them.
pub fn reset_observability_constrained(
    p: &mut DMatrix<f64>,
    layout: &StateLayout,
    phi_hat: &Vector3<f64>,
    c_nb: &nalgebra::Matrix3<f64>,
) {
    let (jl, coupling) = shared_rotation_parts(layout, phi_hat, c_nb);
    let Some((ks, [g, a])) = coupling else {
        turn_attitude_covariance(p, &jl);
        return;
    };
    // W P = J_l P₀ + ½KS (P_g + P_a), rows of P.
    let mut wp = jl * p.fixed_rows::<3>(0);
    let sum = p.fixed_rows::<6>(g) + p.fixed_rows::<6>(a);
    wp += ks * sum;
    // W P Wᵀ from the columns of W P at W's non-zero columns.
    let mut block = wp.fixed_columns::<3>(0) * jl.transpose();
    let cols = wp.fixed_columns::<6>(g) + wp.fixed_columns::<6>(a);
    block += cols * ks.transpose();
    block = (block + block.transpose()) * 0.5;
    p.fixed_rows_mut::<3>(0).copy_from(&wp);
    p.fixed_columns_mut::<3>(0).copy_from(&wp.transpose());
    p.fixed_view_mut::<3, 3>(0, 0).copy_from(&block);
}

/// `P → G P Gᵀ` for `G` the identity outside its leading 3×3 (attitude)
/// block: only the first three rows and columns change (`P₀₀ → G P₀₀ Gᵀ`,
/// `P₀ⱼ → G P₀ⱼ`).
pub fn turn_attitude_covariance(p: &mut DMatrix<f64>, g: &nalgebra::Matrix3<f64>) {
    let rows = g * p.fixed_rows::<3>(0);
    p.fixed_rows_mut::<3>(0).copy_from(&rows);
    let cols = p.fixed_columns::<3>(0) * g.transpose();
    p.fixed_columns_mut::<3>(0).copy_from(&cols);
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    // Dense references for the observability-constrained reset.

    /// The reset's attitude rows `W` (3 × n) as a dense matrix, built from
    /// [`shared_rotation_parts`] ([`reset_observability_constrained`]).
    fn shared_rotation_coupling(
        layout: &StateLayout,
        phi_hat: &Vector3<f64>,
        c_nb: &nalgebra::Matrix3<f64>,
    ) -> DMatrix<f64> {
        let n = layout.dim();
        let (jl, coupling) = shared_rotation_parts(layout, phi_hat, c_nb);
        let mut w = DMatrix::zeros(3, n);
        w.fixed_view_mut::<3, 3>(0, 0).copy_from(&jl);
        if let Some((ks, offsets)) = coupling {
            for o in offsets {
                w.fixed_view_mut::<3, 6>(0, o).copy_from(&ks);
            }
        }
        w
    }

    /// `P → T P Tᵀ` for `T` the identity below its first three rows `w`
    /// (3 × n), by dense products.
    fn reset_attitude_rows(p: &mut DMatrix<f64>, w: &DMatrix<f64>) {
        let wp = w * &*p;
        let block = &wp * w.transpose();
        p.rows_mut(0, 3).copy_from(&wp);
        p.columns_mut(0, 3).copy_from(&wp.transpose());
        p.view_mut((0, 0), (3, 3))
            .copy_from(&((&block + block.transpose()) * 0.5));
    }

    fn imu(t_us: u64, gyro: [f64; 3]) -> ImuSample {
        ImuSample {
            t_us,
            gyro_radps: Vector3::from(gyro),
            accel_mps2: Vector3::new(0.0, 0.0, -9.81),
            temperature_c: None,
        }
    }

    /// GIVEN a 200 Hz stream WHEN one sample reads beyond the gyro's or the
    /// accelerometer's range, or jumps 30 rad/s or 30 g for one sample THEN
    /// it is refused and counted; a step to a new rate held for three
    /// samples is taken on the third; the range limits come from `imu.*`.
    #[test]
    fn out_of_range_and_spiking_imu_samples_are_refused_and_counted() {
        let mut est = Estimator::new(EstimatorConfig::default());
        let mut t = 0u64;
        let mut push = |est: &mut Estimator, gyro: [f64; 3]| {
            t += 5_000;
            est.push_imu(&imu(t, gyro))
        };
        for _ in 0..10 {
            assert!(push(&mut est, [0.1, 0.0, 0.0]).is_ok());
        }
        let rejected = |est: &Estimator| est.health().counters.imu_rejected;
        // Beyond 4000 °/s.
        assert!(matches!(
            push(&mut est, [80.0, 0.0, 0.0]),
            Err(InputError::Imu(IncrementError::OutOfRange { .. }))
        ));
        // A one-sample spike of 30 rad/s (limit 1000 rad/s² × 5 ms = 5 rad/s).
        assert!(push(&mut est, [0.1, 30.0, 0.0]).is_err());
        assert!(push(&mut est, [0.1, 0.0, 0.0]).is_ok());
        assert_eq!(rejected(&est), 2);
        // A held step of 20 rad/s (the limit grows with the time since the
        // last accepted sample: 5, 10, 15 rad/s): two refused, the third
        // taken.
        assert!(push(&mut est, [0.1, 0.0, 20.0]).is_err());
        assert!(push(&mut est, [0.1, 0.0, 20.0]).is_err());
        assert!(push(&mut est, [0.1, 0.0, 20.0]).is_ok());
        assert!(push(&mut est, [0.1, 0.0, 20.1]).is_ok());
        assert_eq!(rejected(&est), 4);
        // 60 g.
        let mut s = imu(t + 5_000, [0.1, 0.0, 20.1]);
        s.accel_mps2.x = 60.0 * 9.81;
        assert!(est.push_imu(&s).is_err());
        assert_eq!(rejected(&est), 5);
        // One sample of 30 g (limit 20 000 m/s³ × 5 ms = 100 m/s² from the
        // last accepted sample): refused; the next, back at 1 g, taken; a
        // 5 g step is inside the limit.
        s.t_us += 5_000;
        s.accel_mps2.x = 30.0 * 9.81;
        assert!(matches!(
            est.push_imu(&s),
            Err(InputError::Imu(IncrementError::OutOfRange { what, .. })) if what.contains("max_jerk_mps3")
        ));
        s.t_us += 5_000;
        s.accel_mps2.x = 0.0;
        assert!(est.push_imu(&s).is_ok());
        s.t_us += 5_000;
        s.accel_mps2.x = 5.0 * 9.81;
        assert!(est.push_imu(&s).is_ok());
        assert_eq!(rejected(&est), 6);
        // A wider configured range takes what the default refuses.
        let mut c = EstimatorConfig::default();
        c.imu.max_gyro_radps = 100.0;
        assert!(c.imu.out_of_range(&imu(0, [80.0, 0.0, 0.0])).is_none());
        assert!(EstimatorConfig::default()
            .imu
            .out_of_range(&imu(0, [0.0, -80.0, 0.0]))
            .is_some());
    }

    /// GIVEN learnt sensor errors WHEN the estimator restarts (a gap too
    /// long to bridge) THEN a calibration within 4 prior σ is kept, one
    /// beyond (a gyro bias of 10 prior σ) is put back to the prior.
    #[test]
    fn a_restart_keeps_a_plausible_calibration_and_drops_an_implausible_one() {
        let cfg = EstimatorConfig::default();
        let sigma = cfg.initial.gyro_bias_radps;
        for (k, kept) in [(1.0, true), (3.9, true), (10.0, false)] {
            let mut est = Estimator::new(cfg);
            est.corrector
                .set_gyro_bias(Vector3::new(0.0, k * sigma, 0.0));
            est.restart();
            let b = est.corrector.gyro().bias.y;
            if kept {
                assert!((b - k * sigma).abs() < 1e-15, "{k} σ: {b}");
            } else {
                assert_eq!(b, 0.0, "{k} σ");
            }
        }
    }

    /// An estimator with `cfg` started from a known state: level, heading
    /// north, 10 m/s north near 47° N 8° E (1σ 0.05 / 0.05 / 0.5 rad,
    /// 0.5 m/s, 2 m).
    fn running_at_10_mps(cfg: EstimatorConfig) -> Estimator {
        started_at_10_mps(cfg, QuatNb::identity(), Vector3::new(0.05, 0.05, 0.5))
    }

    /// The same start with attitude `q_nb` known to `sigma_att_rad`.
    fn started_at_10_mps(
        cfg: EstimatorConfig,
        q_nb: QuatNb,
        sigma_att_rad: Vector3<f64>,
    ) -> Estimator {
        let mut est = Estimator::new(cfg);
        est.initialise(
            NavState {
                t_us: 1_000_000,
                position: Geodetic::from_degrees(47.0, 8.0, 400.0),
                vel_ned_mps: Vector3::new(10.0, 0.0, 0.0),
                q_nb,
            },
            sigma_att_rad,
            0.5,
            2.0,
        );
        est
    }

    /// GIVEN an autopilot whose IMU filter delays its samples by 11.25 ms
    /// (20 Hz) WHEN samples stamped t arrive THEN each output is stamped
    /// t − 11 254 µs, and health says by how much; the cutoffs are set
    /// only before the first sample and before a state is given, and only
    /// to 0 or 1–1000 Hz. PX4's 5 ms interval mean on top adds 2.5 ms.
    #[test]
    fn the_autopilots_imu_filter_delay_restamps_every_sample() {
        let mut fresh = Estimator::new(EstimatorConfig::default());
        for bad in [f64::NAN, -1.0, 0.5, 2000.0] {
            assert!(
                !fresh.set_imu_upstream(UpstreamImu::lowpass(bad, 20.0)),
                "{bad}"
            );
        }
        assert!(!fresh.set_imu_upstream(UpstreamImu::interval_mean(-0.005)));
        assert!(fresh.set_imu_upstream(UpstreamImu::interval_mean(0.005)));
        assert!((fresh.health().imu_filter_delay_s - 2.5e-3).abs() < 1e-12);
        assert!(fresh.set_imu_upstream(UpstreamImu::lowpass(20.0, 0.0)));
        assert!(fresh.set_imu_upstream(UpstreamImu::lowpass(20.0, 20.0)));
        let mut cfg = EstimatorConfig::default();
        cfg.imu.gyro_lowpass_hz = 20.0;
        cfg.imu.accel_lowpass_hz = 20.0;
        let mut est = running_at_10_mps(cfg);
        assert!(
            !est.set_imu_upstream(UpstreamImu::NONE),
            "after the state was given"
        );
        let shift_us = 11_254;
        assert!((est.health().imu_filter_delay_s - 11.254e-3).abs() < 1e-12);
        let mut outputs = 0;
        for k in 1..=40u64 {
            let t_us = 1_000_000 + shift_us + k * 5_000;
            if let Ok(Some(o)) = est.push_imu(&imu(t_us, [0.0; 3])) {
                assert_eq!(o.t_us, t_us - shift_us);
                outputs += 1;
            }
        }
        assert!(outputs > 30, "{outputs} outputs");
        assert!(fresh.push_imu(&imu(1_000_000, [0.0; 3])).is_ok());
        assert!(
            !fresh.set_imu_upstream(UpstreamImu::NONE),
            "after the first sample"
        );
        // PX4's 5 ms mean: every output 2.5 ms before its sample's stamp.
        let mut cfg = EstimatorConfig::default();
        cfg.imu.integration_interval_s = 0.005;
        let mut px4 = running_at_10_mps(cfg);
        let mut outputs = 0;
        for k in 1..=40u64 {
            let t_us = 1_002_500 + k * 5_000;
            if let Ok(Some(o)) = px4.push_imu(&imu(t_us, [0.0; 3])) {
                assert_eq!(o.t_us, t_us - 2_500);
                outputs += 1;
            }
        }
        assert!(outputs > 30, "{outputs} outputs");
    }

    /// GIVEN a running filter at 200 Hz, yawed 30° and pitched 10° WHEN a
    /// 0.5 s gap (bridged) ends with the body rate 0.4 rad/s higher on x
    /// and the specific force 2 m/s² higher on y THEN the attitude and
    /// velocity covariance grow by the bridge's body-axis variances
    /// ((Δ T)² / 12 + q² T³ / 12) turned into NED by C D Cᵀ, C written out
    /// from the Euler angles (the off-diagonal terms tell C from Cᵀ), on
    /// top of the ordinary propagation (small: the filter starts with a
    /// 1 mrad attitude); a 0.2 s gap (interpolated) adds nothing beyond
    /// it.
    #[test]
    fn a_bridged_gap_widens_the_attitude_by_what_it_hides() {
        let (yaw, pitch): (f64, f64) = (30f64.to_radians(), 10f64.to_radians());
        let blocks = |est: &Estimator| {
            let p = est.covariance().expect("running");
            let at = |b: Block| {
                let o = est.layout().offset(b).expect("block");
                p.fixed_view::<3, 3>(o, o).into_owned()
            };
            (at(Block::Attitude), at(Block::Velocity))
        };
        let growth = |gap_us: u64, dw: [f64; 3], df: [f64; 3]| {
            // The accelerometer errors known well, so that the ordinary
            // propagation hardly moves the velocity over the gap.
            let mut cfg = EstimatorConfig::default();
            cfg.initial.accel_bias_mps2 = 1e-4;
            cfg.initial.accel_scale = Some(1e-6);
            cfg.initial.accel_misalignment_rad = Some(1e-6);
            let mut est = started_at_10_mps(
                cfg,
                crate::attitude::quat_from_euler(0.0, pitch, yaw),
                Vector3::repeat(1e-3),
            );
            let mut t = 1_000_000;
            for _ in 0..20 {
                t += 5_000;
                est.push_imu(&imu(t, [0.0; 3])).expect("taken");
            }
            est.flush_segment();
            let (a0, v0) = blocks(&est);
            t += gap_us;
            let mut s = imu(t, dw);
            s.accel_mps2 += Vector3::from(df);
            est.push_imu(&s).expect("taken");
            est.flush_segment();
            let (a1, v1) = blocks(&est);
            (a1 - a0, v1 - v0)
        };
        // C (body → NED) after the gap, written out: the bridge turned the
        // body by ½ (0 + 0.4 rad/s) · 0.5 s = 0.1 rad about x, so roll 0.1,
        // pitch θ, yaw ψ (C = R_z(ψ) R_y(θ) R_x(φ)).
        let roll: f64 = 0.1;
        let (cr, sr) = (roll.cos(), roll.sin());
        let (cp, sp, cy, sy) = (pitch.cos(), pitch.sin(), yaw.cos(), yaw.sin());
        let c = nalgebra::Matrix3::new(
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        );
        let cfg = EstimatorConfig::default().imu;
        let t: f64 = 0.5;
        let body = |d: [f64; 3], q: f64| {
            Vector3::from(d)
                .map(|x| (x * t).powi(2) / 12.0)
                .add_scalar(q * q * t.powi(3) / 12.0)
        };
        let want_att = c
            * nalgebra::Matrix3::from_diagonal(&body([0.4, 0.0, 0.0], cfg.gap_rate_random_walk))
            * c.transpose();
        let want_vel = c
            * nalgebra::Matrix3::from_diagonal(&body([0.0, 2.0, 0.0], cfg.gap_accel_random_walk))
            * c.transpose();
        let (att, vel) = growth(500_000, [0.4, 0.0, 0.0], [0.0, 2.0, 0.0]);
        let (att_plain, vel_plain) = growth(200_000, [0.0; 3], [0.0; 3]);
        println!("attitude growth {att:.5} want {want_att:.5} (0.2 s gap: {:.2e}); velocity growth {vel:.4} want {want_vel:.4} (0.2 s gap: {:.2e})", att_plain.amax(), vel_plain.amax());
        assert!((att - want_att).amax() < 0.02 * want_att.amax(), "attitude");
        assert!((vel - want_vel).amax() < 0.02 * want_vel.amax(), "velocity");
        assert!(att_plain.amax() < 0.01 * want_att.amax());
        assert!(vel_plain.amax() < 0.01 * want_vel.amax());
    }

    /// GIVEN a running filter that fed back a gyro bias on x and y and a
    /// z scale factor, but had learnt only x (its posterior 1σ a tenth of
    /// the prior's; y and the scale still at their priors) WHEN the
    /// estimator restarts THEN x is kept and y and the scale factor go back
    /// to the prior calibration; and health says at once that the
    /// estimator is waiting again, not still running.
    #[test]
    fn a_restart_keeps_only_what_the_filter_had_learnt() {
        let cfg = EstimatorConfig::default();
        let sigma = cfg.initial.gyro_bias_radps;
        let mut est = running_at_10_mps(cfg);
        assert_eq!(est.health().phase, Phase::Running);
        let mut g = *est.corrector.gyro();
        g.bias = Vector3::new(0.5 * sigma, 0.5 * sigma, 0.0);
        g.scale_factor.z = 0.004;
        let a = *est.corrector.accel();
        est.corrector.set_calibration(g, a);
        let o = est
            .layout
            .offset(Block::GyroBias)
            .expect("gyro bias states");
        let f = est.filter.as_mut().expect("running");
        assert!((f.p[(o, o)].sqrt() - sigma).abs() < 1e-12 * sigma);
        f.p[(o, o)] = (0.1 * sigma).powi(2);
        est.restart();
        let b = est.corrector.gyro();
        assert_eq!(b.bias.x, 0.5 * sigma, "learnt: kept");
        assert_eq!(b.bias.y, 0.0, "not learnt: the prior's");
        assert_eq!(b.scale_factor.z, 0.0, "not learnt: the prior's");
        assert_eq!(est.health().phase, Phase::WaitingForGps);
        // Two-loop: a drift rate fed back but not learnt is zeroed, one
        // learnt kept.
        let mut est = running_at_10_mps(EstimatorConfig {
            correction: CorrectionScheme::TwoLoop,
            ..cfg
        });
        let rate = Vector3::new(1e-5, 2e-5, 0.0);
        est.corrector.set_bias_rates(rate, Vector3::zeros());
        let o = est
            .layout
            .offset(Block::GyroBiasRate)
            .expect("two-loop states");
        let f = est.filter.as_mut().expect("running");
        f.p[(o, o)] *= 0.01;
        est.restart();
        let r = est.corrector.gyro_bias_rate();
        assert_eq!((r.x, r.y), (1e-5, 0.0), "{r}");
    }

    #[test]
    fn a_hover_fit_is_split_between_bias_and_misalignment_by_their_priors() {
        let cfg = EstimatorConfig::for_autopilot_imu();
        let mut est = Estimator::new(cfg);
        let g = -9.81;
        let h = HoverAccelBias {
            bias_xy_mps2: Vector2::new(0.03, -0.02),
            sigma_mps2: 0.004,
            mean_fz_mps2: g,
            yaw_span_rad: 2.0,
            blocks: 40,
        };
        est.fuse_hover_fit(&h).expect("fused");
        let b = est.corrector.accel().bias;
        let m = est.corrector.accel().misalignment;
        // What the hover sees, b + M·f_z, reproduces the fit up to the
        // prior-versus-noise shrinkage (1 − R/S, computed independently).
        let init = cfg.initial;
        let sb = init.accel_bias_mps2;
        let sm = init.accel_misalignment_rad.expect("preset") * g.abs();
        let r = HOVER_BIAS_MIN_SIGMA_MPS2.max(h.sigma_mps2).powi(2);
        let shrink = 1.0 - r / (sb * sb + sm * sm + r);
        let seen = Vector2::new(b.x + m[(0, 2)] * g, b.y + m[(1, 2)] * g);
        assert!((seen - h.bias_xy_mps2 * shrink).norm() < 1e-9, "{seen}");
        // Bias and misalignment share it in the ratio of their prior variances.
        let ratio = b.x / (m[(0, 2)] * g);
        assert!((ratio - sb * sb / (sm * sm)).abs() < 1e-6, "{ratio}");
        // The posterior keeps the combination tight, the parts loose.
        let (idx, post) = est.hover_posterior.clone().expect("posterior");
        assert_eq!(idx.len(), 4);
        let hrow = [1.0, 0.0, g, 0.0];
        let var: f64 = (0..4)
            .flat_map(|i| (0..4).map(move |j| (i, j)))
            .map(|(i, j)| hrow[i] * post[(i, j)] * hrow[j])
            .sum();
        assert!(var < r, "{var} vs {r}");
        assert!(post[(0, 0)] > 0.25 * sb * sb);
        assert_eq!(b.z, 0.0);
    }

    /// GIVEN a running estimator without GPS (dead reckoning) WHEN the
    /// covariance is propagated THEN in closed loop and two-loop the
    /// propagation's residual mean is fed back at once (the error mean stays
    /// zero, so the next propagation takes the six-point rule), while open
    /// loop keeps it in the filter.
    #[test]
    fn the_propagations_residual_mean_is_fed_back_at_once() {
        use crate::sample::ImuSample;
        for (scheme, zero_mean) in [
            (CorrectionScheme::ClosedLoop, true),
            (CorrectionScheme::TwoLoop, true),
            (CorrectionScheme::OpenLoop, false),
        ] {
            let cfg = EstimatorConfig {
                correction: scheme,
                still_gyro_bias: false,
                heading_alignment: false,
                ..EstimatorConfig::default()
            };
            let mut est = running_at_10_mps(cfg);
            let mut exact_after = Vec::new();
            for k in 1..=300u64 {
                let s = ImuSample {
                    t_us: 1_000_000 + k * 10_000,
                    gyro_radps: Vector3::new(0.0, 0.0, 0.05),
                    accel_mps2: Vector3::new(0.0, 0.5, -9.806),
                    temperature_c: None,
                };
                est.push_imu(&s).expect("accepted");
                if k % 25 == 0 {
                    let f = est.filter.as_ref().expect("running");
                    exact_after.push(f.attitude_subspace_exact());
                }
            }
            let all_zero = exact_after.iter().all(|e| *e);
            let last_zero = exact_after.last().copied();
            assert_eq!(
                (all_zero, last_zero),
                (zero_mean, Some(zero_mean)),
                "{scheme:?}: zero mean after the propagations {exact_after:?}"
            );
        }
    }

    /// GIVEN `states.in_run_bias` and 300 s of IMU data with no GPS
    /// WHEN the filter propagates
    /// THEN each in-run part's variance stays at its stationary σ² (a
    /// Gauss–Markov process started stationary), the constant part's grows
    /// by its random walk only (σ_rw² · t), both exactly; without the split
    /// the one bias state's variance grows by Σ σ²(1 − e^{−2T/τ}) ≈ 20 σ²
    /// over the same 300 s (the random walk the split replaces).
    #[test]
    fn the_in_run_bias_keeps_its_markov_variance_without_measurements() {
        use crate::geodesy::Geodetic;
        use crate::sample::ImuSample;
        let run = |in_run: bool| {
            let mut cfg = EstimatorConfig::default();
            cfg.states.in_run_bias = in_run;
            // Without two-loop's drift rates, which would walk the constant
            // part too (δb += T δṙ).
            cfg.correction = CorrectionScheme::ClosedLoop;
            cfg.still_gyro_bias = false;
            cfg.heading_alignment = false;
            let mut est = Estimator::new(cfg);
            est.initialise(
                NavState {
                    t_us: 1_000_000,
                    position: Geodetic::from_degrees(47.0, 8.0, 400.0),
                    vel_ned_mps: Vector3::zeros(),
                    q_nb: QuatNb::identity(),
                },
                Vector3::new(0.01, 0.01, 0.05),
                0.1,
                1.0,
            );
            let p0 = est.covariance().expect("running").clone();
            for k in 1..=30_000u64 {
                let s = ImuSample {
                    t_us: 1_000_000 + k * 10_000,
                    gyro_radps: Vector3::zeros(),
                    accel_mps2: Vector3::new(0.0, 0.0, -9.806),
                    temperature_c: None,
                };
                est.push_imu(&s).expect("accepted");
            }
            let p = est.covariance().expect("running").clone();
            (est.layout().clone(), p0, p)
        };
        let n = EstimatorConfig::default().noise;
        let (l, p0, p) = run(true);
        let (c, r) = (
            l.offset(Block::GyroBias).expect("bias"),
            l.offset(Block::GyroBiasInRun).expect("in-run"),
        );
        let t = (p[(c, c)] - p0[(c, c)]) / n.gyro_bias_random_walk.powi(2);
        assert!((t - 300.0).abs() < 1.0, "constant part walked for {t:.2} s");
        let ratio = p[(r, r)] / n.gyro_bias_sigma.powi(2);
        assert!((ratio - 1.0).abs() < 1e-9, "in-run variance / σ² = {ratio}");
        let ra = l.offset(Block::AccelBiasInRun).expect("in-run");
        let ratio_a = p[(ra, ra)] / n.accel_bias_sigma.powi(2);
        assert!((ratio_a - 1.0).abs() < 1e-9, "{ratio_a}");
        // Without the split: the random walk.
        let (l, p0, p) = run(false);
        let c = l.offset(Block::GyroBias).expect("bias");
        let grown = (p[(c, c)] - p0[(c, c)]) / n.gyro_bias_sigma.powi(2);
        println!("300 s without GPS: constant part walked {t:.2} s, in-run σ² ratio {ratio:.12}; without the split +{grown:.2} σ²");
        assert!((grown - 20.0).abs() < 0.2, "grew by {grown:.2} σ²");
    }

    /// GIVEN an attitude-error mean φ̂ being fed back WHEN the error before
    /// the reset is perturbed by δ THEN the error after it,
    /// `log(exp(φ̂ + δ) ∘ exp(φ̂)⁻¹)`, moves by `attitude_reset_jacobian(φ̂) δ`
    /// (finite differences), and the body-frame formula `I − ½[φ̂×]` is off
    /// by about |φ̂|.
    #[test]
    fn the_attitude_reset_jacobian_matches_finite_differences() {
        use crate::attitude::{rotation_vector_from_quat, skew};
        let phi_hat = Vector3::new(0.02, -0.035, 0.05);
        let reset = |phi: &Vector3<f64>| {
            rotation_vector_from_quat(
                &(quat_from_rotation_vector(phi) * quat_from_rotation_vector(&phi_hat).inverse()),
            )
        };
        let g = attitude_reset_jacobian(&phi_hat);
        let h = 1e-6;
        let mut fd = nalgebra::Matrix3::zeros();
        for j in 0..3 {
            let mut e = Vector3::zeros();
            e[j] = h;
            fd.set_column(
                j,
                &((reset(&(phi_hat + e)) - reset(&(phi_hat - e))) / (2.0 * h)),
            );
        }
        let err = (g - fd).amax();
        let body = (nalgebra::Matrix3::identity() - 0.5 * skew(&phi_hat) - fd).amax();
        println!("reset Jacobian vs finite differences: {err:.2e}; body-frame formula: {body:.2e}");
        assert!(err < 1e-8, "{err}");
        assert!(body > 0.5 * phi_hat.norm(), "{body}");
    }

    /// GIVEN a covariance with misalignment states and the direction `u`
    /// of a rotation both triads share (attitude error `−Ĉρ`, both
    /// misalignments `−[ρ×]`), which no GPS measurement sees WHEN a
    /// feedback turns the estimate by `φ̂` THEN with the covariance turned
    /// by [`attitude_reset_rotation`] or reset by
    /// [`reset_observability_constrained`] the information along the new
    /// estimate's `u` equals the old (to rounding), while the attitude-only
    /// Jacobian changes it by far more; the observability-constrained reset
    /// equals its dense `T P Tᵀ`, resets an error with no misalignment part
    /// by `J_l(φ̂)`, and is `J_l(φ̂)` alone without misalignment states.
    #[test]
    fn the_reset_keeps_the_triads_shared_rotation_unobservable() {
        use crate::attitude::quat_from_euler;
        use crate::estimator::layout::StateSelection;
        let layout = StateLayout::new(&StateSelection {
            scale_factors: false,
            misalignment: true,
            ..StateSelection::core_only()
        });
        let n = layout.dim();
        let a = DMatrix::from_fn(n, n, |i, j| {
            (((i * 37 + j * 11) % 29) as f64 / 29.0 - 0.5) * 0.2 + if i == j { 1.0 } else { 0.0 }
        });
        let p = &a * a.transpose() * 1e-4;
        let c = quat_from_euler(0.05, -0.03, 1.2)
            .to_rotation_matrix()
            .into_inner();
        let phi_hat = Vector3::new(0.004, -0.003, 0.01);
        let c_new = quat_from_rotation_vector(&phi_hat)
            .to_rotation_matrix()
            .into_inner()
            * c;
        let u = |c: &nalgebra::Matrix3<f64>, rho: &Vector3<f64>| {
            let mut u = DVector::zeros(n);
            u.fixed_rows_mut::<3>(0).copy_from(&(-(c * rho)));
            // −[ρ×] in the order m01, m02, m10, m12, m20, m21.
            let m = [rho.z, -rho.y, -rho.z, rho.x, rho.y, -rho.x];
            for b in [Block::GyroMisalignment, Block::AccelMisalignment] {
                let o = layout.offset(b).expect("misalignment states");
                for (k, v) in m.iter().enumerate() {
                    u[o + k] = *v;
                }
            }
            u
        };
        let info = |p: &DMatrix<f64>, u: &DVector<f64>| {
            u.dot(&p.clone().cholesky().expect("positive definite").solve(u))
        };
        for rho in [Vector3::x(), Vector3::y(), Vector3::z()] {
            let before = info(&p, &u(&c, &rho));
            let mut whole = p.clone();
            turn_attitude_covariance(&mut whole, &attitude_reset_rotation(&phi_hat));
            let mut half = p.clone();
            turn_attitude_covariance(&mut half, &attitude_reset_jacobian(&phi_hat));
            let (w, h) = (
                info(&whole, &u(&c_new, &rho)),
                info(&half, &u(&c_new, &rho)),
            );
            println!("ρ = {rho:?}: information {before:.6e} → whole rotation {w:.6e}, attitude-only Jacobian {h:.6e}");
            assert!((w / before - 1.0).abs() < 1e-9, "{w} vs {before}");
            assert!((h / before - 1.0).abs() > 1e-5, "{h} vs {before}");
            // The observability-constrained rows keep it too.
            let mut oc = p.clone();
            reset_attitude_rows(&mut oc, &shared_rotation_coupling(&layout, &phi_hat, &c));
            let o = info(&oc, &u(&c_new, &rho));
            assert!((o / before - 1.0).abs() < 1e-9, "{o} vs {before}");
            // The feedback's block-wise path computes the same.
            let mut fast = p.clone();
            reset_observability_constrained(&mut fast, &layout, &phi_hat, &c);
            assert!(
                (&fast - &oc).norm() < 1e-15 * oc.norm(),
                "{}",
                (&fast - &oc).norm()
            );
        }
        // …and reset an error with no misalignment part by the attitude
        // error's own Jacobian: T x = (J_l φ, rest) for such an x.
        let w = shared_rotation_coupling(&layout, &phi_hat, &c);
        let mut x = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
        for b in [Block::GyroMisalignment, Block::AccelMisalignment] {
            let o = layout.offset(b).expect("misalignment states");
            x.rows_mut(o, 6).fill(0.0);
        }
        let jl_phi = attitude_reset_jacobian(&phi_hat) * x.fixed_rows::<3>(0);
        assert!(((&w * &x) - DVector::from_column_slice(jl_phi.as_slice())).norm() < 1e-15);
        // Without misalignment states the rows are J_l alone.
        let bare = StateLayout::new(&StateSelection::core_only());
        let wb = shared_rotation_coupling(&bare, &phi_hat, &c);
        let jl = attitude_reset_jacobian(&phi_hat);
        assert!((wb.columns(0, 3) - jl).norm() < 1e-15);
        assert!(wb.columns(3, bare.dim() - 3).norm() == 0.0);
        // reset_attitude_rows with W = [G | 0] is turn_attitude_covariance.
        let mut by_rows = p.clone();
        let mut g_rows = DMatrix::zeros(3, n);
        g_rows.view_mut((0, 0), (3, 3)).copy_from(&jl);
        reset_attitude_rows(&mut by_rows, &g_rows);
        let mut by_turn = p.clone();
        turn_attitude_covariance(&mut by_turn, &jl);
        assert!((by_rows - by_turn).norm() < 1e-15);
    }
}
