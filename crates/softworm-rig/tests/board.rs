//! The virtual board against the rules of firmware-proto/README.md section 6.

use softworm_firmware_proto::{
    Ack, AckStatus, CanFrame, ChannelMode, ClearFaults, Configure, GetStatus, GetVersion, Message,
    MsgType, NodeId, Pressure, SERIAL_FRAME_CAPACITY, SerialDecoder, SetPressure, SetPressures,
    SetValves, Status, StatusFlags, Vent, encode_can, encode_serial,
};
use softworm_rig::{BoardConfig, RigFaults, VirtualBoard};

mod common;
use common::{ack_of, acks, configure, hb, set, statuses};

fn board() -> VirtualBoard {
    VirtualBoard::paper_worm(BoardConfig::default(), &RigFaults::default()).unwrap()
}

#[test]
fn reset_state_and_first_status() {
    let mut b = board();
    let out = b.tick(0.0);
    let s = statuses(&out);
    assert_eq!(s.len(), 1);
    assert_eq!(s[0].seq, 0);
    assert_eq!(s[0].flags, StatusFlags(0x0030));
    assert_eq!(s[0].vented_mask, 0x0F);
    assert_eq!(s[0].rx_dropped, 0);
    // No samples before Configure, a periodic Status every second.
    let out = b.tick(2.05);
    assert!(!out.iter().any(|m| matches!(m, Message::Sample(_))));
    assert_eq!(statuses(&out).len(), 1);
    assert!(!b.watchdog_armed());
    // Unarmed watchdog never trips.
    b.tick(5.0);
    assert_eq!(b.vented_at_s(), None);
}

#[test]
fn version_status_configure_round_trips_over_serial() {
    let mut b = board();
    b.tick(0.0);
    let mut dec = SerialDecoder::new();
    let mut wire = Vec::new();
    let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
    for (t, msg) in [
        (0.001, Message::GetVersion(GetVersion { seq: 1 })),
        (0.002, configure(2, 0, 150_000, 100)),
        (0.003, Message::GetStatus(GetStatus { seq: 3 })),
    ] {
        let n = encode_serial(&msg, &mut buf).unwrap();
        let inbound: Vec<_> = dec.feed(&buf[..n]).collect();
        assert_eq!(inbound, [Ok(msg)]);
        for reply in b.handle_serial(t, &inbound[0]) {
            let n = encode_serial(&reply, &mut buf).unwrap();
            wire.extend_from_slice(&buf[..n]);
        }
    }
    let mut host = SerialDecoder::new();
    let replies: Vec<Message> = host.feed(&wire).map(Result::unwrap).collect();
    // GetVersion: Ack then Version.
    assert!(matches!(
        replies[0],
        Message::Ack(Ack {
            seq: 1,
            acked_type: 0x0E,
            status: AckStatus::OK
        })
    ));
    let Message::Version(v) = replies[1] else {
        panic!("{replies:?}")
    };
    assert_eq!(
        (v.seq, v.protocol_major, v.protocol_minor, v.channels),
        (1, 1, 1, 4)
    );
    assert_eq!(
        [v.firmware_major, v.firmware_minor, v.firmware_patch],
        [0, 2, 0]
    );
    // Configure: Ack ok, then a Status because UNCONFIGURED went away.
    assert!(matches!(
        replies[2],
        Message::Ack(Ack {
            seq: 2,
            acked_type: 0x0B,
            status: AckStatus::OK
        })
    ));
    let Message::Status(s) = replies[3] else {
        panic!("{replies:?}")
    };
    assert_eq!(s.flags, StatusFlags::SUPPLY_CLOSED);
    assert_eq!(s.seq, 1);
    // GetStatus: Ack then Status (samples may come in between only before the Ack).
    let rest: Vec<_> = replies[4..]
        .iter()
        .filter(|m| !matches!(m, Message::Sample(_)))
        .collect();
    assert!(matches!(
        rest[0],
        Message::Ack(Ack {
            seq: 3,
            acked_type: 0x0D,
            status: AckStatus::OK
        })
    ));
    assert!(matches!(rest[1], Message::Status(Status { seq: 2, .. })));
    assert!(b.watchdog_armed());
    assert_eq!(b.sample_rate_hz(), 100);
}

#[test]
fn watchdog_vents_within_300_ms_and_refuses_setpoints_until_cleared() {
    let mut b = board();
    let tick = 1e-3;
    b.tick(0.0);
    assert_eq!(
        ack_of(&mut b, 0.01, &configure(1, 0, 150_000, 100)),
        AckStatus::OK
    );
    assert_eq!(ack_of(&mut b, 0.011, &set(2, 0, 100_000)), AckStatus::OK);
    assert!(!b.plant_command().vented(0));
    let mut seq = 3;
    let mut t = 0.011;
    while t < 1.0 {
        t += 0.1;
        assert_eq!(ack_of(&mut b, t, &hb(seq)), AckStatus::OK);
        seq += 1;
    }
    let last = b.last_host_message_s().unwrap();
    assert_eq!(last, t);
    let mut trip_status = None;
    let mut now = t;
    while now < t + 1.0 && trip_status.is_none() {
        now += tick;
        let out = b.tick(now);
        trip_status = statuses(&out)
            .into_iter()
            .find(|s| s.flags.contains(StatusFlags::WATCHDOG_TRIPPED));
    }
    let s = trip_status.expect("watchdog tripped");
    let vented_at = b.vented_at_s().unwrap();
    assert!(vented_at - last >= 0.3 - 1e-9, "{}", vented_at - last);
    assert!(
        vented_at - last <= 0.3 + tick + 1e-9,
        "{}",
        vented_at - last
    );
    assert!(s.flags.contains(StatusFlags::SUPPLY_CLOSED));
    assert_eq!(s.vented_mask, 0x0F);
    assert_eq!(b.plant_command().vent_mask, 0xFF);
    // Samples go on, with FAULT set.
    let out = b.tick(now + 0.05);
    let samples: Vec<_> = out
        .iter()
        .filter_map(|m| match m {
            Message::Sample(s) => Some(*s),
            _ => None,
        })
        .collect();
    assert!(samples.len() >= 4);
    assert!(samples.iter().all(|s| {
        s.flags
            .contains(softworm_firmware_proto::SampleFlags::FAULT)
    }));
    // Set-points refused, no effect; the rest works.
    now += 0.06;
    assert_eq!(
        ack_of(&mut b, now, &set(100, 0, 50_000)),
        AckStatus::FAULTED
    );
    let sp = Message::SetPressures(SetPressures {
        seq: 101,
        setpoints: [
            Pressure::from_pa(50_000),
            Pressure::NONE,
            Pressure::NONE,
            Pressure::NONE,
        ],
    });
    assert_eq!(ack_of(&mut b, now, &sp), AckStatus::FAULTED);
    assert_eq!(b.plant_command().vent_mask, 0xFF);
    assert_eq!(ack_of(&mut b, now, &hb(102)), AckStatus::OK);
    // It does not trip again while tripped.
    let first = b.vented_at_s();
    b.tick(now + 1.0);
    assert_eq!(b.vented_at_s(), first);
    now += 1.0;
    let out = b.handle(now, &Message::ClearFaults(ClearFaults { seq: 103 }));
    assert_eq!(acks(&out)[0].status, AckStatus::OK);
    let s = statuses(&out);
    assert!(
        !s.last()
            .unwrap()
            .flags
            .contains(StatusFlags::WATCHDOG_TRIPPED)
    );
    assert_eq!(s.last().unwrap().vented_mask, 0x0F, "channels stay vented");
    assert_eq!(
        ack_of(&mut b, now + 0.001, &set(104, 0, 50_000)),
        AckStatus::OK
    );
    assert!(!b.plant_command().vented(0));
    assert_eq!(b.plant_command().setpoint_pa[0], 50_000.0);
    // ... and the re-armed watchdog trips again later.
    b.tick(now + 0.5);
    assert!(b.vented_at_s().unwrap() > first.unwrap());
    // Configure also clears a trip.
    assert_eq!(
        ack_of(&mut b, now + 0.6, &configure(105, 1, 100_000, 100)),
        AckStatus::OK
    );
    assert!(!b.status_flags().contains(StatusFlags::WATCHDOG_TRIPPED));
}

#[test]
fn setpoint_checks_and_nothing_rejected_reaches_the_plant() {
    let mut b = board();
    b.tick(0.0);
    assert_eq!(
        ack_of(&mut b, 0.001, &set(1, 0, 10_000)),
        AckStatus::NOT_CONFIGURED
    );
    assert_eq!(
        ack_of(&mut b, 0.002, &configure(2, 0, 100_000, 50)),
        AckStatus::OK
    );
    let t = 0.003;
    assert_eq!(
        ack_of(&mut b, t, &set(3, 0, 100_010)),
        AckStatus::OVER_LIMIT
    );
    assert_eq!(
        ack_of(&mut b, t, &set(4, 0, 250_000)),
        AckStatus::OVER_LIMIT
    );
    assert_eq!(ack_of(&mut b, t, &set(5, 0, -10)), AckStatus::OVER_LIMIT);
    assert_eq!(
        ack_of(&mut b, t, &set(6, 4, 10_000)),
        AckStatus::BAD_CHANNEL
    );
    assert_eq!(
        ack_of(&mut b, t, &set(7, 1, 10_000)),
        AckStatus::NOT_CONFIGURED
    );
    let none = Message::SetPressure(SetPressure {
        seq: 8,
        channel: 0,
        setpoint: Pressure::NONE,
    });
    assert_eq!(ack_of(&mut b, t, &none), AckStatus::BAD_VALUE);
    // SetPressures is all or nothing: channel 0 fine, channel 1 unconfigured.
    let sps = Message::SetPressures(SetPressures {
        seq: 9,
        setpoints: [
            Pressure::from_pa(50_000),
            Pressure::from_pa(1000),
            Pressure::NONE,
            Pressure::NONE,
        ],
    });
    assert_eq!(ack_of(&mut b, t, &sps), AckStatus::NOT_CONFIGURED);
    assert_eq!(b.plant_command().vent_mask, 0xFF);
    assert_eq!(b.plant_command().setpoint_pa, [0.0; 8]);
    // Nothing rejected got through: the plant stays at atmosphere.
    for i in 0..20 {
        ack_of(&mut b, t + 0.05 * f64::from(i), &hb(10 + i as u16));
    }
    assert!(
        b.plant()
            .truth()
            .segments
            .iter()
            .all(|s| s.manifold_pa.abs() < 1.0)
    );
    // Exactly at the limit is fine; it opens the supply.
    let t = 1.1;
    assert_eq!(ack_of(&mut b, t, &set(40, 0, 100_000)), AckStatus::OK);
    assert!(!b.status_flags().contains(StatusFlags::SUPPLY_CLOSED));
    assert_eq!(b.plant_command().setpoint_pa[0], 100_000.0);
    // Configure checks, in order.
    let bad_mode = Message::Configure(Configure {
        seq: 41,
        channel: 1,
        mode: ChannelMode::ValvePair,
        max_pressure: Pressure::from_pa(100_000),
        sample_rate_hz: 50,
    });
    assert_eq!(ack_of(&mut b, t, &bad_mode), AckStatus::WRONG_MODE);
    assert_eq!(
        ack_of(&mut b, t, &configure(42, 9, 100_000, 50)),
        AckStatus::BAD_CHANNEL
    );
    assert_eq!(
        ack_of(&mut b, t, &configure(43, 1, 0, 50)),
        AckStatus::BAD_VALUE
    );
    assert_eq!(
        ack_of(&mut b, t, &configure(44, 1, 310_000, 50)),
        AckStatus::OVER_LIMIT
    );
    assert_eq!(
        ack_of(&mut b, t, &configure(45, 1, 100_000, 1001)),
        AckStatus::BAD_VALUE
    );
    let valves = Message::SetValves(SetValves {
        seq: 46,
        channel: 0,
        inlet_duty: 10,
        exhaust_duty: 0,
    });
    assert_eq!(ack_of(&mut b, t, &valves), AckStatus::WRONG_MODE);
    // Vent: always ok; 0xFF closes the supply.
    let vent = Message::Vent(Vent {
        seq: 47,
        mask: 0x01,
    });
    assert_eq!(ack_of(&mut b, t, &vent), AckStatus::OK);
    assert!(b.plant_command().vented(0));
    assert!(!b.status_flags().contains(StatusFlags::SUPPLY_CLOSED));
    assert_eq!(
        ack_of(
            &mut b,
            t,
            &Message::Vent(Vent {
                seq: 48,
                mask: 0xFF
            })
        ),
        AckStatus::OK
    );
    assert!(b.status_flags().contains(StatusFlags::SUPPLY_CLOSED));
}

#[test]
fn samples_carry_increasing_seq_and_the_plants_pressures() {
    let mut b = board();
    b.tick(0.0);
    assert_eq!(
        ack_of(&mut b, 0.0, &configure(1, 0, 150_000, 200)),
        AckStatus::OK
    );
    assert_eq!(ack_of(&mut b, 0.0, &set(2, 0, 100_000)), AckStatus::OK);
    let mut samples = Vec::new();
    let mut seq = 3;
    let mut t: f64 = 0.0;
    let mut max_err: f64 = 0.0;
    while t < 1.5 {
        t += 1e-3;
        let out = if ((t * 1000.0).round() as u64).is_multiple_of(100) {
            seq += 1;
            b.handle(t, &hb(seq))
        } else {
            b.tick(t)
        };
        for m in out {
            if let Message::Sample(s) = m {
                let truth = b.plant().truth().segments[0].manifold_pa;
                let p = s.pressures[0].to_pa_f64().unwrap();
                max_err = max_err.max((p - truth).abs());
                samples.push(s);
            }
        }
    }
    assert!(
        samples.len() >= 299 && samples.len() <= 301,
        "{}",
        samples.len()
    );
    for w in samples.windows(2) {
        assert_eq!(w[1].seq, w[0].seq.wrapping_add(1));
        assert_eq!(w[1].board_time_us - w[0].board_time_us, 5000);
    }
    // The first sample (seq 0, t = 0) went out with the SetPressure's Ack.
    assert_eq!(samples[0].seq, 1);
    // Noise 0.3 kPa std, 0.1 kPa steps, readings up to 1 ms old while filling fast.
    assert!(max_err < 6_000.0, "{max_err}");
    let last = samples.last().unwrap();
    assert!(
        (last.pressures[0].to_pa_f64().unwrap() - 100e3).abs() < 2e3,
        "{last:?}"
    );
    assert!((last.supply.to_pa_f64().unwrap() - 200e3).abs() < 2e3);
    assert!(last.pressures[1].to_pa_f64().unwrap().abs() < 2e3);
    assert!(
        !last
            .flags
            .contains(softworm_firmware_proto::SampleFlags::FAULT)
    );
}

#[test]
fn bad_frames_are_counted_not_fatal() {
    let mut b = board();
    b.tick(0.0);
    ack_of(&mut b, 0.0, &configure(1, 0, 150_000, 0));
    let mut dec = SerialDecoder::new();
    let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
    let n = encode_serial(&hb(2), &mut buf).unwrap();
    let mut corrupt = buf[..n].to_vec();
    corrupt[3] ^= 0x40; // bad CRC
    let mut bytes = corrupt;
    bytes.extend_from_slice(&[0x55; 100]); // too long
    bytes.push(0);
    bytes.extend_from_slice(&[0x02, 0x01, 0x00]); // bad COBS / too short
    // Good CRC, unknown type 0x20: answered bad_message.
    let mut raw = [0x20u8, 0x09, 0x00, 0, 0];
    let crc = softworm_firmware_proto::crc16(&raw[..3]);
    raw[3..].copy_from_slice(&crc.to_le_bytes());
    let mut enc = [0u8; 16];
    let k = softworm_firmware_proto::cobs_encode(&raw, &mut enc).unwrap();
    bytes.extend_from_slice(&enc[..k]);
    bytes.push(0);
    // A board message (echo): counted, not answered.
    let n2 = encode_serial(
        &Message::Status(Status {
            seq: 0,
            flags: StatusFlags(0),
            vented_mask: 0,
            rx_dropped: 0,
        }),
        &mut buf,
    )
    .unwrap();
    bytes.extend_from_slice(&buf[..n2]);
    // Then a good heartbeat.
    let n3 = encode_serial(&hb(10), &mut buf).unwrap();
    bytes.extend_from_slice(&buf[..n3]);
    let mut out = Vec::new();
    let results: Vec<_> = dec.feed(&bytes).collect();
    for r in &results {
        out.extend(b.handle_serial(0.01, r));
    }
    let a = acks(&out);
    assert_eq!(a.len(), 2, "{a:?}");
    assert_eq!(
        (a[0].seq, a[0].acked_type, a[0].status),
        (9, 0x20, AckStatus::BAD_MESSAGE)
    );
    assert_eq!((a[1].seq, a[1].status), (10, AckStatus::OK));
    assert_eq!(b.rx_dropped(), 5);
    assert_eq!(b.last_host_message_s(), Some(0.01));
    let out = b.handle(0.02, &Message::GetStatus(GetStatus { seq: 11 }));
    assert_eq!(statuses(&out).last().unwrap().rx_dropped, 5);
}

#[test]
fn can_frames_for_this_node_only() {
    let node = NodeId::new(3).unwrap();
    let cfg = BoardConfig {
        node,
        ..BoardConfig::default()
    };
    let mut b = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
    b.tick(0.0);
    let frame = |m: &Message, n: u8| encode_can(m, NodeId::new(n).unwrap()).unwrap().as_slice()[0];
    // Other node: ignored, not counted.
    assert!(acks(&b.handle_can_frame(0.001, &frame(&hb(1), 4))).is_empty());
    // Board kind for our node (another board's Ack would not use our id, but still): ignored.
    let ack = Message::Ack(Ack {
        seq: 1,
        acked_type: 2,
        status: AckStatus::OK,
    });
    assert!(acks(&b.handle_can_frame(0.001, &frame(&ack, 3))).is_empty());
    assert_eq!(b.rx_dropped(), 0);
    let out = b.handle_can_frame(0.002, &frame(&configure(2, 0, 150_000, 100), 3));
    assert_eq!(acks(&out)[0].status, AckStatus::OK);
    // Wrong DLC with a readable seq: bad_message; DLC < 2: counted only.
    let short = CanFrame::new(0x023, &[7, 0, 1]).unwrap();
    let a = acks(&b.handle_can_frame(0.003, &short));
    assert_eq!(
        (a[0].seq, a[0].acked_type, a[0].status),
        (7, MsgType::Heartbeat.code(), AckStatus::BAD_MESSAGE)
    );
    assert!(acks(&b.handle_can_frame(0.003, &CanFrame::new(0x023, &[7]).unwrap())).is_empty());
    // Kind 0x07 (SetPressures) is not on CAN: unknown type.
    let a = acks(&b.handle_can_frame(0.003, &CanFrame::new(0x073, &[8, 0]).unwrap()));
    assert_eq!(a[0].status, AckStatus::BAD_MESSAGE);
    assert_eq!(b.rx_dropped(), 3);
}

#[test]
fn stuck_valve_trips_over_pressure_and_clear_faults_needs_the_pressure_back() {
    let faults = RigFaults {
        stuck_valve: Some(0),
        plant_fault_at_s: 0.05,
        ..RigFaults::default()
    };
    let mut b = VirtualBoard::paper_worm(BoardConfig::default(), &faults).unwrap();
    b.tick(0.0);
    assert_eq!(
        ack_of(&mut b, 0.0, &configure(1, 0, 120_000, 100)),
        AckStatus::OK
    );
    assert_eq!(ack_of(&mut b, 0.001, &set(2, 0, 110_000)), AckStatus::OK);
    let mut t: f64 = 0.001;
    let mut seq = 3;
    let mut tripped = None;
    while t < 3.0 && tripped.is_none() {
        t += 1e-3;
        let out = if ((t * 1000.0).round() as u64).is_multiple_of(50) {
            seq += 1;
            b.handle(t, &hb(seq))
        } else {
            b.tick(t)
        };
        tripped = statuses(&out)
            .into_iter()
            .find(|s| s.flags.contains(StatusFlags::OVER_PRESSURE));
    }
    let s = tripped.expect("over-pressure trip");
    assert_eq!(s.vented_mask, 0x0F);
    assert!(s.flags.contains(StatusFlags::SUPPLY_CLOSED));
    assert!(b.over_pressure_at_s().is_some());
    assert_eq!(ack_of(&mut b, t, &set(100, 0, 50_000)), AckStatus::FAULTED);
    // With the supply closed the stuck channel empties; then ClearFaults clears it.
    let mut now = t;
    for i in 0..40 {
        now += 0.05;
        ack_of(&mut b, now, &hb(200 + i));
    }
    assert!(b.plant().truth().segments[0].manifold_pa < 120e3);
    ack_of(&mut b, now, &Message::ClearFaults(ClearFaults { seq: 300 }));
    assert!(!b.status_flags().contains(StatusFlags::OVER_PRESSURE));
}
