//! The node's side of `--maneuvers fly`: builds the [`Executor`] when the
//! autopilot is known, feeds it the messages the safety checks read, offers
//! it the advisor's choice, and sends what it returns.

use mavins_core::maneuver::{Candidate, VehicleKind};
use mavins_link::autopilot::{Airframe, Stack};
use mavins_link::command;
use mavins_link::dialect::{MavCmd, MavModeFlag, MavResult, MavSeverity};
use mavins_link::outbound::{self, MessageInterval};
use mavins_link::{MavHeader, MavMessage};
use tracing::{info, warn};

use super::Node;
use crate::advice::ManeuverMode;
use crate::autopilot::{Autopilot, AutopilotKind};
use crate::fly::{Executor, FlyAction};
use crate::pipeline::Role;
use crate::telemetry::{Event, EventKind};

/// RC_CHANNELS (65) is asked for at this rate in fly mode, Hz: the stick
/// takeover check reads it.
const RC_CHANNELS_HZ: f64 = 5.0;
/// RC_CHANNELS' message id.
const RC_CHANNELS_ID: u32 = 65;
/// VFR_HUD (74) is asked for at this rate from ArduPlane in fly mode, Hz:
/// its speed changes are flown relative to the airspeed.
const VFR_HUD_HZ: f64 = 4.0;
/// VFR_HUD's message id.
const VFR_HUD_ID: u32 = 74;
/// SYS_STATUS (1) is asked for at this rate from ArduPlane in fly mode,
/// Hz: a speed change needs its airspeed sensor.
const SYS_STATUS_HZ: f64 = 1.0;
/// SYS_STATUS' message id.
const SYS_STATUS_ID: u32 = 1;

impl Node {
    /// True when `--maneuvers fly` was given and the config asks for it.
    pub(super) fn fly_wanted(&self) -> bool {
        self.cfg.maneuvers.mode == ManeuverMode::Fly
    }

    /// The autopilot link is signed: fly mode with both consents and a
    /// signing key (the command path must be authenticated).
    pub(super) fn fly_signed(&self) -> bool {
        self.fly_wanted()
            && self.cfg.maneuvers.fly.enabled
            && self.fly_on_command_line
            && self.cfg.link.signing_key_file.is_some()
    }

    /// The autopilot was detected: the executor for it (PX4 or ArduPilot
    /// only), RC_CHANNELS for the stick check and, from ArduPlane, VFR_HUD
    /// (its speed changes are flown relative to its airspeed).
    pub(super) fn fly_on_autopilot(&mut self, ap: Autopilot) {
        if !self.fly_wanted() {
            return;
        }
        let stack = match ap.kind {
            AutopilotKind::Px4 => Stack::Px4,
            AutopilotKind::ArduPilot => Stack::ArduPilot,
            AutopilotKind::Other(_) => {
                warn!("fly mode needs a PX4 or ArduPilot autopilot; advising only");
                return;
            }
        };
        let airframe = match ap.vehicle_kind() {
            VehicleKind::Multirotor => Airframe::Multirotor,
            VehicleKind::Fixedwing => Airframe::FixedWing,
            VehicleKind::Rover => Airframe::Rover,
        };
        self.advisor
            .set_steering(mavins_link::command::steering(stack, airframe));
        self.fly = Some(Executor::new(
            self.cfg.maneuvers.fly,
            self.fly_on_command_line,
            self.cfg.maneuvers.limits.envelope(),
            stack,
            airframe,
            (ap.system_id, ap.component_id),
            self.cfg.gps.geoid_undulation_m,
        ));
        info!(
            enabled = self.cfg.maneuvers.fly.enabled,
            on_command_line = self.fly_on_command_line,
            "fly mode: executor ready"
        );
        let mut wanted = vec![(RC_CHANNELS_ID, RC_CHANNELS_HZ)];
        if command::steering(stack, airframe) == command::Steering::BankAndAltitude {
            wanted.push((VFR_HUD_ID, VFR_HUD_HZ));
            wanted.push((SYS_STATUS_ID, SYS_STATUS_HZ));
        }
        for (id, hz) in wanted {
            if let Ok(m) = outbound::set_message_interval(
                ap.system_id,
                ap.component_id,
                id,
                MessageInterval::from_hz(hz),
            ) {
                self.send_autopilot(m);
            }
        }
    }

    /// Every frame: what the safety checks read (the autopilot's HEARTBEAT
    /// and RC_CHANNELS; anyone's RC_CHANNELS_OVERRIDE; a GCS's pause or mode
    /// command).
    pub(super) fn fly_on_frame(
        &mut self,
        role: Role,
        local_us: u64,
        header: &MavHeader,
        msg: &MavMessage,
    ) {
        let Some(ap) = self.pipeline.autopilot().copied() else {
            return;
        };
        let our_sysid = self.our_header().system_id as u8;
        let our_compid = self.cfg.link.compid;
        let Some(fly) = self.fly.as_mut() else {
            return;
        };
        let from_autopilot = role == Role::Autopilot
            && header.system_id == u32::from(ap.system_id)
            && header.component_id == ap.component_id;
        match msg {
            MavMessage::HEARTBEAT(hb) if from_autopilot => fly.on_heartbeat(
                local_us,
                hb.base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                hb.custom_mode,
            ),
            MavMessage::RC_CHANNELS(rc) if from_autopilot => {
                fly.on_rc_channels(rc.chan1_raw, rc.chan2_raw, rc.chan4_raw)
            }
            MavMessage::VFR_HUD(hud) if from_autopilot => fly.on_vfr_hud(local_us, hud.airspeed),
            MavMessage::SYS_STATUS(s) if from_autopilot => fly.on_sys_status(
                local_us,
                s.onboard_control_sensors_present.bits(),
                s.onboard_control_sensors_enabled.bits(),
                s.onboard_control_sensors_health.bits(),
            ),
            MavMessage::RC_CHANNELS_OVERRIDE(_) => fly.on_rc_override(),
            // Only an ACK addressed to us (or to no one in particular) answers
            // our hand-back: one for a GCS's own mode command is not ours.
            MavMessage::COMMAND_ACK(ack)
                if from_autopilot
                    && (ack.target_system == our_sysid || ack.target_system == 0)
                    && (ack.target_component == our_compid || ack.target_component == 0) =>
            {
                let actions = fly.on_command_ack(ack.command, ack.result);
                self.fly_apply(local_us, actions);
            }
            MavMessage::COMMAND_LONG(c) if role == Role::Gcs => {
                let pause_cmd = c.command == MavCmd::MAV_CMD_DO_PAUSE_CONTINUE && c.param1 == 0.0;
                let pause =
                    pause_cmd && c.target_system == our_sysid && c.target_component == our_compid;
                // A mode command, or a pause, for the autopilot (or for
                // everyone): the operator's command stands.
                let to_autopilot = (c.target_system == ap.system_id || c.target_system == 0)
                    && (c.target_component == ap.component_id || c.target_component == 0);
                let for_autopilot =
                    to_autopilot && (c.command == MavCmd::MAV_CMD_DO_SET_MODE || pause_cmd);
                if pause || for_autopilot {
                    let was_flying = fly.flying();
                    if pause {
                        fly.on_gcs_pause();
                        let ack = command::command_ack(
                            c.command,
                            MavResult::MAV_RESULT_ACCEPTED,
                            // 0 (broadcast) for a 32-bit sender id.
                            u8::try_from(header.system_id).unwrap_or(0),
                            header.component_id,
                        );
                        self.broadcast(&ack);
                    } else {
                        fly.on_gcs_mode_command();
                    }
                    info!(pause, was_flying, "fly: GCS command");
                    let now = self.clock.now_us();
                    self.fly_tick(now, None);
                }
            }
            _ => {}
        }
    }

    /// The advisor chose `candidate`: offer it to the executor. Refused as
    /// not steerable (the vehicle's state: ArduPlane's airspeed, limits,
    /// sensor), the advisor avoids it for a while.
    pub(super) fn fly_offer(&mut self, now_us: u64, candidate: &Candidate) {
        let Some(nav) = self.pipeline.last_estimate().copied() else {
            return;
        };
        let health = *self.pipeline.health();
        let Some(fly) = self.fly.as_mut() else {
            return;
        };
        let actions = fly.offer(now_us, candidate, &nav, &health);
        let unsteerable = actions
            .iter()
            .any(|a| matches!(a, FlyAction::Refused(crate::fly::Refusal::NotSteerable(_))));
        if unsteerable {
            self.advisor.avoid(&candidate.name, now_us);
        }
        self.fly_apply(now_us, actions);
    }

    /// With each estimate (`nav`) and from the periodic supervision (None).
    pub(super) fn fly_tick(
        &mut self,
        now_us: u64,
        nav: Option<&mavins_core::estimator::NavOutput>,
    ) {
        let health = *self.pipeline.health();
        let Some(fly) = self.fly.as_mut() else {
            return;
        };
        let actions = fly.tick(now_us, nav, &health);
        self.fly_apply(now_us, actions);
    }

    /// True while a manoeuvre is flown (the advisor waits).
    pub(super) fn fly_busy(&self) -> bool {
        self.fly.as_ref().is_some_and(Executor::flying)
    }

    /// True while the calibration flight is flown (directly, or once the
    /// pilot engaged OFFBOARD after a PX4 pre-stream).
    pub(super) fn fly_calibrating(&self) -> bool {
        self.fly.as_ref().and_then(Executor::flying_name)
            == Some(crate::advice::CALIBRATION_FLIGHT_NAME)
    }

    fn fly_apply(&mut self, now_us: u64, actions: Vec<FlyAction>) {
        for a in actions {
            match a {
                FlyAction::Send(m) => self.send_autopilot(*m),
                FlyAction::Report(severity, text) => {
                    let ev = Event {
                        kind: EventKind::Fly,
                        severity,
                        text,
                    };
                    self.statustext(now_us, ev, false);
                }
                FlyAction::Refused(r) => {
                    // Refusals repeat with every advice: rate-limited.
                    let ev = Event {
                        kind: EventKind::FlyRefused,
                        severity: MavSeverity::MAV_SEVERITY_WARNING,
                        text: r.text(),
                    };
                    self.statustext(now_us, ev, true);
                }
            }
        }
    }

    /// The fly counters for the run summary.
    pub(super) fn fly_counters(&self) -> Option<crate::fly::FlyCounters> {
        self.fly.as_ref().map(|f| f.counters().clone())
    }
}
