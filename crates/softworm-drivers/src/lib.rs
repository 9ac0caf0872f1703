//! Host side of the softworm board link.
//!
//! **Owns**: the transports that carry the board protocol (`softworm-firmware-proto`) —
//! [`SerialTransport`] (COBS + CRC frames on a serial port), [`SlcanTransport`] (CAN frames as
//! Lawicel ASCII on a serial port) and [`SocketCanTransport`] — behind one [`Transport`] /
//! [`Link`] pair of traits; the [`BoardDriver`] (a tokio task: acks and retries, heartbeat,
//! per-channel configuration and mapping, sample streaming, statistics, disconnect detection
//! and automatic reconnection); [`DriverRig`], its [`softworm_hal::PressureRig`] adapter (the
//! conformance suite every rig must pass is `softworm-conformance`'s); and protocol 1.1's
//! host side: version negotiation, [`Capabilities`] and the refusal of a [`DriverConfig`]
//! beyond them ([`CapabilityError`]), the checked CAN form on CAN links.
//!
//! **Must not contain**: gait or physics logic. The driver executes [`softworm_hal::Command`]s
//! and reports [`softworm_hal::Sample`]s; what to command is the controller's business.
//!
//! ```no_run
//! use softworm_drivers::{BoardDriver, DriverConfig, SerialTransport};
//! use softworm_hal::{Command, PressureRig};
//! # async fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! let driver = BoardDriver::spawn(SerialTransport::new("/dev/ttyACM0"), DriverConfig::uniform(4, 150e3))?;
//! driver.wait_connected(std::time::Duration::from_secs(5)).await?;
//! let mut rig = driver.rig();
//! let mut cmd = Command::VENT_ALL;
//! cmd.vent_mask &= !1;
//! cmd.setpoint_pa[0] = 50e3;
//! rig.send(&cmd)?;
//! let newest = rig.poll()?;
//! # let _ = newest; driver.shutdown().await; Ok(()) }
//! ```

mod backend;
mod can;
mod capabilities;
mod driver;
mod error;
mod link;
mod rig;
mod serial;
pub mod slcan;
mod stats;

pub use backend::{BoardBackend, ThreadStart, TransportFactory};
pub use can::{SlcanTransport, SocketCanTransport};
pub use capabilities::{Capabilities, CapabilityError, ChannelCapability};
pub use driver::{BOARD_CHANNELS, BoardDriver, ChannelConfig, ConnectionState, DriverConfig};
pub use error::{DriverError, LinkError};
pub use link::{Link, LinkKind, LinkStats, Transport, recv};
pub use rig::DriverRig;
pub use serial::SerialTransport;
pub use stats::{DriverStats, LatencyHistogram, LatencySummary};
