//! The serial encoding: `COBS(type u8, seq u16 LE, body, CRC-16 LE) 0x00`.

use crate::cobs::{cobs_decode_in_place, cobs_encode};
use crate::crc::crc16;
use crate::error::{DecodeError, EncodeError};
use crate::message::{Message, MsgType};

/// Bytes of the serial header: type (1) and seq (2).
pub const SERIAL_HEADER_LEN: usize = 3;
/// The most COBS-encoded bytes any protocol 1.x frame has between delimiters. A decoder drops
/// longer frames as [`DecodeError::TooLong`].
pub const SERIAL_MAX_ENCODED: usize = 64;
/// The most bytes of an unencoded frame (type, seq, payload, CRC).
pub const SERIAL_MAX_RAW: usize = SERIAL_MAX_ENCODED - 1;
/// The most payload bytes any protocol 1.x message may have on serial (1.0 uses at most 15).
pub const SERIAL_MAX_PAYLOAD: usize = SERIAL_MAX_RAW - SERIAL_HEADER_LEN - 2;
/// A buffer this long holds any encoded frame with its delimiter.
pub const SERIAL_FRAME_CAPACITY: usize = SERIAL_MAX_ENCODED + 1;

/// Writes the unencoded frame (type, seq, body, CRC) into `out`; returns its length.
///
/// This is the form the CRC is computed on, before COBS; [`encode_serial`] is what goes on the
/// wire.
pub fn encode_serial_raw(msg: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    let t = msg.msg_type();
    let body_len = t.serial_payload_len().unwrap_or(0);
    let needed = SERIAL_HEADER_LEN + body_len + 2;
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall { needed });
    }
    out[0] = t.code();
    out[1..3].copy_from_slice(&msg.seq().to_le_bytes());
    let n = msg.write_body(&mut out[SERIAL_HEADER_LEN..SERIAL_HEADER_LEN + body_len]);
    debug_assert_eq!(n, body_len);
    let crc = crc16(&out[..SERIAL_HEADER_LEN + body_len]);
    out[SERIAL_HEADER_LEN + body_len..needed].copy_from_slice(&crc.to_le_bytes());
    Ok(needed)
}

/// Writes the wire frame of `msg` — COBS-encoded, followed by the 0x00 delimiter — into
/// `out`; returns the number of bytes written. A buffer of [`SERIAL_FRAME_CAPACITY`] bytes is
/// always enough.
pub fn encode_serial(msg: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; SERIAL_MAX_RAW];
    let raw_len = encode_serial_raw(msg, &mut raw)?;
    // Frames are shorter than 254 bytes, so COBS adds exactly one byte.
    let needed = raw_len + 2;
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall { needed });
    }
    let n = cobs_encode(&raw[..raw_len], &mut out[..needed - 1])
        .map_err(|_| EncodeError::BufferTooSmall { needed })?;
    out[n] = 0;
    Ok(n + 1)
}

/// Decodes an unencoded frame (type, seq, payload, CRC: the output of COBS decoding).
pub fn decode_serial_raw(raw: &[u8]) -> Result<Message, DecodeError> {
    if raw.len() < SERIAL_HEADER_LEN + 2 {
        return Err(DecodeError::TooShort { len: raw.len() });
    }
    let (content, crc_bytes) = raw.split_at(raw.len() - 2);
    let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
    let computed = crc16(content);
    if computed != received {
        return Err(DecodeError::Crc { computed, received });
    }
    let code = content[0];
    let seq = u16::from_le_bytes([content[1], content[2]]);
    let body = &content[SERIAL_HEADER_LEN..];
    let Some((t, expected)) =
        MsgType::from_code(code).and_then(|t| t.serial_payload_len().map(|n| (t, n)))
    else {
        return Err(DecodeError::UnknownType {
            msg_type: code,
            seq: Some(seq),
        });
    };
    if body.len() != expected {
        return Err(DecodeError::BadLength {
            msg_type: t,
            seq: Some(seq),
            len: body.len(),
        });
    }
    Message::read_body(t, seq, body)
}

/// Decodes one COBS-encoded frame, with or without its trailing 0x00 delimiter.
pub fn decode_serial_frame(frame: &[u8]) -> Result<Message, DecodeError> {
    let frame = match frame.split_last() {
        Some((0, rest)) => rest,
        _ => frame,
    };
    if frame.len() > SERIAL_MAX_ENCODED {
        return Err(DecodeError::TooLong);
    }
    let mut buf = [0u8; SERIAL_MAX_ENCODED];
    buf[..frame.len()].copy_from_slice(frame);
    decode_encoded(&mut buf[..frame.len()])
}

/// COBS-decodes `buf` in place, then decodes the raw frame.
fn decode_encoded(buf: &mut [u8]) -> Result<Message, DecodeError> {
    let n = cobs_decode_in_place(buf).map_err(DecodeError::Cobs)?;
    decode_serial_raw(&buf[..n])
}

/// What a [`SerialDecoder`] has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct DecoderStats {
    /// Frames decoded into messages.
    pub messages: u32,
    /// Frames dropped: not valid COBS.
    pub cobs: u32,
    /// Frames dropped: too long before a delimiter.
    pub too_long: u32,
    /// Frames dropped: shorter than 5 bytes after COBS.
    pub too_short: u32,
    /// Frames dropped: bad CRC.
    pub crc: u32,
    /// Frames dropped: unknown type.
    pub unknown_type: u32,
    /// Frames dropped: wrong length for their type.
    pub bad_length: u32,
    /// Frames dropped: a field out of range.
    pub bad_value: u32,
}

impl DecoderStats {
    /// All dropped frames.
    pub fn dropped(&self) -> u32 {
        self.cobs
            .saturating_add(self.too_long)
            .saturating_add(self.too_short)
            .saturating_add(self.crc)
            .saturating_add(self.unknown_type)
            .saturating_add(self.bad_length)
            .saturating_add(self.bad_value)
    }

    fn count(&mut self, result: &Result<Message, DecodeError>) {
        let counter = match result {
            Ok(_) => &mut self.messages,
            Err(DecodeError::Cobs(_)) => &mut self.cobs,
            Err(DecodeError::TooLong) => &mut self.too_long,
            Err(DecodeError::TooShort { .. }) => &mut self.too_short,
            Err(DecodeError::Crc { .. }) => &mut self.crc,
            Err(DecodeError::UnknownType { .. }) => &mut self.unknown_type,
            Err(DecodeError::BadLength { .. }) => &mut self.bad_length,
            Err(DecodeError::BadValue { .. }) => &mut self.bad_value,
            // CAN-only errors never come out of the serial path.
            Err(
                DecodeError::BadCanId { .. }
                | DecodeError::BadCanLen { .. }
                | DecodeError::CanCheck { .. }
                | DecodeError::Unchecked { .. },
            ) => &mut self.cobs,
        };
        *counter = counter.saturating_add(1);
    }
}

/// A streaming decoder of serial frames with a fixed buffer of [`SERIAL_MAX_ENCODED`] bytes.
///
/// Feed it received bytes in any chunks; each 0x00 ends a frame, which comes out as a
/// message or as the [`DecodeError`] that made it unusable (and is counted in
/// [`SerialDecoder::stats`]). Empty frames (0x00 0x00) are skipped silently. A frame that grows
/// past the buffer is discarded up to the next 0x00, where decoding resynchronises. Never
/// panics, whatever the input.
#[derive(Clone, Debug)]
pub struct SerialDecoder {
    buf: [u8; SERIAL_MAX_ENCODED],
    len: usize,
    overflow: bool,
    stats: DecoderStats,
}

impl Default for SerialDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl SerialDecoder {
    /// An empty decoder.
    pub const fn new() -> SerialDecoder {
        SerialDecoder {
            buf: [0; SERIAL_MAX_ENCODED],
            len: 0,
            overflow: false,
            stats: DecoderStats {
                messages: 0,
                cobs: 0,
                too_long: 0,
                too_short: 0,
                crc: 0,
                unknown_type: 0,
                bad_length: 0,
                bad_value: 0,
            },
        }
    }

    /// Takes one byte; returns the outcome of the frame it ended, if it was a delimiter that
    /// ended a non-empty frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Message, DecodeError>> {
        if byte == 0 {
            return self.end_frame();
        }
        if self.len < SERIAL_MAX_ENCODED {
            self.buf[self.len] = byte;
            self.len += 1;
        } else {
            self.overflow = true;
        }
        None
    }

    /// Takes a chunk of bytes; the iterator yields the outcome of every frame they end, in
    /// order. It works lazily: bytes not reached when it is dropped are not consumed
    /// ([`Feed::remaining`]). `decoder.feed(bytes).flatten()` yields just the messages.
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed {
            decoder: self,
            bytes,
        }
    }

    /// Counts of decoded and dropped frames since creation.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes of an unfinished frame held in the buffer.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Discards any unfinished frame (keeps the counts): the next byte starts a new frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    fn end_frame(&mut self) -> Option<Result<Message, DecodeError>> {
        let result = if self.overflow {
            Err(DecodeError::TooLong)
        } else if self.len == 0 {
            return None;
        } else {
            decode_encoded(&mut self.buf[..self.len])
        };
        self.reset();
        self.stats.count(&result);
        Some(result)
    }

    /// Appends non-zero bytes of one frame in bulk.
    fn extend(&mut self, bytes: &[u8]) {
        if self.overflow {
            return;
        }
        let room = SERIAL_MAX_ENCODED - self.len;
        if bytes.len() > room {
            self.overflow = true;
        } else {
            self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
            self.len += bytes.len();
        }
    }
}

/// The iterator of [`SerialDecoder::feed`].
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut SerialDecoder,
    bytes: &'b [u8],
}

impl Feed<'_, '_> {
    /// The bytes not consumed yet.
    pub fn remaining(&self) -> &[u8] {
        self.bytes
    }
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Message, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.bytes.is_empty() {
            match self.bytes.iter().position(|&b| b == 0) {
                Some(at) => {
                    let (frame, rest) = self.bytes.split_at(at);
                    self.decoder.extend(frame);
                    self.bytes = &rest[1..];
                    if let Some(result) = self.decoder.end_frame() {
                        return Some(result);
                    }
                }
                None => {
                    self.decoder.extend(self.bytes);
                    self.bytes = &[];
                }
            }
        }
        None
    }
}
