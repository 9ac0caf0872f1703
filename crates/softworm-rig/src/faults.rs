//! Fault injection: what goes wrong on the virtual board, and a deterministic random source for
//! the frame-level faults.

use softworm_plant::{FaultKind, FaultSpec};

/// Faults a virtual board injects.
///
/// The plant-level faults ([`RigFaults::stuck_valve`], [`RigFaults::sensor_dropout`]) go into
/// the simulated plant as [`FaultSpec`]s (see [`RigFaults::plant_faults`]); the frame-level
/// ones (drop, corrupt, late) are applied by whatever serves the board on a link, with the
/// helpers of [`FaultInjector`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigFaults {
    /// Probability that a frame (one serial frame, one CAN frame) is lost, in either
    /// direction.
    pub drop_frame_prob: f64,
    /// Probability that a byte on the link is corrupted (one bit flipped), in either
    /// direction.
    pub corrupt_byte_prob: f64,
    /// Extra delay of every reply to a host message (Acks, Version, the Status after
    /// GetStatus), in ms. 0 = none.
    pub late_reply_ms: u32,
    /// This channel's valve freezes (as it is at [`RigFaults::plant_fault_at_s`]).
    pub stuck_valve: Option<usize>,
    /// This channel's pressure sensor stops giving readings (from
    /// [`RigFaults::plant_fault_at_s`]).
    pub sensor_dropout: Option<usize>,
    /// Board time (s) at which the plant-level faults start.
    pub plant_fault_at_s: f64,
    /// Seed of the frame-level faults' random source.
    pub seed: u64,
}

impl Default for RigFaults {
    /// No faults.
    fn default() -> Self {
        RigFaults {
            drop_frame_prob: 0.0,
            corrupt_byte_prob: 0.0,
            late_reply_ms: 0,
            stuck_valve: None,
            sensor_dropout: None,
            plant_fault_at_s: 0.0,
            seed: 0,
        }
    }
}

impl RigFaults {
    /// The plant-level faults as the plant's fault list.
    pub fn plant_faults(&self) -> Vec<FaultSpec> {
        let at = |channel, kind| FaultSpec {
            at_time_s: self.plant_fault_at_s.max(0.0),
            channel,
            kind,
        };
        self.stuck_valve
            .map(|c| at(c, FaultKind::StuckValve))
            .into_iter()
            .chain(self.sensor_dropout.map(|c| at(c, FaultKind::SensorDropout)))
            .collect()
    }

    /// A random source for the frame-level faults, seeded with [`RigFaults::seed`].
    pub fn injector(&self) -> FaultInjector {
        FaultInjector {
            faults: *self,
            state: self.seed,
        }
    }
}

/// Applies the frame-level faults of a [`RigFaults`]; deterministic for a given seed and
/// sequence of calls (SplitMix64).
#[derive(Clone, Debug)]
pub struct FaultInjector {
    faults: RigFaults,
    state: u64,
}

impl FaultInjector {
    /// The faults applied.
    pub fn faults(&self) -> &RigFaults {
        &self.faults
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform number in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Whether to lose the next frame (probability [`RigFaults::drop_frame_prob`]). Draws
    /// nothing when the probability is 0.
    pub fn should_drop(&mut self) -> bool {
        let p = self.faults.drop_frame_prob;
        p > 0.0 && self.unit() < p
    }

    /// Flips one random bit in each byte of `bytes` with probability
    /// [`RigFaults::corrupt_byte_prob`]; returns how many bytes were changed. Draws nothing
    /// when the probability is 0.
    pub fn corrupt(&mut self, bytes: &mut [u8]) -> usize {
        let p = self.faults.corrupt_byte_prob;
        if p <= 0.0 {
            return 0;
        }
        let mut n = 0;
        for b in bytes {
            if self.unit() < p {
                *b ^= 1 << (self.next_u64() % 8);
                n += 1;
            }
        }
        n
    }

    /// The delay to add to replies (s).
    pub fn late_reply_s(&self) -> f64 {
        f64::from(self.faults.late_reply_ms) * 1e-3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_about_right() {
        let f = RigFaults {
            drop_frame_prob: 0.1,
            corrupt_byte_prob: 0.05,
            seed: 42,
            ..RigFaults::default()
        };
        let mut a = f.injector();
        let mut b = f.injector();
        let drops_a: Vec<bool> = (0..10_000).map(|_| a.should_drop()).collect();
        let drops_b: Vec<bool> = (0..10_000).map(|_| b.should_drop()).collect();
        assert_eq!(drops_a, drops_b);
        let n = drops_a.iter().filter(|&&d| d).count();
        assert!((800..1200).contains(&n), "{n}");
        let mut buf = vec![0u8; 10_000];
        let changed = a.corrupt(&mut buf);
        assert_eq!(buf.iter().filter(|&&x| x != 0).count(), changed);
        assert!((350..650).contains(&changed), "{changed}");
        let mut none = RigFaults::default().injector();
        assert!(!(0..1000).any(|_| none.should_drop()));
        assert_eq!(none.corrupt(&mut buf), 0);
    }

    #[test]
    fn plant_faults() {
        let f = RigFaults {
            stuck_valve: Some(1),
            sensor_dropout: Some(2),
            plant_fault_at_s: 3.0,
            ..RigFaults::default()
        };
        let p = f.plant_faults();
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].channel, p[0].kind), (1, FaultKind::StuckValve));
        assert_eq!((p[1].channel, p[1].kind), (2, FaultKind::SensorDropout));
        assert!(p.iter().all(|s| s.at_time_s == 3.0));
        assert!(RigFaults::default().plant_faults().is_empty());
    }
}
