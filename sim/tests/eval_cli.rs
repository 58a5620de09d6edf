//! GIVEN the evaluation command
//! WHEN a suite runs with a few seeds
//! THEN it prints the documented JSON shape with finite figures for both
//! filters, and bad arguments are clear errors.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mavins-sim");

fn eval(args: &[&str]) -> serde_json::Value {
    let out = Command::new(BIN)
        .arg("eval")
        .args(args)
        .arg("--json")
        .output()
        .expect("run mavins-sim");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn outage_suite_reports_both_filters() {
    let j = eval(&["outage", "--runs", "2", "--seed", "3"]);
    assert_eq!(j["suite"], "outage");
    assert!(j["pass"].is_boolean());
    for f in ["nonlinear", "baseline"] {
        let m = j[f]["median_horiz_err_m"].as_f64().expect("median");
        // A 60 s consumer-IMU outage drifts metres to hundreds of metres.
        assert!(m.is_finite() && m > 0.1 && m < 2000.0, "{f}: {m}");
        assert_eq!(j[f]["runs"], 2);
    }
}

#[test]
fn consistency_suite_reports_nees_and_band() {
    let j = eval(&["consistency", "--runs", "2"]);
    let band = j["nonlinear"]["nees_band_95"].as_array().expect("band");
    let (lo, hi) = (band[0].as_f64().expect("lo"), band[1].as_f64().expect("hi"));
    assert!(
        lo < 3.0 && hi > 3.0,
        "band around the 3-dof mean: {lo} {hi}"
    );
    for f in ["nonlinear", "baseline"] {
        let nees = j[f]["pos_nees_avg"].as_f64().expect("nees");
        assert!(nees.is_finite() && nees > 0.0);
        let c = j[f]["horiz_3sigma_containment"]
            .as_f64()
            .expect("containment");
        assert!((0.0..=1.0).contains(&c));
    }
}

#[test]
fn unknown_suite_and_zero_runs_are_clear_errors() {
    let out = Command::new(BIN)
        .args(["eval", "nosuch"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown suite 'nosuch'"));
    let out = Command::new(BIN)
        .args(["eval", "outage", "--runs", "0"])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--runs must be at least 1"));
}

/// The latency suite judges the figure-eights and reports the scenario's
/// own testing maneuvers and the loiter beside them: on the eights both
/// latencies come within 10 ms of the simulated 120 / 200 ms in every run
/// (each run's error stays within 3σ of the filter's own latency 1σ), and
/// the eights teach the position latency better than the S-turn flight.
#[test]
fn latency_suite_judges_the_figure_eights() {
    let j = eval(&["latency", "--runs", "3", "--seed", "4"]);
    assert_eq!(j["suite"], "latency");
    let n = &j["nonlinear"];
    assert_eq!(n["scenario"], "fixedwing-latency-eights");
    assert_eq!(n["judged_at_s"], 150.0);
    assert_eq!(j["pass"], true, "{n}");
    for r in n["per_run"].as_array().expect("per_run") {
        for (err, sigma) in [
            ("pos_latency_err_ms", "pos_latency_sigma_ms"),
            ("vel_latency_err_ms", "vel_latency_sigma_ms"),
        ] {
            let e = r[err].as_f64().expect("error");
            let s = r[sigma].as_f64().expect("sigma");
            assert!(e.abs() <= 10.0 && e.abs() <= 3.0 * s, "{r}");
        }
    }
    let own = &n["scenario_maneuvers_not_judged"];
    assert_eq!(own["scenario"], "fixedwing-maneuvers");
    let sigma = |v: &serde_json::Value| v["pos_latency_sigma_ms_median"].as_f64().expect("σ");
    assert!(
        sigma(n) < 0.7 * sigma(own),
        "eights {} ms against the S-turn flight's {} ms",
        sigma(n),
        sigma(own)
    );
    assert!(n["loiter_not_judged"]["runs_within_10_ms"].is_u64());
}
