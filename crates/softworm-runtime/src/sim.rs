//! The simulated plant as a rig that keeps up with the loop's clock.

use rand::SeedableRng;
use rand::distr::Distribution;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use softworm_hal::{
    Command, LinkInfo, MAX_CHANNELS, PressureRig, RigBackend, RigError, Sample, SegmentGeometry,
    SimTruth, TrackedGeometry,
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
            .map_err(|e| RigError::Disconnected(format!("simulated plant: {e}").into()))?;
        // Its own stream (not the sensors'): the tracker is another instrument.
        let rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ TRACKER_SEED_SALT);
        Ok(Box::new(SimRig {
            plant,
            origin_s: None,
            rng,
            tracked: None,
            next_track_s: 0.0,
            status: std::sync::Arc::from("simulated plant"),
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

/// Frame rate of the simulated geometry tracker (Hz): a camera's, as on the paper's rig.
pub const TRACKER_RATE_HZ: f64 = 50.0;
/// Tracking noise of each stretch (standard deviation), as `wormctl sim characterize`.
pub const TRACKER_STRETCH_NOISE: f64 = 5e-4;
/// Tracking noise of the twist rate (rad/m, standard deviation), as `sim characterize`.
pub const TRACKER_TWIST_NOISE_RAD_PER_M: f64 = 0.03;
// "tracker" in ASCII: a fixed offset from the sensors' seed.
const TRACKER_SEED_SALT: u64 = 0x0074_7261_636b_6572;

struct SimRig {
    plant: Plant,
    /// Loop time at which the plant's clock started.
    origin_s: Option<f64>,
    rng: ChaCha8Rng,
    tracked: Option<TrackedGeometry>,
    /// Plant time of the tracker's next frame (s).
    next_track_s: f64,
    status: std::sync::Arc<str>,
}

impl SimRig {
    /// A tracker frame from the plant's truth: the measured length over the declared one
    /// (so a stalled segment reads short, as a camera would see it), the outer radius and
    /// twist rate from the plant's own model at the cavity pressure, plus tracking noise.
    /// (The plant's static effects are in that model; should its time-dependent ones come
    /// to act through an effective load, this is where to read the model at that load.)
    fn track(&mut self) {
        let truth = self.plant.truth();
        let mut segments = [None; MAX_CHANNELS];
        for (i, (slot, s)) in segments.iter_mut().zip(&truth.segments).enumerate() {
            let Some(shape) = self
                .plant
                .characteristic(i)
                .interpolate(s.cavity_pa.max(0.0))
            else {
                continue;
            };
            let length0_m = self.plant.config().segments[i].actuator.geometry.length_m;
            let mut noise = |sd: f64| {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                sd * n
            };
            *slot = Some(SegmentGeometry {
                axial_stretch: s.length_m / length0_m + noise(TRACKER_STRETCH_NOISE),
                radial_stretch: shape.radial_stretch + noise(TRACKER_STRETCH_NOISE),
                twist_rad_per_m: shape.twist_rad_per_m + noise(TRACKER_TWIST_NOISE_RAD_PER_M),
            });
        }
        let frame = self.tracked.map_or(0, |t| t.frame + 1);
        self.tracked = Some(TrackedGeometry { frame, segments });
    }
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
            if self.plant.time_s() + 1e-9 >= self.next_track_s {
                self.track();
                self.next_track_s += 1.0 / TRACKER_RATE_HZ;
            }
        }
    }

    fn tracked_geometry(&self) -> Option<TrackedGeometry> {
        self.tracked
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
            status: self.status.clone(),
            detail: self.status.clone(),
            counters: None,
        }
    }

    fn acknowledged(&self) -> Option<Command> {
        Some(*self.plant.command())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tracker_gives_50_frames_a_second_of_the_plants_shape_with_its_noise() {
        let mut rig = SimBackend::new(PlantConfig::paper_worm())
            .connect()
            .unwrap();
        let n = rig.channels();
        let mut frames = Vec::new();
        for k in 0..=2000 {
            rig.set_time(k as f64 * 1e-3);
            // The first frame comes with the plant's first step.
            let Some(g) = rig.tracked_geometry() else {
                assert_eq!(k, 0, "no tracker frame at {k} ms");
                continue;
            };
            if frames
                .last()
                .is_none_or(|f: &TrackedGeometry| f.frame != g.frame)
            {
                frames.push(g);
            }
        }
        // 2 s at 50 Hz.
        assert!((100..=102).contains(&frames.len()), "{}", frames.len());
        // At rest (vented): stretches 1 and no twist, up to the tracking noise.
        for i in 0..n {
            let v: Vec<SegmentGeometry> = frames.iter().map(|f| f.segments[i].unwrap()).collect();
            let mean =
                |f: fn(&SegmentGeometry) -> f64| v.iter().map(f).sum::<f64>() / v.len() as f64;
            let sd = |f: fn(&SegmentGeometry) -> f64, m: f64| {
                (v.iter().map(|g| (f(g) - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
            };
            let ma = mean(|g| g.axial_stretch);
            let mr = mean(|g| g.radial_stretch);
            let mt = mean(|g| g.twist_rad_per_m);
            assert!(
                (ma - 1.0).abs() < 5.0 * TRACKER_STRETCH_NOISE / 10.0,
                "axial {ma}"
            );
            assert!(
                (mr - 1.0).abs() < 5.0 * TRACKER_STRETCH_NOISE / 10.0,
                "radial {mr}"
            );
            assert!(
                mt.abs() < 5.0 * TRACKER_TWIST_NOISE_RAD_PER_M / 10.0,
                "twist {mt}"
            );
            let s = sd(|g| g.radial_stretch, mr);
            assert!(
                (0.7..1.3).contains(&(s / TRACKER_STRETCH_NOISE)),
                "radial noise {s}"
            );
        }
        assert!(frames[0].segments[n..].iter().all(Option::is_none));
    }
}
