//! Message builders and reply filters shared by the virtual board's tests.

#![allow(dead_code)]

use softworm_firmware_proto::{
    Ack, AckStatus, ChannelMode, Configure, Heartbeat, Message, Pressure, SetPressure, Status,
};
use softworm_rig::VirtualBoard;

pub fn configure(seq: u16, channel: u8, max_pa: i32, rate: u16) -> Message {
    Message::Configure(Configure {
        seq,
        channel,
        mode: ChannelMode::Regulator,
        max_pressure: Pressure::from_pa(max_pa),
        sample_rate_hz: rate,
    })
}

pub fn set(seq: u16, channel: u8, pa: i32) -> Message {
    Message::SetPressure(SetPressure {
        seq,
        channel,
        setpoint: Pressure::from_pa(pa),
    })
}

pub fn hb(seq: u16) -> Message {
    Message::Heartbeat(Heartbeat { seq, counter: seq })
}

pub fn acks(out: &[Message]) -> Vec<Ack> {
    out.iter()
        .filter_map(|m| match m {
            Message::Ack(a) => Some(*a),
            _ => None,
        })
        .collect()
}

pub fn statuses(out: &[Message]) -> Vec<Status> {
    out.iter()
        .filter_map(|m| match m {
            Message::Status(s) => Some(*s),
            _ => None,
        })
        .collect()
}

/// The one Ack of `msg` handled at `t`, checked for seq and type.
pub fn ack_of(b: &mut VirtualBoard, t: f64, msg: &Message) -> AckStatus {
    let a = acks(&b.handle(t, msg));
    assert_eq!(a.len(), 1, "{msg:?}");
    assert_eq!(a[0].seq, msg.seq());
    assert_eq!(a[0].acked_type, msg.msg_type().code());
    a[0].status
}
