//! Pressures chosen from the model's inverse, once, before the worm moves.

use crate::config::{GaitConfig, Role, SegmentSpec};
use softworm_model::{Actuator, Characteristic, InverseError, Numerics, Target};
use std::f64::consts::PI;

/// The pressures the gait uses, and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Extender pressure for the crawl stroke (Pa).
    pub extend_pa: f64,
    /// Extender stroke at `extend_pa` (m).
    pub stroke_m: f64,
    /// Highest extender pressure the run may use: the crawl stroke plus the insertion push (Pa).
    pub push_max_pa: f64,
    /// Extender end-cap force at `push_max_pa`: the largest push the anchors must hold (N).
    pub push_force_n: f64,
    /// Holding force each anchor must provide: push force times the safety factor (N).
    pub required_hold_n: f64,
    /// Rear anchor pressure (Pa).
    pub rear_anchor_pa: f64,
    /// Front anchor pressure (Pa).
    pub front_anchor_pa: f64,
    /// Holding force of the rear anchor at its pressure with the nominal friction (N).
    pub rear_hold_n: f64,
    /// Holding force of the front anchor at its pressure with the nominal friction (N).
    pub front_hold_n: f64,
}

/// Why the controller cannot walk this robot.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A gait setting out of range.
    #[error("gait config: {field} is invalid (got {value})")]
    InvalidConfig {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// The segment list is not one of each role, or a limit is bad.
    #[error("segments: {0}")]
    Segments(String),
    /// A segment's parameters are invalid.
    #[error("segment {segment}: {source}")]
    Model {
        /// Segment name.
        segment: String,
        /// What the model said.
        source: softworm_model::ParamError,
    },
    /// The model could not be solved up to the segment's limit.
    #[error("segment {segment}: {source}")]
    Solve {
        /// Segment name.
        segment: String,
        /// What the solver said.
        source: softworm_model::SolveError,
    },
    /// The extender cannot give the wanted stroke.
    #[error(
        "{segment} cannot give a {stroke_mm:.2} mm stroke below its {limit_kpa:.0} kPa limit: {source}"
    )]
    Stroke {
        /// Segment name.
        segment: String,
        /// Wanted stroke (mm).
        stroke_mm: f64,
        /// Pressure limit (kPa).
        limit_kpa: f64,
        /// The inverse's answer.
        source: InverseError,
    },
    /// An anchor cannot hold the push: usually the tube is too wide. With plugged ends the
    /// holding force is the resolved model's: contact only where the wall reaches the tube
    /// between the plugs.
    #[error(
        "{segment} cannot hold {force_n:.2} N (extender push {push_n:.2} N x safety {safety}) in a {tube_mm:.1} mm tube below its {limit_kpa:.0} kPa limit: the tube is too wide for this anchor, the anchor too short or its pressure limit too low (`wormctl model design --hold-n` gives the length needed; holding the {push_n:.2} N push at friction / {safety}: {source})"
    )]
    CannotAnchor {
        /// Segment name.
        segment: String,
        /// Holding force needed (N).
        force_n: f64,
        /// Extender push (N).
        push_n: f64,
        /// Safety factor on friction.
        safety: f64,
        /// Tube inner diameter (mm); NaN if none.
        tube_mm: f64,
        /// Pressure limit (kPa).
        limit_kpa: f64,
        /// The inverse's answer.
        source: InverseError,
    },
}

/// The longest crawl stroke the plan takes for these segments (m): the insertion's push,
/// the stroke plus the insertion depth and its margin, within the extender's limit, and
/// that push held by both anchors below theirs (with the friction divided by the safety
/// factor). Rounded down to 0.01 mm. The planner's choice for `stroke_mm = "auto"`: every
/// millimetre of stroke is worth about 1 mm/s to the timed gait (the plant's limit goes
/// from 11.0 to 16.1 mm/s between 4 and 8 mm), and nothing else bounds it.
pub fn longest_stroke_m(segments: &[SegmentSpec], gait: &GaitConfig) -> Result<f64, PlanError> {
    let ext = segments
        .iter()
        .find(|s| s.role == Role::Extender)
        .ok_or_else(|| PlanError::Segments("no extender".into()))?;
    let act =
        Actuator::new(ext.actuator.clone(), Numerics::default()).map_err(|e| PlanError::Model {
            segment: ext.name.clone(),
            source: e,
        })?;
    let c = Characteristic::shared(act, ext.max_pressure_pa).map_err(|e| PlanError::Solve {
        segment: ext.name.clone(),
        source: e,
    })?;
    let top = c
        .interpolate(ext.max_pressure_pa)
        .ok_or_else(|| PlanError::Segments(format!("{}: no model at its limit", ext.name)))?;
    let len = ext.actuator.geometry.length_m;
    // In steps of 0.01 mm, the largest the plan takes: 0.01 mm more it refuses.
    let step = 1e-5;
    let reach =
        ((top.axial_stretch - 1.0) * len - gait.insert_depth_m - gait.insert_margin_m) / step;
    let at = |n: u64| {
        let g = GaitConfig {
            stroke_m: n as f64 * step,
            stroke_auto: false,
            ..gait.clone()
        };
        plan(segments, &g).map(|_| ())
    };
    // Not even a 0.01 mm stroke: the plan says why.
    at(1)?;
    let mut hi = if reach.is_finite() && reach > 1.0 {
        reach.floor() as u64
    } else {
        return Ok(step);
    };
    if at(hi).is_ok() {
        // The extender's reach as the inverse finds it may exceed the table's last row.
        while at(hi + 1).is_ok() && hi < 3_000 {
            hi += 1;
        }
        return Ok(hi as f64 * step);
    }
    // Between a stroke the plan takes and one it refuses (the anchors, or the inverse's
    // own tolerance at the extender's reach).
    let mut lo = 1;
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if at(mid).is_ok() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo as f64 * step)
}

/// Builds each segment's characteristic up to its limit and chooses the gait pressures.
pub fn plan(
    segments: &[SegmentSpec],
    gait: &GaitConfig,
) -> Result<(Plan, Vec<Characteristic>), PlanError> {
    gait.validate()?;
    if gait.stroke_auto {
        let stroke_m = longest_stroke_m(segments, gait)?;
        let fixed = GaitConfig {
            stroke_m,
            stroke_auto: false,
            ..gait.clone()
        };
        return plan(segments, &fixed);
    }
    if segments.len() != 4
        || Role::ALL
            .iter()
            .any(|r| segments.iter().filter(|s| s.role == *r).count() != 1)
    {
        return Err(PlanError::Segments(
            "need exactly one rear anchor, extender, front anchor and twister".into(),
        ));
    }
    let mut chars: Vec<Option<Characteristic>> = vec![None, None, None, None];
    for s in segments {
        if !(s.max_pressure_pa.is_finite() && s.max_pressure_pa > 0.0) {
            return Err(PlanError::Segments(format!(
                "{}: max_pressure must be positive",
                s.name
            )));
        }
        if !(s.max_rate_pa_per_s.is_finite() && s.max_rate_pa_per_s > 0.0) {
            return Err(PlanError::Segments(format!(
                "{}: max_rate must be positive",
                s.name
            )));
        }
        if s.channel >= softworm_hal::MAX_CHANNELS {
            return Err(PlanError::Segments(format!(
                "{}: channel {} out of range",
                s.name, s.channel
            )));
        }
        let act = Actuator::new(s.actuator.clone(), Numerics::default()).map_err(|e| {
            PlanError::Model {
                segment: s.name.clone(),
                source: e,
            }
        })?;
        let c = Characteristic::shared(act, s.max_pressure_pa).map_err(|e| PlanError::Solve {
            segment: s.name.clone(),
            source: e,
        })?;
        chars[s.role.index()] = Some(c);
    }
    let chars: Vec<Characteristic> = chars
        .into_iter()
        .map(|c| c.expect("one per role"))
        .collect();
    let seg = |r: Role| segments.iter().find(|s| s.role == r).expect("one per role");

    let ext = seg(Role::Extender);
    let ext_len = ext.actuator.geometry.length_m;
    let stroke_err = |stroke: f64, e| PlanError::Stroke {
        segment: ext.name.clone(),
        stroke_mm: stroke * 1e3,
        limit_kpa: ext.max_pressure_pa / 1e3,
        source: e,
    };
    let ec = &chars[Role::Extender.index()];
    let crawl = ec
        .inverse(
            Target::AxialStretch(1.0 + gait.stroke_m / ext_len),
            ext.max_pressure_pa,
        )
        .map_err(|e| stroke_err(gait.stroke_m, e))?;
    let push_stroke = gait.stroke_m + gait.insert_depth_m + gait.insert_margin_m;
    let push = ec
        .inverse(
            Target::AxialStretch(1.0 + push_stroke / ext_len),
            ext.max_pressure_pa,
        )
        .map_err(|e| stroke_err(push_stroke, e))?;
    // The extender pushes at most its end-cap force p pi a^2 (blocked, the wall helps it
    // less than that), so holding that is conservative.
    let push_force_n = push.pressure_pa * PI * push.inner_radius_m * push.inner_radius_m;
    let required_hold_n = push_force_n * gait.friction_safety_factor;
    let derated = gait.friction_coefficient / gait.friction_safety_factor;
    let anchor = |r: Role| -> Result<(f64, f64), PlanError> {
        let s = seg(r);
        let r = chars[r.index()]
            .inverse(
                Target::AnchoringForceN {
                    force_n: push_force_n,
                    friction_coefficient: derated,
                },
                s.max_pressure_pa,
            )
            .map_err(|e| PlanError::CannotAnchor {
                segment: s.name.clone(),
                force_n: required_hold_n,
                push_n: push_force_n,
                safety: gait.friction_safety_factor,
                tube_mm: s.actuator.tube.map_or(f64::NAN, |t| 2e3 * t.inner_radius_m),
                limit_kpa: s.max_pressure_pa / 1e3,
                source: e,
            })?;
        Ok((
            r.pressure_pa,
            r.anchoring_force_n(gait.friction_coefficient),
        ))
    };
    let (rear_anchor_pa, rear_hold_n) = anchor(Role::RearAnchor)?;
    let (front_anchor_pa, front_hold_n) = anchor(Role::FrontAnchor)?;
    Ok((
        Plan {
            extend_pa: crawl.pressure_pa,
            stroke_m: (crawl.axial_stretch - 1.0) * ext_len,
            push_max_pa: push.pressure_pa,
            push_force_n,
            required_hold_n,
            rear_anchor_pa,
            front_anchor_pa,
            rear_hold_n,
            front_hold_n,
        },
        chars,
    ))
}

/// Fraction of the stroke left at which the extender counts as retracted.
pub const RETRACTED_FRACTION: f64 = 0.02;

/// Fraction of the stroke left at which the extender has let go of the front anchor: the
/// front may be released (the rest of the retraction would drag it back while it still
/// touches).
pub const RELEASED_FRACTION: f64 = 0.002;

/// What the crawl needs of each segment, from the model: the pressures at which a phase is
/// physically over.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrawlThresholds {
    /// The load each anchor holds while crawling: the extender's end-cap force at the
    /// stroke's pressure (N).
    pub load_n: f64,
    /// Rear and front anchor pressures at which their grip, with the friction coefficient
    /// divided by the safety factor, holds `load_n` (Pa).
    pub hold_pa: [f64; 2],
    /// Rear and front anchor contact onsets (Pa): below them an anchor touches nothing.
    pub onset_pa: [f64; 2],
    /// Extender pressure with [`RETRACTED_FRACTION`] of the stroke left (Pa).
    pub retracted_pa: f64,
    /// Extender pressure with [`RELEASED_FRACTION`] of the stroke left (Pa).
    pub released_pa: f64,
}

/// The crawl's thresholds for a plan and the characteristics it was made with (as
/// [`plan`] returns them).
pub fn crawl_thresholds(
    p: &Plan,
    chars: &[Characteristic],
    segments: &[SegmentSpec],
    gait: &GaitConfig,
) -> Result<CrawlThresholds, PlanError> {
    let seg = |r: Role| {
        segments
            .iter()
            .find(|s| s.role == r)
            .ok_or_else(|| PlanError::Segments(format!("no {}", r.name())))
    };
    let ext = &chars[Role::Extender.index()];
    let e = seg(Role::Extender)?;
    let at = ext.interpolate(p.extend_pa).ok_or_else(|| {
        PlanError::Segments(format!("{}: the model ends below its stroke", e.name))
    })?;
    let load_n = p.extend_pa * PI * at.inner_radius_m * at.inner_radius_m;
    let derated = gait.friction_coefficient / gait.friction_safety_factor;
    let mut hold_pa = [0.0; 2];
    let mut onset_pa = [0.0; 2];
    for (k, r) in [Role::RearAnchor, Role::FrontAnchor]
        .into_iter()
        .enumerate()
    {
        let s = seg(r)?;
        let c = &chars[r.index()];
        hold_pa[k] = c
            .inverse(
                Target::AnchoringForceN {
                    force_n: load_n,
                    friction_coefficient: derated,
                },
                s.max_pressure_pa,
            )
            .map_err(|e| PlanError::CannotAnchor {
                segment: s.name.clone(),
                force_n: load_n * gait.friction_safety_factor,
                push_n: load_n,
                safety: gait.friction_safety_factor,
                tube_mm: s.actuator.tube.map_or(f64::NAN, |t| 2e3 * t.inner_radius_m),
                limit_kpa: s.max_pressure_pa / 1e3,
                source: e,
            })?
            .pressure_pa;
        onset_pa[k] = c.contact_onset_pa().ok_or_else(|| {
            PlanError::Segments(format!(
                "{}: never touches the tube below its limit",
                s.name
            ))
        })?;
    }
    let left_pa = |fraction: f64| {
        ext.inverse(
            Target::AxialStretch(1.0 + fraction * p.stroke_m / e.actuator.geometry.length_m),
            p.extend_pa,
        )
        .map(|r| r.pressure_pa)
        .unwrap_or(0.0)
    };
    Ok(CrawlThresholds {
        load_n,
        hold_pa,
        onset_pa,
        retracted_pa: left_pa(RETRACTED_FRACTION),
        released_pa: left_pa(RELEASED_FRACTION),
    })
}
