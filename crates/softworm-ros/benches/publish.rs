//! What the node spends per publishing tick before DDS: a snapshot from the runtime, turned
//! into the ROS messages and their CDR bytes (pressures at 100 Hz, state at 50 Hz,
//! diagnostics at 1 Hz), on the simulated worm while it is configured.

use criterion::{Criterion, criterion_main};
use softworm_config::Scenario;
use softworm_ros::translate::{self, RecordingInfo};
use softworm_runtime::*;
use std::hint::black_box;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let sc = Scenario::paper_worm();
    let rt = Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: 1000.0,
            speed: 1.0,
            realtime: RealtimePolicy::OFF,
            recorder: None,
            autostart: false,
            supervision: Default::default(),
            test_hooks: Default::default(),
        },
        Box::new(SimBackend::new(sc.plant.clone())),
    )
    .expect("runtime starts");
    let h = rt.handle();
    let r = h
        .request_blocking(
            Request::Lifecycle(Transition::Configure),
            Duration::from_secs(10),
        )
        .expect("the loop answers");
    assert!(r.ok, "{r:?}");
    let names = translate::segment_names(&h.snapshot());
    let rec = RecordingInfo::default();

    c.bench_function("snapshot from the runtime", |b| {
        b.iter(|| black_box(h.snapshot()))
    });
    let s = h.snapshot();
    c.bench_function("pressure tick: 8 FluidPressure messages as CDR", |b| {
        b.iter(|| {
            for (p, sp) in translate::pressures(black_box(&s), &names) {
                black_box(softworm_record::encode(&p).unwrap());
                black_box(softworm_record::encode(&sp).unwrap());
            }
        })
    });
    c.bench_function("state tick: WormState as CDR", |b| {
        b.iter(|| {
            black_box(
                softworm_record::encode(&translate::worm_state(black_box(&s), &names, "wormd"))
                    .unwrap(),
            )
        })
    });
    c.bench_function("diagnostics tick: DiagnosticArray as CDR", |b| {
        b.iter(|| {
            black_box(
                softworm_record::encode(&translate::diagnostics(
                    black_box(&s),
                    "wormd",
                    &rec,
                    &Default::default(),
                ))
                .unwrap(),
            )
        })
    });
    rt.shutdown();
}

// criterion_group! makes an undocumented public function.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(publish, super::bench);
}
use group::publish;
criterion_main!(publish);
