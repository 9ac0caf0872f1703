//! End-to-end tests of `wormctl sim characterize` and `wormctl calibrate`: a hidden plant
//! effect found, its calibrated actuator loaded by `model sweep` and `sim tube-run`, and bad
//! rig data refused with the line or field named and no report written.

#[path = "support/cli.rs"]
mod cli;

use cli::{repo, s, stderr, wormctl};
use softworm_formats::{CalibrationReport, Effect};
use std::path::Path;

fn characterize(config: &str, segment: &str, out: &Path, seed: &str) {
    let o = wormctl(&[
        "sim",
        "characterize",
        "--segment",
        segment,
        "--config",
        s(&repo(config)),
        "--out",
        s(out),
        "--seed",
        seed,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_hidden_sensor_offset_is_found_and_the_calibrated_anchor_closes_the_loop() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig");
    characterize("config/worm-hidden-anchor.toml", "rear-anchor", &rig, "5");
    // The folder declares only the nominal actuator.
    let declared = std::fs::read_to_string(rig.join("actuator.toml")).unwrap();
    assert!(!declared.contains("effects"), "{declared}");
    let (json, md, cal) = (
        dir.path().join("r.json"),
        dir.path().join("r.md"),
        dir.path().join("cal.toml"),
    );
    let o = wormctl(&[
        "calibrate",
        s(&rig),
        "--json",
        s(&json),
        "--report",
        s(&md),
        "--out-actuator",
        s(&cal),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = CalibrationReport::parse(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r.identified_effect, Effect::SensorOffset);
    let offset = r.parameters["sensor_offset_kpa"];
    assert!((offset - 8.0).abs() < 0.5, "offset {offset} kPa, hidden 8");
    let (before, after) = (
        r.heldout_rms_before.radial_stretch.unwrap(),
        r.heldout_rms_after.radial_stretch.unwrap(),
    );
    assert!(
        before > 3.0 * after,
        "held-out radial RMS {before} -> {after}"
    );
    assert!(
        std::fs::read_to_string(&md)
            .unwrap()
            .contains("sensor_offset")
    );

    // `model sweep` loads the calibrated actuator.
    let o = wormctl(&[
        "model",
        "sweep",
        "--actuator",
        s(&cal),
        "--max-kpa",
        "50",
        "--steps",
        "5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    // The loop: the nominal controller faults (the anchor's gauge reads 8 kPa high), the
    // calibrated one inserts.
    let run = |extra: &[&str]| {
        let mut args = vec!["sim", "tube-run", "--quiet", "--config"];
        let cfg = repo("config/worm-hidden-anchor.toml");
        args.push(s(&cfg));
        args.extend_from_slice(extra);
        wormctl(&args).status.code()
    };
    assert_eq!(run(&[]), Some(3), "the nominal controller should miss");
    let belief = format!("rear-anchor={}", s(&cal));
    assert_eq!(run(&["--actuator", &belief]), Some(0));

    // `drive` on the same plant (the runtime's loop, real time): the nominal controller
    // faults on the first anchoring and says so with exit 3; with the calibrated anchor it
    // crawls its cycle.
    let drive = |extra: &[&str]| {
        let cfg = repo("config/worm-hidden-anchor.toml");
        let mut args = vec![
            "drive",
            "--transport",
            "sim",
            "--no-realtime",
            "--cycles",
            "1",
            "--config",
            s(&cfg),
        ];
        args.extend_from_slice(extra);
        let o = wormctl(&args);
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).into_owned() + &stderr(&o),
        )
    };
    let (code, text) = drive(&[]);
    assert_eq!(code, Some(3), "{text}");
    assert!(text.contains("FAULT settle_timeout"), "{text}");
    let (code, text) = drive(&["--actuator", &belief]);
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("cycle 1 done"), "{text}");
    assert!(!text.contains("FAULT"), "{text}");
    // A belief that cannot be read is refused before anything runs.
    let (code, text) = drive(&["--actuator", "rear-anchor=/nonexistent/cal.toml"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("/nonexistent/cal.toml"), "{text}");
    let (code, text) = drive(&["--actuator", "nose=x.toml"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("no segment named \"nose\""), "{text}");
}

#[test]
fn a_hidden_fiber_slack_is_found_and_the_calibrated_extender_closes_the_loop() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig");
    let config = "config/worm-hidden-extender.toml";
    characterize(config, "extender", &rig, "3");
    let (json, cal) = (dir.path().join("r.json"), dir.path().join("cal.toml"));
    let o = wormctl(&[
        "calibrate",
        s(&rig),
        "--json",
        s(&json),
        "--out-actuator",
        s(&cal),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = CalibrationReport::parse(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r.identified_effect, Effect::FiberSlack);
    let slack = r.parameters["fiber_slack_strain"];
    assert!((slack - 0.01).abs() < 5e-4, "slack {slack}, hidden 0.01");
    assert!(
        std::fs::read_to_string(&cal)
            .unwrap()
            .contains("fiber_slack_strain")
    );
    // The slack is the model's error on the bench: on held-out cycles, 4x less in axial
    // and 18x less in radial stretch with it.
    let (b, a) = (&r.heldout_rms_before, &r.heldout_rms_after);
    let shrunk = |x: Option<f64>, y: Option<f64>, by: f64| x.unwrap() < by * y.unwrap();
    assert!(
        shrunk(a.axial_stretch, b.axial_stretch, 0.5),
        "{b:?} -> {a:?}"
    );
    assert!(
        shrunk(a.radial_stretch, b.radial_stretch, 0.2),
        "{b:?} -> {a:?}"
    );
    // In the tube both beliefs insert. The nominal run used to end `holes_not_found`: its
    // calibration twist dropped the prongs into the holes unseen, and the calibration push
    // took the twister's face for the plate (the plate rule's miss, not the slack's). The
    // gait now judges that contact against where the crawl touched the plate.
    let run = |extra: &[&str]| {
        let cfg = repo(config);
        let mut args = vec!["sim", "tube-run", "--quiet", "--config", s(&cfg)];
        args.extend_from_slice(extra);
        wormctl(&args).status.code()
    };
    assert_eq!(run(&[]), Some(0));
    let belief = format!("extender={}", s(&cal));
    assert_eq!(run(&["--actuator", &belief]), Some(0));
}

#[test]
fn a_clean_segment_needs_no_effect() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig");
    characterize("config/worm.toml", "extender", &rig, "2");
    let json = dir.path().join("r.json");
    let o = wormctl(&["calibrate", s(&rig), "--json", s(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = CalibrationReport::parse(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r.identified_effect, Effect::None);
    assert!(r.parameters.is_empty());
}

#[test]
fn bad_rig_data_is_refused_naming_the_place_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig");
    characterize("config/worm.toml", "twister", &rig, "1");
    let good_csv = std::fs::read_to_string(rig.join("samples.csv")).unwrap();
    let good_toml = std::fs::read_to_string(rig.join("actuator.toml")).unwrap();
    let lines: Vec<&str> = good_csv.lines().collect();
    let with_line = |n: usize, text: &str| {
        let mut l: Vec<String> = lines.iter().map(|x| x.to_string()).collect();
        l[n - 1] = text.to_string();
        l.join("\n") + "\n"
    };
    let row10: Vec<&str> = lines[9].split(',').collect();
    let nan_row = format!(
        "{},{},nan,{},{},{}",
        row10[0], row10[1], row10[3], row10[4], row10[5]
    );
    let cases: Vec<(&str, String, String, &str)> = vec![
        (
            "malformed row",
            with_line(10, "1.0,2.0,oops"),
            good_toml.clone(),
            "line 10",
        ),
        (
            "missing column",
            with_line(
                1,
                "time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch",
            ),
            good_toml.clone(),
            "header",
        ),
        (
            "time not increasing",
            with_line(10, lines[8]),
            good_toml.clone(),
            "line 10",
        ),
        ("nan", with_line(10, &nan_row), good_toml.clone(), "line 10"),
        (
            "unknown toml key",
            good_csv.clone(),
            good_toml.replace("[geometry]", "[geometry]\nlenght_mm = 3.0"),
            "geometry.lenght_mm",
        ),
        (
            "too few samples",
            lines[..40].join("\n") + "\n",
            good_toml.clone(),
            "too few samples",
        ),
    ];
    for (what, csv, toml, needle) in cases {
        let bad = dir.path().join(what.replace(' ', "-"));
        std::fs::create_dir_all(&bad).unwrap();
        std::fs::write(bad.join("samples.csv"), csv).unwrap();
        std::fs::write(bad.join("actuator.toml"), toml).unwrap();
        let json = bad.join("r.json");
        let o = wormctl(&[
            "calibrate",
            s(&bad),
            "--json",
            s(&json),
            "--report",
            s(&bad.join("r.md")),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.lines().count(), 1, "{what}: one line: {err}");
        assert!(
            err.contains(needle),
            "{what}: {err:?} should name {needle:?}"
        );
        assert!(
            !json.exists() && !bad.join("r.md").exists(),
            "{what}: nothing written"
        );
    }
}

/// The hostile probe's extreme values: a gauge below vacuum is warned about as `model
/// compare` warns; pressures orders of magnitude past any actuator are refused naming the
/// line; an answer that is not a number (a stretch of 1e200 squares to infinity) is refused
/// with exit 2 and nothing written, whether outputs were asked for or not.
#[test]
fn extreme_values_are_warned_about_or_refused_and_never_give_a_non_finite_answer() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig");
    characterize("config/worm.toml", "extender", &rig, "2");
    let good_csv = std::fs::read_to_string(rig.join("samples.csv")).unwrap();
    let toml = std::fs::read_to_string(rig.join("actuator.toml")).unwrap();
    // Line 300 with cell `col` (0-based) replaced.
    let folder = |name: &str, col: usize, value: &str| {
        let mut lines: Vec<String> = good_csv.lines().map(str::to_string).collect();
        let mut cells: Vec<String> = lines[299].split(',').map(str::to_string).collect();
        cells[col] = value.to_string();
        lines[299] = cells.join(",");
        let d = dir.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("samples.csv"), lines.join("\n") + "\n").unwrap();
        std::fs::write(d.join("actuator.toml"), &toml).unwrap();
        d
    };
    let outputs = |d: &Path| [d.join("r.json"), d.join("r.md"), d.join("cal.toml")];
    let run = |d: &Path, with_outputs: bool| {
        let [json, md, cal] = outputs(d);
        let mut args = vec!["calibrate", s(d)];
        if with_outputs {
            args.extend_from_slice(&["--json", s(&json), "--report", s(&md)]);
            args.extend_from_slice(&["--out-actuator", s(&cal)]);
        }
        let o = wormctl(&args);
        (o.status.code(), stderr(&o))
    };

    // Below vacuum: analysed, with `model compare`'s warning.
    let vacuum = folder("vacuum", 2, "-250");
    let (code, err) = run(&vacuum, true);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("warning: 1 samples read below vacuum (< -101.325 kPa gauge)"),
        "{err}"
    );
    let o = wormctl(&["model", "compare", "--rig-data", s(&vacuum)]);
    assert!(
        stderr(&o).contains("1 samples read below vacuum"),
        "{}",
        stderr(&o)
    );

    // Orders of magnitude past any actuator: refused, the line and column named.
    for (name, col, value, needle) in [
        (
            "command",
            1,
            "1e300",
            "line 300, column pressure_cmd_kpa: 1.000e300 kPa is beyond",
        ),
        (
            "gauge",
            2,
            "-1e300",
            "line 300, column pressure_kpa: -1.000e300 kPa is beyond",
        ),
        (
            "overflow",
            2,
            "-1e308",
            "line 300, column pressure_kpa: \"-1e308\" kPa is too large",
        ),
    ] {
        let d = folder(name, col, value);
        for with_outputs in [true, false] {
            let (code, err) = run(&d, with_outputs);
            assert_eq!(code, Some(2), "{name}: {err}");
            assert!(err.contains(needle), "{name}: {needle:?} not in {err}");
            assert!(outputs(&d).iter().all(|p| !p.exists()), "{name}: written");
        }
    }

    // A stretch the analysis's squares overflow on: no number, so no answer.
    let huge = folder("huge-stretch", 3, "1e200");
    for with_outputs in [true, false] {
        let (code, err) = run(&huge, with_outputs);
        assert_eq!(code, Some(2), "{err}");
        assert!(
            err.contains("= inf, not a finite number") && err.contains("nothing written"),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(outputs(&huge).iter().all(|p| !p.exists()), "written");
    }
}
