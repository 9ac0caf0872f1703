//! What goes on the wire that `softworm-record` does not already define: the standard
//! services' requests and responses (std_srvs, lifecycle_msgs), and a wrapper that makes any
//! serde message a ros2-client [`Message`](ros2_client::Message).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
pub use softworm_record::{LifecycleState, LifecycleTransition};

/// Any serde struct laid out as its ROS interface, as a ros2-client message (the record
/// crate's types cannot implement ros2-client's trait themselves: it knows no ROS).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Wire<T>(pub T);

impl<T: Serialize + DeserializeOwned> ros2_client::Message for Wire<T> {}

/// `rosgraph_msgs/msg/Clock`: the simulated time, on `/clock`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    /// The time.
    pub clock: softworm_record::Time,
}

/// An empty ROS request: IDL needs at least one member, so rosidl adds one `uint8`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Empty {
    /// Always 0.
    pub structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger` response.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Done.
    pub success: bool,
    /// What happened, or why not.
    pub message: String,
}

/// `lifecycle_msgs/srv/ChangeState` request.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChangeStateRequest {
    /// By id, or (id 0) by label.
    pub transition: LifecycleTransition,
}

/// `lifecycle_msgs/srv/ChangeState` response (the reason of a refusal goes to `/rosout`:
/// the service has no field for it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChangeStateResponse {
    /// The transition was made.
    pub success: bool,
}

/// `lifecycle_msgs/srv/GetState` response.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetStateResponse {
    /// The state now.
    pub current_state: LifecycleState,
}

/// `lifecycle_msgs/srv/GetAvailableStates` response.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableStatesResponse {
    /// Every state the node can be in.
    pub available_states: Vec<LifecycleState>,
}

/// `lifecycle_msgs/msg/TransitionDescription`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransitionDescription {
    /// The transition.
    pub transition: LifecycleTransition,
    /// From.
    pub start_state: LifecycleState,
    /// To.
    pub goal_state: LifecycleState,
}

/// `lifecycle_msgs/srv/GetAvailableTransitions` response.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GetAvailableTransitionsResponse {
    /// What `~/change_state` accepts now.
    pub available_transitions: Vec<TransitionDescription>,
}
