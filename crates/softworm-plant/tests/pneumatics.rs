//! Pneumatic behaviour of one channel: regulator, valve pair, vent, and the pneumatic
//! faults.

mod common;

use common::*;
use softworm_hal::PressureRig;
use softworm_plant::{
    DM3_PER_S_BAR, FaultKind, FaultSpec, PlantConfig, ValveConfig, iso6358_mass_flow_kg_per_s,
};

const KPA: f64 = 1e3;

#[test]
fn iso6358_flow_is_choked_below_b_and_antisymmetric() {
    let (c, b, t) = (5e-10, 0.3, 293.15);
    let choked = iso6358_mass_flow_kg_per_s(c, b, 3e5, 0.5e5, t);
    assert!((choked - c * 3e5 * 1.185).abs() < 1e-15);
    // Same up-stream pressure, any down-stream below b * p1: same flow.
    assert_eq!(choked, iso6358_mass_flow_kg_per_s(c, b, 3e5, 0.89e5, t));
    // Sub-sonic: less, and zero at equal pressures.
    let sub = iso6358_mass_flow_kg_per_s(c, b, 3e5, 2.5e5, t);
    assert!(sub > 0.0 && sub < choked);
    let r: f64 = 2.5 / 3.0;
    let phi = (1.0 - ((r - b) / (1.0 - b)).powi(2)).sqrt();
    assert!((sub - choked * phi).abs() < 1e-15);
    assert_eq!(iso6358_mass_flow_kg_per_s(c, b, 2e5, 2e5, t), 0.0);
    assert_eq!(sub, -iso6358_mass_flow_kg_per_s(c, b, 2.5e5, 3e5, t));
    // Hotter gas: less mass flow, by sqrt(T0/T).
    let hot = iso6358_mass_flow_kg_per_s(c, b, 3e5, 0.5e5, 2.0 * t);
    assert!((hot - choked / 2f64.sqrt()).abs() < 1e-15);
}

#[test]
fn regulator_fills_to_its_setpoint_and_the_cavity_lags_the_manifold() {
    let mut p = plant(PlantConfig::paper_worm());
    p.send(&command(&[(EXTENDER, 80.0 * KPA)])).unwrap();
    let mut max_lag: f64 = 0.0;
    let mut cavity_led = false;
    run_with(&mut p, 1.5, |p| {
        let s = &p.truth().segments[EXTENDER];
        max_lag = max_lag.max(s.manifold_pa - s.cavity_pa);
        cavity_led |= s.cavity_pa > s.manifold_pa + 1.0;
    });
    let s = &p.truth().segments[EXTENDER];
    assert!(
        (s.manifold_pa - 80.0 * KPA).abs() < 1.0 * KPA,
        "manifold {}",
        s.manifold_pa
    );
    assert!(
        (s.cavity_pa - 80.0 * KPA).abs() < 1.0 * KPA,
        "cavity {}",
        s.cavity_pa
    );
    // Filling through 1.5 m of line: the manifold runs well ahead of the cavity.
    assert!(max_lag > 20.0 * KPA, "largest lag {max_lag} Pa");
    assert!(
        !cavity_led,
        "the cavity never leads the manifold while filling"
    );
    // The other channels stayed vented.
    for ch in [REAR, FRONT, TWISTER] {
        assert!(p.truth().segments[ch].cavity_pa.abs() < 1.0);
    }
}

#[test]
fn regulator_releases_down_to_a_lower_setpoint() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(EXTENDER, 120.0 * KPA)], 1.5);
    hold(&mut p, &[(EXTENDER, 50.0 * KPA)], 2.0);
    let s = &p.truth().segments[EXTENDER];
    assert!((s.manifold_pa - 50.0 * KPA).abs() < 1.0 * KPA);
    assert!((s.cavity_pa - 50.0 * KPA).abs() < 1.0 * KPA);
}

fn valve_pair_worm(deadband_pa: f64) -> PlantConfig {
    let mut cfg = PlantConfig::paper_worm();
    for s in &mut cfg.segments {
        s.valve = ValveConfig::ValvePair {
            inlet_conductance_m3_per_s_pa: 0.02 * DM3_PER_S_BAR,
            exhaust_conductance_m3_per_s_pa: 0.02 * DM3_PER_S_BAR,
            critical_ratio: 0.3,
            deadband_pa,
        };
    }
    cfg
}

/// Extremes of the extender's cavity and manifold pressure over `secs`.
fn ranges(p: &mut softworm_plant::Plant, secs: f64) -> ((f64, f64), (f64, f64)) {
    let (mut cmin, mut cmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut mmin, mut mmax) = (f64::INFINITY, f64::NEG_INFINITY);
    run_with(p, secs, |p| {
        let s = &p.truth().segments[EXTENDER];
        cmin = cmin.min(s.cavity_pa);
        cmax = cmax.max(s.cavity_pa);
        mmin = mmin.min(s.manifold_pa);
        mmax = mmax.max(s.manifold_pa);
    });
    ((cmin, cmax), (mmin, mmax))
}

#[test]
fn valve_pair_holds_within_its_deadband() {
    let db = 3.0 * KPA;
    let target = 60.0 * KPA;
    let mut p = plant(valve_pair_worm(db));
    hold(&mut p, &[(EXTENDER, target)], 2.0);
    let ((cmin, cmax), (mmin, mmax)) = ranges(&mut p, 2.0);
    assert!(
        cmin >= target - db && cmax <= target + db,
        "cavity {cmin}..{cmax} outside {target} +- {db}"
    );
    assert!(
        mmin >= target - db && mmax <= target + db,
        "manifold {mmin}..{mmax} outside {target} +- {db}"
    );

    // Against a leak that would drain the channel in seconds, the inlet keeps delivering
    // gas (its fast loop idealised: within a sub-step it carries the manifold at most to the
    // set-point) and holds the manifold in the band; the cavity sits below it by the
    // line's pressure drop, which is the flow the leak takes.
    let mut cfg = valve_pair_worm(db);
    cfg.faults.push(FaultSpec {
        at_time_s: 0.0,
        channel: EXTENDER,
        kind: FaultKind::Leak {
            conductance_m3_per_s_pa: 0.002 * DM3_PER_S_BAR,
        },
    });
    let mut p = plant(cfg);
    hold(&mut p, &[(EXTENDER, target)], 2.0);
    let ((cmin, cmax), (mmin, mmax)) = ranges(&mut p, 3.0);
    let slack = 1.0 * KPA;
    assert!(
        mmin >= target - db - slack && mmax <= target + db + slack,
        "manifold {mmin}..{mmax}"
    );
    assert!(
        cmax < mmin,
        "gas must be flowing to the leak: cavity {cmin}..{cmax} below manifold {mmin}..{mmax}"
    );
    assert!(
        cmin > target - db - 2.0 * KPA && cmax < target,
        "cavity {cmin}..{cmax}"
    );
}

#[test]
fn valve_pair_fills_and_vents() {
    let mut p = plant(valve_pair_worm(2.0 * KPA));
    hold(&mut p, &[(REAR, 100.0 * KPA)], 2.0);
    let s = &p.truth().segments[REAR];
    assert!(
        (s.cavity_pa - 100.0 * KPA).abs() <= 2.0 * KPA,
        "{}",
        s.cavity_pa
    );
    hold(&mut p, &[], 2.0);
    assert!(p.truth().segments[REAR].cavity_pa < 1.0 * KPA);
}

#[test]
fn vent_brings_the_channel_below_1_kpa() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(REAR, 110.0 * KPA), (EXTENDER, 110.0 * KPA)], 1.5);
    assert!(p.truth().segments[REAR].cavity_pa > 105.0 * KPA);
    // Vent only the rear anchor: its channel empties, the extender holds.
    hold(&mut p, &[(EXTENDER, 110.0 * KPA)], 1.0);
    let t = p.truth();
    assert!(
        t.segments[REAR].cavity_pa < 1.0 * KPA,
        "{}",
        t.segments[REAR].cavity_pa
    );
    assert!(t.segments[REAR].manifold_pa < 1.0 * KPA);
    assert!(t.segments[EXTENDER].cavity_pa > 109.0 * KPA);
}

#[test]
fn vent_bit_overrides_the_setpoint() {
    let mut p = plant(PlantConfig::paper_worm());
    hold(&mut p, &[(FRONT, 110.0 * KPA)], 1.5);
    let mut cmd = command(&[(FRONT, 110.0 * KPA)]);
    cmd.vent_mask |= 1 << FRONT;
    p.send(&cmd).unwrap();
    run(&mut p, 1.0);
    assert!(p.truth().segments[FRONT].cavity_pa < 1.0 * KPA);
}

#[test]
fn leak_makes_a_held_pressure_decay() {
    let leak = |at| FaultSpec {
        at_time_s: at,
        channel: EXTENDER,
        kind: FaultKind::Leak {
            conductance_m3_per_s_pa: 0.005 * DM3_PER_S_BAR,
        },
    };
    // With the regulator holding the manifold, the cavity sags below it.
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(leak(1.5));
    let mut p = plant(cfg);
    hold(&mut p, &[(EXTENDER, 100.0 * KPA)], 1.5);
    let before = p.truth().segments[EXTENDER].cavity_pa;
    assert!((before - 100.0 * KPA).abs() < 1.0 * KPA);
    run(&mut p, 1.0);
    let s = &p.truth().segments[EXTENDER];
    assert!(s.cavity_pa < before - 1.5 * KPA, "cavity {}", s.cavity_pa);
    assert!(s.manifold_pa > s.cavity_pa + 1.5 * KPA);

    // With the valve held shut (stuck at rest), the trapped gas leaks away.
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(FaultSpec {
        at_time_s: 1.5,
        channel: EXTENDER,
        kind: FaultKind::StuckValve,
    });
    cfg.faults.push(leak(1.5));
    let mut p = plant(cfg);
    hold(&mut p, &[(EXTENDER, 100.0 * KPA)], 1.5);
    let mut last = p.truth().segments[EXTENDER].cavity_pa;
    let mut rose = false;
    run_with(&mut p, 4.0, |p| {
        let c = p.truth().segments[EXTENDER].cavity_pa;
        rose |= c > last + 1.0;
        last = c;
    });
    assert!(!rose, "a leaking closed channel never gains pressure");
    assert!(last < 30.0 * KPA, "cavity still at {last} Pa after 4 s");
}

#[test]
fn stuck_valve_ignores_new_setpoints_but_still_vents() {
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(FaultSpec {
        at_time_s: 1.5,
        channel: EXTENDER,
        kind: FaultKind::StuckValve,
    });
    let mut p = plant(cfg);
    hold(&mut p, &[(EXTENDER, 60.0 * KPA), (REAR, 60.0 * KPA)], 1.5);
    hold(&mut p, &[(EXTENDER, 120.0 * KPA), (REAR, 120.0 * KPA)], 1.5);
    let t = p.truth();
    assert!(
        (t.segments[EXTENDER].cavity_pa - 60.0 * KPA).abs() < 2.0 * KPA,
        "stuck channel moved to {}",
        t.segments[EXTENDER].cavity_pa
    );
    // The healthy channel followed.
    assert!((t.segments[REAR].cavity_pa - 120.0 * KPA).abs() < 1.0 * KPA);
    hold(&mut p, &[], 1.5);
    assert!(p.truth().segments[EXTENDER].cavity_pa < 1.0 * KPA);
    assert!(p.truth().segments[EXTENDER].manifold_pa < 1.0 * KPA);
}

#[test]
fn supply_loss_stops_inflation() {
    let mut cfg = PlantConfig::paper_worm();
    cfg.faults.push(FaultSpec {
        at_time_s: 0.05,
        channel: 99, // ignored for a supply loss
        kind: FaultKind::SupplyLoss,
    });
    let mut p = plant(cfg);
    hold(&mut p, &[(REAR, 110.0 * KPA)], 0.05);
    assert!((p.truth().supply_pa - 200.0 * KPA).abs() < 1e-6);
    run(&mut p, 0.2);
    // One time constant after the loss.
    let s = p.truth().supply_pa;
    assert!(
        (s - 200.0 * KPA * (-1.0f64).exp()).abs() < 1.0 * KPA,
        "supply {s}"
    );
    run(&mut p, 1.75);
    let t = p.truth();
    assert!(t.supply_pa < 0.5 * KPA);
    assert!(
        t.segments[REAR].cavity_pa < 40.0 * KPA,
        "the anchor still reached {} Pa",
        t.segments[REAR].cavity_pa
    );
    assert!(!t.segments[REAR].gripping);
    // The supply sensor sees it too.
    let sample = p.poll().unwrap().expect("a sample is due");
    assert!(sample.supply_pa.unwrap() < 2.0 * KPA);
}

#[test]
fn venting_every_channel_closes_the_supply_so_a_stuck_open_valve_still_empties() {
    use softworm_hal::{Command, MAX_CHANNELS, PressureRig};
    let mut cfg = softworm_plant::PlantConfig::paper_worm();
    cfg.faults.push(softworm_plant::FaultSpec {
        at_time_s: 0.02,
        channel: 1,
        kind: softworm_plant::FaultKind::StuckValve,
    });
    let mut p = softworm_plant::Plant::new(cfg).unwrap();
    // Open the extender's regulator wide (set-point at supply); it sticks while filling.
    let mut cmd = Command {
        setpoint_pa: [0.0; MAX_CHANNELS],
        vent_mask: !0b0010,
    };
    cmd.setpoint_pa[1] = 200e3;
    p.send(&cmd).unwrap();
    p.advance(0.02);
    // Vent only the extender: the stuck regulator keeps feeding, the dump cannot win.
    p.send(&Command {
        setpoint_pa: [0.0; MAX_CHANNELS],
        vent_mask: 0b0010,
    })
    .unwrap();
    p.advance(3.0);
    let partial = p.truth().segments[1].cavity_pa;
    assert!(
        partial > 20e3,
        "a lone dump valve should not empty a stuck-open channel: {partial}"
    );
    // Vent all: the master supply closes and the channel empties.
    p.send(&Command::VENT_ALL).unwrap();
    p.advance(5.0);
    assert!(
        p.truth().segments[1].cavity_pa < 1e3,
        "{}",
        p.truth().segments[1].cavity_pa
    );
}
