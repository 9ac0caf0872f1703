//! The pull-out test: how hard an anchor holds in the tube, measured on the plant and set
//! beside the model's holding force.
//!
//! One anchor (rear or front) is filled to a pressure with every other segment vented; once
//! it has settled the tether is pulled backward with a force rising linearly in time
//! ([`softworm_plant::Plant::set_tether_pull_n`]) until the body slides. The force at which
//! the slide began is the plant's pull-out force; the model's holding force is the static
//! friction coefficient of the plant times the contact normal force of the model (the
//! controller's [`softworm_control::SegmentSpec::actuator`], solved by
//! [`softworm_model::Characteristic`]) at the cavity pressure measured when the slide
//! began, as `wormctl model grip` computes it.
//!
//! What the two may differ by, on a plant whose truth is the model (the default worm):
//! - the pull also moves the rest of the body, whose three vented segments each drag
//!   `segment_drag_n` along the wall (0.06 N together on the default worm; more in the
//!   bend, none on the default route's start): the plant's force is the model's plus that;
//! - the plant reads the normal force off its own table of the same model (the plant's
//!   crate doc bounds that error; about 2e-4 of the largest force for the anchors);
//! - the force rises by `rate x` [`STEP_S`] per step, the resolution of the onset.
//!
//! A hidden truth in the scenario (`[plant_truth]`: a stiffer wall, a leak, a lag) is what
//! this test is for: the plant then holds what its truth gives, the model what it believes.
//!
//! Pure: no files, no clock; the plant's simulated time is the only time, and the work is
//! bounded (the settle within [`SETTLE_LIMIT_S`], the ramp within [`RAMP_LIMIT_S`]).

use softworm_config::Scenario;
use softworm_control::{Role, SegmentSpec};
use softworm_hal::{Command, PressureRig};
use softworm_model::{Actuator, Characteristic, Numerics};
use softworm_plant::{Plant, PlantError};

/// Time step of the test (s): the plant's default sub-step. The pull is constant within a
/// step, so the onset is resolved to `rate x STEP_S`.
pub const STEP_S: f64 = 0.25e-3;
/// The body has slid once it has moved backward by this much from where it settled (m),
/// or once the anchor has counted a slip (0.1 mm slid while gripping).
pub const SLIDE_THRESHOLD_M: f64 = 0.5e-3;
/// Slowest ramp accepted (N/s).
pub const MIN_RATE_N_PER_S: f64 = 0.01;
/// Fastest ramp accepted (N/s): 25 mN per step.
pub const MAX_RATE_N_PER_S: f64 = 100.0;
/// The anchor must settle within this time of being filled (s).
pub const SETTLE_LIMIT_S: f64 = 10.0;
/// Longest ramp (s of simulated time): the rate must reach the ramp's ceiling within it.
pub const RAMP_LIMIT_S: f64 = 600.0;
/// Settled: over this window (s) the cavity moved less than [`SETTLE_BAND_PA`] and the body
/// not at all.
const SETTLE_WINDOW_S: f64 = 0.05;
/// See [`SETTLE_WINDOW_S`] (Pa).
const SETTLE_BAND_PA: f64 = 1.0;
/// Below this model hold (N) there is no ratio: at the contact onset the model holds
/// nanonewtons and the plant's pull is the rest of the body's drag.
pub const RATIO_MIN_HOLD_N: f64 = 1e-3;

/// Why a pull-out test could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PullOutError {
    /// The plant rejected its configuration.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// Only an anchor is pulled out.
    #[error("the {role} is not an anchor: pull out the rear or the front anchor")]
    NotAnAnchor {
        /// The role asked for.
        role: &'static str,
    },
    /// The scenario has no segment with that role.
    #[error("the scenario has no {role}")]
    NoSegment {
        /// The role asked for.
        role: &'static str,
    },
    /// The pressure is not one the anchor may be filled to.
    #[error(
        "pressure {:.1} kPa for the {role}: {reason}",
        pressure_pa / 1e3
    )]
    Pressure {
        /// The anchor's role.
        role: &'static str,
        /// The pressure asked for (Pa).
        pressure_pa: f64,
        /// What is wrong with it.
        reason: String,
    },
    /// The ramp rate is outside what the test accepts.
    #[error("pull rate {rate_n_per_s} N/s: {reason}")]
    Rate {
        /// The rate asked for (N/s).
        rate_n_per_s: f64,
        /// What is wrong with it.
        reason: String,
    },
    /// The model of the anchor could not be solved.
    #[error("the model of the {role}: {reason}")]
    Model {
        /// The anchor's role.
        role: &'static str,
        /// What the model said.
        reason: String,
    },
    /// The anchor did not settle at its pressure.
    #[error(
        "the {role} did not settle at {:.1} kPa within {SETTLE_LIMIT_S} s (cavity at {:.1} kPa)",
        setpoint_pa / 1e3,
        cavity_pa / 1e3
    )]
    NoSettle {
        /// The anchor's role.
        role: &'static str,
        /// Its set-point (Pa).
        setpoint_pa: f64,
        /// Its cavity when the test gave up (Pa).
        cavity_pa: f64,
    },
    /// The pull reached the ramp's ceiling without a slide.
    #[error(
        "the {role} held {held_n:.2} N, the ramp's ceiling (twice the model's hold at its \
         limit, plus 1 N), without sliding"
    )]
    NoSlide {
        /// The anchor's role.
        role: &'static str,
        /// The largest pull applied (N).
        held_n: f64,
    },
}

/// One pull-out test.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PullOut {
    /// The anchor pulled out (`rear anchor`, `front anchor`).
    pub anchor: &'static str,
    /// Its segment (and channel) in the plant.
    pub segment: usize,
    /// Its set-point (Pa, gauge).
    pub setpoint_pa: f64,
    /// Its cavity pressure when the slide began (Pa, gauge): the model is read here.
    pub cavity_pa: f64,
    /// Its manifold pressure then (Pa, gauge; the truth, before the sensor).
    pub manifold_pa: f64,
    /// The mean of its sensor's readings over the last 50 ms of the settle (Pa, gauge):
    /// what a rig's gauge would show; differs from the cavity by the noise and by any
    /// hidden sensor offset or gain. `None` if no reading came.
    pub gauge_pa: Option<f64>,
    /// The model's contact onset (Pa), if below its table's top.
    pub contact_onset_pa: Option<f64>,
    /// The plant's static friction coefficient, used for the model's hold too.
    pub friction_coefficient: f64,
    /// The model's normal force on the tube at `cavity_pa` (N).
    pub model_normal_force_n: f64,
    /// The model's holding force: `friction_coefficient x model_normal_force_n` (N).
    pub model_hold_n: f64,
    /// The plant's normal force when the slide began (N).
    pub plant_normal_force_n: f64,
    /// The pull at which the body began to slide (N).
    pub pull_out_n: f64,
    /// `pull_out_n / model_hold_n`; `None` where the model holds less than
    /// [`RATIO_MIN_HOLD_N`] (below and at the contact onset).
    pub ratio: Option<f64>,
    /// The model's holding force at `gauge_pa`, what a lab reading the gauge would predict
    /// (N).
    pub model_hold_at_gauge_n: Option<f64>,
    /// The ramp's rate (N/s).
    pub rate_n_per_s: f64,
    /// Time from the fill to settled (s).
    pub settle_s: f64,
    /// Time from the ramp's start to the slide's onset (s).
    pub onset_after_s: f64,
    /// How far the body had slid when the slide was confirmed (m).
    pub slid_m: f64,
    /// Slips the anchor counted in the test.
    pub slips: u32,
}

/// The anchor's segment in the scenario, if `anchor` is an anchor role.
fn anchor_spec(sc: &Scenario, anchor: Role) -> Result<&SegmentSpec, PullOutError> {
    if !matches!(anchor, Role::RearAnchor | Role::FrontAnchor) {
        return Err(PullOutError::NotAnAnchor {
            role: anchor.name(),
        });
    }
    sc.segments
        .iter()
        .find(|s| s.role == anchor)
        .ok_or(PullOutError::NoSegment {
            role: anchor.name(),
        })
}

/// The model of the anchor as the controller holds it, tabulated to past its limit.
fn anchor_model(spec: &SegmentSpec, role: Role) -> Result<Characteristic, PullOutError> {
    let model_err = |reason: String| PullOutError::Model {
        role: role.name(),
        reason,
    };
    if spec.actuator.tube.is_none() {
        return Err(model_err("no tube to grip".into()));
    }
    let act = Actuator::new(spec.actuator.clone(), Numerics::default())
        .map_err(|e| model_err(e.to_string()))?;
    // Built once and shared: every row's check and run reads the same table.
    Characteristic::shared(act, 1.25 * spec.max_pressure_pa + 10e3)
        .map_err(|e| model_err(e.to_string()))
}

/// The model's normal force at `pressure_pa` (N; 0 where it does not touch).
fn model_normal_force_n(c: &Characteristic, pressure_pa: f64) -> f64 {
    c.interpolate(pressure_pa.max(0.0))
        .map_or(0.0, |r| r.contact_normal_force_n)
}

/// The pressures `wormctl sim pull-out` tests by default (Pa): 10 kPa below the model's
/// contact onset (where nothing should hold), the onset, then every multiple of 10 kPa
/// above it up to the anchor's limit (the lower of its `max_pressure_pa` and the supply).
pub fn pull_out_pressures(sc: &Scenario, anchor: Role) -> Result<Vec<f64>, PullOutError> {
    let spec = anchor_spec(sc, anchor)?;
    let top_pa = spec.max_pressure_pa.min(sc.plant.supply_pa);
    let c = anchor_model(spec, anchor)?;
    let Some(onset_pa) = c.contact_onset_pa().filter(|&p| p <= top_pa) else {
        return Err(PullOutError::Model {
            role: anchor.name(),
            reason: format!(
                "it does not touch the tube below its limit of {:.1} kPa",
                top_pa / 1e3
            ),
        });
    };
    let mut v = Vec::new();
    if onset_pa > 10e3 {
        v.push(onset_pa - 10e3);
    }
    v.push(onset_pa);
    let mut p = (onset_pa / 10e3).floor() * 10e3 + 10e3;
    while p <= top_pa + 1e-6 {
        v.push(p);
        p += 10e3;
    }
    Ok(v)
}

/// Checks a pull-out request as [`pull_out`] does before any simulated time passes: the
/// anchor is one, the pressure and the rate within their bounds (see [`pull_out`]). Costs
/// one tabulation of the anchor's model.
pub fn check_pull_out(
    sc: &Scenario,
    anchor: Role,
    pressure_pa: f64,
    rate_n_per_s: f64,
) -> Result<(), PullOutError> {
    checked(sc, anchor, pressure_pa, rate_n_per_s).map(|_| ())
}

/// The request checked: the anchor's segment, its model and the ramp's ceiling (N).
fn checked(
    sc: &Scenario,
    anchor: Role,
    pressure_pa: f64,
    rate_n_per_s: f64,
) -> Result<(&SegmentSpec, Characteristic, f64), PullOutError> {
    let spec = anchor_spec(sc, anchor)?;
    let role = anchor.name();
    let bad_pressure = |reason: String| PullOutError::Pressure {
        role,
        pressure_pa,
        reason,
    };
    if !(pressure_pa.is_finite() && pressure_pa >= 0.0) {
        return Err(bad_pressure("must be a number >= 0".into()));
    }
    if pressure_pa > spec.max_pressure_pa {
        return Err(bad_pressure(format!(
            "above the segment's limit of {:.1} kPa",
            spec.max_pressure_pa / 1e3
        )));
    }
    if pressure_pa > sc.plant.supply_pa {
        return Err(bad_pressure(format!(
            "above the supply of {:.1} kPa, which could not fill it",
            sc.plant.supply_pa / 1e3
        )));
    }
    let bad_rate = |reason: String| PullOutError::Rate {
        rate_n_per_s,
        reason,
    };
    if !(rate_n_per_s.is_finite() && (MIN_RATE_N_PER_S..=MAX_RATE_N_PER_S).contains(&rate_n_per_s))
    {
        return Err(bad_rate(format!(
            "must be within {MIN_RATE_N_PER_S} and {MAX_RATE_N_PER_S} N/s (the force may \
             rise by at most {:.0} mN per {} ms step)",
            MAX_RATE_N_PER_S * STEP_S * 1e3,
            STEP_S * 1e3
        )));
    }
    let model = anchor_model(spec, anchor)?;
    let mu = sc.plant.mechanics.static_friction;
    let ceiling_n = 2.0 * mu * model_normal_force_n(&model, spec.max_pressure_pa) + 1.0;
    if ceiling_n / rate_n_per_s > RAMP_LIMIT_S {
        return Err(bad_rate(format!(
            "too slow: the ramp would take {:.0} s to reach its ceiling of {ceiling_n:.2} N; \
             give at least {:.3} N/s",
            ceiling_n / rate_n_per_s,
            ceiling_n / RAMP_LIMIT_S
        )));
    }
    Ok((spec, model, ceiling_n))
}

/// Pulls `anchor` (a [`Role::RearAnchor`] or [`Role::FrontAnchor`] of `sc`) out of the
/// tube at `pressure_pa` (gauge) with a pull rising at `rate_n_per_s`, on the plant of
/// `sc` without its injected faults (its hidden truth kept), starting at its start
/// position. The pressure must be within 0 and the anchor's limit
/// (`max_pressure_pa`) and the supply; the rate within [`MIN_RATE_N_PER_S`] and
/// [`MAX_RATE_N_PER_S`], and fast enough to reach the ramp's ceiling (twice the model's
/// hold at the limit, plus 1 N) within [`RAMP_LIMIT_S`].
pub fn pull_out(
    sc: &Scenario,
    anchor: Role,
    pressure_pa: f64,
    rate_n_per_s: f64,
) -> Result<PullOut, PullOutError> {
    let (spec, model, ceiling_n) = checked(sc, anchor, pressure_pa, rate_n_per_s)?;
    let role = anchor.name();
    let mu = sc.plant.mechanics.static_friction;

    let mut cfg = sc.plant.clone();
    cfg.faults.clear();
    let mut plant = Plant::new(cfg)?;
    let ch = spec.channel;
    let mut cmd = Command::VENT_ALL;
    cmd.vent_mask &= !(1u8 << ch);
    cmd.setpoint_pa[ch] = pressure_pa;
    // The simulated plant accepts every command.
    let _ = plant.send(&cmd);

    // Settle: the cavity steady within the band and the body still over a window.
    let window = (SETTLE_WINDOW_S / STEP_S).round() as usize;
    let mut mark = (plant.truth().segments[ch].cavity_pa, plant.truth().rear_m);
    let mut steps = 0usize;
    let mut gauge_pa;
    loop {
        let (mut sum, mut count) = (0.0, 0u32);
        for _ in 0..window {
            plant.advance(STEP_S);
            while let Ok(Some(sample)) = plant.poll() {
                if let Some(p) = sample.pressure_pa.get(ch).copied().flatten() {
                    sum += p;
                    count += 1;
                }
            }
        }
        gauge_pa = (count > 0).then(|| sum / f64::from(count));
        steps += window;
        let t = plant.truth();
        let now = (t.segments[ch].cavity_pa, t.rear_m);
        let steady = (now.0 - mark.0).abs() < SETTLE_BAND_PA && now.1 == mark.1;
        let near = (now.0 - pressure_pa).abs() < 0.01 * pressure_pa.max(10e3);
        if steady && near {
            break;
        }
        if steps as f64 * STEP_S > SETTLE_LIMIT_S {
            return Err(PullOutError::NoSettle {
                role,
                setpoint_pa: pressure_pa,
                cavity_pa: now.0,
            });
        }
        mark = now;
    }
    let settle_s = plant.time_s();

    // The ramp: the pull constant within each step, its value at the step's end.
    let rear0 = plant.truth().rear_m;
    let slips0 = plant.truth().segments[ch].slips;
    let mut last_rear = rear0;
    // The step at which the present backward motion began: pull, cavity, manifold, normal
    // force, time since the ramp's start.
    let mut onset: Option<(f64, f64, f64, f64, f64)> = None;
    let max_steps = (ceiling_n / (rate_n_per_s * STEP_S)).ceil() as usize;
    for k in 1..=max_steps {
        let pull_n = rate_n_per_s * k as f64 * STEP_S;
        plant.set_tether_pull_n(pull_n);
        plant.advance(STEP_S);
        while let Ok(Some(_)) = plant.poll() {}
        let t = plant.truth();
        if t.rear_m < last_rear {
            let s = &t.segments[ch];
            onset.get_or_insert((
                pull_n,
                s.cavity_pa,
                s.manifold_pa,
                s.contact_force_n,
                k as f64 * STEP_S,
            ));
        } else {
            onset = None;
        }
        last_rear = t.rear_m;
        let slips = t.segments[ch].slips - slips0;
        let slid_m = rear0 - t.rear_m;
        if let Some((pull_out_n, cavity_pa, manifold_pa, plant_normal_force_n, onset_after_s)) =
            onset
            && (slid_m > SLIDE_THRESHOLD_M || slips > 0)
        {
            let model_normal = model_normal_force_n(&model, cavity_pa);
            let model_hold_n = mu * model_normal;
            let model_hold_at_gauge_n = gauge_pa.map(|p| mu * model_normal_force_n(&model, p));
            return Ok(PullOut {
                anchor: role,
                segment: ch,
                setpoint_pa: pressure_pa,
                cavity_pa,
                manifold_pa,
                gauge_pa,
                contact_onset_pa: model.contact_onset_pa(),
                friction_coefficient: mu,
                model_normal_force_n: model_normal,
                model_hold_n,
                plant_normal_force_n,
                pull_out_n,
                ratio: (model_hold_n >= RATIO_MIN_HOLD_N).then(|| pull_out_n / model_hold_n),
                model_hold_at_gauge_n,
                rate_n_per_s,
                settle_s,
                onset_after_s,
                slid_m,
                slips,
            });
        }
    }
    Err(PullOutError::NoSlide {
        role,
        held_n: rate_n_per_s * max_steps as f64 * STEP_S,
    })
}
