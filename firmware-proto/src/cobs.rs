//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999): removes every 0x00 from a
//! block so that 0x00 can delimit frames.
//!
//! The encoded block is a sequence of groups, each a code byte `c` (1..=255) followed by
//! `c - 1` non-zero data bytes. A group with `c < 255` stands for its data followed by one
//! 0x00, except that the last group of the block implies no 0x00. A group with `c == 255`
//! (254 data bytes) implies no 0x00. The encoder is canonical: it never emits an empty final
//! group after a full 255-group.

/// Why a block is not valid COBS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CobsError {
    /// The block contains a 0x00 byte (a code byte or a data byte).
    ZeroByte,
    /// A code byte promises more data bytes than the block has left.
    Truncated,
    /// The output buffer is too small.
    BufferTooSmall,
}

/// The largest encoded length of a block of `len` bytes: `len + 1 + len / 254`.
pub const fn cobs_max_encoded_len(len: usize) -> usize {
    len + 1 + len / 254
}

/// Encodes `data` into `out` (no delimiter is written); returns the encoded length.
pub fn cobs_encode(data: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    if out.len() < cobs_encoded_len(data) {
        return Err(CobsError::BufferTooSmall);
    }
    let mut code_at = 0; // where the current group's code byte goes
    let mut o = 1; // next output position
    let mut code: u8 = 1;
    for (i, &byte) in data.iter().enumerate() {
        if byte == 0 {
            out[code_at] = code;
            code_at = o;
            o += 1;
            code = 1;
        } else {
            out[o] = byte;
            o += 1;
            code += 1;
            if code == 0xFF {
                out[code_at] = code;
                code = 1;
                if i + 1 == data.len() {
                    // Canonical: a full group at the very end needs no empty group after it.
                    return Ok(o);
                }
                code_at = o;
                o += 1;
            }
        }
    }
    out[code_at] = code;
    Ok(o)
}

/// The exact encoded length of `data`.
fn cobs_encoded_len(data: &[u8]) -> usize {
    let mut len = 1;
    let mut run = 0;
    for (i, &byte) in data.iter().enumerate() {
        if byte == 0 {
            len += 1;
            run = 0;
        } else {
            len += 1;
            run += 1;
            if run == 254 {
                run = 0;
                if i + 1 != data.len() {
                    len += 1;
                }
            }
        }
    }
    len
}

/// Decodes the encoded block `buf` (without delimiter) in place; returns the decoded length
/// (the decoded bytes are `buf[..len]`). The output is never longer than the input.
pub fn cobs_decode_in_place(buf: &mut [u8]) -> Result<usize, CobsError> {
    let n = buf.len();
    let mut i = 0; // read position
    let mut o = 0; // write position, always <= i
    while i < n {
        let code = buf[i];
        if code == 0 {
            return Err(CobsError::ZeroByte);
        }
        i += 1;
        let run = usize::from(code) - 1;
        if run > n - i {
            return Err(CobsError::Truncated);
        }
        for k in 0..run {
            let byte = buf[i + k];
            if byte == 0 {
                return Err(CobsError::ZeroByte);
            }
            buf[o] = byte;
            o += 1;
        }
        i += run;
        if code != 0xFF && i < n {
            buf[o] = 0;
            o += 1;
        }
    }
    Ok(o)
}

/// Decodes the encoded block `input` (without delimiter) into `out`; returns the decoded length.
pub fn cobs_decode(input: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    let n = input.len();
    let mut i = 0;
    let mut o = 0;
    while i < n {
        let code = input[i];
        if code == 0 {
            return Err(CobsError::ZeroByte);
        }
        i += 1;
        let run = usize::from(code) - 1;
        if run > n - i {
            return Err(CobsError::Truncated);
        }
        for &byte in &input[i..i + run] {
            if byte == 0 {
                return Err(CobsError::ZeroByte);
            }
            *out.get_mut(o).ok_or(CobsError::BufferTooSmall)? = byte;
            o += 1;
        }
        i += run;
        if code != 0xFF && i < n {
            *out.get_mut(o).ok_or(CobsError::BufferTooSmall)? = 0;
            o += 1;
        }
    }
    Ok(o)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(data: &[u8]) -> ([u8; 600], usize) {
        let mut out = [0u8; 600];
        let n = cobs_encode(data, &mut out).unwrap();
        (out, n)
    }

    fn check(data: &[u8], expected: &[u8]) {
        let (out, n) = enc(data);
        assert_eq!(&out[..n], expected);
        let mut back = [0u8; 600];
        let m = cobs_decode(expected, &mut back).unwrap();
        assert_eq!(&back[..m], data);
    }

    /// The examples of the COBS article on Wikipedia.
    #[test]
    fn reference_vectors() {
        check(&[0x00], &[0x01, 0x01]);
        check(&[0x00, 0x00], &[0x01, 0x01, 0x01]);
        check(&[0x00, 0x11, 0x00], &[0x01, 0x02, 0x11, 0x01]);
        check(&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        check(&[0x11, 0x22, 0x33, 0x44], &[0x05, 0x11, 0x22, 0x33, 0x44]);
        check(&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]);
        check(&[], &[0x01]);

        let mut data = [0u8; 255];
        for (i, b) in data.iter_mut().enumerate() {
            *b = i as u8; // 00 01 .. FE
        }
        // 01 02 .. FE (254 bytes) -> FF 01 .. FE
        let mut expected = [0u8; 255];
        expected[0] = 0xFF;
        expected[1..].copy_from_slice(&data[1..]);
        check(&data[1..], &expected);
        // 00 01 .. FE (255 bytes) -> 01 FF 01 .. FE
        let mut expected = [0u8; 256];
        expected[0] = 0x01;
        expected[1] = 0xFF;
        expected[2..].copy_from_slice(&data[1..]);
        check(&data, &expected);
        // 01 .. FF (255 bytes) -> FF 01 .. FE 02 FF
        let mut data = [0u8; 255];
        for (i, b) in data.iter_mut().enumerate() {
            *b = i as u8 + 1;
        }
        let mut expected = [0u8; 257];
        expected[0] = 0xFF;
        expected[1..255].copy_from_slice(&data[..254]);
        expected[255] = 0x02;
        expected[256] = 0xFF;
        check(&data, &expected);
    }

    #[test]
    fn rejects_bad_blocks() {
        let mut out = [0u8; 16];
        assert_eq!(cobs_decode(&[0x00], &mut out), Err(CobsError::ZeroByte));
        assert_eq!(
            cobs_decode(&[0x03, 0x11], &mut out),
            Err(CobsError::Truncated)
        );
        assert_eq!(
            cobs_decode(&[0x03, 0x11, 0x00], &mut out),
            Err(CobsError::ZeroByte)
        );
        assert_eq!(cobs_decode(&[], &mut out), Ok(0));
        let mut small = [0u8; 1];
        assert_eq!(
            cobs_decode(&[0x05, 0x11, 0x22, 0x33, 0x44], &mut small),
            Err(CobsError::BufferTooSmall)
        );
        assert_eq!(
            cobs_encode(&[1, 2, 3], &mut small),
            Err(CobsError::BufferTooSmall)
        );
    }

    #[test]
    fn exact_length_matches() {
        for len in [0usize, 1, 253, 254, 255, 508, 509] {
            let data = [7u8; 600];
            let (_, n) = enc(&data[..len]);
            assert_eq!(n, cobs_encoded_len(&data[..len]), "len {len}");
            assert!(n <= cobs_max_encoded_len(len));
        }
    }
}
