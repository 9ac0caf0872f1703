#![doc = include_str!("../README.md")]

pub mod bench;
mod config;
mod hidden;
mod mechanics;
mod plant;
mod pneumatics;
mod sensor;
mod shape;

pub use config::{
    ConfigError, DM3_PER_S_BAR, FaultKind, FaultSpec, LineConfig, MechanicsConfig, PlantConfig,
    PlateConfig, SegmentConfig, SensorConfig, TubeRoute, ValveConfig,
};
pub use hidden::{MODULUS_GRID, NEW_COMMAND_TOLERANCE_PA};
pub use mechanics::{
    CONTACT_TOLERANCE_M, PULL_SLIDE_SPEED_M_PER_S, SLIP_COUNT_MIN_M, SLIP_EPISODE_GAP_S,
    STALL_COUNT_MIN_M,
};
pub use plant::{
    Plant, PlantError, SUPPLY_LOSS_TIME_CONSTANT_S, SegmentTruth, TABLE_HEADROOM, TABLE_MARGIN_PA,
    Truth,
};
pub use pneumatics::{
    DEAD_ZONE_PA, GAS_CONSTANT_J_PER_KG_K, ISO_REFERENCE_DENSITY_KG_PER_M3,
    ISO_REFERENCE_TEMPERATURE_K, LEAK_CRITICAL_RATIO, iso6358_mass_flow_kg_per_s,
};
pub use shape::{Shape, ShapeTable};
