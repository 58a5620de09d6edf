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
//! the two run in parallel.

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
