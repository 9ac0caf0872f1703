//! Errors of the transports and of the driver.

use std::io;

/// Why a link could not be opened or stopped working.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    /// The transport cannot work on this machine at all (retrying will not help).
    #[error("unsupported transport: {0}")]
    Unsupported(String),
    /// The device could not be opened.
    #[error(
        "cannot open {device}: {reason} (check that the board is plugged in, the path is right \
         and no other program holds the port)"
    )]
    Open {
        /// The device path or interface name.
        device: String,
        /// What the operating system said.
        reason: String,
    },
    /// The named CAN interface does not exist.
    #[error(
        "no CAN interface named {0:?} (bring it up first, e.g. `ip link add dev vcan0 type vcan \
         && ip link set up vcan0`)"
    )]
    NoSuchInterface(String),
    /// Reading or writing the open device failed (port vanished, cable pulled).
    #[error("I/O error on {device}: {reason}")]
    Io {
        /// The device path or interface name.
        device: String,
        /// What the operating system said.
        reason: String,
    },
    /// The link was closed (its threads stopped).
    #[error("link to {0} is closed")]
    Closed(String),
    /// A message has no encoding on this link (e.g. `SetPressures` on CAN).
    #[error("cannot encode {msg} for {device}: {reason}")]
    Encode {
        /// The device.
        device: String,
        /// The message type.
        msg: String,
        /// The encoder's reason.
        reason: String,
    },
}

impl LinkError {
    pub(crate) fn io(device: &str, e: &io::Error) -> LinkError {
        LinkError::Io {
            device: device.to_owned(),
            reason: e.to_string(),
        }
    }

    /// Whether retrying the same transport later can help.
    pub fn is_retryable(&self) -> bool {
        !matches!(self, LinkError::Unsupported(_))
    }
}

/// Why a [`BoardDriver`](crate::BoardDriver) could not be started.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// The configuration is unusable.
    #[error("invalid driver configuration: {0}")]
    Config(String),
    /// `BoardDriver::spawn` was called outside a tokio runtime.
    #[error(
        "BoardDriver::spawn must be called from inside a tokio runtime (or use \
         BoardDriver::spawn_on with a runtime handle)"
    )]
    NoRuntime,
    /// Waiting for the connection timed out.
    #[error("the board did not connect within {seconds} s; last state: {state}")]
    ConnectTimeout {
        /// How long we waited.
        seconds: f64,
        /// The connection state at the end.
        state: String,
    },
    /// The driver gave up for good.
    #[error("the driver stopped: {0}")]
    Failed(String),
    /// The board cannot do what the configuration asks (the driver stopped and left the
    /// board vented).
    #[error("the board cannot do what the configuration asks: {0}")]
    Refused(crate::CapabilityError),
}
