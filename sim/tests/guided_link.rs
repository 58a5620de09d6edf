//! Offboard flight end to end: a mavins-link peer streams velocity
//! setpoints to the PX4 emulation over UDP loopback (port 0, lockstep
//! capped at 10× real time), switches to OFFBOARD, sees it in HEARTBEAT,
//! and the run report counts what was flown. Network waits are bounded.

use std::time::Duration;

use mavins_link::dialect::{
    MavCmd, MavFrame, MavModeFlag, MavResult, MavState, COMMAND_LONG_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavins_link::{outbound, LinkOptions, LinkUrl, MavLink, MavMessage};
use mavins_sim::autopilot::{AutopilotConfig, Flavour};
use mavins_sim::record::RecordOptions;
use mavins_sim::runner::{self, RunConfig, RunHooks, TimeMode};
use mavins_sim::Scenario;
use tokio::sync::{oneshot, watch};

const LIMIT: Duration = Duration::from_secs(30);

fn velocity(vn: f32, ve: f32) -> MavMessage {
    let ignore_all_but_velocity = mavins_link::command::velocity_only_mask();
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        vx: vn,
        vy: ve,
        type_mask: ignore_all_but_velocity,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    })
}

fn offboard() -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
        param2: 6.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn given_a_udp_peer_when_it_streams_setpoints_and_switches_to_offboard_then_they_are_flown() {
    // GIVEN the PX4 emulation flying the survey, bound on UDP port 0
    let scenario = Scenario::builtin("survey").unwrap_or_else(|e| panic!("{e}"));
    let (bound_tx, bound_rx) = oneshot::channel();
    let (_stop_tx, stop_rx) = watch::channel(false);
    let cfg = RunConfig {
        scenario,
        seed: 3,
        autopilot: AutopilotConfig::new(Flavour::Px4),
        link: Some(
            "udpin:127.0.0.1:0"
                .parse()
                .unwrap_or_else(|e| panic!("{e}")),
        ),
        time: TimeMode::Lockstep { speed: Some(10.0) },
        duration_s: Some(30.0),
        records: RecordOptions::default(),
    };
    let run = tokio::spawn(async move {
        let hooks = RunHooks {
            bound: Some(bound_tx),
            stop: Some(stop_rx),
        };
        runner::run(cfg, hooks).await
    });
    let addr = tokio::time::timeout(LIMIT, bound_rx)
        .await
        .unwrap_or_else(|_| panic!("not bound"))
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|| panic!("no address"));
    let url: LinkUrl = format!("udpout:{addr}")
        .parse()
        .unwrap_or_else(|e| panic!("{e}"));
    let link = MavLink::open_with(&url, &LinkOptions::default())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let me = outbound::header(1, outbound::DEFAULT_COMPONENT_ID);
    // A udpin run starts at the peer's first datagram.
    link.send(&me, &outbound::heartbeat(MavState::MAV_STATE_ACTIVE))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    // WHEN it streams 2 m/s north at 10 Hz of simulated time (paced by the
    // HIGHRES_IMU time stamps) from 20 s (in the air) and asks OFFBOARD at 22 s
    let mut next_sp_us = 20_000_000u64;
    let mut asked = false;
    let mut ack = None;
    let mut offboard_seen = false;
    let work = async {
        loop {
            let Ok((_, m)) = link.recv().await else {
                continue;
            };
            match &m {
                MavMessage::HIGHRES_IMU(h) => {
                    let t_us = h.time_usec.saturating_sub(10_000_000);
                    if t_us >= next_sp_us {
                        next_sp_us += 100_000;
                        link.send(&me, &velocity(2.0, 0.0))
                            .await
                            .unwrap_or_else(|e| panic!("{e}"));
                    }
                    if t_us >= 22_000_000 && !asked {
                        asked = true;
                        link.send(&me, &offboard())
                            .await
                            .unwrap_or_else(|e| panic!("{e}"));
                    }
                    if t_us >= 28_000_000 {
                        break;
                    }
                }
                MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                    ack = Some(a.result);
                }
                MavMessage::HEARTBEAT(h) if h.custom_mode == 6 << 16 => offboard_seen = true,
                _ => {}
            }
        }
    };
    tokio::time::timeout(LIMIT, work)
        .await
        .unwrap_or_else(|_| panic!("the peer's exchange did not finish"));
    let report = tokio::time::timeout(LIMIT, run)
        .await
        .unwrap_or_else(|_| panic!("the run did not end"))
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|e| panic!("{e}"));
    // THEN OFFBOARD was accepted, HEARTBEAT said so, and the run report
    // counts the setpoints before (ignored) and after (flown) the switch
    let g = report.guidance;
    println!("{}", g.one_line());
    assert_eq!(ack, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(offboard_seen, "a HEARTBEAT in OFFBOARD");
    assert!(g.ignored_mode >= 15, "{g:?}");
    assert!(g.executed >= 40, "{g:?}");
    assert_eq!(g.mode_changes, 1);
}
