//! GIVEN the simulator emulating PX4 or ArduPilot over UDP loopback
//! WHEN mavins-onboard attaches to it unchanged, as to a real autopilot
//! THEN it detects the autopilot, gets its streams, estimates and sends
//! ODOMETRY back, and the simulator's score against its truth is within
//! the bounds below.
//!
//! The demo scenario flies 130 s with a 20 s GPS outage at 100 s: the
//! bounds hold for the estimates valid while GPS is available; the outage's
//! errors are reported.
//!
//! Real time (the programs align real clocks): each case takes about 130 s;
//! the two run in parallel. A third flies 2 × 45 s of it against a PX4 that
//! subtracts EKF2's biases from HIGHRES_IMU, as real PX4 does.

use mavins_tests::{workspace_root, SimOnboardRun};
use std::time::{Duration, Instant};

fn check(flavour: &str) {
    let started = Instant::now();
    let scenario = workspace_root().join("sim/scenarios/demo.toml");
    let run = SimOnboardRun::direct(flavour, &scenario.to_string_lossy(), 130.0).expect("ports");
    let out = run.run().expect("run");
    let s = &out.score;
    let n = s["received"].as_u64().unwrap_or(0);
    let h = s["with_gps"]["horizontal_m"]["rms"]
        .as_f64()
        .unwrap_or(f64::NAN);
    let a = s["with_gps"]["attitude_deg"]["rms"]
        .as_f64()
        .unwrap_or(f64::NAN);
    let oh = &s["gps_outage"]["horizontal_m"];
    let (on, orms, omax) = (
        oh["n"].as_u64().unwrap_or(0),
        oh["rms"].as_f64().unwrap_or(f64::NAN),
        oh["max"].as_f64().unwrap_or(f64::NAN),
    );
    println!(
        "{flavour}: {n} estimates scored; with GPS: horizontal RMS {h:.2} m, attitude RMS {a:.2}°; \
         20 s outage: {on} estimates, horizontal RMS {orms:.2} m, max {omax:.2} m ({:.0} s)",
        started.elapsed().as_secs_f64()
    );
    // The autopilot was detected and its streams set up (the onboard log).
    let log = &out.onboard_output;
    let tail: String = log.lines().rev().take(30).collect::<Vec<_>>().join("\n");
    assert!(
        n > 200,
        "{flavour}: only {n} estimates; onboard log tail:\n{tail}"
    );
    assert_eq!(s["rejected"].as_u64(), Some(0), "{flavour}: {s}");
    assert!(h < 2.0, "{flavour}: horizontal RMS {h} m");
    // The bound. Runs give 0.92–0.95° (PX4) / 0.97–0.98° (ArduPilot),
    // the in-process copy (`mavins-sim eval demo`) 0.91° / 0.94° for this
    // seed (docs/ACCURACY.md): the margin is thin. Scored from the first
    // ODOMETRY, which waits for the heading (`output.wait_for_heading`).
    assert!(a < 1.0, "{flavour}: attitude RMS {a}°");
    // The outage was flown and scored (the output gate may close during it
    // once σ_h passes its limit), and the error stayed bounded.
    assert!(on > 20, "{flavour}: only {on} estimates during the outage");
    assert!(omax < 25.0, "{flavour}: outage error {omax} m");
    assert!(started.elapsed() < Duration::from_secs(200));
}

#[test]
fn onboard_attaches_to_simulated_px4_and_is_scored() {
    check("px4");
}

#[test]
fn onboard_attaches_to_simulated_ardupilot_and_is_scored() {
    check("ardupilot");
}

/// The onboard log of 45 s of the demo against the simulated PX4 with
/// EKF2's bias estimates subtracted from HIGHRES_IMU (learnt from zero
/// with τ 20 s, as a fresh boot), ANSI colours removed, and the score.
fn px4_with_ekf2_biases(extra: &[&str]) -> (String, serde_json::Value) {
    let scenario = workspace_root().join("sim/scenarios/demo.toml");
    let mut run = SimOnboardRun::direct("px4", &scenario.to_string_lossy(), 45.0).expect("ports");
    run.sim_args = ["--px4-ekf2-bias-tau-s", "20"]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect();
    let out = run.run().expect("run");
    let mut plain = String::new();
    let mut esc = false;
    for c in out.onboard_output.chars() {
        match (esc, c) {
            (false, '\u{1b}') => esc = true,
            (true, 'm') => esc = false,
            (true, _) => {}
            (false, c) => plain.push(c),
        }
    }
    (plain, out.score)
}

/// GIVEN the simulated PX4 subtracting EKF2's biases WHEN mavins-onboard
/// attaches with its defaults (`px4_ekf2_bias = "auto"`) THEN it asks for
/// SCALED_IMU, finds it to be HIGHRES_IMU's IMU and restores the biases;
/// WHEN SCALED_IMU is a second IMU THEN it says so, leaves HIGHRES_IMU as
/// sent, turns SCALED_IMU off, and no rate warning follows.
#[test]
fn onboard_restores_px4s_ekf2_biases_only_from_the_same_imu() {
    let (log, score) = px4_with_ekf2_biases(&[]);
    let tail: String = log.lines().rev().take(30).collect::<Vec<_>>().join("\n");
    assert!(
        log.contains("PX4's EKF2 biases restored to HIGHRES_IMU from SCALED_IMU")
            && log.contains("same_imu=Same"),
        "same IMU: onboard log tail:\n{tail}"
    );
    assert!(!log.contains("stay subtracted"), "{tail}");
    assert!(score["received"].as_u64().unwrap_or(0) > 0, "{score}");

    let (log, _) = px4_with_ekf2_biases(&["--px4-scaled-imu-second-imu"]);
    let tail: String = log.lines().rev().take(30).collect::<Vec<_>>().join("\n");
    assert!(
        log.contains("is not HIGHRES_IMU's IMU") && !log.contains("EKF2 biases restored"),
        "second IMU: onboard log tail:\n{tail}"
    );
    assert!(log.contains("SCALED_IMU no longer asked for"), "{tail}");
    assert!(!log.contains("SCALED_IMU 0 Hz"), "{tail}");
}
