//! What happens to the daemon besides its data: lifecycle transitions, service calls,
//! action goals and results, faults. Each kind has its own topic under
//! `/softworm/events/`, and every event is a `std_msgs/msg/String` holding one JSON object,
//! so a recording stays all-`ros2msg` (rosbags refuses a file with any other channel) and
//! any reader can print it without softworm's types.
//!
//! Naming: `/softworm/events/<kind>` with `<kind>` plural for things that repeat
//! (`service_calls`, `action_goals`, `action_results`, `faults`) and `lifecycle` for the
//! node's state. The JSON always has `"event"` (the kind, singular) and the fields below;
//! the service, action and node names are the live node's fully qualified ROS names.

use crate::msgs::RosString;
use serde::Serialize;

/// Lifecycle transitions of the node: `std_msgs/String`, JSON [`Event::Lifecycle`].
pub const LIFECYCLE: &str = "/softworm/events/lifecycle";
/// Service calls the node answered (every request that is not an action goal):
/// `std_msgs/String`, JSON [`Event::ServiceCall`].
pub const SERVICE_CALLS: &str = "/softworm/events/service_calls";
/// Action goals the node received (`crawl`, `insert`), accepted or refused:
/// `std_msgs/String`, JSON [`Event::ActionGoal`].
pub const ACTION_GOALS: &str = "/softworm/events/action_goals";
/// Action results the node sent: `std_msgs/String`, JSON [`Event::ActionResult`].
pub const ACTION_RESULTS: &str = "/softworm/events/action_results";
/// Faults (the controller's, the driver's, the recorder's own): `std_msgs/String`, JSON
/// [`Event::Fault`].
pub const FAULTS: &str = "/softworm/events/faults";

/// One event, recorded as JSON on its topic ([`Event::topic`], [`Event::message`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// A lifecycle transition (ROS 2 managed-node states: `unconfigured`, `inactive`,
    /// `active`, `finalized`).
    Lifecycle {
        /// The transition's name (`configure`, `activate`, `deactivate`, `shutdown`, ...).
        transition: String,
        /// The state before.
        from: String,
        /// The state after.
        to: String,
    },
    /// A service call and its answer.
    ServiceCall {
        /// The service's name (e.g. `/softworm/vent`).
        service: String,
        /// The request's fields.
        request: serde_json::Value,
        /// The response's fields.
        response: serde_json::Value,
    },
    /// An action goal, accepted or not.
    ActionGoal {
        /// The action's name (e.g. `/softworm/crawl`).
        action: String,
        /// The goal's id when accepted (`null` when refused): the node's own goal number,
        /// in decimal, as `WormState.goal_id` shows it and [`Event::ActionResult`] repeats
        /// it (the ROS goal UUID stays on the wire).
        goal_id: Option<String>,
        /// The goal's fields, as in the action's goal message (a NaN is `null`).
        goal: serde_json::Value,
        /// Whether the node accepted it.
        accepted: bool,
        /// The node's answer: `goal N accepted`, or why it refused the goal (a ROS goal
        /// response has no field for it).
        message: String,
    },
    /// An action's result.
    ActionResult {
        /// The action's name.
        action: String,
        /// The goal's id, as in its [`Event::ActionGoal`].
        goal_id: String,
        /// `succeeded`, `aborted` or `canceled`.
        status: String,
        /// The result's fields.
        result: serde_json::Value,
    },
    /// A fault and what it did.
    Fault {
        /// Who reported it (`controller`, `driver`, `recorder`, ...).
        source: String,
        /// What went wrong, as the reporter says it.
        message: String,
    },
}

impl Event {
    /// The topic this kind of event is recorded on.
    pub fn topic(&self) -> &'static str {
        match self {
            Event::Lifecycle { .. } => LIFECYCLE,
            Event::ServiceCall { .. } => SERVICE_CALLS,
            Event::ActionGoal { .. } => ACTION_GOALS,
            Event::ActionResult { .. } => ACTION_RESULTS,
            Event::Fault { .. } => FAULTS,
        }
    }

    /// The event as one JSON object in a `std_msgs/String`.
    pub fn message(&self) -> RosString {
        // Serialising a tagged enum of strings, bools and `Value`s into a string cannot
        // fail (no maps with non-string keys, no I/O).
        let data = serde_json::to_string(self).unwrap_or_else(|e| {
            format!(
                "{{\"event\":\"unencodable\",\"error\":{:?}}}",
                e.to_string()
            )
        });
        RosString { data }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::validate;

    #[test]
    fn every_event_topic_is_a_valid_ros_name_and_the_json_names_its_kind() {
        let events = [
            Event::Lifecycle {
                transition: "activate".into(),
                from: "inactive".into(),
                to: "active".into(),
            },
            Event::ServiceCall {
                service: "/softworm/vent".into(),
                request: serde_json::json!({}),
                response: serde_json::json!({"success": true, "message": ""}),
            },
            Event::ActionGoal {
                action: "/softworm/crawl".into(),
                goal_id: Some("1".into()),
                goal: serde_json::json!({"distance_m": 0.0, "cycles": 3}),
                accepted: true,
                message: "goal 1 accepted".into(),
            },
            Event::ActionResult {
                action: "/softworm/crawl".into(),
                goal_id: "1".into(),
                status: "succeeded".into(),
                result: serde_json::json!({"cycles_done": 3}),
            },
            Event::Fault {
                source: "controller".into(),
                message: "leak on rear anchor".into(),
            },
        ];
        let kinds = [
            "lifecycle",
            "service_call",
            "action_goal",
            "action_result",
            "fault",
        ];
        for (e, kind) in events.iter().zip(kinds) {
            validate(e.topic()).unwrap();
            let v: serde_json::Value = serde_json::from_str(&e.message().data).unwrap();
            assert_eq!(v["event"], kind, "{v}");
        }
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&events[0].message().data).unwrap(),
            serde_json::json!({"event": "lifecycle", "transition": "activate",
                "from": "inactive", "to": "active"})
        );
        let refused = Event::ActionGoal {
            action: "/softworm/insert".into(),
            goal_id: None,
            goal: serde_json::json!({"hole_angle_rad": -0.5, "tolerance_rad": 0.4}),
            accepted: false,
            message: "the tips have not touched the end plate: crawl to it first".into(),
        };
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&refused.message().data).unwrap(),
            serde_json::json!({"event": "action_goal", "action": "/softworm/insert",
                "goal_id": null, "goal": {"hole_angle_rad": -0.5, "tolerance_rad": 0.4},
                "accepted": false,
                "message": "the tips have not touched the end plate: crawl to it first"})
        );
    }
}
