#![doc = include_str!("../README.md")]

pub mod config;
pub mod fault;
pub mod gait;
pub mod plan;
pub mod replay;

pub use config::{GaitConfig, GaitMode, Role, SegmentSpec, Setup, SupplyLine};
pub use fault::Fault;
pub use gait::{
    Controller, MAX_BACKOFF, MAX_CANDIDATES, MAX_WITHDRAW_CYCLES, Mode, Operation, Outcome,
    Refused, Request, SLIP_DETECT_M, STAGE_CODES, Stage, Status,
};
pub use plan::{CrawlThresholds, Plan, PlanError, crawl_thresholds, longest_stroke_m, plan};
