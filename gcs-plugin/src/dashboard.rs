//! The terminal dashboard (ratatui): per vehicle a status line, the outage
//! timer, time to limit, innovation ratios coloured with Mission Planner's
//! bands (green < 0.5, amber 0.5–0.8, red ≥ 0.8) for our estimator beside
//! the autopilot's EKF, the 1σ chart against the limit, and the event log.
//!
//! [`draw`] renders onto any ratatui backend, so tests draw on a
//! `TestBackend` and read the buffer.

use ratatui::layout::{Constraint, Direction, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};
use ratatui::Frame;

use crate::lines::phase_name;
use crate::tracker::{ratio_band, HealthTracker, RatioBand, Vehicle};
use mavins_link::gcs::Severity;

/// The testing-maneuver line: what fly mode last did with a manoeuvre —
/// flying (for its duration and [`FLYING_MARGIN_S`] more), aborted (for a
/// minute), done (for a minute, unless advice came after) — else the
/// advice of the last minute, else how much the heading is being learnt
/// (`OBS_HDG`).
fn maneuver_line(ob: &crate::tracker::OnboardState, t_s: f64) -> Line<'static> {
    use crate::tracker::FlyState;
    let advice_t = ob.advice.as_ref().map_or(f64::NEG_INFINITY, |a| a.t_s);
    let flown = ob.fly.as_ref().filter(|f| {
        let age = t_s - f.t_s;
        match &f.state {
            FlyState::Flying(_) => {
                age <= f.state.duration_s().unwrap_or(ADVICE_SHOWN_S) + FLYING_MARGIN_S
            }
            FlyState::Aborted(_) => age <= ADVICE_SHOWN_S,
            FlyState::Done(_) => age <= ADVICE_SHOWN_S && f.t_s >= advice_t,
        }
    });
    if let Some(f) = flown {
        let (tag, colour, what) = match &f.state {
            FlyState::Flying(w) => ("FLYING ", Color::Green, w.clone()),
            FlyState::Done(w) => ("DONE ", Color::Green, format!("{w}, hold")),
            FlyState::Aborted(w) => ("ABORTED ", Color::Red, w.clone()),
        };
        return Line::from(vec![
            Span::styled(tag, Style::default().fg(Color::Black).bg(colour)),
            Span::styled(
                what,
                Style::default().fg(colour).add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!(", {:.0} s ago", t_s - f.t_s)),
        ]);
    }
    match ob.advice.as_ref().filter(|a| t_s - a.t_s <= ADVICE_SHOWN_S) {
        Some(a) => Line::from(vec![
            Span::styled("TRY ", Style::default().fg(Color::Black).bg(Color::Cyan)),
            Span::styled(
                a.what.clone(),
                Style::default()
                    .fg(Color::Cyan)
                    .add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!(
                "  {} nats/s, {:.0} s ago",
                num(a.gain_per_s, 2),
                t_s - a.t_s
            )),
        ]),
        None => Line::from(format!(
            "heading learnt: variance ratio {} over the window (1 = not learnt)",
            num(ob.heading_learnt_ratio, 2)
        )),
    }
}

/// How long an advice stays on the dashboard, s.
pub const ADVICE_SHOWN_S: f64 = 60.0;

/// How long FLYING stays on the dashboard after its manoeuvre should have
/// ended (its duration), s: no DONE or ABORTED came (a lost STATUSTEXT).
pub const FLYING_MARGIN_S: f64 = 10.0;

/// Mission Planner's amber.
pub const AMBER: Color = Color::Rgb(255, 176, 0);

/// The colour of a ratio's band.
pub fn band_colour(r: f64) -> Color {
    match ratio_band(r) {
        RatioBand::Green => Color::Green,
        RatioBand::Amber => AMBER,
        RatioBand::Red => Color::Red,
    }
}

fn num(x: f64, prec: usize) -> String {
    if x.is_finite() {
        format!("{x:.prec$}")
    } else {
        "—".into()
    }
}

fn ratio_spans(label: &str, pairs: &[(&str, f64)]) -> Vec<Span<'static>> {
    let mut v = vec![Span::styled(
        format!("{label} "),
        Style::default().add_modifier(Modifier::BOLD),
    )];
    for (name, r) in pairs {
        v.push(Span::raw(format!("{name} ")));
        v.push(Span::styled(
            format!("{} ", num(*r, 2)),
            Style::default().fg(band_colour(*r)),
        ));
    }
    v
}

fn autopilot_name(code: u8) -> &'static str {
    match code {
        3 => "ArduPilot",
        12 => "PX4",
        0 => "no autopilot seen",
        _ => "autopilot",
    }
}

fn severity_colour(s: Severity) -> Color {
    match s {
        Severity::Emergency | Severity::Alert | Severity::Critical | Severity::Error => Color::Red,
        Severity::Warning => AMBER,
        _ => Color::Gray,
    }
}

/// Draw the whole dashboard for `tracker` at local time `t_s`.
pub fn draw(f: &mut Frame<'_>, tracker: &HealthTracker, t_s: f64, link: &str) {
    let area = f.area();
    let outer = Layout::default()
        .direction(Direction::Vertical)
        .constraints([Constraint::Length(1), Constraint::Min(0)])
        .split(area);
    let st = tracker.stats();
    f.render_widget(
        Paragraph::new(Line::from(vec![
            Span::styled(
                " mavins-gcs ",
                Style::default().fg(Color::Black).bg(Color::Cyan),
            ),
            Span::raw(format!(
                " {link}  t {t_s:.1} s  vehicles {}  msgs {}  other {}  limit {} m  (q quits)",
                tracker.vehicles().len(),
                st.observed,
                st.unused,
                tracker.config().limit_m
            )),
        ])),
        outer[0],
    );
    // Vehicles with our onboard component first; at most three drawn.
    let mut vs: Vec<&Vehicle> = tracker.vehicles().values().collect();
    vs.sort_by_key(|v| (!v.has_onboard, v.system_id));
    vs.truncate(3);
    if vs.is_empty() {
        f.render_widget(
            Paragraph::new("waiting for MAVLink from a vehicle…")
                .block(Block::default().borders(Borders::ALL)),
            outer[1],
        );
        return;
    }
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints(vec![Constraint::Ratio(1, vs.len() as u32); vs.len()])
        .split(outer[1]);
    for (v, r) in vs.iter().zip(rows.iter()) {
        draw_vehicle(f, tracker, v, t_s, *r);
    }
}

fn draw_vehicle(f: &mut Frame<'_>, tr: &HealthTracker, v: &Vehicle, t_s: f64, area: Rect) {
    let cfg = tr.config();
    let title = format!(
        " vehicle {} · INS {} · {} ",
        v.system_id,
        if v.has_onboard {
            format!("comp {}", cfg.onboard_component_id)
        } else {
            "not seen".into()
        },
        autopilot_name(v.autopilot.autopilot)
    );
    let block = Block::default().borders(Borders::ALL).title(title);
    let inner = block.inner(area);
    f.render_widget(block, area);
    let cols = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Percentage(55), Constraint::Percentage(45)])
        .split(inner);
    let left = Layout::default()
        .direction(Direction::Vertical)
        .constraints([Constraint::Length(6), Constraint::Min(3)])
        .split(cols[0]);

    let ob = &v.onboard;
    let silent = v.has_onboard && t_s - ob.last_seen_s > cfg.silent_after_s;
    let phase = if !v.has_onboard {
        "NO INS".to_string()
    } else if silent {
        format!("INS SILENT {:.0} s", t_s - ob.last_seen_s)
    } else {
        match phase_name(ob.phase) {
            "NAV" => "NAVIGATING".into(),
            "ALIGN" => "ALIGNING".into(),
            "WAIT" => "WAITING FOR GPS".into(),
            _ => "PHASE ?".into(),
        }
    };
    let over = ob.sigma_h_m >= cfg.limit_m;
    let status = Line::from(vec![
        Span::styled(
            format!("{phase} "),
            Style::default()
                .fg(if silent { Color::Red } else { Color::Cyan })
                .add_modifier(Modifier::BOLD),
        ),
        if v.outage.is_some() {
            Span::styled("GPS LOST ", Style::default().fg(Color::Black).bg(AMBER))
        } else {
            Span::styled("GPS OK ", Style::default().fg(Color::Green))
        },
        Span::styled(
            format!(" σh {} m", num(ob.sigma_h_m, 2)),
            Style::default().fg(if over { Color::Red } else { Color::White }),
        ),
        Span::raw(format!(
            "  σv {} m  σvh {} m/s  hdg {}°",
            num(ob.sigma_v_m, 2),
            num(ob.sigma_vh_mps, 2),
            num(ob.heading_sigma_deg, 1)
        )),
    ]);
    let outage_line = match &v.outage {
        Some(o) => Line::from(vec![
            Span::styled(
                format!("OUTAGE {:.1} s", t_s - o.start_s),
                Style::default().fg(AMBER).add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!(
                "  (#{}, detected in {:.2} s)",
                o.index, o.detect_latency_s
            )),
        ]),
        None => match v.outages.back() {
            Some(o) => {
                let verdict = o.jump.as_ref().map_or("judging…".to_string(), |j| {
                    format!(
                        "{} (z² {:.1} vs {:.1})",
                        j.verdict.as_str(),
                        j.z_sq,
                        j.threshold
                    )
                });
                Line::from(format!(
                    "no outage · last: {:.1} s, peak σh {} m, {}",
                    o.duration_s,
                    num(o.peak_sigma_h_m, 1),
                    verdict
                ))
            }
            None => Line::from("no outage so far"),
        },
    };
    let ttl = v.outage.as_ref().and_then(|o| o.ttl_fit_s);
    let ttl_line = Line::from(vec![
        Span::raw("time to limit "),
        Span::styled(
            match (v.outage.as_ref(), ttl) {
                (Some(_), Some(t)) => format!("{t:.1} s (fit)"),
                (Some(_), None) => "fitting…".into(),
                (None, _) => "— (GPS)".into(),
            },
            Style::default()
                .fg(if ttl.is_some_and(|t| t <= cfg.warn_lead_s) {
                    AMBER
                } else {
                    Color::White
                })
                .add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!(
            "  onboard TTL {} s  limit {} m",
            num(ob.ttl_onboard_s, 1),
            cfg.limit_m
        )),
        // κ > 1: the onboard's virtual outages widened its σ growth.
        Span::styled(
            format!("  DR κ {}", num(ob.outage_sigma_factor, 1)),
            Style::default().fg(if ob.outage_sigma_factor > 1.0 {
                AMBER
            } else {
                Color::White
            }),
        ),
    ]);
    let ap = &v.autopilot.ratios;
    let ratios_ins = Line::from(ratio_spans(
        "INS",
        &[
            ("vel", ob.ratios.vel),
            ("pos", ob.ratios.pos_h),
            ("hgt", ob.ratios.pos_v),
        ],
    ));
    let mut ekf = ratio_spans(
        "EKF",
        &[
            ("vel", ap.vel),
            ("pos", ap.pos_h),
            ("hgt", ap.pos_v),
            ("mag", ap.mag),
        ],
    );
    ekf.push(Span::raw(format!(" NIS {}", num(ob.nis, 2))));
    f.render_widget(
        Paragraph::new(vec![
            status,
            outage_line,
            ttl_line,
            ratios_ins,
            Line::from(ekf),
            maneuver_line(ob, t_s),
        ]),
        left[0],
    );

    // Event log: newest last.
    let h = left[1].height.saturating_sub(2) as usize;
    let events: Vec<Line> = v
        .events
        .iter()
        .rev()
        .take(h)
        .rev()
        .map(|e| {
            Line::from(vec![
                Span::raw(format!("{:>7.1} ", e.t_s)),
                Span::styled(
                    format!("{:<8} ", e.severity.name()),
                    Style::default().fg(severity_colour(e.severity)),
                ),
                Span::raw(format!("{:<7} {}", e.source, e.text)),
            ])
        })
        .collect();
    f.render_widget(
        Paragraph::new(events).block(Block::default().borders(Borders::TOP).title(" events ")),
        left[1],
    );

    draw_chart(f, tr, v, t_s, cols[1]);
}

fn draw_chart(f: &mut Frame<'_>, tr: &HealthTracker, v: &Vehicle, t_s: f64, area: Rect) {
    let limit = tr.config().limit_m;
    // The current outage, else the last one, else the recent history.
    let (title, start, samples): (String, f64, Vec<(f64, f64)>) = match v.latest_outage() {
        Some(o) => (
            format!(" 1σ h (m) vs s since GPS loss #{} ", o.index),
            o.start_s,
            o.samples
                .iter()
                .map(|s| (s.t_s - o.start_s, s.h_m))
                .collect(),
        ),
        None => {
            let start = v.sigma_history.front().map_or(t_s, |s| s.t_s);
            (
                " 1σ h (m) vs s ".to_string(),
                start,
                v.sigma_history
                    .iter()
                    .map(|s| (s.t_s - start, s.h_m))
                    .collect(),
            )
        }
    };
    let _ = start;
    let mut x_max = samples.last().map_or(10.0, |p| p.0).max(10.0);
    let fit = v.latest_outage().and_then(|o| o.fit);
    let crossing = v.latest_outage().and_then(|o| {
        fit.and_then(|ff| ff.crossing_tau_s(limit, 0.0))
            .filter(|_| o.active())
    });
    if let Some(c) = crossing {
        x_max = x_max.max((c * 1.1).min(x_max * 3.0));
    }
    let fit_pts: Vec<(f64, f64)> = match fit {
        Some(ff) => (0..=60)
            .map(|i| {
                let x = x_max * i as f64 / 60.0;
                (x, ff.sigma_m(x))
            })
            .collect(),
        None => Vec::new(),
    };
    let y_max = samples
        .iter()
        .map(|p| p.1)
        .fold(limit * 1.2, f64::max)
        .min(limit * 3.0);
    let fit_pts: Vec<(f64, f64)> = fit_pts.into_iter().filter(|p| p.1 <= y_max).collect();
    let limit_pts = [(0.0, limit), (x_max, limit)];
    let datasets = vec![
        Dataset::default()
            .name("limit")
            .marker(Marker::HalfBlock)
            .graph_type(GraphType::Line)
            .style(Style::default().fg(Color::Red))
            .data(&limit_pts),
        Dataset::default()
            .name("fit")
            .marker(Marker::HalfBlock)
            .graph_type(GraphType::Line)
            .style(Style::default().fg(Color::DarkGray))
            .data(&fit_pts),
        Dataset::default()
            .name("σh")
            .marker(Marker::HalfBlock)
            .graph_type(GraphType::Line)
            .style(Style::default().fg(Color::Cyan))
            .data(&samples),
    ];
    let chart = Chart::new(datasets)
        .block(Block::default().borders(Borders::LEFT).title(title))
        .x_axis(
            Axis::default()
                .bounds([0.0, x_max])
                .labels(vec![Span::raw("0"), Span::raw(format!("{x_max:.0}"))]),
        )
        .y_axis(
            Axis::default()
                .bounds([0.0, y_max])
                .labels(vec![Span::raw("0"), Span::raw(format!("{y_max:.0}"))]),
        );
    f.render_widget(chart, area);
}
