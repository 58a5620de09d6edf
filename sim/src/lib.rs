//! # mavins-sim (library)
//!
//! The in-process models of the simulator: scenarios (TOML), the exact truth
//! trajectory with its testing-manoeuvre library, and the sensor models (IMU,
//! GPS, barometer), driven as a pure, deterministic event stream by
//! [`Simulation`]. No sockets, no clock: time is data (`t_us`, µs from the
//! start of the run).
//!
//! Frames and conventions are `mavins-core`'s: tangent frame `L` = NED at the
//! scenario origin, body FRD, `q_lb` body → `L`, Hamilton scalar-first, SI
//! units inside, degrees only in scenario files and messages.

pub mod allan;
/// The flight and manoeuvre library lives in `mavins-core` (the onboard
/// planner uses the same one); re-exported under its old paths.
pub use mavins_core::maneuver::{attitude_law, profile, segment, trajectory};
pub mod autopilot;
pub mod eval;
pub mod offline;
pub mod record;
pub mod runner;
pub mod scenario;
pub mod score;
pub mod sensors;
pub mod simulation;

pub use scenario::{Scenario, ScenarioError, BUILTIN_NAMES};
pub use segment::{PulseAxis, Segment, VehicleKind, YawMode};
pub use simulation::{SensorErrors, SimError, SimEvent, Simulation};
pub use trajectory::{StartState, Trajectory, TrajectoryError};
