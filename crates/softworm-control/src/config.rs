//! What the controller is told about the robot and how it should walk.

use softworm_model::ActuatorParams;

/// The job of a segment in the worm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Role {
    /// Segment 1: expands to anchor the back of the worm.
    RearAnchor,
    /// Segment 2: extends to move the front forward (and retracts to pull the back along).
    Extender,
    /// Segment 3: expands to anchor the front.
    FrontAnchor,
    /// Segment 4: twists the prongs into the holes at the end of the tube.
    Twister,
}

impl Role {
    /// All roles, rear to front.
    pub const ALL: [Role; 4] = [
        Role::RearAnchor,
        Role::Extender,
        Role::FrontAnchor,
        Role::Twister,
    ];

    /// Index of the role in [`Role::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Role::RearAnchor => "rear anchor",
            Role::Extender => "extender",
            Role::FrontAnchor => "front anchor",
            Role::Twister => "twister",
        }
    }
}

/// One segment as the controller sees it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegmentSpec {
    /// Free-text name (for messages).
    pub name: String,
    /// What it is for.
    pub role: Role,
    /// Rig channel that drives it.
    pub channel: usize,
    /// Its model parameters, including the tube it works in (anchors need the tube).
    pub actuator: ActuatorParams,
    /// Never command more than this (Pa, gauge).
    pub max_pressure_pa: f64,
    /// Never change the set-point faster than this (Pa/s).
    pub max_rate_pa_per_s: f64,
}

/// How the crawl cycle is timed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum GaitMode {
    /// Each phase changes one segment and ends once the measured pressure has settled at
    /// its target (a band, for a dwell); one phase after the other.
    #[default]
    Sequential,
    /// Each phase ends on the model's state: an anchor on once the pressure the model says
    /// holds the crawl's load is reached, an anchor off once it is below its contact onset,
    /// the stroke at its pressure, the retraction at 2 % of the stroke left; judged on the
    /// actuator's pressure as the supply line's lag (`line_time_s`) has it, with the reading
    /// as the check. The anchor that goes on next fills to just below its contact onset
    /// while the phase before it runs (it touches nothing until then).
    Timed,
}

impl GaitMode {
    /// The name in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            GaitMode::Sequential => "sequential",
            GaitMode::Timed => "timed",
        }
    }

    /// Reads [`GaitMode::name`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "sequential" => Some(GaitMode::Sequential),
            "timed" => Some(GaitMode::Timed),
            _ => None,
        }
    }
}

/// How to walk, settle and watch for faults.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GaitConfig {
    /// Static friction coefficient assumed between anchor and tube.
    pub friction_coefficient: f64,
    /// The anchors must hold the extender's largest push with the friction coefficient
    /// divided by this factor.
    pub friction_safety_factor: f64,
    /// Extender stroke per crawl cycle (m); ignored with `stroke_auto`.
    pub stroke_m: f64,
    /// The planner chooses the stroke: the longest it takes for the segments as believed
    /// when it plans ([`crate::longest_stroke_m`]), so a calibrated belief gets its own.
    #[serde(default)]
    pub stroke_auto: bool,
    /// A phase is settled once the measured pressure stays within this band of its target.
    pub settle_band_pa: f64,
    /// ... for this long (s); also lets the segment (behind its supply line) catch up.
    pub settle_dwell_s: f64,
    /// A phase that has not settled after this long is a fault (s).
    pub phase_timeout_s: f64,
    /// A vented segment reads below this (Pa).
    pub vent_below_pa: f64,
    /// No valid reading from a channel for this long is a sensor dropout (s).
    pub sample_timeout_s: f64,
    /// This many identical consecutive readings is a frozen sensor (real sensors are noisy).
    pub frozen_after_samples: u32,
    /// After a set-point change the pressure must move by `follow_min_change_pa` within this (s).
    pub follow_timeout_s: f64,
    /// See `follow_timeout_s` (Pa).
    pub follow_min_change_pa: f64,
    /// A held pressure this far below its target, once settled, is a leak (Pa). Compared
    /// against a low-pass filtered reading so sensor noise does not trip it.
    pub leak_margin_pa: f64,
    /// Supply below this while inflating is a loss of supply (Pa).
    pub min_supply_pa: f64,
    /// A reading this far above the segment's limit vents everything (Pa).
    pub over_pressure_margin_pa: f64,
    /// Over-pressure and supply loss count once this many consecutive readings show them,
    /// so that a single corrupted or spiking sample does not vent the worm (>= 1).
    pub confirm_samples: u32,
    /// Distance the prong tips must travel to reach the end plate, as far as it is known (m).
    pub route_length_m: f64,
    /// Allowed excess over `route_length_m` before "end not found" (fraction).
    pub route_margin: f64,
    /// Best guess of the hole pattern's angle relative to the prongs (rad).
    pub hole_offset_estimate_rad: f64,
    /// The true angle lies within this of the estimate (rad).
    pub hole_offset_tolerance_rad: f64,
    /// The prongs enter when within this of the holes (rad); sets the search step.
    pub align_tolerance_rad: f64,
    /// How deep the prongs go in when aligned (m).
    pub insert_depth_m: f64,
    /// Extra push beyond the insertion depth (m).
    pub insert_margin_m: f64,
    /// Low-pass time constant of the readings used by the leak monitor (s).
    pub monitor_filter_s: f64,
    /// A held reading must stay below `target - leak_margin_pa` this long to count as a
    /// leak (s): longer than a segment needs to catch up with its manifold after settling.
    pub leak_persist_s: f64,
    /// How the cycle is timed.
    pub mode: GaitMode,
    /// Time constant of each segment's supply line behind its manifold (s), by role (rear
    /// anchor, extender, front anchor, twister): the timed gait reads the actuator's
    /// pressure through it. 0: the actuator is at the manifold's pressure.
    pub line_time_s: [f64; 4],
    /// The same lag while the segment vents (s), by role; 0: as `line_time_s`.
    pub vent_time_s: [f64; 4],
    /// Each segment's supply line as a restriction into the line's and the cavity's gas,
    /// by role, where the rig gives it: the timed gait then reads the model at the
    /// cavity's pressure as that flow fills it from the measured manifold (what the tips'
    /// advance at a contact needs), not through the first-order lag. `None`: the lag.
    #[serde(default)]
    pub supply_lines: [Option<SupplyLine>; 4],
}

/// A segment's supply line: an ISO 6358 restriction from the manifold (where the gauge
/// is) with the line's gas volume lumped at the segment's end, as the simulated plant has
/// it and a rig's tubing gives it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SupplyLine {
    /// Gas volume of the line (m^3).
    pub volume_m3: f64,
    /// ISO 6358 sonic conductance (m^3/(s Pa)).
    pub conductance_m3_per_s_pa: f64,
    /// ISO 6358 critical pressure ratio, in [0, 1).
    pub critical_ratio: f64,
    /// Gas temperature (K).
    pub temperature_k: f64,
    /// Atmospheric pressure, to which the gauges read (Pa).
    pub atmosphere_pa: f64,
}

impl Default for GaitConfig {
    fn default() -> Self {
        Self {
            friction_coefficient: 0.6,
            friction_safety_factor: 1.5,
            stroke_m: 6e-3,
            stroke_auto: false,
            settle_band_pa: 1.5e3,
            settle_dwell_s: 0.25,
            phase_timeout_s: 6.0,
            vent_below_pa: 2.5e3,
            sample_timeout_s: 0.1,
            frozen_after_samples: 50,
            follow_timeout_s: 0.5,
            follow_min_change_pa: 2e3,
            leak_margin_pa: 0.8e3,
            min_supply_pa: 120e3,
            over_pressure_margin_pa: 10e3,
            confirm_samples: 2,
            route_length_m: 0.23,
            route_margin: 0.5,
            hole_offset_estimate_rad: (-30f64).to_radians(),
            hole_offset_tolerance_rad: 25f64.to_radians(),
            align_tolerance_rad: 6f64.to_radians(),
            insert_depth_m: 4e-3,
            insert_margin_m: 1.5e-3,
            monitor_filter_s: 0.1,
            leak_persist_s: 0.5,
            mode: GaitMode::Sequential,
            line_time_s: [0.0; 4],
            vent_time_s: [0.0; 4],
            supply_lines: [None; 4],
        }
    }
}

impl GaitConfig {
    /// Checks every value; names the first bad one.
    pub fn validate(&self) -> Result<(), crate::PlanError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(crate::PlanError::InvalidConfig {
                    field: name,
                    value: v,
                })
            }
        };
        pos("friction_coefficient", self.friction_coefficient)?;
        if !(self.friction_safety_factor.is_finite() && self.friction_safety_factor >= 1.0) {
            return Err(crate::PlanError::InvalidConfig {
                field: "friction_safety_factor (must be >= 1)",
                value: self.friction_safety_factor,
            });
        }
        pos("stroke_m", self.stroke_m)?;
        pos("settle_band_pa", self.settle_band_pa)?;
        pos("settle_dwell_s", self.settle_dwell_s)?;
        pos("phase_timeout_s", self.phase_timeout_s)?;
        pos("vent_below_pa", self.vent_below_pa)?;
        pos("sample_timeout_s", self.sample_timeout_s)?;
        pos("follow_timeout_s", self.follow_timeout_s)?;
        pos("follow_min_change_pa", self.follow_min_change_pa)?;
        pos("leak_margin_pa", self.leak_margin_pa)?;
        pos("min_supply_pa", self.min_supply_pa)?;
        pos("over_pressure_margin_pa", self.over_pressure_margin_pa)?;
        pos("route_length_m", self.route_length_m)?;
        pos("route_margin", self.route_margin)?;
        pos("align_tolerance_rad", self.align_tolerance_rad)?;
        pos("insert_depth_m", self.insert_depth_m)?;
        pos("insert_margin_m", self.insert_margin_m)?;
        pos("monitor_filter_s", self.monitor_filter_s)?;
        pos("leak_persist_s", self.leak_persist_s)?;
        if !(self.hole_offset_estimate_rad.is_finite()
            && self.hole_offset_tolerance_rad.is_finite()
            && self.hole_offset_tolerance_rad >= 0.0)
        {
            return Err(crate::PlanError::InvalidConfig {
                field: "hole_offset_estimate_rad / hole_offset_tolerance_rad",
                value: self.hole_offset_tolerance_rad,
            });
        }
        if let Some(&t) = self
            .line_time_s
            .iter()
            .chain(&self.vent_time_s)
            .find(|t| !(t.is_finite() && (0.0..=10.0).contains(*t)))
        {
            return Err(crate::PlanError::InvalidConfig {
                field: "line_time_s / vent_time_s (0 to 10 s)",
                value: t,
            });
        }
        for l in self.supply_lines.iter().flatten() {
            let bad = [
                (
                    "supply_lines: volume_m3 (> 0)",
                    l.volume_m3,
                    l.volume_m3 > 0.0,
                ),
                (
                    "supply_lines: conductance_m3_per_s_pa (> 0)",
                    l.conductance_m3_per_s_pa,
                    l.conductance_m3_per_s_pa > 0.0,
                ),
                (
                    "supply_lines: critical_ratio (0 to 1)",
                    l.critical_ratio,
                    (0.0..1.0).contains(&l.critical_ratio),
                ),
                (
                    "supply_lines: temperature_k (> 0)",
                    l.temperature_k,
                    l.temperature_k > 0.0,
                ),
                (
                    "supply_lines: atmosphere_pa (> 0)",
                    l.atmosphere_pa,
                    l.atmosphere_pa > 0.0,
                ),
            ]
            .into_iter()
            .find(|(_, v, ok)| !(v.is_finite() && *ok));
            if let Some((field, value, _)) = bad {
                return Err(crate::PlanError::InvalidConfig { field, value });
            }
        }
        if self.confirm_samples < 1 {
            return Err(crate::PlanError::InvalidConfig {
                field: "confirm_samples (must be >= 1)",
                value: self.confirm_samples as f64,
            });
        }
        if self.frozen_after_samples < 3 {
            return Err(crate::PlanError::InvalidConfig {
                field: "frozen_after_samples (must be >= 3)",
                value: self.frozen_after_samples as f64,
            });
        }
        Ok(())
    }
}

/// What a controller is built from: [`Controller::new`]'s arguments, as the run used them
/// (the timed gait's supply-line constants included, measured or given).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Setup {
    /// The segments, rear to front.
    pub segments: Vec<SegmentSpec>,
    /// The gait's configuration.
    pub gait: GaitConfig,
}
