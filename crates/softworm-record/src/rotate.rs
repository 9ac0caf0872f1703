//! Recordings split into files by size or time, each file a complete MCAP on its own.
//!
//! [`RotatingRecorder`] decides *when* a new file starts; a [`SinkFactory`] from the shell
//! makes file N (so this crate still opens no files). Every file re-declares all schemas and
//! channels registered so far and repeats every metadata record and attachment, has its own
//! summary and index, and carries a `softworm.rotation` metadata record with its index. A
//! message goes to exactly one file; per-channel sequence numbers run on across files, so a
//! reader can check that nothing is missing or doubled at a seam.

use crate::attachment::Attachment;
use crate::msgs::{RosMessage, encode};
use crate::recorder::{Channel, Recorder};
use crate::{RecordError, topics};
use std::collections::{BTreeMap, HashMap};
use std::io::{self, Seek, SeekFrom, Write};
use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Makes the sink of file `index` (0, 1, 2, ...) of a rotating recording, and takes it back
/// when the file is complete. A closure `FnMut(u32) -> io::Result<W>` is one.
pub trait SinkFactory {
    /// The sink: a file (buffered) for the daemon, a `Cursor<Vec<u8>>` in tests.
    type Sink: Write + Seek;

    /// Creates the sink of file `index`.
    fn create(&mut self, index: u32) -> io::Result<Self::Sink>;

    /// Takes back file `index`, complete (summary and footer written, flushed). The default
    /// drops it; a shell may `sync_all` it or keep it.
    fn close(&mut self, index: u32, sink: Self::Sink) -> io::Result<()> {
        let _ = (index, sink);
        Ok(())
    }
}

impl<F, W> SinkFactory for F
where
    F: FnMut(u32) -> io::Result<W>,
    W: Write + Seek,
{
    type Sink = W;

    fn create(&mut self, index: u32) -> io::Result<W> {
        self(index)
    }
}

/// When a file is complete and the next one starts. Both limits may be set (whichever comes
/// first); neither means one file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RotationPolicy {
    /// Start a new file before the next message once a file holds this many bytes. Counted
    /// on the bytes that reached the sink: the open chunk reaches it when it ends (at a
    /// flush, or at 1 MiB uncompressed), so a file overshoots by up to one flush interval's
    /// worth of data.
    pub max_bytes: Option<u64>,
    /// Start a new file before a message stamped this long after the file's first stamp.
    pub max_duration_ns: Option<u64>,
}

/// What one complete file of a rotating recording holds.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FileSummary {
    /// Its index (the number given to [`SinkFactory::create`]).
    pub index: u32,
    /// Messages in it.
    pub messages: u64,
    /// Its size in bytes.
    pub bytes: u64,
    /// First and last message stamps (ns), if it has messages.
    pub time_range_ns: Option<(u64, u64)>,
}

/// A sink that knows how many bytes it holds (the largest position written), shared with
/// the recorder because the MCAP writer owns the sink.
struct Counted<W> {
    inner: W,
    position: u64,
    len: Arc<AtomicU64>,
}

impl<W> Counted<W> {
    fn new(inner: W) -> Counted<W> {
        Counted {
            inner,
            position: 0,
            len: Arc::new(AtomicU64::new(0)),
        }
    }
}

impl<W: Write> Write for Counted<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.position += n as u64;
        self.len.fetch_max(self.position, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Counted<W> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.position = self.inner.seek(pos)?;
        Ok(self.position)
    }
}

struct Declared {
    topic: String,
    type_name: &'static str,
    definition: &'static str,
}

struct OpenFile<S: Write + Seek> {
    rec: Recorder<Counted<S>>,
    len: Arc<AtomicU64>,
    /// The file's channel id for each declared channel (by declaration index).
    ids: Vec<u16>,
    first_ns: Option<u64>,
    last_ns: u64,
    messages: u64,
}

/// A recording over many files, cut by a [`RotationPolicy`], flushed on a timer given by
/// the caller's clock (see the module documentation).
pub struct RotatingRecorder<F: SinkFactory> {
    factory: F,
    policy: RotationPolicy,
    flush_interval_ns: Option<u64>,
    last_flush_ns: Option<u64>,
    open: Option<OpenFile<F::Sink>>,
    next_index: u32,
    declared: Vec<Declared>,
    by_topic: HashMap<String, usize>,
    sequences: Vec<u32>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    attachments: Vec<Attachment>,
    closed: Vec<FileSummary>,
}

impl<F: SinkFactory> RotatingRecorder<F> {
    /// Starts file 0. `flush_interval_ns`: see [`RotatingRecorder::flush_if_due`].
    pub fn new(
        factory: F,
        policy: RotationPolicy,
        flush_interval_ns: Option<u64>,
    ) -> Result<RotatingRecorder<F>, RecordError> {
        let mut r = RotatingRecorder {
            factory,
            policy,
            flush_interval_ns,
            last_flush_ns: None,
            open: None,
            next_index: 0,
            declared: Vec::new(),
            by_topic: HashMap::new(),
            sequences: Vec::new(),
            metadata: Vec::new(),
            attachments: Vec::new(),
            closed: Vec::new(),
        };
        r.open_next()?;
        Ok(r)
    }

    /// The index of the file being written.
    pub fn file_index(&self) -> u32 {
        self.next_index.saturating_sub(1)
    }

    /// The files completed so far.
    pub fn closed_files(&self) -> &[FileSummary] {
        &self.closed
    }

    /// Registers `topic` for messages of type `M`, in this file and every later one
    /// (idempotent for the same type; an error for another type or an invalid ROS name).
    pub fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<Channel<M>, RecordError> {
        if let Some(&i) = self.by_topic.get(topic) {
            let existing = self.declared[i].type_name;
            if existing != M::TYPE_NAME {
                return Err(RecordError::TypeClash {
                    topic: topic.to_string(),
                    existing,
                    requested: M::TYPE_NAME,
                });
            }
            return Ok(handle(i));
        }
        topics::validate(topic)?;
        let i = self.declared.len();
        if i >= usize::from(u16::MAX) {
            return Err(RecordError::TooManyChannels);
        }
        let file = self.file()?;
        let id = file.rec.declare(topic, M::TYPE_NAME, M::DEFINITION)?;
        file.ids.push(id);
        self.declared.push(Declared {
            topic: topic.to_string(),
            type_name: M::TYPE_NAME,
            definition: M::DEFINITION,
        });
        self.by_topic.insert(topic.to_string(), i);
        self.sequences.push(0);
        Ok(handle(i))
    }

    /// Records `msg` on `channel` at `log_time_ns`, in a new file first if the policy says
    /// this one is full.
    pub fn write<M: RosMessage>(
        &mut self,
        channel: Channel<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        let i = usize::from(channel.id);
        if i >= self.declared.len() {
            return Err(RecordError::UnknownChannel(channel.id));
        }
        let data = encode(msg)?;
        if self.is_full(log_time_ns) {
            self.rotate()?;
        }
        let sequence = self.sequences[i];
        let file = self.file()?;
        file.rec
            .write_encoded(file.ids[i], sequence, log_time_ns, &data)?;
        file.first_ns.get_or_insert(log_time_ns);
        file.last_ns = file.last_ns.max(log_time_ns);
        file.messages += 1;
        self.sequences[i] = sequence.wrapping_add(1);
        Ok(())
    }

    /// [`RotatingRecorder::channel`] then [`RotatingRecorder::write`].
    pub fn write_on<M: RosMessage>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        let ch = self.channel::<M>(topic)?;
        self.write(ch, log_time_ns, msg)
    }

    /// A metadata record, in this file and repeated in every later one.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.file()?.rec.metadata(name, entries.clone())?;
        self.metadata.push((name.to_string(), entries));
        Ok(())
    }

    /// An attachment, in this file and repeated in every later one.
    pub fn attach(&mut self, attachment: Attachment) -> Result<(), RecordError> {
        self.file()?.rec.attach(&attachment)?;
        self.attachments.push(attachment);
        Ok(())
    }

    /// Flushes the open file if `flush_interval_ns` has passed at `now_ns` since the last
    /// flush (the first call starts the clock; a clock that steps back restarts it), and
    /// starts a new file if the time limit has passed. Returns whether it flushed. Call it
    /// after writes and on a timer: everything recorded more than one interval before a
    /// kill is then on disk.
    pub fn flush_if_due(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        if self.is_full(now_ns) {
            self.rotate()?;
        }
        let Some(interval) = self.flush_interval_ns else {
            return Ok(false);
        };
        match self.last_flush_ns {
            Some(last) if last <= now_ns && now_ns - last < interval => Ok(false),
            Some(last) if last <= now_ns => {
                self.last_flush_ns = Some(now_ns);
                self.file()?.rec.flush()?;
                Ok(true)
            }
            _ => {
                self.last_flush_ns = Some(now_ns);
                Ok(false)
            }
        }
    }

    /// Ends the open chunk and flushes the open file now.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.file()?.rec.flush()
    }

    /// Completes the open file and starts the next one now.
    pub fn rotate(&mut self) -> Result<(), RecordError> {
        self.close_open()?;
        self.open_next()
    }

    /// Completes the open file; returns every file's summary.
    pub fn finish(mut self) -> Result<Vec<FileSummary>, RecordError> {
        self.close_open()?;
        Ok(std::mem::take(&mut self.closed))
    }

    fn is_full(&self, now_ns: u64) -> bool {
        let Some(f) = &self.open else {
            return false;
        };
        if f.messages == 0 {
            // An empty file is never cut: it would just repeat the declarations.
            return false;
        }
        let by_size = self
            .policy
            .max_bytes
            .is_some_and(|max| f.len.load(Ordering::Relaxed) >= max);
        let by_time = match (self.policy.max_duration_ns, f.first_ns) {
            (Some(max), Some(first)) => now_ns.saturating_sub(first) >= max,
            _ => false,
        };
        by_size || by_time
    }

    fn file(&mut self) -> Result<&mut OpenFile<F::Sink>, RecordError> {
        self.open.as_mut().ok_or(RecordError::Closed)
    }

    fn open_next(&mut self) -> Result<(), RecordError> {
        let index = self.next_index;
        let sink = self
            .factory
            .create(index)
            .map_err(|e| RecordError::CreateSink { index, source: e })?;
        self.next_index += 1;
        let counted = Counted::new(sink);
        let len = Arc::clone(&counted.len);
        let mut rec = Recorder::new(counted)?;
        rec.metadata(
            ROTATION_METADATA,
            BTreeMap::from([("file_index".to_string(), index.to_string())]),
        )?;
        for (name, entries) in &self.metadata {
            rec.metadata(name, entries.clone())?;
        }
        for a in &self.attachments {
            rec.attach(a)?;
        }
        let mut ids = Vec::with_capacity(self.declared.len());
        for d in &self.declared {
            ids.push(rec.declare(&d.topic, d.type_name, d.definition)?);
        }
        self.open = Some(OpenFile {
            rec,
            len,
            ids,
            first_ns: None,
            last_ns: 0,
            messages: 0,
        });
        Ok(())
    }

    fn close_open(&mut self) -> Result<(), RecordError> {
        let Some(f) = self.open.take() else {
            return Ok(());
        };
        let index = self.next_index - 1;
        let counted = f.rec.finish()?;
        self.closed.push(FileSummary {
            index,
            messages: f.messages,
            bytes: counted.len.load(Ordering::Relaxed),
            time_range_ns: f.first_ns.map(|first| (first, f.last_ns)),
        });
        self.factory
            .close(index, counted.inner)
            .map_err(|e| RecordError::CloseSink { index, source: e })
    }
}

/// The flush interval for a live recording that must lose nothing older than 1 s when the
/// process is killed: 0.9 s, leaving 100 ms for the time between two calls of
/// `flush_if_due` and for the flush itself (the loss bound is the interval plus that).
pub const LIVE_FLUSH_INTERVAL_NS: u64 = 900_000_000;

/// The metadata record every file of a rotating recording carries: `file_index`.
pub const ROTATION_METADATA: &str = "softworm.rotation";

fn handle<M>(i: usize) -> Channel<M> {
    // `channel` keeps the count below u16::MAX.
    Channel {
        id: i as u16,
        _msg: PhantomData,
    }
}
