//! # mavins-core
//!
//! Pure navigation math and models shared by the onboard estimator, the
//! ground-station plugin and the simulator: WGS-84 geodesy, attitude
//! conventions, strapdown mechanisation (the paper's `Wins`), sensor samples
//! and the IMU error model.
//!
//! No I/O, no clock, no threads: time comes in with every sample (`t_us`, µs).
//! Frames: navigation NED, body FRD, quaternions body → NED (Hamilton, scalar
//! first). Units SI; angles in radians.

pub mod attitude;
pub mod estimator;
pub mod geodesy;
pub mod imu_error;
pub mod increment;
pub mod kinematics;
pub mod lowpass;
pub mod maneuver;
pub mod notch;
pub mod sample;
pub mod strapdown;
