//! Simulated tube runs of the whole worm: the controller against the simulated plant.

use proptest::prelude::*;
use softworm_config::load_scenario;
use softworm_plant::{FaultKind, FaultSpec, ValveConfig};
use softworm_sim::{Scenario, run};
use std::path::PathBuf;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn load(text: &str) -> Result<Scenario, softworm_config::ConfigError> {
    let dir = config_dir();
    load_scenario(text, &|p| {
        std::fs::read_to_string(dir.join(p)).map_err(|e| format!("cannot read {p}: {e}"))
    })
}

#[test]
fn the_shipped_worm_toml_is_the_default_scenario() {
    let text = std::fs::read_to_string(config_dir().join("worm.toml")).unwrap();
    let from_file = load(&text).unwrap();
    let builtin = Scenario::paper_worm();
    assert_eq!(from_file.segments, builtin.segments);
    assert_eq!(from_file.gait, builtin.gait);
    // Line volume is written rounded to the microlitre in the file.
    let mut p = from_file.plant.clone();
    for (a, b) in p.segments.iter_mut().zip(&builtin.plant.segments) {
        assert!((a.line.volume_m3 / b.line.volume_m3 - 1.0).abs() < 1e-4);
        a.line.volume_m3 = b.line.volume_m3;
        a.actuator.tube = b.actuator.tube;
    }
    assert_eq!(p, builtin.plant);
}

#[test]
fn the_default_worm_reaches_the_end_and_inserts_for_several_seeds_and_hole_offsets() {
    // The controller believes -30 deg +- 25 deg; the truth varies within that (and one
    // equivalent pattern turned by 180 deg).
    for (seed, hole_deg) in [
        (1u64, -30.0f64),
        (2, -12.0),
        (3, -50.0),
        (4, 140.0),
        (5, -8.0),
    ] {
        let mut sc = Scenario::paper_worm();
        sc.plant.seed = seed;
        sc.plant.route.plate.hole_offset_rad = hole_deg.to_radians();
        let out = run(&sc, &mut |_, _| {}).unwrap();
        let r = &out.report;
        assert!(
            r.reached_end && r.peg_inserted && r.controller_inserted,
            "seed {seed}, hole {hole_deg}: {r:#?}"
        );
        assert!(r.faults.is_empty(), "seed {seed}: {:?}", r.faults);
        assert!(r.distance_m > 0.2 && r.cycles > 20, "{r:#?}");
        for i in 0..4 {
            assert!(r.max_commanded_pa[i] <= r.limit_pa[i]);
        }
    }
}

#[test]
fn a_board_of_valve_pairs_walks_the_same_tube() {
    let mut sc = Scenario::paper_worm();
    for s in &mut sc.plant.segments {
        s.valve = ValveConfig::ValvePair {
            inlet_conductance_m3_per_s_pa: 0.05e-8,
            exhaust_conductance_m3_per_s_pa: 0.05e-8,
            critical_ratio: 0.3,
            deadband_pa: 0.5e3,
        };
    }
    let out = run(&sc, &mut |_, _| {}).unwrap();
    assert!(
        out.report.reached_end && out.report.peg_inserted,
        "{:#?}",
        out.report
    );
}

#[test]
fn a_tube_too_wide_to_anchor_in_ends_with_the_reason_and_vented() {
    let text = "[tube]\ninner_diameter_mm = 20.0\n";
    let sc = load(text).unwrap();
    let out = run(&sc, &mut |_, _| {}).unwrap();
    let r = &out.report;
    assert!(!r.reached_end && !r.peg_inserted);
    assert_eq!(r.fault_kinds, vec!["plan".to_string()]);
    assert!(
        r.faults[0].contains("too wide") && r.faults[0].contains("20.0 mm"),
        "{:?}",
        r.faults
    );
    assert!(r.vented_at_end);
    assert!(r.max_commanded_pa.iter().all(|p| *p == 0.0));
    assert!(r.distance_m.abs() < 1e-9);
}

fn with_fault(kind: FaultKind, channel: usize, at_s: f64) -> softworm_sim::RunReport {
    let mut sc = Scenario::paper_worm();
    sc.plant.faults.push(FaultSpec {
        at_time_s: at_s,
        channel,
        kind,
    });
    run(&sc, &mut |_, _| {}).unwrap().report
}

#[test]
fn each_fault_ends_in_a_safe_vented_state_with_the_fault_named() {
    let cases = [
        (
            FaultKind::Leak {
                conductance_m3_per_s_pa: 0.03e-8,
            },
            0,
            "leak",
        ),
        (FaultKind::StuckValve, 1, "valve_stuck"),
        (FaultKind::SensorDropout, 2, "sensor_dropout"),
        (FaultKind::SensorFreeze, 3, "sensor_frozen"),
        (FaultKind::SupplyLoss, 0, "supply_lost"),
    ];
    for (kind, ch, expect) in cases {
        let r = with_fault(kind, ch, 20.0);
        assert_eq!(r.final_mode, "Faulted", "{kind:?}: {r:#?}");
        assert_eq!(
            r.fault_kinds,
            vec![expect.to_string()],
            "{kind:?}: {:?}",
            r.faults
        );
        assert!(r.vented_at_end, "{kind:?}: not vented");
        assert!(!r.peg_inserted);
    }
}

#[test]
fn runs_are_deterministic_bit_for_bit() {
    let mut sc = Scenario::paper_worm();
    sc.max_sim_time_s = 30.0;
    let (a, b) = (
        run(&sc, &mut |_, _| {}).unwrap(),
        run(&sc, &mut |_, _| {}).unwrap(),
    );
    assert_eq!(format!("{:?}", a.trace), format!("{:?}", b.trace));
    assert_eq!(a.report, b.report);
    sc.plant.seed = 99;
    let c = run(&sc, &mut |_, _| {}).unwrap();
    assert_ne!(
        format!("{:?}", a.trace),
        format!("{:?}", c.trace),
        "the seed must matter"
    );
}

#[test]
fn bad_worm_toml_names_the_field() {
    for (text, want) in [
        (
            "[tube]\ninner_diameter_mm = -13\n",
            "tube.inner_diameter_mm",
        ),
        ("[gait]\nstroke_mm = nan\n", "gait.stroke_mm"),
        ("[gait]\nstrok_mm = 6\n", "strok_mm"),
        ("[pneumatics]\nvalve = \"magic\"\n", "pneumatics.valve"),
        (
            "[[faults]]\nkind = \"gremlin\"\nsegment = \"extender\"\nat_s = 1\n",
            "faults[0].kind",
        ),
        (
            "[[faults]]\nkind = \"leak\"\nsegment = \"tail\"\nat_s = 1\n",
            "faults[0].segment",
        ),
        ("[tube\n", "line 1"),
    ] {
        let e = load(text).unwrap_err().to_string();
        assert!(e.contains(want) && !e.contains('\n'), "{text:?}: {e}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    /// Random faults at random times: never above a limit, always vented when faulted.
    #[test]
    fn no_commanded_pressure_exceeds_its_limit(kind in 0..5usize, ch in 0..4usize, at in 0.0..25.0f64, seed in 0..1000u64, leak in 0.005..0.1f64) {
        let kind = match kind {
            0 => FaultKind::Leak { conductance_m3_per_s_pa: leak * 1e-8 },
            1 => FaultKind::StuckValve,
            2 => FaultKind::SensorDropout,
            3 => FaultKind::SensorFreeze,
            _ => FaultKind::SupplyLoss,
        };
        let mut sc = Scenario::paper_worm();
        sc.max_sim_time_s = 40.0;
        sc.plant.seed = seed;
        sc.plant.faults.push(FaultSpec { at_time_s: at, channel: ch, kind });
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        for i in 0..4 {
            prop_assert!(r.max_commanded_pa[i] <= r.limit_pa[i]);
        }
        if r.final_mode == "Faulted" || r.final_mode == "Stopped" {
            prop_assert!(r.vented_at_end, "{r:#?}");
        }
    }
}

/// The sequential gait, believing the nominal worm, on a rear anchor that leaks 30 % of its
/// pressure a second while held (the closed loop's `anchor-leak-fast`): blind, the anchor
/// slides at every push and the end is never found; with the tether encoder the gait sees
/// the grip point go back (a leaking anchor lengthens as it deflates, a slipping one slides:
/// either way it holds less than planned), backs off to the anchors' limit and inserts.
#[test]
fn a_leaking_anchor_seen_on_the_tether_encoder_is_backed_off_to_its_limit_and_inserts() {
    let leaking = |encoder: bool| {
        let mut sc = Scenario::paper_worm();
        sc.plant.segments[0].actuator.effects.leak_rate_per_s = 0.3;
        if !encoder {
            sc.plant.sensor.tether_quantum_m = None;
        }
        let r = run(&sc, &mut |_, _| {}).unwrap().report;
        println!(
            "encoder {encoder}: inserted {}, {} cycles, {:.1} s, slips {:?}, seen {}, back-off \
             {}, faults {:?}, highest set-points {:?} kPa",
            r.peg_inserted,
            r.cycles,
            r.sim_time_s,
            r.slips,
            r.slips_detected,
            r.backoff,
            r.fault_kinds,
            r.max_commanded_pa.map(|p| (p / 1e3).round())
        );
        for (p, l) in r.max_commanded_pa.iter().zip(r.limit_pa) {
            assert!(*p <= l + 1e-6, "{p} > {l}");
        }
        r
    };
    let blind = leaking(false);
    assert!(!blind.peg_inserted);
    assert!(blind.slips[0] > 10, "{:?}", blind.slips);
    let seen = leaking(true);
    assert!(
        seen.peg_inserted && seen.controller_inserted,
        "{:?}",
        seen.faults
    );
    assert!(seen.faults.is_empty(), "{:?}", seen.faults);
    assert!(seen.slips_detected >= 1);
    assert_eq!(seen.backoff, softworm_control::MAX_BACKOFF);
    assert!(seen.slips[0] <= 2, "{:?}", seen.slips);
}
