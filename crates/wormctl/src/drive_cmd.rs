//! `wormctl drive`: the gait controller on a valve board (real, or `wormctl rig`), through
//! the driver, in real time. The same controller and configuration as `sim tube-run`.
//! `--transport sim` runs it on the simulated plant in-process instead (the daemon's sim
//! backend, with its geometry tracker); `--protocol stepped --segment S` replaces the gait
//! by the stepped characterisation protocol on one segment, for `wormctl calibrate`.

use crate::error::bad_input;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use softworm_assembly::{BoardLink, RigChoice};
use softworm_firmware_proto::NodeId;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How the board is connected.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Link {
    /// USB serial (firmware-proto serial framing).
    Serial,
    /// A USB-CAN adapter speaking SLCAN (Lawicel), e.g. CANable.
    Slcan,
    /// A SocketCAN interface (`can0`, `vcan0`).
    Socketcan,
    /// No board: the simulated plant of the configuration (its `[plant_truth]` included) in
    /// this process, in real time, with a simulated geometry tracker (recorded with
    /// `--mcap`).
    Sim,
}

/// What the run does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DriveProtocol {
    /// The gait: crawl (then insert at the end plate).
    Crawl,
    /// The stepped characterisation protocol on `--segment` (steps up to `--max-kpa` and
    /// back, a hold at each, `--cycles` cycles, 4 if 0); the other segments stay vented.
    Stepped,
}

/// Arguments of `wormctl drive`.
#[derive(Debug, Args)]
pub struct DriveArgs {
    /// Link to the board.
    #[arg(long, value_enum)]
    transport: Link,
    /// Serial device (serial, slcan) or interface name (socketcan); not used with sim.
    #[arg(long)]
    device: Option<String>,
    /// CAN node id of the board (slcan, socketcan).
    #[arg(long, default_value_t = 0)]
    node: u8,
    /// Robot and gait (`worm.toml`); default: the built-in worm.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Stop after this many crawl cycles (0 = until the end plate, a fault, or Ctrl-C); with
    /// `--protocol stepped` the protocol's loading cycles (0 = 4).
    #[arg(long, default_value_t = 0)]
    cycles: u32,
    /// The gait, or the stepped characterisation protocol on one segment.
    #[arg(long, value_enum, default_value = "crawl")]
    protocol: DriveProtocol,
    /// The segment the stepped protocol pressurises (its name in `worm.toml`).
    #[arg(long, value_name = "NAME")]
    segment: Option<String>,
    /// Stepped protocol: the highest step (kPa); default 80 % of the segment's limit.
    #[arg(long, value_name = "KPA")]
    max_kpa: Option<f64>,
    /// Stepped protocol: steps from zero to the maximum (the way back takes as many).
    #[arg(long, default_value_t = 5)]
    steps: usize,
    /// Stepped protocol: the hold at each step (s).
    #[arg(long, default_value_t = 3.0)]
    hold_s: f64,
    /// The controller's belief about one segment, repeatable: SEGMENT=FILE, an actuator
    /// description (e.g. written by `wormctl calibrate --out-actuator`): its static
    /// effects in the model, its sensor offset and gain on the readings, its lag in the
    /// phases. With `--transport sim` the plant keeps its own truth.
    #[arg(long = "actuator", value_name = "SEGMENT=FILE")]
    actuators: Vec<String>,
    /// Control rate (Hz).
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Record the run as MCAP (ROS 2 profile): every sample's measured pressures with the
    /// set-points in force, the gait stage, the report. Written by a thread of its own, so
    /// the control loop never waits on the disk.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Run the control loop at normal priority (by default it asks for SCHED_FIFO and locked
    /// memory, and says so when the system does not permit it).
    #[arg(long)]
    no_realtime: bool,
    /// How long to wait for the board's hello before saying it does not answer (s); as
    /// `wormd.toml`'s `backend.connect_timeout_s`.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    connect_timeout_s: f64,
}

/// Connects, walks, vents, reports: the runtime's loop on the board, driven by goals.
pub fn run(a: DriveArgs) -> Result<()> {
    use softworm_runtime::{
        Event, GoalKind, Handle, McapSink, Mode, RealtimePolicy, ReportSlot, Request, Runtime,
        Transition,
    };
    if !(a.rate_hz.is_finite() && (10.0..=10_000.0).contains(&a.rate_hz)) {
        return Err(bad_input(format!(
            "--rate-hz must be 10 to 10000, got {}",
            a.rate_hz
        )));
    }
    let (mut sc, mut inputs) =
        crate::scenario_file::load_scenario_with_inputs(a.config.as_deref())?;
    crate::scenario_file::apply_beliefs(&mut sc, &a.actuators)?;
    inputs.extend(crate::scenario_file::belief_files(&a.actuators));
    // The recording streams while the gait runs (a killed drive leaves a file `wormctl
    // recover` can repair), so it is not staged; its path is still checked first, against
    // every file the scenario was read from.
    if let Some(p) = &a.mcap {
        let inputs: Vec<&std::path::Path> = inputs.iter().map(|p| p.as_path()).collect();
        crate::output::check_outputs(&[("--mcap", p)], &inputs)?;
    }
    let stepped = match a.protocol {
        DriveProtocol::Stepped => Some(stepped_schedule(&a, &sc)?),
        DriveProtocol::Crawl => {
            if a.segment.is_some() || a.max_kpa.is_some() {
                return Err(bad_input(
                    "--segment and --max-kpa belong to --protocol stepped".to_string(),
                ));
            }
            None
        }
    };
    let node = NodeId::new(a.node)
        .ok_or_else(|| bad_input(format!("--node must be 0 to 15, got {}", a.node)))?;
    let device_name = match (a.transport, &a.device) {
        (Link::Sim, _) => format!("the simulated plant (seed {})", sc.plant.seed),
        (_, Some(d)) => d.clone(),
        (_, None) => {
            return Err(bad_input(
                "--device is needed with --transport serial, slcan or socketcan".to_string(),
            ));
        }
    };
    let realtime = if a.no_realtime {
        RealtimePolicy::OFF
    } else {
        RealtimePolicy::default()
    };
    let rig = match a.transport {
        Link::Sim => RigChoice::Sim,
        board => RigChoice::Board {
            link: match board {
                Link::Slcan => BoardLink::Slcan,
                Link::Socketcan => BoardLink::SocketCan,
                _ => BoardLink::Serial,
            },
            device: device_name.clone(),
            node,
            connect_timeout_s: a.connect_timeout_s,
        },
    };
    // The simulated worm's lines and their lags from its rig (a board's must be given), and
    // the plan checked before anything is connected: as `wormd` does.
    softworm_assembly::ready_robot(&mut sc, &rig).map_err(|e| bad_input(e.to_string()))?;
    let supervision = softworm_runtime::Supervision::default();
    let backend = softworm_assembly::backend(&sc, &rig, realtime, &supervision)
        .map_err(|e| bad_input(e.to_string()))?;
    let names: Vec<String> = sc.segments.iter().map(|s| s.name.clone()).collect();
    let report_slot = ReportSlot::default();
    let recorder: Option<Box<dyn softworm_runtime::FrameSink>> = match &a.mcap {
        Some(p) => {
            let file = std::io::BufWriter::new(
                std::fs::File::create(p)
                    .with_context(|| format!("cannot create {}", p.display()))?,
            );
            let meta = [
                ("source".to_string(), "wormctl drive".to_string()),
                ("device".to_string(), device_name.clone()),
                (
                    "protocol".to_string(),
                    format!("{:?}", a.protocol).to_lowercase(),
                ),
                ("wormctl".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ]
            .into_iter()
            .collect();
            Some(Box::new(
                McapSink::new(file, &names, meta, report_slot.clone())
                    .and_then(|s| {
                        s.declare_actuators(softworm_assembly::declared_actuators(&sc.segments))
                    })
                    .map_err(|e| anyhow::anyhow!("cannot start {}: {e}", p.display()))?,
            ))
        }
        None => None,
    };
    let runtime = Runtime::spawn(
        softworm_assembly::runtime_config(
            &sc,
            softworm_assembly::LoopSettings {
                rate_hz: a.rate_hz,
                speed: 1.0,
                realtime,
                supervision,
                test_hooks: softworm_runtime::TestHooks::default(),
                recorder,
            },
        ),
        backend,
    )
    .map_err(|e| bad_input(e.to_string()))?;
    let h = runtime.handle();
    let events = h.subscribe(4096);
    let ask = |h: &Handle, r: Request| {
        h.request_blocking(r, Duration::from_secs(15))
            .map_err(|e| anyhow::anyhow!("{e}"))
    };
    configured(
        ask(&h, Request::Lifecycle(Transition::Configure))?,
        &device_name,
    )?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while stopping is ignored: venting always completes.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let mut out = std::io::stdout().lock();
    // What the board said about itself (protocol 1.1 reports capabilities).
    let snap = h.snapshot();
    if matches!(a.transport, Link::Sim) {
        writeln!(out, "running on {device_name}")?;
    } else {
        let c = snap.link.counters.unwrap_or_default();
        writeln!(
            out,
            "connected to {} (board protocol {}{})",
            device_name,
            c.board_protocol
                .map_or("?".to_string(), |(a, b)| format!("{a}.{b}")),
            if c.can_check { ", CAN check on" } else { "" }
        )?;
        writeln!(out, "board: {}", snap.link.detail)?;
    }
    let t0 = Instant::now();
    ask(&h, Request::Lifecycle(Transition::Activate))?;
    let mut fault: Option<(String, String)> = None;
    let mut last_result = None;
    let mut stepped_done = None;
    if let Some((segment, schedule)) = &stepped {
        let (f, done) = run_stepped(&h, &events, &stop, segment, schedule, &mut out)?;
        fault = f;
        stepped_done = Some(done);
    } else {
        let r = ask(
            &h,
            Request::Crawl {
                distance_m: 0.0,
                cycles: a.cycles,
            },
        )?;
        if !r.ok {
            anyhow::bail!("the crawl was refused: {}", r.message);
        }
        let mut cycles_done = 0u32;
        'run: loop {
            if stop.load(Ordering::SeqCst) {
                let _ = ask(&h, Request::Stop);
                break;
            }
            while let Ok(e) = events.try_recv() {
                // A crawl's cycle count, from its feedback or its result: one line per new cycle.
                let crawled = match &e {
                    Event::GoalProgress(p) if p.kind == GoalKind::Crawl => Some(p.cycles),
                    Event::GoalResult(r) if r.kind == GoalKind::Crawl => Some(r.cycles),
                    _ => None,
                };
                if let Some(c) = crawled.filter(|&c| c > cycles_done) {
                    cycles_done = c;
                    writeln!(
                        out,
                        "  cycle {c} done at {:.1} s",
                        t0.elapsed().as_secs_f64()
                    )?;
                }
                match e {
                    Event::Fault { kind, message } => {
                        fault = Some((kind, message));
                        break 'run;
                    }
                    Event::GoalResult(r) => {
                        let at_plate = h.snapshot().at_plate;
                        if r.kind == GoalKind::Crawl && r.success && at_plate {
                            writeln!(out, "  {}", r.message)?;
                            let g = &sc.gait;
                            let ins = ask(
                                &h,
                                Request::Insert {
                                    hole_angle_rad: g.hole_offset_estimate_rad,
                                    tolerance_rad: g.hole_offset_tolerance_rad,
                                },
                            )?;
                            if !ins.ok {
                                writeln!(out, "  insert refused: {}", ins.message)?;
                                last_result = Some(r);
                                break 'run;
                            }
                            continue;
                        }
                        let inserted = r.kind == GoalKind::Insert && r.success;
                        last_result = Some(r);
                        if !inserted {
                            let _ = ask(&h, Request::Stop);
                        }
                        break 'run;
                    }
                    _ => {}
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    // A goal that ends in a fault reports its result just before the fault's own event:
    // read on for it (a faulted drive must say why and not exit 0).
    if fault.is_none() && h.snapshot().mode == Mode::Faulted {
        let until = Instant::now() + Duration::from_millis(500);
        while fault.is_none() {
            let left = until.saturating_duration_since(Instant::now());
            match events.recv_timeout(left) {
                Ok(Event::Fault { kind, message }) => fault = Some((kind, message)),
                Ok(_) => {}
                Err(_) => break,
            }
        }
        if fault.is_none() {
            let latched = h.snapshot().faults.first().cloned();
            fault = Some(("fault".to_string(), latched.unwrap_or_default()));
        }
    }
    let snap = h.snapshot();
    let mode = if fault.is_some() {
        "Faulted".to_string()
    } else {
        let m = snap.mode.name();
        let mut c = m.chars();
        c.next()
            .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
            .unwrap_or_default()
    };
    writeln!(
        out,
        "{mode} after {:.1} s: {} cycles, stage {}",
        t0.elapsed().as_secs_f64(),
        snap.cycles,
        snap.stage.name()
    )?;
    if let Some((kind, message)) = &fault {
        writeln!(out, "  FAULT {kind}: {message}")?;
    }
    let c = snap.link.counters.unwrap_or_default();
    let ms = |x: f64| {
        if x.is_finite() {
            format!("{:.3}", x * 1e3)
        } else {
            "-".to_string()
        }
    };
    writeln!(
        out,
        "  link: {} frames in, {} CRC / {} framing errors, {} retries, {} disconnects; Ack p50 {} ms, p99 {} ms",
        c.frames_received,
        c.crc_errors,
        c.framing_errors,
        c.retries,
        c.disconnects,
        ms(c.ack_p50_s),
        ms(c.ack_p99_s),
    )?;
    writeln!(
        out,
        "  loop: period p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms, {} overruns in {} iterations; {}",
        snap.timing.p50_s * 1e3,
        snap.timing.p99_s * 1e3,
        snap.timing.max_s * 1e3,
        snap.timing.overruns,
        snap.timing.iterations,
        if snap.timing.realtime {
            "SCHED_FIFO"
        } else {
            "normal priority"
        }
    )?;
    let report = serde_json::json!({
        "mode": mode,
        "cycles": snap.cycles,
        "stage": snap.stage.name(),
        "fault": fault.as_ref().map(|f| f.1.clone()),
        "result": last_result.as_ref().map(|r| r.message.clone()).or_else(|| {
            stepped_done.map(|(n, total)| format!("stepped protocol: {n} of {total} steps"))
        }),
        "duration_s": t0.elapsed().as_secs_f64(),
        "frames_dropped": snap.dropped_frames,
        "loop": {
            "p50_ms": snap.timing.p50_s * 1e3,
            "p99_ms": snap.timing.p99_s * 1e3,
            "max_ms": snap.timing.max_s * 1e3,
            "overruns": snap.timing.overruns,
            "realtime": snap.timing.realtime,
        },
        "link": snap.link.counters.map(|c| serde_json::json!({
            "frames_received": c.frames_received, "crc_errors": c.crc_errors,
            "framing_errors": c.framing_errors, "retries": c.retries,
            "disconnects": c.disconnects, "resumes": c.resumes,
            "samples_received": c.samples_received, "samples_lost": c.samples_lost,
            "rejections": c.rejections, "watchdog_trips": c.watchdog_trips,
            "liveness_vents": c.liveness_vents,
            "ack_p50_ms": if c.ack_p50_s.is_finite() { Some(c.ack_p50_s * 1e3) } else { None },
            "ack_p99_ms": if c.ack_p99_s.is_finite() { Some(c.ack_p99_s * 1e3) } else { None },
            "board_protocol": c.board_protocol.map(|(a, b)| format!("{a}.{b}")),
            "can_check": c.can_check,
        })),
        "recording": snap.health.recording.state.label(),
    });
    if let Ok(mut r) = report_slot.lock() {
        *r = report.to_string();
    }
    runtime.shutdown();
    // A recording that stopped (a full disk, a failed write) is a failure of the command, not a
    // file to trust: say so and exit non-zero (the file so far is readable with `recover`).
    let recording = h.snapshot().health.recording;
    if let Some(p) = &a.mcap
        && matches!(
            recording.state,
            softworm_runtime::RecordingState::Stopped | softworm_runtime::RecordingState::DiskFull
        )
    {
        return Err(anyhow::anyhow!(
            "{}: {} ({}; what was written before is readable with `wormctl recover`)",
            p.display(),
            recording.detail,
            recording.state.label()
        ));
    }
    if let Some(p) = &a.mcap {
        writeln!(out, "wrote {}", p.display())?;
        if snap.dropped_frames > 0 {
            writeln!(
                out,
                "  {} frames not recorded (the disk fell behind)",
                snap.dropped_frames
            )?;
        }
    }
    match &fault {
        Some((_, f)) => Err(crate::error::run_failed(format!("the gait faulted: {f}"))),
        None => Ok(()),
    }
}

/// The configure step's reply as the command's outcome: a rig that refused (a transport
/// this machine cannot have, e.g. no SocketCAN) is bad input, anything else a failure.
fn configured(r: softworm_runtime::Reply, device_name: &str) -> Result<()> {
    use softworm_runtime::Refusal;
    let rejected = Some(Refusal::Rig(softworm_hal::RigErrorKind::Rejected));
    if r.ok {
        Ok(())
    } else if r.refusal == rejected {
        Err(bad_input(format!("{device_name}: {}", r.message)))
    } else {
        anyhow::bail!("{}", r.message)
    }
}

/// The stepped protocol's segment (its configured name) and its command changes
/// `(time s, pressure Pa)`, from the calibration's own protocol (`synth::Protocol`).
fn stepped_schedule(
    a: &DriveArgs,
    sc: &softworm_config::Scenario,
) -> Result<(String, Vec<(f64, f64)>)> {
    let names: Vec<&str> = sc.segments.iter().map(|s| s.name.as_str()).collect();
    let Some(name) = &a.segment else {
        return Err(bad_input(format!(
            "--protocol stepped needs --segment (one of: {})",
            names.join(", ")
        )));
    };
    let seg = sc
        .segments
        .iter()
        .find(|s| softworm_record::topics::same_segment(&s.name, name))
        .ok_or_else(|| {
            bad_input(format!(
                "--segment {name:?}: the worm has {}",
                names.join(", ")
            ))
        })?;
    let limit_kpa = seg.max_pressure_pa / 1e3;
    let max_kpa = a.max_kpa.unwrap_or(0.8 * limit_kpa);
    if !(max_kpa.is_finite() && max_kpa > 0.0 && max_kpa <= limit_kpa) {
        return Err(bad_input(format!(
            "--max-kpa must be above 0 and at most {}'s limit {limit_kpa:.1} kPa, got {max_kpa}",
            seg.name
        )));
    }
    if !(1..=50).contains(&a.steps) {
        return Err(bad_input(format!(
            "--steps must be 1 to 50, got {}",
            a.steps
        )));
    }
    if !(a.hold_s.is_finite() && (0.2..=600.0).contains(&a.hold_s)) {
        return Err(bad_input(format!(
            "--hold-s must be 0.2 to 600 s, got {}",
            a.hold_s
        )));
    }
    let cycles = if a.cycles == 0 { 4 } else { a.cycles as usize };
    if cycles > 100 {
        return Err(bad_input(format!(
            "--cycles must be at most 100 with --protocol stepped, got {cycles}"
        )));
    }
    let p = softworm_calibrate::synth::Protocol {
        max_pressure_pa: max_kpa * 1e3,
        steps: a.steps,
        cycles,
        hold_s: a.hold_s,
        // Only the command changes are used: one point per hold is enough.
        sample_hz: 1.0 / a.hold_s,
        ..softworm_calibrate::synth::Protocol::stepped(max_kpa * 1e3)
    };
    let mut changes: Vec<(f64, f64)> = Vec::new();
    for (t, cmd) in p.commands() {
        if changes.last().is_none_or(|(_, c)| *c != cmd) {
            changes.push((t, cmd));
        }
    }
    // The last hold ends one hold after its start.
    let end = changes.last().map_or(0.0, |(t, _)| t + a.hold_s);
    changes.push((end, f64::NAN));
    Ok((seg.name.clone(), changes))
}

/// How a stepped run ended: a fault (kind, message) if one came, and (steps done, steps).
type SteppedOutcome = (Option<(String, String)>, (usize, usize));

/// Runs the stepped schedule on the loop's wall clock: each change a `SetSegmentPressure`,
/// vent at the end or on Ctrl-C. Returns a fault if one came, and the steps done of all.
fn run_stepped(
    h: &softworm_runtime::Handle,
    events: &std::sync::mpsc::Receiver<softworm_runtime::Event>,
    stop: &AtomicBool,
    segment: &str,
    schedule: &[(f64, f64)],
    out: &mut impl Write,
) -> Result<SteppedOutcome> {
    use softworm_runtime::{Event, Request};
    let ask = |r: Request| {
        h.request_blocking(r, Duration::from_secs(15))
            .map_err(|e| anyhow::anyhow!("{e}"))
    };
    let total = schedule.len().saturating_sub(1);
    writeln!(
        out,
        "stepped protocol on {segment}: {total} steps, {:.1} s",
        schedule.last().map_or(0.0, |s| s.0)
    )?;
    let t0 = Instant::now();
    let mut done = 0usize;
    let mut fault = None;
    'run: for &(at_s, pressure_pa) in schedule {
        loop {
            if stop.load(Ordering::SeqCst) {
                break 'run;
            }
            while let Ok(e) = events.try_recv() {
                if let Event::Fault { kind, message } = e {
                    fault = Some((kind, message));
                    break 'run;
                }
            }
            let left = at_s - t0.elapsed().as_secs_f64();
            if left <= 0.0 {
                break;
            }
            std::thread::sleep(Duration::from_secs_f64(left.min(0.01)));
        }
        if pressure_pa.is_nan() {
            break;
        }
        let r = ask(Request::SetSegmentPressure {
            segment: segment.to_string(),
            pressure_pa,
        })?;
        if !r.ok {
            anyhow::bail!(
                "the step to {:.1} kPa was refused: {}",
                pressure_pa / 1e3,
                r.message
            );
        }
        done += 1;
    }
    let _ = ask(Request::Vent);
    Ok((fault, (done, total)))
}
