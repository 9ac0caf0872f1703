//! Predicting the rig's outputs: the effects' pre-step on the load history, then the static
//! model read off tabulated loading paths (cubic Hermite on exact equilibria, error below
//! 1e-5 in the stretches: far below any camera's noise).

use crate::CalibrateError;
use softworm_model::{
    ActuatorParams, Characteristic, EffectiveLoad, Effects, FitParameter, LoadSample, Numerics,
};

/// Number of measured outputs: axial stretch, radial stretch, twist rate.
pub const OUTPUTS: usize = 3;

/// The modulus scales tabulated when an effect changes the modulus over the run.
const DRIFT_SCALES: [f64; 3] = [0.8, 1.0, 1.25];

/// The static model of one set of parameters, tabulated, at one or several modulus scales.
pub struct StaticModel {
    tables: Vec<(f64, Characteristic)>,
}

impl StaticModel {
    /// Tabulates `params` (static effects folded in) up to `max_pressure_pa`; with
    /// `drift` also at softer and stiffer moduli, for modulus drift.
    pub fn new(
        params: &ActuatorParams,
        max_pressure_pa: f64,
        drift: bool,
    ) -> Result<Self, CalibrateError> {
        let scales: &[f64] = if drift { &DRIFT_SCALES } else { &[1.0] };
        let mu = params.get(FitParameter::ShearModulusPa);
        let mut tables = Vec::with_capacity(scales.len());
        for &s in scales {
            let mut p = params.with(FitParameter::ShearModulusPa, mu * s);
            // Time-dependent effects are applied by the pre-step, not the table.
            p.effects = Effects {
                fiber_angle_offset_rad: p.effects.fiber_angle_offset_rad,
                gent_locking_jm: p.effects.gent_locking_jm,
                fiber_slack_strain: p.effects.fiber_slack_strain,
                ..Effects::default()
            };
            let act = softworm_model::Actuator::new(p, Numerics::default())
                .map_err(|e| CalibrateError::Model(e.to_string()))?;
            let c = Characteristic::new(act, max_pressure_pa)
                .map_err(|e| CalibrateError::Model(e.to_string()))?;
            tables.push((s, c));
        }
        Ok(Self { tables })
    }

    /// The outputs at one effective load; `None` past the path's end (a limit point).
    pub fn outputs(&self, load: &EffectiveLoad) -> Option<[f64; OUTPUTS]> {
        let read = |c: &Characteristic| {
            let top = c.table().last().map_or(0.0, |r| r.pressure_pa);
            if load.pressure_pa > top * 1.0001 {
                return None;
            }
            c.interpolate(load.pressure_pa)
                .map(|r| [r.axial_stretch, r.radial_stretch, r.twist_rad_per_m])
        };
        if self.tables.len() == 1 {
            return read(&self.tables[0].1);
        }
        // Quadratic (Lagrange) interpolation in the modulus scale through the three tables.
        let s = load.modulus_scale;
        let mut out = [0.0; OUTPUTS];
        for (i, (si, ci)) in self.tables.iter().enumerate() {
            let mut w = 1.0;
            for (j, (sj, _)) in self.tables.iter().enumerate() {
                if i != j {
                    w *= (s - sj) / (si - sj);
                }
            }
            let y = read(ci)?;
            for k in 0..OUTPUTS {
                out[k] += w * y[k];
            }
        }
        Some(out)
    }

    /// Slope of each output with respect to pressure at `pressure_pa` (per Pa), by a
    /// central difference on the table (for propagating pressure noise).
    pub fn slopes(&self, pressure_pa: f64) -> [f64; OUTPUTS] {
        let h = 300.0;
        let at = |p: f64| {
            self.outputs(&EffectiveLoad {
                pressure_pa: p.max(0.0),
                modulus_scale: 1.0,
            })
        };
        match (at(pressure_pa + h), at((pressure_pa - h).max(0.0))) {
            (Some(a), Some(b)) => {
                let dp = pressure_pa + h - (pressure_pa - h).max(0.0);
                [(a[0] - b[0]) / dp, (a[1] - b[1]) / dp, (a[2] - b[2]) / dp]
            }
            _ => [0.0; OUTPUTS],
        }
    }
}

/// Predicts every sample's outputs with `effects` on top of `model` (the static effects
/// must already be in `model`). `None` where the model has no equilibrium.
pub fn predict(
    model: &StaticModel,
    effects: &Effects,
    history: &[LoadSample],
    scratch: &mut Vec<EffectiveLoad>,
    out: &mut Vec<Option<[f64; OUTPUTS]>>,
) {
    effects.effective_loads(history, scratch);
    out.clear();
    out.extend(scratch.iter().map(|l| model.outputs(l)));
}
