//! One run of the `heading` suite (the estimator's own in-motion alignment,
//! no magnetometer) as CSV on stdout, for looking at how the heading
//! converges:
//!
//! ```sh
//! cargo run --release -p mavins-sim --example heading_trace -- 79 > trace.csv
//! ```
//!
//! Arguments: seed (default 1; odd seeds fly `survey`, even `fixedwing`, as
//! in the suite), optionally an estimator configuration TOML (`-`: the
//! default) and a scenario TOML in place of the built-in one. Columns: time
//! (s), heading error (°, estimate − truth), heading 1σ (°), attitude error
//! N E D (°), true horizontal acceleration (m/s²), the filter's z-gyro bias
//! 1σ (°/s), the heading's posterior/prior variance ratio over the
//! observability window (1: not learnt). The first horizontal
//! acceleration above 1 m/s² and the suite's verdict go to stderr.

use mavins_core::estimator::EstimatorConfig;
use mavins_sim::eval::run::{run, ImuDelivery, RunSpec, Start};
use mavins_sim::eval::suites::clean_scenario;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seed: u64 = args
        .first()
        .map_or(Ok(1), |s| s.parse())
        .map_err(|e| format!("seed: {e}"))?;
    let config = match args.get(1).map(String::as_str) {
        None | Some("-") => EstimatorConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{p}: {e}"))?;
            toml::from_str(&text).map_err(|e| format!("{p}: {e}"))?
        }
    };
    // The suite's run i uses seed 1 + i and flies survey for even i.
    let name = if seed % 2 == 1 { "survey" } else { "fixedwing" };
    let scenario = match args.get(2) {
        // A variant of the scenario (its GPS events are cleared as the suite does).
        Some(p) => {
            let mut s = mavins_sim::Scenario::from_file(std::path::Path::new(p))
                .map_err(|e| e.to_string())?;
            s.gps.outages.clear();
            s.gps.glitches.clear();
            s.gps.fix_changes.clear();
            s
        }
        None => clean_scenario(name)?,
    };
    let tr = run(&RunSpec {
        scenario,
        seed,
        config,
        start: Start::Own,
        ramp: None,
        duration_s: 150.0,
        trace_interval_s: 0.5,
        outage_calibration: None,
        imu_delivery: ImuDelivery::AS_SIMULATED,
    })?;
    println!(
        "t_s,heading_err_deg,sigma_heading_deg,att_n_deg,att_e_deg,att_d_deg,horiz_accel_mps2"
    );
    for s in &tr.samples {
        let a = s.att_err_rad.map(f64::to_degrees);
        println!(
            "{:.2},{:.3},{:.3},{:.3},{:.3},{:.3},{:.2},{:.4},{:.3}",
            s.t_s,
            s.heading_err_rad.to_degrees(),
            s.att_cov_rad2[(2, 2)].max(0.0).sqrt().to_degrees(),
            a.x,
            a.y,
            a.z,
            s.truth_horiz_accel_mps2,
            s.gyro_bias_sigma_radps.z.to_degrees(),
            s.observability.heading
        );
    }
    let t0 = tr.first_horiz_accel_s;
    let worst = t0.map(|t0| {
        tr.samples
            .iter()
            .filter(|s| s.t_s >= t0 + 30.0 && s.t_s <= t0 + 60.0)
            .map(|s| s.heading_err_rad.abs().to_degrees())
            .fold(0.0, f64::max)
    });
    eprintln!(
        "{name} seed {seed}: first horizontal acceleration > 1 m/s² at {t0:?} s, first estimate at {:?} s, worst heading error 30–60 s after it {worst:?}°",
        tr.samples.first().map(|s| s.t_s)
    );
    if std::env::var_os("HEADING_TRACE_TRUTH").is_some() {
        let sim =
            mavins_sim::Simulation::new(&clean_scenario(name)?, seed).map_err(|e| e.to_string())?;
        let e = sim.sensor_errors();
        eprintln!("true gyro model: {:?}", e.imu_model.gyro);
        eprintln!("true accel model: {:?}", e.imu_model.accel);
    }
    Ok(())
}
