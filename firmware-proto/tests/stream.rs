//! The streaming serial decoder: noise, corruption, resynchronisation, arbitrary chunking.

mod common;

use common::{message, serial, stream};
use proptest::prelude::*;
use softworm_firmware_proto::*;

type Outcome = Result<Message, DecodeError>;

fn feed_all(decoder: &mut SerialDecoder, bytes: &[u8]) -> Vec<Outcome> {
    decoder.feed(bytes).collect()
}

fn messages(out: &[Outcome]) -> Vec<Message> {
    out.iter()
        .filter_map(|r| r.as_ref().ok().copied())
        .collect()
}

/// The stats agree with what came out of the decoder.
fn check_stats(decoder: &SerialDecoder, out: &[Outcome]) {
    let ok = out.iter().filter(|r| r.is_ok()).count() as u32;
    let err = out.len() as u32 - ok;
    assert_eq!(decoder.stats().messages, ok);
    assert_eq!(decoder.stats().dropped(), err);
}

fn heartbeat(seq: u16) -> Message {
    Message::Heartbeat(Heartbeat { seq, counter: seq })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn random_noise_never_panics(noise in prop::collection::vec(any::<u8>(), 0..2000)) {
        let mut d = SerialDecoder::new();
        let out = feed_all(&mut d, &noise);
        check_stats(&d, &out);
        prop_assert!(d.pending() <= SERIAL_MAX_ENCODED);
        // After the noise and one delimiter, a valid frame still decodes.
        let msg = heartbeat(7);
        let mut tail = vec![0u8];
        tail.extend(serial(&msg));
        let out = feed_all(&mut d, &tail);
        prop_assert_eq!(out.last(), Some(&Ok(msg)));
    }

    /// Noise made of valid-looking pieces (mostly non-zero, frequent delimiters).
    #[test]
    fn structured_noise_never_panics(
        noise in prop::collection::vec(prop_oneof![Just(0u8), 1u8..=20, any::<u8>()], 0..2000)
    ) {
        let mut d = SerialDecoder::new();
        let out = feed_all(&mut d, &noise);
        check_stats(&d, &out);
    }

    /// Corrupting the inside of one frame (flips, truncation, insertion; the delimiters
    /// around it intact) loses that frame only: it is counted, and every other frame, the next
    /// one included, still decodes.
    #[test]
    fn corrupting_one_frame_loses_only_that_frame(
        msgs in prop::collection::vec(message(), 2..12),
        victim in any::<prop::sample::Index>(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3, any::<u8>()), 1..5),
    ) {
        let v = victim.index(msgs.len());
        let frames: Vec<Vec<u8>> = msgs.iter().map(serial).collect();
        let mut bad = frames[v][..frames[v].len() - 1].to_vec(); // without its delimiter
        for (at, op, byte) in edits {
            match op {
                0 if !bad.is_empty() => {
                    let i = at.index(bad.len());
                    bad[i] ^= byte.max(1); // always changes the byte
                }
                1 if !bad.is_empty() => {
                    bad.remove(at.index(bad.len()));
                }
                _ => bad.insert(at.index(bad.len() + 1), byte),
            }
        }
        prop_assume!(bad != frames[v][..frames[v].len() - 1]);
        let mut bytes = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            if i == v {
                bytes.extend(&bad);
                bytes.push(0);
            } else {
                bytes.extend(f);
            }
        }
        let mut d = SerialDecoder::new();
        let out = feed_all(&mut d, &bytes);
        check_stats(&d, &out);
        // Frames before the victim come out first, frames after it come out last.
        let before: Vec<Outcome> = msgs[..v].iter().map(|m| Ok(*m)).collect();
        let after: Vec<Outcome> = msgs[v + 1..].iter().map(|m| Ok(*m)).collect();
        prop_assert!(out.len() >= before.len() + after.len());
        prop_assert_eq!(&out[..v], &before[..]);
        prop_assert_eq!(&out[out.len() - after.len()..], &after[..]);
        // What the victim became: nothing (it became empty), errors, or — with the odds of a
        // CRC-16 collision — some other message; never the original message, unless the edits
        // left the original frame whole between delimiters they added (a 0x00 inserted at
        // its start or end is a spare delimiter, not a corruption).
        let middle = &out[v..out.len() - after.len()];
        let body = &frames[v][..frames[v].len() - 1];
        let survives_whole = bad.split(|&b| b == 0).any(|piece| piece == body);
        prop_assert!(survives_whole || !middle.contains(&Ok(msgs[v])));
        let emptied = bad.iter().all(|&b| b == 0);
        prop_assert!(emptied || !middle.is_empty());
        if middle.iter().all(|r| r.is_err()) {
            prop_assert!(d.stats().dropped() >= 1 || emptied);
        }
    }

    /// Random corruption anywhere (delimiters included) never panics, and every frame that
    /// starts after the first intact delimiter following the last corrupted byte decodes.
    #[test]
    fn decoder_resynchronises_after_arbitrary_corruption(
        msgs in prop::collection::vec(message(), 1..15),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let (mut bytes, starts) = stream(&msgs);
        let mut last = 0;
        for (at, byte) in edits {
            let i = at.index(bytes.len());
            bytes[i] = byte;
            last = last.max(i);
        }
        let original = stream(&msgs).0;
        let mut d = SerialDecoder::new();
        let out = feed_all(&mut d, &bytes);
        check_stats(&d, &out);
        // The first original delimiter strictly after the last edit.
        let resync = (last + 1..original.len()).find(|&i| original[i] == 0 && bytes[i] == 0);
        if let Some(r) = resync {
            let intact: Vec<Message> = starts
                .iter()
                .zip(&msgs)
                .filter(|(s, _)| **s > r)
                .map(|(_, m)| *m)
                .collect();
            let got = messages(&out);
            prop_assert!(got.len() >= intact.len());
            prop_assert_eq!(&got[got.len() - intact.len()..], &intact[..]);
        }
    }

    /// The same bytes split at arbitrary points give the same outcomes as one feed and as
    /// byte-by-byte pushes.
    #[test]
    fn arbitrary_split_points_give_the_same_messages(
        msgs in prop::collection::vec(message(), 0..12),
        noise in prop::collection::vec(any::<u8>(), 0..40),
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..20),
    ) {
        let (mut bytes, _) = stream(&msgs);
        bytes.splice(0..0, noise);
        let mut whole = SerialDecoder::new();
        let expected = feed_all(&mut whole, &bytes);

        let mut cuts: Vec<usize> = cuts.iter().map(|c| c.index(bytes.len() + 1)).collect();
        cuts.push(0);
        cuts.push(bytes.len());
        cuts.sort_unstable();
        let mut chunked = SerialDecoder::new();
        let mut got = Vec::new();
        for w in cuts.windows(2) {
            got.extend(chunked.feed(&bytes[w[0]..w[1]]));
        }
        prop_assert_eq!(&got, &expected);
        prop_assert_eq!(chunked.stats(), whole.stats());

        let mut bytewise = SerialDecoder::new();
        let got: Vec<Outcome> = bytes.iter().filter_map(|&b| bytewise.push(b)).collect();
        prop_assert_eq!(&got, &expected);
        prop_assert_eq!(bytewise.stats(), whole.stats());
        prop_assert_eq!(bytewise.pending(), whole.pending());
    }

    /// A clean stream decodes to exactly its messages, after any noise and a delimiter.
    #[test]
    fn clean_stream_after_noise(
        msgs in prop::collection::vec(message(), 0..20),
        noise in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        let (bytes, _) = stream(&msgs);
        let mut d = SerialDecoder::new();
        let _ = feed_all(&mut d, &noise);
        let _ = d.push(0);
        let before = d.stats().messages;
        let out = feed_all(&mut d, &bytes);
        prop_assert_eq!(messages(&out), msgs.clone());
        prop_assert_eq!(d.stats().messages - before, msgs.len() as u32);
    }
}

#[test]
fn each_error_kind_is_named_and_counted() {
    let mut d = SerialDecoder::new();
    let good = serial(&heartbeat(1));
    let mut stream = Vec::new();
    // Bad COBS: a code byte that runs past the end.
    stream.extend([0x09, 0x11, 0x00]);
    // Too short: one decoded byte.
    stream.extend([0x02, 0x11, 0x00]);
    // Bad CRC: flip a payload byte of a good frame.
    let mut bad_crc = good.clone();
    bad_crc[2] ^= 0x40;
    stream.extend(&bad_crc);
    // Unknown type, good CRC.
    let mut raw = vec![0x7E, 0x34, 0x12];
    let crc = crc16(&raw);
    raw.extend(crc.to_le_bytes());
    let mut enc = [0u8; 16];
    let n = cobs_encode(&raw, &mut enc).unwrap();
    stream.extend(&enc[..n]);
    stream.push(0);
    // Wrong length for the type, good CRC: a Vent with two payload bytes.
    let mut raw = vec![0x01, 0x35, 0x12, 0xFF, 0xFF];
    let crc = crc16(&raw);
    raw.extend(crc.to_le_bytes());
    let n = cobs_encode(&raw, &mut enc).unwrap();
    stream.extend(&enc[..n]);
    stream.push(0);
    // Bad value: Configure with mode 9.
    let mut raw = vec![0x0B, 0x36, 0x12, 0x00, 0x09, 0x10, 0x27, 0x64, 0x00];
    let crc = crc16(&raw);
    raw.extend(crc.to_le_bytes());
    let n = cobs_encode(&raw, &mut enc).unwrap();
    stream.extend(&enc[..n]);
    stream.push(0);
    // Too long: 100 non-zero bytes.
    stream.extend([0x55; 100]);
    stream.push(0);
    // Empty frames are not errors.
    stream.extend([0, 0, 0]);
    // And a good frame at the end.
    stream.extend(&good);

    let out = feed_all(&mut d, &stream);
    assert_eq!(out.len(), 8, "{out:?}");
    assert_eq!(out[0], Err(DecodeError::Cobs(CobsError::Truncated)));
    assert_eq!(out[1], Err(DecodeError::TooShort { len: 1 }));
    assert!(matches!(out[2], Err(DecodeError::Crc { .. })));
    assert_eq!(
        out[3],
        Err(DecodeError::UnknownType {
            msg_type: 0x7E,
            seq: Some(0x1234)
        })
    );
    assert_eq!(
        out[4],
        Err(DecodeError::BadLength {
            msg_type: MsgType::Vent,
            seq: Some(0x1235),
            len: 2
        })
    );
    assert_eq!(
        out[5],
        Err(DecodeError::BadValue {
            msg_type: MsgType::Configure,
            seq: 0x1236,
            field: "mode"
        })
    );
    assert_eq!(out[6], Err(DecodeError::TooLong));
    assert_eq!(out[7], Ok(heartbeat(1)));
    let s = d.stats();
    assert_eq!(
        (
            s.cobs,
            s.too_short,
            s.crc,
            s.unknown_type,
            s.bad_length,
            s.bad_value,
            s.too_long,
            s.messages
        ),
        (1, 1, 1, 1, 1, 1, 1, 1)
    );
    assert_eq!(s.dropped(), 7);

    // What a board answers to each.
    let nacks: Vec<Option<Ack>> = out[..7]
        .iter()
        .map(|r| r.as_ref().unwrap_err().nack())
        .collect();
    assert_eq!(nacks[..3], [None, None, None]);
    assert_eq!(
        nacks[3],
        Some(Ack {
            seq: 0x1234,
            acked_type: 0x7E,
            status: AckStatus::BAD_MESSAGE
        })
    );
    assert_eq!(
        nacks[4],
        Some(Ack {
            seq: 0x1235,
            acked_type: 0x01,
            status: AckStatus::BAD_MESSAGE
        })
    );
    assert_eq!(
        nacks[5],
        Some(Ack {
            seq: 0x1236,
            acked_type: 0x0B,
            status: AckStatus::BAD_VALUE
        })
    );
    assert_eq!(nacks[6], None);
    // Every error names what was wrong.
    for r in &out[..7] {
        let text = r.as_ref().unwrap_err().to_string();
        assert!(!text.is_empty());
    }
}

#[test]
fn frame_of_exactly_the_maximum_length_is_not_too_long() {
    let mut d = SerialDecoder::new();
    let out = feed_all(
        &mut d,
        &[[0x01u8; SERIAL_MAX_ENCODED].as_slice(), &[0]].concat(),
    );
    // 64 code bytes 0x01 decode to 63 zero bytes: a frame with a bad CRC, not TooLong.
    assert!(matches!(out[..], [Err(DecodeError::Crc { .. })]), "{out:?}");
    let out = feed_all(
        &mut d,
        &[[0x01u8; SERIAL_MAX_ENCODED + 1].as_slice(), &[0]].concat(),
    );
    assert_eq!(out, [Err(DecodeError::TooLong)]);
}

#[test]
fn a_dropped_feed_leaves_the_rest_unconsumed() {
    let (bytes, _) = stream(&[heartbeat(1), heartbeat(2)]);
    let mut d = SerialDecoder::new();
    let rest = {
        let mut feed = d.feed(&bytes);
        assert_eq!(feed.next(), Some(Ok(heartbeat(1))));
        feed.remaining().to_vec()
    };
    assert_eq!(feed_all(&mut d, &rest), [Ok(heartbeat(2))]);
}

#[test]
fn reset_discards_a_partial_frame() {
    let frame = serial(&heartbeat(3));
    let mut d = SerialDecoder::new();
    let _ = feed_all(&mut d, &frame[..4]);
    assert_eq!(d.pending(), 4);
    d.reset();
    assert_eq!(feed_all(&mut d, &frame), [Ok(heartbeat(3))]);
}
