//! Effects the nominal model lacks, as physics with their parameters in [`Effects`]
//! (a field of [`crate::ActuatorParams`]).
//!
//! Static effects change the segment itself and are folded into the parameters the solver
//! sees ([`Effects::fold_static`], done by [`crate::Actuator::new`]): a fiber-angle error
//! added to every family, a Gent elastomer (strain stiffening) in place of the declared law,
//! fiber slack (the fibers carry load only past a slack strain, added to every family's
//! [`crate::FiberFamily::slack_strain`]; both solvers' fiber energy then has a smooth onset,
//! [`crate::solver::slack_ramp`]), and a modulus scale (a batch of elastomer softer or
//! stiffer than declared: the value at `t = 0` of the modulus that
//! [`Effects::modulus_drift_per_s`] then changes over the run).
//!
//! Time-dependent effects need the load history. They are a pure pre-step, streamed one
//! sample at a time by [`EffectState`] and run over a whole history by
//! [`Effects::effective_loads`], that maps the measured pressure history to what the
//! actuator's wall feels at each sample (an effective pressure and a modulus scale), after
//! which the static model is solved at each sample. Time comes in with the samples; nothing
//! here reads a clock. The chain, in order:
//!
//! 1. sensor: the gauge reads `gain * p_manifold + offset`, so `p_manifold = (p_read -
//!    offset) / gain`;
//! 2. pneumatic lag: the actuator's pressure follows the manifold's through the supply line
//!    as a first-order lag, `dp_a/dt = (p_m - p_a) / tau`;
//! 3. leak: while the regulator holds (its command unchanged), a deficit grows,
//!    `dd/dt = k (p_a - d)`; a new command refills the actuator and resets it;
//! 4. hysteresis: one Prony term `G(t) = G0 [1 - g (1 - exp(-t/tau_r))]` of the shear
//!    modulus. In the response's linear range a relaxing modulus under a load history is the
//!    instantaneous response to an effective load `p + g/(1-g) q`, with `q` the load
//!    retarded by `dq/dt = (p - q) / tau_c` and the creep time `tau_c = tau_r / (1 - g)`:
//!    loading and unloading differ and the response creeps during a hold;
//! 5. modulus drift: the shear modulus scales by `1 + r t` over the run (e.g. temperature),
//!    on top of the static [`Effects::modulus_scale`] (so the modulus is `mu s (1 + r t)`;
//!    the pre-step's [`EffectiveLoad::modulus_scale`] is only the `1 + r t` part, the
//!    static factor being already in the solved parameters).

use crate::material::{Elastomer, Gent, StrainEnergy};
use crate::params::{ActuatorParams, FitParameter, ParamError};

/// Parameters of every effect; [`Effects::default`] is the nominal model (none of them).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Effects {
    /// Sensor offset: what the gauge reads at zero pressure (Pa).
    pub sensor_offset_pa: f64,
    /// Sensor gain: reading per true manifold pressure (1 = exact).
    pub sensor_gain: f64,
    /// Added to every fiber family's angle (rad): a winding error.
    pub fiber_angle_offset_rad: f64,
    /// Gent locking parameter `Jm`: when set, the elastomer is Gent with the declared
    /// initial shear modulus (strain stiffening) instead of the declared law.
    pub gent_locking_jm: Option<f64>,
    /// Relative change of the shear modulus per second of the run (1/s).
    pub modulus_drift_per_s: f64,
    /// Factor on the declared shear modulus (1 = as declared; 0.8 = a 20 % softer batch).
    /// Static: folded into the elastomer by [`Effects::fold_static`].
    pub modulus_scale: f64,
    /// Prony relaxation fraction `g` of the shear modulus (0 = elastic, below 0.9).
    pub relaxation_fraction: f64,
    /// Prony relaxation time `tau_r` (s).
    pub relaxation_time_s: f64,
    /// First-order lag time of the actuator's pressure behind the manifold (s); 0 = none.
    pub lag_time_s: f64,
    /// Rate at which the actuator's pressure falls while the regulator holds (1/s).
    pub leak_rate_per_s: f64,
    /// Fiber slack strain: the fibers carry load only once stretched past `1 + slack`
    /// (0 = taut, nominal; below 0.1). Added to every family.
    pub fiber_slack_strain: f64,
}

impl Default for Effects {
    fn default() -> Self {
        Self {
            sensor_offset_pa: 0.0,
            sensor_gain: 1.0,
            fiber_angle_offset_rad: 0.0,
            gent_locking_jm: None,
            modulus_drift_per_s: 0.0,
            modulus_scale: 1.0,
            relaxation_fraction: 0.0,
            relaxation_time_s: 1.0,
            lag_time_s: 0.0,
            leak_rate_per_s: 0.0,
            fiber_slack_strain: 0.0,
        }
    }
}

/// One sample of the load history as a rig records it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadSample {
    /// Time since the start of the run (s), increasing.
    pub time_s: f64,
    /// Pressure as read at the manifold (Pa, gauge).
    pub measured_pa: f64,
    /// Pressure the regulator was commanded to (Pa, gauge).
    pub commanded_pa: f64,
}

/// What the actuator's wall feels at one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EffectiveLoad {
    /// Effective pressure in the cavity (Pa, clamped at 0: the model is for inflation).
    pub pressure_pa: f64,
    /// Factor on the shear modulus at this sample (drift).
    pub modulus_scale: f64,
}

/// Commands closer than this count as one hold (Pa).
const HOLD_TOLERANCE_PA: f64 = 1.0;

/// Number of parameters of the time-dependent pre-step ([`PreStepParameter`]).
pub const PRESTEP_PARAMETERS: usize = 7;

/// A parameter of the pre-step ([`Effects::effective_loads`]), the index of its derivative
/// in a [`LoadSensitivity`]: each is the [`Effects`] field of the same name, in its SI unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PreStepParameter {
    /// [`Effects::sensor_offset_pa`].
    SensorOffsetPa,
    /// [`Effects::sensor_gain`].
    SensorGain,
    /// [`Effects::lag_time_s`].
    LagTimeS,
    /// [`Effects::leak_rate_per_s`].
    LeakRatePerS,
    /// [`Effects::relaxation_fraction`].
    RelaxationFraction,
    /// [`Effects::relaxation_time_s`].
    RelaxationTimeS,
    /// [`Effects::modulus_drift_per_s`].
    ModulusDriftPerS,
}

impl PreStepParameter {
    /// Every parameter, in index order.
    pub const ALL: [Self; PRESTEP_PARAMETERS] = [
        Self::SensorOffsetPa,
        Self::SensorGain,
        Self::LagTimeS,
        Self::LeakRatePerS,
        Self::RelaxationFraction,
        Self::RelaxationTimeS,
        Self::ModulusDriftPerS,
    ];

    /// Index of this parameter's derivative in [`LoadSensitivity`]'s arrays.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// An effective load and its exact derivatives with respect to every pre-step parameter
/// ([`Effects::effective_loads_with_sensitivities`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadSensitivity {
    /// The load, [`Effects::effective_loads`]'s to rounding (1e-12 relative).
    pub load: EffectiveLoad,
    /// `d pressure_pa / d parameter`, indexed by [`PreStepParameter::index`] (Pa per unit).
    pub d_pressure_pa: [f64; PRESTEP_PARAMETERS],
    /// `d modulus_scale / d parameter`, indexed the same way.
    pub d_modulus_scale: [f64; PRESTEP_PARAMETERS],
}

/// First-order forward-mode dual number in the pre-step's parameters.
#[derive(Clone, Copy, Debug)]
struct Dual {
    v: f64,
    d: [f64; PRESTEP_PARAMETERS],
}

impl Dual {
    fn constant(v: f64) -> Self {
        Self {
            v,
            d: [0.0; PRESTEP_PARAMETERS],
        }
    }

    fn var(p: PreStepParameter, v: f64) -> Self {
        let mut x = Self::constant(v);
        x.d[p.index()] = 1.0;
        x
    }

    fn map(self, f: f64, df: f64) -> Self {
        let mut out = Self::constant(f);
        for (o, d) in out.d.iter_mut().zip(self.d) {
            *o = df * d;
        }
        out
    }

    fn exp(self) -> Self {
        let e = self.v.exp();
        self.map(e, e)
    }

    fn recip(self) -> Self {
        let r = 1.0 / self.v;
        self.map(r, -r * r)
    }

    /// `max(self, 0)`, the derivative taken on the side the value is on.
    fn pos(self) -> Self {
        if self.v > 0.0 {
            self
        } else {
            Self::constant(self.v.max(0.0))
        }
    }
}

impl std::ops::Add for Dual {
    type Output = Self;
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for (a, b) in self.d.iter_mut().zip(o.d) {
            *a += b;
        }
        self
    }
}

impl std::ops::Sub for Dual {
    type Output = Self;
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for (a, b) in self.d.iter_mut().zip(o.d) {
            *a -= b;
        }
        self
    }
}

impl std::ops::Mul for Dual {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        let mut out = Self::constant(self.v * o.v);
        for ((x, a), b) in out.d.iter_mut().zip(self.d).zip(o.d) {
            *x = a * o.v + self.v * b;
        }
        out
    }
}

impl std::ops::Div for Dual {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        // Quotient rule, written out (clippy refuses a `*` inside `Div`).
        let q = self.v / o.v;
        let mut out = Self::constant(q);
        for ((x, a), b) in out.d.iter_mut().zip(self.d).zip(o.d) {
            *x = (a - q * b) / o.v;
        }
        out
    }
}

impl std::ops::Mul<f64> for Dual {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        self.map(self.v * k, k)
    }
}

impl Effects {
    /// Whether every effect is off.
    pub fn is_nominal(&self) -> bool {
        *self == Self::default()
    }

    /// Whether any time-dependent effect is on (then [`Effects::effective_loads`] matters).
    pub fn is_time_dependent(&self) -> bool {
        self.sensor_offset_pa != 0.0
            || self.sensor_gain != 1.0
            || self.modulus_drift_per_s != 0.0
            || self.relaxation_fraction != 0.0
            || self.lag_time_s != 0.0
            || self.leak_rate_per_s != 0.0
    }

    /// Checks every parameter; the error names the offending field.
    pub fn validate(&self) -> Result<(), ParamError> {
        let finite = |field: &'static str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(ParamError::Invalid {
                    field,
                    reason: "must be a finite number",
                })
            }
        };
        finite("effects.sensor_offset_pa", self.sensor_offset_pa)?;
        finite(
            "effects.fiber_angle_offset_rad",
            self.fiber_angle_offset_rad,
        )?;
        finite("effects.modulus_drift_per_s", self.modulus_drift_per_s)?;
        if !(self.sensor_gain.is_finite() && self.sensor_gain > 0.1 && self.sensor_gain < 10.0) {
            return Err(ParamError::Invalid {
                field: "effects.sensor_gain",
                reason: "must lie between 0.1 and 10",
            });
        }
        if !(self.modulus_scale.is_finite() && (0.2..=5.0).contains(&self.modulus_scale)) {
            return Err(ParamError::Invalid {
                field: "effects.modulus_scale",
                reason: "must lie between 0.2 and 5 (a factor on the declared shear modulus)",
            });
        }
        if let Some(jm) = self.gent_locking_jm
            && !(jm.is_finite() && jm > 0.0)
        {
            return Err(ParamError::NotPositive {
                field: "effects.gent_locking_jm",
                value: jm,
            });
        }
        if !(self.relaxation_fraction.is_finite() && (0.0..0.9).contains(&self.relaxation_fraction))
        {
            return Err(ParamError::Invalid {
                field: "effects.relaxation_fraction",
                reason: "must lie in [0, 0.9)",
            });
        }
        if !(self.relaxation_time_s.is_finite() && self.relaxation_time_s > 0.0) {
            return Err(ParamError::NotPositive {
                field: "effects.relaxation_time_s",
                value: self.relaxation_time_s,
            });
        }
        if !(self.fiber_slack_strain.is_finite()
            && (0.0..crate::params::MAX_SLACK_STRAIN).contains(&self.fiber_slack_strain))
        {
            return Err(ParamError::Invalid {
                field: "effects.fiber_slack_strain",
                reason: "must lie in [0, 0.1) (a strain: 0.02 is 2 %)",
            });
        }
        for (field, v) in [
            ("effects.lag_time_s", self.lag_time_s),
            ("effects.leak_rate_per_s", self.leak_rate_per_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ParamError::Invalid {
                    field,
                    reason: "must be a finite number, zero or more",
                });
            }
        }
        Ok(())
    }

    /// The parameters the static solver sees: the fiber-angle offset and the fiber slack
    /// added to every family, the shear modulus times the modulus scale and the Gent law in
    /// place of the declared one, these four then cleared in the returned `effects` (so
    /// folding twice changes nothing); time-dependent effects are kept.
    pub fn fold_static(params: &ActuatorParams) -> ActuatorParams {
        let mut out = params.clone();
        if out.effects.modulus_scale != 1.0 {
            let mu = out.get(FitParameter::ShearModulusPa);
            out = out.with(FitParameter::ShearModulusPa, mu * out.effects.modulus_scale);
            out.effects.modulus_scale = 1.0;
        }
        let e = &mut out.effects;
        for f in &mut out.fibers {
            f.angle_rad += e.fiber_angle_offset_rad;
            f.slack_strain += e.fiber_slack_strain;
        }
        e.fiber_angle_offset_rad = 0.0;
        e.fiber_slack_strain = 0.0;
        if let Some(jm) = e.gent_locking_jm.take() {
            out.elastomer = Elastomer::Gent(Gent {
                shear_modulus_pa: out.elastomer.initial_shear_modulus_pa(),
                locking_jm: jm,
            });
        }
        out
    }

    /// Maps a measured load history to the effective load at each sample (same length and
    /// order as `history`, written into `out`, which is cleared first). Pure: the samples
    /// carry the time. Samples whose time does not increase are taken as simultaneous
    /// (zero step). This is [`EffectState::step`] over the history from
    /// [`EffectState::default`], so a streaming consumer (the simulated plant) and a batch
    /// one (the fitter) cannot differ.
    pub fn effective_loads(&self, history: &[LoadSample], out: &mut Vec<EffectiveLoad>) {
        out.clear();
        out.reserve(history.len());
        let mut state = EffectState::default();
        out.extend(history.iter().map(|s| state.step(self, s)));
    }
}

/// The load history's memory, stepped one sample at a time: the pre-step of
/// [`Effects::effective_loads`] in streaming form. Pure: every call gets its time.
///
/// The chain is split where a consumer that simulates the pneumatics itself can enter
/// it: [`EffectState::step`] runs the whole chain from the gauge reading;
/// [`LeakState::step`] and [`WallState::step`] are its last two stages (the leak's
/// deficit, then the wall's relaxation and drift), for a plant whose supply line already
/// produces the actuator's pressure.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EffectState {
    /// Time and command of the previous sample; `None` before the first.
    prev: Option<(f64, f64)>,
    /// Actuator pressure behind the lag (Pa).
    actuator_pa: f64,
    leak: LeakState,
    wall: WallState,
}

impl EffectState {
    /// One sample of the chain: the effective load the wall feels at `s`, given every
    /// sample before it (already stepped through this state).
    pub fn step(&mut self, e: &Effects, s: &LoadSample) -> EffectiveLoad {
        let p_manifold = (s.measured_pa - e.sensor_offset_pa) / e.sensor_gain;
        let (dt, new_command) = match self.prev {
            None => {
                // The run starts at rest with the actuator at the manifold's pressure.
                self.actuator_pa = p_manifold;
                (0.0, false)
            }
            Some((t, c)) => {
                let dt = (s.time_s - t).max(0.0);
                // Exact exponential step with the input held over the step.
                self.actuator_pa = if e.lag_time_s > 0.0 {
                    p_manifold + (self.actuator_pa - p_manifold) * (-dt / e.lag_time_s).exp()
                } else {
                    p_manifold
                };
                (dt, (s.commanded_pa - c).abs() > HOLD_TOLERANCE_PA)
            }
        };
        let first = self.prev.is_none();
        self.prev = Some((s.time_s, s.commanded_pa));
        let p_wall = self.leak.step(e, dt, new_command, self.actuator_pa);
        if first {
            self.wall.start(p_wall);
        }
        self.wall.step(e, dt, s.time_s, p_wall)
    }
}

/// The leak's deficit (stage 3 of the chain): while the regulator holds, the actuator
/// loses `dd/dt = k (p_a - d)`; a new command refills it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LeakState {
    deficit_pa: f64,
}

impl LeakState {
    /// Advances by `dt_s` with the actuator at `actuator_pa` (Pa, gauge); `new_command`
    /// says the regulator was given a new set-point at this instant (which refills the
    /// actuator). Returns the pressure the wall is left with (Pa, clamped at 0).
    pub fn step(&mut self, e: &Effects, dt_s: f64, new_command: bool, actuator_pa: f64) -> f64 {
        if new_command {
            self.deficit_pa = 0.0;
        } else if e.leak_rate_per_s > 0.0 {
            let target = actuator_pa.max(0.0);
            self.deficit_pa =
                target + (self.deficit_pa - target) * (-e.leak_rate_per_s * dt_s).exp();
        }
        (actuator_pa - self.deficit_pa).max(0.0)
    }

    /// The pressure the leak has taken from the actuator so far (Pa).
    pub fn deficit_pa(&self) -> f64 {
        self.deficit_pa
    }
}

/// The wall's memory (stages 4 and 5 of the chain): the Prony term's retarded load and
/// the modulus drift over the run's time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WallState {
    /// The load retarded by the creep time (Pa).
    retarded_pa: f64,
}

impl WallState {
    /// Starts the memory at rest at `p_wall_pa`, as if the wall had always carried it.
    pub fn start(&mut self, p_wall_pa: f64) {
        self.retarded_pa = p_wall_pa.max(0.0);
    }

    /// The load retarded by the creep time (Pa): the relaxed part of what the wall feels
    /// is `g / (1 - g)` times this.
    pub fn retarded_pa(&self) -> f64 {
        self.retarded_pa
    }

    /// Advances by `dt_s` to run time `time_s` with the wall loaded by `p_wall_pa` (Pa,
    /// at least 0) and returns what it feels.
    pub fn step(&mut self, e: &Effects, dt_s: f64, time_s: f64, p_wall_pa: f64) -> EffectiveLoad {
        let g = e.relaxation_fraction;
        let p_eff = if g > 0.0 {
            let creep_time_s = e.relaxation_time_s / (1.0 - g).max(0.1);
            self.retarded_pa =
                p_wall_pa + (self.retarded_pa - p_wall_pa) * (-dt_s / creep_time_s).exp();
            p_wall_pa + g / (1.0 - g) * self.retarded_pa
        } else {
            p_wall_pa
        };
        EffectiveLoad {
            pressure_pa: p_eff.max(0.0),
            modulus_scale: e.modulus_scale_at(time_s),
        }
    }
}

impl Effects {
    /// The drift's factor on the shear modulus at run time `time_s` (floored at 0.05).
    pub fn modulus_scale_at(&self, time_s: f64) -> f64 {
        (1.0 + self.modulus_drift_per_s * time_s).max(0.05)
    }

    /// [`Effects::effective_loads`] with the exact derivatives of every load with respect to
    /// every pre-step parameter ([`PreStepParameter`]), by forward-mode differentiation of
    /// the same recursion (the loads are those of [`Effects::effective_loads`] to rounding; the
    /// derivatives are those of its exponential steps, not of a finite difference). Where a
    /// clamp is active (`max(0, .)`, the creep-time floor, the modulus floor) the derivative
    /// is the clamped side's (zero). At `lag_time_s = 0` and `leak_rate_per_s = 0` the
    /// derivatives with respect to those two are zero (the effect is off): a fitter should
    /// parameterise them away from zero (the calibration fits their logarithms).
    pub fn effective_loads_with_sensitivities(
        &self,
        history: &[LoadSample],
        out: &mut Vec<LoadSensitivity>,
    ) {
        use PreStepParameter as P;
        out.clear();
        out.reserve(history.len());
        let offset = Dual::var(P::SensorOffsetPa, self.sensor_offset_pa);
        let gain = Dual::var(P::SensorGain, self.sensor_gain);
        let lag = Dual::var(P::LagTimeS, self.lag_time_s);
        let leak = Dual::var(P::LeakRatePerS, self.leak_rate_per_s);
        let g = Dual::var(P::RelaxationFraction, self.relaxation_fraction);
        let tau_r = Dual::var(P::RelaxationTimeS, self.relaxation_time_s);
        let drift = Dual::var(P::ModulusDriftPerS, self.modulus_drift_per_s);
        let one = Dual::constant(1.0);
        let one_minus_g = one - g;
        let creep_time_s = tau_r
            / if one_minus_g.v >= 0.1 {
                one_minus_g
            } else {
                Dual::constant(0.1)
            };
        let inv_lag = (self.lag_time_s > 0.0).then(|| lag.recip());
        let inv_creep = creep_time_s.recip();
        let weight = g / one_minus_g;
        let zero = Dual::constant(0.0);
        let (mut p_act, mut deficit, mut retarded) = (zero, zero, zero);
        let mut prev: Option<LoadSample> = None;
        for s in history {
            let p_manifold = (Dual::constant(s.measured_pa) - offset) / gain;
            let dt = prev.map_or(0.0, |q| (s.time_s - q.time_s).max(0.0));
            match prev {
                None => {
                    p_act = p_manifold;
                    retarded = p_manifold.pos();
                }
                Some(q) => {
                    p_act = match inv_lag {
                        Some(k) => p_manifold + (p_act - p_manifold) * (k * -dt).exp(),
                        None => p_manifold,
                    };
                    if (s.commanded_pa - q.commanded_pa).abs() > HOLD_TOLERANCE_PA {
                        deficit = zero;
                    } else if self.leak_rate_per_s > 0.0 {
                        let target = p_act.pos();
                        deficit = target + (deficit - target) * (leak * -dt).exp();
                    }
                }
            }
            let p_wall = (p_act - deficit).pos();
            // Tracked also at g = 0 (where its weight is zero), so the derivative with
            // respect to g is the right one there too.
            if prev.is_some() {
                retarded = p_wall + (retarded - p_wall) * (inv_creep * -dt).exp();
            }
            // At g = 0 the weight is exactly zero, so the value is p_wall's bit for bit.
            let p_eff = (p_wall + weight * retarded).pos();
            let scale = one + drift * s.time_s;
            let scale = if scale.v > 0.05 {
                scale
            } else {
                Dual::constant(0.05)
            };
            out.push(LoadSensitivity {
                load: EffectiveLoad {
                    pressure_pa: p_eff.v,
                    modulus_scale: scale.v,
                },
                d_pressure_pa: p_eff.d,
                d_modulus_scale: scale.d,
            });
            prev = Some(*s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Actuator, Geometry, Numerics};

    fn steps() -> Vec<LoadSample> {
        // 0 for 1 s, 50 kPa for 4 s, 0 for 4 s, at 100 Hz.
        (0..900)
            .map(|i| {
                let t = i as f64 * 0.01;
                let p = if (1.0..5.0).contains(&t) { 50e3 } else { 0.0 };
                LoadSample {
                    time_s: t,
                    measured_pa: p,
                    commanded_pa: p,
                }
            })
            .collect()
    }

    fn loads(e: Effects) -> Vec<EffectiveLoad> {
        let mut out = Vec::new();
        e.effective_loads(&steps(), &mut out);
        out
    }

    /// The batch pre-step as it was written before the streaming form existed: an
    /// independent reference for the equality test below.
    fn reference_loads(e: &Effects, history: &[LoadSample]) -> Vec<EffectiveLoad> {
        let g = e.relaxation_fraction;
        let creep_time_s = e.relaxation_time_s / (1.0 - g).max(0.1);
        let (mut p_act, mut deficit, mut retarded) = (0.0, 0.0, 0.0);
        let mut prev: Option<LoadSample> = None;
        let mut out = Vec::new();
        for s in history {
            let p_manifold = (s.measured_pa - e.sensor_offset_pa) / e.sensor_gain;
            let dt = prev.map_or(0.0, |q| (s.time_s - q.time_s).max(0.0));
            match prev {
                None => {
                    p_act = p_manifold;
                    retarded = p_manifold.max(0.0);
                }
                Some(q) => {
                    p_act = if e.lag_time_s > 0.0 {
                        p_manifold + (p_act - p_manifold) * (-dt / e.lag_time_s).exp()
                    } else {
                        p_manifold
                    };
                    if (s.commanded_pa - q.commanded_pa).abs() > HOLD_TOLERANCE_PA {
                        deficit = 0.0;
                    } else if e.leak_rate_per_s > 0.0 {
                        let target = p_act.max(0.0);
                        deficit = target + (deficit - target) * (-e.leak_rate_per_s * dt).exp();
                    }
                }
            }
            let p_wall = (p_act - deficit).max(0.0);
            if prev.is_some() && g > 0.0 {
                retarded = p_wall + (retarded - p_wall) * (-dt / creep_time_s).exp();
            }
            let p_eff = if g > 0.0 {
                p_wall + g / (1.0 - g) * retarded
            } else {
                p_wall
            };
            out.push(EffectiveLoad {
                pressure_pa: p_eff.max(0.0),
                modulus_scale: (1.0 + e.modulus_drift_per_s * s.time_s).max(0.05),
            });
            prev = Some(*s);
        }
        out
    }

    #[test]
    fn streaming_and_batch_pre_steps_agree_bit_for_bit() {
        // Uneven steps, a repeated time stamp, a reading offset below zero, every effect on.
        let mut history = steps();
        history[300].time_s = history[299].time_s;
        for (i, s) in history.iter_mut().enumerate() {
            s.measured_pa += 150.0 * ((i * 7919) % 13) as f64 - 900.0;
        }
        let all = Effects {
            sensor_offset_pa: 1.5e3,
            sensor_gain: 1.03,
            modulus_drift_per_s: -0.004,
            relaxation_fraction: 0.2,
            relaxation_time_s: 0.7,
            lag_time_s: 0.3,
            leak_rate_per_s: 0.05,
            ..Effects::default()
        };
        let cases = [
            Effects::default(),
            all,
            Effects {
                lag_time_s: 0.0,
                ..all
            },
            Effects {
                relaxation_fraction: 0.0,
                leak_rate_per_s: 0.0,
                ..all
            },
        ];
        for e in cases {
            let reference = reference_loads(&e, &history);
            let mut batch = Vec::new();
            e.effective_loads(&history, &mut batch);
            // Streamed in two halves through a copied state, as a plant would.
            let mut state = EffectState::default();
            let mut streamed: Vec<EffectiveLoad> =
                history[..450].iter().map(|s| state.step(&e, s)).collect();
            let mut resumed = state;
            streamed.extend(history[450..].iter().map(|s| resumed.step(&e, s)));
            assert_eq!(batch.len(), reference.len());
            for (i, ((a, b), c)) in batch.iter().zip(&reference).zip(&streamed).enumerate() {
                assert_eq!(
                    a.pressure_pa.to_bits(),
                    b.pressure_pa.to_bits(),
                    "{e:?} {i}"
                );
                assert_eq!(a.modulus_scale.to_bits(), b.modulus_scale.to_bits(), "{i}");
                assert_eq!(a, c, "sample {i}");
            }
        }
    }

    #[test]
    fn nominal_effects_pass_the_pressure_through() {
        for (l, s) in loads(Effects::default()).iter().zip(steps()) {
            assert_eq!(l.pressure_pa, s.measured_pa);
            assert_eq!(l.modulus_scale, 1.0);
        }
    }

    #[test]
    fn sensor_offset_and_gain_invert_the_reading() {
        let e = Effects {
            sensor_offset_pa: 2e3,
            sensor_gain: 1.1,
            ..Effects::default()
        };
        let l = loads(e);
        assert!((l[200].pressure_pa - (50e3 - 2e3) / 1.1).abs() < 1e-9);
        // Below the offset the cavity is at (clamped) zero.
        assert_eq!(l[0].pressure_pa, 0.0);
    }

    #[test]
    fn lag_reaches_63_percent_after_one_time_constant() {
        let e = Effects {
            lag_time_s: 0.2,
            ..Effects::default()
        };
        let l = loads(e);
        // The step reaches the manifold at sample 100 (one 10 ms step of lag already);
        // one time constant after it is sample 119.
        let f = l[119].pressure_pa / 50e3;
        assert!((f - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{f}");
        assert!(l[499].pressure_pa > 0.999 * 50e3);
    }

    #[test]
    fn leak_grows_a_deficit_during_the_hold_only() {
        let e = Effects {
            leak_rate_per_s: 0.01,
            ..Effects::default()
        };
        let l = loads(e);
        // The new command refills (no deficit at the step), then 3 s of hold.
        assert!((l[100].pressure_pa - 50e3).abs() < 1e-6);
        let after_3s = 50e3 * (-0.01f64 * 3.0).exp();
        assert!(
            (l[400].pressure_pa - after_3s).abs() < 1.0,
            "{}",
            l[400].pressure_pa
        );
        // Back at zero the deficit is gone.
        assert_eq!(l[600].pressure_pa, 0.0);
    }

    #[test]
    fn relaxation_creeps_during_a_hold_and_recovers_after() {
        let e = Effects {
            relaxation_fraction: 0.2,
            relaxation_time_s: 0.5,
            ..Effects::default()
        };
        let l = loads(e);
        // Instantaneous response at the step, the relaxed one (p / (1 - g)) long after.
        assert!((l[100].pressure_pa - 50e3).abs() < 50e3 * 0.01);
        assert!((l[499].pressure_pa - 50e3 / 0.8).abs() < 50.0);
        // After unloading the wall still carries a recovering load.
        assert!(l[510].pressure_pa > 1e3 && l[899].pressure_pa < l[510].pressure_pa);
    }

    #[test]
    fn drift_scales_the_modulus_linearly_in_time() {
        let e = Effects {
            modulus_drift_per_s: -0.01,
            ..Effects::default()
        };
        let l = loads(e);
        assert!((l[500].modulus_scale - 0.95).abs() < 1e-12);
    }

    #[test]
    fn static_effects_fold_into_the_solved_parameters() {
        let mut p = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]);
        p.effects.fiber_angle_offset_rad = 5f64.to_radians();
        p.effects.gent_locking_jm = Some(3.0);
        let folded = Effects::fold_static(&p);
        assert!((folded.fibers[0].angle_rad - 35f64.to_radians()).abs() < 1e-12);
        assert!(matches!(folded.elastomer, Elastomer::Gent(g) if g.locking_jm == 3.0));
        assert!(folded.effects.is_nominal());
        assert_eq!(Effects::fold_static(&folded), folded);
        // The solver uses them: a 35 deg tube at 30 kPa twists differently from a 30 deg one.
        let nominal = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]);
        let mut offset = nominal.clone();
        offset.effects.fiber_angle_offset_rad = 5f64.to_radians();
        let thirty_five = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[35.0]);
        let solve = |p: ActuatorParams| {
            Actuator::new(p, Numerics::default())
                .unwrap()
                .solve(30e3)
                .unwrap()
        };
        let (a, b, c) = (solve(nominal), solve(offset), solve(thirty_five));
        assert!((a.twist_rad_per_m - b.twist_rad_per_m).abs() > 0.1);
        assert!((b.twist_rad_per_m - c.twist_rad_per_m).abs() < 1e-9);
    }

    /// Every pre-step derivative against a central difference of `effective_loads`, with
    /// every effect on at once (so the chain's couplings are exercised).
    #[test]
    fn prestep_sensitivities_match_central_differences() {
        let e = Effects {
            sensor_offset_pa: 1.5e3,
            sensor_gain: 1.03,
            lag_time_s: 0.3,
            leak_rate_per_s: 0.04,
            relaxation_fraction: 0.2,
            relaxation_time_s: 0.7,
            modulus_drift_per_s: -0.01,
            ..Effects::default()
        };
        let mut exact = Vec::new();
        e.effective_loads_with_sensitivities(&steps(), &mut exact);
        let plain = loads(e);
        for (a, b) in exact.iter().zip(&plain) {
            assert!((a.load.pressure_pa - b.pressure_pa).abs() <= 1e-9 * (1.0 + b.pressure_pa));
            assert_eq!(a.load.modulus_scale, b.modulus_scale);
        }
        fn field(e: &mut Effects, p: PreStepParameter) -> &mut f64 {
            match p {
                PreStepParameter::SensorOffsetPa => &mut e.sensor_offset_pa,
                PreStepParameter::SensorGain => &mut e.sensor_gain,
                PreStepParameter::LagTimeS => &mut e.lag_time_s,
                PreStepParameter::LeakRatePerS => &mut e.leak_rate_per_s,
                PreStepParameter::RelaxationFraction => &mut e.relaxation_fraction,
                PreStepParameter::RelaxationTimeS => &mut e.relaxation_time_s,
                PreStepParameter::ModulusDriftPerS => &mut e.modulus_drift_per_s,
            }
        }
        for p in PreStepParameter::ALL {
            let v = *field(&mut e.clone(), p);
            let h = 1e-6 * v.abs().max(1e-3);
            let (mut up, mut down) = (e, e);
            *field(&mut up, p) = v + h;
            *field(&mut down, p) = v - h;
            let (lu, ld) = (loads(up), loads(down));
            let mut worst: f64 = 0.0;
            for i in 0..exact.len() {
                let fd = (lu[i].pressure_pa - ld[i].pressure_pa) / (2.0 * h);
                let an = exact[i].d_pressure_pa[p.index()];
                worst = worst.max((fd - an).abs() / (1.0 + an.abs()));
                let fd = (lu[i].modulus_scale - ld[i].modulus_scale) / (2.0 * h);
                let an = exact[i].d_modulus_scale[p.index()];
                worst = worst.max((fd - an).abs() / (1.0 + an.abs()));
            }
            assert!(worst < 1e-5, "{p:?}: worst {worst:e}");
        }
        // A non-trivial derivative is there for every parameter.
        for p in PreStepParameter::ALL {
            assert!(
                exact
                    .iter()
                    .any(|s| s.d_pressure_pa[p.index()] != 0.0
                        || s.d_modulus_scale[p.index()] != 0.0),
                "{p:?}"
            );
        }
    }

    #[test]
    fn a_modulus_scale_folds_into_the_shear_modulus() {
        let nominal = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0]);
        let mu = nominal.get(FitParameter::ShearModulusPa);
        let mut softer = nominal.clone();
        softer.effects.modulus_scale = 0.8;
        let folded = Effects::fold_static(&softer);
        assert!((folded.get(FitParameter::ShearModulusPa) - 0.8 * mu).abs() < 1e-9 * mu);
        assert!(folded.effects.is_nominal());
        assert_eq!(Effects::fold_static(&folded), folded);
        // With a Gent law too, the Gent modulus is the scaled one.
        softer.effects.gent_locking_jm = Some(3.0);
        let folded = Effects::fold_static(&softer);
        assert!(
            matches!(folded.elastomer, Elastomer::Gent(g) if (g.shear_modulus_pa - 0.8 * mu).abs() < 1e-9 * mu)
        );
        // The solver uses it: the softer tube is the declared one solved at 0.8 mu.
        let solve = |p: ActuatorParams| {
            Actuator::new(p, Numerics::default())
                .unwrap()
                .solve(30e3)
                .unwrap()
        };
        let mut scaled = nominal.clone();
        scaled.effects.modulus_scale = 0.8;
        let by_hand = nominal.with(FitParameter::ShearModulusPa, 0.8 * mu);
        let (a, b, c) = (solve(nominal), solve(scaled), solve(by_hand));
        assert!(
            b.axial_stretch - a.axial_stretch > 1e-3 || b.radial_stretch - a.radial_stretch > 1e-3
        );
        assert!((b.axial_stretch - c.axial_stretch).abs() < 1e-12);
        assert!((b.radial_stretch - c.radial_stretch).abs() < 1e-12);
    }

    #[test]
    fn fiber_slack_folds_into_every_family_once() {
        let mut p = ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[30.0, -50.0]);
        p.effects.fiber_slack_strain = 0.02;
        assert!(!p.effects.is_time_dependent());
        let folded = Effects::fold_static(&p);
        assert!(folded.fibers.iter().all(|f| f.slack_strain == 0.02));
        assert!(folded.effects.is_nominal());
        assert_eq!(Effects::fold_static(&folded), folded);
        let e = Effects {
            fiber_slack_strain: 0.1,
            ..Effects::default()
        };
        assert!(
            e.validate()
                .unwrap_err()
                .to_string()
                .contains("effects.fiber_slack_strain")
        );
    }

    #[test]
    fn bad_effect_parameters_name_their_field() {
        for bad in [0.1, 6.0, f64::NAN] {
            let e = Effects {
                modulus_scale: bad,
                ..Effects::default()
            };
            assert!(
                e.validate()
                    .unwrap_err()
                    .to_string()
                    .contains("effects.modulus_scale"),
                "{bad}"
            );
        }
        let e = Effects {
            relaxation_fraction: 0.95,
            ..Effects::default()
        };
        assert!(
            e.validate()
                .unwrap_err()
                .to_string()
                .contains("relaxation_fraction")
        );
        let e = Effects {
            gent_locking_jm: Some(-1.0),
            ..Effects::default()
        };
        assert!(
            e.validate()
                .unwrap_err()
                .to_string()
                .contains("gent_locking_jm")
        );
    }
}
