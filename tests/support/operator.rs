//! Starting `wormd` on the simulated worm for the operator-side tests: no ROS 2, no
//! recording (unless `--record-dir` is given), iceoryx2 under a prefix of the test's own
//! (tests run side by side).

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `wormctl`, this crate's binary.
pub fn wormctl() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_wormctl"))
}

/// `wormd`, built beside `wormctl` by the workspace build.
pub fn wormd_bin() -> PathBuf {
    let p = wormctl().with_file_name("wormd");
    assert!(
        p.exists(),
        "{} missing: build the daemon first (cargo build -p wormd)",
        p.display()
    );
    p
}

/// A prefix no other test (nor an earlier run of this one) uses.
pub fn prefix(name: &str) -> String {
    format!("swtest-{name}-{}", std::process::id())
}

/// A running daemon; killed (SIGKILL) when dropped.
pub struct Daemon {
    pub child: Child,
    pub prefix: String,
    _dir: tempfile::TempDir,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `wormd` with `extra` arguments and waits for "wormd: ready".
pub fn start(prefix: &str, extra: &[&str]) -> Daemon {
    start_with(prefix, extra, |t| t).0
}

/// The same, with the config text edited by `edit`; also returns the ready line.
pub fn start_with(
    prefix: &str,
    extra: &[&str],
    edit: impl Fn(String) -> String,
) -> (Daemon, String) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("config/wormd.toml"))
        .unwrap()
        .replace(
            "worm = \"worm.toml\"",
            &format!("worm = {:?}", root().join("config/worm.toml")),
        )
        .replace("[ros]\nenabled = true", "[ros]\nenabled = false")
        .replace(
            "service_prefix = \"softworm\"",
            &format!("service_prefix = {prefix:?}"),
        )
        // Tests share two cores with other work: normal scheduling.
        .replace("realtime_priority = 80", "realtime_priority = 0");
    let text = edit(text);
    let cfg = dir.path().join("wormd.toml");
    std::fs::write(&cfg, text).unwrap();
    let mut child = Command::new(wormd_bin())
        .arg("--config")
        .arg(&cfg)
        // A test that wants the recording names its folder.
        .args(if extra.contains(&"--record-dir") {
            &[][..]
        } else {
            &["--no-record"][..]
        })
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start wormd");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.contains("wormd: ready"), "first line: {line:?}");
    (
        Daemon {
            child,
            prefix: prefix.to_string(),
            _dir: dir,
        },
        line,
    )
}

/// Runs `wormctl ARGS --prefix P`.
pub fn ctl(prefix: &str, args: &[&str]) -> Output {
    Command::new(wormctl())
        .args(args)
        .args(["--prefix", prefix])
        .output()
        .expect("run wormctl")
}

/// Polls `f` until it holds or `limit` passes (then panics with `what`).
pub fn wait_until<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}
