//! End-to-end tests of `wormctl calibrate` on recordings: a stepped session recorded by
//! `wormctl drive --transport sim` on a plant whose rear-anchor gauge reads 8 kPa high
//! (`config/worm-hidden-anchor.toml`), calibrated from the MCAP, exported to a rig-data
//! folder and calibrated again from that; a daemon's rotated, killed recording; and bad
//! sources refused with what is missing named and nothing written.

#[path = "support/operator.rs"]
mod daemon;
#[path = "support/python.rs"]
mod python;

#[path = "support/cli.rs"]
mod cli;

use cli::{repo, s, text, wormctl};
use softworm_formats::{CalibrationReport, Effect};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn report(p: &Path) -> CalibrationReport {
    CalibrationReport::parse(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The report's parameter `k`.
fn param(r: &CalibrationReport, k: &str) -> f64 {
    *r.parameters
        .get(k)
        .unwrap_or_else(|| panic!("no {k} in {:?}", r.parameters))
}

/// Records the stepped protocol on the rear anchor of the plant with the hidden gauge
/// offset: 5 steps to 80 % of its limit and back, 2 cycles, 1.5 s holds (32 s, real time).
fn record_stepped(out: &Path) {
    let o = wormctl(&[
        "drive",
        "--transport",
        "sim",
        "--config",
        s(&repo("config/worm-hidden-anchor.toml")),
        "--protocol",
        "stepped",
        "--segment",
        "rear anchor",
        "--cycles",
        "2",
        "--hold-s",
        "1.5",
        "--no-realtime",
        "--mcap",
        s(out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn a_drive_recording_finds_the_hidden_gauge_offset_and_its_export_gives_the_same_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mcap = d.join("stepped.mcap");
    record_stepped(&mcap);

    // Four segments recorded: which one is for the user to say, and nothing is written.
    let a_json = d.join("a.json");
    let o = wormctl(&["calibrate", s(&mcap), "--json", s(&a_json)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for n in [
        "--segment",
        "rear anchor",
        "extender",
        "twister",
        "front anchor",
    ] {
        assert!(err.contains(n), "{n} not in {err}");
    }
    assert!(!a_json.exists());
    let o = wormctl(&[
        "calibrate",
        s(&mcap),
        "--segment",
        "nose",
        "--json",
        s(&a_json),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("\"nose\" is not in"),
        "{}",
        text(&o)
    );
    assert!(!a_json.exists());

    // The settled end of each hold: the offset is named and close to the truth (8 kPa).
    let rig = d.join("rig");
    let o = wormctl(&[
        "calibrate",
        s(&mcap),
        "--segment",
        "rear anchor",
        "--settle-s",
        "0.5",
        "--json",
        s(&a_json),
        "--export-rig-data",
        s(&rig),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let a = report(&a_json);
    assert_eq!(a.identified_effect, Effect::SensorOffset, "{}", text(&o));
    let offset = param(&a, "sensor_offset_kpa");
    assert!((offset - 8.0).abs() < 0.3, "offset {offset} kPa");
    let gain = param(&a, "sensor_gain");
    assert!((gain - 1.0).abs() < 0.01, "gain {gain}");
    // The exported folder declares the actuator the recording declared, nothing hidden.
    let declared = std::fs::read_to_string(rig.join("actuator.toml")).unwrap();
    assert!(
        declared.contains("plugged") && !declared.contains("effects"),
        "{declared}"
    );

    // Both Python readers see the geometry topics, one message per exported sample.
    let rows = std::fs::read_to_string(rig.join("samples.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    match python::python_with("mcap, mcap_ros2, rosbags") {
        None => println!("skipped: reading the geometry topics (no Python MCAP readers)"),
        Some(py) => {
            let o = Command::new(py)
                .arg(repo("tests/py/mcap_messages.py"))
                .arg(&mcap)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", text(&o));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            for reader in ["mcap", "rosbags"] {
                for topic in [
                    "/softworm/rear_anchor/axial_stretch",
                    "/softworm/rear_anchor/radial_stretch",
                    "/softworm/rear_anchor/twist_rad_per_m",
                ] {
                    let n = v[s(&mcap)][reader]["messages"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .filter(|m| m[0] == topic)
                        .count();
                    assert_eq!(n, rows, "{reader}: {topic}");
                }
            }
        }
    }

    // The same data as a rig-data folder: the same report.
    let b_json = d.join("b.json");
    let o = wormctl(&[
        "calibrate",
        s(&rig),
        "--settle-s",
        "0.5",
        "--json",
        s(&b_json),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let b = report(&b_json);
    assert_eq!(b.identified_effect, a.identified_effect);
    for (k, v) in &a.parameters {
        let w = param(&b, k);
        assert!((v - w).abs() <= 1e-6 * v.abs().max(1.0), "{k}: {v} vs {w}");
    }
    for (x, y) in [
        (
            a.heldout_rms_after.radial_stretch,
            b.heldout_rms_after.radial_stretch,
        ),
        (
            a.heldout_rms_after.axial_stretch,
            b.heldout_rms_after.axial_stretch,
        ),
    ] {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert!((x - y).abs() <= 1e-6 * x.abs(), "{x} vs {y}");
    }

    // Every sample, transients included: the offset is still in the best model and as
    // close (the supply line's lag in the transients is a second effect, taken by a second
    // member or left `unexplained`).
    let c_json = d.join("c.json");
    let o = wormctl(&[
        "calibrate",
        s(&mcap),
        "--segment",
        "rear_anchor",
        "--json",
        s(&c_json),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let c = report(&c_json);
    let best = &c.candidates[0];
    println!(
        "transients included: {} {:?}, best {:?}",
        c.identified_effect.as_str(),
        c.effects_found(),
        best.effects
    );
    assert!(
        best.effects.contains(&Effect::SensorOffset),
        "{:?}",
        c.candidates
    );
    assert!(
        c.effects_found().contains(&Effect::SensorOffset)
            || c.identified_effect == Effect::Unexplained,
        "{:?}",
        c.effects_found()
    );
    let offset = best.extra["parameters"]["sensor_offset_kpa"]
        .as_f64()
        .expect("the candidate's offset");
    assert!((offset - 8.0).abs() < 0.3, "offset {offset} kPa");

    // A recording cut short (a killed drive) is read as `wormctl recover` would, and says so.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 4 / 5]).unwrap();
    let o = wormctl(&[
        "calibrate",
        s(&cut),
        "--segment",
        "rear anchor",
        "--settle-s",
        "0.5",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("unfinished, no footer"),
        "{}",
        text(&o)
    );
}

#[test]
fn sources_without_what_calibration_needs_are_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("r.json");
    let refused = |args: &[&str], needle: &str| {
        let mut all = vec!["calibrate"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--json", s(&out)]);
        let o = wormctl(&all);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle:?} not in {err}");
        assert!(!out.exists(), "an output was written");
    };
    // Not MCAP at all.
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, "time_s,pressure_cmd_kpa\n").unwrap();
    refused(&[s(&junk)], "not an MCAP recording");
    // A folder with neither rig data nor recordings.
    let empty = d.join("empty");
    std::fs::create_dir(&empty).unwrap();
    refused(&[s(&empty)], "neither a rig-data folder");
    // A tube run's recording: no declared actuators and no tracked geometry.
    let run = d.join("run.mcap");
    let o = wormctl(&["sim", "tube-run", "--mcap", s(&run)]);
    assert!(matches!(o.status.code(), Some(0) | Some(3)), "{}", text(&o));
    refused(
        &[s(&run), "--segment", "rear anchor"],
        "declares no actuator for segment \"rear anchor\"",
    );
    let anchor = repo("config/actuators/worm-rear-anchor.toml");
    refused(
        &[
            s(&run),
            "--segment",
            "rear anchor",
            "--actuator",
            s(&anchor),
        ],
        "/softworm/rear_anchor/{axial_stretch,radial_stretch,twist_rad_per_m}",
    );
    // --segment on a rig-data folder, which holds one actuator.
    refused(
        &[s(&repo("config/rig-data/example")), "--segment", "x"],
        "--segment is for recordings",
    );
}

/// `wormd` on the simulated worm (its own tracker), recording into files of 4 s, held at
/// steps on the rear anchor through `wormctl set-pressure`, then killed: the folder of
/// rotated files, the last unfinished, loads as one recording.
#[test]
fn a_killed_daemons_rotated_recording_loads_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let p = daemon::prefix("calmcap");
    let (mut d, _) = daemon::start_with(&p, &["--autostart", "--record-dir", s(&rec)], |t| {
        t.replace("max_file_s = 600.0", "max_file_s = 4.0")
    });
    for kpa in [0, 30, 60, 90, 60, 30, 0, 30, 60, 90, 60, 30, 0] {
        let o = daemon::ctl(&p, &["set-pressure", "rear anchor", &kpa.to_string()]);
        assert!(o.status.success(), "{}", text(&o));
        std::thread::sleep(Duration::from_millis(1200));
    }
    // Past the last flush interval, then SIGKILL: the open file keeps no footer.
    d.child.kill().unwrap();
    let _ = d.child.wait();
    let files: Vec<PathBuf> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(files.len() >= 3, "{files:?}");

    let json = dir.path().join("d.json");
    let o = wormctl(&["calibrate", s(&rec), "--json", s(&json)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("records 4 segments"),
        "{}",
        text(&o)
    );
    let o = wormctl(&[
        "calibrate",
        s(&rec),
        "--segment",
        "rear_anchor",
        "--settle-s",
        "0.5",
        "--json",
        s(&json),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains(&format!("({} files) [rear anchor]", files.len())),
        "{out}"
    );
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("unfinished, no footer"),
        "{}",
        text(&o)
    );
    // worm.toml hides nothing: the declared model explains the data.
    let r = report(&json);
    assert_eq!(r.identified_effect, Effect::None, "{}", text(&o));
}

#[test]
fn drive_refuses_a_stepped_protocol_it_cannot_run_before_connecting() {
    let refused = |args: &[&str], needle: &str| {
        let mut all = vec!["drive", "--no-realtime"];
        all.extend_from_slice(args);
        let o = wormctl(&all);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle:?} not in {err}");
    };
    refused(
        &["--transport", "sim", "--protocol", "stepped"],
        "needs --segment (one of: rear anchor, extender, front anchor, twister)",
    );
    refused(
        &[
            "--transport",
            "sim",
            "--protocol",
            "stepped",
            "--segment",
            "nose",
        ],
        "--segment \"nose\": the worm has",
    );
    refused(
        &[
            "--transport",
            "sim",
            "--protocol",
            "stepped",
            "--segment",
            "extender",
            "--max-kpa",
            "130",
        ],
        "at most extender's limit 120.0 kPa",
    );
    refused(
        &[
            "--transport",
            "sim",
            "--protocol",
            "stepped",
            "--segment",
            "extender",
            "--hold-s",
            "0",
        ],
        "--hold-s must be 0.2 to 600 s",
    );
    refused(&["--transport", "serial"], "--device is needed");
    refused(
        &["--transport", "sim", "--segment", "extender"],
        "belong to --protocol stepped",
    );
}
