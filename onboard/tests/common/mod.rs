//! A fake autopilot for the end-to-end tests, built with mavins-link: it
//! announces itself as PX4 or ArduPilot, answers SET_MESSAGE_INTERVAL with
//! COMMAND_ACK (or refuses it, ArduPilot-style, and honours
//! REQUEST_DATA_STREAM instead), answers TIMESYNC (PX4 flavour), and streams
//! HIGHRES_IMU / RAW_IMU and GPS_RAW_INT computed exactly from an analytic
//! trajectory. Everything it sees is reported on a channel.
//!
//! Only 127.0.0.1, port 0; every wait is bounded by the caller's timeouts.

#![allow(dead_code, deprecated)]

use std::future::Future;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavins_core::geodesy::Geodetic;
use mavins_core::kinematics::analytic::CoordinatedCircle;
use mavins_core::kinematics::TruthModel;
use mavins_link::dialect::{
    self as apm, MavAutopilot, MavCmd, MavModeFlag, MavResult, MavState, MavType,
};
use mavins_link::{LinkOptions, LinkUrl, MavHeader, MavLink, MavMessage};
use tokio::sync::mpsc;

/// The onboard binary.
pub const BIN: &str = env!("CARGO_BIN_EXE_mavins-onboard");

/// Awaits `fut` for at most `limit`, panicking with `what` otherwise.
pub async fn within<T>(what: &str, limit: Duration, fut: impl Future<Output = T>) -> T {
    match tokio::time::timeout(limit, fut).await {
        Ok(v) => v,
        Err(_) => panic!("{what}: nothing within {limit:?}"),
    }
}

/// Which flight stack the fake pretends to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flavour {
    /// PX4: HIGHRES_IMU, accepts SET_MESSAGE_INTERVAL, answers TIMESYNC.
    Px4,
    /// ArduPilot: RAW_IMU (mG, mrad/s), refuses SET_MESSAGE_INTERVAL so that
    /// REQUEST_DATA_STREAM must be used, repeats every GPS_RAW_INT, no TIMESYNC.
    ArduPilot,
}

/// What the fake saw or did.
#[derive(Debug, Clone)]
pub enum Seen {
    /// A SET_MESSAGE_INTERVAL request (message id, interval µs).
    SetInterval { msg_id: u32, interval_us: f32 },
    /// A REQUEST_DATA_STREAM (stream id, rate Hz, start).
    DataStream {
        stream: u8,
        rate_hz: u16,
        start: bool,
    },
    /// The first GPS fix it sent (as the receiver reports it).
    FirstFix(Geodetic),
    /// An ODOMETRY, with the fake's trajectory time of its validity, s.
    Odometry { m: apm::ODOMETRY_DATA, t_s: f64 },
    /// A GPS_INPUT, with the trajectory time at reception, s.
    GpsInput { m: apm::GPS_INPUT_DATA, t_s: f64 },
    /// A PARAM_REQUEST_READ by name (ArduPilot answers its IMU filter
    /// cutoffs with 0: the fake's IMU values are not filtered).
    ParamRead(String),
    /// Any other message from the onboard program (header, message).
    Other(MavHeader, MavMessage),
}

/// The trajectory every test flies: a level 40 m circle at 10 m/s, flat
/// turn (no bank, so the specific force turns with the body and the
/// heading is observable), 30 m up, near Zurich.
pub fn truth() -> TruthModel<CoordinatedCircle> {
    TruthModel::new(
        CoordinatedCircle {
            radius_m: 40.0,
            speed_mps: 10.0,
            height_m: 30.0,
            bank_rad: 0.0,
        },
        Geodetic::from_degrees(47.3977, 8.5456, 450.0),
        true,
    )
}

/// Latency of the fake receiver's position, s.
pub const GPS_POS_LATENCY_S: f64 = 0.12;
/// Latency of the fake receiver's velocity, s.
pub const GPS_VEL_LATENCY_S: f64 = 0.15;

/// The autopilot's boot time when the test starts, µs (not zero, so the
/// offsets are non-trivial).
pub const BOOT_OFFSET_US: u64 = 37_000_000;

struct Stream {
    interval_us: u64,
    next_us: u64,
}

/// Starts the fake on `udpin:127.0.0.1:0`; returns the URL the onboard
/// program should use (`udpout:…`) and the channel of what it sees.
pub fn start_fake(flavour: Flavour) -> (String, mpsc::UnboundedReceiver<Seen>) {
    let url: LinkUrl = "udpin:127.0.0.1:0".parse().expect("url");
    let pending = MavLink::bind(&url, &LinkOptions::default()).expect("bind");
    let port = pending.local_addr().expect("bound").port();
    let (tx, rx) = mpsc::unbounded_channel();
    tokio::spawn(async move {
        let link = pending.connect().await.expect("udpin connect");
        run_fake(flavour, link, tx).await;
    });
    (format!("udpout:127.0.0.1:{port}"), rx)
}

fn ap_header() -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    }
}

async fn run_fake(flavour: Flavour, link: MavLink, tx: mpsc::UnboundedSender<Seen>) {
    let truth = truth();
    let start = Instant::now();
    let ap_us = |start: Instant| BOOT_OFFSET_US + start.elapsed().as_micros() as u64;
    let mut imu: Option<Stream> = None;
    let mut gps: Option<Stream> = None;
    let mut first_fix_sent = false;
    let mut next_hb_us = 0u64;
    // Onboard time → autopilot time, from the onboard's TIMESYNC requests.
    let mut onboard_minus_ap_us: Option<f64> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            r = link.try_recv() => {
                let Ok(Some((h, msg))) = r else { continue };
                let now = ap_us(start);
                match &msg {
                    MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                        let msg_id = c.param1 as u32;
                        let _ = tx.send(Seen::SetInterval { msg_id, interval_us: c.param2 });
                        let accept = flavour == Flavour::Px4;
                        let ack = MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
                            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                            result: if accept { MavResult::MAV_RESULT_ACCEPTED } else { MavResult::MAV_RESULT_DENIED },
                            target_system: h.system_id as u8,
                            target_component: h.component_id,
                            ..Default::default()
                        });
                        let _ = link.send(&ap_header(), &ack).await;
                        if accept && c.param2 > 0.0 {
                            let s = Some(Stream { interval_us: c.param2 as u64, next_us: now });
                            match msg_id { 105 | 27 => imu = s, 24 => gps = s, _ => {} }
                        }
                    }
                    MavMessage::REQUEST_DATA_STREAM(r) => {
                        let stream = r.req_stream_id as u8;
                        let _ = tx.send(Seen::DataStream { stream, rate_hz: r.req_message_rate, start: r.start_stop == 1 });
                        if flavour == Flavour::ArduPilot && r.start_stop == 1 && r.req_message_rate > 0 {
                            let s = Stream { interval_us: 1_000_000 / u64::from(r.req_message_rate), next_us: now };
                            match stream {
                                1 if imu.is_none() => imu = Some(s),
                                2 if gps.is_none() => gps = Some(s),
                                _ => {}
                            }
                        }
                    }
                    MavMessage::PARAM_REQUEST_READ(_) => {
                        if let Some((_, _, name)) = mavins_link::params::requested_name(&msg) {
                            // Unfiltered, with ArduPilot's default harmonic
                            // notch on (its details answer only then).
                            if flavour == Flavour::ArduPilot && name.starts_with("INS_") {
                                let index = u16::from(name == "INS_ACCEL_FILTER");
                                let value = match name.as_str() {
                                    "INS_HNTCH_ENABLE" => 1.0,
                                    "INS_HNTCH_FREQ" => 80.0,
                                    "INS_HNTCH_BW" | "INS_HNTCH_ATT" => 40.0,
                                    "INS_HNTCH_HMNCS" => 3.0,
                                    "INS_HNTCH_MODE" => 1.0,
                                    _ => 0.0,
                                };
                                if let Ok(v) = mavins_link::params::param_value(&name, value, index, 2) {
                                    let _ = link.send(&ap_header(), &v).await;
                                }
                            }
                            // PX4's integration on its 4 ms grid, bytewise.
                            if flavour == Flavour::Px4 && name == "IMU_INTEG_RATE" {
                                if let Ok(v) = mavins_link::params::param_value_int32_bytewise(&name, 250, 0, 1) {
                                    let _ = link.send(&ap_header(), &v).await;
                                }
                            }
                            let _ = tx.send(Seen::ParamRead(name));
                        }
                    }
                    MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                        onboard_minus_ap_us = Some(t.ts1 as f64 * 1e-3 - now as f64);
                        if flavour == Flavour::Px4 {
                            let reply = MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
                                tc1: (now * 1000) as i64,
                                ts1: t.ts1,
                                target_system: h.system_id as u8,
                                target_component: h.component_id,
                            });
                            let _ = link.send(&ap_header(), &reply).await;
                        }
                    }
                    MavMessage::ODOMETRY(o) => {
                        let ap_t = match onboard_minus_ap_us {
                            Some(d) => o.time_usec as f64 - d,
                            None => now as f64,
                        };
                        let _ = tx.send(Seen::Odometry { m: o.clone(), t_s: (ap_t - BOOT_OFFSET_US as f64) * 1e-6 });
                    }
                    MavMessage::GPS_INPUT(g) => {
                        let _ = tx.send(Seen::GpsInput { m: g.clone(), t_s: (now - BOOT_OFFSET_US) as f64 * 1e-6 });
                    }
                    _ => { let _ = tx.send(Seen::Other(h, msg.clone())); }
                }
            }
            _ = tick.tick() => {
                let now = ap_us(start);
                if now >= next_hb_us {
                    next_hb_us = now + 1_000_000;
                    let hb = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                        custom_mode: 0,
                        mavtype: MavType::MAV_TYPE_QUADROTOR,
                        autopilot: match flavour {
                            Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
                            Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                        },
                        base_mode: MavModeFlag::empty(),
                        system_status: MavState::MAV_STATE_ACTIVE,
                        mavlink_version: 3,
                    });
                    let _ = link.send(&ap_header(), &hb).await;
                }
                if let Some(s) = imu.as_mut() {
                    while s.next_us <= now {
                        let t = s.next_us;
                        s.next_us += s.interval_us;
                        let m = imu_message(flavour, &truth, t);
                        let _ = link.send(&ap_header(), &m).await;
                    }
                }
                if let Some(s) = gps.as_mut() {
                    while s.next_us <= now {
                        let t = s.next_us;
                        s.next_us += s.interval_us;
                        let (m, fix) = gps_message(flavour, &truth, t);
                        if !first_fix_sent {
                            first_fix_sent = true;
                            let _ = tx.send(Seen::FirstFix(fix));
                        }
                        let _ = link.send(&ap_header(), &m).await;
                        if flavour == Flavour::ArduPilot {
                            // ArduPilot repeats a GPS_RAW_INT with the same fix.
                            let _ = link.send(&ap_header(), &m).await;
                        }
                    }
                }
            }
        }
    }
}

fn imu_message(
    flavour: Flavour,
    truth: &TruthModel<CoordinatedCircle>,
    t_ap_us: u64,
) -> MavMessage {
    let s = truth.imu_sample(t_ap_us - BOOT_OFFSET_US);
    match flavour {
        Flavour::Px4 => MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
            time_usec: t_ap_us,
            xacc: s.accel_mps2.x as f32,
            yacc: s.accel_mps2.y as f32,
            zacc: s.accel_mps2.z as f32,
            xgyro: s.gyro_radps.x as f32,
            ygyro: s.gyro_radps.y as f32,
            zgyro: s.gyro_radps.z as f32,
            temperature: 35.0,
            fields_updated: apm::HighresImuUpdatedFlags::from_bits_truncate(0x1fff),
            id: 0,
            ..Default::default()
        }),
        Flavour::ArduPilot => {
            let mg = |a: f64| (a / 9.80665e-3).round() as i16;
            let mrad = |w: f64| (w * 1e3).round() as i16;
            MavMessage::RAW_IMU(apm::RAW_IMU_DATA {
                time_usec: t_ap_us,
                xacc: mg(s.accel_mps2.x),
                yacc: mg(s.accel_mps2.y),
                zacc: mg(s.accel_mps2.z),
                xgyro: mrad(s.gyro_radps.x),
                ygyro: mrad(s.gyro_radps.y),
                zgyro: mrad(s.gyro_radps.z),
                temperature: 3500,
                ..Default::default()
            })
        }
    }
}

fn gps_message(
    flavour: Flavour,
    truth: &TruthModel<CoordinatedCircle>,
    t_ap_us: u64,
) -> (MavMessage, Geodetic) {
    // ArduPilot stamps GPS_RAW_INT with the fix time in ms.
    let t_ap_us = match flavour {
        Flavour::ArduPilot => t_ap_us / 1000 * 1000,
        Flavour::Px4 => t_ap_us,
    };
    // A receiver's solution is older than the autopilot's time stamp: the
    // position by GPS_POS_LATENCY_S, the velocity by GPS_VEL_LATENCY_S.
    let t_s = (t_ap_us - BOOT_OFFSET_US) as f64 * 1e-6;
    let tr = truth.at(t_s - GPS_POS_LATENCY_S);
    let tv = truth.at(t_s - GPS_VEL_LATENCY_S);
    let lat = (tr.position.lat_rad.to_degrees() * 1e7).round() as i32;
    let lon = (tr.position.lon_rad.to_degrees() * 1e7).round() as i32;
    let alt = (tr.position.h_m * 1e3).round() as i32;
    let v = tv.vel_ned_mps;
    let speed = v.xy().norm();
    let cog = v.y.atan2(v.x).to_degrees().rem_euclid(360.0);
    let m = MavMessage::GPS_RAW_INT(apm::GPS_RAW_INT_DATA {
        time_usec: t_ap_us,
        lat,
        lon,
        alt,
        eph: 100,
        epv: 150,
        vel: (speed * 100.0).round() as u16,
        cog: (cog * 100.0).round() as u16 % 36000,
        fix_type: apm::GpsFixType::GPS_FIX_TYPE_3D_FIX,
        satellites_visible: 12,
        alt_ellipsoid: 0,
        h_acc: 1000,
        v_acc: 1500,
        vel_acc: 100,
        hdg_acc: 0,
        yaw: 0,
    });
    let fix = Geodetic {
        lat_rad: (f64::from(lat) * 1e-7).to_radians(),
        lon_rad: (f64::from(lon) * 1e-7).to_radians(),
        h_m: f64::from(alt) * 1e-3,
    };
    (m, fix)
}

/// A GCS on `udpin:127.0.0.1:0`: returns the URL for `--gcs` and the
/// channel of everything it receives.
pub fn start_gcs() -> (String, mpsc::UnboundedReceiver<(MavHeader, MavMessage)>) {
    let url: LinkUrl = "udpin:127.0.0.1:0".parse().expect("url");
    let pending = MavLink::bind(&url, &LinkOptions::default()).expect("bind");
    let port = pending.local_addr().expect("bound").port();
    let (tx, rx) = mpsc::unbounded_channel();
    tokio::spawn(async move {
        let link = pending.connect().await.expect("connect");
        loop {
            if let Ok(Some(m)) = link.try_recv().await {
                if tx.send(m).is_err() {
                    return;
                }
            }
        }
    });
    (format!("udpout:127.0.0.1:{port}"), rx)
}

/// A running `mavins-onboard` whose stderr is collected by a thread (so a
/// chatty child never blocks on a full pipe).
pub struct Onboard {
    /// The process.
    pub child: Child,
    stderr: Option<std::thread::JoinHandle<String>>,
}

/// Starts `mavins-onboard` with `args`, stderr captured.
pub fn spawn_onboard(args: &[&str]) -> Onboard {
    let mut child = Command::new(BIN)
        .args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start mavins-onboard");
    let stderr = child.stderr.take().map(|mut e| {
        std::thread::spawn(move || {
            use std::io::Read;
            let mut s = String::new();
            let _ = e.read_to_string(&mut s);
            s
        })
    });
    Onboard { child, stderr }
}

/// Sends SIGTERM (or SIGKILL) to the child by pid with the system's `kill`.
pub fn signal(o: &Onboard, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &o.child.id().to_string()])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(ok, "kill {sig} failed");
}

/// Waits (bounded) for the child to exit; returns its stderr.
pub async fn wait_exit(mut o: Onboard, limit: Duration) -> (std::process::ExitStatus, String) {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(st) = o.child.try_wait().expect("try_wait") {
            let err = o
                .stderr
                .take()
                .map(|h| h.join().unwrap_or_default())
                .unwrap_or_default();
            return (st, err);
        }
        if Instant::now() > deadline {
            let _ = o.child.kill();
            panic!("mavins-onboard did not exit within {limit:?}");
        }
        // Polling an exit status is not synchronisation by sleep: the
        // condition is checked, the interval only paces the check.
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// A configuration file for runs against the fake's circle: the output gate
/// does not wait for the heading. In a steady turn a body-x accelerometer
/// bias is indistinguishable from a heading error, so the filter's heading
/// 1σ stays near 5° (its error is below 2°), above the 3° the gate waits
/// for by default (`output.wait_for_heading`, tested in
/// `onboard/src/outputs.rs` and by the simulator's demo). Returns the path.
pub fn circle_config(name: &str) -> String {
    let path = std::env::temp_dir().join(format!("mavins-{}-{name}.toml", std::process::id()));
    std::fs::write(&path, "[output]\nwait_for_heading = false\n").expect("write config");
    path.to_string_lossy().into_owned()
}
