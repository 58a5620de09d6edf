//! The simulation: a pure, deterministic, time-ordered stream of sensor
//! events over the truth of a scenario, with the truth and the sensor error
//! truth available at any time for scoring.

use mavins_core::imu_error::{ImuErrorModel, ImuErrorState};
use mavins_core::kinematics::{NavTruth, TangentKinematics, TangentTrajectory, TruthModel};
use mavins_core::sample::{BaroSample, GpsSample, ImuSample};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::attitude_law::Flat;
use crate::scenario::Scenario;
use crate::segment::Segment;
use crate::sensors::{
    sensor_rng, BaroSensor, GpsSensor, GpsTruth, ImuLimits, ImuSensor, RngStream,
};
use crate::trajectory::{FollowLimits, FollowTarget, Followed, Trajectory, TrajectoryError};

/// One sensor output, stamped with its arrival time `t_us` (µs from the
/// start of the run).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SimEvent {
    /// IMU sample (time of validity = time stamp).
    Imu(ImuSample),
    /// GPS solution (`t_us` is the arrival; see [`GpsTruth`] for validity).
    Gps(GpsSample),
    /// Barometer sample.
    Baro(BaroSample),
}

impl SimEvent {
    /// The event's time stamp, µs.
    pub fn t_us(&self) -> u64 {
        match self {
            SimEvent::Imu(s) => s.t_us,
            SimEvent::Gps(s) => s.t_us,
            SimEvent::Baro(s) => s.t_us,
        }
    }
}

/// Why a simulation could not be set up or changed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// The scenario's trajectory cannot be built, or an insertion failed.
    #[error("trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
}

/// The sensor errors in force, for scoring estimates of them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorErrors {
    /// The IMU's error realisation (calibration errors and noise parameters).
    pub imu_model: ImuErrorModel,
    /// Its stochastic biases after the last IMU sample.
    pub imu_state: ImuErrorState,
    /// Board temperature at the last IMU sample, °C.
    pub imu_temperature_c: f64,
    /// Total additive gyro bias `b + b_T (T − T0) + b_dyn` then, rad/s, body FRD.
    pub gyro_bias_radps: Vector3<f64>,
    /// Total additive accelerometer bias then, m/s², body FRD.
    pub accel_bias_mps2: Vector3<f64>,
    /// IMU range and resolution.
    pub imu_limits: ImuLimits,
    /// GPS mean position latency, s.
    pub gps_latency_pos_s: f64,
    /// GPS mean velocity latency, s.
    pub gps_latency_vel_s: f64,
    /// GPS receiver clock offset (epoch phase), s.
    pub gps_clock_offset_s: f64,
    /// Barometer drift after its last sample, m (if there is a barometer).
    pub baro_drift_m: Option<f64>,
}

/// A running simulation of one scenario with one seed.
///
/// ```
/// use mavins_sim::{Scenario, SimEvent, Simulation};
/// let scenario = Scenario::builtin("survey").expect("built-in");
/// let mut sim = Simulation::new(&scenario, 7).expect("builds");
/// let mut imu = 0;
/// while let Some(ev) = sim.next_event() {
///     if ev.t_us() > 1_000_000 { break; }
///     if let SimEvent::Imu(_) = ev { imu += 1; }
/// }
/// assert_eq!(imu, 201); // 200 Hz, samples at 0 … 1 s
/// ```
#[derive(Debug, Clone)]
pub struct Simulation {
    truth: TruthModel<Trajectory>,
    duration_us: u64,
    duration_follows_plan: bool,
    imu: ImuSensor,
    gps: GpsSensor,
    baro: Option<BaroSensor>,
    next_gps: Option<(GpsSample, GpsTruth)>,
    last_gps: Option<GpsTruth>,
    /// Latest time the generated samples have read the truth at, s.
    truth_used_until_s: f64,
    seed: u64,
}

impl Simulation {
    /// Sets up `scenario` with random `seed` (one ChaCha8 stream per sensor,
    /// see [`crate::sensors::RngStream`]).
    ///
    /// # Errors
    ///
    /// [`SimError::Trajectory`] if the segment list cannot be flown.
    pub fn new(scenario: &Scenario, seed: u64) -> Result<Self, SimError> {
        let trajectory = scenario.trajectory()?;
        let duration_s = scenario.run_duration_s(&trajectory);
        let truth = TruthModel::new(trajectory, scenario.origin_geodetic(), true);
        let mut real_rng = sensor_rng(seed, RngStream::ImuRealisation);
        let imu = ImuSensor::new(
            &scenario.imu,
            &mut real_rng,
            sensor_rng(seed, RngStream::ImuNoise),
        );
        let gps = GpsSensor::new(&scenario.gps, sensor_rng(seed, RngStream::Gps));
        let baro = scenario
            .baro
            .as_ref()
            .map(|b| BaroSensor::new(b, sensor_rng(seed, RngStream::Baro)));
        let mut sim = Self {
            truth,
            duration_us: (duration_s * 1e6).round() as u64,
            duration_follows_plan: scenario.duration_s.is_none(),
            imu,
            gps,
            baro,
            next_gps: None,
            last_gps: None,
            truth_used_until_s: 0.0,
            seed,
        };
        sim.refill_gps();
        Ok(sim)
    }

    fn refill_gps(&mut self) {
        self.next_gps = self.gps.next_sample(&self.truth, self.duration_us);
        if let Some((_, t)) = &self.next_gps {
            self.truth_used_until_s = self
                .truth_used_until_s
                .max(t.t_pos_valid_s)
                .max(t.t_vel_valid_s);
        }
    }

    /// The next event in time order (ties: IMU, then GPS, then barometer),
    /// or `None` after the end of the run.
    pub fn next_event(&mut self) -> Option<SimEvent> {
        let t_imu = self.imu.next_time_us();
        let t_gps = self.next_gps.as_ref().map_or(u64::MAX, |(s, _)| s.t_us);
        let t_baro = self
            .baro
            .as_ref()
            .map_or(u64::MAX, BaroSensor::next_time_us);
        let t = t_imu.min(t_gps).min(t_baro);
        if t > self.duration_us {
            return None;
        }
        self.truth_used_until_s = self.truth_used_until_s.max(t as f64 * 1e-6);
        if t == t_imu {
            return Some(SimEvent::Imu(self.imu.sample(&self.truth)));
        }
        if t == t_gps {
            let (s, g) = self.next_gps.take()?;
            self.last_gps = Some(g);
            self.refill_gps();
            return Some(SimEvent::Gps(s));
        }
        let baro = self.baro.as_mut()?;
        Some(SimEvent::Baro(baro.sample(&self.truth)))
    }

    /// The seed of this run.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// End of the run, µs.
    pub fn duration_us(&self) -> u64 {
        self.duration_us
    }

    /// The truth model (trajectory, tangent frame, Earth rotation on).
    pub fn truth_model(&self) -> &TruthModel<Trajectory> {
        &self.truth
    }

    /// Navigation truth at `t_us` (µs): geodetic position, NED velocity,
    /// body → NED attitude, ideal specific force and angular rate.
    pub fn truth_at(&self, t_us: u64) -> NavTruth {
        self.truth.at(t_us as f64 * 1e-6)
    }

    /// Tangent-frame kinematics at `t_s` (s).
    pub fn kinematics_at(&self, t_s: f64) -> TangentKinematics {
        self.truth.trajectory().kinematics(t_s)
    }

    /// What produced the last GPS sample delivered.
    pub fn last_gps_truth(&self) -> Option<&GpsTruth> {
        self.last_gps.as_ref()
    }

    /// The sensor errors in force now.
    pub fn sensor_errors(&self) -> SensorErrors {
        let model = *self.imu.model();
        let state = *self.imu.state();
        let temp = Some(self.imu.temperature_c());
        let cfg = self.gps.config();
        SensorErrors {
            imu_model: model,
            imu_state: state,
            imu_temperature_c: self.imu.temperature_c(),
            gyro_bias_radps: model.gyro.effective_bias(temp, &state.gyro.value()),
            accel_bias_mps2: model.accel.effective_bias(temp, &state.accel.value()),
            imu_limits: *self.imu.limits(),
            gps_latency_pos_s: cfg.latency_pos_s,
            gps_latency_vel_s: cfg.latency_vel_s,
            gps_clock_offset_s: cfg.clock_offset_s,
            baro_drift_m: self.baro.as_ref().map(BaroSensor::drift_m),
        }
    }

    /// Motion and yaw of the truth at `t_s` (s), tangent frame.
    pub fn flat_at(&self, t_s: f64) -> Flat {
        self.truth.trajectory().flat(t_s)
    }

    /// Earliest time the truth can still be changed at for a request
    /// arriving at `after_us`, s: no earlier than any truth already used by
    /// delivered or pending samples (the pending GPS fix was computed
    /// ahead, so this can be up to a GPS period past `after_us`).
    pub fn changeable_from_s(&self, after_us: u64) -> f64 {
        (after_us as f64 * 1e-6).max(self.truth_used_until_s)
    }

    /// Re-plans the truth from [`Simulation::changeable_from_s`] on toward
    /// `target` ([`Trajectory::follow_from`]); the run's length is
    /// unchanged. Deterministic: a pure function of the calls and their
    /// times.
    ///
    /// # Errors
    ///
    /// [`SimError::Trajectory`]; the simulation is unchanged on error.
    pub fn follow(
        &mut self,
        after_us: u64,
        target: &FollowTarget,
        limits: &FollowLimits,
        horizon_s: f64,
    ) -> Result<Followed, SimError> {
        let t_s = self.changeable_from_s(after_us);
        Ok(self
            .truth
            .trajectory_mut()
            .follow_from(t_s, target, limits, horizon_s)?)
    }

    /// Re-plans the truth into the stack's hold ([`FollowTarget::hold`]:
    /// a multirotor or rover stops, a fixed-wing flies straight and level)
    /// from [`Simulation::changeable_from_s`] on. Returns the hold target
    /// (to re-plan it again) and what the re-plan did.
    ///
    /// # Errors
    ///
    /// [`SimError::Trajectory`]; the simulation is unchanged on error.
    pub fn hold(
        &mut self,
        after_us: u64,
        limits: &FollowLimits,
        horizon_s: f64,
    ) -> Result<(FollowTarget, Followed), SimError> {
        let t_s = self.changeable_from_s(after_us);
        let traj = self.truth.trajectory();
        let target = FollowTarget::hold(traj.vehicle(), t_s, &traj.flat(t_s));
        let f = self
            .truth
            .trajectory_mut()
            .follow_from(t_s, &target, limits, horizon_s)?;
        Ok((target, f))
    }

    /// Inserts velocity-preserving manoeuvres (`Segment::is_maneuver`) into
    /// the plan after `after_us` — no earlier than any truth already used by
    /// delivered or pending samples — see [`Trajectory::insert_after`].
    /// When the run's length follows the plan it grows accordingly. Returns
    /// the insertion time, µs.
    ///
    /// # Errors
    ///
    /// [`SimError::Trajectory`]; the simulation is unchanged on error.
    pub fn insert_maneuver(
        &mut self,
        after_us: u64,
        segments: &[Segment],
    ) -> Result<u64, SimError> {
        let after_s = (after_us as f64 * 1e-6).max(self.truth_used_until_s);
        let mut traj = self.truth.trajectory().clone();
        let t_ins = traj.insert_after(after_s, segments)?;
        if self.duration_follows_plan {
            self.duration_us = (traj.duration_s() * 1e6).round() as u64;
        }
        self.truth = TruthModel::new(traj, self.truth.frame().origin(), true);
        if self.next_gps.is_none() {
            self.refill_gps();
        }
        Ok((t_ins * 1e6).round() as u64)
    }
}
