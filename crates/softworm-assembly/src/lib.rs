#![doc = include_str!("../README.md")]

use softworm_config::Scenario;
use softworm_drivers::{
    BoardBackend, ChannelConfig, DriverConfig, SerialTransport, SlcanTransport, SocketCanTransport,
    Transport, TransportFactory,
};
use softworm_firmware_proto::NodeId;
use softworm_hal::RigBackend;
use softworm_runtime::{FrameSink, RealtimePolicy, RuntimeConfig, Supervision, TestHooks};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

/// Why a robot and rig could not be assembled; each message says what to fix.
#[derive(Debug, thiserror::Error)]
pub enum AssemblyError {
    /// The simulated rig's lines could not be measured (the step test on the plant).
    #[error("the timed gait: {0}")]
    StepTest(#[from] softworm_config::StepTestError),
    /// The controller cannot plan with this robot.
    #[error("the gait cannot be planned: {0}")]
    Plan(String),
    /// The board driver's configuration is unusable.
    #[error("{0}")]
    Driver(String),
}

/// The link to a valve board.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoardLink {
    /// A serial port (USB CDC, UART).
    Serial,
    /// A serial-line CAN adapter (Lawicel SLCAN).
    Slcan,
    /// A SocketCAN interface.
    SocketCan,
}

/// What the controller drives.
#[derive(Clone, Debug, PartialEq)]
pub enum RigChoice {
    /// The scenario's simulated plant, in real time.
    Sim,
    /// A valve board (real, or `wormctl rig`).
    Board {
        /// The link kind.
        link: BoardLink,
        /// The device path or interface name.
        device: String,
        /// The board's node id (CAN links).
        node: NodeId,
        /// How long the driver waits for the board's hello before it says so (s).
        connect_timeout_s: f64,
    },
}

impl RigChoice {
    /// Whether the controller drives the scenario's simulated plant.
    pub fn is_sim(&self) -> bool {
        matches!(self, Self::Sim)
    }
}

/// What the simulated rig's step test measured, for the shell to log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Readied {
    /// The supply-line lags (fill, vent; s, by role), when they were measured here.
    pub measured_lags_s: Option<([f64; 4], [f64; 4])>,
    /// Whether the supply lines were taken from the simulated rig's tubing here.
    pub lines_from_tubing: bool,
}

/// Readies the robot for its rig before anything is connected. On the simulated worm the
/// timed gait's supply-line lags are measured as a lab would, by a step test on the rig (the
/// plant), whatever the gait mode (a runtime parameter may switch to the timed gait later),
/// and its lines come from the tubing, unless the scenario gives them; a board's must be
/// given (`gait.line_time_ms`, `gait.line_volume_ml`) or a timed plan is refused. Then the
/// controller must be able to plan with the robot (the twister's angles included).
pub fn ready_robot(sc: &mut Scenario, rig: &RigChoice) -> Result<Readied, AssemblyError> {
    let mut out = Readied::default();
    if rig.is_sim()
        && sc
            .gait
            .line_time_s
            .iter()
            .chain(&sc.gait.vent_time_s)
            .all(|t| *t == 0.0)
    {
        let lags = softworm_config::line_time_constants(sc)?;
        (sc.gait.line_time_s, sc.gait.vent_time_s) = lags;
        out.measured_lags_s = Some(lags);
    }
    if rig.is_sim() && sc.gait.supply_lines.iter().all(Option::is_none) {
        sc.gait.supply_lines = softworm_config::supply_lines(sc);
        out.lines_from_tubing = true;
    }
    let ctl = softworm_control::Controller::new(&sc.segments, sc.gait.clone());
    if let Some(f) = ctl.status().fault {
        return Err(AssemblyError::Plan(f.to_string()));
    }
    Ok(out)
}

/// The control loop's settings that are not the robot's.
pub struct LoopSettings {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Simulated-time speed (1 on a board).
    pub speed: f64,
    /// SCHED_FIFO, memory locking, spinning.
    pub realtime: RealtimePolicy,
    /// Stall and session thresholds.
    pub supervision: Supervision,
    /// Faults injected on purpose (tests only).
    pub test_hooks: TestHooks,
    /// The recording's sink from the first step, if any (a daemon may attach one later).
    pub recorder: Option<Box<dyn FrameSink>>,
}

/// The runtime's configuration for `sc` under `settings` (no autostart: the shell drives the
/// lifecycle).
pub fn runtime_config(sc: &Scenario, settings: LoopSettings) -> RuntimeConfig {
    RuntimeConfig {
        segments: sc.segments.clone(),
        gait: sc.gait.clone(),
        rate_hz: settings.rate_hz,
        speed: settings.speed,
        realtime: settings.realtime,
        recorder: settings.recorder,
        autostart: false,
        supervision: settings.supervision,
        test_hooks: settings.test_hooks,
    }
}

/// The rig backend for `rig`: the simulated plant of `sc`, or the board driver with one
/// channel per segment at the segment's pressure limit, heartbeating the board only while
/// the control loop polls it (`supervision`'s stall threshold), its threads just below the
/// control loop's SCHED_FIFO priority when it has one.
pub fn backend(
    sc: &Scenario,
    rig: &RigChoice,
    realtime: RealtimePolicy,
    supervision: &Supervision,
) -> Result<Box<dyn RigBackend>, AssemblyError> {
    let RigChoice::Board {
        link,
        device,
        node,
        connect_timeout_s,
    } = rig.clone()
    else {
        return Ok(Box::new(softworm_runtime::SimBackend::new(
            sc.plant.clone(),
        )));
    };
    if !(connect_timeout_s.is_finite() && connect_timeout_s > 0.0) {
        return Err(AssemblyError::Driver(format!(
            "the connect timeout must be a positive number of seconds, got {connect_timeout_s}"
        )));
    }
    let make: TransportFactory = Box::new(move || -> Box<dyn Transport> {
        match link {
            BoardLink::Serial => Box::new(SerialTransport::new(&device)),
            BoardLink::Slcan => Box::new(SlcanTransport::new(&device, node)),
            BoardLink::SocketCan => Box::new(SocketCanTransport::new(&device, node)),
        }
    });
    let mut cfg = driver_config(&sc.segments);
    // The driver heartbeats the board only while the control loop polls it.
    cfg.liveness_timeout = Some(Duration::from_secs_f64(supervision.stall_timeout_s));
    cfg.validate()
        .map_err(|e| AssemblyError::Driver(e.to_string()))?;
    let mut backend = BoardBackend::new(make, cfg, Duration::from_secs_f64(connect_timeout_s));
    if realtime.fifo_priority > 0 {
        // The heartbeat and reader threads must not starve (the board vents after 300 ms of
        // silence): just below the control loop. Refusal is said by the loop.
        let prio = realtime.fifo_priority.saturating_sub(10).max(1);
        backend = backend.on_thread_start(Arc::new(move || {
            let _ = softworm_runtime::promote_current_thread(prio);
        }));
    }
    Ok(Box::new(backend))
}

/// The board driver's channels: one per segment, on the segment's board channel, at its
/// pressure limit (the driver refuses anything above it).
pub fn driver_config(segments: &[softworm_control::SegmentSpec]) -> DriverConfig {
    DriverConfig::new(
        segments
            .iter()
            .map(|s| ChannelConfig {
                board_channel: s.channel as u8,
                max_pressure_pa: s.max_pressure_pa,
            })
            .collect(),
    )
}

/// Every segment's declared actuator (the controller's, in the tube it works in) as actuator
/// TOML text, by segment name, for the recording's `softworm.actuators` record.
pub fn declared_actuators(segments: &[softworm_control::SegmentSpec]) -> BTreeMap<String, String> {
    segments
        .iter()
        .map(|s| {
            let mut file = softworm_formats::ActuatorFile::from_params(&s.actuator);
            file.name = Some(s.name.clone());
            (s.name.clone(), softworm_formats::to_toml(&file))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use softworm_control::GaitMode;

    fn board() -> RigChoice {
        RigChoice::Board {
            link: BoardLink::Serial,
            device: "/dev/null".into(),
            node: NodeId::new(0).unwrap(),
            connect_timeout_s: 5.0,
        }
    }

    #[test]
    fn the_simulated_worm_gets_its_rig_s_lines_and_lags_and_a_board_must_give_them() {
        let mut sc = Scenario::paper_worm();
        sc.gait.mode = GaitMode::Timed;
        let expected = softworm_config::line_time_constants(&sc).unwrap();
        let mut sim = sc.clone();
        let r = ready_robot(&mut sim, &RigChoice::Sim).unwrap();
        assert_eq!(r.measured_lags_s, Some(expected));
        assert!(r.lines_from_tubing);
        assert_eq!(sim.gait.supply_lines, softworm_config::supply_lines(&sc));
        assert!(sim.gait.line_time_s[0] > 0.0);
        // A board's timed gait without its lags cannot be planned, before anything connects.
        let mut b = sc.clone();
        let e = ready_robot(&mut b, &board()).unwrap_err();
        assert!(
            matches!(&e, AssemblyError::Plan(m) if m.contains("lag is not known")),
            "{e}"
        );
        // The sequential gait needs none; nothing is measured for a board.
        let mut seq = Scenario::paper_worm();
        let r = ready_robot(&mut seq, &board()).unwrap();
        assert_eq!(r, Readied::default());
        assert_eq!(seq.gait.line_time_s, [0.0; 4]);
    }

    #[test]
    fn lags_and_lines_the_scenario_gives_are_kept_on_the_simulated_worm() {
        let mut sc = Scenario::paper_worm();
        sc.gait.mode = GaitMode::Timed;
        sc.gait.line_time_s = [0.05, 0.04, 0.05, 0.0];
        sc.gait.vent_time_s = [0.08, 0.03, 0.08, 0.0];
        let lines = softworm_config::supply_lines(&sc);
        sc.gait.supply_lines = lines;
        sc.gait.supply_lines[1] = None;
        let given = sc.gait.clone();
        let r = ready_robot(&mut sc, &RigChoice::Sim).unwrap();
        assert_eq!(r, Readied::default());
        assert_eq!(sc.gait.line_time_s, given.line_time_s);
        assert_eq!(sc.gait.supply_lines, given.supply_lines);
    }

    #[test]
    fn a_board_backend_with_a_connect_timeout_that_is_no_time_is_refused() {
        let sc = Scenario::paper_worm();
        for t in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let rig = match board() {
                RigChoice::Board {
                    link, device, node, ..
                } => RigChoice::Board {
                    link,
                    device,
                    node,
                    connect_timeout_s: t,
                },
                RigChoice::Sim => unreachable!(),
            };
            let e = backend(&sc, &rig, RealtimePolicy::OFF, &Supervision::default())
                .err()
                .expect("refused");
            assert!(e.to_string().contains("connect timeout"), "{e}");
        }
        assert!(
            backend(
                &sc,
                &RigChoice::Sim,
                RealtimePolicy::OFF,
                &Supervision::default()
            )
            .is_ok()
        );
    }
}
