//! Speed of the reduced model: the controller's budget per step.

use criterion::{Criterion, criterion_main};
use softworm_model::design::{Bound, DesignQuery, Goal, Quantity, search};
use softworm_model::{
    Actuator, ActuatorParams, Characteristic, Ends, Geometry, Numerics, SolveError, Target, Tube,
};
use std::hint::black_box;

fn anchor() -> ActuatorParams {
    let g = Geometry::worm_section(20e-3);
    let mut p = ActuatorParams::with_kevlar(g, &[70.0, -70.0]);
    p.tube = Some(Tube {
        inner_radius_m: 6.5e-3,
    });
    p
}

/// All model benchmarks.
fn benches(c: &mut Criterion) {
    let twister = Actuator::new(
        ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[10.0]),
        Numerics::default(),
    )
    .unwrap();
    // A control step moves the pressure by a little: warm start from 1 kPa below.
    let warm = twister.solve(40e3).unwrap().state;
    c.bench_function("forward solve, warm-started (+1 kPa)", |b| {
        b.iter(|| {
            twister
                .solve_from(black_box(&warm), black_box(41e3))
                .unwrap()
        })
    });
    let pressures: Vec<f64> = (0..10).map(|i| i as f64 * 62e3 / 9.0).collect();
    let mut out = vec![Err(SolveError::NotConverged { pressure_pa: 0.0 }); 10];
    c.bench_function("sweep 0-62 kPa, 10 points, from rest", |b| {
        b.iter(|| twister.sweep_into(black_box(&pressures), &mut out))
    });
    let slack = Actuator::new(
        with_slack(twister.params().clone(), 0.01),
        Numerics::default(),
    )
    .unwrap();
    c.bench_function(
        "sweep 0-62 kPa, 10 points, from rest, 1 % fiber slack",
        |b| b.iter(|| slack.sweep_into(black_box(&pressures), &mut out)),
    );
    let ch = Characteristic::new(twister.clone(), 100e3).unwrap();
    c.bench_function("inverse: twist angle", |b| {
        b.iter(|| {
            ch.inverse(black_box(Target::TwistAngleRad(-1.2)), 100e3)
                .unwrap()
        })
    });
    let anchor =
        Characteristic::new(Actuator::new(anchor(), Numerics::default()).unwrap(), 200e3).unwrap();
    c.bench_function("inverse: anchoring force (in contact)", |b| {
        b.iter(|| {
            anchor
                .inverse(
                    black_box(Target::AnchoringForceN {
                        force_n: 2.0,
                        friction_coefficient: 0.5,
                    }),
                    200e3,
                )
                .unwrap()
        })
    });
    c.bench_function("characteristic table (64 intervals)", |b| {
        b.iter(|| Characteristic::new(black_box(twister.clone()), 100e3).unwrap())
    });
    let mut g = c.benchmark_group("design");
    g.sample_size(10);
    g.bench_function("two families, 1-deg grid (16,471 designs)", |b| {
        let q = DesignQuery {
            template: ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[0.0]),
            families: 2,
            angle_step_deg: 1.0,
            pressure_pa: 62e3,
            goal: Goal::Maximize(Quantity::AbsTwist),
            bounds: vec![Bound {
                quantity: Quantity::RadialChange,
                min: 0.0,
                max: 0.02,
            }],
            top: 10,
            numerics: Numerics::default(),
            threads: 0,
        };
        b.iter(|| search(&q, &|_| {}).unwrap())
    });
    g.finish();
    resolved(c);
}

/// The model resolved along the segment (plugged ends): the worm's 25 mm anchor in its
/// 13 mm tube.
fn resolved(c: &mut Criterion) {
    let plugged = |n: usize| {
        let mut p = ActuatorParams::with_kevlar(Geometry::worm_section(25e-3), &[70.0, -70.0])
            .with_ends(Ends::Plugged);
        p.tube = Some(Tube {
            inner_radius_m: 6.5e-3,
        });
        Actuator::new(
            p,
            Numerics {
                segment_elements: n,
                ..Numerics::default()
            },
        )
        .unwrap()
    };
    let mut g = c.benchmark_group("resolved");
    for n in [12, 24, 48] {
        let act = plugged(n);
        let free = act.solve(80e3).unwrap().state;
        g.bench_function(format!("warm solve +1 kPa, free, {n} elements"), |b| {
            b.iter(|| act.solve_from(black_box(&free), black_box(81e3)).unwrap())
        });
        let touching = act.solve(110e3).unwrap().state;
        g.bench_function(
            format!("warm solve +1 kPa, in contact, {n} elements"),
            |b| {
                b.iter(|| {
                    act.solve_from(black_box(&touching), black_box(111e3))
                        .unwrap()
                })
            },
        );
    }
    let act = plugged(24);
    let pressures: Vec<f64> = (0..=12).map(|i| i as f64 * 120e3 / 12.0).collect();
    let mut out = vec![Err(SolveError::NotConverged { pressure_pa: 0.0 }); pressures.len()];
    g.sample_size(20);
    g.bench_function("sweep 0-120 kPa, 12 steps, from rest, 24 elements", |b| {
        b.iter(|| act.sweep_into(black_box(&pressures), &mut out))
    });
    // The same sweep with 1 % fiber slack (the fibers engage late: a sharper path).
    let slack = Actuator::new(with_slack(act.params().clone(), 0.01), *act.numerics()).unwrap();
    g.bench_function(
        "sweep 0-120 kPa, 12 steps, from rest, 24 elements, 1 % fiber slack",
        |b| b.iter(|| slack.sweep_into(black_box(&pressures), &mut out)),
    );
    g.finish();
}

fn with_slack(mut p: ActuatorParams, slack: f64) -> ActuatorParams {
    p.effects.fiber_slack_strain = slack;
    p
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(model, super::benches);
}
use group::model;
criterion_main!(model);
