//! # mavins-tests
//!
//! End-to-end tests across the mavins programs. The programs are run as
//! real processes from the workspace's target directory (`cargo test
//! --workspace` builds them, since each binary crate has integration tests).

pub mod relay;

use std::path::PathBuf;

/// Path of a workspace binary built in the same profile as this test.
///
/// The test executable lives in `target/<profile>/deps/`; binaries sit in
/// `target/<profile>/`.
pub fn bin_path(name: &str) -> Result<PathBuf, String> {
    let exe =
        std::env::current_exe().map_err(|e| format!("cannot find the test executable: {e}"))?;
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .ok_or_else(|| format!("unexpected test executable location {}", exe.display()))?;
    let path = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if path.exists() {
        Ok(path)
    } else {
        Err(format!(
            "{} is missing: build it first with `cargo build --workspace` in the same profile",
            path.display()
        ))
    }
}

/// A free UDP port on 127.0.0.1 (bound and released; another process could
/// take it in between, which the callers' own errors would show).
pub fn free_udp_port() -> Result<u16, String> {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .map_err(|e| format!("no free loopback port: {e}"))
}

/// One run of the simulator (as an autopilot) against mavins-onboard over
/// UDP loopback.
#[derive(Debug, Clone)]
pub struct SimOnboardRun {
    /// `px4` or `ardupilot`.
    pub flavour: String,
    /// Scenario TOML path or built-in name.
    pub scenario: String,
    /// Simulated (= real) time, s.
    pub duration_s: f64,
    /// The onboard program's `--run-for`, s (longer than `duration_s`).
    pub onboard_run_for_s: f64,
    /// The onboard program listens (`udpin`) on this 127.0.0.1 port.
    pub onboard_port: u16,
    /// The simulator sends (`udpout`) to this 127.0.0.1 port: the onboard
    /// port for a direct link, a relay's port otherwise.
    pub sim_target_port: u16,
    /// Extra arguments for `mavins-onboard run`.
    pub onboard_args: Vec<String>,
    /// Extra arguments for `mavins-sim run`.
    pub sim_args: Vec<String>,
}

/// What a [`SimOnboardRun`] produced.
#[derive(Debug, Clone)]
pub struct SimOnboardResult {
    /// The simulator's score JSON (`--score-json`).
    pub score: serde_json::Value,
    /// The onboard program's stdout and stderr.
    pub onboard_output: String,
}

impl SimOnboardRun {
    /// A direct run: the simulator sends straight to the onboard port.
    pub fn direct(flavour: &str, scenario: &str, duration_s: f64) -> Result<Self, String> {
        let port = free_udp_port()?;
        Ok(Self {
            flavour: flavour.to_string(),
            scenario: scenario.to_string(),
            duration_s,
            onboard_run_for_s: duration_s + 15.0,
            onboard_port: port,
            sim_target_port: port,
            onboard_args: vec!["--output".into(), "odometry".into()],
            sim_args: Vec::new(),
        })
    }

    /// Runs both programs to the end of the simulation and returns the score.
    pub fn run(&self) -> Result<SimOnboardResult, String> {
        use std::process::{Command, Stdio};
        let sim = bin_path("mavins-sim")?;
        let onboard = bin_path("mavins-onboard")?;
        let dir = std::env::temp_dir().join(format!(
            "mavins-e2e-{}-{}-{}",
            self.flavour,
            self.onboard_port,
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).map_err(|e| format!("temp dir {}: {e}", dir.display()))?;
        let score = dir.join("score.json");
        let ob_log = dir.join("onboard.log");
        let log = std::fs::File::create(&ob_log).map_err(|e| format!("onboard log: {e}"))?;
        let log2 = log.try_clone().map_err(|e| format!("onboard log: {e}"))?;
        let mut ob = Command::new(onboard)
            .args([
                "run",
                "--autopilot",
                &format!("udpin:127.0.0.1:{}", self.onboard_port),
            ])
            .args(&self.onboard_args)
            .args(["--run-for", &format!("{}", self.onboard_run_for_s)])
            .stdout(Stdio::from(log))
            .stderr(Stdio::from(log2))
            .spawn()
            .map_err(|e| format!("start mavins-onboard: {e}"))?;
        let status = Command::new(sim)
            .args([
                "run",
                "--scenario",
                &self.scenario,
                "--flavour",
                &self.flavour,
            ])
            .args([
                "--link",
                &format!("udpout:127.0.0.1:{}", self.sim_target_port),
            ])
            .args([
                "--duration-s",
                &format!("{}", self.duration_s),
                "--score-json",
            ])
            .arg(&score)
            .args(&self.sim_args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        let _ = ob.kill();
        let _ = ob.wait();
        let onboard_output = std::fs::read_to_string(&ob_log).unwrap_or_default();
        let status = status.map_err(|e| format!("run mavins-sim: {e}"))?;
        if !status.success() {
            return Err(format!(
                "mavins-sim failed ({status}); onboard said:\n{onboard_output}"
            ));
        }
        let text = std::fs::read_to_string(&score).map_err(|e| format!("score JSON: {e}"))?;
        let _ = std::fs::remove_dir_all(&dir);
        let score = serde_json::from_str(&text).map_err(|e| format!("score JSON: {e}"))?;
        Ok(SimOnboardResult {
            score,
            onboard_output,
        })
    }
}

/// The workspace root (for scenario files).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}
