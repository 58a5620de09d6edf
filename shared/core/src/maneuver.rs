//! The flight and testing-manoeuvre library, shared by the simulator (which
//! flies it as the truth) and the onboard planner and executor (which predict
//! the covariance along it and turn it into setpoints): the segment kinds a
//! plan is written in, the exact analytic trajectory they build, the attitude
//! laws of each vehicle kind, and each trajectory's envelope.
//!
//! Frames: tangent frame `L` = NED at the trajectory's origin, body FRD,
//! `q_lb` body → `L`. SI units inside; degrees only in the serialised
//! segment fields (human-facing plan and scenario files).

pub mod attitude_law;
pub mod calibration;
pub mod catalogue;
pub mod envelope;
pub mod profile;
pub mod segment;
pub mod trajectory;

pub use calibration::{
    calibration_flight, CALIBRATION_SEQUENCE_VERSION, FIXEDWING_EIGHT_BANK_DEG,
    MULTIROTOR_EIGHT_BANK_DEG,
};
pub use catalogue::{catalogue, figure_eight_with_gap, Candidate, CatalogueParams, EIGHT_GAP_S};
pub use envelope::{Envelope, EnvelopeLimits};
pub use segment::{PulseAxis, Segment, VehicleKind, YawMode};
pub use trajectory::{StartState, Trajectory, TrajectoryError};
