//! The conformance suite (`softworm-conformance`) against every `PressureRig` there is: the
//! simulated plant in simulated time; the rigs the runtime opens through its backends, as
//! `wormd` and `wormctl drive` drive them (the simulated plant in real time, a board behind
//! the driver over serial and SLCAN), each bare and behind the runtime's limits
//! (`LimitedRig`); the driver's own rig over serial, SLCAN (protocol 1.1 and 1.0) and
//! SocketCAN where a `vcan0` exists (else "skipped: no vcan"). Every board is the
//! workspace's VirtualBoard on a real pseudo-terminal.

#[path = "../../softworm-drivers/tests/support/mod.rs"]
mod support;

use softworm_conformance::{self as conformance, BackendHarness, Config, LimitPolicy, RigHarness};
use softworm_drivers::{
    BoardBackend, BoardDriver, ChannelConfig, DriverConfig, DriverRig, LinkError, SerialTransport,
    SlcanTransport, SocketCanTransport, Transport, TransportFactory,
};
use softworm_firmware_proto::NodeId;
use softworm_hal::{MAX_CHANNELS, PressureRig};
use softworm_plant::{Plant, PlantConfig};
use softworm_runtime::{ChannelLimit, LimitedRig, SimBackend};
use std::time::{Duration, Instant};
use support::{PtyBoard, Wire, runtime};

/// The simulated plant, in simulated time.
struct PlantHarness {
    plant: Plant,
}

impl PlantHarness {
    fn paper_worm() -> PlantHarness {
        PlantHarness {
            plant: Plant::new(PlantConfig::paper_worm()).expect("paper worm builds"),
        }
    }
}

impl RigHarness for PlantHarness {
    fn rig(&mut self) -> &mut dyn PressureRig {
        &mut self.plant
    }
    fn wait(&mut self, seconds: f64) {
        self.plant.advance(seconds);
    }
    /// The plant accepts any set-point; the pressure cannot exceed its supply.
    fn limit_policy(&self) -> LimitPolicy {
        LimitPolicy::Clamps(self.plant.config().supply_pa)
    }
    fn expected_channels(&self) -> Option<usize> {
        Some(4)
    }
    /// Gauge pressure from venting (0) up to the supply.
    fn pressure_range_pa(&self) -> Option<(f64, f64)> {
        Some((0.0, self.plant.config().supply_pa))
    }
}

/// A harness around a [`DriverRig`]: real time, the driver's per-channel limits (rejected).
///
/// The driver's runtime must run on other threads than the caller's (e.g. a multi-thread
/// runtime), since [`RigHarness::wait`] sleeps the calling thread.
struct DriverHarness {
    rig: DriverRig,
}

impl DriverHarness {
    /// Wraps `rig`, waiting up to `timeout` for it to connect.
    fn new(rig: DriverRig, timeout: Duration) -> Result<DriverHarness, String> {
        let start = Instant::now();
        while !rig.is_connected() {
            if start.elapsed() > timeout {
                return Err(format!(
                    "rig not connected after {timeout:?}: {}",
                    rig.state()
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(DriverHarness { rig })
    }

    /// The rig (for its statistics).
    #[allow(dead_code)]
    fn driver_rig(&self) -> &DriverRig {
        &self.rig
    }
}

impl RigHarness for DriverHarness {
    fn rig(&mut self) -> &mut dyn PressureRig {
        &mut self.rig
    }

    fn wait(&mut self, seconds: f64) {
        std::thread::sleep(Duration::from_secs_f64(seconds.max(0.0)));
    }

    fn limit_policy(&self) -> LimitPolicy {
        LimitPolicy::Rejects(self.rig.limits_pa())
    }

    fn expected_channels(&self) -> Option<usize> {
        Some(self.rig.limits_pa().len())
    }

    fn pressure_range_pa(&self) -> Option<(f64, f64)> {
        let caps = self.rig.capabilities()?;
        let hi = caps
            .channels
            .iter()
            .map(|c| c.max_pressure_pa)
            .fold(f64::NEG_INFINITY, f64::max);
        Some((caps.vacuum_limit_pa, hi))
    }
}

#[test]
fn plant_passes_conformance() {
    let mut h = PlantHarness::paper_worm();
    let report = conformance::run(&mut h, &Config::default());
    eprintln!("plant:\n{report}");
    report.assert_passed();
}

fn run_driver(transport: impl Transport, board: &PtyBoard) {
    run_driver_on(transport, board, true)
}

/// Runs the suite through the driver; `board_1_1`: the 1.1 check `readings_in_range` must
/// have run (not been skipped).
fn run_driver_on(transport: impl Transport, board: &PtyBoard, board_1_1: bool) {
    let _one = one_at_a_time();
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        transport,
        DriverConfig::uniform(4, 150e3).with_sample_rate(200),
    )
    .expect("driver starts");
    let mut h = DriverHarness::new(driver.rig(), Duration::from_secs(10)).expect("connects");
    let report = conformance::run(&mut h, &Config::default());
    let stats = driver.stats();
    eprintln!("{report}\n{stats:#?}");
    report.assert_passed();
    let in_range = report
        .checks
        .iter()
        .find(|c| c.name == "readings_in_range")
        .expect("the 1.1 check runs");
    let skipped = in_range
        .outcome
        .as_ref()
        .is_ok_and(|d| d.starts_with("skipped"));
    assert_eq!(skipped, !board_1_1, "{in_range:?}");
    assert_eq!(stats.disconnects, 0, "no disconnect expected");
    assert_eq!(
        board.count(|c| &c.watchdog_trips),
        0,
        "heartbeats must keep the watchdog from tripping"
    );
    assert!(stats.samples_received > 0 && stats.heartbeats_sent > 0);
    assert!(stats.ack_latency.p50.is_some() && stats.ack_latency.p99.is_some());
    rt.block_on(driver.shutdown());
}

#[test]
fn serial_driver_passes_conformance() {
    let dir = tempfile::tempdir().unwrap();
    let board = PtyBoard::start(&dir.path().join("board"), Wire::Serial);
    run_driver(SerialTransport::new(&board.link), &board);
}

#[test]
fn slcan_driver_passes_conformance() {
    let dir = tempfile::tempdir().unwrap();
    let node = NodeId::new(3).unwrap();
    let board = PtyBoard::start(&dir.path().join("board"), Wire::Slcan(node));
    run_driver(SlcanTransport::new(&board.link, node), &board);
    assert!(board.count(|c| &c.slcan_open) >= 1);
}

#[test]
fn slcan_driver_passes_conformance_against_a_1_0_board() {
    let dir = tempfile::tempdir().unwrap();
    let node = NodeId::new(3).unwrap();
    let opts = support::BoardOptions {
        cfg: softworm_rig::BoardConfig::default().protocol_1_0(),
        ..support::BoardOptions::default()
    };
    let board = PtyBoard::start_with(&dir.path().join("board"), Wire::Slcan(node), opts);
    run_driver_on(SlcanTransport::new(&board.link, node), &board, false);
}

#[test]
fn socketcan_conformance_or_skip() {
    let t = SocketCanTransport::new("vcan0", NodeId::new(3).unwrap());
    match t.open_socket() {
        Err(LinkError::Unsupported(_)) | Err(LinkError::NoSuchInterface(_)) => {
            eprintln!("skipped: no vcan");
        }
        Err(e) => panic!("unexpected error opening vcan0: {e}"),
        Ok(_) => {
            // A vcan bus exists, but nothing here plays the board on it: serve the
            // VirtualBoard on the bus from a thread.
            eprintln!("vcan0 present: running the SocketCAN conformance");
            let _board = support_vcan::serve_vcan("vcan0", NodeId::new(3).unwrap());
            let rt = runtime();
            let driver = BoardDriver::spawn_on(rt.handle(), t, DriverConfig::uniform(4, 150e3))
                .expect("driver starts");
            let mut h =
                DriverHarness::new(driver.rig(), Duration::from_secs(10)).expect("connects");
            let report = conformance::run(&mut h, &Config::default());
            eprintln!("{report}");
            report.assert_passed();
            rt.block_on(driver.shutdown());
        }
    }
}

#[test]
fn socketcan_absence_is_reported_as_unsupported() {
    // On this project's machines the kernel has no SocketCAN at all.
    let t = SocketCanTransport::new("softworm-nope0", NodeId::new(1).unwrap());
    match t.open() {
        Ok(_) => panic!("opened a CAN interface that cannot exist"),
        Err(LinkError::Unsupported(m)) => assert_eq!(m, "no SocketCAN in this kernel"),
        Err(LinkError::NoSuchInterface(name)) => assert_eq!(name, "softworm-nope0"),
        Err(e) => panic!("unexpected error: {e}"),
    }
}

mod support_vcan {
    //! The VirtualBoard on a SocketCAN bus (only used where vcan0 exists).
    use socketcan::{CanSocket, EmbeddedFrame, Socket, StandardId};
    use softworm_firmware_proto::{CanFrame, NodeId};
    use softworm_rig::{BoardConfig, RigFaults, VirtualBoard};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::{Duration, Instant};

    pub struct VcanBoard(Arc<AtomicBool>);
    impl Drop for VcanBoard {
        fn drop(&mut self) {
            self.0.store(true, Ordering::SeqCst);
        }
    }

    pub fn serve_vcan(ifname: &str, node: NodeId) -> VcanBoard {
        let sock = CanSocket::open(ifname).expect("open vcan");
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        std::thread::spawn(move || {
            let cfg = BoardConfig {
                node,
                ..BoardConfig::default()
            };
            let mut board = VirtualBoard::paper_worm(cfg, &RigFaults::default()).unwrap();
            let start = Instant::now();
            while !s2.load(Ordering::SeqCst) {
                let now = start.elapsed().as_secs_f64();
                let mut out = Vec::new();
                if let Ok(socketcan::CanFrame::Data(d)) =
                    sock.read_frame_timeout(Duration::from_millis(1))
                    && let socketcan::Id::Standard(id) = d.id()
                    && let Some(f) = CanFrame::new(id.as_raw(), d.data())
                {
                    out.extend(board.handle_can_frame(now, &f));
                }
                out.extend(board.tick(now));
                for m in out {
                    if let Ok(frames) = board.encode_can_out(&m) {
                        for f in frames.as_slice() {
                            let frame = socketcan::CanDataFrame::new(
                                StandardId::new(f.id).unwrap(),
                                f.payload(),
                            )
                            .unwrap();
                            let _ = sock.write_frame(&frame);
                        }
                    }
                }
            }
        });
        VcanBoard(stop)
    }
}

/// A rig that ignores vent bits and re-sends old samples: the suite must catch both.
struct BrokenRig {
    t: f64,
    cmd: softworm_hal::Command,
}

impl softworm_hal::PressureRig for BrokenRig {
    fn channels(&self) -> usize {
        4
    }
    fn send(&mut self, cmd: &softworm_hal::Command) -> Result<(), softworm_hal::RigError> {
        self.cmd = *cmd;
        Ok(())
    }
    fn poll(&mut self) -> Result<Option<softworm_hal::Sample>, softworm_hal::RigError> {
        let mut p = [None; softworm_hal::MAX_CHANNELS];
        for (i, v) in p.iter_mut().enumerate().take(4) {
            *v = Some(self.cmd.setpoint_pa[i]); // vent bits ignored
        }
        Ok(Some(softworm_hal::Sample {
            time_s: self.t,
            seq: 7, // never increases
            pressure_pa: p,
            supply_pa: None,
            tip_contact: false,
            travel_m: None,
        }))
    }
}

impl RigHarness for BrokenRig {
    fn rig(&mut self) -> &mut dyn softworm_hal::PressureRig {
        self
    }
    fn wait(&mut self, seconds: f64) {
        self.t += seconds;
    }
    fn limit_policy(&self) -> LimitPolicy {
        LimitPolicy::Rejects(vec![100e3; 4])
    }
    /// Claims a range its limits (and readings) exceed.
    fn pressure_range_pa(&self) -> Option<(f64, f64)> {
        Some((0.0, 40e3))
    }
}

#[test]
fn suite_catches_a_broken_rig() {
    let mut h = BrokenRig {
        t: 0.0,
        cmd: softworm_hal::Command::VENT_ALL,
    };
    let report = conformance::run(&mut h, &Config::default());
    eprintln!("broken rig:\n{report}");
    assert!(!report.passed());
    let failed = |name: &str| {
        report
            .checks
            .iter()
            .any(|c| c.name == name && c.outcome.is_err())
    };
    assert!(failed("sample_order"), "{report}");
    assert!(failed("poll_never_blocks"), "{report}");
    assert!(failed("vent_overrides_setpoint"), "{report}");
    assert!(failed("limit"), "{report}");
    assert!(failed("readings_in_range"), "{report}");
}

/// The limits the runtime puts around the rig: 150 kPa and 1,000 kPa/s on every channel
/// the suite uses.
fn limited(inner: Box<dyn PressureRig + Send>) -> Box<dyn PressureRig + Send> {
    let mut limits = [None; MAX_CHANNELS];
    for l in limits.iter_mut().take(4) {
        *l = Some(ChannelLimit {
            max_pa: 150e3,
            max_rate_pa_per_s: 1000e3,
        });
    }
    Box::new(LimitedRig::new(inner, limits))
}

fn sim_backend() -> BackendHarness {
    let cfg = PlantConfig::paper_worm();
    let supply = cfg.supply_pa;
    BackendHarness::connect(Box::new(SimBackend::new(cfg)), LimitPolicy::Clamps(supply))
        .expect("the simulated plant connects")
        .expect_channels(4)
        .expect_range_pa(0.0, supply)
}

fn run_backend(name: &str, mut h: BackendHarness) {
    let report = conformance::run(&mut h, &Config::default());
    eprintln!("{name} ({}):\n{report}", h.describe());
    report.assert_passed();
}

#[test]
fn the_simulated_plant_in_real_time_passes_as_the_runtime_opens_it() {
    run_backend("sim backend", sim_backend());
}

#[test]
fn the_simulated_plant_behind_the_runtime_s_limits_passes() {
    // Above the limit the runtime refuses the command and vents the channel instead (the
    // loop faults on the violation).
    let h = sim_backend()
        .wrap(limited)
        .with_limit_policy(LimitPolicy::Rejects(vec![150e3; 4]));
    run_backend("sim backend, limited", h);
}

/// A board backend on a pty board, as the assembly builds one (`softworm-assembly`).
fn board_backend(board: &PtyBoard, wire: Wire) -> Box<BoardBackend> {
    let link = board.link.clone();
    let make: TransportFactory = Box::new(move || -> Box<dyn Transport> {
        match wire {
            Wire::Serial => Box::new(SerialTransport::new(&link)),
            Wire::Slcan(node) => Box::new(SlcanTransport::new(&link, node)),
        }
    });
    let cfg = DriverConfig::new(
        (0..4)
            .map(|c| ChannelConfig {
                board_channel: c,
                max_pressure_pa: 150e3,
            })
            .collect(),
    )
    .with_sample_rate(200);
    Box::new(BoardBackend::new(make, cfg, Duration::from_secs(10)))
}

fn run_board_backend(wire: Wire, limits: bool) {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let board = PtyBoard::start(&dir.path().join("board"), wire);
    let h = BackendHarness::connect(
        board_backend(&board, wire),
        LimitPolicy::Rejects(vec![150e3; 4]),
    )
    .expect("the board answers")
    .expect_channels(4);
    if limits {
        // The limits refuse (and vent) before the driver would: nothing above 150 kPa
        // reaches the board.
        let h = h
            .wrap(limited)
            .with_limit_policy(LimitPolicy::Rejects(vec![150e3; 4]));
        run_backend("board backend, limited", h);
    } else {
        run_backend("board backend", h);
    }
    assert_eq!(
        board.count(|c| &c.watchdog_trips),
        0,
        "heartbeats must keep the watchdog from tripping"
    );
}

#[test]
fn a_board_over_serial_passes_as_the_runtime_opens_it() {
    run_board_backend(Wire::Serial, false);
}

#[test]
fn a_board_over_slcan_passes_as_the_runtime_opens_it() {
    run_board_backend(Wire::Slcan(NodeId::new(3).unwrap()), false);
}

#[test]
fn a_board_behind_the_runtime_s_limits_passes() {
    run_board_backend(Wire::Serial, true);
}

/// One real-time board run at a time: several real-time pty links at once on two cores can
/// starve a board past the driver's 250 ms silence limit, which is load, not conformance.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}
