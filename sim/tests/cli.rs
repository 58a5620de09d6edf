//! The binary answers `--help` and `--version` and rejects unknown flags with a clear message.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mavins-sim");

#[test]
fn help_describes_the_program() {
    let out = Command::new(BIN)
        .arg("--help")
        .output()
        .expect("run binary");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Usage: mavins-sim"), "{text}");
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
        format!("mavins-sim {}", env!("CARGO_PKG_VERSION"))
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
fn scenarios_lists_the_builtins() {
    let out = Command::new(BIN)
        .arg("scenarios")
        .output()
        .expect("run binary");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["survey", "fixedwing", "aggressive", "rover"] {
        assert!(text.contains(name), "{text}");
    }
}

#[test]
fn an_unknown_scenario_is_an_error_listing_the_known_ones() {
    let out = Command::new(BIN)
        .args(["exactness", "--scenario", "nope"])
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("run binary");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown scenario `nope`") && err.contains("survey, fixedwing"),
        "{err}"
    );
}

fn run_sim(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN)
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE")
        .output()
        .expect("run binary");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn run_help_has_examples() {
    let out = Command::new(BIN)
        .args(["run", "--help"])
        .output()
        .expect("run binary");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    for s in [
        "--flavour",
        "--lockstep",
        "udpout:127.0.0.1:14540",
        "tcpin:0.0.0.0:5760",
        "Examples",
    ] {
        assert!(text.contains(s), "{s} missing from:\n{text}");
    }
}

#[test]
fn run_with_an_unknown_scenario_lists_the_known_ones() {
    let (code, err) = run_sim(&["run", "--scenario", "nope", "--lockstep"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("unknown scenario `nope`") && err.contains("survey"),
        "{err}"
    );
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{err}"
    );
}

#[test]
fn run_with_a_bad_url_says_what_to_write() {
    for (url, hint) in [
        ("udp:127.0.0.1:14550", "udpout"),
        ("udpout:127.0.0.1", "has no port"),
        ("tcpout:127.0.0.1:0", "other than 0"),
    ] {
        let (code, err) = run_sim(&["run", "--scenario", "survey", "--link", url]);
        assert_eq!(code, Some(2), "{url}: {err}");
        assert!(err.contains(hint), "{url}: {err}");
    }
}

#[test]
fn run_to_an_unreachable_link_is_a_clear_error() {
    // A port that was free a moment ago: nothing listens there.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port");
    let url = format!("tcpout:127.0.0.1:{port}");
    let (code, err) = run_sim(&["run", "--scenario", "survey", "--link", &url, "--lockstep"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains(&format!("cannot open {url}")), "{err}");
    assert!(err.contains("nothing is listening"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn run_rejects_bad_numbers_and_score_missing_files() {
    let (code, err) = run_sim(&["run", "--scenario", "survey", "--lockstep", "--speed=-2"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("speed -2"), "{err}");
    let (code, err) = run_sim(&["run", "--scenario", "survey", "--duration-s", "0"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("--duration-s"), "{err}");
    let (code, err) = run_sim(&["score", "--truth", "/no/such.mcap", "--estimates", "x.csv"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("cannot read /no/such.mcap"), "{err}");
}

/// GIVEN a real-time run recording MCAP and streaming to a UDP peer, WHEN
/// it gets SIGINT, THEN it exits 0 with a finished (summary-bearing) MCAP.
#[cfg(unix)]
#[test]
fn sigint_finishes_the_record() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    use std::sync::mpsc;
    use std::time::Duration;

    let dir = std::env::temp_dir().join(format!("mavins-sim-sigint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mcap = dir.join("run.mcap");
    let mut child = Command::new(BIN)
        .args(["run", "--scenario", "survey", "--flavour", "px4"])
        .args(["--link", "udpin:127.0.0.1:0", "--record"])
        .arg(&mcap)
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // Read stderr on a thread; the test waits on a channel with a timeout.
    let stderr = child.stderr.take().expect("stderr");
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let wait_line = |pred: &dyn Fn(&str) -> bool| -> String {
        loop {
            match rx.recv_timeout(Duration::from_secs(20)) {
                Ok(l) if pred(&l) => return l,
                Ok(_) => {}
                Err(e) => panic!("no such line from mavins-sim: {e}"),
            }
        }
    };
    let line = wait_line(&|l| l.contains("waiting for a peer"));
    let addr = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("bound="))
        .unwrap_or_else(|| panic!("no bound address in: {line}"))
        .to_string();
    // Speak first (udpin answers its last sender), then see it stream.
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    let hb = mavins_link::frame::encode_frame(
        &mavins_link::outbound::header(1, 191),
        &mavins_link::outbound::heartbeat(mavins_link::dialect::MavState::MAV_STATE_ACTIVE),
    );
    sock.send_to(&hb, &addr).expect("send");
    let mut buf = [0u8; 512];
    let mut frames = 0;
    while frames < 20 {
        // Linux interrupts a recv with SO_RCVTIMEO when the process is
        // stopped and continued (signal(7)), even without a handler: retry.
        let n = loop {
            match sock.recv(&mut buf) {
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                r => break r.expect("the simulator streams"),
            }
        };
        assert!(n > 0 && buf[0] == 0xFD, "not a MAVLink 2 frame");
        frames += 1;
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
    wait_line(&|l| l.contains("stopping"));
    let exit = child.wait().expect("wait");
    assert!(exit.success(), "{exit}");
    let data = std::fs::read(&mcap).expect("mcap");
    let summary = mcap::Summary::read(&data)
        .expect("readable")
        .expect("a finished MCAP has a summary");
    let imu = summary
        .stats
        .as_ref()
        .map(|s| s.message_count)
        .unwrap_or_default();
    assert!(imu > 0, "no messages recorded");
    let _ = std::fs::remove_dir_all(&dir);
}
