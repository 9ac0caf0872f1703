//! `launch-scripts/closed-loop` end to end on one case, with this crate's (debug) binary:
//! two effects at once on the extender, a gauge reading 5 kPa high and a pneumatic lag of
//! 0.6 s, make the nominal controller miss; the bench characterisation and the calibration
//! find both (`combined`), and the calibrated controller inserts. (The other cases run
//! with the script itself; see the README.)

use std::path::Path;
use std::process::Command;

/// Runs the script on `cases` (with `base` as every case's worm, if given) into `dir` and
/// returns the report's JSON text and value; `None` (said out loud) without python3.
fn closed_loop(
    dir: &Path,
    cases: &[&str],
    base: Option<&str>,
) -> Option<(String, serde_json::Value)> {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("skipped: python3 is not installed (the script gathers its reports with it)");
        return None;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cmd = Command::new(root.join("launch-scripts/closed-loop"));
    cmd.arg(dir)
        .args(cases)
        .env("WORMCTL", env!("CARGO_BIN_EXE_wormctl"))
        .env_remove("RUST_LOG");
    if let Some(b) = base {
        cmd.env("CLOSED_LOOP_BASE", root.join(b));
    }
    let o = cmd.output().expect("the script runs");
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(dir.join("closed-loop.json")).unwrap();
    let v = serde_json::from_str(&text).unwrap();
    Some((text, v))
}

#[test]
fn a_hidden_extender_offset_and_lag_are_found_and_the_calibrated_run_inserts() {
    let dir = tempfile::tempdir().unwrap();
    let Some((text, v)) = closed_loop(dir.path(), &["extender-offset-lag"], None) else {
        return;
    };
    let cases = v["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 1, "only the case asked for: {text}");
    let c = &cases[0];
    assert_eq!(c["identified_effect"], "combined", "{text}");
    let mut found: Vec<&str> = c["identified_effects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .collect();
    found.sort_unstable();
    assert_eq!(found, ["pneumatic_lag", "sensor_offset"], "{text}");
    let fitted = c["fitted_value"].as_f64().unwrap();
    assert!((fitted - 0.6).abs() < 0.06, "lag {fitted} s, hidden 0.6 s");
    let offset = c["fitted"]["sensor_offset_kpa"].as_f64().unwrap();
    assert!(
        (offset - 5.0).abs() < 0.5,
        "offset {offset} kPa, hidden 5 kPa"
    );
    assert_eq!(
        c["nominal"]["inserted"], false,
        "the nominal controller should miss: {text}"
    );
    assert_eq!(c["calibrated"]["inserted"], true, "{text}");
    let stroke = |r: &serde_json::Value| {
        r["distance_mm"].as_f64().unwrap() / r["cycles"].as_f64().unwrap().max(1.0)
    };
    // The calibrated gait strokes as planned (6 mm).
    assert!(stroke(&c["calibrated"]) > 5.5, "{text}");
    let md = std::fs::read_to_string(dir.path().join("closed-loop.md")).unwrap();
    assert!(md.contains("| extender-offset-lag |"), "{md}");
}

/// The timed gait (`config/worm-timed.toml` as every case's base) under the calibrated
/// belief, on the two extender cases that went wrong before the gait waited for the
/// extender to let go of the front and stopped venting the front at the plate: a lag of
/// 0.6 s (the front anchor dragged back 7 times as it was released) and a softer extender
/// (holes not found). Calibrated, both insert without a slip.
#[test]
fn the_timed_gait_under_the_calibrated_belief_inserts_without_a_slip() {
    let dir = tempfile::tempdir().unwrap();
    let Some((text, v)) = closed_loop(
        dir.path(),
        &["extender-lag", "extender-softer"],
        Some("config/worm-timed.toml"),
    ) else {
        return;
    };
    let cases = v["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 2, "{text}");
    for c in cases {
        let cal = &c["calibrated"];
        println!(
            "{}: nominal inserted {} slips {}; calibrated inserted {} slips {} in {} s",
            c["case"],
            c["nominal"]["inserted"],
            c["nominal"]["slips"],
            cal["inserted"],
            cal["slips"],
            cal["sim_time_s"]
        );
        assert_eq!(cal["inserted"], true, "{}: {text}", c["case"]);
        assert_eq!(
            cal["slips"],
            serde_json::json!([0, 0, 0, 0]),
            "{}: {text}",
            c["case"]
        );
        assert_eq!(
            cal["faults"],
            serde_json::json!([]),
            "{}: {text}",
            c["case"]
        );
    }
}
