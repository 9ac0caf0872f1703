//! The actuator's parameters: everything the model needs, in SI, in one place.
//!
//! A calibration fitter varies these through [`FitParameter`] rather than reaching into
//! the solver.

use crate::effects::Effects;
use crate::material::Elastomer;

/// Largest number of fiber families one segment may carry.
pub const MAX_FIBER_FAMILIES: usize = 4;

/// Undeformed geometry of the tube.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geometry {
    /// Inner (cavity) radius `A` (m).
    pub inner_radius_m: f64,
    /// Wall thickness `B - A` (m).
    pub wall_m: f64,
    /// Length between the end plugs `L` (m).
    pub length_m: f64,
}

impl Geometry {
    /// Outer radius `B` (m).
    pub fn outer_radius_m(&self) -> f64 {
        self.inner_radius_m + self.wall_m
    }

    /// The section of the paper's worm segments (Fig. 4: 8 mm mold, 6 mm rod): inner radius
    /// 3 mm, wall 1 mm, at the given length.
    pub fn worm_section(length_m: f64) -> Self {
        Self {
            inner_radius_m: 3e-3,
            wall_m: 1e-3,
            length_m,
        }
    }

    /// The paper's characterisation actuators: inner radius 6.35 mm, wall 2 mm, 165 mm long.
    pub fn paper_characterisation() -> Self {
        Self {
            inner_radius_m: 6.35e-3,
            wall_m: 2.0e-3,
            length_m: 165e-3,
        }
    }
}

/// One helical family of fibers bonded to the outer surface.
///
/// The family acts as a membrane on the outer surface that is stiff only along the fibers:
/// with `rho` metres of fiber per square metre of (reference) surface, each strand of
/// cross-section `A_f = pi d^2 / 4` and modulus `E`, the stored energy per unit reference
/// area is `rho * E * A_f * (lambda_f - 1)^2 / 2`, so the membrane stiffness along the fibers
/// is `k = rho * E * A_f` (N/m). Fibers are linear-elastic in tension and compression, as
/// the beam elements tied to the elastomer in the paper's Abaqus model are, unless they
/// have slack ([`FiberFamily::slack_strain`]): then they carry load only once stretched
/// past `1 + slack`, through a smooth (C2) onset (see [`crate::solver::slack_ramp`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FiberFamily {
    /// Angle from the hoop direction (rad); 0 = hoop, pi/2 = axial. Positive angles make a
    /// pressurised single-family actuator twist negatively.
    pub angle_rad: f64,
    /// Young's modulus of the fiber (Pa).
    pub modulus_pa: f64,
    /// Fiber diameter (m).
    pub diameter_m: f64,
    /// Fiber length per unit reference surface area (1/m).
    pub density_per_m: f64,
    /// Slack strain: the fibers carry no load until their stretch exceeds `1 + slack`
    /// (0 = taut, the nominal model; below 0.1). Usually set through
    /// [`crate::Effects::fiber_slack_strain`], which [`crate::Effects::fold_static`] adds here.
    pub slack_strain: f64,
}

impl FiberFamily {
    /// Kevlar as in the paper: E = 31.067 GPa, d = 0.1778 mm, 0.36 mm of fiber per mm^2.
    pub fn kevlar(angle_deg: f64) -> Self {
        Self {
            angle_rad: angle_deg.to_radians(),
            modulus_pa: 31.067e9,
            diameter_m: 0.1778e-3,
            density_per_m: 360.0,
            slack_strain: 0.0,
        }
    }

    /// Cross-section area of one strand (m^2).
    pub fn strand_area_m2(&self) -> f64 {
        std::f64::consts::PI * self.diameter_m * self.diameter_m / 4.0
    }

    /// Membrane stiffness along the fibers, `rho * E * A_f` (N/m).
    pub fn membrane_stiffness_n_per_m(&self) -> f64 {
        self.density_per_m * self.modulus_pa * self.strand_area_m2()
    }
}

/// A rigid tube around the segment that its outer surface may press against.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tube {
    /// Inner radius of the surrounding tube (m); at least the segment's outer radius.
    pub inner_radius_m: f64,
}

/// How the segment's ends are held (format section 1, `[ends]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Ends {
    /// No end effects: the middle section of an infinitely long tube, solved as one uniform
    /// section (3 unknowns). The long-segment limit of [`Ends::Plugged`].
    #[default]
    Uniform,
    /// Both ends bonded to rigid plugs of the outer radius that cannot expand; one end fixed,
    /// the other sliding axially as a rigid body and carrying the cap load. Solved resolved
    /// along the segment (see [`crate::solver::resolved`]).
    Plugged,
}

impl Ends {
    /// The name as written in an actuator description.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Plugged => "plugged",
        }
    }
}

/// All physical parameters of one segment.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActuatorParams {
    /// Undeformed geometry.
    pub geometry: Geometry,
    /// Elastomer law.
    pub elastomer: Elastomer,
    /// Fiber families (1 to [`MAX_FIBER_FAMILIES`]).
    pub fibers: Vec<FiberFamily>,
    /// Optional surrounding tube.
    pub tube: Option<Tube>,
    /// Fraction of the deformed length in contact with the tube once the uniform middle
    /// section touches it; used only with [`Ends::Uniform`] (with plugged ends the contact
    /// length comes out of the resolved solution).
    pub contact_length_fraction: f64,
    /// How the ends are held: [`Ends::Uniform`] (one uniform section) or [`Ends::Plugged`]
    /// (resolved along the segment).
    pub ends: Ends,
    /// Effects the nominal model lacks (default: none). Static ones are folded into the
    /// solved parameters by [`crate::Actuator::new`]; time-dependent ones are a pre-step on
    /// the load history ([`Effects::effective_loads`]).
    pub effects: Effects,
}

impl ActuatorParams {
    /// A neo-Hookean Elastosil tube with Kevlar fibers at the given angles (degrees).
    pub fn with_kevlar(geometry: Geometry, angles_deg: &[f64]) -> Self {
        Self {
            geometry,
            elastomer: Elastomer::elastosil_m4601(),
            fibers: angles_deg.iter().map(|&a| FiberFamily::kevlar(a)).collect(),
            tube: None,
            contact_length_fraction: 2.0 / 3.0,
            ends: Ends::Uniform,
            effects: Effects::default(),
        }
    }

    /// The same parameters with the given end conditions.
    pub fn with_ends(mut self, ends: Ends) -> Self {
        self.ends = ends;
        self
    }

    /// Checks every parameter; the error names the first offending field.
    pub fn validate(&self) -> Result<(), ParamError> {
        let g = &self.geometry;
        positive("geometry.inner_radius_m", g.inner_radius_m)?;
        positive("geometry.wall_m", g.wall_m)?;
        positive("geometry.length_m", g.length_m)?;
        self.elastomer.validate()?;
        if self.fibers.is_empty() {
            return Err(ParamError::NoFibers);
        }
        if self.fibers.len() > MAX_FIBER_FAMILIES {
            return Err(ParamError::TooManyFibers {
                count: self.fibers.len(),
            });
        }
        for f in &self.fibers {
            if !f.angle_rad.is_finite() || f.angle_rad.abs() > std::f64::consts::FRAC_PI_2 + 1e-12 {
                return Err(ParamError::AngleOutOfRange {
                    value_deg: f.angle_rad.to_degrees(),
                });
            }
            positive("fibers.modulus_pa", f.modulus_pa)?;
            positive("fibers.diameter_m", f.diameter_m)?;
            positive("fibers.density_per_m", f.density_per_m)?;
            if !(f.slack_strain.is_finite() && (0.0..MAX_SLACK_STRAIN).contains(&f.slack_strain)) {
                return Err(ParamError::Invalid {
                    field: "fibers.slack_strain",
                    reason: "must lie in [0, 0.1) (a strain, not a percentage)",
                });
            }
        }
        if let Some(t) = self.tube {
            positive("tube.inner_radius_m", t.inner_radius_m)?;
            if t.inner_radius_m < g.outer_radius_m() {
                return Err(ParamError::TubeTooNarrow {
                    tube_inner_radius_m: t.inner_radius_m,
                    outer_radius_m: g.outer_radius_m(),
                });
            }
        }
        self.effects.validate()?;
        let c = self.contact_length_fraction;
        if !(c.is_finite() && c > 0.0 && c <= 1.0) {
            return Err(ParamError::Invalid {
                field: "contact_length_fraction",
                reason: "must be in (0, 1]",
            });
        }
        Ok(())
    }

    /// Current value of a fit parameter.
    pub fn get(&self, p: FitParameter) -> f64 {
        match p {
            FitParameter::ShearModulusPa => match self.elastomer {
                Elastomer::NeoHookean(m) => m.shear_modulus_pa,
                Elastomer::Gent(m) => m.shear_modulus_pa,
                Elastomer::MooneyRivlin(m) => 2.0 * (m.c10_pa + m.c01_pa),
            },
            FitParameter::FiberAngleOffsetRad => 0.0,
            FitParameter::FiberModulusScale => 1.0,
            FitParameter::FiberSlackStrain => self.min_slack_strain(),
        }
    }

    /// Smallest slack strain of any family (0 without fibers).
    fn min_slack_strain(&self) -> f64 {
        self.fibers
            .iter()
            .map(|f| f.slack_strain)
            .reduce(f64::min)
            .unwrap_or(0.0)
    }

    /// The two values of `p` around its current one at which a central difference of step
    /// `step` is taken, kept inside the parameter's domain (slack cannot go below 0, so
    /// there it becomes a forward difference): `(lower, upper)`.
    pub fn difference_points(&self, p: FitParameter, step: f64) -> (f64, f64) {
        let theta = self.get(p);
        match p {
            FitParameter::FiberSlackStrain if theta - step < 0.0 => (theta, theta + step),
            _ => (theta - step, theta + step),
        }
    }

    /// A copy with one fit parameter changed (offsets and scales apply to every family).
    pub fn with(&self, p: FitParameter, value: f64) -> Self {
        let mut out = self.clone();
        match p {
            FitParameter::ShearModulusPa => match &mut out.elastomer {
                Elastomer::NeoHookean(m) => m.shear_modulus_pa = value,
                Elastomer::Gent(m) => m.shear_modulus_pa = value,
                Elastomer::MooneyRivlin(m) => {
                    let s = value / (2.0 * (m.c10_pa + m.c01_pa));
                    m.c10_pa *= s;
                    m.c01_pa *= s;
                }
            },
            FitParameter::FiberAngleOffsetRad => {
                for f in &mut out.fibers {
                    f.angle_rad += value;
                }
            }
            FitParameter::FiberModulusScale => {
                for f in &mut out.fibers {
                    f.modulus_pa *= value;
                }
            }
            FitParameter::FiberSlackStrain => {
                // Shifts every family so that the smallest slack becomes `value`.
                let shift = value - self.min_slack_strain();
                for f in &mut out.fibers {
                    f.slack_strain += shift;
                }
            }
        }
        out
    }
}

/// Parameters a calibration may vary (see [`ActuatorParams::with`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FitParameter {
    /// Initial shear modulus of the elastomer (Pa).
    ShearModulusPa,
    /// Offset added to every fiber angle (rad), e.g. a winding error.
    FiberAngleOffsetRad,
    /// Factor on every fiber modulus.
    FiberModulusScale,
    /// Fiber slack strain (dimensionless): the smallest family's, every family shifted
    /// with it. Its domain starts at 0, where derivatives are one-sided.
    FiberSlackStrain,
}

/// Upper bound (exclusive) on a fiber slack strain: beyond 10 % the fibers would hardly
/// engage before the elastomer's own limit, and the model was not built for that.
pub const MAX_SLACK_STRAIN: f64 = 0.1;

/// Numerical settings of the solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Numerics {
    /// Sub-layers through the wall, each integrated with 3-point Gauss-Legendre.
    pub wall_layers: usize,
    /// Newton convergence: largest change of a scaled unknown (dimensionless).
    pub step_tolerance: f64,
    /// Newton iterations allowed per corrector.
    pub max_newton_iterations: usize,
    /// Radial stretch `b/B` above which inflation counts as run-away (the elastomer would
    /// have burst long before in practice).
    pub max_radial_stretch: f64,
    /// Elements along the segment for [`Ends::Plugged`] (even, 4 to
    /// [`MAX_SEGMENT_ELEMENTS`]); unused with uniform ends.
    pub segment_elements: usize,
}

/// Upper bound on [`Numerics::segment_elements`].
pub const MAX_SEGMENT_ELEMENTS: usize = 48;

impl Default for Numerics {
    fn default() -> Self {
        Self {
            wall_layers: 3,
            step_tolerance: 1e-11,
            max_newton_iterations: 30,
            max_radial_stretch: 5.0,
            segment_elements: 24,
        }
    }
}

/// Upper bound on `wall_layers`.
pub const MAX_WALL_LAYERS: usize = 64;

impl Numerics {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.wall_layers == 0 || self.wall_layers > MAX_WALL_LAYERS {
            return Err(ParamError::Invalid {
                field: "numerics.wall_layers",
                reason: "must be between 1 and 64",
            });
        }
        positive("numerics.step_tolerance", self.step_tolerance)?;
        if self.max_newton_iterations == 0 {
            return Err(ParamError::Invalid {
                field: "numerics.max_newton_iterations",
                reason: "must be at least 1",
            });
        }
        let n = self.segment_elements;
        if !(4..=MAX_SEGMENT_ELEMENTS).contains(&n) || !n.is_multiple_of(2) {
            return Err(ParamError::Invalid {
                field: "numerics.segment_elements",
                reason: "must be an even number between 4 and 48",
            });
        }
        if !(self.max_radial_stretch.is_finite() && self.max_radial_stretch > 1.0) {
            return Err(ParamError::Invalid {
                field: "numerics.max_radial_stretch",
                reason: "must be a finite number above 1",
            });
        }
        Ok(())
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::NotPositive { field, value })
    }
}

/// An actuator description the model cannot use.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A size or modulus that must be a positive finite number.
    #[error("{field} must be a positive finite number, got {value}")]
    NotPositive {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A fiber angle outside [-90, 90] degrees.
    #[error("fibers.angle must lie in [-90, 90] degrees, got {value_deg}")]
    AngleOutOfRange {
        /// Offending angle (degrees).
        value_deg: f64,
    },
    /// No fiber family at all: an unreinforced tube has no defined motion here.
    #[error("fibers: at least one fiber family is required")]
    NoFibers,
    /// More families than the model carries.
    #[error("fibers: at most 4 fiber families are supported, got {count}")]
    TooManyFibers {
        /// Number given.
        count: usize,
    },
    /// A surrounding tube smaller than the segment.
    #[error(
        "tube.inner_radius_m ({tube_inner_radius_m}) is smaller than the segment's outer radius ({outer_radius_m})"
    )]
    TubeTooNarrow {
        /// Tube inner radius (m).
        tube_inner_radius_m: f64,
        /// Segment outer radius (m).
        outer_radius_m: f64,
    },
    /// Any other invalid value.
    #[error("{field} {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: &'static str,
    },
}
