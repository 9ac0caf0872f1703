#![doc = include_str!("../README.md")]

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
