//! A generator of labelled rig-data sets: the paper's stepped protocol (steps up to a
//! maximum and back, several cycles, a hold at each step), a hidden effect of
//! [`Effects`] at a given magnitude, and noise on the pressure reading and on the tracked
//! geometry. The geometry is read off exact equilibria (for a modulus scale or drift, one
//! table per 0.5 % of modulus, not the fitter's interpolated grid). `modulus_drift` sets
//! draw a softer or stiffer batch, a drift, or both.

use crate::CalibrateError;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use softworm_formats::{Effect, RigSample};
use softworm_model::{
    Actuator, ActuatorParams, Characteristic, Effects, FitParameter, LoadSample, Numerics,
};
use std::collections::HashMap;

/// The stepped characterisation protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Protocol {
    /// Highest commanded pressure (Pa).
    pub max_pressure_pa: f64,
    /// Steps from zero to the maximum (the way back takes as many).
    pub steps: usize,
    /// Loading cycles.
    pub cycles: usize,
    /// Hold at each step (s).
    pub hold_s: f64,
    /// Sampling rate (Hz).
    pub sample_hz: f64,
    /// Time constant of the regulator reaching a new command at the manifold (s).
    pub regulator_s: f64,
}

impl Protocol {
    /// Five steps up and back, four cycles, 3 s holds, 20 Hz.
    pub fn stepped(max_pressure_pa: f64) -> Self {
        Self {
            max_pressure_pa,
            steps: 5,
            cycles: 4,
            hold_s: 3.0,
            sample_hz: 20.0,
            regulator_s: 0.03,
        }
    }

    /// How many samples [`Protocol::commands`] gives, counted without making them (in
    /// floating point, so absurd numbers give a large count, not an overflow): check it
    /// against a limit before running a protocol sized by a user's numbers.
    pub fn sample_count(&self) -> f64 {
        let levels = 1.0 + 2.0 * self.cycles as f64 * self.steps as f64;
        let per_hold = (self.hold_s * self.sample_hz).round().max(1.0);
        levels * per_hold
    }

    /// The commanded pressure at every sample time: `(time_s, command_pa)`.
    pub fn commands(&self) -> Vec<(f64, f64)> {
        let mut levels = vec![0.0];
        for _ in 0..self.cycles {
            for i in 1..=self.steps {
                levels.push(self.max_pressure_pa * i as f64 / self.steps as f64);
            }
            for i in (0..self.steps).rev() {
                levels.push(self.max_pressure_pa * i as f64 / self.steps as f64);
            }
        }
        let per_hold = (self.hold_s * self.sample_hz).round().max(1.0) as usize;
        let dt = 1.0 / self.sample_hz;
        let mut out = Vec::with_capacity(levels.len() * per_hold);
        for (h, &p) in levels.iter().enumerate() {
            for j in 0..per_hold {
                out.push(((h * per_hold + j) as f64 * dt, p));
            }
        }
        out
    }
}

/// Noise of the synthetic rig.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthNoise {
    /// Gaussian noise of the pressure reading (Pa).
    pub pressure_pa: f64,
    /// Quantum of the pressure reading (Pa).
    pub pressure_quantum_pa: f64,
    /// Gaussian tracking noise of each stretch.
    pub stretch: f64,
    /// Gaussian tracking noise of the twist rate (rad/m).
    pub twist_rad_per_m: f64,
}

impl Default for SynthNoise {
    fn default() -> Self {
        Self {
            pressure_pa: 300.0,
            pressure_quantum_pa: 100.0,
            stretch: 5e-4,
            twist_rad_per_m: 0.03,
        }
    }
}

/// Generates the samples of one run of `protocol` on `actuator` with the hidden `truth`.
pub fn generate(
    actuator: &ActuatorParams,
    truth: &Effects,
    protocol: &Protocol,
    noise: &SynthNoise,
    seed: u64,
) -> Result<Vec<RigSample>, CalibrateError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = |s: f64| -> f64 {
        let z: f64 = StandardNormal.sample(&mut rng);
        z * s
    };
    let cmds = protocol.commands();
    // The regulator brings the manifold to the command (first order).
    let dt = 1.0 / protocol.sample_hz;
    let mut manifold = 0.0;
    let mut history = Vec::with_capacity(cmds.len());
    let mut readings = Vec::with_capacity(cmds.len());
    for &(t, c) in &cmds {
        manifold = c + (manifold - c) * (-dt / protocol.regulator_s).exp();
        // The noise-free reading goes into the truth's chain (which inverts the sensor
        // exactly); the recorded reading adds noise and the quantum.
        let clean = truth.sensor_gain * manifold + truth.sensor_offset_pa;
        let q = noise.pressure_quantum_pa.max(1e-9);
        readings.push(((clean + gauss(noise.pressure_pa)) / q).round() * q);
        history.push(LoadSample {
            time_s: t,
            measured_pa: clean,
            commanded_pa: c,
        });
    }
    let mut loads = Vec::new();
    truth.effective_loads(&history, &mut loads);
    let top = loads.iter().map(|l| l.pressure_pa).fold(0.0, f64::max) * 1.05 + 1e3;
    let mut statics = actuator.clone();
    statics.effects = Effects {
        fiber_angle_offset_rad: truth.fiber_angle_offset_rad,
        gent_locking_jm: truth.gent_locking_jm,
        fiber_slack_strain: truth.fiber_slack_strain,
        modulus_scale: truth.modulus_scale,
        ..Effects::default()
    };
    let mu = statics.get(FitParameter::ShearModulusPa);
    let mut tables: HashMap<i64, Characteristic> = HashMap::new();
    let mut out = Vec::with_capacity(cmds.len());
    for (i, l) in loads.iter().enumerate() {
        let key = (l.modulus_scale / 0.005).round() as i64;
        if let std::collections::hash_map::Entry::Vacant(v) = tables.entry(key) {
            let p = statics.with(FitParameter::ShearModulusPa, mu * key as f64 * 0.005);
            let act = Actuator::new(p, Numerics::default())
                .map_err(|e| CalibrateError::Model(e.to_string()))?;
            v.insert(
                Characteristic::new(act, top).map_err(|e| CalibrateError::Model(e.to_string()))?,
            );
        }
        let r = tables[&key]
            .interpolate(l.pressure_pa)
            .ok_or_else(|| CalibrateError::Model("no equilibrium in the generator".into()))?;
        out.push(RigSample {
            time_s: cmds[i].0,
            pressure_cmd_pa: cmds[i].1,
            pressure_pa: Some(readings[i]),
            axial_stretch: Some(r.axial_stretch + gauss(noise.stretch)),
            radial_stretch: Some(r.radial_stretch + gauss(noise.stretch)),
            twist_rad_per_m: Some(r.twist_rad_per_m + gauss(noise.twist_rad_per_m)),
        });
    }
    Ok(out)
}

/// The effects a labelled set may hide (every candidate, and `none`).
pub const LABELS: [Effect; 9] = [
    Effect::None,
    Effect::SensorOffset,
    Effect::PneumaticLag,
    Effect::Leak,
    Effect::Hysteresis,
    Effect::ModulusDrift,
    Effect::FiberAngleOffset,
    Effect::Gent,
    Effect::FiberSlack,
];

/// A random magnitude of `effect` for a run of `run_s` seconds, in ranges a rig of the
/// default noise shows clearly.
pub fn random_truth(effect: Effect, run_s: f64, rng: &mut impl Rng) -> Effects {
    let d = Effects::default();
    let s = if rng.random::<bool>() { 1.0 } else { -1.0 };
    let u: f64 = rng.random();
    let v: f64 = rng.random();
    match effect {
        Effect::SensorOffset => Effects {
            sensor_offset_pa: s * (2e3 + 4e3 * u),
            sensor_gain: 1.0 + 0.04 * (v - 0.5),
            ..d
        },
        Effect::PneumaticLag => Effects {
            lag_time_s: 0.3 + 1.0 * u,
            ..d
        },
        Effect::Leak => Effects {
            leak_rate_per_s: 0.02 + 0.04 * u,
            ..d
        },
        Effect::Hysteresis => Effects {
            relaxation_fraction: 0.1 + 0.15 * u,
            relaxation_time_s: 0.5 + 2.5 * v,
            ..d
        },
        // A batch softer or stiffer than declared, a drift over the run, or both.
        Effect::ModulusDrift => {
            let w: f64 = rng.random();
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let scale = 1.0 + sign * (0.08 + 0.14 * v);
            let drift = s * (0.08 + 0.07 * u) / run_s;
            match (w * 3.0) as u32 {
                0 => Effects {
                    modulus_scale: scale,
                    ..d
                },
                1 => Effects {
                    modulus_drift_per_s: drift,
                    ..d
                },
                _ => Effects {
                    modulus_scale: scale,
                    modulus_drift_per_s: drift,
                    ..d
                },
            }
        }
        Effect::FiberAngleOffset => Effects {
            fiber_angle_offset_rad: (s * (2.0 + 4.0 * u)).to_radians(),
            ..d
        },
        Effect::Gent => Effects {
            gent_locking_jm: Some(1.5 + 3.5 * u),
            ..d
        },
        // 0.5 to 2 %: the fibers engage a slack later, so every stretch they hold shifts by
        // about the slack; at 0.5 % that is 0.003 to 0.01 in the stretches (6 to 20 times
        // the 5e-4 tracking noise per sample) on the paper's tubes and the worm's segments.
        Effect::FiberSlack => Effects {
            fiber_slack_strain: 0.005 + 0.015 * u,
            ..d
        },
        _ => d,
    }
}
