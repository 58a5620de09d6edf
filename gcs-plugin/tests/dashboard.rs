//! GIVEN a tracker fed a synthetic flight (onboard estimator in a GPS outage,
//! ArduPilot's EKF beside it)
//! WHEN the dashboard is drawn on a ratatui `TestBackend`
//! THEN the buffer shows the status line, the outage timer, the time to
//! limit, the ratios in Mission Planner's colours, the chart against the
//! limit and the event log.
//!
//! `MAVINS_WRITE_SCREENSHOT=1 cargo test -p mavins-gcs --test dashboard`
//! regenerates `docs/gcs-dashboard.png` from the same buffer.

use mavins_gcs::dashboard::{self, AMBER};
use mavins_gcs::{HealthTracker, TrackerConfig};
use mavins_link::gcs::{Observation as Ob, Observed, Severity};
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::style::Color;
use ratatui::Terminal;

fn ob(comp: u8, observation: Ob) -> Observed {
    Observed {
        system_id: 1,
        component_id: comp,
        observation,
    }
}

fn nv(name: &str, value: f64) -> Observed {
    ob(
        191,
        Ob::NamedValue {
            time_boot_ms: 0,
            name: name.into(),
            value,
        },
    )
}

/// GPS lost at 30 s; σ = 0.9 + 0.004 τ² + 0.0002 τ³; drawn at 42 s.
fn tracker() -> (HealthTracker, f64) {
    let mut tr = HealthTracker::new(TrackerConfig::default());
    let sigma = |t: f64| {
        let tau = (t - 30.0).max(0.0);
        0.9 + 0.004 * tau * tau + 0.0002 * tau.powi(3)
    };
    tr.observe(
        0.0,
        &ob(
            1,
            Ob::Heartbeat {
                mav_type: 2,
                autopilot: 3,
                system_status: 4,
            },
        ),
    );
    tr.observe(
        0.5,
        &ob(
            191,
            Ob::StatusText {
                severity: Severity::Info,
                text: "INS: aligned, navigating".into(),
            },
        ),
    );
    let mut t = 0.0;
    while t <= 42.0 {
        let loss = if t >= 30.0 { t - 30.0 } else { 0.1 };
        tr.observe(t, &nv("PHASE", 2.0));
        tr.observe(t, &nv("GPS_LOSS_S", loss));
        tr.observe(t, &nv("SIG_H_M", sigma(t)));
        tr.observe(t, &nv("SIG_V_M", 1.5 * sigma(t)));
        tr.observe(t, &nv("TTL_S", 25.0));
        tr.observe(t, &nv("DR_KAPPA", 6.5));
        tr.observe(t, &nv("NIS", 3.2));
        tr.observe(
            t,
            &ob(
                191,
                Ob::EstimatorStatus {
                    time_usec: 0,
                    vel_ratio: 0.12,
                    pos_horiz_ratio: 0.62,
                    pos_vert_ratio: 0.91,
                    pos_horiz_accuracy_m: sigma(t),
                    pos_vert_accuracy_m: 1.5 * sigma(t),
                    flags: 0,
                },
            ),
        );
        tr.observe(
            t,
            &ob(
                1,
                Ob::EkfStatusReport {
                    velocity: 0.3,
                    pos_horiz: 0.55,
                    pos_vert: 0.85,
                    compass: 0.1,
                    terrain_alt: 0.0,
                    flags: 0,
                },
            ),
        );
        if (t - 35.0).abs() < 1e-9 {
            tr.observe(
                t,
                &ob(
                    191,
                    Ob::StatusText {
                        severity: Severity::Info,
                        text: "INS: try left turn 9 deg/s 20s".into(),
                    },
                ),
            );
            tr.observe(t, &nv("MNV_GAIN", 0.22));
        }
        tr.tick(t);
        t += 0.5;
    }
    (tr, 42.0)
}

fn draw(w: u16, h: u16) -> Buffer {
    let (tr, t) = tracker();
    let mut term = Terminal::new(TestBackend::new(w, h)).expect("terminal");
    term.draw(|f| dashboard::draw(f, &tr, t, "udpin:127.0.0.1:14551"))
        .expect("draw");
    term.backend().buffer().clone()
}

fn text(buf: &Buffer) -> Vec<String> {
    (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf.cell((x, y)).map_or(" ", |c| c.symbol()))
                .collect()
        })
        .collect()
}

/// The foreground colour of the first cell of `needle` after `line_has` on the line containing it.
fn colour_of(buf: &Buffer, lines: &[String], line_has: &str, needle: &str) -> Option<Color> {
    for (y, l) in lines.iter().enumerate() {
        if let Some(p) = l.find(line_has) {
            let rest = &l[p..];
            let q = rest.find(needle)?;
            let col = l[..p + q].chars().count() as u16;
            return buf.cell((col, y as u16)).map(|c| c.fg);
        }
    }
    None
}

#[test]
fn dashboard_shows_every_field() {
    let buf = draw(150, 36);
    let lines = text(&buf);
    let all = lines.join("\n");
    // status line
    assert!(
        all.contains("vehicle 1 · INS comp 191 · ArduPilot"),
        "{all}"
    );
    assert!(all.contains("NAVIGATING"), "{all}");
    assert!(all.contains("GPS LOST"), "{all}");
    // σh at 42 s: 0.9 + 0.004·144 + 0.0002·1728 = 1.8216
    assert!(all.contains("σh 1.82 m"), "{all}");
    // outage timer: 12.0 s since 30 s
    assert!(all.contains("OUTAGE 12.0 s"), "{all}");
    // time to limit from the fit: analytic root of 0.9 + 0.004τ² + 0.0002τ³ = 10 is
    // τ = 30.128 s (bisection of the closed form), so 18.1 s remain at τ = 12 s
    assert!(all.contains("time to limit 18.1 s (fit)"), "{all}");
    assert!(all.contains("onboard TTL 25.0 s"), "{all}");
    // the onboard's virtual-outage factor, amber when it widens the σ
    assert!(all.contains("DR κ 6.5"), "{all}");
    assert_eq!(colour_of(&buf, &lines, "onboard TTL", "DR κ"), Some(AMBER));
    // ratios, coloured with Mission Planner's bands
    assert_eq!(
        colour_of(&buf, &lines, "INS vel", "0.12"),
        Some(Color::Green)
    );
    assert_eq!(colour_of(&buf, &lines, "INS vel", "0.62"), Some(AMBER));
    assert_eq!(colour_of(&buf, &lines, "INS vel", "0.91"), Some(Color::Red));
    assert_eq!(
        colour_of(&buf, &lines, "EKF vel", "0.30"),
        Some(Color::Green)
    );
    assert_eq!(colour_of(&buf, &lines, "EKF vel", "0.55"), Some(AMBER));
    assert_eq!(colour_of(&buf, &lines, "EKF vel", "0.85"), Some(Color::Red));
    assert!(all.contains("NIS 3.20"), "{all}");
    // the testing maneuver advised 7 s ago, with its gain
    assert!(
        all.contains("TRY left turn 9 deg/s 20s  0.22 nats/s, 7 s ago"),
        "{all}"
    );
    // the chart against the limit
    assert!(all.contains("1σ h (m) vs s since GPS loss #1"), "{all}");
    assert!(all.contains("limit"), "{all}");
    // event log: the onboard's text and our alerts
    assert!(all.contains("INS: aligned, navigating"), "{all}");
    assert!(all.contains("GCS: GPS lost"), "{all}");
    assert!(all.contains("GCS: sigma_h"), "{all}");

    // The screenshot: rendered from this buffer. Always rendered (to a temp
    // file) so the PNG path is exercised; written into docs/ on request.
    let out = if std::env::var_os("MAVINS_WRITE_SCREENSHOT").is_some() {
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/gcs-dashboard.png")
    } else {
        std::env::temp_dir().join(format!("gcs-dashboard-{}.png", std::process::id()))
    };
    mavins_gcs::screenshot::buffer_to_png(&buf, &out, 9, 18).expect("png");
    let bytes = std::fs::read(&out).expect("png written");
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(bytes.len() > 10_000, "{} bytes", bytes.len());
}

/// GIVEN the flight above and then fly mode's STATUSTEXTs (a manoeuvre
/// flown after the advice, then one aborted) WHEN drawn THEN the
/// testing-maneuver line shows what fly mode did in place of the advice:
/// FLYING in green, then ABORTED with its reason in red.
#[test]
fn dashboard_shows_a_flown_manoeuvre_in_place_of_the_advice() {
    let (mut tr, t) = tracker();
    let draw_at = |tr: &HealthTracker, at: f64| {
        let mut term = Terminal::new(TestBackend::new(150, 36)).expect("terminal");
        term.draw(|f| dashboard::draw(f, tr, at, "udpin:127.0.0.1:14551"))
            .expect("draw");
        term.backend().buffer().clone()
    };
    let say = |tr: &mut HealthTracker, at: f64, text: &str| {
        tr.observe(
            at,
            &ob(
                191,
                Ob::StatusText {
                    severity: Severity::Notice,
                    text: text.into(),
                },
            ),
        );
    };
    say(&mut tr, t, "INS: flying left turn 9 deg/s 20s");
    let buf = draw_at(&tr, t + 4.0);
    let lines = text(&buf);
    let all = lines.join("\n");
    assert!(
        all.contains("FLYING left turn 9 deg/s 20s, 4 s ago"),
        "{all}"
    );
    assert!(
        !all.contains("TRY left turn"),
        "the advice gives way: {all}"
    );
    assert_eq!(
        colour_of(&buf, &lines, "FLYING", "left turn"),
        Some(Color::Green)
    );
    say(
        &mut tr,
        t + 6.0,
        "INS: maneuver aborted (tracking): 23 m off plan",
    );
    let buf = draw_at(&tr, t + 7.0);
    let lines = text(&buf);
    let all = lines.join("\n");
    assert!(
        all.contains("ABORTED (tracking): 23 m off plan, 1 s ago"),
        "{all}"
    );
    assert_eq!(
        colour_of(&buf, &lines, "ABORTED", "(tracking)"),
        Some(Color::Red)
    );
    // Advice after the abort does not hide it (the executor refuses until
    // GUIDED is engaged again) ...
    say(&mut tr, t + 8.0, "INS: try S-turns 45 deg 13s");
    let all = text(&draw_at(&tr, t + 9.0)).join("\n");
    assert!(all.contains("ABORTED (tracking)"), "{all}");
    // ... but a minute later the line is back to the heading's learning.
    let all = text(&draw_at(&tr, t + 70.0)).join("\n");
    assert!(
        !all.contains("ABORTED") && all.contains("heading learnt"),
        "{all}"
    );
    // A 141 s calibration flight shows FLYING through its length (the
    // advisor is silent meanwhile), and not 10 s past it.
    say(&mut tr, t + 100.0, "INS: flying calibration flight 141s");
    let all = text(&draw_at(&tr, t + 230.0)).join("\n");
    assert!(
        all.contains("FLYING calibration flight 141s, 130 s ago"),
        "{all}"
    );
    let all = text(&draw_at(&tr, t + 252.0)).join("\n");
    assert!(!all.contains("FLYING"), "{all}");
}

#[test]
fn dashboard_waits_politely_with_no_vehicle() {
    let tr = HealthTracker::new(TrackerConfig::default());
    let mut term = Terminal::new(TestBackend::new(80, 10)).expect("terminal");
    term.draw(|f| dashboard::draw(f, &tr, 1.0, "udpin:0.0.0.0:14550"))
        .expect("draw");
    let all = text(term.backend().buffer()).join("\n");
    assert!(all.contains("waiting for MAVLink"), "{all}");
}
