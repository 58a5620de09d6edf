//! End-of-flight output: the summary JSON (`--summary-json`, what tests
//! read) and the report directory (`--report DIR`): `report.md` with one
//! PNG per outage (1σ against time, the fitted model, the limit, the warning
//! and the crossing) and `honesty.png` (predicted 1σ against the actual jump
//! at GPS return for every outage).

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;

use crate::honesty::Verdict;
use crate::screenshot::{register_fonts, FONT_FAMILY};
use crate::tracker::{Component, HealthTracker, Outage, TrackerConfig, TrackerStats, Vehicle};

/// One vehicle in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct VehicleSummary {
    /// System id.
    pub sysid: u8,
    /// Our onboard component seen?
    pub has_onboard: bool,
    /// Components (bounded).
    pub components: Vec<(u8, Component)>,
    /// Outages (finished, then the one in progress).
    pub outages: Vec<Outage>,
    /// Outages counted (including dropped ones).
    pub outage_count: u32,
    /// Events kept.
    pub events: usize,
    /// σ history kept.
    pub sigma_history: usize,
}

/// The summary written by `--summary-json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Program version.
    pub version: &'static str,
    /// The link.
    pub link: String,
    /// Session length, s.
    pub duration_s: f64,
    /// Settings.
    pub config: TrackerConfig,
    /// The χ² threshold on z².
    pub honesty_threshold: f64,
    /// Tracker counters.
    pub stats: TrackerStats,
    /// MAVLink frames received on the link.
    pub frames_received: u64,
    /// Frames that did not decode.
    pub parse_errors: u64,
    /// Frames dropped because the tracker fell behind (channel full).
    pub frames_dropped: u64,
    /// Alerts sent as STATUSTEXT.
    pub statustext_sent: u64,
    /// Peak resident memory of the process, kB (Linux; 0 elsewhere).
    pub peak_rss_kb: u64,
    /// Resident memory at the end, kB.
    pub rss_kb: u64,
    /// Vehicles.
    pub vehicles: Vec<VehicleSummary>,
}

/// `VmHWM` and `VmRSS` from `/proc/self/status`, kB (0 when unavailable).
pub fn memory_kb() -> (u64, u64) {
    let Ok(s) = std::fs::read_to_string("/proc/self/status") else {
        return (0, 0);
    };
    let get = |key: &str| {
        s.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    (get("VmHWM:"), get("VmRSS:"))
}

/// The vehicles of `tracker` as summarised.
pub fn vehicles(tracker: &HealthTracker) -> Vec<VehicleSummary> {
    tracker
        .vehicles()
        .values()
        .map(|v| VehicleSummary {
            sysid: v.system_id,
            has_onboard: v.has_onboard,
            components: v.components.iter().map(|(k, c)| (*k, *c)).collect(),
            outages: v.all_outages().cloned().collect(),
            outage_count: v.outage_count,
            events: v.events.len(),
            sigma_history: v.sigma_history.len(),
        })
        .collect()
}

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// File system.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Plotting.
    #[error("cannot plot {path}: {detail}")]
    Plot {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
}

fn opt(x: Option<f64>, prec: usize) -> String {
    x.filter(|v| v.is_finite())
        .map_or("—".into(), |v| format!("{v:.prec$}"))
}

/// Write `report.md` and its PNGs into `dir` (created if missing).
pub fn write_report(
    dir: &Path,
    tracker: &HealthTracker,
    summary: &Summary,
) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let cfg = tracker.config();
    let mut md = String::new();
    let _ = writeln!(md, "# mavins-gcs flight report\n");
    let _ = writeln!(
        md,
        "Link `{}`, {:.0} s, {} frames; limit {} m (1σ horizontal), warning {} s ahead; honesty: z² = gate² · pos_horiz_ratio ≤ {:.2} (larger of two χ²(1) at p = {}, gate {} σ).\n",
        summary.link,
        summary.duration_s,
        summary.frames_received,
        cfg.limit_m,
        cfg.warn_lead_s,
        tracker.honesty_threshold(),
        cfg.honesty_probability,
        cfg.gate_sigma
    );
    let mut points: Vec<(u8, u32, f64, f64, Verdict)> = Vec::new();
    for v in tracker.vehicles().values() {
        if v.outage_count == 0 && !v.has_onboard {
            continue;
        }
        let _ = writeln!(md, "## Vehicle {}\n", v.system_id);
        if v.outage_count == 0 {
            let _ = writeln!(md, "No GPS outage.\n");
            continue;
        }
        let _ = writeln!(
            md,
            "| # | start s | detected in s | duration s | peak σh m | onboard DR κ | warned at τ s | crossed at τ s | lead s | TTL@10 s pred / actual s (err %) | z² | verdict |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for o in v.all_outages() {
            let ttl = match (o.ttl_check, o.ttl_actual_s) {
                (Some((_, p)), Some(a)) => {
                    format!("{p:.1} / {a:.1} ({})", opt(o.ttl_error_pct, 0))
                }
                (Some((_, p)), None) => format!("{p:.1} / —"),
                _ => "—".into(),
            };
            let _ = writeln!(
                md,
                "| {} | {:.1} | {:.2} | {:.1}{} | {:.2} | {} | {} | {} | {} | {} | {} | {} |",
                o.index,
                o.start_s,
                o.detect_latency_s,
                o.duration_s,
                if o.active() { " (in progress)" } else { "" },
                o.peak_sigma_h_m,
                opt(Some(o.onboard_outage_factor), 1),
                opt(o.warned_tau_s, 1),
                opt(o.crossed_tau_s, 1),
                opt(o.lead_time_s, 1),
                ttl,
                opt(o.jump.as_ref().map(|j| j.z_sq), 2),
                o.jump.as_ref().map_or("—", |j| j.verdict.as_str()),
            );
            if let Some(j) = &o.jump {
                points.push((
                    v.system_id,
                    o.index,
                    j.predicted_sigma_m,
                    j.jump_m,
                    j.verdict,
                ));
            }
        }
        let _ = writeln!(md);
        if !v.nis_history.is_empty() {
            let name = format!("nis-{}.png", v.system_id);
            plot_nis(&dir.join(&name), v)?;
            let _ = writeln!(
                md,
                "![NIS of vehicle {}]({name})\n\nNIS of each GPS fusion as reported (`NIS`), outages shaded.\n",
                v.system_id
            );
        }
        for o in v.all_outages() {
            let name = format!("outage-{}-{}.png", v.system_id, o.index);
            plot_outage(&dir.join(&name), o, cfg)?;
            let fit = o.fit.map_or("no fit".into(), |f| {
                format!(
                    "fit σ(τ) = {:.3} + {:.5} τ² + {:.6} τ³ (rms {:.3} m, {} samples)",
                    f.a, f.b, f.c, f.rms_m, f.n
                )
            });
            let _ = writeln!(
                md,
                "![outage {} of vehicle {}]({name})\n\n{fit}\n",
                o.index, v.system_id
            );
        }
    }
    if !points.is_empty() {
        plot_honesty(
            &dir.join("honesty.png"),
            &points,
            tracker.honesty_threshold(),
        )?;
        let _ = writeln!(
            md,
            "## Predicted against actual error at GPS return\n\n![honesty](honesty.png)\n\nThe jump is `z · σ_pred` with `z² = gate² · pos_horiz_ratio` of the first fusion; the red line is the honesty threshold `√{:.2} · σ_pred`.\n",
            tracker.honesty_threshold()
        );
    }
    let path = dir.join("report.md");
    std::fs::write(&path, md).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// 1σ against time since GPS loss for one outage.
pub fn plot_outage(path: &Path, o: &Outage, cfg: &TrackerConfig) -> Result<(), ReportError> {
    register_fonts();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let pts: Vec<(f64, f64)> = o
        .samples
        .iter()
        .map(|s| (s.t_s - o.start_s, s.h_m))
        .collect();
    let vpts: Vec<(f64, f64)> = o
        .samples
        .iter()
        .filter(|s| s.v_m.is_finite())
        .map(|s| (s.t_s - o.start_s, s.v_m))
        .collect();
    let x_max = pts.last().map_or(1.0, |p| p.0).max(1.0) * 1.05;
    let y_max = pts
        .iter()
        .chain(vpts.iter())
        .map(|p| p.1)
        .fold(cfg.limit_m * 1.2, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("outage {}: 1σ against time since GPS loss", o.index),
            (FONT_FAMILY, 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("s since GPS loss")
        .y_desc("1σ, m")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(LineSeries::new(
            vec![(0.0, cfg.limit_m), (x_max, cfg.limit_m)],
            RED.stroke_width(2),
        ))
        .map_err(|e| plot_err(path, e))?
        .label(format!("limit {} m", cfg.limit_m))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
    chart
        .draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2)))
        .map_err(|e| plot_err(path, e))?
        .label("1σ horizontal (reported)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE));
    if !vpts.is_empty() {
        chart
            .draw_series(LineSeries::new(vpts, GREEN.mix(0.7)))
            .map_err(|e| plot_err(path, e))?
            .label("1σ vertical")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], GREEN));
    }
    if let Some(f) = o.fit {
        let fit: Vec<(f64, f64)> = (0..=200)
            .map(|i| x_max * f64::from(i) / 200.0)
            .map(|x| (x, f.sigma_m(x)))
            .filter(|p| p.1 <= y_max)
            .collect();
        chart
            .draw_series(LineSeries::new(fit, BLACK.mix(0.5)))
            .map_err(|e| plot_err(path, e))?
            .label("fit a + bτ² + cτ³ (final)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.5)));
    }
    if let Some(w) = o.warned_tau_s {
        chart
            .draw_series(LineSeries::new(
                vec![(w, 0.0), (w, y_max)],
                RGBColor(255, 160, 0).stroke_width(2),
            ))
            .map_err(|e| plot_err(path, e))?
            .label(format!("warning at {w:.1} s"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(255, 160, 0)));
    }
    if let Some(c) = o.crossed_tau_s {
        chart
            .draw_series(std::iter::once(Circle::new(
                (c, cfg.limit_m),
                6,
                RED.filled(),
            )))
            .map_err(|e| plot_err(path, e))?
            .label(format!("limit passed at {c:.1} s"))
            .legend(|(x, y)| Circle::new((x + 9, y), 4, RED.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT_FAMILY, 13))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

/// Predicted 1σ against the jump at GPS return, every outage.
pub fn plot_honesty(
    path: &Path,
    points: &[(u8, u32, f64, f64, Verdict)],
    threshold: f64,
) -> Result<(), ReportError> {
    register_fonts();
    let root = BitMapBackend::new(path, (700, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let m = points
        .iter()
        .flat_map(|p| [p.2, p.3])
        .filter(|x| x.is_finite())
        .fold(1.0, f64::max)
        * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "predicted 1σ against actual jump at GPS return",
            (FONT_FAMILY, 18),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..m, 0.0..m)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("predicted 1σ horizontal at GPS return, m")
        .y_desc("jump (dead-reckoned − GPS), m")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(LineSeries::new(vec![(0.0, 0.0), (m, m)], BLACK.mix(0.4)))
        .map_err(|e| plot_err(path, e))?
        .label("jump = 1σ")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.4)));
    let k = threshold.sqrt();
    chart
        .draw_series(LineSeries::new(
            vec![(0.0, 0.0), (m / k, m)],
            RED.stroke_width(2),
        ))
        .map_err(|e| plot_err(path, e))?
        .label(format!("threshold √{threshold:.2} · 1σ"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
    chart
        .draw_series(
            points
                .iter()
                .filter(|p| p.2.is_finite() && p.3.is_finite())
                .map(|p| {
                    let c = if p.4 == Verdict::Honest { GREEN } else { RED };
                    Circle::new((p.2, p.3), 6, c.filled())
                }),
        )
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT_FAMILY, 13))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

/// NIS of every reported fusion against time, outages shaded.
pub fn plot_nis(path: &Path, v: &Vehicle) -> Result<(), ReportError> {
    register_fonts();
    let root = BitMapBackend::new(path, (900, 360)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let pts: Vec<(f64, f64)> = v
        .nis_history
        .iter()
        .filter(|n| n.nis.is_finite())
        .map(|n| (n.t_s, n.nis))
        .collect();
    let x0 = pts.first().map_or(0.0, |p| p.0);
    let x1 = pts.last().map_or(1.0, |p| p.0).max(x0 + 1.0);
    let y1 = pts.iter().map(|p| p.1).fold(1.0, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption("NIS of the GPS fusions", (FONT_FAMILY, 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(x0..x1, 0.0..y1)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("s (session time)")
        .y_desc("NIS")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(v.all_outages().map(|o| {
            let end = o.end_s.unwrap_or(x1);
            Rectangle::new(
                [(o.start_s, 0.0), (end, y1)],
                RGBColor(255, 200, 120).mix(0.4).filled(),
            )
        }))
        .map_err(|e| plot_err(path, e))?;
    chart
        .draw_series(pts.iter().map(|p| Circle::new(*p, 2, BLUE.filled())))
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_link::gcs::{Observation, Observed};

    fn nv(name: &str, value: f64) -> Observed {
        Observed {
            system_id: 1,
            component_id: 191,
            observation: Observation::NamedValue {
                time_boot_ms: 0,
                name: name.into(),
                value,
            },
        }
    }

    #[test]
    fn report_has_a_row_and_plots_per_outage() {
        // GIVEN a 20 s outage whose σ passes 10 m, GPS back with NIS
        let mut tr = HealthTracker::new(TrackerConfig::default());
        for k in 0..400 {
            let t = f64::from(k) * 0.1;
            let tau = t - 10.0;
            let out = (0.0..20.0).contains(&tau);
            tr.observe(t, &nv("PHASE", 2.0));
            tr.observe(t, &nv("GPS_LOSS_S", if out { tau } else { 0.1 }));
            let s = if out { 1.0 + 0.03 * tau * tau } else { 1.0 };
            tr.observe(t, &nv("SIG_H_M", s));
            tr.observe(t, &nv("DR_KAPPA", 4.0));
            tr.observe(t, &nv("NIS", 2.0 + (f64::from(k) * 0.37).sin()));
            tr.tick(t);
        }
        let dir = std::env::temp_dir().join(format!("gcs-report-{}", std::process::id()));
        let summary = Summary {
            version: "test",
            link: "udpin:127.0.0.1:1".into(),
            duration_s: 40.0,
            config: tr.config().clone(),
            honesty_threshold: tr.honesty_threshold(),
            stats: tr.stats(),
            frames_received: 0,
            parse_errors: 0,
            frames_dropped: 0,
            statustext_sent: 0,
            peak_rss_kb: 0,
            rss_kb: 0,
            vehicles: vehicles(&tr),
        };
        // WHEN the report is written
        write_report(&dir, &tr, &summary).expect("report");
        // THEN it has the outage's row and its plots
        let md = std::fs::read_to_string(dir.join("report.md")).expect("md");
        assert!(md.contains("| 1 | 10.0 | 0.60 | 19.9 |"), "{md}");
        // the onboard's virtual-outage factor at the outage, after peak σh
        assert!(md.contains("| onboard DR κ |"), "{md}");
        let row = md.lines().find(|l| l.starts_with("| 1 |")).expect("row");
        let cells: Vec<&str> = row.split(" | ").collect();
        assert_eq!(cells[5], "4.0", "{row}");
        for f in ["outage-1-1.png", "nis-1.png"] {
            let b = std::fs::read(dir.join(f)).expect(f);
            assert_eq!(&b[1..4], b"PNG", "{f}");
        }
        // σ = 1 + 0.03 τ² passes 10 m at τ = √300 = 17.3 s
        let o = &summary.vehicles[0].outages[0];
        assert!((o.crossed_tau_s.expect("crossed") - 300f64.sqrt()).abs() < 0.2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
