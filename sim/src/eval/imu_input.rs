//! `imu-input`: the estimator on IMU data as autopilots deliver it over
//! MAVLink — a lower stream rate, irregular intervals, stamps off by up to
//! half a millisecond (SCALED_IMU's `time_boot_ms` of the send time),
//! ArduPilot's low-pass filter, its harmonic notches on the gyro and its
//! integer counts truncated toward zero, and PX4's interval mean (each told
//! and not), bridged gaps — against the same
//! flights at the simulated 200 Hz, and whether it says when the input is
//! too poor (a 25 Hz stream, below `min_imu_rate_hz`). Reported beside
//! them, not judged: a 0.3 °/s step of the gyro bias on every axis at 100
//! s (PX4 switching IMUs, or EKF2 resetting the bias it subtracts).
//!
//! The flight: the `latency` suite's (fixed-wing figure-eights at a 38°
//! bank from 30 s, GPS 120 / 200 ms late), judged at 150 s, then a 30 s GPS
//! outage. Per run: both latency errors at 150 s, the attitude and heading
//! RMS over 60–150 s, the horizontal error at the outage's end and its
//! NEES per degree of freedom, the share of solutions flagged
//! `imu_rate_low`, the IMU gaps counted and the filter restarts.
//!
//! Passes when every input the estimator is built for (all but the 25 Hz
//! stream, the upstream processing nobody told it of, the counts read as
//! counts and the bias step)
//! keeps both latencies within 10 ms in every run and its median outage error and attitude RMS within 1.5×
//! the 200 Hz reference; when the bridged 0.5 s gaps (two fall inside the
//! outage, in roll reversals of the 38° eights: what the vehicle did then is
//! lost, whatever the estimator) keep the latencies and keep the filter
//! from a silent wrong answer at the outage's end: median NEES per degree
//! of freedom ≤ 3 (a consistent filter's median is ln 2 ≈ 0.69: this bar
//! allows σ about 2× too small, against 280× before the bridge widened the
//! covariance); and when the 25 Hz stream is flagged in at least 99 % of
//! its solutions. A NEES that is not finite fails.

use mavins_core::estimator::EstimatorConfig;
use mavins_core::notch::{HarmonicNotch, ARDUPILOT_GYRO_BACKEND_HZ};
use mavins_link::decode::CountRounding;
use serde_json::{json, Value};

use super::run::{run, ImuDelivery, RunSpec, RunTrace};
use super::stats::median;
use super::suites::{
    latency_fixedwing, maneuvering_start_s, start_from_truth, SuiteOptions, SuiteReport,
    LATENCY_JUDGED_AFTER_MANEUVERING_S,
};
use crate::autopilot::{Flavour, ImuLowPass};
use crate::scenario::Outage;

/// The outage after the judgement, s.
const OUTAGE_S: f64 = 30.0;
/// Start of the attitude RMS window, s.
const ATTITUDE_FROM_S: f64 = 60.0;

/// The notch of the per-motor variants: ArduPilot's `INS_HNTCH_FREQ` 50,
/// `BW` 25, `ATT` 40, `HMNCS` 3, `OPTS` 2 (multi-source), `MODE` 3 (ESC
/// telemetry), four motors.
fn per_motor_notch() -> HarmonicNotch {
    HarmonicNotch::from_ardupilot_params(50.0, 25.0, 40.0, 3, 2, 3, 4)
}

/// One way of delivering the samples.
struct Variant {
    name: &'static str,
    delivery: ImuDelivery,
    /// The estimator is told of what the autopilot did (its filter, its
    /// interval mean).
    told: bool,
    /// Built for it (judged against the reference).
    supported: bool,
    /// Judged on honesty, not accuracy (information is lost).
    lossy: bool,
    /// The estimator is told of the gyro notch too (`told` covers the
    /// low-pass and the interval mean).
    notch_told: bool,
}

fn variants(lowpass: ImuLowPass) -> Vec<Variant> {
    let d = ImuDelivery::AS_SIMULATED;
    let v = |name, delivery, told, supported| Variant {
        name,
        delivery,
        told,
        supported,
        lossy: false,
        notch_told: false,
    };
    // 0.5 s every 15 s, the first `phase_s` in; judged on honesty.
    let gaps = |name, phase_s| Variant {
        lossy: true,
        ..v(
            name,
            ImuDelivery {
                gap_s: 0.5,
                gap_every_s: 15.0,
                gap_phase_s: phase_s,
                ..d
            },
            false,
            true,
        )
    };
    vec![
        v("reference_200_hz", d, false, true),
        v(
            "stream_50_hz",
            ImuDelivery { decimate: 4, ..d },
            false,
            true,
        ),
        v(
            "irregular_200_hz_20_percent_dropped",
            ImuDelivery {
                drop_fraction: 0.2,
                ..d
            },
            false,
            true,
        ),
        v(
            "stamps_jittered_0.5_ms",
            ImuDelivery {
                stamp_jitter_us: 500.0,
                ..d
            },
            false,
            true,
        ),
        // The first gap 2–13 s in, drawn per seed (phase 0): clear of the
        // judgement at 150 s and the outage's end at 180 s, and at a
        // different phase of the eights each run.
        gaps("gaps_0.5_s_every_15_s", 0.0),
        // From 15 s on the eights' grid: two of them, at 150 and 165 s,
        // fall in roll reversals inside the outage — the worst case.
        gaps("gaps_0.5_s_in_roll_reversals", 15.0),
        v(
            "ardupilot_filter_told",
            ImuDelivery {
                lowpass: Some(lowpass),
                ..d
            },
            true,
            true,
        ),
        v(
            "ardupilot_filter_not_told",
            ImuDelivery {
                lowpass: Some(lowpass),
                ..d
            },
            false,
            false,
        ),
        // A QuadPlane's four lift motors, each notched at its ESC
        // telemetry's frequency (base 50 Hz, 25 Hz wide, 40 dB, harmonics
        // 1 and 2: 8 biquads, 10.8 ms on the gyro alone), after the
        // default low-pass; not told: told of the low-pass only.
        Variant {
            notch_told: true,
            ..v(
                "ardupilot_per_motor_notches_told",
                ImuDelivery {
                    lowpass: Some(lowpass),
                    gyro_notch: Some(per_motor_notch()),
                    ..d
                },
                true,
                true,
            )
        },
        v(
            "ardupilot_per_motor_notches_not_told",
            ImuDelivery {
                lowpass: Some(lowpass),
                gyro_notch: Some(per_motor_notch()),
                ..d
            },
            true,
            false,
        ),
        // What ArduPilot sends: its filtered values as integer counts,
        // truncated toward zero (0.5 mrad/s toward zero on average), read
        // as the middle of their interval, and as the counts themselves.
        v(
            "ardupilot_filter_and_counts_read_as_truncated",
            ImuDelivery {
                lowpass: Some(lowpass),
                counts: Some(CountRounding::TowardZero),
                ..d
            },
            true,
            true,
        ),
        v(
            "ardupilot_filter_and_counts_read_as_counts",
            ImuDelivery {
                lowpass: Some(lowpass),
                counts: Some(CountRounding::Nearest),
                ..d
            },
            true,
            false,
        ),
        v(
            "px4_interval_mean_told",
            ImuDelivery {
                interval_mean: true,
                ..d
            },
            true,
            true,
        ),
        v(
            "px4_interval_mean_not_told",
            ImuDelivery {
                interval_mean: true,
                ..d
            },
            false,
            false,
        ),
        // A fault, reported: PX4 switching to another IMU, or EKF2
        // resetting the bias it subtracts from HIGHRES_IMU, steps the bias
        // the estimator sees; nothing detects it (yet).
        v(
            "gyro_bias_step_0.3_deg_s_at_100_s",
            ImuDelivery {
                bias_step_at_s: 100.0,
                gyro_bias_step_radps: [0.3f64.to_radians(); 3],
                ..d
            },
            false,
            false,
        ),
        v(
            "too_poor_25_hz",
            ImuDelivery { decimate: 8, ..d },
            false,
            false,
        ),
    ]
}

/// One run's figures.
#[derive(Debug, Clone, Copy)]
struct Figures {
    pos_latency_err_ms: f64,
    vel_latency_err_ms: f64,
    att_rms_deg: f64,
    heading_rms_deg: f64,
    outage_horiz_m: f64,
    outage_nees_per_dof: f64,
    rate_low_fraction: f64,
    imu_gaps: u64,
    filter_resets: u64,
    gyro_bias_steps: u64,
    /// When the first gyro-bias step was flagged, s (NaN: never).
    first_bias_step_s: f64,
}

fn figures(tr: &RunTrace, judged_s: f64) -> Result<Figures, String> {
    let at = |t_s: f64| {
        tr.samples
            .iter()
            .find(|s| s.t_s >= t_s)
            .ok_or_else(|| format!("run ended before {t_s:.0} s"))
    };
    let judged = at(judged_s)?;
    // The outage's end: the last solution before GPS is back (the trace's
    // times follow the solutions', which a re-stamp or a gap moves).
    let end_s = judged_s + OUTAGE_S;
    let end = tr
        .samples
        .iter()
        .rev()
        .find(|s| s.t_s <= end_s)
        .filter(|s| s.t_s > end_s - 1.0 && s.dead_reckoning)
        .ok_or_else(|| format!("no dead-reckoned solution in the second before {end_s:.0} s"))?;
    let window: Vec<_> = tr
        .samples
        .iter()
        .filter(|s| s.t_s >= ATTITUDE_FROM_S && s.t_s < judged_s)
        .collect();
    let rms = |f: &dyn Fn(&super::run::TraceSample) -> f64| {
        (window.iter().map(|s| f(s).powi(2)).sum::<f64>() / window.len().max(1) as f64).sqrt()
    };
    let e = end.pos_err_ned_m.xy();
    let p = end.pos_cov_m2.fixed_view::<2, 2>(0, 0).into_owned();
    let nees = p
        .try_inverse()
        .map_or(f64::NAN, |pi| (e.transpose() * pi * e)[(0, 0)] / 2.0);
    let flagged = tr.samples.iter().filter(|s| s.imu_rate_low).count();
    Ok(Figures {
        pos_latency_err_ms: (judged.latencies_s.0 - tr.true_latencies_s.0) * 1e3,
        vel_latency_err_ms: (judged.latencies_s.1 - tr.true_latencies_s.1) * 1e3,
        att_rms_deg: rms(&|s| s.att_err_rad.norm()).to_degrees(),
        heading_rms_deg: rms(&|s| s.heading_err_rad).to_degrees(),
        outage_horiz_m: e.norm(),
        outage_nees_per_dof: nees,
        rate_low_fraction: flagged as f64 / tr.samples.len().max(1) as f64,
        imu_gaps: tr.counters.imu_gaps,
        filter_resets: tr.counters.filter_resets,
        gyro_bias_steps: tr.counters.gyro_bias_steps,
        first_bias_step_s: tr
            .samples
            .iter()
            .find(|s| s.gyro_bias_step)
            .map_or(f64::NAN, |s| s.t_s),
    })
}

fn summary(f: &[Figures], latencies: bool) -> Value {
    let col = |g: fn(&Figures) -> f64| f.iter().map(g).collect::<Vec<_>>();
    let max_abs = |v: Vec<f64>| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut out = json!({
        "runs": f.len(),
        "att_rms_deg_median": median(&col(|x| x.att_rms_deg)),
        "heading_rms_deg_median": median(&col(|x| x.heading_rms_deg)),
        "outage_horiz_m_median": median(&col(|x| x.outage_horiz_m)),
        "outage_nees_per_dof_median": median(&col(|x| x.outage_nees_per_dof)),
        "rate_low_fraction_median": median(&col(|x| x.rate_low_fraction)),
        "imu_gaps_median": median(&col(|x| x.imu_gaps as f64)),
        "filter_resets_max": f.iter().map(|x| x.filter_resets).max().unwrap_or(0),
    });
    out["outage_horiz_m_per_run"] = json!(col(|x| x.outage_horiz_m));
    out["gyro_bias_steps_per_run"] = json!(f.iter().map(|x| x.gyro_bias_steps).collect::<Vec<_>>());
    out["runs_flagging_a_gyro_bias_step"] =
        json!(f.iter().filter(|x| x.gyro_bias_steps > 0).count());
    let firsts: Vec<f64> = f
        .iter()
        .map(|x| x.first_bias_step_s)
        .filter(|t| t.is_finite())
        .collect();
    if !firsts.is_empty() {
        out["first_gyro_bias_step_s_median"] = json!(median(&firsts));
    }
    if latencies {
        out["runs_latencies_within_10_ms"] = json!(f
            .iter()
            .filter(|x| x.pos_latency_err_ms.abs() <= 10.0 && x.vel_latency_err_ms.abs() <= 10.0)
            .count());
        out["pos_latency_err_ms_mean"] =
            json!(col(|x| x.pos_latency_err_ms).iter().sum::<f64>() / f.len().max(1) as f64);
        out["vel_latency_err_ms_mean"] =
            json!(col(|x| x.vel_latency_err_ms).iter().sum::<f64>() / f.len().max(1) as f64);
        out["pos_latency_abs_err_ms_max"] = json!(max_abs(col(|x| x.pos_latency_err_ms)));
        out["vel_latency_abs_err_ms_max"] = json!(max_abs(col(|x| x.vel_latency_err_ms)));
    }
    out
}

/// `imu-input`; see the [module documentation](self).
pub fn imu_input(
    opts: SuiteOptions,
    mut progress: impl FnMut(usize),
) -> Result<SuiteReport, String> {
    let mut sc = latency_fixedwing()?;
    sc.gps.latency_pos_s = 0.120;
    sc.gps.latency_vel_s = 0.200;
    let judged_s = maneuvering_start_s(&sc)? + LATENCY_JUDGED_AFTER_MANEUVERING_S;
    sc.gps.outages.push(Outage {
        start_s: judged_s,
        duration_s: OUTAGE_S,
    });
    let lowpass = ImuLowPass::stack_default(Flavour::ArduPilot, sc.vehicle);
    let vars = variants(lowpass);
    let mut nl: Vec<Vec<Figures>> = vec![Vec::new(); vars.len()];
    let mut bl: Vec<Vec<Figures>> = vec![Vec::new(); vars.len()];
    for i in 0..opts.runs {
        progress(i);
        let seed = opts.seed + i as u64;
        for (k, v) in vars.iter().enumerate() {
            for (nonlinear, sink) in [(true, &mut nl[k]), (false, &mut bl[k])] {
                let mut config: EstimatorConfig = if nonlinear {
                    opts.config
                } else {
                    opts.config.as_baseline()
                };
                if v.told && v.delivery.lowpass.is_some() {
                    config.imu.gyro_lowpass_hz = lowpass.gyro_hz;
                    config.imu.accel_lowpass_hz = lowpass.accel_hz;
                }
                if let (Some(n), true) = (v.delivery.gyro_notch, v.notch_told) {
                    config.imu.gyro_notch_delay_s = n.delay_s(ARDUPILOT_GYRO_BACKEND_HZ);
                }
                if v.told && v.delivery.interval_mean {
                    config.imu.integration_interval_s = 1.0 / f64::from(sc.imu.rate_hz);
                }
                let mut delivery = v.delivery;
                if delivery.gap_s > 0.0 {
                    let mut rng: rand_chacha::ChaCha8Rng =
                        rand::SeedableRng::seed_from_u64(seed ^ 0x6a95);
                    if delivery.gap_phase_s == 0.0 {
                        delivery.gap_phase_s = 2.0 + 11.0 * rand::Rng::random::<f64>(&mut rng);
                    }
                }
                let tr = run(&RunSpec {
                    scenario: sc.clone(),
                    seed,
                    config,
                    start: start_from_truth(0.0, 3f64.to_radians()),
                    ramp: None,
                    duration_s: judged_s + OUTAGE_S + 2.0,
                    trace_interval_s: 0.5,
                    outage_calibration: None,
                    imu_delivery: delivery,
                })?;
                sink.push(figures(&tr, judged_s)?);
            }
        }
    }
    let reference = &nl[0];
    let ref_outage = median(
        &reference
            .iter()
            .map(|f| f.outage_horiz_m)
            .collect::<Vec<_>>(),
    );
    let ref_att = median(&reference.iter().map(|f| f.att_rms_deg).collect::<Vec<_>>());
    let mut pass = true;
    let mut n = json!({});
    let mut b = json!({});
    for (k, v) in vars.iter().enumerate() {
        let mut s = summary(&nl[k], true);
        let outage = median(&nl[k].iter().map(|f| f.outage_horiz_m).collect::<Vec<_>>());
        let att = median(&nl[k].iter().map(|f| f.att_rms_deg).collect::<Vec<_>>());
        s["outage_vs_reference"] = json!(outage / ref_outage);
        s["att_rms_vs_reference"] = json!(att / ref_att);
        s["judged"] = json!(v.supported);
        if v.supported {
            let latencies_ok = nl[k]
                .iter()
                .all(|f| f.pos_latency_err_ms.abs() <= 10.0 && f.vel_latency_err_ms.abs() <= 10.0);
            let nees = median(
                &nl[k]
                    .iter()
                    .map(|f| f.outage_nees_per_dof)
                    .collect::<Vec<_>>(),
            );
            let finite = nl[k].iter().all(|f| f.outage_nees_per_dof.is_finite());
            let ok = latencies_ok
                && finite
                && if v.lossy {
                    nees <= 3.0
                } else {
                    outage <= 1.5 * ref_outage && att <= 1.5 * ref_att
                };
            s["pass"] = json!(ok);
            pass &= ok;
        } else if v.delivery.decimate > 1 {
            let flagged = nl[k].iter().all(|f| f.rate_low_fraction >= 0.99);
            s["flagged_as_too_poor"] = json!(flagged);
            pass &= flagged;
        }
        n[v.name] = s;
        b[v.name] = summary(&bl[k], false);
    }
    n["imu_lowpass_hz"] = json!([lowpass.gyro_hz, lowpass.accel_hz]);
    n["per_motor_notch_delay_ms"] =
        json!(per_motor_notch().delay_s(ARDUPILOT_GYRO_BACKEND_HZ) * 1e3);
    n["judged_at_s"] = json!(judged_s);
    n["outage_s"] = json!(OUTAGE_S);
    Ok(SuiteReport {
        suite: "imu-input".into(),
        pass,
        nonlinear: n,
        baseline: b,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_core::estimator::EstimatorConfig;

    /// One seed of the suite: the 25 Hz stream is flagged and nothing else
    /// is; the gaps are counted; the filter nobody told of ArduPilot's
    /// filter finds both latencies ≈ 11 ms short, and told it does not.
    #[test]
    fn one_seed_flags_the_poor_stream_counts_the_gaps_and_shows_the_untold_filter() {
        let r = imu_input(
            SuiteOptions {
                runs: 1,
                seed: 3,
                config: EstimatorConfig::default(),
            },
            |_| {},
        )
        .expect("runs");
        let n = &r.nonlinear;
        let f = |k: &str, field: &str| n[k][field].as_f64().unwrap_or(f64::NAN);
        for k in ["reference_200_hz", "stream_50_hz", "gaps_0.5_s_every_15_s"] {
            assert_eq!(f(k, "rate_low_fraction_median"), 0.0, "{k}");
        }
        assert!(f("too_poor_25_hz", "rate_low_fraction_median") >= 0.99);
        // One every 15 s from 2–13 s in: twelve in the 182 s.
        assert_eq!(f("gaps_0.5_s_every_15_s", "imu_gaps_median"), 12.0);
        // The bridge widened the covariance: no silent wrong answer (the
        // outage's NEES per dof was 77 000 without).
        let nees = f("gaps_0.5_s_every_15_s", "outage_nees_per_dof_median");
        println!("gaps: outage NEES per dof {nees:.2}");
        assert!(nees < 10.0, "{nees}");
        assert_eq!(f("reference_200_hz", "imu_gaps_median"), 0.0);
        let untold = f("ardupilot_filter_not_told", "pos_latency_err_ms_mean")
            + f("ardupilot_filter_not_told", "vel_latency_err_ms_mean");
        let told = f("ardupilot_filter_told", "pos_latency_err_ms_mean")
            + f("ardupilot_filter_told", "vel_latency_err_ms_mean");
        println!("latency errors summed: untold {untold:.2} ms, told {told:.2} ms");
        assert!((untold / 2.0 + 10.9).abs() < 4.0, "{untold}");
        assert!((told / 2.0).abs() < 4.0, "{told}");
        // PX4's HIGHRES_IMU, the mean over one 5 ms sample interval: not
        // told, both latencies come out half of it short, told they do
        // not. Same seed, same noise: the difference is the 2.5 ms alone.
        let mean =
            |k: &str| (f(k, "pos_latency_err_ms_mean") + f(k, "vel_latency_err_ms_mean")) / 2.0;
        let px4_untold = mean("px4_interval_mean_not_told");
        let px4_told = mean("px4_interval_mean_told");
        let reference = mean("reference_200_hz");
        println!(
            "PX4 interval mean: untold {px4_untold:.2} ms, told {px4_told:.2} ms, reference {reference:.2} ms"
        );
        assert!((px4_told - px4_untold - 2.5).abs() < 0.3);
        assert!((px4_told - reference).abs() < 0.5);
        // A QuadPlane's per-motor notches delay the gyro alone by 10.8 ms:
        // told only of the low-pass, the latencies come out several
        // milliseconds short and the attitude worse; told of the notches
        // too, both are the reference's.
        let notch_untold = mean("ardupilot_per_motor_notches_not_told");
        let notch_told = mean("ardupilot_per_motor_notches_told");
        let att = |k: &str| f(k, "att_rms_deg_median");
        println!(
            "per-motor notches: untold {notch_untold:.2} ms, told {notch_told:.2} ms; attitude RMS {:.3}° / {:.3}° (reference {:.3}°)",
            att("ardupilot_per_motor_notches_not_told"),
            att("ardupilot_per_motor_notches_told"),
            att("reference_200_hz")
        );
        assert!(notch_untold < reference - 5.0, "{notch_untold}");
        assert!((notch_told - reference).abs() < 0.7, "{notch_told}");
        assert!(att("ardupilot_per_motor_notches_not_told") > 1.1 * att("reference_200_hz"));
        assert!(att("ardupilot_per_motor_notches_told") < 1.03 * att("reference_200_hz"));
        // ArduPilot's integer counts, truncated toward zero: read as the
        // counts, the attitude and the outage are worse than with the
        // filtered floats; read as truncated, they are the floats'.
        let out = |k: &str| f(k, "outage_horiz_m_median");
        let (floats, truncated, counts) = (
            "ardupilot_filter_told",
            "ardupilot_filter_and_counts_read_as_truncated",
            "ardupilot_filter_and_counts_read_as_counts",
        );
        println!(
            "counts: attitude RMS {:.3}° as counts, {:.3}° as truncated, {:.3}° floats; outage {:.2} / {:.2} / {:.2} m",
            att(counts),
            att(truncated),
            att(floats),
            out(counts),
            out(truncated),
            out(floats)
        );
        assert!(att(counts) > 1.1 * att(floats), "{}", att(counts));
        assert!((att(truncated) / att(floats) - 1.0).abs() < 0.05);
        assert!(out(truncated) < 0.8 * out(counts));
        // The bias step is injected (the attitude suffers) and reported,
        // not judged.
        let step = "gyro_bias_step_0.3_deg_s_at_100_s";
        println!(
            "bias step: attitude RMS {:.2}° against {:.2}°",
            f(step, "att_rms_deg_median"),
            f("reference_200_hz", "att_rms_deg_median")
        );
        assert!(f(step, "att_rms_deg_median") > 1.5 * f("reference_200_hz", "att_rms_deg_median"));
        // … and flagged, after the step; the reference is not.
        assert_eq!(f(step, "runs_flagging_a_gyro_bias_step"), 1.0);
        assert!(f(step, "first_gyro_bias_step_s_median") > 100.0);
        assert_eq!(f("reference_200_hz", "runs_flagging_a_gyro_bias_step"), 0.0);
    }

    /// GIVEN the 0.3 °/s gyro-bias step WHEN the estimator acts on the flag
    /// (`bias_step.widen`: bias back to its prior, attitude widened by what
    /// it turns over the window) THEN the outage after it ends nearer the
    /// reference than with the flag only, and the filter is not
    /// over-confident there.
    #[test]
    fn acting_on_a_gyro_bias_step_recovers_the_outage_after_it() {
        let opts = |widen| {
            let mut config = EstimatorConfig::default();
            config.bias_step.widen = widen;
            SuiteOptions {
                runs: 1,
                seed: 3,
                config,
            }
        };
        let step = "gyro_bias_step_0.3_deg_s_at_100_s";
        let get = |widen: bool, field: &str| {
            let r = imu_input(opts(widen), |_| {}).expect("runs");
            r.nonlinear[step][field].as_f64().unwrap_or(f64::NAN)
        };
        let flag_only = get(false, "outage_horiz_m_median");
        let widened = get(true, "outage_horiz_m_median");
        let nees = get(true, "outage_nees_per_dof_median");
        println!("outage after the step: flag only {flag_only:.1} m, widened {widened:.1} m (NEES {nees:.2})");
        assert!(widened < 0.7 * flag_only, "{widened} vs {flag_only}");
        assert!(nees.is_finite() && nees < 3.0, "{nees}");
    }
}
