//! The daemon as a ROS 2 user meets it: `wormd` on the simulated worm (and on the virtual
//! rig over a pty), driven only through ROS 2 from rclpy (a real peer, Fast DDS from the
//! registry's wheels), every DDS packet on loopback.

#[path = "support/daemon.rs"]
mod daemon;
#[path = "support/python.rs"]
mod python;

use serde_json::Value;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn wormctl() -> PathBuf {
    daemon::sibling("wormctl")
}

/// The rclpy peer with the daemon's interface package, or `None` outside run-all (said).
fn peer_python() -> Option<String> {
    python::python_with(
        "rclpy, softworm_interfaces.action, diagnostic_msgs.msg, lifecycle_msgs.srv",
    )
}

/// These tests run one at a time: each is a real-time run of a daemon (one over a pty with a
/// 0.5 s sample deadline), and two at once on two cores starve each other.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A domain of its own per test and test process.
fn domain(test: u16) -> u16 {
    20 + (std::process::id() % 30) as u16 * 4 + test
}

struct Daemon(Child);

impl Daemon {
    /// SIGTERM, then the exit status (the daemon vents and flushes first).
    fn terminate(&mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.0.try_wait().unwrap() {
                return s;
            }
            assert!(t0.elapsed() < Duration::from_secs(15), "wormd did not stop");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `wormd` with a config derived from `base` (edited by `edit`), on `domain`.
fn daemon(
    dir: &Path,
    base: &str,
    edit: impl Fn(String) -> String,
    domain: u16,
    extra: &[&str],
) -> Daemon {
    let text = std::fs::read_to_string(root().join("config").join(base)).unwrap();
    // These tests talk ROS 2 only; their daemons run side by side, so no iceoryx2 services.
    let text = edit(
        text.replace(
            "worm = \"worm.toml\"",
            &format!("worm = {:?}", root().join("config/worm.toml")),
        )
        .replace("[ipc]\nenabled = true", "[ipc]\nenabled = false"),
    );
    let cfg = dir.join("wormd.toml");
    std::fs::write(&cfg, text).unwrap();
    let (child, _) = daemon::spawn_until(
        Command::new(env!("CARGO_BIN_EXE_wormd"))
            .arg("--config")
            .arg(&cfg)
            .arg("--record-dir")
            .arg(dir.join("rec"))
            .args(extra)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stderr(Stdio::inherit()),
        "wormd: ready",
    );
    Daemon(child)
}

/// Runs `tests/py/SCRIPT ARGS` on `domain` and returns its RESULT; `during` is called every
/// 50 ms while it runs.
fn peer(
    py: &str,
    script: &str,
    domain: u16,
    args: &[&str],
    limit: Duration,
    mut during: impl FnMut(),
) -> Value {
    let py_dir = root().join("tests/py");
    let shared = root().join("crates/softworm-ros/tests/py");
    let mut child = Command::new(py)
        .arg(py_dir.join(script))
        .args(args)
        .env(
            "PYTHONPATH",
            format!("{}:{}", py_dir.display(), shared.display()),
        )
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("PYTHONUNBUFFERED", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python starts");
    let mut out_pipe = child.stdout.take().unwrap();
    let mut err_pipe = child.stderr.take().unwrap();
    let out_t = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out_pipe.read_to_string(&mut s);
        s
    });
    let err_t = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err_pipe.read_to_string(&mut s);
        s
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{script} did not finish within {limit:?}:\n{}",
                err_t.join().unwrap()
            );
        }
        during();
        std::thread::sleep(Duration::from_millis(50));
    };
    let (out, err) = (out_t.join().unwrap(), err_t.join().unwrap());
    assert!(status.success(), "{script} failed: {status}\n{out}\n{err}");
    let line = out
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("{script} printed no RESULT:\n{out}\n{err}"));
    serde_json::from_str(line).unwrap()
}

#[test]
fn a_whole_tube_run_through_ros_2_reaches_the_outcome_of_sim_tube_run() {
    let _one = one_at_a_time();
    let Some(py) = peer_python() else {
        println!("skipped: no rclpy peer with softworm_interfaces (run tests/setup-python)");
        return;
    };
    // The batch simulation's outcome, for the same robot, tube and seed.
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("sim.json");
    let out = Command::new(wormctl())
        .args(["sim", "tube-run", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sim: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let d = domain(0);
    let mut wormd = daemon(dir.path(), "wormd.toml", |t| t, d, &["--speed", "6"]);
    let r = peer(
        &py,
        "ros_tube_run.py",
        d,
        &["-0.5236", "0.4363"],
        Duration::from_secs(240),
        || {},
    );
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert_eq!(r["configure"], true);
    assert_eq!(r["activate"], true);
    assert_eq!(r["crawl"]["success"], true, "{}", r["crawl"]);
    assert!(
        r["crawl"]["message"]
            .as_str()
            .unwrap()
            .contains("end plate"),
        "{}",
        r["crawl"]
    );
    assert_eq!(r["insert"]["inserted"], true, "{}", r["insert"]);
    let report = &sim;
    let sim_cycles = report["cycles"].as_u64().unwrap() as i64;
    let ros_cycles = r["crawl"]["cycles"].as_u64().unwrap() as i64;
    assert!(
        (ros_cycles - sim_cycles).abs() <= 1,
        "cycles: ROS {ros_cycles}, sim {sim_cycles}"
    );
    let sim_mm = report["distance_m"].as_f64().unwrap() * 1e3;
    let ros_mm = r["final_state"]["distance_m"].as_f64().unwrap() * 1e3;
    assert!(
        (ros_mm - sim_mm).abs() < 10.0,
        "distance: ROS {ros_mm:.1} mm, sim {sim_mm:.1} mm"
    );
    assert_eq!(r["final_state"]["inserted"], true);
    assert_eq!(r["final_state"]["distance_source"], 1, "sim truth");
    // The daemon's recording of the run: both readers decode every message and agree.
    assert!(wormd.terminate().success(), "SIGTERM: exit 0");
    let [a, b] = recorded(&py, dir.path());
    let c = &counts(&a);
    assert_eq!(c, &counts(&b), "the readers agree");
    println!("recording of the ROS-driven run: {c:?}");
    for topic in [
        "/softworm/state",
        "/softworm/extender/pressure",
        "/softworm/twister/setpoint",
        "/softworm/gait/stage",
        "/softworm/events/lifecycle",
        "/softworm/events/service_calls",
        "/softworm/events/action_goals",
        "/softworm/events/action_results",
    ] {
        assert!(
            c.get(topic).copied().unwrap_or(0) > 0,
            "{topic} missing: {c:?}"
        );
    }
    assert!(
        c["/softworm/events/action_results"] >= 2,
        "crawl and insert results: {c:?}"
    );
    // The worm in 3D, recorded as the live node publishes it: every frame chains to `tube`,
    // the segment frames move with the tip, and both readers decode it alike.
    assert!(c.get("/tf").copied().unwrap_or(0) > 100, "{c:?}");
    assert_eq!(c.get("/tf"), c.get("/softworm/scene"), "{c:?}");
    assert_eq!(
        a.iter().filter(|(t, _)| t == "/tf").collect::<Vec<_>>(),
        b.iter().filter(|(t, _)| t == "/tf").collect::<Vec<_>>(),
        "the readers agree on /tf"
    );
    let tfs: Vec<&Value> = a
        .iter()
        .filter(|(t, _)| t == "/tf")
        .map(|(_, v)| &v["tf"])
        .collect();
    let frames = ["rear_anchor", "extender", "front_anchor", "twister", "tip"];
    for tf in &tfs {
        for f in frames {
            assert_eq!(tf[f][0], "tube", "{f} in {tf}");
        }
        // The twister's middle stays within its own length, connector and prongs of the tip.
        let d = ((tf["tip"][1].as_f64().unwrap() - tf["twister"][1].as_f64().unwrap()).powi(2)
            + (tf["tip"][2].as_f64().unwrap() - tf["twister"][2].as_f64().unwrap()).powi(2))
        .sqrt();
        assert!(d > 0.005 && d < 0.04, "tip - twister {d} m in {tf}");
    }
    let (first, last) = (tfs[0], tfs[tfs.len() - 1]);
    let moved = |f: &str| {
        ((last[f][1].as_f64().unwrap() - first[f][1].as_f64().unwrap()).powi(2)
            + (last[f][2].as_f64().unwrap() - first[f][2].as_f64().unwrap()).powi(2))
        .sqrt()
    };
    // Through the bend the chord is shorter than the path: at least half the crawl.
    for f in frames {
        assert!(moved(f) > 0.5 * sim_mm * 1e-3, "{f} moved {} m", moved(f));
    }
    // The tip ends at the plate, after the bend: it runs along +y there.
    assert!(last["tip"][2].as_f64().unwrap() > 0.03, "{last}");
    let scene = a
        .iter()
        .rev()
        .find(|(t, _)| t == "/softworm/scene")
        .map(|(_, v)| v)
        .unwrap();
    assert_eq!(scene["frames"], serde_json::json!(["tube"]), "{scene}");
    for ns in ["tube", "plate", "holes", "segments", "contact", "prongs"] {
        assert!(
            scene["markers"].as_array().unwrap().iter().any(|m| m == ns),
            "{ns} missing: {scene}"
        );
    }
    assert_eq!(scene["segment_lengths_m"].as_array().unwrap().len(), 4);
    let goals = events(&a, "/softworm/events/action_goals");
    let accepted: Vec<&str> = goals
        .iter()
        .filter(|g| g["accepted"] == true)
        .map(|g| g["action"].as_str().unwrap())
        .collect();
    assert_eq!(
        accepted,
        ["/softworm/crawl", "/softworm/insert"],
        "{goals:#?}"
    );
    println!(
        "tube run through ROS 2: {ros_cycles} cycles, {ros_mm:.1} mm, inserted after {} attempts \
         (sim tube-run: {sim_cycles} cycles, {sim_mm:.1} mm, {} attempts); get_state p50 {:.2} ms p99 {:.2} ms; \
         crawl goal -> first feedback {:.1} ms; loop period p99 {} us, max {} us",
        r["insert"]["attempts"],
        report["insertion_attempts"],
        r["get_state_ms"]["p50"].as_f64().unwrap(),
        r["get_state_ms"]["p99"].as_f64().unwrap(),
        r["crawl"]["first_feedback_ms"].as_f64().unwrap_or(f64::NAN),
        r["diagnostics"]["wormd: control loop/period_p99_us"],
        r["diagnostics"]["wormd: control loop/period_max_us"],
    );
}

/// The daemon's recording in `dir/rec`, every file in order, read by both Python readers
/// (`tests/py/mcap_messages.py`): per reader (`mcap`, `rosbags`), every message as
/// (topic, value), files in order.
fn recorded(py: &str, dir: &Path) -> [Vec<(String, Value)>; 2] {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no recording");
    let read = Command::new(py)
        .arg(root().join("tests/py/mcap_messages.py"))
        .args(&files)
        .output()
        .unwrap();
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let v: Value = serde_json::from_slice(&read.stdout).unwrap();
    ["mcap", "rosbags"].map(|reader| {
        files
            .iter()
            .flat_map(|f| {
                v[f.to_str().unwrap()][reader]["messages"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|m| (m[0].as_str().unwrap().to_string(), m[2].clone()))
                    .collect::<Vec<_>>()
            })
            .collect()
    })
}

/// Per topic, how many messages.
fn counts(messages: &[(String, Value)]) -> std::collections::BTreeMap<String, u64> {
    let mut c = std::collections::BTreeMap::new();
    for (topic, _) in messages {
        *c.entry(topic.clone()).or_insert(0u64) += 1;
    }
    c
}

/// The JSON events recorded on one `/softworm/events/<kind>` topic, in order.
fn events(messages: &[(String, Value)], topic: &str) -> Vec<Value> {
    messages
        .iter()
        .filter(|(t, _)| t == topic)
        .map(|(_, v)| serde_json::from_str(v.as_str().expect("a std_msgs/String")).unwrap())
        .collect()
}

#[test]
fn action_goals_from_rclpy_are_recorded_on_action_goals_and_not_as_service_calls() {
    let _one = one_at_a_time();
    let Some(py) = peer_python() else {
        println!("skipped: no rclpy peer with softworm_interfaces (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = domain(2);
    let mut wormd = daemon(dir.path(), "wormd.toml", |t| t, d, &["--speed", "6"]);
    let r = peer(&py, "ros_goals.py", d, &[], Duration::from_secs(120), || {});
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert_eq!(r["configure"], true);
    assert_eq!(r["activate"], true);
    assert_eq!(r["crawl_nan_accepted"], false);
    assert_eq!(r["insert_accepted"], false);
    assert_eq!(r["crawl_accepted"], true);
    assert_eq!(r["second_crawl_accepted"], false);
    let cr = &r["crawl_result"];
    assert_eq!(cr["success"], true, "{cr}");
    assert_eq!(cr["cycles"], 1, "{cr}");
    // The message's figure is the model's estimate and says so; distance_m is the sim's
    // truth (the daemon's sim backend), so the two need not agree.
    let m = cr["message"].as_str().unwrap();
    assert!(
        m.contains("mm by the model's estimate in 1 cycles")
            && m.contains("holding: both anchors on, extender vented"),
        "{cr}"
    );
    assert!(wormd.terminate().success(), "SIGTERM: exit 0");

    let [a, b] = recorded(&py, dir.path());
    assert_eq!(a, b, "the readers agree message for message");
    let goals = events(&a, "/softworm/events/action_goals");
    println!("action goals recorded: {goals:#?}");
    let norm = |g: &Value| {
        let mut g = g.clone();
        g.as_object_mut().unwrap().remove("message");
        g
    };
    let goals_wo_message: Vec<Value> = goals.iter().map(norm).collect();
    let accepted = &goals
        .iter()
        .find(|g| g["accepted"] == true)
        .expect("the accepted crawl goal")["goal_id"];
    let id = accepted
        .as_str()
        .expect("an accepted goal has its id")
        .to_string();
    assert_eq!(
        goals_wo_message,
        vec![
            serde_json::json!({"event": "action_goal", "action": "/softworm/crawl",
                "goal_id": null, "goal": {"distance_m": null, "cycles": 0}, "accepted": false}),
            serde_json::json!({"event": "action_goal", "action": "/softworm/insert",
                "goal_id": null, "goal": {"hole_angle_rad": -0.5, "tolerance_rad": 0.25},
                "accepted": false}),
            serde_json::json!({"event": "action_goal", "action": "/softworm/crawl",
                "goal_id": id, "goal": {"distance_m": 0.0, "cycles": 1}, "accepted": true}),
            serde_json::json!({"event": "action_goal", "action": "/softworm/crawl",
                "goal_id": null, "goal": {"distance_m": 0.004, "cycles": 3}, "accepted": false}),
        ],
        "{goals:#?}"
    );
    // Each says why: the refusals' reasons, the accepted goal's number.
    for (g, words) in goals.iter().zip([
        "finite number",
        "end plate",
        &format!("goal {id} accepted"),
        "already running",
    ]) {
        assert!(g["message"].as_str().unwrap().contains(words), "{g}");
    }
    // The result names the same goal; no goal went to the service calls.
    let results = events(&a, "/softworm/events/action_results");
    assert!(
        results.iter().any(|x| x["goal_id"] == id.as_str()
            && x["action"] == "/softworm/crawl"
            && x["status"] == "succeeded"),
        "{results:#?}"
    );
    let calls = events(&a, "/softworm/events/service_calls");
    assert!(
        !calls.is_empty(),
        "the lifecycle requests are service calls"
    );
    for c in &calls {
        let service = c["service"].as_str().unwrap();
        assert!(
            !service.ends_with("/crawl") && !service.ends_with("/insert"),
            "a goal recorded as a service call: {c}"
        );
    }
}

/// `wormctl rig` serving serial frames on a pty linked at `link`; killed when dropped.
struct RigProcess(Child);

impl RigProcess {
    fn start(link: &Path) -> RigProcess {
        let (child, _) = daemon::spawn_until(
            Command::new(wormctl())
                .args(["rig", "--transport", "serial", "--realtime", "70", "--link"])
                .arg(link)
                .stderr(Stdio::inherit()),
            "/dev/",
        );
        RigProcess(child)
    }
}

impl Drop for RigProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn over_the_virtual_rig_a_killed_rig_is_reported_vented_and_recovered_from() {
    let _one = one_at_a_time();
    let Some(py) = peer_python() else {
        println!("skipped: no rclpy peer with softworm_interfaces (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("rig0");
    let mut rig = Some(RigProcess::start(&link));
    let d = domain(1);
    let shown = link.display().to_string();
    // The robot as configured, with the CI-tolerant dropout deadline the HIL tests use (a
    // loaded CI machine can hold a pty back for more than the default 0.1 s).
    let worm = dir.path().join("worm.toml");
    std::fs::write(&worm, "[gait]\nsample_timeout_s = 0.5\n").unwrap();
    let worm_shown = worm.display().to_string();
    let _wormd = daemon(
        dir.path(),
        "wormd-hil.toml",
        |t| {
            t.replace(
                "device = \"/tmp/softworm-rig\"",
                &format!("device = {shown:?}"),
            )
            .replace(
                &format!("worm = {:?}", root().join("config/worm.toml")),
                &format!("worm = {worm_shown:?}"),
            )
        },
        d,
        &[],
    );
    let kill_file = dir.path().join("kill-now");
    let kill_arg = kill_file.display().to_string();
    let mut restarted = false;
    let r = peer(
        &py,
        "ros_tube_run.py",
        d,
        &["-0.5236", "0.4363", "--kill-file", &kill_arg],
        Duration::from_secs(180),
        || {
            if !restarted && kill_file.exists() {
                // The cable is pulled (SIGKILL), and the board comes back at the same path.
                drop(rig.take());
                std::thread::sleep(Duration::from_millis(500));
                rig = Some(RigProcess::start(&link));
                restarted = true;
            }
        },
    );
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert!(restarted, "the crawl never reached its first cycle");
    // Reported either way: the link's loss in `state` or a fault, ERROR on /diagnostics.
    let faults = r["faults_seen"].to_string();
    assert!(
        r["link_down_seen"] == true || faults.contains("sensor dropout"),
        "neither the link's loss nor a fault was shown: {r}"
    );
    assert!(
        r["diag_levels"].to_string().contains('2'),
        "ERROR on /diagnostics: {}",
        r["diag_levels"]
    );
    if r["crawl"]["success"] == true {
        // Recovered as the driver does: the board kept its configuration through the blip
        // and was resumed before the sample deadline; the goal went on.
        println!("rig killed and restarted: the driver resumed the board, the crawl went on");
        assert_eq!(r["crawl"]["cycles"], 3, "{}", r["crawl"]);
        assert_eq!(r["after"]["lifecycle"], "active");
    } else {
        // Faulted safely: the fault in the state, the error state in the lifecycle, every
        // segment vented; then cleared, configured again, one more cycle crawled.
        println!("rig killed and restarted: faulted safely ({faults}), then recovered");
        assert!(faults.contains("sensor dropout"), "{faults}");
        assert!(
            r["lifecycle_seen"].to_string().contains("errorprocessing"),
            "{}",
            r["lifecycle_seen"]
        );
        assert!(
            r["after"]["vented"]
                .as_array()
                .unwrap()
                .iter()
                .all(|v| v == true),
            "{}",
            r["after"]
        );
        assert_eq!(r["reconfigure"], true);
        assert_eq!(r["reactivate"], true);
        assert_eq!(
            r["crawl_after_recovery"]["success"], true,
            "{}",
            r["crawl_after_recovery"]
        );
    }
}

/// The values the rclpy peer reads back, as JSON numbers and strings.
fn params_seen(r: &Value) -> Vec<(String, Value)> {
    let mut v: Vec<(String, Value)> = r["values"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn ros_args_and_parameter_files_name_the_node_and_set_its_parameters() {
    let _one = one_at_a_time();
    let Some(py) = peer_python() else {
        println!("skipped: no rclpy peer with softworm_interfaces (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // The standard YAML: a wildcard for every node, and this node by its full name; a
    // value for another node is left alone.
    std::fs::write(
        dir.path().join("params.yaml"),
        "/**:\n  ros__parameters:\n    settle_dwell_s: 0.2\n    stroke_m: 0.005\n    \
         use_sim_time: false\n/worm2/worm:\n  ros__parameters:\n    friction_safety_factor: 2.0\n\
         /other/node:\n  ros__parameters:\n    settle_band_pa: 9000.0\n",
    )
    .unwrap();
    let d = domain(3);
    let params = dir.path().join("params.yaml");
    let mut wormd = daemon(
        dir.path(),
        "wormd.toml",
        // wormd.toml's [parameters] sit under the command line's.
        |t| t + "\n[parameters]\nstroke_m = 0.004\nsettle_band_pa = 1500.0\n",
        d,
        &[
            "--ros-args",
            "-p",
            "stroke_m:=0.007",
            "-r",
            "__ns:=/worm2",
            "-r",
            "__node:=worm",
            "--params-file",
            params.to_str().unwrap(),
            "-p",
            "gait_mode:=timed",
        ],
    );
    let r = peer(
        &py,
        "ros_params.py",
        d,
        &[
            "30",
            "/worm2",
            "worm",
            "stroke_m",
            "settle_dwell_s",
            "settle_band_pa",
            "friction_safety_factor",
            "gait_mode",
        ],
        Duration::from_secs(60),
        || {},
    );
    assert_eq!(r["seen"], true, "{r}");
    assert!(
        !r["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|n| n == "/softworm/wormd"),
        "{r}"
    );
    let seen = params_seen(&r);
    let want: Vec<(String, Value)> = [
        ("friction_safety_factor", serde_json::json!(2.0)),
        ("gait_mode", serde_json::json!("timed")),
        // wormd.toml's, nothing later sets it.
        ("settle_band_pa", serde_json::json!(1500.0)),
        ("settle_dwell_s", serde_json::json!(0.2)),
        // -p 7 mm, then the file's 5 mm (given after it): the file's stands.
        ("stroke_m", serde_json::json!(0.005)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    assert_eq!(seen, want, "{r}");
    assert!(wormd.terminate().success());
}

#[test]
fn a_parameter_the_model_cannot_honour_stops_the_start_with_its_source() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_wormd"))
        .arg("--check-config")
        .arg(root().join("config/wormd.toml"))
        .args(["--ros-args", "-p", "stroke_m:=0.02"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("-p stroke_m:=0.02") && err.contains("cannot give a 20.00 mm stroke"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_wormd"))
        .arg("--check-config")
        .arg(root().join("config/wormd.toml"))
        .args(["--ros-args", "-r", "chatter:=talk"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("__node:= and __ns:="));
}

#[test]
fn the_launch_files_command_line_names_the_node_and_sets_its_parameters() {
    let _one = one_at_a_time();
    let Some(py) = peer_python() else {
        println!("skipped: no rclpy peer with softworm_interfaces (run tests/setup-python)");
        return;
    };
    // The ROS 2 launch package is not on the package registry, so launch itself cannot run
    // here: the launch file's node_command builds the command line as launch_ros's Node
    // does (a dict and a YAML path as --params-file, the name and namespace as remaps).
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("config/wormd.toml")).unwrap();
    let cfg = dir.path().join("wormd.toml");
    std::fs::write(
        &cfg,
        text.replace(
            "worm = \"worm.toml\"",
            &format!("worm = {:?}", root().join("config/worm.toml")),
        )
        .replace("[ipc]\nenabled = true", "[ipc]\nenabled = false"),
    )
    .unwrap();
    let yaml = dir.path().join("params.yaml");
    std::fs::write(
        &yaml,
        "/**/launched:\n  ros__parameters:\n    settle_dwell_s: 0.3\n    stroke_m: 0.0055\n",
    )
    .unwrap();
    let build = Command::new(&py)
        .arg("-c")
        .arg(
            "import importlib.util, json, sys\n\
             spec = importlib.util.spec_from_file_location('wormd_launch', sys.argv[1])\n\
             m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n\
             print(json.dumps(m.node_command(sys.argv[2], sys.argv[3], \
             parameters=[{'stroke_m': 0.007, 'gait_mode': 'timed'}, sys.argv[4]], \
             name='launched', namespace='/worm3', record_dir=sys.argv[5], \
             params_folder=sys.argv[6])))",
        )
        .arg(root().join("launch-scripts/wormd.launch.py"))
        .arg(env!("CARGO_BIN_EXE_wormd"))
        .arg(&cfg)
        .arg(&yaml)
        .arg(dir.path().join("rec"))
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        build.status.success(),
        "{}",
        String::from_utf8_lossy(&build.stderr)
    );
    let cmd: Vec<String> = serde_json::from_slice(&build.stdout).unwrap();
    let ros = cmd.iter().position(|a| a == "--ros-args").unwrap();
    assert_eq!(
        cmd[ros + 1..ros + 5],
        ["-r", "__node:=launched", "-r", "__ns:=/worm3"]
    );
    let d = domain(3);
    let (child, _) = daemon::spawn_until(
        Command::new(&cmd[0])
            .args(&cmd[1..])
            .env("ROS_DOMAIN_ID", d.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stderr(Stdio::inherit()),
        "wormd: ready",
    );
    let mut wormd = Daemon(child);
    let r = peer(
        &py,
        "ros_params.py",
        d,
        &[
            "30",
            "/worm3",
            "launched",
            "stroke_m",
            "settle_dwell_s",
            "gait_mode",
        ],
        Duration::from_secs(60),
        || {},
    );
    assert_eq!(r["seen"], true, "{r}");
    let seen = params_seen(&r);
    assert_eq!(
        seen,
        [
            ("gait_mode".to_string(), serde_json::json!("timed")),
            ("settle_dwell_s".to_string(), serde_json::json!(0.3)),
            // The dict, then the file: the file (given after it) wins.
            ("stroke_m".to_string(), serde_json::json!(0.0055)),
        ],
        "{r}"
    );
    assert!(wormd.terminate().success());
}

#[test]
fn the_simulated_worm_publishes_clock_and_stamps_with_it_under_use_sim_time() {
    let _one = one_at_a_time();
    let Some(py) = peer_python() else {
        println!("skipped: no rclpy peer with softworm_interfaces (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = domain(3);
    let mut wormd = daemon(
        dir.path(),
        "wormd.toml",
        |t| t,
        d,
        &["--speed", "5", "--ros-args", "-p", "use_sim_time:=true"],
    );
    let r = peer(
        &py,
        "ros_clock.py",
        d,
        &["30", "3"],
        Duration::from_secs(60),
        || {},
    );
    println!("{r}");
    assert_eq!(r["clock_seen"], true, "{r}");
    // Five simulated seconds per second, as --speed 5 runs the loop; a busy machine may run
    // it slower, never faster.
    let ratio = r["sim_per_wall"].as_f64().unwrap();
    assert!((3.0..=5.5).contains(&ratio), "{ratio} simulated s per s");
    // wormd's stamps are on the same clock (simulated seconds since the start, not the
    // epoch), within a few of its publishing periods.
    let lag = r["state_minus_clock_s"].as_f64().unwrap();
    assert!(lag.abs() < 0.5, "state - /clock = {lag} s");
    assert!(r["state_stamp_s"].as_f64().unwrap() < 1e6, "{r}");
    // The publisher has the standard type.
    let pubs: Vec<&str> = r["clock_publishers"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert_eq!(pubs, ["/softworm/wormd rosgraph_msgs/msg/Clock"], "{r}");
    assert!(wormd.terminate().success());
}

#[test]
fn the_worm_in_3d_is_published_as_markers_rviz_and_foxglove_read() {
    let _one = one_at_a_time();
    let Some(py) = python::python_with("rclpy, softworm_interfaces.action, visualization_msgs.msg")
    else {
        println!("skipped: no rclpy peer with visualization_msgs (run tests/setup-python)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = domain(3);
    let mut wormd = daemon(dir.path(), "wormd.toml", |t| t, d, &["--autostart"]);
    let r = peer(
        &py,
        "ros_scene.py",
        d,
        &["30", "/softworm/scene"],
        Duration::from_secs(60),
        || {},
    );
    assert_eq!(r["messages"], 3, "{r}");
    assert_eq!(
        r["types_on_graph"],
        serde_json::json!([["visualization_msgs/msg/MarkerArray"]]),
        "{r}"
    );
    assert_eq!(r["frames"], serde_json::json!(["tube"]), "{r}");
    let segs = r["segments"].as_array().unwrap();
    assert_eq!(segs.len(), 4, "{r}");
    // Vented, each segment at its rest length and the 8 mm diameter of the default worm.
    for (s, rest_mm) in segs.iter().zip([25.0, 40.0, 25.0, 30.0]) {
        let len_mm = s[1].as_f64().unwrap() * 1e3;
        let dia_mm = s[2].as_f64().unwrap() * 1e3;
        assert!((len_mm - rest_mm).abs() < 0.5, "{s} vs {rest_mm} mm");
        assert!((dia_mm - 8.0).abs() < 0.3, "{s}");
    }
    assert!(wormd.terminate().success());
}
