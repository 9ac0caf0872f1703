//! `wormctl sim limit`: the plant-limited crawl speed of a scenario, and how it moves with
//! the stroke, the safety factor, the supply pressure and the supply lines' length.

use crate::output::{AtomicOutput, check_outputs};
use crate::plot::{Figure, Panel, Series, categorical_color, ensure_font, render_png};
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use softworm_config::line_time_constants;
use softworm_sim::{PlantLimit, Scenario, plant_limit};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `wormctl sim limit`.
#[derive(Debug, Args)]
pub struct LimitArgs {
    /// Scenario file (`worm.toml`); default: the built-in worm and tube.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write every row (the scenario's, then each sweep's) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write every row as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the plant-limited speed against each swept quantity (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Also run the configured gait (`gait.mode`) through the tube at the scenario and at
    /// each stroke and safety factor of the sweeps, for its speed against the limit.
    #[arg(long)]
    pub gait: bool,
    /// The scenario's limit only, no sweeps.
    #[arg(long)]
    pub no_sweep: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The sweeps: each changes one quantity of the scenario (fixed lists, so the work is
/// bounded whatever the scenario).
const STROKES_MM: [f64; 6] = [2.0, 4.0, 6.0, 8.0, 10.0, 12.0];
const SAFETY_FACTORS: [f64; 5] = [1.0, 1.25, 1.5, 2.0, 2.5];
const SUPPLIES_KPA: [f64; 4] = [150.0, 200.0, 300.0, 400.0];
/// Line length as a multiple of the scenario's: volume times it, conductance over it (a
/// longer tube of the same bore).
const LINE_FACTORS: [f64; 5] = [0.5, 1.0, 2.0, 4.0, 8.0];

/// One row of the table.
struct Row {
    /// Which quantity this row changes (`scenario` for the scenario as it is).
    sweep: &'static str,
    /// Its value, in the unit the sweep's name says.
    value: f64,
    limit: Option<PlantLimit>,
    /// Why there is no limit (the gait cannot be planned, a transition never happens).
    error: Option<String>,
    /// The configured gait's tube run here (with `--gait`).
    gait: Option<GaitRun>,
}

/// What the configured gait did through the tube.
#[derive(Clone, Copy)]
struct GaitRun {
    speed_mm_s: f64,
    slips: u32,
    inserted: bool,
}

fn row(sweep: &'static str, value: f64, sc: &Scenario) -> Row {
    match plant_limit(sc) {
        Ok(l) => Row {
            sweep,
            value,
            limit: Some(l),
            error: None,
            gait: None,
        },
        Err(e) => Row {
            sweep,
            value,
            limit: None,
            error: Some(e.to_string()),
            gait: None,
        },
    }
}

/// Runs `wormctl sim limit`.
pub fn run(a: LimitArgs) -> Result<()> {
    let outputs: Vec<(&str, &Path)> = [("--json", &a.json), ("--csv", &a.csv), ("--plot", &a.plot)]
        .into_iter()
        .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
        .collect();
    let (mut base, inputs) = crate::scenario_file::load_scenario_with_inputs(a.config.as_deref())?;
    let inputs: Vec<&Path> = inputs.iter().map(|p| p.as_path()).collect();
    check_outputs(&outputs, &inputs)?;
    base.sync_gait_with_route();
    if a.plot.is_some() {
        ensure_font()?;
    }
    type Edit = Box<dyn Fn(&mut Scenario)>;
    let mut jobs: Vec<(&'static str, f64, Edit)> = vec![("scenario", 0.0, Box::new(|_| {}))];
    if !a.no_sweep {
        for mm in STROKES_MM {
            jobs.push((
                "stroke_mm",
                mm,
                Box::new(move |sc| {
                    sc.gait.stroke_m = mm * 1e-3;
                    sc.gait.stroke_auto = false;
                }),
            ));
        }
        for f in SAFETY_FACTORS {
            jobs.push((
                "safety_factor",
                f,
                Box::new(move |sc| sc.gait.friction_safety_factor = f),
            ));
        }
        for kpa in SUPPLIES_KPA {
            jobs.push((
                "supply_kpa",
                kpa,
                Box::new(move |sc| sc.plant.supply_pa = kpa * 1e3),
            ));
        }
        for k in LINE_FACTORS {
            jobs.push((
                "line_length_factor",
                k,
                Box::new(move |sc| {
                    for s in &mut sc.plant.segments {
                        s.line.volume_m3 *= k;
                        s.line.conductance_m3_per_s_pa /= k;
                    }
                }),
            ));
        }
    }
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(jobs.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} plant limit [{bar:30}] {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut rows = Vec::with_capacity(jobs.len());
    for (sweep, value, edit) in &jobs {
        bar.set_message(format!("{sweep} {value}"));
        let mut sc = base.clone();
        edit(&mut sc);
        let mut r = row(sweep, *value, &sc);
        if a.gait
            && r.limit.is_some()
            && matches!(*sweep, "scenario" | "stroke_mm" | "safety_factor")
        {
            bar.set_message(format!("{sweep} {value}: the gait through the tube"));
            let out = softworm_sim::run(&sc, &mut |_, _| {})
                .map_err(|e| crate::error::bad_input(e.to_string()))?;
            r.gait = Some(GaitRun {
                speed_mm_s: out.report.mean_speed_mm_s,
                slips: out.report.slips.iter().sum(),
                inserted: out.report.peg_inserted,
            });
        }
        rows.push(r);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let scenario = rows[0]
        .limit
        .clone()
        .ok_or_else(|| crate::error::bad_input(rows[0].error.clone().unwrap_or_default()))?;

    let mut o = std::io::stdout().lock();
    let t = scenario.times;
    writeln!(
        o,
        "plant-limited crawl: {:.2} mm/s ({:.2} mm per {:.3} s cycle; the same transitions \
         without overlap {:.3} s, {:.2} mm/s)",
        scenario.speed_m_per_s * 1e3,
        scenario.stroke_m * 1e3,
        scenario.cycle_s,
        scenario.sequential_cycle_s,
        scenario.stroke_m * 1e3 / scenario.sequential_cycle_s
    )?;
    writeln!(
        o,
        "  load {:.2} N x safety {:.2}: anchors hold it from {:.1} / {:.1} kPa (contact from \
         {:.1} / {:.1} kPa); extender {:.1} kPa, retracted below {:.1} kPa; supply {:.0} kPa",
        scenario.load_n,
        scenario.safety_factor,
        scenario.hold_pa[0] / 1e3,
        scenario.hold_pa[1] / 1e3,
        scenario.onset_pa[0] / 1e3,
        scenario.onset_pa[1] / 1e3,
        scenario.extend_pa / 1e3,
        scenario.retracted_pa / 1e3,
        scenario.supply_pa / 1e3
    )?;
    writeln!(
        o,
        "  transitions [ms]: rear on {:.1} (to contact {:.1}), front off {:.1}, extend {:.1}, \
         front on {:.1} (to contact {:.1}), rear off {:.1}, retract {:.1}",
        t.rear_on_s * 1e3,
        t.rear_to_onset_s * 1e3,
        t.front_off_s * 1e3,
        t.extend_s * 1e3,
        t.front_on_s * 1e3,
        t.front_to_onset_s * 1e3,
        t.rear_off_s * 1e3,
        t.retract_s * 1e3
    )?;
    if let Some(g) = rows[0].gait {
        writeln!(
            o,
            "  the gait ({}) through the tube: {:.2} mm/s, {:.0} % of the limit, {} slips, {}",
            base.gait.mode.name(),
            g.speed_mm_s,
            100.0 * g.speed_mm_s / (scenario.speed_m_per_s * 1e3),
            g.slips,
            if g.inserted {
                "inserted"
            } else {
                "NOT inserted"
            }
        )?;
    }
    // What the timed gait needs of a board: the lines' lags, from the same bench.
    match line_time_constants(&base) {
        Ok((fill, vent)) => writeln!(
            o,
            "  supply-line lags for the timed gait (gait.line_time_ms / vent_time_ms): \
             [{}] / [{}] ms",
            fill.map(|t| format!("{:.1}", t * 1e3)).join(", "),
            vent.map(|t| format!("{:.1}", t * 1e3)).join(", ")
        )?,
        Err(e) => writeln!(o, "  supply-line lags: not measured: {e}")?,
    }
    if !a.no_sweep {
        writeln!(
            o,
            "  {:<20} {:>8} {:>10} {:>12} {:>14}",
            "sweep",
            "value",
            "cycle [s]",
            "speed [mm/s]",
            if a.gait { "gait [mm/s]" } else { "" }
        )?;
        for r in &rows[1..] {
            match (&r.limit, &r.error) {
                (Some(l), _) => writeln!(
                    o,
                    "  {:<20} {:>8} {:>10.3} {:>12.2} {:>14}",
                    r.sweep,
                    r.value,
                    l.cycle_s,
                    l.speed_m_per_s * 1e3,
                    r.gait.map_or(String::new(), |g| format!(
                        "{:.2}{}{}",
                        g.speed_mm_s,
                        if g.slips > 0 {
                            format!(", {} slips", g.slips)
                        } else {
                            String::new()
                        },
                        if g.inserted { "" } else { ", not inserted" }
                    ))
                )?,
                (None, e) => writeln!(
                    o,
                    "  {:<20} {:>8} {:>10} {:>12}  ({})",
                    r.sweep,
                    r.value,
                    "-",
                    "-",
                    e.as_deref().unwrap_or("")
                )?,
            }
        }
    }
    if let Some(p) = &a.json {
        let json: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                let mut v = match &r.limit {
                    Some(l) => serde_json::to_value(l).unwrap_or_default(),
                    None => serde_json::json!({ "error": r.error }),
                };
                v["sweep"] = r.sweep.into();
                v["value"] = r.value.into();
                if let Some(g) = r.gait {
                    v["gait_speed_mm_s"] = g.speed_mm_s.into();
                    v["gait_slips"] = g.slips.into();
                    v["gait_inserted"] = g.inserted.into();
                }
                v
            })
            .collect();
        let text = serde_json::to_string_pretty(&json).context("serialising the rows")?;
        AtomicOutput::write_all_and_commit(p, (text + "\n").as_bytes())?;
        writeln!(o, "wrote {}", p.display())?;
    }
    if let Some(p) = &a.csv {
        let mut w = AtomicOutput::create(p)?;
        writeln!(
            w,
            "sweep,value,stroke_mm,safety_factor,supply_kpa,load_n,rear_hold_kpa,front_hold_kpa,\
             extend_kpa,cycle_s,sequential_cycle_s,speed_mm_s,gait_speed_mm_s,gait_slips,\
             gait_inserted,error"
        )?;
        for r in &rows {
            match &r.limit {
                Some(l) => writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},",
                    r.sweep,
                    r.value,
                    l.stroke_m * 1e3,
                    l.safety_factor,
                    l.supply_pa / 1e3,
                    l.load_n,
                    l.hold_pa[0] / 1e3,
                    l.hold_pa[1] / 1e3,
                    l.extend_pa / 1e3,
                    l.cycle_s,
                    l.sequential_cycle_s,
                    l.speed_m_per_s * 1e3,
                    r.gait.map_or(String::new(), |g| g.speed_mm_s.to_string()),
                    r.gait.map_or(String::new(), |g| g.slips.to_string()),
                    r.gait.map_or(String::new(), |g| g.inserted.to_string()),
                )?,
                None => writeln!(
                    w,
                    "{},{},,,,,,,,,,,,,,\"{}\"",
                    r.sweep,
                    r.value,
                    r.error.as_deref().unwrap_or("").replace('"', "'")
                )?,
            }
        }
        w.commit()?;
        writeln!(o, "wrote {}", p.display())?;
    }
    if let Some(p) = &a.plot {
        plot(&rows, base.gait.mode.name(), p)?;
        writeln!(o, "wrote {}", p.display())?;
    }
    Ok(())
}

fn plot(rows: &[Row], gait_name: &str, path: &Path) -> Result<()> {
    let panel = |sweep: &str, x_label: &str, color: usize| Panel {
        title: format!("speed against {x_label}"),
        x_label: x_label.into(),
        y_label: "speed [mm/s]".into(),
        series: [
            Series {
                label: "plant limit".into(),
                points: rows
                    .iter()
                    .filter(|r| r.sweep == sweep)
                    .filter_map(|r| r.limit.as_ref().map(|l| (r.value, l.speed_m_per_s * 1e3)))
                    .collect(),
                color: Some(categorical_color(color)),
            },
            Series {
                label: format!("the gait ({gait_name})"),
                points: rows
                    .iter()
                    .filter(|r| r.sweep == sweep)
                    .filter_map(|r| r.gait.map(|g| (r.value, g.speed_mm_s)))
                    .collect(),
                color: Some(categorical_color(7)),
            },
        ]
        .into_iter()
        .filter(|s| !s.points.is_empty())
        .collect(),
        markers: true,
        vertical_lines: vec![],
        x_range: None,
    };
    let fig = Figure {
        title: "the fastest crawl the plant allows (every grip above its load x the safety factor)"
            .into(),
        panels: vec![
            panel("stroke_mm", "stroke [mm]", 0),
            panel("safety_factor", "safety factor", 1),
            panel("supply_kpa", "supply [kPa]", 2),
            panel("line_length_factor", "line length [x default]", 3),
        ],
        columns: 2,
        panel_size_px: (700, 380),
        legend_title: Some("speed".into()),
    };
    render_png(&fig, path)
}
