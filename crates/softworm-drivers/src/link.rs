//! The link abstraction: one trait for every transport that carries protocol messages.
//!
//! A [`Transport`] knows how to open a device (a serial path, an SLCAN adapter, a SocketCAN
//! interface) and gives a [`Link`]: a message pipe whose blocking I/O runs on two dedicated
//! threads (a reader and a writer), so that the async driver never blocks on a port. A link
//! that fails (the port vanished, a write timed out) reports one error from
//! [`Link::poll_recv`] and is then dead; the driver drops it and opens the transport again.

use crate::error::LinkError;
use softworm_firmware_proto::{DecodeError, Message};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc as std_mpsc};
use std::task::{Context, Poll};
use tokio::sync::mpsc;

/// How long a reader thread blocks in one read before it looks at its stop flag.
pub(crate) const READ_SLICE: std::time::Duration = std::time::Duration::from_millis(50);

/// Which encoding a link uses, and so which host messages it carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkKind {
    /// Serial frames (COBS + CRC-16): every message, `SetPressures` included.
    Serial,
    /// Classic CAN frames for one node: no `SetPressures` (one `SetPressure` per channel).
    Can,
}

impl LinkKind {
    /// Whether the link can carry [`softworm_firmware_proto::SetPressures`].
    pub fn carries_set_pressures(self) -> bool {
        self == LinkKind::Serial
    }
}

/// Counters of one link (or, in [`DriverStats`](crate::DriverStats), summed over every link
/// the driver opened).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames written: serial frames, or CAN frames (a sample is three).
    pub frames_sent: u64,
    /// Frames read that decoded (serial frames or CAN frames for our node).
    pub frames_received: u64,
    /// Bytes written to the device (0 for SocketCAN).
    pub bytes_sent: u64,
    /// Bytes read from the device (0 for SocketCAN).
    pub bytes_received: u64,
    /// Whole messages delivered to the driver (a CAN sample counts once).
    pub messages_received: u64,
    /// Serial frames dropped for a bad CRC.
    pub crc_errors: u64,
    /// Serial frames dropped for broken framing (bad COBS, too long, too short), or SLCAN
    /// lines that do not parse.
    pub framing_errors: u64,
    /// Frames with a good header but an unknown type.
    pub unknown_type: u64,
    /// Frames with a wrong length for their type.
    pub bad_length: u64,
    /// Frames with a field out of range.
    pub bad_value: u64,
    /// CAN frames (or assembled samples) dropped for a bad check byte (checked form, 1.1).
    pub check_errors: u64,
    /// CAN frames dropped for coming in the plain form after the check was negotiated.
    pub unchecked: u64,
    /// CAN samples abandoned because a part was missing.
    pub incomplete_samples: u64,
    /// Frames ignored: host messages (an echo), other nodes' CAN traffic, extended or remote
    /// CAN frames, SLCAN adapter replies.
    pub ignored: u64,
}

impl LinkStats {
    /// Adds every counter of `other` to `self`.
    pub fn add(&mut self, other: &LinkStats) {
        self.frames_sent += other.frames_sent;
        self.frames_received += other.frames_received;
        self.bytes_sent += other.bytes_sent;
        self.bytes_received += other.bytes_received;
        self.messages_received += other.messages_received;
        self.crc_errors += other.crc_errors;
        self.framing_errors += other.framing_errors;
        self.unknown_type += other.unknown_type;
        self.bad_length += other.bad_length;
        self.bad_value += other.bad_value;
        self.check_errors += other.check_errors;
        self.unchecked += other.unchecked;
        self.incomplete_samples += other.incomplete_samples;
        self.ignored += other.ignored;
    }

    /// Every frame that was dropped because it did not decode.
    pub fn decode_errors(&self) -> u64 {
        self.crc_errors
            + self.framing_errors
            + self.unknown_type
            + self.bad_length
            + self.bad_value
            + self.check_errors
            + self.unchecked
    }

    /// Counts one decode error under its kind.
    pub(crate) fn count_error(&mut self, e: &DecodeError) {
        match e {
            DecodeError::Crc { .. } => self.crc_errors += 1,
            DecodeError::Cobs(_)
            | DecodeError::TooLong
            | DecodeError::TooShort { .. }
            | DecodeError::BadCanId { .. }
            | DecodeError::BadCanLen { .. } => self.framing_errors += 1,
            DecodeError::UnknownType { .. } => self.unknown_type += 1,
            DecodeError::BadLength { .. } => self.bad_length += 1,
            DecodeError::BadValue { .. } => self.bad_value += 1,
            DecodeError::CanCheck { .. } => self.check_errors += 1,
            DecodeError::Unchecked { .. } => self.unchecked += 1,
        }
    }
}

/// An open message pipe to one board.
///
/// Sending never blocks (the message is queued for the writer thread); receiving is polled
/// (use [`recv`] from async code). After the first `Err` from [`Link::poll_recv`] the link is
/// dead: drop it and open the transport again.
pub trait Link: Send {
    /// A short human-readable name, e.g. `serial /dev/ttyACM0`.
    fn describe(&self) -> String;
    /// The link's encoding.
    fn kind(&self) -> LinkKind;
    /// Queues `msg` for transmission. Fails only when the link is already dead or the message
    /// has no encoding on this link.
    fn send(&mut self, msg: &Message) -> Result<(), LinkError>;
    /// Polls for the next board message. `Poll::Ready(Err(_))` means the link is dead.
    fn poll_recv(&mut self, cx: &mut Context<'_>) -> Poll<Result<Message, LinkError>>;
    /// The link's counters so far.
    fn stats(&self) -> LinkStats;
    /// Switches the checked CAN form (protocol 1.1, README section 5.7) on or off: when on,
    /// every frame is sent checked and only checked frames are accepted. Returns whether the
    /// link has such a form (serial links do not: their frames carry a CRC-16 already).
    fn set_can_check(&mut self, on: bool) -> bool {
        let _ = on;
        false
    }
    /// Whether the link carries CAN frames over a path without a check of its own (SLCAN:
    /// ASCII on a serial port), so that only the protocol's CAN check protects them.
    fn unprotected_without_check(&self) -> bool {
        false
    }
}

/// Waits for the next message from `link`.
pub async fn recv(link: &mut dyn Link) -> Result<Message, LinkError> {
    std::future::poll_fn(|cx| link.poll_recv(cx)).await
}

/// Something that can open a [`Link`] to a board, again and again (the driver re-opens it
/// after every disconnect).
pub trait Transport: Send + Sync + 'static {
    /// A short human-readable name of the device, e.g. `serial /dev/ttyACM0`.
    fn describe(&self) -> String;
    /// Opens the device. Blocking (the driver calls it on a blocking thread). Returns
    /// [`LinkError::Unsupported`] when retrying can never help.
    fn open(&self) -> Result<Box<dyn Link>, LinkError>;
}

/// The receiving half of a device, run on the reader thread.
pub(crate) trait RxHalf: Send + 'static {
    /// Blocks at most about [`READ_SLICE`]; hands every decoded board message to `out`.
    fn read(
        &mut self,
        out: &mut dyn FnMut(Message),
        stats: &Mutex<LinkStats>,
    ) -> Result<(), LinkError>;
}

/// The sending half of a device, run on the writer thread.
pub(crate) trait TxHalf: Send + 'static {
    /// Encodes and writes one message.
    fn write(&mut self, msg: &Message, stats: &Mutex<LinkStats>) -> Result<(), LinkError>;
    /// Called once when the link is dropped, before the device is closed.
    fn close(&mut self) {}
}

/// A [`Link`] whose device I/O runs on a reader and a writer thread.
pub(crate) struct ThreadedLink {
    desc: String,
    kind: LinkKind,
    tx: std_mpsc::Sender<Message>,
    rx: mpsc::UnboundedReceiver<Result<Message, LinkError>>,
    stats: Arc<Mutex<LinkStats>>,
    stop: Arc<AtomicBool>,
    dead: bool,
    /// Shared with the halves: the checked CAN form is on (`None`: not a CAN link).
    can_check: Option<Arc<AtomicBool>>,
    unprotected: bool,
}

impl ThreadedLink {
    /// Starts the two threads.
    pub(crate) fn spawn(
        desc: String,
        kind: LinkKind,
        mut rx_half: impl RxHalf,
        mut tx_half: impl TxHalf,
        can_check: Option<Arc<AtomicBool>>,
    ) -> Result<ThreadedLink, LinkError> {
        let stats = Arc::new(Mutex::new(LinkStats::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ev_tx, ev_rx) = mpsc::unbounded_channel();
        let (msg_tx, msg_rx) = std_mpsc::channel::<Message>();
        let spawn_err = |e: std::io::Error| LinkError::Io {
            device: desc.clone(),
            reason: format!("cannot start link thread: {e}"),
        };
        {
            let stats = stats.clone();
            let stop = stop.clone();
            let ev_tx = ev_tx.clone();
            std::thread::Builder::new()
                .name(format!("rx {desc}"))
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) && !ev_tx.is_closed() {
                        let mut out = |m: Message| {
                            let _ = ev_tx.send(Ok(m));
                        };
                        if let Err(e) = rx_half.read(&mut out, &stats) {
                            if !stop.load(Ordering::Relaxed) {
                                let _ = ev_tx.send(Err(e));
                            }
                            break;
                        }
                    }
                })
                .map_err(spawn_err)?;
        }
        {
            let stats = stats.clone();
            let stop = stop.clone();
            std::thread::Builder::new()
                .name(format!("tx {desc}"))
                .spawn(move || {
                    while let Ok(msg) = msg_rx.recv() {
                        if let Err(e) = tx_half.write(&msg, &stats) {
                            if !stop.load(Ordering::Relaxed) {
                                let _ = ev_tx.send(Err(e));
                            }
                            break;
                        }
                    }
                    tx_half.close();
                })
                .map_err(spawn_err)?;
        }
        Ok(ThreadedLink {
            desc,
            kind,
            tx: msg_tx,
            rx: ev_rx,
            stats,
            stop,
            dead: false,
            can_check,
            unprotected: false,
        })
    }

    /// Marks the link as SLCAN-like (see [`Link::unprotected_without_check`]).
    pub(crate) fn unprotected(mut self) -> ThreadedLink {
        self.unprotected = true;
        self
    }
}

impl Drop for ThreadedLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Link for ThreadedLink {
    fn describe(&self) -> String {
        self.desc.clone()
    }

    fn kind(&self) -> LinkKind {
        self.kind
    }

    fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        if self.dead {
            return Err(LinkError::Closed(self.desc.clone()));
        }
        if self.kind == LinkKind::Can && matches!(msg, Message::SetPressures(_)) {
            return Err(LinkError::Encode {
                device: self.desc.clone(),
                msg: "SetPressures".into(),
                reason: "serial only; send one SetPressure per channel on CAN".into(),
            });
        }
        self.tx
            .send(*msg)
            .map_err(|_| LinkError::Closed(self.desc.clone()))
    }

    fn poll_recv(&mut self, cx: &mut Context<'_>) -> Poll<Result<Message, LinkError>> {
        if self.dead {
            return Poll::Ready(Err(LinkError::Closed(self.desc.clone())));
        }
        match self.rx.poll_recv(cx) {
            Poll::Ready(Some(Ok(m))) => Poll::Ready(Ok(m)),
            Poll::Ready(Some(Err(e))) => {
                self.dead = true;
                Poll::Ready(Err(e))
            }
            Poll::Ready(None) => {
                self.dead = true;
                Poll::Ready(Err(LinkError::Closed(self.desc.clone())))
            }
            Poll::Pending => Poll::Pending,
        }
    }

    fn stats(&self) -> LinkStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn set_can_check(&mut self, on: bool) -> bool {
        match &self.can_check {
            Some(flag) => {
                flag.store(on, Ordering::SeqCst);
                true
            }
            None => false,
        }
    }

    fn unprotected_without_check(&self) -> bool {
        self.unprotected
    }
}

/// Locks a stats mutex, ignoring poisoning (the counters stay meaningful).
pub(crate) fn lock(stats: &Mutex<LinkStats>) -> std::sync::MutexGuard<'_, LinkStats> {
    stats.lock().unwrap_or_else(|p| p.into_inner())
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn describe(&self) -> String {
        (**self).describe()
    }

    fn open(&self) -> Result<Box<dyn Link>, LinkError> {
        (**self).open()
    }
}
