//! Golden frames (`tests/golden.txt`), checked both ways, and quoted verbatim by README.md.
//!
//! To regenerate the byte columns after a deliberate protocol change (which needs a version
//! bump, see README.md), put `?` in them and run
//! `cargo test -p softworm-firmware-proto --test golden -- --ignored --nocapture regenerate`.

use std::collections::BTreeMap;

use softworm_firmware_proto::*;

const GOLDEN: &str = include_str!("golden.txt");
const README: &str = include_str!("../README.md");
const NODE: u8 = 3;

struct Line<'a> {
    name: &'a str,
    message: &'a str,
    serial: &'a str,
    can: &'a str,
    /// The checked CAN form of protocol 1.1 (README section 5.7); `-` where there is none.
    can_checked: &'a str,
}

fn lines() -> Vec<Line<'static>> {
    GOLDEN
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let cols: Vec<&str> = l.split(" | ").map(str::trim).collect();
            assert_eq!(cols.len(), 5, "golden line needs 5 columns: {l}");
            Line {
                name: cols[0],
                message: cols[1],
                serial: cols[2],
                can: cols[3],
                can_checked: cols[4],
            }
        })
        .collect()
}

fn int(s: &str) -> i64 {
    if let Some(hex) = s.strip_prefix("0x") {
        i64::from_str_radix(hex, 16).unwrap_or_else(|_| panic!("bad hex {s}"))
    } else {
        s.parse().unwrap_or_else(|_| panic!("bad integer {s}"))
    }
}

fn pressure(s: &str) -> Pressure {
    if s == "none" {
        return Pressure::NONE;
    }
    let pa = int(s);
    assert_eq!(pa % 10, 0, "pressure {s} is not a multiple of 10 Pa");
    let p = Pressure::from_pa(pa as i32);
    assert_eq!(p.to_pa(), Some(pa as i32), "pressure {s} out of range");
    p
}

fn pressures<const N: usize>(s: &str) -> [Pressure; N] {
    let v: Vec<Pressure> = s.split(',').map(pressure).collect();
    v.try_into().expect("wrong number of pressures")
}

fn status(s: &str) -> AckStatus {
    (0..=255u8)
        .map(AckStatus)
        .find(|st| st.name() == Some(s))
        .unwrap_or_else(|| AckStatus(int(s) as u8))
}

/// Parses `Type field=value ...`; every field must be given exactly once.
fn parse_message(text: &str) -> Message {
    let mut words = text.split_whitespace();
    let ty = words.next().expect("empty message");
    let mut fields: BTreeMap<&str, &str> = BTreeMap::new();
    for w in words {
        let (k, v) = w.split_once('=').unwrap_or_else(|| panic!("bad field {w}"));
        assert!(fields.insert(k, v).is_none(), "field {k} twice");
    }
    let mut take = |k: &str| -> &str {
        fields
            .remove(k)
            .unwrap_or_else(|| panic!("{ty}: missing {k}"))
    };
    let seq = int(take("seq")) as u16;
    let msg = match ty {
        "Vent" => Message::Vent(Vent {
            seq,
            mask: int(take("mask")) as u8,
        }),
        "Heartbeat" => Message::Heartbeat(Heartbeat {
            seq,
            counter: int(take("counter")) as u16,
        }),
        "Configure" => Message::Configure(Configure {
            seq,
            channel: int(take("channel")) as u8,
            mode: match take("mode") {
                "regulator" => ChannelMode::Regulator,
                "valve_pair" => ChannelMode::ValvePair,
                m => panic!("bad mode {m}"),
            },
            max_pressure: pressure(take("max_pressure")),
            sample_rate_hz: int(take("sample_rate_hz")) as u16,
        }),
        "SetPressure" => Message::SetPressure(SetPressure {
            seq,
            channel: int(take("channel")) as u8,
            setpoint: pressure(take("setpoint")),
        }),
        "SetPressures" => Message::SetPressures(SetPressures {
            seq,
            setpoints: pressures(take("setpoints")),
        }),
        "SetValves" => Message::SetValves(SetValves {
            seq,
            channel: int(take("channel")) as u8,
            inlet_duty: int(take("inlet_duty")) as u8,
            exhaust_duty: int(take("exhaust_duty")) as u8,
        }),
        "ClearFaults" => Message::ClearFaults(ClearFaults { seq }),
        "GetStatus" => Message::GetStatus(GetStatus { seq }),
        "GetVersion" => Message::GetVersion(GetVersion { seq }),
        "Sample" => Message::Sample(Sample {
            seq,
            board_time_us: int(take("board_time_us")) as u32,
            pressures: pressures(take("pressures")),
            supply: pressure(take("supply")),
            flags: SampleFlags(int(take("flags")) as u8),
        }),
        "Ack" => Message::Ack(Ack {
            seq,
            acked_type: int(take("acked_type")) as u8,
            status: status(take("status")),
        }),
        "Status" => Message::Status(Status {
            seq,
            flags: StatusFlags(int(take("flags")) as u16),
            vented_mask: int(take("vented_mask")) as u8,
            rx_dropped: int(take("rx_dropped")) as u16,
        }),
        "Version" => Message::Version(Version {
            seq,
            protocol_major: int(take("protocol_major")) as u8,
            protocol_minor: int(take("protocol_minor")) as u8,
            firmware_major: int(take("firmware_major")) as u8,
            firmware_minor: int(take("firmware_minor")) as u8,
            firmware_patch: int(take("firmware_patch")) as u8,
            channels: int(take("channels")) as u8,
        }),
        "GetCapabilities" => Message::GetCapabilities(GetCapabilities { seq }),
        "BoardCapabilities" => Message::BoardCapabilities(BoardCapabilities {
            seq,
            max_sample_rate_hz: int(take("max_sample_rate_hz")) as u16,
            vacuum_limit: pressure(take("vacuum_limit")),
            features: BoardFeatures(int(take("features")) as u8),
        }),
        "ChannelCapabilities" => Message::ChannelCapabilities(ChannelCapabilities {
            seq,
            channel: int(take("channel")) as u8,
            modes: ChannelModes(int(take("modes")) as u8),
            max_pressure: pressure(take("max_pressure")),
        }),
        "Reset" => Message::Reset(Reset {
            seq,
            key: int(take("key")) as u16,
        }),
        other => panic!("unknown message type {other}"),
    };
    assert!(fields.is_empty(), "{ty}: unknown fields {fields:?}");
    msg
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn unhex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap_or_else(|_| panic!("bad hex byte {b}")))
        .collect()
}

fn candump(f: &CanFrame) -> String {
    let data: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
    format!("{:03X}#{data}", f.id)
}

fn uncandump(s: &str) -> CanFrame {
    let (id, data) = s.split_once('#').expect("CAN frame needs ID#DATA");
    let id = u16::from_str_radix(id, 16).expect("bad CAN id");
    let data: Vec<u8> = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).expect("bad CAN data"))
        .collect();
    CanFrame::new(id, &data).expect("bad CAN frame")
}

fn serial_of(msg: &Message) -> String {
    let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
    let n = encode_serial(msg, &mut buf).unwrap();
    hex(&buf[..n])
}

fn can_of(msg: &Message) -> String {
    frames_text(encode_can(msg, NodeId::new(NODE).unwrap()))
}

fn can_checked_of(msg: &Message) -> String {
    frames_text(encode_can_checked(msg, NodeId::new(NODE).unwrap()))
}

fn frames_text(r: Result<CanFrames, EncodeError>) -> String {
    match r {
        Ok(frames) => frames
            .as_slice()
            .iter()
            .map(candump)
            .collect::<Vec<_>>()
            .join(" "),
        Err(EncodeError::NotOnCan { .. } | EncodeError::NoCheckedForm { .. }) => "-".into(),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn golden_file_covers_every_message_type() {
    let mut seen: Vec<MsgType> = lines()
        .iter()
        .map(|l| parse_message(l.message).msg_type())
        .collect();
    seen.sort();
    seen.dedup();
    let expected: Vec<MsgType> = MsgType::ALL
        .into_iter()
        .filter(|t| t.serial_payload_len().is_some())
        .collect();
    assert_eq!(seen, expected);
}

#[test]
fn encoding_matches_golden_bytes() {
    for l in lines() {
        let msg = parse_message(l.message);
        assert_eq!(serial_of(&msg), l.serial, "serial frame of {}", l.name);
        assert_eq!(can_of(&msg), l.can, "CAN frames of {}", l.name);
        assert_eq!(
            can_checked_of(&msg),
            l.can_checked,
            "checked CAN frames of {}",
            l.name
        );
    }
}

#[test]
fn golden_bytes_decode_to_the_message() {
    for l in lines() {
        let msg = parse_message(l.message);
        let bytes = unhex(l.serial);
        assert_eq!(decode_serial_frame(&bytes), Ok(msg), "{}", l.name);
        let mut decoder = SerialDecoder::new();
        let out: Vec<_> = decoder.feed(&bytes).collect();
        assert_eq!(out, [Ok(msg)], "{} through the stream decoder", l.name);

        if l.can == "-" {
            continue;
        }
        let mut can = CanDecoder::new();
        let mut got = Vec::new();
        for f in l.can.split_whitespace().map(uncandump) {
            let (node, _) = decode_can(&f).unwrap();
            assert_eq!(node.get(), NODE, "{}", l.name);
            if let Some(m) = can.push(&f).unwrap() {
                got.push(m);
            }
        }
        assert_eq!(
            got,
            [(NodeId::new(NODE).unwrap(), msg)],
            "{} over CAN",
            l.name
        );

        if l.can_checked == "-" {
            continue;
        }
        for policy in [CheckPolicy::Either, CheckPolicy::Required] {
            let mut can = CanDecoder::with_policy(policy);
            let mut got = Vec::new();
            for f in l.can_checked.split_whitespace().map(uncandump) {
                if let Some(m) = can.push(&f).unwrap() {
                    got.push(m);
                }
            }
            assert_eq!(
                got,
                [(NodeId::new(NODE).unwrap(), msg)],
                "{} over CAN, checked, {policy:?}",
                l.name
            );
        }
        // Every bit of every checked frame matters: one flipped bit never decodes to
        // the message (it is rejected, or decodes to nothing, or to a part of nothing).
        let frames: Vec<CanFrame> = l.can_checked.split_whitespace().map(uncandump).collect();
        for (i, f) in frames.iter().enumerate() {
            // 11 identifier bits, then the data bits.
            for bit in 0..(11 + usize::from(f.len) * 8) {
                let mut bad = frames.clone();
                if bit < 11 {
                    bad[i].id ^= 1 << bit;
                } else {
                    bad[i].data[(bit - 11) / 8] ^= 1 << ((bit - 11) % 8);
                }
                let mut can = CanDecoder::with_policy(CheckPolicy::Required);
                let got: Vec<_> = bad
                    .iter()
                    .filter_map(|f| can.push(f).ok().flatten())
                    .collect();
                assert!(
                    got.is_empty(),
                    "{}: bit {bit} of frame {i} flipped still decodes: {got:?}",
                    l.name
                );
            }
        }
    }
}

#[test]
fn readme_quotes_the_golden_bytes() {
    // The README may wrap lines differently; compare with runs of whitespace collapsed.
    let readme = README.split_whitespace().collect::<Vec<_>>().join(" ");
    for l in lines() {
        assert!(
            readme.contains(l.serial),
            "README.md lacks the serial frame of {}: {}",
            l.name,
            l.serial
        );
        assert!(
            readme.contains(l.message),
            "README.md lacks the message of {}: {}",
            l.name,
            l.message
        );
        for col in [l.can, l.can_checked] {
            if col == "-" {
                continue;
            }
            for f in col.split_whitespace() {
                assert!(
                    readme.contains(f),
                    "README.md lacks CAN frame {f} of {}",
                    l.name
                );
            }
        }
    }
}

#[test]
fn readme_states_the_constants() {
    let rows = [
        ("HEARTBEAT_PERIOD_MS", HEARTBEAT_PERIOD_MS),
        ("WATCHDOG_TIMEOUT_MS", WATCHDOG_TIMEOUT_MS),
        ("BOARD_ACK_DEADLINE_MS", BOARD_ACK_DEADLINE_MS),
        ("ACK_TIMEOUT_MS", ACK_TIMEOUT_MS),
        ("ACK_RETRIES", u32::from(ACK_RETRIES)),
        ("STATUS_PERIOD_MS", STATUS_PERIOD_MS),
        ("OVER_PRESSURE_TRIP_PERCENT", OVER_PRESSURE_TRIP_PERCENT),
        ("OVER_PRESSURE_TRIP_MS", OVER_PRESSURE_TRIP_MS),
        ("MAX_SAMPLE_RATE_HZ", u32::from(MAX_SAMPLE_RATE_HZ)),
    ];
    for (name, value) in rows {
        let row = format!("| `{name}` | {value} |");
        assert!(README.contains(&row), "README.md lacks the row {row}");
    }
    let version = format!("protocol **{PROTOCOL_VERSION_MAJOR}.{PROTOCOL_VERSION_MINOR}**");
    assert!(README.contains(&version), "README.md lacks {version}");
    assert!(README.contains(&format!("{CRC16_CHECK:#06X}")));
    assert!(README.contains(&format!("**`{CRC8_CHECK:#04X}`**")));
    assert!(README.contains(&format!("`{RESET_KEY:#06X}`")));
    assert!(README.contains(&format!("{SERIAL_MAX_ENCODED} encoded bytes")));
    // The type table has a row for every code.
    for t in MsgType::ALL {
        let code = format!("| `{:#04X}` |", t.code());
        assert!(
            README.contains(&code),
            "README.md lacks the type row of {t:?}"
        );
    }
}

#[test]
#[ignore = "prints golden.txt with the byte columns recomputed"]
fn regenerate() {
    for l in GOLDEN.lines() {
        if l.trim().is_empty() || l.starts_with('#') {
            println!("{l}");
            continue;
        }
        let cols: Vec<&str> = l.split(" | ").map(str::trim).collect();
        let msg = parse_message(cols[1]);
        println!(
            "{} | {} | {} | {} | {}",
            cols[0],
            cols[1],
            serial_of(&msg),
            can_of(&msg),
            can_checked_of(&msg)
        );
    }
}
