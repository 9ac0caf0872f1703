//! Rotating recordings: every file is a complete MCAP with all declarations, metadata and
//! attachments; the messages of all files together are the stream written, none lost or
//! doubled at a seam; both Python readers open every file.

use softworm_record::events::{self, Event};
use softworm_record::{
    Attachment, FileSummary, FluidPressure, Header, RecordError, RosString, RotatingRecorder,
    RotationPolicy, Time, decode,
};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "../../../tests/support/python.rs"]
mod python;

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;
const PRESSURE: &str = "/softworm/rear_anchor/pressure";
const SETPOINT: &str = "/softworm/rear_anchor/setpoint";

fn pressure(t_ns: u64, pa: f64) -> FluidPressure {
    FluidPressure {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: "rear anchor".into(),
        },
        fluid_pressure: pa,
        variance: 0.0,
    }
}

fn file_name(dir: &Path, i: u32) -> PathBuf {
    dir.join(format!("run_{i:04}.mcap"))
}

/// Records `seconds` of a 1 kHz stream on two topics (value = message number), an event
/// every 100 ms, a fault at 2.5 s, a channel first used at 3 s, with metadata and a config
/// attachment, flushing every second; returns the files' summaries.
fn record(dir: &Path, policy: RotationPolicy, seconds: u64) -> Vec<FileSummary> {
    let d = dir.to_path_buf();
    let factory = move |i: u32| File::create(file_name(&d, i)).map(BufWriter::new);
    let mut rec = RotatingRecorder::new(factory, policy, Some(S)).unwrap();
    rec.metadata(
        "softworm.run",
        BTreeMap::from([("seed".to_string(), "7".to_string())]),
    )
    .unwrap();
    rec.attach(Attachment::toml("worm.toml", "[tube]\nbore_mm = 13.0\n", 0))
        .unwrap();
    let p = rec.channel::<FluidPressure>(PRESSURE).unwrap();
    let s = rec.channel::<FluidPressure>(SETPOINT).unwrap();
    let mut n = 0.0;
    for i in 0..seconds * 1000 {
        let t = i * MS;
        rec.write(p, t, &pressure(t, n)).unwrap();
        rec.write(s, t, &pressure(t, n + 0.5)).unwrap();
        n += 1.0;
        if i % 100 == 0 {
            let ev = Event::Lifecycle {
                transition: "tick".into(),
                from: "active".into(),
                to: "active".into(),
            };
            rec.write_on(ev.topic(), t, &ev.message()).unwrap();
        }
        if i == 2500 {
            let ev = Event::Fault {
                source: "controller".into(),
                message: "leak on rear anchor".into(),
            };
            rec.write_on(ev.topic(), t, &ev.message()).unwrap();
        }
        if i >= 3000 && i % 500 == 0 {
            rec.write_on("/softworm/late", t, &RosString { data: "x".into() })
                .unwrap();
        }
        rec.flush_if_due(t).unwrap();
    }
    rec.finish().unwrap()
}

/// Per file: (topic, sequence, log time) of every message, plus metadata names and
/// attachment names, read with the mcap crate.
struct Read {
    messages: Vec<(String, u32, u64)>,
    topics: Vec<String>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    attachments: Vec<String>,
}

fn read(path: &Path) -> Read {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("every file has its summary");
    let mut topics: Vec<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    topics.sort();
    let metadata = summary
        .metadata_indexes
        .iter()
        .map(|i| {
            let m = mcap::read::metadata(&bytes, i).unwrap();
            (m.name, m.metadata)
        })
        .collect();
    let attachments = summary
        .attachment_indexes
        .iter()
        .map(|i| mcap::read::attachment(&bytes, i).unwrap().name)
        .collect();
    let messages = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            if m.channel.schema.as_ref().unwrap().name == "sensor_msgs/msg/FluidPressure" {
                let msg: FluidPressure = decode(&m.data).unwrap();
                assert_eq!(msg.header.stamp.as_nanos(), m.log_time);
            }
            (m.channel.topic.clone(), m.sequence, m.log_time)
        })
        .collect();
    Read {
        messages,
        topics,
        metadata,
        attachments,
    }
}

/// Checks the files against each other and returns all their messages in order.
fn check_files(dir: &Path, files: &[FileSummary]) -> Vec<(String, u32, u64)> {
    let mut all = Vec::new();
    for (k, f) in files.iter().enumerate() {
        assert_eq!(f.index, k as u32);
        let r = read(&file_name(dir, f.index));
        assert_eq!(r.messages.len() as u64, f.messages, "file {k}");
        assert_eq!(
            std::fs::metadata(file_name(dir, f.index)).unwrap().len(),
            f.bytes
        );
        // Declarations, metadata and attachments are in every file.
        for t in [PRESSURE, SETPOINT, events::LIFECYCLE] {
            assert!(r.topics.iter().any(|x| x == t), "file {k} lacks {t}");
        }
        assert!(
            r.metadata
                .iter()
                .any(|(n, m)| n == "softworm.run" && m["seed"] == "7")
        );
        assert!(r.metadata.iter().any(|(n, m)| {
            n == softworm_record::ROTATION_METADATA && m["file_index"] == k.to_string()
        }));
        assert_eq!(r.attachments, ["worm.toml"], "file {k}");
        all.extend(r.messages);
    }
    // Sequence numbers run on across the files: none missing, none twice.
    let mut per_topic: BTreeMap<&str, Vec<u32>> = BTreeMap::new();
    for (t, seq, _) in &all {
        per_topic.entry(t).or_default().push(*seq);
    }
    for (t, seqs) in &per_topic {
        let want: Vec<u32> = (0..seqs.len() as u32).collect();
        assert_eq!(seqs, &want, "{t}");
    }
    all
}

#[test]
fn size_rotation_splits_without_losing_or_doubling_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let policy = RotationPolicy {
        max_bytes: Some(60_000),
        max_duration_ns: None,
    };
    let files = record(dir.path(), policy, 6);
    assert!(files.len() >= 3, "{files:?}");
    let all = check_files(dir.path(), &files);
    assert_eq!(all.iter().filter(|m| m.0 == PRESSURE).count(), 6000);
    // Each file but the last reached the limit, and overshot by less than one flush
    // interval's data (a second of this stream is about 50 kB with its index): the open
    // chunk reaches the sink only when it ends.
    for f in &files[..files.len() - 1] {
        assert!(f.bytes >= 60_000 && f.bytes < 60_000 + 80_000, "{f:?}");
    }
    // The channel first used at 3 s is declared from its file on.
    let late_from = files
        .iter()
        .position(|f| f.time_range_ns.unwrap().1 >= 3 * S)
        .unwrap();
    for f in &files[late_from..] {
        assert!(
            read(&file_name(dir.path(), f.index))
                .topics
                .contains(&"/softworm/late".into())
        );
    }
}

#[test]
fn time_rotation_cuts_at_the_interval() {
    let dir = tempfile::tempdir().unwrap();
    let policy = RotationPolicy {
        max_bytes: None,
        max_duration_ns: Some(2 * S),
    };
    let files = record(dir.path(), policy, 7);
    assert_eq!(files.len(), 4, "{files:?}");
    let all = check_files(dir.path(), &files);
    assert_eq!(
        all.len() as u64,
        files.iter().map(|f| f.messages).sum::<u64>()
    );
    for (k, f) in files.iter().enumerate() {
        let (a, b) = f.time_range_ns.unwrap();
        assert_eq!(a, k as u64 * 2 * S, "{f:?}");
        assert!(b < a + 2 * S, "{f:?}");
    }
}

#[test]
fn a_factory_that_fails_is_reported_with_the_file_and_a_clash_is_refused() {
    let factory = |i: u32| -> io::Result<io::Cursor<Vec<u8>>> {
        if i == 0 {
            Ok(io::Cursor::new(Vec::new()))
        } else {
            Err(io::Error::new(io::ErrorKind::StorageFull, "disk full"))
        }
    };
    let mut rec = RotatingRecorder::new(factory, RotationPolicy::default(), None).unwrap();
    let p = rec.channel::<FluidPressure>(PRESSURE).unwrap();
    let e = rec.channel::<RosString>(PRESSURE).unwrap_err();
    assert!(matches!(e, RecordError::TypeClash { .. }), "{e}");
    rec.write(p, 0, &pressure(0, 1.0)).unwrap();
    let e = rec.rotate().unwrap_err();
    assert!(
        e.to_string().contains("file 1") && e.to_string().contains("disk full"),
        "{e}"
    );
    // File 0 was completed; with no open file further writes say so.
    assert_eq!(rec.closed_files().len(), 1);
    assert_eq!(rec.closed_files()[0].messages, 1);
    let e = rec.write(p, 1, &pressure(1, 1.0)).unwrap_err();
    assert!(matches!(e, RecordError::Closed), "{e}");
}

#[test]
fn every_rotated_file_opens_in_both_python_readers_and_the_counts_add_up() {
    let Some(py) = python::python_with("mcap, mcap_ros2, rosbags") else {
        println!(
            "skipped: no Python MCAP readers (tests/setup-python installs them; run-all does)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let policy = RotationPolicy {
        max_bytes: Some(60_000),
        max_duration_ns: Some(2 * S),
    };
    let files = record(dir.path(), policy, 5);
    assert!(files.len() >= 3);
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/py/mcap_messages.py"
    );
    let paths: Vec<PathBuf> = files
        .iter()
        .map(|f| file_name(dir.path(), f.index))
        .collect();
    let out = Command::new(&py).arg(script).args(&paths).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut values = Vec::new();
    let mut faults = Vec::new();
    for (f, path) in files.iter().zip(&paths) {
        let r = &v[path.to_str().unwrap()];
        let (m, b) = (&r["mcap"], &r["rosbags"]);
        assert_eq!(m["profile"], "ros2");
        assert_eq!(m["schema_encodings"], serde_json::json!(["ros2msg"]));
        let mm = m["messages"].as_array().unwrap();
        let bm = b["messages"].as_array().unwrap();
        assert_eq!(mm.len() as u64, f.messages, "{path:?}");
        assert_eq!(bm.len() as u64, f.messages, "rosbags, {path:?}");
        assert_eq!(m["indexed_messages"], f.messages);
        // The two readers see the same messages (rosbags in time order, mcap in file
        // order: the same here, stamps only grow).
        assert_eq!(mm, bm, "{path:?}");
        assert_eq!(m["attachments"][0][0], "worm.toml");
        for x in mm {
            if x[0] == PRESSURE {
                values.push(x[2].as_f64().unwrap());
            }
            if x[0] == events::FAULTS {
                faults.push(x[2].as_str().unwrap().to_string());
            }
        }
    }
    let want: Vec<f64> = (0..5000).map(f64::from).collect();
    assert_eq!(
        values, want,
        "every message once, in order, across the files"
    );
    assert_eq!(faults.len(), 1);
    let fault: serde_json::Value = serde_json::from_str(&faults[0]).unwrap();
    assert_eq!(fault["event"], "fault");
    assert_eq!(fault["message"], "leak on rear anchor");
}

#[test]
fn the_worm_frames_go_into_rotating_files_with_their_topics_in_each() {
    use softworm_record::{WormFrame, WormRecorder};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_path_buf();
    let factory = move |i: u32| File::create(file_name(&d, i)).map(BufWriter::new);
    let policy = RotationPolicy {
        max_bytes: Some(50_000),
        max_duration_ns: None,
    };
    let rotating = RotatingRecorder::new(factory, policy, Some(S)).unwrap();
    let names = ["rear anchor", "extender", "front anchor", "twister"];
    let mut rec = WormRecorder::over(rotating, &names, BTreeMap::new()).unwrap();
    let stages = ["rear anchor on", "extend", "front anchor on"];
    for i in 0..3000u64 {
        let p = i as f64;
        rec.write(&WormFrame {
            geometry: None,
            time_ns: i * MS,
            measured_pa: &[Some(p), Some(p), None, Some(p)],
            commanded_pa: &[p, p, p, p],
            cavity_pa: None,
            positions_m: None,
            stage: stages[(i / 700) as usize % 3],
            tip_contact: None,
        })
        .unwrap();
        rec.flush_if_due(i * MS).unwrap();
    }
    let files = rec.finish("{\"ok\":true}").unwrap();
    assert!(files.len() >= 2, "{files:?}");
    let mut measured = 0;
    let mut stage_changes = 0;
    let mut reports = 0;
    for f in &files {
        let r = read(&file_name(dir.path(), f.index));
        for n in names {
            let t = softworm_record::topics::segment(n, softworm_record::topics::PRESSURE);
            assert!(r.topics.contains(&t), "file {} lacks {t}", f.index);
        }
        measured += r
            .messages
            .iter()
            .filter(|m| m.0.ends_with("/pressure"))
            .count();
        stage_changes += r
            .messages
            .iter()
            .filter(|m| m.0 == "/softworm/gait/stage")
            .count();
        reports += r
            .messages
            .iter()
            .filter(|m| m.0 == "/softworm/run_report")
            .count();
    }
    assert_eq!(
        measured,
        3 * 3000,
        "three segments measured (one gives no reading)"
    );
    assert_eq!(stage_changes, 5, "0, 0.7, 1.4, 2.1, 2.8 s");
    assert_eq!(reports, 1);
}
