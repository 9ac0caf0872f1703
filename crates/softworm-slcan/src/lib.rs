#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

use softworm_firmware_proto::CanFrame;
use std::fmt;

/// The longest line the decoder accepts, without its `\r`: `T` + 8 id digits + length + 16
/// data digits + 4 timestamp digits = 30, rounded up.
pub const MAX_LINE_LEN: usize = 32;

/// The highest 11-bit identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// The highest 29-bit identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// The adapter's "OK" reply: an empty line.
pub const OK_REPLY: u8 = b'\r';
/// The adapter's "error" reply: BEL, not followed by `\r`.
pub const ERROR_REPLY: u8 = 0x07;

/// A classic CAN frame as SLCAN carries it: standard or extended id, data or remote.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Frame {
    /// Identifier: 0..=0x7FF for standard frames, 0..=0x1FFF_FFFF for extended ones.
    pub id: u32,
    /// 29-bit identifier (`T` / `R`).
    pub extended: bool,
    /// Remote transmission request (`r` / `R`): no data bytes, `len` is the requested length.
    pub remote: bool,
    /// Data length code, 0..=8.
    pub len: u8,
    /// Data bytes; those past `len` (and all of them for a remote frame) are zero.
    pub data: [u8; 8],
    /// Adapter timestamp (ms), if the line carried one.
    pub timestamp: Option<u16>,
}

impl Frame {
    /// A standard (11-bit) data frame; `None` if `id` > 0x7FF or `data` is longer than 8.
    pub fn standard(id: u32, data: &[u8]) -> Option<Frame> {
        Self::data_frame(id, false, data)
    }

    /// An extended (29-bit) data frame; `None` if `id` > 0x1FFF_FFFF or `data` is longer
    /// than 8.
    pub fn extended(id: u32, data: &[u8]) -> Option<Frame> {
        Self::data_frame(id, true, data)
    }

    fn data_frame(id: u32, extended: bool, data: &[u8]) -> Option<Frame> {
        let max = if extended {
            MAX_EXTENDED_ID
        } else {
            MAX_STANDARD_ID
        };
        if id > max || data.len() > 8 {
            return None;
        }
        let mut f = Frame {
            id,
            extended,
            len: data.len() as u8,
            ..Frame::default()
        };
        f.data[..data.len()].copy_from_slice(data);
        Some(f)
    }

    /// The data bytes (empty for a remote frame).
    pub fn payload(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.len.min(8))]
        }
    }

    /// The softworm protocol frame, if this is a standard data frame (the protocol uses no
    /// other kind; boards ignore the rest).
    pub fn to_proto(&self) -> Option<CanFrame> {
        if self.extended || self.remote || self.id > MAX_STANDARD_ID {
            return None;
        }
        CanFrame::new(self.id as u16, self.payload())
    }

    /// The SLCAN frame of a protocol frame (standard, data, no timestamp). A `len` above 8
    /// is clamped to 8.
    pub fn from_proto(frame: &CanFrame) -> Frame {
        let len = frame.len.min(8);
        let mut data = [0; 8];
        data[..usize::from(len)].copy_from_slice(&frame.data[..usize::from(len)]);
        Frame {
            id: u32::from(frame.id) & MAX_STANDARD_ID,
            extended: false,
            remote: false,
            len,
            data,
            timestamp: None,
        }
    }
}

/// A CAN bit rate selected by `S0`..`S8`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Bitrate {
    /// `S0`: 10 kbit/s.
    K10,
    /// `S1`: 20 kbit/s.
    K20,
    /// `S2`: 50 kbit/s.
    K50,
    /// `S3`: 100 kbit/s.
    K100,
    /// `S4`: 125 kbit/s.
    K125,
    /// `S5`: 250 kbit/s.
    K250,
    /// `S6`: 500 kbit/s (the softworm protocol's recommendation).
    K500,
    /// `S7`: 800 kbit/s.
    K800,
    /// `S8`: 1 Mbit/s.
    M1,
}

impl Bitrate {
    const ALL: [Bitrate; 9] = [
        Bitrate::K10,
        Bitrate::K20,
        Bitrate::K50,
        Bitrate::K100,
        Bitrate::K125,
        Bitrate::K250,
        Bitrate::K500,
        Bitrate::K800,
        Bitrate::M1,
    ];

    /// The digit after `S` (0..=8).
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The bit rate of `S<code>`, for code 0..=8.
    pub fn from_code(code: u8) -> Option<Bitrate> {
        Self::ALL.get(usize::from(code)).copied()
    }

    /// Bits per second.
    pub const fn bits_per_s(self) -> u32 {
        match self {
            Bitrate::K10 => 10_000,
            Bitrate::K20 => 20_000,
            Bitrate::K50 => 50_000,
            Bitrate::K100 => 100_000,
            Bitrate::K125 => 125_000,
            Bitrate::K250 => 250_000,
            Bitrate::K500 => 500_000,
            Bitrate::K800 => 800_000,
            Bitrate::M1 => 1_000_000,
        }
    }
}

/// One SLCAN line (or the lone BEL error reply).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Line {
    /// A frame to send (host -> adapter) or a frame received from the bus (adapter -> host).
    Frame(Frame),
    /// `Sn`: set the bit rate (only while closed).
    Bitrate(Bitrate),
    /// `O`: open the channel.
    Open,
    /// `L`: open the channel listen-only.
    ListenOnly,
    /// `C`: close the channel.
    Close,
    /// `V`: ask the version.
    Version,
    /// `Vhhss`: the adapter's version answer (4 characters: hardware 2, software 2).
    VersionReply([u8; 4]),
    /// `N`: ask the serial number.
    SerialNumber,
    /// `Nxxxx`: the adapter's serial number answer (4 characters).
    SerialNumberReply([u8; 4]),
    /// An empty line: the adapter's OK.
    Ok,
    /// `z` / `Z`: the adapter queued a standard / extended frame for sending.
    TxAck {
        /// `Z` (after a `T`) rather than `z`.
        extended: bool,
    },
    /// BEL (0x07): the adapter's error reply.
    Error,
}

/// Why a line was not understood.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LineError {
    /// Longer than [`MAX_LINE_LEN`] before its `\r`; discarded up to the `\r`.
    TooLong,
    /// The first character is not a command this crate knows (it is carried for a reply).
    UnknownCommand(u8),
    /// A known command with a malformed rest (bad hex, wrong length, id out of range, a
    /// length digit above 8, a non-printable character...).
    Malformed(u8),
}

impl fmt::Display for LineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LineError::TooLong => write!(f, "SLCAN line longer than {MAX_LINE_LEN} characters"),
            LineError::UnknownCommand(c) => write!(f, "unknown SLCAN command {:?}", c as char),
            LineError::Malformed(c) => write!(f, "malformed SLCAN {:?} line", c as char),
        }
    }
}

impl std::error::Error for LineError {}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn push_hex(out: &mut Vec<u8>, value: u32, digits: u32) {
    for k in (0..digits).rev() {
        out.push(HEX[((value >> (4 * k)) & 0xF) as usize]);
    }
}

/// Appends the bytes of `line` (with its `\r`; BEL alone for [`Line::Error`]) to `out`.
///
/// Out-of-range fields are masked to what the line can carry (id to 11 / 29 bits, `len` to
/// 8); use [`Frame::standard`] / [`Frame::extended`] to build valid frames.
pub fn encode(line: &Line, out: &mut Vec<u8>) {
    match line {
        Line::Frame(f) => {
            let len = f.len.min(8);
            let tag = match (f.extended, f.remote) {
                (false, false) => b't',
                (true, false) => b'T',
                (false, true) => b'r',
                (true, true) => b'R',
            };
            out.push(tag);
            if f.extended {
                push_hex(out, f.id & MAX_EXTENDED_ID, 8);
            } else {
                push_hex(out, f.id & MAX_STANDARD_ID, 3);
            }
            out.push(b'0' + len);
            if !f.remote {
                for &b in &f.data[..usize::from(len)] {
                    push_hex(out, u32::from(b), 2);
                }
            }
            if let Some(ts) = f.timestamp {
                push_hex(out, u32::from(ts), 4);
            }
        }
        Line::Bitrate(b) => {
            out.push(b'S');
            out.push(b'0' + b.code());
        }
        Line::Open => out.push(b'O'),
        Line::ListenOnly => out.push(b'L'),
        Line::Close => out.push(b'C'),
        Line::Version => out.push(b'V'),
        Line::VersionReply(v) => {
            out.push(b'V');
            out.extend_from_slice(v);
        }
        Line::SerialNumber => out.push(b'N'),
        Line::SerialNumberReply(v) => {
            out.push(b'N');
            out.extend_from_slice(v);
        }
        Line::Ok => {}
        Line::TxAck { extended } => out.push(if *extended { b'Z' } else { b'z' }),
        Line::Error => {
            out.push(ERROR_REPLY);
            return;
        }
    }
    out.push(b'\r');
}

/// The bytes of `line` as a new vector (see [`encode`]).
pub fn encode_to_vec(line: &Line) -> Vec<u8> {
    let mut v = Vec::with_capacity(MAX_LINE_LEN + 1);
    encode(line, &mut v);
    v
}

fn hex_value(c: u8) -> Option<u32> {
    match c {
        b'0'..=b'9' => Some(u32::from(c - b'0')),
        b'a'..=b'f' => Some(u32::from(c - b'a' + 10)),
        b'A'..=b'F' => Some(u32::from(c - b'A' + 10)),
        _ => None,
    }
}

fn parse_hex(digits: &[u8]) -> Option<u32> {
    digits
        .iter()
        .try_fold(0u32, |acc, &c| Some((acc << 4) | hex_value(c)?))
}

/// Parses one line without its `\r` (a lone BEL parses as [`Line::Error`]).
pub fn parse_line(line: &[u8]) -> Result<Line, LineError> {
    let Some((&cmd, rest)) = line.split_first() else {
        return Ok(Line::Ok);
    };
    if line.len() > MAX_LINE_LEN {
        return Err(LineError::TooLong);
    }
    let bad = Err(LineError::Malformed(cmd));
    let printable4 = |r: &[u8]| -> Option<[u8; 4]> {
        let a: [u8; 4] = r.try_into().ok()?;
        a.iter().all(|c| c.is_ascii_graphic()).then_some(a)
    };
    match cmd {
        b't' | b'T' | b'r' | b'R' => parse_frame(cmd, rest)
            .map(Line::Frame)
            .ok_or(LineError::Malformed(cmd)),
        b'S' => match rest {
            [d] => Bitrate::from_code(d.wrapping_sub(b'0'))
                .map(Line::Bitrate)
                .ok_or(LineError::Malformed(cmd)),
            _ => bad,
        },
        b'O' | b'L' | b'C' if !rest.is_empty() => bad,
        b'O' => Ok(Line::Open),
        b'L' => Ok(Line::ListenOnly),
        b'C' => Ok(Line::Close),
        b'V' if rest.is_empty() => Ok(Line::Version),
        b'V' => printable4(rest)
            .map(Line::VersionReply)
            .ok_or(LineError::Malformed(cmd)),
        b'N' if rest.is_empty() => Ok(Line::SerialNumber),
        b'N' => printable4(rest)
            .map(Line::SerialNumberReply)
            .ok_or(LineError::Malformed(cmd)),
        b'z' | b'Z' if rest.is_empty() => Ok(Line::TxAck {
            extended: cmd == b'Z',
        }),
        b'z' | b'Z' => bad,
        ERROR_REPLY if rest.is_empty() => Ok(Line::Error),
        _ => Err(LineError::UnknownCommand(cmd)),
    }
}

fn parse_frame(cmd: u8, rest: &[u8]) -> Option<Frame> {
    let extended = cmd.is_ascii_uppercase();
    let remote = cmd == b'r' || cmd == b'R';
    let (id_digits, max_id) = if extended {
        (8, MAX_EXTENDED_ID)
    } else {
        (3, MAX_STANDARD_ID)
    };
    if rest.len() < id_digits + 1 {
        return None;
    }
    let (id, rest) = rest.split_at(id_digits);
    let id = parse_hex(id)?;
    if id > max_id {
        return None;
    }
    let (&len_digit, rest) = rest.split_first()?;
    let len = match len_digit {
        b'0'..=b'8' => len_digit - b'0',
        _ => return None,
    };
    let data_digits = if remote { 0 } else { 2 * usize::from(len) };
    let timestamp = match rest.len().checked_sub(data_digits)? {
        0 => None,
        4 => Some(parse_hex(&rest[data_digits..])? as u16),
        _ => return None,
    };
    let mut data = [0u8; 8];
    for (k, pair) in rest[..data_digits].chunks_exact(2).enumerate() {
        data[k] = parse_hex(pair)? as u8;
    }
    Some(Frame {
        id,
        extended,
        remote,
        len,
        data,
        timestamp,
    })
}

/// What a [`LineDecoder`] has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct DecoderStats {
    /// Lines decoded (OK and BEL replies included).
    pub lines: u32,
    /// Lines not understood (all reasons, too long included).
    pub bad_lines: u32,
    /// Of those, lines longer than [`MAX_LINE_LEN`].
    pub too_long: u32,
}

/// A streaming SLCAN line decoder with a fixed buffer of [`MAX_LINE_LEN`] bytes.
///
/// Each `\r` ends a line; a BEL (0x07) is a line of its own (a partial line before it is
/// dropped as bad). A `\n` right after a line end is ignored (so `\r\n` works). A line that
/// grows past the buffer is discarded up to the next `\r`. Never panics, whatever the input.
#[derive(Clone, Debug, Default)]
pub struct LineDecoder {
    buf: [u8; MAX_LINE_LEN],
    len: usize,
    overflow: bool,
    stats: DecoderStats,
}

impl LineDecoder {
    /// An empty decoder.
    pub const fn new() -> LineDecoder {
        LineDecoder {
            buf: [0; MAX_LINE_LEN],
            len: 0,
            overflow: false,
            stats: DecoderStats {
                lines: 0,
                bad_lines: 0,
                too_long: 0,
            },
        }
    }

    /// Takes one byte; returns the outcome of the line it ended, if it ended one.
    pub fn push(&mut self, byte: u8) -> Option<Result<Line, LineError>> {
        match byte {
            b'\r' => Some(self.end_line()),
            ERROR_REPLY => {
                if self.len > 0 || self.overflow {
                    self.count_bad(self.overflow);
                    self.reset();
                }
                self.stats.lines = self.stats.lines.saturating_add(1);
                Some(Ok(Line::Error))
            }
            b'\n' if self.len == 0 && !self.overflow => None,
            _ => {
                if self.len < MAX_LINE_LEN {
                    self.buf[self.len] = byte;
                    self.len += 1;
                } else {
                    self.overflow = true;
                }
                None
            }
        }
    }

    /// Takes a chunk of bytes; returns the outcome of every line they end, in order.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Result<Line, LineError>> {
        bytes.iter().filter_map(|&b| self.push(b)).collect()
    }

    /// Counts since creation.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes of an unfinished line held in the buffer.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Discards any unfinished line (keeps the counts).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    fn count_bad(&mut self, too_long: bool) {
        self.stats.bad_lines = self.stats.bad_lines.saturating_add(1);
        if too_long {
            self.stats.too_long = self.stats.too_long.saturating_add(1);
        }
    }

    fn end_line(&mut self) -> Result<Line, LineError> {
        let result = if self.overflow {
            Err(LineError::TooLong)
        } else {
            parse_line(&self.buf[..self.len])
        };
        self.reset();
        match result {
            Ok(_) => self.stats.lines = self.stats.lines.saturating_add(1),
            Err(e) => self.count_bad(e == LineError::TooLong),
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dec_all(bytes: &[u8]) -> (Vec<Result<Line, LineError>>, DecoderStats) {
        let mut d = LineDecoder::new();
        let out = d.feed(bytes);
        (out, *d.stats())
    }

    #[test]
    fn golden_frames() {
        // The protocol's golden CAN vectors (firmware-proto/README.md section 10.4, node 3).
        let cases: &[(&[u8], u32, &[u8])] = &[
            (b"t0535020001C409\r", 0x053, &[0x02, 0x00, 0x01, 0xC4, 0x09]),
            (b"t01330201FF\r", 0x013, &[0x02, 0x01, 0xFF]),
            (b"t023410004200\r", 0x023, &[0x10, 0x00, 0x42, 0x00]),
            (
                b"t0B3801000000983A6400\r",
                0x0B3,
                &[0x01, 0x00, 0x00, 0x00, 0x98, 0x3A, 0x64, 0x00],
            ),
            (b"t0C320600\r", 0x0C3, &[0x06, 0x00]),
            (b"t7FF0\r", 0x7FF, &[]),
        ];
        for (line, id, data) in cases {
            let f = Frame::standard(*id, data).unwrap();
            assert_eq!(encode_to_vec(&Line::Frame(f)), *line);
            let (out, st) = dec_all(line);
            assert_eq!(out, [Ok(Line::Frame(f))]);
            assert_eq!(st.lines, 1);
            assert_eq!(f.to_proto(), CanFrame::new(*id as u16, data));
        }
    }

    #[test]
    fn extended_remote_and_timestamps() {
        let (out, _) = dec_all(b"T1ABCDEF882112233445566778\r");
        let Ok(Line::Frame(f)) = out[0] else {
            panic!("{out:?}")
        };
        assert!(f.extended && !f.remote);
        assert_eq!(f.id, 0x1ABCDEF8);
        assert_eq!(
            f.payload(),
            [0x21, 0x12, 0x23, 0x34, 0x45, 0x56, 0x67, 0x78]
        );
        assert_eq!(f.to_proto(), None);
        let (out, _) = dec_all(b"r1234\rR000000015\r");
        let Ok(Line::Frame(r)) = out[0] else { panic!() };
        assert!(r.remote && !r.extended && r.id == 0x123 && r.len == 4 && r.payload().is_empty());
        let Ok(Line::Frame(rr)) = out[1] else {
            panic!()
        };
        assert!(rr.remote && rr.extended && rr.id == 1 && rr.len == 5);
        assert_eq!(encode_to_vec(&Line::Frame(rr)), b"R000000015\r");
        let (out, _) = dec_all(b"t12311AEA5F\r");
        let Ok(Line::Frame(t)) = out[0] else { panic!() };
        assert_eq!(t.timestamp, Some(0xEA5F));
        assert_eq!(t.payload(), [0x1A]);
        assert_eq!(encode_to_vec(&Line::Frame(t)), b"t12311AEA5F\r");
        // lower-case hex accepted
        let (out, _) = dec_all(b"t0ab1ff\r");
        assert_eq!(
            out,
            [Ok(Line::Frame(Frame::standard(0xAB, &[0xFF]).unwrap()))]
        );
    }

    #[test]
    fn commands_and_replies() {
        let (out, st) = dec_all(b"S8\rS6\rO\rL\rC\rV\rN\r\rz\rZ\rV1013\rNA1B2\r\x07");
        assert_eq!(
            out,
            [
                Ok(Line::Bitrate(Bitrate::M1)),
                Ok(Line::Bitrate(Bitrate::K500)),
                Ok(Line::Open),
                Ok(Line::ListenOnly),
                Ok(Line::Close),
                Ok(Line::Version),
                Ok(Line::SerialNumber),
                Ok(Line::Ok),
                Ok(Line::TxAck { extended: false }),
                Ok(Line::TxAck { extended: true }),
                Ok(Line::VersionReply(*b"1013")),
                Ok(Line::SerialNumberReply(*b"A1B2")),
                Ok(Line::Error),
            ]
        );
        assert_eq!(st.lines, 13);
        assert_eq!(st.bad_lines, 0);
        for l in out.iter().flatten() {
            let bytes = encode_to_vec(l);
            assert_eq!(dec_all(&bytes).0, [Ok(*l)], "{bytes:?}");
        }
        assert_eq!(encode_to_vec(&Line::Bitrate(Bitrate::M1)), b"S8\r");
        assert_eq!(encode_to_vec(&Line::Ok), b"\r");
        assert_eq!(encode_to_vec(&Line::Error), b"\x07");
        assert_eq!(Bitrate::M1.bits_per_s(), 1_000_000);
        assert_eq!(Bitrate::from_code(9), None);
    }

    #[test]
    fn bad_lines_are_counted_and_resync() {
        let input: &[u8] = b"t12\rt0539\rS9\rX\rt8001AA\rt0531AAB\rO1\rtGGG0\r\
                             t0531AA\rxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx\rt0530\r";
        let (out, st) = dec_all(input);
        let good: Vec<_> = out.iter().filter_map(|r| r.ok()).collect();
        assert_eq!(
            good,
            [
                Line::Frame(Frame::standard(0x053, &[0xAA]).unwrap()),
                Line::Frame(Frame::standard(0x053, &[]).unwrap()),
            ]
        );
        assert_eq!(st.bad_lines, 9);
        assert_eq!(st.too_long, 1);
        assert!(out.contains(&Err(LineError::UnknownCommand(b'X'))));
        assert!(out.contains(&Err(LineError::TooLong)));
    }

    #[test]
    fn bel_inside_a_line_drops_the_partial_line() {
        let (out, st) = dec_all(b"t05\x07t0530\r\n\r\nO\r");
        assert_eq!(
            out,
            [
                Ok(Line::Error),
                Ok(Line::Frame(Frame::standard(0x053, &[]).unwrap())),
                Ok(Line::Ok),
                Ok(Line::Open),
            ]
        );
        assert_eq!(st.bad_lines, 1);
    }

    #[test]
    fn proto_conversion() {
        let pf = CanFrame::new(0x043, &[2, 0, 5, 0]).unwrap();
        let f = Frame::from_proto(&pf);
        assert_eq!(f.to_proto(), Some(pf));
        assert_eq!(encode_to_vec(&Line::Frame(f)), b"t043402000500\r");
        assert_eq!(Frame::standard(0x800, &[]), None);
        assert_eq!(Frame::extended(0x2000_0000, &[]), None);
        assert_eq!(Frame::standard(1, &[0; 9]), None);
    }
}
