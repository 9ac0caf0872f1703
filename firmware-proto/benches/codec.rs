//! Encode and decode time per frame, both encodings.
//!
//! `cargo bench -p softworm-firmware-proto --bench codec`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_main};
use softworm_firmware_proto::*;

fn set_pressure() -> Message {
    Message::SetPressure(SetPressure {
        seq: 0x0102,
        channel: 1,
        setpoint: Pressure::from_pa(25_000),
    })
}

fn sample() -> Message {
    Message::Sample(Sample {
        seq: 0x00FF,
        board_time_us: 0x1234_5678,
        pressures: [
            Pressure::from_pa(25_000),
            Pressure::NONE,
            Pressure::ZERO,
            Pressure::from_pa(-1_230),
        ],
        supply: Pressure::from_pa(300_000),
        flags: SampleFlags::TIP_CONTACT,
    })
}

fn serial(c: &mut Criterion) {
    let mut g = c.benchmark_group("serial");
    g.throughput(Throughput::Elements(1));
    for (name, msg) in [("set_pressure", set_pressure()), ("sample", sample())] {
        g.bench_function(format!("encode/{name}"), |b| {
            let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
            b.iter(|| encode_serial(black_box(&msg), &mut buf).unwrap())
        });
        let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
        let n = encode_serial(&msg, &mut buf).unwrap();
        let frame = buf[..n].to_vec();
        g.bench_function(format!("decode_frame/{name}"), |b| {
            b.iter(|| decode_serial_frame(black_box(&frame)).unwrap())
        });
        g.bench_function(format!("stream_decode/{name}"), |b| {
            let mut d = SerialDecoder::new();
            b.iter(|| d.feed(black_box(&frame)).next().unwrap().unwrap())
        });
    }
    g.finish();
}

fn can(c: &mut Criterion) {
    let node = NodeId::new(3).unwrap();
    let mut g = c.benchmark_group("can");
    for (name, msg) in [("set_pressure", set_pressure()), ("sample", sample())] {
        let frames = encode_can(&msg, node).unwrap();
        g.throughput(Throughput::Elements(frames.len() as u64));
        g.bench_function(format!("encode/{name}"), |b| {
            b.iter(|| encode_can(black_box(&msg), node).unwrap())
        });
        g.bench_function(format!("decode/{name}"), |b| {
            b.iter(|| {
                for f in &frames {
                    black_box(decode_can(black_box(f)).unwrap());
                }
            })
        });
        g.bench_function(format!("decoder/{name}"), |b| {
            let mut d = CanDecoder::new();
            b.iter(|| {
                let mut out = None;
                for f in &frames {
                    out = out.or(d.push(black_box(f)).unwrap());
                }
                out.unwrap()
            })
        });
    }
    g.finish();
}

/// The checked CAN form of protocol 1.1: what the CRC-8 costs on each side.
fn can_checked(c: &mut Criterion) {
    let node = NodeId::new(3).unwrap();
    let mut g = c.benchmark_group("can_checked");
    for (name, msg) in [("set_pressure", set_pressure()), ("sample", sample())] {
        let frames = encode_can_checked(&msg, node).unwrap();
        g.throughput(Throughput::Elements(frames.len() as u64));
        g.bench_function(format!("encode/{name}"), |b| {
            b.iter(|| encode_can_checked(black_box(&msg), node).unwrap())
        });
        g.bench_function(format!("decoder_required/{name}"), |b| {
            let mut d = CanDecoder::with_policy(CheckPolicy::Required);
            b.iter(|| {
                let mut out = None;
                for f in &frames {
                    out = out.or(d.push(black_box(f)).unwrap());
                }
                out.unwrap()
            })
        });
    }
    g.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(codec, super::serial, super::can, super::can_checked);
}
use group::codec;
criterion_main!(codec);
