//! Property tests: every line round-trips, garbage never panics and never stops the decoder.

use proptest::prelude::*;
use softworm_slcan::{Bitrate, Frame, Line, LineDecoder, encode_to_vec};

fn frame() -> impl Strategy<Value = Frame> {
    (
        any::<bool>(),
        any::<bool>(),
        0u32..=0x1FFF_FFFF,
        0u8..=8,
        any::<[u8; 8]>(),
        proptest::option::of(any::<u16>()),
    )
        .prop_map(|(extended, remote, id, len, mut data, timestamp)| {
            let id = if extended { id } else { id & 0x7FF };
            if remote {
                data = [0; 8];
            } else {
                for b in &mut data[usize::from(len)..] {
                    *b = 0;
                }
            }
            Frame {
                id,
                extended,
                remote,
                len,
                data,
                timestamp,
            }
        })
}

fn line() -> impl Strategy<Value = Line> {
    let printable = proptest::array::uniform4(0x21u8..0x7F);
    prop_oneof![
        frame().prop_map(Line::Frame),
        (0u8..=8).prop_map(|c| Line::Bitrate(Bitrate::from_code(c).unwrap())),
        Just(Line::Open),
        Just(Line::ListenOnly),
        Just(Line::Close),
        Just(Line::Version),
        printable.clone().prop_map(Line::VersionReply),
        Just(Line::SerialNumber),
        printable.prop_map(Line::SerialNumberReply),
        Just(Line::Ok),
        any::<bool>().prop_map(|extended| Line::TxAck { extended }),
        Just(Line::Error),
    ]
}

proptest! {
    #[test]
    fn round_trip(lines in proptest::collection::vec(line(), 0..20), chunk in 1usize..40) {
        let bytes: Vec<u8> = lines.iter().flat_map(encode_to_vec).collect();
        let mut dec = LineDecoder::new();
        let mut out = Vec::new();
        for c in bytes.chunks(chunk) {
            out.extend(dec.feed(c));
        }
        let out: Vec<Line> = out.into_iter().map(|r| r.unwrap()).collect();
        prop_assert_eq!(out, lines);
        prop_assert_eq!(dec.stats().bad_lines, 0);
    }

    #[test]
    fn garbage_never_panics_and_resyncs(garbage in proptest::collection::vec(any::<u8>(), 0..300), f in frame()) {
        let mut dec = LineDecoder::new();
        let _ = dec.feed(&garbage);
        // After a line end, a good line decodes again.
        let _ = dec.feed(b"\r");
        let out = dec.feed(&encode_to_vec(&Line::Frame(f)));
        prop_assert_eq!(out, vec![Ok(Line::Frame(f))]);
    }

    #[test]
    fn proto_frames_round_trip(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let pf = softworm_firmware_proto::CanFrame::new(id, &data).unwrap();
        let f = Frame::from_proto(&pf);
        let mut dec = LineDecoder::new();
        let out = dec.feed(&encode_to_vec(&Line::Frame(f)));
        prop_assert_eq!(out.len(), 1);
        let Ok(Line::Frame(back)) = out[0] else { panic!() };
        prop_assert_eq!(back.to_proto(), Some(pf));
    }
}
