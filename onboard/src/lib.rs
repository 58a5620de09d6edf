//! `mavins-onboard` library: the parts of the companion-computer program that
//! are not the command-line shell.
//!
//! Live program (`mavins-onboard run`), one job per module:
//!
//! * [`config`] — the TOML configuration (estimator nested as `[estimator]`).
//! * [`links`] — one tokio task per link, reconnect with backoff, the local clock.
//! * [`autopilot`] — autopilot detection from HEARTBEAT, stream plan, rate
//!   requests and delivered-rate supervision.
//! * [`rates`] — sliding-window rate meter.
//! * [`clock`] — autopilot time stamps → one monotonic time base (TIMESYNC,
//!   running minimum delay, reboots, jumps, duplicates, reordering).
//! * [`pipeline`] — the deterministic ingress path: detection → decode →
//!   clock → estimator (what `replay` reruns bit-exactly).
//! * [`outputs`] — the health gate and ODOMETRY / VISION_* / GPS_INPUT.
//! * [`telemetry`] — ESTIMATOR_STATUS, NAMED_VALUE_FLOAT, STATUSTEXT events.
//! * [`record`] — MCAP recording with Foxglove schemas.
//! * [`node`] — the estimator task that owns all of the above.
//! * [`run`] — wiring, signals, shutdown.
//! * [`replay`] — `mavins-onboard replay FILE.mcap`.
//!
//! Offline:
//!
//! * [`dataset`] — loader for the recorded drive `drive_0708` (real MEMS IMU +
//!   u-blox RTK), its GPST time base, frames and the outage protocol.
//! * [`replay_dataset`] — the outage protocol run on that drive, nonlinear
//!   filter and baseline side by side.

pub mod advice;
pub mod autopilot;
pub mod bench;
pub mod calibrate_flight;
pub mod calibration;
pub mod clock;
pub mod config;
pub mod dataset;
pub mod fly;
pub mod imu_filter;
pub mod links;
pub mod node;
pub mod outputs;
pub mod pacing;
pub mod pipeline;
pub mod plan;
pub mod rates;
pub mod record;
pub mod replay;
pub mod replay_dataset;
pub mod run;
pub mod telemetry;
