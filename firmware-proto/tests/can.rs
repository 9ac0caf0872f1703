//! The CAN identifier table, priorities, and the CAN decoder's handling of bad frames.

use softworm_firmware_proto::*;

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

fn id_of(msg: Message) -> u16 {
    encode_can(&msg, node(0)).unwrap().as_slice()[0].id
}

#[test]
fn identifiers_are_kind_times_16_plus_node() {
    assert_eq!(can_id(MsgType::Vent, node(0)), 0x010);
    assert_eq!(can_id(MsgType::Vent, node(15)), 0x01F);
    assert_eq!(can_id(MsgType::Version, node(15)), 0x0FF);
    for t in MsgType::ALL {
        for n in 0..=15 {
            let id = can_id(t, node(n));
            assert_eq!(id >> 4, u16::from(t.code()));
            assert_eq!(id & 0xF, u16::from(n));
        }
    }
}

#[test]
fn vent_and_heartbeat_win_arbitration() {
    // Lower identifier wins; on one node every other message has a higher id than Vent and
    // Heartbeat, and Vent to the highest node still beats Heartbeat... to any node.
    let vent = id_of(Vent { seq: 0, mask: 0xFF }.into());
    let hb = id_of(Heartbeat { seq: 0, counter: 0 }.into());
    assert!(vent < hb);
    assert!(can_id(MsgType::Vent, node(15)) < can_id(MsgType::Heartbeat, node(0)));
    for t in MsgType::ALL {
        if t != MsgType::Vent && t != MsgType::Heartbeat {
            assert!(
                can_id(t, node(0)) > can_id(MsgType::Heartbeat, node(15)),
                "{t:?}"
            );
        }
    }
}

#[test]
fn set_pressures_is_serial_only() {
    let msg = Message::SetPressures(SetPressures {
        seq: 1,
        setpoints: [Pressure::ZERO; CHANNELS],
    });
    assert_eq!(
        encode_can(&msg, node(1)),
        Err(EncodeError::NotOnCan {
            msg_type: MsgType::SetPressures
        })
    );
    // And its kind is unknown on CAN (a board Nacks it BAD_MESSAGE).
    let frame = CanFrame::new(0x071, &[0x05, 0x00, 0, 0, 0, 0, 0, 0]).unwrap();
    let err = decode_can(&frame).unwrap_err();
    assert_eq!(
        err,
        DecodeError::UnknownType {
            msg_type: 0x07,
            seq: Some(5)
        }
    );
    assert_eq!(err.nack().unwrap().status, AckStatus::BAD_MESSAGE);
}

#[test]
fn sample_is_three_frames_with_one_seq() {
    let s = Sample {
        seq: 0xBEEF,
        board_time_us: 1,
        pressures: [Pressure::from_pa(10); CHANNELS],
        supply: Pressure::NONE,
        flags: SampleFlags::TIP_CONTACT,
    };
    let frames = encode_can(&Message::Sample(s), node(2)).unwrap();
    let ids: Vec<u16> = frames.as_slice().iter().map(|f| f.id).collect();
    assert_eq!(ids, [0x082, 0x092, 0x0A2]);
    let lens: Vec<u8> = frames.as_slice().iter().map(|f| f.len).collect();
    assert_eq!(lens, [7, 8, 6]);
    for f in &frames {
        assert_eq!(&f.data[..2], &[0xEF, 0xBE]);
    }
}

#[test]
fn unfinished_samples_are_counted_and_dropped() {
    let mk = |seq| Sample {
        seq,
        board_time_us: u32::from(seq),
        pressures: [Pressure::ZERO; CHANNELS],
        supply: Pressure::ZERO,
        flags: SampleFlags::default(),
    };
    let a = encode_can(&Message::Sample(mk(1)), node(4)).unwrap();
    let b = encode_can(&Message::Sample(mk(2)), node(4)).unwrap();
    let c = encode_can(&Message::Sample(mk(3)), node(5)).unwrap();
    let mut d = CanDecoder::new();
    // Sample 1 loses its last part; sample 2 is whole; sample 3 from another node interleaves.
    let mut out = Vec::new();
    let frames = [
        a.as_slice()[0],
        c.as_slice()[0],
        a.as_slice()[1],
        b.as_slice()[0],
        c.as_slice()[1],
        b.as_slice()[1],
        b.as_slice()[2],
        c.as_slice()[2],
    ];
    for f in &frames {
        if let Some(m) = d.push(f).unwrap() {
            out.push(m);
        }
    }
    assert_eq!(
        out,
        [
            (node(4), Message::Sample(mk(2))),
            (node(5), Message::Sample(mk(3)))
        ]
    );
    assert_eq!(d.stats().incomplete_samples, 1);
    assert_eq!(d.stats().sample_parts, 8);
    assert_eq!(d.stats().messages, 2);
}

#[test]
fn bad_frames_are_named() {
    assert_eq!(
        decode_can(&CanFrame {
            id: 0x800,
            len: 0,
            data: [0; 8]
        }),
        Err(DecodeError::BadCanId { id: 0x800 })
    );
    assert_eq!(
        decode_can(&CanFrame {
            id: 0x013,
            len: 9,
            data: [0; 8]
        }),
        Err(DecodeError::BadCanLen { len: 9 })
    );
    // Vent with a DLC of 2 (mask missing): the seq is readable, so a board answers.
    let err = decode_can(&CanFrame::new(0x013, &[0x34, 0x12]).unwrap()).unwrap_err();
    assert_eq!(
        err,
        DecodeError::BadLength {
            msg_type: MsgType::Vent,
            seq: Some(0x1234),
            len: 2
        }
    );
    assert_eq!(
        err.nack(),
        Some(Ack {
            seq: 0x1234,
            acked_type: 0x01,
            status: AckStatus::BAD_MESSAGE
        })
    );
    // DLC 1: no seq, no answer.
    let err = decode_can(&CanFrame::new(0x013, &[0x34]).unwrap()).unwrap_err();
    assert_eq!(err.seq(), None);
    assert_eq!(err.nack(), None);
    // A board-to-host message with a wrong length is not answered.
    let err = decode_can(&CanFrame::new(0x043, &[0x34, 0x12, 0x05]).unwrap()).unwrap_err();
    assert_eq!(err.nack(), None);
    // Configure with an unknown mode.
    let err =
        decode_can(&CanFrame::new(0x0B3, &[1, 0, 0, 7, 0x10, 0x27, 0x64, 0]).unwrap()).unwrap_err();
    assert_eq!(
        err,
        DecodeError::BadValue {
            msg_type: MsgType::Configure,
            seq: 1,
            field: "mode"
        }
    );
    assert_eq!(err.nack().unwrap().status, AckStatus::BAD_VALUE);
    // Kind 0 and kinds above 0x13 are not defined in 1.1 (0x1B is only the checked form).
    for id in [0x003, 0x143, 0x1B3, 0x7F3] {
        let err = decode_can(&CanFrame::new(id, &[0, 0]).unwrap()).unwrap_err();
        assert!(matches!(err, DecodeError::UnknownType { .. }), "{id:#x}");
    }
}
