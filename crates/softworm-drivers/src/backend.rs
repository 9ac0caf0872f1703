//! [`BoardBackend`]: a valve board behind its driver as a [`RigBackend`], so the runtime
//! brings it up on configure and takes it down on cleanup. The driver's tokio runtime lives
//! here, not in the caller.

use crate::driver::{BoardDriver, ConnectionState, DriverConfig};
use crate::link::Transport;
use crate::rig::DriverRig;
use softworm_hal::{Command, EmergencyVent, LinkInfo, PressureRig, RigBackend, RigError, Sample};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Run on every I/O thread the driver starts (e.g. to give it real-time priority).
pub type ThreadStart = std::sync::Arc<dyn Fn() + Send + Sync>;

/// Makes a fresh transport for each connection.
pub type TransportFactory = Box<dyn Fn() -> Box<dyn Transport> + Send>;

/// A board behind a [`BoardDriver`] on a runtime of its own.
pub struct BoardBackend {
    make: TransportFactory,
    config: DriverConfig,
    connect_timeout: Duration,
    rt: Option<tokio::runtime::Runtime>,
    driver: Option<BoardDriver>,
    describe: String,
    thread_start: Option<ThreadStart>,
}

impl BoardBackend {
    /// A backend that connects through `make()` with `config`, waiting at most
    /// `connect_timeout` for the board to answer.
    pub fn new(make: TransportFactory, config: DriverConfig, connect_timeout: Duration) -> Self {
        let describe = make().describe();
        BoardBackend {
            make,
            config,
            connect_timeout,
            rt: None,
            driver: None,
            describe,
            thread_start: None,
        }
    }

    /// Runs `f` at the start of each of the driver's threads (the heartbeat and the reader
    /// must keep going when other work loads the machine: give them real-time priority).
    pub fn on_thread_start(mut self, f: ThreadStart) -> Self {
        self.thread_start = Some(f);
        self
    }
}

impl RigBackend for BoardBackend {
    fn connect(&mut self) -> Result<Box<dyn PressureRig + Send>, RigError> {
        self.disconnect();
        if self.rt.is_none() {
            let mut b = tokio::runtime::Builder::new_multi_thread();
            b.worker_threads(1)
                .thread_name("softworm-driver")
                .enable_all();
            if let Some(f) = self.thread_start.clone() {
                b.on_thread_start(move || f());
            }
            self.rt = Some(b.build().map_err(|e| {
                RigError::Disconnected(format!("cannot start the I/O runtime: {e}").into())
            })?);
        }
        let rt = self.rt.as_ref().expect("just made");
        let driver = BoardDriver::spawn_on(rt.handle(), (self.make)(), self.config.clone())
            .map_err(|e| RigError::Rejected(e.to_string().into()))?;
        let t0 = Instant::now();
        loop {
            match driver.state() {
                ConnectionState::Connected => break,
                ConnectionState::Stopped { reason } => {
                    return Err(RigError::Rejected(
                        format!("{}: {reason}", self.describe).into(),
                    ));
                }
                s if t0.elapsed() > self.connect_timeout => {
                    rt.block_on(driver.shutdown());
                    return Err(RigError::Disconnected(
                        format!(
                            "no board answered on {} within {:.0} s ({s}); check that the \
                             transport matches the board (serial frames or SLCAN) and that it \
                             is powered and connected",
                            self.describe,
                            self.connect_timeout.as_secs_f64()
                        )
                        .into(),
                    ));
                }
                _ => std::thread::sleep(Duration::from_millis(10)),
            }
        }
        let rig = driver.rig();
        let protocol = driver
            .stats()
            .board_protocol
            .map_or("?".to_string(), |(a, b)| format!("{a}.{b}"));
        let capabilities = driver.capabilities().map(|c| {
            let limits: Vec<String> = c
                .channels
                .iter()
                .map(|ch| format!("{:.0}", ch.max_pressure_pa / 1e3))
                .collect();
            format!(
                "hardware limits {} kPa, up to {} Hz, vacuum {:.0} kPa",
                limits.join("/"),
                c.max_sample_rate_hz,
                c.vacuum_limit_pa / 1e3
            )
        });
        self.driver = Some(driver);
        let detail = format!(
            "{}, protocol {protocol}, {}",
            self.describe,
            capabilities.unwrap_or_else(|| "capabilities not reported (protocol 1.0)".into())
        );
        Ok(Box::new(BoardRig {
            rig,
            describe: self.describe.clone(),
            detail: Arc::from(detail),
        }))
    }

    fn disconnect(&mut self) {
        if let (Some(d), Some(rt)) = (self.driver.take(), &self.rt) {
            rt.block_on(d.shutdown());
        }
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }
}

impl Drop for BoardBackend {
    fn drop(&mut self) {
        self.disconnect();
    }
}

/// The driver's rig with its link statistics for diagnostics.
struct BoardRig {
    rig: DriverRig,
    describe: String,
    /// The link and what a 1.1 board reported about itself, in words.
    detail: Arc<str>,
}

impl PressureRig for BoardRig {
    fn channels(&self) -> usize {
        self.rig.channels()
    }

    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        self.rig.send(cmd)
    }

    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        self.rig.poll()
    }

    fn acknowledged(&self) -> Option<Command> {
        self.rig.acknowledged()
    }

    fn emergency_vent(&self) -> Option<EmergencyVent> {
        self.rig.emergency_vent()
    }

    fn link(&self) -> LinkInfo {
        let (status, counters) = self.rig.link_summary();
        LinkInfo {
            connected: self.rig.is_connected(),
            status,
            detail: self.detail.clone(),
            counters: Some(counters),
        }
    }
}

impl std::fmt::Debug for BoardRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "BoardRig({})", self.describe)
    }
}
