//! The other side: what `wormctl` (plain subcommands, teleop) uses to read the state and
//! command a running `wormd`.

use crate::payload::{Command, EventWire, Reply, WormState};
use crate::{IpcError, ServiceNames, iox};
use iceoryx2::port::client::Client as IoxClient;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// A connection to a running daemon's services: the command service, and the state and
/// events only when asked for (each subscription takes one of the daemon's slots).
pub struct Client {
    _node: Node<iox>,
    state: Option<Subscriber<iox, WormState, ()>>,
    events: Option<Subscriber<iox, EventWire, ()>>,
    client: IoxClient<iox, Command, (), Reply, ()>,
    command_service:
        iceoryx2::service::port_factory::request_response::PortFactory<iox, Command, (), Reply, ()>,
    last: Option<WormState>,
}

impl Client {
    /// Opens the command service and the state (not the events) under `prefix`;
    /// [`IpcError::Absent`] when no daemon serves them.
    pub fn connect(prefix: &str) -> Result<Client, IpcError> {
        Client::open(prefix, true, false)
    }

    /// Opens the command service only: for commands that need no state (no subscriber slot).
    pub fn commander(prefix: &str) -> Result<Client, IpcError> {
        Client::open(prefix, false, false)
    }

    /// Opens the command service, the state and the events (teleop).
    pub fn with_events(prefix: &str) -> Result<Client, IpcError> {
        Client::open(prefix, true, true)
    }

    fn open(prefix: &str, want_state: bool, want_events: bool) -> Result<Client, IpcError> {
        let names = ServiceNames::new(prefix)?;
        crate::prepare()?;
        let node = crate::node("wormctl")?;
        let absent_or_full = |what: &str, e: &dyn std::fmt::Debug| {
            let e = format!("{e:?}");
            if e.contains("ExceedsMax") {
                IpcError::Port(format!(
                    "{what}: every slot of the daemon's service is taken ({e}): close other \
                     wormctl status or teleop sessions; wormctl vent and stop need no slot"
                ))
            } else {
                IpcError::Absent(format!(
                    "no wormd serves {what} (is it running, with [ipc] enabled = true and service_prefix = {prefix:?}, as this user?)"
                ))
            }
        };
        let absent = |what: &str| absent_or_full(what, &"DoesNotExist");
        let full = |what: &str, e: &dyn std::fmt::Debug| {
            IpcError::Port(format!(
                "{what}: {e:?} (every slot of the daemon's service is taken: close other \
                 wormctl status or teleop sessions; wormctl vent and stop need no slot)"
            ))
        };
        let state = if want_state {
            Some(
                node.service_builder(&names.state)
                    .publish_subscribe::<WormState>()
                    .open()
                    .map_err(|e| absent_or_full(&format!("{prefix}/state"), &e))?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| full("state subscriber", &e))?,
            )
        } else {
            None
        };
        let events = if want_events {
            Some(
                node.service_builder(&names.events)
                    .publish_subscribe::<EventWire>()
                    .open()
                    .map_err(|e| absent_or_full(&format!("{prefix}/events"), &e))?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| full("event subscriber", &e))?,
            )
        } else {
            None
        };
        let command_service = node
            .service_builder(&names.command)
            .request_response::<Command, Reply>()
            .open()
            .map_err(|e| absent_or_full(&format!("{prefix}/command"), &e))?;
        // A service whose server is gone is what a killed daemon leaves until the next start.
        if command_service.dynamic_config().number_of_servers() == 0 {
            return Err(absent(&format!("{prefix}/command")));
        }
        let client = command_service
            .client_builder()
            .create()
            .map_err(|e| full("command client", &e))?;
        Ok(Client {
            _node: node,
            state,
            events,
            client,
            command_service,
            last: None,
        })
    }

    /// The newest state received so far (drains the queue), if any.
    pub fn latest(&mut self) -> Option<WormState> {
        if let Some(state) = &self.state {
            while let Ok(Some(s)) = state.receive() {
                self.last = Some(*s);
            }
        }
        self.last
    }

    /// Waits up to `timeout` for a state newer than the last one seen.
    pub fn next_state(&mut self, timeout: Duration) -> Result<WormState, IpcError> {
        let before = self.last.map_or(0, |s| s.sequence);
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.latest()
                && s.sequence != before
            {
                return Ok(s);
            }
            if t0.elapsed() > timeout {
                return Err(IpcError::Absent(format!(
                    "no state from wormd within {} ms: the daemon is stopped or stuck",
                    timeout.as_millis()
                )));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Events received since the last call.
    pub fn events(&mut self) -> Vec<EventWire> {
        let mut out = Vec::new();
        if let Some(events) = &self.events {
            while let Ok(Some(e)) = events.receive() {
                out.push(*e);
            }
        }
        out
    }

    /// Sends a command and waits for the answer (at most `timeout`).
    pub fn command(&mut self, cmd: Command, timeout: Duration) -> Result<Reply, IpcError> {
        if self.command_service.dynamic_config().number_of_servers() == 0 {
            return Err(IpcError::Absent(
                "wormd stopped serving commands (is it still running?)".into(),
            ));
        }
        let pending = self
            .client
            .send_copy(cmd)
            .map_err(|e| IpcError::Port(format!("sending the command: {e:?}")))?;
        let t0 = Instant::now();
        loop {
            match pending.receive() {
                Ok(Some(r)) => return Ok(*r),
                Ok(None) => {}
                Err(e) => return Err(IpcError::Port(format!("receiving the reply: {e:?}"))),
            }
            if t0.elapsed() > timeout {
                return Err(IpcError::Absent(format!(
                    "wormd did not answer within {} ms",
                    timeout.as_millis()
                )));
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
}
