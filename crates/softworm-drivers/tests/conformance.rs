//! The conformance suite against the simulated plant, the serial driver and the SLCAN
//! driver (both talking to the workspace's VirtualBoard over a real pty pair), and SocketCAN
//! where a `vcan0` exists.

mod support;

use softworm_drivers::conformance::{self, Config, DriverHarness};
use softworm_drivers::{
    BoardDriver, DriverConfig, LinkError, SerialTransport, SlcanTransport, SocketCanTransport,
    Transport,
};
use softworm_firmware_proto::NodeId;
use std::time::Duration;
use support::{PlantHarness, PtyBoard, Wire, runtime};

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
    // One driver run at a time: three real-time pty links at once on two cores can starve a
    // board past the driver's 250 ms silence limit, which is load, not conformance.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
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

impl conformance::RigHarness for BrokenRig {
    fn rig(&mut self) -> &mut dyn softworm_hal::PressureRig {
        self
    }
    fn wait(&mut self, seconds: f64) {
        self.t += seconds;
    }
    fn limit_policy(&self) -> conformance::LimitPolicy {
        conformance::LimitPolicy::Rejects(vec![100e3; 4])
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
