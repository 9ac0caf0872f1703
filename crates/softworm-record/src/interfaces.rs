//! The daemon's own interface types (`softworm_interfaces`, the ROS 2 package in
//! `crates/softworm-ros/ros/softworm_interfaces`), field for field in declaration order. Their
//! `ros2msg` definitions are the package's files themselves, so a recording's schema and the
//! package cannot drift apart.

use crate::msgs::{Header, RosMessage, header_deps, separator};
use serde::{Deserialize, Serialize};

macro_rules! iface {
    ($path:literal) => {
        include_str!(concat!(
            "../../softworm-ros/ros/softworm_interfaces/",
            $path
        ))
    };
}

/// `softworm_interfaces/msg/SegmentState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SegmentState {
    /// Segment name (ROS form).
    pub name: String,
    /// Measured at the manifold (Pa); NaN when no reading.
    pub pressure_pa: f64,
    /// Commanded set-point (Pa); 0 when vented.
    pub setpoint_pa: f64,
    /// The set-point the controller asks for (Pa; 0 when vented).
    pub commanded_pa: f64,
    /// The dump valve is open.
    pub vented: bool,
    /// Model: axial stretch at the measured pressure.
    pub predicted_stretch: f64,
    /// Model: outer diameter (m).
    pub predicted_diameter_m: f64,
    /// Model: twist angle (rad).
    pub predicted_twist_rad: f64,
    /// Model: presses on the tube.
    pub contact: bool,
}

/// `softworm_interfaces/msg/WormState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WormState {
    /// Stamp; `frame_id` is the node's name.
    pub header: Header,
    /// `lifecycle_msgs/State` id.
    pub lifecycle_id: u8,
    /// `lifecycle_msgs/State` label.
    pub lifecycle_label: String,
    /// Controller mode.
    pub mode: String,
    /// Gait stage.
    pub stage: String,
    /// Rear to front.
    pub segments: Vec<SegmentState>,
    /// Completed crawl cycles since configure.
    pub cycles: u32,
    /// Distance crawled (m).
    pub distance_m: f64,
    /// [`WormState::DISTANCE_MODEL`] or [`WormState::DISTANCE_SIM_TRUTH`].
    pub distance_source: u8,
    /// The tips have touched the end plate.
    pub at_plate: bool,
    /// The prongs are in.
    pub inserted: bool,
    /// The prong contact switch.
    pub tip_contact: bool,
    /// Samples arrive from the rig.
    pub link_connected: bool,
    /// The link in words.
    pub link_status: String,
    /// Active faults.
    pub faults: Vec<String>,
    /// Running goal id; 0 = none.
    pub goal_id: u64,
    /// "crawl", "insert" or "".
    pub goal_kind: String,
    /// The recording: off, ok, stopped, disk full.
    pub recording_state: String,
    /// Why it stopped ("" while it records).
    pub recording_detail: String,
    /// Control-loop periods longer than the stall threshold, since start.
    pub loop_stalls: u32,
    /// The longest control-loop period since start (s).
    pub loop_longest_period_s: f64,
    /// Iterations started more than half a period late, since start.
    pub loop_overruns: u64,
    /// The daemon's surfaces.
    pub surface_names: Vec<String>,
    /// Per surface: starting, up, restarting, failed, stopped.
    pub surface_states: Vec<String>,
    /// Per surface: times restarted.
    pub surface_restarts: Vec<u32>,
    /// Why the daemon is ending ("" while it runs).
    pub fatal: String,
}

impl WormState {
    /// Distance estimated from the model.
    pub const DISTANCE_MODEL: u8 = 0;
    /// Distance from the simulated plant's truth.
    pub const DISTANCE_SIM_TRUTH: u8 = 1;
}

impl RosMessage for SegmentState {
    const TYPE_NAME: &'static str = "softworm_interfaces/msg/SegmentState";
    const DEFINITION: &'static str = iface!("msg/SegmentState.msg");
}

impl RosMessage for WormState {
    const TYPE_NAME: &'static str = "softworm_interfaces/msg/WormState";
    const DEFINITION: &'static str = concat!(
        iface!("msg/WormState.msg"),
        header_deps!(),
        separator!(),
        "MSG: softworm_interfaces/SegmentState\n",
        iface!("msg/SegmentState.msg"),
    );
}

/// `softworm_interfaces/srv/SetSegmentPressure` request.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SetSegmentPressureRequest {
    /// Segment name.
    pub segment: String,
    /// Gauge pressure (Pa).
    pub pressure_pa: f64,
}

/// `softworm_interfaces/srv/SetSegmentPressure` response.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SetSegmentPressureResponse {
    /// Accepted.
    pub success: bool,
    /// What happened, or why not.
    pub message: String,
}

/// `softworm_interfaces/action/Crawl` goal.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CrawlGoal {
    /// Distance to cover (m); 0 = no limit.
    pub distance_m: f64,
    /// Cycles; 0 = no limit.
    pub cycles: u32,
}

/// `softworm_interfaces/action/Crawl` result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CrawlResult {
    /// Reached its aim.
    pub success: bool,
    /// Tip displacement since the goal began (m): the simulation's truth on a simulated rig,
    /// the model's estimate on hardware (`WormState.distance_source`).
    pub distance_m: f64,
    /// Cycles done.
    pub cycles: u32,
    /// Why it ended, what is held, the distance by the model's estimate.
    pub message: String,
}

/// `softworm_interfaces/action/Crawl` feedback.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CrawlFeedback {
    /// Tip displacement so far (m), as [`CrawlResult::distance_m`].
    pub distance_m: f64,
    /// Cycles so far.
    pub cycles: u32,
    /// Gait stage.
    pub stage: String,
}

/// `softworm_interfaces/action/Insert` goal.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InsertGoal {
    /// Believed hole angle (rad).
    pub hole_angle_rad: f64,
    /// Tolerance (rad).
    pub tolerance_rad: f64,
}

/// `softworm_interfaces/action/Insert` result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InsertResult {
    /// The prongs are in.
    pub inserted: bool,
    /// Twist angle at the end (rad).
    pub angle_rad: f64,
    /// Angles tried.
    pub attempts: u32,
    /// Why it ended.
    pub message: String,
}

/// `softworm_interfaces/action/Insert` feedback.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InsertFeedback {
    /// Angles tried so far.
    pub attempt: u32,
    /// Commanded twist angle (rad).
    pub twist_angle_rad: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn definitions_are_the_package_files() {
        assert!(WormState::DEFINITION.starts_with("# The worm and its daemon"));
        assert!(WormState::DEFINITION.contains("MSG: softworm_interfaces/SegmentState\n"));
        assert!(SegmentState::DEFINITION.contains("float64 predicted_diameter_m"));
    }

    #[test]
    fn worm_state_round_trips_through_cdr() {
        let m = WormState {
            lifecycle_id: 3,
            lifecycle_label: "active".into(),
            segments: vec![SegmentState {
                name: "extender".into(),
                pressure_pa: 60e3,
                ..Default::default()
            }],
            faults: vec!["leak".into()],
            goal_id: 7,
            ..Default::default()
        };
        let b = crate::msgs::encode(&m).unwrap();
        assert_eq!(crate::msgs::decode::<WormState>(&b).unwrap(), m);
    }
}

/// `softworm_interfaces/msg/ControllerStep`: one control step, what the controller read and
/// what it commanded (see [`CONTROLLER_STEPS`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerStep {
    /// Step index from 0.
    pub step: u64,
    /// The step's time on the controller's clock (s).
    pub time_s: f64,
    /// What was done to the controller since the step before, each as JSON.
    pub events: Vec<String>,
    /// A new sample was read at this step.
    pub has_sample: bool,
    /// The sample's counter.
    pub seq: u32,
    /// The sample's time on the rig's clock (s).
    pub sample_time_s: f64,
    /// Manifold pressure per rig channel (Pa).
    pub pressure_pa: [f64; 8],
    /// Bit `i` set: channel `i` has a reading.
    pub pressure_valid: u8,
    /// The sample has a supply reading.
    pub has_supply: bool,
    /// Supply pressure (Pa).
    pub supply_pa: f64,
    /// The prong contact switch.
    pub tip_contact: bool,
    /// The sample has a tether-encoder reading.
    pub has_travel: bool,
    /// The rear end's travel (m).
    pub travel_m: f64,
    /// Set-point per rig channel (Pa).
    pub setpoint_pa: [f64; 8],
    /// Bit `i` set: channel `i` vented.
    pub vent_mask: u8,
}

impl ControllerStep {
    /// Step `step` at `time_s`: what was done to the controller before it (`events`, JSON
    /// each), the sample it read and the command it gave.
    pub fn new(
        step: u64,
        time_s: f64,
        events: Vec<String>,
        sample: Option<&softworm_hal::Sample>,
        command: &softworm_hal::Command,
    ) -> ControllerStep {
        let mut pressure_pa = [0.0; 8];
        let mut pressure_valid = 0u8;
        if let Some(x) = sample {
            for (i, p) in x.pressure_pa.iter().enumerate().take(8) {
                if let Some(p) = p {
                    pressure_pa[i] = *p;
                    pressure_valid |= 1 << i;
                }
            }
        }
        let mut setpoint_pa = [0.0; 8];
        for (d, s) in setpoint_pa.iter_mut().zip(&command.setpoint_pa) {
            *d = *s;
        }
        ControllerStep {
            step,
            time_s,
            events,
            has_sample: sample.is_some(),
            seq: sample.map_or(0, |x| x.seq),
            sample_time_s: sample.map_or(0.0, |x| x.time_s),
            pressure_pa,
            pressure_valid,
            has_supply: sample.is_some_and(|x| x.supply_pa.is_some()),
            supply_pa: sample.and_then(|x| x.supply_pa).unwrap_or(0.0),
            tip_contact: sample.is_some_and(|x| x.tip_contact),
            has_travel: sample.is_some_and(|x| x.travel_m.is_some()),
            travel_m: sample.and_then(|x| x.travel_m).unwrap_or(0.0),
            setpoint_pa,
            vent_mask: command.vent_mask,
        }
    }

    /// The sample the step read, if any.
    pub fn sample(&self) -> Option<softworm_hal::Sample> {
        self.has_sample.then(|| softworm_hal::Sample {
            time_s: self.sample_time_s,
            seq: self.seq,
            pressure_pa: std::array::from_fn(|i| {
                (i < 8 && self.pressure_valid & (1 << i) != 0).then(|| self.pressure_pa[i])
            }),
            supply_pa: self.has_supply.then_some(self.supply_pa),
            tip_contact: self.tip_contact,
            travel_m: self.has_travel.then_some(self.travel_m),
        })
    }

    /// The command the step gave.
    pub fn command(&self) -> softworm_hal::Command {
        let mut c = softworm_hal::Command::VENT_ALL;
        for (d, s) in c.setpoint_pa.iter_mut().zip(&self.setpoint_pa) {
            *d = *s;
        }
        c.vent_mask = self.vent_mask;
        c
    }
}

impl RosMessage for ControllerStep {
    const TYPE_NAME: &'static str = "softworm_interfaces/msg/ControllerStep";
    const DEFINITION: &'static str = iface!("msg/ControllerStep.msg");
}

/// The topic a recording carries every control step on, for `wormctl replay`, under the
/// recording's namespace (`/softworm` unless remapped).
pub const CONTROLLER_STEPS: &str = "controller_steps";

/// The topic for the steps in `namespace` (`/softworm` -> `/softworm/controller_steps`).
pub fn controller_steps_topic(namespace: &str) -> String {
    format!("{}/{CONTROLLER_STEPS}", namespace.trim_end_matches('/'))
}
