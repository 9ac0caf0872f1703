//! The path that must always work: vent and stop, over a Unix datagram socket beside the
//! iceoryx2 folder, outside iceoryx2.
//!
//! iceoryx2's ports are slots fixed at service creation, which a crowd of clients can fill;
//! and its shared memory lives in a relay process that may be restarting. A datagram socket
//! has no per-client slot and nothing to hold open: `wormctl vent` sends one datagram and
//! waits for one answer. The server is a thread of the daemon itself; when the control loop
//! does not answer it in time, it vents through the rig's emergency path.
//!
//! Permissions: the socket is owner-only (0600) in the runtime folder (0750, this user's),
//! so only the daemon's user can vent or stop it, as with the other services.
//!
//! Datagrams: request `SWVENT1` + kind (1 vent, 2 stop) + nonce (u64 LE); reply `SWVENT1` +
//! ok (0/1) + nonce + the message (UTF-8, at most 240 bytes).

use softworm_runtime::{Handle, Request};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const MAGIC: &[u8; 7] = b"SWVENT1";
/// How long the loop has to answer before the emergency path vents.
const LOOP_ANSWER: Duration = Duration::from_millis(250);

/// What the safety path can ask.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafetyCommand {
    /// Vent everything.
    Vent = 1,
    /// End any goal and vent.
    Stop = 2,
}

/// The socket of the daemon serving `prefix`.
pub fn socket_path(prefix: &str) -> PathBuf {
    Path::new(crate::security::RUNTIME_FOLDER)
        .join(format!("softworm-{}.safety", prefix.replace('/', "_")))
}

/// The daemon's side: a thread answering vent and stop.
pub struct SafetyServer {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    path: PathBuf,
}

impl SafetyServer {
    /// Binds the socket of `prefix` (a leftover file of a dead daemon is replaced: the
    /// caller holds the prefix's lock, so no live daemon owns it) and starts the thread.
    pub fn start(h: Handle, prefix: &str) -> Result<SafetyServer, crate::IpcError> {
        crate::prepare()?;
        let path = socket_path(prefix);
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path)
            .map_err(|e| crate::IpcError::Config(format!("cannot bind {}: {e}", path.display())))?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).map_err(|e| {
            crate::IpcError::Config(format!("cannot restrict {}: {e}", path.display()))
        })?;
        sock.set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(|e| crate::IpcError::Config(format!("safety socket: {e}")))?;
        let stop = Arc::new(AtomicBool::new(false));
        let st = stop.clone();
        let thread = std::thread::Builder::new()
            .name("softworm-safety".into())
            .spawn(move || serve(sock, h, st))
            .map_err(|e| crate::IpcError::Config(format!("cannot start the safety thread: {e}")))?;
        Ok(SafetyServer {
            stop,
            thread: Some(thread),
            path,
        })
    }

    /// Stops the thread and removes the socket.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Drop for SafetyServer {
    fn drop(&mut self) {
        self.halt();
    }
}

fn serve(sock: UnixDatagram, h: Handle, stop: Arc<AtomicBool>) {
    let mut buf = [0u8; 64];
    while !stop.load(Ordering::SeqCst) {
        // A panic here must not end the thread: vent must keep working.
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let (n, from) = match sock.recv_from(&mut buf) {
                Ok(x) => x,
                Err(_) => return,
            };
            let Some((cmd, nonce)) = parse_request(&buf[..n]) else {
                return;
            };
            let (ok, message) = answer(&h, cmd);
            if let Some(to) = from.as_pathname() {
                let _ = sock.send_to(&reply_bytes(ok, nonce, &message), to);
            }
        }));
        if r.is_err() {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Asks the loop; when it cannot answer, vents through the emergency path.
fn answer(h: &Handle, cmd: SafetyCommand) -> (bool, String) {
    let request = match cmd {
        SafetyCommand::Vent => Request::Vent,
        SafetyCommand::Stop => Request::Stop,
    };
    let t0 = Instant::now();
    loop {
        match h.request(request.clone()) {
            Ok(mut rx) => {
                while t0.elapsed() < LOOP_ANSWER {
                    match rx.try_recv() {
                        Ok(Some(r)) => return (r.ok, r.message),
                        Ok(None) => std::thread::sleep(Duration::from_micros(200)),
                        Err(_) => break,
                    }
                }
                break;
            }
            // The inbox is full: try again until the deadline.
            Err(softworm_runtime::RuntimeError::Busy) if t0.elapsed() < LOOP_ANSWER => {
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(_) => break,
        }
    }
    let n = softworm_runtime::emergency_vent_all();
    if n > 0 {
        (
            true,
            format!(
                "vented through the emergency path: the control loop did not answer within {} ms",
                LOOP_ANSWER.as_millis()
            ),
        )
    } else {
        (
            false,
            format!(
                "the control loop did not answer within {} ms and no rig has an emergency path \
                 (the simulated worm stops with the loop)",
                LOOP_ANSWER.as_millis()
            ),
        )
    }
}

fn parse_request(b: &[u8]) -> Option<(SafetyCommand, u64)> {
    if b.len() != 16 || &b[..7] != MAGIC {
        return None;
    }
    let cmd = match b[7] {
        1 => SafetyCommand::Vent,
        2 => SafetyCommand::Stop,
        _ => return None,
    };
    let nonce = u64::from_le_bytes(b[8..16].try_into().ok()?);
    Some((cmd, nonce))
}

fn reply_bytes(ok: bool, nonce: u64, message: &str) -> Vec<u8> {
    let mut v = Vec::with_capacity(16 + 240);
    v.extend_from_slice(MAGIC);
    v.push(ok as u8);
    v.extend_from_slice(&nonce.to_le_bytes());
    let mut n = message.len().min(240);
    while !message.is_char_boundary(n) {
        n -= 1;
    }
    v.extend_from_slice(&message.as_bytes()[..n]);
    v
}

/// The client's side (`wormctl vent`, `wormctl stop`): one datagram, one answer within
/// `timeout`. [`crate::IpcError::Absent`] when no daemon serves `prefix`.
pub fn send(
    prefix: &str,
    cmd: SafetyCommand,
    timeout: Duration,
) -> Result<(bool, String), crate::IpcError> {
    crate::ServiceNames::new(prefix)?;
    crate::prepare()?;
    let server = socket_path(prefix);
    let absent = || {
        crate::IpcError::Absent(format!(
            "no wormd serves {prefix:?} (is it running, with [ipc] enabled = true, as this user?)"
        ))
    };
    if !server.exists() {
        return Err(absent());
    }
    let nonce = std::process::id() as u64
        ^ std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
    let me = Path::new(crate::security::RUNTIME_FOLDER)
        .join(format!(".softworm-client-{}-{nonce:x}", std::process::id()));
    let _ = std::fs::remove_file(&me);
    let sock = UnixDatagram::bind(&me)
        .map_err(|e| crate::IpcError::Config(format!("cannot bind {}: {e}", me.display())))?;
    struct Unlink<'a>(&'a Path);
    impl Drop for Unlink<'_> {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(self.0);
        }
    }
    let _unlink = Unlink(&me);
    let mut req = Vec::with_capacity(16);
    req.extend_from_slice(MAGIC);
    req.push(cmd as u8);
    req.extend_from_slice(&nonce.to_le_bytes());
    match sock.send_to(&req, &server) {
        Ok(_) => {}
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::NotFound
            ) =>
        {
            return Err(absent());
        }
        Err(e) => {
            return Err(crate::IpcError::Port(format!(
                "sending to {}: {e}",
                server.display()
            )));
        }
    }
    sock.set_read_timeout(Some(timeout))
        .map_err(|e| crate::IpcError::Port(e.to_string()))?;
    let mut buf = [0u8; 512];
    let t0 = Instant::now();
    loop {
        match sock.recv(&mut buf) {
            Ok(n) if n >= 16 && &buf[..7] == MAGIC => {
                let got = u64::from_le_bytes(buf[8..16].try_into().unwrap_or_default());
                if got != nonce {
                    continue;
                }
                return Ok((
                    buf[7] == 1,
                    String::from_utf8_lossy(&buf[16..n]).into_owned(),
                ));
            }
            Ok(_) => {}
            Err(_) => {
                return Err(crate::IpcError::Absent(format!(
                    "wormd did not answer within {} ms",
                    t0.elapsed().as_millis()
                )));
            }
        }
    }
}
