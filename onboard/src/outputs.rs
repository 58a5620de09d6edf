//! Estimates back to the autopilot (pure): the health gate and the
//! ODOMETRY / VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE / GPS_INPUT
//! messages. See `docs/AUTOPILOT.md` for the parameters each mode needs.
//!
//! Frames: positions in local NED relative to the first GPS fix the
//! estimator used ([`crate::pipeline::Pipeline::origin`]); ODOMETRY's
//! velocity in the body FRD frame (its `child_frame_id`); VISION_SPEED in
//! NED. Times in our time base (the estimate's `t_us`): PX4 maps them with
//! the TIMESYNC offset it learns from our answers, ArduPilot with its own
//! jitter correction.
//!
//! Covariances: the filter's 1σ position (N, E, D) and attitude errors
//! (about N, E, D) on the diagonal; the tilt errors about N and E are turned
//! into roll and pitch by the heading (a first-order approximation: the
//! attitude error is a rotation in NED, roll/pitch/yaw are Euler angles).
//! ODOMETRY's velocity covariance is the NED covariance rotated into the
//! body frame, with `rate_sigma_radps`² for the rates.

use mavins_core::attitude::euler_from_quat;
use mavins_core::estimator::{Health, NavOutput, Phase};
use mavins_core::geodesy::LocalNed;
use mavins_link::outbound::{self, GpsInput, Odometry};
use mavins_link::MavMessage;
use nalgebra::{Matrix2, Matrix3, Matrix6, Vector3};

use crate::config::{OutputConfig, OutputMode};

/// GPS epoch (1980-01-06) in Unix seconds.
const GPS_EPOCH_UNIX_S: i64 = 315_964_800;
/// GPS − UTC leap seconds (since 2017-01-01).
const GPS_LEAP_S: i64 = 18;
/// One GPS week, s.
const WEEK_S: i64 = 604_800;

/// Bytes of one estimate sent in `mode` (its frames at their full length,
/// [`mavins_link::frame::stream_frame_len`]); 0 for `none`.
pub fn estimate_frame_bytes(mode: OutputMode) -> usize {
    let len = |id| mavins_link::frame::stream_frame_len(id).unwrap_or(0);
    match mode {
        OutputMode::None => 0,
        OutputMode::Odometry => len(331),
        OutputMode::Vision => len(102) + len(103),
        OutputMode::GpsInput => len(232),
    }
}

/// Lowers `out.rate_hz` so the estimates take at most `share` of a link
/// carrying `bytes_per_s` towards the autopilot (0: unlimited) — a serial
/// port is full duplex, so this direction has the same capacity as the
/// streams' — and says what it did; `None` when they fit. At least 1 Hz.
pub fn fit_rate_to_link(out: &mut OutputConfig, bytes_per_s: f64, share: f64) -> Option<String> {
    let frame = estimate_frame_bytes(out.mode) as f64;
    if bytes_per_s <= 0.0 || frame == 0.0 || frame * out.rate_hz <= share * bytes_per_s {
        return None;
    }
    let asked = out.rate_hz;
    out.rate_hz = (share * bytes_per_s / frame).floor().max(1.0);
    Some(format!(
        "link {bytes_per_s:.0} B/s ({:.0} % for the estimates): {:?} sent at {:.0} Hz instead of {asked:.0} Hz ({frame:.0} bytes each); a faster link (921600 baud) carries it in full",
        share * 100.0,
        out.mode,
        out.rate_hz
    ))
}

/// Whether estimates may be sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gate {
    /// Healthy: send.
    Open,
    /// The estimator is not navigating yet.
    NotRunning,
    /// A GPS test ratio is at or above the limit (the value).
    TestRatio(f64),
    /// The 1σ horizontal error is at or above the limit, m.
    SigmaH(f64),
    /// Dead reckoning and `stop_when_dead_reckoning`.
    DeadReckoning,
    /// The heading is not known yet (the in-motion alignment's heading 1σ,
    /// rad, has not come down: [`Health::heading_aligned`]), with
    /// `wait_for_heading`, for less than `max_heading_wait_s`.
    HeadingNotAligned(f64),
}

/// The health gate: running, the heading aligned (if so configured, for at
/// most `max_heading_wait_s` of the `running_for_s` since the filter
/// started), test ratios below `max_test_ratio`, σ_h below `max_sigma_h_m`
/// (and not dead reckoning, if so configured).
pub fn gate(h: &Health, cfg: &OutputConfig, running_for_s: f64) -> Gate {
    if h.phase != Phase::Running {
        return Gate::NotRunning;
    }
    // Written so that a NaN time keeps waiting.
    let waited_out = running_for_s >= cfg.max_heading_wait_s;
    if cfg.wait_for_heading && !h.heading_aligned && !waited_out {
        return Gate::HeadingNotAligned(h.sigma_att_rad.z);
    }
    let ratios = [
        h.pos_horiz_test_ratio,
        h.pos_vert_test_ratio,
        h.vel_test_ratio,
    ];
    // f64::max ignores NaN; a NaN ratio must close the gate.
    let ratio = ratios.iter().copied().fold(0.0, |a: f64, r| {
        if r.is_nan() || a.is_nan() {
            f64::NAN
        } else {
            a.max(r)
        }
    });
    // Written so that NaN closes the gate.
    if ratio.is_nan() || ratio >= cfg.max_test_ratio {
        return Gate::TestRatio(ratio);
    }
    if h.sigma_pos_horiz_m.is_nan() || h.sigma_pos_horiz_m >= cfg.max_sigma_h_m {
        return Gate::SigmaH(h.sigma_pos_horiz_m);
    }
    if cfg.stop_when_dead_reckoning && h.dead_reckoning {
        return Gate::DeadReckoning;
    }
    Gate::Open
}

/// Context the messages need beyond the estimate.
#[derive(Debug, Clone, Copy)]
pub struct OutputContext<'a> {
    /// Origin of the local NED frame (first fix).
    pub origin: &'a LocalNed,
    /// The autopilot's stack: ODOMETRY's frame label is what its receiver
    /// takes ([`mavins_link::estimate::odometry_frame`]).
    pub stack: mavins_link::autopilot::Stack,
    /// Unix − local time, µs, when known (GPS_INPUT week / time of week).
    pub unix_minus_local_us: Option<i64>,
    /// Geoid undulation used for heights, m (GPS_INPUT's MSL altitude).
    pub geoid_undulation_m: f64,
}

/// The pose covariance (x, y, z, roll, pitch, yaw) from the estimate's σ's.
pub fn pose_covariance(nav: &NavOutput) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    for i in 0..3 {
        m[(i, i)] = nav.sigma_pos_ned_m[i].powi(2);
    }
    let (_, _, yaw) = euler_from_quat(&nav.q_nb);
    let (s, c) = yaw.sin_cos();
    let r = Matrix2::new(c, s, -s, c);
    let tilt = Matrix2::new(
        nav.sigma_att_rad.x.powi(2),
        0.0,
        0.0,
        nav.sigma_att_rad.y.powi(2),
    );
    let rp = r * tilt * r.transpose();
    m.fixed_view_mut::<2, 2>(3, 3).copy_from(&rp);
    m[(5, 5)] = nav.sigma_att_rad.z.powi(2);
    m
}

fn velocity_covariance_ned(nav: &NavOutput) -> Matrix3<f64> {
    Matrix3::from_diagonal(&nav.sigma_vel_ned_mps.map(|s| s * s))
}

/// The messages of `mode` for one estimate (empty for [`OutputMode::None`]).
pub fn build(
    mode: OutputMode,
    nav: &NavOutput,
    health: &Health,
    ctx: &OutputContext<'_>,
    cfg: &OutputConfig,
) -> Vec<MavMessage> {
    let pos = ctx.origin.geodetic_to_ned(&nav.position);
    let reset_counter = (health.counters.reset_total() % 256) as u8;
    match mode {
        OutputMode::None => Vec::new(),
        OutputMode::Odometry => {
            let c_bn = nav.q_nb.inverse();
            let vel_b = c_bn * nav.vel_ned_mps;
            let rot = c_bn.to_rotation_matrix().into_inner();
            let vcov_b = rot * velocity_covariance_ned(nav) * rot.transpose();
            let mut vcov = Matrix6::zeros();
            vcov.fixed_view_mut::<3, 3>(0, 0).copy_from(&vcov_b);
            for i in 3..6 {
                vcov[(i, i)] = cfg.rate_sigma_radps.powi(2);
            }
            let quality =
                (100.0 * (1.0 - health.sigma_pos_horiz_m / cfg.max_sigma_h_m)).clamp(1.0, 100.0);
            let q = nav.q_nb.quaternion();
            vec![outbound::odometry(&Odometry {
                stack: ctx.stack,
                time_usec: nav.t_us,
                pos_ned_m: pos,
                q_wxyz: [q.w, q.i, q.j, q.k],
                vel_body_mps: vel_b,
                rate_body_radps: nav.omega_b_radps,
                pose_covariance: outbound::covariance_upper_triangle(&pose_covariance(nav)),
                velocity_covariance: outbound::covariance_upper_triangle(&vcov),
                reset_counter,
                quality: quality as i8,
            })]
        }
        OutputMode::Vision => {
            let (r, p, y) = euler_from_quat(&nav.q_nb);
            vec![
                outbound::vision_position_estimate(
                    nav.t_us,
                    &pos,
                    &Vector3::new(r, p, y),
                    outbound::covariance_upper_triangle(&pose_covariance(nav)),
                    reset_counter,
                ),
                outbound::vision_speed_estimate(
                    nav.t_us,
                    &nav.vel_ned_mps,
                    &velocity_covariance_ned(nav),
                    reset_counter,
                ),
            ]
        }
        OutputMode::GpsInput => {
            let (week, week_ms) = ctx
                .unix_minus_local_us
                .map(|d| gps_week_time(nav.t_us as i64 + d))
                .unwrap_or((0, 0));
            let uere = cfg.gps_input_uere_m.max(1e-3);
            vec![outbound::gps_input(&GpsInput {
                time_usec: nav.t_us,
                time_week: week,
                time_week_ms: week_ms,
                lat_rad: nav.position.lat_rad,
                lon_rad: nav.position.lon_rad,
                alt_msl_m: nav.position.h_m - ctx.geoid_undulation_m,
                vel_ned_mps: nav.vel_ned_mps,
                horiz_accuracy_m: health.sigma_pos_horiz_m,
                vert_accuracy_m: health.sigma_pos_vert_m,
                speed_accuracy_mps: health.sigma_vel_horiz_mps,
                hdop: health.sigma_pos_horiz_m / uere,
                vdop: health.sigma_pos_vert_m / uere,
                satellites_visible: cfg.gps_input_satellites,
                fix_type: 3,
                gps_id: cfg.gps_input_id,
            })]
        }
    }
}

/// GPS week and time of week (ms) for a Unix time in µs (UTC, 18 leap
/// seconds); (0, 0) before the GPS epoch.
pub fn gps_week_time(unix_us: i64) -> (u16, u32) {
    let gps_us = unix_us - (GPS_EPOCH_UNIX_S - GPS_LEAP_S) * 1_000_000;
    if gps_us < 0 {
        return (0, 0);
    }
    let week_us = WEEK_S * 1_000_000;
    let week = gps_us / week_us;
    let ms = (gps_us % week_us) / 1000;
    (u16::try_from(week).unwrap_or(0), ms as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_core::attitude::quat_from_euler;
    use mavins_core::geodesy::Geodetic;

    fn nav() -> NavOutput {
        NavOutput {
            t_us: 10_000_000,
            position: Geodetic::from_degrees(47.0, 8.0, 500.0),
            vel_ned_mps: Vector3::new(10.0, 0.0, 0.0),
            q_nb: quat_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            sigma_pos_ned_m: Vector3::new(1.0, 2.0, 3.0),
            sigma_vel_ned_mps: Vector3::new(0.1, 0.2, 0.3),
            sigma_att_rad: Vector3::new(0.01, 0.02, 0.05),
            omega_b_radps: Vector3::new(0.0, 0.0, 0.1),
        }
    }

    fn healthy() -> Health {
        Health {
            phase: Phase::Running,
            heading_aligned: true,
            sigma_pos_horiz_m: 1.0,
            sigma_pos_vert_m: 2.0,
            sigma_vel_horiz_mps: 0.1,
            ..Health::default()
        }
    }

    #[test]
    fn gate_requires_running_low_ratios_and_sigma() {
        let cfg = OutputConfig::default();
        assert_eq!(gate(&Health::default(), &cfg, 0.0), Gate::NotRunning);
        assert_eq!(gate(&healthy(), &cfg, 0.0), Gate::Open);
        let mut h = healthy();
        h.vel_test_ratio = 1.5;
        assert_eq!(gate(&h, &cfg, 0.0), Gate::TestRatio(1.5));
        let mut h = healthy();
        h.sigma_pos_horiz_m = 6.0;
        assert_eq!(gate(&h, &cfg, 0.0), Gate::SigmaH(6.0));
        let mut h = healthy();
        h.pos_horiz_test_ratio = f64::NAN;
        assert!(matches!(gate(&h, &cfg, 0.0), Gate::TestRatio(_)));
        let mut h = healthy();
        h.heading_aligned = false;
        h.sigma_att_rad.z = 0.1;
        assert_eq!(gate(&h, &cfg, 0.0), Gate::HeadingNotAligned(0.1));
        let no_wait = OutputConfig {
            wait_for_heading: false,
            ..cfg
        };
        assert_eq!(gate(&h, &no_wait, 0.0), Gate::Open);
        // The wait is bounded: a steady loiter may never bring it down.
        assert_eq!(gate(&h, &cfg, 29.9), Gate::HeadingNotAligned(0.1));
        assert_eq!(gate(&h, &cfg, 30.0), Gate::Open);
        assert_eq!(gate(&h, &cfg, f64::NAN), Gate::HeadingNotAligned(0.1));
        let mut h = healthy();
        h.dead_reckoning = true;
        assert_eq!(gate(&h, &cfg, 0.0), Gate::Open);
        let stop = OutputConfig {
            stop_when_dead_reckoning: true,
            ..cfg
        };
        assert_eq!(gate(&h, &stop, 0.0), Gate::DeadReckoning);
    }

    #[test]
    fn odometry_is_relative_to_the_origin_with_body_velocity() {
        let n = nav();
        let origin = LocalNed::new(Geodetic::from_degrees(47.0, 8.0, 500.0));
        let ctx = OutputContext {
            origin: &origin,
            stack: mavins_link::autopilot::Stack::Px4,
            unix_minus_local_us: None,
            geoid_undulation_m: 0.0,
        };
        let mut h = healthy();
        h.counters.pos_resets = 300;
        let msgs = build(OutputMode::Odometry, &n, &h, &ctx, &OutputConfig::default());
        let [MavMessage::ODOMETRY(o)] = msgs.as_slice() else {
            panic!("{msgs:?}");
        };
        assert!(o.x.abs() < 1e-6 && o.y.abs() < 1e-6 && o.z.abs() < 1e-6);
        // Heading east at 10 m/s north: body velocity is (0, −10, 0) (FRD).
        assert!((o.vx).abs() < 1e-5 && (o.vy + 10.0).abs() < 1e-5, "{o:?}");
        assert_eq!(o.reset_counter, (300 % 256) as u8);
        // Yaw 90°: tilt about N becomes pitch, about E roll.
        assert!((o.pose_covariance[0] - 1.0).abs() < 1e-6);
        assert!((o.pose_covariance[6] - 4.0).abs() < 1e-6);
        assert!((o.pose_covariance[15] - 0.02f32.powi(2)).abs() < 1e-8);
        assert!((o.pose_covariance[18] - 0.01f32.powi(2)).abs() < 1e-8);
        assert!((o.pose_covariance[20] - 0.05f32.powi(2)).abs() < 1e-8);
        // Velocity covariance rotated: body x is east.
        assert!((o.velocity_covariance[0] - 0.04).abs() < 1e-6);
        assert!((o.velocity_covariance[6] - 0.01).abs() < 1e-6);
        let w = o.q[0];
        assert!((w - std::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6);
    }

    /// GIVEN each output mode's messages for a real estimate WHEN encoded
    /// THEN they are no longer than `estimate_frame_bytes` says, and at
    /// 57600 baud (5760 B/s, 60 %) the rate is lowered to what fits: ODOMETRY
    /// (244 bytes) 14 Hz, VISION (129 + 69 bytes) 17 Hz, while GPS_INPUT
    /// (75 bytes) keeps its 30 Hz; unlimited links and `none` are untouched.
    #[test]
    fn estimates_fit_the_link_towards_the_autopilot() {
        let n = nav();
        let origin = LocalNed::new(Geodetic::from_degrees(47.0, 7.9999, 500.0));
        let ctx = px4_context(&origin);
        for (mode, hz) in [
            (OutputMode::Odometry, 14.0),
            (OutputMode::Vision, 17.0),
            (OutputMode::GpsInput, 30.0),
        ] {
            let msgs = build(mode, &n, &healthy(), &ctx, &OutputConfig::default());
            let bytes: usize = msgs
                .iter()
                .map(|m| {
                    mavins_link::frame::encode_frame(&mavins_link::MavHeader::default(), m).len()
                })
                .sum();
            assert!(bytes <= estimate_frame_bytes(mode), "{mode:?}: {bytes}");
            let mut out = OutputConfig {
                mode,
                ..OutputConfig::default()
            };
            let note = fit_rate_to_link(&mut out, 5760.0, 0.6);
            assert_eq!(out.rate_hz, hz, "{mode:?}: {note:?}");
            assert_eq!(note.is_some(), hz < 30.0, "{note:?}");
            let frame = estimate_frame_bytes(mode) as f64;
            assert!(frame * out.rate_hz <= 0.6 * 5760.0);
            assert!(hz == 30.0 || frame * (out.rate_hz + 1.0) > 0.6 * 5760.0);
            let mut free = OutputConfig {
                mode,
                ..OutputConfig::default()
            };
            assert_eq!(fit_rate_to_link(&mut free, 0.0, 0.6), None);
            assert_eq!(free.rate_hz, 30.0);
        }
        let mut none = OutputConfig::default();
        assert_eq!(fit_rate_to_link(&mut none, 10.0, 0.6), None);
    }

    /// PX4, Unix time known (2023-11), geoid 48 m above the ellipsoid.
    fn px4_context(origin: &LocalNed) -> OutputContext<'_> {
        OutputContext {
            origin,
            stack: mavins_link::autopilot::Stack::Px4,
            unix_minus_local_us: Some(1_700_000_000_000_000),
            geoid_undulation_m: 48.0,
        }
    }

    #[test]
    fn vision_and_gps_input() {
        let n = nav();
        let origin = LocalNed::new(Geodetic::from_degrees(47.0, 7.9999, 500.0));
        let ctx = px4_context(&origin);
        let msgs = build(
            OutputMode::Vision,
            &n,
            &healthy(),
            &ctx,
            &OutputConfig::default(),
        );
        let [MavMessage::VISION_POSITION_ESTIMATE(p), MavMessage::VISION_SPEED_ESTIMATE(v)] =
            msgs.as_slice()
        else {
            panic!("{msgs:?}");
        };
        assert!(p.y > 7.0 && p.y < 8.0, "0.0001° east ≈ 7.6 m: {}", p.y);
        assert!((p.yaw - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(v.x, 10.0);
        let msgs = build(
            OutputMode::GpsInput,
            &n,
            &healthy(),
            &ctx,
            &OutputConfig::default(),
        );
        let [MavMessage::GPS_INPUT(g)] = msgs.as_slice() else {
            panic!("{msgs:?}");
        };
        assert_eq!(g.lat, 470_000_000);
        assert!((g.alt - 452.0).abs() < 1e-3);
        assert!(g.time_week > 2000);
        assert_eq!(g.horiz_accuracy, 1.0);
        assert!(build(
            OutputMode::None,
            &n,
            &healthy(),
            &ctx,
            &OutputConfig::default()
        )
        .is_empty());
    }

    #[test]
    fn gps_week_of_a_known_date() {
        // 2024-01-01T00:00:00Z = Unix 1704067200: GPS week 2295, Monday 00:00:18.
        let (w, ms) = gps_week_time(1_704_067_200_000_000);
        assert_eq!(w, 2295);
        assert_eq!(ms, 86_400_000 + 18_000);
        assert_eq!(gps_week_time(0), (0, 0));
    }
}
