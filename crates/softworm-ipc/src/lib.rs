#![doc = include_str!("../README.md")]

pub mod client;
pub mod payload;
pub mod pipe;
pub mod relay;
pub mod safety;
pub mod security;
pub mod server;
pub mod stepper;

pub use client::Client;
pub use payload::{Command, CommandKind, EventWire, Reply, SegmentWire, WormState, flags, health};
pub use safety::{SafetyCommand, SafetyServer};
pub use server::{IpcOptions, IpcServer, RelayMode};

use iceoryx2::prelude::*;

/// The iceoryx2 service flavour: inter-process, one thread per port.
#[allow(non_camel_case_types)]
pub(crate) type iox = ipc::Service;

/// What went wrong, in words that say what to do.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// No daemon serves the services (not running, another prefix, another user).
    #[error("{0}")]
    Absent(String),
    /// The options are off.
    #[error("ipc configuration: {0}")]
    Config(String),
    /// iceoryx2 refused to create a node or port.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// The services exist and are served by another live daemon.
    #[error("{0}")]
    Taken(String),
}

impl IpcError {
    fn taken(name: &ServiceName, e: impl std::fmt::Debug) -> IpcError {
        IpcError::Taken(format!(
            "cannot create the iceoryx2 service {name:?} ({e:?}): another wormd serves it; stop it or set another [ipc] service_prefix"
        ))
    }
}

/// The three service names under one prefix.
pub struct ServiceNames {
    /// `<prefix>/state`.
    pub state: ServiceName,
    /// `<prefix>/events`.
    pub events: ServiceName,
    /// `<prefix>/command`.
    pub command: ServiceName,
}

impl ServiceNames {
    /// Checks the prefix (letters, digits, `_`, `-`, `/`; at most 64) and builds the names.
    pub fn new(prefix: &str) -> Result<ServiceNames, IpcError> {
        if prefix.is_empty()
            || prefix.len() > 64
            || !prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/'))
        {
            return Err(IpcError::Config(format!(
                "service prefix must be 1 to 64 letters, digits, '_', '-' or '/', got {prefix:?}"
            )));
        }
        let name = |s: &str| {
            ServiceName::new(&format!("{prefix}/{s}"))
                .map_err(|e| IpcError::Config(format!("service name {prefix}/{s}: {e:?}")))
        };
        Ok(ServiceNames {
            state: name("state")?,
            events: name("events")?,
            command: name("command")?,
        })
    }
}

/// Quietens iceoryx2's own console output (it would print "No config file was loaded" to
/// every peer; the defaults are what softworm wants) and prepares the runtime folder.
pub(crate) fn prepare() -> Result<(), IpcError> {
    set_log_level_from_env_or(LogLevel::Error);
    security::prepare_runtime_folder(std::path::Path::new(security::RUNTIME_FOLDER))
        .map_err(IpcError::Config)
}

pub(crate) fn node(name: &str) -> Result<Node<iox>, IpcError> {
    let n = NodeName::new(name).map_err(|e| IpcError::Config(format!("node name: {e:?}")))?;
    NodeBuilder::new()
        .name(&n)
        // The shells handle SIGINT/SIGTERM themselves.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<iox>()
        .map_err(|e| IpcError::Port(format!("cannot create a node: {e:?}")))
}

/// Removes what peers killed without a goodbye left in `/dev/shm` and the runtime folder;
/// returns how many dead nodes were cleaned up.
pub fn remove_stale() -> usize {
    let mut n = 0;
    let _ = Node::<iox>::list(Config::global_config(), |state| {
        if let NodeState::<iox>::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            n += 1;
        }
        CallbackProgression::Continue
    });
    n
}
