//! The streaming serial decoder on arbitrary bytes fed in arbitrary chunks.
//!
//! Oracles: no panic; the same outcomes whether fed whole, in the fuzzer's chunks, or byte by
//! byte; the counters match the outcomes; every decoded message re-encodes to a frame that
//! decodes to itself.
#![no_main]

use libfuzzer_sys::fuzz_target;
use softworm_firmware_proto::{
    SERIAL_FRAME_CAPACITY, SERIAL_MAX_ENCODED, SerialDecoder, decode_serial_frame, encode_serial,
};

fuzz_target!(|data: &[u8]| {
    // The first byte picks chunk sizes for the chunked feed.
    let Some((&step, bytes)) = data.split_first() else {
        return;
    };
    let step = usize::from(step % 17) + 1;

    let mut whole = SerialDecoder::new();
    let expected: Vec<_> = whole.feed(bytes).collect();

    let mut chunked = SerialDecoder::new();
    let mut got = Vec::new();
    for chunk in bytes.chunks(step) {
        got.extend(chunked.feed(chunk));
    }
    assert_eq!(got, expected);
    assert_eq!(chunked.stats(), whole.stats());

    let mut bytewise = SerialDecoder::new();
    let got: Vec<_> = bytes.iter().filter_map(|&b| bytewise.push(b)).collect();
    assert_eq!(got, expected);
    assert_eq!(bytewise.stats(), whole.stats());
    assert!(bytewise.pending() <= SERIAL_MAX_ENCODED);

    let ok = expected.iter().filter(|r| r.is_ok()).count() as u32;
    assert_eq!(whole.stats().messages, ok);
    assert_eq!(whole.stats().dropped(), expected.len() as u32 - ok);

    for msg in expected.iter().flatten() {
        let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
        let n = encode_serial(msg, &mut buf).expect("a decoded message encodes");
        assert_eq!(decode_serial_frame(&buf[..n]), Ok(*msg));
    }
});
