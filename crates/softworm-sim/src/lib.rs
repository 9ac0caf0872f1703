#![doc = include_str!("../README.md")]

pub mod characterize;
pub mod error;
pub mod limit;
pub mod pull_out;
pub mod run;

pub use characterize::{BENCH_LINE_FRACTION, CharacterizeError, characterize};
pub use limit::{CycleTimes, PlantLimit, plant_limit};
pub use pull_out::{PullOut, PullOutError, check_pull_out, pull_out, pull_out_pressures};
pub use run::{
    MAX_SLIP_EVENTS, Outcome, RunReport, SimError, SlipEvent, TraceRow, run, run_logged,
};
pub use softworm_config::Scenario;
