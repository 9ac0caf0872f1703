//! `wormctl calibrate DIR`: find the effect the nominal model lacks in a rig-data folder,
//! fit it, report the error before and after (`softworm-calibrate` does the analysis; this
//! file reads the folder, shows progress and writes the outputs).
//!
//! Every output is written only after the whole analysis succeeded, each to a temporary
//! file renamed into place, so a failed run leaves no report that looks whole.

use crate::error::bad_input;
use crate::plot::{self, Figure, Panel, Series};
use anyhow::{Context, Result};
use clap::Args;
use softworm_calibrate::{CANDIDATES, Calibration, Stage, calibrate, markdown};
use softworm_formats::{ActuatorWarning, EffectsSection, RigSample, parse_rig_data, to_toml};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `wormctl calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Rig-data folder: `actuator.toml` and `samples.csv` (docs/formats.md section 2).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Write the calibration report (docs/formats.md section 4) as JSON.
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
    /// Write the report as Markdown.
    #[arg(long, value_name = "OUT.md")]
    report: Option<PathBuf>,
    /// Write residual plots (against pressure and against time, before and after, one
    /// point per hold) here.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// Write the calibrated actuator: the declared one plus an `[effects]` table.
    #[arg(long, value_name = "FILE.toml")]
    out_actuator: Option<PathBuf>,
}

/// Writes `text` to `path` through a temporary file beside it.
fn write_whole(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs the calibration.
pub fn run(a: CalibrateArgs) -> Result<()> {
    let read = |name: &str| {
        let p = a.dir.join(name);
        std::fs::read_to_string(&p)
            .map_err(|e| bad_input(format!("cannot read {}: {e}", p.display())))
    };
    let data = parse_rig_data(&read("actuator.toml")?, &read("samples.csv")?)
        .map_err(|e| bad_input(format!("{}: {e}", a.dir.display())))?;
    // An unknown key is most likely a typo that would silently change what is analysed.
    if let Some(w) = data
        .actuator
        .warnings
        .iter()
        .find(|w| matches!(w, ActuatorWarning::UnknownKey { .. }))
    {
        return Err(bad_input(format!(
            "{}: actuator.toml: {w} (fix or remove the key)",
            a.dir.display()
        )));
    }
    for w in &data.actuator.warnings {
        eprintln!("warning: actuator.toml: {w}");
    }
    for c in &data.extra_columns {
        eprintln!("warning: samples.csv: extra column `{c}` not read");
    }
    if a.plots.is_some() {
        plot::ensure_font()?;
    }
    let bar = indicatif::ProgressBar::new(1 + CANDIDATES.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut first = true;
    let c = calibrate(&data.actuator.params, &data.samples, &mut |stage| {
        if !first {
            bar.inc(1);
        }
        first = false;
        bar.set_message(match stage {
            Stage::Nominal => "nominal residual".to_string(),
            Stage::Fitting(e) => format!("fitting {}", e.as_str()),
        });
    })
    .map_err(|e| bad_input(format!("{}: {e}", a.dir.display())))?;
    bar.finish_and_clear();

    // Build every output in memory first.
    let json = match &a.json {
        Some(_) => Some(c.report.to_json().context("the report")?),
        None => None,
    };
    let mut plot_names = Vec::new();
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (name, by_time) in [
            ("residual-vs-pressure.png", false),
            ("residual-vs-time.png", true),
        ] {
            let path = dir.join(name);
            let tmp = dir.join(format!("{name}.partial.png"));
            plot::render_png(&figure(&c, &data.samples, by_time, &a.dir), &tmp)?;
            std::fs::rename(&tmp, &path)
                .with_context(|| format!("cannot write {}", path.display()))?;
            plot_names.push(path.display().to_string());
        }
    }
    let md = a
        .report
        .as_ref()
        .map(|_| markdown::render(&c, &a.dir.display().to_string(), &plot_names));
    let actuator = a.out_actuator.as_ref().map(|_| {
        let mut file = data.actuator.file.clone();
        let mut section = EffectsSection::from_effects(&c.effects).unwrap_or_default();
        section.identified = Some(c.report.identified_effect);
        file.effects = Some(section);
        format!(
            "# Calibrated by `wormctl calibrate {}`: the declared actuator plus the identified effect.\n{}",
            a.dir.display(),
            to_toml(&file)
        )
    });
    if let (Some(p), Some(j)) = (&a.json, &json) {
        write_whole(p, j.as_bytes())?;
    }
    if let (Some(p), Some(m)) = (&a.report, &md) {
        write_whole(p, m.as_bytes())?;
    }
    if let (Some(p), Some(t)) = (&a.out_actuator, &actuator) {
        write_whole(p, t.as_bytes())?;
    }

    let mut out = std::io::stdout().lock();
    let r = &c.report;
    writeln!(
        out,
        "{}: identified effect `{}`",
        a.dir.display(),
        r.identified_effect.as_str()
    )?;
    for (k, v) in &r.parameters {
        writeln!(out, "  {k} = {v:.5}")?;
    }
    writeln!(
        out,
        "held-out RMS / noise: nominal {:.2}, best candidate {}",
        c.heldout_rms_normalized_before,
        c.candidates.first().map_or("-".into(), |f| format!(
            "{} {:.2}",
            f.effect.as_str(),
            f.heldout_rms_normalized
        ))
    )?;
    for d in &c.diagnosis {
        writeln!(out, "  {d}")?;
    }
    for p in [&a.json, &a.report, &a.out_actuator].into_iter().flatten() {
        writeln!(out, "wrote {}", p.display())?;
    }
    for p in &plot_names {
        writeln!(out, "wrote {p}")?;
    }
    Ok(())
}

fn figure(c: &Calibration, samples: &[RigSample], by_time: bool, dir: &Path) -> Figure {
    let names = [
        ("axial stretch", "residual [-]"),
        ("radial stretch", "residual [-]"),
        ("twist", "residual [rad/m]"),
    ];
    let panels = names
        .iter()
        .enumerate()
        .map(|(k, (title, y))| {
            // One point per hold (the mean over samples with one command): the raw samples'
            // noise would hide the residual's structure.
            let series = |label: &str, pred: &[Option<[f64; 3]>]| {
                let mut points = Vec::new();
                let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
                for (i, (s, p)) in samples.iter().zip(pred).enumerate() {
                    let m = [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m][k];
                    if let (Some(m), Some(p)) = (m, p) {
                        sx += if by_time {
                            s.time_s
                        } else {
                            s.pressure_pa.unwrap_or(s.pressure_cmd_pa) / 1e3
                        };
                        sy += m - p[k];
                        n += 1;
                    }
                    let hold_ends = samples
                        .get(i + 1)
                        .is_none_or(|q| (q.pressure_cmd_pa - s.pressure_cmd_pa).abs() > 1.0);
                    if hold_ends && n > 0 {
                        points.push((sx / n as f64, sy / n as f64));
                        (sx, sy, n) = (0.0, 0.0, 0);
                    }
                }
                Series {
                    label: label.to_string(),
                    points,
                    color: None,
                }
            };
            Panel {
                title: (*title).to_string(),
                x_label: if by_time {
                    "time [s]".into()
                } else {
                    "measured pressure [kPa]".into()
                },
                y_label: (*y).to_string(),
                series: vec![
                    series("before (nominal)", &c.before),
                    series(
                        &format!("after ({})", c.report.identified_effect.as_str()),
                        &c.after,
                    ),
                ],
                markers: true,
                vertical_lines: Vec::new(),
                x_range: None,
            }
        })
        .collect();
    Figure {
        title: format!(
            "{}: residual against {}",
            dir.display(),
            if by_time { "time" } else { "pressure" }
        ),
        panels,
        columns: 3,
        panel_size_px: (520, 420),
        legend_title: Some("model".into()),
    }
}
