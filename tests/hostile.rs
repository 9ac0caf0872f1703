//! Issue 11, "bad input loses nothing": the binaries run on generated hostile inputs.
//!
//! Every run must end within a time bound with a documented exit code (0 ok, 1 program
//! failure, 2 bad input, 3 run failed, 4 no result; never 101, never a signal), and a file
//! that already exists at every output path must be unchanged after a failing run (1, 2,
//! 4; a run that exits 3 completed and writes its outputs), with no temporary file left. A kill during a long write leaves the old file or the
//! complete new one, never a partial one.

use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Longest any one run may take (debug build, two busy cores).
const TIME_BOUND: Duration = Duration::from_secs(90);
/// What every output path holds before a run.
const SENTINEL: &str = "pre-existing file: must survive a failing run\n";

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

/// The outcome of one run.
#[derive(Debug)]
struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

/// Runs wormctl in `dir` and enforces the time bound and the documented exit codes.
fn wormctl(dir: &Path, args: &[String]) -> Run {
    let out_path = dir.join(".stdout");
    let err_path = dir.join(".stderr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(args)
        .current_dir(dir)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .expect("wormctl starts");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > TIME_BOUND {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?}: still running after {TIME_BOUND:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = std::fs::read_to_string(&out_path).unwrap_or_default();
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    let _ = std::fs::remove_file(&out_path);
    let _ = std::fs::remove_file(&err_path);
    let Some(code) = status.code() else {
        panic!("{args:?}: killed by a signal ({status:?}); stderr {stderr}");
    };
    assert!(
        matches!(code, 0..=4),
        "{args:?}: undocumented exit code {code}; stderr {stderr}"
    );
    if code != 0 {
        assert!(
            stderr.lines().any(|l| l.starts_with("error: ")),
            "{args:?}: exit {code} without an error line: {stderr}"
        );
    }
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    // Escape codes from an input never reach the terminal.
    assert!(
        !stderr.contains('\u{1b}') && !stdout.contains('\u{1b}'),
        "{args:?}: raw escape code printed"
    );
    Run {
        code,
        stdout,
        stderr,
    }
}

/// Puts the sentinel at every output path, runs, and checks the rules on the outputs.
fn run_with_outputs(dir: &Path, args: &[String], outputs: &[&str]) -> Run {
    for o in outputs {
        std::fs::write(dir.join(o), SENTINEL).unwrap();
    }
    let before = listing(dir);
    let r = wormctl(dir, args);
    // Exit 3 is a run that completed but faulted: it writes all its outputs, by design.
    if r.code != 0 && r.code != 3 {
        for o in outputs {
            assert_eq!(
                std::fs::read_to_string(dir.join(o)).unwrap(),
                SENTINEL,
                "{args:?} (exit {}) changed {o}: {}",
                r.code,
                r.stderr
            );
        }
        assert_eq!(listing(dir), before, "{args:?}: files appeared or vanished");
    } else {
        // A success writes every output completely: nothing empty, no header alone
        // standing for a result, no temporary file left.
        for o in outputs {
            let text = std::fs::read(dir.join(o)).unwrap();
            assert!(!text.is_empty(), "{args:?}: {o} empty");
        }
        assert_eq!(listing(dir), before, "{args:?}: temporary files left");
    }
    r
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != ".stdout" && n != ".stderr")
        .collect();
    v.sort();
    v
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// Numbers a hostile user types.
fn hostile_number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("1e308".to_string()),
        Just("1e-300".to_string()),
        Just("1e9".to_string()),
        Just("0.001".to_string()),
        Just("".to_string()),
        Just("x".to_string()),
        Just("1e".to_string()),
        Just("18446744073709551616".to_string()),
        (-1e6f64..1e6).prop_map(|x| format!("{x}")),
        (1e-12f64..1e3).prop_map(|x| format!("{x:e}")),
    ]
}

/// A scratch folder holding copies of the shipped inputs.
fn scratch() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::copy(
        repo("config/actuators/anchor-8mm.toml"),
        d.path().join("a.toml"),
    )
    .unwrap();
    std::fs::create_dir(d.path().join("rig")).unwrap();
    for f in ["actuator.toml", "samples.csv"] {
        std::fs::copy(
            repo("config/rig-data/example").join(f),
            d.path().join("rig").join(f),
        )
        .unwrap();
    }
    d
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 80, failure_persistence: None, ..ProptestConfig::default() })]

    /// `model design` and `model sweep` over hostile numbers in every numeric flag.
    #[test]
    fn model_flags(which in 0usize..6, value in hostile_number(), families in 1usize..=2) {
        let d = scratch();
        let args = match which {
            0 => s(&["model", "design", "--maximize", "abs-twist", "--families", &families.to_string(), "--step-deg", &value, "--csv", "o.csv"]),
            1 => s(&["model", "design", "--maximize", "twist", "--families", "1", "--step-deg", "5", "--pressure-kpa", &value, "--csv", "o.csv"]),
            2 => s(&["model", "design", "--maximize", "twist", "--families", "1", "--step-deg", "5", "--bound", &format!("twist>={value}"), "--csv", "o.csv"]),
            3 => s(&["model", "sweep", "--actuator", "a.toml", "--max-kpa", &value, "--csv", "o.csv", "--profile", "p.csv"]),
            4 => s(&["model", "sweep", "--actuator", "a.toml", "--steps", &value, "--csv", "o.csv", "--profile", "p.csv"]),
            _ => s(&["model", "design", "--actuator", "a.toml", "--hold-n", &value, "--pressure-kpa", "60", "--tube-mm", "13"]),
        };
        let outputs: &[&str] = match which { 3 | 4 => &["o.csv", "p.csv"], 5 => &[], _ => &["o.csv"] };
        let r = run_with_outputs(d.path(), &args, outputs);
        if r.code == 4 {
            prop_assert!(r.stderr.contains("no design meets the bounds"), "{}", r.stderr);
        }
    }

    /// `sim tube-run` over hostile numbers in its flags.
    #[test]
    fn sim_flags(which in 0usize..4, value in hostile_number()) {
        let d = scratch();
        let args = match which {
            0 => s(&["sim", "tube-run", "--quiet", "--hole-offset-deg", &value, "--json", "o.json"]),
            1 => s(&["sim", "tube-run", "--quiet", "--tube-diameter-mm", &value, "--json", "o.json"]),
            2 => s(&["sim", "tube-run", "--quiet", "--fault", &format!("leak:extender:{value}"), "--json", "o.json"]),
            _ => s(&["sim", "tube-run", "--quiet", "--seed", &value, "--json", "o.json"]),
        };
        run_with_outputs(d.path(), &args, &["o.json"]);
    }

    /// `worm.toml` with one value replaced by a hostile one: refused before anything runs
    /// (exit 2, outputs untouched), or a complete run.
    #[test]
    fn worm_config_values(line in 0usize..200, value in hostile_number()) {
        let d = scratch();
        let base = std::fs::read_to_string(repo("config/worm.toml")).unwrap();
        let base = base.replace("actuators/", &format!("{}/", repo("config/actuators").display()));
        let lines: Vec<&str> = base.lines().collect();
        let numeric: Vec<usize> = lines
            .iter()
            .enumerate()
            .filter(|(_, l)| {
                let l = l.trim_start();
                !l.starts_with('#') && l.contains(" = ") && !l.contains('"') && !l.contains("true") && !l.contains("false")
            })
            .map(|(i, _)| i)
            .collect();
        let i = numeric[line % numeric.len()];
        let key = lines[i].split(" = ").next().unwrap();
        let value = if value.is_empty() { "\"\"".to_string() } else { value };
        let mut changed: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        changed[i] = format!("{key} = {value}");
        std::fs::write(d.path().join("w.toml"), changed.join("\n")).unwrap();
        let args = s(&["sim", "tube-run", "--quiet", "--config", "w.toml", "--json", "o.json", "--csv", "o.csv"]);
        let r = run_with_outputs(d.path(), &args, &["o.json", "o.csv"]);
        if r.code == 2 {
            prop_assert!(r.stderr.contains("w.toml"), "names the file: {}", r.stderr);
            // A number in the message is rounded, not hundreds of digits.
            prop_assert!(!r.stderr.contains("0000000000000000000000"), "{}", r.stderr);
        }
    }

    /// `samples.csv` with one cell replaced by a hostile one.
    #[test]
    fn rig_data_cells(row in 1usize..40, col in 0usize..6, value in hostile_number()) {
        let d = scratch();
        let path = d.path().join("rig/samples.csv");
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let r = 1 + row % (lines.len() - 1);
        let mut cells: Vec<String> = lines[r].split(',').map(str::to_string).collect();
        cells[col] = value;
        lines[r] = cells.join(",");
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        let args = s(&["model", "compare", "--rig-data", "rig", "--csv", "o.csv", "--json", "o.json"]);
        let r = run_with_outputs(d.path(), &args, &["o.csv", "o.json"]);
        if r.code == 0 {
            let json = std::fs::read_to_string(d.path().join("o.json")).unwrap();
            prop_assert!(!json.contains("inf") && !json.contains("NaN"), "{json}");
        }
    }

    /// Output paths that collide with each other or with an input, or cannot be files.
    #[test]
    fn output_paths(kind in 0usize..6) {
        let d = scratch();
        let (args, outputs): (Vec<String>, Vec<&str>) = match kind {
            0 => (s(&["model", "sweep", "--actuator", "a.toml", "--csv", "o.csv", "--profile", "./o.csv"]), vec!["o.csv"]),
            1 => (s(&["model", "sweep", "--actuator", "a.toml", "--csv", "a.toml"]), vec![]),
            2 => (s(&["model", "compare", "--rig-data", "rig", "--csv", "rig/samples.csv"]), vec![]),
            3 => (s(&["model", "compare", "--rig-data", "rig", "--csv", "o.csv", "--json", "o.csv"]), vec!["o.csv"]),
            4 => (s(&["sim", "tube-run", "--quiet", "--json", "o.json", "--csv", "rig"]), vec!["o.json"]),
            _ => (s(&["model", "sweep", "--actuator", "a.toml", "--csv", "no/such/dir/o.csv"]), vec![]),
        };
        let before_inputs = (
            std::fs::read(d.path().join("a.toml")).unwrap(),
            std::fs::read(d.path().join("rig/samples.csv")).unwrap(),
        );
        let r = run_with_outputs(d.path(), &args, &outputs);
        prop_assert_eq!(r.code, 2, "{}", r.stderr);
        prop_assert_eq!(
            (
                std::fs::read(d.path().join("a.toml")).unwrap(),
                std::fs::read(d.path().join("rig/samples.csv")).unwrap(),
            ),
            before_inputs
        );
    }
}

#[test]
fn endless_and_oversized_inputs_are_refused_with_the_limit() {
    let d = scratch();
    let r = run_with_outputs(
        d.path(),
        &s(&[
            "model",
            "sweep",
            "--actuator",
            "/dev/zero",
            "--csv",
            "o.csv",
        ]),
        &["o.csv"],
    );
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("character device"), "{}", r.stderr);
    // A regular file past the cap (sparse, so nothing is written to disk).
    std::fs::File::create(d.path().join("big.toml"))
        .unwrap()
        .set_len(2 << 20)
        .unwrap();
    let r = run_with_outputs(
        d.path(),
        &s(&["model", "sweep", "--actuator", "big.toml", "--csv", "o.csv"]),
        &["o.csv"],
    );
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("limit of 1048576 bytes"), "{}", r.stderr);
    let r = run_with_outputs(
        d.path(),
        &s(&["sim", "tube-run", "--quiet", "--config", "/dev/zero"]),
        &[],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    let r = run_with_outputs(
        d.path(),
        &s(&["recover", "/dev/zero", "o.mcap"]),
        &["o.mcap"],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("not a regular file"), "{}", r.stderr);
    // The plot font from the environment is an input too.
    std::fs::write(d.path().join("o.png"), SENTINEL).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args(["model", "sweep", "--actuator", "a.toml", "--plot", "o.png"])
        .current_dir(d.path())
        .env("SOFTWORM_FONT", "/dev/zero")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("character device"));
    assert_eq!(
        std::fs::read_to_string(d.path().join("o.png")).unwrap(),
        SENTINEL
    );
}

#[test]
fn rig_data_over_the_row_limit_is_refused_with_the_limit() {
    let d = scratch();
    let mut text = String::from(
        "time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m\n",
    );
    for i in 0..=softworm_formats::limits::MAX_RIG_SAMPLES {
        text.push_str(&format!("{i},10,10,1,1,0\n"));
    }
    std::fs::write(d.path().join("rig/samples.csv"), text).unwrap();
    let r = run_with_outputs(
        d.path(),
        &s(&["model", "compare", "--rig-data", "rig", "--csv", "o.csv"]),
        &["o.csv"],
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("more than 500000 samples"),
        "{}",
        r.stderr
    );
}

#[test]
fn an_empty_search_exits_4_and_writes_nothing() {
    let d = scratch();
    let r = run_with_outputs(
        d.path(),
        &s(&[
            "model",
            "design",
            "--families",
            "1",
            "--maximize",
            "twist",
            "--bound",
            "twist>=1e6",
            "--csv",
            "o.csv",
        ]),
        &["o.csv"],
    );
    assert_eq!(r.code, 4, "{}", r.stderr);
    assert!(r.stderr.contains("no CSV written"), "{}", r.stderr);
    assert!(r.stdout.contains("0 meet the bounds"), "{}", r.stdout);
}

#[test]
fn pressures_below_vacuum_are_counted_and_kept_as_measured() {
    let d = scratch();
    let path = d.path().join("rig/samples.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut cells: Vec<String> = lines[3].split(',').map(str::to_string).collect();
    cells[2] = "-250".into();
    lines[3] = cells.join(",");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let r = run_with_outputs(
        d.path(),
        &s(&[
            "model",
            "compare",
            "--rig-data",
            "rig",
            "--csv",
            "o.csv",
            "--json",
            "o.json",
        ]),
        &["o.csv", "o.json"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("1 samples read below vacuum"),
        "{}",
        r.stderr
    );
    let csv = std::fs::read_to_string(d.path().join("o.csv")).unwrap();
    let row3: Vec<&str> = csv.lines().nth(3).unwrap().split(',').collect();
    assert_eq!(row3[1], "-250", "the measured value, not 0: {row3:?}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("o.json")).unwrap()).unwrap();
    assert_eq!(json["samples_below_vacuum"], 1);
}

#[test]
fn rig_link_never_replaces_what_it_did_not_make() {
    let d = scratch();
    std::fs::write(d.path().join("port"), SENTINEL).unwrap();
    let r = wormctl(d.path(), &s(&["rig", "--link", "port"]));
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("not a rig's pty link"), "{}", r.stderr);
    assert_eq!(
        std::fs::read_to_string(d.path().join("port")).unwrap(),
        SENTINEL
    );
}

/// SIGKILL at many moments of a long write: the destination holds the old file or the
/// complete new one, never a part.
#[test]
fn a_killed_write_leaves_the_old_file_or_the_whole_new_one() {
    let d = scratch();
    let args = s(&[
        "model",
        "sweep",
        "--actuator",
        "a.toml",
        "--max-kpa",
        "60",
        "--steps",
        "4000",
        "--profile",
        "p.csv",
    ]);
    // The complete output, and how long it takes.
    let t0 = Instant::now();
    let r = wormctl(d.path(), &args);
    let full_run = t0.elapsed();
    assert_eq!(r.code, 0, "{}", r.stderr);
    let complete = std::fs::read(d.path().join("p.csv")).unwrap();
    assert!(
        complete.len() > 100_000,
        "a long write: {} bytes",
        complete.len()
    );
    let (mut old, mut new) = (0, 0);
    for k in 1..=12u32 {
        std::fs::write(d.path().join("p.csv"), SENTINEL).unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_wormctl"))
            .args(&args)
            .current_dir(d.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Spread over the run, denser near its end where the file is written.
        let frac = 0.5 + 0.55 * f64::from(k) / 12.0;
        std::thread::sleep(full_run.mul_f64(frac));
        let _ = child.kill();
        let _ = child.wait();
        let now = std::fs::read(d.path().join("p.csv")).unwrap();
        if now == SENTINEL.as_bytes() {
            old += 1;
        } else {
            assert!(
                now == complete,
                "kill {k}: a partial file of {} bytes",
                now.len()
            );
            new += 1;
        }
    }
    assert_eq!(old + new, 12);
    println!("killed 12 times: {old} old, {new} complete new");
}

#[test]
fn a_comparison_with_nothing_to_compare_is_no_result() {
    let d = scratch();
    std::fs::write(
        d.path().join("rig/samples.csv"),
        "time_s,pressure_cmd_kpa,pressure_kpa,axial_stretch,radial_stretch,twist_rad_per_m\n0,10,,,,\n1,20,,,,\n",
    )
    .unwrap();
    let r = run_with_outputs(
        d.path(),
        &s(&[
            "model",
            "compare",
            "--rig-data",
            "rig",
            "--csv",
            "o.csv",
            "--json",
            "o.json",
        ]),
        &["o.csv", "o.json"],
    );
    assert_eq!(r.code, 4, "{}", r.stderr);
    assert!(r.stderr.contains("nothing written"), "{}", r.stderr);
}

/// `calibrate` on a characterised rig with one cell of one row made hostile, in every
/// column: exit 0 or 2 (never 1: an answer that is not a number is bad input, refused
/// before anything is written), the pre-existing outputs untouched on 2, and on 0 every
/// output holds only finite numbers.
#[test]
fn calibrate_on_hostile_cells_exits_0_or_2_and_writes_only_finite_numbers() {
    let base = tempfile::tempdir().unwrap();
    let rig = base.path().join("rig");
    let o = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args([
            "sim",
            "characterize",
            "--segment",
            "extender",
            "--seed",
            "2",
        ])
        .arg("--config")
        .arg(repo("config/worm.toml"))
        .arg("--out")
        .arg(&rig)
        .output()
        .unwrap();
    assert!(o.status.success(), "{o:?}");
    let csv = std::fs::read_to_string(rig.join("samples.csv")).unwrap();
    let values = [
        "0", "-1", "nan", "inf", "-inf", "1e308", "1e-300", "1e9", "-1e9", "1e200", "", "x", "1e",
    ];
    let outputs = ["o.json", "o.md", "o.toml"];
    let args = s(&[
        "calibrate",
        "rig",
        "--json",
        "o.json",
        "--report",
        "o.md",
        "--out-actuator",
        "o.toml",
    ]);
    for col in 0..6 {
        for value in values {
            let d = tempfile::tempdir().unwrap();
            std::fs::create_dir(d.path().join("rig")).unwrap();
            std::fs::copy(
                rig.join("actuator.toml"),
                d.path().join("rig/actuator.toml"),
            )
            .unwrap();
            let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
            let mut cells: Vec<String> = lines[299].split(',').map(str::to_string).collect();
            cells[col] = value.to_string();
            lines[299] = cells.join(",");
            std::fs::write(d.path().join("rig/samples.csv"), lines.join("\n") + "\n").unwrap();
            let r = run_with_outputs(d.path(), &args, &outputs);
            assert!(
                matches!(r.code, 0 | 2),
                "column {col} = {value:?}: exit {}: {}",
                r.code,
                r.stderr
            );
            if r.code == 0 {
                let json = std::fs::read_to_string(d.path().join("o.json")).unwrap();
                assert!(
                    serde_json::from_str::<serde_json::Value>(&json).is_ok(),
                    "column {col} = {value:?}: {json}"
                );
                // No word of the Markdown or the actuator is a non-number.
                for o in ["o.md", "o.toml"] {
                    let text = std::fs::read_to_string(d.path().join(o)).unwrap();
                    assert!(
                        !text
                            .split(|c: char| !c.is_ascii_alphanumeric())
                            .any(|w| w.eq_ignore_ascii_case("inf") || w.eq_ignore_ascii_case("nan")),
                        "column {col} = {value:?}: {o}: {text}"
                    );
                }
            }
        }
    }
}
