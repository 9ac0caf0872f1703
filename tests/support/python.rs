//! The Python peers of the tests (installed by `tests/setup-python`): shared by the
//! workspace's end-to-end tests and crate tests that include this file by path.

use std::process::Command;

/// The interpreter that can `import` the comma-separated `modules`: `SOFTWORM_PYTHON` (set by
/// `tests/run-all`; then the modules must be there), else `python3` if it has them. `None`
/// only outside run-all, where the caller says that it skipped.
pub fn python_with(modules: &str) -> Option<String> {
    let probe = |py: &str| {
        Command::new(py)
            .args(["-c", &format!("import {modules}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if let Ok(py) = std::env::var("SOFTWORM_PYTHON") {
        assert!(
            probe(&py),
            "SOFTWORM_PYTHON={py} cannot import {modules}: run tests/setup-python"
        );
        return Some(py);
    }
    probe("python3").then(|| "python3".to_string())
}
