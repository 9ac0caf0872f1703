//! `worm.toml` checks of issue 11: what cannot exist is refused in the file's keys and
//! units with rounded numbers; work sized by the file is bounded; actuator-file warnings
//! reach the shell.

use softworm_config::load_scenario_with_warnings;
use std::path::PathBuf;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn shipped() -> String {
    std::fs::read_to_string(config_dir().join("worm.toml")).unwrap()
}

/// Loads the shipped file with `from` replaced by `to` (which must occur).
fn load_with(from: &str, to: &str) -> Result<Vec<String>, String> {
    let text = shipped();
    assert!(text.contains(from), "{from:?} not in worm.toml");
    let dir = config_dir();
    load_scenario_with_warnings(&text.replacen(from, to, 1), &|p| {
        if p == "typo.toml" {
            let t = std::fs::read_to_string(dir.join("actuators/worm-rear-anchor.toml")).unwrap();
            return Ok(t.replacen("[geometry]", "[geometry]\nlenght_mm = 3.0", 1));
        }
        std::fs::read_to_string(dir.join(p)).map_err(|e| format!("cannot read {p}: {e}"))
    })
    .map(|(_, w)| w)
    .map_err(|e| e.to_string())
}

fn refused(from: &str, to: &str, needles: &[&str]) {
    let e = load_with(from, to).expect_err(to);
    for n in needles {
        assert!(e.contains(n), "{to}: {e:?} lacks {n:?}");
    }
    assert!(e.len() < 300, "short: {e}");
}

#[test]
fn impossible_geometry_is_refused_in_the_files_terms() {
    refused(
        "inner_diameter_mm = 13.0",
        "inner_diameter_mm = 5.0",
        &["tube.inner_diameter_mm: 5 mm is narrower than the worm"],
    );
    refused(
        "bend_radius_mm = 40.0",
        "bend_radius_mm = 3.0",
        &["tube.bend_radius_mm: 3 mm", "tube's radius (6.5 mm)"],
    );
    refused(
        "start_rear_mm = 5.0",
        "start_rear_mm = 1e5",
        &[
            "the route is",
            "mm long",
            "start_rear_mm = 100000)",
            "382.8 mm long",
            "lengthen the tube",
        ],
    );
}

#[test]
fn absurd_numbers_are_refused_with_the_range_and_rounded() {
    refused(
        "supply_kpa = 200.0",
        "supply_kpa = 1e7",
        &["pneumatics.supply_kpa", "(0, 1000]", "1.000e7"],
    );
    refused(
        "max_rate_kpa_per_s = 200.0",
        "max_rate_kpa_per_s = 1e308",
        &["segments[0].max_rate_kpa_per_s", "1.000e308"],
    );
    refused(
        "channel = 3",
        "channel = 1e308",
        &["segments[3].channel", "1.000e308"],
    );
}

#[test]
fn work_sized_by_the_file_is_bounded() {
    // A zero alignment tolerance made the insertion search's step zero (an overflow panic).
    let text = shipped();
    let align = text
        .lines()
        .find(|l| l.starts_with("align_tolerance_deg"))
        .unwrap();
    refused(
        align,
        "align_tolerance_deg = 0.0",
        &["tube.align_tolerance_deg", "[0.1, 89]"],
    );
    let text = shipped();
    let sensor = text
        .lines()
        .find(|l| l.starts_with("rate_hz = 500.0"))
        .unwrap();
    refused(sensor, "rate_hz = 1e9", &["sensor.rate_hz", "(0, 10000]"]);
    refused(
        "max_time_s = 900.0",
        "max_time_s = 86400.0",
        &[
            "sim.max_time_s",
            "control steps, more than the limit of 2.000e7",
        ],
    );
}

#[test]
fn segment_names_are_unique_and_printable() {
    refused(
        "name = \"extender\"",
        "name = \"rear anchor\"",
        &["segments[1].name", "also segments[0]'s name"],
    );
    // Two names, one ROS topic: refused, and told apart as every command reads them.
    refused(
        "name = \"extender\"",
        "name = \"Rear_Anchor\"",
        &[
            "segments[1].name",
            "same segment as segments[0]'s \"rear anchor\"",
            "/softworm/Rear_Anchor",
        ],
    );
    let e = load_with("name = \"extender\"", "name = \"ext\\u001b[2J\"").unwrap_err();
    assert!(e.contains("control characters"), "{e}");
    assert!(!e.contains('\u{1b}'), "escape code printed: {e:?}");
    // A right-to-left override would show "rear anchor" reversed in every report.
    let e = load_with("name = \"extender\"", "name = \"ext\\u202Erednetxe\"").unwrap_err();
    assert!(e.contains("U+202E"), "{e}");
    assert!(!e.contains('\u{202e}'), "override printed: {e:?}");
}

#[test]
fn actuator_file_typos_are_warned_about() {
    assert_eq!(load_with("", ""), Ok(vec![]));
    let w = load_with("actuators/worm-rear-anchor.toml", "typo.toml").unwrap();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(
        w[0].contains("segments[0].actuator") && w[0].contains("lenght_mm"),
        "{w:?}"
    );
}

#[test]
fn the_tether_encoder_is_on_by_default_and_can_be_taken_off() {
    let load = |from: &str, to: &str| {
        let text = shipped();
        assert!(text.contains(from), "{from:?} not in worm.toml");
        let dir = config_dir();
        load_scenario_with_warnings(&text.replacen(from, to, 1), &|p| {
            std::fs::read_to_string(dir.join(p)).map_err(|e| format!("cannot read {p}: {e}"))
        })
        .map(|(sc, _)| sc.plant.sensor.tether_quantum_m)
        .map_err(|e| e.to_string())
    };
    assert_eq!(load("", ""), Ok(Some(1e-5)));
    assert_eq!(
        load("tether_quantum_mm = 0.01", "tether_quantum_mm = 0.1"),
        Ok(Some(1e-4))
    );
    assert_eq!(
        load("tether_encoder = true", "tether_encoder = false"),
        Ok(None)
    );
    refused(
        "tether_quantum_mm = 0.01",
        "tether_quantum_mm = -1",
        &["sensor.tether_quantum_mm", "[0, 10]"],
    );
}

/// `gait.stroke_mm = "auto"` is the planner's longest stroke, computed once the tube and
/// plate are known; any other word is refused. The supply lines' two arrays go together.
#[test]
fn the_stroke_may_be_left_to_the_planner_and_the_lines_come_in_pairs() {
    let text = shipped();
    let dir = config_dir();
    let read =
        |p: &str| std::fs::read_to_string(dir.join(p)).map_err(|e| format!("cannot read {p}: {e}"));
    let (sc, _) = load_scenario_with_warnings(
        &text.replacen("stroke_mm = 6.0", "stroke_mm = \"auto\"", 1),
        &read,
    )
    .unwrap();
    assert!(sc.gait.stroke_auto);
    let longest = softworm_control::longest_stroke_m(&sc.segments, &sc.gait).unwrap();
    let (p, _) = softworm_control::plan(&sc.segments, &sc.gait).unwrap();
    assert!(
        (p.stroke_m - longest).abs() < 1e-7,
        "{} against {longest}",
        p.stroke_m
    );
    assert!(longest > 9e-3, "{longest}");
    refused(
        "stroke_mm = 6.0",
        "stroke_mm = \"fast\"",
        &["gait.stroke_mm", "auto"],
    );
    refused(
        "stroke_mm = 6.0",
        "stroke_mm = 6.0\nline_volume_ml = [4.7, 4.7, 4.7, 4.7]",
        &["gait.line_conductance_dm3_per_s_bar", "both"],
    );
    refused(
        "stroke_mm = 6.0",
        "stroke_mm = 6.0\nline_volume_ml = [4.7, 4.7, -1, 4.7]\nline_conductance_dm3_per_s_bar = [0.03, 0.03, 0.03, 0.03]",
        &["gait.line_volume_ml"],
    );
    let (sc, _) = load_scenario_with_warnings(
        &text.replacen(
            "stroke_mm = 6.0",
            "stroke_mm = 6.0\nline_volume_ml = [4.7, 4.7, 4.7, 4.7]\nline_conductance_dm3_per_s_bar = [0.03, 0.03, 0.03, 0.03]",
            1,
        ),
        &read,
    )
    .unwrap();
    let l = sc.gait.supply_lines[1].unwrap();
    assert!((l.volume_m3 - 4.7e-6).abs() < 1e-15);
    assert!((l.conductance_m3_per_s_pa - 0.03e-8).abs() < 1e-20);
    assert_eq!(l.critical_ratio, 0.3);
}
