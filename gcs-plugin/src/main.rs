//! `mavins-gcs`: the ground-station side-car that tracks the estimator's health.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use clap::Parser;
use mavins_gcs::app::{self, AppOptions, Display};
use mavins_gcs::TrackerConfig;
use mavins_link::LinkUrl;

/// Watches a mavins estimator's health beside any ground station
/// (QGroundControl, Mission Planner, MAVProxy): GPS-outage timer, uncertainty
/// growth, time to the error limit, and whether the filter was honest when GPS
/// came back.
///
/// Attach it to your GCS's MAVLink fan-out or to the radio:
///
///   mavproxy.py --master /dev/ttyUSB0 --out udp:127.0.0.1:14551   then
///   mavins-gcs --connect udpin:127.0.0.1:14551
///
///   mavlink-router with a UDP client endpoint to 127.0.0.1:14552, then
///   mavins-gcs --connect udpin:0.0.0.0:14552
///
///   mavins-gcs --connect serial:/dev/ttyUSB0:57600 --lines      (the radio itself)
///
/// Alerts are printed and sent back into the link as STATUSTEXT (texts
/// start "GCS:"), so QGroundControl and Mission Planner show and speak them.
/// See docs/GCS.md.
#[derive(Debug, Parser)]
#[command(name = "mavins-gcs", version, about, long_about, verbatim_doc_comment)]
struct Cli {
    /// The MAVLink link: udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT,
    /// tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long, value_name = "URL")]
    connect: String,

    /// Horizontal 1σ limit, m.
    #[arg(long, default_value_t = 10.0, value_name = "M")]
    limit_m: f64,

    /// Warn when the limit is predicted within this many seconds.
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    warn_s: f64,

    /// The onboard estimator's GPS position gate, σ (its
    /// estimator.gps.pos_gate_sigma): converts test ratios into ν²/S.
    #[arg(long, default_value_t = 5.0, value_name = "SIGMA")]
    gate_sigma: f64,

    /// Probability of the honesty (χ²) test at GPS return.
    #[arg(long, default_value_t = 0.99, value_name = "P")]
    honesty_p: f64,

    /// Component id of our onboard estimator.
    #[arg(long, default_value_t = 191, value_name = "ID")]
    onboard_compid: u8,

    /// Record the session to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,

    /// Write the end-of-flight report (report.md and PNG plots) here.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,

    /// Write a JSON summary (outages, verdicts, counters) here at the end.
    #[arg(long, value_name = "FILE")]
    summary_json: Option<PathBuf>,

    /// Terminal dashboard (default when stdout is a terminal).
    #[arg(long, conflicts_with = "lines")]
    tui: bool,

    /// Plain lines: a status line per vehicle each second and one per alert
    /// (default when stdout is not a terminal).
    #[arg(long)]
    lines: bool,

    /// Stop after this many seconds (default: until Ctrl-C or q).
    #[arg(long, value_name = "S")]
    run_for: Option<f64>,

    /// Do not send alerts into the link as STATUSTEXT.
    #[arg(long)]
    no_statustext: bool,

    /// Component id the STATUSTEXT alerts are sent from (the system id is
    /// the vehicle's); 191 makes GCSs file them with the INS's own texts.
    #[arg(long, default_value_t = 191, value_name = "ID")]
    alert_compid: u8,

    /// System id of the side-car's own 1 Hz HEARTBEAT (MAV_TYPE_GCS, component
    /// 190), which lets routers learn the route to it; 0 sends none.
    #[arg(long, default_value_t = 0, value_name = "ID")]
    heartbeat_sysid: u8,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let display = if cli.lines {
        Display::Lines
    } else if cli.tui || std::io::stdout().is_terminal() {
        Display::Tui
    } else {
        Display::Lines
    };
    // Logs go to stderr (never into the dashboard's screen).
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new(if display == Display::Tui {
                    "off"
                } else {
                    "warn"
                })
            }),
        )
        .with_writer(std::io::stderr)
        .init();
    let url: LinkUrl = cli
        .connect
        .parse()
        .with_context(|| format!("--connect {}", cli.connect))?;
    anyhow::ensure!(cli.limit_m > 0.0, "--limit-m must be positive");
    let run_for = match cli.run_for {
        Some(s) if s.is_finite() && s > 0.0 && s <= 1e9 => Some(Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!(
            "--run-for {s}: must be a positive number of seconds, at most 1e9 (omit it to run until stopped)"
        ),
        None => None,
    };
    let tracker = TrackerConfig {
        limit_m: cli.limit_m,
        warn_lead_s: cli.warn_s,
        gate_sigma: cli.gate_sigma,
        honesty_probability: cli.honesty_p,
        onboard_component_id: cli.onboard_compid,
        ..TrackerConfig::default()
    };
    let opts = AppOptions {
        url,
        url_text: cli.connect.clone(),
        tracker,
        record: cli.record,
        report: cli.report,
        summary_json: cli.summary_json,
        display,
        run_for,
        send_alerts: !cli.no_statustext,
        alert_component_id: cli.alert_compid,
        heartbeat_system_id: cli.heartbeat_sysid,
        status_interval_s: 1.0,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let summary = rt.block_on(app::run(opts))?;
    if display == Display::Lines {
        println!(
            "summary: {:.1} s, {} frames, {} alerts, {} vehicles, peak RSS {} kB",
            summary.duration_s,
            summary.frames_received,
            summary.stats.alerts,
            summary.vehicles.len(),
            summary.peak_rss_kb
        );
    }
    Ok(())
}
