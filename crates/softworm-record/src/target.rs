//! One trait for "somewhere messages are recorded", so the worm's topics
//! ([`crate::WormRecorder`]) fill a single file ([`Recorder`]) or a rotating series
//! ([`RotatingRecorder`]) alike.

use crate::recorder::{Channel, Recorder};
use crate::rotate::{RotatingRecorder, SinkFactory};
use crate::{RecordError, RosMessage};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// What [`crate::WormRecorder`] needs of a recorder.
pub trait RecordTarget {
    /// Registers `topic` for messages of type `M`.
    fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<Channel<M>, RecordError>;
    /// Records `msg` on `channel` at `log_time_ns`.
    fn write<M: RosMessage>(
        &mut self,
        channel: Channel<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError>;
    /// A named metadata record.
    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError>;
    /// Flushes if the flush interval has passed at `now_ns`; returns whether it did.
    fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecordError>;
}

impl<W: Write + Seek> RecordTarget for Recorder<W> {
    fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<Channel<M>, RecordError> {
        Recorder::channel(self, topic)
    }
    fn write<M: RosMessage>(
        &mut self,
        channel: Channel<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        Recorder::write(self, channel, log_time_ns, msg)
    }
    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        Recorder::metadata(self, name, entries)
    }
    fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        Recorder::flush_if_due(self, now_ns)
    }
}

impl<F: SinkFactory> RecordTarget for RotatingRecorder<F> {
    fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<Channel<M>, RecordError> {
        RotatingRecorder::channel(self, topic)
    }
    fn write<M: RosMessage>(
        &mut self,
        channel: Channel<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        RotatingRecorder::write(self, channel, log_time_ns, msg)
    }
    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        RotatingRecorder::metadata(self, name, entries)
    }
    fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        RotatingRecorder::flush_if_due(self, now_ns)
    }
}
