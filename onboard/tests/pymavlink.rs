//! pymavlink (the reference Python implementation, pip package) decodes
//! every message the onboard program sends, field by field, and verifies our
//! MAVLink 2 signatures.
//!
//! 1. GIVEN frames built with the program's own builders (`outputs::build`
//!    for ODOMETRY / VISION_* / GPS_INPUT, `telemetry` for ESTIMATOR_STATUS
//!    and NAMED_VALUE_FLOAT, `mavins_link::outbound` for the rest, and
//!    `mavins_link::signing` for signed frames) from inputs chosen so that
//!    every field's value is known by hand (written below as literals or
//!    from an inline WGS-84 formula, not from the builders)
//!    WHEN `tests/peer/pymavlink_decode.py` parses them with pymavlink's
//!    ardupilotmega MAVLink 2 parser (CRC and signature checked)
//!    THEN every frame decodes to the expected message, every field pymavlink
//!    knows equals its expectation, our signed frames verify with the key
//!    (link id, timestamp) and a frame signed with another key is refused.
//! 2. GIVEN `mavins-onboard run --gcs … --signing-key FILE` and pymavlink as
//!    the GCS with the same key (`tests/peer/signing_peer.py`)
//!    WHEN the GCS receives for a few seconds and sends correctly signed,
//!    wrongly signed and unsigned frames
//!    THEN everything we send is signed and verifies, and our exit summary
//!    counts exactly the wrongly signed and unsigned frames as rejected.
//!
//! A missing pymavlink is a failure (`python3 -m pip install pymavlink`);
//! `MAVINS_SKIP_PYMAVLINK=1` skips.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use mavins_core::attitude::quat_from_euler;
use mavins_core::estimator::{Health, NavOutput, Phase};
use mavins_core::geodesy::{Geodetic, LocalNed};
use mavins_link::dialect::{MavSeverity, MavState};
use mavins_link::frame::encode_frame;
use mavins_link::outbound::{self, DataStream, MessageInterval};
use mavins_link::signing::{Signer, SigningKey};
use mavins_link::{MavHeader, MavMessage};
use mavins_onboard::config::{OutputConfig, OutputMode};
use mavins_onboard::outputs::{self, OutputContext};
use mavins_onboard::telemetry::{self, Snapshot};
use nalgebra::Vector3;
use serde_json::{json, Value};

const BIN: &str = env!("CARGO_BIN_EXE_mavins-onboard");

fn skip() -> bool {
    if std::env::var("MAVINS_SKIP_PYMAVLINK").as_deref() == Ok("1") {
        eprintln!("skipped: MAVINS_SKIP_PYMAVLINK=1");
        return true;
    }
    match Command::new("python3")
        .args(["-c", "import pymavlink"])
        .output()
    {
        Ok(o) if o.status.success() => false,
        Ok(o) => panic!(
            "pymavlink is not importable by python3 ({}): python3 -m pip install pymavlink \
             (or set MAVINS_SKIP_PYMAVLINK=1 to skip this test)",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!("cannot run python3 ({e}): install Python 3, then pip install pymavlink"),
    }
}

fn peer_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/peer")
        .join(name)
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("mavins-pymav-{}-{name}", std::process::id()))
}

/// Runs `python3 script args…`, bounded by `limit`; returns (success, stdout+stderr).
fn python(script: &Path, args: &[&str], limit: Duration) -> (bool, String) {
    let mut child = Command::new("python3")
        .arg(script)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", script.display()));
    let start = std::time::Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            // Polling the exit status paces a check, it does not synchronise.
            Ok(None) if start.elapsed() < limit => std::thread::sleep(Duration::from_millis(50)),
            _ => {
                let _ = child.kill();
                panic!("{} did not finish within {limit:?}", script.display());
            }
        }
    }
    let out = child.wait_with_output().expect("output");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

/// A field expected within `tol` (absolute).
fn approx(v: f64, tol: f64) -> Value {
    json!({"approx": v, "tol": tol})
}

/// An enum value by its MAVLink name (resolved by pymavlink's own tables).
fn en(name: &str) -> Value {
    json!({"enum": name})
}

/// A bitmask as MAVLink flag names.
fn bits(names: &[&str]) -> Value {
    json!({"bits": names})
}

struct Frames {
    bytes: Vec<u8>,
    expect: Vec<Value>,
    seq: u8,
}

impl Frames {
    fn header(&mut self) -> MavHeader {
        let h = MavHeader {
            sequence: self.seq,
            ..outbound::header(1, 191)
        };
        self.seq = self.seq.wrapping_add(1);
        h
    }

    fn push_bytes(&mut self, frame: &[u8], e: Value) {
        self.bytes
            .extend_from_slice(&(frame.len() as u16).to_le_bytes());
        self.bytes.extend_from_slice(frame);
        self.expect.push(e);
    }

    /// An unsigned frame of `msg` expected to decode as `name` with `fields`.
    fn add(&mut self, msg: &MavMessage, name: &str, fields: Value) {
        let h = self.header();
        let e = json!({"name": name, "sysid": 1, "compid": 191, "seq": h.sequence, "signed": false, "fields": fields});
        self.push_bytes(&encode_frame(&h, msg), e);
    }

    /// Marks fields of the last frame that the installed pymavlink may not
    /// know (newer MAVLink 2 extensions) with their payload offset and
    /// `struct` format, so they are checked from the payload bytes.
    fn raw_fields(&mut self, name: &str, fields: &[(&str, usize, &str)]) {
        if let Some(e) = self.expect.last_mut() {
            assert_eq!(e["name"], name);
            e["raw_fields"] = fields
                .iter()
                .map(|(f, at, fmt)| ((*f).to_string(), json!([at, fmt])))
                .collect::<serde_json::Map<_, _>>()
                .into();
        }
    }

    /// A frame signed by `signer` expected to verify (link id `link_id`).
    fn add_signed(&mut self, signer: &Signer, msg: &MavMessage, name: &str, fields: Value) {
        let h = self.header();
        let e = json!({"name": name, "sysid": 1, "compid": 191, "seq": h.sequence, "signed": true,
                       "link_id": signer.link_id(), "fields": fields});
        self.push_bytes(&signer.sign_frame(&h, msg), e);
    }
}

/// WGS-84 local north/east/down of `p` from `o` for small offsets
/// (curvilinear, radii at the mid latitude); independent of mavins-core.
fn ned_small(o: (f64, f64, f64), p: (f64, f64, f64)) -> (f64, f64, f64) {
    let a = 6_378_137.0;
    let f = 1.0 / 298.257_223_563;
    let e2 = f * (2.0 - f);
    let lat = (0.5 * (o.0 + p.0)).to_radians();
    let h = 0.5 * (o.2 + p.2);
    let w = (1.0 - e2 * lat.sin().powi(2)).sqrt();
    let m = a * (1.0 - e2) / w.powi(3);
    let n = a / w;
    (
        (m + h) * (p.0 - o.0).to_radians(),
        (n + h) * lat.cos() * (p.1 - o.1).to_radians(),
        -(p.2 - o.2),
    )
}

#[test]
fn pymavlink_decodes_every_message_we_send_field_by_field() {
    if skip() {
        return;
    }
    // The estimate: 90° heading (facing east), moving north at 10 m/s and
    // climbing at 1 m/s, about 11 m north, 15 m east and 10 m above the
    // origin.
    let origin_deg = (47.0, 8.0, 500.0);
    let pos_deg = (47.0001, 8.0002, 510.0);
    let origin = Geodetic::from_degrees(origin_deg.0, origin_deg.1, origin_deg.2);
    let nav = NavOutput {
        t_us: 123_456_789,
        position: Geodetic::from_degrees(pos_deg.0, pos_deg.1, pos_deg.2),
        vel_ned_mps: Vector3::new(10.0, 0.0, -1.0),
        q_nb: quat_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        sigma_pos_ned_m: Vector3::new(1.0, 2.0, 3.0),
        sigma_vel_ned_mps: Vector3::new(0.1, 0.2, 0.3),
        sigma_att_rad: Vector3::new(0.01, 0.02, 0.05),
        omega_b_radps: Vector3::new(0.0, 0.0, 0.1),
    };
    let mut health = Health {
        phase: Phase::Running,
        sigma_pos_horiz_m: 1.0,
        sigma_pos_vert_m: 2.0,
        sigma_vel_horiz_mps: 0.1,
        sigma_att_rad: Vector3::new(0.01, 0.02, 0.05),
        vel_test_ratio: 0.25,
        pos_horiz_test_ratio: 0.125,
        pos_vert_test_ratio: 0.5,
        time_since_gps_fusion_s: 0.5,
        nis: 1.5,
        gps_pos_latency_s: 0.12,
        gps_vel_latency_s: 0.15,
        ..Health::default()
    };
    health.counters.pos_resets = 2;
    health.counters.att_resets = 1;
    health.observability.heading = 0.375;
    health.innovation_matched_accel_noise = 0.25;
    health.outage_sigma_factor = 4.0;
    let cfg = OutputConfig {
        rate_sigma_radps: 0.02,
        max_sigma_h_m: 4.0,
        gps_input_uere_m: 4.0,
        gps_input_satellites: 12,
        gps_input_id: 1,
        ..OutputConfig::default()
    };
    let local = LocalNed::new(origin);
    // Unix time of the estimate: 2026-01-01T00:00:00Z = GPS week 2399,
    // 345 618 000 ms (18 leap seconds).
    let mut ctx = OutputContext {
        origin: &local,
        stack: mavins_link::autopilot::Stack::Px4,
        unix_minus_local_us: Some(1_767_225_600_000_000 - 123_456_789),
        geoid_undulation_m: 48.5,
    };
    let (n, e, d) = ned_small(origin_deg, pos_deg);
    let pos_tol = 1e-3;
    let t = nav.t_us;
    // Pose covariance (x, y, z, roll, pitch, yaw), upper triangle: facing
    // east, the tilt about east (σ 0.02) is roll, about north (0.01) pitch.
    let mut pose_cov = vec![0.0f64; 21];
    pose_cov[0] = 1.0;
    pose_cov[6] = 4.0;
    pose_cov[11] = 9.0;
    pose_cov[15] = 4e-4;
    pose_cov[18] = 1e-4;
    pose_cov[20] = 0.0025;
    // f32 on the wire: one rounding (relative 6e-8) plus 1e-9 for the
    // off-diagonal rounding noise of the rotations.
    let cov_json = |v: &[f64]| {
        Value::Array(
            v.iter()
                .map(|&x| approx(x, 1e-9 + 1.2e-7 * x.abs()))
                .collect(),
        )
    };
    // Velocity covariance in the body frame: body x = east (σ 0.2), body
    // y = −north (σ 0.1), z down (σ 0.3); rates (0.02 rad/s)².
    let mut vel_cov = vec![0.0f64; 21];
    vel_cov[0] = 0.04;
    vel_cov[6] = 0.01;
    vel_cov[11] = 0.09;
    vel_cov[15] = 4e-4;
    vel_cov[18] = 4e-4;
    vel_cov[20] = 4e-4;
    let s2 = std::f64::consts::FRAC_1_SQRT_2;

    let mut f = Frames {
        bytes: Vec::new(),
        expect: Vec::new(),
        seq: 250, // wraps through 255 → 0
    };
    let odom = outputs::build(OutputMode::Odometry, &nav, &health, &ctx, &cfg);
    assert_eq!(odom.len(), 1);
    let odom_fields = json!({
        "time_usec": t,
        "x": approx(n, pos_tol), "y": approx(e, pos_tol), "z": approx(d, pos_tol),
        "q": [approx(s2, 1e-7), approx(0.0, 1e-7), approx(0.0, 1e-7), approx(s2, 1e-7)],
        "vx": approx(0.0, 1e-5), "vy": approx(-10.0, 1e-5), "vz": approx(-1.0, 1e-5),
        "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": approx(0.1, 1e-7),
        "pose_covariance": cov_json(&pose_cov),
        "velocity_covariance": cov_json(&vel_cov),
        "frame_id": en("MAV_FRAME_LOCAL_NED"),
        "child_frame_id": en("MAV_FRAME_BODY_FRD"),
        "reset_counter": 3,
        "estimator_type": en("MAV_ESTIMATOR_TYPE_VIO"),
        "quality": 75,
    });
    f.add(&odom[0], "ODOMETRY", odom_fields.clone());
    // For ArduPilot the same pose, labelled LOCAL_FRD (its receiver takes
    // nothing else).
    ctx.stack = mavins_link::autopilot::Stack::ArduPilot;
    let odom_ap = outputs::build(OutputMode::Odometry, &nav, &health, &ctx, &cfg);
    let mut ap_fields = odom_fields.clone();
    ap_fields["frame_id"] = en("MAV_FRAME_LOCAL_FRD");
    f.add(&odom_ap[0], "ODOMETRY", ap_fields);
    ctx.stack = mavins_link::autopilot::Stack::Px4;

    let vision = outputs::build(OutputMode::Vision, &nav, &health, &ctx, &cfg);
    assert_eq!(vision.len(), 2);
    f.add(
        &vision[0],
        "VISION_POSITION_ESTIMATE",
        json!({
            "usec": t,
            "x": approx(n, pos_tol), "y": approx(e, pos_tol), "z": approx(d, pos_tol),
            "roll": approx(0.0, 1e-7), "pitch": approx(0.0, 1e-7),
            "yaw": approx(std::f64::consts::FRAC_PI_2, 1e-6),
            "covariance": cov_json(&pose_cov),
            "reset_counter": 3,
        }),
    );
    f.add(
        &vision[1],
        "VISION_SPEED_ESTIMATE",
        json!({
            "usec": t, "x": 10.0, "y": 0.0, "z": -1.0,
            "covariance": cov_json(&[0.01, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.09]),
            "reset_counter": 3,
        }),
    );

    let gps = outputs::build(OutputMode::GpsInput, &nav, &health, &ctx, &cfg);
    assert_eq!(gps.len(), 1);
    f.add(
        &gps[0],
        "GPS_INPUT",
        json!({
            "time_usec": t, "gps_id": 1, "ignore_flags": 0,
            "time_week_ms": 345_618_000u32, "time_week": 2399,
            "fix_type": 3, "lat": 470_001_000, "lon": 80_002_000,
            "alt": approx(461.5, 1e-4), "hdop": 0.25, "vdop": 0.5,
            "vn": 10.0, "ve": 0.0, "vd": -1.0,
            "speed_accuracy": approx(0.1, 1e-7), "horiz_accuracy": 1.0, "vert_accuracy": 2.0,
            "satellites_visible": 12, "yaw": 0,
        }),
    );

    for (state, state_name) in [
        (MavState::MAV_STATE_ACTIVE, "MAV_STATE_ACTIVE"),
        (MavState::MAV_STATE_CRITICAL, "MAV_STATE_CRITICAL"),
    ] {
        f.add(
            &outbound::heartbeat(state),
            "HEARTBEAT",
            json!({
                "type": en("MAV_TYPE_ONBOARD_CONTROLLER"),
                "autopilot": en("MAV_AUTOPILOT_INVALID"),
                "base_mode": 0, "custom_mode": 0,
                "system_status": en(state_name),
                "mavlink_version": 3,
            }),
        );
    }

    let status = telemetry::estimator_status(&health, 5_000_000, 10.0, true);
    f.add(
        &outbound::estimator_status(&status),
        "ESTIMATOR_STATUS",
        json!({
            "time_usec": 5_000_000,
            "flags": bits(&["ESTIMATOR_ATTITUDE", "ESTIMATOR_VELOCITY_HORIZ", "ESTIMATOR_VELOCITY_VERT",
                            "ESTIMATOR_POS_HORIZ_REL", "ESTIMATOR_POS_HORIZ_ABS", "ESTIMATOR_POS_VERT_ABS",
                            "ESTIMATOR_PRED_POS_HORIZ_REL", "ESTIMATOR_PRED_POS_HORIZ_ABS",
                            "ESTIMATOR_ACCEL_ERROR"]),
            "vel_ratio": 0.25, "pos_horiz_ratio": 0.125, "pos_vert_ratio": 0.5,
            "mag_ratio": 0.0, "hagl_ratio": 0.0, "tas_ratio": 0.0,
            "pos_horiz_accuracy": 1.0, "pos_vert_accuracy": 2.0,
        }),
    );
    let waiting = Health::default();
    let status = telemetry::estimator_status(&waiting, 1_000, 10.0, false);
    f.add(
        &outbound::estimator_status(&status),
        "ESTIMATOR_STATUS",
        json!({
            "time_usec": 1_000, "flags": bits(&[]),
            "vel_ratio": waiting.vel_test_ratio, "pos_horiz_ratio": waiting.pos_horiz_test_ratio,
            "pos_vert_ratio": waiting.pos_vert_test_ratio,
            "mag_ratio": 0.0, "hagl_ratio": 0.0, "tas_ratio": 0.0,
            "pos_horiz_accuracy": "nan", "pos_vert_accuracy": "nan",
        }),
    );

    // NAMED_VALUE_FLOAT, as the node sends them (named_values → builder).
    let snap = Snapshot {
        now_us: 5_000_000,
        health: &health,
        own_sigma_pos_horiz_m: 0.75,
        gps_age_s: 0.2,
        imu_rate_hz: 250.0,
        gps_rate_hz: 5.0,
        reboots: 1,
        sensor_rejects: 0,
        autopilot_seen: true,
    };
    // Time to a 10 m limit, the growth widened by √κ = 2:
    // 1 + 2 · 0.1 τ + 2 · ½ g 0.02 τ² = 10.
    let a = 2.0 * 0.5 * 9.80665 * 0.02;
    let ttl = (-0.2 + (0.04f64 + 4.0 * a * 9.0).sqrt()) / (2.0 * a);
    let expected_values: [(&str, f64, f64); 19] = [
        ("PHASE", 2.0, 0.0),
        ("GPS_LOSS_S", 0.5, 0.0),
        ("DR", 0.0, 0.0),
        ("SIG_H_M", 1.0, 0.0),
        ("SIG_V_M", 2.0, 0.0),
        ("SIG_VH_MS", 0.1, 1e-7),
        ("HDG_SIG_D", 0.05f64.to_degrees(), 1e-5),
        ("TTL_S", ttl, 1e-5),
        ("NIS", 1.5, 0.0),
        ("LAT_POS_MS", 120.0, 1e-4),
        ("LAT_VEL_MS", 150.0, 1e-4),
        ("IMU_HZ", 250.0, 0.0),
        ("GPS_HZ", 5.0, 0.0),
        ("RESETS", 3.0, 0.0),
        ("REBOOTS", 1.0, 0.0),
        ("OBS_HDG", 0.375, 0.0),
        ("IM_ACC", 0.25, 0.0),
        ("DR_KAPPA", 4.0, 0.0),
        ("SIG_H_OWN", 0.75, 0.0),
    ];
    let values = telemetry::named_values(&snap, 10.0);
    assert_eq!(values.len(), expected_values.len());
    for ((name, value), (want_name, want, tol)) in values.iter().zip(expected_values) {
        assert_eq!(*name, want_name);
        let m = outbound::named_value_float(5_000, name, *value).expect("valid name");
        f.add(
            &m,
            "NAMED_VALUE_FLOAT",
            json!({"time_boot_ms": 5_000, "name": want_name, "value": approx(want, tol.max(1e-9))}),
        );
    }

    f.add(
        &outbound::statustext(MavSeverity::MAV_SEVERITY_WARNING, "INS: GPS lost"),
        "STATUSTEXT",
        json!({"severity": en("MAV_SEVERITY_WARNING"), "text": "INS: GPS lost", "id": 0, "chunk_seq": 0}),
    );
    let long = format!("INS: {}", "0123456789".repeat(6));
    f.add(
        &outbound::statustext(MavSeverity::MAV_SEVERITY_CRITICAL, &long),
        "STATUSTEXT",
        json!({"severity": en("MAV_SEVERITY_CRITICAL"), "text": &long[..50], "id": 0, "chunk_seq": 0}),
    );

    let smi = outbound::set_message_interval(1, 1, 105, MessageInterval::from_hz(250.0))
        .expect("valid id");
    f.add(
        &smi,
        "COMMAND_LONG",
        json!({
            "target_system": 1, "target_component": 1,
            "command": en("MAV_CMD_SET_MESSAGE_INTERVAL"), "confirmation": 0,
            "param1": 105.0, "param2": 4000.0, "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0,
        }),
    );
    let off = outbound::set_message_interval(1, 1, 24, MessageInterval::Disable).expect("id");
    f.add(
        &off,
        "COMMAND_LONG",
        json!({
            "target_system": 1, "target_component": 1,
            "command": en("MAV_CMD_SET_MESSAGE_INTERVAL"), "confirmation": 0,
            "param1": 24.0, "param2": -1.0, "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0,
        }),
    );
    for (stream, name, rate, start) in [
        (
            DataStream::RawSensors,
            "MAV_DATA_STREAM_RAW_SENSORS",
            200u16,
            true,
        ),
        (
            DataStream::ExtendedStatus,
            "MAV_DATA_STREAM_EXTENDED_STATUS",
            5,
            false,
        ),
    ] {
        f.add(
            &outbound::request_data_stream(1, 1, stream, rate, start),
            "REQUEST_DATA_STREAM",
            json!({
                "target_system": 1, "target_component": 1, "req_stream_id": en(name),
                "req_message_rate": rate, "start_stop": u8::from(start),
            }),
        );
    }
    f.add(
        &outbound::timesync_request(123_456_789_000, 1, 1),
        "TIMESYNC",
        json!({"tc1": 0, "ts1": 123_456_789_000i64, "target_system": 1, "target_component": 1}),
    );
    // pymavlink 2.4.50's common.xml lacks TIMESYNC's MAVLink 2 extension
    // fields target_system / target_component (payload bytes 16 and 17, after
    // tc1 and ts1): the script checks those from the raw payload instead.
    f.raw_fields(
        "TIMESYNC",
        &[("target_system", 16, "B"), ("target_component", 17, "B")],
    );
    f.add(
        &outbound::timesync_response(987_654_321_000, 42, 1, 1),
        "TIMESYNC",
        json!({"tc1": 987_654_321_000i64, "ts1": 42, "target_system": 1, "target_component": 1}),
    );
    f.raw_fields(
        "TIMESYNC",
        &[("target_system", 16, "B"), ("target_component", 17, "B")],
    );

    // ArduPlane's steering: the bank target (the roll of q forced, 0xC6 in
    // pymavlink's own flag names) and the altitude-only position target.
    let bank = 30f64.to_radians();
    f.add(
        &mavins_link::plane_guided::bank_target(4321, 1, 1, bank).expect("finite"),
        "SET_ATTITUDE_TARGET",
        json!({
            "time_boot_ms": 4321, "target_system": 1, "target_component": 1,
            "q": [approx((0.5 * bank).cos(), 1e-7), approx((0.5 * bank).sin(), 1e-7), 0.0, 0.0],
            "body_roll_rate": 0.0, "body_pitch_rate": 0.0, "body_yaw_rate": 0.0, "thrust": 0.0,
            "type_mask": bits(&["ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE",
                                "ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE",
                                "ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE",
                                "ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE"]),
        }),
    );
    f.add(
        &mavins_link::plane_guided::altitude_target(4322, 1, 1, 612.5).expect("finite"),
        "SET_POSITION_TARGET_GLOBAL_INT",
        json!({
            "time_boot_ms": 4322, "target_system": 1, "target_component": 1,
            "coordinate_frame": en("MAV_FRAME_GLOBAL_INT"), "alt": 612.5,
            "lat_int": 0, "lon_int": 0, "vx": 0.0, "vy": 0.0, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0,
            "type_mask": bits(&["POSITION_TARGET_TYPEMASK_X_IGNORE", "POSITION_TARGET_TYPEMASK_Y_IGNORE",
                                "POSITION_TARGET_TYPEMASK_VX_IGNORE", "POSITION_TARGET_TYPEMASK_VY_IGNORE",
                                "POSITION_TARGET_TYPEMASK_VZ_IGNORE", "POSITION_TARGET_TYPEMASK_AX_IGNORE",
                                "POSITION_TARGET_TYPEMASK_AY_IGNORE", "POSITION_TARGET_TYPEMASK_AZ_IGNORE",
                                "POSITION_TARGET_TYPEMASK_YAW_IGNORE",
                                "POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE"]),
        }),
    );

    // ArduPlane's speed change: COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED
    // (43000, ardupilotmega), airspeed type, m/s, m/s².
    f.add(
        &mavins_link::plane_guided::airspeed_target(1, 1, 18.5, 1.25).expect("finite"),
        "COMMAND_INT",
        json!({
            "target_system": 1, "target_component": 1,
            "command": en("MAV_CMD_GUIDED_CHANGE_SPEED"), "frame": en("MAV_FRAME_GLOBAL"),
            "param1": 0.0, "param2": 18.5, "param3": 1.25, "param4": 0.0,
            "x": 0, "y": 0, "z": 0.0, "current": 0, "autocontinue": 0,
        }),
    );

    // Signed frames (what a GCS link sends with a key): verified by pymavlink.
    let key_bytes: [u8; 32] = std::array::from_fn(|i| (i as u8).wrapping_mul(7).wrapping_add(3));
    let key = SigningKey::from_bytes(key_bytes);
    let signer = Signer::new(&key, 1);
    f.add_signed(
        &signer,
        &outbound::heartbeat(MavState::MAV_STATE_ACTIVE),
        "HEARTBEAT",
        json!({
            "type": en("MAV_TYPE_ONBOARD_CONTROLLER"), "autopilot": en("MAV_AUTOPILOT_INVALID"),
            "base_mode": 0, "custom_mode": 0, "system_status": en("MAV_STATE_ACTIVE"),
            "mavlink_version": 3,
        }),
    );
    f.add_signed(&signer, &odom[0], "ODOMETRY", odom_fields);
    // Signed with another key: pymavlink must refuse it.
    let stranger = Signer::new(&SigningKey::from_bytes([0xee; 32]), 1);
    let h = f.header();
    let bad = stranger.sign_frame(&h, &outbound::heartbeat(MavState::MAV_STATE_ACTIVE));
    f.push_bytes(&bad, json!({"name": "BAD_SIGNATURE"}));

    let frames = temp("frames.bin");
    let expect = temp("expect.json");
    std::fs::write(&frames, &f.bytes).expect("write frames");
    let doc = json!({
        "key_hex": key_bytes.iter().map(|b| format!("{b:02x}")).collect::<String>(),
        "frames": f.expect,
        "must_cover": ["ODOMETRY", "VISION_POSITION_ESTIMATE", "VISION_SPEED_ESTIMATE", "GPS_INPUT",
                       "HEARTBEAT", "ESTIMATOR_STATUS", "NAMED_VALUE_FLOAT", "STATUSTEXT",
                       "COMMAND_LONG", "REQUEST_DATA_STREAM", "TIMESYNC",
                       "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_GLOBAL_INT", "COMMAND_INT"],
    });
    std::fs::write(&expect, doc.to_string()).expect("write expectations");
    let (ok, out) = python(
        &peer_script("pymavlink_decode.py"),
        &[
            frames.to_str().expect("utf-8 path"),
            expect.to_str().expect("utf-8 path"),
        ],
        Duration::from_secs(60),
    );
    println!("{out}");
    let _ = std::fs::remove_file(&frames);
    let _ = std::fs::remove_file(&expect);
    assert!(ok, "pymavlink check failed:\n{out}");
    assert!(out.contains("pymavlink decode: OK"), "{out}");
}

#[test]
fn pymavlink_gcs_verifies_our_signatures_and_we_reject_bad_ones() {
    if skip() {
        return;
    }
    let key_file = temp("signing.key");
    std::fs::write(
        &key_file,
        "8f3a1c5e7b9d2f4a6c8e0b1d3f5a7c9e2b4d6f8a0c1e3b5d7f9a2c4e6b8d0f1a\n",
    )
    .expect("key file");
    let (ok, out) = python(
        &peer_script("signing_peer.py"),
        &[
            "--onboard",
            BIN,
            "--key-file",
            key_file.to_str().expect("utf-8 path"),
        ],
        Duration::from_secs(90),
    );
    println!("{out}");
    let _ = std::fs::remove_file(&key_file);
    assert!(ok, "signing peer failed:\n{out}");
    assert!(out.contains("signing peer: OK"), "{out}");
}
