//! Recording and replay, end to end.
//!
//! GIVEN `mavins-onboard run --record FILE` attached to the fake PX4
//! WHEN it is stopped with SIGTERM
//! THEN the MCAP file is complete (strict reader, summary), carries the
//! Foxglove schemas, and `mavins-onboard replay FILE` reproduces every
//! recorded estimate bit for bit;
//! WHEN it is killed with SIGKILL instead
//! THEN the file is readable by a lenient reader up to its last flush (less
//! than 1.5 s before a kill 0.7 s after a flush tick), the strict reader rejects it, and `replay`
//! still reruns the recovered part bit-exactly.

mod common;

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use common::*;
use mavins_link::MavMessage;

fn temp_mcap(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("mavins-{}-{name}.mcap", std::process::id()))
}

/// Waits until the GCS has seen `n` ESTIMATOR_STATUS with the attitude flag
/// (the estimator navigates), i.e. about n / 2 s of navigation.
async fn navigate_for(
    gcs: &mut tokio::sync::mpsc::UnboundedReceiver<(mavins_link::MavHeader, MavMessage)>,
    n: u32,
) {
    let mut k = 0;
    while k < n {
        let (h, m) = gcs.recv().await.expect("gcs alive");
        if let (191, MavMessage::ESTIMATOR_STATUS(s)) = (h.component_id, m) {
            if s.flags.bits() & 1 == 1 {
                k += 1;
            }
        }
    }
}

fn replay(path: &PathBuf) -> (bool, String) {
    let out = Command::new(BIN)
        .args(["replay", "--quiet"])
        .arg(path)
        .output()
        .expect("run replay");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_the_file_and_replay_is_bit_exact() {
    let path = temp_mcap("term");
    let (ap_url, _seen) = start_fake(Flavour::Px4);
    let (gcs_url, mut gcs) = start_gcs();
    let p = path.display().to_string();
    let onboard = spawn_onboard(&[
        "run",
        "--autopilot",
        &ap_url,
        "--gcs",
        &gcs_url,
        "--output",
        "odometry",
        "--record",
        &p,
        "--run-for",
        "90",
    ]);
    within(
        "navigation",
        Duration::from_secs(40),
        navigate_for(&mut gcs, 6),
    )
    .await;
    signal(&onboard, "-TERM");
    let (status, stderr) = wait_exit(onboard, Duration::from_secs(10)).await;
    assert!(status.success(), "{status:?}\n{stderr}");
    assert!(stderr.contains("recorded"), "{stderr}");
    let bytes = std::fs::read(&path).expect("recording");
    // Strict reader: the whole file, with its summary.
    let mut topics = BTreeSet::new();
    let mut schemas = BTreeSet::new();
    let mut n = 0usize;
    let mut last_health: Option<serde_json::Value> = None;
    for m in mcap::read::MessageStream::new(&bytes).expect("mcap") {
        let m = m.expect("strictly readable");
        topics.insert(m.channel.topic.clone());
        if m.channel.topic == "/mavins/health" {
            last_health = Some(serde_json::from_slice(&m.data).expect("health is JSON"));
        }
        if let Some(s) = &m.channel.schema {
            schemas.insert(s.name.clone());
        }
        n += 1;
    }
    let summary = mcap::read::Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    assert!(
        summary.chunk_indexes.len() >= 2,
        "chunked: {}",
        summary.chunk_indexes.len()
    );
    println!(
        "finished recording: {n} messages, {} chunks, topics {topics:?}",
        summary.chunk_indexes.len()
    );
    for t in [
        "/mavins/config",
        "/mavlink/raw/autopilot",
        "/mavlink/json",
        "/mavins/estimate",
        "/mavins/location",
        "/mavins/pose",
        "/mavins/log",
        "/mavins/health",
    ] {
        assert!(topics.contains(t), "{t} missing: {topics:?}");
    }
    // The last health record, navigating: the observability monitor's
    // heading ratio is a number in (0, 1].
    let h = last_health.expect("health recorded");
    assert_eq!(h["phase"], "Running", "{h}");
    let r = h["observability"]["heading"].as_f64().expect("a number");
    assert!(r > 0.0 && r <= 1.0, "{h}");
    for s in [
        "foxglove.LocationFix",
        "foxglove.PoseInFrame",
        "foxglove.Log",
    ] {
        assert!(schemas.contains(s), "{s} missing: {schemas:?}");
    }
    let (ok, text) = replay(&path);
    println!("{text}");
    assert!(ok && text.contains("bit-exact"), "{text}");
    // The planner offline on the same recording: the estimator is rerun
    // and asked every 2 s; a few seconds into the flight nothing has been
    // learnt yet (every sensor-error state is weak), so it advises.
    let out = Command::new(BIN)
        .args(["plan", "--json", "--interval", "2"])
        .arg(&path)
        .output()
        .expect("run plan");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_str(&stdout).expect("plan JSON");
    println!(
        "plan: {} decisions, first {}",
        r["decisions"].as_array().map_or(0, Vec::len),
        r["decisions"][0]
    );
    assert!(r["navigating_s"].as_f64().expect("a number") > 1.0, "{r}");
    let d = r["decisions"].as_array().expect("decisions");
    assert!(!d.is_empty(), "{r}");
    for x in d {
        assert!(
            x["text"].as_str().expect("text").starts_with("INS: try "),
            "{x}"
        );
        assert!(
            !x["weak_states"].as_array().expect("weak").is_empty(),
            "{x}"
        );
        assert!(x["gain_nats_per_s"].as_f64().expect("gain") > 0.0, "{x}");
    }
    let _ = std::fs::remove_file(&path);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_leaves_a_file_readable_up_to_the_last_flush() {
    let path = temp_mcap("kill");
    let (ap_url, _seen) = start_fake(Flavour::Px4);
    let (gcs_url, mut gcs) = start_gcs();
    let p = path.display().to_string();
    let onboard = spawn_onboard(&[
        "run",
        "--autopilot",
        &ap_url,
        "--gcs",
        &gcs_url,
        "--record",
        &p,
        "--run-for",
        "90",
    ]);
    within(
        "navigation",
        Duration::from_secs(40),
        navigate_for(&mut gcs, 6),
    )
    .await;
    // The flush timer (1 Hz) and ESTIMATOR_STATUS (2 Hz) start together, so
    // a kill right after a status would land just after a flush, the best
    // case. Kill 0.7 s later instead: most of a flush interval is at stake.
    // (The wait is the scenario, not synchronisation.)
    tokio::time::sleep(Duration::from_millis(700)).await;
    let killed_at_ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .expect("clock")
        .as_nanos() as u64;
    signal(&onboard, "-KILL");
    let (status, _) = wait_exit(onboard, Duration::from_secs(10)).await;
    assert!(!status.success());
    let bytes = std::fs::read(&path).expect("recording");
    // The strict reader refuses a file without summary / end magic …
    let strict: Result<Vec<_>, _> = mcap::read::MessageStream::new(&bytes)
        .map(|s| s.collect::<Result<Vec<_>, _>>())
        .and_then(|r| r);
    assert!(strict.is_err(), "a killed recording is not a complete MCAP");
    // … the lenient one reads everything up to the last flush.
    let read = mavins_onboard::record::read_lenient(&bytes);
    let estimates = read
        .messages
        .iter()
        .filter(|m| m.channel.topic == "/mavins/estimate")
        .count();
    let last_ns = read.messages.iter().map(|m| m.log_time).max().unwrap_or(0);
    let lost_s = killed_at_ns.saturating_sub(last_ns) as f64 * 1e-9;
    println!(
        "killed recording: {} bytes, {} messages, {estimates} estimates, stopped at {:?}, last message {lost_s:.2} s before the kill",
        bytes.len(),
        read.messages.len(),
        read.stopped_at
    );
    assert!(estimates > 100, "estimates recovered: {estimates}");
    assert!(
        lost_s < 1.5,
        "lost {lost_s} s: the recorder flushes at 1 Hz, so at most about 1 s may be lost"
    );
    let (ok, text) = replay(&path);
    println!("{text}");
    assert!(
        ok && text.contains("bit-exact") && text.contains("ends early"),
        "{text}"
    );
    let _ = std::fs::remove_file(&path);
}

/// GIVEN an MCAP file whose attachment record ends before its CRC (the
/// mcap 0.26 reader slices it without a length check and panics) WHEN it is
/// read leniently, and replayed THEN the read stops at that record with an
/// error text — no panic — and `replay` says the recording holds nothing
/// to rerun.
#[test]
fn a_damaged_record_the_mcap_reader_would_panic_on_ends_the_read() {
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    // Attachment (opcode 9): log time, create time, empty name and media
    // type, data length 0 — and no CRC.
    bytes.push(0x09);
    bytes.extend_from_slice(&32u64.to_le_bytes());
    bytes.extend_from_slice(&[0u8; 32]);
    let read = mavins_onboard::record::read_lenient(&bytes);
    assert!(read.messages.is_empty());
    let why = read.stopped_at.expect("stopped at the record");
    println!("stopped: {why}");
    let path = temp_mcap("damaged-attachment");
    std::fs::write(&path, &bytes).expect("write");
    let (ok, out) = replay(&path);
    let _ = std::fs::remove_file(&path);
    println!("{out}");
    assert!(!ok, "nothing to replay");
    assert!(!out.contains("panicked"), "{out}");
}

/// An MCAP record: opcode, little-endian u64 length, body.
fn mcap_record(opcode: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![opcode];
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

/// An MCAP string: little-endian u32 length, bytes.
fn mcap_string(s: &str) -> Vec<u8> {
    let mut r = (s.len() as u32).to_le_bytes().to_vec();
    r.extend_from_slice(s.as_bytes());
    r
}

/// GIVEN a crafted MCAP file whose LZ4 chunk holds one good message and
/// then a message record whose length field claims 2⁴⁰ bytes (1 TiB; the
/// chunk and the file are a few hundred bytes) WHEN it is read leniently,
/// and replayed THEN the read keeps the good message and stops at the
/// lying record with a text that names its size — it does not ask the
/// allocator for a terabyte (which aborts the process: no panic hook, no
/// error) — and `replay` ends with an error, not an abort.
#[test]
fn a_chunk_record_claiming_a_terabyte_ends_the_read_without_allocating_it() {
    let mut records = Vec::new();
    // Channel 1, no schema, topic /t, encoding json, no metadata.
    let mut channel = 1u16.to_le_bytes().to_vec();
    channel.extend_from_slice(&0u16.to_le_bytes());
    channel.extend(mcap_string("/t"));
    channel.extend(mcap_string("json"));
    channel.extend_from_slice(&0u32.to_le_bytes());
    records.extend(mcap_record(0x04, &channel));
    // A good message: channel 1, sequence 0, log and publish time 1 s.
    let mut message = 1u16.to_le_bytes().to_vec();
    message.extend_from_slice(&0u32.to_le_bytes());
    message.extend_from_slice(&1_000_000_000u64.to_le_bytes());
    message.extend_from_slice(&1_000_000_000u64.to_le_bytes());
    message.extend_from_slice(b"{}");
    records.extend(mcap_record(0x05, &message));
    // The lying record: a message header claiming 2⁴⁰ bytes, 22 present.
    records.push(0x05);
    records.extend_from_slice(&(1u64 << 40).to_le_bytes());
    records.extend_from_slice(&message[..22]);
    let mut encoder = lz4::EncoderBuilder::new()
        .build(Vec::new())
        .expect("lz4 encoder");
    std::io::Write::write_all(&mut encoder, &records).expect("lz4 write");
    let (compressed, done) = encoder.finish();
    done.expect("lz4 finish");
    // Chunk: start / end time, uncompressed size and CRC (0: unchecked),
    // compression, compressed length, compressed records.
    let mut chunk = 1_000_000_000u64.to_le_bytes().to_vec();
    chunk.extend_from_slice(&1_000_000_000u64.to_le_bytes());
    chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&0u32.to_le_bytes());
    chunk.extend(mcap_string("lz4"));
    chunk.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&compressed);
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    let mut header = mcap_string("");
    header.extend(mcap_string("crafted"));
    bytes.extend(mcap_record(0x01, &header));
    bytes.extend(mcap_record(0x06, &chunk));

    let read = mavins_onboard::record::read_lenient(&bytes);
    assert_eq!(read.messages.len(), 1, "the good message before the lie");
    assert_eq!(read.messages[0].channel.topic, "/t");
    let why = read.stopped_at.expect("stopped at the lying record");
    println!("stopped: {why}");
    assert!(why.contains(&(1u64 << 40).to_string()), "{why}");
    let path = temp_mcap("terabyte-record");
    std::fs::write(&path, &bytes).expect("write");
    let (ok, out) = replay(&path);
    let _ = std::fs::remove_file(&path);
    println!("{out}");
    assert!(!ok, "nothing of mavins' to replay");
    assert!(
        !out.contains("memory allocation") && !out.contains("panicked"),
        "{out}"
    );
}
