//! What recording costs: one FluidPressure's CDR encoding, and one worm frame (4 segments:
//! measured and commanded pressure, stage) into an in-memory MCAP with zstd chunks.

use criterion::{Criterion, criterion_main};
use softworm_record::{FluidPressure, Header, Time, WormFrame, WormRecorder, encode};
use std::hint::black_box;
use std::io::Cursor;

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

    let names = ["rear anchor", "extender", "front anchor", "twister"];
    c.bench_function("record one live worm frame (4 segments, 8 messages)", |b| {
        let mut rec =
            WormRecorder::new(Cursor::new(Vec::new()), &names, Default::default()).unwrap();
        let mut t = 0u64;
        b.iter(|| {
            t += 2_000_000;
            let p = (t % 1_000_000_000) as f64 * 1e-4;
            rec.write(&WormFrame {
                time_ns: t,
                measured_pa: &[Some(p), Some(p + 1.0), None, Some(p + 3.0)],
                commanded_pa: &[p, p, 0.0, p],
                cavity_pa: None,
                positions_m: None,
                stage: "extend",
                tip_contact: None,
            })
            .unwrap()
        });
        black_box(rec.finish("{}").unwrap());
    });
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(record, super::bench);
}
use group::record;
criterion_main!(record);
