//! Signals, from the first instruction on: SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1 and
//! SIGUSR2 are blocked in the main thread before any other thread exists (so every thread
//! inherits the mask and no handler ever interrupts a system call, RustDDS's `poll`
//! included), and one thread takes them with `sigwait`. Each asks for the same thing: vent,
//! flush the recording, exit 0. A second signal while stopping is only noted.

use nix::sys::signal::{SigSet, SigmaskHow, Signal, pthread_sigmask};
use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};

/// The signals that stop the daemon.
pub const STOPPING: [Signal; 6] = [
    Signal::SIGINT,
    Signal::SIGTERM,
    Signal::SIGHUP,
    Signal::SIGQUIT,
    Signal::SIGUSR1,
    Signal::SIGUSR2,
];

/// The first stopping signal received, if any.
#[derive(Clone)]
pub struct Signals {
    first: Arc<AtomicI32>,
}

impl Signals {
    /// Blocks the stopping signals in the calling thread (call it first, before any thread
    /// is spawned) and starts the thread that waits for them.
    pub fn install() -> Result<Signals, String> {
        let mut set = SigSet::empty();
        for s in STOPPING {
            set.add(s);
        }
        pthread_sigmask(SigmaskHow::SIG_BLOCK, Some(&set), None)
            .map_err(|e| format!("cannot block the stopping signals: {e}"))?;
        let first = Arc::new(AtomicI32::new(0));
        let f = first.clone();
        std::thread::Builder::new()
            .name("wormd-signals".into())
            .spawn(move || {
                loop {
                    match set.wait() {
                        Ok(sig) => {
                            let before = f.compare_exchange(
                                0,
                                sig as i32,
                                Ordering::SeqCst,
                                Ordering::SeqCst,
                            );
                            match before {
                                Ok(_) => tracing::info!(
                                    "{}: venting, flushing the recording, stopping",
                                    sig.as_str()
                                ),
                                Err(_) => tracing::info!("{}: already stopping", sig.as_str()),
                            }
                        }
                        Err(_) => std::thread::sleep(std::time::Duration::from_millis(10)),
                    }
                }
            })
            .map_err(|e| format!("cannot start the signal thread: {e}"))?;
        Ok(Signals { first })
    }

    /// Blocks the stopping signals in the calling thread only (a process that leaves them to
    /// its parent: the relay).
    pub fn block_only() -> Result<(), String> {
        let mut set = SigSet::empty();
        for s in STOPPING {
            set.add(s);
        }
        pthread_sigmask(SigmaskHow::SIG_BLOCK, Some(&set), None)
            .map_err(|e| format!("cannot block the stopping signals: {e}"))
    }

    /// The first stopping signal's name, once one arrived.
    pub fn received(&self) -> Option<&'static str> {
        match self.first.load(Ordering::SeqCst) {
            0 => None,
            n => Some(Signal::try_from(n).map_or("a signal", |s| s.as_str())),
        }
    }
}
