//! Cost of one controller step: the steady case, and the step where the prong tips meet the
//! plate (the most model work any step does: one forward solve and one inverse).

use criterion::{Criterion, criterion_main};
#[path = "../tests/common/mod.rs"]
mod common;

use softworm_control::{Controller, GaitConfig, Request, Role, Stage};
use softworm_hal::{MAX_CHANNELS, Sample};
use std::hint::black_box;

fn sample(t: f64, p: [f64; 4], contact: bool) -> Sample {
    let mut pressure_pa = [None; MAX_CHANNELS];
    for i in 0..4 {
        pressure_pa[i] = Some(p[i]);
    }
    Sample {
        time_s: t,
        seq: (t * 1e3) as u32,
        pressure_pa,
        supply_pa: Some(200e3),
        tip_contact: contact,
        travel_m: None,
    }
}

/// All controller benchmarks.
fn benches(c: &mut Criterion) {
    let mut ctl = Controller::new(&common::segments(6.5e-3), GaitConfig::default());
    ctl.request(Request::Start, 0.0);
    let mut t = 0.0;
    c.bench_function("controller step (steady, 1 kHz)", |b| {
        b.iter(|| {
            t += 1e-3;
            // Small alternating offsets so the sensor never looks frozen.
            let j = if ((t * 1e3) as u64).is_multiple_of(2) {
                10.0
            } else {
                -10.0
            };
            black_box(ctl.step(
                t,
                Some(&sample(t, [1e3 + j, 1e3 - j, 1e3 + j, 1e3 - j], false)),
            ))
        })
    });
    // Drive a controller to the extend phase, then time the step on which contact arrives.
    let mut base = Controller::new(&common::segments(6.5e-3), GaitConfig::default());
    base.request(Request::Start, 0.0);
    let plan = *base.plan().unwrap();
    let mut p = [0.0; 4];
    let mut t = 0.0;
    while base.stage() != Stage::Crawl(2) {
        t += 1e-3;
        for (i, r) in Role::ALL.iter().enumerate() {
            p[i] = base.commanded_pa(*r)
                + if ((t * 1e3) as u64).is_multiple_of(2) {
                    20.0
                } else {
                    -20.0
                };
        }
        base.step(t, Some(&sample(t, p, false)));
    }
    p[1] = plan.extend_pa * 0.5;
    c.bench_function(
        "controller step (tips touch the plate: plans the push)",
        |b| {
            b.iter_batched(
                || base.clone(),
                |mut ctl| black_box(ctl.step(t + 1e-3, Some(&sample(t + 1e-3, p, true)))),
                criterion::BatchSize::SmallInput,
            )
        },
    );
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(controller, super::benches);
}
use group::controller;
criterion_main!(controller);
