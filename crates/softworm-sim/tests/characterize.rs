//! The characterisation runs through the plant itself: on its data the calibration names
//! every hidden effect of the library (and `none`) on an anchor and on the twister, and
//! fits its magnitude.

use softworm_calibrate::synth::{Protocol, SynthNoise};
use softworm_formats::Effect;
use softworm_model::Effects;
use softworm_sim::{BENCH_LINE_FRACTION, Scenario, characterize};

const REAR: usize = 0;
const TWISTER: usize = 3;

/// Each label with a hidden truth of a magnitude a rig shows clearly, and how to read the
/// fitted value back (`None`: nothing to compare).
/// The report key of the fitted value, the hidden value and the tolerance.
type Fitted = Option<(&'static str, f64, f64)>;

fn cases() -> Vec<(Effect, Effects, Fitted)> {
    let d = Effects::default();
    vec![
        (Effect::None, d, None),
        (
            Effect::SensorOffset,
            Effects {
                sensor_offset_pa: 4e3,
                ..d
            },
            Some(("sensor_offset_kpa", 4.0, 0.3)),
        ),
        (
            Effect::PneumaticLag,
            Effects {
                lag_time_s: 0.6,
                ..d
            },
            // The bench line's own lag adds to the hidden one.
            Some(("lag_time_s", 0.6, 0.06)),
        ),
        (
            Effect::Leak,
            Effects {
                leak_rate_per_s: 0.04,
                ..d
            },
            Some(("leak_rate_per_s", 0.04, 0.004)),
        ),
        (
            Effect::Hysteresis,
            Effects {
                relaxation_fraction: 0.18,
                relaxation_time_s: 1.5,
                ..d
            },
            Some(("relaxation_fraction", 0.18, 0.02)),
        ),
        (
            Effect::ModulusDrift,
            Effects {
                modulus_drift_per_s: -8e-4,
                ..d
            },
            Some(("modulus_drift_per_s", -8e-4, 1.2e-4)),
        ),
        (
            Effect::FiberAngleOffset,
            Effects {
                fiber_angle_offset_rad: 4f64.to_radians(),
                ..d
            },
            Some(("fiber_angle_offset_deg", 4.0, 0.3)),
        ),
        (
            Effect::Gent,
            Effects {
                gent_locking_jm: Some(3.0),
                ..d
            },
            Some(("gent_jm", 3.0, 0.3)),
        ),
    ]
}

fn check_segment(seg: usize) {
    let mut failures = Vec::new();
    for (label, truth, fitted) in cases() {
        let mut sc = Scenario::paper_worm();
        sc.plant.segments[seg].actuator.effects = truth;
        let protocol = Protocol::stepped(0.8 * sc.segments[seg].max_pressure_pa);
        let samples = characterize(
            &sc.plant,
            seg,
            &protocol,
            &SynthNoise::default(),
            BENCH_LINE_FRACTION,
            7,
        )
        .expect("the bench runs");
        // The calibration sees only the declared actuator, free.
        let mut declared = sc.segments[seg].actuator.clone();
        declared.tube = None;
        let cal = softworm_calibrate::calibrate(&declared, &samples, &mut |_| {})
            .expect("the calibration runs");
        let got = cal.report.identified_effect;
        if got != label {
            failures.push(format!("{label:?} identified as {got:?}"));
            continue;
        }
        if let Some((key, want, tol)) = fitted {
            let v = cal.report.parameters.get(key).copied().unwrap_or(f64::NAN);
            if (v - want).abs() > tol || v.is_nan() {
                failures.push(format!("{label:?}: {key} = {v}, hidden {want}"));
            }
        }
    }
    assert!(failures.is_empty(), "segment {seg}: {failures:#?}");
}

#[test]
fn every_hidden_effect_is_named_on_the_anchor() {
    check_segment(REAR);
}

#[test]
fn every_hidden_effect_is_named_on_the_twister() {
    check_segment(TWISTER);
}

#[test]
fn the_tube_runs_long_line_shows_as_a_lag_on_a_clean_anchor() {
    // With the tube run's 1.5 m tether on the bench the free anchor's line lag (about
    // 40 ms) is more than the static model explains: physics, named as such.
    let sc = Scenario::paper_worm();
    let protocol = Protocol::stepped(0.8 * sc.segments[REAR].max_pressure_pa);
    let samples = characterize(&sc.plant, REAR, &protocol, &SynthNoise::default(), 1.0, 7)
        .expect("the bench runs");
    let mut declared = sc.segments[REAR].actuator.clone();
    declared.tube = None;
    let cal = softworm_calibrate::calibrate(&declared, &samples, &mut |_| {}).unwrap();
    assert_eq!(cal.report.identified_effect, Effect::PneumaticLag);
    let tau = cal.report.parameters["lag_time_s"];
    assert!(tau > 0.01 && tau < 0.2, "{tau}");
}

#[test]
fn a_bad_protocol_or_line_is_refused() {
    let sc = Scenario::paper_worm();
    let n = SynthNoise::default();
    let mut p = Protocol::stepped(50e3);
    assert!(characterize(&sc.plant, 9, &p, &n, 0.2, 1).is_err());
    assert!(characterize(&sc.plant, 0, &p, &n, 0.0, 1).is_err());
    p.sample_hz = f64::NAN;
    assert!(characterize(&sc.plant, 0, &p, &n, 0.2, 1).is_err());
}
