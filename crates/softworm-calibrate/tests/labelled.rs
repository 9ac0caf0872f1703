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
        .find(|f| f.effect == found)
        .map_or(c.heldout_rms_normalized_before, |f| {
            f.heldout_rms_normalized
        });
    // The closest other candidate, to see which effects the data could be mistaken for.
    let runner_up = c
        .candidates
        .iter()
        .find(|f| f.effect != found)
        .map_or(("-", f64::NAN), |f| {
            (f.effect.as_str(), f.heldout_rms_normalized)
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

/// Two effects at once are outside the single-effect library: no candidate explains the
/// data, and the answer must be `unexplained`, not one name said with confidence.
#[test]
fn two_effects_at_once_are_unexplained() {
    let combos = [
        (
            "twister",
            include_str!("../../../config/actuators/worm-twister.toml"),
            80.0,
            softworm_model::Effects {
                relaxation_fraction: 0.2,
                relaxation_time_s: 1.5,
                fiber_angle_offset_rad: 4f64.to_radians(),
                ..Default::default()
            },
        ),
        (
            "paper 30 deg",
            include_str!("../../../config/actuators/paper-alpha-30.toml"),
            50.0,
            softworm_model::Effects {
                sensor_offset_pa: 4e3,
                lag_time_s: 0.8,
                ..Default::default()
            },
        ),
    ];
    for (name, text, max_kpa, truth) in combos {
        let declared = parse_actuator(text).unwrap().params;
        let protocol = Protocol::stepped(max_kpa * 1e3);
        let samples = generate(&declared, &truth, &protocol, &SynthNoise::default(), 9).unwrap();
        let c = calibrate(&declared, &samples, &mut |_| {}).unwrap();
        let best = &c.candidates[0];
        println!(
            "{name}: found {}, best {} at {:.2} x noise (nominal {:.2})",
            c.report.identified_effect.as_str(),
            best.effect.as_str(),
            best.heldout_rms_normalized,
            c.heldout_rms_normalized_before
        );
        assert_eq!(c.report.identified_effect, Effect::Unexplained, "{name}");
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
