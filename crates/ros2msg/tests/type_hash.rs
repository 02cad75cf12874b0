//! The RIHS01 type hashes lidarflow puts in its key expressions, computed here from the
//! ROS 2 message definitions (REP-2011: SHA-256 of the type description as JSON), so the
//! always-on tests check the constants against ROS's own definitions and not against
//! themselves. (`crates/lidarflow/tests/ros2.rs` also compares them with rosbags'.)
#![allow(clippy::unwrap_used)]

use lidarflow_ros2msg::rmw_zenoh::{MessageType, POINT_CLOUD2, POSE_STAMPED, TF_MESSAGE};
use sha2::{Digest, Sha256};

/// A field: its name, its type id (type_description_interfaces/FieldType: 1 nested,
/// 3 uint8, 6 int32, 7 uint32, 11 float64, 15 bool, 17 string; +144 for an unbounded
/// sequence) and the nested type's name.
type Field = (&'static str, u32, &'static str);

/// One message type: its name and fields, in the order of its `.msg` file.
type Description = (&'static str, &'static [Field]);

const TIME: Description = (
    "builtin_interfaces/msg/Time",
    &[("sec", 6, ""), ("nanosec", 7, "")],
);
const HEADER: Description = (
    "std_msgs/msg/Header",
    &[("stamp", 1, TIME.0), ("frame_id", 17, "")],
);
const POINT_FIELD: Description = (
    "sensor_msgs/msg/PointField",
    &[
        ("name", 17, ""),
        ("offset", 7, ""),
        ("datatype", 3, ""),
        ("count", 7, ""),
    ],
);
const POINT_CLOUD2_MSG: Description = (
    "sensor_msgs/msg/PointCloud2",
    &[
        ("header", 1, HEADER.0),
        ("height", 7, ""),
        ("width", 7, ""),
        ("fields", 144 + 1, POINT_FIELD.0),
        ("is_bigendian", 15, ""),
        ("point_step", 7, ""),
        ("row_step", 7, ""),
        ("data", 144 + 3, ""),
        ("is_dense", 15, ""),
    ],
);
const POINT: Description = (
    "geometry_msgs/msg/Point",
    &[("x", 11, ""), ("y", 11, ""), ("z", 11, "")],
);
const QUATERNION: Description = (
    "geometry_msgs/msg/Quaternion",
    &[("x", 11, ""), ("y", 11, ""), ("z", 11, ""), ("w", 11, "")],
);
const POSE: Description = (
    "geometry_msgs/msg/Pose",
    &[("position", 1, POINT.0), ("orientation", 1, QUATERNION.0)],
);
const POSE_STAMPED_MSG: Description = (
    "geometry_msgs/msg/PoseStamped",
    &[("header", 1, HEADER.0), ("pose", 1, POSE.0)],
);

const VECTOR3: Description = (
    "geometry_msgs/msg/Vector3",
    &[("x", 11, ""), ("y", 11, ""), ("z", 11, "")],
);
const TRANSFORM: Description = (
    "geometry_msgs/msg/Transform",
    &[("translation", 1, VECTOR3.0), ("rotation", 1, QUATERNION.0)],
);
const TRANSFORM_STAMPED: Description = (
    "geometry_msgs/msg/TransformStamped",
    &[
        ("header", 1, HEADER.0),
        ("child_frame_id", 17, ""),
        ("transform", 1, TRANSFORM.0),
    ],
);
const TF_MESSAGE_MSG: Description = (
    "tf2_msgs/msg/TFMessage",
    &[("transforms", 144 + 1, TRANSFORM_STAMPED.0)],
);

/// `{"type_name": ..., "fields": [...]}` as REP-2011 serializes it (Python's
/// `json.dumps` separators: ", " and ": "; default values are not hashed).
fn json((name, fields): Description) -> String {
    let fields: Vec<String> = fields
        .iter()
        .map(|(field, type_id, nested)| {
            format!(
                "{{\"name\": \"{field}\", \"type\": {{\"type_id\": {type_id}, \"capacity\": 0, \
                 \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}"
            )
        })
        .collect();
    format!(
        "{{\"type_name\": \"{name}\", \"fields\": [{}]}}",
        fields.join(", ")
    )
}

/// `RIHS01_<sha256>` of `root` with the types it refers to (sorted by name).
fn rihs01(root: Description, referenced: &[Description]) -> String {
    let mut referenced = referenced.to_vec();
    referenced.sort_by_key(|d| d.0);
    let referenced: Vec<String> = referenced.into_iter().map(json).collect();
    let text = format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        json(root),
        referenced.join(", ")
    );
    let digest = Sha256::digest(text.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("RIHS01_{hex}")
}

fn check(message: &MessageType, root: Description, referenced: &[Description]) {
    assert_eq!(root.0, message.name);
    assert_eq!(rihs01(root, referenced), message.hash, "{}", message.name);
}

#[test]
fn point_cloud2s_hash_is_that_of_its_ros_definition() {
    check(
        &POINT_CLOUD2,
        POINT_CLOUD2_MSG,
        &[TIME, HEADER, POINT_FIELD],
    );
}

#[test]
fn pose_stampeds_hash_is_that_of_its_ros_definition() {
    check(
        &POSE_STAMPED,
        POSE_STAMPED_MSG,
        &[TIME, HEADER, POINT, QUATERNION, POSE],
    );
}

#[test]
fn tf_messages_hash_is_that_of_its_ros_definition() {
    check(
        &TF_MESSAGE,
        TF_MESSAGE_MSG,
        &[
            TIME,
            HEADER,
            VECTOR3,
            QUATERNION,
            TRANSFORM,
            TRANSFORM_STAMPED,
        ],
    );
}

#[test]
fn a_changed_definition_changes_the_hash() {
    // Guard against a hash function that ignores its input: one field renamed.
    let renamed: Description = (
        "std_msgs/msg/Header",
        &[("stamp", 1, TIME.0), ("frame", 17, "")],
    );
    assert_ne!(
        rihs01(POINT_CLOUD2_MSG, &[TIME, renamed, POINT_FIELD]),
        POINT_CLOUD2.hash
    );
}
