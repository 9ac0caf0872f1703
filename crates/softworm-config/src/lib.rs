//! The robot's configuration.
//!
//! **Owns**: `worm.toml` ([`load_scenario_with_warnings`]: the segments, their actuators and
//! limits, the gait, the tube, the pneumatics, sensors and faults of the simulated rig) and
//! the [`Scenario`] it makes, which every shell starts from: `wormd`, `wormctl drive`, the
//! tube runs and the virtual board. Also what the simulated rig implies for the controller
//! ([`sim_rig`]: its supply lines and their lags, measured by a step test on the plant).
//!
//! **Must not touch**: files, clocks, threads. The loader takes the text and a function that
//! reads the files it refers to; reading them (with their size caps) is the shell's job.
//! Physics, control and the run itself belong to the crates below and beside it.

pub mod scenario;
pub mod sim_rig;
pub mod worm_toml;

pub use scenario::{DEFAULT_LIMITS_PA, DEFAULT_RATE_PA_PER_S, Scenario};
pub use sim_rig::{StepTestError, line_time_constants, supply_lines};
pub use worm_toml::{
    ConfigError, check_physical, load_scenario, load_scenario_with_warnings, segment_index,
};
