//! The classic-CAN encoding: 11-bit identifier `kind << 4 | node`, data `seq u16 LE, body`.

use crate::error::{DecodeError, EncodeError};
use crate::message::{Message, MsgType, Reader, Sample, Writer};
use crate::types::{NodeId, Pressure, SampleFlags};

/// The highest 11-bit identifier.
pub const CAN_MAX_ID: u16 = 0x7FF;

/// A classic CAN data frame with an 11-bit identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct CanFrame {
    /// The 11-bit identifier (0..=0x7FF).
    pub id: u16,
    /// Data length code, 0..=8.
    pub len: u8,
    /// Data bytes; those past `len` are ignored (the encoder zeroes them).
    pub data: [u8; 8],
}

impl CanFrame {
    /// A frame with identifier `id` and data `data`; `None` if `id` is above 0x7FF or `data`
    /// is longer than 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Option<CanFrame> {
        if id > CAN_MAX_ID || data.len() > 8 {
            return None;
        }
        let mut frame = CanFrame {
            id,
            len: data.len() as u8,
            data: [0; 8],
        };
        frame.data[..data.len()].copy_from_slice(data);
        Some(frame)
    }

    /// The data bytes `data[..len]` (at most 8).
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }

    /// The kind: bits 10..=4 of the identifier.
    pub const fn kind(&self) -> u8 {
        ((self.id >> 4) & 0x7F) as u8
    }

    /// The node id: bits 3..=0 of the identifier.
    pub const fn node(&self) -> NodeId {
        NodeId::from_low_bits(self.id as u8)
    }
}

/// The identifier of a frame of type `t` to or from `node`: `t << 4 | node`.
pub const fn can_id(t: MsgType, node: NodeId) -> u16 {
    ((t.code() as u16) << 4) | node.get() as u16
}

/// One to three CAN frames encoding one message, in the order they are to be sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CanFrames {
    frames: [CanFrame; 3],
    len: u8,
}

impl CanFrames {
    /// The frames.
    pub fn as_slice(&self) -> &[CanFrame] {
        &self.frames[..usize::from(self.len)]
    }

    /// How many frames (1, or 3 for a sample).
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }
}

impl<'a> IntoIterator for &'a CanFrames {
    type Item = &'a CanFrame;
    type IntoIter = core::slice::Iter<'a, CanFrame>;

    fn into_iter(self) -> Self::IntoIter {
        self.as_slice().iter()
    }
}

/// One of the three CAN frames of a [`Sample`]; all three carry the sample's seq.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SamplePart {
    /// Kind 0x08: seq, board time, flags.
    A {
        /// Sample counter.
        seq: u16,
        /// Board clock at the measurement (µs).
        board_time_us: u32,
        /// Sample flags.
        flags: SampleFlags,
    },
    /// Kind 0x09: seq, pressures of channels 0, 1, 2.
    B {
        /// Sample counter.
        seq: u16,
        /// Pressures of channels 0..=2.
        pressures: [Pressure; 3],
    },
    /// Kind 0x0A: seq, pressure of channel 3, supply pressure.
    C {
        /// Sample counter.
        seq: u16,
        /// Pressure of channel 3.
        pressure3: Pressure,
        /// Supply pressure.
        supply: Pressure,
    },
}

impl SamplePart {
    /// The sample counter the part belongs to.
    pub const fn seq(&self) -> u16 {
        match *self {
            SamplePart::A { seq, .. } | SamplePart::B { seq, .. } | SamplePart::C { seq, .. } => {
                seq
            }
        }
    }

    /// The part's type (its CAN kind).
    pub const fn msg_type(&self) -> MsgType {
        match self {
            SamplePart::A { .. } => MsgType::Sample,
            SamplePart::B { .. } => MsgType::SampleB,
            SamplePart::C { .. } => MsgType::SampleC,
        }
    }

    /// The three parts of `s`, in sending order A, B, C.
    pub const fn split(s: &Sample) -> [SamplePart; 3] {
        [
            SamplePart::A {
                seq: s.seq,
                board_time_us: s.board_time_us,
                flags: s.flags,
            },
            SamplePart::B {
                seq: s.seq,
                pressures: [s.pressures[0], s.pressures[1], s.pressures[2]],
            },
            SamplePart::C {
                seq: s.seq,
                pressure3: s.pressures[3],
                supply: s.supply,
            },
        ]
    }
}

/// What one CAN frame decodes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CanDecoded {
    /// A whole message.
    Message(Message),
    /// One third of a sample; pair the parts with a [`SampleAssembler`] (or use
    /// [`CanDecoder`]).
    SamplePart(SamplePart),
}

/// Encodes one sample part as a frame from `node`.
pub fn encode_can_sample_part(part: &SamplePart, node: NodeId) -> CanFrame {
    let t = part.msg_type();
    let mut data = [0u8; 8];
    let mut w = Writer {
        out: &mut data,
        pos: 0,
    };
    w.u16(part.seq());
    match *part {
        SamplePart::A {
            board_time_us,
            flags,
            ..
        } => {
            w.u32(board_time_us);
            w.u8(flags.0);
        }
        SamplePart::B { pressures, .. } => {
            for p in pressures {
                w.pressure(p);
            }
        }
        SamplePart::C {
            pressure3, supply, ..
        } => {
            w.pressure(pressure3);
            w.pressure(supply);
        }
    }
    let len = w.pos as u8;
    CanFrame {
        id: can_id(t, node),
        len,
        data,
    }
}

/// Encodes `msg` as the CAN frames to or from `node`: one frame, or three for a
/// [`Sample`]. [`Message::SetPressures`] has no CAN encoding.
pub fn encode_can(msg: &Message, node: NodeId) -> Result<CanFrames, EncodeError> {
    let t = msg.msg_type();
    let mut frames = CanFrames {
        frames: [CanFrame::default(); 3],
        len: 1,
    };
    match msg {
        Message::Sample(s) => {
            for (slot, part) in frames.frames.iter_mut().zip(SamplePart::split(s)) {
                *slot = encode_can_sample_part(&part, node);
            }
            frames.len = 3;
        }
        Message::SetPressures(_) => return Err(EncodeError::NotOnCan { msg_type: t }),
        _ => {
            let mut data = [0u8; 8];
            data[..2].copy_from_slice(&msg.seq().to_le_bytes());
            let body = msg.write_body(&mut data[2..]);
            frames.frames[0] = CanFrame {
                id: can_id(t, node),
                len: 2 + body as u8,
                data,
            };
        }
    }
    Ok(frames)
}

/// Decodes one CAN frame: its node id and a message or sample part.
pub fn decode_can(frame: &CanFrame) -> Result<(NodeId, CanDecoded), DecodeError> {
    if frame.id > CAN_MAX_ID {
        return Err(DecodeError::BadCanId { id: frame.id });
    }
    if frame.len > 8 {
        return Err(DecodeError::BadCanLen { len: frame.len });
    }
    let node = frame.node();
    let data = frame.payload();
    let seq = match data {
        [lo, hi, ..] => Some(u16::from_le_bytes([*lo, *hi])),
        _ => None,
    };
    let kind = frame.kind();
    let Some((t, expected)) = MsgType::from_code(kind).and_then(|t| t.can_len().map(|n| (t, n)))
    else {
        return Err(DecodeError::UnknownType {
            msg_type: kind,
            seq,
        });
    };
    let (true, Some(seq)) = (frame.len == expected, seq) else {
        return Err(DecodeError::BadLength {
            msg_type: t,
            seq,
            len: usize::from(frame.len),
        });
    };
    let body = &data[2..];
    let mut r = Reader { data: body, pos: 0 };
    let decoded = match t {
        MsgType::Sample => CanDecoded::SamplePart(SamplePart::A {
            seq,
            board_time_us: r.u32(),
            flags: SampleFlags(r.u8()),
        }),
        MsgType::SampleB => CanDecoded::SamplePart(SamplePart::B {
            seq,
            pressures: [r.pressure(), r.pressure(), r.pressure()],
        }),
        MsgType::SampleC => CanDecoded::SamplePart(SamplePart::C {
            seq,
            pressure3: r.pressure(),
            supply: r.pressure(),
        }),
        _ => CanDecoded::Message(Message::read_body(t, seq, body)?),
    };
    Ok((node, decoded))
}

/// Pairs the three parts of each sample from one node by their seq.
///
/// Parts may come in any order. A part with a seq other than the one being assembled abandons
/// the unfinished sample (counted in [`SampleAssembler::incomplete`]) and starts the new one;
/// a repeated part replaces the earlier copy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct SampleAssembler {
    seq: u16,
    have: u8,
    sample: PartialSample,
    incomplete: u32,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
struct PartialSample {
    board_time_us: u32,
    flags: u8,
    pressures: [i16; 4],
    supply: i16,
}

impl SampleAssembler {
    /// An assembler with nothing pending.
    pub const fn new() -> SampleAssembler {
        SampleAssembler {
            seq: 0,
            have: 0,
            sample: PartialSample {
                board_time_us: 0,
                flags: 0,
                pressures: [0; 4],
                supply: 0,
            },
            incomplete: 0,
        }
    }

    /// Adds a part; returns the sample once all three parts of its seq are in.
    pub fn push(&mut self, part: SamplePart) -> Option<Sample> {
        let seq = part.seq();
        if self.have != 0 && seq != self.seq {
            self.incomplete = self.incomplete.saturating_add(1);
            self.have = 0;
        }
        self.seq = seq;
        let s = &mut self.sample;
        match part {
            SamplePart::A {
                board_time_us,
                flags,
                ..
            } => {
                s.board_time_us = board_time_us;
                s.flags = flags.0;
                self.have |= 1;
            }
            SamplePart::B { pressures, .. } => {
                for (dst, p) in s.pressures.iter_mut().zip(pressures) {
                    *dst = p.raw();
                }
                self.have |= 2;
            }
            SamplePart::C {
                pressure3, supply, ..
            } => {
                s.pressures[3] = pressure3.raw();
                s.supply = supply.raw();
                self.have |= 4;
            }
        }
        if self.have != 0b111 {
            return None;
        }
        self.have = 0;
        Some(Sample {
            seq,
            board_time_us: s.board_time_us,
            pressures: s.pressures.map(Pressure::from_raw),
            supply: Pressure::from_raw(s.supply),
            flags: SampleFlags(s.flags),
        })
    }

    /// Samples abandoned because a part of a later sample came before they were complete.
    pub fn incomplete(&self) -> u32 {
        self.incomplete
    }

    /// Whether parts of an unfinished sample are held.
    pub fn is_pending(&self) -> bool {
        self.have != 0
    }
}

/// What a [`CanDecoder`] has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct CanDecoderStats {
    /// Whole messages returned (samples included).
    pub messages: u32,
    /// Sample parts accepted.
    pub sample_parts: u32,
    /// Frames that did not decode.
    pub dropped: u32,
    /// Samples abandoned unfinished (all nodes).
    pub incomplete_samples: u32,
}

/// Decodes CAN frames into whole messages, assembling samples per node.
#[derive(Clone, Debug, Default)]
pub struct CanDecoder {
    assemblers: [SampleAssembler; 16],
    stats: CanDecoderStats,
}

impl CanDecoder {
    /// A decoder with nothing pending.
    pub const fn new() -> CanDecoder {
        CanDecoder {
            assemblers: [SampleAssembler::new(); 16],
            stats: CanDecoderStats {
                messages: 0,
                sample_parts: 0,
                dropped: 0,
                incomplete_samples: 0,
            },
        }
    }

    /// Takes one frame; returns the message it completes, if any (a sample part completes a
    /// message only when it is the last of its three).
    pub fn push(&mut self, frame: &CanFrame) -> Result<Option<(NodeId, Message)>, DecodeError> {
        let (node, decoded) = match decode_can(frame) {
            Ok(d) => d,
            Err(e) => {
                self.stats.dropped = self.stats.dropped.saturating_add(1);
                return Err(e);
            }
        };
        let msg = match decoded {
            CanDecoded::Message(m) => Some(m),
            CanDecoded::SamplePart(part) => {
                self.stats.sample_parts = self.stats.sample_parts.saturating_add(1);
                let asm = &mut self.assemblers[usize::from(node.get())];
                let before = asm.incomplete();
                let sample = asm.push(part);
                let lost = asm.incomplete().saturating_sub(before);
                self.stats.incomplete_samples = self.stats.incomplete_samples.saturating_add(lost);
                sample.map(Message::Sample)
            }
        };
        if msg.is_some() {
            self.stats.messages = self.stats.messages.saturating_add(1);
        }
        Ok(msg.map(|m| (node, m)))
    }

    /// Counts since creation.
    pub fn stats(&self) -> &CanDecoderStats {
        &self.stats
    }
}
