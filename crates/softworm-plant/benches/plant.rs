//! Speed of the simulated plant: wall time per simulated millisecond of the default worm.

use criterion::{Criterion, criterion_main};
use softworm_hal::{Command, PressureRig};
use softworm_plant::{Plant, PlantConfig};
use std::hint::black_box;

/// Every channel pressurised or venting: the costliest steady workload.
fn holding() -> Plant {
    let mut plant = Plant::new(PlantConfig::paper_worm()).expect("default worm builds");
    let mut cmd = Command {
        setpoint_pa: [0.0; 8],
        vent_mask: 0,
    };
    cmd.setpoint_pa[..4].copy_from_slice(&[110e3, 100e3, 110e3, 40e3]);
    plant.send(&cmd).unwrap();
    plant.advance(1.0);
    plant
}

/// One gait cycle of the paper's sequence, 0.4 s per phase, repeated forever.
fn gait_command(t_s: f64) -> Command {
    let phase = ((t_s / 0.4) as usize) % 4;
    let mut cmd = Command {
        setpoint_pa: [0.0; 8],
        vent_mask: 0,
    };
    cmd.setpoint_pa[..4].copy_from_slice(&[110e3, 100e3, 110e3, 0.0]);
    cmd.vent_mask = match phase {
        0 => 0b1110, // rear anchor
        1 => 0b1100, // + extender
        2 => 0b1000, // + front anchor
        _ => 0b1011, // front anchor holds, rear and extender vent
    };
    cmd
}

/// All plant benchmarks.
fn benches(c: &mut Criterion) {
    let mut plant = holding();
    c.bench_function("advance(1 ms), all channels holding", |b| {
        b.iter(|| {
            plant.advance(black_box(1e-3));
            black_box(plant.poll().unwrap())
        })
    });

    // Crawl from the start; once the prongs reach the plate (about 30 cycles, 48 s),
    // start over, so the measurement is of crawling rather than of pushing on the plate.
    let fresh = Plant::new(PlantConfig::paper_worm()).expect("default worm builds");
    let mut plant = fresh.clone();
    c.bench_function("advance(1 ms), walking gait", |b| {
        b.iter(|| {
            if plant.truth().tip_contact {
                plant = fresh.clone();
            }
            let cmd = gait_command(plant.time_s());
            plant.send(&cmd).unwrap();
            plant.advance(black_box(1e-3));
            black_box(plant.poll().unwrap())
        })
    });

    c.bench_function("Plant::new(paper_worm)", |b| {
        b.iter(|| Plant::new(black_box(PlantConfig::paper_worm())).unwrap())
    });
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(plant, super::benches);
}
use group::plant;
criterion_main!(plant);
