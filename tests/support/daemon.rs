//! Starting the daemon and its sibling binaries in the daemon's end-to-end tests (which are
//! the `wormd` package's, so only `wormd`'s path comes from Cargo).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// A binary built beside `wormd` by the workspace's test build (`wormctl`).
pub fn sibling(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_wormd")).with_file_name(name);
    assert!(p.exists(), "{} missing: build the workspace", p.display());
    p
}

/// Spawns `cmd` with its stdout piped and waits for the first line, which must contain
/// `ready` (the daemon's "wormd: ready", the rig's device path): returns the child and the
/// line.
pub fn spawn_until(cmd: &mut Command, ready: &str) -> (Child, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the process");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(
        line.contains(ready),
        "first line {line:?}, expected {ready:?}"
    );
    (child, line)
}
