//! The error-state layout, declared once.
//!
//! Every index into the state vector and covariance comes from a
//! [`StateLayout`] built from the table of [`Block`]s the configuration
//! selects; no other code does index arithmetic.

use std::ops::Range;

use serde::{Deserialize, Serialize};

/// One named block of the error state, with its dimension and meaning.
///
/// Every error is *true minus estimated*, except the attitude, which is the
/// paper's error quaternion `Δλ` (`λ = Δλ ∘ λ̂`) carried as its rotation
/// vector (NED, rad) — exact for any angle below π, no small-angle step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Block {
    /// Attitude error rotation vector `φ`, `Δλ = exp(φ/2)`, NED, rad.
    Attitude,
    /// Velocity error, NED, m/s.
    Velocity,
    /// Position error, NED, m.
    Position,
    /// Gyro bias error, body, rad/s (first-order Gauss–Markov).
    GyroBias,
    /// Accelerometer bias error, body, m/s² (first-order Gauss–Markov).
    AccelBias,
    /// Gyro bias drift-rate error, body, rad/s² (two-loop only: the
    /// corrector's integrating element extrapolates the bias with it).
    GyroBiasRate,
    /// Accelerometer bias drift-rate error, body, m/s³ (two-loop only).
    AccelBiasRate,
    /// Gyro bias in-run part, body, rad/s: a first-order Gauss–Markov
    /// process beside the constant residual in [`Block::GyroBias`]
    /// (`states.in_run_bias`; fed back into a compensation that decays
    /// with the same correlation time).
    GyroBiasInRun,
    /// Accelerometer bias in-run part, body, m/s² (`states.in_run_bias`).
    AccelBiasInRun,
    /// Gyro scale-factor error, body axes, dimensionless.
    GyroScale,
    /// Accelerometer scale-factor error, body axes, dimensionless.
    AccelScale,
    /// Gyro misalignment error: the six off-diagonal elements of `M`
    /// (order m01, m02, m10, m12, m20, m21), rad.
    GyroMisalignment,
    /// Accelerometer misalignment error, same order, rad.
    AccelMisalignment,
    /// GPS antenna lever arm error, body FRD, m.
    LeverArm,
    /// GPS position latency error, s.
    GpsPosLatency,
    /// GPS velocity latency error, s.
    GpsVelLatency,
    /// The GPS receiver's slowly varying position error (measured − true),
    /// NED, m: a first-order Gauss–Markov process. Not a correction of the
    /// strapdown: it is kept across feedbacks.
    GpsPosBias,
}

impl Block {
    /// Number of components of the block.
    pub const fn dim(self) -> usize {
        match self {
            Block::GyroMisalignment | Block::AccelMisalignment => 6,
            Block::GpsPosLatency | Block::GpsVelLatency => 1,
            _ => 3,
        }
    }

    /// Every block, in layout order.
    pub const ALL: [Block; 17] = [
        Block::Attitude,
        Block::Velocity,
        Block::Position,
        Block::GyroBias,
        Block::AccelBias,
        Block::GyroBiasRate,
        Block::AccelBiasRate,
        Block::GyroBiasInRun,
        Block::AccelBiasInRun,
        Block::GyroScale,
        Block::AccelScale,
        Block::GyroMisalignment,
        Block::AccelMisalignment,
        Block::LeverArm,
        Block::GpsPosLatency,
        Block::GpsVelLatency,
        Block::GpsPosBias,
    ];

    const fn ordinal(self) -> usize {
        self as usize
    }
}

/// The 15-state core every filter carries (attitude, velocity, position, biases).
pub const CORE_BLOCKS: [Block; 5] = [
    Block::Attitude,
    Block::Velocity,
    Block::Position,
    Block::GyroBias,
    Block::AccelBias,
];

/// Dimension of the core blocks.
pub const CORE_DIM: usize = 15;
const _: () = {
    let mut n = 0;
    let mut i = 0;
    while i < CORE_BLOCKS.len() {
        n += CORE_BLOCKS[i].dim();
        i += 1;
    }
    assert!(n == CORE_DIM);
    assert!(Block::ALL.len() == 17);
};

/// Which optional blocks are estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateSelection {
    /// Gyro and accelerometer scale factors (6 states).
    pub scale_factors: bool,
    /// Gyro and accelerometer misalignments (12 states).
    pub misalignment: bool,
    /// GPS lever arm (3 states).
    pub lever_arm: bool,
    /// GPS position and velocity latencies (2 states).
    pub latencies: bool,
    /// The GPS receiver's correlated position error (3 states).
    pub gps_bias: bool,
    /// The gyro and accelerometer bias drift rates (6 states). Not a
    /// configuration key: the estimator sets it for the two-loop correction
    /// scheme, whose integrating element they are
    /// (`EstimatorConfig::layout`).
    #[serde(skip)]
    pub bias_rates: bool,
    /// The biases' in-run (Gauss–Markov) parts as states of their own
    /// beside the constant residuals (6 states): the bias error then
    /// decays as the paper's Markov process instead of growing as a random
    /// walk between measurements. Default off (the speed target).
    pub in_run_bias: bool,
}

impl Default for StateSelection {
    fn default() -> Self {
        Self {
            scale_factors: true,
            misalignment: true,
            lever_arm: false,
            latencies: true,
            gps_bias: true,
            bias_rates: false,
            in_run_bias: false,
        }
    }
}

impl StateSelection {
    /// Only the 15 core states (the classical baseline).
    pub fn core_only() -> Self {
        Self {
            scale_factors: false,
            misalignment: false,
            lever_arm: false,
            latencies: false,
            gps_bias: false,
            bias_rates: false,
            in_run_bias: false,
        }
    }

    fn includes(&self, b: Block) -> bool {
        match b {
            Block::Attitude
            | Block::Velocity
            | Block::Position
            | Block::GyroBias
            | Block::AccelBias => true,
            Block::GyroScale | Block::AccelScale => self.scale_factors,
            Block::GyroMisalignment | Block::AccelMisalignment => self.misalignment,
            Block::LeverArm => self.lever_arm,
            Block::GpsPosLatency | Block::GpsVelLatency => self.latencies,
            Block::GpsPosBias => self.gps_bias,
            Block::GyroBiasRate | Block::AccelBiasRate => self.bias_rates,
            Block::GyroBiasInRun | Block::AccelBiasInRun => self.in_run_bias,
        }
    }
}

/// Offsets of the selected blocks in the error-state vector.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateLayout {
    offsets: [Option<usize>; Block::ALL.len()],
    dim: usize,
}

impl StateLayout {
    /// The layout for a selection: the selected blocks in [`Block::ALL`] order.
    pub fn new(selection: &StateSelection) -> Self {
        let mut offsets = [None; Block::ALL.len()];
        let mut dim = 0;
        for b in Block::ALL {
            if selection.includes(b) {
                offsets[b.ordinal()] = Some(dim);
                dim += b.dim();
            }
        }
        Self { offsets, dim }
    }

    /// Total dimension of the error state.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Index range of a block, if selected.
    pub fn range(&self, b: Block) -> Option<Range<usize>> {
        self.offsets[b.ordinal()].map(|o| o..o + b.dim())
    }

    /// First index of a block, if selected.
    pub fn offset(&self, b: Block) -> Option<usize> {
        self.offsets[b.ordinal()]
    }

    /// True when the block is part of the state.
    pub fn has(&self, b: Block) -> bool {
        self.offsets[b.ordinal()].is_some()
    }

    /// The selected blocks in order.
    pub fn blocks(&self) -> impl Iterator<Item = Block> + '_ {
        Block::ALL.into_iter().filter(|b| self.has(*b))
    }
}

/// Index of the first component of a core block (always present).
pub const fn core_offset(b: Block) -> usize {
    match b {
        Block::Attitude => 0,
        Block::Velocity => 3,
        Block::Position => 6,
        Block::GyroBias => 9,
        Block::AccelBias => 12,
        _ => usize::MAX,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_blocks_sit_at_fixed_offsets_in_every_layout() {
        for sel in [
            StateSelection::core_only(),
            StateSelection::default(),
            StateSelection {
                scale_factors: true,
                misalignment: true,
                lever_arm: true,
                latencies: true,
                gps_bias: true,
                bias_rates: true,
                in_run_bias: true,
            },
        ] {
            let l = StateLayout::new(&sel);
            for b in CORE_BLOCKS {
                assert_eq!(l.offset(b), Some(core_offset(b)));
            }
        }
    }

    #[test]
    fn dimensions_follow_the_selection() {
        assert_eq!(StateLayout::new(&StateSelection::core_only()).dim(), 15);
        assert_eq!(StateLayout::new(&StateSelection::default()).dim(), 38);
        let all = StateLayout::new(&StateSelection {
            scale_factors: true,
            misalignment: true,
            lever_arm: true,
            latencies: true,
            gps_bias: true,
            bias_rates: true,
            in_run_bias: true,
        });
        assert_eq!(all.dim(), 15 + 6 + 6 + 6 + 12 + 3 + 2 + 3);
        // Blocks tile the vector without gaps or overlaps.
        let mut next = 0;
        for b in all.blocks() {
            let r = all.range(b).expect("selected");
            assert_eq!(r.start, next);
            next = r.end;
        }
        assert_eq!(next, all.dim());
    }
}
