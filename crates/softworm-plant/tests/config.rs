//! Configuration checks and the rig interface.

mod common;

use common::*;
use softworm_hal::{Command, MAX_CHANNELS, PressureRig};
use softworm_plant::{
    FaultKind, FaultSpec, Plant, PlantConfig, PlantError, SegmentTruth, ValveConfig,
};

#[test]
fn the_paper_worm_is_valid_and_as_described() {
    let cfg = PlantConfig::paper_worm();
    cfg.validate().unwrap();
    assert_eq!(cfg.segments.len(), 4);
    let lengths: Vec<f64> = cfg
        .segments
        .iter()
        .map(|s| s.actuator.geometry.length_m)
        .collect();
    assert_eq!(lengths, [25e-3, 40e-3, 25e-3, 30e-3]);
    assert!(
        (cfg.route.end_m() - (0.220 + 0.040 * std::f64::consts::FRAC_PI_2 + 0.100)).abs() < 1e-12
    );
    assert!((cfg.segments[1].line.volume_m3 - 4.7e-6).abs() < 0.02e-6);
    match cfg.segments[0].valve {
        ValveConfig::Regulator {
            conductance_m3_per_s_pa,
            ..
        } => assert_eq!(conductance_m3_per_s_pa, 5e-10),
        ValveConfig::ValvePair { .. } => panic!("regulators expected"),
    }
    let p = plant(cfg);
    assert_eq!(p.channels(), 4);
    // The plant put the route's tube around every segment.
    for i in 0..4 {
        let tube = p.characteristic(i).actuator().params().tube.unwrap();
        assert_eq!(tube.inner_radius_m, 6.5e-3);
    }
}

fn field_of(cfg: PlantConfig) -> String {
    match Plant::new(cfg) {
        Err(PlantError::Config(e)) => e.field,
        Err(e) => panic!("expected a config error, got {e}"),
        Ok(_) => panic!("expected a config error, got a plant"),
    }
}

/// A change that breaks one field.
type Mutation = Box<dyn Fn(&mut PlantConfig)>;

#[test]
fn invalid_values_are_reported_by_field() {
    let cases: Vec<(&str, Mutation)> = vec![
        ("segments", Box::new(|c| c.segments.clear())),
        ("supply_pa", Box::new(|c| c.supply_pa = -1.0)),
        ("atmosphere_pa", Box::new(|c| c.atmosphere_pa = f64::NAN)),
        (
            "segments[2].line.volume_m3",
            Box::new(|c| c.segments[2].line.volume_m3 = -1e-6),
        ),
        (
            "segments[1].line.critical_ratio",
            Box::new(|c| c.segments[1].line.critical_ratio = 1.0),
        ),
        (
            "segments[3].manifold_volume_m3",
            Box::new(|c| c.segments[3].manifold_volume_m3 = 0.0),
        ),
        (
            "segments[0].valve.proportional_band_pa",
            Box::new(|c| {
                c.segments[0].valve = ValveConfig::Regulator {
                    conductance_m3_per_s_pa: 5e-10,
                    critical_ratio: 0.3,
                    proportional_band_pa: 0.0,
                }
            }),
        ),
        (
            "segments[0].valve.deadband_pa",
            Box::new(|c| {
                c.segments[0].valve = ValveConfig::ValvePair {
                    inlet_conductance_m3_per_s_pa: 5e-10,
                    exhaust_conductance_m3_per_s_pa: 5e-10,
                    critical_ratio: 0.3,
                    deadband_pa: -1.0,
                }
            }),
        ),
        (
            "segments[1].vent_conductance_m3_per_s_pa",
            Box::new(|c| c.segments[1].vent_conductance_m3_per_s_pa = 0.0),
        ),
        (
            "segments[0].actuator",
            Box::new(|c| c.segments[0].actuator.geometry.wall_m = 0.0),
        ),
        // The 13 mm tube is narrower than a 14 mm segment.
        (
            "segments[2].actuator",
            Box::new(|c| c.segments[2].actuator.geometry.inner_radius_m = 6e-3),
        ),
        ("sensor.rate_hz", Box::new(|c| c.sensor.rate_hz = 0.0)),
        ("sensor.noise_pa", Box::new(|c| c.sensor.noise_pa = -1.0)),
        (
            "route.bend_radius_m",
            Box::new(|c| c.route.bend_radius_m = 0.0),
        ),
        (
            "route.plate.align_tolerance_rad",
            Box::new(|c| c.route.plate.align_tolerance_rad = 2.0),
        ),
        (
            "mechanics.kinetic_friction",
            Box::new(|c| c.mechanics.kinetic_friction = 0.9),
        ),
        (
            "mechanics.start_rear_m",
            Box::new(|c| c.mechanics.start_rear_m = 0.5),
        ),
        (
            "faults[1].channel",
            Box::new(|c| {
                c.faults = vec![
                    FaultSpec {
                        at_time_s: 1.0,
                        channel: 0,
                        kind: FaultKind::SupplyLoss,
                    },
                    FaultSpec {
                        at_time_s: 1.0,
                        channel: 4,
                        kind: FaultKind::StuckValve,
                    },
                ]
            }),
        ),
        (
            "faults[0].kind.conductance_m3_per_s_pa",
            Box::new(|c| {
                c.faults = vec![FaultSpec {
                    at_time_s: 1.0,
                    channel: 0,
                    kind: FaultKind::Leak {
                        conductance_m3_per_s_pa: 0.0,
                    },
                }]
            }),
        ),
        (
            "faults[0].at_time_s",
            Box::new(|c| {
                c.faults = vec![FaultSpec {
                    at_time_s: -1.0,
                    channel: 0,
                    kind: FaultKind::SensorDropout,
                }]
            }),
        ),
        ("substep_s", Box::new(|c| c.substep_s = 0.0)),
    ];
    for (field, mutate) in cases {
        let mut cfg = PlantConfig::paper_worm();
        mutate(&mut cfg);
        let err = cfg.validate().unwrap_err();
        assert_eq!(err.field, field, "{err}");
        assert!(err.to_string().starts_with(field));
        assert_eq!(field_of(cfg), field);
    }
    let mut cfg = PlantConfig::paper_worm();
    cfg.segments = vec![cfg.segments[0].clone(); MAX_CHANNELS + 1];
    assert_eq!(field_of(cfg), "segments");
}

#[test]
fn send_clamps_setpoints_at_zero_and_keeps_the_vent_mask() {
    let mut p = plant(PlantConfig::paper_worm());
    assert_eq!(*p.command(), Command::VENT_ALL, "starts vented");
    let mut cmd = command(&[(REAR, -50e3), (EXTENDER, f64::NAN), (FRONT, 30e3)]);
    cmd.vent_mask |= 1 << 7;
    p.send(&cmd).unwrap();
    assert_eq!(p.command().setpoint_pa[..3], [0.0, 0.0, 30e3]);
    assert_eq!(p.command().vent_mask, cmd.vent_mask);
    run(&mut p, 1.0);
    let t = p.truth();
    assert!(t.segments[REAR].cavity_pa.abs() < 1.0);
    assert!(t.segments[EXTENDER].cavity_pa.abs() < 1.0);
    assert!((t.segments[FRONT].cavity_pa - 30e3).abs() < 1e3);
}

#[test]
fn advance_splits_time_into_substeps_of_any_size() {
    let mut a = plant(PlantConfig::paper_worm());
    let mut b = plant(PlantConfig::paper_worm());
    let cmd = command(&[(REAR, 100e3)]);
    a.send(&cmd).unwrap();
    b.send(&cmd).unwrap();
    a.advance(0.5);
    for _ in 0..500 {
        b.advance(1e-3);
    }
    assert!((a.time_s() - 0.5).abs() < 1e-12 && (b.time_s() - 0.5).abs() < 1e-12);
    let (x, y): (&SegmentTruth, &SegmentTruth) =
        (&a.truth().segments[REAR], &b.truth().segments[REAR]);
    // Same sub-steps, so the same physics up to the order of float additions in time.
    assert!(
        (x.cavity_pa - y.cavity_pa).abs() < 1.0,
        "{} vs {}",
        x.cavity_pa,
        y.cavity_pa
    );
    // Odd steps work too, and nonsense steps do nothing.
    a.advance(0.37e-3);
    assert!((a.time_s() - 0.50037).abs() < 1e-12);
    a.advance(-1.0);
    a.advance(f64::NAN);
    assert!((a.time_s() - 0.50037).abs() < 1e-12);
}
