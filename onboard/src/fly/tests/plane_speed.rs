//! ArduPlane's speed changes: flown as airspeed targets
//! (MAV_CMD_GUIDED_CHANGE_SPEED) relative to the airspeed the autopilot
//! reports, beside the bank and altitude targets; a refused one aborts.

use super::*;
use mavins_link::dialect::{MavCmd, MavResult};
use mavins_link::plane_guided::decode_airspeed_target;

const PLANE: (Stack, Airframe) = (Stack::ArduPilot, Airframe::FixedWing);

/// SYS_STATUS's differential-pressure (airspeed) sensor bit.
pub(super) const AIRSPEED_SENSOR: u32 = 16;

/// IMU and GPS bits of SYS_STATUS (3D gyro, accel, GPS).
const OTHER_SENSORS: u32 = 1 | 2 | 32;

/// The fixed-wing speed pulse at 20 m/s north, 9 s halves (inside
/// ArduPlane's default `plane_max_speed_rate_mps2`).
fn pulse() -> Candidate {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(20.0, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    let slow = CatalogueParams {
        pulse_s: 9.0,
        ..CatalogueParams::default()
    };
    catalogue(VehicleKind::Fixedwing, start, &slow)
        .into_iter()
        .find(|c| c.name.starts_with("speed pulse"))
        .expect("in the catalogue")
}

/// Envelope limits the 9 s pulse fits (it flies 447 m from its start; the
/// default radius is 300 m).
pub(super) fn wide() -> EnvelopeLimits {
    EnvelopeLimits {
        max_radius_m: 800.0,
        max_deviation_m: 800.0,
        ..EnvelopeLimits::default()
    }
}

/// The fly config with a fence the 9 s pulse fits (2 km).
fn wide_cfg() -> FlyConfig {
    FlyConfig {
        fence_radius_m: 2000.0,
        ..cfg()
    }
}

/// The fly config of an aircraft whose AIRSPEED_MAX is 30 m/s (fence 2 km).
fn fast_cfg() -> FlyConfig {
    FlyConfig {
        plane_airspeed_max_mps: 30.0,
        ..wide_cfg()
    }
}

/// An ArduPlane executor (AIRSPEED_MAX 30 m/s) in GUIDED that has heard
/// `airspeed` (VFR_HUD) at `t0`, the pulse offered and started.
fn flying(c: &Candidate, t0: u64, airspeed: f32) -> (Executor, Vec<FlyAction>) {
    let (stack, af) = PLANE;
    let mut e = Executor::new(fast_cfg(), true, wide(), stack, af, SYS, 0.0);
    e.on_heartbeat(t0, true, guided_mode(stack, af));
    e.on_vfr_hud(t0, airspeed);
    let all = OTHER_SENSORS | AIRSPEED_SENSOR;
    e.on_sys_status(t0, all, all, all);
    let _ = e.tick(t0, Some(&nav_at(home(), t0)), &healthy());
    let a = e.offer(t0, c, &on_plan(c, 0.0, t0), &healthy());
    assert!(
        reports(&a)[0].starts_with("INS: flying speed pulse"),
        "{a:?}"
    );
    (e, a)
}

/// The airspeed targets among `a`: (airspeed, rate).
fn airspeed_targets(a: &[FlyAction]) -> Vec<(f64, f64)> {
    a.iter()
        .filter_map(|x| match x {
            FlyAction::Send(m) => decode_airspeed_target(m)
                .and_then(Result::ok)
                .map(|t| (t.airspeed_mps, t.accel_mps2)),
            _ => None,
        })
        .collect()
}

/// GIVEN ArduPlane reporting 23 m/s airspeed at 20 m/s over the ground (a
/// 3 m/s headwind) WHEN the speed pulse is flown THEN beside the 10 Hz
/// bank targets go 2 Hz airspeed targets: 23 m/s plus the planned change
/// of ground speed 0.5 s ahead, each at the rate that gets there then, so
/// the pulse's full swing is asked of the airspeed; it ends in LOITER.
#[test]
fn an_arduplane_speed_pulse_is_flown_as_airspeed_targets_from_the_reported_airspeed() {
    let c = pulse();
    let t0 = 10 * S;
    let (mut e, mut out) = flying(&c, t0, 23.0);
    let n = ((c.duration_s + 1.0) * 50.0) as u64;
    for i in 1..=n {
        let t = t0 + i * 20_000;
        if i % 50 == 0 {
            e.on_heartbeat(t, true, guided_mode(PLANE.0, PLANE.1));
            e.on_vfr_hud(t, 23.0);
            let all = OTHER_SENSORS | AIRSPEED_SENSOR;
            e.on_sys_status(t, all, all, all);
        }
        let tau = (t - t0) as f64 * 1e-6;
        out.extend(e.tick(t, Some(&on_plan(&c, tau, t)), &healthy()));
    }
    let targets = airspeed_targets(&out);
    let want_n = (c.duration_s * 2.0).ceil() as usize;
    assert!(
        targets.len().abs_diff(want_n) <= 1,
        "{} airspeed targets vs {want_n}",
        targets.len()
    );
    assert_eq!(e.counters().airspeed_targets_sent, targets.len() as u64);
    let speed = |t: f64| {
        c.trajectory
            .kinematics(t.min(c.duration_s))
            .vel_l_mps
            .norm()
    };
    for (i, (v, rate)) in targets.iter().enumerate() {
        let tau = i as f64 * 0.5;
        let want = 23.0 + speed(tau + 0.5) - 20.0;
        assert!((v - want).abs() < 1e-3, "at {tau} s: {v} vs {want}");
        let want_rate = ((speed(tau + 0.5) - speed(tau)).abs() / 0.5).max(0.05);
        assert!((rate - want_rate).abs() < 1e-3, "at {tau} s: rate {rate}");
    }
    let (lo, hi) = targets
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), (v, _)| {
            (lo.min(*v), hi.max(*v))
        });
    let swing = (0..=(c.duration_s * 100.0) as usize)
        .map(|i| speed(i as f64 * 0.01) - 20.0)
        .fold((f64::MAX, f64::MIN), |(lo, hi), d| (lo.min(d), hi.max(d)));
    println!(
        "{}: {} airspeed targets {lo:.2}–{hi:.2} m/s (plan {:+.2}…{:+.2} m/s)",
        c.name,
        targets.len(),
        swing.0,
        swing.1
    );
    assert!(hi - lo > 0.9 * (swing.1 - swing.0), "the pulse is asked");
    assert!(sends_plane_loiter(&out), "LOITER at the end");
    assert_eq!(e.counters().completed, 1);
    // A turn (no speed change) gets no airspeed target at all.
    let (stack, af) = PLANE;
    let mut turn = Executor::new(fast_cfg(), true, wide(), stack, af, SYS, 0.0);
    turn.on_heartbeat(t0, true, guided_mode(stack, af));
    turn.on_vfr_hud(t0, 23.0);
    let _ = turn.tick(t0, Some(&nav_at(home(), t0)), &healthy());
    let s = s_turns();
    let mut a = turn.offer(t0, &s, &nav_at(home(), t0), &healthy());
    a.extend(fly_for(&mut turn, &s, t0, s.duration_s + 1.0, true));
    assert!(airspeed_targets(&a).is_empty());
    assert_eq!(turn.counters().completed, 1);
}

/// GIVEN ArduPlane's AIRSPEED_MIN / MAX in the config (9 / 22 m/s by
/// default) WHEN the +3 m/s pulse is offered at an airspeed of 18.9 or 19.5
/// m/s THEN the first is flown, the second refused before anything is
/// sent (22.5 > 22); with a minimum of 21 m/s (and a maximum of 30) a
/// pulse that starts at 20.5 is refused as below it.
#[test]
fn a_speed_change_outside_the_airspeed_limits_is_refused_before_it_starts() {
    let c = pulse();
    let t0 = 10 * S;
    let (stack, af) = PLANE;
    let offer = |cfg: FlyConfig, airspeed: f32| {
        let mut e = Executor::new(cfg, true, wide(), stack, af, SYS, 0.0);
        e.on_heartbeat(t0, true, guided_mode(stack, af));
        e.on_vfr_hud(t0, airspeed);
        let all = OTHER_SENSORS | AIRSPEED_SENSOR;
        e.on_sys_status(t0, all, all, all);
        let _ = e.tick(t0, Some(&nav_at(home(), t0)), &healthy());
        e.offer(t0, &c, &on_plan(&c, 0.0, t0), &healthy())
    };
    let a = offer(wide_cfg(), 18.9);
    assert!(reports(&a)[0].starts_with("INS: flying"), "{a:?}");
    let a = offer(wide_cfg(), 19.5);
    assert!(!a.iter().any(|x| matches!(x, FlyAction::Send(_))), "{a:?}");
    assert_eq!(
        reports(&a)[0],
        "INS: fly refused: ArduPlane: 22.5 m/s > max 22.0"
    );
    let low = FlyConfig {
        plane_airspeed_min_mps: 21.0,
        ..fast_cfg()
    };
    let a = offer(low, 20.5);
    assert_eq!(
        reports(&a)[0],
        "INS: fly refused: ArduPlane: 20.5 m/s < min 21.0"
    );
}

/// GIVEN a speed pulse in flight WHEN ArduPlane refuses an airspeed target
/// (FAILED: outside AIRSPEED_MIN … MAX) THEN the manoeuvre is aborted and
/// handed back to LOITER, nothing more is sent; an accepted one, or a
/// refusal when no speed change is flown, changes nothing.
#[test]
fn a_refused_airspeed_target_aborts_the_speed_change() {
    let c = pulse();
    let t0 = 10 * S;
    let (mut e, _) = flying(&c, t0, 20.0);
    assert!(e
        .on_command_ack(
            MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
            MavResult::MAV_RESULT_ACCEPTED
        )
        .is_empty());
    assert!(e.flying());
    let a = e.on_command_ack(
        MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
        MavResult::MAV_RESULT_FAILED,
    );
    assert!(!e.flying());
    assert!(sends_plane_loiter(&a), "{a:?}");
    assert!(
        reports(&a)
            .iter()
            .any(|r| r == "INS: maneuver aborted (refused): speed FAILED"),
        "{:?}",
        reports(&a)
    );
    assert_eq!(e.counters().aborted.get("refused"), Some(&1));
    let after = fly_for(&mut e, &c, t0 + S, 2.0, true);
    assert!(!after.iter().any(|x| matches!(x, FlyAction::Send(_))));
    // Not flying a speed change: an ACK of someone's airspeed command is not ours.
    let (stack, af) = PLANE;
    let mut turn = Executor::new(cfg(), true, EnvelopeLimits::default(), stack, af, SYS, 0.0);
    turn.on_heartbeat(t0, true, guided_mode(stack, af));
    let _ = turn.tick(t0, Some(&nav_at(home(), t0)), &healthy());
    let _ = turn.offer(t0, &s_turns(), &nav_at(home(), t0), &healthy());
    assert!(turn.flying());
    assert!(turn
        .on_command_ack(
            MavCmd::MAV_CMD_GUIDED_CHANGE_SPEED,
            MavResult::MAV_RESULT_FAILED
        )
        .is_empty());
    assert!(turn.flying());
}

/// GIVEN ArduPlane reporting its airspeed WHEN a speed pulse is offered
/// and SYS_STATUS has not come, shows no airspeed sensor, shows one
/// present but unhealthy, or is 3.1 s old THEN it is refused before
/// anything is sent (TECS would ignore the airspeed demand); with one
/// present, enabled and healthy it is flown; with
/// `plane_require_airspeed_sensor = false` (synthetic airspeed) it is
/// flown without.
#[test]
fn a_speed_change_needs_an_airspeed_sensor() {
    let c = pulse();
    let t0 = 10 * S;
    let (stack, af) = PLANE;
    let all = OTHER_SENSORS | AIRSPEED_SENSOR;
    let offer = |cfg: FlyConfig, status: Option<(u64, [u32; 3])>| {
        let mut e = Executor::new(cfg, true, wide(), stack, af, SYS, 0.0);
        e.on_heartbeat(t0, true, guided_mode(stack, af));
        e.on_vfr_hud(t0, 18.0);
        if let Some((t, [p, en, h])) = status {
            e.on_sys_status(t, p, en, h);
        }
        let _ = e.tick(t0, Some(&nav_at(home(), t0)), &healthy());
        e.offer(t0, &c, &on_plan(&c, 0.0, t0), &healthy())
    };
    let refused = "INS: fly refused: ArduPlane: no airspeed sensor";
    assert!(refused.len() <= 50);
    for status in [
        None,
        Some((t0, [OTHER_SENSORS; 3])),
        Some((t0, [all, all, OTHER_SENSORS])),
        Some((t0, [all, OTHER_SENSORS, all])),
        Some((t0 - 3_100_000, [all; 3])),
    ] {
        let a = offer(wide_cfg(), status);
        assert!(
            !a.iter().any(|x| matches!(x, FlyAction::Send(_))),
            "{status:?}: {a:?}"
        );
        assert_eq!(reports(&a)[0], refused, "{status:?}");
    }
    let a = offer(wide_cfg(), Some((t0, [all; 3])));
    assert!(
        reports(&a)[0].starts_with("INS: flying speed pulse"),
        "{a:?}"
    );
    let synthetic = FlyConfig {
        plane_require_airspeed_sensor: false,
        ..wide_cfg()
    };
    let a = offer(synthetic, None);
    assert!(
        reports(&a)[0].starts_with("INS: flying speed pulse"),
        "{a:?}"
    );
}

/// GIVEN a speed pulse in flight WHEN SYS_STATUS shows the airspeed sensor
/// unhealthy, or stops coming for more than 3 s THEN the manoeuvre is
/// aborted and handed back to LOITER (`INS: maneuver aborted (sensor):
/// airspeed sensor`), nothing more sent.
#[test]
fn a_speed_change_is_aborted_when_the_airspeed_sensor_fails() {
    let c = pulse();
    let t0 = 10 * S;
    let all = OTHER_SENSORS | AIRSPEED_SENSOR;
    for (name, unhealthy) in [("unhealthy", true), ("silent", false)] {
        let (mut e, _) = flying(&c, t0, 20.0);
        let mut out = Vec::new();
        let mut aborted_at = None;
        for i in 1..=500u64 {
            let t = t0 + i * 20_000;
            if i % 50 == 0 {
                e.on_heartbeat(t, true, guided_mode(PLANE.0, PLANE.1));
                e.on_vfr_hud(t, 20.0);
                // Healthy for 4 s; then unhealthy, or nothing at all.
                if t < t0 + 4 * S {
                    e.on_sys_status(t, all, all, all);
                } else if unhealthy {
                    e.on_sys_status(t, all, all, OTHER_SENSORS);
                }
            }
            let a = e.tick(t, Some(&on_plan(&c, (t - t0) as f64 * 1e-6, t)), &healthy());
            if aborted_at.is_none() && reports(&a).iter().any(|r| r.contains("aborted")) {
                aborted_at = Some((t - t0) as f64 * 1e-6);
            }
            out.extend(a);
        }
        let at = aborted_at.unwrap_or(f64::NAN);
        println!("{name}: aborted at {at:.2} s");
        // Unhealthy at 4 s: at once; silent: 3 s after the last (3 s).
        let want = if unhealthy { 4.0 } else { 3.0 + 3.0 };
        assert!((at - want).abs() <= 0.03, "{name}: {at} s, want {want}");
        assert!(
            reports(&out)
                .iter()
                .any(|r| r == "INS: maneuver aborted (sensor): airspeed sensor"),
            "{name}: {:?}",
            reports(&out)
        );
        assert!(sends_plane_loiter(&out), "{name}");
        assert_eq!(e.counters().aborted.get("sensor"), Some(&1));
    }
}
