//! The node against a real ROS 2 peer: rclpy on Fast DDS (the registry's `ros-*` wheels),
//! every packet on loopback, a distinct domain per test. The Python scripts in `tests/py`
//! only observe and report one JSON line; the judging is here.

use serde_json::Value;
use softworm_config::Scenario;
use softworm_ros::{RosNode, RosOptions};
use softworm_runtime::*;
use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../../../tests/support/python.rs"]
mod python;

/// One ROS test at a time: they measure rates and latencies on a 2-core machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const STANDARD: &str = "rclpy, lifecycle_msgs.srv, std_srvs.srv, diagnostic_msgs.msg, \
                        rcl_interfaces.srv, sensor_msgs.msg";

fn runtime(speed: f64) -> Runtime {
    runtime_of(Scenario::paper_worm(), speed)
}

fn runtime_of(sc: Scenario, speed: f64) -> Runtime {
    Runtime::spawn(
        RuntimeConfig {
            segments: sc.segments.clone(),
            gait: sc.gait.clone(),
            rate_hz: 1000.0,
            speed,
            realtime: RealtimePolicy::OFF,
            recorder: None,
            autostart: false,
            supervision: Default::default(),
            test_hooks: Default::default(),
        },
        Box::new(SimBackend::new(sc.plant.clone())),
    )
    .expect("runtime starts")
}

/// A domain of its own per test and per test process (other workers may run the same tests).
fn domain(test: u16) -> u16 {
    60 + (std::process::id() % 40) as u16 * 4 + test
}

fn node(h: Handle, domain_id: u16) -> RosNode {
    RosNode::start(
        h,
        RosOptions {
            domain_id,
            localhost_only: true,
            // As wormd tells it: the simulated worm's board and the paper worm's channels.
            hardware: softworm_ros::translate::Hardware {
                board: "sim".into(),
                segments: Scenario::paper_worm()
                    .segments
                    .iter()
                    .map(|s| softworm_ros::translate::SegmentHardware {
                        channel: s.channel as u8,
                        max_pressure_pa: s.max_pressure_pa,
                    })
                    .collect(),
            },
            ..RosOptions::default()
        },
    )
    .expect("the ROS node starts")
}

/// Runs a peer script and returns its JSON result (the script's stderr is shown).
fn peer(py: &str, script: &str, domain_id: u16, args: &[&str], limit: Duration) -> Value {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/py");
    let mut child = Command::new(py)
        .arg(dir.join(script))
        .args(args)
        .current_dir(&dir)
        .env("PYTHONPATH", &dir)
        .env("ROS_DOMAIN_ID", domain_id.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("PYTHONUNBUFFERED", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python starts");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            let mut err = String::new();
            let _ = child.stderr.take().unwrap().read_to_string(&mut err);
            panic!("{script} did not finish within {limit:?}; stderr:\n{err}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (mut out, mut err) = (String::new(), String::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    eprintln!("--- {script} stderr ---\n{err}");
    assert!(status.success(), "{script} failed: {status}\n{out}\n{err}");
    let line = out
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("{script} printed no RESULT line:\n{out}"));
    serde_json::from_str(line).expect("the result is JSON")
}

fn has_type(map: &Value, name: &str, ty: &str) -> bool {
    map[name]
        .as_array()
        .is_some_and(|a| a.iter().any(|t| t == ty))
}

fn strs(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.to_string()).collect())
        .unwrap_or_default()
}

#[test]
fn graph_lifecycle_topics_services_and_parameters_from_rclpy() {
    let Some(py) = python::python_with(STANDARD) else {
        println!("skipped: no rclpy with the standard interfaces (tests/setup-python)");
        return;
    };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    // The supply lines' lags measured on the plant, as wormd does on the simulated worm, so
    // the timed gait can be chosen by parameter.
    let mut sc = Scenario::paper_worm();
    (sc.gait.line_time_s, sc.gait.vent_time_s) =
        softworm_config::line_time_constants(&sc).expect("the lines' step test");
    let rt = runtime_of(sc, 4.0);
    let h = rt.handle();
    let d = domain(0);
    let n = node(h.clone(), d);
    assert_eq!(n.fully_qualified_name(), "/softworm/wormd");
    // A tunable changed by another surface shows as the parameter's value.
    let mut t = h.tunables();
    t.settle_dwell_s *= 1.5;
    let dwell = t.settle_dwell_s;
    assert!(
        h.request_blocking(Request::SetTunables(t), Duration::from_secs(10))
            .unwrap()
            .ok
    );
    let r = peer(&py, "graph_lifecycle.py", d, &[], Duration::from_secs(150));
    assert_eq!(r["params_before"]["settle_dwell_s"].as_f64(), Some(dwell));

    // The graph.
    assert!(
        strs(&r["nodes"]).iter().any(|x| x == "\"/softworm/wormd\""),
        "{}",
        r["nodes"]
    );
    let topics = &r["topics"];
    for seg in ["rear_anchor", "extender", "front_anchor", "twister"] {
        for what in ["pressure", "setpoint"] {
            let t = format!("/softworm/{seg}/{what}");
            assert!(
                has_type(topics, &t, "sensor_msgs/msg/FluidPressure"),
                "{t}: {topics}"
            );
        }
    }
    for (t, ty) in [
        ("/softworm/state", "softworm_interfaces/msg/WormState"),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        ("/rosout", "rcl_interfaces/msg/Log"),
        ("/parameter_events", "rcl_interfaces/msg/ParameterEvent"),
        (
            "/softworm/wormd/transition_event",
            "lifecycle_msgs/msg/TransitionEvent",
        ),
    ] {
        assert!(has_type(topics, t, ty), "{t}: {topics}");
    }
    let services = &r["services"];
    for (s, ty) in [
        ("/softworm/vent", "std_srvs/srv/Trigger"),
        ("/softworm/stop", "std_srvs/srv/Trigger"),
        ("/softworm/clear_faults", "std_srvs/srv/Trigger"),
        (
            "/softworm/set_segment_pressure",
            "softworm_interfaces/srv/SetSegmentPressure",
        ),
        (
            "/softworm/wormd/change_state",
            "lifecycle_msgs/srv/ChangeState",
        ),
        ("/softworm/wormd/get_state", "lifecycle_msgs/srv/GetState"),
        (
            "/softworm/wormd/get_available_transitions",
            "lifecycle_msgs/srv/GetAvailableTransitions",
        ),
        (
            "/softworm/wormd/set_parameters",
            "rcl_interfaces/srv/SetParameters",
        ),
    ] {
        assert!(has_type(services, s, ty), "{s}: {services}");
    }
    assert!(has_type(
        &r["actions"],
        "/softworm/crawl",
        "softworm_interfaces/action/Crawl"
    ));
    assert!(has_type(
        &r["actions"],
        "/softworm/insert",
        "softworm_interfaces/action/Insert"
    ));

    // The lifecycle.
    assert_eq!(r["state_initial"], serde_json::json!([1, "unconfigured"]));
    assert_eq!(
        r["transitions_unconfigured"],
        serde_json::json!([[1, "configure", 2], [5, "shutdown", 4]])
    );
    assert!(
        r["available_states"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s[0] == 15 && s[1] == "errorprocessing")
    );
    assert_eq!(r["activate_while_unconfigured"], false);
    assert_eq!(r["unknown_transition"], false);
    assert_eq!(r["configure"], true);
    assert_eq!(r["state_configured"], serde_json::json!([2, "inactive"]));
    assert_eq!(r["activate_by_label"], true);
    assert_eq!(r["state_active"], serde_json::json!([3, "active"]));
    assert_eq!(
        r["transitions_active"],
        serde_json::json!([[4, "deactivate", 2], [7, "shutdown", 4]])
    );
    assert_eq!(r["deactivate"], true);
    assert_eq!(r["state_deactivated"], serde_json::json!([2, "inactive"]));
    let ev = r["transition_events"].as_array().unwrap();
    for want in [
        serde_json::json!([1, "configure", 1, 2]),
        serde_json::json!([3, "activate", 2, 3]),
        serde_json::json!([4, "deactivate", 3, 2]),
    ] {
        assert!(ev.contains(&want), "{want} not in {ev:?}");
    }

    // Rates: 100 Hz pressures and set-points, 1 Hz diagnostics (a 3 s window).
    let rates = &r["rates_hz"];
    println!("topic rates from rclpy (Hz): {rates}");
    for seg in ["rear_anchor", "twister"] {
        for what in ["pressure", "setpoint"] {
            let hz = rates[format!("{seg}/{what}")].as_f64().unwrap_or(0.0);
            assert!((80.0..=115.0).contains(&hz), "{seg}/{what} at {hz} Hz");
        }
    }
    let dhz = rates["diagnostics"].as_f64().unwrap_or(0.0);
    assert!((0.6..=1.4).contains(&dhz), "diagnostics at {dhz} Hz");
    assert_eq!(r["pressure_frame"], "rear_anchor");
    let diag = &r["diagnostics"];
    let lp = &diag["wormd: control loop"];
    assert!(lp["values"]["period_p99_us"].as_str().is_some(), "{diag}");
    assert!(lp["values"]["overruns"].as_str().is_some(), "{diag}");
    assert_eq!(lp["values"]["realtime"], "false", "{diag}");
    assert_eq!(lp["level"], 1, "not real-time is a warning: {diag}");
    assert!(
        diag["wormd: link"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty())
    );
    assert!(
        diag["wormd: recording"]["values"]["dropped_frames"]
            .as_str()
            .is_some()
    );
    // A status per segment, grouped as `wormd: <part>`, its hardware id the board and channel.
    for (seg, ch) in [
        ("rear_anchor", 0),
        ("extender", 1),
        ("front_anchor", 2),
        ("twister", 3),
    ] {
        let st = &diag[format!("wormd: segment {seg}")];
        assert_eq!(st["hardware_id"], format!("sim channel {ch}"), "{diag}");
        assert_eq!(st["level"], 0, "{diag}");
        assert!(st["values"]["limit_kpa"].as_str().is_some(), "{diag}");
    }
    assert_eq!(diag["wormd: link"]["hardware_id"], "sim", "{diag}");

    // Every Trigger service answers with the loop's words.
    let trig = &r["triggers"];
    for s in ["vent", "stop", "clear_faults"] {
        assert!(
            trig[s][1].as_str().is_some_and(|m| !m.is_empty()),
            "{s}: {trig}"
        );
    }
    assert_eq!(trig["vent"][0], true, "{trig}");

    // Parameters: listed, read, a good value set (and in force in the runtime), bad ones
    // refused with a reason.
    let names = strs(&r["param_names"]);
    for p in softworm_ros::translate::PARAMETERS {
        assert!(names.contains(&format!("\"{p}\"")), "{p} not in {names:?}");
    }
    assert_eq!(r["param_types"], serde_json::json!([3, 3, 3, 3, 3, 0]));
    let set = r["set_results"].as_array().unwrap();
    println!("set_parameters answers: {set:?}");
    assert_eq!(set[0][0], true, "{set:?}");
    for (i, word) in [
        (1, "stroke"),
        (2, "finite"),
        (3, "type"),
        (4, "undeclared"),
        (5, "cannot be undeclared"),
        (6, "the model cannot honour"),
    ] {
        assert_eq!(set[i][0], false, "{i}: {set:?}");
        assert!(set[i][1].as_str().unwrap().contains(word), "{i}: {set:?}");
    }
    let atomic = &r["set_atomic_bad"];
    assert_eq!(atomic[0], false);
    assert!(
        atomic[1]
            .as_str()
            .unwrap()
            .contains("friction safety factor"),
        "{atomic}"
    );
    let new_stroke = r["new_stroke"].as_f64().unwrap();
    assert_eq!(r["params_after"]["stroke_m"].as_f64(), Some(new_stroke));
    assert!(
        (h.tunables().stroke_m - new_stroke).abs() < 1e-12,
        "the runtime has it"
    );
    assert_eq!(
        r["params_after"]["friction_safety_factor"],
        r["params_before"]["friction_safety_factor"]
    );
    // gait_mode: a string (type 4), a bad name and a number refused, "timed" taken.
    assert_eq!(r["gait_mode_before"], serde_json::json!([4, "sequential"]));
    let mode = &r["gait_mode_results"];
    println!("gait_mode answers: {mode}");
    assert_eq!(mode[0][0], false, "{mode}");
    assert!(
        mode[0][1]
            .as_str()
            .unwrap()
            .contains("\"sequential\" or \"timed\""),
        "{mode}"
    );
    assert_eq!(mode[1][0], false, "{mode}");
    assert_eq!(mode[2][0], true, "{mode}");
    assert_eq!(r["gait_mode_after"], "timed");
    assert_eq!(r["gait_mode_back"][0][0], true, "{}", r["gait_mode_back"]);
    assert_eq!(
        h.tunables().gait_mode,
        softworm_runtime::GaitMode::Sequential
    );

    // Refusals reach /rosout with their reason.
    let rosout = strs(&r["rosout"]);
    assert!(
        rosout
            .iter()
            .any(|l| l.contains("unknown transition id 99")),
        "{rosout:?}"
    );
    assert!(
        rosout
            .iter()
            .any(|l| l.contains("lifecycle: unconfigured -> inactive"))
    );

    let rtt = &r["rtt_ms"];
    println!(
        "service round trip from rclpy (ms): get_state p50 {:.3} p99 {:.3} max {:.3}; vent (through the loop) p50 {:.3} p99 {:.3} max {:.3}; n = {}",
        rtt["get_state"]["p50"].as_f64().unwrap(),
        rtt["get_state"]["p99"].as_f64().unwrap(),
        rtt["get_state"]["max"].as_f64().unwrap(),
        rtt["vent"]["p50"].as_f64().unwrap(),
        rtt["vent"]["p99"].as_f64().unwrap(),
        rtt["vent"]["max"].as_f64().unwrap(),
        rtt["vent"]["n"]
    );
    assert_eq!(h.snapshot().lifecycle, Lifecycle::Inactive);
    n.stop();
    rt.shutdown();
}

#[test]
fn actions_state_and_set_segment_pressure_from_rclpy_down_the_tube() {
    let Some(py) = python::python_with(&format!(
        "{STANDARD}, action_msgs.msg, softworm_interfaces.action"
    )) else {
        println!("skipped: no rclpy with softworm_interfaces (tests/setup-python builds it)");
        return;
    };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let gait = Scenario::paper_worm().gait;
    let rt = runtime(8.0);
    let h = rt.handle();
    let d = domain(1);
    let n = node(h.clone(), d);
    let (angle, tol) = (
        gait.hole_offset_estimate_rad.to_string(),
        gait.hole_offset_tolerance_rad.to_string(),
    );
    let r = peer(
        &py,
        "actions.py",
        d,
        &[&angle, &tol],
        Duration::from_secs(300),
    );
    let rosout = strs(&r["rosout"]);
    let logged = |w: &str| rosout.iter().any(|l| l.contains(w));

    // Refusals: each with its reason, nothing actuated.
    assert_eq!(r["crawl_unconfigured_accepted"], false);
    assert!(
        logged("crawl goal rejected: the node is unconfigured"),
        "{rosout:?}"
    );
    assert_eq!(r["configure"], true);
    let inactive = &r["set_pressure_inactive"];
    assert_eq!(inactive[0], false);
    assert!(
        inactive[1].as_str().unwrap().contains("inactive"),
        "{inactive}"
    );
    assert_eq!(r["activate"], true);
    let bad = &r["set_pressure_bad"];
    for (k, word) in [
        ("unknown", "unknown segment"),
        ("nan", ""),
        ("over", "120.0 kPa"),
        ("negative", ""),
    ] {
        assert_eq!(bad[k][0], false, "{k}: {bad}");
        let m = bad[k][1].as_str().unwrap();
        assert!(!m.is_empty() && m.contains(word), "{k}: {bad}");
    }
    assert_eq!(r["set_pressure_ok"][0], true, "{}", r["set_pressure_ok"]);
    let held = r["rear_anchor_pa"].as_f64().unwrap();
    assert!((held - 30e3).abs() < 3e3, "rear anchor held at {held} Pa");
    assert_eq!(r["vent"][0], true);

    // State at 50 Hz with the lifecycle and the segments.
    let hz = r["state_hz"].as_f64().unwrap();
    println!("state from rclpy: {hz} Hz");
    assert!((40.0..=58.0).contains(&hz), "state at {hz} Hz");
    assert_eq!(r["state"]["lifecycle"], serde_json::json!([3, "active"]));
    assert_eq!(
        r["state"]["segments"],
        serde_json::json!(["rear_anchor", "extender", "front_anchor", "twister"])
    );
    assert_eq!(r["state"]["distance_source"], 1, "the sim's truth");
    assert_eq!(r["state"]["link_connected"], true);

    // A crawl of two cycles: feedback and a result; second goals refused meanwhile.
    let codes = &r["status_codes"];
    assert_eq!(r["crawl_nan_accepted"], false);
    assert!(
        logged("crawl distance must be a finite number"),
        "{rosout:?}"
    );
    assert_eq!(r["insert_nan_accepted"], false);
    assert_eq!(r["crawl_accepted"], true);
    assert_eq!(r["second_crawl_accepted"], false);
    assert_eq!(r["insert_during_crawl_accepted"], false);
    assert!(
        logged("goal rejected: a goal is already running"),
        "{rosout:?}"
    );
    assert_eq!(r["set_pressure_during_goal"][0], false);
    let cr = &r["crawl_result"];
    assert_eq!(cr["status"], codes["succeeded"], "{cr}");
    assert_eq!(cr["success"], true, "{cr}");
    assert_eq!(cr["cycles"], 2, "{cr}");
    assert!(cr["distance_m"].as_f64().unwrap() > 0.005, "{cr}");
    let fb = r["crawl_feedback"].as_array().unwrap();
    assert!(fb.len() >= 4, "feedback: {fb:?}");
    assert!(
        fb.iter().any(|f| f[0] == 1)
            && fb
                .iter()
                .any(|f| f[2].as_str().is_some_and(|s| !s.is_empty()))
    );

    // Cancel ends at a safe state and says so.
    let c = &r["cancel_response"];
    assert_eq!(c["return_code"], 0, "{c}");
    assert_eq!(c["canceling"], 1, "{c}");
    let cr = &r["cancel_result"];
    assert_eq!(cr["status"], codes["canceled"], "{cr}");
    assert!(
        cr["message"].as_str().unwrap().contains("safe state"),
        "{cr}"
    );
    let after = &r["after_cancel"];
    assert_eq!(after["mode"], "holding", "{after}");
    assert_eq!(after["goal_id"], 0, "{after}");
    let segs = &after["segments"];
    for anchor in ["rear_anchor", "front_anchor"] {
        assert!(
            segs[anchor][0].as_f64().unwrap() > 10e3,
            "{anchor} holds: {after}"
        );
    }
    assert_eq!(segs["extender"][2], true, "extender vented: {after}");

    // To the plate, then the prongs in.
    let tp = &r["to_plate"];
    assert_eq!(tp["status"], codes["succeeded"], "{tp}");
    assert_eq!(r["at_plate"], true, "{tp}");
    assert_eq!(r["insert_accepted"], true);
    let ir = &r["insert_result"];
    assert_eq!(ir["status"], codes["succeeded"], "{ir}");
    assert_eq!(ir["inserted"], true, "{ir}");
    assert!(ir["attempts"].as_u64().unwrap() >= 1, "{ir}");
    assert!(!r["insert_feedback"].as_array().unwrap().is_empty());
    assert_eq!(r["final_state"]["inserted"], true);
    let s = h.snapshot();
    assert!(s.inserted && s.at_plate, "the runtime agrees: {s:?}");

    println!(
        "action goal -> first feedback (ms): crawl {:.2}, crawl (cancelled one) {:.2}, insert {:.2}; crawl goal accepted in {:.2} ms; to the plate: {} cycles, {:.3} m in {:.1} s wall at speed 8",
        r["crawl_first_feedback_ms"].as_f64().unwrap_or(f64::NAN),
        r["first_feedback_ms"][0].as_f64().unwrap_or(f64::NAN),
        r["insert_first_feedback_ms"].as_f64().unwrap_or(f64::NAN),
        r["crawl_accept_ms"].as_f64().unwrap_or(f64::NAN),
        tp["cycles"],
        tp["distance_m"].as_f64().unwrap_or(f64::NAN),
        tp["wall_s"].as_f64().unwrap_or(f64::NAN),
    );
    n.stop();
    rt.shutdown();
}

#[test]
fn a_fault_shows_as_the_error_state_and_is_recovered_from_rclpy() {
    let Some(py) = python::python_with(&format!("{STANDARD}, softworm_interfaces.action")) else {
        println!("skipped: no rclpy with softworm_interfaces (tests/setup-python builds it)");
        return;
    };
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let mut sc = Scenario::paper_worm();
    // The rear anchor's sensor dies 4 s (simulated) after the link comes up, mid-crawl.
    sc.plant.faults.push(softworm_plant::FaultSpec {
        at_time_s: 4.0,
        channel: sc.segments[0].channel,
        kind: softworm_plant::FaultKind::SensorDropout,
    });
    let rt = runtime_of(sc, 8.0);
    let h = rt.handle();
    let d = domain(2);
    let n = node(h.clone(), d);
    let r = peer(&py, "fault.py", d, &[], Duration::from_secs(150));
    assert_eq!(r["configure"], true);
    assert_eq!(r["activate"], true);
    assert_eq!(r["crawl_accepted"], true);
    let cr = &r["crawl_result"];
    assert_eq!(cr["status"], 6, "aborted: {cr}");
    assert_eq!(cr["success"], false, "{cr}");
    let sf = &r["state_faulted"];
    assert!(!sf["faults"].as_array().unwrap().is_empty(), "{sf}");
    assert!(
        sf["vented"].as_array().unwrap().iter().all(|v| v == true),
        "vented: {sf}"
    );
    assert_eq!(r["diag_gait"]["level"], 2, "{}", r["diag_gait"]);
    // The faulted segment's own status is an error, by its board and channel; the others not.
    let segs = &r["diag_segments"];
    assert_eq!(segs["wormd: segment rear_anchor"]["level"], 2, "{segs}");
    assert_eq!(
        segs["wormd: segment rear_anchor"]["hardware_id"], "sim channel 0",
        "{segs}"
    );
    assert!(
        segs["wormd: segment rear_anchor"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("sensor dropout")),
        "{segs}"
    );
    assert_eq!(segs["wormd: segment extender"]["level"], 0, "{segs}");
    let ev = r["transition_events"].as_array().unwrap();
    assert!(
        ev.iter()
            .any(|e| e[1] == "error" && e[2] == 3 && e[3] == 15),
        "active -> errorprocessing: {ev:?}"
    );
    assert!(
        ev.iter().any(|e| e[0] == 60 && e[2] == 15 && e[3] == 1),
        "errorprocessing -> unconfigured: {ev:?}"
    );
    assert_eq!(r["state_after"], serde_json::json!([1, "unconfigured"]));
    assert_eq!(
        r["vent"][0], true,
        "vent works after a fault: {}",
        r["vent"]
    );
    assert_eq!(r["clear_faults"][0], true, "{}", r["clear_faults"]);
    assert_eq!(r["faults_after_clear"], serde_json::json!([]));
    assert_eq!(r["configure_again"], true);
    let errors = strs(&r["rosout_errors"]);
    assert!(errors.iter().any(|m| m.contains("fault")), "{errors:?}");
    n.stop();
    rt.shutdown();
}
