//! GIVEN a short lockstep run with `--record` and `--csv`, THEN the `mcap`
//! crate reads the file back with the expected channels, schemas and message
//! counts, and the CSV files have a header and one line per sample.

use std::collections::BTreeMap;

use mavins_sim::autopilot::{AutopilotConfig, Flavour};
use mavins_sim::record::RecordOptions;
use mavins_sim::runner::{self, RunConfig, RunHooks, TimeMode};
use mavins_sim::{Scenario, SimEvent, Simulation};

#[tokio::test]
async fn a_lockstep_run_records_mcap_and_csv() {
    let dir = std::env::temp_dir().join(format!("mavins-sim-records-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let mcap_path = dir.join("run.mcap");
    let scenario = Scenario::builtin("survey").unwrap_or_else(|e| panic!("{e}"));
    let cfg = RunConfig {
        scenario: scenario.clone(),
        seed: 9,
        autopilot: AutopilotConfig::new(Flavour::Px4),
        link: None,
        time: TimeMode::Lockstep { speed: None },
        duration_s: Some(5.0),
        records: RecordOptions {
            mcap: Some(mcap_path.clone()),
            csv_dir: Some(dir.join("csv")),
            ..RecordOptions::default()
        },
    };
    let report = tokio::time::timeout(
        std::time::Duration::from_secs(60),
        runner::run(cfg, RunHooks::default()),
    )
    .await
    .unwrap_or_else(|_| panic!("run did not end"))
    .unwrap_or_else(|e| panic!("{e}"));
    println!("recorded: {:?}", report.recorded);

    // What the simulation produces in those 5 s.
    let mut sim = Simulation::new(&scenario, 9).unwrap_or_else(|e| panic!("{e}"));
    let (mut imu, mut gps, mut baro) = (0u64, 0u64, 0u64);
    while let Some(ev) = sim.next_event() {
        if ev.t_us() > 5_000_000 {
            break;
        }
        match ev {
            SimEvent::Imu(_) => imu += 1,
            SimEvent::Gps(_) => gps += 1,
            SimEvent::Baro(_) => baro += 1,
        }
    }
    assert_eq!(imu, 1001);

    let buf = std::fs::read(&mcap_path).unwrap_or_else(|e| panic!("{e}"));
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut schemas: BTreeMap<String, (String, String, String)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&buf).unwrap_or_else(|e| panic!("{e}")) {
        let m = m.unwrap_or_else(|e| panic!("{e}"));
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        let s = m
            .channel
            .schema
            .as_ref()
            .unwrap_or_else(|| panic!("no schema"));
        schemas.insert(
            m.channel.topic.clone(),
            (
                s.name.clone(),
                s.encoding.clone(),
                m.channel.message_encoding.clone(),
            ),
        );
        // Every message is JSON.
        let v: serde_json::Value =
            serde_json::from_slice(&m.data).unwrap_or_else(|e| panic!("{}: {e}", m.channel.topic));
        assert!(v.is_object());
    }
    println!("counts: {counts:?}");
    let want = [
        ("/imu", imu, "mavins.ImuSample"),
        ("/gps", gps, "mavins.GpsSample"),
        ("/gps/fix", gps, "foxglove.LocationFix"),
        ("/baro", baro, "mavins.BaroSample"),
        // 50 Hz truth over 0 … 5 s
        ("/truth/fix", 251, "foxglove.LocationFix"),
        ("/truth/pose", 251, "foxglove.PoseInFrame"),
        ("/log", 2, "foxglove.Log"),
    ];
    for (topic, n, schema) in want {
        assert_eq!(counts.get(topic).copied(), Some(n), "{topic}");
        let (name, enc, msg_enc) = &schemas[topic];
        assert_eq!(
            (name.as_str(), enc.as_str(), msg_enc.as_str()),
            (schema, "jsonschema", "json")
        );
    }
    // The summary lists every channel (including those without messages),
    // the file is chunked, and the run's metadata is there.
    let summary = mcap::Summary::read(&buf)
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|| panic!("no summary: not finished?"));
    let topics: Vec<&str> = summary
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    for t in [
        "/estimate/fix",
        "/estimate/pose",
        "/truth/fix",
        "/imu",
        "/log",
    ] {
        assert!(topics.contains(&t), "{t} missing from {topics:?}");
    }
    assert!(!summary.chunk_indexes.is_empty());
    let meta = summary
        .metadata_indexes
        .iter()
        .find(|i| i.name == "mavins.run")
        .unwrap_or_else(|| panic!("no mavins.run metadata"));
    let meta = mcap::read::metadata(&buf, meta).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        meta.metadata.get("scenario").map(String::as_str),
        Some("survey")
    );
    assert_eq!(meta.metadata.get("seed").map(String::as_str), Some("9"));

    // CSV: a header line, then one line per sample.
    for (file, n, first) in [
        ("truth.csv", 251, "t_us,lat_deg,lon_deg,h_m"),
        ("imu.csv", imu, "t_us,gx_radps"),
        ("gps.csv", gps, "t_us,lat_deg"),
    ] {
        let text =
            std::fs::read_to_string(dir.join("csv").join(file)).unwrap_or_else(|e| panic!("{e}"));
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with(first), "{file}: {}", lines[0]);
        assert_eq!(lines.len() as u64, n + 1, "{file}");
    }
    // Scoring the truth CSV against the truth MCAP gives ~0.
    let s = mavins_sim::offline::score_files(&mcap_path, &dir.join("csv").join("truth.csv"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.score.horizontal_m.n, 251);
    assert!(s.score.horizontal_m.max < 1e-3 && s.score.vertical_m.max < 1e-3);
    assert!(s.score.attitude_deg.max < 1e-6);
    // The same truth cut in half (a run killed mid-way) is refused, with
    // the reason, rather than scored as a shorter flight.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &buf[..buf.len() / 2]).unwrap_or_else(|e| panic!("{e}"));
    let refused = mavins_sim::offline::score_files(&cut, &dir.join("csv").join("truth.csv"));
    let why = match refused {
        Err(e) => e.to_string(),
        Ok(s) => panic!("a cut truth file was scored: {s:?}"),
    };
    assert!(why.contains("was it finished?"), "{why}");
    let _ = std::fs::remove_dir_all(&dir);
}
