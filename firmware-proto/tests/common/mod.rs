//! Proptest strategies shared by the integration tests.
#![allow(dead_code)]

use proptest::prelude::*;
use softworm_firmware_proto::*;

/// Any pressure, `NONE` included.
pub fn pressure() -> impl Strategy<Value = Pressure> {
    prop_oneof![
        any::<i16>().prop_map(Pressure::from_raw),
        Just(Pressure::NONE),
        Just(Pressure::MIN),
        Just(Pressure::MAX),
        Just(Pressure::ZERO),
    ]
}

pub fn pressures() -> impl Strategy<Value = [Pressure; CHANNELS]> {
    [pressure(), pressure(), pressure(), pressure()]
}

pub fn mode() -> impl Strategy<Value = ChannelMode> {
    prop_oneof![Just(ChannelMode::Regulator), Just(ChannelMode::ValvePair)]
}

pub fn sample() -> impl Strategy<Value = Sample> {
    (
        any::<u16>(),
        any::<u32>(),
        pressures(),
        pressure(),
        any::<u8>(),
    )
        .prop_map(|(seq, board_time_us, pressures, supply, flags)| Sample {
            seq,
            board_time_us,
            pressures,
            supply,
            flags: SampleFlags(flags),
        })
}

/// Any message of protocol 1.1, every field over its whole range.
pub fn message() -> impl Strategy<Value = Message> {
    let seq = any::<u16>;
    prop_oneof![
        (seq(), any::<u8>(), mode(), pressure(), any::<u16>()).prop_map(
            |(seq, channel, mode, max_pressure, sample_rate_hz)| Configure {
                seq,
                channel,
                mode,
                max_pressure,
                sample_rate_hz
            }
            .into()
        ),
        (seq(), any::<u8>(), pressure()).prop_map(|(seq, channel, setpoint)| SetPressure {
            seq,
            channel,
            setpoint
        }
        .into()),
        (seq(), pressures()).prop_map(|(seq, setpoints)| SetPressures { seq, setpoints }.into()),
        (seq(), any::<u8>(), any::<u8>(), any::<u8>()).prop_map(
            |(seq, channel, inlet_duty, exhaust_duty)| SetValves {
                seq,
                channel,
                inlet_duty,
                exhaust_duty
            }
            .into()
        ),
        (seq(), any::<u8>()).prop_map(|(seq, mask)| Vent { seq, mask }.into()),
        (seq(), any::<u16>()).prop_map(|(seq, counter)| Heartbeat { seq, counter }.into()),
        seq().prop_map(|seq| ClearFaults { seq }.into()),
        seq().prop_map(|seq| GetStatus { seq }.into()),
        seq().prop_map(|seq| GetVersion { seq }.into()),
        sample().prop_map(Message::from),
        (seq(), any::<u8>(), any::<u8>()).prop_map(|(seq, acked_type, status)| Ack {
            seq,
            acked_type,
            status: AckStatus(status)
        }
        .into()),
        (seq(), any::<u16>(), any::<u8>(), any::<u16>()).prop_map(
            |(seq, flags, vented_mask, rx_dropped)| Status {
                seq,
                flags: StatusFlags(flags),
                vented_mask,
                rx_dropped
            }
            .into()
        ),
        (seq(), any::<[u8; 6]>()).prop_map(|(seq, v)| Version {
            seq,
            protocol_major: v[0],
            protocol_minor: v[1],
            firmware_major: v[2],
            firmware_minor: v[3],
            firmware_patch: v[4],
            channels: v[5],
        }
        .into()),
        seq().prop_map(|seq| GetCapabilities { seq }.into()),
        (seq(), any::<u16>(), pressure(), any::<u8>()).prop_map(
            |(seq, max_sample_rate_hz, vacuum_limit, features)| BoardCapabilities {
                seq,
                max_sample_rate_hz,
                vacuum_limit,
                features: BoardFeatures(features)
            }
            .into()
        ),
        (seq(), any::<u8>(), any::<u8>(), pressure()).prop_map(
            |(seq, channel, modes, max_pressure)| ChannelCapabilities {
                seq,
                channel,
                modes: ChannelModes(modes),
                max_pressure
            }
            .into()
        ),
        (seq(), any::<u16>()).prop_map(|(seq, key)| Reset { seq, key }.into()),
    ]
}

/// The wire bytes of `msg` (COBS frame and delimiter).
pub fn serial(msg: &Message) -> Vec<u8> {
    let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
    let n = encode_serial(msg, &mut buf).expect("encode");
    buf[..n].to_vec()
}

/// The wire bytes of all `msgs`, one after another, and where each frame starts.
pub fn stream(msgs: &[Message]) -> (Vec<u8>, Vec<usize>) {
    let mut bytes = Vec::new();
    let mut starts = Vec::new();
    for m in msgs {
        starts.push(bytes.len());
        bytes.extend(serial(m));
    }
    (bytes, starts)
}
