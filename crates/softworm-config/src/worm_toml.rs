//! `worm.toml`: a scenario in the units people write (mm, kPa, degrees).
//!
//! Every key is optional and overrides the default scenario ([`Scenario::paper_worm`]);
//! unknown keys are errors (a typo in a robot configuration must not pass silently).
//! Segments refer to actuator descriptions in the interchange format
//! (`docs/formats.md` section 1), so a characterised segment can be copied in. The shipped
//! `config/worm.toml` spells out every default.

use crate::scenario::Scenario;
use serde::Deserialize;
use softworm_control::{Role, longest_stroke_m};
use softworm_formats::limits::{printable, short_num, shorten_numbers};
use softworm_plant::{DM3_PER_S_BAR, FaultKind, FaultSpec, ValveConfig};

/// A `worm.toml` the loader cannot use; the message names the field.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

fn bad(field: &str, why: impl std::fmt::Display) -> ConfigError {
    ConfigError(format!("{field}: {why}"))
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct WormFile {
    name: Option<String>,
    #[serde(default)]
    control: ControlSection,
    segments: Option<Vec<SegmentSection>>,
    #[serde(default)]
    gait: GaitSection,
    #[serde(default)]
    tube: TubeSection,
    #[serde(default)]
    pneumatics: PneumaticsSection,
    #[serde(default)]
    sensor: SensorSection,
    #[serde(default)]
    mechanics: MechanicsSection,
    #[serde(default)]
    faults: Vec<FaultSection>,
    #[serde(default)]
    sim: SimSection,
    /// `[plant_truth.<segment name or role>]`: effects the simulated plant has and the
    /// controller is not told (the keys of an actuator file's `[effects]` table).
    #[serde(default)]
    plant_truth: std::collections::BTreeMap<String, softworm_formats::EffectsSection>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ControlSection {
    rate_hz: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentSection {
    name: String,
    role: String,
    channel: usize,
    actuator: String,
    max_pressure_kpa: f64,
    max_rate_kpa_per_s: f64,
    connector_mm: Option<f64>,
}

/// `gait.stroke_mm`: millimetres, or a word.
#[derive(Deserialize, Clone)]
#[serde(untagged)]
enum Stroke {
    Mm(f64),
    Word(String),
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct GaitSection {
    friction_coefficient: Option<f64>,
    friction_safety_factor: Option<f64>,
    /// A number (mm), or `"auto"`: the longest the plan takes ([`longest_stroke_m`]).
    stroke_mm: Option<Stroke>,
    settle_band_kpa: Option<f64>,
    settle_dwell_s: Option<f64>,
    phase_timeout_s: Option<f64>,
    vent_below_kpa: Option<f64>,
    sample_timeout_s: Option<f64>,
    leak_margin_kpa: Option<f64>,
    leak_persist_s: Option<f64>,
    min_supply_kpa: Option<f64>,
    hole_offset_estimate_deg: Option<f64>,
    hole_offset_tolerance_deg: Option<f64>,
    insert_margin_mm: Option<f64>,
    /// `sequential` (default) or `timed`.
    mode: Option<String>,
    /// The supply lines' time constants by role (rear anchor, extender, front anchor,
    /// twister; ms) for the timed gait; absent: measured on the plant before the run.
    line_time_ms: Option<[f64; 4]>,
    /// The same while venting (ms); absent with `line_time_ms`: as `line_time_ms`.
    vent_time_ms: Option<[f64; 4]>,
    /// The supply lines' gas volumes by role (mL), with `line_conductance_dm3_per_s_bar`:
    /// the timed gait reads the model at the cavity's pressure through the lines' flow;
    /// absent on the simulated worm: its tubing's.
    line_volume_ml: Option<[f64; 4]>,
    /// The lines' ISO 6358 sonic conductances by role (dm^3/(s bar)).
    line_conductance_dm3_per_s_bar: Option<[f64; 4]>,
    /// Their critical pressure ratio (default 0.3).
    line_critical_ratio: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct TubeSection {
    inner_diameter_mm: Option<f64>,
    straight_in_mm: Option<f64>,
    bend_radius_mm: Option<f64>,
    bend_angle_deg: Option<f64>,
    straight_out_mm: Option<f64>,
    hole_offset_deg: Option<f64>,
    align_tolerance_deg: Option<f64>,
    insert_depth_mm: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct PneumaticsSection {
    supply_kpa: Option<f64>,
    valve: Option<String>,
    valve_conductance_dm3_per_s_bar: Option<f64>,
    critical_ratio: Option<f64>,
    proportional_band_kpa: Option<f64>,
    deadband_kpa: Option<f64>,
    vent_conductance_dm3_per_s_bar: Option<f64>,
    line_volume_ml: Option<f64>,
    line_conductance_dm3_per_s_bar: Option<f64>,
    manifold_volume_ml: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct SensorSection {
    noise_kpa: Option<f64>,
    quantum_kpa: Option<f64>,
    rate_hz: Option<f64>,
    supply_sensor: Option<bool>,
    tether_encoder: Option<bool>,
    tether_quantum_mm: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct MechanicsSection {
    static_friction: Option<f64>,
    kinetic_friction: Option<f64>,
    segment_drag_n: Option<f64>,
    bend_drag_n: Option<f64>,
    tether_drag_n_per_m: Option<f64>,
    tether_capstan_friction: Option<f64>,
    prong_length_mm: Option<f64>,
    start_rear_mm: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FaultSection {
    kind: String,
    segment: Option<String>,
    at_s: f64,
    conductance_dm3_per_s_bar: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct SimSection {
    seed: Option<u64>,
    max_time_s: Option<f64>,
    trace_rate_hz: Option<f64>,
}

/// Role names as written in `worm.toml`.
pub const ROLE_NAMES: [&str; 4] = ["rear-anchor", "extender", "front-anchor", "twister"];
/// Fault kinds as written in `worm.toml` (and on the command line).
pub const FAULT_NAMES: [&str; 5] = [
    "leak",
    "stuck-valve",
    "sensor-dropout",
    "sensor-freeze",
    "supply-loss",
];

/// Parses a fault kind; `leak` takes a conductance (dm^3/(s bar)).
pub fn fault_kind(name: &str, leak_dm3_per_s_bar: f64) -> Option<FaultKind> {
    Some(match name {
        "leak" => FaultKind::Leak {
            conductance_m3_per_s_pa: leak_dm3_per_s_bar * DM3_PER_S_BAR,
        },
        "stuck-valve" => FaultKind::StuckValve,
        "sensor-dropout" => FaultKind::SensorDropout,
        "sensor-freeze" => FaultKind::SensorFreeze,
        "supply-loss" => FaultKind::SupplyLoss,
        _ => return None,
    })
}

/// Default leak size for a `leak` fault without a conductance (dm^3/(s bar)): about half
/// the regulator's, so the channel cannot hold its pressure.
pub const DEFAULT_LEAK_DM3_PER_S_BAR: f64 = 0.03;

/// Finds a segment by name or role name.
pub fn segment_index(sc: &Scenario, key: &str) -> Option<usize> {
    let same = softworm_record::topics::same_segment;
    sc.segments
        .iter()
        .position(|s| same(&s.name, key))
        .or_else(|| {
            ROLE_NAMES
                .iter()
                .position(|r| *r == key)
                .and_then(|ri| sc.segments.iter().position(|s| s.role == Role::ALL[ri]))
        })
}

/// Most control steps one run may take (`sim.max_time_s` x `control.rate_hz`): 20 million,
/// 22 times the default run's 900 s at 1 kHz. Work is sized by these numbers, so it is
/// checked before the run.
pub const MAX_CONTROL_STEPS: f64 = 2e7;
/// Most trace rows one run may keep in memory (`sim.max_time_s` x `sim.trace_rate_hz`).
pub const MAX_TRACE_ROWS: f64 = 1e6;
/// Highest sensor sample rate (Hz) a config may ask for.
pub const MAX_SENSOR_RATE_HZ: f64 = 10e3;
/// Highest supply or segment pressure (kPa) a config may ask for: 10 bar, far above what
/// an elastomer actuator survives; above it the pneumatics are not a soft robot's.
pub const MAX_PRESSURE_KPA: f64 = 1000.0;

/// Builds a scenario from `worm.toml` text. `read(path)` returns the text of a file the
/// config refers to (actuator descriptions), relative paths resolved by the caller.
/// Warnings about the actuator files (unknown keys) are dropped; shells should use
/// [`load_scenario_with_warnings`] and print them.
pub fn load_scenario(
    text: &str,
    read: &dyn Fn(&str) -> Result<String, String>,
) -> Result<Scenario, ConfigError> {
    load_scenario_with_warnings(text, read).map(|(sc, _)| sc)
}

/// [`load_scenario`], also returning the warnings of the actuator files it read (e.g. a
/// typo'd key, ignored), each naming the segment and file, for the shell to print.
pub fn load_scenario_with_warnings(
    text: &str,
    read: &dyn Fn(&str) -> Result<String, String>,
) -> Result<(Scenario, Vec<String>), ConfigError> {
    let mut warnings = Vec::new();
    let de = toml::Deserializer::parse(text).map_err(|e| ConfigError(one_line_toml(text, &e)))?;
    let f: WormFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        ConfigError(format!(
            "{path}: {}",
            shorten_numbers(inner.message().lines().next().unwrap_or("invalid"))
        ))
    })?;
    let mut sc = Scenario::paper_worm();
    let _ = &f.name;
    // Section by section, in the file's order: the first value that cannot be is the error.
    control_section(&f.control, &mut sc)?;
    if let Some(segs) = &f.segments {
        segments_section(segs, read, &mut sc, &mut warnings)?;
    }
    let stroke_auto = gait_section(&f.gait, &mut sc)?;
    tube_section(&f.tube, &mut sc)?;
    pneumatics_section(&f.pneumatics, &mut sc)?;
    sensor_section(&f.sensor, &mut sc)?;
    mechanics_section(&f.mechanics, &mut sc)?;
    faults_section(&f.faults, &mut sc)?;
    plant_truth_section(&f.plant_truth, &mut sc)?;
    sim_section(&f.sim, &mut sc)?;
    sc.sync_gait_with_route();
    check_physical(&sc)?;
    if stroke_auto {
        // Checked now; chosen again whenever the controller plans, for its belief then.
        sc.gait.stroke_auto = true;
        longest_stroke_m(&sc.segments, &sc.gait)
            .map_err(|e| bad("gait.stroke_mm", format!("\"auto\": {e}")))?;
    }
    // Possible but likely a mistake: the gait's pressure can then not be reached.
    for (i, seg) in sc.segments.iter().enumerate() {
        if seg.max_pressure_pa > sc.plant.supply_pa {
            warnings.push(format!(
                "segments[{i}].max_pressure_kpa {} kPa is above the supply (pneumatics.supply_kpa = {} kPa), which cannot reach it",
                short_num(seg.max_pressure_pa / 1e3),
                short_num(sc.plant.supply_pa / 1e3)
            ));
        }
    }
    sc.plant
        .validate()
        .map_err(|e| ConfigError(e.to_string()))?;
    sc.gait.validate().map_err(|e| ConfigError(e.to_string()))?;
    Ok((sc, warnings))
}

/// `v` checked to lie in `[min, max]` (in the file's unit) and be finite; the message names
/// `field` and words open-ended bounds as words, numbers rounded, not 300 digits.
fn num(field: &str, v: Option<f64>, min: f64, max: f64) -> Result<Option<f64>, ConfigError> {
    match v {
        None => Ok(None),
        Some(x) if x.is_finite() && x >= min && x <= max => Ok(Some(x)),
        Some(x) => Err(bad(
            field,
            if min == f64::MIN_POSITIVE && max == f64::MAX {
                format!("must be a number > 0, got {}", short_num(x))
            } else if max == f64::MAX {
                format!(
                    "must be a number >= {}, got {}",
                    short_num(min),
                    short_num(x)
                )
            } else if min == f64::MIN_POSITIVE {
                format!(
                    "must be a number in (0, {}], got {}",
                    short_num(max),
                    short_num(x)
                )
            } else {
                format!(
                    "must be a number in [{}, {}], got {}",
                    short_num(min),
                    short_num(max),
                    short_num(x)
                )
            },
        )),
    }
}

/// Positive and at most a million in the file's unit (1 km, 1 GPa, 11 days): nothing in a
/// worm is larger, and the bound keeps every product finite.
fn pos(field: &str, v: Option<f64>) -> Result<Option<f64>, ConfigError> {
    num(field, v, f64::MIN_POSITIVE, 1e6)
}

/// Positive and at most `max`.
fn upto(field: &str, v: Option<f64>, max: f64) -> Result<Option<f64>, ConfigError> {
    num(field, v, f64::MIN_POSITIVE, max)
}

/// Writes a checked value, converted to SI. Conversions divide (mm -> m: / 1e3) or use
/// to_radians, so that a value written in the file converts to exactly the same double as
/// the built-in default's literal.
fn set(dst: &mut f64, v: Option<f64>, unit: Unit) {
    if let Some(x) = v {
        *dst = unit.to_si(x);
    }
}

/// The lower bound of a number that must be above zero.
const ABOVE_0: f64 = f64::MIN_POSITIVE;

/// One plain number of a section: its key, its value in the file, its bounds in the file's
/// unit, its unit, and where it goes (SI).
type Key<'a> = (&'static str, Option<f64>, f64, f64, Unit, &'a mut f64);

/// A section's plain numbers, in the file's order: each checked ([`num`]) and written
/// ([`set`]); the first out of its bounds is the error.
fn apply<'a>(keys: impl IntoIterator<Item = Key<'a>>) -> Result<(), ConfigError> {
    for (key, v, min, max, unit, dst) in keys {
        set(dst, num(key, v, min, max)?, unit);
    }
    Ok(())
}

/// `[control]`.
fn control_section(c: &ControlSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    if let Some(r) = num("control.rate_hz", c.rate_hz, 10.0, 100e3)? {
        sc.control_rate_hz = r;
    }
    Ok(())
}

/// `[[segments]]`: the four segments rear to front, each with its actuator file (read through `read`), its channel and limits; the plant's segments follow them.
fn segments_section(
    segs: &[SegmentSection],
    read: &dyn Fn(&str) -> Result<String, String>,
    sc: &mut Scenario,
    warnings: &mut Vec<String>,
) -> Result<(), ConfigError> {
    if segs.len() != 4 {
        return Err(bad(
            "segments",
            format!("the worm has four segments, got {}", segs.len()),
        ));
    }
    let mut specs = Vec::new();
    let mut plant_segs = Vec::new();
    for (i, s) in segs.iter().enumerate() {
        let field = |k: &str| format!("segments[{i}].{k}");
        let ri = ROLE_NAMES
            .iter()
            .position(|r| *r == s.role)
            .ok_or_else(|| {
                bad(
                    &field("role"),
                    format!(
                        "unknown role {:?} (known: {})",
                        s.role,
                        ROLE_NAMES.join(", ")
                    ),
                )
            })?;
        let role = Role::ALL[ri];
        if role != Role::ALL[i] {
            return Err(bad(
                &field("role"),
                format!(
                    "segments run rear to front: entry {i} must be {}",
                    ROLE_NAMES[i]
                ),
            ));
        }
        check_name(&field("name"), &s.name)?;
        check_unique(segs, i, &field("name"))?;
        let text = read(&s.actuator).map_err(|e| bad(&field("actuator"), e))?;
        let parsed = softworm_formats::parse_actuator(&text)
            .map_err(|e| bad(&field("actuator"), format!("{}: {e}", s.actuator)))?;
        for w in &parsed.warnings {
            warnings.push(format!(
                "{} ({}): {w}",
                field("actuator"),
                printable(&s.actuator)
            ));
        }
        let max = upto(
            &field("max_pressure_kpa"),
            Some(s.max_pressure_kpa),
            MAX_PRESSURE_KPA,
        )?
        .unwrap_or(0.0)
            * 1e3;
        let rate = upto(
            &field("max_rate_kpa_per_s"),
            Some(s.max_rate_kpa_per_s),
            1e5,
        )?
        .unwrap_or(0.0)
            * 1e3;
        if s.channel >= 4 {
            return Err(bad(
                &field("channel"),
                format!("must be 0..3, got {}", s.channel),
            ));
        }
        let mut ps = sc.plant.segments[i].clone();
        ps.name = s.name.clone();
        ps.actuator = parsed.params.clone();
        if let Some(c) = num(&field("connector_mm"), s.connector_mm, 0.0, 1e3)? {
            ps.connector_length_m = c / 1e3;
        }
        plant_segs.push(ps);
        let mut spec = sc.segments[i].clone();
        spec.name = s.name.clone();
        spec.channel = s.channel;
        spec.actuator = parsed.params;
        spec.max_pressure_pa = max;
        spec.max_rate_pa_per_s = rate;
        specs.push(spec);
    }
    let mut chans: Vec<usize> = specs.iter().map(|s| s.channel).collect();
    chans.sort_unstable();
    chans.dedup();
    if chans.len() != 4 {
        return Err(bad("segments", "every segment needs its own channel"));
    }
    // The plant drives segment i from channel i; keep the controller's mapping the same.
    if specs.iter().enumerate().any(|(i, s)| s.channel != i) {
        return Err(bad(
            "segments",
            "the simulated board wires channel i to segment i (rear to front)",
        ));
    }
    sc.segments = specs;
    sc.plant.segments = plant_segs;
    Ok(())
}

/// Segment `i`'s name is told apart from the ones before it as every command and topic reads
/// them.
fn check_unique(segs: &[SegmentSection], i: usize, field: &str) -> Result<(), ConfigError> {
    let s = &segs[i];
    // Names are told apart as every command and topic reads them: one ROS name
    // each (`rear anchor` and `rear_anchor` would record onto the same topics).
    let same = softworm_record::topics::same_segment;
    if let Some(j) = segs[..i].iter().position(|o| same(&o.name, &s.name)) {
        let topic = softworm_record::topics::component(s.name.trim());
        return Err(bad(
            field,
            if segs[j].name == s.name {
                format!(
                    "{:?} is also segments[{j}]'s name; every segment needs its own",
                    printable(&s.name)
                )
            } else {
                format!(
                    "{:?} is the same segment as segments[{j}]'s {:?} (one ROS name, \
                     /softworm/{topic}): names must differ in letters or digits",
                    printable(&s.name),
                    printable(&segs[j].name)
                )
            },
        ));
    }
    Ok(())
}

/// `[gait]`; returns whether the stroke is left to the planner (`stroke_mm = "auto"`).
fn gait_section(g: &GaitSection, sc: &mut Scenario) -> Result<bool, ConfigError> {
    let gc = &mut sc.gait;
    if let Some(m) = &g.mode {
        gc.mode = softworm_control::GaitMode::parse(m).ok_or_else(|| {
            bad(
                "gait.mode",
                format!("{m:?} is not a gait: write \"sequential\" or \"timed\""),
            )
        })?;
    }
    for (name, ms, dst) in [
        ("gait.line_time_ms", g.line_time_ms, &mut gc.line_time_s),
        ("gait.vent_time_ms", g.vent_time_ms, &mut gc.vent_time_s),
    ] {
        if let Some(ms) = ms {
            for (k, &v) in ms.iter().enumerate() {
                if let Some(x) = num(name, Some(v), 0.0, 10e3)? {
                    dst[k] = x / 1e3;
                }
            }
        }
    }
    gait_lines(g, sc)?;
    let gc = &mut sc.gait;
    #[rustfmt::skip]
    let keys = [
        ("gait.friction_coefficient", g.friction_coefficient, ABOVE_0, 1e6, Unit::One, &mut gc.friction_coefficient),
        ("gait.friction_safety_factor", g.friction_safety_factor, 1.0, 100.0, Unit::One, &mut gc.friction_safety_factor),
    ];
    apply(keys)?;
    let stroke_auto = match &g.stroke_mm {
        Some(Stroke::Word(w)) if w == "auto" => true,
        Some(Stroke::Word(w)) => {
            return Err(bad(
                "gait.stroke_mm",
                format!("{w:?} is not a stroke: write a number of mm or \"auto\""),
            ));
        }
        Some(Stroke::Mm(mm)) => {
            set(
                &mut gc.stroke_m,
                pos("gait.stroke_mm", Some(*mm))?,
                Unit::Milli,
            );
            false
        }
        None => false,
    };
    #[rustfmt::skip]
    let keys = [
        ("gait.settle_band_kpa", g.settle_band_kpa, ABOVE_0, 1e6, Unit::Kilo, &mut gc.settle_band_pa),
        ("gait.settle_dwell_s", g.settle_dwell_s, ABOVE_0, 1e6, Unit::One, &mut gc.settle_dwell_s),
        ("gait.phase_timeout_s", g.phase_timeout_s, ABOVE_0, 1e6, Unit::One, &mut gc.phase_timeout_s),
        ("gait.vent_below_kpa", g.vent_below_kpa, ABOVE_0, 1e6, Unit::Kilo, &mut gc.vent_below_pa),
        ("gait.sample_timeout_s", g.sample_timeout_s, ABOVE_0, 1e6, Unit::One, &mut gc.sample_timeout_s),
        ("gait.leak_margin_kpa", g.leak_margin_kpa, ABOVE_0, 1e6, Unit::Kilo, &mut gc.leak_margin_pa),
        ("gait.leak_persist_s", g.leak_persist_s, ABOVE_0, 1e6, Unit::One, &mut gc.leak_persist_s),
        ("gait.min_supply_kpa", g.min_supply_kpa, 0.0, 1e5, Unit::Kilo, &mut gc.min_supply_pa),
        ("gait.hole_offset_estimate_deg", g.hole_offset_estimate_deg, -360.0, 360.0, Unit::Degree, &mut gc.hole_offset_estimate_rad),
        ("gait.hole_offset_tolerance_deg", g.hole_offset_tolerance_deg, 0.0, 90.0, Unit::Degree, &mut gc.hole_offset_tolerance_rad),
        ("gait.insert_margin_mm", g.insert_margin_mm, ABOVE_0, 1e6, Unit::Milli, &mut gc.insert_margin_m),
    ];
    apply(keys)?;
    Ok(stroke_auto)
}

/// `[gait]`'s supply lines of a board (`line_volume_ml`, `line_conductance_dm3_per_s_bar`,
/// `line_critical_ratio`): both or neither.
fn gait_lines(g: &GaitSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    let gc = &mut sc.gait;
    match (g.line_volume_ml, g.line_conductance_dm3_per_s_bar) {
        (None, None) => {
            if g.line_critical_ratio.is_some() {
                return Err(bad(
                    "gait.line_critical_ratio",
                    "goes with gait.line_volume_ml and gait.line_conductance_dm3_per_s_bar"
                        .to_string(),
                ));
            }
        }
        (Some(v), Some(c)) => {
            let b =
                num("gait.line_critical_ratio", g.line_critical_ratio, 0.0, 0.99)?.unwrap_or(0.3);
            for k in 0..4 {
                let v = num("gait.line_volume_ml", Some(v[k]), f64::MIN_POSITIVE, 1e3)?;
                let c = num(
                    "gait.line_conductance_dm3_per_s_bar",
                    Some(c[k]),
                    f64::MIN_POSITIVE,
                    1e3,
                )?;
                if let (Some(v), Some(c)) = (v, c) {
                    gc.supply_lines[k] = Some(softworm_control::SupplyLine {
                        volume_m3: v / 1e6,
                        conductance_m3_per_s_pa: c * softworm_plant::DM3_PER_S_BAR,
                        critical_ratio: b,
                        temperature_k: sc.plant.temperature_k,
                        atmosphere_pa: sc.plant.atmosphere_pa,
                    });
                }
            }
        }
        (Some(_), None) | (None, Some(_)) => {
            return Err(bad(
                "gait.line_volume_ml",
                "give both gait.line_volume_ml and gait.line_conductance_dm3_per_s_bar, or neither"
                    .to_string(),
            ));
        }
    }
    Ok(())
}

/// `[tube]`: the route and the end plate.
fn tube_section(t: &TubeSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    let r = &mut sc.plant.route;
    if let Some(d) = upto("tube.inner_diameter_mm", t.inner_diameter_mm, 1e3)? {
        r.inner_radius_m = d / 2e3;
    }
    #[rustfmt::skip]
    let keys = [
        ("tube.straight_in_mm", t.straight_in_mm, 0.0, 1e5, Unit::Milli, &mut r.straight_in_m),
        ("tube.bend_radius_mm", t.bend_radius_mm, ABOVE_0, 1e6, Unit::Milli, &mut r.bend_radius_m),
        ("tube.bend_angle_deg", t.bend_angle_deg, 0.0, 180.0, Unit::Degree, &mut r.bend_angle_rad),
        ("tube.straight_out_mm", t.straight_out_mm, 0.0, 1e5, Unit::Milli, &mut r.straight_out_m),
        ("tube.hole_offset_deg", t.hole_offset_deg, -360.0, 360.0, Unit::Degree, &mut r.plate.hole_offset_rad),
        // Above 0: the insertion search steps by it (a zero step never ends), and below 90.
        ("tube.align_tolerance_deg", t.align_tolerance_deg, 0.1, 89.0, Unit::Degree, &mut r.plate.align_tolerance_rad),
        ("tube.insert_depth_mm", t.insert_depth_mm, ABOVE_0, 1e6, Unit::Milli, &mut r.plate.insert_depth_m),
    ];
    apply(keys)?;
    Ok(())
}

/// `[pneumatics]`: supply, valves, lines and manifolds of every channel.
fn pneumatics_section(p: &PneumaticsSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    set(
        &mut sc.plant.supply_pa,
        upto("pneumatics.supply_kpa", p.supply_kpa, MAX_PRESSURE_KPA)?,
        Unit::Kilo,
    );
    let cr = num("pneumatics.critical_ratio", p.critical_ratio, 0.0, 0.99)?;
    let vc = pos(
        "pneumatics.valve_conductance_dm3_per_s_bar",
        p.valve_conductance_dm3_per_s_bar,
    )?;
    let band = pos("pneumatics.proportional_band_kpa", p.proportional_band_kpa)?;
    let dead = pos("pneumatics.deadband_kpa", p.deadband_kpa)?;
    let vent = pos(
        "pneumatics.vent_conductance_dm3_per_s_bar",
        p.vent_conductance_dm3_per_s_bar,
    )?;
    let lv = pos("pneumatics.line_volume_ml", p.line_volume_ml)?;
    let lc = pos(
        "pneumatics.line_conductance_dm3_per_s_bar",
        p.line_conductance_dm3_per_s_bar,
    )?;
    let mv = pos("pneumatics.manifold_volume_ml", p.manifold_volume_ml)?;
    for s in &mut sc.plant.segments {
        let (c0, b0, band0) = match s.valve {
            ValveConfig::Regulator {
                conductance_m3_per_s_pa,
                critical_ratio,
                proportional_band_pa,
            } => (
                conductance_m3_per_s_pa,
                critical_ratio,
                proportional_band_pa,
            ),
            ValveConfig::ValvePair {
                inlet_conductance_m3_per_s_pa,
                critical_ratio,
                deadband_pa,
                ..
            } => (
                inlet_conductance_m3_per_s_pa,
                critical_ratio,
                deadband_pa * 2.0,
            ),
        };
        let c = vc.map_or(c0, |x| x * DM3_PER_S_BAR);
        let b = cr.unwrap_or(b0);
        s.valve = match p.valve.as_deref().unwrap_or("regulator") {
            "regulator" => ValveConfig::Regulator {
                conductance_m3_per_s_pa: c,
                critical_ratio: b,
                proportional_band_pa: band.map_or(band0, |x| x * 1e3),
            },
            "valve-pair" => ValveConfig::ValvePair {
                inlet_conductance_m3_per_s_pa: c,
                exhaust_conductance_m3_per_s_pa: c,
                critical_ratio: b,
                deadband_pa: dead.map_or(0.5e3, |x| x * 1e3),
            },
            other => {
                return Err(bad(
                    "pneumatics.valve",
                    format!("unknown valve {other:?} (known: regulator, valve-pair)"),
                ));
            }
        };
        if let Some(x) = vent {
            s.vent_conductance_m3_per_s_pa = x * DM3_PER_S_BAR;
        }
        if let Some(x) = lv {
            s.line.volume_m3 = x / 1e6;
        }
        if let Some(x) = lc {
            s.line.conductance_m3_per_s_pa = x * DM3_PER_S_BAR;
        }
        if let Some(b) = cr {
            s.line.critical_ratio = b;
        }
        if let Some(x) = mv {
            s.manifold_volume_m3 = x / 1e6;
        }
    }
    Ok(())
}

/// `[sensor]`.
fn sensor_section(s: &SensorSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    // A gauge coarser or noisier than 10 kPa cannot tell the worm's pressures apart (an
    // anchor's contact onset is 28 kPa below its plan; a 1,000 kPa step reads the supply
    // as 0 and the run ends as "supply lost"), so it is refused here, by its key.
    #[rustfmt::skip]
    let keys = [
        ("sensor.noise_kpa", s.noise_kpa, 0.0, 10.0, Unit::Kilo, &mut sc.plant.sensor.noise_pa),
        ("sensor.quantum_kpa", s.quantum_kpa, 0.0, 10.0, Unit::Kilo, &mut sc.plant.sensor.quantum_pa),
        ("sensor.rate_hz", s.rate_hz, ABOVE_0, MAX_SENSOR_RATE_HZ, Unit::One, &mut sc.plant.sensor.rate_hz),
    ];
    apply(keys)?;
    if let Some(b) = s.supply_sensor {
        sc.plant.sensor.supply_sensor = b;
    }
    if let Some(q) = num("sensor.tether_quantum_mm", s.tether_quantum_mm, 0.0, 10.0)? {
        sc.plant.sensor.tether_quantum_m = Some(q * 1e-3);
    }
    if s.tether_encoder == Some(false) {
        sc.plant.sensor.tether_quantum_m = None;
    }
    Ok(())
}

/// `[mechanics]`: friction, drags, prongs, start.
fn mechanics_section(m: &MechanicsSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    let mc = &mut sc.plant.mechanics;
    #[rustfmt::skip]
    let keys = [
        ("mechanics.static_friction", m.static_friction, 0.0, 10.0, Unit::One, &mut mc.static_friction),
        ("mechanics.kinetic_friction", m.kinetic_friction, 0.0, 10.0, Unit::One, &mut mc.kinetic_friction),
        ("mechanics.segment_drag_n", m.segment_drag_n, 0.0, 1e3, Unit::One, &mut mc.segment_drag_n),
        ("mechanics.bend_drag_n", m.bend_drag_n, 0.0, 1e3, Unit::One, &mut mc.bend_drag_n),
        ("mechanics.tether_drag_n_per_m", m.tether_drag_n_per_m, 0.0, 1e3, Unit::One, &mut mc.tether_drag_n_per_m),
        ("mechanics.tether_capstan_friction", m.tether_capstan_friction, 0.0, 10.0, Unit::One, &mut mc.tether_capstan_friction),
        ("mechanics.prong_length_mm", m.prong_length_mm, 0.0, 1e3, Unit::Milli, &mut mc.prong_length_m),
        ("mechanics.start_rear_mm", m.start_rear_mm, 0.0, 1e5, Unit::Milli, &mut mc.start_rear_m),
    ];
    apply(keys)?;
    Ok(())
}

/// `[[faults]]`, in the plant.
fn faults_section(faults: &[FaultSection], sc: &mut Scenario) -> Result<(), ConfigError> {
    for (i, fs) in faults.iter().enumerate() {
        let field = |k: &str| format!("faults[{i}].{k}");
        let leak = num(
            &field("conductance_dm3_per_s_bar"),
            fs.conductance_dm3_per_s_bar,
            0.0,
            10.0,
        )?
        .unwrap_or(DEFAULT_LEAK_DM3_PER_S_BAR);
        let kind = fault_kind(&fs.kind, leak).ok_or_else(|| {
            bad(
                &field("kind"),
                format!(
                    "unknown fault {:?} (known: {})",
                    fs.kind,
                    FAULT_NAMES.join(", ")
                ),
            )
        })?;
        let channel = match (&fs.segment, kind) {
            (_, FaultKind::SupplyLoss) => 0,
            (Some(k), _) => segment_index(sc, k)
                .ok_or_else(|| bad(&field("segment"), format!("no segment named {k:?}")))?,
            (None, _) => {
                return Err(bad(
                    &field("segment"),
                    "this fault needs a segment (name or role)",
                ));
            }
        };
        let at = num(&field("at_s"), Some(fs.at_s), 0.0, 1e6)?.unwrap_or(0.0);
        sc.plant.faults.push(FaultSpec {
            at_time_s: at,
            channel,
            kind,
        });
    }
    Ok(())
}

/// `[plant_truth.SEGMENT]`: effects only the plant has.
fn plant_truth_section(
    truth: &std::collections::BTreeMap<String, softworm_formats::EffectsSection>,
    sc: &mut Scenario,
) -> Result<(), ConfigError> {
    for (key, section) in truth {
        let field = format!("plant_truth.{key}");
        let i = segment_index(sc, key)
            .ok_or_else(|| bad(&field, format!("no segment named {key:?}")))?;
        let effects = section.to_effects();
        effects.validate().map_err(|e| bad(&field, e))?;
        // Only the plant's copy: the controller's segment specs keep the declared actuator.
        sc.plant.segments[i].actuator.effects = effects;
    }
    Ok(())
}

/// `[sim]`.
fn sim_section(s: &SimSection, sc: &mut Scenario) -> Result<(), ConfigError> {
    if let Some(seed) = s.seed {
        sc.plant.seed = seed;
    }
    #[rustfmt::skip]
    let keys = [
        ("sim.max_time_s", s.max_time_s, ABOVE_0, 86_400.0, Unit::One, &mut sc.max_sim_time_s),
        ("sim.trace_rate_hz", s.trace_rate_hz, ABOVE_0, 10e3, Unit::One, &mut sc.trace_rate_hz),
    ];
    apply(keys)?;
    Ok(())
}

/// A segment name: printed in reports and terminals and used as a topic name, so no
/// control characters (escape codes) and not empty.
fn check_name(field: &str, name: &str) -> Result<(), ConfigError> {
    if name.trim().is_empty() {
        return Err(bad(field, "must not be empty"));
    }
    if name.chars().any(softworm_formats::limits::is_unprintable) || name.chars().count() > 64 {
        return Err(bad(
            field,
            format!(
                "{:?} has control characters (or invisible ones that reorder text, e.g. U+202E) or is over 64 characters; use letters, digits, spaces, - and _",
                printable(name)
            ),
        ));
    }
    Ok(())
}

/// The checks that need several keys at once, in the file's keys and units, before the
/// plant's own checks (which speak SI field names) or the run see the scenario: what
/// cannot exist is refused, and work sized by the numbers is bounded.
pub fn check_physical(sc: &Scenario) -> Result<(), ConfigError> {
    // Lengths to 0.1 mm: what a drawing shows.
    let mm = |m: f64| short_num((m * 1e4).round() / 10.0);
    let r = &sc.plant.route;
    let (widest_m, widest) = sc
        .segments
        .iter()
        .map(|s| {
            (
                s.actuator.geometry.inner_radius_m + s.actuator.geometry.wall_m,
                &s.name,
            )
        })
        .fold(
            (0.0, None),
            |(w, n), (x, name)| {
                if x > w { (x, Some(name)) } else { (w, n) }
            },
        );
    if r.inner_radius_m < widest_m {
        return Err(bad(
            "tube.inner_diameter_mm",
            format!(
                "{} mm is narrower than the worm ({} mm outer diameter of segment {:?}), which could not enter it",
                mm(2.0 * r.inner_radius_m),
                mm(2.0 * widest_m),
                printable(widest.map_or("", |s| s.as_str()))
            ),
        ));
    }
    if r.bend_angle_rad > 0.0 && r.bend_radius_m < r.inner_radius_m {
        return Err(bad(
            "tube.bend_radius_mm",
            format!(
                "{} mm (of the centre line) is smaller than the tube's radius ({} mm): the inside of the bend would fold over itself",
                mm(r.bend_radius_m),
                mm(r.inner_radius_m)
            ),
        ));
    }
    let body_m = sc.plant.rest_body_length_m();
    let tip0 = sc.plant.mechanics.start_rear_m + body_m;
    if !(tip0.is_finite() && tip0 <= r.end_m()) {
        return Err(bad(
            "tube",
            format!(
                "the route is {} mm long (straight_in_mm + the bend + straight_out_mm), but the worm ({} mm, starting at mechanics.start_rear_mm = {}) needs {} mm: lengthen the tube sections or shorten the worm",
                mm(r.end_m()),
                mm(body_m),
                mm(sc.plant.mechanics.start_rear_m),
                mm(tip0)
            ),
        ));
    }
    let steps = sc.max_sim_time_s * sc.control_rate_hz;
    if steps > MAX_CONTROL_STEPS {
        return Err(bad(
            "sim.max_time_s",
            format!(
                "{} s at control.rate_hz {} is {} control steps, more than the limit of {}: shorten the run or lower the rate",
                short_num(sc.max_sim_time_s),
                short_num(sc.control_rate_hz),
                short_num(steps),
                short_num(MAX_CONTROL_STEPS)
            ),
        ));
    }
    let sensor = sc.max_sim_time_s * sc.plant.sensor.rate_hz;
    if sensor > MAX_CONTROL_STEPS {
        return Err(bad(
            "sensor.rate_hz",
            format!(
                "{} Hz for sim.max_time_s {} s is {} samples, more than the limit of {}",
                short_num(sc.plant.sensor.rate_hz),
                short_num(sc.max_sim_time_s),
                short_num(sensor),
                short_num(MAX_CONTROL_STEPS)
            ),
        ));
    }
    let rows = sc.max_sim_time_s * sc.trace_rate_hz.min(sc.control_rate_hz);
    if rows > MAX_TRACE_ROWS {
        return Err(bad(
            "sim.trace_rate_hz",
            format!(
                "{} Hz for sim.max_time_s {} s is {} trace rows, more than the limit of {}",
                short_num(sc.trace_rate_hz),
                short_num(sc.max_sim_time_s),
                short_num(rows),
                short_num(MAX_TRACE_ROWS)
            ),
        ));
    }
    Ok(())
}

#[derive(Clone, Copy)]
enum Unit {
    One,
    Milli,
    Kilo,
    Degree,
}

impl Unit {
    fn to_si(self, x: f64) -> f64 {
        match self {
            Unit::One => x,
            Unit::Milli => x / 1e3,
            Unit::Kilo => x * 1e3,
            Unit::Degree => x.to_radians(),
        }
    }
}

fn one_line_toml(text: &str, e: &toml::de::Error) -> String {
    let msg = e
        .message()
        .lines()
        .next()
        .unwrap_or("invalid TOML")
        .to_string();
    match e.span() {
        Some(sp) => {
            let before = &text[..sp.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {col}: {msg}")
        }
        None => msg,
    }
}
