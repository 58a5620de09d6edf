//! The segments a trajectory is built from, as a scenario file writes them
//! (`[[segment]]` tables with a `kind`), and the vehicle kinds.
//!
//! Angles in scenario files are in degrees (human-facing), everything else SI.
//! Turn angles and rates are signed: positive turns right (clockwise seen
//! from above, increasing course in NED).

use serde::{Deserialize, Serialize};

/// The kind of vehicle, which chooses the attitude law of the truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleKind {
    /// Multirotor: thrust axis (body −z) along the required specific force,
    /// yaw from the yaw profile.
    Multirotor,
    /// Fixed-wing: coordinated flight, nose along the velocity (pitch = flight
    /// path angle), bank from the lateral acceleration. Must always move.
    Fixedwing,
    /// Ground vehicle: level, heading along the course.
    Rover,
}

impl VehicleKind {
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            VehicleKind::Multirotor => "multirotor",
            VehicleKind::Fixedwing => "fixedwing",
            VehicleKind::Rover => "rover",
        }
    }
}

/// How a multirotor's yaw evolves between yaw manoeuvres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawMode {
    /// Nose along the horizontal course when moving (turning with the turns);
    /// held when hovering. After a yaw manoeuvre the nose returns to the
    /// course over the blend at the next segment.
    #[default]
    Course,
    /// Yaw is held; only yaw manoeuvres change it.
    Hold,
}

/// Axis of an acceleration pulse, relative to the vehicle's heading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PulseAxis {
    /// Horizontal, along the course (or the heading when at rest).
    #[default]
    Forward,
    /// Horizontal, 90° right of forward.
    Right,
    /// Vertical, down.
    Down,
}

/// One entry of a scenario's segment list: a basic segment or a testing
/// manoeuvre from the library. Each starts from the state the previous one
/// ended in; consecutive segments are joined by smoothstep blends of
/// `blend_s` so acceleration and body rate stay continuous.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Segment {
    /// Stay at rest (velocity must be zero: decelerate first), s.
    Hover {
        /// Duration, s (> 0).
        duration_s: f64,
    },
    /// Continue at the current velocity for `duration_s` seconds or
    /// `distance_m` metres (give exactly one).
    Straight {
        /// Duration, s (> 0).
        #[serde(default)]
        duration_s: Option<f64>,
        /// Distance along the current velocity, m (> 0; needs a non-zero speed).
        #[serde(default)]
        distance_m: Option<f64>,
    },
    /// Coordinated turn at the current horizontal speed by `angle_deg`
    /// (positive right), at a rate given by exactly one of `rate_dps`,
    /// `radius_m` or `bank_deg` (`tan φ = V ω / g`).
    Turn {
        /// Change of course, degrees, positive to the right.
        angle_deg: f64,
        /// Turn rate magnitude, °/s (> 0).
        #[serde(default)]
        rate_dps: Option<f64>,
        /// Turn radius, m (> 0).
        #[serde(default)]
        radius_m: Option<f64>,
        /// Bank angle of the coordinated turn, degrees (0 < φ < 80).
        #[serde(default)]
        bank_deg: Option<f64>,
    },
    /// Change height by `height_m` (positive up) over `duration_s` seconds,
    /// starting and ending with the vertical velocity it had before.
    Climb {
        /// Height change, m, positive up.
        height_m: f64,
        /// Duration, s (> 0).
        duration_s: f64,
    },
    /// Change the horizontal speed to `speed_mps` over `duration_s` seconds
    /// along the current course (from rest: along `heading_deg`, or the
    /// current yaw). A lower speed decelerates. Peak acceleration is
    /// `|Δv| · 35/16 / duration_s`.
    #[serde(alias = "decelerate")]
    Accelerate {
        /// Target horizontal speed, m/s (≥ 0).
        speed_mps: f64,
        /// Duration, s (> 0).
        duration_s: f64,
        /// Direction when starting from rest, degrees from north; ignored
        /// when already moving.
        #[serde(default)]
        heading_deg: Option<f64>,
    },
    /// Testing manoeuvre: turn the yaw by `angle_deg` (±90, 180, …) over
    /// `duration_s`, keeping the velocity. Multirotor, or a rover at rest.
    YawTurn {
        /// Yaw change, degrees, positive clockwise seen from above.
        angle_deg: f64,
        /// Duration, s (> 0); default 4.
        #[serde(default = "default_yaw_turn_s")]
        duration_s: f64,
    },
    /// Testing manoeuvre: `count` S-shapes, each a turn of `angle_deg` right
    /// then `angle_deg` left (course unchanged at the end). Rate as in
    /// `turn`; needs a non-zero speed.
    STurn {
        /// Turn angle of each half, degrees (> 0); default 45.
        #[serde(default = "default_s_turn_deg")]
        angle_deg: f64,
        /// Number of S-shapes (≥ 1); default 2.
        #[serde(default = "default_count")]
        count: u32,
        /// Turn rate, °/s.
        #[serde(default)]
        rate_dps: Option<f64>,
        /// Turn radius, m.
        #[serde(default)]
        radius_m: Option<f64>,
        /// Bank angle, degrees.
        #[serde(default)]
        bank_deg: Option<f64>,
    },
    /// Testing manoeuvre: a full right circle then a full left circle at the
    /// current speed. Rate as in `turn`; needs a non-zero speed.
    FigureEight {
        /// Turn rate, °/s.
        #[serde(default)]
        rate_dps: Option<f64>,
        /// Turn radius, m.
        #[serde(default)]
        radius_m: Option<f64>,
        /// Bank angle, degrees.
        #[serde(default)]
        bank_deg: Option<f64>,
        /// Straight flight between the two circles, s, > 0 (none when
        /// absent). One loop blended straight into the opposite one
        /// overshoots the bank (or lean) by ≈ 1.32× in the reversal; a 1 s
        /// straight between them lowers that to ≈ the bank + 6° for a
        /// fixed-wing (see `catalogue::EIGHT_GAP_S`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gap_s: Option<f64>,
    },
    /// Testing manoeuvre: change the velocity by `delta_speed_mps` along
    /// `axis` over `duration_s`, then back over another `duration_s`.
    AccelPulse {
        /// Velocity change, m/s (signed).
        delta_speed_mps: f64,
        /// Duration of each half, s (> 0); default 2.
        #[serde(default = "default_pulse_s")]
        duration_s: f64,
        /// Axis relative to the heading; default forward.
        #[serde(default)]
        axis: PulseAxis,
    },
    /// Testing manoeuvre: roll right to about `roll_deg`, then left, then
    /// level (multirotor: a lateral acceleration doublet; fixed-wing: a
    /// short right then left coordinated turn of bank `roll_deg`).
    RollDoublet {
        /// Peak roll, degrees; default 15.
        #[serde(default = "default_roll_deg")]
        roll_deg: f64,
        /// Duration of each half, s (> 0); default 2.
        #[serde(default = "default_pulse_s")]
        duration_s: f64,
    },
    /// Testing manoeuvre: pitch up to about `pitch_deg`, then down, then back
    /// (multirotor: a longitudinal acceleration doublet; fixed-wing: a climb
    /// and descent whose peak flight-path angle is `pitch_deg`).
    PitchDoublet {
        /// Peak pitch, degrees; default 10.
        #[serde(default = "default_pitch_deg")]
        pitch_deg: f64,
        /// Duration of each half, s (> 0); default 2.
        #[serde(default = "default_pulse_s")]
        duration_s: f64,
    },
}

fn default_yaw_turn_s() -> f64 {
    4.0
}
fn default_s_turn_deg() -> f64 {
    45.0
}
fn default_count() -> u32 {
    2
}
fn default_pulse_s() -> f64 {
    2.0
}
fn default_roll_deg() -> f64 {
    15.0
}
fn default_pitch_deg() -> f64 {
    10.0
}

impl Segment {
    /// The `kind` name as written in scenario files.
    pub fn kind(&self) -> &'static str {
        match self {
            Segment::Hover { .. } => "hover",
            Segment::Straight { .. } => "straight",
            Segment::Turn { .. } => "turn",
            Segment::Climb { .. } => "climb",
            Segment::Accelerate { .. } => "accelerate",
            Segment::YawTurn { .. } => "yaw_turn",
            Segment::STurn { .. } => "s_turn",
            Segment::FigureEight { .. } => "figure_eight",
            Segment::AccelPulse { .. } => "accel_pulse",
            Segment::RollDoublet { .. } => "roll_doublet",
            Segment::PitchDoublet { .. } => "pitch_doublet",
        }
    }

    /// True for the testing manoeuvres of the library (they end with the
    /// velocity they started with, so they can be inserted into a running
    /// plan).
    pub fn is_maneuver(&self) -> bool {
        matches!(
            self,
            Segment::YawTurn { .. }
                | Segment::STurn { .. }
                | Segment::FigureEight { .. }
                | Segment::AccelPulse { .. }
                | Segment::RollDoublet { .. }
                | Segment::PitchDoublet { .. }
        )
    }
}
