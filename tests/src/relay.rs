//! An impairing UDP relay between an autopilot (the simulator) and the
//! onboard program, for end-to-end robustness tests on 127.0.0.1.
//!
//! ```text
//! mavins-sim --udpout--> [autopilot side]  relay  [onboard side] --> mavins-onboard udpin
//!            <---------------------------         <------------------
//! ```
//!
//! Both directions lose, duplicate and reorder datagrams at the configured
//! rates (seeded, so a run is reproducible up to the programs' own timing).
//! Towards the onboard program the relay also corrupts content — NaN
//! accelerations in HIGHRES_IMU, stale datagrams replayed seconds later (the
//! autopilot's timestamps jump back) — and can cut the link for a while.
//! Towards the autopilot it watches what the onboard program sends:
//! every ODOMETRY (checked for non-finite fields) and every STATUSTEXT.
//!
//! Content is read with mavins-link's frame parser and rewritten with its
//! encoder, so every injected frame has a valid CRC: the corruption reaches
//! the decoder, not just the checksum.

use mavins_link::{frame::encode_frame, FrameParser, MavMessage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the relay does to the traffic. Times are measured from the relay's
/// start, s.
#[derive(Debug, Clone)]
pub struct Impairments {
    /// Probability that a datagram is dropped, each direction.
    pub loss: f64,
    /// Probability that a forwarded datagram is sent twice.
    pub duplicate: f64,
    /// Probability that a datagram is held back and sent after the next one.
    pub reorder: f64,
    /// Every `nan_imu_every`-th HIGHRES_IMU towards the onboard program gets
    /// NaN accelerations (0: never).
    pub nan_imu_every: u32,
    /// Every this many seconds, replay a burst of datagrams captured about
    /// `stale_age_s` earlier (timestamps jump back). 0: never.
    pub stale_every_s: f64,
    /// Age of the replayed datagrams, s.
    pub stale_age_s: f64,
    /// Datagrams per stale burst.
    pub stale_burst: usize,
    /// Drop everything, both directions, during `[start, start + len)`.
    pub cut: Option<(f64, f64)>,
    /// Re-send every frame from the autopilot signed (MAVLink 2) with this
    /// key — a wrong one, to play an autopilot whose signature the onboard
    /// program must refuse.
    pub sign_from_autopilot: Option<[u8; 32]>,
    /// Seed of the impairment decisions.
    pub seed: u64,
}

impl Default for Impairments {
    /// A clean relay.
    fn default() -> Self {
        Self {
            loss: 0.0,
            duplicate: 0.0,
            reorder: 0.0,
            nan_imu_every: 0,
            stale_every_s: 0.0,
            stale_age_s: 2.0,
            stale_burst: 5,
            cut: None,
            sign_from_autopilot: None,
            seed: 1,
        }
    }
}

/// One ODOMETRY the onboard program sent, as the relay saw it.
#[derive(Debug, Clone, Copy)]
pub struct SeenOdometry {
    /// Relay time, s.
    pub at_s: f64,
    /// All position, attitude, velocity and covariance fields finite
    /// (covariance entries may be NaN only where MAVLink means "unknown":
    /// the first element).
    pub finite: bool,
    /// ODOMETRY `reset_counter`.
    pub reset_counter: u8,
}

/// What happened, per direction and in total.
#[derive(Debug, Clone, Default)]
pub struct RelayReport {
    /// Datagrams received from the autopilot side.
    pub from_autopilot: u64,
    /// Datagrams received from the onboard side.
    pub from_onboard: u64,
    /// Datagrams dropped by `loss` (both directions).
    pub dropped: u64,
    /// Datagrams dropped by the cut (both directions).
    pub cut_dropped: u64,
    /// Datagrams sent twice.
    pub duplicated: u64,
    /// Datagrams sent out of order.
    pub reordered: u64,
    /// HIGHRES_IMU frames rewritten with NaN accelerations.
    pub nan_injected: u64,
    /// Stale datagrams replayed.
    pub stale_injected: u64,
    /// ODOMETRY from the onboard program.
    pub odometry: Vec<SeenOdometry>,
    /// STATUSTEXT from the onboard program: relay time, s, and text.
    pub statustext: Vec<(f64, String)>,
    /// SET_POSITION_TARGET_GLOBAL_INT from the onboard program: relay time, s.
    pub setpoints: Vec<f64>,
    /// SET_ATTITUDE_TARGET from the onboard program, as ArduPlane reads it
    /// ([`mavins_link::plane_guided::decode_forced_attitude`]): relay time,
    /// s, and the forced roll, deg (NaN: none forced or invalid).
    pub bank_targets: Vec<(f64, f64)>,
    /// The autopilot's ATTITUDE: relay time, s, roll and yaw, deg.
    pub autopilot_attitude: Vec<(f64, f64, f64)>,
    /// The autopilot's VFR_HUD: relay time, s, and airspeed, m/s.
    pub autopilot_airspeed: Vec<(f64, f64)>,
    /// MAV_CMD_GUIDED_CHANGE_SPEED from the onboard program, as ArduPlane
    /// reads it: relay time, s, airspeed, m/s, and slew rate, m/s² (NaN:
    /// invalid).
    pub airspeed_targets: Vec<(f64, f64, f64)>,
    /// The autopilot's COMMAND_ACKs of MAV_CMD_GUIDED_CHANGE_SPEED: relay
    /// time, s, and the result.
    pub airspeed_acks: Vec<(f64, mavins_link::dialect::MavResult)>,
    /// Each SET_POSITION_TARGET_GLOBAL_INT from the onboard program as
    /// sent: relay time, s, `type_mask` bits, its NED velocity, m/s, and
    /// yaw, rad.
    pub setpoint_details: Vec<(f64, u16, [f32; 3], f32)>,
    /// MAV_CMD_DO_SET_MODE from the onboard program: relay time, s, and
    /// param2 (the ArduPilot mode number, the PX4 main mode).
    pub mode_commands: Vec<(f64, f32)>,
    /// The autopilot's HEARTBEAT `custom_mode` each time it changed, with
    /// the armed flag: relay time, s.
    pub autopilot_modes: Vec<(f64, u32, bool)>,
}

/// A running relay; [`Relay::stop`] ends it and returns the report.
pub struct Relay {
    autopilot_port: u16,
    ap_sock: UdpSocket,
    autopilot_addr: Arc<Mutex<Option<SocketAddr>>>,
    stop: Arc<AtomicBool>,
    report: Arc<Mutex<RelayReport>>,
    threads: Vec<JoinHandle<()>>,
}

impl Relay {
    /// Starts a relay that listens for the autopilot on an ephemeral
    /// 127.0.0.1 port ([`Relay::autopilot_port`]) and forwards to the
    /// onboard program's `udpin` at `onboard`.
    pub fn start(onboard: SocketAddr, imp: Impairments) -> io::Result<Self> {
        let ap_sock = UdpSocket::bind("127.0.0.1:0")?;
        let ob_sock = UdpSocket::bind("127.0.0.1:0")?;
        ob_sock.connect(onboard)?;
        let tick = Duration::from_millis(5);
        ap_sock.set_read_timeout(Some(tick))?;
        ob_sock.set_read_timeout(Some(tick))?;
        let autopilot_port = ap_sock.local_addr()?.port();
        let stop = Arc::new(AtomicBool::new(false));
        let report = Arc::new(Mutex::new(RelayReport::default()));
        let autopilot_addr: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
        let started = Instant::now();

        let down = {
            let (ap, ob) = (ap_sock.try_clone()?, ob_sock.try_clone()?);
            let (stop, report, addr, imp) = (
                stop.clone(),
                report.clone(),
                autopilot_addr.clone(),
                imp.clone(),
            );
            std::thread::spawn(move || {
                to_onboard(&ap, &ob, &imp, started, &stop, &report, &addr);
            })
        };
        let inject = ap_sock.try_clone()?;
        let up = {
            let (stop, report, addr) = (stop.clone(), report.clone(), autopilot_addr.clone());
            let imp = Impairments {
                seed: imp.seed ^ 0x5eed,
                ..imp
            };
            std::thread::spawn(move || {
                to_autopilot(&ap_sock, &ob_sock, &imp, started, &stop, &report, &addr);
            })
        };
        Ok(Self {
            autopilot_port,
            ap_sock: inject,
            autopilot_addr,
            stop,
            report,
            threads: vec![down, up],
        })
    }

    /// The 127.0.0.1 port the autopilot (simulator) should send to.
    pub fn autopilot_port(&self) -> u16 {
        self.autopilot_port
    }

    /// Sends `msg` (from a GCS with system id 255) to the autopilot, as a
    /// pilot's ground station would: false when the autopilot has not been
    /// heard yet.
    pub fn send_to_autopilot(&self, msg: &MavMessage) -> bool {
        let header = mavins_link::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let dest = self.autopilot_addr.lock().ok().and_then(|a| *a);
        match dest {
            Some(d) => self.ap_sock.send_to(&encode_frame(&header, msg), d).is_ok(),
            None => false,
        }
    }

    /// What happened so far (the relay keeps running).
    pub fn report_now(&self) -> RelayReport {
        let report = self.report.lock().map(|r| r.clone());
        report.unwrap_or_default()
    }

    /// Stops both directions and returns what happened.
    pub fn stop(self) -> RelayReport {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads {
            let _ = t.join();
        }
        let report = self.report.lock().map(|r| r.clone());
        report.unwrap_or_default()
    }
}

/// Loss, duplication, reordering and the cut, shared by both directions.
struct Shaper {
    rng: ChaCha8Rng,
    held: Option<Vec<u8>>,
}

enum Fate {
    Cut,
    Lost,
    Send(Vec<Vec<u8>>, bool, bool),
}

impl Shaper {
    fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            held: None,
        }
    }

    /// What to send now for `datagram` arriving at relay time `t_s`.
    fn shape(&mut self, imp: &Impairments, t_s: f64, datagram: Vec<u8>) -> Fate {
        if imp
            .cut
            .is_some_and(|(start, len)| t_s >= start && t_s < start + len)
        {
            self.held = None;
            return Fate::Cut;
        }
        if self.rng.random::<f64>() < imp.loss {
            return Fate::Lost;
        }
        let mut out = Vec::with_capacity(3);
        let mut reordered = false;
        if self.held.is_none() && self.rng.random::<f64>() < imp.reorder {
            self.held = Some(datagram);
        } else {
            out.push(datagram);
            if let Some(h) = self.held.take() {
                out.push(h);
                reordered = true;
            }
        }
        let duplicated = !out.is_empty() && self.rng.random::<f64>() < imp.duplicate;
        if duplicated {
            out.push(out[0].clone());
        }
        Fate::Send(out, duplicated, reordered)
    }
}

fn account(report: &Mutex<RelayReport>, fate: &Fate) {
    if let Ok(mut r) = report.lock() {
        match fate {
            Fate::Cut => r.cut_dropped += 1,
            Fate::Lost => r.dropped += 1,
            Fate::Send(_, dup, reo) => {
                r.duplicated += u64::from(*dup);
                r.reordered += u64::from(*reo);
            }
        }
    }
}

/// Autopilot → onboard: shape, corrupt, replay stale datagrams.
fn to_onboard(
    ap: &UdpSocket,
    ob: &UdpSocket,
    imp: &Impairments,
    started: Instant,
    stop: &AtomicBool,
    report: &Mutex<RelayReport>,
    autopilot_addr: &Mutex<Option<SocketAddr>>,
) {
    let mut shaper = Shaper::new(imp.seed);
    let mut buf = vec![0u8; 65_536];
    let mut imu_count = 0u32;
    let signer = imp.sign_from_autopilot.map(|k| {
        mavins_link::signing::Signer::new(&mavins_link::signing::SigningKey::from_bytes(k), 1)
    });
    // Recent datagrams with their relay time, for stale replays.
    let mut history: VecDeque<(f64, Vec<u8>)> = VecDeque::new();
    let mut next_stale_s = imp.stale_every_s;
    while !stop.load(Ordering::Relaxed) {
        let (n, from) = match ap.recv_from(&mut buf) {
            Ok(x) => x,
            Err(_) => continue,
        };
        let t_s = started.elapsed().as_secs_f64();
        if let Ok(mut a) = autopilot_addr.lock() {
            *a = Some(from);
        }
        let mut datagram = buf[..n].to_vec();
        if imp.nan_imu_every > 0 {
            let (rewritten, nans) = poison_imu(&datagram, &mut imu_count, imp.nan_imu_every);
            if nans > 0 {
                datagram = rewritten;
                if let Ok(mut r) = report.lock() {
                    r.nan_injected += nans;
                }
            }
        }
        if let Some(signer) = &signer {
            datagram = resign(&datagram, signer);
        }
        if let Ok(mut r) = report.lock() {
            r.from_autopilot += 1;
        }
        watch_heartbeat(&datagram, t_s, report);
        if imp.stale_every_s > 0.0 {
            history.push_back((t_s, datagram.clone()));
            while history
                .front()
                .is_some_and(|(t, _)| t_s - t > imp.stale_age_s + 1.0)
            {
                history.pop_front();
            }
        }
        let fate = shaper.shape(imp, t_s, datagram);
        account(report, &fate);
        if let Fate::Send(out, _, _) = fate {
            for d in out {
                let _ = ob.send(&d);
            }
        }
        if imp.stale_every_s > 0.0 && t_s >= next_stale_s {
            next_stale_s += imp.stale_every_s;
            let stale: Vec<Vec<u8>> = history
                .iter()
                .filter(|(t, _)| t_s - t >= imp.stale_age_s)
                .rev()
                .take(imp.stale_burst)
                .map(|(_, d)| d.clone())
                .collect();
            let in_cut = imp.cut.is_some_and(|(s, l)| t_s >= s && t_s < s + l);
            if !in_cut {
                for d in &stale {
                    let _ = ob.send(d);
                }
                if let Ok(mut r) = report.lock() {
                    r.stale_injected += stale.len() as u64;
                }
            }
        }
    }
}

/// Onboard → autopilot: shape, and watch ODOMETRY and STATUSTEXT.
fn to_autopilot(
    ap: &UdpSocket,
    ob: &UdpSocket,
    imp: &Impairments,
    started: Instant,
    stop: &AtomicBool,
    report: &Mutex<RelayReport>,
    autopilot_addr: &Mutex<Option<SocketAddr>>,
) {
    let mut shaper = Shaper::new(imp.seed);
    let mut buf = vec![0u8; 65_536];
    while !stop.load(Ordering::Relaxed) {
        let n = match ob.recv(&mut buf) {
            Ok(n) => n,
            Err(_) => continue,
        };
        let t_s = started.elapsed().as_secs_f64();
        observe(&buf[..n], t_s, report);
        let fate = shaper.shape(imp, t_s, buf[..n].to_vec());
        account(report, &fate);
        let dest = autopilot_addr.lock().ok().and_then(|a| *a);
        if let (Fate::Send(out, _, _), Some(dest)) = (fate, dest) {
            for d in out {
                let _ = ap.send_to(&d, dest);
            }
        }
    }
}

/// Rewrites every `every`-th HIGHRES_IMU in `datagram` with NaN
/// accelerations; returns the (re-encoded) datagram and how many were hit.
fn poison_imu(datagram: &[u8], count: &mut u32, every: u32) -> (Vec<u8>, u64) {
    let mut parser = FrameParser::new();
    parser.push(datagram);
    let mut out = Vec::with_capacity(datagram.len() + 16);
    let mut hits = 0;
    let mut frames = 0;
    while let Some((header, mut msg)) = parser.next_message() {
        frames += 1;
        if let MavMessage::HIGHRES_IMU(imu) = &mut msg {
            *count += 1;
            if *count % every == 0 {
                imu.xacc = f32::NAN;
                imu.yacc = f32::NAN;
                imu.zacc = f32::NAN;
                hits += 1;
            }
        }
        out.extend_from_slice(&encode_frame(&header, &msg));
    }
    if hits == 0 || frames == 0 {
        (datagram.to_vec(), 0)
    } else {
        (out, hits)
    }
}

/// Every frame of `datagram` re-encoded as a signed MAVLink 2 frame by
/// `signer` (header kept).
fn resign(datagram: &[u8], signer: &mavins_link::signing::Signer) -> Vec<u8> {
    let mut parser = FrameParser::new();
    parser.push(datagram);
    let mut out = Vec::with_capacity(datagram.len() + 16);
    while let Some((header, msg)) = parser.next_message() {
        out.extend_from_slice(&signer.sign_frame(&header, &msg));
    }
    out
}

/// Records the autopilot's HEARTBEAT mode when it changes, its ATTITUDE,
/// VFR_HUD, and COMMAND_ACKs of airspeed targets.
fn watch_heartbeat(datagram: &[u8], t_s: f64, report: &Mutex<RelayReport>) {
    let mut parser = FrameParser::new();
    parser.push(datagram);
    while let Some((h, msg)) = parser.next_message() {
        if let (1, MavMessage::VFR_HUD(v)) = (h.component_id, &msg) {
            if let Ok(mut r) = report.lock() {
                r.autopilot_airspeed.push((t_s, f64::from(v.airspeed)));
            }
        }
        if let (1, MavMessage::COMMAND_ACK(a)) = (h.component_id, &msg) {
            if a.command == mavins_link::dialect::MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED {
                if let Ok(mut r) = report.lock() {
                    r.airspeed_acks.push((t_s, a.result));
                }
            }
        }
        if let (1, MavMessage::ATTITUDE(a)) = (h.component_id, &msg) {
            if let Ok(mut r) = report.lock() {
                r.autopilot_attitude.push((
                    t_s,
                    f64::from(a.roll).to_degrees(),
                    f64::from(a.yaw).to_degrees(),
                ));
            }
        }
        if let (1, MavMessage::HEARTBEAT(hb)) = (h.component_id, msg) {
            let armed = hb
                .base_mode
                .contains(mavins_link::dialect::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            if let Ok(mut r) = report.lock() {
                let changed = r
                    .autopilot_modes
                    .last()
                    .is_none_or(|&(_, m, a)| m != hb.custom_mode || a != armed);
                if changed {
                    r.autopilot_modes.push((t_s, hb.custom_mode, armed));
                }
            }
        }
    }
}

/// Records ODOMETRY and STATUSTEXT frames in `datagram`.
fn observe(datagram: &[u8], t_s: f64, report: &Mutex<RelayReport>) {
    let mut parser = FrameParser::new();
    parser.push(datagram);
    while let Some((_, msg)) = parser.next_message() {
        match msg {
            MavMessage::ODOMETRY(o) => {
                let fields = [
                    o.x,
                    o.y,
                    o.z,
                    o.vx,
                    o.vy,
                    o.vz,
                    o.rollspeed,
                    o.pitchspeed,
                    o.yawspeed,
                ];
                let finite = fields.iter().chain(o.q.iter()).all(|v| v.is_finite())
                    && o.pose_covariance.iter().skip(1).all(|v| v.is_finite())
                    && o.velocity_covariance.iter().skip(1).all(|v| v.is_finite());
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                    r.odometry.push(SeenOdometry {
                        at_s: t_s,
                        finite,
                        reset_counter: o.reset_counter,
                    });
                }
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(g) => {
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                    r.setpoints.push(t_s);
                    r.setpoint_details
                        .push((t_s, g.type_mask.bits(), [g.vx, g.vy, g.vz], g.yaw));
                }
            }
            MavMessage::SET_ATTITUDE_TARGET(_) => {
                let roll = mavins_link::plane_guided::decode_forced_attitude(&msg)
                    .and_then(Result::ok)
                    .and_then(|f| f.roll_rad)
                    .map_or(f64::NAN, f64::to_degrees);
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                    r.bank_targets.push((t_s, roll));
                }
            }
            MavMessage::COMMAND_INT(_) => {
                let target = mavins_link::plane_guided::decode_airspeed_target(&msg)
                    .map(|t| t.map_or((f64::NAN, f64::NAN), |t| (t.airspeed_mps, t.accel_mps2)));
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                    if let Some((v, a)) = target {
                        r.airspeed_targets.push((t_s, v, a));
                    }
                }
            }
            MavMessage::COMMAND_LONG(c)
                if c.command == mavins_link::dialect::MavCmd::MAV_CMD_DO_SET_MODE =>
            {
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                    r.mode_commands.push((t_s, c.param2));
                }
            }
            MavMessage::STATUSTEXT(s) => {
                let text = s.text.to_str().unwrap_or("<not UTF-8>").to_string();
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                    r.statustext.push((t_s, text));
                }
            }
            _ => {
                if let Ok(mut r) = report.lock() {
                    r.from_onboard += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shaper_rates_match_the_configuration() {
        let imp = Impairments {
            loss: 0.1,
            duplicate: 0.05,
            reorder: 0.05,
            ..Default::default()
        };
        let mut s = Shaper::new(7);
        let (mut lost, mut dup, mut reo, mut sent) = (0, 0, 0, 0);
        let n = 100_000;
        for i in 0..n {
            match s.shape(&imp, 0.0, vec![i as u8]) {
                Fate::Lost => lost += 1,
                Fate::Cut => unreachable!("no cut configured"),
                Fate::Send(out, d, r) => {
                    dup += usize::from(d);
                    reo += usize::from(r);
                    sent += out.len();
                }
            }
        }
        let frac = |k: usize| k as f64 / n as f64;
        assert!((frac(lost) - 0.1).abs() < 0.005, "loss {}", frac(lost));
        assert!(
            (frac(reo) / 0.9 - 0.05).abs() < 0.005,
            "reorder {}",
            frac(reo)
        );
        assert!(
            (frac(dup) / 0.9 - 0.05).abs() < 0.005,
            "duplicate {}",
            frac(dup)
        );
        // Every kept datagram goes out once, plus the duplicates (at most one
        // is still held at the end).
        assert!((n - lost + dup - sent) <= 1);
    }

    #[test]
    fn the_cut_drops_everything_inside_its_window_only() {
        let imp = Impairments {
            cut: Some((10.0, 10.0)),
            ..Default::default()
        };
        let mut s = Shaper::new(1);
        assert!(matches!(s.shape(&imp, 9.99, vec![1]), Fate::Send(..)));
        assert!(matches!(s.shape(&imp, 10.0, vec![1]), Fate::Cut));
        assert!(matches!(s.shape(&imp, 19.99, vec![1]), Fate::Cut));
        assert!(matches!(s.shape(&imp, 20.0, vec![1]), Fate::Send(..)));
    }

    #[test]
    fn poisoned_imu_frames_carry_nan_with_a_valid_crc() {
        use mavins_link::dialect::HIGHRES_IMU_DATA;
        use mavins_link::MavHeader;
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 3,
        };
        let imu = |t| {
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: t,
                zacc: -9.81,
                ..Default::default()
            })
        };
        let mut datagram = encode_frame(&header, &imu(1_000));
        datagram.extend(encode_frame(&header, &imu(2_000)));
        let mut count = 0;
        let (out, hits) = poison_imu(&datagram, &mut count, 2);
        assert_eq!((hits, count), (1, 2));
        let mut p = FrameParser::new();
        p.push(&out);
        let mut seen = Vec::new();
        while let Some((_, m)) = p.next_message() {
            if let MavMessage::HIGHRES_IMU(i) = m {
                seen.push((i.time_usec, i.zacc.is_nan()));
            }
        }
        assert_eq!(seen, vec![(1_000, false), (2_000, true)]);
        assert_eq!(p.stats().crc_errors, 0);
    }
}
