//! The MCAP writer: ROS 2 profile, one schema per message type, one channel per topic.

use crate::attachment::Attachment;
use crate::msgs::{RosMessage, encode};
use crate::{RecordError, topics};
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::marker::PhantomData;

/// A topic registered with a [`Recorder`], typed by its message.
#[derive(Debug)]
pub struct Channel<M> {
    pub(crate) id: u16,
    pub(crate) _msg: PhantomData<fn(&M)>,
}

impl<M> Clone for Channel<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Channel<M> {}

/// Writes ROS 2 messages into an MCAP file (profile `ros2`, schema encoding `ros2msg`,
/// message encoding `cdr`, zstd-compressed chunks), which ROS 2 and MCAP tools open.
///
/// Call [`Recorder::finish`] at the end: it writes the summary and footer and reports a
/// failing sink. A recorder that is dropped tries the same but cannot report; a process that
/// is killed leaves the file without its open chunk and footer. What was written before the
/// last [`Recorder::flush`] (or a [`Recorder::flush_if_due`] that flushed) is then complete
/// on disk, and [`crate::recover`] turns it into a valid file.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: HashMap<&'static str, u16>,
    topics: HashMap<String, (u16, &'static str)>,
    sequences: HashMap<u16, u32>,
    flush_interval_ns: Option<u64>,
    last_flush_ns: Option<u64>,
    unflushed: bool,
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts a recording on `sink`.
    pub fn new(sink: W) -> Result<Recorder<W>, RecordError> {
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("softworm-record ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            // Compress on the caller's (the recorder thread's) own core: zstd worker threads
            // would compete with the control loop on a 2-core machine.
            .compression_threads(0)
            .create(sink)?;
        Ok(Recorder {
            writer,
            schemas: HashMap::new(),
            topics: HashMap::new(),
            sequences: HashMap::new(),
            flush_interval_ns: None,
            last_flush_ns: None,
            unflushed: false,
        })
    }

    /// Flush at least every `interval_ns` (`None`: only on [`Recorder::flush`]), counted on
    /// the times given to [`Recorder::flush_if_due`].
    pub fn with_flush_interval(mut self, interval_ns: Option<u64>) -> Recorder<W> {
        self.flush_interval_ns = interval_ns;
        self
    }

    /// Flushes ([`Recorder::flush`]) if the flush interval has passed at `now_ns` since the
    /// last flush and something was written since; returns whether it flushed. The first
    /// call only starts the clock. Call it after writes and on a timer (a quiet recorder
    /// flushes nothing by itself); a clock that steps back restarts the interval at `now_ns`.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        let Some(interval) = self.flush_interval_ns else {
            return Ok(false);
        };
        let last = match self.last_flush_ns {
            Some(last) if last <= now_ns => last,
            _ => {
                self.last_flush_ns = Some(now_ns);
                return Ok(false);
            }
        };
        if now_ns - last < interval {
            return Ok(false);
        }
        self.last_flush_ns = Some(now_ns);
        if !self.unflushed {
            return Ok(false);
        }
        self.flush()?;
        Ok(true)
    }

    /// Ends the open chunk (with its message index and CRC) and flushes the sink, so that
    /// everything recorded so far survives the process being killed (not a power cut: that
    /// needs the file synced, which is the shell's business).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush()?;
        self.unflushed = false;
        Ok(())
    }

    /// Registers a channel by its parts (for callers that hold the type as data).
    pub(crate) fn declare(
        &mut self,
        topic: &str,
        type_name: &'static str,
        definition: &'static str,
    ) -> Result<u16, RecordError> {
        if let Some(&(id, existing)) = self.topics.get(topic) {
            if existing != type_name {
                return Err(RecordError::TypeClash {
                    topic: topic.to_string(),
                    existing,
                    requested: type_name,
                });
            }
            return Ok(id);
        }
        topics::validate(topic)?;
        let schema = match self.schemas.get(type_name) {
            Some(&s) => s,
            None => {
                let s = self
                    .writer
                    .add_schema(type_name, "ros2msg", definition.as_bytes())?;
                self.schemas.insert(type_name, s);
                s
            }
        };
        let id = self
            .writer
            .add_channel(schema, topic, "cdr", &BTreeMap::new())?;
        self.topics.insert(topic.to_string(), (id, type_name));
        self.unflushed = true;
        Ok(id)
    }

    /// Writes an encoded payload with the caller's sequence number.
    pub(crate) fn write_encoded(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer.write_to_known_channel(&header, data)?;
        self.unflushed = true;
        Ok(())
    }

    /// Registers `topic` for messages of type `M` (idempotent for the same type; an error
    /// for another type or an invalid ROS name).
    pub fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<Channel<M>, RecordError> {
        let id = self.declare(topic, M::TYPE_NAME, M::DEFINITION)?;
        Ok(Channel {
            id,
            _msg: PhantomData,
        })
    }

    /// Records `msg` on `channel` at `log_time_ns` (also its publish time).
    pub fn write<M: RosMessage>(
        &mut self,
        channel: Channel<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        let data = encode(msg)?;
        let seq = self.sequences.entry(channel.id).or_insert(0);
        let sequence = *seq;
        *seq = seq.wrapping_add(1);
        self.write_encoded(channel.id, sequence, log_time_ns, &data)
    }

    /// [`Recorder::channel`] then [`Recorder::write`], for occasional messages.
    pub fn write_on<M: RosMessage>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        let ch = self.channel::<M>(topic)?;
        self.write(ch, log_time_ns, msg)
    }

    /// A named metadata record (e.g. the configuration the run used).
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.writer.write_metadata(&mcap::records::Metadata {
            name: name.to_string(),
            metadata: entries,
        })?;
        self.unflushed = true;
        Ok(())
    }

    /// An attachment (e.g. a configuration file the run used). It ends the open chunk.
    pub fn attach(&mut self, attachment: &Attachment) -> Result<(), RecordError> {
        self.writer.attach(&mcap::Attachment {
            log_time: attachment.log_time_ns,
            create_time: attachment.create_time_ns,
            name: attachment.name.clone(),
            media_type: attachment.media_type.clone(),
            data: std::borrow::Cow::Borrowed(&attachment.data),
        })?;
        self.unflushed = true;
        Ok(())
    }

    /// Writes the closing chunk, indexes, summary and footer, flushes the sink and returns
    /// it.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.writer.finish()?;
        let mut sink = self.writer.into_inner();
        sink.flush()?;
        Ok(sink)
    }
}
