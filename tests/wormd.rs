//! End-to-end tests of `wormd`, the daemon, on the simulated worm: config checking, the
//! signals (vent, flush, exit 0), the recording read by both Python MCAP readers, and a
//! `kill -9` whose recording `wormctl recover` brings back.

#[path = "support/daemon.rs"]
mod daemon;
#[path = "support/python.rs"]
mod python;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn wormd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_wormd"))
}

fn config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/wormd.toml")
}

/// Starts the daemon on the simulated worm (configured and active, no ROS 2), recording into
/// `dir`, and waits for it to say it is ready.
fn start(dir: &Path, extra: &[&str]) -> Child {
    let cfg = dir.join("wormd.toml");
    let text = std::fs::read_to_string(config())
        .unwrap()
        .replace(
            "worm = \"worm.toml\"",
            &format!("worm = {:?}", config().with_file_name("worm.toml")),
        )
        .replace("[ros]\nenabled = true", "[ros]\nenabled = false")
        .replace("[ipc]\nenabled = true", "[ipc]\nenabled = false");
    std::fs::write(&cfg, text).unwrap();
    let (child, _) = daemon::spawn_until(
        wormd()
            .arg("--config")
            .arg(&cfg)
            .arg("--record-dir")
            .arg(dir.join("rec"))
            .args(["--autostart", "--speed", "4"])
            .args(extra)
            .stderr(Stdio::piped()),
        "wormd: ready",
    );
    child
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

fn wait(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(t0.elapsed() < limit, "wormd did not exit within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn recordings(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// Per reader, per topic: message count; and the largest log time (ns).
fn read_both(py: &str, files: &[PathBuf]) -> serde_json::Value {
    let out = Command::new(py)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/py/mcap_messages.py"))
        .args(files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "readers failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn counts(
    v: &serde_json::Value,
    file: &Path,
    reader: &str,
) -> std::collections::BTreeMap<String, u64> {
    let mut c = std::collections::BTreeMap::new();
    for m in v[file.to_str().unwrap()][reader]["messages"]
        .as_array()
        .unwrap()
    {
        *c.entry(m[0].as_str().unwrap().to_string()).or_insert(0) += 1;
    }
    c
}

#[test]
fn check_config_accepts_the_default_and_refuses_bad_files_before_anything_runs() {
    let out = wormd()
        .arg("--check-config")
        .arg(config())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("valid"));
    let dir = tempfile::tempdir().unwrap();
    let worm = format!("worm = {:?}", config().with_file_name("worm.toml"));
    let good = std::fs::read_to_string(config())
        .unwrap()
        .replace("worm = \"worm.toml\"", &worm);
    let cases = [
        (
            good.replace("[loop]\n", "[loop]\nrate = 5\n"),
            "unknown field `rate`",
        ),
        (
            good.replace("rate_hz = 1000.0", "rate_hz = nan"),
            "loop.rate_hz",
        ),
        (
            good.replace("kind = \"sim\"", "kind = \"usb\""),
            "unknown variant `usb`",
        ),
        (
            good.replace(&worm, "worm = \"missing.toml\""),
            "missing.toml",
        ),
        ("this is not toml".to_string(), "line 1"),
        (
            good.replace("[ros]", "calibrated = { \"nose\" = \"x.toml\" }\n\n[ros]"),
            "unknown segment \"nose\"",
        ),
        (
            good.replace(
                "[ros]",
                "calibrated = { \"twister\" = \"nothing.toml\" }\n\n[ros]",
            ),
            "nothing.toml",
        ),
    ];
    for (text, want) in cases {
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, &text).unwrap();
        for args in [vec!["--check-config"], vec!["--config"]] {
            let out = wormd()
                .args(&args)
                .arg(&p)
                .arg("--record-dir")
                .arg(dir.path().join("rec"))
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{args:?} {want}: {err}");
            assert!(
                err.contains(want) && err.contains("bad.toml"),
                "{want}: {err}"
            );
            assert!(!err.contains("panicked"), "{err}");
        }
        assert!(
            recordings(dir.path()).is_empty(),
            "nothing may run on a bad config"
        );
    }
}

#[test]
fn a_calibrated_actuator_replaces_the_controllers_belief_for_its_segment() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_dir = config().parent().unwrap().to_path_buf();
    let twister = std::fs::read_to_string(cfg_dir.join("actuators/worm-twister.toml")).unwrap();
    std::fs::write(dir.path().join("cal.toml"), &twister).unwrap();
    let text = std::fs::read_to_string(config())
        .unwrap()
        .replace(
            "worm = \"worm.toml\"",
            &format!("worm = {:?}", cfg_dir.join("worm.toml")),
        )
        .replace(
            "[ros]",
            "calibrated = { \"twister\" = \"cal.toml\" }\n\n[ros]",
        );
    let p = dir.path().join("wormd.toml");
    std::fs::write(&p, &text).unwrap();
    let out = wormd().arg("--check-config").arg(&p).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A calibrated file the gait cannot be planned with is refused before anything runs.
    let weak = twister.replace("[material]", "[material]\n# calibrated far too stiff\n");
    let weak = weak
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("shear_modulus_kpa") {
                "shear_modulus_kpa = 50000.0".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(dir.path().join("cal.toml"), weak).unwrap();
    let out = wormd().arg("--check-config").arg(&p).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("cannot be planned"), "{err}");
}

#[test]
fn sigterm_vents_flushes_and_exits_zero_with_a_recording_both_readers_open() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = start(dir.path(), &[]);
    std::thread::sleep(Duration::from_millis(1500));
    signal(&child, "-TERM");
    let status = wait(&mut child, Duration::from_secs(10));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "exit {status:?}: {err}");
    assert!(err.contains("active -> finalized"), "{err}");
    let files = recordings(dir.path());
    assert_eq!(files.len(), 1, "{files:?}");
    let Some(py) = python::python_with("mcap, mcap_ros2, rosbags") else {
        println!("skipped: reading the recording (no Python MCAP readers)");
        return;
    };
    let v = read_both(&py, &files);
    let a = counts(&v, &files[0], "mcap");
    assert_eq!(a, counts(&v, &files[0], "rosbags"), "the readers agree");
    assert!(a["/softworm/state"] >= 10, "{a:?}");
    assert!(a["/softworm/extender/pressure"] >= 100, "{a:?}");
    assert_eq!(
        a["/softworm/events/lifecycle"], 3,
        "configure, activate, shutdown: {a:?}"
    );
    let att = &v[files[0].to_str().unwrap()]["mcap"]["attachments"];
    assert!(att.to_string().contains("wormd.toml"), "{att}");
}

#[test]
fn after_kill_9_everything_older_than_one_second_is_recovered() {
    let Some(py) = python::python_with("mcap, mcap_ros2, rosbags") else {
        println!("skipped: kill -9 recovery (no Python MCAP readers)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut child = start(dir.path(), &[]);
    std::thread::sleep(Duration::from_millis(3500));
    let killed_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    signal(&child, "-KILL");
    let _ = wait(&mut child, Duration::from_secs(5));
    let files = recordings(dir.path());
    assert_eq!(files.len(), 1, "{files:?}");
    let out = dir.path().join("recovered.mcap");
    let r = Command::new(daemon::sibling("wormctl"))
        .arg("recover")
        .arg(&files[0])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v = read_both(&py, std::slice::from_ref(&out));
    let a = counts(&v, &out, "mcap");
    assert_eq!(a, counts(&v, &out, "rosbags"), "the readers agree");
    // The newest message recovered is less than 1 s (plus scheduling slack) before the kill.
    let newest = v[out.to_str().unwrap()]["mcap"]["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m[1].as_u64().unwrap())
        .max()
        .unwrap();
    let lost_s = (killed_ns.saturating_sub(newest)) as f64 / 1e9;
    println!(
        "kill -9: {} messages recovered; the newest {lost_s:.3} s before the kill",
        a.values().sum::<u64>()
    );
    assert!(lost_s < 1.2, "lost {lost_s:.3} s of recording");
    assert!(a["/softworm/extender/pressure"] > 500, "{a:?}");
}

#[test]
fn hostile_ros_arguments_and_parameter_files_are_refused_at_once_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A FIFO would block a reader for ever; a file over 1 MiB and an alias bomb would cost
    // memory; a document that is not a mapping, a non-UTF-8 argument, an unknown flag.
    assert!(
        Command::new("mkfifo")
            .arg(d.join("fifo.yaml"))
            .status()
            .unwrap()
            .success()
    );
    std::fs::write(d.join("big.yaml"), "#".repeat(2 << 20)).unwrap();
    let mut bomb = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
    for k in 1..30 {
        bomb += &format!(
            "a{k}: &a{k} [*a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}]\n",
            p = k - 1
        );
    }
    std::fs::write(d.join("bomb.yaml"), bomb).unwrap();
    std::fs::write(d.join("list.yaml"), "- 1\n- 2\n").unwrap();
    std::fs::write(
        d.join("typo.yaml"),
        "/**/wormd:\n  ros__parameters:\n    strok_m: 0.005\n",
    )
    .unwrap();
    let p = |f: &str| d.join(f).to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--params-file".into(), p("fifo.yaml")],
            "not a regular file",
        ),
        (vec!["--params-file".into(), p("big.yaml")], "1048576"),
        (vec!["--params-file".into(), p("bomb.yaml")], "aliases"),
        (
            vec!["--params-file".into(), p("list.yaml")],
            "a mapping of node names",
        ),
        (
            vec!["--params-file".into(), p("typo.yaml")],
            "unknown parameter \"strok_m\"",
        ),
        (
            vec!["--params-file".into(), p("missing.yaml")],
            "missing.yaml",
        ),
        (vec!["-p".into(), "stroke_m:=.nan".into()], "finite"),
        (
            vec!["-p".into(), "stroke_m:=nan".into()],
            "got the string \"nan\"",
        ),
        (vec!["-p".into(), "stroke_m:=1e400".into()], "stroke"),
        (
            vec!["-p".into(), "gait_mode:=7".into()],
            "gait_mode is a string",
        ),
        (vec!["-r".into(), "__ns:=/a//b".into()], "absolute ROS name"),
        (
            vec!["-r".into(), format!("__node:={}", "w".repeat(300))],
            "more than the 255 a DDS peer carries",
        ),
        (vec!["--enclave".into(), "/x".into()], "not supported"),
        (vec!["-p".into()], "needs a value"),
    ];
    for (args, want) in cases {
        let t0 = Instant::now();
        let out = wormd()
            .arg("--check-config")
            .arg(config())
            .arg("--ros-args")
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {want:?} not in {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{args:?} took {:?}",
            t0.elapsed()
        );
    }
    // A non-UTF-8 argument is said, not a panic.
    use std::os::unix::ffi::OsStrExt;
    let out = wormd()
        .arg("--check-config")
        .arg(config())
        .arg(std::ffi::OsStr::from_bytes(b"\xff\xfe"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not UTF-8"));
}
