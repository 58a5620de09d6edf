//! The evaluation suites of the estimator (issue: the nonlinear error-state
//! corrector). Each runs seeded simulations in process for the nonlinear
//! filter and the linear baseline and reports `{"suite", "pass",
//! "nonlinear", "baseline"}`.

use mavins_core::estimator::outage_calibration::OutageCalibrationConfig;
use mavins_core::estimator::{CorrectionScheme, EstimatorConfig};
use mavins_core::maneuver::{figure_eight_with_gap, EIGHT_GAP_S, FIXEDWING_EIGHT_BANK_DEG};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

use super::run::{run, GyroRamp, ImuDelivery, RunSpec, RunTrace, Start};
use super::stats::{mean, median, nees_band, percentile, std_dev};
use crate::autopilot::ImuLowPass;
use crate::scenario::Outage;
use crate::Scenario;

/// A suite's report.
#[derive(Debug, Clone)]
pub struct SuiteReport {
    /// Suite name.
    pub suite: String,
    /// Whether the suite's criteria hold.
    pub pass: bool,
    /// Figures for the nonlinear filter.
    pub nonlinear: Value,
    /// Figures for the baseline.
    pub baseline: Value,
}

impl SuiteReport {
    /// The JSON object printed by `mavins-sim eval`.
    pub fn to_json(&self) -> Value {
        json!({"suite": self.suite, "pass": self.pass, "nonlinear": self.nonlinear, "baseline": self.baseline})
    }
}

/// Options shared by the suites.
#[derive(Debug, Clone, Copy)]
pub struct SuiteOptions {
    /// Number of seeded runs (per filter).
    pub runs: usize,
    /// First seed; run `i` uses `seed + i`.
    pub seed: u64,
    /// The nonlinear filter's configuration; the baseline is
    /// [`EstimatorConfig::as_baseline`] of it (same noise and settings).
    pub config: EstimatorConfig,
}

impl SuiteOptions {
    fn filter(&self, nonlinear: bool) -> EstimatorConfig {
        if nonlinear {
            self.config
        } else {
            self.config.as_baseline()
        }
    }
}

/// A built-in scenario with its scheduled GPS events removed (each suite
/// schedules its own).
pub fn clean_scenario(name: &str) -> Result<Scenario, String> {
    let mut s = Scenario::builtin(name).map_err(|e| e.to_string())?;
    s.gps.outages.clear();
    s.gps.glitches.clear();
    s.gps.fix_changes.clear();
    Ok(s)
}

fn deg(x: f64) -> f64 {
    x.to_radians()
}

/// The suites' start from the truth at 1 s: attitude errors drawn with 1σ
/// 1° / 1° / 3° (roll, pitch, yaw) plus `heading_offset_rad`, the filter's
/// attitude prior 1° / 1° / `prior_heading_rad`, velocity 0.2 m/s and
/// position 1 m.
pub fn start_from_truth(heading_offset_rad: f64, prior_heading_rad: f64) -> Start {
    Start::FromTruth {
        at_s: 1.0,
        sigma_att_rad: Vector3::new(deg(1.0), deg(1.0), deg(3.0)),
        prior_att_rad: Vector3::new(deg(1.0), deg(1.0), prior_heading_rad),
        sigma_vel_mps: 0.2,
        sigma_pos_m: 1.0,
        heading_offset_rad,
    }
}

fn both(
    runs: usize,
    mut f: impl FnMut(usize, bool) -> Result<RunTrace, String>,
) -> Result<(Vec<RunTrace>, Vec<RunTrace>), String> {
    let mut nl = Vec::with_capacity(runs);
    let mut bl = Vec::with_capacity(runs);
    for i in 0..runs {
        nl.push(f(i, true)?);
        bl.push(f(i, false)?);
    }
    Ok((nl, bl))
}

/// `heading`: initial heading unknown (nonlinear: its own in-motion
/// alignment; baseline: levelled, heading error uniform in ±180°, prior π);
/// `survey` and `fixedwing` alternately; a run passes when the heading error
/// stays below 2° from 30 s to 60 s after the first horizontal acceleration
/// above 1 m/s².
pub fn heading(opts: SuiteOptions, mut progress: impl FnMut(usize)) -> Result<SuiteReport, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let offsets: Vec<f64> = (0..opts.runs)
        .map(|_| rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
        .collect();
    let (nl, bl) = both(opts.runs, |i, nonlinear| {
        progress(i);
        let name = if i % 2 == 0 { "survey" } else { "fixedwing" };
        let cfg = opts.filter(nonlinear);
        run(&RunSpec {
            scenario: clean_scenario(name)?,
            seed: opts.seed + i as u64,
            config: cfg,
            start: if nonlinear {
                Start::Own
            } else {
                start_from_truth(offsets[i], std::f64::consts::PI)
            },
            ramp: None,
            duration_s: 150.0,
            trace_interval_s: 0.5,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
    })?;
    // Per run, reported beside the judgement: the heading error at 30 s
    // after the first horizontal acceleration (the "within 30 s"
    // read as converged by then), deg.
    let at_30_s = |traces: &[RunTrace]| -> Vec<f64> {
        traces
            .iter()
            .map(|t| {
                t.first_horiz_accel_s
                    .and_then(|t0| t.samples.iter().find(|s| s.t_s >= t0 + 30.0))
                    .map_or(f64::NAN, |s| s.heading_err_rad.abs().to_degrees())
            })
            .collect()
    };
    // Per run: largest heading error 30–60 s after the first horizontal
    // acceleration, deg, and the filter's own heading 1σ then, deg.
    let judge = |traces: &[RunTrace]| -> (usize, Vec<(f64, f64)>) {
        let mut fails = 0;
        let mut worst = Vec::new();
        for t in traces {
            let Some(t0) = t.first_horiz_accel_s else {
                fails += 1;
                worst.push((f64::NAN, f64::NAN));
                continue;
            };
            let w = t
                .samples
                .iter()
                .filter(|s| s.t_s >= t0 + 30.0 && s.t_s <= t0 + 60.0)
                .map(|s| {
                    (
                        s.heading_err_rad.abs().to_degrees(),
                        s.att_cov_rad2[(2, 2)].max(0.0).sqrt().to_degrees(),
                    )
                })
                .fold((f64::NAN, f64::NAN), |a, b| if a.0 >= b.0 { a } else { b });
            if w.0.is_nan() || w.0 >= 2.0 {
                fails += 1;
            }
            worst.push(w);
        }
        (fails, worst)
    };
    let (nf, nw) = judge(&nl);
    let (bf, bw) = judge(&bl);
    let fig = |fails: usize, w: &[(f64, f64)], at30: Vec<f64>| {
        let per_run: Vec<_> = w
            .iter()
            .enumerate()
            .map(|(i, (m, sd))| {
                json!({"seed": opts.seed + i as u64,
                       "scenario": if i % 2 == 0 { "survey" } else { "fixedwing" },
                       "worst_heading_err_deg": m, "heading_sigma_then_deg": sd})
            })
            .collect();
        let errs: Vec<f64> = w.iter().map(|x| x.0).collect();
        // Failures the filter itself expected: the error within 2σ of its
        // own heading uncertainty (information-limited, not a wrong answer).
        let within_2_sigma = w
            .iter()
            .filter(|(m, sd)| (m.is_nan() || *m >= 2.0) && *m <= 2.0 * sd)
            .count();
        json!({"runs": opts.runs, "failures": fails, "passes": opts.runs - fails,
               "failures_within_2_sigma": within_2_sigma,
               "not_judged_below_2_deg_at_30_s": at30.iter().filter(|e| **e < 2.0).count(),
               "not_judged_median_heading_err_at_30_s_deg": median(&at30),
               "median_worst_heading_err_deg": median(&errs), "p95_worst_heading_err_deg": percentile(&errs, 95.0),
               "max_worst_heading_err_deg": errs.iter().copied().fold(f64::NAN, f64::max),
               "per_run": per_run})
    };
    Ok(SuiteReport {
        suite: "heading".into(),
        pass: nf == 0,
        nonlinear: fig(nf, &nw, at_30_s(&nl)),
        baseline: fig(bf, &bw, at_30_s(&bl)),
    })
}

/// Consistency figures over the outage samples of many runs.
fn consistency_figures(traces: &[RunTrace], from_s: f64, to_s: f64) -> Value {
    // Average NEES across runs at each trace time, then over time.
    use std::collections::BTreeMap;
    let mut pos: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    let mut att: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    // Parts, for diagnosis: horizontal position (2 dof), vertical (1 dof),
    // heading (1 dof), tilt (2 dof).
    let mut parts: [Vec<f64>; 4] = Default::default();
    // Horizontal position NEES per dof by 10 s of the window, for diagnosis.
    let n_phase = (((to_s - from_s) / 10.0).ceil() as usize).max(1);
    let mut by_phase: Vec<Vec<f64>> = vec![Vec::new(); n_phase];
    let mut err2_by_phase: Vec<Vec<f64>> = vec![Vec::new(); n_phase];
    let mut var_by_phase: Vec<Vec<f64>> = vec![Vec::new(); n_phase];
    // Sensor-bias NEES per dof: gyro x–y, gyro z, accelerometer x–y, z.
    let mut bias_parts: [Vec<f64>; 4] = Default::default();
    let mut inside = 0usize;
    let mut total = 0usize;
    for t in traces {
        for s in t
            .samples
            .iter()
            .filter(|s| s.t_s >= from_s && s.t_s <= to_s)
        {
            let k = (s.t_s * 2.0).round() as i64;
            if let Some(inv) = s.pos_cov_m2.try_inverse() {
                pos.entry(k)
                    .or_default()
                    .push(s.pos_err_ned_m.dot(&(inv * s.pos_err_ned_m)));
            }
            if let Some(inv) = s.att_cov_rad2.try_inverse() {
                att.entry(k)
                    .or_default()
                    .push(s.att_err_rad.dot(&(inv * s.att_err_rad)));
            }
            let h = s.pos_cov_m2.fixed_view::<2, 2>(0, 0).into_owned();
            if let Some(inv) = h.try_inverse() {
                let e = s.pos_err_ned_m.xy();
                let nees = e.dot(&(inv * e));
                parts[0].push(nees);
                let k = (((s.t_s - from_s) / 10.0) as usize).min(n_phase - 1);
                by_phase[k].push(nees / 2.0);
                err2_by_phase[k].push(e.norm_squared() / 2.0);
                var_by_phase[k].push(h.trace() / 2.0);
            }
            let sq = |e: f64, v: f64| if v > 0.0 { Some(e * e / v) } else { None };
            parts[1].extend(sq(s.pos_err_ned_m.z, s.pos_cov_m2[(2, 2)]));
            parts[2].extend(sq(s.att_err_rad.z, s.att_cov_rad2[(2, 2)]));
            let t = s.att_cov_rad2.fixed_view::<2, 2>(0, 0).into_owned();
            if let Some(inv) = t.try_inverse() {
                let e = s.att_err_rad.xy();
                parts[3].push(e.dot(&(inv * e)));
            }
            let pair = |e: &Vector3<f64>, c: &Matrix3<f64>| {
                c.fixed_view::<2, 2>(0, 0)
                    .into_owned()
                    .try_inverse()
                    .map(|inv| e.xy().dot(&(inv * e.xy())) / 2.0)
            };
            bias_parts[0].extend(pair(&s.gyro_bias_err_radps, &s.gyro_bias_cov));
            bias_parts[1].extend(sq(s.gyro_bias_err_radps.z, s.gyro_bias_cov[(2, 2)]));
            bias_parts[2].extend(pair(&s.accel_bias_err_mps2, &s.accel_bias_cov));
            bias_parts[3].extend(sq(s.accel_bias_err_mps2.z, s.accel_bias_cov[(2, 2)]));
            total += 1;
            if s.pos_err_ned_m.xy().norm() <= 3.0 * s.sigma_h_m {
                inside += 1;
            }
        }
    }
    let avg = |m: &BTreeMap<i64, Vec<f64>>| -> (f64, f64, usize) {
        let n = m.values().map(Vec::len).min().unwrap_or(0);
        let (lo, hi) = nees_band(n.max(1), 3);
        let per_t: Vec<f64> = m.values().map(|v| mean(v)).collect();
        let frac = per_t.iter().filter(|v| **v >= lo && **v <= hi).count() as f64
            / per_t.len().max(1) as f64;
        (mean(&per_t), frac, n)
    };
    let (p_avg, p_frac, n) = avg(&pos);
    let (a_avg, a_frac, _) = avg(&att);
    let (lo, hi) = nees_band(n.max(1), 3);
    let contain = inside as f64 / total.max(1) as f64;
    json!({"runs": n, "nees_band_95": [lo, hi],
           "pos_nees_avg": p_avg, "pos_nees_in_band_fraction": p_frac,
           "att_nees_avg": a_avg, "att_nees_in_band_fraction": a_frac,
           "horiz_3sigma_containment": contain,
           "parts_mean_nees_per_dof": {"note": "diagnostic: mean NEES per degree of freedom (1 = honest) of each part over every outage sample",
               "pos_horizontal": mean(&parts[0]) / 2.0, "pos_vertical": mean(&parts[1]),
               "heading": mean(&parts[2]), "tilt": mean(&parts[3]) / 2.0,
               "pos_horizontal_by_10_s": by_phase.iter().map(|v| mean(v)).collect::<Vec<_>>(),
               "pos_horizontal_rms_err_m_by_10_s": err2_by_phase.iter().map(|v| mean(v).sqrt()).collect::<Vec<_>>(),
               "pos_horizontal_rms_sigma_m_by_10_s": var_by_phase.iter().map(|v| mean(v).sqrt()).collect::<Vec<_>>(),
               "gyro_bias_xy": mean(&bias_parts[0]), "gyro_bias_z": mean(&bias_parts[1]),
               "accel_bias_xy": mean(&bias_parts[2]), "accel_bias_z": mean(&bias_parts[3])},
           "pass": p_avg >= lo && p_avg <= hi && a_avg >= lo && a_avg <= hi && contain >= 0.99})
}

/// What the virtual outages did in `[from_s, to_s]` (diagnostic, not
/// judged): the factor κ they measured (median over samples), how often
/// it widened the σ, and the horizontal NEES per dof and 3σ containment
/// with the widened σ beside the filter's own.
fn calibrated_figures(traces: &[RunTrace], from_s: f64, to_s: f64) -> Value {
    let mut factors = Vec::new();
    let (mut own, mut widened) = (Vec::new(), Vec::new());
    let (mut inside, mut total, mut raised) = (0usize, 0usize, 0usize);
    for s in traces
        .iter()
        .flat_map(|t| t.samples.iter())
        .filter(|s| s.t_s >= from_s && s.t_s <= to_s)
    {
        factors.extend(s.outage_factor);
        let r = s.sigma_h_calibration_ratio;
        if r > 1.0 + 1e-9 {
            raised += 1;
        }
        let h = s.pos_cov_m2.fixed_view::<2, 2>(0, 0).into_owned();
        if let Some(inv) = h.try_inverse() {
            let e = s.pos_err_ned_m.xy();
            let nees = e.dot(&(inv * e)) / 2.0;
            own.push(nees);
            widened.push(nees / (r * r));
        }
        total += 1;
        if s.pos_err_ned_m.xy().norm() <= 3.0 * s.sigma_h_m * r {
            inside += 1;
        }
    }
    factors.sort_by(f64::total_cmp);
    let median = factors.get(factors.len() / 2).copied().unwrap_or(f64::NAN);
    json!({"note": "diagnostic, not judged: the onboard program's virtual outages (30 s dead-reckoned copies compared with the GPS-aided solution) beside each nonlinear run; κ ≥ 1 widens the dead-reckoned variance growth, 1 = the filter's own covariance held",
           "factor_median": median,
           "factor_max": factors.last().copied().unwrap_or(f64::NAN),
           "widened_fraction": raised as f64 / total.max(1) as f64,
           "pos_horizontal_nees_per_dof_own": mean(&own),
           "pos_horizontal_nees_per_dof_calibrated": mean(&widened),
           "horiz_3sigma_containment_calibrated": inside as f64 / total.max(1) as f64})
}

/// Per run, the horizontal error at the first trace sample at or after
/// `t_s`, m (runs that never reach it are left out).
pub fn horiz_err_at(traces: &[RunTrace], t_s: f64) -> Vec<f64> {
    traces
        .iter()
        .filter_map(|t| {
            t.samples
                .iter()
                .find(|s| s.t_s >= t_s)
                .map(|s| s.pos_err_ned_m.xy().norm())
        })
        .collect()
}

fn outage_scenario(start_s: f64, len_s: f64) -> Result<Scenario, String> {
    let mut s = clean_scenario("survey")?;
    s.gps.outages.push(Outage {
        start_s,
        duration_s: len_s,
    });
    Ok(s)
}

/// `consistency`: 60 s outages after 180 s on `survey`; average NEES of
/// position and attitude over the outage inside the 95 % chi-square band,
/// and the 3σ horizontal bound containing the true error in ≥ 99 % of samples.
pub fn consistency(
    opts: SuiteOptions,
    mut progress: impl FnMut(usize),
) -> Result<SuiteReport, String> {
    // `shared_rotation`: the simulated triads as drawn (their misalignments
    // include a rotation common to both, indistinguishable from attitude);
    // without it: the accelerometer's misalignment zeroed, so the gyro's is
    // relative to it (the diagnostic run below, nonlinear filter only).
    let spec = |i: usize, nonlinear: bool, shared_rotation: bool| -> Result<RunSpec, String> {
        let mut scenario = outage_scenario(180.0, 60.0)?;
        if !shared_rotation {
            scenario.imu.accel.misalignment = Some([[0.0; 3]; 3]);
        }
        Ok(RunSpec {
            scenario,
            seed: opts.seed + i as u64,
            config: opts.filter(nonlinear),
            start: start_from_truth(0.0, deg(3.0)),
            ramp: None,
            duration_s: 241.0,
            trace_interval_s: 0.5,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
    };
    // The nonlinear runs carry the onboard program's virtual outages
    // (they never change the estimate): the `outage_calibration` block
    // below says whether they would widen an honest filter's σ.
    let (nl, bl) = both(opts.runs, |i, nonlinear| {
        progress(i);
        let mut s = spec(i, nonlinear, true)?;
        if nonlinear {
            s.outage_calibration = Some(OutageCalibrationConfig::default());
        }
        run(&s)
    })?;
    let relative: Vec<RunTrace> = (0..opts.runs)
        .map(|i| run(&spec(i, true, false)?))
        .collect::<Result<_, _>>()?;
    let mut n = consistency_figures(&nl, 180.5, 240.0);
    n["outage_calibration"] = calibrated_figures(&nl, 180.5, 240.0);
    let b = consistency_figures(&bl, 180.5, 240.0);
    let r = consistency_figures(&relative, 180.5, 240.0);
    n["without_shared_rotation"] = json!({
        "note": "diagnostic, not judged: the same runs with the simulated accelerometer's misalignment zeroed, so the two triads share no rotation (a rotation common to both is indistinguishable from an attitude error with GPS alone)",
        "att_nees_avg": r["att_nees_avg"], "pos_nees_avg": r["pos_nees_avg"],
        "horiz_3sigma_containment": r["horiz_3sigma_containment"],
    });
    Ok(SuiteReport {
        suite: "consistency".into(),
        pass: n["pass"].as_bool().unwrap_or(false),
        nonlinear: n,
        baseline: b,
    })
}

/// `fixedwing` flying its testing maneuvers back to back: the loiter
/// circles, the climb, the full circle and the 60 s straight legs removed,
/// so that 30 s straight are followed by the S-turns, 40 s straight, the
/// figure-eight, the doublets.
pub fn maneuvering_fixedwing() -> Result<Scenario, String> {
    use crate::segment::Segment;
    let mut sc = clean_scenario("fixedwing")?;
    sc.name = "fixedwing-maneuvers".into();
    sc.segments.retain(|seg| match seg {
        Segment::Turn { angle_deg, .. } => angle_deg.abs() < 360.0,
        Segment::Climb { .. } => false,
        Segment::Straight { duration_s, .. } => duration_s.is_none_or(|d| d < 60.0),
        _ => true,
    });
    sc.segment_lines.clear();
    Ok(sc)
}

/// Bank of the `latency` suite's figure-eights, degrees, as the documented
/// calibration flight's ([`FIXEDWING_EIGHT_BANK_DEG`]): every loop is
/// joined to the next by a 1 s straight, so the bank reversal peaks at
/// 44.3° (with the onboard executor's 0.5 s blends as with `fixedwing`'s
/// 5 s ones, which the straight cuts to 0.5 s), inside ArduPlane's default
/// `ROLL_LIMIT_DEG` of 45°. Past the manoeuvre planner's default 35°
/// envelope limit: a purpose-built flight, not one the planner would pick.
pub const LATENCY_EIGHT_BANK_DEG: f64 = FIXEDWING_EIGHT_BANK_DEG;

/// Largest bank of the `latency` suite's flight, degrees: ArduPlane's
/// default roll limit (`ROLL_LIMIT_DEG`; PX4's `FW_R_LIM` is 50°).
pub const LATENCY_FLIGHT_MAX_BANK_DEG: f64 = 45.0;

/// The `latency` suite's flight: `fixedwing`'s first 30 s straight, then
/// five figure-eights at a [`LATENCY_EIGHT_BANK_DEG`] bank (radius 52 m
/// and 22 °/s at 20 m/s: each loop reverses the velocity in 8 s), every
/// loop joined to the next by a 1 s straight, then 30 s straight. Why this flight teaches the position
/// latency: a latency error δτ puts the GPS track v·δτ behind; on one
/// circle that is the track rotated by ω·δτ, a heading error; the
/// figure-eight flips the sign of ω every loop, which separates the two;
/// and the faster the velocity reverses, the less the receiver's
/// correlated drift (τ 120 s) moves in between.
pub fn latency_fixedwing() -> Result<Scenario, String> {
    use crate::segment::Segment;
    let mut sc = clean_scenario("fixedwing")?;
    sc.name = "fixedwing-latency-eights".into();
    let straight = |s: f64| Segment::Straight {
        duration_s: Some(s),
        distance_m: None,
    };
    let eight = figure_eight_with_gap(LATENCY_EIGHT_BANK_DEG);
    sc.segments = vec![straight(30.0)];
    for k in 0..5 {
        if k > 0 {
            sc.segments.push(straight(EIGHT_GAP_S));
        }
        sc.segments.push(eight.clone());
    }
    sc.segments.push(straight(30.0));
    sc.segment_lines.clear();
    Ok(sc)
}

/// Seconds of maneuvering flight after which the `latency` suite judges
/// the estimates (the issue: "after 120 s of maneuvering flight").
pub const LATENCY_JUDGED_AFTER_MANEUVERING_S: f64 = 120.0;

/// When `sc` starts maneuvering: the start of its first segment that is
/// not straight and level, s.
pub fn maneuvering_start_s(sc: &Scenario) -> Result<f64, String> {
    use crate::segment::Segment;
    let traj = sc.trajectory().map_err(|e| e.to_string())?;
    sc.segments
        .iter()
        .zip(traj.segment_spans())
        .find(|(seg, _)| !matches!(seg, Segment::Straight { .. }))
        .map(|(_, span)| span.0)
        .ok_or_else(|| format!("{} never maneuvers", sc.name))
}

/// One latency run of `sc` with 120 ms / 200 ms: the (position, velocity)
/// latency errors after [`LATENCY_JUDGED_AFTER_MANEUVERING_S`] of
/// maneuvering, ms.
fn latency_errors_ms(
    sc: &Scenario,
    seed: u64,
    config: EstimatorConfig,
    imu_lowpass: Option<ImuLowPass>,
) -> Result<LatencyErrors, String> {
    let imu_delivery = ImuDelivery {
        lowpass: imu_lowpass,
        ..ImuDelivery::AS_SIMULATED
    };
    let mut sc = sc.clone();
    sc.gps.latency_pos_s = 0.120;
    sc.gps.latency_vel_s = 0.200;
    let judged_s = maneuvering_start_s(&sc)? + LATENCY_JUDGED_AFTER_MANEUVERING_S;
    let tr = run(&RunSpec {
        scenario: sc,
        seed,
        config,
        start: start_from_truth(0.0, deg(3.0)),
        ramp: None,
        duration_s: judged_s + 5.0,
        trace_interval_s: 0.5,
        outage_calibration: None,
        imu_delivery,
    })?;
    let Some(last) = tr.samples.iter().find(|s| s.t_s >= judged_s) else {
        return Err(format!("run ended before {judged_s:.0} s"));
    };
    Ok(LatencyErrors {
        pos_ms: (last.latencies_s.0 - tr.true_latencies_s.0) * 1e3,
        vel_ms: (last.latencies_s.1 - tr.true_latencies_s.1) * 1e3,
        pos_sigma_ms: last.latency_sigmas_s.0 * 1e3,
        vel_sigma_ms: last.latency_sigmas_s.1 * 1e3,
    })
}

/// One latency run's errors (estimate − truth) and the filter's own 1σ, ms.
#[derive(Debug, Clone, Copy)]
struct LatencyErrors {
    pos_ms: f64,
    vel_ms: f64,
    pos_sigma_ms: f64,
    vel_sigma_ms: f64,
}

/// `latency`: 120 ms position and 200 ms velocity latency on `fixedwing`
/// flying figure-eights at a 38° bank ([`latency_fixedwing`]); both
/// estimates within 10 ms of the truth after 120 s of maneuvering flight
/// (the eights start at 30 s: judged at 150 s). Reported beside it, not
/// judged: the same judgement on `fixedwing`'s own testing maneuvers
/// ([`maneuvering_fixedwing`]: S-turns of 30°, a 40 s straight leg, one
/// figure-eight of 120 m radius, doublets), and on `fixedwing` itself, 30 s
/// straight and then one long loiter, where a latency error δτ is
/// indistinguishable from a heading error ω·δτ (on a circle, the track δτ
/// earlier is the track rotated by ω·δτ) and heading is known to ≈ 0.5°,
/// not the 0.075° that 10 ms at the loiter's 0.13 rad/s would need.
pub fn latency(opts: SuiteOptions, mut progress: impl FnMut(usize)) -> Result<SuiteReport, String> {
    let mut nl_err = Vec::new();
    let mut baseline_note = Vec::new();
    let mut loiter = Vec::new();
    let mut scenario_maneuvers = Vec::new();
    let maneuvers = latency_fixedwing()?;
    let own_maneuvers = maneuvering_fixedwing()?;
    let plain = clean_scenario("fixedwing")?;
    for i in 0..opts.runs {
        progress(i);
        let seed = opts.seed + i as u64;
        loiter.push(latency_errors_ms(&plain, seed, opts.filter(true), None)?);
        scenario_maneuvers.push(latency_errors_ms(
            &own_maneuvers,
            seed,
            opts.filter(true),
            None,
        )?);
        for (nonlinear, sink) in [(true, &mut nl_err), (false, &mut baseline_note)] {
            sink.push(latency_errors_ms(
                &maneuvers,
                seed,
                opts.filter(nonlinear),
                None,
            )?);
        }
    }
    let within = |v: &[LatencyErrors], ms: f64| {
        v.iter()
            .filter(|e| e.pos_ms.abs() <= ms && e.vel_ms.abs() <= ms)
            .count()
    };
    let fig = |v: &[LatencyErrors], estimated: bool| {
        let p: Vec<f64> = v.iter().map(|e| e.pos_ms.abs()).collect();
        let q: Vec<f64> = v.iter().map(|e| e.vel_ms.abs()).collect();
        let mut f = json!({"runs": v.len(), "latencies_estimated": estimated,
               "pos_latency_abs_err_ms_median": median(&p), "pos_latency_abs_err_ms_max": p.iter().copied().fold(f64::NAN, f64::max),
               "vel_latency_abs_err_ms_median": median(&q), "vel_latency_abs_err_ms_max": q.iter().copied().fold(f64::NAN, f64::max)});
        if estimated {
            f["runs_within_10_ms"] = json!(within(v, 10.0));
            f["runs_within_5_ms"] = json!(within(v, 5.0));
            f["pos_latency_sigma_ms_median"] = json!(median(
                &v.iter().map(|e| e.pos_sigma_ms).collect::<Vec<_>>()
            ));
        }
        f
    };
    let ok = within(&nl_err, 10.0);
    let mut n = fig(&nl_err, true);
    // The filter's own view: how many errors lie within its 2σ.
    n["pos_within_2_sigma"] = json!(nl_err
        .iter()
        .filter(|e| e.pos_ms.abs() <= 2.0 * e.pos_sigma_ms)
        .count());
    n["per_run"] = json!(nl_err
        .iter()
        .enumerate()
        .map(|(i, e)| json!({"seed": opts.seed + i as u64, "pos_latency_err_ms": e.pos_ms, "vel_latency_err_ms": e.vel_ms,
                             "pos_latency_sigma_ms": e.pos_sigma_ms, "vel_latency_sigma_ms": e.vel_sigma_ms}))
        .collect::<Vec<_>>());
    let mut m = fig(&scenario_maneuvers, true);
    m["scenario"] = json!(own_maneuvers.name);
    m["judged_at_s"] =
        json!(maneuvering_start_s(&own_maneuvers)? + LATENCY_JUDGED_AFTER_MANEUVERING_S);
    n["scenario"] = json!(maneuvers.name);
    n["judged_at_s"] = json!(maneuvering_start_s(&maneuvers)? + LATENCY_JUDGED_AFTER_MANEUVERING_S);
    n["loiter_not_judged"] = fig(&loiter, true);
    n["scenario_maneuvers_not_judged"] = m;
    Ok(SuiteReport {
        suite: "latency".into(),
        pass: ok == opts.runs,
        nonlinear: n,
        baseline: fig(&baseline_note, false),
    })
}

/// Steady-state attitude error figures of one scheme.
fn steady_state(traces: &[RunTrace], from_s: f64) -> Value {
    let mut per_run_mean = [Vec::new(), Vec::new(), Vec::new()];
    let mut sq = Vec::new();
    for t in traces {
        let w: Vec<&super::run::TraceSample> =
            t.samples.iter().filter(|s| s.t_s >= from_s).collect();
        for (axis, acc) in per_run_mean.iter_mut().enumerate() {
            acc.push(mean(
                &w.iter()
                    .map(|s| s.att_err_rad[axis].to_degrees())
                    .collect::<Vec<_>>(),
            ));
        }
        sq.extend(w.iter().map(|s| s.att_err_rad.norm_squared()));
    }
    let zero_mean = per_run_mean.iter().all(|m| {
        let se = std_dev(m) / (m.len() as f64).sqrt();
        mean(m).abs() <= 3.0 * se.max(1e-3)
    });
    json!({"mean_att_err_deg_ned": per_run_mean.iter().map(|m| mean(m)).collect::<Vec<_>>(),
           "stderr_deg_ned": per_run_mean.iter().map(|m| std_dev(m) / (m.len() as f64).sqrt()).collect::<Vec<_>>(),
           "zero_mean": zero_mean,
           "rms_att_err_deg": mean(&sq).sqrt().to_degrees()})
}

/// `astatism` (the paper's conclusion 2): a constant gyro bias gives a
/// zero-mean steady-state attitude error for closed loop and two-loop; a
/// gyro-bias ramp gives two-loop ≤ 0.3× the closed loop's steady-state error.
pub fn astatism(
    opts: SuiteOptions,
    mut progress: impl FnMut(usize),
) -> Result<SuiteReport, String> {
    let constant = GyroRamp {
        constant_radps: Vector3::new(0.2, -0.1, 0.15).map(deg),
        rate_radps2: Vector3::zeros(),
    };
    let ramp = GyroRamp {
        constant_radps: Vector3::zeros(),
        rate_radps2: Vector3::new(1.0, -1.0, 2.0).map(deg) / 600.0,
    };
    let mut figures = |linear: bool| -> Result<Value, String> {
        let mut out = serde_json::Map::new();
        for (label, bias) in [("constant_bias", constant), ("bias_ramp", ramp)] {
            let mut by_scheme = serde_json::Map::new();
            for (sname, scheme) in [
                ("closed_loop", CorrectionScheme::ClosedLoop),
                ("two_loop", CorrectionScheme::TwoLoop),
            ] {
                let mut traces = Vec::new();
                for i in 0..opts.runs {
                    progress(i);
                    let base = opts.filter(!linear);
                    traces.push(run(&RunSpec {
                        scenario: clean_scenario("survey")?,
                        seed: opts.seed + i as u64,
                        config: EstimatorConfig {
                            correction: scheme,
                            ..base
                        },
                        start: start_from_truth(0.0, deg(3.0)),
                        ramp: Some(bias),
                        duration_s: 400.0,
                        trace_interval_s: 1.0,
                        outage_calibration: None,
                        imu_delivery: ImuDelivery::AS_SIMULATED,
                    })?);
                }
                by_scheme.insert(sname.into(), steady_state(&traces, 200.0));
            }
            out.insert(label.into(), Value::Object(by_scheme));
        }
        let closed = out["bias_ramp"]["closed_loop"]["rms_att_err_deg"]
            .as_f64()
            .unwrap_or(f64::NAN);
        let two = out["bias_ramp"]["two_loop"]["rms_att_err_deg"]
            .as_f64()
            .unwrap_or(f64::NAN);
        out.insert("ramp_two_loop_over_closed_loop".into(), json!(two / closed));
        let zero = ["closed_loop", "two_loop"].iter().all(|s| {
            out["constant_bias"][*s]["zero_mean"]
                .as_bool()
                .unwrap_or(false)
        });
        out.insert("pass".into(), json!(zero && two / closed <= 0.3));
        Ok(Value::Object(out))
    };
    let n = figures(false)?;
    let b = figures(true)?;
    Ok(SuiteReport {
        suite: "astatism".into(),
        pass: n["pass"].as_bool().unwrap_or(false),
        nonlinear: n,
        baseline: b,
    })
}

/// `outage`: consumer IMU, a 60 s outage after 3 minutes of `survey`;
/// median and 95th-percentile horizontal error at the end of the outage,
/// nonlinear ≤ 0.7× baseline.
pub fn outage(opts: SuiteOptions, mut progress: impl FnMut(usize)) -> Result<SuiteReport, String> {
    let (nl, bl) = both(opts.runs, |i, nonlinear| {
        progress(i);
        run(&RunSpec {
            scenario: outage_scenario(180.0, 60.0)?,
            seed: opts.seed + i as u64,
            config: opts.filter(nonlinear),
            start: start_from_truth(0.0, deg(3.0)),
            ramp: None,
            duration_s: 240.5,
            trace_interval_s: 0.5,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
    })?;
    let (n, b) = (horiz_err_at(&nl, 240.0), horiz_err_at(&bl, 240.0));
    let fig = |v: &[f64]| json!({"runs": v.len(), "median_horiz_err_m": median(v), "p95_horiz_err_m": percentile(v, 95.0), "max_horiz_err_m": v.iter().copied().fold(f64::NAN, f64::max)});
    let pass = median(&n) <= 0.7 * median(&b) && percentile(&n, 95.0) <= 0.7 * percentile(&b, 95.0);
    let mut nf = fig(&n);
    nf["ratio_median_vs_baseline"] = json!(median(&n) / median(&b));
    nf["ratio_p95_vs_baseline"] = json!(percentile(&n, 95.0) / percentile(&b, 95.0));
    Ok(SuiteReport {
        suite: "outage".into(),
        pass,
        nonlinear: nf,
        baseline: fig(&b),
    })
}

#[cfg(test)]
mod latency_scenario_tests {
    use super::*;
    use crate::segment::Segment;

    /// GIVEN the latency suite's flight with ArduPlane's 20 / 20 Hz IMU
    /// filter on the samples, run at the scenario's 200 Hz
    /// WHEN the estimator is not told of it
    /// THEN both latencies come out short by the filter's delay (the
    /// filter's own, from its coefficients: 10.9 ms at 200 Hz), as the GPS
    /// looks that much fresher against the late IMU
    /// AND WHEN it is told (`imu.*_lowpass_hz`)
    /// THEN both are within 5 ms of the truth, as without the filter.
    #[test]
    fn an_imu_filter_the_estimator_is_not_told_of_shortens_both_latencies_by_its_delay() {
        use crate::autopilot::Flavour;
        use mavins_core::lowpass::Butterworth2;
        let sc = latency_fixedwing().expect("builds");
        let lowpass = ImuLowPass::stack_default(Flavour::ArduPilot, sc.vehicle);
        let tau_ms = Butterworth2::new(f64::from(sc.imu.rate_hz), lowpass.gyro_hz)
            .expect("filter")
            .dc_group_delay_s()
            * 1e3;
        let mut told = EstimatorConfig::default();
        told.imu.gyro_lowpass_hz = lowpass.gyro_hz;
        told.imu.accel_lowpass_hz = lowpass.accel_hz;
        let (mut untold_sum, mut n) = (0.0, 0.0);
        for seed in 1..=3 {
            let untold = latency_errors_ms(&sc, seed, EstimatorConfig::default(), Some(lowpass))
                .expect("runs");
            let fixed = latency_errors_ms(&sc, seed, told, Some(lowpass)).expect("runs");
            println!(
                "seed {seed}: untold {:+.2} / {:+.2} ms, told {:+.2} / {:+.2} ms (filter delay {tau_ms:.2} ms)",
                untold.pos_ms, untold.vel_ms, fixed.pos_ms, fixed.vel_ms
            );
            assert!(fixed.pos_ms.abs() <= 5.0 && fixed.vel_ms.abs() <= 5.0);
            untold_sum += untold.pos_ms + untold.vel_ms;
            n += 2.0;
        }
        let mean = untold_sum / n;
        assert!(
            (mean + tau_ms).abs() < 3.0,
            "mean {mean} ms against −{tau_ms} ms"
        );
        // Unequal cutoffs (ArduRover's 4 / 10 Hz, the accelerometer read
        // 33.8 ms earlier than the gyro, interpolated): told, as good.
        let rover = ImuLowPass {
            gyro_hz: 4.0,
            accel_hz: 10.0,
        };
        let mut told = EstimatorConfig::default();
        told.imu.gyro_lowpass_hz = rover.gyro_hz;
        told.imu.accel_lowpass_hz = rover.accel_hz;
        for seed in 1..=2 {
            let e = latency_errors_ms(&sc, seed, told, Some(rover)).expect("runs");
            println!(
                "seed {seed}, 4 / 10 Hz told: {:+.2} / {:+.2} ms",
                e.pos_ms, e.vel_ms
            );
            assert!(e.pos_ms.abs() <= 5.0 && e.vel_ms.abs() <= 5.0);
        }
    }

    /// The latency suite's flight: figure-eights from 30 s, still flying
    /// one when judged at 150 s, banked 38° and turning at g·tan 38° / v
    /// halfway round each loop, never beyond ArduPlane's default 45° roll
    /// limit in the reversals — with the scenario's blends and with the
    /// onboard executor's 0.5 s ones —, staying within 300 m of the start.
    #[test]
    fn latency_fixedwing_flies_figure_eights_within_the_roll_limit() {
        use mavins_core::kinematics::TangentTrajectory;
        use mavins_core::maneuver::{Envelope, EnvelopeLimits};
        let sc = latency_fixedwing().expect("builds");
        let traj = sc.trajectory().expect("flies");
        let spans: Vec<(f64, f64)> = sc
            .segments
            .iter()
            .zip(traj.segment_spans())
            .filter(|(s, _)| matches!(s, Segment::FigureEight { .. }))
            .map(|(_, span)| *span)
            .collect();
        assert_eq!(spans.len(), 5);
        let start = maneuvering_start_s(&sc).expect("maneuvers");
        assert!((29.0..31.0).contains(&start), "eights at {start} s");
        let judged = start + LATENCY_JUDGED_AFTER_MANEUVERING_S;
        assert!(
            spans.iter().any(|&(a, b)| a <= judged && judged + 5.0 < b),
            "not in an eight at {judged} s: {spans:?}"
        );
        let (t0, t1) = (spans[0].0, spans[spans.len() - 1].1);
        let env = Envelope::of(&traj, t0, t1).expect("an envelope");
        let limits = EnvelopeLimits {
            max_duration_s: f64::INFINITY,
            max_deviation_m: f64::INFINITY,
            max_tilt_rad: LATENCY_FLIGHT_MAX_BANK_DEG.to_radians(),
            ..EnvelopeLimits::default()
        };
        assert_eq!(env.exceeds(&limits), None, "{env:?}");
        // With the executor's 0.5 s blends: the straights already cut the
        // blends at the reversals to 0.5 s (half a neighbouring piece), so
        // this guards the entries from straight flight into the loops.
        let executor = Scenario {
            blend_s: 0.5,
            ..sc.clone()
        };
        let exec_traj = executor.trajectory().expect("flies");
        let exec_env = Envelope::of(&exec_traj, t0, t1).expect("an envelope");
        assert_eq!(exec_env.exceeds(&limits), None, "{exec_env:?}");
        // Halfway round each of an eight's two loops (a quarter and three
        // quarters into the eight, away from the blends): banked 38°,
        // turning at the coordinated rate g·tan φ / v, the loops opposite
        // ways.
        let bank = LATENCY_EIGHT_BANK_DEG.to_radians();
        for &(a, b) in &spans {
            let yaw_rates: Vec<f64> = [0.25, 0.75]
                .iter()
                .map(|quarter| {
                    let t = a + quarter * (b - a);
                    let k = traj.kinematics(t);
                    let tilt = (k.q_lb * nalgebra::Vector3::z()).z.clamp(-1.0, 1.0).acos();
                    assert!(
                        (tilt - bank).abs() < 0.5f64.to_radians(),
                        "tilt {tilt} at {t} s"
                    );
                    let yaw_rate = (k.q_lb * k.omega_lb_b_radps).z;
                    let want = 9.80665 * bank.tan() / k.vel_l_mps.xy().norm();
                    assert!(
                        (yaw_rate.abs() - want).abs() < 0.02 * want,
                        "yaw rate {yaw_rate} against {want} at {t} s"
                    );
                    yaw_rate
                })
                .collect();
            assert!(yaw_rates[0] * yaw_rates[1] < 0.0, "{yaw_rates:?}");
        }
    }

    /// The scenario's own testing maneuvers, reported beside the latency
    /// suite's judged flight (and flown by `eval maneuvers`): the S-turns
    /// start at 30 s, the figure-eight before 100 s, the flight is still
    /// maneuvering 120 s after the S-turns began, and no turn of a full
    /// circle (a loiter) is left.
    #[test]
    fn maneuvering_fixedwing_flies_its_testing_maneuvers_early() {
        let sc = maneuvering_fixedwing().expect("builds");
        let traj = sc.trajectory().expect("flies");
        let start_of = |pick: fn(&Segment) -> bool| {
            sc.segments
                .iter()
                .zip(traj.segment_spans())
                .find(|(s, _)| pick(s))
                .map(|(_, span)| span.0)
        };
        let s_turn = start_of(|s| matches!(s, Segment::STurn { .. })).expect("S-turns");
        let eight = start_of(|s| matches!(s, Segment::FigureEight { .. })).expect("figure-eight");
        assert!((29.0..31.0).contains(&s_turn), "S-turns at {s_turn} s");
        assert!(eight < 100.0, "figure-eight at {eight} s");
        assert!(sc.segments.iter().all(|s| match s {
            Segment::Turn { angle_deg, .. } => angle_deg.abs() < 360.0,
            _ => true,
        }));
        let judged =
            maneuvering_start_s(&sc).expect("maneuvers") + LATENCY_JUDGED_AFTER_MANEUVERING_S;
        assert!((149.0..151.0).contains(&judged), "judged at {judged} s");
        let (seg, _) = sc
            .segments
            .iter()
            .zip(traj.segment_spans())
            .find(|(_, span)| span.0 <= judged && judged < span.1)
            .expect("still flying when judged");
        assert!(
            !matches!(seg, Segment::Straight { .. }),
            "{seg:?} at {judged} s"
        );
    }
}

#[cfg(test)]
mod alignment_replay_tests {
    use super::*;
    use mavins_core::estimator::Counters;

    /// The heading suite's judgement for one run: largest heading error 30–60 s
    /// after the first horizontal acceleration above 1 m/s², deg.
    fn worst_heading_deg(scenario: &str, seed: u64, replay_s: f64) -> (f64, Counters) {
        let config = EstimatorConfig {
            alignment_replay_s: replay_s,
            ..EstimatorConfig::default()
        };
        let t = run(&RunSpec {
            scenario: clean_scenario(scenario).expect("built-in"),
            seed,
            config,
            start: Start::Own,
            ramp: None,
            duration_s: 100.0,
            trace_interval_s: 0.5,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
        .expect("runs");
        let t0 = t.first_horiz_accel_s.expect("accelerates");
        let worst = t
            .samples
            .iter()
            .filter(|s| s.t_s >= t0 + 30.0 && s.t_s <= t0 + 60.0)
            .map(|s| s.heading_err_rad.abs().to_degrees())
            .fold(f64::NAN, f64::max);
        (worst, t.counters)
    }

    /// GIVEN survey seed 79 (an IMU whose tilt error after the in-motion
    /// alignment was 3.6°, balanced by an accelerometer bias the filter
    /// cannot yet tell from it) WHEN the filter starts at the alignment THEN
    /// the heading is worse than WHEN it replays the 30 s before (standing
    /// still, hover yaw turns), which keeps it within 3°. (Starting at the
    /// alignment the heading walked off by 30° on the first straight leg
    /// until the alignment solved for the residual biases, 2026-12-18:
    /// 2.4° since, 0.7° with the replay.)
    #[test]
    fn replaying_the_inputs_before_the_alignment_keeps_the_heading() {
        let (at_alignment, c0) = worst_heading_deg("survey", 79, 0.0);
        let (replayed, c1) = worst_heading_deg("survey", 79, 30.0);
        println!("survey seed 79: worst heading {at_alignment:.1}° from the alignment, {replayed:.1}° with the replay");
        assert!(replayed < at_alignment, "{replayed} against {at_alignment}");
        assert!(replayed < 3.0, "{replayed}");
        // The same inputs, each counted once, whether replayed or not; the
        // replay started the filter once (one attitude reset, no restart).
        assert_eq!(
            (
                c1.imu_samples,
                c1.gps_received,
                c1.imu_rejected,
                c1.gps_invalid
            ),
            (
                c0.imu_samples,
                c0.gps_received,
                c0.imu_rejected,
                c0.gps_invalid
            )
        );
        assert_eq!((c1.att_resets, c1.filter_resets), (1, 0));
        assert!(
            c1.gps_vel_fused > c0.gps_vel_fused,
            "the replay fuses the 30 s before"
        );
    }
}

#[cfg(test)]
mod observability_tests {
    use super::*;

    /// Information the heading gained from the measurements between two
    /// trace samples (nats): the monitor's window forgets with e^{−Δt/W},
    /// so `−ln ρ(t₂) + ln ρ(t₁)·e^{−Δt/W}`.
    fn gained(
        a: &super::super::run::TraceSample,
        b: &super::super::run::TraceSample,
        w: f64,
    ) -> f64 {
        let k = (-(b.t_s - a.t_s) / w).exp();
        -b.observability.heading.ln() + a.observability.heading.ln() * k
    }

    /// GIVEN the survey flown from a known start WHEN it holds a straight,
    /// unaccelerated leg THEN the monitor shows the heading learning
    /// (almost) nothing — heading is unobservable without horizontal
    /// acceleration — and WHEN it turns THEN it learns; the turn teaches at
    /// least ten times as much per second.
    #[test]
    fn the_monitor_sees_heading_learnt_in_turns_and_not_on_straight_legs() {
        let config = EstimatorConfig::default();
        let t = run(&RunSpec {
            scenario: clean_scenario("survey").expect("built-in"),
            seed: 3,
            config,
            start: start_from_truth(0.0, deg(3.0)),
            ramp: None,
            duration_s: 160.0,
            trace_interval_s: 0.5,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
        .expect("runs");
        // Longest stretches after 40 s with the truth straight (< 0.05 m/s²)
        // and turning (> 1.2 m/s²).
        let stretch = |pick: &dyn Fn(f64) -> bool| {
            let mut best: Option<(usize, usize)> = None;
            let mut start = None;
            for (i, s) in t.samples.iter().enumerate() {
                if s.t_s > 40.0 && pick(s.truth_horiz_accel_mps2) {
                    let a = *start.get_or_insert(i);
                    if best.is_none_or(|(b0, b1)| i - a > b1 - b0) {
                        best = Some((a, i));
                    }
                } else {
                    start = None;
                }
            }
            best.expect("found")
        };
        let (s0, s1) = stretch(&|a| a < 0.05);
        let (u0, u1) = stretch(&|a| a > 1.2);
        let w = config.observability_window_s;
        let per_s = |i: usize, j: usize| {
            gained(&t.samples[i], &t.samples[j], w) / (t.samples[j].t_s - t.samples[i].t_s)
        };
        let (straight, turn) = (per_s(s0, s1), per_s(u0, u1));
        println!(
            "heading information gained: straight {:.0}–{:.0} s {straight:.4}/s, turn {:.0}–{:.0} s {turn:.4}/s",
            t.samples[s0].t_s, t.samples[s1].t_s, t.samples[u0].t_s, t.samples[u1].t_s
        );
        assert!(t.samples[s1].t_s - t.samples[s0].t_s > 20.0);
        assert!(t.samples[u1].t_s - t.samples[u0].t_s > 8.0);
        assert!(turn > 0.02, "{turn}");
        assert!(straight < 0.1 * turn, "{straight} vs {turn}");
    }
}

#[cfg(test)]
mod astatism_tests {
    use super::*;

    /// Steady-state (200–400 s) mean heading error and RMS attitude error
    /// of `survey` seed `seed` under the suite's gyro-bias ramp, degrees.
    fn under_ramp(scheme: CorrectionScheme, seed: u64) -> (f64, f64) {
        let ramp = GyroRamp {
            constant_radps: Vector3::zeros(),
            rate_radps2: Vector3::new(1.0, -1.0, 2.0).map(deg) / 600.0,
        };
        let t = run(&RunSpec {
            scenario: clean_scenario("survey").expect("scenario"),
            seed,
            config: EstimatorConfig {
                correction: scheme,
                ..EstimatorConfig::default()
            },
            start: start_from_truth(0.0, deg(3.0)),
            ramp: Some(ramp),
            duration_s: 400.0,
            trace_interval_s: 1.0,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
        .expect("runs");
        let w: Vec<_> = t.samples.iter().filter(|s| s.t_s >= 200.0).collect();
        let heading = mean(
            &w.iter()
                .map(|s| s.att_err_rad.z.to_degrees())
                .collect::<Vec<_>>(),
        );
        let rms = mean(
            &w.iter()
                .map(|s| s.att_err_rad.norm_squared())
                .collect::<Vec<_>>(),
        )
        .sqrt()
        .to_degrees();
        (heading, rms)
    }

    /// GIVEN a gyro bias growing 2 °/s per 10 min about z (the `astatism`
    /// suite's ramp) WHEN closed loop corrects it THEN the heading lags by a
    /// steady offset of degrees (astatism of first order: a constant error
    /// for a ramp); WHEN two-loop's drift-rate integrator (the filter's
    /// bias-rate states fed back) corrects it THEN the offset is gone and the
    /// attitude error is a fraction of closed loop's.
    #[test]
    fn two_loop_leaves_no_steady_offset_under_a_gyro_bias_ramp() {
        for seed in [1, 2] {
            let (h_closed, rms_closed) = under_ramp(CorrectionScheme::ClosedLoop, seed);
            let (h_two, rms_two) = under_ramp(CorrectionScheme::TwoLoop, seed);
            println!(
                "seed {seed}: mean heading error closed {h_closed:.2}°, two-loop {h_two:.2}°; RMS attitude {rms_closed:.2}° / {rms_two:.2}°"
            );
            assert!(h_closed.abs() > 2.0, "{h_closed}");
            assert!(h_two.abs() < 0.2 * h_closed.abs(), "{h_two} vs {h_closed}");
            assert!(rms_two < 0.5 * rms_closed, "{rms_two} vs {rms_closed}");
        }
    }
}

#[cfg(test)]
mod consistency_figure_tests {
    use super::*;
    use crate::eval::run::TraceSample;
    use mavins_core::estimator::Observability;
    use nalgebra::Matrix3;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// A draw from N(0, k·C) for a diagonal C.
    fn draw(rng: &mut rand_chacha::ChaCha8Rng, k: f64, c: &Matrix3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let z: f64 = StandardNormal.sample(rng);
            z * (k * c[(i, i)]).sqrt()
        })
    }

    /// GIVEN 200 synthetic runs whose errors are drawn from k × the
    /// covariance the trace reports (k = 1 for the position, 0.25 for the
    /// attitude, 4 for the gyro bias, 1 for the accelerometer bias)
    /// WHEN the consistency figures are computed
    /// THEN every part's NEES per degree of freedom comes out as its k
    /// (within Monte Carlo error), the 10-s bins too, and the error and 1σ
    /// RMS by bin match the draws' scale.
    #[test]
    fn every_part_reads_the_factor_its_errors_were_drawn_with() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (from_s, to_s) = (180.5, 240.0);
        let pos_cov = Matrix3::from_diagonal(&Vector3::new(4.0, 4.0, 9.0));
        let att_cov = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 4e-4));
        let gb_cov = Matrix3::from_diagonal(&Vector3::repeat(1e-8));
        let ab_cov = Matrix3::from_diagonal(&Vector3::repeat(4e-6));
        let traces: Vec<RunTrace> = (0..200)
            .map(|_| {
                let samples = (0..120)
                    .map(|k| {
                        let t_s = from_s + 0.5 * k as f64;
                        TraceSample {
                            t_s,
                            pos_err_ned_m: draw(&mut rng, 1.0, &pos_cov),
                            att_err_rad: draw(&mut rng, 0.25, &att_cov),
                            heading_err_rad: 0.0,
                            pos_cov_m2: pos_cov,
                            att_cov_rad2: att_cov,
                            sigma_h_m: 2.0,
                            // Widened by 2 after the first half (κ = 4).
                            sigma_h_calibration_ratio: if k < 60 { 1.0 } else { 2.0 },
                            outage_factor: Some(if k < 60 { 1.0 } else { 4.0 }),
                            dead_reckoning: true,
                            imu_rate_low: false,
                            gyro_bias_step: false,
                            latencies_s: (0.0, 0.0),
                            latency_sigmas_s: (0.0, 0.0),
                            truth_horiz_accel_mps2: 0.0,
                            gyro_bias_sigma_radps: Vector3::repeat(1e-4),
                            gyro_bias_err_radps: draw(&mut rng, 4.0, &gb_cov),
                            gyro_bias_cov: gb_cov,
                            accel_bias_err_mps2: draw(&mut rng, 1.0, &ab_cov),
                            accel_bias_cov: ab_cov,
                            observability: Observability::default(),
                        }
                    })
                    .filter(|s| s.t_s <= to_s)
                    .collect();
                RunTrace {
                    samples,
                    ..Default::default()
                }
            })
            .collect();
        let f = consistency_figures(&traces, from_s, to_s);
        let p = &f["parts_mean_nees_per_dof"];
        let near = |name: &str, want: f64| {
            let got = p[name].as_f64().unwrap_or(f64::NAN);
            assert!(
                (got - want).abs() < 0.05 * want,
                "{name}: {got:.3}, drawn with {want}"
            );
        };
        near("pos_horizontal", 1.0);
        near("pos_vertical", 1.0);
        near("tilt", 0.25);
        near("heading", 0.25);
        near("gyro_bias_xy", 4.0);
        near("gyro_bias_z", 4.0);
        near("accel_bias_xy", 1.0);
        near("accel_bias_z", 1.0);
        // Whole-state NEES: 3 dof × k.
        let pos = f["pos_nees_avg"].as_f64().unwrap_or(f64::NAN);
        let att = f["att_nees_avg"].as_f64().unwrap_or(f64::NAN);
        assert!((pos - 3.0).abs() < 0.1, "position NEES {pos:.3}");
        assert!((att - 0.75).abs() < 0.05, "attitude NEES {att:.3}");
        let bins = |name: &str| -> Vec<f64> {
            p[name]
                .as_array()
                .map(|a| a.iter().filter_map(|v| v.as_f64()).collect())
                .unwrap_or_default()
        };
        let nees = bins("pos_horizontal_by_10_s");
        assert_eq!(nees.len(), 6);
        assert!(nees.iter().all(|v| (v - 1.0).abs() < 0.1), "{nees:?}");
        let err = bins("pos_horizontal_rms_err_m_by_10_s");
        let sig = bins("pos_horizontal_rms_sigma_m_by_10_s");
        assert!(sig.iter().all(|v| (v - 2.0).abs() < 1e-12), "{sig:?}");
        assert!(err.iter().all(|v| (v - 2.0).abs() < 0.1), "{err:?}");
        // The virtual outages' block: half the samples widened by 2, so
        // their NEES per dof is a quarter: (1 + ¼) / 2 overall.
        let c = calibrated_figures(&traces, from_s, to_s);
        let get = |name: &str| c[name].as_f64().unwrap_or(f64::NAN);
        let own = get("pos_horizontal_nees_per_dof_own");
        let cal = get("pos_horizontal_nees_per_dof_calibrated");
        assert!((own - 1.0).abs() < 0.05, "own {own:.3}");
        assert!((cal - 0.625).abs() < 0.04, "calibrated {cal:.3}");
        assert!((get("widened_fraction") - 0.5).abs() < 1e-9);
        assert_eq!(get("factor_max"), 4.0);
    }
}
