//! The plant's configuration: plain SI structs, checked by [`PlantConfig::validate`].

use softworm_hal::MAX_CHANNELS;
use softworm_model::{ActuatorParams, Ends, Geometry, Tube};
use std::f64::consts::PI;

/// Everything the simulated plant needs, in SI units. Pressures are gauge unless the name
/// says `abs` or the field is [`PlantConfig::atmosphere_pa`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlantConfig {
    /// Segments from rear to front; channel `i` drives segment `i`.
    pub segments: Vec<SegmentConfig>,
    /// Supply pressure upstream of every valve (Pa, gauge).
    pub supply_pa: f64,
    /// Atmospheric pressure (Pa, absolute).
    pub atmosphere_pa: f64,
    /// Gas temperature (K); the gas is isothermal at this temperature.
    pub temperature_k: f64,
    /// Pressure sensors at the valve manifolds.
    pub sensor: SensorConfig,
    /// The tube the worm crawls through.
    pub route: TubeRoute,
    /// Friction, drag, tether and start position.
    pub mechanics: MechanicsConfig,
    /// Faults to inject, at given times.
    pub faults: Vec<FaultSpec>,
    /// Fixed integration sub-step (s); `advance` splits any interval into these.
    pub substep_s: f64,
    /// Seed of the sensor-noise generator.
    pub seed: u64,
    /// The segments are free, out of the tube, as on a characterisation rig (the paper's
    /// bench): their tables are built without the route's tube, so none ever touches the
    /// wall. The route and mechanics still run (the body just lies in the tube).
    pub free_segments: bool,
}

/// One segment and its pneumatic channel.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentConfig {
    /// Free-text name (for reports).
    pub name: String,
    /// The segment's physical parameters. Its `tube` is ignored: the plant sets it to the
    /// route's inner radius.
    pub actuator: ActuatorParams,
    /// Rigid coupling in front of the segment (m). For the last segment this is the end
    /// plug that carries the prongs.
    pub connector_length_m: f64,
    /// The channel's pressure valve on the board.
    pub valve: ValveConfig,
    /// The channel's dump valve from the manifold to atmosphere, opened by the command's
    /// vent bit: ISO 6358 conductance (m^3/(s Pa)); its critical ratio is the valve's.
    pub vent_conductance_m3_per_s_pa: f64,
    /// Supply line from the manifold to the segment.
    pub line: LineConfig,
    /// Gas volume of the valve manifold, where the pressure is measured (m^3).
    pub manifold_volume_m3: f64,
}

/// The valve that sets a channel's pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ValveConfig {
    /// Proportional pressure regulator closing its own loop on the manifold pressure:
    /// opening `clamp(|p_set - p_manifold| / band, 0, 1)` toward supply below the set-point,
    /// toward exhaust above it.
    Regulator {
        /// ISO 6358 sonic conductance at full opening (m^3/(s Pa)).
        conductance_m3_per_s_pa: f64,
        /// ISO 6358 critical pressure ratio `b` (0 <= b < 1).
        critical_ratio: f64,
        /// Proportional band (Pa): the error at which the valve is fully open.
        proportional_band_pa: f64,
    },
    /// On/off inlet and exhaust solenoids, switched by the board's bang-bang loop on the
    /// manifold pressure with hysteresis `+-deadband` (evaluated every sub-step).
    ValvePair {
        /// Inlet (supply to manifold) conductance (m^3/(s Pa)).
        inlet_conductance_m3_per_s_pa: f64,
        /// Exhaust (manifold to atmosphere) conductance (m^3/(s Pa)).
        exhaust_conductance_m3_per_s_pa: f64,
        /// ISO 6358 critical pressure ratio of both solenoids.
        critical_ratio: f64,
        /// Half-width of the hysteresis band (Pa).
        deadband_pa: f64,
    },
}

impl ValveConfig {
    /// The valve's critical pressure ratio (also used by the channel's dump valve).
    pub fn critical_ratio(&self) -> f64 {
        match *self {
            Self::Regulator { critical_ratio, .. } | Self::ValvePair { critical_ratio, .. } => {
                critical_ratio
            }
        }
    }
}

/// The supply line from a manifold to its segment: an ISO 6358 restriction with the line's
/// gas volume lumped at its downstream (segment) end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineConfig {
    /// Gas volume of the line (m^3).
    pub volume_m3: f64,
    /// ISO 6358 sonic conductance of the line (m^3/(s Pa)).
    pub conductance_m3_per_s_pa: f64,
    /// ISO 6358 critical pressure ratio of the line.
    pub critical_ratio: f64,
}

/// The manifold pressure sensors (one per channel) and the optional supply sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorConfig {
    /// Standard deviation of the gaussian noise added to each reading (Pa).
    pub noise_pa: f64,
    /// Quantisation step of the readings (Pa); 0 = not quantised.
    pub quantum_pa: f64,
    /// Sampling rate (Hz).
    pub rate_hz: f64,
    /// Whether the supply pressure is measured too.
    pub supply_sensor: bool,
    /// The tether encoder's resolution (m), which measures where the rear end is (the
    /// tether paid out); `None`: the rig has no tether encoder.
    pub tether_quantum_m: Option<f64>,
}

/// The end plate at the end of the tube with two holes for the prongs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateConfig {
    /// Angle of the hole pair about the tube axis, in the frame of the twister's end twist
    /// angle (rad). The holes are 180 deg apart, so only the angle modulo pi matters.
    pub hole_offset_rad: f64,
    /// Largest angle between prongs and holes at which the prongs go in (rad).
    pub align_tolerance_rad: f64,
    /// How far the prong tips can go past the plate before the twister's face is home (m).
    pub insert_depth_m: f64,
}

/// The tube: a straight run, a circular bend, a straight run, and the end plate.
///
/// The path coordinate `s` runs along the centre line from the entrance (`s = 0`) to the
/// plate at [`TubeRoute::end_m`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeRoute {
    /// Inner radius of the tube (m); every segment's model sees this tube.
    pub inner_radius_m: f64,
    /// Straight run before the bend (m).
    pub straight_in_m: f64,
    /// Centre-line radius of the bend (m).
    pub bend_radius_m: f64,
    /// Angle of the bend (rad).
    pub bend_angle_rad: f64,
    /// Straight run after the bend, up to the plate (m).
    pub straight_out_m: f64,
    /// The end plate.
    pub plate: PlateConfig,
}

impl TubeRoute {
    /// Path coordinate where the bend starts (m).
    pub fn bend_start_m(&self) -> f64 {
        self.straight_in_m
    }

    /// Path coordinate where the bend ends (m).
    pub fn bend_end_m(&self) -> f64 {
        self.straight_in_m + self.bend_radius_m * self.bend_angle_rad
    }

    /// Path coordinate of the end plate, `s_end` (m).
    pub fn end_m(&self) -> f64 {
        self.bend_end_m() + self.straight_out_m
    }
}

/// The quasi-static mechanics of the body in the tube.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MechanicsConfig {
    /// Static Coulomb friction coefficient between a gripping segment and the wall.
    pub static_friction: f64,
    /// Kinetic Coulomb friction coefficient (at most the static one).
    pub kinetic_friction: f64,
    /// Force to slide a segment that does not grip along the wall (N).
    pub segment_drag_n: f64,
    /// Extra force to slide a segment that lies (partly) inside the bend (N).
    pub bend_drag_n: f64,
    /// Drag of the supply tubes dragged behind the worm, per metre pulled into the tube
    /// (N/m).
    pub tether_drag_n_per_m: f64,
    /// Friction coefficient of the tether on the bend wall, for the capstan factor
    /// `exp(mu * wrap angle)`.
    pub tether_capstan_friction: f64,
    /// Length of the prongs in front of the last connector (m).
    pub prong_length_m: f64,
    /// Path coordinate of the worm's rear end at the start (m).
    pub start_rear_m: f64,
}

/// A fault injected at a given time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultSpec {
    /// Simulated time at which the fault starts (s).
    pub at_time_s: f64,
    /// Affected channel (ignored for [`FaultKind::SupplyLoss`]).
    pub channel: usize,
    /// What goes wrong.
    pub kind: FaultKind,
}

/// Kinds of injectable faults. Every fault is permanent once it has started.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind {
    /// A hole from the segment's cavity to atmosphere: an ISO 6358 orifice with this
    /// conductance and critical ratio [`LEAK_CRITICAL_RATIO`](crate::LEAK_CRITICAL_RATIO).
    Leak {
        /// Conductance of the hole (m^3/(s Pa)).
        conductance_m3_per_s_pa: f64,
    },
    /// The channel's valve freezes as it is (regulator opening or solenoid states). The
    /// dump valve still works.
    StuckValve,
    /// The channel's pressure reading becomes `None`.
    SensorDropout,
    /// The channel's pressure reading repeats its last value.
    SensorFreeze,
    /// The supply falls to 0 gauge with time constant
    /// [`SUPPLY_LOSS_TIME_CONSTANT_S`](crate::SUPPLY_LOSS_TIME_CONSTANT_S).
    SupplyLoss,
}

/// A configuration value the plant cannot use; `field` names it (e.g.
/// `segments[1].line.volume_m3`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ConfigError {
    /// Path of the offending field.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.into(),
        reason: reason.into(),
    }
}

fn positive(field: impl FnOnce() -> String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(
            field(),
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

fn non_negative(field: impl FnOnce() -> String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(err(
            field(),
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

fn ratio(field: impl FnOnce() -> String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && (0.0..1.0).contains(&v) {
        Ok(())
    } else {
        Err(err(field(), format!("must lie in [0, 1), got {v}")))
    }
}

/// `dm^3/(s bar)`, the usual catalogue unit of ISO 6358 conductance, in m^3/(s Pa).
pub const DM3_PER_S_BAR: f64 = 1e-8;

impl PlantConfig {
    /// The worm of the paper (Fig. 4) in a 13 mm tube with a 90 deg bend, on a board of
    /// proportional regulators. See the crate documentation for every number.
    pub fn paper_worm() -> Self {
        let section = Geometry::worm_section;
        let valve = ValveConfig::Regulator {
            conductance_m3_per_s_pa: 0.05 * DM3_PER_S_BAR,
            critical_ratio: 0.3,
            proportional_band_pa: 5e3,
        };
        let line = LineConfig {
            volume_m3: PI * 1e-3 * 1e-3 * 1.5,
            conductance_m3_per_s_pa: 0.03 * DM3_PER_S_BAR,
            critical_ratio: 0.3,
        };
        let seg = |name: &str, length_m: f64, angles: &[f64]| SegmentConfig {
            name: name.to_owned(),
            // Bonded to the rigid couplings at both ends.
            actuator: ActuatorParams::with_kevlar(section(length_m), angles)
                .with_ends(Ends::Plugged),
            connector_length_m: 4e-3,
            valve,
            vent_conductance_m3_per_s_pa: 0.05 * DM3_PER_S_BAR,
            line,
            manifold_volume_m3: 0.5e-6,
        };
        Self {
            segments: vec![
                seg("rear anchor", 25e-3, &[70.0, -70.0]),
                seg("extender", 40e-3, &[7.0, -7.0]),
                seg("front anchor", 25e-3, &[70.0, -70.0]),
                seg("twister", 30e-3, &[10.0]),
            ],
            supply_pa: 200e3,
            atmosphere_pa: 101_325.0,
            temperature_k: 293.15,
            sensor: SensorConfig {
                noise_pa: 300.0,
                quantum_pa: 100.0,
                rate_hz: 500.0,
                supply_sensor: true,
                tether_quantum_m: Some(1e-5),
            },
            route: TubeRoute {
                inner_radius_m: 6.5e-3,
                straight_in_m: 0.220,
                bend_radius_m: 0.040,
                bend_angle_rad: PI / 2.0,
                straight_out_m: 0.100,
                plate: PlateConfig {
                    hole_offset_rad: (-30.0f64).to_radians(),
                    align_tolerance_rad: 6.0f64.to_radians(),
                    insert_depth_m: 4e-3,
                },
            },
            mechanics: MechanicsConfig {
                static_friction: 0.6,
                kinetic_friction: 0.45,
                segment_drag_n: 0.02,
                bend_drag_n: 0.05,
                tether_drag_n_per_m: 0.3,
                tether_capstan_friction: 0.3,
                prong_length_m: 5e-3,
                start_rear_m: 5e-3,
            },
            faults: Vec::new(),
            substep_s: 0.25e-3,
            seed: 1,
            free_segments: false,
        }
    }

    /// The actuator parameters of segment `i` as the plant uses them: the configured ones
    /// with the route's tube around them (none with [`PlantConfig::free_segments`]).
    pub fn actuator_in_tube(&self, i: usize) -> ActuatorParams {
        let mut p = self.segments[i].actuator.clone();
        p.tube = (!self.free_segments).then_some(Tube {
            inner_radius_m: self.route.inner_radius_m,
        });
        p
    }

    /// A one-segment bench: segment `i` of this plant alone, free (out of the tube), on
    /// its own channel with this plant's supply, sensors and sub-step, no faults: the
    /// paper's characterisation rig, with the same channel and table code as a tube run.
    /// `None` if `i` is out of range.
    pub fn bench(&self, i: usize) -> Option<Self> {
        let seg = self.segments.get(i)?.clone();
        let mut mechanics = self.mechanics;
        mechanics.start_rear_m = 0.0;
        Some(Self {
            segments: vec![seg],
            faults: Vec::new(),
            free_segments: true,
            mechanics,
            ..self.clone()
        })
    }

    /// Length of the unpressurised body from the rear end to the prong tips (m).
    pub fn rest_body_length_m(&self) -> f64 {
        self.segments
            .iter()
            .map(|s| s.actuator.geometry.length_m + s.connector_length_m)
            .sum::<f64>()
            + self.mechanics.prong_length_m
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let n = self.segments.len();
        if n == 0 || n > MAX_CHANNELS {
            return Err(err(
                "segments",
                format!("must hold 1 to {MAX_CHANNELS} segments, got {n}"),
            ));
        }
        positive(|| "supply_pa".into(), self.supply_pa)?;
        positive(|| "atmosphere_pa".into(), self.atmosphere_pa)?;
        positive(|| "temperature_k".into(), self.temperature_k)?;
        let r = &self.route;
        positive(|| "route.inner_radius_m".into(), r.inner_radius_m)?;
        non_negative(|| "route.straight_in_m".into(), r.straight_in_m)?;
        positive(|| "route.bend_radius_m".into(), r.bend_radius_m)?;
        if !(r.bend_angle_rad.is_finite() && (0.0..=2.0 * PI).contains(&r.bend_angle_rad)) {
            return Err(err(
                "route.bend_angle_rad",
                format!("must lie in [0, 2 pi], got {}", r.bend_angle_rad),
            ));
        }
        non_negative(|| "route.straight_out_m".into(), r.straight_out_m)?;
        if !r.plate.hole_offset_rad.is_finite() {
            return Err(err("route.plate.hole_offset_rad", "must be finite"));
        }
        let tol = r.plate.align_tolerance_rad;
        if !(tol.is_finite() && (0.0..PI / 2.0).contains(&tol)) {
            return Err(err(
                "route.plate.align_tolerance_rad",
                format!("must lie in [0, pi/2), got {tol}"),
            ));
        }
        non_negative(
            || "route.plate.insert_depth_m".into(),
            r.plate.insert_depth_m,
        )?;

        for (i, s) in self.segments.iter().enumerate() {
            let f = |name: &str| format!("segments[{i}].{name}");
            self.actuator_in_tube(i)
                .validate()
                .map_err(|e| err(f("actuator"), e.to_string()))?;
            non_negative(|| f("connector_length_m"), s.connector_length_m)?;
            match s.valve {
                ValveConfig::Regulator {
                    conductance_m3_per_s_pa,
                    critical_ratio,
                    proportional_band_pa,
                } => {
                    positive(
                        || f("valve.conductance_m3_per_s_pa"),
                        conductance_m3_per_s_pa,
                    )?;
                    ratio(|| f("valve.critical_ratio"), critical_ratio)?;
                    positive(|| f("valve.proportional_band_pa"), proportional_band_pa)?;
                }
                ValveConfig::ValvePair {
                    inlet_conductance_m3_per_s_pa,
                    exhaust_conductance_m3_per_s_pa,
                    critical_ratio,
                    deadband_pa,
                } => {
                    positive(
                        || f("valve.inlet_conductance_m3_per_s_pa"),
                        inlet_conductance_m3_per_s_pa,
                    )?;
                    positive(
                        || f("valve.exhaust_conductance_m3_per_s_pa"),
                        exhaust_conductance_m3_per_s_pa,
                    )?;
                    ratio(|| f("valve.critical_ratio"), critical_ratio)?;
                    non_negative(|| f("valve.deadband_pa"), deadband_pa)?;
                }
            }
            positive(
                || f("vent_conductance_m3_per_s_pa"),
                s.vent_conductance_m3_per_s_pa,
            )?;
            non_negative(|| f("line.volume_m3"), s.line.volume_m3)?;
            positive(
                || f("line.conductance_m3_per_s_pa"),
                s.line.conductance_m3_per_s_pa,
            )?;
            ratio(|| f("line.critical_ratio"), s.line.critical_ratio)?;
            positive(|| f("manifold_volume_m3"), s.manifold_volume_m3)?;
            if s.actuator.effects.lag_time_s > 0.0 && s.line.volume_m3 <= 0.0 {
                return Err(err(
                    f("line.volume_m3"),
                    "must be positive when the segment's truth has a pneumatic lag (the lag is a restriction between the line and the actuator)",
                ));
            }
        }

        let sc = &self.sensor;
        non_negative(|| "sensor.noise_pa".into(), sc.noise_pa)?;
        non_negative(|| "sensor.quantum_pa".into(), sc.quantum_pa)?;
        positive(|| "sensor.rate_hz".into(), sc.rate_hz)?;

        let m = &self.mechanics;
        non_negative(|| "mechanics.static_friction".into(), m.static_friction)?;
        non_negative(|| "mechanics.kinetic_friction".into(), m.kinetic_friction)?;
        if m.kinetic_friction > m.static_friction {
            return Err(err(
                "mechanics.kinetic_friction",
                format!(
                    "must not exceed static_friction ({}), got {}",
                    m.static_friction, m.kinetic_friction
                ),
            ));
        }
        non_negative(|| "mechanics.segment_drag_n".into(), m.segment_drag_n)?;
        non_negative(|| "mechanics.bend_drag_n".into(), m.bend_drag_n)?;
        non_negative(
            || "mechanics.tether_drag_n_per_m".into(),
            m.tether_drag_n_per_m,
        )?;
        non_negative(
            || "mechanics.tether_capstan_friction".into(),
            m.tether_capstan_friction,
        )?;
        non_negative(|| "mechanics.prong_length_m".into(), m.prong_length_m)?;
        non_negative(|| "mechanics.start_rear_m".into(), m.start_rear_m)?;
        let tip0 = m.start_rear_m + self.rest_body_length_m();
        if tip0 > r.end_m() {
            return Err(err(
                "mechanics.start_rear_m",
                format!(
                    "puts the prong tips at {tip0} m, past the end plate at {} m",
                    r.end_m()
                ),
            ));
        }

        for (i, fs) in self.faults.iter().enumerate() {
            non_negative(|| format!("faults[{i}].at_time_s"), fs.at_time_s)?;
            if !matches!(fs.kind, FaultKind::SupplyLoss) && fs.channel >= n {
                return Err(err(
                    format!("faults[{i}].channel"),
                    format!("must be below the segment count {n}, got {}", fs.channel),
                ));
            }
            if let FaultKind::Leak {
                conductance_m3_per_s_pa,
            } = fs.kind
            {
                positive(
                    || format!("faults[{i}].kind.conductance_m3_per_s_pa"),
                    conductance_m3_per_s_pa,
                )?;
            }
        }
        if !(self.substep_s.is_finite() && self.substep_s > 0.0 && self.substep_s <= 0.01) {
            return Err(err(
                "substep_s",
                format!("must lie in (0, 0.01] s, got {}", self.substep_s),
            ));
        }
        Ok(())
    }
}
