//! `wormctl model compare`: the nominal model against measured rig data.
//!
//! The first step of closing the loop with data: the declared actuator, solved at each
//! sample's pressure, against what the rig measured; per output the RMS residual
//! (measured minus model), the bias and the largest miss. This is the "before" of a calibration, with no effect added.

use super::{create_output, fixed};
use crate::error::{bad_input, no_result};
use crate::output::{
    AtomicOutput, MAX_SAMPLES_BYTES, MAX_TEXT_INPUT_BYTES, check_outputs, read_input,
};
use crate::plot::{self, Figure, Panel, Series};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use softworm_formats::{RigSample, parse_rig_data};
use softworm_model::{Actuator, Numerics, Response, SolveError};
use std::io::Write;
use std::path::PathBuf;

/// Which pressure the model is solved at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PressureSource {
    /// The measured manifold pressure (`pressure_kpa`), the commanded one where it is empty.
    Measured,
    /// The commanded pressure (`pressure_cmd_kpa`).
    Commanded,
}

/// Arguments of `wormctl model compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Rig-data folder: `actuator.toml` and `samples.csv` (docs/formats.md section 2).
    /// Limits: actuator.toml 1 MiB, samples.csv 64 MiB and 500,000 rows.
    #[arg(long, value_name = "DIR")]
    rig_data: PathBuf,
    /// The pressure the model is solved at.
    #[arg(long, value_enum, default_value = "measured")]
    pressure: PressureSource,
    /// Write per-sample measured, model and residual values as CSV.
    #[arg(long, value_name = "OUT.csv")]
    csv: Option<PathBuf>,
    /// Plot measured and model outputs against pressure (PNG).
    #[arg(long, value_name = "OUT.png")]
    plot: Option<PathBuf>,
    /// Write the summary (RMS, bias, largest residual per output) as JSON.
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
}

/// The three outputs the rig measures.
const OUTPUTS: [&str; 3] = ["axial_stretch", "radial_stretch", "twist_rad_per_m"];

fn measured(s: &RigSample, k: usize) -> Option<f64> {
    [s.axial_stretch, s.radial_stretch, s.twist_rad_per_m][k]
}

fn modelled(r: &Response, k: usize) -> f64 {
    [r.axial_stretch, r.radial_stretch, r.twist_rad_per_m][k]
}

/// Residual statistics of one output.
#[derive(Clone, Copy, Debug, Default)]
struct Stats {
    n: usize,
    sum: f64,
    sum_sq: f64,
    max_abs: f64,
}

impl Stats {
    fn add(&mut self, r: f64) {
        self.n += 1;
        self.sum += r;
        self.sum_sq += r * r;
        self.max_abs = self.max_abs.max(r.abs());
    }
    fn rms(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.sum_sq / self.n as f64).sqrt())
    }
    fn bias(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

/// Runs the comparison.
pub fn run(a: CompareArgs) -> Result<()> {
    let actuator_path = a.rig_data.join("actuator.toml");
    let samples_path = a.rig_data.join("samples.csv");
    let outputs: Vec<(&str, &std::path::Path)> =
        [("--csv", &a.csv), ("--plot", &a.plot), ("--json", &a.json)]
            .into_iter()
            .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
            .collect();
    check_outputs(&outputs, &[&actuator_path, &samples_path])?;
    let read = |name: &str| {
        let p = a.rig_data.join(name);
        read_input(
            &p,
            if name == "samples.csv" {
                MAX_SAMPLES_BYTES
            } else {
                MAX_TEXT_INPUT_BYTES
            },
            "",
        )
    };
    let data = parse_rig_data(&read("actuator.toml")?, &read("samples.csv")?)
        .map_err(|e| bad_input(format!("{}: {e}", a.rig_data.display())))?;
    for w in &data.actuator.warnings {
        eprintln!("warning: actuator.toml: {w}");
    }
    if a.plot.is_some() {
        plot::ensure_font()?;
    }
    let csv_out = a.csv.as_deref().map(create_output).transpose()?;
    let actuator = Actuator::new(data.actuator.params.clone(), Numerics::default())
        .map_err(|e| bad_input(format!("actuator.toml: the model rejects it: {e}")))?;

    // Solve at every sample's pressure along one ascending path (continuation), then map
    // back to sample order.
    let pressure_of = |s: &RigSample| match a.pressure {
        PressureSource::Measured => s.pressure_pa.unwrap_or(s.pressure_cmd_pa),
        PressureSource::Commanded => s.pressure_cmd_pa,
    };
    // The measured pressures as measured: what goes into the CSV and plot.
    let pressures: Vec<f64> = data.samples.iter().map(pressure_of).collect();
    // The model is for inflation: a slightly negative reading (sensor noise at rest) is
    // solved at 0, but counted and reported; a gauge reading below vacuum no sensor can
    // give, so it is counted separately (the value itself is kept in every output).
    let gauge = super::GaugeReadings::count(pressures.iter().copied());
    let (below_zero, below_vacuum) = (gauge.below_zero, gauge.below_vacuum);
    let solve_pressures: Vec<f64> = pressures.iter().map(|p| p.max(0.0)).collect();
    let mut order: Vec<usize> = (0..pressures.len()).collect();
    order.sort_by(|&i, &j| solve_pressures[i].total_cmp(&solve_pressures[j]));
    // Along the ascending path, keeping only the three outputs per sample: a full
    // `Response` is kilobytes, so a long recording would need gigabytes (issue 11). The
    // loop is `Actuator::sweep_into`'s continuation: each solve starts from the previous
    // equilibrium, and above a stability limit there is none.
    let mut modelled_out: Vec<Option<[f64; 3]>> = vec![None; pressures.len()];
    let mut state = actuator.rest_state();
    let mut limit_pa: Option<f64> = None;
    for &i in &order {
        let p = solve_pressures[i];
        if limit_pa.is_some_and(|l| p > l) {
            continue;
        }
        match actuator.solve_from(&state, p) {
            Ok(r) => {
                modelled_out[i] = Some([0, 1, 2].map(|k| modelled(&r, k)));
                state = r.state;
            }
            Err(SolveError::Unstable {
                last_stable_pressure_pa,
                ..
            }) => limit_pa = Some(last_stable_pressure_pa),
            Err(_) => {}
        }
    }

    let mut stats = [Stats::default(); 3];
    let mut no_equilibrium = 0usize;
    let mut rows = Vec::with_capacity(pressures.len());
    for (s, r) in data.samples.iter().zip(&modelled_out) {
        if r.is_none() {
            no_equilibrium += 1;
        }
        let mut cells = [(None, None); 3];
        for (k, cell) in cells.iter_mut().enumerate() {
            let m = measured(s, k);
            let model = r.map(|r| r[k]);
            if let (Some(m), Some(model)) = (m, model) {
                stats[k].add(m - model);
            }
            *cell = (m, model);
        }
        rows.push(cells);
    }
    drop(modelled_out);

    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{} samples from {} ({} pressure); nominal model: {}",
        data.samples.len(),
        a.rig_data.display(),
        match a.pressure {
            PressureSource::Measured => "measured",
            PressureSource::Commanded => "commanded",
        },
        data.actuator.file.name.as_deref().map_or(
            "the declared actuator".to_owned(),
            softworm_formats::limits::printable
        )
    )?;
    writeln!(out, "residual = measured - model")?;
    writeln!(
        out,
        "{:<16} {:>8} {:>12} {:>12} {:>12}",
        "output", "samples", "rms", "bias", "max |res|"
    )?;
    for (k, st) in stats.iter().enumerate() {
        let show = |v: Option<f64>| v.map_or("-".to_string(), |v| fixed(v, 6));
        writeln!(
            out,
            "{:<16} {:>8} {:>12} {:>12} {:>12}",
            OUTPUTS[k],
            st.n,
            show(st.rms()),
            show(st.bias()),
            show((st.n > 0).then_some(st.max_abs))
        )?;
    }
    if below_zero > 0 {
        writeln!(
            out,
            "{below_zero} samples with a pressure below 0 kPa gauge (solved at 0; kept as measured in the outputs)"
        )?;
    }
    if let Some(w) = gauge.vacuum_warning() {
        eprintln!("warning: {w}");
    }
    if stats
        .iter()
        .any(|s| s.rms().is_some_and(|v| !v.is_finite()))
    {
        return Err(bad_input(format!(
            "{}: the residuals are not finite (a measured value too large to square); nothing written",
            samples_path.display()
        )));
    }
    if no_equilibrium > 0 {
        writeln!(
            out,
            "{no_equilibrium} samples at pressures where the model has no stable equilibrium (left out)"
        )?;
    }

    if stats.iter().all(|s| s.n == 0) {
        // Nothing measured could be compared: no result, and no file that looks like one.
        return Err(no_result(format!(
            "no sample of {} has both a measured output and a model equilibrium; nothing written",
            samples_path.display()
        )));
    }
    if let (Some(path), Some(mut w)) = (&a.csv, csv_out) {
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
        (|| -> std::io::Result<()> {
            writeln!(
                w,
                "time_s,pressure_kpa,{}",
                OUTPUTS
                    .iter()
                    .map(|o| format!("{o}_measured,{o}_model,{o}_residual"))
                    .collect::<Vec<_>>()
                    .join(",")
            )?;
            for ((s, p), cells) in data.samples.iter().zip(&pressures).zip(&rows) {
                write!(w, "{},{}", s.time_s, p / 1e3)?;
                for (m, model) in cells {
                    let res = m.zip(*model).map(|(m, model)| m - model);
                    write!(w, ",{},{},{}", opt(*m), opt(*model), opt(res))?;
                }
                writeln!(w)?;
            }
            w.flush()
        })()
        .with_context(|| format!("cannot write {}", path.display()))?;
        w.commit()?;
        writeln!(out, "wrote {}", path.display())?;
    }
    if let Some(path) = &a.json {
        let per = |f: &dyn Fn(&Stats) -> Option<f64>| {
            serde_json::Value::Object(
                OUTPUTS
                    .iter()
                    .zip(&stats)
                    .map(|(o, s)| (o.to_string(), f(s).into()))
                    .collect(),
            )
        };
        let v = serde_json::json!({
            "samples": data.samples.len(),
            "pressure_source": format!("{:?}", a.pressure).to_lowercase(),
            "rms": per(&|s| s.rms()),
            "bias": per(&|s| s.bias()),
            "max_abs": per(&|s| (s.n > 0).then_some(s.max_abs)),
            "samples_without_equilibrium": no_equilibrium,
            "samples_below_zero_gauge": below_zero,
            "samples_below_vacuum": below_vacuum,
        });
        AtomicOutput::write_all_and_commit(
            path,
            (serde_json::to_string_pretty(&v)? + "\n").as_bytes(),
        )?;
        writeln!(out, "wrote {}", path.display())?;
    }
    if let Some(path) = &a.plot {
        let panel = |k: usize, title: &str, y_label: &str| {
            let points = |which: usize| -> Vec<(f64, f64)> {
                pressures
                    .iter()
                    .zip(&rows)
                    .filter_map(|(p, c)| {
                        let v = if which == 0 { c[k].0 } else { c[k].1 };
                        v.map(|v| (p / 1e3, v))
                    })
                    .collect()
            };
            let mut model = points(1);
            model.sort_by(|a, b| a.0.total_cmp(&b.0));
            Panel {
                title: title.to_owned(),
                x_label: "pressure [kPa]".to_owned(),
                y_label: y_label.to_owned(),
                series: vec![
                    Series {
                        label: "measured".to_owned(),
                        points: points(0),
                        color: None,
                    },
                    Series {
                        label: "nominal model".to_owned(),
                        points: model,
                        color: None,
                    },
                ],
                markers: true,
                vertical_lines: Vec::new(),
                x_range: None,
            }
        };
        let fig = Figure {
            title: format!("{}: rig data vs nominal model", a.rig_data.display()),
            panels: vec![
                panel(0, "axial stretch", "λz = l/L [-]"),
                panel(1, "radial stretch", "b/B [-]"),
                panel(2, "twist", "twist [rad/m]"),
            ],
            columns: 3,
            panel_size_px: (520, 420),
            legend_title: Some("rig data".to_owned()),
        };
        plot::render_png(&fig, path)?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(())
}
