//! The `#[repr(C)]` payloads on the wire, their documented layouts, and their translation from
//! and to the runtime's [`api`](softworm_runtime::api) types (pure: no I/O, no clock).
//!
//! Every payload is plain old data: integers, `f64`, fixed `u8` arrays holding NUL-padded UTF-8.
//! Another process (C, or Python with a `ctypes.Structure` of the same fields, in order, and the
//! same `type_name`) reads them without softworm. Layouts are checked by tests against the
//! offsets written here.

use iceoryx2::prelude::ZeroCopySend;
use softworm_runtime::{Lifecycle, RecordingState, Snapshot, SurfaceState};

/// Segments a state carries (the hal's channel count).
pub const MAX_SEGMENTS: usize = 8;
/// Bytes of a segment name.
pub const NAME_BYTES: usize = 24;
/// Bytes of a reply's or an event's text.
pub const TEXT_BYTES: usize = 240;

/// One segment in [`WormState`] (type name `softworm::SegmentState`).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | `pressure_pa` (measured, NaN = no reading) | f64 |
/// | 8 | `setpoint_pa` (as the rig has it: acknowledged by the board; 0 when vented; NaN while unknown) | f64 |
/// | 16 | `max_pressure_pa` (the segment's limit) | f64 |
/// | 24 | `stretch` (model, axial) | f64 |
/// | 32 | `diameter_m` (model, outer) | f64 |
/// | 40 | `twist_rad` (model) | f64 |
/// | 48 | `vented` (0/1) | u8 |
/// | 49 | `contact` (model: presses on the tube, 0/1) | u8 |
/// | 50 | padding | [u8; 6] |
///
/// (56 bytes in all, alignment 8.)
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("softworm::SegmentState")]
pub struct SegmentWire {
    /// Measured at the manifold (Pa); NaN when the sensor gave nothing.
    pub pressure_pa: f64,
    /// The set-point the rig has (Pa): what the board acknowledged; NaN while unknown.
    pub setpoint_pa: f64,
    /// The segment's pressure limit (Pa): set-points above it are refused.
    pub max_pressure_pa: f64,
    /// The model's axial stretch at the measured pressure.
    pub stretch: f64,
    /// The model's outer diameter (m).
    pub diameter_m: f64,
    /// The model's twist angle (rad).
    pub twist_rad: f64,
    /// 1 when vented.
    pub vented: u8,
    /// 1 when the model says it presses on the tube.
    pub contact: u8,
    /// Zero.
    pub reserved: [u8; 6],
}

impl SegmentWire {
    const ZERO: SegmentWire = SegmentWire {
        pressure_pa: 0.0,
        setpoint_pa: 0.0,
        max_pressure_pa: 0.0,
        stretch: 1.0,
        diameter_m: 0.0,
        twist_rad: 0.0,
        vented: 1,
        contact: 0,
        reserved: [0; 6],
    };
}

/// Bits of [`WormState::flags`].
pub mod flags {
    /// The prongs are in (controller's belief).
    pub const INSERTED: u32 = 1;
    /// The tips touched the end plate.
    pub const AT_PLATE: u32 = 2;
    /// The prong contact switch.
    pub const TIP_CONTACT: u32 = 4;
    /// Samples arrive from the rig.
    pub const LINK_CONNECTED: u32 = 8;
    /// A goal runs (`goal_id` is valid).
    pub const GOAL_RUNNING: u32 = 16;
    /// A manual session holds pressures under the heartbeat guard.
    pub const GUARDED: u32 = 32;
    /// A one-shot manual set-point is held (it is vented when the manual hold ends).
    pub const MANUAL_HOLD: u32 = 64;
}

/// Bits of [`WormState::health_flags`].
pub mod health {
    /// The run cannot go on (the daemon vents and exits non-zero); `health` says why.
    pub const FATAL: u32 = 1;
    /// The recording stopped (an error, a full disk).
    pub const RECORDING: u32 = 2;
    /// A surface is restarting or failed.
    pub const SURFACE: u32 = 4;
    /// The control loop stalled at least once since start (`loop_stalls`).
    pub const STALLED: u32 = 8;
}

/// The surfaces in [`WormState::surface_state`], in order.
pub const SURFACES: [&str; 3] = ["ros", "ipc", "foxglove"];

/// The daemon's state, published on `<prefix>/state` once per control-loop iteration
/// (type name `softworm::WormState`, 984 bytes, alignment 8).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | `sequence` (counts published states from 1) | u64 |
/// | 8 | `unix_ns` (the snapshot's wall time) | u64 |
/// | 16 | `time_s` (the loop's clock) | f64 |
/// | 24 | `distance_m` (crawled) | f64 |
/// | 32 | `goal_distance_m` (since the goal began) | f64 |
/// | 40 | `goal_id` (0 = none) | u64 |
/// | 48 | `cycles` (crawl cycles since start) | u32 |
/// | 52 | `flags` ([`flags`]) | u32 |
/// | 56 | `lifecycle` (`lifecycle_msgs/msg/State` id: 1 unconfigured, 2 inactive, 3 active, 4 finalized, 14 errorprocessing) | u8 |
/// | 57 | `segment_count` | u8 |
/// | 58 | padding | [u8; 6] |
/// | 64 | `segments` | [[`SegmentWire`]; 8] (56 bytes each) |
/// | 512 | `mode` (`idle`, `running`, `paused`, `manual`, ...) | [u8; 16] |
/// | 528 | `stage` (gait stage name) | [u8; 32] |
/// | 560 | `fault` (the first active fault, empty = none) | [u8; 160] |
/// | 720 | `link` (link status text) | [u8; 64] |
/// | 784 | `health_flags` ([`health`] bits) | u32 |
/// | 788 | `loop_stalls` (periods longer than the stall threshold, since start) | u32 |
/// | 792 | `loop_longest_s` (the longest loop period since start) | f64 |
/// | 800 | `loop_overruns` (iterations started more than half a period late) | u64 |
/// | 808 | `recording` (0 off, 1 ok, 2 stopped, 3 disk full) | u8 |
/// | 809 | `surface_state` (ros, ipc, foxglove: 0 not run, 1 starting, 2 up, 3 restarting, 4 failed, 5 stopped) | [u8; 3] |
/// | 812 | `surface_restarts` (ros, ipc, foxglove) | [u16; 3] |
/// | 818 | padding | [u8; 6] |
/// | 824 | `health` (the first health problem in words; empty = all well) | [u8; 160] |
///
/// Segment names are not repeated at the control rate: ask with [`CommandKind::Describe`].
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("softworm::WormState")]
pub struct WormState {
    /// Counts published states from 1.
    pub sequence: u64,
    /// Wall time of the snapshot (ns since the Unix epoch).
    pub unix_ns: u64,
    /// The loop's clock (s since the runtime started).
    pub time_s: f64,
    /// Distance crawled (m).
    pub distance_m: f64,
    /// Distance since the running goal began (m).
    pub goal_distance_m: f64,
    /// The running goal (0 = none).
    pub goal_id: u64,
    /// Completed crawl cycles since start.
    pub cycles: u32,
    /// [`flags`] bits.
    pub flags: u32,
    /// `lifecycle_msgs/msg/State` id.
    pub lifecycle: u8,
    /// How many of `segments` are used.
    pub segment_count: u8,
    /// Zero.
    pub reserved: [u8; 6],
    /// Per segment, rear to front.
    pub segments: [SegmentWire; MAX_SEGMENTS],
    /// Controller mode, NUL-padded UTF-8.
    pub mode: [u8; 16],
    /// Gait stage, NUL-padded UTF-8.
    pub stage: [u8; 32],
    /// First active fault, NUL-padded UTF-8 (empty = none).
    pub fault: [u8; 160],
    /// Link status, NUL-padded UTF-8.
    pub link: [u8; 64],
    /// [`health`] bits.
    pub health_flags: u32,
    /// Loop periods longer than the stall threshold, since start.
    pub loop_stalls: u32,
    /// The longest loop period since start (s).
    pub loop_longest_s: f64,
    /// Iterations started more than half a period late, since start.
    pub loop_overruns: u64,
    /// 0 off, 1 ok, 2 stopped, 3 disk full.
    pub recording: u8,
    /// Per surface of [`SURFACES`]: 0 not run, 1 starting, 2 up, 3 restarting, 4 failed, 5
    /// stopped.
    pub surface_state: [u8; 3],
    /// Per surface of [`SURFACES`]: times restarted.
    pub surface_restarts: [u16; 3],
    /// Zero.
    pub reserved2: [u8; 6],
    /// The first health problem in words (empty = all well), NUL-padded UTF-8.
    pub health: [u8; 160],
}

impl Default for WormState {
    fn default() -> Self {
        WormState {
            sequence: 0,
            unix_ns: 0,
            time_s: 0.0,
            distance_m: 0.0,
            goal_distance_m: 0.0,
            goal_id: 0,
            cycles: 0,
            flags: 0,
            lifecycle: Lifecycle::Unconfigured.ros_id(),
            segment_count: 0,
            reserved: [0; 6],
            segments: [SegmentWire::ZERO; MAX_SEGMENTS],
            mode: [0; 16],
            stage: [0; 32],
            fault: [0; 160],
            link: [0; 64],
            health_flags: 0,
            loop_stalls: 0,
            loop_longest_s: 0.0,
            loop_overruns: 0,
            recording: 0,
            surface_state: [0; 3],
            surface_restarts: [0; 3],
            reserved2: [0; 6],
            health: [0; 160],
        }
    }
}

/// A surface state's wire code.
pub fn surface_code(s: SurfaceState) -> u8 {
    match s {
        SurfaceState::Starting => 1,
        SurfaceState::Up => 2,
        SurfaceState::Restarting => 3,
        SurfaceState::Failed => 4,
        SurfaceState::Stopped => 5,
    }
}

/// A surface state's word from its wire code.
pub fn surface_label(code: u8) -> &'static str {
    match code {
        1 => "starting",
        2 => "up",
        3 => "restarting",
        4 => "failed",
        5 => "stopped",
        _ => "not run",
    }
}

/// A recording state's wire code.
pub fn recording_code(s: RecordingState) -> u8 {
    match s {
        RecordingState::Off => 0,
        RecordingState::Ok => 1,
        RecordingState::Stopped => 2,
        RecordingState::DiskFull => 3,
    }
}

/// A recording state's word from its wire code.
pub fn recording_label(code: u8) -> &'static str {
    match code {
        1 => "ok",
        2 => "stopped",
        3 => "disk full",
        _ => "off",
    }
}

/// The first health problem of a snapshot in words (empty when all is well), and the
/// [`health`] bits.
pub fn health_summary(s: &Snapshot) -> (u32, String) {
    let h = &s.health;
    let mut bits = 0;
    let mut first: Option<String> = None;
    if let Some(f) = &h.fatal {
        bits |= health::FATAL;
        first.get_or_insert_with(|| format!("fatal: {f}"));
    }
    if matches!(
        h.recording.state,
        RecordingState::Stopped | RecordingState::DiskFull
    ) {
        bits |= health::RECORDING;
        first.get_or_insert_with(|| {
            format!(
                "recording {}: {}",
                h.recording.state.label(),
                h.recording.detail
            )
        });
    }
    for sf in &h.surfaces {
        if matches!(sf.state, SurfaceState::Restarting | SurfaceState::Failed) {
            bits |= health::SURFACE;
            first.get_or_insert_with(|| {
                format!("{} {}: {}", sf.name, sf.state.label(), sf.last_error)
            });
        }
    }
    if s.timing.stalls > 0 {
        bits |= health::STALLED;
    }
    (bits, first.unwrap_or_default())
}

impl WormState {
    /// The state of a snapshot; `limits_pa` are the segments' pressure limits (in order).
    pub fn from_snapshot(s: &Snapshot, limits_pa: &[f64], sequence: u64) -> Self {
        let guarded = s.health.guarded_session.is_some();
        let mut w = WormState {
            sequence,
            unix_ns: s.unix_ns,
            time_s: s.time_s,
            distance_m: s.distance_m,
            cycles: s.cycles,
            lifecycle: s.lifecycle.ros_id(),
            segment_count: s.segments.len().min(MAX_SEGMENTS) as u8,
            ..Default::default()
        };
        for (i, (seg, out)) in s.segments.iter().zip(w.segments.iter_mut()).enumerate() {
            *out = SegmentWire {
                pressure_pa: seg.pressure_pa,
                setpoint_pa: seg.setpoint_pa,
                max_pressure_pa: limits_pa.get(i).copied().unwrap_or(f64::NAN),
                stretch: seg.stretch,
                diameter_m: seg.diameter_m,
                twist_rad: seg.twist_rad,
                vented: seg.vented as u8,
                contact: seg.contact as u8,
                reserved: [0; 6],
            };
        }
        let mut f = 0;
        for (on, bit) in [
            (s.inserted, flags::INSERTED),
            (s.at_plate, flags::AT_PLATE),
            (s.tip_contact, flags::TIP_CONTACT),
            (s.link.connected, flags::LINK_CONNECTED),
            (s.goal.is_some(), flags::GOAL_RUNNING),
            (guarded, flags::GUARDED),
            (s.health.manual_hold_left_s.is_some(), flags::MANUAL_HOLD),
        ] {
            if on {
                f |= bit;
            }
        }
        w.flags = f;
        if let Some(g) = &s.goal {
            w.goal_id = g.id;
            w.goal_distance_m = g.distance_m;
        }
        put_text(&mut w.mode, s.mode.name());
        put_text(&mut w.stage, s.stage.name());
        put_text(&mut w.fault, s.faults.first().map_or("", String::as_str));
        put_text(&mut w.link, &s.link.status);
        let (bits, words) = health_summary(s);
        w.health_flags = bits;
        w.loop_stalls = u32::try_from(s.timing.stalls).unwrap_or(u32::MAX);
        w.loop_longest_s = s.timing.longest_s;
        w.loop_overruns = s.timing.overruns;
        w.recording = recording_code(s.health.recording.state);
        for sf in &s.health.surfaces {
            if let Some(i) = SURFACES.iter().position(|n| *n == sf.name) {
                w.surface_state[i] = surface_code(sf.state);
                w.surface_restarts[i] = u16::try_from(sf.restarts).unwrap_or(u16::MAX);
            }
        }
        put_text(&mut w.health, &words);
        w
    }

    /// The first health problem in words ("" = all well).
    pub fn health(&self) -> String {
        text(&self.health)
    }

    /// The used segments.
    pub fn segments(&self) -> &[SegmentWire] {
        &self.segments[..(self.segment_count as usize).min(MAX_SEGMENTS)]
    }

    /// The lifecycle state, if the id is known.
    pub fn lifecycle(&self) -> Option<Lifecycle> {
        [
            Lifecycle::Unconfigured,
            Lifecycle::Inactive,
            Lifecycle::Active,
            Lifecycle::Finalized,
            Lifecycle::ErrorProcessing,
        ]
        .into_iter()
        .find(|l| l.ros_id() == self.lifecycle)
    }

    /// Whether a [`flags`] bit is set.
    pub fn has(&self, bit: u32) -> bool {
        self.flags & bit != 0
    }

    /// Controller mode.
    pub fn mode(&self) -> String {
        text(&self.mode)
    }

    /// Gait stage.
    pub fn stage(&self) -> String {
        text(&self.stage)
    }

    /// First active fault ("" = none).
    pub fn fault(&self) -> String {
        text(&self.fault)
    }

    /// Link status.
    pub fn link(&self) -> String {
        text(&self.link)
    }
}

/// What a [`Command`] asks for (`Command::kind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandKind {
    /// Nothing but "this session is alive" (teleop sends it every 100 ms).
    Heartbeat = 0,
    /// Vent everything; always accepted; ends the session's guard.
    Vent = 1,
    /// End any goal and vent.
    Stop = 2,
    /// Hold `segment` at `value` Pa.
    SetPressure = 3,
    /// Vent `segment` only.
    VentSegment = 4,
    /// Crawl `value` m (0 = no limit) or `count` cycles (0 = no limit).
    Crawl = 5,
    /// Twist and insert: belief `value` rad +- `value2` rad (NaN: the daemon's defaults).
    Insert = 6,
    /// Cancel the running goal at a safe state.
    Cancel = 7,
    /// Pause the gait (set-points held).
    Pause = 8,
    /// Resume a paused gait.
    Resume = 9,
    /// Step the gait one phase: start (or resume) it and pause at the next stage change.
    Step = 10,
    /// Clear a latched fault.
    ClearFaults = 11,
    /// A lifecycle transition: `count` = `lifecycle_msgs/msg/Transition` id (1 configure,
    /// 3 activate, 4 deactivate, ...).
    Lifecycle = 12,
    /// Reply with the segment names, comma-separated, in the message.
    Describe = 13,
}

impl CommandKind {
    /// From the wire value.
    pub fn from_u32(v: u32) -> Option<CommandKind> {
        use CommandKind::*;
        Some(match v {
            0 => Heartbeat,
            1 => Vent,
            2 => Stop,
            3 => SetPressure,
            4 => VentSegment,
            5 => Crawl,
            6 => Insert,
            7 => Cancel,
            8 => Pause,
            9 => Resume,
            10 => Step,
            11 => ClearFaults,
            12 => Lifecycle,
            13 => Describe,
            _ => return None,
        })
    }
}

/// A request on `<prefix>/command` (type name `softworm::Command`, 32 bytes, alignment 8).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | `kind` ([`CommandKind`]) | u32 |
/// | 4 | `segment` (index, rear = 0) | u32 |
/// | 8 | `session` (0 = unguarded; else a teleop session id, see the crate doc) | u64 |
/// | 16 | `value` (Pa, m or rad, by kind) | f64 |
/// | 24 | `value2` (rad, by kind) | f64 |
/// | 32 | `count` (cycles, transition id) | u32 |
/// | 36 | padding | u32 |
///
/// (40 bytes in all.)
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("softworm::Command")]
pub struct Command {
    /// [`CommandKind`] as u32.
    pub kind: u32,
    /// Segment index (rear = 0).
    pub segment: u32,
    /// Session id (0 = none).
    pub session: u64,
    /// First value (Pa, m, rad).
    pub value: f64,
    /// Second value (rad).
    pub value2: f64,
    /// A count (cycles; a transition id).
    pub count: u32,
    /// Zero.
    pub reserved: u32,
}

impl Command {
    /// A command of `kind` with no arguments.
    pub fn new(kind: CommandKind) -> Command {
        Command {
            kind: kind as u32,
            segment: 0,
            session: 0,
            value: 0.0,
            value2: 0.0,
            count: 0,
            reserved: 0,
        }
    }

    /// Hold a segment at a pressure (Pa).
    pub fn set_pressure(segment: u32, pressure_pa: f64) -> Command {
        Command {
            segment,
            value: pressure_pa,
            ..Command::new(CommandKind::SetPressure)
        }
    }

    /// The same, under a session (guarded by its heartbeat).
    pub fn in_session(self, session: u64) -> Command {
        Command { session, ..self }
    }
}

/// The answer on `<prefix>/command` (type name `softworm::Reply`, 256 bytes, alignment 8).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | `goal_id` (0 = none) | u64 |
/// | 8 | `ok` (1 accepted, 0 refused) | u8 |
/// | 9 | padding | [u8; 7] |
/// | 16 | `message` (what happened, or why refused), NUL-padded UTF-8 | [u8; 240] |
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("softworm::Reply")]
pub struct Reply {
    /// The accepted goal's id (0 = none).
    pub goal_id: u64,
    /// 1 = accepted.
    pub ok: u8,
    /// Zero.
    pub reserved: [u8; 7],
    /// What happened, or why it was refused.
    pub message: [u8; TEXT_BYTES],
}

impl Reply {
    /// A reply.
    pub fn new(ok: bool, message: &str, goal_id: Option<u64>) -> Reply {
        let mut r = Reply {
            goal_id: goal_id.unwrap_or(0),
            ok: ok as u8,
            reserved: [0; 7],
            message: [0; TEXT_BYTES],
        };
        put_text(&mut r.message, message);
        r
    }

    /// The message.
    pub fn message(&self) -> String {
        text(&self.message)
    }

    /// Accepted.
    pub fn is_ok(&self) -> bool {
        self.ok != 0
    }
}

/// One event, published on `<prefix>/events` (type name `softworm::Event`, 256 bytes).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | `unix_ns` | u64 |
/// | 8 | `warning` (1 = fault or warning) | u8 |
/// | 9 | padding | [u8; 7] |
/// | 16 | `text`, NUL-padded UTF-8 | [u8; 240] |
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("softworm::Event")]
pub struct EventWire {
    /// Wall time (ns since the Unix epoch).
    pub unix_ns: u64,
    /// 1 = a fault or a warning.
    pub warning: u8,
    /// Zero.
    pub reserved: [u8; 7],
    /// The event in words.
    pub text: [u8; TEXT_BYTES],
}

impl EventWire {
    /// An event.
    pub fn new(unix_ns: u64, warning: bool, words: &str) -> EventWire {
        let mut e = EventWire {
            unix_ns,
            warning: warning as u8,
            reserved: [0; 7],
            text: [0; TEXT_BYTES],
        };
        put_text(&mut e.text, words);
        e
    }

    /// A runtime event in words (and whether it is a warning).
    pub fn describe(e: &softworm_runtime::Event) -> (bool, String) {
        use softworm_runtime::Event as E;
        match e {
            E::Lifecycle { from, to, .. } => (false, format!("{} -> {}", from.label(), to.label())),
            E::Fault { message, .. } => (true, format!("fault: {message}")),
            E::GoalProgress(p) => (
                false,
                format!(
                    "goal {}: {} cycles, {:.1} mm",
                    p.id,
                    p.cycles,
                    p.distance_m * 1e3
                ),
            ),
            E::GoalResult(r) => (!r.success, format!("goal {} ended: {}", r.id, r.message)),
            E::Handled { request, reply, .. } => (
                !reply.ok,
                format!(
                    "{request}: {}{}",
                    if reply.ok { "" } else { "refused: " },
                    reply.message
                ),
            ),
            E::Info { warning, message } => (*warning, message.clone()),
            E::Supervision {
                subject,
                level,
                message,
            } => (*level > 0, format!("{subject}: {message}")),
        }
    }

    /// The text.
    pub fn text(&self) -> String {
        text(&self.text)
    }
}

/// Writes `s` into a NUL-padded field, cut at a character boundary so it stays UTF-8.
pub fn put_text(field: &mut [u8], s: &str) {
    field.fill(0);
    let mut n = s.len().min(field.len());
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    field[..n].copy_from_slice(&s.as_bytes()[..n]);
}

/// Reads a NUL-padded field (invalid UTF-8 is replaced, never a panic).
pub fn text(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    String::from_utf8_lossy(&field[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn layouts_are_as_documented() {
        assert_eq!(size_of::<SegmentWire>(), 56);
        assert_eq!(offset_of!(SegmentWire, vented), 48);
        assert_eq!(size_of::<WormState>(), 984);
        assert_eq!(align_of::<WormState>(), 8);
        assert_eq!(offset_of!(WormState, cycles), 48);
        assert_eq!(offset_of!(WormState, lifecycle), 56);
        assert_eq!(offset_of!(WormState, segments), 64);
        assert_eq!(offset_of!(WormState, mode), 512);
        assert_eq!(offset_of!(WormState, stage), 528);
        assert_eq!(offset_of!(WormState, fault), 560);
        assert_eq!(offset_of!(WormState, link), 720);
        assert_eq!(offset_of!(WormState, health_flags), 784);
        assert_eq!(offset_of!(WormState, loop_longest_s), 792);
        assert_eq!(offset_of!(WormState, recording), 808);
        assert_eq!(offset_of!(WormState, surface_state), 809);
        assert_eq!(offset_of!(WormState, surface_restarts), 812);
        assert_eq!(offset_of!(WormState, health), 824);
        assert_eq!(size_of::<Command>(), 40);
        assert_eq!(offset_of!(Command, value), 16);
        assert_eq!(offset_of!(Command, count), 32);
        assert_eq!(size_of::<Reply>(), 256);
        assert_eq!(offset_of!(Reply, message), 16);
        assert_eq!(size_of::<EventWire>(), 256);
    }

    #[test]
    fn text_fields_cut_at_char_boundaries_and_round_trip() {
        let mut f = [0u8; 4];
        put_text(&mut f, "aéé");
        assert_eq!(
            text(&f),
            "aé",
            "a 2-byte char that does not fit is left out"
        );
        put_text(&mut f, "ab");
        assert_eq!(text(&f), "ab");
        assert_eq!(text(&[0xff, 0xfe, 0]), "\u{fffd}\u{fffd}");
    }

    #[test]
    fn every_kind_round_trips() {
        for v in 0..=13 {
            assert_eq!(CommandKind::from_u32(v).map(|k| k as u32), Some(v));
        }
        assert_eq!(CommandKind::from_u32(14), None);
    }
}
