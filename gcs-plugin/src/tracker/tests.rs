//! Tracker scenarios, GIVEN / WHEN / THEN, on synthetic onboard telemetry
//! whose σ(τ) is known in closed form.

use super::*;
use approx::assert_relative_eq;
use mavins_link::gcs::{Observation as Ob, Observed};

fn onboard(sys: u8, observation: Ob) -> Observed {
    Observed {
        system_id: sys,
        component_id: 191,
        observation,
    }
}

fn nv(sys: u8, name: &str, value: f64) -> Observed {
    onboard(
        sys,
        Ob::NamedValue {
            time_boot_ms: 0,
            name: name.into(),
            value,
        },
    )
}

fn es(sys: u8, ratio: f64, sigma_h: f64) -> Observed {
    onboard(
        sys,
        Ob::EstimatorStatus {
            time_usec: 0,
            vel_ratio: 0.05,
            pos_horiz_ratio: ratio,
            pos_vert_ratio: 0.05,
            pos_horiz_accuracy_m: sigma_h,
            pos_vert_accuracy_m: 2.0 * sigma_h,
            flags: 0,
        },
    )
}

/// The synthetic flight: GPS until `t0`, an outage of `dur` s, then GPS
/// again with first-fusion test ratio `jump_ratio`. σ during the outage is
/// `a + b τ² + c τ³`. ESTIMATOR_STATUS at 2 Hz, NAMED_VALUE_FLOAT at 2 Hz.
struct Flight {
    a: f64,
    b: f64,
    c: f64,
    t0: f64,
    dur: f64,
    jump_ratio: f64,
    /// `SIG_H_OWN` sent as this fraction of σ (the onboard's own σ before
    /// its virtual outages widened it); not sent when `None`.
    own_fraction: Option<f64>,
}

impl Flight {
    fn sigma(&self, t: f64) -> f64 {
        let tau = t - self.t0;
        if tau < 0.0 || tau > self.dur {
            self.a
        } else {
            self.a + self.b * tau * tau + self.c * tau.powi(3)
        }
    }

    fn run(&self, tr: &mut HealthTracker, until: f64) -> Vec<Alert> {
        let mut alerts = Vec::new();
        let mut k = 0u64;
        loop {
            let t = k as f64 * 0.25;
            if t > until {
                break;
            }
            // GPS is fused again at tf; before the outage the ratio reads
            // 0.07 (and stays at that stale value through the outage).
            let tf = self.t0 + self.dur + 0.2;
            let in_outage = t >= self.t0 && t < tf;
            let after = t >= tf;
            let loss = if in_outage {
                t - self.t0
            } else if after {
                (t - tf).min(0.1)
            } else {
                0.1
            };
            let ratio = if after && t < tf + 1.0 {
                self.jump_ratio
            } else if after {
                0.05
            } else {
                0.07
            };
            if k % 2 == 0 {
                tr.observe(t, &es(1, ratio, self.sigma(t)));
            } else {
                tr.observe(t, &nv(1, "PHASE", 2.0));
                tr.observe(t, &nv(1, "GPS_LOSS_S", loss));
                tr.observe(t, &nv(1, "DR", if loss > 1.0 { 1.0 } else { 0.0 }));
                tr.observe(t, &nv(1, "SIG_H_M", self.sigma(t)));
                if let Some(k) = self.own_fraction {
                    tr.observe(t, &nv(1, "SIG_H_OWN", k * self.sigma(t)));
                }
                tr.observe(t, &nv(1, "NIS", if after { 4.0 } else { 3.0 }));
            }
            tr.tick(t);
            alerts.extend(tr.drain_alerts());
            k += 1;
        }
        alerts
    }
}

fn analytic_crossing(f: &Flight, limit: f64) -> f64 {
    // Bisection on the closed form (independent of the tracker's fit).
    let (mut lo, mut hi) = (0.0, f.dur);
    for _ in 0..100 {
        let m = 0.5 * (lo + hi);
        if f.a + f.b * m * m + f.c * m.powi(3) >= limit {
            hi = m;
        } else {
            lo = m;
        }
    }
    hi
}

#[test]
fn outage_is_detected_fitted_warned_and_judged_honest() {
    // GIVEN σ = 0.8 + 0.01 τ² + 0.0008 τ³ from t = 20 s, limit 10 m
    let f = Flight {
        a: 0.8,
        b: 0.01,
        c: 0.0008,
        t0: 20.0,
        dur: 40.0,
        jump_ratio: 0.1,
        own_fraction: None,
    };
    let mut tr = HealthTracker::new(TrackerConfig::default());
    // WHEN the flight is fed
    let alerts = f.run(&mut tr, 70.0);
    // THEN one outage is recorded with the right start, end and duration
    let v = &tr.vehicles()[&1];
    assert_eq!(v.outages.len(), 1);
    let o = &v.outages[0];
    assert!(o.detect_latency_s <= 1.0, "latency {}", o.detect_latency_s);
    assert!((o.start_s - 20.0).abs() <= 0.25, "start {}", o.start_s);
    assert!(
        (o.duration_s - 40.0).abs() <= 0.5,
        "duration {}",
        o.duration_s
    );
    // the fit recovers the growth law
    let fit = o.fit.expect("fitted");
    assert_relative_eq!(fit.b, f.b, epsilon = 1e-3);
    assert_relative_eq!(fit.c, f.c, epsilon = 1e-4);
    // the TTL predicted 10 s in is the analytic remaining time (within 2 %)
    let tc = analytic_crossing(&f, 10.0);
    let (tau_check, pred) = o.ttl_check.expect("checked at 10 s");
    let actual = tc - tau_check;
    assert!(
        (pred - actual).abs() / actual < 0.02,
        "pred {pred} actual {actual}"
    );
    // the crossing is seen within one sample period of the analytic root
    let crossed = o.crossed_tau_s.expect("crossed");
    assert!((crossed - tc).abs() < 0.1, "crossed {crossed} vs {tc}");
    // the warning came ahead of the crossing by about warn_lead_s
    let lead = o.lead_time_s.expect("lead");
    assert!(lead > 15.0 && lead <= 21.0, "lead {lead}");
    // and the jump (z² = 25 · 0.1 = 2.5) is honest
    let j = o.jump.clone().expect("judged");
    assert_relative_eq!(j.z_sq, 2.5, epsilon = 1e-6);
    assert_eq!(j.verdict, Verdict::Honest);
    let kinds: Vec<AlertKind> = alerts.iter().map(|a| a.kind).collect();
    for k in [
        AlertKind::OutageStart,
        AlertKind::LimitSoon,
        AlertKind::LimitExceeded,
        AlertKind::OutageEnd,
        AlertKind::Honest,
    ] {
        assert!(kinds.contains(&k), "{k:?} missing from {kinds:?}");
    }
    assert!(alerts
        .iter()
        .all(|a| a.text.len() <= 50 && a.text.starts_with("GCS:")));
}

#[test]
fn a_large_jump_is_over_confident() {
    let f = Flight {
        a: 0.5,
        b: 0.0001,
        c: 0.0,
        t0: 10.0,
        dur: 20.0,
        jump_ratio: 3.0, // z² = 75, far beyond 7.88
        own_fraction: None,
    };
    let mut tr = HealthTracker::new(TrackerConfig::default());
    let alerts = f.run(&mut tr, 40.0);
    let o = &tr.vehicles()[&1].outages[0];
    let j = o.jump.clone().expect("judged");
    assert_eq!(j.verdict, Verdict::OverConfident);
    assert!(alerts.iter().any(|a| a.kind == AlertKind::OverConfident));
    // never near the limit: no warning, no crossing
    assert!(o.warned_tau_s.is_none() && o.crossed_tau_s.is_none());
    // the jump in metres is z times the σ it was normalised by
    // the last σ sample inside the outage (t = 30 s, GPS back at 30.2 s)
    let sigma_end = f.sigma(f.t0 + f.dur);
    assert_relative_eq!(j.predicted_sigma_m, sigma_end, epsilon = 1e-6);
    assert_relative_eq!(j.jump_m, 75f64.sqrt() * sigma_end, epsilon = 1e-6);
    // GIVEN the onboard's SIG_H_M widened by its virtual outages (its own
    // σ, SIG_H_OWN, half of it) THEN the metres come from the own σ (the
    // test ratio's), the predicted σ stays the widened one.
    let widened = Flight {
        own_fraction: Some(0.5),
        ..f
    };
    let mut tr = HealthTracker::new(TrackerConfig::default());
    widened.run(&mut tr, 40.0);
    let j = tr.vehicles()[&1].outages[0].jump.clone().expect("judged");
    assert_eq!(j.verdict, Verdict::OverConfident);
    assert_relative_eq!(j.predicted_sigma_m, sigma_end, epsilon = 1e-6);
    // (SIG_H_OWN's last value inside the outage: the NAMED_VALUE batch at
    // 29.75 s)
    let own_end = 0.5 * f.sigma(29.75);
    assert_relative_eq!(j.jump_m, 75f64.sqrt() * own_end, epsilon = 1e-6);
}

#[test]
fn gps_rejected_at_return_is_over_confident() {
    // GIVEN an outage 10–30 s; at 30 s GPS is back but every test is rejected
    // (ratio 2: z² = 50) and nothing is fused until a reset at 35 s
    let mut tr = HealthTracker::new(TrackerConfig::default());
    let mut k = 0u64;
    while (k as f64) * 0.1 <= 40.0 {
        let t = k as f64 * 0.1;
        let (loss, ratio) = if t < 10.0 {
            (0.1, 0.03)
        } else if t < 30.0 {
            (t - 10.0, 0.03) // stale ratio while no GPS
        } else if t < 35.0 {
            (t - 10.0, 2.0) // tested and rejected
        } else {
            (0.1, 0.02)
        };
        tr.observe(t, &nv(1, "PHASE", 2.0));
        tr.observe(t, &es(1, ratio, 1.0 + 0.01 * (t - 10.0).max(0.0)));
        tr.observe(t, &nv(1, "GPS_LOSS_S", loss));
        tr.tick(t);
        k += 1;
    }
    let o = &tr.vehicles()[&1].outages[0];
    // THEN GPS is seen back at 30 s, rejected for 5 s, and the verdict is
    // over-confident from the first (rejected) test
    assert_relative_eq!(o.gps_back_s.expect("back"), 30.0, epsilon = 0.11);
    assert_relative_eq!(o.rejected_s.expect("rejected"), 4.9, epsilon = 0.2);
    let j = o.jump.clone().expect("judged");
    assert_relative_eq!(j.z_sq, 50.0, epsilon = 1e-4);
    assert_eq!(j.verdict, Verdict::OverConfident);
    assert!(tr.vehicles()[&1]
        .events
        .iter()
        .any(|e| e.text.contains("rejected by the INS")));
}

#[test]
fn alerts_of_one_kind_are_rate_limited() {
    let mut tr = HealthTracker::new(TrackerConfig::default());
    tr.observe(0.0, &nv(1, "PHASE", 2.0));
    tr.observe(0.0, &nv(1, "GPS_LOSS_S", 0.1));
    // Flapping GPS: lost / back every 0.5 s for 10 s.
    for i in 0..20 {
        let t = 1.0 + i as f64 * 0.5;
        let loss = if i % 2 == 0 { 0.8 } else { 0.1 };
        tr.observe(t, &nv(1, "GPS_LOSS_S", loss));
    }
    let starts = tr
        .drain_alerts()
        .iter()
        .filter(|a| a.kind == AlertKind::OutageStart)
        .count();
    // 10 outages in 10 s, at most one alert per 5 s.
    assert_eq!(tr.vehicles()[&1].outage_count, 10);
    assert!((1..=2).contains(&starts), "{starts} start alerts");
    assert!(tr.stats().alerts_suppressed > 0);
}

#[test]
fn autopilot_gps_alone_detects_an_outage() {
    let mut tr = HealthTracker::new(TrackerConfig::default());
    let gps = |fix: u8| Observed {
        system_id: 3,
        component_id: 1,
        observation: Ob::GpsRaw {
            fix_type: fix,
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_msl_m: 500.0,
            h_acc_m: Some(1.0),
            satellites: Some(12),
        },
    };
    for i in 0..10 {
        tr.observe(i as f64 * 0.2, &gps(3));
    }
    // the stream stops at 1.8 s; 1 s later a tick sees the stall
    tr.tick(2.5);
    assert!(tr.vehicles()[&3].outage.is_none());
    tr.tick(2.9);
    let o = tr.vehicles()[&3].outage.as_ref().expect("outage");
    assert_eq!(o.detected_by, DetectedBy::AutopilotGps);
    assert_relative_eq!(o.start_s, 1.8, epsilon = 1e-9);
    tr.observe(5.0, &gps(3));
    assert!(tr.vehicles()[&3].outage.is_none());
    assert_eq!(tr.vehicles()[&3].outages.len(), 1);
}

#[test]
fn hostile_flood_keeps_every_table_bounded() {
    // GIVEN a tracker following a real vehicle 1
    let cfg = TrackerConfig::default();
    let mut tr = HealthTracker::new(cfg.clone());
    tr.observe(0.0, &nv(1, "PHASE", 2.0));
    // WHEN 10⁶ observations arrive from every sysid/compid, with random
    // names, texts and values, plus outage flapping
    let mut s = 1u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        s >> 16
    };
    for i in 0..1_000_000u64 {
        let t = i as f64 * 1e-4;
        let r = rnd();
        let sys = (r & 0xff) as u8;
        let comp = ((r >> 8) & 0xff) as u8;
        let obs = match (r >> 16) % 6 {
            0 => Ob::StatusText {
                severity: Severity::from_u8((r >> 20) as u8),
                text: format!("junk {r}"),
            },
            1 => Ob::NamedValue {
                time_boot_ms: 0,
                name: ["GPS_LOSS_S", "SIG_H_M", "NIS", "PHASE", "ZZZ"][(r >> 24) as usize % 5]
                    .into(),
                value: ((r >> 30) % 1000) as f64 * 0.01,
            },
            2 => Ob::EstimatorStatus {
                time_usec: r,
                vel_ratio: f64::NAN,
                pos_horiz_ratio: ((r >> 30) % 100) as f64 * 0.1,
                pos_vert_ratio: f64::INFINITY,
                pos_horiz_accuracy_m: ((r >> 28) % 200) as f64 * 0.1,
                pos_vert_accuracy_m: f64::NAN,
                flags: 0,
            },
            3 => Ob::Heartbeat {
                mav_type: (r >> 24) as u8,
                autopilot: 3,
                system_status: 4,
            },
            4 => Ob::GpsRaw {
                fix_type: ((r >> 24) % 7) as u8,
                lat_deg: 0.0,
                lon_deg: 0.0,
                alt_msl_m: 0.0,
                h_acc_m: None,
                satellites: None,
            },
            _ => {
                tr.count_unused();
                continue;
            }
        };
        tr.observe(
            t,
            &Observed {
                system_id: sys,
                component_id: comp,
                observation: obs,
            },
        );
        if i % 1000 == 0 {
            tr.tick(t);
            let _ = tr.drain_alerts();
        }
    }
    // THEN every table stays within its bound
    assert!(tr.vehicles().len() <= cfg.max_vehicles);
    for v in tr.vehicles().values() {
        assert!(v.components.len() <= cfg.max_components);
        assert!(v.events.len() <= cfg.max_events);
        assert!(v.sigma_history.len() <= cfg.max_history);
        assert!(v.nis_history.len() <= cfg.max_history);
        assert!(v.outages.len() <= cfg.max_outages);
        for o in v.all_outages() {
            assert!(o.samples.len() <= cfg.max_outage_samples);
        }
    }
    // vehicle 1 (our onboard component) was never evicted for a stranger
    assert!(tr.vehicles().contains_key(&1));
    assert!(tr.stats().observed > 800_000);
    assert!(tr.stats().unused > 100_000);
    assert!(tr.drain_alerts().len() <= MAX_QUEUED_ALERTS);
}

#[test]
fn stale_gps_loss_right_after_alignment_is_not_an_outage() {
    // GIVEN the onboard switching to navigating with GPS_LOSS_S still large
    let mut tr = HealthTracker::new(TrackerConfig::default());
    tr.observe(0.0, &nv(1, "PHASE", 1.0));
    tr.observe(0.5, &nv(1, "GPS_LOSS_S", 30.0));
    tr.observe(1.0, &nv(1, "PHASE", 2.0));
    tr.observe(1.0, &nv(1, "GPS_LOSS_S", 31.0));
    // THEN no outage until GPS has been fused while navigating
    assert!(tr.vehicles()[&1].outage.is_none());
    tr.observe(1.5, &nv(1, "GPS_LOSS_S", 0.1));
    tr.observe(3.0, &nv(1, "GPS_LOSS_S", 1.5));
    let o = tr.vehicles()[&1].outage.as_ref().expect("a real outage");
    assert_relative_eq!(o.start_s, 1.5, epsilon = 1e-9);
}

#[test]
fn ratio_bands_follow_mission_planner() {
    assert_eq!(ratio_band(0.49), RatioBand::Green);
    assert_eq!(ratio_band(0.5), RatioBand::Amber);
    assert_eq!(ratio_band(0.79), RatioBand::Amber);
    assert_eq!(ratio_band(0.8), RatioBand::Red);
    assert_eq!(ratio_band(f64::NAN), RatioBand::Green);
}

#[test]
fn outage_samples_are_decimated_not_unbounded() {
    let cfg = TrackerConfig {
        max_outage_samples: 64,
        ..TrackerConfig::default()
    };
    let mut tr = HealthTracker::new(cfg);
    tr.observe(0.0, &nv(1, "PHASE", 2.0));
    tr.observe(0.0, &nv(1, "GPS_LOSS_S", 0.1));
    tr.observe(0.0, &nv(1, "GPS_LOSS_S", 1.0));
    for i in 0..10_000 {
        let t = i as f64 * 0.1;
        tr.observe(t, &es(1, 0.1, 1.0 + 0.0001 * t * t));
    }
    let o = tr.vehicles()[&1].outage.as_ref().expect("outage");
    assert!(o.samples.len() <= 64);
    // first and last samples survive decimation
    assert!(o.samples[0].t_s <= 0.1);
    assert!(o.samples.last().map(|s| s.t_s) > Some(999.0));
}

#[test]
fn maneuver_advice_and_heading_learning_are_tracked() {
    // GIVEN the onboard's advice (STATUSTEXT, then its gain) and OBS_HDG
    let mut tr = HealthTracker::new(TrackerConfig::default());
    tr.observe(1.0, &nv(1, "OBS_HDG", 0.85));
    assert!(tr.vehicles()[&1].onboard.advice.is_none());
    assert!(tr.vehicles()[&1]
        .onboard
        .innovation_matched_accel_noise
        .is_nan());
    tr.observe(1.5, &nv(1, "IM_ACC", 0.12));
    assert!(tr.vehicles()[&1].onboard.outage_sigma_factor.is_nan());
    tr.observe(1.6, &nv(1, "DR_KAPPA", 6.5));
    tr.observe(
        2.0,
        &onboard(
            1,
            Ob::StatusText {
                severity: Severity::Info,
                text: "INS: try yaw right 23 deg/s 20s".into(),
            },
        ),
    );
    tr.observe(2.0, &nv(1, "MNV_GAIN", 0.31));
    // THEN both are kept for the dashboard and the report
    let ob = &tr.vehicles()[&1].onboard;
    assert_relative_eq!(ob.heading_learnt_ratio, 0.85);
    assert_relative_eq!(ob.innovation_matched_accel_noise, 0.12, epsilon = 1e-12);
    assert_relative_eq!(ob.outage_sigma_factor, 6.5, epsilon = 1e-12);
    let a = ob.advice.as_ref().expect("advice kept");
    assert_eq!(a.what, "yaw right 23 deg/s 20s");
    assert_relative_eq!(a.t_s, 2.0);
    assert_relative_eq!(a.gain_per_s, 0.31, epsilon = 1e-12);
    assert!(ob.fly.is_none(), "advice alone flies nothing");
}

#[test]
fn a_flown_manoeuvre_is_tracked_from_its_statustexts() {
    // GIVEN the onboard's fly-mode STATUSTEXTs, as mavins-onboard words them
    use crate::tracker::FlyState;
    let mut tr = HealthTracker::new(TrackerConfig::default());
    let say = |tr: &mut HealthTracker, t: f64, text: &str| {
        tr.observe(
            t,
            &onboard(
                1,
                Ob::StatusText {
                    severity: Severity::Notice,
                    text: text.into(),
                },
            ),
        );
    };
    say(&mut tr, 1.0, "INS: fly refused: not in GUIDED/OFFBOARD");
    assert!(
        tr.vehicles()[&1].onboard.fly.is_none(),
        "a refusal flies nothing"
    );
    // THEN each step replaces the last: flying, done; flying, aborted
    let steps = [
        (
            "INS: flying S-turns 45 deg 13s",
            FlyState::Flying("S-turns 45 deg 13s".into()),
        ),
        (
            "INS: S-turns 45 deg done, hold",
            FlyState::Done("S-turns 45 deg".into()),
        ),
        (
            "INS: flying speed pulse +3 m/s 21s",
            FlyState::Flying("speed pulse +3 m/s 21s".into()),
        ),
        (
            "INS: maneuver aborted (tracking): 23 m off plan",
            FlyState::Aborted("(tracking): 23 m off plan".into()),
        ),
    ];
    for (i, (text, want)) in steps.into_iter().enumerate() {
        let t = 2.0 + i as f64;
        say(&mut tr, t, text);
        let f = tr.vehicles()[&1].onboard.fly.clone().expect("tracked");
        assert_eq!((f.t_s, f.state), (t, want), "{text}");
    }
    assert_eq!(
        FlyState::Flying("calibration flight 141s".into()).duration_s(),
        Some(141.0)
    );
    assert_eq!(FlyState::Flying("odd".into()).duration_s(), None);
    assert_eq!(FlyState::Done("x".into()).duration_s(), None);
    // A text that only looks alike is not one.
    assert_eq!(FlyState::from_statustext("INS: aligned, navigating"), None);
    assert_eq!(FlyState::from_statustext("GCS: INS flying"), None);
}
