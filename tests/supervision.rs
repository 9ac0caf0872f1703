//! The daemon supervises itself (issue 15): each fault a hostile user or a bad day can cause,
//! against the real `wormd` (the release build that `tests/run-all` makes, `SOFTWORM_WORMD`;
//! the debug build beside this test otherwise, and it says so), on the simulated worm and
//! on the virtual board over a pty. Each must end vented or under control, and be reported.
//!
//! - every iceoryx2 slot taken: `wormctl vent` still vents (the safety socket);
//! - SIGSTOP for 2 s then SIGCONT: the ROS node comes back (rclpy sees it and calls it);
//! - corrupted iceoryx2 shared memory: the relay dies, the daemon lives, a new relay serves;
//! - every stopping signal at any moment (start-up and a connect that never answers
//!   included): vented, recording closed, exit 0;
//! - a stalled control loop: the virtual board vents within its 300 ms watchdog, the daemon
//!   reports the stall and the vent; past `stall_exit_s`, exit 70;
//! - a panic of the control thread: vented, exit 70; of a surface: restarted, reported;
//! - a full disk: the recording stops and says so (status, exit code of `drive --mcap`);
//! - a second daemon with the same names: exit 2, nothing actuated or recorded; names DDS
//!   cannot carry: exit 2.

#[path = "support/daemon.rs"]
#[allow(dead_code)]
mod daemon;
#[path = "support/python.rs"]
mod python;

use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The binaries under test: the daemon is the release build when `tests/run-all` made it
/// (`SOFTWORM_WORMD`); its clients (`wormctl`, the virtual board) are the test build's.
fn bin(name: &str) -> PathBuf {
    static SAID: std::sync::Once = std::sync::Once::new();
    if name != "wormd" {
        return daemon::sibling(name);
    }
    if let Ok(p) = std::env::var("SOFTWORM_WORMD") {
        let p = PathBuf::from(p);
        assert!(p.exists(), "SOFTWORM_WORMD={} does not exist", p.display());
        return p;
    }
    SAID.call_once(|| {
        println!(
            "note: SOFTWORM_WORMD not set: testing the debug daemon (tests/run-all tests the release one)"
        )
    });
    PathBuf::from(env!("CARGO_BIN_EXE_wormd"))
}

/// A prefix and a ROS domain of this test's own.
fn prefix(test: &str) -> String {
    format!("swsup-{test}-{}", std::process::id())
}

/// A ROS domain per test and test process: 140 to 231 (ROS allows up to 232; 20-138 are
/// `tests/wormd_ros.rs`'s).
fn domain(test: u16) -> u16 {
    140 + (std::process::id() % 18) as u16 * 5 + test
}

/// These tests time real faults on a 2-core machine: one at a time.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The daemon's config: the shipped one, the worm by absolute path, normal scheduling (the
/// tests share two cores), edited further by `edit`.
fn config(dir: &Path, prefix: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/wormd.toml"))
        .unwrap()
        .replace(
            "worm = \"worm.toml\"",
            &format!("worm = {:?}", root().join("config/worm.toml")),
        )
        .replace(
            "service_prefix = \"softworm\"",
            &format!("service_prefix = {prefix:?}"),
        )
        .replace("realtime_priority = 80", "realtime_priority = 0");
    let p = dir.join("wormd.toml");
    std::fs::write(&p, edit(text)).unwrap();
    p
}

fn no_ros(t: String) -> String {
    t.replace("[ros]\nenabled = true", "[ros]\nenabled = false")
}

/// A running process whose stdout and stderr lines are collected with their arrival time.
struct Proc {
    child: Child,
    lines: Arc<Mutex<Vec<(Instant, String)>>>,
}

impl Proc {
    fn spawn(mut cmd: Command) -> Proc {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starts");
        let lines = Arc::new(Mutex::new(Vec::new()));
        for pipe in [
            Box::new(child.stdout.take().unwrap()) as Box<dyn Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ] {
            let l = lines.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                    l.lock().unwrap().push((Instant::now(), line));
                }
            });
        }
        Proc { child, lines }
    }

    fn text(&self) -> String {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .map(|(_, l)| l.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Waits for a line containing `what`; returns it.
    fn wait_line(&self, what: &str, limit: Duration) -> String {
        let t0 = Instant::now();
        loop {
            if let Some((_, l)) = self
                .lines
                .lock()
                .unwrap()
                .iter()
                .find(|(_, l)| l.contains(what))
            {
                return l.clone();
            }
            assert!(
                t0.elapsed() < limit,
                "no line with {what:?} within {limit:?}:\n{}",
                self.text()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn count(&self, what: &str) -> usize {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter(|(_, l)| l.contains(what))
            .count()
    }

    fn has(&self, what: &str) -> bool {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .any(|(_, l)| l.contains(what))
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill {sig}");
    }

    /// Waits for the exit; its code (`None`: killed by a signal).
    fn wait(&mut self, limit: Duration) -> Option<i32> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(50));
                return s.code();
            }
            assert!(
                t0.elapsed() < limit,
                "did not exit within {limit:?}:\n{}",
                self.text()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn wormd(cfg: &Path, extra: &[&str], env: &[(&str, String)]) -> Proc {
    let mut c = Command::new(bin("wormd"));
    c.arg("--config").arg(cfg).args(extra);
    for (k, v) in env {
        c.env(k, v);
    }
    c.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
    Proc::spawn(c)
}

fn ctl(prefix: &str, args: &[&str]) -> std::process::Output {
    Command::new(bin("wormctl"))
        .args(args)
        .args(["--prefix", prefix])
        .output()
        .expect("wormctl runs")
}

fn status(prefix: &str) -> Option<Value> {
    let o = ctl(prefix, &["status", "--json"]);
    o.status
        .success()
        .then(|| serde_json::from_slice(&o.stdout).expect("status --json is JSON"))
}

fn wait_status(prefix: &str, what: &str, limit: Duration, f: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        if let Some(s) = status(prefix)
            && f(&s)
        {
            return s;
        }
        assert!(
            t0.elapsed() < limit,
            "{what}: not within {limit:?}; last {:?}",
            status(prefix)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn out(o: &std::process::Output) -> String {
    format!(
        "exit {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn pressure_kpa(s: &Value, seg: usize) -> f64 {
    s["segments"][seg]["pressure_pa"]
        .as_f64()
        .unwrap_or(f64::NAN)
        / 1e3
}

/// The `unix_ns=N` or `unix_ns N` number in a line.
fn unix_ns_in(line: &str) -> u128 {
    let i = line.find("unix_ns").expect("a unix_ns in the line") + "unix_ns".len();
    line[i..]
        .trim_start_matches(['=', ' '])
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .unwrap()
}

#[test]
fn vent_and_stop_work_with_every_iceoryx2_slot_taken() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("slots");
    let cfg = config(dir.path(), &p, no_ros);
    let d = wormd(&cfg, &["--no-record", "--autostart", "--speed", "4"], &[]);
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let o = ctl(&p, &["set-pressure", "front anchor", "60"]);
    assert!(o.status.success(), "{}", out(&o));
    wait_status(&p, "front anchor at 60 kPa", Duration::from_secs(10), |s| {
        pressure_kpa(s, 2) > 55.0
    });
    // Take every subscriber slot of the state service (and then some command clients).
    let mut held = Vec::new();
    let refused = loop {
        match softworm_ipc::Client::connect(&p) {
            Ok(c) => held.push(c),
            Err(e) => break e.to_string(),
        }
        assert!(held.len() < 500, "no limit on the daemon's slots?");
    };
    println!(
        "{} clients hold every slot; the next is refused: {refused}",
        held.len()
    );
    assert!(held.len() >= 60, "{}", held.len());
    let o = ctl(&p, &["status"]);
    assert!(!o.status.success(), "status needs a slot: {}", out(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("wormctl vent and stop need no slot"),
        "{}",
        out(&o)
    );
    // Vent needs none.
    let t0 = Instant::now();
    let o = ctl(&p, &["vent"]);
    assert!(o.status.success(), "{}", out(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("vented"),
        "{}",
        out(&o)
    );
    println!(
        "vent with every slot taken: answered in {:.1} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    // Seen through a held client: the pressure falls.
    let c = &mut held[0];
    let t0 = Instant::now();
    loop {
        let s = c.next_state(Duration::from_secs(2)).unwrap();
        if s.segments()[2].pressure_pa < 5e3 && s.segments()[2].vented != 0 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "not vented: {s:?}");
    }
    let o = ctl(&p, &["stop"]);
    assert!(o.status.success(), "{}", out(&o));
    // The slots come back when the clients go.
    drop(held);
    wait_status(&p, "status again", Duration::from_secs(10), |_| true);
}

#[test]
fn the_ros_node_comes_back_after_sigstop_and_sigcont() {
    let _one = one_at_a_time();
    let Some(py) = python::python_with("rclpy, lifecycle_msgs.srv") else {
        println!("skipped: no rclpy peer (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("stop");
    let cfg = config(dir.path(), &p, |t| t);
    let dom = domain(0);
    let env = [("ROS_DOMAIN_ID", dom.to_string())];
    let mut d = wormd(&cfg, &["--no-record", "--autostart"], &env);
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let peer = |limit_s: f64| -> Value {
        let o = Command::new(&py)
            .arg(root().join("tests/py/ros_node_seen.py"))
            .arg(limit_s.to_string())
            .env("ROS_DOMAIN_ID", dom.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix("RESULT "))
            .unwrap_or_else(|| panic!("no RESULT: {}", out(&o)));
        serde_json::from_str(line).unwrap()
    };
    let before = peer(20.0);
    assert_eq!(before["seen"], true, "{before}");
    assert_eq!(before["state"], "active", "{before}");
    d.signal("-STOP");
    std::thread::sleep(Duration::from_secs(2));
    d.signal("-CONT");
    let t0 = Instant::now();
    d.wait_line("ros: restarted", Duration::from_secs(20));
    println!(
        "ros node rebuilt {:.2} s after SIGCONT",
        t0.elapsed().as_secs_f64()
    );
    let after = peer(20.0);
    println!("rclpy after SIGCONT: {after}");
    assert_eq!(
        after["seen"], true,
        "rclpy must see the node again: {after}"
    );
    assert_eq!(
        after["state"], "active",
        "the lifecycle state is kept: {after}"
    );
    assert!(d.has("the DDS participant died"), "{}", d.text());
    let s = status(&p).expect("status");
    assert_eq!(s["health"]["surfaces"]["ros"]["restarts"], 1, "{s}");
    assert_eq!(s["health"]["surfaces"]["ros"]["state"], "up", "{s}");
    d.signal("-TERM");
    assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());
}

/// The dynamic configs of the iceoryx2 services under `prefix`, found as the daemon's own
/// clean-up finds them (service name and unique id from the static configs).
fn dynamic_configs(prefix: &str) -> Vec<PathBuf> {
    let mut ids = Vec::new();
    for e in std::fs::read_dir("/tmp/iceoryx2/services")
        .unwrap()
        .flatten()
    {
        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
        let value = |k: &str| {
            text.lines()
                .find_map(|l| l.trim().strip_prefix(k))
                .map(|v| {
                    v.trim()
                        .trim_start_matches('=')
                        .trim()
                        .trim_matches('"')
                        .to_string()
                })
        };
        if value("service_name").is_some_and(|n| n.starts_with(&format!("{prefix}/"))) {
            let p: u128 = value("payload_value").unwrap().parse().unwrap();
            let u: u128 = value("unique_value").unwrap().parse().unwrap();
            ids.push((u << 64) | p);
        }
    }
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            ids.iter().any(|id| n.ends_with(&format!("_{id}.dynamic")))
        })
        .collect()
}

#[test]
fn corrupted_shared_memory_kills_the_relay_not_the_daemon() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("shm");
    let cfg = config(dir.path(), &p, no_ros);
    let mut d = wormd(
        &cfg,
        &[
            "--record-dir",
            &dir.path().join("rec").to_string_lossy(),
            "--autostart",
        ],
        &[],
    );
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let o = ctl(&p, &["set-pressure", "rear anchor", "50"]);
    assert!(o.status.success(), "{}", out(&o));
    wait_status(&p, "rear anchor at 50 kPa", Duration::from_secs(10), |s| {
        pressure_kpa(s, 0) > 45.0
    });
    let files = dynamic_configs(&p);
    assert_eq!(files.len(), 3, "{files:?}");
    // What any process of this user can do: overwrite the daemon's shared memory.
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    for f in &files {
        let n = std::fs::metadata(f).unwrap().len() as usize;
        let garbage: Vec<u8> = (0..n)
            .map(|_| {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng as u8
            })
            .collect();
        std::fs::write(f, garbage).unwrap();
    }
    let t0 = Instant::now();
    d.wait_line("ipc: died", Duration::from_secs(20));
    let s = wait_status(&p, "served again", Duration::from_secs(20), |s| {
        s["health"]["surfaces"]["ipc"]["state"] == "up"
    });
    println!(
        "relay dead and replaced, status answered {:.2} s after the corruption: {}",
        t0.elapsed().as_secs_f64(),
        d.lines
            .lock()
            .unwrap()
            .iter()
            .find(|(_, l)| l.contains("ipc: died"))
            .unwrap()
            .1
    );
    assert!(d.child.try_wait().unwrap().is_none(), "the daemon lives");
    assert!(
        s["health"]["surfaces"]["ipc"]["restarts"].as_u64().unwrap() >= 1,
        "{s}"
    );
    // Under control all along: the segment still held where it was set.
    assert!(pressure_kpa(&s, 0) > 45.0, "{s}");
    assert_eq!(s["lifecycle"], "active");
    // And it still obeys.
    let o = ctl(&p, &["vent"]);
    assert!(o.status.success(), "{}", out(&o));
    d.signal("-TERM");
    assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());
    assert!(
        d.has("stopped (SIGTERM), everything vented"),
        "{}",
        d.text()
    );
}

/// Whether an MCAP file is complete (ends with its footer's magic).
fn complete_mcap(p: &Path) -> bool {
    let b = std::fs::read(p).unwrap_or_default();
    b.len() > 16 && b.ends_with(b"\x89MCAP0\r\n")
}

fn recordings(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn every_stopping_signal_at_any_moment_vents_flushes_and_exits_zero() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("sig");
    let cfg = config(dir.path(), &p, no_ros);
    let mut rows = Vec::new();
    for (i, sig) in ["INT", "TERM", "HUP", "QUIT", "USR1", "USR2"]
        .iter()
        .enumerate()
    {
        // From main's first instruction on (before it, a few ms after exec, no program can
        // have a handler).
        for at_ms in [15u64, 60, 300] {
            let rec = dir.path().join(format!("rec-{sig}-{at_ms}"));
            let mut d = wormd(
                &cfg,
                &["--record-dir", &rec.to_string_lossy(), "--autostart"],
                &[],
            );
            std::thread::sleep(Duration::from_millis(at_ms));
            d.signal(&format!("-{sig}"));
            let code = d.wait(Duration::from_secs(30));
            assert_eq!(code, Some(0), "SIG{sig} at {at_ms} ms:\n{}", d.text());
            for f in recordings(&rec) {
                assert!(
                    complete_mcap(&f),
                    "SIG{sig} at {at_ms} ms: {} has no footer",
                    f.display()
                );
            }
            rows.push(format!(
                "SIG{sig} at {at_ms} ms: exit 0, {} recording(s)",
                recordings(&rec).len()
            ));
        }
        // Once ready, with a segment held: vented, and said so.
        let rec = dir.path().join(format!("rec-{sig}-ready"));
        let mut d = wormd(
            &cfg,
            &[
                "--record-dir",
                &rec.to_string_lossy(),
                "--autostart",
                "--speed",
                "4",
            ],
            &[],
        );
        d.wait_line("wormd: ready", Duration::from_secs(60));
        if i == 0 {
            let o = ctl(&p, &["set-pressure", "extender", "50"]);
            assert!(o.status.success(), "{}", out(&o));
            wait_status(&p, "extender held", Duration::from_secs(10), |s| {
                pressure_kpa(s, 1) > 40.0
            });
        }
        d.signal(&format!("-{sig}"));
        assert_eq!(
            d.wait(Duration::from_secs(30)),
            Some(0),
            "SIG{sig} when ready:\n{}",
            d.text()
        );
        assert!(
            d.has(&format!("stopped (SIG{sig}), everything vented")),
            "{}",
            d.text()
        );
        assert!(d.has("active -> finalized"), "{}", d.text());
        let files = recordings(&rec);
        assert_eq!(files.len(), 1, "{files:?}");
        assert!(
            complete_mcap(&files[0]),
            "SIG{sig}: the recording has no footer"
        );
    }
    println!("{}", rows.join("\n"));
}

#[test]
fn a_signal_while_connecting_to_a_board_that_never_answers_exits_zero_at_once() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("conn");
    // A pty nobody answers on: the daemon waits for a board (connect_timeout_s 30 s).
    use serialport::SerialPort;
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let device = slave.name().unwrap();
    drop(slave);
    let cfg = config(dir.path(), &p, |t| {
        no_ros(t)
            .replace("kind = \"sim\"", "kind = \"serial\"")
            .replace("device = \"\"", &format!("device = {device:?}"))
            .replace("connect_timeout_s = 5.0", "connect_timeout_s = 30.0")
    });
    let rec = dir.path().join("rec");
    let mut d = wormd(
        &cfg,
        &["--record-dir", &rec.to_string_lossy(), "--autostart"],
        &[],
    );
    std::thread::sleep(Duration::from_millis(1500));
    assert!(!d.has("wormd: ready"), "{}", d.text());
    let t0 = Instant::now();
    d.signal("-TERM");
    assert_eq!(d.wait(Duration::from_secs(10)), Some(0), "{}", d.text());
    println!(
        "SIGTERM while connecting: exit 0 after {:.2} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "the connect wait was not cut short"
    );
    for f in recordings(&rec) {
        assert!(complete_mcap(&f), "{} has no footer", f.display());
    }
    drop(master);
}

/// A config for the virtual board at `link` (serial, no ROS).
fn on_the_rig(dir: &Path, prefix: &str, link: &Path) -> PathBuf {
    config(dir, prefix, |t| {
        no_ros(t)
            .replace("kind = \"sim\"", "kind = \"serial\"")
            .replace(
                "device = \"\"",
                &format!("device = {:?}", link.to_string_lossy()),
            )
    })
}

/// Starts the virtual board on a pty at `link`; waits for its device line.
fn rig(link: &Path) -> Proc {
    let mut c = Command::new(bin("wormctl"));
    c.args(["rig", "--transport", "serial", "--link"]).arg(link);
    let r = Proc::spawn(c);
    r.wait_line("/dev/", Duration::from_secs(20));
    r
}

#[test]
fn a_stalled_control_loop_has_the_virtual_rig_vent_within_its_watchdog_and_is_reported() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("stall");
    let link = dir.path().join("rig0");
    let board = rig(&link);
    let cfg = on_the_rig(dir.path(), &p, &link);
    // The loop stalls for 1 s, 6 s after it started (under `stall_exit_s`: it comes back).
    let hooks = [("SOFTWORM_TEST_HOOKS", "stall=6:1".to_string())];
    let mut d = wormd(&cfg, &["--no-record", "--autostart"], &hooks);
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let o = ctl(&p, &["set-pressure", "extender", "50"]);
    assert!(o.status.success(), "{}", out(&o));
    // What a topic shows is what the board acknowledged: the ramp's end, 50 kPa.
    wait_status(
        &p,
        "extender held at 50 kPa, acknowledged",
        Duration::from_secs(10),
        |s| pressure_kpa(s, 1) > 45.0 && s["segments"][1]["setpoint_pa"] == 50e3,
    );
    let stalled = d.wait_line(
        "test hook: the control loop was stalled",
        Duration::from_secs(20),
    );
    let from_ns = unix_ns_in(&stalled);
    let vented = board.wait_line("everything vented", Duration::from_secs(5));
    let vented_ns = unix_ns_in(&vented);
    let after_ms = (vented_ns as f64 - from_ns as f64) / 1e6;
    println!("stall at unix {from_ns}: the rig vented {after_ms:.1} ms later ({vented})");
    assert!(
        (0.0..300.0).contains(&after_ms),
        "the rig vented {after_ms:.1} ms after the loop stalled: not within its 300 ms watchdog"
    );
    // The daemon said so while it happened, and faulted on what the board did.
    assert!(
        d.has("control loop: the control loop stalled"),
        "{}",
        d.text()
    );
    d.wait_line("the driver vented the board", Duration::from_secs(10));
    let s = wait_status(&p, "faulted and closed", Duration::from_secs(10), |s| {
        s["lifecycle"] == "unconfigured" && !s["faults"].as_array().unwrap().is_empty()
    });
    println!("after the stall: {}", s["faults"][0]);
    assert!(s["health"]["loop"]["stalls"].as_u64().unwrap() >= 1, "{s}");
    assert!(
        s["health"]["loop"]["longest_period_s"].as_f64().unwrap() > 0.9,
        "{s}"
    );
    assert!(
        s["segments"][1]["pressure_pa"]
            .as_f64()
            .is_none_or(|p| p < 5e3),
        "{s}"
    );
    d.signal("-TERM");
    assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());
}

#[test]
fn a_stall_past_stall_exit_or_a_control_thread_panic_vents_and_exits_70() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("fatal");
    let link = dir.path().join("rig0");
    let board = rig(&link);
    let cfg = on_the_rig(dir.path(), &p, &link);
    for (hook, want) in [
        ("stall=5:30", "the control loop has not run for"),
        ("panic=5", "the control thread panicked"),
    ] {
        let rec = dir.path().join(format!("rec-{}", &hook[..5]));
        let vents_before = board.count("everything vented");
        let mut d = wormd(
            &cfg,
            &["--record-dir", &rec.to_string_lossy(), "--autostart"],
            &[("SOFTWORM_TEST_HOOKS", hook.to_string())],
        );
        d.wait_line("wormd: ready", Duration::from_secs(60));
        let o = ctl(&p, &["set-pressure", "rear anchor", "40"]);
        assert!(o.status.success(), "{}", out(&o));
        let code = d.wait(Duration::from_secs(30));
        let exited = Instant::now();
        // From the first word of trouble (the stall reported, the panic) to the exit.
        let first = d
            .lines
            .lock()
            .unwrap()
            .iter()
            .find(|(_, l)| l.contains("stalled") || l.contains("panicked"))
            .map(|(t, _)| *t);
        println!(
            "{hook}: exit {code:?} {:.2} s after the first report of it",
            first.map_or(f64::NAN, |t| exited.duration_since(t).as_secs_f64())
        );
        assert_eq!(code, Some(70), "{hook}:\n{}", d.text());
        assert!(d.has(want), "{hook}:\n{}", d.text());
        assert!(d.has("everything vented"), "{hook}:\n{}", d.text());
        // The board was vented (by the driver's emergency path, its liveness or its watchdog).
        let t1 = Instant::now();
        while board.count("everything vented") <= vents_before {
            assert!(
                t1.elapsed() < Duration::from_secs(5),
                "{hook}: the board was not vented:\n{}",
                board.text()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let files = recordings(&rec);
        assert_eq!(files.len(), 1, "{files:?}");
        assert!(complete_mcap(&files[0]), "{hook}: the recording was closed");
    }
}

#[test]
fn a_surface_that_panics_is_restarted_and_reported() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("panic");
    let cfg = config(dir.path(), &p, |t| {
        no_ros(t)
            .replace("[foxglove]\nenabled = false", "[foxglove]\nenabled = true")
            .replace("port = 8765", "port = 0")
    });
    for surface in ["ipc", "foxglove"] {
        let mut d = wormd(
            &cfg,
            &["--no-record", "--autostart"],
            &[("SOFTWORM_TEST_HOOKS", format!("surface_panic={surface}:4"))],
        );
        d.wait_line("wormd: ready", Duration::from_secs(60));
        let o = ctl(&p, &["set-pressure", "rear anchor", "30"]);
        assert!(o.status.success(), "{}", out(&o));
        d.wait_line(
            &format!("{surface}: died: panicked"),
            Duration::from_secs(20),
        );
        let s = wait_status(&p, "restarted", Duration::from_secs(20), |s| {
            s["health"]["surfaces"][surface]["restarts"] == 1
                && s["health"]["surfaces"][surface]["state"] == "up"
        });
        assert!(pressure_kpa(&s, 0) > 25.0, "under control: {s}");
        assert!(d.child.try_wait().unwrap().is_none());
        d.signal("-INT");
        assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());
    }
}

#[test]
fn the_ros_node_that_panics_is_rebuilt_and_the_worm_stays_under_control() {
    // The ROS node's thread carries the /clock, /tf and scene timers too: a panic there is
    // a surface's, restarted and reported, while the loop holds what it was told.
    let _one = one_at_a_time();
    let Some(py) = python::python_with("rclpy, lifecycle_msgs.srv") else {
        println!("skipped: no rclpy peer (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("rospanic");
    let cfg = config(dir.path(), &p, |t| t);
    let dom = domain(2);
    let env = [
        ("ROS_DOMAIN_ID", dom.to_string()),
        ("SOFTWORM_TEST_HOOKS", "surface_panic=ros:4".to_string()),
    ];
    let mut d = wormd(&cfg, &["--no-record", "--autostart"], &env);
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let o = ctl(&p, &["set-pressure", "rear anchor", "30"]);
    assert!(o.status.success(), "{}", out(&o));
    d.wait_line("ros: died: panicked", Duration::from_secs(20));
    let s = wait_status(&p, "restarted", Duration::from_secs(30), |s| {
        s["health"]["surfaces"]["ros"]["restarts"] == 1
            && s["health"]["surfaces"]["ros"]["state"] == "up"
    });
    assert!(pressure_kpa(&s, 0) > 25.0, "under control: {s}");
    // The rebuilt node is on the graph again and answers.
    let o = Command::new(&py)
        .arg(root().join("tests/py/ros_node_seen.py"))
        .arg("20")
        .env("ROS_DOMAIN_ID", dom.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("\"seen\": true") && text.contains("\"state\": \"active\""),
        "{}",
        out(&o)
    );
    assert!(d.child.try_wait().unwrap().is_none());
    d.signal("-INT");
    assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());
}

/// Runs `cmd` inside a mount namespace of its own with a `size` tmpfs on `at`; `None` when
/// this machine cannot (said by the caller).
fn in_small_disk(at: &Path, size: &str, cmd: &[String]) -> Option<Command> {
    let ok = Command::new("unshare")
        .args([
            "-m",
            "sh",
            "-c",
            "mount -t tmpfs -o size=64k tmpfs /mnt 2>/dev/null",
        ])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        return None;
    }
    let script = format!(
        "mount -t tmpfs -o size={size} tmpfs {} && exec \"$@\"",
        at.display()
    );
    let mut c = Command::new("unshare");
    c.args(["-m", "sh", "-c", &script, "sh"]).args(cmd);
    Some(c)
}

#[test]
fn a_full_disk_stops_the_recording_and_says_so_everywhere() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("disk");
    let cfg = config(dir.path(), &p, no_ros);
    let rec = dir.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    let cmd: Vec<String> = [
        bin("wormd").to_string_lossy().to_string(),
        "--config".into(),
        cfg.to_string_lossy().to_string(),
        "--record-dir".into(),
        rec.to_string_lossy().to_string(),
        "--autostart".into(),
    ]
    .into();
    let Some(c) = in_small_disk(&rec, "192k", &cmd) else {
        println!("skipped: cannot mount a tmpfs in a mount namespace here (no CAP_SYS_ADMIN)");
        return;
    };
    let mut d = Proc::spawn(c);
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let s = wait_status(&p, "the disk fills", Duration::from_secs(60), |s| {
        s["health"]["recording"] == "disk full"
    });
    println!("full disk: {}", s["health"]["problem"]);
    assert!(
        s["health"]["problem"]
            .as_str()
            .unwrap()
            .contains("No space left"),
        "{s}"
    );
    assert_eq!(s["health"]["ok"], false);
    assert!(d.has("recording: recording disk full"), "{}", d.text());
    // The robot goes on under control.
    let o = ctl(&p, &["set-pressure", "extender", "30"]);
    assert!(o.status.success(), "{}", out(&o));
    d.signal("-TERM");
    assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());

    // `wormctl drive --mcap` onto a full disk: exit 1 saying so, not 0 with a cut file.
    let mcap = rec.join("drive.mcap");
    let cmd: Vec<String> = [
        bin("wormctl").to_string_lossy().to_string(),
        "drive".into(),
        "--transport".into(),
        "sim".into(),
        "--cycles".into(),
        "2".into(),
        "--no-realtime".into(),
        "--mcap".into(),
        mcap.to_string_lossy().to_string(),
    ]
    .into();
    let o = in_small_disk(&rec, "96k", &cmd).unwrap().output().unwrap();
    println!(
        "drive --mcap on a full disk: {}",
        out(&o).lines().last().unwrap_or("")
    );
    assert_eq!(o.status.code(), Some(1), "{}", out(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("disk full"),
        "{}",
        out(&o)
    );
}

#[test]
fn a_recorder_that_panics_is_reported_and_the_run_goes_on() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("recpanic");
    let cfg = config(dir.path(), &p, no_ros);
    let rec = dir.path().join("rec");
    let mut d = wormd(
        &cfg,
        &["--record-dir", &rec.to_string_lossy(), "--autostart"],
        &[("SOFTWORM_TEST_HOOKS", "recorder_panic=4".to_string())],
    );
    d.wait_line("wormd: ready", Duration::from_secs(60));
    let s = wait_status(&p, "recording stopped", Duration::from_secs(20), |s| {
        s["health"]["recording"] == "stopped"
    });
    assert!(
        s["health"]["problem"]
            .as_str()
            .unwrap()
            .contains("the recorder panicked"),
        "{s}"
    );
    assert_eq!(s["lifecycle"], "active");
    d.signal("-TERM");
    assert_eq!(d.wait(Duration::from_secs(20)), Some(0), "{}", d.text());
}

#[test]
fn a_second_daemon_with_the_same_names_is_refused_before_anything_runs() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let p = prefix("twice");
    let dom = domain(1);
    let env = [("ROS_DOMAIN_ID", dom.to_string())];
    let cfg = config(dir.path(), &p, |t| t);
    let mut first = wormd(&cfg, &["--no-record", "--autostart"], &env);
    first.wait_line("wormd: ready", Duration::from_secs(60));
    let rec = dir.path().join("rec2");
    // The same iceoryx2 prefix and ROS name on this machine: the lock.
    let mut second = wormd(
        &cfg,
        &["--record-dir", &rec.to_string_lossy(), "--autostart"],
        &env,
    );
    assert_eq!(
        second.wait(Duration::from_secs(30)),
        Some(2),
        "{}",
        second.text()
    );
    assert!(second.has("another wormd (pid"), "{}", second.text());
    assert!(recordings(&rec).is_empty(), "nothing recorded");
    // The same ROS name, another prefix, another lock folder: as from another machine on
    // the domain, the ROS graph tells.
    let other = tempfile::tempdir().unwrap();
    let cfg2 = config(other.path(), &format!("{p}-b"), |t| t);
    let mut env2 = env.to_vec();
    env2.push(("TMPDIR", other.path().to_string_lossy().to_string()));
    env2.push((
        "XDG_RUNTIME_DIR",
        other.path().to_string_lossy().to_string(),
    ));
    let mut third = wormd(
        &cfg2,
        &["--record-dir", &rec.to_string_lossy(), "--autostart"],
        &env2,
    );
    assert_eq!(
        third.wait(Duration::from_secs(30)),
        Some(2),
        "{}",
        third.text()
    );
    assert!(
        third.has("another node /softworm/wormd is on ROS domain"),
        "{}",
        third.text()
    );
    assert!(recordings(&rec).is_empty(), "nothing recorded");
    // The first one never noticed.
    assert!(first.child.try_wait().unwrap().is_none());
    assert!(status(&p).is_some_and(|s| s["lifecycle"] == "active"));
    first.signal("-TERM");
    assert_eq!(
        first.wait(Duration::from_secs(20)),
        Some(0),
        "{}",
        first.text()
    );
}

#[test]
fn names_dds_cannot_carry_are_refused_by_check_config() {
    let dir = tempfile::tempdir().unwrap();
    let long = format!("/{}", "n".repeat(10_000));
    let cfg = config(dir.path(), "swsup-names", |t| {
        t.replace(
            "namespace = \"/softworm\"",
            &format!("namespace = {long:?}"),
        )
    });
    let o = Command::new(bin("wormd"))
        .arg("--check-config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", out(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("255") && err.contains("ros.namespace"),
        "{err}"
    );
    let o = Command::new(bin("wormd"))
        .arg("--config")
        .arg(config(dir.path(), "swsup-names", |t| t))
        .args(["--namespace", &long])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", out(&o));
}
