//! End-to-end: a fake autopilot (built with mavins-link, in this test) ↔
//! `mavins-onboard run` as a real process ↔ a fake GCS, over 127.0.0.1.
//!
//! GIVEN a fake PX4 / ArduPilot flying a 40 m circle at 10 m/s with exact
//! IMU and GPS data from the analytic truth
//! WHEN `mavins-onboard run` attaches to it
//! THEN the autopilot is detected, the streams are requested with the right
//! ids and intervals (REQUEST_DATA_STREAM for an ArduPilot that refuses),
//! the estimator runs, estimates come back (ODOMETRY / GPS_INPUT) close to
//! the truth, and our HEARTBEAT / ESTIMATOR_STATUS / NAMED_VALUE_FLOAT reach
//! the GCS from component 191.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use common::*;
use mavins_core::attitude::attitude_error_angle;
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_link::dialect::{MavAutopilot, MavType};
use mavins_link::MavMessage;
use nalgebra::{Quaternion, UnitQuaternion};

/// Everything one run observed.
#[derive(Default)]
struct Observed {
    intervals: BTreeMap<u32, f32>,
    data_streams: Vec<(u8, u16, bool)>,
    first_fix: Option<Geodetic>,
    /// (trajectory time s, horizontal error m, vertical error m, attitude error deg)
    odometry: Vec<(f64, f64, f64, f64)>,
    odometry_types_ok: bool,
    gps_input: Vec<(f64, f64)>,
    heartbeat_191: bool,
    estimator_status: u32,
    estimator_status_attitude: bool,
    names: BTreeSet<String>,
    values: BTreeMap<String, f32>,
    statustext: Vec<String>,
    param_reads: Vec<String>,
}

/// The log without its colour codes (ESC … m).
fn strip_ansi(stderr: &str) -> String {
    let mut plain = String::new();
    let mut in_escape = false;
    for c in stderr.chars() {
        match (in_escape, c) {
            (false, '\u{1b}') => in_escape = true,
            (true, 'm') => in_escape = false,
            (false, c) => plain.push(c),
            (true, _) => {}
        }
    }
    plain
}

fn horizontal_errors(o: &Observed, settle: usize) -> (f64, f64) {
    let errs: Vec<f64> = o.odometry.iter().skip(settle).map(|e| e.1).collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    let max = errs.iter().copied().fold(0.0, f64::max);
    (rms, max)
}

async fn observe(
    seen: &mut tokio::sync::mpsc::UnboundedReceiver<Seen>,
    gcs: &mut tokio::sync::mpsc::UnboundedReceiver<(mavins_link::MavHeader, MavMessage)>,
    want_odometry: usize,
    want_gps_input: usize,
) -> Observed {
    let truth = truth();
    let mut o = Observed {
        odometry_types_ok: true,
        ..Observed::default()
    };
    loop {
        tokio::select! {
            s = seen.recv() => match s.expect("fake autopilot alive") {
                Seen::SetInterval { msg_id, interval_us } => { o.intervals.insert(msg_id, interval_us); }
                Seen::DataStream { stream, rate_hz, start } => o.data_streams.push((stream, rate_hz, start)),
                Seen::FirstFix(g) => o.first_fix = Some(g),
                Seen::Odometry { m, t_s } => {
                    let Some(fix) = o.first_fix else { continue };
                    let frame = LocalNed::new(fix);
                    let tr = truth.at(t_s);
                    let p = frame.geodetic_to_ned(&tr.position);
                    let dh = ((f64::from(m.x) - p.x).powi(2) + (f64::from(m.y) - p.y).powi(2)).sqrt();
                    let dv = (f64::from(m.z) - p.z).abs();
                    let q = UnitQuaternion::from_quaternion(Quaternion::new(
                        f64::from(m.q[0]), f64::from(m.q[1]), f64::from(m.q[2]), f64::from(m.q[3]),
                    ));
                    let da = attitude_error_angle(&tr.q_nb, &q).to_degrees();
                    // VIO (3): PX4 drops GPS_INS; LOCAL_NED (1) — and PX4's
                    // receiver as the simulator models it takes it.
                    o.odometry_types_ok &= m.estimator_type as u8 == 3
                        && m.frame_id as u8 == 1
                        && mavins_link::estimate::decode_odometry(&m, mavins_link::autopilot::Stack::Px4).is_ok()
                        && m.child_frame_id as u8 == 12
                        && m.pose_covariance.iter().all(|c| c.is_finite())
                        && m.pose_covariance[0] > 0.0;
                    o.odometry.push((t_s, dh, dv, da));
                }
                Seen::GpsInput { m, t_s } => {
                    let tr = truth.at(t_s);
                    let g = Geodetic {
                        lat_rad: (f64::from(m.lat) * 1e-7).to_radians(),
                        lon_rad: (f64::from(m.lon) * 1e-7).to_radians(),
                        h_m: f64::from(m.alt),
                    };
                    let frame = LocalNed::new(tr.position);
                    let d = frame.geodetic_to_ned(&g);
                    o.gps_input.push((t_s, d.xy().norm()));
                }
                Seen::ParamRead(name) => o.param_reads.push(name),
                Seen::Other(..) => {}
            },
            g = gcs.recv() => {
                let (h, msg) = g.expect("gcs alive");
                if h.component_id != 191 { continue; }
                match msg {
                    MavMessage::HEARTBEAT(hb) => {
                        o.heartbeat_191 |= hb.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER
                            && hb.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
                            && h.system_id == 1;
                    }
                    MavMessage::ESTIMATOR_STATUS(s) => {
                        o.estimator_status += 1;
                        o.estimator_status_attitude |= s.flags.bits() & 1 == 1;
                    }
                    MavMessage::NAMED_VALUE_FLOAT(n) => {
                        if let Ok(name) = n.name.to_str() {
                            o.names.insert(name.to_string());
                            o.values.insert(name.to_string(), n.value);
                        }
                    }
                    MavMessage::STATUSTEXT(t) => {
                        if let Ok(text) = t.text.to_str() { o.statustext.push(text.to_string()); }
                    }
                    _ => {}
                }
            }
        }
        if o.odometry.len() >= want_odometry
            && o.gps_input.len() >= want_gps_input
            && o.heartbeat_191
            && o.estimator_status_attitude
            && o.names.len() >= mavins_onboard::telemetry::NAMED_VALUES.len()
        {
            return o;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_detected_streams_set_odometry_back_and_health_to_the_gcs() {
    let (ap_url, mut seen) = start_fake(Flavour::Px4);
    let (gcs_url, mut gcs) = start_gcs();
    let onboard = spawn_onboard(&[
        "run",
        "--autopilot",
        &ap_url,
        "--gcs",
        &gcs_url,
        "--output",
        "odometry",
        "--config",
        &circle_config("live-px4"),
        "--run-for",
        "90",
    ]);
    // 10 s of ODOMETRY at 30 Hz.
    let o = within(
        "PX4: ODOMETRY and GCS health",
        Duration::from_secs(60),
        observe(&mut seen, &mut gcs, 300, 0),
    )
    .await;
    signal(&onboard, "-TERM");
    let (status, stderr) = wait_exit(onboard, Duration::from_secs(10)).await;
    eprintln!("{stderr}");
    assert!(status.success(), "exit {status:?}");
    // Streams: HIGHRES_IMU on PX4's 4 ms grid, GPS_RAW_INT at twice its 5 Hz, ATTITUDE at 10 Hz.
    assert_eq!(o.intervals.get(&105), Some(&4_000.0), "{:?}", o.intervals);
    assert_eq!(
        o.intervals.get(&24),
        Some(&100_000.0),
        "GPS asked at twice its 5 Hz: {:?}",
        o.intervals
    );
    assert_eq!(o.intervals.get(&30), Some(&100_000.0), "{:?}", o.intervals);
    // SCALED_IMU (EKF2's biases, `px4_ekf2_bias = "auto"`) asked for;
    // this PX4 does not stream it, so it is turned off again (last
    // interval −1), said in the log, and no STATUSTEXT warns about it.
    assert_eq!(o.intervals.get(&26), Some(&-1.0), "{:?}", o.intervals);
    assert!(
        !o.statustext.iter().any(|t| t.contains("SCALED_IMU")),
        "{:?}",
        o.statustext
    );
    assert!(o.data_streams.is_empty(), "no REQUEST_DATA_STREAM for PX4");
    // The integration rate was read once (answered at once, 250 Hz in
    // PX4's bytewise encoding) and its 4 ms mean re-stamps by 2 ms.
    assert_eq!(o.param_reads, ["IMU_INTEG_RATE"], "{:?}", o.param_reads);
    let plain = strip_ansi(&stderr);
    assert!(
        plain.contains("PX4 streams no SCALED_IMU"),
        "the log says why"
    );
    let delay_ms = plain
        .lines()
        .find(|l| l.contains("samples re-stamped"))
        .and_then(|l| l.split("delay_ms=").nth(1))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse::<f64>().ok());
    assert!(
        delay_ms.is_some_and(|d| (d - 2.0).abs() < 1e-6),
        "the answer used: {delay_ms:?}"
    );
    assert!(
        o.odometry_types_ok,
        "ODOMETRY frames / estimator type / covariance"
    );
    let first = o.odometry.first().map_or(f64::NAN, |e| e.0);
    println!("PX4: first ODOMETRY at {first:.1} s");
    assert!(first < 25.0, "first ODOMETRY at {first} s");
    let (rms, max) = horizontal_errors(&o, 60);
    let att_max = o.odometry.iter().skip(60).map(|e| e.3).fold(0.0, f64::max);
    let v_max = o.odometry.iter().skip(60).map(|e| e.2).fold(0.0, f64::max);
    println!(
        "PX4: {} ODOMETRY, horizontal RMS {rms:.3} m max {max:.3} m, vertical max {v_max:.3} m, attitude max {att_max:.3}°",
        o.odometry.len()
    );
    println!("PX4: last NAMED_VALUE_FLOATs {:?}", o.values);
    assert!(rms < 1.0 && max < 2.0, "horizontal {rms} / {max} m");
    assert!(v_max < 2.0, "vertical {v_max} m");
    assert!(att_max < 2.0, "attitude {att_max}°");
    for name in [
        "GPS_LOSS_S",
        "SIG_H_M",
        "TTL_S",
        "NIS",
        "LAT_POS_MS",
        "LAT_VEL_MS",
        "DR",
        "HDG_SIG_D",
    ] {
        assert!(o.names.contains(name), "{name} missing from {:?}", o.names);
    }
    assert!(o.estimator_status >= 2);
    assert!(
        o.statustext.iter().any(|t| t.contains("navigating")),
        "{:?}",
        o.statustext
    );
    assert!(
        stderr.contains("autopilot: Px4"),
        "summary names the autopilot"
    );
    assert!(stderr.contains("TIMESYNC"), "summary");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_refusing_set_interval_gets_request_data_stream_and_a_virtual_gps() {
    let (ap_url, mut seen) = start_fake(Flavour::ArduPilot);
    let (gcs_url, mut gcs) = start_gcs();
    let onboard = spawn_onboard(&[
        "run",
        "--autopilot",
        &ap_url,
        "--gcs",
        &gcs_url,
        "--output",
        "gps-input",
        "--run-for",
        "90",
    ]);
    let o = within(
        "ArduPilot: GPS_INPUT and GCS health",
        Duration::from_secs(60),
        observe(&mut seen, &mut gcs, 0, 150),
    )
    .await;
    signal(&onboard, "-TERM");
    let (status, stderr) = wait_exit(onboard, Duration::from_secs(10)).await;
    eprintln!("{stderr}");
    assert!(status.success(), "exit {status:?}");
    // Default configuration: on the fake's steady circle the heading 1σ stays
    // above the 3° the output gate waits for, so the first GPS_INPUT goes out
    // when the wait runs out, 30 s after the filter's start (the PX4 test,
    // which does not wait, gets its first ODOMETRY seconds after the start).
    let first = o.gps_input.first().map_or(f64::NAN, |g| g.0);
    println!("ArduPilot: first GPS_INPUT at {first:.1} s");
    assert!(
        (30.0..50.0).contains(&first),
        "first GPS_INPUT at {first} s"
    );
    assert_eq!(
        o.intervals.get(&27),
        Some(&5_000.0),
        "RAW_IMU at 200 Hz: {:?}",
        o.intervals
    );
    // The IMU filter cutoffs and the notches were read, once each
    // (answered at once), the first notch's details once it read enabled,
    // and the answers (no low-pass, ArduPilot's default notch: 80 and 160
    // Hz at 1 kHz, 1.65 ms on the gyro) are what the estimator used.
    assert_eq!(
        o.param_reads,
        [
            "INS_GYRO_FILTER",
            "INS_ACCEL_FILTER",
            "INS_HNTCH_ENABLE",
            "INS_HNTC2_ENABLE",
            "INS_HNTCH_FREQ",
            "INS_HNTCH_BW",
            "INS_HNTCH_ATT",
            "INS_HNTCH_HMNCS",
            "INS_HNTCH_OPTS",
            "INS_HNTCH_MODE"
        ],
        "{:?}",
        o.param_reads
    );
    let want_ms = mavins_core::notch::HarmonicNotch::ARDUPILOT_DEFAULT
        .delay_s(mavins_core::notch::ARDUPILOT_GYRO_BACKEND_HZ)
        * 1e3;
    let plain = strip_ansi(&stderr);
    let delay_ms = plain
        .lines()
        .find(|l| l.contains("autopilot IMU processing"))
        .and_then(|l| l.split("gyro_notch_ms=").nth(1))
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse::<f64>().ok());
    println!("ArduPilot: gyro notch delay {delay_ms:?} ms, expected {want_ms:.4}");
    assert!(
        delay_ms.is_some_and(|d| (d - want_ms).abs() < 1e-9 && (1.6..1.7).contains(&d)),
        "the answer used: {delay_ms:?}"
    );
    assert_eq!(
        o.intervals.get(&24),
        Some(&100_000.0),
        "GPS asked at twice its 5 Hz: {:?}",
        o.intervals
    );
    assert!(
        o.data_streams.contains(&(1, 200, true)),
        "{:?}",
        o.data_streams
    );
    assert!(
        o.data_streams.contains(&(2, 10, true)),
        "{:?}",
        o.data_streams
    );
    assert!(o.odometry.is_empty(), "no ODOMETRY in gps-input mode");
    let errs: Vec<f64> = o.gps_input.iter().skip(30).map(|e| e.1).collect();
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let max = errs.iter().copied().fold(0.0, f64::max);
    println!(
        "ArduPilot: {} GPS_INPUT, horizontal RMS {rms:.3} m, max {max:.3} m",
        o.gps_input.len()
    );
    println!("ArduPilot: last NAMED_VALUE_FLOATs {:?}", o.values);
    assert!(
        rms < 1.0 && max < 2.0,
        "GPS_INPUT horizontal {rms} / {max} m"
    );
    // The repeated GPS_RAW_INT were dropped as duplicates, and without
    // TIMESYNC answers the clock used the running minimum delay.
    let dup = stderr
        .lines()
        .find(|l| l.contains("clock: offset from"))
        .unwrap_or_default()
        .to_string();
    assert!(dup.contains("MinDelay"), "{dup}");
    let n: u64 = dup
        .split(", ")
        .find(|p| p.ends_with("duplicates"))
        .and_then(|p| p.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert!(n > 10, "duplicates dropped: {dup}");
    assert!(stderr.contains("autopilot: ArduPilot"));
}

/// GIVEN the fake PX4 and `--output gps-input` WHEN the autopilot is
/// detected THEN the GCS gets a STATUSTEXT that PX4 ignores GPS_INPUT (it
/// has no receiver for it) naming the output to use, and the log says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_with_gps_input_output_is_told_to_use_odometry() {
    let (ap_url, _seen) = start_fake(Flavour::Px4);
    let (gcs_url, mut gcs) = start_gcs();
    let onboard = spawn_onboard(&[
        "run",
        "--autopilot",
        &ap_url,
        "--gcs",
        &gcs_url,
        "--output",
        "gps-input",
        "--run-for",
        "30",
    ]);
    let text = within("the STATUSTEXT", Duration::from_secs(20), async {
        loop {
            let (h, msg) = gcs.recv().await.expect("gcs alive");
            if let (191, MavMessage::STATUSTEXT(t)) = (h.component_id, msg) {
                let text = t.text.to_str().map(str::to_string).unwrap_or_default();
                if text.contains("GPS_INPUT") {
                    return text;
                }
            }
        }
    })
    .await;
    signal(&onboard, "-TERM");
    let (_, stderr) = wait_exit(onboard, Duration::from_secs(10)).await;
    assert_eq!(text, "INS: PX4 ignores GPS_INPUT: use odometry");
    assert!(
        strip_ansi(&stderr).contains("PX4 has no GPS_INPUT receiver"),
        "{stderr}"
    );
}
