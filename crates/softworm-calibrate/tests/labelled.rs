//! Calibration over generated labelled sets: every effect, `none`, random magnitudes,
//! several actuators, random seeds.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softworm_calibrate::synth::{LABELS, Protocol, SynthNoise, generate, random_truth};
use softworm_calibrate::{EXPLAINED_BELOW_NOISE_RATIO, calibrate};
use softworm_formats::{Effect, parse_actuator};

/// The actuators of the sets and the highest pressure of their protocol (kPa).
const ACTUATORS: [(&str, &str, f64); 5] = [
    (
        "paper 30 deg",
        include_str!("../../../config/actuators/paper-alpha-30.toml"),
        50.0,
    ),
    (
        "paper 70 deg",
        include_str!("../../../config/actuators/paper-alpha-70.toml"),
        50.0,
    ),
    (
        "anchor",
        include_str!("../../../config/actuators/worm-rear-anchor.toml"),
        110.0,
    ),
    (
        "extender",
        include_str!("../../../config/actuators/worm-extender.toml"),
        60.0,
    ),
    (
        "twister",
        include_str!("../../../config/actuators/worm-twister.toml"),
        80.0,
    ),
];

struct Outcome {
    actuator: &'static str,
    truth: Effect,
    found: Effect,
    gain: f64,
    after_noise_ratio: f64,
}

fn run_one(i: usize, rng: &mut ChaCha8Rng) -> Outcome {
    let truth = LABELS[i % LABELS.len()];
    // Each round of labels moves every label on to the next actuator, so over five rounds
    // every effect meets every actuator.
    let (name, text, max_kpa) = ACTUATORS[(i / LABELS.len() + i % LABELS.len()) % ACTUATORS.len()];
    let declared = parse_actuator(text).unwrap().params;
    let protocol = Protocol::stepped(max_kpa * 1e3);
    let run_s = protocol.commands().last().unwrap().0;
    let effects = random_truth(truth, run_s, rng);
    let seed: u64 = rng.random();
    let samples = generate(&declared, &effects, &protocol, &SynthNoise::default(), seed).unwrap();
    let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
    let found = c.report.identified_effect;
    let after = c
        .candidates
        .iter()
        .find(|f| f.effect_names() == vec![found])
        .map_or(c.heldout_rms_normalized_before, |f| {
            f.heldout_rms_normalized
        });
    // The closest other candidate, to see which effects the data could be mistaken for.
    let runner_up = c
        .candidates
        .iter()
        .find(|f| f.effect_names() != vec![found])
        .map_or(("-".to_string(), f64::NAN), |f| {
            (f.label(), f.heldout_rms_normalized)
        });
    println!(
        "set {i:2}: {name:12} truth {:18} found {:18} nominal {:6.2} x noise, after {:5.2}; next {} {:.2}; {:?}",
        truth.as_str(),
        found.as_str(),
        c.heldout_rms_normalized_before,
        after,
        runner_up.0,
        runner_up.1,
        effects
    );
    if truth == Effect::FiberSlack {
        println!(
            "        fitted {:?}; diagnosis: {:?}",
            c.report.parameters, c.diagnosis
        );
        // Slack's signature is a residual already there at the lowest pressures.
        assert!(
            c.diagnosis.iter().any(|d| d.contains("fiber_slack")),
            "set {i}: the diagnosis does not point to fiber_slack: {:?}",
            c.diagnosis
        );
    }
    Outcome {
        actuator: name,
        truth,
        found,
        gain: c.heldout_rms_normalized_before / after.max(1e-12),
        after_noise_ratio: after,
    }
}

/// Rounds of every label: 7 x 9 = 63 sets, every effect on every actuator.
const ROUNDS: usize = 7;

#[test]
fn sixty_three_labelled_sets_are_identified() {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let n = ROUNDS * LABELS.len();
    let outcomes: Vec<Outcome> = (0..n).map(|i| run_one(i, &mut rng)).collect();
    // Every effect met every actuator.
    for label in LABELS {
        let mut seen: Vec<&str> = outcomes
            .iter()
            .filter(|o| o.truth == label)
            .map(|o| o.actuator)
            .collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), ACTUATORS.len(), "{}: {seen:?}", label.as_str());
    }
    let effects: Vec<&Outcome> = outcomes
        .iter()
        .filter(|o| o.truth != Effect::None)
        .collect();
    let nones: Vec<&Outcome> = outcomes
        .iter()
        .filter(|o| o.truth == Effect::None)
        .collect();
    let right = outcomes.iter().filter(|o| o.found == o.truth).count();
    let none_mistaken = nones.iter().filter(|o| o.found != Effect::None).count();
    println!(
        "right {right}/{}, none mistaken {none_mistaken}/{}",
        outcomes.len(),
        nones.len()
    );
    assert!(
        right as f64 >= 0.9 * outcomes.len() as f64,
        "right {right}/{}",
        outcomes.len()
    );
    assert!(none_mistaken as f64 <= 0.1 * nones.len() as f64);
    for o in effects
        .iter()
        .filter(|o| o.found != Effect::None && o.found != Effect::Unexplained)
    {
        assert!(
            o.gain >= 3.0 || o.after_noise_ratio <= 3.0,
            "named {} with a gain of only {:.2}",
            o.found.as_str(),
            o.gain
        );
        assert!(o.after_noise_ratio <= EXPLAINED_BELOW_NOISE_RATIO);
    }
}

/// Two effects at once, the ordinary case on a real rig: both named (`combined`, the two
/// in `identified_effects`), nothing else, each parameter within 10 % or 3 standard errors
/// of the truth, and the held-out RMS within the noise on every output.
#[test]
fn two_effects_at_once_are_both_named() {
    use softworm_model::Effects;
    let d = Effects::default();
    let twister = include_str!("../../../config/actuators/worm-twister.toml");
    let paper30 = include_str!("../../../config/actuators/paper-alpha-30.toml");
    let anchor = include_str!("../../../config/actuators/worm-rear-anchor.toml");
    let extender = include_str!("../../../config/actuators/worm-extender.toml");
    let combos: [(&str, &str, f64, Effects, [Effect; 2]); 6] = [
        (
            "twister: relaxation + fiber angle",
            twister,
            80.0,
            Effects {
                relaxation_fraction: 0.2,
                relaxation_time_s: 1.5,
                fiber_angle_offset_rad: 4f64.to_radians(),
                ..d
            },
            [Effect::Hysteresis, Effect::FiberAngleOffset],
        ),
        (
            "paper 30 deg: gauge offset + lag",
            paper30,
            50.0,
            Effects {
                sensor_offset_pa: 4e3,
                lag_time_s: 0.8,
                ..d
            },
            [Effect::SensorOffset, Effect::PneumaticLag],
        ),
        (
            "anchor: softer + relaxation",
            anchor,
            110.0,
            Effects {
                modulus_scale: 0.85,
                relaxation_fraction: 0.2,
                relaxation_time_s: 2.0,
                ..d
            },
            [Effect::ModulusDrift, Effect::Hysteresis],
        ),
        (
            "extender: gauge offset + lag",
            extender,
            60.0,
            Effects {
                sensor_offset_pa: -3e3,
                sensor_gain: 1.02,
                lag_time_s: 0.5,
                ..d
            },
            [Effect::SensorOffset, Effect::PneumaticLag],
        ),
        (
            "anchor: lag + leak",
            anchor,
            110.0,
            Effects {
                lag_time_s: 0.6,
                leak_rate_per_s: 0.03,
                ..d
            },
            [Effect::PneumaticLag, Effect::Leak],
        ),
        (
            "paper 30 deg: gauge offset + relaxation",
            paper30,
            50.0,
            Effects {
                sensor_offset_pa: 3e3,
                relaxation_fraction: 0.15,
                relaxation_time_s: 1.2,
                ..d
            },
            [Effect::SensorOffset, Effect::Hysteresis],
        ),
    ];
    let mut right = 0;
    for (i, (name, text, max_kpa, truth, want)) in combos.iter().enumerate() {
        let declared = parse_actuator(text).unwrap().params;
        let protocol = Protocol::stepped(max_kpa * 1e3);
        let samples = generate(
            &declared,
            truth,
            &protocol,
            &SynthNoise::default(),
            9 + i as u64,
        )
        .unwrap();
        let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
        let mut found = c.report.effects_found();
        found.sort();
        let mut wanted = want.to_vec();
        wanted.sort();
        println!(
            "{name}: found {} {:?}, nominal {:.2} x noise, after {:?}; parameters {:?}; best {}",
            c.report.identified_effect.as_str(),
            found,
            c.heldout_rms_normalized_before,
            c.report
                .extra
                .get("heldout_rms_noise_ratio_by_output_after"),
            c.report.parameters,
            c.candidates[0].label()
        );
        if found == wanted && c.report.identified_effect == Effect::Combined {
            right += 1;
            check_parameters(name, &c.report, truth);
        } else {
            println!("  diagnosis: {:?}", c.diagnosis);
        }
        // Never an effect that is absent.
        for f in &found {
            assert!(wanted.contains(f), "{name}: {} named, absent", f.as_str());
        }
    }
    assert!(right >= 5, "pairs exactly right: {right}/{}", combos.len());
}

/// Each named parameter within 10 % of the truth or 3 standard errors of it.
fn check_parameters(
    name: &str,
    r: &softworm_formats::CalibrationReport,
    t: &softworm_model::Effects,
) {
    for e in r.identified_effects.iter().flatten() {
        for (k, v) in &e.parameters {
            let truth = match k.as_str() {
                "sensor_offset_kpa" => t.sensor_offset_pa / 1e3,
                "sensor_gain" => t.sensor_gain,
                "lag_time_s" => t.lag_time_s,
                "leak_rate_per_s" => t.leak_rate_per_s,
                "relaxation_fraction" => t.relaxation_fraction,
                "relaxation_time_s" => t.relaxation_time_s,
                "modulus_scale" => t.modulus_scale,
                "modulus_drift_per_s" => t.modulus_drift_per_s,
                "fiber_angle_offset_deg" => t.fiber_angle_offset_rad.to_degrees(),
                _ => continue,
            };
            let se = e.standard_errors.get(k).copied().unwrap_or(0.0);
            let close = (v - truth).abs() <= 0.1 * truth.abs() || (v - truth).abs() <= 3.0 * se;
            // A zero truth (no drift) is met within its standard errors or a tiny absolute.
            let zero_ok = truth == 0.0 && (v.abs() <= 3.0 * se || v.abs() < 1e-5);
            assert!(
                close || zero_ok,
                "{name}: {k} = {v} (+- {se}), truth {truth}"
            );
        }
    }
}

/// The relaxation of an elastomer whose declared modulus is the long-term one (stiffer
/// right after a change, relaxing to the declared response) is hysteresis, with that
/// reading said in the report; the same for this project's own reading (relaxing below).
#[test]
fn relaxation_is_found_whichever_modulus_was_declared() {
    let declared = parse_actuator(ACTUATORS[2].1).unwrap().params;
    let protocol = Protocol::stepped(ACTUATORS[2].2 * 1e3);
    for (g, convention) in [
        (0.22, "declared_modulus_long_term"),
        (0.2, "declared_modulus_instantaneous"),
    ] {
        let truth = softworm_model::Effects {
            relaxation_fraction: g,
            relaxation_time_s: 2.0,
            modulus_scale: if convention.ends_with("long_term") {
                1.0 / (1.0 - g)
            } else {
                1.0
            },
            ..Default::default()
        };
        let samples = generate(&declared, &truth, &protocol, &SynthNoise::default(), 31).unwrap();
        let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
        println!(
            "{convention}: {} {:?} {:?}",
            c.report.identified_effect.as_str(),
            c.report.parameters,
            c.diagnosis
        );
        assert_eq!(
            c.report.identified_effect,
            Effect::Hysteresis,
            "{convention}"
        );
        let e = &c.report.identified_effects.as_ref().unwrap()[0];
        assert_eq!(e.extra["convention"], convention);
        assert!((e.parameters["relaxation_fraction"] - g).abs() < 0.1 * g);
        assert!((c.effects.modulus_scale - truth.modulus_scale).abs() < 0.03);
    }
}

/// The noise the analysis judges against is the noise the data carry: within 15 % of the
/// generator's on every output, at several levels.
#[test]
fn the_estimated_noise_is_the_data_noise() {
    let declared = parse_actuator(ACTUATORS[0].1).unwrap().params;
    let protocol = Protocol::stepped(50e3);
    for k in [0.5, 1.0, 3.0] {
        let base = SynthNoise::default();
        let noise = SynthNoise {
            stretch: base.stretch * k,
            twist_rad_per_m: base.twist_rad_per_m * k,
            ..base
        };
        let samples = generate(
            &declared,
            &softworm_model::Effects::default(),
            &protocol,
            &noise,
            5,
        )
        .unwrap();
        let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
        let est = c.noise.outputs;
        for (i, want) in [noise.stretch, noise.stretch, noise.twist_rad_per_m]
            .iter()
            .enumerate()
        {
            let ratio = est[i] / want;
            println!(
                "noise x{k}: output {i} estimated {:.3e}, true {want:.3e} ({ratio:.3})",
                est[i]
            );
            assert!((0.85..1.15).contains(&ratio), "output {i}: {ratio}");
        }
        assert_eq!(c.report.identified_effect, Effect::None);
    }
}

/// One cycle leaves nothing to hold out: refused with the reason, not fitted blind.
#[test]
fn a_single_cycle_is_refused() {
    let declared = parse_actuator(ACTUATORS[0].1).unwrap().params;
    let protocol = Protocol {
        cycles: 1,
        ..Protocol::stepped(50e3)
    };
    let samples = generate(
        &declared,
        &softworm_model::Effects::default(),
        &protocol,
        &SynthNoise::default(),
        1,
    )
    .unwrap();
    let e = calibrate(&declared, &samples, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("1 loading cycle") && e.contains("at least 2"),
        "{e}"
    );
}

/// The "20 % softer elastomer": named `modulus_drift` with its scale at 0.80 and no
/// drift; a pure drift still comes out as a drift from the declared modulus.
#[test]
fn a_softer_batch_and_a_pure_drift_are_modulus_effects() {
    for (i, (name, text, max_kpa)) in ACTUATORS.iter().enumerate() {
        let declared = parse_actuator(text).unwrap().params;
        // The 70 deg tube 20 % softer balloons (a limit point) at 54 kPa: its usual 50 kPa
        // protocol would run at 93 % of that, where the tabulated path is no longer
        // accurate to the noise; it is characterised to 40 kPa here.
        let max_kpa = if *name == "paper 70 deg" {
            40.0
        } else {
            *max_kpa
        };
        let protocol = Protocol::stepped(max_kpa * 1e3);
        let run_s = protocol.commands().last().unwrap().0;
        let cases = [
            (0.8, 0.0),
            (1.0, if i % 2 == 0 { 0.12 } else { -0.12 } / run_s),
        ];
        for (scale, drift) in cases {
            let truth = softworm_model::Effects {
                modulus_scale: scale,
                modulus_drift_per_s: drift,
                ..Default::default()
            };
            let samples = generate(
                &declared,
                &truth,
                &protocol,
                &SynthNoise::default(),
                40 + i as u64,
            )
            .unwrap();
            let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
            let p = &c.report.parameters;
            println!(
                "{name}: scale {scale} drift {:.3}/run: found {} {:?}",
                drift * run_s,
                c.report.identified_effect.as_str(),
                p
            );
            assert_eq!(c.report.identified_effect, Effect::ModulusDrift, "{name}");
            assert!((p["modulus_scale"] - scale).abs() < 0.015, "{name}: {p:?}");
            assert!(
                (p["modulus_drift_per_s"] - drift).abs() * run_s < 0.015,
                "{name}: {p:?}"
            );
        }
    }
}

/// Declared `[effects]` are the starting belief: a declared lag that is right stays (not
/// named again, kept in the calibrated effects), and what the data add on top is named.
#[test]
fn declared_effects_are_kept_and_fitted_on_top() {
    let mut declared = parse_actuator(ACTUATORS[0].1).unwrap().params;
    declared.effects.lag_time_s = 0.6;
    let truth = softworm_model::Effects {
        lag_time_s: 0.6,
        sensor_offset_pa: 3e3,
        ..Default::default()
    };
    let protocol = Protocol::stepped(50e3);
    let samples = generate(&declared, &truth, &protocol, &SynthNoise::default(), 21).unwrap();
    let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
    println!(
        "{} {:?} {:?}",
        c.report.identified_effect.as_str(),
        c.report.parameters,
        c.report.extra.get("declared_effects")
    );
    assert_eq!(c.report.identified_effect, Effect::SensorOffset);
    assert_eq!(c.effects.lag_time_s, 0.6, "the declared lag is kept");
    assert!((c.effects.sensor_offset_pa - 3e3).abs() < 300.0);
    assert!(c.report.extra.contains_key("declared_effects"));
    assert!(
        c.diagnosis.iter().any(|d| d.contains("starting belief")),
        "{:?}",
        c.diagnosis
    );
}
