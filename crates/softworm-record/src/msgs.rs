//! ROS 2 message types as serde structs, with their type names and `ros2msg` definitions.
//!
//! Field order and types follow the ROS 2 interface files exactly, because CDR has no field
//! names: the bytes are the fields in declaration order. The same structs can be published
//! with ros2-client (which serialises with CDR through serde as well).

use crate::RecordError;
use byteorder::LittleEndian;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its serde form plus what a recording needs to describe it.
pub trait RosMessage: Serialize {
    /// The ROS type name, `package/msg/Type`.
    const TYPE_NAME: &'static str;
    /// The `ros2msg` schema: the type's own `.msg` text, then for each nested type a line of
    /// 80 `=`, `MSG: package/Type` and its text (the form rosbag2 writes into MCAP).
    const DEFINITION: &'static str;
}

/// CDR encapsulation header for little-endian plain CDR (`CDR_LE`).
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The serialized form ROS 2 puts on the wire and into MCAP: the 4-byte encapsulation header
/// `00 01 00 00`, then the fields as little-endian CDR.
pub fn encode<M: Serialize>(msg: &M) -> Result<Vec<u8>, RecordError> {
    let body = cdr_encoding::to_vec::<M, LittleEndian>(msg)
        .map_err(|e| RecordError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// The inverse of [`encode`]; rejects anything but little-endian plain CDR.
pub fn decode<M: DeserializeOwned>(bytes: &[u8]) -> Result<M, RecordError> {
    let (head, body) = bytes.split_at_checked(4).ok_or_else(|| {
        RecordError::Decode(format!(
            "{} bytes: shorter than the 4-byte encapsulation header",
            bytes.len()
        ))
    })?;
    if head[..2] != CDR_LE[..2] {
        return Err(RecordError::Decode(format!(
            "encapsulation {:02x}{:02x}: only CDR_LE (0001) is read",
            head[0], head[1]
        )));
    }
    cdr_encoding::from_bytes::<M, LittleEndian>(body)
        .map(|(m, _)| m)
        .map_err(|e| RecordError::Decode(e.to_string()))
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the clock's epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second (0..1e9).
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the epoch (saturating at the last representable second).
    pub fn from_nanos(ns: u64) -> Time {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Time {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch (negative times give 0).
    pub fn as_nanos(&self) -> u64 {
        if self.sec < 0 {
            return 0;
        }
        self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// Seconds (finite, >= 0; anything else gives 0) as nanoseconds, rounded.
pub fn secs_to_nanos(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round().min(u64::MAX as f64) as u64
    } else {
        0
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// What the data is about (here: the segment's name).
    pub frame_id: String,
}

/// `sensor_msgs/msg/FluidPressure`: a gauge pressure in Pa (REP 103: SI on topics).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FluidPressure {
    /// Stamp and segment.
    pub header: Header,
    /// Pressure (Pa).
    pub fluid_pressure: f64,
    /// Variance (Pa^2); 0 = unknown.
    pub variance: f64,
}

/// `std_msgs/msg/Float64`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64 {
    /// The value.
    pub data: f64,
}

/// `std_msgs/msg/Bool`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Bool {
    /// The value.
    pub data: bool,
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RosString {
    /// The text.
    pub data: String,
}

// `concat!` needs literals, so the shared pieces of definitions are macros.
macro_rules! separator {
    () => {
        "================================================================================\n"
    };
}
macro_rules! time_msg {
    () => {
        "int32 sec\nuint32 nanosec\n"
    };
}
macro_rules! header_msg {
    () => {
        "builtin_interfaces/Time stamp\nstring frame_id\n"
    };
}
/// A `std_msgs/Header` field's nested definitions: the Header and its Time.
macro_rules! header_deps {
    () => {
        concat!(
            $crate::msgs::separator!(),
            "MSG: std_msgs/Header\n",
            $crate::msgs::header_msg!(),
            $crate::msgs::separator!(),
            "MSG: builtin_interfaces/Time\n",
            $crate::msgs::time_msg!(),
        )
    };
}
// For the definitions of other modules (the 3D scene's, the softworm interfaces').
pub(crate) use {header_deps, header_msg, separator, time_msg};

impl RosMessage for FluidPressure {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/FluidPressure";
    const DEFINITION: &'static str = concat!(
        "std_msgs/Header header\nfloat64 fluid_pressure\nfloat64 variance\n",
        header_deps!(),
    );
}

impl RosMessage for Float64 {
    const TYPE_NAME: &'static str = "std_msgs/msg/Float64";
    const DEFINITION: &'static str = "float64 data\n";
}

impl RosMessage for Bool {
    const TYPE_NAME: &'static str = "std_msgs/msg/Bool";
    const DEFINITION: &'static str = "bool data\n";
}

impl RosMessage for RosString {
    const TYPE_NAME: &'static str = "std_msgs/msg/String";
    const DEFINITION: &'static str = "string data\n";
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyValue {
    /// What the value is.
    pub key: String,
    /// The value, as text.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`: one component's health.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// [`DiagnosticStatus::OK`], `WARN`, `ERROR` or `STALE`.
    pub level: u8,
    /// Component name (`wormd: control loop`).
    pub name: String,
    /// Summary in words.
    pub message: String,
    /// Which hardware (board, plant) it is about.
    pub hardware_id: String,
    /// Details.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// All is well.
    pub const OK: u8 = 0;
    /// Works, with a warning.
    pub const WARN: u8 = 1;
    /// Does not work.
    pub const ERROR: u8 = 2;
    /// No recent information.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`, published on `/diagnostics`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp (`frame_id` empty).
    pub header: Header,
    /// One entry per component.
    pub status: Vec<DiagnosticStatus>,
}

/// `lifecycle_msgs/msg/State`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LifecycleState {
    /// State id (1 unconfigured, 2 inactive, 3 active, 4 finalized, 10-15 transition states).
    pub id: u8,
    /// State label.
    pub label: String,
}

/// `lifecycle_msgs/msg/Transition`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LifecycleTransition {
    /// Transition id (1 configure, 2 cleanup, 3 activate, 4 deactivate, 5-7 shutdown, ...).
    pub id: u8,
    /// Transition label.
    pub label: String,
}

/// `lifecycle_msgs/msg/TransitionEvent`, published on `~/transition_event`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransitionEvent {
    /// When (ns since the Unix epoch).
    pub timestamp: u64,
    /// Which transition.
    pub transition: LifecycleTransition,
    /// From.
    pub start_state: LifecycleState,
    /// To.
    pub goal_state: LifecycleState,
}

macro_rules! key_value_msg {
    () => {
        "string key\nstring value\n"
    };
}
macro_rules! diagnostic_status_msg {
    () => {
        concat!(
            "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n",
            "byte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values\n"
        )
    };
}
macro_rules! state_msg {
    () => {
        "uint8 id\nstring label\n"
    };
}

impl RosMessage for DiagnosticArray {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/DiagnosticArray";
    const DEFINITION: &'static str = concat!(
        "std_msgs/Header header\nDiagnosticStatus[] status\n",
        header_deps!(),
        separator!(),
        "MSG: diagnostic_msgs/DiagnosticStatus\n",
        diagnostic_status_msg!(),
        separator!(),
        "MSG: diagnostic_msgs/KeyValue\n",
        key_value_msg!(),
    );
}

impl RosMessage for TransitionEvent {
    const TYPE_NAME: &'static str = "lifecycle_msgs/msg/TransitionEvent";
    const DEFINITION: &'static str = concat!(
        "uint64 timestamp\nTransition transition\nState start_state\nState goal_state\n",
        separator!(),
        "MSG: lifecycle_msgs/Transition\n",
        state_msg!(),
        separator!(),
        "MSG: lifecycle_msgs/State\n",
        state_msg!(),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_separator_is_80_equals_signs() {
        let sep = separator!();
        assert_eq!(sep.len(), 81);
        assert!(sep.trim_end().bytes().all(|b| b == b'='));
        assert_eq!(FluidPressure::DEFINITION.matches(sep).count(), 2);
    }

    #[test]
    fn fluid_pressure_bytes_are_ros_cdr() {
        let m = FluidPressure {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "ab".into(),
            },
            fluid_pressure: 1.5,
            variance: 0.0,
        };
        let b = encode(&m).unwrap();
        // header, sec, nanosec, string length 3 ("ab\0"), "ab\0", 1 pad byte to 8-byte
        // alignment of the body (offset 15 -> 16), then two float64.
        let mut want = vec![
            0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0, 0,
        ];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&0.0f64.to_le_bytes());
        assert_eq!(b, want);
        assert_eq!(decode::<FluidPressure>(&b).unwrap(), m);
    }

    #[test]
    fn diagnostics_round_trip_through_cdr() {
        let m = DiagnosticArray {
            header: Header::default(),
            status: vec![DiagnosticStatus {
                level: DiagnosticStatus::WARN,
                name: "loop".into(),
                message: "not realtime".into(),
                hardware_id: "sim".into(),
                values: vec![KeyValue {
                    key: "p99_us".into(),
                    value: "12".into(),
                }],
            }],
        };
        assert_eq!(decode::<DiagnosticArray>(&encode(&m).unwrap()).unwrap(), m);
        assert!(DiagnosticArray::DEFINITION.contains("MSG: diagnostic_msgs/KeyValue\n"));
    }

    #[test]
    fn bad_payloads_are_errors() {
        assert!(decode::<Float64>(&[0, 1]).is_err());
        assert!(decode::<Float64>(&[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]).is_err());
        assert!(decode::<Float64>(&[0, 1, 0, 0, 1, 2]).is_err());
    }

    #[test]
    fn time_conversions() {
        assert_eq!(
            Time::from_nanos(1_500_000_000),
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(Time::from_nanos(1_500_000_000).as_nanos(), 1_500_000_000);
        assert_eq!(secs_to_nanos(2.25), 2_250_000_000);
        assert_eq!(secs_to_nanos(-1.0), 0);
        assert_eq!(secs_to_nanos(f64::NAN), 0);
    }
}
