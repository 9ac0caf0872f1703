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

// ---- Issue 18: MCAP recordings given to `recover` and `calibrate` ----

/// Fixed memory of a wormctl run before it holds any recording (the binary, its
/// libraries, the allocator's arenas, the output writer's buffers), in KiB: measured about
/// 10 MiB for `recover` on a tiny file, with room for the allocator's slack.
const BASE_RSS_KIB: u64 = 32 * 1024;
/// Peak memory may be at most this many times what is held, over the base: the input
/// once, the kept values (calibrate) and one record at a time of a chunk decoded as a
/// stream, never the decoded chunk or anything per message. 1.5 leaves room for the
/// allocator's rounding and a growing series' spare capacity; collecting the messages
/// costs about 100 bytes each, which the tests' millions of messages would far exceed.
const RSS_FACTOR: f64 = 1.5;
/// The zstd window a chunk's stream may need (softworm_record's cap: 32 MiB), in KiB.
const ZSTD_WINDOW_KIB: u64 = 32 * 1024;

/// [`wormctl`], also giving its peak resident memory (KiB). Measured in a helper process
/// (this test binary again, running [`peak_helper`]) whose only child is wormctl: a child's
/// peak counts the memory of the process it was spawned from, and getrusage's
/// RUSAGE_CHILDREN here would mix in the other tests' children.
fn wormctl_peak(dir: &Path, args: &[String]) -> (Run, u64) {
    let report = dir.join(".peak.json");
    let helper = Command::new(std::env::current_exe().unwrap())
        .args(["--ignored", "--exact", "peak_helper", "--test-threads=1"])
        .env("HOSTILE_PEAK_DIR", dir)
        .env("HOSTILE_PEAK_ARGS", args.join("\u{1f}"))
        .env("HOSTILE_PEAK_REPORT", &report)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        helper.status.success(),
        "{args:?}: the helper failed: {}",
        String::from_utf8_lossy(&helper.stdout)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    std::fs::remove_file(&report).unwrap();
    (
        Run {
            code: v["code"].as_i64().unwrap() as i32,
            stdout: v["stdout"].as_str().unwrap().to_string(),
            stderr: v["stderr"].as_str().unwrap().to_string(),
        },
        v["peak_kib"].as_u64().unwrap(),
    )
}

/// The helper of [`wormctl_peak`]: runs wormctl with the checks of [`wormctl`] and writes
/// the outcome and the peak of its one child.
#[test]
#[ignore = "the helper process of wormctl_peak; run by it"]
fn peak_helper() {
    let (Ok(dir), Ok(args), Ok(report)) = (
        std::env::var("HOSTILE_PEAK_DIR"),
        std::env::var("HOSTILE_PEAK_ARGS"),
        std::env::var("HOSTILE_PEAK_REPORT"),
    ) else {
        return;
    };
    let args: Vec<String> = args.split('\u{1f}').map(str::to_string).collect();
    let r = wormctl(Path::new(&dir), &args);
    let usage =
        nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN).unwrap();
    let v = serde_json::json!({
        "code": r.code,
        "stdout": r.stdout,
        "stderr": r.stderr,
        // Linux gives ru_maxrss in KiB.
        "peak_kib": usage.max_rss(),
    });
    std::fs::write(report, v.to_string()).unwrap();
}

/// MCAP records written by hand, so a test can say exactly what each one claims.
mod craft {
    pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

    pub fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![op];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }
    fn text(b: &mut Vec<u8>, s: &str) {
        b.extend_from_slice(&(s.len() as u32).to_le_bytes());
        b.extend_from_slice(s.as_bytes());
    }
    fn map(b: &mut Vec<u8>, kv: &[(&str, &str)]) {
        let mut m = Vec::new();
        for (k, v) in kv {
            text(&mut m, k);
            text(&mut m, v);
        }
        b.extend_from_slice(&(m.len() as u32).to_le_bytes());
        b.extend_from_slice(&m);
    }
    pub fn header() -> Vec<u8> {
        let mut b = Vec::new();
        text(&mut b, "ros2");
        text(&mut b, "hostile test");
        let mut r = MAGIC.to_vec();
        r.extend(record(0x01, &b));
        r
    }
    pub fn schema(id: u16, name: &str) -> Vec<u8> {
        let mut b = id.to_le_bytes().to_vec();
        text(&mut b, name);
        text(&mut b, "ros2msg");
        let data = b"float64 data";
        b.extend_from_slice(&(data.len() as u32).to_le_bytes());
        b.extend_from_slice(data);
        record(0x03, &b)
    }
    pub fn channel(id: u16, schema: u16, topic: &str) -> Vec<u8> {
        let mut b = id.to_le_bytes().to_vec();
        b.extend_from_slice(&schema.to_le_bytes());
        text(&mut b, topic);
        text(&mut b, "cdr");
        map(&mut b, &[]);
        record(0x04, &b)
    }
    pub fn message(channel: u16, seq: u32, t_ns: u64, data: &[u8]) -> Vec<u8> {
        let mut b = channel.to_le_bytes().to_vec();
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&t_ns.to_le_bytes());
        b.extend_from_slice(&t_ns.to_le_bytes());
        b.extend_from_slice(data);
        record(0x05, &b)
    }
    pub fn metadata(name: &str, kv: &[(&str, &str)]) -> Vec<u8> {
        let mut b = Vec::new();
        text(&mut b, name);
        map(&mut b, kv);
        record(0x0C, &b)
    }
    /// A zstd chunk of `raw` records, claiming `claimed` bytes uncompressed.
    pub fn chunk(raw: &[u8], claimed: u64) -> Vec<u8> {
        let data = zstd::bulk::compress(raw, 3).unwrap();
        let mut b = 0u64.to_le_bytes().to_vec();
        b.extend_from_slice(&u64::MAX.to_le_bytes());
        b.extend_from_slice(&claimed.to_le_bytes());
        b.extend_from_slice(&crc32fast::hash(raw).to_le_bytes());
        text(&mut b, "zstd");
        b.extend_from_slice(&(data.len() as u64).to_le_bytes());
        b.extend_from_slice(&data);
        record(0x06, &b)
    }
    /// Data end, a footer without a summary, the closing magic.
    pub fn end() -> Vec<u8> {
        let mut r = record(0x0F, &0u32.to_le_bytes());
        r.extend(record(0x02, &[0u8; 20]));
        r.extend_from_slice(MAGIC);
        r
    }
    /// `n` message records a millisecond apart from 1 s (as a tracker's frames).
    pub fn frames(channel: u16, payload: &[u8], n: usize) -> Vec<u8> {
        let mut raw = Vec::with_capacity(n * (31 + payload.len()));
        for k in 0..n {
            raw.extend(message(
                channel,
                k as u32,
                1_000_000_000 + k as u64 * 1_000_000,
                payload,
            ));
        }
        raw
    }
    /// `n` copies of one message record (same stamp: the test is about their number).
    pub fn repeated(channel: u16, payload: &[u8], n: usize) -> Vec<u8> {
        message(channel, 0, 1_000_000_000, payload).repeat(n)
    }
}

/// The count in the report's first line.
fn recovered_count(stdout: &str) -> u64 {
    stdout
        .lines()
        .find_map(|l| l.strip_prefix("messages recovered: "))
        .and_then(|l| l.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no message count in {stdout}"))
}

#[test]
fn a_chunk_of_a_million_tiny_messages_costs_its_bytes_not_per_message() {
    let d = scratch();
    let n = 1_000_000;
    let raw = craft::repeated(1, &[], n);
    let mut file = craft::header();
    file.extend(craft::schema(1, "std_msgs/msg/Float64"));
    file.extend(craft::channel(1, 1, "/softworm/x/tiny"));
    file.extend(craft::chunk(&raw, raw.len() as u64));
    file.extend(craft::end());
    assert!(file.len() < 200_000, "a small file: {} bytes", file.len());
    std::fs::write(d.path().join("bomb.mcap"), &file).unwrap();
    let (r, peak_kib) = wormctl_peak(d.path(), &s(&["recover", "bomb.mcap", "o.mcap"]));
    println!(
        "recover, {n} messages in {} file bytes ({} decoded): peak {peak_kib} KiB",
        file.len(),
        raw.len()
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(recovered_count(&r.stdout), n as u64, "{}", r.stdout);
    let bound = BASE_RSS_KIB + ZSTD_WINDOW_KIB + (RSS_FACTOR * file.len() as f64 / 1024.0) as u64;
    assert!(
        peak_kib < bound,
        "peak {peak_kib} KiB for {} decoded bytes, above {bound} KiB",
        raw.len()
    );
}

#[test]
fn a_chunk_claiming_a_huge_size_is_refused_and_nothing_recoverable_is_no_result() {
    let d = scratch();
    let raw = craft::repeated(1, &[], 10);
    for claimed in [1u64 << 40, 900 << 20, raw.len() as u64 + 1] {
        let mut file = craft::header();
        file.extend(craft::schema(1, "std_msgs/msg/Float64"));
        file.extend(craft::channel(1, 1, "/softworm/x/tiny"));
        file.extend(craft::chunk(&raw, claimed));
        file.extend(craft::end());
        std::fs::write(d.path().join("lie.mcap"), &file).unwrap();
        std::fs::write(d.path().join("o.mcap"), SENTINEL).unwrap();
        let (r, peak_kib) = wormctl_peak(d.path(), &s(&["recover", "lie.mcap", "o.mcap"]));
        assert_eq!(r.code, 4, "claimed {claimed}: {}{}", r.stdout, r.stderr);
        assert!(r.stderr.contains("no complete message"), "{}", r.stderr);
        assert!(
            peak_kib < BASE_RSS_KIB,
            "claimed {claimed}: peak {peak_kib} KiB"
        );
        assert_eq!(
            std::fs::read_to_string(d.path().join("o.mcap")).unwrap(),
            SENTINEL
        );
    }
    // The magic alone, and garbage after it: nothing, so no file.
    for tail in [&b""[..], &[0x55; 4096][..]] {
        let mut file = craft::MAGIC.to_vec();
        file.extend_from_slice(tail);
        std::fs::write(d.path().join("empty.mcap"), &file).unwrap();
        let r = run_with_outputs(
            d.path(),
            &s(&["recover", "empty.mcap", "o.mcap"]),
            &["o.mcap"],
        );
        assert_eq!(r.code, 4, "{}", r.stderr);
    }
}

#[test]
fn a_huge_file_that_is_not_mcap_is_refused_before_it_is_read() {
    let d = scratch();
    // Sparse: 3 GiB that take no disk, and would take 3 GiB of memory if read whole.
    let f = std::fs::File::create(d.path().join("big.mcap")).unwrap();
    f.set_len(3 << 30).unwrap();
    drop(f);
    for args in [
        s(&["recover", "big.mcap", "o.mcap"]),
        s(&["calibrate", "big.mcap", "--actuator", "a.toml"]),
    ] {
        let (r, peak_kib) = wormctl_peak(d.path(), &args);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("MCAP"), "{}", r.stderr);
        assert!(peak_kib < BASE_RSS_KIB, "{args:?}: peak {peak_kib} KiB");
        assert!(!d.path().join("o.mcap").exists());
    } // An MCAP start on 3 GiB: calibrate refuses it by its size, before reading on.
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(d.path().join("big.mcap"))
        .unwrap();
    std::io::Write::write_all(&mut f, craft::MAGIC).unwrap();
    drop(f);
    let (r, peak_kib) = wormctl_peak(
        d.path(),
        &s(&["calibrate", "big.mcap", "--actuator", "a.toml"]),
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("limit of 1024 MiB"), "{}", r.stderr);
    assert!(peak_kib < BASE_RSS_KIB, "peak {peak_kib} KiB");
}

#[test]
fn calibrate_stops_decoding_at_the_frame_limit() {
    let d = scratch();
    // 1 M tracker frames (twice the limit) of one geometry topic in one small chunk.
    let n = 1_000_000;
    let mut payload = vec![0, 1, 0, 0];
    payload.extend_from_slice(&1.0f64.to_le_bytes());
    let raw = craft::frames(1, &payload, n);
    let mut file = craft::header();
    file.extend(craft::metadata(
        "softworm.run",
        &[("segments", "rear anchor")],
    ));
    file.extend(craft::schema(1, "std_msgs/msg/Float64"));
    file.extend(craft::channel(1, 1, "/softworm/rear_anchor/axial_stretch"));
    // A set-point before the frames, so that nothing but the frames' number is wrong.
    file.extend(craft::channel(2, 1, "/softworm/rear_anchor/setpoint"));
    file.extend(craft::message(2, 0, 1, &payload));
    file.extend(craft::chunk(&raw, raw.len() as u64));
    file.extend(craft::end());
    std::fs::write(d.path().join("frames.mcap"), &file).unwrap();
    let (r, peak_kib) = wormctl_peak(
        d.path(),
        &s(&[
            "calibrate",
            "frames.mcap",
            "--segment",
            "rear anchor",
            "--actuator",
            "a.toml",
        ]),
    );
    println!(
        "calibrate, {n} frames in {} file bytes ({} decoded): peak {peak_kib} KiB",
        file.len(),
        raw.len()
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("more than 500000 tracker frames"),
        "{}",
        r.stderr
    );
    // The frames up to the limit (16 bytes each, doubled while growing).
    let kept = 2 * 16 * 500_000;
    let bound =
        BASE_RSS_KIB + ZSTD_WINDOW_KIB + (RSS_FACTOR * (file.len() + kept) as f64 / 1024.0) as u64;
    assert!(
        peak_kib < bound,
        "peak {peak_kib} KiB for {} decoded bytes, above {bound} KiB",
        raw.len()
    );
}

/// A section of a recording: what it is, its byte range, the messages it holds.
type Section = (String, usize, usize, u64);

/// A real recording (`sim tube-run --mcap`) with its sections and its message count.
fn real_recording(dir: &Path) -> (Vec<u8>, Vec<Section>, u64) {
    let r = wormctl(
        dir,
        &s(&["sim", "tube-run", "--quiet", "--mcap", "run.mcap"]),
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let total = summary.stats.as_ref().unwrap().message_count;
    let mut sections = Vec::new();
    let header_end = 8 + 9 + u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    sections.push(("header".to_string(), 8, header_end, 0));
    let n = summary.chunk_indexes.len();
    for (k, c) in summary.chunk_indexes.iter().enumerate() {
        // Every chunk for a short file; first, middle and last of a long one (seconds).
        if n > 6 && ![0, 1, n / 2, n - 1].contains(&k) {
            continue;
        }
        let count = summary.stream_chunk(&bytes, c).unwrap().count() as u64;
        let start = c.chunk_start_offset as usize;
        sections.push((
            format!("chunk {k}"),
            start,
            start + c.chunk_length as usize,
            count,
        ));
        if c.message_index_length > 0 {
            let mi = start + c.chunk_length as usize;
            sections.push((
                format!("message indexes of chunk {k}"),
                mi,
                mi + c.message_index_length as usize,
                0,
            ));
        }
    }
    let footer = bytes.len() - 8 - 29;
    let summary_start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap());
    sections.push(("summary".into(), summary_start as usize, footer, 0));
    sections.push(("footer".into(), footer, bytes.len() - 8, 0));
    (bytes, sections, total)
}

#[test]
fn a_bit_flip_in_any_section_of_a_recording_costs_at_most_its_chunk() {
    let d = scratch();
    let (bytes, sections, total) = real_recording(d.path());
    for (what, start, end, count) in &sections {
        // Deterministic: the middle byte of the section, and one a quarter in.
        for at in [(start + end) / 2, start + (end - start) / 4] {
            let mut damaged = bytes.clone();
            damaged[at] ^= 0x10;
            std::fs::write(d.path().join("flip.mcap"), &damaged).unwrap();
            let r = wormctl(d.path(), &s(&["recover", "flip.mcap", "o.mcap"]));
            assert_eq!(r.code, 0, "{what} at {at}: {}", r.stderr);
            let kept = recovered_count(&r.stdout);
            println!("flip in {what} at {at}: kept {kept} of {total}");
            assert!(
                kept >= total - count && kept <= total,
                "a flip in {what} (byte {at}) kept {kept} of {total} messages (the chunk holds {count}): {}",
                r.stdout
            );
            let back = std::fs::read(d.path().join("o.mcap")).unwrap();
            let stats = mcap::Summary::read(&back).unwrap().unwrap().stats.unwrap();
            assert_eq!(stats.message_count, kept);
        }
    }
}

#[test]
fn calibrate_reads_a_recording_whose_first_chunk_is_damaged() {
    let d = scratch();
    let r = wormctl(
        d.path(),
        &s(&[
            "drive",
            "--transport",
            "sim",
            "--config",
            repo("config/worm-hidden-anchor.toml").to_str().unwrap(),
            "--protocol",
            "stepped",
            "--segment",
            "rear anchor",
            "--cycles",
            "3",
            "--hold-s",
            "1.5",
            "--no-realtime",
            "--mcap",
            "run.mcap",
        ]),
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let mut bytes = std::fs::read(d.path().join("run.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let c = &summary.chunk_indexes[0];
    let at = (c.chunk_start_offset + c.chunk_length / 2) as usize;
    bytes[at] ^= 0x10;
    std::fs::write(d.path().join("flip.mcap"), &bytes).unwrap();
    let r = wormctl(
        d.path(),
        &s(&[
            "calibrate",
            "flip.mcap",
            "--segment",
            "rear anchor",
            "--settle-s",
            "0.5",
            "--json",
            "c.json",
        ]),
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(d.path().join("c.json").exists());
    // The damage is reported, and only the damaged chunk's messages are missing: the
    // channels it declared come from the summary.
    let total = summary.stats.as_ref().unwrap().message_count;
    // Counted in the original (the drive recorder's first chunk may hold only the
    // declarations, and then every message must be kept).
    let original = std::fs::read(d.path().join("run.mcap")).unwrap();
    let in_chunk = summary
        .stream_chunk(&original, c)
        .unwrap()
        .filter(Result::is_ok)
        .count() as u64;
    let kept: u64 = r
        .stderr
        .split("recover` would: ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the damage is reported with what was kept: {}", r.stderr));
    assert!(r.stderr.contains("damaged"), "{}", r.stderr);
    assert!(
        kept >= total - in_chunk,
        "kept {kept} of {total} ({in_chunk} in the damaged chunk)"
    );
    println!("calibrate on a flipped first chunk: kept {kept} of {total} ({in_chunk} in it)");
}

#[test]
fn two_recordings_one_after_the_other_are_both_recovered() {
    let d = scratch();
    let (a, _, total_a) = real_recording(d.path());
    // The second: other messages under the same ids (ids clash), from a crafted file.
    let mut b = craft::header();
    b.extend(craft::schema(1, "std_msgs/msg/Float64"));
    b.extend(craft::channel(1, 1, "/second/recording"));
    let mut payload = vec![0, 1, 0, 0];
    payload.extend_from_slice(&2.0f64.to_le_bytes());
    let raw = craft::repeated(1, &payload, 1000);
    b.extend(craft::chunk(&raw, raw.len() as u64));
    b.extend(craft::end());
    let mut both = a.clone();
    both.extend_from_slice(&b);
    std::fs::write(d.path().join("both.mcap"), &both).unwrap();
    let r = wormctl(d.path(), &s(&["recover", "both.mcap", "o.mcap"]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(recovered_count(&r.stdout), total_a + 1000, "{}", r.stdout);
    assert!(r.stdout.contains("recordings in the input"), "{}", r.stdout);
    let back = std::fs::read(d.path().join("o.mcap")).unwrap();
    let mut second = 0;
    let mut first_topics = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&back).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/second/recording" {
            second += 1;
            assert_eq!(&m.data[4..], &2.0f64.to_le_bytes());
        } else {
            first_topics.insert(m.channel.topic.clone());
        }
    }
    assert_eq!(second, 1000);
    // The first recording's channel 1 kept its own topic.
    let orig: std::collections::BTreeSet<String> = mcap::MessageStream::new(&a)
        .unwrap()
        .map(|m| m.unwrap().channel.topic.clone())
        .collect();
    assert_eq!(first_topics, orig);
}

/// A small recording of one segment's tracker frames, its run record naming `segments`.
fn named_recording(segments: &str) -> Vec<u8> {
    let mut payload = vec![0, 1, 0, 0];
    payload.extend_from_slice(&1.0f64.to_le_bytes());
    let raw = craft::frames(1, &payload, 10);
    let mut file = craft::header();
    file.extend(craft::metadata("softworm.run", &[("segments", segments)]));
    file.extend(craft::schema(1, "std_msgs/msg/Float64"));
    file.extend(craft::channel(1, 1, "/softworm/rear_anchor/axial_stretch"));
    file.extend(craft::chunk(&raw, raw.len() as u64));
    file.extend(craft::end());
    file
}

#[test]
fn a_recording_naming_200000_segments_gives_one_short_error_line() {
    let d = scratch();
    // Before: the refusal listed every name, a 2.6 MB line.
    let names: Vec<String> = (0..200_000).map(|k| format!("segment-{k}")).collect();
    std::fs::write(
        d.path().join("many.mcap"),
        named_recording(&names.join(",")),
    )
    .unwrap();
    let r = wormctl(
        d.path(),
        &s(&[
            "calibrate",
            "many.mcap",
            "--segment",
            "nope",
            "--actuator",
            "a.toml",
        ]),
    );
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("more characters)"),
        "{}",
        &r.stderr[..200]
    );
    assert!(r.stderr.len() < 2_200, "{} bytes", r.stderr.len());
}

#[test]
fn calibrate_takes_a_segment_by_every_form_of_its_name() {
    let d = scratch();
    std::fs::write(d.path().join("one.mcap"), named_recording("rear anchor")).unwrap();
    // Before: `--segment "REAR ANCHOR"` (what set-pressure takes) was "not in" the recording.
    for form in ["rear anchor", "rear_anchor", "REAR ANCHOR", "Rear-Anchor"] {
        let r = wormctl(
            d.path(),
            &s(&[
                "calibrate",
                "one.mcap",
                "--segment",
                form,
                "--actuator",
                "a.toml",
            ]),
        );
        assert!(!r.stderr.contains("is not in"), "{form}: {}", r.stderr);
    }
}

#[test]
fn an_interrupted_run_leaves_the_old_file_and_no_temporary_one() {
    let d = scratch();
    // A run long enough to be interrupted while its recording streams into the hidden file.
    let worm = std::fs::read_to_string(repo("config/worm.toml")).unwrap();
    std::fs::write(
        d.path().join("worm.toml"),
        worm.replacen("trace_rate_hz = 50.0", "trace_rate_hz = 10000.0", 1),
    )
    .unwrap();
    std::os::unix::fs::symlink(repo("config/actuators"), d.path().join("actuators")).unwrap();
    std::fs::write(d.path().join("run.mcap"), SENTINEL).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_wormctl"))
        .args([
            "sim",
            "tube-run",
            "--quiet",
            "--config",
            "worm.toml",
            "--mcap",
            "run.mcap",
        ])
        .current_dir(d.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let hidden = |dir: &Path| {
        std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .any(|e| e.file_name().to_string_lossy().starts_with(".run.mcap"))
    };
    let t0 = Instant::now();
    while !hidden(d.path()) {
        assert!(t0.elapsed() < TIME_BOUND, "no temporary file appeared");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended too soon"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("error: interrupted"), "{stderr}");
    assert!(!hidden(d.path()), "the temporary file was left");
    assert_eq!(
        std::fs::read_to_string(d.path().join("run.mcap")).unwrap(),
        SENTINEL
    );
}
