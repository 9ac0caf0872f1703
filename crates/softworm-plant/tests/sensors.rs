//! Sensors (sampling, noise, quantisation, sensor faults) and determinism.

mod common;

use common::*;
use softworm_hal::{PressureRig, Sample};
use softworm_plant::{FaultKind, FaultSpec, Plant, PlantConfig, Truth};

const KPA: f64 = 1e3;

/// Polls every 2 ms (the default sample period) for `secs`; returns every sample.
fn collect(p: &mut Plant, secs: f64) -> Vec<Sample> {
    let mut out = Vec::new();
    let n = (secs / 2e-3).round() as usize;
    for _ in 0..n {
        p.advance(2e-3);
        out.push(p.poll().unwrap().expect("one sample per period"));
    }
    out
}

#[test]
fn samples_come_at_the_configured_rate_with_consecutive_seq() {
    let mut p = plant(PlantConfig::paper_worm());
    let first = p.poll().unwrap().expect("a sample at t = 0");
    assert_eq!((first.seq, first.time_s), (0, 0.0));
    assert!(p.poll().unwrap().is_none(), "each sample is returned once");
    let s = collect(&mut p, 1.0);
    assert_eq!(s.len(), 500);
    for (i, x) in s.iter().enumerate() {
        assert_eq!(x.seq as usize, i + 1);
        assert!((x.time_s - (i + 1) as f64 * 2e-3).abs() < 1e-9);
        assert!(x.time_s <= p.time_s() + 1e-12);
    }
    // Polling less often than the rate: the newest sample, with a gap in seq.
    p.advance(10e-3);
    let x = p.poll().unwrap().unwrap();
    assert_eq!(x.seq, 505);
    assert!(p.poll().unwrap().is_none());
    // Four channels, a supply reading, no contact at rest.
    assert!(x.pressure_pa[..4].iter().all(Option::is_some));
    assert!(x.pressure_pa[4..].iter().all(Option::is_none));
    assert!(x.supply_pa.is_some());
    assert!(!x.tip_contact);
}

#[test]
fn noise_has_the_configured_std_and_readings_are_quantised() {
    let cfg = PlantConfig::paper_worm();
    let (sigma, q) = (cfg.sensor.noise_pa, cfg.sensor.quantum_pa);
    let mut p = plant(cfg);
    // Hold one channel at a pressure so that a non-zero level is checked too.
    p.send(&command(&[(EXTENDER, 50.0 * KPA)])).unwrap();
    p.advance(1.5);
    let samples = collect(&mut p, 4.0);
    let truth = p.truth().segments[EXTENDER].manifold_pa;
    assert!((truth - 50.0 * KPA).abs() < 100.0);
    let mut errs = Vec::new();
    for s in &samples {
        for (ch, v) in s.pressure_pa[..4].iter().enumerate() {
            let v = v.unwrap();
            let k = v / q;
            assert!((k - k.round()).abs() < 1e-9, "{v} is not a multiple of {q}");
            let level = if ch == EXTENDER { truth } else { 0.0 };
            errs.push(v - level);
        }
        let sup = s.supply_pa.unwrap();
        assert!(((sup / q) - (sup / q).round()).abs() < 1e-9);
        errs.push(sup - 200.0 * KPA);
    }
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // Quantisation adds q^2/12 to the variance.
    let expected = (sigma * sigma + q * q / 12.0).sqrt();
    assert!(
        (std - expected).abs() < 0.15 * expected,
        "std {std} Pa, expected {expected}"
    );
    assert!(mean.abs() < 4.0 * expected / n.sqrt(), "mean error {mean}");
}

#[test]
fn noise_free_sensor_reads_the_manifold_exactly() {
    let mut cfg = PlantConfig::paper_worm();
    cfg.sensor.noise_pa = 0.0;
    cfg.sensor.quantum_pa = 0.0;
    cfg.sensor.supply_sensor = false;
    let mut p = plant(cfg);
    p.send(&command(&[(REAR, 90.0 * KPA)])).unwrap();
    p.advance(0.05);
    let s = p.poll().unwrap().unwrap();
    // Mid-fill the manifold differs from the cavity; the sensor reads the manifold.
    let t = &p.truth().segments[REAR];
    assert_eq!(s.pressure_pa[REAR], Some(t.manifold_pa));
    assert!(t.manifold_pa > t.cavity_pa + 10.0 * KPA);
    assert_eq!(s.supply_pa, None);
}

#[test]
fn dropout_gives_none_on_that_channel_only() {
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(FaultSpec {
        at_time_s: 0.5,
        channel: FRONT,
        kind: FaultKind::SensorDropout,
    });
    let mut p = plant(cfg);
    let before = collect(&mut p, 0.498);
    assert!(before.iter().all(|s| s.pressure_pa[FRONT].is_some()));
    let after = collect(&mut p, 0.5);
    for s in &after {
        assert_eq!(s.pressure_pa[FRONT], None);
        for ch in [REAR, EXTENDER, TWISTER] {
            assert!(s.pressure_pa[ch].is_some());
        }
    }
}

#[test]
fn freeze_repeats_the_last_value_while_the_pressure_changes() {
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(FaultSpec {
        at_time_s: 0.2,
        channel: REAR,
        kind: FaultKind::SensorFreeze,
    });
    let mut p = plant(cfg);
    let before = collect(&mut p, 0.2);
    let last = before.last().unwrap().pressure_pa[REAR].unwrap();
    p.send(&command(&[(REAR, 100.0 * KPA)])).unwrap();
    let after = collect(&mut p, 1.0);
    assert!(p.truth().segments[REAR].manifold_pa > 90.0 * KPA);
    for s in &after {
        assert_eq!(s.pressure_pa[REAR], Some(last));
    }
    // The other channels keep their noise.
    let ext: Vec<f64> = after
        .iter()
        .map(|s| s.pressure_pa[EXTENDER].unwrap())
        .collect();
    assert!(ext.iter().any(|&v| v != ext[0]));
}

/// A gauge frozen before its first reading is frozen, not silent: it repeats its first
/// reading (it gave None before, which the gait reported as a dropout nobody injected).
#[test]
fn a_gauge_frozen_from_the_start_repeats_its_first_reading() {
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(FaultSpec {
        at_time_s: 0.0,
        channel: REAR,
        kind: FaultKind::SensorFreeze,
    });
    let mut p = plant(cfg);
    p.send(&command(&[(REAR, 100.0 * KPA)])).unwrap();
    let s = collect(&mut p, 0.5);
    let first = s[0].pressure_pa[REAR].expect("a frozen gauge still reads");
    assert!(s.iter().all(|x| x.pressure_pa[REAR] == Some(first)));
    assert!(p.truth().segments[REAR].manifold_pa > 50.0 * KPA);
}

/// A busy run: gait-like commands, faults, partial steps; returns the truth after every
/// step and every sample.
fn busy_run(seed: u64) -> (Vec<Truth>, Vec<Sample>) {
    let mut cfg = PlantConfig::paper_worm();
    cfg.seed = seed;
    cfg.faults = vec![
        FaultSpec {
            at_time_s: 0.7,
            channel: TWISTER,
            kind: FaultKind::Leak {
                conductance_m3_per_s_pa: 1e-11,
            },
        },
        FaultSpec {
            at_time_s: 1.1,
            channel: EXTENDER,
            kind: FaultKind::SensorFreeze,
        },
    ];
    let mut p = plant(cfg);
    let mut truths = Vec::new();
    let mut samples = Vec::new();
    let phases: [&[(usize, f64)]; 4] = [
        &[(REAR, 110e3), (TWISTER, 30e3)],
        &[(REAR, 110e3), (EXTENDER, 100e3), (TWISTER, 30e3)],
        &[(REAR, 110e3), (EXTENDER, 100e3), (FRONT, 110e3)],
        &[(FRONT, 110e3)],
    ];
    for (i, ph) in phases.iter().cycle().take(8).enumerate() {
        p.send(&command(ph)).unwrap();
        for k in 0..300 {
            // Uneven steps, as a real control loop would make.
            p.advance(if (k + i) % 3 == 0 { 0.7e-3 } else { 1.3e-3 });
            truths.push(p.truth().clone());
            if let Some(s) = p.poll().unwrap() {
                samples.push(s);
            }
        }
    }
    (truths, samples)
}

fn sample_bits(s: &[Sample]) -> Vec<u64> {
    s.iter()
        .flat_map(|x| {
            let mut v = vec![x.time_s.to_bits(), x.seq as u64, x.tip_contact as u64];
            v.extend(
                x.pressure_pa
                    .iter()
                    .map(|p| p.map_or(u64::MAX, f64::to_bits)),
            );
            v.push(x.supply_pa.map_or(u64::MAX, f64::to_bits));
            v
        })
        .collect()
}

#[test]
fn same_seed_gives_the_same_run_bit_for_bit() {
    let (ta, sa) = busy_run(7);
    let (tb, sb) = busy_run(7);
    assert_eq!(ta.len(), tb.len());
    // Debug formatting of f64 round-trips, so equal strings mean equal bits.
    for (a, b) in ta.iter().zip(&tb) {
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }
    assert!(!sa.is_empty());
    assert_eq!(sample_bits(&sa), sample_bits(&sb));
    // The run did something.
    let last = ta.last().unwrap();
    assert!(last.rear_m > ta[0].rear_m + 5e-3);
}

#[test]
fn another_seed_changes_the_samples_but_not_the_physics() {
    let (ta, sa) = busy_run(7);
    let (tb, sb) = busy_run(8);
    for (a, b) in ta.iter().zip(&tb) {
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }
    assert_eq!(sa.len(), sb.len());
    let differ = sa
        .iter()
        .zip(&sb)
        .filter(|(a, b)| a.pressure_pa != b.pressure_pa)
        .count();
    assert!(
        differ > sa.len() / 2,
        "only {differ} of {} differ",
        sa.len()
    );
}
