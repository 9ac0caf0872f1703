//! Topic names: one place, so the recordings and the ROS node agree.
//!
//! Segment topics are `/softworm/<segment>/<what>` with the segment's configured name made a
//! valid ROS name component (`rear-anchor` -> `rear_anchor`). Plant truth that only a
//! simulation knows lives under `/softworm/sim/`. The daemon's events (lifecycle, service
//! calls, action goals and results, faults) are under `/softworm/events/`: see
//! [`crate::events`].

use crate::RecordError;

/// The namespace of every softworm topic.
pub const NAMESPACE: &str = "/softworm";

/// Measured (manifold) pressure of a segment: `sensor_msgs/FluidPressure`, Pa.
pub const PRESSURE: &str = "pressure";
/// Commanded set-point of a segment (0 when vented): `sensor_msgs/FluidPressure`, Pa.
pub const SETPOINT: &str = "setpoint";
/// Cavity pressure inside a segment (simulation truth, under [`sim_segment`]):
/// `sensor_msgs/FluidPressure`, Pa.
pub const CAVITY_PRESSURE: &str = "cavity_pressure";

/// Tracked axial stretch `l / L` of a segment (a camera or encoder; the simulated plant's
/// truth with tracking noise): `std_msgs/Float64`, at the tracker's frame rate.
pub const AXIAL_STRETCH: &str = "axial_stretch";
/// Tracked radial stretch `b / B` of a segment's outer surface: `std_msgs/Float64`.
pub const RADIAL_STRETCH: &str = "radial_stretch";
/// Tracked twist per deformed length of a segment (rad/m): `std_msgs/Float64`.
pub const TWIST_RATE: &str = "twist_rad_per_m";
/// The geometry topics' names in the order of a tracker sample `[axial, radial, twist]`.
pub const GEOMETRY: [&str; 3] = [AXIAL_STRETCH, RADIAL_STRETCH, TWIST_RATE];
/// Metadata record with every segment's declared actuator: segment name (as configured)
/// -> the actuator file's TOML text (docs/formats.md section 1), so a recording says what
/// was declared without the files it was made from.
pub const ACTUATORS_METADATA: &str = "softworm.actuators";
/// Metadata record describing the run (`source`, `segments`, versions, ...).
pub const RUN_METADATA: &str = "softworm.run";

/// The gait stage, on change: `std_msgs/String`.
pub const GAIT_STAGE: &str = "/softworm/gait/stage";
/// The prong contact switch, on change: `std_msgs/Bool`.
pub const TIP_CONTACT: &str = "/softworm/tip_contact";
/// Path coordinate of the prong tips (simulation truth, m): `std_msgs/Float64`.
pub const SIM_TIP_POSITION: &str = "/softworm/sim/tip_position_m";
/// Path coordinate of the rear end (simulation truth, m): `std_msgs/Float64`.
pub const SIM_REAR_POSITION: &str = "/softworm/sim/rear_position_m";
/// The run's summary as JSON text, once at the end: `std_msgs/String`.
pub const RUN_REPORT: &str = "/softworm/run_report";

/// `name` as a ROS name component: characters other than ASCII letters, digits and `_`
/// become `_` (runs of them one `_`), and a leading digit gets a `_` in front.
pub fn component(name: &str) -> String {
    let mut out = String::with_capacity(name.len() + 1);
    for c in name.chars() {
        let c = if c.is_ascii_alphanumeric() { c } else { '_' };
        if !(c == '_' && out.ends_with('_')) {
            out.push(c);
        }
    }
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, '_');
    }
    out
}

/// Whether two segment names are the same segment, as every command and surface reads a
/// name a user types: the same ROS name component, letters compared without case (`rear
/// anchor`, `rear_anchor`, `REAR-ANCHOR`). Configured names must differ by this, so each
/// segment has topics of its own.
pub fn same_segment(a: &str, b: &str) -> bool {
    component(a.trim()).eq_ignore_ascii_case(&component(b.trim()))
}

/// `/softworm/<segment>/<what>`.
pub fn segment(segment_name: &str, what: &str) -> String {
    format!("{NAMESPACE}/{}/{what}", component(segment_name))
}

/// `/softworm/sim/<segment>/<what>`: simulation truth about a segment.
pub fn sim_segment(segment_name: &str, what: &str) -> String {
    format!("{NAMESPACE}/sim/{}/{what}", component(segment_name))
}

/// Checks a fully qualified ROS 2 topic name: `/` then components of letters, digits and
/// `_`, none empty or starting with a digit, no `__`.
pub fn validate(topic: &str) -> Result<(), RecordError> {
    let bad = |why| {
        Err(RecordError::BadTopic {
            topic: topic.to_string(),
            why,
        })
    };
    let Some(rest) = topic.strip_prefix('/') else {
        return bad("it must start with /");
    };
    if rest.is_empty() {
        return bad("it is empty");
    }
    for part in rest.split('/') {
        if part.is_empty() {
            return bad("it has an empty component (// or a trailing /)");
        }
        if part.starts_with(|c: char| c.is_ascii_digit()) {
            return bad("a component starts with a digit");
        }
        if !part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return bad("a component has a character other than a letter, digit or _");
        }
        if part.contains("__") {
            return bad("it contains __");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_topics_are_valid_ros_names() {
        for name in [
            "rear-anchor",
            "front anchor",
            "2nd",
            "",
            "twister",
            "a--b",
            "_x",
        ] {
            for t in [segment(name, PRESSURE), sim_segment(name, CAVITY_PRESSURE)] {
                validate(&t).unwrap_or_else(|e| panic!("{name:?}: {e}"));
            }
        }
        assert_eq!(
            segment("rear-anchor", PRESSURE),
            "/softworm/rear_anchor/pressure"
        );
        for t in [
            GAIT_STAGE,
            TIP_CONTACT,
            SIM_TIP_POSITION,
            SIM_REAR_POSITION,
            RUN_REPORT,
        ] {
            validate(t).unwrap();
        }
    }

    #[test]
    fn invalid_names_say_why() {
        for t in ["", "/", "a/b", "/a//b", "/a/", "/1a", "/a-b", "/a__b"] {
            assert!(validate(t).is_err(), "{t:?}");
        }
    }
}
