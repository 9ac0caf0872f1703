//! The driver against a protocol 1.1 and a 1.0 virtual board over real pseudo-terminals:
//! version negotiation, capabilities and the refusal of a configuration beyond them, and the
//! checked CAN form keeping corrupted SLCAN hex from becoming a wrong set-point or reading.

mod support;

use softworm_drivers::{
    BoardDriver, CapabilityError, ConnectionState, DriverConfig, DriverError, SerialTransport,
    SlcanTransport, Transport,
};
use softworm_firmware_proto::{NodeId, Pressure};
use softworm_hal::{Command, PressureRig};
use softworm_rig::{BoardConfig, RigFaults};
use std::time::{Duration, Instant};
use support::{BoardOptions, PtyBoard, Wire, eventually, runtime};

const LONG: Duration = Duration::from_secs(15);

fn node() -> NodeId {
    NodeId::new(2).unwrap()
}

fn transport(wire: Wire, path: &std::path::Path) -> Box<dyn Transport> {
    match wire {
        Wire::Serial => Box::new(SerialTransport::new(path)),
        Wire::Slcan(n) => Box::new(SlcanTransport::new(path, n)),
    }
}

fn command(ch0_pa: f64, ch1_pa: f64) -> Command {
    let mut c = Command::VENT_ALL;
    c.vent_mask &= !0b11;
    c.setpoint_pa[0] = ch0_pa;
    c.setpoint_pa[1] = ch1_pa;
    c
}

#[test]
fn a_1_1_board_reports_capabilities_and_gets_the_check_on_can_only() {
    for wire in [Wire::Slcan(node()), Wire::Serial] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("board");
        let board = PtyBoard::start(&path, wire);
        let rt = runtime();
        let driver = BoardDriver::spawn_on(
            rt.handle(),
            transport(wire, &path),
            DriverConfig::uniform(4, 150e3),
        )
        .unwrap();
        rt.block_on(driver.wait_connected(LONG)).unwrap();
        let caps = driver
            .capabilities()
            .expect("a 1.1 board reports capabilities");
        assert_eq!(caps.channels.len(), 4, "{wire:?}");
        assert!(
            caps.channels
                .iter()
                .all(|c| c.max_pressure_pa == 300e3 && c.regulator)
        );
        assert_eq!((caps.max_sample_rate_hz, caps.vacuum_limit_pa), (1000, 0.0));
        assert!(caps.can_check);
        let stats = driver.stats();
        assert_eq!(stats.board_protocol, Some((1, 1)));
        assert_eq!(stats.can_check, matches!(wire, Wire::Slcan(_)), "{wire:?}");
        let mut rig = driver.rig();
        rig.send(&command(40e3, 0.0)).unwrap();
        assert!(eventually(LONG, || rig
            .poll()
            .ok()
            .flatten()
            .and_then(|s| s.pressure_pa[0])
            .is_some_and(|p| p > 30e3)));
        assert_eq!(board.count(|c| &c.configures), 4);
        if matches!(wire, Wire::Slcan(_)) {
            // Nothing the board sent was dropped for lacking the check after the switch
            // but the few frames in flight at that moment.
            let s = driver.stats().link;
            assert_eq!(s.check_errors, 0, "{s:#?}");
            assert!(s.unchecked < 10, "{s:#?}");
        }
        rt.block_on(driver.shutdown());
    }
}

#[test]
fn a_1_0_board_is_driven_as_before() {
    for wire in [Wire::Slcan(node()), Wire::Serial] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("board");
        let opts = BoardOptions {
            cfg: BoardConfig::default().protocol_1_0(),
            ..BoardOptions::default()
        };
        let board = PtyBoard::start_with(&path, wire, opts);
        let rt = runtime();
        let driver = BoardDriver::spawn_on(
            rt.handle(),
            transport(wire, &path),
            DriverConfig::uniform(4, 150e3),
        )
        .unwrap();
        rt.block_on(driver.wait_connected(LONG)).unwrap();
        assert_eq!(driver.capabilities(), None);
        let stats = driver.stats();
        assert_eq!(stats.board_protocol, Some((1, 0)));
        assert!(!stats.can_check);
        let mut rig = driver.rig();
        rig.send(&command(40e3, 20e3)).unwrap();
        assert!(eventually(LONG, || rig
            .poll()
            .ok()
            .flatten()
            .and_then(|s| s.pressure_pa[0])
            .is_some_and(|p| p > 30e3)));
        // The driver never sent a 1.1 message the board would have refused.
        let s = driver.stats();
        assert_eq!(s.rejections, 0, "{:?}", s.last_rejection);
        assert_eq!(board.count(|c| &c.configures), 4);
        rt.block_on(driver.shutdown());
    }
}

#[test]
fn a_configuration_beyond_the_board_is_refused_naming_channel_and_limits() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let mut cfg = BoardConfig::default();
    cfg.channel_limits[2] = Some(Pressure::from_pa(120_000));
    let board = PtyBoard::start_with(
        &path,
        Wire::Slcan(node()),
        BoardOptions {
            cfg,
            ..BoardOptions::default()
        },
    );
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SlcanTransport::new(&path, node()),
        DriverConfig::uniform(4, 150e3),
    )
    .unwrap();
    let err = rt.block_on(driver.wait_connected(LONG)).unwrap_err();
    let DriverError::Refused(e) = &err else {
        panic!("{err}")
    };
    assert_eq!(
        *e,
        CapabilityError::OverHardwareLimit {
            channel: 2,
            board_channel: 2,
            requested_pa: 150e3,
            limit_pa: 120e3
        }
    );
    assert!(
        err.to_string()
            .contains("channel 2: max_pressure 150 kPa exceeds the board's hardware limit 120 kPa"),
        "{err}"
    );
    assert!(matches!(driver.state(), ConnectionState::Stopped { .. }));
    assert_eq!(driver.refusal().as_ref(), Some(e));
    // Refused before Configure: the board stayed as after reset (vented, unconfigured).
    assert_eq!(board.count(|c| &c.configures), 0);
    // On a 1.0 board only the channel count is known.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let _board = PtyBoard::start_with(
        &path,
        Wire::Serial,
        BoardOptions {
            cfg: BoardConfig::default().protocol_1_0(),
            ..BoardOptions::default()
        },
    );
    let mut three = DriverConfig::uniform(1, 100e3);
    three.channels[0].board_channel = 3;
    let driver = BoardDriver::spawn_on(rt.handle(), SerialTransport::new(&path), three).unwrap();
    // The paper worm has 4 channels: board channel 3 exists, so this connects, and a 1.0
    // board reports no limits to refuse by.
    rt.block_on(driver.wait_connected(LONG)).unwrap();
    assert_eq!(driver.capabilities(), None);
    rt.block_on(driver.shutdown());
}

/// What one drive over a corrupting SLCAN link saw.
struct CorruptRun {
    corrupted_bytes: u32,
    /// Host samples examined (each new one the host published).
    examined_samples: usize,
    /// Of those, samples whose board time or pressures the board never sent.
    wrong_readings: usize,
    wrong_setpoints: Vec<[Option<f64>; 4]>,
    check_errors: u64,
}

/// Drives channel 0 between 30 and 50 kPa and channel 1 at 40 kPa for `secs` over SLCAN with
/// the rig's `corrupt` fault at `prob` per byte (both directions), comparing every reading
/// the host gets with what the board sent, and every set-point the board applied with what
/// the host commanded.
fn corrupt_run(cfg: BoardConfig, prob: f64, secs: f64) -> CorruptRun {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let faults = RigFaults {
        corrupt_byte_prob: prob,
        seed: 7,
        ..RigFaults::default()
    };
    let board = PtyBoard::start_with(&path, Wire::Slcan(node()), BoardOptions { cfg, faults });
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SlcanTransport::new(&path, node()),
        DriverConfig::uniform(4, 150e3),
    )
    .unwrap();
    rt.block_on(driver.wait_connected(LONG)).unwrap();
    let mut rig = driver.rig();
    let start = Instant::now();
    let mut last_seq = None;
    let (mut compared, mut wrong) = (0, 0);
    let mut next_change = 0.0;
    let mut high = false;
    while start.elapsed().as_secs_f64() < secs {
        let t = start.elapsed().as_secs_f64();
        if t >= next_change {
            high = !high;
            let _ = rig.send(&command(if high { 50e3 } else { 30e3 }, 40e3));
            next_change = t + 0.1;
        }
        let stats = driver.stats();
        // Board times map to host times one to one only within the first connection.
        let first_connection = stats.connects == 1 && stats.disconnects == 0;
        if let Ok(Some(s)) = rig.poll()
            && first_connection
            && last_seq != Some(s.seq)
        {
            last_seq = Some(s.seq);
            let board_us = (s.time_s * 1e6).round() as u32;
            compared += 1;
            match board.counters.sent_samples.lock().unwrap().get(&board_us) {
                Some(sent) => {
                    let ok = (0..4).all(|c| s.pressure_pa[c] == sent[c].to_pa_f64());
                    wrong += usize::from(!ok);
                }
                // No sample with that board time was sent: the time itself was wrong (and
                // once a wrong time is taken, the widened clock stays off).
                None => wrong += 1,
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let allowed = |v: Option<f64>, ok: &[f64]| v.is_none_or(|p| ok.contains(&p));
    let wrong_setpoints = board
        .counters
        .applied
        .lock()
        .unwrap()
        .iter()
        .filter(|a| {
            !(allowed(a[0], &[30e3, 50e3])
                && allowed(a[1], &[40e3])
                && a[2].is_none()
                && a[3].is_none())
        })
        .copied()
        .collect();
    let stats = driver.stats();
    eprintln!(
        "corrupt {prob}: {} bytes corrupted, {compared} samples examined, {wrong} wrong, \
         connects {}, disconnects {}, link {:?}",
        board.count(|c| &c.corrupted_bytes),
        stats.connects,
        stats.disconnects,
        stats.link
    );
    let run = CorruptRun {
        corrupted_bytes: board.count(|c| &c.corrupted_bytes),
        examined_samples: compared,
        wrong_readings: wrong,
        wrong_setpoints,
        check_errors: driver.stats().link.check_errors,
    };
    rt.block_on(driver.shutdown());
    run
}

#[test]
fn corrupted_slcan_hex_is_rejected_and_counted_with_the_check() {
    let run = corrupt_run(BoardConfig::default(), 0.005, 4.0);
    assert!(run.corrupted_bytes > 100, "{}", run.corrupted_bytes);
    assert!(run.examined_samples > 200, "{}", run.examined_samples);
    assert_eq!(run.wrong_readings, 0, "wrong readings reached the host");
    assert!(
        run.wrong_setpoints.is_empty(),
        "the board applied set-points nobody sent: {:?}",
        run.wrong_setpoints
    );
    assert!(run.check_errors > 0, "no corrupted frame was caught");
}

#[test]
fn without_the_check_a_1_0_board_lets_corrupted_hex_through() {
    // The contrast that shows the test above can fail: the same link, a 1.0 board.
    let run = corrupt_run(BoardConfig::default().protocol_1_0(), 0.005, 4.0);
    assert!(run.corrupted_bytes > 100, "{}", run.corrupted_bytes);
    assert!(run.examined_samples > 200, "{}", run.examined_samples);
    assert!(
        run.wrong_readings > 0 || !run.wrong_setpoints.is_empty(),
        "corruption never got through unchecked: {} samples examined",
        run.examined_samples
    );
}

#[test]
fn reset_board_resets_a_1_1_board_and_is_refused_for_a_1_0_one() {
    let rt = runtime();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let board = PtyBoard::start(&path, Wire::Serial);
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SerialTransport::new(&path),
        DriverConfig {
            // The link alone: these waits do not poll as a controller would.
            liveness_timeout: None,
            ..DriverConfig::uniform(4, 150e3)
        },
    )
    .unwrap();
    rt.block_on(driver.wait_connected(LONG)).unwrap();
    let mut rig = driver.rig();
    rig.send(&command(40e3, 0.0)).unwrap();
    let up = |rig: &mut softworm_drivers::DriverRig| {
        eventually(LONG, || {
            rig.poll()
                .ok()
                .flatten()
                .and_then(|s| s.pressure_pa[0])
                .is_some_and(|p| p > 30e3)
        })
    };
    assert!(up(&mut rig));
    assert_eq!(board.count(|c| &c.configures), 4);
    driver.reset_board().unwrap();
    // The board resets (UNCONFIGURED): the driver reconnects and configures it again.
    assert!(eventually(LONG, || board.count(|c| &c.configures) == 8
        && rig.is_connected()));
    let stats = driver.stats();
    assert_eq!(stats.resets, 1);
    assert!(stats.reconnects >= 1, "{stats:#?}");
    // The rig says once that the board vented (it reset); the controller sends again.
    assert!(eventually(LONG, || matches!(
        rig.poll(),
        Err(softworm_hal::RigError::Vented(why)) if why.contains("reset")
    )));
    rig.send(&command(40e3, 0.0)).unwrap();
    // The board vented at the reset, then got the set-point again.
    let vented_then_set = || {
        let log = board.counters.applied.lock().unwrap();
        let set = |a: &[Option<f64>; 4]| a[0] == Some(40e3);
        let first = log.iter().position(set);
        let vent = first.and_then(|i| log[i..].iter().position(|a| a[0].is_none()).map(|j| i + j));
        vent.is_some_and(|v| log[v..].iter().any(set))
    };
    assert!(
        eventually(LONG, vented_then_set),
        "{:?}",
        board.counters.applied.lock().unwrap()
    );
    assert!(up(&mut rig));
    rt.block_on(driver.shutdown());

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let _old = PtyBoard::start_with(
        &path,
        Wire::Serial,
        BoardOptions {
            cfg: BoardConfig::default().protocol_1_0(),
            ..BoardOptions::default()
        },
    );
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SerialTransport::new(&path),
        DriverConfig::uniform(4, 150e3),
    )
    .unwrap();
    rt.block_on(driver.wait_connected(LONG)).unwrap();
    let e = driver.reset_board().unwrap_err().to_string();
    assert!(e.contains("protocol 1.0, which has no Reset"), "{e}");
    assert_eq!(driver.stats().resets, 0);
    rt.block_on(driver.shutdown());
}
