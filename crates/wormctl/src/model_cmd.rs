//! `wormctl model ...`: commands that run the physics model.
//!
//! Each command lives in its own file under `model_cmd/` and is one variant of
//! [`ModelCommand`]; helpers shared by them (reading an actuator file, the pressure
//! ramp, opening output files) are here.

mod compare;
mod design;
mod fig2a;
mod grip;
mod sweep;

use crate::error::bad_input;
use crate::output::AtomicOutput;
use anyhow::Result;
use clap::{Args, Subcommand};
use softworm_formats::ParsedActuator;
use std::io::Write;
use std::path::Path;

/// Arguments of `wormctl model`.
#[derive(Debug, Args)]
pub struct ModelArgs {
    #[command(subcommand)]
    command: ModelCommand,
}

/// The model commands.
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Solve one actuator over a pressure ramp from 0 and print, save or plot the path.
    Sweep(sweep::SweepArgs),
    /// Reproduce the paper's Fig. 2a: stretch, expansion and twist of single-family
    /// actuators at fiber angles 0 to 90 degrees.
    Fig2a(fig2a::Fig2aArgs),
    /// Search fiber angles (one or two families) for a wanted motion at one pressure,
    /// e.g. the most twist with |b/B - 1| < 2 %: the design-space exploration the paper
    /// does by hand.
    Design(design::DesignArgs),
    /// Compare the nominal model with measured rig data (a folder with actuator.toml and
    /// samples.csv): RMS residual, bias and largest miss per output.
    Compare(compare::CompareArgs),
    /// How hard an anchor holds in its tube: contact onset, normal and holding force at
    /// each pressure, and the pressure at which it holds a load (--hold-n).
    Grip(grip::GripArgs),
}

/// Runs one model command.
pub fn run(args: ModelArgs) -> Result<()> {
    match args.command {
        ModelCommand::Sweep(a) => sweep::run(a),
        ModelCommand::Fig2a(a) => fig2a::run(a),
        ModelCommand::Design(a) => design::run(a),
        ModelCommand::Compare(a) => compare::run(a),
        ModelCommand::Grip(a) => grip::run(a),
    }
}

/// Reads and checks an actuator description, printing its warnings to stderr. Errors
/// name the file; all of them count as bad input.
pub(crate) fn load_actuator(path: &Path) -> Result<ParsedActuator> {
    let text =
        crate::output::read_input(path, crate::output::MAX_TEXT_INPUT_BYTES, "actuator file")?;
    let parsed = softworm_formats::parse_actuator(&text)
        .map_err(|e| bad_input(format!("{}: {e}", path.display())))?;
    let mut err = std::io::stderr().lock();
    for w in &parsed.warnings {
        let _ = writeln!(err, "warning: {w}");
    }
    Ok(parsed)
}

/// `steps + 1` pressures (Pa) evenly from 0 to `max_pa`, the last exactly `max_pa`.
pub(crate) fn pressure_ramp_pa(max_pa: f64, steps: usize) -> Vec<f64> {
    (0..=steps)
        .map(|i| {
            if i == steps {
                max_pa
            } else {
                max_pa * i as f64 / steps as f64
            }
        })
        .collect()
}

/// Starts an output file (atomic: the destination changes only on commit); failure
/// names the path.
pub(crate) fn create_output(path: &Path) -> Result<AtomicOutput> {
    AtomicOutput::create(path)
}

/// `x` with `decimals` decimals for a table, without the "-0.0000" of a tiny negative.
pub(crate) fn fixed(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_owned(),
        _ => s,
    }
}

/// Parses a positive, finite pressure in kPa (for `--max-kpa`).
pub(crate) fn parse_positive_kpa(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("not a number: {s:?}"))?;
    if v.is_finite() && v > 0.0 && v <= MAX_MODEL_KPA {
        Ok(v)
    } else if v > MAX_MODEL_KPA {
        // Far beyond any elastomer actuator's burst pressure: the equilibria there are
        // mathematics, not a prediction.
        Err(format!(
            "{s} kPa is beyond what the model is meant for (at most {MAX_MODEL_KPA} kPa; elastomer actuators burst at hundreds)"
        ))
    } else {
        Err(format!("must be a finite pressure > 0 kPa, got {s}"))
    }
}

/// Highest pressure a model command accepts (kPa).
pub(crate) const MAX_MODEL_KPA: f64 = 10_000.0;

/// Gauge readings no sensor at rest or in use should give, counted and never altered:
/// `model compare`'s check, which `calibrate` gives too.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct GaugeReadings {
    /// Readings below 0 kPa gauge (a little is noise at rest).
    pub below_zero: usize,
    /// Readings below vacuum, which no pressure sensor can give.
    pub below_vacuum: usize,
}

impl GaugeReadings {
    /// Counts `pressures_pa` (gauge, Pa).
    pub(crate) fn count(pressures_pa: impl IntoIterator<Item = f64>) -> Self {
        let mut c = Self::default();
        for p in pressures_pa {
            c.below_zero += usize::from(p < 0.0);
            c.below_vacuum += usize::from(p < -softworm_formats::limits::ATMOSPHERE_PA);
        }
        c
    }

    /// The warning about readings below vacuum (without `warning: `), if there are any.
    pub(crate) fn vacuum_warning(&self) -> Option<String> {
        (self.below_vacuum > 0).then(|| {
            format!(
                "{} samples read below vacuum (< -{} kPa gauge), which no pressure sensor can measure: check the sensor and its offset",
                self.below_vacuum,
                softworm_formats::limits::ATMOSPHERE_PA / 1e3
            )
        })
    }
}

/// Parses a number of pressure increments, 1 to 10000 (for `--steps`).
pub(crate) fn parse_steps(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("not a whole number: {s:?}"))?;
    if (1..=10_000).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be between 1 and 10000, got {v}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_has_steps_plus_one_points_ending_at_max() {
        let p = pressure_ramp_pa(62.05e3, 9);
        assert_eq!(p.len(), 10);
        assert_eq!(p[0], 0.0);
        assert_eq!(p[9], 62.05e3);
        assert!((p[1] - 6.894_444e3).abs() < 1.0);
        assert!(p.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn table_numbers() {
        assert_eq!(fixed(-1e-9, 4), "0.0000");
        assert_eq!(fixed(-0.5, 1), "-0.5");
        assert_eq!(fixed(2.0, 2), "2.00");
    }

    #[test]
    fn argument_checks() {
        assert_eq!(parse_positive_kpa("62"), Ok(62.0));
        for bad in ["-1", "0", "nan", "inf", "x", "1e6"] {
            assert!(parse_positive_kpa(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_steps("9"), Ok(9));
        for bad in ["0", "10001", "-1", "1.5"] {
            assert!(parse_steps(bad).is_err(), "{bad}");
        }
    }
}
