//! The message set, and the byte layout of each message's body.
//!
//! A message's *body* is everything after its sequence number. Serial frames carry
//! `type, seq, body, crc`; CAN frames carry `seq, body` in their data bytes (the type is in the
//! identifier). Both links use the same body layout, little-endian, except for [`Sample`],
//! which CAN splits into three frames (see [`SamplePart`](crate::SamplePart)).

use crate::CHANNELS;
use crate::error::DecodeError;
use crate::types::{
    AckStatus, BoardFeatures, ChannelMode, ChannelModes, Pressure, SampleFlags, StatusFlags,
};

/// Which way a message travels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// From the host to a board.
    HostToBoard,
    /// From a board to the host.
    BoardToHost,
}

/// The type byte of a serial frame, which is also the *kind* in a CAN identifier
/// (`id = kind << 4 | node`): lower numbers win CAN arbitration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum MsgType {
    /// 0x01, host -> board: vent channels (highest priority).
    Vent = 0x01,
    /// 0x02, host -> board: keep-alive for the board's watchdog.
    Heartbeat = 0x02,
    /// 0x03, board -> host: fault flags and vented channels.
    Status = 0x03,
    /// 0x04, board -> host: the answer to every host message.
    Ack = 0x04,
    /// 0x05, host -> board: one channel's pressure set-point.
    SetPressure = 0x05,
    /// 0x06, host -> board: one valve-pair channel's duty cycles.
    SetValves = 0x06,
    /// 0x07, host -> board, serial only: all four set-points at once.
    SetPressures = 0x07,
    /// 0x08, board -> host: a whole sample on serial; on CAN the first of three parts
    /// (seq, time, flags).
    Sample = 0x08,
    /// 0x09, board -> host, CAN only: sample part B (pressures of channels 0..=2).
    SampleB = 0x09,
    /// 0x0A, board -> host, CAN only: sample part C (channel 3 and supply pressure).
    SampleC = 0x0A,
    /// 0x0B, host -> board: configure a channel and the sample rate.
    Configure = 0x0B,
    /// 0x0C, host -> board: clear latched faults.
    ClearFaults = 0x0C,
    /// 0x0D, host -> board: ask for a [`Status`] now.
    GetStatus = 0x0D,
    /// 0x0E, host -> board: ask for the [`Version`].
    GetVersion = 0x0E,
    /// 0x0F, board -> host: protocol and firmware version.
    Version = 0x0F,
    /// 0x10 (1.1), host -> board: ask for the [`BoardCapabilities`] and one
    /// [`ChannelCapabilities`] per channel.
    GetCapabilities = 0x10,
    /// 0x11 (1.1), board -> host: sample rate, vacuum and feature limits of the board.
    BoardCapabilities = 0x11,
    /// 0x12 (1.1), board -> host: what one channel's hardware can do.
    ChannelCapabilities = 0x12,
    /// 0x13 (1.1), host -> board: return to the state after reset (everything vented).
    Reset = 0x13,
}

impl MsgType {
    /// Every type of protocol 1.1, by code (1.0's are the first 15).
    pub const ALL: [MsgType; 19] = [
        MsgType::Vent,
        MsgType::Heartbeat,
        MsgType::Status,
        MsgType::Ack,
        MsgType::SetPressure,
        MsgType::SetValves,
        MsgType::SetPressures,
        MsgType::Sample,
        MsgType::SampleB,
        MsgType::SampleC,
        MsgType::Configure,
        MsgType::ClearFaults,
        MsgType::GetStatus,
        MsgType::GetVersion,
        MsgType::Version,
        MsgType::GetCapabilities,
        MsgType::BoardCapabilities,
        MsgType::ChannelCapabilities,
        MsgType::Reset,
    ];

    /// The type with this code, if protocol 1.1 defines it.
    pub const fn from_code(code: u8) -> Option<MsgType> {
        if code >= 1 && code as usize <= Self::ALL.len() {
            Some(Self::ALL[code as usize - 1])
        } else {
            None
        }
    }

    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Which way messages of this type travel.
    pub const fn direction(self) -> Direction {
        match self {
            MsgType::Status
            | MsgType::Ack
            | MsgType::Sample
            | MsgType::SampleB
            | MsgType::SampleC
            | MsgType::Version
            | MsgType::BoardCapabilities
            | MsgType::ChannelCapabilities => Direction::BoardToHost,
            _ => Direction::HostToBoard,
        }
    }

    /// Bytes after the seq on serial (`None`: not carried on serial).
    pub const fn serial_payload_len(self) -> Option<usize> {
        Some(match self {
            MsgType::Vent => 1,
            MsgType::Heartbeat => 2,
            MsgType::Status => 5,
            MsgType::Ack => 2,
            MsgType::SetPressure => 3,
            MsgType::SetValves => 3,
            MsgType::SetPressures => 8,
            MsgType::Sample => 15,
            MsgType::SampleB | MsgType::SampleC => return None,
            MsgType::Configure => 6,
            MsgType::ClearFaults | MsgType::GetStatus | MsgType::GetVersion => 0,
            MsgType::Version => 6,
            MsgType::GetCapabilities => 0,
            MsgType::BoardCapabilities => 5,
            MsgType::ChannelCapabilities => 4,
            MsgType::Reset => 2,
        })
    }

    /// Whether this type was added by protocol 1.1 (a 1.0 board answers it `bad_message`).
    pub const fn since_1_1(self) -> bool {
        self.code() >= MsgType::GetCapabilities.code()
    }

    /// The data length code on CAN, seq included (`None`: not carried on CAN).
    pub const fn can_len(self) -> Option<u8> {
        Some(match self {
            MsgType::SetPressures => return None,
            MsgType::Sample => 7,
            MsgType::SampleB => 8,
            MsgType::SampleC => 6,
            other => match other.serial_payload_len() {
                Some(n) => 2 + n as u8,
                None => return None,
            },
        })
    }
}

/// Host -> board: configure one channel, and the board's sample rate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Configure {
    /// Host sequence number.
    pub seq: u16,
    /// Channel 0..=3.
    pub channel: u8,
    /// How the channel's valves are driven.
    pub mode: ChannelMode,
    /// Highest set-point the channel accepts, and the base of its over-pressure trip (> 0).
    pub max_pressure: Pressure,
    /// Samples per second for the whole board (0 = no samples; at most
    /// [`MAX_SAMPLE_RATE_HZ`](crate::MAX_SAMPLE_RATE_HZ)). The last accepted Configure wins.
    pub sample_rate_hz: u16,
}

/// Host -> board: one channel's pressure set-point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SetPressure {
    /// Host sequence number.
    pub seq: u16,
    /// Channel 0..=3.
    pub channel: u8,
    /// Gauge set-point; [`Pressure::NONE`] is refused with `BAD_VALUE`.
    pub setpoint: Pressure,
}

/// Host -> board, serial only: the set-points of channels 0..=3 in one message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SetPressures {
    /// Host sequence number.
    pub seq: u16,
    /// Gauge set-points by channel; [`Pressure::NONE`] leaves that channel as it is (vented
    /// channels stay vented, channels the board lacks must be `NONE`).
    pub setpoints: [Pressure; CHANNELS],
}

/// Host -> board: open-loop duty cycles of one valve-pair channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SetValves {
    /// Host sequence number.
    pub seq: u16,
    /// Channel 0..=3.
    pub channel: u8,
    /// Inlet valve duty, 0 (closed) ..= 255 (always open).
    pub inlet_duty: u8,
    /// Exhaust valve duty, 0 (closed) ..= 255 (always open).
    pub exhaust_duty: u8,
}

/// Host -> board: vent the channels of `mask` to atmosphere.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Vent {
    /// Host sequence number.
    pub seq: u16,
    /// Bit `i` set: vent channel `i`. Exactly [`VENT_ALL`](crate::VENT_ALL) (0xFF) also closes
    /// the master supply valve. Bits of channels the board lacks are ignored.
    pub mask: u8,
}

/// Host -> board: keep-alive, sent every
/// [`HEARTBEAT_PERIOD_MS`](crate::HEARTBEAT_PERIOD_MS).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// Host sequence number.
    pub seq: u16,
    /// Heartbeats sent so far (wraps); for logs only.
    pub counter: u16,
}

/// Host -> board: clear the latched faults whose cause has gone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ClearFaults {
    /// Host sequence number.
    pub seq: u16,
}

/// Host -> board: send a [`Status`] now (after the Ack).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct GetStatus {
    /// Host sequence number.
    pub seq: u16,
}

/// Host -> board: send the [`Version`] (after the Ack).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct GetVersion {
    /// Host sequence number.
    pub seq: u16,
}

/// Board -> host: one measurement of every channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Sample {
    /// Sample counter: +1 per sample sent (wraps); a gap means lost samples.
    pub seq: u16,
    /// Board clock at the measurement (µs, wraps every 2^32 µs, about 71.6 min).
    pub board_time_us: u32,
    /// Gauge pressure by channel; [`Pressure::NONE`] for no valid reading or no such channel.
    pub pressures: [Pressure; CHANNELS],
    /// Gauge supply pressure; [`Pressure::NONE`] if the board does not measure it.
    pub supply: Pressure,
    /// Tip contact and a fault summary.
    pub flags: SampleFlags,
}

/// Board -> host: the answer to one host message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Ack {
    /// The sequence number of the host message answered.
    pub seq: u16,
    /// The type code of the host message answered (raw: it may be a type the board does not
    /// know). A checked `Configure` (CAN kind `0x1B`) is answered with `0x0B`.
    pub acked_type: u8,
    /// Accepted, or why not.
    pub status: AckStatus,
}

/// Board -> host: the board's fault and vent state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Status {
    /// Status counter: +1 per Status sent (wraps).
    pub seq: u16,
    /// Faults and states.
    pub flags: StatusFlags,
    /// Bit `i` set: channel `i` is vented (bits of channels the board lacks are 0).
    pub vented_mask: u8,
    /// Frames the board has dropped since reset (bad COBS, CRC, length, type, value), saturating
    /// at 65535.
    pub rx_dropped: u16,
}

/// Board -> host: protocol and firmware version, and the board's size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Version {
    /// The sequence number of the `GetVersion` answered.
    pub seq: u16,
    /// Protocol major version the firmware implements.
    pub protocol_major: u8,
    /// Protocol minor version the firmware implements.
    pub protocol_minor: u8,
    /// Firmware major version.
    pub firmware_major: u8,
    /// Firmware minor version.
    pub firmware_minor: u8,
    /// Firmware patch version.
    pub firmware_patch: u8,
    /// Pressure channels the board has (1..=4).
    pub channels: u8,
}

/// Host -> board (1.1): ask for the board's capabilities. Answered with the Ack, then one
/// [`BoardCapabilities`] and one [`ChannelCapabilities`] per channel the board has, in
/// channel order, all with this seq.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct GetCapabilities {
    /// Host sequence number.
    pub seq: u16,
}

/// Board -> host (1.1): what the whole board can do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BoardCapabilities {
    /// The seq of the `GetCapabilities` answered.
    pub seq: u16,
    /// The highest `sample_rate_hz` the board sustains on this link (1..=1000).
    pub max_sample_rate_hz: u16,
    /// The lowest set-point the board accepts: [`Pressure::ZERO`] without a vacuum source,
    /// negative with one.
    pub vacuum_limit: Pressure,
    /// Optional features.
    pub features: BoardFeatures,
}

/// Board -> host (1.1): what one channel's hardware can do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ChannelCapabilities {
    /// The seq of the `GetCapabilities` answered.
    pub seq: u16,
    /// Channel 0..=3.
    pub channel: u8,
    /// The modes the channel supports.
    pub modes: ChannelModes,
    /// The hardware pressure limit: the highest `Configure.max_pressure` accepted.
    pub max_pressure: Pressure,
}

/// Host -> board (1.1): return to the state after reset (README section 6.1): every channel
/// vented and unconfigured, the supply closed, faults cleared, watchdog disarmed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Reset {
    /// Host sequence number.
    pub seq: u16,
    /// Must be [`RESET_KEY`](crate::RESET_KEY); anything else is answered `bad_value` and
    /// does nothing (so that no corrupted frame resets a board by accident).
    pub key: u16,
}

/// Any message of protocol 1.1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Message {
    /// See [`Configure`].
    Configure(Configure),
    /// See [`SetPressure`].
    SetPressure(SetPressure),
    /// See [`SetPressures`].
    SetPressures(SetPressures),
    /// See [`SetValves`].
    SetValves(SetValves),
    /// See [`Vent`].
    Vent(Vent),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
    /// See [`ClearFaults`].
    ClearFaults(ClearFaults),
    /// See [`GetStatus`].
    GetStatus(GetStatus),
    /// See [`GetVersion`].
    GetVersion(GetVersion),
    /// See [`Sample`].
    Sample(Sample),
    /// See [`Ack`].
    Ack(Ack),
    /// See [`Status`].
    Status(Status),
    /// See [`Version`].
    Version(Version),
    /// See [`GetCapabilities`] (1.1).
    GetCapabilities(GetCapabilities),
    /// See [`BoardCapabilities`] (1.1).
    BoardCapabilities(BoardCapabilities),
    /// See [`ChannelCapabilities`] (1.1).
    ChannelCapabilities(ChannelCapabilities),
    /// See [`Reset`] (1.1).
    Reset(Reset),
}

macro_rules! impl_from {
    ($($t:ident),*) => {$(
        impl From<$t> for Message {
            fn from(m: $t) -> Message {
                Message::$t(m)
            }
        }
    )*};
}
impl_from!(
    Configure,
    SetPressure,
    SetPressures,
    SetValves,
    Vent,
    Heartbeat,
    ClearFaults,
    GetStatus,
    GetVersion,
    Sample,
    Ack,
    Status,
    Version,
    GetCapabilities,
    BoardCapabilities,
    ChannelCapabilities,
    Reset
);

impl Message {
    /// The message's type.
    pub const fn msg_type(&self) -> MsgType {
        match self {
            Message::Configure(_) => MsgType::Configure,
            Message::SetPressure(_) => MsgType::SetPressure,
            Message::SetPressures(_) => MsgType::SetPressures,
            Message::SetValves(_) => MsgType::SetValves,
            Message::Vent(_) => MsgType::Vent,
            Message::Heartbeat(_) => MsgType::Heartbeat,
            Message::ClearFaults(_) => MsgType::ClearFaults,
            Message::GetStatus(_) => MsgType::GetStatus,
            Message::GetVersion(_) => MsgType::GetVersion,
            Message::Sample(_) => MsgType::Sample,
            Message::Ack(_) => MsgType::Ack,
            Message::Status(_) => MsgType::Status,
            Message::Version(_) => MsgType::Version,
            Message::GetCapabilities(_) => MsgType::GetCapabilities,
            Message::BoardCapabilities(_) => MsgType::BoardCapabilities,
            Message::ChannelCapabilities(_) => MsgType::ChannelCapabilities,
            Message::Reset(_) => MsgType::Reset,
        }
    }

    /// The sequence number in the frame header (its meaning depends on the type: the host's
    /// counter, the answered host seq for Ack and Version, the sample or status counter).
    pub const fn seq(&self) -> u16 {
        match self {
            Message::Configure(m) => m.seq,
            Message::SetPressure(m) => m.seq,
            Message::SetPressures(m) => m.seq,
            Message::SetValves(m) => m.seq,
            Message::Vent(m) => m.seq,
            Message::Heartbeat(m) => m.seq,
            Message::ClearFaults(m) => m.seq,
            Message::GetStatus(m) => m.seq,
            Message::GetVersion(m) => m.seq,
            Message::Sample(m) => m.seq,
            Message::Ack(m) => m.seq,
            Message::Status(m) => m.seq,
            Message::Version(m) => m.seq,
            Message::GetCapabilities(m) => m.seq,
            Message::BoardCapabilities(m) => m.seq,
            Message::ChannelCapabilities(m) => m.seq,
            Message::Reset(m) => m.seq,
        }
    }

    /// Which way the message travels.
    pub const fn direction(&self) -> Direction {
        self.msg_type().direction()
    }

    /// Writes the serial body (everything after the seq) into `out`, which must hold
    /// [`MsgType::serial_payload_len`] bytes; returns that length.
    pub(crate) fn write_body(&self, out: &mut [u8]) -> usize {
        let mut w = Writer { out, pos: 0 };
        match self {
            Message::Configure(m) => {
                w.u8(m.channel);
                w.u8(m.mode.code());
                w.pressure(m.max_pressure);
                w.u16(m.sample_rate_hz);
            }
            Message::SetPressure(m) => {
                w.u8(m.channel);
                w.pressure(m.setpoint);
            }
            Message::SetPressures(m) => {
                for &p in &m.setpoints {
                    w.pressure(p);
                }
            }
            Message::SetValves(m) => {
                w.u8(m.channel);
                w.u8(m.inlet_duty);
                w.u8(m.exhaust_duty);
            }
            Message::Vent(m) => w.u8(m.mask),
            Message::Heartbeat(m) => w.u16(m.counter),
            Message::ClearFaults(_) | Message::GetStatus(_) | Message::GetVersion(_) => {}
            Message::Sample(m) => {
                w.u32(m.board_time_us);
                w.u8(m.flags.0);
                for &p in &m.pressures {
                    w.pressure(p);
                }
                w.pressure(m.supply);
            }
            Message::Ack(m) => {
                w.u8(m.acked_type);
                w.u8(m.status.0);
            }
            Message::Status(m) => {
                w.u16(m.flags.0);
                w.u8(m.vented_mask);
                w.u16(m.rx_dropped);
            }
            Message::Version(m) => {
                w.u8(m.protocol_major);
                w.u8(m.protocol_minor);
                w.u8(m.firmware_major);
                w.u8(m.firmware_minor);
                w.u8(m.firmware_patch);
                w.u8(m.channels);
            }
            Message::GetCapabilities(_) => {}
            Message::BoardCapabilities(m) => {
                w.u16(m.max_sample_rate_hz);
                w.pressure(m.vacuum_limit);
                w.u8(m.features.0);
            }
            Message::ChannelCapabilities(m) => {
                w.u8(m.channel);
                w.u8(m.modes.0);
                w.pressure(m.max_pressure);
            }
            Message::Reset(m) => w.u16(m.key),
        }
        w.pos
    }

    /// Reads a serial body of type `t` (already checked to have the right length).
    pub(crate) fn read_body(t: MsgType, seq: u16, body: &[u8]) -> Result<Message, DecodeError> {
        let mut r = Reader { data: body, pos: 0 };
        Ok(match t {
            MsgType::Configure => {
                let channel = r.u8();
                let mode_code = r.u8();
                let mode = ChannelMode::from_code(mode_code).ok_or(DecodeError::BadValue {
                    msg_type: t,
                    seq,
                    field: "mode",
                })?;
                Message::Configure(Configure {
                    seq,
                    channel,
                    mode,
                    max_pressure: r.pressure(),
                    sample_rate_hz: r.u16(),
                })
            }
            MsgType::SetPressure => Message::SetPressure(SetPressure {
                seq,
                channel: r.u8(),
                setpoint: r.pressure(),
            }),
            MsgType::SetPressures => Message::SetPressures(SetPressures {
                seq,
                setpoints: [r.pressure(), r.pressure(), r.pressure(), r.pressure()],
            }),
            MsgType::SetValves => Message::SetValves(SetValves {
                seq,
                channel: r.u8(),
                inlet_duty: r.u8(),
                exhaust_duty: r.u8(),
            }),
            MsgType::Vent => Message::Vent(Vent { seq, mask: r.u8() }),
            MsgType::Heartbeat => Message::Heartbeat(Heartbeat {
                seq,
                counter: r.u16(),
            }),
            MsgType::ClearFaults => Message::ClearFaults(ClearFaults { seq }),
            MsgType::GetStatus => Message::GetStatus(GetStatus { seq }),
            MsgType::GetVersion => Message::GetVersion(GetVersion { seq }),
            MsgType::Sample => {
                let board_time_us = r.u32();
                let flags = SampleFlags(r.u8());
                let pressures = [r.pressure(), r.pressure(), r.pressure(), r.pressure()];
                Message::Sample(Sample {
                    seq,
                    board_time_us,
                    pressures,
                    supply: r.pressure(),
                    flags,
                })
            }
            MsgType::Ack => Message::Ack(Ack {
                seq,
                acked_type: r.u8(),
                status: AckStatus(r.u8()),
            }),
            MsgType::Status => Message::Status(Status {
                seq,
                flags: StatusFlags(r.u16()),
                vented_mask: r.u8(),
                rx_dropped: r.u16(),
            }),
            MsgType::Version => Message::Version(Version {
                seq,
                protocol_major: r.u8(),
                protocol_minor: r.u8(),
                firmware_major: r.u8(),
                firmware_minor: r.u8(),
                firmware_patch: r.u8(),
                channels: r.u8(),
            }),
            MsgType::GetCapabilities => Message::GetCapabilities(GetCapabilities { seq }),
            MsgType::BoardCapabilities => Message::BoardCapabilities(BoardCapabilities {
                seq,
                max_sample_rate_hz: r.u16(),
                vacuum_limit: r.pressure(),
                features: BoardFeatures(r.u8()),
            }),
            MsgType::ChannelCapabilities => Message::ChannelCapabilities(ChannelCapabilities {
                seq,
                channel: r.u8(),
                modes: ChannelModes(r.u8()),
                max_pressure: r.pressure(),
            }),
            MsgType::Reset => Message::Reset(Reset { seq, key: r.u16() }),
            MsgType::SampleB | MsgType::SampleC => {
                return Err(DecodeError::UnknownType {
                    msg_type: t.code(),
                    seq: Some(seq),
                });
            }
        })
    }
}

/// Little-endian writer that never panics (writes past the end are dropped; callers size the
/// buffer from the type's length).
pub(crate) struct Writer<'a> {
    pub(crate) out: &'a mut [u8],
    pub(crate) pos: usize,
}

impl Writer<'_> {
    pub(crate) fn u8(&mut self, v: u8) {
        if let Some(b) = self.out.get_mut(self.pos) {
            *b = v;
        }
        self.pos += 1;
    }
    pub(crate) fn u16(&mut self, v: u16) {
        for b in v.to_le_bytes() {
            self.u8(b);
        }
    }
    pub(crate) fn u32(&mut self, v: u32) {
        for b in v.to_le_bytes() {
            self.u8(b);
        }
    }
    pub(crate) fn pressure(&mut self, p: Pressure) {
        self.u16(p.raw() as u16);
    }
}

/// Little-endian reader that never panics (reads past the end give 0; callers check the length
/// first).
pub(crate) struct Reader<'a> {
    pub(crate) data: &'a [u8],
    pub(crate) pos: usize,
}

impl Reader<'_> {
    pub(crate) fn u8(&mut self) -> u8 {
        let v = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        v
    }
    pub(crate) fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    pub(crate) fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    pub(crate) fn pressure(&mut self) -> Pressure {
        Pressure::from_raw(self.u16() as i16)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_codes_are_dense_and_consistent() {
        for (i, t) in MsgType::ALL.iter().enumerate() {
            assert_eq!(t.code() as usize, i + 1);
            assert_eq!(MsgType::from_code(t.code()), Some(*t));
        }
        assert_eq!(MsgType::from_code(0), None);
        assert_eq!(MsgType::from_code(0x14), None);
        assert!(!MsgType::Version.since_1_1() && MsgType::Reset.since_1_1());
        for t in MsgType::ALL {
            if let Some(n) = t.can_len() {
                assert!(n <= 8, "{t:?}");
            }
        }
    }
}
