//! The kinds of failure the command line tells apart by exit code.
//!
//! Anything the user can fix in what they gave us (arguments, input files, configuration
//! such as `SOFTWORM_FONT`) exits with code 2. A run that worked as a program but not as a
//! robot (a simulated or driven gait that faulted, a tube run that did not insert the
//! prongs) exits with 3, after writing all its outputs, so a script can tell it from
//! success. Every other failure (the solver, writing outputs, a missing system font) exits
//! with 1. A search that ran and found nothing (no design meets the bounds) exits with 4
//! and writes no file. Code wraps the message with [`bad_input`] or [`run_failed`]; `main` looks for the
//! marker anywhere in the error chain.

use std::fmt;

/// Exit code for bad input or configuration.
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for any other failure.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code for a run that ended without doing its job (faulted, not inserted), or a
/// request the daemon refused.
pub const EXIT_RUN_FAILED: u8 = 3;
/// Exit code when no daemon answers (not running, another prefix, another user).
pub const EXIT_DAEMON_ABSENT: u8 = 5;

/// Marker error: no daemon answered.
#[derive(Debug)]
pub struct DaemonAbsent(pub String);

impl fmt::Display for DaemonAbsent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for DaemonAbsent {}

/// An [`anyhow::Error`] marked as "no daemon answered".
pub fn daemon_absent(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(DaemonAbsent(message.into()))
}

/// Marker error: the run completed as a program but the robot did not do its job.
#[derive(Debug)]
pub struct RunFailed(pub String);

impl fmt::Display for RunFailed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RunFailed {}

/// An [`anyhow::Error`] marked as a failed run.
pub fn run_failed(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(RunFailed(message.into()))
}

/// Exit code for a command that ran correctly and found nothing (no design meets the
/// bounds, no sample could be compared): no output file is written, and an existing one
/// is left as it was.
pub const EXIT_NO_RESULT: u8 = 4;

/// Marker error: the search found nothing; not a failure of the program or the input.
#[derive(Debug)]
pub struct NoResult(pub String);

impl fmt::Display for NoResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for NoResult {}

/// An [`anyhow::Error`] marked as "no result".
pub fn no_result(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(NoResult(message.into()))
}

/// Marker error: the user's input or configuration is wrong.
#[derive(Debug)]
pub struct BadInput(pub String);

impl fmt::Display for BadInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// An [`anyhow::Error`] marked as bad input.
pub fn bad_input(message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(message.into()))
}

/// The exit code for an error.
pub fn exit_code(error: &anyhow::Error) -> u8 {
    if error.chain().any(|e| e.is::<BadInput>()) {
        EXIT_BAD_INPUT
    } else if error.chain().any(|e| e.is::<RunFailed>()) {
        EXIT_RUN_FAILED
    } else if error.chain().any(|e| e.is::<DaemonAbsent>()) {
        EXIT_DAEMON_ABSENT
    } else if error.chain().any(|e| e.is::<NoResult>()) {
        EXIT_NO_RESULT
    } else {
        EXIT_FAILURE
    }
}

pub use softworm_formats::limits::short_num;

/// Longest error line printed (characters): a message that echoes a 10,000-character
/// name, or lists a recording's 200,000 segments, is cut here and says how much was left.
pub const MAX_ERROR_CHARS: usize = 2_000;

/// An error as one line: the context chain joined by `: `, and any line breaks a library
/// message may contain folded in; unprintable characters shown as `?`, at most
/// [`MAX_ERROR_CHARS`].
pub fn one_line(error: &anyhow::Error) -> String {
    // Numbers rounded wherever a library spelled one out in hundreds of digits.
    let line = softworm_formats::limits::shorten_numbers(&format!("{error:#}"))
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ");
    let total = line.chars().count();
    let mut out: String = line
        .chars()
        .take(MAX_ERROR_CHARS)
        .map(|c| {
            if softworm_formats::limits::is_unprintable(c) {
                '?'
            } else {
                c
            }
        })
        .collect();
    if total > MAX_ERROR_CHARS {
        out.push_str(&format!(
            "... ({} more characters)",
            total - MAX_ERROR_CHARS
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn a_huge_or_invisible_message_is_cut_and_shown_safely() {
        let e = bad_input(format!("no segment named {:?}", "x".repeat(10_000)));
        let l = one_line(&e);
        assert!(l.chars().count() < MAX_ERROR_CHARS + 40, "{}", l.len());
        assert!(l.ends_with("more characters)"), "{l}");
        assert_eq!(one_line(&bad_input("a\u{202e}b")), "a?b");
    }

    #[test]
    fn marker_is_found_through_context() {
        let e = Err::<(), _>(bad_input("geometry.wall_mm must be positive"))
            .context("in x.toml")
            .unwrap_err();
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        assert_eq!(one_line(&e), "in x.toml: geometry.wall_mm must be positive");
        assert_eq!(exit_code(&anyhow::anyhow!("solver failed")), EXIT_FAILURE);
        assert_eq!(exit_code(&no_result("nothing")), EXIT_NO_RESULT);
        assert_eq!(exit_code(&run_failed("faulted")), EXIT_RUN_FAILED);
        assert_eq!(one_line(&anyhow::anyhow!("a\n\n  b")), "a; b");
    }

    #[test]
    fn numbers_in_messages_are_short() {
        assert_eq!(short_num(1e308), "1.000e308");
    }
}
