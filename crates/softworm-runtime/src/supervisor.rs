//! The supervision: a thread that watches the control thread and logs every event (so the
//! real-time thread never writes to stderr), the health of each surface, the restart of a
//! surface thread that died, and the process-wide emergency vent a panic hook calls.
//!
//! See `docs/supervision.md` for who notices what and what the worm does then.

use crate::Shared;
use crate::api::{Event, Health, Lifecycle, SurfaceHealth, SurfaceState};
use softworm_hal::EmergencyVent;
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the supervisor looks at the loop.
const TICK: Duration = Duration::from_millis(5);
/// A supervisor tick this late means the whole process did not run (SIGSTOP, a suspended
/// machine): not a stall of the loop.
const SUSPENDED: Duration = Duration::from_millis(250);

/// Every connected rig's emergency vent, for a panic hook ([`emergency_vent_all`]).
static EMERGENCY: Mutex<Vec<(u64, EmergencyVent)>> = Mutex::new(Vec::new());

pub(crate) fn register_emergency(id: u64, v: EmergencyVent) {
    if let Ok(mut e) = EMERGENCY.lock() {
        e.retain(|(i, _)| *i != id);
        e.push((id, v));
    }
}

pub(crate) fn unregister_emergency(id: u64) {
    if let Ok(mut e) = EMERGENCY.lock() {
        e.retain(|(i, _)| *i != id);
    }
}

/// Vents every connected rig of every runtime in this process through its emergency path
/// (a board's driver sends `Vent` at once). For a panic hook: never blocks (a lock held by
/// the panicking thread is skipped), safe to call at any time, any number of times.
pub fn emergency_vent_all() -> usize {
    let Ok(e) = EMERGENCY.try_lock() else {
        return 0;
    };
    for (_, v) in e.iter() {
        v();
    }
    e.len()
}

thread_local! {
    /// On the control thread: its runtime, for [`note_control_panic`].
    static CONTROL_OF: std::cell::RefCell<Option<Arc<Shared>>> = const { std::cell::RefCell::new(None) };
    static SUPERVISED: Cell<bool> = const { Cell::new(false) };
    /// A panic of this thread is being handled (set by the hook, cleared once caught).
    static IN_PANIC: Cell<bool> = const { Cell::new(false) };
}

/// Whether the calling thread is a supervised surface (its panic is caught and the surface
/// restarted: a panic hook need not vent for it).
pub fn in_supervised_surface() -> bool {
    SUPERVISED.with(Cell::get)
}

/// For a panic hook: whether this panic must vent. Every panic does, but the first of a
/// supervised surface thread (caught there: the surface is restarted and the worm stays
/// under control); a panic while that one unwinds (which aborts the process) vents too.
pub fn panic_hook_should_vent() -> bool {
    let nested = IN_PANIC.with(|p| p.replace(true));
    !in_supervised_surface() || nested
}

/// Called first on the control thread: its panics are reported by [`note_control_panic`].
pub(crate) fn mark_control_thread(shared: &Arc<Shared>) {
    CONTROL_OF.with(|c| *c.borrow_mut() = Some(shared.clone()));
}

/// For a panic hook, before it prints: if this is a runtime's control thread, tell its
/// supervisor now (the daemon then stops with the panic's message at once, rather than
/// after the stall timeout while a backtrace is symbolised). Takes no lock that the
/// panicking thread could hold; returns whether it was the control thread.
pub fn note_control_panic(message: &str) -> bool {
    CONTROL_OF
        .try_with(|c| {
            let Ok(c) = c.try_borrow() else { return false };
            let Some(sh) = c.as_ref() else { return false };
            if let Ok(mut m) = sh.control_panic.try_lock()
                && m.is_none()
            {
                *m = Some(message.to_string());
            }
            sh.control_panicked.store(true, Ordering::SeqCst);
            true
        })
        .unwrap_or(false)
}

/// The text of a panic's payload.
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// How a surface that dies comes back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestartPolicy {
    /// At most this many restarts within `window` ...
    pub max_restarts: u32,
    /// ... (s); beyond, the surface has failed: the run vents and ends (exit non-zero).
    pub window: Duration,
    /// Wait before the first restart, doubled each time up to 5 s.
    pub backoff: Duration,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            max_restarts: 5,
            window: Duration::from_secs(600),
            backoff: Duration::from_millis(200),
        }
    }
}

/// How a surface says what it is doing; its state is in every snapshot's
/// [`Health::surfaces`] and each change is an [`Event::Supervision`].
#[derive(Clone)]
pub struct SurfaceReporter {
    shared: Arc<Shared>,
    name: &'static str,
}

impl SurfaceReporter {
    pub(crate) fn new(shared: Arc<Shared>, name: &'static str) -> SurfaceReporter {
        let r = SurfaceReporter { shared, name };
        r.update(|s| s.state = SurfaceState::Starting);
        r
    }

    /// The surface's name.
    pub fn name(&self) -> &'static str {
        self.name
    }

    fn update(&self, f: impl FnOnce(&mut SurfaceHealth)) {
        let mut h = self.shared.health.lock().unwrap_or_else(|p| p.into_inner());
        let i = match h.surfaces.iter().position(|s| s.name == self.name) {
            Some(i) => i,
            None => {
                h.surfaces.push(SurfaceHealth {
                    name: self.name,
                    state: SurfaceState::Starting,
                    restarts: 0,
                    last_error: String::new(),
                });
                h.surfaces.len() - 1
            }
        };
        f(&mut h.surfaces[i]);
    }

    fn say(&self, level: u8, message: String) {
        self.shared.emit(Event::Supervision {
            subject: self.name,
            level,
            message,
        });
    }

    /// Serving (after a start or a restart).
    pub fn up(&self, what: impl Into<String>) {
        let mut was = SurfaceState::Starting;
        self.update(|s| {
            was = s.state;
            s.state = SurfaceState::Up;
        });
        if was == SurfaceState::Restarting {
            self.say(1, format!("restarted: {}", what.into()));
        }
    }

    /// It died (`why`) and is being restarted.
    pub fn restarting(&self, why: &str) {
        self.update(|s| {
            s.state = SurfaceState::Restarting;
            s.restarts += 1;
            s.last_error = why.to_string();
        });
        self.say(2, format!("died: {why}; restarting it"));
    }

    /// It died (`why`) and will not come back.
    pub fn failed(&self, why: &str) {
        self.update(|s| {
            s.state = SurfaceState::Failed;
            s.last_error = why.to_string();
        });
        self.say(2, format!("failed for good: {why}"));
    }

    /// Stopped on request.
    pub fn stopped(&self) {
        self.update(|s| s.state = SurfaceState::Stopped);
    }

    /// Something worth saying that is not a change of state (level 0 info, 1 warning, 2
    /// error).
    pub fn note(&self, level: u8, message: impl Into<String>) {
        self.say(level, message.into());
    }

    /// Times restarted so far.
    pub fn restarts(&self) -> u32 {
        let h = self.shared.health.lock().unwrap_or_else(|p| p.into_inner());
        h.surfaces
            .iter()
            .find(|s| s.name == self.name)
            .map_or(0, |s| s.restarts)
    }
}

/// Runs a surface on a thread of its own, supervised: `body` runs until it returns; `Ok` ends
/// the surface (it was asked to stop: `stop` is set), `Err(why)` or a panic is a death. A
/// death is reported ([`SurfaceReporter::restarting`]) and the body run again after a
/// backoff, at most `policy.max_restarts` times within `policy.window`; beyond, the surface
/// has failed: reported, and the runtime is told the run cannot go on ([`crate::Handle::fail`]:
/// everything vented, the shell exits non-zero). `body` gets the reporter and the attempt
/// (0 first) and says [`SurfaceReporter::up`] when it serves.
pub fn spawn_supervised(
    handle: &crate::Handle,
    reporter: SurfaceReporter,
    policy: RestartPolicy,
    stop: Arc<AtomicBool>,
    mut body: impl FnMut(&SurfaceReporter, u32) -> Result<(), String> + Send + 'static,
) -> std::io::Result<JoinHandle<()>> {
    let handle = handle.clone();
    std::thread::Builder::new()
        .name(format!("softworm-{}", reporter.name()))
        .spawn(move || {
            SUPERVISED.with(|s| s.set(true));
            let mut deaths: Vec<Instant> = Vec::new();
            let mut backoff = policy.backoff;
            let mut attempt = 0;
            loop {
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    body(&reporter, attempt)
                }));
                IN_PANIC.with(|p| p.set(false));
                attempt += 1;
                let why = match r {
                    Ok(Ok(())) => {
                        reporter.stopped();
                        return;
                    }
                    Ok(Err(why)) => why,
                    Err(p) => format!("panicked: {}", panic_message(p.as_ref())),
                };
                if stop.load(Ordering::SeqCst) {
                    reporter.stopped();
                    return;
                }
                let now = Instant::now();
                deaths.retain(|t| now.duration_since(*t) < policy.window);
                deaths.push(now);
                if deaths.len() as u32 > policy.max_restarts {
                    let why = format!(
                        "{why} ({} deaths within {} s)",
                        deaths.len(),
                        policy.window.as_secs()
                    );
                    reporter.failed(&why);
                    handle.fail(format!("the {} surface failed: {why}", reporter.name()));
                    return;
                }
                reporter.restarting(&why);
                let t0 = Instant::now();
                while t0.elapsed() < backoff {
                    if stop.load(Ordering::SeqCst) {
                        reporter.stopped();
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
            }
        })
}

/// The supervisor thread: logs every event, watches the control thread's iterations.
pub(crate) fn run(shared: Arc<Shared>, events: Receiver<Event>) {
    let cfg = shared.supervision;
    let stall = Duration::from_secs_f64(cfg.stall_timeout_s);
    let exit_after = Duration::from_secs_f64(cfg.stall_exit_s);
    let mut last_it = shared.iterations.load(Ordering::Relaxed);
    let mut last_progress = Instant::now();
    let mut last_tick = Instant::now();
    let mut stalled_since: Option<Instant> = None;
    loop {
        match events.recv_timeout(TICK) {
            Ok(e) => {
                log(&e);
                while let Ok(e) = events.try_recv() {
                    log(&e);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {}
        }
        let now = Instant::now();
        let gap = now.duration_since(last_tick);
        last_tick = now;
        if gap > SUSPENDED {
            // Nothing of the process ran (this thread included): not the loop's fault. The
            // loop measures the gap as its own period, and a board's driver vents.
            shared.emit(Event::Supervision {
                subject: "process",
                level: 1,
                message: format!(
                    "the daemon did not run for {:.2} s (stopped or suspended); a board's driver \
                     and watchdog vent it after {:.0} ms",
                    gap.as_secs_f64(),
                    cfg.stall_timeout_s * 1e3
                ),
            });
            last_progress = now;
        }
        if shared.control_panicked.load(Ordering::SeqCst) && !shared.fatal.load(Ordering::SeqCst) {
            let msg = shared
                .control_panic
                .lock()
                .ok()
                .and_then(|m| m.clone())
                .unwrap_or_else(|| "a panic without a message".into());
            shared.set_fatal(format!("the control thread panicked: {msg}"));
        }
        let done = shared.control_done.load(Ordering::SeqCst);
        let it = shared.iterations.load(Ordering::Relaxed);
        if it != last_it {
            last_it = it;
            last_progress = now;
            if let Some(t0) = stalled_since.take() {
                shared.emit(Event::Supervision {
                    subject: "control loop",
                    level: 1,
                    message: format!(
                        "the control loop runs again after a stall of {:.3} s",
                        now.duration_since(t0).as_secs_f64() + cfg.stall_timeout_s
                    ),
                });
            }
        } else if !done && !shared.stop.load(Ordering::SeqCst) && started(&shared) {
            let silent = now.duration_since(last_progress);
            if silent > stall && stalled_since.is_none() {
                stalled_since = Some(now);
                shared.emit(Event::Supervision {
                    subject: "control loop",
                    level: 2,
                    message: format!(
                        "the control loop stalled: no iteration for {} ms (a board's driver vents \
                         it after {:.0} ms; the daemon ends after {:.1} s)",
                        silent.as_millis(),
                        cfg.stall_timeout_s * 1e3,
                        cfg.stall_exit_s
                    ),
                });
            }
            if silent > exit_after && !shared.fatal.load(Ordering::SeqCst) {
                shared.set_fatal(format!(
                    "the control loop has not run for {:.1} s",
                    silent.as_secs_f64()
                ));
            }
        }
        // Done; or asked to stop with the control thread stuck (fatal): the shell leaves.
        let stuck = shared.stop.load(Ordering::SeqCst) && shared.fatal.load(Ordering::SeqCst);
        if done || stuck {
            while let Ok(e) = events.try_recv() {
                log(&e);
            }
            return;
        }
    }
}

/// The loop has begun iterating (before, a slow start is not a stall).
fn started(shared: &Shared) -> bool {
    shared.iterations.load(Ordering::Relaxed) > 0
}

/// One event as a log line (here, not on the real-time thread).
fn log(e: &Event) {
    match e {
        Event::Lifecycle {
            from,
            to,
            transition,
        } => {
            if *to == Lifecycle::ErrorProcessing {
                tracing::warn!(
                    "lifecycle: {} -> {} ({transition})",
                    from.label(),
                    to.label()
                );
            } else {
                tracing::info!(
                    "lifecycle: {} -> {} ({transition})",
                    from.label(),
                    to.label()
                );
            }
        }
        Event::Fault { kind, message } => tracing::error!("fault ({kind}): {message}"),
        Event::Info { warning, message } => {
            if *warning {
                tracing::warn!("{message}");
            } else {
                tracing::info!("{message}");
            }
        }
        Event::Supervision {
            subject,
            level,
            message,
        } => match level {
            0 => tracing::info!("{subject}: {message}"),
            1 => tracing::warn!("{subject}: {message}"),
            _ => tracing::error!("{subject}: {message}"),
        },
        Event::GoalResult(r) => tracing::info!(
            "goal {} ended ({}): {}",
            r.id,
            if r.success { "success" } else { "no success" },
            r.message
        ),
        Event::Handled { request, reply, .. } => {
            if reply.ok {
                tracing::debug!("{request}: {}", reply.message);
            } else {
                tracing::info!("{request} refused: {}", reply.message);
            }
        }
        Event::GoalProgress(_) => {}
    }
}

/// The health of everything but the loop (for tests and shells that want it alone).
#[allow(dead_code)]
pub(crate) fn health(shared: &Shared) -> Health {
    shared
        .health
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .clone()
}
