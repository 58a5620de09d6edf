//! # mavins-link
//!
//! The one crate that speaks MAVLink (the `mavlink` 0.21 crate, dialect
//! `ardupilotmega`, which includes `common`). Everything it exposes is
//! concrete: no other crate instantiates the generic connection types.
//!
//! - [`url`]: connection strings (`udpin:0.0.0.0:14550`, `tcpout:127.0.0.1:5760`,
//!   `serial:/dev/ttyACM0:921600`, …) ↔ [`LinkUrl`].
//! - [`connection`]: [`MavLink`], a tokio MAVLink 2 link —
//!   [`MavLink::open`], [`MavLink::send`], [`MavLink::try_recv`] (classifies
//!   errors: undecodable frame → counted, `Ok(None)`; I/O error → `Err`, reopen),
//!   [`MavLink::stats`]. [`MavLink::bind`] + [`PendingLink::connect`] split
//!   opening so a port-0 server can report its address first.
//! - [`frame`]: [`FrameParser`], a sans-I/O frame parser over bytes that
//!   counts CRC errors and other rejections; [`frame::encode_frame`].
//! - [`decode`]: pure functions from inbound sensor messages (HIGHRES_IMU,
//!   SCALED_IMU/2/3, RAW_IMU, GPS_RAW_INT, GPS2_RAW) to SI-unit
//!   [`DecodedImu`] / [`DecodedGps`] with the source's own time stamp, and on
//!   to `mavins_core::sample` types once the caller has aligned the clock.
//! - [`outbound`]: builders for what the programs send (HEARTBEAT as an
//!   onboard controller, STATUSTEXT, NAMED_VALUE_FLOAT,
//!   SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, TIMESYNC, ODOMETRY,
//!   VISION_POSITION_ESTIMATE, VISION_SPEED_ESTIMATE, GPS_INPUT,
//!   ESTIMATOR_STATUS).
//! - [`autopilot`]: the autopilot's side — builders for what PX4 and
//!   ArduPilot send (HEARTBEAT, HIGHRES_IMU, RAW_IMU, SCALED_IMU/2,
//!   GPS_RAW_INT, ATTITUDE, SYSTEM_TIME, SIMSTATE, EKF_STATUS_REPORT,
//!   COMMAND_ACK, TIMESYNC), each inverting its decoder, and decoders of the
//!   requests an autopilot acts on (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
//!   REQUEST_DATA_STREAM, TIMESYNC).
//! - [`signing`]: MAVLink 2 signing ([`signing::SigningKey`],
//!   [`signing::Signer`]) on the mavlink crate's `SigningData`; a link signs
//!   and verifies when [`LinkOptions::signing`] is set.
//! - [`estimate`]: ODOMETRY, VISION_POSITION_ESTIMATE and GPS_INPUT, built
//!   by a companion and decoded by an autopilot (or the simulator's scoring).
//! - [`mcap_read`]: recordings read back leniently and within bounds
//!   ([`mcap_read::read_lenient`]: a cut file reads to its last flush, a
//!   damaged or lying record ends the read with its reason).
//! - [`firmware`]: the autopilot's firmware version from AUTOPILOT_VERSION.
//! - [`modes`]: the flight modes ([`modes::FlightMode`]: mission, guided,
//!   hold) and their `custom_mode` numbers per stack and airframe —
//!   [`modes::custom_mode`], [`modes::flight_mode`].
//! - [`command`]: the command path — GUIDED / OFFBOARD and hold modes,
//!   DO_SET_MODE, SET_POSITION_TARGET_GLOBAL_INT built by a companion
//!   ([`command::set_position_target_global`]) and position-target
//!   setpoints decoded by an autopilot ([`command::decode_setpoint`]).
//! - [`plane_guided`]: ArduPlane's GUIDED, which flies a forced bank and a
//!   target altitude instead of position targets
//!   ([`plane_guided::bank_target`], [`plane_guided::altitude_target`],
//!   [`plane_guided::decode_forced_attitude`]).
//!
//! ```no_run
//! # async fn run() -> Result<(), Box<dyn std::error::Error>> {
//! use mavins_link::{decode, outbound, LinkUrl, MavLink};
//! let url: LinkUrl = "udpin:0.0.0.0:14550".parse()?;
//! let link = MavLink::open(&url).await?;
//! let opts = decode::DecodeOptions::default();
//! loop {
//!     let Some((header, msg)) = link.try_recv().await? else { continue };
//!     if let Some(Ok(decode::Decoded::Imu(imu))) = decode::decode(&msg, &opts) {
//!         // map imu.time into the common time base, then imu.to_sample(t_us)
//!     }
//!     // (in the programs, heartbeats come from a 1 Hz timer task sharing the link)
//!     let hb = outbound::heartbeat(mavins_link::dialect::MavState::MAV_STATE_ACTIVE);
//!     let me = outbound::header(header.system_id as u8, outbound::DEFAULT_COMPONENT_ID);
//!     link.send(&me, &hb).await?;
//! }
//! # }
//! ```

pub mod autopilot;
pub mod command;
pub mod connection;
pub mod decode;
pub mod ekf2_bias;
pub mod estimate;
pub mod firmware;
pub mod frame;
pub mod gcs;
pub mod mcap_read;
pub mod modes;
pub mod outbound;
pub mod params;
pub mod plane_guided;
pub mod signing;
pub mod url;

pub use connection::{LinkError, LinkOptions, LinkSigning, LinkStats, MavLink, PendingLink};
pub use decode::{DecodeError, Decoded, DecodedGps, DecodedImu, SourceTime};
pub use frame::{FrameParser, FrameStats};
pub use url::{LinkUrl, UrlError};

/// The generated `ardupilotmega` dialect (message structs, enums), for
/// callers that match on [`MavMessage`].
pub use mavlink::dialects::ardupilotmega as dialect;
/// A message of the `ardupilotmega` dialect.
pub use mavlink::dialects::ardupilotmega::MavMessage;
/// A MAVLink frame header: system id, component id, sequence number.
pub use mavlink::MavHeader;
