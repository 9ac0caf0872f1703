//! `wormctl sim ...`: simulated runs of the whole worm.

use crate::error::bad_input;
use crate::output::{AtomicOutput, check_outputs};
use crate::plot::{Figure, Panel, Series, categorical_color, ensure_font, render_png};
use crate::scenario_file::{apply_beliefs, belief_files, load_scenario_with_inputs};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use softworm_config::worm_toml::{
    DEFAULT_LEAK_DM3_PER_S_BAR, FAULT_NAMES, fault_kind, segment_index,
};
use softworm_plant::FaultSpec;
use softworm_sim::{Outcome, Scenario};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `wormctl sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(subcommand)]
    command: SimCommand,
}

/// The simulation commands.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Crawl the worm through the tube and insert the prongs at the end, against the
    /// simulated plant, with the same controller that drives real valves.
    TubeRun(TubeRunArgs),
    /// Run the stepped characterisation protocol on one segment of the simulated plant
    /// (its hidden `[plant_truth]` included) and write a rig-data folder.
    Characterize(crate::characterize_cmd::CharacterizeArgs),
    /// The plant-limited crawl: the fastest cycle the plant's regulators, dump valves,
    /// lines and cavities allow with every anchor's grip above its load times the safety
    /// factor, and how it moves with stroke, safety factor, supply and line length.
    Limit(crate::limit_cmd::LimitArgs),
    /// Pull an anchor out of the tube on the simulated plant: fill it, vent the others,
    /// pull the tether with a rising force until it slides, and set the force beside the
    /// model's holding force at the same cavity pressure (as `model grip` gives it).
    PullOut(crate::pull_out_cmd::PullOutArgs),
}

/// Arguments of `wormctl sim tube-run`.
#[derive(Debug, Args)]
pub struct TubeRunArgs {
    /// Scenario file (`worm.toml`, at most 1 MiB); default: the built-in worm and tube,
    /// which `config/worm.toml` spells out. Limits: control.rate_hz 10 to 100000,
    /// sensor.rate_hz and sim.trace_rate_hz at most 10000, sim.max_time_s at most 86400,
    /// 20 million control steps and 1 million trace rows per run, pressures at most
    /// 1000 kPa.
    #[arg(long)]
    config: Option<PathBuf>,
    /// How the crawl is timed (overrides the config's `gait.mode`): `sequential` (each
    /// phase settles before the next) or `timed` (phases end on the model's state and the
    /// next anchor pre-fills below its contact onset).
    #[arg(long, value_name = "MODE")]
    gait_mode: Option<String>,
    /// Extender stroke per crawl cycle (overrides the config's `gait.stroke_mm`): mm, or
    /// `auto`, the longest the plan takes (the insertion's push within the extender's limit,
    /// held by the anchors below theirs).
    #[arg(long, value_name = "MM|auto")]
    stroke_mm: Option<String>,
    /// Sensor-noise seed (overrides the config).
    #[arg(long)]
    seed: Option<u64>,
    /// True angle of the holes (deg; overrides the config). The controller keeps its estimate.
    #[arg(long, allow_negative_numbers = true)]
    hole_offset_deg: Option<f64>,
    /// Tube inner diameter (mm; overrides the config).
    #[arg(long)]
    tube_diameter_mm: Option<f64>,
    /// Inject a fault, repeatable: KIND:SEGMENT:AT_S, e.g. `leak:rear-anchor:20`
    /// (kinds: leak, stuck-valve, sensor-dropout, sensor-freeze, supply-loss; the supply is
    /// no segment's: `supply-loss:AT_S` or `supply-loss:-:AT_S`).
    #[arg(long = "fault")]
    faults: Vec<String>,
    /// Write the summary as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write a plot of position, pressures and gait phase against time (PNG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write the worm in its tube seen from above at six moments of the run (PNG): each
    /// segment at the model's length and diameter at its measured pressure, coloured by
    /// pressure, the anchors that press on the tube outlined.
    #[arg(long, value_name = "F.png")]
    scene_png: Option<PathBuf>,
    /// Write the trace as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Record the run as MCAP (ROS 2 profile: sensor_msgs/FluidPressure per segment and
    /// more; opens in Foxglove, `ros2 bag`, Python mcap and rosbags).
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// The controller's belief about one segment, repeatable: SEGMENT=FILE, an actuator
    /// description (e.g. written by `wormctl calibrate --out-actuator`); the plant keeps
    /// its own truth.
    #[arg(long = "actuator", value_name = "SEGMENT=FILE")]
    actuators: Vec<String>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Runs one simulation command.
pub fn run_cmd(args: SimArgs) -> Result<()> {
    match args.command {
        SimCommand::TubeRun(a) => tube_run(a),
        SimCommand::Characterize(a) => crate::characterize_cmd::run(a),
        SimCommand::Limit(a) => crate::limit_cmd::run(a),
        SimCommand::PullOut(a) => crate::pull_out_cmd::run(a),
    }
}

/// The run's scenario and every file it was read from (the `worm.toml`, the actuator files
/// it names, the `--actuator` beliefs).
fn scenario(a: &TubeRunArgs) -> Result<(Scenario, Vec<PathBuf>)> {
    let (mut sc, mut inputs) = load_scenario_with_inputs(a.config.as_deref())?;
    apply_beliefs(&mut sc, &a.actuators)?;
    inputs.extend(belief_files(&a.actuators));
    if let Some(s) = a.seed {
        sc.plant.seed = s;
    }
    if let Some(m) = &a.gait_mode {
        sc.gait.mode = softworm_control::GaitMode::parse(m)
            .ok_or_else(|| bad_input(format!("--gait-mode {m:?}: write sequential or timed")))?;
    }
    if let Some(h) = a.hole_offset_deg {
        if !(h.is_finite() && h.abs() <= 360.0) {
            return Err(bad_input(format!(
                "--hole-offset-deg must be a number in [-360, 360] deg, got {}",
                crate::error::short_num(h)
            )));
        }
        sc.plant.route.plate.hole_offset_rad = h.to_radians();
    }
    if let Some(d) = a.tube_diameter_mm {
        if !(d.is_finite() && d > 0.0 && d <= 1e3) {
            return Err(bad_input(format!(
                "--tube-diameter-mm must be a number in (0, 1000] mm, got {}",
                crate::error::short_num(d)
            )));
        }
        let widest_m = sc
            .segments
            .iter()
            .map(|s| s.actuator.geometry.inner_radius_m + s.actuator.geometry.wall_m)
            .fold(0.0, f64::max);
        if d / 2e3 < widest_m {
            return Err(bad_input(format!(
                "--tube-diameter-mm {d}: the tube is narrower than the worm (outer diameter \
                 {:.1} mm), which could not enter it",
                2e3 * widest_m
            )));
        }
        sc.plant.route.inner_radius_m = d / 2e3;
    }
    for f in &a.faults {
        let parts: Vec<&str> = f.split(':').collect();
        let (kind, seg, at) = match parts[..] {
            [kind, seg, at] => (kind, seg, at),
            // The supply is not a segment's: `supply-loss:AT_S` is enough.
            ["supply-loss", at] => ("supply-loss", "-", at),
            _ => {
                return Err(bad_input(format!(
                    "--fault {f:?}: write KIND:SEGMENT:AT_S, e.g. leak:rear-anchor:20 \
                     (supply-loss:AT_S for the supply)"
                )));
            }
        };
        if kind == "supply-loss" && seg != "-" {
            return Err(bad_input(format!(
                "--fault {f:?}: supply-loss is not a segment's fault; write supply-loss:{at}"
            )));
        }
        let k = fault_kind(kind, DEFAULT_LEAK_DM3_PER_S_BAR).ok_or_else(|| {
            bad_input(format!(
                "--fault {f:?}: unknown kind {kind:?} (known: {})",
                FAULT_NAMES.join(", ")
            ))
        })?;
        let at_s: f64 = at
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| {
                bad_input(format!(
                    "--fault {f:?}: time {at:?} must be a number of seconds >= 0"
                ))
            })?;
        let channel = if kind == "supply-loss" {
            0
        } else {
            segment_index(&sc, seg).ok_or_else(|| bad_input(format!("--fault {f:?}: no segment {seg:?} (use a name or rear-anchor, extender, front-anchor, twister)")))?
        };
        if at_s > sc.max_sim_time_s {
            eprintln!(
                "warning: --fault {f}: {} s is after the run's {} s time limit; it will not happen",
                crate::error::short_num(at_s),
                crate::error::short_num(sc.max_sim_time_s)
            );
        }
        sc.plant.faults.push(FaultSpec {
            at_time_s: at_s,
            channel,
            kind: k,
        });
    }
    sc.sync_gait_with_route();
    softworm_config::worm_toml::check_physical(&sc).map_err(|e| bad_input(e.to_string()))?;
    sc.plant.validate().map_err(|e| bad_input(e.to_string()))?;
    // Last: the longest stroke depends on the tube (the anchors) and the plate's depth.
    if let Some(st) = &a.stroke_mm {
        sc.gait.stroke_auto = st == "auto";
        if sc.gait.stroke_auto {
            softworm_control::longest_stroke_m(&sc.segments, &sc.gait)
                .map_err(|e| bad_input(format!("--stroke-mm auto: {e}")))?;
        } else {
            let mm: f64 = st
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite() && *x > 0.0 && *x <= 30.0)
                .ok_or_else(|| {
                    bad_input(format!(
                        "--stroke-mm {st:?}: write a number of mm in (0, 30] or auto"
                    ))
                })?;
            sc.gait.stroke_m = mm / 1e3;
        }
    }
    Ok((sc, inputs))
}

fn tube_run(a: TubeRunArgs) -> Result<()> {
    let outputs: Vec<(&str, &Path)> = [
        ("--json", &a.json),
        ("--plot", &a.plot),
        ("--scene-png", &a.scene_png),
        ("--csv", &a.csv),
        ("--mcap", &a.mcap),
    ]
    .into_iter()
    .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
    .collect();
    // Reading the scenario writes nothing; its files are all inputs the outputs must spare.
    let (sc, inputs) = scenario(&a)?;
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    check_outputs(&outputs, &inputs)?;
    if a.plot.is_some() || a.scene_png.is_some() {
        ensure_font()?;
    }
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} tube run [{bar:30}] {percent:>3}% of the route, {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t0 = Instant::now();
    prebuild_tables(&sc);
    // A recording carries every control step for `wormctl replay`, up to a bound (about
    // 300 bytes a step are held until the run ends).
    let mut steps: Vec<softworm_control::replay::Step> = Vec::new();
    let mut steps_overflow = false;
    let keep_steps = a.mcap.is_some();
    let out = softworm_sim::run_logged(
        &sc,
        &mut |t, frac| {
            bar.set_position((frac * 1000.0) as u64);
            bar.set_message(format!("{t:.0} s simulated"));
        },
        &mut |s| {
            if keep_steps && !steps_overflow {
                if steps.len() < MAX_REPLAY_STEPS {
                    steps.push(s.clone());
                } else {
                    steps_overflow = true;
                    steps = Vec::new();
                }
            }
        },
    )
    .map_err(|e| bad_input(e.to_string()))?;
    let wall = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let r = &out.report;
    let rtf = r.sim_time_s / wall.max(1e-9);
    let mut o = std::io::stdout().lock();
    writeln!(
        o,
        "tube run (seed {}): {}",
        r.seed,
        if r.peg_inserted {
            "reached the end and inserted the prongs"
        } else if r.reached_end {
            "reached the end, prongs NOT inserted"
        } else {
            "did NOT reach the end"
        }
    )?;
    writeln!(
        o,
        "  distance      {:.1} mm in {:.1} s simulated ({} cycles)",
        r.distance_m * 1e3,
        r.sim_time_s,
        r.cycles
    )?;
    writeln!(
        o,
        "  speed         {:.2} mm/s, {:.2} mm/cycle, {:.4} body lengths/cycle",
        r.mean_speed_mm_s, r.mm_per_cycle, r.body_lengths_per_cycle
    )?;
    if let Some(p) = &r.plan {
        writeln!(
            o,
            "  plan (model)  anchors {:.1} kPa (hold {:.2} N >= 1.5 x push {:.2} N), extender {:.1} kPa for {:.2} mm",
            p.rear_anchor_kpa, p.anchor_hold_n, p.push_force_n, p.extend_kpa, p.stroke_mm
        )?;
    }
    writeln!(
        o,
        "  insertion     {} twist angle(s) tried",
        r.insertion_attempts
    )?;
    if let Some(t) = r.end_reached_at_s {
        writeln!(o, "  end plate     touched at {t:.1} s")?;
    }
    // Slips: a gripping segment slid along the wall; stalls: a length change moved neither
    // end of the body (both per segment, rear to front).
    writeln!(
        o,
        "  slips/stalls  {:?} / {:?} (per segment: slid while gripping / could not move)",
        r.slips, r.stalls
    )?;
    if r.slips_detected > 0 || r.backoff > 0 {
        writeln!(
            o,
            "  slips seen    {} on the tether encoder; the gait backed off to level {} of {}",
            r.slips_detected,
            r.backoff,
            softworm_control::MAX_BACKOFF
        )?;
    }
    writeln!(o, "  wall time     {:.3} s ({:.0} x real time)", wall, rtf)?;
    for f in &r.faults {
        writeln!(o, "  FAULT         {f}")?;
    }
    if !r.faults.is_empty() {
        writeln!(
            o,
            "  final state   {}, {}",
            r.final_mode,
            if r.vented_at_end {
                "all segments vented"
            } else {
                "NOT all vented"
            }
        )?;
    }
    let mut report = serde_json::to_value(r).context("serialising the report")?;
    report["wall_time_s"] = wall.into();
    report["realtime_factor"] = rtf.into();
    // Every output is attempted even if one fails, so one bad path loses no other result; the
    // first failure is the command's error, any further ones are printed before it.
    let mut failures = Vec::new();
    let mut done = |p: &Path, r: Result<()>| -> Result<()> {
        match r {
            Ok(()) => writeln!(o, "wrote {}", p.display())?,
            Err(e) => failures.push(e),
        }
        Ok(())
    };
    if let Some(p) = &a.json {
        let r = serde_json::to_string_pretty(&report)
            .context("serialising the report")
            .and_then(|text| AtomicOutput::write_all_and_commit(p, (text + "\n").as_bytes()));
        done(p, r)?;
    }
    if let Some(p) = &a.mcap {
        if steps_overflow {
            eprintln!(
                "note: the run took more than {MAX_REPLAY_STEPS} control steps: {} is recorded \
                 without them, so `wormctl replay` cannot replay it",
                p.display()
            );
        }
        done(p, write_mcap(&out, &sc, &report, &steps, p))?;
    }
    if let Some(p) = &a.csv {
        done(p, write_trace_csv(&out, p))?;
    }
    if let Some(p) = &a.plot {
        done(p, plot(&out, &sc, p))?;
    }
    if let Some(p) = &a.scene_png {
        done(p, crate::scene_png::render(&out, &sc, p))?;
    }
    let mut failures = failures.into_iter();
    if let Some(first) = failures.next() {
        for e in failures {
            eprintln!("error: {e:#}");
        }
        return Err(first);
    }
    if r.peg_inserted {
        Ok(())
    } else {
        let why = if r.faults.is_empty() {
            format!("ended {} without a fault (time limit?)", r.final_mode)
        } else {
            r.faults.join("; ")
        };
        Err(crate::error::run_failed(format!(
            "the run did not insert the prongs: {why}"
        )))
    }
}

/// The trace as a ROS 2 MCAP recording (`softworm_record::WormRecorder`): per segment the
/// measured and commanded pressure and (simulation truth) the cavity pressure; the tips' and
/// rear's path coordinates; the gait stage and the contact switch on change; the report as
/// JSON text at the end. Stamps are simulated time since the start.
/// Most control steps a tube run's recording carries for `wormctl replay` (1,000 s at the
/// default 1 kHz).
const MAX_REPLAY_STEPS: usize = 1_000_000;

fn write_mcap(
    out: &Outcome,
    sc: &Scenario,
    report: &serde_json::Value,
    steps: &[softworm_control::replay::Step],
    path: &Path,
) -> Result<()> {
    use softworm_record::{WormFrame, WormRecorder, secs_to_nanos};
    let file = AtomicOutput::create(path)?;
    let names: Vec<&str> = sc.segments.iter().map(|s| s.name.as_str()).collect();
    let meta = [
        ("source".to_string(), "wormctl sim tube-run".to_string()),
        ("seed".to_string(), sc.plant.seed.to_string()),
        ("wormctl".to_string(), env!("CARGO_PKG_VERSION").to_string()),
    ]
    .into_iter()
    .collect();
    let mut rec = WormRecorder::new(file, &names, meta)
        .with_context(|| format!("cannot start {}", path.display()))?;
    // The worm in 3D at 10 Hz, as the daemon records it (here along the plant's true tip).
    let shape = sc.worm_shape();
    let tables = crate::scene_png::tables(sc);
    let tf_ch = rec
        .target()
        .channel::<softworm_record::scene::TfMessage>("/tf")?;
    let scene_ch = rec
        .target()
        .channel::<softworm_record::scene::MarkerArray>("/softworm/scene")?;
    if !steps.is_empty() {
        use softworm_record::interfaces::{ControllerStep, controller_steps_topic};
        let ch = rec
            .target()
            .channel::<ControllerStep>(&controller_steps_topic("/softworm"))?;
        for (k, s) in steps.iter().enumerate() {
            let m = crate::replay_cmd::to_message(k as u64, s)?;
            rec.target()
                .write(ch, secs_to_nanos(s.time_s.max(0.0)), &m)?;
        }
    }
    let mut next_scene_s = 0.0;
    for row in &out.trace {
        // On a 0.1 s grid (the rows' times carry rounding).
        if row.time_s + 1e-9 >= next_scene_s {
            next_scene_s += 0.1;
            let t = secs_to_nanos(row.time_s);
            let (tf, markers) = softworm_record::scene::scene(
                &shape,
                &crate::scene_png::state_at(row, &tables),
                row.tip_m - shape.start_tip_m,
                softworm_record::Time::from_nanos(t),
            );
            rec.target().write(tf_ch, t, &tf)?;
            rec.target().write(scene_ch, t, &markers)?;
        }
        let measured = row.measured_pa.map(|p| p.is_finite().then_some(p));
        rec.write(&WormFrame {
            geometry: None,
            time_ns: secs_to_nanos(row.time_s),
            measured_pa: &measured,
            commanded_pa: &row.commanded_pa,
            cavity_pa: Some(&row.cavity_pa),
            positions_m: Some((row.tip_m, row.rear_m)),
            stage: softworm_control::Stage::from_code(row.stage).name(),
            tip_contact: Some(row.tip_contact),
        })?;
    }
    rec.finish(&report.to_string())
        .with_context(|| format!("cannot write {}", path.display()))?
        .commit()
}

fn write_trace_csv(out: &Outcome, path: &Path) -> Result<()> {
    let mut w = AtomicOutput::create(path)?;
    writeln!(
        w,
        "time_s,rear_mm,tip_mm,cavity1_kpa,cavity2_kpa,cavity3_kpa,cavity4_kpa,measured1_kpa,measured2_kpa,measured3_kpa,measured4_kpa,commanded1_kpa,commanded2_kpa,commanded3_kpa,commanded4_kpa,stage,tip_contact,stage_name"
    )?;
    // kPa with 4 decimals; an empty cell where there is no reading.
    let kpa = |x: f64| {
        if x.is_finite() {
            format!("{:.4}", x / 1e3)
        } else {
            String::new()
        }
    };
    for r in &out.trace {
        let pressures: Vec<String> = [r.cavity_pa, r.measured_pa, r.commanded_pa]
            .iter()
            .flatten()
            .map(|&x| kpa(x))
            .collect();
        writeln!(
            w,
            "{:.3},{:.4},{:.4},{},{},{},{}",
            r.time_s,
            r.rear_m * 1e3,
            r.tip_m * 1e3,
            pressures.join(","),
            r.stage,
            r.tip_contact as u8,
            softworm_control::Stage::from_code(r.stage).name()
        )?;
    }
    w.flush()?;
    w.commit()
}

fn plot(out: &Outcome, sc: &Scenario, path: &Path) -> Result<()> {
    let tr = &out.trace;
    let series = |label: &str, color: usize, f: &dyn Fn(&softworm_sim::TraceRow) -> f64| Series {
        label: label.to_string(),
        points: tr
            .iter()
            .map(|r| (r.time_s, f(r)))
            .filter(|p| p.1.is_finite())
            .collect(),
        color: Some(categorical_color(color)),
    };
    let names: Vec<String> = sc.segments.iter().map(|s| s.name.clone()).collect();
    let end_mm = sc.plant.route.end_m() * 1e3;
    let fig = Figure {
        title: format!(
            "simulated tube run: {} (seed {}, {:.1} mm in {:.0} s)",
            if out.report.peg_inserted { "prongs inserted" } else { "not inserted" },
            out.report.seed,
            out.report.distance_m * 1e3,
            out.report.sim_time_s
        ),
        panels: vec![
            Panel {
                title: "position along the tube".into(),
                x_label: "time [s]".into(),
                y_label: "path coordinate [mm]".into(),
                series: vec![
                    series("rear end", 0, &|r| r.rear_m * 1e3),
                    series("prong tips", 1, &|r| r.tip_m * 1e3),
                    Series { label: "end plate".into(), points: vec![(0.0, end_mm), (out.report.sim_time_s, end_mm)], color: Some(categorical_color(7)) },
                ],
                markers: false,
                vertical_lines: vec![],
                x_range: None,
            },
            Panel {
                title: "segment pressures (cavity)".into(),
                x_label: "time [s]".into(),
                y_label: "pressure [kPa]".into(),
                series: (0..4).map(|i| series(&names[i], i + 2, &move |r| r.cavity_pa[i] / 1e3)).collect(),
                markers: false,
                vertical_lines: vec![],
                x_range: None,
            },
            Panel {
                title: "gait phase (0-5 crawl cycle, 6-9 find the plate, 10-12 twist and push, 13 prongs in)".into(),
                x_label: "time [s]".into(),
                y_label: "stage code".into(),
                series: vec![series("stage", 6, &|r| r.stage as f64)],
                markers: false,
                vertical_lines: vec![],
                x_range: None,
            },
        ],
        columns: 1,
        panel_size_px: (1400, 300),
        legend_title: Some("curves".into()),
    };
    render_png(&fig, path)
}

/// Builds the plant's and the controller's model tables on two threads before the run
/// (`softworm_model::Characteristic::shared` keeps them by content, so the run, which may not
/// start threads, only copies them): most of a default run's wall time otherwise. Errors are
/// left for the run to report.
fn prebuild_tables(sc: &Scenario) {
    std::thread::scope(|s| {
        s.spawn(|| drop(softworm_plant::Plant::new(sc.plant.clone())));
        drop(softworm_control::Controller::new(
            &sc.segments,
            sc.gait.clone(),
        ));
    });
}
