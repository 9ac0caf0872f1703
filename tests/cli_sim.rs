//! End-to-end: `wormctl sim tube-run` as a user runs it.

use std::path::PathBuf;
use std::process::Command;

fn wormctl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wormctl"))
}

fn config(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(p)
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn default_tube_run_reaches_the_end_and_writes_json_plot_and_csv() {
    let dir = tempfile::tempdir().unwrap();
    let (j, png, csv) = (
        dir.path().join("run.json"),
        dir.path().join("run.png"),
        dir.path().join("trace.csv"),
    );
    let out = wormctl()
        .args(["sim", "tube-run", "--quiet", "--config"])
        .arg(config("worm.toml"))
        .args(["--seed", "7", "--json"])
        .arg(&j)
        .arg("--plot")
        .arg(&png)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&j);
    for key in [
        "reached_end",
        "peg_inserted",
        "distance_m",
        "sim_time_s",
        "cycles",
        "mean_speed_mm_s",
        "wall_time_s",
        "realtime_factor",
        "faults",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["reached_end"], true);
    assert_eq!(v["peg_inserted"], true);
    assert_eq!(v["seed"], 7);
    assert!(v["faults"].as_array().unwrap().is_empty());
    assert!(v["distance_m"].as_f64().unwrap() > 0.2);
    assert!(v["realtime_factor"].as_f64().unwrap() > 1.0);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    let trace = std::fs::read_to_string(&csv).unwrap();
    assert!(trace.starts_with("time_s,rear_mm,tip_mm,"));
    assert!(trace.lines().count() > 1000);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("inserted the prongs") && stdout.contains("mm/cycle"),
        "{stdout}"
    );
}

#[test]
fn too_wide_a_tube_and_injected_faults_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("wide.json");
    let out = wormctl()
        .args([
            "sim",
            "tube-run",
            "--quiet",
            "--tube-diameter-mm",
            "20",
            "--json",
        ])
        .arg(&j)
        .output()
        .unwrap();
    assert!(out.status.success());
    let v = json(&j);
    assert_eq!(v["reached_end"], false);
    assert_eq!(v["vented_at_end"], true);
    let f = v["faults"][0].as_str().unwrap();
    assert!(f.starts_with("plan:") && f.contains("too wide"), "{f}");

    let j = dir.path().join("leak.json");
    let out = wormctl()
        .args([
            "sim",
            "tube-run",
            "--quiet",
            "--fault",
            "sensor-dropout:extender:15",
            "--json",
        ])
        .arg(&j)
        .output()
        .unwrap();
    assert!(out.status.success());
    let v = json(&j);
    assert_eq!(v["fault_kinds"][0], "sensor_dropout");
    assert_eq!(v["vented_at_end"], true);
    assert!(String::from_utf8_lossy(&out.stdout).contains("FAULT"));
}

#[test]
fn bad_arguments_exit_2_with_one_line() {
    for args in [
        vec!["sim", "tube-run", "--fault", "gremlin:extender:3"],
        vec!["sim", "tube-run", "--fault", "leak:tail:3"],
        vec!["sim", "tube-run", "--fault", "leak"],
        vec!["sim", "tube-run", "--tube-diameter-mm", "-4"],
        vec!["sim", "tube-run", "--config", "/nonexistent/worm.toml"],
    ] {
        let out = wormctl().args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{err}");
    }
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("worm.toml");
    std::fs::write(&bad, "[gait]\nstroke_mm = -6\n").unwrap();
    let out = wormctl()
        .args(["sim", "tube-run", "--config"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("gait.stroke_mm"));
}
