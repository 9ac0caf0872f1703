//! The whole analysis of a generated folder: every candidate fitted, and models of several
//! effects where the data call for them.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use softworm_calibrate::calibrate;
use softworm_calibrate::synth::{Protocol, SynthNoise, generate};
use softworm_formats::parse_actuator;
use softworm_model::Effects;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("calibrate");
    g.sample_size(10);
    for (name, text, max_kpa) in [
        (
            "paper-30",
            include_str!("../../../config/actuators/paper-alpha-30.toml"),
            50.0,
        ),
        (
            "anchor",
            include_str!("../../../config/actuators/worm-rear-anchor.toml"),
            110.0,
        ),
    ] {
        let declared = parse_actuator(text).unwrap().params;
        let hysteresis = Effects {
            relaxation_fraction: 0.15,
            relaxation_time_s: 1.5,
            ..Effects::default()
        };
        // A static truth makes the static candidates (which rebuild the model's table at
        // every evaluation) iterate longest.
        let slack = Effects {
            fiber_slack_strain: 0.01,
            ..Effects::default()
        };
        // Two effects at once: the search goes on to models of two and three effects.
        let pair = Effects {
            sensor_offset_pa: 3e3,
            lag_time_s: 0.6,
            ..Effects::default()
        };
        for (hz, cycles, truth, label) in [
            (20.0, 4, hysteresis, ""),
            (75.0, 4, hysteresis, ""),
            (75.0, 4, slack, ", 1 % fiber slack"),
            (75.0, 4, pair, ", gauge offset + lag"),
        ] {
            let protocol = Protocol {
                sample_hz: hz,
                cycles,
                ..Protocol::stepped(max_kpa * 1e3)
            };
            let samples =
                generate(&declared, &truth, &protocol, &SynthNoise::default(), 1).unwrap();
            let id = format!("{name}/{}-samples{label}", samples.len());
            g.bench_function(id, |b| {
                b.iter(|| {
                    calibrate(black_box(&declared), black_box(&samples), &mut |_| {}).unwrap()
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
