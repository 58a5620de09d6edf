//! GIVEN the figure-eight drive of `estimator_figure_eight` (consumer IMU
//! at 200 Hz, 5 Hz GPS lagging 120 / 200 ms, heading unknown at start)
//! WHEN the gyro bias steps by 0.3 °/s on every axis at 60 s (PX4 switching
//! IMUs, or EKF2 resetting the bias it subtracts from HIGHRES_IMU)
//! THEN the estimator flags it (`faults.gyro_bias_step`,
//! `counters.gyro_bias_steps`) after the step and within 30 s, once per
//! episode; without the step it flags nothing; with `bias_step.widen` the
//! flag also widens the attitude: an attitude reset, the heading aligned
//! again.

mod common;

use common::run_figure_eight_drive;
use mavins_core::estimator::{Estimator, EstimatorConfig};
use nalgebra::Vector3;

/// When the step comes, s.
const STEP_AT_S: f64 = 60.0;

struct Outcome {
    steps: u64,
    first_flag_s: Option<f64>,
    att_resets_after_step: u64,
    largest_ratio_before_step: f64,
}

fn drive(step_dps: f64, widen: bool) -> Outcome {
    let mut cfg = EstimatorConfig::default();
    cfg.bias_step.widen = widen;
    let mut est = Estimator::new(cfg);
    let step = Vector3::repeat(step_dps.to_radians());
    let mut first_flag_s = None;
    let mut att_resets_at_step = None;
    let mut largest_ratio_before_step = 0.0f64;
    run_figure_eight_drive(
        7,
        &mut est,
        |ts, s| {
            if ts >= STEP_AT_S {
                s.gyro_radps += step;
            }
            true
        },
        |ts, est, _| {
            let h = est.health();
            if ts < STEP_AT_S {
                largest_ratio_before_step =
                    largest_ratio_before_step.max(h.gyro_bias_step_test_ratio);
            } else {
                att_resets_at_step.get_or_insert(h.counters.att_resets);
            }
            if h.faults.gyro_bias_step && first_flag_s.is_none() {
                first_flag_s = Some(ts);
            }
        },
    );
    let c = est.health().counters;
    Outcome {
        steps: c.gyro_bias_steps,
        first_flag_s,
        att_resets_after_step: c.att_resets - att_resets_at_step.unwrap_or(c.att_resets),
        largest_ratio_before_step,
    }
}

#[test]
fn a_gyro_bias_step_is_flagged_after_it_and_only_then() {
    let quiet = drive(0.0, false);
    let stepped = drive(0.3, false);
    let widened = drive(0.3, true);
    for (name, o) in [
        ("no step", &quiet),
        ("step", &stepped),
        ("step, widen", &widened),
    ] {
        println!(
            "{name}: {} flagged, first at {:?} s, attitude resets after the step {}, largest test ratio before it {:.2}",
            o.steps, o.first_flag_s, o.att_resets_after_step, o.largest_ratio_before_step
        );
    }
    assert_eq!(quiet.steps, 0);
    assert_eq!(quiet.first_flag_s, None);
    assert!(quiet.largest_ratio_before_step < 1.0);
    assert!(stepped.steps >= 1);
    let first = stepped.first_flag_s.unwrap_or(f64::NAN);
    assert!(
        (STEP_AT_S..STEP_AT_S + 30.0).contains(&first),
        "first flag at {first} s"
    );
    assert_eq!(stepped.att_resets_after_step, 0, "flag only: no reset");
    assert!(widened.steps >= 1);
    assert!(
        widened.att_resets_after_step >= widened.steps,
        "each widening is an attitude reset"
    );
}
