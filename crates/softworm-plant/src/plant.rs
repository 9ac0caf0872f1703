//! The plant: state, time stepping, ground truth and the rig interface.

use crate::config::{ConfigError, FaultKind, FaultSpec, PlantConfig};
use crate::hidden::{Hidden, NEW_COMMAND_TOLERANCE_PA};
use crate::mechanics::Body;
use crate::pneumatics::{Channel, GAS_CONSTANT_J_PER_KG_K, StepInput};
use crate::sensor::{Mode, Sensors};
use crate::shape::{Shape, ShapeTable};
use softworm_hal::{Command, PressureRig, RigError, Sample};
use softworm_model::{Actuator, Characteristic, Numerics, SolveError};

/// Time constant of the supply's decay after [`FaultKind::SupplyLoss`] (s).
pub const SUPPLY_LOSS_TIME_CONSTANT_S: f64 = 0.2;

/// Each segment's characteristic is tabulated up to `supply * TABLE_HEADROOM +
/// TABLE_MARGIN_PA`; no cavity can exceed the supply, so the table covers every reachable
/// state.
pub const TABLE_HEADROOM: f64 = 1.25;
/// See [`TABLE_HEADROOM`] (Pa).
pub const TABLE_MARGIN_PA: f64 = 10e3;

/// Why a plant could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A configuration value is unusable.
    #[error("invalid plant configuration: {0}")]
    Config(#[from] ConfigError),
    /// The segment model could not be tabulated.
    #[error("segments[{segment}] ({name}): model failed: {source}")]
    Model {
        /// Segment index.
        segment: usize,
        /// Segment name.
        name: String,
        /// What the model said.
        source: SolveError,
    },
}

/// Ground truth of one segment and its channel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SegmentTruth {
    /// Cavity pressure (Pa, gauge): the actuator's own (behind its inlet restriction when
    /// the segment's truth has a pneumatic lag).
    pub cavity_pa: f64,
    /// The load the wall feels (Pa): the cavity pressure, less a hidden leak's deficit,
    /// plus a hidden relaxation's retarded load; what the shape is read at.
    pub wall_load_pa: f64,
    /// Factor on the elastomer's shear modulus now (a hidden drift; 1 otherwise).
    pub modulus_scale: f64,
    /// Manifold pressure (Pa, gauge): what the sensor measures, before noise.
    pub manifold_pa: f64,
    /// Actual length in the tube (m); differs from `free_length_m` while stalled.
    pub length_m: f64,
    /// Length the segment would have unconstrained at its cavity pressure (m).
    pub free_length_m: f64,
    /// Path coordinate of the segment's rear end (m).
    pub rear_m: f64,
    /// Outer diameter (m).
    pub outer_diameter_m: f64,
    /// End twist angle (rad).
    pub twist_angle_rad: f64,
    /// Axial stretch at the wall's load, as a rig's tracker reports it (free of the tube's
    /// friction, like `free_length_m`).
    pub axial_stretch: f64,
    /// Outer-radius stretch at the wall's load.
    pub radial_stretch: f64,
    /// Twist per unit length at the wall's load (rad/m).
    pub twist_rad_per_m: f64,
    /// Whether the segment presses on the wall.
    pub gripping: bool,
    /// Normal force on the wall (N).
    pub contact_force_n: f64,
    /// Episodes in which the segment slid along the wall while gripping.
    pub slips: u32,
    /// Episodes in which the segment could not move either side (counted once its lag
    /// reaches [`STALL_COUNT_MIN_M`](crate::STALL_COUNT_MIN_M)).
    pub stalls: u32,
    /// Whether the segment is stalled now.
    pub stalled: bool,
    /// Latched: the cavity pressure has exceeded the segment's stability limit.
    pub over_limit: bool,
}

/// Ground truth of the whole plant, for reports and tests (a controller must not read it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    /// Simulated time (s).
    pub time_s: f64,
    /// Path coordinate of the rear end (m).
    pub rear_m: f64,
    /// Path coordinate of the prong tips (m).
    pub tip_m: f64,
    /// Supply pressure (Pa, gauge).
    pub supply_pa: f64,
    /// Twist angle of the last segment, which turns the prongs (rad).
    pub twist_angle_rad: f64,
    /// The prongs line up with the holes (or are held in them).
    pub aligned: bool,
    /// The prong contact switch is closed.
    pub tip_contact: bool,
    /// The prongs are in the holes (tips at least 90 % of the insert depth past the plate).
    pub peg_inserted: bool,
    /// Per segment, rear to front.
    pub segments: Vec<SegmentTruth>,
}

impl Truth {
    /// Whether any segment has exceeded its stability limit.
    pub fn over_limit(&self) -> bool {
        self.segments.iter().any(|s| s.over_limit)
    }
}

/// The simulated worm: pneumatics, mechanics in the tube, sensors, faults.
#[derive(Clone, Debug)]
pub struct Plant {
    config: PlantConfig,
    characteristics: Vec<Characteristic>,
    tables: Vec<ShapeTable>,
    channels: Vec<Channel>,
    shapes: Vec<Shape>,
    /// Per segment, the hidden truth's effects on the wall (`None`: nothing acts there).
    hidden: Vec<Option<Hidden>>,
    cavity_gauge_pa: Vec<f64>,
    over_limit: Vec<bool>,
    body: Body,
    /// The last body update moved something (so the next one must run).
    body_active: bool,
    sensors: Sensors,
    command: Command,
    /// Faults sorted by start time; `faults[next_fault..]` have not started.
    faults: Vec<FaultSpec>,
    next_fault: usize,
    /// `Some((time, supply gauge at that time))` once the supply is lost.
    supply_lost: Option<(f64, f64)>,
    supply_gauge_pa: f64,
    time_s: f64,
    rt: f64,
    truth: Truth,
}

impl Plant {
    /// Builds the plant at rest: every cavity at atmosphere, every channel vented
    /// ([`Command::VENT_ALL`]), the body at `start_rear_m`, one sample ready at t = 0.
    pub fn new(config: PlantConfig) -> Result<Self, PlantError> {
        config.validate()?;
        let n = config.segments.len();
        let max_p = config.supply_pa * TABLE_HEADROOM + TABLE_MARGIN_PA;
        let mut characteristics = Vec::with_capacity(n);
        let mut tables = Vec::with_capacity(n);
        for i in 0..n {
            let model_err = |source| PlantError::Model {
                segment: i,
                name: config.segments[i].name.clone(),
                source,
            };
            let act =
                Actuator::new(config.actuator_in_tube(i), Numerics::default()).map_err(|e| {
                    ConfigError {
                        field: format!("segments[{i}].actuator"),
                        reason: e.to_string(),
                    }
                })?;
            let c = Characteristic::shared(act, max_p).map_err(model_err)?;
            tables.push(ShapeTable::new(&c).map_err(model_err)?);
            characteristics.push(c);
        }
        let hidden = (0..n)
            .map(|i| {
                let params = config.actuator_in_tube(i);
                Hidden::new(params.effects, params, max_p, &tables[i])
            })
            .collect();
        let atm = config.atmosphere_pa;
        let channels = config
            .segments
            .iter()
            .map(|s| Channel::new(s, config.temperature_k, atm))
            .collect();
        let shapes: Vec<Shape> = tables.iter().map(|t| t.shape(0.0)).collect();
        let body = Body::new(&config, &shapes);
        let sensors = Sensors::new(config.sensor, n, config.seed);
        let mut faults = config.faults.clone();
        faults.sort_by(|a, b| a.at_time_s.total_cmp(&b.at_time_s));
        let mut plant = Self {
            characteristics,
            tables,
            channels,
            shapes,
            hidden,
            cavity_gauge_pa: vec![0.0; n],
            over_limit: vec![false; n],
            body,
            body_active: true,
            sensors,
            command: Command::VENT_ALL,
            faults,
            next_fault: 0,
            supply_lost: None,
            supply_gauge_pa: config.supply_pa,
            time_s: 0.0,
            rt: GAS_CONSTANT_J_PER_KG_K * config.temperature_k,
            truth: Truth {
                segments: vec![SegmentTruth::default(); n],
                ..Truth::default()
            },
            config,
        };
        plant.start_faults();
        plant.take_due_samples();
        plant.refresh_truth();
        Ok(plant)
    }

    /// The configuration the plant was built from.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// The exact model of segment `i`, tabulated (panics if `i` is out of range).
    pub fn characteristic(&self, i: usize) -> &Characteristic {
        &self.characteristics[i]
    }

    /// The interpolation table the plant uses for segment `i` (panics if out of range).
    pub fn shape_table(&self, i: usize) -> &ShapeTable {
        &self.tables[i]
    }

    /// The command in force.
    pub fn command(&self) -> &Command {
        &self.command
    }

    /// Simulated time (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Ground truth at the current time.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// Pulls the tether backward with `force_n` (N) at the body's rear end from now on,
    /// as a pull-out rig does: the force the tether exerts on the rear anchor, on top of
    /// its own drag (which resists the body moving forward, see the crate doc), so the
    /// tether's friction in the tube lies between the puller and this point and is not part
    /// of it. While it exceeds the whole body's friction and drag (static, kinetic once
    /// sliding) the body slides backward at [`PULL_SLIDE_SPEED_M_PER_S`]: its gripping
    /// segments count slips. It also helps a growing segment push the rear side backward
    /// and resists a shrinking one pulling it forward. NaN and negative forces read as 0,
    /// the default, with which the plant runs exactly as if the pull did not exist.
    ///
    /// [`PULL_SLIDE_SPEED_M_PER_S`]: crate::PULL_SLIDE_SPEED_M_PER_S
    pub fn set_tether_pull_n(&mut self, force_n: f64) {
        let f = if force_n > 0.0 { force_n } else { 0.0 };
        if f.to_bits() != self.body.pull_n.to_bits() {
            self.body.pull_n = f;
            // The body at rest may start to slide (or stop): update it next sub-step.
            self.body_active = true;
        }
    }

    /// The tether pull in force (N); see [`Plant::set_tether_pull_n`].
    pub fn tether_pull_n(&self) -> f64 {
        self.body.pull_n
    }

    /// Advances the simulation by `dt_s` seconds in sub-steps of at most `substep_s`
    /// (the last one shorter if `dt_s` is not a multiple). A non-positive or non-finite
    /// `dt_s` does nothing.
    pub fn advance(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let sub = self.config.substep_s;
        let mut remaining = dt_s;
        while remaining > 0.0 {
            let mut h = remaining.min(sub);
            if remaining - h <= 1e-9 * sub {
                h = remaining;
            }
            self.substep(h);
            remaining -= h;
        }
        self.refresh_truth();
    }

    fn start_faults(&mut self) {
        while let Some(f) = self.faults.get(self.next_fault) {
            if f.at_time_s > self.time_s + 1e-9 * self.config.substep_s {
                break;
            }
            let f = *f;
            self.next_fault += 1;
            match f.kind {
                FaultKind::Leak {
                    conductance_m3_per_s_pa,
                } => {
                    self.channels[f.channel].add_leak(conductance_m3_per_s_pa);
                }
                FaultKind::StuckValve => self.channels[f.channel].stuck = true,
                FaultKind::SensorDropout => self.sensors.mode[f.channel] = Mode::Dropout,
                FaultKind::SensorFreeze => self.sensors.mode[f.channel] = Mode::Frozen,
                FaultKind::SupplyLoss => {
                    if self.supply_lost.is_none() {
                        self.supply_lost = Some((self.time_s, self.supply_gauge_pa));
                    }
                }
            }
        }
    }

    fn substep(&mut self, h: f64) {
        let atm = self.config.atmosphere_pa;
        // Venting every channel also closes the board's master supply valve (a 3/2 valve
        // that exhausts the valve block's supply side), so a channel whose regulator has
        // stuck open still empties through its dump valve.
        let n = self.channels.len();
        let all_vented = (0..n).all(|ch| self.command.vented(ch));
        let mut inp = StepInput {
            h,
            inv_rt: 1.0 / self.rt,
            atm,
            p_s: if all_vented {
                atm
            } else {
                self.supply_gauge_pa + atm
            },
            target: atm,
            vented: false,
        };
        let mut changed = false;
        for (ch, c) in self.channels.iter_mut().enumerate() {
            inp.vented = self.command.vented(ch);
            inp.target = if inp.vented {
                atm
            } else {
                self.command.setpoint_pa[ch] + atm
            };
            c.step(&inp, &self.shapes[ch]);
            let p = c.actuator_abs_pa() - atm;
            if let Some(hidden) = &mut self.hidden[ch] {
                // The wall's memory moves on even at a constant pressure.
                let (shape, limit) = hidden.step(h, self.time_s + h, p);
                self.cavity_gauge_pa[ch] = p;
                if shape != self.shapes[ch] {
                    changed = true;
                    self.shapes[ch] = shape;
                }
                if limit.is_some_and(|l| hidden.load.pressure_pa > l) {
                    self.over_limit[ch] = true;
                }
                continue;
            }
            if p != self.cavity_gauge_pa[ch] {
                changed = true;
                self.cavity_gauge_pa[ch] = p;
                self.shapes[ch] = self.tables[ch].shape(p);
            }
            if let Some(limit) = self.tables[ch].stability_limit_pa()
                && p > limit
            {
                self.over_limit[ch] = true;
            }
        }
        self.time_s += h;
        if changed || self.body_active {
            self.body_active =
                self.body
                    .update(&self.shapes, &self.cavity_gauge_pa, self.time_s, h);
        }
        if let Some((t0, p0)) = self.supply_lost {
            self.supply_gauge_pa = p0 * (-(self.time_s - t0) / SUPPLY_LOSS_TIME_CONSTANT_S).exp();
        }
        // Faults due by now act on this instant's samples and on the following steps.
        self.start_faults();
        self.take_due_samples();
    }

    fn take_due_samples(&mut self) {
        while self.sensors.due(self.time_s) {
            let atm = self.config.atmosphere_pa;
            let tip = self.body.tip_contact();
            let segs = &self.config.segments;
            // A sensor effect in the plant's truth (offset and gain of the gauge); the
            // actuator parameters the controller holds never carry it.
            self.sensors.take(
                self.channels.iter().enumerate().map(|(i, c)| {
                    let e = segs.get(i).map(|s| s.actuator.effects).unwrap_or_default();
                    e.sensor_gain * (c.p_m - atm) + e.sensor_offset_pa
                }),
                self.supply_gauge_pa,
                tip,
                self.body.rear_m,
            );
        }
    }

    fn refresh_truth(&mut self) {
        let atm = self.config.atmosphere_pa;
        let b = &self.body;
        let t = &mut self.truth;
        t.time_s = self.time_s;
        t.rear_m = b.rear_m;
        t.tip_m = b.tip_m();
        t.supply_pa = self.supply_gauge_pa;
        t.twist_angle_rad = self.shapes[self.shapes.len() - 1].twist_angle_rad;
        t.aligned = b.aligned;
        t.tip_contact = b.tip_contact();
        t.peg_inserted = b.peg_inserted();
        let mut rear = b.rear_m;
        for (i, s) in t.segments.iter_mut().enumerate() {
            let sh = &self.shapes[i];
            s.cavity_pa = self.channels[i].actuator_abs_pa() - atm;
            (s.wall_load_pa, s.modulus_scale) = match &self.hidden[i] {
                Some(h) => (h.load.pressure_pa, h.load.modulus_scale),
                None => (s.cavity_pa.max(0.0), 1.0),
            };
            s.axial_stretch = sh.axial_stretch;
            s.radial_stretch = sh.radial_stretch;
            s.twist_rad_per_m = sh.twist_rad_per_m;
            s.manifold_pa = self.channels[i].p_m - atm;
            s.length_m = b.length_m[i];
            s.free_length_m = sh.length_m;
            s.rear_m = rear;
            rear += b.length_m[i] + self.config.segments[i].connector_length_m;
            s.outer_diameter_m = sh.outer_diameter_m;
            s.twist_angle_rad = sh.twist_angle_rad;
            s.gripping = sh.contact_force_n > 0.0;
            s.contact_force_n = sh.contact_force_n;
            s.slips = b.slips[i];
            s.stalls = b.stalls[i];
            s.stalled = b.stalled[i];
            s.over_limit = self.over_limit[i];
        }
    }
}

impl PressureRig for Plant {
    fn channels(&self) -> usize {
        self.config.segments.len()
    }

    /// Stores the command; set-points are clamped at 0 from below (NaN reads as 0).
    fn send(&mut self, cmd: &Command) -> Result<(), RigError> {
        let mut c = *cmd;
        for s in &mut c.setpoint_pa {
            *s = s.max(0.0);
        }
        // A new set-point (or a vent toggled) refills a leaking actuator.
        for (ch, h) in self.hidden.iter_mut().enumerate() {
            if let Some(h) = h
                && ((c.setpoint_pa[ch] - self.command.setpoint_pa[ch]).abs()
                    > NEW_COMMAND_TOLERANCE_PA
                    || c.vented(ch) != self.command.vented(ch))
            {
                h.new_command = true;
            }
        }
        self.command = c;
        Ok(())
    }

    fn poll(&mut self) -> Result<Option<Sample>, RigError> {
        Ok(self.sensors.poll())
    }
}
