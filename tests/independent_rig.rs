//! `wormctl calibrate DIR --json OUT` on data from a generator that shares no code with
//! softworm's own (`tests/support/independent_rig.py`: its own protocol, regulator, dynamics,
//! gauge and camera; only the static physics from `wormctl model sweep`), with effects of the
//! library and effects outside it. The thresholds: the right effect in >= 90 % of
//! the sets with an effect of the library, `none` mistaken for an effect in <= 10 %, a named
//! effect's held-out RMS down 3x or to within 3x the noise, and an effect outside the
//! library never named (`unexplained`, or `none` where it stays within the noise).

#[path = "support/python.rs"]
mod python;

use softworm_formats::{CalibrationReport, Effect};
use std::path::Path;
use std::process::Command;

fn repo() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Outcome {
    folder: String,
    truth: String,
    outside: bool,
    found: Effect,
    before: f64,
    after: f64,
}

fn calibrate(dir: &Path, folder: &str) -> (Effect, f64, f64) {
    let json = dir.join(format!("{folder}.json"));
    let o = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .arg("calibrate")
        .arg(dir.join(folder))
        .arg("--json")
        .arg(&json)
        .env_remove("RUST_LOG")
        .output()
        .expect("wormctl runs");
    assert!(
        o.status.success(),
        "{folder}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r = CalibrationReport::parse(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let before = r.extra["heldout_rms_noise_ratio_before"].as_f64().unwrap();
    let after = r
        .candidates
        .iter()
        .find(|c| c.effect == r.identified_effect)
        .and_then(|c| c.extra["heldout_rms_noise_ratio"].as_f64())
        .unwrap_or(before);
    (r.identified_effect, before, after)
}

#[test]
fn calibration_holds_on_an_independent_generator() {
    let Some(py) = python::python_with("json, math, random, subprocess") else {
        println!("skipped: no python3 (tests/run-all provides one)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(&py)
        .arg(repo().join("tests/support/independent_rig.py"))
        .arg("--wormctl")
        .arg(env!("CARGO_BIN_EXE_wormctl"))
        .arg("--repo")
        .arg(repo())
        .arg("--out")
        .arg(dir.path())
        .args(["--seed", "11", "--count", "36"])
        .output()
        .expect("python runs");
    assert!(
        o.status.success(),
        "generator: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("labels.json")).unwrap())
            .unwrap();
    let mut outcomes = Vec::new();
    for l in labels.as_array().unwrap() {
        let folder = l["folder"].as_str().unwrap().to_string();
        let (found, before, after) = calibrate(dir.path(), &folder);
        let o = Outcome {
            truth: l["effect"].as_str().unwrap().to_string(),
            outside: l["outside_library"].as_bool().unwrap(),
            folder,
            found,
            before,
            after,
        };
        println!(
            "{:40} truth {:18} found {:18} nominal {:6.2} x noise, after {:5.2}; {}",
            o.folder,
            o.truth,
            o.found.as_str(),
            o.before,
            o.after,
            l["truth"]
        );
        outcomes.push(o);
    }
    assert!(outcomes.len() >= 20);
    let library: Vec<&Outcome> = outcomes.iter().filter(|o| !o.outside).collect();
    let right = library
        .iter()
        .filter(|o| o.found.as_str() == o.truth)
        .count();
    let nones: Vec<&&Outcome> = library.iter().filter(|o| o.truth == "none").collect();
    let none_mistaken = nones.iter().filter(|o| o.found != Effect::None).count();
    let named_outside: Vec<&Outcome> = outcomes
        .iter()
        .filter(|o| o.outside && !matches!(o.found, Effect::None | Effect::Unexplained))
        .collect();
    println!(
        "library: right {right}/{}, none mistaken {none_mistaken}/{}; outside the library named: {}",
        library.len(),
        nones.len(),
        named_outside.len()
    );
    assert!(
        right as f64 >= 0.9 * library.len() as f64,
        "right {right}/{}",
        library.len()
    );
    assert!(none_mistaken as f64 <= 0.1 * nones.len() as f64);
    for o in &outcomes {
        if !matches!(o.found, Effect::None | Effect::Unexplained) {
            assert!(
                o.before / o.after.max(1e-12) >= 3.0 || o.after <= 3.0,
                "{}: named {} with held-out {:.2} -> {:.2} x noise",
                o.folder,
                o.found.as_str(),
                o.before,
                o.after
            );
        }
    }
    assert!(
        named_outside.is_empty(),
        "effects outside the library named: {:?}",
        named_outside
            .iter()
            .map(|o| format!("{} as {}", o.folder, o.found.as_str()))
            .collect::<Vec<_>>()
    );
}
