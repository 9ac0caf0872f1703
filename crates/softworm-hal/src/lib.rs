//! The boundary between softworm's controller and whatever moves the air.
//!
//! **Owns**: the command the controller sends each control step ([`Command`]), the sample a
//! rig reports ([`Sample`]), what a rig's geometry tracker measures ([`TrackedGeometry`], for
//! recordings that calibrate), and the one trait every rig implements ([`PressureRig`]): the
//! simulated plant, the virtual rig over a pseudo-terminal, and a real valve board over serial
//! or CAN. The controller is written against these types only, so it cannot tell which rig it
//! drives.
//!
//! **Must not touch**: I/O, clocks, threads. A rig implementation brings its own transport;
//! this crate only fixes what crosses it. Pressures are gauge, in Pa.

/// Largest number of pressure channels a rig may expose.
pub const MAX_CHANNELS: usize = 8;

/// What the controller asks of the rig at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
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
#[derive(Clone, Copy, Debug, PartialEq)]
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
}

/// Why a rig could not take a command or give a sample.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RigError {
    /// The link to the rig is down (cable pulled, board reset); it may come back.
    #[error("rig disconnected: {0}")]
    Disconnected(String),
    /// The rig refused the command (e.g. a set-point above its configured limit).
    #[error("rig rejected the command: {0}")]
    Rejected(String),
}

/// A source of pressure samples and a sink for pressure commands.
///
/// Calls never block: `send` queues or applies the command; `poll` returns the newest
/// sample that arrived since the last call, if any.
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
            status: "simulated".into(),
            stats: Vec::new(),
        }
    }
}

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

/// A link's state for diagnostics.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LinkInfo {
    /// Samples arrive.
    pub connected: bool,
    /// In words ("connected", "reconnecting: ...").
    pub status: String,
    /// Statistics as key/value pairs (frames, errors, retries, latencies).
    pub stats: Vec<(String, String)>,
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
