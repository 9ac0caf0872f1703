//! The relay: the process that holds the iceoryx2 services for `wormd` (`wormd --ipc-relay`).
//!
//! iceoryx2 maps shared memory any process of the same user can write; a corrupted segment
//! makes iceoryx2 panic, abort or fault inside whoever maps it. So the daemon does not map
//! it: this relay does, in a process of its own, and talks to the daemon over its standard
//! input and output ([`crate::pipe`]). It publishes the states and events the daemon sends,
//! and passes each request on with an id, and the daemon's reply back. It decides nothing.
//! When it dies, the daemon reports it and starts a new one, which first removes what the
//! dead one left (`remove_stale`); the control loop never notices.

use crate::payload::{Command, EventWire, Reply, WormState};
use crate::pipe::Frame;
use crate::{IpcError, ServiceNames, iox};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::prelude::*;
use std::collections::HashMap;
use std::io::{BufReader, BufWriter, Read, Write};
use std::sync::mpsc::{RecvTimeoutError, sync_channel};
use std::time::{Duration, Instant};

type Active = ActiveRequest<iox, Command, (), Reply, ()>;

/// Nodes, clients, subscribers per service: sized for a lab's worth of terminals; slots of
/// dead peers are reclaimed every second. Vent and stop need none (`crate::safety`).
pub const MAX_PEERS: usize = 64;
/// A request the daemon has not answered within this is answered here.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(15);
/// How often slots of peers that died without a goodbye are reclaimed.
const RECLAIM: Duration = Duration::from_secs(1);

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
            .max_nodes(MAX_PEERS + 4)
            .max_publishers(1)
            .max_subscribers(MAX_PEERS)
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
            .max_nodes(MAX_PEERS + 4)
            .max_publishers(1)
            .max_subscribers(MAX_PEERS)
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
            .max_nodes(MAX_PEERS + 4)
            .max_servers(1)
            .max_clients(MAX_PEERS)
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

/// Runs the relay over `input` (frames from the daemon) and `output` (frames to it) until
/// the daemon closes `input`. Errors say what failed; the daemon sees them as a death.
pub fn run(input: impl Read + Send + 'static, output: impl Write) -> Result<(), IpcError> {
    let mut input = BufReader::new(input);
    let mut out = BufWriter::new(output);
    let io = |e: std::io::Error| IpcError::Port(format!("the pipe to wormd: {e}"));
    let prefix = match Frame::read(&mut input).map_err(io)? {
        Some(Frame::Hello { prefix }) => prefix,
        other => {
            return Err(IpcError::Port(format!(
                "expected Hello from wormd, got {other:?}"
            )));
        }
    };
    let names = ServiceNames::new(&prefix)?;
    crate::prepare()?;
    let removed = crate::remove_stale();
    if removed > 0 {
        tracing::info!("iceoryx2: removed the resources of {removed} dead peer(s)");
    }
    let ports = match Ports::create(&names) {
        Ok(p) => p,
        Err(e) => {
            let _ = Frame::Failed(e.to_string()).write(&mut out);
            return Err(e);
        }
    };
    Frame::Ready {
        node: ports._node.id().to_string(),
    }
    .write(&mut out)
    .map_err(io)?;
    let (tx, rx) = sync_channel::<Option<Frame>>(1024);
    std::thread::Builder::new()
        .name("relay-input".into())
        .spawn(move || {
            loop {
                match Frame::read(&mut input) {
                    Ok(Some(f)) => {
                        if tx.send(Some(f)).is_err() {
                            return;
                        }
                    }
                    Ok(None) | Err(_) => {
                        let _ = tx.send(None);
                        return;
                    }
                }
            }
        })
        .map_err(|e| IpcError::Port(format!("cannot start the relay's reader: {e}")))?;
    let mut pending: HashMap<u64, (Active, Instant)> = HashMap::new();
    let mut next_id = 1u64;
    let mut last_reclaim = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_micros(500)) {
            Ok(Some(f)) => {
                if !apply(f, &ports, &mut pending) {
                    return Ok(());
                }
                while let Ok(f) = rx.try_recv() {
                    match f {
                        Some(f) => {
                            if !apply(f, &ports, &mut pending) {
                                return Ok(());
                            }
                        }
                        None => return Ok(()),
                    }
                }
            }
            // The daemon closed the pipe: it is stopping (or gone).
            Ok(None) | Err(RecvTimeoutError::Disconnected) => return Ok(()),
            Err(RecvTimeoutError::Timeout) => {}
        }
        loop {
            match ports.server.receive() {
                Ok(Some(active)) => {
                    let id = next_id;
                    next_id += 1;
                    let cmd = *active.payload();
                    Frame::Request(id, cmd).write(&mut out).map_err(io)?;
                    pending.insert(id, (active, Instant::now()));
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("ipc relay: receiving commands: {e:?}");
                    break;
                }
            }
        }
        pending.retain(|_, (active, t)| {
            if t.elapsed() < REQUEST_TIMEOUT {
                return true;
            }
            let _ = active.send_copy(Reply::new(false, "wormd did not answer within 15 s", None));
            false
        });
        if last_reclaim.elapsed() >= RECLAIM {
            last_reclaim = Instant::now();
            let n = crate::remove_stale();
            if n > 0 {
                tracing::info!("iceoryx2: reclaimed the slots of {n} dead peer(s)");
            }
        }
    }
}

/// Publishes or answers one frame from the daemon; `false` ends the relay.
fn apply(f: Frame, ports: &Ports, pending: &mut HashMap<u64, (Active, Instant)>) -> bool {
    match f {
        Frame::State(s) => {
            if let Err(e) = ports.state.send_copy(*s) {
                tracing::debug!("ipc relay: state not sent: {e:?}");
            }
        }
        Frame::Event(e) => {
            let _ = ports.events.send_copy(*e);
        }
        Frame::Reply(id, r) => {
            if let Some((active, _)) = pending.remove(&id) {
                let _ = active.send_copy(*r);
            }
        }
        Frame::Hello { .. } | Frame::Ready { .. } | Frame::Failed(_) | Frame::Request(..) => {
            tracing::warn!("ipc relay: unexpected frame from wormd");
            return false;
        }
    }
    true
}
