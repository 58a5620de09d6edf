//! The tracking watchdog: a vehicle that accepts the commands but does not
//! fly them is aborted and held; a short excursion (a glitch being
//! recovered) is not. The expected abort times come from the candidate's
//! own trajectory, independently of the executor.

use super::*;

/// Ticks of the estimator outputs, µs (50 Hz).
const TICK_US: u64 = 20_000;

/// Flies `c` with `e` from `t0` until its end (+1 s), the estimate
/// `nav(tau, t_us)` at each 50 Hz tick; returns every action and, if it
/// aborted, when (s into the manoeuvre).
fn fly_with(
    e: &mut Executor,
    c: &Candidate,
    t0: u64,
    nav: impl Fn(f64, u64) -> NavOutput,
) -> (Vec<FlyAction>, Option<f64>) {
    let mut out = Vec::new();
    let mut aborted_at = None;
    let n = ((c.duration_s + 1.0) * 1e6 / TICK_US as f64) as u64;
    for i in 1..=n {
        let t = t0 + i * TICK_US;
        if i % 50 == 0 {
            e.on_heartbeat(t, true, guided_mode(e.stack, e.airframe));
        }
        let tau = (t - t0) as f64 * 1e-6;
        let a = e.tick(t, Some(&nav(tau, t)), &healthy());
        if aborted_at.is_none() && reports(&a).iter().any(|r| r.contains("aborted")) {
            aborted_at = Some(tau);
        }
        out.extend(a);
    }
    (out, aborted_at)
}

/// The first time into `c` (1 ms steps) at which `off(tau)` exceeds
/// `limit`.
fn first_beyond(c: &Candidate, limit: f64, off: impl Fn(f64) -> f64) -> f64 {
    (0..=(c.duration_s * 1000.0) as usize)
        .map(|i| i as f64 * 1e-3)
        .find(|&tau| off(tau) > limit)
        .unwrap_or(f64::INFINITY)
}

/// A hold-mode command (DO_SET_MODE to `stack`/`af`'s hold) among `a`.
fn holds(a: &[FlyAction], stack: Stack, af: Airframe) -> bool {
    let want = hold_mode(stack, af);
    a.iter().any(|x| match x {
        FlyAction::Send(m) => matches!(&**m, MavMessage::COMMAND_LONG(c)
        if c.command == mavins_link::dialect::MavCmd::MAV_CMD_DO_SET_MODE
            && match stack {
                Stack::ArduPilot => c.param2 as u32 == want,
                Stack::Px4 => c.param2 as u32 == (want >> 16) & 0xFF,
            }),
        _ => false,
    })
}

/// Commands (setpoints, bank or altitude targets) sent after the abort
/// report in `a`.
fn sent_after_abort(a: &[FlyAction]) -> usize {
    let Some(i) = a
        .iter()
        .position(|x| matches!(x, FlyAction::Report(_, t) if t.contains("aborted")))
    else {
        return 0;
    };
    a[i..]
        .iter()
        .filter(|x| match x {
            FlyAction::Send(m) => !matches!(&**m, MavMessage::COMMAND_LONG(_)),
            _ => false,
        })
        .count()
}

fn started(e: &mut Executor, c: &Candidate, t0: u64) {
    e.on_heartbeat(t0, true, guided_mode(e.stack, e.airframe));
    let _ = e.tick(t0, Some(&nav_at(home(), t0)), &healthy());
    let a = e.offer(t0, c, &nav_at(home(), t0), &healthy());
    assert!(reports(&a)[0].starts_with("INS: flying"), "{a:?}");
}

/// GIVEN an autopilot that takes the position targets but whose vehicle
/// stays where it was (ArduCopter and PX4 fixed-wing, S-turns at 15 m/s)
/// WHEN the plan moves away THEN the manoeuvre is aborted 2 s after the
/// plan is 15 m (the fixed-wing: 60 m) from the estimate, handed back to
/// hold, counted, and nothing is sent after; the next offer in the same
/// engagement is refused.
#[test]
fn a_vehicle_that_does_not_follow_is_aborted_and_held() {
    let c = s_turns();
    let t0 = 10 * S;
    for (stack, limit_m) in [(Stack::ArduPilot, 15.0), (Stack::Px4, 60.0)] {
        let beyond = first_beyond(&c, limit_m, |tau| {
            c.trajectory.kinematics(tau).pos_l_m.norm()
        });
        let want = beyond + TRACK_ERROR_PERSIST_S;
        let af = airframe_of(stack);
        let mut e = executor(cfg(), true, stack);
        started(&mut e, &c, t0);
        let (a, at) = fly_with(&mut e, &c, t0, |_, t| NavOutput {
            vel_ned_mps: Vector3::zeros(),
            ..nav_at(home(), t)
        });
        let at = at.unwrap_or(f64::NAN);
        println!("{stack:?}: plan {limit_m} m away at {beyond:.2} s, aborted at {at:.2} s");
        assert!(
            (at - want).abs() <= 0.021,
            "{stack:?}: aborted at {at} s, want {want} s"
        );
        let r = reports(&a);
        assert!(
            r.iter()
                .any(|t| t.starts_with("INS: maneuver aborted (tracking): ")
                    && t.ends_with("m off plan")),
            "{r:?}"
        );
        assert!(holds(&a, stack, af), "{stack:?}: handed back to hold");
        assert_eq!(sent_after_abort(&a), 0, "nothing sent after the abort");
        assert_eq!(e.counters().aborted.get("tracking"), Some(&1));
        assert_eq!(e.counters().completed, 0);
        // The largest error seen is the plan's distance at the abort.
        let at_abort = c.trajectory.kinematics(at).pos_l_m.norm();
        assert!(
            (e.counters().max_track_error_m - at_abort).abs() < 0.5,
            "{} vs {at_abort}",
            e.counters().max_track_error_m
        );
        let t1 = t0 + 60 * S;
        e.on_heartbeat(t1, true, guided_mode(stack, af));
        let a = e.offer(t1, &c, &nav_at(home(), t1), &healthy());
        assert!(setpoints(&a) == 0 && reports(&a)[0].contains("re-engage"));
    }
}

/// GIVEN a vehicle on its plan WHEN its estimate jumps 30 m off for less
/// than 2 s (a glitch being recovered) THEN the manoeuvre is flown to its
/// end; the same jump held for 2.1 s aborts it.
#[test]
fn a_short_excursion_from_the_plan_does_not_abort() {
    let c = s_turns();
    let t0 = 10 * S;
    for (len_s, aborts) in [(1.9, false), (2.1, true)] {
        let mut e = executor(cfg(), true, Stack::ArduPilot);
        started(&mut e, &c, t0);
        let (a, at) = fly_with(&mut e, &c, t0, |tau, t| {
            let mut n = on_plan(&c, tau, t);
            if (3.0..3.0 + len_s).contains(&tau) {
                let frame = LocalNed::new(home());
                let p = frame.geodetic_to_ned(&n.position) + Vector3::new(0.0, 30.0, 0.0);
                n.position = frame.ned_to_geodetic(&p);
            }
            n
        });
        assert_eq!(at.is_some(), aborts, "{len_s} s off: {:?}", reports(&a));
        assert_eq!(e.counters().completed, u64::from(!aborts));
        assert!((e.counters().max_track_error_m - 30.0).abs() < 0.01);
    }
}

/// GIVEN a yaw turn on the spot that the vehicle does not make (ArduCopter
/// by position targets with a yaw; ArduPilot Rover by heading targets)
/// WHEN the planned yaw moves away THEN the manoeuvre is aborted 2 s after
/// the planned yaw is 60° from the estimate, and held.
#[test]
fn a_yaw_turn_that_is_not_made_is_aborted() {
    let t0 = 10 * S;
    for (kind, af) in [
        (VehicleKind::Multirotor, Airframe::Multirotor),
        (VehicleKind::Rover, Airframe::Rover),
    ] {
        let start = StartState {
            pos_m: Vector3::zeros(),
            vel_mps: Vector3::zeros(),
            yaw_rad: 0.0,
        };
        let c = catalogue(kind, start, &CatalogueParams::default())
            .into_iter()
            .find(|c| c.name == "yaw right 180 deg")
            .expect("a spot turn in the catalogue");
        let yaw_at = |tau: f64| euler_from_quat(&c.trajectory.kinematics(tau).q_lb).2;
        let beyond = first_beyond(&c, 60f64.to_radians(), |tau| yaw_at(tau).abs());
        let want = beyond + TRACK_ERROR_PERSIST_S;
        let stack = Stack::ArduPilot;
        let mut e = Executor::new(cfg(), true, EnvelopeLimits::default(), stack, af, SYS, 0.0);
        started(&mut e, &c, t0);
        let (a, at) = fly_with(&mut e, &c, t0, |_, t| NavOutput {
            vel_ned_mps: Vector3::zeros(),
            ..nav_at(home(), t)
        });
        let at = at.unwrap_or(f64::NAN);
        println!("{af:?}: planned yaw 60 deg off at {beyond:.2} s, aborted at {at:.2} s");
        assert!((at - want).abs() <= 0.021, "{af:?}: {at} s, want {want} s");
        let r = reports(&a);
        assert!(
            r.iter()
                .any(|t| t.starts_with("INS: maneuver aborted (tracking): yaw ")),
            "{r:?}"
        );
        assert!(holds(&a, stack, af), "{af:?}: handed back to hold");
        assert_eq!(sent_after_abort(&a), 0);
    }
}

/// GIVEN ArduPlane, steered by its bank alone, flying S-turns with its
/// estimate offset to the side of the plan WHEN the offset is 40 m THEN
/// it is flown (ArduPlane's limit is 60 m, not the 15 m of position-steered
/// stacks, and its yaw is not judged); at 70 m it is aborted and put in
/// LOITER.
#[test]
fn arduplane_is_judged_by_its_own_track_limit() {
    let c = s_turns();
    let t0 = 10 * S;
    let (stack, af) = (Stack::ArduPilot, Airframe::FixedWing);
    for (offset_m, aborts) in [(40.0, false), (70.0, true)] {
        let mut e = Executor::new(cfg(), true, EnvelopeLimits::default(), stack, af, SYS, 0.0);
        started(&mut e, &c, t0);
        let (a, at) = fly_with(&mut e, &c, t0, |tau, t| {
            let frame = LocalNed::new(home());
            let k = c.trajectory.kinematics(tau.min(c.duration_s));
            let v = k.vel_l_mps;
            let right = Vector3::new(-v.y, v.x, 0.0) / v.xy().norm();
            NavOutput {
                vel_ned_mps: v,
                // Heading 90° off the course: not judged for ArduPlane.
                q_nb: UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2),
                ..nav_at(frame.ned_to_geodetic(&(k.pos_l_m + right * offset_m)), t)
            }
        });
        assert_eq!(at.is_some(), aborts, "{offset_m} m: {:?}", reports(&a));
        assert!(holds(&a, stack, af), "LOITER at the end or the abort");
        assert_eq!(e.counters().completed, u64::from(!aborts));
        if aborts {
            // 2 s after the start (the offset is there from the first tick).
            let at = at.unwrap_or(f64::NAN);
            assert!((at - TRACK_ERROR_PERSIST_S).abs() <= 0.041, "{at}");
        }
    }
}
