//! The safety model of docs/SAFETY.md, one rule per test: no setpoint
//! unless every start check passes, every abort reason stops the stream at
//! once, hand-back only when we decided it, one manoeuvre per engagement.

use super::*;
use mavins_core::maneuver::{catalogue, CatalogueParams, StartState, VehicleKind};
use mavins_link::command::{guided_mode, hold_mode};
use nalgebra::{UnitQuaternion, Vector3};
use std::f64::consts::FRAC_PI_2;

mod plane_speed;
mod tracking;

const SYS: (u8, u8) = (1, 1);
const S: u64 = 1_000_000;

fn nav_at(p: Geodetic, t_us: u64) -> NavOutput {
    NavOutput {
        t_us,
        position: p,
        vel_ned_mps: Vector3::new(15.0, 0.0, 0.0),
        q_nb: UnitQuaternion::identity(),
        sigma_pos_ned_m: Vector3::repeat(0.5),
        sigma_vel_ned_mps: Vector3::repeat(0.1),
        sigma_att_rad: Vector3::repeat(0.01),
        omega_b_radps: Vector3::zeros(),
    }
}

fn home() -> Geodetic {
    Geodetic::from_degrees(47.0, 8.0, 500.0)
}

fn healthy() -> Health {
    Health {
        phase: Phase::Running,
        sigma_pos_horiz_m: 0.8,
        ..Health::default()
    }
}

/// The fixed-wing "S-turns 45 deg" candidate at 15 m/s north.
fn s_turns() -> Candidate {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(15.0, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    catalogue(VehicleKind::Fixedwing, start, &CatalogueParams::default())
        .into_iter()
        .find(|c| c.name == "S-turns 45 deg")
        .expect("in the catalogue")
}

fn cfg() -> FlyConfig {
    FlyConfig {
        enabled: true,
        ..FlyConfig::default()
    }
}

/// The airframe the tests fly for `stack`: ArduPilot's Copter, PX4's
/// fixed-wing (ArduPlane, steered by bank and altitude, has its own test).
fn airframe_of(stack: Stack) -> Airframe {
    match stack {
        Stack::ArduPilot => Airframe::Multirotor,
        Stack::Px4 => Airframe::FixedWing,
    }
}

fn executor(cfg: FlyConfig, cli: bool, stack: Stack) -> Executor {
    Executor::new(
        cfg,
        cli,
        EnvelopeLimits::default(),
        stack,
        airframe_of(stack),
        SYS,
        0.0,
    )
}

/// An executor that has seen home and an armed, guided HEARTBEAT at `t`.
fn ready(stack: Stack, t: u64) -> Executor {
    let mut e = executor(cfg(), true, stack);
    e.on_heartbeat(t, true, guided_mode(stack, airframe_of(stack)));
    let _ = e.tick(t, Some(&nav_at(home(), t)), &healthy());
    e
}

/// The setpoints among `actions`, in order.
fn setpoint_msgs(
    actions: &[FlyAction],
) -> Vec<mavins_link::dialect::SET_POSITION_TARGET_GLOBAL_INT_DATA> {
    actions
        .iter()
        .filter_map(|x| match x {
            FlyAction::Send(m) => match &**m {
                MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => Some(m.clone()),
                _ => None,
            },
            _ => None,
        })
        .collect()
}

fn setpoints(actions: &[FlyAction]) -> usize {
    setpoint_msgs(actions).len()
}

fn reports(actions: &[FlyAction]) -> Vec<String> {
    actions
        .iter()
        .filter_map(|a| match a {
            FlyAction::Report(_, t) => Some(t.clone()),
            FlyAction::Refused(r) => Some(r.text()),
            _ => None,
        })
        .collect()
}

fn sends_hold(actions: &[FlyAction], stack: Stack) -> bool {
    let want = hold_mode(stack, airframe_of(stack));
    actions.iter().any(|a| match a {
        FlyAction::Send(m) => match &**m {
            MavMessage::COMMAND_LONG(c) => {
                c.command == mavins_link::dialect::MavCmd::MAV_CMD_DO_SET_MODE
                    && match stack {
                        Stack::ArduPilot => c.param2 as u32 == want,
                        Stack::Px4 => c.param2 as u32 == (want >> 16) & 0xFF,
                    }
            }
            _ => false,
        },
        _ => false,
    })
}

/// Flies `e` from `t0` for `secs` at 50 Hz outputs along the candidate's
/// own trajectory; returns every action.
fn fly_for(e: &mut Executor, c: &Candidate, t0: u64, secs: f64, heartbeat: bool) -> Vec<FlyAction> {
    let mut out = Vec::new();
    let n = (secs * 50.0) as u64;
    for i in 1..=n {
        let t = t0 + i * 20_000;
        if heartbeat && i % 50 == 0 {
            e.on_heartbeat(t, true, guided_mode(e.stack, e.airframe));
        }
        let tau = (t - t0) as f64 * 1e-6;
        out.extend(e.tick(t, Some(&on_plan(c, tau, t)), &healthy()));
    }
    out
}

/// The estimate of a vehicle exactly on `c`'s plan (from home) `tau` s
/// into it: position, velocity and attitude.
fn on_plan(c: &Candidate, tau: f64, t_us: u64) -> NavOutput {
    let k = c.trajectory.kinematics(tau.min(c.duration_s));
    NavOutput {
        vel_ned_mps: k.vel_l_mps,
        q_nb: k.q_lb,
        ..nav_at(LocalNed::new(home()).ned_to_geodetic(&k.pos_l_m), t_us)
    }
}

#[test]
fn every_start_check_refuses_with_its_reason_and_sends_nothing() {
    let c = s_turns();
    let t = 10 * S;
    let nav = nav_at(home(), t);
    let h = healthy();
    let g = guided_mode(Stack::ArduPilot, airframe_of(Stack::ArduPilot));
    // Not enabled in the config, or not on the command line.
    for (enabled, cli) in [(false, true), (true, false), (false, false)] {
        let mut e = executor(FlyConfig { enabled, ..cfg() }, cli, Stack::ArduPilot);
        e.on_heartbeat(t, true, g);
        let a = e.offer(t, &c, &nav, &h);
        assert_eq!(setpoints(&a), 0);
        assert!(reports(&a)[0].contains("not enabled"), "{a:?}");
    }
    // No heartbeat at all, or a stale one.
    let mut e = executor(cfg(), true, Stack::ArduPilot);
    let a = e.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("HEARTBEAT"),
        "{a:?}"
    );
    e.on_heartbeat(t - 4 * S, true, g);
    let a = e.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("HEARTBEAT"),
        "{a:?}"
    );
    // Disarmed.
    e.on_heartbeat(t, false, g);
    let a = e.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("not armed"),
        "{a:?}"
    );
    // Armed in AUTO.
    e.on_heartbeat(t, true, 10);
    let a = e.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("GUIDED"),
        "{a:?}"
    );
    // Estimator: dead reckoning, σ too large, not running.
    e.on_heartbeat(t, true, g);
    for bad in [
        Health {
            dead_reckoning: true,
            ..h
        },
        Health {
            sigma_pos_horiz_m: 7.0,
            ..h
        },
        Health {
            phase: Phase::Aligning,
            ..h
        },
    ] {
        let a = e.offer(t, &c, &nav, &bad);
        assert_eq!(setpoints(&a), 0, "{bad:?}");
    }
    // Envelope: a 10° tilt limit refuses the 30°-banked S-turns.
    let mut tight = Executor::new(
        cfg(),
        true,
        EnvelopeLimits {
            max_tilt_rad: 10f64.to_radians(),
            ..EnvelopeLimits::default()
        },
        Stack::ArduPilot,
        airframe_of(Stack::ArduPilot),
        SYS,
        0.0,
    );
    tight.on_heartbeat(t, true, g);
    let a = tight.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("tilts"),
        "{a:?}"
    );
    // Geofence: 150 m radius, and the S-turns go ≈ 190 m north of home.
    let mut fenced = executor(
        FlyConfig {
            fence_radius_m: 150.0,
            ..cfg()
        },
        true,
        Stack::ArduPilot,
    );
    fenced.on_heartbeat(t, true, g);
    let a = fenced.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("from home"),
        "{a:?}"
    );
    // Height band: home 30 m above the vehicle, band from −20 m.
    let mut low = executor(
        FlyConfig {
            home: Some([47.0, 8.0, 530.0]),
            min_height_m: -20.0,
            ..cfg()
        },
        true,
        Stack::ArduPilot,
    );
    low.on_heartbeat(t, true, g);
    let a = low.offer(t, &c, &nav, &h);
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("height"),
        "{a:?}"
    );
    // Every refusal is ≤ 50 bytes and counted.
    assert!(e.counters().refused.values().sum::<u64>() >= 6);
    for r in [Refusal::NotEnabled, Refusal::Fence("x".repeat(80))] {
        assert!(r.text().len() <= 50);
    }
}

#[test]
fn a_manoeuvre_streams_setpoints_along_its_trajectory_and_hands_back_in_hold() {
    let c = s_turns();
    let t0 = 10 * S;
    let mut e = ready(Stack::ArduPilot, t0);
    let a = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    assert!(reports(&a)[0].starts_with("INS: flying S-turns"), "{a:?}");
    assert_eq!(setpoints(&a), 1);
    let a = fly_for(&mut e, &c, t0, c.duration_s + 1.0, true);
    // 10 Hz over the manoeuvre.
    let n = setpoints(&a) + 1;
    let want = (c.duration_s * 10.0).round() as usize;
    assert!(n.abs_diff(want) <= 2, "{n} setpoints vs {want}");
    // The setpoints are the trajectory: the first 5 s of them 75 m north.
    let frame = LocalNed::new(home());
    let sp = setpoint_msgs(&a);
    let at = |m: &mavins_link::dialect::SET_POSITION_TARGET_GLOBAL_INT_DATA| {
        frame.geodetic_to_ned(&Geodetic::from_degrees(
            f64::from(m.lat_int) * 1e-7,
            f64::from(m.lon_int) * 1e-7,
            f64::from(m.alt),
        ))
    };
    for m in &sp {
        let tau = f64::from(m.time_boot_ms) * 1e-3 - t0 as f64 * 1e-6;
        let want = c.trajectory.kinematics(tau).pos_l_m;
        assert!(
            (at(m) - want).xy().norm() < 0.05,
            "at {tau}: {:?} vs {want:?}",
            at(m)
        );
        assert!((f64::from(m.vx) - c.trajectory.kinematics(tau).vel_l_mps.x).abs() < 1e-3);
    }
    assert!(sends_hold(&a, Stack::ArduPilot), "hand-back in LOITER");
    assert!(
        reports(&a).iter().any(|r| r.contains("done")),
        "{:?}",
        reports(&a)
    );
    assert_eq!(e.counters().completed, 1);
    assert!(!e.flying());
    // One per engagement: still GUIDED → refused until the pilot leaves it.
    let t1 = t0 + 40 * S;
    let g = guided_mode(Stack::ArduPilot, airframe_of(Stack::ArduPilot));
    e.on_heartbeat(t1, true, g);
    let a = e.offer(t1, &c, &nav_at(home(), t1), &healthy());
    assert!(
        setpoints(&a) == 0 && reports(&a)[0].contains("re-engage"),
        "{a:?}"
    );
    e.on_heartbeat(
        t1 + S,
        true,
        hold_mode(Stack::ArduPilot, airframe_of(Stack::ArduPilot)),
    );
    e.on_heartbeat(t1 + 2 * S, true, g);
    let a = e.offer(t1 + 2 * S, &c, &nav_at(home(), t1 + 2 * S), &healthy());
    assert_eq!(setpoints(&a), 1, "{a:?}");
}

/// Starts a manoeuvre, flies 2 s, applies `disturb`, and returns what the
/// next tick at +2.1 s did.
fn abort_after(
    disturb: impl FnOnce(&mut Executor, u64),
    health: Health,
    stack: Stack,
) -> (Executor, Vec<FlyAction>) {
    let c = s_turns();
    let t0 = 10 * S;
    let mut e = ready(stack, t0);
    let a = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    assert_eq!(setpoints(&a), 1);
    let _ = fly_for(&mut e, &c, t0, 2.0, false);
    let t = t0 + 2_100_000;
    disturb(&mut e, t);
    let frame = LocalNed::new(home());
    let p = frame.ned_to_geodetic(&c.trajectory.kinematics(2.1).pos_l_m);
    let a = e.tick(t, Some(&nav_at(p, t)), &health);
    (e, a)
}

#[test]
fn every_abort_stops_the_stream_and_only_ours_hand_back() {
    let g = guided_mode(Stack::ArduPilot, airframe_of(Stack::ArduPilot));
    type Disturb = Box<dyn FnOnce(&mut Executor, u64)>;
    let cases: Vec<(&str, Disturb, Health, bool)> = vec![
        (
            "mode change",
            Box::new(move |e, t| e.on_heartbeat(t, true, 10)),
            healthy(),
            false,
        ),
        (
            "disarmed",
            Box::new(move |e, t| e.on_heartbeat(t, false, g)),
            healthy(),
            false,
        ),
        (
            "RC override",
            Box::new(|e, _| e.on_rc_override()),
            healthy(),
            false,
        ),
        (
            "GCS pause",
            Box::new(|e, _| e.on_gcs_pause()),
            healthy(),
            true,
        ),
        // The operator commanded the autopilot: our hold-mode command
        // would override the mode it chose.
        (
            "GCS mode command",
            Box::new(|e, _| e.on_gcs_mode_command()),
            healthy(),
            false,
        ),
        (
            "estimator",
            Box::new(|_, _| {}),
            Health {
                dead_reckoning: true,
                ..healthy()
            },
            true,
        ),
        ("link lost", Box::new(|_, _| {}), healthy(), false),
    ];
    for (name, disturb, health, hands_back) in cases {
        let stale = name == "link lost";
        let (mut e, a) = abort_after(
            move |e, t| {
                if !stale {
                    e.on_heartbeat(t, true, g);
                }
                disturb(e, t);
            },
            health,
            Stack::ArduPilot,
        );
        // For "link lost" the heartbeat at 10 s is now 2.1 s old: wait on.
        let a = if stale {
            e.tick(14 * S, None, &healthy())
        } else {
            a
        };
        assert_eq!(setpoints(&a), 0, "{name}: {a:?}");
        assert!(
            reports(&a)
                .iter()
                .any(|r| r.contains("aborted") && r.contains(name)),
            "{name}: {a:?}"
        );
        assert_eq!(
            sends_hold(&a, Stack::ArduPilot),
            hands_back,
            "{name}: {a:?}"
        );
        assert!(!e.flying(), "{name}");
        // Nothing more afterwards.
        e.on_heartbeat(15 * S, true, g);
        let later = e.tick(15 * S, Some(&nav_at(home(), 15 * S)), &healthy());
        assert!(later.is_empty(), "{name}: {later:?}");
        assert_eq!(e.counters().aborted.values().sum::<u64>(), 1, "{name}");
    }
}

#[test]
fn a_stick_moved_past_the_deadband_aborts_and_a_small_one_does_not() {
    let c = s_turns();
    let t0 = 10 * S;
    let mut e = ready(Stack::Px4, t0);
    e.on_rc_channels(1500, 1500, 1500);
    let _ = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    e.on_rc_channels(1560, 1450, 1500);
    let a = e.tick(
        t0 + 200_000,
        Some(&nav_at(home(), t0 + 200_000)),
        &healthy(),
    );
    assert_eq!(setpoints(&a), 1, "within the 100 µs deadband: {a:?}");
    e.on_rc_channels(1500, 1500, 1650);
    let a = e.tick(
        t0 + 400_000,
        Some(&nav_at(home(), t0 + 400_000)),
        &healthy(),
    );
    assert_eq!(setpoints(&a), 0);
    assert!(reports(&a)[0].contains("RC override"), "{a:?}");
    assert!(!sends_hold(&a, Stack::Px4), "the pilot has it");
}

#[test]
fn leaving_the_fence_in_flight_aborts_and_holds() {
    let (e, a) = abort_after(
        |e, t| {
            e.on_heartbeat(t, true, guided_mode(Stack::Px4, Airframe::FixedWing));
        },
        healthy(),
        Stack::Px4,
    );
    assert_eq!(setpoints(&a), 1);
    let mut e = e;
    let far = LocalNed::new(home()).ned_to_geodetic(&Vector3::new(400.0, 0.0, 0.0));
    let a = e.tick(13 * S, Some(&nav_at(far, 13 * S)), &healthy());
    assert_eq!(setpoints(&a), 0);
    assert!(reports(&a)[0].contains("fence"), "{a:?}");
    assert!(sends_hold(&a, Stack::Px4), "we decided: PX4 Hold");
}

/// PX4 pre-stream (`px4_prestream`): off → nothing outside OFFBOARD; on →
/// "stay as you are" setpoints (the estimate itself) while every other
/// check passes, the manoeuvre once OFFBOARD is engaged, and the stream
/// dropped when a check fails or nobody engages. ArduPilot never pre-streams.
#[test]
fn a_px4_prestream_holds_the_current_state_until_offboard_and_only_when_enabled() {
    let c = s_turns();
    let t0 = 10 * S;
    let posctl = mavins_link::autopilot::px4_custom_mode(2, 0);
    let nav = nav_at(home(), t0);
    for (prestream, stack, want) in [
        (false, Stack::Px4, 0),
        (true, Stack::ArduPilot, 0),
        (true, Stack::Px4, 1),
    ] {
        let mut e = executor(
            FlyConfig {
                px4_prestream: prestream,
                ..cfg()
            },
            true,
            stack,
        );
        e.on_heartbeat(t0, true, if stack == Stack::Px4 { posctl } else { 10 });
        let a = e.offer(t0, &c, &nav, &healthy());
        assert_eq!(setpoints(&a), want, "{prestream} {stack:?}: {a:?}");
        if want == 0 {
            assert!(reports(&a)[0].contains("not in GUIDED"), "{a:?}");
            continue;
        }
        assert!(reports(&a)[0].contains("engage OFFBOARD"), "{a:?}");
        // The pre-stream is the estimate: position, velocity, no acceleration.
        let sp = setpoint_msgs(&a);
        assert_eq!(sp[0].lat_int, (47.0f64 * 1e7).round() as i32);
        assert!(
            (sp[0].vx - 15.0).abs() < 1e-6 && sp[0].afx == 0.0,
            "{:?}",
            sp[0]
        );
        assert!(!e.flying());
        // 10 Hz while waiting.
        let mut n = 0;
        for i in 1..=20u64 {
            let t = t0 + i * 50_000;
            n += setpoints(&e.tick(t, Some(&nav_at(home(), t)), &healthy()));
        }
        assert!((9..=11).contains(&n), "{n} pre-stream setpoints in 1 s");
        // OFFBOARD engaged: the manoeuvre starts.
        let t1 = t0 + 2 * S;
        e.on_heartbeat(t1, true, guided_mode(Stack::Px4, Airframe::FixedWing));
        let a = e.tick(t1, Some(&nav_at(home(), t1)), &healthy());
        assert!(reports(&a)[0].starts_with("INS: flying S-turns"), "{a:?}");
        assert!(e.flying());
        // Disarmed while pre-streaming: dropped, nothing more.
        let mut d = executor(
            FlyConfig {
                px4_prestream: true,
                ..cfg()
            },
            true,
            Stack::Px4,
        );
        d.on_heartbeat(t0, true, posctl);
        let _ = d.offer(t0, &c, &nav, &healthy());
        d.on_heartbeat(t0 + 100_000, false, posctl);
        let a = d.tick(t0 + 200_000, Some(&nav), &healthy());
        assert!(
            setpoints(&a) == 0 && reports(&a)[0].contains("not armed"),
            "{a:?}"
        );
        assert!(d.tick(t0 + 400_000, Some(&nav), &healthy()).is_empty());
        // Nobody engages: dropped after PRESTREAM_MAX_S.
        let mut w = executor(
            FlyConfig {
                px4_prestream: true,
                ..cfg()
            },
            true,
            Stack::Px4,
        );
        w.on_heartbeat(t0, true, posctl);
        let _ = w.offer(t0, &c, &nav, &healthy());
        let late = t0 + ((PRESTREAM_MAX_S + 1.0) * 1e6) as u64;
        w.on_heartbeat(late, true, posctl);
        let a = w.tick(late, Some(&nav_at(home(), late)), &healthy());
        assert!(
            setpoints(&a) == 0 && reports(&a)[0].contains("dropped"),
            "{a:?}"
        );
    }
}

/// GIVEN the documented fixed-wing calibration flight built from cruise at
/// 15 m/s north (151 s with lead-in and settling, banked up to 44°, up to
/// 1.9 km from the start)
/// WHEN it is offered under the default limits, then under limits and a
/// fence the operator raised for it
/// THEN the default limits refuse it naming its length; the raised ones fly
/// it end to end as one engagement — 10 Hz setpoints on its trajectory, the
/// hand-back in LOITER, one manoeuvre completed.
#[test]
fn the_calibration_flight_is_one_engagement_inside_raised_limits() {
    use mavins_core::maneuver::calibration_flight;
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(15.0, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    let c = Candidate::build(
        crate::advice::CALIBRATION_FLIGHT_NAME,
        VehicleKind::Fixedwing,
        start,
        calibration_flight(VehicleKind::Fixedwing),
    )
    .expect("flyable");
    let t0 = 10 * S;
    let mut e = ready(Stack::ArduPilot, t0);
    let a = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    assert_eq!(setpoints(&a), 0);
    assert!(reports(&a)[0].contains("lasts"), "{:?}", reports(&a));
    let raised = EnvelopeLimits {
        max_duration_s: 300.0,
        max_tilt_rad: 45f64.to_radians(),
        max_radius_m: 2500.0,
        max_deviation_m: 2500.0,
        ..EnvelopeLimits::default()
    };
    assert!(c.envelope.exceeds(&raised).is_none(), "{:?}", c.envelope);
    let mut e = Executor::new(
        FlyConfig {
            enabled: true,
            fence_radius_m: 2500.0,
            ..FlyConfig::default()
        },
        true,
        raised,
        Stack::Px4,
        Airframe::FixedWing,
        SYS,
        0.0,
    );
    e.on_heartbeat(t0, true, guided_mode(Stack::Px4, Airframe::FixedWing));
    let _ = e.tick(t0, Some(&nav_at(home(), t0)), &healthy());
    let a = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    assert!(
        reports(&a)[0].starts_with("INS: flying calibration flight"),
        "{:?}",
        reports(&a)
    );
    assert_eq!(
        e.flying_name(),
        Some(crate::advice::CALIBRATION_FLIGHT_NAME)
    );
    let a = fly_for(&mut e, &c, t0, c.duration_s + 1.0, true);
    let n = setpoints(&a) + 1;
    let want = (c.duration_s * 10.0).round() as usize;
    println!(
        "calibration flight {:.0} s: {n} setpoints (want {want})",
        c.duration_s
    );
    assert!(n.abs_diff(want) <= 2, "{n} setpoints vs {want}");
    assert!(sends_hold(&a, Stack::Px4), "hand-back in AUTO.LOITER");
    assert_eq!(e.counters().completed, 1);
    assert!(!e.flying());
    assert_eq!(e.flying_name(), None);
}

/// GIVEN a manoeuvre flown to its end (the hold-mode command sent) WHEN
/// the autopilot refuses that command THEN a critical STATUSTEXT tells the
/// pilot to take over, and it is counted; an accepted one, an ACK of
/// another command, or one with no hand-back outstanding say nothing.
#[test]
fn a_refused_hand_back_tells_the_pilot_to_take_over() {
    use mavins_link::dialect::{MavCmd, MavResult};
    let c = s_turns();
    let t0 = 10 * S;
    for (result, warns) in [
        (MavResult::MAV_RESULT_DENIED, true),
        (MavResult::MAV_RESULT_FAILED, true),
        (MavResult::MAV_RESULT_ACCEPTED, false),
    ] {
        let mut e = ready(Stack::ArduPilot, t0);
        // No hand-back outstanding yet.
        let before = e.on_command_ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED);
        assert!(before.is_empty(), "{before:?}");
        let _ = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
        let a = fly_for(&mut e, &c, t0, c.duration_s + 1.0, true);
        assert!(sends_hold(&a, Stack::ArduPilot));
        let other = e.on_command_ack(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, result);
        assert!(other.is_empty());
        let a = e.on_command_ack(MavCmd::MAV_CMD_DO_SET_MODE, result);
        let texts = reports(&a);
        assert_eq!(!texts.is_empty(), warns, "{result:?}: {a:?}");
        if warns {
            assert!(texts[0].contains("hold refused") && texts[0].contains("take over"));
            assert!(texts[0].len() <= 50);
            assert!(matches!(
                a[0],
                FlyAction::Report(MavSeverity::MAV_SEVERITY_CRITICAL, _)
            ));
        }
        assert_eq!(e.counters().hand_backs_refused, u64::from(warns));
        // Answered: a second ACK says nothing.
        assert!(e
            .on_command_ack(MavCmd::MAV_CMD_DO_SET_MODE, result)
            .is_empty());
    }
}

/// (value, time s) pairs.
type Timed = Vec<(f64, f64)>;

/// The bank targets (roll, deg; time, s) and altitude targets (m; time, s)
/// among `actions`; panics on any other flight command.
fn plane_commands(actions: &[FlyAction]) -> (Timed, Timed) {
    let (mut banks, mut alts) = (Vec::new(), Vec::new());
    for a in actions {
        let FlyAction::Send(m) = a else { continue };
        match &**m {
            MavMessage::SET_ATTITUDE_TARGET(t) => {
                assert_eq!(t.type_mask, plane_guided::BANK_ONLY_MASK);
                let f = plane_guided::decode_forced_attitude(m)
                    .expect("attitude target")
                    .expect("valid");
                assert_eq!((f.pitch_rad, f.yaw_rad, f.throttle), (None, None, None));
                let roll = f.roll_rad.expect("roll forced");
                banks.push((roll.to_degrees(), f64::from(t.time_boot_ms) * 1e-3));
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(g) => {
                assert_eq!(g.type_mask, plane_guided::altitude_only_mask());
                alts.push((f64::from(g.alt), f64::from(g.time_boot_ms) * 1e-3));
            }
            MavMessage::COMMAND_LONG(_) => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    (banks, alts)
}

/// GIVEN ArduPlane (its GUIDED takes a forced roll and an altitude, no
/// position targets) WHEN the S-turns are flown THEN the same start checks
/// gate it, it streams the trajectory's bank at 10 Hz (SET_ATTITUDE_TARGET,
/// the roll alone forced) and its altitude at 2 Hz, corrects a course
/// error within the tilt limit, stops at a mode change, and hands back in
/// Plane's LOITER at the end.
#[test]
fn arduplane_flies_the_bank_schedule_and_the_altitude_inside_the_same_checks() {
    let c = s_turns();
    let (stack, af) = (Stack::ArduPilot, Airframe::FixedWing);
    // A geoid undulation of 47 m: altitudes go out AMSL, h − N.
    let n_geoid = 47.0;
    let plane = |cfg: FlyConfig, cli: bool| {
        Executor::new(cfg, cli, EnvelopeLimits::default(), stack, af, SYS, n_geoid)
    };
    let sends = |a: &[FlyAction]| a.iter().any(|x| matches!(x, FlyAction::Send(_)));
    let t0 = 10 * S;
    let nav0 = nav_at(home(), t0);
    let h = healthy();
    // Refused, nothing sent: not enabled, then not in GUIDED.
    let mut off = plane(
        FlyConfig {
            enabled: false,
            ..cfg()
        },
        true,
    );
    off.on_heartbeat(t0, true, guided_mode(stack, af));
    let a = off.offer(t0, &c, &nav0, &h);
    assert!(
        !sends(&a) && reports(&a)[0].contains("not enabled"),
        "{a:?}"
    );
    let mut e = plane(cfg(), true);
    e.on_heartbeat(t0, true, hold_mode(stack, af));
    let _ = e.tick(t0, Some(&nav0), &h);
    let a = e.offer(t0, &c, &nav0, &h);
    assert!(!sends(&a) && reports(&a)[0].contains("GUIDED"), "{a:?}");
    // Engaged: flown along the candidate, the estimate on its trajectory.
    e.on_heartbeat(t0, true, guided_mode(stack, af));
    let mut out = e.offer(t0, &c, &nav0, &h);
    assert!(
        reports(&out)[0].starts_with("INS: flying S-turns"),
        "{out:?}"
    );
    let frame = LocalNed::new(home());
    let nav_on = |tau: f64, t: u64, course_offset_rad: f64| {
        let k = c.trajectory.kinematics(tau.min(c.duration_s));
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), course_offset_rad);
        NavOutput {
            vel_ned_mps: r * k.vel_l_mps,
            ..nav_at(frame.ned_to_geodetic(&k.pos_l_m), t)
        }
    };
    let n = ((c.duration_s + 1.0) * 50.0) as u64;
    for i in 1..=n {
        let t = t0 + i * 20_000;
        if i % 50 == 0 {
            e.on_heartbeat(t, true, guided_mode(stack, af));
        }
        let tau = (t - t0) as f64 * 1e-6;
        out.extend(e.tick(t, Some(&nav_on(tau, t, 0.0)), &h));
    }
    let (banks, alts) = plane_commands(&out);
    let want = (c.duration_s * 10.0).round() as usize;
    assert!(
        banks.len().abs_diff(want) <= 2,
        "{} bank targets vs {want}",
        banks.len()
    );
    let want = (c.duration_s * 2.0).round() as usize;
    assert!(
        alts.len().abs_diff(want) <= 2,
        "{} altitude targets vs {want}",
        alts.len()
    );
    let t0_s = t0 as f64 * 1e-6;
    let mut max_bank = 0.0f64;
    for (roll, t) in &banks {
        let k = c.trajectory.kinematics(t - t0_s);
        let (planned, _, _) = euler_from_quat(&k.q_lb);
        assert!(
            (roll - planned.to_degrees()).abs() < 0.5,
            "at {t}: {roll}° vs {planned}"
        );
        max_bank = max_bank.max(roll.abs());
    }
    assert!(max_bank > 15.0, "the S-turns bank: {max_bank}°");
    for (alt, t) in &alts {
        let k = c.trajectory.kinematics(t - t0_s);
        let want = frame.ned_to_geodetic(&k.pos_l_m).h_m - n_geoid;
        assert!((alt - want).abs() < 0.1, "at {t}: {alt} vs {want} m AMSL");
    }
    assert!(sends_plane_loiter(&out), "hand-back in Plane's LOITER");
    assert_eq!(e.counters().completed, 1);
    assert!(e.counters().altitude_targets_sent >= 2);
    // A course error: flying 10° left of the plan on the first straight
    // leg, the bank turns right, inside the 35° tilt limit; 90° off, it is
    // clipped to that limit.
    let (mut e, t1) = (plane(cfg(), true), t0 + 100 * S);
    e.on_heartbeat(t1, true, guided_mode(stack, af));
    let _ = e.tick(t1, Some(&nav_at(home(), t1)), &h);
    let _ = e.offer(t1, &c, &nav_at(home(), t1), &h);
    let a = e.tick(
        t1 + 200_000,
        Some(&nav_on(0.2, t1 + 200_000, -10f64.to_radians())),
        &h,
    );
    let (b, _) = plane_commands(&a);
    assert!(b[0].0 > 5.0 && b[0].0 <= 35.0, "{b:?}");
    let a = e.tick(
        t1 + 400_000,
        Some(&nav_on(0.4, t1 + 400_000, -FRAC_PI_2)),
        &h,
    );
    let (b, _) = plane_commands(&a);
    assert!((b[0].0 - 35.0).abs() < 1e-6, "{b:?}");
    // A cross-track offset on course: 20 m right of the first straight
    // leg (flying north, so 20 m east), the bank turns left, back to it.
    let k = c.trajectory.kinematics(0.5);
    let off_track = NavOutput {
        vel_ned_mps: k.vel_l_mps,
        ..nav_at(
            frame.ned_to_geodetic(&(k.pos_l_m + Vector3::new(0.0, 20.0, 0.0))),
            t1 + 500_000,
        )
    };
    let (roll_ff, _, _) = euler_from_quat(&k.q_lb);
    let a = e.tick(t1 + 500_000, Some(&off_track), &h);
    let (b, _) = plane_commands(&a);
    assert!(
        b[0].0 < roll_ff.to_degrees() - 2.0,
        "{b:?} vs planned {roll_ff}"
    );
    // A mode change stops the stream at once, and nothing follows.
    e.on_heartbeat(t1 + 550_000, true, hold_mode(stack, af));
    let a = e.tick(t1 + 600_000, Some(&nav_on(0.6, t1 + 600_000, 0.0)), &h);
    assert!(plane_commands(&a).0.is_empty(), "{a:?}");
    assert!(
        reports(&a).iter().any(|r| r.contains("mode change")),
        "{a:?}"
    );
    let a = e.tick(t1 + 800_000, Some(&nav_on(0.8, t1 + 800_000, 0.0)), &h);
    assert!(a.is_empty(), "{a:?}");
}

fn sends_plane_loiter(actions: &[FlyAction]) -> bool {
    let want = hold_mode(Stack::ArduPilot, Airframe::FixedWing);
    actions.iter().any(|a| match a {
        FlyAction::Send(m) => matches!(&**m, MavMessage::COMMAND_LONG(c)
            if c.command == mavins_link::dialect::MavCmd::MAV_CMD_DO_SET_MODE
                && c.param2 as u32 == want),
        _ => false,
    })
}

/// GIVEN the fixed-wing catalogue WHEN judged for ArduPlane (only the
/// roll forced, the altitude and airspeed through TECS) THEN what needs
/// pitch is refused with its reason and never flown, the turns are flown,
/// and the speed pulse only when it asks no quicker an airspeed change
/// than `plane_max_speed_rate_mps2` (0.8: the default 3 s pulse asks 2.2
/// and is refused; a 9 s one is flown); every other stack can fly all of
/// them. A speed pulse is refused at the start checks while the airspeed
/// (VFR_HUD) is unknown or stale.
#[test]
fn arduplane_refuses_what_it_cannot_be_steered_through() {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(20.0, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    let cands = catalogue(VehicleKind::Fixedwing, start, &CatalogueParams::default());
    let mut refused = Vec::new();
    for c in &cands {
        for s in [Steering::PositionTargets, Steering::VelocityTargets] {
            assert_eq!(steerable(s, &cfg(), c), Ok(()), "{}", c.name);
        }
        if let Err(why) = steerable(Steering::BankAndAltitude, &cfg(), c) {
            assert!(
                Refusal::NotSteerable(why.clone()).text().len() <= 50,
                "{why}"
            );
            refused.push((c.name.clone(), why));
        }
    }
    println!("{refused:?}");
    let names: Vec<&str> = refused.iter().map(|r| r.0.as_str()).collect();
    assert!(
        names.iter().any(|n| n.starts_with("pitch doublet")),
        "{refused:?}"
    );
    assert!(names.iter().any(|n| n.starts_with("climb")), "{refused:?}");
    let quick = refused
        .iter()
        .find(|r| r.0.starts_with("speed pulse"))
        .map(|r| r.1.as_str());
    assert_eq!(quick, Some("ArduPlane: speed rate 2.2 > 0.8m/s2"));
    for flown in [
        "S-turns",
        "figure eight",
        "roll doublet",
        "right turn",
        "straight on",
    ] {
        assert!(
            !names.iter().any(|n| n.starts_with(flown)),
            "{flown}: {refused:?}"
        );
    }
    // A 9 s pulse asks less than 0.8 m/s²: flyable, as a speed change.
    let slow = CatalogueParams {
        pulse_s: 9.0,
        ..CatalogueParams::default()
    };
    let pulse = catalogue(VehicleKind::Fixedwing, start, &slow)
        .into_iter()
        .find(|c| c.name.starts_with("speed pulse"))
        .expect("in the catalogue");
    assert_eq!(steerable(Steering::BankAndAltitude, &cfg(), &pulse), Ok(()));
    assert!(changes_speed(&pulse));
    println!("9 s pulse: {:.2} m/s2", peak_accelerations(&pulse).0);
    // And the executor refuses it at its start checks without an airspeed
    // (with limits it fits: it flies 447 m from its start).
    let (stack, af) = (Stack::ArduPilot, Airframe::FixedWing);
    let mut e = Executor::new(
        cfg(),
        true,
        super::tests::plane_speed::wide(),
        stack,
        af,
        SYS,
        0.0,
    );
    let t = 10 * S;
    e.on_heartbeat(t, true, guided_mode(stack, af));
    let sensor = plane_speed::AIRSPEED_SENSOR;
    e.on_sys_status(t, sensor, sensor, sensor);
    let _ = e.tick(t, Some(&nav_at(home(), t)), &healthy());
    let a = e.offer(t, &pulse, &nav_at(home(), t), &healthy());
    assert!(
        matches!(a.as_slice(), [FlyAction::Refused(Refusal::NotSteerable(_))]),
        "{a:?}"
    );
    assert!(
        reports(&a)[0] == "INS: fly refused: ArduPlane: no airspeed (VFR_HUD)",
        "{a:?}"
    );
    // An airspeed 2.1 s old is as unknown.
    e.on_vfr_hud(t - 2_100_000, 20.0);
    let a = e.offer(t, &pulse, &nav_at(home(), t), &healthy());
    assert!(reports(&a)[0].contains("no airspeed"), "{a:?}");
}

/// GIVEN a manoeuvre with a name too long for a STATUSTEXT WHEN flown to
/// its end THEN the done message keeps its ` done, hold` (the GCS plugin
/// reads it) and fits 50 bytes, the name shortened.
#[test]
fn a_long_name_keeps_the_done_message_whole() {
    let mut c = s_turns();
    c.name = "figure eight with a very long descriptive name ääää".into();
    let t0 = 10 * S;
    let mut e = ready(Stack::ArduPilot, t0);
    let _ = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    let a = fly_for(&mut e, &c, t0, c.duration_s + 1.0, true);
    let done = reports(&a)
        .into_iter()
        .find(|r| r.contains("done"))
        .expect("done");
    assert!(done.len() <= 50 && done.ends_with(" done, hold"), "{done}");
    assert!(done.starts_with("INS: figure eight with a very"), "{done}");
}

/// Every refusal a COMMAND_ACK can cause fits a STATUSTEXT whole.
#[test]
fn every_command_refusal_text_fits_a_statustext() {
    use mavins_link::dialect::MavResult as R;
    for r in [
        R::MAV_RESULT_TEMPORARILY_REJECTED,
        R::MAV_RESULT_DENIED,
        R::MAV_RESULT_UNSUPPORTED,
        R::MAV_RESULT_FAILED,
        R::MAV_RESULT_CANCELLED,
        R::MAV_RESULT_COMMAND_LONG_ONLY,
        R::MAV_RESULT_COMMAND_INT_ONLY,
    ] {
        for t in [
            format!("INS: maneuver aborted (refused): speed {}", short_result(r)),
            format!("INS: hold refused ({}): take over", short_result(r)),
        ] {
            assert!(t.len() <= 50, "{t}: {} bytes", t.len());
        }
    }
}

/// GIVEN ArduPilot Rover (a position target makes it drive there and stop,
/// its velocity unused) WHEN a manoeuvre is flown THEN only velocity
/// targets go out (position, acceleration and yaw ignored): the planned
/// velocity on the track, corrected towards it off the track (at most
/// 2 m/s), level.
#[test]
fn a_moving_rover_is_steered_by_velocity_alone() {
    let (mut e, c, t0, mut out) = rover_flying_s_turns();
    let (stack, af) = (Stack::ArduPilot, Airframe::Rover);
    let frame = LocalNed::new(home());
    // On the track for 4 s, then 4 m west of it.
    for i in 1..=250u64 {
        let t = t0 + i * 20_000;
        if i % 50 == 0 {
            e.on_heartbeat(t, true, guided_mode(stack, af));
        }
        let tau = (t - t0) as f64 * 1e-6;
        let k = c.trajectory.kinematics(tau);
        let west = if tau > 4.0 {
            Vector3::new(0.0, -4.0, 0.0)
        } else {
            Vector3::zeros()
        };
        let nav = NavOutput {
            vel_ned_mps: k.vel_l_mps,
            ..nav_at(frame.ned_to_geodetic(&(k.pos_l_m + west)), t)
        };
        out.extend(e.tick(t, Some(&nav), &healthy()));
    }
    let sp = setpoint_msgs(&out);
    assert!(
        sp.len() >= 48,
        "{} velocity targets; {:?}; {} s",
        sp.len(),
        reports(&out),
        c.duration_s
    );
    for m in &sp {
        assert_eq!(m.type_mask, command::velocity_only_mask());
        let tau = f64::from(m.time_boot_ms) * 1e-3 - t0 as f64 * 1e-6;
        let k = c.trajectory.kinematics(tau);
        let v = Vector3::new(f64::from(m.vx), f64::from(m.vy), f64::from(m.vz));
        assert_eq!(v.z, 0.0);
        let dv = v - Vector3::new(k.vel_l_mps.x, k.vel_l_mps.y, 0.0);
        if tau < 3.9 {
            assert!(dv.norm() < 1e-3, "on the track at {tau}: {dv:?}");
        } else if tau > 4.1 {
            // 4 m off at 0.5 /s: 2 m/s east, the correction's limit.
            assert!(
                (dv - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-3,
                "at {tau}: {dv:?}"
            );
        }
    }
}

/// GIVEN ArduPilot Rover at rest WHEN a spot turn is flown THEN it goes
/// out as heading targets alone, the planned yaw (a velocity of zero would
/// turn Rover to its direction: north).
#[test]
fn a_stopped_rover_turns_on_the_spot_by_heading_targets() {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::zeros(),
        yaw_rad: 0.3,
    };
    let c = catalogue(VehicleKind::Rover, start, &CatalogueParams::default())
        .into_iter()
        .find(|c| c.name.starts_with("yaw") && c.name.contains("180"))
        .expect("a spot turn in the catalogue");
    let (stack, af) = (Stack::ArduPilot, Airframe::Rover);
    let mut e = Executor::new(cfg(), true, EnvelopeLimits::default(), stack, af, SYS, 0.0);
    let t0 = 10 * S;
    // The estimate 1 m east of the spot (GPS noise): still the heading
    // alone, no correction that would drive the rover off the spot.
    let frame = LocalNed::new(home());
    let east = frame.ned_to_geodetic(&Vector3::new(0.0, 1.0, 0.0));
    let still = |t: u64| NavOutput {
        vel_ned_mps: Vector3::zeros(),
        position: east,
        ..on_plan(&c, (t - t0) as f64 * 1e-6, t)
    };
    e.on_heartbeat(t0, true, guided_mode(stack, af));
    let _ = e.tick(t0, Some(&nav_at(home(), t0)), &healthy());
    let mut out = e.offer(t0, &c, &nav_at(home(), t0), &healthy());
    assert!(reports(&out)[0].starts_with("INS: flying yaw"), "{out:?}");
    let n = (c.duration_s * 50.0) as u64;
    for i in 1..n {
        let t = t0 + i * 20_000;
        if i % 50 == 0 {
            e.on_heartbeat(t, true, guided_mode(stack, af));
        }
        out.extend(e.tick(t, Some(&still(t)), &healthy()));
    }
    let sp = setpoint_msgs(&out);
    assert!(
        sp.len() as f64 >= c.duration_s * 9.0,
        "{} targets",
        sp.len()
    );
    let mut turned = 0.0f64;
    for m in &sp {
        assert_eq!(m.type_mask, command::heading_only_mask(), "{m:?}");
        let tau = f64::from(m.time_boot_ms) * 1e-3 - t0 as f64 * 1e-6;
        let (_, _, yaw) = euler_from_quat(&c.trajectory.kinematics(tau).q_lb);
        let d = mavins_core::geodesy::wrap_pi(f64::from(m.yaw) - yaw);
        assert!(d.abs() < 1e-5, "at {tau}: {} vs {yaw}", m.yaw);
        turned = turned.max(mavins_core::geodesy::wrap_pi(yaw - 0.3).abs());
    }
    assert!(turned > 2.5, "the spot turn turns: {turned} rad");
}

/// GIVEN ArduPilot Rover slowing to a stop at the end of a speed pulse
/// WHEN its estimate is ahead of the plan (it overshot) THEN the velocity
/// target never points back (Rover would turn round): the correction
/// slows it to no less than half the planned speed.
#[test]
fn a_rover_ahead_of_its_plan_is_slowed_not_turned_round() {
    let (mut e, c, t0, _) = rover_flying_s_turns();
    // 5 m ahead along the track at 0.5 s: the correction (2 m/s back,
    // clipped) would reverse a 3 m/s plan; it is held to −1.5 m/s.
    let frame = LocalNed::new(home());
    let k = c.trajectory.kinematics(0.5);
    let ahead = k.pos_l_m + k.vel_l_mps.normalize() * 5.0;
    let nav = NavOutput {
        vel_ned_mps: k.vel_l_mps,
        ..nav_at(frame.ned_to_geodetic(&ahead), t0 + 500_000)
    };
    let a = e.tick(t0 + 500_000, Some(&nav), &healthy());
    let sp = setpoint_msgs(&a);
    let v = Vector3::new(f64::from(sp[0].vx), f64::from(sp[0].vy), 0.0);
    let planned = Vector3::new(k.vel_l_mps.x, k.vel_l_mps.y, 0.0);
    let along = v.dot(&planned) / planned.norm();
    assert!(
        (along - 0.5 * planned.norm()).abs() < 1e-3,
        "along-track {along} m/s of a planned {}",
        planned.norm()
    );
}

/// ArduPilot Rover driving north at 3 m/s, engaged at 10 s on the rover
/// catalogue's S-turns: the executor, the candidate, the start time, and
/// what the offer returned.
fn rover_flying_s_turns() -> (Executor, Candidate, u64, Vec<FlyAction>) {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(3.0, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    let c = catalogue(VehicleKind::Rover, start, &CatalogueParams::default())
        .into_iter()
        .find(|c| c.name == "S-turns 45 deg")
        .expect("in the catalogue");
    let (stack, af) = (Stack::ArduPilot, Airframe::Rover);
    let mut e = Executor::new(cfg(), true, EnvelopeLimits::default(), stack, af, SYS, 0.0);
    let t0 = 10 * S;
    let nav0 = NavOutput {
        vel_ned_mps: Vector3::new(3.0, 0.0, 0.0),
        ..nav_at(home(), t0)
    };
    e.on_heartbeat(t0, true, guided_mode(stack, af));
    let _ = e.tick(t0, Some(&nav0), &healthy());
    let out = e.offer(t0, &c, &nav0, &healthy());
    assert!(
        reports(&out)[0].starts_with("INS: flying S-turns"),
        "{out:?}"
    );
    (e, c, t0, out)
}
