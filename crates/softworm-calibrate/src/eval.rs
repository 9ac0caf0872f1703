//! Predicting the rig's outputs and their derivatives: the effects' pre-step on the load
//! history, then the static model read off tabulated loading paths (cubic Hermite on exact
//! equilibria, error below 1e-5 in the stretches: far below any camera's noise).
//!
//! Derivatives, for the fitter's exact Jacobian:
//! - with respect to the effective pressure: the derivative of the path's cubic Hermite
//!   interpolant ([`Characteristic::interpolate`]), taken as a symmetric difference of
//!   +-1e-3 Pa on that cubic (exact to rounding inside an interval, 1e-12 relative; the
//!   characteristic does not expose the derivative of its interpolant, and the contact-onset
//!   split of its intervals is private to it);
//! - with respect to the modulus scale: one table per modulus scale `1.05^k`
//!   (`k = -19..=19`, 0.40 to 2.53; about 1 ms each), joined by cubic Hermite interpolation in `ln(scale)` with
//!   slopes from the neighbouring tables, differentiated analytically;
//! - with respect to a static parameter ([`FitParameter`], e.g. the fiber-angle offset):
//!   [`softworm_model::Actuator::parameter_sensitivity`] at every tabulated equilibrium,
//!   interpolated along the path by cubic Hermite with slopes from the neighbouring nodes.

use crate::CalibrateError;
use softworm_model::{
    ActuatorParams, Characteristic, EffectiveLoad, Effects, FitParameter, LoadSample, Numerics,
};

/// Number of measured outputs: axial stretch, radial stretch, twist rate.
pub const OUTPUTS: usize = 3;

/// Ratio of neighbouring modulus scales tabulated for a modulus that differs from declared.
const SCALE_RATIO: f64 = 1.02;
/// Tables on each side of the declared modulus.
const SCALE_STEPS: i32 = 47;
/// Pressure step of the symmetric difference on the cubic interpolant (Pa).
const SLOPE_STEP_PA: f64 = 1e-3;

/// Which modulus scales a [`StaticModel`] tabulates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scales {
    /// Only the declared modulus (scale 1).
    Declared,
    /// `1.05^k` for `k = -19..=19`: a modulus scale or drift is being fitted.
    Grid,
}

/// Outputs and their pressure derivatives.
type ValueAndSlope = ([f64; OUTPUTS], [f64; OUTPUTS]);

struct Table {
    path: Characteristic,
    top_pa: f64,
    /// Per tabulated equilibrium, the outputs' derivatives with respect to the static
    /// parameter the model was built for.
    sensitivity: Option<Vec<[f64; OUTPUTS]>>,
}

/// Outputs at one load with their derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Axial stretch, radial stretch, twist rate.
    pub outputs: [f64; OUTPUTS],
    /// Per Pa of effective pressure.
    pub d_pressure: [f64; OUTPUTS],
    /// Per unit of modulus scale (zero with [`Scales::Declared`]).
    pub d_modulus_scale: [f64; OUTPUTS],
    /// Per unit of the static parameter the model was built with (zero without one).
    pub d_static: [f64; OUTPUTS],
}

/// The static model of one set of parameters, tabulated, at one or several modulus scales.
pub struct StaticModel {
    /// `(ln scale, table)`, scales ascending. Tables other than the declared modulus's are
    /// built the first time they are read (a fit visits a few of them; `None` if the model
    /// has no path at that modulus).
    tables: Vec<(f64, std::cell::OnceCell<Option<Table>>)>,
    /// What the lazy tables are built from: the static parameters, their shear modulus,
    /// the highest pressure, the sensitivity to tabulate.
    source: (ActuatorParams, f64, f64, Option<FitParameter>),
}

fn outputs_of(r: &softworm_model::Interpolated) -> [f64; OUTPUTS] {
    [r.axial_stretch, r.radial_stretch, r.twist_rad_per_m]
}

impl Table {
    fn new(
        params: ActuatorParams,
        max_pressure_pa: f64,
        sensitivity: Option<FitParameter>,
    ) -> Result<Self, CalibrateError> {
        let model = |e: String| CalibrateError::Model(e);
        let act = softworm_model::Actuator::new(params, Numerics::default())
            .map_err(|e| model(e.to_string()))?;
        let path = Characteristic::new(act, max_pressure_pa).map_err(|e| model(e.to_string()))?;
        let top_pa = path.table().last().map_or(0.0, |r| r.pressure_pa);
        let sensitivity = match sensitivity {
            None => None,
            Some(param) => Some(
                path.table()
                    .iter()
                    .map(|r| {
                        path.actuator()
                            .parameter_sensitivity(r, param)
                            .map(|s| [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m])
                            .map_err(|e| model(e.to_string()))
                    })
                    .collect::<Result<Vec<_>, _>>()?,
            ),
        };
        Ok(Self {
            path,
            top_pa,
            sensitivity,
        })
    }

    fn read(&self, p: f64) -> Option<[f64; OUTPUTS]> {
        if p > self.top_pa * 1.0001 {
            return None;
        }
        self.path.interpolate(p).map(|r| outputs_of(&r))
    }

    /// Outputs and their pressure derivative at `p`.
    fn read_with_slope(&self, p: f64) -> Option<ValueAndSlope> {
        let y = self.read(p)?;
        let h = SLOPE_STEP_PA;
        // One-sided at rest and at the path's end (the interpolant is clamped beyond it).
        let (a, b) = if p - h < 0.0 {
            (p, p + h)
        } else if p + h > self.top_pa {
            (p - h, p)
        } else {
            (p - h, p + h)
        };
        let (ya, yb) = (
            outputs_of(&self.path.interpolate(a)?),
            outputs_of(&self.path.interpolate(b)?),
        );
        let mut d = [0.0; OUTPUTS];
        for k in 0..OUTPUTS {
            d[k] = (yb[k] - ya[k]) / (b - a);
        }
        Some((y, d))
    }

    /// The static sensitivity at `p`, interpolated between tabulated equilibria.
    fn sensitivity_at(&self, p: f64) -> [f64; OUTPUTS] {
        let Some(s) = &self.sensitivity else {
            return [0.0; OUTPUTS];
        };
        let nodes = self.path.table();
        let n = nodes.len();
        if n < 2 {
            return s.first().copied().unwrap_or([0.0; OUTPUTS]);
        }
        let p = p.clamp(0.0, nodes[n - 1].pressure_pa);
        let i = nodes
            .partition_point(|r| r.pressure_pa <= p)
            .saturating_sub(1)
            .min(n - 2);
        let x = |j: usize| nodes[j].pressure_pa;
        let slope = |j: usize, k: usize| {
            let (lo, hi) = (j.saturating_sub(1), (j + 1).min(n - 1));
            (s[hi][k] - s[lo][k]) / (x(hi) - x(lo))
        };
        let h = x(i + 1) - x(i);
        if h <= 0.0 {
            return s[i];
        }
        let t = (p - x(i)) / h;
        let (h00, h10, h01, h11) = hermite(t);
        let mut out = [0.0; OUTPUTS];
        for (k, o) in out.iter_mut().enumerate() {
            *o = h00 * s[i][k]
                + h10 * h * slope(i, k)
                + h01 * s[i + 1][k]
                + h11 * h * slope(i + 1, k);
        }
        out
    }
}

/// Cubic Hermite basis at `t`.
fn hermite(t: f64) -> (f64, f64, f64, f64) {
    let (t2, t3) = (t * t, t * t * t);
    (
        2.0 * t3 - 3.0 * t2 + 1.0,
        t3 - 2.0 * t2 + t,
        -2.0 * t3 + 3.0 * t2,
        t3 - t2,
    )
}

/// Derivative of the cubic Hermite basis with respect to `t`.
fn hermite_dt(t: f64) -> (f64, f64, f64, f64) {
    let t2 = t * t;
    (
        6.0 * t2 - 6.0 * t,
        3.0 * t2 - 4.0 * t + 1.0,
        -6.0 * t2 + 6.0 * t,
        3.0 * t2 - 2.0 * t,
    )
}

impl StaticModel {
    /// Tabulates `params` (its static effects folded in, its time-dependent effects
    /// ignored: the pre-step applies them) up to `max_pressure_pa`, at the modulus scales of
    /// `scales` (relative to `params`' own modulus, its `modulus_scale` included).
    pub fn new(
        params: &ActuatorParams,
        max_pressure_pa: f64,
        scales: Scales,
    ) -> Result<Self, CalibrateError> {
        Self::build(params, max_pressure_pa, scales, None)
    }

    /// As [`StaticModel::new`] at the declared modulus, with the outputs' derivatives with
    /// respect to `param` tabulated along the path (for [`Point::d_static`]).
    pub fn with_sensitivity(
        params: &ActuatorParams,
        max_pressure_pa: f64,
        param: FitParameter,
    ) -> Result<Self, CalibrateError> {
        Self::build(params, max_pressure_pa, Scales::Declared, Some(param))
    }

    fn build(
        params: &ActuatorParams,
        max_pressure_pa: f64,
        scales: Scales,
        sensitivity: Option<FitParameter>,
    ) -> Result<Self, CalibrateError> {
        let ks: Vec<i32> = match scales {
            Scales::Declared => vec![0],
            Scales::Grid => (-SCALE_STEPS..=SCALE_STEPS).collect(),
        };
        // Time-dependent effects are applied by the pre-step, not the table.
        let statics = Effects::fold_static(&ActuatorParams {
            effects: Effects {
                fiber_angle_offset_rad: params.effects.fiber_angle_offset_rad,
                gent_locking_jm: params.effects.gent_locking_jm,
                modulus_scale: params.effects.modulus_scale,
                fiber_slack_strain: params.effects.fiber_slack_strain,
                ..Effects::default()
            },
            ..params.clone()
        });
        let mu = statics.get(FitParameter::ShearModulusPa);
        let mut tables = Vec::with_capacity(ks.len());
        for k in ks {
            let cell = std::cell::OnceCell::new();
            if k == 0 {
                // The declared modulus is built now, so its errors reach the caller.
                let _ = cell.set(Some(Table::new(
                    statics.clone(),
                    max_pressure_pa,
                    sensitivity,
                )?));
            }
            tables.push((f64::from(k) * SCALE_RATIO.ln(), cell));
        }
        Ok(Self {
            tables,
            source: (statics, mu, max_pressure_pa, sensitivity),
        })
    }

    fn table(&self, i: usize) -> Option<&Table> {
        let (u, cell) = &self.tables[i];
        cell.get_or_init(|| {
            let (statics, mu, max_pressure_pa, sensitivity) = &self.source;
            let p = statics.with(FitParameter::ShearModulusPa, mu * u.exp());
            Table::new(p, *max_pressure_pa, *sensitivity).ok()
        })
        .as_ref()
    }

    /// The outputs at one effective load; `None` past the path's end (a limit point).
    pub fn outputs(&self, load: &EffectiveLoad) -> Option<[f64; OUTPUTS]> {
        if self.tables.len() == 1 {
            return self.table(0)?.read(load.pressure_pa);
        }
        self.evaluate(load.pressure_pa, load.modulus_scale, false)
            .map(|p| p.outputs)
    }

    /// Outputs and derivatives at effective pressure `pressure_pa` and modulus scale
    /// `modulus_scale` (ignored with [`Scales::Declared`]); `None` past the path's end.
    pub fn point(&self, pressure_pa: f64, modulus_scale: f64) -> Option<Point> {
        self.evaluate(pressure_pa, modulus_scale, true)
    }

    /// [`StaticModel::point`]; without `derivatives` only `outputs` is filled (on the grid:
    /// a third of the interpolations).
    fn evaluate(&self, pressure_pa: f64, modulus_scale: f64, derivatives: bool) -> Option<Point> {
        let p = pressure_pa;
        if self.tables.len() == 1 {
            let t = self.table(0)?;
            let (outputs, d_pressure) = t.read_with_slope(p)?;
            return Some(Point {
                outputs,
                d_pressure,
                d_modulus_scale: [0.0; OUTPUTS],
                d_static: t.sensitivity_at(p),
            });
        }
        if !(modulus_scale.is_finite() && modulus_scale > 0.0) {
            return None;
        }
        let n = self.tables.len();
        let (u0, du) = (self.tables[0].0, SCALE_RATIO.ln());
        let u = modulus_scale.ln();
        let j = (((u - u0) / du).floor().max(0.0) as usize).min(n - 2);
        let t = (u - self.tables[j].0) / du;
        let at = |i: usize| {
            let t = self.table(i)?;
            if derivatives {
                t.read_with_slope(p)
            } else {
                t.read(p).map(|y| (y, [0.0; OUTPUTS]))
            }
        };
        let (ya, yb) = (at(j)?, at(j + 1)?);
        let before = j.checked_sub(1).and_then(at);
        let after = (j + 2 < n).then(|| at(j + 2)).flatten();
        let (h00, h10, h01, h11) = hermite(t);
        let (d00, d10, d01, d11) = hermite_dt(t);
        let mut pt = Point {
            outputs: [0.0; OUTPUTS],
            d_pressure: [0.0; OUTPUTS],
            d_modulus_scale: [0.0; OUTPUTS],
            d_static: [0.0; OUTPUTS],
        };
        // Slopes in ln(scale) per interval of it: central where both neighbours exist.
        let node_slopes = |f: fn(&ValueAndSlope) -> &[f64; OUTPUTS], k: usize| {
            let (a, b) = (f(&ya)[k], f(&yb)[k]);
            let ma = before.as_ref().map_or(b - a, |z| 0.5 * (b - f(z)[k]));
            let mb = after.as_ref().map_or(b - a, |z| 0.5 * (f(z)[k] - a));
            (a, ma, b, mb)
        };
        for k in 0..OUTPUTS {
            let (a, ma, b, mb) = node_slopes(|v| &v.0, k);
            pt.outputs[k] = h00 * a + h10 * ma + h01 * b + h11 * mb;
            let dy_du = (d00 * a + d10 * ma + d01 * b + d11 * mb) / du;
            pt.d_modulus_scale[k] = dy_du / modulus_scale;
            let (a, ma, b, mb) = node_slopes(|v| &v.1, k);
            pt.d_pressure[k] = h00 * a + h10 * ma + h01 * b + h11 * mb;
        }
        Some(pt)
    }

    /// Slope of each output with respect to pressure at `pressure_pa` (per Pa) at the
    /// tabulated modulus (for propagating pressure noise); zero past the path's end.
    pub fn slopes(&self, pressure_pa: f64) -> [f64; OUTPUTS] {
        self.point(pressure_pa.max(0.0), 1.0)
            .map_or([0.0; OUTPUTS], |p| p.d_pressure)
    }
}

/// Predicts every sample's outputs with `effects` on top of `model`: the static effects
/// (fiber-angle offset, Gent law, modulus scale) must already be in `model`, except that
/// `extra_modulus_scale` multiplies the pre-step's modulus scale (a fitter varies the
/// modulus scale this way without rebuilding tables). `None` where the model has no
/// equilibrium.
pub fn predict(
    model: &StaticModel,
    effects: &Effects,
    extra_modulus_scale: f64,
    history: &[LoadSample],
    scratch: &mut Vec<EffectiveLoad>,
    out: &mut Vec<Option<[f64; OUTPUTS]>>,
) {
    effects.effective_loads(history, scratch);
    out.clear();
    out.extend(scratch.iter().map(|l| {
        model.outputs(&EffectiveLoad {
            pressure_pa: l.pressure_pa,
            modulus_scale: l.modulus_scale * extra_modulus_scale,
        })
    }));
}

#[cfg(test)]
mod tests {
    use super::*;
    use softworm_model::{Actuator, Geometry};

    fn paper() -> ActuatorParams {
        ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0])
    }

    /// The grid's interpolation in the modulus against exact equilibria of a scaled tube.
    #[test]
    fn the_modulus_grid_matches_exact_equilibria_between_its_tables() {
        let grid = StaticModel::new(&paper(), 60e3, Scales::Grid).unwrap();
        let mu = paper().get(FitParameter::ShearModulusPa);
        for s in [0.72, 0.9, 1.0, 1.13, 1.7] {
            let act = Actuator::new(
                paper().with(FitParameter::ShearModulusPa, mu * s),
                Numerics::default(),
            )
            .unwrap();
            for p in [5e3, 20e3, 35e3] {
                let exact = act.solve(p).unwrap();
                let got = grid.point(p, s).unwrap().outputs;
                assert!(
                    (got[0] - exact.axial_stretch).abs() < 1e-5
                        && (got[1] - exact.radial_stretch).abs() < 1e-5
                        && (got[2] - exact.twist_rad_per_m).abs() < 1e-3,
                    "scale {s} at {p} Pa: {got:?} vs {} {} {}",
                    exact.axial_stretch,
                    exact.radial_stretch,
                    exact.twist_rad_per_m
                );
            }
        }
    }

    /// Each derivative of a point against a central difference of its outputs.
    #[test]
    fn point_derivatives_match_central_differences() {
        let grid = StaticModel::new(&paper(), 60e3, Scales::Grid).unwrap();
        let fiber =
            StaticModel::with_sensitivity(&paper(), 60e3, FitParameter::FiberAngleOffsetRad)
                .unwrap();
        let rel = |a: f64, b: f64, scale: f64| (a - b).abs() / scale;
        for &(p, s) in &[(7e3, 0.93), (23.3e3, 1.07), (41e3, 0.81), (12e3, 1.6)] {
            let pt = grid.point(p, s).unwrap();
            let (hp, hs) = (1.0, 1e-5);
            let (up, dn) = (
                grid.point(p + hp, s).unwrap(),
                grid.point(p - hp, s).unwrap(),
            );
            let (us, ds) = (
                grid.point(p, s + hs).unwrap(),
                grid.point(p, s - hs).unwrap(),
            );
            for k in 0..OUTPUTS {
                let fd = (up.outputs[k] - dn.outputs[k]) / (2.0 * hp);
                let size = pt.d_pressure[k].abs().max(1e-9);
                assert!(
                    rel(fd, pt.d_pressure[k], size) < 1e-4,
                    "dp {k}: {fd} vs {}",
                    pt.d_pressure[k]
                );
                let fd = (us.outputs[k] - ds.outputs[k]) / (2.0 * hs);
                let size = pt.d_modulus_scale[k].abs().max(1e-6);
                assert!(
                    rel(fd, pt.d_modulus_scale[k], size) < 1e-4,
                    "ds {k}: {fd} vs {}",
                    pt.d_modulus_scale[k]
                );
            }
        }
        // The tabulated fiber-angle sensitivity against rebuilt tables at +-h.
        let h = 1e-5;
        let plus = StaticModel::new(
            &paper().with(FitParameter::FiberAngleOffsetRad, h),
            60e3,
            Scales::Declared,
        )
        .unwrap();
        let minus = StaticModel::new(
            &paper().with(FitParameter::FiberAngleOffsetRad, -h),
            60e3,
            Scales::Declared,
        )
        .unwrap();
        for p in [3e3, 17.7e3, 33e3, 52e3] {
            let an = fiber.point(p, 1.0).unwrap().d_static;
            let (a, b) = (
                plus.point(p, 1.0).unwrap().outputs,
                minus.point(p, 1.0).unwrap().outputs,
            );
            for k in 0..OUTPUTS {
                let fd = (a[k] - b[k]) / (2.0 * h);
                assert!(
                    rel(fd, an[k], an[k].abs().max(1e-3)) < 1e-4,
                    "angle {k} at {p}: {fd} vs {}",
                    an[k]
                );
            }
        }
    }
}
