//! The board driver: a tokio task that keeps one board connected and in step with the newest
//! [`Command`].
//!
//! Per connection: open the transport, `GetVersion` (refuse a board of another major version);
//! on a 1.1 board `GetCapabilities`, refusing for good (no retries) a configuration beyond
//! them ([`CapabilityError`]), and on a CAN link switching to the checked form (README section
//! 5.7; on SLCAN to a 1.0 board a warning says the link is unprotected); `Configure` every
//! mapped channel (regulator mode, the channel's limit as `max_pressure`, the
//! sample rate), `ClearFaults` (a board that stayed powered while the link was down has
//! tripped its watchdog), then the current set-points. On a reconnection the driver first asks
//! `GetStatus`: a board that kept the configuration this driver gave it (no reset, so
//! `UNCONFIGURED` is clear) is resumed without `Configure`, which would vent every channel: a
//! link blip shorter than the watchdog must not make the anchors let go. While connected: a `Heartbeat` every
//! 100 ms, the newest command whenever it changes (a `Vent` for the vented channels, then
//! `SetPressures` on serial or one `SetPressure` per channel on CAN), every message but
//! heartbeats resent after 20 ms without its Ack, at most 3 times. The connection is declared
//! lost on a port error, a message unacknowledged after every retry, three heartbeats in a row
//! without an Ack, no frame from the board for 250 ms, or the board reporting `UNCONFIGURED`
//! (it reset); the driver then re-opens the same transport every 200 ms.
//!
//! **The heartbeat proves the controller, not only the link.** The driver heartbeats only
//! while its [`DriverRig`] is being polled (or sent to): when nothing has polled it for
//! [`DriverConfig::liveness_timeout`] (100 ms), the controller is taken to have stalled or
//! died; the driver vents every channel at once and withholds heartbeats, so the board's
//! watchdog vents it as well if the vent is lost. The next poll reports
//! [`RigError::Vented`](softworm_hal::RigError::Vented), as it does after the board's own
//! watchdog tripped: what the controller believed about the pressures no longer holds, and
//! the driver does not restore the set-points of before (it holds "vent" until it is told
//! otherwise).

use crate::capabilities::{Capabilities, CapabilityError};
use crate::error::{DriverError, LinkError};
use crate::link::{Link, LinkStats, Transport};
use crate::rig::DriverRig;
use crate::stats::{DriverStats, LatencyHistogram};
use softworm_firmware_proto::{
    ACK_RETRIES, ACK_TIMEOUT_MS, AckStatus, BoardCapabilities, ChannelCapabilities, ChannelMode,
    ClearFaults, Configure, GetCapabilities, GetStatus, GetVersion, HEARTBEAT_PERIOD_MS, Heartbeat,
    MAX_SAMPLE_RATE_HZ, Message, PROTOCOL_VERSION_MAJOR, Pressure, RESET_KEY, Reset,
    Sample as WireSample, SetPressure, SetPressures, StatusFlags, VENT_ALL, Vent,
    WATCHDOG_TIMEOUT_MS,
};
use softworm_hal::{Command, LinkCounters, Sample};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::watch;
use tokio::time::Instant;

/// Channels a board of protocol 1.0 can have.
pub const BOARD_CHANNELS: usize = softworm_firmware_proto::CHANNELS;

/// One logical channel of the rig: where it is on the board and how far it may go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelConfig {
    /// The board channel (0..=3) that this logical channel drives.
    pub board_channel: u8,
    /// Highest set-point accepted (Pa, gauge): the driver rejects larger set-points locally
    /// and configures the board with it as `max_pressure`.
    pub max_pressure_pa: f64,
}

/// How a [`BoardDriver`] drives its board.
#[derive(Clone, Debug, PartialEq)]
pub struct DriverConfig {
    /// Logical channels in order: logical channel `i` of every [`Command`] and [`Sample`] is
    /// `channels[i]`.
    pub channels: Vec<ChannelConfig>,
    /// Samples per second asked of the board (1..=1000).
    pub sample_rate_hz: u16,
    /// Ack timeout before a resend (protocol: 20 ms).
    pub ack_timeout: Duration,
    /// Resends before the link is declared down (protocol: 3).
    pub ack_retries: u8,
    /// Heartbeat period (protocol: 100 ms; must stay well below the 300 ms watchdog).
    pub heartbeat_period: Duration,
    /// No frame from the board for this long means the link is down.
    pub silence_timeout: Duration,
    /// Delay between attempts to re-open the transport.
    pub reconnect_period: Duration,
    /// A [`DriverRig`] not polled (nor sent to) for this long means its controller stalled or
    /// died: the driver vents the board and stops heartbeating (100 ms; at most 200 ms, so the
    /// vent comes within the board's 300 ms watchdog). `None`: heartbeat whatever the
    /// controller does (tools that drive the board by hand).
    pub liveness_timeout: Option<Duration>,
}

/// Largest liveness timeout: the driver's vent must come before the board's watchdog would
/// have vented (300 ms) had the heartbeats simply stopped.
pub const MAX_LIVENESS_TIMEOUT: Duration = Duration::from_millis(200);

impl DriverConfig {
    /// The protocol's timing with the given channels, at 200 samples/s.
    pub fn new(channels: Vec<ChannelConfig>) -> DriverConfig {
        DriverConfig {
            channels,
            sample_rate_hz: 200,
            ack_timeout: Duration::from_millis(u64::from(ACK_TIMEOUT_MS)),
            ack_retries: ACK_RETRIES,
            heartbeat_period: Duration::from_millis(u64::from(HEARTBEAT_PERIOD_MS)),
            silence_timeout: Duration::from_millis(250),
            reconnect_period: Duration::from_millis(200),
            liveness_timeout: Some(Duration::from_millis(100)),
        }
    }

    /// `n` logical channels on board channels `0..n`, each limited to `max_pressure_pa`.
    pub fn uniform(n: usize, max_pressure_pa: f64) -> DriverConfig {
        DriverConfig::new(
            (0..n)
                .map(|i| ChannelConfig {
                    board_channel: i as u8,
                    max_pressure_pa,
                })
                .collect(),
        )
    }

    /// Sets the sample rate.
    pub fn with_sample_rate(mut self, hz: u16) -> DriverConfig {
        self.sample_rate_hz = hz;
        self
    }

    /// Checks the configuration; the error says which field to fix.
    pub fn validate(&self) -> Result<(), DriverError> {
        let bad = |m: String| Err(DriverError::Config(m));
        if self.channels.is_empty() || self.channels.len() > BOARD_CHANNELS {
            return bad(format!(
                "channels: {} given, a board has 1..={BOARD_CHANNELS}",
                self.channels.len()
            ));
        }
        let mut used = 0u8;
        for (i, c) in self.channels.iter().enumerate() {
            if usize::from(c.board_channel) >= BOARD_CHANNELS {
                return bad(format!(
                    "channels[{i}].board_channel = {}: must be 0..={}",
                    c.board_channel,
                    BOARD_CHANNELS - 1
                ));
            }
            if used & (1 << c.board_channel) != 0 {
                return bad(format!(
                    "channels[{i}].board_channel = {}: already used by another logical channel",
                    c.board_channel
                ));
            }
            used |= 1 << c.board_channel;
            let max_pa = f64::from(Pressure::MAX.raw()) * 10.0;
            if !(c.max_pressure_pa.is_finite()
                && c.max_pressure_pa >= 10.0
                && c.max_pressure_pa <= max_pa)
            {
                return bad(format!(
                    "channels[{i}].max_pressure_pa = {}: must be 10..={max_pa} Pa",
                    c.max_pressure_pa
                ));
            }
        }
        if self.sample_rate_hz == 0 || self.sample_rate_hz > MAX_SAMPLE_RATE_HZ {
            return bad(format!(
                "sample_rate_hz = {}: must be 1..={MAX_SAMPLE_RATE_HZ}",
                self.sample_rate_hz
            ));
        }
        let watchdog = Duration::from_millis(u64::from(WATCHDOG_TIMEOUT_MS));
        if self.heartbeat_period.is_zero() || self.heartbeat_period * 2 > watchdog {
            return bad(format!(
                "heartbeat_period = {:?}: must be non-zero and at most half the board's {watchdog:?} watchdog",
                self.heartbeat_period
            ));
        }
        if self.ack_timeout.is_zero()
            || self.silence_timeout.is_zero()
            || self.reconnect_period.is_zero()
        {
            return bad(
                "ack_timeout, silence_timeout and reconnect_period must be non-zero".into(),
            );
        }
        if let Some(t) = self.liveness_timeout
            && !(Duration::from_millis(5)..=MAX_LIVENESS_TIMEOUT).contains(&t)
        {
            return bad(format!(
                "liveness_timeout = {t:?}: must be 5 ms to {MAX_LIVENESS_TIMEOUT:?} (the driver's vent must come before the board's {watchdog:?} watchdog)"
            ));
        }
        Ok(())
    }
}

/// Where the driver is with its board.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ConnectionState {
    /// Opening the link and configuring the board for the first time.
    Connecting,
    /// Configured and streaming.
    Connected,
    /// The link is down; the driver retries every `reconnect_period`.
    Disconnected {
        /// Why the link went down (or the last reason a reconnection failed).
        reason: Arc<str>,
    },
    /// The driver gave up for good (unsupported transport) or was shut down.
    Stopped {
        /// Why.
        reason: Arc<str>,
    },
}

impl ConnectionState {
    /// Whether the board is connected and configured.
    pub fn is_connected(&self) -> bool {
        matches!(self, ConnectionState::Connected)
    }
}

impl std::fmt::Display for ConnectionState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConnectionState::Connecting => f.write_str("connecting"),
            ConnectionState::Connected => f.write_str("connected"),
            ConnectionState::Disconnected { reason } => write!(f, "disconnected: {reason}"),
            ConnectionState::Stopped { reason } => write!(f, "stopped: {reason}"),
        }
    }
}

#[derive(Default)]
struct StatsAcc {
    stats: DriverStats,
    latency: LatencyHistogram,
    closed_links: LinkStats,
    current_link: LinkStats,
}

/// State shared by the driver task, the [`BoardDriver`] handle and every [`DriverRig`].
pub(crate) struct Shared {
    pub(crate) config: DriverConfig,
    pub(crate) state: watch::Sender<ConnectionState>,
    pub(crate) samples: watch::Sender<Option<Sample>>,
    pub(crate) command: watch::Sender<Command>,
    /// The command as the board last acknowledged it, in logical channels (`None` until the
    /// first Ack of a connection).
    pub(crate) acked: watch::Sender<Option<Command>>,
    /// When a rig was last polled or sent to (ns since `epoch`): the controller's liveness.
    pub(crate) last_poll_ns: AtomicU64,
    pub(crate) epoch: std::time::Instant,
    /// Why the board vented on its own since the rig last asked (stale controller, watchdog).
    pub(crate) vented: Mutex<Option<Arc<str>>>,
    /// The state in words and the counters, refreshed by the task (read with `try_lock`).
    pub(crate) status_line: Mutex<Arc<str>>,
    pub(crate) counters: Mutex<LinkCounters>,
    /// Shared texts, so the rig's errors do not allocate.
    pub(crate) connecting_text: Arc<str>,
    pub(crate) gone_text: Arc<str>,
    stats: Mutex<StatsAcc>,
    /// What the board of the current (or last) connection reported (1.1 boards only).
    capabilities: Mutex<Option<Capabilities>>,
    /// Why the driver refused the board for good.
    refusal: Mutex<Option<CapabilityError>>,
    /// Reset requests (a counter: each increment asks for one `Reset`).
    reset: watch::Sender<u64>,
}

impl Shared {
    fn acc(&self) -> MutexGuard<'_, StatsAcc> {
        self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn stats(&self) -> DriverStats {
        let acc = self.acc();
        let mut s = acc.stats.clone();
        s.link = acc.closed_links;
        s.link.add(&acc.current_link);
        s.ack_latency = acc.latency.summary();
        s
    }

    pub(crate) fn state(&self) -> ConnectionState {
        self.state.borrow().clone()
    }

    /// Moves to `s` and refreshes the state's words.
    fn set_state(&self, s: ConnectionState) {
        let line: Arc<str> = Arc::from(s.to_string());
        self.state.send_replace(s);
        *self.status_line.lock().unwrap_or_else(|p| p.into_inner()) = line;
    }

    /// Marks the controller alive (a rig was polled or sent to).
    pub(crate) fn touch(&self) {
        let ns = u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.last_poll_ns.store(ns, Ordering::Relaxed);
    }

    /// How long since the controller was last heard from.
    fn controller_silent_for(&self) -> Duration {
        let now = u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX);
        Duration::from_nanos(now.saturating_sub(self.last_poll_ns.load(Ordering::Relaxed)))
    }

    /// Records that the board vented on its own (the rig reports it on its next poll).
    fn note_vented(&self, why: String) {
        *self.vented.lock().unwrap_or_else(|p| p.into_inner()) = Some(Arc::from(why));
    }

    /// Recomputes the counters the rig shows (off the control thread: the latency
    /// quantiles scan a histogram).
    fn refresh_counters(&self) {
        let s = self.stats();
        let secs = |d: Option<Duration>| d.map_or(f64::NAN, |d| d.as_secs_f64());
        let c = LinkCounters {
            frames_received: s.link.frames_received,
            crc_errors: s.link.crc_errors,
            framing_errors: s.link.framing_errors,
            retries: s.retries,
            disconnects: s.disconnects,
            resumes: s.resumes,
            samples_received: s.samples_received,
            samples_lost: s.samples_lost,
            rejections: s.rejections,
            watchdog_trips: s.watchdog_trips,
            liveness_vents: s.liveness_vents,
            ack_p50_s: secs(s.ack_latency.p50),
            ack_p99_s: secs(s.ack_latency.p99),
            board_protocol: s.board_protocol,
            can_check: s.can_check,
        };
        *self.counters.lock().unwrap_or_else(|p| p.into_inner()) = c;
    }

    pub(crate) fn capabilities(&self) -> Option<Capabilities> {
        self.capabilities
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn set_capabilities(&self, caps: Option<Capabilities>) {
        *self.capabilities.lock().unwrap_or_else(|p| p.into_inner()) = caps;
    }

    fn refusal(&self) -> Option<CapabilityError> {
        self.refusal
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

/// A running board driver: owns the tokio task that talks to the board.
///
/// Dropping it stops the task (without the final vent of [`BoardDriver::shutdown`]; the
/// board's watchdog vents 300 ms later).
pub struct BoardDriver {
    shared: Arc<Shared>,
    shutdown: watch::Sender<bool>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl BoardDriver {
    /// Starts the driver on the current tokio runtime. Fails outside a runtime or with an
    /// invalid configuration.
    pub fn spawn(
        transport: impl Transport,
        config: DriverConfig,
    ) -> Result<BoardDriver, DriverError> {
        let handle = tokio::runtime::Handle::try_current().map_err(|_| DriverError::NoRuntime)?;
        BoardDriver::spawn_on(&handle, transport, config)
    }

    /// Starts the driver on the runtime behind `handle` (for synchronous callers: keep the
    /// runtime alive, e.g. a multi-thread runtime, while the driver runs).
    pub fn spawn_on(
        handle: &tokio::runtime::Handle,
        transport: impl Transport,
        config: DriverConfig,
    ) -> Result<BoardDriver, DriverError> {
        config.validate()?;
        let epoch = std::time::Instant::now();
        let shared = Arc::new(Shared {
            config,
            state: watch::Sender::new(ConnectionState::Connecting),
            samples: watch::Sender::new(None),
            command: watch::Sender::new(Command::VENT_ALL),
            acked: watch::Sender::new(None),
            last_poll_ns: AtomicU64::new(0),
            epoch,
            vented: Mutex::new(None),
            status_line: Mutex::new(Arc::from("connecting")),
            counters: Mutex::new(LinkCounters {
                ack_p50_s: f64::NAN,
                ack_p99_s: f64::NAN,
                ..LinkCounters::default()
            }),
            connecting_text: Arc::from("connecting to the board"),
            gone_text: Arc::from("the driver stopped"),
            stats: Mutex::new(StatsAcc::default()),
            capabilities: Mutex::new(None),
            refusal: Mutex::new(None),
            reset: watch::Sender::new(0),
        });
        let (shutdown, shutdown_rx) = watch::channel(false);
        let task = handle.spawn(run(Arc::new(transport), shared.clone(), shutdown_rx));
        Ok(BoardDriver {
            shared,
            shutdown,
            task: Some(task),
        })
    }

    /// A [`softworm_hal::PressureRig`] on this driver.
    pub fn rig(&self) -> DriverRig {
        DriverRig::new(self.shared.clone())
    }

    /// The connection state now.
    pub fn state(&self) -> ConnectionState {
        self.shared.state()
    }

    /// The statistics so far.
    pub fn stats(&self) -> DriverStats {
        self.shared.stats()
    }

    /// What the board reported in answer to `GetCapabilities` (protocol 1.1), from the
    /// current or last connection; `None` before the first handshake and for a 1.0 board
    /// (which cannot say: its limits are met as `over_limit` Acks).
    pub fn capabilities(&self) -> Option<Capabilities> {
        self.shared.capabilities()
    }

    /// Why the driver refused the board for good, if it did (a configuration beyond the
    /// board's capabilities).
    pub fn refusal(&self) -> Option<CapabilityError> {
        self.shared.refusal()
    }

    /// Asks the board for a protocol 1.1 `Reset`: the way out of a latched fault that
    /// `ClearFaults` cannot clear (firmware-proto/README.md, sections 6.8 and 6.10). The board
    /// vents everything and forgets its configuration; the driver sees it reset, reconnects,
    /// configures it again and resends the current command, as after a board reboot (so the
    /// caller should command what it wants first, e.g. vent all). Refused for a board that is
    /// not connected or speaks 1.0 (which has no reset: power-cycle it).
    pub fn reset_board(&self) -> Result<(), DriverError> {
        if !self.shared.state().is_connected() {
            return Err(DriverError::Failed(format!(
                "cannot reset the board while {}",
                self.shared.state()
            )));
        }
        match self.shared.stats().board_protocol {
            Some((1, minor)) if minor >= 1 => {
                self.shared.reset.send_modify(|n| *n += 1);
                Ok(())
            }
            other => Err(DriverError::Failed(format!(
                "the board speaks protocol {}, which has no Reset: power-cycle it",
                other.map_or("unknown".into(), |(a, b)| format!("{a}.{b}"))
            ))),
        }
    }

    /// Waits until the board is connected, at most `timeout`.
    pub async fn wait_connected(&self, timeout: Duration) -> Result<(), DriverError> {
        let mut rx = self.shared.state.subscribe();
        let r = tokio::time::timeout(timeout, async {
            loop {
                match &*rx.borrow_and_update() {
                    ConnectionState::Connected => return Ok(()),
                    ConnectionState::Stopped { reason } => {
                        return Err(match self.shared.refusal() {
                            Some(e) => DriverError::Refused(e),
                            None => DriverError::Failed(reason.to_string()),
                        });
                    }
                    _ => {}
                }
                if rx.changed().await.is_err() {
                    return Err(DriverError::Failed("driver task ended".into()));
                }
            }
        })
        .await;
        match r {
            Ok(r) => r,
            Err(_) => Err(DriverError::ConnectTimeout {
                seconds: timeout.as_secs_f64(),
                state: self.state().to_string(),
            }),
        }
    }

    /// Vents every channel (and closes the board's supply), then stops the task.
    pub async fn shutdown(mut self) {
        let _ = self.shutdown.send(true);
        if let Some(task) = self.task.take() {
            let _ = task.await;
        }
    }
}

impl Drop for BoardDriver {
    fn drop(&mut self) {
        let _ = self.shutdown.send(true);
        if let Some(task) = self.task.take() {
            task.abort();
            self.shared.set_state(ConnectionState::Stopped {
                reason: "the BoardDriver was dropped".into(),
            });
        }
    }
}

async fn run(
    transport: Arc<dyn Transport>,
    shared: Arc<Shared>,
    mut shutdown: watch::Receiver<bool>,
) {
    let desc = transport.describe();
    let mut seq: u16 = 0;
    let mut widen = Widen::default();
    let mut ever_connected = false;
    let mut last_open_error = String::new();
    let stop_reason = loop {
        if *shutdown.borrow() {
            break "shut down".to_owned();
        }
        let t = transport.clone();
        let opened = tokio::task::spawn_blocking(move || t.open())
            .await
            .unwrap_or_else(|e| Err(LinkError::Closed(format!("open task failed: {e}"))));
        match opened {
            Err(e) if !e.is_retryable() => {
                tracing::error!(link = %desc, "{e}");
                break e.to_string();
            }
            Err(e) => {
                let reason = e.to_string();
                if reason != last_open_error {
                    tracing::warn!(link = %desc, "{reason}; retrying every {:?}", shared.config.reconnect_period);
                    last_open_error = reason.clone();
                }
                if ever_connected || !matches!(*shared.state.borrow(), ConnectionState::Connecting)
                {
                    shared.set_state(ConnectionState::Disconnected {
                        reason: reason.into(),
                    });
                }
            }
            Ok(link) => {
                last_open_error.clear();
                tracing::debug!(link = %desc, "link open");
                let mut session =
                    Session::new(link, &shared, shutdown.clone(), seq, widen, ever_connected);
                let end = session.run().await;
                seq = session.seq;
                widen = session.widen;
                ever_connected |= session.connected_once;
                {
                    let mut acc = shared.acc();
                    let s = session.link.stats();
                    acc.closed_links.add(&s);
                    acc.current_link = LinkStats::default();
                    if session.connected_once {
                        acc.stats.disconnects += u64::from(!matches!(end, End::Shutdown));
                    }
                }
                match end {
                    End::Shutdown => break "shut down".to_owned(),
                    End::Refused(e) => {
                        let reason = e.to_string();
                        tracing::error!(link = %desc, "{reason}; the board is left vented");
                        *shared.refusal.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                        break reason;
                    }
                    End::Lost(reason) => {
                        tracing::warn!(link = %desc, "connection lost: {reason}");
                        shared.acked.send_replace(None);
                        shared.set_state(ConnectionState::Disconnected {
                            reason: reason.into(),
                        });
                    }
                }
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(shared.config.reconnect_period) => {}
            _ = shutdown.changed() => {}
        }
    };
    shared.acked.send_replace(None);
    shared.set_state(ConnectionState::Stopped {
        reason: stop_reason.into(),
    });
}

/// Unwraps the board's u16 sample counter and u32 µs clock across the whole driver life.
#[derive(Clone, Copy, Debug, Default)]
struct Widen {
    /// Last published sample: (seq, time_s, host instant).
    last: Option<(u32, f64, Instant)>,
    /// Within the current connection: last raw (seq, time), and the offsets that map the
    /// unwrapped board counters to the published ones.
    raw: Option<(u16, u32)>,
    seq: u32,
    time_us: u64,
    time_offset_s: f64,
}

impl Widen {
    /// Starts a new connection: the next sample is rebased onto the last published one.
    fn new_connection(&mut self) {
        self.raw = None;
    }

    /// Returns the widened (seq, time_s) and the number of samples lost before this one.
    fn push(&mut self, seq: u16, time_us: u32, now: Instant, rate_hz: f64) -> (u32, f64, u64) {
        let mut lost = 0;
        match self.raw {
            Some((s0, t0)) => {
                let ds = seq.wrapping_sub(s0);
                lost = u64::from(ds.saturating_sub(1));
                self.seq = self.seq.wrapping_add(u32::from(ds.max(1)));
                self.time_us += u64::from(time_us.wrapping_sub(t0));
            }
            None => match self.last {
                // First sample of a later connection: continue after the last published
                // one, estimating the gap from the host clock (the board may have reset).
                Some((s, t, at)) => {
                    let gap_s = now.saturating_duration_since(at).as_secs_f64();
                    let gap = ((gap_s * rate_hz).round() as u32).max(1);
                    self.seq = s.wrapping_add(gap);
                    lost = u64::from(gap - 1);
                    self.time_us = 0;
                    self.time_offset_s = t + gap_s - f64::from(time_us) * 1e-6;
                    self.time_us = u64::from(time_us);
                }
                None => {
                    self.seq = u32::from(seq);
                    self.time_us = u64::from(time_us);
                    self.time_offset_s = 0.0;
                }
            },
        }
        self.raw = Some((seq, time_us));
        let time_s = self.time_offset_s + self.time_us as f64 * 1e-6;
        let time_s = match self.last {
            Some((_, t, _)) => time_s.max(t),
            None => time_s,
        };
        self.last = Some((self.seq, time_s, now));
        (self.seq, time_s, lost)
    }
}

/// What a message is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Purpose {
    Heartbeat,
    Handshake,
    Command,
    Recovery,
}

struct Pending {
    msg: Message,
    purpose: Purpose,
    first_sent: Instant,
    last_sent: Instant,
    retries: u8,
}

/// The board-level form of a command: what the driver last got acknowledged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Wire {
    vent_all: bool,
    /// Board channels to vent.
    vent_mask: u8,
    /// Board channel set-points; `None` for vented and unmapped channels.
    setpoints: [Option<Pressure>; BOARD_CHANNELS],
}

impl Wire {
    fn from_command(cmd: &Command, config: &DriverConfig) -> Wire {
        let mut w = Wire {
            vent_all: true,
            vent_mask: 0,
            setpoints: [None; BOARD_CHANNELS],
        };
        for (i, c) in config.channels.iter().enumerate() {
            let b = usize::from(c.board_channel);
            if cmd.vented(i) {
                w.vent_mask |= 1 << b;
            } else {
                w.vent_all = false;
                // DriverRig::send has rejected NaN and set-points above the limit; clamp once
                // more so that nothing above the limit can ever reach the wire.
                let pa = cmd.setpoint_pa[i].clamp(0.0, c.max_pressure_pa);
                w.setpoints[b] = Some(Pressure::from_pa_f64(pa).unwrap_or(Pressure::ZERO));
            }
        }
        w
    }

    /// The logical command this board state means (what the board acknowledged).
    fn to_command(self, config: &DriverConfig) -> Command {
        let mut c = Command::VENT_ALL;
        if self.vent_all {
            return c;
        }
        for (i, ch) in config.channels.iter().enumerate() {
            let b = usize::from(ch.board_channel);
            if self.vent_mask & (1 << b) != 0 {
                continue;
            }
            if let Some(p) = self.setpoints[b] {
                c.vent_mask &= !(1 << i);
                c.setpoint_pa[i] = p.to_pa_f64().unwrap_or(0.0);
            }
        }
        c
    }

    /// The messages (without seq) that take the board from `applied` to `self`.
    fn messages(
        &self,
        applied: Option<&Wire>,
        serial: bool,
        mut seq: impl FnMut() -> u16,
    ) -> Vec<Message> {
        let mut out = Vec::new();
        if self.vent_all {
            if applied.is_none_or(|a| !a.vent_all) {
                out.push(Message::Vent(Vent {
                    seq: seq(),
                    mask: VENT_ALL,
                }));
            }
            return out;
        }
        let applied_vented = applied.map_or(0, |a| if a.vent_all { 0xFF } else { a.vent_mask });
        if self.vent_mask != 0 && (applied.is_none() || self.vent_mask & !applied_vented != 0) {
            out.push(Message::Vent(Vent {
                seq: seq(),
                mask: self.vent_mask,
            }));
        }
        let changed = |b: usize| {
            self.setpoints[b].is_some()
                && applied.is_none_or(|a| a.vent_all || a.setpoints[b] != self.setpoints[b])
        };
        if serial {
            if (0..BOARD_CHANNELS).any(changed) {
                out.push(Message::SetPressures(SetPressures {
                    seq: seq(),
                    setpoints: self.setpoints.map(|s| s.unwrap_or(Pressure::NONE)),
                }));
            }
        } else {
            for b in (0..BOARD_CHANNELS).filter(|&b| changed(b)) {
                if let Some(p) = self.setpoints[b] {
                    out.push(Message::SetPressure(SetPressure {
                        seq: seq(),
                        channel: b as u8,
                        setpoint: p,
                    }));
                }
            }
        }
        out
    }
}

enum End {
    Shutdown,
    Lost(String),
    /// The board cannot do what the configuration asks: stop for good.
    Refused(CapabilityError),
}

enum Wake {
    Shutdown,
    Rx(Result<Message, LinkError>),
    Timer,
    Command,
    Reset,
}

struct Session<'a> {
    link: Box<dyn Link>,
    shared: &'a Shared,
    shutdown: watch::Receiver<bool>,
    cmd_rx: watch::Receiver<Command>,
    reset_rx: watch::Receiver<u64>,
    seq: u16,
    widen: Widen,
    reconnecting: bool,
    connected: bool,
    connected_once: bool,
    pending: VecDeque<Pending>,
    next_heartbeat: Instant,
    heartbeat_counter: u16,
    heartbeats_unacked: u8,
    /// When the board last acknowledged anything.
    last_ack: Instant,
    last_rx: Instant,
    version: Option<softworm_firmware_proto::Version>,
    /// The capability messages received in this session.
    caps_board: Option<BoardCapabilities>,
    caps_channels: Vec<ChannelCapabilities>,
    /// The board's latest `Status` flags in this session.
    status: Option<StatusFlags>,
    /// The command state the board has acknowledged.
    applied: Option<Wire>,
    /// The command being sent: its wire form, whether any part was rejected.
    inflight: Option<(Wire, bool)>,
    cmd_dirty: bool,
    recovering: bool,
    /// The controller stopped polling: the board was vented and heartbeats are withheld.
    stale: bool,
    next_liveness_check: Instant,
}

impl<'a> Session<'a> {
    fn new(
        link: Box<dyn Link>,
        shared: &'a Shared,
        shutdown: watch::Receiver<bool>,
        seq: u16,
        mut widen: Widen,
        reconnecting: bool,
    ) -> Session<'a> {
        widen.new_connection();
        let now = Instant::now();
        Session {
            link,
            shared,
            shutdown,
            cmd_rx: shared.command.subscribe(),
            reset_rx: {
                let mut rx = shared.reset.subscribe();
                // Requests made before this connection are not for it.
                rx.mark_unchanged();
                rx
            },
            seq,
            widen,
            reconnecting,
            connected: false,
            connected_once: false,
            pending: VecDeque::new(),
            next_heartbeat: now,
            heartbeat_counter: 0,
            heartbeats_unacked: 0,
            last_ack: Instant::now(),
            last_rx: now,
            version: None,
            caps_board: None,
            caps_channels: Vec::new(),
            status: None,
            applied: None,
            inflight: None,
            cmd_dirty: true,
            recovering: false,
            stale: false,
            next_liveness_check: now,
        }
    }

    fn next_seq(&mut self) -> u16 {
        let s = self.seq;
        self.seq = self.seq.wrapping_add(1);
        s
    }

    fn send_new(&mut self, msg: Message, purpose: Purpose) -> Result<(), End> {
        self.link.send(&msg).map_err(|e| End::Lost(e.to_string()))?;
        let now = Instant::now();
        self.pending.push_back(Pending {
            msg,
            purpose,
            first_sent: now,
            last_sent: now,
            retries: 0,
        });
        let mut acc = self.shared.acc();
        acc.stats.messages_sent += 1;
        if purpose == Purpose::Heartbeat {
            acc.stats.heartbeats_sent += 1;
        }
        Ok(())
    }

    async fn run(&mut self) -> End {
        match self.run_inner().await {
            Ok(()) => End::Shutdown,
            Err(e) => e,
        }
    }

    async fn run_inner(&mut self) -> Result<(), End> {
        self.handshake().await?;
        self.connected = true;
        self.connected_once = true;
        {
            let mut acc = self.shared.acc();
            acc.stats.connects += 1;
            if self.reconnecting {
                acc.stats.reconnects += 1;
            }
        }
        tracing::info!(link = %self.link.describe(), "board connected");
        self.shared.set_state(ConnectionState::Connected);
        self.cmd_dirty = true;
        loop {
            match self.step().await {
                Ok(_) => {}
                Err(End::Shutdown) => return self.vent_and_stop().await,
                Err(lost) => return Err(lost),
            }
            self.after_event()?;
        }
    }

    /// Sends the command or recovery messages that are due after an event.
    fn after_event(&mut self) -> Result<(), End> {
        if self.recovering || !self.connected {
            return Ok(());
        }
        if self.cmd_dirty && self.inflight.is_none() {
            self.cmd_dirty = false;
            let cmd = *self.cmd_rx.borrow_and_update();
            let wire = Wire::from_command(&cmd, &self.shared.config);
            let serial = self.link.kind().carries_set_pressures();
            let mut seq = self.seq;
            let msgs = wire.messages(self.applied.as_ref(), serial, || {
                let s = seq;
                seq = seq.wrapping_add(1);
                s
            });
            self.seq = seq;
            if msgs.is_empty() {
                return Ok(());
            }
            self.inflight = Some((wire, false));
            for m in msgs {
                self.send_new(m, Purpose::Command)?;
            }
        }
        Ok(())
    }

    async fn vent_and_stop(&mut self) -> Result<(), End> {
        let seq = self.next_seq();
        let _ = self.send_new(
            Message::Vent(Vent {
                seq,
                mask: VENT_ALL,
            }),
            Purpose::Recovery,
        );
        let wait = self.shared.config.ack_timeout * (u32::from(self.shared.config.ack_retries) + 1);
        let _ = tokio::time::timeout(wait, async {
            while self.pending.iter().any(|p| p.msg.seq() == seq) {
                if let Err(End::Lost(_)) = self.step_inner(false).await {
                    break;
                }
            }
        })
        .await;
        Ok(())
    }

    async fn transact(&mut self, msg: Message) -> Result<AckStatus, End> {
        let seq = msg.seq();
        self.send_new(msg, Purpose::Handshake)?;
        loop {
            if let Some((acked, status)) = self.step().await?
                && acked == seq
            {
                return Ok(status);
            }
        }
    }

    async fn handshake(&mut self) -> Result<(), End> {
        let cfg = &self.shared.config;
        let seq = self.next_seq();
        let status = self
            .transact(Message::GetVersion(GetVersion { seq }))
            .await?;
        if !status.is_ok() {
            return Err(End::Lost(format!(
                "board answered GetVersion with {status:?}"
            )));
        }
        let deadline = Instant::now() + cfg.ack_timeout * (u32::from(cfg.ack_retries) + 1);
        while self.version.is_none_or(|v| v.seq != seq) {
            if Instant::now() >= deadline {
                return Err(End::Lost(
                    "board acknowledged GetVersion but sent no Version".into(),
                ));
            }
            tokio::select! {
                r = self.step() => { r?; }
                _ = tokio::time::sleep_until(deadline) => {}
            }
        }
        let v = self.version.expect("checked above");
        self.shared.acc().stats.board_version = Some((
            v.firmware_major,
            v.firmware_minor,
            v.firmware_patch,
            v.channels,
        ));
        if v.protocol_major != PROTOCOL_VERSION_MAJOR {
            return Err(End::Lost(format!(
                "board speaks protocol {}.{}, this host {PROTOCOL_VERSION_MAJOR}.x: update the \
                 firmware or the host; the board is left vented",
                v.protocol_major, v.protocol_minor
            )));
        }
        self.shared.acc().stats.board_protocol = Some((v.protocol_major, v.protocol_minor));
        let channels = self.shared.config.channels.clone();
        self.shared
            .config
            .check_channel_count(v.channels)
            .map_err(End::Refused)?;
        self.negotiate(v).await?;
        if self.reconnecting {
            let flags = self.board_status().await?;
            let kept = flags.is_some_and(|f| !f.contains(StatusFlags::UNCONFIGURED));
            let tripped = flags.is_some_and(|f| f.contains(StatusFlags::WATCHDOG_TRIPPED));
            if kept {
                tracing::info!("board kept its configuration: resuming without Configure");
                self.shared.acc().stats.resumes += 1;
            } else {
                self.configure_channels(&channels).await?;
            }
            // A board that vented while the link was down (its watchdog, or a reset) is not
            // re-pressurised behind the controller's back: it is told, and "vent" holds.
            let pressurised = {
                let c = self.shared.command.borrow();
                (0..channels.len()).any(|i| !c.vented(i))
            };
            if (tripped || !kept) && pressurised {
                if tripped {
                    self.shared.acc().stats.watchdog_trips += 1;
                }
                self.shared.note_vented(
                    if kept {
                        "the board's watchdog tripped while the link was down: it vented \
                         everything"
                    } else {
                        "the board reset while the link was down: it vented everything"
                    }
                    .into(),
                );
                self.shared.command.send_replace(Command::VENT_ALL);
            }
        } else {
            self.configure_channels(&channels).await?;
        }
        let seq = self.next_seq();
        let status = self
            .transact(Message::ClearFaults(ClearFaults { seq }))
            .await?;
        if !status.is_ok() {
            tracing::warn!("board answered ClearFaults with {status:?}");
        }
        Ok(())
    }

    /// On a 1.1 board: reads the capabilities, refuses a configuration beyond them and, on a
    /// CAN link to a board with the check, switches the link to the checked form (the next
    /// host frame, checked, switches the board). On a 1.0 board: nothing to read, and a
    /// warning when the link is SLCAN (no check at all on the ASCII side).
    async fn negotiate(&mut self, v: softworm_firmware_proto::Version) -> Result<(), End> {
        self.link.set_can_check(false);
        self.shared.acc().stats.can_check = false;
        if v.protocol_minor < 1 {
            self.shared.set_capabilities(None);
            if self.link.unprotected_without_check() {
                tracing::warn!(
                    link = %self.link.describe(),
                    "the board speaks protocol 1.{}: no CAN check, so SLCAN is unprotected \
                     (a corrupted hex digit becomes a wrong set-point or reading); update the \
                     firmware to 1.1",
                    v.protocol_minor
                );
            }
            return Ok(());
        }
        let cfg = &self.shared.config;
        let seq = self.next_seq();
        self.caps_board = None;
        self.caps_channels.clear();
        let status = self
            .transact(Message::GetCapabilities(GetCapabilities { seq }))
            .await?;
        if !status.is_ok() {
            return Err(End::Lost(format!(
                "board (protocol 1.{}) answered GetCapabilities with {status:?}",
                v.protocol_minor
            )));
        }
        let deadline = Instant::now() + cfg.ack_timeout * (u32::from(cfg.ack_retries) + 1);
        let complete = |s: &Self| {
            s.caps_board.is_some_and(|b| b.seq == seq)
                && s.caps_channels.iter().filter(|c| c.seq == seq).count()
                    >= usize::from(v.channels)
        };
        while !complete(self) {
            if Instant::now() >= deadline {
                return Err(End::Lost(
                    "board acknowledged GetCapabilities but its answer did not arrive".into(),
                ));
            }
            tokio::select! {
                r = self.step() => { r?; }
                _ = tokio::time::sleep_until(deadline) => {}
            }
        }
        let board = self.caps_board.expect("checked above");
        let chans: Vec<_> = self
            .caps_channels
            .iter()
            .filter(|c| c.seq == seq)
            .copied()
            .collect();
        let caps = Capabilities::from_messages(&board, &chans);
        self.shared.set_capabilities(Some(caps.clone()));
        self.shared
            .config
            .check_capabilities(&caps)
            .map_err(End::Refused)?;
        if caps.can_check && self.link.set_can_check(true) {
            // The first checked frame is a GetStatus, and nothing follows until its (checked)
            // Ack: a board still plain accepts plain frames, and a flipped identifier bit can
            // make a checked frame a plain one of another kind; a corrupted GetStatus is
            // harmless whatever it becomes (README section 5.7).
            let seq = self.next_seq();
            let status = self.transact(Message::GetStatus(GetStatus { seq })).await?;
            if !status.is_ok() {
                return Err(End::Lost(format!(
                    "board answered the first checked frame (GetStatus) with {status:?}"
                )));
            }
            self.shared.acc().stats.can_check = true;
            tracing::debug!(link = %self.link.describe(), "checked CAN form on");
        }
        Ok(())
    }

    /// Asks `GetStatus` and waits for the `Status`: its flags (`UNCONFIGURED` clear: the board
    /// has not reset since it was configured), `None` if it did not say.
    async fn board_status(&mut self) -> Result<Option<StatusFlags>, End> {
        self.status = None;
        let seq = self.next_seq();
        let status = self.transact(Message::GetStatus(GetStatus { seq })).await?;
        if !status.is_ok() {
            return Ok(None);
        }
        let cfg = &self.shared.config;
        let deadline = Instant::now() + cfg.ack_timeout * (u32::from(cfg.ack_retries) + 1);
        while self.status.is_none() {
            if Instant::now() >= deadline {
                return Ok(None);
            }
            tokio::select! {
                r = self.step() => { r?; }
                _ = tokio::time::sleep_until(deadline) => {}
            }
        }
        Ok(self.status)
    }

    /// `Configure` for every mapped channel (each vents its channel).
    async fn configure_channels(&mut self, channels: &[ChannelConfig]) -> Result<(), End> {
        let rate = self.shared.config.sample_rate_hz;
        for (i, c) in channels.iter().enumerate() {
            let seq = self.next_seq();
            let msg = Message::Configure(Configure {
                seq,
                channel: c.board_channel,
                mode: ChannelMode::Regulator,
                max_pressure: Pressure::from_pa_f64(c.max_pressure_pa).unwrap_or(Pressure::ZERO),
                sample_rate_hz: rate,
            });
            let status = self.transact(msg).await?;
            if !status.is_ok() {
                return Err(End::Lost(format!(
                    "board refused Configure of board channel {} (logical {i}, regulator, max {} Pa, \
                     {rate} Hz) with {status:?}: check the limit and sample rate against the board",
                    c.board_channel, c.max_pressure_pa
                )));
            }
        }
        // Configure vents the channel: that much the board is known to have.
        self.shared.acked.send_replace(Some(Command::VENT_ALL));
        Ok(())
    }

    fn next_deadline(&self) -> Instant {
        let cfg = &self.shared.config;
        let mut d = self.next_heartbeat.min(self.last_rx + cfg.silence_timeout);
        if cfg.liveness_timeout.is_some() {
            d = d.min(self.next_liveness_check);
        }
        for p in &self.pending {
            if p.purpose != Purpose::Heartbeat {
                d = d.min(p.last_sent + cfg.ack_timeout);
            }
        }
        d
    }

    /// Waits for one event and handles it; returns `(seq, status)` of an Ack that matched.
    async fn step(&mut self) -> Result<Option<(u16, AckStatus)>, End> {
        self.step_inner(true).await
    }

    async fn step_inner(&mut self, watch_shutdown: bool) -> Result<Option<(u16, AckStatus)>, End> {
        let deadline = self.next_deadline();
        let want_cmd = self.connected && !self.cmd_dirty;
        let wake = {
            let link = &mut self.link;
            tokio::select! {
                biased;
                r = self.shutdown.changed(), if watch_shutdown => {
                    if r.is_err() || *self.shutdown.borrow() { Wake::Shutdown } else { Wake::Timer }
                }
                r = std::future::poll_fn(|cx| link.poll_recv(cx)) => Wake::Rx(r),
                _ = tokio::time::sleep_until(deadline) => Wake::Timer,
                r = self.reset_rx.changed(), if self.connected => {
                    if r.is_err() { Wake::Shutdown } else { Wake::Reset }
                }
                r = self.cmd_rx.changed(), if want_cmd => {
                    if r.is_err() { Wake::Shutdown } else { Wake::Command }
                }
            }
        };
        let result = match wake {
            Wake::Shutdown => Err(End::Shutdown),
            Wake::Reset => {
                self.reset_rx.mark_unchanged();
                tracing::warn!("resetting the board on request");
                self.shared.acc().stats.resets += 1;
                let seq = self.next_seq();
                self.send_new(
                    Message::Reset(Reset {
                        seq,
                        key: RESET_KEY,
                    }),
                    Purpose::Recovery,
                )
                .map(|()| None)
            }
            Wake::Command => {
                self.cmd_dirty = true;
                Ok(None)
            }
            Wake::Timer => self.on_timer().map(|()| None),
            Wake::Rx(Err(e)) => Err(End::Lost(e.to_string())),
            Wake::Rx(Ok(m)) => {
                self.last_rx = Instant::now();
                self.on_message(m)
            }
        };
        self.shared.acc().current_link = self.link.stats();
        result
    }

    fn on_timer(&mut self) -> Result<(), End> {
        let now = Instant::now();
        let cfg = &self.shared.config;
        if now >= self.last_rx + cfg.silence_timeout {
            return Err(End::Lost(format!(
                "no frame from the board for {} ms",
                now.duration_since(self.last_rx).as_millis()
            )));
        }
        if let Some(t) = cfg.liveness_timeout
            && now >= self.next_liveness_check
        {
            self.next_liveness_check = now + (t / 4).min(Duration::from_millis(25));
            self.check_liveness(t)?;
        }
        let cfg = &self.shared.config;
        let (ack_timeout, retries) = (cfg.ack_timeout, cfg.ack_retries);
        let mut resend = Vec::new();
        let mut given_up = Vec::new();
        for p in self.pending.iter_mut() {
            if p.purpose == Purpose::Heartbeat || now < p.last_sent + ack_timeout {
                continue;
            }
            if p.retries >= retries && p.purpose == Purpose::Command {
                // The board is still talking (the silence check above passed): the link is
                // lossy, not lost. Forget this message, assume nothing about what the board
                // has applied, and send the newest command again.
                self.shared.acc().stats.ack_failures += 1;
                given_up.push(p.msg.seq());
                continue;
            }
            if p.retries >= retries {
                self.shared.acc().stats.ack_failures += 1;
                return Err(End::Lost(format!(
                    "board did not acknowledge {:?} seq {} after {} transmissions ({} ms)",
                    p.msg.msg_type(),
                    p.msg.seq(),
                    u32::from(p.retries) + 1,
                    now.duration_since(p.first_sent).as_millis()
                )));
            }
            p.retries += 1;
            p.last_sent = now;
            resend.push(p.msg);
        }
        if !given_up.is_empty() {
            self.pending
                .retain(|p| !(p.purpose == Purpose::Command && given_up.contains(&p.msg.seq())));
            if !self.pending.iter().any(|p| p.purpose == Purpose::Command) {
                self.inflight = None;
                self.applied = None;
                self.cmd_dirty = true;
            }
        }
        for m in resend {
            tracing::debug!("resending {:?} seq {}", m.msg_type(), m.seq());
            self.link.send(&m).map_err(|e| End::Lost(e.to_string()))?;
            self.shared.acc().stats.retries += 1;
        }
        if now >= self.next_heartbeat {
            self.shared.refresh_counters();
        }
        // A stalled or dead controller gets no heartbeat: the board's watchdog must see the
        // host as silent.
        if now >= self.next_heartbeat && !self.stale {
            let before = self.pending.len();
            self.pending.retain(|p| p.purpose != Purpose::Heartbeat);
            if self.pending.len() < before {
                self.heartbeats_unacked += 1;
                self.shared.acc().stats.heartbeats_missed += 1;
                // Any valid host message feeds the board's watchdog, so unanswered heartbeats
                // matter only when nothing at all is being acknowledged.
                if self.heartbeats_unacked >= 3
                    && now.duration_since(self.last_ack) > 3 * self.shared.config.heartbeat_period
                {
                    return Err(End::Lost(
                        "three heartbeat periods without any Ack from the board".into(),
                    ));
                }
            }
            let seq = self.next_seq();
            let counter = self.heartbeat_counter;
            self.heartbeat_counter = counter.wrapping_add(1);
            self.send_new(
                Message::Heartbeat(Heartbeat { seq, counter }),
                Purpose::Heartbeat,
            )?;
            self.next_heartbeat = now + self.shared.config.heartbeat_period;
        }
        Ok(())
    }

    /// Whether the controller still polls; if it stopped, vents the board at once and
    /// withholds heartbeats until it polls again (the rig then reports the vent).
    fn check_liveness(&mut self, timeout: Duration) -> Result<(), End> {
        // Armed by the first poll: before, no controller has taken the board yet.
        if self.shared.last_poll_ns.load(Ordering::Relaxed) == 0 || !self.connected {
            return Ok(());
        }
        let silent = self.shared.controller_silent_for();
        if silent < timeout {
            if self.stale {
                self.stale = false;
                tracing::info!("the controller polls again: heartbeats resumed");
            }
            return Ok(());
        }
        if self.stale {
            return Ok(());
        }
        self.stale = true;
        let why = format!(
            "the driver vented the board: the controller had not polled for {} ms (liveness \
             timeout {} ms)",
            silent.as_millis(),
            timeout.as_millis()
        );
        tracing::error!("{why}; heartbeats withheld until it polls again");
        self.shared.acc().stats.liveness_vents += 1;
        self.shared.note_vented(why);
        // Held until the controller says otherwise: nothing of before comes back by itself.
        self.shared.command.send_replace(Command::VENT_ALL);
        let seq = self.next_seq();
        self.send_new(
            Message::Vent(Vent {
                seq,
                mask: VENT_ALL,
            }),
            Purpose::Recovery,
        )
    }

    fn on_message(&mut self, m: Message) -> Result<Option<(u16, AckStatus)>, End> {
        match m {
            Message::Ack(a) => {
                let Some(i) = self
                    .pending
                    .iter()
                    .position(|p| p.msg.seq() == a.seq && p.msg.msg_type().code() == a.acked_type)
                else {
                    self.shared.acc().stats.stray_acks += 1;
                    return Ok(None);
                };
                let p = self.pending.remove(i).expect("index from position");
                self.last_ack = Instant::now();
                {
                    let mut acc = self.shared.acc();
                    acc.latency.record(p.first_sent.elapsed());
                    acc.stats.acks += 1;
                    if !a.status.is_ok() {
                        acc.stats.rejections += 1;
                        acc.stats.last_rejection = Some(format!(
                            "{:?} seq {} answered {:?}",
                            p.msg.msg_type(),
                            a.seq,
                            a.status
                        ));
                    }
                }
                if !a.status.is_ok() {
                    tracing::warn!(
                        "board rejected {:?} seq {}: {:?}",
                        p.msg.msg_type(),
                        a.seq,
                        a.status
                    );
                }
                match p.purpose {
                    Purpose::Heartbeat => self.heartbeats_unacked = 0,
                    Purpose::Command => {
                        if let Some((_, rejected)) = &mut self.inflight {
                            *rejected |= !a.status.is_ok();
                        }
                        if !self.pending.iter().any(|p| p.purpose == Purpose::Command)
                            && let Some((wire, rejected)) = self.inflight.take()
                        {
                            self.applied = if rejected { None } else { Some(wire) };
                            if !rejected {
                                self.shared
                                    .acked
                                    .send_replace(Some(wire.to_command(&self.shared.config)));
                            }
                        }
                    }
                    Purpose::Recovery => {
                        if matches!(p.msg, Message::Vent(_)) && a.status.is_ok() {
                            self.shared.acked.send_replace(Some(Command::VENT_ALL));
                        }
                        if matches!(p.msg, Message::ClearFaults(_)) {
                            self.recovering = false;
                            self.applied = None;
                            self.cmd_dirty = true;
                        }
                    }
                    Purpose::Handshake => {}
                }
                Ok(Some((a.seq, a.status)))
            }
            Message::Version(v) => {
                self.version = Some(v);
                Ok(None)
            }
            Message::BoardCapabilities(b) => {
                self.caps_board = Some(b);
                Ok(None)
            }
            Message::ChannelCapabilities(c) => {
                self.caps_channels.retain(|x| x.channel != c.channel);
                self.caps_channels.push(c);
                Ok(None)
            }
            Message::Status(s) => {
                self.status = Some(s.flags);
                self.shared.acc().stats.board_status = Some(s.flags);
                if self.connected && s.flags.contains(StatusFlags::UNCONFIGURED) {
                    return Err(End::Lost(
                        "the board reset (it reports UNCONFIGURED)".into(),
                    ));
                }
                if self.connected
                    && s.flags.contains(StatusFlags::WATCHDOG_TRIPPED)
                    && !self.recovering
                    && !self.stale
                {
                    tracing::warn!(
                        "board watchdog tripped while connected: it vented everything; clearing \
                         it (the set-points stay vented until the controller sends new ones)"
                    );
                    self.shared.acc().stats.watchdog_trips += 1;
                    self.shared.note_vented(
                        "the board's watchdog tripped: it vented everything (the host was silent \
                         for its 300 ms watchdog)"
                            .into(),
                    );
                    self.shared.command.send_replace(Command::VENT_ALL);
                    self.recovering = true;
                    let seq = self.next_seq();
                    self.send_new(Message::ClearFaults(ClearFaults { seq }), Purpose::Recovery)?;
                }
                Ok(None)
            }
            Message::Sample(s) => {
                self.publish(&s);
                Ok(None)
            }
            // Host messages never reach here (the links drop them).
            _ => Ok(None),
        }
    }

    fn publish(&mut self, s: &WireSample) {
        let rate = f64::from(self.shared.config.sample_rate_hz);
        let (seq, time_s, lost) = self
            .widen
            .push(s.seq, s.board_time_us, Instant::now(), rate);
        let mut out = Sample {
            time_s,
            seq,
            pressure_pa: [None; softworm_hal::MAX_CHANNELS],
            supply_pa: s.supply.to_pa_f64(),
            tip_contact: s.flags.tip_contact(),
            // Protocol 1.1 has no tether encoder channel.
            travel_m: None,
        };
        for (i, c) in self.shared.config.channels.iter().enumerate() {
            out.pressure_pa[i] = s.pressures[usize::from(c.board_channel)].to_pa_f64();
        }
        self.shared.samples.send_replace(Some(out));
        let mut acc = self.shared.acc();
        acc.stats.samples_received += 1;
        acc.stats.samples_lost += lost;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> DriverConfig {
        DriverConfig::new(vec![
            ChannelConfig {
                board_channel: 2,
                max_pressure_pa: 100e3,
            },
            ChannelConfig {
                board_channel: 0,
                max_pressure_pa: 50e3,
            },
        ])
    }

    fn seqs() -> impl FnMut() -> u16 {
        let mut s = 0;
        move || {
            s += 1;
            s
        }
    }

    #[test]
    fn validate_names_the_field() {
        assert!(cfg().validate().is_ok());
        let mut c = cfg();
        c.channels[1].board_channel = 2;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("channels[1].board_channel"), "{e}");
        let e = DriverConfig::uniform(2, 1e9)
            .validate()
            .unwrap_err()
            .to_string();
        assert!(e.contains("max_pressure_pa"), "{e}");
    }

    #[test]
    fn command_mapping_serial_and_can() {
        let c = cfg();
        let mut cmd = Command::VENT_ALL;
        let w = Wire::from_command(&cmd, &c);
        assert!(w.vent_all);
        let m = w.messages(None, true, seqs());
        assert!(matches!(m[..], [Message::Vent(Vent { mask: 0xFF, .. })]));
        assert!(w.messages(Some(&w), true, seqs()).is_empty());

        cmd.vent_mask = 0b10; // logical 1 (board 0) vented, logical 0 (board 2) at 30 kPa
        cmd.setpoint_pa[0] = 30_004.0;
        let w2 = Wire::from_command(&cmd, &c);
        let m = w2.messages(Some(&w), true, seqs());
        assert_eq!(m.len(), 1, "{m:?}"); // board 0 already vented
        let Message::SetPressures(sp) = m[0] else {
            panic!("{m:?}")
        };
        assert_eq!(
            sp.setpoints,
            [
                Pressure::NONE,
                Pressure::NONE,
                Pressure::from_pa(30_000),
                Pressure::NONE
            ]
        );
        let m = w2.messages(None, false, seqs());
        assert!(
            matches!(
                m[..],
                [
                    Message::Vent(Vent { mask: 0b1, .. }),
                    Message::SetPressure(SetPressure { channel: 2, .. })
                ]
            ),
            "{m:?}"
        );
        // Clamped to the limit even if a caller bypassed DriverRig::send.
        cmd.setpoint_pa[0] = 1e6;
        let w3 = Wire::from_command(&cmd, &c);
        assert_eq!(w3.setpoints[2], Some(Pressure::from_pa(100_000)));
    }

    #[test]
    fn widening_wraps_and_rebases() {
        let t0 = Instant::now();
        let mut w = Widen::default();
        assert_eq!(
            w.push(65_535, u32::MAX - 500, t0, 100.0),
            (65_535, f64::from(u32::MAX - 500) * 1e-6, 0)
        );
        let (s, t, lost) = w.push(1, 9_499, t0, 100.0);
        assert_eq!((s, lost), (65_537, 1));
        assert!((t - (f64::from(u32::MAX - 500) + 10_000.0) * 1e-6).abs() < 1e-9);
        w.new_connection();
        let (s2, t2, _) = w.push(0, 0, t0 + Duration::from_millis(500), 100.0);
        assert_eq!(s2, 65_537 + 50);
        assert!(t2 >= t + 0.49, "{t2} {t}");
    }
}
