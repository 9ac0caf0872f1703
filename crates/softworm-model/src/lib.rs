//! Reduced finite-element model of a fiber-reinforced elastomeric actuator segment.
//!
//! **Owns**: the physics of one segment (an elastomer tube with helical fibers on its outer
//! surface, pressurised, free and torque-free at one end, optionally inside a tube): the
//! forward map pressure -> stretch, expansion, twist, volume, fiber tension, contact, with
//! exact derivatives; the inverse map wanted motion or anchoring force -> pressure; and the
//! fiber-angle and anchor-length design searches. Uniform ends solve one section (see
//! [`solver`]); plugged ends resolve the segment along its axis, with the plugs' boundary
//! layer, the cap load and contact with the tube at every node (see [`solver::resolved`]).
//!
//! **Must not touch**: files, clocks, threads beyond [`design`]'s scoped workers, logging.
//! Units are SI throughout (m, Pa, rad, N); conversion to mm/kPa happens at the edges
//! (the `softworm-formats` crate and the CLI).
//!
//! ```
//! use softworm_model::{Actuator, ActuatorParams, Geometry, Numerics};
//! let anchor = Geometry::worm_section(20e-3);
//! let act = Actuator::new(ActuatorParams::with_kevlar(anchor, &[70.0, -70.0]), Numerics::default())?;
//! let r = act.solve(100e3)?;
//! assert!((r.outer_diameter_m * 1e3 - 14.5).abs() < 0.3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod characteristic;
pub mod design;
pub mod effects;
pub mod material;
pub mod orifice;
pub mod params;
pub mod solver;

pub use characteristic::{Characteristic, Interpolated, InverseError, Target};
pub use effects::{EffectState, EffectiveLoad, Effects, LeakState, LoadSample, WallState};
pub use material::{Elastomer, Gent, MooneyRivlin, NeoHookean, StrainEnergy};
pub use params::{
    ActuatorParams, Ends, FiberFamily, FitParameter, Geometry, MAX_FIBER_FAMILIES,
    MAX_SEGMENT_ELEMENTS, Numerics, ParamError, Tube,
};
pub use solver::resolved::ProfilePoint;
pub use solver::{Actuator, Instability, Response, Sensitivity, SolveError, State};
