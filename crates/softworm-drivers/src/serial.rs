//! The serial transport: protocol frames (COBS + CRC-16, `0x00`-delimited) over a UART or USB
//! CDC-ACM port, via `serialport`.

use crate::error::LinkError;
use crate::link::{
    Link, LinkKind, LinkStats, READ_SLICE, RxHalf, ThreadedLink, Transport, TxHalf, lock,
};
use serialport::{SerialPort, TTYPort};
use softworm_firmware_proto::{
    Direction, Message, SERIAL_FRAME_CAPACITY, SerialDecoder, encode_serial,
};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

/// How long one write may block before the link is declared dead.
pub(crate) const WRITE_TIMEOUT: Duration = Duration::from_millis(200);

/// Opens a serial port for exclusive use (the default of `serialport`), raw, 8N1.
pub(crate) fn open_port(path: &Path, baud: u32) -> Result<(TTYPort, TTYPort), LinkError> {
    let device = path.display().to_string();
    let open_err = |e: serialport::Error| LinkError::Open {
        device: device.clone(),
        reason: e.to_string(),
    };
    let reader = serialport::new(path.to_string_lossy(), baud)
        .timeout(READ_SLICE)
        .open_native()
        .map_err(open_err)?;
    let mut writer = reader.try_clone_native().map_err(open_err)?;
    writer.set_timeout(WRITE_TIMEOUT).map_err(open_err)?;
    Ok((reader, writer))
}

/// Reads from `port` for at most [`READ_SLICE`]; `Ok(0)` when nothing came.
pub(crate) fn read_some(
    port: &mut TTYPort,
    buf: &mut [u8],
    device: &str,
) -> Result<usize, LinkError> {
    match port.read(buf) {
        Ok(0) => Err(LinkError::Io {
            device: device.to_owned(),
            reason: "end of file (the device hung up)".into(),
        }),
        Ok(n) => Ok(n),
        Err(e)
            if matches!(
                e.kind(),
                io::ErrorKind::TimedOut | io::ErrorKind::Interrupted | io::ErrorKind::WouldBlock
            ) =>
        {
            Ok(0)
        }
        Err(e) => Err(LinkError::io(device, &e)),
    }
}

/// A board on a serial port, re-opened by path after every disconnect (so a stable symlink,
/// e.g. `/dev/serial/by-id/...` or the virtual board's link, survives the board re-enumerating).
#[derive(Clone, Debug)]
pub struct SerialTransport {
    path: PathBuf,
    baud: u32,
}

impl SerialTransport {
    /// The port at `path` at 115 200 baud (USB CDC-ACM and pseudo-terminals ignore the rate).
    pub fn new(path: impl Into<PathBuf>) -> SerialTransport {
        SerialTransport {
            path: path.into(),
            baud: 115_200,
        }
    }

    /// Sets the baud rate (a real UART: 115 200 or faster, see the protocol README, section 8).
    pub fn with_baud(mut self, baud: u32) -> SerialTransport {
        self.baud = baud;
        self
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Transport for SerialTransport {
    fn describe(&self) -> String {
        format!("serial {}", self.path.display())
    }

    fn open(&self) -> Result<Box<dyn Link>, LinkError> {
        let (reader, mut writer) = open_port(&self.path, self.baud)?;
        let device = self.path.display().to_string();
        // End any partial frame a previous session left in the board's receiver.
        writer
            .write_all(&[0])
            .map_err(|e| LinkError::io(&device, &e))?;
        let link = ThreadedLink::spawn(
            self.describe(),
            LinkKind::Serial,
            PortRx::new(reader, SerialDecoder::new(), device.clone()),
            SerialTx {
                port: writer,
                device,
            },
            None,
        )?;
        Ok(Box::new(link))
    }
}

/// What turns the bytes of one serial port into board messages: the protocol's own framing
/// or SLCAN lines of CAN frames.
pub(crate) trait WireDecoder: Send + 'static {
    /// Decodes `bytes`, counting into `stats` and pushing board messages to `out`.
    fn decode(&mut self, bytes: &[u8], device: &str, stats: &mut LinkStats, out: &mut Vec<Message>);
}

impl WireDecoder for SerialDecoder {
    fn decode(&mut self, bytes: &[u8], _device: &str, s: &mut LinkStats, out: &mut Vec<Message>) {
        for r in self.feed(bytes) {
            match r {
                Ok(m) if m.direction() == Direction::BoardToHost => {
                    s.frames_received += 1;
                    s.messages_received += 1;
                    out.push(m);
                }
                Ok(_) => s.ignored += 1,
                Err(e) => s.count_error(&e),
            }
        }
    }
}

/// The receiving half of a serial port, for any [`WireDecoder`].
pub(crate) struct PortRx<D> {
    pub(crate) port: TTYPort,
    pub(crate) decoder: D,
    pub(crate) device: String,
    pub(crate) buf: Vec<u8>,
}

impl<D: WireDecoder> PortRx<D> {
    /// A reader of `port` with a 4 KiB buffer.
    pub(crate) fn new(port: TTYPort, decoder: D, device: String) -> Self {
        Self {
            port,
            decoder,
            device,
            buf: vec![0; 4096],
        }
    }
}

impl<D: WireDecoder> RxHalf for PortRx<D> {
    fn read(
        &mut self,
        out: &mut dyn FnMut(Message),
        stats: &Mutex<LinkStats>,
    ) -> Result<(), LinkError> {
        let n = read_some(&mut self.port, &mut self.buf, &self.device)?;
        if n == 0 {
            return Ok(());
        }
        let mut delivered = Vec::new();
        {
            // Deliver outside the lock: `out` may take it too.
            let mut s = lock(stats);
            s.bytes_received += n as u64;
            self.decoder
                .decode(&self.buf[..n], &self.device, &mut s, &mut delivered);
        }
        for m in delivered {
            out(m);
        }
        Ok(())
    }
}

struct SerialTx {
    port: TTYPort,
    device: String,
}

impl TxHalf for SerialTx {
    fn write(&mut self, msg: &Message, stats: &Mutex<LinkStats>) -> Result<(), LinkError> {
        let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
        let n = encode_serial(msg, &mut buf).map_err(|e| LinkError::Encode {
            device: self.device.clone(),
            msg: format!("{:?}", msg.msg_type()),
            reason: e.to_string(),
        })?;
        self.port
            .write_all(&buf[..n])
            .map_err(|e| LinkError::io(&self.device, &e))?;
        let mut s = lock(stats);
        s.frames_sent += 1;
        s.bytes_sent += n as u64;
        Ok(())
    }
}
