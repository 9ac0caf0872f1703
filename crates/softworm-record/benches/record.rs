//! What recording costs: one FluidPressure's CDR encoding; one worm frame (4 segments:
//! measured and commanded pressure, stage) into an in-memory MCAP with zstd chunks, without
//! and with the live flush interval; one second of the 1 kHz live stream (its time is the
//! CPU share of recording it); recovering a killed recording; and reading a recording back
//! into one segment's calibration samples (`read`), whole and killed.

use criterion::{BatchSize, Criterion, Throughput, criterion_main};
use softworm_record::{
    FileSummary, FluidPressure, Header, LIVE_FLUSH_INTERVAL_NS, Recorder, RotatingRecorder,
    RotationPolicy, Time, WormFrame, WormRecorder, encode, read, recover, topics,
};
use std::hint::black_box;
use std::io::Cursor;

const NAMES: [&str; 4] = ["rear anchor", "extender", "front anchor", "twister"];
/// Messages per live frame: measured and commanded pressure of 4 segments.
const MESSAGES_PER_FRAME: u64 = 8;

fn frame(rec: &mut WormRecorder<Recorder<Cursor<Vec<u8>>>>, t: u64) {
    let p = (t % 1_000_000_000) as f64 * 1e-4;
    rec.write(&WormFrame {
        geometry: None,
        time_ns: t,
        measured_pa: &[Some(p), Some(p + 1.0), Some(p + 2.0), Some(p + 3.0)],
        commanded_pa: &[p, p, 0.0, p],
        cavity_pa: None,
        positions_m: None,
        stage: "extend",
        tip_contact: None,
    })
    .unwrap()
}

fn live_recorder() -> WormRecorder<Recorder<Cursor<Vec<u8>>>> {
    WormRecorder::new(Cursor::new(Vec::new()), &NAMES, Default::default())
        .unwrap()
        .with_flush_interval(Some(LIVE_FLUSH_INTERVAL_NS))
}

/// `seconds` of the 1 kHz stream, flushed, finished.
fn stream(seconds: u64) -> Vec<u8> {
    let mut rec = live_recorder();
    for i in 0..seconds * 1000 {
        let t = i * 1_000_000;
        frame(&mut rec, t);
        rec.flush_if_due(t).unwrap();
    }
    rec.finish("{}").unwrap().into_inner()
}

/// `seconds` of the 1 kHz stream with a 50 Hz tracker on every segment (as `drive
/// --transport sim` records it, less the simulation truth), finished.
fn tracked_stream(seconds: u64) -> Vec<u8> {
    let mut rec = live_recorder();
    let geometry = [Some([1.01, 1.05, -0.3]); 4];
    for i in 0..seconds * 1000 {
        let t = i * 1_000_000;
        let p = (i % 3000) as f64 * 40.0;
        rec.write(&WormFrame {
            geometry: (i % 20 == 0).then_some(&geometry[..]),
            time_ns: t,
            measured_pa: &[Some(p), Some(p + 1.0), Some(p + 2.0), Some(p + 3.0)],
            commanded_pa: &[p, p, 0.0, p],
            cavity_pa: None,
            positions_m: None,
            stage: "manual",
            tip_contact: None,
        })
        .unwrap();
        rec.flush_if_due(t).unwrap();
    }
    rec.finish("{}").unwrap().into_inner()
}

/// What `recover` sees after a kill: no data end, no summary, no footer, a torn last
/// chunk. A finished 10 s recording cut at 90 % of its bytes is that.
fn killed_recording() -> Vec<u8> {
    let full = stream(10);
    full[..full.len() * 9 / 10].to_vec()
}

/// One second of the same stream (8 FluidPressure per 1 ms) through a [`RotatingRecorder`]
/// over in-memory files of about 100 kB (so it rotates once or twice); returns the files.
fn rotating_second() -> Vec<FileSummary> {
    let policy = RotationPolicy {
        max_bytes: Some(100_000),
        max_duration_ns: None,
    };
    let factory = |_i: u32| Ok(Cursor::new(Vec::with_capacity(200_000)));
    let mut rec = RotatingRecorder::new(factory, policy, Some(LIVE_FLUSH_INTERVAL_NS)).unwrap();
    let mut channels = Vec::new();
    for name in NAMES {
        for what in [topics::PRESSURE, topics::SETPOINT] {
            let ch = rec
                .channel::<FluidPressure>(&topics::segment(name, what))
                .unwrap();
            channels.push((name, ch));
        }
    }
    for i in 0..1000u64 {
        let t = i * 1_000_000;
        for (k, (name, ch)) in channels.iter().enumerate() {
            let msg = FluidPressure {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: name.to_string(),
                },
                fluid_pressure: (t % 1_000_000_000) as f64 * 1e-4 + k as f64,
                variance: 0.0,
            };
            rec.write(*ch, t, &msg).unwrap();
        }
        rec.flush_if_due(t).unwrap();
    }
    rec.finish().unwrap()
}

fn bench(c: &mut Criterion) {
    let msg = FluidPressure {
        header: Header {
            stamp: Time::from_nanos(1_234_567_890),
            frame_id: "rear anchor".into(),
        },
        fluid_pressure: 97_493.2,
        variance: 0.0,
    };
    c.bench_function("encode FluidPressure (CDR)", |b| {
        b.iter(|| encode(black_box(&msg)).unwrap())
    });

    let bytes_per_second = stream(1).len() as u64;
    let mut g = c.benchmark_group("live frame (4 segments, 8 messages)");
    g.throughput(Throughput::Elements(MESSAGES_PER_FRAME));
    g.bench_function("no flushing", |b| {
        let mut rec =
            WormRecorder::new(Cursor::new(Vec::new()), &NAMES, Default::default()).unwrap();
        let mut t = 0u64;
        b.iter(|| {
            t += 1_000_000;
            frame(&mut rec, t)
        });
        black_box(rec.finish("{}").unwrap());
    });
    g.bench_function("flushing every 0.9 s of 1 kHz stamps", |b| {
        let mut rec = live_recorder();
        let mut t = 0u64;
        b.iter(|| {
            t += 1_000_000;
            frame(&mut rec, t);
            rec.flush_if_due(t).unwrap()
        });
        black_box(rec.finish("{}").unwrap());
    });
    g.finish();

    let mut g = c.benchmark_group("one second of the 1 kHz live stream");
    g.throughput(Throughput::Bytes(bytes_per_second));
    g.sample_size(30);
    g.bench_function("1000 frames, flushed, finished", |b| {
        b.iter(|| black_box(stream(1)))
    });
    g.bench_function(
        "RotatingRecorder: 8000 FluidPressure, flushed, files of 100 kB",
        |b| b.iter(|| black_box(rotating_second())),
    );
    g.finish();

    let killed = killed_recording();
    let mut g = c.benchmark_group("recover");
    g.throughput(Throughput::Bytes(killed.len() as u64));
    g.sample_size(20);
    g.bench_function(
        "a killed recording (10 s of the live stream cut at 90 %)",
        |b| {
            b.iter_batched(
                || Cursor::new(Vec::with_capacity(killed.len())),
                |out| recover(&killed[..], out).unwrap(),
                BatchSize::SmallInput,
            )
        },
    );
    g.finish();

    let tracked = tracked_stream(30);
    let cut = &tracked[..tracked.len() * 9 / 10];
    let mut g = c.benchmark_group("read back: 30 s of 1 kHz, 4 segments, 50 Hz tracker");
    g.throughput(Throughput::Bytes(tracked.len() as u64));
    g.sample_size(10);
    g.bench_function("read_scalars (one segment's topics) + its samples", |b| {
        b.iter(|| {
            let r = read::read_scalars(&[&tracked], &|t| t.starts_with("/softworm/rear_anchor/"))
                .unwrap();
            black_box(r.segment_samples("rear anchor").unwrap())
        })
    });
    g.bench_function("the same cut at 90 % (recovered first)", |b| {
        b.iter(|| {
            let r =
                read::read_scalars(&[cut], &|t| t.starts_with("/softworm/rear_anchor/")).unwrap();
            black_box(r.segment_samples("rear anchor").unwrap())
        })
    });
    g.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(record, super::bench);
}
use group::record;
criterion_main!(record);
