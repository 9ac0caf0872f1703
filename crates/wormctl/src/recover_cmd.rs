//! `wormctl recover IN.mcap OUT.mcap`: a recording left unfinished (the daemon killed, the
//! disk full, a crash) made into a valid, indexed MCAP file that every reader opens
//! (`softworm_record::recover` does the work; this is the shell: files, the atomic write,
//! the report, exit codes).

use crate::error::{bad_input, no_result};
use anyhow::{Context, Result};
use clap::Args;
use std::fs::{File, OpenOptions};
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Arguments of `wormctl recover`.
#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// The unfinished or damaged recording (read only).
    input: PathBuf,
    /// Where to write the recovered recording (must not be the input; replaced if it
    /// exists, and only once the recovery has succeeded).
    output: PathBuf,
}

/// Runs `wormctl recover`.
pub fn run(a: RecoverArgs) -> Result<()> {
    // A recording is a file; a device or a pipe (/dev/zero, a FIFO) could be read, or
    // waited on, for ever.
    let input = softworm_runtime::input::open_regular(&a.input).map_err(|e| {
        bad_input(format!(
            "cannot open {}: {e}; give the recording's file",
            a.input.display()
        ))
    })?;
    if same_file(&a.input, &a.output) {
        return Err(bad_input(format!(
            "the output {} is the input: recover writes a new file and never touches the \
             input, so give another path",
            a.output.display()
        )));
    }
    // A folder, a device or a missing folder at the output is refused before any work.
    crate::output::check_outputs(&[("the output", &a.output)], &[&a.input])?;
    let dir = match a.output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = a
        .output
        .file_name()
        .ok_or_else(|| bad_input(format!("{} names no file", a.output.display())))?;
    // Beside the output, so the rename is atomic (same file system); never a name that
    // exists (create_new), so two recoveries cannot share it.
    let tmp = dir.join(format!(
        ".{}.recover-{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = write_via(&tmp, input, &a);
    match result {
        Ok(report) if report.messages == 0 => {
            // Nothing to give back: no file, as for every command that finds nothing.
            let _ = std::fs::remove_file(&tmp);
            Err(no_result(format!(
                "{}: no complete message could be recovered ({} bytes read, {} left out{}); \
                 nothing written",
                a.input.display(),
                report.bytes_in,
                report.bytes_discarded,
                report
                    .damage
                    .first()
                    .map(|d| format!("; first damage at byte {}: {}", d.offset, d.why))
                    .unwrap_or_default()
            )))
        }
        Ok(report) => {
            std::fs::rename(&tmp, &a.output).with_context(|| {
                format!("cannot move {} to {}", tmp.display(), a.output.display())
            })?;
            let mut out = std::io::stdout().lock();
            writeln!(out, "{} -> {}", a.input.display(), a.output.display())?;
            write!(out, "{report}")?;
            Ok(())
        }
        Err(e) => {
            // Leave nothing half-written behind.
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn write_via(tmp: &Path, input: File, a: &RecoverArgs) -> Result<softworm_record::RecoverReport> {
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(tmp)
        .with_context(|| format!("cannot create {} beside the output", tmp.display()))?;
    let mut sink = BufWriter::new(file);
    let report = softworm_record::recover(BufReader::new(input), &mut sink).map_err(|e| {
        use softworm_record::RecoverError as E;
        match e {
            E::Read(_) | E::NotMcap(_) => bad_input(format!("{}: {e}", a.input.display())),
            E::Write(_) => anyhow::Error::new(e).context(format!("writing {}", tmp.display())),
        }
    })?;
    let file = sink
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    // On disk before it takes the output's name.
    file.sync_all()
        .with_context(|| format!("cannot sync {}", tmp.display()))?;
    Ok(report)
}

/// Whether two paths are one file (through links and `..`); a missing output is never the
/// input.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return ma.dev() == mb.dev() && ma.ino() == mb.ino();
        }
    }
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}
