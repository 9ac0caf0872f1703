//! Simulated tube runs.
//!
//! **Owns**: the closed loop of the gait controller (`softworm-control`) and the simulated
//! plant (`softworm-plant`) on one simulated clock, the default scenario (the paper's worm in
//! a 13 mm tube with a 90-degree bend), the characterisation of one segment on the
//! simulated bench ([`characterize()`]), the plant-limited crawl speed ([`plant_limit`]), the
//! pull-out test of an anchor ([`pull_out()`]), the `worm.toml` configuration that describes
//! a scenario, and the run's report and trace. Deterministic: the same scenario and seed give
//! the same run, bit for bit.
//!
//! **Must not touch**: files, wall clocks, threads. The controller sees only what a real rig
//! would give it (through `softworm_hal::PressureRig`); the report reads the plant's ground
//! truth. Reading the config file and measuring wall time is the CLI's job.

pub mod characterize;
pub mod config;
pub mod error;
pub mod limit;
pub mod pull_out;
pub mod run;
pub mod scenario;

pub use characterize::{BENCH_LINE_FRACTION, CharacterizeError, characterize};
pub use config::{ConfigError, load_scenario, load_scenario_with_warnings, segment_index};
pub use limit::{CycleTimes, PlantLimit, line_time_constants, plant_limit, supply_lines};
pub use pull_out::{PullOut, PullOutError, check_pull_out, pull_out, pull_out_pressures};
pub use run::{
    MAX_SLIP_EVENTS, Outcome, RunReport, SimError, SlipEvent, TraceRow, run, run_logged,
};
pub use scenario::Scenario;
