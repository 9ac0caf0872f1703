//! The paper's characterisation on the simulated plant itself: the stepped protocol on one
//! segment free on the bench ([`softworm_plant::PlantConfig::bench`]: the same channel,
//! supply line, sensor and tables as in a tube run, out of the tube), recorded as rig-data
//! samples. The plant's whole hidden truth acts, pneumatics included; the geometry columns
//! are the plant's truth plus tracking noise, as a camera would give.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use softworm_calibrate::synth::{Protocol, SynthNoise};
use softworm_formats::RigSample;
use softworm_hal::{Command, PressureRig};
use softworm_plant::{Plant, PlantConfig, PlantError};

/// The bench's supply line as a fraction of the tube run's by default: 0.3 m of the same
/// bore instead of the 1.5 m tether, the actuator next to the regulator as on the paper's
/// rig.
pub const BENCH_LINE_FRACTION: f64 = 0.2;

/// Why a characterisation could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CharacterizeError {
    /// No such segment.
    #[error("segment index {0} is out of range")]
    NoSegment(usize),
    /// The protocol cannot be run.
    #[error(
        "protocol: {0} (it needs a maximum above 0, at least one step and cycle, a hold and a sampling rate above 0)"
    )]
    Protocol(String),
    /// The protocol would make more samples than a rig-data folder may hold.
    #[error(
        "the protocol makes {samples:.0} samples ((2 x cycles x steps + 1) holds x hold x rate), more than the rig-data limit of {limit}: fewer cycles or steps, shorter holds or a lower rate"
    )]
    TooManySamples {
        /// Samples the protocol would make.
        samples: f64,
        /// The limit ([`softworm_formats::limits::MAX_RIG_SAMPLES`]).
        limit: usize,
    },
    /// The bench line's fraction is unusable.
    #[error("the bench line's fraction of the tube run's line must lie in (0, 100], got {0}")]
    LineFraction(f64),
    /// The bench plant rejected its configuration.
    #[error("bench plant: {0}")]
    Plant(#[from] PlantError),
}

/// Runs `protocol` on segment `segment` of `plant` on the bench and returns one sample per
/// protocol sample: at the end of each `1 / sample_hz` interval under that sample's
/// command, the plant's newest pressure reading (its noise, quantum and any hidden sensor
/// error) and the segment's geometry with gaussian tracking noise of `tracking` (its
/// pressure fields are not used: the plant's sensor has its own). `seed` seeds both the
/// plant's sensor and the tracker. `protocol.regulator_s` is not used: the plant's valve
/// and line are simulated.
///
/// `line_fraction` is the bench's supply line as a fraction of the tube run's: its gas
/// volume times it and its conductance over its square root (a line of the same bore,
/// shorter; the square root is the usual scaling of a long tube's ISO 6358 conductance
/// with length). On the paper's bench the actuator sits next to the regulator
/// ([`BENCH_LINE_FRACTION`]); 1 keeps the 1.5 m tether of the tube run, whose own lag the
/// static model does not have (the calibration then sees it, as a real rig's would).
pub fn characterize(
    plant: &PlantConfig,
    segment: usize,
    protocol: &Protocol,
    tracking: &SynthNoise,
    line_fraction: f64,
    seed: u64,
) -> Result<Vec<RigSample>, CharacterizeError> {
    let ok = |x: f64| x.is_finite() && x > 0.0;
    if !(ok(protocol.max_pressure_pa)
        && protocol.steps > 0
        && protocol.cycles > 0
        && ok(protocol.hold_s)
        && ok(protocol.sample_hz))
    {
        return Err(CharacterizeError::Protocol(format!("{protocol:?}")));
    }
    if !(line_fraction.is_finite() && line_fraction > 0.0 && line_fraction <= 100.0) {
        return Err(CharacterizeError::LineFraction(line_fraction));
    }
    // Bounded before anything is allocated: the samples are what a rig-data folder holds.
    let limit = softworm_formats::limits::MAX_RIG_SAMPLES;
    let samples = protocol.sample_count();
    if samples.is_nan() || samples > limit as f64 {
        return Err(CharacterizeError::TooManySamples { samples, limit });
    }
    let mut cfg = plant
        .bench(segment)
        .ok_or(CharacterizeError::NoSegment(segment))?;
    cfg.seed = seed;
    let line = &mut cfg.segments[0].line;
    line.volume_m3 *= line_fraction;
    line.conductance_m3_per_s_pa /= line_fraction.sqrt();
    let mut rig = Plant::new(cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0074_7261_636b_6572);
    let mut gauss = |s: f64| -> f64 {
        let z: f64 = StandardNormal.sample(&mut rng);
        z * s
    };
    let dt = 1.0 / protocol.sample_hz;
    let commands = protocol.commands();
    let mut out = Vec::with_capacity(commands.len());
    let mut cmd = Command::VENT_ALL;
    cmd.vent_mask &= !1;
    for (k, &(_, command_pa)) in commands.iter().enumerate() {
        cmd.setpoint_pa[0] = command_pa;
        // The plant takes only what a rig would: a command (infallible here).
        rig.send(&cmd).ok();
        let t_end = (k + 1) as f64 * dt;
        rig.advance(t_end - rig.time_s());
        let reading = rig.poll().ok().flatten().and_then(|s| s.pressure_pa[0]);
        let s = &rig.truth().segments[0];
        out.push(RigSample {
            time_s: rig.time_s(),
            pressure_cmd_pa: command_pa,
            pressure_pa: reading,
            axial_stretch: Some(s.axial_stretch + gauss(tracking.stretch)),
            radial_stretch: Some(s.radial_stretch + gauss(tracking.stretch)),
            twist_rad_per_m: Some(s.twist_rad_per_m + gauss(tracking.twist_rad_per_m)),
        });
    }
    Ok(out)
}
