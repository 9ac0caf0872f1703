//! `wormctl drive`: the gait controller on a valve board (real, or `wormctl rig`), through
//! the driver, in real time. The same controller and configuration as `sim tube-run`.

use crate::error::bad_input;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use softworm_drivers::{
    BoardBackend, ChannelConfig, DriverConfig, SerialTransport, SlcanTransport, SocketCanTransport,
    Transport, TransportFactory,
};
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
}

/// Arguments of `wormctl drive`.
#[derive(Debug, Args)]
pub struct DriveArgs {
    /// Link to the board.
    #[arg(long, value_enum)]
    transport: Link,
    /// Serial device (serial, slcan) or interface name (socketcan).
    #[arg(long)]
    device: String,
    /// CAN node id of the board (slcan, socketcan).
    #[arg(long, default_value_t = 0)]
    node: u8,
    /// Robot and gait (`worm.toml`); default: the built-in worm.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Stop after this many crawl cycles (0 = until the end plate, a fault, or Ctrl-C).
    #[arg(long, default_value_t = 0)]
    cycles: u32,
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
}

/// Connects, walks, vents, reports: the runtime's loop on the board, driven by goals.
pub fn run(a: DriveArgs) -> Result<()> {
    use softworm_runtime::{
        Event, GoalKind, Handle, McapSink, RealtimePolicy, ReportSlot, Request, Runtime,
        RuntimeConfig, Transition,
    };
    // The recording streams while the gait runs (a killed drive leaves a file `wormctl
    // recover` can repair), so it is not staged; its path is still checked first.
    if let Some(p) = &a.mcap {
        let inputs: Vec<&std::path::Path> = a.config.as_deref().into_iter().collect();
        crate::output::check_outputs(&[("--mcap", p)], &inputs)?;
    }
    if !(a.rate_hz.is_finite() && (10.0..=10_000.0).contains(&a.rate_hz)) {
        return Err(bad_input(format!(
            "--rate-hz must be 10 to 10000, got {}",
            a.rate_hz
        )));
    }
    let sc = crate::sim_cmd::load_scenario_file(a.config.as_deref())?;
    let node = NodeId::new(a.node)
        .ok_or_else(|| bad_input(format!("--node must be 0 to 15, got {}", a.node)))?;
    let (kind, device) = (a.transport, a.device.clone());
    let make: TransportFactory = Box::new(move || -> Box<dyn Transport> {
        match kind {
            Link::Serial => Box::new(SerialTransport::new(&device)),
            Link::Slcan => Box::new(SlcanTransport::new(&device, node)),
            Link::Socketcan => Box::new(SocketCanTransport::new(&device, node)),
        }
    });
    let cfg = DriverConfig::new(
        sc.segments
            .iter()
            .map(|s| ChannelConfig {
                board_channel: s.channel as u8,
                max_pressure_pa: s.max_pressure_pa,
            })
            .collect(),
    );
    cfg.validate().map_err(|e| bad_input(e.to_string()))?;
    let realtime = if a.no_realtime {
        RealtimePolicy::OFF
    } else {
        RealtimePolicy::default()
    };
    let mut backend = BoardBackend::new(make, cfg, Duration::from_secs(5));
    if realtime.fifo_priority > 0 {
        // The driver's heartbeat and reader must not starve either (the board vents after
        // 300 ms of silence): just below the control loop. Refusal is said by the loop.
        let prio = realtime.fifo_priority.saturating_sub(10).max(1);
        backend = backend.on_thread_start(Arc::new(move || {
            let _ = softworm_runtime::promote_current_thread(prio);
        }));
    }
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
                ("device".to_string(), a.device.clone()),
                ("wormctl".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ]
            .into_iter()
            .collect();
            Some(Box::new(
                McapSink::new(file, &names, meta, report_slot.clone())
                    .map_err(|e| anyhow::anyhow!("cannot start {}: {e}", p.display()))?,
            ))
        }
        None => None,
    };
    let runtime = Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: a.rate_hz,
            speed: 1.0,
            realtime,
            recorder,
            autostart: false,
        },
        Box::new(backend),
    )
    .map_err(|e| bad_input(e.to_string()))?;
    let h = runtime.handle();
    let events = h.subscribe(4096);
    let ask = |h: &Handle, r: Request| {
        h.request_blocking(r, Duration::from_secs(15))
            .map_err(|e| anyhow::anyhow!("{e}"))
    };
    let r = ask(&h, Request::Lifecycle(Transition::Configure))?;
    if !r.ok {
        // A transport this machine cannot have (e.g. no SocketCAN) is refused at once.
        if r.message.contains("rejected") || r.message.contains("driver stopped") {
            return Err(bad_input(format!("{}: {}", a.device, r.message)));
        }
        anyhow::bail!("{}", r.message);
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while stopping is ignored: venting always completes.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let mut out = std::io::stdout().lock();
    // What the board said about itself (protocol 1.1 reports capabilities).
    let snap = h.snapshot();
    let stat = |k: &str| {
        snap.link
            .stats
            .iter()
            .find(|(n, _)| n == k)
            .map(|(_, v)| v.clone())
    };
    writeln!(
        out,
        "connected to {} (board protocol {}{})",
        a.device,
        stat("board_protocol").unwrap_or_else(|| "?".into()),
        if stat("can_check").as_deref() == Some("true") {
            ", CAN check on"
        } else {
            ""
        }
    )?;
    if let Some(c) = stat("capabilities") {
        writeln!(out, "board capabilities: {c}")?;
    }
    let t0 = Instant::now();
    ask(&h, Request::Lifecycle(Transition::Activate))?;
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
    let mut fault: Option<(String, String)> = None;
    let mut cycles_done = 0u32;
    let mut last_result = None;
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
    let snap = h.snapshot();
    let mode = if fault.is_some() {
        "Faulted".to_string()
    } else {
        let m = snap.mode;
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
        snap.stage
    )?;
    if let Some((kind, message)) = &fault {
        writeln!(out, "  FAULT {kind}: {message}")?;
    }
    let stat = |k: &str| {
        snap.link
            .stats
            .iter()
            .find(|(n, _)| n == k)
            .map_or("-".to_string(), |(_, v)| v.clone())
    };
    writeln!(
        out,
        "  link: {} frames in, {} CRC / {} framing errors, {} retries, {} disconnects; Ack p50 {} ms, p99 {} ms",
        stat("frames_received"),
        stat("crc_errors"),
        stat("framing_errors"),
        stat("retries"),
        stat("disconnects"),
        stat("ack_p50_ms"),
        stat("ack_p99_ms"),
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
        "stage": snap.stage,
        "fault": fault.as_ref().map(|f| f.1.clone()),
        "result": last_result.as_ref().map(|r| r.message.clone()),
        "duration_s": t0.elapsed().as_secs_f64(),
        "frames_dropped": snap.dropped_frames,
        "loop": {
            "p50_ms": snap.timing.p50_s * 1e3,
            "p99_ms": snap.timing.p99_s * 1e3,
            "max_ms": snap.timing.max_s * 1e3,
            "overruns": snap.timing.overruns,
            "realtime": snap.timing.realtime,
        },
        "link": snap.link.stats.iter().cloned().collect::<std::collections::BTreeMap<_, _>>(),
    });
    if let Ok(mut r) = report_slot.lock() {
        *r = report.to_string();
    }
    runtime.shutdown();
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
