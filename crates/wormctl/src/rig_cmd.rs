//! `wormctl rig`: the virtual board on a pseudo-terminal or a SocketCAN interface.
//!
//! Creates a pty pair, prints the slave device path as the first line of stdout and serves
//! the board side of the softworm protocol on the master, in real time, until SIGINT,
//! SIGTERM or SIGHUP: serial frames (COBS + CRC) with `--transport serial`, or SLCAN lines
//! carrying the CAN encoding with `--transport slcan` (the rig also answers the adapter
//! commands `S0`..`S8`, `O`, `L`, `C`, `V`, `N`, so a host opens it like a CANable). With
//! `--transport socketcan --interface vcan0` it serves the CAN encoding on that interface
//! instead and prints the interface name first; a kernel without SocketCAN makes that a
//! clear error. `--protocol 1.0` plays a 1.0 board (no capabilities, no Reset, no CAN check)
//! so that hosts can be tested against both versions; on CAN the board's replies go out in the
//! form the board has negotiated ([`VirtualBoard::encode_can_out`]). The protocol logic is
//! `softworm-rig`'s [`VirtualBoard`]; this module owns
//! only the port, the clock (seconds since start), the byte- and frame-level faults and the
//! symlink.
//!
//! While no process has the slave open the rig keeps running (the watchdog trips as on a
//! real board) and discards what it would send, so a host that reconnects gets no stale
//! frames.

use crate::error::bad_input;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use serialport::{SerialPort, TTYPort};
use softworm_drivers::{LinkError, SocketCanTransport};
use softworm_firmware_proto::{
    CanFrame, Message, NodeId, SERIAL_FRAME_CAPACITY, SerialDecoder, encode_serial,
};
use softworm_rig::{BoardConfig, FaultInjector, RigFaults, VirtualBoard};
use softworm_slcan::{Frame, Line, LineDecoder, encode};
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What the rig answers to the SLCAN `V` command (hardware 1.0, software 1.3).
const SLCAN_VERSION: [u8; 4] = *b"1013";
/// What the rig answers to the SLCAN `N` command.
const SLCAN_SERIAL: [u8; 4] = *b"SWRM";
/// Period of the board's tick loop.
const TICK: Duration = Duration::from_millis(1);

/// The link the virtual board is served on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// Serial frames: COBS + CRC-16, 0x00-delimited (a UART or USB CDC-ACM board).
    Serial,
    /// SLCAN (Lawicel) lines of the CAN encoding (a board on CAN behind a USB-CAN adapter).
    Slcan,
    /// The CAN encoding on a SocketCAN interface (`--interface`, e.g. vcan0).
    Socketcan,
}

/// The protocol version the virtual board implements (`--protocol`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Protocol {
    /// Protocol 1.0: no capabilities, no Reset, no CAN check (to test hosts against an old
    /// board).
    #[value(name = "1.0")]
    V1_0,
    /// Protocol 1.1 (the default).
    #[value(name = "1.1")]
    V1_1,
}

/// One `--fault` option.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultArg {
    /// `drop:P`: lose each frame with probability P (both directions).
    Drop(f64),
    /// `corrupt:P`: flip a bit in each byte with probability P (both directions).
    Corrupt(f64),
    /// `late:MS`: delay every reply by MS milliseconds.
    Late(u32),
    /// `stuck:CH[@T]`: channel CH's valve freezes at T s (default 0).
    Stuck(usize, f64),
    /// `dropout:CH[@T]`: channel CH's sensor stops reading at T s (default 0).
    Dropout(usize, f64),
}

/// Arguments of `wormctl rig`.
#[derive(Debug, Args)]
pub struct RigArgs {
    /// The link to serve: serial frames or SLCAN lines on a pty, or CAN frames on a
    /// SocketCAN interface.
    #[arg(long, value_enum, default_value = "serial")]
    transport: Transport,
    /// The SocketCAN interface to serve on (with --transport socketcan).
    #[arg(long, value_name = "IFACE", default_value = "vcan0")]
    interface: String,
    /// Also create a symlink at PATH to the slave device (removed on a clean exit), so that
    /// a host can reconnect to one path after the rig restarts. Only a rig's earlier link
    /// (a symlink into /dev/pts/) is replaced; any other file at PATH is refused.
    #[arg(long, value_name = "PATH")]
    link: Option<PathBuf>,
    /// The highest sample rate the board sustains (Hz, 1..=1000): a Configure asking more
    /// is answered bad_value.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u16).range(1..=1000))]
    rate_hz: u16,
    /// The protocol version the board implements: 1.1, or 1.0 to emulate an old board (no
    /// capabilities, no Reset, no CAN check).
    #[arg(long, value_enum, default_value = "1.1")]
    protocol: Protocol,
    /// CAN node id of the board (0..=15; used with --transport slcan and socketcan).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=15))]
    node: u8,
    /// Inject a fault, repeatable: drop:P, corrupt:P (probabilities 0..=1), late:MS,
    /// stuck:CH[@T], dropout:CH[@T] (channel 0..=3, start time in s; stuck and dropout
    /// together must start at the same time). A valve that sticks while its channel fills
    /// stays part-open: the channel rises to the supply and trips OVER_PRESSURE.
    #[arg(long = "fault", value_name = "KIND:VALUE", value_parser = parse_fault)]
    faults: Vec<FaultArg>,
    /// Seed of the fault injection and of the plant's sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print link statistics to stderr about once a second.
    #[arg(long)]
    verbose: bool,
    /// Serve at SCHED_FIFO priority PRIO (1-99), as a board's firmware is never starved by
    /// the host's other work; 0 = normal scheduling. Says so if not permitted.
    #[arg(long, value_name = "PRIO", default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    realtime: u8,
}

/// Parses one `--fault` value.
pub fn parse_fault(s: &str) -> Result<FaultArg, String> {
    let (kind, value) = s
        .split_once(':')
        .ok_or_else(|| format!("expected KIND:VALUE, got {s:?}"))?;
    let prob = |v: &str| -> Result<f64, String> {
        let p: f64 = v.parse().map_err(|_| format!("not a number: {v:?}"))?;
        if (0.0..=1.0).contains(&p) {
            Ok(p)
        } else {
            Err(format!("probability must be within 0..=1, got {v}"))
        }
    };
    let channel_at = |v: &str| -> Result<(usize, f64), String> {
        let (ch, at) = match v.split_once('@') {
            Some((c, t)) => (c, Some(t)),
            None => (v, None),
        };
        let ch: usize = ch
            .parse()
            .ok()
            .filter(|&c| c < 4)
            .ok_or_else(|| format!("channel must be 0..=3, got {ch:?}"))?;
        let at = match at {
            None => 0.0,
            Some(t) => t
                .parse::<f64>()
                .ok()
                .filter(|t| t.is_finite() && *t >= 0.0)
                .ok_or_else(|| format!("start time must be a number of seconds >= 0, got {t:?}"))?,
        };
        Ok((ch, at))
    };
    match kind {
        "drop" => prob(value).map(FaultArg::Drop),
        "corrupt" => prob(value).map(FaultArg::Corrupt),
        "late" => value
            .parse::<u32>()
            .ok()
            .filter(|&ms| ms <= 10_000)
            .map(FaultArg::Late)
            .ok_or_else(|| format!("late takes milliseconds 0..=10000, got {value:?}")),
        "stuck" => channel_at(value).map(|(c, t)| FaultArg::Stuck(c, t)),
        "dropout" => channel_at(value).map(|(c, t)| FaultArg::Dropout(c, t)),
        _ => Err(format!(
            "unknown fault kind {kind:?} (drop, corrupt, late, stuck, dropout)"
        )),
    }
}

/// The faults of the options (the last of each kind wins).
fn rig_faults(args: &RigArgs) -> Result<RigFaults> {
    let mut f = RigFaults {
        seed: args.seed,
        ..RigFaults::default()
    };
    let mut plant_at: Option<f64> = None;
    let mut at = |t: f64| -> Result<()> {
        match plant_at {
            Some(prev) if prev != t => Err(bad_input(
                "stuck and dropout faults must start at the same time",
            )),
            _ => {
                plant_at = Some(t);
                Ok(())
            }
        }
    };
    for fa in &args.faults {
        match *fa {
            FaultArg::Drop(p) => f.drop_frame_prob = p,
            FaultArg::Corrupt(p) => f.corrupt_byte_prob = p,
            FaultArg::Late(ms) => f.late_reply_ms = ms,
            FaultArg::Stuck(c, t) => {
                at(t)?;
                f.stuck_valve = Some(c);
            }
            FaultArg::Dropout(c, t) => {
                at(t)?;
                f.sensor_dropout = Some(c);
            }
        }
    }
    f.plant_fault_at_s = plant_at.unwrap_or(0.0);
    Ok(f)
}

/// Counters for `--verbose`.
#[derive(Debug, Default)]
struct Stats {
    rx_bytes: u64,
    tx_frames: u64,
    tx_dropped_fault: u64,
    tx_discarded: u64,
    rx_dropped_fault: u64,
    corrupted_bytes: u64,
}

/// Runs `wormctl rig`.
pub fn run(args: RigArgs) -> Result<()> {
    let faults = rig_faults(&args)?;
    if args.realtime > 0 {
        // Threads the rig starts from here on inherit the policy.
        if let Err(e) = softworm_runtime::promote_current_thread(args.realtime) {
            tracing::warn!("--realtime: {e}; serving at normal priority");
        }
    }
    let node = NodeId::new(args.node).ok_or_else(|| bad_input("--node must be 0..=15"))?;
    let mut cfg = BoardConfig {
        node,
        max_sample_rate_hz: args.rate_hz,
        ..BoardConfig::default()
    };
    if args.protocol == Protocol::V1_0 {
        cfg = cfg.protocol_1_0();
    }
    if args.transport == Transport::Socketcan {
        if faults.corrupt_byte_prob > 0.0 {
            return Err(bad_input(
                "corrupt:P has no meaning on SocketCAN: the bus's CRC discards a corrupted \
                 frame before any receiver sees it; use drop:P for lost frames",
            ));
        }
        if args.link.is_some() {
            return Err(bad_input(
                "--link makes a symlink to a pty; a SocketCAN interface keeps its name",
            ));
        }
    }
    if args.transport == Transport::Slcan
        && faults.corrupt_byte_prob > 0.0
        && args.protocol == Protocol::V1_0
    {
        // Serial frames carry a CRC; SLCAN lines carry none, and a 1.0 board has no CAN
        // check, so a flipped bit that leaves a valid hex digit reaches the other side as a
        // wrong value (a set-point, a reading).
        eprintln!(
            "warning: SLCAN has no checksum and a 1.0 board no CAN check: corrupted bytes \
             that stay valid hex arrive as wrong values on both sides; corrupt:P tests that \
             exposure (with --protocol 1.1 a host that negotiates the check rejects them)"
        );
    }
    let board = VirtualBoard::paper_worm(cfg, &faults).context("cannot build the plant")?;

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("cannot install the signal handler")?;
    }

    let (port, served_on) = match args.transport {
        Transport::Serial | Transport::Slcan => {
            let (mut master, slave) =
                TTYPort::pair().context("cannot create a pseudo-terminal pair")?;
            let slave_path = slave
                .name()
                .context("the pseudo-terminal has no slave path")?;
            // Not kept open: with no process on the slave the master reports a hang-up, which
            // tells the loop that nobody listens.
            drop(slave);
            master
                .set_timeout(TICK)
                .context("cannot set the pty timeout")?;
            if let Some(link) = &args.link {
                make_link(link, Path::new(&slave_path))?;
            }
            (Port::Pty(master), slave_path)
        }
        Transport::Socketcan => {
            let socket = SocketCanTransport::new(&args.interface, node)
                .open_socket()
                .map_err(|e| match e {
                    LinkError::Unsupported(why) => bad_input(format!(
                        "cannot serve on {}: {why}; use --transport serial or slcan (a pty) \
                         on this machine",
                        args.interface
                    )),
                    LinkError::NoSuchInterface(name) => bad_input(format!(
                        "no CAN interface {name}; create one with `ip link add dev {name} \
                         type vcan && ip link set up {name}`"
                    )),
                    other => anyhow::Error::new(other),
                })?;
            (Port::Can(socket), args.interface.clone())
        }
    };
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{served_on}").context("cannot write to stdout")?;
        out.flush().context("cannot write to stdout")?;
    }

    let mut server = Server {
        board,
        inject: faults.injector(),
        transport: args.transport,
        port,
        serial: SerialDecoder::new(),
        slcan: LineDecoder::new(),
        can_open: false,
        delayed: VecDeque::new(),
        // A bus has no notion of a listener: always send.
        host_present: args.transport == Transport::Socketcan,
        stats: Stats::default(),
        scratch: Vec::with_capacity(256),
        last_trip: None,
        all_vented: true,
    };
    let result = server.serve(&stop, args.verbose);

    if let Some(link) = &args.link {
        remove_link(link, Path::new(&served_on));
    }
    result
}

/// Where the board is served.
enum Port {
    /// The master side of a pseudo-terminal (serial frames or SLCAN lines).
    Pty(TTYPort),
    /// A raw SocketCAN socket (CAN frames).
    Can(socketcan::CanSocket),
}

/// Creates `link` -> `target`. Only a link a rig made (a symlink into `/dev/pts/`, e.g.
/// left by a rig that was killed) is replaced, in one rename; a regular file, a folder or
/// any other symlink there is refused, so `--link` never loses what it did not make.
fn make_link(link: &Path, target: &Path) -> Result<()> {
    if let Ok(m) = std::fs::symlink_metadata(link) {
        let ours = m.file_type().is_symlink()
            && std::fs::read_link(link).is_ok_and(|t| t.starts_with("/dev/pts/"));
        if !ours {
            return Err(bad_input(format!(
                "--link {} already exists and is not a rig's pty link; remove it or choose another path",
                link.display()
            )));
        }
    }
    let name = link
        .file_name()
        .ok_or_else(|| bad_input(format!("--link {}: names no file", link.display())))?;
    let tmp = link.with_file_name(format!(
        ".{}.{}.link-tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)
        .with_context(|| format!("cannot create the symlink {}", link.display()))?;
    std::fs::rename(&tmp, link).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("cannot create the symlink {}: {e}", link.display())
    })
}

/// Removes `link` if it still points to `target` (another rig may have taken it over).
fn remove_link(link: &Path, target: &Path) {
    if std::fs::read_link(link).is_ok_and(|t| t == target) {
        let _ = std::fs::remove_file(link);
    }
}

struct Server {
    board: VirtualBoard,
    inject: FaultInjector,
    transport: Transport,
    port: Port,
    serial: SerialDecoder,
    slcan: LineDecoder,
    /// SLCAN channel opened by `O` / `L`.
    can_open: bool,
    /// Replies held back by the `late` fault: (due time, message).
    delayed: VecDeque<(f64, Message)>,
    /// A process has the slave open.
    host_present: bool,
    stats: Stats,
    scratch: Vec<u8>,
    /// The last watchdog trip said, and whether everything was vented last tick.
    last_trip: Option<f64>,
    all_vented: bool,
}

impl Server {
    fn serve(&mut self, stop: &AtomicBool, verbose: bool) -> Result<()> {
        let start = Instant::now();
        let mut buf = [0u8; 4096];
        let mut next_tick = 0.0;
        let mut next_report = 1.0;
        while !stop.load(Ordering::SeqCst) {
            self.read_port(&start, &mut buf)?;
            let now = start.elapsed().as_secs_f64();
            if now >= next_tick {
                let out = self.board.tick(now);
                self.send_all(&out);
                self.say_vents(now);
                next_tick += TICK.as_secs_f64();
                if next_tick < now {
                    next_tick = now + TICK.as_secs_f64();
                }
            }
            while let Some(&(due, msg)) = self.delayed.front() {
                if due > now {
                    break;
                }
                self.delayed.pop_front();
                self.send(&msg);
            }
            if verbose && now >= next_report {
                next_report = now + 1.0;
                self.report(now);
            }
        }
        Ok(())
    }

    /// One line on stderr each time the board comes to have everything vented (by its
    /// watchdog, its over-pressure rule or the host's command), with the wall clock, so a
    /// test or an operator can time it against the host's side.
    fn say_vents(&mut self, now: f64) {
        let all = self.board.vented_mask() == (1u8 << self.board_channels()).wrapping_sub(1);
        let trip = self.board.vented_at_s();
        let why = if trip != self.last_trip && trip.is_some() {
            self.last_trip = trip;
            Some(format!(
                "by its watchdog (the last host message at t={:.3} s, {:.0} ms before)",
                self.board.last_host_message_s().unwrap_or(f64::NAN),
                (now - self.board.last_host_message_s().unwrap_or(now)) * 1e3
            ))
        } else if all && !self.all_vented {
            Some("on the host's command".to_string())
        } else {
            None
        };
        self.all_vented = all;
        if let Some(why) = why
            && self.board.watchdog_armed()
        {
            let unix_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            eprintln!("rig t={now:.3}s unix_ns={unix_ns}: everything vented {why}");
        }
    }

    fn board_channels(&self) -> u32 {
        softworm_firmware_proto::CHANNELS as u32
    }

    fn report(&self, now: f64) {
        let s = &self.stats;
        let dec_bad = match self.transport {
            Transport::Serial => self.serial.stats().dropped(),
            Transport::Slcan => self.slcan.stats().bad_lines,
            Transport::Socketcan => 0,
        };
        eprintln!(
            "rig t={now:.1}s host={} rx_bytes={} rx_bad={} rx_dropped(board)={} \
             rx_lost(fault)={} tx_frames={} tx_lost(fault)={} tx_discarded={} corrupted={} \
             flags={:?} vented={:#04x} can_check={}",
            if self.host_present { "yes" } else { "no" },
            s.rx_bytes,
            dec_bad,
            self.board.rx_dropped(),
            s.rx_dropped_fault,
            s.tx_frames,
            s.tx_dropped_fault,
            s.tx_discarded,
            s.corrupted_bytes,
            self.board.status_flags(),
            self.board.vented_mask(),
            self.board.can_check_active(),
        );
    }

    /// Waits up to one tick for input and hands what came to the board.
    fn read_port(&mut self, start: &Instant, buf: &mut [u8]) -> Result<()> {
        match &mut self.port {
            Port::Pty(pty) => match pty.read(buf) {
                Ok(n) => {
                    self.host_present = true;
                    let now = start.elapsed().as_secs_f64();
                    self.received(now, &mut buf[..n]);
                }
                Err(e) if e.kind() == ErrorKind::TimedOut => self.host_present = true,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => {
                    // Hang-up: nobody has the slave open.
                    self.host_present = false;
                    std::thread::sleep(TICK);
                }
            },
            Port::Can(socket) => {
                use socketcan::{EmbeddedFrame, Socket};
                match socket.read_frame_timeout(TICK) {
                    Ok(socketcan::CanFrame::Data(d)) => {
                        // Extended identifiers and oversize frames are other traffic on the bus.
                        if let socketcan::Id::Standard(id) = d.id()
                            && let Some(f) = CanFrame::new(id.as_raw(), d.data())
                        {
                            self.stats.rx_bytes += d.data().len() as u64;
                            let now = start.elapsed().as_secs_f64();
                            self.can_frame(now, &f);
                        }
                    }
                    // Remote and error frames carry nothing for the board.
                    Ok(_) => {}
                    Err(e)
                        if matches!(
                            e.kind(),
                            ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                        ) => {}
                    Err(e) => {
                        return Err(anyhow::Error::new(e)
                            .context("the SocketCAN interface failed (is it still up?)"));
                    }
                }
            }
        }
        Ok(())
    }

    fn received(&mut self, now: f64, bytes: &mut [u8]) {
        self.stats.rx_bytes += bytes.len() as u64;
        self.stats.corrupted_bytes += self.inject.corrupt(bytes) as u64;
        match self.transport {
            Transport::Serial => {
                let results: Vec<_> = self.serial.feed(bytes).collect();
                for r in results {
                    if self.inject.should_drop() {
                        self.stats.rx_dropped_fault += 1;
                        continue;
                    }
                    let out = self.board.handle_serial(now, &r);
                    self.replies(now, out);
                }
            }
            Transport::Slcan => {
                for r in self.slcan.feed(bytes) {
                    self.slcan_line(now, r);
                }
            }
            // CAN frames arrive whole, through `can_frame`.
            Transport::Socketcan => {}
        }
    }

    /// One CAN frame from the bus (SocketCAN) or the adapter (SLCAN), subject to the drop
    /// fault.
    fn can_frame(&mut self, now: f64, frame: &CanFrame) {
        if self.inject.should_drop() {
            self.stats.rx_dropped_fault += 1;
        } else {
            let out = self.board.handle_can_frame(now, frame);
            self.replies(now, out);
        }
    }

    fn slcan_line(&mut self, now: f64, line: Result<Line, softworm_slcan::LineError>) {
        let reply = match line {
            Ok(Line::Frame(f)) => {
                if !self.can_open {
                    Some(Line::Error)
                } else {
                    self.write_line(&Line::TxAck {
                        extended: f.extended,
                    });
                    if let Some(pf) = f.to_proto() {
                        self.can_frame(now, &pf);
                    }
                    None
                }
            }
            Ok(Line::Bitrate(_)) => Some(if self.can_open { Line::Error } else { Line::Ok }),
            Ok(Line::Open | Line::ListenOnly) => Some(if self.can_open {
                Line::Error
            } else {
                self.can_open = true;
                Line::Ok
            }),
            Ok(Line::Close) => {
                self.can_open = false;
                Some(Line::Ok)
            }
            Ok(Line::Version) => Some(Line::VersionReply(SLCAN_VERSION)),
            Ok(Line::SerialNumber) => Some(Line::SerialNumberReply(SLCAN_SERIAL)),
            // Adapter replies sent to the adapter: nothing to do.
            Ok(
                Line::Ok
                | Line::Error
                | Line::TxAck { .. }
                | Line::VersionReply(_)
                | Line::SerialNumberReply(_),
            ) => None,
            Err(_) => Some(Line::Error),
        };
        if let Some(l) = reply {
            self.write_line(&l);
        }
    }

    /// Sends the output of a `handle`: what came before the Ack (the board's own tick) at
    /// once, the Ack and what follows it after the `late` delay.
    fn replies(&mut self, now: f64, out: Vec<Message>) {
        let late = self.inject.late_reply_s();
        let split = if late > 0.0 {
            out.iter()
                .position(|m| matches!(m, Message::Ack(_)))
                .unwrap_or(out.len())
        } else {
            out.len()
        };
        self.send_all(&out[..split]);
        for m in &out[split..] {
            self.delayed.push_back((now + late, *m));
        }
    }

    fn send_all(&mut self, msgs: &[Message]) {
        for m in msgs {
            self.send(m);
        }
    }

    fn send(&mut self, msg: &Message) {
        match self.transport {
            Transport::Serial => {
                let mut buf = [0u8; SERIAL_FRAME_CAPACITY];
                // Every board message fits the buffer.
                if let Ok(n) = encode_serial(msg, &mut buf) {
                    self.write_frame(&buf[..n]);
                }
            }
            Transport::Slcan => {
                if !self.can_open {
                    return;
                }
                // Board messages all have a CAN encoding; the board picks the form.
                if let Ok(frames) = self.board.encode_can_out(msg) {
                    for f in &frames {
                        let mut bytes = Vec::with_capacity(24);
                        encode(&Line::Frame(Frame::from_proto(f)), &mut bytes);
                        self.write_frame(&bytes);
                    }
                }
            }
            Transport::Socketcan => {
                if let Ok(frames) = self.board.encode_can_out(msg) {
                    for f in &frames {
                        self.write_can(f);
                    }
                }
            }
        }
    }

    /// Writes one frame, subject to the drop and corrupt faults.
    fn write_frame(&mut self, bytes: &[u8]) {
        if self.inject.should_drop() {
            self.stats.tx_dropped_fault += 1;
            return;
        }
        self.stats.tx_frames += 1;
        self.write_bytes(bytes);
    }

    /// Writes one CAN frame to the SocketCAN bus, subject to the drop fault.
    fn write_can(&mut self, f: &CanFrame) {
        use socketcan::{EmbeddedFrame, Socket, StandardId};
        if self.inject.should_drop() {
            self.stats.tx_dropped_fault += 1;
            return;
        }
        let Port::Can(socket) = &self.port else {
            return;
        };
        // The protocol's identifiers are 11-bit and its payloads <= 8 bytes by construction.
        let Some(frame) =
            StandardId::new(f.id).and_then(|id| socketcan::CanDataFrame::new(id, f.payload()))
        else {
            return;
        };
        // A full transmit queue (ENOBUFS: nobody acknowledges on a real bus) drops the frame,
        // as a board's CAN controller would give up on it.
        if socket.write_frame(&frame).is_ok() {
            self.stats.tx_frames += 1;
        } else {
            self.stats.tx_discarded += 1;
        }
    }

    /// Writes an SLCAN adapter reply (subject to corruption, never dropped).
    fn write_line(&mut self, line: &Line) {
        let mut bytes = Vec::with_capacity(8);
        encode(line, &mut bytes);
        self.write_bytes(&bytes);
    }

    fn write_bytes(&mut self, bytes: &[u8]) {
        if !self.host_present {
            self.stats.tx_discarded += 1;
            return;
        }
        let Port::Pty(pty) = &mut self.port else {
            return;
        };
        self.scratch.clear();
        self.scratch.extend_from_slice(bytes);
        self.stats.corrupted_bytes += self.inject.corrupt(&mut self.scratch) as u64;
        // A host that stops reading fills the pty; then output is discarded, not queued.
        if pty.write_all(&self.scratch).is_err() {
            self.stats.tx_discarded += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_options() {
        assert_eq!(parse_fault("drop:0.01"), Ok(FaultArg::Drop(0.01)));
        assert_eq!(parse_fault("corrupt:1"), Ok(FaultArg::Corrupt(1.0)));
        assert_eq!(parse_fault("late:30"), Ok(FaultArg::Late(30)));
        assert_eq!(parse_fault("stuck:1"), Ok(FaultArg::Stuck(1, 0.0)));
        assert_eq!(parse_fault("dropout:2@1.5"), Ok(FaultArg::Dropout(2, 1.5)));
        for bad in [
            "drop",
            "drop:2",
            "drop:x",
            "late:-1",
            "stuck:4",
            "stuck:1@-1",
            "leak:1",
            "late:1e9",
        ] {
            assert!(parse_fault(bad).is_err(), "{bad}");
        }
    }
}
