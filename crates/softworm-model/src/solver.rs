//! The reduced model and its solver.
//!
//! # Kinematics
//! The middle of a long closed tube deforms uniformly: a material point at reference radius
//! `R`, angle `Theta`, height `Z` moves to `r(R)`, `Theta + gamma Z`, `lambda Z`. The elastomer
//! is incompressible, so the radial map is exact and closed-form,
//! `r(R)^2 = b^2 - (B^2 - R^2) / lambda`, and the whole deformation has three unknowns: the
//! outer radius `b`, the axial stretch `lambda` and the twist per reference length `gamma`.
//! With `F = diag-ish[r', r/R, lambda] + r gamma e_theta (x) E_Z`,
//! `I1 = r'^2 + (r/R)^2 + (r gamma)^2 + lambda^2`.
//!
//! # Energy and equilibrium
//! Per unit reference length, the potential energy is
//! `Pi = 2 pi int_A^B W(I1, I2) R dR + 2 pi B sum_f k_f (lambda_f - 1)^2 / 2 - p pi a^2 lambda`,
//! where the last term is the work of the pressure on the cavity including the end caps
//! (closed ends: end-cap force `p pi a^2`), and the ends are free and torque-free. The wall
//! integral is evaluated with Gauss-Legendre quadrature on `wall_layers` sub-layers of three
//! points each (the "reduced FE": exact kinematics, numerical integration through the wall).
//! Equilibrium is a stationary point of `Pi`; it is stable when the Hessian is positive
//! definite. The gradient and Hessian come from forward-mode dual numbers (num-dual), so the
//! Newton tangent is exact for every strain-energy law.
//!
//! # Contact
//! A surrounding tube of radius `R_t` is a unilateral constraint `b <= R_t`. In contact the
//! unknowns are `lambda, gamma` with `b = R_t`, and the contact pressure is the multiplier
//! `p_c = -dPi/db / (2 pi b lambda) >= 0`. Contact is frictionless for the deformation; the
//! holding force uses a friction coefficient given by the caller.
//!
//! # Path following
//! Pressure continuation with a tangent predictor (`dx/dp = H^-1 dV/dx`) and a Newton
//! corrector. A step is accepted only if the corrector converges quickly, without damping,
//! close to the predictor, at a positive-definite Hessian; otherwise the step is halved.
//! When the step collapses the segment has reached a limit point; when `b/B` exceeds
//! [`Numerics::max_radial_stretch`] the inflation has run away. Both come back as
//! [`SolveError::Unstable`], never as numbers from another branch.

use crate::material::StrainEnergy;
use crate::params::{ActuatorParams, MAX_FIBER_FAMILIES, MAX_WALL_LAYERS, Numerics, ParamError};
use nalgebra::{Matrix2, Matrix3, SVector, Vector2, Vector3};
use num_dual::{Dual2SVec64, DualNum, hessian};
use std::f64::consts::PI;

// The resolved element's former five-variable jets: the test oracle of its closed form.
#[cfg(test)]
mod jet;
pub mod resolved;

const MAX_QP: usize = 3 * MAX_WALL_LAYERS;
/// Largest Newton step on any scaled unknown before the step counts as damped.
const MAX_NEWTON_STEP: f64 = 0.2;
/// Largest predictor move on any scaled unknown per continuation step.
const MAX_PREDICTOR_STEP: f64 = 0.08;
/// Largest corrector move away from the predictor for a step to count as on-path.
const MAX_CORRECTOR_JUMP: f64 = 0.05;
/// Corrector iterations above which a continuation step is retried smaller.
const ACCEPT_ITERATIONS: usize = 10;
/// Continuation attempts per solve before giving up.
const MAX_CONTINUATION_STEPS: usize = 400;
/// Smallest continuation step, as a fraction of the shear modulus.
const MIN_STEP_SCALED: f64 = 1e-9;
/// Width of the slack fibers' onset as a fraction of the slack strain. The fibers' working
/// strain is small (Kevlar: about 1e-3 at the protocols' highest pressures), so the onset must
/// be narrower than that for the response to become the taut one shifted (at 2 % slack the
/// onset spans 1e-3); Newton and the continuation's step control take the sharper
/// stiffening (a thousandfold, fibers against elastomer) without failing on sweeps of any
/// of the labelled sets' actuators to their protocol's top pressure, 0.2 % to 9 % slack.
pub const SLACK_ONSET_FRACTION: f64 = 0.05;

/// The effective extension `R(e)` of a fiber of extension `e = lambda_f - 1` and slack strain
/// `slack`, with `R'` and `R''`: the fiber stores `k R(e)^2 / 2` per reference area.
///
/// `slack = 0` is the taut fiber, `R = e` (linear in tension and compression, the nominal
/// model, returned exactly). Otherwise the fiber is loose below the slack (no load, and none
/// in compression: a loose fiber cannot push) and taut beyond it, `R = e - slack`, joined
/// over `e` in `slack (1 -+ w/2)` (`w` = [`SLACK_ONSET_FRACTION`]) by the C2 blend
/// `R = w s (t^3 - t^4/2)`, `t` going from 0 to 1 across the onset: `R'` rises as the
/// smoothstep `3t^2 - 2t^3`, so the energy and its Hessian are continuous and Newton
/// sees no kink.
pub fn slack_ramp(extension: f64, slack: f64) -> [f64; 3] {
    if slack == 0.0 {
        return [extension, 1.0, 0.0];
    }
    let width = SLACK_ONSET_FRACTION * slack;
    let x = extension - (slack - 0.5 * width);
    if x <= 0.0 {
        [0.0, 0.0, 0.0]
    } else if x >= width {
        [extension - slack, 1.0, 0.0]
    } else {
        let t = x / width;
        let t2 = t * t;
        [
            width * t2 * t * (1.0 - 0.5 * t),
            t2 * (3.0 - 2.0 * t),
            6.0 * t * (1.0 - t) / width,
        ]
    }
}

/// [`slack_ramp`]'s value for any dual number (the branch chosen on the real part; the
/// polynomial carries the derivatives).
fn slack_ramp_dual<D: DualNum<Primitive = f64> + Copy>(extension: D, slack: f64) -> D {
    if slack == 0.0 {
        return extension;
    }
    let width = SLACK_ONSET_FRACTION * slack;
    let x = extension - (slack - 0.5 * width);
    let xr = x.re();
    if xr <= 0.0 {
        D::zero()
    } else if xr >= width {
        extension - slack
    } else {
        let t = x * (1.0 / width);
        let t3 = t * t * t;
        (t3 - t3 * t * 0.5) * width
    }
}

/// A converged equilibrium in the solver's own scaled unknowns; pass it back to warm-start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// Pressure of this equilibrium (Pa).
    pub pressure_pa: f64,
    /// `[b/B, lambda, gamma*B]`.
    x: [f64; 3],
    /// Derivative of `x` with respect to pressure (1/Pa), for the predictor.
    dxdp: [f64; 3],
    /// Whether the outer surface is on the tube.
    in_contact: bool,
    /// The nodal field of the resolved model (unused with uniform ends).
    field: resolved::Field,
}

impl State {
    /// Whether the segment presses on the tube in this state.
    pub fn in_contact(&self) -> bool {
        self.in_contact
    }
}

/// Derivatives of the outputs with respect to pressure (per Pa).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sensitivity {
    /// d(axial stretch)/dp.
    pub axial_stretch: f64,
    /// d(radial stretch b/B)/dp.
    pub radial_stretch: f64,
    /// d(twist per deformed length)/dp (rad/m/Pa).
    pub twist_rad_per_m: f64,
    /// d(end twist angle)/dp (rad/Pa).
    pub twist_angle_rad: f64,
    /// d(outer diameter)/dp (m/Pa).
    pub outer_diameter_m: f64,
    /// d(deformed length, end to end)/dp (m/Pa).
    pub length_m: f64,
    /// d(cavity volume)/dp (m^3/Pa): the segment's pneumatic compliance.
    pub cavity_volume_m3: f64,
    /// d(contact pressure)/dp (dimensionless).
    pub contact_pressure_pa: f64,
    /// d(contact normal force)/dp (N/Pa).
    pub contact_normal_force_n: f64,
}

/// Everything the model predicts at one pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Response {
    /// Gauge pressure (Pa).
    pub pressure_pa: f64,
    /// `l / L`.
    pub axial_stretch: f64,
    /// `b / B` of the outer surface.
    pub radial_stretch: f64,
    /// Right-handed twist about +Z per unit deformed length (rad/m).
    pub twist_rad_per_m: f64,
    /// Rotation of the free end relative to the fixed end (rad).
    pub twist_angle_rad: f64,
    /// Deformed outer diameter (m).
    pub outer_diameter_m: f64,
    /// Deformed inner radius (m).
    pub inner_radius_m: f64,
    /// Deformed length (m).
    pub length_m: f64,
    /// Cavity volume of the uniformly deformed tube, `pi a^2 l` (m^3).
    pub cavity_volume_m3: f64,
    /// Number of valid entries in the fiber arrays.
    pub fiber_count: usize,
    /// Stretch of each fiber family.
    pub fiber_stretch: [f64; MAX_FIBER_FAMILIES],
    /// Tension in one strand of each family (N).
    pub fiber_tension_n: [f64; MAX_FIBER_FAMILIES],
    /// Pressure of the tube wall on the segment (Pa); 0 out of contact.
    pub contact_pressure_pa: f64,
    /// Length of segment in contact with the tube (m).
    pub contact_length_m: f64,
    /// Total normal force between segment and tube (N).
    pub contact_normal_force_n: f64,
    /// Derivatives with respect to pressure.
    pub d_dp: Sensitivity,
    /// Smallest eigenvalue of the scaled Hessian: a stability margin that tends to zero at
    /// a limit point.
    pub stability_margin: f64,
    /// The converged state, for warm starts.
    pub state: State,
}

impl Response {
    /// Axial force the tube can resist by friction before the segment slips (N).
    pub fn anchoring_force_n(&self, friction_coefficient: f64) -> f64 {
        friction_coefficient * self.contact_normal_force_n
    }
}

/// Kind of loss of stability.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Instability {
    /// The pressure-deformation path has a maximum: above it there is no nearby equilibrium
    /// and the segment would snap.
    LimitPoint,
    /// The radial stretch grows without bound (balloon-like run-away inflation).
    RunAway,
}

impl std::fmt::Display for Instability {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::LimitPoint => "limit point",
            Self::RunAway => "run-away inflation",
        })
    }
}

/// Why a forward solve gave no equilibrium.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// The pressure is negative or not a number.
    #[error("pressure must be a finite gauge pressure >= 0 Pa, got {0}")]
    InvalidPressure(f64),
    /// The stable branch from rest ends below the requested pressure.
    #[error(
        "no stable equilibrium at {requested_pa:.0} Pa: {kind} above {last_stable_pressure_pa:.0} Pa"
    )]
    Unstable {
        /// What kind of instability.
        kind: Instability,
        /// Highest pressure at which a stable equilibrium was found (Pa).
        last_stable_pressure_pa: f64,
        /// The pressure asked for (Pa).
        requested_pa: f64,
    },
    /// The corrector failed for a reason other than instability (e.g. unloading past a
    /// snap-back); should not happen on the loading branch.
    #[error("solver did not converge at {pressure_pa:.0} Pa")]
    NotConverged {
        /// Pressure of the failed step (Pa).
        pressure_pa: f64,
    },
}

#[derive(Clone, Copy)]
struct Corrected {
    x: [f64; 3],
    g: Vector3<f64>,
    h: Matrix3<f64>,
    iterations: usize,
    damped: bool,
}

/// One fiber-reinforced segment, ready to solve. Construction precomputes the quadrature
/// and scaled constants; solving never allocates.
#[derive(Clone, Debug)]
pub struct Actuator {
    params: ActuatorParams,
    numerics: Numerics,
    mu_ref_pa: f64,
    outer_radius_m: f64,
    /// `1 - (A/B)^2`.
    wall_c: f64,
    nq: usize,
    /// `(R/B)^2` at each quadrature point.
    q_r2: [f64; MAX_QP],
    /// `1 / q_r2` (the same value the section energy divided for at every call).
    q_inv_r2: [f64; MAX_QP],
    /// `1 - (R/B)^2`.
    q_c: [f64; MAX_QP],
    /// `2 pi w (R/B) / mu_ref` folded weight.
    q_w: [f64; MAX_QP],
    /// `sum_q w/r2, sum_q w c/r2, sum_q w, sum_q w c` (`r2 = q_r2`, `c = q_c`, `w = q_w`):
    /// the resolved neo-Hookean element's state-independent sums, once.
    q_moments: [f64; 4],
    nf: usize,
    f_cos: [f64; MAX_FIBER_FAMILIES],
    f_sin: [f64; MAX_FIBER_FAMILIES],
    /// `2 pi k / (mu_ref B) / 2`.
    f_kappa: [f64; MAX_FIBER_FAMILIES],
    /// Slack strain of each family (0 = taut).
    f_slack: [f64; MAX_FIBER_FAMILIES],
    tube_rb: Option<f64>,
    rest: State,
}

// 3-point Gauss-Legendre on [-1, 1].
const GL3_X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
const GL3_W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];

impl Actuator {
    /// Builds the model; fails with the first invalid parameter.
    ///
    /// Static effects in `params.effects` (fiber-angle offset, Gent law) are folded into the
    /// parameters solved (see [`crate::effects::Effects::fold_static`]); [`Actuator::params`]
    /// returns the folded set.
    pub fn new(params: ActuatorParams, numerics: Numerics) -> Result<Self, ParamError> {
        params.validate()?;
        let params = crate::effects::Effects::fold_static(&params);
        params.validate()?;
        numerics.validate()?;
        let mu = params.elastomer.initial_shear_modulus_pa();
        let big_b = params.geometry.outer_radius_m();
        let a0 = params.geometry.inner_radius_m / big_b;
        let mut q_r2 = [0.0; MAX_QP];
        let mut q_c = [0.0; MAX_QP];
        let mut q_w = [0.0; MAX_QP];
        let layers = numerics.wall_layers;
        let h = (1.0 - a0) / layers as f64;
        let mut nq = 0;
        for l in 0..layers {
            let lo = a0 + h * l as f64;
            for k in 0..3 {
                let r = lo + h * 0.5 * (GL3_X[k] + 1.0);
                q_r2[nq] = r * r;
                q_c[nq] = 1.0 - r * r;
                q_w[nq] = 2.0 * PI * GL3_W[k] * h * 0.5 * r / mu;
                nq += 1;
            }
        }
        let mut f_cos = [0.0; MAX_FIBER_FAMILIES];
        let mut f_sin = [0.0; MAX_FIBER_FAMILIES];
        let mut f_kappa = [0.0; MAX_FIBER_FAMILIES];
        let mut f_slack = [0.0; MAX_FIBER_FAMILIES];
        for (i, f) in params.fibers.iter().enumerate() {
            f_slack[i] = f.slack_strain;
            f_cos[i] = f.angle_rad.cos();
            f_sin[i] = f.angle_rad.sin();
            f_kappa[i] = PI * f.membrane_stiffness_n_per_m() / (mu * big_b);
        }
        let mut act = Self {
            nf: params.fibers.len(),
            tube_rb: params.tube.map(|t| t.inner_radius_m / big_b),
            params,
            numerics,
            mu_ref_pa: mu,
            outer_radius_m: big_b,
            wall_c: 1.0 - a0 * a0,
            nq,
            q_r2,
            q_inv_r2: q_r2.map(|r2| 1.0 / r2),
            q_c,
            q_w,
            q_moments: (0..nq).fold([0.0; 4], |[a, b, c, d], q| {
                let w = q_w[q];
                [
                    a + w / q_r2[q],
                    b + w * q_c[q] / q_r2[q],
                    c + w,
                    d + w * q_c[q],
                ]
            }),
            f_cos,
            f_sin,
            f_kappa,
            f_slack,
            rest: State {
                pressure_pa: 0.0,
                x: [1.0, 1.0, 0.0],
                dxdp: [0.0; 3],
                in_contact: false,
                field: resolved::Field::ZERO,
            },
        };
        if act.params.ends == crate::params::Ends::Plugged {
            act.rest = act.resolved_rest()?;
            return Ok(act);
        }
        let (_, _, h) = act.eval(&act.rest.x, 0.0);
        let dx = h
            .cholesky()
            .map(|c| c.solve(&act.dvolume(&act.rest.x)))
            .ok_or(ParamError::Invalid {
                field: "params",
                reason: "give an unloaded state that is not stable (check moduli)",
            })?;
        act.rest.dxdp = [dx[0] / mu, dx[1] / mu, dx[2] / mu];
        // A tube that touches at rest: start in contact.
        if let Some(rt) = act.tube_rb {
            act.rest.in_contact = rt <= 1.0;
        }
        Ok(act)
    }

    /// The parameters this model solves (as given, with static effects folded in).
    pub fn params(&self) -> &ActuatorParams {
        &self.params
    }

    /// The numerical settings.
    pub fn numerics(&self) -> &Numerics {
        &self.numerics
    }

    /// The unloaded state (p = 0), the start of every path.
    pub fn rest_state(&self) -> State {
        self.rest
    }

    /// Scaled potential energy `Pi / (mu_ref B^2)` per unit reference length, generic over
    /// the number type so duals give exact derivatives.
    fn energy<D: DualNum<Primitive = f64> + Copy>(&self, x: [D; 3], p_scaled: f64) -> D {
        self.section_energy(x[0], x[1], x[2], None, p_scaled)
    }

    /// The energy density of one cross-section per unit reference length (scaled by
    /// `mu_ref B^2`): the through-wall incompressible map at outer radius `b` (scaled by `B`),
    /// axial stretch `lam` and twist rate `g` (times `B`). `slope`, for the resolved model,
    /// is `(db/dZ, dlam/dZ)`: planes `Z = const` stay planes, so the wall gains the entry
    /// `dr/dZ` of the deformation gradient, with `r dr/dZ = b b' + (B^2 - R^2) lam' / (2 lam^2)`
    /// from the same map, and the fibers the meridional slope `b'`. `None` is the uniform
    /// section. Shared by both solvers so they integrate the same energy.
    fn section_energy<D: DualNum<Primitive = f64> + Copy>(
        &self,
        b: D,
        lam: D,
        g: D,
        slope: Option<(D, D)>,
        p_scaled: f64,
    ) -> D {
        let inv_lam = lam.recip();
        let inv_lam2 = inv_lam * inv_lam;
        let lam2 = lam * lam;
        let b2 = b * b;
        let g2 = g * g;
        let mat = &self.params.elastomer;
        let uses_i2 = mat.uses_i2();
        let mut u = D::zero();
        for q in 0..self.nq {
            let (r2, inv_r2) = (self.q_r2[q], self.q_inv_r2[q]);
            let s = b2 - inv_lam * self.q_c[q]; // (r/B)^2
            let inv_s = s.recip();
            let mut i1 = inv_s * inv_lam2 * r2 + s * inv_r2 + s * g2 + lam2;
            let mut i2 = if uses_i2 {
                lam2 * s * inv_r2 + inv_s * r2 + g2 * inv_lam2 * r2 + inv_lam2
            } else {
                D::from(3.0)
            };
            if let Some((db, dlam)) = slope {
                // (r dr/dZ)^2; F_rZ^2 = t^2 / s adds to I1, F_rZ^2 (r/R)^2 to I2.
                let t = b * db + dlam * inv_lam2 * (0.5 * self.q_c[q]);
                let t2 = t * t;
                i1 += t2 * inv_s;
                if uses_i2 {
                    i2 += t2 * inv_r2;
                }
            }
            u += mat.energy_density(i1, i2) * self.q_w[q];
        }
        let u = self.add_fibers(u, b, lam, g, slope.map(|s| s.0));
        u - (b2 * lam - self.wall_c) * (PI * p_scaled)
    }

    /// `u` plus the fibers' membrane energy per unit reference length (scaled), with the
    /// meridional slope `db` of the resolved model (the outer surface then stretches by
    /// `sqrt(lam^2 + db^2)` along the meridian).
    fn add_fibers<D: DualNum<Primitive = f64> + Copy>(
        &self,
        mut u: D,
        b: D,
        lam: D,
        g: D,
        db: Option<D>,
    ) -> D {
        for f in 0..self.nf {
            let hoop = b * (g * self.f_sin[f] + self.f_cos[f]);
            let axial2 = match db {
                Some(db) => (lam * lam + db * db) * (self.f_sin[f] * self.f_sin[f]),
                None => {
                    let axial = lam * self.f_sin[f];
                    axial * axial
                }
            };
            let lf = (hoop * hoop + axial2).sqrt();
            let e = slack_ramp_dual(lf - 1.0, self.f_slack[f]);
            u += e * e * self.f_kappa[f];
        }
        u
    }

    /// Scaled energy, gradient and Hessian at `x`.
    fn eval(&self, x: &[f64; 3], p_scaled: f64) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let v = SVector::<f64, 3>::from(*x);
        hessian(
            |y: SVector<Dual2SVec64<3>, 3>| self.energy([y[0], y[1], y[2]], p_scaled),
            &v,
        )
    }

    /// Gradient of the scaled cavity volume `V' = pi (b'^2 lambda - (1 - A'^2))`.
    fn dvolume(&self, x: &[f64; 3]) -> Vector3<f64> {
        Vector3::new(2.0 * PI * x[0] * x[1], PI * x[0] * x[0], 0.0)
    }

    fn admissible(&self, x: &[f64; 3]) -> bool {
        let a2 = x[0] * x[0] - self.wall_c / x[1];
        x.iter().all(|v| v.is_finite()) && x[1] > 1e-3 && x[0] > 0.0 && a2 > 1e-9
    }

    /// Newton corrector at fixed scaled pressure; `contact` pins `b/B`.
    fn correct(&self, x0: [f64; 3], p_scaled: f64, contact: Option<f64>) -> Option<Corrected> {
        let mut x = x0;
        if let Some(rt) = contact {
            x[0] = rt;
        }
        let mut damped = false;
        for it in 0..self.numerics.max_newton_iterations {
            if !self.admissible(&x) {
                return None;
            }
            let (e, g, h) = self.eval(&x, p_scaled);
            if !e.is_finite() || !g.iter().chain(h.iter()).all(|v| v.is_finite()) {
                return None;
            }
            let dx = match contact {
                None => solve_sym3(&h, &-g)?,
                Some(_) => {
                    let hr = Matrix2::new(h[(1, 1)], h[(1, 2)], h[(2, 1)], h[(2, 2)]);
                    let r = hr.lu().solve(&Vector2::new(-g[1], -g[2]))?;
                    Vector3::new(0.0, r[0], r[1])
                }
            };
            let mut step = dx;
            let n = step.amax();
            if !n.is_finite() {
                return None;
            }
            if n > MAX_NEWTON_STEP {
                step *= MAX_NEWTON_STEP / n;
                damped = true;
            }
            let mut t = 1.0;
            let mut xt;
            loop {
                xt = [x[0] + t * step[0], x[1] + t * step[1], x[2] + t * step[2]];
                if self.admissible(&xt) && self.energy(xt, p_scaled).is_finite() {
                    break;
                }
                t *= 0.5;
                damped = true;
                if t < 1e-6 {
                    return None;
                }
            }
            x = xt;
            if t * n <= self.numerics.step_tolerance {
                // First-order update of the gradient to the final point (it feeds the
                // contact multiplier).
                let g1 = g + h * (step * t);
                return Some(Corrected {
                    x,
                    g: g1,
                    h,
                    iterations: it + 1,
                    damped,
                });
            }
        }
        None
    }

    /// Equilibrium at one pressure near `pred`, choosing free or contact.
    fn equilibrium(&self, p_scaled: f64, pred: [f64; 3]) -> Option<(Corrected, bool, f64)> {
        let contact_solve = |x0: [f64; 3], rt: f64| {
            let c = self.correct(x0, p_scaled, Some(rt))?;
            let pc = -c.g[0] / (2.0 * PI * c.x[0] * c.x[1]);
            Some((c, pc))
        };
        match self.tube_rb {
            Some(rt) if pred[0] >= rt => {
                let (c, pc) = contact_solve(pred, rt)?;
                if pc >= 0.0 {
                    return Some((c, true, pc));
                }
                let f = self.correct(pred, p_scaled, None)?;
                (f.x[0] <= rt).then_some((f, false, 0.0))
            }
            Some(rt) => {
                let f = self.correct(pred, p_scaled, None)?;
                if f.x[0] <= rt {
                    return Some((f, false, 0.0));
                }
                let (c, pc) = contact_solve(f.x, rt)?;
                (pc >= 0.0).then_some((c, true, pc))
            }
            None => self.correct(pred, p_scaled, None).map(|f| (f, false, 0.0)),
        }
    }

    /// Solves at `pressure_pa` by continuation from `start` (any earlier state of this
    /// actuator). Never allocates.
    pub fn solve_from(&self, start: &State, pressure_pa: f64) -> Result<Response, SolveError> {
        if !pressure_pa.is_finite() || pressure_pa < 0.0 {
            return Err(SolveError::InvalidPressure(pressure_pa));
        }
        match self.continuation(start, pressure_pa) {
            Err(SolveError::NotConverged { .. }) if start != &self.rest => {
                // A foreign or stale warm start: fall back to the path from rest.
                self.continuation(&self.rest, pressure_pa)
            }
            r => r,
        }
    }

    /// Solves at `pressure_pa` along the loading path from rest.
    pub fn solve(&self, pressure_pa: f64) -> Result<Response, SolveError> {
        self.solve_from(&self.rest, pressure_pa)
    }

    fn continuation(&self, start: &State, pressure_pa: f64) -> Result<Response, SolveError> {
        if self.params.ends == crate::params::Ends::Plugged {
            return self.resolved_continuation(start, pressure_pa);
        }
        let mu = self.mu_ref_pa;
        let target = pressure_pa / mu;
        let mut cur_p = start.pressure_pa / mu;
        let mut cur_x = start.x;
        let mut cur_dx = start.dxdp.map(|v| v * mu);
        let mut h = target - cur_p;
        let unstable = |kind, last: f64| SolveError::Unstable {
            kind,
            last_stable_pressure_pa: last * mu,
            requested_pa: pressure_pa,
        };
        for _ in 0..MAX_CONTINUATION_STEPS {
            let remaining = target - cur_p;
            let mut step = if remaining.abs() <= h.abs() {
                remaining
            } else {
                h
            };
            // Keep the predictor on the path.
            let move_max = cur_dx.iter().fold(0.0f64, |m, v| m.max(v.abs())) * step.abs();
            if move_max > MAX_PREDICTOR_STEP {
                step *= MAX_PREDICTOR_STEP / move_max;
            }
            let pt = cur_p + step;
            let pred = [0, 1, 2].map(|i| cur_x[i] + cur_dx[i] * step);
            let accepted = self.equilibrium(pt, pred).and_then(|(c, contact, pc)| {
                let jump = (0..3).fold(0.0f64, |m, i| m.max((c.x[i] - pred[i]).abs()));
                let ok =
                    !c.damped && c.iterations <= ACCEPT_ITERATIONS && jump <= MAX_CORRECTOR_JUMP;
                if !ok {
                    return None;
                }
                self.response(pt * mu, &c, contact, pc)
            });
            match accepted {
                Some(r) => {
                    if r.radial_stretch > self.numerics.max_radial_stretch {
                        return Err(unstable(Instability::RunAway, cur_p));
                    }
                    cur_p = pt;
                    cur_x = r.state.x;
                    cur_dx = r.state.dxdp.map(|v| v * mu);
                    if pt == target {
                        // Report exactly the pressure asked for, not its scaled round trip.
                        let mut r = r;
                        r.pressure_pa = pressure_pa;
                        r.state.pressure_pa = pressure_pa;
                        return Ok(r);
                    }
                    h = step * 2.0;
                }
                None => {
                    h = step * 0.5;
                    if h.abs() < MIN_STEP_SCALED {
                        return if step > 0.0 {
                            Err(unstable(Instability::LimitPoint, cur_p))
                        } else {
                            Err(SolveError::NotConverged {
                                pressure_pa: pt * mu,
                            })
                        };
                    }
                }
            }
        }
        Err(SolveError::NotConverged { pressure_pa })
    }

    /// Outputs at a converged point; `None` if it is not stable.
    fn response(
        &self,
        pressure_pa: f64,
        c: &Corrected,
        contact: bool,
        pc_scaled: f64,
    ) -> Option<Response> {
        let mu = self.mu_ref_pa;
        let big_b = self.outer_radius_m;
        let len = self.params.geometry.length_m;
        let [b, lam, g] = c.x;
        let dv = self.dvolume(&c.x);
        // Tangent dx/dp' and stability margin, free or with b pinned.
        let (dx, margin, dpc) = if contact {
            let hr = Matrix2::new(c.h[(1, 1)], c.h[(1, 2)], c.h[(2, 1)], c.h[(2, 2)]);
            let eig = hr.symmetric_eigenvalues();
            let margin = eig.min();
            if margin <= 0.0 {
                return None;
            }
            let r = hr.cholesky()?.solve(&Vector2::new(dv[1], dv[2]));
            let dxr = Vector3::new(0.0, r[0], r[1]);
            // p_c' = -g_b / (2 pi b lambda); differentiate along the path.
            let dgb = (c.h.row(0) * dxr)[0] - dv[0];
            let dpc = -(dgb / (2.0 * PI * b * lam) - c.g[0] / (2.0 * PI * b * lam * lam) * dxr[1]);
            (dxr, margin, dpc)
        } else {
            let margin = c.h.symmetric_eigenvalues().min();
            if margin <= 0.0 {
                return None;
            }
            (c.h.cholesky()?.solve(&dv), margin, 0.0)
        };
        let dxdp = [dx[0] / mu, dx[1] / mu, dx[2] / mu];
        let a2 = b * b - self.wall_c / lam;
        let twist = g / (big_b * lam);
        let mut fiber_stretch = [0.0; MAX_FIBER_FAMILIES];
        let mut fiber_tension_n = [0.0; MAX_FIBER_FAMILIES];
        for (i, f) in self.params.fibers.iter().enumerate() {
            let hoop = b * (self.f_cos[i] + g * self.f_sin[i]);
            let axial = lam * self.f_sin[i];
            fiber_stretch[i] = (hoop * hoop + axial * axial).sqrt();
            fiber_tension_n[i] = strand_tension_n(f, fiber_stretch[i]);
        }
        let frac = self.params.contact_length_fraction;
        let (pc, lc) = if contact {
            (pc_scaled * mu, frac * lam * len)
        } else {
            (0.0, 0.0)
        };
        let circ = 2.0 * PI * b * big_b;
        let d_pc = dpc; // dp_c'/dp' == dp_c/dp
        let d_lc = if contact { frac * len * dxdp[1] } else { 0.0 };
        Some(Response {
            pressure_pa,
            axial_stretch: lam,
            radial_stretch: b,
            twist_rad_per_m: twist,
            twist_angle_rad: g * len / big_b,
            outer_diameter_m: 2.0 * b * big_b,
            inner_radius_m: a2.sqrt() * big_b,
            length_m: lam * len,
            cavity_volume_m3: PI * a2 * lam * big_b * big_b * len,
            fiber_count: self.nf,
            fiber_stretch,
            fiber_tension_n,
            contact_pressure_pa: pc,
            contact_length_m: lc,
            contact_normal_force_n: pc * circ * lc,
            d_dp: Sensitivity {
                contact_pressure_pa: d_pc,
                contact_normal_force_n: circ * (d_pc * lc + pc * d_lc),
                ..self.kinematic_sensitivity(&c.x, &dxdp)
            },
            stability_margin: margin,
            state: State {
                pressure_pa,
                x: c.x,
                dxdp,
                in_contact: contact,
                field: resolved::Field::ZERO,
            },
        })
    }

    /// Follows the loading path through `pressures_pa` (any order; ascending is fastest),
    /// writing one result per pressure into `out` (which must be as long). Never allocates.
    pub fn sweep_into(&self, pressures_pa: &[f64], out: &mut [Result<Response, SolveError>]) {
        let mut cur = self.rest;
        let mut limit: Option<SolveError> = None;
        for (p, slot) in pressures_pa.iter().zip(out.iter_mut()) {
            if let Some(SolveError::Unstable {
                kind,
                last_stable_pressure_pa,
                ..
            }) = limit
                && *p > last_stable_pressure_pa
            {
                *slot = Err(SolveError::Unstable {
                    kind,
                    last_stable_pressure_pa,
                    requested_pa: *p,
                });
                continue;
            }
            *slot = self.solve_from(&cur, *p);
            match slot {
                Ok(r) => cur = r.state,
                Err(e @ SolveError::Unstable { .. }) => limit = Some(*e),
                Err(_) => {}
            }
        }
    }

    /// [`Actuator::sweep_into`] returning a new vector.
    pub fn sweep(&self, pressures_pa: &[f64]) -> Vec<Result<Response, SolveError>> {
        let mut out = vec![
            Err(SolveError::NotConverged {
                pressure_pa: f64::NAN
            });
            pressures_pa.len()
        ];
        self.sweep_into(pressures_pa, &mut out);
        out
    }

    /// Derivatives of the outputs at equilibrium `r` with respect to one fit parameter, for
    /// a calibration fitter: the equilibrium `g(x, theta) = 0` moves by
    /// `dx/dtheta = -H^-1 dg/dtheta` (implicit differentiation with the exact Hessian at the
    /// solution; in contact `b` stays pinned to the tube). `dg/dtheta` is a central difference
    /// of the exact energy gradient at fixed `x` (relative step 1e-6). The fields of the
    /// returned [`Sensitivity`] are then per unit of the parameter instead of per Pa. In
    /// contact the contact pressure is the radial reaction `p_c = -G_b / (2 pi b lambda B^2)`
    /// (`G` the physical energy gradient), so its derivative follows from `dG_b/dtheta` at
    /// fixed `x` plus the Hessian's row times `dx`; the normal force adds the contact length's
    /// change. Builds two perturbed models, so it allocates: for a fitter, not the control
    /// loop.
    pub fn parameter_sensitivity(
        &self,
        r: &Response,
        param: crate::FitParameter,
    ) -> Result<Sensitivity, ParamError> {
        if self.params.ends == crate::params::Ends::Plugged {
            return self.resolved_parameter_sensitivity(r, param);
        }
        let theta = self.params.get(param);
        let h = 1e-6
            * theta.abs().max(1.0)
            * if matches!(param, crate::FitParameter::FiberAngleOffsetRad) {
                1e-3
            } else {
                1.0
            };
        let side = |v: f64| Actuator::new(self.params.with(param, v), self.numerics);
        let (lo, hi) = self.params.difference_points(param, h);
        let (plus, minus) = (side(hi)?, side(lo)?);
        let x = r.state.x;
        let p = r.pressure_pa;
        // Physical energy gradients (the scaled ones differ by mu_ref B^2, which a shear
        // modulus change alters).
        let b2 = self.outer_radius_m * self.outer_radius_m;
        let phys = |a: &Actuator| {
            let (_, g, _) = a.eval(&x, p / a.mu_ref_pa);
            g * (a.mu_ref_pa * b2)
        };
        let dg = (phys(&plus) - phys(&minus)) / (hi - lo);
        let (_, gs, hs) = self.eval(&x, p / self.mu_ref_pa);
        let hp = hs * (self.mu_ref_pa * b2);
        if !r.state.in_contact {
            let dx = solve_sym3(&hp, &-dg).unwrap_or_else(Vector3::zeros);
            return Ok(self.kinematic_sensitivity(&x, &[dx[0], dx[1], dx[2]]));
        }
        let hr = Matrix2::new(hp[(1, 1)], hp[(1, 2)], hp[(2, 1)], hp[(2, 2)]);
        let d = hr
            .lu()
            .solve(&Vector2::new(-dg[1], -dg[2]))
            .unwrap_or_else(Vector2::zeros);
        let dx = Vector3::new(0.0, d[0], d[1]);
        // p_c = -G_b / (2 pi b lambda B^2) with b pinned: differentiate G_b (partial in theta
        // plus the Hessian's row along dx) and the lambda in the denominator.
        let [b, lam, _] = x;
        let g_b = gs[0] * (self.mu_ref_pa * b2);
        let dg_b = dg[0] + (hp.row(0) * dx)[0];
        let ring = 2.0 * PI * b * b2;
        let d_pc = -(dg_b / (ring * lam) - g_b / (ring * lam * lam) * dx[1]);
        let len = self.params.geometry.length_m;
        let lc = self.params.contact_length_fraction * lam * len;
        let d_lc = self.params.contact_length_fraction * len * dx[1];
        let circ = 2.0 * PI * b * self.outer_radius_m;
        Ok(Sensitivity {
            contact_pressure_pa: d_pc,
            contact_normal_force_n: circ * (d_pc * lc + r.contact_pressure_pa * d_lc),
            ..self.kinematic_sensitivity(&x, &[dx[0], dx[1], dx[2]])
        })
    }

    /// The outputs' derivatives (contact fields zero) from the derivative `dx` of the scaled
    /// unknowns at `x`, with respect to whatever `dx` is taken against.
    fn kinematic_sensitivity(&self, x: &[f64; 3], dx: &[f64; 3]) -> Sensitivity {
        let (big_b, len) = (self.outer_radius_m, self.params.geometry.length_m);
        let [_, lam, g] = *x;
        let dv = self.dvolume(x);
        Sensitivity {
            axial_stretch: dx[1],
            radial_stretch: dx[0],
            twist_rad_per_m: (dx[2] * lam - g * dx[1]) / (big_b * lam * lam),
            twist_angle_rad: dx[2] * len / big_b,
            outer_diameter_m: 2.0 * big_b * dx[0],
            length_m: dx[1] * len,
            cavity_volume_m3: (dv[0] * dx[0] + dv[1] * dx[1]) * big_b * big_b * len,
            contact_pressure_pa: 0.0,
            contact_normal_force_n: 0.0,
        }
    }

    /// Gradient of the scaled energy at a state (for tests of the tangent).
    #[doc(hidden)]
    pub fn debug_gradient(&self, x: [f64; 3], pressure_pa: f64) -> [f64; 3] {
        let (_, g, _) = self.eval(&x, pressure_pa / self.mu_ref_pa);
        [g[0], g[1], g[2]]
    }

    /// Hessian of the scaled energy at a state (for tests of the tangent).
    #[doc(hidden)]
    pub fn debug_hessian(&self, x: [f64; 3], pressure_pa: f64) -> [[f64; 3]; 3] {
        let (_, _, h) = self.eval(&x, pressure_pa / self.mu_ref_pa);
        [0, 1, 2].map(|i| [0, 1, 2].map(|j| h[(i, j)]))
    }

    /// Scaled energy at a state (for tests of the tangent).
    #[doc(hidden)]
    pub fn debug_energy(&self, x: [f64; 3], pressure_pa: f64) -> f64 {
        self.energy(x, pressure_pa / self.mu_ref_pa)
    }

    /// The scaled unknowns `[b/B, lambda, gamma B]` of a state.
    pub fn unknowns(state: &State) -> [f64; 3] {
        state.x
    }
}

/// Tension in one strand (N) of family `f` at fiber stretch `stretch`: `E A_f R R'` from
/// the stored `E A_f R^2 / 2` per strand length ([`slack_ramp`]).
pub(crate) fn strand_tension_n(f: &crate::params::FiberFamily, stretch: f64) -> f64 {
    let [r, dr, _] = slack_ramp(stretch - 1.0, f.slack_strain);
    f.modulus_pa * f.strand_area_m2() * r * dr
}

/// Solves a symmetric 3x3 system, preferring Cholesky and falling back to LU when the
/// matrix is indefinite away from equilibrium.
fn solve_sym3(h: &Matrix3<f64>, rhs: &Vector3<f64>) -> Option<Vector3<f64>> {
    if let Some(c) = h.cholesky() {
        return Some(c.solve(rhs));
    }
    h.lu().solve(rhs)
}
