//! End-to-end: `wormctl sim tube-run` as a user runs it.

mod support;

use std::path::PathBuf;
use std::process::Command;
use support::{python_with_mcap_readers, read_mcap};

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
        .arg("--scene-png")
        .arg(dir.path().join("scene.png"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The scene: a PNG of six panels (two columns of 640 px, three rows of 430 px and a
    // title line).
    let scene = std::fs::read(dir.path().join("scene.png")).unwrap();
    assert_eq!(&scene[1..4], b"PNG");
    let dim = |at: usize| u32::from_be_bytes(scene[at..at + 4].try_into().unwrap());
    assert_eq!((dim(16), dim(20)), (1280, 3 * 430 + 60));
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
    // Exit 3: the program worked, the robot did not (outputs written all the same).
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("did not insert the prongs"));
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
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sensor dropout on extender"));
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

#[test]
fn the_mcap_recording_opens_in_python_mcap_and_rosbags_and_matches_the_trace() {
    let Some(py) = python_with_mcap_readers() else {
        println!(
            "skipped: no Python MCAP readers (tests/setup-python installs them; run-all does)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (mcap, csv, j) = (
        dir.path().join("run.mcap"),
        dir.path().join("trace.csv"),
        dir.path().join("run.json"),
    );
    let out = wormctl()
        .args(["sim", "tube-run", "--quiet", "--seed", "2", "--mcap"])
        .arg(&mcap)
        .arg("--csv")
        .arg(&csv)
        .arg("--json")
        .arg(&j)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = read_mcap(&py, &mcap);
    let m = &v["mcap"];
    assert_eq!(m["profile"], "ros2");
    assert_eq!(
        m["types"]["/softworm/rear_anchor/pressure"],
        "sensor_msgs/msg/FluidPressure"
    );
    assert_eq!(m["types"]["/softworm/gait/stage"], "std_msgs/msg/String");
    // One message per trace row on every sampled topic: the CSV's rows.
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    for topic in [
        "/softworm/extender/setpoint",
        "/softworm/sim/twister/cavity_pressure",
        "/softworm/sim/tip_position_m",
    ] {
        assert_eq!(m["counts"][topic], rows.len(), "{topic}");
    }
    // The same numbers as the CSV (which rounds to 0.1 Pa and 0.1 um).
    let last = rows.last().unwrap();
    let commanded_extender_pa = last[12].parse::<f64>().unwrap() * 1e3;
    let got = m["last"]["/softworm/extender/setpoint"]["pa"]
        .as_f64()
        .unwrap();
    assert!(
        (got - commanded_extender_pa).abs() < 0.1,
        "{got} vs {commanded_extender_pa}"
    );
    let tip_m = last[2].parse::<f64>().unwrap() / 1e3;
    let got = m["last"]["/softworm/sim/tip_position_m"].as_f64().unwrap();
    assert!((got - tip_m).abs() < 1e-6, "{got} vs {tip_m}");
    let stamp = &m["last"]["/softworm/extender/setpoint"];
    assert_eq!(stamp["stamp_ns"], stamp["log_time_ns"]);
    assert_eq!(stamp["frame_id"], "extender");
    // The run's story: it ends inserted, and the report is the JSON report.
    assert_eq!(m["last"]["/softworm/gait/stage"], "inserted");
    let report: serde_json::Value =
        serde_json::from_str(m["last"]["/softworm/run_report"].as_str().unwrap()).unwrap();
    assert_eq!(report["peg_inserted"], json(&j)["peg_inserted"]);
    assert_eq!(report["cycles"], json(&j)["cycles"]);
    assert_eq!(m["metadata"]["softworm.run"]["seed"], "2");
    // The worm in 3D at 10 Hz: one /tf and one scene per 0.1 s of the run, every frame a
    // child of `tube`, the tip at the plate's y after the bend.
    assert_eq!(m["types"]["/tf"], "tf2_msgs/msg/TFMessage");
    assert_eq!(
        m["types"]["/softworm/scene"],
        "visualization_msgs/msg/MarkerArray"
    );
    let end_s = rows.last().unwrap()[0].parse::<f64>().unwrap();
    let n = m["counts"]["/tf"].as_u64().unwrap() as f64;
    assert!((n - end_s / 0.1).abs() <= 2.0, "{n} /tf in {end_s} s");
    assert_eq!(m["counts"]["/tf"], m["counts"]["/softworm/scene"]);
    let tf = &m["last"]["/tf"]["tf"];
    for f in ["rear_anchor", "extender", "front_anchor", "twister", "tip"] {
        assert_eq!(tf[f][0], "tube", "{tf}");
    }
    assert!(tf["tip"][2].as_f64().unwrap() > 0.13, "{tf}");
    assert_eq!(
        m["last"]["/softworm/scene"]["markers"],
        serde_json::json!(["contact", "holes", "plate", "prongs", "segments", "tube"])
    );
    assert!(
        v["problems"].as_array().unwrap().is_empty(),
        "{}",
        v["problems"]
    );
}

/// An output that cannot be written is found before the run (issue 11: outputs are
/// checked before any work), so no run is wasted and no other output is half-made.
#[test]
fn an_unwritable_output_is_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let (j, csv) = (dir.path().join("run.json"), dir.path().join("trace.csv"));
    let bad = dir.path().join("no-such-folder").join("run.mcap");
    let out = wormctl()
        .args(["sim", "tube-run", "--quiet", "--mcap"])
        .arg(&bad)
        .arg("--json")
        .arg(&j)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("run.mcap"), "names the output: {stderr}");
    assert!(
        stderr.contains("no-such-folder"),
        "names the folder: {stderr}"
    );
    assert!(!j.exists() && !csv.exists(), "nothing written");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "no temp");
}

#[test]
fn sim_limit_gives_the_plant_limited_speed_and_its_sweeps() {
    let dir = tempfile::tempdir().unwrap();
    let (j, csv, png) = (
        dir.path().join("limit.json"),
        dir.path().join("limit.csv"),
        dir.path().join("limit.png"),
    );
    let out = wormctl()
        .args(["sim", "limit", "--quiet", "--config"])
        .arg(config("worm.toml"))
        .arg("--json")
        .arg(&j)
        .arg("--csv")
        .arg(&csv)
        .arg("--plot")
        .arg(&png)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("plant-limited crawl"), "{text}");
    let rows = json(&j);
    let rows = rows.as_array().unwrap();
    let speed = |sweep: &str, value: f64| {
        rows.iter()
            .find(|r| r["sweep"] == sweep && r["value"].as_f64() == Some(value))
            .and_then(|r| r["speed_m_per_s"].as_f64())
    };
    let base = speed("scenario", 0.0).unwrap();
    // Overlap only removes time, and the transitions are the plant's, not a constant's.
    let r0 = &rows[0];
    assert!(r0["cycle_s"].as_f64().unwrap() <= r0["sequential_cycle_s"].as_f64().unwrap());
    assert!(speed("stroke_mm", 8.0).unwrap() > base && base > speed("stroke_mm", 4.0).unwrap());
    assert!(speed("safety_factor", 2.5).unwrap() < base);
    assert!(speed("line_length_factor", 2.0).unwrap() < base);
    // A stroke the plan refuses is a row with its reason, not a missing row or a crash.
    let refused = rows
        .iter()
        .find(|r| r["sweep"] == "stroke_mm" && r["value"].as_f64() == Some(12.0))
        .unwrap();
    assert!(
        refused["error"].as_str().unwrap().contains("stroke"),
        "{refused}"
    );
    let csv_text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(csv_text.lines().count(), rows.len() + 1);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);

    // --gait: the configured gait through the tube beside its limit (the timed worm here).
    let out = wormctl()
        .args([
            "sim",
            "limit",
            "--quiet",
            "--no-sweep",
            "--gait",
            "--config",
        ])
        .arg(config("worm-timed.toml"))
        .arg("--json")
        .arg(&j)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("the gait (timed) through the tube"), "{text}");
    let rows = json(&j);
    let r0 = &rows.as_array().unwrap()[0];
    let gait = r0["gait_speed_mm_s"].as_f64().unwrap();
    assert!(gait > 0.0 && gait < r0["speed_m_per_s"].as_f64().unwrap() * 1e3);
    assert_eq!(r0["gait_inserted"], true);
}

#[test]
fn sim_pull_out_sets_the_plants_grip_beside_the_models() {
    let dir = tempfile::tempdir().unwrap();
    let (j, csv) = (dir.path().join("pull.json"), dir.path().join("pull.csv"));
    let out = wormctl()
        .args(["sim", "pull-out", "--config"])
        .arg(config("worm.toml"))
        .args(["--anchor", "rear", "--pressure-kpa", "80,110,130", "--json"])
        .arg(&j)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("pull-out of the rear anchor"), "{text}");
    assert!(text.contains("plant pull-out [N]"), "{text}");
    let v = json(&j);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    let drag = v["segment_drag_n"].as_f64().unwrap();
    // Below contact onset the model holds nothing and the plant only the four segments' drag.
    assert_eq!(rows[0]["model_hold_n"].as_f64(), Some(0.0));
    assert!(rows[0]["ratio"].is_null());
    assert!((rows[0]["pull_out_n"].as_f64().unwrap() - 4.0 * drag).abs() < 2e-3);
    // Above it the plant holds the model's grip plus the three vented segments' drag (the
    // softworm-sim pull_out test gives the tolerance's reasons).
    for r in &rows[1..] {
        let model = r["model_hold_n"].as_f64().unwrap();
        let plant = r["pull_out_n"].as_f64().unwrap();
        assert!(model > 1.0, "{r}");
        assert!((plant - model - 3.0 * drag).abs() < 0.02, "{r}");
        assert!(r["ratio"].as_f64().unwrap() > 1.0);
    }
    let csv_text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(csv_text.lines().count(), 4, "{csv_text}");
    assert!(csv_text.starts_with("anchor,setpoint_kpa,cavity_kpa"));

    // The default pressures: from below the onset to the anchor's limit.
    let out = wormctl()
        .args(["sim", "pull-out", "--anchor", "front", "--json"])
        .arg(&j)
        .output()
        .unwrap();
    assert!(out.status.success());
    let rows = json(&j)["rows"].as_array().unwrap().clone();
    assert!(rows.len() >= 4, "{rows:?}");
    assert_eq!(rows.last().unwrap()["setpoint_pa"].as_f64(), Some(150e3));
    assert_eq!(rows[0]["anchor"], "front anchor");
}

#[test]
fn sim_pull_out_refuses_what_it_cannot_test_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("pull.json");
    for (args, says) in [
        (&["--pressure-kpa", "160"][..], "limit of 150.0 kPa"),
        (&["--pressure-kpa", "-5"][..], "must be a number >= 0"),
        (&["--rate-n-per-s", "0"][..], "--rate-n-per-s"),
        (&["--rate-n-per-s", "1000"][..], "within 0.01 and 100 N/s"),
        (&["--rate-n-per-s", "0.015"][..], "too slow"),
        (&["--anchor", "extender"][..], "possible values"),
    ] {
        let out = wormctl()
            .args(["sim", "pull-out"])
            .args(args)
            .arg("--json")
            .arg(&j)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!j.exists(), "{args:?}: nothing written");
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "no temp");
}
