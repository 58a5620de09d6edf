//! The `latency` suite's run for one seed as CSV on stdout, for looking at
//! how the two GPS latency estimates move:
//!
//! ```sh
//! cargo run --release -p mavins-sim --example latency_trace -- 10 [SCENARIO] [CONFIG.toml] > lat.csv
//! ```
//!
//! SCENARIO: a built-in name, `fixedwing-latency-eights` (the suite's own,
//! default) or `fixedwing-maneuvers` (the scenario's testing maneuvers,
//! reported beside it); 200 s. Columns: time (s), position and velocity latency estimates (ms), their
//! errors against the simulated 120 / 200 ms (ms), horizontal acceleration
//! of the truth (m/s²), heading error (°), horizontal position error (m).

use mavins_core::estimator::EstimatorConfig;
use mavins_sim::eval::run::{run, ImuDelivery, RunSpec};
use mavins_sim::Scenario;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seed: u64 = args
        .first()
        .map_or(Ok(1), |s| s.parse())
        .map_err(|e| format!("seed: {e}"))?;
    let scenario = args
        .get(1)
        .map_or("fixedwing-latency-eights", String::as_str);
    let config = match args.get(2) {
        None => EstimatorConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{p}: {e}"))?;
            toml::from_str(&text).map_err(|e| format!("{p}: {e}"))?
        }
    };
    // As `mavins_sim::eval::suites::latency`.
    let mut sc = if scenario == "fixedwing-latency-eights" {
        mavins_sim::eval::suites::latency_fixedwing()?
    } else if scenario == "fixedwing-maneuvers" {
        mavins_sim::eval::suites::maneuvering_fixedwing()?
    } else {
        let mut sc = Scenario::builtin(scenario).map_err(|e| e.to_string())?;
        sc.gps.outages.clear();
        sc.gps.glitches.clear();
        sc.gps.fix_changes.clear();
        sc
    };
    sc.gps.latency_pos_s = 0.120;
    sc.gps.latency_vel_s = 0.200;
    let tr = run(&RunSpec {
        scenario: sc,
        seed,
        config,
        start: mavins_sim::eval::suites::start_from_truth(0.0, 3f64.to_radians()),
        ramp: None,
        duration_s: 200.0,
        trace_interval_s: 0.5,
        outage_calibration: None,
        imu_delivery: ImuDelivery::AS_SIMULATED,
    })?;
    let (tp, tv) = tr.true_latencies_s;
    println!("t_s,pos_lat_ms,vel_lat_ms,pos_err_ms,vel_err_ms,accel_h_mps2,heading_deg,horiz_m");
    for s in &tr.samples {
        let (p, v) = s.latencies_s;
        println!(
            "{:.1},{:.1},{:.1},{:.1},{:.1},{:.2},{:.3},{:.3}",
            s.t_s,
            p * 1e3,
            v * 1e3,
            (p - tp) * 1e3,
            (v - tv) * 1e3,
            s.truth_horiz_accel_mps2,
            s.heading_err_rad.to_degrees(),
            s.pos_err_ned_m.xy().norm()
        );
    }
    Ok(())
}
