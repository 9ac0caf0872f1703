#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

mod board;
mod faults;

pub use board::{BOARD_SENSOR_RATE_HZ, BoardConfig, MAX_SAMPLE_CATCH_UP, VirtualBoard};
pub use faults::{FaultInjector, RigFaults};
