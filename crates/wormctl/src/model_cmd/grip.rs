//! `wormctl model grip`: how hard an anchor holds in its tube at a pressure, and the
//! pressure at which it holds a load.

use super::load_actuator;
use crate::error::bad_input;
use crate::output::AtomicOutput;
use anyhow::{Context, Result};
use clap::Args;
use softworm_model::{Actuator, Characteristic, Numerics, Target, Tube};
use std::io::Write;
use std::path::PathBuf;

/// Most pressures one call may ask for.
const MAX_PRESSURES: usize = 1000;

/// Arguments of `wormctl model grip`.
#[derive(Debug, Args)]
pub struct GripArgs {
    /// The anchor (an actuator description). Default: the default worm's rear anchor
    /// (`config/actuators/worm-rear-anchor.toml`) in the default 13 mm tube.
    #[arg(long)]
    actuator: Option<PathBuf>,
    /// Tube inner diameter (mm); overrides the file's `[tube]`.
    #[arg(long, value_name = "MM")]
    tube_mm: Option<f64>,
    /// Pressures to report (kPa), comma-separated or repeated. Default: contact onset and
    /// every 10 kPa above it to --max-kpa.
    #[arg(long, value_delimiter = ',')]
    pressure_kpa: Vec<f64>,
    /// Highest pressure the model is solved to (kPa).
    #[arg(long, default_value_t = 150.0)]
    max_kpa: f64,
    /// Static friction coefficient between anchor and tube.
    #[arg(long, default_value_t = 0.6)]
    friction: f64,
    /// Safety factor the friction coefficient is divided by for the "holds safely" column
    /// and for --hold-n.
    #[arg(long, default_value_t = 1.5)]
    safety: f64,
    /// Also give the lowest pressure at which the anchor holds this load (N) with the
    /// friction divided by the safety factor.
    #[arg(long, value_name = "N")]
    hold_n: Option<f64>,
    /// Write the answer as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

const DEFAULT_ANCHOR: &str = include_str!("../../../../config/actuators/worm-rear-anchor.toml");

/// Runs `wormctl model grip`.
pub fn run(a: GripArgs) -> Result<()> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(bad_input(format!(
                "--{name} must be a positive number, got {v}"
            )))
        }
    };
    positive("max-kpa", a.max_kpa)?;
    positive("friction", a.friction)?;
    if !(a.safety.is_finite() && a.safety >= 1.0) {
        return Err(bad_input(format!(
            "--safety must be >= 1, got {}",
            a.safety
        )));
    }
    if a.max_kpa > 1000.0 {
        return Err(bad_input(format!(
            "--max-kpa {} is above the 1000 kPa any command here accepts",
            a.max_kpa
        )));
    }
    if a.pressure_kpa.len() > MAX_PRESSURES {
        return Err(bad_input(format!(
            "--pressure-kpa: at most {MAX_PRESSURES} pressures, got {}",
            a.pressure_kpa.len()
        )));
    }
    for &p in &a.pressure_kpa {
        if !(p.is_finite() && (0.0..=a.max_kpa).contains(&p)) {
            return Err(bad_input(format!(
                "--pressure-kpa {p}: must be within 0 to --max-kpa ({} kPa)",
                a.max_kpa
            )));
        }
    }
    if let Some(n) = a.hold_n {
        positive("hold-n", n)?;
    }
    let (name, mut params) = match &a.actuator {
        Some(p) => (p.display().to_string(), load_actuator(p)?.params),
        None => {
            let mut p = softworm_formats::parse_actuator(DEFAULT_ANCHOR)
                .expect("the bundled anchor parses")
                .params;
            p.tube.get_or_insert(Tube {
                inner_radius_m: 6.5e-3,
            });
            ("the default rear anchor".to_string(), p)
        }
    };
    if let Some(d) = a.tube_mm {
        positive("tube-mm", d)?;
        params.tube = Some(Tube {
            inner_radius_m: d / 2e3,
        });
    }
    let Some(tube) = params.tube else {
        return Err(bad_input(format!(
            "{name}: no [tube] to grip; give --tube-mm"
        )));
    };
    let act = Actuator::new(params.clone(), Numerics::default())
        .map_err(|e| bad_input(format!("{name}: {e}")))?;
    let c = Characteristic::new(act, a.max_kpa * 1e3)
        .map_err(|e| bad_input(format!("{name}: the model cannot be solved: {e}")))?;
    let onset_pa = c.contact_onset_pa();
    let top_pa = c.table().last().map_or(0.0, |r| r.pressure_pa);
    let pressures: Vec<f64> = if a.pressure_kpa.is_empty() {
        let start = onset_pa.map_or(0.0, |p| p / 1e3);
        let mut v = vec![start];
        let mut p = (start / 10.0).floor() * 10.0 + 10.0;
        while p <= a.max_kpa + 1e-9 && v.len() < MAX_PRESSURES {
            v.push(p);
            p += 10.0;
        }
        v
    } else {
        a.pressure_kpa.clone()
    };
    let derated = a.friction / a.safety;
    let mut rows = Vec::with_capacity(pressures.len());
    for &kpa in &pressures {
        let p = kpa * 1e3;
        let r = if p <= top_pa { c.interpolate(p) } else { None };
        rows.push((
            kpa,
            r.map(|r| (r.contact_normal_force_n, r.outer_diameter_m)),
        ));
    }
    let hold = a.hold_n.map(|n| {
        c.inverse(
            Target::AnchoringForceN {
                force_n: n,
                friction_coefficient: derated,
            },
            a.max_kpa * 1e3,
        )
    });

    let mut o = std::io::stdout().lock();
    writeln!(
        o,
        "{name} ({} ends) in a {:.2} mm tube, friction {} (/ {} = {:.3} safely): contact from {}",
        params.ends.name(),
        tube.inner_radius_m * 2e3,
        a.friction,
        a.safety,
        derated,
        onset_pa.map_or("never below --max-kpa".to_string(), |p| format!(
            "{:.2} kPa",
            p / 1e3
        ))
    )?;
    writeln!(
        o,
        "  {:>10} {:>14} {:>12} {:>17} {:>9}",
        "p [kPa]", "normal [N]", "holds [N]", "holds safely [N]", "OD [mm]"
    )?;
    for (kpa, r) in &rows {
        match r {
            Some((n, od)) => writeln!(
                o,
                "  {kpa:>10.2} {n:>14.3} {:>12.3} {:>17.3} {:>9.3}",
                a.friction * n,
                derated * n,
                od * 1e3
            )?,
            None => writeln!(
                o,
                "  {kpa:>10.2} {:>14} (beyond the stable branch, which ends at {:.1} kPa)",
                "-",
                top_pa / 1e3
            )?,
        }
    }
    let hold_json = match (&hold, a.hold_n) {
        (Some(Ok(r)), Some(n)) => {
            writeln!(
                o,
                "  holds {n} N (friction {derated:.3}) from {:.2} kPa",
                r.pressure_pa / 1e3
            )?;
            serde_json::json!({ "force_n": n, "pressure_kpa": r.pressure_pa / 1e3 })
        }
        (Some(Err(e)), Some(n)) => {
            writeln!(o, "  cannot hold {n} N below {} kPa: {e}", a.max_kpa)?;
            serde_json::json!({ "force_n": n, "error": e.to_string() })
        }
        _ => serde_json::Value::Null,
    };
    // No answer to --hold-n is no result (exit 4): nothing is written.
    if let Some(Err(_)) = hold {
        return Err(crate::error::no_result(format!(
            "the anchor cannot hold {} N below {} kPa",
            a.hold_n.unwrap_or_default(),
            a.max_kpa
        )));
    }
    if let Some(p) = &a.json {
        let v = serde_json::json!({
            "actuator": name,
            "tube_mm": tube.inner_radius_m * 2e3,
            "friction": a.friction,
            "safety": a.safety,
            "contact_onset_kpa": onset_pa.map(|p| p / 1e3),
            "rows": rows.iter().map(|(kpa, r)| match r {
                Some((n, od)) => serde_json::json!({
                    "pressure_kpa": kpa,
                    "normal_force_n": n,
                    "holding_force_n": a.friction * n,
                    "holding_force_safe_n": derated * n,
                    "outer_diameter_mm": od * 1e3,
                }),
                None => serde_json::json!({ "pressure_kpa": kpa, "error": "beyond the stable branch" }),
            }).collect::<Vec<_>>(),
            "hold": hold_json,
        });
        let text = serde_json::to_string_pretty(&v).context("serialising the answer")?;
        AtomicOutput::write_all_and_commit(p, (text + "\n").as_bytes())?;
        writeln!(o, "wrote {}", p.display())?;
    }
    Ok(())
}
