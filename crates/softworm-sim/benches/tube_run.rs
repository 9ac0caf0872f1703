//! The default tube run end to end: plant + controller at 1 kHz. Divide the simulated time
//! (printed once) by the measured wall time for the real-time factor.

use criterion::{Criterion, criterion_main};
use softworm_sim::{Scenario, run};
use std::hint::black_box;

/// All tube-run benchmarks.
fn benches(c: &mut Criterion) {
    let sc = Scenario::paper_worm();
    let once = run(&sc, &mut |_, _| {}).unwrap();
    eprintln!(
        "default tube run: {:.1} s simulated, inserted: {}, {} cycles",
        once.report.sim_time_s, once.report.peg_inserted, once.report.cycles
    );
    let mut g = c.benchmark_group("tube run");
    g.sample_size(10);
    // The model's tables are kept by content after the first build (as in any process that
    // runs more than once: sweeps, the limit search, a daemon's replanning).
    g.bench_function("default worm, default tube, 1 kHz control", |b| {
        b.iter(|| run(black_box(&sc), &mut |_, _| {}).unwrap())
    });
    // A process's first run: every table built (single thread).
    g.bench_function(
        "default worm, default tube, 1 kHz control, tables built",
        |b| {
            b.iter(|| {
                softworm_model::Characteristic::clear_shared();
                run(black_box(&sc), &mut |_, _| {}).unwrap()
            })
        },
    );
    g.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(tube_run, super::benches);
}
use group::tube_run;
criterion_main!(tube_run);
