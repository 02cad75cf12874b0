//! Foxglove schema messages from lidarflow frames, boxes and poses, and the Foxglove WebSocket protocol's messages (pure).
//!
//! Frames become `foxglove.PointCloud`, cluster boxes `foxglove.SceneUpdate` cubes, and a
//! mapper's poses `foxglove.FrameTransform` (map -> sensor, for the 3D panel's transform
//! tree) and `foxglove.PosesInFrame` (the trajectory so far), all protobuf-encoded with
//! the well-known schemas of the Foxglove SDK (`foxglove` crate). Each encoder keeps its
//! message and writes into a buffer the caller reuses, so encoding a frame allocates
//! nothing once the buffers have grown to the largest frame.
//!
//! Frame ids: points and boxes are in the sensor frame (`frame_id`, `"sensor"` unless the
//! node sets it, see `lidarflow-graph`), or in the robot frame (`robot_frame_id`) when the
//! frame's header says so (its sensors' `mount`s); poses are `map_from_sensor` in
//! [`MAP_FRAME_ID`]. [`MountEncoder`] writes the mounts themselves, robot -> sensor, as
//! `foxglove.FrameTransforms` on [`MOUNTS_TOPIC`]. Timestamps are the
//! frame's sensor time of its last point (`FrameHeader::last_point_ns`), the time the
//! mapper's pose refers to, so Foxglove finds the exact transform for each cloud.
//!
//! [`ws`] holds the WebSocket protocol's messages (`foxglove.websocket.v1`) as text and
//! bytes; the sockets live in the `lidarflow` binary.

use foxglove::messages::{
    packed_element_field::NumericType, Color, CubePrimitive, FrameTransform, FrameTransforms,
    PackedElementField, PointCloud, Pose, PosesInFrame, Quaternion, SceneEntity, SceneUpdate,
    Timestamp, Vector3,
};
use foxglove::Encode;
use lidarflow_cloud::{ClusterBox, FrameHeader, FramePose, Mount, Point};

pub mod ws;

/// The frame poses are given in: the mapper's map (the sensor at the end of the first
/// frame, or the initial map's frame).
pub const MAP_FRAME_ID: &str = "map";

/// The scene entity that holds a frame's cluster boxes; each update replaces it.
pub const BOXES_ENTITY_ID: &str = "clusters";

/// A message schema: name, encoding and the encoded schema (a protobuf
/// `FileDescriptorSet`), as a WebSocket advertisement or an MCAP schema record carries it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// Schema name, e.g. `foxglove.PointCloud`.
    pub name: String,
    /// Schema encoding: `protobuf`.
    pub encoding: String,
    /// The schema itself: a binary `FileDescriptorSet`.
    pub data: Vec<u8>,
}

/// What a channel carries; each has one well-known schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `foxglove.PointCloud`: a frame's points.
    PointCloud,
    /// `foxglove.SceneUpdate`: a frame's cluster boxes as cubes.
    SceneUpdate,
    /// `foxglove.FrameTransform`: one pose, map -> sensor.
    FrameTransform,
    /// `foxglove.PosesInFrame`: the trajectory so far.
    PosesInFrame,
    /// `foxglove.FrameTransforms`: the sensors' mounts, robot -> each sensor.
    FrameTransforms,
}

/// The message encoding of every channel: protobuf.
pub const MESSAGE_ENCODING: &str = "protobuf";

impl MessageKind {
    /// The kind's well-known schema, from the Foxglove SDK.
    pub fn schema(self) -> Schema {
        let schema = match self {
            MessageKind::PointCloud => PointCloud::get_schema(),
            MessageKind::SceneUpdate => SceneUpdate::get_schema(),
            MessageKind::FrameTransform => FrameTransform::get_schema(),
            MessageKind::PosesInFrame => PosesInFrame::get_schema(),
            MessageKind::FrameTransforms => FrameTransforms::get_schema(),
        };
        // The SDK gives every well-known message type its schema; an empty one would be
        // refused by the viewer, not crash anything here.
        schema.map_or_else(
            || Schema {
                name: self.schema_name().to_string(),
                encoding: MESSAGE_ENCODING.to_string(),
                data: Vec::new(),
            },
            |s| Schema {
                name: s.name,
                encoding: s.encoding,
                data: s.data.into_owned(),
            },
        )
    }

    /// The schema's name (`foxglove.PointCloud`, ...).
    pub fn schema_name(self) -> &'static str {
        match self {
            MessageKind::PointCloud => "foxglove.PointCloud",
            MessageKind::SceneUpdate => "foxglove.SceneUpdate",
            MessageKind::FrameTransform => "foxglove.FrameTransform",
            MessageKind::PosesInFrame => "foxglove.PosesInFrame",
            MessageKind::FrameTransforms => "foxglove.FrameTransforms",
        }
    }
}

/// A Foxglove timestamp from nanoseconds since the Unix epoch (saturating after 2106).
pub fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// Bytes per point in a [`PointCloud`]'s data: a [`Point`], field for field.
pub const POINT_STRIDE: usize = Point::WIRE_BYTES;

/// The point fields a cloud carries: every field of [`Point`], at the same offsets
/// (little-endian), so Foxglove can colour by `intensity`, `label`, `cluster`, `ring`,
/// `time_offset_ns` or `sensor` (which input of a merge).
pub fn point_fields() -> Vec<PackedElementField> {
    let field = |name: &str, offset: usize, numeric: NumericType| PackedElementField {
        name: name.to_string(),
        offset: offset as u32,
        r#type: numeric as i32,
    };
    vec![
        field("x", std::mem::offset_of!(Point, x), NumericType::Float32),
        field("y", std::mem::offset_of!(Point, y), NumericType::Float32),
        field("z", std::mem::offset_of!(Point, z), NumericType::Float32),
        field(
            "intensity",
            std::mem::offset_of!(Point, intensity),
            NumericType::Uint16,
        ),
        field(
            "ring",
            std::mem::offset_of!(Point, ring),
            NumericType::Uint8,
        ),
        field(
            "return",
            std::mem::offset_of!(Point, return_index),
            NumericType::Uint8,
        ),
        field(
            "time_offset_ns",
            std::mem::offset_of!(Point, time_offset_ns),
            NumericType::Uint32,
        ),
        field(
            "cluster",
            std::mem::offset_of!(Point, cluster),
            NumericType::Uint16,
        ),
        field(
            "label",
            std::mem::offset_of!(Point, label),
            NumericType::Uint8,
        ),
        field(
            "sensor",
            std::mem::offset_of!(Point, sensor),
            NumericType::Uint8,
        ),
    ]
}

/// Protobuf key of `PointCloud.data` (field 6, length-delimited).
const POINT_CLOUD_DATA_KEY: u8 = (6 << 3) | 2;

/// Appends `value` as a protobuf varint.
fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

/// Encodes frames as `foxglove.PointCloud`.
#[derive(Debug, Clone)]
pub struct PointCloudEncoder {
    /// Everything but the data, reused; `data` stays empty (it is appended by hand).
    message: PointCloud,
    /// The frame id of frames in their sensor's frame, and of frames in the robot's
    /// ([`FrameHeader::in_robot_frame`]); `message.frame_id` holds one of the two.
    sensor_frame_id: String,
    robot_frame_id: String,
}

impl PointCloudEncoder {
    /// An encoder for clouds in `frame_id`, or in `robot_frame_id` for frames whose
    /// header says their points are in the robot frame (a source's `mount`).
    pub fn new(frame_id: &str, robot_frame_id: &str) -> Self {
        Self {
            sensor_frame_id: frame_id.to_string(),
            robot_frame_id: robot_frame_id.to_string(),
            message: PointCloud {
                timestamp: None,
                frame_id: frame_id.to_string(),
                pose: Some(identity_pose()),
                point_stride: POINT_STRIDE as u32,
                fields: point_fields(),
                data: Default::default(),
            },
        }
    }

    /// Writes the frame's points as one encoded `PointCloud` into `out` (cleared first).
    ///
    /// The message is encoded without its data, and the data field is appended after it
    /// (protobuf fields may come in any order; field 6 is the last one anyway), so the
    /// points are copied once, straight into `out`.
    pub fn encode(&mut self, header: &FrameHeader, points: &[Point], out: &mut Vec<u8>) {
        out.clear();
        self.message.timestamp = Some(timestamp(header.last_point_ns));
        let frame_id = if header.in_robot_frame() {
            &self.robot_frame_id
        } else {
            &self.sensor_frame_id
        };
        if self.message.frame_id != *frame_id {
            // Reuses the string's room: no allocation once both ids have been seen.
            self.message.frame_id.clone_from(frame_id);
        }
        encode_into(&self.message, out);
        let data_len = points.len() * POINT_STRIDE;
        out.reserve(data_len + 11);
        out.push(POINT_CLOUD_DATA_KEY);
        put_varint(out, data_len as u64);
        for p in points {
            out.extend_from_slice(&p.to_le_bytes());
        }
    }
}

/// Encodes `message` at the end of `out`. Encoding into a `Vec` cannot run out of room
/// (it grows), which is prost's only encode error.
fn encode_into<M: Encode>(message: &M, out: &mut Vec<u8>) {
    let _ = message.encode(out);
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

/// Opacity of box cubes: see-through enough to show the cluster's points inside.
const BOX_ALPHA: f64 = 0.35;

/// Box colours, one per cluster id modulo their count: Tableau 10, distinct on the
/// 3D panel's dark and light backgrounds.
const BOX_COLOURS: [[f64; 3]; 10] = [
    [0.122, 0.467, 0.706],
    [1.000, 0.498, 0.055],
    [0.173, 0.627, 0.173],
    [0.839, 0.153, 0.157],
    [0.580, 0.404, 0.741],
    [0.549, 0.337, 0.294],
    [0.890, 0.467, 0.761],
    [0.498, 0.498, 0.498],
    [0.737, 0.741, 0.133],
    [0.090, 0.745, 0.812],
];

/// The colour of cluster `id`'s box.
pub fn box_colour(id: u32) -> Color {
    let [r, g, b] = BOX_COLOURS[id as usize % BOX_COLOURS.len()];
    Color {
        r,
        g,
        b,
        a: BOX_ALPHA,
    }
}

/// Encodes a frame's cluster boxes as a `foxglove.SceneUpdate`: one entity
/// ([`BOXES_ENTITY_ID`]) whose cubes are the oriented boxes; each update replaces the
/// previous frame's.
#[derive(Debug, Clone)]
pub struct BoxEncoder {
    message: SceneUpdate,
}

impl BoxEncoder {
    /// An encoder for boxes in `frame_id`.
    pub fn new(frame_id: &str) -> Self {
        Self {
            message: SceneUpdate {
                deletions: Vec::new(),
                entities: vec![SceneEntity {
                    frame_id: frame_id.to_string(),
                    id: BOXES_ENTITY_ID.to_string(),
                    ..Default::default()
                }],
            },
        }
    }

    /// Writes the boxes of the frame stamped `stamp_ns` into `out` (cleared first).
    pub fn encode(&mut self, stamp_ns: u64, boxes: &[ClusterBox], out: &mut Vec<u8>) {
        out.clear();
        if let Some(entity) = self.message.entities.first_mut() {
            entity.timestamp = Some(timestamp(stamp_ns));
            entity.cubes.clear();
            entity.cubes.extend(boxes.iter().map(cube));
        }
        encode_into(&self.message, out);
    }
}

/// The cube of one box: its oriented box (centre, size, yaw about z).
fn cube(b: &ClusterBox) -> CubePrimitive {
    let [x, y, z] = b.obb_center.map(f64::from);
    let [length, width, height] = b.obb_size.map(f64::from);
    let half_yaw = f64::from(b.obb_yaw_rad) / 2.0;
    CubePrimitive {
        pose: Some(Pose {
            position: Some(Vector3 { x, y, z }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: half_yaw.sin(),
                w: half_yaw.cos(),
            }),
        }),
        size: Some(Vector3 {
            x: length,
            y: width,
            z: height,
        }),
        color: Some(box_colour(b.id)),
    }
}

/// Encodes a mapper's poses: each as a `foxglove.FrameTransform` (map -> sensor), and
/// the most recent `max_poses` of them as a `foxglove.PosesInFrame` trajectory.
#[derive(Debug, Clone)]
pub struct PoseEncoder {
    transform: FrameTransform,
    trajectory: PosesInFrame,
    max_poses: usize,
}

impl PoseEncoder {
    /// An encoder for poses of the sensor frame `frame_id` in [`MAP_FRAME_ID`], keeping
    /// at most `max_poses` (at least 1) in the trajectory.
    pub fn new(frame_id: &str, max_poses: usize) -> Self {
        let max_poses = max_poses.max(1);
        Self {
            transform: FrameTransform {
                timestamp: None,
                parent_frame_id: MAP_FRAME_ID.to_string(),
                child_frame_id: frame_id.to_string(),
                translation: None,
                rotation: None,
            },
            trajectory: PosesInFrame {
                timestamp: None,
                frame_id: MAP_FRAME_ID.to_string(),
                poses: Vec::with_capacity(max_poses),
            },
            max_poses,
        }
    }

    /// Writes `pose` as a `FrameTransform` into `out` (cleared first) and adds it to the
    /// trajectory (dropping the oldest pose when full).
    pub fn encode_transform(&mut self, pose: &FramePose, out: &mut Vec<u8>) {
        out.clear();
        let [x, y, z] = pose.position_m;
        let [qx, qy, qz, qw] = pose.orientation_xyzw;
        let translation = Vector3 { x, y, z };
        let rotation = Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        };
        self.transform.timestamp = Some(timestamp(pose.stamp_ns));
        self.transform.translation = Some(translation);
        self.transform.rotation = Some(rotation);
        encode_into(&self.transform, out);
        if self.trajectory.poses.len() >= self.max_poses {
            // One memmove of at most `max_poses` small poses, no allocation.
            self.trajectory.poses.remove(0);
        }
        self.trajectory.poses.push(Pose {
            position: Some(translation),
            orientation: Some(rotation),
        });
        self.trajectory.timestamp = Some(timestamp(pose.stamp_ns));
    }

    /// Writes the trajectory (the poses added so far, at most `max_poses`, oldest first)
    /// as a `PosesInFrame` into `out` (cleared first).
    pub fn encode_trajectory(&self, out: &mut Vec<u8>) {
        out.clear();
        encode_into(&self.trajectory, out);
    }

    /// Poses in the trajectory.
    pub fn trajectory_len(&self) -> usize {
        self.trajectory.poses.len()
    }
}

/// The topic of the transform tree: `/tf`, Foxglove's and ROS's usual name.
pub const TRANSFORMS_TOPIC: &str = "/tf";

/// The topic of the sensors' mounts (robot -> sensor, fixed): `/tf_static`, ROS's name.
pub const MOUNTS_TOPIC: &str = "/tf_static";

/// Encodes the sensors' mounts as one `foxglove.FrameTransforms`: for each mounted
/// sensor, the transform from the robot frame (the parent) to the sensor's frame (the
/// child, named after its node), so Foxglove draws each sensor's axes on the robot (a
/// cloud in a sensor's own frame would need that frame's name; clouds of unmounted
/// sensors are named `frame_id`).
#[derive(Debug, Clone)]
pub struct MountEncoder {
    message: FrameTransforms,
}

impl MountEncoder {
    /// An encoder of `mounts` (sensor frame id, its mount) under `robot_frame_id`.
    pub fn new(robot_frame_id: &str, mounts: &[(String, Mount)]) -> Self {
        let transforms = mounts
            .iter()
            .map(|(sensor, mount)| {
                let [x, y, z] = mount.translation_m.map(f64::from);
                let [qx, qy, qz, qw] = mount.quaternion_xyzw();
                FrameTransform {
                    timestamp: None,
                    parent_frame_id: robot_frame_id.to_string(),
                    child_frame_id: sensor.clone(),
                    translation: Some(Vector3 { x, y, z }),
                    rotation: Some(Quaternion {
                        x: qx,
                        y: qy,
                        z: qz,
                        w: qw,
                    }),
                }
            })
            .collect();
        Self {
            message: FrameTransforms { transforms },
        }
    }

    /// True when there is no mount to send.
    pub fn is_empty(&self) -> bool {
        self.message.transforms.is_empty()
    }

    /// Writes the mounts stamped `stamp_ns` into `out` (cleared first).
    pub fn encode(&mut self, stamp_ns: u64, out: &mut Vec<u8>) {
        out.clear();
        for transform in &mut self.message.transforms {
            transform.timestamp = Some(timestamp(stamp_ns));
        }
        encode_into(&self.message, out);
    }
}

/// The topic of node `node`'s points: `/{node}/points`.
pub fn points_topic(node: &str) -> String {
    format!("/{node}/points")
}

/// The topic of cluster node `node`'s boxes: `/{node}/boxes`.
pub fn boxes_topic(node: &str) -> String {
    format!("/{node}/boxes")
}

/// The topic of mapper node `node`'s trajectory: `/{node}/trajectory`.
pub fn trajectory_topic(node: &str) -> String {
    format!("/{node}/trajectory")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use foxglove::Decode;

    fn frame() -> (FrameHeader, Vec<Point>) {
        let header = FrameHeader {
            sequence: 7,
            first_point_ns: 1_700_000_000_000_000_000,
            last_point_ns: 1_700_000_000_100_000_123,
            ..Default::default()
        };
        let points = (0..1000u32)
            .map(|i| Point {
                x: i as f32 * 0.5,
                y: -(i as f32),
                z: 1.25,
                intensity: (i % 256) as u16,
                ring: (i % 16) as u8,
                return_index: 0,
                time_offset_ns: i * 55_000,
                cluster: (i % 7) as u16,
                label: (i % 3) as u8,
                sensor: 0,
            })
            .collect();
        (header, points)
    }

    #[test]
    fn a_cloud_decodes_with_the_sdk_to_the_points_it_was_given() {
        let (header, points) = frame();
        let mut out = Vec::new();
        PointCloudEncoder::new("sensor", "base_link").encode(&header, &points, &mut out);
        let cloud = PointCloud::decode(out.as_slice()).unwrap();
        assert_eq!(cloud.frame_id, "sensor");
        assert_eq!(cloud.point_stride, 24);
        assert_eq!(cloud.data.len(), points.len() * 24);
        let ts = cloud.timestamp.unwrap();
        assert_eq!(ts.total_nanos(), header.last_point_ns);
        let offset = |name: &str| {
            let f = cloud.fields.iter().find(|f| f.name == name).unwrap();
            f.offset as usize
        };
        for (i, p) in points.iter().enumerate() {
            let at = |name: &str| i * 24 + offset(name);
            let f32_at = |o: usize| f32::from_le_bytes(cloud.data[o..o + 4].try_into().unwrap());
            assert_eq!(f32_at(at("x")), p.x);
            assert_eq!(f32_at(at("y")), p.y);
            assert_eq!(f32_at(at("z")), p.z);
            let o = at("cluster");
            assert_eq!(
                u16::from_le_bytes(cloud.data[o..o + 2].try_into().unwrap()),
                p.cluster
            );
            assert_eq!(cloud.data[at("label")], p.label);
            assert_eq!(cloud.data[at("ring")], p.ring);
        }
    }

    #[test]
    fn an_empty_frame_is_a_cloud_of_no_points() {
        let (header, _) = frame();
        let mut out = Vec::new();
        PointCloudEncoder::new("sensor", "base_link").encode(&header, &[], &mut out);
        let cloud = PointCloud::decode(out.as_slice()).unwrap();
        assert!(cloud.data.is_empty());
        assert_eq!(cloud.fields.len(), 10);
    }

    #[test]
    fn a_cloud_in_the_robot_frame_is_named_so_and_the_mounts_decode() {
        let (mut header, points) = frame();
        let mut encoder = PointCloudEncoder::new("sensor", "base_link");
        let mut out = Vec::new();
        let frame_id = |out: &Vec<u8>| PointCloud::decode(out.as_slice()).unwrap().frame_id;
        header.flags |= lidarflow_cloud::frame_flags::ROBOT_FRAME;
        encoder.encode(&header, &points, &mut out);
        assert_eq!(frame_id(&out), "base_link");
        header.flags = 0;
        encoder.encode(&header, &points, &mut out);
        assert_eq!(frame_id(&out), "sensor");

        let roof = Mount::from_rpy_deg([0.0, 0.0, 90.0], [0.0, 0.0, 1.9]);
        let front = Mount::from_rpy_deg([0.0, 5.0, 0.0], [3.6, 0.0, 0.6]);
        let mounts = vec![("roof".to_string(), roof), ("front".to_string(), front)];
        let mut encoder = MountEncoder::new("base_link", &mounts);
        encoder.encode(1_700_000_000_123_456_789, &mut out);
        let tfs = FrameTransforms::decode(out.as_slice()).unwrap().transforms;
        assert_eq!(tfs.len(), 2);
        for (tf, (name, mount)) in tfs.iter().zip(&mounts) {
            assert_eq!(
                (tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()),
                ("base_link", name.as_str())
            );
            assert_eq!(
                tf.timestamp.unwrap().total_nanos(),
                1_700_000_000_123_456_789
            );
            let t = tf.translation.unwrap();
            assert_eq!([t.x, t.y, t.z], mount.translation_m.map(f64::from));
            // The quaternion turns sensor axes as the mount does: x of the roof sensor
            // (yaw 90) is the robot's y.
            let q = tf.rotation.unwrap();
            let back = Mount::from_quaternion_xyzw([q.x, q.y, q.z, q.w], [0.0; 3]).unwrap();
            let v = [0.3, -0.2, 0.9];
            let (a, b) = (mount.rotate(v), back.rotate(v));
            assert!(
                a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6),
                "{a:?} {b:?}"
            );
        }
        assert!(MountEncoder::new("base_link", &[]).is_empty());
    }

    #[test]
    fn boxes_become_cubes_turned_by_their_yaw() {
        let b = ClusterBox {
            id: 3,
            point_count: 40,
            obb_center: [10.0, -2.0, 0.5],
            obb_size: [4.5, 1.8, 1.5],
            obb_yaw_rad: std::f32::consts::FRAC_PI_2,
            ..Default::default()
        };
        let mut out = Vec::new();
        let mut encoder = BoxEncoder::new("sensor");
        encoder.encode(5, &[b, b], &mut out);
        let update = SceneUpdate::decode(out.as_slice()).unwrap();
        assert_eq!(update.entities.len(), 1);
        let entity = &update.entities[0];
        assert_eq!(
            (entity.id.as_str(), entity.frame_id.as_str()),
            ("clusters", "sensor")
        );
        assert_eq!(entity.cubes.len(), 2);
        let pose = entity.cubes[0].pose.unwrap();
        assert_eq!(pose.position.unwrap().x, 10.0);
        let q = pose.orientation.unwrap();
        // 90 degrees about z.
        assert!((q.z - 0.5f64.sqrt()).abs() < 1e-6 && (q.w - 0.5f64.sqrt()).abs() < 1e-6);
        assert_eq!(entity.cubes[0].size.unwrap().x, f64::from(4.5f32));
        // The next frame replaces the cubes.
        encoder.encode(6, &[], &mut out);
        let update = SceneUpdate::decode(out.as_slice()).unwrap();
        assert!(update.entities[0].cubes.is_empty());
    }

    #[test]
    fn poses_become_transforms_and_a_bounded_trajectory() {
        let mut encoder = PoseEncoder::new("sensor", 3);
        let mut out = Vec::new();
        for i in 0..5u64 {
            let pose = FramePose {
                stamp_ns: 1_000_000_000 * i,
                position_m: [i as f64, 0.0, 0.0],
                orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
                ..Default::default()
            };
            encoder.encode_transform(&pose, &mut out);
            let tf = FrameTransform::decode(out.as_slice()).unwrap();
            assert_eq!(tf.parent_frame_id, "map");
            assert_eq!(tf.child_frame_id, "sensor");
            assert_eq!(tf.translation.unwrap().x, i as f64);
            assert_eq!(tf.timestamp.unwrap().sec(), i as u32);
        }
        encoder.encode_trajectory(&mut out);
        let trajectory = PosesInFrame::decode(out.as_slice()).unwrap();
        let xs: Vec<f64> = trajectory
            .poses
            .iter()
            .map(|p| p.position.unwrap().x)
            .collect();
        assert_eq!(xs, [2.0, 3.0, 4.0]);
        assert_eq!(trajectory.frame_id, "map");
    }

    #[test]
    fn schemas_are_the_sdks_protobuf_descriptors() {
        for kind in [
            MessageKind::PointCloud,
            MessageKind::SceneUpdate,
            MessageKind::FrameTransform,
            MessageKind::PosesInFrame,
        ] {
            let schema = kind.schema();
            assert_eq!(schema.name, kind.schema_name());
            assert_eq!(schema.encoding, "protobuf");
            assert!(schema.data.len() > 100, "{}", schema.name);
        }
    }

    #[test]
    fn timestamps_split_seconds_and_nanoseconds() {
        let t = timestamp(1_700_000_000_123_456_789);
        assert_eq!((t.sec(), t.nsec()), (1_700_000_000, 123_456_789));
        assert_eq!(timestamp(u64::MAX).sec(), u32::MAX);
    }
}
