//! softworm's gait controller.
//!
//! **Owns**: the gait of the four-segment worm (peristaltic crawl, twist-and-insert at the
//! end plate; stop, pause, resume), the choice of every pressure from the reduced model's
//! inverse ([`plan()`]), closed-loop phase completion on measured pressure, fault detection
//! ([`Fault`]) and the safe state (vent everything, say why).
//!
//! **Must not touch**: I/O, clocks, threads, logging. Time comes in as an argument to
//! [`Controller::step`], samples come in as [`softworm_hal::Sample`], commands go out as
//! [`softworm_hal::Command`]: the same code drives the simulated plant, the virtual board and a
//! real valve board.
//!
//! Replay ([`replay`]): the steps of a recorded run fed through a controller built from the
//! recorded [`replay::Setup`], its commands compared with the recorded ones bit for bit.
//!
//! Limits: the commanded set-point of a segment never exceeds its `max_pressure_pa` and
//! never changes faster than its `max_rate_pa_per_s` (venting, the safe direction, is
//! immediate).
//!
//! Two timings of the crawl ([`GaitMode`]): sequential (each phase settles at its target for
//! a dwell before the next) and timed (each phase ends on the model's state, the crawl's
//! [`CrawlThresholds`], read through each supply line's lag, the next anchor pre-filled
//! below its contact onset, the front anchor kept at the crawl's pressure rather than the
//! insertion's (the rear anchor keeps the insertion's: it holds when the tips meet the
//! plate), the rear released only once the extender has let go of the front, and the
//! front held, not vented, while the tips are on the plate).
//!
//! Slips: on a rig with a tether encoder ([`softworm_hal::Sample::travel_m`]) the rear
//! anchor's grip point (the tether's rear end plus half the anchor's length by the model)
//! is watched while it holds; gone back by more than [`SLIP_DETECT_M`] it has slipped
//! ([`Status::slips_detected`]), and the gait backs off instead of faulting
//! ([`Status::backoff`], up to [`MAX_BACKOFF`]): in the crawl, from the next cycle, the
//! anchors fill to the plan's pressure and the other anchor lets go only once it is there,
//! then to their limit; at the plate, the rear anchor goes to its limit at once. The front
//! anchor is not judged: read through the extender's length it is not where the model
//! puts it whenever the extender is held back, so that needs a sensor at the front.
//!
//! Calibrated beliefs (an actuator's `[effects]`, e.g. from `wormctl calibrate`): the static
//! effects are in the model it plans with; a believed gauge offset and gain turn every
//! reading back into the manifold's pressure on arrival; a believed pneumatic lag makes the
//! gait lead that segment's set-point ([`gait::LAG_LEAD_GAIN`]) and wait for the believed
//! actuator pressure ([`gait::LAG_SETTLED_PA`]). A believed leak, relaxation or modulus
//! drift acts on the wall, which no gauge sees: the model's own leak and wall stages
//! ([`softworm_model::LeakState`], [`softworm_model::WallState`]) are stepped on the samples
//! (the controller's own set-points say when the regulator refills) to a believed wall load,
//! and the gait aims that at its targets, each phase ending once it is there
//! ([`gait::WALL_SETTLED_PA`]): a leaking segment's set-point is given anew whenever the
//! believed deficit passes [`gait::LEAK_TOPUP_PA`] (the regulator refills on a new command
//! only); a relaxing one's set-point is the target less the relaxed load, and its vents hold
//! [`gait::RELAX_VENT_FLOOR_PA`] until the wall has recovered; a drifting one's targets are
//! recomputed at the samples' time from the modulus `1 + r t` times the planned (a shape
//! target scales with it, an anchor keeps its normal force on the tube). Still pure: time
//! comes with the samples, and nothing here allocates per step.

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
