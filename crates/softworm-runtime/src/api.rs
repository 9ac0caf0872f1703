//! What crosses between the loop and its surfaces (ROS node, iceoryx2, CLI): commands in,
//! state and events out. Plain data; no transport.

use softworm_control::{GaitMode, Role};
pub use softworm_hal::LinkCounters;
use softworm_hal::MAX_CHANNELS;
use std::sync::Arc;

/// The node's lifecycle, as ROS 2 managed nodes have it (`lifecycle_msgs/msg/State`): the
/// runtime owns it so every surface shows the same state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Lifecycle {
    /// No link to the rig.
    Unconfigured,
    /// Linked, channels configured, everything vented; nothing may pressurise.
    Inactive,
    /// May pressurise: gait goals and manual set-points are accepted.
    Active,
    /// A fault vented everything; the link is closed next (then `Unconfigured`).
    ErrorProcessing,
    /// Shut down for good.
    Finalized,
}

impl Lifecycle {
    /// The `lifecycle_msgs/msg/State` id.
    pub fn ros_id(self) -> u8 {
        match self {
            Lifecycle::Unconfigured => 1,
            Lifecycle::Inactive => 2,
            Lifecycle::Active => 3,
            Lifecycle::Finalized => 4,
            Lifecycle::ErrorProcessing => 15,
        }
    }

    /// The `lifecycle_msgs/msg/State` label.
    pub fn label(self) -> &'static str {
        match self {
            Lifecycle::Unconfigured => "unconfigured",
            Lifecycle::Inactive => "inactive",
            Lifecycle::Active => "active",
            Lifecycle::ErrorProcessing => "errorprocessing",
            Lifecycle::Finalized => "finalized",
        }
    }
}

/// A lifecycle transition a user asks for (`lifecycle_msgs/msg/Transition` ids).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transition {
    /// Unconfigured -> Inactive: connect to the rig, configure its channels (vented).
    Configure,
    /// Inactive -> Unconfigured: close the link.
    Cleanup,
    /// Inactive -> Active.
    Activate,
    /// Active -> Inactive: end any goal, vent, keep the link.
    Deactivate,
    /// Any primary state -> Finalized: vent, close the link.
    Shutdown,
}

impl Transition {
    /// From a `lifecycle_msgs/msg/Transition` id (1 configure, 2 cleanup, 3 activate,
    /// 4 deactivate, 5/6/7 shutdown from unconfigured/inactive/active).
    pub fn from_ros_id(id: u8) -> Option<Transition> {
        Some(match id {
            1 => Transition::Configure,
            2 => Transition::Cleanup,
            3 => Transition::Activate,
            4 => Transition::Deactivate,
            5..=7 => Transition::Shutdown,
            _ => return None,
        })
    }

    /// The `lifecycle_msgs/msg/Transition` label.
    pub fn label(self) -> &'static str {
        match self {
            Transition::Configure => "configure",
            Transition::Cleanup => "cleanup",
            Transition::Activate => "activate",
            Transition::Deactivate => "deactivate",
            Transition::Shutdown => "shutdown",
        }
    }
}

/// A request to the loop. Each is answered by a [`Reply`].
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// A lifecycle transition.
    Lifecycle(Transition),
    /// Vent everything now; works in every state (faulted included) and ends any goal.
    Vent,
    /// End any goal and vent (the gait stops).
    Stop,
    /// Forget a latched fault (after `ErrorProcessing` the node is `Unconfigured`; this
    /// clears the fault shown in the state).
    ClearFaults,
    /// Hold one segment at a pressure (Pa). Only while no gait goal runs, only when active;
    /// never clamped: out of range is refused with the limit. Held for the manual hold time
    /// (one-shot) or while the session heartbeats (see [`Lease`]).
    SetSegmentPressure {
        /// The segment's name (as in `worm.toml`, or its ROS form `rear_anchor`).
        segment: String,
        /// Gauge pressure (Pa).
        pressure_pa: f64,
    },
    /// Start a crawl goal: until this distance (m, 0 = no limit) or this many cycles (0 = no
    /// limit) or the end plate, whichever comes first. Ends holding: on distance or cycles
    /// with both anchors on and the extender vented; at the end plate with the rear anchor
    /// on and the front anchor and extender vented (the insertion pushes the front).
    Crawl {
        /// Distance to cover (m); 0 = no distance limit.
        distance_m: f64,
        /// Cycles to do; 0 = no cycle limit.
        cycles: u32,
    },
    /// Start the twist-and-insert goal at the end plate.
    Insert {
        /// Believed angle of the holes relative to the prongs (rad).
        hole_angle_rad: f64,
        /// The true angle lies within this of the belief (rad).
        tolerance_rad: f64,
    },
    /// End the running goal at a safe state, nothing half-pressurised: a crawl completes its
    /// cycle and holds with both anchors on (the rear one alone if cancelled before the
    /// first cycle's front anchor went on); an insertion backs the extender off and vents
    /// the twister, the rear anchor holding.
    CancelGoal,
    /// Change the gait's tunables; validated by planning with the model first.
    SetTunables(Tunables),
    /// Hold every set-point where it is and stop the gait's phase clocks (a running goal
    /// stays running, paused). Refused when nothing runs.
    Pause,
    /// Continue a paused gait. Refused when not paused.
    Resume,
    /// Vent one segment by hand (only while no gait goal runs; venting everything,
    /// [`Request::Vent`], always works).
    VentSegment {
        /// The segment's name (as in `worm.toml`, or its ROS form `rear_anchor`).
        segment: String,
    },
    /// A session's heartbeat: keeps what the session holds alive (see [`Lease`]); answered
    /// at once, changes nothing else.
    Heartbeat,
}

/// Who asks, for the runtime's dead-man guard: what a request sets in motion is held only
/// while its holder is alive.
///
/// - [`Lease::Session`]: an operator's session (teleop) that heartbeats: a motion it started
///   (manual set-point, step, crawl, insert, resume) is vented when the session falls silent
///   for the session timeout (0.5 s).
/// - [`Lease::OneShot`]: a one-shot command (a ROS service call, `wormctl set-pressure`): a
///   manual set-point is held for the manual hold time (60 s by default), then vented unless
///   set again; goals are not guarded (they end by themselves, and a ROS action client can
///   cancel them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Lease {
    /// A one-shot command.
    #[default]
    OneShot,
    /// A heartbeating session (its id, never 0).
    Session(u64),
}

/// The loop's answer to a [`Request`].
#[derive(Clone, Debug, PartialEq)]
pub struct Reply {
    /// Accepted.
    pub ok: bool,
    /// What happened, or why it was refused (says what to do).
    pub message: String,
    /// For an accepted goal: its id (results and feedback carry it).
    pub goal_id: Option<u64>,
    /// Why it was refused, for a caller to decide on (`None` when accepted); the message
    /// says it in words.
    pub refusal: Option<Refusal>,
}

impl Reply {
    /// An accepted request's reply.
    pub fn accepted(message: impl Into<String>) -> Reply {
        Reply {
            ok: true,
            message: message.into(),
            goal_id: None,
            refusal: None,
        }
    }

    /// A refused request's reply: why, and the message saying it.
    pub fn refused(why: Refusal, message: impl Into<String>) -> Reply {
        Reply {
            ok: false,
            message: message.into(),
            goal_id: None,
            refusal: Some(why),
        }
    }
}

/// Why the loop refused a [`Request`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// Not possible in the lifecycle state (a transition from the wrong state, motion while
    /// not active).
    State,
    /// Something else is under way (a goal, a recording).
    Busy,
    /// A value the loop cannot use (an unknown segment, unplanned tunables).
    Value,
    /// The controller refused it (its reason in the message).
    Controller,
    /// The rig could not be connected or configured.
    Rig(softworm_hal::RigErrorKind),
    /// The loop could not do it (a thread that did not start).
    Internal,
}

/// Why a set of [`Tunables`] cannot be used; the message says what would do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TunableError {
    /// A value outside the range a user may set (in the unit the user sets it in).
    #[error("{name} must be {min} to {max} {unit}, got {got}")]
    OutOfRange {
        /// The tunable.
        name: &'static str,
        /// Lowest allowed.
        min: f64,
        /// Highest allowed.
        max: f64,
        /// Its unit.
        unit: &'static str,
        /// What was asked.
        got: f64,
    },
    /// The gait refuses the values together.
    #[error("{0}")]
    Gait(String),
    /// The model cannot plan with them.
    #[error("the model cannot honour these values: {0}")]
    Unplannable(String),
}

/// The gait's tunables exposed to users (ROS 2 parameters).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tunables {
    /// Extender stroke per crawl cycle (m).
    pub stroke_m: f64,
    /// Set-point rate limit, every segment (Pa/s).
    pub rate_limit_pa_per_s: f64,
    /// Settle dwell (s).
    pub settle_dwell_s: f64,
    /// Settle band (Pa).
    pub settle_band_pa: f64,
    /// Anchor friction safety factor (>= 1).
    pub friction_safety_factor: f64,
    /// How the crawl cycle is timed.
    pub gait_mode: GaitMode,
}

/// What a goal is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GoalKind {
    /// A crawl goal.
    Crawl,
    /// An insert goal.
    Insert,
}

/// A goal as it was requested (the fields of its ROS action goal), for the recording of
/// action goals: [`Event::Handled`] carries it for [`Request::Crawl`] and
/// [`Request::Insert`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GoalRequest {
    /// [`Request::Crawl`].
    Crawl {
        /// Distance to cover (m); 0 = no distance limit.
        distance_m: f64,
        /// Cycles to do; 0 = no cycle limit.
        cycles: u32,
    },
    /// [`Request::Insert`].
    Insert {
        /// Believed angle of the holes relative to the prongs (rad).
        hole_angle_rad: f64,
        /// The true angle lies within this of the belief (rad).
        tolerance_rad: f64,
    },
}

impl GoalRequest {
    /// The goal a request asks for; `None` for every request that is not a goal.
    pub fn of(r: &Request) -> Option<GoalRequest> {
        match *r {
            Request::Crawl { distance_m, cycles } => {
                Some(GoalRequest::Crawl { distance_m, cycles })
            }
            Request::Insert {
                hole_angle_rad,
                tolerance_rad,
            } => Some(GoalRequest::Insert {
                hole_angle_rad,
                tolerance_rad,
            }),
            _ => None,
        }
    }

    /// What kind of goal it is.
    pub fn kind(&self) -> GoalKind {
        match self {
            GoalRequest::Crawl { .. } => GoalKind::Crawl,
            GoalRequest::Insert { .. } => GoalKind::Insert,
        }
    }
}

/// A running goal's progress (action feedback).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalProgress {
    /// Goal id.
    pub id: u64,
    /// What it is.
    pub kind: GoalKind,
    /// Distance covered since the goal began (m): as [`GoalResult::distance_m`].
    pub distance_m: f64,
    /// Crawl cycles done since the goal began.
    pub cycles: u32,
    /// Twist attempts so far (insert).
    pub attempts: u32,
    /// Commanded twist angle (rad, from the model at the twister's set-point).
    pub twist_angle_rad: f64,
}

/// How a goal ended (action result).
#[derive(Clone, Debug, PartialEq)]
pub struct GoalResult {
    /// Goal id.
    pub id: u64,
    /// What it was.
    pub kind: GoalKind,
    /// Reached its aim (crawl: distance, cycles or the plate; insert: prongs in).
    pub success: bool,
    /// Ended by a cancel request.
    pub canceled: bool,
    /// Distance covered since the goal began (m): the tip's displacement along the tube by
    /// the simulated plant's truth when the rig is simulated, the controller's model
    /// estimate (the strokes the model gives at the extender's settled pressures) on
    /// hardware, as [`Snapshot::distance_source`] says. The gait's `message` quotes the
    /// model estimate, so on a simulated rig the two differ by what the model gets wrong
    /// (slip, drag, the last stroke cut short at the plate and backed off).
    pub distance_m: f64,
    /// Cycles done.
    pub cycles: u32,
    /// Twist attempts (insert).
    pub attempts: u32,
    /// Final twist angle (rad; insert).
    pub twist_angle_rad: f64,
    /// Why it ended, and what is held (the gait's words; distances in it are the model's
    /// estimate and say so).
    pub message: String,
}

/// One segment in the state.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SegmentState {
    /// Measured at the manifold (Pa); NaN when the sensor gave nothing.
    pub pressure_pa: f64,
    /// The set-point the rig has (Pa; 0 when vented): what a board acknowledged, not what
    /// the controller asked; NaN while the rig cannot say (link down, nothing acknowledged).
    pub setpoint_pa: f64,
    /// The set-point the controller asks for (Pa; 0 when vented).
    pub commanded_pa: f64,
    /// Vented (as the rig has it).
    pub vented: bool,
    /// The model's axial stretch at the measured pressure.
    pub stretch: f64,
    /// The model's outer diameter at the measured pressure (m).
    pub diameter_m: f64,
    /// The model's twist angle at the measured pressure (rad).
    pub twist_rad: f64,
    /// The model says it presses on the tube.
    pub contact: bool,
}

/// Where the distance in the state comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DistanceSource {
    /// Estimated from the model at the measured pressures (the sum of the strokes the model
    /// gives at the extender pressure each extension settled at): hardware.
    Model,
    /// The simulated plant's truth (the prong tips' path coordinate): a simulated rig.
    SimTruth,
}

/// Loop timing (the last statistics window).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LoopTiming {
    /// Configured period (s).
    pub period_s: f64,
    /// Measured period, median (s).
    pub p50_s: f64,
    /// 99th percentile (s).
    pub p99_s: f64,
    /// Largest (s).
    pub max_s: f64,
    /// Iterations that started more than half a period late, since start.
    pub overruns: u64,
    /// Iterations since start.
    pub iterations: u64,
    /// Periods longer than the stall threshold (`stall_timeout_s`), since start.
    pub stalls: u64,
    /// The longest period since start (s).
    pub longest_s: f64,
    /// The loop runs under SCHED_FIFO.
    pub realtime: bool,
    /// Its memory is locked.
    pub memory_locked: bool,
}

/// Link to the rig, for state and diagnostics. Cloning it does not allocate.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkState {
    /// Samples arrive.
    pub connected: bool,
    /// Human-readable state ("connected", "reconnecting: ...").
    pub status: Arc<str>,
    /// What does not change while connected (board, protocol, capabilities), in words.
    pub detail: Arc<str>,
    /// The link's counters (frames, CRC errors, retries, disconnects, Ack latency ...);
    /// `None` for a rig without a link (the simulated plant).
    pub counters: Option<LinkCounters>,
}

impl Default for LinkState {
    fn default() -> Self {
        LinkState {
            connected: false,
            status: Arc::from("not configured"),
            detail: Arc::from(""),
            counters: None,
        }
    }
}

/// What the recording is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RecordingState {
    /// Not recording (not asked for).
    #[default]
    Off,
    /// Recording.
    Ok,
    /// Stopped by an error (a write failed, the recorder panicked): the run goes on
    /// unrecorded.
    Stopped,
    /// Stopped because the disk is full.
    DiskFull,
}

impl RecordingState {
    /// A word for it.
    pub fn label(self) -> &'static str {
        match self {
            RecordingState::Off => "off",
            RecordingState::Ok => "ok",
            RecordingState::Stopped => "stopped",
            RecordingState::DiskFull => "disk full",
        }
    }
}

/// The recording's health.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RecordingHealth {
    /// Its state.
    pub state: RecordingState,
    /// Why it stopped, or where it records (empty when there is nothing to say).
    pub detail: String,
}

/// What a surface thread (ROS node, iceoryx2, Foxglove) is doing, as its supervisor sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceState {
    /// Coming up.
    Starting,
    /// Serving.
    Up,
    /// It died and is being restarted.
    Restarting,
    /// It died and will not be restarted: the daemon vents and exits.
    Failed,
    /// Stopped on request (shutting down).
    Stopped,
}

impl SurfaceState {
    /// A word for it.
    pub fn label(self) -> &'static str {
        match self {
            SurfaceState::Starting => "starting",
            SurfaceState::Up => "up",
            SurfaceState::Restarting => "restarting",
            SurfaceState::Failed => "failed",
            SurfaceState::Stopped => "stopped",
        }
    }
}

/// One surface's health.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceHealth {
    /// Its name (`ros`, `ipc`, `foxglove`).
    pub name: &'static str,
    /// Its state.
    pub state: SurfaceState,
    /// Times it was restarted.
    pub restarts: u32,
    /// Why it last died (empty if never).
    pub last_error: String,
}

/// What the supervision knows beyond the loop's own state.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Health {
    /// The recording.
    pub recording: RecordingHealth,
    /// Every registered surface.
    pub surfaces: Vec<SurfaceHealth>,
    /// The run cannot go on (the control thread died or stalled past its limit, a surface
    /// could not be restarted): everything was vented; the shell exits non-zero.
    pub fatal: Option<String>,
    /// The session whose heartbeat holds what it set in motion, if any.
    pub guarded_session: Option<u64>,
    /// Seconds left of the manual hold, if a one-shot manual set-point is held.
    pub manual_hold_left_s: Option<f64>,
}

/// Everything a surface shows, as of one loop iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Time since the runtime started (s, the loop's clock: simulated time on `sim`).
    pub time_s: f64,
    /// Unix time of this snapshot (ns).
    pub unix_ns: u64,
    /// Lifecycle state.
    pub lifecycle: Lifecycle,
    /// Controller mode; each surface words it at its own edge (`Mode::name`).
    pub mode: softworm_control::Mode,
    /// Gait stage; each surface words it (`Stage::name`) or codes it (`Stage::code`).
    pub stage: softworm_control::Stage,
    /// Per segment, in `worm.toml` order.
    pub segments: Vec<SegmentState>,
    /// Segment names (as in `worm.toml`).
    pub segment_names: Vec<String>,
    /// Completed crawl cycles since start.
    pub cycles: u32,
    /// Distance crawled since configure (m): the tip's displacement along the tube by the
    /// simulated plant's truth on a simulated rig, the controller's model estimate on
    /// hardware.
    pub distance_m: f64,
    /// Where `distance_m` (and a goal's) comes from.
    pub distance_source: DistanceSource,
    /// The prongs are in (controller's belief).
    pub inserted: bool,
    /// The tips touched the end plate.
    pub at_plate: bool,
    /// The prong contact switch.
    pub tip_contact: bool,
    /// Active faults (the latched one, until cleared).
    pub faults: Vec<String>,
    /// The running goal, if any.
    pub goal: Option<GoalProgress>,
    /// Loop timing.
    pub timing: LoopTiming,
    /// Link.
    pub link: LinkState,
    /// Messages the surfaces' queues dropped because a reader fell behind.
    pub dropped_events: u64,
    /// Recording frames dropped because the disk fell behind.
    pub dropped_frames: u64,
    /// Recording, surfaces, fatal conditions, the guard.
    pub health: Health,
}

/// Something that happened, in order (for logs, `/rosout`, action results, recordings).
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// The lifecycle moved.
    Lifecycle {
        /// From.
        from: Lifecycle,
        /// To.
        to: Lifecycle,
        /// Transition label.
        transition: &'static str,
    },
    /// A fault vented the worm.
    Fault {
        /// Machine-readable kind.
        kind: String,
        /// What happened.
        message: String,
    },
    /// A goal's progress changed (new cycle, new attempt, new stage).
    GoalProgress(GoalProgress),
    /// A goal ended.
    GoalResult(GoalResult),
    /// A request was handled (for the recording of service calls and action goals).
    Handled {
        /// The request, in words.
        request: String,
        /// The reply.
        reply: Reply,
        /// The goal, when the request asked for one (crawl, insert), accepted or not;
        /// `None` for every other request.
        goal: Option<GoalRequest>,
    },
    /// Information worth a log line (link lost/back, realtime not permitted, ...).
    Info {
        /// Severity: true = warning.
        warning: bool,
        /// Text.
        message: String,
    },
    /// A surface or the recording changed state (died, restarted, stopped), or the
    /// supervision saw something (a stall, the process suspended).
    Supervision {
        /// What (`ros`, `ipc`, `foxglove`, `recording`, `control loop`).
        subject: &'static str,
        /// Severity: 0 info, 1 warning, 2 error.
        level: u8,
        /// What happened, in words.
        message: String,
    },
}

/// Maps a segment name as a user may type it (`rear anchor`, `rear_anchor`) to its index.
pub fn find_segment(names: &[String], wanted: &str) -> Option<usize> {
    names
        .iter()
        .position(|n| softworm_record::topics::same_segment(n, wanted))
}

/// A role's index in a fixed-size per-channel array.
pub fn role_slot(role: Role) -> usize {
    role.index().min(MAX_CHANNELS - 1)
}
