//! The simulated plant as a rig that keeps up with the loop's clock.

use softworm_hal::{
    Command, LinkInfo, MAX_CHANNELS, PressureRig, RigBackend, RigError, Sample, SimTruth,
};
use softworm_plant::{Plant, PlantConfig};

/// The simulated worm as a backend: each `connect` builds a fresh plant (the worm at the
/// start of the tube, vented).
pub struct SimBackend {
    config: PlantConfig,
}

impl SimBackend {
    /// A backend for this plant.
    pub fn new(config: PlantConfig) -> SimBackend {
        SimBackend { config }
    }
}

impl RigBackend for SimBackend {
    fn connect(&mut self) -> Result<Box<dyn PressureRig + Send>, RigError> {
        let plant = Plant::new(self.config.clone())
            .map_err(|e| RigError::Disconnected(format!("simulated plant: {e}")))?;
        Ok(Box::new(SimRig {
            plant,
            origin_s: None,
        }))
    }

    fn disconnect(&mut self) {}

    fn describe(&self) -> String {
        format!("simulated plant (seed {})", self.config.seed)
    }
}

/// Sub-step of the plant (s): the rate the batch simulation runs it at.
const PLANT_STEP_S: f64 = 1e-3;
/// Most simulated time caught up in one call (s): a stalled loop does not make the plant
/// run for ever to catch up.
const MAX_CATCH_UP_S: f64 = 0.1;

struct SimRig {
    plant: Plant,
    /// Loop time at which the plant's clock started.
    origin_s: Option<f64>,
}

impl PressureRig for SimRig {
    fn channels(&self) -> usize {
        self.plant.channels()
    }

    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        self.plant.send(cmd)
    }

    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        self.plant.poll()
    }

    fn set_time(&mut self, now_s: f64) {
        let origin = *self.origin_s.get_or_insert(now_s);
        let target = now_s - origin;
        let mut behind = target - self.plant.time_s();
        if behind > MAX_CATCH_UP_S {
            // Drop the backlog: the plant's clock slips rather than racing.
            self.origin_s = Some(origin + behind - MAX_CATCH_UP_S);
            behind = MAX_CATCH_UP_S;
        }
        while behind > 1e-9 {
            let dt = behind.min(PLANT_STEP_S);
            self.plant.advance(dt);
            behind -= dt;
        }
    }

    fn sim_truth(&self) -> Option<SimTruth> {
        let t = self.plant.truth();
        let mut cavity_pa = [0.0; MAX_CHANNELS];
        for (c, s) in cavity_pa.iter_mut().zip(&t.segments) {
            *c = s.cavity_pa;
        }
        Some(SimTruth {
            tip_m: t.tip_m,
            rear_m: t.rear_m,
            cavity_pa,
            peg_inserted: t.peg_inserted,
        })
    }

    fn link(&self) -> LinkInfo {
        LinkInfo {
            connected: true,
            status: "simulated plant".into(),
            stats: vec![("plant_time_s".into(), format!("{:.3}", self.plant.time_s()))],
        }
    }
}
