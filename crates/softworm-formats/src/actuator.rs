//! The actuator description `actuator.toml` (section 1 of the formats README).
//!
//! [`ActuatorFile`] mirrors the file in its own units (mm, kPa, MPa, degrees, per mm);
//! [`ActuatorFile::to_params`] checks it and converts it to the model's SI
//! [`ActuatorParams`]; [`ActuatorFile::from_params`] goes the other way and [`to_toml`]
//! writes a file back. [`parse_actuator`] does text -> checked parameters in one call.
//!
//! Keys the format does not know are allowed (the format permits extra keys) but are
//! reported as [`ActuatorWarning`]s so that a typo such as `lenght_mm` does not pass
//! silently.

use serde::{Deserialize, Serialize};
use softworm_model::{
    ActuatorParams, Elastomer, Ends, FiberFamily, Gent, Geometry, MooneyRivlin, NeoHookean,
    ParamError, Tube,
};
use std::fmt;

/// Default fiber Young's modulus (MPa): Kevlar, as in the paper.
pub const DEFAULT_FIBER_MODULUS_MPA: f64 = 31067.0;
/// Default fiber diameter (mm), as in the paper.
pub const DEFAULT_FIBER_DIAMETER_MM: f64 = 0.1778;
/// Default fiber length per unit surface area (mm of fiber per mm^2), as in the paper.
pub const DEFAULT_FIBER_DENSITY_PER_MM: f64 = 0.36;
/// Fraction of the deformed length that touches a surrounding tube. The file has no key
/// for it; 2/3 is the middle section the paper finds uniformly deformed.
pub const DEFAULT_CONTACT_LENGTH_FRACTION: f64 = 2.0 / 3.0;
/// Most fiber families a file may declare: the format says "one or two families" (the
/// model itself carries up to [`softworm_model::MAX_FIBER_FAMILIES`]).
pub const MAX_FIBER_FAMILIES_IN_FILE: usize = 2;
/// The elastomer laws `material.model` may name.
pub const KNOWN_MATERIAL_MODELS: [&str; 3] = ["neo-hookean", "gent", "mooney-rivlin"];

/// One actuator description, as written in `actuator.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorFile {
    /// Free text naming the segment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `[geometry]`: the undeformed tube.
    pub geometry: GeometrySection,
    /// `[material]`: the declared elastomer law.
    pub material: MaterialSection,
    /// `[[fibers]]`: one table per fiber family. Missing means none, which
    /// [`ActuatorFile::to_params`] rejects with a message saying so (rather than the
    /// deserializer's "missing field").
    #[serde(default)]
    pub fibers: Vec<FiberSection>,
    /// `[tube]`: an optional surrounding tube.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tube: Option<TubeSection>,
    /// `[ends]`: how the ends are held; missing means `uniform`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ends: Option<EndsSection>,
    /// `[effects]`: an extension of the format (extra keys are allowed): effects a
    /// calibration found, with their parameters. Missing means the nominal model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effects: Option<EffectsSection>,
}

/// `[effects]` of an actuator description: what a calibration added to the declared
/// actuator (`wormctl calibrate --out-actuator`). Every key is optional; a missing key is
/// the effect's neutral value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EffectsSection {
    /// The name of the identified effect (the calibration report's), for people reading.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identified: Option<crate::calibration::Effect>,
    /// What the pressure gauge reads at zero pressure (kPa).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_offset_kpa: Option<f64>,
    /// Reading per true pressure (1 = exact).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_gain: Option<f64>,
    /// Added to every fiber family's angle (degrees).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fiber_angle_offset_deg: Option<f64>,
    /// Gent locking parameter: the elastomer stiffens as `I1 - 3` nears it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gent_jm: Option<f64>,
    /// Relative change of the shear modulus per second of the run (1/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modulus_drift_per_s: Option<f64>,
    /// Factor on the declared shear modulus (0.8 = a 20 % softer batch of elastomer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modulus_scale: Option<f64>,
    /// Prony relaxation fraction of the shear modulus (0 to 0.9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relaxation_fraction: Option<f64>,
    /// Prony relaxation time (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relaxation_time_s: Option<f64>,
    /// First-order lag of the actuator's pressure behind the manifold (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag_time_s: Option<f64>,
    /// Decay rate of the actuator's pressure while the regulator holds (1/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leak_rate_per_s: Option<f64>,
    /// Fiber slack strain (dimensionless, 0 to below 0.1): every family carries load only
    /// once stretched past `1 + slack`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fiber_slack_strain: Option<f64>,
}

impl EffectsSection {
    /// The model's effect parameters (SI), neutral where a key is missing.
    pub fn to_effects(&self) -> softworm_model::Effects {
        let d = softworm_model::Effects::default();
        softworm_model::Effects {
            sensor_offset_pa: self
                .sensor_offset_kpa
                .map_or(d.sensor_offset_pa, |v| v * 1e3),
            sensor_gain: self.sensor_gain.unwrap_or(d.sensor_gain),
            fiber_angle_offset_rad: self
                .fiber_angle_offset_deg
                .map_or(d.fiber_angle_offset_rad, f64::to_radians),
            gent_locking_jm: self.gent_jm,
            modulus_drift_per_s: self.modulus_drift_per_s.unwrap_or(d.modulus_drift_per_s),
            modulus_scale: self.modulus_scale.unwrap_or(d.modulus_scale),
            relaxation_fraction: self.relaxation_fraction.unwrap_or(d.relaxation_fraction),
            relaxation_time_s: self.relaxation_time_s.unwrap_or(d.relaxation_time_s),
            lag_time_s: self.lag_time_s.unwrap_or(d.lag_time_s),
            leak_rate_per_s: self.leak_rate_per_s.unwrap_or(d.leak_rate_per_s),
            fiber_slack_strain: self.fiber_slack_strain.unwrap_or(d.fiber_slack_strain),
        }
    }

    /// The section for given effects (only the keys that differ from neutral); `None` for
    /// the nominal model.
    pub fn from_effects(e: &softworm_model::Effects) -> Option<Self> {
        let d = softworm_model::Effects::default();
        let differs = |a: f64, b: f64| (a != b).then_some(tidy(a));
        let out = Self {
            identified: None,
            sensor_offset_kpa: differs(e.sensor_offset_pa / 1e3, 0.0),
            sensor_gain: differs(e.sensor_gain, d.sensor_gain),
            fiber_angle_offset_deg: differs(e.fiber_angle_offset_rad.to_degrees(), 0.0),
            gent_jm: e.gent_locking_jm.map(tidy),
            modulus_drift_per_s: differs(e.modulus_drift_per_s, d.modulus_drift_per_s),
            modulus_scale: differs(e.modulus_scale, d.modulus_scale),
            relaxation_fraction: differs(e.relaxation_fraction, d.relaxation_fraction),
            relaxation_time_s: (e.relaxation_fraction != 0.0).then(|| tidy(e.relaxation_time_s)),
            lag_time_s: differs(e.lag_time_s, d.lag_time_s),
            leak_rate_per_s: differs(e.leak_rate_per_s, d.leak_rate_per_s),
            fiber_slack_strain: differs(e.fiber_slack_strain, d.fiber_slack_strain),
        };
        (out != Self::default()).then_some(out)
    }
}

/// The values `ends.kind` may take.
pub const KNOWN_END_KINDS: [&str; 2] = ["uniform", "plugged"];

/// `[ends]` of an actuator description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EndsSection {
    /// One of [`KNOWN_END_KINDS`]: `uniform` (no end effects) or `plugged` (both ends bonded
    /// to rigid plugs). Kept as text so an unknown kind gets a message listing the allowed
    /// ones.
    #[serde(default = "default_end_kind")]
    pub kind: String,
}

fn default_end_kind() -> String {
    "uniform".into()
}

/// `[geometry]` of an actuator description.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeometrySection {
    /// Inner (cavity) radius (mm).
    pub inner_radius_mm: f64,
    /// Wall thickness (mm).
    pub wall_mm: f64,
    /// Length between the end plugs (mm).
    pub length_mm: f64,
}

/// `[material]` of an actuator description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MaterialSection {
    /// Name of the elastomer law, one of [`KNOWN_MATERIAL_MODELS`]. Kept as text so an
    /// unknown law gets a message listing the known ones.
    pub model: String,
    /// Small-strain shear modulus (kPa).
    pub shear_modulus_kpa: f64,
    /// Gent locking parameter `Jm` (dimensionless); required by, and only used by, `gent`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jm: Option<f64>,
    /// Mooney-Rivlin `C01` (kPa); required by, and only used by, `mooney-rivlin`, whose
    /// `C10` is then `shear_modulus_kpa / 2 - c01_kpa`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c01_kpa: Option<f64>,
}

/// One `[[fibers]]` table: a helical fiber family on the outer surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FiberSection {
    /// Angle from the hoop direction (degrees, -90 to 90); 0 = hoop, 90 = axial.
    pub angle_deg: f64,
    /// Young's modulus of the fiber (MPa).
    #[serde(default = "default_modulus_mpa")]
    pub modulus_mpa: f64,
    /// Fiber diameter (mm).
    #[serde(default = "default_diameter_mm")]
    pub diameter_mm: f64,
    /// Fiber length per unit reference surface area (mm/mm^2, i.e. per mm).
    #[serde(default = "default_density_per_mm")]
    pub density_per_mm: f64,
}

impl FiberSection {
    /// A family at `angle_deg` with the paper's Kevlar defaults.
    pub fn kevlar(angle_deg: f64) -> Self {
        Self {
            angle_deg,
            modulus_mpa: DEFAULT_FIBER_MODULUS_MPA,
            diameter_mm: DEFAULT_FIBER_DIAMETER_MM,
            density_per_mm: DEFAULT_FIBER_DENSITY_PER_MM,
        }
    }
}

/// `[tube]` of an actuator description: a rigid tube the segment may press against.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TubeSection {
    /// Inner radius of the tube (mm); at least the segment's outer radius.
    pub inner_radius_mm: f64,
}

fn default_modulus_mpa() -> f64 {
    DEFAULT_FIBER_MODULUS_MPA
}
fn default_diameter_mm() -> f64 {
    DEFAULT_FIBER_DIAMETER_MM
}
fn default_density_per_mm() -> f64 {
    DEFAULT_FIBER_DENSITY_PER_MM
}

/// A parsed, checked actuator description.
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedActuator {
    /// The file as written (with defaults filled in).
    pub file: ActuatorFile,
    /// The same in SI, ready for `softworm_model::Actuator::new`.
    pub params: ActuatorParams,
    /// Keys that were present but not used; the caller decides how to show them.
    pub warnings: Vec<ActuatorWarning>,
}

/// Something in a valid file that was ignored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ActuatorWarning {
    /// A key the format does not define (often a typo).
    UnknownKey {
        /// Dotted path in file terms, e.g. `geometry.lenght_mm` or `fibers[2].angle`.
        path: String,
    },
    /// A key the format defines but the chosen elastomer law does not use.
    UnusedKey {
        /// Dotted path, e.g. `material.jm`.
        path: String,
        /// The law that ignores it.
        model: &'static str,
    },
}

impl fmt::Display for ActuatorWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnknownKey { path } => write!(f, "unknown key `{path}` ignored"),
            Self::UnusedKey { path, model } => {
                write!(f, "key `{path}` is not used by the {model} law; ignored")
            }
        }
    }
}

/// Where in the text a syntax or type error is (1-based; the column counts characters).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TextPosition {
    /// Line number, from 1.
    pub line: usize,
    /// Column number in characters, from 1.
    pub column: usize,
}

impl TextPosition {
    /// Position of byte `offset` in `text` (clamped to the text).
    pub fn of_offset(text: &str, offset: usize) -> Self {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        Self {
            line: before.matches('\n').count() + 1,
            column: before[line_start..].chars().count() + 1,
        }
    }
}

/// Why an actuator description was rejected. Every message is one line and names the
/// offending field in file terms (keys and units as written in the file).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ActuatorError {
    /// Not valid TOML, or a value of the wrong type, or a required key missing.
    #[error("{}{message}", position.map(|p| format!("line {}, column {}: ", p.line, p.column)).unwrap_or_default())]
    Syntax {
        /// Where, when the parser knows.
        position: Option<TextPosition>,
        /// What is wrong (one line), naming the field when it is known.
        message: String,
    },
    /// A value out of range.
    #[error("{field} {problem}")]
    Field {
        /// Dotted path in file terms, e.g. `geometry.wall_mm`.
        field: String,
        /// What is wrong with it, including the value given.
        problem: String,
    },
    /// No `[[fibers]]` table.
    #[error("fibers: at least one fiber family is required")]
    NoFibers,
    /// More `[[fibers]]` tables than the format allows.
    #[error("fibers: at most {max} fiber families are allowed, got {count}")]
    TooManyFibers {
        /// Number given.
        count: usize,
        /// Most allowed ([`MAX_FIBER_FAMILIES_IN_FILE`]).
        max: usize,
    },
    /// `material.model` names no known law.
    #[error(
        "material.model: unknown elastomer law {name:?} (known: {})",
        KNOWN_MATERIAL_MODELS.join(", ")
    )]
    UnknownMaterial {
        /// The name given.
        name: String,
    },
    /// The surrounding tube is narrower than the segment.
    #[error(
        "tube.inner_radius_mm ({}) is smaller than the segment's outer radius ({})",
        num(*.tube_inner_radius_mm),
        num(*.outer_radius_mm)
    )]
    TubeTooNarrow {
        /// Tube inner radius (mm).
        tube_inner_radius_mm: f64,
        /// Segment outer radius, inner radius + wall (mm).
        outer_radius_mm: f64,
    },
    /// The model rejected parameters this crate's own checks let through. Should not
    /// happen; kept as a backstop so a gap between the two sets of checks shows up as an
    /// error rather than as a model built from bad numbers.
    #[error("the model rejects this actuator: {0}")]
    Model(ParamError),
}

impl ActuatorError {
    fn field(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self::Field {
            field: field.into(),
            problem: problem.into(),
        }
    }
}

/// Parses and checks an actuator description.
///
/// Errors are one line: syntax and type errors as `line L, column C: <message>`, range
/// errors naming the field (`geometry.wall_mm must be a positive finite number, got -1`).
pub fn parse_actuator(text: &str) -> Result<ParsedActuator, ActuatorError> {
    let de = toml::Deserializer::parse(text).map_err(|e| toml_error(text, &e, ""))?;
    let mut warnings = Vec::new();
    let mut on_ignored = |path: serde_ignored::Path<'_>| {
        warnings.push(ActuatorWarning::UnknownKey {
            path: ignored_path(&path),
        });
    };
    // serde_ignored reports unknown keys; serde_path_to_error tells which field a type
    // error is in (toml's message alone says only "invalid type: ...").
    let parsed: Result<ActuatorFile, _> =
        serde_path_to_error::deserialize(serde_ignored::Deserializer::new(de, &mut on_ignored));
    let file = match parsed {
        Ok(f) => f,
        Err(e) => {
            let mut err = toml_error(text, e.inner(), &error_path(e.path()));
            // A missing key next to an unknown one is usually a typo: say both.
            if let ActuatorError::Syntax { message, .. } = &mut err {
                let unknown: Vec<String> = warnings
                    .iter()
                    .filter_map(|w| match w {
                        ActuatorWarning::UnknownKey { path } => Some(format!("`{path}`")),
                        _ => None,
                    })
                    .collect();
                if !unknown.is_empty() {
                    message.push_str(&format!(
                        " (unknown key {} in the file: a typo?)",
                        unknown.join(", ")
                    ));
                }
            }
            return Err(err);
        }
    };
    let params = file.to_params()?;
    warnings.extend(file.material.unused_keys());
    Ok(ParsedActuator {
        file,
        params,
        warnings,
    })
}

/// Writes an actuator description as TOML; [`parse_actuator`] reads it back to an equal
/// [`ActuatorFile`].
pub fn to_toml(file: &ActuatorFile) -> String {
    // The types hold only strings, floats, tables and arrays of tables, and `None`s are
    // skipped, so none of the serializer's failure cases (unsupported types, non-string
    // keys, bare `None`) can occur.
    toml::to_string(file).expect("an ActuatorFile always serializes to TOML")
}

impl ActuatorFile {
    /// Checks every value in file units and converts to the model's SI parameters.
    pub fn to_params(&self) -> Result<ActuatorParams, ActuatorError> {
        let g = &self.geometry;
        let inner_radius_mm = up_to("geometry.inner_radius_mm", g.inner_radius_mm, 1e3)?;
        let wall_mm = up_to("geometry.wall_mm", g.wall_mm, 1e3)?;
        let length_mm = up_to("geometry.length_mm", g.length_mm, 1e5)?;
        let elastomer = self.material.to_elastomer()?;
        if self.fibers.is_empty() {
            return Err(ActuatorError::NoFibers);
        }
        if self.fibers.len() > MAX_FIBER_FAMILIES_IN_FILE {
            return Err(ActuatorError::TooManyFibers {
                count: self.fibers.len(),
                max: MAX_FIBER_FAMILIES_IN_FILE,
            });
        }
        let mut fibers = Vec::with_capacity(self.fibers.len());
        for (i, f) in self.fibers.iter().enumerate() {
            let n = i + 1;
            if !(f.angle_deg.is_finite() && (-90.0..=90.0).contains(&f.angle_deg)) {
                return Err(ActuatorError::field(
                    format!("fibers[{n}].angle_deg"),
                    format!("must lie in [-90, 90], got {}", num(f.angle_deg)),
                ));
            }
            let modulus_mpa = up_to(&format!("fibers[{n}].modulus_mpa"), f.modulus_mpa, 1e7)?;
            let diameter_mm = up_to(&format!("fibers[{n}].diameter_mm"), f.diameter_mm, 1e2)?;
            let density_per_mm = up_to(
                &format!("fibers[{n}].density_per_mm"),
                f.density_per_mm,
                1e4,
            )?;
            fibers.push(FiberFamily {
                angle_rad: f.angle_deg.to_radians(),
                modulus_pa: converted(
                    &format!("fibers[{n}].modulus_mpa"),
                    modulus_mpa,
                    modulus_mpa * 1e6,
                )?,
                diameter_m: converted(
                    &format!("fibers[{n}].diameter_mm"),
                    diameter_mm,
                    mm_to_m(diameter_mm),
                )?,
                density_per_m: converted(
                    &format!("fibers[{n}].density_per_mm"),
                    density_per_mm,
                    density_per_mm * 1e3,
                )?,
                // Slack comes from `[effects]`, folded in by the model.
                slack_strain: 0.0,
            });
        }
        let geometry = Geometry {
            inner_radius_m: converted(
                "geometry.inner_radius_mm",
                inner_radius_mm,
                mm_to_m(inner_radius_mm),
            )?,
            wall_m: converted("geometry.wall_mm", wall_mm, mm_to_m(wall_mm))?,
            length_m: converted("geometry.length_mm", length_mm, mm_to_m(length_mm))?,
        };
        let tube = match self.tube {
            None => None,
            Some(t) => {
                let tube_mm = up_to("tube.inner_radius_mm", t.inner_radius_mm, 1e3)?;
                let outer_radius_mm = inner_radius_mm + wall_mm;
                if tube_mm < outer_radius_mm {
                    return Err(ActuatorError::TubeTooNarrow {
                        tube_inner_radius_mm: tube_mm,
                        outer_radius_mm,
                    });
                }
                // A tube exactly at the outer radius in mm can come out one rounding
                // below it in metres; the model would then reject what the file allows.
                let tube_m = converted("tube.inner_radius_mm", tube_mm, mm_to_m(tube_mm))?
                    .max(geometry.outer_radius_m());
                Some(Tube {
                    inner_radius_m: tube_m,
                })
            }
        };
        let ends = match self.ends.as_ref().map(|e| e.kind.as_str()) {
            None | Some("uniform") => Ends::Uniform,
            Some("plugged") => Ends::Plugged,
            Some(other) => {
                return Err(ActuatorError::field(
                    "ends.kind",
                    format!(
                        "must be one of \"uniform\" (the default) or \"plugged\", got \"{}\"",
                        other.escape_debug()
                    ),
                ));
            }
        };
        let params = ActuatorParams {
            geometry,
            elastomer,
            fibers,
            tube,
            contact_length_fraction: DEFAULT_CONTACT_LENGTH_FRACTION,
            ends,
            effects: self
                .effects
                .as_ref()
                .map(EffectsSection::to_effects)
                .unwrap_or_default(),
        };
        params.validate().map_err(|e| match e {
            ParamError::Invalid { field, reason } if field.starts_with("effects.") => {
                ActuatorError::field(field, reason)
            }
            ParamError::NotPositive { field, value } if field.starts_with("effects.") => {
                ActuatorError::field(field, format!("must be a positive number, got {value}"))
            }
            other => ActuatorError::Model(other),
        })?;
        Ok(params)
    }

    /// The description of given SI parameters, in file units, with no name.
    ///
    /// `contact_length_fraction` has no key in the format and is not kept (reading the
    /// file back gives [`DEFAULT_CONTACT_LENGTH_FRACTION`]), nor is a fiber slack that
    /// differs between families (the smallest is written, as `[effects]
    /// fiber_slack_strain`). Values are rounded to 13
    /// significant digits so that unit conversion noise (6.3500000000000005 mm) does not
    /// end up in files people read.
    pub fn from_params(params: &ActuatorParams) -> Self {
        let g = &params.geometry;
        // The format has fiber slack only in `[effects]`, for every family: a slack already
        // folded into the families (the same in all of them) goes back there.
        let mut effects = params.effects;
        if let Some(s) = params
            .fibers
            .iter()
            .map(|f| f.slack_strain)
            .reduce(f64::min)
        {
            effects.fiber_slack_strain += s;
        }
        let material = match params.elastomer {
            Elastomer::NeoHookean(m) => MaterialSection {
                model: "neo-hookean".into(),
                shear_modulus_kpa: tidy(m.shear_modulus_pa / 1e3),
                jm: None,
                c01_kpa: None,
            },
            Elastomer::Gent(m) => MaterialSection {
                model: "gent".into(),
                shear_modulus_kpa: tidy(m.shear_modulus_pa / 1e3),
                jm: Some(tidy(m.locking_jm)),
                c01_kpa: None,
            },
            Elastomer::MooneyRivlin(m) => MaterialSection {
                model: "mooney-rivlin".into(),
                shear_modulus_kpa: tidy(2.0 * (m.c10_pa + m.c01_pa) / 1e3),
                jm: None,
                c01_kpa: Some(tidy(m.c01_pa / 1e3)),
            },
        };
        Self {
            name: None,
            geometry: GeometrySection {
                inner_radius_mm: tidy(g.inner_radius_m * 1e3),
                wall_mm: tidy(g.wall_m * 1e3),
                length_mm: tidy(g.length_m * 1e3),
            },
            material,
            fibers: params
                .fibers
                .iter()
                .map(|f| FiberSection {
                    angle_deg: tidy(f.angle_rad.to_degrees()),
                    modulus_mpa: tidy(f.modulus_pa / 1e6),
                    diameter_mm: tidy(f.diameter_m * 1e3),
                    density_per_mm: tidy(f.density_per_m / 1e3),
                })
                .collect(),
            tube: params.tube.map(|t| TubeSection {
                inner_radius_mm: tidy(t.inner_radius_m * 1e3),
            }),
            // The default is left implicit, so uniform files stay as they were.
            ends: (params.ends != Ends::Uniform).then(|| EndsSection {
                kind: params.ends.name().into(),
            }),
            effects: EffectsSection::from_effects(&effects),
        }
    }
}

impl MaterialSection {
    fn to_elastomer(&self) -> Result<Elastomer, ActuatorError> {
        let mu_kpa = up_to("material.shear_modulus_kpa", self.shear_modulus_kpa, 1e7)?;
        let mu_pa = converted("material.shear_modulus_kpa", mu_kpa, mu_kpa * 1e3)?;
        match self.model.as_str() {
            "neo-hookean" => Ok(Elastomer::NeoHookean(NeoHookean {
                shear_modulus_pa: mu_pa,
            })),
            "gent" => {
                let jm = self.jm.ok_or_else(|| {
                    ActuatorError::field("material.jm", "is required for the gent law")
                })?;
                let jm = up_to("material.jm", jm, 1e6)?;
                Ok(Elastomer::Gent(Gent {
                    shear_modulus_pa: mu_pa,
                    locking_jm: jm,
                }))
            }
            "mooney-rivlin" => {
                let c01_kpa = self.c01_kpa.ok_or_else(|| {
                    ActuatorError::field(
                        "material.c01_kpa",
                        "is required for the mooney-rivlin law",
                    )
                })?;
                if !(c01_kpa.is_finite() && c01_kpa >= 0.0) {
                    return Err(ActuatorError::field(
                        "material.c01_kpa",
                        format!("must be a finite number >= 0, got {}", num(c01_kpa)),
                    ));
                }
                let half_mu_kpa = mu_kpa / 2.0;
                if c01_kpa > half_mu_kpa {
                    return Err(ActuatorError::field(
                        "material.c01_kpa",
                        format!(
                            "must not exceed shear_modulus_kpa / 2 = {} \
                             (c10 = mu/2 - c01 would be negative), got {}",
                            num(half_mu_kpa),
                            num(c01_kpa)
                        ),
                    ));
                }
                // In Pa from the Pa modulus, so c10 + c01 = mu/2 holds after rounding too.
                let c01_pa = c01_kpa * 1e3;
                Ok(Elastomer::MooneyRivlin(MooneyRivlin {
                    c10_pa: (mu_pa / 2.0 - c01_pa).max(0.0),
                    c01_pa,
                }))
            }
            other => Err(ActuatorError::UnknownMaterial {
                name: other.to_owned(),
            }),
        }
    }

    /// Law-specific keys given for a law that does not use them.
    fn unused_keys(&self) -> Vec<ActuatorWarning> {
        let model: &'static str = match self.model.as_str() {
            "neo-hookean" => "neo-hookean",
            "gent" => "gent",
            "mooney-rivlin" => "mooney-rivlin",
            _ => return Vec::new(),
        };
        let mut out = Vec::new();
        if self.jm.is_some() && model != "gent" {
            out.push(ActuatorWarning::UnusedKey {
                path: "material.jm".into(),
                model,
            });
        }
        if self.c01_kpa.is_some() && model != "mooney-rivlin" {
            out.push(ActuatorWarning::UnusedKey {
                path: "material.c01_kpa".into(),
                model,
            });
        }
        out
    }
}

fn positive(field: &str, value: f64) -> Result<f64, ActuatorError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ActuatorError::field(
            field,
            format!("must be a positive finite number, got {}", num(value)),
        ))
    }
}

/// [`positive`] and at most `max` in the file's unit: far above any real actuator (a
/// 100 m segment, a 1 m bore, a 10 GPa elastomer, a 10 TPa fiber, a Gent `Jm` of a
/// million, where the law is the neo-Hookean), and low enough that the model's volumes,
/// forces and energies stay finite, so the message names the key rather than the model
/// failing later.
fn up_to(field: &str, value: f64, max: f64) -> Result<f64, ActuatorError> {
    let v = positive(field, value)?;
    if v <= max {
        Ok(v)
    } else {
        Err(ActuatorError::field(
            field,
            format!(
                "must be at most {} (no actuator comes near it), got {}",
                num(max),
                num(value)
            ),
        ))
    }
}

/// Checks that a value converted to SI is still a positive finite number: a file value
/// such as `1e305` MPa is finite but overflows in Pa, and the message should name the
/// file's field rather than the model's.
fn converted(field: &str, file_value: f64, si_value: f64) -> Result<f64, ActuatorError> {
    if si_value.is_finite() && si_value > 0.0 {
        Ok(si_value)
    } else {
        Err(ActuatorError::field(
            field,
            format!(
                "is out of the representable range once converted to SI units, got {}",
                num(file_value)
            ),
        ))
    }
}

/// Millimetres to metres. Dividing (correctly rounded) rather than multiplying by the
/// inexact `1e-3` keeps `6.35` mm equal to the literal `6.35e-3` m in practice.
fn mm_to_m(mm: f64) -> f64 {
    mm / 1e3
}

/// A number for a message: plain where that is short, in exponent form where plain
/// would be hundreds of digits (`1e305`). Both forms read back to the same value.
pub(crate) fn num(x: f64) -> String {
    let a = x.abs();
    if !x.is_finite() || a == 0.0 || (1e-5..1e16).contains(&a) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Rounds to 13 significant digits (see [`ActuatorFile::from_params`]).
fn tidy(x: f64) -> f64 {
    if !x.is_finite() {
        return x;
    }
    format!("{x:.12e}").parse().unwrap_or(x)
}

/// A toml error as one line, with the field path when known.
fn toml_error(text: &str, e: &toml::de::Error, path: &str) -> ActuatorError {
    let mut message = crate::one_line(e.message());
    // serde names the Rust type a table was expected to become; the file's reader
    // knows it as a table.
    if let Some(i) = message.find("expected struct ") {
        message.replace_range(i.., "expected a table");
    }
    // The parser does not say which key is duplicated; the span does.
    if message == "duplicate key"
        && let Some(key) = e.span().and_then(|s| text.get(s))
        && !key.is_empty()
        && key.len() <= 100
    {
        message = format!("duplicate key `{}`", crate::one_line(key));
    }
    let message = match message
        .strip_prefix("missing field `")
        .and_then(|m| m.strip_suffix('`'))
    {
        Some(key) if path.is_empty() => format!("{key} is required"),
        Some(key) => format!("{path}.{key} is required"),
        None if path.is_empty() => message,
        None => format!("{path}: {message}"),
    };
    ActuatorError::Syntax {
        position: e.span().map(|s| TextPosition::of_offset(text, s.start)),
        message,
    }
}

/// A TOML key as it would be written in a dotted path: bare if it can be, else quoted
/// (which also keeps control characters from breaking the one-line messages).
fn key_text(key: &str) -> String {
    let bare = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if bare {
        key.to_owned()
    } else {
        format!("{key:?}")
    }
}

fn push_key(out: &mut String, key: &str) {
    if !out.is_empty() {
        out.push('.');
    }
    out.push_str(&key_text(key));
}

/// Path of a deserialization error, e.g. `fibers[1].angle_deg` (families from 1).
fn error_path(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for segment in path.iter() {
        match segment {
            Segment::Seq { index } => out.push_str(&format!("[{}]", index + 1)),
            Segment::Map { key } => push_key(&mut out, key),
            Segment::Enum { variant } => push_key(&mut out, variant),
            Segment::Unknown => push_key(&mut out, "?"),
        }
    }
    out
}

/// Path of an ignored key, in the same notation as [`error_path`].
fn ignored_path(path: &serde_ignored::Path<'_>) -> String {
    use serde_ignored::Path;
    match path {
        Path::Root => String::new(),
        Path::Seq { parent, index } => format!("{}[{}]", ignored_path(parent), index + 1),
        Path::Map { parent, key } => {
            let mut out = ignored_path(parent);
            push_key(&mut out, key);
            out
        }
        Path::Some { parent }
        | Path::NewtypeStruct { parent }
        | Path::NewtypeVariant { parent } => ignored_path(parent),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const PAPER: &str = r#"
# paper characterisation actuator, two families
name = "paper 3/-3"

[geometry]
inner_radius_mm = 6.35
wall_mm = 2.0
length_mm = 165.0

[material]
model = "neo-hookean"
shear_modulus_kpa = 240.0

[[fibers]]
angle_deg = 3.0

[[fibers]]
angle_deg = -3.0
modulus_mpa = 31067.0
diameter_mm = 0.1778
density_per_mm = 0.36

[tube]
inner_radius_mm = 9.0
"#;

    /// Replaces the line starting with `key =` (the first one) in the paper file.
    fn with_line(key: &str, line: &str) -> String {
        let mut done = false;
        PAPER
            .lines()
            .map(|l| {
                if !done && l.starts_with(&format!("{key} =")) {
                    done = true;
                    line.to_owned()
                } else {
                    l.to_owned()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn err(text: &str) -> String {
        let e = parse_actuator(text)
            .expect_err("should be rejected")
            .to_string();
        assert!(!e.contains('\n'), "multi-line message: {e:?}");
        e
    }

    #[test]
    fn good_file_converts_to_si() {
        let p = parse_actuator(PAPER).unwrap();
        assert!(p.warnings.is_empty(), "{:?}", p.warnings);
        assert_eq!(p.file.name.as_deref(), Some("paper 3/-3"));
        let g = p.params.geometry;
        assert_eq!(g.inner_radius_m, 6.35e-3);
        assert_eq!(g.wall_m, 2e-3);
        assert_eq!(g.length_m, 165e-3);
        assert_eq!(p.params.elastomer, Elastomer::neo_hookean(240e3));
        assert_eq!(p.params.fibers.len(), 2);
        // Defaults of the first family equal the explicit values of the second, and
        // both are the model's own Kevlar.
        assert_eq!(p.params.fibers[0], FiberFamily::kevlar(3.0));
        assert_eq!(p.params.fibers[1], FiberFamily::kevlar(-3.0));
        assert_eq!(
            p.params.tube,
            Some(Tube {
                inner_radius_m: 9e-3
            })
        );
        assert_eq!(p.params.contact_length_fraction, 2.0 / 3.0);
    }

    #[test]
    fn integers_are_accepted_for_floats() {
        let p = parse_actuator(&with_line("wall_mm", "wall_mm = 2")).unwrap();
        assert_eq!(p.params.geometry.wall_m, 2e-3);
    }

    #[test]
    fn round_trip_through_toml() {
        let p = parse_actuator(PAPER).unwrap();
        let text = to_toml(&p.file);
        let again = parse_actuator(&text).unwrap();
        assert_eq!(again.file, p.file);
        assert_eq!(again.params, p.params);
        assert!(again.warnings.is_empty());
    }

    #[test]
    fn ends_default_to_uniform_and_plugged_is_read() {
        assert_eq!(parse_actuator(PAPER).unwrap().params.ends, Ends::Uniform);
        let with = |kind: &str| format!("{PAPER}\n[ends]\nkind = \"{kind}\"\n");
        assert_eq!(
            parse_actuator(&with("uniform")).unwrap().params.ends,
            Ends::Uniform
        );
        let plugged = parse_actuator(&with("plugged")).unwrap();
        assert_eq!(plugged.params.ends, Ends::Plugged);
        assert!(plugged.warnings.is_empty(), "{:?}", plugged.warnings);
        // Written back, read again: the same.
        let back = ActuatorFile::from_params(&plugged.params);
        assert_eq!(back.ends.as_ref().map(|e| e.kind.as_str()), Some("plugged"));
        assert_eq!(
            parse_actuator(&to_toml(&back)).unwrap().params,
            plugged.params
        );
        // An empty [ends] table is the default.
        let empty = parse_actuator(&format!("{PAPER}\n[ends]\n")).unwrap();
        assert_eq!(empty.params.ends, Ends::Uniform);
    }

    #[test]
    fn unknown_end_kinds_are_refused_with_the_allowed_ones() {
        let e = parse_actuator(&format!("{PAPER}\n[ends]\nkind = \"clamped\"\n"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ends.kind")
                && e.contains("\"uniform\"")
                && e.contains("\"plugged\"")
                && e.contains("\"clamped\""),
            "{e}"
        );
    }

    #[test]
    fn round_trip_through_params() {
        let p = parse_actuator(PAPER).unwrap();
        let back = ActuatorFile::from_params(&p.params);
        assert_eq!(
            back,
            ActuatorFile {
                name: None,
                ..p.file.clone()
            }
        );
        for elastomer in [
            Elastomer::Gent(Gent {
                shear_modulus_pa: 250e3,
                locking_jm: 40.0,
            }),
            Elastomer::MooneyRivlin(MooneyRivlin {
                c10_pa: 100e3,
                c01_pa: 20e3,
            }),
        ] {
            let params = ActuatorParams {
                elastomer,
                ..p.params.clone()
            };
            let file = ActuatorFile::from_params(&params);
            let again = parse_actuator(&to_toml(&file)).unwrap();
            assert_eq!(again.file, file);
            match (again.params.elastomer, elastomer) {
                (Elastomer::MooneyRivlin(a), Elastomer::MooneyRivlin(b)) => {
                    assert!(
                        (a.c10_pa - b.c10_pa).abs() < 1e-6 && (a.c01_pa - b.c01_pa).abs() < 1e-6
                    );
                }
                (a, b) => assert_eq!(a, b),
            }
        }
    }

    #[test]
    fn other_laws() {
        let gent = with_line("model", "model = \"gent\"\njm = 30");
        match parse_actuator(&gent).unwrap().params.elastomer {
            Elastomer::Gent(g) => {
                assert_eq!(g.shear_modulus_pa, 240e3);
                assert_eq!(g.locking_jm, 30.0);
            }
            e => panic!("not gent: {e:?}"),
        }
        let mr = with_line("model", "model = \"mooney-rivlin\"\nc01_kpa = 20");
        match parse_actuator(&mr).unwrap().params.elastomer {
            Elastomer::MooneyRivlin(m) => {
                assert_eq!(m.c01_pa, 20e3);
                assert_eq!(m.c10_pa, 100e3);
            }
            e => panic!("not mooney-rivlin: {e:?}"),
        }
    }

    #[test]
    fn a_missing_key_next_to_an_unknown_one_suggests_the_typo() {
        let text = "[geometry]\ninner_radius_mm = 3\nwall_mm = 1\nlength_mm = 25\n\
                    [material]\nmodel = \"neo-hookean\"\nshear_modulus_kp = 240\n\
                    [[fibers]]\nangle_deg = 70\n";
        let e = parse_actuator(text).unwrap_err().to_string();
        assert!(
            e.contains("shear_modulus_kpa is required")
                && e.contains("unknown key `material.shear_modulus_kp`"),
            "{e}"
        );
    }

    #[test]
    fn unknown_and_unused_keys_are_warnings() {
        let text = with_line("length_mm", "lenght_mm = 165.0\nlength_mm = 165.0")
            + "\ncolour = \"blue\"\n[extra]\nx = 1\n";
        let text = text.replace(
            "density_per_mm = 0.36",
            "density_per_mm = 0.36\n\"odd key\" = 1",
        );
        let text = text.replace(
            "shear_modulus_kpa = 240.0",
            "shear_modulus_kpa = 240.0\njm = 3",
        );
        let p = parse_actuator(&text).unwrap();
        let shown: Vec<String> = p.warnings.iter().map(|w| w.to_string()).collect();
        assert!(
            shown.contains(&"unknown key `geometry.lenght_mm` ignored".to_owned()),
            "{shown:?}"
        );
        assert!(
            shown.contains(&"unknown key `fibers[2].\"odd key\"` ignored".to_owned()),
            "{shown:?}"
        );
        assert!(
            shown.contains(&"unknown key `tube.colour` ignored".to_owned()),
            "{shown:?}"
        );
        assert!(
            shown.contains(&"unknown key `extra` ignored".to_owned()),
            "{shown:?}"
        );
        assert!(
            shown.contains(
                &"key `material.jm` is not used by the neo-hookean law; ignored".to_owned()
            ),
            "{shown:?}"
        );
        assert_eq!(shown.len(), 5, "{shown:?}");
    }

    #[test]
    fn range_errors_name_the_field() {
        let cases = [
            (
                with_line("wall_mm", "wall_mm = -1"),
                "geometry.wall_mm must be a positive finite number, got -1",
            ),
            (
                with_line("wall_mm", "wall_mm = nan"),
                "geometry.wall_mm must be a positive finite number, got NaN",
            ),
            (
                with_line("length_mm", "length_mm = inf"),
                "geometry.length_mm must be a positive finite number, got inf",
            ),
            (
                with_line("inner_radius_mm", "inner_radius_mm = 0"),
                "geometry.inner_radius_mm must be a positive finite number, got 0",
            ),
            (
                with_line("shear_modulus_kpa", "shear_modulus_kpa = -inf"),
                "material.shear_modulus_kpa must be a positive finite number, got -inf",
            ),
            (
                with_line("angle_deg", "angle_deg = 120"),
                "fibers[1].angle_deg must lie in [-90, 90], got 120",
            ),
            (
                PAPER.replace("angle_deg = -3.0", "angle_deg = -90.5"),
                "fibers[2].angle_deg must lie in [-90, 90], got -90.5",
            ),
            (
                with_line("angle_deg", "angle_deg = nan"),
                "fibers[1].angle_deg must lie in [-90, 90], got NaN",
            ),
            (
                with_line("modulus_mpa", "modulus_mpa = 0"),
                "fibers[2].modulus_mpa must be a positive finite number, got 0",
            ),
            (
                with_line("diameter_mm", "diameter_mm = -0.1"),
                "fibers[2].diameter_mm must be a positive finite number, got -0.1",
            ),
            (
                with_line("density_per_mm", "density_per_mm = nan"),
                "fibers[2].density_per_mm must be a positive finite number, got NaN",
            ),
            (
                PAPER.replace("inner_radius_mm = 9.0", "inner_radius_mm = 8.0"),
                "tube.inner_radius_mm (8) is smaller than the segment's outer radius (8.35)",
            ),
            (
                PAPER.replace("inner_radius_mm = 9.0", "inner_radius_mm = -8.0"),
                "tube.inner_radius_mm must be a positive finite number, got -8",
            ),
            (
                with_line("model", "model = \"rubber\""),
                "material.model: unknown elastomer law \"rubber\" (known: neo-hookean, gent, mooney-rivlin)",
            ),
            (
                with_line("model", "model = \"gent\""),
                "material.jm is required for the gent law",
            ),
            (
                with_line("model", "model = \"gent\"\njm = -2"),
                "material.jm must be a positive finite number, got -2",
            ),
            (
                with_line("model", "model = \"mooney-rivlin\""),
                "material.c01_kpa is required for the mooney-rivlin law",
            ),
            (
                with_line("model", "model = \"mooney-rivlin\"\nc01_kpa = -1"),
                "material.c01_kpa must be a finite number >= 0, got -1",
            ),
            (
                with_line("model", "model = \"mooney-rivlin\"\nc01_kpa = 150"),
                "material.c01_kpa must not exceed shear_modulus_kpa / 2 = 120 (c10 = mu/2 - c01 would be negative), got 150",
            ),
        ];
        for (text, expected) in cases {
            assert_eq!(err(&text), expected);
        }
    }

    #[test]
    fn tube_radius_in_mm_as_in_the_brief() {
        let text = "[geometry]\ninner_radius_mm = 3\nwall_mm = 1\nlength_mm = 20\n\
                    [material]\nmodel = \"neo-hookean\"\nshear_modulus_kpa = 240\n\
                    [[fibers]]\nangle_deg = 70\n[tube]\ninner_radius_mm = 3.5\n";
        assert_eq!(
            err(text),
            "tube.inner_radius_mm (3.5) is smaller than the segment's outer radius (4)"
        );
        // A tube exactly at the outer radius touches at rest: allowed.
        let touching = text.replace("inner_radius_mm = 3.5", "inner_radius_mm = 4");
        assert!(parse_actuator(&touching).is_ok());
    }

    #[test]
    fn fiber_count_errors() {
        let none: String = PAPER.split("[[fibers]]").next().unwrap().to_owned();
        assert_eq!(err(&none), "fibers: at least one fiber family is required");
        let three = PAPER.replace("[tube]", "[[fibers]]\nangle_deg = 10\n[tube]");
        assert_eq!(
            err(&three),
            "fibers: at most 2 fiber families are allowed, got 3"
        );
    }

    #[test]
    fn syntax_and_type_errors_have_a_position() {
        let e = err("[geometry\ninner_radius_mm = 1");
        assert!(e.starts_with("line 1, column "), "{e}");

        let e = err(&with_line("wall_mm", "wall_mm = \"two\""));
        assert!(
            e.starts_with("line 7, column 11: geometry.wall_mm: invalid type"),
            "{e}"
        );

        let e = err(&with_line("wall_mm", "wall_mm = "));
        assert!(e.starts_with("line 7, column "), "{e}");

        let e = err(&with_line("wall_mm", ""));
        assert!(e.ends_with("geometry.wall_mm is required"), "{e}");
        assert!(e.starts_with("line "), "{e}");

        let e = err(&PAPER.replace("angle_deg = -3.0", ""));
        assert!(e.ends_with("fibers[2].angle_deg is required"), "{e}");

        let e = err(&PAPER.replace(
            "[material]\nmodel = \"neo-hookean\"\nshear_modulus_kpa = 240.0",
            "",
        ));
        assert!(e.ends_with("material is required"), "{e}");

        let e = err(&with_line("model", "model = 3"));
        assert!(e.contains("material.model: invalid type: integer"), "{e}");

        let e = err("fibers = 3\n");
        assert!(e.starts_with("line 1, column "), "{e}");

        let e = err(&(PAPER.to_owned() + "\n[geometry]\nwall_mm = 1\n"));
        assert_eq!(e, "line 26, column 2: duplicate key `geometry`");

        let e = err(&with_line("wall_mm", "wall_mm = 2.0\nwall_mm = 3.0"));
        assert_eq!(e, "line 8, column 1: duplicate key `wall_mm`");

        let e = err("geometry = 3\n");
        assert_eq!(
            e,
            "line 1, column 12: geometry: invalid type: integer `3`, expected a table"
        );
    }

    #[test]
    fn position_counts_characters() {
        let text = "a = 1\nµµ = x";
        assert_eq!(
            TextPosition::of_offset(text, 0),
            TextPosition { line: 1, column: 1 }
        );
        assert_eq!(
            TextPosition::of_offset(text, 6),
            TextPosition { line: 2, column: 1 }
        );
        // Byte 11 (the `=`) comes after two two-byte characters and a space.
        assert_eq!(
            TextPosition::of_offset(text, 11),
            TextPosition { line: 2, column: 4 }
        );
        // Offsets inside a character or past the end are clamped, not a panic.
        assert_eq!(TextPosition::of_offset(text, 7).line, 2);
        assert_eq!(TextPosition::of_offset(text, 1000).line, 2);
    }

    #[test]
    fn control_characters_do_not_break_messages() {
        let e = err(&with_line("model", "model = \"rub\\nber\""));
        assert_eq!(
            e,
            "material.model: unknown elastomer law \"rub\\nber\" (known: neo-hookean, gent, mooney-rivlin)"
        );
        let text = PAPER.to_owned() + "\"a\\nb\" = 1\n";
        let p = parse_actuator(&text).unwrap();
        assert_eq!(p.warnings.len(), 1);
        assert!(!p.warnings[0].to_string().contains('\n'));
    }

    fn file_with(values: [f64; 9], model: &str) -> String {
        let [ir, wall, len, mu, extra, angle, modulus, diameter, tube] = values;
        // `{:?}` writes floats TOML can read back (`NaN` and `inf` are rewritten below).
        let num = |x: f64| {
            if x.is_nan() {
                "nan".to_owned()
            } else if x.is_infinite() {
                if x > 0.0 {
                    "inf".to_owned()
                } else {
                    "-inf".to_owned()
                }
            } else {
                format!("{x:?}")
            }
        };
        format!(
            "[geometry]\ninner_radius_mm = {}\nwall_mm = {}\nlength_mm = {}\n\
             [material]\nmodel = \"{model}\"\nshear_modulus_kpa = {}\njm = {}\nc01_kpa = {}\n\
             [[fibers]]\nangle_deg = {}\nmodulus_mpa = {}\ndiameter_mm = {}\n\
             [tube]\ninner_radius_mm = {}\n",
            num(ir),
            num(wall),
            num(len),
            num(mu),
            num(extra),
            num(extra),
            num(angle),
            num(modulus),
            num(diameter),
            num(tube),
        )
    }

    fn any_number() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-0.0),
            Just(f64::MIN_POSITIVE),
            Just(f64::MAX),
            -200.0..200.0f64,
            any::<f64>(),
        ]
    }

    #[test]
    fn effects_table_round_trips_and_reaches_the_model() {
        let text = PAPER.to_owned()
            + "[effects]\nidentified = \"sensor_offset\"\nsensor_offset_kpa = 2.5\nfiber_angle_offset_deg = 5.0\n";
        let p = parse_actuator(&text).unwrap();
        assert!(p.warnings.is_empty(), "{:?}", p.warnings);
        assert!((p.params.effects.sensor_offset_pa - 2500.0).abs() < 1e-9);
        assert!((p.params.effects.fiber_angle_offset_rad - 5f64.to_radians()).abs() < 1e-12);
        let back = parse_actuator(&to_toml(&ActuatorFile::from_params(&p.params))).unwrap();
        assert_eq!(back.params.effects, p.params.effects);
        // Without the table nothing is added.
        assert!(parse_actuator(PAPER).unwrap().params.effects.is_nominal());
        let e = err(&(PAPER.to_owned() + "[effects]\nrelaxation_fraction = 1.5\n"));
        assert!(e.contains("effects.relaxation_fraction"), "{e}");
        // A typo in [effects] would silently drop an effect: refused, naming the key.
        let e = err(&(PAPER.to_owned() + "[effects]\nlag_tme_s = 0.1\n"));
        assert!(e.contains("lag_tme_s"), "{e}");
    }

    #[test]
    fn fiber_slack_is_read_checked_and_written_back() {
        let text = PAPER.to_owned() + "[effects]\nfiber_slack_strain = 0.02\n";
        let p = parse_actuator(&text).unwrap();
        assert_eq!(p.params.effects.fiber_slack_strain, 0.02);
        let file = ActuatorFile::from_params(&p.params);
        assert!(to_toml(&file).contains("fiber_slack_strain = 0.02"));
        let back = parse_actuator(&to_toml(&file)).unwrap();
        assert_eq!(back.params.effects, p.params.effects);
        // Folded into the families (as the model solves it), it is written back the same.
        let folded = softworm_model::Effects::fold_static(&p.params);
        assert_eq!(folded.effects.fiber_slack_strain, 0.0);
        let refolded = parse_actuator(&to_toml(&ActuatorFile::from_params(&folded))).unwrap();
        assert_eq!(refolded.params.effects.fiber_slack_strain, 0.02);
        for bad in ["0.1", "-0.01", "nan", "5.0"] {
            let e = err(&(PAPER.to_owned() + "[effects]\nfiber_slack_strain = " + bad + "\n"));
            assert!(e.contains("effects.fiber_slack_strain"), "{bad}: {e}");
        }
        // A misspelt key is still refused.
        let e = err(&(PAPER.to_owned() + "[effects]\nfiber_slack = 0.02\n"));
        assert!(e.contains("fiber_slack"), "{e}");
    }

    #[test]
    fn a_modulus_scale_round_trips_and_is_checked() {
        let p = parse_actuator(&(PAPER.to_owned() + "[effects]\nmodulus_scale = 0.8\n")).unwrap();
        assert_eq!(p.params.effects.modulus_scale, 0.8);
        let file = ActuatorFile::from_params(&p.params);
        assert_eq!(file.effects.and_then(|e| e.modulus_scale), Some(0.8));
        let back = parse_actuator(&to_toml(&file)).unwrap();
        assert_eq!(back.params.effects, p.params.effects);
        // The declared modulus is what the file says; the scale is applied by the model.
        assert_eq!(
            back.params
                .get(softworm_model::FitParameter::ShearModulusPa),
            p.params.get(softworm_model::FitParameter::ShearModulusPa)
        );
        let e = err(&(PAPER.to_owned() + "[effects]\nmodulus_scale = 0.05\n"));
        assert!(e.contains("effects.modulus_scale"), "{e}");
    }

    proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in any::<String>()) {
            if let Err(e) = parse_actuator(&text) {
                prop_assert!(!e.to_string().contains('\n'));
            }
        }

        #[test]
        fn toml_like_text_never_panics(text in "[\\[\\]a-z_=\"0-9.\\n -]{0,200}") {
            if let Err(e) = parse_actuator(&text) {
                prop_assert!(!e.to_string().contains('\n'));
            }
        }

        #[test]
        fn arbitrary_numbers_never_panic(
            values in proptest::array::uniform9(any_number()),
            model in prop_oneof![Just("neo-hookean"), Just("gent"), Just("mooney-rivlin")],
        ) {
            let text = file_with(values, model);
            match parse_actuator(&text) {
                Ok(p) => {
                    // Whatever passes the file checks is a model the solver accepts.
                    prop_assert!(p.params.validate().is_ok());
                    // Extreme but valid values may still give a model that cannot be
                    // built (e.g. an unstable rest state); that must be an error, not
                    // a panic.
                    if let Err(e) = softworm_model::Actuator::new(p.params, softworm_model::Numerics::default()) {
                        prop_assert!(!e.to_string().contains('\n'));
                    }
                }
                Err(e) => prop_assert!(!e.to_string().contains('\n')),
            }
        }

        #[test]
        fn valid_files_round_trip(
            ir in 0.1..50.0f64, wall in 0.1..10.0f64, len in 1.0..500.0f64,
            mu in 1.0..5000.0f64, angle in -90.0..=90.0f64, tube_gap in 0.0..5.0f64,
        ) {
            let file = ActuatorFile {
                name: Some("p".into()),
                geometry: GeometrySection { inner_radius_mm: ir, wall_mm: wall, length_mm: len },
                material: MaterialSection { model: "neo-hookean".into(), shear_modulus_kpa: mu, jm: None, c01_kpa: None },
                fibers: vec![FiberSection::kevlar(angle)],
                tube: Some(TubeSection { inner_radius_mm: ir + wall + tube_gap }),
                ends: None,
                effects: None,
            };
            let parsed = parse_actuator(&to_toml(&file));
            prop_assert!(parsed.is_ok(), "{:?}", parsed);
            prop_assert_eq!(parsed.unwrap().file, file);
        }
    }
}
