//! `wormctl drive`: the gait controller on a valve board (real, or `wormctl rig`), through
//! the driver, in real time. The same controller and configuration as `sim tube-run`.

use crate::error::bad_input;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use softworm_control::{Controller, Mode, Request};
use softworm_drivers::{
    BoardDriver, ChannelConfig, DriverConfig, SerialTransport, SlcanTransport, SocketCanTransport,
    Transport,
};
use softworm_firmware_proto::NodeId;
use softworm_hal::{Command, MAX_CHANNELS, PressureRig};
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
}

/// One sample's worth of a live run, for the recording thread.
/// Fixed-size, so the control loop does not allocate for it.
struct LiveFrame {
    time_ns: u64,
    /// Per segment (the first `segments` entries).
    measured_pa: [Option<f64>; MAX_CHANNELS],
    commanded_pa: [f64; MAX_CHANNELS],
    segments: usize,
    stage: &'static str,
}

enum ToRecorder {
    Frame(LiveFrame),
    Finish(String),
}

/// The recording thread: frames in, an MCAP file out. Returns how it ended.
fn spawn_recorder(
    path: &std::path::Path,
    names: Vec<String>,
    meta: std::collections::BTreeMap<String, String>,
) -> Result<(
    std::sync::mpsc::SyncSender<ToRecorder>,
    std::thread::JoinHandle<Result<()>>,
)> {
    use softworm_record::{WormFrame, WormRecorder};
    let file = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?,
    );
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut rec = WormRecorder::new(file, &refs, meta)
        .with_context(|| format!("cannot start {}", path.display()))?;
    // About 8 s of samples at 1 kHz: the writer only falls behind if the disk stalls.
    let (tx, rx) = std::sync::mpsc::sync_channel::<ToRecorder>(8192);
    let shown = path.display().to_string();
    let handle = std::thread::spawn(move || -> Result<()> {
        let mut report = String::from("{}");
        for m in rx {
            match m {
                ToRecorder::Frame(f) => rec.write(&WormFrame {
                    time_ns: f.time_ns,
                    measured_pa: &f.measured_pa[..f.segments],
                    commanded_pa: &f.commanded_pa[..f.segments],
                    cavity_pa: None,
                    positions_m: None,
                    stage: f.stage,
                    tip_contact: None,
                })?,
                ToRecorder::Finish(r) => {
                    report = r;
                    break;
                }
            }
        }
        rec.finish(&report)?
            .flush()
            .with_context(|| format!("cannot write {shown}"))?;
        Ok(())
    });
    Ok((tx, handle))
}

/// Connects, walks, vents, reports.
pub fn run(a: DriveArgs) -> Result<()> {
    if !(a.rate_hz.is_finite() && (10.0..=10_000.0).contains(&a.rate_hz)) {
        return Err(bad_input(format!(
            "--rate-hz must be 10 to 10000, got {}",
            a.rate_hz
        )));
    }
    let sc = crate::sim_cmd::load_scenario_file(a.config.as_deref())?;
    let node = NodeId::new(a.node)
        .ok_or_else(|| bad_input(format!("--node must be 0 to 15, got {}", a.node)))?;
    let transport: Box<dyn Transport> = match a.transport {
        Link::Serial => Box::new(SerialTransport::new(&a.device)),
        Link::Slcan => Box::new(SlcanTransport::new(&a.device, node)),
        Link::Socketcan => Box::new(SocketCanTransport::new(&a.device, node)),
    };
    let cfg = DriverConfig::new(
        sc.segments
            .iter()
            .map(|s| ChannelConfig {
                board_channel: s.channel as u8,
                max_pressure_pa: s.max_pressure_pa,
            })
            .collect(),
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the I/O runtime")?;
    let driver =
        BoardDriver::spawn_on(rt.handle(), transport, cfg).map_err(|e| bad_input(e.to_string()))?;
    let mut rig = driver.rig();
    let t = Instant::now();
    while !rig.is_connected() {
        // A transport this machine cannot have (e.g. no SocketCAN) stops the driver at once.
        if let softworm_drivers::ConnectionState::Stopped { reason } = rig.state() {
            return Err(bad_input(format!("{}: {reason}", a.device)));
        }
        if t.elapsed() > Duration::from_secs(5) {
            anyhow::bail!(
                "no board answered on {} within 5 s ({}); check that --transport matches the \
                 board (serial frames or SLCAN) and that it is powered and connected",
                a.device,
                rig.state()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while stopping is ignored: venting always completes.
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let recorder = match &a.mcap {
        Some(p) => {
            let meta = [
                ("source".to_string(), "wormctl drive".to_string()),
                ("device".to_string(), a.device.clone()),
                ("wormctl".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ]
            .into_iter()
            .collect();
            let names = sc.segments.iter().map(|s| s.name.clone()).collect();
            Some(spawn_recorder(p, names, meta)?)
        }
        None => None,
    };
    let mut frames_dropped = 0u64;
    // Live stamps are Unix time: the run's start plus the monotonic clock since.
    let unix_start_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut out = std::io::stdout().lock();
    let st = driver.stats();
    let protocol = st
        .board_protocol
        .map_or("?".into(), |(ma, mi)| format!("{ma}.{mi}"));
    let check = if st.can_check { ", CAN check on" } else { "" };
    writeln!(
        out,
        "connected to {} (board protocol {protocol}{check})",
        a.device
    )?;
    if let Some(caps) = driver.capabilities() {
        let limits: Vec<String> = caps
            .channels
            .iter()
            .map(|c| format!("{:.0}", c.max_pressure_pa / 1e3))
            .collect();
        writeln!(
            out,
            "board capabilities: hardware limits {} kPa, up to {} Hz, vacuum {:.0} kPa",
            limits.join("/"),
            caps.max_sample_rate_hz,
            caps.vacuum_limit_pa / 1e3
        )?;
    }
    let mut ctl = Controller::new(&sc.segments, sc.gait.clone());
    let t0 = Instant::now();
    ctl.request(Request::Start, 0.0);
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let mut next = t0;
    let mut last_cycles = 0;
    loop {
        let now = t0.elapsed().as_secs_f64();
        if stop.load(Ordering::SeqCst) && !matches!(ctl.mode(), Mode::Stopped | Mode::Faulted) {
            ctl.request(Request::Stop, now);
        }
        let sample = match rig.poll() {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("{e}");
                None
            }
        };
        let cmd = ctl.step(now, sample.as_ref());
        if let Err(e) = rig.send(&cmd) {
            tracing::debug!("{e}");
        }
        let st = ctl.status();
        if let (Some((tx, _)), Some(s)) = (&recorder, &sample) {
            let mut frame = LiveFrame {
                time_ns: unix_start_ns + (now * 1e9) as u64,
                measured_pa: [None; MAX_CHANNELS],
                commanded_pa: [0.0; MAX_CHANNELS],
                segments: sc.segments.len().min(MAX_CHANNELS),
                stage: st.stage.name(),
            };
            for (i, g) in sc.segments.iter().take(MAX_CHANNELS).enumerate() {
                frame.measured_pa[i] = s.pressure_pa.get(g.channel).copied().flatten();
                if g.channel < MAX_CHANNELS && !cmd.vented(g.channel) {
                    frame.commanded_pa[i] = cmd.setpoint_pa[g.channel];
                }
            }
            // Never block the control loop: a full queue drops the frame, and says so.
            if tx.try_send(ToRecorder::Frame(frame)).is_err() {
                frames_dropped += 1;
            }
        }
        if st.cycles != last_cycles {
            last_cycles = st.cycles;
            writeln!(out, "  cycle {} done at {:.1} s", st.cycles, now)?;
        }
        if matches!(st.mode, Mode::Done | Mode::Stopped | Mode::Faulted) {
            break;
        }
        // Enough cycles: stop through the controller, so it vents and says Stopped.
        if a.cycles > 0 && st.cycles >= a.cycles {
            ctl.request(Request::Stop, now);
        }
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let _ = rig.send(&Command::VENT_ALL);
    std::thread::sleep(Duration::from_millis(200));
    let st = ctl.status();
    let stats = driver.stats();
    writeln!(
        out,
        "{:?} after {:.1} s: {} cycles, stage {}",
        st.mode,
        t0.elapsed().as_secs_f64(),
        st.cycles,
        st.stage.name()
    )?;
    if let Some(f) = &st.fault {
        writeln!(out, "  FAULT {}: {f}", f.kind())?;
    }
    writeln!(
        out,
        "  link: {} frames in, {} CRC / {} framing errors, {} retries, {} disconnects; Ack p50 {}, p99 {}",
        stats.link.frames_received,
        stats.link.crc_errors,
        stats.link.framing_errors,
        stats.retries,
        stats.disconnects,
        latency(stats.ack_latency.p50),
        latency(stats.ack_latency.p99)
    )?;
    rt.block_on(driver.shutdown());
    if let (Some((tx, handle)), Some(p)) = (recorder, &a.mcap) {
        let report = serde_json::json!({
            "mode": format!("{:?}", st.mode),
            "cycles": st.cycles,
            "stage": st.stage.name(),
            "fault": st.fault.as_ref().map(|f| f.to_string()),
            "duration_s": t0.elapsed().as_secs_f64(),
            "frames_dropped": frames_dropped,
            "link": {
                "frames_received": stats.link.frames_received,
                "crc_errors": stats.link.crc_errors,
                "framing_errors": stats.link.framing_errors,
                "retries": stats.retries,
                "disconnects": stats.disconnects,
            },
        });
        // A recorder that already failed has hung up: its error comes from join below.
        let _ = tx.send(ToRecorder::Finish(report.to_string()));
        drop(tx);
        handle
            .join()
            .map_err(|_| anyhow::anyhow!("the recording thread panicked"))??;
        writeln!(out, "wrote {}", p.display())?;
        if frames_dropped > 0 {
            writeln!(
                out,
                "  {frames_dropped} frames not recorded (the disk fell behind)"
            )?;
        }
    }
    match &st.fault {
        Some(f) => Err(crate::error::run_failed(format!("the gait faulted: {f}"))),
        None => Ok(()),
    }
}

/// A latency for the summary: "0.17 ms", or "-" before any Ack.
fn latency(d: Option<Duration>) -> String {
    d.map_or("-".to_string(), |d| {
        format!("{:.2} ms", d.as_secs_f64() * 1e3)
    })
}
