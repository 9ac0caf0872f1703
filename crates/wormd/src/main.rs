#![doc = include_str!("../README.md")]

mod config;
mod locks;
mod record;
mod ros_cli;
mod signals;

use anyhow::{Context, Result};
use clap::Parser;
use config::{BackendKind, DaemonConfig};
use signals::Signals;
use softworm_firmware_proto::NodeId;
use softworm_ros::ros_args;
use softworm_runtime::{
    Handle, Lifecycle, RealtimePolicy, Request, RestartPolicy, Runtime, Supervision, TestHooks,
    Transition, Tunables,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Exit code of a run that could not go on (sysexits' EX_SOFTWARE): vented, reported.
const EXIT_FATAL: i32 = 70;

/// The softworm daemon: runs the worm (the simulated one by default) and offers it as the
/// ROS 2 managed node `wormd` (lifecycle, topics, services, actions, parameters).
#[derive(Debug, Parser)]
#[command(
    version,
    about,
    long_about = None,
    after_help = "ROS 2 arguments, as a ROS 2 node takes them (after the daemon's own):\n  \
    --ros-args [-p NAME:=VALUE] [--params-file FILE.yaml] [-r __node:=NAME] [-r __ns:=/NS] \
    [--log-level LEVEL] [--]\n\
    Parameters: stroke_m, rate_limit_pa_per_s, settle_dwell_s, settle_band_pa, \
    friction_safety_factor (doubles, SI), gait_mode (sequential | timed). Later values win: \
    worm.toml, wormd.toml's robot.gait_mode and [parameters], then -p and --params-file in \
    the order given.\n\
    Exit codes: 0 stopped by a signal or a shutdown (vented), 1 a failure at start (said), \
    2 bad config or argument, 70 could not go on (vented)."
)]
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
    /// `use_sim_time`'s start value (`--ros-args`, `[parameters]`).
    use_sim_time: bool,
    scenario: softworm_config::Scenario,
    config_text: String,
    robot_text: Option<(String, String)>,
}

/// A configuration file's text, refused past the formats' input cap (1 MiB) with the path.
fn read_capped(p: &Path) -> Result<String, String> {
    softworm_runtime::input::read_text_file(p, softworm_formats::limits::MAX_TEXT_INPUT_BYTES)
        .map_err(|e| format!("cannot read {}: {e}", p.display()))
}

fn prepare(path: &Path) -> Result<Prepared> {
    let cfg = DaemonConfig::load(path).map_err(|e| bad(e.0))?;
    let config_text = std::fs::read_to_string(path).unwrap_or_default();
    let robot = config::robot_path(path, &cfg);
    let (scenario, robot_text) = match &robot {
        None => (softworm_config::Scenario::paper_worm(), None),
        Some(p) => {
            let text =
                read_capped(p).map_err(|e| bad(format!("{}: robot.worm: {e}", path.display())))?;
            let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
            let (sc, warnings) =
                softworm_config::load_scenario_with_warnings(&text, &|f| read_capped(&dir.join(f)))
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
    if let Some(mode) = softworm_control::GaitMode::parse(cfg.robot.gait_mode.trim()) {
        scenario.gait.mode = mode;
    }
    // The simulated worm's lines and their lags from its rig (a board's must be given),
    // and the plan checked before anything is connected.
    let readied =
        softworm_assembly::ready_robot(&mut scenario, &rig_choice(&cfg)?).map_err(|e| {
            bad(format!(
                "{}: {e}",
                robot.as_deref().unwrap_or(path).display()
            ))
        })?;
    if let Some((fill, vent)) = readied.measured_lags_s {
        tracing::info!(
            "supply-line lags measured on the simulated rig (for the timed gait): fill {fill:?} s, vent {vent:?} s"
        );
    }
    let prep = Prepared {
        cfg,
        use_sim_time: false,
        scenario,
        config_text,
        robot_text,
    };
    check_names(&prep, path)?;
    Ok(prep)
}

/// The names DDS must carry (the namespace, the node, the segments' topics).
fn check_names(p: &Prepared, path: &Path) -> Result<()> {
    if !p.cfg.ros.enabled {
        return Ok(());
    }
    let segments: Vec<String> = p
        .scenario
        .segments
        .iter()
        .map(|s| softworm_record::topics::component(&s.name))
        .collect();
    softworm_ros::check_dds_names(&p.cfg.ros.namespace, &p.cfg.ros.node_name, &segments)
        .map_err(|e| bad(format!("{}: ros.namespace: {e}", path.display())))
}

/// The rig `wormd.toml`'s `[backend]` names.
fn rig_choice(cfg: &DaemonConfig) -> Result<softworm_assembly::RigChoice> {
    use softworm_assembly::{BoardLink, RigChoice};
    let b = &cfg.backend;
    let link = match b.kind {
        BackendKind::Sim => return Ok(RigChoice::Sim),
        BackendKind::Slcan => BoardLink::Slcan,
        BackendKind::Socketcan => BoardLink::SocketCan,
        _ => BoardLink::Serial,
    };
    Ok(RigChoice::Board {
        link,
        device: b.device.clone(),
        node: NodeId::new(b.node_id).ok_or_else(|| bad("backend.node_id must be 0 to 15"))?,
        connect_timeout_s: b.connect_timeout_s,
    })
}

/// What runs, for an orderly end whatever moment the end comes.
#[derive(Default)]
struct Running {
    runtime: Option<Runtime>,
    safety: Option<softworm_ipc::SafetyServer>,
    ros: Option<softworm_ros::RosNode>,
    ipc: Option<softworm_ipc::IpcServer>,
    live: Option<softworm_foxglove::LiveView>,
    _locks: Option<locks::Held>,
}

impl Running {
    /// Vents first, then takes the surfaces down, then the loop (which vents again, closes the
    /// link and flushes the recording). `Some(false)` when a stuck control thread had to be
    /// left behind (the emergency path vented; the recording was closed).
    fn stop(&mut self) -> Option<bool> {
        let h = self.runtime.as_ref().map(Runtime::handle);
        if let Some(h) = &h {
            let _ = h.request(Request::Vent);
        }
        if let Some(n) = self.ros.take() {
            n.stop();
        }
        if let Some(i) = self.ipc.take() {
            i.stop();
        }
        if let Some(l) = self.live.take() {
            l.stop();
        }
        let done = self.runtime.take().map(|rt| {
            if rt.fatal().is_some() {
                rt.shutdown_within(Duration::from_millis(500))
            } else {
                rt.shutdown();
                true
            }
        });
        if let Some(s) = self.safety.take() {
            s.stop();
        }
        done
    }
}

/// How a run ended.
enum End {
    /// A stopping signal (its name), or a shutdown transition.
    Stopped(&'static str),
    /// The run could not go on.
    Fatal(String),
}

/// `--ros-args` over the prepared config: the node's name and namespace, then the
/// parameters (with `wormd.toml`'s `[parameters]`), planned with the model as a
/// `set_parameters` call would be; a value it refuses is exit 2 with its source.
fn apply_ros_args(prep: &mut Prepared, items: &[ros_args::Item]) -> Result<()> {
    ros_cli::apply_names(&mut prep.cfg, items).map_err(bad)?;
    if !items.is_empty() {
        check_names(prep, Path::new("--ros-args"))?;
    }
    let base = Tunables::of(&prep.scenario.segments, &prep.scenario.gait);
    let a = ros_cli::apply_parameters(&prep.cfg, base, items, &|p: &Path| read_capped(p))
        .map_err(bad)?;
    prep.use_sim_time = a.use_sim_time;
    let (t, applied) = (a.tunables, a.lines);
    if t != base {
        let (segments, gait, _) = t
            .planned(&prep.scenario.segments, &prep.scenario.gait)
            .map_err(|e| bad(format!("parameters ({}): {e}", applied.join("; "))))?;
        prep.scenario.segments = segments;
        prep.scenario.gait = gait;
    }
    for a in &applied {
        tracing::info!("parameter {a}");
    }
    Ok(())
}

fn run(args: Args, ros_items: &[ros_args::Item], signals: &Signals) -> Result<i32> {
    if let Some(p) = &args.check_config {
        let mut prep = prepare(p)?;
        apply_ros_args(&mut prep, ros_items)?;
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
        return Ok(0);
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
        check_names(&prep, Path::new("--namespace"))?;
    }
    apply_ros_args(&mut prep, ros_items)?;
    let hooks = match std::env::var("SOFTWORM_TEST_HOOKS") {
        Ok(v) if !v.trim().is_empty() => {
            let h = TestHooks::parse(&v).map_err(|e| bad(format!("SOFTWORM_TEST_HOOKS: {e}")))?;
            tracing::warn!("SOFTWORM_TEST_HOOKS={v}: faults will be injected on purpose");
            h
        }
        _ => TestHooks::default(),
    };
    let mut running = Running::default();
    let end = start_and_serve(&prep, &args, hooks, signals, &mut running);
    let end = match end {
        Ok(e) => e,
        Err(e) => {
            // Start-up failed after something ran: end it in order, then report.
            running.stop();
            return Err(e);
        }
    };
    let before = running.runtime.as_ref().map(|r| r.handle().snapshot());
    let clean = running.stop();
    match end {
        End::Stopped(why) => {
            let linked = before
                .as_ref()
                .is_some_and(|b| matches!(b.lifecycle, Lifecycle::Inactive | Lifecycle::Active));
            let link_ok = before.as_ref().is_none_or(|b| b.link.connected);
            if !linked || link_ok {
                say(&format!("wormd: stopped ({why}), everything vented"));
            } else {
                // The vent went out on a link that was down: only the board's watchdog vents now.
                say(&format!(
                    "wormd: stopped ({why}); the vent was sent but the board link was down ({}): \
                     the board's watchdog vents it 300 ms after the last heartbeat",
                    before
                        .map(|b| b.link.status.to_string())
                        .unwrap_or_default()
                ));
            }
            Ok(0)
        }
        End::Fatal(why) => {
            say(&format!(
                "wormd: stopped: {why}; everything vented{}",
                if clean == Some(false) {
                    " through the emergency path (the control thread did not end)"
                } else {
                    ""
                }
            ));
            eprintln!("wormd: {why}");
            Ok(EXIT_FATAL)
        }
    }
}

/// Starts everything in the order that keeps the promises (names claimed before anything
/// is recorded or actuated; a signal at any step ends it in order), then serves until a
/// signal, a shutdown or a fatal condition.
fn start_and_serve(
    prep: &Prepared,
    args: &Args,
    hooks: TestHooks,
    signals: &Signals,
    running: &mut Running,
) -> Result<End> {
    let stopped = || signals.received().map(End::Stopped);
    // One daemon per name on this machine.
    let mut keys = Vec::new();
    if prep.cfg.ipc.enabled {
        keys.push(("the iceoryx2 prefix", prep.cfg.ipc.service_prefix.clone()));
    }
    if prep.cfg.ros.enabled {
        let domain = softworm_ros::RosOptions::from_env()
            .map_err(|e| bad(e.to_string()))?
            .domain_id;
        keys.push((
            "the ROS name",
            format!(
                "ros-domain{domain}{}/{}",
                prep.cfg.ros.namespace, prep.cfg.ros.node_name
            ),
        ));
    }
    running._locks = Some(locks::claim(&keys).map_err(bad)?);
    if let Some(e) = stopped() {
        return Ok(e);
    }
    let sv = &prep.cfg.supervision;
    let supervision = Supervision {
        stall_timeout_s: sv.stall_timeout_s,
        stall_exit_s: sv.stall_exit_s,
        session_timeout_s: prep.cfg.ipc.heartbeat_timeout_s,
        manual_hold_s: sv.manual_hold_s,
    };
    let restart = RestartPolicy {
        max_restarts: sv.surface_restarts,
        ..RestartPolicy::default()
    };
    let realtime = RealtimePolicy {
        fifo_priority: prep.cfg.control.realtime_priority,
        lock_memory: prep.cfg.control.lock_memory,
        spin_us: prep.cfg.control.spin_us,
    };
    let rig = softworm_assembly::backend(
        &prep.scenario,
        &rig_choice(&prep.cfg)?,
        realtime,
        &supervision,
    )
    .map_err(|e| bad(e.to_string()))?;
    let runtime = Runtime::spawn(
        softworm_assembly::runtime_config(
            &prep.scenario,
            softworm_assembly::LoopSettings {
                rate_hz: prep.cfg.control.rate_hz,
                speed: prep.cfg.backend.speed,
                realtime,
                supervision,
                test_hooks: hooks,
                // Attached below, once the names are ours: nothing is recorded before.
                recorder: None,
            },
        ),
        rig,
    )
    .map_err(|e| bad(e.to_string()))?;
    let h = runtime.handle();
    running.runtime = Some(runtime);
    if prep.cfg.ipc.enabled {
        running.safety = Some(
            softworm_ipc::SafetyServer::start(h.clone(), &prep.cfg.ipc.service_prefix)
                .map_err(ipc_error)?,
        );
    }
    if let Some(e) = stopped() {
        return Ok(e);
    }
    running.ipc = start_ipc(prep, h.clone(), restart)?;
    if let Some(e) = stopped() {
        return Ok(e);
    }
    running.ros = start_ros(prep, h.clone(), restart)?;
    if let Some(e) = stopped() {
        return Ok(e);
    }
    if prep.cfg.recording.enabled {
        let names: Vec<String> = prep
            .scenario
            .segments
            .iter()
            .map(|s| s.name.clone())
            .collect();
        let mut att = vec![("wormd.toml".to_string(), prep.config_text.clone())];
        att.extend(prep.robot_text.clone());
        let mut sink = record::DaemonSink::new(
            &prep.cfg.recording,
            &prep.cfg.ros.namespace,
            &prep.cfg.ros.node_name,
            &names,
            prep.cfg.ros.state_hz,
            att,
            h.clone(),
        )?;
        sink.record_scene(prep.scenario.worm_shape())?;
        sink.declare_actuators(softworm_assembly::declared_actuators(
            &prep.scenario.segments,
        ))?;
        tracing::info!("recording into {}", sink.folder.display());
        let r = h
            .attach_recorder(Box::new(sink), Duration::from_secs(10))
            .context("starting the recording")?;
        if !r.ok {
            anyhow::bail!("the recording did not start: {}", r.message);
        }
    }
    running.live = start_live_view(prep, h.clone())?;
    if let Some(e) = stopped() {
        return Ok(e);
    }
    if args.autostart {
        // "ready" means ready: configured (the gait planned, the board answered) and active.
        if let Some(e) = autostart(&h, prep.cfg.backend.connect_timeout_s + 60.0, signals)? {
            return Ok(e);
        }
    }
    tracing::info!(
        "wormd running: {:?} backend, speed {}, namespace {}",
        prep.cfg.backend.kind,
        prep.cfg.backend.speed,
        prep.cfg.ros.namespace
    );
    say(&format!(
        "wormd: ready ({} backend{})",
        format!("{:?}", prep.cfg.backend.kind).to_lowercase(),
        running.live.as_ref().map_or(String::new(), |l| format!(
            ", foxglove ws://{}:{}",
            prep.cfg.foxglove.bind,
            l.port()
        ))
    ));
    loop {
        if let Some(e) = stopped() {
            return Ok(e);
        }
        if let Some(why) = h.fatal() {
            return Ok(End::Fatal(why));
        }
        if running.runtime.as_ref().is_some_and(Runtime::finished) {
            return Ok(End::Stopped("the node was shut down"));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `--autostart`: configure, then activate; a configure that failed is an error. Ends early
/// (`Some`) on a signal.
fn autostart(h: &Handle, limit_s: f64, signals: &Signals) -> Result<Option<End>> {
    let t0 = Instant::now();
    let ask = |r: Request| -> Result<Option<softworm_runtime::Reply>> {
        let mut rx = h.request(r).map_err(|e| anyhow::anyhow!("{e}"))?;
        loop {
            if signals.received().is_some() {
                return Ok(None);
            }
            match rx.try_recv() {
                Ok(Some(r)) => return Ok(Some(r)),
                Ok(None) => {}
                Err(_) => anyhow::bail!("the control loop ended while starting"),
            }
            if t0.elapsed().as_secs_f64() > limit_s {
                anyhow::bail!(
                    "not active {limit_s:.0} s after start (link {})",
                    h.snapshot().link.status
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    for t in [Transition::Configure, Transition::Activate] {
        match ask(Request::Lifecycle(t))? {
            None => return Ok(signals.received().map(End::Stopped)),
            Some(r) if !r.ok => anyhow::bail!("{}", r.message),
            Some(_) => {}
        }
    }
    Ok(None)
}

/// A line on stdout for whoever started the daemon; a closed stdout is no reason to fail.
fn say(line: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// The board and the segments' channels as `/diagnostics` names them: `sim` (the simulated
/// worm), `serial:DEVICE`, `slcan:DEVICE#NODE`, `socketcan:IFACE#NODE`.
fn hardware(p: &Prepared) -> softworm_ros::translate::Hardware {
    let b = &p.cfg.backend;
    let board = match b.kind {
        BackendKind::Sim => "sim".to_string(),
        BackendKind::Serial => format!("serial:{}", b.device),
        BackendKind::Slcan => format!("slcan:{}#{}", b.device, b.node_id),
        BackendKind::Socketcan => format!("socketcan:{}#{}", b.device, b.node_id),
    };
    softworm_ros::translate::Hardware {
        board,
        segments: p
            .scenario
            .segments
            .iter()
            .map(|s| softworm_ros::translate::SegmentHardware {
                channel: u8::try_from(s.channel).unwrap_or(u8::MAX),
                max_pressure_pa: s.max_pressure_pa,
            })
            .collect(),
    }
}

/// The ROS 2 node, if enabled: the config's names and rates, the environment's domain and
/// discovery range (as a ROS user expects). Another node of the same name on the domain is
/// exit 2.
fn start_ros(
    p: &Prepared,
    h: Handle,
    restart: RestartPolicy,
) -> Result<Option<softworm_ros::RosNode>> {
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
    o.duplicate_check = Duration::from_secs_f64(p.cfg.supervision.ros_duplicate_check_s);
    o.restart = restart;
    o.hardware = hardware(p);
    o.sim_clock = p.cfg.backend.kind == BackendKind::Sim;
    o.scene = Some(p.scenario.worm_shape());
    o.use_sim_time = p.use_sim_time;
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
    match softworm_ros::RosNode::start(h, o) {
        Ok(n) => Ok(Some(n)),
        Err(e @ softworm_ros::RosError::Taken(_)) => Err(bad(e.to_string())),
        Err(e) => Err(anyhow::Error::new(e).context("starting the ROS 2 node")),
    }
}

fn ipc_error(e: softworm_ipc::IpcError) -> anyhow::Error {
    match e {
        softworm_ipc::IpcError::Taken(m) | softworm_ipc::IpcError::Config(m) => bad(m),
        other => anyhow::Error::new(other).context("starting the iceoryx2 services"),
    }
}

/// The iceoryx2 services, if enabled: a relay process (this binary with `--ipc-relay`)
/// holds them.
fn start_ipc(
    p: &Prepared,
    h: Handle,
    restart: RestartPolicy,
) -> Result<Option<softworm_ipc::IpcServer>> {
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
    o.restart = restart;
    // The prefix's lock is held (see `locks`): leftovers of a relay that died are ours.
    o.exclusive = true;
    o.relay = softworm_ipc::RelayMode::Process {
        program: std::env::current_exe().context("finding this program for the relay")?,
        args: vec!["--ipc-relay".into()],
    };
    let server = softworm_ipc::IpcServer::start(h, o).map_err(ipc_error)?;
    tracing::info!(
        "iceoryx2 services {0}/state, {0}/command, {0}/events (relay process; teleop heartbeat {1} ms)",
        p.cfg.ipc.service_prefix,
        p.cfg.ipc.heartbeat_timeout_s * 1e3
    );
    Ok(Some(server))
}

/// The Foxglove live view, if enabled (loopback unless the config says otherwise).
fn start_live_view(p: &Prepared, h: Handle) -> Result<Option<softworm_foxglove::LiveView>> {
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

/// The last line: a panic vents through every connected rig's emergency path, unless it is
/// a supervised surface's first panic (caught there, the surface restarted).
fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if softworm_runtime::panic_hook_should_vent() {
            let n = softworm_runtime::emergency_vent_all();
            softworm_runtime::note_control_panic(&panic_text(info));
            eprintln!(
                "wormd: a panic in thread {:?}: {n} rig(s) vented through the emergency path",
                std::thread::current().name().unwrap_or("?")
            );
        }
        default(info);
    }));
}

/// A panic's message (its payload, `&str` or `String`).
fn panic_text(info: &std::panic::PanicHookInfo<'_>) -> String {
    softworm_runtime::panic_message(info.payload())
}

/// Logging to stderr: `filter` (from `--ros-args --log-level`) over `RUST_LOG`, over the
/// default (info, DDS chatter only when it is an error).
fn init_log(filter: Option<String>) {
    let log = tracing_subscriber::fmt()
        .with_env_filter(
            filter
                .map(tracing_subscriber::EnvFilter::new)
                .map_or_else(tracing_subscriber::EnvFilter::try_from_default_env, Ok)
                // DDS discovery chatter (RustDDS, ros2-client) only when it is an error.
                .unwrap_or_else(|_| {
                    tracing_subscriber::EnvFilter::new(
                        "info,rustdds=error,ros2_client=error,rosout_raw=off",
                    )
                }),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    log.init();
}

fn main() {
    // The relay process (`wormd --ipc-relay`, started by the daemon): iceoryx2 on its
    // standard input and output, and nothing else.
    if std::env::args_os()
        .nth(1)
        .is_some_and(|a| a == "--ipc-relay")
    {
        init_log(None);
        // Stopping signals are the daemon's to handle: the relay ends when its input does.
        let _ = Signals::block_only();
        let code = match softworm_ipc::relay::run(std::io::stdin(), std::io::stdout()) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("wormd --ipc-relay: {e}");
                1
            }
        };
        std::process::exit(code);
    }
    // First of all, before any thread exists and before anything can be actuated.
    let signals = match Signals::install() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("wormd: {e}");
            std::process::exit(1);
        }
    };
    install_panic_hook();
    // `--ros-args ... [--]` as a ROS 2 node takes it; the rest is wormd's own.
    let argv: Result<Vec<String>, _> = std::env::args_os()
        .skip(1)
        .map(std::ffi::OsString::into_string)
        .collect();
    let split = argv
        .map_err(|a| format!("an argument is not UTF-8: {a:?}"))
        .and_then(|a| ros_args::split(&a));
    let (own, ros_items) = match split {
        Ok(s) => s,
        Err(e) => {
            eprintln!("wormd: {e}");
            std::process::exit(2);
        }
    };
    init_log(ros_cli::log_filter(&ros_items, "wormd"));
    let args = Args::parse_from(std::iter::once("wormd".to_string()).chain(own));
    let code = match run(args, &ros_items, &signals) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("wormd: {e:#}");
            if e.downcast_ref::<BadInput>().is_some() {
                2
            } else {
                1
            }
        }
    };
    std::process::exit(code);
}
