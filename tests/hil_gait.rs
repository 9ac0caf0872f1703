//! Hardware-in-the-loop over real pseudo-terminals: the unchanged gait controller drives the
//! virtual board (`wormctl rig`, a separate process playing the board) through the real
//! driver, as it would drive a valve board.

mod support;

use softworm_config::Scenario;
use softworm_control::{Controller, GaitConfig, Mode, Request};
use softworm_drivers::{
    BoardDriver, ConnectionState, DriverConfig, DriverRig, LinkError, SerialTransport,
    SlcanTransport, SocketCanTransport, Transport,
};
use softworm_hal::{Command, PressureRig, RigError};
use std::time::{Duration, Instant};
use support::{Rig, link_in};

/// These tests run real-time loops (a rig process, the driver, a 1 kHz controller) on a
/// machine that may have two cores: one at a time, so they do not starve each other.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap()
}

/// The driver's channels as `wormd` and `wormctl drive` configure them.
fn driver_config(sc: &Scenario) -> DriverConfig {
    softworm_assembly::driver_config(&sc.segments)
}

fn eventually(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

/// Runs the controller in real time at 1 kHz against `rig` until `cycles` crawl cycles are
/// done (or a fault, or the time limit).
fn walk(rig: &mut DriverRig, cycles: u32, limit: Duration) -> Controller {
    walk_with(rig, &Scenario::paper_worm(), cycles, limit)
}

/// [`walk`] with the robot and gait of `sc`.
fn walk_with(rig: &mut DriverRig, sc: &Scenario, cycles: u32, limit: Duration) -> Controller {
    let mut ctl = Controller::new(
        &sc.segments,
        GaitConfig {
            route_length_m: 10.0,
            // A CI host is not real-time: a scheduling stall must not read as a dead sensor
            // (the bench default stays 0.1 s).
            sample_timeout_s: 0.5,
            ..sc.gait.clone()
        },
    );
    let t0 = Instant::now();
    ctl.request(Request::Start, 0.0);
    let mut next = t0;
    while t0.elapsed() < limit && ctl.mode() == Mode::Running && ctl.status().cycles < cycles {
        let now = t0.elapsed().as_secs_f64();
        let sample = rig.poll().unwrap_or(None);
        let cmd = ctl.step(now, sample.as_ref());
        let _ = rig.send(&cmd);
        next += Duration::from_millis(1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let _ = rig.send(&Command::VENT_ALL);
    ctl
}

fn gait_through(
    transport: impl Transport,
    rig_proc: &mut Rig,
    cycles: u32,
    corrupted: bool,
) -> softworm_drivers::DriverStats {
    let sc = Scenario::paper_worm();
    let rt = runtime();
    let driver = BoardDriver::spawn_on(rt.handle(), transport, driver_config(&sc)).unwrap();
    let mut rig = driver.rig();
    assert!(
        eventually(Duration::from_secs(10), || rig.is_connected()),
        "not connected: {}",
        rig.state()
    );
    let ctl = walk(&mut rig, cycles, Duration::from_secs(40));
    let st = ctl.status();
    let stats = driver.stats();
    eprintln!(
        "gait over {}: {} cycles, mode {:?}, fault {:?}; frames rx {}, crc errors {}, framing errors {}, CAN check errors {}, retries {}, disconnects {}, samples lost {}, ack p50 {:?} p99 {:?}",
        rig_proc.device.display(),
        st.cycles,
        st.mode,
        st.fault,
        stats.link.frames_received,
        stats.link.crc_errors,
        stats.link.framing_errors,
        stats.link.check_errors,
        stats.retries,
        stats.disconnects,
        stats.samples_lost,
        stats.ack_latency.p50,
        stats.ack_latency.p99
    );
    assert_eq!(
        st.fault, None,
        "the gait must complete despite the corruption"
    );
    assert!(st.cycles >= cycles, "{} of {cycles} cycles", st.cycles);
    if corrupted {
        assert!(
            stats.link.crc_errors + stats.link.framing_errors + stats.link.check_errors > 0,
            "corrupted frames must be rejected and counted"
        );
    } else {
        assert!(
            stats.samples_lost + stats.retries > 0,
            "dropped frames must show as lost samples or retries"
        );
    }
    assert!(
        rig_proc.child.try_wait().unwrap().is_none(),
        "the rig must still be running"
    );
    rt.block_on(driver.shutdown());
    stats
}

#[test]
fn the_gait_completes_over_serial_with_one_percent_corrupted_bytes() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let mut rig = Rig::start(&[
        "--transport",
        "serial",
        "--link",
        &link,
        "--fault",
        "corrupt:0.01",
        "--seed",
        "3",
    ]);
    gait_through(SerialTransport::new(&link), &mut rig, 2, true);
}

/// On CAN a corrupted frame is discarded by every receiver's CRC check: the bus-level
/// equivalent of corruption is a lost frame. (Corrupting the SLCAN ASCII between adapter
/// and host is the next test: SLCAN has no check of its own, protocol 1.1's CAN check is.)
#[test]
fn the_gait_completes_over_slcan_with_one_percent_lost_frames() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let mut rig = Rig::start(&[
        "--transport",
        "slcan",
        "--link",
        &link,
        "--fault",
        "drop:0.01",
        "--seed",
        "4",
    ]);
    let node = softworm_firmware_proto::NodeId::new(0).unwrap();
    gait_through(SlcanTransport::new(&link, node), &mut rig, 1, false);
}

/// SLCAN hex corrupted in both directions (`--fault corrupt:P`): the driver negotiates the
/// 1.1 CAN check with the rig, so corrupted lines are rejected and counted, and the gait
/// completes. (`softworm-drivers/tests/protocol_1_1.rs` checks value by value that nothing
/// wrong is applied or read, and that a 1.0 board lets it through.)
#[test]
fn the_gait_completes_over_slcan_with_corrupted_hex_and_the_can_check() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let mut rig = Rig::start(&[
        "--transport",
        "slcan",
        "--link",
        &link,
        "--fault",
        "corrupt:0.003",
        "--seed",
        "5",
    ]);
    let node = softworm_firmware_proto::NodeId::new(0).unwrap();
    let stats = gait_through(SlcanTransport::new(&link, node), &mut rig, 1, true);
    assert!(stats.can_check, "the check must be negotiated");
    assert_eq!(stats.board_protocol, Some((1, 1)));
    assert!(stats.link.check_errors > 0, "{:#?}", stats.link);
}

/// `wormctl rig --protocol 1.0` plays a 1.0 board: the driver reads no capabilities, uses no
/// check, and drives it as before.
#[test]
fn a_1_0_rig_is_driven_without_capabilities() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let mut rig = Rig::start(&["--transport", "slcan", "--link", &link, "--protocol", "1.0"]);
    let node = softworm_firmware_proto::NodeId::new(0).unwrap();
    let sc = Scenario::paper_worm();
    let rt = runtime();
    let driver = BoardDriver::spawn_on(
        rt.handle(),
        SlcanTransport::new(&link, node),
        driver_config(&sc),
    )
    .unwrap();
    rt.block_on(driver.wait_connected(Duration::from_secs(10)))
        .unwrap();
    assert_eq!(driver.capabilities(), None);
    let stats = driver.stats();
    assert_eq!(stats.board_protocol, Some((1, 0)));
    assert!(!stats.can_check);
    assert_eq!(stats.rejections, 0, "{:?}", stats.last_rejection);
    rt.block_on(driver.shutdown());
    assert!(rig.child.try_wait().unwrap().is_none());
}

/// The same gait with the rig on a SocketCAN interface, where the kernel has vcan0
/// (`ip link add dev vcan0 type vcan && ip link set up vcan0`). Elsewhere the rig must refuse
/// `--transport socketcan` with exit code 2 and say why, and the test says it skipped.
#[test]
fn the_gait_completes_over_socketcan_where_the_kernel_has_vcan() {
    let _one = one_at_a_time();
    let node = softworm_firmware_proto::NodeId::new(0).unwrap();
    let transport = SocketCanTransport::new("vcan0", node);
    match transport.open_socket() {
        Ok(_) => {}
        Err(e @ (LinkError::Unsupported(_) | LinkError::NoSuchInterface(_))) => {
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_wormctl"))
                .args(["rig", "--transport", "socketcan", "--interface", "vcan0"])
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{stderr}");
            let why = match e {
                LinkError::Unsupported(_) => "no SocketCAN in this kernel",
                _ => "no CAN interface vcan0",
            };
            assert!(stderr.contains(why), "the rig must say {why:?}: {stderr}");
            println!("skipped: no vcan ({e}); the rig refuses socketcan with: {stderr}");
            return;
        }
        Err(e) => panic!("vcan0 exists but cannot be opened: {e}"),
    }
    let mut rig = Rig::start_socketcan("vcan0", &["--fault", "drop:0.01", "--seed", "5"]);
    gait_through(transport, &mut rig, 1, false);
}

#[test]
fn closing_the_rig_mid_run_is_detected_and_the_driver_reconnects_when_it_returns() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let rig_proc = Rig::start(&["--transport", "serial", "--link", &link]);
    let sc = Scenario::paper_worm();
    let rt = runtime();
    // The link alone: this test's waits do not poll as a controller would.
    let mut cfg = driver_config(&sc);
    cfg.liveness_timeout = None;
    let driver = BoardDriver::spawn_on(rt.handle(), SerialTransport::new(&link), cfg).unwrap();
    let mut rig = driver.rig();
    assert!(
        eventually(Duration::from_secs(10), || rig.is_connected()),
        "{}",
        rig.state()
    );
    let mut cmd = Command::VENT_ALL;
    cmd.vent_mask &= !1;
    cmd.setpoint_pa[0] = 60e3;
    rig.send(&cmd).unwrap();
    let rising = |rig: &mut DriverRig| {
        rig.poll()
            .ok()
            .flatten()
            .and_then(|s| s.pressure_pa[0])
            .is_some_and(|p| p > 40e3)
    };
    assert!(
        eventually(Duration::from_secs(10), || rising(&mut rig)),
        "channel 0 did not rise"
    );

    // The rig dies (SIGKILL: no goodbye): the driver detects it and says so.
    rig_proc.kill();
    let t = Instant::now();
    assert!(
        eventually(Duration::from_secs(5), || matches!(
            rig.state(),
            ConnectionState::Disconnected { .. }
        )),
        "{}",
        rig.state()
    );
    eprintln!(
        "disconnect detected {:?} after the rig died: {}",
        t.elapsed(),
        rig.state()
    );
    assert!(matches!(rig.poll(), Err(RigError::Disconnected(_))));

    // A new rig appears at the same path (a board that reset: vented): the driver
    // reconnects and says once that the board vented; the set-point returns when the
    // controller sends it again, never behind its back.
    let _rig_proc = Rig::start(&["--transport", "serial", "--link", &link]);
    let t = Instant::now();
    assert!(
        eventually(Duration::from_secs(10), || rig.is_connected()),
        "{}",
        rig.state()
    );
    assert!(
        eventually(Duration::from_secs(10), || matches!(
            rig.poll(),
            Err(RigError::Vented(why)) if why.contains("reset")
        )),
        "the reset board's vent was not reported"
    );
    rig.send(&cmd).unwrap();
    assert!(
        eventually(Duration::from_secs(10), || rising(&mut rig)),
        "the set-point was not applied after reconnecting"
    );
    eprintln!(
        "reconnected and restored {:?} after the rig returned",
        t.elapsed()
    );
    let stats = driver.stats();
    assert!(stats.reconnects >= 1 && stats.disconnects >= 1, "{stats:?}");
}

#[test]
fn wormctl_drive_walks_the_virtual_rig_and_refuses_a_missing_socketcan() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let _rig = Rig::start(&["--transport", "serial", "--link", &link]);
    // The CI-tolerant dropout deadline (see `walk`), through the user's config file.
    let cfg = dir.path().join("worm.toml");
    std::fs::write(&cfg, "[gait]\nsample_timeout_s = 0.5\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args([
            "drive",
            "--transport",
            "serial",
            "--device",
            &link,
            "--cycles",
            "1",
            "--config",
        ])
        .arg(&cfg)
        .arg("--mcap")
        .arg(dir.path().join("drive.mcap"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("cycle 1 done") && !stdout.contains("FAULT"),
        "{stdout}"
    );
    // The live recording: every sample's pressures, the stages walked, the report.
    if let Some(py) = support::python_with_mcap_readers() {
        let v = support::read_mcap(&py, &dir.path().join("drive.mcap"));
        let m = &v["mcap"];
        let samples = m["counts"]["/softworm/rear_anchor/pressure"]
            .as_u64()
            .unwrap();
        // 1 cycle of about 3.2 s at the rig's sample rate (hundreds of Hz).
        assert!(samples > 300, "{samples} samples recorded");
        assert_eq!(m["counts"]["/softworm/extender/setpoint"], samples);
        assert!(m["counts"]["/softworm/gait/stage"].as_u64().unwrap() >= 6);
        assert!(m["types"].get("/softworm/sim/tip_position_m").is_none());
        let report: serde_json::Value =
            serde_json::from_str(m["last"]["/softworm/run_report"].as_str().unwrap()).unwrap();
        assert_eq!(report["cycles"], 1);
        assert_eq!(report["mode"], "Stopped");
        // Stamps are Unix time (after 2020).
        let stamp = m["first"]["/softworm/extender/pressure"]["stamp_ns"]
            .as_u64()
            .unwrap();
        assert!(stamp > 1_577_836_800_000_000_000, "{stamp}");
    } else {
        println!("skipped: reading the drive's MCAP (no Python MCAP readers)");
    }
    // The board run replays: every step's reading through a new controller gives the
    // commands the drive gave, bit for bit (the hardware's run, debugged after the fact).
    let replay = std::process::Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .arg("replay")
        .arg(dir.path().join("drive.mcap"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success() && text.contains("bit for bit"),
        "{text}{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    // This kernel may lack SocketCAN: the command must say so at once, as bad input.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(["drive", "--transport", "socketcan", "--device", "vcan0"])
        .output()
        .unwrap();
    if out.status.code() == Some(2) {
        eprintln!("skipped: no vcan (drive over SocketCAN)");
        assert!(String::from_utf8_lossy(&out.stderr).contains("SocketCAN"));
    }
}

/// `launch-scripts/run-hil` starts the rig, drives it for the asked cycles, stops the rig,
/// and refuses a transport it cannot serve without starting anything.
#[test]
fn the_hil_launch_script_runs_the_rig_and_the_drive_and_cleans_up() {
    let _one = one_at_a_time();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../launch-scripts/run-hil");
    let dir = tempfile::tempdir().unwrap();
    // The dropout deadline the other real-time tests use, through the user's config file.
    let cfg = dir.path().join("worm.toml");
    std::fs::write(&cfg, "[gait]\nsample_timeout_s = 0.5\n").unwrap();
    let out = std::process::Command::new(script)
        .args(["slcan", "1", "--fault", "drop:0.01"])
        .env("WORMCTL", env!("CARGO_BIN_EXE_wormctl"))
        .env("WORM_CONFIG", &cfg)
        .env("TMPDIR", dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}{stderr}");
    assert!(
        stdout.contains("virtual rig: slcan on /dev/")
            && stdout.contains("cycle 1 done")
            && stdout.contains("Stopped after"),
        "{stdout}"
    );
    // The rig is gone: its temporary folder (link and output) was removed on exit.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name() != "worm.toml")
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");

    let out = std::process::Command::new(script)
        .args(["can", "1"])
        .env("WORMCTL", env!("CARGO_BIN_EXE_wormctl"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("serial or slcan"));
}

/// The timed gait over a real pty, as the sequential one above: the lines' lags measured
/// once on the rig's bench (the default worm's plant, as a lab would by a step test) and
/// given to the controller, the set-point rate limit at 2,000 kPa/s.
#[test]
fn the_timed_gait_completes_over_serial() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = link_in(dir.path());
    let mut rig_proc = Rig::start(&["--transport", "serial", "--link", &link, "--seed", "5"]);
    let mut sc = Scenario::paper_worm();
    for s in &mut sc.segments {
        s.max_rate_pa_per_s = 2_000e3;
    }
    sc.gait.mode = softworm_control::GaitMode::Timed;
    (sc.gait.line_time_s, sc.gait.vent_time_s) =
        softworm_config::line_time_constants(&sc).expect("the bench step test");
    let rt = runtime();
    let driver =
        BoardDriver::spawn_on(rt.handle(), SerialTransport::new(&link), driver_config(&sc))
            .unwrap();
    let mut rig = driver.rig();
    assert!(
        eventually(Duration::from_secs(10), || rig.is_connected()),
        "not connected: {}",
        rig.state()
    );
    // The timed gait plans (its lags are known) before anything moves.
    let probe = Controller::new(&sc.segments, sc.gait.clone());
    assert_eq!(probe.mode(), Mode::Idle, "{:?}", probe.fault());
    let cycles = 6;
    let t0 = Instant::now();
    let ctl = walk_with(&mut rig, &sc, cycles, Duration::from_secs(40));
    let st = ctl.status();
    eprintln!(
        "timed gait over {}: {} cycles in {:.2} s, mode {:?}, fault {:?}",
        rig_proc.device.display(),
        st.cycles,
        t0.elapsed().as_secs_f64(),
        st.mode,
        st.fault
    );
    assert_eq!(st.fault, None);
    assert!(st.cycles >= cycles, "{} of {cycles} cycles", st.cycles);
    assert!(rig_proc.child.try_wait().unwrap().is_none());
    rt.block_on(driver.shutdown());
}

/// `wormctl drive --transport sim` is assembled as `wormd` is (`softworm-assembly`): the
/// simulated worm's supply lines and their lags come from its rig, so the timed gait plans
/// and walks. Before the one assembly, drive left them unmeasured and the plan was refused
/// ("the rear anchor's lag is not known"); and a board's connect timeout is the operator's.
#[test]
fn wormctl_drive_on_the_simulated_worm_plans_the_timed_gait_as_wormd_does() {
    let _one = one_at_a_time();
    let cfg = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/worm-timed.toml");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args([
            "drive",
            "--transport",
            "sim",
            "--no-realtime",
            "--cycles",
            "2",
            "--config",
        ])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains("cycle 2 done"), "{text}");
    assert!(!text.contains("cannot plan"), "{text}");
    let refused = std::process::Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args([
            "drive",
            "--transport",
            "serial",
            "--device",
            "/dev/null",
            "--no-realtime",
            "--connect-timeout-s",
            "0",
        ])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("connect timeout must be a positive"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
}
