#![doc = include_str!("../README.md")]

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
