//! Running `wormctl` from the end-to-end tests of its crate: the freshly built binary, the
//! repository's files, and what a run printed. Included by path (`#[path =
//! "support/cli.rs"] mod cli;`) from tests registered on the `wormctl` crate.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A file of the repository, by its path from the root.
pub fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

/// Runs this crate's `wormctl` with `args` (no `RUST_LOG` from the caller) to the end.
pub fn wormctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("wormctl runs")
}

/// A path as the `&str` an argument list takes.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// What a run printed on stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A run's exit status, stdout and stderr, for assertion messages.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A run of [`wormctl_bounded`]: its exit code, what it printed and its peak memory.
#[derive(Debug)]
pub struct Bounded {
    /// Exit code (`None`: ended by a signal).
    pub code: Option<i32>,
    /// stdout.
    pub stdout: String,
    /// stderr.
    pub stderr: String,
    /// Peak resident memory (KiB): the kernel's `getrusage(RUSAGE_CHILDREN)` once the run
    /// has been reaped, the largest of this test process's children so far, so an upper
    /// bound on this run's own.
    pub peak_kib: i64,
}

/// Runs `wormctl` in `dir` with `args`, killing it after `bound` (a run that takes longer
/// fails the test: a FIFO opened for reading waits for ever), and reports peak memory.
pub fn wormctl_bounded(dir: &Path, args: &[&str], bound: std::time::Duration) -> Bounded {
    use std::process::Stdio;
    let out = dir.join(".bounded.stdout");
    let err = dir.join(".bounded.stderr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(args)
        .current_dir(dir)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("wormctl starts");
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > bound {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?}: still running after {bound:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    let usage = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN)
        .expect("getrusage");
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
    let b = Bounded {
        code: status.code(),
        stdout: read(&out),
        stderr: read(&err),
        peak_kib: usage.max_rss(),
    };
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(&err);
    b
}
