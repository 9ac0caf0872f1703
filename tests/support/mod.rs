//! Shared support for the end-to-end tests: start `wormctl rig` on a real pseudo-terminal
//! (or a vcan interface) and read the device path it prints on its first line; read an MCAP
//! recording with the real Python readers.

#![allow(dead_code)]

mod python;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// A running virtual board; killed when dropped.
pub struct Rig {
    /// The child process.
    pub child: Child,
    /// The pty slave path the rig serves on.
    pub device: PathBuf,
}

impl Rig {
    /// Starts `wormctl rig` with these arguments and waits for its device path.
    pub fn start(args: &[&str]) -> Rig {
        let (child, line) = spawn_rig(args);
        let device = PathBuf::from(line.trim());
        assert!(
            device.starts_with("/dev/"),
            "first line must be the device path, got {line:?}"
        );
        Rig { child, device }
    }

    /// Starts `wormctl rig --transport socketcan --interface IFACE` with these further
    /// arguments and waits for it to name the interface on its first line.
    pub fn start_socketcan(iface: &str, args: &[&str]) -> Rig {
        let mut all = vec!["--transport", "socketcan", "--interface", iface];
        all.extend_from_slice(args);
        let (child, line) = spawn_rig(&all);
        assert_eq!(line.trim(), iface, "first line must be the interface");
        Rig {
            child,
            device: PathBuf::from(iface),
        }
    }

    /// Kills the rig as a pulled cable would (SIGKILL).
    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Spawns `wormctl rig ARGS` and returns it with the first line it printed.
fn spawn_rig(args: &[&str]) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .arg("rig")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start wormctl rig");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .expect("read the rig's first line");
    (child, line)
}

/// A fresh directory for a stable `--link` path.
pub fn link_in(dir: &Path) -> String {
    dir.join("rig0").to_string_lossy().into_owned()
}

/// The interpreter with the MCAP readers (`mcap`, `mcap-ros2-support`, `rosbags`).
pub fn python_with_mcap_readers() -> Option<String> {
    python::python_with("mcap, mcap_ros2, rosbags")
}

/// Reads a recording with `tests/py/read_mcap.py` (Python `mcap` and `rosbags`), asserts the
/// two readers agree, and returns what they found.
pub fn read_mcap(python: &str, path: &Path) -> serde_json::Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/py/read_mcap.py");
    let read = Command::new(python).arg(script).arg(path).output().unwrap();
    let stdout = String::from_utf8_lossy(&read.stdout);
    assert!(
        read.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["problems"], serde_json::json!([]), "the readers disagree");
    v
}
