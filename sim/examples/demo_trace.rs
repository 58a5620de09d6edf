//! One in-process run of the end-to-end demo (`mavins_sim::eval::demo`) as
//! CSV on stdout, for looking at where the attitude error comes from:
//!
//! ```sh
//! cargo run --release -p mavins-sim --example demo_trace -- px4 4 > trace.csv
//! ```
//!
//! Arguments: flavour (`px4` | `ardupilot`, default px4), seed (default 1),
//! optionally an estimator configuration TOML (`-`: the default) and a
//! scenario TOML (default the demo). Columns: time (s), attitude
//! error angle, tilt error N and E, heading error D (°), horizontal error
//! (m), outage flag, 1σ heading (°), gyro bias estimated and true x y z
//! (°/s), accelerometer bias estimated and true x y z (m/s²), gyro scale
//! factor estimated and true x y z (dimensionless), estimated GPS position
//! and velocity latencies (s), board
//! temperature (°C). A summary goes to stderr.

use mavins_core::estimator::EstimatorConfig;
use mavins_sim::autopilot::Flavour;
use mavins_sim::eval::demo::{demo_scenario, run_demo, DemoFigures, DEMO_RUN_S};
use mavins_sim::Scenario;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flavour: Flavour = args
        .first()
        .map_or(Ok(Flavour::Px4), |s| s.parse())
        .map_err(|e| e.to_string())?;
    let seed: u64 = args
        .get(1)
        .map_or(Ok(1), |s| s.parse())
        .map_err(|e| format!("seed: {e}"))?;
    let config = match args.get(2).map(String::as_str) {
        None | Some("-") => EstimatorConfig::for_autopilot_imu(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{p}: {e}"))?;
            toml::from_str(&text).map_err(|e| format!("{p}: {e}"))?
        }
    };
    let scenario = match args.get(3).map(String::as_str) {
        None | Some("-") => demo_scenario()?,
        Some(p) => Scenario::from_file(std::path::Path::new(p)).map_err(|e| e.to_string())?,
    };
    let tr = run_demo(&scenario, seed, flavour, config, DEMO_RUN_S)?;
    println!("t_s,att_deg,tilt_n_deg,tilt_e_deg,heading_deg,horiz_m,outage,sigma_heading_deg,bg_est_x,bg_est_y,bg_est_z,bg_true_x,bg_true_y,bg_true_z,ba_est_x,ba_est_y,ba_est_z,ba_true_x,ba_true_y,ba_true_z,sg_est_x,sg_est_y,sg_est_z,sg_true_x,sg_true_y,sg_true_z,lat_pos_s,lat_vel_s,temp_c");
    for s in &tr.samples {
        let e = s.att_err_ned_rad.map(f64::to_degrees);
        let bg = s.gyro_bias_est_radps.map(f64::to_degrees);
        let bt = s.gyro_bias_true_radps.map(f64::to_degrees);
        let ba = s.accel_bias_est_mps2;
        let bat = s.accel_bias_true_mps2;
        println!(
            "{:.3},{:.4},{:.4},{:.4},{:.4},{:.3},{},{:.4},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.4},{:.4},{:.2}",
            s.t_s,
            s.att_err_rad.to_degrees(),
            e.x,
            e.y,
            e.z,
            s.horiz_err_m,
            u8::from(s.outage),
            s.sigma_att_rad.z.to_degrees(),
            bg.x,
            bg.y,
            bg.z,
            bt.x,
            bt.y,
            bt.z,
            ba.x,
            ba.y,
            ba.z,
            bat.x,
            bat.y,
            bat.z,
            s.gyro_scale_est.x,
            s.gyro_scale_est.y,
            s.gyro_scale_est.z,
            s.gyro_scale_true.x,
            s.gyro_scale_true.y,
            s.gyro_scale_true.z,
            s.latencies_s.0,
            s.latencies_s.1,
            s.temperature_c
        );
    }
    eprintln!("{flavour} seed {seed}: {:?}", DemoFigures::of(&tr, 122.0));
    Ok(())
}
