//! End-to-end tests of `wormctl calibrate` on recordings: a stepped session recorded by
//! `wormctl drive --transport sim` on a plant whose rear-anchor gauge reads 8 kPa high
//! (`config/worm-hidden-anchor.toml`), calibrated from the MCAP, exported to a rig-data
//! folder and calibrated again from that; a daemon's rotated, killed recording; and bad
//! sources refused with what is missing named and nothing written.

#[path = "support/operator.rs"]
mod daemon;
#[path = "support/python.rs"]
mod python;

#[path = "support/cli.rs"]
mod cli;

use cli::{repo, s, text, wormctl};
use softworm_formats::{CalibrationReport, Effect};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn report(p: &Path) -> CalibrationReport {
    CalibrationReport::parse(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The report's parameter `k`.
fn param(r: &CalibrationReport, k: &str) -> f64 {
    *r.parameters
        .get(k)
        .unwrap_or_else(|| panic!("no {k} in {:?}", r.parameters))
}

/// Records the stepped protocol on the rear anchor of the plant with the hidden gauge
/// offset: 5 steps to 80 % of its limit and back, 2 cycles, 1.5 s holds (32 s, real time).
fn record_stepped(out: &Path) {
    let o = wormctl(&[
        "drive",
        "--transport",
        "sim",
        "--config",
        s(&repo("config/worm-hidden-anchor.toml")),
        "--protocol",
        "stepped",
        "--segment",
        "rear anchor",
        "--cycles",
        "2",
        "--hold-s",
        "1.5",
        "--no-realtime",
        "--mcap",
        s(out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn a_drive_recording_finds_the_hidden_gauge_offset_and_its_export_gives_the_same_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mcap = d.join("stepped.mcap");
    record_stepped(&mcap);

    // Four segments recorded: which one is for the user to say, and nothing is written.
    let a_json = d.join("a.json");
    let o = wormctl(&["calibrate", s(&mcap), "--json", s(&a_json)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    for n in [
        "--segment",
        "rear anchor",
        "extender",
        "twister",
        "front anchor",
    ] {
        assert!(err.contains(n), "{n} not in {err}");
    }
    assert!(!a_json.exists());
    let o = wormctl(&[
        "calibrate",
        s(&mcap),
        "--segment",
        "nose",
        "--json",
        s(&a_json),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("\"nose\" is not in"),
        "{}",
        text(&o)
    );
    assert!(!a_json.exists());

    // The settled end of each hold: the offset is named and close to the truth (8 kPa).
    let rig = d.join("rig");
    let o = wormctl(&[
        "calibrate",
        s(&mcap),
        "--segment",
        "rear anchor",
        "--settle-s",
        "0.5",
        "--json",
        s(&a_json),
        "--export-rig-data",
        s(&rig),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let a = report(&a_json);
    assert_eq!(a.identified_effect, Effect::SensorOffset, "{}", text(&o));
    let offset = param(&a, "sensor_offset_kpa");
    assert!((offset - 8.0).abs() < 0.3, "offset {offset} kPa");
    let gain = param(&a, "sensor_gain");
    assert!((gain - 1.0).abs() < 0.01, "gain {gain}");
    // The exported folder declares the actuator the recording declared, nothing hidden.
    let declared = std::fs::read_to_string(rig.join("actuator.toml")).unwrap();
    assert!(
        declared.contains("plugged") && !declared.contains("effects"),
        "{declared}"
    );

    // Both Python readers see the geometry topics, one message per exported sample.
    let rows = std::fs::read_to_string(rig.join("samples.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    match python::python_with("mcap, mcap_ros2, rosbags") {
        None => println!("skipped: reading the geometry topics (no Python MCAP readers)"),
        Some(py) => {
            let o = Command::new(py)
                .arg(repo("tests/py/mcap_messages.py"))
                .arg(&mcap)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", text(&o));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            for reader in ["mcap", "rosbags"] {
                for topic in [
                    "/softworm/rear_anchor/axial_stretch",
                    "/softworm/rear_anchor/radial_stretch",
                    "/softworm/rear_anchor/twist_rad_per_m",
                ] {
                    let n = v[s(&mcap)][reader]["messages"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .filter(|m| m[0] == topic)
                        .count();
                    assert_eq!(n, rows, "{reader}: {topic}");
                }
            }
        }
    }

    // The same data as a rig-data folder: the same report.
    let b_json = d.join("b.json");
    let o = wormctl(&[
        "calibrate",
        s(&rig),
        "--settle-s",
        "0.5",
        "--json",
        s(&b_json),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let b = report(&b_json);
    assert_eq!(b.identified_effect, a.identified_effect);
    for (k, v) in &a.parameters {
        let w = param(&b, k);
        assert!((v - w).abs() <= 1e-6 * v.abs().max(1.0), "{k}: {v} vs {w}");
    }
    for (x, y) in [
        (
            a.heldout_rms_after.radial_stretch,
            b.heldout_rms_after.radial_stretch,
        ),
        (
            a.heldout_rms_after.axial_stretch,
            b.heldout_rms_after.axial_stretch,
        ),
    ] {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert!((x - y).abs() <= 1e-6 * x.abs(), "{x} vs {y}");
    }

    // Every sample, transients included: the offset is still in the best model and as
    // close (the supply line's lag in the transients is a second effect, taken by a second
    // member or left `unexplained`).
    let c_json = d.join("c.json");
    let o = wormctl(&[
        "calibrate",
        s(&mcap),
        "--segment",
        "rear_anchor",
        "--json",
        s(&c_json),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let c = report(&c_json);
    let best = &c.candidates[0];
    println!(
        "transients included: {} {:?}, best {:?}",
        c.identified_effect.as_str(),
        c.effects_found(),
        best.effects
    );
    assert!(
        best.effects.contains(&Effect::SensorOffset),
        "{:?}",
        c.candidates
    );
    assert!(
        c.effects_found().contains(&Effect::SensorOffset)
            || c.identified_effect == Effect::Unexplained,
        "{:?}",
        c.effects_found()
    );
    let offset = best.extra["parameters"]["sensor_offset_kpa"]
        .as_f64()
        .expect("the candidate's offset");
    assert!((offset - 8.0).abs() < 0.3, "offset {offset} kPa");

    // A recording cut short (a killed drive) is read as `wormctl recover` would, and says so.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 4 / 5]).unwrap();
    let o = wormctl(&[
        "calibrate",
        s(&cut),
        "--segment",
        "rear anchor",
        "--settle-s",
        "0.5",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("unfinished, no footer"),
        "{}",
        text(&o)
    );
}

#[test]
fn sources_without_what_calibration_needs_are_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("r.json");
    let refused = |args: &[&str], needle: &str| {
        let mut all = vec!["calibrate"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--json", s(&out)]);
        let o = wormctl(&all);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle:?} not in {err}");
        assert!(!out.exists(), "an output was written");
    };
    // Not MCAP at all.
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, "time_s,pressure_cmd_kpa\n").unwrap();
    refused(&[s(&junk)], "not an MCAP recording");
    // A folder with neither rig data nor recordings.
    let empty = d.join("empty");
    std::fs::create_dir(&empty).unwrap();
    refused(&[s(&empty)], "neither a rig-data folder");
    // A tube run's recording: no declared actuators and no tracked geometry.
    let run = d.join("run.mcap");
    let o = wormctl(&["sim", "tube-run", "--mcap", s(&run)]);
    assert!(matches!(o.status.code(), Some(0) | Some(3)), "{}", text(&o));
    refused(
        &[s(&run), "--segment", "rear anchor"],
        "declares no actuator for segment \"rear anchor\"",
    );
    let anchor = repo("config/actuators/worm-rear-anchor.toml");
    refused(
        &[
            s(&run),
            "--segment",
            "rear anchor",
            "--actuator",
            s(&anchor),
        ],
        "/softworm/rear_anchor/{axial_stretch,radial_stretch,twist_rad_per_m}",
    );
    // --segment on a rig-data folder, which holds one actuator.
    refused(
        &[s(&repo("config/rig-data/example")), "--segment", "x"],
        "--segment is for recordings",
    );
}

/// `wormd` on the simulated worm (its own tracker), recording into files of 4 s, held at
/// steps on the rear anchor through `wormctl set-pressure`, then killed: the folder of
/// rotated files, the last unfinished, loads as one recording.
#[test]
fn a_killed_daemons_rotated_recording_loads_as_one() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let p = daemon::prefix("calmcap");
    let (mut d, _) = daemon::start_with(&p, &["--autostart", "--record-dir", s(&rec)], |t| {
        t.replace("max_file_s = 600.0", "max_file_s = 4.0")
    });
    for kpa in [0, 30, 60, 90, 60, 30, 0, 30, 60, 90, 60, 30, 0] {
        let o = daemon::ctl(&p, &["set-pressure", "rear anchor", &kpa.to_string()]);
        assert!(o.status.success(), "{}", text(&o));
        std::thread::sleep(Duration::from_millis(1200));
    }
    // Past the last flush interval, then SIGKILL: the open file keeps no footer.
    d.child.kill().unwrap();
    let _ = d.child.wait();
    let files: Vec<PathBuf> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(files.len() >= 3, "{files:?}");

    let json = dir.path().join("d.json");
    let o = wormctl(&["calibrate", s(&rec), "--json", s(&json)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("records 4 segments"),
        "{}",
        text(&o)
    );
    let o = wormctl(&[
        "calibrate",
        s(&rec),
        "--segment",
        "rear_anchor",
        "--settle-s",
        "0.5",
        "--json",
        s(&json),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains(&format!("({} files) [rear anchor]", files.len())),
        "{out}"
    );
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("unfinished, no footer"),
        "{}",
        text(&o)
    );
    // worm.toml hides nothing: the declared model explains the data.
    let r = report(&json);
    assert_eq!(r.identified_effect, Effect::None, "{}", text(&o));
}

#[test]
fn drive_refuses_a_stepped_protocol_it_cannot_run_before_connecting() {
    let refused = |args: &[&str], needle: &str| {
        let mut all = vec!["drive", "--no-realtime"];
        all.extend_from_slice(args);
        let o = wormctl(&all);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle:?} not in {err}");
    };
    refused(
        &["--transport", "sim", "--protocol", "stepped"],
        "needs --segment (one of: rear anchor, extender, front anchor, twister)",
    );
    refused(
        &[
            "--transport",
            "sim",
            "--protocol",
            "stepped",
            "--segment",
            "nose",
        ],
        "--segment \"nose\": the worm has",
    );
    refused(
        &[
            "--transport",
            "sim",
            "--protocol",
            "stepped",
            "--segment",
            "extender",
            "--max-kpa",
            "130",
        ],
        "at most extender's limit 120.0 kPa",
    );
    refused(
        &[
            "--transport",
            "sim",
            "--protocol",
            "stepped",
            "--segment",
            "extender",
            "--hold-s",
            "0",
        ],
        "--hold-s must be 0.2 to 600 s",
    );
    refused(&["--transport", "serial"], "--device is needed");
    refused(
        &["--transport", "sim", "--segment", "extender"],
        "belong to --protocol stepped",
    );
}

// --- Synthetic recordings: a characterised rig-data folder written as MCAP, values edited
// to what a broken tracker, gauge or writer could put there (the runtime's own recorder
// never writes a NaN, so these are written message by message).

/// The segment of the synthetic recordings.
const SYNTH_SEGMENT: &str = "extender";

/// A characterised extender (`wormctl sim characterize`, 4 cycles at 20 Hz): its declared
/// actuator's text and its samples.
fn characterized(d: &Path) -> (String, Vec<softworm_formats::RigSample>) {
    let rig = d.join("characterized");
    let o = wormctl(&[
        "sim",
        "characterize",
        "--segment",
        SYNTH_SEGMENT,
        "--config",
        s(&repo("config/worm.toml")),
        "--out",
        s(&rig),
        "--seed",
        "2",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let toml = std::fs::read_to_string(rig.join("actuator.toml")).unwrap();
    let csv = std::fs::read_to_string(rig.join("samples.csv")).unwrap();
    let (samples, _) = softworm_formats::parse_samples_csv(&csv).unwrap();
    (toml, samples)
}

/// The log time of a sample in the synthetic recordings (ns): 1 s after the epoch plus its
/// `time_s`.
fn synth_ns(s: &softworm_formats::RigSample) -> u64 {
    1_000_000_000 + (s.time_s * 1e9).round() as u64
}

/// Writes `samples` as one MCAP file of the run `run` (its `softworm.run` record), the
/// segment declared with `actuator`, and a `softworm.rotation` record when `rotation` is
/// given: every sample's set-point and gauge on the segment's pressure topics, its geometry
/// on the three geometry topics, all at [`synth_ns`].
fn write_recording(
    out: &Path,
    samples: &[softworm_formats::RigSample],
    actuator: &str,
    run: &str,
    rotation: Option<u32>,
) {
    use softworm_record::{Float64, FluidPressure, Header, Recorder, Time, topics};
    use std::collections::BTreeMap;
    let mut rec = Recorder::new(std::io::Cursor::new(Vec::new())).unwrap();
    if let Some(i) = rotation {
        rec.metadata(
            "softworm.rotation",
            BTreeMap::from([("file_index".to_string(), i.to_string())]),
        )
        .unwrap();
    }
    rec.metadata(
        topics::RUN_METADATA,
        BTreeMap::from([
            ("source".to_string(), "test".to_string()),
            ("run".to_string(), run.to_string()),
            ("segments".to_string(), SYNTH_SEGMENT.to_string()),
        ]),
    )
    .unwrap();
    rec.metadata(
        topics::ACTUATORS_METADATA,
        BTreeMap::from([(SYNTH_SEGMENT.to_string(), actuator.to_string())]),
    )
    .unwrap();
    let topic = |w: &str| topics::segment(SYNTH_SEGMENT, w);
    let setpoint = rec
        .channel::<FluidPressure>(&topic(topics::SETPOINT))
        .unwrap();
    let pressure = rec
        .channel::<FluidPressure>(&topic(topics::PRESSURE))
        .unwrap();
    let geometry = topics::GEOMETRY.map(|w| rec.channel::<Float64>(&topic(w)).unwrap());
    for x in samples {
        let t = synth_ns(x);
        let msg = |pa: f64| FluidPressure {
            header: Header {
                stamp: Time::from_nanos(t),
                frame_id: SYNTH_SEGMENT.to_string(),
            },
            fluid_pressure: pa,
            variance: 0.0,
        };
        rec.write(setpoint, t, &msg(x.pressure_cmd_pa)).unwrap();
        if let Some(p) = x.pressure_pa {
            rec.write(pressure, t, &msg(p)).unwrap();
        }
        for (ch, v) in geometry
            .iter()
            .zip([x.axial_stretch, x.radial_stretch, x.twist_rad_per_m])
        {
            if let Some(v) = v {
                rec.write(*ch, t, &Float64 { data: v }).unwrap();
            }
        }
    }
    std::fs::write(out, rec.finish().unwrap().into_inner()).unwrap();
}

/// Runs `calibrate` with a report and an export; returns the run, both outputs' paths.
fn calibrate_with_outputs(d: &Path, source: &Path) -> (std::process::Output, PathBuf, PathBuf) {
    let (json, rig) = (d.join("out.json"), d.join("exported"));
    let _ = std::fs::remove_file(&json);
    let _ = std::fs::remove_dir_all(&rig);
    let o = wormctl(&[
        "calibrate",
        s(source),
        "--json",
        s(&json),
        "--export-rig-data",
        s(&rig),
    ]);
    (o, json, rig)
}

/// Item 1 of the hostile probe: what a rig-data folder may not hold, a recording may not
/// either (the folder reader's own checks), so a recording is never analysed when its own
/// export would be refused.
#[test]
fn a_recording_is_held_to_the_rig_data_rules() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (toml, samples) = characterized(d);
    // The unedited recording calibrates, and so does its export.
    let mcap = d.join("rec.mcap");
    write_recording(&mcap, &samples, &toml, "a", None);
    let (o, json, rig) = calibrate_with_outputs(d, &mcap);
    assert!(o.status.success(), "{}", text(&o));
    assert!(json.exists() && rig.join("samples.csv").exists());
    let o = wormctl(&["calibrate", s(&rig)]);
    assert!(o.status.success(), "{}", text(&o));

    let at = samples[100];
    let when = format!("log time {} ns", synth_ns(&at));
    type Edit = fn(&mut softworm_formats::RigSample);
    let cases: [(&str, Edit, &str, &str); 4] = [
        (
            "negative axial stretch",
            |x| x.axial_stretch = Some(-1.0),
            "/softworm/extender/axial_stretch",
            "a stretch must be > 0",
        ),
        (
            "zero radial stretch",
            |x| x.radial_stretch = Some(0.0),
            "/softworm/extender/radial_stretch",
            "a stretch must be > 0",
        ),
        (
            "a command of 1e300 kPa",
            |x| x.pressure_cmd_pa = 1e303,
            "/softworm/extender/setpoint",
            "1.000e300 kPa is beyond what the model is meant for",
        ),
        (
            "a gauge reading of -1e305 kPa",
            |x| x.pressure_pa = Some(-1e308),
            "/softworm/extender/pressure",
            "-1.000e305 kPa is beyond what the model is meant for",
        ),
    ];
    for (what, edit, topic, problem) in cases {
        let mut edited = samples.clone();
        edit(&mut edited[100]);
        write_recording(&mcap, &edited, &toml, "a", None);
        let (o, json, rig) = calibrate_with_outputs(d, &mcap);
        assert_eq!(o.status.code(), Some(2), "{what}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        for n in [topic, problem, &when, s(&mcap)] {
            assert!(err.contains(n), "{what}: {n:?} not in {err}");
        }
        assert!(!json.exists() && !rig.exists(), "{what}: written");
    }
    // A value the rules allow (a stretch of 3e-270, a mistyped channel): the recording and
    // its export are one verdict.
    let mut edited = samples.clone();
    edited[100].axial_stretch = Some(3e-270);
    write_recording(&mcap, &edited, &toml, "a", None);
    let (o, json, rig) = calibrate_with_outputs(d, &mcap);
    let back = d.join("back.json");
    let o2 = wormctl(&["calibrate", s(&rig), "--json", s(&back)]);
    assert_eq!(
        o.status.code(),
        o2.status.code(),
        "{}\n{}",
        text(&o),
        text(&o2)
    );
    if o.status.success() {
        assert_eq!(
            report(&json).identified_effect,
            report(&back).identified_effect
        );
    }
}

/// Item 5: a NaN in a recording is named by the recording's own coordinates (file, topic,
/// message, log time), not as a line of a `samples.csv` the user never saw.
#[test]
fn a_nan_in_a_recording_is_named_by_file_topic_and_log_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (toml, samples) = characterized(d);
    let mcap = d.join("rec.mcap");
    for (k, topic) in [
        (0usize, "/softworm/extender/setpoint"),
        (1, "/softworm/extender/pressure"),
        (2, "/softworm/extender/twist_rad_per_m"),
    ] {
        let mut edited = samples.clone();
        let x = &mut edited[200];
        match k {
            0 => x.pressure_cmd_pa = f64::NAN,
            1 => x.pressure_pa = Some(f64::NAN),
            _ => x.twist_rad_per_m = Some(f64::NAN),
        }
        write_recording(&mcap, &edited, &toml, "a", None);
        let (o, json, rig) = calibrate_with_outputs(d, &mcap);
        assert_eq!(o.status.code(), Some(2), "{topic}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        for n in [
            s(&mcap),
            topic,
            "message 201 ",
            &format!("log time {} ns", synth_ns(&samples[200])),
            "not a finite number (NaN)",
        ] {
            assert!(err.contains(n), "{topic}: {n:?} not in {err}");
        }
        assert!(!err.contains("samples.csv"), "{err}");
        assert!(!json.exists() && !rig.exists(), "{topic}: written");
    }
}

/// Item 4: a folder holding two recordings (other runs, other actuators) is not merged as
/// one run; the files of one rotated recording still are.
#[test]
fn a_folder_of_unrelated_recordings_is_refused_listing_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (toml, samples) = characterized(d);
    let half = samples.len() / 2;
    let refused = |folder: &Path, needles: &[&str]| {
        let (o, json, rig) = calibrate_with_outputs(d, folder);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        for n in needles {
            assert!(err.contains(n), "{n:?} not in {err}");
        }
        assert!(!json.exists() && !rig.exists(), "written");
    };
    // Two runs' single files (the same actuator, other runs).
    let two = d.join("two-runs");
    std::fs::create_dir(&two).unwrap();
    write_recording(&two.join("a.mcap"), &samples, &toml, "a", None);
    write_recording(&two.join("b.mcap"), &samples, &toml, "b", None);
    refused(
        &two,
        &["a.mcap", "b.mcap", "not one recording", "pass one of them"],
    );
    // Two daemon runs of the same configuration: each rotated from file 0.
    let rotated_twice = d.join("rotated-twice");
    std::fs::create_dir(&rotated_twice).unwrap();
    for (name, part, i) in [
        ("r1-000.mcap", &samples[..half], 0),
        ("r1-001.mcap", &samples[half..], 1),
        ("r2-000.mcap", &samples[..half], 0),
    ] {
        write_recording(&rotated_twice.join(name), part, &toml, "same", Some(i));
    }
    refused(
        &rotated_twice,
        &[
            "r1-000.mcap, r1-001.mcap",
            "r2-000.mcap",
            "not one recording",
        ],
    );
    // Another actuator declared in the second file.
    let other = d.join("other-actuator");
    std::fs::create_dir(&other).unwrap();
    let softer = toml.replace("shear_modulus_kpa = ", "shear_modulus_kpa = 1");
    assert_ne!(softer, toml);
    write_recording(
        &other.join("x-000.mcap"),
        &samples[..half],
        &toml,
        "same",
        Some(0),
    );
    write_recording(
        &other.join("x-001.mcap"),
        &samples[half..],
        &softer,
        "same",
        Some(1),
    );
    refused(&other, &["x-000.mcap", "x-001.mcap", "softworm.actuators"]);

    // One rotated recording's files: one run, as before.
    let one = d.join("one-run");
    std::fs::create_dir(&one).unwrap();
    write_recording(
        &one.join("x-000.mcap"),
        &samples[..half],
        &toml,
        "same",
        Some(0),
    );
    write_recording(
        &one.join("x-001.mcap"),
        &samples[half..],
        &toml,
        "same",
        Some(1),
    );
    let (o, json, _) = calibrate_with_outputs(d, &one);
    assert!(o.status.success(), "{}", text(&o));
    assert!(json.exists());

    // The same written as the daemon writes it (`RotatingRecorder` under `WormRecorder`,
    // a file every 30 s of the run): one run.
    let rotated = d.join("rotated");
    std::fs::create_dir(&rotated).unwrap();
    {
        use softworm_record::{RotatingRecorder, RotationPolicy, WormFrame, WormRecorder};
        let dir = rotated.clone();
        let files = move |i: u32| std::fs::File::create(dir.join(format!("wormd-{i:03}.mcap")));
        let policy = RotationPolicy {
            max_bytes: None,
            max_duration_ns: Some(30_000_000_000),
        };
        let mut rec = WormRecorder::over(
            RotatingRecorder::new(files, policy, None).unwrap(),
            &[SYNTH_SEGMENT],
            std::collections::BTreeMap::from([("source".to_string(), "test".to_string())]),
        )
        .unwrap();
        rec.declare_actuators(std::collections::BTreeMap::from([(
            SYNTH_SEGMENT.to_string(),
            toml.clone(),
        )]))
        .unwrap();
        for x in &samples {
            let g = [Some([
                x.axial_stretch.unwrap_or(f64::NAN),
                x.radial_stretch.unwrap_or(f64::NAN),
                x.twist_rad_per_m.unwrap_or(f64::NAN),
            ])];
            rec.write(&WormFrame {
                time_ns: synth_ns(x),
                measured_pa: &[x.pressure_pa],
                commanded_pa: &[x.pressure_cmd_pa],
                cavity_pa: None,
                positions_m: None,
                stage: "idle",
                tip_contact: None,
                geometry: Some(&g),
            })
            .unwrap();
        }
        rec.finish("{}").unwrap();
    }
    let n = std::fs::read_dir(&rotated).unwrap().count();
    assert!(n >= 3, "{n} files");
    let (o, json, _) = calibrate_with_outputs(d, &rotated);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains(&format!("({n} files) [extender]")),
        "{}",
        text(&o)
    );
    assert!(json.exists());
}
