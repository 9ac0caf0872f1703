//! `wormctl calibrate SOURCE`: find the effect the nominal model lacks in a rig-data folder or
//! a recording (one `.mcap`, or a folder of a daemon's rotated files; read by
//! [`crate::calibrate_source`]), fit it, report the error before and after
//! (`softworm-calibrate` does the analysis; this file shows progress and writes the outputs).
//!
//! Every output is checked before any work and written only after the whole analysis
//! succeeded and every number of it is finite, each through [`AtomicOutput`], so a failed
//! run leaves no report that looks whole.

use crate::calibrate_source::{self, Source, SourceKind};
use crate::error::bad_input;
use crate::model_cmd::GaugeReadings;
use crate::output::{AtomicOutput, check_outputs};
use crate::plot::{self, Figure, Panel, Series};
use anyhow::{Context, Result};
use clap::Args;
use softworm_calibrate::{Calibration, MEMBERS, Stage, calibrate, markdown};
use softworm_formats::{
    ActuatorWarning, CalibrationReport, EffectsSection, ReportError, RigSample, SamplesCsvWriter,
    to_toml,
};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `wormctl calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// A rig-data folder (`actuator.toml` and `samples.csv`, docs/formats.md section 2), an
    /// MCAP recording (`wormctl drive --mcap`), or a folder of `.mcap` files (a daemon's
    /// rotated recording, read in name order; an unfinished file is read as `wormctl
    /// recover` would; files of other recordings are refused). A recording's samples are
    /// held to the rules of `samples.csv`; pressures beyond 10000 kPa are refused.
    #[arg(value_name = "SOURCE")]
    dir: PathBuf,
    /// The recorded segment to calibrate (its name in `worm.toml`, or its ROS form);
    /// needed when the recording has several.
    #[arg(long, value_name = "NAME")]
    segment: Option<String>,
    /// Use this actuator description as the declared one instead of the source's.
    #[arg(long, value_name = "FILE.toml")]
    actuator: Option<PathBuf>,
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
    /// Analyse only the samples at least this long after the command last changed (s): the
    /// settled end of each hold, as a static rig reads it; leaves out the transients, where
    /// a supply line's lag shows. Default 0: every sample.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    settle_s: f64,
    /// Also write the data read (all of it, `--settle-s` not applied) as a rig-data folder (`actuator.toml`, `samples.csv`),
    /// e.g. a recording's segment for other tools; the folder is created if missing.
    #[arg(long, value_name = "DIR")]
    export_rig_data: Option<PathBuf>,
}

const PLOT_NAMES: [(&str, bool); 2] = [
    ("residual-vs-pressure.png", false),
    ("residual-vs-time.png", true),
];

/// Runs the calibration.
pub fn run(a: CalibrateArgs) -> Result<()> {
    // Every output, checked against each other and the inputs before any work. Files in
    // folders that do not exist yet (--plots, --export-rig-data) are checked once the
    // folder's parent is known to exist.
    let inputs = calibrate_source::input_files(&a.dir, a.actuator.as_deref());
    let input_refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    let mut outputs: Vec<(&str, PathBuf)> = Vec::new();
    for (flag, p) in [
        ("--json", &a.json),
        ("--report", &a.report),
        ("--out-actuator", &a.out_actuator),
    ] {
        if let Some(p) = p {
            outputs.push((flag, p.clone()));
        }
    }
    for (flag, dir, names) in [
        (
            "--plots",
            &a.plots,
            PLOT_NAMES.iter().map(|n| n.0).collect::<Vec<_>>(),
        ),
        (
            "--export-rig-data",
            &a.export_rig_data,
            vec!["actuator.toml", "samples.csv"],
        ),
    ] {
        if let Some(d) = dir {
            check_folder(flag, d)?;
            if d.is_dir() {
                outputs.extend(names.iter().map(|n| (flag, d.join(n))));
            }
        }
    }
    let out_refs: Vec<(&str, &Path)> = outputs.iter().map(|(f, p)| (*f, p.as_path())).collect();
    check_outputs(&out_refs, &input_refs)?;

    if !(a.settle_s.is_finite() && (0.0..=600.0).contains(&a.settle_s)) {
        return Err(bad_input(format!(
            "--settle-s must be 0 to 600 s, got {}",
            a.settle_s
        )));
    }
    let src = calibrate_source::load(&a.dir, a.segment.as_deref(), a.actuator.as_deref())?;
    let samples = if a.settle_s > 0.0 {
        calibrate_source::settled(&src.samples, a.settle_s)
    } else {
        src.samples.clone()
    };
    // An unknown key is most likely a typo that would silently change what is analysed.
    if let Some(w) = src
        .actuator
        .warnings
        .iter()
        .find(|w| matches!(w, ActuatorWarning::UnknownKey { .. }))
    {
        return Err(bad_input(format!(
            "{}: {w} (fix or remove the key)",
            src.actuator_origin
        )));
    }
    for w in &src.actuator.warnings {
        eprintln!("warning: {}: {w}", src.actuator_origin);
    }
    for c in &src.extra_columns {
        eprintln!("warning: samples.csv: extra column `{c}` not read");
    }
    for n in &src.notes {
        eprintln!("warning: {n}");
    }
    // As `model compare` warns for the same data: the gauge where read, else the command.
    let gauge = GaugeReadings::count(
        src.samples
            .iter()
            .map(|s| s.pressure_pa.unwrap_or(s.pressure_cmd_pa)),
    );
    if let Some(w) = gauge.vacuum_warning() {
        eprintln!("warning: {w}");
    }
    if a.plots.is_some() {
        plot::ensure_font()?;
    }
    let label = source_label(&a.dir, &src);
    // The nominal residual, every single effect, then models of several (as many as found).
    let bar = indicatif::ProgressBar::new(1 + MEMBERS.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut first = true;
    let c = calibrate(&src.actuator.params, &samples, &mut |stage| {
        if !first {
            bar.inc(1);
            if bar.position() >= bar.length().unwrap_or(0) {
                bar.inc_length(1);
            }
        }
        first = false;
        bar.set_message(match stage {
            Stage::Nominal => "nominal residual".to_string(),
            Stage::Fitting(e) => format!("fitting {}", e.as_str()),
            Stage::Combining(n) => format!("fitting models of {n} effects"),
        });
    })
    .map_err(|e| bad_input(format!("{label}: {e}")))?;
    bar.finish_and_clear();
    // Every number of every output checked before any is built or written: a NaN or an
    // infinity is no answer (JSON cannot carry it; printed, it looks like one).
    let mut section = EffectsSection::from_effects(&c.effects).unwrap_or_default();
    section.identified = Some(c.report.identified_effect);
    let mut more = vec![(
        "the nominal held-out RMS / noise".to_string(),
        c.heldout_rms_normalized_before,
    )];
    if let Some(best) = c.candidates.first() {
        more.push((
            format!("{}'s held-out RMS / noise", best.label()),
            best.heldout_rms_normalized,
        ));
    }
    if samples.iter().any(|s| s.pressure_pa.is_some()) {
        more.push(("noise.pressure_pa".to_string(), c.noise.pressure_pa));
    }
    // The noise of an output the data never measured is no answer of the analysis.
    for (k, name) in ["axial_stretch", "radial_stretch", "twist_rad_per_m"]
        .iter()
        .enumerate()
    {
        let measured =
            |s: &RigSample| [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m][k].is_some();
        if samples.iter().any(measured) {
            more.push((format!("noise.{name}"), c.noise.outputs[k]));
        }
    }
    more.extend(
        effect_numbers(&section)
            .into_iter()
            .filter_map(|(k, v)| v.map(|v| (format!("the calibrated actuator's effects.{k}"), v))),
    );
    if let Some((what, value)) = first_non_finite(&c.report, &more) {
        return Err(bad_input(format!(
            "{label}: the analysis gave {what} = {value}, not a finite number (values in the data too large or too small to compute with: check the samples); nothing written"
        )));
    }

    // Build every output in memory (plots in their temporary files) first.
    let json = match &a.json {
        Some(_) => Some(c.report.to_json().context("the report")?),
        None => None,
    };
    let mut plots = Vec::new();
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (name, by_time) in PLOT_NAMES {
            let path = dir.join(name);
            let o = AtomicOutput::create(&path)?;
            plot::render_png(
                &figure(&c, &samples, by_time, &label),
                o.temp_path_for_writer(),
            )?;
            plots.push((o, path.display().to_string()));
        }
    }
    let plot_names: Vec<String> = plots.iter().map(|p| p.1.clone()).collect();
    let md = a
        .report
        .as_ref()
        .map(|_| markdown::render(&c, &label, &plot_names));
    let actuator = a.out_actuator.as_ref().map(|_| {
        let mut file = src.actuator.file.clone();
        file.effects = Some(section);
        format!(
            "# Calibrated by `wormctl calibrate {label}`: the declared actuator (its declared effects kept) plus the identified effects.\n{}",
            to_toml(&file)
        )
    });
    let export = match &a.export_rig_data {
        Some(_) => Some(rig_data_text(&src)?),
        None => None,
    };
    if let (Some(p), Some(j)) = (&a.json, &json) {
        AtomicOutput::write_all_and_commit(p, j.as_bytes())?;
    }
    if let (Some(p), Some(m)) = (&a.report, &md) {
        AtomicOutput::write_all_and_commit(p, m.as_bytes())?;
    }
    if let (Some(p), Some(t)) = (&a.out_actuator, &actuator) {
        AtomicOutput::write_all_and_commit(p, t.as_bytes())?;
    }
    for (o, _) in plots {
        o.commit()?;
    }
    if let (Some(d), Some((toml, csv))) = (&a.export_rig_data, &export) {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        AtomicOutput::write_all_and_commit(&d.join("actuator.toml"), toml.as_bytes())?;
        AtomicOutput::write_all_and_commit(&d.join("samples.csv"), csv)?;
    }

    let mut out = std::io::stdout().lock();
    let r = &c.report;
    writeln!(
        out,
        "{label}: identified effect `{}`",
        r.identified_effect.as_str()
    )?;
    if let Some(list) = &r.identified_effects
        && (list.len() > 1 || r.identified_effect == softworm_formats::Effect::Unexplained)
    {
        let names: Vec<&str> = list.iter().map(|e| e.effect.as_str()).collect();
        let what = if r.identified_effect == softworm_formats::Effect::Unexplained {
            "found, but not enough"
        } else {
            "effects, strongest first"
        };
        if !names.is_empty() {
            writeln!(out, "  {what}: {}", names.join(", "))?;
        }
    }
    for (k, v) in &r.parameters {
        writeln!(out, "  {k} = {v:.5}")?;
    }
    writeln!(
        out,
        "held-out RMS / noise: nominal {:.2}, best candidate {}",
        c.heldout_rms_normalized_before,
        c.candidates.first().map_or("-".into(), |f| format!(
            "{} {:.2}",
            f.label(),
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
    if let Some(d) = &a.export_rig_data {
        writeln!(out, "wrote {}", d.display())?;
    }
    Ok(())
}

/// The first number of a report (every one its JSON carries) or of `more` (named) that is
/// not finite.
fn first_non_finite(report: &CalibrationReport, more: &[(String, f64)]) -> Option<(String, f64)> {
    // The report's own check, so the list of its numbers lives in one place.
    if let Err(ReportError::NotFinite { what, value }) = report.to_json() {
        return Some((what, value));
    }
    more.iter().find(|(_, v)| !v.is_finite()).cloned()
}

/// The numbers of an `[effects]` table, by key.
fn effect_numbers(e: &EffectsSection) -> [(&'static str, Option<f64>); 11] {
    [
        ("sensor_offset_kpa", e.sensor_offset_kpa),
        ("sensor_gain", e.sensor_gain),
        ("fiber_angle_offset_deg", e.fiber_angle_offset_deg),
        ("gent_jm", e.gent_jm),
        ("modulus_drift_per_s", e.modulus_drift_per_s),
        ("modulus_scale", e.modulus_scale),
        ("relaxation_fraction", e.relaxation_fraction),
        ("relaxation_time_s", e.relaxation_time_s),
        ("lag_time_s", e.lag_time_s),
        ("leak_rate_per_s", e.leak_rate_per_s),
        ("fiber_slack_strain", e.fiber_slack_strain),
    ]
}

/// How the source is named in the report: the path, and for a recording the segment.
fn source_label(path: &Path, src: &Source) -> String {
    match (&src.kind, &src.segment) {
        (SourceKind::RigData, _) | (_, None) => path.display().to_string(),
        (SourceKind::Recording, Some(s)) => format!("{} [{s}]", path.display()),
        (SourceKind::Recordings(n), Some(s)) => {
            format!("{} ({n} files) [{s}]", path.display())
        }
    }
}

/// An output folder: an existing folder, or one whose parent exists (it is created when the
/// outputs are written).
fn check_folder(flag: &str, dir: &Path) -> Result<()> {
    if dir.exists() {
        if !dir.is_dir() {
            return Err(bad_input(format!(
                "{flag} {}: exists and is not a folder",
                dir.display()
            )));
        }
        return Ok(());
    }
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(bad_input(format!(
            "{flag} {}: the folder {} does not exist",
            dir.display(),
            parent.display()
        )));
    }
    Ok(())
}

/// The source as a rig-data folder: the declared actuator's TOML and `samples.csv`.
fn rig_data_text(src: &Source) -> Result<(String, Vec<u8>)> {
    let mut w = SamplesCsvWriter::new(Vec::new()).context("samples.csv")?;
    for s in &src.samples {
        w.write(s).context("samples.csv")?;
    }
    let csv = w.into_inner().context("samples.csv")?;
    Ok((to_toml(&src.actuator.file), csv))
}

fn figure(c: &Calibration, samples: &[RigSample], by_time: bool, label: &str) -> Figure {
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
            label,
            if by_time { "time" } else { "pressure" }
        ),
        panels,
        columns: 3,
        panel_size_px: (520, 420),
        legend_title: Some("model".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softworm_formats::Effect;

    #[test]
    fn a_non_finite_number_in_any_output_is_named() {
        let mut r = CalibrationReport::new(Effect::SensorOffset);
        r.parameters.insert("sensor_offset_kpa".into(), 2.0);
        r.rms_before.axial_stretch = Some(0.01);
        assert_eq!(
            first_non_finite(&r, &[("noise.pressure_pa".into(), 5.0)]),
            None
        );
        let more = [("noise.pressure_pa".to_string(), f64::NAN)];
        let (what, v) = first_non_finite(&r, &more).unwrap();
        assert_eq!(what, "noise.pressure_pa");
        assert!(v.is_nan());
        r.rms_before.axial_stretch = Some(f64::INFINITY);
        assert_eq!(
            first_non_finite(&r, &more),
            Some(("rms_before.axial_stretch".to_string(), f64::INFINITY))
        );
        let e = EffectsSection {
            lag_time_s: Some(f64::NEG_INFINITY),
            ..EffectsSection::default()
        };
        assert!(
            effect_numbers(&e)
                .iter()
                .any(|(k, v)| *k == "lag_time_s" && v.is_some_and(|v| !v.is_finite()))
        );
    }
}
