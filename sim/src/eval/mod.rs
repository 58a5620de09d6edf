//! Evaluation of the estimator against the simulator's truth, in process (no
//! sockets): `mavins-sim eval SUITE`. Every suite runs the nonlinear filter
//! and the linear baseline on the same seeded runs.

pub mod demo;
pub mod imu_input;
pub mod maneuvers;
pub mod planned;
pub mod run;
pub mod stats;
pub mod suites;

pub use suites::{SuiteOptions, SuiteReport};

/// The suites, by name.
pub const SUITES: [&str; 8] = [
    "heading",
    "consistency",
    "latency",
    "astatism",
    "outage",
    "demo",
    "maneuvers",
    "imu-input",
];

/// Default number of runs of each suite (the figures).
pub fn default_runs(suite: &str) -> usize {
    match suite {
        "heading" => 100,
        "consistency" | "outage" | "maneuvers" => 50,
        _ => 10,
    }
}

/// Runs one suite by name.
pub fn run_suite(
    name: &str,
    opts: SuiteOptions,
    progress: impl FnMut(usize),
) -> Result<SuiteReport, String> {
    match name {
        "heading" => suites::heading(opts, progress),
        "consistency" => suites::consistency(opts, progress),
        "latency" => suites::latency(opts, progress),
        "astatism" => suites::astatism(opts, progress),
        "outage" => suites::outage(opts, progress),
        "demo" => demo::demo(opts, progress),
        "maneuvers" => maneuvers::maneuvers(opts, progress),
        "imu-input" => imu_input::imu_input(opts, progress),
        other => Err(format!(
            "unknown suite '{other}': use one of {}",
            SUITES.join(", ")
        )),
    }
}
