use super::*;

const MINIMAL: &str = r#"
name = "t"
vehicle = "multirotor"

[origin]
lat_deg = 47.0
lon_deg = 8.0
h_m = 400.0

[imu]
rate_hz = 200

[[segment]]
kind = "hover"
duration_s = 5.0
"#;

/// Loads `text`, expects an error and returns its message.
fn error_of(text: &str) -> ScenarioError {
    let e = Scenario::from_toml_str(text, "test.toml").expect_err("must be rejected");
    println!("{e}");
    e
}

#[test]
fn given_the_builtins_when_loaded_then_all_build() {
    for name in BUILTIN_NAMES {
        let s = Scenario::builtin(name).expect("built-in loads");
        let t = s.trajectory().expect("builds");
        println!(
            "{name}: {} segments, {:.1} s, vehicle {}",
            s.segments.len(),
            t.duration_s(),
            s.vehicle.name()
        );
        assert_eq!(s.name, name);
        assert_eq!(s.segment_lines.len(), s.segments.len());
        assert!(s.segment_lines.iter().all(|&l| l > 0));
    }
    let survey = Scenario::builtin("survey").expect("loads");
    let t = survey.trajectory().expect("builds");
    assert!(t.duration_s() >= 600.0, "survey is {} s", t.duration_s());
}

#[test]
fn given_a_minimal_file_when_loaded_then_defaults_apply() {
    let s = Scenario::from_toml_str(MINIMAL, "min.toml").expect("loads");
    assert_eq!(s.gps, GpsConfig::default());
    assert_eq!(s.imu.grade, Grade::Consumer);
    assert!(s.baro.is_none());
    assert_eq!(s.segment_lines, vec![13]);
    assert_eq!(s.gps.latency_pos_s, 0.120);
    assert_eq!(s.gps.latency_vel_s, 0.200);
}

#[test]
fn given_an_unknown_field_when_loaded_then_the_error_names_it_and_its_line() {
    let text = MINIMAL.replace("rate_hz = 200", "rate_hz = 200\nsample_rate = 3");
    match error_of(&text) {
        ScenarioError::Parse { line, message, .. } => {
            assert_eq!(line, 12);
            assert!(message.contains("sample_rate"), "{message}");
        }
        e => panic!("{e:?}"),
    }
    // Unknown fields inside a segment, too.
    let text = MINIMAL.replace("duration_s = 5.0", "duration_s = 5.0\nspeed = 3.0");
    match error_of(&text) {
        ScenarioError::Parse { line, message, .. } => {
            assert!(message.contains("speed"), "{message}");
            assert!((13..=17).contains(&line), "line {line}");
        }
        e => panic!("{e:?}"),
    }
}

#[test]
fn given_a_wrong_type_when_loaded_then_the_error_gives_the_line_and_the_field() {
    let text = MINIMAL.replace("rate_hz = 200", "rate_hz = \"fast\"");
    let e = error_of(&text);
    let ScenarioError::Parse {
        line, line_text, ..
    } = &e
    else {
        panic!("{e:?}")
    };
    assert_eq!(*line, 11);
    assert!(line_text.contains("rate_hz"));
    assert!(e.to_string().contains("test.toml:11:"), "{e}");
}

#[test]
fn given_out_of_range_rates_when_loaded_then_the_error_names_the_field_and_range() {
    let e = error_of(&MINIMAL.replace("rate_hz = 200", "rate_hz = 5"));
    let s = e.to_string();
    assert!(
        s.contains("imu.rate_hz = 5") && s.contains("100 to 1000") && s.contains(":11:"),
        "{s}"
    );
    let e = error_of(&MINIMAL.replace("[[segment]]", "[gps]\nrate_hz = 50\n\n[[segment]]"));
    let s = e.to_string();
    assert!(
        s.contains("gps.rate_hz = 50") && s.contains("1 to 10") && s.contains(":14:"),
        "{s}"
    );
    let e = error_of(&MINIMAL.replace("[[segment]]", "[gps]\nlatency_vel_s = -0.2\n\n[[segment]]"));
    assert!(e.to_string().contains("gps.latency_vel_s = -0.2"), "{e}");
}

#[test]
fn given_an_unflyable_segment_when_loaded_then_the_error_names_segment_and_line() {
    let text =
        format!("{MINIMAL}\n[[segment]]\nkind = \"turn\"\nangle_deg = 90.0\nrate_dps = 10.0\n");
    match error_of(&text) {
        ScenarioError::Trajectory { line, error, .. } => {
            assert_eq!(line, 17);
            assert!(error.to_string().contains("segment 1 (turn)"), "{error}");
        }
        e => panic!("{e:?}"),
    }
    let e = error_of(&MINIMAL.replace("\"hover\"", "\"loop_the_loop\""));
    assert!(e.to_string().contains("loop_the_loop"), "{e}");
    let e = error_of(&MINIMAL.replace("duration_s = 5.0", ""));
    assert!(e.to_string().contains("duration_s"), "{e}");
}

#[test]
fn given_an_unknown_scenario_name_when_loaded_then_the_known_names_are_listed() {
    let e = Scenario::load("survy").expect_err("unknown");
    println!("{e}");
    let s = e.to_string();
    for name in BUILTIN_NAMES {
        assert!(s.contains(name), "{s}");
    }
    assert!(matches!(
        Scenario::builtin("nope"),
        Err(ScenarioError::UnknownScenario { .. })
    ));
    let e = Scenario::from_file(Path::new("/nonexistent/x.toml")).expect_err("io");
    assert!(matches!(e, ScenarioError::Io { .. }), "{e}");
}

#[test]
fn given_garbage_when_loaded_then_an_error_not_a_panic() {
    for text in [
        "",
        "=",
        "[[[",
        "name = 3",
        "\u{0}\u{1}",
        "vehicle = \"boat\"",
        &MINIMAL[..60],
    ] {
        assert!(Scenario::from_toml_str(text, "g.toml").is_err());
    }
}

/// GIVEN the documented calibration flights (their figure-eights with
/// `gap_s`) WHEN written as scenario `[[segment]]` tables, as
/// `mavins-onboard calibrate-flight --print-sequence` prints them, and
/// loaded THEN they come back segment for segment and fly.
#[test]
fn given_the_calibration_flights_when_written_and_loaded_then_the_segments_round_trip() {
    use mavins_core::maneuver::{calibration_flight, VehicleKind};
    #[derive(serde::Serialize)]
    struct Sequence<'a> {
        segment: &'a [crate::segment::Segment],
    }
    for (vehicle, name, initial) in [
        (
            VehicleKind::Fixedwing,
            "fixedwing",
            "[initial]\nheight_m = 120.0\nspeed_mps = 20.0\n",
        ),
        (VehicleKind::Multirotor, "multirotor", ""),
    ] {
        let segments = calibration_flight(vehicle);
        let table = toml::to_string(&Sequence { segment: &segments }).expect("serialises");
        assert!(table.contains("gap_s = 1.0"), "{table}");
        let header = MINIMAL
            .split("[[segment]]")
            .next()
            .expect("header")
            .replace("vehicle = \"multirotor\"", &format!("vehicle = \"{name}\""));
        let text = format!("{header}{initial}\n{table}");
        let s = Scenario::from_toml_str(&text, "calibration.toml").expect("loads");
        assert_eq!(s.segments, segments, "{name}");
        s.trajectory().expect("flies");
    }
}
