//! GIVEN the simulator as an ArduPilot Copter flying its survey mission
//! (AUTO) and `mavins-onboard run --maneuvers fly` with `[maneuvers.fly] enabled`,
//! through a relay that plays the pilot's ground station
//! WHEN the vehicle is in AUTO THEN every offer is refused by STATUSTEXT and
//! no setpoint is sent;
//! WHEN the pilot engages GUIDED THEN the planner's manoeuvre is streamed as
//! SET_POSITION_TARGET_GLOBAL_INT at the configured 10 Hz and the simulator
//! flies it;
//! WHEN the pilot switches back to AUTO mid-manoeuvre THEN the stream stops
//! at once, the abort is reported, and nothing is commanded;
//! WHEN the pilot engages GUIDED again THEN the next manoeuvre is flown to
//! its end and the vehicle is handed back in LOITER (mode 5), which the
//! simulator then reports.
//!
//! And ArduPlane (its GUIDED takes no position targets): the manoeuvre is
//! flown as a forced bank with the altitude, and the simulated aircraft
//! banks as told; ArduPilot Rover (which drives to a position and stops):
//! as velocity targets, or heading targets where it stops or turns on the
//! spot, and the simulated rover heads where they point.
//!
//! Real time, about a minute; the signing case 16 s.

use mavins_link::dialect::{self as apm, MavCmd, MavModeFlag};
use mavins_link::MavMessage;
use mavins_tests::relay::{Impairments, Relay, RelayReport};
use mavins_tests::{bin_path, free_udp_port};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// ArduCopter's mode numbers (`ArduCopter/mode.h`).
const GUIDED: f32 = 4.0;
const AUTO: f32 = 3.0;
const LOITER: u32 = 5;

fn set_mode(mode: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
        param2: mode,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

/// Polls the relay until `done` holds or `limit` passes.
fn wait_for(
    relay: &Relay,
    what: &str,
    limit: Duration,
    done: impl Fn(&RelayReport) -> bool,
) -> RelayReport {
    let start = Instant::now();
    loop {
        let r = relay.report_now();
        if done(&r) {
            return r;
        }
        assert!(
            start.elapsed() < limit,
            "timed out waiting for {what}; STATUSTEXT so far: {:?}; modes {:?}",
            r.statustext,
            r.autopilot_modes
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn text_after(r: &RelayReport, t0: f64, needle: &str) -> Option<f64> {
    r.statustext
        .iter()
        .find(|(t, s)| *t >= t0 && s.contains(needle))
        .map(|(t, _)| *t)
}

/// Waits for the estimator (the first offer, refused in AUTO), checks
/// what the relay saw until then with `in_auto`, engages the GUIDED mode
/// `guided` and waits for the manoeuvre's end; returns what the relay saw.
fn fly_once(relay: &Relay, guided: f32, in_auto: impl FnOnce(&RelayReport)) -> RelayReport {
    engage_until(relay, guided, in_auto, "done, hold", 90)
}

/// [`fly_once`] waiting, after the engagement, for a STATUSTEXT
/// containing `needle` (at most `within_s`) instead of the end.
fn engage_until(
    relay: &Relay,
    guided: f32,
    in_auto: impl FnOnce(&RelayReport),
    needle: &str,
    within_s: u64,
) -> RelayReport {
    let r = wait_for(relay, "a refusal in AUTO", Duration::from_secs(120), |r| {
        text_after(r, 0.0, "fly refused: not in GUIDED").is_some()
    });
    in_auto(&r);
    assert!(relay.send_to_autopilot(&set_mode(guided)));
    wait_for(relay, needle, Duration::from_secs(within_s), |r| {
        text_after(r, 0.0, needle).is_some()
    })
}

/// fly.toml for an ArduPlane speed pulse slow enough for TECS (9 s halves)
/// as the only manoeuvre inside the limits (tilt ≤ 5°, radius 800 m), the
/// simulated aircraft's AIRSPEED_MAX (25 m/s).
const PLANE_PULSE_CONFIG: &str = "[maneuvers]\ninterval_s = 5.0\n[maneuvers.catalogue]\npulse_s = 9.0\n[maneuvers.limits]\nmax_tilt_deg = 5.0\nmax_radius_m = 800.0\nmax_deviation_m = 800.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\nplane_airspeed_max_mps = 25.0\n";

/// Asserts that our hold-mode command `mode` (its number) went out at the
/// manoeuvre's end `t_end` (or after), and waits until the autopilot's
/// HEARTBEAT shows it; returns what the relay saw then.
fn handed_back(relay: &Relay, r: &RelayReport, t_end: f64, mode: u32) -> RelayReport {
    assert!(
        r.mode_commands
            .iter()
            .any(|&(t, m)| t >= t_end - 0.5 && m as u32 == mode),
        "{:?}",
        r.mode_commands
    );
    wait_for(relay, "the hold mode", Duration::from_secs(5), |r| {
        r.autopilot_modes.last().is_some_and(|m| m.1 == mode)
    })
}

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The simulator and `mavins-onboard run --maneuvers fly` through a relay
/// that plays the pilot's ground station, in a temporary directory.
struct Rig {
    dir: std::path::PathBuf,
    relay: Relay,
    onboard: Kill,
    sim: Kill,
    onboard_log: std::path::PathBuf,
}

impl Rig {
    /// Starts both programs: `config` is the onboard TOML, `extra` more
    /// `run` arguments, the simulator flies `fixedwing` as PX4 (`px4`),
    /// `survey` (a multirotor) as ArduPilot (`ardupilot`), `fixedwing` as
    /// ArduPlane (`arduplane`) or `rover` as ArduPilot Rover (`ardurover`)
    /// for `sim_s` seconds.
    fn start(
        tag: &str,
        config: &str,
        extra: &[String],
        run_for_s: u32,
        flavour: &str,
        sim_s: u32,
    ) -> Self {
        Self::start_with(
            tag,
            config,
            extra,
            run_for_s,
            flavour,
            sim_s,
            Impairments::default(),
        )
    }

    /// [`Rig::start`] with the relay's `impairments`.
    fn start_with(
        tag: &str,
        config: &str,
        extra: &[String],
        run_for_s: u32,
        flavour: &str,
        sim_s: u32,
        impairments: Impairments,
    ) -> Self {
        Self::start_full(
            tag,
            config,
            extra,
            run_for_s,
            flavour,
            sim_s,
            impairments,
            &[],
        )
    }

    /// [`Rig::start_with`] with more `mavins-sim run` arguments.
    #[allow(clippy::too_many_arguments)]
    fn start_full(
        tag: &str,
        config: &str,
        extra: &[String],
        run_for_s: u32,
        flavour: &str,
        sim_s: u32,
        impairments: Impairments,
        sim_extra: &[&str],
    ) -> Self {
        let (flavour, scenario) = match flavour {
            "ardupilot" => ("ardupilot", "survey"),
            "arduplane" => ("ardupilot", "fixedwing"),
            "ardurover" => ("ardupilot", "rover"),
            other => (other, "fixedwing"),
        };
        let dir = std::env::temp_dir().join(format!("mavins-fly-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let cfg = dir.join("fly.toml");
        std::fs::write(&cfg, config).expect("config");
        let port = free_udp_port().expect("port");
        let relay = Relay::start(
            format!("127.0.0.1:{port}").parse().expect("addr"),
            impairments,
        )
        .expect("relay");
        let onboard_log = dir.join("onboard.log");
        let log = std::fs::File::create(&onboard_log).expect("log");
        let onboard = Kill(
            Command::new(bin_path("mavins-onboard").expect("built"))
                .args(["run", "--autopilot", &format!("udpin:127.0.0.1:{port}")])
                .arg("--config")
                .arg(&cfg)
                .args(extra)
                .args(["--maneuvers", "fly", "--run-for", &run_for_s.to_string()])
                .stdout(Stdio::from(log.try_clone().expect("log")))
                .stderr(Stdio::from(log))
                .spawn()
                .expect("start mavins-onboard"),
        );
        let sim = Kill(
            Command::new(bin_path("mavins-sim").expect("built"))
                .args(["run", "--scenario", scenario, "--flavour", flavour])
                .args([
                    "--link",
                    &format!("udpout:127.0.0.1:{}", relay.autopilot_port()),
                ])
                .args(["--duration-s", &sim_s.to_string()])
                .args(sim_extra)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("start mavins-sim"),
        );
        Self {
            dir,
            relay,
            onboard,
            sim,
            onboard_log,
        }
    }

    /// Stops both programs and the relay; returns what the relay saw.
    fn stop(mut self) -> RelayReport {
        let _ = self.sim.0.kill();
        let _ = self.sim.0.wait();
        let _ = self.onboard.0.kill();
        let _ = self.onboard.0.wait();
        let r = self.relay.stop();
        let _ = std::fs::remove_dir_all(&self.dir);
        r
    }
}

#[test]
fn fly_mode_flies_only_when_engaged_stops_on_a_mode_change_and_hands_back_in_loiter() {
    // The fence wide enough for the scenario's circuit; decisions every 5 s.
    let rig = Rig::start(
        "engage",
        "[maneuvers]\ninterval_s = 5.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\n",
        &[],
        220,
        "ardupilot",
        200,
    );
    let relay = &rig.relay;
    let started = Instant::now();

    // 1. In AUTO: refused, nothing sent.
    let r = wait_for(relay, "a refusal in AUTO", Duration::from_secs(100), |r| {
        text_after(r, 0.0, "fly refused: not in GUIDED").is_some()
    });
    println!(
        "refused in AUTO at {:.1} s",
        text_after(&r, 0.0, "refused").unwrap_or(f64::NAN)
    );
    assert!(
        r.setpoints.is_empty(),
        "setpoints in AUTO: {}",
        r.setpoints.len()
    );
    assert_eq!(
        r.autopilot_modes.last().map(|m| (m.1, m.2)),
        Some((AUTO as u32, true)),
        "armed in AUTO"
    );

    // 2. The pilot engages GUIDED: a manoeuvre is flown.
    assert!(relay.send_to_autopilot(&set_mode(GUIDED)));
    let r = wait_for(relay, "GUIDED", Duration::from_secs(5), |r| {
        r.autopilot_modes
            .last()
            .is_some_and(|m| m.1 == GUIDED as u32)
    });
    let t_guided = r.autopilot_modes.last().map_or(0.0, |m| m.0);
    let r = wait_for(
        relay,
        "a manoeuvre and 20 setpoints",
        Duration::from_secs(30),
        |r| text_after(r, t_guided, "INS: flying").is_some() && r.setpoints.len() >= 20,
    );
    let t_fly = text_after(&r, t_guided, "INS: flying").unwrap_or(f64::NAN);
    println!(
        "engaged at {t_guided:.1} s, {} at {t_fly:.1} s",
        r.statustext
            .iter()
            .find(|(t, _)| *t == t_fly)
            .map_or("", |x| x.1.as_str())
    );
    assert!(
        r.setpoints.iter().all(|&t| t >= t_guided),
        "a setpoint before GUIDED"
    );

    // 3. Back to AUTO mid-manoeuvre: the stream stops, nothing commanded.
    assert!(relay.send_to_autopilot(&set_mode(AUTO)));
    let r = wait_for(relay, "the abort", Duration::from_secs(5), |r| {
        text_after(r, t_fly, "aborted (mode change)").is_some()
    });
    let t_abort = text_after(&r, t_fly, "aborted").unwrap_or(f64::NAN);
    let t_auto = r
        .autopilot_modes
        .iter()
        .rev()
        .find(|m| m.1 == AUTO as u32)
        .map_or(f64::NAN, |m| m.0);
    std::thread::sleep(Duration::from_secs(3));
    let r = relay.report_now();
    let late: Vec<f64> = r
        .setpoints
        .iter()
        .copied()
        .filter(|&t| t > t_abort)
        .collect();
    let first_n = r.setpoints.len();
    println!(
        "AUTO seen at {t_auto:.2} s, abort reported at {t_abort:.2} s, {first_n} setpoints, none after it: {late:?}"
    );
    assert!(late.is_empty(), "setpoints after the abort: {late:?}");
    assert!(
        t_abort - t_auto < 1.0,
        "abort {t_abort} s vs AUTO seen {t_auto} s"
    );
    assert!(
        r.mode_commands.is_empty(),
        "the pilot's abort commands nothing: {:?}",
        r.mode_commands
    );

    // 4. GUIDED again: flown to the end, handed back in LOITER.
    assert!(relay.send_to_autopilot(&set_mode(GUIDED)));
    let r = wait_for(
        relay,
        "the second manoeuvre's end",
        Duration::from_secs(80),
        |r| text_after(r, t_abort, "done, hold").is_some(),
    );
    let t_done = text_after(&r, t_abort, "done, hold").unwrap_or(f64::NAN);
    let t_fly2 = text_after(&r, t_abort, "INS: flying").unwrap_or(f64::NAN);
    let second: Vec<f64> = r
        .setpoints
        .iter()
        .copied()
        .filter(|&t| t >= t_fly2)
        .collect();
    let rate = second.len() as f64 / (t_done - t_fly2);
    println!(
        "second manoeuvre {t_fly2:.1}–{t_done:.1} s: {} setpoints ({rate:.1} Hz); hand-back {:?}",
        second.len(),
        r.mode_commands
    );
    assert!(rate > 8.0 && rate < 12.0, "setpoint rate {rate} Hz");
    let r = handed_back(relay, &r, t_done, LOITER);
    assert!(
        r.setpoints.iter().all(|&t| t <= t_done + 0.2),
        "setpoints after the end"
    );
    println!(
        "modes seen: {:?} ({:.0} s)",
        r.autopilot_modes,
        started.elapsed().as_secs_f64()
    );

    let _ = rig.stop();
}

/// GIVEN a signing key and fly mode with both consents, against an
/// autopilot that does not sign (the simulator)
/// WHEN it streams for 15 s, armed and in GUIDED from the start
/// THEN the command path is signed both ways, so every unsigned frame from
/// the autopilot is rejected and counted: no HEARTBEAT reaches the safety
/// checks and not one setpoint or command is sent.
#[test]
fn with_a_key_an_unsigned_autopilot_is_never_commanded() {
    let text = signed_autopilot_case("signed", None);
    assert!(text.contains("unsigned"), "{text}");
}

/// GIVEN the same, but every frame from the autopilot signed with another
/// key (the relay re-signs the simulator's frames)
/// THEN every frame is rejected as a bad signature and nothing is sent.
#[test]
fn with_a_key_an_autopilot_signing_with_another_key_is_never_commanded() {
    let text = signed_autopilot_case("wrongkey", Some([0x5a; 32]));
    assert!(text.contains("bad signature"), "{text}");
    let bad = text
        .lines()
        .find(|l| l.contains("signed (MAVLink 2)"))
        .and_then(|l| l.split("unsigned, ").nth(1))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse::<u64>().ok());
    assert!(
        bad.is_some_and(|n| n > 10),
        "bad signatures counted: {bad:?} in {text}"
    );
}

/// Runs fly mode with a key against the simulator armed in GUIDED, its
/// frames passed on as they are (`None`: unsigned) or re-signed with
/// `relay_key`; asserts that no setpoint or command reached the autopilot
/// and returns the onboard program's log.
fn signed_autopilot_case(tag: &str, relay_key: Option<[u8; 32]>) -> String {
    let key = std::env::temp_dir().join(format!("mavins-fly-key-{tag}-{}", std::process::id()));
    std::fs::write(
        &key,
        "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n",
    )
    .expect("key");
    let mut rig = Rig::start_with(
        tag,
        "[maneuvers]\ninterval_s = 2.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\n",
        &["--signing-key".into(), key.display().to_string()],
        16,
        "ardupilot",
        30,
        Impairments {
            sign_from_autopilot: relay_key,
            ..Impairments::default()
        },
    );
    let relay = &rig.relay;
    // GUIDED from the first second on: the only thing missing is the
    // signature.
    let start = Instant::now();
    while !relay.send_to_autopilot(&set_mode(GUIDED)) {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the simulator never spoke"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let status = loop {
        if let Ok(Some(s)) = rig.onboard.0.try_wait() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(40),
            "onboard did not stop"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let text = std::fs::read_to_string(&rig.onboard_log).unwrap_or_default();
    let r = rig.stop();
    let _ = std::fs::remove_file(&key);
    let summary: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with("signed (") || l.trim_start().starts_with("fly:"))
        .collect();
    println!(
        "{tag}: {status:?}; modes {:?}; {}",
        r.autopilot_modes.last(),
        summary.join(" | ")
    );
    assert!(
        r.autopilot_modes.iter().any(|m| m.1 == GUIDED as u32),
        "{:?}",
        r.autopilot_modes
    );
    assert!(r.setpoints.is_empty(), "{} setpoints", r.setpoints.len());
    assert!(r.mode_commands.is_empty(), "{:?}", r.mode_commands);
    // The run summary: the autopilot link signed, its frames rejected,
    // nothing started.
    assert!(text.contains("signed (MAVLink 2)"), "{text}");
    assert!(
        text.contains("fly: 0 manoeuvres started") || !text.contains("fly:"),
        "{text}"
    );
    text
}

/// GIVEN the simulator as PX4 (which refuses OFFBOARD until setpoints
/// stream) and fly mode with `px4_prestream`
/// WHEN an offer passes every check but the mode
/// THEN "stay as you are" setpoints stream, the pilot's OFFBOARD request is
/// accepted, the manoeuvre is flown to its end and handed back in Hold.
#[test]
fn px4_prestream_lets_the_pilot_engage_offboard_and_hands_back_in_hold() {
    let rig = Rig::start(
        "px4",
        "[maneuvers]\ninterval_s = 5.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\npx4_prestream = true\n",
        &[],
        150,
        "px4",
        140,
    );
    let relay = &rig.relay;
    let offboard = 6u32 << 16;
    let hold = (4u32 << 16) | (3 << 24);
    let r = wait_for(
        relay,
        "a pre-stream of a second",
        Duration::from_secs(100),
        |r| text_after(r, 0.0, "engage OFFBOARD").is_some() && r.setpoints.len() >= 12,
    );
    let t_ready = text_after(&r, 0.0, "engage OFFBOARD").unwrap_or(f64::NAN);
    println!(
        "ready at {t_ready:.1} s, {} pre-stream setpoints",
        r.setpoints.len()
    );
    assert!(
        r.autopilot_modes.iter().all(|m| m.1 != offboard),
        "not OFFBOARD yet"
    );
    // PX4's DO_SET_MODE: main mode 6 = OFFBOARD.
    let px4_offboard = set_mode(6.0);
    assert!(relay.send_to_autopilot(&px4_offboard));
    let r = wait_for(relay, "OFFBOARD", Duration::from_secs(5), |r| {
        r.autopilot_modes.last().is_some_and(|m| m.1 == offboard)
    });
    let t_off = r.autopilot_modes.last().map_or(0.0, |m| m.0);
    let r = wait_for(relay, "the manoeuvre's end", Duration::from_secs(60), |r| {
        text_after(r, t_off, "done, hold").is_some()
    });
    let t_fly = text_after(&r, t_ready, "INS: flying").unwrap_or(f64::NAN);
    let t_done = text_after(&r, t_off, "done, hold").unwrap_or(f64::NAN);
    println!("OFFBOARD at {t_off:.1} s, flying at {t_fly:.1} s, done at {t_done:.1} s; mode commands {:?}", r.mode_commands);
    assert!(t_fly - t_off < 1.5, "started {t_fly} vs OFFBOARD {t_off}");
    assert!(
        r.mode_commands
            .iter()
            .any(|&(t, m)| t >= t_done - 0.5 && m == 4.0),
        "{:?}",
        r.mode_commands
    );
    let r = wait_for(relay, "Hold", Duration::from_secs(5), |r| {
        r.autopilot_modes.last().is_some_and(|m| m.1 == hold)
    });
    println!("modes seen: {:?}", r.autopilot_modes);
    let _ = rig.stop();
}

/// ArduPlane's mode numbers (`ArduPlane/mode.h`).
const PLANE_GUIDED: f32 = 15.0;
const PLANE_LOITER: u32 = 12;

#[test]
fn arduplane_flies_the_manoeuvre_as_a_forced_bank_and_is_handed_back_in_loiter() {
    let rig = Rig::start(
        "plane",
        "[maneuvers]\ninterval_s = 5.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\n",
        &[],
        200,
        "arduplane",
        180,
    );
    let relay = &rig.relay;
    let r = fly_once(relay, PLANE_GUIDED, |r| {
        assert!(
            r.bank_targets.is_empty() && r.setpoints.is_empty(),
            "commands in AUTO"
        );
    });
    let t_fly = text_after(&r, 0.0, "INS: flying").unwrap_or(f64::NAN);
    let t_done = text_after(&r, 0.0, "done, hold").unwrap_or(f64::NAN);
    let banks: Vec<(f64, f64)> = r.bank_targets.clone();
    let rate = banks.len() as f64 / (t_done - t_fly);
    let max_bank = banks.iter().map(|b| b.1.abs()).fold(0.0, f64::max);
    println!(
        "{:?} {t_fly:.1}–{t_done:.1} s: {} bank targets ({rate:.1} Hz, largest {max_bank:.1}°), {} altitude targets",
        r.statustext.iter().find(|(t, _)| *t == t_fly).map(|x| &x.1),
        banks.len(),
        r.setpoints.len()
    );
    assert!(rate > 8.0 && rate < 12.0, "bank target rate {rate} Hz");
    assert!(banks
        .iter()
        .all(|b| b.1.is_finite() && b.1.abs() <= 35.0 + 1e-6));
    assert!(max_bank > 10.0, "the manoeuvre banks: {max_bank}°");
    let alt_rate = r.setpoints.len() as f64 / (t_done - t_fly);
    assert!(
        alt_rate > 1.5 && alt_rate < 2.5,
        "altitude target rate {alt_rate} Hz"
    );
    // The simulated ArduPlane banked as told: its ATTITUDE roll 1 s after
    // each target with more than 10° within 5° of it, in most of them
    // (roll transitions lag).
    let roll_at = |t: f64| {
        r.autopilot_attitude
            .iter()
            .find(|(ta, _, _)| *ta >= t)
            .map_or(f64::NAN, |x| x.1)
    };
    let steep: Vec<(f64, f64)> = banks.iter().copied().filter(|b| b.1.abs() > 10.0).collect();
    let followed = steep
        .iter()
        .filter(|(t, b)| (roll_at(t + 1.0) - b).abs() < 5.0)
        .count();
    println!(
        "{followed} of {} steep bank targets followed within 5° after 1 s",
        steep.len()
    );
    assert!(
        followed * 10 >= steep.len() * 7,
        "{followed} of {}",
        steep.len()
    );
    let r = handed_back(relay, &r, t_done, PLANE_LOITER);
    assert!(
        r.bank_targets.iter().all(|b| b.0 <= t_done + 0.2),
        "bank targets after the end"
    );
    let _ = rig.stop();
}

/// GIVEN the simulator as ArduPlane (VFR_HUD asked for by mavins; the
/// simulated aircraft's AIRSPEED_MAX, 25 m/s, in the config), a speed
/// pulse slow enough for TECS (9 s halves: 0.73 m/s² against the 0.8
/// allowed) and limits that leave only it to fly (tilt ≤ 5°, radius 800 m)
/// WHEN the pilot engages GUIDED
/// THEN the speed pulse goes out as airspeed targets at 2 Hz from the
/// reported airspeed, each accepted; the simulated aircraft's airspeed
/// rises by the pulse's 3 m/s and comes back (within 1 m/s: the modelled
/// TECS lags and overshoots by a few tenths); LOITER after.
#[test]
fn arduplane_flies_a_speed_pulse_as_airspeed_targets_and_is_handed_back_in_loiter() {
    let rig = Rig::start(
        "plane-speed",
        PLANE_PULSE_CONFIG,
        &[],
        200,
        "arduplane",
        180,
    );
    let relay = &rig.relay;
    let r = fly_once(relay, PLANE_GUIDED, |r| {
        assert!(r.airspeed_targets.is_empty(), "airspeed targets in AUTO");
        assert!(
            !r.autopilot_airspeed.is_empty(),
            "VFR_HUD was asked for and streams"
        );
    });
    let t_fly = text_after(&r, 0.0, "INS: flying").unwrap_or(f64::NAN);
    let t_done = text_after(&r, 0.0, "done, hold").unwrap_or(f64::NAN);
    let flying = r
        .statustext
        .iter()
        .find(|(t, _)| *t == t_fly)
        .map(|x| x.1.clone())
        .unwrap_or_default();
    let targets = r.airspeed_targets.clone();
    let rate = targets.len() as f64 / (t_done - t_fly);
    let airspeed_at = |t: f64| {
        r.autopilot_airspeed
            .iter()
            .find(|(ta, _)| *ta >= t)
            .map_or(f64::NAN, |x| x.1)
    };
    let a0 = airspeed_at(t_fly - 0.5);
    let flown: Vec<f64> = r
        .autopilot_airspeed
        .iter()
        .filter(|(t, _)| *t >= t_fly && *t <= t_done + 1.0)
        .map(|x| x.1 - a0)
        .collect();
    let peak = flown.iter().copied().fold(f64::MIN, f64::max);
    let asked = targets.iter().map(|x| x.1 - a0).fold(f64::MIN, f64::max);
    println!(
        "{flying:?} {t_fly:.1}–{t_done:.1} s: {} airspeed targets ({rate:.1} Hz), {} acks {:?}; \
         airspeed {a0:.2} m/s at the start, asked up to {asked:+.2}, flew up to {peak:+.2}",
        targets.len(),
        r.airspeed_acks.len(),
        r.airspeed_acks.first().map(|a| a.1),
    );
    assert!(flying.starts_with("INS: flying speed pulse"), "{flying}");
    assert!(rate > 1.5 && rate < 2.5, "airspeed target rate {rate} Hz");
    assert!(targets.iter().all(|x| x.1.is_finite() && x.2 > 0.0));
    assert!(
        !r.airspeed_acks.is_empty()
            && r.airspeed_acks
                .iter()
                .all(|a| a.1 == mavins_link::dialect::MavResult::MAV_RESULT_ACCEPTED),
        "{:?}",
        r.airspeed_acks
    );
    assert!((asked - 3.0).abs() < 0.3, "asked {asked:+.2} m/s");
    assert!((peak - 3.0).abs() < 1.0, "flew {peak:+.2} m/s");
    let r = wait_for(relay, "LOITER", Duration::from_secs(5), |r| {
        r.autopilot_modes
            .last()
            .is_some_and(|m| m.1 == PLANE_LOITER)
    });
    assert!(r.airspeed_targets.iter().all(|x| x.0 <= t_done + 0.2));
    // The pulse ends at the speed it started from.
    let end = r
        .autopilot_airspeed
        .iter()
        .find(|(t, _)| *t >= t_done)
        .map_or(f64::NAN, |x| x.1 - a0);
    println!("airspeed at the end {end:+.2} m/s");
    assert!(end.abs() < 1.0, "back to the start's airspeed: {end:+.2}");
    let _ = rig.stop();
}

/// ArduPilot Rover's mode numbers (`Rover/mode.h`).
const ROVER_GUIDED: f32 = 15.0;
const ROVER_HOLD: u32 = 4;

#[test]
fn ardurover_drives_the_manoeuvre_as_velocity_targets_and_is_handed_back_in_hold() {
    let rig = Rig::start(
        "rover",
        "[maneuvers]\ninterval_s = 5.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\nmin_height_m = -100.0\n",
        &[],
        200,
        "ardurover",
        180,
    );
    let relay = &rig.relay;
    let r = fly_once(relay, ROVER_GUIDED, |r| {
        assert!(r.setpoints.is_empty(), "setpoints in AUTO");
    });
    let t_fly = text_after(&r, 0.0, "INS: flying").unwrap_or(f64::NAN);
    let t_done = text_after(&r, 0.0, "done, hold").unwrap_or(f64::NAN);
    let sp = r.setpoint_details.clone();
    let rate = sp.len() as f64 / (t_done - t_fly);
    println!(
        "{:?} {t_fly:.1}–{t_done:.1} s: {} targets ({rate:.1} Hz)",
        r.statustext.iter().find(|(t, _)| *t == t_fly).map(|x| &x.1),
        sp.len()
    );
    assert!(rate > 8.0 && rate < 12.0, "target rate {rate} Hz");
    // Each target is a velocity alone (level) or, stopped or turning on
    // the spot, a heading alone. The simulated rover heads where they
    // point: the ATTITUDE yaw 1.5 s after each velocity target faster than
    // 1 m/s within 15° of its direction in most of them (turns lag), and
    // 1.5 s after the last heading target within 10° of it, having turned
    // as far as the targets did within 15° (the hand-back to HOLD keeps
    // the yaw where the turn's lag left it: 4° in the run of 2026-12-18).
    // Engaging GUIDED stops a rover, so the planner's choice is from rest
    // (a spot turn in that run; the moving case: unit test
    // `a_moving_rover_is_steered_by_velocity_alone`).
    let velocity_only = mavins_link::command::velocity_only_mask().bits();
    let heading_only = mavins_link::command::heading_only_mask().bits();
    // (The attitude 1.5 s after the last target: wait for it.)
    let last_target_s = sp.last().map_or(t_done, |s| s.0);
    let later = wait_for(
        relay,
        "the attitude 1.5 s after the last target",
        Duration::from_secs(10),
        |r| {
            r.autopilot_attitude
                .last()
                .is_some_and(|a| a.0 >= last_target_s + 1.5)
        },
    );
    let yaw_at = |t: f64| {
        later
            .autopilot_attitude
            .iter()
            .find(|(ta, _, _)| *ta >= t)
            .map_or(f64::NAN, |x| x.2)
    };
    let off = |a: f64, b: f64| ((a - b + 540.0).rem_euclid(360.0) - 180.0).abs();
    let (mut moving, mut followed) = (0, 0);
    let mut headings = Vec::new();
    for (t, mask, v, yaw) in &sp {
        if *mask == velocity_only {
            assert_eq!(v[2], 0.0, "level");
            if f64::from(v[0]).hypot(f64::from(v[1])) > 1.0 {
                moving += 1;
                let want = f64::from(v[1]).atan2(f64::from(v[0])).to_degrees();
                if off(yaw_at(t + 1.5), want) < 15.0 {
                    followed += 1;
                }
            }
        } else {
            assert_eq!(*mask, heading_only, "a velocity or a heading alone");
            headings.push((*t, f64::from(*yaw).to_degrees()));
        }
    }
    println!(
        "{followed} of {moving} moving targets headed within 15° after 1.5 s; {} heading targets",
        headings.len()
    );
    assert!(followed * 10 >= moving * 7, "{followed} of {moving}");
    if let (Some(first), Some(last)) = (headings.first(), headings.last()) {
        // The rover's turn, unwrapped over its ATTITUDE from the first
        // target to 1.5 s after the last, deg.
        let yaws: Vec<f64> = later
            .autopilot_attitude
            .iter()
            .filter(|a| a.0 >= first.0 && a.0 <= last.0 + 1.5)
            .map(|a| a.2)
            .collect();
        let turned = yaws
            .windows(2)
            .map(|w| (w[1] - w[0] + 540.0).rem_euclid(360.0) - 180.0)
            .sum::<f64>()
            .abs();
        // The targets' turn, unwrapped likewise.
        let swept = headings
            .windows(2)
            .map(|w| (w[1].1 - w[0].1 + 540.0).rem_euclid(360.0) - 180.0)
            .sum::<f64>()
            .abs();
        let end_off = off(yaw_at(last.0 + 1.5), last.1);
        println!(
            "spot turn: targets {:.0}° → {:.0}° ({swept:.0}°), the rover turned {turned:.0}°, ends {end_off:.1}° off",
            first.1, last.1
        );
        assert!(end_off < 10.0, "ends {end_off}° off");
        assert!((turned - swept).abs() < 15.0, "turned {turned}°");
    }
    assert!(moving + headings.len() > 0);
    let r = handed_back(relay, &r, t_done, ROVER_HOLD);
    assert!(
        r.setpoints.iter().all(|&t| t <= t_done + 0.2),
        "targets after the end"
    );
    let _ = rig.stop();
}

/// GIVEN the simulator as ArduCopter with the fault "accepts guided
/// targets but does not fly them" (`--ignore-guided-targets`: it holds
/// where GUIDED was engaged)
/// WHEN the pilot engages GUIDED and a manoeuvre starts
/// THEN the tracking watchdog aborts it once the estimate has been more
/// than 15 m or 60° off the plan for 2 s (`INS: maneuver aborted
/// (tracking): …`),
/// nothing is sent after, the vehicle is switched to LOITER and is in it.
#[test]
fn a_vehicle_that_does_not_follow_is_aborted_by_the_tracking_watchdog_and_held() {
    let rig = Rig::start_full(
        "frozen",
        "[maneuvers]\ninterval_s = 5.0\n[maneuvers.fly]\nenabled = true\nfence_radius_m = 5000.0\n",
        &[],
        200,
        "ardupilot",
        180,
        Impairments::default(),
        &["--ignore-guided-targets"],
    );
    let relay = &rig.relay;
    let in_auto = |r: &RelayReport| assert!(r.setpoints.is_empty(), "setpoints in AUTO");
    let r = engage_until(relay, GUIDED, in_auto, "aborted (tracking)", 90);
    let t_fly = text_after(&r, 0.0, "INS: flying").unwrap_or(f64::NAN);
    let t_abort = text_after(&r, 0.0, "aborted (tracking)").unwrap_or(f64::NAN);
    let said = |t: f64| {
        r.statustext
            .iter()
            .find(|(ts, _)| *ts == t)
            .map(|x| x.1.clone())
            .unwrap_or_default()
    };
    println!(
        "{:?} at {t_fly:.1} s; {:?} at {t_abort:.1} s ({:.1} s in); {} setpoints",
        said(t_fly),
        said(t_abort),
        t_abort - t_fly,
        r.setpoints.len()
    );
    // Engaging GUIDED stops the copter, so the planner chooses a yaw turn
    // on the spot: the watchdog judges its yaw (a moving one: its position).
    let why = said(t_abort);
    assert!(
        why.ends_with("m off plan") || why.ends_with("deg off"),
        "{why}"
    );
    assert!(
        t_abort - t_fly > TRACKING_PERSIST_S,
        "aborted {:.1} s in",
        t_abort - t_fly
    );
    assert!(
        text_after(&r, 0.0, "done, hold").is_none(),
        "not flown to its end"
    );
    let r = handed_back(relay, &r, t_abort, LOITER);
    assert!(
        r.setpoints.iter().all(|&t| t <= t_abort + 0.05),
        "setpoints after the abort"
    );
    let _ = rig.stop();
}

/// The watchdog's persistence, s (`fly::TRACK_ERROR_PERSIST_S`).
const TRACKING_PERSIST_S: f64 = 2.0;

/// GIVEN the simulator as ArduPlane without an airspeed sensor
/// (`--no-airspeed-sensor`: SYS_STATUS reports none) and limits that leave
/// only the speed pulse to fly
/// WHEN the pilot engages GUIDED
/// THEN the pulse is refused (`INS: fly refused: ArduPlane: no airspeed
/// sensor`), no airspeed target is ever sent, and the advisor avoids the
/// pulse: what is flown next (if anything) is another manoeuvre.
#[test]
fn arduplane_without_an_airspeed_sensor_is_never_sent_a_speed_change() {
    let rig = Rig::start_full(
        "plane-nosensor",
        PLANE_PULSE_CONFIG,
        &[],
        200,
        "arduplane",
        180,
        Impairments::default(),
        &["--no-airspeed-sensor"],
    );
    let relay = &rig.relay;
    let r = engage_until(relay, PLANE_GUIDED, |_| {}, "no airspeed sensor", 30);
    let t_refused = text_after(&r, 0.0, "no airspeed sensor").unwrap_or(f64::NAN);
    std::thread::sleep(Duration::from_secs(20));
    let r = rig.stop();
    println!(
        "refused at {t_refused:.1} s; after: {} bank / {} altitude / {} airspeed targets, {} mode commands; {:?}",
        r.bank_targets.len(),
        r.setpoints.len(),
        r.airspeed_targets.len(),
        r.mode_commands.len(),
        r.statustext.iter().filter(|(t, _)| *t >= t_refused).map(|x| &x.1).collect::<Vec<_>>()
    );
    assert!(r.airspeed_targets.is_empty(), "airspeed targets were sent");
    let flown: Vec<&String> = r
        .statustext
        .iter()
        .filter(|(_, t)| t.starts_with("INS: flying"))
        .map(|x| &x.1)
        .collect();
    assert!(
        flown.iter().all(|t| !t.contains("speed pulse")),
        "{flown:?}"
    );
    let tried_again = r
        .statustext
        .iter()
        .filter(|(t, x)| *t > t_refused && x.starts_with("INS: try speed pulse"))
        .count();
    assert_eq!(tried_again, 0, "the pulse is avoided for 60 s");
}
