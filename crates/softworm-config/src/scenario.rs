//! A tube run: the plant, the robot as the controller knows it, the gait, and the clock.

use softworm_control::{GaitConfig, Role, SegmentSpec};
use softworm_model::Tube;
use softworm_plant::PlantConfig;

/// Everything one simulated run needs.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The simulated world (pneumatics, tube, sensors, faults, seed).
    pub plant: PlantConfig,
    /// The robot as the controller is told it (segments, roles, channels, limits).
    pub segments: Vec<SegmentSpec>,
    /// How to walk.
    pub gait: GaitConfig,
    /// Control loop rate (Hz).
    pub control_rate_hz: f64,
    /// Give up after this much simulated time (s).
    pub max_sim_time_s: f64,
    /// Rate of the recorded trace (Hz).
    pub trace_rate_hz: f64,
}

/// Pressure limits of the default worm (Pa) and set-point rate (Pa/s).
pub const DEFAULT_LIMITS_PA: [f64; 4] = [150e3, 120e3, 150e3, 100e3];
/// Default set-point rate limit (Pa/s).
pub const DEFAULT_RATE_PA_PER_S: f64 = 200e3;

impl Scenario {
    /// The worm and its tube as the 3D scene draws them (`softworm_record::scene`): the
    /// route, each segment's rest length and diameter, connector, limit and kind, and where
    /// the prong tips start. The segments pair with the plant's by position (rear to front),
    /// as the plant is built from them.
    pub fn worm_shape(&self) -> softworm_record::scene::WormShape {
        use softworm_record::scene::{BodyShape, TubeShape, WormShape};
        let r = &self.plant.route;
        let bodies: Vec<BodyShape> = self
            .segments
            .iter()
            .enumerate()
            .map(|(i, s)| BodyShape {
                name: softworm_record::topics::component(&s.name),
                length_m: s.actuator.geometry.length_m,
                diameter_m: 2.0 * s.actuator.geometry.outer_radius_m(),
                connector_m: self
                    .plant
                    .segments
                    .get(i)
                    .map_or(0.0, |p| p.connector_length_m),
                max_pressure_pa: s.max_pressure_pa,
                anchor: matches!(s.role, Role::RearAnchor | Role::FrontAnchor),
                twister: s.role == Role::Twister,
            })
            .collect();
        let prong = self.plant.mechanics.prong_length_m;
        let start_tip_m = self.plant.mechanics.start_rear_m
            + bodies
                .iter()
                .map(|b| b.length_m + b.connector_m)
                .sum::<f64>()
            + prong;
        WormShape {
            tube: TubeShape {
                inner_radius_m: r.inner_radius_m,
                straight_in_m: r.straight_in_m,
                bend_radius_m: r.bend_radius_m,
                bend_angle_rad: r.bend_angle_rad,
                straight_out_m: r.straight_out_m,
                hole_offset_rad: r.plate.hole_offset_rad,
            },
            bodies,
            prong_length_m: prong,
            start_tip_m,
        }
    }

    /// Makes `actuator` the controller's belief about segment `i` (e.g. a calibrated
    /// actuator file): the plant keeps its own copy, and the tube stays the scenario's (the
    /// belief changes, the world does not).
    pub fn believe(&mut self, i: usize, actuator: softworm_model::ActuatorParams) {
        let tube = self.segments[i].actuator.tube;
        self.segments[i].actuator = actuator;
        self.segments[i].actuator.tube = tube;
    }

    /// The paper's worm in the default tube (the plant's `paper_worm`), with the controller
    /// told the tube's bore, the route length and the hole angle within +-25 deg.
    pub fn paper_worm() -> Self {
        let plant = PlantConfig::paper_worm();
        let segments = plant
            .segments
            .iter()
            .zip(Role::ALL)
            .enumerate()
            .map(|(i, (s, role))| {
                let mut actuator = s.actuator.clone();
                actuator.tube = Some(Tube {
                    inner_radius_m: plant.route.inner_radius_m,
                });
                SegmentSpec {
                    name: s.name.clone(),
                    role,
                    channel: i,
                    actuator,
                    max_pressure_pa: DEFAULT_LIMITS_PA[i],
                    max_rate_pa_per_s: DEFAULT_RATE_PA_PER_S,
                }
            })
            .collect();
        let mut sc = Self {
            plant,
            segments,
            gait: GaitConfig::default(),
            control_rate_hz: 1000.0,
            max_sim_time_s: 900.0,
            trace_rate_hz: 50.0,
        };
        sc.sync_gait_with_route();
        sc
    }

    /// What the controller may know of the route: the distance from the prong tips to the
    /// plate (the tube's drawing) and the insertion depth. The hole angle it is told only
    /// within its tolerance, and it keeps its own estimate.
    pub fn sync_gait_with_route(&mut self) {
        let route = &self.plant.route;
        let tip0 = self.plant.mechanics.start_rear_m + self.plant.rest_body_length_m();
        self.gait.route_length_m = (route.end_m() - tip0).max(1e-3);
        self.gait.insert_depth_m = route.plate.insert_depth_m;
        self.gait.align_tolerance_rad = route.plate.align_tolerance_rad;
        for s in &mut self.segments {
            s.actuator.tube = Some(Tube {
                inner_radius_m: route.inner_radius_m,
            });
        }
    }
}
