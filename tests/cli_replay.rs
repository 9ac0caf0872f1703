//! `wormctl replay`: a tube run recorded with `--mcap` replays bit for bit (both gaits); a
//! recording whose controller setup was changed (the first step re-encoded by Python's
//! `mcap_ros2`, the file written by Python's `mcap`) is replayed with its differences listed
//! and exit 3; a recording with nothing to replay, or not a recording, is refused with
//! exit 2. (wormd's recordings: tests/wormd.rs.)

mod support;

use std::path::Path;
use std::process::Command;
use support::{python_with_mcap_readers, read_mcap};

fn wormctl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wormctl"))
}

fn record(dir: &Path, name: &str, extra: &[&str]) -> std::path::PathBuf {
    let mcap = dir.join(format!("{name}.mcap"));
    let out = wormctl()
        .args(["sim", "tube-run", "--quiet", "--mcap"])
        .arg(&mcap)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    mcap
}

fn replay(mcap: &Path, json: &Path) -> (Option<i32>, String, serde_json::Value) {
    let out = wormctl()
        .arg("replay")
        .arg(mcap)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let v = std::fs::read_to_string(json)
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(serde_json::Value::Null);
    (out.status.code(), text, v)
}

#[test]
fn a_recorded_tube_run_replays_bit_for_bit_on_both_gaits() {
    let dir = tempfile::tempdir().unwrap();
    let timed = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/worm-timed.toml");
    for (name, extra) in [
        ("sequential", vec!["--seed", "3"]),
        ("timed", vec!["--config", timed, "--hole-offset-deg", "-40"]),
    ] {
        let mcap = record(dir.path(), name, &extra);
        let (code, text, v) = replay(&mcap, &dir.path().join(format!("{name}.json")));
        println!("{name}: {text}");
        assert_eq!(code, Some(0), "{text}");
        assert!(text.contains("bit for bit"), "{text}");
        assert_eq!(v["identical"], true);
        assert_eq!(v["replayed_inserted"], true);
        // 1 kHz control from t = 0 to the end of the run.
        let steps = v["steps"].as_u64().unwrap();
        assert!(steps > 10_000, "{steps}");
        if let Some(py) = python_with_mcap_readers() {
            // Both Python readers decode the steps: one message per step, the declared type.
            let r = read_mcap(&py, &mcap);
            assert_eq!(
                r["mcap"]["types"]["/softworm/controller_steps"],
                "softworm_interfaces/msg/ControllerStep"
            );
            assert_eq!(r["mcap"]["counts"]["/softworm/controller_steps"], steps);
        } else {
            println!("skipped the Python readers: tests/setup-python installs them");
        }
    }
}

#[test]
fn a_changed_setup_is_replayed_with_its_differences_and_nothing_to_replay_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let not_mcap = dir.path().join("not.mcap");
    std::fs::write(&not_mcap, b"this is not a recording").unwrap();
    let (code, text, _) = replay(&not_mcap, &dir.path().join("x.json"));
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("not an MCAP"), "{text}");
    assert!(!dir.path().join("x.json").exists());

    let Some(py) = python_with_mcap_readers() else {
        println!(
            "skipped: no Python MCAP readers (tests/setup-python installs them; run-all does)"
        );
        return;
    };
    let mcap = record(dir.path(), "run", &[]);
    let tamper = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/py/replay_tamper.py"
    );
    let copy = |mode: &str| {
        let out = dir.path().join(format!("{mode}.mcap"));
        let st = Command::new(&py)
            .arg(tamper)
            .arg(&mcap)
            .arg(&out)
            .arg(mode)
            .status()
            .unwrap();
        assert!(st.success());
        out
    };
    // A 25 % longer stroke in the setup: the plan's pressures change, so the commands part
    // once the first anchor fills, and the replay says where.
    let (code, text, v) = replay(&copy("stroke"), &dir.path().join("stroke.json"));
    println!("{text}");
    assert_eq!(code, Some(3), "{text}");
    assert_eq!(v["identical"], false);
    let first = &v["differences"][0];
    assert!(first["step"].as_u64().unwrap() > 0, "{first}");
    assert!(v["differing_steps"].as_u64().unwrap() > 0);
    assert!(
        text.contains("recorded") && text.contains("replayed"),
        "{text}"
    );
    // Without the first step's events nothing builds the controller.
    let (code, text, _) = replay(&copy("no-setup"), &dir.path().join("none.json"));
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("nothing to replay"), "{text}");
    assert!(!dir.path().join("none.json").exists());
}
