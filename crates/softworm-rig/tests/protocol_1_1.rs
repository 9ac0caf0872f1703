//! The virtual board against what protocol 1.1 adds (firmware-proto/README.md): capabilities,
//! Reset, the checked CAN form, the four resolved gaps, and the 1.0 emulation. Time is
//! injected (board seconds), so every run is the same.

use softworm_firmware_proto::{
    AckStatus, BoardFeatures, CanDecoded, CanForm, CanFrame, ChannelModes, ClearFaults,
    GetCapabilities, GetVersion, Message, MsgType, NodeId, Pressure, RESET_KEY, Reset,
    SERIAL_FRAME_CAPACITY, SerialDecoder, Status, StatusFlags, cobs_encode, crc16, decode_can_any,
    encode_can, encode_can_checked, encode_serial,
};
use softworm_rig::{BoardConfig, RigFaults, VirtualBoard};

mod common;
use common::{ack_of, acks, configure, hb, set, statuses};

#[test]
fn capabilities_answer_with_the_boards_limits() {
    let mut cfg = BoardConfig {
        max_sample_rate_hz: 500,
        ..BoardConfig::default()
    };
    cfg.channel_limits[2] = Some(Pressure::from_pa(120_000));
    let mut b = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
    b.tick(0.0);
    let out = b.handle(0.001, &Message::GetCapabilities(GetCapabilities { seq: 5 }));
    let Message::Ack(a) = out[0] else {
        panic!("{out:?}")
    };
    assert_eq!((a.seq, a.acked_type, a.status), (5, 0x10, AckStatus::OK));
    let Message::BoardCapabilities(bc) = out[1] else {
        panic!("{out:?}")
    };
    assert_eq!(bc.seq, 5);
    assert_eq!(bc.max_sample_rate_hz, 500);
    assert_eq!(bc.vacuum_limit, Pressure::ZERO);
    assert!(bc.features.contains(BoardFeatures::CAN_CHECK));
    let chans: Vec<_> = out[2..]
        .iter()
        .filter_map(|m| match m {
            Message::ChannelCapabilities(c) => Some(*c),
            _ => None,
        })
        .collect();
    assert_eq!(chans.len(), 4);
    for (i, c) in chans.iter().enumerate() {
        assert_eq!((c.seq, usize::from(c.channel)), (5, i));
        assert_eq!(c.modes, ChannelModes::REGULATOR);
        let kpa = if i == 2 { 120_000 } else { 300_000 };
        assert_eq!(c.max_pressure, Pressure::from_pa(kpa));
    }
    // The reported limit is the one Configure enforces.
    assert_eq!(
        ack_of(&mut b, 0.002, &configure(6, 2, 120_010, 100)),
        AckStatus::OVER_LIMIT
    );
    assert_eq!(
        ack_of(&mut b, 0.003, &configure(7, 2, 120_000, 100)),
        AckStatus::OK
    );
    assert_eq!(
        ack_of(&mut b, 0.004, &configure(8, 1, 300_000, 501)),
        AckStatus::BAD_VALUE
    );
}

#[test]
fn a_1_0_board_does_not_know_the_1_1_messages() {
    let cfg = BoardConfig::default().protocol_1_0();
    let mut b = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
    b.tick(0.0);
    let out = b.handle(0.001, &Message::GetVersion(GetVersion { seq: 1 }));
    let Message::Version(v) = out[1] else {
        panic!("{out:?}")
    };
    assert_eq!((v.protocol_major, v.protocol_minor), (1, 0));
    assert_eq!(
        ack_of(&mut b, 0.002, &configure(2, 0, 150_000, 0)),
        AckStatus::OK
    );
    let fed = b.last_host_message_s();
    for (i, m) in [
        Message::GetCapabilities(GetCapabilities { seq: 3 }),
        Message::Reset(Reset {
            seq: 4,
            key: RESET_KEY,
        }),
    ]
    .iter()
    .enumerate()
    {
        let out = b.handle(0.01, m);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(acks(&out)[0].status, AckStatus::BAD_MESSAGE);
        assert_eq!(usize::from(b.rx_dropped()), i + 1);
    }
    // An unknown type does not feed the watchdog, and the board did not reset.
    assert_eq!(b.last_host_message_s(), fed);
    assert!(!b.status_flags().contains(StatusFlags::UNCONFIGURED));
    // On CAN a checked frame is a wrong length to a 1.0 board.
    let f = encode_can_checked(&hb(9), b.config().node)
        .unwrap()
        .as_slice()[0];
    let a = acks(&b.handle_can_frame(0.02, &f));
    assert_eq!((a[0].seq, a[0].status), (9, AckStatus::BAD_MESSAGE));
    assert!(!b.can_check_active());
}

/// Runs a board whose channel 0 valve sticks open while it fills (over-pressure) and whose
/// channel 1 sensor dies at the same moment, heartbeating every 50 ms until the trip; returns
/// the board time of the trip and the trip's Status.
fn trip_with_a_dead_sensor(b: &mut VirtualBoard) -> (f64, Status) {
    b.tick(0.0);
    assert_eq!(
        ack_of(b, 0.0, &configure(1, 0, 120_000, 100)),
        AckStatus::OK
    );
    assert_eq!(
        ack_of(b, 0.0, &configure(2, 1, 120_000, 100)),
        AckStatus::OK
    );
    assert_eq!(ack_of(b, 0.001, &set(3, 0, 110_000)), AckStatus::OK);
    let mut t: f64 = 0.001;
    let mut seq = 10;
    while t < 3.0 {
        t += 1e-3;
        let out = if ((t * 1000.0).round() as u64).is_multiple_of(50) {
            seq += 1;
            b.handle(t, &hb(seq))
        } else {
            b.tick(t)
        };
        if let Some(s) = statuses(&out)
            .into_iter()
            .find(|s| s.flags.contains(StatusFlags::OVER_PRESSURE))
        {
            return (t, s);
        }
    }
    panic!("no over-pressure trip");
}

fn dead_sensor_faults() -> RigFaults {
    RigFaults {
        stuck_valve: Some(0),
        sensor_dropout: Some(1),
        plant_fault_at_s: 0.05,
        ..RigFaults::default()
    }
}

/// Heartbeats until the stuck channel has emptied through its open dump valve.
fn wait_empty(b: &mut VirtualBoard, mut t: f64) -> f64 {
    for i in 0..40 {
        t += 0.05;
        ack_of(b, t, &hb(500 + i));
    }
    assert!(b.plant().truth().segments[0].manifold_pa < 120e3);
    t
}

#[test]
fn gap1_a_dead_sensor_no_longer_blocks_clear_faults() {
    let mut b = VirtualBoard::paper_worm(BoardConfig::default(), &dead_sensor_faults()).unwrap();
    let (t, s) = trip_with_a_dead_sensor(&mut b);
    // Gap 4: the trip vents every channel and closes the master supply.
    assert_eq!(s.vented_mask, 0x0F);
    assert!(s.flags.contains(StatusFlags::SUPPLY_CLOSED), "{s:?}");
    assert!(b.status_flags().contains(StatusFlags::SENSOR_FAULT));
    let t = wait_empty(&mut b, t);
    // Channel 1 has no reading but is vented: it counts as back. Channels 2 and 3 are not
    // configured: they do not count.
    ack_of(&mut b, t, &Message::ClearFaults(ClearFaults { seq: 900 }));
    assert!(!b.status_flags().contains(StatusFlags::OVER_PRESSURE));
    assert_eq!(
        ack_of(&mut b, t + 0.01, &set(901, 0, 50_000)),
        AckStatus::OK
    );
}

#[test]
fn gap1_a_1_0_board_stays_stuck_and_a_1_1_reset_is_the_way_out() {
    // The 1.0 emulation keeps 1.0's rule: ClearFaults and Configure never clear it.
    let cfg = BoardConfig::default().protocol_1_0();
    let mut old = VirtualBoard::paper_worm(cfg, &dead_sensor_faults()).unwrap();
    let (t, _) = trip_with_a_dead_sensor(&mut old);
    let t = wait_empty(&mut old, t);
    ack_of(&mut old, t, &Message::ClearFaults(ClearFaults { seq: 900 }));
    ack_of(&mut old, t, &configure(901, 0, 120_000, 100));
    assert!(old.status_flags().contains(StatusFlags::OVER_PRESSURE));
    assert_eq!(
        ack_of(&mut old, t, &set(902, 0, 50_000)),
        AckStatus::FAULTED
    );

    // A 1.1 board: a Reset with a wrong key does nothing; with the key, the state after
    // reset, and a Status saying so (seq 0).
    let mut b = VirtualBoard::paper_worm(BoardConfig::default(), &dead_sensor_faults()).unwrap();
    let (t, _) = trip_with_a_dead_sensor(&mut b);
    let bad = Message::Reset(Reset { seq: 950, key: 0 });
    assert_eq!(ack_of(&mut b, t, &bad), AckStatus::BAD_VALUE);
    assert!(b.status_flags().contains(StatusFlags::OVER_PRESSURE));
    let out = b.handle(
        t + 0.001,
        &Message::Reset(Reset {
            seq: 951,
            key: RESET_KEY,
        }),
    );
    assert_eq!(acks(&out)[0].status, AckStatus::OK);
    let st = statuses(&out);
    let last = st.last().expect("a Status after the reset");
    assert_eq!(last.seq, 0);
    assert_eq!(
        last.flags,
        StatusFlags::UNCONFIGURED.with(StatusFlags::SUPPLY_CLOSED)
    );
    assert_eq!((last.vented_mask, last.rx_dropped), (0x0F, 0));
    assert!(!b.watchdog_armed());
    assert_eq!(b.sample_rate_hz(), 0);
    assert_eq!(
        ack_of(&mut b, t + 0.002, &set(952, 0, 50_000)),
        AckStatus::NOT_CONFIGURED
    );
    // Configured again, it works (the sensor of channel 1 is still dead: SENSOR_FAULT).
    assert_eq!(
        ack_of(&mut b, t + 0.003, &configure(953, 1, 120_000, 100)),
        AckStatus::OK
    );
    assert!(b.status_flags().contains(StatusFlags::SENSOR_FAULT));
    assert!(!b.status_flags().contains(StatusFlags::OVER_PRESSURE));
}

/// Serial frame with a good CRC from raw unencoded content (type, seq, body).
fn raw_frame(content: &[u8]) -> Vec<u8> {
    let mut raw = content.to_vec();
    raw.extend_from_slice(&crc16(content).to_le_bytes());
    let mut enc = [0u8; 80];
    let k = cobs_encode(&raw, &mut enc).unwrap();
    let mut v = enc[..k].to_vec();
    v.push(0);
    v
}

#[test]
fn gap2_configure_with_a_bad_channel_and_a_bad_mode_is_a_decode_failure() {
    let mut b = VirtualBoard::paper_worm(BoardConfig::default(), &RigFaults::default()).unwrap();
    b.tick(0.0);
    assert_eq!(
        ack_of(&mut b, 0.0, &configure(1, 0, 150_000, 0)),
        AckStatus::OK
    );
    let fed = b.last_host_message_s();
    // Channel 9, mode 7: the mode is checked at decoding, before the channel.
    let bytes = raw_frame(&[0x0B, 0x02, 0x00, 9, 7, 0x98, 0x3A, 0x64, 0x00]);
    let mut dec = SerialDecoder::new();
    let results: Vec<_> = dec.feed(&bytes).collect();
    assert_eq!(results.len(), 1);
    let a = acks(&b.handle_serial(0.1, &results[0]));
    assert_eq!(
        (a[0].seq, a[0].acked_type, a[0].status),
        (2, 0x0B, AckStatus::BAD_VALUE)
    );
    assert_eq!(b.rx_dropped(), 1);
    assert_eq!(
        b.last_host_message_s(),
        fed,
        "a decode failure does not feed the watchdog"
    );
    // The same on CAN, in both forms.
    let plain = CanFrame::new(0x0B0, &[3, 0, 9, 7, 0x98, 0x3A, 0x64, 0]).unwrap();
    assert_eq!(
        acks(&b.handle_can_frame(0.1, &plain))[0].status,
        AckStatus::BAD_VALUE
    );
    // A valid mode with channel 9 is decoded, and answered bad_channel (section 6.3).
    assert_eq!(
        ack_of(&mut b, 0.2, &configure(4, 9, 150_000, 0)),
        AckStatus::BAD_CHANNEL
    );
    assert_eq!(b.rx_dropped(), 2);
}

#[test]
fn gap3_board_frames_of_any_length_on_serial_are_ignored_and_counted() {
    let mut b = VirtualBoard::paper_worm(BoardConfig::default(), &RigFaults::default()).unwrap();
    b.tick(0.0);
    let mut dec = SerialDecoder::new();
    // A Status (board type 0x03) with a 2-byte body instead of 5, and a right-length one.
    let mut bytes = raw_frame(&[0x03, 0x01, 0x00, 0x11, 0x00]);
    let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
    let n = encode_serial(
        &Message::Status(Status {
            seq: 1,
            flags: StatusFlags(0),
            vented_mask: 0,
            rx_dropped: 0,
        }),
        &mut buf,
    )
    .unwrap();
    bytes.extend_from_slice(&buf[..n]);
    for r in dec.feed(&bytes).collect::<Vec<_>>() {
        assert!(acks(&b.handle_serial(0.01, &r)).is_empty(), "{r:?}");
    }
    assert_eq!(b.rx_dropped(), 2);
    assert_eq!(b.last_host_message_s(), None);
}

fn checked(m: &Message, node: NodeId) -> Vec<CanFrame> {
    encode_can_checked(m, node).unwrap().as_slice().to_vec()
}

#[test]
fn can_check_mode_follows_the_host() {
    let node = NodeId::new(3).unwrap();
    let cfg = BoardConfig {
        node,
        ..BoardConfig::default()
    };
    let mut b = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
    b.tick(0.0);
    assert!(!b.can_check_active());
    // A plain GetVersion is answered plain; Version has no checked form anyway.
    let gv = encode_can(&Message::GetVersion(GetVersion { seq: 1 }), node).unwrap();
    let out = b.handle_can_frame(0.001, &gv.as_slice()[0]);
    for m in &out {
        let f = b.encode_can_out(m).unwrap();
        let (_, _, form) = decode_can_any(&f.as_slice()[0]).unwrap();
        assert_eq!(form, CanForm::Plain, "{m:?}");
    }
    // The first checked frame switches the board; its Ack is checked.
    let out = b.handle_can_frame(0.002, &checked(&configure(2, 0, 150_000, 100), node)[0]);
    assert!(b.can_check_active());
    assert_eq!(acks(&out)[0].status, AckStatus::OK);
    let f = b.encode_can_out(&out[0]).unwrap();
    assert!(matches!(
        decode_can_any(&f.as_slice()[0]),
        Ok((_, CanDecoded::Message(Message::Ack(_)), CanForm::Checked))
    ));
    // Samples go out checked (the CRC-16 of the sample in part C).
    let samples: Vec<_> = b
        .tick(0.1)
        .into_iter()
        .filter(|m| matches!(m, Message::Sample(_)))
        .collect();
    assert!(!samples.is_empty());
    let frames = b.encode_can_out(&samples[0]).unwrap();
    assert_eq!(frames.as_slice()[2].len, 8);
    // A plain set-point is now dropped silently and counted; so is a bad check byte.
    let plain = encode_can(&set(3, 0, 50_000), node).unwrap().as_slice()[0];
    assert!(acks(&b.handle_can_frame(0.11, &plain)).is_empty());
    let mut bad = checked(&set(4, 0, 50_000), node)[0];
    bad.data[3] ^= 0x10;
    assert!(acks(&b.handle_can_frame(0.11, &bad)).is_empty());
    assert_eq!(b.rx_dropped(), 2);
    assert!(b.plant_command().vented(0), "nothing was applied");
    // A good checked set-point is applied.
    let good = checked(&set(5, 0, 50_000), node)[0];
    assert_eq!(
        acks(&b.handle_can_frame(0.12, &good))[0].status,
        AckStatus::OK
    );
    assert_eq!(b.plant_command().setpoint_pa[0], 50_000.0);
    // A plain GetVersion (a new host, maybe 1.0) switches it back off.
    b.handle_can_frame(0.13, &gv.as_slice()[0]);
    assert!(!b.can_check_active());
    let a = acks(&b.handle_can_frame(0.14, &plain));
    assert_eq!(a[0].status, AckStatus::OK);
    assert_eq!(a[0].acked_type, MsgType::SetPressure.code());
}

#[test]
fn a_checked_frame_with_a_flipped_kind_bit_is_dropped_in_the_checked_form() {
    let node = NodeId::new(3).unwrap();
    let cfg = BoardConfig {
        node,
        ..BoardConfig::default()
    };
    let mut b = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
    b.tick(0.0);
    // A checked Heartbeat (kind 0x02, DLC 5) with bit 6 of its id flipped is a plain SetValves
    // (kind 0x06, DLC 5) to the frame's length.
    let mut flipped = checked(&hb(7), node)[0];
    flipped.id ^= 0x040;
    assert_eq!(flipped.kind(), MsgType::SetValves.code());
    // Plain board (before the host's first checked GetStatus): decoded as a SetValves.
    let a = acks(&b.handle_can_frame(0.001, &flipped));
    assert_eq!(a[0].acked_type, MsgType::SetValves.code());
    // After a checked GetStatus the board is checked and drops it, silently.
    let gs = Message::GetStatus(softworm_firmware_proto::GetStatus { seq: 8 });
    b.handle_can_frame(0.002, &checked(&gs, node)[0]);
    assert!(b.can_check_active());
    let dropped = b.rx_dropped();
    assert!(acks(&b.handle_can_frame(0.003, &flipped)).is_empty());
    assert_eq!(b.rx_dropped(), dropped + 1);
}

/// README 3.4, 5.5, 5.7 (rules 5-7), 6.7 and 6.10 as the reference board follows them in the
/// checked form: the Ack of a checked Configure carries 0x0B; frames in neither form are
/// answered in the checked form without feeding the watchdog; a plain frame is dropped even
/// when it does not decode; a Reset with a bad key feeds the watchdog; a Reset keeps the form.
#[test]
fn checked_form_answers_drops_and_reset() {
    let node = NodeId::new(3).unwrap();
    let cfg = BoardConfig {
        node,
        ..BoardConfig::default()
    };
    let mut b = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
    b.tick(0.0);
    let checked_ack = |b: &VirtualBoard, out: &[Message]| -> Vec<softworm_firmware_proto::Ack> {
        for m in out.iter().filter(|m| matches!(m, Message::Ack(_))) {
            let f = b.encode_can_out(m).unwrap();
            let (_, _, form) = decode_can_any(&f.as_slice()[0]).unwrap();
            assert_eq!(form, CanForm::Checked, "{m:?}");
        }
        acks(out)
    };
    // A checked Configure (kind 0x1B) switches the board and is acknowledged as 0x0B.
    let cf = checked(&configure(1, 0, 150_000, 0), node)[0];
    assert_eq!(cf.kind(), 0x1B);
    let out = b.handle_can_frame(0.001, &cf);
    assert!(b.can_check_active());
    let a = checked_ack(&b, &out);
    assert_eq!(
        (a[0].seq, a[0].acked_type, a[0].status),
        (1, MsgType::Configure.code(), AckStatus::OK)
    );
    let fed = b.last_host_message_s();
    // In neither form: a GetStatus with DLC 5, an unknown kind 0x15, a 0x1B frame with DLC 5.
    let id = |kind: u16| kind << 4 | 3;
    for (f, acked) in [
        (CanFrame::new(id(0x0D), &[2, 0, 0, 0, 0]).unwrap(), 0x0D),
        (CanFrame::new(id(0x15), &[3, 0, 1]).unwrap(), 0x15),
        (CanFrame::new(id(0x1B), &[4, 0, 1, 2, 3]).unwrap(), 0x0B),
    ] {
        let dropped = b.rx_dropped();
        let out = b.handle_can_frame(0.01, &f);
        let a = checked_ack(&b, &out);
        assert_eq!(a.len(), 1, "{f:?}");
        assert_eq!(
            (a[0].seq, a[0].acked_type, a[0].status),
            (f.data[0].into(), acked, AckStatus::BAD_MESSAGE)
        );
        assert_eq!(b.rx_dropped(), dropped + 1);
        assert!(b.can_check_active());
    }
    assert_eq!(b.last_host_message_s(), fed, "no watchdog feed");
    // A checked Configure with kind bit 4 flipped is a plain Configure whose mode byte (the
    // max_pressure low byte 0x98) is undefined: dropped silently, not answered bad_value.
    let mut flipped = checked(&configure(5, 0, 150_000, 0), node)[0];
    flipped.id ^= 0x100;
    assert_eq!(flipped.kind(), MsgType::Configure.code());
    let dropped = b.rx_dropped();
    assert!(acks(&b.handle_can_frame(0.02, &flipped)).is_empty());
    assert_eq!(b.rx_dropped(), dropped + 1);
    assert_eq!(b.last_host_message_s(), fed);
    // A Reset with a bad key: bad_value, nothing reset, but the watchdog is fed (decoded).
    let bad = checked(&Message::Reset(Reset { seq: 6, key: 0 }), node)[0];
    let out = b.handle_can_frame(0.03, &bad);
    let a = checked_ack(&b, &out);
    assert_eq!(a[0].status, AckStatus::BAD_VALUE);
    assert_eq!(b.last_host_message_s(), Some(0.03));
    assert!(b.watchdog_armed());
    assert!(!b.status_flags().contains(StatusFlags::UNCONFIGURED));
    // A Reset keeps the checked form: its Ack and the Status after it are checked.
    let reset = checked(
        &Message::Reset(Reset {
            seq: 7,
            key: RESET_KEY,
        }),
        node,
    )[0];
    let out = b.handle_can_frame(0.04, &reset);
    assert_eq!(checked_ack(&b, &out)[0].status, AckStatus::OK);
    assert!(b.can_check_active());
    let st = out.last().unwrap();
    assert!(matches!(st, Message::Status(s) if s.seq == 0));
    let (_, _, form) = decode_can_any(&b.encode_can_out(st).unwrap().as_slice()[0]).unwrap();
    assert_eq!(form, CanForm::Checked);
    // ... until a plain GetVersion.
    let gv = encode_can(&Message::GetVersion(GetVersion { seq: 8 }), node).unwrap();
    b.handle_can_frame(0.05, &gv.as_slice()[0]);
    assert!(!b.can_check_active());
}
