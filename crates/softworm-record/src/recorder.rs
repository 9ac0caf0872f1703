//! The MCAP writer: ROS 2 profile, one schema per message type, one channel per topic.

use crate::msgs::{RosMessage, encode};
use crate::{RecordError, topics};
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::marker::PhantomData;

/// A topic registered with a [`Recorder`], typed by its message.
#[derive(Debug)]
pub struct Channel<M> {
    id: u16,
    _msg: PhantomData<fn(&M)>,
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
/// is killed leaves the file without its last chunk and footer.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: HashMap<&'static str, u16>,
    topics: HashMap<String, (u16, &'static str)>,
    sequences: HashMap<u16, u32>,
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts a recording on `sink`.
    pub fn new(sink: W) -> Result<Recorder<W>, RecordError> {
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("softworm-record ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(sink)?;
        Ok(Recorder {
            writer,
            schemas: HashMap::new(),
            topics: HashMap::new(),
            sequences: HashMap::new(),
        })
    }

    /// Registers `topic` for messages of type `M` (idempotent for the same type; an error
    /// for another type or an invalid ROS name).
    pub fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<Channel<M>, RecordError> {
        if let Some(&(id, existing)) = self.topics.get(topic) {
            if existing != M::TYPE_NAME {
                return Err(RecordError::TypeClash {
                    topic: topic.to_string(),
                    existing,
                    requested: M::TYPE_NAME,
                });
            }
            return Ok(Channel {
                id,
                _msg: PhantomData,
            });
        }
        topics::validate(topic)?;
        let schema = match self.schemas.get(M::TYPE_NAME) {
            Some(&s) => s,
            None => {
                let s =
                    self.writer
                        .add_schema(M::TYPE_NAME, "ros2msg", M::DEFINITION.as_bytes())?;
                self.schemas.insert(M::TYPE_NAME, s);
                s
            }
        };
        let id = self
            .writer
            .add_channel(schema, topic, "cdr", &BTreeMap::new())?;
        self.topics.insert(topic.to_string(), (id, M::TYPE_NAME));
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
        let header = mcap::records::MessageHeader {
            channel_id: channel.id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        *seq = seq.wrapping_add(1);
        self.writer.write_to_known_channel(&header, &data)?;
        Ok(())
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
        Ok(())
    }

    /// Writes the closing chunk, indexes, summary and footer, and returns the sink.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}
