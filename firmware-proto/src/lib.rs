//! The protocol between the softworm host and a valve / pressure-regulator board.
//!
//! **Owns**: the message set ([`Message`]), its two encodings — serial frames (COBS +
//! CRC-16/CCITT-FALSE, [`encode_serial`], [`SerialDecoder`]) and classic CAN with 11-bit
//! identifiers ([`encode_can`], [`decode_can`], [`CanDecoder`]) — and the protocol's timing
//! constants. The normative specification, byte by byte, is `README.md` beside this crate's
//! `Cargo.toml`; a firmware author needs only that file. This crate is one implementation of
//! it, usable on the host and on the board alike.
//!
//! **Must not touch**: I/O, clocks, allocation, `std`. Everything here works on caller-provided
//! buffers and never panics on any input.
//!
//! Units: pressures are gauge, in steps of 10 Pa ([`Pressure`]); times are microseconds
//! (board clock) or milliseconds (timing rules); all multi-byte fields are little-endian on
//! both links.
//!
//! ```
//! use softworm_firmware_proto::{Message, Pressure, SerialDecoder, SetPressure, encode_serial};
//!
//! let msg = Message::SetPressure(SetPressure {
//!     seq: 7,
//!     channel: 1,
//!     setpoint: Pressure::from_pa(25_000),
//! });
//! let mut buf = [0u8; softworm_firmware_proto::SERIAL_FRAME_CAPACITY];
//! let n = encode_serial(&msg, &mut buf).unwrap();
//! let mut decoder = SerialDecoder::new();
//! let decoded: Vec<_> = decoder.feed(&buf[..n]).flatten().collect();
//! assert_eq!(decoded, [msg]);
//! ```
#![no_std]
#![forbid(unsafe_code)]

mod can;
mod cobs;
mod crc;
mod crc8;
mod error;
mod message;
mod serial;
mod types;

pub use can::{
    CAN_MAX_ID, CONFIGURE_CHECKED_KIND, CanDecoded, CanDecoder, CanDecoderStats, CanForm, CanFrame,
    CanFrames, CheckPolicy, SampleAssembler, SamplePart, can_check, can_id, can_sample_check,
    decode_can, decode_can_any, encode_can, encode_can_checked, encode_can_sample_part,
};
pub use cobs::{CobsError, cobs_decode, cobs_decode_in_place, cobs_encode, cobs_max_encoded_len};
pub use crc::{CRC16_CHECK, CRC16_INIT, CRC16_POLY, crc16, crc16_bitwise, crc16_update};
pub use crc8::{
    CRC8_CHECK, CRC8_INIT, CRC8_POLY, CRC8_XOROUT, crc8, crc8_bitwise, crc8_finish, crc8_update,
};
pub use error::{DecodeError, EncodeError};
pub use message::{
    Ack, BoardCapabilities, ChannelCapabilities, ClearFaults, Configure, Direction,
    GetCapabilities, GetStatus, GetVersion, Heartbeat, Message, MsgType, Reset, Sample,
    SetPressure, SetPressures, SetValves, Status, Vent, Version,
};
pub use serial::{
    DecoderStats, Feed, SERIAL_FRAME_CAPACITY, SERIAL_HEADER_LEN, SERIAL_MAX_ENCODED,
    SERIAL_MAX_PAYLOAD, SERIAL_MAX_RAW, SerialDecoder, decode_serial_frame, decode_serial_raw,
    encode_serial, encode_serial_raw,
};
pub use types::{
    AckStatus, BoardFeatures, ChannelMode, ChannelModes, NodeId, Pressure, SampleFlags, StatusFlags,
};

/// Major protocol version. A change here is incompatible: a host must not drive a board whose
/// [`Version::protocol_major`] differs from its own.
pub const PROTOCOL_VERSION_MAJOR: u8 = 1;
/// Minor protocol version. Minor versions only add message types, status codes and flag bits;
/// they never change the layout or meaning of an existing message.
pub const PROTOCOL_VERSION_MINOR: u8 = 1;

/// The key a [`Reset`] must carry (`0x5352`, the ASCII bytes `R S` little-endian).
pub const RESET_KEY: u16 = 0x5352;

/// Number of pressure channels a message can carry (channels `0..CHANNELS`).
pub const CHANNELS: usize = 4;

/// Vent mask meaning "every channel": the board also closes its master supply valve.
pub const VENT_ALL: u8 = 0xFF;

/// The host sends a [`Heartbeat`] to every board at this period (ms), whatever else it sends.
pub const HEARTBEAT_PERIOD_MS: u32 = 100;
/// When a board has decoded no valid host message for this long (ms) it vents every channel,
/// closes its supply valve and latches [`StatusFlags::WATCHDOG_TRIPPED`]: never earlier, and
/// vented by 10 ms later (README section 6.7).
pub const WATCHDOG_TIMEOUT_MS: u32 = 300;
/// A board should send the [`Ack`] of a host message within this time (ms) of its last byte:
/// a target, not a promise; a later Ack is still sent, and the host accepts it while the
/// message is outstanding (README sections 6.2, 7).
pub const BOARD_ACK_DEADLINE_MS: u32 = 5;
/// The host waits this long (ms) for the [`Ack`] of a message before re-sending it.
pub const ACK_TIMEOUT_MS: u32 = 20;
/// How many times the host re-sends an unacknowledged message (same bytes, same seq) before it
/// declares the link down; 1 + this many transmissions in all.
pub const ACK_RETRIES: u8 = 3;
/// A board sends [`Status`] at least this often (ms), and also at once on any change.
pub const STATUS_PERIOD_MS: u32 = 1000;
/// A board trips [`StatusFlags::OVER_PRESSURE`] at the latest when a channel's pressure stays
/// above this percentage of its `max_pressure` for [`OVER_PRESSURE_TRIP_MS`] (it may trip
/// sooner).
pub const OVER_PRESSURE_TRIP_PERCENT: u32 = 110;
/// See [`OVER_PRESSURE_TRIP_PERCENT`] (ms). The board reads its sensors at least every 5 ms
/// and has vented within 25 ms of the first reading above the threshold (README section 6.8).
pub const OVER_PRESSURE_TRIP_MS: u32 = 20;
/// Highest sample rate (Hz) the protocol allows in [`Configure::sample_rate_hz`]; a board may
/// reject lower rates it cannot sustain with [`AckStatus::BAD_VALUE`]. 0 stops the stream.
pub const MAX_SAMPLE_RATE_HZ: u16 = 1000;
