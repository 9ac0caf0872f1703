//! Round-trip properties of both encodings, for every message type over its whole range.

mod common;

use common::{message, sample};
use proptest::prelude::*;
use softworm_firmware_proto::*;

fn node() -> impl Strategy<Value = NodeId> {
    (0..=NodeId::MAX).prop_map(|n| NodeId::new(n).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn serial_round_trip(msg in message()) {
        let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
        let n = encode_serial(&msg, &mut buf).unwrap();
        let frame = &buf[..n];
        // Exactly one 0x00: the delimiter at the end.
        prop_assert_eq!(frame.iter().filter(|&&b| b == 0).count(), 1);
        prop_assert_eq!(frame[n - 1], 0);
        // Length: type + seq + payload + CRC, plus COBS overhead and delimiter.
        let payload = msg.msg_type().serial_payload_len().unwrap();
        prop_assert_eq!(n, SERIAL_HEADER_LEN + payload + 2 + 2);
        prop_assert_eq!(decode_serial_frame(frame), Ok(msg));
        prop_assert_eq!(decode_serial_frame(&frame[..n - 1]), Ok(msg));
        let mut decoder = SerialDecoder::new();
        let out: Vec<_> = decoder.feed(frame).collect();
        prop_assert_eq!(out, vec![Ok(msg)]);
        prop_assert_eq!(decoder.stats().messages, 1);
        prop_assert_eq!(decoder.stats().dropped(), 0);
    }

    #[test]
    fn serial_raw_round_trip(msg in message()) {
        let mut raw = [0u8; SERIAL_MAX_RAW];
        let n = encode_serial_raw(&msg, &mut raw).unwrap();
        prop_assert_eq!(crc16(&raw[..n - 2]).to_le_bytes(), [raw[n - 2], raw[n - 1]]);
        prop_assert_eq!(decode_serial_raw(&raw[..n]), Ok(msg));
    }

    /// CRC-16 catches every single-bit error in a frame (header, payload or CRC).
    #[test]
    fn crc_catches_single_bit_errors(msg in message(), bit in any::<prop::sample::Index>()) {
        let mut raw = [0u8; SERIAL_MAX_RAW];
        let n = encode_serial_raw(&msg, &mut raw).unwrap();
        let bit = bit.index(n * 8);
        raw[bit / 8] ^= 1 << (bit % 8);
        let is_crc_error = matches!(decode_serial_raw(&raw[..n]), Err(DecodeError::Crc { .. }));
        prop_assert!(is_crc_error);
    }

    /// Any raw frame that decodes re-encodes to the very same bytes (the encoding is
    /// canonical: there is one frame per message).
    #[test]
    fn decoded_raw_frames_re_encode_identically(raw in prop::collection::vec(any::<u8>(), 0..24)) {
        // Give most inputs a valid CRC so the deeper checks are reached.
        let mut raw = raw;
        if raw.len() >= 5 {
            let crc = crc16(&raw[..raw.len() - 2]).to_le_bytes();
            let n = raw.len();
            raw[n - 2..].copy_from_slice(&crc);
        }
        if let Ok(msg) = decode_serial_raw(&raw) {
            let mut out = [0u8; SERIAL_MAX_RAW];
            let n = encode_serial_raw(&msg, &mut out).unwrap();
            prop_assert_eq!(&out[..n], &raw[..]);
        }
    }

    #[test]
    fn can_round_trip(msg in message(), node in node()) {
        let frames = match encode_can(&msg, node) {
            Err(EncodeError::NotOnCan { msg_type }) => {
                prop_assert_eq!(msg_type, MsgType::SetPressures);
                return Ok(());
            }
            other => other.unwrap(),
        };
        let expected_frames = if matches!(msg, Message::Sample(_)) { 3 } else { 1 };
        prop_assert_eq!(frames.len(), expected_frames);
        let mut decoder = CanDecoder::new();
        let mut out = Vec::new();
        for f in &frames {
            prop_assert!(f.id <= CAN_MAX_ID);
            prop_assert!(f.len <= 8);
            prop_assert!(f.data[usize::from(f.len)..].iter().all(|&b| b == 0));
            prop_assert_eq!(f.node(), node);
            prop_assert_eq!(MsgType::from_code(f.kind()).and_then(MsgType::can_len), Some(f.len));
            // All frames of one message carry its seq in data bytes 0..2.
            prop_assert_eq!(u16::from_le_bytes([f.data[0], f.data[1]]), msg.seq());
            if let Some(m) = decoder.push(f).unwrap() {
                out.push(m);
            }
        }
        prop_assert_eq!(out, vec![(node, msg)]);
        if expected_frames == 1 {
            prop_assert_eq!(decode_can(&frames.as_slice()[0]), Ok((node, CanDecoded::Message(msg))));
        }
    }

    /// The checked CAN form (1.1) decodes to the same message under every policy that
    /// accepts it; single frames are one byte longer than plain, a sample's part C two.
    #[test]
    fn can_checked_round_trip(msg in message(), node in node()) {
        let frames = match encode_can_checked(&msg, node) {
            Err(EncodeError::NotOnCan { .. }) => {
                prop_assert!(matches!(msg, Message::SetPressures(_)));
                return Ok(());
            }
            Err(EncodeError::NoCheckedForm { msg_type }) => {
                let channel_too_big = matches!(msg, Message::Configure(c) if c.channel > 15);
                prop_assert!(
                    matches!(msg_type, MsgType::GetVersion | MsgType::Version) || channel_too_big
                );
                return Ok(());
            }
            other => other.unwrap(),
        };
        let plain = encode_can(&msg, node).unwrap();
        prop_assert_eq!(frames.len(), plain.len());
        for (i, (c, p)) in frames.as_slice().iter().zip(plain.as_slice()).enumerate() {
            prop_assert!(c.len <= 8);
            prop_assert_eq!(c.node(), node);
            let part_ab = matches!(msg, Message::Sample(_)) && i < 2;
            if part_ab {
                prop_assert_eq!(c, p);
            } else if matches!(msg, Message::Sample(_)) {
                // Part C: the CRC-16 of the sample.
                prop_assert_eq!(c.len, p.len + 2);
                prop_assert_eq!(&c.payload()[..usize::from(p.len)], p.payload());
            } else if !matches!(msg, Message::Configure(_)) {
                prop_assert_eq!(c.len, p.len + 1);
                prop_assert_eq!(&c.payload()[..usize::from(p.len)], p.payload());
            }
        }
        for policy in [CheckPolicy::Either, CheckPolicy::Required] {
            let mut decoder = CanDecoder::with_policy(policy);
            let mut out = Vec::new();
            for f in &frames {
                if let Some(m) = decoder.push(f).unwrap() {
                    out.push(m);
                }
            }
            prop_assert_eq!(out, vec![(node, msg)]);
        }
        // The 1.0 decoder never takes a checked frame for a message.
        let mut old = CanDecoder::new();
        let taken = frames.as_slice().iter().filter(|f| matches!(old.push(f), Ok(Some(_)))).count();
        prop_assert_eq!(taken, 0);
    }

    /// A checked frame with one flipped bit (identifier or data) is never accepted as a
    /// message under `Required`.
    #[test]
    fn can_check_catches_single_bit_errors(msg in message(), node in node(), bit in any::<prop::sample::Index>(), which in any::<prop::sample::Index>()) {
        let Ok(frames) = encode_can_checked(&msg, node) else { return Ok(()) };
        let mut frames = frames.as_slice().to_vec();
        let i = which.index(frames.len());
        let bits = 11 + usize::from(frames[i].len) * 8;
        let b = bit.index(bits);
        if b < 11 {
            frames[i].id ^= 1 << b;
        } else {
            frames[i].data[(b - 11) / 8] ^= 1 << ((b - 11) % 8);
        }
        let mut decoder = CanDecoder::with_policy(CheckPolicy::Required);
        let got: Vec<_> = frames.iter().filter_map(|f| decoder.push(f).ok().flatten()).collect();
        prop_assert!(got.is_empty(), "{:?}", got);
    }

    /// The three parts of a sample assemble in any order.
    #[test]
    fn can_sample_parts_in_any_order(s in sample(), order in Just([0usize, 1, 2]).prop_shuffle()) {
        let node = NodeId::new(9).unwrap();
        let frames = encode_can(&Message::Sample(s), node).unwrap();
        let mut asm = SampleAssembler::new();
        let mut out = None;
        for (k, &i) in order.iter().enumerate() {
            let (_, decoded) = decode_can(&frames.as_slice()[i]).unwrap();
            let CanDecoded::SamplePart(part) = decoded else { panic!("not a sample part") };
            let got = asm.push(part);
            prop_assert_eq!(got.is_some(), k == 2);
            out = out.or(got);
        }
        prop_assert_eq!(out, Some(s));
        prop_assert_eq!(asm.incomplete(), 0);
    }

    /// Any frame that decodes re-encodes to the same frame.
    #[test]
    fn decoded_can_frames_re_encode_identically(
        kind in 0u16..20,
        node in 0u16..16,
        len in 0u8..=8,
        data in any::<[u8; 8]>(),
    ) {
        let frame = CanFrame::new(kind << 4 | node, &data[..usize::from(len)]).unwrap();
        if let Ok((node, decoded)) = decode_can(&frame) {
            let again = match decoded {
                CanDecoded::Message(m) => {
                    let frames = encode_can(&m, node).unwrap();
                    prop_assert_eq!(frames.len(), 1);
                    frames.as_slice()[0]
                }
                CanDecoded::SamplePart(p) => encode_can_sample_part(&p, node),
            };
            prop_assert_eq!(again, frame);
        }
    }

    #[test]
    fn can_decode_never_panics(id in any::<u16>(), len in any::<u8>(), data in any::<[u8; 8]>()) {
        let _ = decode_can(&CanFrame { id, len, data });
        let mut d = CanDecoder::new();
        let _ = d.push(&CanFrame { id, len, data });
    }

    #[test]
    fn pressure_pa_round_trip(raw in any::<i16>()) {
        let p = Pressure::from_raw(raw);
        match p.to_pa() {
            None => prop_assert_eq!(raw, 0x7FFF),
            Some(pa) => {
                prop_assert_eq!(pa, i32::from(raw) * 10);
                prop_assert_eq!(Pressure::from_pa(pa), p);
                prop_assert_eq!(Pressure::from_pa_f64(f64::from(pa)), Some(p));
            }
        }
    }

    #[test]
    fn cobs_round_trip(data in prop::collection::vec(any::<u8>(), 0..700)) {
        let mut enc = vec![0u8; cobs_max_encoded_len(data.len())];
        let n = cobs_encode(&data, &mut enc).unwrap();
        prop_assert!(!enc[..n].contains(&0));
        let mut dec = vec![0u8; data.len()];
        let m = cobs_decode(&enc[..n], &mut dec).unwrap();
        prop_assert_eq!(&dec[..m], &data[..]);
        let mut in_place = enc[..n].to_vec();
        let m = cobs_decode_in_place(&mut in_place).unwrap();
        prop_assert_eq!(&in_place[..m], &data[..]);
    }

    #[test]
    fn crc_table_matches_bitwise(data in prop::collection::vec(any::<u8>(), 0..100), split in any::<prop::sample::Index>()) {
        prop_assert_eq!(crc16(&data), crc16_bitwise(&data));
        let at = split.index(data.len() + 1);
        prop_assert_eq!(crc16_update(crc16(&data[..at]), &data[at..]), crc16(&data));
    }
}
