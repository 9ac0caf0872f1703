#![doc = include_str!("../README.md")]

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
