//! Single-frame serial decoding on arbitrary bytes (with and without a valid CRC).
//!
//! Oracles: no panic; a frame that decodes re-encodes to exactly the same bytes (the encoding
//! is canonical); a raw frame that decodes re-encodes to the same raw bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use softworm_firmware_proto::{
    SERIAL_FRAME_CAPACITY, SERIAL_MAX_RAW, crc16, decode_serial_frame, decode_serial_raw,
    encode_serial, encode_serial_raw,
};

fuzz_target!(|data: &[u8]| {
    // As a COBS frame.
    if let Ok(msg) = decode_serial_frame(data) {
        let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
        let n = encode_serial(&msg, &mut buf).expect("a decoded message encodes");
        let input = match data.split_last() {
            Some((0, rest)) => rest,
            _ => data,
        };
        assert_eq!(&buf[..n - 1], input, "encoding is not canonical");
    }

    // As a raw frame, with its last two bytes replaced by the right CRC so that the type,
    // length and field checks are reached.
    let mut raw = data.to_vec();
    if raw.len() >= 5 {
        let n = raw.len();
        let crc = crc16(&raw[..n - 2]).to_le_bytes();
        raw[n - 2..].copy_from_slice(&crc);
    }
    match decode_serial_raw(&raw) {
        Ok(msg) => {
            let mut out = [0u8; SERIAL_MAX_RAW];
            let n = encode_serial_raw(&msg, &mut out).expect("a decoded message encodes");
            assert_eq!(&out[..n], &raw[..]);
        }
        Err(e) => {
            // Errors with a readable header name the frame's seq.
            if let Some(ack) = e.nack() {
                assert_eq!(Some(ack.seq), e.seq());
            }
        }
    }
});
