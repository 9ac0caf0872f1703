//! `wormd`: the softworm daemon.
//!
//! Owns the process: argument parsing, the config file, the backend (the simulated worm or a
//! valve board), the recording folder, signals and exit codes. The control loop is
//! `softworm-runtime`'s; the ROS 2 node is `softworm-ros`'s, the iceoryx2 services are
//! `softworm-ipc`'s, the Foxglove live view `softworm-foxglove`'s. Nothing here decides a
//! pressure.
//!
//! Exit codes: 0 after SIGINT/SIGTERM (everything vented, the recording flushed); 2 for a bad
//! config or argument (nothing actuated); 1 for anything else.

mod config;
mod record;

use anyhow::{Context, Result};
use clap::Parser;
use config::{BackendKind, DaemonConfig};
use softworm_drivers::{
    BoardBackend, ChannelConfig, DriverConfig, SerialTransport, SlcanTransport, SocketCanTransport,
    Transport, TransportFactory,
};
use softworm_firmware_proto::NodeId;
use softworm_hal::RigBackend;
use softworm_runtime::{FrameSink, RealtimePolicy, Runtime, RuntimeConfig};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// The softworm daemon: runs the worm (the simulated one by default) and offers it as the
/// ROS 2 managed node `wormd` (lifecycle, topics, services, actions, parameters).
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Args {
    /// The daemon's configuration (default: config/wormd.toml, the simulated worm).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Check a configuration file (and the robot it names) and exit: 0 if valid, 2 if not.
    #[arg(long, value_name = "FILE")]
    check_config: Option<PathBuf>,
    /// Override `backend.speed` (sim only): the loop clock relative to the wall.
    #[arg(long)]
    speed: Option<f64>,
    /// Override `recording.folder`.
    #[arg(long)]
    record_dir: Option<PathBuf>,
    /// Do not record.
    #[arg(long)]
    no_record: bool,
    /// Override `ros.namespace` (an absolute ROS name, e.g. /worm2).
    #[arg(long)]
    namespace: Option<String>,
    /// Configure and activate at start (without a ROS 2 user to do it).
    #[arg(long)]
    autostart: bool,
}

/// A bad config or argument: exit code 2.
#[derive(Debug)]
struct BadInput(String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

fn default_config() -> PathBuf {
    // Next to the binary's workspace when run from the repository; else the working folder.
    let here = PathBuf::from("config/wormd.toml");
    if here.exists() {
        return here;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/wormd.toml")
}

/// Everything a run needs, checked.
struct Prepared {
    cfg: DaemonConfig,
    scenario: softworm_sim::Scenario,
    config_text: String,
    robot_text: Option<(String, String)>,
}

/// A configuration file's text, refused past the formats' input cap (1 MiB) with the path.
fn read_capped(p: &Path) -> Result<String, String> {
    let f = std::fs::File::open(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
    softworm_formats::limits::read_text_capped(f, softworm_formats::limits::MAX_TEXT_INPUT_BYTES)
        .map_err(|e| format!("{}: {e}", p.display()))
}

fn prepare(path: &Path) -> Result<Prepared> {
    let cfg = DaemonConfig::load(path).map_err(|e| bad(e.0))?;
    let config_text = std::fs::read_to_string(path).unwrap_or_default();
    let robot = config::robot_path(path, &cfg);
    let (scenario, robot_text) = match &robot {
        None => (softworm_sim::Scenario::paper_worm(), None),
        Some(p) => {
            let text =
                read_capped(p).map_err(|e| bad(format!("{}: robot.worm: {e}", path.display())))?;
            let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
            let (sc, warnings) =
                softworm_sim::load_scenario_with_warnings(&text, &|f| read_capped(&dir.join(f)))
                    .map_err(|e| bad(format!("{}: {e}", p.display())))?;
            for w in warnings {
                tracing::warn!("{}: {w}", p.display());
            }
            let name = p
                .file_name()
                .map_or("worm.toml".to_string(), |n| n.to_string_lossy().to_string());
            (sc, Some((name, text)))
        }
    };
    let mut scenario = scenario;
    for (segment, file) in &cfg.robot.calibrated {
        let names: Vec<String> = scenario.segments.iter().map(|s| s.name.clone()).collect();
        let i = softworm_runtime::find_segment(&names, segment).ok_or_else(|| {
            bad(format!(
                "{}: robot.calibrated: unknown segment {segment:?}; the worm has: {}",
                path.display(),
                names.join(", ")
            ))
        })?;
        let p = config::relative_to(path, file);
        let text = read_capped(&p).map_err(|e| {
            bad(format!(
                "{}: robot.calibrated.{segment}: {e}",
                path.display()
            ))
        })?;
        let parsed = softworm_formats::parse_actuator(&text)
            .map_err(|e| bad(format!("{}: {e}", p.display())))?;
        scenario.believe(i, parsed.params);
        tracing::info!("{}: planned with the calibrated {}", names[i], p.display());
    }
    // The controller must be able to plan with this robot before anything is connected.
    // (Planning includes the twister's angles, which `plan_error` alone does not check.)
    let ctl = softworm_control::Controller::new(&scenario.segments, scenario.gait.clone());
    if let Some(f) = ctl.status().fault {
        return Err(bad(format!(
            "{}: the gait cannot be planned: {f}",
            robot.as_deref().unwrap_or(path).display()
        )));
    }
    Ok(Prepared {
        cfg,
        scenario,
        config_text,
        robot_text,
    })
}

/// Every segment's declared actuator (the controller's, in the tube it works in) as actuator
/// TOML text, for the recording's `softworm.actuators` record.
fn declared_actuators(
    segments: &[softworm_control::SegmentSpec],
) -> std::collections::BTreeMap<String, String> {
    segments
        .iter()
        .map(|s| {
            let mut file = softworm_formats::ActuatorFile::from_params(&s.actuator);
            file.name = Some(s.name.clone());
            (s.name.clone(), softworm_formats::to_toml(&file))
        })
        .collect()
}

fn backend(p: &Prepared) -> Result<Box<dyn RigBackend>> {
    let b = &p.cfg.backend;
    if b.kind == BackendKind::Sim {
        return Ok(Box::new(softworm_runtime::SimBackend::new(
            p.scenario.plant.clone(),
        )));
    }
    let node = NodeId::new(b.node_id).ok_or_else(|| bad("backend.node_id must be 0 to 15"))?;
    let (kind, device) = (b.kind, b.device.clone());
    let make: TransportFactory = Box::new(move || -> Box<dyn Transport> {
        match kind {
            BackendKind::Slcan => Box::new(SlcanTransport::new(&device, node)),
            BackendKind::Socketcan => Box::new(SocketCanTransport::new(&device, node)),
            _ => Box::new(SerialTransport::new(&device)),
        }
    });
    let cfg = DriverConfig::new(
        p.scenario
            .segments
            .iter()
            .map(|s| ChannelConfig {
                board_channel: s.channel as u8,
                max_pressure_pa: s.max_pressure_pa,
            })
            .collect(),
    );
    cfg.validate().map_err(|e| bad(e.to_string()))?;
    let mut backend = BoardBackend::new(make, cfg, Duration::from_secs_f64(b.connect_timeout_s));
    let prio = p.cfg.control.realtime_priority;
    if prio > 0 {
        // The heartbeat and reader threads must not starve (the board vents after 300 ms
        // of silence): just below the control loop.
        let prio = prio.saturating_sub(10).max(1);
        backend = backend.on_thread_start(Arc::new(move || {
            let _ = softworm_runtime::promote_current_thread(prio);
        }));
    }
    Ok(Box::new(backend))
}

fn run(args: Args) -> Result<()> {
    if let Some(p) = &args.check_config {
        let prep = prepare(p)?;
        println!(
            "{}: valid ({:?} backend, {} segments, ROS 2 {}, iceoryx2 {}, recording {})",
            p.display(),
            prep.cfg.backend.kind,
            prep.scenario.segments.len(),
            if prep.cfg.ros.enabled { "on" } else { "off" },
            if prep.cfg.ipc.enabled { "on" } else { "off" },
            if prep.cfg.recording.enabled {
                "on"
            } else {
                "off"
            }
        );
        return Ok(());
    }
    let path = args.config.clone().unwrap_or_else(default_config);
    let mut prep = prepare(&path)?;
    if let Some(s) = args.speed {
        if prep.cfg.backend.kind != BackendKind::Sim && s != 1.0 {
            return Err(bad(
                "--speed is for the sim backend only; a board runs at 1",
            ));
        }
        if !(s.is_finite() && (0.01..=100.0).contains(&s)) {
            return Err(bad(format!("--speed must be 0.01 to 100, got {s}")));
        }
        prep.cfg.backend.speed = s;
    }
    if let Some(d) = &args.record_dir {
        prep.cfg.recording.folder = d.clone();
    }
    if args.no_record {
        prep.cfg.recording.enabled = false;
    }
    if let Some(ns) = &args.namespace {
        // The same check as the file's key.
        let mut c = prep.cfg.clone();
        c.ros.namespace = ns.clone();
        c.check_namespace("").map_err(|_| {
            bad(format!(
                "--namespace must be an absolute ROS name such as /softworm, got {ns:?}"
            ))
        })?;
        prep.cfg.ros.namespace = ns.clone();
    }
    let names: Vec<String> = prep
        .scenario
        .segments
        .iter()
        .map(|s| s.name.clone())
        .collect();
    let handle_slot: Arc<OnceLock<softworm_runtime::Handle>> = Arc::new(OnceLock::new());
    let recorder: Option<Box<dyn FrameSink>> = if prep.cfg.recording.enabled {
        let mut att = vec![("wormd.toml".to_string(), prep.config_text.clone())];
        att.extend(prep.robot_text.clone());
        let mut sink = record::DaemonSink::new(
            &prep.cfg.recording,
            &prep.cfg.ros.namespace,
            &prep.cfg.ros.node_name,
            &names,
            prep.cfg.ros.state_hz,
            att,
            handle_slot.clone(),
        )?;
        sink.declare_actuators(declared_actuators(&prep.scenario.segments))?;
        tracing::info!("recording into {}", sink.folder.display());
        Some(Box::new(sink))
    } else {
        None
    };
    let rig = backend(&prep)?;
    let runtime = Runtime::spawn(
        RuntimeConfig {
            segments: prep.scenario.segments.clone(),
            gait: prep.scenario.gait.clone(),
            rate_hz: prep.cfg.control.rate_hz,
            speed: prep.cfg.backend.speed,
            realtime: RealtimePolicy {
                fifo_priority: prep.cfg.control.realtime_priority,
                lock_memory: prep.cfg.control.lock_memory,
                spin_us: prep.cfg.control.spin_us,
            },
            recorder,
            autostart: args.autostart,
        },
        rig,
    )
    .map_err(|e| bad(e.to_string()))?;
    let _ = handle_slot.set(runtime.handle());
    if args.autostart {
        // "ready" means ready: configured (the gait planned, the board answered) and active.
        wait_active(&runtime.handle(), prep.cfg.backend.connect_timeout_s + 60.0)?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;
    }
    let ros = start_ros(&prep, runtime.handle())?;
    let ipc = start_ipc(&prep, runtime.handle())?;
    let live = start_live_view(&prep, runtime.handle())?;
    tracing::info!(
        "wormd running: {:?} backend, speed {}, namespace {}",
        prep.cfg.backend.kind,
        prep.cfg.backend.speed,
        prep.cfg.ros.namespace
    );
    say(&format!(
        "wormd: ready ({} backend{})",
        format!("{:?}", prep.cfg.backend.kind).to_lowercase(),
        live.as_ref().map_or(String::new(), |l| format!(
            ", foxglove ws://{}:{}",
            prep.cfg.foxglove.bind,
            l.port()
        ))
    ));
    while !stop.load(Ordering::SeqCst) && !runtime.finished() {
        std::thread::sleep(Duration::from_millis(20));
    }
    tracing::info!("stopping: venting, flushing the recording");
    let before = runtime.handle().snapshot();
    if let Some(node) = ros {
        node.stop();
    }
    if let Some(ipc) = ipc {
        ipc.stop();
    }
    if let Some(live) = live {
        live.stop();
    }
    runtime.shutdown();
    let linked = matches!(
        before.lifecycle,
        softworm_runtime::Lifecycle::Inactive | softworm_runtime::Lifecycle::Active
    );
    if !linked || before.link.connected {
        say("wormd: stopped, everything vented");
    } else {
        // The vent went out on a link that was down: only the board's watchdog vents now.
        say(&format!(
            "wormd: stopped; the vent was sent but the board link was down ({}): the board's watchdog vents it 300 ms after the last heartbeat",
            before.link.status
        ));
    }
    Ok(())
}

/// Waits for `--autostart`'s configure and activate; a configure that failed is an error.
fn wait_active(h: &softworm_runtime::Handle, limit_s: f64) -> Result<()> {
    let t0 = std::time::Instant::now();
    loop {
        let s = h.snapshot();
        if s.lifecycle == softworm_runtime::Lifecycle::Active {
            return Ok(());
        }
        if s.link.status.starts_with("configure failed") {
            anyhow::bail!("{}", s.link.status);
        }
        if t0.elapsed().as_secs_f64() > limit_s {
            anyhow::bail!(
                "not active {limit_s:.0} s after start (lifecycle {}, link {})",
                s.lifecycle.label(),
                s.link.status
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A line on stdout for whoever started the daemon; a closed stdout is no reason to fail.
fn say(line: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// The ROS 2 node, if enabled: the config's names and rates, the environment's domain and
/// discovery range (as a ROS user expects).
fn start_ros(p: &Prepared, h: softworm_runtime::Handle) -> Result<Option<softworm_ros::RosNode>> {
    if !p.cfg.ros.enabled {
        return Ok(None);
    }
    let mut o = softworm_ros::RosOptions::from_env().map_err(|e| bad(e.to_string()))?;
    o.namespace = p.cfg.ros.namespace.clone();
    o.node_name = p.cfg.ros.node_name.clone();
    o.rates = softworm_ros::Rates {
        pressure_hz: p.cfg.ros.pressure_hz,
        state_hz: p.cfg.ros.state_hz,
        diagnostics_hz: p.cfg.ros.diagnostics_hz,
    };
    o.recording = p
        .cfg
        .recording
        .enabled
        .then(|| p.cfg.recording.folder.display().to_string());
    tracing::info!(
        "ROS 2 node {}/{} on domain {}{}",
        o.namespace,
        o.node_name,
        o.domain_id,
        if o.localhost_only {
            ", loopback only"
        } else {
            ""
        }
    );
    let node = softworm_ros::RosNode::start(h, o).context("starting the ROS 2 node")?;
    Ok(Some(node))
}

/// The iceoryx2 services, if enabled.
fn start_ipc(p: &Prepared, h: softworm_runtime::Handle) -> Result<Option<softworm_ipc::IpcServer>> {
    if !p.cfg.ipc.enabled {
        return Ok(None);
    }
    let gait = &p.scenario.gait;
    let mut o = softworm_ipc::IpcOptions::new(
        p.scenario
            .segments
            .iter()
            .map(|s| s.max_pressure_pa)
            .collect(),
        (
            gait.hole_offset_estimate_rad,
            gait.hole_offset_tolerance_rad,
        ),
    );
    o.prefix = p.cfg.ipc.service_prefix.clone();
    o.publish_hz = p.cfg.control.rate_hz;
    o.heartbeat_timeout_s = p.cfg.ipc.heartbeat_timeout_s;
    let server = softworm_ipc::IpcServer::start(h, o).context("starting the iceoryx2 services")?;
    tracing::info!(
        "iceoryx2 services {0}/state, {0}/command, {0}/events (heartbeat {1} ms)",
        p.cfg.ipc.service_prefix,
        p.cfg.ipc.heartbeat_timeout_s * 1e3
    );
    Ok(Some(server))
}

/// The Foxglove live view, if enabled (loopback unless the config says otherwise).
fn start_live_view(
    p: &Prepared,
    h: softworm_runtime::Handle,
) -> Result<Option<softworm_foxglove::LiveView>> {
    let f = &p.cfg.foxglove;
    if !f.enabled {
        return Ok(None);
    }
    let live = softworm_foxglove::LiveView::start(
        h,
        softworm_foxglove::LiveViewOptions {
            bind: f.bind.clone(),
            port: f.port,
            rate_hz: f.rate_hz,
        },
    )?;
    let loopback = f
        .bind
        .parse::<std::net::IpAddr>()
        .is_ok_and(|a| a.is_loopback());
    if loopback {
        tracing::info!("foxglove live view on ws://{}:{}", f.bind, live.port());
    } else {
        tracing::warn!(
            "foxglove live view on ws://{}:{}: reachable from the network (foxglove.bind)",
            f.bind,
            live.port()
        );
    }
    Ok(Some(live))
}

fn main() {
    let log = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // DDS discovery chatter (RustDDS, ros2-client) only when it is an error.
                .unwrap_or_else(|_| {
                    tracing_subscriber::EnvFilter::new("info,rustdds=error,ros2_client=error")
                }),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    log.init();
    let args = Args::parse();
    if let Err(e) = run(args) {
        eprintln!("wormd: {e:#}");
        let code = if e.downcast_ref::<BadInput>().is_some() {
            2
        } else {
            1
        };
        std::process::exit(code);
    }
}
