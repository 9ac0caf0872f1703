#![doc = include_str!("../README.md")]

mod attachment;
pub mod events;
pub mod interfaces;
pub mod msgs;
pub mod read;
mod recorder;
mod recover;
mod rotate;
pub mod scene;
mod target;
pub mod topics;
mod worm;

pub use attachment::Attachment;
pub use recover::{Damage, MAX_CHUNK_DECODED_BYTES, RecoverError, RecoverReport, recover};
pub use rotate::{
    FileSummary, LIVE_FLUSH_INTERVAL_NS, ROTATION_METADATA, RotatingRecorder, RotationPolicy,
    SinkFactory,
};

pub use msgs::{
    Bool, DiagnosticArray, DiagnosticStatus, Float64, FluidPressure, Header, KeyValue,
    LifecycleState, LifecycleTransition, RosMessage, RosString, Time, TransitionEvent, decode,
    encode, secs_to_nanos,
};
pub use recorder::{Channel, Recorder};
pub use target::RecordTarget;
pub use worm::{WormFrame, WormRecorder};

/// What can go wrong while recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A message could not be serialised.
    #[error("cannot encode a message as CDR: {0}")]
    Encode(String),
    /// A payload is not a message of the asked type.
    #[error("cannot decode the CDR payload: {0}")]
    Decode(String),
    /// A topic name that ROS 2 would reject.
    #[error(
        "topic {topic:?} is not a valid ROS 2 name: {why} (use /a/b with letters, digits and _)"
    )]
    BadTopic {
        /// The name given.
        topic: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The topic already carries another message type.
    #[error("topic {topic} already carries {existing}, cannot also record {requested}")]
    TypeClash {
        /// The topic.
        topic: String,
        /// Its type so far.
        existing: &'static str,
        /// The type asked for now.
        requested: &'static str,
    },
    /// The MCAP writer or the sink failed.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// The sink failed outside the MCAP writer (e.g. flushing it at the end).
    #[error("the recording's sink failed: {0}")]
    Sink(#[from] std::io::Error),
    /// The shell's factory could not make the next file of a rotating recording.
    #[error("cannot create recording file {index}: {source} (check the folder and free space)")]
    CreateSink {
        /// The file's index.
        index: u32,
        /// Why.
        source: std::io::Error,
    },
    /// The shell's factory failed to take back a complete file.
    #[error("cannot close recording file {index}: {source}")]
    CloseSink {
        /// The file's index.
        index: u32,
        /// Why.
        source: std::io::Error,
    },
    /// A channel handle from another recorder.
    #[error("channel {0} was not registered with this recorder (use the handle it gave)")]
    UnknownChannel(u16),
    /// More channels than an MCAP file can number.
    #[error("too many channels: an MCAP file numbers at most 65535")]
    TooManyChannels,
    /// The recorder lost its open file after an earlier error.
    #[error("the recording has no open file after an earlier error (start a new one)")]
    Closed,
}

impl RecordError {
    /// The operating system's error underneath, if any (what the MCAP writer's own text
    /// leaves out).
    pub fn io_error(&self) -> Option<&std::io::Error> {
        match self {
            RecordError::Sink(e)
            | RecordError::CreateSink { source: e, .. }
            | RecordError::CloseSink { source: e, .. } => Some(e),
            RecordError::Mcap(mcap::McapError::Io(e)) => Some(e),
            _ => None,
        }
    }

    /// Whether the disk (or the user's quota) is full: worth telling apart from other
    /// failures, since freeing space is what fixes it.
    pub fn is_disk_full(&self) -> bool {
        self.io_error().is_some_and(io_is_disk_full)
    }
}

/// ENOSPC or EDQUOT, also when a compression stream has wrapped the OS error in an error of
/// its own (then the kind is `Other` and the OS error is only the wrapped one's).
fn io_is_disk_full(e: &std::io::Error) -> bool {
    if e.kind() == std::io::ErrorKind::StorageFull
        || e.kind() == std::io::ErrorKind::QuotaExceeded
        || matches!(e.raw_os_error(), Some(28 | 122))
    {
        return true;
    }
    let mut inner: Option<&(dyn std::error::Error + 'static)> =
        e.get_ref().map(|i| i as &(dyn std::error::Error + 'static));
    while let Some(i) = inner {
        if let Some(io) = i.downcast_ref::<std::io::Error>() {
            return io_is_disk_full(io);
        }
        inner = i.source();
    }
    // A wrapper that kept only the text of the OS error.
    let text = e.to_string();
    text.contains("(os error 28)") || text.contains("(os error 122)")
}

#[cfg(test)]
mod disk_full_tests {
    use super::io_is_disk_full;
    use std::io::Error;

    #[test]
    fn a_full_disk_is_seen_through_a_compression_streams_wrapper() {
        assert!(io_is_disk_full(&Error::from_raw_os_error(28)));
        assert!(io_is_disk_full(&Error::other(Error::from_raw_os_error(28))));
        assert!(io_is_disk_full(&Error::other(
            "No space left on device (os error 28)"
        )));
        assert!(!io_is_disk_full(&Error::from_raw_os_error(5)));
        assert!(!io_is_disk_full(&Error::other(Error::from_raw_os_error(
            13
        ))));
    }
}
