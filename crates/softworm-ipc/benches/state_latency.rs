//! iceoryx2 state latency at the control rate: from the control loop's snapshot (its
//! `unix_ns`) to a subscriber holding it, with the runtime at 1 kHz on the simulated worm and
//! the surface publishing each iteration. The subscriber spins (no sleep) so the number is the
//! path's, not a poll interval's. Criterion reports the mean latency per state (median and
//! range over samples); the p50/p99 of all states seen are printed at the end.

use criterion::{Criterion, criterion_main};
use softworm_ipc::{Client, IpcOptions, IpcServer};
use softworm_runtime::{RealtimePolicy, Runtime, RuntimeConfig, SimBackend};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn bench(c: &mut Criterion) {
    let sc = softworm_config::Scenario::paper_worm();
    let rt = Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: 1000.0,
            speed: 1.0,
            realtime: RealtimePolicy::OFF,
            recorder: None,
            autostart: true,
            supervision: Default::default(),
            test_hooks: Default::default(),
        },
        Box::new(SimBackend::new(sc.plant.clone())),
    )
    .expect("runtime");
    let prefix = format!("swbench-{}", std::process::id());
    let mut o = IpcOptions::new(
        sc.segments.iter().map(|s| s.max_pressure_pa).collect(),
        (0.0, 0.4),
    );
    o.prefix = prefix.clone();
    let server = IpcServer::start(rt.handle(), o).expect("ipc server");
    let mut client = Client::connect(&prefix).expect("client");
    client
        .next_state(Duration::from_secs(2))
        .expect("a first state");
    let mut all = Vec::new();
    let mut g = c.benchmark_group("ipc");
    g.sample_size(20).measurement_time(Duration::from_secs(6));
    g.bench_function("state latency at 1 kHz (snapshot -> subscriber)", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut last = client.latest().map_or(0, |s| s.sequence);
            for _ in 0..iters {
                let s = loop {
                    if let Some(s) = client.latest()
                        && s.sequence != last
                    {
                        break s;
                    }
                    std::hint::spin_loop();
                };
                let lat = Duration::from_nanos(unix_ns().saturating_sub(s.unix_ns));
                last = s.sequence;
                all.push(lat.as_secs_f64() * 1e6);
                total += lat;
            }
            total
        })
    });
    g.finish();
    all.sort_by(f64::total_cmp);
    let q = |p: f64| all[((all.len() - 1) as f64 * p).round() as usize];
    eprintln!(
        "state latency over {} states: p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        all.len(),
        q(0.5),
        q(0.99),
        all[all.len() - 1]
    );
    server.stop();
    rt.shutdown();
}

// The macro generates an undocumented function.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
