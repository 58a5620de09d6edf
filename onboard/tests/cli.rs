//! The binary answers `--help` and `--version` and rejects unknown flags with a clear message.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mavins-onboard");

#[test]
fn help_describes_the_program() {
    let out = Command::new(BIN)
        .arg("--help")
        .output()
        .expect("run binary");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Usage: mavins-onboard"), "{text}");
}

#[test]
fn version_is_the_crate_version() {
    let out = Command::new(BIN)
        .arg("--version")
        .output()
        .expect("run binary");
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!("mavins-onboard {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn unknown_flag_is_an_error_naming_it() {
    let out = Command::new(BIN)
        .arg("--no-such-flag")
        .output()
        .expect("run binary");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--no-such-flag"));
}

#[test]
fn run_help_lists_the_flags_and_examples() {
    let out = Command::new(BIN)
        .args(["run", "--help"])
        .output()
        .expect("run binary");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--autopilot",
        "--gcs",
        "--output",
        "--record",
        "--config",
        "--sysid",
        "--compid",
        "odometry",
        "gps-input",
        "udpin:0.0.0.0:14540",
    ] {
        assert!(text.contains(flag), "{flag} missing:\n{text}");
    }
    let out = Command::new(BIN)
        .args(["replay", "--help"])
        .output()
        .expect("run binary");
    assert!(out.status.success());
    let out = Command::new(BIN)
        .args(["run", "--help"])
        .output()
        .expect("run binary");
    let text = String::from_utf8_lossy(&out.stdout);
    for word in ["advise", "fly", "SAFETY.md"] {
        assert!(
            text.contains(word),
            "{word} missing from run --help:\n{text}"
        );
    }
    let out = Command::new(BIN)
        .args(["plan", "--help"])
        .output()
        .expect("run binary");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("--interval"),
        "{text}"
    );
}

#[test]
fn calibrate_flight_prints_the_documented_sequence_and_needs_a_recording() {
    let out = Command::new(BIN)
        .args([
            "calibrate-flight",
            "--print-sequence",
            "--vehicle",
            "fixedwing",
        ])
        .output()
        .expect("run binary");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    // Scenario segments, parsed back as TOML: the figure-eight twice.
    let doc: toml::Table = toml::from_str(&text).expect("TOML");
    let segs = doc["segment"].as_array().expect("segments");
    let eights = segs
        .iter()
        .filter(|s| s["kind"].as_str() == Some("figure_eight"))
        .count();
    assert_eq!(eights, 2, "{text}");
    let out = Command::new(BIN)
        .arg("calibrate-flight")
        .output()
        .expect("run binary");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--print-sequence"));
    // A recording flown by an earlier program keeps its sequence version;
    // one that never existed is refused before the file is read, and the
    // version needs --documented-sequence.
    let run = |extra: &[&str]| {
        let out = Command::new(BIN)
            .args(["calibrate-flight", "/nonexistent/flight.mcap", "--quiet"])
            .args(extra)
            .output()
            .expect("run binary");
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = run(&["--documented-sequence", "--sequence-version", "99"]);
    assert!(
        err.contains("--sequence-version 99") && err.contains("versions 1 to"),
        "{err}"
    );
    let err = run(&["--documented-sequence", "--sequence-version", "3"]);
    assert!(err.contains("cannot calibrate from"), "{err}");
    let err = run(&["--sequence-version", "3"]);
    assert!(err.contains("--documented-sequence"), "{err}");
}

#[test]
fn plan_on_a_missing_or_bad_file_says_so() {
    let out = Command::new(BIN)
        .args(["plan", "/nonexistent/flight.mcap"])
        .output()
        .expect("run binary");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cannot read") && err.contains("flight.mcap"),
        "{err}"
    );
    let out = Command::new(BIN)
        .args(["plan", "x.mcap", "--interval", "0"])
        .output()
        .expect("run binary");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--interval"));
}

#[test]
fn run_without_autopilot_says_what_to_pass() {
    let out = Command::new(BIN).arg("run").output().expect("run binary");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--autopilot"), "{err}");
}

#[test]
fn bad_config_names_the_field_and_line() {
    let path = std::env::temp_dir().join(format!("mavins-bad-{}.toml", std::process::id()));
    std::fs::write(
        &path,
        "[link]\nautopilot = \"udpin:127.0.0.1:0\"\n[output]\nmode = \"odometry\"\nrate = 5\n",
    )
    .expect("write");
    let out = Command::new(BIN)
        .args(["run", "--config"])
        .arg(&path)
        .output()
        .expect("run binary");
    let _ = std::fs::remove_file(&path);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 5") && err.contains("rate"), "{err}");
}
