//! One evaluation run: a scenario's sensor stream through one estimator,
//! in process, with the truth sampled alongside.

use mavins_core::attitude::{quat_from_rotation_vector, rotation_vector_from_quat};
use mavins_core::estimator::history::ned_offset;
use mavins_core::estimator::layout::Block;
use mavins_core::estimator::outage_calibration::{OutageCalibration, OutageCalibrationConfig};
use mavins_core::estimator::{Counters, Estimator, EstimatorConfig, Observability, Phase};
use mavins_core::geodesy::wrap_pi;
use mavins_core::imu_error::TriadCalibration;
use mavins_core::lowpass::Butterworth2;
use mavins_core::sample::ImuSample;
use mavins_core::strapdown::NavState;
use nalgebra::{Matrix3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::autopilot::ImuLowPass;
use crate::{Scenario, SimEvent, Simulation};

/// How the estimator starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// The estimator's own levelling / alignment (heading unknown).
    Own,
    /// Initialised at `at_s` from the truth with errors drawn from the given
    /// 1σ (attitude about N, E, D in rad; velocity m/s; position m), and
    /// `heading_offset_rad` added to the heading on top.
    FromTruth {
        /// Time of initialisation, s.
        at_s: f64,
        /// 1σ of the drawn attitude error about N, E, D, rad.
        sigma_att_rad: Vector3<f64>,
        /// The filter's prior 1σ attitude about N, E, D, rad.
        prior_att_rad: Vector3<f64>,
        /// 1σ velocity error, m/s.
        sigma_vel_mps: f64,
        /// 1σ position error, m.
        sigma_pos_m: f64,
        /// Deterministic heading error added, rad.
        heading_offset_rad: f64,
    },
}

/// A gyro-bias ramp added to every IMU sample (the astatism suite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroRamp {
    /// Constant part, body FRD, rad/s.
    pub constant_radps: Vector3<f64>,
    /// Rate of change, body FRD, rad/s².
    pub rate_radps2: Vector3<f64>,
}

/// Everything one run needs.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The scenario (its GPS outages are used as given).
    pub scenario: Scenario,
    /// Simulation seed.
    pub seed: u64,
    /// Estimator configuration.
    pub config: EstimatorConfig,
    /// Initialisation.
    pub start: Start,
    /// Optional gyro-bias ramp on top of the simulated errors.
    pub ramp: Option<GyroRamp>,
    /// Stop after this many seconds.
    pub duration_s: f64,
    /// Trace sample interval, s.
    pub trace_interval_s: f64,
    /// Virtual outages beside the estimator (the onboard program's
    /// `[outage_calibration]`); `None`: not run. They never change the
    /// estimate, only [`TraceSample::sigma_h_calibration_ratio`].
    pub outage_calibration: Option<OutageCalibrationConfig>,
    /// How the IMU samples reach the estimator (an autopilot's filter,
    /// rate, drops, gaps, stamps); [`ImuDelivery::AS_SIMULATED`]: as they
    /// are simulated.
    pub imu_delivery: ImuDelivery,
}

/// How the simulated IMU samples reach the estimator, as autopilots
/// deliver them over MAVLink. Applied in this order: the notch and the filter (on every
/// sample, as the autopilot runs it), the gaps, the decimation, the drops,
/// the stamp jitter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuDelivery {
    /// An autopilot's low-pass filter (ArduPilot's), run at the scenario's
    /// IMU rate. The estimator is told of it only through its own
    /// `imu.*_lowpass_hz`.
    pub lowpass: Option<ImuLowPass>,
    /// ArduPilot's harmonic notch on the gyro, before the low-pass, as its
    /// 1 kHz gyro backend runs it. The estimator is told of it only through
    /// its own `imu.gyro_notch_delay_s`.
    pub gyro_notch: Option<mavins_core::notch::HarmonicNotch>,
    /// ArduPilot's integer counts (RAW_IMU, SCALED_IMU*: mrad/s and mG,
    /// truncated toward zero after the filter), decoded as this says.
    pub counts: Option<mavins_link::decode::CountRounding>,
    /// PX4's HIGHRES_IMU: each sample the mean of it and the one before
    /// (trapezoidal integration over one sample interval), stamped at its
    /// own time. The estimator is told of it only through its own
    /// `imu.integration_interval_s`.
    pub interval_mean: bool,
    /// From this time on, s (∞: never) …
    pub bias_step_at_s: f64,
    /// … every gyro sample reads this much more, rad/s (body axes): a
    /// bias step, as when PX4 switches to another IMU or EKF2 resets the
    /// bias it subtracts from HIGHRES_IMU.
    pub gyro_bias_step_radps: [f64; 3],
    /// Every `decimate`-th sample is delivered (1: all): a stream rate
    /// below the IMU's.
    pub decimate: u32,
    /// Fraction of the samples dropped at random (irregular intervals).
    pub drop_fraction: f64,
    /// Every stamp moved by an independent uniform draw in ±this, µs
    /// (500: about what millisecond stamps of send times carry; not a
    /// model of their floor, whose mean is −0.5 ms).
    pub stamp_jitter_us: f64,
    /// Length of the gaps, s (0: none) …
    pub gap_s: f64,
    /// … one every this many seconds …
    pub gap_every_s: f64,
    /// … the first this many seconds in (0: at `gap_every_s`).
    pub gap_phase_s: f64,
}

impl ImuDelivery {
    /// Every sample, as simulated.
    pub const AS_SIMULATED: Self = Self {
        lowpass: None,
        gyro_notch: None,
        counts: None,
        interval_mean: false,
        bias_step_at_s: f64::INFINITY,
        gyro_bias_step_radps: [0.0; 3],
        decimate: 1,
        drop_fraction: 0.0,
        stamp_jitter_us: 0.0,
        gap_s: 0.0,
        gap_every_s: f64::INFINITY,
        gap_phase_s: 0.0,
    };

    /// Whether the `k`-th sample, taken at `t_us`, is delivered (`u` a
    /// uniform draw in [0, 1) for the drops).
    fn delivers(&self, k: u64, t_us: u64, u: f64) -> bool {
        let in_gap = self.gap_s > 0.0 && self.gap_every_s.is_finite() && {
            let every_us = (self.gap_every_s * 1e6).round() as u64;
            let first_us = if self.gap_phase_s > 0.0 {
                (self.gap_phase_s * 1e6).round() as u64
            } else {
                every_us
            };
            let gap_us = (self.gap_s * 1e6).round() as u64;
            every_us > 0 && t_us >= first_us && (t_us - first_us) % every_us < gap_us
        };
        !in_gap && k % u64::from(self.decimate.max(1)) == 0 && u >= self.drop_fraction
    }
}

/// One trace sample (truth against estimate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSample {
    /// Time, s.
    pub t_s: f64,
    /// Position error estimate − truth, NED, m.
    pub pos_err_ned_m: Vector3<f64>,
    /// Attitude error as the rotation vector of `true ∘ estimate⁻¹`, NED, rad.
    pub att_err_rad: Vector3<f64>,
    /// Heading error (estimate − truth), rad.
    pub heading_err_rad: f64,
    /// The filter's position covariance, NED, m².
    pub pos_cov_m2: Matrix3<f64>,
    /// The filter's attitude covariance, rad².
    pub att_cov_rad2: Matrix3<f64>,
    /// 1σ horizontal (semi-major), m.
    pub sigma_h_m: f64,
    /// The virtual outages' calibrated horizontal σ over the filter's own
    /// (≥ 1; 1 with GPS, without calibration or before its first factor).
    pub sigma_h_calibration_ratio: f64,
    /// The virtual outages' factor κ on the variance growth, when one is
    /// measured.
    pub outage_factor: Option<f64>,
    /// No GPS fused recently.
    pub dead_reckoning: bool,
    /// The estimator said its IMU rate is too low (`faults.imu_rate_low`).
    pub imu_rate_low: bool,
    /// The estimator flagged a gyro-bias step (`faults.gyro_bias_step`).
    pub gyro_bias_step: bool,
    /// Estimated latencies (position, velocity), s.
    pub latencies_s: (f64, f64),
    /// Their 1σ (position, velocity), s.
    pub latency_sigmas_s: (f64, f64),
    /// Truth horizontal acceleration magnitude, m/s².
    pub truth_horiz_accel_mps2: f64,
    /// The filter's 1σ of the gyro bias, body FRD, rad/s (zero when not
    /// estimated).
    pub gyro_bias_sigma_radps: Vector3<f64>,
    /// Gyro bias error, true (effective, temperature included) − estimated
    /// (the corrector's compensation plus the filter's mean), body, rad/s,
    /// and the filter's covariance of it, rad²/s² (zero when not estimated).
    pub gyro_bias_err_radps: Vector3<f64>,
    /// Its covariance, rad²/s².
    pub gyro_bias_cov: Matrix3<f64>,
    /// Accelerometer bias error, body, m/s², as the gyro's.
    pub accel_bias_err_mps2: Vector3<f64>,
    /// Its covariance, m²/s⁴.
    pub accel_bias_cov: Matrix3<f64>,
    /// What the filter learnt over its observability window.
    pub observability: Observability,
}

/// The result of a run.
#[derive(Debug, Clone, Default)]
pub struct RunTrace {
    /// Samples at the trace interval while the estimator navigates.
    pub samples: Vec<TraceSample>,
    /// True GPS latencies (position, velocity), s.
    pub true_latencies_s: (f64, f64),
    /// First time the truth's horizontal acceleration exceeded 1 m/s², s.
    pub first_horiz_accel_s: Option<f64>,
    /// The estimator's counters at the end.
    pub counters: Counters,
    /// The estimator's sensor calibration (gyro, accelerometer) at the end:
    /// its compensation plus the filter's mean.
    pub calibration: (TriadCalibration, TriadCalibration),
    /// The simulated IMU's calibration errors (gyro, accelerometer).
    pub true_calibration: (TriadCalibration, TriadCalibration),
    /// The filter's 1σ of every error state at the end, in layout order.
    pub final_sigma: Vec<f64>,
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// Runs one specification.
pub fn run(spec: &RunSpec) -> Result<RunTrace, String> {
    run_with(spec, None)
}

/// Runs one specification with the planner in the loop
/// ([`super::planned`]): the trace and what was planned.
pub fn run_planned(
    spec: &RunSpec,
    planning: super::planned::Planning,
) -> Result<(RunTrace, Vec<super::planned::PlannedManeuver>), String> {
    let mut planner = super::planned::LoopPlanner::new(planning);
    let trace = run_with(spec, Some(&mut planner))?;
    Ok((trace, planner.flown))
}

fn run_with(
    spec: &RunSpec,
    mut planner: Option<&mut super::planned::LoopPlanner>,
) -> Result<RunTrace, String> {
    let mut sim = Simulation::new(&spec.scenario, spec.seed).map_err(|e| e.to_string())?;
    let mut est = Estimator::new(spec.config);
    let mut calibration = spec.outage_calibration.map(OutageCalibration::new);
    let mut rng: ChaCha8Rng = rand::SeedableRng::seed_from_u64(spec.seed ^ 0x5eed_e5a1);
    let end_us = (spec.duration_s * 1e6) as u64;
    let trace_us = ((spec.trace_interval_s * 1e6) as u64).max(1);
    let mut next_trace = 0u64;
    let mut out = RunTrace::default();
    let mut started = matches!(spec.start, Start::Own);
    let rate_hz = f64::from(spec.scenario.imu.rate_hz);
    let delivery = spec.imu_delivery;
    let mut imu_k = 0u64;
    let mut drop_rng: ChaCha8Rng = rand::SeedableRng::seed_from_u64(spec.seed ^ 0xd1ce_d1ce);
    let mut lowpass = delivery.lowpass.map(|f| {
        (
            Butterworth2::new(rate_hz, f.gyro_hz).ok(),
            Butterworth2::new(rate_hz, f.accel_hz).ok(),
        )
    });
    let mut gyro_notch = delivery
        .gyro_notch
        .map(crate::autopilot::notch::GyroNotchBackend::new);
    let mut last_raw: Option<ImuSample> = None;
    // The estimator's time line runs this far behind the samples' stamps.
    let restamp_us = (est.health().imu_filter_delay_s * 1e6).round() as u64;
    while let Some(ev) = sim.next_event() {
        let t = ev.t_us();
        if t > end_us {
            break;
        }
        if out.first_horiz_accel_s.is_none() && t % 20_000 == 0 {
            let k = sim.kinematics_at(t as f64 * 1e-6);
            if k.acc_l_mps2.xy().norm() > 1.0 {
                out.first_horiz_accel_s = Some(t as f64 * 1e-6);
            }
        }
        if !started {
            if let Start::FromTruth {
                at_s,
                sigma_att_rad,
                prior_att_rad,
                sigma_vel_mps,
                sigma_pos_m,
                heading_offset_rad,
            } = spec.start
            {
                if t as f64 * 1e-6 >= at_s {
                    let t = t.saturating_sub(restamp_us);
                    let tr = sim.truth_at(t);
                    let d_att = Vector3::new(
                        normal(&mut rng) * sigma_att_rad.x,
                        normal(&mut rng) * sigma_att_rad.y,
                        normal(&mut rng) * sigma_att_rad.z + heading_offset_rad,
                    );
                    // Estimate = Δλ⁻¹ ∘ truth, so the initial error is d_att.
                    let q = quat_from_rotation_vector(&(-d_att)) * tr.q_nb;
                    let dv = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng))
                        * sigma_vel_mps;
                    let dp = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng))
                        * sigma_pos_m;
                    let pos = mavins_core::estimator::history::shift_position(&tr.position, &dp);
                    let prior = prior_att_rad;
                    est.initialise(
                        NavState {
                            t_us: t,
                            position: pos,
                            vel_ned_mps: tr.vel_ned_mps + dv,
                            q_nb: q,
                        },
                        prior,
                        sigma_vel_mps,
                        sigma_pos_m,
                    );
                    started = true;
                }
            }
            if !started {
                continue;
            }
        }
        let output = match ev {
            SimEvent::Imu(mut s) => {
                if let Some(r) = spec.ramp {
                    s.gyro_radps += r.constant_radps + r.rate_radps2 * (t as f64 * 1e-6);
                }
                if t as f64 * 1e-6 >= delivery.bias_step_at_s {
                    s.gyro_radps += Vector3::from(delivery.gyro_bias_step_radps);
                }
                if delivery.interval_mean {
                    let raw = s;
                    if let Some(p) = last_raw {
                        s.gyro_radps = (p.gyro_radps + raw.gyro_radps) * 0.5;
                        s.accel_mps2 = (p.accel_mps2 + raw.accel_mps2) * 0.5;
                    }
                    last_raw = Some(raw);
                }
                if let Some(n) = gyro_notch.as_mut() {
                    s.gyro_radps = n.apply(s.t_us, &s.gyro_radps);
                }
                if let Some((g, a)) = lowpass.as_mut() {
                    if let Some(g) = g {
                        s.gyro_radps = g.apply(&s.gyro_radps);
                    }
                    if let Some(a) = a {
                        s.accel_mps2 = a.apply(&s.accel_mps2);
                    }
                }
                if let Some(read) = delivery.counts {
                    // As ArduPilot's C conversion makes them, and as read.
                    let q = mavins_link::autopilot::Quantise::TowardZero;
                    let count = |v: f64, lsb: f64| read.value(q.to_i16(v / lsb)) * lsb;
                    s.gyro_radps = s.gyro_radps.map(|v| count(v, 1e-3));
                    s.accel_mps2 = s
                        .accel_mps2
                        .map(|v| count(v, mavins_link::decode::MILLI_G_MPS2));
                }
                let u: f64 = rand::Rng::random(&mut drop_rng);
                imu_k += 1;
                if !delivery.delivers(imu_k - 1, t, u) {
                    continue;
                }
                let j: f64 = rand::Rng::random(&mut drop_rng);
                let moved = delivery.stamp_jitter_us * (2.0 * j - 1.0);
                s.t_us = (s.t_us as f64 + moved).round().max(0.0) as u64;
                let out = est.push_imu(&s).ok().flatten();
                if let Some(c) = calibration.as_mut() {
                    c.push_imu(&est, &s, out.as_ref());
                }
                out
            }
            SimEvent::Gps(g) => {
                let _ = est.push_gps(&g);
                if let Some(p) = planner.as_deref_mut() {
                    p.step(t, &est, &mut sim, &g);
                }
                None
            }
            SimEvent::Baro(_) => None,
        };
        let Some(o) = output else { continue };
        if est.phase() != Phase::Running || o.t_us < next_trace {
            continue;
        }
        next_trace = o.t_us + trace_us;
        let tr = sim.truth_at(o.t_us);
        let pos_err = ned_offset(&tr.position, &o.position);
        let dq = tr.q_nb * o.q_nb.inverse();
        let att_err = rotation_vector_from_quat(&dq);
        let (_, _, y_t) = mavins_core::attitude::euler_from_quat(&tr.q_nb);
        let (_, _, y_e) = mavins_core::attitude::euler_from_quat(&o.q_nb);
        let Some(p) = est.covariance() else { continue };
        let pos_cov = p.fixed_view::<3, 3>(6, 6).into_owned();
        let att_cov = p.fixed_view::<3, 3>(0, 0).into_owned();
        let h = est.health();
        let k = sim.kinematics_at(o.t_us as f64 * 1e-6);
        let truth_err = sim.sensor_errors();
        // The bias error: truth − (compensation + filter mean), constant
        // and in-run parts together (`states.in_run_bias`), with the
        // covariance of their sum.
        let bias_part = |b: Block, in_run: Block, truth: Vector3<f64>, est_bias: Vector3<f64>| {
            let layout = est.layout();
            let Some(i) = layout.offset(b) else {
                return (Vector3::zeros(), Matrix3::zeros());
            };
            let mean_at = |k: usize| {
                est.error_mean()
                    .map_or(Vector3::zeros(), |x| Vector3::new(x[k], x[k + 1], x[k + 2]))
            };
            let mut err = truth - est_bias - mean_at(i);
            let mut cov = p.fixed_view::<3, 3>(i, i).into_owned();
            if let Some(j) = layout.offset(in_run) {
                err -= mean_at(j);
                let pij = p.fixed_view::<3, 3>(i, j).into_owned();
                cov += p.fixed_view::<3, 3>(j, j).into_owned() + pij + pij.transpose();
            }
            (err, cov)
        };
        let (gyro_bias_err, gyro_bias_cov) = bias_part(
            Block::GyroBias,
            Block::GyroBiasInRun,
            truth_err.gyro_bias_radps,
            est.corrector().gyro().bias + est.corrector().gyro_in_run(),
        );
        let (accel_bias_err, accel_bias_cov) = bias_part(
            Block::AccelBias,
            Block::AccelBiasInRun,
            truth_err.accel_bias_mps2,
            est.corrector().accel().bias + est.corrector().accel_in_run(),
        );
        out.samples.push(TraceSample {
            t_s: o.t_us as f64 * 1e-6,
            pos_err_ned_m: pos_err,
            att_err_rad: att_err,
            heading_err_rad: wrap_pi(y_e - y_t),
            pos_cov_m2: pos_cov,
            att_cov_rad2: att_cov,
            sigma_h_m: h.sigma_pos_horiz_m,
            sigma_h_calibration_ratio: calibration
                .as_ref()
                .map_or(1.0, OutageCalibration::sigma_ratio),
            outage_factor: calibration.as_ref().and_then(OutageCalibration::factor),
            dead_reckoning: h.dead_reckoning,
            imu_rate_low: h.faults.imu_rate_low,
            gyro_bias_step: h.faults.gyro_bias_step,
            latencies_s: (h.gps_pos_latency_s, h.gps_vel_latency_s),
            latency_sigmas_s: (h.gps_pos_latency_sigma_s, h.gps_vel_latency_sigma_s),
            truth_horiz_accel_mps2: k.acc_l_mps2.xy().norm(),
            observability: h.observability,
            gyro_bias_err_radps: gyro_bias_err,
            gyro_bias_cov,
            accel_bias_err_mps2: accel_bias_err,
            accel_bias_cov,
            gyro_bias_sigma_radps: est
                .layout()
                .offset(Block::GyroBias)
                .map_or(Vector3::zeros(), |o| {
                    Vector3::from_fn(|i, _| p[(o + i, o + i)].max(0.0).sqrt())
                }),
        });
    }
    out.counters = est.health().counters;
    // The compensation plus what the filter's mean still holds (non-zero
    // in open loop), absorbed as a feedback would.
    let mut corr = est.corrector().clone();
    if let Some(x) = est.error_mean() {
        corr.absorb(est.layout(), x);
    }
    out.calibration = (*corr.gyro(), *corr.accel());
    if let Some(p) = est.covariance() {
        out.final_sigma = (0..p.nrows()).map(|i| p[(i, i)].max(0.0).sqrt()).collect();
    }
    let e = sim.sensor_errors();
    out.true_calibration = (e.imu_model.gyro.calibration, e.imu_model.accel.calibration);
    out.true_latencies_s = (e.gps_latency_pos_s, e.gps_latency_vel_s);
    Ok(out)
}
