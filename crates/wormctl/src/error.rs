//! The two kinds of failure the command line tells apart by exit code.
//!
//! Anything the user can fix in what they gave us (arguments, input files, configuration
//! such as `SOFTWORM_FONT`) exits with code 2; every other failure (the solver, writing
//! outputs, a missing system font) exits with 1. Code that finds bad input wraps the
//! message with [`bad_input`]; `main` looks for that marker anywhere in the error chain.

use std::fmt;

/// Exit code for bad input or configuration.
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for any other failure.
pub const EXIT_FAILURE: u8 = 1;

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
    } else {
        EXIT_FAILURE
    }
}

/// An error as one line: the context chain joined by `: `, and any line breaks a library
/// message may contain folded in.
pub fn one_line(error: &anyhow::Error) -> String {
    format!("{error:#}")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn marker_is_found_through_context() {
        let e = Err::<(), _>(bad_input("geometry.wall_mm must be positive"))
            .context("in x.toml")
            .unwrap_err();
        assert_eq!(exit_code(&e), EXIT_BAD_INPUT);
        assert_eq!(one_line(&e), "in x.toml: geometry.wall_mm must be positive");
        assert_eq!(exit_code(&anyhow::anyhow!("solver failed")), EXIT_FAILURE);
        assert_eq!(one_line(&anyhow::anyhow!("a\n\n  b")), "a; b");
    }
}
