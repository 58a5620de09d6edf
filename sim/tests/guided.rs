//! Guided / offboard flight, sans I/O: GIVEN a scenario and an emulated
//! autopilot, WHEN mode changes, arming and SET_POSITION_TARGET_* setpoints
//! arrive at given simulation times, THEN the truth, the answers and the
//! HEARTBEATs are the stack's.

use std::f64::consts::{FRAC_PI_2, TAU};

use mavins_core::geodesy::LocalNed;
use mavins_link::autopilot::Airframe;
use mavins_link::dialect::{
    MavCmd, MavFrame, MavModeFlag, MavResult, PositionTargetTypemask as Tm, COMMAND_LONG_DATA,
    SET_POSITION_TARGET_GLOBAL_INT_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavins_link::{outbound, MavHeader, MavMessage};
use mavins_sim::autopilot::guidance::GuidanceCounters;
use mavins_sim::autopilot::modes::{custom_mode, FlightMode};
use mavins_sim::autopilot::{Autopilot, AutopilotConfig, Flavour};
use mavins_sim::{Scenario, SimEvent, Simulation};
use nalgebra::Vector3;

/// A multirotor hovering 20 m above the origin for 200 s.
fn hover_scenario() -> Scenario {
    let text = r#"
name = "hover"
vehicle = "multirotor"
seed = 5
[origin]
lat_deg = 47.4
lon_deg = 8.5
h_m = 500.0
[initial]
height_m = 20.0
[imu]
rate_hz = 200
grade = "consumer"
[[segment]]
kind = "hover"
duration_s = 200.0
"#;
    Scenario::from_toml_str(text, "hover").expect("hover scenario parses")
}

fn fixedwing_scenario() -> Scenario {
    Scenario::builtin("fixedwing").expect("built-in")
}

fn survey_scenario() -> Scenario {
    Scenario::builtin("survey").expect("built-in")
}

/// The autopilot and simulation under test, and what was sent.
struct Rig {
    ap: Autopilot,
    sim: Simulation,
    /// Everything the autopilot sent, with the simulation time.
    sent: Vec<(u64, MavMessage)>,
    /// Every simulation event.
    events: Vec<SimEvent>,
    now_us: u64,
    /// Time `schedule` was last asked for (events can share a time).
    scheduled_us: Option<u64>,
}

fn peer() -> MavHeader {
    outbound::header(1, outbound::DEFAULT_COMPONENT_ID)
}

impl Rig {
    fn new(scenario: &Scenario, cfg: AutopilotConfig) -> Self {
        Self {
            ap: Autopilot::new(cfg, scenario),
            sim: Simulation::new(scenario, 11).expect("builds"),
            sent: Vec::new(),
            events: Vec::new(),
            now_us: 0,
            scheduled_us: None,
        }
    }

    fn flavour(scenario: &Scenario, flavour: Flavour) -> Self {
        Self::new(scenario, AutopilotConfig::new(flavour))
    }

    /// Delivers `msg` now; returns the answers.
    fn send(&mut self, msg: &MavMessage) -> Vec<MavMessage> {
        let mut out = Vec::new();
        self.ap
            .on_message(&peer(), msg, self.now_us, &mut self.sim, &mut out);
        self.sent
            .extend(out.iter().cloned().map(|m| (self.now_us, m)));
        out
    }

    /// Runs the events up to `until_us`; before each event at `t`,
    /// `schedule(t)` gives the messages to deliver then.
    fn run(&mut self, until_us: u64, mut schedule: impl FnMut(u64) -> Vec<MavMessage>) {
        let mut out = Vec::new();
        while self.now_us < until_us {
            let Some(ev) = self.sim.next_event() else {
                break;
            };
            self.now_us = ev.t_us();
            if self.scheduled_us != Some(self.now_us) {
                self.scheduled_us = Some(self.now_us);
                for m in schedule(self.now_us) {
                    self.send(&m);
                }
            }
            self.ap.on_event(&ev, &mut self.sim, &mut out);
            self.sent.extend(out.drain(..).map(|m| (ev.t_us(), m)));
            self.events.push(ev);
        }
    }

    fn counters(&self) -> GuidanceCounters {
        *self.ap.guidance_counters()
    }

    fn pos(&self, t_s: f64) -> Vector3<f64> {
        self.sim.flat_at(t_s).pos_m
    }

    /// The last HEARTBEAT's (custom_mode, armed).
    fn heartbeat(&self) -> (u32, bool) {
        let hb = self
            .sent
            .iter()
            .rev()
            .find_map(|(_, m)| match m {
                MavMessage::HEARTBEAT(h) => Some(h.clone()),
                _ => None,
            })
            .expect("a HEARTBEAT");
        assert!(hb
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
        (
            hb.custom_mode,
            hb.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        )
    }
}

/// Every `period_us` from `from_us` to `to_us` (inclusive of the first).
fn every(t: u64, from_us: u64, to_us: u64, period_us: u64) -> bool {
    t >= from_us && t <= to_us && (t - from_us) % period_us == 0
}

fn command(command: MavCmd, p: [f32; 3]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

/// DO_SET_MODE for `mode` as `flavour` encodes it.
fn set_mode(flavour: Flavour, airframe: Airframe, mode: FlightMode) -> MavMessage {
    let cm = custom_mode(flavour, airframe, mode);
    let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
    match flavour {
        Flavour::Px4 => command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                custom,
                ((cm >> 16) & 0xFF) as f32,
                ((cm >> 24) & 0xFF) as f32,
            ],
        ),
        Flavour::ArduPilot => command(MavCmd::MAV_CMD_DO_SET_MODE, [custom, cm as f32, 0.0]),
    }
}

fn ack(out: &[MavMessage]) -> (MavCmd, MavResult) {
    match out {
        [MavMessage::COMMAND_ACK(a)] => (a.command, a.result),
        other => panic!("expected one COMMAND_ACK, got {other:?}"),
    }
}

/// Position, velocity, acceleration and yaw of a setpoint.
#[derive(Debug, Clone, Copy)]
struct Sp {
    p: Vector3<f64>,
    v: Vector3<f64>,
    a: Vector3<f64>,
    yaw: f64,
    yaw_rate: f64,
}

/// A circle of radius `r` about `c` (NED; `c.z` the down position), flown
/// clockwise at `speed` from angle `th0` at `t0_s`.
fn circle(t_s: f64, t0_s: f64, r: f64, speed: f64, c: Vector3<f64>, th0: f64) -> Sp {
    let w = speed / r;
    let th = th0 + w * (t_s - t0_s);
    let (s, co) = th.sin_cos();
    Sp {
        p: c + Vector3::new(r * co, r * s, 0.0),
        v: Vector3::new(-s, co, 0.0) * speed,
        a: Vector3::new(-co, -s, 0.0) * (speed * w),
        yaw: (th + FRAC_PI_2).rem_euclid(TAU),
        yaw_rate: w,
    }
}

fn local_ned(sp: &Sp, mask: Tm) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: sp.p.x as f32,
        y: sp.p.y as f32,
        z: sp.p.z as f32,
        vx: sp.v.x as f32,
        vy: sp.v.y as f32,
        vz: sp.v.z as f32,
        afx: sp.a.x as f32,
        afy: sp.a.y as f32,
        afz: sp.a.z as f32,
        yaw: sp.yaw as f32,
        yaw_rate: sp.yaw_rate as f32,
        type_mask: mask,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    })
}

fn velocity_only(v: Vector3<f64>) -> MavMessage {
    let sp = Sp {
        p: Vector3::repeat(f64::NAN),
        v,
        a: Vector3::repeat(f64::NAN),
        yaw: f64::NAN,
        yaw_rate: f64::NAN,
    };
    let mask = mavins_link::command::velocity_only_mask();
    local_ned(&sp, mask)
}

fn airframe(s: &Scenario) -> Airframe {
    match s.vehicle {
        mavins_sim::VehicleKind::Multirotor => Airframe::Multirotor,
        mavins_sim::VehicleKind::Fixedwing => Airframe::FixedWing,
        mavins_sim::VehicleKind::Rover => Airframe::Rover,
    }
}

/// Streams a circle at 10 Hz from 1 s, switching into guided at 2.5 s
/// (PX4 needs the stream first); returns the rig after `end_s`.
fn fly_circle(
    scenario: &Scenario,
    flavour: Flavour,
    r: f64,
    speed: f64,
    end_s: f64,
) -> (Rig, impl Fn(f64) -> Sp) {
    let mut rig = Rig::flavour(scenario, flavour);
    // The circle starts where the vehicle is at 1 s, tangent to its course
    // (north for the hover), turning right.
    let t0 = 1.0;
    let start = rig.sim.flat_at(t0);
    let v = start.vel_mps;
    let course = if v.xy().norm() > 1.0 {
        v.y.atan2(v.x)
    } else {
        0.0
    };
    // Centre to the right of the course; angle of the start seen from it.
    let right = Vector3::new(-course.sin(), course.cos(), 0.0);
    let centre = start.pos_m + right * r;
    let th0 = (start.pos_m - centre).y.atan2((start.pos_m - centre).x);
    let path = move |t: f64| circle(t, t0, r, speed, centre, th0);
    let af = airframe(scenario);
    rig.run((end_s * 1e6) as u64, |t| {
        let mut m = Vec::new();
        if t == 2_500_000 {
            m.push(set_mode(flavour, af, FlightMode::Guided));
        }
        if every(t, 1_000_000, u64::MAX, 100_000) {
            m.push(local_ned(&path(t as f64 * 1e-6), Tm::empty()));
        }
        m
    });
    (rig, path)
}

/// Largest |truth − path| over `[from_s, to_s]`, and the largest change of
/// acceleration over 1 ms steps (the finite-difference jerk × 1 ms).
fn tracking(rig: &Rig, path: &impl Fn(f64) -> Sp, from_s: f64, to_s: f64) -> (f64, f64) {
    let n = ((to_s - from_s) * 1000.0) as usize;
    let mut worst = 0.0f64;
    let mut da = 0.0f64;
    let mut prev = rig.sim.flat_at(from_s).acc_mps2;
    for i in 0..=n {
        let t = from_s + i as f64 * 1e-3;
        let f = rig.sim.flat_at(t);
        worst = worst.max((f.pos_m - path(t).p).norm());
        da = da.max((f.acc_mps2 - prev).norm());
        prev = f.acc_mps2;
    }
    (worst, da)
}

/// Largest jump of position, velocity and acceleration across the
/// re-plans in `(from_s, to_s]` (±1 ns).
fn jumps(rig: &Rig, from_s: f64, to_s: f64) -> f64 {
    let traj = rig.sim.truth_model().trajectory();
    traj.breakpoints()
        .into_iter()
        .filter(|&t| t > from_s && t <= to_s)
        .map(|t| {
            let (a, b) = (traj.flat(t - 1e-9), traj.flat(t + 1e-9));
            (a.pos_m - b.pos_m)
                .norm()
                .max((a.vel_mps - b.vel_mps).norm())
                .max((a.acc_mps2 - b.acc_mps2).norm())
        })
        .fold(0.0, f64::max)
}

#[test]
fn given_guided_or_offboard_when_a_circle_is_streamed_then_the_truth_follows_it() {
    for (name, scenario, r, speed) in [
        ("multirotor", hover_scenario(), 30.0, 6.0),
        ("fixed-wing", fixedwing_scenario(), 150.0, 20.0),
    ] {
        for flavour in [Flavour::Px4, Flavour::ArduPilot] {
            if name == "fixed-wing" && flavour == Flavour::ArduPilot {
                // ArduPlane follows no position targets: see
                // `given_arduplane_in_guided_when_position_targets_arrive_then_they_are_refused`.
                continue;
            }
            // GIVEN the vehicle armed in its mission mode, WHEN a circle with
            // full feed-forward is streamed at 10 Hz and guided is entered
            let (rig, path) = fly_circle(&scenario, flavour, r, speed, 60.0);
            let c = rig.counters();
            // THEN after the entry transient the truth is on the setpoint path
            let (worst, da) = tracking(&rig, &path, 20.0, 60.0);
            let (_, da_entry) = tracking(&rig, &path, 1.0, 20.0);
            let jump = jumps(&rig, 1.0, 60.0);
            println!(
                "{name} {flavour}: worst |truth − setpoint| over 20–60 s {worst:.4} m; \
                 max |Δa| per 1 ms {:.5} m/s² (entry {:.5}); max jump at {} re-plans {jump:.2e}; {}",
                da,
                da_entry,
                rig.sim.truth_model().trajectory().follow_piece_count(),
                c.one_line()
            );
            assert!(worst < 1.0, "{name} {flavour}: {worst} m");
            // AND the acceleration is continuous: no step at any re-plan,
            // and its change per ms stays at the scale of a smooth jerk
            assert!(jump < 1e-6, "{name} {flavour}: jump {jump}");
            assert!(
                da_entry < 0.02 && da < 0.005,
                "{name} {flavour}: Δa {da_entry} / {da}"
            );
            // AND the counters say what happened
            // (1.0–2.4 s, before the switch at 2.5 s)
            let before_switch = 15;
            assert_eq!(c.ignored_mode, before_switch, "{name} {flavour}");
            assert_eq!(c.executed, c.received - before_switch, "{name} {flavour}");
            assert_eq!(c.timeouts, 0);
            assert_eq!(rig.ap.flight_mode(), FlightMode::Guided);
        }
    }
}

/// GIVEN the injected fault "accepts guided targets but does not fly
/// them" (`ignore_guided_targets`) WHEN the hover's circle is streamed and
/// guided is entered — PX4 (whose OFFBOARD entry would fly the latest
/// setpoint) and ArduPilot THEN the switch is accepted, every setpoint in
/// GUIDED / OFFBOARD is counted as ignored by the fault, none executed,
/// and the vehicle holds: it never gets near the circle.
#[test]
fn given_the_ignore_targets_fault_when_a_circle_is_streamed_then_the_vehicle_holds() {
    let sc = hover_scenario();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let mut cfg = AutopilotConfig::new(flavour);
        cfg.ignore_guided_targets = true;
        let mut rig = Rig::new(&sc, cfg);
        let start = rig.pos(1.0);
        let centre = start + Vector3::new(0.0, 30.0, 0.0);
        let path = move |t: f64| circle(t, 1.0, 30.0, 6.0, centre, std::f64::consts::PI);
        let af = airframe(&sc);
        rig.run(30_000_000, |t| {
            let mut m = Vec::new();
            if t == 2_500_000 {
                m.push(set_mode(flavour, af, FlightMode::Guided));
            }
            if every(t, 1_000_000, u64::MAX, 100_000) {
                m.push(local_ned(&path(t as f64 * 1e-6), Tm::empty()));
            }
            m
        });
        let c = rig.counters();
        println!("{flavour}: {}", c.one_line());
        assert_eq!(rig.ap.flight_mode(), FlightMode::Guided, "{flavour}");
        assert_eq!(c.executed, 0, "{flavour}: {}", c.one_line());
        assert_eq!(c.ignored_fault + c.ignored_mode, c.received, "{flavour}");
        assert!(c.ignored_fault > 250, "{flavour}: {}", c.one_line());
        let moved = (rig.pos(29.0) - rig.pos(3.0)).xy().norm();
        assert!(moved < 1.0, "{flavour}: moved {moved} m while holding");
    }
}

#[test]
fn given_the_same_messages_when_run_twice_then_the_truth_is_bit_identical() {
    let sc = hover_scenario();
    let (a, _) = fly_circle(&sc, Flavour::Px4, 30.0, 6.0, 20.0);
    let (b, _) = fly_circle(&sc, Flavour::Px4, 30.0, 6.0, 20.0);
    assert_eq!(a.events, b.events);
    for i in 0..2000 {
        let t = i as f64 * 0.01;
        assert_eq!(a.sim.flat_at(t), b.sim.flat_at(t));
    }
}

#[test]
fn given_mission_mode_or_disarmed_when_setpoints_arrive_then_they_are_ignored_and_counted() {
    let sc = survey_scenario();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let af = airframe(&sc);
        let mut quiet = Rig::flavour(&sc, flavour);
        quiet.run(30_000_000, |_| Vec::new());
        let target = Sp {
            p: Vector3::new(50.0, 50.0, -30.0),
            v: Vector3::new(3.0, 0.0, 0.0),
            a: Vector3::zeros(),
            yaw: 1.0,
            yaw_rate: 0.0,
        };
        // GIVEN AUTO (the mission), WHEN setpoints stream at 10 Hz
        let mut auto = Rig::flavour(&sc, flavour);
        auto.run(30_000_000, |t| {
            if every(t, 1_000_000, 29_000_000, 100_000) {
                vec![local_ned(&target, Tm::empty())]
            } else {
                Vec::new()
            }
        });
        // THEN the truth and every sample are those of a run without them
        assert_eq!(auto.events, quiet.events, "{flavour}: AUTO");
        assert_eq!(auto.counters().ignored_mode, 281, "{flavour}");
        assert_eq!(auto.counters().executed, 0);
        // GIVEN disarmed on the ground and in guided, WHEN setpoints stream
        let mut disarmed = Rig::flavour(&sc, flavour);
        let mut answers = Vec::new();
        disarmed.run(30_000_000, |t| {
            let mut m = Vec::new();
            if t == 500_000 {
                m.push(command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 3]));
            }
            if t == 2_000_000 {
                m.push(set_mode(flavour, af, FlightMode::Guided));
            }
            if every(t, 600_000, 29_000_000, 100_000) {
                m.push(local_ned(&target, Tm::empty()));
            }
            m
        });
        for (t, m) in &disarmed.sent {
            if let MavMessage::COMMAND_ACK(a) = m {
                answers.push((*t, a.command, a.result));
            }
        }
        // THEN disarm (on the ground) and guided were accepted, the
        // setpoints ignored and counted, the truth unchanged
        assert_eq!(
            answers,
            vec![
                (
                    500_000,
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    MavResult::MAV_RESULT_ACCEPTED
                ),
                (
                    2_000_000,
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    MavResult::MAV_RESULT_ACCEPTED
                ),
            ],
            "{flavour}"
        );
        assert_eq!(disarmed.events, quiet.events, "{flavour}: disarmed");
        assert_eq!(disarmed.counters().ignored_disarmed, 285, "{flavour}");
        assert_eq!(disarmed.counters().executed, 0);
        assert_eq!(
            disarmed.heartbeat(),
            (custom_mode(flavour, af, FlightMode::Guided), false)
        );
        println!("{flavour}: AUTO {}", auto.counters().one_line());
        println!("{flavour}: disarmed {}", disarmed.counters().one_line());
    }
}

#[test]
fn given_a_setpoint_timeout_when_it_expires_then_the_vehicle_holds() {
    // GIVEN a multirotor flying 5 m/s north-east on velocity setpoints
    let sc = hover_scenario();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let af = airframe(&sc);
        let mut rig = Rig::flavour(&sc, flavour);
        let v = Vector3::new(4.0, 3.0, 0.0);
        // WHEN the stream stops at 10 s
        rig.run(40_000_000, |t| {
            let mut m = Vec::new();
            if t == 2_500_000 {
                m.push(set_mode(flavour, af, FlightMode::Guided));
            }
            if every(t, 1_000_000, 10_000_000, 100_000) {
                m.push(velocity_only(v));
            }
            m
        });
        let speed = |t: f64| rig.sim.flat_at(t).vel_mps.norm();
        let c = rig.counters();
        println!(
            "{flavour} multirotor: speed at 10 s {:.3}, 10.6 s {:.3}, 12.9 s {:.3}, 20 s {:.4}, 40 s {:.2e} m/s; {}",
            speed(10.0),
            speed(10.6),
            speed(12.9),
            speed(20.0),
            speed(40.0),
            c.one_line()
        );
        assert!((speed(10.0) - 5.0).abs() < 0.01);
        // THEN PX4 fails over to AUTO.LOITER after 0.5 s, ArduPilot stops
        // after 3 s in GUIDED; both come to rest
        let (mode, hold_by) = match flavour {
            Flavour::Px4 => (FlightMode::Hold, 11.0),
            Flavour::ArduPilot => {
                assert!((speed(12.9) - 5.0).abs() < 0.01, "still flying before 3 s");
                (FlightMode::Guided, 13.5)
            }
        };
        assert!(speed(hold_by) < 5.0 - 1e-3, "decelerating by {hold_by} s");
        assert_eq!(rig.ap.flight_mode(), mode);
        assert_eq!(rig.heartbeat(), (custom_mode(flavour, af, mode), true));
        assert!(speed(40.0) < 1e-3, "{}", speed(40.0));
        // (ArduPilot also held on entering GUIDED)
        let holds = if flavour == Flavour::Px4 { 1 } else { 2 };
        assert_eq!((c.timeouts, c.holds), (1, holds));
        let a_max = (0..30_000)
            .map(|i| rig.sim.flat_at(10.0 + i as f64 * 1e-3).acc_mps2.norm())
            .fold(0.0, f64::max);
        assert!(a_max < 4.0, "decelerates gently: {a_max}");
    }
    // GIVEN a fixed-wing climbing on velocity setpoints, WHEN they stop
    let sc = fixedwing_scenario();
    // (PX4 only: ArduPlane follows no position targets.)
    {
        let flavour = Flavour::Px4;
        let af = airframe(&sc);
        let mut rig = Rig::flavour(&sc, flavour);
        rig.run(60_000_000, |t| {
            let mut m = Vec::new();
            if t == 2_500_000 {
                m.push(set_mode(flavour, af, FlightMode::Guided));
            }
            if every(t, 1_000_000, 10_000_000, 100_000) {
                m.push(velocity_only(Vector3::new(2.0, 22.0, -1.5)));
            }
            m
        });
        // THEN it keeps flying, straight and level at its speed
        let (a, b) = (rig.sim.flat_at(20.0), rig.sim.flat_at(60.0));
        println!(
            "{flavour} fixed-wing: v(10 s) {:.2?}, v(20 s) {:.3?}, v(60 s) {:.3?}; {}",
            rig.sim.flat_at(10.0).vel_mps,
            a.vel_mps,
            b.vel_mps,
            rig.counters().one_line()
        );
        let v10 = rig.sim.flat_at(10.0).vel_mps.norm();
        assert!(
            b.vel_mps.z.abs() < 1e-3 && b.acc_mps2.norm() < 1e-3,
            "{b:?}"
        );
        assert!((b.vel_mps.norm() - v10).abs() < 0.5);
        let v_min = (0..5000)
            .map(|i| rig.sim.flat_at(10.0 + i as f64 * 0.01).vel_mps.norm())
            .fold(f64::INFINITY, f64::min);
        assert!(v_min > 20.0, "{v_min}");
        assert_eq!(rig.counters().timeouts, 1);
    }
}

#[test]
fn given_mode_and_arm_commands_when_answered_then_acks_and_heartbeats_follow() {
    let sc = hover_scenario();
    let af = Airframe::Multirotor;
    // PX4
    let mut rig = Rig::flavour(&sc, Flavour::Px4);
    rig.run(1_500_000, |_| Vec::new());
    assert_eq!(
        rig.heartbeat(),
        (custom_mode(Flavour::Px4, af, FlightMode::Mission), true)
    );
    // GIVEN no setpoint stream, WHEN OFFBOARD is asked THEN DENIED
    let out = rig.send(&set_mode(Flavour::Px4, af, FlightMode::Guided));
    assert_eq!(
        ack(&out),
        (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED)
    );
    // ... also after a too short stream (0.5 s)
    let hold = Sp {
        p: Vector3::new(0.0, 0.0, -20.0),
        v: Vector3::zeros(),
        a: Vector3::zeros(),
        yaw: 0.0,
        yaw_rate: 0.0,
    };
    rig.run(2_000_000, |t| {
        if every(t, 1_500_000, u64::MAX, 100_000) {
            vec![local_ned(&hold, Tm::empty())]
        } else {
            Vec::new()
        }
    });
    let out = rig.send(&set_mode(Flavour::Px4, af, FlightMode::Guided));
    assert_eq!(ack(&out).1, MavResult::MAV_RESULT_DENIED);
    // WHEN the stream has run 1 s THEN ACCEPTED and HEARTBEAT says OFFBOARD
    rig.run(2_600_000, |t| {
        if every(t, 1_500_000, u64::MAX, 100_000) {
            vec![local_ned(&hold, Tm::empty())]
        } else {
            Vec::new()
        }
    });
    let out = rig.send(&set_mode(Flavour::Px4, af, FlightMode::Guided));
    assert_eq!(ack(&out).1, MavResult::MAV_RESULT_ACCEPTED);
    rig.run(4_000_000, |t| {
        if every(t, 1_500_000, u64::MAX, 100_000) {
            vec![local_ned(&hold, Tm::empty())]
        } else {
            Vec::new()
        }
    });
    assert_eq!(rig.heartbeat(), (6 << 16, true));
    // SET_MODE (the message) to AUTO.LOITER: ACK as DO_SET_MODE
    #[allow(deprecated)]
    let loiter = MavMessage::SET_MODE(mavins_link::dialect::SET_MODE_DATA {
        custom_mode: (4 << 16) | (3 << 24),
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    assert_eq!(
        ack(&rig.send(&loiter)),
        (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED)
    );
    // A mode that is not emulated (POSCTL 3.0): UNSUPPORTED
    let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
    let posctl = command(MavCmd::MAV_CMD_DO_SET_MODE, [custom, 3.0, 0.0]);
    assert_eq!(ack(&rig.send(&posctl)).1, MavResult::MAV_RESULT_UNSUPPORTED);
    // Disarm in flight: DENIED; forced: ACCEPTED, HEARTBEAT disarmed; arm again
    let disarm = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 3]);
    assert_eq!(
        ack(&rig.send(&disarm)),
        (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_DENIED
        )
    );
    let force = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0, 0.0]);
    assert_eq!(ack(&rig.send(&force)).1, MavResult::MAV_RESULT_ACCEPTED);
    rig.run(5_100_000, |_| Vec::new());
    assert_eq!(rig.heartbeat(), ((4 << 16) | (3 << 24), false));
    let arm = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]);
    assert_eq!(ack(&rig.send(&arm)).1, MavResult::MAV_RESULT_ACCEPTED);
    let bad = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.5, 0.0, 0.0]);
    assert_eq!(ack(&rig.send(&bad)).1, MavResult::MAV_RESULT_DENIED);
    rig.run(6_100_000, |_| Vec::new());
    assert_eq!(rig.heartbeat(), ((4 << 16) | (3 << 24), true));
    println!("PX4: {}", rig.counters().one_line());

    // ArduPilot: GUIDED needs no stream; LOITER; STABILIZE (0) unsupported
    let mut rig = Rig::flavour(&sc, Flavour::ArduPilot);
    rig.run(1_500_000, |_| Vec::new());
    assert_eq!(rig.heartbeat(), (3, true));
    let out = rig.send(&set_mode(Flavour::ArduPilot, af, FlightMode::Guided));
    assert_eq!(
        ack(&out),
        (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED)
    );
    rig.run(2_600_000, |_| Vec::new());
    assert_eq!(rig.heartbeat(), (4, true));
    let stabilize = command(MavCmd::MAV_CMD_DO_SET_MODE, [custom, 0.0, 0.0]);
    assert_eq!(
        ack(&rig.send(&stabilize)).1,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    let no_custom = command(MavCmd::MAV_CMD_DO_SET_MODE, [0.0, 5.0, 0.0]);
    assert_eq!(
        ack(&rig.send(&no_custom)).1,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    let out = rig.send(&set_mode(Flavour::ArduPilot, af, FlightMode::Hold));
    assert_eq!(ack(&out).1, MavResult::MAV_RESULT_ACCEPTED);
    rig.run(3_600_000, |_| Vec::new());
    assert_eq!(rig.heartbeat(), (5, true));
    // Plane numbers: GUIDED 15, LOITER 12, AUTO 10
    let fw = fixedwing_scenario();
    let mut plane = Rig::flavour(&fw, Flavour::ArduPilot);
    plane.run(1_100_000, |_| Vec::new());
    assert_eq!(plane.heartbeat(), (10, true));
    let out = plane.send(&set_mode(
        Flavour::ArduPilot,
        Airframe::FixedWing,
        FlightMode::Guided,
    ));
    assert_eq!(ack(&out).1, MavResult::MAV_RESULT_ACCEPTED);
    plane.run(2_100_000, |_| Vec::new());
    assert_eq!(plane.heartbeat(), (15, true));
    let copter_guided = command(MavCmd::MAV_CMD_DO_SET_MODE, [custom, 4.0, 0.0]);
    assert_eq!(
        ack(&plane.send(&copter_guided)).1,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    println!("ArduPilot: {}", rig.counters().one_line());
}

#[test]
fn given_a_fixedwing_when_asked_below_its_minimum_speed_then_it_refuses_and_counts() {
    let sc = fixedwing_scenario();
    // (PX4 only: ArduPlane follows no position targets.)
    {
        let flavour = Flavour::Px4;
        let af = airframe(&sc);
        // GIVEN a fixed-wing in guided on a 20 m/s velocity stream
        let fly = |slow_from_us: u64| {
            let mut rig = Rig::flavour(&sc, flavour);
            rig.run(20_000_000, |t| {
                let mut m = Vec::new();
                if t == 2_500_000 {
                    m.push(set_mode(flavour, af, FlightMode::Guided));
                }
                if every(t, 1_000_000, 19_950_000, 100_000) {
                    let v = if t >= slow_from_us {
                        Vector3::new(0.0, 5.0, 0.0) // 5 m/s east: too slow
                    } else {
                        Vector3::new(0.0, 20.0, 0.0)
                    };
                    m.push(velocity_only(v));
                }
                m
            });
            rig
        };
        // WHEN from 10 s it is asked to fly 5 m/s (below its 8 m/s minimum)
        let slow = fly(10_000_000);
        let fast = fly(u64::MAX);
        // THEN each is refused and counted, the motion goes on as before
        let c = slow.counters();
        println!("{flavour}: {}", c.one_line());
        assert_eq!(c.rejected_below_min_speed, 100, "{flavour}");
        let worst = (0..2000)
            .map(|i| {
                let t = i as f64 * 0.01;
                (slow.pos(t) - fast.pos(t)).norm()
            })
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{flavour}: {worst}");
        assert_eq!(fast.counters().rejected_below_min_speed, 0);
        // (PX4: the refused setpoints still keep the stream alive; ArduPilot:
        // the last accepted velocity target times out 3 s later and holds)
        let (timeouts, holds) = match flavour {
            Flavour::Px4 => (0, 0),
            Flavour::ArduPilot => (1, 2),
        };
        assert_eq!((c.timeouts, c.holds), (timeouts, holds), "{flavour}");
    }
}

/// GIVEN the ArduPilot fixed-wing armed in GUIDED WHEN a circle of
/// LOCAL_NED position targets is streamed THEN every one is refused as
/// unsupported (ArduPlane's LOCAL_NED handler takes only a
/// LOCAL_OFFSET_NED altitude change; its GLOBAL_INT handler only the
/// altitude: the next test) and the truth flies on as if nothing had been
/// sent.
#[test]
fn given_arduplane_in_guided_when_position_targets_arrive_then_they_are_refused() {
    let sc = fixedwing_scenario();
    let (rig, _) = fly_circle(&sc, Flavour::ArduPilot, 150.0, 20.0, 30.0);
    let c = rig.counters();
    println!("ArduPlane: {}", c.one_line());
    assert!(c.received > 200, "{}", c.one_line());
    assert_eq!(c.executed, 0, "{}", c.one_line());
    assert_eq!(
        c.rejected_unsupported + c.ignored_mode,
        c.received,
        "{}",
        c.one_line()
    );
}

/// GIVEN the ArduPilot fixed-wing (20 m/s) armed in GUIDED WHEN a 30°
/// bank is forced by SET_ATTITUDE_TARGET at 10 Hz for 20 s with a GLOBAL_INT
/// altitude target 15 m up (its latitude and longitude far away) THEN it
/// turns at g tan 30° / V, banked 30°, climbs to the altitude and does not
/// head for the point; 3 s after the stream stops (ArduPlane's forced-roll
/// hold) it flies straight and level. PX4 takes no SET_ATTITUDE_TARGET
/// here: refused, counted, the truth untouched.
#[test]
fn given_arduplane_in_guided_when_a_bank_is_forced_then_it_turns_and_climbs_as_told() {
    use mavins_link::plane_guided::{altitude_target, bank_target};
    let sc = fixedwing_scenario();
    let bank = 30f64.to_radians();
    let fly = |flavour: Flavour| {
        let mut rig = Rig::flavour(&sc, flavour);
        let frame = LocalNed::new(sc.origin_geodetic());
        let start = rig.sim.flat_at(4.0).pos_m;
        let up15 = frame.ned_to_geodetic(&(start - Vector3::new(0.0, 0.0, 15.0)));
        let af = airframe(&sc);
        rig.run(40_000_000, |t| {
            let mut m = Vec::new();
            if t == 2_500_000 {
                m.push(set_mode(flavour, af, FlightMode::Guided));
            }
            if every(t, 5_000_000, 25_000_000, 100_000) {
                m.push(bank_target((t / 1000) as u32, 1, 1, bank).expect("finite"));
            }
            if every(t, 5_000_000, 25_000_000, 500_000) {
                let mut a = altitude_target((t / 1000) as u32, 1, 1, up15.h_m).expect("finite");
                if let MavMessage::SET_POSITION_TARGET_GLOBAL_INT(g) = &mut a {
                    // A point 5 km away that ArduPlane does not use.
                    g.lat_int = 474_000_000;
                    g.lon_int = 85_000_000;
                }
                m.push(a);
            }
            m
        });
        (rig, start)
    };
    let (rig, start) = fly(Flavour::ArduPilot);
    let c = rig.counters();
    println!("ArduPlane: {}", c.one_line());
    assert!(c.executed >= 240, "{}", c.one_line());
    let course = |t: f64| {
        let v = rig.sim.flat_at(t).vel_mps;
        v.y.atan2(v.x)
    };
    let speed = rig.sim.flat_at(15.0).vel_mps.xy().norm();
    let want = 9.806_65 * bank.tan() / speed;
    let rate = mavins_core::geodesy::wrap_pi(course(20.0) - course(15.0)) / 5.0;
    assert!(
        (rate / want - 1.0).abs() < 0.03,
        "turn rate {rate} vs {want} rad/s"
    );
    let (roll, _, _) = mavins_core::attitude::euler_from_quat(&rig.sim.truth_at(18_000_000).q_nb);
    assert!(
        (roll - bank).abs() < 2f64.to_radians(),
        "roll {}°",
        roll.to_degrees()
    );
    let climbed = start.z - rig.sim.flat_at(25.0).pos_m.z;
    assert!((climbed - 15.0).abs() < 1.5, "climbed {climbed} m");
    // Turning, it stays within a circle of radius V/ω about its turn, far
    // from the 5 km point.
    let radius = speed / want;
    let away = (rig.sim.flat_at(25.0).pos_m - start).xy().norm();
    assert!(
        away < 2.5 * radius,
        "{away} m from the start (radius {radius} m)"
    );
    // After 25 s + 3 s: straight and level.
    let (roll, _, _) = mavins_core::attitude::euler_from_quat(&rig.sim.truth_at(35_000_000).q_nb);
    assert!(
        roll.abs() < 1f64.to_radians(),
        "roll {}°",
        roll.to_degrees()
    );
    // (The follower settles on the course it had when the hold began: a
    // residual drift of well under 2 % of the forced turn's rate.)
    let drift = mavins_core::geodesy::wrap_pi(course(39.0) - course(34.0)) / 5.0;
    assert!(
        drift.abs() < 0.02 * want,
        "course drift {drift} rad/s in 34–39 s"
    );
    // PX4: every SET_ATTITUDE_TARGET refused, and every GLOBAL_INT (full
    // position targets with only the altitude at the vehicle's point
    // meant: PX4 flies them) — the SET_ATTITUDE_TARGETs leave the truth as
    // the altitude targets alone do.
    let (px4, _) = fly(Flavour::Px4);
    let c = px4.counters();
    assert_eq!(c.rejected_unsupported, 201, "{}", c.one_line());
    let mut alone = Rig::flavour(&sc, Flavour::Px4);
    let frame = LocalNed::new(sc.origin_geodetic());
    let up15 = frame.ned_to_geodetic(&(start - Vector3::new(0.0, 0.0, 15.0)));
    alone.run(40_000_000, |t| {
        let mut m = Vec::new();
        if t == 2_500_000 {
            m.push(set_mode(Flavour::Px4, airframe(&sc), FlightMode::Guided));
        }
        if every(t, 5_000_000, 25_000_000, 500_000) {
            let mut a = altitude_target((t / 1000) as u32, 1, 1, up15.h_m).expect("finite");
            if let MavMessage::SET_POSITION_TARGET_GLOBAL_INT(g) = &mut a {
                g.lat_int = 474_000_000;
                g.lon_int = 85_000_000;
            }
            m.push(a);
        }
        m
    });
    for t in [10.0, 20.0, 30.0, 39.0] {
        assert_eq!(px4.pos(t), alone.pos(t), "at {t} s");
    }
}

/// GIVEN the ArduPilot fixed-wing (about 19.5 m/s) in GUIDED, a 20° bank
/// forced at 10 Hz WHEN MAV_CMD_GUIDED_CHANGE_SPEED asks 16 m/s at 1 m/s²
/// at 8 s THEN it is accepted and the aircraft slows at the rate TECS
/// allows (0.9 · TECS_SINK_MIN · g / cruise = 0.91 m/s², below the 1
/// asked; within 0.15),
/// reaching 16 m/s ± 0.3 by 16 s while still
/// turning; asked outside GUIDED it is FAILED, below AIRSPEED_MIN FAILED,
/// as ground speed DENIED; PX4 answers UNSUPPORTED.
#[test]
fn given_arduplane_in_guided_when_an_airspeed_is_asked_then_it_slows_at_the_rate_asked() {
    use mavins_link::plane_guided::{airspeed_target, bank_target};
    let sc = fixedwing_scenario();
    let bank = 20f64.to_radians();
    let acks = |rig: &Rig| -> Vec<(u64, MavResult)> {
        rig.sent
            .iter()
            .filter_map(|(t, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED => {
                    Some((*t, a.result))
                }
                _ => None,
            })
            .collect()
    };
    let ground_speed = |mut m: MavMessage| {
        if let MavMessage::COMMAND_INT(c) = &mut m {
            c.param1 = 1.0;
        }
        m
    };
    let fly = |flavour: Flavour| {
        let mut rig = Rig::flavour(&sc, flavour);
        let af = airframe(&sc);
        rig.run(20_000_000, |t| {
            let mut m = Vec::new();
            if t == 1_000_000 {
                // Outside GUIDED: FAILED.
                m.push(airspeed_target(1, 1, 16.0, 1.0).expect("valid"));
            }
            if t == 2_500_000 {
                m.push(set_mode(flavour, af, FlightMode::Guided));
            }
            if every(t, 5_000_000, 20_000_000, 100_000) {
                m.push(bank_target((t / 1000) as u32, 1, 1, bank).expect("finite"));
            }
            if t == 7_000_000 {
                m.push(airspeed_target(1, 1, 6.0, 1.0).expect("valid"));
                m.push(ground_speed(
                    airspeed_target(1, 1, 16.0, 1.0).expect("valid"),
                ));
            }
            if t == 8_000_000 {
                m.push(airspeed_target(1, 1, 16.0, 1.0).expect("valid"));
            }
            m
        });
        rig
    };
    let rig = fly(Flavour::ArduPilot);
    let results: Vec<MavResult> = acks(&rig).into_iter().map(|(_, r)| r).collect();
    assert_eq!(
        results,
        [
            MavResult::MAV_RESULT_FAILED,
            MavResult::MAV_RESULT_FAILED,
            MavResult::MAV_RESULT_DENIED,
            MavResult::MAV_RESULT_ACCEPTED
        ]
    );
    let speed = |t: f64| rig.sim.flat_at(t).vel_mps.xy().norm();
    let v0 = speed(7.9);
    println!(
        "ArduPlane speed: {v0:.2} m/s at 7.9 s, {:.2} at 10, {:.2} at 12, {:.2} at 16 s",
        speed(10.0),
        speed(12.0),
        speed(16.0)
    );
    assert!(v0 > 19.0, "{v0} m/s before the target");
    // TECS lets the demand fall at 0.9 · TECS_SINK_MIN · g / cruise at
    // most: 0.91 m/s² here, below the 1 asked.
    let tecs = 0.9 * 2.0 * 9.806_65 / rig.sim.flat_at(8.0).vel_mps.norm();
    let want = tecs.min(1.0);
    let decel = (speed(9.5) - speed(11.5)) / 2.0;
    println!("deceleration {decel:.3} m/s² (TECS limit {tecs:.3})");
    assert!(
        (decel - want).abs() < 0.15,
        "{decel} m/s² in 9.5–11.5 s, want {want}"
    );
    assert!(
        (speed(16.0) - 16.0).abs() < 0.3,
        "{} m/s at 16 s",
        speed(16.0)
    );
    // Still turning with the forced bank at the new speed: ω = g tan φ / V.
    let course = |t: f64| {
        let v = rig.sim.flat_at(t).vel_mps;
        v.y.atan2(v.x)
    };
    let rate = mavins_core::geodesy::wrap_pi(course(19.0) - course(17.0)) / 2.0;
    let want = 9.806_65 * bank.tan() / speed(18.0);
    assert!(
        (rate / want - 1.0).abs() < 0.05,
        "turn rate {rate} vs {want}"
    );
    // PX4 has no such command.
    let px4 = fly(Flavour::Px4);
    assert!(acks(&px4)
        .iter()
        .all(|(_, r)| *r == MavResult::MAV_RESULT_UNSUPPORTED));
    assert_eq!(acks(&px4).len(), 4);
}

#[test]
fn given_a_global_int_target_when_flown_then_it_matches_its_local_ned_equivalent() {
    // GIVEN a hover and a point 40 m north, 30 m west, 35 m up, sent as
    // LOCAL_NED, as GLOBAL_INT (AMSL, geoid undulation 47 m) and as
    // GLOBAL_RELATIVE_ALT_INT
    let sc = hover_scenario();
    let frame = LocalNed::new(sc.origin_geodetic());
    let want = Vector3::new(40.0, -30.0, -35.0);
    let g = frame.ned_to_geodetic(&want);
    let n_geoid = 47.0;
    let mut cfg = AutopilotConfig::new(Flavour::ArduPilot);
    cfg.geoid_undulation_m = n_geoid;
    let pos_only = Tm::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    let global = |frame_id: MavFrame, alt: f64| {
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: (g.lat_rad.to_degrees() * 1e7).round() as i32,
            lon_int: (g.lon_rad.to_degrees() * 1e7).round() as i32,
            alt: alt as f32,
            yaw: 0.5,
            type_mask: pos_only,
            target_system: 1,
            target_component: 1,
            coordinate_frame: frame_id,
            ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
        })
    };
    let local = local_ned(
        &Sp {
            p: want,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            yaw: 0.5,
            yaw_rate: 0.0,
        },
        pos_only,
    );
    #[allow(deprecated)]
    let messages = [
        ("LOCAL_NED", local),
        (
            "GLOBAL_INT",
            global(MavFrame::MAV_FRAME_GLOBAL_INT, g.h_m - n_geoid),
        ),
        (
            "GLOBAL_RELATIVE_ALT_INT",
            global(
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                g.h_m - sc.origin.h_m,
            ),
        ),
    ];
    let mut rigs = Vec::new();
    for (name, msg) in messages {
        // WHEN each is sent once, in GUIDED (ArduPilot holds a position target)
        let mut rig = Rig::new(&sc, cfg);
        rig.run(60_000_000, |t| {
            let mut m = Vec::new();
            if t == 1_000_000 {
                m.push(set_mode(
                    Flavour::ArduPilot,
                    Airframe::Multirotor,
                    FlightMode::Guided,
                ));
            }
            if t == 2_000_000 {
                m.push(msg.clone());
            }
            m
        });
        assert_eq!(rig.counters().executed, 1, "{name}");
        let end = rig.pos(60.0);
        println!("{name}: position at 60 s {end:.4?} (asked {want:?})");
        assert!((end - want).norm() < 0.02, "{name}: {end:?}");
        rigs.push((name, rig));
    }
    // THEN the geodetic targets fly the LOCAL_NED one's trajectory to the
    // degE7 rounding (≤ 1.1 cm)
    let (_, reference) = &rigs[0];
    for (name, rig) in &rigs[1..] {
        let worst = (0..6000)
            .map(|i| {
                let t = i as f64 * 0.01;
                (rig.pos(t) - reference.pos(t)).norm()
            })
            .fold(0.0, f64::max);
        println!("{name} vs LOCAL_NED: largest difference {worst:.4} m");
        assert!(worst < 0.015, "{name}: {worst}");
    }
}

#[test]
fn given_bad_setpoints_when_received_then_they_are_refused_and_counted() {
    let sc = hover_scenario();
    let mut rig = Rig::flavour(&sc, Flavour::ArduPilot);
    rig.run(1_000_000, |_| Vec::new());
    rig.send(&set_mode(
        Flavour::ArduPilot,
        Airframe::Multirotor,
        FlightMode::Guided,
    ));
    let before = rig.pos(30.0);
    let mut nan = velocity_only(Vector3::new(f64::NAN, 1.0, 0.0));
    rig.send(&nan);
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = &mut nan {
        m.vx = 1.0;
        m.coordinate_frame = MavFrame::MAV_FRAME_BODY_FRD;
    }
    rig.send(&nan);
    let c = rig.counters();
    assert_eq!(
        (c.received, c.rejected_non_finite, c.rejected_unsupported),
        (2, 1, 1)
    );
    assert_eq!(rig.pos(30.0), before, "nothing flown");
}

#[test]
fn given_a_rover_in_guided_when_a_velocity_is_streamed_then_it_drives_on_the_ground() {
    // GIVEN the rover standing still, ArduPilot Rover GUIDED (15)
    let sc = Scenario::builtin("rover").expect("built-in");
    let mut rig = Rig::flavour(&sc, Flavour::ArduPilot);
    // WHEN 3 m/s east (and a climb it cannot do) is streamed for 20 s
    rig.run(25_000_000, |t| {
        let mut m = Vec::new();
        if t == 1_000_000 {
            m.push(set_mode(
                Flavour::ArduPilot,
                Airframe::Rover,
                FlightMode::Guided,
            ));
        }
        if every(t, 1_000_000, 21_000_000, 100_000) {
            m.push(velocity_only(Vector3::new(0.0, 3.0, -2.0)));
        }
        m
    });
    // THEN it drives east on the ground, nose along its course
    let f = rig.sim.flat_at(20.0);
    println!(
        "rover: v(20 s) {:.3?}, z {:.2e}, yaw {:.1}°; {}",
        f.vel_mps,
        f.pos_m.z,
        f.yaw_rad.to_degrees(),
        rig.counters().one_line()
    );
    assert_eq!(rig.heartbeat(), (15, true));
    assert!(
        (f.vel_mps - Vector3::new(0.0, 3.0, 0.0)).norm() < 1e-3,
        "{:?}",
        f.vel_mps
    );
    let z_max = (0..2500)
        .map(|i| rig.pos(i as f64 * 0.01).z.abs())
        .fold(0.0, f64::max);
    assert!(z_max < 1e-9, "{z_max}");
    assert!((f.yaw_rad - FRAC_PI_2).abs() < 0.01, "{}", f.yaw_rad);
}

/// GIVEN the rover standing still in ArduPilot Rover GUIDED WHEN a point
/// 20 m north comes with a velocity of 3 m/s east (acceleration ignored, as
/// Rover requires) THEN it drives to the point and stops there: Rover's
/// handler takes a position alone (`set_desired_location`), the velocity
/// and yaw of the same target unused.
#[test]
fn given_a_rover_in_guided_when_a_position_comes_with_a_velocity_then_the_velocity_is_unused() {
    let sc = Scenario::builtin("rover").expect("built-in");
    let mut rig = Rig::flavour(&sc, Flavour::ArduPilot);
    let start = rig.pos(0.5);
    let target = start + Vector3::new(20.0, 0.0, 0.0);
    let sp = Sp {
        p: target,
        v: Vector3::new(0.0, 3.0, 0.0),
        a: Vector3::zeros(),
        yaw: FRAC_PI_2,
        yaw_rate: 0.0,
    };
    let mask = Tm::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | Tm::POSITION_TARGET_TYPEMASK_AZ_IGNORE;
    rig.run(40_000_000, |t| {
        let mut m = Vec::new();
        if t == 1_000_000 {
            m.push(set_mode(
                Flavour::ArduPilot,
                Airframe::Rover,
                FlightMode::Guided,
            ));
        }
        if every(t, 1_000_000, 31_000_000, 100_000) {
            m.push(local_ned(&sp, mask));
        }
        m
    });
    let c = rig.counters();
    assert!(c.executed > 250, "{}", c.one_line());
    let f = rig.sim.flat_at(30.0);
    println!(
        "rover at 30 s: {:.2?} (target {:.2?}), v {:.3?}",
        f.pos_m, target, f.vel_mps
    );
    assert!((f.pos_m - target).xy().norm() < 0.5, "{:?}", f.pos_m);
    assert!(f.vel_mps.norm() < 0.1, "{:?}", f.vel_mps);
}
