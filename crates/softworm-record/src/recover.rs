//! Recovery of an unfinished or damaged MCAP file: one linear pass that keeps every record
//! it can prove complete and writes them to a new, valid, indexed file.
//!
//! A recorder killed with SIGKILL leaves its data section without the open chunk (whose
//! header still holds the placeholder length), without the data-end record, summary and
//! footer. Readers that seek to the footer refuse such a file. [`recover`] reads records
//! from the start, as the MCAP specification lays them out (opcode, length, body); a chunk
//! counts only when its length fits the file, it decompresses to exactly the size it
//! declares and its CRC matches, so a torn or flipped chunk is discarded whole and never
//! yields half-trusted messages. After damage the pass looks for the next record it can
//! verify by CRC (a chunk or an attachment, or a metadata record whose fields fill it
//! exactly) and carries on from there. Schemas, channels, messages (with their sequence
//! numbers and times), metadata and attachments are copied with their original ids; the
//! output's summary and indexes are built anew.

use crate::RecordError;
use mcap::records::{self, MessageHeader, Record};
use std::collections::HashMap;
use std::fmt;
use std::io::{Read, Seek, Write};

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_ATTACHMENT: u8 = 0x09;
const OP_METADATA: u8 = 0x0C;
const OP_DATA_END: u8 = 0x0F;
/// Opening and length of every record.
const RECORD_HEAD: usize = 9;
/// A chunk that claims more than this uncompressed is not believed (the recorder writes
/// chunks of about 1 MiB).
const MAX_CHUNK_BYTES: u64 = 1 << 30;
/// How many damaged places the report lists one by one (all are counted).
const MAX_DAMAGE_LISTED: usize = 64;

/// Why recovery could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// Reading the input failed.
    #[error("cannot read the recording: {0}")]
    Read(std::io::Error),
    /// The input is not an MCAP file at all.
    #[error("not an MCAP file: {0}")]
    NotMcap(String),
    /// Writing the recovered file failed.
    #[error("cannot write the recovered file: {0}")]
    Write(#[from] RecordError),
}

impl From<mcap::McapError> for RecoverError {
    fn from(e: mcap::McapError) -> RecoverError {
        RecoverError::Write(RecordError::Mcap(e))
    }
}

/// A stretch of the input that was left out, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Damage {
    /// Where it starts (bytes from the start of the file).
    pub offset: u64,
    /// How long it is.
    pub bytes: u64,
    /// Why it was left out.
    pub why: String,
}

/// What [`recover`] found and kept.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecoverReport {
    /// The input's profile (`ros2` for softworm's recordings; empty if its header was lost).
    pub profile: String,
    /// Bytes read.
    pub bytes_in: u64,
    /// Whether the input ended properly (data-end record, then a footer).
    pub had_footer: bool,
    /// Messages written to the output.
    pub messages: u64,
    /// Messages left out because their channel was never declared in what survived.
    pub messages_without_channel: u64,
    /// Schema or channel ids declared again with other content (the first is kept).
    pub conflicting_declarations: u64,
    /// Chunks whose messages were kept.
    pub chunks: u64,
    /// Chunks left out (torn, failing their CRC or not decompressing).
    pub chunks_discarded: u64,
    /// Schemas kept.
    pub schemas: u64,
    /// Channels kept.
    pub channels: u64,
    /// Metadata records kept.
    pub metadata: u64,
    /// Attachments kept.
    pub attachments: u64,
    /// Bytes of the data section left out (the unfinished chunk, torn or damaged records).
    pub bytes_discarded: u64,
    /// Log times of the first and last kept message (ns), if any.
    pub time_range_ns: Option<(u64, u64)>,
    /// The places left out, in file order (the first 64).
    pub damage: Vec<Damage>,
}

impl RecoverReport {
    fn discard(&mut self, offset: usize, bytes: usize, why: impl Into<String>) {
        self.bytes_discarded += bytes as u64;
        if self.damage.len() < MAX_DAMAGE_LISTED {
            self.damage.push(Damage {
                offset: offset as u64,
                bytes: bytes as u64,
                why: why.into(),
            });
        }
    }
}

impl fmt::Display for RecoverReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "messages recovered: {} (from {} chunks; {} chunks discarded)",
            self.messages, self.chunks, self.chunks_discarded
        )?;
        writeln!(
            f,
            "schemas {}, channels {}, metadata {}, attachments {}",
            self.schemas, self.channels, self.metadata, self.attachments
        )?;
        match self.time_range_ns {
            Some((a, b)) => writeln!(
                f,
                "time range: {a} .. {b} ns ({:.3} s)",
                (b - a) as f64 * 1e-9
            )?,
            None => writeln!(f, "time range: none (no messages)")?,
        }
        writeln!(
            f,
            "bytes: {} read, {} discarded; the input {}",
            self.bytes_in,
            self.bytes_discarded,
            if self.had_footer {
                "was complete (footer present)"
            } else {
                "had no footer (unfinished)"
            }
        )?;
        if self.messages_without_channel > 0 {
            writeln!(
                f,
                "messages without a surviving channel declaration (left out): {}",
                self.messages_without_channel
            )?;
        }
        if self.conflicting_declarations > 0 {
            writeln!(
                f,
                "schema or channel ids redeclared with other content (first kept): {}",
                self.conflicting_declarations
            )?;
        }
        for d in &self.damage {
            writeln!(f, "  left out {} bytes at {}: {}", d.bytes, d.offset, d.why)?;
        }
        Ok(())
    }
}

/// A record read from the input, owned.
enum Item {
    Schema(records::SchemaHeader, Vec<u8>),
    Channel(records::Channel),
    Message(MessageHeader, Vec<u8>),
    /// The records of a verified chunk, in order (schemas, channels, messages).
    Chunk(Vec<Item>),
    Attachment(mcap::Attachment<'static>),
    Metadata(records::Metadata),
    DataEnd,
    Footer,
    /// An index, statistics, a summary record or an unknown opcode: rebuilt or ignored.
    Skip,
}

/// Reads `reader` to its end and writes every complete record it holds to `writer` as a
/// new MCAP file (see the module documentation). Fails only if the input cannot be read,
/// does not start like an MCAP file, or the output cannot be written; damage inside the
/// file is reported, not an error.
pub fn recover<R: Read, W: Write + Seek>(
    mut reader: R,
    writer: W,
) -> Result<RecoverReport, RecoverError> {
    let mut buf = Vec::new();
    reader.read_to_end(&mut buf).map_err(RecoverError::Read)?;
    let mut report = RecoverReport {
        bytes_in: buf.len() as u64,
        ..RecoverReport::default()
    };
    if buf.len() < MAGIC.len() {
        return Err(RecoverError::NotMcap(format!(
            "{} bytes, shorter than the 8-byte MCAP magic",
            buf.len()
        )));
    }
    if &buf[..MAGIC.len()] != MAGIC {
        return Err(RecoverError::NotMcap(
            "it does not start with the MCAP magic (\\x89MCAP0\\r\\n)".into(),
        ));
    }
    let mut pos = MAGIC.len();
    let mut library = String::new();
    if let Some((OP_HEADER, body, next)) = record_at(&buf, pos) {
        match mcap::parse_record(OP_HEADER, body) {
            Ok(Record::Header(h)) if 8 + h.profile.len() + h.library.len() == body.len() => {
                report.profile = h.profile;
                library = h.library;
                pos = next;
            }
            _ => {
                // Its length may be what is damaged: look for the next record that proves
                // itself rather than trusting it.
                let next = resync(&buf, pos + 1);
                report.discard(pos, next - pos, "the header record does not parse");
                pos = next;
            }
        }
    }
    let mut out = Output::new(writer, &report.profile, &library)?;

    while pos < buf.len() {
        match item_at(&buf, pos, false) {
            Ok((item, next)) => {
                let ended = matches!(item, Item::DataEnd | Item::Footer);
                out.apply(item, &mut report)?;
                pos = next;
                if ended {
                    // After the data section come the summary and footer, which are not
                    // copied: the output gets its own.
                    report.had_footer = ends_with_footer(&buf);
                    break;
                }
            }
            Err(why) => {
                if why.chunk {
                    report.chunks_discarded += 1;
                }
                let next = resync(&buf, pos + 1);
                report.discard(pos, next - pos, why.text);
                pos = next;
            }
        }
    }
    out.finish()?;
    Ok(report)
}

/// Whether the file ends with a footer record and the closing magic.
fn ends_with_footer(buf: &[u8]) -> bool {
    // Footer: opcode, length 20, a 20-byte body, then the magic.
    let Some(start) = buf.len().checked_sub(RECORD_HEAD + 20 + MAGIC.len()) else {
        return false;
    };
    buf.ends_with(MAGIC) && record_at(buf, start).is_some_and(|(op, _, _)| op == OP_FOOTER)
}

/// The record at `pos`: opcode, body, and where the next begins; `None` if it does not fit.
fn record_at(buf: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let head = buf.get(pos..pos.checked_add(RECORD_HEAD)?)?;
    let len = u64::from_le_bytes(head[1..9].try_into().ok()?);
    let start = pos + RECORD_HEAD;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    let body = buf.get(start..end)?;
    Some((head[0], body, end))
}

struct Why {
    text: String,
    chunk: bool,
}

fn why(text: impl Into<String>) -> Why {
    Why {
        text: text.into(),
        chunk: false,
    }
}

/// The record at `pos`, checked. With `strict` (looking for a place to resume after
/// damage) only records that prove themselves are accepted: a chunk or attachment with a
/// CRC that matches, a metadata record its fields fill exactly, a data-end record.
fn item_at(buf: &[u8], pos: usize, strict: bool) -> Result<(Item, usize), Why> {
    if buf.len() - pos < RECORD_HEAD {
        return Err(why(format!(
            "a torn record: {} bytes at the end, fewer than a record's 9-byte opening",
            buf.len() - pos
        )));
    }
    let op = buf[pos];
    let Some((_, body, next)) = record_at(buf, pos) else {
        let mut w = why(format!(
            "a record (opcode 0x{op:02x}) longer than the rest of the file: torn, or its length \
             is damaged{}",
            if op == OP_CHUNK {
                " (an unfinished chunk: the writer was stopped before ending it)"
            } else {
                ""
            }
        ));
        w.chunk = op == OP_CHUNK;
        return Err(w);
    };
    if strict && !matches!(op, OP_CHUNK | OP_ATTACHMENT | OP_METADATA | OP_DATA_END) {
        return Err(why("not a verifiable record"));
    }
    let item = match op {
        OP_CHUNK => Item::Chunk(chunk(body, strict).map_err(|text| Why { text, chunk: true })?),
        OP_ATTACHMENT => Item::Attachment(attachment(body, strict).map_err(why)?),
        OP_METADATA => match mcap::parse_record(op, body) {
            Ok(Record::Metadata(m)) if metadata_len(&m) == body.len() => Item::Metadata(m),
            Ok(_) => return Err(why("a metadata record that its fields do not fill")),
            Err(e) => return Err(why(format!("a metadata record that does not parse: {e}"))),
        },
        OP_DATA_END if body.len() == 4 => Item::DataEnd,
        OP_DATA_END => return Err(why("a data-end record of the wrong length")),
        OP_FOOTER => Item::Footer,
        OP_SCHEMA | OP_CHANNEL | OP_MESSAGE => plain(op, body).map_err(why)?,
        // The header belongs at the start only; indexes, statistics and summary records
        // are rebuilt; unknown opcodes are to be skipped (MCAP specification).
        _ => Item::Skip,
    };
    Ok((item, next))
}

/// A schema, channel or message record. Schemas and channels must fill their record
/// exactly: a record that parses but leaves bytes over had its length damaged.
fn plain(op: u8, body: &[u8]) -> Result<Item, String> {
    let unfilled = || format!("record 0x{op:02x} is not filled by its fields (damaged)");
    match mcap::parse_record(op, body) {
        Ok(Record::Schema { header, data }) => {
            if 2 + 4 + header.name.len() + 4 + header.encoding.len() + 4 + data.len() != body.len()
            {
                return Err(unfilled());
            }
            Ok(Item::Schema(header, data.into_owned()))
        }
        Ok(Record::Channel(c)) => {
            let map: usize = c.metadata.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
            if 2 + 2 + 4 + c.topic.len() + 4 + c.message_encoding.len() + 4 + map != body.len() {
                return Err(unfilled());
            }
            Ok(Item::Channel(c))
        }
        Ok(Record::Message { header, data }) => Ok(Item::Message(header, data.into_owned())),
        Ok(_) => Err(format!("record 0x{op:02x} parsed as another kind")),
        Err(e) => Err(format!("record 0x{op:02x} does not parse: {e}")),
    }
}

/// A chunk's records, if the chunk is whole: it decompresses to exactly its declared size
/// and (unless its writer left the CRC at 0) matches its CRC.
fn chunk(body: &[u8], strict: bool) -> Result<Vec<Item>, String> {
    let (header, data) = match mcap::parse_record(OP_CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err("a chunk that parses as another record".into()),
        Err(e) => return Err(format!("a chunk whose header does not parse: {e}")),
    };
    if 8 * 4 + 4 + 4 + header.compression.len() + data.len() != body.len() {
        return Err("a chunk whose fields do not fill it (damaged)".into());
    }
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "a chunk claiming {} bytes uncompressed (more than 1 GiB: damaged)",
            header.uncompressed_size
        ));
    }
    if strict && header.uncompressed_crc == 0 {
        return Err("a chunk without a CRC cannot prove itself".into());
    }
    let raw: Vec<u8> = match header.compression.as_str() {
        "" => data.into_owned(),
        "zstd" => {
            let mut out = Vec::new();
            let decoder = zstd::stream::read::Decoder::with_buffer(&data[..])
                .map_err(|e| format!("a zstd chunk that cannot be opened: {e}"))?;
            decoder
                .take(header.uncompressed_size + 1)
                .read_to_end(&mut out)
                .map_err(|e| format!("a zstd chunk that does not decompress: {e}"))?;
            out
        }
        other => {
            return Err(format!(
                "a chunk compressed with {other:?}, which this build does not read (zstd or none)"
            ));
        }
    };
    if raw.len() as u64 != header.uncompressed_size {
        return Err(format!(
            "a chunk that decompresses to {} bytes, not the {} it declares",
            raw.len(),
            header.uncompressed_size
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&raw) != header.uncompressed_crc {
        return Err("a chunk whose CRC does not match (damaged)".into());
    }
    let mut items = Vec::new();
    let mut pos = 0;
    while pos < raw.len() {
        let Some((op, body, next)) = record_at(&raw, pos) else {
            return Err("a chunk whose last record is torn".into());
        };
        match op {
            OP_SCHEMA | OP_CHANNEL | OP_MESSAGE => items.push(plain(op, body)?),
            // Nothing else belongs in a chunk; skipping it is what readers do.
            _ => {}
        }
        pos = next;
    }
    Ok(items)
}

/// An attachment record, parsed here because its CRC is the proof that it is whole.
fn attachment(body: &[u8], strict: bool) -> Result<mcap::Attachment<'static>, String> {
    let mut r = Fields { buf: body, pos: 0 };
    let bad = || "an attachment record that does not parse (torn or damaged)".to_string();
    let log_time = r.u64().ok_or_else(bad)?;
    let create_time = r.u64().ok_or_else(bad)?;
    let name = r.string().ok_or_else(bad)?;
    let media_type = r.string().ok_or_else(bad)?;
    let len = r.u64().ok_or_else(bad)?;
    let data = r
        .bytes(usize::try_from(len).map_err(|_| bad())?)
        .ok_or_else(bad)?;
    let covered = r.pos;
    let crc = r.u32().ok_or_else(bad)?;
    if r.pos != body.len() {
        return Err("an attachment record with bytes after its CRC".into());
    }
    if crc == 0 && strict {
        return Err("an attachment without a CRC cannot prove itself".into());
    }
    if crc != 0 && crc32fast::hash(&body[..covered]) != crc {
        return Err("an attachment whose CRC does not match (damaged)".into());
    }
    Ok(mcap::Attachment {
        log_time,
        create_time,
        name,
        media_type,
        data: std::borrow::Cow::Owned(data.to_vec()),
    })
}

/// Little-endian fields of a record body, bounds-checked.
struct Fields<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Fields<'a> {
    fn bytes(&mut self, n: usize) -> Option<&'a [u8]> {
        let b = self.buf.get(self.pos..self.pos.checked_add(n)?)?;
        self.pos += n;
        Some(b)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.bytes(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.bytes(8)?.try_into().ok()?))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.bytes(n)?.to_vec()).ok()
    }
}

/// The body length a metadata record's fields take.
fn metadata_len(m: &records::Metadata) -> usize {
    4 + m.name.len()
        + 4
        + m.metadata
            .iter()
            .map(|(k, v)| 8 + k.len() + v.len())
            .sum::<usize>()
}

/// The first position at or after `from` where a record proves itself (see [`item_at`]),
/// or the end of the file.
fn resync(buf: &[u8], from: usize) -> usize {
    (from..buf.len())
        .find(|&p| {
            matches!(buf[p], OP_CHUNK | OP_ATTACHMENT | OP_METADATA | OP_DATA_END)
                && record_at(buf, p).is_some()
                && item_at(buf, p, true).is_ok()
        })
        .unwrap_or(buf.len())
}

/// The recovered file being written, with the schemas and channels it holds.
struct Output<W: Write + Seek> {
    writer: mcap::Writer<W>,
    schemas: HashMap<u16, (records::SchemaHeader, Vec<u8>)>,
    channels: HashMap<u16, records::Channel>,
}

impl<W: Write + Seek> Output<W> {
    fn new(sink: W, profile: &str, library: &str) -> Result<Output<W>, RecoverError> {
        let library = if library.is_empty() {
            concat!("softworm-record ", env!("CARGO_PKG_VERSION"), " recover").to_string()
        } else {
            format!(
                "{library}; recovered by softworm-record {}",
                env!("CARGO_PKG_VERSION")
            )
        };
        let writer = mcap::WriteOptions::new()
            .profile(profile)
            .library(library)
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .create(sink)?;
        Ok(Output {
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
        })
    }

    fn apply(&mut self, item: Item, report: &mut RecoverReport) -> Result<(), RecoverError> {
        match item {
            Item::Chunk(items) => {
                report.chunks += 1;
                for i in items {
                    self.apply(i, report)?;
                }
            }
            Item::Schema(header, data) => {
                if header.id == 0 {
                    return Ok(()); // 0 means "no schema" and cannot be declared
                }
                if let Some(known) = self.schemas.get(&header.id) {
                    // A repeat (as in a summary or a later file) is fine; a different
                    // schema under the same id would make the messages ambiguous.
                    if known.0 != header || known.1 != data {
                        report.conflicting_declarations += 1;
                    }
                    return Ok(());
                }
                self.writer
                    .add_schema_with_id(header.id, &header.name, &header.encoding, &data)?;
                self.schemas.insert(header.id, (header, data));
                report.schemas += 1;
            }
            Item::Channel(c) => {
                if let Some(known) = self.channels.get(&c.id) {
                    if *known != c {
                        report.conflicting_declarations += 1;
                    }
                    return Ok(());
                }
                if c.schema_id != 0 && !self.schemas.contains_key(&c.schema_id) {
                    // Its messages will count as without a channel.
                    return Ok(());
                }
                self.writer.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )?;
                self.channels.insert(c.id, c);
                report.channels += 1;
            }
            Item::Message(header, data) => {
                if !self.channels.contains_key(&header.channel_id) {
                    report.messages_without_channel += 1;
                    return Ok(());
                }
                self.writer.write_to_known_channel(&header, &data)?;
                report.messages += 1;
                report.time_range_ns = Some(match report.time_range_ns {
                    None => (header.log_time, header.log_time),
                    Some((a, b)) => (a.min(header.log_time), b.max(header.log_time)),
                });
            }
            Item::Attachment(a) => {
                self.writer.attach(&a)?;
                report.attachments += 1;
            }
            Item::Metadata(m) => {
                self.writer.write_metadata(&m)?;
                report.metadata += 1;
            }
            Item::DataEnd | Item::Footer | Item::Skip => {}
        }
        Ok(())
    }

    fn finish(mut self) -> Result<W, RecoverError> {
        self.writer.finish()?;
        let mut sink = self.writer.into_inner();
        sink.flush().map_err(RecordError::Sink)?;
        Ok(sink)
    }
}
