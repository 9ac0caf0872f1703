//! The worm in its tube as ROS 2 3D messages: `/tf` frames (`tf2_msgs/msg/TFMessage`) and
//! markers (`visualization_msgs/msg/MarkerArray`) that RViz and Foxglove's 3D panel show,
//! live and from a recording. Pure: the tube's shape, the segments' rest shapes and their
//! state now come in, messages go out.
//!
//! Frames: `tube` is fixed, its origin on the centre line at the entrance, `x` along the
//! first straight, the bend turning towards `+y`, `z` up. Each segment has a frame named as
//! its topics' `frame_id` (`rear_anchor`, ...), a child of `tube`, at the segment's middle
//! on the centre line with `x` along the tube (the twister's also turned by its twist), and
//! `tip` is at the prong tips. The centre line, the end plate and its holes, every segment
//! as a cylinder of its current length and diameter coloured by its pressure against its
//! limit, a ring on each anchor that presses on the tube, and the two prongs at the
//! twister's angle are markers in the `tube` frame.

use crate::msgs::{Header, RosMessage, Time, header_deps, separator};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// `geometry_msgs/msg/Vector3` (also `Point`: the same fields).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A turn by `yaw` about `z`, then by `roll` about the turned `x` (the tube's axis).
    pub fn yaw_roll(yaw: f64, roll: f64) -> Quaternion {
        let (sy, cy) = (yaw / 2.0).sin_cos();
        let (sr, cr) = (roll / 2.0).sin_cos();
        // q = q_z(yaw) * q_x(roll)
        Quaternion {
            x: cy * sr,
            y: sy * sr,
            z: sy * cr,
            w: cy * cr,
        }
    }

    /// The turn taking a marker's `z` (a cylinder's axis) onto the tube's axis at heading
    /// `yaw`: a quarter turn about `y`, after the yaw.
    pub fn axis_along(yaw: f64) -> Quaternion {
        let (sy, cy) = (yaw / 2.0).sin_cos();
        let (sp, cp) = (PI / 4.0).sin_cos();
        // q = q_z(yaw) * q_y(pi/2)
        Quaternion {
            x: -sy * sp,
            y: cy * sp,
            z: sy * cp,
            w: cy * cp,
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Where the child's origin is in the parent (m).
    pub translation: Vector3,
    /// The child's orientation in the parent.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Parent to child.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    /// Red, 0 to 1.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
    /// Opacity.
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; always empty here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and frame.
    pub header: Header,
    /// Format.
    pub format: String,
    /// Bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile` (always empty here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name.
    pub filename: String,
    /// Bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker`, as ROS 2 Jazzy and later define it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace: with `id`, the marker's identity.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// [`Marker::CYLINDER`], ...
    #[serde(rename = "type")]
    pub kind: i32,
    /// [`Marker::ADD`] or [`Marker::DELETE`].
    pub action: i32,
    /// Pose in the frame.
    pub pose: Pose,
    /// Size (m).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRgba,
    /// How long it stays without an update (0: for ever).
    pub lifetime: Duration,
    /// Follows its frame.
    pub frame_locked: bool,
    /// A line strip's points.
    pub points: Vec<Vector3>,
    /// Per-point colours.
    pub colors: Vec<ColorRgba>,
    /// Unused.
    pub texture_resource: String,
    /// Unused.
    pub texture: CompressedImage,
    /// Unused.
    pub uv_coordinates: Vec<UvCoordinate>,
    /// Unused.
    pub text: String,
    /// Unused.
    pub mesh_resource: String,
    /// Unused.
    pub mesh_file: MeshFile,
    /// Unused.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// A cylinder (axis along the marker's `z`).
    pub const CYLINDER: i32 = 3;
    /// A line strip through `points`.
    pub const LINE_STRIP: i32 = 4;
    /// Add or replace.
    pub const ADD: i32 = 0;
    /// Remove this id.
    pub const DELETE: i32 = 2;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}

/// The tube's centre line and end plate (the plant's route).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TubeShape {
    /// Inner radius (m).
    pub inner_radius_m: f64,
    /// Straight run before the bend (m).
    pub straight_in_m: f64,
    /// Centre-line radius of the bend (m).
    pub bend_radius_m: f64,
    /// Angle of the bend (rad).
    pub bend_angle_rad: f64,
    /// Straight run after the bend, to the plate (m).
    pub straight_out_m: f64,
    /// Angle of the hole pair about the tube's axis (rad).
    pub hole_offset_rad: f64,
}

impl TubeShape {
    /// The plate's path coordinate (m).
    pub fn end_m(&self) -> f64 {
        self.straight_in_m + self.bend_radius_m * self.bend_angle_rad + self.straight_out_m
    }

    /// The centre line's point (in the plane, `z` = 0) and heading at path coordinate `s`;
    /// beyond either end the straight runs on.
    pub fn at(&self, s: f64) -> (f64, f64, f64) {
        let (l1, r, th) = (self.straight_in_m, self.bend_radius_m, self.bend_angle_rad);
        if s <= l1 {
            (s, 0.0, 0.0)
        } else if s <= l1 + r * th {
            let phi = (s - l1) / r;
            (l1 + r * phi.sin(), r * (1.0 - phi.cos()), phi)
        } else {
            let d = s - l1 - r * th;
            (
                l1 + r * th.sin() + d * th.cos(),
                r * (1.0 - th.cos()) + d * th.sin(),
                th,
            )
        }
    }
}

/// A segment's rest shape and place in the body (rear to front).
#[derive(Clone, Debug, PartialEq)]
pub struct BodyShape {
    /// Frame and marker name (the ROS form: `rear_anchor`).
    pub name: String,
    /// Rest length (m).
    pub length_m: f64,
    /// Rest outer diameter (m).
    pub diameter_m: f64,
    /// The connector in front of it (m).
    pub connector_m: f64,
    /// Pressure limit (Pa), for the colour.
    pub max_pressure_pa: f64,
    /// An anchor: marked when it presses on the tube.
    pub anchor: bool,
    /// The twister: carries the prongs, its frame turned by its twist.
    pub twister: bool,
}

/// The worm's shape for a scene: the tube, the segments and the prongs.
#[derive(Clone, Debug, PartialEq)]
pub struct WormShape {
    /// The tube.
    pub tube: TubeShape,
    /// The segments, rear to front.
    pub bodies: Vec<BodyShape>,
    /// How far the prongs reach past the last connector (m).
    pub prong_length_m: f64,
    /// The prong tips' path coordinate at the start (the distance is counted from there).
    pub start_tip_m: f64,
}

/// One segment now.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentNow {
    /// Measured pressure (Pa; NaN: no reading).
    pub pressure_pa: f64,
    /// Axial stretch (the model's, at the measured pressure).
    pub stretch: f64,
    /// Outer diameter (m).
    pub diameter_m: f64,
    /// End twist (rad).
    pub twist_rad: f64,
    /// Presses on the tube.
    pub contact: bool,
}

/// Where each segment is along the centre line now: `(rear_m, front_m)`, rear to front.
pub fn spans(shape: &WormShape, now: &[SegmentNow], distance_m: f64) -> Vec<(f64, f64)> {
    let mut cursor = tip_m(shape, distance_m) - shape.prong_length_m;
    let mut out = vec![(0.0, 0.0); shape.bodies.len()];
    for (i, b) in shape.bodies.iter().enumerate().rev() {
        let front = cursor - b.connector_m;
        let rear = front - length(b, now.get(i));
        out[i] = (rear, front);
        cursor = rear;
    }
    out
}

/// The prong tips' path coordinate after `distance_m` (none known: the start).
pub fn tip_m(shape: &WormShape, distance_m: f64) -> f64 {
    shape.start_tip_m
        + if distance_m.is_finite() {
            distance_m
        } else {
            0.0
        }
}

fn length(b: &BodyShape, now: Option<&SegmentNow>) -> f64 {
    match now {
        Some(n) if n.stretch.is_finite() && n.stretch > 0.0 => b.length_m * n.stretch,
        _ => b.length_m,
    }
}

fn diameter(b: &BodyShape, now: Option<&SegmentNow>) -> f64 {
    match now {
        Some(n) if n.diameter_m.is_finite() && n.diameter_m > 0.0 => n.diameter_m,
        _ => b.diameter_m,
    }
}

/// From blue (vented) through green to red (at the limit); grey without a reading.
pub fn pressure_colour(pressure_pa: f64, max_pa: f64) -> ColorRgba {
    if !pressure_pa.is_finite() || !max_pa.is_finite() || max_pa <= 0.0 {
        return ColorRgba {
            r: 0.5,
            g: 0.5,
            b: 0.5,
            a: 0.9,
        };
    }
    let f = (pressure_pa / max_pa).clamp(0.0, 1.0) as f32;
    let (r, g, b) = if f < 0.5 {
        (0.0, 2.0 * f, 1.0 - 2.0 * f)
    } else {
        (2.0 * f - 1.0, 2.0 - 2.0 * f, 0.0)
    };
    ColorRgba { r, g, b, a: 0.9 }
}

fn point(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

/// The `/tf` frames and the markers of the worm now.
pub fn scene(
    shape: &WormShape,
    now: &[SegmentNow],
    distance_m: f64,
    stamp: Time,
) -> (TfMessage, MarkerArray) {
    let header = |frame: &str| Header {
        stamp,
        frame_id: frame.into(),
    };
    let tube = &shape.tube;
    let spans = spans(shape, now, distance_m);
    let mut transforms = Vec::new();
    let mut markers = Vec::new();
    let marker = |ns: &str, id: i32, kind: i32| Marker {
        header: header("tube"),
        ns: ns.into(),
        id,
        kind,
        action: Marker::ADD,
        ..Default::default()
    };
    // The tube: centre line and walls (in the plane), every 2 mm.
    let n = ((tube.end_m() / 2e-3).ceil() as usize).clamp(2, 5_000);
    let mut centre = marker("tube", 0, Marker::LINE_STRIP);
    let mut left = marker("tube", 1, Marker::LINE_STRIP);
    let mut right = marker("tube", 2, Marker::LINE_STRIP);
    for k in 0..=n {
        let s = tube.end_m() * k as f64 / n as f64;
        let (x, y, h) = tube.at(s);
        let (nx, ny) = (-h.sin(), h.cos());
        centre.points.push(point(x, y, 0.0));
        left.points.push(point(
            x + nx * tube.inner_radius_m,
            y + ny * tube.inner_radius_m,
            0.0,
        ));
        right.points.push(point(
            x - nx * tube.inner_radius_m,
            y - ny * tube.inner_radius_m,
            0.0,
        ));
    }
    for (m, width, grey) in [
        (&mut centre, 3e-4, 0.6),
        (&mut left, 6e-4, 0.3),
        (&mut right, 6e-4, 0.3),
    ] {
        m.scale.x = width;
        m.color = ColorRgba {
            r: grey,
            g: grey,
            b: grey,
            a: 1.0,
        };
    }
    markers.extend([centre, left, right]);
    // The end plate and its two holes.
    let (px, py, ph) = tube.at(tube.end_m());
    let mut plate = marker("plate", 0, Marker::CYLINDER);
    plate.pose = Pose {
        position: point(px + 0.5e-3 * ph.cos(), py + 0.5e-3 * ph.sin(), 0.0),
        orientation: Quaternion::axis_along(ph),
    };
    let d = 2.0 * tube.inner_radius_m + 4e-3;
    plate.scale = point(d, d, 1e-3);
    plate.color = ColorRgba {
        r: 0.35,
        g: 0.35,
        b: 0.4,
        a: 0.6,
    };
    markers.push(plate);
    let ring = 0.55 * tube.inner_radius_m;
    for (id, side) in [(0, 1.0), (1, -1.0)] {
        let mut hole = marker("holes", id, Marker::CYLINDER);
        hole.pose = pin_pose(
            tube,
            tube.end_m(),
            side * ring,
            tube.hole_offset_rad,
            0.6e-3,
        );
        hole.scale = point(1.6e-3, 1.6e-3, 1.2e-3);
        hole.color = ColorRgba {
            r: 0.05,
            g: 0.05,
            b: 0.05,
            a: 1.0,
        };
        markers.push(hole);
    }
    // The segments.
    let mut twist = 0.0;
    for (i, (b, &(rear, front))) in shape.bodies.iter().zip(&spans).enumerate() {
        let now_i = now.get(i);
        let mid = 0.5 * (rear + front);
        let (x, y, h) = tube.at(mid);
        let roll = if b.twister {
            now_i.map_or(0.0, |n| n.twist_rad)
        } else {
            0.0
        };
        if b.twister {
            twist = roll;
        }
        transforms.push(TransformStamped {
            header: header("tube"),
            child_frame_id: b.name.clone(),
            transform: Transform {
                translation: point(x, y, 0.0),
                rotation: Quaternion::yaw_roll(h, roll),
            },
        });
        let len = front - rear;
        let dia = diameter(b, now_i);
        let mut body = marker("segments", i as i32, Marker::CYLINDER);
        body.pose = Pose {
            position: point(x, y, 0.0),
            orientation: Quaternion::axis_along(h),
        };
        let body_pose = body.pose;
        body.scale = point(dia, dia, len.max(1e-4));
        body.color = pressure_colour(now_i.map_or(f64::NAN, |n| n.pressure_pa), b.max_pressure_pa);
        markers.push(body);
        if b.anchor {
            let mut grip = marker("contact", i as i32, Marker::CYLINDER);
            if now_i.is_some_and(|n| n.contact) {
                grip.pose = body_pose;
                grip.scale = point(dia + 0.8e-3, dia + 0.8e-3, 0.8 * len.max(1e-4));
                grip.color = ColorRgba {
                    r: 1.0,
                    g: 0.85,
                    b: 0.0,
                    a: 0.35,
                };
            } else {
                grip.action = Marker::DELETE;
            }
            markers.push(grip);
        }
    }
    // The prongs: two pins ahead of the last connector, at the twister's angle.
    let tip = tip_m(shape, distance_m);
    let mid = (tip - shape.prong_length_m) + 0.5 * shape.prong_length_m;
    for (id, side) in [(0, 1.0), (1, -1.0)] {
        let mut prong = marker("prongs", id, Marker::CYLINDER);
        prong.pose = pin_pose(tube, mid, side * ring, twist, 0.0);
        prong.scale = point(1.2e-3, 1.2e-3, shape.prong_length_m.max(1e-4));
        prong.color = ColorRgba {
            r: 0.8,
            g: 0.8,
            b: 0.85,
            a: 1.0,
        };
        markers.push(prong);
    }
    let (tx, ty, th) = tube.at(tip);
    transforms.push(TransformStamped {
        header: header("tube"),
        child_frame_id: "tip".into(),
        transform: Transform {
            translation: point(tx, ty, 0.0),
            rotation: Quaternion::yaw_roll(th, twist),
        },
    });
    (TfMessage { transforms }, MarkerArray { markers })
}

/// A pin along the tube at path coordinate `s` (moved `forward_m` further), `radius` off the
/// axis at `angle` about it (0: across the tube in the plane, pi/2: up).
fn pin_pose(tube: &TubeShape, s: f64, radius: f64, angle: f64, forward_m: f64) -> Pose {
    let (x, y, h) = tube.at(s);
    let (across, up) = (radius * angle.cos(), radius * angle.sin());
    Pose {
        position: point(
            x - across * h.sin() + forward_m * h.cos(),
            y + across * h.cos() + forward_m * h.sin(),
            up,
        ),
        orientation: Quaternion::axis_along(h),
    }
}

macro_rules! vector3_msg {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! quaternion_msg {
    () => {
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    };
}

impl RosMessage for TfMessage {
    const TYPE_NAME: &'static str = "tf2_msgs/msg/TFMessage";
    const DEFINITION: &'static str = concat!(
        "geometry_msgs/TransformStamped[] transforms\n",
        separator!(),
        "MSG: geometry_msgs/TransformStamped\n",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        header_deps!(),
        separator!(),
        "MSG: geometry_msgs/Transform\n",
        "Vector3 translation\nQuaternion rotation\n",
        separator!(),
        "MSG: geometry_msgs/Vector3\n",
        vector3_msg!(),
        separator!(),
        "MSG: geometry_msgs/Quaternion\n",
        quaternion_msg!(),
    );
}

impl RosMessage for MarkerArray {
    const TYPE_NAME: &'static str = "visualization_msgs/msg/MarkerArray";
    const DEFINITION: &'static str = concat!(
        "Marker[] markers\n",
        separator!(),
        "MSG: visualization_msgs/Marker\n",
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n",
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n",
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n",
        "int32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n",
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n",
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n",
        "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n",
        "std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n",
        "UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\n",
        "bool mesh_use_embedded_materials\n",
        header_deps!(),
        separator!(),
        "MSG: geometry_msgs/Pose\n",
        "Point position\nQuaternion orientation\n",
        separator!(),
        "MSG: geometry_msgs/Point\n",
        vector3_msg!(),
        separator!(),
        "MSG: geometry_msgs/Quaternion\n",
        quaternion_msg!(),
        separator!(),
        "MSG: geometry_msgs/Vector3\n",
        vector3_msg!(),
        separator!(),
        "MSG: std_msgs/ColorRGBA\n",
        "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
        separator!(),
        "MSG: builtin_interfaces/Duration\n",
        "int32 sec\nuint32 nanosec\n",
        separator!(),
        "MSG: sensor_msgs/CompressedImage\n",
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        separator!(),
        "MSG: visualization_msgs/UVCoordinate\n",
        "float32 u\nfloat32 v\n",
        separator!(),
        "MSG: visualization_msgs/MeshFile\n",
        "string filename\nuint8[] data\n",
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default worm in the default tube, as the plant has them.
    fn shape() -> WormShape {
        let body = |name: &str, l: f64, anchor: bool, twister: bool| BodyShape {
            name: name.into(),
            length_m: l,
            diameter_m: 8e-3,
            connector_m: 4e-3,
            max_pressure_pa: 150e3,
            anchor,
            twister,
        };
        WormShape {
            tube: TubeShape {
                inner_radius_m: 6.5e-3,
                straight_in_m: 0.22,
                bend_radius_m: 0.04,
                bend_angle_rad: PI / 2.0,
                straight_out_m: 0.1,
                hole_offset_rad: -0.5,
            },
            bodies: vec![
                body("rear_anchor", 0.025, true, false),
                body("extender", 0.04, false, false),
                body("front_anchor", 0.025, true, false),
                body("twister", 0.03, false, true),
            ],
            prong_length_m: 5e-3,
            start_tip_m: 0.005 + 0.12 + 0.016 + 0.005,
        }
    }

    fn still(n: usize) -> Vec<SegmentNow> {
        vec![
            SegmentNow {
                pressure_pa: 0.0,
                stretch: 1.0,
                diameter_m: 8e-3,
                twist_rad: 0.0,
                contact: false,
            };
            n
        ]
    }

    #[test]
    fn the_centre_line_is_continuous_through_the_bend() {
        let t = shape().tube;
        let mut last = t.at(0.0);
        for k in 1..=2_000 {
            let s = t.end_m() * k as f64 / 2_000.0;
            let p = t.at(s);
            let step = ((p.0 - last.0).powi(2) + (p.1 - last.1).powi(2)).sqrt();
            assert!(step <= t.end_m() / 2_000.0 + 1e-12, "jump at s = {s}");
            last = p;
        }
        // After the 90 deg bend the tube runs along +y.
        let (x, y, h) = t.at(t.end_m());
        assert!((h - PI / 2.0).abs() < 1e-12);
        assert!(
            (x - 0.26).abs() < 1e-12 && (y - 0.14).abs() < 1e-12,
            "{x} {y}"
        );
    }

    #[test]
    fn every_frame_chains_to_the_tube_and_moves_with_the_tip() {
        let sh = shape();
        let now = still(4);
        let (tf0, m0) = scene(&sh, &now, 0.0, Time::default());
        let (tf1, _) = scene(&sh, &now, 0.05, Time::default());
        let names: Vec<_> = tf0
            .transforms
            .iter()
            .map(|t| t.child_frame_id.as_str())
            .collect();
        assert_eq!(
            names,
            ["rear_anchor", "extender", "front_anchor", "twister", "tip"]
        );
        for (a, b) in tf0.transforms.iter().zip(&tf1.transforms) {
            assert_eq!(a.header.frame_id, "tube");
            // Still on the first straight: 50 mm further along x.
            let dx = b.transform.translation.x - a.transform.translation.x;
            assert!((dx - 0.05).abs() < 1e-12, "{}: {dx}", a.child_frame_id);
            let q = a.transform.rotation;
            let norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
            assert!((norm - 1.0).abs() < 1e-12);
        }
        // Rear to front along the line, each segment its rest length apart.
        let sp = spans(&sh, &now, 0.0);
        assert!((sp[0].0 - 0.005).abs() < 1e-12, "{sp:?}");
        for (w, b) in sp.windows(2).zip(&sh.bodies) {
            assert!((w[1].0 - w[0].1 - b.connector_m).abs() < 1e-12);
        }
        // Every marker is in the tube frame; one body per segment.
        assert!(m0.markers.iter().all(|m| m.header.frame_id == "tube"));
        assert_eq!(m0.markers.iter().filter(|m| m.ns == "segments").count(), 4);
    }

    #[test]
    fn bodies_take_their_length_diameter_colour_and_contact_from_the_state() {
        let sh = shape();
        let mut now = still(4);
        now[1].stretch = 1.15;
        now[1].pressure_pa = 150e3;
        now[0].contact = true;
        now[0].diameter_m = 13e-3;
        now[3].twist_rad = 1.0;
        let (tf, m) = scene(&sh, &now, 0.0, Time::default());
        let body = |i: i32| {
            m.markers
                .iter()
                .find(|x| x.ns == "segments" && x.id == i)
                .unwrap()
        };
        assert!((body(1).scale.z - 0.046).abs() < 1e-12);
        assert_eq!(body(1).color.r, 1.0, "at its limit: red");
        assert_eq!(body(2).color.b, 1.0, "vented: blue");
        assert_eq!(body(0).scale.x, 13e-3);
        let grip = |i: i32| {
            m.markers
                .iter()
                .find(|x| x.ns == "contact" && x.id == i)
                .unwrap()
                .action
        };
        assert_eq!((grip(0), grip(2)), (Marker::ADD, Marker::DELETE));
        // The twister's frame is turned about the tube's axis by its twist.
        let tw = &tf.transforms[3].transform.rotation;
        assert!((tw.x - 0.5f64.sin()).abs() < 1e-12 && (tw.w - 0.5f64.cos()).abs() < 1e-12);
        // The prongs sit at the twister's angle, 180 deg apart.
        let p: Vec<_> = m.markers.iter().filter(|x| x.ns == "prongs").collect();
        assert_eq!(p.len(), 2);
        assert!((p[0].pose.position.z + p[1].pose.position.z).abs() < 1e-15);
        assert!((p[0].pose.position.z - 0.55 * 6.5e-3 * 1f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn a_cylinder_is_turned_onto_the_tube_axis() {
        // Rotating z = (0, 0, 1) by axis_along(yaw) gives (cos yaw, sin yaw, 0).
        for yaw in [0.0, 0.7, PI / 2.0] {
            let q = Quaternion::axis_along(yaw);
            let (x, y, z, w) = (q.x, q.y, q.z, q.w);
            let v = (
                2.0 * (x * z + w * y),
                2.0 * (y * z - w * x),
                1.0 - 2.0 * (x * x + y * y),
            );
            assert!((v.0 - yaw.cos()).abs() < 1e-12, "{yaw}: {v:?}");
            assert!((v.1 - yaw.sin()).abs() < 1e-12, "{yaw}: {v:?}");
            assert!(v.2.abs() < 1e-12, "{yaw}: {v:?}");
        }
    }

    #[test]
    fn the_messages_encode() {
        let (tf, m) = scene(&shape(), &still(4), 0.02, Time { sec: 3, nanosec: 5 });
        let back: TfMessage = crate::decode(&crate::encode(&tf).unwrap()).unwrap();
        assert_eq!(back, tf);
        let back: MarkerArray = crate::decode(&crate::encode(&m).unwrap()).unwrap();
        assert_eq!(back, m);
    }
}
