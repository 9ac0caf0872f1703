//! Manifold pressure sensors: sampling, noise, quantisation, sensor faults.

use crate::config::SensorConfig;
use rand::SeedableRng;
use rand::distr::Distribution;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use softworm_hal::{MAX_CHANNELS, Sample};

#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Mode {
    Ok,
    Dropout,
    Frozen,
}

#[derive(Clone, Debug)]
pub(crate) struct Sensors {
    cfg: SensorConfig,
    channels: usize,
    rng: ChaCha8Rng,
    period_s: f64,
    /// Index of the next sample (its time is `index * period`).
    next_index: u64,
    seq: u32,
    pending: Option<Sample>,
    last: [Option<f64>; MAX_CHANNELS],
    pub mode: [Mode; MAX_CHANNELS],
}

impl Sensors {
    pub fn new(cfg: SensorConfig, channels: usize, seed: u64) -> Self {
        Self {
            cfg,
            channels,
            rng: ChaCha8Rng::seed_from_u64(seed),
            period_s: 1.0 / cfg.rate_hz,
            next_index: 0,
            seq: 0,
            pending: None,
            last: [None; MAX_CHANNELS],
            mode: [Mode::Ok; MAX_CHANNELS],
        }
    }

    /// Time of the next sample due (s).
    #[inline]
    pub fn next_time_s(&self) -> f64 {
        self.next_index as f64 * self.period_s
    }

    /// Whether a sample is due at time `t`.
    #[inline]
    pub fn due(&self, t: f64) -> bool {
        t + 1e-9 * self.period_s >= self.next_time_s()
    }

    fn read(&mut self, value_pa: f64) -> f64 {
        let n: f64 = StandardNormal.sample(&mut self.rng);
        let x = value_pa + self.cfg.noise_pa * n;
        if self.cfg.quantum_pa > 0.0 {
            (x / self.cfg.quantum_pa).round() * self.cfg.quantum_pa
        } else {
            x
        }
    }

    /// Takes the sample that is due, from gauge manifold pressures and the gauge supply.
    /// Every sample draws one normal per channel (and one for the supply sensor), faulty
    /// or not, so a fault on one channel does not change the noise of the others.
    /// The tether encoder (if any) reads `rear_m` without noise, to its resolution.
    pub fn take(
        &mut self,
        manifold_pa: impl Iterator<Item = f64>,
        supply_pa: f64,
        tip: bool,
        rear_m: f64,
    ) {
        let mut pressure_pa = [None; MAX_CHANNELS];
        for (ch, p) in manifold_pa.enumerate().take(self.channels) {
            let v = self.read(p);
            pressure_pa[ch] = match self.mode[ch] {
                Mode::Ok => Some(v),
                Mode::Dropout => None,
                // A frozen gauge repeats what it last read; one that froze before it had
                // read anything repeats its first reading (a frozen sensor is not a
                // silent one: None here reported a dropout nobody injected).
                Mode::Frozen => self.last[ch].or(Some(v)),
            };
            self.last[ch] = pressure_pa[ch];
        }
        let supply = if self.cfg.supply_sensor {
            Some(self.read(supply_pa))
        } else {
            None
        };
        self.pending = Some(Sample {
            time_s: self.next_time_s(),
            seq: self.seq,
            pressure_pa,
            supply_pa: supply,
            tip_contact: tip,
            travel_m: self.cfg.tether_quantum_m.map(|q| {
                if q > 0.0 {
                    (rear_m / q).round() * q
                } else {
                    rear_m
                }
            }),
        });
        self.seq = self.seq.wrapping_add(1);
        self.next_index += 1;
    }

    /// The newest sample not yet returned.
    pub fn poll(&mut self) -> Option<Sample> {
        self.pending.take()
    }
}
