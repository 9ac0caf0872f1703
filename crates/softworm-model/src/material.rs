//! Elastomer strain-energy laws.
//!
//! Every law is written in terms of the first two invariants of the right Cauchy-Green
//! tensor of an isochoric (incompressible) deformation. The model evaluates them with
//! forward-mode dual numbers, so one generic implementation gives the energy, its gradient
//! and its Hessian with respect to the kinematic unknowns (and, for a fitter, with respect to
//! any parameter it makes dual).

use num_dual::DualNum;

/// A hyperelastic strain-energy density `W(I1, I2)` of an incompressible material.
pub trait StrainEnergy {
    /// Energy per unit reference volume (Pa) at the invariants `i1`, `i2`.
    fn energy_density<D: DualNum<Primitive = f64> + Copy>(&self, i1: D, i2: D) -> D;

    /// Small-strain shear modulus (Pa); the model scales its equations by it.
    fn initial_shear_modulus_pa(&self) -> f64;

    /// Whether `energy_density` depends on `i2` (lets the model skip computing it).
    fn uses_i2(&self) -> bool {
        false
    }
}

/// Incompressible neo-Hookean solid: `W = mu/2 (I1 - 3)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NeoHookean {
    /// Shear modulus `mu` (Pa).
    pub shear_modulus_pa: f64,
}

impl StrainEnergy for NeoHookean {
    fn energy_density<D: DualNum<Primitive = f64> + Copy>(&self, i1: D, _i2: D) -> D {
        (i1 - 3.0) * (0.5 * self.shear_modulus_pa)
    }
    fn initial_shear_modulus_pa(&self) -> f64 {
        self.shear_modulus_pa
    }
}

/// Gent solid with limiting chain extensibility:
/// `W = -mu Jm / 2 ln(1 - (I1 - 3) / Jm)`; tends to neo-Hookean as `Jm -> inf`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gent {
    /// Shear modulus `mu` (Pa).
    pub shear_modulus_pa: f64,
    /// Locking parameter `Jm` (dimensionless, > 0): the largest admissible `I1 - 3`.
    pub locking_jm: f64,
}

impl StrainEnergy for Gent {
    fn energy_density<D: DualNum<Primitive = f64> + Copy>(&self, i1: D, _i2: D) -> D {
        // Beyond lock-up the logarithm is NaN; the solver treats a non-finite energy as
        // outside the admissible domain and backtracks.
        let x = -(i1 - 3.0) / self.locking_jm + 1.0;
        x.ln() * (-0.5 * self.shear_modulus_pa * self.locking_jm)
    }
    fn initial_shear_modulus_pa(&self) -> f64 {
        self.shear_modulus_pa
    }
}

/// Two-term Mooney-Rivlin solid: `W = C10 (I1 - 3) + C01 (I2 - 3)`, `mu = 2 (C10 + C01)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MooneyRivlin {
    /// `C10` (Pa).
    pub c10_pa: f64,
    /// `C01` (Pa).
    pub c01_pa: f64,
}

impl StrainEnergy for MooneyRivlin {
    fn energy_density<D: DualNum<Primitive = f64> + Copy>(&self, i1: D, i2: D) -> D {
        (i1 - 3.0) * self.c10_pa + (i2 - 3.0) * self.c01_pa
    }
    fn initial_shear_modulus_pa(&self) -> f64 {
        2.0 * (self.c10_pa + self.c01_pa)
    }
    fn uses_i2(&self) -> bool {
        self.c01_pa != 0.0
    }
}

/// The elastomer laws a configuration can name; dispatches to the concrete law.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Elastomer {
    /// See [`NeoHookean`].
    NeoHookean(NeoHookean),
    /// See [`Gent`].
    Gent(Gent),
    /// See [`MooneyRivlin`].
    MooneyRivlin(MooneyRivlin),
}

impl Elastomer {
    /// Neo-Hookean with the given shear modulus.
    pub fn neo_hookean(shear_modulus_pa: f64) -> Self {
        Self::NeoHookean(NeoHookean { shear_modulus_pa })
    }

    /// Elastosil M4601 as characterised in the paper: neo-Hookean, mu = 240 kPa.
    pub fn elastosil_m4601() -> Self {
        Self::neo_hookean(240e3)
    }

    /// The law's name as written in an actuator description.
    pub fn name(&self) -> &'static str {
        match self {
            Self::NeoHookean(_) => "neo-hookean",
            Self::Gent(_) => "gent",
            Self::MooneyRivlin(_) => "mooney-rivlin",
        }
    }

    /// Checks that every parameter is finite and in range; names the offending one.
    pub fn validate(&self) -> Result<(), crate::ParamError> {
        use crate::ParamError;
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ParamError::NotPositive { field, value: v })
            }
        };
        match *self {
            Self::NeoHookean(m) => positive("material.shear_modulus_pa", m.shear_modulus_pa),
            Self::Gent(m) => {
                positive("material.shear_modulus_pa", m.shear_modulus_pa)?;
                positive("material.locking_jm", m.locking_jm)
            }
            Self::MooneyRivlin(m) => {
                if !(m.c10_pa.is_finite() && m.c01_pa.is_finite() && m.c10_pa + m.c01_pa > 0.0)
                    || m.c10_pa < 0.0
                    || m.c01_pa < 0.0
                {
                    return Err(ParamError::Invalid {
                        field: "material.c10_pa/c01_pa",
                        reason: "both must be finite and non-negative with a positive sum",
                    });
                }
                Ok(())
            }
        }
    }
}

impl StrainEnergy for Elastomer {
    fn energy_density<D: DualNum<Primitive = f64> + Copy>(&self, i1: D, i2: D) -> D {
        match self {
            Self::NeoHookean(m) => m.energy_density(i1, i2),
            Self::Gent(m) => m.energy_density(i1, i2),
            Self::MooneyRivlin(m) => m.energy_density(i1, i2),
        }
    }
    fn initial_shear_modulus_pa(&self) -> f64 {
        match self {
            Self::NeoHookean(m) => m.initial_shear_modulus_pa(),
            Self::Gent(m) => m.initial_shear_modulus_pa(),
            Self::MooneyRivlin(m) => m.initial_shear_modulus_pa(),
        }
    }
    fn uses_i2(&self) -> bool {
        match self {
            Self::NeoHookean(m) => m.uses_i2(),
            Self::Gent(m) => m.uses_i2(),
            Self::MooneyRivlin(m) => m.uses_i2(),
        }
    }
}
