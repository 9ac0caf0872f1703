//! What can go wrong encoding or decoding, and what a board answers to a bad message.

use core::fmt;

use crate::cobs::CobsError;
use crate::message::{Ack, Direction, MsgType};
use crate::types::AckStatus;

/// Why a message could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EncodeError {
    /// The output buffer is shorter than the frame (`needed` bytes).
    BufferTooSmall {
        /// Bytes the frame needs.
        needed: usize,
    },
    /// The message has no CAN encoding (it is serial-only: [`MsgType::SetPressures`]).
    NotOnCan {
        /// The message's type.
        msg_type: MsgType,
    },
    /// The message has no checked CAN form (`GetVersion` and `Version` are always sent in
    /// the 1.0 form; a `Configure` needs channel and mode codes 0..=15).
    NoCheckedForm {
        /// The message's type.
        msg_type: MsgType,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::BufferTooSmall { needed } => {
                write!(f, "output buffer too small: the frame needs {needed} bytes")
            }
            EncodeError::NotOnCan { msg_type } => {
                write!(f, "{msg_type:?} has no CAN encoding (serial only)")
            }
            EncodeError::NoCheckedForm { msg_type } => write!(
                f,
                "{msg_type:?} has no checked CAN form (send it in the 1.0 form)"
            ),
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why a frame did not decode into a message.
///
/// The first group (framing: [`Cobs`](Self::Cobs) .. [`Crc`](Self::Crc),
/// [`BadCanId`](Self::BadCanId), [`BadCanLen`](Self::BadCanLen)) means the bytes cannot be
/// trusted at all: a board drops the frame and counts it, without answering. The second group
/// ([`UnknownType`](Self::UnknownType), [`BadLength`](Self::BadLength),
/// [`BadValue`](Self::BadValue)) has an intact header (good CRC on serial; on CAN the
/// identifier and, if `seq` is `Some`, the first two data bytes), so a board answers it with
/// the Ack of [`DecodeError::nack`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DecodeError {
    /// Serial: the bytes between two delimiters are not valid COBS.
    Cobs(CobsError),
    /// Serial: more than [`SERIAL_MAX_ENCODED`](crate::SERIAL_MAX_ENCODED) bytes arrived
    /// before a delimiter; they were discarded up to the next 0x00.
    TooLong,
    /// Serial: the decoded frame is shorter than type + seq + CRC (5 bytes).
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// Serial: the CRC in the frame does not match the CRC of its contents.
    Crc {
        /// CRC computed over type..payload.
        computed: u16,
        /// CRC the frame carried.
        received: u16,
    },
    /// CAN: the identifier does not fit in 11 bits.
    BadCanId {
        /// The identifier.
        id: u16,
    },
    /// CAN: the data length code is above 8.
    BadCanLen {
        /// The length.
        len: u8,
    },
    /// CAN, checked encoding (1.1): the check does not match the frame (a CRC-8) or, for a
    /// sample, the three frames (a CRC-16). Nothing in it can be trusted.
    CanCheck {
        /// The check computed over the identifiers and data.
        computed: u16,
        /// The check the frame carried.
        received: u16,
    },
    /// CAN: a frame in the 1.0 (unchecked) form where the checked form is required (a host
    /// that negotiated the check, a board in checked mode).
    Unchecked {
        /// The frame's kind.
        msg_type: u8,
    },
    /// The type byte (serial) or kind (CAN) is not one this link carries in protocol 1.0.
    UnknownType {
        /// The type byte / kind.
        msg_type: u8,
        /// The frame's sequence number, if readable.
        seq: Option<u16>,
    },
    /// The payload length is wrong for the type.
    BadLength {
        /// The type.
        msg_type: MsgType,
        /// The frame's sequence number, if readable.
        seq: Option<u16>,
        /// Serial: payload bytes (after type and seq, before CRC); CAN: data length code.
        len: usize,
    },
    /// A field holds a value outside its defined range.
    BadValue {
        /// The type.
        msg_type: MsgType,
        /// The frame's sequence number.
        seq: u16,
        /// The field's name as in the specification.
        field: &'static str,
    },
}

impl DecodeError {
    /// The sequence number of the bad frame, when its header could be read.
    pub const fn seq(&self) -> Option<u16> {
        match *self {
            DecodeError::UnknownType { seq, .. } | DecodeError::BadLength { seq, .. } => seq,
            DecodeError::BadValue { seq, .. } => Some(seq),
            _ => None,
        }
    }

    /// Whether this is a framing error (the frame's bytes cannot be trusted at all).
    pub const fn is_framing(&self) -> bool {
        matches!(
            self,
            DecodeError::Cobs(_)
                | DecodeError::TooLong
                | DecodeError::TooShort { .. }
                | DecodeError::Crc { .. }
                | DecodeError::BadCanId { .. }
                | DecodeError::BadCanLen { .. }
                | DecodeError::CanCheck { .. }
                | DecodeError::Unchecked { .. }
        )
    }

    /// The Ack a board sends for this error: `BAD_MESSAGE` for an unknown type or a wrong
    /// length, `BAD_VALUE` for a bad field, echoing the frame's seq and type. `None` when the
    /// board must stay silent: framing errors, no readable seq, or a board-to-host type (a
    /// board never answers another board's messages).
    pub fn nack(&self) -> Option<Ack> {
        let (msg_type, seq, status) = match *self {
            DecodeError::UnknownType {
                msg_type,
                seq: Some(seq),
            } => (msg_type, seq, AckStatus::BAD_MESSAGE),
            DecodeError::BadLength {
                msg_type,
                seq: Some(seq),
                ..
            } if msg_type.direction() == Direction::HostToBoard => {
                (msg_type as u8, seq, AckStatus::BAD_MESSAGE)
            }
            DecodeError::BadValue { msg_type, seq, .. }
                if msg_type.direction() == Direction::HostToBoard =>
            {
                (msg_type as u8, seq, AckStatus::BAD_VALUE)
            }
            _ => return None,
        };
        Some(Ack {
            seq,
            acked_type: msg_type,
            status,
        })
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Cobs(CobsError::ZeroByte) => f.write_str("bad COBS: zero byte"),
            DecodeError::Cobs(CobsError::Truncated) => {
                f.write_str("bad COBS: code byte runs past the frame end")
            }
            DecodeError::Cobs(CobsError::BufferTooSmall) => {
                f.write_str("bad COBS: frame too long for the buffer")
            }
            DecodeError::TooLong => f.write_str("frame too long (no delimiter in time)"),
            DecodeError::TooShort { len } => {
                write!(
                    f,
                    "frame too short: {len} bytes after COBS, need at least 5"
                )
            }
            DecodeError::Crc { computed, received } => write!(
                f,
                "bad CRC: frame carries {received:#06x}, contents give {computed:#06x}"
            ),
            DecodeError::BadCanId { id } => write!(f, "CAN id {id:#x} is not an 11-bit id"),
            DecodeError::BadCanLen { len } => write!(f, "CAN data length {len} is above 8"),
            DecodeError::CanCheck { computed, received } => write!(
                f,
                "bad CAN check: frame carries {received:#x}, contents give {computed:#x}"
            ),
            DecodeError::Unchecked { msg_type } => write!(
                f,
                "unchecked CAN frame of kind {msg_type:#04x} where the checked form is required"
            ),
            DecodeError::UnknownType { msg_type, .. } => {
                write!(f, "unknown message type {msg_type:#04x}")
            }
            DecodeError::BadLength { msg_type, len, .. } => {
                write!(f, "wrong length {len} for {msg_type:?}")
            }
            DecodeError::BadValue {
                msg_type, field, ..
            } => write!(f, "bad value in field `{field}` of {msg_type:?}"),
        }
    }
}

impl core::error::Error for DecodeError {}
