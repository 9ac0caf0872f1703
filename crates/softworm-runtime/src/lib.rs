#![doc = include_str!("../README.md")]

pub mod api;
mod control_loop;
mod guard;
pub mod input;
mod limits;
mod realtime;
mod record_sink;
mod sim;
mod supervisor;
mod timing;

pub use api::*;
pub use control_loop::{ControlIo, Frame, FrameSink};
pub use guard::{Expiry, Guard};
pub use limits::{ChannelLimit, LimitedRig, Violation};
pub use realtime::{RealtimePolicy, promote_current_thread};
pub use record_sink::{McapSink, ReplaySteps, ReportSlot, fresh_geometry};
pub use sim::SimBackend;
pub use softworm_control::replay::Event as ReplayEvent;
/// How the crawl cycle is timed (the [`Tunables::gait_mode`] surfaces set).
pub use softworm_control::{GaitMode, Mode, Stage};
pub use supervisor::{
    RestartPolicy, SurfaceReporter, emergency_vent_all, in_supervised_surface, note_control_panic,
    panic_hook_should_vent, panic_message, spawn_supervised,
};
pub use timing::PeriodStats;

use softworm_control::{Controller, GaitConfig, SegmentSpec};
use softworm_hal::RigBackend;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Why the runtime could not start or a request could not be delivered.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The configuration is off.
    #[error("runtime configuration: {0}")]
    Config(String),
    /// The control thread is gone (it stopped, or was shut down).
    #[error("the control loop is not running")]
    Gone,
    /// The control thread did not answer in time.
    #[error("the control loop did not answer within {0:?}")]
    Timeout(Duration),
    /// The inbox is full (a surface is sending faster than 1 kHz).
    #[error("the control loop's inbox is full; try again")]
    Busy,
}

/// How the loop is supervised (`[supervision]` in `wormd.toml`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supervision {
    /// A period longer than this is a stall: counted and reported (s). It is also the
    /// liveness timeout a board's driver is given, after which it vents the board (0.1).
    pub stall_timeout_s: f64,
    /// The control thread silent this long ends the run: vented through the rig's emergency
    /// path, reported fatal, and the shell exits non-zero (2.0 s).
    pub stall_exit_s: f64,
    /// A session (teleop) silent this long has what it set in motion vented (0.5 s).
    pub session_timeout_s: f64,
    /// A one-shot manual set-point is vented after this long unless set again (s; 0 = held
    /// until changed) (60 s).
    pub manual_hold_s: f64,
}

impl Default for Supervision {
    fn default() -> Self {
        Supervision {
            stall_timeout_s: 0.1,
            stall_exit_s: 2.0,
            session_timeout_s: 0.5,
            manual_hold_s: 60.0,
        }
    }
}

impl Supervision {
    /// Checks the ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} must be {lo} to {hi} s, got {v}"))
            }
        };
        check("stall_timeout_s", self.stall_timeout_s, 0.005, 0.2)?;
        check("stall_exit_s", self.stall_exit_s, 0.5, 600.0)?;
        check("session_timeout_s", self.session_timeout_s, 0.05, 10.0)?;
        check("manual_hold_s", self.manual_hold_s, 0.0, 86_400.0)?;
        if self.stall_exit_s <= self.stall_timeout_s {
            return Err(format!(
                "stall_exit_s ({}) must be longer than stall_timeout_s ({})",
                self.stall_exit_s, self.stall_timeout_s
            ));
        }
        Ok(())
    }
}

/// Faults injected on purpose, for the tests of the supervision (`SOFTWORM_TEST_HOOKS` in
/// `wormd`): none in a normal run. Times are wall seconds since the loop started.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TestHooks {
    /// Block the control thread once: (at, for how long).
    pub stall: Option<(f64, f64)>,
    /// Panic on the control thread at this time.
    pub panic_at_s: Option<f64>,
    /// Panic on the recorder thread at this time.
    pub recorder_panic_at_s: Option<f64>,
    /// Panic once in a surface's thread (`ros`, `ipc`, `foxglove`) at this time.
    pub surface_panic: Option<(&'static str, f64)>,
}

impl TestHooks {
    /// Parses `SOFTWORM_TEST_HOOKS`: comma-separated `stall=AT:FOR`, `panic=AT`,
    /// `recorder_panic=AT`, `surface_panic=NAME:AT` (seconds since the loop started).
    pub fn parse(text: &str) -> Result<TestHooks, String> {
        let mut h = TestHooks::default();
        let num = |v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| format!("test hook: {v:?} is not a number of seconds"))
        };
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| format!("test hook {item:?}: use NAME=VALUE"))?;
            match k.trim() {
                "stall" => {
                    let (a, d) = v
                        .split_once(':')
                        .ok_or_else(|| "test hook stall=AT:FOR".to_string())?;
                    h.stall = Some((num(a)?, num(d)?));
                }
                "panic" => h.panic_at_s = Some(num(v)?),
                "recorder_panic" => h.recorder_panic_at_s = Some(num(v)?),
                "surface_panic" => {
                    let (n, a) = v
                        .split_once(':')
                        .ok_or_else(|| "test hook surface_panic=NAME:AT".to_string())?;
                    let name = match n.trim() {
                        "ros" => "ros",
                        "ipc" => "ipc",
                        "foxglove" => "foxglove",
                        other => return Err(format!("test hook: no surface {other:?}")),
                    };
                    h.surface_panic = Some((name, num(a)?));
                }
                other => return Err(format!("unknown test hook {other:?}")),
            }
        }
        Ok(h)
    }

    /// Whether any hook is set.
    pub fn any(&self) -> bool {
        *self != TestHooks::default()
    }
}

/// How the loop runs.
pub struct RuntimeConfig {
    /// The robot as the controller is told it.
    pub segments: Vec<SegmentSpec>,
    /// How to walk.
    pub gait: GaitConfig,
    /// Control rate (Hz, 10 to 10,000).
    pub rate_hz: f64,
    /// Loop-clock speed relative to the wall (1 = real time; the `sim` backend may run faster
    /// or slower; a real board must run at 1).
    pub speed: f64,
    /// SCHED_FIFO and memory locking, where permitted.
    pub realtime: RealtimePolicy,
    /// Where recorded frames and events go (run on a thread of its own), if anywhere.
    pub recorder: Option<Box<dyn FrameSink>>,
    /// Start configured (connect at once) and active: what `wormctl drive` wants.
    pub autostart: bool,
    /// Stalls, the guard's timeouts.
    pub supervision: Supervision,
    /// Faults on purpose (tests only).
    pub test_hooks: TestHooks,
}

impl RuntimeConfig {
    fn validate(&self) -> Result<(), RuntimeError> {
        if !(self.rate_hz.is_finite() && (10.0..=10_000.0).contains(&self.rate_hz)) {
            return Err(RuntimeError::Config(format!(
                "rate must be 10 to 10000 Hz, got {}",
                self.rate_hz
            )));
        }
        if !(self.speed.is_finite() && (0.01..=100.0).contains(&self.speed)) {
            return Err(RuntimeError::Config(format!(
                "speed must be 0.01 to 100 times real time, got {}",
                self.speed
            )));
        }
        if self.segments.is_empty() {
            return Err(RuntimeError::Config("the robot has no segments".into()));
        }
        self.supervision.validate().map_err(RuntimeError::Config)?;
        self.gait
            .validate()
            .map_err(|e| RuntimeError::Config(e.to_string()))
    }
}

/// A request on its way to the loop, with where its answer goes.
pub(crate) struct Envelope {
    pub(crate) request: Request,
    pub(crate) lease: Lease,
    /// A controller planned outside the loop (tunables), ready to adopt.
    pub(crate) prepared: Option<Box<Controller>>,
    /// A recorder to start (then `request` is ignored).
    pub(crate) recorder: Option<Box<dyn FrameSink>>,
    pub(crate) reply: futures_channel::oneshot::Sender<Reply>,
}

/// The event fan-out: every subscriber has a bounded queue; a full one drops (and counts).
#[derive(Default)]
pub(crate) struct EventBus {
    subscribers: Mutex<Vec<SyncSender<Event>>>,
    pub(crate) dropped: AtomicU64,
}

impl EventBus {
    pub(crate) fn publish(&self, e: &Event) {
        // try_lock: the control thread never waits for a subscriber being added.
        let Ok(mut subs) = self.subscribers.try_lock() else {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        subs.retain(|s| match s.try_send(e.clone()) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        });
    }
}

/// What the loop shares with its handles and the supervisor.
pub(crate) struct Shared {
    pub(crate) snapshot: Mutex<Snapshot>,
    pub(crate) events: EventBus,
    pub(crate) stop: AtomicBool,
    /// The robot and gait in force (for planning tunables outside the loop).
    pub(crate) config: Mutex<(Vec<SegmentSpec>, GaitConfig)>,
    /// Iterations the loop has completed (the supervisor's view of its liveness).
    pub(crate) iterations: AtomicU64,
    /// Set when the control thread ended (normally or by a panic).
    pub(crate) control_done: AtomicBool,
    /// The health that is not the loop's (recording, surfaces, fatal), merged into every
    /// snapshot a handle takes.
    pub(crate) health: Mutex<Health>,
    pub(crate) fatal: AtomicBool,
    /// The connected rig's emergency vent.
    pub(crate) emergency: Mutex<Option<softworm_hal::EmergencyVent>>,
    /// Where events go besides the bus (the recorder), for threads other than the loop.
    pub(crate) recorder_tx: Mutex<Option<SyncSender<control_loop::ToRecorder>>>,
    pub(crate) recorder_thread: Mutex<Option<JoinHandle<Result<(), String>>>>,
    pub(crate) supervision: Supervision,
    pub(crate) hooks: TestHooks,
    pub(crate) surface_panicked: AtomicBool,
    /// The control thread's panic, noted by the panic hook before it prints (a backtrace
    /// can take seconds to symbolise); the supervisor makes it fatal at once.
    pub(crate) control_panic: Mutex<Option<String>>,
    pub(crate) control_panicked: AtomicBool,
    pub(crate) started: std::time::Instant,
    pub(crate) unix_start_ns: u64,
}

impl Shared {
    /// An event from a thread other than the loop: to every subscriber and the recording.
    pub(crate) fn emit(&self, e: Event) {
        self.events.publish(&e);
        let unix_ns = self.unix_start_ns + self.started.elapsed().as_nanos() as u64;
        if let Ok(tx) = self.recorder_tx.lock()
            && let Some(tx) = tx.as_ref()
        {
            let _ = tx.try_send(control_loop::ToRecorder::Event(unix_ns, e));
        }
    }

    /// Records a condition the run cannot go on with: vents through the emergency path,
    /// reports it, and the shell exits non-zero. The first reason is kept.
    pub(crate) fn set_fatal(&self, why: String) {
        if self.fatal.swap(true, Ordering::SeqCst) {
            return;
        }
        self.emergency_vent();
        if let Ok(mut h) = self.health.lock() {
            h.fatal = Some(why.clone());
        }
        self.emit(Event::Fault {
            kind: "fatal".into(),
            message: format!("{why}: everything vented; the daemon stops"),
        });
    }

    pub(crate) fn emergency_vent(&self) {
        if let Ok(e) = self.emergency.try_lock()
            && let Some(v) = e.as_ref()
        {
            v();
        }
    }

    /// Ends the recording (footer, last flush) if the loop cannot: after a panic or a fatal
    /// stall of the control thread.
    pub(crate) fn finish_recording(&self) {
        if let Ok(mut tx) = self.recorder_tx.lock()
            && let Some(tx) = tx.take()
        {
            let _ = tx.send(control_loop::ToRecorder::Finish);
        }
        let h = self.recorder_thread.lock().ok().and_then(|mut h| h.take());
        if let Some(h) = h {
            let failed = match h.join() {
                Ok(Ok(())) => None,
                Ok(Err(e)) => Some(e),
                Err(_) => Some("the recording thread panicked".to_string()),
            };
            if let Some(e) = failed {
                tracing::error!("recording: {e}");
                if let Ok(mut hl) = self.health.lock()
                    && hl.recording.state == RecordingState::Ok
                {
                    hl.recording.state = if e.contains("No space left") {
                        RecordingState::DiskFull
                    } else {
                        RecordingState::Stopped
                    };
                    hl.recording.detail = e;
                }
            }
        }
    }
}

/// A running control loop. Dropping it shuts the loop down (venting first).
pub struct Runtime {
    handle: Handle,
    thread: Option<JoinHandle<()>>,
    supervisor: Option<JoinHandle<()>>,
}

/// A cheap, clonable way to talk to the loop from any thread.
#[derive(Clone)]
pub struct Handle {
    inbox: SyncSender<Envelope>,
    shared: Arc<Shared>,
}

impl Runtime {
    /// Starts the control thread and its supervisor. The rig is connected on `Configure` (or
    /// at once with `autostart`).
    pub fn spawn(
        config: RuntimeConfig,
        backend: Box<dyn RigBackend>,
    ) -> Result<Runtime, RuntimeError> {
        config.validate()?;
        let (tx, rx) = sync_channel::<Envelope>(256);
        let names: Vec<String> = config.segments.iter().map(|s| s.name.clone()).collect();
        let unix_start_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let shared = Arc::new(Shared {
            snapshot: Mutex::new(Snapshot::initial(&names, &config)),
            events: EventBus::default(),
            stop: AtomicBool::new(false),
            config: Mutex::new((config.segments.clone(), config.gait.clone())),
            iterations: AtomicU64::new(0),
            control_done: AtomicBool::new(false),
            health: Mutex::new(Health {
                recording: RecordingHealth {
                    state: if config.recorder.is_some() {
                        RecordingState::Ok
                    } else {
                        RecordingState::Off
                    },
                    detail: String::new(),
                },
                ..Health::default()
            }),
            fatal: AtomicBool::new(false),
            emergency: Mutex::new(None),
            recorder_tx: Mutex::new(None),
            recorder_thread: Mutex::new(None),
            supervision: config.supervision,
            hooks: config.test_hooks,
            surface_panicked: AtomicBool::new(false),
            control_panic: Mutex::new(None),
            control_panicked: AtomicBool::new(false),
            started: std::time::Instant::now(),
            unix_start_ns,
        });
        // Subscribed before the loop starts, so the log misses nothing.
        let log_events = {
            let (etx, erx) = sync_channel(4096);
            if let Ok(mut s) = shared.events.subscribers.lock() {
                s.push(etx);
            }
            erx
        };
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("softworm-control".into())
            .spawn(move || {
                supervisor::mark_control_thread(&sh);
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    control_loop::run(config, backend, rx, sh.clone())
                }));
                if let Err(p) = r {
                    // The loop's rig went with the unwinding (a board's driver vents on its
                    // way down); the emergency path first, then close the recording.
                    sh.set_fatal(format!(
                        "the control thread panicked: {}",
                        panic_message(p.as_ref())
                    ));
                    sh.finish_recording();
                }
                sh.control_done.store(true, Ordering::SeqCst);
            })
            .map_err(|e| RuntimeError::Config(format!("cannot start the control thread: {e}")))?;
        let sh = shared.clone();
        let supervisor = std::thread::Builder::new()
            .name("softworm-supervisor".into())
            .spawn(move || supervisor::run(sh, log_events))
            .map_err(|e| {
                RuntimeError::Config(format!("cannot start the supervisor thread: {e}"))
            })?;
        Ok(Runtime {
            handle: Handle { inbox: tx, shared },
            thread: Some(thread),
            supervisor: Some(supervisor),
        })
    }

    /// A handle for surfaces.
    pub fn handle(&self) -> Handle {
        self.handle.clone()
    }

    /// Vents, closes the link, flushes the recorder and waits for the control thread.
    pub fn shutdown(mut self) {
        self.stop_and_join(None);
    }

    /// As [`Runtime::shutdown`], waiting at most `limit` for a control thread that may be
    /// stuck (after a fatal stall); `false` if it did not end (the process should exit: the
    /// rig was vented through its emergency path and the recording closed).
    pub fn shutdown_within(mut self, limit: Duration) -> bool {
        self.stop_and_join(Some(limit))
    }

    /// Whether the control thread has ended (after a shutdown request, `Finalized`, or a
    /// panic).
    pub fn finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Why the run cannot go on, if it cannot (see [`Health::fatal`]).
    pub fn fatal(&self) -> Option<String> {
        self.handle.fatal()
    }

    fn stop_and_join(&mut self, limit: Option<Duration>) -> bool {
        self.handle.shared.stop.store(true, Ordering::SeqCst);
        let t0 = std::time::Instant::now();
        if let Some(t) = self.thread.take() {
            match limit {
                None => {
                    let _ = t.join();
                }
                Some(limit) => {
                    while !t.is_finished() {
                        if t0.elapsed() > limit {
                            self.handle.shared.finish_recording();
                            return false;
                        }
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    let _ = t.join();
                }
            }
        }
        if let Some(s) = self.supervisor.take() {
            let _ = s.join();
        }
        true
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        let limit = self.handle.fatal().map(|_| Duration::from_secs(2));
        self.stop_and_join(limit);
    }
}

impl Handle {
    /// Sends a one-shot request; the answer arrives on the returned receiver (await it, or use
    /// [`Handle::request_blocking`]). Never blocks.
    pub fn request(
        &self,
        request: Request,
    ) -> Result<futures_channel::oneshot::Receiver<Reply>, RuntimeError> {
        self.request_as(Lease::OneShot, request)
    }

    /// Sends a request on behalf of `lease` (a teleop session keeps what it sets in motion
    /// alive by its heartbeats; see [`Lease`]).
    pub fn request_as(
        &self,
        lease: Lease,
        request: Request,
    ) -> Result<futures_channel::oneshot::Receiver<Reply>, RuntimeError> {
        let prepared = match &request {
            Request::SetTunables(t) => match self.prepare(t) {
                Ok(c) => Some(Box::new(c)),
                Err(e) => {
                    let (tx, rx) = futures_channel::oneshot::channel();
                    let _ = tx.send(Reply::refused(Refusal::Value, e.to_string()));
                    return Ok(rx);
                }
            },
            _ => None,
        };
        let (tx, rx) = futures_channel::oneshot::channel();
        self.inbox
            .try_send(Envelope {
                request,
                lease,
                prepared,
                recorder: None,
                reply: tx,
            })
            .map_err(|e| match e {
                TrySendError::Full(_) => RuntimeError::Busy,
                TrySendError::Disconnected(_) => RuntimeError::Gone,
            })?;
        Ok(rx)
    }

    /// Starts recording into `sink` from now on (a shell that must first make sure it may
    /// run, e.g. that no other daemon has its name, before anything is recorded). Refused
    /// when the runtime already records.
    pub fn attach_recorder(
        &self,
        sink: Box<dyn FrameSink>,
        timeout: Duration,
    ) -> Result<Reply, RuntimeError> {
        let (tx, mut rx) = futures_channel::oneshot::channel();
        self.inbox
            .try_send(Envelope {
                request: Request::Heartbeat,
                lease: Lease::OneShot,
                prepared: None,
                recorder: Some(sink),
                reply: tx,
            })
            .map_err(|e| match e {
                TrySendError::Full(_) => RuntimeError::Busy,
                TrySendError::Disconnected(_) => RuntimeError::Gone,
            })?;
        wait_reply(&mut rx, timeout)
    }

    /// Sends a request and waits for its answer (at most `timeout`).
    pub fn request_blocking(
        &self,
        request: Request,
        timeout: Duration,
    ) -> Result<Reply, RuntimeError> {
        let mut rx = self.request(request)?;
        wait_reply(&mut rx, timeout)
    }

    /// The newest state, with the health of the recording and the surfaces.
    pub fn snapshot(&self) -> Snapshot {
        let mut s = match self.shared.snapshot.lock() {
            Ok(s) => s.clone(),
            Err(p) => p.into_inner().clone(),
        };
        let guard = (s.health.guarded_session, s.health.manual_hold_left_s);
        s.health = match self.shared.health.lock() {
            Ok(h) => h.clone(),
            Err(p) => p.into_inner().clone(),
        };
        (s.health.guarded_session, s.health.manual_hold_left_s) = guard;
        s
    }

    /// Every event from now on, through a queue of `capacity`; when the reader falls behind,
    /// events are dropped and counted in [`Snapshot::dropped_events`].
    pub fn subscribe(&self, capacity: usize) -> Receiver<Event> {
        let (tx, rx) = sync_channel(capacity.max(1));
        if let Ok(mut s) = self.shared.events.subscribers.lock() {
            s.push(tx);
        }
        rx
    }

    /// Asks the loop to vent, close the link and end (as [`Runtime::shutdown`] does, from any
    /// thread).
    pub fn request_shutdown(&self) {
        self.shared.stop.store(true, Ordering::SeqCst);
    }

    /// Why the run cannot go on, if it cannot.
    pub fn fatal(&self) -> Option<String> {
        if !self.shared.fatal.load(Ordering::SeqCst) {
            return None;
        }
        self.shared.health.lock().ok().and_then(|h| h.fatal.clone())
    }

    /// Declares that the run cannot go on (a surface that could not be restarted): vents
    /// through the emergency path and reports it; the shell exits non-zero.
    pub fn fail(&self, why: impl Into<String>) {
        self.shared.set_fatal(why.into());
    }

    /// For the tests of the supervision: panics once when a `surface_panic` test hook for
    /// `surface` is due. Surfaces call it in their loops; without hooks it is one comparison.
    #[doc(hidden)]
    pub fn test_hook_surface(&self, surface: &str) {
        if let Some((name, at)) = self.shared.hooks.surface_panic
            && name == surface
            && self.shared.started.elapsed().as_secs_f64() >= at
            && !self.shared.surface_panicked.swap(true, Ordering::SeqCst)
        {
            panic!("test hook: the {surface} surface panics");
        }
    }

    /// Registers a surface (`ros`, `ipc`, `foxglove`) so its health is shown everywhere; the
    /// reporter is how it says what it is doing.
    pub fn surface(&self, name: &'static str) -> SurfaceReporter {
        SurfaceReporter::new(self.shared.clone(), name)
    }

    /// The gait's tunables in force.
    pub fn tunables(&self) -> Tunables {
        let c = self.shared.config.lock().unwrap_or_else(|p| p.into_inner());
        Tunables::of(&c.0, &c.1)
    }

    /// Plans with changed tunables, outside the control thread; the loop only adopts the
    /// result.
    fn prepare(&self, t: &Tunables) -> Result<Controller, TunableError> {
        let (segments, gait) = {
            let c = self.shared.config.lock().unwrap_or_else(|p| p.into_inner());
            (c.0.clone(), c.1.clone())
        };
        t.planned(&segments, &gait).map(|(_, _, ctl)| ctl)
    }

    /// Holds every lock the control thread shares (snapshot, robot config, event
    /// subscribers, health, emergency vent) for `d` on the calling thread: the loop must
    /// keep stepping meanwhile. For tests of the strict real-time rule.
    #[doc(hidden)]
    pub fn hold_shared_locks_for_test(&self, d: Duration) {
        let _a = self.shared.snapshot.lock();
        let _b = self.shared.config.lock();
        let _c = self.shared.events.subscribers.lock();
        let _d = self.shared.health.lock();
        let _e = self.shared.emergency.lock();
        let _f = self.shared.recorder_tx.lock();
        std::thread::sleep(d);
    }
}

/// Waits (polling, from a thread that may block) for a reply, at most `timeout`.
fn wait_reply(
    rx: &mut futures_channel::oneshot::Receiver<Reply>,
    timeout: Duration,
) -> Result<Reply, RuntimeError> {
    let t0 = std::time::Instant::now();
    loop {
        match rx.try_recv() {
            Ok(Some(r)) => return Ok(r),
            Ok(None) => {}
            Err(_) => return Err(RuntimeError::Gone),
        }
        if t0.elapsed() > timeout {
            return Err(RuntimeError::Timeout(timeout));
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

impl Tunables {
    /// The tunables of a robot and gait (rate limit: the slowest segment's).
    pub fn of(segments: &[SegmentSpec], gait: &GaitConfig) -> Tunables {
        Tunables {
            // The planner's choice where it chooses (the configured value if it cannot).
            stroke_m: if gait.stroke_auto {
                softworm_control::longest_stroke_m(segments, gait).unwrap_or(gait.stroke_m)
            } else {
                gait.stroke_m
            },
            rate_limit_pa_per_s: segments
                .iter()
                .map(|s| s.max_rate_pa_per_s)
                .fold(f64::INFINITY, f64::min),
            settle_dwell_s: gait.settle_dwell_s,
            settle_band_pa: gait.settle_band_pa,
            friction_safety_factor: gait.friction_safety_factor,
            gait_mode: gait.mode,
        }
    }

    /// Ranges a user may set (the model may still refuse a value inside them).
    pub fn validate(&self) -> Result<(), TunableError> {
        let check =
            |name: &'static str, v: f64, lo: f64, hi: f64, unit: &'static str, scale: f64| {
                if v.is_finite() && v >= lo && v <= hi {
                    Ok(())
                } else {
                    Err(TunableError::OutOfRange {
                        name,
                        min: lo * scale,
                        max: hi * scale,
                        unit,
                        got: v * scale,
                    })
                }
            };
        check("stroke", self.stroke_m, 0.5e-3, 30e-3, "mm", 1e3)?;
        check(
            "rate limit",
            self.rate_limit_pa_per_s,
            1e3,
            5e6,
            "kPa/s",
            1e-3,
        )?;
        check("settle dwell", self.settle_dwell_s, 0.01, 10.0, "s", 1.0)?;
        check("settle band", self.settle_band_pa, 100.0, 20e3, "kPa", 1e-3)?;
        check(
            "friction safety factor",
            self.friction_safety_factor,
            1.0,
            10.0,
            "",
            1.0,
        )
    }

    /// The robot and gait with these values and the controller planned from them, or why
    /// not: out of range, or a value the model cannot honour (the checks a parameter set at
    /// run time passes, for a shell to apply values before the start).
    pub fn planned(
        &self,
        segments: &[SegmentSpec],
        gait: &GaitConfig,
    ) -> Result<(Vec<SegmentSpec>, GaitConfig, Controller), TunableError> {
        self.validate()?;
        let (mut segments, mut gait) = (segments.to_vec(), gait.clone());
        self.apply(&mut segments, &mut gait);
        gait.validate()
            .map_err(|e| TunableError::Gait(e.to_string()))?;
        let ctl = Controller::new(&segments, gait.clone());
        if let Some(f) = &ctl.status().fault {
            return Err(TunableError::Unplannable(f.to_string()));
        }
        Ok((segments, gait, ctl))
    }

    /// Writes these values into a robot and gait.
    pub fn apply(&self, segments: &mut [SegmentSpec], gait: &mut GaitConfig) {
        // A stroke set to other than the planner's choice is the operator's from now on.
        let planners = gait.stroke_auto
            && softworm_control::longest_stroke_m(segments, gait)
                .is_ok_and(|s| s.to_bits() == self.stroke_m.to_bits());
        gait.stroke_m = self.stroke_m;
        gait.stroke_auto = planners;
        gait.settle_dwell_s = self.settle_dwell_s;
        gait.settle_band_pa = self.settle_band_pa;
        gait.friction_safety_factor = self.friction_safety_factor;
        gait.mode = self.gait_mode;
        for s in segments {
            s.max_rate_pa_per_s = self.rate_limit_pa_per_s;
        }
    }
}

impl Snapshot {
    fn initial(names: &[String], config: &RuntimeConfig) -> Snapshot {
        Snapshot {
            time_s: 0.0,
            unix_ns: 0,
            lifecycle: Lifecycle::Unconfigured,
            mode: softworm_control::Mode::Idle,
            stage: softworm_control::Stage::Crawl(0),
            segments: vec![
                SegmentState {
                    pressure_pa: f64::NAN,
                    vented: true,
                    stretch: 1.0,
                    ..Default::default()
                };
                names.len()
            ],
            segment_names: names.to_vec(),
            cycles: 0,
            distance_m: 0.0,
            distance_source: DistanceSource::Model,
            inserted: false,
            at_plate: false,
            tip_contact: false,
            faults: Vec::new(),
            goal: None,
            timing: LoopTiming {
                period_s: 1.0 / config.rate_hz,
                ..Default::default()
            },
            link: LinkState::default(),
            dropped_events: 0,
            dropped_frames: 0,
            health: Health::default(),
        }
    }
}
