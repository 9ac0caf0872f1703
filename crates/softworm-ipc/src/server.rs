//! The daemon's side: one thread that publishes the state at the control rate, forwards events,
//! answers commands through the runtime's [`Handle`], and runs the heartbeat guard.

use crate::guard::{Guard, StepAction, Stepper};
use crate::payload::{Command, CommandKind, EventWire, Reply, WormState};
use crate::{IpcError, ServiceNames, iox};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::prelude::*;
use softworm_runtime::{Handle, Request, Snapshot, Transition};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How the surface runs.
#[derive(Clone, Debug)]
pub struct IpcOptions {
    /// Service-name prefix: `<prefix>/state`, `<prefix>/command`, `<prefix>/events`.
    pub prefix: String,
    /// How often the state is looked at (Hz): the control rate; a state is published when
    /// the loop has moved on.
    pub publish_hz: f64,
    /// A guarded session silent this long has what it held vented (s).
    pub heartbeat_timeout_s: f64,
    /// The segments' pressure limits (Pa), in order: shown in the state.
    pub segment_limits_pa: Vec<f64>,
    /// `Insert` with NaN arguments uses these: the believed hole angle and its tolerance (rad).
    pub insert_default_rad: (f64, f64),
}

impl IpcOptions {
    /// Defaults for a robot with these limits: prefix `softworm`, 1 kHz, 0.5 s heartbeat.
    pub fn new(segment_limits_pa: Vec<f64>, insert_default_rad: (f64, f64)) -> IpcOptions {
        IpcOptions {
            prefix: "softworm".into(),
            publish_hz: 1000.0,
            heartbeat_timeout_s: 0.5,
            segment_limits_pa,
            insert_default_rad,
        }
    }
}

/// The running surface. Dropping it stops its thread (its services go with it).
pub struct IpcServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl IpcServer {
    /// Prepares the runtime folder (0750), removes what killed peers left behind, creates the
    /// services and starts the thread. Errors say what to fix.
    pub fn start(h: Handle, o: IpcOptions) -> Result<IpcServer, IpcError> {
        if !(o.publish_hz.is_finite() && (1.0..=10_000.0).contains(&o.publish_hz)) {
            return Err(IpcError::Config(format!(
                "publish rate must be 1 to 10000 Hz, got {}",
                o.publish_hz
            )));
        }
        if !(o.heartbeat_timeout_s.is_finite() && (0.05..=10.0).contains(&o.heartbeat_timeout_s)) {
            return Err(IpcError::Config(format!(
                "heartbeat timeout must be 0.05 to 10 s, got {}",
                o.heartbeat_timeout_s
            )));
        }
        let names = ServiceNames::new(&o.prefix)?;
        crate::prepare()?;
        let removed = crate::remove_stale();
        if removed > 0 {
            tracing::info!("iceoryx2: removed the resources of {removed} dead peer(s)");
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let st = stop.clone();
        let thread = std::thread::Builder::new()
            .name("softworm-ipc".into())
            .spawn(move || {
                // iceoryx2's ports stay on the thread that made them.
                match Ports::create(&names) {
                    Ok(ports) => {
                        let _ = ready_tx.send(Ok(()));
                        serve(ports, h, o, st);
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                    }
                }
            })
            .map_err(|e| IpcError::Config(format!("cannot start the ipc thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(IpcServer {
                stop,
                thread: Some(thread),
            }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(IpcError::Config("the ipc thread ended at start".into())),
        }
    }

    /// Stops the thread and removes the services.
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

type Active = ActiveRequest<iox, Command, (), Reply, ()>;

struct Ports {
    _node: Node<iox>,
    state: iceoryx2::port::publisher::Publisher<iox, WormState, ()>,
    events: iceoryx2::port::publisher::Publisher<iox, EventWire, ()>,
    server: iceoryx2::port::server::Server<iox, Command, (), Reply, ()>,
}

impl Ports {
    fn create(n: &ServiceNames) -> Result<Ports, IpcError> {
        let node = crate::node("wormd")?;
        let state = node
            .service_builder(&n.state)
            .publish_subscribe::<WormState>()
            .max_publishers(1)
            .max_subscribers(16)
            .subscriber_max_buffer_size(4)
            .history_size(1)
            .create()
            .map_err(|e| IpcError::taken(&n.state, e))?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("state publisher: {e:?}")))?;
        let events = node
            .service_builder(&n.events)
            .publish_subscribe::<EventWire>()
            .max_publishers(1)
            .max_subscribers(16)
            .subscriber_max_buffer_size(64)
            .history_size(16)
            .create()
            .map_err(|e| IpcError::taken(&n.events, e))?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("event publisher: {e:?}")))?;
        let server = node
            .service_builder(&n.command)
            .request_response::<Command, Reply>()
            .max_servers(1)
            .max_clients(16)
            .create()
            .map_err(|e| IpcError::taken(&n.command, e))?
            .server_builder()
            .create()
            .map_err(|e| IpcError::Port(format!("command server: {e:?}")))?;
        Ok(Ports {
            _node: node,
            state,
            events,
            server,
        })
    }
}

/// A command waiting for the runtime's answer.
struct Pending {
    active: Active,
    answer: futures_channel::oneshot::Receiver<softworm_runtime::Reply>,
    session: u64,
    arms: bool,
    step: bool,
}

struct Surface {
    h: Handle,
    o: IpcOptions,
    guard: Guard,
    stepper: Stepper,
    pending: Vec<Pending>,
    t0: Instant,
}

fn serve(ports: Ports, h: Handle, o: IpcOptions, stop: Arc<AtomicBool>) {
    let events: Receiver<softworm_runtime::Event> = h.subscribe(256);
    let period = Duration::from_secs_f64(1.0 / o.publish_hz);
    let mut s = Surface {
        guard: Guard::new(o.heartbeat_timeout_s),
        stepper: Stepper::default(),
        pending: Vec::new(),
        t0: Instant::now(),
        h,
        o,
    };
    let mut sequence = 0u64;
    let mut last_time = f64::NAN;
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let snap = s.h.snapshot();
        if snap.time_s != last_time {
            last_time = snap.time_s;
            sequence += 1;
            let w = WormState::from_snapshot(
                &snap,
                &s.o.segment_limits_pa,
                sequence,
                s.guard.session().is_some(),
            );
            if let Err(e) = ports.state.send_copy(w) {
                tracing::debug!("ipc: state not sent: {e:?}");
            }
        }
        if s.stepper.poll(snap.mode, snap.stage) {
            // The phase is over: hold here until the operator steps again.
            let _ = s.h.request(Request::Pause);
        }
        for e in events.try_iter() {
            let (warning, words) = EventWire::describe(&e);
            let _ = ports
                .events
                .send_copy(EventWire::new(unix_ns(), warning, &words));
        }
        loop {
            match ports.server.receive() {
                Ok(Some(active)) => s.take(active, &snap),
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("ipc: receiving commands: {e:?}");
                    break;
                }
            }
        }
        s.answer_ready();
        let now = s.now_s();
        if let Some(session) = s.guard.poll(now) {
            let words = format!(
                "heartbeat lost: teleop session {session:#x} silent for more than {:.0} ms: venting everything",
                s.o.heartbeat_timeout_s * 1e3
            );
            tracing::warn!("{words}");
            let _ = ports
                .events
                .send_copy(EventWire::new(unix_ns(), true, &words));
            s.stepper.cancel();
            let _ = s.h.request(Request::Vent);
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl Surface {
    fn now_s(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn take(&mut self, active: Active, snap: &Snapshot) {
        let cmd = *active.payload();
        let now = self.now_s();
        self.guard.heard(cmd.session, false, now);
        match translate(&cmd, snap, &self.o, &mut self.stepper) {
            Translated::Now(ok, words) => {
                let _ = active.send_copy(Reply::new(ok, &words, None));
            }
            Translated::Ask {
                request,
                arms,
                disarms,
                step,
            } => {
                if disarms {
                    self.guard.disarm();
                    self.stepper.cancel();
                }
                match self.h.request(request) {
                    Ok(answer) => self.pending.push(Pending {
                        active,
                        answer,
                        session: cmd.session,
                        arms,
                        step,
                    }),
                    Err(e) => {
                        if step {
                            self.stepper.cancel();
                        }
                        let _ = active.send_copy(Reply::new(false, &e.to_string(), None));
                    }
                }
            }
        }
    }

    fn answer_ready(&mut self) {
        let now = self.now_s();
        let mut i = 0;
        while i < self.pending.len() {
            let done = match self.pending[i].answer.try_recv() {
                Ok(Some(r)) => Some(r),
                Ok(None) => None,
                Err(_) => Some(softworm_runtime::Reply {
                    ok: false,
                    message: "the control loop is not running".into(),
                    goal_id: None,
                }),
            };
            let Some(r) = done else {
                i += 1;
                continue;
            };
            let p = self.pending.swap_remove(i);
            if r.ok && p.arms {
                self.guard.heard(p.session, true, now);
            }
            if p.step {
                if r.ok {
                    self.stepper.applied();
                } else {
                    self.stepper.cancel();
                }
            }
            let _ = p.active.send_copy(Reply::new(r.ok, &r.message, r.goal_id));
        }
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
        /// Accepted, it puts the session's guard on.
        arms: bool,
        /// It vents everything: the guard has nothing left to watch.
        disarms: bool,
        /// It is a step of the stepper.
        step: bool,
    },
}

/// Maps a wire command to a runtime request (pure).
pub fn translate(
    cmd: &Command,
    snap: &Snapshot,
    o: &IpcOptions,
    stepper: &mut Stepper,
) -> Translated {
    let ask = |request, arms| Translated::Ask {
        request,
        arms,
        disarms: false,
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
        CommandKind::Vent | CommandKind::Stop => Translated::Ask {
            request: if kind == CommandKind::Vent {
                Request::Vent
            } else {
                Request::Stop
            },
            arms: false,
            disarms: true,
            step: false,
        },
        CommandKind::SetPressure => match segment() {
            Ok(segment) => ask(
                Request::SetSegmentPressure {
                    segment,
                    pressure_pa: cmd.value,
                },
                true,
            ),
            Err(why) => Translated::Now(false, why),
        },
        CommandKind::VentSegment => match segment() {
            Ok(segment) => ask(Request::VentSegment { segment }, false),
            Err(why) => Translated::Now(false, why),
        },
        CommandKind::Crawl => ask(
            Request::Crawl {
                distance_m: cmd.value,
                cycles: cmd.count,
            },
            true,
        ),
        CommandKind::Insert => {
            let (a, t) = o.insert_default_rad;
            ask(
                Request::Insert {
                    hole_angle_rad: if cmd.value.is_nan() { a } else { cmd.value },
                    tolerance_rad: if cmd.value2.is_nan() { t } else { cmd.value2 },
                },
                true,
            )
        }
        CommandKind::Cancel => ask(Request::CancelGoal, false),
        CommandKind::Pause => {
            stepper.cancel();
            ask(Request::Pause, false)
        }
        CommandKind::Resume => {
            stepper.cancel();
            ask(Request::Resume, true)
        }
        CommandKind::ClearFaults => ask(Request::ClearFaults, false),
        CommandKind::Lifecycle => match u8::try_from(cmd.count)
            .ok()
            .and_then(Transition::from_ros_id)
        {
            Some(t) => ask(Request::Lifecycle(t), false),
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
                arms: true,
                disarms: false,
                step: true,
            }
        }
    }
}
