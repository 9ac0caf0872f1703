//! Test support (also `softworm-conformance`'s): the workspace's `softworm-rig` VirtualBoard
//! served on a pseudo-terminal (serial frames or SLCAN lines), behind a stable symlink so that
//! it can be restarted under the same path.
#![allow(dead_code, missing_docs)]

use serialport::{SerialPort, TTYPort};
use softworm_drivers::slcan;
use softworm_firmware_proto::{
    Message, NodeId, Pressure, SERIAL_FRAME_CAPACITY, SerialDecoder, StatusFlags, encode_serial,
};

use softworm_rig::{BoardConfig, RigFaults, VirtualBoard};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How the board is reached over the pty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wire {
    Serial,
    Slcan(NodeId),
}

/// What the board saw and did.
#[derive(Default)]
pub struct Counters {
    pub configures: AtomicU32,
    pub clear_faults: AtomicU32,
    pub set_pressures: AtomicU32,
    pub heartbeats: AtomicU32,
    /// Rising edges of WATCHDOG_TRIPPED in the Status messages sent.
    pub watchdog_trips: AtomicU32,
    pub slcan_open: AtomicU32,
    pub slcan_close: AtomicU32,
    pub freeze_until: Mutex<Option<Instant>>,
    pub mute_until: Mutex<Option<Instant>>,
    pub last_setpoints: Mutex<Vec<Message>>,
    /// Every distinct set-point the board applied to the plant (Pa, per board channel;
    /// `None` = vented), in order.
    pub applied: Mutex<Vec<[Option<f64>; 4]>>,
    /// Every sample the board sent: board time (µs) -> channel pressures.
    pub sent_samples: Mutex<std::collections::HashMap<u32, [Pressure; 4]>>,
    /// Bytes the corrupt fault changed (both directions).
    pub corrupted_bytes: AtomicU32,
}

/// What the board behind the pty is.
#[derive(Clone, Debug, Default)]
pub struct BoardOptions {
    pub cfg: BoardConfig,
    /// The rig's faults (`corrupt_byte_prob` is applied to the bytes in both directions).
    pub faults: RigFaults,
}

/// A VirtualBoard on the master side of a pty; the host opens `link` (a symlink to the
/// slave side).
pub struct PtyBoard {
    pub link: PathBuf,
    pub counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PtyBoard {
    pub fn start(link: &Path, wire: Wire) -> PtyBoard {
        PtyBoard::start_with(link, wire, BoardOptions::default())
    }

    pub fn start_with(link: &Path, wire: Wire, opts: BoardOptions) -> PtyBoard {
        let (master, slave) = TTYPort::pair().expect("pty pair");
        let slave_name = slave.name().expect("pty slave has a name");
        // The host opens the slave by path; keeping our own handle would keep the tty's
        // exclusive flag set across host re-opens.
        drop(slave);
        let tmp = link.with_extension("tmp");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&slave_name, &tmp).expect("symlink");
        std::fs::rename(&tmp, link).expect("rename symlink");
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let counters = counters.clone();
            let stop = stop.clone();
            std::thread::spawn(move || serve(master, wire, opts, &counters, &stop))
        };
        PtyBoard {
            link: link.to_owned(),
            counters,
            stop,
            thread: Some(thread),
        }
    }

    /// The board stops reading and sending (its clock and watchdog go on) for `d`.
    pub fn freeze(&self, d: Duration) {
        *self.counters.freeze_until.lock().unwrap() = Some(Instant::now() + d);
    }

    /// The board goes on reading and acting (its watchdog is fed) but sends nothing for
    /// `d`: to the host, a silent link.
    pub fn mute(&self, d: Duration) {
        *self.counters.mute_until.lock().unwrap() = Some(Instant::now() + d);
    }

    pub fn count(&self, f: impl Fn(&Counters) -> &AtomicU32) -> u32 {
        f(&self.counters).load(Ordering::SeqCst)
    }
}

impl Drop for PtyBoard {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(
    mut master: TTYPort,
    wire: Wire,
    opts: BoardOptions,
    counters: &Counters,
    stop: &AtomicBool,
) {
    let node = match wire {
        Wire::Slcan(n) => n,
        Wire::Serial => NodeId::from_low_bits(0),
    };
    let cfg = BoardConfig { node, ..opts.cfg };
    let mut inject = opts.faults.injector();
    let mut board = VirtualBoard::paper_worm(cfg, &opts.faults).expect("virtual board");
    let _ = master.set_timeout(Duration::from_millis(1));
    let start = Instant::now();
    let mut decoder = SerialDecoder::new();
    let mut line = Vec::new();
    let mut slcan_open = false;
    let mut tripped = false;
    let mut buf = [0u8; 4096];
    let mut out = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        let now_s = start.elapsed().as_secs_f64();
        let frozen = counters
            .freeze_until
            .lock()
            .unwrap()
            .is_some_and(|t| Instant::now() < t);
        let mut msgs = Vec::new();
        if frozen {
            // What the board sends meanwhile is lost, but its trips still count.
            for m in board.tick(now_s) {
                if let Message::Status(s) = m {
                    let t = s.flags.contains(StatusFlags::WATCHDOG_TRIPPED);
                    if t && !tripped {
                        counters.watchdog_trips.fetch_add(1, Ordering::SeqCst);
                    }
                    tripped = t;
                }
            }
            // Drain (and lose) whatever the host sends meanwhile.
            let _ = master.read(&mut buf);
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
            Err(_) => {
                // No slave open yet (EIO / hang-up): wait for the host.
                std::thread::sleep(Duration::from_millis(2));
                0
            }
        };
        let corrupted = inject.corrupt(&mut buf[..n]);
        counters
            .corrupted_bytes
            .fetch_add(corrupted as u32, Ordering::SeqCst);
        let mut reply_raw = Vec::new();
        let mut incoming = Vec::new();
        match wire {
            Wire::Serial => {
                for r in decoder.feed(&buf[..n]) {
                    if let Ok(m) = &r {
                        incoming.push(*m);
                    }
                    msgs.extend(board.handle_serial(now_s, &r));
                }
            }
            Wire::Slcan(_) => {
                for &b in &buf[..n] {
                    if b != b'\r' {
                        line.push(b);
                        continue;
                    }
                    match line.first() {
                        Some(b'S') => reply_raw.push(b'\r'),
                        Some(b'O') => {
                            slcan_open = true;
                            counters.slcan_open.fetch_add(1, Ordering::SeqCst);
                            reply_raw.push(b'\r');
                        }
                        Some(b'C') => {
                            slcan_open = false;
                            counters.slcan_close.fetch_add(1, Ordering::SeqCst);
                            reply_raw.push(b'\r');
                        }
                        Some(b't') if slcan_open => {
                            if let Some(f) = slcan::decode_frame(&line) {
                                if let Ok((_, softworm_firmware_proto::CanDecoded::Message(m), _)) =
                                    softworm_firmware_proto::decode_can_any(&f)
                                {
                                    incoming.push(m);
                                }
                                msgs.extend(board.handle_can_frame(now_s, &f));
                            }
                        }
                        _ => reply_raw.push(0x07),
                    }
                    line.clear();
                }
            }
        }
        for m in &incoming {
            match m {
                Message::Configure(_) => {
                    counters.configures.fetch_add(1, Ordering::SeqCst);
                }
                Message::ClearFaults(_) => {
                    counters.clear_faults.fetch_add(1, Ordering::SeqCst);
                }
                Message::Heartbeat(_) => {
                    counters.heartbeats.fetch_add(1, Ordering::SeqCst);
                }
                Message::SetPressures(_) | Message::SetPressure(_) => {
                    counters.set_pressures.fetch_add(1, Ordering::SeqCst);
                    counters.last_setpoints.lock().unwrap().push(*m);
                }
                _ => {}
            }
        }
        msgs.extend(board.tick(now_s));
        {
            let cmd = board.plant_command();
            let applied: [Option<f64>; 4] = std::array::from_fn(|c| {
                (cmd.vent_mask & (1 << c) == 0).then_some(cmd.setpoint_pa[c])
            });
            let mut log = counters.applied.lock().unwrap();
            if log.last() != Some(&applied) {
                log.push(applied);
            }
        }
        out.clear();
        out.extend_from_slice(&reply_raw);
        for m in &msgs {
            if let Message::Status(s) = m {
                let t = s.flags.contains(StatusFlags::WATCHDOG_TRIPPED);
                if t && !tripped {
                    counters.watchdog_trips.fetch_add(1, Ordering::SeqCst);
                }
                tripped = t;
            }
            if let Message::Sample(s) = m {
                counters
                    .sent_samples
                    .lock()
                    .unwrap()
                    .insert(s.board_time_us, s.pressures);
            }
            match wire {
                Wire::Serial => {
                    let mut f = [0u8; SERIAL_FRAME_CAPACITY];
                    if let Ok(k) = encode_serial(m, &mut f) {
                        out.extend_from_slice(&f[..k]);
                    }
                }
                Wire::Slcan(_) if slcan_open => {
                    if let Ok(frames) = board.encode_can_out(m) {
                        for f in frames.as_slice() {
                            slcan::encode_frame(f, &mut out);
                        }
                    }
                }
                Wire::Slcan(_) => {}
            }
        }
        let muted = counters
            .mute_until
            .lock()
            .unwrap()
            .is_some_and(|t| Instant::now() < t);
        if !out.is_empty() && !muted {
            let corrupted = inject.corrupt(&mut out);
            counters
                .corrupted_bytes
                .fetch_add(corrupted as u32, Ordering::SeqCst);
            let _ = master.write_all(&out);
        }
    }
}

/// Builds a 2-worker runtime for a synchronous test.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime")
}

/// Polls `f` every 10 ms until it is true or `timeout` passes.
pub fn eventually(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    f()
}
