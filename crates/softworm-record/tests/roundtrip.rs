//! A recording read back with the mcap crate's own reader: profile, schemas, channels,
//! sequences, times and payloads as written.

use softworm_record::{
    Bool, FluidPressure, Header, RecordError, Recorder, RosMessage, RosString, Time, decode,
};
use std::io::Cursor;

fn pressure(t_ns: u64, pa: f64) -> FluidPressure {
    FluidPressure {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "rear-anchor".into(),
        },
        fluid_pressure: pa,
        variance: 0.0,
    }
}

#[test]
fn what_is_written_reads_back() {
    let mut rec = Recorder::new(Cursor::new(Vec::new())).unwrap();
    let p = rec
        .channel::<FluidPressure>("/softworm/rear_anchor/pressure")
        .unwrap();
    // Registering again gives the same channel; another topic of the same type shares the
    // schema.
    let p2 = rec
        .channel::<FluidPressure>("/softworm/rear_anchor/pressure")
        .unwrap();
    let s = rec
        .channel::<FluidPressure>("/softworm/rear_anchor/setpoint")
        .unwrap();
    for i in 0..1000u64 {
        let ch = if i % 2 == 0 { p } else { p2 };
        rec.write(ch, i * 1_000_000, &pressure(i * 1_000_000, i as f64 * 10.0))
            .unwrap();
        rec.write(s, i * 1_000_000, &pressure(i * 1_000_000, 5e4))
            .unwrap();
    }
    rec.write_on("/softworm/tip_contact", 5, &Bool { data: true })
        .unwrap();
    rec.write_on(
        "/softworm/run_report",
        999_000_000,
        &RosString {
            data: "{\"ok\":true}".into(),
        },
    )
    .unwrap();
    let bytes = rec.finish().unwrap().into_inner();

    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.channels.len(), 4);
    assert_eq!(summary.schemas.len(), 3, "one schema per type");
    let stats = summary.stats.unwrap();
    assert_eq!(stats.message_count, 2002);
    for schema in summary.schemas.values() {
        assert_eq!(schema.encoding, "ros2msg");
    }
    let fp = summary
        .schemas
        .values()
        .find(|s| s.name == "sensor_msgs/msg/FluidPressure")
        .unwrap();
    assert_eq!(&fp.data[..], FluidPressure::DEFINITION.as_bytes());

    let mut seen_pressure = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "cdr");
        if m.channel.topic == "/softworm/rear_anchor/pressure" {
            let msg: FluidPressure = decode(&m.data).unwrap();
            assert_eq!(msg.header.stamp.as_nanos(), m.log_time);
            seen_pressure.push((m.sequence, msg.fluid_pressure));
        }
    }
    assert_eq!(seen_pressure.len(), 1000);
    for (i, (seq, pa)) in seen_pressure.iter().enumerate() {
        assert_eq!(*seq, i as u32, "per-channel sequence numbers");
        assert_eq!(*pa, i as f64 * 10.0);
    }
}

#[test]
fn a_topic_keeps_its_type_and_names_are_checked() {
    let mut rec = Recorder::new(Cursor::new(Vec::new())).unwrap();
    rec.channel::<Bool>("/softworm/x").unwrap();
    let e = rec.channel::<RosString>("/softworm/x").unwrap_err();
    assert!(matches!(e, RecordError::TypeClash { .. }), "{e}");
    assert!(e.to_string().contains("std_msgs/msg/Bool"), "{e}");
    let e = rec.channel::<Bool>("softworm/rear-anchor").unwrap_err();
    assert!(matches!(e, RecordError::BadTopic { .. }), "{e}");
}
