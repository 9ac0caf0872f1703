//! `wormctl model fig2a`: the paper's Fig. 2a, single-family actuators at 0 to 90 degrees.

use super::{create_output, fixed, pressure_ramp_pa};
use crate::output::check_outputs;
use crate::plot::{self, Figure, Panel, Series};
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use softworm_formats::actuator::DEFAULT_CONTACT_LENGTH_FRACTION;
use softworm_formats::{SweepCsvWriter, SweepStatus};
use softworm_model::{
    Actuator, ActuatorParams, Elastomer, FiberFamily, Geometry, Numerics, Response, SolveError,
};
use std::io::Write;
use std::path::PathBuf;

/// Fiber angles of the figure (degrees from the hoop direction).
const ANGLES_DEG: [f64; 10] = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0];
/// Highest pressure of the figure (Pa).
const MAX_PRESSURE_PA: f64 = 62e3;
/// Increments of the ramp: 31 points from 0 to 62 kPa.
const STEPS: usize = 30;
/// Elastosil M4601 as the paper characterised it (neo-Hookean).
const SHEAR_MODULUS_PA: f64 = 240e3;

/// Arguments of `wormctl model fig2a`.
#[derive(Debug, Args)]
pub struct Fig2aArgs {
    /// Folder for fig2a.png and fig2a.csv (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// One angle's sweep.
struct Curve {
    alpha_deg: f64,
    results: Vec<Result<Response, SolveError>>,
}

/// Runs the figure.
pub fn run(args: Fig2aArgs) -> Result<()> {
    plot::ensure_font()?;
    std::fs::create_dir_all(&args.out).map_err(|e| {
        crate::error::bad_input(format!(
            "--out {}: cannot create the folder: {e}",
            args.out.display()
        ))
    })?;
    let csv_path = args.out.join("fig2a.csv");
    let png_path = args.out.join("fig2a.png");
    check_outputs(&[("fig2a.csv", &csv_path), ("fig2a.png", &png_path)], &[])?;
    let csv_out = create_output(&csv_path)?;
    let pressures_pa = pressure_ramp_pa(MAX_PRESSURE_PA, STEPS);

    let bar = ProgressBar::new(ANGLES_DEG.len() as u64)
        .with_style(
            ProgressStyle::with_template("{msg} {bar:30} {pos}/{len}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
        .with_message("solving");
    let mut curves = Vec::with_capacity(ANGLES_DEG.len());
    for alpha_deg in ANGLES_DEG {
        let params = ActuatorParams {
            geometry: Geometry::paper_characterisation(),
            elastomer: Elastomer::neo_hookean(SHEAR_MODULUS_PA),
            fibers: vec![FiberFamily::kevlar(alpha_deg)],
            tube: None,
            contact_length_fraction: DEFAULT_CONTACT_LENGTH_FRACTION,
            // The paper's characterisation: the middle of a long actuator.
            ends: softworm_model::Ends::Uniform,
            effects: softworm_model::Effects::default(),
        };
        let actuator = Actuator::new(params, Numerics::default())
            .with_context(|| format!("the model rejects the alpha = {alpha_deg} deg actuator"))?;
        curves.push(Curve {
            alpha_deg,
            results: actuator.sweep(&pressures_pa),
        });
        bar.inc(1);
    }
    bar.finish_and_clear();

    let mut csv = SweepCsvWriter::with_extra_columns(csv_out, 1, &["alpha_deg"])?;
    for c in &curves {
        csv.write_sweep(&pressures_pa, &c.results, &[c.alpha_deg])
            .with_context(|| format!("cannot write {}", csv_path.display()))?;
    }
    let csv_out = csv
        .into_inner()
        .with_context(|| format!("cannot write {}", csv_path.display()))?;

    plot::render_png(&figure(&curves), &png_path)?;
    csv_out.commit()?;

    print_summary(&curves).context("cannot write to stdout")?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "wrote {}", png_path.display())?;
    writeln!(out, "wrote {}", csv_path.display())?;
    Ok(())
}

fn figure(curves: &[Curve]) -> Figure {
    let panel = |title: &str, y_label: &str, y: fn(&Response) -> f64| Panel {
        title: title.to_owned(),
        x_label: "pressure [kPa]".to_owned(),
        y_label: y_label.to_owned(),
        series: curves
            .iter()
            .enumerate()
            .map(|(i, c)| Series {
                label: format!("α = {}°", c.alpha_deg),
                points: c
                    .results
                    .iter()
                    .map(|r| match r {
                        Ok(r) => (r.pressure_pa / 1e3, y(r)),
                        // A gap, not a line to the next stable point.
                        Err(_) => (f64::NAN, f64::NAN),
                    })
                    .collect(),
                color: Some(plot::sequential_color(
                    i as f64 / (curves.len().max(2) - 1) as f64,
                )),
            })
            .collect(),
        markers: false,
        vertical_lines: Vec::new(),
        x_range: Some((0.0, MAX_PRESSURE_PA / 1e3)),
    };
    Figure {
        title: "Fig. 2a: one Kevlar family at angle α from the hoop direction \
                (bore 6.35 mm, wall 2 mm, length 165 mm, neo-Hookean 240 kPa)"
            .to_owned(),
        panels: vec![
            panel("axial stretch", "λz = l/L [-]", |r| r.axial_stretch),
            panel("radial stretch", "b/B [-]", |r| r.radial_stretch),
            panel("twist magnitude", "|twist| [rad/m]", |r| {
                r.twist_rad_per_m.abs()
            }),
        ],
        columns: 3,
        panel_size_px: (540, 460),
        legend_title: Some("fiber angle".to_owned()),
    }
}

fn print_summary(curves: &[Curve]) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "at {} kPa:", MAX_PRESSURE_PA / 1e3)?;
    writeln!(
        out,
        "{:>11} {:>9} {:>9} {:>13} {:>9}  status",
        "alpha [deg]", "lambda_z", "b/B", "twist [rad/m]", "OD [mm]"
    )?;
    for c in curves {
        let Some(last) = c.results.last() else {
            continue;
        };
        match last {
            Ok(r) => writeln!(
                out,
                "{:>11} {:>9} {:>9} {:>13} {:>9}  {}",
                c.alpha_deg,
                fixed(r.axial_stretch, 5),
                fixed(r.radial_stretch, 5),
                fixed(r.twist_rad_per_m, 4),
                fixed(r.outer_diameter_m * 1e3, 3),
                SweepStatus::Stable
            )?,
            Err(_) => writeln!(
                out,
                "{:>11} {:>9} {:>9} {:>13} {:>9}  {}",
                c.alpha_deg,
                "-",
                "-",
                "-",
                "-",
                SweepStatus::of(last)
            )?,
        }
    }
    out.flush()
}
