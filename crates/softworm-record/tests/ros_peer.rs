//! The message layouts against a real ROS 2 peer: rclpy (the `ros-rclpy` wheels) reads the
//! CDR this crate writes into its own message classes, and this crate reads rclpy's bytes
//! back (rclpy pads with uninitialised bytes, so the bytes are compared through decoding).

use serde::de::DeserializeOwned;
use softworm_record::{
    Bool, Float64, FluidPressure, Header, RosMessage, RosString, Time, decode, encode,
};
use std::io::Write;
use std::process::{Command, Stdio};

#[path = "../../../tests/support/python.rs"]
mod python;

/// The interpreter with rclpy and the message packages.
fn python_with_rclpy() -> Option<String> {
    python::python_with("rclpy.serialization, sensor_msgs.msg, std_msgs.msg")
}

fn item<M: RosMessage>(m: &M) -> serde_json::Value {
    let hex: String = encode(m)
        .unwrap()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    serde_json::json!({ "type": M::TYPE_NAME, "cdr": hex })
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// Has `tests/py/ros_cdr.py` read each payload of `request` with rclpy and write it again;
/// per payload, the fields as rclpy read them and rclpy's bytes.
fn rclpy_round_trip(py: &str, request: &serde_json::Value) -> serde_json::Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/py/ros_cdr.py");
    let mut child = Command::new(py)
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
        .write_all(request.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn back<M: DeserializeOwned>(v: &serde_json::Value) -> M {
    decode(&unhex(v["cdr"].as_str().unwrap())).unwrap()
}

#[test]
fn rclpy_reads_what_this_crate_writes_and_back() {
    let Some(py) = python_with_rclpy() else {
        println!("skipped: no rclpy (tests/setup-python installs it; run-all does)");
        return;
    };
    let pressure = FluidPressure {
        header: Header {
            stamp: Time {
                sec: 1_765_000_000,
                nanosec: 123_456_789,
            },
            frame_id: "rear anchor".into(),
        },
        fluid_pressure: 97_493.178,
        variance: 0.09,
    };
    // An odd-length string puts padding before the float64s; an empty one is the edge case.
    let unframed = FluidPressure {
        header: Header::default(),
        fluid_pressure: -200.0,
        variance: 0.0,
    };
    let f = Float64 { data: 0.2408 };
    let b = Bool { data: true };
    let s = RosString {
        data: "front anchor on".into(),
    };
    let request = serde_json::json!([
        item(&pressure),
        item(&unframed),
        item(&f),
        item(&b),
        item(&s)
    ]);
    let v = rclpy_round_trip(&py, &request);

    // rclpy's reading of our bytes.
    let fp = &v[0]["fields"];
    assert_eq!(fp["header"]["stamp"]["sec"], 1_765_000_000);
    assert_eq!(fp["header"]["stamp"]["nanosec"], 123_456_789);
    assert_eq!(fp["header"]["frame_id"], "rear anchor");
    assert_eq!(fp["fluid_pressure"], 97_493.178);
    assert_eq!(fp["variance"], 0.09);
    assert_eq!(v[1]["fields"]["header"]["frame_id"], "");
    assert_eq!(v[1]["fields"]["fluid_pressure"], -200.0);
    assert_eq!(v[2]["fields"]["data"], 0.2408);
    assert_eq!(v[3]["fields"]["data"], true);
    assert_eq!(v[4]["fields"]["data"], "front anchor on");

    // Our reading of rclpy's bytes.
    assert_eq!(back::<FluidPressure>(&v[0]), pressure);
    assert_eq!(back::<FluidPressure>(&v[1]), unframed);
    assert_eq!(back::<Float64>(&v[2]), f);
    assert_eq!(back::<Bool>(&v[3]), b);
    assert_eq!(back::<RosString>(&v[4]), s);
}

#[test]
fn rclpy_reads_the_scene_markers_and_writes_them_back_alike() {
    use softworm_record::scene::{BodyShape, MarkerArray, SegmentNow, TubeShape, WormShape, scene};
    let Some(py) = python::python_with("rclpy.serialization, visualization_msgs.msg") else {
        println!("skipped: no rclpy with visualization_msgs (tests/setup-python installs it)");
        return;
    };
    let body = |name: &str, anchor: bool, twister: bool| BodyShape {
        name: name.into(),
        length_m: 0.03,
        diameter_m: 8e-3,
        connector_m: 4e-3,
        max_pressure_pa: 150e3,
        anchor,
        twister,
    };
    let shape = WormShape {
        tube: TubeShape {
            inner_radius_m: 6.5e-3,
            straight_in_m: 0.22,
            bend_radius_m: 0.04,
            bend_angle_rad: std::f64::consts::FRAC_PI_2,
            straight_out_m: 0.1,
            hole_offset_rad: -0.5,
        },
        bodies: vec![
            body("rear_anchor", true, false),
            body("twister", false, true),
        ],
        prong_length_m: 5e-3,
        start_tip_m: 0.08,
    };
    let now = [
        SegmentNow {
            pressure_pa: 120e3,
            stretch: 1.0,
            diameter_m: 13e-3,
            twist_rad: 0.0,
            contact: true,
        },
        SegmentNow {
            pressure_pa: 40e3,
            stretch: 1.1,
            diameter_m: 8.5e-3,
            twist_rad: -0.7,
            contact: false,
        },
    ];
    let (_, markers) = scene(
        &shape,
        &now,
        0.2,
        Time {
            sec: 12,
            nanosec: 5,
        },
    );
    let request = serde_json::json!([item(&markers)]);
    let v = rclpy_round_trip(&py, &request);
    // rclpy's bytes for what it read are as long as ours and decode to the same markers (its
    // padding bytes are not initialised, so they are compared through decoding): the layout
    // is the ROS one, field for field.
    assert_eq!(
        v[0]["cdr"].as_str().unwrap().len(),
        item(&markers)["cdr"].as_str().unwrap().len()
    );
    let m = &v[0]["fields"]["markers"];
    assert_eq!(m.as_array().unwrap().len(), markers.markers.len());
    let body = m
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["ns"] == "segments" && x["id"] == 1)
        .unwrap();
    assert_eq!(body["type"], 3);
    assert_eq!(body["header"]["frame_id"], "tube");
    assert_eq!(body["header"]["stamp"]["sec"], 12);
    assert!(
        (body["scale"]["z"].as_f64().unwrap() - 0.033).abs() < 1e-12,
        "{body}"
    );
    assert_eq!(back::<MarkerArray>(&v[0]), markers);
}
