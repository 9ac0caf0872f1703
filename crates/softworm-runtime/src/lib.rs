//! softworm's real-time loop.
//!
//! **Owns**: the control thread that runs the gait controller ([`softworm_control`]) on a
//! rig ([`softworm_hal::PressureRig`]: the simulated plant in real time, [`SimBackend`], with
//! a simulated geometry tracker (its truth plus tracking noise), or
//! a valve board behind its driver) at a fixed rate; the node's lifecycle (unconfigured,
//! inactive, active, error); a command inbox ([`Handle::request`], every request answered
//! with a [`Reply`]); a state outbox ([`Handle::snapshot`], [`Handle::subscribe`] for
//! events); a recorder thread fed through a bounded queue ([`FrameSink`]); timing statistics
//! (period p50/p99/max, overruns) and real-time scheduling where permitted.
//!
//! **Must not touch**: ROS, iceoryx2, tokio, terminals, files. Surfaces (the ROS node, the
//! CLI) translate to and from [`api`]; the shell decides where recordings go. Nothing the
//! control thread does waits on a surface: queues are bounded and drops are counted.

pub mod api;
mod control_loop;
mod realtime;
mod record_sink;
mod sim;
mod timing;

pub use api::*;
pub use control_loop::{Frame, FrameSink};
pub use realtime::{RealtimePolicy, promote_current_thread};
pub use record_sink::{McapSink, ReportSlot, fresh_geometry};
pub use sim::SimBackend;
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
        self.gait
            .validate()
            .map_err(|e| RuntimeError::Config(e.to_string()))
    }
}

/// A request on its way to the loop, with where its answer goes.
pub(crate) struct Envelope {
    pub(crate) request: Request,
    /// A controller planned outside the loop (tunables), ready to adopt.
    pub(crate) prepared: Option<Box<Controller>>,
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

/// What the loop shares with its handles.
pub(crate) struct Shared {
    pub(crate) snapshot: Mutex<Snapshot>,
    pub(crate) events: EventBus,
    pub(crate) stop: AtomicBool,
    /// The robot and gait in force (for planning tunables outside the loop).
    pub(crate) config: Mutex<(Vec<SegmentSpec>, GaitConfig)>,
}

/// A running control loop. Dropping it shuts the loop down (venting first).
pub struct Runtime {
    handle: Handle,
    thread: Option<JoinHandle<()>>,
}

/// A cheap, clonable way to talk to the loop from any thread.
#[derive(Clone)]
pub struct Handle {
    inbox: SyncSender<Envelope>,
    shared: Arc<Shared>,
}

impl Runtime {
    /// Starts the control thread. The rig is connected on `Configure` (or at once with
    /// `autostart`).
    pub fn spawn(
        config: RuntimeConfig,
        backend: Box<dyn RigBackend>,
    ) -> Result<Runtime, RuntimeError> {
        config.validate()?;
        let (tx, rx) = sync_channel::<Envelope>(256);
        let names: Vec<String> = config.segments.iter().map(|s| s.name.clone()).collect();
        let shared = Arc::new(Shared {
            snapshot: Mutex::new(Snapshot::initial(&names, &config)),
            events: EventBus::default(),
            stop: AtomicBool::new(false),
            config: Mutex::new((config.segments.clone(), config.gait.clone())),
        });
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("softworm-control".into())
            .spawn(move || control_loop::run(config, backend, rx, sh))
            .map_err(|e| RuntimeError::Config(format!("cannot start the control thread: {e}")))?;
        Ok(Runtime {
            handle: Handle { inbox: tx, shared },
            thread: Some(thread),
        })
    }

    /// A handle for surfaces.
    pub fn handle(&self) -> Handle {
        self.handle.clone()
    }

    /// Vents, closes the link, flushes the recorder and waits for the control thread.
    pub fn shutdown(mut self) {
        self.stop_and_join();
    }

    /// Whether the control thread has ended (after a shutdown request or `Finalized`).
    pub fn finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    fn stop_and_join(&mut self) {
        self.handle.shared.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

impl Handle {
    /// Sends a request; the answer arrives on the returned receiver (await it, or use
    /// [`Handle::request_blocking`]). Never blocks.
    pub fn request(
        &self,
        request: Request,
    ) -> Result<futures_channel::oneshot::Receiver<Reply>, RuntimeError> {
        let prepared = match &request {
            Request::SetTunables(t) => match self.prepare(t) {
                Ok(c) => Some(Box::new(c)),
                Err(message) => {
                    let (tx, rx) = futures_channel::oneshot::channel();
                    let _ = tx.send(Reply {
                        ok: false,
                        message,
                        goal_id: None,
                    });
                    return Ok(rx);
                }
            },
            _ => None,
        };
        let (tx, rx) = futures_channel::oneshot::channel();
        self.inbox
            .try_send(Envelope {
                request,
                prepared,
                reply: tx,
            })
            .map_err(|e| match e {
                TrySendError::Full(_) => RuntimeError::Busy,
                TrySendError::Disconnected(_) => RuntimeError::Gone,
            })?;
        Ok(rx)
    }

    /// Sends a request and waits for its answer (at most `timeout`).
    pub fn request_blocking(
        &self,
        request: Request,
        timeout: Duration,
    ) -> Result<Reply, RuntimeError> {
        let mut rx = self.request(request)?;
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

    /// The newest state.
    pub fn snapshot(&self) -> Snapshot {
        match self.shared.snapshot.lock() {
            Ok(s) => s.clone(),
            Err(p) => p.into_inner().clone(),
        }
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

    /// The gait's tunables in force.
    pub fn tunables(&self) -> Tunables {
        let c = self.shared.config.lock().unwrap_or_else(|p| p.into_inner());
        Tunables::of(&c.0, &c.1)
    }

    /// Plans with changed tunables, outside the control thread; the loop only adopts the
    /// result.
    fn prepare(&self, t: &Tunables) -> Result<Controller, String> {
        t.validate()?;
        let (mut segments, mut gait) = {
            let c = self.shared.config.lock().unwrap_or_else(|p| p.into_inner());
            (c.0.clone(), c.1.clone())
        };
        t.apply(&mut segments, &mut gait);
        gait.validate().map_err(|e| e.to_string())?;
        let ctl = Controller::new(&segments, gait);
        if let Some(f) = &ctl.status().fault {
            return Err(format!("the model cannot honour these values: {f}"));
        }
        Ok(ctl)
    }
}

impl Tunables {
    /// The tunables of a robot and gait (rate limit: the slowest segment's).
    pub fn of(segments: &[SegmentSpec], gait: &GaitConfig) -> Tunables {
        Tunables {
            stroke_m: gait.stroke_m,
            rate_limit_pa_per_s: segments
                .iter()
                .map(|s| s.max_rate_pa_per_s)
                .fold(f64::INFINITY, f64::min),
            settle_dwell_s: gait.settle_dwell_s,
            settle_band_pa: gait.settle_band_pa,
            friction_safety_factor: gait.friction_safety_factor,
        }
    }

    /// Ranges a user may set (the model may still refuse a value inside them).
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, lo: f64, hi: f64, unit: &str, scale: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(format!(
                    "{name} must be {} to {} {unit}, got {}",
                    lo * scale,
                    hi * scale,
                    v * scale
                ))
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

    /// Writes these values into a robot and gait.
    pub fn apply(&self, segments: &mut [SegmentSpec], gait: &mut GaitConfig) {
        gait.stroke_m = self.stroke_m;
        gait.settle_dwell_s = self.settle_dwell_s;
        gait.settle_band_pa = self.settle_band_pa;
        gait.friction_safety_factor = self.friction_safety_factor;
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
            mode: "idle",
            stage: "rear anchor on",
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
        }
    }
}
