//! `maneuvers`: what testing maneuvers do for the weakly observable sensor
//! errors (issue 6). A consumer IMU with misalignments drawn with σ 2° and
//! scale factors with σ 1 % (both triads), the filter's priors set to the
//! same, flies either `fixedwing`'s testing maneuvers
//! ([`super::suites::maneuvering_fixedwing`]: S-turns, figure-eight, roll and
//! pitch doublets) or straight and level for the same time; then a 60 s GPS
//! outage. Reported side by side: misalignment and scale-factor errors at
//! the end of the sequence (before the outage) and the outage's horizontal
//! error. Target (issue 6): with maneuvers every misalignment within 0.2°
//! and every scale factor within 0.2 %.
//!
//! Four arms: `with_maneuvers`, the scenario's fixed sequence;
//! `calibration_flight`, the documented calibration flight of the
//! manoeuvre library (165 s, its own length rounded up to a whole second;
//! the outage follows it), and
//! `calibration_flight_multirotor`, the multirotor's (179 s, outage from 180 s; `survey`'s
//! vehicle and sensors; its outage is flown hovering);
//! `planned`, straight and level with the planner in the loop
//! ([`super::planned`]: every 5 s while nothing is flown it picks from the
//! manoeuvre library's catalogue inside the default envelope limits, and the
//! simulator flies it); `straight_and_level`. The planned arm also reports
//! the planner's predicted information gain against the achieved one per
//! manoeuvre, and for every arm when both GPS latency estimates came within
//! 5 ms of the truth to stay.

use mavins_core::estimator::EstimatorConfig;
use mavins_core::imu_error::TriadCalibration;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::{json, Value};

use super::planned::{PlannedManeuver, Planning};
use super::run::{run, run_planned, ImuDelivery, RunSpec, RunTrace};
use super::stats::{median, percentile};
use super::suites::{
    clean_scenario, horiz_err_at, maneuvering_fixedwing, start_from_truth, SuiteOptions,
    SuiteReport,
};
use crate::scenario::{Axes, Outage};
use crate::segment::Segment;
use crate::Scenario;

/// 1σ of the drawn misalignments, rad.
pub const MISALIGNMENT_SIGMA_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// 1σ of the drawn scale factors.
pub const SCALE_SIGMA: f64 = 0.01;
/// End of the calibration sequence (start of the outage), s.
pub const SEQUENCE_S: f64 = 180.0;
/// Outage length, s.
pub const OUTAGE_S: f64 = 60.0;
/// Targets: largest misalignment error, rad, and scale-factor error.
pub const TARGET_MISALIGNMENT_RAD: f64 = 0.2 * std::f64::consts::PI / 180.0;
/// Target scale-factor error.
pub const TARGET_SCALE: f64 = 0.002;
/// Latency target after the manoeuvres, s.
pub const TARGET_LATENCY_S: f64 = 0.005;
/// The planner's first decision, s (after a monitor window of flight).
pub const PLAN_FROM_S: f64 = 30.0;
/// No planned manoeuvre starts later than this before the outage, s.
pub const PLAN_MARGIN_S: f64 = 25.0;

/// The planner's settings for the planned arm.
fn planning() -> Planning {
    Planning {
        from_s: PLAN_FROM_S,
        until_s: SEQUENCE_S - PLAN_MARGIN_S,
        interval_s: 5.0,
        flag_ratio: 0.5,
        catalogue: mavins_core::maneuver::CatalogueParams::default(),
        limits: mavins_core::maneuver::EnvelopeLimits::default(),
        vehicle: mavins_core::maneuver::VehicleKind::Fixedwing,
        gps_rate_hz: 5.0,
    }
}

/// First time from which both latency estimates stay within
/// [`TARGET_LATENCY_S`] of the truth until the end of the trace, s (None:
/// not reached).
fn latency_settled_s(t: &RunTrace) -> Option<f64> {
    let (tp, tv) = t.true_latencies_s;
    let ok = |s: &super::run::TraceSample| {
        (s.latencies_s.0 - tp).abs() <= TARGET_LATENCY_S
            && (s.latencies_s.1 - tv).abs() <= TARGET_LATENCY_S
    };
    let last_bad = t.samples.iter().rposition(|s| !ok(s));
    match last_bad {
        None => t.samples.first().map(|s| s.t_s),
        Some(i) => t.samples.get(i + 1).map(|s| s.t_s),
    }
}

/// Latency figures of an arm: runs within 5 ms at the end of the sequence,
/// and the median time it took (runs that never settled count as the
/// sequence's length); and per latency (position, velocity) at the
/// sequence's end the runs within 5 ms, the median and largest |error| and
/// the median of the filter's own 1σ, ms — which of the two misses.
fn latency_figures(calib: &[RunTrace], seq_s: f64) -> Value {
    let settled: Vec<Option<f64>> = calib.iter().map(latency_settled_s).collect();
    let n = settled.iter().filter(|s| s.is_some()).count();
    let times: Vec<f64> = settled.iter().map(|s| s.unwrap_or(seq_s)).collect();
    // At the end of the sequence, per latency: |error| and the filter's 1σ, ms.
    let mut err_ms = (Vec::new(), Vec::new());
    let mut sigma_ms = (Vec::new(), Vec::new());
    for t in calib {
        if let Some(s) = t.samples.last() {
            err_ms
                .0
                .push((s.latencies_s.0 - t.true_latencies_s.0).abs() * 1e3);
            err_ms
                .1
                .push((s.latencies_s.1 - t.true_latencies_s.1).abs() * 1e3);
            sigma_ms.0.push(s.latency_sigmas_s.0 * 1e3);
            sigma_ms.1.push(s.latency_sigmas_s.1 * 1e3);
        }
    }
    let within = |v: &[f64]| v.iter().filter(|e| **e <= TARGET_LATENCY_S * 1e3).count();
    let summary = |e: &[f64], s: &[f64]| {
        json!({
            "runs_within_5ms": within(e),
            "median_err_ms": median(e),
            "max_err_ms": e.iter().cloned().fold(0.0, f64::max),
            "median_sigma_ms": median(s),
        })
    };
    json!({
        "runs_within_5ms_at_end": n,
        "median_time_to_5ms_s": median(&times),
        "position_at_end": summary(&err_ms.0, &sigma_ms.0),
        "velocity_at_end": summary(&err_ms.1, &sigma_ms.1),
    })
}

/// The planner's prediction against what the filter achieved: per run the
/// median of `|achieved / predicted − 1|` over its manoeuvres, then the
/// median over runs; what was flown.
fn planner_figures(plans: &[Vec<PlannedManeuver>]) -> Value {
    let mut per_run = Vec::new();
    let mut counts = std::collections::BTreeMap::<String, u64>::new();
    let mut n = Vec::new();
    for p in plans {
        let errs: Vec<f64> = p
            .iter()
            .filter(|m| m.achieved_gain_nats.is_finite() && m.predicted_gain_nats > 0.0)
            .map(|m| (m.achieved_gain_nats / m.predicted_gain_nats - 1.0).abs())
            .collect();
        if !errs.is_empty() {
            per_run.push(median(&errs));
        }
        n.push(p.len() as f64);
        for m in p {
            *counts.entry(m.name.clone()).or_default() += 1;
        }
    }
    json!({
        "maneuvers_per_run_median": median(&n),
        "flown": counts,
        "prediction_rel_err_median": median(&per_run),
        "prediction_rel_err_p95": percentile(&per_run, 95.0),
        "target_prediction_rel_err": 0.3,
        "first_run": plans.first().map(|p| p.iter().map(|m| format!("{:.0}-{:.0} s {} (predicted {:.2} nats, achieved {:.2})", m.start_s, m.end_s, m.name, m.predicted_gain_nats, m.achieved_gain_nats)).collect::<Vec<_>>()),
    })
}

/// The drawn sensor errors of run `seed` written into `sc`'s overrides.
fn with_drawn_errors(mut sc: Scenario, seed: u64) -> Scenario {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d61_6e65_7576);
    let mis = Normal::new(0.0, MISALIGNMENT_SIGMA_RAD).expect("σ > 0");
    let sf = Normal::new(0.0, SCALE_SIGMA).expect("σ > 0");
    for t in [&mut sc.imu.gyro, &mut sc.imu.accel] {
        let mut m = [[0.0; 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                if r != c {
                    *v = mis.sample(&mut rng);
                }
            }
        }
        t.misalignment = Some(m);
        t.scale_factor = Some(Axes::PerAxis([
            sf.sample(&mut rng),
            sf.sample(&mut rng),
            sf.sample(&mut rng),
        ]));
    }
    sc
}

/// `fixedwing` flying straight and level for `len_s` seconds.
fn straight_and_level(len_s: f64) -> Result<Scenario, String> {
    let mut sc = clean_scenario("fixedwing")?;
    sc.name = "fixedwing-straight".into();
    sc.segments = vec![Segment::Straight {
        duration_s: Some(len_s),
        distance_m: None,
    }];
    sc.segment_lines.clear();
    Ok(sc)
}

/// `fixedwing` (or `survey`'s multirotor) flying the documented calibration
/// flight (`mavins_core::maneuver::calibration_flight`), then straight on
/// (hovering) for the outage; and the flight's length rounded up to a whole
/// second, s: the outage starts there, so that its end falls on the trace's
/// grid like every other arm's and the error read at the first sample after
/// it is still dead-reckoned (off the grid, that sample can come after GPS
/// is fused again).
fn calibration_flight_scenario(
    vehicle: mavins_core::maneuver::VehicleKind,
) -> Result<(Scenario, f64), String> {
    use mavins_core::maneuver::{calibration_flight, VehicleKind};
    let base = if vehicle == VehicleKind::Fixedwing {
        "fixedwing"
    } else {
        "survey"
    };
    let mut sc = clean_scenario(base)?;
    sc.name = format!("{}-calibration", vehicle.name());
    sc.segments = calibration_flight(vehicle);
    let len = outage_start_after(sc.trajectory().map_err(|e| e.to_string())?.duration_s());
    sc.segments.push(if vehicle == VehicleKind::Fixedwing {
        Segment::Straight {
            duration_s: Some(OUTAGE_S + 2.0),
            distance_m: None,
        }
    } else {
        Segment::Hover {
            duration_s: OUTAGE_S + 2.0,
        }
    });
    sc.segment_lines.clear();
    Ok((sc, len))
}

/// Where an arm's outage starts after a flight of `flight_s` seconds: the
/// next whole second (a length a rounding error past a whole second counts
/// as that second). On the whole second the outage ends on the trace's
/// grid, and the error read at the first sample after its end is still
/// dead-reckoned; off it, that sample can come after GPS is fused again.
fn outage_start_after(flight_s: f64) -> f64 {
    (flight_s - 1e-6).ceil()
}

/// The maneuvering scenario, padded with straight flight to `len_s`.
fn with_maneuvers(len_s: f64) -> Result<Scenario, String> {
    let mut sc = maneuvering_fixedwing()?;
    let have = sc.trajectory().map_err(|e| e.to_string())?.duration_s();
    if have < len_s {
        sc.segments.push(Segment::Straight {
            duration_s: Some(len_s - have + 1.0),
            distance_m: None,
        });
    }
    Ok(sc)
}

/// Largest absolute misalignment error (rad) and scale-factor error over
/// both triads.
fn calibration_errors(t: &RunTrace) -> (f64, f64) {
    let pair = |e: &TriadCalibration, tr: &TriadCalibration| {
        let m = (e.misalignment - tr.misalignment).amax();
        let s = (e.scale_factor - tr.scale_factor).amax();
        (m, s)
    };
    let (gm, gs) = pair(&t.calibration.0, &t.true_calibration.0);
    let (am, as_) = pair(&t.calibration.1, &t.true_calibration.1);
    (gm.max(am), gs.max(as_))
}

/// Median over runs of the largest error of each group (gyro and
/// accelerometer misalignment in °, scale factors in %).
fn per_triad(calib: &[RunTrace]) -> Value {
    let pick = |f: &dyn Fn(&RunTrace) -> f64| -> f64 {
        let v: Vec<f64> = calib.iter().map(f).collect();
        median(&v)
    };
    json!({
        "gyro_misalignment_deg": pick(&|t| (t.calibration.0.misalignment - t.true_calibration.0.misalignment).amax().to_degrees()),
        "accel_misalignment_deg": pick(&|t| (t.calibration.1.misalignment - t.true_calibration.1.misalignment).amax().to_degrees()),
        "gyro_scale_pct": pick(&|t| (t.calibration.0.scale_factor - t.true_calibration.0.scale_factor).amax() * 100.0),
        "accel_scale_pct": pick(&|t| (t.calibration.1.scale_factor - t.true_calibration.1.scale_factor).amax() * 100.0),
        "prior_misalignment_deg": MISALIGNMENT_SIGMA_RAD.to_degrees(),
        "prior_scale_pct": SCALE_SIGMA * 100.0,
    })
}

/// Per scale-factor and misalignment state: the median over runs of the
/// absolute error and of the filter's own 1σ at the end, and whether that
/// 1σ fell below half the prior (learnt). A state whose 1σ stays at its
/// prior got no information from the flight: its error is the prior's
/// draw, whatever the filter does.
fn per_state(calib: &[RunTrace], config: &EstimatorConfig) -> Value {
    use mavins_core::estimator::corrector::MISALIGNMENT_INDEX;
    use mavins_core::estimator::layout::Block;
    use mavins_core::estimator::planning::state_name;
    let layout = config.layout();
    let med = |f: &dyn Fn(&RunTrace) -> f64| median(&calib.iter().map(f).collect::<Vec<_>>());
    let triad =
        |c: &(TriadCalibration, TriadCalibration), accel: bool| if accel { c.1 } else { c.0 };
    let mut out = serde_json::Map::new();
    for (accel, scale, mis) in [
        (false, Block::GyroScale, Block::GyroMisalignment),
        (true, Block::AccelScale, Block::AccelMisalignment),
    ] {
        let mut add = |i: usize, unit: f64, prior: f64, err: &dyn Fn(&RunTrace) -> f64| {
            let sigma = med(&|t| t.final_sigma.get(i).copied().unwrap_or(f64::NAN));
            out.insert(
                state_name(&layout, i),
                json!({"median_abs_err": med(err) * unit, "median_sigma": sigma * unit,
                       "prior_sigma": prior * unit, "learnt": sigma < 0.5 * prior}),
            );
        };
        if let Some(o) = layout.offset(scale) {
            for k in 0..3 {
                add(o + k, 100.0, SCALE_SIGMA, &|t| {
                    (triad(&t.calibration, accel).scale_factor[k]
                        - triad(&t.true_calibration, accel).scale_factor[k])
                        .abs()
                });
            }
        }
        if let Some(o) = layout.offset(mis) {
            for (k, (r, c)) in MISALIGNMENT_INDEX.iter().enumerate() {
                add(o + k, 1f64.to_degrees(), MISALIGNMENT_SIGMA_RAD, &|t| {
                    (triad(&t.calibration, accel).misalignment[(*r, *c)]
                        - triad(&t.true_calibration, accel).misalignment[(*r, *c)])
                        .abs()
                });
            }
        }
    }
    // Consistency of what the filter claims to have learnt: for a Gaussian
    // error the median |error| is 0.674 σ, so 1 means honest, 2 means the
    // filter's σ is half the error it has.
    let ratio = |mis: bool| -> f64 {
        let r: Vec<f64> = out
            .iter()
            .filter(|(k, v)| k.contains("Misalignment") == mis && v["learnt"] == true)
            .filter_map(|(_, v)| {
                Some(v["median_abs_err"].as_f64()? / (0.674 * v["median_sigma"].as_f64()?))
            })
            .collect();
        median(&r)
    };
    json!({"units": "scale factors in %, misalignments in degrees", "states": out,
           "error_over_sigma_learnt_misalignments": ratio(true),
           "error_over_sigma_learnt_scale_factors": ratio(false)})
}

fn figures(calib: &[RunTrace], outage: &[RunTrace], seq_s: f64) -> Value {
    let errs: Vec<(f64, f64)> = calib.iter().map(calibration_errors).collect();
    let mis: Vec<f64> = errs.iter().map(|e| e.0.to_degrees()).collect();
    let sc: Vec<f64> = errs.iter().map(|e| e.1 * 100.0).collect();
    let within = errs
        .iter()
        .filter(|(m, s)| *m <= TARGET_MISALIGNMENT_RAD && *s <= TARGET_SCALE)
        .count();
    let end = horiz_err_at(outage, seq_s + OUTAGE_S);
    json!({
        "runs": calib.len(),
        "sequence_s": seq_s,
        "runs_within_targets": within,
        "max_misalignment_err_deg": {"median": median(&mis), "p95": percentile(&mis, 95.0),
                                     "max": mis.iter().copied().fold(f64::NAN, f64::max)},
        "max_scale_err_pct": {"median": median(&sc), "p95": percentile(&sc, 95.0),
                              "max": sc.iter().copied().fold(f64::NAN, f64::max)},
        "outage_horiz_err_m": {"median": median(&end), "p95": percentile(&end, 95.0)},
        "median_of_largest_error": per_triad(calib),
    })
}

/// The suite.
pub fn maneuvers(
    opts: SuiteOptions,
    mut progress: impl FnMut(usize),
) -> Result<SuiteReport, String> {
    let mut config: EstimatorConfig = opts.config;
    config.initial.misalignment_rad = MISALIGNMENT_SIGMA_RAD;
    config.initial.accel_misalignment_rad = None;
    config.initial.scale = SCALE_SIGMA;
    config.initial.accel_scale = None;
    let baseline = config.as_baseline();
    use mavins_core::maneuver::VehicleKind;
    let (cal_sc, cal_s) = calibration_flight_scenario(VehicleKind::Fixedwing)?;
    let (mr_sc, mr_s) = calibration_flight_scenario(VehicleKind::Multirotor)?;
    let arms: [(&str, Scenario, f64); 5] = [
        (
            "with_maneuvers",
            with_maneuvers(SEQUENCE_S + OUTAGE_S)?,
            SEQUENCE_S,
        ),
        (
            "planned",
            straight_and_level(SEQUENCE_S + OUTAGE_S + 1.0)?,
            SEQUENCE_S,
        ),
        (
            "straight_and_level",
            straight_and_level(SEQUENCE_S + OUTAGE_S + 1.0)?,
            SEQUENCE_S,
        ),
        ("calibration_flight", cal_sc, cal_s),
        ("calibration_flight_multirotor", mr_sc, mr_s),
    ];
    let mut out = serde_json::Map::new();
    let mut base = Value::Null;
    let mut pass = false;
    for (name, sc, seq_s) in &arms {
        let seq_s = *seq_s;
        let mut calib = Vec::new();
        let mut outage = Vec::new();
        let mut base_outage = Vec::new();
        let mut plans = Vec::new();
        for i in 0..opts.runs {
            progress(i);
            let seed = opts.seed + i as u64;
            let drawn = with_drawn_errors(sc.clone(), seed);
            let spec = |duration_s: f64, cfg: EstimatorConfig, with_outage: bool| {
                let mut scenario = drawn.clone();
                if with_outage {
                    scenario.gps.outages.push(Outage {
                        start_s: seq_s,
                        duration_s: OUTAGE_S,
                    });
                }
                RunSpec {
                    scenario,
                    seed,
                    config: cfg,
                    start: start_from_truth(0.0, 3f64.to_radians()),
                    ramp: None,
                    duration_s,
                    trace_interval_s: 0.5,
                    outage_calibration: None,
                    imu_delivery: ImuDelivery::AS_SIMULATED,
                }
            };
            if *name == "planned" {
                let (c, p) = run_planned(&spec(SEQUENCE_S, config, false), planning())?;
                let (o, _) =
                    run_planned(&spec(SEQUENCE_S + OUTAGE_S + 0.5, config, true), planning())?;
                calib.push(c);
                outage.push(o);
                plans.push(p);
            } else {
                calib.push(run(&spec(seq_s, config, false))?);
                outage.push(run(&spec(seq_s + OUTAGE_S + 0.5, config, true))?);
            }
            if *name == "with_maneuvers" {
                base_outage.push(run(&spec(SEQUENCE_S + OUTAGE_S + 0.5, baseline, true))?);
            }
        }
        let mut f = figures(&calib, &outage, seq_s);
        f["per_state"] = per_state(&calib, &config);
        f["latency"] = latency_figures(&calib, seq_s);
        if *name == "planned" {
            f["planner"] = planner_figures(&plans);
        }
        if *name == "planned" {
            // Issue 6: calibration targets after the planned manoeuvres,
            // the prediction within 30 %, both latencies within 5 ms.
            pass = f["runs_within_targets"].as_u64() == Some(opts.runs as u64)
                && f["planner"]["prediction_rel_err_median"]
                    .as_f64()
                    .is_some_and(|e| e <= 0.3)
                && f["latency"]["runs_within_5ms_at_end"].as_u64() == Some(opts.runs as u64);
        }
        if *name == "with_maneuvers" {
            let end = horiz_err_at(&base_outage, SEQUENCE_S + OUTAGE_S);
            base = json!({"runs": end.len(), "note": "15-state EKF (no scale or misalignment states), with the maneuvers",
                          "outage_horiz_err_m": {"median": median(&end), "p95": percentile(&end, 95.0)}});
        }
        out.insert((*name).into(), f);
    }
    out.insert(
        "targets".into(),
        json!({"max_misalignment_err_deg": TARGET_MISALIGNMENT_RAD.to_degrees(),
               "max_scale_err_pct": TARGET_SCALE * 100.0}),
    );
    Ok(SuiteReport {
        suite: "maneuvers".into(),
        pass,
        nonlinear: Value::Object(out),
        baseline: base,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::run::Start;

    /// The drawn errors reach the simulated IMU, and the maneuvers teach
    /// the gyro scale factors that straight and level flight leaves at its
    /// prior (two seeds; the full figures are `mavins-sim eval maneuvers`).
    #[test]
    fn maneuvers_teach_the_gyro_scale_and_straight_flight_does_not() {
        let opts = SuiteOptions {
            runs: 2,
            seed: 1,
            config: EstimatorConfig::default(),
        };
        let r = maneuvers(opts, |_| {}).expect("runs");
        let g = |arm: &str| {
            r.nonlinear[arm]["median_of_largest_error"]["gyro_scale_pct"]
                .as_f64()
                .expect("figure")
        };
        let (m, s) = (g("with_maneuvers"), g("straight_and_level"));
        println!("largest gyro scale error: maneuvers {m:.2} %, straight {s:.2} %");
        assert!(m < 0.5 * s, "{m} vs {s}");
        assert!(s > 0.5, "straight flight should leave the 1 % prior: {s}");
        // The planner flies the catalogue's figure-eight inside the default
        // limits (as many as there are runs; the JSON counts them over all
        // runs) (its loops banked 29°, its deviation measured from the
        // mission line): the one candidate that reverses the velocity,
        // which is what teaches the position latency.
        let flown = &r.nonlinear["planned"]["planner"]["flown"];
        let eights = flown
            .as_object()
            .expect("counts")
            .iter()
            .filter(|(name, _)| name.starts_with("figure eight"))
            .filter_map(|(_, n)| n.as_u64())
            .sum::<u64>();
        assert!(eights >= 2, "fewer figure-eights than runs: {flown}");
        // Per latency at the sequence's end: straight and level flight
        // teaches neither (its errors stay near the 20 / 100 ms prior
        // offsets), the fixed-wing calibration flight's eights both.
        for part in ["position_at_end", "velocity_at_end"] {
            let err = |arm: &str| {
                r.nonlinear[arm]["latency"][part]["median_err_ms"]
                    .as_f64()
                    .expect("figure")
            };
            let (cal, straight) = (err("calibration_flight"), err("straight_and_level"));
            assert!(cal < 0.25 * straight, "{part}: {cal} vs {straight} ms");
        }
        // The per-state report against the physics: a multirotor's thrust is
        // along body z, so its accelerometer x never sees a specific force
        // worth a scale factor (not learnt), while the fixed-wing's full
        // circles teach the gyro z scale.
        let learnt = |arm: &str, state: &str| {
            r.nonlinear[arm]["per_state"]["states"][state]["learnt"]
                .as_bool()
                .expect("reported")
        };
        assert!(!learnt("calibration_flight_multirotor", "AccelScale x"));
        assert!(learnt("calibration_flight", "GyroScale z"));
        assert!(!learnt("straight_and_level", "GyroScale z"));
        // In straight and level flight f_z is constant, so the
        // accelerometer's m02 (f_z read on x) and its x bias are one
        // body-fixed offset: neither can be learnt apart. (The GPS
        // back-mapping once carried the bias alone, and the filter
        // "learnt" m02 to 0.3° here.)
        assert!(!learnt("straight_and_level", "AccelMisalignment m02"));
        assert!(!learnt("straight_and_level", "AccelMisalignment m12"));
        // The drawn misalignment is what the simulator applies.
        let sc = with_drawn_errors(straight_and_level(10.0).expect("builds"), 7);
        let t = run(&RunSpec {
            scenario: sc.clone(),
            seed: 7,
            config: EstimatorConfig::default(),
            start: Start::Own,
            ramp: None,
            duration_s: 2.0,
            trace_interval_s: 1.0,
            outage_calibration: None,
            imu_delivery: ImuDelivery::AS_SIMULATED,
        })
        .expect("runs");
        let drawn = sc.imu.gyro.misalignment.expect("set");
        assert!((t.true_calibration.0.misalignment[(0, 1)] - drawn[0][1]).abs() < 1e-15);
        assert!(drawn[0][1].abs() > 0.0);
    }

    /// The outage-end error is read while still dead-reckoned when the
    /// outage starts where [`outage_start_after`] puts it, whatever the
    /// flight's length; the raw length 170.2 s (the calibration flight
    /// banked 35°) reads it after GPS is back. Both calibration flights use
    /// it.
    #[test]
    fn the_outage_end_error_is_read_before_gps_returns() {
        use mavins_core::maneuver::{calibration_flight, VehicleKind};
        let read_at_end = |outage_start_s: f64| {
            let mut sc = straight_and_level(outage_start_s + OUTAGE_S + 2.0).expect("builds");
            sc.gps.outages.push(Outage {
                start_s: outage_start_s,
                duration_s: OUTAGE_S,
            });
            let t = run(&RunSpec {
                scenario: sc,
                seed: 1,
                config: EstimatorConfig::default(),
                start: start_from_truth(0.0, 3f64.to_radians()),
                ramp: None,
                duration_s: outage_start_s + OUTAGE_S + 0.5,
                trace_interval_s: 0.5,
                outage_calibration: None,
                imu_delivery: ImuDelivery::AS_SIMULATED,
            })
            .expect("runs");
            let end = outage_start_s + OUTAGE_S;
            let s = t
                .samples
                .iter()
                .find(|s| s.t_s >= end)
                .expect("a sample at the end");
            (s.dead_reckoning, s.pos_err_ned_m.xy().norm())
        };
        for flight_s in [170.2, 175.93, 171.0] {
            let (dr, err) = read_at_end(outage_start_after(flight_s));
            assert!(dr && err > 5.0, "{flight_s} s: {dr} {err} m");
        }
        let (dr, err) = read_at_end(170.2);
        assert!(!dr && err < 5.0, "off the grid: {dr} {err} m");
        assert_eq!(outage_start_after(171.000_000_000_000_03), 171.0);
        for vehicle in [VehicleKind::Fixedwing, VehicleKind::Multirotor] {
            let (sc, seq_s) = calibration_flight_scenario(vehicle).expect("builds");
            let mut only = sc.clone();
            only.segments = calibration_flight(vehicle);
            let flown = only.trajectory().expect("flies").duration_s();
            assert_eq!(seq_s, outage_start_after(flown), "{vehicle:?}");
        }
    }
}
