//! The plant's hidden truth: every time-dependent effect of `softworm_model::Effects` acts
//! in the simulated plant, each in the expected direction, and a nominal plant is unchanged.

mod common;

use common::{EXTENDER, REAR, TWISTER, command, hold, plant, run_with};
use softworm_hal::PressureRig;
use softworm_model::{Actuator, Effects, FitParameter, Numerics};
use softworm_plant::{Plant, PlantConfig, SegmentTruth};

/// FNV-1a over the bits of everything a run shows: the truth every 10 ms and every polled
/// sample's readings.
fn fingerprint(cfg: PlantConfig) -> u64 {
    let mut p = plant(cfg);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f64| {
        for b in x.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    let script: [&[(usize, f64)]; 4] = [
        &[(REAR, 110e3)],
        &[(REAR, 110e3), (EXTENDER, 100e3)],
        &[(EXTENDER, 60e3), (TWISTER, 62.5e3)],
        &[],
    ];
    for setpoints in script {
        p.send(&command(setpoints)).unwrap();
        for k in 0..800 {
            p.advance(1e-3);
            if k % 10 == 0 {
                let t = p.truth();
                eat(t.time_s);
                eat(t.tip_m);
                eat(t.rear_m);
                for s in &t.segments {
                    eat(s.cavity_pa);
                    eat(s.manifold_pa);
                    eat(s.length_m);
                    eat(s.outer_diameter_m);
                    eat(s.twist_angle_rad);
                    eat(s.contact_force_n);
                }
            }
            if let Some(s) = p.poll().unwrap() {
                for x in s.pressure_pa.iter().flatten() {
                    eat(*x);
                }
            }
        }
    }
    h
}

/// The fingerprint of the run above on the plant as it was before any time-dependent
/// effect could act (commit 6981022): a plant with no hidden truth must not change. Taken
/// again once, when the resolved solver's arithmetic was reordered for speed (closed-form
/// element, `V^T D V` band factor): its results moved by rounding only (the default tube
/// run's report agrees to 1e-15, its times, cycles and slips exactly).
const NOMINAL_FINGERPRINT: u64 = 0x443b_79e1_25ee_7fb8;

#[test]
fn the_nominal_plant_is_unchanged_bit_for_bit() {
    assert_eq!(
        fingerprint(PlantConfig::paper_worm()),
        NOMINAL_FINGERPRINT,
        "the nominal plant's run changed"
    );
}

fn with_truth(segment: usize, e: Effects) -> PlantConfig {
    let mut cfg = PlantConfig::paper_worm();
    cfg.segments[segment].actuator.effects = e;
    cfg
}

/// Holds `setpoints` for `secs`, recording segment `seg`'s truth every 1 ms.
fn trace(p: &mut Plant, setpoints: &[(usize, f64)], secs: f64, seg: usize) -> Vec<SegmentTruth> {
    p.send(&command(setpoints)).unwrap();
    let mut out = Vec::new();
    run_with(p, secs, |p| out.push(p.truth().segments[seg].clone()));
    out
}

#[test]
fn a_pneumatic_lag_slows_the_actuator_behind_the_same_measured_pressure() {
    let lag = Effects {
        lag_time_s: 0.5,
        ..Effects::default()
    };
    let mut nominal = plant(PlantConfig::paper_worm());
    let mut lagged = plant(with_truth(EXTENDER, lag));
    let a = trace(&mut nominal, &[(EXTENDER, 100e3)], 4.0, EXTENDER);
    let b = trace(&mut lagged, &[(EXTENDER, 100e3)], 4.0, EXTENDER);
    // 0.4 s in: the nominal cavity is nearly full, the lagged one far behind.
    assert!(a[400].cavity_pa > 95e3, "{}", a[400].cavity_pa);
    assert!(
        b[400].cavity_pa < 0.7 * a[400].cavity_pa,
        "{}",
        b[400].cavity_pa
    );
    assert!(b[400].length_m < a[400].length_m - 2e-3);
    // The manifold (what the sensor reads) is at the set-point in both well before.
    assert!(
        (b[300].manifold_pa - 100e3).abs() < 2e3,
        "{}",
        b[300].manifold_pa
    );
    // One lag later it has caught up by 1 - 1/e of the remainder, and by 4 s it is there.
    assert!(b[1000].cavity_pa > 0.75 * 100e3 && b[1000].cavity_pa < 0.95 * 100e3);
    assert!((b[3999].cavity_pa - a[3999].cavity_pa).abs() < 1e3);
    // Venting lags too.
    let a = trace(&mut nominal, &[], 1.0, EXTENDER);
    let b = trace(&mut lagged, &[], 1.0, EXTENDER);
    assert!(b[300].cavity_pa > a[300].cavity_pa + 20e3);
}

#[test]
fn a_leak_drains_the_wall_during_a_hold_and_a_new_command_refills_it() {
    let k = 0.05;
    let leak = Effects {
        leak_rate_per_s: k,
        ..Effects::default()
    };
    let mut nominal = plant(PlantConfig::paper_worm());
    let mut leaky = plant(with_truth(REAR, leak));
    let a = trace(&mut nominal, &[(REAR, 110e3)], 6.0, REAR);
    let b = trace(&mut leaky, &[(REAR, 110e3)], 6.0, REAR);
    // The regulator keeps the cavity and the manifold where they were ...
    assert!((b[5999].cavity_pa - a[5999].cavity_pa).abs() < 1.0);
    // ... but the wall has lost gas since the command: about exp(-k t) of it is left.
    let left = b[5999].wall_load_pa / b[5999].cavity_pa;
    assert!((left - (-k * 6.0f64).exp()).abs() < 0.02, "{left}");
    assert!(b[5999].contact_force_n < a[5999].contact_force_n - 0.5);
    assert_eq!(a[5999].wall_load_pa, a[5999].cavity_pa);
    // A new set-point refills it.
    let b = trace(&mut leaky, &[(REAR, 120e3)], 0.001, REAR);
    assert!((b[0].wall_load_pa - b[0].cavity_pa).abs() < 50.0);
}

#[test]
fn hysteresis_creeps_during_a_hold_and_recovers_after_unloading() {
    let g = 0.2;
    let relax = Effects {
        relaxation_fraction: g,
        relaxation_time_s: 0.5,
        ..Effects::default()
    };
    let mut nominal = plant(PlantConfig::paper_worm());
    let mut visco = plant(with_truth(EXTENDER, relax));
    let a = trace(&mut nominal, &[(EXTENDER, 60e3)], 5.0, EXTENDER);
    let b = trace(&mut visco, &[(EXTENDER, 60e3)], 5.0, EXTENDER);
    // Right after filling, close to the instantaneous response; long after, the relaxed
    // one (load p / (1 - g)): the segment has crept longer.
    let creep_early = b[500].free_length_m - a[500].free_length_m;
    let creep_late = b[4999].free_length_m - a[4999].free_length_m;
    assert!(creep_late > 1e-3, "{creep_late}");
    assert!(creep_early < 0.7 * creep_late, "{creep_early} {creep_late}");
    assert!((b[4999].wall_load_pa - b[4999].cavity_pa / (1.0 - g)).abs() < 200.0);
    // Vented, it stays longer for a while (loading and unloading differ).
    let a = trace(&mut nominal, &[], 1.0, EXTENDER);
    let b = trace(&mut visco, &[], 1.0, EXTENDER);
    assert!(a[999].cavity_pa < 1e3 && b[999].cavity_pa < 1e3);
    assert!(b[200].free_length_m > a[200].free_length_m + 0.5e-3);
    assert!(b[999].free_length_m > a[999].free_length_m + 0.1e-3);
    assert!(b[999].free_length_m < b[200].free_length_m);
}

#[test]
fn modulus_drift_softens_the_wall_over_the_plants_time() {
    let drift = Effects {
        modulus_drift_per_s: -0.01,
        ..Effects::default()
    };
    let mut nominal = plant(PlantConfig::paper_worm());
    let mut drifting = plant(with_truth(EXTENDER, drift));
    let a = trace(&mut nominal, &[(EXTENDER, 60e3)], 10.0, EXTENDER);
    let b = trace(&mut drifting, &[(EXTENDER, 60e3)], 10.0, EXTENDER);
    // Early on the two agree; after 10 s the modulus is 0.9 and the extender longer,
    // as the exact model of a 10 % softer segment says.
    assert!((b[200].free_length_m - a[200].free_length_m).abs() < 0.1e-3);
    let last = &b[9999];
    assert!((last.modulus_scale - 0.9).abs() < 1e-9);
    let mut softer = PlantConfig::paper_worm().actuator_in_tube(EXTENDER);
    let mu = softer.get(FitParameter::ShearModulusPa);
    softer = softer.with(FitParameter::ShearModulusPa, 0.9 * mu);
    let exact = Actuator::new(softer, Numerics::default())
        .unwrap()
        .solve(last.cavity_pa)
        .unwrap();
    let l0 = PlantConfig::paper_worm().segments[EXTENDER]
        .actuator
        .geometry
        .length_m;
    assert!(last.free_length_m > a[9999].free_length_m + 0.5e-3);
    assert!(
        (last.free_length_m - exact.axial_stretch * l0).abs() < 2e-4,
        "{} vs {}",
        last.free_length_m,
        exact.axial_stretch * l0
    );
}

#[test]
fn a_sensor_offset_shifts_the_reading_not_the_cavity() {
    let off = Effects {
        sensor_offset_pa: 8e3,
        ..Effects::default()
    };
    let mut p = plant(with_truth(REAR, off));
    hold(&mut p, &[(REAR, 100e3)], 2.0);
    let reading = p.poll().unwrap().unwrap().pressure_pa[REAR].unwrap();
    assert!((reading - 108e3).abs() < 1.5e3, "{reading}");
    // The regulator holds the manifold itself at the set-point.
    assert!((p.truth().segments[REAR].cavity_pa - 100e3).abs() < 1e3);
}

#[test]
fn a_free_bench_segment_never_touches_the_tube() {
    let cfg = PlantConfig::paper_worm();
    let bench = cfg.bench(REAR).unwrap();
    let mut p = plant(bench);
    hold(&mut p, &[(0, 150e3)], 2.0);
    let s = &p.truth().segments[0];
    assert!(!s.gripping && s.contact_force_n == 0.0);
    assert!(
        s.outer_diameter_m > 2.0 * cfg.route.inner_radius_m,
        "{}",
        s.outer_diameter_m
    );
    assert!(cfg.bench(4).is_none());
}
