//! `mavins-onboard bench`: the live program's latency, CPU and memory,
//! measured from outside over UDP loopback.
//!
//! The bench starts the program itself as a child process (`mavins-onboard
//! run --autopilot udpout:127.0.0.1:PORT --output odometry`) and plays a PX4
//! on that port from one thread: HEARTBEAT at 1 Hz, HIGHRES_IMU at
//! `imu_hz` (default 1 kHz) and GPS_RAW_INT at `gps_hz` (10 Hz) computed
//! exactly from a 40 m / 10 m/s circle, TIMESYNC answers (so the program maps
//! our time stamps with TIMESYNC, as with PX4) and its own TIMESYNC requests
//! (to learn the program's clock).
//!
//! - **Latency**: each HIGHRES_IMU's `time_usec` is our clock at the moment
//!   it is sent. An ODOMETRY carries the time of validity of the IMU sample
//!   that produced it, in the program's time base; mapped back with the
//!   clock offset we measured (best-RTT TIMESYNC) it names the IMU message
//!   that triggered it (nearest send stamp; the residual is reported and
//!   must stay well under half an IMU period). Latency = ODOMETRY receive
//!   time − that IMU's send time: IMU message in → estimate message out,
//!   two loopback hops included.
//! - **Baseline** (same run, before the program starts): the round trip of
//!   a HIGHRES_IMU-sized datagram through a trivial UDP echo thread.
//! - **CPU**: the child's `utime + stime` from `/proc/PID/stat` over the
//!   measurement window, as % of one core; ours (the feeder) likewise.
//! - **Memory**: the child's `VmRSS` and `VmHWM` from `/proc/PID/status` at
//!   the end of the window.
//!
//! Linux only (`/proc`); everything on 127.0.0.1, every wait bounded.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavins_core::geodesy::Geodetic;
use mavins_core::kinematics::analytic::CoordinatedCircle;
use mavins_core::kinematics::TruthModel;
use mavins_link::dialect::{self as apm, MavAutopilot, MavModeFlag, MavState, MavType};
use mavins_link::frame::encode_frame;
use mavins_link::{FrameParser, MavHeader, MavMessage};
use serde::Serialize;

/// The autopilot's clock at bench start, µs (non-zero, like a booted PX4).
const BOOT_US: u64 = 37_000_000;
/// GPS position / velocity latency of the simulated receiver, s.
const GPS_LATENCY_S: f64 = 0.12;

/// Why the bench could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A socket operation failed.
    #[error("bench socket: {0}")]
    Io(#[from] std::io::Error),
    /// The program could not be started or did not behave.
    #[error("bench: {0}")]
    Program(String),
}

/// Settings of a bench run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The `mavins-onboard` binary to measure.
    pub program: PathBuf,
    /// IMU message rate, Hz.
    pub imu_hz: f64,
    /// GPS message rate, Hz.
    pub gps_hz: f64,
    /// ODOMETRY rate asked of the program (`output.rate_hz`), Hz.
    pub output_hz: f64,
    /// Length of the measurement window, s.
    pub seconds: f64,
    /// Longest wait for the first ODOMETRY (alignment), s.
    pub align_timeout_s: f64,
    /// The program's `link.rx_batch_ms` (receive pacing; 0 = off), ms.
    pub rx_batch_ms: f64,
    /// The program's virtual outages (`[outage_calibration]`, on by
    /// default): off sets `horizon_s = 0`.
    pub outage_calibration: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            program: PathBuf::from("mavins-onboard"),
            imu_hz: 1000.0,
            gps_hz: 10.0,
            output_hz: 50.0,
            seconds: 20.0,
            align_timeout_s: 60.0,
            rx_batch_ms: crate::config::LinkConfig::default().rx_batch_ms,
            outage_calibration: true,
        }
    }
}

/// Percentiles of a set of durations, µs.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub n: usize,
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles of `v` (sorted in place).
    pub fn of(v: &mut [f64]) -> Self {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| -> f64 {
            if v.is_empty() {
                return f64::NAN;
            }
            let k = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
            v[k - 1]
        };
        Self {
            n: v.len(),
            p50_us: q(0.50),
            p90_us: q(0.90),
            p99_us: q(0.99),
            max_us: q(1.0),
        }
    }
}

/// What the bench measured (printed as JSON).
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// IMU rate fed, Hz (measured over the window).
    pub imu_hz: f64,
    /// The program's receive pacing (`link.rx_batch_ms`), ms.
    pub rx_batch_ms: f64,
    /// The program's virtual outages ran (`[outage_calibration]`).
    pub outage_calibration: bool,
    /// GPS rate fed, Hz.
    pub gps_hz: f64,
    /// Window length, s.
    pub window_s: f64,
    /// Time from start to the first ODOMETRY, s.
    pub first_estimate_after_s: f64,
    /// IMU message in → ODOMETRY out.
    pub latency: Percentiles,
    /// Round trip of the same datagram size through a bare UDP echo thread.
    pub baseline_udp_echo: Percentiles,
    /// `latency.p50 / baseline.p50` and `latency.p99 / baseline.p99`.
    pub latency_vs_baseline: [f64; 2],
    /// |mapped ODOMETRY time − matched IMU send stamp| (matching quality), µs.
    pub match_residual: Percentiles,
    /// ODOMETRY messages in the window.
    pub estimates: usize,
    /// ODOMETRY messages that matched no IMU within half an IMU period.
    pub unmatched: usize,
    /// Clock offset (program − feeder) from the best TIMESYNC, µs, and that RTT, µs.
    pub clock_offset_us: f64,
    /// RTT of the TIMESYNC the offset came from, µs.
    pub clock_offset_rtt_us: f64,
    /// The program's CPU over the window, % of one core.
    pub cpu_percent_of_one_core: f64,
    /// The feeder's (this process's) CPU over the window, % of one core.
    pub feeder_cpu_percent: f64,
    /// The program's resident memory at the end of the window, MiB.
    pub rss_mib: f64,
    /// Its peak resident memory, MiB.
    pub hwm_mib: f64,
    /// Targets: p99 < 1 ms, CPU < 2 % of one core, RSS < 32 MiB.
    pub targets_met: bool,
}

fn clk_tck() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse::<f64>().ok())
        .unwrap_or(100.0)
}

/// utime + stime of `pid` ("self" for us) in clock ticks.
fn cpu_ticks(pid: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may contain spaces) in parentheses.
    let rest = &text[text.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // rest[0] is field 3 (state); utime is field 14, stime 15.
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// (VmRSS, VmHWM) of `pid`, KiB.
fn memory_kib(pid: &str) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<u64> {
        text.lines()
            .find(|l| l.starts_with(name))?
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

fn truth() -> TruthModel<CoordinatedCircle> {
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

fn ap_header(seq: &mut u8) -> MavHeader {
    *seq = seq.wrapping_add(1);
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: *seq,
    }
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn highres_imu(truth: &TruthModel<CoordinatedCircle>, t_us: u64) -> MavMessage {
    let s = truth.imu_sample(t_us - BOOT_US);
    MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
        time_usec: t_us,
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
    })
}

fn gps_raw_int(truth: &TruthModel<CoordinatedCircle>, t_us: u64) -> MavMessage {
    let tr = truth.at((t_us - BOOT_US) as f64 * 1e-6 - GPS_LATENCY_S);
    let v = tr.vel_ned_mps;
    let cog = v.y.atan2(v.x).to_degrees().rem_euclid(360.0);
    MavMessage::GPS_RAW_INT(apm::GPS_RAW_INT_DATA {
        time_usec: t_us,
        lat: (tr.position.lat_rad.to_degrees() * 1e7).round() as i32,
        lon: (tr.position.lon_rad.to_degrees() * 1e7).round() as i32,
        alt: (tr.position.h_m * 1e3).round() as i32,
        eph: 100,
        epv: 150,
        vel: (v.xy().norm() * 100.0).round() as u16,
        cog: (cog * 100.0).round() as u16 % 36000,
        fix_type: apm::GpsFixType::GPS_FIX_TYPE_3D_FIX,
        satellites_visible: 12,
        h_acc: 1000,
        v_acc: 1500,
        vel_acc: 100,
        ..Default::default()
    })
}

/// Round trips of `n` datagrams of `len` bytes through an echo thread, µs.
fn udp_echo_baseline(n: usize, len: usize) -> Result<Vec<f64>, BenchError> {
    let echo = UdpSocket::bind("127.0.0.1:0")?;
    let echo_addr = echo.local_addr()?;
    echo.set_read_timeout(Some(Duration::from_secs(2)))?;
    let handle = std::thread::spawn(move || {
        let mut buf = [0u8; 512];
        loop {
            match echo.recv_from(&mut buf) {
                Ok((1, _)) => return, // stop marker
                Ok((k, from)) => {
                    let _ = echo.send_to(&buf[..k], from);
                }
                // A stop/continue of the process interrupts a timed recv
                // (signal(7)); that is not the end of the stream.
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => return,
            }
        }
    });
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(Duration::from_secs(1)))?;
    let payload = vec![0x5au8; len];
    let mut buf = [0u8; 512];
    let mut rtts = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = Instant::now();
        sock.send_to(&payload, echo_addr)?;
        if sock.recv_from(&mut buf).is_ok() {
            rtts.push(t0.elapsed().as_secs_f64() * 1e6);
        }
        // Same pacing as the IMU stream.
        std::thread::sleep(Duration::from_micros(900));
    }
    let _ = sock.send_to(&[0u8], echo_addr);
    let _ = handle.join();
    Ok(rtts)
}

/// What the receiver thread reports.
enum Rx {
    /// The program's address (from any datagram).
    Peer(SocketAddr),
    /// An ODOMETRY: our receive time, its `time_usec`.
    Odometry(u64, u64),
    /// A TIMESYNC round trip of ours: offset (program − us), RTT, µs.
    Offset(f64, f64),
}

/// Tells the receiver thread to stop, however `run_bench` returns.
struct StopOnDrop(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Runs the bench; see the [module documentation](self).
pub fn run_bench(opts: &BenchOptions) -> Result<BenchReport, BenchError> {
    let imu_len = encode_frame(&MavHeader::default(), &highres_imu(&truth(), BOOT_US)).len();
    let mut baseline = udp_echo_baseline(2000, imu_len)?;
    let baseline = Percentiles::of(&mut baseline);

    let sock = UdpSocket::bind("127.0.0.1:0")?;
    let port = sock.local_addr()?.port();
    let cfg_path = std::env::temp_dir().join(format!("mavins-bench-{}.toml", std::process::id()));
    std::fs::write(
        &cfg_path,
        format!(
            "[output]\nmode = \"odometry\"\nrate_hz = {}\nwait_for_heading = false\n\
             [streams]\nrequest_streams = false\n\
             [link]\nrx_batch_ms = {}\n",
            opts.output_hz, opts.rx_batch_ms
        ) + if opts.outage_calibration {
            ""
        } else {
            "[outage_calibration]\nhorizon_s = 0.0\n"
        },
    )?;
    let run_for = opts.align_timeout_s + opts.seconds + 30.0;
    let child = Command::new(&opts.program)
        .args(["run", "--autopilot", &format!("udpout:127.0.0.1:{port}")])
        .arg("--config")
        .arg(&cfg_path)
        .args(["--run-for", &format!("{run_for}")])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| {
            BenchError::Program(format!("cannot start {}: {e}", opts.program.display()))
        })?;
    let child = ChildGuard(child);
    let pid = child.0.id().to_string();

    let truth = truth();
    let start = Instant::now();
    let now_us = move || BOOT_US + start.elapsed().as_micros() as u64;
    // A receiver thread time-stamps every datagram as it arrives (blocking
    // receive, so the stamp does not wait for the sender's next wake-up) and
    // answers the program's TIMESYNC requests.
    let (ev_tx, ev_rx) = std::sync::mpsc::channel::<Rx>();
    let rx_sock = sock.try_clone()?;
    rx_sock.set_nonblocking(false)?;
    rx_sock.set_read_timeout(Some(Duration::from_millis(200)))?;
    let stop = StopOnDrop(std::sync::Arc::new(std::sync::atomic::AtomicBool::new(
        false,
    )));
    let stop_rx = stop.0.clone();
    let receiver = std::thread::spawn(move || {
        let mut parser = FrameParser::new();
        let mut buf = [0u8; 2048];
        let mut seq = 100u8;
        while !stop_rx.load(std::sync::atomic::Ordering::Relaxed) {
            let Ok((n, from)) = rx_sock.recv_from(&mut buf) else {
                continue;
            };
            let t_rx = now_us();
            let _ = ev_tx.send(Rx::Peer(from));
            parser.push(&buf[..n]);
            while let Some((h, msg)) = parser.next_message() {
                match msg {
                    MavMessage::ODOMETRY(o) => {
                        let _ = ev_tx.send(Rx::Odometry(t_rx, o.time_usec));
                    }
                    MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                        let reply = MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
                            tc1: (t_rx * 1000) as i64,
                            ts1: t.ts1,
                            target_system: h.system_id as u8,
                            target_component: h.component_id,
                        });
                        let _ = rx_sock.send_to(&encode_frame(&ap_header(&mut seq), &reply), from);
                    }
                    MavMessage::TIMESYNC(t) if t.ts1 > 0 && t.tc1 > 0 => {
                        // Answer to our request: ts1 = our send time, ns.
                        let sent = t.ts1 as f64 * 1e-3;
                        let rtt = t_rx as f64 - sent;
                        let offset = t.tc1 as f64 * 1e-3 - 0.5 * (sent + t_rx as f64);
                        if rtt >= 0.0 {
                            let _ = ev_tx.send(Rx::Offset(offset, rtt));
                        }
                    }
                    _ => {}
                }
            }
        }
    });
    let mut peer: Option<SocketAddr> = None;
    let mut seq = 0u8;
    let imu_period_us = (1e6 / opts.imu_hz.max(1.0)) as u64;
    let gps_period_us = (1e6 / opts.gps_hz.max(0.1)) as u64;
    let (mut next_imu, mut next_gps, mut next_hb, mut next_ts) = (0u64, 0u64, 0u64, 0u64);
    let mut imu_sent: Vec<u64> = Vec::with_capacity(200_000);
    let mut gps_sent = 0usize;
    // (receive time, ODOMETRY time_usec), our clock / program clock, µs.
    let mut odometry: Vec<(u64, u64)> = Vec::new();
    let mut best_offset: Option<(f64, f64)> = None; // (offset µs, rtt µs)
    let mut window: Option<(u64, u64, Instant, u64, u64)> = None; // start, end, wall, child ticks, own ticks
    let align_deadline = BOOT_US + (opts.align_timeout_s * 1e6) as u64;
    let tck = clk_tck();
    let measured = loop {
        for ev in ev_rx.try_iter() {
            match ev {
                Rx::Peer(a) => peer = Some(a),
                Rx::Odometry(rx, t) => odometry.push((rx, t)),
                Rx::Offset(o, rtt) => {
                    if best_offset.is_none_or(|(_, r)| rtt < r) {
                        best_offset = Some((o, rtt));
                    }
                }
            }
        }
        let now = now_us();
        if let Some(to) = peer {
            if now >= next_hb {
                next_hb = now + 1_000_000;
                sock.send_to(&encode_frame(&ap_header(&mut seq), &heartbeat()), to)?;
            }
            if now >= next_ts {
                next_ts = now + 100_000;
                let req = MavMessage::TIMESYNC(apm::TIMESYNC_DATA {
                    tc1: 0,
                    ts1: (now * 1000) as i64,
                    target_system: 1,
                    target_component: 191,
                });
                sock.send_to(&encode_frame(&ap_header(&mut seq), &req), to)?;
            }
            if now >= next_gps {
                next_gps = next_gps.max(now.saturating_sub(gps_period_us)) + gps_period_us;
                sock.send_to(
                    &encode_frame(&ap_header(&mut seq), &gps_raw_int(&truth, now)),
                    to,
                )?;
                gps_sent += 1;
            }
            if now >= next_imu {
                next_imu = next_imu.max(now.saturating_sub(imu_period_us)) + imu_period_us;
                let t = now_us();
                sock.send_to(
                    &encode_frame(&ap_header(&mut seq), &highres_imu(&truth, t)),
                    to,
                )?;
                imu_sent.push(t);
            }
        }
        let first_estimate_us = odometry.first().map(|&(rx, _)| rx);
        match (first_estimate_us, window) {
            (None, _) if now > align_deadline => {
                return Err(BenchError::Program(format!(
                    "no ODOMETRY within {} s (is the program aligning? {} IMU sent)",
                    opts.align_timeout_s,
                    imu_sent.len()
                )));
            }
            (Some(first), None) if now >= first + 2_000_000 => {
                let child_ticks = cpu_ticks(&pid).ok_or_else(|| {
                    BenchError::Program("the program exited during the bench".into())
                })?;
                let own = cpu_ticks("self").unwrap_or(0);
                window = Some((
                    now,
                    now + (opts.seconds * 1e6) as u64,
                    Instant::now(),
                    child_ticks,
                    own,
                ));
            }
            (_, Some((_, end, wall, ticks0, own0))) if now >= end => {
                let ticks1 = cpu_ticks(&pid).ok_or_else(|| {
                    BenchError::Program("the program exited during the bench".into())
                })?;
                let own1 = cpu_ticks("self").unwrap_or(0);
                let wall_s = wall.elapsed().as_secs_f64();
                let (rss, hwm) = memory_kib(&pid).unwrap_or((0, 0));
                break (
                    100.0 * ticks1.saturating_sub(ticks0) as f64 / tck / wall_s,
                    100.0 * own1.saturating_sub(own0) as f64 / tck / wall_s,
                    rss as f64 / 1024.0,
                    hwm as f64 / 1024.0,
                );
            }
            _ => {}
        }
        // Sleep until the next send (the kernel wakes us within ~0.1 ms).
        let next = next_imu.min(next_gps).min(next_hb).min(next_ts);
        let now = now_us();
        if peer.is_none() {
            std::thread::sleep(Duration::from_micros(200));
        } else if next > now + 50 {
            std::thread::sleep(Duration::from_micros((next - now - 50).min(1000)));
        }
    };
    drop(stop);
    let _ = receiver.join();
    for ev in ev_rx.try_iter() {
        if let Rx::Odometry(rx, t) = ev {
            odometry.push((rx, t));
        }
    }
    let first_estimate_us = odometry.first().map(|&(rx, _)| rx);
    let _ = std::fs::remove_file(&cfg_path);
    drop(child);
    let (cpu, own_cpu, rss, hwm) = measured;
    let Some((w0, w1, _, _, _)) = window else {
        return Err(BenchError::Program("no window".into()));
    };
    let (offset, offset_rtt) =
        best_offset.ok_or_else(|| BenchError::Program("no TIMESYNC answer".into()))?;
    let mut lat = Vec::new();
    let mut resid = Vec::new();
    let mut unmatched = 0usize;
    let half = imu_period_us as f64 / 2.0;
    let in_window: Vec<&(u64, u64)> = odometry
        .iter()
        .filter(|(rx, _)| *rx >= w0 && *rx < w1)
        .collect();
    for &&(rx, t_odo) in &in_window {
        let t_imu = t_odo as f64 - offset;
        let k = imu_sent.partition_point(|&s| (s as f64) < t_imu);
        let best = [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter_map(|i| imu_sent.get(i))
            .min_by(|a, b| {
                (**a as f64 - t_imu)
                    .abs()
                    .total_cmp(&(**b as f64 - t_imu).abs())
            });
        match best {
            Some(&s) if (s as f64 - t_imu).abs() < half && rx >= s => {
                resid.push((s as f64 - t_imu).abs());
                lat.push((rx - s) as f64);
            }
            _ => unmatched += 1,
        }
    }
    let window_s = (w1 - w0) as f64 * 1e-6;
    let imu_in_window = imu_sent.iter().filter(|&&s| s >= w0 && s < w1).count();
    let latency = Percentiles::of(&mut lat);
    let report = BenchReport {
        imu_hz: imu_in_window as f64 / window_s,
        rx_batch_ms: opts.rx_batch_ms,
        outage_calibration: opts.outage_calibration,
        gps_hz: gps_sent as f64 / ((now_us() - BOOT_US) as f64 * 1e-6),
        window_s,
        first_estimate_after_s: first_estimate_us.map_or(f64::NAN, |t| (t - BOOT_US) as f64 * 1e-6),
        latency,
        baseline_udp_echo: baseline,
        latency_vs_baseline: [
            latency.p50_us / baseline.p50_us,
            latency.p99_us / baseline.p99_us,
        ],
        match_residual: Percentiles::of(&mut resid),
        estimates: in_window.len(),
        unmatched,
        clock_offset_us: offset,
        clock_offset_rtt_us: offset_rtt,
        cpu_percent_of_one_core: cpu,
        feeder_cpu_percent: own_cpu,
        rss_mib: rss,
        hwm_mib: hwm,
        targets_met: latency.p99_us < 1000.0 && cpu < 2.0 && rss < 32.0,
    };
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        let p = Percentiles::of(&mut v);
        assert_eq!(
            (p.n, p.p50_us, p.p90_us, p.p99_us, p.max_us),
            (100, 50.0, 90.0, 99.0, 100.0)
        );
        let p = Percentiles::of(&mut []);
        assert!(p.p50_us.is_nan());
    }

    #[test]
    fn reads_our_own_cpu_and_memory() {
        let t = cpu_ticks("self").expect("/proc/self/stat");
        let (rss, hwm) = memory_kib("self").expect("/proc/self/status");
        assert!(rss > 0 && hwm >= rss, "{rss} {hwm}");
        // Burn about 0.2 s of CPU: the tick count must move.
        let start = Instant::now();
        let mut x = 0u64;
        while start.elapsed() < Duration::from_millis(200) {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        assert!(x != 1);
        assert!(cpu_ticks("self").expect("stat") > t);
    }
}
