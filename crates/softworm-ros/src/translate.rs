//! The pure half of the node: the runtime's state, events and replies as ROS messages, and
//! ROS requests as runtime requests. No DDS, no clock (stamps come from the snapshot).

use crate::wire::{LifecycleState, LifecycleTransition, TransitionDescription};
use softworm_record::interfaces::{
    CrawlFeedback, CrawlResult, InsertFeedback, InsertResult, SegmentState, WormState,
};
use softworm_record::topics::component;
use softworm_record::{
    DiagnosticArray, DiagnosticStatus, FluidPressure, Header, KeyValue, Time, TransitionEvent,
};
use softworm_runtime::{
    DistanceSource, GaitMode, GoalKind, GoalProgress, GoalResult, Lifecycle, RecordingState,
    Snapshot, SurfaceState, Transition, Tunables,
};

/// The `lifecycle_msgs/msg/State` id (the error state is 15,
/// `TRANSITION_STATE_ERRORPROCESSING`).
pub fn state_id(l: Lifecycle) -> u8 {
    l.ros_id()
}

/// `lifecycle_msgs/msg/State` of a lifecycle state.
pub fn state_msg(l: Lifecycle) -> LifecycleState {
    LifecycleState {
        id: state_id(l),
        label: l.label().into(),
    }
}

/// Every state a managed node has (`~/get_available_states`), as rclcpp lists them.
pub fn available_states() -> Vec<LifecycleState> {
    [
        (0, "unknown"),
        (1, "unconfigured"),
        (2, "inactive"),
        (3, "active"),
        (4, "finalized"),
        (10, "configuring"),
        (11, "cleaningup"),
        (12, "shuttingdown"),
        (13, "activating"),
        (14, "deactivating"),
        (15, "errorprocessing"),
    ]
    .into_iter()
    .map(|(id, label)| LifecycleState {
        id,
        label: label.into(),
    })
    .collect()
}

/// The transitions `~/change_state` takes from `from`: (ROS id, transition, goal state).
pub fn transitions_from(from: Lifecycle) -> Vec<(u8, Transition, Lifecycle)> {
    use Lifecycle as L;
    use Transition as T;
    match from {
        L::Unconfigured => vec![
            (1, T::Configure, L::Inactive),
            (5, T::Shutdown, L::Finalized),
        ],
        L::Inactive => vec![
            (2, T::Cleanup, L::Unconfigured),
            (3, T::Activate, L::Active),
            (6, T::Shutdown, L::Finalized),
        ],
        L::Active => vec![
            (4, T::Deactivate, L::Inactive),
            (7, T::Shutdown, L::Finalized),
        ],
        L::ErrorProcessing | L::Finalized => Vec::new(),
    }
}

/// `~/get_available_transitions` in the state `from`.
pub fn available_transitions(from: Lifecycle) -> Vec<TransitionDescription> {
    transitions_from(from)
        .into_iter()
        .map(|(id, t, to)| TransitionDescription {
            transition: LifecycleTransition {
                id,
                label: t.label().into(),
            },
            start_state: state_msg(from),
            goal_state: state_msg(to),
        })
        .collect()
}

/// A `~/change_state` request as a runtime transition: by id, or by label when the id is 0
/// (as rclcpp does). Refused with what is possible now when it does not apply to `from`.
pub fn resolve_transition(from: Lifecycle, t: &LifecycleTransition) -> Result<Transition, String> {
    let options = transitions_from(from);
    let found = if t.id != 0 {
        options.iter().find(|(id, _, _)| *id == t.id)
    } else {
        let want = t.label.trim().to_ascii_lowercase();
        options.iter().find(|(_, tr, _)| tr.label() == want)
    };
    if let Some((_, tr, _)) = found {
        return Ok(*tr);
    }
    let what = if t.id != 0 {
        match Transition::from_ros_id(t.id) {
            Some(tr) => format!("transition {} ({})", t.id, tr.label()),
            None => format!("unknown transition id {}", t.id),
        }
    } else {
        format!("transition label {:?}", t.label)
    };
    let possible: Vec<String> = options
        .iter()
        .map(|(id, tr, _)| format!("{id} {}", tr.label()))
        .collect();
    Err(format!(
        "{what} is not available in state {}; available: {}",
        from.label(),
        if possible.is_empty() {
            "none".to_string()
        } else {
            possible.join(", ")
        }
    ))
}

/// `~/transition_event` for a runtime lifecycle event. ROS has no transition for a fault in
/// a primary state, so "error" gets the nearest error transition out of the state it left.
pub fn transition_event(
    unix_ns: u64,
    from: Lifecycle,
    to: Lifecycle,
    label: &str,
) -> TransitionEvent {
    let id = match (label, from) {
        ("configure", _) => 1,
        ("cleanup", _) => 2,
        ("activate", _) => 3,
        ("deactivate", _) => 4,
        ("shutdown", Lifecycle::Unconfigured) => 5,
        ("shutdown", Lifecycle::Inactive) => 6,
        ("shutdown", _) => 7,
        ("error handled", _) => 60,
        ("error", Lifecycle::Unconfigured) => 12,
        ("error", Lifecycle::Inactive) => 32,
        ("error", _) => 42,
        _ => 0,
    };
    TransitionEvent {
        timestamp: unix_ns,
        transition: LifecycleTransition {
            id,
            label: label.into(),
        },
        start_state: state_msg(from),
        goal_state: state_msg(to),
    }
}

/// Segment names in their ROS form (`rear anchor` -> `rear_anchor`), in `worm.toml` order.
pub fn segment_names(s: &Snapshot) -> Vec<String> {
    s.segment_names.iter().map(|n| component(n)).collect()
}

fn header(s: &Snapshot, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(s.unix_ns),
        frame_id: frame.into(),
    }
}

/// Per segment: (measured, set-point) as `sensor_msgs/FluidPressure` (Pa, frame = segment).
pub fn pressures(s: &Snapshot, names: &[String]) -> Vec<(FluidPressure, FluidPressure)> {
    s.segments
        .iter()
        .zip(names)
        .map(|(seg, name)| {
            let msg = |pa: f64| FluidPressure {
                header: header(s, name),
                fluid_pressure: pa,
                variance: 0.0,
            };
            (msg(seg.pressure_pa), msg(seg.setpoint_pa))
        })
        .collect()
}

fn kind_name(k: GoalKind) -> &'static str {
    match k {
        GoalKind::Crawl => "crawl",
        GoalKind::Insert => "insert",
    }
}

/// `state` (`softworm_interfaces/msg/WormState`).
pub fn worm_state(s: &Snapshot, names: &[String], node_name: &str) -> WormState {
    WormState {
        header: header(s, node_name),
        lifecycle_id: state_id(s.lifecycle),
        lifecycle_label: s.lifecycle.label().into(),
        mode: s.mode.name().into(),
        stage: s.stage.name().into(),
        segments: s
            .segments
            .iter()
            .zip(names)
            .map(|(g, n)| SegmentState {
                name: n.clone(),
                pressure_pa: g.pressure_pa,
                setpoint_pa: g.setpoint_pa,
                commanded_pa: g.commanded_pa,
                vented: g.vented,
                predicted_stretch: g.stretch,
                predicted_diameter_m: g.diameter_m,
                predicted_twist_rad: g.twist_rad,
                contact: g.contact,
            })
            .collect(),
        cycles: s.cycles,
        distance_m: s.distance_m,
        distance_source: match s.distance_source {
            DistanceSource::Model => WormState::DISTANCE_MODEL,
            DistanceSource::SimTruth => WormState::DISTANCE_SIM_TRUTH,
        },
        at_plate: s.at_plate,
        inserted: s.inserted,
        tip_contact: s.tip_contact,
        link_connected: s.link.connected,
        link_status: s.link.status.to_string(),
        faults: s.faults.clone(),
        goal_id: s.goal.map_or(0, |g| g.id),
        goal_kind: s.goal.map_or("", |g| kind_name(g.kind)).into(),
        recording_state: s.health.recording.state.label().into(),
        recording_detail: s.health.recording.detail.clone(),
        loop_stalls: u32::try_from(s.timing.stalls).unwrap_or(u32::MAX),
        loop_longest_period_s: s.timing.longest_s,
        loop_overruns: s.timing.overruns,
        surface_names: s.health.surfaces.iter().map(|x| x.name.into()).collect(),
        surface_states: s
            .health
            .surfaces
            .iter()
            .map(|x| x.state.label().into())
            .collect(),
        surface_restarts: s.health.surfaces.iter().map(|x| x.restarts).collect(),
        fatal: s.health.fatal.clone().unwrap_or_default(),
    }
}

/// The worm in 3D now (`/tf` and the `scene` markers), stamped as the snapshot.
pub fn scene(
    s: &Snapshot,
    shape: &softworm_record::scene::WormShape,
) -> (
    softworm_record::scene::TfMessage,
    softworm_record::scene::MarkerArray,
) {
    let now: Vec<softworm_record::scene::SegmentNow> = s
        .segments
        .iter()
        .map(|g| softworm_record::scene::SegmentNow {
            pressure_pa: g.pressure_pa,
            stretch: g.stretch,
            diameter_m: g.diameter_m,
            twist_rad: g.twist_rad,
            contact: g.contact,
        })
        .collect();
    softworm_record::scene::scene(shape, &now, s.distance_m, Time::from_nanos(s.unix_ns))
}

/// What the node knows about the recording, for `/diagnostics`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingInfo {
    /// Where it goes, if the shell told the node ("" = not known).
    pub target: String,
}

/// What the node is told about the hardware, for `/diagnostics`' `hardware_id`s: the board
/// (or the simulated worm) and each segment's channel and limit, in the segments' order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Hardware {
    /// The board: `sim` (the simulated worm), `serial:/dev/ttyACM0`, `slcan:/dev/ttyUSB0#3`
    /// ("" = not known).
    pub board: String,
    /// Each segment's valve channel and pressure limit (Pa).
    pub segments: Vec<SegmentHardware>,
}

/// One segment's place on the board.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentHardware {
    /// Valve channel.
    pub channel: u8,
    /// Configured pressure limit (Pa).
    pub max_pressure_pa: f64,
}

/// Above this share of its limit a segment's status is a warning.
pub const NEAR_LIMIT: f64 = 0.95;

/// One status per segment (`wormd: segment rear_anchor`, its hardware id the board and the
/// channel): ERROR while a fault names it, WARN with no reading while linked or above
/// [`NEAR_LIMIT`] of its limit, else OK.
fn segment_statuses(s: &Snapshot, node_name: &str, hw: &Hardware) -> Vec<DiagnosticStatus> {
    let linked = matches!(s.lifecycle, Lifecycle::Inactive | Lifecycle::Active);
    let kpa = |x: f64| {
        if x.is_finite() {
            format!("{:.2}", x * 1e-3)
        } else {
            "-".into()
        }
    };
    s.segment_names
        .iter()
        .zip(&s.segments)
        .enumerate()
        .map(|(i, (name, seg))| {
            let ros = component(name);
            let h = hw.segments.get(i).copied();
            let limit = h.map_or(f64::NAN, |h| h.max_pressure_pa);
            let faults: Vec<&String> = s
                .faults
                .iter()
                .filter(|f| owner(f, &s.segment_names) == Some(i))
                .collect();
            let (level, message) = if !faults.is_empty() {
                (
                    DiagnosticStatus::ERROR,
                    faults
                        .iter()
                        .map(|f| f.as_str())
                        .collect::<Vec<_>>()
                        .join("; "),
                )
            } else if linked && !seg.pressure_pa.is_finite() {
                (DiagnosticStatus::WARN, "no pressure reading".to_string())
            } else if limit.is_finite() && seg.pressure_pa > NEAR_LIMIT * limit {
                (
                    DiagnosticStatus::WARN,
                    format!(
                        "{} kPa: within {:.0} % of its {} kPa limit",
                        kpa(seg.pressure_pa),
                        (1.0 - NEAR_LIMIT) * 100.0,
                        kpa(limit)
                    ),
                )
            } else if seg.vented {
                (
                    DiagnosticStatus::OK,
                    format!("vented ({} kPa)", kpa(seg.pressure_pa)),
                )
            } else {
                (
                    DiagnosticStatus::OK,
                    format!(
                        "{} kPa, set-point {} kPa",
                        kpa(seg.pressure_pa),
                        kpa(seg.setpoint_pa)
                    ),
                )
            };
            DiagnosticStatus {
                level,
                name: format!("{node_name}: segment {ros}"),
                message,
                hardware_id: match h {
                    Some(h) if !hw.board.is_empty() => {
                        format!("{} channel {}", hw.board, h.channel)
                    }
                    Some(h) => format!("channel {}", h.channel),
                    None => ros.clone(),
                },
                values: vec![
                    kv("pressure_kpa", kpa(seg.pressure_pa)),
                    kv("setpoint_kpa", kpa(seg.setpoint_pa)),
                    kv("commanded_kpa", kpa(seg.commanded_pa)),
                    kv("limit_kpa", kpa(limit)),
                    kv("vented", seg.vented),
                    kv("contact", seg.contact),
                    kv("axial_stretch", format!("{:.4}", seg.stretch)),
                    kv("diameter_mm", format!("{:.3}", seg.diameter_m * 1e3)),
                    kv("twist_deg", format!("{:.2}", seg.twist_rad.to_degrees())),
                ],
            }
        })
        .collect()
}

/// The segment a fault's text names ("leak on rear anchor: ...", "extender did not settle
/// ..."): the longest name found in it as whole words, so a segment `anchor` does not take
/// `rear anchor`'s faults.
fn owner(fault: &str, segments: &[String]) -> Option<usize> {
    segments
        .iter()
        .enumerate()
        .filter(|(_, n)| names(fault, n))
        .max_by_key(|(_, n)| n.len())
        .map(|(i, _)| i)
}

/// Whether a fault's text holds a segment's name as whole words.
fn names(fault: &str, segment: &str) -> bool {
    let (f, n) = (fault.to_lowercase(), segment.to_lowercase());
    f.match_indices(&n).any(|(i, _)| {
        let before = f[..i].chars().next_back();
        let after = f[i + n.len()..].chars().next();
        before.is_none_or(|c| c == ' ') && after.is_none_or(|c| c == ' ' || c == ':')
    })
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.into(),
        value: value.to_string(),
    }
}

/// `/diagnostics`: the control loop, the link, the gait, the recording and the
/// supervision (surfaces, fatal conditions).
pub fn diagnostics(
    s: &Snapshot,
    node_name: &str,
    rec: &RecordingInfo,
    hw: &Hardware,
) -> DiagnosticArray {
    let t = &s.timing;
    let us = |x: f64| format!("{:.1}", x * 1e6);
    let (loop_level, loop_msg) = if s.health.fatal.is_some() {
        (
            DiagnosticStatus::ERROR,
            format!("ending: {}", s.health.fatal.as_deref().unwrap_or_default()),
        )
    } else if t.stalls > 0 {
        (
            DiagnosticStatus::WARN,
            format!(
                "stalled {} times (longest period {:.1} ms)",
                t.stalls,
                t.longest_s * 1e3
            ),
        )
    } else if !t.realtime {
        (
            DiagnosticStatus::WARN,
            "running without real-time priority (SCHED_FIFO not permitted)".to_string(),
        )
    } else {
        (
            DiagnosticStatus::OK,
            "real-time priority (SCHED_FIFO)".to_string(),
        )
    };
    let control = DiagnosticStatus {
        level: loop_level,
        name: format!("{node_name}: control loop"),
        message: loop_msg,
        hardware_id: String::new(),
        values: vec![
            kv("period_us", us(t.period_s)),
            kv("period_p50_us", us(t.p50_s)),
            kv("period_p99_us", us(t.p99_s)),
            kv("period_max_us", us(t.max_s)),
            kv("longest_period_us", us(t.longest_s)),
            kv("stalls", t.stalls),
            kv("overruns", t.overruns),
            kv("iterations", t.iterations),
            kv("realtime", t.realtime),
            kv("memory_locked", t.memory_locked),
        ],
    };
    let linked_state = matches!(s.lifecycle, Lifecycle::Inactive | Lifecycle::Active);
    let link_level = if s.link.connected {
        DiagnosticStatus::OK
    } else if linked_state {
        DiagnosticStatus::ERROR
    } else {
        DiagnosticStatus::WARN
    };
    let mut link_values = vec![kv("connected", s.link.connected)];
    if !s.link.detail.is_empty() {
        link_values.push(kv("detail", &*s.link.detail));
    }
    if let Some(c) = &s.link.counters {
        let ms = |x: f64| {
            if x.is_finite() {
                format!("{:.3}", x * 1e3)
            } else {
                "-".into()
            }
        };
        link_values.extend([
            kv("frames_received", c.frames_received),
            kv("crc_errors", c.crc_errors),
            kv("framing_errors", c.framing_errors),
            kv("retries", c.retries),
            kv("disconnects", c.disconnects),
            kv("resumes", c.resumes),
            kv("samples_received", c.samples_received),
            kv("samples_lost", c.samples_lost),
            kv("rejections", c.rejections),
            kv("watchdog_trips", c.watchdog_trips),
            kv("liveness_vents", c.liveness_vents),
            kv("ack_p50_ms", ms(c.ack_p50_s)),
            kv("ack_p99_ms", ms(c.ack_p99_s)),
            kv(
                "board_protocol",
                c.board_protocol
                    .map_or("?".into(), |(a, b)| format!("{a}.{b}")),
            ),
            kv("can_check", c.can_check),
        ]);
    }
    let link = DiagnosticStatus {
        level: link_level,
        name: format!("{node_name}: link"),
        message: if s.link.status.is_empty() {
            "not configured".into()
        } else {
            s.link.status.to_string()
        },
        hardware_id: hw.board.clone(),
        values: link_values,
    };
    let gait = DiagnosticStatus {
        level: if s.faults.is_empty() {
            DiagnosticStatus::OK
        } else {
            DiagnosticStatus::ERROR
        },
        name: format!("{node_name}: gait"),
        message: if s.faults.is_empty() {
            format!("{}, {}", s.lifecycle.label(), s.mode.name())
        } else {
            format!("faulted: {}", s.faults.join("; "))
        },
        hardware_id: String::new(),
        values: vec![
            kv("lifecycle", s.lifecycle.label()),
            kv("mode", s.mode.name()),
            kv("stage", s.stage.name()),
            kv("cycles", s.cycles),
            kv("distance_m", format!("{:.4}", s.distance_m)),
            kv("dropped_events", s.dropped_events),
        ],
    };
    let r = &s.health.recording;
    let (rec_level, rec_msg) = match r.state {
        RecordingState::Off => (DiagnosticStatus::OK, "not recording".to_string()),
        RecordingState::Stopped | RecordingState::DiskFull => (
            DiagnosticStatus::ERROR,
            format!("recording {}: {}", r.state.label(), r.detail),
        ),
        RecordingState::Ok => match (rec.target.is_empty(), s.dropped_frames) {
            (true, 0) => (
                DiagnosticStatus::OK,
                "recording, no frames dropped (target not known to the node)".into(),
            ),
            (true, n) => (
                DiagnosticStatus::WARN,
                format!("{n} frames dropped: the disk falls behind"),
            ),
            (false, 0) => (DiagnosticStatus::OK, format!("recording to {}", rec.target)),
            (false, n) => (
                DiagnosticStatus::WARN,
                format!("recording to {}: {n} frames dropped", rec.target),
            ),
        },
    };
    let recording = DiagnosticStatus {
        level: rec_level,
        name: format!("{node_name}: recording"),
        message: rec_msg,
        hardware_id: String::new(),
        values: vec![
            kv("state", r.state.label()),
            kv("target", &rec.target),
            kv("dropped_frames", s.dropped_frames),
        ],
    };
    let mut sup_values = Vec::new();
    let mut sup_level = DiagnosticStatus::OK;
    let mut sup_words = Vec::new();
    for x in &s.health.surfaces {
        sup_values.push(kv(&format!("{}_state", x.name), x.state.label()));
        sup_values.push(kv(&format!("{}_restarts", x.name), x.restarts));
        if !x.last_error.is_empty() {
            sup_values.push(kv(&format!("{}_last_error", x.name), &x.last_error));
        }
        let lvl = match x.state {
            SurfaceState::Failed | SurfaceState::Restarting => DiagnosticStatus::ERROR,
            _ if x.restarts > 0 => DiagnosticStatus::WARN,
            _ => DiagnosticStatus::OK,
        };
        if lvl > DiagnosticStatus::OK {
            sup_words.push(format!(
                "{} {} ({} restarts{})",
                x.name,
                x.state.label(),
                x.restarts,
                if x.last_error.is_empty() {
                    String::new()
                } else {
                    format!(", last: {}", x.last_error)
                }
            ));
        }
        sup_level = sup_level.max(lvl);
    }
    if let Some(f) = &s.health.fatal {
        sup_level = DiagnosticStatus::ERROR;
        sup_words.insert(0, format!("ending: {f}"));
        sup_values.push(kv("fatal", f));
    }
    let supervision = DiagnosticStatus {
        level: sup_level,
        name: format!("{node_name}: supervision"),
        message: if sup_words.is_empty() {
            "every surface up".into()
        } else {
            sup_words.join("; ")
        },
        hardware_id: String::new(),
        values: sup_values,
    };
    let mut status = vec![control, link, gait, recording, supervision];
    status.extend(segment_statuses(s, node_name, hw));
    DiagnosticArray {
        header: header(s, ""),
        status,
    }
}

/// Crawl feedback from runtime progress (the stage from the newest snapshot).
pub fn crawl_feedback(p: &GoalProgress, stage: &str) -> CrawlFeedback {
    CrawlFeedback {
        distance_m: p.distance_m,
        cycles: p.cycles,
        stage: stage.into(),
    }
}

/// Insert feedback from runtime progress.
pub fn insert_feedback(p: &GoalProgress) -> InsertFeedback {
    InsertFeedback {
        attempt: p.attempts,
        twist_angle_rad: p.twist_angle_rad,
    }
}

/// The result's message: the runtime's (which says what is held), and for a cancel, that it
/// ended safely.
fn result_message(r: &GoalResult) -> String {
    if r.canceled && !r.message.contains("safe state") {
        format!(
            "{}; ended at a safe state (nothing half-pressurised)",
            r.message
        )
    } else {
        r.message.clone()
    }
}

/// Crawl result.
pub fn crawl_result(r: &GoalResult) -> CrawlResult {
    CrawlResult {
        success: r.success,
        distance_m: r.distance_m,
        cycles: r.cycles,
        message: result_message(r),
    }
}

/// Insert result.
pub fn insert_result(r: &GoalResult) -> InsertResult {
    InsertResult {
        inserted: r.success,
        angle_rad: r.twist_angle_rad,
        attempts: r.attempts,
        message: result_message(r),
    }
}

/// The ROS parameters of the gait, in the order `ros2 param list` shows them.
pub const PARAMETERS: [&str; 6] = [
    "friction_safety_factor",
    "gait_mode",
    "rate_limit_pa_per_s",
    "settle_band_pa",
    "settle_dwell_s",
    "stroke_m",
];

/// A gait parameter's value as the node holds it (a double, or the mode's name).
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// A number in SI units.
    Double(f64),
    /// A name (`gait_mode`).
    Text(String),
}

/// One tunable's value by parameter name.
pub fn tunable(t: &Tunables, name: &str) -> Option<ParamValue> {
    use ParamValue::Double;
    Some(match name {
        "stroke_m" => Double(t.stroke_m),
        "rate_limit_pa_per_s" => Double(t.rate_limit_pa_per_s),
        "settle_dwell_s" => Double(t.settle_dwell_s),
        "settle_band_pa" => Double(t.settle_band_pa),
        "friction_safety_factor" => Double(t.friction_safety_factor),
        "gait_mode" => ParamValue::Text(t.gait_mode.name().to_string()),
        _ => return None,
    })
}

/// Whether a gait parameter holds a name rather than a number.
pub fn is_text_parameter(name: &str) -> bool {
    name == "gait_mode"
}

/// Why a value of the wrong type is refused for a parameter (`got`: the value as shown).
pub fn wrong_type(name: &str, got: &dyn std::fmt::Debug) -> String {
    if is_text_parameter(name) {
        format!("{name} is a string (\"sequential\" or \"timed\"), got {got:?}")
    } else {
        format!("{name} is a double (for example 0.005), got {got:?}")
    }
}

/// A value's type and range for a parameter, before any planning: unknown names, values of
/// the wrong type, non-finite numbers and unknown modes are refused with what to give.
pub fn check_value(name: &str, v: &ParamValue) -> Result<(), String> {
    if !PARAMETERS.contains(&name) {
        return Err(format!(
            "unknown parameter {name:?}; the node has {}",
            PARAMETERS.join(", ")
        ));
    }
    match (is_text_parameter(name), v) {
        (true, ParamValue::Text(s)) => GaitMode::parse(s.trim())
            .map(|_| ())
            .ok_or_else(|| format!("{name} must be \"sequential\" or \"timed\", got {s:?}")),
        (false, ParamValue::Double(x)) if x.is_finite() => Ok(()),
        (false, ParamValue::Double(x)) => Err(format!("{name} must be a finite number, got {x}")),
        _ => Err(wrong_type(name, v)),
    }
}

/// The tunables with one parameter changed (see [`check_value`] for what is refused).
pub fn with_tunable(t: &Tunables, name: &str, v: &ParamValue) -> Result<Tunables, String> {
    check_value(name, v)?;
    let mut n = *t;
    match (name, v) {
        (_, ParamValue::Text(s)) => {
            n.gait_mode = GaitMode::parse(s.trim()).unwrap_or(n.gait_mode);
        }
        ("stroke_m", ParamValue::Double(v)) => n.stroke_m = *v,
        ("rate_limit_pa_per_s", ParamValue::Double(v)) => n.rate_limit_pa_per_s = *v,
        ("settle_dwell_s", ParamValue::Double(v)) => n.settle_dwell_s = *v,
        ("settle_band_pa", ParamValue::Double(v)) => n.settle_band_pa = *v,
        (_, ParamValue::Double(v)) => n.friction_safety_factor = *v,
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lifecycle_ids_follow_lifecycle_msgs() {
        assert_eq!(state_id(Lifecycle::Unconfigured), 1);
        assert_eq!(state_id(Lifecycle::Active), 3);
        assert_eq!(state_id(Lifecycle::ErrorProcessing), 15);
        let states = available_states();
        assert!(
            states
                .iter()
                .any(|s| s.id == 15 && s.label == "errorprocessing")
        );
        let tr = available_transitions(Lifecycle::Inactive);
        let ids: Vec<u8> = tr.iter().map(|d| d.transition.id).collect();
        assert_eq!(ids, [2, 3, 6]);
        assert_eq!(tr[1].goal_state.id, 3);
    }

    #[test]
    fn transitions_resolve_by_id_or_label_and_refuse_with_what_is_possible() {
        let by = |id: u8, label: &str| LifecycleTransition {
            id,
            label: label.into(),
        };
        assert_eq!(
            resolve_transition(Lifecycle::Unconfigured, &by(1, "")),
            Ok(Transition::Configure)
        );
        assert_eq!(
            resolve_transition(Lifecycle::Active, &by(0, "Deactivate")),
            Ok(Transition::Deactivate)
        );
        let e = resolve_transition(Lifecycle::Unconfigured, &by(3, "")).unwrap_err();
        assert!(e.contains("activate") && e.contains("1 configure"), "{e}");
        let e = resolve_transition(Lifecycle::Active, &by(99, "")).unwrap_err();
        assert!(e.contains("unknown transition id 99"), "{e}");
        // Shutdown ids belong to one state each.
        assert!(resolve_transition(Lifecycle::Active, &by(5, "")).is_err());
        assert_eq!(
            resolve_transition(Lifecycle::Active, &by(7, "")),
            Ok(Transition::Shutdown)
        );
        let e = resolve_transition(Lifecycle::Finalized, &by(1, "")).unwrap_err();
        assert!(e.ends_with("none"), "{e}");
    }

    #[test]
    fn transition_events_carry_ids() {
        let e = transition_event(5, Lifecycle::Inactive, Lifecycle::Active, "activate");
        assert_eq!(
            (e.transition.id, e.start_state.id, e.goal_state.id),
            (3, 2, 3)
        );
        let e = transition_event(5, Lifecycle::Active, Lifecycle::ErrorProcessing, "error");
        assert_eq!(e.goal_state.id, 15);
        let e = transition_event(5, Lifecycle::Active, Lifecycle::Finalized, "shutdown");
        assert_eq!(e.transition.id, 7);
    }

    fn snapshot() -> Snapshot {
        use softworm_runtime::{LinkState, LoopTiming, SegmentState as Seg};
        Snapshot {
            time_s: 1.0,
            unix_ns: 1_500_000_000,
            lifecycle: Lifecycle::Active,
            mode: softworm_runtime::Mode::Running,
            stage: softworm_runtime::Stage::Crawl(2),
            segments: vec![
                Seg {
                    pressure_pa: 40e3,
                    setpoint_pa: 41e3,
                    ..Default::default()
                },
                Seg {
                    pressure_pa: f64::NAN,
                    vented: true,
                    ..Default::default()
                },
            ],
            segment_names: vec!["rear anchor".into(), "extender".into()],
            cycles: 3,
            distance_m: 0.02,
            distance_source: DistanceSource::SimTruth,
            inserted: false,
            at_plate: false,
            tip_contact: false,
            faults: vec!["sensor lost".into()],
            goal: Some(GoalProgress {
                id: 4,
                kind: GoalKind::Crawl,
                distance_m: 0.01,
                cycles: 1,
                attempts: 0,
                twist_angle_rad: 0.0,
            }),
            timing: LoopTiming {
                period_s: 1e-3,
                p50_s: 1.0e-3,
                p99_s: 1.2e-3,
                max_s: 2e-3,
                overruns: 7,
                iterations: 1000,
                realtime: true,
                memory_locked: true,
                ..Default::default()
            },
            link: LinkState {
                connected: false,
                status: "reconnecting: no samples".into(),
                detail: "".into(),
                counters: Some(softworm_runtime::LinkCounters {
                    crc_errors: 2,
                    ..Default::default()
                }),
            },
            dropped_events: 0,
            dropped_frames: 5,
            health: softworm_runtime::Health {
                recording: softworm_runtime::RecordingHealth {
                    state: RecordingState::Ok,
                    detail: String::new(),
                },
                ..Default::default()
            },
        }
    }

    #[test]
    fn snapshot_to_topics() {
        let s = snapshot();
        let names = segment_names(&s);
        assert_eq!(names, ["rear_anchor", "extender"]);
        let p = pressures(&s, &names);
        assert_eq!(p[0].0.header.frame_id, "rear_anchor");
        assert_eq!((p[0].0.fluid_pressure, p[0].1.fluid_pressure), (40e3, 41e3));
        assert!(p[1].0.fluid_pressure.is_nan(), "no reading stays NaN");
        assert_eq!(p[0].0.header.stamp.as_nanos(), 1_500_000_000);
        let w = worm_state(&s, &names, "wormd");
        assert_eq!(
            (w.lifecycle_id, w.goal_id, w.goal_kind.as_str()),
            (3, 4, "crawl")
        );
        assert_eq!(w.distance_source, WormState::DISTANCE_SIM_TRUTH);
        assert_eq!(w.segments[1].name, "extender");
        assert!(w.segments[1].vented && !w.link_connected);
        let d = diagnostics(
            &s,
            "wormd",
            &RecordingInfo {
                target: "/var/log/worm".into(),
            },
            &Hardware::default(),
        );
        let by = |n: &str| {
            d.status
                .iter()
                .find(|x| x.name == format!("wormd: {n}"))
                .unwrap()
        };
        assert_eq!(by("control loop").level, DiagnosticStatus::OK);
        assert!(
            by("control loop")
                .values
                .iter()
                .any(|kv| kv.key == "period_p99_us" && kv.value == "1200.0")
        );
        assert_eq!(
            by("link").level,
            DiagnosticStatus::ERROR,
            "active without samples"
        );
        assert!(by("link").values.iter().any(|kv| kv.key == "crc_errors"));
        assert_eq!(by("gait").level, DiagnosticStatus::ERROR);
        assert_eq!(by("recording").level, DiagnosticStatus::WARN);
        assert!(
            by("recording")
                .message
                .contains("/var/log/worm: 5 frames dropped")
        );
    }

    #[test]
    fn each_segment_has_a_status_by_board_and_channel_whose_level_moves_with_it() {
        let mut s = snapshot();
        s.faults.clear();
        let hw = Hardware {
            board: "serial:/dev/ttyACM0".into(),
            segments: vec![
                SegmentHardware {
                    channel: 0,
                    max_pressure_pa: 150e3,
                },
                SegmentHardware {
                    channel: 3,
                    max_pressure_pa: 120e3,
                },
            ],
        };
        let seg = |s: &Snapshot, n: &str| {
            diagnostics(s, "wormd", &RecordingInfo::default(), &hw)
                .status
                .into_iter()
                .find(|x| x.name == format!("wormd: segment {n}"))
                .unwrap()
        };
        let rear = seg(&s, "rear_anchor");
        assert_eq!(rear.hardware_id, "serial:/dev/ttyACM0 channel 0");
        assert_eq!(rear.level, DiagnosticStatus::OK, "{}", rear.message);
        assert!(
            rear.values
                .iter()
                .any(|kv| kv.key == "limit_kpa" && kv.value == "150.00")
        );
        let ext = seg(&s, "extender");
        assert_eq!(ext.hardware_id, "serial:/dev/ttyACM0 channel 3");
        assert_eq!(ext.level, DiagnosticStatus::WARN, "active, no reading");
        s.segments[0].pressure_pa = 145e3;
        assert_eq!(seg(&s, "rear_anchor").level, DiagnosticStatus::WARN);
        s.faults = vec!["over-pressure on rear anchor: 151.0 kPa > limit 150.0 kPa".into()];
        let rear = seg(&s, "rear_anchor");
        assert_eq!(rear.level, DiagnosticStatus::ERROR);
        assert!(rear.message.contains("over-pressure"), "{}", rear.message);
        let two = ["anchor".to_string(), "rear anchor".to_string()];
        assert_eq!(owner("leak on rear anchor: ...", &two), Some(1));
        assert_eq!(owner("leak on anchor: ...", &two), Some(0));
        assert_eq!(owner("supply pressure lost", &two), None);
        assert!(names("extender did not settle at 60.0 kPa", "Extender"));
        assert!(!names("extenders did not settle", "extender"));
        s.faults.clear();
        s.segments[0].pressure_pa = 10e3;
        assert_eq!(seg(&s, "rear_anchor").level, DiagnosticStatus::OK);
        let link = diagnostics(&s, "wormd", &RecordingInfo::default(), &hw)
            .status
            .into_iter()
            .find(|x| x.name == "wormd: link")
            .unwrap();
        assert_eq!(link.hardware_id, "serial:/dev/ttyACM0");
    }

    #[test]
    fn supervision_shows_on_diagnostics_at_the_right_level() {
        use softworm_runtime::{SurfaceHealth, SurfaceState};
        let mut s = snapshot();
        let rec = RecordingInfo::default();
        let level = |s: &Snapshot, n: &str| {
            let d = diagnostics(s, "wormd", &rec, &Hardware::default());
            let st = d
                .status
                .into_iter()
                .find(|x| x.name == format!("wormd: {n}"))
                .unwrap();
            (st.level, st.message)
        };
        assert_eq!(level(&s, "supervision").0, DiagnosticStatus::OK);
        s.health.recording.state = RecordingState::DiskFull;
        s.health.recording.detail = "No space left on device".into();
        let (l, m) = level(&s, "recording");
        assert_eq!(l, DiagnosticStatus::ERROR);
        assert!(
            m.contains("disk full") && m.contains("No space left"),
            "{m}"
        );
        s.health.surfaces = vec![SurfaceHealth {
            name: "ros",
            state: SurfaceState::Restarting,
            restarts: 1,
            last_error: "the DDS participant died".into(),
        }];
        let (l, m) = level(&s, "supervision");
        assert_eq!(l, DiagnosticStatus::ERROR);
        assert!(m.contains("ros restarting") && m.contains("DDS"), "{m}");
        s.health.surfaces[0].state = SurfaceState::Up;
        assert_eq!(
            level(&s, "supervision").0,
            DiagnosticStatus::WARN,
            "restarted once"
        );
        s.timing.stalls = 2;
        s.timing.longest_s = 2.0;
        let (l, m) = level(&s, "control loop");
        assert_eq!(l, DiagnosticStatus::WARN);
        assert!(
            m.contains("stalled 2 times") && m.contains("2000.0 ms"),
            "{m}"
        );
        s.health.fatal = Some("the control thread panicked".into());
        assert_eq!(level(&s, "control loop").0, DiagnosticStatus::ERROR);
        let w = worm_state(&s, &segment_names(&s), "wormd");
        assert_eq!(
            (
                w.recording_state.as_str(),
                w.loop_stalls,
                w.surface_restarts[0]
            ),
            ("disk full", 2, 1)
        );
        assert_eq!(w.fatal, "the control thread panicked");
    }

    fn tunables() -> Tunables {
        Tunables {
            stroke_m: 5e-3,
            rate_limit_pa_per_s: 200e3,
            settle_dwell_s: 0.1,
            settle_band_pa: 2e3,
            friction_safety_factor: 1.5,
            gait_mode: GaitMode::Sequential,
        }
    }

    #[test]
    fn tunables_by_parameter_name() {
        let t = tunables();
        for p in PARAMETERS {
            let want = match tunable(&t, p).unwrap() {
                ParamValue::Double(v) => ParamValue::Double(v * 2.0),
                ParamValue::Text(_) => ParamValue::Text("timed".into()),
            };
            let n = with_tunable(&t, p, &want).unwrap();
            assert_eq!(tunable(&n, p), Some(want), "{p}");
        }
        assert!(tunable(&t, "gain").is_none());
        let e = with_tunable(&t, "stroke_m", &ParamValue::Double(f64::NAN)).unwrap_err();
        assert!(e.contains("finite"), "{e}");
        let e = with_tunable(&t, "gain", &ParamValue::Double(1.0)).unwrap_err();
        assert!(e.contains("stroke_m"), "{e}");
        let e = with_tunable(&t, "gait_mode", &ParamValue::Text("fast".into())).unwrap_err();
        assert!(e.contains("sequential") && e.contains("\"fast\""), "{e}");
        let e = with_tunable(&t, "gait_mode", &ParamValue::Double(1.0)).unwrap_err();
        assert!(e.contains("string"), "{e}");
        let e = with_tunable(&t, "stroke_m", &ParamValue::Text("5".into())).unwrap_err();
        assert!(e.contains("double"), "{e}");
    }

    #[test]
    fn a_cancelled_result_says_it_ended_safely() {
        let r = GoalResult {
            id: 1,
            kind: GoalKind::Crawl,
            success: false,
            canceled: true,
            distance_m: 0.01,
            cycles: 1,
            attempts: 0,
            twist_angle_rad: 0.0,
            message: "canceled".into(),
        };
        let c = crawl_result(&r);
        assert!(c.message.contains("safe state"), "{}", c.message);
        assert!(!c.success);
    }
}
