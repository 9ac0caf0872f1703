//! The operator's side over iceoryx2 against `wormd` on the simulated worm: each plain
//! subcommand with its refusals (limit exceeded, robot not active, daemon absent), the
//! heartbeat guard, a Python iceoryx2 peer, the permissions of what iceoryx2 creates, and a
//! killed daemon's resources cleaned up by the next start.

#[path = "support/operator.rs"]
mod daemon;
#[path = "support/python.rs"]
mod python;

use daemon::{ctl, prefix, start, wait_until};
use softworm_ipc::{Client, Command, CommandKind, flags};
use std::os::unix::fs::PermissionsExt;
use std::time::{Duration, Instant};

fn out(o: &std::process::Output) -> String {
    format!(
        "status {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn json_status(p: &str) -> serde_json::Value {
    let o = ctl(p, &["status", "--json"]);
    assert!(o.status.success(), "{}", out(&o));
    serde_json::from_slice(&o.stdout).expect("status --json is one JSON object")
}

#[test]
fn plain_subcommands_and_their_refusals() {
    let p = prefix("plain");
    let _d = start(&p, &["--autostart", "--speed", "4"]);
    let o = ctl(&p, &["status"]);
    assert!(o.status.success(), "{}", out(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("wormd: active") && text.contains("rear anchor"),
        "{text}"
    );
    let s = json_status(&p);
    assert_eq!(s["lifecycle"], "active");
    assert_eq!(s["segments"].as_array().unwrap().len(), 4);
    assert_eq!(s["segments"][1]["max_pressure_pa"], 120e3);

    // Hold, and see it in the state.
    let o = ctl(&p, &["set-pressure", "rear anchor", "40"]);
    assert!(o.status.success(), "{}", out(&o));
    wait_until("rear anchor near 40 kPa", Duration::from_secs(10), || {
        let v = json_status(&p)["segments"][0]["pressure_pa"].as_f64()?;
        ((v - 40e3).abs() < 3e3).then_some(())
    });
    // Above the limit: exit 3 with the limit; nothing changed.
    let o = ctl(&p, &["set-pressure", "extender", "130"]);
    assert_eq!(o.status.code(), Some(3), "{}", out(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("refused") && err.contains("120.0 kPa"),
        "{err}"
    );
    assert_eq!(json_status(&p)["segments"][1]["setpoint_pa"], 0.0);
    // Bad arguments: exit 2.
    let o = ctl(&p, &["set-pressure", "nose", "10"]);
    assert_eq!(o.status.code(), Some(2), "{}", out(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown segment"));
    let o = ctl(&p, &["crawl", "--distance-mm", "-3"]);
    assert_eq!(o.status.code(), Some(2), "{}", out(&o));

    let o = ctl(&p, &["vent"]);
    assert!(o.status.success(), "{}", out(&o));
    wait_until("vented", Duration::from_secs(10), || {
        let s = json_status(&p);
        let all = s["segments"]
            .as_array()?
            .iter()
            .all(|g| g["vented"] == true && g["pressure_pa"].as_f64().unwrap_or(99e3) < 5e3);
        all.then_some(())
    });

    // A crawl of 3 mm, waited for: a goal, then holding, distance covered.
    let o = ctl(&p, &["crawl", "--distance-mm", "3", "--wait"]);
    assert!(o.status.success(), "{}", out(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("goal") && text.contains("ended"), "{text}");
    let s = json_status(&p);
    assert!(s["distance_m"].as_f64().unwrap() >= 2.5e-3, "{s}");
    // A second goal while none runs, then a refused one while it runs.
    let o = ctl(&p, &["crawl", "--distance-mm", "0"]);
    assert!(o.status.success(), "{}", out(&o));
    let o = ctl(&p, &["insert"]);
    assert_eq!(o.status.code(), Some(3), "{}", out(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already running"));
    let o = ctl(&p, &["stop"]);
    assert!(o.status.success(), "{}", out(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("stopped"));
    let s = json_status(&p);
    assert!(s["goal_id"].is_null(), "{s}");
    // Insert away from the plate: refused by the controller, exit 3 with its reason.
    let o = ctl(&p, &["insert"]);
    assert_eq!(o.status.code(), Some(3), "{}", out(&o));

    // What iceoryx2 made: the runtime folder 0750, this daemon's shared memory owner-only.
    let mode = std::fs::metadata("/tmp/iceoryx2")
        .unwrap()
        .permissions()
        .mode()
        & 0o777;
    assert_eq!(mode, 0o750, "runtime folder mode {mode:o}");
    let mut checked = 0;
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let is_port_data = [".data", ".dynamic", ".connection"]
            .iter()
            .any(|s| name.ends_with(s));
        if name.starts_with("iox2_") && is_port_data {
            let m = e.metadata().unwrap().permissions().mode() & 0o777;
            assert_eq!(m & 0o077, 0, "{name} is open to others: {m:o}");
            checked += 1;
        }
    }
    assert!(
        checked >= 3,
        "found {checked} iceoryx2 port files in /dev/shm"
    );
}

#[test]
fn refusals_when_not_active_and_when_no_daemon_runs() {
    let o = ctl(&prefix("nobody"), &["status"]);
    assert_eq!(o.status.code(), Some(5), "{}", out(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no wormd serves"));
    for args in [vec!["vent"], vec!["set-pressure", "extender", "10"]] {
        let o = ctl(&prefix("nobody"), &args);
        assert_eq!(o.status.code(), Some(5), "{args:?}: {}", out(&o));
    }

    let p = prefix("inactive");
    let _d = start(&p, &[]);
    let s = json_status(&p);
    assert_eq!(s["lifecycle"], "unconfigured");
    for args in [
        vec!["set-pressure", "extender", "10"],
        vec!["crawl", "--distance-mm", "5"],
        vec!["insert"],
    ] {
        let o = ctl(&p, &args);
        assert_eq!(o.status.code(), Some(3), "{args:?}: {}", out(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("unconfigured") && err.contains("active"),
            "{err}"
        );
    }
    // Venting is always accepted.
    let o = ctl(&p, &["vent"]);
    assert!(o.status.success(), "{}", out(&o));
}

#[test]
fn a_silent_session_has_what_it_held_vented() {
    let p = prefix("guard");
    let _d = start(&p, &["--autostart", "--speed", "4"]);
    let mut c = Client::with_events(&p).expect("connect");
    let t = Duration::from_secs(2);
    let session = 0x5eed;
    let r = c
        .command(Command::set_pressure(0, 30e3).in_session(session), t)
        .unwrap();
    assert!(r.is_ok(), "{}", r.message());
    // Heartbeats keep it held well past the timeout.
    let t0 = Instant::now();
    let mut last_beat = Instant::now();
    while t0.elapsed() < Duration::from_millis(1500) {
        let r = c
            .command(Command::new(CommandKind::Heartbeat).in_session(session), t)
            .unwrap();
        last_beat = Instant::now();
        assert!(r.is_ok());
        std::thread::sleep(Duration::from_millis(100));
    }
    let s = c.next_state(t).unwrap();
    assert!(s.has(flags::GUARDED), "guard armed");
    assert_eq!(
        s.segments()[0].setpoint_pa,
        30e3,
        "still held after 1.5 s of heartbeats"
    );
    // Silence: vented within the timeout (0.5 s) plus a little.
    let vented = wait_until("the guard vents", Duration::from_secs(3), || {
        let s = c.next_state(t).ok()?;
        (s.segments()[0].vented != 0).then(|| last_beat.elapsed())
    });
    println!(
        "guard: vented {:.0} ms after the last heartbeat",
        vented.as_secs_f64() * 1e3
    );
    assert!(
        vented >= Duration::from_millis(480) && vented < Duration::from_millis(900),
        "vented after {vented:?} (timeout 500 ms)"
    );
    let warned = c
        .events()
        .iter()
        .any(|e| e.warning != 0 && e.text().contains("heartbeat lost"));
    assert!(warned, "the vent is announced as an event");
    assert!(!c.next_state(t).unwrap().has(flags::GUARDED));
    // A script's command (session 0) is never guarded.
    let r = c.command(Command::set_pressure(0, 20e3), t).unwrap();
    assert!(r.is_ok(), "{}", r.message());
    std::thread::sleep(Duration::from_millis(900));
    let s = c.next_state(t).unwrap();
    assert_eq!(s.segments()[0].setpoint_pa, 20e3);
}

#[test]
fn a_one_shot_manual_set_point_is_vented_when_the_manual_hold_ends() {
    let p = prefix("hold");
    let (_d, _) = daemon::start_with(&p, &["--autostart"], |t| {
        t.replace("manual_hold_s = 60.0", "manual_hold_s = 1.5")
    });
    let mut c = Client::with_events(&p).expect("connect");
    let t = Duration::from_secs(2);
    let o = ctl(&p, &["set-pressure", "rear anchor", "30"]);
    assert!(o.status.success(), "{}", out(&o));
    let set_at = Instant::now();
    let s = c.next_state(t).unwrap();
    assert!(s.has(flags::MANUAL_HOLD), "the hold shows in the state");
    // Set again within the hold: held 1.5 s from then.
    std::thread::sleep(Duration::from_millis(1000));
    let o = ctl(&p, &["set-pressure", "rear anchor", "32"]);
    assert!(o.status.success(), "{}", out(&o));
    let again = Instant::now();
    let vented = wait_until("the hold ends", Duration::from_secs(5), || {
        let s = c.next_state(t).ok()?;
        (s.segments()[0].vented != 0).then(|| again.elapsed())
    });
    println!(
        "manual hold: vented {:.0} ms after the last set-point ({:.0} ms after the first)",
        vented.as_secs_f64() * 1e3,
        set_at.elapsed().as_secs_f64() * 1e3
    );
    assert!(
        vented >= Duration::from_millis(1450) && vented < Duration::from_millis(2500),
        "vented {vented:?} after the last set-point (manual_hold_s 1.5)"
    );
    let said = c
        .events()
        .iter()
        .any(|e| e.warning != 0 && e.text().contains("manual hold expired"));
    assert!(said, "the vent is announced as an event");
    assert!(!c.next_state(t).unwrap().has(flags::MANUAL_HOLD));
}

#[test]
fn a_python_iceoryx2_peer_reads_the_state_and_vents() {
    let Some(py) = python::python_with("iceoryx2") else {
        println!("skipped: no python with iceoryx2 (run tests/setup-python)");
        return;
    };
    let p = prefix("python");
    let _d = start(&p, &["--autostart", "--speed", "4"]);
    let o = ctl(&p, &["set-pressure", "front_anchor", "25"]);
    assert!(o.status.success(), "{}", out(&o));
    let script = daemon::root().join("tests/py/ipc_peer.py");
    let run = |args: &[&str]| {
        let o = std::process::Command::new(&py)
            .arg(&script)
            .arg(&p)
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "python: {}", out(&o));
        String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .collect::<Vec<_>>()
    };
    let states = run(&["read", "50"]);
    assert_eq!(states.len(), 50);
    let last = states.last().unwrap();
    assert_eq!(last["lifecycle"], 3, "active");
    assert_eq!(last["setpoint_pa"][2], 25e3, "{last}");
    assert_eq!(last["max_pressure_pa"][3], 100e3);
    let seqs: Vec<u64> = states
        .iter()
        .map(|s| s["sequence"].as_u64().unwrap())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "sequences rise: {seqs:?}"
    );
    let reply = &run(&["vent"])[0];
    assert_eq!(reply["ok"], true, "{reply}");
    assert!(reply["message"].as_str().unwrap().contains("vented"));
    wait_until("front anchor vented", Duration::from_secs(5), || {
        let s = json_status(&p);
        (s["segments"][2]["vented"] == true).then_some(())
    });
    // Its refusal arrives too.
    let reply = &run(&["set", "1", "500000"])[0];
    assert_eq!(reply["ok"], false, "{reply}");
    assert!(reply["message"].as_str().unwrap().contains("limit"));
}

#[test]
fn a_killed_daemon_is_cleaned_up_by_the_next_start() {
    let p = prefix("killed");
    let mut d = start(&p, &["--autostart"]);
    assert!(ctl(&p, &["status"]).status.success());
    d.child.kill().unwrap(); // SIGKILL: no goodbye
    d.child.wait().unwrap();
    // Its services are left behind, unserved: absent, not a hang.
    let o = ctl(&p, &["status"]);
    assert_eq!(o.status.code(), Some(5), "{}", out(&o));
    let _d2 = start(&p, &["--autostart"]);
    let o = ctl(&p, &["status"]);
    assert!(o.status.success(), "{}", out(&o));
}

#[test]
fn a_websocket_client_subscribes_to_a_live_topic_and_decodes_it() {
    let Some(py) = python::python_with("websockets, rclpy.serialization, sensor_msgs.msg") else {
        println!("skipped: no python with websockets and rclpy (run tests/setup-python)");
        return;
    };
    let p = prefix("foxglove");
    let (_d, ready) = daemon::start_with(&p, &["--autostart", "--speed", "4"], |t| {
        t.replace("[foxglove]\nenabled = false", "[foxglove]\nenabled = true")
            .replace("port = 8765", "port = 0")
    });
    let url = ready
        .split("foxglove ")
        .nth(1)
        .and_then(|r| r.trim().strip_suffix(')'))
        .unwrap_or_else(|| panic!("no foxglove address in {ready:?}"))
        .to_string();
    assert!(
        url.starts_with("ws://127.0.0.1:"),
        "loopback by default: {url}"
    );
    let o = ctl(&p, &["set-pressure", "rear_anchor", "35"]);
    assert!(o.status.success(), "{}", out(&o));
    std::thread::sleep(Duration::from_millis(500));
    let o = std::process::Command::new(&py)
        .arg(daemon::root().join("tests/py/foxglove_client.py"))
        .args([&url, "/softworm/rear_anchor/setpoint", "20"])
        .output()
        .unwrap();
    assert!(o.status.success(), "client: {}", out(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(v["encoding"], "cdr");
    assert_eq!(v["schema_name"], "sensor_msgs/msg/FluidPressure");
    assert_eq!(v["schema_encoding"], "ros2msg");
    let msgs = v["messages"].as_array().unwrap();
    assert_eq!(msgs.len(), 20);
    for m in msgs {
        assert_eq!(m["subscription"], 7);
        assert_eq!(m["frame_id"], "rear anchor");
        assert_eq!(m["fluid_pressure"], 35e3, "{m}");
    }
    let stamps: Vec<u64> = msgs
        .iter()
        .map(|m| m["stamp_ns"].as_u64().unwrap())
        .collect();
    assert!(
        stamps.windows(2).all(|w| w[1] > w[0]),
        "live: stamps rise {stamps:?}"
    );
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    assert!(
        now - stamps[19] < 5_000_000_000,
        "stamped now, not replayed"
    );
}

/// A daemon's recording replays: wormd on the simulated worm, recording; over iceoryx2 a
/// hold, a vent, a crawl and a cancelled one; then SIGTERM. `wormctl replay` rebuilds the
/// controller from the recorded build, applies every request at its recorded time and gives
/// the same command at every step, bit for bit. A hold while no goal runs, the goals and
/// their refusals all travel as the controller's events.
#[test]
fn a_daemon_recording_replays_bit_for_bit() {
    let p = prefix("replay");
    let rec = tempfile::tempdir().unwrap();
    let rec_dir = rec.path().to_str().unwrap().to_string();
    let mut d = start(
        &p,
        &["--autostart", "--speed", "4", "--record-dir", &rec_dir],
    );
    for args in [
        &["set-pressure", "rear anchor", "40"][..],
        &["vent"][..],
        &["crawl", "--distance-mm", "3", "--wait"][..],
        // Refused while the worm is not at the plate: an event all the same.
        &["insert"][..],
        &["crawl", "--distance-mm", "0"][..],
    ] {
        let o = ctl(&p, args);
        assert!(
            o.status.success() || args == ["insert"],
            "{args:?}: {}",
            out(&o)
        );
    }
    std::thread::sleep(Duration::from_millis(800));
    let o = ctl(&p, &["stop"]);
    assert!(o.status.success(), "{}", out(&o));
    let ok = std::process::Command::new("kill")
        .args(["-TERM", &d.child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let t0 = Instant::now();
    while d.child.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(10), "wormd did not exit");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut files: Vec<_> = std::fs::read_dir(rec.path())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let json = rec.path().join("replay.json");
    let o = std::process::Command::new(daemon::wormctl())
        .arg("replay")
        .args(&files)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    println!("{}", out(&o));
    assert!(o.status.success(), "{}", out(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["identical"], true, "{v}");
    assert_eq!(v["out_of_sequence"], 0, "{v}");
    assert_eq!(v["topic"], "/softworm/controller_steps");
    // A step per period of the 1 kHz loop for the 2 s or so the run took.
    assert!(v["steps"].as_u64().unwrap() > 1_000, "{v}");
    assert_eq!(v["replayed_mode"], "Stopped", "{v}");
}
