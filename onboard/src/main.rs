//! `mavins-onboard`: the companion-computer GPS/INS estimator. A thin shell
//! over the library: `run` (live, attached to an autopilot), `bench` (its
//! latency, CPU and memory over loopback), `replay` (rerun
//! a recording bit-exactly), `replay-dataset` (the recorded drive with its
//! outage protocol).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use mavins_core::estimator::outage_calibration::OutageCalibrationConfig;
use mavins_core::estimator::EstimatorConfig;
use mavins_onboard::config::{OnboardConfig, OutputMode};
use mavins_onboard::dataset::{Drive0708, OutageProtocol};
use mavins_onboard::replay_dataset::{run_protocol, FilterReport, ReplaySettings};
use mavins_onboard::run::{run, RunOptions};

/// Longest `--run-for`, s (about 32 years: timers are built from it).
const MAX_RUN_FOR_S: f64 = 1e9;

/// GPS/INS estimator for drones with low-cost MEMS sensors, attached to a PX4
/// or ArduPilot autopilot over MAVLink (serial, UDP or TCP).
///
/// Connection strings use MAVProxy's form, e.g. `serial:/dev/ttyACM0:921600`,
/// `udpin:0.0.0.0:14540`, `tcpout:127.0.0.1:5760`.
#[derive(Debug, Parser)]
#[command(name = "mavins-onboard", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

const RUN_EXAMPLES: &str = "Examples:
  # PX4 SITL (its onboard link sends to UDP 14540), ODOMETRY back to EKF2:
  mavins-onboard run --autopilot udpin:0.0.0.0:14540 --output odometry
  # ArduPilot over a serial port, QGroundControl on the LAN, recording:
  mavins-onboard run --autopilot serial:/dev/ttyAMA0:921600 --gcs udpout:192.168.1.10:14550 --record flight.mcap
  # ArduPilot SITL over TCP, GPS_INPUT as a virtual GPS, settings from a file:
  mavins-onboard run --autopilot tcpout:127.0.0.1:5760 --output gps-input --config mavins-onboard.toml
  # MAVLink 2 signing towards the GCS (key: `openssl rand -hex 32 > mavlink.key`):
  mavins-onboard run --autopilot udpin:0.0.0.0:14540 --gcs udpout:192.168.1.10:14550 --signing-key mavlink.key
  # Logs: RUST_LOG=info (default), RUST_LOG=mavins_onboard=debug";

#[derive(Debug, Subcommand)]
enum Command {
    /// Attach to a PX4 or ArduPilot autopilot over MAVLink, run the
    /// estimator live, send health to the GCS and (optionally) estimates back
    /// to the autopilot and a recording to MCAP. Stops on SIGINT / SIGTERM.
    ///
    /// Connection strings use MAVProxy's form: `udpin:HOST:PORT`,
    /// `udpout:HOST:PORT`, `tcpin:HOST:PORT`, `tcpout:HOST:PORT`,
    /// `serial:DEVICE:BAUD`. Flags override the config file.
    #[command(after_help = RUN_EXAMPLES)]
    Run {
        /// The autopilot link, e.g. `udpin:0.0.0.0:14540` (PX4 SITL) or
        /// `serial:/dev/ttyACM0:921600`.
        #[arg(long, value_name = "URL")]
        autopilot: Option<String>,
        /// A GCS link (repeatable); our health messages go to each.
        #[arg(long, value_name = "URL")]
        gcs: Vec<String>,
        /// What to send back to the autopilot once the filter is healthy
        /// (default from the config: none).
        #[arg(long, value_enum)]
        output: Option<OutputArg>,
        /// Record every inbound message and every estimate to this MCAP file.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Configuration file (TOML; every field optional, see
        /// onboard/mavins-onboard.example.toml).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Our MAVLink system id (default: the autopilot's).
        #[arg(long, value_name = "N")]
        sysid: Option<u8>,
        /// Our MAVLink component id (default 191, MAV_COMP_ID_ONBOARD_COMPUTER).
        #[arg(long, value_name = "N")]
        compid: Option<u8>,
        /// Stop after this many seconds (tests, benchmarks).
        #[arg(long, value_name = "S")]
        run_for: Option<f64>,
        /// MAVLink 2 signing key for the GCS links (64 hex digits or 32 raw
        /// bytes, e.g. from `openssl rand -hex 32`): sign what we send there,
        /// accept only frames signed with it.
        #[arg(long, value_name = "FILE")]
        signing_key: Option<PathBuf>,
        /// Testing maneuvers: `off`; `advise` (STATUSTEXT `INS: try …` and
        /// NAMED_VALUE_FLOAT `MNV_GAIN` when a maneuver would teach the
        /// weakly observable states; nothing is commanded); `fly` (also
        /// fly it with GUIDED / OFFBOARD setpoints — only with
        /// `[maneuvers.fly] enabled = true` in the config as well, and only
        /// inside the checks of docs/SAFETY.md). Default from the config:
        /// off (and `mode = "fly"` in the config alone never flies).
        #[arg(long, value_enum)]
        maneuvers: Option<mavins_onboard::advice::ManeuverMode>,
        /// Start from this calibration file (`calibrate-flight`'s output;
        /// overrides `[calibration] file`).
        #[arg(long, value_name = "FILE")]
        calibration: Option<PathBuf>,
    },
    /// Measure the live program over UDP loopback: starts `mavins-onboard
    /// run --output odometry` as a child, feeds it HIGHRES_IMU (1 kHz) and
    /// GPS_RAW_INT (10 Hz) as a PX4 would, and prints JSON: IMU message in →
    /// ODOMETRY out latency (p50/p90/p99 against a bare UDP echo measured in
    /// the same run), the child's CPU (% of one core) and resident memory.
    /// Linux only (/proc). See docs/BENCHMARKS.md.
    ///
    /// Example: `mavins-onboard bench --seconds 20`
    Bench {
        /// Length of the measurement window (after the first estimate + 2 s), s.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// HIGHRES_IMU rate fed, Hz.
        #[arg(long, default_value_t = 1000.0)]
        imu_hz: f64,
        /// GPS_RAW_INT rate fed, Hz.
        #[arg(long, default_value_t = 10.0)]
        gps_hz: f64,
        /// ODOMETRY rate asked of the program (output.rate_hz), Hz.
        #[arg(long, default_value_t = 50.0)]
        output_hz: f64,
        /// The program's receive pacing, link.rx_batch_ms (0 = wake for every
        /// message), ms.
        #[arg(long, default_value_t = mavins_onboard::config::LinkConfig::default().rx_batch_ms)]
        rx_batch_ms: f64,
        /// The program's virtual outages (`[outage_calibration]`): on as
        /// by default, or off to measure what they cost.
        #[arg(long, value_enum, default_value_t = Toggle::On)]
        outage_calibration: Toggle,
    },
    /// Rerun the estimator on a recording made with `run --record` and check
    /// that it reproduces the recorded estimates bit for bit. Reads files cut
    /// short by a crash up to their last flush.
    ///
    /// Example: `mavins-onboard replay flight.mcap`
    Replay {
        /// The MCAP file.
        file: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the testing-manoeuvre planner offline on a recording: the
    /// estimator is rerun over its frames (as `replay` does) and every
    /// interval the planner says what it would have advised there (weak
    /// states, chosen manoeuvre, why). JSON with --json, else one line per
    /// decision. Nothing is sent anywhere.
    ///
    /// Example: `mavins-onboard plan flight.mcap --interval 10 --json`
    Plan {
        /// The MCAP file (`mavins-onboard run --record`).
        file: PathBuf,
        /// Seconds between decisions (default: the recording's
        /// `[maneuvers] interval_s`).
        #[arg(long, value_name = "S")]
        interval: Option<f64>,
        /// The vehicle kind for the catalogue: multirotor, fixedwing or
        /// rover (default: from the recorded HEARTBEAT).
        #[arg(long, value_parser = ["multirotor", "fixedwing", "rover"])]
        vehicle: Option<String>,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// In-field IMU calibration from a calibration flight (docs/CALIBRATION.md):
    /// `--print-sequence` prints the documented flight as scenario segments;
    /// with a recording, reruns the estimator over it and writes what the
    /// flight taught (biases, scale factors, misalignments with 1σ, GPS
    /// latencies) as a versioned TOML calibration file that `run` loads.
    ///
    /// Examples: `mavins-onboard calibrate-flight --print-sequence --vehicle fixedwing`;
    /// `mavins-onboard calibrate-flight flight.mcap --out cal.toml --documented-sequence`
    CalibrateFlight {
        /// The recording of the flight (`mavins-onboard run --record`).
        file: Option<PathBuf>,
        /// Where to write the calibration file (default: FILE with `.cal.toml`).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Print the documented calibration flight and exit.
        #[arg(long)]
        print_sequence: bool,
        /// Vehicle kind for --print-sequence: multirotor, fixedwing or rover.
        #[arg(long, value_parser = ["multirotor", "fixedwing", "rover"], default_value = "multirotor")]
        vehicle: String,
        /// The recording is of the documented sequence (its version goes
        /// into the file; otherwise 0: some other flight).
        #[arg(long)]
        documented_sequence: bool,
        /// With --documented-sequence: the version of the sequence the
        /// recording flew, when an earlier program flew it (default: this
        /// program's, the one --print-sequence prints).
        #[arg(long, value_name = "N", requires = "documented_sequence")]
        sequence_version: Option<u32>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the estimator over a recorded dataset with its outage protocol
    /// (today: `drive_0708`, see its FORMAT.md) and report the errors
    /// against RTK truth for the nonlinear filter and the baseline.
    ///
    /// Each outage window reports its horizontal error, the filter's own 1σ
    /// there and the 1σ calibrated by virtual outages (computed in an
    /// extra, untimed pass; docs/ESTIMATOR.md), so that you can see whether
    /// the filter told the truth.
    ///
    /// Example: `mavins-onboard replay-dataset ../shared/data/drive_0708 --json`
    ReplayDataset {
        /// The dataset folder.
        dir: PathBuf,
        /// Print the figures as JSON on stdout (the summary goes to stderr).
        #[arg(long)]
        json: bool,
        /// Which filter(s) to run.
        #[arg(long, value_enum, default_value_t = Which::Both)]
        filter: Which,
        /// Estimator configuration (TOML); every field optional, defaults
        /// documented in the estimator's config. The baseline takes the same
        /// noise, initial and GPS settings with its own 15-state linear filter.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write each filter's navigation solution into this folder: with
        /// GNSS as `nonlinear.f64` / `baseline.f64`, the runs with outages
        /// as `nonlinear_outages_60s.f64` (and 15 s, 30 s); per IMU sample 14
        /// little-endian f64 (t s, lat °, lon °, h m, v N E D m/s, quaternion
        /// w x y z body→NED, the filter's position 1σ N E D m); numpy:
        /// `np.fromfile(f, "<f8").reshape(-1, 14)`.
        /// The solutions are written inside the timing either way (to a
        /// sink without this option).
        #[arg(long)]
        nav_out: Option<PathBuf>,
        /// Virtual outages for the calibrated σ: the length of each, s
        /// (`[outage_calibration] horizon_s`; 0 skips the pass).
        #[arg(long, default_value_t = OutageCalibrationConfig::default().horizon_s)]
        virtual_horizon_s: f64,
        /// Virtual outages: the interval between them, s (`every_s`).
        #[arg(long, default_value_t = OutageCalibrationConfig::default().every_s)]
        virtual_every_s: f64,
        /// Virtual outages: how many recent ones the factor is computed
        /// over (`memory`).
        #[arg(long, default_value_t = OutageCalibrationConfig::default().memory)]
        virtual_memory: usize,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Toggle {
    On,
    Off,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum OutputArg {
    None,
    Odometry,
    Vision,
    GpsInput,
}

impl From<OutputArg> for OutputMode {
    fn from(o: OutputArg) -> Self {
        match o {
            OutputArg::None => OutputMode::None,
            OutputArg::Odometry => OutputMode::Odometry,
            OutputArg::Vision => OutputMode::Vision,
            OutputArg::GpsInput => OutputMode::GpsInput,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Which {
    Both,
    Nonlinear,
    Baseline,
}

fn load_config(path: &Option<PathBuf>) -> Result<EstimatorConfig> {
    let Some(p) = path else {
        return Ok(EstimatorConfig::default());
    };
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("cannot read config {}", p.display()))?;
    let c: EstimatorConfig =
        toml::from_str(&text).with_context(|| format!("bad estimator config {}", p.display()))?;
    c.validate()
        .with_context(|| format!("bad estimator config {}", p.display()))?;
    Ok(c)
}

fn summary(name: &str, r: &FilterReport) {
    eprintln!(
        "{name} ({} states): RMS horizontal with GNSS {:.3} m, {:.0}× real time",
        r.states, r.rms_horiz_m, r.realtime_factor
    );
    eprintln!(
        "  innovation matching active {:.1} % of the run with GNSS (largest {:.3} m/s²/√Hz)",
        100.0 * r.innovation_matching_active_fraction,
        r.innovation_matching_max_mps2_rthz
    );
    for w in &r.windows {
        eprintln!(
            "  outage {:>3.0} s from {:.0}: horizontal error at end {:8.2} m (filter's 1σ {:7.2} m, error/σ {:.2})",
            w.len_s,
            w.start_sow,
            w.horiz_err_m,
            w.horiz_sigma_m,
            w.horiz_err_m / w.horiz_sigma_m
        );
        if let (Some(sc), Some(k)) = (w.horiz_sigma_calibrated_m, w.calibration_factor) {
            eprintln!(
                "{:>40} calibrated by virtual outages (κ {k:.1}): 1σ {sc:7.2} m, error/σ {:.2}",
                "",
                w.horiz_err_m / sc
            );
        }
    }
}

fn replay_command(file: PathBuf, quiet: bool) -> Result<()> {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(0)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} messages {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let summary = mavins_onboard::replay::replay(&file, |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .with_context(|| format!("cannot replay {}", file.display()))?;
    bar.finish_and_clear();
    print!("{summary}");
    if !summary.bit_exact() {
        bail!("the replay did not reproduce the recorded estimates");
    }
    Ok(())
}

fn vehicle_kind(name: &str) -> mavins_core::maneuver::VehicleKind {
    use mavins_core::maneuver::VehicleKind;
    match name {
        "fixedwing" => VehicleKind::Fixedwing,
        "rover" => VehicleKind::Rover,
        _ => VehicleKind::Multirotor,
    }
}

fn calibrate_command(
    file: Option<PathBuf>,
    out: Option<PathBuf>,
    print_sequence: bool,
    vehicle: &str,
    documented_sequence: Option<u32>,
    quiet: bool,
) -> Result<()> {
    use mavins_onboard::calibrate_flight::{calibrate, sequence_toml};
    if print_sequence {
        print!("{}", sequence_toml(vehicle_kind(vehicle)));
        return Ok(());
    }
    let Some(file) = file else {
        bail!("give the recording of the calibration flight (calibrate-flight FILE.mcap), or --print-sequence");
    };
    let out = out.unwrap_or_else(|| file.with_extension("cal.toml"));
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(0)
    };
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let current = mavins_core::maneuver::CALIBRATION_SEQUENCE_VERSION;
    let version = match documented_sequence {
        Some(v) if (1..=current).contains(&v) => v,
        Some(v) => bail!(
            "--sequence-version {v}: the documented sequence has versions 1 to {current} (docs/CALIBRATION.md)"
        ),
        None => 0,
    };
    let cal = calibrate(&file, version, now, |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .with_context(|| format!("cannot calibrate from {}", file.display()))?;
    bar.finish_and_clear();
    cal.save(&out)?;
    let g = &cal.gyro;
    let a = &cal.accel;
    println!(
        "wrote {} ({:.0} s navigated, {} vehicle)",
        out.display(),
        cal.navigated_s,
        cal.vehicle
    );
    println!(
        "  gyro  bias {:.2e} {:.2e} {:.2e} rad/s, scale {:+.3} {:+.3} {:+.3} %",
        g.bias[0],
        g.bias[1],
        g.bias[2],
        g.scale_factor[0] * 100.0,
        g.scale_factor[1] * 100.0,
        g.scale_factor[2] * 100.0
    );
    println!(
        "  accel bias {:+.3} {:+.3} {:+.3} m/s², scale {:+.3} {:+.3} {:+.3} %",
        a.bias[0],
        a.bias[1],
        a.bias[2],
        a.scale_factor[0] * 100.0,
        a.scale_factor[1] * 100.0,
        a.scale_factor[2] * 100.0
    );
    println!(
        "  GPS latency position {:.1} ± {:.1} ms, velocity {:.1} ± {:.1} ms",
        cal.gps_pos_latency_s[0] * 1e3,
        cal.gps_pos_latency_s[1] * 1e3,
        cal.gps_vel_latency_s[0] * 1e3,
        cal.gps_vel_latency_s[1] * 1e3
    );
    println!("  learnt ({}): {}", cal.learnt.len(), cal.learnt.join(", "));
    println!(
        "  not learnt ({}, kept near their prior): {}",
        cal.not_learnt.len(),
        cal.not_learnt.join(", ")
    );
    Ok(())
}

fn plan_command(
    file: PathBuf,
    interval: Option<f64>,
    vehicle: Option<String>,
    json: bool,
    quiet: bool,
) -> Result<()> {
    use mavins_core::maneuver::VehicleKind;
    if let Some(i) = interval {
        if !(i.is_finite() && i > 0.0) {
            bail!("--interval {i}: give a positive number of seconds");
        }
    }
    let vehicle = match vehicle.as_deref() {
        None => None,
        Some("fixedwing") => Some(VehicleKind::Fixedwing),
        Some("rover") => Some(VehicleKind::Rover),
        Some(_) => Some(VehicleKind::Multirotor),
    };
    let bar = if quiet || json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(0)
    };
    let report = mavins_onboard::plan::plan(&file, interval, vehicle, |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .with_context(|| format!("cannot plan on {}", file.display()))?;
    bar.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}: {:.1} s recorded, {:.1} s navigating, {} catalogue; {} decisions",
            report.file,
            report.span_s,
            report.navigating_s,
            report.vehicle,
            report.decisions.len()
        );
        for d in &report.decisions {
            println!("  {:7.1} s  {}  — {}", d.t_s, d.text, d.explanation);
        }
        println!(
            "  weak at the end: {}",
            report.weak_states_at_end.join(", ")
        );
    }
    eprintln!(
        "{} decisions over {:.1} s of navigation",
        report.decisions.len(),
        report.navigating_s
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_command(
    autopilot: Option<String>,
    gcs: Vec<String>,
    output: Option<OutputArg>,
    record: Option<PathBuf>,
    config: Option<PathBuf>,
    sysid: Option<u8>,
    compid: Option<u8>,
    run_for: Option<f64>,
    signing_key: Option<PathBuf>,
    maneuvers: Option<mavins_onboard::advice::ManeuverMode>,
    calibration: Option<PathBuf>,
) -> Result<()> {
    let mut cfg = match &config {
        Some(p) => OnboardConfig::load(p)?,
        None => OnboardConfig::default(),
    };
    if autopilot.is_some() {
        cfg.link.autopilot = autopilot;
    }
    if !gcs.is_empty() {
        cfg.link.gcs = gcs;
    }
    if let Some(o) = output {
        cfg.output.mode = o.into();
    }
    if record.is_some() {
        cfg.record.path = record;
    }
    if let Some(s) = sysid {
        cfg.link.sysid = s;
    }
    if let Some(c) = compid {
        cfg.link.compid = c;
    }
    if signing_key.is_some() {
        cfg.link.signing_key_file = signing_key;
    }
    if let Some(m) = maneuvers {
        cfg.maneuvers.mode = m;
    }
    if let Some(c) = calibration {
        cfg.calibration.file = Some(c);
        cfg.calibration.resolve(Path::new("."))?;
    }
    cfg.validate()?;
    let run_for = match run_for {
        Some(s) if s.is_finite() && s > 0.0 && s <= MAX_RUN_FOR_S => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--run-for {s}: give a positive number of seconds, at most {MAX_RUN_FOR_S:e} (omit it to run until stopped)"),
        None => None,
    };
    // One thread: the link tasks and the estimator task hand every message
    // over through channels, and on one thread that costs no cross-thread
    // wake-up (futex) per message (measured: docs/BENCHMARKS.md).
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let fly_on_command_line = maneuvers == Some(mavins_onboard::advice::ManeuverMode::Fly);
    let summary = rt.block_on(run(
        cfg,
        RunOptions {
            run_for,
            fly_on_command_line,
        },
    ))?;
    eprint!("{summary}");
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            autopilot,
            gcs,
            output,
            record,
            config,
            sysid,
            compid,
            run_for,
            signing_key,
            maneuvers,
            calibration,
        } => run_command(
            autopilot,
            gcs,
            output,
            record,
            config,
            sysid,
            compid,
            run_for,
            signing_key,
            maneuvers,
            calibration,
        )?,
        Command::Replay { file, quiet } => replay_command(file, quiet)?,
        Command::CalibrateFlight {
            file,
            out,
            print_sequence,
            vehicle,
            documented_sequence,
            sequence_version,
            quiet,
        } => calibrate_command(
            file,
            out,
            print_sequence,
            &vehicle,
            documented_sequence.then(|| {
                sequence_version.unwrap_or(mavins_core::maneuver::CALIBRATION_SEQUENCE_VERSION)
            }),
            quiet,
        )?,
        Command::Plan {
            file,
            interval,
            vehicle,
            json,
            quiet,
        } => plan_command(file, interval, vehicle, json, quiet)?,
        Command::Bench {
            seconds,
            imu_hz,
            gps_hz,
            output_hz,
            rx_batch_ms,
            outage_calibration,
        } => {
            for (name, v) in [
                ("--seconds", seconds),
                ("--imu-hz", imu_hz),
                ("--gps-hz", gps_hz),
                ("--output-hz", output_hz),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    bail!("{name} {v}: give a positive number");
                }
            }
            if !(rx_batch_ms.is_finite() && (0.0..=1000.0).contains(&rx_batch_ms)) {
                bail!("--rx-batch-ms {rx_batch_ms}: give 0 (off) to 1000 ms");
            }
            let opts = mavins_onboard::bench::BenchOptions {
                program: std::env::current_exe().context("cannot find this program's path")?,
                imu_hz,
                gps_hz,
                output_hz,
                seconds,
                rx_batch_ms,
                outage_calibration: outage_calibration == Toggle::On,
                ..Default::default()
            };
            eprintln!(
                "bench: measuring for about {:.0} s after alignment …",
                seconds
            );
            let report = mavins_onboard::bench::run_bench(&opts)?;
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        Command::ReplayDataset {
            dir,
            json,
            filter,
            config,
            nav_out,
            virtual_horizon_s,
            virtual_every_s,
            virtual_memory,
        } => {
            let virtual_outages = OutageCalibrationConfig {
                horizon_s: virtual_horizon_s,
                every_s: virtual_every_s,
                memory: virtual_memory,
                min_completed: OutageCalibrationConfig::default()
                    .min_completed
                    .min(virtual_memory),
                ..Default::default()
            };
            virtual_outages
                .validate()
                .map_err(|e| anyhow::anyhow!("--virtual-*: {e}"))?;
            let virtual_outages = (virtual_horizon_s > 0.0).then_some(virtual_outages);
            if let Some(d) = &nav_out {
                std::fs::create_dir_all(d)
                    .with_context(|| format!("cannot create the folder {}", d.display()))?;
            }
            if !dir.is_dir() {
                bail!(
                    "{} is not a folder: pass the dataset folder, e.g. ../shared/data/drive_0708",
                    dir.display()
                );
            }
            let nonlinear_cfg = load_config(&config)?;
            eprintln!("loading {} …", dir.display());
            let data = Drive0708::load(&dir)
                .with_context(|| format!("cannot load the dataset in {}", dir.display()))?;
            let proto = OutageProtocol::drive_0708();
            let settings = ReplaySettings::default();
            let mut out = serde_json::Map::new();
            let mut runs: Vec<(&str, EstimatorConfig)> = Vec::new();
            if filter != Which::Baseline {
                runs.push(("nonlinear", nonlinear_cfg));
            }
            if filter != Which::Nonlinear {
                // Same noise, initial and GPS settings: only the filter differs.
                runs.push(("baseline", nonlinear_cfg.as_baseline()));
            }
            for (name, cfg) in runs {
                let nav_file = nav_out.as_ref().map(|d| d.join(format!("{name}.f64")));
                let r = run_protocol(
                    &data,
                    &proto,
                    cfg,
                    &settings,
                    nav_file.as_deref(),
                    virtual_outages,
                    |stage| eprintln!("{name}: {stage} …"),
                )
                .map_err(anyhow::Error::msg)?;
                summary(name, &r);
                out.insert(name.to_string(), serde_json::to_value(&r)?);
            }
            out.insert(
                "kf_gins_reference".into(),
                serde_json::json!({
                    "source": "FORMAT.md of drive_0708 (KF-GINS, 21-state EKF, measured side by side)",
                    "windows_15_30_60_s": [[6.2, 18.3, 130.8], [7.5, 74.6, 628.6], [21.1, 84.3, 335.3]],
                    "rms_horiz_m": 0.093
                }),
            );
            if json {
                println!("{}", serde_json::to_string_pretty(&out)?);
            }
        }
    }
    Ok(())
}
