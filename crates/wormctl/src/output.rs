//! Output files of every command: checked together before any work, written atomically.
//!
//! The one place the rules of issue 11 live, for every command (new ones too):
//!
//! - [`check_outputs`] runs before any output is created and before the work: it refuses the
//!   same path given for two outputs, an output that is one of the command's inputs (both
//!   canonicalised, so `./a.csv` and `a.csv` or a symlink are the same file), an output
//!   whose folder does not exist, and an output that exists but is not a regular file (a
//!   directory, `/dev/null`, a pty): a rename would replace the device node itself.
//! - [`AtomicOutput`] writes to a temporary file beside the destination (same file system),
//!   fsyncs it and renames it over the destination only on [`AtomicOutput::commit`]. A run
//!   that fails or is killed leaves the old file (or none) at the destination, never a
//!   partial one; dropping an uncommitted output removes its temporary file.
//!
//! Must not touch: what goes into the files (that belongs to the commands and formats).

use crate::error::bad_input;
use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

pub use softworm_formats::limits::{MAX_SAMPLES_BYTES, MAX_TEXT_INPUT_BYTES};

/// Reads an input file as text, at most `limit` bytes (the `softworm_formats::limits`
/// caps); every failure is bad input and names `what` (e.g. "actuator file") and the path.
pub fn read_input(path: &Path, limit: u64, what: &str) -> Result<String> {
    let what = if what.is_empty() {
        String::new()
    } else {
        format!("{what} ")
    };
    // Regular files only, checked without blocking: a FIFO would wait for a writer.
    let f = softworm_runtime::input::open_regular(path)
        .map_err(|e| bad_input(format!("cannot read {what}{}: {e}", path.display())))?;
    softworm_formats::limits::read_text_capped(f, limit)
        .map_err(|e| bad_input(format!("{what}{} {e}", path.display())))
}

/// Resolves where writing `path` would land: the canonical folder joined with the file
/// name, following a symlink at the path itself (the rename then replaces its target).
fn resolve_output(flag: &str, path: &Path) -> Result<PathBuf> {
    if let Ok(meta) = std::fs::metadata(path) {
        if !meta.is_file() {
            return Err(bad_input(format!(
                "{flag} {}: exists and is not a regular file (outputs only replace files)",
                path.display()
            )));
        }
        return std::fs::canonicalize(path)
            .with_context(|| format!("{flag} {}: cannot resolve the path", path.display()));
    }
    let Some(name) = path.file_name() else {
        return Err(bad_input(format!(
            "{flag} {}: names no file",
            path.display()
        )));
    };
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let dir = std::fs::canonicalize(parent).map_err(|e| {
        bad_input(format!(
            "{flag} {}: the folder {} cannot be used ({e})",
            path.display(),
            parent.display()
        ))
    })?;
    if !dir.is_dir() {
        return Err(bad_input(format!(
            "{flag} {}: {} is not a folder",
            path.display(),
            parent.display()
        )));
    }
    Ok(dir.join(name))
}

/// Checks a command's outputs against each other and its inputs before anything is created.
///
/// `outputs` pairs each path with the flag that named it (for the message); `inputs` are
/// the files the command reads. Inputs that do not exist are skipped here (reading them
/// reports that).
pub fn check_outputs(outputs: &[(&str, &Path)], inputs: &[&Path]) -> Result<()> {
    let inputs: Vec<(PathBuf, &Path)> = inputs
        .iter()
        .filter_map(|p| std::fs::canonicalize(p).ok().map(|c| (c, *p)))
        .collect();
    let mut seen: Vec<(PathBuf, &str)> = Vec::with_capacity(outputs.len());
    for (flag, path) in outputs {
        let resolved = resolve_output(flag, path)?;
        if let Some((_, other)) = seen.iter().find(|(r, _)| *r == resolved) {
            return Err(bad_input(format!(
                "{flag} {} is the same file as {other}: give each output its own path",
                path.display()
            )));
        }
        if let Some((_, input)) = inputs.iter().find(|(c, _)| *c == resolved) {
            return Err(bad_input(format!(
                "{flag} {} is the input {}: writing it would overwrite the input",
                path.display(),
                input.display()
            )));
        }
        probe_writable(flag, path, &resolved)?;
        seen.push((resolved, flag));
    }
    Ok(())
}

/// Creates and removes a temporary file where the output's will go: a folder that cannot
/// take one (read-only, immutable, `/proc`) is found now, before the work, not after it.
fn probe_writable(flag: &str, path: &Path, resolved: &Path) -> Result<()> {
    let probe = AtomicOutput::temp_path(resolved);
    // Made and removed under the list's lock: an interruption (which takes the lock, see
    // `remove_temporaries`) comes before the probe exists or after it is gone.
    let made = {
        let _held = live();
        let made = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&probe);
        if made.is_ok() {
            let _ = std::fs::remove_file(&probe);
        }
        made
    };
    match made {
        Ok(_) => Ok(()),
        Err(e) => Err(bad_input(format!(
            "{flag} {}: cannot be written there ({e}); give a path in a folder you can write",
            path.display()
        ))),
    }
}

/// An output file being written: a temporary file beside the destination that replaces
/// it on [`AtomicOutput::commit`] and disappears if dropped uncommitted.
#[derive(Debug)]
pub struct AtomicOutput {
    dest: PathBuf,
    tmp: PathBuf,
    file: Option<BufWriter<File>>,
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The temporary files of outputs being written, for [`remove_temporaries`].
static LIVE: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    // A panic while holding it leaves a list that is still right.
    LIVE.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Removes the temporary file of every output still being written: a command interrupted
/// (SIGINT, SIGTERM, SIGHUP) leaves the old files, or none, and no hidden partial one. The
/// list stays locked in the returned guard: held until the process exits, no output can
/// make a new temporary file meanwhile.
pub fn remove_temporaries() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    let mut listed = live();
    for p in listed.drain(..) {
        let _ = std::fs::remove_file(p);
    }
    listed
}

fn forget(tmp: &Path) {
    live().retain(|p| p != tmp);
}

impl AtomicOutput {
    /// Starts writing `dest` (a symlink there is followed, so its target is replaced).
    pub fn create(dest: &Path) -> Result<Self> {
        let dest = match std::fs::canonicalize(dest) {
            Ok(c) if c.is_file() => c,
            _ => dest.to_path_buf(),
        };
        let tmp = Self::temp_path(&dest);
        // Created and listed under the list's lock: an interruption (which takes the lock,
        // see `remove_temporaries`) comes before the file exists or finds it listed.
        let file = {
            let mut listed = live();
            let file = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&tmp)
                .with_context(|| {
                    format!(
                        "cannot create {} (the temporary file for {})",
                        tmp.display(),
                        dest.display()
                    )
                })?;
            listed.push(tmp.clone());
            file
        };
        Ok(Self {
            dest,
            tmp,
            file: Some(BufWriter::new(file)),
        })
    }

    /// `.NAME.PID-N.tmp.EXT` beside `dest`: hidden, unique per process and call, and with
    /// the destination's extension (writers that pick a format by extension still work).
    fn temp_path(dest: &Path) -> PathBuf {
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let ext = dest
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        dest.with_file_name(format!(".{name}.{}-{n}.tmp{ext}", std::process::id()))
    }

    /// The temporary file's path, for writers that open a path themselves (plots).
    pub fn temp_path_for_writer(&self) -> &Path {
        &self.tmp
    }

    /// Flushes, fsyncs and renames the temporary file over the destination.
    pub fn commit(mut self) -> Result<()> {
        let what = || format!("cannot write {}", self.dest.display());
        if let Some(w) = self.file.take() {
            let f = w
                .into_inner()
                .map_err(|e| e.into_error())
                .with_context(what)?;
            f.sync_all().with_context(what)?;
        } else {
            File::open(&self.tmp)
                .and_then(|f| f.sync_all())
                .with_context(what)?;
        }
        std::fs::rename(&self.tmp, &self.dest).with_context(what)?;
        forget(&self.tmp);
        // The rename is durable once the folder is synced; a failure here loses nothing
        // already visible, so it is not an error.
        if let Some(dir) = self.dest.parent()
            && let Ok(d) = File::open(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            })
        {
            let _ = d.sync_all();
        }
        // Committed: nothing left for Drop to remove.
        self.tmp = PathBuf::new();
        Ok(())
    }

    /// Writes `bytes` as the whole file and commits it.
    pub fn write_all_and_commit(dest: &Path, bytes: &[u8]) -> Result<()> {
        let mut o = Self::create(dest)?;
        o.write_all(bytes)
            .with_context(|| format!("cannot write {}", dest.display()))?;
        o.commit()
    }
}

impl Write for AtomicOutput {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.file {
            Some(f) => f.write(buf),
            None => Err(std::io::Error::other("output already closed")),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.file {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl std::io::Seek for AtomicOutput {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        match &mut self.file {
            Some(f) => f.seek(pos),
            None => Err(std::io::Error::other("output already closed")),
        }
    }
}

impl Drop for AtomicOutput {
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            self.file = None;
            let _ = std::fs::remove_file(&self.tmp);
            forget(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::{EXIT_BAD_INPUT, exit_code};

    #[test]
    fn inputs_are_capped() {
        let e = read_input(Path::new("/dev/zero"), 4096, "").unwrap_err();
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        assert!(e.to_string().contains("character device"), "{e}");
        // A regular file past the cap (sparse: nothing is written to disk).
        let d = tempfile::tempdir().unwrap();
        let big = d.path().join("big.toml");
        std::fs::File::create(&big)
            .unwrap()
            .set_len(1 << 20)
            .unwrap();
        let e = read_input(&big, 4096, "").unwrap_err();
        assert!(
            e.to_string().contains("big.toml is larger than the limit"),
            "{e}"
        );
        let e = read_input(Path::new("/"), 4096, "").unwrap_err();
        assert!(e.to_string().contains("folder"), "{e}");
    }

    #[test]
    fn commit_replaces_and_drop_keeps_the_old_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out.csv");
        std::fs::write(&p, "old").unwrap();
        let mut o = AtomicOutput::create(&p).unwrap();
        o.write_all(b"partial").unwrap();
        drop(o);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1, "temp left");
        let mut o = AtomicOutput::create(&p).unwrap();
        o.write_all(b"new").unwrap();
        o.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    }

    #[test]
    fn duplicate_input_and_device_outputs_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let input = d.path().join("in.toml");
        std::fs::write(&input, "x").unwrap();
        let a = d.path().join("a.csv");
        let same_a = d.path().join(".").join("a.csv");
        let e = check_outputs(&[("--csv", &a), ("--plot", &same_a)], &[]).unwrap_err();
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        assert!(e.to_string().contains("same file as --csv"), "{e}");
        let e = check_outputs(&[("--csv", &input)], &[&input]).unwrap_err();
        assert!(e.to_string().contains("overwrite the input"), "{e}");
        let e = check_outputs(&[("--csv", Path::new("/proc/version"))], &[]).unwrap_err();
        assert!(e.to_string().contains("cannot be written there"), "{e}");
        assert_eq!(
            std::fs::read_dir(d.path()).unwrap().count(),
            1,
            "no probe left"
        );
        let e = check_outputs(&[("--csv", Path::new("/dev/null"))], &[]).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        let e = check_outputs(&[("--csv", &d.path().join("no/such/x.csv"))], &[]).unwrap_err();
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        check_outputs(
            &[("--csv", &a), ("--json", &d.path().join("b.json"))],
            &[&input],
        )
        .unwrap();
    }
}
