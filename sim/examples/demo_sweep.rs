//! The `demo` suite's figures for any estimator configuration and any
//! variant of the demo scenario, seeds 1–10, both flavours, one line per
//! run (for experiments; `mavins-sim eval demo` is the reference figure):
//!
//! ```sh
//! cargo run --release -p mavins-sim --example demo_sweep -- [CONFIG.toml|-] [SCENARIO.toml|-] [RUNS]
//! ```

use mavins_core::estimator::EstimatorConfig;
use mavins_sim::autopilot::Flavour;
use mavins_sim::eval::demo::{demo_scenario, run_demo, DemoFigures, DEMO_RUN_S};
use mavins_sim::eval::stats::median;
use mavins_sim::Scenario;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let config = match args.first().map(String::as_str) {
        None | Some("-") => EstimatorConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{p}: {e}"))?;
            toml::from_str(&text).map_err(|e| format!("{p}: {e}"))?
        }
    };
    let scenario = match args.get(1).map(String::as_str) {
        None | Some("-") => demo_scenario()?,
        Some(p) => Scenario::from_file(std::path::Path::new(p)).map_err(|e| e.to_string())?,
    };
    let runs: u64 = args
        .get(2)
        .map_or(Ok(10), |s| s.parse())
        .map_err(|e| format!("runs: {e}"))?;
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let mut att = Vec::new();
        let mut head = Vec::new();
        let mut tilt = Vec::new();
        let mut after = Vec::new();
        let mut hor = Vec::new();
        let mut out = Vec::new();
        for seed in 1..=runs {
            let tr = run_demo(&scenario, seed, flavour, config, DEMO_RUN_S)?;
            let f = DemoFigures::of(&tr, 122.0);
            println!(
                "{flavour:<9} seed {seed:>2}: att {:.2}° (tilt {:.2}°, heading {:.2}°), 0–100 s {:.2}°, 122–130 s {:.2}° (heading {:.2}°); horizontal {:.2} m, outage {:.2} m",
                f.att_with_gps_deg,
                f.tilt_with_gps_deg,
                f.heading_with_gps_deg,
                f.att_0_100_deg,
                f.att_after_outage_deg,
                f.heading_after_outage_deg,
                f.horiz_with_gps_m,
                f.horiz_outage_m
            );
            att.push(f.att_with_gps_deg);
            head.push(f.heading_with_gps_deg);
            tilt.push(f.tilt_with_gps_deg);
            after.push(f.att_after_outage_deg);
            hor.push(f.horiz_with_gps_m);
            out.push(f.horiz_outage_m);
        }
        println!(
            "{flavour:<9} median: att {:.2}° (tilt {:.2}°, heading {:.2}°), 122–130 s {:.2}°, horizontal {:.2} m, outage {:.2} m; {} of {} below 1°",
            median(&att),
            median(&tilt),
            median(&head),
            median(&after),
            median(&hor),
            median(&out),
            att.iter().filter(|a| **a < 1.0).count(),
            att.len()
        );
    }
    Ok(())
}
