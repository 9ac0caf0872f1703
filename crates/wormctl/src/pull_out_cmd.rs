//! `wormctl sim pull-out`: an anchor's grip measured on the simulated plant (the tether
//! pulled with a rising force until the anchor slides) beside the model's holding force
//! at the same cavity pressure.

use crate::error::{bad_input, run_failed};
use crate::output::{AtomicOutput, check_outputs};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use softworm_control::Role;
use softworm_sim::{PullOut, PullOutError, check_pull_out, pull_out, pull_out_pressures};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Most pressures one call may test (each is up to 10 s of settle and 600 s of ramp).
const MAX_PRESSURES: usize = 50;

/// Which anchor is pulled out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AnchorArg {
    /// The rear anchor (segment 1).
    Rear,
    /// The front anchor (segment 3).
    Front,
}

impl AnchorArg {
    fn role(self) -> Role {
        match self {
            AnchorArg::Rear => Role::RearAnchor,
            AnchorArg::Front => Role::FrontAnchor,
        }
    }
}

/// Arguments of `wormctl sim pull-out`.
#[derive(Debug, Args)]
pub struct PullOutArgs {
    /// Scenario file (`worm.toml`); default: the built-in worm and tube. Its
    /// `[plant_truth]` is the plant's; the model is the controller's belief.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The anchor filled and pulled out; every other segment is vented.
    #[arg(long, value_enum, default_value = "rear")]
    pub anchor: AnchorArg,
    /// Anchor pressures (kPa), comma-separated or repeated, at most 50; each at most the
    /// segment's limit and the supply. Default: 10 kPa below the model's contact onset, the onset,
    /// then every 10 kPa to the anchor's limit.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub pressure_kpa: Vec<f64>,
    /// How fast the pull rises (N/s), 0.01 to 100, and fast enough to reach the ramp's
    /// ceiling (twice the model's hold at the limit, plus 1 N) within 600 s simulated.
    #[arg(long, default_value_t = 2.0)]
    pub rate_n_per_s: f64,
    /// Write the rows as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the rows as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// An error of the library as the command line reports it: a request the user can fix is
/// bad input (exit 2).
fn reported(e: PullOutError) -> anyhow::Error {
    bad_input(e.to_string())
}

/// Runs `wormctl sim pull-out`.
pub fn run(a: PullOutArgs) -> Result<()> {
    let outputs: Vec<(&str, &Path)> = [("--json", &a.json), ("--csv", &a.csv)]
        .into_iter()
        .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
        .collect();
    let (mut sc, inputs) = crate::scenario_file::load_scenario_with_inputs(a.config.as_deref())?;
    let inputs: Vec<&Path> = inputs.iter().map(|p| p.as_path()).collect();
    check_outputs(&outputs, &inputs)?;
    if a.pressure_kpa.len() > MAX_PRESSURES {
        return Err(bad_input(format!(
            "--pressure-kpa: at most {MAX_PRESSURES} pressures, got {}",
            a.pressure_kpa.len()
        )));
    }
    sc.sync_gait_with_route();
    let role = a.anchor.role();
    let pressures_pa: Vec<f64> = if a.pressure_kpa.is_empty() {
        pull_out_pressures(&sc, role).map_err(reported)?
    } else {
        a.pressure_kpa.iter().map(|kpa| kpa * 1e3).collect()
    };
    // Every request is checked before any is run.
    for &p in &pressures_pa {
        check_pull_out(&sc, role, p, a.rate_n_per_s).map_err(|e| match e {
            PullOutError::Pressure { .. } => bad_input(format!("--pressure-kpa: {e}")),
            PullOutError::Rate { .. } => bad_input(format!("--rate-n-per-s: {e}")),
            e => reported(e),
        })?;
    }
    let rows: Vec<(f64, Result<PullOut, PullOutError>)> = pressures_pa
        .iter()
        .map(|&p| (p, pull_out(&sc, role, p, a.rate_n_per_s)))
        .collect();
    let m = sc.plant.mechanics;

    let mut o = std::io::stdout().lock();
    let onset = rows
        .iter()
        .find_map(|(_, r)| r.as_ref().ok().and_then(|r| r.contact_onset_pa));
    writeln!(
        o,
        "pull-out of the {} (friction {}, the pull rising {} N/s; the model's contact onset {})",
        role.name(),
        m.static_friction,
        a.rate_n_per_s,
        onset.map_or("not reached".to_string(), |p| format!("{:.2} kPa", p / 1e3))
    )?;
    writeln!(
        o,
        "  {:>9} {:>11} {:>15} {:>19} {:>7}",
        "p [kPa]", "gauge [kPa]", "model hold [N]", "plant pull-out [N]", "ratio"
    )?;
    for (p, r) in &rows {
        match r {
            Ok(r) => writeln!(
                o,
                "  {:>9.2} {:>11} {:>15.3} {:>19.3} {:>7}",
                r.cavity_pa / 1e3,
                r.gauge_pa
                    .map_or("-".to_string(), |g| format!("{:.2}", g / 1e3)),
                r.model_hold_n,
                r.pull_out_n,
                r.ratio.map_or("-".to_string(), |x| format!("{x:.3}"))
            )?,
            Err(e) => writeln!(
                o,
                "  {:>9.2} {:>11} {:>15} {:>19}  ({e})",
                p / 1e3,
                "-",
                "-",
                "-"
            )?,
        }
    }
    writeln!(
        o,
        "  p: the anchor's cavity when it slid, where the model is read; the plant's pull also \
         drags\n  every segment that does not touch the tube ({:.3} N each), which the model's \
         hold leaves out",
        m.segment_drag_n
    )?;
    let failures: Vec<String> = rows
        .iter()
        .filter_map(|(p, r)| r.as_ref().err().map(|e| format!("{:.1} kPa: {e}", p / 1e3)))
        .collect();

    if let Some(path) = &a.json {
        let v = serde_json::json!({
            "anchor": role.name(),
            "rate_n_per_s": a.rate_n_per_s,
            "friction_coefficient": m.static_friction,
            "segment_drag_n": m.segment_drag_n,
            "rows": rows.iter().map(|(p, r)| match r {
                Ok(r) => serde_json::to_value(r).unwrap_or_default(),
                Err(e) => serde_json::json!({ "setpoint_pa": p, "error": e.to_string() }),
            }).collect::<Vec<_>>(),
        });
        let text = serde_json::to_string_pretty(&v).context("serialising the rows")?;
        AtomicOutput::write_all_and_commit(path, (text + "\n").as_bytes())?;
        writeln!(o, "wrote {}", path.display())?;
    }
    if let Some(path) = &a.csv {
        let mut w = AtomicOutput::create(path)?;
        writeln!(
            w,
            "anchor,setpoint_kpa,cavity_kpa,gauge_kpa,model_normal_force_n,model_hold_n,\
             plant_normal_force_n,pull_out_n,ratio,model_hold_at_gauge_n,slips,error"
        )?;
        let opt = |x: Option<f64>| x.map_or(String::new(), |x| x.to_string());
        for (p, r) in &rows {
            match r {
                Ok(r) => writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{},{},{},",
                    r.anchor,
                    r.setpoint_pa / 1e3,
                    r.cavity_pa / 1e3,
                    opt(r.gauge_pa.map(|g| g / 1e3)),
                    r.model_normal_force_n,
                    r.model_hold_n,
                    r.plant_normal_force_n,
                    r.pull_out_n,
                    opt(r.ratio),
                    opt(r.model_hold_at_gauge_n),
                    r.slips
                )?,
                Err(e) => writeln!(
                    w,
                    "{},{},,,,,,,,,,\"{}\"",
                    role.name(),
                    p / 1e3,
                    e.to_string().replace('"', "'")
                )?,
            }
        }
        w.commit()?;
        writeln!(o, "wrote {}", path.display())?;
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(run_failed(format!(
            "no pull-out at {}",
            failures.join("; ")
        )))
    }
}
