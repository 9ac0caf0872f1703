//! CAN frame decoding, and the sample-assembling CAN decoder, on arbitrary frames.
//!
//! Oracles: no panic; a frame that decodes (plain, or checked: protocol 1.1) re-encodes to
//! the same frame; the decoder's
//! counters match what it returned; every sample it assembles re-encodes to three frames that
//! decode to it.
#![no_main]

use libfuzzer_sys::fuzz_target;
use softworm_firmware_proto::{
    CanDecoded, CanDecoder, CanForm, CanFrame, CheckPolicy, Message, decode_can, decode_can_any,
    encode_can, encode_can_checked, encode_can_sample_part,
};

fuzz_target!(|data: &[u8]| {
    let mut decoder = CanDecoder::new();
    let mut checked = CanDecoder::with_policy(CheckPolicy::Required);
    let mut ok = 0u32;
    let mut err = 0u32;
    // 11 bytes per frame: id (2, LE), len (1), data (8).
    for chunk in data.chunks_exact(11) {
        let frame = CanFrame {
            id: u16::from_le_bytes([chunk[0], chunk[1]]),
            len: chunk[2],
            data: chunk[3..11].try_into().unwrap(),
        };
        if let Ok((node, decoded)) = decode_can(&frame) {
            let mut canonical = frame;
            canonical.data[usize::from(frame.len)..].fill(0);
            let again = match decoded {
                CanDecoded::Message(m) => {
                    let frames = encode_can(&m, node).expect("a decoded message encodes");
                    assert_eq!(frames.len(), 1);
                    frames.as_slice()[0]
                }
                CanDecoded::SamplePart(p) => encode_can_sample_part(&p, node),
            };
            assert_eq!(again, canonical);
        }
        // Protocol 1.1: a frame accepted in the checked form re-encodes to itself.
        if let Ok((node, CanDecoded::Message(m), CanForm::Checked)) = decode_can_any(&frame) {
            let mut canonical = frame;
            canonical.data[usize::from(frame.len)..].fill(0);
            let again = encode_can_checked(&m, node).expect("a checked message encodes");
            assert_eq!(again.as_slice()[0], canonical);
        }
        let _ = checked.push(&frame);
        match decoder.push(&frame) {
            Ok(Some((node, msg))) => {
                ok += 1;
                if let Message::Sample(_) = msg {
                    let frames = encode_can(&msg, node).expect("a sample encodes");
                    let mut check = CanDecoder::new();
                    let mut out = None;
                    for f in &frames {
                        out = out.or(check.push(f).expect("own frames decode"));
                    }
                    assert_eq!(out, Some((node, msg)));
                }
            }
            Ok(None) => {}
            Err(_) => err += 1,
        }
    }
    assert_eq!(decoder.stats().messages, ok);
    assert_eq!(decoder.stats().dropped, err);
});
