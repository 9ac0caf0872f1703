//! `wormctl model sweep`: one actuator over a pressure ramp.

use super::{
    create_output, fixed, load_actuator, parse_positive_kpa, parse_steps, pressure_ramp_pa,
};
use crate::error::bad_input;
use crate::output::check_outputs;
use crate::plot::{self, Figure, Panel, Series};
use anyhow::{Context, Result, bail};
use clap::Args;
use softworm_formats::{SweepCsvWriter, SweepStatus};
use softworm_model::{Actuator, Characteristic, Numerics, Response, SolveError};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `wormctl model sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Actuator description (TOML, see docs/formats.md section 1; at most 1 MiB).
    #[arg(long, value_name = "FILE.toml")]
    actuator: PathBuf,
    /// Highest gauge pressure (kPa, at most 10000). The paper went to 62.05 kPa (9 psi).
    #[arg(long, value_name = "KPA", default_value = "62", value_parser = parse_positive_kpa, allow_negative_numbers = true)]
    max_kpa: f64,
    /// Number of pressure increments (1 to 10000): the sweep has STEPS + 1 points from 0 to
    /// the maximum.
    #[arg(long, value_name = "STEPS", default_value = "9", value_parser = parse_steps, allow_negative_numbers = true)]
    steps: usize,
    /// Write the sweep as CSV (docs/formats.md section 3).
    #[arg(long, value_name = "OUT.csv")]
    csv: Option<PathBuf>,
    /// Plot axial stretch, radial stretch and twist against pressure to a PNG.
    #[arg(long, value_name = "OUT.png")]
    plot: Option<PathBuf>,
    /// Write the outer diameter and contact pressure along the segment at every pressure
    /// of the sweep as CSV (`pressure_kpa,reference_z_mm,z_mm,outer_diameter_mm,
    /// contact_pressure_kpa`; one row per node of the resolved model with plugged ends,
    /// the ends and middle of the uniform section otherwise).
    #[arg(long, value_name = "OUT.csv")]
    profile: Option<PathBuf>,
}

/// Runs the sweep.
pub fn run(args: SweepArgs) -> Result<()> {
    let outputs: Vec<(&str, &std::path::Path)> = [
        ("--csv", &args.csv),
        ("--profile", &args.profile),
        ("--plot", &args.plot),
    ]
    .into_iter()
    .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
    .collect();
    check_outputs(&outputs, &[&args.actuator])?;
    let actuator_file = load_actuator(&args.actuator)?;
    if args.plot.is_some() {
        // Before any work, so a missing font does not leave a CSV without its plot.
        plot::ensure_font()?;
    }
    let name = actuator_file.file.name.as_deref().map_or_else(
        || args.actuator.display().to_string(),
        softworm_formats::limits::printable,
    );
    let fiber_count = actuator_file.params.fibers.len();
    // The file passed its own checks, but the model may still refuse it (e.g. moduli so
    // far apart that the unloaded state is not stable): that is still the file's fault.
    let actuator = Actuator::new(actuator_file.params, Numerics::default()).map_err(|e| {
        bad_input(format!(
            "{}: the model rejects this actuator: {e}",
            args.actuator.display()
        ))
    })?;
    // Outputs are opened before solving so a bad path fails before anything is printed.
    let csv_out = args.csv.as_deref().map(create_output).transpose()?;
    let profile_out = args.profile.as_deref().map(create_output).transpose()?;
    let pressures_pa = pressure_ramp_pa(args.max_kpa * 1e3, args.steps);
    let started = std::time::Instant::now();
    let results = actuator.sweep(&pressures_pa);
    tracing::debug!(
        points = results.len(),
        elapsed_us = started.elapsed().as_micros() as u64,
        "sweep solved"
    );

    // A "stable" answer with an infinite or NaN number is no answer: refuse it before
    // anything is written, naming the first pressure (absurd but valid-looking inputs,
    // e.g. a kilometre-long segment, get there).
    if let Some(r) = results.iter().filter_map(|r| r.as_ref().ok()).find(|r| {
        ![
            r.axial_stretch,
            r.radial_stretch,
            r.twist_rad_per_m,
            r.outer_diameter_m,
            r.cavity_volume_m3,
        ]
        .iter()
        .all(|x| x.is_finite())
    }) {
        return Err(bad_input(format!(
            "{}: the model's answer at {} kPa is not finite (volume {} mm^3); check the actuator's sizes and moduli",
            args.actuator.display(),
            fixed(r.pressure_pa / 1e3, 3),
            crate::error::short_num(r.cavity_volume_m3 * 1e9)
        )));
    }
    // Where contact starts (a tabulated path to the maximum, then bisection): a column of
    // its own, since no sweep point need fall on it.
    let tube = actuator.params().tube.is_some();
    let first_contact_pa = if tube {
        Characteristic::new(actuator.clone(), (args.max_kpa * 1e3).max(1.0))
            .ok()
            .and_then(|c| c.contact_onset_pa())
    } else {
        None
    };
    print_table(&pressures_pa, &results, tube).context("cannot write to stdout")?;
    if tube {
        let line = match first_contact_pa {
            Some(p) => format!("first contact with the tube at {} kPa", fixed(p / 1e3, 2)),
            None => format!(
                "no contact with the tube up to {} kPa",
                fixed(args.max_kpa, 2)
            ),
        };
        writeln!(std::io::stdout(), "{line}").context("cannot write to stdout")?;
    }
    let instability = first_instability(&results);
    if let Some(text) = &instability {
        writeln!(std::io::stdout(), "{text}").context("cannot write to stdout")?;
    }

    if let (Some(path), Some(out)) = (&args.csv, csv_out) {
        let mut csv = SweepCsvWriter::with_extra_columns(out, fiber_count, &["first_contact_kpa"])?;
        let onset_kpa = first_contact_pa.map_or(f64::NAN, |p| p / 1e3);
        csv.write_sweep(&pressures_pa, &results, &[onset_kpa])
            .with_context(|| format!("cannot write {}", path.display()))?;
        csv.into_inner()
            .with_context(|| format!("cannot write {}", path.display()))?
            .commit()?;
        writeln!(std::io::stdout(), "wrote {}", path.display())?;
    }
    if let (Some(path), Some(mut out)) = (&args.profile, profile_out) {
        let write = |out: &mut dyn Write| -> std::io::Result<()> {
            writeln!(
                out,
                "pressure_kpa,reference_z_mm,z_mm,outer_diameter_mm,contact_pressure_kpa"
            )?;
            for r in results.iter().filter_map(|r| r.as_ref().ok()) {
                for q in actuator.profile(r) {
                    writeln!(
                        out,
                        "{},{},{},{},{}",
                        r.pressure_pa / 1e3,
                        q.reference_z_m * 1e3,
                        q.z_m * 1e3,
                        q.outer_diameter_m * 1e3,
                        q.contact_pressure_pa / 1e3
                    )?;
                }
            }
            out.flush()
        };
        write(&mut out).with_context(|| format!("cannot write {}", path.display()))?;
        out.commit()?;
        writeln!(std::io::stdout(), "wrote {}", path.display())?;
    }
    if let Some(path) = &args.plot {
        plot::render_png(
            &figure(&name, args.max_kpa, &results, instability.as_deref()),
            path,
        )?;
        writeln!(std::io::stdout(), "wrote {}", path.display())?;
    }

    let failed: Vec<f64> = pressures_pa
        .iter()
        .zip(&results)
        .filter(|(_, r)| SweepStatus::of(r) == SweepStatus::Failed)
        .map(|(p, _)| p / 1e3)
        .collect();
    if let Some(first) = failed.first() {
        bail!(
            "the solver failed at {} of {} pressures (first at {first:.3} kPa); the rows are marked `failed`",
            failed.len(),
            results.len()
        );
    }
    Ok(())
}

fn print_table(
    pressures_pa: &[f64],
    results: &[Result<Response, SolveError>],
    tube: bool,
) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    let contact_head = if tube {
        format!(" {:>9} {:>12}", "N [N]", "contact [mm]")
    } else {
        String::new()
    };
    writeln!(
        out,
        "{:>9} {:>9} {:>9} {:>13} {:>9} {:>14}{contact_head}  status",
        "p [kPa]", "lambda_z", "b/B", "twist [rad/m]", "OD [mm]", "volume [mm^3]"
    )?;
    for (p, r) in pressures_pa.iter().zip(results) {
        match r {
            Ok(r) => {
                let contact = if tube {
                    format!(
                        " {:>9} {:>12}",
                        fixed(r.contact_normal_force_n, 3),
                        fixed(r.contact_length_m * 1e3, 2)
                    )
                } else {
                    String::new()
                };
                writeln!(
                    out,
                    "{:>9} {:>9} {:>9} {:>13} {:>9} {:>14}{contact}  {}",
                    fixed(p / 1e3, 3),
                    fixed(r.axial_stretch, 5),
                    fixed(r.radial_stretch, 5),
                    fixed(r.twist_rad_per_m, 4),
                    fixed(r.outer_diameter_m * 1e3, 3),
                    fixed(r.cavity_volume_m3 * 1e9, 1),
                    SweepStatus::Stable
                )?
            }
            Err(_) => {
                let contact = if tube {
                    format!(" {:>9} {:>12}", "-", "-")
                } else {
                    String::new()
                };
                writeln!(
                    out,
                    "{:>9} {:>9} {:>9} {:>13} {:>9} {:>14}{contact}  {}",
                    fixed(p / 1e3, 3),
                    "-",
                    "-",
                    "-",
                    "-",
                    "-",
                    SweepStatus::of(r)
                )?
            }
        }
    }
    out.flush()
}

/// "unstable above X kPa: limit point", from the first unstable pressure.
fn first_instability(results: &[Result<Response, SolveError>]) -> Option<String> {
    results.iter().find_map(|r| match r {
        Err(SolveError::Unstable {
            kind,
            last_stable_pressure_pa,
            ..
        }) => Some(format!(
            "unstable above {:.2} kPa: {kind}",
            last_stable_pressure_pa / 1e3
        )),
        _ => None,
    })
}

fn figure(
    name: &str,
    max_kpa: f64,
    results: &[Result<Response, SolveError>],
    instability: Option<&str>,
) -> Figure {
    let stable: Vec<&Response> = results.iter().filter_map(|r| r.as_ref().ok()).collect();
    let limit_kpa: Vec<f64> = results
        .iter()
        .find_map(|r| match r {
            Err(SolveError::Unstable {
                last_stable_pressure_pa,
                ..
            }) => Some(last_stable_pressure_pa / 1e3),
            _ => None,
        })
        .into_iter()
        .collect();
    let panel = |title: &str, y_label: &str, y: fn(&Response) -> f64| Panel {
        title: title.to_owned(),
        x_label: "pressure [kPa]".to_owned(),
        y_label: y_label.to_owned(),
        series: vec![Series {
            label: name.to_owned(),
            points: stable.iter().map(|r| (r.pressure_pa / 1e3, y(r))).collect(),
            color: None,
        }],
        markers: true,
        vertical_lines: limit_kpa.clone(),
        x_range: Some((0.0, max_kpa)),
    };
    let title = match instability {
        Some(text) => format!("{name}: {text} (dashed line)"),
        None => name.to_owned(),
    };
    Figure {
        title,
        panels: vec![
            panel("axial stretch", "λz = l/L [-]", |r| r.axial_stretch),
            panel("radial stretch", "b/B [-]", |r| r.radial_stretch),
            panel("twist", "twist [rad/m]", |r| r.twist_rad_per_m),
        ],
        columns: 3,
        panel_size_px: (520, 440),
        legend_title: None,
    }
}
