//! The CAN transports: protocol messages as classic CAN frames for one node, over an SLCAN
//! adapter (Lawicel ASCII over a serial port) or a SocketCAN interface.

use crate::error::LinkError;
use crate::link::{
    Link, LinkKind, LinkStats, READ_SLICE, RxHalf, ThreadedLink, Transport, TxHalf, lock,
};
use crate::serial::{PortRx, WireDecoder, open_port};
use crate::slcan::{self, Bitrate, Line, LineDecoder};
use serialport::TTYPort;
use softworm_firmware_proto::{
    CONFIGURE_CHECKED_KIND, CanDecoder, CanFrame, CheckPolicy, Direction, EncodeError, Message,
    MsgType, NodeId, encode_can, encode_can_checked,
};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// Reassembles board messages from the CAN frames of one node.
struct CanRxCore {
    node: NodeId,
    decoder: CanDecoder,
    /// The checked form is on (shared with the link and the sending half).
    check: Arc<AtomicBool>,
}

impl CanRxCore {
    fn new(node: NodeId, check: Arc<AtomicBool>) -> CanRxCore {
        CanRxCore {
            node,
            // Either form until the driver has negotiated: a 1.0 board sends plain frames,
            // and a checked frame is still verified.
            decoder: CanDecoder::with_policy(CheckPolicy::Either),
            check,
        }
    }

    /// Takes one frame; returns the board message it completes, if any.
    fn push(&mut self, frame: &CanFrame, s: &mut LinkStats) -> Option<Message> {
        let from_board = frame.kind() != CONFIGURE_CHECKED_KIND
            && MsgType::from_code(frame.kind())
                .is_none_or(|t| t.direction() == Direction::BoardToHost);
        if frame.node() != self.node || !from_board {
            s.ignored += 1;
            return None;
        }
        let policy = if self.check.load(Ordering::Relaxed) {
            CheckPolicy::Required
        } else {
            CheckPolicy::Either
        };
        self.decoder.set_policy(policy);
        let before = self.decoder.stats().incomplete_samples;
        let r = self.decoder.push(frame);
        s.incomplete_samples += u64::from(self.decoder.stats().incomplete_samples - before);
        match r {
            Ok(m) => {
                s.frames_received += 1;
                m.map(|(_, m)| {
                    s.messages_received += 1;
                    m
                })
            }
            Err(e) => {
                s.count_error(&e);
                None
            }
        }
    }
}

fn encode_frames(
    msg: &Message,
    node: NodeId,
    device: &str,
    checked: bool,
) -> Result<Vec<CanFrame>, LinkError> {
    let frames = if checked {
        // GetVersion is always plain (its form is frozen).
        match encode_can_checked(msg, node) {
            Err(EncodeError::NoCheckedForm { .. }) => encode_can(msg, node),
            r => r,
        }
    } else {
        encode_can(msg, node)
    };
    let frames = frames.map_err(|e| LinkError::Encode {
        device: device.to_owned(),
        msg: format!("{:?}", msg.msg_type()),
        reason: e.to_string(),
    })?;
    Ok(frames.as_slice().to_vec())
}

/// A board on a CAN bus behind an SLCAN (Lawicel) adapter on a serial port.
///
/// Opening sends `C\r` (close any channel a previous session left open), the bit-rate
/// command (`S8\r`, 1 Mbit/s, unless changed) and `O\r`; dropping the link sends `C\r`.
#[derive(Clone, Debug)]
pub struct SlcanTransport {
    path: PathBuf,
    baud: u32,
    node: NodeId,
    bitrate: Bitrate,
}

impl SlcanTransport {
    /// The adapter at `path`, talking to board `node`, at 1 Mbit/s.
    pub fn new(path: impl Into<PathBuf>, node: NodeId) -> SlcanTransport {
        SlcanTransport {
            path: path.into(),
            baud: 115_200,
            node,
            bitrate: Bitrate::M1,
        }
    }

    /// Sets the CAN bit rate (every node on the bus must agree).
    pub fn with_bitrate(mut self, bitrate: Bitrate) -> SlcanTransport {
        self.bitrate = bitrate;
        self
    }

    /// Sets the serial baud rate of the adapter (USB adapters ignore it).
    pub fn with_baud(mut self, baud: u32) -> SlcanTransport {
        self.baud = baud;
        self
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Transport for SlcanTransport {
    fn describe(&self) -> String {
        format!("slcan {} node {}", self.path.display(), self.node.get())
    }

    fn open(&self) -> Result<Box<dyn Link>, LinkError> {
        let (reader, mut writer) = open_port(&self.path, self.baud)?;
        let device = self.path.display().to_string();
        let mut init = Vec::new();
        init.extend_from_slice(slcan::CLOSE);
        init.extend_from_slice(&slcan::bitrate_command(self.bitrate));
        init.extend_from_slice(slcan::OPEN);
        writer
            .write_all(&init)
            .map_err(|e| LinkError::io(&device, &e))?;
        let check = Arc::new(AtomicBool::new(false));
        let link = ThreadedLink::spawn(
            self.describe(),
            LinkKind::Can,
            PortRx::new(
                reader,
                SlcanDecoder {
                    lines: LineDecoder::new(),
                    core: CanRxCore::new(self.node, check.clone()),
                },
                device.clone(),
            ),
            SlcanTx {
                port: writer,
                node: self.node,
                device,
                line: Vec::with_capacity(64),
                check: check.clone(),
            },
            Some(check),
        )?
        .unprotected();
        Ok(Box::new(link))
    }
}

/// SLCAN lines of CAN frames, reassembled into board messages for one node.
struct SlcanDecoder {
    lines: LineDecoder,
    core: CanRxCore,
}

impl WireDecoder for SlcanDecoder {
    fn decode(&mut self, bytes: &[u8], device: &str, s: &mut LinkStats, out: &mut Vec<Message>) {
        for line in self.lines.feed(bytes) {
            match line {
                Ok(Line::Frame(f)) => match f.to_proto() {
                    Some(f) => {
                        if let Some(m) = self.core.push(&f, s) {
                            out.push(m);
                        }
                    }
                    // Extended or remote frames are not this protocol's.
                    None => s.ignored += 1,
                },
                Ok(Line::Error) => {
                    s.ignored += 1;
                    tracing::warn!(device = %device, "SLCAN adapter answered a command with an error (BEL)");
                }
                // Adapter OKs, transmit acknowledgements and command echoes.
                Ok(_) => s.ignored += 1,
                Err(e) => {
                    s.framing_errors += 1;
                    tracing::debug!(device = %device, "SLCAN line: {e:?}");
                }
            }
        }
    }
}

struct SlcanTx {
    port: TTYPort,
    node: NodeId,
    device: String,
    line: Vec<u8>,
    check: Arc<AtomicBool>,
}

impl TxHalf for SlcanTx {
    fn write(&mut self, msg: &Message, stats: &Mutex<LinkStats>) -> Result<(), LinkError> {
        let checked = self.check.load(Ordering::Relaxed);
        let frames = encode_frames(msg, self.node, &self.device, checked)?;
        self.line.clear();
        for f in &frames {
            slcan::encode_frame(f, &mut self.line);
        }
        self.port
            .write_all(&self.line)
            .map_err(|e| LinkError::io(&self.device, &e))?;
        let mut s = lock(stats);
        s.frames_sent += frames.len() as u64;
        s.bytes_sent += self.line.len() as u64;
        Ok(())
    }

    fn close(&mut self) {
        let _ = self.port.write_all(slcan::CLOSE);
    }
}

/// `EAFNOSUPPORT` on Linux: the kernel has no `PF_CAN`.
const EAFNOSUPPORT: i32 = 97;
/// `ENODEV` on Linux: no such network interface.
const ENODEV: i32 = 19;

/// A board on a SocketCAN interface (`can0`, `vcan0`, ...).
///
/// On a kernel without SocketCAN, opening fails with
/// `LinkError::Unsupported("no SocketCAN in this kernel")`; on a kernel with SocketCAN but
/// without the interface, with [`LinkError::NoSuchInterface`].
#[derive(Clone, Debug)]
pub struct SocketCanTransport {
    ifname: String,
    node: NodeId,
}

impl SocketCanTransport {
    /// The interface `ifname`, talking to board `node`.
    pub fn new(ifname: impl Into<String>, node: NodeId) -> SocketCanTransport {
        SocketCanTransport {
            ifname: ifname.into(),
            node,
        }
    }

    /// Opens the interface's raw socket, mapping the errors of a missing kernel feature or
    /// interface to [`LinkError::Unsupported`] / [`LinkError::NoSuchInterface`].
    pub fn open_socket(&self) -> Result<socketcan::CanSocket, LinkError> {
        use socketcan::Socket;
        match socketcan::CanSocket::open(&self.ifname) {
            Ok(s) => Ok(s),
            Err(e) => Err(match e.raw_os_error() {
                Some(EAFNOSUPPORT) => no_socketcan(),
                Some(ENODEV) => {
                    // if_nametoindex fails before any CAN socket is made: find out whether
                    // the kernel has SocketCAN at all (ifindex 0 binds to every interface).
                    match socketcan::CanSocket::open_iface(0) {
                        Err(e2) if e2.raw_os_error() == Some(EAFNOSUPPORT) => no_socketcan(),
                        _ => LinkError::NoSuchInterface(self.ifname.clone()),
                    }
                }
                _ => LinkError::Open {
                    device: self.ifname.clone(),
                    reason: e.to_string(),
                },
            }),
        }
    }
}

fn no_socketcan() -> LinkError {
    LinkError::Unsupported("no SocketCAN in this kernel".into())
}

impl Transport for SocketCanTransport {
    fn describe(&self) -> String {
        format!("socketcan {} node {}", self.ifname, self.node.get())
    }

    fn open(&self) -> Result<Box<dyn Link>, LinkError> {
        let socket = Arc::new(self.open_socket()?);
        let check = Arc::new(AtomicBool::new(false));
        let link = ThreadedLink::spawn(
            self.describe(),
            LinkKind::Can,
            SocketCanRx {
                socket: socket.clone(),
                core: CanRxCore::new(self.node, check.clone()),
                device: self.ifname.clone(),
            },
            SocketCanTx {
                socket,
                node: self.node,
                device: self.ifname.clone(),
                check: check.clone(),
            },
            Some(check),
        )?;
        Ok(Box::new(link))
    }
}

struct SocketCanRx {
    socket: Arc<socketcan::CanSocket>,
    core: CanRxCore,
    device: String,
}

impl RxHalf for SocketCanRx {
    fn read(
        &mut self,
        out: &mut dyn FnMut(Message),
        stats: &Mutex<LinkStats>,
    ) -> Result<(), LinkError> {
        use socketcan::{EmbeddedFrame, Socket};
        let frame = match self.socket.read_frame_timeout(READ_SLICE) {
            Ok(f) => f,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                return Ok(());
            }
            Err(e) => return Err(LinkError::io(&self.device, &e)),
        };
        let mut s = lock(stats);
        let socketcan::CanFrame::Data(d) = frame else {
            s.ignored += 1;
            return Ok(());
        };
        let socketcan::Id::Standard(id) = d.id() else {
            s.ignored += 1;
            return Ok(());
        };
        let Some(f) = CanFrame::new(id.as_raw(), d.data()) else {
            s.framing_errors += 1;
            return Ok(());
        };
        let m = self.core.push(&f, &mut s);
        drop(s);
        if let Some(m) = m {
            out(m);
        }
        Ok(())
    }
}

struct SocketCanTx {
    socket: Arc<socketcan::CanSocket>,
    node: NodeId,
    device: String,
    check: Arc<AtomicBool>,
}

impl TxHalf for SocketCanTx {
    fn write(&mut self, msg: &Message, stats: &Mutex<LinkStats>) -> Result<(), LinkError> {
        use socketcan::{EmbeddedFrame, Socket, StandardId};
        let checked = self.check.load(Ordering::Relaxed);
        for f in encode_frames(msg, self.node, &self.device, checked)? {
            let id = StandardId::new(f.id).ok_or_else(|| LinkError::Encode {
                device: self.device.clone(),
                msg: format!("{:?}", msg.msg_type()),
                reason: format!("identifier {:#x} is not 11-bit", f.id),
            })?;
            let frame =
                socketcan::CanDataFrame::new(id, f.payload()).ok_or_else(|| LinkError::Encode {
                    device: self.device.clone(),
                    msg: format!("{:?}", msg.msg_type()),
                    reason: "more than 8 data bytes".into(),
                })?;
            self.socket
                .write_frame(&frame)
                .map_err(|e| LinkError::io(&self.device, &e))?;
            lock(stats).frames_sent += 1;
        }
        Ok(())
    }
}
