//! The hidden truth's effects on a segment's wall: the leak's deficit, the elastomer's
//! relaxation (hysteresis) and the modulus drift, stepped on the plant's simulated time
//! with the same pure stages as the model's pre-step ([`LeakState`], [`WallState`]), so the
//! plant and a fitter's model of it cannot differ in form. (The sensor's offset and gain
//! act in the sensor; the pneumatic lag is a restriction in the channel.)

use crate::shape::{Shape, ShapeTable};
use softworm_model::{
    ActuatorParams, Characteristic, EffectiveLoad, Effects, FitParameter, LeakState, Numerics,
    WallState,
};
use std::collections::BTreeMap;

/// Spacing of the modulus scales at which a drifting segment's tables are built (0.5 %).
pub const MODULUS_GRID: f64 = 0.005;

/// Set-point changes larger than this are a new command, which refills a leaking actuator
/// (Pa; the model's hold tolerance).
pub const NEW_COMMAND_TOLERANCE_PA: f64 = 1.0;

/// One segment's hidden wall effects and their memory.
#[derive(Clone, Debug)]
pub(crate) struct Hidden {
    effects: Effects,
    leak: LeakState,
    wall: WallState,
    /// The regulator got a new set-point since the last sub-step.
    pub new_command: bool,
    /// What the wall feels now.
    pub load: EffectiveLoad,
    /// The segment's parameters (in the tube, static effects folded by the model), to
    /// build tables at other moduli.
    params: ActuatorParams,
    max_pressure_pa: f64,
    /// The table at the declared modulus.
    base: ShapeTable,
    /// Tables by modulus-grid index (`round(scale / MODULUS_GRID)`); `None` where the model
    /// failed to tabulate (the nearest good one is used instead).
    tables: BTreeMap<i64, Option<ShapeTable>>,
}

impl Hidden {
    /// `Some` only if the segment has an effect that acts on its wall (leak, relaxation or
    /// drift); `base` is the plant's table at the declared modulus.
    pub fn new(
        effects: Effects,
        params: ActuatorParams,
        max_pressure_pa: f64,
        base: &ShapeTable,
    ) -> Option<Self> {
        if effects.leak_rate_per_s == 0.0
            && effects.relaxation_fraction == 0.0
            && effects.modulus_drift_per_s == 0.0
        {
            return None;
        }
        Some(Self {
            effects,
            leak: LeakState::default(),
            wall: WallState::default(),
            new_command: false,
            load: EffectiveLoad {
                pressure_pa: 0.0,
                modulus_scale: 1.0,
            },
            params,
            max_pressure_pa,
            base: base.clone(),
            tables: BTreeMap::new(),
        })
    }

    /// Advances the memory by `dt_s` to plant time `time_s` with the actuator at
    /// `actuator_pa` (gauge) and returns the wall's shape and the stability limit of the
    /// table it was read from.
    pub fn step(&mut self, dt_s: f64, time_s: f64, actuator_pa: f64) -> (Shape, Option<f64>) {
        let e = &self.effects;
        let p_wall = self
            .leak
            .step(e, dt_s, std::mem::take(&mut self.new_command), actuator_pa);
        self.load = self.wall.step(e, dt_s, time_s, p_wall);
        self.shape()
    }

    /// The shape at the current load: between the two grid tables around the modulus
    /// scale, linearly in the scale.
    fn shape(&mut self) -> (Shape, Option<f64>) {
        let p = self.load.pressure_pa;
        let x = self.load.modulus_scale / MODULUS_GRID;
        let k0 = x.floor() as i64;
        let w = x - k0 as f64;
        let t0 = self.table(k0);
        let s0 = t0.shape(p);
        let limit = t0.stability_limit_pa();
        if w == 0.0 {
            return (s0, limit);
        }
        let s1 = self.table(k0 + 1).shape(p);
        let mix = |a: f64, b: f64| a + w * (b - a);
        (
            Shape {
                volume_m3: mix(s0.volume_m3, s1.volume_m3),
                compliance_m3_per_pa: mix(s0.compliance_m3_per_pa, s1.compliance_m3_per_pa),
                length_m: mix(s0.length_m, s1.length_m),
                outer_diameter_m: mix(s0.outer_diameter_m, s1.outer_diameter_m),
                twist_angle_rad: mix(s0.twist_angle_rad, s1.twist_angle_rad),
                contact_force_n: mix(s0.contact_force_n, s1.contact_force_n),
                axial_stretch: mix(s0.axial_stretch, s1.axial_stretch),
                radial_stretch: mix(s0.radial_stretch, s1.radial_stretch),
                twist_rad_per_m: mix(s0.twist_rad_per_m, s1.twist_rad_per_m),
            },
            limit,
        )
    }

    /// The table at grid index `k`, built the first time the drift reaches it.
    fn table(&mut self, k: i64) -> &ShapeTable {
        if k == grid_key(1.0) {
            return &self.base;
        }
        if !self.tables.contains_key(&k) {
            let mu = self.params.get(FitParameter::ShearModulusPa);
            let p = self
                .params
                .with(FitParameter::ShearModulusPa, mu * k as f64 * MODULUS_GRID);
            let built = softworm_model::Actuator::new(p, Numerics::default())
                .ok()
                .and_then(|a| Characteristic::shared(a, self.max_pressure_pa).ok())
                .and_then(|c| ShapeTable::new(&c).ok());
            self.tables.insert(k, built);
        }
        if let Some(Some(t)) = self.tables.get(&k) {
            return t;
        }
        // The model failed at this modulus: the nearest table that exists, else the
        // declared one.
        let good = |(key, t): (&i64, &Option<ShapeTable>)| t.as_ref().map(|_| *key);
        let below = self.tables.range(..k).rev().find_map(good);
        let above = self.tables.range(k..).find_map(good);
        let key = match (below, above) {
            (Some(b), Some(a)) => Some(if k - b <= a - k { b } else { a }),
            (b, a) => b.or(a),
        };
        match key.and_then(|key| self.tables.get(&key)) {
            Some(Some(t)) => t,
            _ => &self.base,
        }
    }
}

fn grid_key(scale: f64) -> i64 {
    (scale / MODULUS_GRID).round() as i64
}
