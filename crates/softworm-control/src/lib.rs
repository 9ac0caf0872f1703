//! softworm's gait controller.
//!
//! **Owns**: the gait of the four-segment worm (peristaltic crawl, twist-and-insert at the
//! end plate; stop, pause, resume), the choice of every pressure from the reduced model's
//! inverse ([`plan`]), closed-loop phase completion on measured pressure, fault detection
//! ([`Fault`]) and the safe state (vent everything, say why).
//!
//! **Must not touch**: I/O, clocks, threads, logging. Time comes in as an argument to
//! [`Controller::step`], samples come in as [`softworm_hal::Sample`], commands go out as
//! [`softworm_hal::Command`]: the same code drives the simulated plant, the virtual rig and a
//! real valve board.
//!
//! Limits: the commanded set-point of a segment never exceeds its `max_pressure_pa` and
//! never changes faster than its `max_rate_pa_per_s` (venting, the safe direction, is
//! immediate).
//!
//! Calibrated beliefs (an actuator's `[effects]`, e.g. from `wormctl calibrate`): the static
//! effects are in the model it plans with; a believed gauge offset and gain turn every
//! reading back into the manifold's pressure on arrival; a believed pneumatic lag makes the
//! gait lead that segment's set-point ([`gait::LAG_LEAD_GAIN`]) and wait for the believed
//! actuator pressure ([`gait::LAG_SETTLED_PA`]).

pub mod config;
pub mod fault;
pub mod gait;
pub mod plan;

pub use config::{GaitConfig, Role, SegmentSpec};
pub use fault::Fault;
pub use gait::{
    Controller, MAX_CANDIDATES, Mode, Operation, Outcome, Refused, Request, Stage, Status,
};
pub use plan::{Plan, PlanError, plan};
