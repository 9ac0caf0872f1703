//! A step bench on the plant: one command held and changed a channel at a time, each
//! transition timed on the plant's own clock until the cavity crosses a pressure. What a
//! lab does once per rig with a stopwatch and a gauge in the cavity, done on the
//! simulated one: the plant-limited cycle (`softworm-sim`) and the simulated rig's supply
//! lines (`softworm-config`) are measured with it.

use crate::{Plant, PlantConfig, PlantError};
use softworm_hal::{Command, MAX_CHANNELS, PressureRig};

/// A transition that has not happened after this long is not one the plant can make (s).
pub const TRANSITION_LIMIT_S: f64 = 10.0;
/// Time step of the measurement (s): the plant's own sub-step.
pub const STEP_S: f64 = 0.25e-3;

/// Why a bench measurement could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BenchError {
    /// The plant rejected its configuration.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// A transition did not happen within [`TRANSITION_LIMIT_S`].
    #[error("scenario: {0}")]
    Transition(String),
}

/// The plant with one command held and changed a channel at a time.
pub struct StepBench {
    plant: Plant,
    cmd: Command,
    /// While `Some`, [`StepBench::until`] records `(time, manifold pressure)` of its channel.
    manifold_trace: Option<Vec<(f64, f64)>>,
}

impl StepBench {
    /// A bench of the plant `cfg` without its injected faults, every channel vented.
    pub fn new(cfg: &PlantConfig) -> Result<Self, BenchError> {
        let mut cfg = cfg.clone();
        cfg.faults.clear();
        Ok(Self {
            plant: Plant::new(cfg)?,
            cmd: Command::VENT_ALL,
            manifold_trace: None,
        })
    }

    /// Steps the channel's set-point to `setpoint_pa` (its limit: the regulator wide open)
    /// and returns the time until the cavity reaches `until_pa`; then holds it there.
    pub fn fill(
        &mut self,
        ch: usize,
        setpoint_pa: f64,
        until_pa: f64,
        name: &str,
    ) -> Result<f64, BenchError> {
        self.cmd.vent_mask &= !(1u8 << ch);
        self.cmd.setpoint_pa[ch] = setpoint_pa;
        let t = self.until(ch, |p| p >= until_pa, name, "fill to", until_pa)?;
        // Hold what was reached: the next phase starts from here.
        self.cmd.setpoint_pa[ch] = until_pa;
        Ok(t)
    }

    /// Opens the channel's dump valve and returns the time until the cavity is below
    /// `until_pa`.
    pub fn release(&mut self, ch: usize, until_pa: f64, name: &str) -> Result<f64, BenchError> {
        self.cmd.vent_mask |= 1u8 << ch;
        self.cmd.setpoint_pa[ch] = 0.0;
        self.until(ch, |p| p < until_pa, name, "vent below", until_pa)
    }

    /// Sets the channel's set-point to `pa` without waiting (the next [`StepBench::until`]
    /// sends it).
    pub fn set_setpoint(&mut self, ch: usize, pa: f64) {
        self.cmd.setpoint_pa[ch] = pa;
    }

    /// The cavity's pressure of channel `ch` now (Pa, gauge).
    pub fn cavity_pa(&self, ch: usize) -> f64 {
        self.plant.truth().segments[ch].cavity_pa
    }

    /// Starts recording `(time since the next transition began, manifold pressure)`.
    pub fn record_manifold(&mut self) {
        self.manifold_trace = Some(Vec::new());
    }

    /// Stops recording and returns what was recorded (empty if nothing was).
    pub fn take_manifold_trace(&mut self) -> Vec<(f64, f64)> {
        self.manifold_trace.take().unwrap_or_default()
    }

    /// Sends the held command and advances the plant until `done(cavity pressure)` of
    /// channel `ch`; returns the time it took. `name`, `what` and `pa` word the error.
    pub fn until(
        &mut self,
        ch: usize,
        done: impl Fn(f64) -> bool,
        name: &str,
        what: &str,
        pa: f64,
    ) -> Result<f64, BenchError> {
        debug_assert!(ch < MAX_CHANNELS);
        // The simulated plant accepts every command.
        let _ = self.plant.send(&self.cmd);
        let t0 = self.plant.time_s();
        loop {
            let cavity = self.plant.truth().segments[ch].cavity_pa;
            let t = self.plant.time_s() - t0;
            if done(cavity) {
                return Ok(t);
            }
            if t > TRANSITION_LIMIT_S {
                return Err(BenchError::Transition(format!(
                    "{name}: could not {what} {:.1} kPa within {TRANSITION_LIMIT_S} s \
                     (at {:.1} kPa)",
                    pa / 1e3,
                    cavity / 1e3
                )));
            }
            self.plant.advance(STEP_S);
            if let Some(tr) = &mut self.manifold_trace {
                tr.push((
                    self.plant.time_s() - t0,
                    self.plant.truth().segments[ch].manifold_pa,
                ));
            }
            // Readings are not needed here; drain them so none pile up.
            while let Ok(Some(_)) = self.plant.poll() {}
        }
    }
}
