//! `wormctl model design`: search fiber angles for a wanted motion at one pressure.

use super::{create_output, fixed, load_actuator, parse_positive_kpa};
use crate::error::{bad_input, no_result, short_num};
use crate::output::check_outputs;
use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use softworm_model::design::{Bound, DesignQuery, Goal, Quantity, search};
use softworm_model::{ActuatorParams, Geometry, Numerics};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `wormctl model design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Actuator whose geometry, elastomer, fiber properties and tube the candidates share
    /// (its fiber angles are ignored). Default: the paper's characterisation tube.
    #[arg(long)]
    actuator: Option<PathBuf>,
    /// Number of fiber families per design: 1 or 2.
    #[arg(long, default_value_t = 2)]
    families: usize,
    /// Pressure at which designs are compared (kPa).
    #[arg(long, default_value = "62", value_parser = parse_positive_kpa)]
    pressure_kpa: f64,
    /// Quantity to maximise: axial-stretch, radial-stretch, radial-change, axial-change,
    /// twist, abs-twist.
    #[arg(long, conflicts_with = "minimize")]
    maximize: Option<String>,
    /// Quantity to minimise (same names as --maximize).
    #[arg(long)]
    minimize: Option<String>,
    /// Constraint, repeatable: `QUANTITY<=X`, `QUANTITY>=X` or `QUANTITY=LO..HI`,
    /// e.g. `radial-change<=0.02` for |b/B - 1| < 2 %.
    #[arg(long = "bound")]
    bounds: Vec<String>,
    /// Angle grid spacing (degrees). The grid may hold at most 200,000 designs (two
    /// families: a step of at least 0.2853 deg; one: 0.001 deg), or 20,000 for an actuator
    /// with plugged ends (two families: 0.9046 deg; one: 0.0091 deg).
    #[arg(long, default_value_t = 1.0)]
    step_deg: f64,
    /// How many designs to print.
    #[arg(long, default_value_t = 10)]
    top: usize,
    /// Also write the best designs as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Instead of the angle search, answer "how long must an anchor be to hold this force
    /// (N) below --pressure-kpa in this tube": the shortest segment like --actuator (its
    /// section, fibers, ends; the length is searched) whose friction at that pressure holds it.
    #[arg(long, value_name = "N", conflicts_with_all = ["maximize", "minimize"])]
    hold_n: Option<f64>,
    /// Friction coefficient for --hold-n (already divided by any safety factor: the
    /// default worm's 0.6 / 1.5 = 0.4).
    #[arg(long, default_value_t = 0.4, requires = "hold_n")]
    friction: f64,
    /// Tube inner diameter for --hold-n (mm), when the actuator file has no [tube].
    #[arg(long, value_name = "MM", requires = "hold_n")]
    tube_mm: Option<f64>,
    /// Longest anchor --hold-n searches (mm).
    #[arg(long, default_value_t = 120.0, requires = "hold_n")]
    max_length_mm: f64,
}

/// `--hold-n`: the shortest anchor that holds the force below the pressure.
fn run_anchor_length(a: &DesignArgs, force_n: f64) -> Result<()> {
    let Some(path) = &a.actuator else {
        return Err(bad_input(
            "--hold-n needs --actuator (the anchor's section, fibers and ends)",
        ));
    };
    let mut template = load_actuator(path)?.params;
    if let Some(d) = a.tube_mm {
        if !(d.is_finite() && d > 0.0) {
            return Err(bad_input(format!("--tube-mm must be positive, got {d}")));
        }
        template.tube = Some(softworm_model::Tube {
            inner_radius_m: d / 2e3,
        });
    }
    let Some(tube) = template.tube else {
        return Err(bad_input(format!(
            "{}: no [tube] to grip; give --tube-mm",
            path.display()
        )));
    };
    if !(a.max_length_mm.is_finite() && a.max_length_mm > 2.0) {
        return Err(bad_input("--max-length-mm must be above 2 mm"));
    }
    let t0 = Instant::now();
    let answer = softworm_model::design::anchor_length_for_hold(
        &template,
        Numerics::default(),
        force_n,
        a.friction,
        a.pressure_kpa * 1e3,
        (1e-3, a.max_length_mm / 1e3),
        0.05e-3,
    )
    .map_err(|e| bad_input(e.to_string()))?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "an anchor like {} ({} ends) must be at least {} mm long to hold {} N below {} kPa in a {} mm tube (friction {}):",
        path.display(),
        template.ends.name(),
        fixed(answer.length_m * 1e3, 2),
        fixed(force_n, 3),
        fixed(a.pressure_kpa, 1),
        fixed(tube.inner_radius_m * 2e3, 2),
        fixed(a.friction, 3)
    )?;
    writeln!(
        out,
        "  at that length and {} kPa: normal force {} N, holding {} N; first contact at {} kPa ({:.2} s)",
        fixed(a.pressure_kpa, 1),
        fixed(answer.normal_force_n, 3),
        fixed(answer.holding_force_n, 3),
        answer
            .first_contact_pa
            .map_or("-".to_owned(), |p| fixed(p / 1e3, 2)),
        t0.elapsed().as_secs_f64()
    )?;
    Ok(())
}

fn quantity(s: &str) -> Result<Quantity> {
    Quantity::parse(s.trim()).ok_or_else(|| {
        bad_input(format!(
            "unknown quantity {s:?} (known: {})",
            Quantity::NAMES.join(", ")
        ))
    })
}

/// Parses `q<=x`, `q>=x` or `q=lo..hi`.
fn parse_bound(s: &str) -> Result<Bound> {
    let num = |v: &str| -> Result<f64> {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad_input(format!("--bound {s:?}: {v:?} is not a finite number")))
    };
    if let Some((q, x)) = s.split_once("<=") {
        return Ok(Bound {
            quantity: quantity(q)?,
            min: f64::NEG_INFINITY,
            max: num(x)?,
        });
    }
    if let Some((q, x)) = s.split_once(">=") {
        return Ok(Bound {
            quantity: quantity(q)?,
            min: num(x)?,
            max: f64::INFINITY,
        });
    }
    if let Some((q, range)) = s.split_once('=')
        && let Some((lo, hi)) = range.split_once("..")
    {
        let (lo, hi) = (num(lo)?, num(hi)?);
        if lo > hi {
            return Err(bad_input(format!("--bound {s:?}: empty range")));
        }
        return Ok(Bound {
            quantity: quantity(q)?,
            min: lo,
            max: hi,
        });
    }
    Err(bad_input(format!(
        "--bound {s:?}: write QUANTITY<=X, QUANTITY>=X or QUANTITY=LO..HI"
    )))
}

/// Runs the search and prints the best designs.
pub fn run(a: DesignArgs) -> Result<()> {
    if let Some(force_n) = a.hold_n {
        if !(force_n.is_finite() && force_n > 0.0) {
            return Err(bad_input(format!(
                "--hold-n must be positive, got {force_n}"
            )));
        }
        return run_anchor_length(&a, force_n);
    }
    let goal = match (&a.maximize, &a.minimize) {
        (Some(q), None) => Goal::Maximize(quantity(q)?),
        (None, Some(q)) => Goal::Minimize(quantity(q)?),
        _ => return Err(bad_input("give exactly one of --maximize or --minimize")),
    };
    if a.families != 1 && a.families != 2 {
        return Err(bad_input(format!(
            "--families must be 1 or 2, got {}",
            a.families
        )));
    }
    if !(a.step_deg.is_finite() && a.step_deg > 0.0 && a.step_deg <= 90.0) {
        return Err(bad_input(format!(
            "--step-deg must be in (0, 90], got {}",
            short_num(a.step_deg)
        )));
    }
    if a.top == 0 || a.top > 10_000 {
        return Err(bad_input("--top must be between 1 and 10000"));
    }
    if let Some(csv) = &a.csv {
        let inputs: Vec<&std::path::Path> = a.actuator.as_deref().into_iter().collect();
        check_outputs(&[("--csv", csv)], &inputs)?;
    }
    let bounds = a
        .bounds
        .iter()
        .map(|b| parse_bound(b))
        .collect::<Result<Vec<_>>>()?;
    let template = match &a.actuator {
        Some(p) => load_actuator(p)?.params,
        None => ActuatorParams::with_kevlar(Geometry::paper_characterisation(), &[0.0]),
    };
    let mut csv = a.csv.as_deref().map(create_output).transpose()?;
    // Counted before the grid is built: a tiny step must not allocate first.
    let limit = softworm_model::design::max_candidates(&template);
    if let Some(n) = softworm_model::design::candidate_count(a.families, a.step_deg)
        && n > limit
    {
        return Err(bad_input(format!(
            "--step-deg {}: {} designs is more than the limit of {limit}{}; use --step-deg {} or more",
            short_num(a.step_deg),
            short_num(n as f64),
            if limit < softworm_model::design::MAX_DESIGN_CANDIDATES {
                " for an actuator with plugged ends"
            } else {
                ""
            },
            short_num(softworm_model::design::smallest_step_deg(a.families, limit))
        )));
    }
    let query = DesignQuery {
        template,
        families: a.families,
        angle_step_deg: a.step_deg,
        pressure_pa: a.pressure_kpa * 1e3,
        goal,
        bounds,
        top: a.top,
        numerics: Numerics::default(),
        threads: 0,
    };
    let total = query
        .candidates()
        .map_err(|e| bad_input(e.to_string()))?
        .len();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} designs {pos}/{len} [{bar:30}] {elapsed_precise}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let report =
        search(&query, &|n| bar.set_position(n as u64)).map_err(|e| bad_input(e.to_string()))?;
    bar.finish_and_clear();
    let elapsed = t0.elapsed();
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{} designs at {} kPa in {:.2} s: {} meet the bounds, {} have no stable equilibrium there",
        report.evaluated,
        fixed(a.pressure_kpa, 2),
        elapsed.as_secs_f64(),
        report.feasible,
        report.unstable
    )?;
    if report.best.is_empty() {
        // Nothing to write: an existing CSV stays as it was (the staged one is dropped).
        return Err(no_result(format!(
            "no design meets the bounds ({} evaluated, {} without a stable equilibrium){}",
            report.evaluated,
            report.unstable,
            if a.csv.is_some() {
                "; no CSV written"
            } else {
                ""
            }
        )));
    }
    writeln!(
        out,
        "{:>4}  {:>16}  {:>9}  {:>9}  {:>13}  {:>8}",
        "rank", "angles [deg]", "lambda_z", "b/B", "twist [rad/m]", "OD [mm]"
    )?;
    for (i, d) in report.best.iter().enumerate() {
        let angles = d
            .angles_deg
            .iter()
            .map(|x| fixed(*x, 1))
            .collect::<Vec<_>>()
            .join(" / ");
        let r = &d.response;
        writeln!(
            out,
            "{:>4}  {:>16}  {:>9}  {:>9}  {:>13}  {:>8}",
            i + 1,
            angles,
            fixed(r.axial_stretch, 4),
            fixed(r.radial_stretch, 4),
            fixed(r.twist_rad_per_m, 3),
            fixed(r.outer_diameter_m * 1e3, 3)
        )?;
    }
    if let (Some(mut w), Some(path)) = (csv.take(), a.csv.as_ref()) {
        writeln!(
            w,
            "rank,angle1_deg,angle2_deg,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m,outer_diameter_mm"
        )?;
        for (i, d) in report.best.iter().enumerate() {
            let r = &d.response;
            let a2 = d.angles_deg.get(1).map_or(String::new(), |x| x.to_string());
            writeln!(
                w,
                "{},{},{},{},{},{},{},{}",
                i + 1,
                d.angles_deg[0],
                a2,
                a.pressure_kpa,
                r.axial_stretch,
                r.radial_stretch,
                r.twist_rad_per_m,
                r.outer_diameter_m * 1e3
            )?;
        }
        w.flush()?;
        w.commit()?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_parse() {
        let b = parse_bound("radial-change<=0.02").unwrap();
        assert_eq!(
            (b.quantity, b.min, b.max),
            (Quantity::RadialChange, f64::NEG_INFINITY, 0.02)
        );
        let b = parse_bound("axial-stretch=0.98..1.02").unwrap();
        assert_eq!((b.min, b.max), (0.98, 1.02));
        let b = parse_bound("abs-twist>=5").unwrap();
        assert_eq!(b.min, 5.0);
        for bad in ["twist", "foo<=1", "twist<=x", "twist=2..1", "twist<=nan"] {
            assert!(parse_bound(bad).is_err(), "{bad}");
        }
    }
}
