//! The restart probe (docs/ESTIMATOR.md, "Hostile input"): the figure-eight
//! drive of the estimator's integration tests with 1–4 IMU gaps of
//! 0.3–4 s in its first 60 s (each longer than 1 s restarts the estimator
//! and its in-motion alignment), 400 drawn cases; prints the cases that
//! end silently wrong in heading (more than 5° off and more than 3σ of the
//! filter's own heading 1σ at 120 s) and their count.
//!
//! `cargo run --release -p mavins-core --example restart_probe`

#[path = "../tests/common/mod.rs"]
mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CASES: u64 = 400;

fn main() {
    let mut bad = 0;
    for case in 0..CASES {
        let mut r = ChaCha8Rng::seed_from_u64(case + 10_000);
        let n = r.random_range(1..5usize);
        let gaps: Vec<(f64, f64)> = (0..n)
            .map(|_| (r.random_range(1.0..60.0), r.random_range(0.3..4.0)))
            .collect();
        let run = common::drive_with_imu_gaps(case, &gaps);
        let Some(&(_, e, s)) = run.headings.last() else {
            println!("case {case}: no solution at all");
            bad += 1;
            continue;
        };
        let (e, s) = (e.to_degrees(), s.to_degrees());
        if e.abs() > 5.0 && e.abs() > 3.0 * s {
            bad += 1;
            let g: Vec<String> = gaps
                .iter()
                .map(|(a, l)| format!("{a:.2}+{l:.2} s"))
                .collect();
            println!(
                "case {case} (gaps {}): heading {e:.1}° off, 1σ {s:.1}°",
                g.join(", ")
            );
        }
    }
    println!("silently wrong in heading at 120 s: {bad} of {CASES}");
}
