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
/// e.g. `/dev/serial/by-id/...` or the virtual rig's link, survives the board re-enumerating).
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
            SerialRx {
                port: reader,
                decoder: SerialDecoder::new(),
                device: device.clone(),
                buf: vec![0; 4096],
            },
            SerialTx {
                port: writer,
                device,
            },
        )?;
        Ok(Box::new(link))
    }
}

struct SerialRx {
    port: TTYPort,
    decoder: SerialDecoder,
    device: String,
    buf: Vec<u8>,
}

impl RxHalf for SerialRx {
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
        let mut s = lock(stats);
        s.bytes_received += n as u64;
        for r in self.decoder.feed(&self.buf[..n]) {
            match r {
                Ok(m) if m.direction() == Direction::BoardToHost => {
                    s.frames_received += 1;
                    s.messages_received += 1;
                    delivered.push(m);
                }
                Ok(_) => s.ignored += 1,
                Err(e) => s.count_error(&e),
            }
        }
        drop(s);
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
