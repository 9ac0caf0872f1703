//! `wormctl sim characterize --segment S --out DIR`: the paper's stepped protocol on one
//! segment of the simulated plant, written as a rig-data folder (docs/formats.md section 2).
//!
//! `actuator.toml` is the declared actuator (what the controller is told); the plant's
//! hidden `[plant_truth]` for the segment acts in the samples and is written nowhere. The
//! samples come from the simulated plant itself (`softworm_sim::characterize`): the
//! segment alone and free (out of the tube, as on the paper's rig) on its own channel, with
//! the tube run's regulator, supply line, sensor and tables, so every effect of the truth
//! acts, the plant's own pneumatics included; the geometry is the plant's truth with
//! tracking noise.

use crate::error::bad_input;
use crate::output::{AtomicOutput, check_outputs};
use crate::scenario_file::load_scenario_with_inputs;
use anyhow::{Context, Result};
use clap::Args;
use softworm_calibrate::synth::{Protocol, SynthNoise};
use softworm_formats::{ActuatorFile, SamplesCsvWriter, to_toml};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `wormctl sim characterize`.
#[derive(Debug, Args)]
pub struct CharacterizeArgs {
    /// The segment (name or role, e.g. `twister`).
    #[arg(long)]
    segment: String,
    /// Scenario file (`worm.toml`, with its `[plant_truth]`); default: the built-in worm.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder (created).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Highest pressure of the protocol (kPa); default 80 % of the segment's limit.
    #[arg(long)]
    max_kpa: Option<f64>,
    /// Loading cycles (at least 2: the calibration holds out every other one).
    #[arg(long, default_value_t = 4)]
    cycles: usize,
    /// Steps from zero to the maximum.
    #[arg(long, default_value_t = 5)]
    steps: usize,
    /// Hold at each step (s).
    #[arg(long, default_value_t = 3.0)]
    hold_s: f64,
    /// Sampling rate (Hz), at most the plant's sensor rate.
    #[arg(long, default_value_t = 20.0)]
    rate_hz: f64,
    /// The bench's supply line as a fraction of the tube run's (volume times it,
    /// conductance over its square root). Default 0.2: 0.3 m instead of the 1.5 m tether,
    /// the actuator next to the regulator as on the paper's rig; 1 = the tube run's line,
    /// whose own lag then shows in the data as `pneumatic_lag`.
    #[arg(long, default_value_t = softworm_sim::BENCH_LINE_FRACTION)]
    line_fraction: f64,
}

/// Runs the characterisation.
pub fn run(a: CharacterizeArgs) -> Result<()> {
    let (sc, inputs) = load_scenario_with_inputs(a.config.as_deref())?;
    let i = softworm_config::segment_index(&sc, &a.segment)
        .ok_or_else(|| bad_input(format!("--segment: no segment named {:?}", a.segment)))?;
    let spec = &sc.segments[i];
    let max_kpa = a.max_kpa.unwrap_or(0.8 * spec.max_pressure_pa / 1e3);
    if !(max_kpa.is_finite() && max_kpa > 0.0 && max_kpa * 1e3 <= spec.max_pressure_pa) {
        return Err(bad_input(format!(
            "--max-kpa must be in (0, {:.1}] (the segment's limit), got {max_kpa}",
            spec.max_pressure_pa / 1e3
        )));
    }
    if max_kpa * 1e3 > sc.plant.supply_pa {
        return Err(bad_input(format!(
            "--max-kpa {max_kpa} is above the supply ({:.1} kPa): the regulator cannot reach it",
            sc.plant.supply_pa / 1e3
        )));
    }
    if a.rate_hz > sc.plant.sensor.rate_hz {
        return Err(bad_input(format!(
            "--rate-hz {} is above the plant's sensor rate ({} Hz, sensor.rate_hz)",
            a.rate_hz, sc.plant.sensor.rate_hz
        )));
    }
    if !(a.line_fraction.is_finite() && a.line_fraction > 0.0 && a.line_fraction <= 100.0) {
        return Err(bad_input(format!(
            "--line-fraction must lie in (0, 100], got {}",
            a.line_fraction
        )));
    }
    let positive = |x: f64| x.is_finite() && x > 0.0;
    if a.cycles < 2 || a.steps == 0 || !positive(a.hold_s) || !positive(a.rate_hz) {
        return Err(bad_input(
            "--cycles >= 2, --steps >= 1, --hold-s > 0 and --rate-hz > 0 are needed",
        ));
    }
    // On the rig the segment is free: no tube around it.
    let mut declared = spec.actuator.clone();
    declared.tube = None;
    let protocol = Protocol {
        max_pressure_pa: max_kpa * 1e3,
        steps: a.steps,
        cycles: a.cycles,
        hold_s: a.hold_s,
        sample_hz: a.rate_hz,
        // Not used: the plant's valve and line are simulated.
        regulator_s: 0.03,
    };
    // Where the folder goes is checked before the work: neither file may be one the
    // scenario was read from, nor anything but a file.
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let (actuator_path, samples_path) = (a.out.join("actuator.toml"), a.out.join("samples.csv"));
    let inputs: Vec<&std::path::Path> = inputs.iter().map(|p| p.as_path()).collect();
    check_outputs(
        &[
            ("--out's actuator.toml", &actuator_path),
            ("--out's samples.csv", &samples_path),
        ],
        &inputs,
    )?;
    // Tracking noise of the geometry; the pressure's noise is the plant's sensor's.
    let tracking = SynthNoise::default();
    let samples =
        softworm_sim::characterize(&sc.plant, i, &protocol, &tracking, a.line_fraction, a.seed)
            .map_err(|e| match e {
                // The user's numbers: bad input, said in the flags' terms.
                softworm_sim::CharacterizeError::TooManySamples { .. } => bad_input(format!(
                    "--cycles {} --steps {} --hold-s {} --rate-hz {}: {e}",
                    a.cycles, a.steps, a.hold_s, a.rate_hz
                )),
                e => anyhow::anyhow!("segment {}: {e}", spec.name),
            })?;

    let mut file = ActuatorFile::from_params(&declared);
    file.name = Some(spec.name.clone());
    let toml = format!(
        "# Declared actuator of segment {:?}, characterised by `wormctl sim characterize`.\n{}",
        spec.name,
        to_toml(&file)
    );
    let mut csv = SamplesCsvWriter::new(Vec::new())?;
    for s in &samples {
        csv.write(s)?;
    }
    let csv = csv.into_inner()?;
    // The folder is whole only once both files are in place: samples last. Each is written
    // atomically, and neither may be a file the scenario was read from.
    AtomicOutput::write_all_and_commit(&actuator_path, toml.as_bytes())?;
    AtomicOutput::write_all_and_commit(&samples_path, &csv)?;
    writeln!(
        std::io::stdout(),
        "{}: {} samples of {} ({} cycles to {max_kpa:.1} kPa) written to {}",
        spec.name,
        samples.len(),
        a.segment,
        a.cycles,
        a.out.display()
    )?;
    Ok(())
}
