//! `wormctl recover` end to end: a recording process killed with SIGKILL (as `kill -9` of the
//! daemon) is recovered, and both Python readers find every message stamped more than one
//! second before the kill; the command's refusals (output = input, not an MCAP file, a
//! missing input) exit 2 with the reason and leave no file behind.
//!
//! The recording process is this test binary itself, re-run with only the ignored test
//! `recording_child` selected: it records the live frame mix through
//! `softworm_record::RotatingRecorder` exactly as the daemon will, until it is killed.

mod support;

use softworm_record::events::Event;
use softworm_record::{
    Attachment, FluidPressure, Header, LIVE_FLUSH_INTERVAL_NS, RotatingRecorder, RotationPolicy,
    Time, topics,
};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use support::python_with_mcap_readers;

const SEGMENTS: [&str; 4] = ["rear anchor", "extender", "front anchor", "twister"];
const CHILD_ENV: &str = "SOFTWORM_RECORDING_CHILD_OUT";

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn wormctl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wormctl"))
}

/// The recording process of the kill test (run by it; fails when run without its output
/// path). Records 1 kHz frames: per segment the measured and the commanded pressure with
/// value = frame number, and an event every 100 frames, until killed.
#[test]
#[ignore = "the process that the kill test starts and kills; run by it"]
fn recording_child() {
    let path = std::env::var(CHILD_ENV).expect("the kill test sets the output path");
    let factory = move |_i: u32| std::fs::File::create(&path).map(std::io::BufWriter::new);
    let mut rec = RotatingRecorder::new(
        factory,
        RotationPolicy::default(),
        Some(LIVE_FLUSH_INTERVAL_NS),
    )
    .unwrap();
    let t0 = now_ns();
    rec.metadata(
        "softworm.run",
        BTreeMap::from([("segments".to_string(), SEGMENTS.join(","))]),
    )
    .unwrap();
    rec.attach(Attachment::toml(
        "worm.toml",
        "[tube]\nbore_mm = 13.0\n",
        t0,
    ))
    .unwrap();
    let mut channels = Vec::new();
    for s in SEGMENTS {
        channels.push((
            s,
            rec.channel::<FluidPressure>(&topics::segment(s, topics::PRESSURE))
                .unwrap(),
            rec.channel::<FluidPressure>(&topics::segment(s, topics::SETPOINT))
                .unwrap(),
        ));
    }
    let mut out = std::io::stdout();
    let start = std::time::Instant::now();
    for frame in 0u64.. {
        let t = now_ns();
        for (name, measured, commanded) in &channels {
            let msg = FluidPressure {
                header: Header {
                    stamp: Time::from_nanos(t),
                    frame_id: name.to_string(),
                },
                fluid_pressure: frame as f64,
                variance: 0.0,
            };
            rec.write(*measured, t, &msg).unwrap();
            rec.write(*commanded, t, &msg).unwrap();
        }
        if frame % 100 == 0 {
            let ev = Event::Lifecycle {
                transition: "tick".into(),
                from: "active".into(),
                to: "active".into(),
            };
            rec.write_on(ev.topic(), t, &ev.message()).unwrap();
        }
        rec.flush_if_due(now_ns()).unwrap();
        if frame == 0 {
            writeln!(out, "recording").unwrap();
            out.flush().unwrap();
        }
        // 1 kHz on average: sleep to the next millisecond of the schedule.
        let next = Duration::from_millis(frame + 1);
        if let Some(wait) = next.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
    }
}

#[test]
fn a_recording_killed_with_sigkill_is_recovered_and_both_readers_find_everything_older_than_1_s() {
    let Some(py) = python_with_mcap_readers() else {
        println!(
            "skipped: no Python MCAP readers (tests/setup-python installs them; run-all does)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let killed = dir.path().join("killed.mcap");
    let recovered = dir.path().join("recovered.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "recording_child",
            "--exact",
            "--ignored",
            "--nocapture",
            "--quiet",
        ])
        .env(CHILD_ENV, &killed)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut first = String::new();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    while !first.contains("recording") {
        first.clear();
        assert!(
            stdout.read_line(&mut first).unwrap() > 0,
            "the child ended before recording"
        );
    }
    std::thread::sleep(Duration::from_millis(3300));
    let kill_ns = now_ns();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let out = wormctl()
        .args(["recover"])
        .arg(&killed)
        .arg(&recovered)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{report}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(report.contains("had no footer"), "{report}");
    assert!(report.contains("messages recovered:"), "{report}");
    println!("{report}");

    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/py/mcap_messages.py"
    );
    let read = Command::new(&py)
        .arg(script)
        .arg(&recovered)
        .output()
        .unwrap();
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    let file = &v[recovered.to_str().unwrap()];
    assert_eq!(file["mcap"]["profile"], "ros2");
    assert_eq!(file["mcap"]["attachments"][0][0], "worm.toml");
    for reader in ["mcap", "rosbags"] {
        let msgs = file[reader]["messages"].as_array().unwrap();
        for s in SEGMENTS {
            for what in [topics::PRESSURE, topics::SETPOINT] {
                let topic = topics::segment(s, what);
                let mine: Vec<(u64, f64)> = msgs
                    .iter()
                    .filter(|m| m[0] == topic.as_str())
                    .map(|m| (m[1].as_u64().unwrap(), m[2].as_f64().unwrap()))
                    .collect();
                // Frames 0, 1, 2, ... with none missing and none twice...
                for (k, (_, value)) in mine.iter().enumerate() {
                    assert_eq!(*value, k as f64, "{reader} {topic}: frame {k}");
                }
                // ... up to a frame stamped within the last second before the kill, so
                // that every frame stamped earlier is among them.
                let last_ns = mine.last().unwrap().0;
                assert!(
                    last_ns + 1_000_000_000 >= kill_ns,
                    "{reader} {topic}: the last frame is {:.3} s before the kill",
                    (kill_ns - last_ns) as f64 * 1e-9
                );
                assert!(mine.len() > 1000, "{reader} {topic}: {}", mine.len());
                if topic.ends_with("rear_anchor/pressure") {
                    println!(
                        "{reader}: {} frames, the last {:.3} s before the kill",
                        mine.len(),
                        (kill_ns - last_ns) as f64 * 1e-9
                    );
                }
            }
        }
    }
    assert_eq!(
        file["mcap"]["messages"], file["rosbags"]["messages"],
        "the two readers agree message for message"
    );
}

fn expect_refusal(args: &[&Path], what: &str) {
    let out = wormctl().arg("recover").args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: {stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(stderr.contains(what), "{stderr}");
}

#[test]
fn recover_refuses_the_input_as_output_non_mcap_and_missing_input_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "not a recording\n").unwrap();
    let out = dir.path().join("out.mcap");
    expect_refusal(&[&text, &out], "not an MCAP file");
    expect_refusal(&[&text, &text], "is the input");
    // The same file by another spelling.
    let other = dir.path().join(".").join("notes.txt");
    expect_refusal(&[&text, &other], "is the input");
    expect_refusal(&[&dir.path().join("missing.mcap"), &out], "cannot open");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["notes.txt"], "no output or temporary file is left");
    assert_eq!(std::fs::read(&text).unwrap(), b"not a recording\n");
}

#[test]
fn recover_replaces_an_existing_output_only_on_success() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("run.mcap");
    let sim = wormctl()
        .args(["sim", "tube-run", "--quiet", "--mcap"])
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    // Cut it as a crash would: the first 60 % of its bytes.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = dir.path().join("out.mcap");
    std::fs::write(&out, "old").unwrap();
    // A failing recovery (not an MCAP file) keeps the old output.
    let text = dir.path().join("t.txt");
    std::fs::write(&text, "x").unwrap();
    expect_refusal(&[&text, &out], "not an MCAP file");
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    let r = wormctl()
        .arg("recover")
        .arg(&cut)
        .arg(&out)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&r.stdout);
    assert!(
        r.status.success(),
        "{report}{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let recovered: u64 = report
        .lines()
        .find_map(|l| l.strip_prefix("messages recovered: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("the report counts the messages");
    // 60 % of the file holds roughly that share of the whole run's messages (counted by
    // recovering the complete file the same way).
    let whole = dir.path().join("whole.mcap");
    let w = wormctl()
        .arg("recover")
        .arg(&mcap)
        .arg(&whole)
        .output()
        .unwrap();
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    let total: u64 = String::from_utf8_lossy(&w.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("messages recovered: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("the report counts the messages");
    assert!(
        (total * 3 / 10..total).contains(&recovered),
        "{recovered} of {total} messages from 60 % of the file: {report}"
    );
    let py = python_with_mcap_readers();
    if let Some(py) = py {
        let v = support::read_mcap(&py, &out);
        assert_eq!(v["mcap"]["profile"], "ros2");
    }
}
