//! The virtual outages on the `gcs_outage` scenario in process: the
//! horizontal error at the end of its 30 s GPS outage against the filter's
//! own 1σ and the calibrated one, and the factor κ (docs/ESTIMATOR.md,
//! "Virtual outages").
//!
//! ```sh
//! cargo run --release -p mavins-sim --example outage_calibration_probe -- over 12 1
//! ```
//!
//! Arguments: `honest` (the default estimator noise) or `over` (every
//! process-noise density and bias σ ÷ 100, as `gcs_e2e`'s over-confident
//! configuration), the memory (default 12) and the seed (default 1).

use mavins_core::estimator::outage_calibration::OutageCalibrationConfig;
use mavins_core::estimator::EstimatorConfig;
use mavins_sim::eval::run::{run, ImuDelivery, RunSpec, Start};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut config = EstimatorConfig::default();
    match args.first().map(String::as_str) {
        None | Some("honest") => {}
        Some("over") => {
            let n = &mut config.noise;
            n.gyro_noise_density /= 100.0;
            n.accel_noise_density /= 100.0;
            n.gyro_bias_sigma /= 100.0;
            n.accel_bias_sigma /= 100.0;
        }
        Some(other) => return Err(format!("{other}: give honest or over")),
    }
    let memory: usize = match args.get(1) {
        Some(m) => m.parse().map_err(|e| format!("memory {m}: {e}"))?,
        None => 12,
    };
    let seed: u64 = match args.get(2) {
        Some(s) => s.parse().map_err(|e| format!("seed {s}: {e}"))?,
        None => 1,
    };
    let calibration = OutageCalibrationConfig {
        memory,
        min_completed: 3.min(memory),
        ..Default::default()
    };
    calibration.validate().map_err(|e| e.to_string())?;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/gcs_outage.toml");
    let scenario =
        mavins_sim::Scenario::from_file(std::path::Path::new(path)).map_err(|e| e.to_string())?;
    let tr = run(&RunSpec {
        scenario,
        seed,
        config,
        start: Start::Own,
        ramp: None,
        duration_s: 200.0,
        trace_interval_s: 1.0,
        outage_calibration: Some(calibration),
        imu_delivery: ImuDelivery::AS_SIMULATED,
    })?;
    let s = tr
        .samples
        .iter()
        .rfind(|s| s.dead_reckoning)
        .ok_or("no dead reckoning in the run")?;
    let err = s.pos_err_ned_m.xy().norm();
    let own = (s.pos_cov_m2[(0, 0)] + s.pos_cov_m2[(1, 1)]).sqrt();
    let calibrated = own * s.sigma_h_calibration_ratio;
    println!(
        "memory {memory} seed {seed}: outage end t {:.0} s, error {err:.1} m, own 1σ {own:.2} m (error/σ {:.1}), calibrated {calibrated:.2} m (error/σ {:.1}), κ {}",
        s.t_s,
        err / own,
        err / calibrated,
        s.outage_factor.map_or("none".into(), |k| format!("{k:.1}"))
    );
    Ok(())
}
