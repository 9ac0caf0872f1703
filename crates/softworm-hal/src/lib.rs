#![doc = include_str!("../README.md")]

use std::sync::Arc;

/// Largest number of pressure channels a rig may expose.
pub const MAX_CHANNELS: usize = 8;

/// What the controller asks of the rig at one instant.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Command {
    /// Pressure set-point per channel (Pa, gauge). Ignored for vented channels.
    pub setpoint_pa: [f64; MAX_CHANNELS],
    /// Bit `i` set: open channel `i`'s dump valve to atmosphere (overrides the set-point).
    pub vent_mask: u8,
}

impl Command {
    /// Every channel vented: the safe state. A rig also closes its master supply valve when
    /// every channel is vented, so that a channel whose valve has stuck open still empties.
    pub const VENT_ALL: Command = Command {
        setpoint_pa: [0.0; MAX_CHANNELS],
        vent_mask: u8::MAX,
    };

    /// Whether channel `ch` is vented.
    pub fn vented(&self, ch: usize) -> bool {
        self.vent_mask & (1 << ch) != 0
    }

    /// The largest set-point on a non-vented channel among the first `n` channels.
    pub fn max_setpoint_pa(&self, n: usize) -> f64 {
        (0..n.min(MAX_CHANNELS))
            .filter(|&c| !self.vented(c))
            .map(|c| self.setpoint_pa[c])
            .fold(0.0, f64::max)
    }
}

/// One measurement from the rig.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    /// Time of the measurement on the rig's clock (s).
    pub time_s: f64,
    /// Sample counter; consecutive samples differ by one (gaps mean lost samples).
    pub seq: u32,
    /// Pressure at each channel's valve manifold (Pa, gauge), upstream of the supply line;
    /// `None` when the sensor gave no valid reading.
    pub pressure_pa: [Option<f64>; MAX_CHANNELS],
    /// Supply pressure (Pa, gauge), if the rig measures it.
    pub supply_pa: Option<f64>,
    /// The prong contact switch at the front of the robot is closed (pressing on a surface).
    pub tip_contact: bool,
    /// Where the robot's rear end is along its path (m), from a tether encoder (the tether
    /// paid out), if the rig has one: the gait reads slips from it. Protocol 1.1 carries
    /// none, so serial and CAN rigs give `None`.
    pub travel_m: Option<f64>,
}

/// Why a rig could not take a command or give a sample. The texts are shared, so passing an
/// error on (or cloning it) in a control loop does not allocate.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RigError {
    /// The link to the rig is down (cable pulled, board reset); it may come back.
    #[error("rig disconnected: {0}")]
    Disconnected(Arc<str>),
    /// The rig refused the command (e.g. a set-point above its configured limit).
    #[error("rig rejected the command: {0}")]
    Rejected(Arc<str>),
    /// The rig vented on its own since the last poll, whatever it was commanded: a board's
    /// watchdog (the host fell silent), its over-pressure trip, or a driver that found the
    /// controller no longer polling. Reported once; what the controller believed about the
    /// pressures no longer holds.
    #[error("the rig vented on its own: {0}")]
    Vented(Arc<str>),
}

/// The kind of a [`RigError`], without its message: what a caller decides on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RigErrorKind {
    /// [`RigError::Disconnected`]: the link is down; it may come back.
    Disconnected,
    /// [`RigError::Rejected`]: the rig refused; sending it again will not help.
    Rejected,
    /// [`RigError::Vented`]: the rig vented on its own.
    Vented,
}

impl RigError {
    /// What kind of error this is.
    pub fn kind(&self) -> RigErrorKind {
        match self {
            RigError::Disconnected(_) => RigErrorKind::Disconnected,
            RigError::Rejected(_) => RigErrorKind::Rejected,
            RigError::Vented(_) => RigErrorKind::Vented,
        }
    }
}

/// A source of pressure samples and a sink for pressure commands.
///
/// Calls never block: `send` queues or applies the command; `poll` returns the newest
/// sample that arrived since the last call, if any.
///
/// **Liveness.** Polling is the controller's proof of life: a rig whose pressure outlives its
/// controller (a valve board) may vent itself when it has not been polled for its liveness
/// timeout, and then reports [`RigError::Vented`] on the next `poll`. A controller polls every
/// step.
pub trait PressureRig {
    /// Number of pressure channels.
    fn channels(&self) -> usize;
    /// Applies a command.
    fn send(&mut self, cmd: &Command) -> Result<(), RigError>;
    /// The newest sample since the last call.
    fn poll(&mut self) -> Result<Option<Sample>, RigError>;
    /// The loop's clock (s): a simulated rig advances its physics to this time before the
    /// next `poll`; a real rig has its own physics and ignores it.
    fn set_time(&mut self, _now_s: f64) {}
    /// What a simulated rig knows that a real one cannot (positions, cavity pressures).
    fn sim_truth(&self) -> Option<SimTruth> {
        None
    }
    /// The newest frame of a geometry tracker (a camera or encoder on a characterisation
    /// rig; the simulated plant's truth with tracking noise), if the rig has one.
    fn tracked_geometry(&self) -> Option<TrackedGeometry> {
        None
    }
    /// The link's state and statistics, for diagnostics (a simulated rig has none).
    fn link(&self) -> LinkInfo {
        LinkInfo {
            connected: true,
            status: Arc::from("simulated"),
            detail: Arc::from(""),
            counters: None,
        }
    }
    /// The command the rig is known to apply: a board's last acknowledged state, the
    /// command a simulated rig took. `None` when the rig cannot tell (nothing acknowledged
    /// since the link came up); what a surface shows as a set-point comes from here, so it
    /// is what the hardware has, not what was asked.
    fn acknowledged(&self) -> Option<Command> {
        None
    }
    /// A way to vent from any thread, for a supervisor whose control thread died or
    /// stalled, or a panic hook: it must not block and must be safe to call at any time.
    /// `None` when the rig needs no help (its pressure does not outlive the controller).
    fn emergency_vent(&self) -> Option<EmergencyVent> {
        None
    }
}

/// Vents a rig from any thread (see [`PressureRig::emergency_vent`]).
pub type EmergencyVent = Arc<dyn Fn() + Send + Sync>;

/// One segment's shape as a tracker measures it (the conventions of docs/formats.md:
/// stretches over the middle two-thirds, twist per deformed length).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentGeometry {
    /// `l / L`.
    pub axial_stretch: f64,
    /// `b / B` of the outer surface.
    pub radial_stretch: f64,
    /// Twist per deformed length (rad/m).
    pub twist_rad_per_m: f64,
}

/// One tracker frame: the geometry of every tracked segment at one instant (fixed size:
/// read every control step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackedGeometry {
    /// Counts the tracker's frames; a recorder writes a frame once, when this changes.
    pub frame: u64,
    /// Per segment (in the rig's segment order); `None` = not tracked.
    pub segments: [Option<SegmentGeometry>; MAX_CHANNELS],
}

/// Simulation truth a simulated rig reports (fixed size: read every control step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimTruth {
    /// Path coordinate of the prong tips (m).
    pub tip_m: f64,
    /// Path coordinate of the rear end (m).
    pub rear_m: f64,
    /// Cavity pressure per channel (Pa).
    pub cavity_pa: [f64; MAX_CHANNELS],
    /// The prongs are in the holes.
    pub peg_inserted: bool,
}

/// A link's state for diagnostics. Cloning it does not allocate.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkInfo {
    /// Samples arrive.
    pub connected: bool,
    /// In words ("connected", "reconnecting: ...").
    pub status: Arc<str>,
    /// What does not change while connected (the board's capabilities, its protocol), in
    /// words; empty when there is nothing to say.
    pub detail: Arc<str>,
    /// The link's counters; `None` for a rig without a link.
    pub counters: Option<LinkCounters>,
}

impl Default for LinkInfo {
    fn default() -> Self {
        LinkInfo {
            connected: false,
            status: Arc::from(""),
            detail: Arc::from(""),
            counters: None,
        }
    }
}

/// A board link's counters since its driver started (plain numbers, for diagnostics).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkCounters {
    /// Frames the host decoded.
    pub frames_received: u64,
    /// Frames refused for a bad CRC or check.
    pub crc_errors: u64,
    /// Frames refused for bad framing (COBS, SLCAN syntax).
    pub framing_errors: u64,
    /// Retransmissions after an Ack timeout.
    pub retries: u64,
    /// Connections lost.
    pub disconnects: u64,
    /// Reconnections that found the board still configured.
    pub resumes: u64,
    /// Samples received.
    pub samples_received: u64,
    /// Samples missing from the board's counter.
    pub samples_lost: u64,
    /// Acks with a status other than ok.
    pub rejections: u64,
    /// Times the board's watchdog tripped while connected.
    pub watchdog_trips: u64,
    /// Times the driver vented the board because the controller stopped polling.
    pub liveness_vents: u64,
    /// Median Ack latency (s); NaN before the first Ack.
    pub ack_p50_s: f64,
    /// 99th percentile Ack latency (s); NaN before the first Ack.
    pub ack_p99_s: f64,
    /// The board's protocol version, once known.
    pub board_protocol: Option<(u8, u8)>,
    /// The checked CAN form (protocol 1.1) is in use.
    pub can_check: bool,
}

/// What brings a rig up and takes it down: the simulated plant, or a valve board behind a
/// driver. Connecting may take a while (a board has to answer); the runtime calls it off
/// its control thread.
pub trait RigBackend: Send {
    /// Connects and configures the rig's channels, everything vented.
    fn connect(&mut self) -> Result<Box<dyn PressureRig + Send>, RigError>;
    /// Closes the link (after the runtime has vented everything).
    fn disconnect(&mut self);
    /// One line for logs: what this backend is ("sim", "serial /dev/ttyACM0").
    fn describe(&self) -> String;
}
