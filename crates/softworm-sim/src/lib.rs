//! Simulated tube runs.
//!
//! **Owns**: the closed loop of the gait controller (`softworm-control`) and the simulated
//! plant (`softworm-plant`) on one simulated clock, the characterisation of one segment on the
//! simulated bench ([`characterize()`]), the plant-limited crawl speed ([`plant_limit`]), the
//! pull-out test of an anchor ([`pull_out()`]), and the run's report and trace. The scenario
//! it runs and its `worm.toml` belong to `softworm-config` ([`Scenario`] is re-exported:
//! every run takes one). Deterministic: the same scenario and seed give
//! the same run, bit for bit.
//!
//! **Must not touch**: files, wall clocks, threads. The controller sees only what a real rig
//! would give it (through `softworm_hal::PressureRig`); the report reads the plant's ground
//! truth. Reading the config file and measuring wall time is the CLI's job.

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
