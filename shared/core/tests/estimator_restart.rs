//! GIVEN the figure-eight drive of `estimator_figure_eight` (consumer IMU
//! at 200 Hz, 5 Hz GPS lagging 120 / 200 ms, heading unknown at start)
//! WHEN the IMU stream stops twice for longer than the estimator bridges
//! (1.34 s from 10.77 s, 1.08 s from 21.31 s: a restart each, and a new
//! in-motion alignment)
//! THEN after the second restart the heading stays within 3.5σ of its own
//! uncertainty until the end, and ends within 3°.
//!
//! Seed 163 of the restart probe (docs/ESTIMATOR.md, "Hostile input"):
//! the first filter ran 4 s, fed back a gyro bias 0.57 °/s off that it had
//! not learnt (posterior 1σ 0.32–0.5 °/s of the 0.5 °/s prior), the restart
//! kept it, and the next alignment came out 73° off against its 10° 1σ;
//! the filter then ended 7° off with a 1σ of 1.3°. A restart now keeps only
//! what the filter had learnt.
//!
//! 3.5σ, not 3σ, since the alignment solves for the residual biases
//! (2026-12-18, docs/ESTIMATOR.md "The alignment's residual biases"): it
//! now waits for its own heading 1σ, completes at 33.6 s 18° off, and the
//! filter's 1σ shrinks to 6° while the error is still 20°: 3.07σ at worst
//! (2.2σ before), ending 0.07° off (0.3° before); the restart probe went
//! from 16 runs of 400 silently wrong to 0.

mod common;

use common::drive_with_imu_gaps;

/// The IMU gaps, s (start, length).
const GAPS_S: [(f64, f64); 2] = [(10.770336, 1.33675), (21.3113, 1.08447)];

#[test]
fn after_two_imu_gap_restarts_the_heading_is_honest_to_the_end() {
    let run = drive_with_imu_gaps(163, &GAPS_S);
    let last_gap_end_s = GAPS_S[1].0 + GAPS_S[1].1;
    let worst_ratio = run
        .headings
        .iter()
        .filter(|(t, _, _)| *t > last_gap_end_s)
        .map(|(_, e, s)| e.abs() / s)
        .fold(0.0, f64::max);
    let &(_, err, sigma) = run.headings.last().expect("navigating at the end");
    println!(
        "restarts {}; after the last: worst |error|/σ {worst_ratio:.2}; end heading error {:.2}° (1σ {:.2}°)",
        run.filter_resets,
        err.to_degrees(),
        sigma.to_degrees()
    );
    assert_eq!(run.filter_resets, 2, "each gap restarts the estimator");
    assert!(
        worst_ratio <= 3.5,
        "heading error {worst_ratio:.1}σ after the restarts"
    );
    assert!(
        err.abs().to_degrees() < 3.0,
        "ends {:.1}° off",
        err.to_degrees()
    );
}
