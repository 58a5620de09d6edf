//! `mavins-sim`: the software-in-the-loop simulator.
//!
//! Commands: `run` (emulate PX4 or ArduPilot over a MAVLink link, record,
//! score), `score` (an estimate log against a recorded truth), `bench`
//! (lockstep speed), `scenarios` (list the built-ins) and `exactness` (a
//! perfect IMU through `mavins-core`'s mechanisation against the truth).
//! Everything lives in the `mavins_sim` library; this is the CLI glue.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use mavins_core::attitude::{attitude_error_angle, quat_from_euler};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::kinematics::analytic::{Coning, CoordinatedCircle, Stationary};
use mavins_core::kinematics::{TangentTrajectory, TruthModel};
use mavins_core::strapdown::{MechanisationConfig, NavState, Strapdown};
use mavins_link::LinkUrl;
use mavins_sim::autopilot::{AutopilotConfig, Flavour};
use mavins_sim::record::RecordOptions;
use mavins_sim::runner::{self, RunConfig, RunHooks, TimeMode};
use mavins_sim::{Scenario, Simulation, BUILTIN_NAMES};

/// Software-in-the-loop simulator for mavins: analytic truth, MEMS sensor
/// errors, and a MAVLink autopilot (PX4 or ArduPilot) streaming them.
#[derive(Debug, Parser)]
#[command(
    name = "mavins-sim",
    version,
    about,
    long_about,
    after_help = "Examples:
  mavins-sim scenarios
  mavins-sim run --scenario survey --flavour px4 --link udpout:127.0.0.1:14540
  mavins-sim run --scenario fixedwing --flavour ardupilot --link tcpin:0.0.0.0:5760 --lockstep --speed 10
  mavins-sim run --scenario survey --flavour px4 --lockstep --duration-s 60 --record run.mcap --csv run/
  mavins-sim score --truth run.mcap --estimates estimates.csv
  mavins-sim bench"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the built-in scenarios.
    Scenarios,
    /// Evaluate the estimator against the truth in seeded simulations, for
    /// the nonlinear filter and the linear baseline side by side
    /// (JSON on stdout, summary on stderr).
    ///
    /// Suites: heading, consistency, latency, astatism, outage, demo (the
    /// end-to-end demo through the emulated autopilots' MAVLink, in process),
    /// maneuvers (testing maneuvers against straight flight for the
    /// misalignments and scale factors), imu-input (the IMU as autopilots
    /// deliver it: 50 Hz, drops, stamp jitter, ArduPilot's filter, gaps,
    /// and a 25 Hz stream that must be flagged).
    /// Example: `mavins-sim eval outage --runs 50 --seed 1 --json`
    Eval {
        /// The suite.
        suite: String,
        /// Number of seeded runs (default: the suite's figure — 100 for
        /// heading, 50 for consistency, outage and maneuvers, 10 otherwise).
        #[arg(long)]
        runs: Option<usize>,
        /// First seed (run i uses seed + i).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print the report as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Estimator configuration (TOML) for the nonlinear filter; the
        /// baseline takes the same noise and settings with its own filter.
        #[arg(long)]
        config: Option<std::path::PathBuf>,
    },
    /// Fly a scenario and stream it over MAVLink as PX4 or ArduPilot would;
    /// score the estimates that come back (ODOMETRY, VISION_POSITION_ESTIMATE,
    /// GPS_INPUT). The score is printed as JSON on stdout at the end.
    #[command(after_help = "Examples:
  mavins-sim run --scenario survey --flavour px4 --link udpout:127.0.0.1:14540
  mavins-sim run --scenario survey --flavour ardupilot --link udpin:0.0.0.0:14550
  mavins-sim run --scenario my.toml --flavour px4 --link tcpin:0.0.0.0:5760 --lockstep
  mavins-sim run --scenario rover --flavour ardupilot --lockstep --record rover.mcap --csv rover/

Links (MAVProxy's form): udpout:HOST:PORT sends to a listener; udpin:HOST:PORT
waits for the first datagram and answers its sender; tcpin:HOST:PORT waits for
one client; tcpout:HOST:PORT connects to a server.")]
    Run(RunArgs),
    /// Score an estimate log (MCAP or CSV) against the truth recorded by
    /// `run --record`; JSON on stdout.
    #[command(after_help = "Examples:
  mavins-sim score --truth run.mcap --estimates run.mcap
  mavins-sim score --truth run.mcap --estimates estimates.csv

CSV estimates: a header line with t_us and lat_deg,lon_deg,h_m or
north_m,east_m,down_m and/or qw,qx,qy,qz or roll_deg,pitch_deg,yaw_deg.")]
    Score {
        /// The truth: an MCAP written by `mavins-sim run --record`.
        #[arg(long)]
        truth: PathBuf,
        /// The estimates: .mcap (foxglove.LocationFix / PoseInFrame on
        /// /estimate*) or .csv.
        #[arg(long)]
        estimates: PathBuf,
    },
    /// Measure lockstep speed: the scenario with the PX4 flavour streaming
    /// to a UDP socket nobody reads, against the simulation alone (JSON).
    #[command(after_help = "Example (optimised build):
  cargo run --release -p mavins-sim -- bench --scenario survey")]
    Bench {
        /// Scenario (built-in name or .toml path).
        #[arg(long, default_value = "survey")]
        scenario: String,
        /// Random seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Simulated time, s (default: the whole scenario).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Integrate a perfect IMU along an analytic trajectory and report the
    /// mechanisation's error against the truth (JSON on stdout).
    ///
    /// Example: `mavins-sim exactness --trajectory circle --rate-hz 100 --duration-s 60`
    Exactness {
        /// Which analytic trajectory to fly.
        #[arg(long, value_enum, default_value_t = Trajectory::Circle)]
        trajectory: Trajectory,
        /// IMU rate, Hz (1–10000).
        #[arg(long, default_value_t = 100)]
        rate_hz: u64,
        /// Length of the run, s.
        #[arg(long, default_value_t = 60)]
        duration_s: u64,
        /// Fly this scenario's truth trajectory (a built-in name or a .toml
        /// path) instead of `--trajectory`.
        #[arg(long)]
        scenario: Option<String>,
    },
}

/// Arguments of `run`.
#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Scenario: a built-in name (see `mavins-sim scenarios`) or a .toml path.
    #[arg(long)]
    scenario: String,
    /// Which autopilot to emulate: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    flavour: Flavour,
    /// MAVLink link, e.g. udpout:127.0.0.1:14540 or tcpin:0.0.0.0:5760.
    /// Without it nothing is sent (records only).
    #[arg(long)]
    link: Option<LinkUrl>,
    /// Random seed (default: the scenario's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Override the scenario's IMU rate, Hz (100–1000), e.g. 250 for PX4
    /// SITL's 4 ms IMU grid.
    #[arg(long)]
    imu_rate_hz: Option<u32>,
    /// Lockstep: as fast as the link can be written (flat out with no
    /// consumer), deterministic for a seed. Default: real time.
    #[arg(long)]
    lockstep: bool,
    /// Multiple of real time: the pace in real-time mode, a cap in lockstep.
    #[arg(long)]
    speed: Option<f64>,
    /// Stop after this much simulated time, s (default: the whole scenario).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Record truth and sensors to this MCAP file (Foxglove schemas).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write truth.csv, imu.csv and gps.csv into this directory.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Truth rate in the records, Hz.
    #[arg(long, default_value_t = 50.0)]
    truth_rate_hz: f64,
    /// Also write the score JSON to this file.
    #[arg(long)]
    score_json: Option<PathBuf>,
    /// PX4 only: subtract EKF2's bias estimates from HIGHRES_IMU as PX4
    /// does, EKF2 learning the true biases from zero at boot with this time
    /// constant, s (default: not subtracted).
    #[arg(long, value_name = "S")]
    px4_ekf2_bias_tau_s: Option<f64>,
    /// PX4 only: SCALED_IMU from a second IMU (its own offset and noise),
    /// as when EKF2's primary IMU is not instance 0.
    #[arg(long)]
    px4_scaled_imu_second_imu: bool,
    /// Fault injection: in GUIDED / OFFBOARD the autopilot accepts
    /// setpoints but does not fly them (an autopilot with a guided-mode
    /// option off): the vehicle holds where it was engaged.
    #[arg(long)]
    ignore_guided_targets: bool,
    /// A fixed-wing without an airspeed sensor: SYS_STATUS reports none
    /// (ArduPlane then flies on the AHRS's airspeed estimate).
    #[arg(long)]
    no_airspeed_sensor: bool,
    /// The firmware version AUTOPILOT_VERSION reports, MAJOR.MINOR.PATCH
    /// (default: PX4 1.15.4, ArduPilot 4.5.7).
    #[arg(long, value_name = "VERSION")]
    firmware: Option<mavins_link::firmware::FirmwareVersion>,
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// Raises the stop flag on Ctrl-C or SIGTERM.
fn stop_on_signals() -> tokio::sync::watch::Receiver<bool> {
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{signal, SignalKind};
            match signal(SignalKind::terminate()) {
                Ok(mut term) => {
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = term.recv() => {}
                    }
                }
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
        }
        tracing::warn!("stopping: signal received");
        let _ = tx.send(true);
    });
    rx
}

fn run_command(a: RunArgs) -> Result<()> {
    let mut scenario = Scenario::load(&a.scenario)?;
    if let Some(hz) = a.imu_rate_hz {
        if !(100..=1000).contains(&hz) {
            bail!("--imu-rate-hz {hz} is out of range: use 100 to 1000 Hz");
        }
        scenario.imu.rate_hz = hz;
    }
    if let Some(d) = a.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration-s {d} must be a positive number of seconds");
        }
    }
    if !(a.truth_rate_hz.is_finite() && (0.1..=1000.0).contains(&a.truth_rate_hz)) {
        bail!(
            "--truth-rate-hz {} is out of range: use 0.1 to 1000",
            a.truth_rate_hz
        );
    }
    let seed = a.seed.unwrap_or(scenario.seed);
    if let Some(tau) = a.px4_ekf2_bias_tau_s {
        anyhow::ensure!(
            tau.is_finite() && tau > 0.0,
            "--px4-ekf2-bias-tau-s {tau} is not a time constant: give seconds above 0"
        );
    }
    let mut autopilot = AutopilotConfig::new(a.flavour);
    autopilot.ignore_guided_targets = a.ignore_guided_targets;
    autopilot.airspeed_sensor = !a.no_airspeed_sensor;
    autopilot.ekf2_bias_tau_s = a.px4_ekf2_bias_tau_s;
    autopilot.px4_scaled_imu_second_imu = a
        .px4_scaled_imu_second_imu
        .then(|| mavins_sim::autopilot::SecondImu::consumer(seed));
    if let Some(v) = a.firmware {
        autopilot.firmware = v;
    }
    let time = if a.lockstep {
        TimeMode::Lockstep { speed: a.speed }
    } else {
        TimeMode::RealTime {
            speed: a.speed.unwrap_or(1.0),
        }
    };
    let cfg = RunConfig {
        scenario,
        seed,
        autopilot,
        link: a.link.clone(),
        time,
        duration_s: a.duration_s,
        records: RecordOptions {
            mcap: a.record.clone(),
            csv_dir: a.csv.clone(),
            truth_rate_hz: a.truth_rate_hz,
            ..RecordOptions::default()
        },
    };
    let rt = runtime()?;
    let report = rt.block_on(async move {
        let hooks = RunHooks {
            bound: None,
            stop: Some(stop_on_signals()),
        };
        runner::run(cfg, hooks).await
    });
    let report = match report {
        Ok(r) => r,
        Err(e) => bail!("{e}"),
    };
    eprintln!(
        "{:.1} s simulated in {:.2} s ({:.0}x real time), {} messages sent{}; {}",
        report.sim_time_s,
        report.wall_time_s,
        report.sim_time_s / report.wall_time_s.max(1e-9),
        report.sent.values().sum::<u64>(),
        if report.stopped { ", stopped" } else { "" },
        report.score.one_line()
    );
    if !report.guidance.is_empty() {
        eprintln!("{}", report.guidance.one_line());
    }
    let json = report.score.to_json();
    if let Some(path) = &a.score_json {
        std::fs::write(path, &json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    println!("{json}");
    Ok(())
}

fn bench_command(scenario: &str, seed: u64, duration_s: Option<f64>) -> Result<()> {
    let scenario = Scenario::load(scenario)?;
    // Baseline: the simulation's events alone.
    let mut sim = Simulation::new(&scenario, seed)?;
    let end_us = duration_s.map_or(sim.duration_us(), |d| {
        ((d * 1e6) as u64).min(sim.duration_us())
    });
    let t0 = Instant::now();
    let mut events = 0u64;
    while let Some(ev) = sim.next_event() {
        if ev.t_us() > end_us {
            break;
        }
        events += 1;
    }
    let base_wall = t0.elapsed().as_secs_f64();
    let sim_s = end_us as f64 * 1e-6;
    // Lockstep PX4 over UDP to a socket that never reads (no consumer).
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").context("cannot bind a UDP sink")?;
    let port = sink.local_addr()?.port();
    let rt = runtime()?;
    let mut runs = Vec::new();
    for (name, record) in [("lockstep_px4_udp", false), ("lockstep_px4_udp_mcap", true)] {
        let mcap = record.then(|| {
            std::env::temp_dir().join(format!("mavins-bench-{}.mcap", std::process::id()))
        });
        let cfg = RunConfig {
            scenario: scenario.clone(),
            seed,
            autopilot: AutopilotConfig::new(Flavour::Px4),
            link: Some(format!("udpout:127.0.0.1:{port}").parse()?),
            time: TimeMode::Lockstep { speed: None },
            duration_s: Some(sim_s),
            records: RecordOptions {
                mcap: mcap.clone(),
                ..RecordOptions::default()
            },
        };
        let report = match rt.block_on(runner::run(cfg, RunHooks::default())) {
            Ok(r) => r,
            Err(e) => bail!("{e}"),
        };
        if let Some(p) = mcap {
            let _ = std::fs::remove_file(p);
        }
        runs.push(format!(
            "\"{name}\":{{\"wall_s\":{:.4},\"x_real_time\":{:.1},\"messages\":{}}}",
            report.wall_time_s,
            report.sim_time_s / report.wall_time_s.max(1e-9),
            report.sent.values().sum::<u64>()
        ));
    }
    drop(sink);
    println!(
        "{{\"scenario\":\"{}\",\"imu_rate_hz\":{},\"sim_s\":{sim_s:.1},\"events\":{events},\"simulation_only\":{{\"wall_s\":{base_wall:.4},\"x_real_time\":{:.1}}},{}}}",
        scenario.name,
        scenario.imu.rate_hz,
        sim_s / base_wall.max(1e-9),
        runs.join(",")
    );
    Ok(())
}

/// Built-in analytic trajectories.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum Trajectory {
    /// At rest for the whole run.
    Stationary,
    /// A 20 m/s coordinated circle of 200 m radius.
    Circle,
    /// 2° coning at 1 Hz.
    Coning,
}

fn run<T: TangentTrajectory>(
    truth: &TruthModel<T>,
    rate_hz: u64,
    duration_s: u64,
) -> (f64, f64, f64) {
    let dt_us = 1_000_000 / rate_hz;
    let t0 = truth.at(0.0);
    let mut ins = Strapdown::new(
        MechanisationConfig::default(),
        NavState {
            t_us: 0,
            position: t0.position,
            vel_ned_mps: t0.vel_ned_mps,
            q_nb: t0.q_nb,
        },
    );
    let frame = LocalNed::new(t0.position);
    let steps = duration_s * rate_hz;
    for i in 0..steps {
        ins.update(&truth.increment(i * dt_us, (i + 1) * dt_us));
    }
    let s = ins.state();
    let tr = truth.at(s.t_us as f64 * 1e-6);
    let d = frame.geodetic_to_ned(&s.position) - frame.geodetic_to_ned(&tr.position);
    (
        d.xy().norm(),
        d.z.abs(),
        attitude_error_angle(&tr.q_nb, &s.q_nb),
    )
}

/// Prints the error chain (without a backtrace) and exits 1.
fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn real_main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Eval {
            suite,
            runs,
            seed,
            json,
            config,
        } => {
            let config = match config {
                // The demo flies through the autopilots' (accelerometer-
                // calibrated) MAVLink IMU data: onboard's defaults.
                None if suite == "demo" => {
                    mavins_core::estimator::EstimatorConfig::for_autopilot_imu()
                }
                None => mavins_core::estimator::EstimatorConfig::default(),
                Some(p) => {
                    let text = std::fs::read_to_string(&p)
                        .map_err(|e| anyhow::anyhow!("cannot read config {}: {e}", p.display()))?;
                    let c: mavins_core::estimator::EstimatorConfig = toml::from_str(&text)
                        .map_err(|e| {
                            anyhow::anyhow!("bad estimator config {}: {e}", p.display())
                        })?;
                    c.validate().map_err(|e| {
                        anyhow::anyhow!("bad estimator config {}: {e}", p.display())
                    })?;
                    c
                }
            };
            if !mavins_sim::eval::SUITES.contains(&suite.as_str()) {
                bail!(
                    "unknown suite '{suite}': use one of {}",
                    mavins_sim::eval::SUITES.join(", ")
                );
            }
            let runs = runs.unwrap_or_else(|| mavins_sim::eval::default_runs(&suite));
            if runs == 0 {
                bail!("--runs must be at least 1");
            }
            let opts = mavins_sim::eval::SuiteOptions { runs, seed, config };
            let started = std::time::Instant::now();
            let report = mavins_sim::eval::run_suite(&suite, opts, |i| {
                if i % 10 == 0 {
                    eprintln!("{suite}: run {}/{runs} …", i + 1);
                }
            })
            .map_err(anyhow::Error::msg)?;
            let j = report.to_json();
            eprintln!(
                "{suite}: {} in {:.0} s\n  nonlinear: {}\n  baseline:  {}",
                if report.pass { "PASS" } else { "FAIL" },
                started.elapsed().as_secs_f64(),
                j["nonlinear"],
                j["baseline"]
            );
            if json {
                println!("{}", serde_json::to_string_pretty(&j)?);
            }
        }
        Command::Run(args) => run_command(args)?,
        Command::Score { truth, estimates } => {
            let s = mavins_sim::offline::score_files(&truth, &estimates)?;
            println!("{}", serde_json::to_string_pretty(&s)?);
        }
        Command::Bench {
            scenario,
            seed,
            duration_s,
        } => bench_command(&scenario, seed, duration_s)?,
        Command::Scenarios => {
            for name in BUILTIN_NAMES {
                let s = Scenario::builtin(name)?;
                let t = s.trajectory()?;
                println!(
                    "{name:<12} {:<10} {:>6.0} s  {}",
                    s.vehicle.name(),
                    s.run_duration_s(&t),
                    s.description
                );
            }
        }
        Command::Exactness {
            trajectory,
            rate_hz,
            duration_s,
            scenario,
        } => {
            if !(1..=10_000).contains(&rate_hz) {
                bail!("--rate-hz {rate_hz} is out of range: use 1 to 10000");
            }
            let origin = Geodetic::from_degrees(47.4, 8.5, 400.0);
            if let Some(name) = scenario {
                let s = Scenario::load(&name)?;
                let truth = TruthModel::new(s.trajectory()?, s.origin_geodetic(), true);
                let (h, v, att) = run(&truth, rate_hz, duration_s);
                eprintln!(
                    "scenario {name} for {duration_s} s at {rate_hz} Hz with a perfect IMU: \
                     horizontal {h:.3e} m, vertical {v:.3e} m, attitude {:.3e} deg",
                    att.to_degrees()
                );
                println!(
                    "{{\"scenario\":\"{name}\",\"rate_hz\":{rate_hz},\"duration_s\":{duration_s},\
                     \"horiz_err_m\":{h:e},\"vert_err_m\":{v:e},\"att_err_deg\":{:e}}}",
                    att.to_degrees()
                );
                return Ok(());
            }
            let (h, v, att) = match trajectory {
                Trajectory::Stationary => run(
                    &TruthModel::new(
                        Stationary {
                            q_lb: quat_from_euler(0.02, -0.01, 1.0),
                        },
                        origin,
                        true,
                    ),
                    rate_hz,
                    duration_s,
                ),
                Trajectory::Circle => {
                    let (speed, radius) = (20.0f64, 200.0f64);
                    let circle = CoordinatedCircle {
                        radius_m: radius,
                        speed_mps: speed,
                        height_m: 300.0,
                        bank_rad: (speed * speed / (radius * 9.81)).atan(),
                    };
                    run(&TruthModel::new(circle, origin, true), rate_hz, duration_s)
                }
                Trajectory::Coning => run(
                    &TruthModel::new(
                        Coning {
                            half_angle_rad: 2f64.to_radians(),
                            rate_radps: std::f64::consts::TAU,
                        },
                        origin,
                        true,
                    ),
                    rate_hz,
                    duration_s,
                ),
            };
            eprintln!(
                "{trajectory:?} for {duration_s} s at {rate_hz} Hz with a perfect IMU: \
                 horizontal {h:.3e} m, vertical {v:.3e} m, attitude {:.3e} deg",
                att.to_degrees()
            );
            println!(
                "{{\"trajectory\":\"{trajectory:?}\",\"rate_hz\":{rate_hz},\"duration_s\":{duration_s},\
                 \"horiz_err_m\":{h:e},\"vert_err_m\":{v:e},\"att_err_deg\":{:e}}}",
                att.to_degrees()
            );
        }
    }
    Ok(())
}
