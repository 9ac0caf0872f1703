#![doc = include_str!("../README.md")]

pub mod scenario;
pub mod sim_rig;
pub mod worm_toml;

pub use scenario::{DEFAULT_LIMITS_PA, DEFAULT_RATE_PA_PER_S, Scenario};
pub use sim_rig::{StepTestError, line_time_constants, supply_lines};
pub use worm_toml::{
    ConfigError, check_physical, load_scenario, load_scenario_with_warnings, segment_index,
};
