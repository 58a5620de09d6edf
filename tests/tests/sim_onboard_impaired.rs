//! GIVEN the simulator as PX4 and mavins-onboard joined through an impairing
//! relay on 127.0.0.1: 10 % packet loss each way, 5 % duplicated, 5 %
//! reordered, every 200th HIGHRES_IMU with NaN accelerations, bursts of
//! 2-s-old datagrams replayed every 15 s (timestamps jumping back), and the
//! link cut for 10 s, then restored
//! WHEN the scenario (with its own 20 s GPS outage at 100 s) is flown
//! THEN no ODOMETRY carries a NaN, estimates resume after the cut, the
//! simulator's score stays bounded, and the onboard program reported the
//! events by STATUSTEXT.
//!
//! Real time: about 2 minutes.

use mavins_tests::relay::{Impairments, Relay};
use mavins_tests::{free_udp_port, workspace_root, SimOnboardRun};
use std::net::SocketAddr;

const CUT_START_S: f64 = 55.0;
const CUT_LEN_S: f64 = 10.0;

#[test]
fn onboard_survives_loss_duplicates_reordering_nan_stale_time_and_a_link_cut() {
    let onboard_port = free_udp_port().expect("port");
    let onboard: SocketAddr = ([127, 0, 0, 1], onboard_port).into();
    let imp = Impairments {
        loss: 0.10,
        duplicate: 0.05,
        reorder: 0.05,
        nan_imu_every: 200,
        stale_every_s: 15.0,
        stale_age_s: 2.0,
        stale_burst: 5,
        cut: Some((CUT_START_S, CUT_LEN_S)),
        seed: 3,
        ..Impairments::default()
    };
    let relay = Relay::start(onboard, imp).expect("relay");
    let scenario = workspace_root().join("sim/scenarios/demo.toml");
    let mut run = SimOnboardRun::direct("px4", &scenario.to_string_lossy(), 115.0).expect("run");
    run.onboard_port = onboard_port;
    run.sim_target_port = relay.autopilot_port();
    let out = run.run();
    let report = relay.stop();
    let out = out.expect("run");
    let s = &out.score;
    let log_tail: String = out
        .onboard_output
        .lines()
        .rev()
        .take(40)
        .collect::<Vec<_>>()
        .join("\n");

    println!(
        "relay: {} in from autopilot, {} from onboard; dropped {}, cut {}, duplicated {}, reordered {}, NaN IMU {}, stale {}",
        report.from_autopilot,
        report.from_onboard,
        report.dropped,
        report.cut_dropped,
        report.duplicated,
        report.reordered,
        report.nan_injected,
        report.stale_injected
    );
    for (t, text) in &report.statustext {
        println!("  {t:6.1} s  {text}");
    }
    let n = s["received"].as_u64().unwrap_or(0);
    let h = s["horizontal_m"]["rms"].as_f64().unwrap_or(f64::NAN);
    let a = s["attitude_deg"]["rms"].as_f64().unwrap_or(f64::NAN);
    println!("score: {n} estimates, horizontal RMS {h:.2} m, attitude RMS {a:.2}°");

    // The impairments really happened.
    assert!(report.dropped > 1000 && report.nan_injected > 10 && report.stale_injected > 10);
    assert!(
        report.cut_dropped > 1000,
        "the cut dropped {}",
        report.cut_dropped
    );

    // No NaN ever left the onboard program.
    let bad = report.odometry.iter().filter(|o| !o.finite).count();
    assert_eq!(bad, 0, "{bad} ODOMETRY with non-finite fields");

    // Estimates before the cut, and again within 15 s of the restore.
    let cut_end = CUT_START_S + CUT_LEN_S;
    let before = report
        .odometry
        .iter()
        .filter(|o| o.at_s < CUT_START_S)
        .count();
    let first_after = report
        .odometry
        .iter()
        .find(|o| o.at_s >= cut_end)
        .map(|o| o.at_s - cut_end);
    println!("ODOMETRY: {before} before the cut; first after the restore at +{first_after:?} s");
    assert!(
        before > 50,
        "only {before} estimates before the cut; onboard:\n{log_tail}"
    );
    // A 10 s IMU gap cannot be bridged: the filter restarts and aligns in
    // motion again, which needs a horizontal velocity change — on the
    // straight leg flown here it comes with the next turn (13–18 s seen).
    assert!(
        first_after.is_some_and(|dt| dt < 25.0),
        "no recovery; onboard:\n{log_tail}"
    );
    let after = report
        .odometry
        .iter()
        .filter(|o| o.at_s >= cut_end + 15.0)
        .count();
    assert!(after > 100, "only {after} estimates after recovery");

    // The simulator accepted every estimate and the errors stay bounded.
    assert_eq!(s["rejected"].as_u64(), Some(0), "{s}");
    assert!(h < 5.0, "horizontal RMS {h} m");

    // The events were reported: GPS lost during the cut, and the bad samples.
    let said = |needle: &str| report.statustext.iter().any(|(_, t)| t.contains(needle));
    assert!(said("GPS lost"), "no GPS-lost STATUSTEXT");
    assert!(said("sensor fault"), "no sensor-fault STATUSTEXT");
    assert!(said("GPS back"), "no GPS-back STATUSTEXT");
    // Stale datagrams are dropped as reordered, never taken for a reboot.
    assert!(
        !said("reboot"),
        "a stale burst was taken for an autopilot reboot"
    );
}
