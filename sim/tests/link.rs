//! A Rust peer (mavins-link) against both emulated autopilots over real
//! loopback sockets (UDP and TCP, port 0). Every network wait is bounded by
//! `tokio::time::timeout`; rates are measured on the messages' own time
//! stamps (simulated time), so a loaded machine cannot fail them.

// MAV_DATA_STREAM is deprecated in common.xml; ArduPilot still uses it.
#![allow(deprecated)]

use std::future::Future;
use std::time::Duration;

use mavins_core::geodesy::LocalNed;
use mavins_link::autopilot::{request_data_stream, Stack};
use mavins_link::dialect::{MavAutopilot, MavCmd, MavDataStream, MavResult, MavType};
use mavins_link::estimate::{gps_input, odometry, vision_position_estimate, GpsInputFix};
use mavins_link::outbound::{self, set_message_interval, MessageInterval};
use mavins_link::{LinkOptions, LinkUrl, MavHeader, MavLink, MavMessage};
use mavins_sim::autopilot::{AutopilotConfig, Flavour};
use mavins_sim::record::RecordOptions;
use mavins_sim::runner::{self, RunConfig, RunHooks, RunReport, TimeMode};
use mavins_sim::{Scenario, Simulation};
use nalgebra::Vector3;
use tokio::sync::{oneshot, watch};

const LIMIT: Duration = Duration::from_secs(20);
const BOOT_US: u64 = 10_000_000;

async fn within<T>(what: &str, fut: impl Future<Output = T>) -> T {
    match tokio::time::timeout(LIMIT, fut).await {
        Ok(v) => v,
        Err(_) => panic!("{what}: nothing within {LIMIT:?}"),
    }
}

fn url(s: &str) -> LinkUrl {
    s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
}

fn survey() -> Scenario {
    Scenario::builtin("survey").unwrap_or_else(|e| panic!("{e}"))
}

fn me() -> MavHeader {
    outbound::header(1, outbound::DEFAULT_COMPONENT_ID)
}

fn start_sim(
    flavour: Flavour,
    link: &str,
    records: RecordOptions,
) -> (
    tokio::task::JoinHandle<RunReport>,
    oneshot::Receiver<Option<std::net::SocketAddr>>,
    watch::Sender<bool>,
) {
    let (bound_tx, bound_rx) = oneshot::channel();
    let (stop_tx, stop_rx) = watch::channel(false);
    let cfg = RunConfig {
        scenario: survey(),
        seed: 5,
        autopilot: AutopilotConfig::new(flavour),
        link: Some(url(link)),
        // Capped lockstep: 60 s of simulated time at most, 10× real time.
        time: TimeMode::Lockstep { speed: Some(10.0) },
        duration_s: Some(60.0),
        records,
    };
    let task = tokio::spawn(async move {
        let hooks = RunHooks {
            bound: Some(bound_tx),
            stop: Some(stop_rx),
        };
        runner::run(cfg, hooks)
            .await
            .unwrap_or_else(|e| panic!("run: {e}"))
    });
    (task, bound_rx, stop_tx)
}

async fn next(link: &MavLink) -> MavMessage {
    match within("recv", link.recv()).await {
        Ok((h, m)) => {
            assert_eq!((h.system_id, h.component_id), (1, 1), "{m:?}");
            m
        }
        Err(e) => panic!("recv: {e}"),
    }
}

/// Receives until `pick` returns something.
async fn until<T>(link: &MavLink, mut pick: impl FnMut(&MavMessage) -> Option<T>) -> T {
    within("until", async {
        loop {
            let m = next(link).await;
            if let Some(v) = pick(&m) {
                return v;
            }
        }
    })
    .await
}

/// Rate (Hz) of the messages `stamp` picks, from their own time stamps
/// (µs), over at least `span_us` of simulated time.
async fn rate(
    link: &MavLink,
    span_us: u64,
    mut stamp: impl FnMut(&MavMessage) -> Option<u64>,
) -> f64 {
    let mut first = None;
    let mut n = 0u64;
    loop {
        let m = next(link).await;
        let Some(t) = stamp(&m) else { continue };
        let t0 = *first.get_or_insert(t);
        if t - t0 >= span_us {
            return n as f64 / ((t - t0) as f64 * 1e-6);
        }
        n += 1;
    }
}

async fn ack(link: &MavLink, command: MavCmd) -> MavResult {
    until(link, |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
        _ => None,
    })
    .await
}

async fn send(link: &MavLink, m: &MavMessage) {
    if let Err(e) = link.send(&me(), m).await {
        panic!("send: {e}");
    }
}

/// TIMESYNC: tc1 = boot clock (ns) close to the last IMU time, ts1 echoed.
async fn check_timesync(link: &MavLink, last_boot_us: u64) {
    send(link, &mavins_link::autopilot::timesync(0, 424_242, 1, 1)).await;
    let tc1 = until(link, |m| match m {
        MavMessage::TIMESYNC(t) if t.ts1 == 424_242 && t.tc1 != 0 => Some(t.tc1),
        _ => None,
    })
    .await;
    let dt_s = (tc1 as f64 * 1e-9) - last_boot_us as f64 * 1e-6;
    assert!(
        (-0.5..5.0).contains(&dt_s),
        "tc1 {tc1} vs IMU at {last_boot_us} µs"
    );
}

fn within_5pct(what: &str, got: f64, want: f64) {
    println!("{what}: {got:.2} Hz (expected {want} Hz)");
    assert!(
        (got / want - 1.0).abs() <= 0.05,
        "{what}: {got} Hz, expected {want} Hz ± 5 %"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_over_udp_streams_by_default_honours_intervals_and_scores_odometry() {
    // GIVEN a peer listening on UDP port 0 and the PX4 flavour sending to it
    let pending = MavLink::bind(&url("udpin:127.0.0.1:0"), &LinkOptions::default())
        .unwrap_or_else(|e| panic!("{e}"));
    let port = pending.local_addr().map_or(0, |a| a.port());
    let peer = within("open", pending.connect())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let dir = std::env::temp_dir().join(format!("mavins-sim-link-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let mcap = dir.join("px4.mcap");
    let (task, _, stop) = start_sim(
        Flavour::Px4,
        &format!("udpout:127.0.0.1:{port}"),
        RecordOptions {
            mcap: Some(mcap.clone()),
            ..RecordOptions::default()
        },
    );
    // THEN HEARTBEAT identifies PX4 on a quadrotor
    let hb = until(&peer, |m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.clone()),
        _ => None,
    })
    .await;
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    // AND HIGHRES_IMU streams unasked at PX4's onboard default of 50 Hz
    let imu_stamp = |m: &MavMessage| match m {
        MavMessage::HIGHRES_IMU(h) => Some(h.time_usec),
        _ => None,
    };
    within_5pct(
        "HIGHRES_IMU default",
        rate(&peer, 3_000_000, imu_stamp).await,
        50.0,
    );
    // WHEN 100 Hz is asked THEN it is ACKed and delivered
    let m = set_message_interval(1, 1, 105, MessageInterval::from_hz(100.0))
        .unwrap_or_else(|e| panic!("{e}"));
    send(&peer, &m).await;
    assert_eq!(
        ack(&peer, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    within_5pct(
        "HIGHRES_IMU at 100 Hz",
        rate(&peer, 3_000_000, imu_stamp).await,
        100.0,
    );
    // AND an unknown stream is DENIED
    let m = set_message_interval(1, 1, 27, MessageInterval::from_hz(10.0))
        .unwrap_or_else(|e| panic!("{e}"));
    send(&peer, &m).await;
    assert_eq!(
        ack(&peer, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL).await,
        MavResult::MAV_RESULT_DENIED
    );
    let last = until(&peer, imu_stamp).await;
    check_timesync(&peer, last).await;

    // WHEN ODOMETRY built from the truth arrives (10 exact, 10 offset 10 m north)
    let scenario = survey();
    let truth_sim = Simulation::new(&scenario, 5).unwrap_or_else(|e| panic!("{e}"));
    let frame = LocalNed::new(scenario.origin_geodetic());
    for k in 0..20 {
        let t_boot = until(&peer, imu_stamp).await;
        let truth = truth_sim.truth_at(t_boot - BOOT_US);
        let offset = if k < 10 { 0.0 } else { 10.0 };
        let p = frame.geodetic_to_ned(&truth.position) + Vector3::new(offset, 0.0, 0.0);
        send(
            &peer,
            &odometry(Stack::Px4, t_boot, &p, &truth.q_nb, &truth.vel_ned_mps, 100),
        )
        .await;
    }
    // (a round trip after the last one, so that it has been processed)
    let last = until(&peer, imu_stamp).await;
    check_timesync(&peer, last).await;
    let _ = stop.send(true);
    let report = within("run end", task)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    // THEN the exact ones score ~0 and the offset ones 10 m
    let s = &report.score;
    println!("score: {}", s.one_line());
    assert_eq!((s.received, s.rejected, s.timed_by_arrival), (20, 0, 0));
    assert!(s.horizontal_m.max() > 9.999 && s.horizontal_m.max() < 10.001);
    assert!((s.horizontal_m.rms() - 50f64.sqrt()).abs() < 1e-3);
    assert!(s.vertical_m.max() < 1e-3 && s.attitude_deg.max() < 1e-4);
    assert!(report.stopped);
    // AND the record holds them: scoring it offline gives the same figures.
    let off = mavins_sim::offline::score_files(&mcap, &mcap).unwrap_or_else(|e| panic!("{e}"));
    println!("offline: {off:?}");
    assert_eq!(off.score.horizontal_m.n, 20);
    // (the offline truth is the 50 Hz record, linearly interpolated)
    assert!((off.score.horizontal_m.max - 10.0).abs() < 0.01);
    assert!(off.score.attitude_deg.max < 0.01);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_over_tcp_is_silent_until_asked_then_streams() {
    // GIVEN the ArduPilot flavour listening on TCP port 0
    let (task, bound, stop) = start_sim(
        Flavour::ArduPilot,
        "tcpin:127.0.0.1:0",
        RecordOptions::default(),
    );
    let addr = within("bound", bound)
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|| panic!("no address"));
    let peer = within("connect", MavLink::open(&url(&format!("tcpout:{addr}"))))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    // THEN it says ArduPilot and sends nothing but HEARTBEAT for 3 heartbeats
    for _ in 0..3 {
        match next(&peer).await {
            MavMessage::HEARTBEAT(h) => {
                assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA)
            }
            other => panic!("ArduPilot sent {other:?} before being asked"),
        }
    }
    // WHEN RAW_SENSORS is requested at 50 Hz THEN RAW_IMU comes at 50 Hz
    let req = request_data_stream(1, 1, MavDataStream::MAV_DATA_STREAM_RAW_SENSORS, 50, true);
    send(&peer, &req).await;
    let raw_stamp = |m: &MavMessage| match m {
        MavMessage::RAW_IMU(r) => Some(r.time_usec),
        _ => None,
    };
    within_5pct("RAW_IMU", rate(&peer, 3_000_000, raw_stamp).await, 50.0);
    // WHEN SCALED_IMU is asked at 100 Hz THEN ACK and 100 Hz
    let m = set_message_interval(1, 1, 26, MessageInterval::from_hz(100.0))
        .unwrap_or_else(|e| panic!("{e}"));
    send(&peer, &m).await;
    assert_eq!(
        ack(&peer, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let scaled_stamp = |m: &MavMessage| match m {
        MavMessage::SCALED_IMU(s) => Some(u64::from(s.time_boot_ms) * 1000),
        _ => None,
    };
    within_5pct(
        "SCALED_IMU",
        rate(&peer, 3_000_000, scaled_stamp).await,
        100.0,
    );
    let last = until(&peer, raw_stamp).await;
    check_timesync(&peer, last).await;

    // WHEN GPS_INPUT from the truth arrives, and VISION_POSITION_ESTIMATE 10 m off
    let scenario = survey();
    let truth_sim = Simulation::new(&scenario, 5).unwrap_or_else(|e| panic!("{e}"));
    let frame = LocalNed::new(scenario.origin_geodetic());
    for _ in 0..5 {
        let t_boot = until(&peer, raw_stamp).await;
        let truth = truth_sim.truth_at(t_boot - BOOT_US);
        let fix = GpsInputFix {
            time_usec: t_boot,
            lat_rad: truth.position.lat_rad,
            lon_rad: truth.position.lon_rad,
            // The simulated geoid is the ellipsoid: MSL = ellipsoidal height.
            alt_msl_m: truth.position.h_m,
            vel_ned_mps: truth.vel_ned_mps,
            h_acc_m: 1.0,
            v_acc_m: 1.0,
            s_acc_mps: 0.1,
            fix_type: mavins_core::sample::GpsFixType::Fix3d,
            satellites: 12,
        };
        send(&peer, &gps_input(&fix)).await;
        let p = frame.geodetic_to_ned(&truth.position) + Vector3::new(0.0, 10.0, 0.0);
        send(&peer, &vision_position_estimate(t_boot, &p, &truth.q_nb)).await;
    }
    let last = until(&peer, raw_stamp).await;
    check_timesync(&peer, last).await;
    let _ = stop.send(true);
    let report = within("run end", task)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let s = &report.score;
    println!("score: {}", s.one_line());
    assert_eq!((s.received, s.rejected), (10, 0));
    assert_eq!(s.by_source.get("GPS_INPUT"), Some(&5));
    assert!((s.horizontal_m.max() - 10.0).abs() < 1e-3);
    // GPS_INPUT's position is degE7 (≈ 1 cm): the exact ones score < 2 cm.
    assert!(s.horizontal_m.rms() > (50f64).sqrt() - 0.02);
    assert!(s.vertical_m.max() < 1e-3);
    assert!(s.attitude_deg.max() < 1e-4);
    assert!(report.sent.get("SCALED_IMU2").copied().unwrap_or(0) > 0);
}
