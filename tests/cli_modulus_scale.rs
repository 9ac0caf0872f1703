//! The "20 % softer elastomer", end to end: a plant whose extender is a batch 20 %
//! softer than declared (`[plant_truth.extender] modulus_scale = 0.8` in `worm.toml`),
//! characterised by `wormctl sim characterize`, is calibrated as `modulus_drift` with its
//! scale at 0.80 and no drift, and the calibrated actuator file carries `modulus_scale`.

#[path = "support/cli.rs"]
mod cli;

use cli::{repo, s, wormctl};
use softworm_formats::{CalibrationReport, Effect, parse_actuator};

#[test]
fn a_softer_batch_in_the_plant_is_calibrated_as_a_modulus_scale() {
    let dir = tempfile::tempdir().unwrap();
    // The default worm with absolute actuator paths, and a softer extender in the plant.
    let text = std::fs::read_to_string(repo("config/worm.toml"))
        .unwrap()
        .replace(
            "actuator = \"actuators/",
            &format!("actuator = \"{}/", s(&repo("config/actuators"))),
        )
        + "\n[plant_truth.extender]\nmodulus_scale = 0.8\n";
    let config = dir.path().join("worm.toml");
    std::fs::write(&config, text).unwrap();
    let rig = dir.path().join("rig");
    let o = wormctl(&[
        "sim",
        "characterize",
        "--segment",
        "extender",
        "--config",
        s(&config),
        "--out",
        s(&rig),
        "--seed",
        "4",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (json, cal) = (dir.path().join("r.json"), dir.path().join("cal.toml"));
    let o = wormctl(&[
        "calibrate",
        s(&rig),
        "--json",
        s(&json),
        "--out-actuator",
        s(&cal),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = CalibrationReport::parse(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        r.identified_effect,
        Effect::ModulusDrift,
        "{:?}",
        r.parameters
    );
    let scale = r.parameters["modulus_scale"];
    let drift = r.parameters["modulus_drift_per_s"];
    assert!(
        (scale - 0.8).abs() < 0.01,
        "modulus scale {scale}, hidden 0.8"
    );
    // No drift: below 0.5 % of the modulus over the whole run.
    let csv = std::fs::read_to_string(rig.join("samples.csv")).unwrap();
    let time = |line: &str| line.split(',').next().unwrap().parse::<f64>().unwrap();
    let lines: Vec<&str> = csv.lines().skip(1).collect();
    let run_s = time(lines[lines.len() - 1]) - time(lines[0]);
    assert!(
        drift.abs() * run_s < 0.005,
        "drift {drift} /s over {run_s} s"
    );
    let calibrated = parse_actuator(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    assert!((calibrated.params.effects.modulus_scale - scale).abs() < 1e-6);
}
