//! The daemon's interface types against the package ROS 2 itself builds from the same files:
//! `tests/setup-python` generates `softworm_interfaces` for rclpy with the rosidl generators,
//! and `tests/py/interfaces_cdr.py`
//! - reads the CDR this crate writes with rclpy (and, for the recorded messages, with the
//!   `mcap_ros2` and `rosbags` decoders built from the embedded `ros2msg` schema text);
//! - builds each type from this crate's field values in rclpy and serialises it, and this
//!   crate decodes those bytes back.
//!
//! rclpy pads with uninitialised bytes, so bytes are compared through decoding, never raw.
//! Floats travel as their IEEE bits (`f64:` + 16 hex digits), so the comparisons are exact.

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;
use softworm_record::interfaces::{
    CrawlFeedback, CrawlGoal, CrawlResult, InsertFeedback, InsertGoal, InsertResult, SegmentState,
    SetSegmentPressureRequest, SetSegmentPressureResponse, WormState,
};
use softworm_record::{Header, RosMessage, Time, decode, encode};
use std::fmt::Debug;
use std::io::Write;
use std::process::{Command, Stdio};

#[path = "../../../tests/support/python.rs"]
mod python;

/// The interpreter with rclpy, the generated interface package and both MCAP decoders.
fn python_with_interfaces() -> Option<String> {
    python::python_with(
        "rclpy.serialization, softworm_interfaces.msg, softworm_interfaces.srv, \
         softworm_interfaces.action, mcap_ros2._dynamic, rosbags.typesys",
    )
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// `v` as the script writes its readings: every float as `f64:` + its bits; NaN stays null
/// (serde_json writes non-finite floats as null, and so does the script).
fn floats_as_bits(v: Value) -> Value {
    match v {
        Value::Number(n) if n.is_f64() => {
            Value::String(format!("f64:{:016x}", n.as_f64().unwrap().to_bits()))
        }
        Value::Array(a) => Value::Array(a.into_iter().map(floats_as_bits).collect()),
        Value::Object(o) => {
            Value::Object(o.into_iter().map(|(k, v)| (k, floats_as_bits(v))).collect())
        }
        other => other,
    }
}

/// One value to send both ways, with how to decode rclpy's bytes back into its Rust type.
struct Case {
    /// rclpy's name for the type (`pkg/kind/Name[.Part]`).
    ros_type: &'static str,
    request: Value,
    /// This crate's fields, as the script writes its readings.
    expected: Value,
    /// `Debug` of the value (exact for floats, and NaN equals NaN here).
    expected_debug: String,
    /// Decodes rclpy's bytes as this case's Rust type and gives its `Debug`.
    back: fn(&[u8]) -> Result<String, softworm_record::RecordError>,
}

fn decode_debug<M: DeserializeOwned + Debug>(
    bytes: &[u8],
) -> Result<String, softworm_record::RecordError> {
    decode::<M>(bytes).map(|m| format!("{m:?}"))
}

fn case<M: Serialize + DeserializeOwned + Debug>(ros_type: &'static str, m: &M) -> Case {
    let fields = serde_json::to_value(m).unwrap();
    Case {
        ros_type,
        request: serde_json::json!({
            "type": ros_type,
            "cdr": hex(&encode(m).unwrap()),
            "fields": fields,
        }),
        expected: floats_as_bits(fields),
        expected_debug: format!("{m:?}"),
        back: decode_debug::<M>,
    }
}

/// A recorded message: also decoded from its embedded schema by mcap_ros2 and rosbags.
fn recorded<M: RosMessage + DeserializeOwned + Debug>(m: &M, constants: &[&str]) -> Case {
    let mut c = case(M::TYPE_NAME, m);
    c.request["definition"] = M::DEFINITION.into();
    c.request["constants"] = constants.into();
    c
}

fn segment(name: &str, pressure_pa: f64, contact: bool) -> SegmentState {
    SegmentState {
        name: name.into(),
        pressure_pa,
        setpoint_pa: 60e3,
        commanded_pa: 61e3,
        vented: false,
        predicted_stretch: 1.0293,
        predicted_diameter_m: 0.012_998_4,
        predicted_twist_rad: -0.351,
        contact,
    }
}

/// A running crawl on the simulated worm: every field set, odd-length strings (padding
/// before the next aligned field), a NaN reading, a non-ASCII fault, a goal id above 2^53.
fn busy_state() -> WormState {
    WormState {
        header: Header {
            stamp: Time {
                sec: 1_765_000_000,
                nanosec: 987_654_321,
            },
            frame_id: "wormd".into(),
        },
        lifecycle_id: 3,
        lifecycle_label: "active".into(),
        mode: "running".into(),
        stage: "extend".into(),
        segments: vec![
            segment("rear_anchor", 81_234.5, true),
            segment("extender", f64::NAN, false),
            segment("front_anchor", -0.0, true),
            segment("twister", 1e-300, false),
        ],
        cycles: 17,
        distance_m: 0.1234,
        distance_source: WormState::DISTANCE_SIM_TRUTH,
        at_plate: false,
        inserted: false,
        tip_contact: true,
        link_connected: true,
        link_status: "sim (real time)".into(),
        faults: vec!["leak:extender".into(), "über-pressure 110 kPa".into()],
        goal_id: u64::MAX - 1,
        goal_kind: "crawl".into(),
        recording_state: "disk full".into(),
        recording_detail: "No space left on device (os error 28)".into(),
        loop_stalls: 3,
        loop_longest_period_s: 2.004,
        loop_overruns: 1 << 40,
        surface_names: vec!["ros".into(), "ipc".into()],
        surface_states: vec!["up".into(), "restarting".into()],
        surface_restarts: vec![1, u32::MAX],
        fatal: String::new(),
    }
}

#[test]
fn rclpy_reads_the_interface_types_this_crate_writes_and_back() {
    let Some(py) = python_with_interfaces() else {
        println!("skipped: no softworm_interfaces for rclpy (tests/setup-python builds it)");
        return;
    };
    let cases = [
        recorded(&busy_state(), &["DISTANCE_MODEL", "DISTANCE_SIM_TRUTH"]),
        // Empty arrays and strings, the freshly configured node.
        recorded(&WormState::default(), &[]),
        recorded(&segment("twister", 95e3, false), &[]),
        case(
            "softworm_interfaces/srv/SetSegmentPressure.Request",
            &SetSegmentPressureRequest {
                segment: "extender".into(),
                pressure_pa: 55_000.25,
            },
        ),
        case(
            "softworm_interfaces/srv/SetSegmentPressure.Response",
            &SetSegmentPressureResponse {
                success: false,
                message: "120000 Pa is above the extender's limit of 100000 Pa".into(),
            },
        ),
        case(
            "softworm_interfaces/action/Crawl.Goal",
            &CrawlGoal {
                distance_m: 0.05,
                cycles: 4,
            },
        ),
        case(
            "softworm_interfaces/action/Crawl.Result",
            &CrawlResult {
                success: true,
                distance_m: 0.0512,
                cycles: 4,
                message: "distance reached".into(),
            },
        ),
        case(
            "softworm_interfaces/action/Crawl.Feedback",
            &CrawlFeedback {
                distance_m: 0.031,
                cycles: 2,
                stage: "anchor front".into(),
            },
        ),
        case(
            "softworm_interfaces/action/Insert.Goal",
            &InsertGoal {
                hole_angle_rad: -0.8727,
                tolerance_rad: 0.4363,
            },
        ),
        case(
            "softworm_interfaces/action/Insert.Result",
            &InsertResult {
                inserted: true,
                angle_rad: -0.91,
                attempts: 3,
                message: "prongs in".into(),
            },
        ),
        case(
            "softworm_interfaces/action/Insert.Feedback",
            &InsertFeedback {
                attempt: 2,
                twist_angle_rad: 1.5e-3,
            },
        ),
    ];

    let request: Vec<&Value> = cases.iter().map(|c| &c.request).collect();
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/py/interfaces_cdr.py"
    );
    let mut child = Command::new(&py)
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(serde_json::to_string(&request).unwrap().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replies: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(replies.len(), cases.len());

    for (c, r) in cases.iter().zip(&replies) {
        let t = c.ros_type;
        assert_eq!(r["type"], t);
        // rclpy's reading of our bytes, field for field.
        assert_eq!(
            r["rclpy_read"], c.expected,
            "{t}: rclpy read our CDR differently"
        );
        // Our reading of the bytes rclpy built from the same field values.
        let theirs = unhex(r["rclpy_cdr"].as_str().unwrap());
        let back = (c.back)(&theirs).unwrap_or_else(|e| panic!("{t}: {e}"));
        assert_eq!(
            back, c.expected_debug,
            "{t}: we read rclpy's CDR differently"
        );
        // The recorded types: the schema text parses, and both decoders built from it agree.
        if c.request.get("definition").is_some() {
            assert_eq!(r["mcap_read"], c.expected, "{t}: mcap_ros2 from the schema");
            assert_eq!(
                r["rosbags_read"], c.expected,
                "{t}: rosbags from the schema"
            );
        }
    }

    // The .msg constants as rclpy generated them and as rosbags parsed them from the schema.
    let want = serde_json::json!({
        "DISTANCE_MODEL": WormState::DISTANCE_MODEL,
        "DISTANCE_SIM_TRUTH": WormState::DISTANCE_SIM_TRUTH,
    });
    assert_eq!(replies[0]["constants"], want);
    assert_eq!(replies[0]["rosbags_constants"], want);
}

/// rclpy loads the package's type support for entities too (not the one serialisation
/// uses): action clients for Crawl and Insert, a SetSegmentPressure client and a WormState
/// publisher, whose topics carry the type names this crate records under.
#[test]
fn rclpy_makes_clients_and_publishers_of_the_interface_types() {
    let Some(py) = python_with_interfaces() else {
        println!("skipped: no softworm_interfaces for rclpy (tests/setup-python builds it)");
        return;
    };
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/py/interfaces_cdr.py"
    );
    // Loopback only, and a domain of its own (the other peer tests use theirs).
    let out = Command::new(&py)
        .args([script, "clients"])
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("ROS_DOMAIN_ID", "213")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["created"],
        serde_json::json!(["ActionClient", "ActionClient", "Client", "Publisher"])
    );
    let topics = &v["topics"];
    assert_eq!(topics["/state"], serde_json::json!([WormState::TYPE_NAME]));
    assert_eq!(
        topics["/crawl/_action/feedback"],
        serde_json::json!(["softworm_interfaces/action/Crawl_FeedbackMessage"])
    );
    assert_eq!(
        topics["/insert/_action/feedback"],
        serde_json::json!(["softworm_interfaces/action/Insert_FeedbackMessage"])
    );
    assert_eq!(
        topics["/crawl/_action/status"],
        serde_json::json!(["action_msgs/msg/GoalStatusArray"])
    );
}
