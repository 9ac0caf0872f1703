//! Issue 18, "bad input, round two": every input read as what it claims to be, work sized by
//! a user's number bounded before it is allocated, no input overwritten by an output, and
//! messages that print names as they are, safely. Each test reproduces a case of the issue
//! as a hostile user would type it; on the code before the fix each one hung, ran out of
//! memory, overwrote an input or printed the wrong thing.
//!
//! Runs are bounded in time and their peak memory is read from the kernel (`wait4`):
//! refusing a protocol sized at 13 TB must cost what parsing the arguments costs.

#[path = "support/cli.rs"]
mod cli;

use cli::{Bounded, repo, wormctl_bounded};
use std::path::Path;
use std::time::Duration;

/// Longest one refusal may take (debug build, two busy cores): it reads a few files.
const BOUND: Duration = Duration::from_secs(60);

/// Peak memory of a run that refuses its input (KiB): the binary, its libraries and the
/// built-in model's tables come to about 15 MiB here; 200 MiB leaves room for a debug build
/// and says the refusal came before the work (the cases below asked for 1.2 GB to 13 TB).
const REFUSAL_PEAK_KIB: i64 = 200 << 10;

fn scratch() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    // The shipped config and its actuator files, to damage or point at.
    let config = repo("config");
    std::fs::create_dir(d.path().join("actuators")).unwrap();
    for e in std::fs::read_dir(config.join("actuators")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, d.path().join("actuators").join(p.file_name().unwrap())).unwrap();
    }
    std::fs::copy(config.join("worm.toml"), d.path().join("worm.toml")).unwrap();
    d
}

fn run(dir: &Path, args: &[&str]) -> Bounded {
    let r = wormctl_bounded(dir, args, BOUND);
    assert!(
        matches!(r.code, Some(0..=5)),
        "{args:?}: exit {:?}: {}",
        r.code,
        r.stderr
    );
    assert!(!r.stderr.contains("panicked"), "{args:?}: {}", r.stderr);
    // Nothing from an input reorders or hides text on the terminal.
    assert!(
        !r.stderr.contains('\u{202e}') && !r.stderr.contains('\u{1b}'),
        "{args:?}: {:?}",
        r.stderr
    );
    r
}

/// A refusal: exit 2, one error line saying `needle`, no temporary file left in `dir`.
fn refused(dir: &Path, args: &[&str], needle: &str) -> Bounded {
    let r = run(dir, args);
    assert_eq!(r.code, Some(2), "{args:?}: {}", r.stderr);
    assert!(
        r.stderr.contains(needle),
        "{args:?}: {:?} lacks {needle:?}",
        r.stderr
    );
    let hidden: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && n.contains(".tmp"))
        .collect();
    assert!(hidden.is_empty(), "{args:?}: left {hidden:?}");
    r
}

fn mkfifo(p: &Path) {
    let ok = std::process::Command::new("mkfifo")
        .arg(p)
        .status()
        .unwrap();
    assert!(ok.success(), "mkfifo {}", p.display());
}

#[test]
fn a_fifo_is_refused_at_once_by_every_reader() {
    let d = scratch();
    let dir = d.path();
    mkfifo(&dir.join("f"));
    // A rig-data folder whose samples are a FIFO, and a recording that is one.
    std::fs::create_dir(dir.join("rig")).unwrap();
    std::fs::copy(
        repo("config/rig-data/example/actuator.toml"),
        dir.join("rig/actuator.toml"),
    )
    .unwrap();
    mkfifo(&dir.join("rig/samples.csv"));
    mkfifo(&dir.join("f.mcap"));
    // A worm.toml naming a FIFO as an actuator file.
    let worm = std::fs::read_to_string(dir.join("worm.toml")).unwrap();
    std::fs::write(
        dir.join("fifo-worm.toml"),
        worm.replacen("actuators/worm-twister.toml", "f", 1),
    )
    .unwrap();
    let cases: [&[&str]; 9] = [
        &["model", "sweep", "--actuator", "f"],
        &["sim", "tube-run", "--quiet", "--config", "f"],
        &["sim", "tube-run", "--quiet", "--config", "fifo-worm.toml"],
        &["sim", "tube-run", "--quiet", "--actuator", "twister=f"],
        &[
            "sim",
            "characterize",
            "--segment",
            "twister",
            "--config",
            "f",
            "--out",
            "o",
        ],
        &["calibrate", "rig"],
        &["calibrate", "f.mcap"],
        &["recover", "f", "out.mcap"],
        &["drive", "--transport", "sim", "--config", "f"],
    ];
    for args in cases {
        let r = refused(dir, args, "FIFO");
        assert!(
            r.peak_kib < REFUSAL_PEAK_KIB,
            "{args:?}: {} KiB",
            r.peak_kib
        );
    }
    assert!(!dir.join("out.mcap").exists() && !dir.join("o").exists());
}

#[test]
fn a_characterisation_sized_past_the_row_limit_is_refused_before_it_is_allocated() {
    let d = scratch();
    let base = ["sim", "characterize", "--segment", "twister", "--out", "o"];
    // 13 TB, 48 GB and 1.2 GB of samples before.
    let cases: [&[&str]; 3] = [
        &["--hold-s", "1e9"],
        &[
            "--cycles",
            "100",
            "--steps",
            "50",
            "--hold-s",
            "600",
            "--rate-hz",
            "500",
        ],
        &["--cycles", "100000"],
    ];
    for extra in cases {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let r = refused(d.path(), &args, "more than the rig-data limit of 500000");
        assert!(
            r.peak_kib < REFUSAL_PEAK_KIB,
            "{extra:?}: {} KiB",
            r.peak_kib
        );
        assert!(!d.path().join("o/samples.csv").exists());
    }
}

#[test]
fn no_output_may_overwrite_a_file_the_command_reads() {
    let d = scratch();
    let dir = d.path();
    std::fs::copy(dir.join("actuators/worm-twister.toml"), dir.join("c.toml")).unwrap();
    let twister = std::fs::read(dir.join("c.toml")).unwrap();
    let named = std::fs::read(dir.join("actuators/worm-extender.toml")).unwrap();
    // Every command that reads a scenario, every file it reads, every output flag it has.
    let scenario_files = [
        "worm.toml",
        "actuators/worm-rear-anchor.toml",
        "actuators/worm-extender.toml",
        "actuators/worm-front-anchor.toml",
        "actuators/worm-twister.toml",
    ];
    let commands: [(&[&str], &[&str]); 5] = [
        (
            &[
                "sim",
                "tube-run",
                "--quiet",
                "--config",
                "worm.toml",
                "--actuator",
                "twister=c.toml",
            ],
            &["--json", "--csv", "--plot", "--scene-png", "--mcap"],
        ),
        (
            &["sim", "limit", "--config", "worm.toml"],
            &["--json", "--csv", "--plot"],
        ),
        (
            &["sim", "pull-out", "--config", "worm.toml"],
            &["--json", "--csv"],
        ),
        (
            &[
                "drive",
                "--transport",
                "sim",
                "--config",
                "worm.toml",
                "--actuator",
                "twister=c.toml",
            ],
            &["--mcap"],
        ),
        (
            &["model", "sweep", "--actuator", "c.toml"],
            &["--csv", "--plot"],
        ),
    ];
    let mut runs = 0;
    for (command, outputs) in commands {
        let reads: Vec<&str> = if command.contains(&"--config") {
            scenario_files
                .iter()
                .copied()
                .chain(command.contains(&"twister=c.toml").then_some("c.toml"))
                .collect()
        } else {
            vec!["c.toml"]
        };
        for input in &reads {
            for flag in outputs {
                let args: Vec<&str> = command.iter().copied().chain([*flag, *input]).collect();
                refused(dir, &args, "would overwrite the input");
                runs += 1;
            }
        }
    }
    assert_eq!(runs, 30 + 15 + 10 + 6 + 2);
    // characterize's folder onto the folder of the actuators it read.
    let worm = std::fs::read_to_string(dir.join("worm.toml")).unwrap();
    std::fs::create_dir(dir.join("bench")).unwrap();
    std::fs::copy(dir.join("c.toml"), dir.join("bench/actuator.toml")).unwrap();
    std::fs::write(
        dir.join("bench-worm.toml"),
        worm.replacen("actuators/worm-twister.toml", "bench/actuator.toml", 1),
    )
    .unwrap();
    refused(
        dir,
        &[
            "sim",
            "characterize",
            "--segment",
            "twister",
            "--config",
            "bench-worm.toml",
            "--out",
            "bench",
        ],
        "would overwrite the input",
    );
    assert_eq!(std::fs::read(dir.join("c.toml")).unwrap(), twister);
    assert_eq!(
        std::fs::read(dir.join("bench/actuator.toml")).unwrap(),
        twister
    );
    assert_eq!(
        std::fs::read(dir.join("actuators/worm-extender.toml")).unwrap(),
        named
    );
}

#[test]
fn an_unwritable_destination_is_refused_before_the_work() {
    let d = scratch();
    // Found after a 144 s simulated run before, with exit 1.
    let r = refused(
        d.path(),
        &["sim", "tube-run", "--quiet", "--json", "/proc/version"],
        "cannot be written there",
    );
    assert!(
        !r.stdout.contains("tube run"),
        "the run went ahead: {}",
        r.stdout
    );
}

#[test]
fn values_no_actuator_or_gauge_comes_near_are_refused_by_their_key() {
    let d = scratch();
    let dir = d.path();
    let extender = std::fs::read_to_string(dir.join("actuators/worm-extender.toml")).unwrap();
    let with = |name: &str, from: &str, to: &str| {
        assert!(extender.contains(from), "{from}");
        std::fs::write(dir.join(name), extender.replacen(from, to, 1)).unwrap();
    };
    with("long.toml", "length_mm = 40.0", "length_mm = 1e308");
    with(
        "gent.toml",
        "model = \"neo-hookean\"",
        "model = \"gent\"\njm = 1e300",
    );
    // Before: exit 0 with a volume of inf; "check moduli" without the key.
    refused(
        dir,
        &["model", "sweep", "--actuator", "long.toml"],
        "geometry.length_mm",
    );
    refused(
        dir,
        &["model", "sweep", "--actuator", "gent.toml"],
        "material.jm",
    );
    // Before: accepted, and the run failed later as "supply pressure lost".
    let worm = std::fs::read_to_string(dir.join("worm.toml")).unwrap();
    std::fs::write(
        dir.join("coarse.toml"),
        worm.replacen("quantum_kpa = 0.1", "quantum_kpa = 1000", 1),
    )
    .unwrap();
    refused(
        dir,
        &["sim", "tube-run", "--quiet", "--config", "coarse.toml"],
        "sensor.quantum_kpa",
    );
}

#[test]
fn names_are_printed_as_they_are_and_cut_when_huge() {
    let d = scratch();
    let dir = d.path();
    // Digits inside a file name are the user's (before: `run-1.235e22toml`).
    let r = refused(
        dir,
        &[
            "sim",
            "tube-run",
            "--quiet",
            "--config",
            "run-12345678901234567890123.toml",
        ],
        "run-12345678901234567890123.toml",
    );
    assert!(!r.stderr.contains("e22"), "{}", r.stderr);
    // A 10,000-character segment name is not echoed whole.
    let long = "x".repeat(10_000);
    let r = refused(
        dir,
        &["sim", "characterize", "--segment", &long, "--out", "o"],
        "more characters)",
    );
    assert!(r.stderr.len() < 2_200, "{} bytes", r.stderr.len());
    // A right-to-left override in a name never reaches the terminal raw (checked in
    // `run`): a quoted name shows it escaped, others as `?`.
    refused(
        dir,
        &[
            "sim",
            "characterize",
            "--segment",
            "twi\u{202e}ster",
            "--out",
            "o",
        ],
        "no segment named",
    );
}

#[test]
fn a_segment_is_found_by_every_form_of_its_name() {
    let d = scratch();
    // Before: `tube-run --actuator` refused the ROS form and the upper case that
    // `set-pressure` takes. A tube too wide to anchor in ends the run at once (exit 3) once
    // the name has been taken.
    for form in [
        "rear_anchor",
        "REAR ANCHOR",
        "rear-anchor",
        "Rear Anchor",
        "rear anchor",
    ] {
        let spec = format!("{form}=actuators/worm-rear-anchor.toml");
        let r = run(
            d.path(),
            &[
                "sim",
                "tube-run",
                "--quiet",
                "--actuator",
                &spec,
                "--tube-diameter-mm",
                "40",
            ],
        );
        assert!(
            !r.stderr.contains("no segment named"),
            "{form}: {}",
            r.stderr
        );
        assert_eq!(r.code, Some(3), "{form}: {}", r.stderr);
    }
    let r = run(
        d.path(),
        &[
            "sim",
            "tube-run",
            "--quiet",
            "--actuator",
            "rear=actuators/worm-rear-anchor.toml",
        ],
    );
    assert_eq!(r.code, Some(2), "a name that is no segment's: {}", r.stderr);
}

#[test]
fn the_help_lists_every_exit_code() {
    let o = cli::wormctl(&["--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    for code in [
        "0 ok",
        "1 program failure",
        "2 bad input",
        "3 run",
        "4 no result",
        "5 no daemon",
    ] {
        assert!(help.contains(code), "{code:?} missing from --help");
    }
}

#[test]
fn faults_injected_are_the_faults_reported() {
    let d = scratch();
    // A stuck valve and a gauge frozen from the start: before, a dropout was reported.
    let r = run(
        d.path(),
        &[
            "sim",
            "tube-run",
            "--quiet",
            "--fault",
            "stuck-valve:rear-anchor:0",
            "--fault",
            "sensor-freeze:rear-anchor:0",
        ],
    );
    assert_eq!(r.code, Some(3), "{}", r.stderr);
    assert!(r.stdout.contains("sensor_frozen"), "{}", r.stdout);
    assert!(!r.stdout.contains("dropout"), "{}", r.stdout);
}

/// A characterised twister's rig data with two one-sample twist glitches of `+-glitch`.
fn glitched_rig_data(dir: &Path, glitch: &str) {
    let r = run(
        dir,
        &[
            "sim",
            "characterize",
            "--segment",
            "twister",
            "--out",
            "rig",
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let csv = std::fs::read_to_string(dir.join("rig/samples.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
    let column = lines[0]
        .split(',')
        .position(|c| c == "twist_rad_per_m")
        .unwrap();
    for (row, sign) in [(400, ""), (800, "-")] {
        let mut cells: Vec<String> = lines[row].split(',').map(str::to_string).collect();
        cells[column] = format!("{sign}{glitch}");
        lines[row] = cells.join(",");
    }
    std::fs::write(dir.join("rig/samples.csv"), lines.join("\n") + "\n").unwrap();
}

#[test]
fn glitches_near_the_largest_number_neither_hang_a_plot_nor_leave_files() {
    // Before: `calibrate --plots` on glitches of +1e308 and -1e308 never ended (the plot's
    // range overflowed to inf) and left 0-byte temporary plots.
    let d = scratch();
    glitched_rig_data(d.path(), "1e308");
    let r = refused(
        d.path(),
        &["calibrate", "rig", "--plots", "plots"],
        "not a finite number",
    );
    assert!(r.stderr.lines().count() == 1, "{}", r.stderr);
    assert!(
        !d.path().join("plots").exists(),
        "plots written on a refusal"
    );

    // Glitches the analysis can still compute with are plotted, on finite axes.
    let d = scratch();
    glitched_rig_data(d.path(), "1e150");
    let r = run(d.path(), &["calibrate", "rig", "--plots", "plots"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let plots: Vec<_> = std::fs::read_dir(d.path().join("plots"))
        .unwrap()
        .map(|e| e.unwrap())
        .collect();
    assert!(!plots.is_empty());
    for p in &plots {
        let name = p.file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "temporary {name} left");
        assert!(p.metadata().unwrap().len() > 1_000, "{name} is empty");
    }
}
