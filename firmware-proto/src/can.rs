//! The classic-CAN encoding: 11-bit identifier `kind << 4 | node`, data `seq u16 LE, body`.

use crate::crc::{CRC16_INIT, crc16_update};
use crate::crc8::{CRC8_INIT, crc8_finish, crc8_update};
use crate::error::{DecodeError, EncodeError};
use crate::message::{Configure, Message, MsgType, Reader, Sample, Writer};
use crate::types::{ChannelMode, NodeId, Pressure, SampleFlags};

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

/// The CAN kind of `Configure` in the checked encoding (1.1): its 1.0 frame already has 8
/// data bytes, so the checked form packs channel and mode into one byte (README 5.7).
pub const CONFIGURE_CHECKED_KIND: u8 = 0x1B;

/// Which form a CAN frame came in (README section 5.7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum CanForm {
    /// The 1.0 form: no check byte. Sample parts A and B are always in this form (their
    /// check travels in part C).
    #[default]
    Plain,
    /// The checked form, check byte verified.
    Checked,
    /// A sample part C in the checked form: its last two bytes are the CRC-16 over the whole
    /// sample (parts A, B, C: [`can_sample_check`]), to be verified once the sample is
    /// assembled.
    SampleCheck(u16),
}

/// The CRC-8 check over `frames`: for each frame, its identifier as two bytes little-endian,
/// then its data bytes (`payload()`).
pub fn can_check(frames: &[CanFrame]) -> u8 {
    let mut reg = CRC8_INIT;
    for f in frames {
        reg = crc8_update(reg, &f.id.to_le_bytes());
        reg = crc8_update(reg, f.payload());
    }
    crc8_finish(reg)
}

/// The check of a sample in the checked form: CRC-16/CCITT-FALSE (the serial CRC) over its
/// three plain frames, each as its identifier (two bytes little-endian) then its data. A
/// CRC-16 rather than the CRC-8 because the sample covers 216 bits, beyond the 119 up to
/// which the CRC-8 detects every 3-bit error (README section 5.7).
pub fn can_sample_check(frames: &[CanFrame]) -> u16 {
    let mut crc = CRC16_INIT;
    for f in frames {
        crc = crc16_update(crc, &f.id.to_le_bytes());
        crc = crc16_update(crc, f.payload());
    }
    crc
}

/// Appends `check` as one more data byte (the frame has at most 7).
fn with_check_byte(mut f: CanFrame, check: u8) -> CanFrame {
    let n = usize::from(f.len.min(7));
    f.data[n] = check;
    f.len = n as u8 + 1;
    f
}

/// Encodes `msg` in the checked CAN form of protocol 1.1 (README section 5.7): the 1.0 frame
/// with one more data byte, the CRC-8 of [`can_check`]; for a sample the CRC-16 of all three
/// frames ([`can_sample_check`]) as two more bytes of part C; for `Configure` a frame of kind
/// [`CONFIGURE_CHECKED_KIND`].
/// `GetVersion` and `Version` have no checked form ([`EncodeError::NoCheckedForm`]), nor
/// does `SetPressures` have any CAN form.
pub fn encode_can_checked(msg: &Message, node: NodeId) -> Result<CanFrames, EncodeError> {
    let t = msg.msg_type();
    match msg {
        Message::GetVersion(_) | Message::Version(_) => {
            Err(EncodeError::NoCheckedForm { msg_type: t })
        }
        Message::Configure(c) => {
            if c.channel > 0x0F {
                return Err(EncodeError::NoCheckedForm { msg_type: t });
            }
            let mut data = [0u8; 8];
            let mut w = Writer {
                out: &mut data,
                pos: 0,
            };
            w.u16(c.seq);
            w.u8(c.mode.code() << 4 | c.channel);
            w.pressure(c.max_pressure);
            w.u16(c.sample_rate_hz);
            let plain = CanFrame {
                id: (u16::from(CONFIGURE_CHECKED_KIND) << 4) | u16::from(node.get()),
                len: 7,
                data,
            };
            let check = can_check(&[plain]);
            let mut frames = CanFrames {
                frames: [CanFrame::default(); 3],
                len: 1,
            };
            frames.frames[0] = with_check_byte(plain, check);
            Ok(frames)
        }
        Message::Sample(_) => {
            let mut frames = encode_can(msg, node)?;
            let check = can_sample_check(frames.as_slice());
            // Part C has 6 data bytes: room for the two of the check.
            let c = &mut frames.frames[2];
            c.data[6..8].copy_from_slice(&check.to_le_bytes());
            c.len = 8;
            Ok(frames)
        }
        _ => {
            let mut frames = encode_can(msg, node)?;
            let check = can_check(frames.as_slice());
            // Every remaining message is one frame of at most 7 data bytes (checked in the
            // tests).
            frames.frames[0] = with_check_byte(frames.frames[0], check);
            Ok(frames)
        }
    }
}

/// Decodes one CAN frame in either form (README section 5.7): a frame with the 1.0 length is
/// decoded as [`decode_can`] does; a frame one byte longer is the checked form, whose check
/// byte is verified (a mismatch is [`DecodeError::CanCheck`]); a sample part C two bytes
/// longer carries the check of the whole sample ([`CanForm::SampleCheck`]), verified by
/// [`CanDecoder`] once the sample is assembled.
pub fn decode_can_any(frame: &CanFrame) -> Result<(NodeId, CanDecoded, CanForm), DecodeError> {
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
    if kind == CONFIGURE_CHECKED_KIND {
        let (8, Some(seq)) = (frame.len, seq) else {
            return Err(DecodeError::BadLength {
                msg_type: MsgType::Configure,
                seq,
                len: usize::from(frame.len),
            });
        };
        verify(frame)?;
        let packed = data[2];
        let mode = ChannelMode::from_code(packed >> 4).ok_or(DecodeError::BadValue {
            msg_type: MsgType::Configure,
            seq,
            field: "mode",
        })?;
        let mut r = Reader {
            data: &data[3..7],
            pos: 0,
        };
        let msg = Message::Configure(Configure {
            seq,
            channel: packed & 0x0F,
            mode,
            max_pressure: r.pressure(),
            sample_rate_hz: r.u16(),
        });
        return Ok((node, CanDecoded::Message(msg), CanForm::Checked));
    }
    let plain_len = MsgType::from_code(kind).and_then(MsgType::can_len);
    match plain_len {
        Some(n) if frame.len == n => decode_can(frame).map(|(node, d)| (node, d, CanForm::Plain)),
        Some(n) if kind == MsgType::SampleC.code() && frame.len == n + 2 => {
            let mut plain = *frame;
            plain.len = n;
            let k = usize::from(n);
            let check = u16::from_le_bytes([frame.data[k], frame.data[k + 1]]);
            plain.data[k..k + 2].fill(0);
            let (node, decoded) = decode_can(&plain)?;
            Ok((node, decoded, CanForm::SampleCheck(check)))
        }
        Some(n)
            if frame.len == n + 1
                && kind != MsgType::GetVersion.code()
                && kind != MsgType::SampleB.code()
                && kind != MsgType::SampleC.code() =>
        {
            let mut plain = *frame;
            plain.len = n;
            let check = frame.data[usize::from(n)];
            plain.data[usize::from(n)] = 0;
            let (node, decoded) = decode_can_checked_plain(&plain, check)?;
            Ok((node, decoded, CanForm::Checked))
        }
        // Unknown kinds and wrong lengths: the 1.0 decoder gives the right error.
        _ => decode_can(frame).map(|(node, d)| (node, d, CanForm::Plain)),
    }
}

/// Verifies a checked frame's last byte against the rest of it.
fn verify(frame: &CanFrame) -> Result<(), DecodeError> {
    let n = usize::from(frame.len.saturating_sub(1));
    let mut plain = *frame;
    plain.len = n as u8;
    let computed = can_check(&[plain]);
    let received = frame.data[n];
    if computed == received {
        Ok(())
    } else {
        Err(DecodeError::CanCheck {
            computed: computed.into(),
            received: received.into(),
        })
    }
}

/// Decodes the 1.0 part of a checked frame, verifying the check first.
fn decode_can_checked_plain(
    plain: &CanFrame,
    check: u8,
) -> Result<(NodeId, CanDecoded), DecodeError> {
    let computed = can_check(&[*plain]);
    if computed != check {
        return Err(DecodeError::CanCheck {
            computed: computed.into(),
            received: check.into(),
        });
    }
    decode_can(plain)
}

/// What a [`CanDecoder`] accepts (README section 5.7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum CheckPolicy {
    /// Protocol 1.0: the plain form only (a checked frame is a wrong length).
    #[default]
    Plain,
    /// Either form; checked frames are verified. What a host uses before it has negotiated.
    Either,
    /// The checked form only, except the frames that never have one: sample parts A and B
    /// (checked through part C), `Version`, and the `Ack` of a `GetVersion`. A plain frame
    /// is dropped as [`DecodeError::Unchecked`].
    Required,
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
    /// Frames (or assembled samples) dropped for a bad check byte (also in `dropped`).
    pub check_errors: u32,
    /// Plain frames dropped under [`CheckPolicy::Required`] (also in `dropped`).
    pub unchecked: u32,
}

/// Decodes CAN frames into whole messages, assembling samples per node.
#[derive(Clone, Debug, Default)]
pub struct CanDecoder {
    assemblers: [SampleAssembler; 16],
    /// Per node: the form of the latest part C (its sample check, if checked).
    part_c: [CanForm; 16],
    policy: CheckPolicy,
    stats: CanDecoderStats,
}

impl CanDecoder {
    /// A decoder with nothing pending.
    pub const fn new() -> CanDecoder {
        CanDecoder::with_policy(CheckPolicy::Plain)
    }

    /// A decoder with nothing pending that accepts what `policy` says.
    pub const fn with_policy(policy: CheckPolicy) -> CanDecoder {
        CanDecoder {
            assemblers: [SampleAssembler::new(); 16],
            part_c: [CanForm::Plain; 16],
            policy,
            stats: CanDecoderStats {
                messages: 0,
                sample_parts: 0,
                dropped: 0,
                incomplete_samples: 0,
                check_errors: 0,
                unchecked: 0,
            },
        }
    }

    /// Changes what the decoder accepts from the next frame on (after negotiation).
    pub fn set_policy(&mut self, policy: CheckPolicy) {
        self.policy = policy;
    }

    /// What the decoder accepts.
    pub fn policy(&self) -> CheckPolicy {
        self.policy
    }

    fn drop_frame(&mut self, e: DecodeError) -> DecodeError {
        self.stats.dropped = self.stats.dropped.saturating_add(1);
        match e {
            DecodeError::CanCheck { .. } => {
                self.stats.check_errors = self.stats.check_errors.saturating_add(1)
            }
            DecodeError::Unchecked { .. } => {
                self.stats.unchecked = self.stats.unchecked.saturating_add(1)
            }
            _ => {}
        }
        e
    }

    /// Takes one frame; returns the message it completes, if any (a sample part completes a
    /// message only when it is the last of its three).
    pub fn push(&mut self, frame: &CanFrame) -> Result<Option<(NodeId, Message)>, DecodeError> {
        let decoded = match self.policy {
            CheckPolicy::Plain => decode_can(frame).map(|(n, d)| (n, d, CanForm::Plain)),
            CheckPolicy::Either | CheckPolicy::Required => decode_can_any(frame),
        };
        let (node, decoded, form) = match decoded {
            Ok(d) => d,
            Err(e) => return Err(self.drop_frame(e)),
        };
        if self.policy == CheckPolicy::Required && form == CanForm::Plain {
            let exempt = match decoded {
                CanDecoded::SamplePart(SamplePart::A { .. } | SamplePart::B { .. }) => true,
                CanDecoded::Message(Message::Version(_)) => true,
                CanDecoded::Message(Message::Ack(a)) => a.acked_type == MsgType::GetVersion.code(),
                _ => false,
            };
            if !exempt {
                return Err(self.drop_frame(DecodeError::Unchecked {
                    msg_type: frame.kind(),
                }));
            }
        }
        let msg = match decoded {
            CanDecoded::Message(m) => Some(m),
            CanDecoded::SamplePart(part) => {
                self.stats.sample_parts = self.stats.sample_parts.saturating_add(1);
                let slot = usize::from(node.get());
                if let SamplePart::C { .. } = part {
                    self.part_c[slot] = form;
                }
                let asm = &mut self.assemblers[slot];
                let before = asm.incomplete();
                let sample = asm.push(part);
                let lost = asm.incomplete().saturating_sub(before);
                self.stats.incomplete_samples = self.stats.incomplete_samples.saturating_add(lost);
                match (sample, self.part_c[slot]) {
                    (Some(s), CanForm::SampleCheck(received)) => {
                        let computed = sample_check(&s, node);
                        if computed != received {
                            return Err(
                                self.drop_frame(DecodeError::CanCheck { computed, received })
                            );
                        }
                        Some(Message::Sample(s))
                    }
                    (s, _) => s.map(Message::Sample),
                }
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

/// The check of `s` from `node` in the checked form: the CRC-16 over its three plain
/// frames (the encoding is one-to-one, so re-encoding the decoded fields gives the bytes
/// that were sent).
fn sample_check(s: &Sample, node: NodeId) -> u16 {
    let parts = SamplePart::split(s).map(|p| encode_can_sample_part(&p, node));
    can_sample_check(&parts)
}
