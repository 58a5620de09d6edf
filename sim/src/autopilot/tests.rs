//! Sans-I/O tests of the emulated autopilots: GIVEN a scenario and a
//! flavour, WHEN simulated time passes and requests arrive, THEN the
//! messages, rates and answers are the stack's.

// REQUEST_DATA_STREAM's stream ids are deprecated in common.xml; ArduPilot uses them.
#![allow(deprecated)]

use super::*;
use mavins_core::lowpass::Butterworth2;
use mavins_link::autopilot::request_data_stream;
use mavins_link::decode::{self, DecodeOptions, Decoded, RawImuScaling, SourceTime};
use mavins_link::dialect::{MavAutopilot, MavDataStream};
use mavins_link::estimate::odometry;
use mavins_link::outbound::{self, set_message_interval};
use nalgebra::Vector3;

fn scenario(imu_hz: u32) -> Scenario {
    let mut s = match Scenario::builtin("survey") {
        Ok(s) => s,
        Err(e) => panic!("survey: {e}"),
    };
    s.imu.rate_hz = imu_hz;
    s
}

fn peer() -> MavHeader {
    outbound::header(1, outbound::DEFAULT_COMPONENT_ID)
}

/// Runs `ap` over `sim` until simulation time `until_us`, returning every
/// message with the simulation time it was sent at.
fn run_until(ap: &mut Autopilot, sim: &mut Simulation, until_us: u64) -> Vec<(u64, MavMessage)> {
    let mut all = Vec::new();
    let mut out = Vec::new();
    while let Some(ev) = sim.next_event() {
        ap.on_event(&ev, sim, &mut out);
        all.extend(out.drain(..).map(|m| (ev.t_us(), m)));
        if ev.t_us() >= until_us {
            break;
        }
    }
    all
}

fn count(msgs: &[(u64, MavMessage)], name: &str, from_us: u64) -> usize {
    msgs.iter()
        .filter(|(t, m)| *t >= from_us && message_name(m) == name)
        .count()
}

fn message_name(m: &MavMessage) -> &'static str {
    match m {
        MavMessage::HEARTBEAT(_) => "HEARTBEAT",
        MavMessage::HIGHRES_IMU(_) => "HIGHRES_IMU",
        MavMessage::ATTITUDE(_) => "ATTITUDE",
        MavMessage::GPS_RAW_INT(_) => "GPS_RAW_INT",
        MavMessage::SYSTEM_TIME(_) => "SYSTEM_TIME",
        MavMessage::TIMESYNC(_) => "TIMESYNC",
        MavMessage::RAW_IMU(_) => "RAW_IMU",
        MavMessage::SCALED_IMU(_) => "SCALED_IMU",
        MavMessage::SCALED_IMU2(_) => "SCALED_IMU2",
        MavMessage::SIMSTATE(_) => "SIMSTATE",
        MavMessage::EKF_STATUS_REPORT(_) => "EKF_STATUS_REPORT",
        MavMessage::COMMAND_ACK(_) => "COMMAND_ACK",
        _ => "other",
    }
}

fn setup(flavour: Flavour, imu_hz: u32) -> (Autopilot, Simulation) {
    let s = scenario(imu_hz);
    let sim = match Simulation::new(&s, 3) {
        Ok(sim) => sim,
        Err(e) => panic!("{e}"),
    };
    (Autopilot::new(AutopilotConfig::new(flavour), &s), sim)
}

#[test]
fn px4_streams_its_onboard_defaults() {
    // GIVEN PX4 on a 200 Hz IMU, WHEN 10 s pass
    let (mut ap, mut sim) = setup(Flavour::Px4, 200);
    let msgs = run_until(&mut ap, &mut sim, 11_000_000);
    // THEN (counted over [1 s, 11 s)) the onboard-link defaults.
    let n = |name| count(&msgs, name, 1_000_000) as f64 / 10.0;
    assert!(
        (n("HIGHRES_IMU") - 50.0).abs() <= 0.15,
        "{}",
        n("HIGHRES_IMU")
    );
    assert!((n("ATTITUDE") - 100.0).abs() <= 0.15);
    assert!((n("HEARTBEAT") - 1.0).abs() <= 0.15);
    assert!((n("SYSTEM_TIME") - 1.0).abs() <= 0.15);
    assert!((n("TIMESYNC") - 10.0).abs() <= 0.15);
    assert!(
        (n("GPS_RAW_INT") - 5.0).abs() <= 0.2,
        "{}",
        n("GPS_RAW_INT")
    );
    assert_eq!(count(&msgs, "RAW_IMU", 0), 0);
    // HEARTBEAT says PX4; HIGHRES_IMU carries the simulated sample at its
    // own time, µs since boot (boot = simulation + 10 s).
    let hb = msgs.iter().find_map(|(_, m)| match m {
        MavMessage::HEARTBEAT(h) => Some(h.clone()),
        _ => None,
    });
    assert_eq!(
        hb.map(|h| h.autopilot),
        Some(MavAutopilot::MAV_AUTOPILOT_PX4)
    );
    let imu = msgs.iter().find_map(|(t, m)| match m {
        MavMessage::HIGHRES_IMU(h) => Some((*t, h.clone())),
        _ => None,
    });
    let Some((t, h)) = imu else {
        panic!("no HIGHRES_IMU")
    };
    assert_eq!(h.time_usec, t + 10_000_000);
    // GPS_RAW_INT: each fix once, at its arrival, µs resolution.
    let gps_times: Vec<u64> = msgs
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::GPS_RAW_INT(g) => Some((*t, g.time_usec)),
            _ => None,
        })
        .map(|(t, tu)| {
            assert_eq!(tu, t + 10_000_000);
            tu
        })
        .collect();
    assert!(gps_times.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn px4_highres_imu_sits_on_the_imu_grid() {
    // GIVEN PX4 SITL's 250 Hz IMU (4 ms grid)
    for (ask_hz, expect_hz) in [
        (200.0, 125.0),
        (250.0, 250.0),
        (1000.0, 250.0),
        (100.0, 100.0),
    ] {
        let (mut ap, mut sim) = setup(Flavour::Px4, 250);
        let mut out = Vec::new();
        let m = set_message_interval(1, 1, 105, outbound::MessageInterval::from_hz(ask_hz))
            .unwrap_or_else(|e| panic!("{e}"));
        // WHEN asked for `ask_hz`
        ap.on_message(&peer(), &m, 0, &mut sim, &mut out);
        // THEN it ACKs ACCEPTED
        assert!(matches!(&out[..], [MavMessage::COMMAND_ACK(a)]
            if a.result == MavResult::MAV_RESULT_ACCEPTED && a.target_component == 191));
        let msgs = run_until(&mut ap, &mut sim, 6_000_000);
        // AND delivers `expect_hz` (see streams.rs for why 200 → 125).
        let rate = count(&msgs, "HIGHRES_IMU", 1_000_000) as f64 / 5.0;
        assert!((rate - expect_hz).abs() <= 0.4, "ask {ask_hz}: {rate} Hz");
    }
}

#[test]
fn ardupilot_is_silent_until_asked() {
    // GIVEN ArduPilot, WHEN nothing is asked for 5 s, THEN only HEARTBEAT.
    let (mut ap, mut sim) = setup(Flavour::ArduPilot, 200);
    let msgs = run_until(&mut ap, &mut sim, 5_000_000);
    assert!(msgs.iter().all(|(_, m)| message_name(m) == "HEARTBEAT"));
    assert_eq!(msgs.len(), 6); // at 0, 1, …, 5 s
                               // WHEN RAW_SENSORS is asked at 50 Hz and EXTENDED_STATUS at 10 Hz
    let mut out = Vec::new();
    for (stream, hz) in [
        (MavDataStream::MAV_DATA_STREAM_RAW_SENSORS, 50),
        (MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 10),
        (MavDataStream::MAV_DATA_STREAM_EXTRA1, 4),
        (MavDataStream::MAV_DATA_STREAM_EXTRA3, 2),
    ] {
        ap.on_message(
            &peer(),
            &request_data_stream(1, 1, stream, hz, true),
            5_000_000,
            &mut sim,
            &mut out,
        );
    }
    // (REQUEST_DATA_STREAM has no answer)
    assert!(out.is_empty());
    let msgs = run_until(&mut ap, &mut sim, 15_000_000);
    let n = |name| count(&msgs, name, 5_000_001) as f64 / 10.0;
    assert!((n("RAW_IMU") - 50.0).abs() <= 0.2, "{}", n("RAW_IMU"));
    assert!((n("SCALED_IMU2") - 50.0).abs() <= 0.2);
    assert_eq!(n("SCALED_IMU"), 0.0);
    assert!((n("GPS_RAW_INT") - 10.0).abs() <= 0.2);
    assert!((n("ATTITUDE") - 4.0).abs() <= 0.2);
    assert!((n("SIMSTATE") - 4.0).abs() <= 0.2);
    assert!((n("SYSTEM_TIME") - 2.0).abs() <= 0.2);
    assert!((n("EKF_STATUS_REPORT") - 2.0).abs() <= 0.2);
    // GPS_RAW_INT at 10 Hz from a 5 Hz receiver: each fix twice, same time_usec (ms).
    let times: Vec<u64> = msgs
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::GPS_RAW_INT(g) => Some(g.time_usec),
            _ => None,
        })
        .collect();
    let repeats = times.windows(2).filter(|w| w[0] == w[1]).count();
    assert!(
        repeats * 10 >= times.len() * 4,
        "{repeats} of {}",
        times.len()
    );
    assert!(times.iter().all(|t| t % 1000 == 0));
    // RAW_IMU decodes (ArduPilot scaling) to the simulated sample within a count.
    let opts = DecodeOptions {
        raw_imu: RawImuScaling::ArduPilot,
        ..DecodeOptions::default()
    };
    let raw = msgs.iter().find_map(|(t, m)| match m {
        MavMessage::RAW_IMU(_) => Some((*t, m.clone())),
        _ => None,
    });
    let Some((t, raw)) = raw else {
        panic!("no RAW_IMU")
    };
    let Some(Ok(Decoded::Imu(d))) = decode::decode(&raw, &opts) else {
        panic!("RAW_IMU does not decode")
    };
    assert_eq!(d.time, SourceTime::Usec(t + 10_000_000));
    // The sample it carries is the simulated one through ArduCopter's
    // 20 / 20 Hz filter (`the_autopilots_stream_their_imu_late_by_what_they_do_to_it`).
    let Some(s) = ap.last_imu.filter(|s| s.t_us == t).or_else(|| {
        let mut sim2 = match Simulation::new(&scenario(200), 3) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        let mut g = Butterworth2::new(200.0, 20.0).ok()?;
        let mut a = Butterworth2::new(200.0, 20.0).ok()?;
        std::iter::from_fn(|| sim2.next_event()).find_map(|e| match e {
            SimEvent::Imu(mut s) => {
                s.gyro_radps = g.apply(&s.gyro_radps);
                s.accel_mps2 = a.apply(&s.accel_mps2);
                (s.t_us == t).then_some(s)
            }
            _ => None,
        })
    }) else {
        panic!("no sample at {t}")
    };
    assert!((d.gyro_radps - s.gyro_radps).abs().max() <= 1e-3);
    assert!((d.accel_mps2 - s.accel_mps2).abs().max() <= decode::MILLI_G_MPS2);
}

/// The lag of `late` behind `early` (both on one time grid), s: the shift
/// of `early`, linearly interpolated, that fits `late` best in least
/// squares (every fourth sample of `late`), searched in 0.25 ms steps over
/// 0–40 ms.
fn lag_s(early: &[(u64, f64)], late: &[(u64, f64)]) -> f64 {
    let at = |t_us: f64| -> Option<f64> {
        let k = early.partition_point(|(t, _)| (*t as f64) <= t_us);
        let (a, b) = (early.get(k.checked_sub(1)?)?, early.get(k)?);
        let w = (t_us - a.0 as f64) / (b.0 - a.0) as f64;
        Some(a.1 + (b.1 - a.1) * w)
    };
    let cost = |shift_us: f64| -> f64 {
        late.iter()
            .step_by(4)
            .filter_map(|(t, y)| at(*t as f64 - shift_us).map(|x| (y - x).powi(2)))
            .sum()
    };
    (0..=160)
        .map(|k| f64::from(k) * 250.0)
        .min_by(|a, b| cost(*a).total_cmp(&cost(*b)))
        .unwrap_or(f64::NAN)
        * 1e-6
}

#[test]
fn the_autopilots_stream_their_imu_late_by_what_they_do_to_it() {
    // GIVEN the survey's take-off, yaw turns and first acceleration on a
    // noiseless 400 Hz IMU (ArduCopter's loop; noise would pull the fit
    // towards half-sample shifts, where interpolation averages it down),
    // seen by ArduPilot with its default filter, by ArduPilot with none,
    // by PX4, and by ArduPilot with per-motor harmonic notches on the gyro
    let mut sc = scenario(400);
    sc.imu.grade = crate::scenario::Grade::Perfect;
    let mut sims: Vec<Simulation> = (0..4)
        .map(|_| Simulation::new(&sc, 3).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    let mut unfiltered = AutopilotConfig::new(Flavour::ArduPilot);
    unfiltered.imu_lowpass = Some(ImuLowPass::NONE);
    let notch =
        mavins_core::notch::HarmonicNotch::from_ardupilot_params(50.0, 25.0, 40.0, 3, 2, 3, 4);
    let mut notched = AutopilotConfig::new(Flavour::ArduPilot);
    notched.gyro_notch = Some(notch);
    let mut aps = [
        Autopilot::new(AutopilotConfig::new(Flavour::ArduPilot), &sc),
        Autopilot::new(unfiltered, &sc),
        Autopilot::new(AutopilotConfig::new(Flavour::Px4), &sc),
        Autopilot::new(notched, &sc),
    ];
    // WHEN 60 s pass, the samples they stream kept beside the simulated ones
    let mut raw: Vec<(u64, ImuSample)> = Vec::new();
    let mut streamed: [Vec<(u64, ImuSample)>; 4] = Default::default();
    let mut out = Vec::new();
    for ((ap, sim), sink) in aps.iter_mut().zip(&mut sims).zip(&mut streamed) {
        let first = raw.is_empty();
        while let Some(ev) = sim.next_event() {
            if ev.t_us() > 60_000_000 {
                break;
            }
            ap.on_event(&ev, sim, &mut out);
            out.clear();
            if let (SimEvent::Imu(s), Some(l)) = (&ev, ap.last_imu) {
                if first {
                    raw.push((s.t_us, *s));
                }
                sink.push((s.t_us, l));
            }
        }
    }
    // THEN ArduPilot's gyro z (the yaw turns) and accelerometer x (the
    // acceleration) lag the sample by the two-pole Butterworth's delay at
    // DC, √2 / (2π · 20 Hz) = 11.25 ms; unfiltered it does not lag; PX4's
    // mean over one 2.5 ms sample interval lags half of it, 1.25 ms; the
    // notches delay the gyro alone by their DC group delay (≈ 11 ms at
    // the backend's 1.2 kHz).
    let notch_s = notch.delay_s(1200.0);
    let want_s = 2f64.sqrt() / (2.0 * std::f64::consts::PI * 20.0);
    let series = |v: &[(u64, ImuSample)], f: fn(&ImuSample) -> f64| -> Vec<(u64, f64)> {
        v.iter().map(|(t, s)| (*t, f(s))).collect()
    };
    let gz = |s: &ImuSample| s.gyro_radps.z;
    let ax = |s: &ImuSample| s.accel_mps2.x;
    for (i, name) in [
        "ArduPilot",
        "ArduPilot unfiltered",
        "PX4",
        "ArduPilot, per-motor notches",
    ]
    .iter()
    .enumerate()
    {
        let lag_g = lag_s(&series(&raw, gz), &series(&streamed[i], gz));
        let lag_a = lag_s(&series(&raw, ax), &series(&streamed[i], ax));
        println!(
            "{name}: gyro z lags {:.2} ms, accel x {:.2} ms",
            lag_g * 1e3,
            lag_a * 1e3
        );
        // The digital filter at 400 Hz delays 11.16 ms, not the analogue
        // 11.25; the others are on the fit's 0.25 ms grid.
        let (want, tol) = [
            (want_s, 1e-3),
            (0.0, 0.2e-3),
            (1.25e-3, 0.2e-3),
            (want_s, 1e-3),
        ][i];
        let want_g = want + if i == 3 { notch_s } else { 0.0 };
        assert!((lag_g - want_g).abs() < tol && (lag_a - want).abs() < tol);
    }
}

#[test]
fn ardupilot_answers_reads_of_its_imu_filter_cutoffs_and_px4_of_its_integration_rate() {
    use mavins_link::params::{decode_param_value, param_request_read, ParamEncoding};
    // GIVEN ArduCopter with its defaults, ArduPilot with tuned filters, and PX4
    let sc = scenario(400);
    let mut tuned = AutopilotConfig::new(Flavour::ArduPilot);
    tuned.imu_lowpass = Some(ImuLowPass {
        gyro_hz: 80.0,
        accel_hz: 10.0,
    });
    for (cfg, want) in [
        (AutopilotConfig::new(Flavour::ArduPilot), Some((20.0, 20.0))),
        (tuned, Some((80.0, 10.0))),
        (AutopilotConfig::new(Flavour::Px4), None),
    ] {
        let mut sim = Simulation::new(&sc, 3).unwrap_or_else(|e| panic!("{e}"));
        let mut ap = Autopilot::new(cfg, &sc);
        // WHEN the companion reads INS_GYRO_FILTER, INS_ACCEL_FILTER and an
        // unknown name
        let mut answers = Vec::new();
        for name in ["INS_GYRO_FILTER", "INS_ACCEL_FILTER", "INS_NOTHING"] {
            let req = param_request_read(1, 1, name).expect("valid");
            let mut out = Vec::new();
            ap.on_message(&peer(), &req, 1_000_000, &mut sim, &mut out);
            answers.push(out.iter().find_map(decode_param_value).map(|p| p.value));
        }
        // THEN ArduPilot answers the two with its cutoffs and ignores the
        // third; PX4 answers none
        println!("{:?}: {answers:?}", cfg.flavour);
        let want: Vec<Option<f32>> = match want {
            Some((g, a)) => vec![Some(g), Some(a), None],
            None => vec![None; 3],
        };
        assert_eq!(answers, want);
        // AND PX4 alone answers IMU_INTEG_RATE: the IMU's 400 Hz, an INT32
        // in PX4's bytewise encoding
        let req = param_request_read(1, 1, "IMU_INTEG_RATE").expect("valid");
        let mut out = Vec::new();
        ap.on_message(&peer(), &req, 1_000_000, &mut sim, &mut out);
        let rate = out.iter().find_map(decode_param_value);
        match cfg.flavour {
            Flavour::Px4 => {
                let p = rate.expect("answered");
                assert_eq!(p.number(ParamEncoding::Bytewise), Some(400.0));
            }
            Flavour::ArduPilot => assert_eq!(rate, None),
        }
    }
}

/// GIVEN ArduPilot as shipped and with per-motor harmonic notches WHEN the
/// companion reads the notches' parameters THEN both answer ENABLE, and
/// the details only while the notch is on (ArduPilot hides them while off),
/// as `mavins-onboard` rebuilds the same notch from them.
#[test]
fn ardupilot_answers_its_harmonic_notch_only_while_it_is_on() {
    use mavins_link::params::{decode_param_value, param_request_read};
    let sc = scenario(400);
    let notch =
        mavins_core::notch::HarmonicNotch::from_ardupilot_params(50.0, 25.0, 40.0, 3, 2, 3, 4);
    let mut notched = AutopilotConfig::new(Flavour::ArduPilot);
    notched.gyro_notch = Some(notch);
    let names = [
        "INS_HNTCH_ENABLE",
        "INS_HNTC2_ENABLE",
        "INS_HNTCH_FREQ",
        "INS_HNTCH_BW",
        "INS_HNTCH_ATT",
        "INS_HNTCH_HMNCS",
        "INS_HNTCH_OPTS",
        "INS_HNTCH_MODE",
    ];
    for (cfg, want) in [
        (
            AutopilotConfig::new(Flavour::ArduPilot),
            vec![Some(0.0), Some(0.0), None, None, None, None, None, None],
        ),
        (
            notched,
            [1.0, 0.0, 50.0, 25.0, 40.0, 3.0, 2.0, 3.0]
                .map(Some)
                .to_vec(),
        ),
    ] {
        let mut sim = Simulation::new(&sc, 3).unwrap_or_else(|e| panic!("{e}"));
        let mut ap = Autopilot::new(cfg, &sc);
        let answers: Vec<Option<f32>> = names
            .iter()
            .map(|name| {
                let req = param_request_read(1, 1, name).expect("valid");
                let mut out = Vec::new();
                ap.on_message(&peer(), &req, 1_000_000, &mut sim, &mut out);
                out.iter().find_map(decode_param_value).map(|p| p.value)
            })
            .collect();
        println!("{answers:?}");
        let want: Vec<Option<f32>> = want.iter().map(|v| v.map(|x| x as f32)).collect();
        assert_eq!(answers, want);
    }
    // The parameters rebuild the notch (a quad: four motors).
    let rebuilt = mavins_core::notch::HarmonicNotch::from_ardupilot_params(
        50.0,
        25.0,
        40.0,
        3,
        notch::ardupilot_notch_opts(&notch),
        3,
        4,
    );
    assert_eq!(rebuilt, notch);
}

#[test]
fn ardupilot_set_message_interval_and_cap() {
    let (mut ap, mut sim) = setup(Flavour::ArduPilot, 400);
    let mut out = Vec::new();
    for (id, hz) in [(26u32, 400.0), (27, 100.0)] {
        let m = set_message_interval(1, 1, id, outbound::MessageInterval::from_hz(hz))
            .unwrap_or_else(|e| panic!("{e}"));
        ap.on_message(&peer(), &m, 0, &mut sim, &mut out);
    }
    // HIGHRES_IMU: not an ArduPilot stream here → DENIED.
    let m = set_message_interval(1, 1, 105, outbound::MessageInterval::from_hz(50.0))
        .unwrap_or_else(|e| panic!("{e}"));
    ap.on_message(&peer(), &m, 0, &mut sim, &mut out);
    let results: Vec<MavResult> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        })
        .collect();
    assert_eq!(
        results,
        [
            MavResult::MAV_RESULT_ACCEPTED,
            MavResult::MAV_RESULT_ACCEPTED,
            MavResult::MAV_RESULT_DENIED
        ]
    );
    let msgs = run_until(&mut ap, &mut sim, 5_000_000);
    let n = |name| count(&msgs, name, 1_000_000) as f64 / 4.0;
    // 400 Hz asked on a 400 Hz IMU: ArduPilot delivers 200 Hz.
    assert!(
        (n("SCALED_IMU") - 200.0).abs() <= 0.5,
        "{}",
        n("SCALED_IMU")
    );
    assert!((n("RAW_IMU") - 100.0).abs() <= 0.5);
    // Disable again.
    let m = set_message_interval(1, 1, 26, outbound::MessageInterval::Disable)
        .unwrap_or_else(|e| panic!("{e}"));
    ap.on_message(&peer(), &m, 5_000_000, &mut sim, &mut out);
    let msgs = run_until(&mut ap, &mut sim, 6_000_000);
    assert_eq!(count(&msgs, "SCALED_IMU", 5_000_100), 0);
}

#[test]
fn timesync_and_request_message_are_answered() {
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let (mut ap, mut sim) = setup(flavour, 200);
        run_until(&mut ap, &mut sim, 2_000_000);
        let mut out = Vec::new();
        ap.on_message(
            &peer(),
            &ap::timesync(0, 123_456, 1, 1),
            2_000_000,
            &mut sim,
            &mut out,
        );
        assert_eq!(
            out.pop(),
            Some(ap::timesync(12_000_000_000, 123_456, 1, 191))
        );
        // An answer to PX4's own request is not answered again.
        ap.on_message(
            &peer(),
            &ap::timesync(5, 6, 1, 1),
            2_000_000,
            &mut sim,
            &mut out,
        );
        assert!(out.is_empty());
        ap.on_message(
            &peer(),
            &ap::request_message(1, 1, 2),
            2_000_000,
            &mut sim,
            &mut out,
        );
        assert!(
            matches!(&out[..], [MavMessage::COMMAND_ACK(a), MavMessage::SYSTEM_TIME(t)]
            if a.result == MavResult::MAV_RESULT_ACCEPTED && t.time_boot_ms == 12_000)
        );
        out.clear();
        // (ARM_DISARM, once the example here, is emulated now: guided tests.)
        let calibrate = mavins_link::dialect::COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_PREFLIGHT_CALIBRATION,
            ..Default::default()
        };
        ap.on_message(
            &peer(),
            &MavMessage::COMMAND_LONG(calibrate),
            2_000_000,
            &mut sim,
            &mut out,
        );
        assert!(matches!(&out[..], [MavMessage::COMMAND_ACK(a)]
            if a.result == MavResult::MAV_RESULT_UNSUPPORTED));
    }
}

#[test]
fn estimates_from_truth_score_zero_and_offsets_score_the_offset() {
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let (mut ap, mut sim) = setup(flavour, 200);
        let origin = scenario(200).origin_geodetic();
        let frame = mavins_core::geodesy::LocalNed::new(origin);
        let mut out = Vec::new();
        for k in 1..=20u64 {
            let t = k * 1_000_000;
            run_until(&mut ap, &mut sim, t);
            let truth = sim.truth_at(t);
            let p = frame.geodetic_to_ned(&truth.position);
            let offset = if k > 10 {
                Vector3::new(10.0, 0.0, 0.0)
            } else {
                Vector3::zeros()
            };
            let m = odometry(
                flavour.stack(),
                t + 10_000_000,
                &(p + offset),
                &truth.q_nb,
                &truth.vel_ned_mps,
                100,
            );
            ap.on_message(&peer(), &m, t, &mut sim, &mut out);
        }
        let s = ap.score();
        assert_eq!((s.received, s.rejected, s.timed_by_arrival), (20, 0, 0));
        // f32 positions: sub-millimetre at survey distances.
        assert!(
            (s.horizontal_m.max() - 10.0).abs() < 1e-3,
            "{}",
            s.one_line()
        );
        assert!((s.horizontal_m.rms() - 50f64.sqrt()).abs() < 1e-3);
        assert!(s.vertical_m.max() < 1e-3);
        assert!(s.attitude_deg.max() < 1e-4);
    }
}

#[test]
fn output_is_a_function_of_seed_and_request_times() {
    // GIVEN the same seed and the same request at the same simulation time
    let once = |flavour| {
        let (mut ap, mut sim) = setup(flavour, 200);
        let mut msgs = run_until(&mut ap, &mut sim, 2_000_000);
        let mut out = Vec::new();
        let m = set_message_interval(1, 1, 27, outbound::MessageInterval::from_hz(100.0))
            .unwrap_or_else(|e| panic!("{e}"));
        ap.on_message(&peer(), &m, 2_000_000, &mut sim, &mut out);
        msgs.extend(out.into_iter().map(|m| (2_000_000, m)));
        msgs.extend(run_until(&mut ap, &mut sim, 6_000_000));
        msgs
    };
    // THEN the messages are identical, bit for bit
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let (a, b) = (once(flavour), once(flavour));
        assert!(a.len() > 300, "{flavour}: {}", a.len());
        assert!(a == b, "{flavour}: runs differ");
    }
}

/// GIVEN PX4 subtracting EKF2's bias estimates from HIGHRES_IMU, EKF2
/// converging from zero at boot (10 s before the simulation's start) with
/// τ = 5 s WHEN samples are streamed THEN what is subtracted (the interval
/// mean of the simulated samples minus the streamed value), gyro and
/// accelerometer, is the true effective bias times 1 − e^(−10 s / τ) at the
/// second sample (the first with one before it) and the bias itself a
/// minute later; without the model, or on ArduPilot, nothing is subtracted.
#[test]
fn px4_subtracts_ekf2s_bias_estimates_as_they_converge() {
    let sc = scenario(200);
    for (flavour, tau) in [
        (Flavour::Px4, Some(5.0)),
        (Flavour::Px4, None),
        (Flavour::ArduPilot, Some(5.0)),
    ] {
        let mut cfg = AutopilotConfig::new(flavour);
        cfg.ekf2_bias_tau_s = tau;
        cfg.imu_lowpass = Some(ImuLowPass::NONE);
        let px4 = flavour == Flavour::Px4;
        let mut ap = Autopilot::new(cfg, &sc);
        let mut sim = Simulation::new(&sc, 3).unwrap_or_else(|e| panic!("{e}"));
        let mut out = Vec::new();
        let mut prev: Option<ImuSample> = None;
        let mut checked = 0;
        while let Some(ev) = sim.next_event() {
            if ev.t_us() > 61_000_000 {
                break;
            }
            ap.on_event(&ev, &mut sim, &mut out);
            out.clear();
            let SimEvent::Imu(s) = ev else { continue };
            let (Some(l), Some(p)) = (ap.last_imu, prev) else {
                prev = Some(s);
                continue;
            };
            prev = Some(s);
            // PX4 streams the interval mean, ArduPilot (unfiltered here) the
            // sample itself.
            let (mean_g, mean_a) = if px4 {
                (
                    (p.gyro_radps + s.gyro_radps) * 0.5,
                    (p.accel_mps2 + s.accel_mps2) * 0.5,
                )
            } else {
                (s.gyro_radps, s.accel_mps2)
            };
            let sub_g = mean_g - l.gyro_radps;
            let sub_a = mean_a - l.accel_mps2;
            let e = sim.sensor_errors();
            let k = match (px4.then_some(tau).flatten(), s.t_us) {
                (None, 5_000 | 60_000_000) => 0.0,
                (Some(t), 5_000) => 1.0 - (-10.0f64 / t).exp(),
                (Some(_), 60_000_000) => 1.0,
                _ => continue,
            };
            let (want_g, want_a) = (e.gyro_bias_radps * k, e.accel_bias_mps2 * k);
            println!(
                "{flavour:?} τ {tau:?}, t {} s: gyro subtracted {:?}, want {:?}; accel {:?}, want {:?}",
                s.t_us as f64 * 1e-6,
                sub_g.as_slice(),
                want_g.as_slice(),
                sub_a.as_slice(),
                want_a.as_slice()
            );
            assert!((sub_g - want_g).amax() < 0.03 * e.gyro_bias_radps.amax() + 1e-5);
            assert!((sub_a - want_a).amax() < 0.03 * e.accel_bias_mps2.amax() + 1e-4);
            checked += 1;
        }
        assert!(checked >= 2, "{checked}");
    }
}

/// GIVEN either flavour WHEN AUTOPILOT_VERSION is asked for
/// (MAV_CMD_REQUEST_MESSAGE 148) THEN it is ACKed and sent with the
/// configured firmware version (the default, then 1.13.3 as configured).
#[test]
fn autopilot_version_answers_with_the_configured_firmware() {
    use mavins_link::firmware::{decode_autopilot_version, FirmwareVersion};
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        for version in [None, Some(FirmwareVersion::release(1, 13, 3))] {
            let s = scenario(200);
            let Ok(mut sim) = Simulation::new(&s, 3) else {
                panic!("simulation")
            };
            let mut cfg = AutopilotConfig::new(flavour);
            let expected = version.unwrap_or(cfg.firmware);
            if let Some(v) = version {
                cfg.firmware = v;
            }
            let mut ap = Autopilot::new(cfg, &s);
            let ask = mavins_link::autopilot::request_message(1, 1, 148);
            let mut out = Vec::new();
            ap.on_message(&peer(), &ask, 1_000_000, &mut sim, &mut out);
            assert!(
                matches!(&out[0], MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED),
                "{out:?}"
            );
            let got: Vec<_> = out.iter().filter_map(decode_autopilot_version).collect();
            assert_eq!(got, [Some(expected)], "{flavour:?}");
        }
    }
}
