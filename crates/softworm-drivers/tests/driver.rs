//! Driver behaviour beyond the conformance suite: reconnection after the board vanishes,
//! recovery from a tripped watchdog, the controller's liveness, channel mapping, local limit
//! rejection. Tests of the link alone turn the liveness check off (`liveness_timeout: None`):
//! their waits do not poll the rig as a controller would.

mod support;

use softworm_drivers::{
    BoardDriver, ChannelConfig, ConnectionState, DriverConfig, SerialTransport, SlcanTransport,
};
use softworm_firmware_proto::{Message, NodeId, Pressure};
use softworm_hal::{Command, PressureRig, RigError};
use std::time::{Duration, Instant};
use support::{PtyBoard, Wire, eventually, runtime};

const LONG: Duration = Duration::from_secs(15);

fn one(ch: usize, pa: f64) -> Command {
    let mut c = Command::VENT_ALL;
    c.vent_mask &= !(1 << ch);
    c.setpoint_pa[ch] = pa;
    c
}

fn reading(rig: &mut softworm_drivers::DriverRig, ch: usize) -> Option<f64> {
    rig.poll().ok().flatten().and_then(|s| s.pressure_pa[ch])
}

#[test]
fn reconnects_after_the_board_restarts_reports_the_vent_and_takes_setpoints_again() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let board = PtyBoard::start(&path, Wire::Serial);
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SerialTransport::new(&path),
        link_only(DriverConfig::uniform(4, 150e3)),
    )
    .unwrap();
    let mut rig = driver.rig();
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    rig.send(&one(1, 40e3)).unwrap();
    assert!(eventually(LONG, || reading(&mut rig, 1).is_some_and(|p| p > 30e3)));

    // The board vanishes (pty closed): the driver notices and reports it.
    drop(board);
    assert!(
        eventually(LONG, || matches!(
            rig.state(),
            ConnectionState::Disconnected { .. }
        )),
        "{}",
        rig.state()
    );
    assert!(matches!(rig.poll(), Err(RigError::Disconnected(_))));

    // A new board (reset: unconfigured, vented) appears under the same path: the rig says
    // once that it vented on its own; the set-point comes back when the controller asks again.
    let board = PtyBoard::start(&path, Wire::Serial);
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    assert!(
        eventually(
            LONG,
            || matches!(rig.poll(), Err(RigError::Vented(why)) if why.contains("reset"))
        ),
        "the reset was not reported"
    );
    rig.send(&one(1, 40e3)).unwrap();
    assert!(
        eventually(LONG, || reading(&mut rig, 1).is_some_and(|p| p > 30e3)),
        "set-point not re-applied"
    );
    let stats = rig.stats();
    assert!(
        stats.disconnects >= 1 && stats.reconnects >= 1,
        "{stats:#?}"
    );
    assert_eq!(board.count(|c| &c.configures), 4);
    assert!(board.count(|c| &c.clear_faults) >= 1);
    let sp = board
        .counters
        .last_setpoints
        .lock()
        .unwrap()
        .last()
        .copied();
    let Some(Message::SetPressures(sp)) = sp else {
        panic!("no SetPressures: {sp:?}")
    };
    assert_eq!(sp.setpoints[1], Pressure::from_pa(40_000));
    rt.block_on(driver.shutdown());
}

/// The link alone: no controller to watch.
fn link_only(mut c: DriverConfig) -> DriverConfig {
    c.liveness_timeout = None;
    c
}

#[test]
fn clears_a_tripped_watchdog_after_a_stall_and_reports_the_vent() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let node = NodeId::new(5).unwrap();
    let board = PtyBoard::start(&path, Wire::Slcan(node));
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SlcanTransport::new(&path, node),
        link_only(DriverConfig::uniform(4, 150e3)),
    )
    .unwrap();
    let mut rig = driver.rig();
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    rig.send(&one(0, 40e3)).unwrap();
    assert!(eventually(LONG, || reading(&mut rig, 0).is_some_and(|p| p > 30e3)));

    // The link stalls for longer than the watchdog: the board vents and latches the trip.
    board.freeze(Duration::from_millis(600));
    assert!(eventually(LONG, || board.count(|c| &c.watchdog_trips) == 1));
    assert!(
        eventually(LONG, || rig.stats().disconnects >= 1),
        "{:#?}",
        rig.stats()
    );
    // After the stall the driver reconnects and clears the trip; the rig says once that the
    // board vented on its own, and nothing comes back until the controller asks again.
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    let mut told = None;
    assert!(
        eventually(LONG, || match rig.poll() {
            Err(RigError::Vented(why)) => {
                told = Some(why);
                true
            }
            _ => false,
        }),
        "{:#?}",
        rig.stats()
    );
    let why = told.unwrap();
    assert!(why.contains("watchdog"), "{why}");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        reading(&mut rig, 0).is_some_and(|p| p < 5e3),
        "the set-point of before stays vented"
    );
    rig.send(&one(0, 40e3)).unwrap();
    assert!(
        eventually(LONG, || reading(&mut rig, 0).is_some_and(|p| p > 30e3)),
        "{:#?}",
        rig.stats()
    );
    assert!(board.count(|c| &c.clear_faults) >= 2);
    assert_eq!(board.count(|c| &c.watchdog_trips), 1);
    rt.block_on(driver.shutdown());
    assert!(board.count(|c| &c.slcan_close) >= 1, "C\\r on close");
}

#[test]
fn a_silence_shorter_than_the_watchdog_resumes_the_board_without_venting() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let board = PtyBoard::start(&path, Wire::Serial);
    let rt = runtime();
    let mut config = link_only(DriverConfig::uniform(4, 150e3));
    // Reopen at once, so that the host's own silence stays well inside the watchdog.
    config.reconnect_period = Duration::from_millis(20);
    let driver = BoardDriver::spawn_on(rt.handle(), SerialTransport::new(&path), config).unwrap();
    let mut rig = driver.rig();
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    assert_eq!(board.count(|c| &c.configures), 4);
    rig.send(&one(0, 60e3)).unwrap();
    assert!(eventually(LONG, || reading(&mut rig, 0).is_some_and(|p| p > 55e3)));

    // The board falls silent for 400 ms (it still hears the host): the driver gives the link
    // up after 250 ms and reopens it.
    board.mute(Duration::from_millis(400));
    assert!(
        eventually(LONG, || rig.stats().disconnects >= 1),
        "{:#?}",
        rig.stats()
    );
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    // Resumed, not re-configured (Configure would have vented the channel) and no trip.
    let stats = rig.stats();
    assert!(stats.resumes >= 1, "{stats:#?}");
    assert_eq!(board.count(|c| &c.configures), 4, "no second Configure");
    assert_eq!(board.count(|c| &c.watchdog_trips), 0);
    let mut lowest = f64::MAX;
    let t = Instant::now();
    while t.elapsed() < Duration::from_millis(300) {
        if let Some(p) = reading(&mut rig, 0) {
            lowest = lowest.min(p);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        lowest > 55e3,
        "the channel kept its pressure: lowest {lowest} Pa"
    );
    rt.block_on(driver.shutdown());
}

#[test]
fn maps_logical_channels_and_rejects_over_limit_locally() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let board = PtyBoard::start(&path, Wire::Serial);
    let rt = runtime();
    let config = link_only(DriverConfig::new(vec![
        ChannelConfig {
            board_channel: 2,
            max_pressure_pa: 60e3,
        },
        ChannelConfig {
            board_channel: 0,
            max_pressure_pa: 120e3,
        },
    ]));
    let driver = BoardDriver::spawn_on(rt.handle(), SerialTransport::new(&path), config).unwrap();
    let mut rig = driver.rig();
    assert_eq!(rig.channels(), 2);
    assert!(eventually(LONG, || rig.is_connected()), "{}", rig.state());
    assert_eq!(board.count(|c| &c.configures), 2);

    // Logical 0 is board channel 2.
    rig.send(&one(0, 45e3)).unwrap();
    assert!(eventually(LONG, || reading(&mut rig, 0).is_some_and(|p| p > 35e3)));
    let s = rig.poll().ok().flatten();
    assert!(s.is_none_or(|s| s.pressure_pa[1].is_some_and(|p| p < 3e3)));
    let last = *board
        .counters
        .last_setpoints
        .lock()
        .unwrap()
        .last()
        .unwrap();
    let Message::SetPressures(sp) = last else {
        panic!("{last:?}")
    };
    assert_eq!(
        sp.setpoints,
        [
            Pressure::NONE,
            Pressure::NONE,
            Pressure::from_pa(45_000),
            Pressure::NONE
        ]
    );

    // 61 kPa on logical 0 is above its 60 kPa limit; 100 kPa on logical 1 is fine.
    let sent_before = board.count(|c| &c.set_pressures);
    match rig.send(&one(0, 61e3)) {
        Err(RigError::Rejected(m)) => assert!(m.contains("limit"), "{m}"),
        r => panic!("expected a rejection, got {r:?}"),
    }
    assert!(matches!(
        rig.send(&Command {
            setpoint_pa: [f64::NAN; 8],
            vent_mask: 0
        }),
        Err(RigError::Rejected(_))
    ));
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(
        board.count(|c| &c.set_pressures),
        sent_before,
        "nothing sent for a rejected command"
    );
    rig.send(&one(1, 100e3)).unwrap();
    assert!(eventually(LONG, || reading(&mut rig, 1).is_some_and(|p| p > 80e3)));
    assert_eq!(
        rig.stats().rejections,
        0,
        "the board never had to refuse anything"
    );
    rt.block_on(driver.shutdown());
}

#[test]
fn a_controller_that_stops_polling_has_the_board_vented_at_once_and_is_told() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board");
    let board = PtyBoard::start(&path, Wire::Serial);
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SerialTransport::new(&path),
        DriverConfig::uniform(4, 150e3),
    )
    .unwrap();
    let mut rig = driver.rig();
    // A controller polls every millisecond.
    let poll_for = |rig: &mut softworm_drivers::DriverRig, d: Duration| {
        let mut last = None;
        let t = Instant::now();
        while t.elapsed() < d {
            if let Ok(Some(s)) = rig.poll() {
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        last
    };
    let t = Instant::now();
    while !rig.is_connected() && t.elapsed() < LONG {
        poll_for(&mut rig, Duration::from_millis(10));
    }
    rig.send(&one(2, 50e3)).unwrap();
    let t = Instant::now();
    while t.elapsed() < LONG
        && !poll_for(&mut rig, Duration::from_millis(10))
            .is_some_and(|s| s.pressure_pa[2].is_some_and(|p| p > 45e3))
    {}
    let beats = board.count(|c| &c.heartbeats);
    assert!(beats > 0);

    // The controller stalls for 0.6 s: within the 100 ms liveness timeout (plus a check
    // period) the driver vents the channel, and it heartbeats no more.
    let stalled = Instant::now();
    let mut vented_after = None;
    while stalled.elapsed() < Duration::from_millis(600) {
        let last = board.counters.applied.lock().unwrap().last().copied();
        if vented_after.is_none() && last.is_some_and(|a| a[2].is_none()) {
            vented_after = Some(stalled.elapsed());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let vented_after = vented_after.expect("the board was vented while the controller stalled");
    println!(
        "liveness: vented {} ms into the stall",
        vented_after.as_millis()
    );
    assert!(
        vented_after < Duration::from_millis(300),
        "vented {vented_after:?} after the stall began: later than the board's watchdog"
    );
    let beats_during = board.count(|c| &c.heartbeats) - beats;
    assert!(
        beats_during <= 2,
        "{beats_during} heartbeats while the controller was stalled"
    );
    // The board's own watchdog tripped too (no heartbeat for 300 ms).
    assert!(eventually(LONG, || board.count(|c| &c.watchdog_trips) >= 1));

    // Back: the first poll says so, and the set-point of before does not return by itself.
    let why = match rig.poll() {
        Err(RigError::Vented(why)) => why,
        other => panic!("expected the vent to be reported, got {other:?}"),
    };
    assert!(why.contains("had not polled"), "{why}");
    let s = poll_for(&mut rig, Duration::from_millis(400));
    assert!(
        s.is_some_and(|s| s.pressure_pa[2].is_some_and(|p| p < 5e3)),
        "{s:?}"
    );
    assert!(
        board.count(|c| &c.heartbeats) > beats + beats_during,
        "heartbeats resumed"
    );
    assert_eq!(rig.stats().liveness_vents, 1);
    rt.block_on(driver.shutdown());
}
