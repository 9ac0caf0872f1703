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
//! numbers and times), metadata and attachments are copied; the output's summary and
//! indexes are built anew.
//!
//! Every intact declaration counts: besides those in the data section, the schemas and
//! channels of each summary section whose CRC matches are used for a channel whose own
//! declaration was lost (MCAP declares a channel once, in the chunk of its first message,
//! and repeats it in the summary). Several recordings one after the other (`cat a.mcap
//! b.mcap`) are all recovered: after a footer and its magic, a new file's magic and header
//! start a new scope of ids, and ids that clash with an earlier file's get fresh ones.
//!
//! Memory: the magic is checked before anything else is read; then the input is held
//! whole (a rotated file is as large as its policy allows). A chunk is decoded as a stream,
//! twice (once to check its size, CRC and records, once to hand its records on one by
//! one), so what it costs is the zstd window (at most 32 MiB) and its largest record, never
//! its decoded size or its number of messages; a chunk may decode to at most
//! [`MAX_CHUNK_DECODED_BYTES`].
//!
//! What cannot come back: the open chunk of a killed writer (its bytes are an unfinished
//! zstd frame without size or CRC), and messages whose channel was declared only in a
//! chunk that was lost in a file without an intact summary.

use crate::RecordError;
use mcap::records::{self, MessageHeader, Record};
use std::collections::HashMap;
use std::collections::hash_map::Entry;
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
/// Footer body: summary start, summary offset start, summary CRC.
const FOOTER_BODY: usize = 20;
/// The most bytes one chunk may decode to (what it claims and what it gives). Decoding is
/// streamed, so this bounds the work, not the memory; the recorder writes chunks of about
/// 1 MiB and other MCAP writers a few MiB, so a chunk claiming more is taken as damaged.
pub const MAX_CHUNK_DECODED_BYTES: u64 = 1 << 30;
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
    /// Recordings found one after the other in the input (2 for `cat a.mcap b.mcap`).
    pub recordings: u64,
    /// Messages written to the output.
    pub messages: u64,
    /// Messages left out because their channel was never declared in what survived.
    pub messages_without_channel: u64,
    /// Schema or channel ids declared again with other content within one recording (the
    /// first is kept).
    pub conflicting_declarations: u64,
    /// Schemas and channels taken from a summary section because their declaration in the
    /// data section was lost.
    pub declarations_from_summary: u64,
    /// Schema or channel ids of a later recording in the input given another id in the
    /// output because an earlier recording used theirs for something else.
    pub ids_renumbered: u64,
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
        if self.recordings > 1 {
            writeln!(
                f,
                "recordings in the input, one after the other: {} (all recovered into one file)",
                self.recordings
            )?;
        }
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
        if self.declarations_from_summary > 0 {
            writeln!(
                f,
                "schemas and channels taken from the summary (their first declaration was lost): {}",
                self.declarations_from_summary
            )?;
        }
        if self.ids_renumbered > 0 {
            writeln!(
                f,
                "ids of a later recording renumbered (used by an earlier one): {}",
                self.ids_renumbered
            )?;
        }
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

/// What a scan keeps, handed on record by record with the output's ids (see [`scan`]).
pub(crate) trait Visit {
    /// Why the receiver stopped the scan.
    type Error;
    /// A schema, under the id it has in the output.
    fn schema(&mut self, header: &records::SchemaHeader, data: &[u8]) -> Result<(), Self::Error>;
    /// A channel, its id and schema id those of the output.
    fn channel(&mut self, channel: &records::Channel) -> Result<(), Self::Error>;
    /// A message on a channel declared before.
    fn message(&mut self, header: &MessageHeader, data: &[u8]) -> Result<(), Self::Error>;
    /// An attachment.
    fn attachment(&mut self, attachment: &mcap::Attachment<'_>) -> Result<(), Self::Error>;
    /// A metadata record.
    fn metadata(&mut self, metadata: &records::Metadata) -> Result<(), Self::Error>;
}

/// A record read from the input.
enum Item<'a> {
    Schema(records::SchemaHeader, std::borrow::Cow<'a, [u8]>),
    Channel(records::Channel),
    Message(MessageHeader, std::borrow::Cow<'a, [u8]>),
    /// A verified chunk (decoded again, record by record, when applied).
    Chunk(ChunkRef<'a>),
    Attachment(mcap::Attachment<'static>),
    Metadata(records::Metadata),
    DataEnd,
    Footer,
    /// An index, statistics, a summary record or an unknown opcode: rebuilt or ignored.
    Skip,
}

/// Checks the 8-byte magic at the start of `reader` before reading anything else, then
/// reads the rest.
pub(crate) fn read_mcap<R: Read>(mut reader: R) -> Result<Vec<u8>, RecoverError> {
    let mut buf = Vec::new();
    (&mut reader)
        .take(MAGIC.len() as u64)
        .read_to_end(&mut buf)
        .map_err(RecoverError::Read)?;
    check_magic(&buf)?;
    reader.read_to_end(&mut buf).map_err(RecoverError::Read)?;
    Ok(buf)
}

/// Refuses bytes that do not start with the MCAP magic.
pub(crate) fn check_magic(buf: &[u8]) -> Result<(), RecoverError> {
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
    Ok(())
}

/// Reads `reader` to its end and writes every complete record it holds to `writer` as a
/// new MCAP file (see the module documentation). Fails only if the input cannot be read,
/// does not start like an MCAP file (checked before the rest is read), or the output
/// cannot be written; damage inside the file is reported, not an error.
pub fn recover<R: Read, W: Write + Seek>(
    reader: R,
    writer: W,
) -> Result<RecoverReport, RecoverError> {
    let buf = read_mcap(reader)?;
    let (profile, library) = match header_at(&buf, 0) {
        Some((h, _)) => (h.profile, h.library),
        None => (String::new(), String::new()),
    };
    let mut out = Output::new(writer, &profile, &library)?;
    let mut report = RecoverReport::default();
    scan(&buf, &mut out, &mut report)?;
    out.finish()?;
    Ok(report)
}

/// The file start at `pos`: the magic, then a header record its fields fill exactly.
fn header_at(buf: &[u8], pos: usize) -> Option<(records::Header, usize)> {
    if !buf.get(pos..)?.starts_with(MAGIC) {
        return None;
    }
    let (op, body, next) = record_at(buf, pos + MAGIC.len())?;
    if op != OP_HEADER {
        return None;
    }
    match mcap::parse_record(OP_HEADER, body) {
        Ok(Record::Header(h)) if 8 + h.profile.len() + h.library.len() == body.len() => {
            Some((h, next))
        }
        _ => None,
    }
}

/// One linear pass over `buf` (which starts with the MCAP magic): every record that
/// proves itself complete is handed to `v`, damage is reported (see the module
/// documentation). Stops early only when `v` returns an error.
pub(crate) fn scan<V: Visit>(
    buf: &[u8],
    v: &mut V,
    report: &mut RecoverReport,
) -> Result<(), V::Error> {
    report.bytes_in = buf.len() as u64;
    report.recordings = 1;
    let mut ids = Ids::new(buf);
    let mut pos = MAGIC.len().min(buf.len());
    match header_at(buf, 0) {
        Some((h, next)) => {
            report.profile = h.profile;
            pos = next;
        }
        None => {
            if record_at(buf, pos).is_some_and(|(op, _, _)| op == OP_HEADER) {
                // Its length may be what is damaged: look for the next record that proves
                // itself rather than trusting it.
                let next = resync(buf, pos + 1, pos);
                report.discard(pos, next - pos, "the header record does not parse");
                pos = next;
            }
        }
    }
    // The end of the last record that proved itself (CRC or exact fill). Records after it
    // (indexes, plain schemas, channels, messages) carry lengths nothing checks: when one
    // leads into garbage, the damaged length may be any of them, so the search for a place
    // to resume starts here and can find a chunk that a bad length stepped over.
    let mut anchor = pos;
    // Between a data-end record and the footer: the summary, whose copies are used only
    // through `Ids` (the output gets its own summary).
    let mut in_summary = false;
    let mut ended = false;
    while pos < buf.len() {
        if pos > 0
            && let Some((_, next)) = header_at(buf, pos)
        {
            // The next recording of a concatenation.
            ids.scope = pos;
            report.recordings += 1;
            pos = next;
            anchor = next;
            in_summary = false;
            ended = false;
            continue;
        }
        match item_at(buf, pos, false) {
            Ok((item, mut next)) => {
                let proven = matches!(
                    item,
                    Item::Chunk(_) | Item::Attachment(_) | Item::Metadata(_) | Item::DataEnd
                );
                match item {
                    Item::DataEnd => in_summary = true,
                    Item::Footer => {
                        in_summary = false;
                        ended = true;
                        // The closing magic, unless it opens the next recording.
                        if buf[next..].starts_with(MAGIC) && header_at(buf, next).is_none() {
                            next += MAGIC.len();
                        }
                    }
                    _ if in_summary => {}
                    item => ids.apply(item, v, report)?,
                }
                pos = next;
                if proven {
                    anchor = next;
                }
            }
            Err(why) => {
                if why.chunk {
                    report.chunks_discarded += 1;
                }
                // Resume at the first proven record after the anchor that is not this one.
                let next = resync(buf, anchor, pos);
                report.discard(pos, next.saturating_sub(pos), why.text);
                pos = next;
                anchor = next;
                ended = false;
            }
        }
    }
    report.had_footer = ended && ends_with_footer(buf);
    Ok(())
}

/// Whether the file ends with a footer record and the closing magic.
fn ends_with_footer(buf: &[u8]) -> bool {
    // Footer: opcode, length 20, a 20-byte body, then the magic.
    let Some(start) = buf
        .len()
        .checked_sub(RECORD_HEAD + FOOTER_BODY + MAGIC.len())
    else {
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
fn item_at(buf: &[u8], pos: usize, strict: bool) -> Result<(Item<'_>, usize), Why> {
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
        OP_FOOTER if body.len() == FOOTER_BODY => Item::Footer,
        OP_FOOTER => return Err(why("a footer of the wrong length")),
        OP_SCHEMA | OP_CHANNEL | OP_MESSAGE => plain(op, body).map_err(why)?,
        // The header belongs at the start only; indexes, statistics and summary records
        // are rebuilt; unknown opcodes are to be skipped (MCAP specification).
        _ => Item::Skip,
    };
    Ok((item, next))
}

/// A schema, channel or message record. Schemas and channels must fill their record
/// exactly: a record that parses but leaves bytes over had its length damaged.
fn plain(op: u8, body: &[u8]) -> Result<Item<'_>, String> {
    let unfilled = || format!("record 0x{op:02x} is not filled by its fields (damaged)");
    match mcap::parse_record(op, body) {
        Ok(Record::Schema { header, data }) => {
            if 2 + 4 + header.name.len() + 4 + header.encoding.len() + 4 + data.len() != body.len()
            {
                return Err(unfilled());
            }
            Ok(Item::Schema(header, data))
        }
        Ok(Record::Channel(c)) => {
            let map: usize = c.metadata.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
            if 2 + 2 + 4 + c.topic.len() + 4 + c.message_encoding.len() + 4 + map != body.len() {
                return Err(unfilled());
            }
            Ok(Item::Channel(c))
        }
        Ok(Record::Message { header, data }) => Ok(Item::Message(header, data)),
        Ok(_) => Err(format!("record 0x{op:02x} parsed as another kind")),
        Err(e) => Err(format!("record 0x{op:02x} does not parse: {e}")),
    }
}

/// A chunk whose header and length check out; its records are decoded only as they are
/// used (see [`chunk_records`]).
struct ChunkRef<'a> {
    compression: String,
    uncompressed_size: u64,
    uncompressed_crc: u32,
    data: std::borrow::Cow<'a, [u8]>,
}

/// The zstd window a chunk may ask for (32 MiB): the decoder's buffer is the one fixed
/// cost of decoding a chunk, and a chunk compressed whole, as MCAP writers do, needs no
/// more than its own size (at most 32 MiB of history is needed for chunks up to that size).
const MAX_ZSTD_WINDOW_LOG: u32 = 25;

/// Reads exactly `buf.len()` bytes unless the stream ends first; how many were read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Decodes `c` as a stream, hands each schema, channel and message record to `f` in order
/// and checks the whole: decoded size, CRC, every record whole and parsing. Holds one
/// record at a time (at most the chunk's claimed size), never the decoded chunk, so a
/// chunk of millions of tiny messages costs nothing per message. `Err` says why the chunk
/// is damaged (records may have been handed on before: check with a first pass whose `f`
/// does nothing); `Ok(Err)` is `f`'s error.
fn chunk_records<E>(
    c: &ChunkRef<'_>,
    mut f: impl FnMut(Item<'_>) -> Result<(), E>,
) -> Result<Result<(), E>, String> {
    let inflate = |e: std::io::Error| format!("a zstd chunk that does not decompress: {e}");
    let stream: Box<dyn Read + '_> = match c.compression.as_str() {
        "" => Box::new(&c.data[..]),
        "zstd" => {
            let mut d = zstd::stream::read::Decoder::with_buffer(&c.data[..])
                .map_err(|e| format!("a zstd chunk that cannot be opened: {e}"))?;
            d.window_log_max(MAX_ZSTD_WINDOW_LOG)
                .map_err(|e| format!("a zstd chunk that cannot be opened: {e}"))?;
            Box::new(d)
        }
        other => {
            return Err(format!(
                "a chunk compressed with {other:?}, which this build does not read (zstd or none)"
            ));
        }
    };
    // One byte past the claim, to see a chunk that decodes to more than it says.
    let mut r = stream.take(c.uncompressed_size + 1);
    let mut crc = crc32fast::Hasher::new();
    let mut decoded = 0u64;
    let mut head = [0u8; RECORD_HEAD];
    let mut body = Vec::new();
    loop {
        let n = read_up_to(&mut r, &mut head).map_err(inflate)?;
        if n == 0 {
            break;
        }
        decoded += n as u64;
        if decoded > c.uncompressed_size {
            return Err(format!(
                "a chunk that decompresses to more than the {} bytes it declares",
                c.uncompressed_size
            ));
        }
        if n < RECORD_HEAD {
            return Err("a chunk whose last record is torn".into());
        }
        crc.update(&head);
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        if len > c.uncompressed_size - decoded {
            return Err("a chunk holding a record longer than the chunk (damaged)".into());
        }
        body.clear();
        // Grows with what is decoded, not with the length the record claims.
        (&mut r).take(len).read_to_end(&mut body).map_err(inflate)?;
        if body.len() as u64 != len {
            return Err(format!(
                "a chunk that decompresses to {} bytes, not the {} it declares",
                decoded + body.len() as u64,
                c.uncompressed_size
            ));
        }
        decoded += len;
        crc.update(&body);
        let op = head[0];
        // Nothing else belongs in a chunk; skipping it is what readers do.
        if matches!(op, OP_SCHEMA | OP_CHANNEL | OP_MESSAGE) {
            let item = plain(op, &body)?;
            if let Err(e) = f(item) {
                return Ok(Err(e));
            }
        }
    }
    if decoded != c.uncompressed_size {
        return Err(format!(
            "a chunk that decompresses to {decoded} bytes, not the {} it declares",
            c.uncompressed_size
        ));
    }
    if c.uncompressed_crc != 0 && crc.finalize() != c.uncompressed_crc {
        return Err("a chunk whose CRC does not match (damaged)".into());
    }
    Ok(Ok(()))
}

/// A chunk, if it is whole: it decompresses to exactly its declared size (at most
/// [`MAX_CHUNK_DECODED_BYTES`]), (unless its writer left the CRC at 0) matches its CRC,
/// and every record in it parses. Checked in a first pass that keeps nothing.
fn chunk(body: &[u8], strict: bool) -> Result<ChunkRef<'_>, String> {
    let (header, data) = match mcap::parse_record(OP_CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err("a chunk that parses as another record".into()),
        Err(e) => return Err(format!("a chunk whose header does not parse: {e}")),
    };
    if 8 * 4 + 4 + 4 + header.compression.len() + data.len() != body.len() {
        return Err("a chunk whose fields do not fill it (damaged)".into());
    }
    if header.uncompressed_size > MAX_CHUNK_DECODED_BYTES {
        return Err(format!(
            "a chunk claiming {} bytes uncompressed, more than the limit of {} MiB per chunk \
             (damaged, or written with chunks too large to recover)",
            header.uncompressed_size,
            MAX_CHUNK_DECODED_BYTES >> 20
        ));
    }
    if strict && header.uncompressed_crc == 0 {
        return Err("a chunk without a CRC cannot prove itself".into());
    }
    let c = ChunkRef {
        compression: header.compression,
        uncompressed_size: header.uncompressed_size,
        uncompressed_crc: header.uncompressed_crc,
        data,
    };
    // Checked whole before any of it is used: a damaged chunk yields nothing.
    chunk_records(&c, |_| Ok::<(), std::convert::Infallible>(()))?;
    Ok(c)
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

/// The first position at or after `from`, other than `failed`, where a record proves
/// itself (see [`item_at`]) or a recording starts, or the end of the file.
fn resync(buf: &[u8], from: usize, failed: usize) -> usize {
    (from..buf.len())
        .find(|&p| {
            p != failed
                && ((matches!(buf[p], OP_CHUNK | OP_ATTACHMENT | OP_METADATA | OP_DATA_END)
                    && record_at(buf, p).is_some()
                    && item_at(buf, p, true).is_ok())
                    || (p > 0 && buf[p] == MAGIC[0] && header_at(buf, p).is_some()))
        })
        .unwrap_or(buf.len())
}

/// Ids are per recording: the offset of its magic in the input.
type Scope = usize;

/// The declarations seen, and the ids they have in the output.
struct Ids {
    /// The recording being read.
    scope: Scope,
    /// Declarations of the data sections, by recording and input id (the first kept).
    schemas: HashMap<(Scope, u16), (records::SchemaHeader, Vec<u8>)>,
    channels: HashMap<(Scope, u16), records::Channel>,
    /// Copies from intact summary sections, for ids whose declaration did not survive.
    spare_schemas: HashMap<(Scope, u16), (records::SchemaHeader, Vec<u8>)>,
    spare_channels: HashMap<(Scope, u16), records::Channel>,
    /// Output id of each input id.
    schema_out: HashMap<(Scope, u16), u16>,
    channel_out: HashMap<(Scope, u16), u16>,
    /// What the output declares under each id.
    out_schemas: HashMap<u16, (records::SchemaHeader, Vec<u8>)>,
    out_channels: HashMap<u16, records::Channel>,
}

/// The output id of a declaration that had `id` in its recording: `id` itself when the
/// output has nothing there or the same declaration, else the first free id from `first`
/// (counted in the report); `None` when every id is taken.
fn out_id<T>(
    out: &HashMap<u16, T>,
    id: u16,
    first: u16,
    same: impl Fn(&T) -> bool,
    report: &mut RecoverReport,
) -> Option<u16> {
    match out.get(&id) {
        Some(k) if !same(k) => {
            report.ids_renumbered += 1;
            (first..=u16::MAX).find(|i| !out.contains_key(i))
        }
        _ => Some(id),
    }
}

impl Ids {
    fn new(buf: &[u8]) -> Ids {
        let mut ids = Ids {
            scope: 0,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            spare_schemas: HashMap::new(),
            spare_channels: HashMap::new(),
            schema_out: HashMap::new(),
            channel_out: HashMap::new(),
            out_schemas: HashMap::new(),
            out_channels: HashMap::new(),
        };
        ids.read_summaries(buf);
        ids
    }

    /// Collects the schemas and channels of every summary section whose CRC matches (a
    /// summary without a CRC: each record must fill itself exactly). Found from each
    /// footer: its record, then the closing magic.
    fn read_summaries(&mut self, buf: &[u8]) {
        let starts: Vec<usize> = std::iter::once(0)
            .chain((1..buf.len()).filter(|&p| buf[p] == MAGIC[0] && header_at(buf, p).is_some()))
            .collect();
        let tail = RECORD_HEAD + FOOTER_BODY;
        for end in (tail..buf.len()).filter(|&p| buf[p] == MAGIC[0] && buf[p..].starts_with(MAGIC))
        {
            let f = end - tail;
            let Some((OP_FOOTER, body, _)) = record_at(buf, f) else {
                continue;
            };
            if body.len() != FOOTER_BODY {
                continue;
            }
            let summary_start = u64::from_le_bytes(body[0..8].try_into().unwrap_or_default());
            let crc = u32::from_le_bytes(body[16..20].try_into().unwrap_or_default());
            if summary_start == 0 {
                continue; // no summary
            }
            // The recording this footer ends: the last start whose summary proves itself.
            for &s in starts.iter().rev().filter(|&&s| s < f) {
                let Some(a) = usize::try_from(summary_start)
                    .ok()
                    .and_then(|x| x.checked_add(s))
                    .filter(|&a| a < f)
                else {
                    continue;
                };
                // The CRC covers the summary and the footer up to the CRC itself.
                if crc != 0 && crc32fast::hash(&buf[a..f + RECORD_HEAD + 16]) != crc {
                    continue;
                }
                self.spares(&buf[a..f], s);
                break;
            }
        }
    }

    fn spares(&mut self, summary: &[u8], scope: Scope) {
        let mut pos = 0;
        while let Some((op, body, next)) = record_at(summary, pos) {
            match plain(op, body) {
                Ok(Item::Schema(h, data)) if matches!(op, OP_SCHEMA) => {
                    self.spare_schemas
                        .entry((scope, h.id))
                        .or_insert((h, data.into_owned()));
                }
                Ok(Item::Channel(c)) => {
                    self.spare_channels.entry((scope, c.id)).or_insert(c);
                }
                _ => {}
            }
            pos = next;
        }
    }

    /// The output id of schema `id` of the current recording, declaring it on first use
    /// (from its data-section declaration, else its summary copy); `None` if neither
    /// survived. 0 means "no schema".
    fn schema<V: Visit>(
        &mut self,
        id: u16,
        v: &mut V,
        report: &mut RecoverReport,
    ) -> Result<Option<u16>, V::Error> {
        let key = (self.scope, id);
        if id == 0 {
            return Ok(Some(0));
        }
        if let Some(&o) = self.schema_out.get(&key) {
            return Ok(Some(o));
        }
        let (header, data) = match self.schemas.get(&key) {
            Some(s) => s.clone(),
            None => match self.spare_schemas.get(&key) {
                Some(s) => {
                    report.declarations_from_summary += 1;
                    s.clone()
                }
                None => return Ok(None),
            },
        };
        let same = |k: &(records::SchemaHeader, Vec<u8>)| {
            k.0.name == header.name && k.0.encoding == header.encoding && k.1 == data
        };
        // Schema id 0 means "no schema": a renumbered schema starts at 1.
        let Some(o) = out_id(&self.out_schemas, id, 1, same, report) else {
            return Ok(None);
        };
        if let Entry::Vacant(e) = self.out_schemas.entry(o) {
            let h = records::SchemaHeader { id: o, ..header };
            v.schema(&h, &data)?;
            e.insert((h, data));
            report.schemas += 1;
        }
        self.schema_out.insert(key, o);
        Ok(Some(o))
    }

    /// The output id of channel `id` of the current recording, declaring it (and its
    /// schema) on first use; `None` if its declaration or its schema's did not survive.
    fn channel<V: Visit>(
        &mut self,
        id: u16,
        v: &mut V,
        report: &mut RecoverReport,
    ) -> Result<Option<u16>, V::Error> {
        let key = (self.scope, id);
        if let Some(&o) = self.channel_out.get(&key) {
            return Ok(Some(o));
        }
        let (c, spare) = match self.channels.get(&key) {
            Some(c) => (c.clone(), false),
            None => match self.spare_channels.get(&key) {
                Some(c) => (c.clone(), true),
                None => return Ok(None),
            },
        };
        let Some(schema_id) = self.schema(c.schema_id, v, report)? else {
            return Ok(None);
        };
        if spare {
            report.declarations_from_summary += 1;
        }
        let c = records::Channel { schema_id, ..c };
        let same = |k: &records::Channel| {
            k.schema_id == c.schema_id
                && k.topic == c.topic
                && k.message_encoding == c.message_encoding
                && k.metadata == c.metadata
        };
        let Some(o) = out_id(&self.out_channels, id, 0, same, report) else {
            return Ok(None);
        };
        if let Entry::Vacant(e) = self.out_channels.entry(o) {
            let c = records::Channel { id: o, ..c };
            v.channel(&c)?;
            e.insert(c);
            report.channels += 1;
        }
        self.channel_out.insert(key, o);
        Ok(Some(o))
    }

    fn apply<V: Visit>(
        &mut self,
        item: Item<'_>,
        v: &mut V,
        report: &mut RecoverReport,
    ) -> Result<(), V::Error> {
        match item {
            Item::Chunk(c) => {
                report.chunks += 1;
                // Verified by `chunk`: decoding it again gives the same records.
                if let Ok(Err(e)) = chunk_records(&c, |i| self.apply(i, v, report)) {
                    return Err(e);
                }
            }
            Item::Schema(header, data) => {
                if header.id == 0 {
                    return Ok(()); // 0 means "no schema" and cannot be declared
                }
                let key = (self.scope, header.id);
                if let Some(known) = self.schemas.get(&key) {
                    // A repeat (as in a later chunk) is fine; a different schema under
                    // the same id would make the messages ambiguous.
                    if known.0 != header || known.1[..] != data[..] {
                        report.conflicting_declarations += 1;
                    }
                    return Ok(());
                }
                self.schemas.insert(key, (header, data.into_owned()));
                self.schema(key.1, v, report)?;
            }
            Item::Channel(c) => {
                let key = (self.scope, c.id);
                if let Some(known) = self.channels.get(&key) {
                    if *known != c {
                        report.conflicting_declarations += 1;
                    }
                    return Ok(());
                }
                self.channels.insert(key, c);
                // Without its schema its messages will count as without a channel.
                self.channel(key.1, v, report)?;
            }
            Item::Message(mut header, data) => {
                let Some(o) = self.channel(header.channel_id, v, report)? else {
                    report.messages_without_channel += 1;
                    return Ok(());
                };
                header.channel_id = o;
                v.message(&header, &data)?;
                report.messages += 1;
                report.time_range_ns = Some(match report.time_range_ns {
                    None => (header.log_time, header.log_time),
                    Some((a, b)) => (a.min(header.log_time), b.max(header.log_time)),
                });
            }
            Item::Attachment(a) => {
                v.attachment(&a)?;
                report.attachments += 1;
            }
            Item::Metadata(m) => {
                v.metadata(&m)?;
                report.metadata += 1;
            }
            Item::DataEnd | Item::Footer | Item::Skip => {}
        }
        Ok(())
    }
}

/// The recovered file being written.
struct Output<W: Write + Seek> {
    writer: mcap::Writer<W>,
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
        Ok(Output { writer })
    }

    fn finish(mut self) -> Result<W, RecoverError> {
        self.writer.finish()?;
        let mut sink = self.writer.into_inner();
        sink.flush().map_err(RecordError::Sink)?;
        Ok(sink)
    }
}

impl<W: Write + Seek> Visit for Output<W> {
    type Error = RecoverError;
    fn schema(&mut self, h: &records::SchemaHeader, data: &[u8]) -> Result<(), RecoverError> {
        self.writer
            .add_schema_with_id(h.id, &h.name, &h.encoding, data)?;
        Ok(())
    }
    fn channel(&mut self, c: &records::Channel) -> Result<(), RecoverError> {
        self.writer.add_channel_with_id(
            c.id,
            c.schema_id,
            &c.topic,
            &c.message_encoding,
            &c.metadata,
        )?;
        Ok(())
    }
    fn message(&mut self, header: &MessageHeader, data: &[u8]) -> Result<(), RecoverError> {
        self.writer.write_to_known_channel(header, data)?;
        Ok(())
    }
    fn attachment(&mut self, a: &mcap::Attachment<'_>) -> Result<(), RecoverError> {
        self.writer.attach(a)?;
        Ok(())
    }
    fn metadata(&mut self, m: &records::Metadata) -> Result<(), RecoverError> {
        self.writer.write_metadata(m)?;
        Ok(())
    }
}
