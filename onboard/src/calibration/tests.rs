use super::*;
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_core::imu_error::{white_noise_sample, ImuErrorModel};
use mavins_core::kinematics::TruthModel;
use mavins_core::maneuver::{calibration_flight, StartState, Trajectory, VehicleKind, YawMode};
use mavins_core::sample::{GpsFixType, GpsSample};
use mavins_core::strapdown::NavState;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("mavins-cal-{}-{name}.toml", std::process::id()))
}

pub(crate) fn sample() -> Calibration {
    let t = TriadValues {
        bias: [1e-3, -2e-3, 5e-4],
        scale_factor: [0.004, -0.002, 0.006],
        misalignment: [
            [0.0, 0.003, -0.001],
            [0.002, 0.0, 0.004],
            [-0.003, 0.001, 0.0],
        ],
        bias_sigma: [1e-4; 3],
        scale_factor_sigma: [5e-4, 6e-4, 3e-4],
        misalignment_sigma: [[0.0, 1e-3, 1e-3], [1e-3, 0.0, 1e-3], [1e-3, 1e-3, 0.0]],
    };
    Calibration {
        format_version: CALIBRATION_FORMAT_VERSION,
        sequence_version: 1,
        created_unix_s: 1_797_000_000,
        source: "flight.mcap".into(),
        vehicle: "fixedwing".into(),
        navigated_s: 215.5,
        gyro: t,
        accel: TriadValues {
            bias: [0.03, -0.02, 0.05],
            ..t
        },
        gps_pos_latency_s: [0.121, 0.003],
        gps_vel_latency_s: [0.198, 0.002],
        learnt: vec!["GyroScale z".into()],
        not_learnt: vec!["AccelScale y".into()],
    }
}

#[test]
fn a_calibration_round_trips_through_its_file_exactly() {
    let c = sample();
    let p = temp("rt");
    c.save(&p).expect("saves");
    let text = std::fs::read_to_string(&p).expect("written");
    assert!(text.starts_with("# mavins IMU"), "{text}");
    assert!(text.contains("format_version = 1"), "{text}");
    assert_eq!(Calibration::load(&p).expect("loads"), c);
    let _ = std::fs::remove_file(&p);
}

#[test]
fn other_versions_bad_values_and_garbage_are_refused_with_the_field() {
    let p = temp("bad");
    let mut c = sample();
    c.format_version = 2;
    c.save(&p).expect("saves");
    let e = Calibration::load(&p).expect_err("version").to_string();
    assert!(
        e.contains("format_version 2") && e.contains("reads 1"),
        "{e}"
    );
    let mut c = sample();
    c.gyro.scale_factor[1] = 0.5;
    c.save(&p).expect("saves");
    let e = Calibration::load(&p).expect_err("implausible").to_string();
    assert!(e.contains("gyro.scale_factor[1]"), "{e}");
    let mut c = sample();
    c.accel.misalignment[2][0] = 0.3;
    c.save(&p).expect("saves");
    let e = Calibration::load(&p).expect_err("implausible").to_string();
    assert!(e.contains("accel.misalignment[2][0]"), "{e}");
    std::fs::write(&p, "format_version = 1\ngyro = 3\n").expect("write");
    let e = Calibration::load(&p).expect_err("garbage").to_string();
    assert!(e.contains("does not parse") && e.contains("line"), "{e}");
    let e = Calibration::load(Path::new("/nonexistent/cal.toml"))
        .expect_err("missing")
        .to_string();
    assert!(e.contains("/nonexistent/cal.toml"), "{e}");
    let _ = std::fs::remove_file(&p);
}

/// GIVEN a fixed-wing flying the documented calibration flight with a
/// consumer gyro (scale factors ±0.6–1 %, misalignments ≈ 0.6°)
/// WHEN the estimator's end state is written as a calibration
/// THEN the gyro z scale — taught by the figure-eights — is within a third
/// of its truth and listed as learnt, the accelerometer's lateral scale (no
/// lateral specific force in coordinated flight) is listed as not learnt,
/// AND an estimator started from the file holds exactly its values, with
/// priors shrunk to its 1σ.
#[test]
fn a_calibration_flight_teaches_the_gyro_and_the_file_starts_the_next_flight_from_it() {
    let start = StartState {
        pos_m: Vector3::zeros(),
        vel_mps: Vector3::new(20.0, 0.0, 0.0),
        yaw_rad: 0.0,
    };
    let seq = calibration_flight(VehicleKind::Fixedwing);
    let traj = Trajectory::build(VehicleKind::Fixedwing, YawMode::Course, start, &seq, 0.5)
        .expect("flyable");
    let end_s = traj.duration_s();
    let truth = TruthModel::new(traj, Geodetic::from_degrees(47.0, 8.0, 500.0), true);
    let frame = LocalNed::new(truth.at(0.0).position);
    let mut model = ImuErrorModel::default();
    model.gyro.calibration.scale_factor = Vector3::new(0.008, -0.006, 0.01);
    model.gyro.calibration.misalignment =
        Matrix3::new(0.0, 0.01, -0.008, 0.006, 0.0, 0.01, -0.01, 0.007, 0.0);
    model.gyro.calibration.bias = Vector3::new(0.05, -0.04, 0.03).map(f64::to_radians);
    model.accel.calibration.bias = Vector3::new(0.03, -0.02, 0.04);
    model.gyro.noise.white_noise_density = Vector3::repeat(2.8e-3f64.to_radians());
    model.accel.noise.white_noise_density = Vector3::repeat(70e-6 * 9.81);
    let mut base = EstimatorConfig::for_autopilot_imu();
    base.initial.scale = 0.01;
    base.initial.misalignment_rad = 0.01;
    let mut est = Estimator::new(base);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let t0 = truth.at(0.5);
    let dt_us = 5_000u64;
    for k in 100..((end_s * 200.0) as u64) {
        let t = k * dt_us;
        if k == 100 {
            est.initialise(
                NavState {
                    t_us: t,
                    position: t0.position,
                    vel_ned_mps: t0.vel_ned_mps,
                    q_nb: t0.q_nb,
                },
                Vector3::new(1.0, 1.0, 3.0).map(f64::to_radians),
                0.2,
                1.0,
            );
        }
        let ideal = truth.imu_sample(t);
        let gn = white_noise_sample(&model.gyro.noise, dt_us as f64 * 1e-6, &mut rng);
        let an = white_noise_sample(&model.accel.noise, dt_us as f64 * 1e-6, &mut rng);
        let _ = est.push_imu(&model.apply(&ideal, &Default::default(), &gn, &an));
        if t % 200_000 == 0 {
            let tp = truth.at((t - 100_000) as f64 * 1e-6);
            let _ = est.push_gps(&GpsSample {
                t_us: t,
                position: frame.ned_to_geodetic(&frame.geodetic_to_ned(&tp.position)),
                vel_ned_mps: tp.vel_ned_mps,
                vel_down_valid: true,
                h_acc_m: 0.5,
                v_acc_m: 0.8,
                s_acc_mps: 0.1,
                fix_type: GpsFixType::Fix3d,
                num_sats: 12,
            });
        }
    }
    let cal = from_estimator(
        &est,
        Provenance {
            source: "in-process".into(),
            vehicle: "fixedwing".into(),
            sequence_version: mavins_core::maneuver::CALIBRATION_SEQUENCE_VERSION,
            navigated_s: end_s,
            created_unix_s: 0,
        },
    )
    .expect("navigating");
    let sz = cal.gyro.scale_factor[2];
    println!(
        "gyro scale {:?} (truth 0.008 -0.006 0.010), 1σ {:?}; learnt {:?}; not learnt {:?}",
        cal.gyro.scale_factor, cal.gyro.scale_factor_sigma, cal.learnt, cal.not_learnt
    );
    assert!((sz - 0.01).abs() < 0.0033, "gyro z scale {sz} vs 0.01");
    assert!(
        cal.learnt.iter().any(|s| s == "GyroScale z"),
        "{:?}",
        cal.learnt
    );
    assert!(
        cal.not_learnt.iter().any(|s| s == "AccelScale y"),
        "{:?}",
        cal.not_learnt
    );
    let p = temp("flight");
    cal.save(&p).expect("saves");
    let loaded = Calibration::load(&p).expect("loads");
    let next = loaded.estimator(base);
    assert_eq!(next.corrector().gyro().scale_factor[2], sz);
    assert_eq!(next.corrector().accel().bias[0], cal.accel.bias[0]);
    let c = loaded.estimator_config(base);
    assert!(
        c.initial.scale < base.initial.scale,
        "{} vs {}",
        c.initial.scale,
        base.initial.scale
    );
    assert!(c.initial.scale >= PRIOR_FLOORS.0);
    let _ = std::fs::remove_file(&p);
}

#[test]
fn a_config_loads_its_calibration_file_and_carries_the_values() {
    use crate::config::OnboardConfig;
    let dir = std::env::temp_dir().join(format!("mavins-calcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    sample().save(&dir.join("cal.toml")).expect("saves");
    let cfg_path = dir.join("onboard.toml");
    std::fs::write(&cfg_path, "[calibration]\nfile = \"cal.toml\"\n").expect("write");
    let cfg = OnboardConfig::load(&cfg_path).expect("loads");
    assert_eq!(cfg.calibration.values.as_ref(), Some(&sample()));
    // What a recording stores parses back with the values and no file.
    let back = OnboardConfig::from_toml(&cfg.to_toml(), Path::new("rec")).expect("parses");
    assert_eq!(back.calibration.values, cfg.calibration.values);
    // The pipeline's estimator starts from them.
    let p = crate::pipeline::Pipeline::new(&back);
    assert_eq!(p.estimator().corrector().gyro().scale_factor[2], 0.006);
    std::fs::write(&cfg_path, "[calibration]\nfile = \"missing.toml\"\n").expect("write");
    let e = OnboardConfig::load(&cfg_path)
        .expect_err("missing file")
        .to_string();
    assert!(
        e.contains("calibration.file") && e.contains("missing.toml"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
