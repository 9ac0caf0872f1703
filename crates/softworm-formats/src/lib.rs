//! The interchange formats at the softworm project's boundary.
//!
//! **Owns**: the files that cross the project's boundary, exactly as
//! `docs/formats.md` specifies them, and their conversion to and from the
//! model's SI types:
//! - [`actuator`]: the actuator description `actuator.toml` (section 1), parsed into
//!   [`softworm_model::ActuatorParams`] with one-line errors that name the field in file
//!   terms, and written back out;
//! - [`sweep`]: the model sweep CSV (section 3), written from the model's results, plus a
//!   small reader for its fixed columns.
//!
//! - [`rig_data`]: the rig data folder (section 2): `actuator.toml` and `samples.csv`, read
//!   with line-and-column errors, and a writer for exporting samples in that form;
//! - [`calibration`]: the calibration report JSON (section 4), written and read back;
//! - [`limits`]: input size caps every shell applies, and a capped reader over any `Read`.
//!
//! **Must not touch**: files, the clock, logging, the physics. Everything parses from a
//! `&str` and writes to an [`std::io::Write`]; the caller (the CLI) owns paths and I/O.
//! Units are the files' (mm, kPa, MPa, degrees) only here at the edge; everything handed
//! to or taken from `softworm-model` is SI.
//!
//! Conventions shared by the modules: error messages are a single line, so a command
//! line tool can print them after `error: `; fiber families are numbered from 1 in
//! messages (`fibers[1]` is the first `[[fibers]]` table), as they are in the sweep CSV's
//! `fiber1_*` columns.
//!
//! ```
//! let parsed = softworm_formats::actuator::parse_actuator(
//!     r#"
//!     [geometry]
//!     inner_radius_mm = 6.35
//!     wall_mm = 2.0
//!     length_mm = 165.0
//!     [material]
//!     model = "neo-hookean"
//!     shear_modulus_kpa = 240.0
//!     [[fibers]]
//!     angle_deg = -3.0
//!     "#,
//! )?;
//! assert!((parsed.params.geometry.wall_m - 2e-3).abs() < 1e-15);
//! assert!(parsed.warnings.is_empty());
//! # Ok::<(), softworm_formats::actuator::ActuatorError>(())
//! ```

pub mod actuator;
pub mod calibration;
pub mod limits;
pub mod rig_data;
pub mod sweep;

pub use actuator::{
    ActuatorError, ActuatorFile, ActuatorWarning, EffectsSection, EndsSection, ParsedActuator,
    parse_actuator, to_toml,
};
pub use calibration::{
    CalibrationReport, Candidate, Effect, IdentifiedEffect, REPORT_FORMAT, REPORT_FORMAT_V2,
    ReportError, RmsByOutput,
};
pub use rig_data::{
    RigData, RigDataError, RigSample, SampleError, SamplesCsvWriter, check_sample, parse_rig_data,
    parse_samples_csv,
};
pub use sweep::{SweepCsvError, SweepCsvWriter, SweepRecord, SweepStatus, read_sweep_csv};

/// Joins the lines of a message that may span several into one, so it can follow
/// `error: ` on a terminal (library messages, e.g. toml's, are sometimes multi-line).
pub(crate) fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}
