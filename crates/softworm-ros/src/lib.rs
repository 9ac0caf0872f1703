//! softworm's ROS 2 node, on ros2-client (RustDDS): the runtime's state, events and commands
//! as a managed (lifecycle) node's topics, services, actions and parameters, so a ROS 2 user
//! drives the worm from rclpy, rclcpp or Foxglove as any ROS 2 driver.
//!
//! **Owns**: translating between ROS 2 and [`softworm_runtime`]'s [`Handle`] (the pure part in
//! [`translate`]), the DDS participant and node, the publishing rates, and the threads that
//! run them ([`RosNode::start`] / [`RosNode::stop`]), supervised: a participant that dies is
//! noticed (its threads are watched) and the node rebuilt in place.
//!
//! **Works around** RustDDS 0.15 ending its participant's event loop and discovery thread on
//! any `poll` error, `EINTR` included, so that a SIGSTOP/SIGCONT (a debugger, a suspended
//! laptop) leaves a process with no DDS and no word of it. The fix belongs upstream (retry
//! `poll` on `ErrorKind::Interrupted` in `dp_event_loop.rs` and `discovery.rs`); until then the
//! node watches those threads and is rebuilt when they end.
//!
//! **Must not touch**: the control loop (it only talks through the `Handle`: requests,
//! snapshots and an event subscription, never waiting on the loop's thread), physics,
//! control decisions, files or other surfaces. The lifecycle lives in the runtime; the node
//! only names it the ROS way.
//!
//! The interface (names relative to the namespace, `/softworm` by default):
//!
//! | name | kind | type |
//! |---|---|---|
//! | `<segment>/pressure`, `<segment>/setpoint` | topic, 100 Hz | `sensor_msgs/msg/FluidPressure` (Pa) |
//! | `state` | topic, 50 Hz | `softworm_interfaces/msg/WormState` |
//! | `/tf`, `scene` | topics, 10 Hz | `tf2_msgs/msg/TFMessage`, `visualization_msgs/msg/MarkerArray` (the worm in 3D) |
//! | `/clock` | topic (simulated worm) | `rosgraph_msgs/msg/Clock` |
//! | `/diagnostics` | topic, 1 Hz | `diagnostic_msgs/msg/DiagnosticArray` (a status per part and per segment) |
//! | `/rosout` | topic | `rcl_interfaces/msg/Log` (events, faults, refusals) |
//! | `<node>/transition_event` | topic | `lifecycle_msgs/msg/TransitionEvent` |
//! | `<node>/change_state`, `get_state`, `get_available_states`, `get_available_transitions` | services | `lifecycle_msgs/srv/*` |
//! | `vent`, `stop`, `clear_faults` | services | `std_srvs/srv/Trigger` |
//! | `set_segment_pressure` | service | `softworm_interfaces/srv/SetSegmentPressure` |
//! | `crawl`, `insert` | actions | `softworm_interfaces/action/Crawl`, `Insert` |
//! | `<node>/get_parameters` ... and `/parameter_events` | parameters | the gait's tunables, `use_sim_time` |
//!
//! Start values come from the command line as a ROS 2 node takes it ([`ros_args`]: `--ros-args
//! -p`, `--params-file`, `-r __node:=`/`__ns:=`), parsed here and applied by the shell.

mod dds_watch;
mod node;
mod options;
pub mod ros_args;
pub mod translate;
pub mod wire;

pub use node::RosNode;
pub use options::{
    DiscoveryRange, MAX_DDS_TOPIC, MAX_DOMAIN_ID, Rates, RosOptions, check_dds_names,
    dds_topic_names, parse_range,
};
pub use softworm_runtime::Handle;

/// Why the node could not start.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// The options (or the environment they came from) are off.
    #[error("ROS options: {0}")]
    Options(String),
    /// DDS or ros2-client refused to create something.
    #[error(
        "ROS 2 / DDS: {0} (is another process using this domain's ports, or is the namespace valid?)"
    )]
    Dds(String),
    /// The node's thread could not start or ended.
    #[error("the ROS node's thread: {0}")]
    Thread(String),
    /// Another node of the same name is on the domain.
    #[error("{0}")]
    Taken(String),
}
