//! End-to-end tests of `wormctl model ...`: run the built binary as a user would and
//! check exit codes, stdout, stderr and the files it writes.

use softworm_formats::{SweepStatus, read_sweep_csv};
use softworm_model::{Actuator, FitParameter, Numerics};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/actuators")
        .join(name)
}

fn wormctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(args)
        // A developer's RUST_LOG would add log lines to stderr.
        .env_remove("RUST_LOG")
        .output()
        .expect("wormctl runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8(bytes.to_vec()).expect("utf-8 output")
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// The paper's -3 deg actuator with one line replaced, written to `dir/name`.
fn variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let base = std::fs::read_to_string(config("paper-alpha-m3.toml")).unwrap();
    assert!(base.contains(from), "{from:?} not in the base file");
    let path = dir.join(name);
    std::fs::write(&path, base.replace(from, to)).unwrap();
    path
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{} is not a PNG",
        path.display()
    );
    assert!(
        bytes.len() > 10_000,
        "{} is suspiciously small",
        path.display()
    );
}

#[test]
fn sweep_writes_the_format_and_agrees_with_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("sweep.csv");
    let file = config("paper-alpha-m3.toml");
    let out = wormctl(&[
        "model",
        "sweep",
        "--actuator",
        path_str(&file),
        "--steps",
        "9",
        "--csv",
        path_str(&csv),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "", "a clean file gives no warnings");

    let body = std::fs::read_to_string(&csv).unwrap();
    assert!(
        body.starts_with("pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m,"),
        "header: {}",
        body.lines().next().unwrap_or("")
    );
    let rows = read_sweep_csv(&body).unwrap();
    assert_eq!(rows.len(), 10);
    // 0 to the default 62 kPa in 9 equal increments.
    for (i, r) in rows.iter().enumerate() {
        assert!(
            (r.pressure_kpa - 62.0 * i as f64 / 9.0).abs() < 1e-9,
            "{r:?}"
        );
        assert_eq!(r.status, Some(SweepStatus::Stable));
    }
    // alpha = -3 deg: nearly hoop fibers, so the segment extends, barely widens and
    // twists the positive way (negative alpha).
    let axial: Vec<f64> = rows.iter().map(|r| r.axial_stretch.unwrap()).collect();
    assert!(
        axial.windows(2).all(|w| w[1] > w[0]),
        "extends monotonically: {axial:?}"
    );
    assert!(axial[9] > 1.05, "extends noticeably: {axial:?}");
    for r in &rows {
        let b = r.radial_stretch.unwrap();
        assert!((b - 1.0).abs() < 0.02, "b/B stays near 1: {r:?}");
    }
    assert!(rows[9].twist_rad_per_m.unwrap() > 0.0);

    // The file is the model's answer for the same description, not something else.
    let parsed =
        softworm_formats::parse_actuator(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let model = Actuator::new(parsed.params, Numerics::default())
        .unwrap()
        .solve(62e3)
        .unwrap();
    let last = rows[9];
    assert!((last.axial_stretch.unwrap() - model.axial_stretch).abs() < 1e-9);
    assert!((last.radial_stretch.unwrap() - model.radial_stretch).abs() < 1e-9);
    assert!((last.twist_rad_per_m.unwrap() - model.twist_rad_per_m).abs() < 1e-6);

    // The table: a header and one line per pressure; no instability.
    let stdout = text(&out.stdout);
    let table: Vec<&str> = stdout
        .lines()
        .take_while(|l| !l.starts_with("wrote"))
        .collect();
    assert_eq!(table.len(), 11, "{stdout}");
    assert!(
        table[0].contains("p [kPa]") && table[0].contains("status"),
        "{stdout}"
    );
    assert!(table[1..].iter().all(|l| l.ends_with("stable")), "{stdout}");
    assert!(!stdout.contains("unstable"), "{stdout}");
    assert!(
        stdout.contains(&format!("wrote {}", csv.display())),
        "{stdout}"
    );
}

#[test]
fn sweep_plots_and_reports_the_stability_limit() {
    let dir = tempfile::tempdir().unwrap();
    let file = variant(
        dir.path(),
        "axial.toml",
        "angle_deg = -3.0",
        "angle_deg = 90.0",
    );
    let csv = dir.path().join("axial.csv");
    let png = dir.path().join("axial.png");
    let out = wormctl(&[
        "model",
        "sweep",
        "--actuator",
        path_str(&file),
        "--max-kpa",
        "80",
        "--csv",
        path_str(&csv),
        "--plot",
        path_str(&png),
    ]);
    // Crossing the limit is a result, not a failure.
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    assert_png(&png);

    let rows = read_sweep_csv(&std::fs::read_to_string(&csv).unwrap()).unwrap();
    assert_eq!(rows.len(), 10);
    let first_unstable = rows
        .iter()
        .position(|r| r.status != Some(SweepStatus::Stable))
        .expect("crosses the limit");
    assert!(first_unstable > 1, "stable at low pressure: {rows:?}");
    for r in &rows[first_unstable..] {
        assert_eq!(r.status, Some(SweepStatus::LimitPoint), "{r:?}");
        assert_eq!(
            (r.axial_stretch, r.radial_stretch, r.twist_rad_per_m),
            (None, None, None)
        );
    }
    for r in &rows[..first_unstable] {
        assert!(
            r.radial_stretch.unwrap() >= 1.0,
            "axial fibers: the segment inflates: {r:?}"
        );
    }

    // "unstable above X kPa: limit point", with X between the last stable and the first
    // unstable pressure of the file.
    let stdout = text(&out.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("unstable above "))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(line.ends_with("kPa: limit point"), "{line}");
    let x: f64 = line["unstable above ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        x >= rows[first_unstable - 1].pressure_kpa - 0.01 && x <= rows[first_unstable].pressure_kpa,
        "{line}"
    );
    assert!(
        stdout.contains("limit-point"),
        "the table marks the rows: {stdout}"
    );
}

#[test]
fn fig2a_writes_the_figure_and_its_data() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("new/fig");
    let out = wormctl(&["model", "fig2a", "--out", path_str(&out_dir)]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    assert_eq!(text(&out.stderr), "");
    assert_png(&out_dir.join("fig2a.png"));

    let body = std::fs::read_to_string(out_dir.join("fig2a.csv")).unwrap();
    let header: Vec<&str> = body.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header[..4],
        [
            "pressure_kpa",
            "axial_stretch",
            "radial_stretch",
            "twist_rad_per_m"
        ]
    );
    assert_eq!(header.last(), Some(&"alpha_deg"));
    let rows = read_sweep_csv(&body).unwrap();
    assert_eq!(rows.len(), 10 * 31);
    let alphas: Vec<f64> = body
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    for (k, chunk) in alphas.chunks(31).enumerate() {
        assert!(
            chunk.iter().all(|&a| a == 10.0 * k as f64),
            "angle block {k}"
        );
    }
    for chunk in rows.chunks(31) {
        assert_eq!(chunk[0].pressure_kpa, 0.0);
        assert!((chunk[30].pressure_kpa - 62.0).abs() < 1e-12);
        assert!(chunk.iter().all(|r| r.status == Some(SweepStatus::Stable)));
    }
    // The figure's trends: at 62 kPa axial stretch falls and expansion grows with the
    // angle, twist is negative for angles strictly between 0 and 90 and vanishes at both.
    let at_max: Vec<_> = rows.chunks(31).map(|c| c[30]).collect();
    for w in at_max.windows(2) {
        assert!(w[1].axial_stretch.unwrap() < w[0].axial_stretch.unwrap());
        assert!(w[1].radial_stretch.unwrap() > w[0].radial_stretch.unwrap());
    }
    for (k, r) in at_max.iter().enumerate() {
        let s = r.twist_rad_per_m.unwrap();
        if k == 0 || k == 9 {
            assert!(s.abs() < 1e-6, "{k}: {s}")
        } else {
            assert!(s < -1.0, "{k}: {s}")
        }
    }

    let stdout = text(&out.stdout);
    assert!(
        stdout.contains(&format!("wrote {}", out_dir.join("fig2a.png").display())),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("wrote {}", out_dir.join("fig2a.csv").display())),
        "{stdout}"
    );
    // Summary: one line per angle.
    for a in (0..=90).step_by(10) {
        assert!(
            stdout
                .lines()
                .any(|l| l.trim_start().starts_with(&format!("{a} "))),
            "no line for {a}: {stdout}"
        );
    }
}

#[test]
fn unknown_keys_are_warned_about_and_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let file = variant(
        dir.path(),
        "typo.toml",
        "length_mm = 165.0",
        "length_mm = 165.0\nlenght_mm = 3.0",
    );
    let out = wormctl(&[
        "model",
        "sweep",
        "--actuator",
        path_str(&file),
        "--steps",
        "2",
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    assert_eq!(
        text(&out.stderr),
        "warning: unknown key `geometry.lenght_mm` ignored\n"
    );
}

/// Runs a command that must fail on bad input: exit code 2, nothing on stdout, one line
/// on stderr that starts `error: ` and contains every `needle`.
fn assert_bad_input(args: &[&str], needles: &[&str]) {
    let out = wormctl(args);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: stderr {stderr:?}");
    assert_eq!(text(&out.stdout), "", "{args:?}");
    assert!(stderr.starts_with("error: "), "{args:?}: {stderr:?}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr:?}");
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: {stderr:?} lacks {n:?}");
    }
}

#[test]
fn bad_input_exits_2_with_one_line_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sweep = |file: &Path, needles: &[&str]| {
        let file_name = file.file_name().unwrap().to_str().unwrap().to_owned();
        let mut all = vec![file_name.as_str()];
        all.extend_from_slice(needles);
        assert_bad_input(&["model", "sweep", "--actuator", path_str(file)], &all);
    };

    sweep(&d.join("missing.toml"), &["cannot read actuator file"]);

    let malformed = d.join("malformed.toml");
    std::fs::write(&malformed, "[geometry\ninner_radius_mm = 6.35\n").unwrap();
    sweep(&malformed, &["line 1, column "]);

    let wrong_type = variant(d, "wrong-type.toml", "wall_mm = 2.0", "wall_mm = \"two\"");
    sweep(&wrong_type, &["line 6, column 11", "geometry.wall_mm"]);

    sweep(
        &variant(d, "negative-wall.toml", "wall_mm = 2.0", "wall_mm = -1"),
        &["geometry.wall_mm must be a positive finite number, got -1"],
    );
    sweep(
        &variant(d, "nan-wall.toml", "wall_mm = 2.0", "wall_mm = nan"),
        &["geometry.wall_mm", "NaN"],
    );
    sweep(
        &variant(d, "angle.toml", "angle_deg = -3.0", "angle_deg = 120"),
        &["fibers[1].angle_deg must lie in [-90, 90], got 120"],
    );
    sweep(
        &variant(d, "no-fibers.toml", "[[fibers]]\nangle_deg = -3.0", ""),
        &["fibers: at least one fiber family is required"],
    );
    sweep(
        &variant(d, "material.toml", "\"neo-hookean\"", "\"rubber\""),
        &[
            "material.model",
            "\"rubber\"",
            "neo-hookean, gent, mooney-rivlin",
        ],
    );
    sweep(
        &variant(
            d,
            "tube.toml",
            "shear_modulus_kpa = 240.0",
            "shear_modulus_kpa = 240.0\n[tube]\ninner_radius_mm = 8",
        ),
        &["tube.inner_radius_mm (8) is smaller than the segment's outer radius"],
    );

    let good = config("paper-alpha-m3.toml");
    let good = path_str(&good);
    assert_bad_input(
        &["model", "sweep", "--actuator", good, "--max-kpa", "-1"],
        &["--max-kpa", "-1"],
    );
    assert_bad_input(
        &["model", "sweep", "--actuator", good, "--max-kpa", "inf"],
        &["--max-kpa"],
    );
    assert_bad_input(
        &["model", "sweep", "--actuator", good, "--steps", "0"],
        &["--steps"],
    );
    assert_bad_input(
        &["model", "sweep", "--actuator", good, "--steps", "10001"],
        &["--steps"],
    );
    assert_bad_input(&["model", "sweep"], &["--actuator"]);
    assert_bad_input(
        &["model", "sweep", "--actuator", good, "--no-such-flag"],
        &["--no-such-flag"],
    );
}

#[test]
fn a_bad_font_setting_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let not_a_font = config("paper-alpha-m3.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(["model", "fig2a", "--out", path_str(&dir.path().join("f"))])
        .env("SOFTWORM_FONT", &not_a_font)
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("SOFTWORM_FONT") && stderr.contains("not a TrueType"),
        "{stderr}"
    );
    // It failed before writing anything.
    assert!(!dir.path().join("f").exists());
}

#[test]
fn every_shipped_actuator_sweeps() {
    let dir = std::fs::read_dir(config("")).unwrap();
    let mut seen = 0;
    for entry in dir {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let first = std::fs::read_to_string(&path)
            .unwrap()
            .lines()
            .next()
            .unwrap_or("")
            .to_owned();
        assert!(
            first.starts_with("# "),
            "{} starts with a comment saying what it is",
            path.display()
        );
        let out = wormctl(&[
            "model",
            "sweep",
            "--actuator",
            path_str(&path),
            "--steps",
            "3",
        ]);
        assert!(
            out.status.success(),
            "{}: {}",
            path.display(),
            text(&out.stderr)
        );
        assert_eq!(text(&out.stderr), "", "{}", path.display());
        seen += 1;
    }
    // The paper's five characterisation actuators, the anchor example and the worm's four
    // segments.
    assert!(seen >= 10, "only {seen} actuator files found");
}

/// A rig-data folder whose samples come from the model with `mu_scale` times the declared
/// shear modulus, a 0 -> 60 -> 0 kPa ramp at 10 Hz, and a deterministic +-1e-4 "camera"
/// wobble on the stretches.
fn synthetic_rig_data(dir: &Path, actuator: &str, mu_scale: f64) -> PathBuf {
    use softworm_formats::{RigSample, SamplesCsvWriter, parse_actuator};
    let folder = dir.join(format!("rig-{mu_scale}"));
    std::fs::create_dir_all(&folder).unwrap();
    let toml = std::fs::read_to_string(config(actuator)).unwrap();
    std::fs::write(folder.join("actuator.toml"), &toml).unwrap();
    let declared = parse_actuator(&toml).unwrap().params;
    let mu = declared.get(FitParameter::ShearModulusPa);
    let params = declared.with(FitParameter::ShearModulusPa, mu * mu_scale);
    let act = Actuator::new(params, Numerics::default()).unwrap();
    let mut w = SamplesCsvWriter::new(Vec::new()).unwrap();
    for i in 0..=120u32 {
        let p = 60e3 * f64::from(if i <= 60 { i } else { 120 - i }) / 60.0;
        let r = act.solve(p).unwrap();
        let wobble = 1e-4 * (f64::from(i) * 1.7).sin();
        w.write(&RigSample {
            time_s: f64::from(i) * 0.1,
            pressure_cmd_pa: p,
            pressure_pa: Some(p),
            axial_stretch: Some(r.axial_stretch + wobble),
            radial_stretch: (i % 7 != 0).then_some(r.radial_stretch - wobble),
            twist_rad_per_m: Some(r.twist_rad_per_m),
        })
        .unwrap();
    }
    std::fs::write(folder.join("samples.csv"), w.into_inner().unwrap()).unwrap();
    folder
}

#[test]
fn compare_measures_the_residual_of_the_nominal_model_against_rig_data() {
    let dir = tempfile::tempdir().unwrap();
    let summary = |folder: &Path| -> serde_json::Value {
        let json = folder.join("summary.json");
        let csv = folder.join("residuals.csv");
        let out = wormctl(&[
            "model",
            "compare",
            "--rig-data",
            path_str(folder),
            "--json",
            path_str(&json),
            "--csv",
            path_str(&csv),
        ]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(
            text(&out.stdout).contains("axial_stretch"),
            "{}",
            text(&out.stdout)
        );
        let rows = std::fs::read_to_string(&csv).unwrap().lines().count();
        assert_eq!(rows, 122, "header + one row per sample");
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    // Data from the declared actuator itself: the residual is the wobble (RMS 0.7e-4).
    let same = summary(&synthetic_rig_data(dir.path(), "paper-alpha-m3.toml", 1.0));
    assert_eq!(same["samples"], 121);
    let rms_same = same["rms"]["axial_stretch"].as_f64().unwrap();
    assert!(rms_same > 5e-5 && rms_same < 1e-4, "{same}");
    assert!(
        same["rms"]["twist_rad_per_m"].as_f64().unwrap() < 1e-9,
        "{same}"
    );
    // The gaps in radial_stretch are left out, not counted as zeros.
    assert!(same["max_abs"]["radial_stretch"].as_f64().unwrap() <= 1.0001e-4);

    // A 25 % stiffer elastomer than declared: a systematic residual far above the wobble,
    // with the sign of an actuator that stretches less than the model says.
    let stiff = summary(&synthetic_rig_data(dir.path(), "paper-alpha-m3.toml", 1.25));
    let rms_stiff = stiff["rms"]["axial_stretch"].as_f64().unwrap();
    assert!(rms_stiff > 20.0 * rms_same, "{stiff}");
    assert!(
        stiff["bias"]["axial_stretch"].as_f64().unwrap() < 0.0,
        "{stiff}"
    );
}

#[test]
fn compare_refuses_bad_rig_data_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let folder = synthetic_rig_data(dir.path(), "paper-alpha-m3.toml", 1.0);
    let samples = folder.join("samples.csv");
    let mut text_csv = std::fs::read_to_string(&samples).unwrap();
    text_csv.push_str("99,10,10,abc,1,0\n");
    std::fs::write(&samples, text_csv).unwrap();
    let out = wormctl(&["model", "compare", "--rig-data", path_str(&folder)]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains("line 123") && err.contains("axial_stretch"),
        "{err}"
    );

    let out = wormctl(&[
        "model",
        "compare",
        "--rig-data",
        path_str(&dir.path().join("none")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("actuator.toml"),
        "{}",
        text(&out.stderr)
    );
}

/// The worm's rear anchor (plugged ends) in the 13 mm tube, as a file.
fn plugged_anchor_in_tube(dir: &Path) -> PathBuf {
    let base = std::fs::read_to_string(config("worm-rear-anchor.toml")).unwrap();
    assert!(
        base.contains("kind = \"plugged\""),
        "the worm's anchor is plugged"
    );
    let path = dir.join("anchor-in-tube.toml");
    std::fs::write(&path, format!("{base}\n[tube]\ninner_radius_mm = 6.5\n")).unwrap();
    path
}

#[test]
fn sweep_of_a_plugged_anchor_reports_first_contact_contact_columns_and_the_profile() {
    let dir = tempfile::tempdir().unwrap();
    let file = plugged_anchor_in_tube(dir.path());
    let (csv, prof) = (dir.path().join("a.csv"), dir.path().join("p.csv"));
    let out = wormctl(&[
        "model",
        "sweep",
        "--actuator",
        path_str(&file),
        "--max-kpa",
        "120",
        "--steps",
        "12",
        "--csv",
        path_str(&csv),
        "--profile",
        path_str(&prof),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("N [N]") && stdout.contains("contact [mm]"),
        "{stdout}"
    );
    assert!(
        stdout.contains("first contact with the tube at 91."),
        "{stdout}"
    );

    let body = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = body.lines().next().unwrap().split(',').collect();
    assert_eq!(header.last(), Some(&"first_contact_kpa"));
    for col in [
        "contact_length_mm",
        "contact_force_n",
        "contact_pressure_kpa",
    ] {
        assert!(header.contains(&col), "{col}");
    }
    let rows = read_sweep_csv(&body).unwrap();
    assert_eq!(rows.len(), 13);
    let cell = |line: &str, col: &str| -> f64 {
        let i = header.iter().position(|h| *h == col).unwrap();
        line.split(',').nth(i).unwrap().parse().unwrap()
    };
    let lines: Vec<&str> = body.lines().skip(1).collect();
    // The 3D FE: first contact 91.2 kPa, 8.68 N at 120 kPa, nothing at 90 kPa.
    assert!((cell(lines[12], "first_contact_kpa") - 91.2).abs() < 3.0);
    assert!((cell(lines[12], "contact_force_n") - 8.68).abs() < 0.2 * 8.68);
    assert_eq!(cell(lines[9], "contact_force_n"), 0.0);
    assert!(cell(lines[12], "contact_length_mm") > 4.0);

    // The profile: every node at every pressure; the plugs never move radially.
    let p = std::fs::read_to_string(&prof).unwrap();
    let mut it = p.lines();
    assert_eq!(
        it.next(),
        Some("pressure_kpa,reference_z_mm,z_mm,outer_diameter_mm,contact_pressure_kpa")
    );
    let pts: Vec<Vec<f64>> = it
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    let nodes = Numerics::default().segment_elements + 1;
    assert_eq!(pts.len(), 13 * nodes);
    for at_p in pts.chunks(nodes) {
        assert!((at_p[0][3] - 8.0).abs() < 1e-9 && (at_p[nodes - 1][3] - 8.0).abs() < 1e-9);
        assert_eq!(at_p[0][1], 0.0);
        assert!((at_p[nodes - 1][1] - 25.0).abs() < 1e-9);
    }
    let last = &pts[12 * nodes..];
    assert!(
        last.iter().any(|q| q[4] > 0.0),
        "contact pressure somewhere at 120 kPa"
    );
    assert!(
        last.iter().all(|q| q[3] <= 13.0 + 1e-9),
        "never through the tube"
    );
}

#[test]
fn design_answers_how_long_an_anchor_must_be() {
    let anchor = config("worm-rear-anchor.toml");
    let out = wormctl(&[
        "model",
        "design",
        "--actuator",
        path_str(&anchor),
        "--hold-n",
        "3.21",
        "--pressure-kpa",
        "100",
        "--tube-mm",
        "13",
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    let mm: f64 = stdout
        .split("at least ")
        .nth(1)
        .and_then(|s| s.split(" mm").next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    // Longer than the 25 mm anchor (which needs 119 kPa), and it does hold.
    assert!(mm > 25.0 && mm < 60.0, "{stdout}");
    assert!(stdout.contains("plugged ends"), "{stdout}");
    // No tube to grip: said so.
    assert_bad_input(
        &[
            "model",
            "design",
            "--actuator",
            path_str(&anchor),
            "--hold-n",
            "3.21",
        ],
        &["no [tube]", "--tube-mm"],
    );
}

#[test]
fn model_grip_gives_the_anchors_holding_force_and_the_plans_pressure() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("grip.json");
    let json_s = json.to_str().unwrap();
    // The crawl's push (the extender's end-cap force, 3.22 N with the insertion's margin):
    // the default plan anchors at 119.1 kPa for it (`sim tube-run`'s plan line).
    let o = wormctl(&[
        "model",
        "grip",
        "--pressure-kpa",
        "100,130",
        "--hold-n",
        "3.224",
        "--json",
        json_s,
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let onset = v["contact_onset_kpa"].as_f64().unwrap();
    assert!((onset - 91.1).abs() < 0.5, "{onset}");
    let hold = v["hold"]["pressure_kpa"].as_f64().unwrap();
    assert!((hold - 119.1).abs() < 0.3, "{hold}");
    let rows = v["rows"].as_array().unwrap();
    let f = |i: usize| rows[i]["holding_force_n"].as_f64().unwrap();
    // More pressure presses harder; 0.6 of the normal force.
    assert!(f(1) > f(0) && f(0) > 0.0);
    let n0 = rows[0]["normal_force_n"].as_f64().unwrap();
    assert!((f(0) - 0.6 * n0).abs() < 1e-9);
    // A load beyond the limit: no result (exit 4), nothing written; a NaN pressure, no
    // tube: bad input (exit 2), one clear line.
    std::fs::remove_file(&json).unwrap();
    let o = wormctl(&["model", "grip", "--hold-n", "500", "--json", json_s]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o.stderr));
    assert!(!json.exists());
    assert!(
        text(&o.stderr).contains("cannot hold 500 N"),
        "{}",
        text(&o.stderr)
    );
    let o = wormctl(&["model", "grip", "--pressure-kpa", "nan"]);
    assert_eq!(o.status.code(), Some(2));
    let free = config("paper-alpha-30.toml");
    let o = wormctl(&["model", "grip", "--actuator", free.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--tube-mm"), "{}", text(&o.stderr));
}
