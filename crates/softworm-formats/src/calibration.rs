//! The calibration report (format section 4): what the calibration command writes with
//! `--json FILE`.
//!
//! Keys are the format's; further keys may be added by a writer and are kept when a report
//! is read and written again ([`CalibrationReport::extra`]). An RMS value is `null` for an
//! output the data did not measure. Reading checks the `format` tag: version 1 (one effect)
//! and version 2 (section 4b: several effects, [`CalibrationReport::identified_effects`])
//! are read; any other version is refused rather than misread.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The `format` value this module reads and writes.
pub const REPORT_FORMAT: &str = "calibration-report/1";
/// The `format` tag of version 2 (several effects at once), what softworm writes.
pub const REPORT_FORMAT_V2: &str = "calibration-report/2";

/// The physical effects a calibration can identify (`identified_effect`, `candidates[].effect`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Effect {
    /// The nominal model explains the data.
    None,
    /// Gent elastomer (strain stiffening) instead of neo-Hookean.
    Gent,
    /// Viscoelastic relaxation: loading and unloading differ.
    Hysteresis,
    /// The fibers lie at another angle than declared.
    FiberAngleOffset,
    /// The pressure sensor reads with an offset.
    SensorOffset,
    /// The supply line delays the actuator's pressure behind the manifold's.
    PneumaticLag,
    /// The elastomer's modulus changes over the run.
    ModulusDrift,
    /// The fibers are slack until a threshold stretch.
    FiberSlack,
    /// The actuator leaks.
    Leak,
    /// Two or more effects at once (version 2: they are listed in `identified_effects`).
    Combined,
    /// A residual stands out that no candidate explains.
    Unexplained,
}

impl Effect {
    /// Every effect, in the format's order.
    pub const ALL: [Effect; 11] = [
        Effect::None,
        Effect::Gent,
        Effect::Hysteresis,
        Effect::FiberAngleOffset,
        Effect::SensorOffset,
        Effect::PneumaticLag,
        Effect::ModulusDrift,
        Effect::FiberSlack,
        Effect::Leak,
        Effect::Combined,
        Effect::Unexplained,
    ];

    /// The name in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            Effect::None => "none",
            Effect::Gent => "gent",
            Effect::Hysteresis => "hysteresis",
            Effect::FiberAngleOffset => "fiber_angle_offset",
            Effect::SensorOffset => "sensor_offset",
            Effect::PneumaticLag => "pneumatic_lag",
            Effect::ModulusDrift => "modulus_drift",
            Effect::FiberSlack => "fiber_slack",
            Effect::Leak => "leak",
            Effect::Combined => "combined",
            Effect::Unexplained => "unexplained",
        }
    }
}

/// Root-mean-square residuals per output (`null` when the data did not measure it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RmsByOutput {
    /// Of `axial_stretch` (dimensionless).
    pub axial_stretch: Option<f64>,
    /// Of `radial_stretch` (dimensionless).
    pub radial_stretch: Option<f64>,
    /// Of `twist_rad_per_m` (rad/m).
    pub twist_rad_per_m: Option<f64>,
}

/// One effect of the chosen model (version 2, `identified_effects`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IdentifiedEffect {
    /// The effect.
    pub effect: Effect,
    /// Its fitted parameters, by name with unit suffix.
    pub parameters: BTreeMap<String, f64>,
    /// One-sigma standard errors of those parameters (a parameter without one is absent).
    #[serde(default)]
    pub standard_errors: BTreeMap<String, f64>,
    /// Held-out RMS of the chosen model with this effect alone removed (and the rest
    /// refitted): how much it contributes.
    pub heldout_rms_without: RmsByOutput,
    /// Any further keys a writer added (softworm: `convention`).
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// One model the calibration tried: one effect (version 1) or a set of them (version 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Version 1: the effect. Version 2 keeps it beside `effects` for a single-effect
    /// candidate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effect: Option<Effect>,
    /// Version 2: the set of effects of this model.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub effects: Vec<Effect>,
    /// Held-out RMS with this effect fitted, relative to the nominal model's (1 = no gain).
    pub heldout_rms_normalized: f64,
    /// Bayesian information criterion of the fit (lower is better).
    pub bic: f64,
    /// Any further keys a writer added.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// A calibration report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// [`REPORT_FORMAT`] or [`REPORT_FORMAT_V2`].
    pub format: String,
    /// The effect found (or `none` / `unexplained`; `combined` for two or more in version 2).
    pub identified_effect: Effect,
    /// Version 2: every effect of the chosen model, strongest first (empty for `none`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identified_effects: Option<Vec<IdentifiedEffect>>,
    /// Its fitted parameters, by name with unit suffix (e.g. `relaxation_time_s`); in
    /// version 2 the union of the identified effects' parameters.
    pub parameters: BTreeMap<String, f64>,
    /// Version 2: the measurement noise the analysis estimated, per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<RmsByOutput>,
    /// The nominal model with the declared actuator, on the fitting data.
    pub rms_before: RmsByOutput,
    /// With the identified effect added and fitted, on the fitting data.
    pub rms_after: RmsByOutput,
    /// The nominal model on data not used for fitting.
    pub heldout_rms_before: RmsByOutput,
    /// The fitted model on data not used for fitting.
    pub heldout_rms_after: RmsByOutput,
    /// Every effect tried.
    pub candidates: Vec<Candidate>,
    /// Any further keys a writer added.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// Why a report could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// Not JSON, or not the report's shape.
    #[error("calibration report: {0}")]
    Json(String),
    /// Another format or version.
    #[error(
        "calibration report: format is {found:?}, this softworm reads {REPORT_FORMAT:?} and {REPORT_FORMAT_V2:?}"
    )]
    Format {
        /// The `format` found.
        found: String,
    },
    /// A number JSON cannot carry.
    #[error("calibration report: {what} is {value}, which JSON cannot carry")]
    NotFinite {
        /// Which value.
        what: String,
        /// The value.
        value: f64,
    },
}

impl CalibrationReport {
    /// An empty version-1 report for `effect`.
    pub fn new(effect: Effect) -> CalibrationReport {
        CalibrationReport {
            format: REPORT_FORMAT.to_string(),
            identified_effect: effect,
            identified_effects: None,
            parameters: BTreeMap::new(),
            noise: None,
            rms_before: RmsByOutput::default(),
            rms_after: RmsByOutput::default(),
            heldout_rms_before: RmsByOutput::default(),
            heldout_rms_after: RmsByOutput::default(),
            candidates: Vec::new(),
            extra: BTreeMap::new(),
        }
    }

    /// An empty version-2 report (`identified_effect` `none`, no effects yet).
    pub fn new_v2() -> CalibrationReport {
        CalibrationReport {
            format: REPORT_FORMAT_V2.to_string(),
            identified_effects: Some(Vec::new()),
            noise: Some(RmsByOutput::default()),
            ..CalibrationReport::new(Effect::None)
        }
    }

    /// The names of the identified effects: version 2's list, or version 1's one effect
    /// (empty for `none` and `unexplained`).
    pub fn effects_found(&self) -> Vec<Effect> {
        match &self.identified_effects {
            Some(list) => list.iter().map(|e| e.effect).collect(),
            None if matches!(
                self.identified_effect,
                Effect::None | Effect::Unexplained | Effect::Combined
            ) =>
            {
                Vec::new()
            }
            None => vec![self.identified_effect],
        }
    }

    /// The report as pretty-printed JSON. Refuses NaN and infinities (JSON has none, and a
    /// `null` in their place would read as "not measured").
    pub fn to_json(&self) -> Result<String, ReportError> {
        let mut numbers: Vec<(String, f64)> = self
            .parameters
            .iter()
            .map(|(k, v)| (format!("parameters.{k}"), *v))
            .collect();
        let mut rms_list: Vec<(String, RmsByOutput)> = [
            ("rms_before", self.rms_before),
            ("rms_after", self.rms_after),
            ("heldout_rms_before", self.heldout_rms_before),
            ("heldout_rms_after", self.heldout_rms_after),
        ]
        .into_iter()
        .map(|(n, r)| (n.to_string(), r))
        .collect();
        if let Some(noise) = &self.noise {
            rms_list.push(("noise".to_string(), *noise));
        }
        for (i, e) in self.identified_effects.iter().flatten().enumerate() {
            for (k, v) in &e.parameters {
                numbers.push((format!("identified_effects[{i}].parameters.{k}"), *v));
            }
            for (k, v) in &e.standard_errors {
                numbers.push((format!("identified_effects[{i}].standard_errors.{k}"), *v));
            }
            rms_list.push((
                format!("identified_effects[{i}].heldout_rms_without"),
                e.heldout_rms_without,
            ));
        }
        for (name, rms) in &rms_list {
            for (k, v) in [
                ("axial_stretch", rms.axial_stretch),
                ("radial_stretch", rms.radial_stretch),
                ("twist_rad_per_m", rms.twist_rad_per_m),
            ] {
                if let Some(v) = v {
                    numbers.push((format!("{name}.{k}"), v));
                }
            }
        }
        for (i, c) in self.candidates.iter().enumerate() {
            numbers.push((
                format!("candidates[{i}].heldout_rms_normalized"),
                c.heldout_rms_normalized,
            ));
            numbers.push((format!("candidates[{i}].bic"), c.bic));
        }
        if let Some((what, value)) = numbers.into_iter().find(|(_, v)| !v.is_finite()) {
            return Err(ReportError::NotFinite { what, value });
        }
        serde_json::to_string_pretty(self).map_err(|e| ReportError::Json(e.to_string()))
    }

    /// Reads a report, checking its format tag first.
    pub fn parse(text: &str) -> Result<CalibrationReport, ReportError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| ReportError::Json(e.to_string()))?;
        let v2 = match v.get("format").and_then(|f| f.as_str()) {
            Some(REPORT_FORMAT) => false,
            Some(REPORT_FORMAT_V2) => true,
            Some(other) => {
                return Err(ReportError::Format {
                    found: other.to_string(),
                });
            }
            None => return Err(ReportError::Json("no \"format\" key".into())),
        };
        let r: CalibrationReport =
            serde_json::from_value(v).map_err(|e| ReportError::Json(e.to_string()))?;
        // What each version requires beyond the shared shape.
        if v2 {
            if r.identified_effects.is_none() {
                return Err(ReportError::Json(
                    "calibration-report/2 without \"identified_effects\"".into(),
                ));
            }
            if let Some(i) = r.candidates.iter().position(|c| c.effects.is_empty()) {
                return Err(ReportError::Json(format!(
                    "candidates[{i}] has no \"effects\" list"
                )));
            }
        } else {
            if r.identified_effect == Effect::Combined || r.identified_effects.is_some() {
                return Err(ReportError::Json(
                    "calibration-report/1 names one effect: \"combined\" and \"identified_effects\" are version 2".into(),
                ));
            }
            if let Some(i) = r.candidates.iter().position(|c| c.effect.is_none()) {
                return Err(ReportError::Json(format!(
                    "candidates[{i}] has no \"effect\""
                )));
            }
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The example of `docs/formats.md`, section 4 (with its `"..."` placeholders
    /// spelled out).
    const EXAMPLE: &str = r#"{
      "format": "calibration-report/1",
      "identified_effect": "hysteresis",
      "parameters": { "relaxation_time_s": 2.1, "relaxation_fraction": 0.18 },
      "rms_before": { "axial_stretch": 0.004, "radial_stretch": 0.011, "twist_rad_per_m": 0.9 },
      "rms_after":  { "axial_stretch": 0.002, "radial_stretch": 0.003, "twist_rad_per_m": 0.2 },
      "heldout_rms_before": { "axial_stretch": 0.005, "radial_stretch": 0.012, "twist_rad_per_m": 1.0 },
      "heldout_rms_after":  { "axial_stretch": 0.002, "radial_stretch": 0.004, "twist_rad_per_m": null },
      "candidates": [ { "effect": "gent", "heldout_rms_normalized": 0.8, "bic": -1234.5 } ]
    }"#;

    #[test]
    fn the_format_example_reads_and_round_trips() {
        let r = CalibrationReport::parse(EXAMPLE).unwrap();
        assert_eq!(r.identified_effect, Effect::Hysteresis);
        assert_eq!(r.parameters["relaxation_time_s"], 2.1);
        assert_eq!(r.rms_before.radial_stretch, Some(0.011));
        assert_eq!(r.heldout_rms_after.twist_rad_per_m, None);
        assert_eq!(r.candidates[0].effect, Some(Effect::Gent));
        assert_eq!(r.effects_found(), vec![Effect::Hysteresis]);
        let again = CalibrationReport::parse(&r.to_json().unwrap()).unwrap();
        assert_eq!(again, r);
    }

    /// The example of section 4b (its `"..."` placeholders spelled out).
    const EXAMPLE_V2: &str = r#"{
      "format": "calibration-report/2",
      "identified_effect": "combined",
      "identified_effects": [
        { "effect": "sensor_offset", "parameters": { "sensor_offset_kpa": 2.1, "sensor_gain": 1.02 },
          "standard_errors": { "sensor_offset_kpa": 0.05, "sensor_gain": 0.002 },
          "heldout_rms_without": { "axial_stretch": 0.009, "radial_stretch": 0.004, "twist_rad_per_m": 0.4 } },
        { "effect": "hysteresis", "parameters": { "relaxation_time_s": 2.1, "relaxation_fraction": 0.18 },
          "standard_errors": { "relaxation_time_s": 0.1, "relaxation_fraction": 0.01 },
          "heldout_rms_without": { "axial_stretch": 0.006, "radial_stretch": 0.011, "twist_rad_per_m": 0.9 } }
      ],
      "parameters": { "sensor_offset_kpa": 2.1, "sensor_gain": 1.02, "relaxation_time_s": 2.1, "relaxation_fraction": 0.18 },
      "noise": { "axial_stretch": 0.002, "radial_stretch": 0.002, "twist_rad_per_m": 0.05 },
      "rms_before": { "axial_stretch": 0.004, "radial_stretch": 0.011, "twist_rad_per_m": 0.9 },
      "rms_after":  { "axial_stretch": 0.002, "radial_stretch": 0.002, "twist_rad_per_m": 0.05 },
      "heldout_rms_before": { "axial_stretch": 0.005, "radial_stretch": 0.012, "twist_rad_per_m": 1.0 },
      "heldout_rms_after":  { "axial_stretch": 0.002, "radial_stretch": 0.002, "twist_rad_per_m": 0.06 },
      "candidates": [ { "effects": ["sensor_offset", "hysteresis"], "heldout_rms_normalized": 0.3, "bic": -2345.6 } ]
    }"#;

    #[test]
    fn the_version_2_example_reads_and_round_trips() {
        let r = CalibrationReport::parse(EXAMPLE_V2).unwrap();
        assert_eq!(r.identified_effect, Effect::Combined);
        assert_eq!(
            r.effects_found(),
            vec![Effect::SensorOffset, Effect::Hysteresis]
        );
        let list = r.identified_effects.as_ref().unwrap();
        assert_eq!(list[1].standard_errors["relaxation_fraction"], 0.01);
        assert_eq!(list[0].heldout_rms_without.axial_stretch, Some(0.009));
        assert_eq!(r.noise.unwrap().twist_rad_per_m, Some(0.05));
        assert_eq!(
            r.candidates[0].effects,
            vec![Effect::SensorOffset, Effect::Hysteresis]
        );
        let again = CalibrationReport::parse(&r.to_json().unwrap()).unwrap();
        assert_eq!(again, r);
        // What each version requires of its own.
        let no_list = EXAMPLE_V2.replacen("\"identified_effects\"", "\"found\"", 1);
        assert!(CalibrationReport::parse(&no_list).is_err());
        let combined_v1 = EXAMPLE.replace("\"hysteresis\"", "\"combined\"");
        assert!(CalibrationReport::parse(&combined_v1).is_err());
        let mut bad = r.clone();
        bad.identified_effects.as_mut().unwrap()[0]
            .standard_errors
            .insert("sensor_gain".into(), f64::INFINITY);
        let e = bad.to_json().unwrap_err().to_string();
        assert!(
            e.contains("identified_effects[0].standard_errors.sensor_gain"),
            "{e}"
        );
    }

    #[test]
    fn effect_names_are_the_formats() {
        for e in Effect::ALL {
            let json = serde_json::to_string(&e).unwrap();
            assert_eq!(json, format!("\"{}\"", e.as_str()));
        }
        assert_eq!(Effect::FiberAngleOffset.as_str(), "fiber_angle_offset");
    }

    #[test]
    fn extra_keys_survive_and_bad_reports_are_refused() {
        let with_extra = EXAMPLE.replacen('{', "{ \"fitted_on\": \"run-3\",", 1);
        let r = CalibrationReport::parse(&with_extra).unwrap();
        assert_eq!(r.extra["fitted_on"], "run-3");
        assert!(r.to_json().unwrap().contains("fitted_on"));

        let v3 = EXAMPLE.replace("calibration-report/1", "calibration-report/3");
        let e = CalibrationReport::parse(&v3).unwrap_err().to_string();
        assert!(e.contains("calibration-report/3"), "{e}");
        assert!(CalibrationReport::parse("{}").is_err());
        assert!(CalibrationReport::parse("not json").is_err());
        let bad_effect = EXAMPLE.replace("\"hysteresis\"", "\"magic\"");
        assert!(CalibrationReport::parse(&bad_effect).is_err());

        let mut r = CalibrationReport::new(Effect::Leak);
        r.parameters.insert("leak_conductance".into(), f64::NAN);
        let e = r.to_json().unwrap_err().to_string();
        assert!(e.contains("parameters.leak_conductance"), "{e}");
    }
}
