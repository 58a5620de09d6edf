//! The streams asked for fit the serial link's baud rate, end to end.
//!
//! GIVEN `mavins-onboard run --autopilot serial:/dev/pts/N:57600` (a
//! pseudo-terminal pair, no hardware) and a PX4 heartbeat on the other end
//! WHEN it sets up its streams THEN it asks HIGHRES_IMU every 32 ms (what
//! fits 60 % of 5760 bytes/s beside GPS_RAW_INT and ATTITUDE, on PX4's 4 ms
//! grid), never asks SCALED_IMU, says so in a STATUSTEXT and in its log
//! (over UDP the full 4 ms is asked: `live.rs`), and lowers its ODOMETRY
//! to the 14 Hz that fit the other direction.
#![cfg(unix)]

mod common;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use common::*;
use mavins_link::autopilot::{autopilot_heartbeat, decode_request, Airframe, Request, Stack};
use mavins_link::frame::{encode_frame, FrameParser};
use mavins_link::outbound::{self, MessageInterval};
use mavins_link::MavMessage;
use serialport::{SerialPort, TTYPort};

/// What the PX4 end saw within `limit`: SET_MESSAGE_INTERVAL (message id,
/// interval µs) and STATUSTEXT texts.
fn px4_end(master: &mut TTYPort, limit: Duration) -> (Vec<(u32, i64)>, Vec<String>) {
    let hb = encode_frame(
        &outbound::header(1, 1),
        &autopilot_heartbeat(Stack::Px4, Airframe::Multirotor, 0, false),
    );
    let mut parser = FrameParser::new();
    let (mut intervals, mut texts) = (Vec::new(), Vec::new());
    let mut buf = [0u8; 4096];
    let start = Instant::now();
    let mut next_hb = start;
    while start.elapsed() < limit {
        if Instant::now() >= next_hb {
            // Until mavins-onboard has opened its end, writes fail (EPIPE /
            // EIO): the heartbeat is simply sent again 250 ms later.
            let _ = master.write_all(&hb);
            next_hb += Duration::from_millis(250);
        }
        match master.read(&mut buf) {
            Ok(n) => parser.push(&buf[..n]),
            // Timed out, or the other end not open yet.
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
        while let Some((_, msg)) = parser.next_message() {
            match msg {
                MavMessage::STATUSTEXT(s) => {
                    if let Ok(t) = s.text.to_str() {
                        texts.push(t.to_string());
                    }
                }
                m => {
                    if let Some(Ok(Request::SetMessageInterval {
                        message_id,
                        interval,
                    })) = decode_request(&m)
                    {
                        let us = match interval {
                            MessageInterval::Every(d) => d.as_micros() as i64,
                            MessageInterval::Disable => -1,
                            MessageInterval::Default => 0,
                        };
                        intervals.push((message_id, us));
                    }
                }
            }
        }
        if intervals.iter().any(|(id, _)| *id == 105) && !texts.is_empty() {
            break;
        }
    }
    (intervals, texts)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_57600_baud_link_gets_the_imu_rate_it_can_carry() {
    let (mut master, slave) = TTYPort::pair().expect("a pty pair");
    let path = slave.name().expect("pty name");
    drop(slave);
    master
        .set_timeout(Duration::from_millis(50))
        .expect("pty timeout");
    let url = format!("serial:{path}:57600");
    let onboard = spawn_onboard(&[
        "run",
        "--autopilot",
        &url,
        "--output",
        "odometry",
        "--run-for",
        "20",
    ]);
    let (intervals, texts) =
        tokio::task::block_in_place(|| px4_end(&mut master, Duration::from_secs(15)));
    signal(&onboard, "-TERM");
    let (_, log) = wait_exit(onboard, Duration::from_secs(10)).await;
    println!("intervals {intervals:?}\ntexts {texts:?}");
    let imu: Vec<i64> = intervals
        .iter()
        .filter(|(id, _)| *id == 105)
        .map(|(_, us)| *us)
        .collect();
    assert!(!imu.is_empty(), "no HIGHRES_IMU request; log:\n{log}");
    assert!(
        imu.iter().all(|us| *us == 32_000),
        "HIGHRES_IMU intervals {imu:?}"
    );
    assert!(
        !intervals.iter().any(|(id, us)| *id == 26 && *us > 0),
        "SCALED_IMU asked on a 57600 baud link: {intervals:?}"
    );
    assert!(
        texts
            .iter()
            .any(|t| t.contains("slow link: HIGHRES_IMU 31 Hz of 250")),
        "{texts:?}"
    );
    assert!(
        log.contains("57600 baud carries 5760 bytes/s") && log.contains("SCALED_IMU not asked"),
        "{log}"
    );
    // The other direction: ODOMETRY (244 bytes) at 14 Hz, not 30.
    assert!(
        log.contains("Odometry sent at 14 Hz instead of 30 Hz"),
        "{log}"
    );
}
