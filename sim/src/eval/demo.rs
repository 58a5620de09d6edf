//! The end-to-end demo (`tests/tests/sim_onboard.rs`) in process and faster
//! than real time: the simulator's emulated PX4 or ArduPilot produces its
//! MAVLink messages, they are decoded with `mavins-link` as `mavins-onboard`
//! decodes them (HIGHRES_IMU as f32 for PX4, RAW_IMU in mrad/s and mG counts
//! truncated toward zero for ArduPilot, GPS_RAW_INT without vertical
//! velocity and with ArduPilot's repeats), fed to the estimator, and every
//! estimate that would pass `mavins-onboard`'s output gate is scored against
//! the truth at the output rate, split like the end-to-end test's score.
//!
//! What is left out of the real path: sockets and the onboard clock
//! alignment (source times are mapped to simulation time exactly — a
//! constant offset common to IMU and GPS that the estimator does not see
//! anyway), and the link's scheduling jitter.

use mavins_core::attitude::{attitude_error_angle, rotation_vector_from_quat};
use mavins_core::estimator::history::ned_offset;
use mavins_core::estimator::{Estimator, EstimatorConfig, Phase, UpstreamImu};
use mavins_core::lowpass::ardupilot_default_cutoffs_hz;
use mavins_link::decode::{self, DecodeOptions, Decoded, GpsSampleOptions};
use mavins_link::dialect::MavAutopilot;
use mavins_link::ekf2_bias::{Ekf2BiasGate, Ekf2BiasMode, Ekf2BiasSession};
use mavins_link::outbound::{self, DataStream, MessageInterval};
use mavins_link::MavMessage;
use nalgebra::Vector3;
use serde_json::{json, Value};

use super::stats::{median, percentile};
use super::suites::{SuiteOptions, SuiteReport};
use crate::autopilot::{Autopilot, AutopilotConfig, Flavour, SecondImu};
use crate::score::OUTAGE_RECOVERY_US;
use crate::{Scenario, Simulation};

/// The demo scenario of the end-to-end test (`sim/scenarios/demo.toml`).
pub const DEMO_TOML: &str = include_str!("../../scenarios/demo.toml");
/// Length of the end-to-end test's run, s.
pub const DEMO_RUN_S: f64 = 130.0;
/// `mavins-onboard`'s default IMU rate request, Hz (PX4: rounded down to its
/// 4 ms grid).
const IMU_RATE_HZ: f64 = 200.0;
/// `mavins-onboard`'s default GPS rate request, Hz.
const GPS_RATE_HZ: f64 = 5.0;
/// `mavins-onboard`'s default ODOMETRY rate, Hz.
const OUTPUT_RATE_HZ: f64 = 30.0;
/// ATTITUDE rate onboard asks for (`streams.attitude_rate_hz`), Hz.
const ATTITUDE_RATE_HZ: f64 = 10.0;
/// `mavins-onboard`'s output gate: σ_h limit, m, and test-ratio limit.
const GATE_SIGMA_H_M: f64 = 5.0;
/// `mavins-onboard`'s longest wait for the heading (`output.max_heading_wait_s`), s.
const GATE_MAX_HEADING_WAIT_S: f64 = 30.0;
const GATE_TEST_RATIO: f64 = 1.0;

/// One scored estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoSample {
    /// Time of validity, s of simulation time.
    pub t_s: f64,
    /// Attitude error angle (the score's), rad.
    pub att_err_rad: f64,
    /// Attitude error as the rotation vector of `true ∘ estimate⁻¹`, NED,
    /// rad: N and E are the tilt error, D the heading error.
    pub att_err_ned_rad: Vector3<f64>,
    /// Horizontal position error, m.
    pub horiz_err_m: f64,
    /// Inside a scheduled GPS outage or its 2 s recovery (the score's "outage").
    pub outage: bool,
    /// The filter's 1σ attitude about N, E, D, rad.
    pub sigma_att_rad: Vector3<f64>,
    /// Estimated gyro bias, body FRD, rad/s.
    pub gyro_bias_est_radps: Vector3<f64>,
    /// True total gyro bias (turn-on, thermal, in-run), body FRD, rad/s.
    pub gyro_bias_true_radps: Vector3<f64>,
    /// Estimated accelerometer bias, body FRD, m/s².
    pub accel_bias_est_mps2: Vector3<f64>,
    /// True total accelerometer bias, body FRD, m/s².
    pub accel_bias_true_mps2: Vector3<f64>,
    /// Estimated gyro scale-factor error, body axes, dimensionless.
    pub gyro_scale_est: Vector3<f64>,
    /// True gyro scale-factor error at the board temperature, dimensionless.
    pub gyro_scale_true: Vector3<f64>,
    /// Estimated GPS position and velocity latencies, s.
    pub latencies_s: (f64, f64),
    /// Board temperature, °C.
    pub temperature_c: f64,
}

/// A demo run's trace.
#[derive(Debug, Clone, Default)]
pub struct DemoTrace {
    /// Scored estimates, at most [`OUTPUT_RATE_HZ`].
    pub samples: Vec<DemoSample>,
    /// IMU samples given to the estimator.
    pub imu_used: u64,
    /// GPS solutions given to the estimator.
    pub gps_used: u64,
    /// First time the estimator ran, s.
    pub running_from_s: Option<f64>,
    /// Time stamp of the first GPS solution used, s.
    pub first_gps_s: Option<f64>,
    /// Gyro-bias step episodes the estimator flagged.
    pub gyro_bias_steps: u64,
    /// PX4: EKF2's biases were being added back at the end.
    pub ekf2_bias_restored: bool,
    /// PX4: HIGHRES_IMU samples EKF2's biases were added back to.
    pub ekf2_bias_restored_samples: u64,
}

/// How long the IMU may be held for PX4's EKF2 biases, s
/// (`mavins-onboard`'s default `streams.imu_lowpass_wait_s`).
const EKF2_BIAS_WAIT_S: f64 = 3.0;

/// The demo scenario as the end-to-end test flies it.
///
/// # Errors
///
/// The embedded scenario does not parse (a build-time mistake).
pub fn demo_scenario() -> Result<Scenario, String> {
    Scenario::from_toml_str(DEMO_TOML, "sim/scenarios/demo.toml").map_err(|e| e.to_string())
}

/// The stream requests `mavins-onboard` sends `flavour` with its default
/// configuration (`onboard/src/autopilot.rs`, `StreamPlan::for_autopilot`).
fn requests(flavour: Flavour) -> Vec<MavMessage> {
    let imu_us = match flavour {
        Flavour::Px4 => 4_000.0,
        Flavour::ArduPilot => 1e6 / IMU_RATE_HZ,
    };
    let imu_id = match flavour {
        Flavour::Px4 => 105,
        Flavour::ArduPilot => 27,
    };
    let mut out = Vec::new();
    for (id, us) in [
        (imu_id, imu_us),
        (24u32, 1e6 / (2.0 * GPS_RATE_HZ)),
        (30u32, 1e6 / ATTITUDE_RATE_HZ),
    ] {
        if let Ok(m) = outbound::set_message_interval(1, 1, id, MessageInterval::from_hz(1e6 / us))
        {
            out.push(m);
        }
    }
    if flavour == Flavour::ArduPilot {
        out.push(outbound::request_data_stream(
            1,
            1,
            DataStream::RawSensors,
            IMU_RATE_HZ as u16,
            true,
        ));
        out.push(outbound::request_data_stream(
            1,
            1,
            DataStream::ExtendedStatus,
            (2.0 * GPS_RATE_HZ) as u16,
            true,
        ));
        out.push(outbound::request_data_stream(
            1,
            1,
            DataStream::Extra1,
            ATTITUDE_RATE_HZ as u16,
            true,
        ));
    }
    out
}

/// Runs `scenario` with `seed` through the `flavour` autopilot's MAVLink
/// and the estimator with `config` for `duration_s` seconds.
///
/// # Errors
///
/// The scenario cannot be simulated.
pub fn run_demo(
    scenario: &Scenario,
    seed: u64,
    flavour: Flavour,
    config: EstimatorConfig,
    duration_s: f64,
) -> Result<DemoTrace, String> {
    run_demo_with(
        scenario,
        seed,
        AutopilotConfig::new(flavour),
        config,
        duration_s,
    )
}

/// [`run_demo`] with the autopilot configured by `ap_cfg` (and PX4's EKF2
/// biases handled as `mavins-onboard`'s default, `px4_ekf2_bias = "auto"`).
///
/// # Errors
///
/// The scenario cannot be simulated.
pub fn run_demo_with(
    scenario: &Scenario,
    seed: u64,
    ap_cfg: AutopilotConfig,
    config: EstimatorConfig,
    duration_s: f64,
) -> Result<DemoTrace, String> {
    let mode = Some(Ekf2BiasMode::Auto);
    run_demo_ekf2_bias(scenario, seed, ap_cfg, config, duration_s, mode)
}

/// [`run_demo_with`], with PX4's EKF2 biases handled as `mavins-onboard`'s
/// `[streams] px4_ekf2_bias` says (`None`: `as-sent`): SCALED_IMU asked
/// for at 50 Hz, paired with HIGHRES_IMU and checked for the same IMU, the
/// IMU held as `mavins_link::ekf2_bias::Ekf2BiasSession` says (the wait
/// `imu_lowpass_wait_s`' default, 3 s), and EKF2's biases added back to
/// every sample while it restores.
///
/// # Errors
///
/// The scenario cannot be simulated.
pub fn run_demo_ekf2_bias(
    scenario: &Scenario,
    seed: u64,
    ap_cfg: AutopilotConfig,
    config: EstimatorConfig,
    duration_s: f64,
    ekf2_bias: Option<Ekf2BiasMode>,
) -> Result<DemoTrace, String> {
    let flavour = ap_cfg.flavour;
    let mut session: Option<Ekf2BiasSession> = None;
    let mut sim = Simulation::new(scenario, seed).map_err(|e| e.to_string())?;
    let boot_us = ap_cfg.boot_offset_us;
    let mut ap = Autopilot::new(ap_cfg, scenario);
    let mut est = Estimator::new(config);
    // As `mavins-onboard`'s `streams.imu_lowpass = "auto"` does once it has
    // seen the autopilot's HEARTBEAT and read its parameters.
    est.set_imu_upstream(match flavour {
        Flavour::ArduPilot => {
            let (g, a) = ardupilot_default_cutoffs_hz(scenario.vehicle);
            UpstreamImu::lowpass(g, a)
        }
        Flavour::Px4 => UpstreamImu::interval_mean(1.0 / f64::from(scenario.imu.rate_hz)),
    });
    let opts = DecodeOptions::for_autopilot(match flavour {
        Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
        Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
    });
    let imu_msg = match flavour {
        Flavour::Px4 => 105,
        Flavour::ArduPilot => 27,
    };
    let gps_opts = GpsSampleOptions::default();
    let companion = outbound::header(1, outbound::DEFAULT_COMPONENT_ID);
    let outages: Vec<(u64, u64)> = scenario
        .gps
        .outages
        .iter()
        .map(|o| {
            let a = (o.start_s * 1e6) as u64;
            (a, a + (o.duration_s * 1e6) as u64 + OUTAGE_RECOVERY_US)
        })
        .collect();
    let end_us = (duration_s * 1e6) as u64;
    let out_us = (1e6 / OUTPUT_RATE_HZ) as u64;
    let mut next_out = 0u64;
    let mut last_gps_us: Option<u64> = None;
    let mut trace = DemoTrace::default();
    let mut msgs = Vec::new();
    let mut requested = false;
    while let Some(ev) = sim.next_event() {
        let t = ev.t_us();
        if t > end_us {
            break;
        }
        msgs.clear();
        if !requested {
            for r in requests(flavour) {
                ap.on_message(&companion, &r, t, &mut sim, &mut msgs);
            }
            session = ekf2_bias
                .filter(|_| flavour == Flavour::Px4)
                .map(|m| Ekf2BiasSession::new(m, t, EKF2_BIAS_WAIT_S));
            if session.is_some() {
                if let Ok(m) =
                    outbound::set_message_interval(1, 1, 26, MessageInterval::from_hz(50.0))
                {
                    ap.on_message(&companion, &m, t, &mut sim, &mut msgs);
                }
            }
            msgs.clear();
            requested = true;
        }
        ap.on_event(&ev, &mut sim, &mut msgs);
        for m in &msgs {
            let Some(Ok(d)) = decode::decode(m, &opts) else {
                continue;
            };
            match d {
                Decoded::Imu(mut imu) => {
                    if let (Some(r), decode::SourceTime::BootMs(ms)) = (session.as_mut(), imu.time)
                    {
                        r.on_scaled(ms, imu.gyro_radps, imu.accel_mps2);
                        continue;
                    }
                    if mavins_link::frame::message_id(m) != imu_msg || imu.imu_index != 0 {
                        continue;
                    }
                    if let (Some(s), decode::SourceTime::Usec(us)) = (session.as_mut(), imu.time) {
                        s.on_highres(us, imu.gyro_radps, imu.accel_mps2);
                        match s.gate(t).0 {
                            Ekf2BiasGate::Hold => continue,
                            Ekf2BiasGate::Restore => {
                                trace.ekf2_bias_restored_samples += 1;
                                (imu.gyro_radps, imu.accel_mps2) =
                                    s.restore(imu.gyro_radps, imu.accel_mps2);
                            }
                            Ekf2BiasGate::AsSent => {}
                        }
                    }
                    let Some(t_us) = imu.time.as_us().checked_sub(boot_us) else {
                        continue;
                    };
                    trace.imu_used += 1;
                    let Ok(Some(o)) = est.push_imu(&imu.to_sample(t_us)) else {
                        continue;
                    };
                    let h = est.health();
                    if h.phase != Phase::Running {
                        continue;
                    }
                    let running_from = *trace.running_from_s.get_or_insert(o.t_us as f64 * 1e-6);
                    // Written so that a NaN closes the gate, as onboard's.
                    let gate_open = [
                        h.pos_horiz_test_ratio,
                        h.pos_vert_test_ratio,
                        h.vel_test_ratio,
                    ]
                    .iter()
                    .all(|r| *r < GATE_TEST_RATIO)
                        && h.sigma_pos_horiz_m < GATE_SIGMA_H_M
                        && (h.heading_aligned
                            || o.t_us as f64 * 1e-6 - running_from >= GATE_MAX_HEADING_WAIT_S);
                    if o.t_us < next_out || !gate_open {
                        continue;
                    }
                    next_out = o.t_us + out_us;
                    let truth = sim.truth_at(o.t_us);
                    let errors = sim.sensor_errors();
                    let dq = truth.q_nb * o.q_nb.inverse();
                    trace.samples.push(DemoSample {
                        t_s: o.t_us as f64 * 1e-6,
                        att_err_rad: attitude_error_angle(&truth.q_nb, &o.q_nb),
                        att_err_ned_rad: rotation_vector_from_quat(&dq),
                        horiz_err_m: ned_offset(&truth.position, &o.position).xy().norm(),
                        outage: outages.iter().any(|&(a, b)| o.t_us >= a && o.t_us < b),
                        sigma_att_rad: o.sigma_att_rad,
                        gyro_bias_est_radps: h.gyro_bias_radps,
                        gyro_bias_true_radps: errors.gyro_bias_radps,
                        accel_bias_est_mps2: h.accel_bias_mps2,
                        accel_bias_true_mps2: errors.accel_bias_mps2,
                        gyro_scale_est: h.gyro_scale,
                        gyro_scale_true: {
                            let c = &errors.imu_model.gyro.calibration;
                            c.scale_factor
                                + c.scale_temp_coeff
                                    * (errors.imu_temperature_c - c.reference_temp_c)
                        },
                        latencies_s: (h.gps_pos_latency_s, h.gps_vel_latency_s),
                        temperature_c: errors.imu_temperature_c,
                    });
                }
                Decoded::Gps(gps) => {
                    let t_src = gps.time.as_us();
                    // ArduPilot repeats the last fix at the stream rate.
                    if last_gps_us == Some(t_src) {
                        continue;
                    }
                    last_gps_us = Some(t_src);
                    let Some(t_us) = t_src.checked_sub(boot_us) else {
                        continue;
                    };
                    if let Ok(s) = gps.to_sample(t_us, &gps_opts) {
                        if est.push_gps(&s).is_ok() {
                            trace.gps_used += 1;
                            trace.first_gps_s.get_or_insert(t_us as f64 * 1e-6);
                        }
                    }
                }
            }
        }
    }
    trace.gyro_bias_steps = est.health().counters.gyro_bias_steps;
    trace.ekf2_bias_restored = session.as_ref().is_some_and(Ekf2BiasSession::restoring);
    Ok(trace)
}

/// RMS of `f` over the samples with `keep`, and their count.
fn rms(
    samples: &[DemoSample],
    keep: impl Fn(&DemoSample) -> bool,
    f: impl Fn(&DemoSample) -> f64,
) -> f64 {
    let v: Vec<f64> = samples.iter().filter(|s| keep(s)).map(f).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// The figures of one run, degrees and metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoFigures {
    /// Attitude RMS with GPS (the end-to-end test's figure), °.
    pub att_with_gps_deg: f64,
    /// Tilt (roll/pitch: N, E error components) RMS with GPS, °.
    pub tilt_with_gps_deg: f64,
    /// Heading (D component) RMS with GPS, °.
    pub heading_with_gps_deg: f64,
    /// Attitude RMS over 0–100 s, °.
    pub att_0_100_deg: f64,
    /// Attitude RMS from 2 s after the outage to the end, °.
    pub att_after_outage_deg: f64,
    /// Heading RMS from 2 s after the outage to the end, °.
    pub heading_after_outage_deg: f64,
    /// Horizontal RMS with GPS, m.
    pub horiz_with_gps_m: f64,
    /// Horizontal RMS during the outage and its recovery, m.
    pub horiz_outage_m: f64,
}

impl DemoFigures {
    /// The figures of `trace`; "after the outage" is from `after_s`.
    pub fn of(trace: &DemoTrace, after_s: f64) -> Self {
        let s = &trace.samples;
        let gps = |x: &DemoSample| !x.outage;
        let tilt = |x: &DemoSample| x.att_err_ned_rad.xy().norm().to_degrees();
        let head = |x: &DemoSample| x.att_err_ned_rad.z.to_degrees();
        let att = |x: &DemoSample| x.att_err_rad.to_degrees();
        Self {
            att_with_gps_deg: rms(s, gps, att),
            tilt_with_gps_deg: rms(s, gps, tilt),
            heading_with_gps_deg: rms(s, gps, head),
            att_0_100_deg: rms(s, |x| x.t_s < 100.0 && !x.outage, att),
            att_after_outage_deg: rms(s, |x| x.t_s >= after_s && !x.outage, att),
            heading_after_outage_deg: rms(s, |x| x.t_s >= after_s && !x.outage, head),
            horiz_with_gps_m: rms(s, gps, |x| x.horiz_err_m),
            horiz_outage_m: rms(s, |x| x.outage, |x| x.horiz_err_m),
        }
    }

    fn to_json(self) -> Value {
        json!({
            "att_with_gps_deg": self.att_with_gps_deg,
            "tilt_with_gps_deg": self.tilt_with_gps_deg,
            "heading_with_gps_deg": self.heading_with_gps_deg,
            "att_0_100_deg": self.att_0_100_deg,
            "att_after_outage_deg": self.att_after_outage_deg,
            "heading_after_outage_deg": self.heading_after_outage_deg,
            "horiz_with_gps_m": self.horiz_with_gps_m,
            "horiz_outage_m": self.horiz_outage_m,
        })
    }
}

/// EKF2 bias-convergence time constants the demo reports PX4 under, s.
const EKF2_BIAS_TAUS_S: [f64; 3] = [5.0, 20.0, 60.0];

/// `demo`: the end-to-end demo (`sim/scenarios/demo.toml`, 130 s, GPS out
/// 100–120 s) through both autopilot flavours' MAVLink, seeds `seed …
/// seed + runs − 1`. Passes when, for each flavour, the attitude RMS with
/// GPS is below 1° in at least 80 % of the runs and its median below 0.8°.
pub fn demo(opts: SuiteOptions, mut progress: impl FnMut(usize)) -> Result<SuiteReport, String> {
    let scenario = demo_scenario()?;
    let after_s = scenario
        .gps
        .outages
        .iter()
        .map(|o| o.start_s + o.duration_s + OUTAGE_RECOVERY_US as f64 * 1e-6)
        .fold(0.0, f64::max);
    let mut pass = true;
    let mut report =
        |cfg: EstimatorConfig, check: bool, pass: &mut bool| -> Result<Value, String> {
            let mut out = serde_json::Map::new();
            for flavour in [Flavour::Px4, Flavour::ArduPilot] {
                let mut runs = Vec::new();
                let mut att = Vec::new();
                for i in 0..opts.runs {
                    progress(i);
                    let seed = opts.seed + i as u64;
                    let tr = run_demo(&scenario, seed, flavour, cfg, DEMO_RUN_S)?;
                    let f = DemoFigures::of(&tr, after_s);
                    att.push(f.att_with_gps_deg);
                    let mut j = f.to_json();
                    j["seed"] = json!(seed);
                    j["aligned_s"] = json!(tr.running_from_s);
                    j["gyro_bias_steps"] = json!(tr.gyro_bias_steps);
                    runs.push(j);
                }
                let below = att.iter().filter(|a| **a < 1.0).count();
                let ok = below * 5 >= att.len() * 4 && median(&att) < 0.8;
                if check {
                    *pass &= ok;
                }
                out.insert(
                    flavour.name().to_string(),
                    json!({
                        "runs": att.len(),
                        "att_with_gps_below_1_deg": below,
                        "median_att_with_gps_deg": median(&att),
                        "p90_att_with_gps_deg": percentile(&att, 90.0),
                        "max_att_with_gps_deg": att.iter().copied().fold(f64::NAN, f64::max),
                        "pass": ok,
                        "per_seed": runs,
                    }),
                );
            }
            Ok(Value::Object(out))
        };
    let mut nonlinear = report(opts.config, true, &mut pass)?;
    let baseline = report(opts.config.as_baseline(), false, &mut pass)?;
    // Reported, not judged: PX4 with EKF2's bias estimates subtracted from
    // HIGHRES_IMU, EKF2 converging from zero at boot with a time constant
    // of τ (a model: how fast EKF2 learns depends on its tuning and the
    // vehicle's motion).
    // And the same with `mavins-onboard`'s `px4_ekf2_bias = "restore"` and
    // `"auto"` (the default), and `auto` where SCALED_IMU is a second IMU.
    let mut sweep = |mode: Option<Ekf2BiasMode>, second_imu: bool| -> Result<Value, String> {
        let mut out = serde_json::Map::new();
        for tau_s in EKF2_BIAS_TAUS_S {
            let mut att = Vec::new();
            let mut flagged = 0;
            let mut steps = Vec::new();
            let mut restored = 0;
            for i in 0..opts.runs {
                progress(i);
                let mut ap = AutopilotConfig::new(Flavour::Px4);
                ap.ekf2_bias_tau_s = Some(tau_s);
                let seed = opts.seed + i as u64;
                ap.px4_scaled_imu_second_imu = second_imu.then(|| SecondImu::consumer(seed));
                let tr = run_demo_ekf2_bias(&scenario, seed, ap, opts.config, DEMO_RUN_S, mode)?;
                att.push(DemoFigures::of(&tr, after_s).att_with_gps_deg);
                flagged += usize::from(tr.gyro_bias_steps > 0);
                steps.push(tr.gyro_bias_steps);
                restored += usize::from(tr.ekf2_bias_restored_samples > 0);
            }
            out.insert(
                format!("tau_{tau_s:.0}_s"),
                json!({
                    "median_att_with_gps_deg": median(&att),
                    "att_with_gps_below_1_deg": att.iter().filter(|a| **a < 1.0).count(),
                    "runs_flagging_a_gyro_bias_step": flagged,
                    "runs_restoring": restored,
                    "per_seed_att_with_gps_deg": att,
                    "per_seed_gyro_bias_steps": steps,
                }),
            );
        }
        Ok(Value::Object(out))
    };
    nonlinear["px4_ekf2_bias_subtracted"] = sweep(None, false)?;
    nonlinear["px4_ekf2_bias_restored"] = sweep(Some(Ekf2BiasMode::Restore), false)?;
    nonlinear["px4_ekf2_bias_auto"] = sweep(Some(Ekf2BiasMode::Auto), false)?;
    nonlinear["px4_ekf2_bias_auto_second_imu"] = sweep(Some(Ekf2BiasMode::Auto), true)?;
    Ok(SuiteReport {
        suite: "demo".into(),
        pass,
        nonlinear,
        baseline,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// GIVEN the simulated PX4 subtracting EKF2's biases (τ 20 s) WHEN its
    /// SCALED_IMU is a second IMU (own offset, the datasheet's noise) THEN
    /// `auto` passes HIGHRES_IMU as sent, and `restore` adds the second
    /// IMU's difference back anyway; WHEN it is the same IMU THEN `auto`
    /// restores.
    #[test]
    fn auto_restores_only_what_scaled_imu_shows_to_be_the_same_imu() {
        let scenario = demo_scenario().expect("demo parses");
        let run = |second: bool, mode: Ekf2BiasMode| {
            let mut ap = AutopilotConfig::new(Flavour::Px4);
            ap.ekf2_bias_tau_s = Some(20.0);
            ap.px4_scaled_imu_second_imu = second.then(|| SecondImu::consumer(1));
            let cfg = EstimatorConfig::for_autopilot_imu();
            run_demo_ekf2_bias(&scenario, 1, ap, cfg, 10.0, Some(mode)).expect("runs")
        };
        assert!(run(false, Ekf2BiasMode::Auto).ekf2_bias_restored);
        let other = run(true, Ekf2BiasMode::Auto);
        assert!(!other.ekf2_bias_restored && other.ekf2_bias_restored_samples == 0);
        assert!(run(true, Ekf2BiasMode::Restore).ekf2_bias_restored);
    }

    /// The in-process demo delivers what the end-to-end test's streams do:
    /// PX4 HIGHRES_IMU every 4 ms request on a 5 ms IMU (every sample),
    /// ArduPilot RAW_IMU at 200 Hz, one GPS solution per 5 Hz epoch (the
    /// ArduPilot repeats dropped), and the estimator aligns and is scored at
    /// the output rate once its heading is aligned.
    #[test]
    fn demo_streams_and_scores_both_flavours() {
        // (PX4 with `px4_ekf2_bias = "auto"`, as `mavins-onboard`'s default.)
        let scenario = demo_scenario().expect("demo parses");
        for flavour in [Flavour::Px4, Flavour::ArduPilot] {
            let tr = run_demo(
                &scenario,
                1,
                flavour,
                EstimatorConfig::for_autopilot_imu(),
                40.0,
            )
            .expect("runs");
            // 40 s at 200 Hz, allowing the first sample before the request;
            // PX4's held while SCALED_IMU is checked for the same IMU (21
            // pairs at 50 Hz: 84 samples), then restored.
            let held = if flavour == Flavour::Px4 { 84.0 } else { 0.0 };
            assert!(
                (tr.imu_used as f64 + held - 8000.0).abs() < 50.0,
                "{flavour}: {} IMU samples",
                tr.imu_used
            );
            assert_eq!(tr.ekf2_bias_restored, flavour == Flavour::Px4);
            // ArduPilot: one solution per 5 Hz epoch from the first fix on.
            // PX4 sends GPS_RAW_INT at most every 200 ms once asked for 5 Hz,
            // and the emulation sends a fix only on arrival, so a fix that
            // arrives (jitter) under 200 ms after the last one sent is never
            // sent: about one epoch in five is lost, never one in three.
            let first_gps = tr.first_gps_s.expect("a fix within 40 s");
            let epochs = (40.0 - first_gps) * 5.0;
            let n = tr.gps_used as f64;
            let ok = match flavour {
                Flavour::ArduPilot => (n - epochs).abs() < 3.0,
                Flavour::Px4 => n <= epochs + 1.0 && n > 0.67 * epochs,
            };
            assert!(ok, "{flavour}: {} GPS from {first_gps} s", tr.gps_used);
            let first = tr.running_from_s.expect("aligned within 40 s");
            assert!(
                first > 5.0,
                "{flavour}: aligned at {first} s, before take-off"
            );
            // The gate waits for the heading: the alignment starts the filter
            // with a heading 1σ of 10°, scoring begins once it is below 3°,
            // seconds later.
            let s0 = tr.samples.first().expect("scored within 40 s");
            assert!(
                s0.t_s > first + 1.0 && s0.sigma_att_rad.z < 3f64.to_radians(),
                "{flavour}: first scored at {} s (σ heading {}°), aligned at {first} s",
                s0.t_s,
                s0.sigma_att_rad.z.to_degrees()
            );
            let scored = tr.samples.len() as f64;
            let expect = (40.0 - s0.t_s) * OUTPUT_RATE_HZ;
            assert!(
                scored > 0.8 * expect && scored <= expect + 2.0,
                "{flavour}: {scored} scored, {expect} expected"
            );
        }
    }
}
