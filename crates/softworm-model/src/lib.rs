#![doc = include_str!("../README.md")]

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
