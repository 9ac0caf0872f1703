//! The daemon's side: a supervised surface thread that feeds the iceoryx2 relay (a process of
//! its own, see [`crate::relay`]) with states and events at the control rate, takes the
//! requests it passes on, asks the runtime through its [`Handle`] on behalf of each command's
//! session (the runtime's guard does the dead-man part), and sends the replies back. When the
//! relay dies or stops reading, the surface is reported and a new relay started.

use crate::payload::{Command, CommandKind, EventWire, Reply, WormState};
use crate::pipe::Frame;
use crate::stepper::{StepAction, Stepper};
use crate::{IpcError, ServiceNames};
use softworm_runtime::{
    Handle, Lease, Request, RestartPolicy, Snapshot, SurfaceReporter, Transition,
};
use std::io::{BufReader, BufWriter, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where the relay runs.
#[derive(Clone, Debug, PartialEq)]
pub enum RelayMode {
    /// A process of its own (`program args...`, speaking [`crate::pipe`] on its standard
    /// input and output): what the daemon runs, so that iceoryx2's shared memory, which any
    /// process of the user can corrupt, cannot take the daemon down.
    Process {
        /// The executable (`wormd`).
        program: PathBuf,
        /// Its arguments (`--ipc-relay`).
        args: Vec<String>,
    },
    /// A thread of this process (benchmarks and tests of the surface alone: no isolation).
    Thread,
}

/// How the surface runs.
#[derive(Clone, Debug)]
pub struct IpcOptions {
    /// Service-name prefix: `<prefix>/state`, `<prefix>/command`, `<prefix>/events`.
    pub prefix: String,
    /// How often the state is looked at (Hz): the control rate; a state is published when
    /// the loop has moved on.
    pub publish_hz: f64,
    /// The segments' pressure limits (Pa), in order: shown in the state.
    pub segment_limits_pa: Vec<f64>,
    /// `Insert` with NaN arguments uses these: the believed hole angle and its tolerance (rad).
    pub insert_default_rad: (f64, f64),
    /// Where the relay runs.
    pub relay: RelayMode,
    /// How a relay that dies comes back.
    pub restart: RestartPolicy,
    /// The caller holds this prefix's lock (no other live daemon serves it): what a relay
    /// that died leaves is removed by file name before the next starts, and so are leftovers
    /// found at the first start (iceoryx2's own clean-up cannot read corrupted memory).
    pub exclusive: bool,
}

impl IpcOptions {
    /// Defaults for a robot with these limits: prefix `softworm`, 1 kHz, the relay in a
    /// thread (a daemon sets [`RelayMode::Process`]).
    pub fn new(segment_limits_pa: Vec<f64>, insert_default_rad: (f64, f64)) -> IpcOptions {
        IpcOptions {
            prefix: "softworm".into(),
            publish_hz: 1000.0,
            segment_limits_pa,
            insert_default_rad,
            relay: RelayMode::Thread,
            restart: RestartPolicy::default(),
            exclusive: false,
        }
    }
}

/// The running surface. Dropping it stops its thread and its relay (the services go with
/// them).
pub struct IpcServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// States dropped in a row (the relay not reading) before it is taken as hung: 2 s at 1 kHz.
const HUNG_AFTER: Duration = Duration::from_secs(2);

impl IpcServer {
    /// Checks the options, prepares the runtime folder (0750) and starts the surface: the
    /// relay is up (its services created) when this returns. A prefix another live daemon
    /// serves is [`IpcError::Taken`].
    pub fn start(h: Handle, o: IpcOptions) -> Result<IpcServer, IpcError> {
        if !(o.publish_hz.is_finite() && (1.0..=10_000.0).contains(&o.publish_hz)) {
            return Err(IpcError::Config(format!(
                "publish rate must be 1 to 10000 Hz, got {}",
                o.publish_hz
            )));
        }
        ServiceNames::new(&o.prefix)?;
        crate::prepare()?;
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = sync_channel::<Result<(), IpcError>>(1);
        let reporter = h.surface("ipc");
        let st = stop.clone();
        let hh = h.clone();
        let policy = o.restart;
        let thread = softworm_runtime::spawn_supervised(&h, reporter, policy, stop.clone(), {
            let mut ready = Some(ready_tx);
            let mut node: Option<String> = None;
            move |rep, attempt| {
                if attempt > 0 && o.exclusive {
                    let n = crate::security::force_remove(&o.prefix, node.as_deref());
                    tracing::info!("ipc: removed {n} file(s) the dead relay left");
                }
                serve(&hh, &o, rep, attempt, &st, &mut ready, &mut node)
            }
        })
        .map_err(|e| IpcError::Config(format!("cannot start the ipc thread: {e}")))?;
        match ready_rx.recv_timeout(Duration::from_secs(30)) {
            Ok(Ok(())) => Ok(IpcServer {
                stop,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                stop.store(true, Ordering::SeqCst);
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                stop.store(true, Ordering::SeqCst);
                Err(IpcError::Config(
                    "the iceoryx2 relay did not come up within 30 s".into(),
                ))
            }
        }
    }

    /// Stops the surface and its relay.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for IpcServer {
    fn drop(&mut self) {
        self.halt();
    }
}

/// The relay, however it runs.
enum Relay {
    Process(std::process::Child),
    Thread(
        Option<JoinHandle<Result<(), IpcError>>>,
        std::os::unix::net::UnixStream,
    ),
}

impl Relay {
    /// `Some(why)` once it has ended.
    fn ended(&mut self) -> Option<String> {
        match self {
            Relay::Process(c) => match c.try_wait() {
                Ok(Some(s)) => Some(format!("the iceoryx2 relay process exited ({s})")),
                Ok(None) => None,
                Err(e) => Some(format!(
                    "the iceoryx2 relay process cannot be waited for: {e}"
                )),
            },
            Relay::Thread(h, _) => match h.as_ref().map(JoinHandle::is_finished) {
                Some(true) => {
                    let r = h.take().map(JoinHandle::join);
                    Some(match r {
                        Some(Ok(Ok(()))) => "the iceoryx2 relay thread ended".into(),
                        Some(Ok(Err(e))) => format!("the iceoryx2 relay thread failed: {e}"),
                        _ => "the iceoryx2 relay thread panicked".into(),
                    })
                }
                _ => None,
            },
        }
    }

    /// Ends it: closing its input ends a healthy relay; a hung process is killed.
    fn end(&mut self) {
        match self {
            Relay::Process(c) => {
                let t0 = Instant::now();
                while t0.elapsed() < Duration::from_millis(500) {
                    if matches!(c.try_wait(), Ok(Some(_))) {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                let _ = c.kill();
                let _ = c.wait();
            }
            Relay::Thread(h, s) => {
                let _ = s.shutdown(std::net::Shutdown::Both);
                if let Some(h) = h.take() {
                    let _ = h.join();
                }
            }
        }
    }
}

impl Drop for Relay {
    // Also on a panic of the surface: no relay is left behind.
    fn drop(&mut self) {
        self.end();
    }
}

/// A relay, the queue to its writer, and what its reader received (`None`: the end).
type RelayLink = (Relay, SyncSender<Frame>, Receiver<Option<Frame>>);

/// Starts a relay: its writer (frames to it, through a bounded queue a writer thread
/// drains) and its reader (frames from it).
fn spawn_relay(mode: &RelayMode) -> Result<RelayLink, String> {
    type Io = (Box<dyn std::io::Read + Send>, Box<dyn Write + Send>);
    let (relay, (input, output)): (Relay, Io) = match mode {
        RelayMode::Process { program, args } => {
            use std::os::unix::process::CommandExt;
            let mut child = std::process::Command::new(program)
                .args(args)
                .stdin(std::process::Stdio::piped())
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::inherit())
                // Its own process group: a Ctrl-C at the terminal is the daemon's to handle.
                .process_group(0)
                .spawn()
                .map_err(|e| format!("cannot start {}: {e}", program.display()))?;
            let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
                let _ = child.kill();
                return Err("the relay process has no pipes".into());
            };
            (Relay::Process(child), (Box::new(stdout), Box::new(stdin)))
        }
        RelayMode::Thread => {
            let (a, b) = std::os::unix::net::UnixStream::pair()
                .map_err(|e| format!("cannot make a socket pair: {e}"))?;
            let a2 = a.try_clone().map_err(|e| e.to_string())?;
            let h = std::thread::Builder::new()
                .name("softworm-ipc-relay".into())
                .spawn(move || crate::relay::run(a2, a))
                .map_err(|e| format!("cannot start the relay thread: {e}"))?;
            let b2 = b.try_clone().map_err(|e| e.to_string())?;
            let b3 = b.try_clone().map_err(|e| e.to_string())?;
            (Relay::Thread(Some(h), b3), (Box::new(b), Box::new(b2)))
        }
    };
    let (wtx, wrx) = sync_channel::<Frame>(256);
    std::thread::Builder::new()
        .name("ipc-relay-out".into())
        .spawn(move || {
            let mut out = BufWriter::new(output);
            for f in wrx {
                if out.write_all(&f.encode()).is_err() {
                    return;
                }
                // Flush when the queue is drained: one write per burst.
                if out.flush().is_err() {
                    return;
                }
            }
        })
        .map_err(|e| format!("cannot start the relay writer: {e}"))?;
    let (rtx, rrx) = sync_channel::<Option<Frame>>(1024);
    std::thread::Builder::new()
        .name("ipc-relay-in".into())
        .spawn(move || {
            let mut input = BufReader::new(input);
            loop {
                match Frame::read(&mut input) {
                    Ok(Some(f)) => {
                        if rtx.send(Some(f)).is_err() {
                            return;
                        }
                    }
                    Ok(None) => {
                        let _ = rtx.send(None);
                        return;
                    }
                    Err(e) => {
                        tracing::warn!(
                            "ipc: a malformed frame from the relay ({e}): restarting it"
                        );
                        let _ = rtx.send(None);
                        return;
                    }
                }
            }
        })
        .map_err(|e| format!("cannot start the relay reader: {e}"))?;
    Ok((relay, wtx, rrx))
}

/// A command waiting for the runtime's answer.
struct Pending {
    id: u64,
    answer: futures_channel::oneshot::Receiver<softworm_runtime::Reply>,
    step: bool,
}

/// What one life of the surface works with.
struct Life<'a> {
    h: &'a Handle,
    o: &'a IpcOptions,
    rep: &'a SurfaceReporter,
    attempt: u32,
    stop: &'a AtomicBool,
    /// The first start's answer to `IpcServer::start` (taken once sent).
    ready: &'a mut Option<SyncSender<Result<(), IpcError>>>,
    /// The last relay's iceoryx2 node id.
    node: &'a mut Option<String>,
}

/// One life of the surface: a relay, served until it dies (`Err`) or the surface stops.
fn serve(
    h: &Handle,
    o: &IpcOptions,
    rep: &SurfaceReporter,
    attempt: u32,
    stop: &AtomicBool,
    ready: &mut Option<SyncSender<Result<(), IpcError>>>,
    node: &mut Option<String>,
) -> Result<(), String> {
    let mut cleaned = false;
    let mut life = Life {
        h,
        o,
        rep,
        attempt,
        stop,
        ready,
        node,
    };
    loop {
        match serve_relay(&mut life) {
            // Leftovers of a daemon that died on corrupted memory: nobody else serves the
            // prefix (its lock is ours), so they go, once.
            Err(Served::Taken(why)) if o.exclusive && !cleaned => {
                cleaned = true;
                let n = crate::security::force_remove(&o.prefix, None);
                tracing::warn!(
                    "ipc: {why}; no live daemon holds the prefix: removed {n} leftover file(s)"
                );
            }
            Err(Served::Taken(why)) => {
                if let Some(r) = life.ready.take() {
                    let _ = r.send(Err(IpcError::Taken(why)));
                    return Ok(());
                }
                return Err(why);
            }
            Err(Served::Failed(why)) => return Err(why),
            Ok(()) => return Ok(()),
        }
    }
}

/// Why a relay's life ended badly.
enum Served {
    /// Its services exist already (another daemon, or leftovers).
    Taken(String),
    /// Anything else.
    Failed(String),
}

fn serve_relay(life: &mut Life) -> Result<(), Served> {
    let (h, o, rep, attempt, stop) = (life.h, life.o, life.rep, life.attempt, life.stop);
    let ready = &mut *life.ready;
    let node = &mut *life.node;
    let (mut relay, to_relay, from_relay) = match spawn_relay(&o.relay) {
        Ok(x) => x,
        Err(e) => {
            if let Some(r) = ready.take() {
                let _ = r.send(Err(IpcError::Config(e.clone())));
                return Ok(());
            }
            return Err(Served::Failed(e));
        }
    };
    let _ = to_relay.try_send(Frame::Hello {
        prefix: o.prefix.clone(),
    });
    // The relay creates the services.
    let t0 = Instant::now();
    let up = loop {
        match from_relay.recv_timeout(Duration::from_millis(50)) {
            Ok(Some(Frame::Ready { node: n })) => {
                *node = Some(n);
                break Ok(());
            }
            Ok(Some(Frame::Failed(why))) => {
                break Err(if why.contains("another wormd serves it") {
                    IpcError::Taken(why)
                } else {
                    IpcError::Port(why)
                });
            }
            Ok(Some(_)) => {}
            Ok(None) => break Err(IpcError::Port("the relay ended at start".into())),
            Err(_) if t0.elapsed() > Duration::from_secs(20) => {
                break Err(IpcError::Port(
                    "the relay did not come up within 20 s".into(),
                ));
            }
            Err(_) => {
                if let Some(why) = relay.ended() {
                    break Err(IpcError::Port(why));
                }
            }
        }
    };
    if let Err(e) = up {
        relay.end();
        if let IpcError::Taken(why) = e {
            return Err(Served::Taken(why));
        }
        // The first start failing is the caller's error.
        if let Some(r) = ready.take() {
            let _ = r.send(Err(e));
            return Ok(());
        }
        return Err(Served::Failed(e.to_string()));
    }
    if let Some(r) = ready.take() {
        let _ = r.send(Ok(()));
    }
    rep.up(format!(
        "iceoryx2 relay {} serving {}/state, /command, /events",
        match &o.relay {
            RelayMode::Process { .. } => "process",
            RelayMode::Thread => "thread",
        },
        o.prefix
    ));
    if attempt > 0 {
        tracing::info!("ipc: relay restarted (attempt {attempt})");
    }
    let events = h.subscribe(256);
    let period = Duration::from_secs_f64(1.0 / o.publish_hz);
    let t0 = Instant::now();
    let mut stepper = Stepper::default();
    let mut pending: Vec<Pending> = Vec::new();
    let mut sequence = 0u64;
    let mut last_time = f64::NAN;
    let mut next = Instant::now();
    let mut blocked_since: Option<Instant> = None;
    let result = loop {
        if stop.load(Ordering::SeqCst) {
            break Ok(());
        }
        if let Some(why) = relay.ended() {
            break Err(why);
        }
        h.test_hook_surface("ipc");
        let snap = h.snapshot();
        if snap.time_s != last_time {
            last_time = snap.time_s;
            sequence += 1;
            let w = WormState::from_snapshot(&snap, &o.segment_limits_pa, sequence);
            match to_relay.try_send(Frame::State(Box::new(w))) {
                Ok(()) => blocked_since = None,
                Err(TrySendError::Full(_)) => {
                    let since = *blocked_since.get_or_insert_with(Instant::now);
                    if since.elapsed() > HUNG_AFTER {
                        break Err(format!(
                            "the iceoryx2 relay stopped reading for {} s",
                            HUNG_AFTER.as_secs()
                        ));
                    }
                }
                Err(TrySendError::Disconnected(_)) => {
                    break Err("the pipe to the iceoryx2 relay closed".into());
                }
            }
        }
        if stepper.poll(snap.mode, snap.stage) {
            // The phase is over: hold here until the operator steps again.
            let _ = h.request(Request::Pause);
        }
        for e in events.try_iter() {
            let (warning, words) = EventWire::describe(&e);
            let _ = to_relay.try_send(Frame::Event(Box::new(EventWire::new(
                unix_ns(),
                warning,
                &words,
            ))));
        }
        let mut gone = false;
        loop {
            match from_relay.try_recv() {
                Ok(Some(Frame::Request(id, cmd))) => {
                    take(h, o, &snap, &mut stepper, &mut pending, &to_relay, id, cmd);
                }
                Ok(Some(_)) => {}
                Ok(None) => {
                    gone = true;
                    break;
                }
                Err(_) => break,
            }
        }
        if gone {
            break Err("the iceoryx2 relay closed its pipe".into());
        }
        answer_ready(&mut pending, &mut stepper, &to_relay);
        let _ = t0;
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    };
    drop(to_relay);
    relay.end();
    result.map_err(Served::Failed)
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[allow(clippy::too_many_arguments)]
fn take(
    h: &Handle,
    o: &IpcOptions,
    snap: &Snapshot,
    stepper: &mut Stepper,
    pending: &mut Vec<Pending>,
    to_relay: &SyncSender<Frame>,
    id: u64,
    cmd: Command,
) {
    let lease = if cmd.session == 0 {
        Lease::OneShot
    } else {
        Lease::Session(cmd.session)
    };
    let reply = |ok: bool, words: &str, goal: Option<u64>| {
        let _ = to_relay.try_send(Frame::Reply(id, Box::new(Reply::new(ok, words, goal))));
    };
    match translate(&cmd, snap, o, stepper) {
        Translated::Now(ok, words) => {
            // A heartbeat from a session still counts for the runtime's guard.
            if cmd.kind == CommandKind::Heartbeat as u32 && cmd.session != 0 {
                let _ = h.request_as(lease, Request::Heartbeat);
            }
            reply(ok, &words, None)
        }
        Translated::Ask { request, step } => match h.request_as(lease, request) {
            Ok(answer) => pending.push(Pending { id, answer, step }),
            Err(e) => {
                if step {
                    stepper.cancel();
                }
                reply(false, &e.to_string(), None);
            }
        },
    }
}

fn answer_ready(pending: &mut Vec<Pending>, stepper: &mut Stepper, to_relay: &SyncSender<Frame>) {
    let mut i = 0;
    while i < pending.len() {
        let done = match pending[i].answer.try_recv() {
            Ok(Some(r)) => Some(r),
            Ok(None) => None,
            Err(_) => Some(softworm_runtime::Reply::refused(
                softworm_runtime::Refusal::Internal,
                "the control loop is not running",
            )),
        };
        let Some(r) = done else {
            i += 1;
            continue;
        };
        let p = pending.swap_remove(i);
        if p.step {
            if r.ok {
                stepper.applied();
            } else {
                stepper.cancel();
            }
        }
        let _ = to_relay.try_send(Frame::Reply(
            p.id,
            Box::new(Reply::new(r.ok, &r.message, r.goal_id)),
        ));
    }
}

/// What a command becomes.
#[derive(Debug, PartialEq)]
pub enum Translated {
    /// Answered by the surface itself: accepted, and in words.
    Now(bool, String),
    /// A runtime request.
    Ask {
        /// The request.
        request: Request,
        /// It is a step of the stepper.
        step: bool,
    },
}

/// Maps a wire command to a runtime request (pure). Who may hold what (the dead-man guard)
/// is the runtime's: the command's session goes with the request.
pub fn translate(
    cmd: &Command,
    snap: &Snapshot,
    o: &IpcOptions,
    stepper: &mut Stepper,
) -> Translated {
    let ask = |request| Translated::Ask {
        request,
        step: false,
    };
    let Some(kind) = CommandKind::from_u32(cmd.kind) else {
        return Translated::Now(
            false,
            format!(
                "unknown command kind {}: this wormd knows 0 to 13 (see softworm-ipc's payload doc)",
                cmd.kind
            ),
        );
    };
    let names = &snap.segment_names;
    let segment = || -> Result<String, String> {
        names.get(cmd.segment as usize).cloned().ok_or_else(|| {
            format!(
                "segment index {} out of range: the worm has {} segments ({})",
                cmd.segment,
                names.len(),
                names
                    .iter()
                    .enumerate()
                    .map(|(i, n)| format!("{i} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
    };
    match kind {
        CommandKind::Heartbeat => Translated::Now(true, "alive".into()),
        CommandKind::Describe => Translated::Now(true, names.join(",")),
        CommandKind::Vent | CommandKind::Stop => {
            stepper.cancel();
            ask(if kind == CommandKind::Vent {
                Request::Vent
            } else {
                Request::Stop
            })
        }
        CommandKind::SetPressure => match segment() {
            Ok(segment) => ask(Request::SetSegmentPressure {
                segment,
                pressure_pa: cmd.value,
            }),
            Err(why) => Translated::Now(false, why),
        },
        CommandKind::VentSegment => match segment() {
            Ok(segment) => ask(Request::VentSegment { segment }),
            Err(why) => Translated::Now(false, why),
        },
        CommandKind::Crawl => ask(Request::Crawl {
            distance_m: cmd.value,
            cycles: cmd.count,
        }),
        CommandKind::Insert => {
            let (a, t) = o.insert_default_rad;
            ask(Request::Insert {
                hole_angle_rad: if cmd.value.is_nan() { a } else { cmd.value },
                tolerance_rad: if cmd.value2.is_nan() { t } else { cmd.value2 },
            })
        }
        CommandKind::Cancel => ask(Request::CancelGoal),
        CommandKind::Pause => {
            stepper.cancel();
            ask(Request::Pause)
        }
        CommandKind::Resume => {
            stepper.cancel();
            ask(Request::Resume)
        }
        CommandKind::ClearFaults => ask(Request::ClearFaults),
        CommandKind::Lifecycle => match u8::try_from(cmd.count)
            .ok()
            .and_then(Transition::from_ros_id)
        {
            Some(t) => ask(Request::Lifecycle(t)),
            None => Translated::Now(
                false,
                format!(
                    "unknown transition id {}: 1 configure, 2 cleanup, 3 activate, 4 deactivate, 5-7 shutdown",
                    cmd.count
                ),
            ),
        },
        CommandKind::Step => {
            let request = match stepper.step(snap.mode, snap.stage) {
                StepAction::Pause => Request::Pause,
                StepAction::Resume => Request::Resume,
                StepAction::StartCrawl => Request::Crawl {
                    distance_m: 0.0,
                    cycles: 0,
                },
            };
            Translated::Ask {
                request,
                step: true,
            }
        }
    }
}
