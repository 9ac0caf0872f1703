//! [`DriverRig`]: the [`PressureRig`] face of a running [`BoardDriver`](crate::BoardDriver).

use crate::driver::{ConnectionState, Shared};
use crate::stats::DriverStats;
use softworm_hal::{Command, EmergencyVent, LinkCounters, PressureRig, RigError, Sample};
use std::sync::Arc;
use tokio::sync::watch;

/// A [`PressureRig`] backed by a [`BoardDriver`](crate::BoardDriver): synchronous and
/// non-blocking, so a controller cannot tell it from the simulated plant.
///
/// - [`send`](PressureRig::send) checks the command and hands it to the driver task (only the
///   newest command matters; the task sends it when the previous one is acknowledged).
///   A set-point above a channel's configured limit, or NaN, is **rejected** with
///   [`RigError::Rejected`] and nothing is sent; a negative set-point is **clamped** to 0
///   (the boards have no vacuum source), as the simulated plant does. While disconnected the
///   command is kept (it is applied on reconnection) and `Err(RigError::Disconnected)` is
///   returned.
/// - [`poll`](PressureRig::poll) returns the newest sample not yet returned, `Ok(None)` when
///   there is none, and `Err(RigError::Disconnected)` while the link is down; once
///   `Err(RigError::Vented)` after the board vented on its own (its watchdog, or the driver
///   because nothing polled for the liveness timeout).
/// - Polling and sending are the controller's proof of life (see the driver's module doc).
///
/// Steady-state calls allocate nothing and never wait on the driver's I/O: the link's
/// words and counters are read with `try_lock` (the last value when the task holds them).
pub struct DriverRig {
    shared: Arc<Shared>,
    samples: watch::Receiver<Option<Sample>>,
    cached: std::cell::RefCell<(Arc<str>, LinkCounters)>,
}

impl DriverRig {
    /// What the board reported in answer to `GetCapabilities` (protocol 1.1), `None` for a
    /// 1.0 board or before the first handshake.
    pub fn capabilities(&self) -> Option<crate::Capabilities> {
        self.shared.capabilities()
    }

    pub(crate) fn new(shared: Arc<Shared>) -> DriverRig {
        let mut samples = shared.samples.subscribe();
        samples.mark_unchanged();
        let cached = (Arc::from("connecting"), LinkCounters::default());
        DriverRig {
            shared,
            samples,
            cached: std::cell::RefCell::new(cached),
        }
    }

    /// The state in words and the counters, without waiting for the driver task.
    pub fn link_summary(&self) -> (Arc<str>, LinkCounters) {
        let mut c = self.cached.borrow_mut();
        if let Ok(line) = self.shared.status_line.try_lock() {
            c.0 = line.clone();
        }
        if let Ok(n) = self.shared.counters.try_lock() {
            c.1 = *n;
        }
        c.clone()
    }

    /// The driver's statistics so far.
    pub fn stats(&self) -> DriverStats {
        self.shared.stats()
    }

    /// The connection state now.
    pub fn state(&self) -> ConnectionState {
        self.shared.state()
    }

    /// Whether the board is connected and configured.
    pub fn is_connected(&self) -> bool {
        self.shared.state.borrow().is_connected()
    }

    /// The per-channel set-point limits (Pa), in logical channel order.
    pub fn limits_pa(&self) -> Vec<f64> {
        self.shared
            .config
            .channels
            .iter()
            .map(|c| c.max_pressure_pa)
            .collect()
    }

    /// The command the driver is applying (the last one accepted by `send`).
    pub fn command(&self) -> Command {
        *self.shared.command.borrow()
    }

    fn disconnected(&self) -> Option<RigError> {
        match &*self.shared.state.borrow() {
            ConnectionState::Connected => None,
            ConnectionState::Connecting => {
                Some(RigError::Disconnected(self.shared.connecting_text.clone()))
            }
            ConnectionState::Disconnected { reason } | ConnectionState::Stopped { reason } => {
                Some(RigError::Disconnected(reason.clone()))
            }
        }
    }
}

impl PressureRig for DriverRig {
    fn channels(&self) -> usize {
        self.shared.config.channels.len()
    }

    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        self.shared.touch();
        let mut c = *cmd;
        for (i, ch) in self.shared.config.channels.iter().enumerate() {
            if c.vented(i) {
                continue;
            }
            let sp = c.setpoint_pa[i];
            if sp.is_nan() {
                return Err(RigError::Rejected(
                    format!("channel {i}: set-point is NaN").into(),
                ));
            }
            if sp > ch.max_pressure_pa {
                return Err(RigError::Rejected(
                    format!(
                        "channel {i}: set-point {sp} Pa is above the configured limit {} Pa",
                        ch.max_pressure_pa
                    )
                    .into(),
                ));
            }
            c.setpoint_pa[i] = sp.max(0.0);
        }
        self.shared.command.send_replace(c);
        match self.disconnected() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        self.shared.touch();
        if let Ok(mut v) = self.shared.vented.try_lock()
            && let Some(why) = v.take()
        {
            return Err(RigError::Vented(why));
        }
        if let Some(e) = self.disconnected() {
            return Err(e);
        }
        match self.samples.has_changed() {
            Ok(true) => Ok(*self.samples.borrow_and_update()),
            Ok(false) => Ok(None),
            Err(_) => Err(RigError::Disconnected(self.shared.gone_text.clone())),
        }
    }

    fn acknowledged(&self) -> Option<Command> {
        *self.shared.acked.borrow()
    }

    fn link(&self) -> softworm_hal::LinkInfo {
        let (status, counters) = self.link_summary();
        softworm_hal::LinkInfo {
            connected: self.is_connected(),
            status,
            detail: self.shared.connecting_text.clone(),
            counters: Some(counters),
        }
    }

    fn emergency_vent(&self) -> Option<EmergencyVent> {
        let shared = self.shared.clone();
        Some(Arc::new(move || {
            shared.command.send_replace(Command::VENT_ALL);
        }))
    }
}
