//! GIVEN the simulator flying `sim/scenarios/gcs_outage.toml` (a 30 s GPS
//! outage at 160 s) as PX4 over UDP loopback, mavins-onboard attached to it
//! and sending its health to mavins-gcs
//! WHEN the outage happens
//! THEN mavins-gcs detects it within 1 s, warns before the 1σ passes the
//! limit, predicts the time to the limit 10 s into the outage within 20 %,
//! and at GPS return calls the well-tuned onboard configuration *honest* and
//! the deliberately over-confident one (process noise / 100)
//! *over-confident*; the onboard's virtual outages report κ near 1 for the
//! first and far above it for the second.
//!
//! Both cases run at once on their own ports (real time, ≈ 205 s of wall
//! time in all).

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The outage in the scenario file, s of simulation time.
const OUTAGE_START_S: f64 = 160.0;
const OUTAGE_LEN_S: f64 = 30.0;
/// The 1σ horizontal limit given to mavins-gcs, m.
const LIMIT_M: &str = "6";
const RUN_S: f64 = 200.0;

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

struct Killer(Child);
impl Drop for Killer {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct CaseResult {
    summary: serde_json::Value,
    /// Seconds between starting mavins-gcs and starting the simulator.
    sim_offset_s: f64,
    gcs_stdout: String,
}

fn run_case(name: &str, config: &Path, report: Option<&Path>) -> CaseResult {
    let sim = mavins_tests::bin_path("mavins-sim").expect("mavins-sim built");
    let onboard = mavins_tests::bin_path("mavins-onboard").expect("mavins-onboard built");
    let gcs = mavins_tests::bin_path("mavins-gcs").expect("mavins-gcs built");
    let dir = std::env::temp_dir().join(format!("mavins-gcs-e2e-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let summary = dir.join("summary.json");
    let (p_ap, p_gcs) = (free_udp_port(), free_udp_port());
    let t0 = Instant::now();
    let mut g = Command::new(gcs);
    g.args(["--connect", &format!("udpin:127.0.0.1:{p_gcs}"), "--lines"])
        .args(["--limit-m", LIMIT_M, "--run-for", &format!("{RUN_S}")])
        .arg("--summary-json")
        .arg(&summary)
        .arg("--record")
        .arg(dir.join("session.mcap"));
    if let Some(r) = report {
        g.arg("--report").arg(r);
    }
    let gcs_proc = g
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start mavins-gcs");
    let _ob = Killer(
        Command::new(onboard)
            .args(["run", "--autopilot", &format!("udpin:127.0.0.1:{p_ap}")])
            .args(["--gcs", &format!("udpout:127.0.0.1:{p_gcs}")])
            .arg("--config")
            .arg(config)
            .args(["--run-for", &format!("{}", RUN_S + 5.0)])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start mavins-onboard"),
    );
    let sim_offset_s = t0.elapsed().as_secs_f64();
    let status = Command::new(sim)
        .args(["run", "--scenario"])
        .arg(root().join("sim/scenarios/gcs_outage.toml"))
        .args([
            "--flavour",
            "px4",
            "--link",
            &format!("udpout:127.0.0.1:{p_ap}"),
        ])
        .args(["--duration-s", &format!("{}", RUN_S - 2.0)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("run mavins-sim");
    assert!(status.success(), "{name}: mavins-sim failed");
    let out = gcs_proc
        .wait_with_output()
        .expect("mavins-gcs ends with --run-for");
    assert!(out.status.success(), "{name}: mavins-gcs failed");
    let text = std::fs::read_to_string(&summary).expect("summary written");
    let mcap_len = std::fs::metadata(dir.join("session.mcap")).map_or(0, |m| m.len());
    assert!(mcap_len > 1000, "{name}: MCAP only {mcap_len} bytes");
    let _ = std::fs::remove_dir_all(&dir);
    CaseResult {
        summary: serde_json::from_str(&text).expect("summary JSON"),
        sim_offset_s,
        gcs_stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
    }
}

fn the_outage(name: &str, r: &CaseResult) -> serde_json::Value {
    let v = r.summary["vehicles"]
        .as_array()
        .and_then(|vs| vs.iter().find(|v| v["has_onboard"] == true))
        .unwrap_or_else(|| {
            panic!(
                "{name}: no vehicle with the onboard component\n{}",
                r.gcs_stdout
            )
        });
    let outages = v["outages"].as_array().expect("outages");
    // The scheduled outage: the one starting nearest its scheduled start.
    outages
        .iter()
        .min_by(|a, b| {
            let d = |o: &serde_json::Value| {
                (o["start_s"].as_f64().unwrap_or(1e9) - r.sim_offset_s - OUTAGE_START_S).abs()
            };
            d(a).total_cmp(&d(b))
        })
        .cloned()
        .unwrap_or_else(|| panic!("{name}: no outage detected\n{}", r.gcs_stdout))
}

fn f(o: &serde_json::Value, k: &str) -> f64 {
    o[k].as_f64().unwrap_or(f64::NAN)
}

#[test]
fn gcs_tracks_a_scheduled_outage_and_judges_honesty() {
    let started = Instant::now();
    let fixtures = root().join("tests/fixtures");
    let report_dir =
        std::env::temp_dir().join(format!("mavins-gcs-e2e-report-{}", std::process::id()));
    let honest_cfg = fixtures.join("gcs_onboard_honest.toml");
    let over_cfg = fixtures.join("gcs_onboard_overconfident.toml");
    let rd = report_dir.clone();
    let honest = std::thread::spawn(move || run_case("honest", &honest_cfg, Some(&rd)));
    let over = std::thread::spawn(move || run_case("overconfident", &over_cfg, None));
    let honest = honest.join().expect("honest case");
    let over = over.join().expect("over-confident case");

    // --- the well-tuned filter
    let o = the_outage("honest", &honest);
    let start = f(&o, "start_s") - honest.sim_offset_s;
    let detected = f(&o, "detected_s") - honest.sim_offset_s;
    let latency = f(&o, "detect_latency_s");
    // GPS back (first new test ratio) or, failing that, the first fusion.
    let back = o["gps_back_s"].as_f64().unwrap_or(f64::NAN);
    let duration = if back.is_finite() {
        back - f(&o, "start_s")
    } else {
        f(&o, "duration_s")
    };
    println!(
        "honest: outage start {start:.2} s (sim time, scheduled {OUTAGE_START_S}), detected at {detected:.2} s, latency {latency:.2} s, duration {duration:.1} s (scheduled {OUTAGE_LEN_S})"
    );
    // Detected within 1 s of the scheduled start (the simulator started at
    // sim_offset_s on the tracker's clock, so this bound is conservative).
    assert!(detected - OUTAGE_START_S <= 1.0, "detected {detected:.2} s");
    assert!(latency <= 1.0, "latency {latency}");
    assert!((start - OUTAGE_START_S).abs() < 1.0, "start {start}");
    assert!((duration - OUTAGE_LEN_S).abs() < 2.0, "duration {duration}");

    let warned = f(&o, "warned_tau_s");
    let crossed = f(&o, "crossed_tau_s");
    let lead = f(&o, "lead_time_s");
    println!("honest: warning at {warned:.1} s into the outage, 1σ passed {LIMIT_M} m at {crossed:.1} s: lead time {lead:.1} s");
    assert!(crossed.is_finite(), "the 1σ never passed the limit: {o}");
    assert!(
        warned < crossed && lead > 0.0,
        "warned {warned} crossed {crossed}"
    );

    let check = o["ttl_check"].as_array().expect("TTL checked 10 s in");
    let (tau_c, pred) = (
        check[0].as_f64().unwrap_or(f64::NAN),
        check[1].as_f64().unwrap_or(f64::NAN),
    );
    let actual = f(&o, "ttl_actual_s");
    let err = f(&o, "ttl_error_pct");
    println!("honest: at {tau_c:.1} s into the outage predicted time to limit {pred:.1} s, actual {actual:.1} s: error {err:.1} %");
    assert!((tau_c - 10.0).abs() < 1.0, "checked at {tau_c}");
    // independent recomputation from the raw numbers
    assert!(((crossed - tau_c) - actual).abs() < 1e-6);
    assert!((pred - actual).abs() / actual <= 0.20, "TTL error {err} %");

    let j = &o["jump"];
    println!(
        "honest: jump z² {:.2} (threshold {:.2}), predicted σ {:.2} m → {}",
        f(j, "z_sq"),
        f(j, "threshold"),
        f(j, "predicted_sigma_m"),
        j["verdict"]
    );
    assert_eq!(j["verdict"], "honest", "{o}");
    // The onboard's virtual outages found its own covariance holding.
    let kappa = f(&o, "onboard_outage_factor");
    println!("honest: DR_KAPPA at the outage {kappa:.2}");
    assert!((1.0..=1.82).contains(&kappa), "honest DR_KAPPA {kappa}");
    // The alert lines were printed as they happened.
    assert!(
        honest.gcs_stdout.contains("GCS: GPS lost"),
        "{}",
        honest.gcs_stdout
    );
    assert!(honest.gcs_stdout.contains("INS honest at GPS return"));

    // --- the over-confident filter
    let o2 = the_outage("overconfident", &over);
    let j2 = &o2["jump"];
    println!(
        "over-confident: outage {:.1} s (GPS rejected for {:.1} s after it came back), σ at return {:.2} m, jump z² {:.1} (threshold {:.2}) → {}",
        f(&o2, "duration_s"),
        f(&o2, "rejected_s"),
        f(j2, "predicted_sigma_m"),
        f(j2, "z_sq"),
        f(j2, "threshold"),
        j2["verdict"]
    );
    assert_eq!(j2["verdict"], "over-confident", "{o2}");
    // Its virtual outages saw the dead reckoning run past its σ before the
    // real outage, significantly (the onboard applies κ only past its 5 %
    // test, 1.82 with the defaults), and widened SIG_H_M by that factor.
    let kappa2 = f(&o2, "onboard_outage_factor");
    println!("over-confident: DR_KAPPA at the outage {kappa2:.1}");
    assert!(kappa2 > 2.0, "over-confident DR_KAPPA {kappa2}");
    assert!(over.gcs_stdout.contains("INS over-confident at GPS return"));

    // The report was written with its plots.
    let md = std::fs::read_to_string(report_dir.join("report.md")).expect("report.md");
    assert!(md.contains("honest"), "{md}");
    assert!(report_dir.join("honesty.png").exists());
    let _ = std::fs::remove_dir_all(&report_dir);
    println!("gcs e2e: {:.0} s", started.elapsed().as_secs_f64());
    assert!(started.elapsed() < Duration::from_secs(240));
}
