//! The control thread: one iteration per period, never waiting on a surface or the disk.
//!
//! The strict real-time rule, as copper-rs has it: in steady state (any lifecycle state, a
//! goal running or not, faulted, the link down) an iteration allocates nothing, takes no lock
//! it could wait for (shared state is taken with `try_lock`; a period's update is skipped
//! rather than waited for), and writes no log line (events go to the supervisor thread,
//! which logs them). Allocation happens only on events: a request, a lifecycle change, a
//! fault (`tests/realtime.rs` counts it).

use crate::api::*;
use crate::guard::{Expiry, Guard};
use crate::limits::{ChannelLimit, LimitedRig, Violation};
use crate::timing::PeriodStats;
use crate::{Envelope, RuntimeConfig, Shared, TestHooks};
use softworm_control::replay::Event as ReplayEvent;
use softworm_control::{Controller, Fault, Mode, Request as Ctl, Role, SegmentSpec};
use softworm_hal::{
    Command, MAX_CHANNELS, PressureRig, RigBackend, RigError, SimTruth, TrackedGeometry,
};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One control step's worth of a run, for the recorder. Fixed size: the loop does not
/// allocate for it.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// Unix time (ns).
    pub unix_ns: u64,
    /// The loop's clock (s since start).
    pub time_s: f64,
    /// Lifecycle state.
    pub lifecycle: Lifecycle,
    /// Controller mode name.
    pub mode: &'static str,
    /// Gait stage name.
    pub stage: &'static str,
    /// How many of the per-segment entries are used.
    pub segments: usize,
    /// Measured pressure per segment (Pa), when a sample arrived this step.
    pub measured_pa: [Option<f64>; MAX_CHANNELS],
    /// The set-point per segment as the rig has it (Pa; 0 when vented; NaN while the rig
    /// cannot say): what a board acknowledged.
    pub commanded_pa: [f64; MAX_CHANNELS],
    /// A sample arrived this step.
    pub fresh_sample: bool,
    /// The prong contact switch.
    pub tip_contact: bool,
    /// Simulation truth (sim backend only).
    pub truth: Option<SimTruth>,
    /// The rig's newest geometry-tracker frame, if it has a tracker (recorded once per
    /// [`TrackedGeometry::frame`]).
    pub geometry: Option<TrackedGeometry>,
    /// The controller's side of the step, for `wormctl replay`: `None` when the controller
    /// did not step (no rig connected).
    pub control: Option<ControlIo>,
}

/// What the controller read and gave at one step (before the loop's own vent, when it is
/// not active), numbered from its last build: with the [`ReplayEvent`]s sent before it,
/// enough to replay the run.
#[derive(Clone, Copy, Debug)]
pub struct ControlIo {
    /// Steps since the controller was built (from 0).
    pub step: u64,
    /// The sample it read.
    pub sample: Option<softworm_hal::Sample>,
    /// The command it gave.
    pub command: Command,
}

/// Where the recorder thread puts frames and events (an MCAP writer, in the shells).
/// Called on the recorder's own thread, never on the control thread.
pub trait FrameSink: Send {
    /// One control step.
    fn frame(&mut self, f: &Frame);
    /// An event, stamped with Unix time (ns).
    fn event(&mut self, unix_ns: u64, e: &Event);
    /// Something done to the controller (built, asked, given a plan, faulted from outside),
    /// before the [`Frame::control`] of the step it precedes. Default: not kept.
    fn control_event(&mut self, _e: &ReplayEvent) {}
    /// Called after each message with the wall clock (Unix ns): flush what is due.
    fn tick(&mut self, unix_ns: u64);
    /// The run ended: write what is left and close. The error says what was lost.
    fn finish(&mut self) -> Result<(), String>;
    /// Why the recording stopped, once it has (a failed write: `DiskFull` when the disk is
    /// full, else `Stopped`); `None` while it records.
    fn failure(&self) -> Option<(RecordingState, &str)> {
        None
    }
}

// Frames are nearly every message: boxing them would allocate in the control loop.
#[allow(clippy::large_enum_variant)]
pub(crate) enum ToRecorder {
    Frame(Frame),
    Event(u64, Event),
    Control(Box<ReplayEvent>),
    Finish,
}

/// About 8 s of frames at 1 kHz: the writer falls behind only when the disk stalls.
const RECORDER_QUEUE: usize = 8192;
/// How long the loop keeps commanding "vent" before it closes the link after a fault (s).
const ERROR_VENT_S: f64 = 0.5;
/// Requests handled per iteration at most (the rest wait one period).
const REQUESTS_PER_STEP: usize = 16;

fn spawn_recorder(
    mut sink: Box<dyn FrameSink>,
    shared: Arc<Shared>,
    hooks: TestHooks,
) -> (SyncSender<ToRecorder>, JoinHandle<Result<(), String>>) {
    let (tx, rx) = sync_channel::<ToRecorder>(RECORDER_QUEUE);
    let h = std::thread::Builder::new()
        .name("softworm-recorder".into())
        .spawn(move || {
            let started = Instant::now();
            let mut reported = false;
            let mut panicked: Option<String> = None;
            for m in rx {
                if panicked.is_some() {
                    if matches!(m, ToRecorder::Finish) {
                        break;
                    }
                    continue;
                }
                let finish = matches!(m, ToRecorder::Finish);
                if finish {
                    break;
                }
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    if hooks
                        .recorder_panic_at_s
                        .is_some_and(|t| started.elapsed().as_secs_f64() >= t)
                    {
                        panic!("test hook: the recorder panics");
                    }
                    match m {
                        ToRecorder::Frame(f) => {
                            sink.frame(&f);
                            sink.tick(f.unix_ns);
                        }
                        ToRecorder::Event(t, e) => {
                            sink.event(t, &e);
                            sink.tick(t);
                        }
                        ToRecorder::Control(e) => sink.control_event(&e),
                        ToRecorder::Finish => {}
                    }
                }));
                if let Err(p) = r {
                    let why = format!(
                        "the recorder panicked: {}; the run goes on unrecorded (the file so far \
                         has no footer: wormctl recover reads it)",
                        crate::panic_message(p.as_ref())
                    );
                    set_recording(&shared, RecordingState::Stopped, &why);
                    panicked = Some(why);
                    continue;
                }
                if !reported && let Some((state, why)) = sink.failure() {
                    reported = true;
                    set_recording(&shared, state, why);
                }
            }
            match panicked {
                Some(why) => Err(why),
                None => sink.finish(),
            }
        })
        .expect("spawning the recorder thread");
    (tx, h)
}

/// The recording stopped: into the health and as an event (on the recorder's thread).
fn set_recording(shared: &Shared, state: RecordingState, why: &str) {
    if let Ok(mut h) = shared.health.lock() {
        h.recording.state = state;
        h.recording.detail = why.to_string();
    }
    shared.events.publish(&Event::Supervision {
        subject: "recording",
        level: 2,
        message: format!("recording {}: {why}", state.label()),
    });
}

/// The connecting thread's result: the rig, and a controller planned off the loop's thread
/// (planning the resolved model's tables takes a good part of a second).
type Connected = (Box<dyn PressureRig + Send>, Controller, Vec<SegmentSpec>);
type Connecting = JoinHandle<Result<Connected, RigError>>;

struct Loop {
    speed: f64,
    backend: Arc<Mutex<Box<dyn RigBackend>>>,
    rig: Option<LimitedRig>,
    /// This runtime's id in the process-wide emergency registry.
    emergency_id: u64,
    connecting: Option<(Connecting, Vec<futures_channel::oneshot::Sender<Reply>>)>,
    ctl: Controller,
    segments: Vec<SegmentSpec>,
    names: Vec<String>,
    roles: Vec<Role>,
    outer_radius_m: Vec<f64>,
    lifecycle: Lifecycle,
    latched: Vec<String>,
    /// Slips the controller has seen that were said (a warning each).
    slips_said: u32,
    error_since_s: Option<f64>,
    next_goal_id: u64,
    goal: Option<(u64, GoalKind)>,
    last_progress: (u32, u32, &'static str),
    goal_base: (u32, f64, u32),
    tip0_m: Option<f64>,
    recorder: Option<SyncSender<ToRecorder>>,
    dropped_frames: u64,
    /// Steps of the controller since it was built.
    ctl_steps: u64,
    shared: Arc<Shared>,
    unix_start_ns: u64,
    started: Instant,
    timing: LoopTiming,
    link: LinkState,
    /// What the controller asked last, and what the rig says it has.
    last_cmd: Command,
    applied: Option<Command>,
    tip_contact: bool,
    last_measured: [f64; MAX_CHANNELS],
    guard: Guard,
    /// Tunables adopted but not yet written to the shared config (its lock was busy).
    pending_config: Option<Vec<SegmentSpec>>,
    hooks: TestHooks,
    stalled_once: bool,
}

pub(crate) fn run(
    config: RuntimeConfig,
    backend: Box<dyn RigBackend>,
    inbox: Receiver<Envelope>,
    shared: Arc<Shared>,
) {
    let (fifo, locked, warnings) = crate::realtime::apply(config.realtime);
    let unix_start_ns = shared.unix_start_ns;
    let hooks = config.test_hooks;
    let (recorder, rec_thread) = match config.recorder {
        Some(sink) => {
            let (tx, h) = spawn_recorder(sink, shared.clone(), hooks);
            (Some(tx), Some(h))
        }
        None => (None, None),
    };
    if let Some(tx) = &recorder
        && let Ok(mut slot) = shared.recorder_tx.lock()
    {
        *slot = Some(tx.clone());
    }
    if let Some(h) = rec_thread
        && let Ok(mut slot) = shared.recorder_thread.lock()
    {
        *slot = Some(h);
    }
    let period = Duration::from_secs_f64(1.0 / config.rate_hz);
    // Spinning only pays (and only is fair to the rest of the machine) at real-time priority.
    let spin = if fifo {
        Duration::from_micros(u64::from(config.realtime.spin_us)).min(period / 2)
    } else {
        Duration::ZERO
    };
    let sup = config.supervision;
    let shared_started = shared.started;
    static NEXT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    let mut lp = Loop {
        speed: config.speed,
        backend: Arc::new(Mutex::new(backend)),
        rig: None,
        emergency_id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
        connecting: None,
        ctl: Controller::new(&config.segments, config.gait.clone()),
        names: config.segments.iter().map(|s| s.name.clone()).collect(),
        roles: config.segments.iter().map(|s| s.role).collect(),
        outer_radius_m: config
            .segments
            .iter()
            .map(|s| s.actuator.geometry.inner_radius_m + s.actuator.geometry.wall_m)
            .collect(),
        segments: config.segments,
        lifecycle: Lifecycle::Unconfigured,
        latched: Vec::new(),
        slips_said: 0,
        error_since_s: None,
        next_goal_id: 1,
        goal: None,
        last_progress: (0, 0, ""),
        goal_base: (0, 0.0, 0),
        tip0_m: None,
        recorder,
        dropped_frames: 0,
        ctl_steps: 0,
        shared,
        unix_start_ns,
        // The epoch `unix_start_ns` was read at: frames' and events' Unix stamps are right.
        started: shared_started,
        timing: LoopTiming {
            period_s: period.as_secs_f64(),
            realtime: fifo,
            memory_locked: locked,
            ..Default::default()
        },
        link: LinkState::default(),
        last_cmd: Command::VENT_ALL,
        applied: Some(Command::VENT_ALL),
        tip_contact: false,
        last_measured: [f64::NAN; MAX_CHANNELS],
        guard: Guard::new(sup.session_timeout_s, sup.manual_hold_s),
        pending_config: None,
        hooks,
        stalled_once: false,
    };
    for w in warnings {
        lp.emit(Event::Info {
            warning: true,
            message: w,
        });
    }
    if fifo {
        lp.emit(Event::Info {
            warning: false,
            message: format!("control loop at SCHED_FIFO, memory locked: {locked}"),
        });
    }
    if config.autostart {
        lp.start_connect(None);
    }
    let stall_s = sup.stall_timeout_s;
    let mut stats = PeriodStats::new(config.rate_hz.round() as usize);
    let mut next = Instant::now();
    let mut last_start: Option<Instant> = None;
    let mut last_link_s = f64::NEG_INFINITY;
    loop {
        let start = Instant::now();
        if let Some(prev) = last_start {
            let late = start > next + period / 2;
            let p = (start - prev).as_secs_f64();
            if p > stall_s {
                lp.timing.stalls += 1;
            }
            lp.timing.longest_s = lp.timing.longest_s.max(p);
            if let Some((p50, p99, max)) = stats.push(p, late) {
                lp.timing.p50_s = p50;
                lp.timing.p99_s = p99;
                lp.timing.max_s = max;
            }
            lp.timing.overruns = stats.overruns;
            lp.timing.iterations = stats.iterations;
        }
        last_start = Some(start);
        lp.hooks_now();
        let now_s = lp.now_s();
        if lp.shared.stop.load(Ordering::SeqCst) {
            break;
        }
        for _ in 0..REQUESTS_PER_STEP {
            match inbox.try_recv() {
                Ok(env) => lp.handle(env, now_s),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => break,
            }
        }
        lp.poll_connect();
        lp.step(now_s);
        lp.guard_step(now_s);
        if now_s - last_link_s >= lp.speed {
            last_link_s = now_s;
            lp.refresh_link();
        }
        lp.flush_config();
        lp.publish(now_s);
        lp.shared.iterations.fetch_add(1, Ordering::Relaxed);
        next += period;
        let now = Instant::now();
        match next.checked_duration_since(now) {
            Some(d) => {
                if spin > Duration::ZERO {
                    if let Some(sleep) = d.checked_sub(spin) {
                        std::thread::sleep(sleep);
                    }
                    while Instant::now() < next {
                        std::hint::spin_loop();
                    }
                } else {
                    std::thread::sleep(d);
                }
            }
            // Far behind (a stall): start afresh rather than run a burst of iterations.
            None if now - next > period * 10 => next = now,
            None => {}
        }
    }
    lp.finish();
    if let Some(tx) = lp.recorder.take() {
        let _ = tx.send(ToRecorder::Finish);
    }
    lp.shared.finish_recording();
}

impl Loop {
    fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64() * self.speed
    }

    /// Wall seconds since the loop started (the guard's clock: a human's silence).
    fn wall_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    fn unix_ns(&self) -> u64 {
        self.unix_start_ns + self.started.elapsed().as_nanos() as u64
    }

    /// The faults a test asks for, at their time.
    fn hooks_now(&mut self) {
        let t = self.wall_s();
        if let Some((at, d)) = self.hooks.stall
            && !self.stalled_once
            && t >= at
        {
            self.stalled_once = true;
            let from_ns = self.unix_ns();
            std::thread::sleep(Duration::from_secs_f64(d));
            self.emit(Event::Info {
                warning: true,
                message: format!(
                    "test hook: the control loop was stalled from unix_ns {from_ns} for {d} s"
                ),
            });
        }
        if self.hooks.panic_at_s.is_some_and(|at| t >= at) {
            panic!("test hook: the control thread panics");
        }
    }

    fn emit(&mut self, e: Event) {
        self.shared.events.publish(&e);
        if let Some(tx) = &self.recorder {
            let t = self.unix_ns();
            if tx.try_send(ToRecorder::Event(t, e)).is_err() {
                self.dropped_frames += 1;
            }
        }
    }

    fn set_lifecycle(&mut self, to: Lifecycle, transition: &'static str) {
        let from = self.lifecycle;
        if from == to {
            return;
        }
        self.lifecycle = to;
        if !matches!(to, Lifecycle::Active) {
            self.guard.disarm();
        }
        self.emit(Event::Lifecycle {
            from,
            to,
            transition,
        });
    }

    /// A controller planned on the connecting thread, for the freshly configured rig.
    fn adopt_controller(&mut self, ctl: Controller, segments: Vec<SegmentSpec>) {
        self.note(|| ReplayEvent::Build(ctl.built_from().clone()));
        self.ctl = ctl;
        self.ctl_steps = 0;
        self.slips_said = 0;
        self.segments = segments;
        self.goal = None;
        self.tip0_m = None;
        if let Some(f) = self.ctl.fault() {
            let msg = f.to_string();
            self.emit(Event::Info {
                warning: true,
                message: msg.clone(),
            });
            self.latched = vec![msg];
        }
    }

    /// Every rig channel's limits, from the robot in force.
    fn limits(&self) -> [Option<ChannelLimit>; MAX_CHANNELS] {
        let mut l = [None; MAX_CHANNELS];
        for s in &self.segments {
            if s.channel < MAX_CHANNELS {
                l[s.channel] = Some(ChannelLimit {
                    max_pa: s.max_pressure_pa,
                    max_rate_pa_per_s: s.max_rate_pa_per_s,
                });
            }
        }
        l
    }

    fn start_connect(&mut self, reply: Option<futures_channel::oneshot::Sender<Reply>>) {
        if let Some((_, waiting)) = &mut self.connecting {
            if let Some(r) = reply {
                waiting.push(r);
            }
            return;
        }
        let backend = self.backend.clone();
        let shared = self.shared.clone();
        let h = std::thread::Builder::new()
            .name("softworm-connect".into())
            .spawn(move || {
                let (segments, gait) = {
                    let c = shared.config.lock().unwrap_or_else(|p| p.into_inner());
                    (c.0.clone(), c.1.clone())
                };
                let ctl = Controller::new(&segments, gait);
                let mut b = backend.lock().unwrap_or_else(|p| p.into_inner());
                b.connect().map(|rig| (rig, ctl, segments))
            });
        match h {
            Ok(h) => {
                self.link.status = Arc::from("connecting");
                self.connecting = Some((h, reply.into_iter().collect()));
            }
            Err(e) => {
                if let Some(r) = reply {
                    let _ = r.send(Reply::refused(
                        Refusal::Internal,
                        format!("cannot start connecting: {e}"),
                    ));
                }
            }
        }
    }

    fn poll_connect(&mut self) {
        let done = self
            .connecting
            .as_ref()
            .is_some_and(|(h, _)| h.is_finished());
        if !done {
            return;
        }
        let Some((h, waiting)) = self.connecting.take() else {
            return;
        };
        let result = h.join().unwrap_or_else(|_| {
            Err(RigError::Disconnected(
                "the connecting thread panicked".into(),
            ))
        });
        let reply = match result {
            Ok((rig, ctl, segments)) => {
                self.adopt_controller(ctl, segments);
                let mut rig = LimitedRig::new(rig, self.limits());
                let _ = rig.vent_all();
                if let Some(v) = rig.emergency_vent() {
                    crate::supervisor::register_emergency(self.emergency_id, v.clone());
                    if let Ok(mut e) = self.shared.emergency.lock() {
                        *e = Some(v);
                    }
                }
                self.rig = Some(rig);
                self.latched.clear();
                self.set_lifecycle(Lifecycle::Inactive, "configure");
                self.refresh_link();
                let describe = self.describe_backend();
                Reply::accepted(format!("configured: {describe}, every channel vented"))
            }
            Err(e) => {
                let kind = e.kind();
                let message = format!("configure failed: {e}");
                self.link.status = Arc::from(message.as_str());
                self.emit(Event::Info {
                    warning: true,
                    message: message.clone(),
                });
                Reply::refused(Refusal::Rig(kind), message)
            }
        };
        // autostart (drive): configured means activate as well.
        let autostart = waiting.is_empty() && reply.ok && self.lifecycle == Lifecycle::Inactive;
        for w in waiting {
            let _ = w.send(reply.clone());
        }
        if autostart {
            self.set_lifecycle(Lifecycle::Active, "activate");
        }
    }

    fn describe_backend(&self) -> String {
        self.backend
            .try_lock()
            .map(|b| b.describe())
            .unwrap_or_else(|_| "rig".into())
    }

    fn close_link(&mut self) {
        if let Some(mut rig) = self.rig.take() {
            let _ = rig.vent_all();
        }
        crate::supervisor::unregister_emergency(self.emergency_id);
        if let Ok(mut e) = self.shared.emergency.lock() {
            *e = None;
        }
        let backend = self.backend.clone();
        // A driver's shutdown may take a moment: not on the control thread.
        let _ = std::thread::Builder::new()
            .name("softworm-disconnect".into())
            .spawn(move || {
                backend
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .disconnect();
            });
        self.link = LinkState::default();
        self.applied = Some(Command::VENT_ALL);
    }

    fn refresh_link(&mut self) {
        match &self.rig {
            Some(r) => {
                let l = r.link();
                self.link.connected = l.connected;
                if !Arc::ptr_eq(&self.link.status, &l.status) {
                    self.link.status = l.status;
                }
                if !Arc::ptr_eq(&self.link.detail, &l.detail) {
                    self.link.detail = l.detail;
                }
                self.link.counters = l.counters;
            }
            None if self.connecting.is_some() => {}
            None => {}
        }
    }

    fn unknown_segment(&self, segment: &str) -> Reply {
        let names = self.names.join(", ");
        let msg = format!(
            "unknown segment {:?}; the worm has: {names}",
            sanitize(segment)
        );
        Reply::refused(Refusal::Value, msg)
    }

    fn need_active(&self) -> Result<(), Reply> {
        if self.lifecycle == Lifecycle::Active {
            Ok(())
        } else {
            Err(Reply::refused(
                Refusal::State,
                format!(
                    "the node is {}: it must be active (configure, then activate) to move the worm",
                    self.lifecycle.label()
                ),
            ))
        }
    }

    fn handle(&mut self, env: Envelope, now_s: f64) {
        let Envelope {
            request,
            lease,
            prepared,
            recorder,
            reply,
        } = env;
        if let Some(sink) = recorder {
            let _ = reply.send(self.attach_recorder(sink));
            return;
        }
        let wall = self.wall_s();
        self.guard.heard(lease, wall);
        if request == Request::Heartbeat {
            let _ = reply.send(Reply::accepted("alive"));
            return;
        }
        let words = describe_request(&request);
        let goal = GoalRequest::of(&request);
        if let Request::Lifecycle(Transition::Configure) = request
            && self.lifecycle == Lifecycle::Unconfigured
        {
            self.emit(Event::Handled {
                request: words,
                reply: Reply::accepted("configuring"),
                goal,
            });
            self.start_connect(Some(reply));
            return;
        }
        let guarded = request.clone();
        let r = self.answer(request, prepared, now_s);
        if r.ok {
            self.guard.accepted(lease, &guarded, wall);
        }
        self.emit(Event::Handled {
            request: words,
            reply: r.clone(),
            goal,
        });
        let _ = reply.send(r);
    }

    /// A lifecycle transition: possible only from its state (configure is answered once the
    /// rig is connected, by [`Loop::poll_connect`]).
    fn transition(&mut self, t: Transition, now_s: f64) -> Reply {
        use Lifecycle as L;
        match (t, self.lifecycle) {
            (Transition::Configure, _) => Reply::refused(
                Refusal::State,
                format!(
                    "configure is only possible from unconfigured (the node is {})",
                    self.lifecycle.label()
                ),
            ),
            (Transition::Activate, L::Inactive) => {
                self.set_lifecycle(L::Active, "activate");
                Reply::accepted("active: the worm may be pressurised")
            }
            (Transition::Deactivate, L::Active) => {
                self.end_goal_by_stop(now_s, "deactivated");
                self.set_lifecycle(L::Inactive, "deactivate");
                Reply::accepted("inactive: everything vented, link kept")
            }
            (Transition::Cleanup, L::Inactive) => {
                self.close_link();
                self.set_lifecycle(L::Unconfigured, "cleanup");
                Reply::accepted("unconfigured: link closed")
            }
            (Transition::Shutdown, L::Unconfigured | L::Inactive | L::Active) => {
                self.end_goal_by_stop(now_s, "shut down");
                self.close_link();
                self.set_lifecycle(L::Finalized, "shutdown");
                Reply::accepted("finalized: everything vented, link closed")
            }
            (t, s) => Reply::refused(
                Refusal::State,
                format!("{} is not possible from {}", t.label(), s.label()),
            ),
        }
    }

    fn answer(&mut self, request: Request, prepared: Option<Box<Controller>>, now_s: f64) -> Reply {
        match request {
            Request::Heartbeat => Reply::accepted("alive"),
            Request::Lifecycle(t) => self.transition(t, now_s),
            Request::Vent | Request::Stop => {
                let what = if request == Request::Vent {
                    "vented"
                } else {
                    "stopped"
                };
                let Some(rig) = &mut self.rig else {
                    return Reply::accepted(format!(
                        "{what}: no rig is connected, nothing to vent"
                    ));
                };
                let _ = rig.vent_all();
                self.end_goal_by_stop(now_s, what);
                Reply::accepted(format!("{what}: every segment vented"))
            }
            Request::ClearFaults => {
                let had = !self.latched.is_empty();
                self.latched.clear();
                match self.ctl_try(Ctl::ClearFaults, now_s) {
                    Ok(()) => Reply::accepted("fault cleared; everything vented"),
                    Err(_) if had => Reply::accepted("fault cleared"),
                    Err(e) => Reply::refused(Refusal::Controller, e.0),
                }
            }
            Request::SetSegmentPressure {
                segment,
                pressure_pa,
            } => {
                if let Err(r) = self.need_active() {
                    return r;
                }
                let Some(i) = find_segment(&self.names, &segment) else {
                    return self.unknown_segment(&segment);
                };
                match self.ctl_try(
                    Ctl::SetPressure {
                        role: self.roles[i],
                        pressure_pa,
                    },
                    now_s,
                ) {
                    Ok(()) => Reply::accepted(format!(
                        "{} held at {:.1} kPa",
                        self.names[i],
                        pressure_pa / 1e3
                    )),
                    Err(e) => Reply::refused(Refusal::Controller, e.0),
                }
            }
            Request::Crawl { distance_m, cycles } => {
                if let Err(r) = self.need_active() {
                    return r;
                }
                self.guard.end_manual();
                self.start_goal(GoalKind::Crawl, Ctl::Crawl { cycles, distance_m }, now_s)
            }
            Request::Insert {
                hole_angle_rad,
                tolerance_rad,
            } => {
                if let Err(r) = self.need_active() {
                    return r;
                }
                self.guard.end_manual();
                self.start_goal(
                    GoalKind::Insert,
                    Ctl::Insert {
                        hole_angle_rad,
                        tolerance_rad,
                    },
                    now_s,
                )
            }
            Request::Pause | Request::Resume => {
                if let Err(r) = self.need_active() {
                    return r;
                }
                let (ctl, done) = if request == Request::Pause {
                    (Ctl::Pause, "paused: set-points held, phase clocks stopped")
                } else {
                    (Ctl::Resume, "resumed")
                };
                match self.ctl_try(ctl, now_s) {
                    Ok(()) => Reply::accepted(done),
                    Err(e) => Reply::refused(Refusal::Controller, e.0),
                }
            }
            Request::VentSegment { segment } => {
                let Some(i) = find_segment(&self.names, &segment) else {
                    return self.unknown_segment(&segment);
                };
                match self.ctl_try(Ctl::VentSegment(self.roles[i]), now_s) {
                    Ok(()) => Reply::accepted(format!("{} vented", self.names[i])),
                    Err(e) => Reply::refused(Refusal::Controller, e.0),
                }
            }
            Request::CancelGoal => match self.ctl_try(Ctl::Cancel, now_s) {
                Ok(()) => Reply::accepted("cancelling: ending at a safe state"),
                Err(e) => Reply::refused(Refusal::Controller, e.0),
            },
            Request::SetTunables(t) => {
                let Some(p) = prepared else {
                    return Reply::refused(Refusal::Value, "tunables were not planned");
                };
                self.note(|| ReplayEvent::Adopt(p.built_from().clone()));
                match self.ctl.adopt_plan(&p) {
                    Ok(()) => {
                        let mut segments = self.segments.clone();
                        let mut gait = self.ctl.gait().clone();
                        t.apply(&mut segments, &mut gait);
                        self.segments = segments;
                        let limits = self.limits();
                        if let Some(r) = &mut self.rig {
                            r.set_limits(limits);
                        }
                        // The shared copy (for planning the next change) is written when its
                        // lock is free: never waited for here.
                        self.pending_config = Some(self.segments.clone());
                        Reply::accepted("gait tunables changed")
                    }
                    Err(e) => Reply::refused(Refusal::Controller, e.0),
                }
            }
        }
    }

    /// Starts the recorder thread on `sink` (at most one).
    fn attach_recorder(&mut self, sink: Box<dyn FrameSink>) -> Reply {
        if self.recorder.is_some() {
            return Reply::refused(Refusal::Busy, "already recording");
        }
        let (tx, h) = spawn_recorder(sink, self.shared.clone(), self.hooks);
        if let Ok(mut slot) = self.shared.recorder_tx.lock() {
            *slot = Some(tx.clone());
        }
        if let Ok(mut slot) = self.shared.recorder_thread.lock() {
            *slot = Some(h);
        }
        if let Ok(mut hl) = self.shared.health.lock() {
            hl.recording.state = RecordingState::Ok;
        }
        self.recorder = Some(tx);
        Reply::accepted("recording")
    }

    /// Writes adopted tunables to the shared config once its lock is free.
    fn flush_config(&mut self) {
        if self.pending_config.is_none() {
            return;
        }
        if let Ok(mut c) = self.shared.config.try_lock()
            && let Some(segments) = self.pending_config.take()
        {
            c.1 = self.ctl.gait().clone();
            c.0 = segments;
        }
    }

    fn start_goal(&mut self, kind: GoalKind, r: Ctl, now_s: f64) -> Reply {
        if self.goal.is_some() {
            return Reply::refused(Refusal::Busy, "a goal is already running: cancel it first");
        }
        match self.ctl_try(r, now_s) {
            Ok(()) => {
                let id = self.next_goal_id;
                self.next_goal_id += 1;
                self.goal = Some((id, kind));
                self.goal_base = (self.ctl.cycles(), self.distance_m(), self.ctl.attempts());
                self.last_progress = (
                    self.ctl.cycles(),
                    self.ctl.attempts(),
                    self.ctl.stage().name(),
                );
                Reply {
                    ok: true,
                    message: format!("goal {id} accepted"),
                    goal_id: Some(id),
                    refusal: None,
                }
            }
            Err(e) => Reply::refused(Refusal::Controller, e.0),
        }
    }

    /// Stops the controller (venting); a running goal ends with a result saying why.
    fn end_goal_by_stop(&mut self, now_s: f64, why: &str) {
        if self.ctl.mode() != Mode::Faulted {
            self.ctl_request(Ctl::Stop, now_s);
        }
        self.take_outcome(Some(why));
    }

    fn distance_m(&self) -> f64 {
        match (self.rig.as_ref().and_then(|r| r.sim_truth()), self.tip0_m) {
            (Some(t), Some(t0)) => t.tip_m - t0,
            _ => self.ctl.distance_estimate_m(),
        }
    }

    fn twist_angle_rad(&self) -> f64 {
        let p = self.ctl.commanded_pa(Role::Twister);
        self.ctl
            .predict(Role::Twister, p)
            .map_or(0.0, |s| s.twist_angle_rad)
    }

    fn take_outcome(&mut self, override_message: Option<&str>) {
        let out = self.ctl.take_outcome();
        let Some((id, kind)) = self.goal else {
            return;
        };
        let (success, canceled, message) = match (&out, override_message) {
            (Some(o), None) => (o.success, o.canceled, o.message.clone()),
            (Some(o), Some(w)) => (false, o.canceled, format!("{w}: {}", o.message)),
            (None, Some(w)) => (false, false, format!("{w}: everything vented")),
            (None, None) => return,
        };
        let distance_m = self.distance_m() - self.goal_base.1;
        let result = GoalResult {
            id,
            kind,
            success,
            canceled,
            distance_m,
            cycles: self.ctl.cycles() - self.goal_base.0,
            attempts: self.ctl.attempts() - self.goal_base.2,
            twist_angle_rad: self.twist_angle_rad(),
            message,
        };
        self.goal = None;
        self.emit(Event::GoalResult(result));
    }

    /// A fault from outside the controller: the controller vents and ends its goal, the
    /// lifecycle goes through errorprocessing (as for its own faults).
    fn fault(&mut self, f: Fault) {
        self.note(|| ReplayEvent::Fault(f.clone()));
        self.ctl.fault_from_outside(f);
    }

    /// Tells the recorder (if there is one) what was done to the controller, for a replay.
    /// Only then is the event made: without a recorder nothing is allocated.
    fn note(&mut self, e: impl FnOnce() -> ReplayEvent) {
        if let Some(tx) = &self.recorder
            && tx.try_send(ToRecorder::Control(Box::new(e()))).is_err()
        {
            self.dropped_frames += 1;
        }
    }

    /// [`Controller::try_request`], noted for a replay.
    fn ctl_try(&mut self, r: Ctl, now_s: f64) -> Result<(), softworm_control::Refused> {
        self.note(|| ReplayEvent::TryRequest {
            request: r,
            time_s: now_s,
        });
        self.ctl.try_request(r, now_s)
    }

    /// [`Controller::request`], noted for a replay.
    fn ctl_request(&mut self, r: Ctl, now_s: f64) {
        self.note(|| ReplayEvent::Request {
            request: r,
            time_s: now_s,
        });
        self.ctl.request(r, now_s);
    }

    fn step(&mut self, now_s: f64) {
        let Some(rig) = &mut self.rig else {
            return;
        };
        rig.set_time(now_s);
        let mut outside: Option<Fault> = None;
        let sample = match rig.poll() {
            Ok(s) => s,
            Err(RigError::Vented(why)) => {
                outside = Some(Fault::Rig(why.to_string()));
                None
            }
            // The link is down: the driver keeps the command and reconnects; the controller
            // faults on its own if readings stay away past its sample timeout.
            Err(_) => None,
        };
        if self.tip0_m.is_none() {
            self.tip0_m = rig.sim_truth().map(|t| t.tip_m);
        }
        if let Some(f) = outside {
            self.fault(f);
        }
        let mut cmd = self.ctl.step(now_s, sample.as_ref());
        let control = ControlIo {
            step: self.ctl_steps,
            sample,
            command: cmd,
        };
        self.ctl_steps += 1;
        if self.ctl.slips_detected() > self.slips_said {
            self.slips_said = self.ctl.slips_detected();
            self.emit(Event::Info {
                warning: true,
                message: format!(
                    "slip: the rear anchor went back more than {:.1} mm on the tether encoder \
                     while it held ({} seen); back-off level {} of {} (in the crawl it rises \
                     as the next cycle begins)",
                    softworm_control::SLIP_DETECT_M * 1e3,
                    self.slips_said,
                    self.ctl.backoff(),
                    softworm_control::MAX_BACKOFF
                ),
            });
        }
        if self.lifecycle != Lifecycle::Active || self.ctl.mode() == Mode::Faulted {
            cmd = Command::VENT_ALL;
        }
        let Some(rig) = &mut self.rig else {
            return;
        };
        let sent = rig.send_limited(&cmd);
        self.last_cmd = cmd;
        self.applied = rig.applied();
        match sent {
            Ok(None) => {}
            Ok(Some(v)) => self.violation(v),
            Err(RigError::Rejected(why)) => {
                let _ = rig.vent_all();
                self.fault(Fault::Rig(format!("the rig rejected the command: {why}")));
            }
            Err(_) => {}
        }
        let Some(rig) = &self.rig else {
            return;
        };
        if let Some(s) = &sample {
            self.tip_contact = s.tip_contact;
            for (i, seg) in self.segments.iter().enumerate().take(MAX_CHANNELS) {
                self.last_measured[i] = s
                    .pressure_pa
                    .get(seg.channel)
                    .copied()
                    .flatten()
                    .unwrap_or(f64::NAN);
            }
        }
        let truth = rig.sim_truth();
        let geometry = rig.tracked_geometry();
        // Goal bookkeeping.
        if self.goal.is_some() {
            let now = (
                self.ctl.cycles(),
                self.ctl.attempts(),
                self.ctl.stage().name(),
            );
            if now != self.last_progress {
                self.last_progress = now;
                if let Some((id, kind)) = self.goal {
                    let p = GoalProgress {
                        id,
                        kind,
                        distance_m: self.distance_m() - self.goal_base.1,
                        cycles: self.ctl.cycles() - self.goal_base.0,
                        attempts: self.ctl.attempts() - self.goal_base.2,
                        twist_angle_rad: self.twist_angle_rad(),
                    };
                    self.emit(Event::GoalProgress(p));
                }
            }
            if self.ctl.operation().is_none() {
                self.take_outcome(None);
            }
        }
        // A fault while active: vent (the controller did), show it, then close the link.
        if self.ctl.mode() == Mode::Faulted && self.lifecycle == Lifecycle::Active {
            let (message, kind) = self.ctl.fault().map_or_else(
                || ("fault".to_string(), "fault".to_string()),
                |f| (f.to_string(), f.kind().to_string()),
            );
            self.take_outcome(Some("faulted"));
            self.latched = vec![message.clone()];
            self.emit(Event::Fault { kind, message });
            self.set_lifecycle(Lifecycle::ErrorProcessing, "error");
            self.error_since_s = Some(now_s);
        }
        if self.lifecycle == Lifecycle::ErrorProcessing
            && self
                .error_since_s
                .is_some_and(|t| now_s - t >= ERROR_VENT_S * self.speed)
        {
            self.error_since_s = None;
            self.close_link();
            self.set_lifecycle(Lifecycle::Unconfigured, "error handled");
        }
        if let Some(tx) = &self.recorder {
            let n = self.segments.len().min(MAX_CHANNELS);
            let mut f = Frame {
                unix_ns: self.unix_start_ns + self.started.elapsed().as_nanos() as u64,
                time_s: now_s,
                lifecycle: self.lifecycle,
                mode: self.ctl.mode().name(),
                stage: self.ctl.stage().name(),
                segments: n,
                measured_pa: [None; MAX_CHANNELS],
                commanded_pa: [0.0; MAX_CHANNELS],
                fresh_sample: sample.is_some(),
                tip_contact: self.tip_contact,
                truth,
                geometry,
                control: Some(control),
            };
            for (i, seg) in self.segments.iter().take(n).enumerate() {
                if let Some(s) = &sample {
                    f.measured_pa[i] = s.pressure_pa.get(seg.channel).copied().flatten();
                }
                f.commanded_pa[i] = setpoint_of(self.applied.as_ref(), seg.channel);
            }
            if tx.try_send(ToRecorder::Frame(f)).is_err() {
                self.dropped_frames += 1;
            }
        }
    }

    /// A command broke a limit: the channel was vented instead (never sent above it); a
    /// bug, so the run faults and says which.
    fn violation(&mut self, v: Violation) {
        let name = self
            .segments
            .iter()
            .find(|s| s.channel == v.channel)
            .map_or("?", |s| s.name.as_str());
        let f = Fault::Rig(format!(
            "the controller asked {:.1} kPa of {name} (rig channel {}), above its limit {:.1} kPa: \
             not sent, vented",
            v.asked_pa / 1e3,
            v.channel,
            v.limit_pa / 1e3
        ));
        self.fault(f);
    }

    /// The dead-man guard: a silent session or an expired manual hold vents everything.
    fn guard_step(&mut self, now_s: f64) {
        if matches!(self.ctl.mode(), Mode::Idle | Mode::Faulted | Mode::Stopped) {
            self.guard.disarm();
        }
        let Some(expiry) = self.guard.poll(self.wall_s()) else {
            return;
        };
        let message = match expiry {
            Expiry::Session { id, silent_s } => format!(
                "heartbeat lost: teleop session {id:#x} silent for {:.0} ms (more than {:.0} ms): \
                 venting everything",
                silent_s * 1e3,
                self.shared.supervision.session_timeout_s * 1e3
            ),
            Expiry::ManualHold { held_s } => format!(
                "manual hold expired: a manual set-point was held {held_s:.1} s (manual_hold_s \
                 {} s) without being set again: venting everything",
                self.shared.supervision.manual_hold_s
            ),
        };
        if let Some(rig) = &mut self.rig {
            let _ = rig.vent_all();
        }
        self.end_goal_by_stop(now_s, "the dead-man guard vented");
        self.emit(Event::Info {
            warning: true,
            message,
        });
    }

    fn publish(&mut self, now_s: f64) {
        let distance = self.distance_m();
        let sim = self.rig.as_ref().and_then(|r| r.sim_truth()).is_some();
        let goal = self.goal.map(|(id, kind)| GoalProgress {
            id,
            kind,
            distance_m: distance - self.goal_base.1,
            cycles: self.ctl.cycles() - self.goal_base.0,
            attempts: self.ctl.attempts() - self.goal_base.2,
            twist_angle_rad: self.twist_angle_rad(),
        });
        let unix_ns = self.unix_ns();
        let dropped_events = self.shared.events.dropped.load(Ordering::Relaxed);
        let wall = self.wall_s();
        // try_lock: a surface copying the snapshot never holds up the loop; this period's
        // update is skipped instead (the next one carries everything).
        let Ok(mut s) = self.shared.snapshot.try_lock() else {
            return;
        };
        s.time_s = now_s;
        s.unix_ns = unix_ns;
        s.lifecycle = self.lifecycle;
        s.mode = self.ctl.mode();
        s.stage = self.ctl.stage();
        for (i, seg) in self.segments.iter().enumerate().take(s.segments.len()) {
            let p = self.last_measured.get(i).copied().unwrap_or(f64::NAN);
            let ch = seg.channel;
            let vented = match &self.applied {
                Some(a) => ch >= MAX_CHANNELS || a.vented(ch),
                None => false,
            };
            let commanded = if ch >= MAX_CHANNELS || self.last_cmd.vented(ch) {
                0.0
            } else {
                self.last_cmd.setpoint_pa[ch]
            };
            let shape = if p.is_finite() {
                self.ctl.predict(self.roles[i], p.max(0.0))
            } else {
                None
            };
            s.segments[i] = SegmentState {
                pressure_pa: p,
                setpoint_pa: setpoint_of(self.applied.as_ref(), ch),
                commanded_pa: commanded,
                vented,
                stretch: shape.map_or(1.0, |x| x.axial_stretch),
                diameter_m: shape.map_or(2.0 * self.outer_radius_m[i], |x| {
                    2.0 * x.radial_stretch * self.outer_radius_m[i]
                }),
                twist_rad: shape.map_or(0.0, |x| x.twist_angle_rad),
                contact: shape.is_some_and(|x| x.contact_normal_force_n > 0.0),
            };
        }
        s.cycles = self.ctl.cycles();
        s.distance_m = distance;
        s.distance_source = if sim {
            DistanceSource::SimTruth
        } else {
            DistanceSource::Model
        };
        s.inserted = self.ctl.inserted();
        s.at_plate = self.ctl.at_plate();
        s.tip_contact = self.tip_contact;
        if s.faults != self.latched {
            s.faults.clone_from(&self.latched);
        }
        s.goal = goal;
        s.timing = self.timing;
        if s.link != self.link {
            s.link.clone_from(&self.link);
        }
        s.dropped_events = dropped_events;
        s.dropped_frames = self.dropped_frames;
        s.health.guarded_session = self.guard.session();
        s.health.manual_hold_left_s = self.guard.manual_left_s(wall);
    }

    fn finish(&mut self) {
        let now_s = self.now_s();
        self.end_goal_by_stop(now_s, "shut down");
        if let Some(rig) = &mut self.rig {
            // A few times: a lossy link must not lose the one vent that matters.
            for _ in 0..3 {
                let _ = rig.vent_all();
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        // A connect still waiting for a board that does not answer is left to itself: the
        // end must not wait for it (its board, if it comes, is configured vented).
        let connecting = match self.connecting.take() {
            Some((h, _)) if h.is_finished() => {
                let _ = h.join();
                false
            }
            Some(_) => true,
            None => false,
        };
        self.rig = None;
        crate::supervisor::unregister_emergency(self.emergency_id);
        if !connecting {
            self.backend
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .disconnect();
        }
        self.applied = Some(Command::VENT_ALL);
        self.set_lifecycle(Lifecycle::Finalized, "shutdown");
        self.publish(now_s);
    }
}

/// A rig channel's set-point in a command as the rig has it: 0 vented, NaN unknown.
fn setpoint_of(applied: Option<&Command>, ch: usize) -> f64 {
    match applied {
        None => f64::NAN,
        Some(_) if ch >= MAX_CHANNELS => 0.0,
        Some(a) if a.vented(ch) => 0.0,
        Some(a) => a.setpoint_pa[ch],
    }
}

/// A request in words, for logs and the recording of service calls.
fn describe_request(r: &Request) -> String {
    match r {
        Request::SetSegmentPressure {
            segment,
            pressure_pa,
        } => format!(
            "set_segment_pressure {} {:.1} kPa",
            sanitize(segment),
            pressure_pa / 1e3
        ),
        Request::Crawl { distance_m, cycles } => {
            format!("crawl distance {:.1} mm, cycles {cycles}", distance_m * 1e3)
        }
        Request::Insert {
            hole_angle_rad,
            tolerance_rad,
        } => format!(
            "insert at {:.1} +- {:.1} deg",
            hole_angle_rad.to_degrees(),
            tolerance_rad.to_degrees()
        ),
        Request::VentSegment { segment } => format!("vent_segment {}", sanitize(segment)),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// A user's text made safe to print (no terminal escapes), at most 64 characters.
pub fn sanitize(s: &str) -> String {
    s.chars()
        .take(64)
        .map(|c| if c.is_control() { '?' } else { c })
        .collect()
}
